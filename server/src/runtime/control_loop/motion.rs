//! The loop's side of a goal: one motion at a time. A [`Motion`] is one
//! stage of a goal as the goals thread ([`crate::goals::keeper`]) hands it
//! over: follow a planned path, settle at its end, then grip or release.
//! Its end is reported once, as a [`MotionDone`]: settled (with the grip or
//! release done), canceled (brought to rest by [`super::Command::Halt`]) or
//! aborted (did not settle, the gripper refused or did not answer). A fault
//! ends it without a report: the loop reports the fault instead.
//!
//! The queue, the order of the stages, the book and re-planning are the
//! goals thread's; nothing here plans.

use nalgebra::Vector3;

use super::{ControlLoop, LoopEvent, GRIPPER_TIMEOUT_S};
use crate::goals::ActionDone;
use crate::pilot::{Action, Path, Settle, SettleWatch, Verdict};

/// One stage of a goal, for the loop to carry out.
pub struct Motion {
    /// The goal.
    pub goal: u64,
    /// Its stage, from 0 (echoed in the report).
    pub stage: usize,
    /// The reflector's path, planned off the loop.
    pub path: Path,
    /// When the reflector counts as settled at its end.
    pub settle: Settle,
    /// The gripper's action once settled, and the payload the plan expects
    /// to grip.
    pub action: Option<(Action, Option<usize>)>,
    /// The goal's last stage: once it ends the goal is no longer shown as
    /// active. Between two stages the state keeps showing the goal.
    pub last: bool,
}

/// How a motion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Settled at the path's end, the action (if any) done.
    Settled,
    /// Brought to rest on the way ([`super::Command::Halt`]).
    Canceled,
    /// Given up: the reason (the state's words: `settle_timeout`,
    /// `gripper_timeout`, `nothing_to_grip`, `fault`, ...).
    Aborted(&'static str),
}

/// The end of a motion, reported once per [`Motion`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionDone {
    /// The goal.
    pub goal: u64,
    /// The stage.
    pub stage: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated time, s.
    pub time: f64,
    /// |path end − estimated reflector|, m.
    pub error: f64,
    /// Where the reference stands now (the next motion starts there), m.
    pub reference: [f64; 3],
    /// The grip or release it did.
    pub action: Option<ActionDone>,
}

/// The motion being carried out.
pub(super) struct Running {
    goal: u64,
    stage: usize,
    /// The end of its path.
    target: Vector3<f64>,
    /// Its action once settled, with the payload the plan expects.
    action: Option<(Action, Option<usize>)>,
    /// A gripper request standing, and since when.
    gripping: Option<(Action, f64)>,
    /// The grip or release done.
    done: Option<ActionDone>,
    watch: SettleWatch,
    canceling: bool,
    last: bool,
}

impl ControlLoop {
    /// Starts a motion (a fault refuses it: reported aborted at once).
    pub(super) fn follow(&mut self, m: Motion) {
        if let Some(old) = self.motion.take() {
            // The goals thread sends one motion at a time; should a second
            // come, the first ends here, reported.
            self.report(&old, Outcome::Aborted("superseded"), 0.0);
        }
        let r = Running {
            goal: m.goal,
            stage: m.stage,
            target: m.path.end(),
            action: m.action,
            gripping: None,
            done: None,
            watch: SettleWatch::new(m.settle, self.settle_dwell_s),
            canceling: false,
            last: m.last,
        };
        if self.fault.is_some() {
            self.shown_goal = None;
            self.report(&r, Outcome::Aborted("fault"), 0.0);
            return;
        }
        self.pilot.follow(m.path);
        self.shown_goal = Some(r.goal);
        self.motion = Some(r);
    }

    /// Brings the reference to rest: the motion running ends `canceled`
    /// there (after the gripper's answer, if one is awaited). With no motion
    /// the goal shown ends here.
    pub(super) fn halt(&mut self) {
        match self.motion.as_mut() {
            Some(r) if !r.canceling => {
                r.canceling = true;
                self.pilot.stop();
            }
            Some(_) => {}
            None => {
                self.shown_goal = None;
                if self.fault.is_none() {
                    self.pilot.stop();
                }
            }
        }
    }

    /// Each tick: has the motion ended?
    pub(super) fn motion_progress(&mut self) {
        let Some(r) = self.motion.as_mut() else {
            return;
        };
        if !self.pilot.motion_done() {
            return;
        }
        let now = self.pilot.time();
        let e = self.pilot.estimate();
        let err = (r.target - e.reflector).norm();
        if let Some((action, since)) = r.gripping {
            match self.plant.gripper_done() {
                None if now - since > GRIPPER_TIMEOUT_S => {
                    self.end(Outcome::Aborted("gripper_timeout"), err)
                }
                None => {}
                Some(Err(e)) => self.end(Outcome::Aborted(e.reason()), err),
                Some(Ok(done)) => {
                    self.gripped(action, done);
                    let outcome = if self.motion.as_ref().is_some_and(|r| r.canceling) {
                        Outcome::Canceled
                    } else {
                        Outcome::Settled
                    };
                    self.end(outcome, err);
                }
            }
            return;
        }
        if r.canceling {
            self.pilot.hold();
            self.end(Outcome::Canceled, err);
            return;
        }
        match r.watch.update(now, err, e.theta.hypot(e.phi)) {
            Verdict::Waiting => {}
            Verdict::TimedOut(reason) => self.end(Outcome::Aborted(reason), err),
            Verdict::Settled => match r.action.take() {
                None => self.end(Outcome::Settled, err),
                Some((action, prefer)) => {
                    match self
                        .plant
                        .gripper_request(action, self.cfg.grip_radius, prefer)
                    {
                        Ok(()) => {
                            if let Some(r) = self.motion.as_mut() {
                                r.gripping = Some((action, now));
                            }
                            // The simulated gripper answers at once.
                            self.motion_progress();
                        }
                        Err(e) => self.end(Outcome::Aborted(e.reason()), err),
                    }
                }
            },
        }
    }

    /// The motion ended: reported, and the goal no longer shown unless a
    /// next stage follows.
    fn end(&mut self, outcome: Outcome, err: f64) {
        let Some(r) = self.motion.take() else {
            return;
        };
        if outcome != Outcome::Settled || r.last {
            self.shown_goal = None;
        }
        self.report(&r, outcome, err);
    }

    fn report(&mut self, r: &Running, outcome: Outcome, err: f64) {
        let done = MotionDone {
            goal: r.goal,
            stage: r.stage,
            outcome,
            time: self.pilot.time(),
            error: err,
            reference: self.pilot.reference().into(),
            action: r.done,
        };
        self.send(LoopEvent::MotionDone(done));
    }

    /// The gripper closed or opened (the reflector settled at the target):
    /// the controller's model takes the new mass at once.
    fn gripped(&mut self, action: Action, done: crate::plant::Gripped) {
        self.pilot.carry(done.carried_kg);
        let position = done
            .position
            .unwrap_or_else(|| self.pilot.estimate().reflector.into());
        self.held = match action {
            Action::Grip => Some(done.payload),
            Action::Release => None,
        };
        if let Some(r) = self.motion.as_mut() {
            r.gripping = None;
            r.done = Some(ActionDone {
                action,
                payload: done.payload,
                position,
                target: r.target.into(),
            });
        }
    }
}
