//! The `preview` experiment (docs/experiments.md): a goal previewed from
//! the estimate after a hold, then run on the robot, and how the two agree.

use serde::Serialize;

use crate::closed_loop::ClosedLoop;
use crate::config::Config;
use crate::control::Controller;
use crate::planning::settle::Settle;
use crate::preview::{preview, GoalRecorder, GoalReport, PreviewStart};
use crate::trajectory::Reference;

use super::scenario::ScenarioError;

/// How long the `preview` experiment holds at the start before it
/// previews (the estimator settles), s.
pub const HOLD_BEFORE_S: f64 = 1.0;

/// The `preview` experiment for one goal (docs/experiments.md): the robot
/// `plant` under the controller of `cfg` holds [`HOLD_BEFORE_S`] at the
/// start; the goal (`legs`, `actions`) is planned from there and previewed
/// from the controller's estimate then, on a copy of `cfg` with a fresh
/// controller, as the server previews it; then the same stages run on the
/// robot itself. `plant` is `cfg` itself, or a robot the config describes
/// wrongly (the preview on hardware is as good as its model). Returns the
/// preview's figures and the run's.
pub fn preview_then_run(
    cfg: &Config,
    plant: &Config,
    legs: &[crate::trajectory::Leg],
    actions: &[Option<crate::payload::Action>],
    settle: Settle,
) -> Result<(GoalReport, GoalReport), ScenarioError> {
    let mut cl = ClosedLoop::with_controller(plant, Controller::new(cfg)?)?;
    let mut last = None;
    while cl.plant.pose().time < HOLD_BEFORE_S - 0.5 * cfg.dt() {
        last = Some(cl.step_with_output()?.1.estimate);
    }
    let est = last.expect("the hold runs at least one period");
    let from = cl.controller.reference_now().pos;
    let layout = cl.plant.payloads().clone();
    let profile = cl.controller.kind().profile();
    let stages = crate::planning::planner::GoalSpec::new(
        legs.to_vec(),
        actions.to_vec(),
        crate::planning::planner::Frame::Reflector,
        profile,
    )
    .plan(cfg, from, &layout)
    .map_err(|e| ScenarioError::Goal {
        cycle: 0,
        message: e.to_string(),
    })?;
    let start = PreviewStart::from_estimate(&est, from, layout);
    let predicted = preview(cfg, Controller::new(cfg)?, &start, stages.clone(), settle);
    let planned: f64 = stages.iter().map(|s| s.path.duration()).sum();
    let t0 = cl.plant.pose().time;
    let ran = GoalRecorder::new(t0, cfg.dt(), planned).run(&mut cl, cfg, stages, settle);
    Ok((predicted, ran))
}

/// Whether a predicted figure agrees with the actual one: within `rel` of
/// it, or within `floor` where the figures are small.
pub fn agrees(predicted: f64, actual: f64, rel: f64, floor: f64) -> bool {
    (predicted - actual).abs() <= (rel * actual.abs()).max(floor)
}

/// How a preview agrees with the run that followed, figure by figure:
/// within 20 %, or 50 µm, 0.2 mrad, 0.5 N where the figures are small.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Agreement {
    /// `max_tracking_error_m`.
    pub tracking: bool,
    /// `max_swing_rad`.
    pub swing: bool,
    /// `min_cable_force_n`.
    pub force_min: bool,
    /// `max_cable_force_n`.
    pub force_max: bool,
    /// The same outcome (succeeded, aborted, fault).
    pub outcome: bool,
}

impl Agreement {
    /// The agreement of `predicted` with `actual`.
    pub fn of(predicted: &GoalReport, actual: &GoalReport) -> Self {
        let (p, a) = (predicted, actual);
        Self {
            tracking: agrees(p.max_tracking_error_m, a.max_tracking_error_m, 0.2, 50e-6),
            swing: agrees(p.max_swing_rad, a.max_swing_rad, 0.2, 0.2e-3),
            force_min: agrees(p.min_cable_force_n, a.min_cable_force_n, 0.2, 0.5),
            force_max: agrees(p.max_cable_force_n, a.max_cable_force_n, 0.2, 0.5),
            outcome: p.outcome == a.outcome,
        }
    }

    /// Every figure agrees.
    pub fn all(&self) -> bool {
        self.tracking && self.swing && self.force_min && self.force_max && self.outcome
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::config::Disturbance;
    use crate::trajectory::Leg;

    /// On the realistic profile (friction, noise, delays), the preview of
    /// a pick, made from the estimate as the server makes it, predicts the
    /// run that follows: tracking, swing and forces within the agreement
    /// bands, the same outcome, the payload set down at the same place.
    #[test]
    fn the_preview_of_a_pick_predicts_the_run_that_follows() {
        let cfg = Config::default();
        assert_eq!(cfg.disturbance, Disturbance::Realistic);
        let cell = cfg.effective_payloads();
        let a = Vector3::from(cell[0].position);
        let spot = crate::experiments::pickplace::place_spot(&cfg, cell[0].position);
        let legs = [a, spot].map(|target| Leg {
            target,
            duration: None,
        });
        let actions = [
            Some(crate::payload::Action::Grip),
            Some(crate::payload::Action::Release),
        ];
        let (p, r) = preview_then_run(&cfg, &cfg, &legs, &actions, Settle::default()).unwrap();
        let agree = Agreement::of(&p, &r);
        assert!(agree.all(), "{agree:?}\npreview {p:#?}\nrun {r:#?}");
        assert_eq!(p.outcome, "succeeded");
        assert_eq!((p.releases.len(), r.releases.len()), (1, 1));
        let (pp, rp) = (p.releases[0].position, r.releases[0].position);
        assert!((pp - rp).norm() < 1e-3, "{pp} vs {rp}");
        assert!(p.max_swing_rad > 1e-3, "a pick swings the pendulum");
    }
}
