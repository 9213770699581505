//! The preview: a planned goal run on a copy of the twin, in simulated time,
//! from the state the estimator has now, before the robot carries it out.
//! Beyond the paper.
//!
//! The copy is the simulated plant of the config (its model, friction and
//! sensor noise, with its own seed) started in the estimated state, the
//! payloads where the server knows them, and a fresh controller of the gains
//! in use (or candidate gains) taking over there. The goal's stages run as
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
    /// The trajectories at [`SAMPLE_HZ`].
    pub samples: PreviewSamples,
}

/// Gathers a [`GoalReport`] from the ticks of [`run_goal`] and of the tail.
#[derive(Debug, Clone)]
pub struct GoalRecorder {
    report: GoalReport,
    t0: f64,
    every: u64,
    n: u64,
    last_path_end: Option<f64>,
    in_tail: bool,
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
                samples: PreviewSamples::default(),
            },
            t0,
            every: ((1.0 / (SAMPLE_HZ * dt)).round() as u64).max(1),
            n: 0,
            last_path_end: None,
            in_tail: false,
        }
    }

    fn record(&mut self, t: &Tick) {
        let r = &mut self.report;
        let swing = t.angles[0].hypot(t.angles[1]);
        r.max_swing_rad = r.max_swing_rad.max(swing);
        if self.in_tail {
            r.residual_swing_rad = r.residual_swing_rad.max(swing);
        } else {
            let e = (Vector3::from(t.reference) - Vector3::from(t.reflector)).norm();
            r.max_tracking_error_m = r.max_tracking_error_m.max(e);
        }
        for f in t.forces {
            r.min_cable_force_n = r.min_cable_force_n.min(f);
            r.max_cable_force_n = r.max_cable_force_n.max(f);
        }
        r.saturated_ticks += u64::from(t.saturated);
        if self.n.is_multiple_of(self.every) {
            let s = &mut r.samples;
            s.time.push(t.time - self.t0);
            s.reference.push(t.reference);
            s.reflector.push(t.reflector);
            s.cable_forces.push(t.forces);
            s.pendulum.push(t.angles);
        }
        self.n += 1;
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
/// the goal has ended under `settle` and [`TAIL_S`] after. The copy's
/// sensors are seeded with `cfg.seed +` [`SEED_OFFSET`].
pub fn preview(
    cfg: &Config,
    mut controller: Controller,
    start: &PreviewStart,
    stages: Vec<Stage>,
    settle: Settle,
) -> GoalReport {
    let robot = CableRobot::starting_from(cfg, start.state, start.layout.clone());
    let seeded = Config {
        seed: cfg.seed.wrapping_add(SEED_OFFSET),
        ..cfg.clone()
    };
    let plant = SimPlant::with_robot(&seeded, robot);
    let truth = plant.truth();
    controller.start_at(truth.connection_point, start.reference);
    controller.carry(start.layout.carried_mass());
    let mut cl = ClosedLoop::from_parts(plant, controller);
    let planned: f64 = stages.iter().map(|s| s.path.duration()).sum();
    GoalRecorder::new(truth.time, cfg.dt(), planned).run(&mut cl, cfg, stages, settle)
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
