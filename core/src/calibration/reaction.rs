//! The masses from the swing's momentum: the cable forces against the two
//! bodies' accelerations, no controller in the model.
//!
//! Whatever the controller commanded, Newton holds for the whole robot
//! (the connection point `m1` and the reflector `m2`, the rod's pull being
//! internal):
//!
//! ```text
//! Σ_i T_i u_i = m1 (r̈1 − g) + m2 (r̈2 − g)
//! ```
//!
//! with `T_i` the cable tensions, `u_i` the unit vector from `r1` to pulley
//! `i`, `g` the gravity vector. During a swing the reflector's acceleration
//! (the pendulum's, `ω² A` sideways) and the connection point's (the
//! step, and how the loop holds it against the pivot's reaction) are large
//! and differ in shape, so `m1` and `m2` are told apart; at rest only their
//! sum is seen. The equation is linear in the masses, so the fit is linear
//! least squares with no start value and no local minima.
//!
//! What goes in, per period of the plant's own clock (the readings' time:
//! a cell behind a link runs a period more or fewer than the loop now and
//! then, and the record is laid out on its periods first, the loop's
//! command held over a period the loop did not read): `r1` from the encoders through the
//! statics' pulleys and zeros (the direct kinematics of the cables), `r2`
//! from the four trackers, the tensions as the commanded forces through the
//! drives' first-order lag (`sensors.force_lag_s`), the readings aligned to
//! the forces by the sensors' delay (`sensors.delay_periods` and the
//! period the sample is taken after); a hole of up to [`FILL_MAX`]
//! periods without readings (a link's late or lost frame) is filled by
//! linear interpolation between its neighbours. Every signal is smoothed by the same
//! Gaussian kernel ([`KERNEL_S`]) and the positions differentiated twice
//! after it: a linear filter applied to both sides keeps the equation true,
//! and the encoders' and trackers' noise, twice differentiated, is then
//! small against the accelerations (no errors-in-variables bias). A
//! constant force `b` (3 unknowns) takes what the statics' pulleys leave.
//!
//! The drums' friction is what is left between the motor force and the
//! tension, and where the model's drums have friction (`realistic`) it is
//! handled as the winch model has it: a drum **held** by static friction
//! holds any force up to its breakaway along its cable, which nothing
//! measures, so wherever a cable's speed (its encoder's, over
//! [`STUCK_KERNEL_S`]) falls below [`STUCK_M_PER_S`] within the kernel's
//! window, the equation's component along that cable is left out (all
//! three: the period is left out); a **sliding** drum adds its Coulomb
//! force in the direction of the cable's motion and a viscous force,
//! whose two coefficients are fitted with the masses. Measured over robots
//! and seeds (the test below): a threshold of 0.2 mm/s left `m2` 1-4 % low
//! and `m1` 1-2 % high (a slowly moving drum sticks and slips, and what it
//! holds takes part of the pendulum's reaction); 1 cm/s leaves each swing's
//! `m1` and `m2` within 0.35 % on the built-in, heavy and short-rod robots
//! and `m2` within 2 % on the long rod (a 0.1 kg reflector on a 2 kg
//! connection point: its reaction is a few hundredths of a newton).
//!
//! Input: the statics' fit, the recorded swing. Output: `m1`, `m2` with
//! their covariance ([`Prior`] of two rows), from the residuals' variance
//! widened by their correlation length.

use nalgebra::{DMatrix, DVector, Vector3};

use super::fit::{Prior, StaticFit};
use super::pivot::correlation_len;
use super::still::{on_plants_periods, RawSample};
use super::{CalibrationError, Param};
use crate::config::Config;
use crate::geometry::{range_direct_kinematics, CableGeometry};

/// The smoothing kernel's standard deviation, s: long against the control
/// period (the accelerations' noise falls as its 2.5th power), short against
/// the pendulum's period.
pub const KERNEL_S: f64 = 0.03;

/// Rows kept: every `DECIMATE`-th period (the smoothed rows are correlated
/// over the kernel anyway).
const DECIMATE: usize = 5;

/// The longest run of periods without readings filled in, periods.
pub const FILL_MAX: usize = 3;

/// Columns of the fit: `m1`, `m2`, the constant force (3), the sliding
/// drums' Coulomb force and viscous coefficient.
const NC: usize = 7;

/// A cable reeling slower than this is taken for held by its drum, m/s
/// (some ten times the speed's noise over the kernel).
pub const STUCK_M_PER_S: f64 = 1e-2;

/// The kernel the cables' speeds are judged on, s.
pub const STUCK_KERNEL_S: f64 = 0.005;

/// The fit of one swing: `m1`, `m2` and their covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Masses {
    /// `m1`, `m2`, kg.
    pub values: [f64; 2],
    /// Their covariance, kg².
    pub cov: [[f64; 2]; 2],
    /// The residuals' RMS, N.
    pub rms_n: f64,
}

impl Masses {
    /// `m2` alone as a prior of the statics (one row; its marginal
    /// variance): the statics' forces at rest give `m1 + m2` better than
    /// the swing does, and the swing's `m1` keeps more of the sliding
    /// drums' friction (the step's acceleration, when they break away).
    pub fn m2_prior(&self) -> Prior {
        Prior {
            rows: vec![vec![(Param::M2, 1.0)]],
            values: vec![self.values[1]],
            cov: DMatrix::from_element(1, 1, self.cov[1][1]),
        }
    }
}

/// `m1` and `m2` from the swing of `samples` on the statics' geometry
/// (module doc). `Err` where the swing was not recorded or does not tell
/// the masses apart.
pub fn fit_masses(
    model: &Config,
    statics: &StaticFit,
    samples: &[RawSample],
) -> Result<Masses, CalibrationError> {
    let fail = |why: &str| CalibrationError::Fit(format!("the swing's momentum: {why}"));
    let dt = model.dt();
    let on_plant = on_plants_periods(samples, dt).map_err(|e| fail(&e))?;
    let samples = &on_plant[..];
    let n = samples.len();
    let th = &statics.theta;
    let pulleys = [0, 1, 2].map(|i| Vector3::new(th[3 * i], th[3 * i + 1], th[3 * i + 2]));
    let geo = CableGeometry::new(pulleys);
    let trackers = model.tracker_vectors();
    let sens = model.effective_sensors();
    let l0 = th[12];
    // Positions as read, and whether the sample is whole.
    let mut r1 = vec![Vector3::zeros(); n];
    let mut r2 = vec![Vector3::zeros(); n];
    let mut ok = vec![false; n];
    let mut guess: Option<Vector3<f64>> = None;
    let mut guess2: Option<Vector3<f64>> = None;
    for (k, s) in samples.iter().enumerate() {
        if !(s.m.valid.cables.iter().all(|v| *v) && s.m.valid.trackers.iter().all(|v| *v)) {
            continue;
        }
        let lengths = Vector3::new(
            s.m.cable_lengths.x - th[9],
            s.m.cable_lengths.y - th[10],
            s.m.cable_lengths.z - th[11],
        );
        let g = guess.unwrap_or_else(|| {
            let c = (pulleys[0] + pulleys[1] + pulleys[2]) / 3.0;
            c - Vector3::new(0.0, 0.0, lengths.mean())
        });
        let Some(p1) = geo.direct_kinematics(&lengths, &g) else {
            continue;
        };
        let g2 = guess2.unwrap_or(p1 - Vector3::z() * l0);
        let Some(p2) = range_direct_kinematics(&trackers, &s.m.tracker_paths, &g2) else {
            continue;
        };
        guess2 = Some(p2);
        guess = Some(p1);
        r1[k] = p1;
        r2[k] = p2;
        ok[k] = true;
    }
    // A period or two without readings (a frame late or lost on a link:
    // a few a second) would break every window it falls in; a short hole
    // between whole samples is filled by linear interpolation, whose error
    // (`|r̈| h²/8`, well under a micrometre) the kernel then smooths. A
    // longer one breaks the record.
    let mut lens: Vec<Vector3<f64>> = samples.iter().map(|s| s.m.cable_lengths).collect();
    let mut k = 1;
    while k < n {
        if ok[k] || !ok[k - 1] {
            k += 1;
            continue;
        }
        let end = (k..n).find(|&j| ok[j]).unwrap_or(n);
        if end < n && end - k <= FILL_MAX {
            let (a, b) = (k - 1, end);
            for j in k..end {
                let u = (j - a) as f64 / (b - a) as f64;
                r1[j] = r1[a].lerp(&r1[b], u);
                r2[j] = r2[a].lerp(&r2[b], u);
                lens[j] = lens[a].lerp(&lens[b], u);
                ok[j] = true;
            }
        }
        k = end;
    }
    // A gap in time breaks the record as a missing sample does.
    for k in 1..n {
        if (samples[k].time - samples[k - 1].time - dt).abs() > 0.25 * dt {
            ok[k] = false;
        }
    }
    // The drives' motor force at the end of each period: the command
    // through the first-order lag.
    let decay = if sens.force_lag_s > 0.0 {
        (-dt / sens.force_lag_s).exp()
    } else {
        0.0
    };
    let mut motor = Vector3::from(samples.first().ok_or_else(|| fail("no samples"))?.forces);
    let mut force = vec![Vector3::zeros(); n];
    // The readings of sample k show the robot `shift` periods before the
    // end of period k.
    let shift = 1 + sens.delay_periods as usize;
    for k in 0..n {
        motor = motor * decay + Vector3::from(samples[k].forces) * (1.0 - decay);
        let Some(&at) = r1.get(k + shift) else {
            break;
        };
        let f: Vector3<f64> = (0..3)
            .map(|i| (pulleys[i] - at).normalize() * motor[i])
            .sum();
        force[k] = f;
    }
    // The Gaussian kernel, normalised.
    let w = (3.0 * KERNEL_S / dt).ceil() as usize;
    let kernel: Vec<f64> = (0..=2 * w)
        .map(|j| {
            let t = (j as f64 - w as f64) * dt / KERNEL_S;
            (-0.5 * t * t).exp()
        })
        .collect();
    let ksum: f64 = kernel.iter().sum();
    let smooth = |x: &[Vector3<f64>], c: usize| -> Vector3<f64> {
        let mut s = Vector3::zeros();
        for (j, k) in kernel.iter().enumerate() {
            s += x[c + j - w] * *k;
        }
        s / ksum
    };
    // Prefix count of bad samples, for the windows.
    let mut bad = vec![0usize; n + 1];
    for k in 0..n {
        bad[k + 1] = bad[k] + usize::from(!ok[k]);
    }
    // Each cable's length and, at the forces' time, its speed (of the
    // smoothed reading) and its direction; a cable slower than
    // [`STUCK_M_PER_S`] is taken for held by its drum's static friction.
    // The model's drums have friction, or none (`ideal`, `sensors`).
    let fr = model.effective_friction();
    let friction = fr.static_n > 0.0 || fr.coulomb_n > 0.0 || fr.viscous_ns_per_m > 0.0;
    let mut speed = vec![Vector3::zeros(); n];
    let mut units = vec![[Vector3::zeros(); 3]; n];
    let mut stuck = vec![[true; 3]; n];
    let ws = (3.0 * STUCK_KERNEL_S / dt).ceil() as usize;
    let short: Vec<f64> = (0..=2 * ws)
        .map(|j| {
            let t = (j as f64 - ws as f64) * dt / STUCK_KERNEL_S;
            (-0.5 * t * t).exp()
        })
        .collect();
    let ssum: f64 = short.iter().sum();
    let smooth_short = |x: &[Vector3<f64>], c: usize| -> Vector3<f64> {
        let mut s = Vector3::zeros();
        for (j, k) in short.iter().enumerate() {
            s += x[c + j - ws] * *k;
        }
        s / ssum
    };
    for k in w + 1..n.saturating_sub(w + 1 + shift) {
        let v =
            (smooth_short(&lens, k + shift + 1) - smooth_short(&lens, k + shift - 1)) / (2.0 * dt);
        speed[k] = v;
        units[k] = [0, 1, 2].map(|i| (pulleys[i] - r1[k + shift]).normalize());
        stuck[k] = [0, 1, 2].map(|i| friction && v[i].abs() < STUCK_M_PER_S);
    }
    // The sliding drums' friction, per unit of its Coulomb force and of its
    // viscous coefficient.
    let coulomb: Vec<Vector3<f64>> = (0..n)
        .map(|k| {
            (0..3)
                .filter(|&i| !stuck[k][i])
                .map(|i| units[k][i] * speed[k][i].signum())
                .sum()
        })
        .collect();
    let viscous: Vec<Vector3<f64>> = (0..n)
        .map(|k| (0..3).map(|i| units[k][i] * speed[k][i]).sum())
        .collect();
    let gvec = Vector3::new(0.0, 0.0, -model.g);
    let mut rows: Vec<[f64; NC]> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    let mut c = 2 * w + 2;
    while c + 2 * w + 2 + shift < n {
        // Positions over the window, shifted to the forces' time.
        let (lo, hi) = (c - 2 * w - 2, c + 2 * w + 2 + shift);
        if bad[hi + 1] - bad[lo] == 0 {
            let acc = |x: &[Vector3<f64>]| {
                let (a, b, d) = (
                    smooth(x, c - 1 + shift),
                    smooth(x, c + shift),
                    smooth(x, c + 1 + shift),
                );
                (a - 2.0 * b + d) / (dt * dt)
            };
            let (a1, a2) = (acc(&r1), acc(&r2));
            let f = smooth(&force, c);
            let fc = smooth(&coulomb, c);
            let fv = smooth(&viscous, c);
            // A drum held anywhere in the window holds a force along its
            // cable that nothing measures: that direction is left out.
            let mut basis: Vec<Vector3<f64>> = Vec::new();
            for i in 0..3 {
                if stuck[c - w..=c + w].iter().any(|s| s[i]) {
                    let mut u = units[c][i];
                    for b in &basis {
                        u -= b * b.dot(&u);
                    }
                    if u.norm() > 1e-6 {
                        basis.push(u.normalize());
                    }
                }
            }
            for e in [Vector3::x(), Vector3::y(), Vector3::z()] {
                let mut e = e;
                for b in &basis {
                    e -= b * b.dot(&e);
                }
                if e.norm() < 1e-6 {
                    continue;
                }
                let e = e.normalize();
                basis.push(e);
                let mut row = [0.0; NC];
                row[0] = e.dot(&(a1 - gvec));
                row[1] = e.dot(&(a2 - gvec));
                row[2] = e.x;
                row[3] = e.y;
                row[4] = e.z;
                if friction {
                    row[5] = e.dot(&fc);
                    row[6] = e.dot(&fv);
                }
                rows.push(row);
                ys.push(e.dot(&f));
            }
        }
        c += DECIMATE;
    }
    if rows.len() < 60 {
        return Err(fail("too few whole samples while the drums slide"));
    }
    let nc = if friction { NC } else { 5 };
    let a = DMatrix::from_fn(rows.len(), nc, |r, k| rows[r][k]);
    let y = DVector::from_vec(ys);
    let ata = a.transpose() * &a;
    let inv = ata
        .clone()
        .try_inverse()
        .ok_or_else(|| fail("the accelerations do not tell the masses apart"))?;
    let x = &inv * (a.transpose() * &y);
    let r = &y - &a * &x;
    let dof = (r.len() as f64 - nc as f64).max(1.0);
    let s2 = r.norm_squared() / dof;
    let corr = correlation_len(&r);
    let cov = |i: usize, j: usize| s2 * inv[(i, j)] * corr;
    if !(x[0].is_finite() && x[1].is_finite()) || x[0] <= 0.0 || x[1] <= 0.0 {
        return Err(fail(&format!(
            "the fit gives masses that cannot be ({:.4}, {:.4} kg)",
            x[0], x[1]
        )));
    }
    Ok(Masses {
        values: [x[0], x[1]],
        cov: [[cov(0, 0), cov(0, 1)], [cov(1, 0), cov(1, 1)]],
        rms_n: (r.norm_squared() / r.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{measured_on_statics, off_its_drawing, read_through_a_link};
    use crate::config::Disturbance;

    /// Each swing's masses, relative errors against the truth and their
    /// sigmas (relative).
    fn masses(base: Config, disturbance: Disturbance, seed: u64) -> Vec<[f64; 4]> {
        let cfg = off_its_drawing(base, disturbance, seed);
        let truth = cfg.plant();
        let (m, first) = measured_on_statics(&cfg);
        m.swings
            .iter()
            .map(|sw| {
                let f = fit_masses(&cfg, &first, &sw.samples).unwrap();
                [
                    f.values[0] / truth.m1 - 1.0,
                    f.values[1] / truth.m2 - 1.0,
                    f.cov[0][0].sqrt() / truth.m1,
                    f.cov[1][1].sqrt() / truth.m2,
                ]
            })
            .collect()
    }

    /// Without noise or friction each swing's momentum gives the plant's
    /// masses, though the model's are 15 % off; with the noise and the
    /// drums' stick-slip (`realistic`) each swing's within 1 %.
    #[test]
    fn the_swings_momentum_gives_the_plants_masses() {
        for (d, tol) in [(Disturbance::Ideal, 2e-3), (Disturbance::Realistic, 1e-2)] {
            for e in masses(Config::default(), d, 1) {
                assert!(
                    e[0].abs() < tol && e[1].abs() < tol,
                    "{d:?}: m1 {:+.3} %, m2 {:+.3} %",
                    e[0] * 100.0,
                    e[1] * 100.0
                );
            }
        }
    }

    /// Periods without readings now and then (a link's late or lost
    /// frames, every 150th period here, a pair every 400th): the holes are
    /// filled and the masses stay the whole record's; a hole longer than
    /// [`FILL_MAX`] breaks the record.
    #[test]
    fn a_few_periods_without_readings_leave_the_masses() {
        let cfg = off_its_drawing(Config::default(), Disturbance::Realistic, 1);
        let (m, first) = measured_on_statics(&cfg);
        let whole = &m.swings[1].samples;
        let holed = |every: &[(usize, usize)]| -> Vec<RawSample> {
            let mut v = whole.clone();
            for &(period, len) in every {
                for k in (period..v.len()).step_by(period) {
                    for s in v.iter_mut().skip(k).take(len) {
                        s.m.valid = crate::sensors::Validity::NONE;
                    }
                }
            }
            v
        };
        let full = fit_masses(&cfg, &first, whole).unwrap();
        let filled = fit_masses(&cfg, &first, &holed(&[(150, 1), (400, 2)])).unwrap();
        for i in 0..2 {
            let rel = filled.values[i] / full.values[i] - 1.0;
            assert!(rel.abs() < 2e-3, "mass {i}: {rel:+e}");
        }
        let broken = fit_masses(&cfg, &first, &holed(&[(150, FILL_MAX + 1)]));
        assert!(broken.is_err(), "{broken:?}");
    }

    /// A plant whose clock runs a period ahead of the loop's every 500
    /// (a cell behind a link: the loop reads its period j + j/500): on the
    /// plant's periods the masses stay the whole record's; on the loop's
    /// they came out 2.7 % off.
    #[test]
    fn the_momentum_is_timed_by_the_plants_clock() {
        let cfg = off_its_drawing(Config::default(), Disturbance::Realistic, 1);
        let (m, first) = measured_on_statics(&cfg);
        let plant = &m.swings[2].samples;
        let (linked, by_loop) = read_through_a_link(plant, 500, cfg.dt());
        let whole = fit_masses(&cfg, &first, plant).unwrap().values;
        let on_plant = fit_masses(&cfg, &first, &linked).unwrap().values;
        let on_loop = fit_masses(&cfg, &first, &by_loop).unwrap().values;
        for i in 0..2 {
            let rel = on_plant[i] / whole[i] - 1.0;
            assert!(rel.abs() < 3e-3, "mass {i} on the plant's clock: {rel:+e}");
        }
        let off = (on_loop[0] / whole[0] - 1.0).abs();
        assert!(off > 1e-2, "m1 on the loop's clock: {off:e}");
    }

    /// The layout on the plant's periods: a period the loop did not read
    /// is a hole with the command before it held; two samples of one
    /// period keep the later; a clock far off the loop's is refused.
    #[test]
    fn a_record_is_laid_out_on_the_plants_periods() {
        let dt = 1e-3;
        let sample = |k: usize, period: f64| {
            let m = crate::sensors::Measurement {
                cable_lengths: Vector3::new(k as f64, 0.0, 0.0),
                tracker_paths: [0.0; 4],
                valid: crate::sensors::Validity::ALL,
            };
            RawSample {
                time: k as f64 * dt,
                readings_time: 5.0 + period * dt,
                m,
                forces: [k as f64; 3],
            }
        };
        let same: Vec<RawSample> = (0..4).map(|k| sample(k, k as f64)).collect();
        assert_eq!(on_plants_periods(&same, dt).unwrap(), same);
        // Plant periods 0, 1, 2, (3 not read), 4, 5, 5, 6.
        let linked: Vec<RawSample> = [0.0, 1.0, 2.0, 4.0, 5.0, 5.0, 6.0]
            .iter()
            .enumerate()
            .map(|(k, p)| sample(k, *p))
            .collect();
        let out = on_plants_periods(&linked, dt).unwrap();
        assert_eq!(out.len(), 7);
        let lengths: Vec<f64> = out.iter().map(|s| s.m.cable_lengths.x).collect();
        let forces: Vec<f64> = out.iter().map(|s| s.forces[0]).collect();
        assert_eq!(forces, [0.0, 1.0, 2.0, 2.0, 3.0, 5.0, 6.0]);
        assert_eq!(lengths[5], 5.0, "the later of the two");
        assert_eq!(out[3].m.valid, crate::sensors::Validity::NONE);
        assert!(out.iter().enumerate().all(|(p, s)| {
            (s.readings_time - (5.0 + p as f64 * dt)).abs() < 1e-12 && s.time == s.readings_time
        }));
        let far = [sample(0, 0.0), sample(1, 1e6)];
        let e = on_plants_periods(&far, dt).unwrap_err();
        assert!(e.contains("the plant's clock"), "{e}");
    }

    /// The figures over robots and seeds (release: `cargo test --release
    /// -p cabletwin-core reaction -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn masses_over_seeds() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/");
        for robot in ["builtin", "heavy", "long-rod", "short-rod"] {
            let base = if robot == "builtin" {
                Config::default()
            } else {
                Config::parse_toml(&std::fs::read_to_string(format!("{dir}{robot}.toml")).unwrap())
                    .unwrap()
            };
            for d in [Disturbance::Sensors, Disturbance::Realistic] {
                for seed in 1..=3 {
                    let r = masses(base.clone(), d, seed);
                    let line: Vec<String> = r
                        .iter()
                        .map(|e| {
                            format!(
                                "m1 {:+6.2} % ({:4.2}) m2 {:+6.2} % ({:4.2})",
                                e[0] * 100.0,
                                e[2] * 100.0,
                                e[1] * 100.0,
                                e[3] * 100.0
                            )
                        })
                        .collect();
                    println!("{robot:9} {d:?} seed {seed}: {}", line.join(" | "));
                }
            }
        }
    }
}
