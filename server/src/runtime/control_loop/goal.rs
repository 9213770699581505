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

use super::ActionDone;
use super::{ControlLoop, LoopEvent};
use crate::model::{
    Acted, Answer, Controller, GoalRun, Input, Measurement, Outcome, Phase, RawSample, Step, Task,
};

/// How a goal the loop was given ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// As the stage engine ended it.
    Run(Outcome),
    /// Refused at once: the loop is in fault.
    Fault,
    /// Replaced by another goal before it ended (the goals thread hands
    /// the loop one goal, and the next only after this one's end, so only
    /// a bug gets here).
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

/// A measuring run's view of itself (a run whose stages each end in a
/// measurement another thread answers, as a calibration's poses do; made
/// by the goals thread, which reads both ends): each control period's raw readings with the engine's stage
/// and phase after it, and the controller copied at rest when asked
/// ([`super::Command::Answer`]). Bounded channels the loop only
/// `try_send`s on; a sample that does not fit is lost and the gap shows in
/// [`Tapped::seq`].
pub struct Tap {
    /// Every period's sample.
    pub samples: crossbeam_channel::Sender<Tapped>,
    /// The controller at rest, when asked.
    pub copies: crossbeam_channel::Sender<Box<Controller>>,
    /// Copy the controller as the run starts too (its first stage
    /// replays a swing, with no answer before it).
    pub copy_at_start: bool,
}

/// One control period of a measuring run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tapped {
    /// Counts every sample of the run from 0 (a gap: samples lost).
    pub seq: u64,
    /// The raw readings and the forces commanded.
    pub raw: RawSample,
    /// The engine's stage after the period.
    pub stage: Option<usize>,
    /// Its phase.
    pub phase: Option<Phase>,
}

/// The goal being carried out.
pub(super) struct Running {
    id: u64,
    run: Box<GoalRun>,
    /// The stage and phase last reported.
    shown: Option<(usize, Phase)>,
    /// A measuring run's tap (its measurements wait for the goals thread).
    tap: Option<Box<Tap>>,
    /// Samples tapped so far.
    seq: u64,
    /// The goals thread's answer, for the engine's next poll.
    pending: Option<Answer>,
}

impl Running {
    pub(super) fn id(&self) -> u64 {
        self.id
    }

    /// A measuring run (its stages end when another thread says so).
    pub(super) fn measuring(&self) -> bool {
        self.tap.is_some()
    }
}

impl ControlLoop {
    /// Starts a goal (a fault refuses it: reported at once).
    pub(super) fn run_goal(&mut self, id: u64, run: Box<GoalRun>, tap: Option<Box<Tap>>) {
        if let Some(old) = self.goal.take() {
            self.report(&old, Ended::Superseded);
        }
        let r = Running {
            id,
            run,
            shown: None,
            tap,
            seq: 0,
            pending: None,
        };
        if self.fault.is_some() {
            self.report(&r, Ended::Fault);
            return;
        }
        // A retune the run asked for before it, at rest, comes first.
        self.retune_at_rest();
        if let Some(tap) = r.tap.as_ref().filter(|t| t.copy_at_start) {
            if let Some(c) = self.pilot.controller_at_rest() {
                let _ = tap.copies.try_send(Box::new(c));
            }
        }
        self.goal = Some(r);
        self.goal_progress();
    }

    /// Takes the measuring run's controller change ([`super::Command::Retune`])
    /// once the reference is at rest; drops it where another goal runs or
    /// in fault.
    pub(super) fn retune_at_rest(&mut self) {
        let Some((id, _)) = &self.retune else {
            return;
        };
        let other = self.goal.as_ref().is_some_and(|r| r.id != *id);
        if other || self.fault.is_some() {
            self.retune = None;
            return;
        }
        if !self.pilot.motion_done() {
            return;
        }
        let Some((_, to)) = self.retune.take() else {
            return;
        };
        match to {
            super::Retune::Gains(gains, design) => {
                if let Err(e) = self.pilot.set_gains(*gains, *design) {
                    tracing::warn!("a calibration's gains were refused: {e}");
                }
            }
            super::Retune::Model { next, spent } => {
                let old = self.pilot.adopt_at_rest(*next);
                if let Some(kg) = self.held.and_then(|i| self.payload_masses.get(i)) {
                    self.pilot.carry(*kg);
                }
                let _ = spent.try_send(Box::new(old));
            }
        }
    }

    /// A measurement is done: the controller copied first
    /// where asked (at rest, before the engine goes on), then the engine
    /// polled with the answer, so a motion it starts begins with the
    /// period's first tick, as the copy does.
    pub(super) fn answer(&mut self, id: u64, copy: bool) {
        if self.goal.as_ref().is_none_or(|r| r.id != id) {
            return; // ended meanwhile (canceled, a fault)
        }
        // A retune sent before the answer is taken before the copy.
        self.retune_at_rest();
        let Some(r) = self.goal.as_mut() else {
            return;
        };
        if let (true, Some(tap)) = (copy, &r.tap) {
            if let Some(c) = self.pilot.controller_at_rest() {
                let _ = tap.copies.try_send(Box::new(c));
            }
        }
        r.pending = Some(Answer::Measured);
        self.goal_progress();
    }

    /// Hands a measuring run its period's sample (after the engine's poll),
    /// after the readings the period's newest overtook
    /// ([`crate::plant::Plant::overtaken`]: the loop was late, they queued),
    /// each with the plant's clock and `held`, the command the drives held
    /// over them (the one before this period's).
    pub(super) fn tap(&mut self, m: Measurement, held: [f64; 3]) {
        if self.goal.as_ref().is_none_or(|r| r.tap.is_none()) {
            return;
        }
        for k in 0..self.plant.overtaken().len() {
            let (at, m) = self.plant.overtaken()[k];
            self.tap_sample(m, at, held);
        }
        let at = self
            .plant
            .readings_time()
            .unwrap_or_else(|| self.pilot.time());
        self.tap_sample(m, at, self.forces);
    }

    /// One sample to the measuring run: readings `m` of the plant's time
    /// `at`, the drives on `forces`.
    fn tap_sample(&mut self, m: Measurement, at: f64, forces: [f64; 3]) {
        let Some(r) = self.goal.as_mut() else {
            return;
        };
        let Some(tap) = &r.tap else {
            return;
        };
        let t = Tapped {
            seq: r.seq,
            raw: RawSample {
                time: self.pilot.time(),
                readings_time: at,
                m,
                forces,
            },
            stage: r.run.stage(),
            phase: r.run.phase(),
        };
        r.seq += 1;
        let _ = tap.samples.try_send(t);
    }

    /// Cancels the goal running: its reference comes to rest and it ends
    /// `canceled` there (after the gripper's answer, if one is awaited).
    /// With no goal the reference comes to rest.
    pub(super) fn halt(&mut self) {
        // A grip or release not yet done is not to be done late: withdrawn
        // (an answer already under way is still taken; else the engine
        // ends the goal at the gripper's timeout).
        self.plant.gripper_withdraw();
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
            r.pending.take()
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
                // A measuring run's answer comes from the goals thread;
                // goals of the API measure nothing.
                Step::Ask(Task::Measure) if r.tap.is_some() => {}
                Step::Ask(Task::Measure) => answer = Some(Answer::Measured),
                Step::Acted(a) => self.acted(r.id, &a),
                Step::Halt => self.pilot.stop(),
                Step::Done(outcome) => break Some(outcome),
            }
        };
        match ended {
            Some(outcome) => {
                // Its gripper timeout, or any other end: its request goes.
                self.plant.gripper_withdraw();
                self.report(&r, Ended::Run(outcome));
            }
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
        let estimate = self.pilot.estimate();
        let position = g.position.unwrap_or_else(|| estimate.reflector.into());
        let swing_rad = estimate.theta.hypot(estimate.phi);
        self.held = match a.action {
            crate::model::Action::Grip => Some(g.payload),
            crate::model::Action::Release => None,
        };
        self.send(LoopEvent::Acted {
            goal,
            done: ActionDone {
                action: a.action,
                payload: g.payload,
                position,
                target: a.target.into(),
                swing_rad,
            },
        });
    }
}
