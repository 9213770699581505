//! The loop's side of a goal: it drives core's stage engine ([`GoalRun`])
//! with the plant's gripper, as the preview and the experiments drive it
//! with the simulated one. The goals thread ([`crate::goals::keeper`])
//! hands it a whole goal ([`super::Command::Run`], planned off the loop) or
//! asks it to come to rest ([`super::Command::Halt`]); the loop reports the
//! goal's progress (stage and phase), each grip or release, and its end,
//! once ([`LoopEvent`]). A fault drops the goal without a report: the loop
//! reports the fault instead.
//!
//! The queue, the order of the goals, the book and re-planning are the
//! goals thread's; nothing here plans.

use super::{ControlLoop, LoopEvent};
use crate::goals::ActionDone;
use crate::pilot::{Acted, Answer, GoalRun, Input, Outcome, Phase, Step, Task};

/// How a goal the loop was given ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// As the stage engine ended it.
    Run(Outcome),
    /// Refused at once: the loop is in fault.
    Fault,
    /// Replaced by another goal before it ended (the goals thread sends
    /// one at a time, so only a bug gets here).
    Superseded,
}

/// The end of a goal, reported once per [`super::Command::Run`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalDone {
    /// The goal.
    pub goal: u64,
    /// How it ended.
    pub ended: Ended,
    /// Simulated time, s.
    pub time: f64,
    /// |the stage's target − estimated reflector|, m.
    pub error: f64,
    /// Where the reference stands now (the next goal starts there), m.
    pub reference: [f64; 3],
}

/// A goal's progress: the stage running (from 0) and its phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// The goal.
    pub goal: u64,
    /// The stage running, from 0.
    pub stage: usize,
    /// Its phase.
    pub phase: Phase,
}

/// The goal being carried out.
pub(super) struct Running {
    id: u64,
    run: Box<GoalRun>,
    /// The stage and phase last reported.
    shown: Option<(usize, Phase)>,
}

impl Running {
    pub(super) fn id(&self) -> u64 {
        self.id
    }
}

impl ControlLoop {
    /// Starts a goal (a fault refuses it: reported at once).
    pub(super) fn run_goal(&mut self, id: u64, run: Box<GoalRun>) {
        if let Some(old) = self.goal.take() {
            self.report(&old, Ended::Superseded);
        }
        let r = Running {
            id,
            run,
            shown: None,
        };
        if self.fault.is_some() {
            self.report(&r, Ended::Fault);
            return;
        }
        self.goal = Some(r);
        self.goal_progress();
    }

    /// Cancels the goal running: its reference comes to rest and it ends
    /// `canceled` there (after the gripper's answer, if one is awaited).
    /// With no goal the reference comes to rest.
    pub(super) fn halt(&mut self) {
        match self.goal.as_mut() {
            Some(r) => {
                r.run.cancel();
                self.goal_progress();
            }
            None if self.fault.is_none() => self.pilot.stop(),
            None => {}
        }
    }

    /// Runs the engine until it waits (each tick, and when a goal starts or
    /// is canceled): a settle, a grip and the next stage's start happen in
    /// the same period.
    pub(super) fn goal_progress(&mut self) {
        let Some(mut r) = self.goal.take() else {
            return;
        };
        let mut answer = if r.run.awaits_gripper() {
            self.plant.gripper_done().map(Answer::Gripper)
        } else {
            None
        };
        let ended = loop {
            let e = self.pilot.estimate();
            let input = Input {
                now: self.pilot.time(),
                reflector: e.reflector,
                swing: e.theta.hypot(e.phi),
                moving: !self.pilot.motion_done(),
                answer: answer.take(),
            };
            match r.run.tick(&input) {
                Step::Wait => break None,
                Step::Follow(path) => self.pilot.follow(path),
                Step::Settled => {}
                Step::Ask(Task::Gripper { action, prefer }) => {
                    answer = match self
                        .plant
                        .gripper_request(action, self.cfg.grip_radius, prefer)
                    {
                        // The simulated gripper answers at once.
                        Ok(()) => self.plant.gripper_done().map(Answer::Gripper),
                        Err(e) => Some(Answer::Gripper(Err(e))),
                    };
                }
                // Goals of the API measure nothing.
                Step::Ask(Task::Measure) => answer = Some(Answer::Measured),
                Step::Acted(a) => self.acted(r.id, &a),
                Step::Halt => self.pilot.stop(),
                Step::Done(outcome) => break Some(outcome),
            }
        };
        match ended {
            Some(outcome) => self.report(&r, Ended::Run(outcome)),
            None => {
                let now = r.run.stage().zip(r.run.phase());
                if now != r.shown {
                    r.shown = now;
                    if let Some((stage, phase)) = now {
                        self.send(LoopEvent::Progress(Progress {
                            goal: r.id,
                            stage,
                            phase,
                        }));
                    }
                }
                self.goal = Some(r);
            }
        }
    }

    fn report(&mut self, r: &Running, ended: Ended) {
        let done = GoalDone {
            goal: r.id,
            ended,
            time: self.pilot.time(),
            error: (r.run.target() - self.pilot.estimate().reflector).norm(),
            reference: self.pilot.reference().into(),
        };
        self.send(LoopEvent::GoalDone(done));
    }

    /// The gripper closed or opened (the reflector settled at the target):
    /// the controller's model takes the new mass at once.
    fn acted(&mut self, goal: u64, a: &Acted) {
        let g = a.gripped;
        self.pilot.carry(g.carried_kg);
        let position = g
            .position
            .unwrap_or_else(|| self.pilot.estimate().reflector.into());
        self.held = match a.action {
            crate::pilot::Action::Grip => Some(g.payload),
            crate::pilot::Action::Release => None,
        };
        self.send(LoopEvent::Acted {
            goal,
            done: ActionDone {
                action: a.action,
                payload: g.payload,
                position,
                target: a.target.into(),
            },
        });
    }
}
