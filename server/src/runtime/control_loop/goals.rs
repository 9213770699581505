//! The goal side of the control loop, on the loop's thread: the queue's
//! turn-taking, a goal's stages (follow a planned path, settle, grip or
//! release, the next stage), cancel, and what the collector hears of it.
//! Nothing here plans: a path that must be planned again goes to the
//! planner thread ([`super::ReplanRequest`]).

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::{ControlLoop, GoalOrder, ReplanRequest, GRIPPER_TIMEOUT_S};
use crate::goals::{ActionDone, GoalEvent, GoalStatus};
use crate::pilot::{profile_of, Action, SettleWatch, Stage, Verdict};

/// The goal being executed.
pub(super) struct ActiveGoal {
    pub(super) id: u64,
    /// The end of the stage running now.
    pub(super) target: Vector3<f64>,
    /// Its action once settled there, and the payload the plan expects.
    pub(super) action: Option<(Action, Option<usize>)>,
    /// A gripper request standing, and since when.
    pub(super) gripping: Option<(Action, f64)>,
    /// The stages after it.
    pub(super) rest: VecDeque<Stage>,
    pub(super) watch: SettleWatch,
    pub(super) canceling: bool,
}

impl ControlLoop {
    pub(super) fn cancel_active(&mut self) {
        if let Some(a) = self.active.as_mut() {
            if !a.canceling {
                a.canceling = true;
                let id = a.id;
                self.pilot.stop();
                self.emit(id, GoalStatus::Canceling, None, None);
            }
        }
    }

    /// Activates the next queued goal. A goal planned from where the one
    /// before was to end, while the robot stands elsewhere (that one was
    /// canceled on its way), is re-planned by the planner thread, never here:
    /// the loop holds until the path comes back.
    pub(super) fn start_next(&mut self) {
        let Some(q) = self.queue.pop_front() else {
            return;
        };
        let here = self.pilot.reference();
        if (q.first.path.start() - here).norm() < 1e-9 {
            self.activate(q);
            return;
        }
        let request = ReplanRequest {
            id: q.id,
            from: here,
            legs: q.legs.clone(),
            frame: q.frame,
            profile: profile_of(self.pilot.gains()),
            carried: q.first.carried,
        };
        if self.out.replan.try_send(request).is_ok() {
            self.replanning = Some(q);
        } else {
            self.emit(
                q.id,
                GoalStatus::Aborted,
                None,
                Some("the planner is busy; submit the goal again"),
            );
            self.start_next();
        }
    }

    pub(super) fn activate(&mut self, q: GoalOrder) {
        let GoalOrder {
            id,
            first,
            rest,
            settle,
            ..
        } = q;
        let Stage {
            path,
            action,
            payload,
            ..
        } = *first;
        let target = path.end();
        self.pilot.follow(path);
        self.active = Some(ActiveGoal {
            id,
            target,
            action: action.map(|a| (a, payload)),
            gripping: None,
            rest: VecDeque::from(rest),
            watch: SettleWatch::new(settle, self.settle_dwell_s),
            canceling: false,
        });
        self.emit(id, GoalStatus::Active, None, None);
    }

    pub(super) fn goal_progress(&mut self) {
        let Some(a) = self.active.as_mut() else {
            return;
        };
        if !self.pilot.motion_done() {
            return;
        }
        let now = self.pilot.time();
        let id = a.id;
        let e = self.pilot.estimate();
        let err = (a.target - e.reflector).norm();
        if a.canceling && a.gripping.is_none() {
            self.active = None;
            self.pilot.hold();
            self.emit(id, GoalStatus::Canceled, Some(err), Some("canceled"));
            self.start_next();
            return;
        }
        if let Some((action, since)) = a.gripping {
            let target = a.target;
            match self.plant.gripper_done() {
                None if now - since > GRIPPER_TIMEOUT_S => {
                    self.abort(id, err, "gripper_timeout");
                }
                None => {}
                Some(Err(e)) => self.abort(id, err, e.reason()),
                Some(Ok(done)) => {
                    self.gripped(id, action, done, target);
                    self.next_stage(id, err);
                }
            }
            return;
        }
        match a.watch.update(now, err, e.theta.hypot(e.phi)) {
            Verdict::Waiting => {}
            Verdict::TimedOut(reason) => self.abort(id, err, reason),
            Verdict::Settled => match a.action.take() {
                None => self.next_stage(id, err),
                Some((action, prefer)) => {
                    match self
                        .plant
                        .gripper_request(action, self.cfg.grip_radius, prefer)
                    {
                        Ok(()) => {
                            if let Some(a) = self.active.as_mut() {
                                a.gripping = Some((action, now));
                            }
                            // The simulated gripper answers at once.
                            self.goal_progress();
                        }
                        Err(e) => self.abort(id, err, e.reason()),
                    }
                }
            },
        }
    }

    /// Aborts the active goal; the robot holds where it is.
    pub(super) fn abort(&mut self, id: u64, err: f64, reason: &'static str) {
        self.active = None;
        self.emit(id, GoalStatus::Aborted, Some(err), Some(reason));
        self.start_next();
    }

    /// The active goal's next stage, or its success after the last.
    pub(super) fn next_stage(&mut self, id: u64, err: f64) {
        let Some(a) = self.active.as_mut() else {
            return;
        };
        match a.rest.pop_front() {
            Some(next) if !a.canceling => {
                a.target = next.path.end();
                a.action = next.action.map(|x| (x, next.payload));
                a.gripping = None;
                a.watch.restart();
                self.pilot.follow(next.path);
            }
            // Canceled while the gripper worked: at rest, canceled.
            Some(_) => {
                self.active = None;
                self.emit(id, GoalStatus::Canceled, Some(err), Some("canceled"));
                self.start_next();
            }
            None => {
                self.active = None;
                self.emit(id, GoalStatus::Succeeded, Some(err), None);
                self.start_next();
            }
        }
    }

    /// The gripper closed or opened (the reflector settled at `target`):
    /// the controller's model takes the new mass at once, and the collector
    /// hears of it.
    pub(super) fn gripped(
        &mut self,
        id: u64,
        action: Action,
        done: crate::plant::Gripped,
        target: Vector3<f64>,
    ) {
        self.pilot.carry(done.carried_kg);
        let position = done
            .position
            .unwrap_or_else(|| self.pilot.estimate().reflector.into());
        let ev = GoalEvent {
            id,
            status: GoalStatus::Active,
            time: self.pilot.time(),
            final_error: None,
            reason: None,
            action: Some(ActionDone {
                action,
                payload: done.payload,
                position,
                target: target.into(),
            }),
        };
        if self.out.goal_events.try_send(ev).is_err() {
            self.event_dropped += 1;
        }
        self.held = match action {
            Action::Grip => Some(done.payload),
            Action::Release => None,
        };
        if let Some(a) = self.active.as_mut() {
            a.gripping = None;
        }
    }
}
