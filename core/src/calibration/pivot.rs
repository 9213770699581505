//! The rod from the swing alone: the reflector as a pendulum on the
//! recorded pivot, no controller in the model.
//!
//! [`super::swing`] replays the whole closed loop, so whatever of the
//! controller's run the replay does not reproduce (its response to the
//! recorded noise, the drives' stick-slip state) leaks into `l`. Here the
//! connection point's path is not simulated but taken as recorded: the
//! encoders' readings through the statics' pulleys and zeros give `r1(t)`
//! each control period, and the reflector, a point mass on a massless rod,
//! moves as
//!
//! ```text
//! r̈2 = g − λ d,   d = r2 − r1,   |d| = l,
//! λ = (d·(g − r̈1) + |ḋ|²) / l²   (the rod's pull per unit mass and length)
//! ```
//!
//! (with a Baumgarte term holding `|d| = l`), whatever force moved `r1`:
//! neither the controller, nor the drives' friction, nor `m1` enter. The
//! only unknowns are `l` and the swing's state when the record begins
//! (the reflector's offset and velocity relative to the pivot, 4 numbers),
//! fitted by Gauss-Newton with Levenberg's damping to the trackers' beam
//! paths, sample by sample. What identifies `l` is the frequency at which
//! the reflector answers the pivot's motion (`ω² = g/l`, and the small
//! shift with amplitude the nonlinear model carries): 50 µm on a 0.45 m
//! rod is 0.0056 % of the frequency, 0.34 ms of phase after five periods.
//!
//! The statics' pulleys carry the rod they were fitted with (`p_iz − l`
//! is what the statics see): a candidate rod `l` raises every pulley, and
//! with them the pivot the encoders give, by `l − l_statics`; the
//! reflector's rest does not move.
//!
//! Input: the statics' fit, the recorded swing ([`super::swing::Swing`]'s
//! samples). Output: `l` with its sigma ([`Prior`] of one row).

use nalgebra::{DMatrix, DVector, Vector3};

use super::fit::{Prior, StaticFit};
use super::still::RawSample;
use super::{CalibrationError, Param};
use crate::config::Config;
use crate::geometry::{range_direct_kinematics, CableGeometry};

/// Residuals kept: every `DECIMATE`-th sample's beam paths.
const DECIMATE: usize = 4;

/// Half-width of the window the pivot's velocity and acceleration are
/// taken over (central differences of the path smoothed over one sample
/// either side), samples. Short: the controller's pivot moves fast (a
/// window of 10 leaves the rod 15-20 µm short on noiseless readings, 2
/// within 5 µm); the noise the differences pass is white and the rod
/// averages it.
const DIFF_HALF: usize = 2;

/// Baumgarte's rate holding `|r2 − r1| = l`, 1/s.
const ALPHA: f64 = 40.0;

/// The recorded swing as the fit sees it.
struct Track {
    /// Times, s.
    t: Vec<f64>,
    /// The pivot by the encoders, on the statics' geometry, m.
    r1: Vec<Vector3<f64>>,
    /// Its velocity and acceleration (smoothed), m/s, m/s².
    v1: Vec<Vector3<f64>>,
    a1: Vec<Vector3<f64>>,
    /// The beam paths, `None` where a beam was lost.
    paths: Vec<[Option<f64>; 4]>,
}

fn track(statics: &StaticFit, samples: &[RawSample]) -> Option<Track> {
    let th = &statics.theta;
    let pulleys = [0, 1, 2].map(|i| Vector3::new(th[3 * i], th[3 * i + 1], th[3 * i + 2]));
    let geo = CableGeometry::new(pulleys);
    let mut r1 = Vec::with_capacity(samples.len());
    let mut t = Vec::with_capacity(samples.len());
    let mut paths = Vec::with_capacity(samples.len());
    let mut guess: Option<Vector3<f64>> = None;
    for s in samples {
        // Timed by the plant's clock (the pendulum's period is its
        // physics'), each sample after the one before.
        let after = t.last().is_none_or(|&last| s.readings_time > last);
        if !(after && s.m.valid.cables.iter().all(|v| *v)) {
            continue;
        }
        let lengths = Vector3::new(
            s.m.cable_lengths.x - th[9],
            s.m.cable_lengths.y - th[10],
            s.m.cable_lengths.z - th[11],
        );
        let g = guess.unwrap_or_else(|| {
            // Below the pulleys' mean by about the mean cable.
            let c = (pulleys[0] + pulleys[1] + pulleys[2]) / 3.0;
            c - Vector3::new(0.0, 0.0, lengths.mean())
        });
        let p = geo.direct_kinematics(&lengths, &g)?;
        guess = Some(p);
        r1.push(p);
        t.push(s.readings_time);
        paths.push(std::array::from_fn(|j| {
            s.m.valid.trackers[j].then_some(s.m.tracker_paths[j])
        }));
    }
    let n = r1.len();
    if n < 100 {
        return None;
    }
    // Smoothed pivot (a centred mean), then central differences over it.
    let w = DIFF_HALF / 2;
    let smooth: Vec<Vector3<f64>> = (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(w), (k + w).min(n - 1));
            r1[a..=b].iter().sum::<Vector3<f64>>() / (b - a + 1) as f64
        })
        .collect();
    let h = DIFF_HALF;
    let mut v1 = vec![Vector3::zeros(); n];
    let mut a1 = vec![Vector3::zeros(); n];
    for k in 0..n {
        let (a, b) = (k.saturating_sub(h), (k + h).min(n - 1));
        let (ta, tb, tk) = (t[a], t[b], t[k]);
        if tb - ta > 0.0 {
            v1[k] = (smooth[b] - smooth[a]) / (tb - ta);
        }
        if k >= h && k + h < n && tb - tk > 0.0 && tk - ta > 0.0 {
            let d1 = (smooth[b] - smooth[k]) / (tb - tk);
            let d0 = (smooth[k] - smooth[a]) / (tk - ta);
            a1[k] = (d1 - d0) / (0.5 * (tb - ta));
        }
    }
    Some(Track {
        t,
        r1,
        v1,
        a1,
        paths,
    })
}

/// The reflector's path over the track for rod `l` and initial relative
/// offset / velocity `x0` (`[dx, dy, vx, vy]`), one point per sample.
fn simulate(tr: &Track, g: f64, l: f64, dl: f64, x0: &[f64; 4]) -> Option<Vec<Vector3<f64>>> {
    let lift = Vector3::new(0.0, 0.0, dl);
    let grav = Vector3::new(0.0, 0.0, -g);
    let (dx, dy) = (x0[0], x0[1]);
    let h2 = l * l - dx * dx - dy * dy;
    if h2 <= 0.0 {
        return None;
    }
    let dz = -h2.sqrt();
    let d0 = Vector3::new(dx, dy, dz);
    let vrel = Vector3::new(x0[2], x0[3], -(dx * x0[2] + dy * x0[3]) / dz);
    let mut r2 = tr.r1[0] + lift + d0;
    let mut v2 = tr.v1[0] + vrel;
    let accel = |r2: &Vector3<f64>,
                 v2: &Vector3<f64>,
                 r1: &Vector3<f64>,
                 v1: &Vector3<f64>,
                 a1: &Vector3<f64>| {
        let d = r2 - r1;
        let dd = v2 - v1;
        let n2 = d.norm_squared();
        let c = 0.5 * (n2 - l * l);
        let lam = (d.dot(&(grav - a1))
            + dd.norm_squared()
            + 2.0 * ALPHA * d.dot(&dd)
            + ALPHA * ALPHA * c)
            / n2;
        grav - d * lam
    };
    let mut out = Vec::with_capacity(tr.t.len());
    out.push(r2);
    for k in 0..tr.t.len() - 1 {
        let h = tr.t[k + 1] - tr.t[k];
        let (p0, p1) = (tr.r1[k] + lift, tr.r1[k + 1] + lift);
        let pm = 0.5 * (p0 + p1);
        let (u0, u1) = (tr.v1[k], tr.v1[k + 1]);
        let um = 0.5 * (u0 + u1);
        let (b0, b1) = (tr.a1[k], tr.a1[k + 1]);
        let bm = 0.5 * (b0 + b1);
        let k1v = accel(&r2, &v2, &p0, &u0, &b0);
        let k1x = v2;
        let k2v = accel(
            &(r2 + k1x * (0.5 * h)),
            &(v2 + k1v * (0.5 * h)),
            &pm,
            &um,
            &bm,
        );
        let k2x = v2 + k1v * (0.5 * h);
        let k3v = accel(
            &(r2 + k2x * (0.5 * h)),
            &(v2 + k2v * (0.5 * h)),
            &pm,
            &um,
            &bm,
        );
        let k3x = v2 + k2v * (0.5 * h);
        let k4v = accel(&(r2 + k3x * h), &(v2 + k3v * h), &p1, &u1, &b1);
        let k4x = v2 + k3v * h;
        r2 += (k1x + 2.0 * k2x + 2.0 * k3x + k4x) * (h / 6.0);
        v2 += (k1v + 2.0 * k2v + 2.0 * k3v + k4v) * (h / 6.0);
        if !r2.iter().all(|v| v.is_finite()) {
            return None;
        }
        out.push(r2);
    }
    Some(out)
}

/// The beam-path residuals of parameters `x` (`[l, dx, dy, vx, vy]`), m.
fn residuals(
    tr: &Track,
    trackers: &[Vector3<f64>; 4],
    g: f64,
    l_statics: f64,
    x: &[f64; 5],
) -> Option<DVector<f64>> {
    let path = simulate(tr, g, x[0], x[0] - l_statics, &[x[1], x[2], x[3], x[4]])?;
    let mut r = Vec::with_capacity(4 * path.len() / DECIMATE + 4);
    for k in (0..path.len()).step_by(DECIMATE) {
        for (j, t) in trackers.iter().enumerate() {
            if let Some(m) = tr.paths[k][j] {
                r.push((path[k] - t).norm() - m);
            }
        }
    }
    Some(DVector::from_vec(r))
}

/// `l` from each swing of `samples` on the statics' geometry (module doc):
/// one row of [`Param::L`], its sigma from the fit's residuals and its
/// Jacobian. `Err` where the swing was not recorded or the fit fails.
pub fn fit_l(
    model: &Config,
    statics: &StaticFit,
    samples: &[RawSample],
) -> Result<Prior, CalibrationError> {
    let fail = |why: &str| CalibrationError::Fit(format!("the swing on its pivot: {why}"));
    let tr = track(statics, samples)
        .ok_or_else(|| fail("too few samples, or the encoders' pivot not found"))?;
    let trackers = model.tracker_vectors();
    let trackers: [Vector3<f64>; 4] = [trackers[0], trackers[1], trackers[2], trackers[3]];
    let l0 = statics.theta[12];
    let g = model.g;
    // The reflector at the start, by the trackers.
    let first = tr
        .paths
        .iter()
        .position(|p| p.iter().all(|v| v.is_some()))
        .filter(|k| *k == 0)
        .and_then(|_| {
            let p = tr.paths[0].map(|v| v.unwrap_or(0.0));
            range_direct_kinematics(&trackers, &p, &(tr.r1[0] - Vector3::new(0.0, 0.0, l0)))
        });
    let d0 = first.map_or(Vector3::zeros(), |r2| r2 - tr.r1[0]);
    let mut x = [l0, d0.x, d0.y, 0.0, 0.0];
    // Steps of the forward differences, per parameter.
    let steps = [1e-6, 1e-6, 1e-6, 1e-5, 1e-5];
    let mut r =
        residuals(&tr, &trackers, g, l0, &x).ok_or_else(|| fail("the model left the plausible"))?;
    let mut cost = r.norm_squared();
    let mut mu = 1e-3;
    let mut jac = DMatrix::zeros(r.len(), 5);
    for _iter in 0..40 {
        for c in 0..5 {
            let mut xp = x;
            xp[c] += steps[c];
            let rp = residuals(&tr, &trackers, g, l0, &xp)
                .ok_or_else(|| fail("the model left the plausible"))?;
            if rp.len() != r.len() {
                return Err(fail("the model left the plausible"));
            }
            jac.set_column(c, &((rp - &r) / steps[c]));
        }
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &r;
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for i in 0..5 {
                a[(i, i)] *= 1.0 + mu;
            }
            let Some(dx) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
                mu *= 10.0;
                continue;
            };
            let mut xn = x;
            for i in 0..5 {
                xn[i] += dx[i];
            }
            if let Some(rn) = residuals(&tr, &trackers, g, l0, &xn) {
                let cn = rn.norm_squared();
                if rn.len() == r.len() && cn < cost {
                    let small = (dx[0].abs() < 1e-9) && cost - cn < 1e-9 * cost;
                    x = xn;
                    r = rn;
                    cost = cn;
                    mu = (mu / 10.0).max(1e-9);
                    improved = true;
                    if small {
                        return finish(&x, &r, &jac);
                    }
                    break;
                }
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    finish(&x, &r, &jac)
}

fn finish(x: &[f64; 5], r: &DVector<f64>, jac: &DMatrix<f64>) -> Result<Prior, CalibrationError> {
    let dof = (r.len() as f64 - 5.0).max(1.0);
    let s2 = r.norm_squared() / dof;
    let inv = (jac.transpose() * jac).try_inverse().ok_or_else(|| {
        CalibrationError::Fit("the swing on its pivot does not see the rod".into())
    })?;
    // The residuals are not white (what the model leaves is slow): the
    // fit's own sigma is widened by the residuals' correlation length,
    // DECIMATE samples apart at least.
    let corr = correlation_len(r);
    let var = s2 * inv[(0, 0)] * corr;
    Ok(Prior {
        rows: vec![vec![(Param::L, 1.0)]],
        values: vec![x[0]],
        cov: DMatrix::from_element(1, 1, var),
    })
}

/// How many residuals one independent one is worth: `1 + 2 Σ ρ_k` of the
/// residuals' autocorrelation, summed while it is positive (at least 1).
pub(super) fn correlation_len(r: &DVector<f64>) -> f64 {
    let n = r.len();
    let var = r.norm_squared() / n as f64;
    if var <= 0.0 {
        return 1.0;
    }
    let mut s = 1.0;
    for lag in 1..n.min(2000) {
        let c = (0..n - lag).map(|k| r[k] * r[k + lag]).sum::<f64>() / (n as f64 * var);
        if c <= 0.0 {
            break;
        }
        s += 2.0 * c;
    }
    s.max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{measured_on_statics, off_its_drawing, read_through_a_link};
    use crate::config::Disturbance;

    /// Each swing's rod on its pivot, against the truth, per seed.
    fn rods(disturbance: Disturbance, seed: u64) -> Vec<(f64, f64)> {
        let cfg = off_its_drawing(Config::default(), disturbance, seed);
        let truth = cfg.plant().l;
        let (m, first) = measured_on_statics(&cfg);
        m.swings
            .iter()
            .map(|sw| {
                let p = fit_l(&cfg, &first, &sw.samples).unwrap();
                (p.values[0] - truth, p.cov[(0, 0)].sqrt())
            })
            .collect()
    }

    /// Without noise or friction the swing on its recorded pivot gives the
    /// plant's rod to a few micrometres, though the model's rod is 1 % off.
    #[test]
    fn the_rod_on_its_recorded_pivot_is_the_plants() {
        for (err, sigma) in rods(Disturbance::Ideal, 1) {
            println!("ideal: {:+.2} um (sigma {:.2})", err * 1e6, sigma * 1e6);
        }
        for (err, sigma) in rods(Disturbance::Ideal, 1) {
            assert!(err.abs() < 10e-6, "off by {err:e} (sigma {sigma:e})");
        }
    }

    /// A cell behind a link that runs a period more than the loop now
    /// and then (two frames in one of the loop's periods, the loop keeping
    /// the newer): timed by the loop's clock the swing's period is short
    /// and so is the rod (by about twice the clocks' 0.2 % difference);
    /// timed by the plant's, the rod is the plant's.
    #[test]
    fn the_rod_is_timed_by_the_plants_clock() {
        let cfg = off_its_drawing(Config::default(), Disturbance::Ideal, 1);
        let truth = cfg.plant().l;
        let (m, first) = measured_on_statics(&cfg);
        let (linked, by_loop) = read_through_a_link(&m.swings[1].samples, 500, cfg.dt());
        let by_plant = fit_l(&cfg, &first, &linked).unwrap().values[0];
        assert!(
            (by_plant - truth).abs() < 10e-6,
            "by the plant's clock: {by_plant}"
        );
        let by_loop = fit_l(&cfg, &first, &by_loop).unwrap().values[0];
        assert!(truth - by_loop > 0.5e-3, "by the loop's clock: {by_loop}");
    }

    /// The figures over seeds (release: `cargo test --release -p
    /// cabletwin-core pivot -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn rods_over_seeds() {
        for d in [Disturbance::Sensors, Disturbance::Realistic] {
            for seed in 1..=6 {
                let r = rods(d, seed);
                let line: Vec<String> = r
                    .iter()
                    .map(|(e, s)| format!("{:+7.1} um (sigma {:5.1})", e * 1e6, s * 1e6))
                    .collect();
                println!("{d:?} seed {seed}: {}", line.join(" | "));
            }
        }
    }
}
