//! The `pickplace` experiment (docs/experiments.md): every payload of the
//! cell picked, carried 120° further round the cell's axis at the same
//! height, set down, and the robot back at its start between payloads; then
//! all go back. Each cycle is one goal of three legs (grip at the payload,
//! release at its place spot, the start), planned by [`GoalSpec::plan`](crate::planning::planner::GoalSpec::plan) with
//! the shortest durations within the limits, each stage ended only once
//! settled ([`crate::planning::settle::SettleWatch`], the goal defaults), as the server runs goals.
//! The figures come from the plant's ground truth.

use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use crate::closed_loop::{run_goal, ClosedLoop, Release, StageObserver};
use crate::config::Config;
use crate::config::ControllerKind;
use crate::control::{ControlOutput, Controller};
use crate::experiments::scenario::ScenarioError;
use crate::payload::{Action, Placement};
use crate::planning::planner::{Frame, GoalError, GoalSpec};
use crate::planning::settle::{dwell_s, Settle};
use crate::planning::stages::{Arrival, GoalRun, Outcome};
use crate::trajectory::Leg;

/// The figures of `pickplace` (fields of docs/api.md).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PickPlaceReport {
    /// The controller.
    pub controller: ControllerKind,
    /// How the legs were timed (the config's `limits.profile`).
    pub profile: crate::config::Timing,
    /// Cycles run (two per payload: there and back).
    pub cycles: usize,
    /// Mean time of a cycle, start to start, settled, s.
    pub cycle_time_s: f64,
    /// `60 / cycle_time_s`.
    pub picks_per_minute: f64,
    /// Largest placement error, m.
    pub max_place_error_m: f64,
    /// Largest pendulum swing at a release, rad.
    pub max_release_swing_rad: f64,
    /// Largest |reference − reflector| while a path runs, m.
    pub max_tracking_error_m: f64,
    /// Largest commanded cable force, N.
    pub max_cable_force_n: f64,
    /// Control periods with a force at a limit.
    pub saturated_ticks: u64,
    /// Where a cycle's time goes after its legs: the mean over the stages
    /// of the time from a stage's path end to its settle, s (the dwell
    /// included).
    pub settle_s: f64,
    /// The mean over the stages of when, after the path end, the estimated
    /// pendulum angle was last at or above the swing tolerance, s (0:
    /// never): the settle comes a dwell after the later of this and
    /// `last_outside_s`.
    pub last_swinging_s: f64,
    /// The same for the estimated reflector outside the position tolerance, s.
    pub last_outside_s: f64,
    /// The settle dwell, s ([`dwell_s`]).
    pub dwell_s: f64,
    /// Every release, in order.
    pub placements: Vec<Placement>,
}

impl PickPlaceReport {
    /// A report of `controller` with nothing run yet.
    pub fn new(controller: ControllerKind) -> Self {
        Self {
            controller,
            profile: crate::config::Timing::Default,
            cycles: 0,
            cycle_time_s: 0.0,
            picks_per_minute: 0.0,
            max_place_error_m: 0.0,
            max_release_swing_rad: 0.0,
            max_tracking_error_m: 0.0,
            max_cable_force_n: 0.0,
            saturated_ticks: 0,
            settle_s: 0.0,
            last_swinging_s: 0.0,
            last_outside_s: 0.0,
            dwell_s: 0.0,
            placements: Vec::new(),
        }
    }
}

/// Where payload `p` of the cell goes: its position turned 120° about the
/// vertical axis through the start.
pub fn place_spot(cfg: &Config, p: [f64; 3]) -> Vector3<f64> {
    let axis = cfg.start_reflector();
    let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 120f64.to_radians());
    let r = Vector3::from(p) - axis;
    axis + turn * Vector3::new(r.x, r.y, 0.0) + Vector3::new(0.0, 0.0, r.z)
}

/// The job's figures, gathered from the stages as they run.
struct Job<'a> {
    report: &'a mut PickPlaceReport,
    cell: &'a [crate::payload::PayloadSpec],
    settle: Settle,
    /// Since the stage's path ended: when it ended, when the estimate was
    /// last swinging and last outside the tolerances.
    after: Option<(f64, f64, f64)>,
    /// Sums over the settled stages of the settle, the last swinging and
    /// the last outside times after the path end, and their count.
    sums: [f64; 3],
    stages: usize,
}

impl StageObserver for Job<'_> {
    fn tick(&mut self, t: &crate::closed_loop::Tick, out: &ControlOutput, moving: bool) {
        let report = &mut *self.report;
        if moving {
            let e = (Vector3::from(t.reference) - Vector3::from(t.reflector)).norm();
            report.max_tracking_error_m = report.max_tracking_error_m.max(e);
            self.after = None;
        } else {
            let (_, swinging, outside) = self.after.get_or_insert((t.time, t.time, t.time));
            let e = &out.estimate;
            if e.theta.hypot(e.phi) >= self.settle.swing_rad {
                *swinging = t.time;
            }
            if (e.reflector - out.reference.pos).norm() >= self.settle.position_m {
                *outside = t.time;
            }
        }
        for f in t.forces {
            report.max_cable_force_n = report.max_cable_force_n.max(f);
        }
        report.saturated_ticks += u64::from(t.saturated);
    }

    fn settled(&mut self, _stage: usize, time: f64) {
        if let Some((end, swinging, outside)) = self.after.take() {
            for (sum, x) in self.sums.iter_mut().zip([time, swinging, outside]) {
                *sum += x - end;
            }
            self.stages += 1;
        }
    }

    fn released(&mut self, r: &Release) {
        let p = r.placement(self.cell[r.payload].name.clone());
        let report = &mut *self.report;
        report.max_place_error_m = report.max_place_error_m.max(p.error);
        report.max_release_swing_rad = report.max_release_swing_rad.max(p.release_swing_rad);
        report.placements.push(p);
    }
}

/// Runs the job with `controller` on the robot and cell of `cfg`, each
/// stage settled at the goals' default tolerances.
pub fn run_pickplace(
    cfg: &Config,
    controller: Controller,
) -> Result<PickPlaceReport, ScenarioError> {
    run_pickplace_settled(cfg, controller, Settle::default())
}

/// [`run_pickplace`] with each stage settled at `settle`'s tolerances (a
/// goal's `position_tolerance` and `swing_tolerance`).
pub fn run_pickplace_settled(
    cfg: &Config,
    controller: Controller,
    settle: Settle,
) -> Result<PickPlaceReport, ScenarioError> {
    let profile = controller.kind().profile();
    let name = controller.kind();
    let cell = cfg.effective_payloads();
    let mut cl = ClosedLoop::with_controller(cfg, controller)?;
    let start = cfg.start_reflector();
    let arrival = Arrival::Settle(settle, dwell_s(cfg.l, cfg.g));
    let mut report = PickPlaceReport::new(name);
    report.profile = cfg.limits.profile;
    report.dwell_s = dwell_s(cfg.l, cfg.g);
    let (mut sums, mut stages) = ([0.0; 3], 0);
    // There: each payload to its spot; back: to where it rested. Each is
    // picked where it rests now (as an orchestrator reads it from
    // `GET /api/payloads`): set down beside another, it is still the one.
    let there = cell
        .iter()
        .enumerate()
        .map(|(i, p)| (i, place_spot(cfg, p.position)));
    let back = cell
        .iter()
        .enumerate()
        .map(|(i, p)| (i, Vector3::from(p.position)));
    let jobs: Vec<(usize, Vector3<f64>)> = there.chain(back).collect();
    let t0 = cl.plant.pose().time;
    for (cycle, (payload, place)) in jobs.into_iter().enumerate() {
        let pick = cl.plant.payloads().rest(payload);
        let legs = [pick, place, start].map(|target| Leg {
            target,
            duration: None,
        });
        let actions = [Some(Action::Grip), Some(Action::Release), None];
        let from = cl.controller.reference_now().pos;
        let stages_of_goal =
            GoalSpec::new(legs.to_vec(), actions.to_vec(), Frame::Reflector, profile)
                .plan(cfg, from, cl.plant.payloads())
                .map_err(|e: GoalError| ScenarioError::Goal {
                    cycle,
                    message: e.to_string(),
                })?;
        let mut job = Job {
            report: &mut report,
            cell: &cell,
            settle,
            after: None,
            sums,
            stages,
        };
        let outcome = run_goal(
            &mut cl,
            cfg,
            &mut GoalRun::new(stages_of_goal, arrival),
            &mut job,
        )?;
        (sums, stages) = (job.sums, job.stages);
        match outcome {
            Outcome::Succeeded => {}
            Outcome::Canceled => unreachable!("nothing cancels the job"),
            Outcome::Aborted { reason, .. } => {
                return Err(ScenarioError::Aborted {
                    cycle,
                    reason: reason.to_string(),
                })
            }
        }
        report.cycles += 1;
    }
    let total = cl.plant.pose().time - t0;
    let n = stages.max(1) as f64;
    [
        report.settle_s,
        report.last_swinging_s,
        report.last_outside_s,
    ] = sums.map(|x| x / n);
    report.cycle_time_s = total / report.cycles.max(1) as f64;
    report.picks_per_minute = if total > 0.0 {
        60.0 / report.cycle_time_s
    } else {
        0.0
    };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Disturbance;

    #[test]
    fn the_place_spot_is_the_next_payload_round() {
        let cfg = Config::default();
        let cell = cfg.effective_payloads();
        for i in 0..3 {
            let spot = place_spot(&cfg, cell[i].position);
            let next = Vector3::from(cell[(i + 1) % 3].position);
            assert!((spot - next).norm() < 1e-12, "{spot} vs {next}");
        }
    }

    /// The job on the `sensors` profile with the flat controller: every
    /// payload set down within a millimetre of its spot, the pendulum calm
    /// at each release, and the layout at the end where it began.
    #[test]
    fn every_payload_is_set_down_on_its_spot_and_back() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            controller: ControllerKind::Flat,
            ..Config::default()
        };
        let r = run_pickplace(&cfg, Controller::new(&cfg).unwrap()).unwrap();
        assert_eq!(r.cycles, 6);
        assert_eq!(r.placements.len(), 6);
        let names: Vec<_> = r.placements.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "c", "a", "b", "c"]);
        assert!(r.max_place_error_m < 1e-3, "{r:#?}");
        assert!(r.max_release_swing_rad < 5e-4, "{r:#?}");
        assert_eq!(r.saturated_ticks, 0);
        let cell = cfg.effective_payloads();
        for p in &r.placements[3..] {
            let home = cell.iter().find(|c| c.name == p.name).unwrap();
            assert!((Vector3::from(p.position) - Vector3::from(home.position)).norm() < 1e-3);
        }
        assert!(r.picks_per_minute > 0.0 && r.cycle_time_s > 1.0);
        // A stage settles a dwell after its estimate last swung or stood
        // outside (a period later at most): so do the means.
        let last = r.last_swinging_s.max(r.last_outside_s);
        assert!(
            r.settle_s >= last + r.dwell_s - 2e-3 && r.dwell_s > 0.5,
            "{r:#?}"
        );
        assert!(
            r.settle_s <= r.last_swinging_s + r.last_outside_s + r.dwell_s + 2e-3,
            "{r:#?}"
        );
    }
}
