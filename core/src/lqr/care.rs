//! The CARE solver's internals: input checks, the matrix sign function,
//! Bass's stabilizing start, Newton–Kleinman refinement, diagnosis.

#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::linalg::SymmetricEigen;
use nalgebra::{Complex, DMatrix};

use super::*;

// ---------------------------------------------------------------------------
// Internals
// ---------------------------------------------------------------------------

/// Checks the CARE inputs; returns the symmetrized `Q` and `G = B R⁻¹ Bᵀ`.
pub(super) fn validate_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), LqrError> {
    let n = a.nrows();
    check_shape("A", a, (n, n))?;
    let m = b.ncols();
    check_shape("B", b, (n, m))?;
    check_shape("Q", q, (n, n))?;
    check_shape("R", r, (m, m))?;
    check_finite("A", a)?;
    check_finite("B", b)?;
    check_finite("Q", q)?;
    check_finite("R", r)?;
    check_symmetric("Q", q)?;
    check_symmetric("R", r)?;
    let q = symmetrize(q);
    let r = symmetrize(r);

    let q_min = min_symmetric_eigenvalue(&q);
    let q_max = max_abs(&q);
    if !(q_min >= -1e-10 * q_max) {
        return Err(LqrError::QNotPositiveSemidefinite {
            min_eigenvalue: q_min,
        });
    }
    let r_min = min_symmetric_eigenvalue(&r);
    let r_max = max_abs(&r);
    if m > 0 && !(r_min > 1e-12 * r_max) {
        return Err(LqrError::RNotPositiveDefinite {
            min_eigenvalue: r_min,
        });
    }
    let g = input_gram(b, &r).ok_or(LqrError::RNotPositiveDefinite {
        min_eigenvalue: r_min,
    })?;
    Ok((q, g))
}

pub(super) fn check_shape(
    matrix: &'static str,
    x: &DMatrix<f64>,
    expected: (usize, usize),
) -> Result<(), LqrError> {
    if x.shape() == expected {
        Ok(())
    } else {
        Err(LqrError::DimensionMismatch {
            matrix,
            expected,
            got: x.shape(),
        })
    }
}

pub(super) fn check_finite(matrix: &'static str, x: &DMatrix<f64>) -> Result<(), LqrError> {
    for col in 0..x.ncols() {
        for row in 0..x.nrows() {
            if !x[(row, col)].is_finite() {
                return Err(LqrError::NonFinite { matrix, row, col });
            }
        }
    }
    Ok(())
}

pub(super) fn check_symmetric(matrix: &'static str, x: &DMatrix<f64>) -> Result<(), LqrError> {
    let asymmetry = max_abs(&(x - x.transpose()));
    if asymmetry <= 1e-10 * max_abs(x) {
        Ok(())
    } else {
        Err(LqrError::NotSymmetric { matrix, asymmetry })
    }
}

pub(super) fn all_finite(x: &DMatrix<f64>) -> bool {
    x.iter().all(|v| v.is_finite())
}

pub(super) fn max_abs(x: &DMatrix<f64>) -> f64 {
    x.iter().fold(0.0, |acc: f64, v| acc.max(v.abs()))
}

pub(super) fn symmetrize(x: &DMatrix<f64>) -> DMatrix<f64> {
    (x + x.transpose()) * 0.5
}

/// Smallest eigenvalue of a symmetric matrix (`+∞` for 0×0, `NaN` if the
/// iteration fails).
pub(super) fn min_symmetric_eigenvalue(x: &DMatrix<f64>) -> f64 {
    if x.nrows() == 0 {
        return f64::INFINITY;
    }
    SymmetricEigen::try_new(x.clone(), f64::EPSILON, 1000)
        .map(|e| e.eigenvalues.iter().copied().fold(f64::INFINITY, f64::min))
        .unwrap_or(f64::NAN)
}

/// `G = B R⁻¹ Bᵀ = (L⁻¹Bᵀ)ᵀ (L⁻¹Bᵀ)` with `R = L Lᵀ`, symmetric by
/// construction; `None` if `R` is not positive definite.
pub(super) fn input_gram(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if r.nrows() == 0 {
        return Some(DMatrix::zeros(b.nrows(), b.nrows()));
    }
    let chol = r.clone().cholesky()?;
    let y = chol.l().solve_lower_triangular(&b.transpose())?;
    Some(y.transpose() * y)
}

/// CARE residual matrix and its relative Frobenius norm.
pub(super) fn relative_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let atp = a.transpose() * p;
    let pa = p * a;
    let pgp = p * g * p;
    let res = &atp + &pa - &pgp + q;
    let num = res.norm();
    let den = atp.norm() + pa.norm() + pgp.norm() + q.norm();
    let rel = if num == 0.0 { 0.0 } else { num / den };
    (res, rel)
}

pub(super) enum SignResult {
    Converged(DMatrix<f64>, usize),
    MaxIterations(DMatrix<f64>, usize),
    Singular(usize),
}

/// Matrix sign function by the scaled Newton iteration
/// `Z ← (μZ + (μZ)⁻¹)/2`, `μ = |det Z|^{−1/N}` while far from convergence.
pub(super) fn matrix_sign(h: &DMatrix<f64>, max_iter: usize) -> SignResult {
    let dim = h.nrows() as f64;
    let mut z = h.clone();
    let mut scaling = true;
    let mut prev_step = f64::INFINITY;
    for it in 1..=max_iter {
        let lu = z.clone().lu();
        let u = lu.u();
        let mut log_det = 0.0;
        for i in 0..u.nrows() {
            log_det += u[(i, i)].abs().ln();
        }
        let Some(z_inv) = lu.try_inverse() else {
            return SignResult::Singular(it);
        };
        let mu = if scaling && log_det.is_finite() {
            (-log_det / dim).exp()
        } else {
            1.0
        };
        let z_next = (&z * mu + z_inv / mu) * 0.5;
        if !all_finite(&z_next) {
            return SignResult::Singular(it);
        }
        let step = (&z_next - &z).norm() / z_next.norm();
        z = z_next;
        if step < 1e-2 {
            // Scaling only helps in the initial phase; it would spoil the
            // quadratic convergence near the limit.
            scaling = false;
        }
        if step <= 1e-13 || (step < 1e-8 && step >= prev_step) {
            return SignResult::Converged(z, it);
        }
        prev_step = step;
    }
    SignResult::MaxIterations(z, max_iter)
}

/// Solves `[W12; W22 + I] P = −[W11 + I; W21]` in the least-squares sense,
/// i.e. `(W + I)[I; P] = 0`; `None` if the stable subspace is not a graph
/// over the first `n` coordinates (rank-deficient left-hand side).
pub(super) fn stable_graph(w: &DMatrix<f64>, n: usize) -> Option<DMatrix<f64>> {
    let wi = w + DMatrix::identity(2 * n, 2 * n);
    let lhs = wi.columns(n, n).into_owned();
    let rhs = -wi.columns(0, n).into_owned();
    let svd = lhs.try_svd(true, true, f64::EPSILON, 1000)?;
    let s_max = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let s_min = svd
        .singular_values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if !(s_min > 1e-12 * s_max) {
        return None;
    }
    let p = svd.solve(&rhs, 0.0).ok()?;
    all_finite(&p).then_some(p)
}

/// A stabilizing start for Newton–Kleinman by Bass's method: with
/// `α > −min Re λ(A)` (so `−A − αI` is Hurwitz), `(A + αI) Z + Z (A + αI)ᵀ = 2 B Bᵀ`
/// has `Z > 0` for reachable `(A, B)`, and `K0 = Bᵀ Z⁻¹` gives
/// `(A − B K0) Z + Z (A − B K0)ᵀ = −2α Z`: `A − B K0` is Hurwitz. The cost
/// of `K0` is `P1` of `(A − B K0)ᵀ P + P (A − B K0) + Q + K0ᵀ R K0 = 0`, the
/// first Newton–Kleinman iterate. `None` if `Z` is not invertible
/// (unreachable modes) or a Lyapunov solve fails.
pub(super) fn bass_start(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    // The smallest shift that makes −A − αI Hurwitz, with a margin: the
    // larger α, the farther K0 is from the optimum.
    let leftmost = eigenvalues(a)
        .iter()
        .map(|z| z.re)
        .fold(f64::INFINITY, f64::min);
    let alpha = (-leftmost).max(0.0) + 0.5;
    let shifted = -(a + DMatrix::identity(n, n) * alpha);
    let z = solve_lyapunov(&shifted, &(b * b.transpose() * 2.0)).ok()?;
    let k0 = b.transpose() * symmetrize(&z).try_inverse()?;
    let ac = a - b * &k0;
    if !is_hurwitz(&ac, 0.0) {
        return None;
    }
    let cost = q + k0.transpose() * r * &k0;
    let p1 = symmetrize(&solve_lyapunov(&ac.transpose(), &cost).ok()?);
    all_finite(&p1).then_some(p1)
}

/// Newton–Kleinman refinement in defect-correction form; returns the best
/// iterate, its relative residual and the number of steps taken.
///
/// From a stabilizing `P` every Newton–Kleinman iterate is stabilizing and
/// the iterates converge (Kleinman 1968), but the residual need not fall at
/// every step: from a poor start (a sign function spoiled by Hamiltonian
/// eigenvalues near the axis) it can rise once before the quadratic phase.
/// So the iteration goes on while the closed loop stays Hurwitz, keeps the
/// best iterate, and stops once the residual stagnates at rounding level.
pub(super) fn newton_refine(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p0: DMatrix<f64>,
    max_steps: usize,
) -> (DMatrix<f64>, f64, usize) {
    /// Below this relative residual a step that does not improve ends the
    /// iteration: what is left is rounding.
    const STAGNATION: f64 = 1e-10;
    let (mut res, mut rel) = relative_residual(a, g, q, &p0);
    let mut best = (p0.clone(), rel);
    let mut p = p0;
    let mut steps = 0;
    while steps < max_steps && rel > f64::EPSILON {
        let ac = a - g * &p;
        if !is_hurwitz(&ac, 0.0) {
            break;
        }
        // Aᶜᵀ Δ + Δ Aᶜ + R(P) = 0 is solve_lyapunov with Aᶜᵀ in place of A.
        let Ok(delta) = solve_lyapunov(&ac.transpose(), &res) else {
            break;
        };
        let p_next = symmetrize(&(&p + delta));
        let (res_next, rel_next) = relative_residual(a, g, q, &p_next);
        steps += 1;
        if !rel_next.is_finite() {
            break;
        }
        if rel_next < best.1 {
            best = (p_next.clone(), rel_next);
        } else if best.1 < STAGNATION {
            break;
        }
        p = p_next;
        res = res_next;
        rel = rel_next;
    }
    (best.0, best.1, steps)
}

/// Explains a failed solve: `(A, B)` not stabilizable, a mode of `A` on the
/// imaginary axis unobserved by `Q` (equivalently, for stabilizable `(A, B)`,
/// a Hamiltonian eigenvalue on the axis), or else plain non-convergence.
///
/// The tolerances are generous because this only runs after the solver
/// failed, and eigenvalues of Jordan blocks are computed with errors of order
/// `√ε` or worse.
pub(super) fn diagnose(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    h: &DMatrix<f64>,
    iterations: usize,
    residual: f64,
) -> LqrError {
    const TOL: f64 = 1e-6;
    if let Some(eigenvalue) = unstabilizable_eigenvalue(a, b, TOL) {
        return LqrError::NotStabilizable { eigenvalue };
    }
    if let Some(eigenvalue) = unobserved_axis_mode(a, q, TOL) {
        return LqrError::NoStabilizingSolution { eigenvalue };
    }
    let scale = h.norm().max(f64::MIN_POSITIVE);
    let closest = eigenvalues(h)
        .into_iter()
        .filter(|z| z.re.is_finite())
        .min_by(|x, y| x.re.abs().total_cmp(&y.re.abs()));
    match closest {
        Some(eigenvalue) if eigenvalue.re.abs() <= 1e-8 * scale => {
            LqrError::NoStabilizingSolution { eigenvalue }
        }
        _ => LqrError::NotConverged {
            iterations,
            residual,
        },
    }
}

/// An eigenvalue `λ` of `A` with `|Re λ| ≤ tol·s` for which `[A − λI; Q]`
/// loses rank (PBH observability of `(Q, A)`), `s = max(‖[A; Q]‖_F, 1)`.
pub(super) fn unobserved_axis_mode(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    tol: f64,
) -> Option<Complex<f64>> {
    let n = a.nrows();
    let s = (a.norm_squared() + q.norm_squared()).sqrt().max(1.0);
    let mut worst: Option<(f64, Complex<f64>)> = None;
    for lambda in eigenvalues(a) {
        if !(lambda.re.abs() <= tol * s) {
            continue;
        }
        let mut pbh = DMatrix::<Complex<f64>>::zeros(2 * n, n);
        for i in 0..n {
            for j in 0..n {
                pbh[(i, j)] = Complex::new(a[(i, j)], 0.0);
                pbh[(n + i, j)] = Complex::new(q[(i, j)], 0.0);
            }
            pbh[(i, i)] -= lambda;
        }
        let sigma_min = smallest_singular_value(pbh);
        if sigma_min <= tol * s && worst.is_none_or(|(w, _)| sigma_min < w) {
            worst = Some((sigma_min, lambda));
        }
    }
    worst.map(|(_, lambda)| lambda)
}

pub(super) fn smallest_singular_value(x: DMatrix<Complex<f64>>) -> f64 {
    x.try_svd(false, false, f64::EPSILON, 1000)
        .map(|svd| {
            svd.singular_values
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
        })
        .unwrap_or(f64::NAN)
}
