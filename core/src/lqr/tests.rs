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
