//! The preview: a planned goal run on a copy of the twin, in simulated time,
//! from the state the estimator has now, before the robot carries it out.
//! Beyond the paper.
//!
//! The copy is the simulated plant of the config (its model and friction)
//! started in the estimated state, the payloads where the server knows
//! them, and a fresh controller of the gains in use (or candidate gains)
//! taking over there. [`preview`] runs it as the loop runs: the sensors
//! with their noise models (their own seed) and the controller's
//! estimator ([`Sensing::Noisy`]). [`preview_exact_first`], the quick
//! preview a caller may ask for, first runs the nominal closed loop: the
//! copy sensed exactly ([`Sensing::Exact`]: the law gets the plant's own
//! state, delayed as the sensors' readings are, in place of the
//! estimator's filtering of noisy readings of a model that is the plant),
//! at about half the cost a period, whose figures predict the noisy run's
//! within what the noise and the estimator's lag move them by (a test
//! compares the two); where the noise can decide whether the goal
//! settles, it runs again with them (the exact run did not succeed, or it
//! ends nearer its settle tolerances than [`EXACT_MARGIN`] of them). The goal's stages run as
//! the server runs them (the stage engine [`GoalRun`], driven by [`run_goal`]: settle, grip, release); the
//! figures come from the copy's ground truth, gathered by [`GoalRecorder`],
//! which the `preview` experiment also puts on the run that follows to
//! measure the agreement.

use nalgebra::Vector3;
use serde::Serialize;

use crate::closed_loop::{run_goal, ClosedLoop, Release, StageObserver, Tick};
use crate::config::Config;
use crate::control::{ControlOutput, Controller};
use crate::estimator::Estimate;
use crate::payload::Layout;
use crate::planning::planner::Stage;
use crate::planning::settle::{dwell_s, Settle};
use crate::planning::stages::{Arrival, GoalRun, Outcome};
use crate::plant::PendulumState;
use crate::sim::{CableRobot, SimPlant};
use crate::trajectory::Reference;

/// Rate of [`PreviewSamples`], Hz.
pub const SAMPLE_HZ: f64 = 50.0;

/// How long the run goes on after the goal has ended (the window of
/// [`GoalReport::residual_swing_rad`]), s.
pub const TAIL_S: f64 = 1.0;

/// Added to the config's seed for the copy's sensors: a preview sees other
/// noise than the plant it predicts (and the same for the same request).
pub const SEED_OFFSET: u64 = 0x5eed;

/// The share of the goal's settle tolerances ([`Settle`]) the exactly
/// sensed copy's residual swing and final error must stay within for its
/// figures to be the preview's. Nearer to them the sensors' noise decides
/// whether the goal settles: on the short-rod robot the exact copy holds
/// 0.15-0.34 mrad after its moves where the noisy loop keeps 0.23-0.30
/// mrad, above the 0.2 mrad tolerance, and is aborted (the noise adds up
/// to 0.13 mrad there, 0.01-0.03 mrad on the other robots).
pub const EXACT_MARGIN: f64 = 0.5;

/// How the copy's controller learns the copy's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sensing {
    /// The plant's state, delayed as the sensors' readings are, given to
    /// the law whole ([`SimPlant::sense_exactly`]): no noise, no estimator.
    Exact,
    /// The config's sensors with their noise (seeded with the config's
    /// seed + [`SEED_OFFSET`]) and the controller's estimator, as the
    /// server's loop runs.
    #[default]
    Noisy,
    /// The config's sensors without their noise and the controller's
    /// estimator: what the estimator's own lag does to the closed loop
    /// (for measuring [`Sensing::Exact`] against; it costs what
    /// [`Sensing::Noisy`] costs).
    NoiseFree,
}

/// Where the copy of the twin starts.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewStart {
    /// The 5-DoF state `[x y z θ φ ẋ ẏ ż θ̇ φ̇]`.
    pub state: PendulumState,
    /// The reflector's reference now, m (where the controller holds it).
    pub reference: Vector3<f64>,
    /// Where the payloads are; the held one hangs at the reflector (a mass
    /// that is not one of the cell's: [`Layout::carrying`]).
    pub layout: Layout,
}

impl PreviewStart {
    /// The state of estimate `est`, the reference `reference`.
    pub fn from_estimate(est: &Estimate, reference: Vector3<f64>, layout: Layout) -> Self {
        let (r1, v1) = (est.connection_point, est.connection_point_velocity);
        let state = PendulumState::from_column_slice(&[
            r1.x,
            r1.y,
            r1.z,
            est.theta,
            est.phi,
            v1.x,
            v1.y,
            v1.z,
            est.theta_dot,
            est.phi_dot,
        ]);
        Self {
            state,
            reference,
            layout,
        }
    }

    /// At rest with the reflector at `reflector` (hanging straight down).
    pub fn at_rest(cfg: &Config, reflector: Vector3<f64>, layout: Layout) -> Self {
        let r1 = reflector + Vector3::new(0.0, 0.0, cfg.l);
        Self {
            state: crate::plant::PendulumParams::rest_at(&r1),
            reference: reflector,
            layout,
        }
    }
}

/// The trajectories of a run at [`SAMPLE_HZ`] (truth), columns of equal length.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PreviewSamples {
    /// From the start of the run, s.
    pub time: Vec<f64>,
    /// The reflector's reference, m.
    pub reference: Vec<[f64; 3]>,
    /// The reflector, m.
    pub reflector: Vec<[f64; 3]>,
    /// The commanded cable forces, N.
    pub cable_forces: Vec<[f64; 3]>,
    /// The pendulum angles θ, φ, rad.
    pub pendulum: Vec<[f64; 2]>,
}

/// The figures of one goal run, from the plant's ground truth: the
/// preview's prediction, or what the run that followed did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GoalReport {
    /// The stages' paths, s.
    pub planned_duration: f64,
    /// Largest |reference − reflector| until the goal ended, m.
    pub max_tracking_error_m: f64,
    /// Largest pendulum swing `√(θ² + φ²)` of the whole run, rad.
    pub max_swing_rad: f64,
    /// Largest swing in the [`TAIL_S`] after the goal ended, rad.
    pub residual_swing_rad: f64,
    /// |final target − reflector| at the end of the run, m.
    pub final_error_m: f64,
    /// From the end of the last path until the goal settled, s (`None`:
    /// it was aborted).
    pub settling_time_s: Option<f64>,
    /// Smallest commanded cable force, N.
    pub min_cable_force_n: f64,
    /// Largest commanded cable force, N.
    pub max_cable_force_n: f64,
    /// Control periods with a force at a limit.
    pub saturated_ticks: u64,
    /// `"succeeded"`, `"aborted"` (the server's abort: did not settle in
    /// time, nothing to grip, ...) or `"fault"` (the controller refused a
    /// measurement or the loop diverged: the server would go to `fault`).
    pub outcome: &'static str,
    /// Why it was aborted or faulted.
    pub reason: Option<String>,
    /// The releases, in order: payload index, where it was set down, its
    /// target and the swing at the release.
    #[serde(skip)]
    pub releases: Vec<Release>,
    /// How the run was sensed: `"exact"` ([`Sensing::Exact`]) or
    /// `"noisy"` (the sensors with their noise and the estimator: the
    /// robot's own runs, [`Sensing::Noisy`] and [`Sensing::NoiseFree`]).
    pub sensing: &'static str,
    /// The trajectories at [`SAMPLE_HZ`].
    pub samples: PreviewSamples,
}

/// Gathers a [`GoalReport`] from the ticks of [`run_goal`] and of the tail.
#[derive(Debug, Clone)]
pub struct GoalRecorder {
    report: GoalReport,
    t0: f64,
    every: u64,
    /// Ticks until the next sample (0: this one).
    to_sample: u64,
    /// The largest swing of the run and of the tail.
    swing: LargestSwing,
    residual: LargestSwing,
    /// The largest `|reference − reflector|²` until the goal ended, m².
    tracking2: f64,
    last_path_end: Option<f64>,
    in_tail: bool,
}

/// The largest `√(θ² + φ²)` of a run's ticks, as `f64::hypot` gives it,
/// with `hypot` called only for a tick that may reach it: one whose
/// `θ² + φ²` is below `(largest (1 − 1e-9))²` has a swing below the
/// largest whatever the rounding of either (both are within a few units
/// of the last place, 1e-9 is millions of them), so the figure is the
/// maximum of every tick's `hypot` to the bit, at the cost of two
/// products a tick in a run that does not swing wider.
#[derive(Debug, Clone, Copy)]
struct LargestSwing {
    max: f64,
    /// `θ² + φ²` below which a tick's swing cannot reach `max`.
    below: f64,
}

impl LargestSwing {
    const NONE: Self = Self {
        max: 0.0,
        below: 0.0,
    };

    #[inline]
    fn add(&mut self, [theta, phi]: [f64; 2]) {
        if theta * theta + phi * phi < self.below {
            return;
        }
        let swing = theta.hypot(phi);
        if swing > self.max {
            self.max = swing;
            let b = swing * (1.0 - 1e-9);
            self.below = b * b;
        } else {
            // A NaN swing (a diverging loop) is kept as `f64::max` keeps
            // it: not at all; nothing else reaches here but a tie.
            self.max = self.max.max(swing);
        }
    }
}

impl GoalRecorder {
    /// A recorder for a run that starts at simulated time `t0` with control
    /// period `dt`, of stages planned to take `planned_duration`.
    pub fn new(t0: f64, dt: f64, planned_duration: f64) -> Self {
        Self {
            report: GoalReport {
                planned_duration,
                max_tracking_error_m: 0.0,
                max_swing_rad: 0.0,
                residual_swing_rad: 0.0,
                final_error_m: 0.0,
                settling_time_s: None,
                min_cable_force_n: f64::INFINITY,
                max_cable_force_n: f64::NEG_INFINITY,
                saturated_ticks: 0,
                outcome: "succeeded",
                reason: None,
                releases: Vec::new(),
                sensing: "noisy",
                samples: PreviewSamples::default(),
            },
            t0,
            every: ((1.0 / (SAMPLE_HZ * dt)).round() as u64).max(1),
            to_sample: 0,
            swing: LargestSwing::NONE,
            residual: LargestSwing::NONE,
            tracking2: 0.0,
            last_path_end: None,
            in_tail: false,
        }
    }

    /// One tick's figures. The largest tracking error is kept squared
    /// (`norm` is the square root of `norm_squared`, which rounds
    /// monotonically: the root of the largest square is the largest
    /// root, to the bit) and the swings by [`LargestSwing`]; the report
    /// takes them when the run ends ([`GoalRecorder::run`]).
    #[inline]
    fn record(&mut self, t: &Tick) {
        self.swing.add(t.angles);
        if self.in_tail {
            self.residual.add(t.angles);
        } else {
            let e2 = (Vector3::from(t.reference) - Vector3::from(t.reflector)).norm_squared();
            self.tracking2 = self.tracking2.max(e2);
        }
        let r = &mut self.report;
        for f in t.forces {
            r.min_cable_force_n = r.min_cable_force_n.min(f);
            r.max_cable_force_n = r.max_cable_force_n.max(f);
        }
        r.saturated_ticks += u64::from(t.saturated);
        if self.to_sample == 0 {
            let s = &mut r.samples;
            s.time.push(t.time - self.t0);
            s.reference.push(t.reference);
            s.reflector.push(t.reflector);
            s.cable_forces.push(t.forces);
            s.pendulum.push(t.angles);
            self.to_sample = self.every;
        }
        self.to_sample -= 1;
    }

    /// Runs `stages` on `cl` under `settle`, then [`TAIL_S`] more, and
    /// returns the figures; a loop that fails ends the run there, with
    /// outcome `"fault"` and the figures until then.
    pub fn run(
        mut self,
        cl: &mut ClosedLoop,
        cfg: &Config,
        stages: Vec<Stage>,
        settle: Settle,
    ) -> GoalReport {
        let target = stages.last().map(|s| s.path.end());
        let mut run = GoalRun::new(stages, Arrival::Settle(settle, dwell_s(cfg.l, cfg.g)));
        let ran = run_goal(cl, cfg, &mut run, &mut self).and_then(|outcome| {
            if let Outcome::Aborted { reason, .. } = outcome {
                self.report.outcome = "aborted";
                self.report.reason = Some(reason.to_string());
                self.report.settling_time_s = None;
            }
            self.in_tail = true;
            let until = cl.plant.pose().time + TAIL_S;
            cl.run_until(until, |t| self.record(t))
        });
        if let Err(e) = ran {
            self.report.outcome = "fault";
            self.report.reason = Some(format!("the server would fault: {e}"));
            self.report.settling_time_s = None;
        }
        let truth = cl.plant.truth();
        let target = target.unwrap_or_else(|| cl.controller.reference_now().pos);
        self.report.final_error_m = (target - truth.reflector).norm();
        self.report.max_tracking_error_m = self.tracking2.sqrt();
        self.report.max_swing_rad = self.swing.max;
        self.report.residual_swing_rad = self.residual.max;
        self.report
    }
}

impl StageObserver for GoalRecorder {
    fn tick(&mut self, t: &Tick, _out: &ControlOutput, moving: bool) {
        if moving {
            self.last_path_end = None;
        } else if self.last_path_end.is_none() {
            self.last_path_end = Some(t.time);
        }
        self.record(t);
    }

    fn settled(&mut self, _stage: usize, time: f64) {
        self.report.settling_time_s = self.last_path_end.map(|end| time - end);
    }

    fn released(&mut self, r: &Release) {
        self.report.releases.push(*r);
    }
}

/// Runs `stages` (planned from `start.reference`) on a copy of the twin of
/// `cfg` in `start`, with `controller` (the gains in use or the candidate
/// ones, at rest at the config's start: it is moved to `start` here), until
/// the goal has ended under `settle` and [`TAIL_S`] after, the sensors
/// with their noise and the controller's estimator ([`Sensing::Noisy`]).
pub fn preview(
    cfg: &Config,
    controller: Controller,
    start: &PreviewStart,
    stages: Vec<Stage>,
    settle: Settle,
) -> GoalReport {
    preview_sensed(cfg, controller, start, stages, settle, Sensing::Noisy)
}

/// [`preview`] at about half the cost where the noise does not decide the
/// settle: sensed exactly ([`Sensing::Exact`]), and again with the
/// sensors' noise where the exact run did not succeed or ends with its
/// residual swing or final error beyond [`EXACT_MARGIN`] of `settle`'s
/// tolerances (the noise may decide the settle there).
pub fn preview_exact_first(
    cfg: &Config,
    controller: Controller,
    start: &PreviewStart,
    stages: Vec<Stage>,
    settle: Settle,
) -> GoalReport {
    let Some(spare) = controller.at_rest() else {
        return preview_sensed(cfg, controller, start, stages, settle, Sensing::Noisy);
    };
    let exact = preview_sensed(
        cfg,
        controller,
        start,
        stages.clone(),
        settle,
        Sensing::Exact,
    );
    let clear = exact.outcome == "succeeded"
        && exact.residual_swing_rad <= EXACT_MARGIN * settle.swing_rad
        && exact.final_error_m <= EXACT_MARGIN * settle.position_m;
    if clear {
        exact
    } else {
        preview_sensed(cfg, spare, start, stages, settle, Sensing::Noisy)
    }
}

/// [`preview`] with the copy sensed as `sensing` says; noisy sensors are
/// seeded with `cfg.seed +` [`SEED_OFFSET`].
pub fn preview_sensed(
    cfg: &Config,
    mut controller: Controller,
    start: &PreviewStart,
    stages: Vec<Stage>,
    settle: Settle,
    sensing: Sensing,
) -> GoalReport {
    let robot = CableRobot::starting_from(cfg, start.state, start.layout.clone());
    let mut seeded = Config {
        seed: cfg.seed.wrapping_add(SEED_OFFSET),
        ..cfg.clone()
    };
    if sensing == Sensing::NoiseFree {
        seeded.sensors.cable_sigma_m = 0.0;
        seeded.sensors.tracker_sigma_m = 0.0;
    }
    let mut plant = SimPlant::with_robot(&seeded, robot);
    if sensing == Sensing::Exact {
        plant.sense_exactly();
    }
    let truth = plant.truth();
    controller.start_at(truth.connection_point, start.reference);
    controller.carry(start.layout.carried_mass());
    let mut cl = ClosedLoop::from_parts(plant, controller);
    let planned: f64 = stages.iter().map(|s| s.path.duration()).sum();
    let mut report =
        GoalRecorder::new(truth.time, cfg.dt(), planned).run(&mut cl, cfg, stages, settle);
    if sensing == Sensing::Exact {
        report.sensing = "exact";
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Disturbance;
    use crate::planning::planner::{Frame, GoalSpec};
    use crate::trajectory::Leg;

    fn plan(cfg: &Config, from: Vector3<f64>, to: Vector3<f64>, d: Option<f64>) -> Vec<Stage> {
        let legs = [Leg {
            target: to,
            duration: d,
        }];
        let layout = Layout::new(&cfg.effective_payloads());
        let profile = Controller::new(cfg).unwrap().kind().profile();
        GoalSpec::new(legs.to_vec(), vec![None], Frame::Reflector, profile)
            .plan(cfg, from, &layout)
            .unwrap()
    }

    /// From rest at the start, the preview of the headline move is the
    /// run itself up to the sensors' noise: it settles, the figures are
    /// those of a real move (tracking error under a millimetre, no
    /// saturation), and the samples come at 50 Hz.
    #[test]
    fn a_preview_from_rest_settles_where_the_goal_ends() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let s = cfg.start_reflector();
        let to = s + Vector3::new(0.1, 0.0, 0.0);
        let stages = plan(&cfg, s, to, Some(3.0));
        let start = PreviewStart::at_rest(&cfg, s, Layout::new(&cfg.effective_payloads()));
        let settle = Settle {
            position_m: 2e-4,
            ..Settle::default()
        };
        let r = preview(&cfg, Controller::new(&cfg).unwrap(), &start, stages, settle);
        assert_eq!(r.outcome, "succeeded", "{:?}", r.reason);
        assert!((r.planned_duration - 3.0).abs() < 1e-9);
        let settling = r.settling_time_s.expect("settled");
        assert!(settling > 0.0 && settling < 5.0, "{settling}");
        assert!(r.final_error_m < 2e-4, "{}", r.final_error_m);
        assert!(
            r.max_tracking_error_m > 1e-6 && r.max_tracking_error_m < 1e-3,
            "{r:#?}"
        );
        assert!(r.max_swing_rad > 1e-4, "the move swings the pendulum");
        assert!(r.residual_swing_rad < r.max_swing_rad);
        assert!(r.min_cable_force_n > cfg.force_min && r.max_cable_force_n < cfg.force_max);
        assert_eq!(r.saturated_ticks, 0);
        let n = r.samples.time.len();
        let total = r.samples.time[n - 1];
        assert!((total - (3.0 + settling + TAIL_S)).abs() < 0.05, "{total}");
        assert!((n as f64 - total * SAMPLE_HZ).abs() <= 2.0, "{n} samples");
        let last = r.samples.reflector[n - 1];
        assert!((Vector3::from(last) - to).norm() < 2e-4);
    }

    /// Sensed exactly, the preview predicts the figures of the loop with
    /// the noisy sensors and the estimator (what the preview ran before)
    /// to within what the noise and the estimator's lag move them by
    /// (`bench/examples/preview_sensing.rs` sets them side by side on more
    /// moves): a 5 s move of 0.4 m with el_lqr and with flat, which are
    /// not the same run (the noisy one's samples differ).
    #[test]
    fn sensed_exactly_the_preview_predicts_the_noisy_loop() {
        use crate::config::ControllerKind;
        for kind in [ControllerKind::ElLqr, ControllerKind::Flat] {
            let cfg = Config {
                controller: kind,
                ..Config::default()
            };
            let s = cfg.start_reflector();
            let layout = Layout::new(&cfg.effective_payloads());
            let run = |sensing| {
                let stages = plan(&cfg, s, s + Vector3::new(0.4, 0.0, 0.0), Some(5.0));
                let start = PreviewStart::at_rest(&cfg, s, layout.clone());
                let c = Controller::new(&cfg).unwrap();
                preview_sensed(&cfg, c, &start, stages, Settle::default(), sensing)
            };
            let (noisy, exact) = (run(Sensing::Noisy), run(Sensing::Exact));
            assert_eq!(exact.outcome, "succeeded", "{kind:?}: {:?}", exact.reason);
            assert_eq!(exact.outcome, noisy.outcome);
            assert_ne!(exact.samples.reflector, noisy.samples.reflector);
            let near =
                |a: f64, b: f64, rel: f64, floor: f64| (a - b).abs() <= (rel * b.abs()).max(floor);
            let (e, n) = (&exact, &noisy);
            assert!(
                near(e.max_tracking_error_m, n.max_tracking_error_m, 0.05, 25e-6),
                "{kind:?}: tracking {} against {}",
                e.max_tracking_error_m,
                n.max_tracking_error_m
            );
            assert!(
                near(e.max_swing_rad, n.max_swing_rad, 0.02, 2e-4),
                "{kind:?}: swing {} against {}",
                e.max_swing_rad,
                n.max_swing_rad
            );
            for (a, b) in [
                (e.max_cable_force_n, n.max_cable_force_n),
                (e.min_cable_force_n, n.min_cable_force_n),
            ] {
                assert!(near(a, b, 0.0, 0.1), "{kind:?}: force {a} against {b}");
            }
            let (ts, tn) = (e.settling_time_s.unwrap(), n.settling_time_s.unwrap());
            assert!(
                near(ts, tn, 0.0, 0.4),
                "{kind:?}: settling {ts} against {tn}"
            );
            assert_eq!(e.saturated_ticks, n.saturated_ticks);
        }
    }

    /// Where the exact copy ends well within the settle tolerances its
    /// figures are the preview's (the built-in robot's 5 s move); where
    /// the sensors' noise decides the settle (the short rod's pendulum,
    /// which the noise keeps swinging above 0.2 mrad) the preview runs
    /// with them and predicts the abort the exact copy would miss.
    #[test]
    fn the_noise_is_simulated_where_it_decides_the_settle() {
        let short = Config::from_toml_str(include_str!("../../configs/short-rod.toml")).unwrap();
        for (cfg, sensing, outcome) in [
            (Config::default(), "exact", "succeeded"),
            (short, "noisy", "aborted"),
        ] {
            let s = cfg.start_reflector();
            let layout = Layout::new(&cfg.effective_payloads());
            let stages = plan(&cfg, s, s + Vector3::new(0.4, 0.0, 0.0), Some(5.0));
            let start = PreviewStart::at_rest(&cfg, s, layout);
            let settle = Settle::default();
            let c = Controller::new(&cfg).unwrap();
            let r = preview_exact_first(&cfg, c, &start, stages.clone(), settle);
            assert_eq!((r.sensing, r.outcome), (sensing, outcome), "{:?}", r.reason);
            let c = Controller::new(&cfg).unwrap();
            let exact = preview_sensed(&cfg, c, &start, stages, settle, Sensing::Exact);
            assert_eq!(exact.outcome, "succeeded");
            assert_eq!(
                exact.residual_swing_rad <= EXACT_MARGIN * settle.swing_rad,
                sensing == "exact",
                "{}",
                exact.residual_swing_rad
            );
        }
    }

    /// A copy started swinging and off its reference: the preview starts
    /// from that state (the swing is there in the first samples) and damps
    /// it, and a copy started at rest sees a smaller swing.
    #[test]
    fn a_preview_starts_from_the_state_it_is_given() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let s = cfg.start_reflector();
        let layout = Layout::new(&cfg.effective_payloads());
        let rest = PreviewStart::at_rest(&cfg, s, layout.clone());
        let mut swinging = rest.clone();
        swinging.state[3] = 0.01;
        let run = |start: &PreviewStart| {
            let stages = plan(&cfg, s, s + Vector3::new(0.0, 0.05, 0.0), Some(3.0));
            preview(
                &cfg,
                Controller::new(&cfg).unwrap(),
                start,
                stages,
                Settle::default(),
            )
        };
        let (a, b) = (run(&rest), run(&swinging));
        assert!(
            b.samples.pendulum[0][0] > 0.009,
            "{:?}",
            b.samples.pendulum[0]
        );
        assert!(
            b.max_swing_rad > 0.009 && a.max_swing_rad < 0.005,
            "{} {}",
            a.max_swing_rad,
            b.max_swing_rad
        );
        assert_eq!(b.outcome, "succeeded", "{:?}", b.reason);
    }
}
