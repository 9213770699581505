//! Small linear-systems tools around the design: eigenvalues, the Hurwitz
//! test, controllability and stabilizability, weight matrices.

#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::linalg::Schur;
use nalgebra::{Complex, DMatrix, DVector};

use super::*;

/// Eigenvalues of a square matrix (nalgebra's real Schur form and its
/// `complex_eigenvalues`), in the order they appear on the Schur diagonal.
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
    if n == 0 {
        return Vec::new();
    }
    let max_iter = 200 * n;
    // Aᵀ has the same spectrum and gives the QR iteration a second chance.
    let Some(schur) = Schur::try_new(a.clone(), f64::EPSILON, max_iter)
        .or_else(|| Schur::try_new(a.transpose(), f64::EPSILON, max_iter))
    else {
        return nan;
    };
    // The real Schur form's 1×1 blocks are real eigenvalues, its 2×2 blocks
    // complex pairs: nalgebra reads them off.
    let out: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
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
pub(super) fn weakest_unstable_mode(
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

pub(super) fn weights(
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
