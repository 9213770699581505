//! How well the model fits the machine, live: the cable encoders' readings
//! against what the model predicts for them from the laser trackers and the
//! pendulum's physics, and the trackers' against what it predicts from the
//! cables. Beyond the paper.
//!
//! A model a few millimetres off the machine (a pulley where the drawing
//! does not put it, an encoder's zero, the rod's length) puts the
//! connection point the cables fix away from where the trackers and the
//! rod put it. The estimator then shows a tilt of the pendulum that is not
//! there. The rod is rigid and massless in the model (eq. 9-21), so the
//! reflector's acceleration plus gravity points along it: laterally
//! `r̈2 = k(t) (r1 − r2)` with `k = (g + r̈2,z) / (r1 − r2)_z`, exact in any
//! motion, at any swing. A misfit `β` of the cables' `r1` (`r1 = r1_true +
//! β`) shifts the trackers' `r2(t)` off that law by `−β ∬k`: over a window
//! the fit of `r2(t) = a + b t + ∬k (r1 − r2) − β ∬k` per lateral axis gives
//! `β` (as the estimator's blind-reference refinement does, with the exact
//! `k`); along the rod, its length: `β_z = |r1 − r2| − l` averaged.
//!
//! Reported: `cables_m`, the RMS over the three cables of `n_i · β` (what
//! each encoder reads minus what the model predicts from the trackers),
//! `trackers_m`, the RMS over the four trackers of `m_j · β`, over the last
//! second (two windows of [`WINDOW_S`]); `consistent` from a test of `β`
//! against the noise the sensors' σ's give the fit, with a floor for what
//! the estimator's lag adds in fast moves ([`FLOOR_M`]). It cannot be
//! judged (`None`) before a window has completed, while the estimate runs
//! on fewer sensors than the full set (a lost beam is not a model error;
//! a window rides through up to [`LOST_FRAMES_RIDDEN`] lost frames in a row
//! on the estimator's prediction: the link, not the sensors),
//! and for [`QUIET_S`] after a grip or a release (a payload resting on its
//! pad pushes the reflector up).
//!
//! A periodic block: input per tick the time, the [`Estimate`], whether it
//! is degraded; state the window's sums and the last two windows' fits;
//! output [`ModelResidual`]. No allocation.

use nalgebra::{Matrix3, Vector3};

use super::Estimate;

/// Length of one fit window, s.
pub const WINDOW_S: f64 = 0.5;

/// Lost frames in a row (a period without any reading: the link lost or
/// delayed it) a window rides through on the estimator's prediction; more,
/// and it starts again. A real-time link on a busy machine loses a frame
/// every few hundred milliseconds, a window is 500 periods long.
pub const LOST_FRAMES_RIDDEN: u32 = 5;

/// What a period's estimate rests on, for [`ModelFidelity::update`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reading {
    /// Every sensor.
    Full,
    /// Fewer sensors than the full set: not judged.
    Degraded,
    /// No reading at all this period (a lost frame): the prediction.
    Lost,
}

impl Reading {
    /// The reading of a period whose estimate is `degraded` (the
    /// estimator's own health) and whose measurement had `any` reading.
    pub fn of(degraded: bool, any: bool) -> Self {
        match (any, degraded) {
            (false, _) => Self::Lost,
            (true, true) => Self::Degraded,
            (true, false) => Self::Full,
        }
    }
}

/// How long after a grip or a release nothing is judged, s.
pub const QUIET_S: f64 = 1.5;

/// Smallest misfit (any component of `β`) that counts as a model error, m:
/// above what the estimator's lag leaves in the fastest moves of a correct
/// model (docs: `cabletwin experiment calibration`, "fidelity").
pub const FLOOR_M: f64 = 2e-4;

/// How many of the fit's σ a misfit must exceed to count.
pub const SIGMAS: f64 = 8.0;

/// The model's fidelity as [`ModelFidelity`] reports it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ModelResidual {
    /// RMS over the cables of what each encoder reads minus what the model
    /// predicts for it from the trackers and the pendulum's physics, over
    /// the last second, m.
    pub cables_m: f64,
    /// RMS over the trackers of what each reads minus what the model
    /// predicts from the cables, m.
    pub trackers_m: f64,
    /// The connection point as the cables put it less where the trackers
    /// and the pendulum put it (`β`), m.
    pub misfit_m: [f64; 3],
    /// Whether that is within what the sensors' noise explains; `None`
    /// while it cannot be judged (the first second, fewer sensors than the
    /// full set, just after a grip or a release).
    pub consistent: Option<bool>,
}

impl ModelResidual {
    /// Nothing judged yet.
    pub const UNKNOWN: Self = Self {
        cables_m: 0.0,
        trackers_m: 0.0,
        misfit_m: [0.0; 3],
        consistent: None,
    };
}

/// One window's fit: the misfit and its σ per component.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    beta: Vector3<f64>,
    sigma: Vector3<f64>,
    /// When the window ended, s.
    end: f64,
}

/// The sums of the window being gathered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Window {
    n: u32,
    /// From the window's start, s.
    t: f64,
    /// `∫k`, `∬k`; per lateral axis `∫k(r1 − r2)`, `∬k(r1 − r2)`.
    k_int: f64,
    k_double: f64,
    f_int: [f64; 2],
    f_double: [f64; 2],
    /// Last period's `k`, `k (r1 − r2)`.
    last_k: f64,
    last_f: [f64; 2],
    /// Normal equations in `(1, t, −∬k)` and their right-hand sides and
    /// `Σ y²` per axis.
    gram: [[f64; 3]; 3],
    rhs: [[f64; 3]; 2],
    yy: [f64; 2],
    /// `Σ (|r1 − r2| − l)` and its squares.
    len: f64,
    len2: f64,
}

/// The fidelity monitor (module doc).
#[derive(Debug, Clone)]
pub struct ModelFidelity {
    pulleys: [Vector3<f64>; 3],
    trackers: [Vector3<f64>; 4],
    l: f64,
    g: f64,
    window: Window,
    fits: [Option<Fit>; 2],
    /// The reflector's vertical velocity last period and its acceleration,
    /// low-passed.
    vz: Option<(f64, f64)>,
    quiet_until: f64,
    /// Lost frames in a row.
    lost: u32,
    out: ModelResidual,
}

/// Time constant of the reflector's vertical acceleration, s.
const ACCEL_TAU_S: f64 = 0.02;

impl ModelFidelity {
    /// A monitor of the model with these pulleys, trackers, rod `l` and
    /// gravity `g`.
    pub fn new(pulleys: [Vector3<f64>; 3], trackers: [Vector3<f64>; 4], l: f64, g: f64) -> Self {
        Self {
            pulleys,
            trackers,
            l,
            g,
            window: Window::default(),
            fits: [None; 2],
            vz: None,
            quiet_until: f64::NEG_INFINITY,
            lost: 0,
            out: ModelResidual::UNKNOWN,
        }
    }

    /// The last verdict.
    pub fn residual(&self) -> ModelResidual {
        self.out
    }

    /// Forgets what it has seen (the estimator restarted).
    pub fn reset(&mut self) {
        self.window = Window::default();
        self.fits = [None; 2];
        self.vz = None;
        self.out = ModelResidual::UNKNOWN;
    }

    /// A grip or a release at time `now`: the next [`QUIET_S`] are not judged.
    pub fn quiet(&mut self, now: f64) {
        self.quiet_until = now + QUIET_S;
        self.window = Window::default();
    }

    /// One period at time `now` (s, period `dt`) with estimate `e`, which
    /// rests on `reading`.
    pub fn update(&mut self, now: f64, dt: f64, e: &Estimate, reading: Reading) -> ModelResidual {
        self.lost = match reading {
            Reading::Lost => self.lost + 1,
            _ => 0,
        };
        let degraded = match reading {
            Reading::Full => false,
            Reading::Degraded => true,
            Reading::Lost => self.lost > LOST_FRAMES_RIDDEN,
        };
        let vz = e.reflector_velocity.z;
        let az = match self.vz {
            Some((v0, a)) => {
                let raw = (vz - v0) / dt;
                a + (raw - a) * (dt / (ACCEL_TAU_S + dt))
            }
            None => 0.0,
        };
        self.vz = Some((vz, az));
        let d = e.connection_point - e.reflector;
        if degraded || now < self.quiet_until || d.z <= 0.1 * self.l {
            self.window = Window::default();
            if now < self.quiet_until || degraded {
                self.out.consistent = None;
            }
            return self.out;
        }
        let k = (self.g + az) / d.z;
        let w = &mut self.window;
        let f = [k * d.x, k * d.y];
        if w.n > 0 {
            let k_before = w.k_int;
            w.k_int += (w.last_k + k) / 2.0 * dt;
            w.k_double += (k_before + w.k_int) / 2.0 * dt;
            for (a, fa) in f.iter().enumerate() {
                let before = w.f_int[a];
                w.f_int[a] += (w.last_f[a] + fa) / 2.0 * dt;
                w.f_double[a] += (before + w.f_int[a]) / 2.0 * dt;
            }
            w.t += dt;
        }
        w.last_k = k;
        w.last_f = f;
        let basis = [1.0, w.t, -w.k_double];
        for (i, bi) in basis.iter().enumerate() {
            for (j, bj) in basis.iter().enumerate() {
                w.gram[i][j] += bi * bj;
            }
        }
        for a in 0..2 {
            let y = e.reflector[a] - w.f_double[a];
            for (i, bi) in basis.iter().enumerate() {
                w.rhs[a][i] += bi * y;
            }
            w.yy[a] += y * y;
        }
        let len = d.norm() - self.l;
        w.len += len;
        w.len2 += len * len;
        w.n += 1;
        if w.t < WINDOW_S - 0.5 * dt {
            return self.out;
        }
        let done = *w;
        self.window = Window::default();
        if let Some(fit) = solve(&done, now) {
            self.fits = [self.fits[1], Some(fit)];
            self.out = self.verdict(now, &e.connection_point, &e.reflector);
        }
        self.out
    }

    /// The residual of the last second's windows, projected on the cables
    /// and the trackers as they see `r1` and `r2` now.
    fn verdict(&self, now: f64, r1: &Vector3<f64>, r2: &Vector3<f64>) -> ModelResidual {
        let mut beta = Vector3::zeros();
        let mut sigma = Vector3::zeros();
        let mut n = 0.0;
        for fit in self.fits.iter().flatten() {
            if now - fit.end <= 1.0 + 1e-9 {
                beta += fit.beta;
                sigma += fit.sigma;
                n += 1.0;
            }
        }
        if n == 0.0 {
            return ModelResidual::UNKNOWN;
        }
        beta /= n;
        sigma /= n;
        let consistent = (0..3).all(|i| beta[i].abs() <= (SIGMAS * sigma[i]).max(FLOOR_M));
        ModelResidual {
            cables_m: rms(self.pulleys.iter().map(|p| (p - r1).normalize().dot(&beta))),
            trackers_m: rms(self
                .trackers
                .iter()
                .map(|t| (r2 - t).normalize().dot(&beta))),
            misfit_m: beta.into(),
            consistent: Some(consistent),
        }
    }
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0.0), |(s, n), x| (s + x * x, n + 1.0));
    (s / n).sqrt()
}

/// The misfit of a window and its σ's, if the window determines them.
fn solve(w: &Window, end: f64) -> Option<Fit> {
    let n = f64::from(w.n);
    if w.n < 10 {
        return None;
    }
    let gram = Matrix3::from_fn(|i, j| w.gram[i][j]);
    let inv = gram.try_inverse()?;
    let mut beta = Vector3::zeros();
    let mut sigma = Vector3::zeros();
    for a in 0..2 {
        let rhs = Vector3::from(w.rhs[a]);
        let x = inv * rhs;
        // Residual sum of squares: Σy² − xᵀ Φᵀy.
        let rss = (w.yy[a] - x.dot(&rhs)).max(0.0);
        let var = rss / (n - 3.0);
        beta[a] = x[2];
        sigma[a] = (var * inv[(2, 2)]).max(0.0).sqrt();
    }
    beta.z = w.len / n;
    let var_len = (w.len2 / n - beta.z * beta.z).max(0.0);
    sigma.z = (var_len / n).sqrt();
    beta.iter()
        .chain(sigma.iter())
        .all(|v| v.is_finite())
        .then_some(Fit { beta, sigma, end })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::{run_goal, ClosedLoop, StageObserver, Tick};
    use crate::config::{Config, Disturbance, PlantTable};
    use crate::control::ControlOutput;
    use crate::faults::SensorFault;
    use crate::payload::Action;
    use crate::planning::planner::{Frame, GoalSpec};
    use crate::planning::settle::{dwell_s, Settle};
    use crate::planning::stages::{Arrival, GoalRun, Outcome};
    use crate::trajectory::Leg;

    /// Feeds the monitor from a closed-loop run; records what it said.
    struct Watch {
        m: ModelFidelity,
        dt: f64,
        now: f64,
        worst: f64,
        false_at: Option<f64>,
        judged: u64,
    }

    impl Watch {
        fn new(cfg: &Config) -> Self {
            Self {
                m: ModelFidelity::new(cfg.pulley_vectors(), cfg.tracker_vectors(), cfg.l, cfg.g),
                dt: cfg.dt(),
                now: 0.0,
                worst: 0.0,
                false_at: None,
                judged: 0,
            }
        }
    }

    impl StageObserver for Watch {
        fn tick(&mut self, t: &Tick, out: &ControlOutput, _moving: bool) {
            self.now = t.time;
            let r = self.m.update(
                t.time,
                self.dt,
                &out.estimate,
                Reading::of(t.degraded, true),
            );
            if let Some(c) = r.consistent {
                self.judged += 1;
                let b = Vector3::from(r.misfit_m);
                self.worst = self.worst.max(b.amax());
                if !c && self.false_at.is_none() {
                    self.false_at = Some(t.time);
                }
            }
        }
        fn gripped(&mut self, _: usize) {
            self.m.quiet(self.now);
        }
        fn released(&mut self, _: &crate::closed_loop::Release) {
            self.m.quiet(self.now);
        }
    }

    /// Jobs of pick and place on `cfg`'s robot for `seconds` of simulated
    /// time, a sensor fault injected at the start of each (a beam lost, two
    /// beams lost, a 5 mm outlier, an encoder stuck), watched throughout.
    fn run(cfg: &Config, seconds: f64) -> Watch {
        let mut cl = ClosedLoop::new(cfg).unwrap();
        let mut w = Watch::new(cfg);
        let home = cfg.start_reflector();
        let cell = cfg.effective_payloads();
        let spot = home + Vector3::new(-0.2, 0.2, -0.1);
        let far = home + Vector3::new(0.3, -0.2, 0.05);
        let pad = Vector3::from(cell[0].position);
        let job = [
            (pad, Some(Action::Grip)),
            (spot, Some(Action::Release)),
            (far, None),
            (spot, Some(Action::Grip)),
            (pad, Some(Action::Release)),
            (home, None),
        ];
        let mut k = 0;
        while cl.plant.pose().time < seconds {
            let now = cl.plant.pose().time;
            cl.plant.inject(SensorFault::in_turn(k, now + 0.5)).unwrap();
            if k % 4 == 1 {
                cl.plant.inject(SensorFault::in_turn(0, now + 0.5)).unwrap();
            }
            k += 1;
            let from = cl.controller.reference_now().pos;
            let legs: Vec<Leg> = job
                .iter()
                .map(|(t, _)| Leg {
                    target: *t,
                    duration: None,
                })
                .collect();
            let actions: Vec<_> = job.iter().map(|(_, a)| *a).collect();
            let stages = GoalSpec::new(
                legs.to_vec(),
                actions.to_vec(),
                Frame::Reflector,
                cl.controller.kind().profile(),
            )
            .plan(cfg, from, cl.plant.payloads())
            .unwrap();
            let arrival = Arrival::Settle(Settle::default(), dwell_s(cfg.l, cfg.g));
            let mut run = GoalRun::new(stages, arrival);
            if run_goal(&mut cl, cfg, &mut run, &mut w).unwrap() != Outcome::Succeeded {
                // Not settled (the short rod's stick-slip swing) or nothing
                // to grip: put down what is held and go on from there.
                if cl.plant.payloads().held().is_some() {
                    let _ = cl.plant.release();
                    cl.controller.carry(0.0);
                    w.m.quiet(w.now);
                }
            }
        }
        w
    }

    fn robot(toml: &str, d: Disturbance, kind: crate::ControllerKind) -> Config {
        Config {
            disturbance: d,
            ..Config::from_toml_str(toml).unwrap()
        }
        .with_controller(kind)
    }

    /// On a correct model the monitor never says inconsistent: ten minutes
    /// of pick and place in each disturbance profile with faults injected
    /// (a lost beam is not a model error), and a minute on each of the
    /// other robots.
    #[test]
    fn a_correct_cell_never_looks_inconsistent_through_goals_payloads_and_faults() {
        use crate::ControllerKind::*;
        let cases = [
            ("", Disturbance::Ideal, Flat, 600.0),
            ("", Disturbance::Sensors, ElLqr, 600.0),
            ("", Disturbance::Realistic, ElLqr, 600.0),
            ("", Disturbance::Realistic, ElLqrZvd, 60.0),
            (
                include_str!("../../../configs/heavy.toml"),
                Disturbance::Sensors,
                Flat,
                60.0,
            ),
            (
                include_str!("../../../configs/long-rod.toml"),
                Disturbance::Realistic,
                ElLqr,
                60.0,
            ),
            (
                include_str!("../../../configs/short-rod.toml"),
                Disturbance::Realistic,
                Flat,
                60.0,
            ),
        ];
        for (toml, d, kind, seconds) in cases {
            let cfg = robot(toml, d, kind);
            let w = run(&cfg, seconds);
            assert!(
                w.judged as f64 > 0.5 * seconds / cfg.dt(),
                "judged {} periods",
                w.judged
            );
            assert_eq!(
                w.false_at,
                None,
                "{d:?} {kind}: a false alarm (worst misfit {:.1} um)",
                w.worst * 1e6
            );
            assert!(
                w.worst < FLOOR_M / 3.0,
                "{d:?} {kind}: misfit {:.1} um",
                w.worst * 1e6
            );
        }
    }

    /// Every pulley coordinate 3 mm off the model (seeded signs) is flagged
    /// within 2 s of the start, on every robot, at rest and moving.
    #[test]
    fn a_3mm_pulley_error_is_flagged_within_two_seconds() {
        for toml in [
            "",
            include_str!("../../../configs/heavy.toml"),
            include_str!("../../../configs/long-rod.toml"),
            include_str!("../../../configs/short-rod.toml"),
        ] {
            for seed in 0..4u32 {
                let mut cfg = robot(toml, Disturbance::Realistic, crate::ControllerKind::ElLqr);
                let mut p = cfg.pulleys;
                for (i, q) in p.iter_mut().enumerate() {
                    for (k, c) in q.iter_mut().enumerate() {
                        let bit = (seed.wrapping_mul(2_654_435_761) >> (i * 3 + k)) & 1;
                        *c += if bit == 0 { 3e-3 } else { -3e-3 };
                    }
                }
                cfg.plant = Some(PlantTable {
                    pulleys: Some(p),
                    ..PlantTable::default()
                });
                let w = run(&cfg, 2.0);
                let at = w.false_at.unwrap_or(f64::INFINITY);
                assert!(
                    at <= 2.0,
                    "seed {seed}: flagged at {at} s, misfit {:.0} um",
                    w.worst * 1e6
                );
            }
        }
    }

    /// Over a real-time link that loses a frame now and then (one in 150
    /// periods, both ways), the monitor still judges a correct model
    /// consistent at rest and flags a 3 mm pulley error; a longer outage
    /// than [`LOST_FRAMES_RIDDEN`] is not judged.
    #[test]
    fn lost_frames_now_and_then_are_ridden_through_and_an_outage_is_not_judged() {
        let verdicts = |cfg: &Config, outage: bool| {
            let mut cl = ClosedLoop::new(cfg).unwrap();
            let mut m =
                ModelFidelity::new(cfg.pulley_vectors(), cfg.tracker_vectors(), cfg.l, cfg.g);
            let mut last = ModelResidual::UNKNOWN;
            let mut judged = 0;
            for k in 0..3000u32 {
                let lost = if outage { k >= 2900 } else { k % 150 == 75 };
                let (t, out) = cl.step_over_link(lost, lost).unwrap();
                last = m.update(
                    t.time,
                    cfg.dt(),
                    &out.estimate,
                    Reading::of(t.degraded, !lost),
                );
                judged += u32::from(last.consistent.is_some());
            }
            (last, judged)
        };
        let cfg = Config::default();
        let (r, judged) = verdicts(&cfg, false);
        assert_eq!(r.consistent, Some(true), "{r:?}");
        assert!(judged > 2000, "judged {judged} of 3000 periods");
        let mut off = cfg.clone();
        let mut p = cfg.pulleys;
        p[0][0] += 3e-3;
        p[1][2] -= 3e-3;
        off.plant = Some(PlantTable {
            pulleys: Some(p),
            ..PlantTable::default()
        });
        assert_eq!(verdicts(&off, false).0.consistent, Some(false));
        assert_eq!(verdicts(&cfg, true).0.consistent, None, "a 0.1 s outage");
    }
}
