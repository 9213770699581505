//! Linear-quadratic regulator design: the continuous algebraic Riccati
//! equation (CARE), the Lyapunov equation and the small linear-systems tools
//! around them (eigenvalues, Hurwitz test, controllability, weight checks).
//!
//! The pendulum damping of the paper (section 3.2) linearizes the plant at the
//! hanging equilibrium, `ẋ_p = A_p x_p + B_p u_p` (eq. 42-44), and closes it
//! with the LQR law `u_p = -K_p x_p`, `K_p ∈ R^{3×10}` (eq. 45-46), where
//! `K = R⁻¹ Bᵀ P` and `P = Pᵀ ≥ 0` is the stabilizing solution of
//!
//! ```text
//! Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0.
//! ```
//!
//! This runs at design time (when gains are set), not per control tick, so it
//! uses dynamically sized [`DMatrix<f64>`] and may allocate.
//!
//! ## Why hand-written
//!
//! No well-kept Rust crate solves the CARE over nalgebra and builds offline
//! from the registry alone. Looked at: `scirs2-linalg` (an ndarray-based part
//! of a large, fast-moving ecosystem), `oxictl` (integrates the Riccati ODE by
//! explicit Euler, which converges only for stable `A`), `oxiphysics-core`
//! (discrete-time Riccati only) and `control_systems_torbox` (young, 0.2,
//! ships the SLICOT Fortran sources). So the solver below is written out over
//! nalgebra's LU, SVD, symmetric eigen and real Schur decompositions.
//!
//! ## Method
//!
//! [`solve_care`] validates its inputs, then
//! 1. forms the Hamiltonian `H = [[A, −G], [−Q, −Aᵀ]]`, `G = B R⁻¹ Bᵀ`, whose
//!    stable invariant subspace is spanned by `[I; P]`;
//! 2. computes the matrix sign function `W = sign(H)` by the Newton iteration
//!    `Z ← (μ Z + (μ Z)⁻¹) / 2` with determinant scaling
//!    `μ = |det Z|^{−1/2n}` (Byers 1987; Higham, *Functions of Matrices*,
//!    ch. 5);
//! 3. reads `P` off `(W + I) [I; P] = 0`, a `2n × n` least-squares problem;
//!    where that `P` does not stabilize (a Riccati solution of large norm read
//!    off inaccurately, seen for barely reachable modes), starts instead from
//!    the cost of Bass's stabilizing gain (Armstrong 1975; see `bass_start`);
//! 4. refines `P` by Newton–Kleinman steps in defect-correction form: with
//!    `A_c = A − G P` and the residual `R(P)`, solve the Lyapunov equation
//!    `A_cᵀ Δ + Δ A_c + R(P) = 0` and set `P ← P + Δ` (Kleinman 1968), going
//!    on while `A_c` stays Hurwitz and keeping the best iterate (the residual
//!    may rise once before the quadratic phase); `P` is symmetrized after
//!    each step;
//! 5. accepts `P` only if the relative residual ([`care_residual`]) is below
//!    the tolerance and `A − G P` is Hurwitz.
//!
//! When that fails, PBH rank tests say why: an unstable mode that `B` cannot
//! reach ([`LqrError::NotStabilizable`]), or a mode of `A` on the imaginary
//! axis that `Q` does not weight, which puts a Hamiltonian eigenvalue on the
//! axis ([`LqrError::NoStabilizingSolution`]; e.g. a position integrator with
//! zero weight). Otherwise the error is [`LqrError::NotConverged`] with the
//! best residual.
//!
//! Accuracy: well-conditioned problems (the pendulum, the closed forms in the
//! tests) reach relative residuals of 1e-15..1e-16. Problems whose unstable
//! modes are barely reachable ([`stabilizability_margin`] below ~1e-3, `P`
//! and `K` in the millions) stall between 1e-10 and 1e-8; that is their
//! conditioning, not the iteration.
//!
//! [`solve_lyapunov`] uses the Kronecker (vec) form, a dense `n² × n²` system
//! solved by fully pivoted LU: exact in structure, independent of the Schur
//! decomposition, and cheap for the `n ≤ ~20` this crate needs.
// The checks below are written `!(x <= tol)` on purpose: a NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::linalg::{Schur, SymmetricEigen};
use nalgebra::{Complex, DMatrix, DVector};

/// What is wrong with an LQR, Riccati or Lyapunov problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    /// A matrix has the wrong shape for the problem.
    #[error("matrix {matrix} must be {}x{}, got {}x{}", expected.0, expected.1, got.0, got.1)]
    DimensionMismatch {
        /// Which matrix (`"A"`, `"B"`, `"Q"`, `"R"`, `"P"`).
        matrix: &'static str,
        /// Expected `(rows, columns)`.
        expected: (usize, usize),
        /// Actual `(rows, columns)`.
        got: (usize, usize),
    },
    /// A matrix holds a NaN or an infinity.
    #[error("matrix {matrix} has a non-finite entry at ({row}, {col})")]
    NonFinite {
        /// Which matrix.
        matrix: &'static str,
        /// Row of the first non-finite entry.
        row: usize,
        /// Column of the first non-finite entry.
        col: usize,
    },
    /// A weight matrix that must be symmetric is not.
    #[error("matrix {matrix} is not symmetric (largest |M - Mᵀ| entry {asymmetry:e})")]
    NotSymmetric {
        /// Which matrix (`"Q"` or `"R"`).
        matrix: &'static str,
        /// Largest absolute entry of `M − Mᵀ`.
        asymmetry: f64,
    },
    /// The state weight `Q` has a negative eigenvalue.
    #[error("Q is not positive semidefinite (smallest eigenvalue {min_eigenvalue:e})")]
    QNotPositiveSemidefinite {
        /// Smallest eigenvalue of `Q`.
        min_eigenvalue: f64,
    },
    /// The input weight `R` is singular or indefinite.
    #[error("R is not positive definite (smallest eigenvalue {min_eigenvalue:e})")]
    RNotPositiveDefinite {
        /// Smallest eigenvalue of `R`.
        min_eigenvalue: f64,
    },
    /// A diagonal weight vector has the wrong length.
    #[error("{matrix} needs {expected} diagonal weights, got {got}")]
    WeightCount {
        /// Which matrix (`"Q"` or `"R"`).
        matrix: &'static str,
        /// Expected number of weights.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// A diagonal weight is non-finite, negative, or (for `R`) not positive.
    #[error("weight {matrix}[{index}] = {value} is invalid: it must be {requirement}")]
    InvalidWeight {
        /// Which matrix (`"Q"` or `"R"`).
        matrix: &'static str,
        /// Index of the first bad weight.
        index: usize,
        /// Its value.
        value: f64,
        /// What it must be: `"finite and >= 0"` or `"finite and > 0"`.
        requirement: &'static str,
    },
    /// `(A, B)` is not stabilizable: an eigenvalue of `A` with non-negative
    /// real part cannot be moved by any feedback (PBH test).
    #[error("(A, B) is not stabilizable: the mode at {eigenvalue} is not controllable")]
    NotStabilizable {
        /// The uncontrollable eigenvalue of `A` with `Re ≥ 0`.
        eigenvalue: Complex<f64>,
    },
    /// `(A, B)` is stabilizable, but the CARE has no stabilizing solution: `A`
    /// has a mode on the imaginary axis that `Q` does not see (for instance a
    /// position integrator with zero weight), so the Hamiltonian has an
    /// eigenvalue on the axis.
    #[error(
        "the Riccati equation has no stabilizing solution: the mode at {eigenvalue} lies on \
         the imaginary axis and is not weighted by Q"
    )]
    NoStabilizingSolution {
        /// The mode of `A` on the imaginary axis that `Q` does not observe
        /// (or, failing that, the Hamiltonian eigenvalue closest to the axis).
        eigenvalue: Complex<f64>,
    },
    /// The Lyapunov equation `A X + X Aᵀ + Q = 0` is singular: two
    /// eigenvalues of `A` satisfy `λᵢ + λⱼ ≈ 0` (e.g. a pair on the imaginary
    /// axis), so it has no unique solution.
    #[error("the Lyapunov equation is singular: eigenvalues of A sum to ~0 (λi + λj = 0)")]
    SingularLyapunov,
    /// The iteration stopped without reaching the residual tolerance.
    #[error("the Riccati iteration did not converge after {iterations} iterations (relative residual {residual:e})")]
    NotConverged {
        /// Sign-function iterations plus Newton steps performed.
        iterations: usize,
        /// Relative residual of the best iterate ([`care_residual`]); infinite
        /// when no iterate could be formed.
        residual: f64,
    },
}

/// Tuning of [`solve_care_with`]. [`Default`] suits well-posed problems up to
/// a few tens of states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CareOptions {
    /// Maximum Newton iterations of the matrix sign function (default 100;
    /// a well-posed problem needs 10-30).
    pub max_sign_iterations: usize,
    /// Maximum Newton–Kleinman refinement steps (default 50; usually 1-2 are
    /// taken before the residual stops falling, up to ~20 from Bass's start
    /// where the sign function does not stabilize).
    pub max_newton_steps: usize,
    /// Largest accepted relative residual ([`care_residual`]), default 1e-8.
    /// Well-conditioned problems reach ~1e-15; barely stabilizable ones (see
    /// [`stabilizability_margin`]) stall between 1e-10 and 1e-8.
    pub residual_tolerance: f64,
}

impl Default for CareOptions {
    fn default() -> Self {
        Self {
            max_sign_iterations: 100,
            max_newton_steps: 50,
            residual_tolerance: 1e-8,
        }
    }
}

/// A continuous-time LQR design (eq. 45-46): control law `u = −K x`.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// Gain `K = R⁻¹ Bᵀ P` (`m × n`).
    pub k: DMatrix<f64>,
    /// Stabilizing Riccati solution `P = Pᵀ ≥ 0` (`n × n`).
    pub p: DMatrix<f64>,
    /// Eigenvalues of `A − B K`, all with negative real part, sorted by real
    /// part descending (least damped first), then by imaginary part.
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
}

/// Designs the LQR for `ẋ = A x + B u` with cost `∫ xᵀQx + uᵀRu dt`
/// (eq. 44-46): solves the CARE ([`solve_care`]) and returns `K = R⁻¹ Bᵀ P`,
/// `P` and the closed-loop eigenvalues.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, LqrError> {
    let p = solve_care(a, b, q, r)?;
    // R was validated as symmetric positive definite by solve_care.
    let r_sym = symmetrize(r);
    let chol = r_sym
        .clone()
        .cholesky()
        .ok_or_else(|| LqrError::RNotPositiveDefinite {
            min_eigenvalue: min_symmetric_eigenvalue(&r_sym),
        })?;
    let k = chol.solve(&(b.transpose() * &p));
    let mut closed_loop_eigenvalues = eigenvalues(&(a - b * &k));
    closed_loop_eigenvalues.sort_by(|x, y| y.re.total_cmp(&x.re).then(x.im.total_cmp(&y.im)));
    Ok(Lqr {
        k,
        p,
        closed_loop_eigenvalues,
    })
}

/// The stabilizing solution `P = Pᵀ ≥ 0` of the continuous algebraic Riccati
/// equation `Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0`, with default [`CareOptions`].
///
/// Requires `A` `n×n`, `B` `n×m`, `Q` `n×n` symmetric positive semidefinite,
/// `R` `m×m` symmetric positive definite, all finite. A solution exists iff
/// `(A, B)` is stabilizable and no mode of `A` on the imaginary axis is
/// unobservable from `Q`. See the module docs for the method.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LqrError> {
    solve_care_with(a, b, q, r, &CareOptions::default())
}

/// [`solve_care`] with explicit iteration limits and residual tolerance.
pub fn solve_care_with(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    options: &CareOptions,
) -> Result<DMatrix<f64>, LqrError> {
    let (q, g) = validate_care(a, b, q, r)?;
    let n = a.nrows();
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }

    // Hamiltonian H = [[A, -G], [-Q, -Aᵀ]].
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-&q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    let (w, sign_iterations) = match matrix_sign(&h, options.max_sign_iterations) {
        SignResult::Converged(w, it) | SignResult::MaxIterations(w, it) => (w, it),
        SignResult::Singular(it) => {
            return Err(diagnose(a, b, &q, &h, it, f64::INFINITY));
        }
    };

    let Some(p0) = stable_graph(&w, n) else {
        return Err(diagnose(a, b, &q, &h, sign_iterations, f64::INFINITY));
    };
    let mut p0 = symmetrize(&p0);
    if !is_hurwitz(&(a - &g * &p0), 0.0) {
        // The stable subspace came out too inaccurate to stabilize (a
        // Riccati solution of large norm, seen for barely reachable
        // modes): start Newton–Kleinman from Bass's stabilizing gain instead.
        match bass_start(a, b, &q, r) {
            Some(p) => p0 = p,
            None => {
                let initial_residual = relative_residual(a, &g, &q, &p0).1;
                return Err(diagnose(a, b, &q, &h, sign_iterations, initial_residual));
            }
        }
    }

    let (p, residual, steps) = newton_refine(a, &g, &q, p0, options.max_newton_steps);
    let iterations = sign_iterations + steps;
    if !(residual <= options.residual_tolerance) {
        return Err(diagnose(a, b, &q, &h, iterations, residual));
    }
    if !is_hurwitz(&(a - &g * &p), 0.0) {
        return Err(diagnose(a, b, &q, &h, iterations, residual));
    }
    Ok(p)
}

/// Relative Frobenius residual of a candidate CARE solution `P`:
/// `‖AᵀP + PA − PGP + Q‖ / (‖AᵀP‖ + ‖PA‖ + ‖PGP‖ + ‖Q‖)`, `G = B R⁻¹ Bᵀ`.
///
/// Returns `0` when numerator and denominator both vanish, and `NaN` when
/// the shapes do not fit or `R` is not positive definite.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n
        || b.nrows() != n
        || q.shape() != (n, n)
        || r.shape() != (m, m)
        || p.shape() != (n, n)
    {
        return f64::NAN;
    }
    match input_gram(b, &symmetrize(r)) {
        Some(g) => relative_residual(a, &g, q, p).1,
        None => f64::NAN,
    }
}

/// Solves the Lyapunov equation `A X + X Aᵀ + Q = 0` for `X`.
///
/// Unique iff no two eigenvalues of `A` sum to zero; for Hurwitz `A` and
/// `Q ≥ 0`, `X = ∫₀^∞ e^{At} Q e^{Aᵀt} dt ≥ 0`. `Q` need not be symmetric;
/// if it is, `X` is symmetrized. Solved in Kronecker form
/// `(I ⊗ A + A ⊗ I) vec X = −vec Q` by fully pivoted LU (`O(n⁶)`, fine up to
/// `n ≈ 20`).
pub fn solve_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, LqrError> {
    let n = a.nrows();
    check_shape("A", a, (n, n))?;
    check_shape("Q", q, (n, n))?;
    check_finite("A", a)?;
    check_finite("Q", q)?;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let nn = n * n;
    // Column-major vec: X(i, j) is unknown i + j n.
    let mut kron: DMatrix<f64> = DMatrix::zeros(nn, nn);
    for j in 0..n {
        for i in 0..n {
            let row = i + j * n;
            for k in 0..n {
                // (A X)(i, j) = Σ_k A(i, k) X(k, j)
                kron[(row, k + j * n)] += a[(i, k)];
                // (X Aᵀ)(i, j) = Σ_k X(i, k) A(j, k)
                kron[(row, i + k * n)] += a[(j, k)];
            }
        }
    }
    let rhs = -DVector::from_column_slice(q.as_slice());
    let lu = kron.full_piv_lu();
    // Full pivoting puts the pivots in decreasing magnitude: a tiny last
    // pivot relative to the first means a (numerically) singular operator.
    let u = lu.u();
    let first = u[(0, 0)].abs();
    let last = u[(nn - 1, nn - 1)].abs();
    if !(last > first * (nn as f64) * f64::EPSILON) {
        return Err(LqrError::SingularLyapunov);
    }
    let x = lu.solve(&rhs).ok_or(LqrError::SingularLyapunov)?;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(LqrError::SingularLyapunov);
    }
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    let q_symmetric = max_abs(&(q - q.transpose())) == 0.0;
    Ok(if q_symmetric { symmetrize(&x) } else { x })
}

/// Eigenvalues of a square matrix (real Schur form, 2×2 blocks solved in
/// closed form), in the order they appear on the Schur diagonal.
///
/// Returns an empty vector for a non-square matrix and `NaN` entries if the
/// matrix is not finite or the QR iteration fails to converge.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = a.nrows();
    if a.ncols() != n {
        return Vec::new();
    }
    let nan = vec![Complex::new(f64::NAN, f64::NAN); n];
    if a.iter().any(|v| !v.is_finite()) {
        return nan;
    }
    let max_iter = 200 * n.max(1);
    // Aᵀ has the same spectrum and gives the QR iteration a second chance.
    let t = Schur::try_new(a.clone(), f64::EPSILON, max_iter)
        .or_else(|| Schur::try_new(a.transpose(), f64::EPSILON, max_iter))
        .map(|s| s.unpack().1);
    let Some(t) = t else {
        return nan;
    };
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        if i + 1 < n && t[(i + 1, i)] != 0.0 {
            let (p, q, r, s) = (t[(i, i)], t[(i, i + 1)], t[(i + 1, i)], t[(i + 1, i + 1)]);
            let half_trace = 0.5 * (p + s);
            let half_diff = 0.5 * (p - s);
            let disc = half_diff * half_diff + q * r;
            if disc >= 0.0 {
                let root = disc.sqrt();
                out.push(Complex::new(half_trace + root, 0.0));
                out.push(Complex::new(half_trace - root, 0.0));
            } else {
                let root = (-disc).sqrt();
                out.push(Complex::new(half_trace, root));
                out.push(Complex::new(half_trace, -root));
            }
            i += 2;
        } else {
            out.push(Complex::new(t[(i, i)], 0.0));
            i += 1;
        }
    }
    if out.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return nan;
    }
    out
}

/// Spectral abscissa: the largest real part of the eigenvalues of `a`.
/// `−∞` for a 0×0 matrix, `NaN` if the eigenvalues could not be computed.
pub fn spectral_abscissa(a: &DMatrix<f64>) -> f64 {
    let eig = eigenvalues(a);
    if eig.len() != a.nrows() || (a.ncols() != a.nrows()) {
        return f64::NAN;
    }
    eig.iter().fold(f64::NEG_INFINITY, |acc, z| {
        if acc.is_nan() || z.re.is_nan() {
            f64::NAN
        } else {
            acc.max(z.re)
        }
    })
}

/// `true` iff every eigenvalue of the square matrix `a` has real part
/// `< −margin` (use `margin = 0` for plain asymptotic stability). `false` for
/// a non-square matrix or when the eigenvalues cannot be computed.
pub fn is_hurwitz(a: &DMatrix<f64>, margin: f64) -> bool {
    a.is_square() && spectral_abscissa(a) < -margin
}

/// Dimension of the controllable subspace of `(A, B)`, i.e. the rank of
/// `[B, AB, …, Aⁿ⁻¹B]`, computed by an orthogonal block-Krylov (staircase)
/// iteration rather than from the badly scaled Krylov matrix itself.
///
/// A direction counts when its component outside the subspace found so far
/// exceeds `tol · max(‖A‖_F, ‖B‖_F)` (e.g. `tol = 1e-10`). `(A, B)` is
/// controllable iff the result is `n`. Returns 0 if the shapes do not fit or
/// an entry is not finite.
pub fn controllability_rank(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) -> usize {
    let n = a.nrows();
    if a.ncols() != n || b.nrows() != n || !all_finite(a) || !all_finite(b) {
        return 0;
    }
    let scale = a.norm().max(b.norm());
    if scale == 0.0 {
        return 0;
    }
    let threshold = tol * scale;
    let mut basis: DMatrix<f64> = DMatrix::zeros(n, 0);
    let mut block = b.clone();
    while basis.ncols() < n && block.ncols() > 0 {
        // Project out the subspace found so far (twice, for orthogonality).
        for _ in 0..2 {
            if basis.ncols() > 0 {
                let coeff = basis.transpose() * &block;
                block -= &basis * coeff;
            }
        }
        let Some(svd) = block.clone().try_svd(true, false, f64::EPSILON, 1000) else {
            break;
        };
        let Some(u) = svd.u else { break };
        let new: Vec<usize> = (0..svd.singular_values.len())
            .filter(|&i| svd.singular_values[i] > threshold)
            .collect();
        if new.is_empty() {
            break;
        }
        let new_basis = u.select_columns(new.iter());
        block = a * &new_basis;
        let k = basis.ncols();
        basis = basis.resize_horizontally(k + new_basis.ncols(), 0.0);
        basis
            .view_mut((0, k), (n, new_basis.ncols()))
            .copy_from(&new_basis);
    }
    basis.ncols().min(n)
}

/// PBH stabilizability test: an eigenvalue `λ` of `A` with
/// `Re λ ≥ −tol·s` for which `[A − λI, B]` loses rank (smallest singular value
/// `≤ tol·s`, `s = max(‖[A B]‖_F, 1)`), or `None` if `(A, B)` is
/// stabilizable. `tol` around `1e-8` suits well-scaled models.
pub fn unstabilizable_eigenvalue(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    tol: f64,
) -> Option<Complex<f64>> {
    weakest_unstable_mode(a, b, tol)
        .filter(|&(sigma, _)| sigma <= tol)
        .map(|(_, lambda)| lambda)
}

/// Distance of `(A, B)` from losing stabilizability, relative to its size:
/// the smallest `σ_min([A − λI, B]) / s` over the eigenvalues `λ` of `A` with
/// `Re λ ≥ 0` (`s = max(‖[A B]‖_F, 1)`); `+∞` when `A` is Hurwitz, `NaN` for
/// bad shapes.
///
/// A small margin (below ~1e-3) means an unstable mode is barely reachable:
/// the Riccati solution and the gains become huge and the design loses
/// accuracy (relative residuals around 1e-10 to 1e-8 instead of 1e-15).
pub fn stabilizability_margin(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    if a.ncols() != a.nrows() || b.nrows() != a.nrows() {
        return f64::NAN;
    }
    weakest_unstable_mode(a, b, 0.0).map_or(f64::INFINITY, |(sigma, _)| sigma)
}

/// The eigenvalue `λ` of `A` with `Re λ ≥ −re_tol·s` that minimizes
/// `σ_min([A − λI, B]) / s`, with that relative singular value.
fn weakest_unstable_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    re_tol: f64,
) -> Option<(f64, Complex<f64>)> {
    let n = a.nrows();
    if a.ncols() != n || b.nrows() != n || n == 0 {
        return None;
    }
    let m = b.ncols();
    let s = (a.norm_squared() + b.norm_squared()).sqrt().max(1.0);
    let mut worst: Option<(f64, Complex<f64>)> = None;
    for lambda in eigenvalues(a) {
        if !(lambda.re >= -re_tol * s) {
            continue;
        }
        let mut pbh = DMatrix::<Complex<f64>>::zeros(n, n + m);
        for i in 0..n {
            for j in 0..n {
                pbh[(i, j)] = Complex::new(a[(i, j)], 0.0);
            }
            pbh[(i, i)] -= lambda;
            for j in 0..m {
                pbh[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        let sigma = smallest_singular_value(pbh) / s;
        if worst.is_none_or(|(w, _)| sigma < w) {
            worst = Some((sigma, lambda));
        }
    }
    worst
}

/// Diagonal state weight `Q = diag(q)` from the API's weight vector, checking
/// that there are exactly `n` weights, each finite and `≥ 0`.
pub fn diag_weights(q: &[f64], n: usize) -> Result<DMatrix<f64>, LqrError> {
    weights("Q", q, n, false)
}

/// Diagonal input weight `R = diag(r)`, checking that there are exactly `m`
/// weights, each finite and `> 0` (so that `R` is positive definite).
pub fn diag_weights_positive(r: &[f64], m: usize) -> Result<DMatrix<f64>, LqrError> {
    weights("R", r, m, true)
}

fn weights(
    matrix: &'static str,
    w: &[f64],
    n: usize,
    strict: bool,
) -> Result<DMatrix<f64>, LqrError> {
    if w.len() != n {
        return Err(LqrError::WeightCount {
            matrix,
            expected: n,
            got: w.len(),
        });
    }
    for (index, &value) in w.iter().enumerate() {
        let ok = value.is_finite() && if strict { value > 0.0 } else { value >= 0.0 };
        if !ok {
            return Err(LqrError::InvalidWeight {
                matrix,
                index,
                value,
                requirement: if strict {
                    "finite and > 0"
                } else {
                    "finite and >= 0"
                },
            });
        }
    }
    Ok(DMatrix::from_diagonal(&DVector::from_column_slice(w)))
}

// ---------------------------------------------------------------------------
// Internals
// ---------------------------------------------------------------------------

/// Checks the CARE inputs; returns the symmetrized `Q` and `G = B R⁻¹ Bᵀ`.
fn validate_care(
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

fn check_shape(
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

fn check_finite(matrix: &'static str, x: &DMatrix<f64>) -> Result<(), LqrError> {
    for col in 0..x.ncols() {
        for row in 0..x.nrows() {
            if !x[(row, col)].is_finite() {
                return Err(LqrError::NonFinite { matrix, row, col });
            }
        }
    }
    Ok(())
}

fn check_symmetric(matrix: &'static str, x: &DMatrix<f64>) -> Result<(), LqrError> {
    let asymmetry = max_abs(&(x - x.transpose()));
    if asymmetry <= 1e-10 * max_abs(x) {
        Ok(())
    } else {
        Err(LqrError::NotSymmetric { matrix, asymmetry })
    }
}

fn all_finite(x: &DMatrix<f64>) -> bool {
    x.iter().all(|v| v.is_finite())
}

fn max_abs(x: &DMatrix<f64>) -> f64 {
    x.iter().fold(0.0, |acc: f64, v| acc.max(v.abs()))
}

fn symmetrize(x: &DMatrix<f64>) -> DMatrix<f64> {
    (x + x.transpose()) * 0.5
}

/// Smallest eigenvalue of a symmetric matrix (`+∞` for 0×0, `NaN` if the
/// iteration fails).
fn min_symmetric_eigenvalue(x: &DMatrix<f64>) -> f64 {
    if x.nrows() == 0 {
        return f64::INFINITY;
    }
    SymmetricEigen::try_new(x.clone(), f64::EPSILON, 1000)
        .map(|e| e.eigenvalues.iter().copied().fold(f64::INFINITY, f64::min))
        .unwrap_or(f64::NAN)
}

/// `G = B R⁻¹ Bᵀ = (L⁻¹Bᵀ)ᵀ (L⁻¹Bᵀ)` with `R = L Lᵀ`, symmetric by
/// construction; `None` if `R` is not positive definite.
fn input_gram(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if r.nrows() == 0 {
        return Some(DMatrix::zeros(b.nrows(), b.nrows()));
    }
    let chol = r.clone().cholesky()?;
    let y = chol.l().solve_lower_triangular(&b.transpose())?;
    Some(y.transpose() * y)
}

/// CARE residual matrix and its relative Frobenius norm.
fn relative_residual(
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

enum SignResult {
    Converged(DMatrix<f64>, usize),
    MaxIterations(DMatrix<f64>, usize),
    Singular(usize),
}

/// Matrix sign function by the scaled Newton iteration
/// `Z ← (μZ + (μZ)⁻¹)/2`, `μ = |det Z|^{−1/N}` while far from convergence.
fn matrix_sign(h: &DMatrix<f64>, max_iter: usize) -> SignResult {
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
fn stable_graph(w: &DMatrix<f64>, n: usize) -> Option<DMatrix<f64>> {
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
fn bass_start(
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
fn newton_refine(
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
fn diagnose(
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
fn unobserved_axis_mode(a: &DMatrix<f64>, q: &DMatrix<f64>, tol: f64) -> Option<Complex<f64>> {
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

fn smallest_singular_value(x: DMatrix<Complex<f64>>) -> f64 {
    x.try_svd(false, false, f64::EPSILON, 1000)
        .map(|svd| {
            svd.singular_values
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
        })
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mat(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, data)
    }

    fn diag(d: &[f64]) -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_column_slice(d))
    }

    fn assert_close(got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
        assert_eq!(got.shape(), want.shape());
        let err = (got - want).amax();
        assert!(
            err <= tol,
            "error {err:e} > {tol:e}\ngot {got}\nwant {want}"
        );
    }

    /// Sorts eigenvalues by (re, im) to compare with a known list.
    fn sorted(mut v: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
        v.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
        v
    }

    fn assert_eigs(got: Vec<Complex<f64>>, want: Vec<Complex<f64>>, tol: f64) {
        let (got, want) = (sorted(got), sorted(want));
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).norm() <= tol, "eigenvalue {g} != {w}");
        }
    }

    /// Scalar system ẋ = a x + b u: 2 a p − p² b²/r + q = 0, stabilizing root
    /// p = r (a + √(a² + b² q / r)) / b², closed loop −√(a² + b² q / r).
    #[test]
    fn scalar_matches_closed_form_for_stable_and_unstable_a() {
        for &a in &[-3.0f64, -0.5, 0.0, 0.7, 4.0] {
            for &b in &[0.5f64, 2.0] {
                for &(q, r) in &[(0.1f64, 2.0f64), (4.0, 0.3), (1.0, 1.0)] {
                    let root = (a * a + b * b * q / r).sqrt();
                    let p_want = r * (a + root) / (b * b);
                    let design =
                        lqr(&mat(1, 1, &[a]), &mat(1, 1, &[b]), &diag(&[q]), &diag(&[r])).unwrap();
                    let p = design.p[(0, 0)];
                    assert!(
                        (p - p_want).abs() <= 1e-12 * p_want.abs().max(1.0),
                        "a={a} b={b} q={q} r={r}: p={p} want {p_want}"
                    );
                    assert!((design.k[(0, 0)] - b * p_want / r).abs() <= 1e-11);
                    let cl = design.closed_loop_eigenvalues[0];
                    assert!((cl.re + root).abs() <= 1e-11 && cl.im == 0.0);
                }
            }
        }
    }

    /// With q = 0 the stabilizing solution is p = 0 for stable a and
    /// p = 2 a r / b² for unstable a (the closed loop mirrors the pole).
    #[test]
    fn scalar_without_state_weight() {
        let p = solve_care(
            &mat(1, 1, &[-1.5]),
            &mat(1, 1, &[1.0]),
            &diag(&[0.0]),
            &diag(&[1.0]),
        )
        .unwrap();
        assert_eq!(p[(0, 0)].abs(), 0.0);
        let p = solve_care(
            &mat(1, 1, &[1.5]),
            &mat(1, 1, &[2.0]),
            &diag(&[0.0]),
            &diag(&[3.0]),
        )
        .unwrap();
        assert!((p[(0, 0)] - 2.0 * 1.5 * 3.0 / 4.0).abs() < 1e-12);
    }

    /// Double integrator, Q = diag(q1, q2), R = r. From the three scalar
    /// equations: p12 = √(q1 r), p22 = √(r (q2 + 2 p12)), p11 = p12 p22 / r.
    fn double_integrator_p(q1: f64, q2: f64, r: f64) -> DMatrix<f64> {
        let p12 = (q1 * r).sqrt();
        let p22 = (r * (q2 + 2.0 * p12)).sqrt();
        mat(2, 2, &[p12 * p22 / r, p12, p12, p22])
    }

    #[test]
    fn double_integrator_unit_weights() {
        let a = mat(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        let s3 = 3f64.sqrt();
        let design = lqr(&a, &b, &DMatrix::identity(2, 2), &diag(&[1.0])).unwrap();
        assert_close(&design.p, &mat(2, 2, &[s3, 1.0, 1.0, s3]), 1e-13);
        assert_close(&design.k, &mat(1, 2, &[1.0, s3]), 1e-13);
        // s² + √3 s + 1 = 0
        assert_eigs(
            design.closed_loop_eigenvalues,
            vec![Complex::new(-s3 / 2.0, 0.5), Complex::new(-s3 / 2.0, -0.5)],
            1e-12,
        );
        assert!(care_residual(&a, &b, &DMatrix::identity(2, 2), &diag(&[1.0]), &design.p) < 1e-15);
    }

    #[test]
    fn double_integrator_general_weights() {
        let a = mat(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        for &(q1, q2, r) in &[(1.0, 0.0, 1.0), (100.0, 3.0, 0.01), (0.01, 5.0, 20.0)] {
            let p = solve_care(&a, &b, &diag(&[q1, q2]), &diag(&[r])).unwrap();
            let want = double_integrator_p(q1, q2, r);
            assert_close(&p, &want, 1e-11 * want.amax());
        }
    }

    /// Triple integrator with Q = e₁e₁ᵀ, R = 1. The entrywise equations
    /// P(i−1,j) + P(i,j−1) − P(i,3) P(j,3) + Q(i,j) = 0 give
    /// P = [[2,2,1],[2,3,2],[1,2,2]], K = [1, 2, 2]; the closed loop
    /// s³ + 2s² + 2s + 1 = (s+1)(s²+s+1) is the 3rd-order Butterworth pattern
    /// of the symmetric root locus (Anderson & Moore, *Optimal Control*).
    #[test]
    fn triple_integrator_closed_form() {
        let a = mat(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let b = mat(3, 1, &[0.0, 0.0, 1.0]);
        let design = lqr(&a, &b, &diag(&[1.0, 0.0, 0.0]), &diag(&[1.0])).unwrap();
        assert_close(
            &design.p,
            &mat(3, 3, &[2.0, 2.0, 1.0, 2.0, 3.0, 2.0, 1.0, 2.0, 2.0]),
            1e-12,
        );
        assert_close(&design.k, &mat(1, 3, &[1.0, 2.0, 2.0]), 1e-12);
        let h = 3f64.sqrt() / 2.0;
        assert_eigs(
            design.closed_loop_eigenvalues,
            vec![
                Complex::new(-1.0, 0.0),
                Complex::new(-0.5, h),
                Complex::new(-0.5, -h),
            ],
            1e-10,
        );
    }

    /// Quadruple integrator, Q = e₁e₁ᵀ, R = 1: the closed-loop poles are the
    /// left-half roots of s⁸ = −1 (4th-order Butterworth), so
    /// K = [1, √(4+2√2), 2+√2, √(4+2√2)].
    #[test]
    fn quadruple_integrator_butterworth() {
        let mut a = DMatrix::zeros(4, 4);
        for i in 0..3 {
            a[(i, i + 1)] = 1.0;
        }
        let b = mat(4, 1, &[0.0, 0.0, 0.0, 1.0]);
        let design = lqr(&a, &b, &diag(&[1.0, 0.0, 0.0, 0.0]), &diag(&[1.0])).unwrap();
        let c1 = (4.0 + 2.0 * 2f64.sqrt()).sqrt();
        assert_close(
            &design.k,
            &mat(1, 4, &[1.0, c1, 2.0 + 2f64.sqrt(), c1]),
            1e-10,
        );
        let want = (2..6)
            .map(|k| Complex::from_polar(1.0, std::f64::consts::PI * (2 * k + 1) as f64 / 8.0))
            .collect();
        assert_eigs(design.closed_loop_eigenvalues, want, 1e-9);
    }

    /// The pendulum linearization of the brief: states
    /// [x y z θ φ ẋ ẏ ż θ̇ φ̇], inputs [Fx Fy Fz].
    fn pendulum() -> (DMatrix<f64>, DMatrix<f64>) {
        let (m1, m2, l, g) = (0.5, 0.2, 0.3, 9.81);
        let mut a = DMatrix::zeros(10, 10);
        let mut b = DMatrix::zeros(10, 3);
        for i in 0..5 {
            a[(i, i + 5)] = 1.0;
        }
        let w2 = g * (m1 + m2) / (m1 * l);
        a[(5, 3)] = m2 * g / m1; // ẍ ← θ
        a[(6, 4)] = m2 * g / m1; // ÿ ← φ
        a[(8, 3)] = -w2; // θ̈ ← θ
        a[(9, 4)] = -w2; // φ̈ ← φ
        b[(5, 0)] = 1.0 / m1;
        b[(6, 1)] = 1.0 / m1;
        b[(7, 2)] = 1.0 / (m1 + m2);
        b[(8, 0)] = -1.0 / (m1 * l);
        b[(9, 1)] = -1.0 / (m1 * l);
        (a, b)
    }

    #[test]
    fn pendulum_linearization_design() {
        let (a, b) = pendulum();
        assert_eq!(controllability_rank(&a, &b, 1e-10), 10);
        assert_eq!(unstabilizable_eigenvalue(&a, &b, 1e-8), None);
        // Open loop: three position integrators (double eigenvalue 0 each)
        // and two undamped pendulum modes: not Hurwitz.
        assert!(!is_hurwitz(&a, 0.0));

        let q = diag_weights(&[1.0, 1.0, 2.0, 10.0, 10.0, 0.1, 0.1, 0.5, 0.1, 0.1], 10).unwrap();
        let r = diag_weights_positive(&[0.5, 0.5, 2.0], 3).unwrap();
        let design = lqr(&a, &b, &q, &r).unwrap();
        assert!(care_residual(&a, &b, &q, &r, &design.p) < 1e-9);
        assert!(is_hurwitz(&(&a - &b * &design.k), 0.0));
        assert_eq!(design.closed_loop_eigenvalues.len(), 10);
        assert!(design.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0));
        assert!(min_symmetric_eigenvalue(&design.p) > 0.0);
        assert_eq!(design.p, design.p.transpose());

        // The x-θ, y-φ and z channels decouple: Fx sees only x, θ, ẋ, θ̇ …
        let k = &design.k;
        for (row, cols) in [(0, [0, 3, 5, 8]), (1, [1, 4, 6, 9]), (2, [2, 7, 2, 7])] {
            for j in 0..10 {
                if !cols.contains(&j) {
                    assert!(k[(row, j)].abs() < 1e-9, "K[{row},{j}] = {}", k[(row, j)]);
                }
            }
        }
        // … and x-θ mirrors y-φ under equal weights.
        for (jx, jy) in [(0, 1), (3, 4), (5, 6), (8, 9)] {
            assert!((k[(0, jx)] - k[(1, jy)]).abs() < 1e-9 * k.amax());
        }
        // z is a double integrator with input gain 1/M, M = m1 + m2: the same
        // P as for unit gain with r' = r M², and K_z = P[ż, :] / (r M).
        let m = 0.7;
        let pz = double_integrator_p(2.0, 0.5, 2.0 * m * m);
        assert!((k[(2, 2)] - pz[(1, 0)] / (2.0 * m)).abs() < 1e-10);
        assert!((k[(2, 7)] - pz[(1, 1)] / (2.0 * m)).abs() < 1e-10);
    }

    /// Zero weight on the positions leaves the integrator modes (eigenvalue 0)
    /// unseen by Q: no stabilizing solution, and the error says so.
    #[test]
    fn pendulum_without_position_weights_has_no_stabilizing_solution() {
        let (a, b) = pendulum();
        let q = diag_weights(&[0.0, 0.0, 0.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0], 10).unwrap();
        let r = DMatrix::identity(3, 3);
        match solve_care(&a, &b, &q, &r) {
            Err(LqrError::NoStabilizingSolution { eigenvalue }) => {
                assert!(eigenvalue.norm() < 1e-6, "{eigenvalue}")
            }
            other => panic!("expected NoStabilizingSolution, got {other:?}"),
        }
    }

    /// A random (A, B) with n ≤ 10 states and m ≤ 3 inputs: entries of A in
    /// [−3, 3], of B in [−1, 1], diagonal Q, R in [0.1, 10]. Such a pair is
    /// controllable with probability one, but a few draws in a hundred leave
    /// an unstable mode barely reachable (see `stabilizability_margin`).
    fn random_system() -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, Vec<f64>, Vec<f64>)> {
        (1usize..=10, 1usize..=3).prop_flat_map(|(n, m)| {
            (
                proptest::collection::vec(-3.0..3.0f64, n * n),
                proptest::collection::vec(-1.0..1.0f64, n * m),
                proptest::collection::vec(0.1..10.0f64, n),
                proptest::collection::vec(0.1..10.0f64, m),
            )
                .prop_map(move |(a, b, q, r)| {
                    (
                        DMatrix::from_row_slice(n, n, &a),
                        DMatrix::from_row_slice(n, m, &b),
                        q,
                        r,
                    )
                })
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// Well-posed draws (every unstable mode reachable with margin
        /// > 1e-2; a draw at 1e-3 was seen to stall at 1.5e-8) solve to a residual
        /// below 1e-9 (seen: ≤ 3e-11) with a Hurwitz closed loop.
        #[test]
        fn random_systems_solve_to_small_residual((a, b, qd, rd) in random_system()) {
            prop_assume!(stabilizability_margin(&a, &b) > 1e-2);
            let n = a.nrows();
            let q = diag_weights(&qd, n).unwrap();
            let r = diag_weights_positive(&rd, b.ncols()).unwrap();
            let design = lqr(&a, &b, &q, &r).unwrap();
            let res = care_residual(&a, &b, &q, &r, &design.p);
            prop_assert!(res < 1e-9, "residual {:e}", res);
            prop_assert!(is_hurwitz(&(&a - &b * &design.k), 0.0));
            prop_assert!(design.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0));
            prop_assert_eq!(&design.p, &design.p.transpose());
            prop_assert!(min_symmetric_eigenvalue(&design.p) > 0.0);
        }

        /// Barely stabilizable draws (margin down to 1e-3, ten times below
        /// the test above) still yield a stabilizing P within a looser
        /// residual (seen: ≤ 1.1e-8; one at a margin of 1.3e-2 needed Bass's
        /// start). Closer to unreachable the floor is the conditioning, not
        /// the solver: at a margin of 1.2e-4 (‖P‖ = 1.7e10) a draw stalls at
        /// 3.8e-6, at 4e-6 one at 1.2e-6.
        #[test]
        fn random_systems_stabilize_even_when_barely_reachable(
            (a, b, qd, rd) in random_system()
        ) {
            let n = a.nrows();
            prop_assume!(controllability_rank(&a, &b, 1e-8) == n);
            prop_assume!(stabilizability_margin(&a, &b) > 1e-3);
            let q = diag_weights(&qd, n).unwrap();
            let r = diag_weights_positive(&rd, b.ncols()).unwrap();
            let opts = CareOptions { residual_tolerance: 1e-6, ..CareOptions::default() };
            let p = solve_care_with(&a, &b, &q, &r, &opts).unwrap();
            prop_assert!(care_residual(&a, &b, &q, &r, &p) < 1e-7);
            let k = diag(&rd.iter().map(|x| 1.0 / x).collect::<Vec<_>>()) * b.transpose() * &p;
            prop_assert!(is_hurwitz(&(&a - &b * k), 0.0));
        }

        #[test]
        fn random_stable_lyapunov_solves_to_small_residual(
            (a, _b, qd, _rd) in random_system()
        ) {
            let n = a.nrows();
            // Shift A to be Hurwitz; then X = ∫ e^{At} Q e^{Aᵀt} dt > 0.
            let shift = spectral_abscissa(&a) + 0.5;
            let a = &a - DMatrix::identity(n, n) * shift;
            let q = diag(&qd);
            let x = solve_lyapunov(&a, &q).unwrap();
            let res = (&a * &x + &x * a.transpose() + &q).norm()
                / (2.0 * a.norm() * x.norm() + q.norm());
            prop_assert!(res < 1e-12, "residual {:e}", res);
            prop_assert!(min_symmetric_eigenvalue(&x) > 0.0);
        }
    }

    /// Diagonal A: A X + X Aᵀ + Q = 0 reads (aᵢ + aⱼ) Xᵢⱼ = −Qᵢⱼ.
    #[test]
    fn lyapunov_diagonal_closed_form() {
        let d = [-1.0, -2.5, 0.5, -4.0];
        let a = diag(&d);
        let q = mat(
            4,
            4,
            &[
                2.0, 1.0, 0.5, -1.0, 1.0, 3.0, 0.0, 2.0, 0.5, 0.0, 1.0, 0.3, -1.0, 2.0, 0.3, 4.0,
            ],
        );
        let x = solve_lyapunov(&a, &q).unwrap();
        let want = DMatrix::from_fn(4, 4, |i, j| -q[(i, j)] / (d[i] + d[j]));
        assert_close(&x, &want, 1e-14);
    }

    /// A = [[0, 1], [−2, −3]], Q = I: from the three scalar equations,
    /// X = [[5/12, −1/4], [−1/4, 7/12]]… checked here entrywise.
    #[test]
    fn lyapunov_companion_closed_form() {
        let a = mat(2, 2, &[0.0, 1.0, -2.0, -3.0]);
        let x = solve_lyapunov(&a, &DMatrix::identity(2, 2)).unwrap();
        // A X + X Aᵀ + I = 0 with X = [[u, v], [v, w]]:
        // (1,1): 2v + 1 = 0; (1,2): w − 2u − 3v = 0; (2,2): −4v − 6w + 1 = 0.
        let v = -0.5;
        let w = (1.0 - 4.0 * v) / 6.0;
        let u = (w - 3.0 * v) / 2.0;
        assert_close(&x, &mat(2, 2, &[u, v, v, w]), 1e-14);
        // Non-symmetric Q gives the (non-symmetric) exact solution too.
        let q = mat(2, 2, &[1.0, 2.0, 0.0, 1.0]);
        let x = solve_lyapunov(&a, &q).unwrap();
        assert!((&a * &x + &x * a.transpose() + &q).amax() < 1e-14);
    }

    #[test]
    fn eigenvalues_of_known_matrices() {
        // nalgebra issue 655: a near-symmetric 2×2 with real eigenvalues 4, 1.
        let a = mat(2, 2, &[2.5000002, -1.4999999, -1.4999999, 2.4999998]);
        let e = sorted(eigenvalues(&a));
        assert!(e.iter().all(|z| z.im == 0.0));
        assert!((e[0].re - 1.0).abs() < 1e-6 && (e[1].re - 4.0).abs() < 1e-6);
        // Rotation: ±i.
        assert_eigs(
            eigenvalues(&mat(2, 2, &[0.0, 1.0, -1.0, 0.0])),
            vec![Complex::new(0.0, -1.0), Complex::new(0.0, 1.0)],
            1e-15,
        );
        // Companion of (s − 1)(s − 2)(s + 3) = s³ − 7s + 6.
        let c = mat(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -6.0, 7.0, 0.0]);
        assert_eigs(
            eigenvalues(&c),
            vec![
                Complex::new(-3.0, 0.0),
                Complex::new(1.0, 0.0),
                Complex::new(2.0, 0.0),
            ],
            1e-12,
        );
        assert!((spectral_abscissa(&c) - 2.0).abs() < 1e-12);
        assert!(!is_hurwitz(&c, 0.0));
        let stable = diag(&[-1.0, -0.2]);
        assert!(is_hurwitz(&stable, 0.1));
        assert!(!is_hurwitz(&stable, 0.3));
        assert!(eigenvalues(&DMatrix::zeros(2, 3)).is_empty());
        assert!(!is_hurwitz(&DMatrix::zeros(2, 3), 0.0));
        let nan = mat(1, 1, &[f64::NAN]);
        assert!(spectral_abscissa(&nan).is_nan());
        assert!(!is_hurwitz(&nan, 0.0));
    }

    #[test]
    fn controllability_rank_counts_reachable_directions() {
        let a = mat(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            controllability_rank(&a, &mat(3, 1, &[0.0, 0.0, 1.0]), 1e-10),
            3
        );
        assert_eq!(
            controllability_rank(&a, &mat(3, 1, &[0.0, 1.0, 0.0]), 1e-10),
            2
        );
        assert_eq!(
            controllability_rank(&a, &mat(3, 1, &[1.0, 0.0, 0.0]), 1e-10),
            1
        );
        assert_eq!(controllability_rank(&a, &DMatrix::zeros(3, 1), 1e-10), 0);
        // Two identical decoupled modes cannot be told apart by one input.
        assert_eq!(
            controllability_rank(&diag(&[-1.0, -1.0]), &mat(2, 1, &[1.0, 1.0]), 1e-10),
            1
        );
    }

    #[test]
    fn no_inputs_reduces_to_lyapunov() {
        let a = mat(2, 2, &[0.0, 1.0, -2.0, -3.0]);
        let b = DMatrix::zeros(2, 0);
        let p = solve_care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::zeros(0, 0)).unwrap();
        let x = solve_lyapunov(&a.transpose(), &DMatrix::identity(2, 2)).unwrap();
        assert_close(&p, &x, 1e-13);
        let design = lqr(&a, &b, &DMatrix::identity(2, 2), &DMatrix::zeros(0, 0)).unwrap();
        assert_eq!(design.k.shape(), (0, 2));
        // The closed loop is A itself: s² + 3s + 2 = (s + 1)(s + 2).
        assert_eigs(
            design.closed_loop_eigenvalues,
            vec![Complex::new(-2.0, 0.0), Complex::new(-1.0, 0.0)],
            1e-12,
        );
    }

    // ---- error variants -------------------------------------------------

    fn di() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (
            mat(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            mat(2, 1, &[0.0, 1.0]),
            DMatrix::identity(2, 2),
            diag(&[1.0]),
        )
    }

    #[test]
    fn dimension_mismatch_names_the_matrix() {
        let (a, b, q, r) = di();
        let e = solve_care(&mat(2, 3, &[0.0; 6]), &b, &q, &r).unwrap_err();
        assert_eq!(
            e,
            LqrError::DimensionMismatch {
                matrix: "A",
                expected: (2, 2),
                got: (2, 3)
            }
        );
        let e = solve_care(&a, &mat(3, 1, &[0.0; 3]), &q, &r).unwrap_err();
        assert!(matches!(e, LqrError::DimensionMismatch { matrix: "B", .. }));
        let e = solve_care(&a, &b, &DMatrix::identity(3, 3), &r).unwrap_err();
        assert!(matches!(e, LqrError::DimensionMismatch { matrix: "Q", .. }));
        let e = solve_care(&a, &b, &q, &DMatrix::identity(2, 2)).unwrap_err();
        assert_eq!(
            e,
            LqrError::DimensionMismatch {
                matrix: "R",
                expected: (1, 1),
                got: (2, 2)
            }
        );
        let e = solve_lyapunov(&a, &DMatrix::identity(3, 3)).unwrap_err();
        assert!(matches!(e, LqrError::DimensionMismatch { matrix: "Q", .. }));
        assert!(care_residual(&a, &b, &q, &r, &DMatrix::identity(3, 3)).is_nan());
    }

    #[test]
    fn non_finite_entries_are_named() {
        let (a, b, q, r) = di();
        let mut bad = a.clone();
        bad[(1, 0)] = f64::NAN;
        assert_eq!(
            solve_care(&bad, &b, &q, &r).unwrap_err(),
            LqrError::NonFinite {
                matrix: "A",
                row: 1,
                col: 0
            }
        );
        let mut bad = b.clone();
        bad[(0, 0)] = f64::INFINITY;
        assert!(matches!(
            solve_care(&a, &bad, &q, &r),
            Err(LqrError::NonFinite { matrix: "B", .. })
        ));
        let mut bad = q.clone();
        bad[(1, 1)] = f64::NAN;
        assert!(matches!(
            solve_care(&a, &b, &bad, &r),
            Err(LqrError::NonFinite { matrix: "Q", .. })
        ));
        assert!(matches!(
            solve_care(&a, &b, &q, &diag(&[f64::NAN])),
            Err(LqrError::NonFinite { matrix: "R", .. })
        ));
        assert!(matches!(
            solve_lyapunov(&bad, &q),
            Err(LqrError::NonFinite { matrix: "A", .. })
        ));
    }

    #[test]
    fn bad_weights_are_refused() {
        let (a, b, _, r) = di();
        assert!(matches!(
            solve_care(&a, &b, &mat(2, 2, &[1.0, 0.5, 0.0, 1.0]), &r),
            Err(LqrError::NotSymmetric { matrix: "Q", asymmetry }) if asymmetry == 0.5
        ));
        match solve_care(&a, &b, &diag(&[1.0, -0.5]), &r) {
            Err(LqrError::QNotPositiveSemidefinite { min_eigenvalue }) => {
                assert_eq!(min_eigenvalue, -0.5)
            }
            other => panic!("{other:?}"),
        }
        // Indefinite although every diagonal entry is positive.
        assert!(matches!(
            solve_care(&a, &b, &mat(2, 2, &[1.0, 2.0, 2.0, 1.0]), &r),
            Err(LqrError::QNotPositiveSemidefinite { min_eigenvalue }) if (min_eigenvalue + 1.0).abs() < 1e-12
        ));
        // Singular R.
        let b2 = mat(2, 2, &[0.0, 0.0, 1.0, 1.0]);
        assert!(matches!(
            solve_care(&a, &b2, &DMatrix::identity(2, 2), &diag(&[1.0, 0.0])),
            Err(LqrError::RNotPositiveDefinite { min_eigenvalue }) if min_eigenvalue == 0.0
        ));
        assert!(matches!(
            solve_care(&a, &b, &DMatrix::identity(2, 2), &diag(&[-1.0])),
            Err(LqrError::RNotPositiveDefinite { .. })
        ));
        assert!(matches!(
            solve_care(
                &a,
                &b2,
                &DMatrix::identity(2, 2),
                &mat(2, 2, &[1.0, 0.0, 1.0, 1.0])
            ),
            Err(LqrError::NotSymmetric { matrix: "R", .. })
        ));
        assert!(care_residual(&a, &b, &DMatrix::identity(2, 2), &diag(&[0.0]), &a).is_nan());
    }

    #[test]
    fn diagonal_weight_vectors_are_checked() {
        assert_eq!(
            diag_weights(&[1.0, 0.0, 2.5], 3).unwrap(),
            diag(&[1.0, 0.0, 2.5])
        );
        assert_eq!(
            diag_weights(&[1.0, 2.0], 3).unwrap_err(),
            LqrError::WeightCount {
                matrix: "Q",
                expected: 3,
                got: 2
            }
        );
        assert_eq!(
            diag_weights(&[1.0, -2.0, 3.0], 3).unwrap_err(),
            LqrError::InvalidWeight {
                matrix: "Q",
                index: 1,
                value: -2.0,
                requirement: "finite and >= 0"
            }
        );
        assert!(matches!(
            diag_weights(&[1.0, 2.0, f64::NAN], 3),
            Err(LqrError::InvalidWeight {
                matrix: "Q",
                index: 2,
                ..
            })
        ));
        assert!(matches!(
            diag_weights(&[f64::INFINITY], 1),
            Err(LqrError::InvalidWeight { index: 0, .. })
        ));
        assert_eq!(
            diag_weights_positive(&[0.5, 2.0], 2).unwrap(),
            diag(&[0.5, 2.0])
        );
        assert_eq!(
            diag_weights_positive(&[0.5, 0.0], 2).unwrap_err(),
            LqrError::InvalidWeight {
                matrix: "R",
                index: 1,
                value: 0.0,
                requirement: "finite and > 0"
            }
        );
        assert!(matches!(
            diag_weights_positive(&[1.0], 3),
            Err(LqrError::WeightCount {
                matrix: "R",
                expected: 3,
                got: 1
            })
        ));
    }

    #[test]
    fn non_stabilizable_pair_is_reported_with_its_mode() {
        // The unstable mode at +1 has no input.
        let a = diag(&[1.0, -1.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        assert_eq!(
            unstabilizable_eigenvalue(&a, &b, 1e-8),
            Some(Complex::new(1.0, 0.0))
        );
        assert_eq!(stabilizability_margin(&a, &b), 0.0);
        assert_eq!(
            solve_care(&a, &b, &DMatrix::identity(2, 2), &diag(&[1.0])).unwrap_err(),
            LqrError::NotStabilizable {
                eigenvalue: Complex::new(1.0, 0.0)
            }
        );
        // An uncontrollable but stable mode is fine.
        let a = diag(&[-1.0, 1.0]);
        assert_eq!(unstabilizable_eigenvalue(&a, &b, 1e-8), None);
        assert!(stabilizability_margin(&a, &b) > 0.1);
        assert_eq!(
            stabilizability_margin(&diag(&[-1.0]), &mat(1, 1, &[0.0])),
            f64::INFINITY
        );
        let p = solve_care(&a, &b, &DMatrix::identity(2, 2), &diag(&[1.0])).unwrap();
        // Decoupled: p₁ = 1/2 from −2p + 1 = 0, p₂ = 1 + √2 from the scalar formula.
        assert_close(&p, &diag(&[0.5, 1.0 + 2f64.sqrt()]), 1e-12);
        // An undamped oscillator with no input at all.
        let osc = mat(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert!(matches!(
            solve_care(&osc, &DMatrix::zeros(2, 1), &DMatrix::identity(2, 2), &diag(&[1.0])),
            Err(LqrError::NotStabilizable { eigenvalue }) if (eigenvalue.re.abs() < 1e-12) && (eigenvalue.im.abs() - 1.0).abs() < 1e-12
        ));
    }

    #[test]
    fn unweighted_marginal_mode_has_no_stabilizing_solution() {
        // ẋ = u with q = 0: p = 0 solves the CARE but leaves the pole at 0.
        assert!(matches!(
            solve_care(&mat(1, 1, &[0.0]), &mat(1, 1, &[1.0]), &diag(&[0.0]), &diag(&[1.0])),
            Err(LqrError::NoStabilizingSolution { eigenvalue }) if eigenvalue.norm() < 1e-12
        ));
        // A controllable undamped oscillator that Q does not see: poles at ±i.
        let osc = mat(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        match solve_care(
            &osc,
            &mat(2, 1, &[0.0, 1.0]),
            &DMatrix::zeros(2, 2),
            &diag(&[1.0]),
        ) {
            Err(LqrError::NoStabilizingSolution { eigenvalue }) => {
                assert!(eigenvalue.re.abs() < 1e-9 && (eigenvalue.im.abs() - 1.0).abs() < 1e-9)
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn iteration_limit_reports_not_converged_with_residual() {
        let (mut a, b, q, r) = di();
        a[(1, 0)] = 3.0; // unstable, so the first iterate is far off
        let opts = CareOptions {
            max_sign_iterations: 1,
            max_newton_steps: 0,
            ..CareOptions::default()
        };
        match solve_care_with(&a, &b, &q, &r, &opts) {
            Err(LqrError::NotConverged {
                iterations,
                residual,
            }) => {
                assert_eq!(iterations, 1);
                assert!(residual > 1e-3, "residual {residual}");
            }
            other => panic!("{other:?}"),
        }
        // With the default limits the same problem solves.
        let p = solve_care(&a, &b, &q, &r).unwrap();
        assert!(care_residual(&a, &b, &q, &r, &p) < 1e-14);
    }

    #[test]
    fn singular_lyapunov_is_reported() {
        let osc = mat(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert_eq!(
            solve_lyapunov(&osc, &DMatrix::identity(2, 2)).unwrap_err(),
            LqrError::SingularLyapunov
        );
        assert_eq!(
            solve_lyapunov(&diag(&[1.0, -1.0]), &DMatrix::identity(2, 2)).unwrap_err(),
            LqrError::SingularLyapunov
        );
    }

    #[test]
    fn errors_read_well() {
        let e = LqrError::DimensionMismatch {
            matrix: "B",
            expected: (10, 3),
            got: (10, 2),
        };
        assert_eq!(e.to_string(), "matrix B must be 10x3, got 10x2");
        let e = LqrError::InvalidWeight {
            matrix: "R",
            index: 2,
            value: -1.0,
            requirement: "finite and > 0",
        };
        assert_eq!(
            e.to_string(),
            "weight R[2] = -1 is invalid: it must be finite and > 0"
        );
    }
}
