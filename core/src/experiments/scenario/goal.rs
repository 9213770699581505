//! A move scenario run as the server runs a goal: the stage engine decides
//! when it has settled, or gives it up, and says so as the server would.

use serde::Serialize;

use super::{MoveMeter, MoveMetrics, MoveScenario, ScenarioError};
use crate::closed_loop::{run_goal, ClosedLoop, LoopError, StageObserver, Tick};
use crate::config::Config;
use crate::control::{ControlOutput, Controller};
use crate::planning::planner::{Frame, GoalSpec};
use crate::planning::settle::{dwell_s, Settle};
use crate::planning::stages::{Arrival, GoalRun, Outcome};
use crate::trajectory::Leg;

/// How a [`MoveScenario`] run as a goal of the server ended
/// ([`run_move_goal`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GoalMove {
    /// `"succeeded"`, `"aborted"` (the stage engine gave the goal up: it
    /// did not settle within the tolerances and time) or `"fault"` (the
    /// loop failed: the server would go to `fault`), as the server would
    /// report the goal.
    pub outcome: &'static str,
    /// Why it was aborted or faulted.
    pub reason: Option<String>,
    /// The scenario's figures (truth), over the ticks that ran.
    pub metrics: MoveMetrics,
}

/// [`run_move`](super::run_move) as the server runs a goal: after the hold, the move is a
/// goal of one leg to the scenario's target in its duration, planned by the
/// goal planner on the model of `cfg` and run on the stage engine
/// ([`crate::closed_loop::run_goal`]) until it has settled under `settle`
/// (for half a pendulum period) or was aborted, then held until the
/// scenario's end. The figures are [`run_move`](super::run_move)'s (the same path, the same
/// windows); the outcome is what a user of the server would see. `Err`
/// where the goal cannot be planned.
pub fn run_move_goal(
    cfg: &Config,
    controller: Controller,
    sc: &MoveScenario,
    settle: Settle,
) -> Result<GoalMove, ScenarioError> {
    struct Meter<'a>(&'a mut MoveMeter);
    impl StageObserver for Meter<'_> {
        fn tick(&mut self, t: &Tick, _: &ControlOutput, _: bool) {
            self.0.push(t);
        }
    }

    let profile = controller.kind().profile();
    let mut cl = ClosedLoop::with_controller(cfg, controller)?;
    let dt = cfg.dt();
    let mut meter = MoveMeter::new(sc, dt);
    let fault = |e: LoopError| Some(format!("the server would fault: {e}"));
    let mut reason = None;
    if let Err(e) = cl.run_until(sc.hold_before, |t| meter.push(t)) {
        return Ok(GoalMove {
            outcome: "fault",
            reason: fault(e),
            metrics: meter.finish(),
        });
    }
    let legs = [Leg {
        target: cfg.start_reflector() + sc.displacement,
        duration: Some(sc.duration),
    }];
    let from = cl.controller.reference_now().pos;
    let stages = GoalSpec::new(legs.to_vec(), vec![None], Frame::Reflector, profile)
        .plan(cfg, from, cl.plant.payloads())
        .map_err(|e| ScenarioError::Goal {
            cycle: 0,
            message: e.to_string(),
        })?;
    let arrival = Arrival::Settle(settle, dwell_s(cfg.l, cfg.g));
    let ran = run_goal(
        &mut cl,
        cfg,
        &mut GoalRun::new(stages, arrival),
        &mut Meter(&mut meter),
    );
    let outcome = match ran {
        Ok(Outcome::Succeeded) => "succeeded",
        Ok(Outcome::Canceled) => "canceled",
        Ok(Outcome::Aborted { reason: r, .. }) => {
            reason = Some(r.to_string());
            "aborted"
        }
        Err(e) => {
            reason = fault(e);
            "fault"
        }
    };
    if outcome != "fault" {
        if let Err(e) = cl.run_until(meter.total, |t| meter.push(t)) {
            return Ok(GoalMove {
                outcome: "fault",
                reason: fault(e),
                metrics: meter.finish(),
            });
        }
    }
    Ok(GoalMove {
        outcome,
        reason,
        metrics: meter.finish(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Disturbance;
    use crate::experiments::scenario::run_move;

    /// Run as a goal of the server, the `fast` move follows the same path
    /// as the plain scenario, tick for tick: the same figures, and the
    /// outcome the server would report.
    #[test]
    fn the_fast_move_as_a_goal_is_the_fast_move() {
        let c = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let sc = MoveScenario::fast();
        let plain = run_move(&c, Controller::new(&c).unwrap(), &sc, |_| {}).unwrap();
        let goal = run_move_goal(&c, Controller::new(&c).unwrap(), &sc, Settle::default()).unwrap();
        assert_eq!(goal.metrics, plain);
        assert_eq!(goal.outcome, "succeeded", "{:?}", goal.reason);
        // Held to a tolerance it cannot settle in, the goal is aborted.
        let strict = Settle {
            position_m: 1e-7,
            ..Settle::default()
        };
        let g = run_move_goal(&c, Controller::new(&c).unwrap(), &sc, strict).unwrap();
        assert_eq!(g.outcome, "aborted");
        assert!(g.reason.unwrap().contains("tolerance"));
    }
}
