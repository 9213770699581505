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

mod analysis;
mod care;
mod lyapunov;

pub use analysis::{
    controllability_rank, diag_weights, diag_weights_positive, eigenvalues, is_hurwitz,
    spectral_abscissa, stabilizability_margin, unstabilizable_eigenvalue,
};
use care::*;
pub use lyapunov::solve_lyapunov;

#[cfg(test)]
mod tests;
