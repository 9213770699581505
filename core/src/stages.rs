//! A goal's stages on the [`ClosedLoop`] in simulated time, run as the
//! server's control loop runs them: follow a stage's path, wait until the
//! reflector has settled at its end ([`SettleWatch`]), grip or release, then
//! the next stage. The `pickplace` experiment and the preview
//! ([`crate::preview`]) both run goals through [`run_stages`].
//!
//! The simulated gripper answers at once; the server's loop waits for a
//! hardware gripper's answer over the UDP link, which is why it keeps its
//! own copy of the turn-taking (`server/src/runtime/control_loop/goals.rs`).

use nalgebra::Vector3;

use crate::config::Config;
use crate::control::planner::Stage;
use crate::control::settle::{SettleWatch, Verdict};
use crate::control::ControlOutput;
use crate::payload::Action;
use crate::scenario::{ClosedLoop, ScenarioError, Tick};

/// A payload set down by a release (truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    /// Index of the payload in the cell.
    pub payload: usize,
    /// Where it was set down (the true reflector), m.
    pub position: Vector3<f64>,
    /// The release stage's target, m.
    pub target: Vector3<f64>,
    /// Pendulum swing `√(θ² + φ²)` when the gripper opened (truth), rad.
    pub swing_rad: f64,
}

/// What [`run_stages`] reports while it runs; every method has a default
/// that ignores it.
pub trait StageObserver {
    /// One control period; `moving`: a stage's path is still running.
    fn tick(&mut self, _tick: &Tick, _out: &ControlOutput, _moving: bool) {}
    /// Stage `stage` (from 0) settled at time `time` (s), before its action.
    fn settled(&mut self, _stage: usize, _time: f64) {}
    /// A payload was gripped.
    fn gripped(&mut self, _payload: usize) {}
    /// A payload was set down.
    fn released(&mut self, _release: &Release) {}
}

impl StageObserver for () {}

/// How a goal run by [`run_stages`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StagesOutcome {
    /// Every stage settled and its action done.
    Succeeded,
    /// Stage `stage` (from 0) was aborted, with the server's reason
    /// (did not settle in time, nothing to grip, ...).
    Aborted {
        /// Which stage.
        stage: usize,
        /// Why.
        reason: &'static str,
    },
}

/// Runs `stages` one after the other on `cl` (the robot and cell of `cfg`),
/// each ended only once `watch` finds it settled, the gripper acting at its
/// end and the controller's model taking the new mass at once
/// ([`crate::control::Controller::carry`]). Returns when the goal has
/// succeeded or a stage was aborted; `Err` only if the loop diverged.
pub fn run_stages(
    cl: &mut ClosedLoop,
    cfg: &Config,
    stages: Vec<Stage>,
    watch: &mut SettleWatch,
    obs: &mut impl StageObserver,
) -> Result<StagesOutcome, ScenarioError> {
    for (k, stage) in stages.into_iter().enumerate() {
        let target = stage.path.end();
        let r = cl.controller.shape(stage.path);
        cl.controller.start_motion(r);
        watch.restart();
        loop {
            let (t, out) = cl.step_with_output()?;
            let moving = cl.controller.is_moving();
            obs.tick(&t, &out, moving);
            if moving {
                continue;
            }
            let est = out.estimate;
            let error = (target - est.reflector).norm();
            match watch.update(t.time, error, est.theta.hypot(est.phi)) {
                Verdict::Waiting => {}
                Verdict::Settled => {
                    obs.settled(k, t.time);
                    break;
                }
                Verdict::TimedOut(reason) => {
                    return Ok(StagesOutcome::Aborted { stage: k, reason })
                }
            }
        }
        let aborted = |e: crate::payload::ActionError| StagesOutcome::Aborted {
            stage: k,
            reason: e.reason(),
        };
        match stage.action {
            Some(Action::Grip) => match cl.plant.grip(cfg.grip_radius, stage.payload) {
                Ok(i) => {
                    cl.controller.carry(cl.plant.payloads().mass(i));
                    obs.gripped(i);
                }
                Err(e) => return Ok(aborted(e)),
            },
            Some(Action::Release) => {
                let truth = cl.plant.truth();
                let (theta, phi) =
                    crate::plant::angles_of(&(truth.reflector - truth.connection_point));
                match cl.plant.release() {
                    Ok(i) => {
                        cl.controller.carry(0.0);
                        obs.released(&Release {
                            payload: i,
                            position: cl.plant.payloads().rest(i),
                            target,
                            swing_rad: theta.hypot(phi),
                        });
                    }
                    Err(e) => return Ok(aborted(e)),
                }
            }
            None => {}
        }
    }
    Ok(StagesOutcome::Succeeded)
}
