//! One engine for a goal's stages: follow a stage's path, wait until the
//! reflector has arrived at its end, do the stage's task (grip, release, or
//! a calibration's measurement), then the next stage, until the goal has
//! succeeded, was canceled or was aborted. Beyond the paper.
//!
//! Every goal runs on [`GoalRun`]: the server's control loop drives it with
//! the plant's gripper (a hardware gripper answers over the link, periods
//! later), the preview and the experiments with the simulated one
//! ([`crate::closed_loop::run_goal`], which answers at once). The stages
//! come from [`super::planner::GoalSpec::plan`], the one place that cuts a goal
//! at its gripper actions.
//!
//! A periodic block without a clock of its own. Input, per call: [`Input`]
//! (the time, the estimated reflector and swing, whether the reference is
//! still moving, the answer to a task it asked for). State: the stages left,
//! the stage running and its [`Phase`]. Output: a [`Step`], what the driver
//! does now, or how the goal ended ([`Step::Done`]). A driver calls
//! [`GoalRun::tick`] once per control period and again after every step
//! that is not [`Step::Wait`], so a grip and the next stage's start happen
//! in the period the reflector settled. It allocates nothing.

use nalgebra::Vector3;

use super::planner::Stage;
use super::settle::{Settle, SettleMiss, SettleWatch, Verdict};
use crate::payload::{Action, ActionError, Gripped};
use crate::trajectory::Path;

/// How long the gripper may take to answer a request, s; longer aborts the
/// goal with [`AbortReason::GripperTimeout`].
pub const GRIPPER_TIMEOUT_S: f64 = 2.0;

/// When a stage counts as arrived at the end of its path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arrival {
    /// The estimated reflector settled ([`SettleWatch`], with this dwell in
    /// s), then the stage's grip or release: a goal of the API.
    Settle(Settle, f64),
    /// At the path's end, a measurement ([`Task::Measure`]) that decides
    /// itself when the robot is still (a calibration's poses: a model that
    /// may be wrong cannot say when the pendulum is at rest); it must answer
    /// within `timeout_s`.
    Measure {
        /// Longest wait for [`Answer::Measured`], s.
        timeout_s: f64,
    },
}

/// What the engine asks its driver to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// Close or open the gripper; for a grip, the payload the plan expects
    /// (the gripper may find another within its radius).
    Gripper {
        /// Grip or release.
        action: Action,
        /// The payload the plan expects to grip.
        prefer: Option<usize>,
    },
    /// Take the measurement of this stage's pose.
    Measure,
}

/// The driver's answer to a [`Task`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer {
    /// What the gripper did.
    Gripper(Result<Gripped, ActionError>),
    /// The measurement is taken.
    Measured,
}

/// Where a stage is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Phase {
    /// The reference follows the stage's path.
    Following,
    /// The path has ended; waiting until the reflector has settled.
    Settling,
    /// Settled; the gripper closes.
    Gripping,
    /// Settled; the gripper opens.
    Releasing,
    /// At the pose; a measurement is taken.
    Measuring,
    /// Canceled; the reference comes to rest.
    Halting,
}

/// A grip or a release the gripper did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acted {
    /// The stage, from 0.
    pub stage: usize,
    /// Grip or release.
    pub action: Action,
    /// What the gripper reports: the payload, the mass carried from now on.
    pub gripped: Gripped,
    /// The stage's target (the reflector's), m.
    pub target: Vector3<f64>,
}

/// Why a goal was given up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortReason {
    /// Not settled within the goal's time.
    NotSettled(SettleMiss),
    /// The gripper refused (nothing to grip, nothing held, no gripper...).
    Gripper(ActionError),
    /// The gripper did not answer within [`GRIPPER_TIMEOUT_S`].
    GripperTimeout,
    /// The measurement was not taken in its time.
    MeasureTimeout,
}

impl std::fmt::Display for AbortReason {
    /// The goal's `reason` as the API shows it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotSettled(miss) => miss.fmt(f),
            Self::Gripper(e) => f.write_str(e.reason()),
            Self::GripperTimeout => f.write_str("gripper_timeout"),
            Self::MeasureTimeout => f.write_str("measure_timeout"),
        }
    }
}

/// How a goal ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Every stage arrived and its task done.
    Succeeded,
    /// Brought to rest by [`GoalRun::cancel`].
    Canceled,
    /// Given up at `stage` (from 0).
    Aborted {
        /// Which stage.
        stage: usize,
        /// Why.
        reason: AbortReason,
    },
}

/// What the driver does now.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Nothing more this period.
    Wait,
    /// Start following this path now (the stage [`GoalRun::stage`]),
    /// shaped as the controller wants it.
    Follow(Path),
    /// The stage's reflector has settled at its end (before its task).
    Settled,
    /// Do this; the answer comes in a later [`Input::answer`] (or in the
    /// next call, for a gripper that answers at once).
    Ask(Task),
    /// The gripper closed or opened: the controller's model carries
    /// `gripped.carried_kg` from now on.
    Acted(Acted),
    /// Bring the reference to rest smoothly (a cancel).
    Halt,
    /// The goal has ended; nothing further comes.
    Done(Outcome),
}

/// What the engine sees of the robot, per call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Time, s (the driver's clock; only differences count).
    pub now: f64,
    /// The estimated reflector, m.
    pub reflector: Vector3<f64>,
    /// The estimated pendulum swing `√(θ² + φ²)`, rad.
    pub swing: f64,
    /// The reference still follows a path (or comes to rest).
    pub moving: bool,
    /// The answer to the task asked for, when it has come.
    pub answer: Option<Answer>,
}

/// The engine's own state between two calls.
#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// The next stage is to start.
    Next,
    /// A phase of the running stage; `since`: when it began (the task's
    /// timeout counts from there).
    In(Phase, f64),
    /// The running stage's task is done.
    StageDone,
    /// The goal has ended.
    Ended,
}

/// One goal's stages, run one after another (module doc).
#[derive(Debug, Clone)]
pub struct GoalRun {
    stages: std::vec::IntoIter<Stage>,
    count: usize,
    /// Stages started so far (the running one is the last of them).
    started: usize,
    target: Vector3<f64>,
    action: Option<(Action, Option<usize>)>,
    arrival: Arrival,
    watch: SettleWatch,
    state: State,
    /// A task to ask for at the next call.
    ask: Option<Task>,
    canceling: bool,
}

impl GoalRun {
    /// A run of `stages` (at least one), each arriving by `arrival`.
    pub fn new(stages: Vec<Stage>, arrival: Arrival) -> Self {
        let (settle, dwell) = match arrival {
            Arrival::Settle(s, dwell) => (s, dwell),
            Arrival::Measure { .. } => (Settle::default(), 0.0),
        };
        let count = stages.len();
        Self {
            stages: stages.into_iter(),
            count,
            started: 0,
            target: Vector3::zeros(),
            action: None,
            arrival,
            watch: SettleWatch::new(settle, dwell),
            state: State::Next,
            ask: None,
            canceling: false,
        }
    }

    /// How many stages the goal has.
    pub fn stages(&self) -> usize {
        self.count
    }

    /// The stage running, from 0 (none before the first has started).
    pub fn stage(&self) -> Option<usize> {
        self.started.checked_sub(1)
    }

    /// The running stage's phase (none between stages and once ended).
    pub fn phase(&self) -> Option<Phase> {
        match self.state {
            State::In(p, _) => Some(p),
            _ => None,
        }
    }

    /// The running stage's target (the reflector's), m.
    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    /// Whether an answer to a gripper request is awaited (the driver polls
    /// its gripper only then).
    pub fn awaits_gripper(&self) -> bool {
        matches!(self.state, State::In(Phase::Gripping | Phase::Releasing, _))
    }

    /// Whether the goal has ended.
    pub fn is_done(&self) -> bool {
        self.state == State::Ended
    }

    /// Cancels the goal: the reference is brought to rest (a gripper
    /// request standing is answered first, or given the gripper's time to
    /// answer, a measurement is dropped), then it ends
    /// [`Outcome::Canceled`].
    pub fn cancel(&mut self) {
        self.canceling = true;
    }

    fn end(&mut self, outcome: Outcome) -> Step {
        self.state = State::Ended;
        Step::Done(outcome)
    }

    fn abort(&mut self, reason: AbortReason) -> Step {
        let stage = self.started.saturating_sub(1);
        self.end(Outcome::Aborted { stage, reason })
    }

    /// One call (module doc): what the driver does now.
    pub fn tick(&mut self, input: &Input) -> Step {
        let now = input.now;
        if let Some(task) = self.ask.take() {
            return Step::Ask(task);
        }
        match self.state {
            State::Ended => Step::Wait,
            State::Next | State::StageDone if self.canceling => self.end(Outcome::Canceled),
            State::Next | State::StageDone => {
                let Some(s) = self.stages.next() else {
                    return self.end(Outcome::Succeeded);
                };
                self.started += 1;
                self.target = s.path.end();
                self.action = s.action.map(|a| (a, s.payload));
                self.watch.restart();
                self.state = State::In(Phase::Following, now);
                Step::Follow(s.path)
            }
            State::In(Phase::Halting, _) => {
                if input.moving {
                    Step::Wait
                } else {
                    self.end(Outcome::Canceled)
                }
            }
            State::In(Phase::Following | Phase::Settling, _) if self.canceling => {
                self.state = State::In(Phase::Halting, now);
                Step::Halt
            }
            State::In(Phase::Measuring, _) if self.canceling => self.end(Outcome::Canceled),
            State::In(Phase::Following, _) => {
                if input.moving {
                    return Step::Wait;
                }
                match self.arrival {
                    Arrival::Settle(..) => {
                        self.state = State::In(Phase::Settling, now);
                        self.settle(input)
                    }
                    Arrival::Measure { .. } => {
                        self.state = State::In(Phase::Measuring, now);
                        Step::Ask(Task::Measure)
                    }
                }
            }
            State::In(Phase::Settling, _) => self.settle(input),
            State::In(Phase::Gripping | Phase::Releasing, since) => match input.answer {
                Some(Answer::Gripper(Ok(gripped))) => {
                    let (action, _) = self.action.take().unwrap_or((Action::Grip, None));
                    self.state = State::StageDone;
                    Step::Acted(Acted {
                        stage: self.started - 1,
                        action,
                        gripped,
                        target: self.target,
                    })
                }
                Some(Answer::Gripper(Err(e))) => self.abort(AbortReason::Gripper(e)),
                // Canceled: the driver withdrew the request; an answer
                // already under way had the gripper's time to come, and
                // none came: the gripper did nothing, the goal is canceled
                // (not a gripper that failed).
                _ if now - since > GRIPPER_TIMEOUT_S && self.canceling => {
                    self.end(Outcome::Canceled)
                }
                _ if now - since > GRIPPER_TIMEOUT_S => self.abort(AbortReason::GripperTimeout),
                _ => Step::Wait,
            },
            State::In(Phase::Measuring, since) => match (input.answer, self.arrival) {
                (Some(Answer::Measured), _) => {
                    self.state = State::StageDone;
                    self.tick(&Input {
                        answer: None,
                        ..*input
                    })
                }
                (_, Arrival::Measure { timeout_s }) if now - since > timeout_s => {
                    self.abort(AbortReason::MeasureTimeout)
                }
                _ => Step::Wait,
            },
        }
    }

    /// The settle test of one period after the path ended.
    fn settle(&mut self, input: &Input) -> Step {
        let error = (self.target - input.reflector).norm();
        match self.watch.update(input.now, error, input.swing) {
            Verdict::Waiting => Step::Wait,
            Verdict::TimedOut(miss) => self.abort(AbortReason::NotSettled(miss)),
            Verdict::Settled => match self.action {
                None => {
                    self.state = State::StageDone;
                    Step::Settled
                }
                Some((action, prefer)) => {
                    let phase = match action {
                        Action::Grip => Phase::Gripping,
                        Action::Release => Phase::Releasing,
                    };
                    self.state = State::In(phase, input.now);
                    self.ask = Some(Task::Gripper { action, prefer });
                    Step::Settled
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Path, Profile};

    fn stage(from: [f64; 3], to: [f64; 3], action: Option<Action>) -> Stage {
        Stage {
            path: Path::rest_to_rest(from.into(), to.into(), 1.0, Profile::Cubic).unwrap(),
            action,
            carried: (0.0, 0.0),
            payload: action.map(|_| 0),
        }
    }

    /// Two stages: to a pad with a grip, then on to a spot.
    fn two() -> GoalRun {
        let settle = Settle {
            position_m: 1e-4,
            swing_rad: 2e-4,
            timeout_s: 1.0,
        };
        GoalRun::new(
            vec![
                stage([0.0; 3], [0.1, 0.0, 0.0], Some(Action::Grip)),
                stage([0.1, 0.0, 0.0], [0.2, 0.0, 0.0], None),
            ],
            Arrival::Settle(settle, 0.2),
        )
    }

    fn at(now: f64, x: f64, moving: bool) -> Input {
        Input {
            now,
            reflector: Vector3::new(x, 0.0, 0.0),
            swing: 0.0,
            moving,
            answer: None,
        }
    }

    fn gripped(kg: f64) -> Answer {
        Answer::Gripper(Ok(Gripped {
            payload: 0,
            carried_kg: kg,
            position: None,
        }))
    }

    #[test]
    fn stages_run_follow_settle_grip_next_in_one_period_and_succeed() {
        let mut r = two();
        assert_eq!((r.stages(), r.stage(), r.phase()), (2, None, None));
        assert!(matches!(r.tick(&at(0.0, 0.0, false)), Step::Follow(p) if p.end().x == 0.1));
        assert_eq!((r.stage(), r.phase()), (Some(0), Some(Phase::Following)));
        assert_eq!(r.tick(&at(0.0, 0.0, true)), Step::Wait);
        // The path ended: settling, for the whole dwell.
        assert_eq!(r.tick(&at(1.0, 0.1, false)), Step::Wait);
        assert_eq!(r.phase(), Some(Phase::Settling));
        assert_eq!(r.tick(&at(1.1, 0.1, false)), Step::Wait);
        assert_eq!(r.tick(&at(1.2, 0.1, false)), Step::Settled);
        assert_eq!(r.phase(), Some(Phase::Gripping));
        assert!(r.awaits_gripper());
        assert_eq!(
            r.tick(&at(1.2, 0.1, false)),
            Step::Ask(Task::Gripper {
                action: Action::Grip,
                prefer: Some(0)
            })
        );
        assert_eq!(r.tick(&at(1.2, 0.1, false)), Step::Wait, "no answer yet");
        let step = r.tick(&Input {
            answer: Some(gripped(0.1)),
            ..at(1.3, 0.1, false)
        });
        match step {
            Step::Acted(a) => {
                assert_eq!(
                    (a.stage, a.action, a.gripped.carried_kg),
                    (0, Action::Grip, 0.1)
                );
                assert_eq!(a.target, Vector3::new(0.1, 0.0, 0.0));
            }
            s => panic!("{s:?}"),
        }
        // The next stage starts in the same period.
        assert!(matches!(r.tick(&at(1.3, 0.1, false)), Step::Follow(p) if p.end().x == 0.2));
        assert_eq!((r.stage(), r.phase()), (Some(1), Some(Phase::Following)));
        assert_eq!(r.tick(&at(1.3, 0.1, true)), Step::Wait);
        assert_eq!(r.tick(&at(2.3, 0.2, false)), Step::Wait);
        assert_eq!(r.tick(&at(2.5, 0.2, false)), Step::Settled);
        assert_eq!(r.tick(&at(2.5, 0.2, false)), Step::Done(Outcome::Succeeded));
        assert!(r.is_done());
        assert_eq!(
            r.tick(&at(2.6, 0.2, false)),
            Step::Wait,
            "nothing after the end"
        );
    }

    fn to_grip(r: &mut GoalRun) {
        r.tick(&at(0.0, 0.0, false));
        r.tick(&at(1.0, 0.1, false));
        assert_eq!(r.tick(&at(1.2, 0.1, false)), Step::Settled);
        assert!(matches!(r.tick(&at(1.2, 0.1, false)), Step::Ask(_)));
    }

    #[test]
    fn a_gripper_that_refuses_or_stays_silent_aborts_with_the_reason() {
        let mut r = two();
        to_grip(&mut r);
        let refused = r.tick(&Input {
            answer: Some(Answer::Gripper(Err(ActionError::NothingToGrip))),
            ..at(1.3, 0.1, false)
        });
        let aborted = Outcome::Aborted {
            stage: 0,
            reason: AbortReason::Gripper(ActionError::NothingToGrip),
        };
        assert_eq!(refused, Step::Done(aborted));
        assert_eq!(
            AbortReason::Gripper(ActionError::NothingToGrip).to_string(),
            "nothing_to_grip"
        );
        let mut r = two();
        to_grip(&mut r);
        assert_eq!(r.tick(&at(1.2 + GRIPPER_TIMEOUT_S, 0.1, false)), Step::Wait);
        assert_eq!(
            r.tick(&at(1.3 + GRIPPER_TIMEOUT_S, 0.1, false)),
            Step::Done(Outcome::Aborted {
                stage: 0,
                reason: AbortReason::GripperTimeout
            })
        );
    }

    #[test]
    fn a_stage_that_does_not_settle_in_time_aborts_naming_what_was_missing() {
        let mut r = two();
        r.tick(&at(0.0, 0.0, false));
        assert_eq!(r.tick(&at(1.0, 0.1, false)), Step::Wait);
        let swinging = Input {
            swing: 1e-2,
            ..at(2.01, 0.1, false)
        };
        assert_eq!(
            r.tick(&swinging),
            Step::Done(Outcome::Aborted {
                stage: 0,
                reason: AbortReason::NotSettled(SettleMiss::Swinging)
            })
        );
    }

    #[test]
    fn a_cancel_halts_a_moving_stage_and_waits_for_a_standing_gripper_request() {
        let mut r = two();
        r.tick(&at(0.0, 0.0, false));
        r.tick(&at(0.1, 0.0, true));
        r.cancel();
        assert_eq!(r.tick(&at(0.2, 0.0, true)), Step::Halt);
        assert_eq!(r.phase(), Some(Phase::Halting));
        assert_eq!(r.tick(&at(0.3, 0.0, true)), Step::Wait, "still braking");
        assert_eq!(r.tick(&at(0.5, 0.0, false)), Step::Done(Outcome::Canceled));
        // Canceled while the gripper closes: its answer first, then the end.
        let mut r = two();
        to_grip(&mut r);
        r.cancel();
        assert_eq!(r.tick(&at(1.25, 0.1, false)), Step::Wait);
        assert!(matches!(
            r.tick(&Input {
                answer: Some(gripped(0.1)),
                ..at(1.3, 0.1, false)
            }),
            Step::Acted(_)
        ));
        assert_eq!(r.tick(&at(1.3, 0.1, false)), Step::Done(Outcome::Canceled));
        // Canceled while a gripper that never saw the request (withdrawn)
        // stays silent: canceled at the gripper's time, not a gripper
        // timeout.
        let mut r = two();
        to_grip(&mut r);
        r.cancel();
        assert_eq!(r.tick(&at(1.2 + GRIPPER_TIMEOUT_S, 0.1, false)), Step::Wait);
        assert_eq!(
            r.tick(&at(1.3 + GRIPPER_TIMEOUT_S, 0.1, false)),
            Step::Done(Outcome::Canceled)
        );
    }

    #[test]
    fn measured_poses_ask_at_each_path_end_and_time_out() {
        let mut r = GoalRun::new(
            vec![
                stage([0.0; 3], [0.1, 0.0, 0.0], None),
                stage([0.1, 0.0, 0.0], [0.2, 0.0, 0.0], None),
            ],
            Arrival::Measure { timeout_s: 5.0 },
        );
        r.tick(&at(0.0, 0.0, false));
        // A model that may be wrong says nothing here: no settle test.
        assert_eq!(r.tick(&at(1.0, 0.3, false)), Step::Ask(Task::Measure));
        assert_eq!(r.phase(), Some(Phase::Measuring));
        assert_eq!(r.tick(&at(3.0, 0.3, false)), Step::Wait);
        let next = r.tick(&Input {
            answer: Some(Answer::Measured),
            ..at(4.0, 0.1, false)
        });
        assert!(
            matches!(&next, Step::Follow(p) if p.end().x == 0.2),
            "{next:?}"
        );
        r.tick(&at(4.0, 0.1, true));
        assert_eq!(r.tick(&at(5.0, 0.2, false)), Step::Ask(Task::Measure));
        assert_eq!(
            r.tick(&at(10.01, 0.2, false)),
            Step::Done(Outcome::Aborted {
                stage: 1,
                reason: AbortReason::MeasureTimeout
            })
        );
        // A cancel drops the measurement.
        let mut r = GoalRun::new(
            vec![stage([0.0; 3], [0.1, 0.0, 0.0], None)],
            Arrival::Measure { timeout_s: 5.0 },
        );
        r.tick(&at(0.0, 0.0, false));
        r.tick(&at(1.0, 0.1, false));
        r.cancel();
        assert_eq!(r.tick(&at(1.1, 0.1, false)), Step::Done(Outcome::Canceled));
    }
}
