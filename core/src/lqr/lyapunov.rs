//! The Lyapunov equation `A X + X Aᵀ + Q = 0` in Kronecker form.

use nalgebra::DMatrix;

use super::*;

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
