use super::*;
use crate::sensors::SensorModel;
use nalgebra::{Matrix3, SMatrix, SVector};
use proptest::prelude::*;

const DT: f64 = 1e-3;
const L: f64 = 0.3;
const R1: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
const R2: Vector3<f64> = Vector3::new(0.0, 0.0, 0.7);

/// Eq. 11, singularity-free form: `e(θ, φ)` and its partials.
fn e_of(th: f64, ph: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (st, ct, sp, cp) = (th.sin(), th.cos(), ph.sin(), ph.cos());
    (
        Vector3::new(st * cp, sp, -ct * cp),
        Vector3::new(ct * cp, 0.0, st * cp),
        Vector3::new(-st * sp, cp, ct * sp),
    )
}

fn sensors(params: &EstimatorParams, sc: f64, st: f64, seed: u64) -> SensorModel {
    SensorModel::new(params.pulleys, params.trackers, sc, st, seed).unwrap()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The observer's series for `atan2` near the axis is libm's `atan2` to
/// a few units of the last place wherever it sums (both signs, from 1e-300
/// to the edge, `x` from 0.5 to 2), and libm's own beyond the edge, on the
/// axis's other side and at zero.
#[test]
fn the_observers_atan2_series_is_atan2() {
    use super::pendulum::{atan2_near_axis, ATAN_SERIES_MAX};
    let mut worst: f64 = 0.0;
    for i in 0..=4000 {
        let t = ATAN_SERIES_MAX * (i as f64 / 4000.0);
        for t in [t, -t, t * 1e-3, 1e-300 * (i as f64)] {
            for x in [0.5, 1.0, 0.999_999_7, 2.0] {
                let (a, b) = (atan2_near_axis(t * x, x), (t * x).atan2(x));
                let ulp = f64::EPSILON * b.abs().max(f64::MIN_POSITIVE);
                worst = worst.max((a - b).abs() / ulp);
            }
        }
    }
    assert!(worst <= 4.0, "{worst} units of the last place");
    for (y, x) in [
        (0.2, 1.0),
        (0.05, -1.0),
        (-0.3, 0.5),
        (0.0, 0.0),
        (1.0, 0.0),
    ] {
        assert_eq!(atan2_near_axis(y, x), f64::atan2(y, x), "{y}, {x}");
    }
}

#[test]
fn observer_matches_a_hand_built_pendulum_pose_and_motion() {
    let (th, ph, thd, phd) = (0.1, -0.05, 0.3, 0.2);
    let (e, et, ep) = e_of(th, ph);
    let r1 = Vector3::new(0.1, -0.2, 1.0);
    let v1 = Vector3::new(0.05, 0.02, -0.01);
    let r2 = r1 + e * L;
    let v2 = v1 + (et * thd + ep * phd) * L;
    let s = pendulum_state(&r1, &v1, &r2, &v2).unwrap();
    assert!((s.theta - th).abs() < 1e-9, "{s:?}");
    assert!((s.phi - ph).abs() < 1e-9, "{s:?}");
    assert!((s.theta_dot - thd).abs() < 1e-9, "{s:?}");
    assert!((s.phi_dot - phd).abs() < 1e-9, "{s:?}");
    // A rod 5 % long (|r2 - r1| is measured, not l): same angles, rates.
    let s2 = pendulum_state(
        &r1,
        &v1,
        &(r1 + e * L * 1.05),
        &(v1 + (et * thd + ep * phd) * L * 1.05),
    )
    .unwrap();
    assert!(
        (s2.theta - th).abs() < 1e-9 && (s2.theta_dot - thd).abs() < 1e-9,
        "{s2:?}"
    );
    // Hanging straight down, at rest: all zero.
    let z = pendulum_state(&R1, &Vector3::zeros(), &R2, &Vector3::zeros()).unwrap();
    assert_eq!(
        (z.theta, z.phi, z.theta_dot, z.phi_dot),
        (0.0, 0.0, 0.0, 0.0)
    );
    // Degenerate: rod along y, or no rod.
    let y = Vector3::new(0.0, L, 0.0);
    assert!(pendulum_state(&R1, &Vector3::zeros(), &(R1 + y), &Vector3::zeros()).is_err());
    assert!(pendulum_state(&R1, &Vector3::zeros(), &R1, &Vector3::zeros()).is_err());
}

/// Fixed-pivot spherical pendulum in the angles of eq. 11 (Lagrange):
/// `θ̈ = (2 sφ φ̇ θ̇ - (g/l) sθ) / cφ`, `φ̈ = -cφ sφ θ̇² - (g/l) cθ sφ`.
fn angle_rhs(s: [f64; 4], g: f64) -> [f64; 4] {
    let [th, ph, thd, phd] = s;
    let (st, ct, sp, cp) = (th.sin(), th.cos(), ph.sin(), ph.cos());
    [
        thd,
        phd,
        (2.0 * sp * phd * thd - g / L * st) / cp,
        -cp * sp * thd * thd - g / L * ct * sp,
    ]
}

fn rk4(s: [f64; 4], h: f64, g: f64) -> [f64; 4] {
    let add = |a: [f64; 4], b: [f64; 4], k: f64| {
        [
            a[0] + k * b[0],
            a[1] + k * b[1],
            a[2] + k * b[2],
            a[3] + k * b[3],
        ]
    };
    let k1 = angle_rhs(s, g);
    let k2 = angle_rhs(add(s, k1, h / 2.0), g);
    let k3 = angle_rhs(add(s, k2, h / 2.0), g);
    let k4 = angle_rhs(add(s, k3, h), g);
    let mut o = s;
    for i in 0..4 {
        o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    o
}

fn reflector_of(s: [f64; 4]) -> (Vector3<f64>, Vector3<f64>) {
    let (e, et, ep) = e_of(s[0], s[1]);
    (R1 + e * L, (et * s[2] + ep * s[3]) * L)
}

#[test]
fn pendulum_acceleration_is_the_spherical_pendulum() {
    // The Cartesian acceleration of the predictor equals the second
    // derivative of the angle-coordinate solution (central differences).
    let g = 9.81;
    let mut s = [0.2, -0.1, 0.5, 1.0];
    let h = 1e-4;
    for _ in 0..200 {
        let sm = rk4(s, -h, g);
        let sp = rk4(s, h, g);
        let (xm, _) = reflector_of(sm);
        let (x0, v0) = reflector_of(s);
        let (xp, _) = reflector_of(sp);
        let fd = (xp - x0 * 2.0 + xm) / (h * h);
        let a =
            pendulum_reflector_acceleration(&R1, &Vector3::zeros(), &x0, &v0, &Vector3::zeros(), g);
        // Central difference error ~ h² x⁗ / 12 ≈ 1e-8 · O(100) m/s⁴.
        assert!((fd - a).norm() < 1e-5, "{fd} vs {a}");
        s = sp;
    }
    // Hanging at rest under a vertical pivot acceleration: the reflector follows it.
    let a1 = Vector3::new(0.3, 0.0, 2.0);
    let a = pendulum_reflector_acceleration(&R1, &Vector3::zeros(), &R2, &Vector3::zeros(), &a1, g);
    assert!((a - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-15, "{a}");
}

proptest! {
    /// Noise-free measurements anywhere in a box of the workspace, with
    /// any pendulum angle up to 0.3 rad: the first fix gives the exact
    /// pose (and angles) back, from the start pose as the guess.
    #[test]
    fn noise_free_measurement_gives_the_exact_pose(x in -0.4..0.4f64, y in -0.4..0.4f64, z in 0.6..1.5f64,
                                                   th in -0.3..0.3f64, ph in -0.3..0.3f64) {
        let params = EstimatorParams::default();
        let s = sensors(&params, 0.0, 0.0, 0);
        let r1 = Vector3::new(x, y, z);
        let (e, _, _) = e_of(th, ph);
        let r2 = r1 + e * L;
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let out = est.update(&s.exact(&r1, &r2), &Vector3::zeros(), DT).unwrap();
        prop_assert!((out.connection_point - r1).norm() < 1e-9, "r1 {} vs {}", out.connection_point, r1);
        prop_assert!((out.reflector - r2).norm() < 1e-9, "r2 {} vs {}", out.reflector, r2);
        prop_assert!((out.theta - th).abs() < 1e-8 && (out.phi - ph).abs() < 1e-8);
    }

    /// Hanging still anywhere in the box: the filters then stay on the
    /// exact pose, at zero velocity, tick after tick.
    #[test]
    fn noise_free_rest_stays_exact(x in -0.4..0.4f64, y in -0.4..0.4f64, z in 0.6..1.5f64) {
        let params = EstimatorParams::default();
        let s = sensors(&params, 0.0, 0.0, 0);
        let r1 = Vector3::new(x, y, z);
        let r2 = r1 - Vector3::z() * L;
        let m = s.exact(&r1, &r2);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        for k in 0..20 {
            let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
            prop_assert!((out.connection_point - r1).norm() < 1e-9 && (out.reflector - r2).norm() < 1e-9, "tick {}", k);
            prop_assert!(out.connection_point_velocity.norm() < 1e-9 && out.reflector_velocity.norm() < 1e-9, "tick {}", k);
            prop_assert!(out.theta.abs() < 1e-9 && out.phi.abs() < 1e-9);
        }
    }
}

#[test]
fn at_rest_with_sensor_noise_the_errors_match_the_derived_bounds() {
    // σ_cable = 10 µm, σ_tracker = 5 µm, 1 kHz, at the start pose. The
    // true error covariance of the filter at rest (steady-state gain of
    // the default q's, no real process noise, per eigen-direction of
    // Σ n nᵀ) is: r1 5.64/5.64/4.96 µm, 3-D RMS 9.39 µm; r2
    // 1.49/1.49/2.68 µm, 3-D 3.41 µm; θ, φ σ = √(5.64² + 1.49²)/0.3 =
    // 19.45 µrad; θ̇, φ̇ σ = √(1.069² + 0.147²) mm/s / 0.3 m = 3.6 mrad/s.
    // With ~100 independent samples per axis in a second, the sample RMS
    // scatters by ~4 %: the bounds are ±20 %. The raw direct kinematics
    // (17.5 µm and 9.6 µm RMS) would fail them.
    let params = EstimatorParams::default();
    let mut s = sensors(&params, 10e-6, 5e-6, 11);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let (mut e1, mut e2, mut ea, mut er) = (vec![], vec![], vec![], vec![]);
    for k in 0..2000 {
        let out = est
            .update(&s.measure(&R1, &R2), &Vector3::zeros(), DT)
            .unwrap();
        if k >= 1000 {
            e1.push((out.connection_point - R1).norm());
            e2.push((out.reflector - R2).norm());
            ea.extend([out.theta, out.phi]);
            er.extend([out.theta_dot, out.phi_dot]);
        }
    }
    let (r1, r2, ra, rr) = (rms(&e1), rms(&e2), rms(&ea), rms(&er));
    eprintln!(
        "rest: r1 {:.2} µm, r2 {:.2} µm, angle {:.2} µrad, rate {:.3} mrad/s",
        r1 * 1e6,
        r2 * 1e6,
        ra * 1e6,
        rr * 1e3
    );
    assert!((7.5e-6..11.3e-6).contains(&r1), "r1 RMS {r1:e}");
    assert!((2.7e-6..4.1e-6).contains(&r2), "r2 RMS {r2:e}");
    assert!((15.5e-6..23.4e-6).contains(&ra), "angle RMS {ra:e}");
    assert!((2.9e-3..4.3e-3).contains(&rr), "rate RMS {rr:e}");
    // The filter's own covariance is an upper bound at rest (it assumes
    // process noise the plant does not have): 10.5 µm and 3.9 µm.
    let p1 = est
        .cable_filter()
        .covariance()
        .fixed_view::<3, 3>(0, 0)
        .trace()
        .sqrt();
    let p2 = est
        .tracker_filter()
        .covariance()
        .fixed_view::<3, 3>(0, 0)
        .trace()
        .sqrt();
    assert!(
        (p1 - 10.49e-6).abs() < 0.3e-6 && (p2 - 3.88e-6).abs() < 0.15e-6,
        "{p1:e} {p2:e}"
    );
}

/// Rigid translation of the hanging pendulum at 0.1 m/s from (-0.1, -0.05, 0.95).
fn cv_pose(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let v = Vector3::new(0.08, 0.05, 0.0346);
    let v = v * (0.1 / v.norm());
    let r1 = Vector3::new(-0.1, -0.05, 0.95) + v * t;
    (r1, r1 - Vector3::z() * L, v)
}

#[test]
fn constant_velocity_motion_has_no_lag() {
    // The constant-velocity model is exact here, so the steady-state lag
    // is zero. The filters start at rest (v = 0 vs 0.1 m/s, 2 σ of the
    // initial velocity spread); the initial error decays with the filter
    // poles (|z| < 0.9 per tick), so after 1 s a noise-free run is exact
    // to rounding: bound 1e-9 m.
    let params = EstimatorParams::default();
    let ideal = sensors(&params, 0.0, 0.0, 0);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..2000 {
        let (r1, r2, v) = cv_pose(k as f64 * DT);
        let out = est
            .update(&ideal.exact(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        if k >= 1000 {
            worst = worst
                .max((out.connection_point - r1).norm())
                .max((out.reflector - r2).norm())
                .max((out.connection_point_velocity - v).norm() * DT)
                .max((out.reflector_velocity - v).norm() * DT);
        }
    }
    assert!(worst < 1e-9, "noise-free error {worst:e}");

    // With noise: the mean error along the motion over the second second
    // is the lag. Its sampling σ is ~σ_axis/√100: 0.6 µm for r1, 0.2 µm
    // for r2. Bounds 2 µm and 1 µm (a filter without a velocity state
    // would lag by v/ω ≈ 0.1/300 = 330 µm); mean velocity error 0.2 mm/s.
    let mut noisy = sensors(&params, 10e-6, 5e-6, 5);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let (mut lag1, mut lag2, mut dv) = (0.0, 0.0, Vector3::zeros());
    for k in 0..2000 {
        let (r1, r2, v) = cv_pose(k as f64 * DT);
        let out = est
            .update(&noisy.measure(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        if k >= 1000 {
            let u = v.normalize();
            lag1 += (r1 - out.connection_point).dot(&u) / 1000.0;
            lag2 += (r2 - out.reflector).dot(&u) / 1000.0;
            dv += (out.connection_point_velocity - v) / 1000.0;
        }
    }
    eprintln!(
        "cv lag: r1 {:.3} µm, r2 {:.3} µm, v1 {:.4} mm/s",
        lag1 * 1e6,
        lag2 * 1e6,
        dv.norm() * 1e3
    );
    assert!(lag1.abs() < 2e-6, "r1 lag {lag1:e}");
    assert!(lag2.abs() < 1e-6, "r2 lag {lag2:e}");
    assert!(dv.norm() < 0.2e-3, "mean velocity error {dv}");
}

#[test]
fn the_acceleration_hint_removes_the_lag_of_an_accelerating_point() {
    // Cable filter alone, noise-free, 0.2 m/s² along x from rest for 0.5 s.
    // With the exact hint the model is exact: error < 1e-9 m. Without,
    // the steady lag of the discrete filter at the start pose is
    // 8.56 µm per m/s² (closed form of the error recursion): 1.71 µm;
    // the geometry changes little over the 2.5 cm travelled: ±15 %.
    let params = EstimatorParams::default();
    let geo = CableGeometry::new(params.pulleys);
    let a = Vector3::new(0.2, 0.0, 0.0);
    for hint in [true, false] {
        let mut f = CableEkf::new(params.pulleys, 10e-6, params.accel_psd_connection);
        f.initialize(&R1, &Vector3::zeros(), 0.05).unwrap();
        let mut err = Vector3::zeros();
        for k in 1..=500 {
            let t = k as f64 * DT;
            let p = R1 + a * (0.5 * t * t);
            f.predict(&if hint { a } else { Vector3::zeros() }, DT)
                .unwrap();
            f.update(&geo.cable_lengths(&p).into()).unwrap();
            err = f.position() - p;
        }
        if hint {
            assert!(err.norm() < 1e-9, "with hint: {err}");
        } else {
            assert!((-err.x - 1.71e-6).abs() < 0.26e-6, "lag {:e}", -err.x);
            assert!(err.y.abs() < 0.1e-6 && err.z.abs() < 0.3e-6, "{err}");
        }
    }
}

fn swing_run(pendulum_prediction: bool) -> (f64, f64) {
    // Fixed pivot, reflector swinging (θ0 = 0.05, φ̇0 = 0.15 rad/s: an
    // ellipse), noise-free readings, filters tuned for the `sensors`
    // noise. Max angle and rate error over 0.5-2.5 s.
    let params = EstimatorParams {
        pendulum_prediction,
        ..Default::default()
    };
    let sens = sensors(&params, 0.0, 0.0, 0);
    let mut s = [0.05, 0.0, 0.0, 0.15];
    let (r2, _) = reflector_of(s);
    let mut est = StateEstimator::new(params, R1, r2).unwrap();
    let (mut ang, mut rate): (f64, f64) = (0.0, 0.0);
    for k in 0..2500 {
        let (r2, _) = reflector_of(s);
        let out = est
            .update(&sens.exact(&R1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        if k >= 500 {
            ang = ang
                .max((out.theta - s[0]).abs())
                .max((out.phi - s[1]).abs());
            rate = rate
                .max((out.theta_dot - s[2]).abs())
                .max((out.phi_dot - s[3]).abs());
        }
        for _ in 0..10 {
            s = rk4(s, DT / 10.0, params.gravity);
        }
    }
    (ang, rate)
}

#[test]
fn pendulum_prediction_tracks_a_swinging_reflector() {
    // With the pendulum model the only model error is the prediction's
    // discretisation (acceleration held over the tick, ~jerk·dt³/6 per
    // tick ≈ 1e-10 m): bound 1 µrad and 0.2 mrad/s. Without it the
    // reflector's 0.5 m/s² swing acceleration is unmodelled: lag ≈
    // 33 µm per m/s² (module doc) → ~16 µm, ~50 µrad; bound > 20 µrad.
    let (ang, rate) = swing_run(true);
    eprintln!(
        "swing with model: {:.3} µrad, {:.4} mrad/s",
        ang * 1e6,
        rate * 1e3
    );
    assert!(ang < 1e-6 && rate < 0.2e-3, "{ang:e} rad, {rate:e} rad/s");
    let (ang, rate) = swing_run(false);
    eprintln!(
        "swing without model: {:.3} µrad, {:.4} mrad/s",
        ang * 1e6,
        rate * 1e3
    );
    assert!(ang > 20e-6, "{ang:e} rad, {rate:e} rad/s");
}

/// The literal N-row EKF update, full 6×6 Joseph congruence: reference.
fn reference_update<const N: usize>(
    anchors: &[Vector3<f64>; N],
    x: &mut SVector<f64, 6>,
    p: &mut SMatrix<f64, 6, 6>,
    ranges: &[f64; N],
    r: f64,
) {
    let mut h = SMatrix::<f64, N, 6>::zeros();
    let mut y = SVector::<f64, N>::zeros();
    let pos = x.fixed_rows::<3>(0).into_owned();
    for j in 0..N {
        let d = pos - anchors[j];
        h.fixed_view_mut::<1, 3>(j, 0)
            .copy_from(&(d / d.norm()).transpose());
        y[j] = ranges[j] - d.norm();
    }
    let rm = SMatrix::<f64, N, N>::identity() * r;
    let s = h * *p * h.transpose() + rm;
    let k = *p * h.transpose() * s.try_inverse().unwrap();
    let a = SMatrix::<f64, 6, 6>::identity() - k * h;
    *p = a * *p * a.transpose() + k * rm * k.transpose();
    *x += k * y;
}

fn compare_with_reference<const N: usize>(anchors: [Vector3<f64>; N], truth: Vector3<f64>) {
    let (sigma, q) = (10e-6, 1e-3);
    let mut f = RangeEkf::<N>::new(anchors, sigma, q);
    // A start with correlated, non-trivial covariance: a few steps of
    // an off-truth, moving state.
    f.initialize(
        &(truth + Vector3::new(3e-5, -2e-5, 1e-5)),
        &Vector3::new(0.01, 0.0, -0.02),
        0.05,
    )
    .unwrap();
    let mut x = SVector::<f64, 6>::zeros();
    x.fixed_rows_mut::<3>(0).copy_from(&f.position());
    x.fixed_rows_mut::<3>(3).copy_from(&f.velocity());
    let mut p = f.covariance();
    let fm = {
        let mut m = SMatrix::<f64, 6, 6>::identity();
        m.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * DT));
        m
    };
    let qm = {
        let mut m = SMatrix::<f64, 6, 6>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * q * DT.powi(3) / 3.0));
        m.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * q * DT.powi(2) / 2.0));
        m.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(Matrix3::identity() * q * DT.powi(2) / 2.0));
        m.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * q * DT));
        m
    };
    let acc = Vector3::new(0.1, -0.2, 0.05);
    for k in 0..20 {
        let t = (k + 1) as f64 * DT;
        let ranges: [f64; N] = anchors.map(|a| {
            (truth + Vector3::new(0.01, 0.0, -0.02) * t - a).norm() + 3e-6 * (k as f64).sin()
        });
        f.predict(&acc, DT).unwrap();
        f.update(&ranges).unwrap();
        let mut u = SVector::<f64, 6>::zeros();
        u.fixed_rows_mut::<3>(0).copy_from(&(acc * (0.5 * DT * DT)));
        u.fixed_rows_mut::<3>(3).copy_from(&(acc * DT));
        x = fm * x + u;
        p = fm * p * fm.transpose() + qm;
        reference_update(&anchors, &mut x, &mut p, &ranges, sigma * sigma);
        let dx = (f.position() - x.fixed_rows::<3>(0)).norm();
        let dv = (f.velocity() - x.fixed_rows::<3>(3)).norm();
        let dp = (f.covariance() - p).abs().max() / p.abs().max();
        assert!(
            dx < 1e-13 && dv < 1e-11 && dp < 1e-9,
            "N={N} tick {k}: dx {dx:e} dv {dv:e} dP {dp:e}"
        );
    }
}

#[test]
fn reduced_update_equals_the_literal_n_row_joseph_ekf() {
    let params = EstimatorParams::default();
    compare_with_reference(params.pulleys, Vector3::new(0.1, -0.2, 0.9));
    compare_with_reference(params.trackers, Vector3::new(0.1, -0.2, 0.6));
}

#[test]
fn ideal_sensors_keep_the_covariance_symmetric_positive_definite() {
    // σ = 0 (floored at 1 nm) over 10 s of a 0.2 m circle at 1 rad/s:
    // the dynamic range of P is ~1e12; P must stay exactly symmetric and
    // positive definite. With R this small the gain on the position is
    // 1 - R/P_pp,pred ≈ 1 - 1e-18/1e-14, so an unmodelled acceleration
    // (0.2 m/s² centripetal, unhinted; for r2 also the pendulum model,
    // which a rigidly carried reflector violates) leaves an error of
    // ~1e-4 · a dt²/2 = 1e-11 m. Bound 1e-10 m after the first ticks (the
    // first is off by 1.5e-8 m: it starts at rest, the truth at 0.2 m/s).
    let params = EstimatorParams {
        sigma_cable: 0.0,
        sigma_tracker: 0.0,
        ..Default::default()
    };
    let s = sensors(&params, 0.0, 0.0, 0);
    let pose = |t: f64| {
        let r1 = R1 + Vector3::new(0.2 * t.cos() - 0.2, 0.2 * t.sin(), 0.0);
        (r1, r1 - Vector3::z() * L)
    };
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..10_000 {
        let (r1, r2) = pose(k as f64 * DT);
        let out = est
            .update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        if k >= 10 {
            worst = worst
                .max((out.connection_point - r1).norm())
                .max((out.reflector - r2).norm());
        }
    }
    assert!(worst < 1e-10, "{worst:e}");
    for p in [
        est.cable_filter().covariance(),
        est.tracker_filter().covariance(),
    ] {
        assert_eq!(p, p.transpose());
        let ev = p.symmetric_eigenvalues();
        assert!(ev.min() > 0.0, "{ev}");
        assert!(
            ev.max() / ev.min() > 1e9,
            "dynamic range {:e}",
            ev.max() / ev.min()
        );
    }
}

#[test]
fn non_finite_input_is_refused_and_leaves_the_state_untouched() {
    let params = EstimatorParams::default();
    let mut s = sensors(&params, 10e-6, 5e-6, 3);
    let ms: Vec<_> = (0..50).map(|_| s.measure(&R1, &R2)).collect();
    let mut a = StateEstimator::new(params, R1, R2).unwrap();
    let mut b = StateEstimator::new(params, R1, R2).unwrap();
    for (k, m) in ms.iter().enumerate() {
        if k == 20 {
            let mut bad = *m;
            bad.tracker_paths[2] = f64::NAN;
            let before = (*b.last().unwrap(), b.cable_filter().covariance());
            let err = b.update(&bad, &Vector3::zeros(), DT).unwrap_err();
            assert!(
                matches!(err, EstimatorError::NonFiniteMeasurement { which: "tracker path", index: 2, value } if value.is_nan()),
                "{err}"
            );
            let mut bad = *m;
            bad.cable_lengths[0] = f64::INFINITY;
            assert!(matches!(
                b.update(&bad, &Vector3::zeros(), DT),
                Err(EstimatorError::NonFiniteMeasurement {
                    which: "cable length",
                    index: 0,
                    ..
                })
            ));
            assert!(matches!(
                b.update(m, &Vector3::new(f64::NAN, 0.0, 0.0), DT),
                Err(EstimatorError::NonFiniteAcceleration(_))
            ));
            assert!(matches!(
                b.update(m, &Vector3::zeros(), 0.0),
                Err(EstimatorError::InvalidTimeStep(_))
            ));
            assert!(matches!(
                b.update(m, &Vector3::zeros(), f64::NAN),
                Err(EstimatorError::InvalidTimeStep(_))
            ));
            assert_eq!((*b.last().unwrap(), b.cable_filter().covariance()), before);
        }
        let ea = a.update(m, &Vector3::zeros(), DT).unwrap();
        let eb = b.update(m, &Vector3::zeros(), DT).unwrap();
        assert_eq!(ea, eb, "tick {k}");
    }
    // Also before the first fix.
    let mut c = StateEstimator::new(params, R1, R2).unwrap();
    let mut bad = ms[0];
    bad.cable_lengths[1] = f64::NAN;
    assert!(c.update(&bad, &Vector3::zeros(), DT).is_err());
    assert!(c.last().is_none());
}

/// A period that fails late, after its bookkeeping has moved, changes
/// nothing either: two encoders and two trackers are ridden on the
/// prediction until the limit, and in the period that gives up an encoder
/// repeats its last reading bit for bit (counted towards a stuck sensor
/// before the error).
#[test]
fn a_period_that_fails_late_changes_nothing() {
    let params = EstimatorParams::default();
    let mut s = sensors(&params, 10e-6, 5e-6, 4);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let zero = Vector3::zeros();
    for _ in 0..50 {
        est.update(&s.measure(&R1, &R2), &zero, DT).unwrap();
    }
    let few = |trackers| Validity {
        cables: [true, true, false],
        trackers,
    };
    let mut last = None;
    for _ in 0..BLIND_LIMIT_PERIODS {
        let m = Measurement {
            valid: few([true, true, false, false]),
            ..s.measure(&R1, &R2)
        };
        est.update(&m, &zero, DT).unwrap();
        last = Some(m);
    }
    let kept = est.clone();
    let mut m = Measurement {
        valid: few([true, true, false, false]),
        ..s.measure(&R1, &R2)
    };
    m.cable_lengths[0] = last.unwrap().cable_lengths[0];
    let err = est.update(&m, &zero, DT).unwrap_err();
    assert!(matches!(err, EstimatorError::TooFewSensors { .. }), "{err}");
    assert_eq!(est.ledger, kept.ledger);
    assert_eq!(est.last(), kept.last());
    assert_eq!(est.tracker_had_beam, kept.tracker_had_beam);
    assert_eq!(est.blind_periods, kept.blind_periods);
}

#[test]
fn reset_starts_again_from_the_next_measurement() {
    let params = EstimatorParams::default();
    let s = sensors(&params, 0.0, 0.0, 0);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    for k in 0..100 {
        let (r1, r2, _) = cv_pose(k as f64 * DT);
        est.update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
    }
    assert!(est.last().unwrap().connection_point_velocity.norm() > 0.09);
    // Jump elsewhere: after a reset the first estimate is the fix, at rest.
    let (r1, r2) = (Vector3::new(0.3, 0.2, 0.8), Vector3::new(0.3, 0.2, 0.5));
    est.reset(
        Vector3::new(0.25, 0.25, 0.85),
        Vector3::new(0.25, 0.25, 0.55),
    );
    assert!(est.last().is_none());
    let out = est
        .update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
        .unwrap();
    assert!(
        (out.connection_point - r1).norm() < 1e-12 && (out.reflector - r2).norm() < 1e-12,
        "{out:?}"
    );
    assert_eq!(out.connection_point_velocity, Vector3::zeros());
    assert_eq!(out.reflector_velocity, Vector3::zeros());
}

#[test]
fn a_fix_on_the_wrong_side_of_the_tracker_plane_is_refused() {
    // All trackers at z = 0: the reflector's mirror image below the plane
    // has the same path lengths. A guess below the plane finds it, the rod
    // length check refuses it, and the trackers seeded plumb below the
    // encoders' fix find the reflector.
    let params = EstimatorParams::default();
    let s = sensors(&params, 0.0, 0.0, 0);
    let below = Vector3::new(0.0, 0.0, -0.5);
    let mut est = StateEstimator::new(params, R1, below).unwrap();
    let out = est
        .update(&s.exact(&R1, &R2), &Vector3::zeros(), DT)
        .unwrap();
    assert!((out.reflector - R2).norm() < 1e-9, "{out:?}");
    // A reflector 0.6 m below the connection point, not a rod's length:
    // the guess finds its mirror (|r2 - r1| = 1.4 m), the plumb seed the
    // reflector 0.6 m off; both are refused, the guess's told.
    let far = R1 - Vector3::new(0.0, 0.0, 0.6);
    let mut est = StateEstimator::new(params, R1, below).unwrap();
    let err = est
        .update(&s.exact(&R1, &far), &Vector3::zeros(), DT)
        .unwrap_err();
    assert!(
        matches!(
            err,
            EstimatorError::DirectKinematics {
                sensor: "laser trackers",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("1.4000"), "{err}");
    assert!(est.last().is_none());
}

#[test]
fn range_direct_kinematics_matches_the_cable_robots() {
    let params = EstimatorParams::default();
    let geo = CableGeometry::new(params.pulleys);
    let p = Vector3::new(0.2, -0.1, 0.8);
    let l = geo.cable_lengths(&p);
    let a = range_direct_kinematics(&params.pulleys, &l.into(), &R1).unwrap();
    let b = geo.direct_kinematics(&l, &R1).unwrap();
    assert!((a - p).norm() < 1e-12 && (b - p).norm() < 1e-12, "{a} {b}");
    // Four trackers, inconsistent ranges (1 mm on one): the least-squares
    // point, whose residuals are orthogonal to the Jacobian's columns.
    let q = Vector3::new(0.1, 0.2, 0.6);
    let mut rng: [f64; 4] = params.trackers.map(|t| (q - t).norm());
    rng[1] += 1e-3;
    let x = range_direct_kinematics(&params.trackers, &rng, &R2).unwrap();
    let mut jtr = Vector3::zeros();
    for (t, r) in params.trackers.iter().zip(rng) {
        jtr += (x - t).normalize() * ((x - t).norm() - r);
    }
    assert!(
        jtr.norm() < 1e-14 && (x - q).norm() > 1e-4 && (x - q).norm() < 2e-3,
        "{jtr} {x}"
    );
    // An anchor as the guess, or no convergence: None, no panic.
    assert!(range_direct_kinematics(&params.trackers, &rng, &params.trackers[0]).is_none());
    assert!(range_direct_kinematics(&params.trackers, &[f64::NAN; 4], &R2).is_none());
}

#[test]
fn nis_flags_an_outlier() {
    let params = EstimatorParams::default();
    let mut s = sensors(&params, 10e-6, 5e-6, 9);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let mut max_nis: f64 = 0.0;
    for _ in 0..1000 {
        est.update(&s.measure(&R1, &R2), &Vector3::zeros(), DT)
            .unwrap();
        max_nis = max_nis.max(est.tracker_filter().last_nis());
    }
    // χ²(4) exceeds 25 with probability 5e-5; the filter's S is
    // pessimistic at rest, so 1000 ticks stay below.
    assert!(max_nis < 25.0, "{max_nis}");
    let mut m = s.measure(&R1, &R2);
    m.tracker_paths[3] += 100e-6; // a 20 σ jump of one beam
    est.update(&m, &Vector3::zeros(), DT).unwrap();
    assert!(
        est.tracker_filter().last_nis() > 200.0,
        "{}",
        est.tracker_filter().last_nis()
    );
}

#[test]
fn invalid_parameters_are_named() {
    let p = EstimatorParams {
        accel_psd_reflector: 0.0,
        ..Default::default()
    };
    let e = StateEstimator::new(p, R1, R2).unwrap_err();
    assert!(
        matches!(
            e,
            EstimatorError::InvalidParameter {
                name: "accel_psd_reflector",
                ..
            }
        ),
        "{e}"
    );
    let p = EstimatorParams {
        sigma_cable: -1e-6,
        ..Default::default()
    };
    let e = StateEstimator::new(p, R1, R2).unwrap_err();
    assert!(
        matches!(
            e,
            EstimatorError::InvalidParameter {
                name: "sigma_cable",
                ..
            }
        ),
        "{e}"
    );
    let mut p = EstimatorParams::default();
    p.trackers[1].x = f64::NAN;
    assert!(StateEstimator::new(p, R1, R2).is_err());
    assert!(EstimatorParams::default().validate().is_ok());
}

/// A filter near `truth` with a spread covariance, as after some periods.
fn primed<const N: usize>(anchors: [Vector3<f64>; N], truth: Vector3<f64>) -> RangeEkf<N> {
    let mut f = RangeEkf::new(anchors, 1e-5, 1e-3);
    f.initialize(
        &(truth + Vector3::new(2e-5, -1e-5, 3e-5)),
        &Vector3::new(0.01, 0.0, -0.02),
        0.05,
    )
    .unwrap();
    f.predict(&Vector3::zeros(), 0.01).unwrap();
    f
}

fn state_of<const N: usize>(f: &RangeEkf<N>) -> (SVector<f64, 6>, SMatrix<f64, 6, 6>) {
    let mut x = SVector::<f64, 6>::zeros();
    x.fixed_rows_mut::<3>(0).copy_from(&f.position());
    x.fixed_rows_mut::<3>(3).copy_from(&f.velocity());
    (x, f.covariance())
}

/// Three of four trackers (the reduced update) and two of four (one
/// scalar update after the other) give the literal EKF of those rows.
#[test]
fn a_subset_of_rows_is_the_literal_ekf_of_those_rows() {
    let anchors = crate::sensors::default_trackers();
    let truth = Vector3::new(0.12, -0.07, 0.74);
    let ranges = anchors.map(|a| (truth - a).norm());
    for rows in [[true, false, true, true], [false, true, false, true]] {
        let mut f = primed(anchors, truth);
        let (mut x, mut p) = state_of(&f);
        f.update_rows(&ranges, &rows).unwrap();
        let idx: Vec<usize> = (0..4).filter(|&j| rows[j]).collect();
        match idx.as_slice() {
            [a, b, c] => reference_update(
                &[anchors[*a], anchors[*b], anchors[*c]],
                &mut x,
                &mut p,
                &[ranges[*a], ranges[*b], ranges[*c]],
                1e-10,
            ),
            [a, b] => {
                // One row after the other, as the filter does them.
                reference_update(&[anchors[*a]], &mut x, &mut p, &[ranges[*a]], 1e-10);
                reference_update(&[anchors[*b]], &mut x, &mut p, &[ranges[*b]], 1e-10);
            }
            _ => unreachable!(),
        }
        let (fx, fp) = state_of(&f);
        assert!((fx - x).norm() < 1e-12, "{rows:?}: state {fx} vs {x}");
        assert!((fp - p).norm() < 1e-12 * p.norm(), "{rows:?}: covariance");
    }
}

/// A 5 mm jump on one tracker for one sample is refused (and said so);
/// the estimate moves by less than 50 µm from the one the clean sample
/// gives, and the next sample is used again.
#[test]
fn an_outlier_is_refused_and_barely_moves_the_estimate() {
    let params = EstimatorParams::default();
    let mut noisy = sensors(&params, 10e-6, 5e-6, 11);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    for _ in 0..500 {
        est.update(&noisy.measure(&R1, &R2), &Vector3::zeros(), DT)
            .unwrap();
    }
    assert_eq!(est.health(), SensorHealth::ALL_OK);
    let clean = noisy.measure(&R1, &R2);
    let mut bad = clean;
    bad.tracker_paths[1] += 5e-3;
    let mut twin = est.clone();
    let a = est.update(&bad, &Vector3::zeros(), DT).unwrap();
    let b = twin.update(&clean, &Vector3::zeros(), DT).unwrap();
    assert_eq!(est.health().trackers[1], SensorState::Rejected);
    assert!(est.health().degraded);
    let shift = (a.reflector - b.reflector).norm();
    assert!(shift < 50e-6, "moved {shift:e} m");
    est.update(&noisy.measure(&R1, &R2), &Vector3::zeros(), DT)
        .unwrap();
    assert_eq!(est.health(), SensorHealth::ALL_OK);
}

/// One tracker without its beam during a move: set aside, said so, and
/// the three others keep the reflector within 0.3 mm (here within 20 µm).
/// All four without beam and no encoder either (a lost frame) for 0.1 s:
/// the reflector rides on the prediction, within 0.5 mm.
#[test]
fn missing_readings_are_set_aside_and_the_estimate_rides_through() {
    let params = EstimatorParams::default();
    let mut noisy = sensors(&params, 10e-6, 5e-6, 3);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..3000 {
        let (r1, r2, _) = cv_pose(k as f64 * DT);
        let mut m = noisy.measure(&r1, &r2);
        if (1000..2000).contains(&k) {
            m.valid.trackers[2] = false;
            m.tracker_paths[2] = f64::NAN;
        }
        if (2500..2600).contains(&k) {
            m.valid = crate::sensors::Validity::NONE;
        }
        let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
        if k == 1500 {
            let h = est.health();
            assert_eq!(h.trackers[2], SensorState::NoBeam);
            assert!(h.degraded && h.encoders == [SensorState::Ok; 3]);
        }
        if k == 2550 {
            let h = est.health();
            assert_eq!(h.trackers, [SensorState::NoBeam; 4]);
            assert_eq!(h.encoders, [SensorState::Missing; 3]);
        }
        if k >= 500 {
            let bound = if (2500..2700).contains(&k) {
                5e-4
            } else {
                2e-5
            };
            let e = (out.reflector - r2).norm();
            assert!(e < bound, "tick {k}: reflector off by {e:e} m");
            worst = worst.max(e);
        }
    }
    assert_eq!(est.health(), SensorHealth::ALL_OK);
    assert!(worst > 0.0);
}

/// An encoder that sticks while the robot moves is refused within a few
/// periods; the rod (from the reflector the trackers fix) stands in for
/// it and keeps the connection point within 0.5 mm; once it reads again
/// it is used again.
#[test]
fn a_stuck_encoder_in_motion_is_refused_and_the_rod_stands_in() {
    let params = EstimatorParams::default();
    let mut noisy = sensors(&params, 10e-6, 5e-6, 8);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let mut held = None;
    let mut refused_at = None;
    for k in 0..2500 {
        let (r1, r2, _) = cv_pose(k as f64 * DT);
        let mut m = noisy.measure(&r1, &r2);
        if (1000..2000).contains(&k) {
            m.cable_lengths[0] = *held.get_or_insert(m.cable_lengths[0]);
        }
        let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
        if est.health().encoders[0] == SensorState::Rejected && refused_at.is_none() {
            refused_at = Some(k);
        }
        if k >= 500 {
            let e = (out.connection_point - r1).norm();
            assert!(e < 5e-4, "tick {k}: connection point off by {e:e} m");
        }
        if (1010..2000).contains(&k) {
            assert_eq!(est.health().encoders[0], SensorState::Rejected, "tick {k}");
        }
    }
    let at = refused_at.expect("refused");
    assert!(
        (1000..=1000 + STUCK_PERIODS as usize + 1).contains(&at),
        "at {at}"
    );
    assert_eq!(est.health(), SensorHealth::ALL_OK);
}

/// Interferometer trackers: one whose beam returns 3 mm off (its count
/// lost) is re-referenced while the three others fix the reflector: it
/// rejoins after REJOIN_PERIODS without a jump in the estimate, and is used
/// again with its new reference. With absolute trackers the same return is
/// refused as an outlier instead.
#[test]
fn a_returning_interferometer_is_re_referenced_without_a_jump() {
    for interferometer in [true, false] {
        let params = EstimatorParams {
            rereference_trackers: interferometer,
            ..EstimatorParams::default()
        };
        let mut noisy = sensors(&params, 10e-6, 5e-6, 21);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..3000 {
            let (r1, r2, _) = cv_pose(k as f64 * DT);
            let mut m = noisy.measure(&r1, &r2);
            if (1000..1500).contains(&k) {
                m.valid.trackers[3] = false;
            } else if k >= 1500 {
                m.tracker_paths[3] += 3e-3;
            }
            let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
            if k >= 500 {
                worst = worst.max((out.reflector - r2).norm());
            }
            let state = est.health().trackers[3];
            match (interferometer, k) {
                (true, 1500..=1998) => assert_eq!(state, SensorState::Rejoining, "tick {k}"),
                (true, 2100..) => assert_eq!(state, SensorState::Ok, "tick {k}"),
                (false, 1500..) => assert_eq!(state, SensorState::Rejected, "tick {k}"),
                _ => {}
            }
        }
        assert!(
            worst < 2e-5,
            "interferometer {interferometer}: off by {worst:e} m"
        );
    }
}

/// All four interferometers lose their beam for 2 s while the pendulum
/// swings (±4 mrad, ±1.2 mm at the reflector: never the plumb line a
/// refinement at rest would wait for) and come back 1-4 mm off: referenced
/// to the prediction, then refined by fitting the trackers' positions to
/// the pendulum's equation about the cables' connection point, the
/// estimate is back to its noise (under 5 µm RMS) 1 s after the return.
#[test]
fn blind_interferometers_are_refined_while_the_pendulum_swings() {
    let params = EstimatorParams {
        rereference_trackers: true,
        ..EstimatorParams::default()
    };
    let mut noisy = sensors(&params, 10e-6, 5e-6, 33);
    let mut est = StateEstimator::new(params, R1, R2).unwrap();
    let w = (params.gravity / L).sqrt();
    let pose = |t: f64| {
        let (th, ph) = (4e-3 * (w * t).cos(), 3e-3 * (w * t).sin());
        (R1, R1 + e_of(th, ph).0 * L)
    };
    let off = [1e-3, -2e-3, 3e-3, -4e-3];
    let mut at_return = 0.0f64;
    let mut after = Vec::new();
    for k in 0..6000 {
        let (r1, r2) = pose(k as f64 * DT);
        let mut m = noisy.measure(&r1, &r2);
        if (1000..3000).contains(&k) {
            m.valid.trackers = [false; 4];
        } else if k >= 3000 {
            for (p, o) in m.tracker_paths.iter_mut().zip(off) {
                *p += o;
            }
        }
        let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
        let e = (out.reflector - r2).norm();
        if (3000..3050).contains(&k) {
            at_return = at_return.max(e);
        }
        if k >= 4000 {
            after.push(e);
        }
    }
    // The noise's own error: about 3.4 µm RMS (the module doc's table).
    let after = rms(&after);
    assert!(after < 5e-6, "1 s after the return: off by {after:e} m RMS");
    assert!(
        at_return > 3.0 * after,
        "the return was off by {at_return:e} m, then {after:e} m RMS"
    );
}

/// The steady-state update is the full update once the covariance has
/// stopped changing: from rest under the `sensors` noise each filter,
/// stepped with the steady state kept, agrees with a copy stepped with
/// full updates (position to 1e-8 m, velocity to 1e-6 m/s, covariance
/// and NIS to 1e-3 of themselves); it is used only while its conditions hold (every range, the
/// point within STEADY_MOVE_M, at most STEADY_PERIODS updates, one
/// prediction since the last update), and a full update takes over when
/// one fails.
#[test]
fn the_steady_state_gain_is_the_full_updates_at_rest() {
    fn run<const N: usize>(anchors: [Vector3<f64>; N], p: Vector3<f64>, sigma: f64, q: f64) {
        let mut rng = SensorModel::new(
            [Vector3::new(1.0, 0.0, 2.0); 3],
            [Vector3::new(1.0, 0.0, 2.0); 4],
            1.0,
            1.0,
            5,
        )
        .unwrap();
        let mut noise = move || {
            rng.measure(&Vector3::zeros(), &Vector3::zeros())
                .tracker_paths[0]
                - Vector3::new(1.0, 0.0, 2.0).norm()
        };
        let mut f = RangeEkf::new(anchors, sigma, q);
        f.initialize(&p, &Vector3::zeros(), 0.01).unwrap();
        let mut st = Steady::NONE;
        let mut full = f;
        let (mut steady_used, mut full_after) = (0, 0);
        let (mut worst_p, mut worst_v) = (0.0f64, 0.0f64);
        let rows = [true; N];
        for k in 0..2000 {
            let ranges: [f64; N] =
                std::array::from_fn(|j| (p - anchors[j]).norm() + sigma * noise());
            let zero = Vector3::zeros();
            f.predict(&zero, DT).unwrap();
            st.predicted(DT);
            full.predict(&zero, DT).unwrap();
            let lines = f.lines();
            let nis = match f.update_steady(&ranges, &lines, &mut st) {
                Some(nis) => {
                    steady_used += 1;
                    nis
                }
                None => {
                    if steady_used > 0 {
                        full_after += 1;
                    }
                    f.update_rows_along(&ranges, &rows, &lines, Some(&mut st))
                        .unwrap()
                }
            };
            let nis_full = full.update(&ranges).unwrap();
            if k > 200 {
                worst_p = worst_p.max((f.position() - full.position()).norm());
                worst_v = worst_v.max((f.velocity() - full.velocity()).norm());
                let (a, b) = (f.covariance(), full.covariance());
                assert!((a - b).amax() < 1e-3 * b.amax(), "{k}: {a} {b}");
                assert!(
                    (nis - nis_full).abs() < 1e-3 * nis_full.max(1.0),
                    "{k}: {nis} {nis_full}"
                );
            }
        }
        // A thousandth of the filters' own σ (9.4 µm, 3.4 µm; about
        // 1 mm/s) at most: the gain of up to STEADY_PERIODS ago differs
        // from the fresh one by STEADY_TOLERANCE or so.
        assert!(
            worst_p < 1e-8 && worst_v < 1e-6,
            "{worst_p:e} m, {worst_v:e} m/s"
        );
        // Used nearly every period once converged, made again every
        // STEADY_PERIODS.
        assert!(steady_used > 1500, "{steady_used}");
        assert!(full_after >= 1500 / STEADY_PERIODS as usize, "{full_after}");
        // Full updates with every range until the gain is made again, then
        // one prediction: the steady gain applies.
        let ranges: [f64; N] = std::array::from_fn(|j| (p - anchors[j]).norm());
        let zero = Vector3::zeros();
        let settle = |f: &mut RangeEkf<N>, st: &mut Steady<N>| {
            for _ in 0..50 {
                f.predict(&zero, DT).unwrap();
                st.predicted(DT);
                f.update_rows_along(&ranges, &[true; N], &f.lines(), Some(st))
                    .unwrap();
            }
            f.predict(&zero, DT).unwrap();
            st.predicted(DT);
        };
        settle(&mut f, &mut st);
        let (f0, st0) = (f, st);
        assert!(f.update_steady(&ranges, &f.lines(), &mut st).is_some());
        // A range missing: a full update, after which the steady gain does
        // not apply (the chain starts again).
        let (mut f, mut st) = (f0, st0);
        let mut rows = [true; N];
        rows[0] = false;
        f.update_rows_along(&ranges, &rows, &f.lines(), Some(&mut st))
            .unwrap();
        f.predict(&zero, DT).unwrap();
        st.predicted(DT);
        assert!(f.update_steady(&ranges, &f.lines(), &mut st).is_none());
        // Two predictions without an update between (a period without
        // readings): not the steady state's.
        let (mut f, mut st) = (f0, st0);
        f.predict(&zero, DT).unwrap();
        st.predicted(DT);
        assert!(f.update_steady(&ranges, &f.lines(), &mut st).is_none());
        // Moved beyond STEADY_MOVE_M since the gain was made: not used.
        let (mut f, mut st) = (f0, st0);
        f.predict(&Vector3::new(1e3, 0.0, 0.0), DT).unwrap();
        st.predicted(DT);
        assert!((f.position() - p).norm() > STEADY_MOVE_M);
        assert!(f.update_steady(&ranges, &f.lines(), &mut st).is_none());
        // Used STEADY_PERIODS times, then a full update makes it again.
        let (mut f, mut st) = (f0, st0);
        for k in 0..=STEADY_PERIODS {
            let used = f.update_steady(&ranges, &f.lines(), &mut st).is_some();
            assert_eq!(used, k < STEADY_PERIODS, "{k}");
            if !used {
                f.update_rows_along(&ranges, &[true; N], &f.lines(), Some(&mut st))
                    .unwrap();
            }
            f.predict(&zero, DT).unwrap();
            st.predicted(DT);
        }
        assert!(f.update_steady(&ranges, &f.lines(), &mut st).is_some());
    }
    let params = EstimatorParams::default();
    run(params.pulleys, R1, 10e-6, params.accel_psd_connection);
    run(params.trackers, R2, 5e-6, params.accel_psd_reflector);
}

/// The steady-state test's relative change, written out on the arrays, is
/// nalgebra's `(a − b).amax() / a.amax()` to the bit: on random matrices
/// of mixed signs and scales, with entries equal, zero, infinite or NaN,
/// and for a zero `a` (`INFINITY`).
#[test]
fn the_steady_tests_relative_change_is_nalgebras() {
    let old = |a: &Matrix3<f64>, b: &Matrix3<f64>| {
        let scale = a.amax();
        if scale > 0.0 {
            (a - b).amax() / scale
        } else {
            f64::INFINITY
        }
    };
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let specials = [
        0.0,
        -0.0,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        1e-300,
    ];
    for case in 0..20_000 {
        let mut entry = |_, _| {
            let r = next();
            if r % 13 == 0 && case % 3 == 0 {
                specials[(r >> 8) as usize % specials.len()]
            } else {
                let mant = (r >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                mant * 10f64.powi(((r >> 4) % 24) as i32 - 16)
            }
        };
        let a = Matrix3::from_fn(&mut entry);
        let mut b = Matrix3::from_fn(&mut entry);
        if case % 5 == 0 {
            // Some entries unchanged, as between two converged updates.
            b[(1, 1)] = a[(1, 1)];
            b[(0, 2)] = a[(0, 2)];
        }
        let a = if case % 997 == 0 { Matrix3::zeros() } else { a };
        let (x, y) = (old(&a, &b), range::rel_change(&a, &b));
        assert!(
            x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
            "{a} {b}: {x} against {y}"
        );
    }
}

/// An estimator on a model whose pulleys and zeros are millimetres off is
/// carried over to one of the cell's own (a calibration's geometry given
/// to the loop): the connection point moves to where the new model puts
/// the same encoders' ranges, the reflector and both velocities stay, and
/// the next period is an ordinary update, one without a frame included,
/// which a start again (a first fix of every reading) refuses.
#[test]
fn an_estimate_is_carried_over_to_another_model() {
    let truth = EstimatorParams {
        cable_offsets: [1e-3, -0.5e-3, 0.8e-3],
        ..EstimatorParams::default()
    };
    let s = sensors(&truth, 0.0, 0.0, 0).with_cable_offsets(truth.cable_offsets);
    let off = Vector3::new(3e-3, -2e-3, 4e-3);
    let wrong = EstimatorParams {
        pulleys: truth.pulleys.map(|p| p + off),
        cable_offsets: [0.0; 3],
        ..truth
    };
    let mut old = StateEstimator::new(wrong, R1, R2).unwrap();
    let mut last = None;
    for k in 0..500 {
        let (r1, r2, _) = cv_pose(k as f64 * DT);
        last = Some(
            old.update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
                .unwrap(),
        );
    }
    let was = last.unwrap();
    let (r1, r2, _) = cv_pose(499.0 * DT);
    assert!((was.connection_point - r1).norm() > 1e-3, "{was:?}");
    let mut new = StateEstimator::new(truth, R1, R2).unwrap();
    new.carry_over(&old).unwrap();
    let c = new.cable_filter();
    assert!(
        (c.position() - r1).norm() < 1e-6,
        "{:?} {r1:?}",
        c.position()
    );
    assert_eq!(c.velocity(), old.cable_filter().velocity());
    assert_eq!(c.anchors(), &truth.pulleys);
    assert_eq!(
        new.tracker_filter().position(),
        old.tracker_filter().position()
    );
    // (the wrong model's connection point bends the pendulum's prediction
    // a little: the reflector is the trackers' to within micrometres)
    let e2 = (new.tracker_filter().position() - r2).norm();
    assert!(e2 < 1e-5, "{e2:e}");
    // A period without a frame rides on: a start again is refused there.
    let none = Measurement {
        valid: crate::sensors::Validity::NONE,
        ..s.exact(&r1, &r2)
    };
    let mut fresh = StateEstimator::new(truth, R1, R2).unwrap();
    assert!(fresh.update(&none, &Vector3::zeros(), DT).is_err());
    let out = new.update(&none, &Vector3::zeros(), DT).unwrap();
    assert!(out.connection_point_velocity.norm() > 0.09, "{out:?}");
    for k in 501..700 {
        let (r1, r2, _) = cv_pose(k as f64 * DT);
        let out = new
            .update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        assert!(
            (out.connection_point - r1).norm() < 1e-5,
            "tick {k}: {out:?}"
        );
    }
    // Nothing to carry from an estimator with no fix: refused, unchanged.
    let mut other = StateEstimator::new(truth, R1, R2).unwrap();
    assert!(other.carry_over(&fresh).is_err());
    assert!(other.last().is_none());
}
