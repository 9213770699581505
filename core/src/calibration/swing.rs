//! The dynamics: `l`, `m1`, `m2` from the pendulum's swing.
//!
//! The statics see `p_iz − l` only and the total mass only. A swing shows
//! the rest: its period `2π √(l/g)` (0.3 mm on a 0.45 m rod is 0.45 ms a
//! period), and how much the pendulum pulls the connection point and the
//! cable forces about (the reflector's share of the mass). With the
//! position loop's finite stiffness the connection point moves a little
//! and the frequency shifts, so instead of the textbook formula the twin
//! simulates exactly that closed loop: the controller as it ran (the model
//! being calibrated, the gains in use) on a plant of candidate `l`, `m1`,
//! `m2` (and the pulleys and zeros the statics found, every pulley's height
//! moving with `l` as the statics require), started at rest at the last
//! pose, excited by the same reference step, and matches what it reads to
//! what the sensors read: the trackers' paths, the encoders, the commanded
//! cable forces, each averaged over bins of one dither period (the dither's
//! phase is the controller's own) and over its σ. Levenberg-Marquardt over
//! the two or three parameters, the Jacobian by forward differences (each
//! one a simulated swing of a few seconds).

use nalgebra::{DMatrix, Vector3};

use super::fit::{Prior, StaticFit};
use super::still::RawSample;
use super::{CalibrationError, Groups, Param};
use crate::closed_loop::ClosedLoop;
use crate::config::gains::Gains;
use crate::config::{Config, SensorNoise};
use crate::control::Controller;
use crate::payload::Layout;
use crate::plant::PendulumParams;
use crate::sim::{CableRobot, SimPlant};
use crate::trajectory::Path;

/// A controller with no motion under way: a copy of it is whole (its
/// reference, filters, integrators and estimator), so it clones.
#[derive(Debug)]
pub struct AtRest(Controller);

impl AtRest {
    /// `c`, if it is at rest.
    pub fn new(c: Controller) -> Option<Self> {
        c.at_rest().map(Self)
    }

    /// A copy to run.
    pub fn controller(&self) -> Controller {
        self.0.at_rest().expect("at rest by construction")
    }
}

impl Clone for AtRest {
    fn clone(&self) -> Self {
        Self(self.controller())
    }
}

/// How long the simulated controller holds before the step (its
/// integrators and mass estimate settle as the real one's had), s.
pub const PRE_ROLL_S: f64 = 10.0;

/// The swing as recorded.
#[derive(Debug, Clone)]
pub struct Swing {
    /// The samples from the step's first period on, a control period
    /// apart (missing ones skipped).
    pub samples: Vec<RawSample>,
    /// The step of the reference (the excitation's path).
    pub path: Path,
    /// The reflector at rest before the step (the statics' fix), m.
    pub rest: Vector3<f64>,
    /// The controller as it was at rest just before the step
    /// ([`Controller::at_rest`]): replayed as it was (its filters and
    /// integrators carry the calibration's history). Without it a fresh
    /// controller holds for [`PRE_ROLL_S`] first.
    pub controller: Option<AtRest>,
}

/// The candidate plant of `theta` (`l`, `m1`, `m2`) on the statics' geometry.
pub(crate) fn candidate(model: &Config, statics: &StaticFit, l: f64, m1: f64, m2: f64) -> Config {
    let t = &statics.theta;
    let mut c = model.clone();
    c.plant = None;
    let dl = l - t[12];
    for i in 0..3 {
        c.pulleys[i] = [t[3 * i], t[3 * i + 1], t[3 * i + 2] + dl];
        c.cable_offsets[i] = t[9 + i];
    }
    c.l = l;
    c.m1 = m1;
    c.m2 = m2;
    // The plant's sensors without noise: what the model predicts.
    c.sensors = SensorNoise {
        tracker_sigma_m: 0.0,
        cable_sigma_m: 0.0,
        ..c.sensors
    };
    c
}

/// What the closed loop of `model`'s controller (with `gains`) on the
/// plant `plant` reads through the swing: one sample per recorded one.
pub(crate) fn simulate(
    model: &Config,
    gains: &Gains,
    plant: &Config,
    swing: &Swing,
) -> Result<Vec<RawSample>, CalibrationError> {
    let r1 = swing.rest + Vector3::new(0.0, 0.0, plant.l);
    let robot = CableRobot::starting_from(plant, PendulumParams::rest_at(&r1), Layout::new(&[]));
    let sim = SimPlant::with_robot(plant, robot);
    let dt = model.dt();
    let mut cl = match &swing.controller {
        Some(c) => ClosedLoop::from_parts(sim, c.controller()),
        None => {
            let mut controller = Controller::with_model(
                model,
                gains.clone(),
                crate::control::design::ModelParams::nominal(model),
            )
            .map_err(|e| CalibrationError::Fit(format!("the controller of the swing: {e}")))?;
            let hold = swing.path.start();
            controller.start_at(hold + Vector3::new(0.0, 0.0, model.l), hold);
            let mut cl = ClosedLoop::from_parts(sim, controller);
            for _ in 0..(PRE_ROLL_S / dt).round() as usize {
                cl.step()
                    .map_err(|e| CalibrationError::Fit(format!("the simulated swing: {e}")))?;
            }
            cl
        }
    };
    let t0 = swing.samples.first().map_or(0.0, |s| s.time);
    let n = swing
        .samples
        .last()
        .map_or(0, |s| ((s.time - t0) / dt).round() as usize + 1);
    // The recorded samples begin with the first period of the step.
    let r = cl.controller.shape(swing.path.clone());
    cl.controller.start_motion(r);
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let m = cl.plant.measure();
        let (_, o) = cl
            .step_with_output()
            .map_err(|e| CalibrationError::Fit(format!("the simulated swing: {e}")))?;
        out.push(RawSample {
            time: t0 + k as f64 * dt,
            readings_time: t0 + k as f64 * dt,
            m,
            forces: o.forces.into(),
        });
    }
    Ok(out)
}

/// Bins of `per_bin` control periods (`dt`): per bin the mean of each
/// channel (3 encoders, 4 trackers, 3 forces), over valid samples. A
/// sample's bin comes from its period's number (its time rounded to
/// periods), so the bins of two runs hold the same periods.
fn binned(
    samples: &[RawSample],
    t0: f64,
    dt: f64,
    per_bin: usize,
    bins: usize,
) -> Vec<[Option<f64>; 10]> {
    let mut sum = vec![[0.0f64; 10]; bins];
    let mut cnt = vec![[0u32; 10]; bins];
    for s in samples {
        let k = ((s.time - t0) / dt).round();
        if k < 0.0 {
            continue;
        }
        let b = k as usize / per_bin;
        if b >= bins {
            continue;
        }
        let v = s.m.valid;
        let ch: [(f64, bool); 10] = [
            (s.m.cable_lengths[0], v.cables[0]),
            (s.m.cable_lengths[1], v.cables[1]),
            (s.m.cable_lengths[2], v.cables[2]),
            (s.m.tracker_paths[0], v.trackers[0]),
            (s.m.tracker_paths[1], v.trackers[1]),
            (s.m.tracker_paths[2], v.trackers[2]),
            (s.m.tracker_paths[3], v.trackers[3]),
            (s.forces[0], true),
            (s.forces[1], true),
            (s.forces[2], true),
        ];
        for (c, (x, ok)) in ch.iter().enumerate() {
            if *ok && x.is_finite() {
                sum[b][c] += x;
                cnt[b][c] += 1;
            }
        }
    }
    sum.iter()
        .zip(&cnt)
        .map(|(s, n)| std::array::from_fn(|c| (n[c] > 0).then(|| s[c] / f64::from(n[c]))))
        .collect()
}

/// The swing fit's problem: the parameters (`l`, `m1`, `m2`, those asked
/// for) in their scales from the model's values.
struct Problem<'a> {
    model: &'a Config,
    gains: &'a Gains,
    statics: &'a StaticFit,
    swings: &'a [Swing],
    params: Vec<Param>,
    scales: Vec<f64>,
    start: [f64; 3],
    /// Per swing, its bins.
    measured: Vec<Vec<[Option<f64>; 10]>>,
    sigma: [f64; 10],
    per_bin: usize,
    x: Vec<f64>,
    /// The last residuals and the parameters they are of.
    cache: std::cell::RefCell<Option<(Vec<f64>, Vec<f64>)>>,
}

impl Problem<'_> {
    /// `l`, `m1`, `m2` at `x`: the rod's step, and the reflector's mass
    /// stepped at the connection point's expense (the statics fixed their
    /// sum).
    fn values(&self, x: &[f64]) -> [f64; 3] {
        let mut v = self.start;
        for (k, p) in self.params.iter().enumerate() {
            let d = x[k] * self.scales[k];
            match p {
                Param::L => v[0] += d,
                _ => {
                    v[2] += d;
                    v[1] -= d;
                }
            }
        }
        v
    }

    fn residuals_at(&self, x: &[f64]) -> Option<Vec<f64>> {
        if let Some((cx, r)) = self.cache.borrow().as_ref() {
            if cx.as_slice() == x {
                return Some(r.clone());
            }
        }
        let [l, m1, m2] = self.values(x);
        if !(l > 0.0 && m1 > 0.0 && m2 > 0.0) {
            return None;
        }
        let plant = candidate(self.model, self.statics, l, m1, m2);
        let mut r = Vec::new();
        for (swing, measured) in self.swings.iter().zip(&self.measured) {
            let sim = simulate(self.model, self.gains, &plant, swing).ok()?;
            let t0 = swing.samples[0].time;
            let got = binned(&sim, t0, self.model.dt(), self.per_bin, measured.len());
            for (a, b) in measured.iter().zip(&got) {
                for c in 0..10 {
                    r.push(match (a[c], b[c]) {
                        (Some(a), Some(b)) => (a - b) / self.sigma[c],
                        _ => 0.0,
                    });
                }
            }
        }
        if !r.iter().all(|v| v.is_finite()) {
            return None;
        }
        *self.cache.borrow_mut() = Some((x.to_vec(), r.clone()));
        Some(r)
    }
}

type V34 = nalgebra034::DVector<f64>;
type M34 = nalgebra034::DMatrix<f64>;

impl levenberg_marquardt::LeastSquaresProblem<f64, nalgebra034::Dyn, nalgebra034::Dyn>
    for Problem<'_>
{
    type ResidualStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::U1>;
    type JacobianStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::Dyn>;
    type ParameterStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::U1>;

    fn set_params(&mut self, x: &V34) {
        self.x.clear();
        self.x.extend(x.iter());
    }

    fn params(&self) -> V34 {
        V34::from_column_slice(&self.x)
    }

    fn residuals(&self) -> Option<V34> {
        self.residuals_at(&self.x).map(V34::from_vec)
    }

    fn jacobian(&self) -> Option<M34> {
        jacobian(self, &self.x).map(|j| M34::from_column_slice(j.nrows(), j.ncols(), j.as_slice()))
    }
}

/// Forward differences of steps of 0.05 of each scale.
fn jacobian(p: &Problem<'_>, x: &[f64]) -> Option<DMatrix<f64>> {
    let r0 = p.residuals_at(x)?;
    let mut j = DMatrix::zeros(r0.len(), x.len());
    const H: f64 = 0.05;
    for c in 0..x.len() {
        let mut xp = x.to_vec();
        xp[c] += H;
        let r = p.residuals_at(&xp)?;
        for k in 0..r0.len() {
            j[(k, c)] = (r[k] - r0[k]) / H;
        }
    }
    // Leave the cache at `x` for the residuals that follow.
    let _ = p.residuals_at(x);
    Some(j)
}

/// Fits `l`, `m1`, `m2` (those of `groups`) to the recorded swing of the
/// controller of `model` (with `gains`), on the geometry of `statics`;
/// `total` is the statics' `m1 + m2` where the masses are asked for.
pub fn fit_swing(
    model: &Config,
    gains: &Gains,
    statics: &StaticFit,
    swings: &[Swing],
    groups: Groups,
) -> Result<Prior, CalibrationError> {
    let mut params = Vec::new();
    if groups.l {
        params.push(Param::L);
    }
    if groups.masses {
        params.push(Param::M2);
    }
    if params.is_empty() || swings.is_empty() || swings.iter().any(|s| s.samples.len() < 100) {
        return Err(CalibrationError::Measurement(
            "the swing was not recorded".into(),
        ));
    }
    let t = &statics.theta;
    let start = [t[12], t[13], t[14]];
    let scales: Vec<f64> = params.iter().map(|p| p.scale(model)).collect();
    let dt = model.dt();
    let bin_s = if gains.dither > 0.0 && gains.dither_hz > 0.0 {
        1.0 / gains.dither_hz
    } else {
        0.02
    };
    let per_bin = ((bin_s / dt).round() as usize).max(1);
    let measured = swings
        .iter()
        .map(|swing| {
            let t0 = swing.samples[0].time;
            let span = swing.samples.last().map_or(0.0, |s| s.time) - t0;
            let bins = ((span / dt).round() as usize + 1) / per_bin;
            binned(&swing.samples, t0, dt, per_bin, bins)
        })
        .collect();
    let s = model.effective_sensors();
    let root = (per_bin as f64).sqrt();
    let (sc, st) = (
        s.cable_sigma_m.max(1e-6) / root,
        s.tracker_sigma_m.max(5e-7) / root,
    );
    let sf = model.effective_friction().static_n.max(5e-3);
    let sigma = [sc, sc, sc, st, st, st, st, sf, sf, sf];
    let mut p = Problem {
        model,
        gains,
        statics,
        swings,
        params: params.clone(),
        scales: scales.clone(),
        start,
        measured,
        sigma,
        per_bin,
        x: vec![0.0; params.len()],
        cache: std::cell::RefCell::new(None),
    };
    // Twice: the second time each sensor group (encoders, trackers,
    // forces) weighted by how well the first fit matched it (what the
    // simulation cannot reproduce, the drives' stick-slip most, counts as
    // noise of that group).
    for pass in 0..2 {
        let (q, report) = levenberg_marquardt::LevenbergMarquardt::new()
            .with_patience(30)
            .minimize(p);
        p = q;
        if !report.termination.was_successful() {
            return Err(CalibrationError::Fit(format!(
                "the swing's fit did not converge ({:?})",
                report.termination
            )));
        }
        if pass == 0 {
            let r = p.residuals_at(&p.x).ok_or_else(|| {
                CalibrationError::Fit("the swing's fit left the plausible".into())
            })?;
            let mut acc = [(0.0f64, 0.0f64); 3];
            for (k, v) in r.iter().enumerate() {
                let g = match k % 10 {
                    0..=2 => 0,
                    3..=6 => 1,
                    _ => 2,
                };
                let raw = v * p.sigma[k % 10];
                if raw != 0.0 {
                    acc[g].0 += raw * raw;
                    acc[g].1 += 1.0;
                }
            }
            for c in 0..10 {
                let g = match c {
                    0..=2 => 0,
                    3..=6 => 1,
                    _ => 2,
                };
                let rms = (acc[g].0 / acc[g].1.max(1.0)).sqrt();
                p.sigma[c] = p.sigma[c].max(rms);
            }
            *p.cache.borrow_mut() = None;
        }
    }
    let j = jacobian(&p, &p.x)
        .ok_or_else(|| CalibrationError::Fit("the swing's fit left the plausible".into()))?;
    let r = p
        .residuals_at(&p.x)
        .ok_or_else(|| CalibrationError::Fit("the swing's fit left the plausible".into()))?;
    let dof = (r.len() as f64 - params.len() as f64).max(1.0);
    let s2 = r.iter().map(|v| v * v).sum::<f64>() / dof;
    let jtj = j.transpose() * &j;
    let inv = jtj.try_inverse().ok_or_else(|| {
        CalibrationError::Fit("the swing does not tell the parameters apart".into())
    })?;
    let v = p.values(&p.x);
    // What the swing saw: `l`, and the split `m2 − m1` (twice the step).
    let n = params.len();
    let gain: Vec<f64> = params
        .iter()
        .zip(&scales)
        .map(|(q, sc)| if *q == Param::L { *sc } else { 2.0 * sc })
        .collect();
    let cov = DMatrix::from_fn(n, n, |a, b| s2 * inv[(a, b)] * gain[a] * gain[b]);
    let (rows, values) = params
        .iter()
        .map(|q| match q {
            Param::L => (vec![(Param::L, 1.0)], v[0]),
            _ => (vec![(Param::M2, 1.0), (Param::M1, -1.0)], v[2] - v[1]),
        })
        .unzip();
    Ok(Prior { rows, values, cov })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{fit::fit_statics, run::measure_with, Groups, Request};
    use crate::config::{Disturbance, PlantTable};

    /// On the true plant the replayed swing reads what the plant read,
    /// period for period (ideal profile: no noise, no friction; to the
    /// micrometres of the statics' fix of the rest it starts from), and a
    /// period off it reads something else: the replay is aligned.
    #[test]
    fn the_swing_replayed_on_the_true_plant_is_the_recorded_one() {
        let cfg = Config {
            disturbance: Disturbance::Ideal,
            plant: Some(PlantTable {
                m1: Some(0.5 / 1.15),
                m2: Some(0.2 / 0.85),
                l: Some(0.303),
                ..Default::default()
            }),
            ..Config::default()
        };
        // The swings with the damping on (a driver that does not switch
        // the gains): the free swing's replay does not hold to the
        // micrometre (1.3 mm off after its three periods on this cell:
        // undamped, whatever the replay starts with otherwise stays).
        let session = measure_with(&cfg, &Request::default(), false).unwrap();
        let m = session.measured().unwrap();
        assert_eq!(m.swings.len(), 3);
        let held = Groups {
            l: false,
            ..Groups::ALL
        };
        let statics = fit_statics(&cfg, &m.readings, held, None).unwrap();
        // The second swing starts at the rest after the first (the first
        // starts as the calibration does, not at a measured rest).
        let rest = m.swing_rests[1].expect("with the damping on each swing ends at rest");
        let swing = Swing {
            rest: statics.r2[rest],
            ..m.swings[1].clone()
        };
        let truth = cfg.plant();
        let plant = candidate(&cfg, &statics, truth.l, truth.m1, truth.m2);
        let sim = simulate(&cfg, &cfg.start_gains(), &plant, &swing).unwrap();
        let worst = |shift: usize| {
            swing
                .samples
                .iter()
                .zip(&sim[shift..])
                .flat_map(|(a, b)| {
                    (0..4).map(move |t| (a.m.tracker_paths[t] - b.m.tracker_paths[t]).abs())
                })
                .fold(0.0f64, f64::max)
        };
        assert!(worst(0) < 1e-5, "{:e}", worst(0));
        assert!(worst(1) > 1e-4, "{:e}", worst(1));
        let prior = fit_swing(&cfg, &cfg.start_gains(), &statics, &[swing], Groups::ALL).unwrap();
        assert!(
            (prior.values[0] - truth.l).abs() < 1e-5,
            "{:?}",
            prior.values
        );
    }
}
