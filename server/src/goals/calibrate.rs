//! The goals thread's side of a calibration: it runs the session's poses
//! on the control loop as one goal (core's stage engine, each stage ending
//! in a measurement), feeds the session the raw readings the loop taps each
//! period, answers each measurement once the session has it, copies the
//! controller at rest before a swing, and fits on a thread of its own once
//! everything is measured. A calibration excludes goals: it starts only
//! with none open and out of fault, and goals are refused while it runs.
//!
//! The loop only follows the poses; nothing of the session runs there.

use std::sync::{Arc, Mutex};

use cabletwin_core::calibration::run::aborted_why;
use cabletwin_core::calibration::session::Session;
use cabletwin_core::calibration::{CalibrationError, CalibrationResult};
use crossbeam_channel::{bounded, Receiver, TryRecvError};
use nalgebra::Vector3;

use super::keeper::GoalKeeper;
use crate::calibration::{CalibrationBook, CalibrationStatus, CalibrationStep, CalibrationView};
use crate::pilot::{Config, Controller, Outcome};
use crate::runtime::control_loop::{Command, Ended, GoalDone, Tap, Tapped};
use crate::sync::Locked;

/// Samples the tap holds (a few seconds at the highest `--speed`): the
/// goals thread drains it every millisecond.
pub const TAP_CAPACITY: usize = 1 << 15;

/// Why a calibration was not started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Busy {
    /// In fault.
    #[error("the server is in fault; POST /api/recover first")]
    InFault,
    /// A goal is open.
    #[error("goal {0} is open; cancel it (POST /api/stop cancels every goal) or wait until it has ended")]
    GoalOpen(u64),
    /// Another calibration runs.
    #[error("calibration {0} is running")]
    Calibrating(u64),
}

/// Why a calibration cannot be canceled or applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CalibrationRefusal {
    /// No calibration with this id.
    #[error("no such calibration")]
    Unknown,
    /// Cancel: it has finished. Apply: it did not succeed.
    #[error("calibration is {0}")]
    Status(&'static str),
    /// Apply: it was applied already.
    #[error("calibration was applied already")]
    Applied,
    /// Apply: the rules of [`Busy`].
    #[error("{0}")]
    Busy(Busy),
}

/// The calibration the goals thread runs.
pub(super) struct Active {
    id: u64,
    session: Box<Session>,
    samples: Receiver<Tapped>,
    copies: Receiver<Box<Controller>>,
    next_seq: u64,
    /// Its run is on the loop (until the loop reports its end).
    on_loop: bool,
    /// Canceled (its entry says so already).
    canceled: bool,
    /// The fit, once everything is measured.
    fit: Option<Receiver<Result<CalibrationResult, CalibrationError>>>,
}

impl Active {
    /// The loop's id of its run.
    pub(super) fn id(&self) -> u64 {
        self.id
    }

    /// Whether the loop runs it.
    pub(super) fn on_loop(&self) -> bool {
        self.on_loop
    }
}

/// The book, locked (the goals thread is its only writer: a poisoned lock
/// is taken as is).
pub(super) fn locked(book: &Mutex<CalibrationBook>) -> std::sync::MutexGuard<'_, CalibrationBook> {
    book.locked()
}

impl GoalKeeper {
    /// Writes the calibration book, journals the entry, wakes the long polls.
    fn calibration_book(&self, id: u64, f: impl FnOnce(&mut CalibrationView)) {
        let written = locked(&self.parts.calibrations).update(id, |v| {
            f(v);
            v.clone()
        });
        if let Some(v) = written {
            self.parts.journal.put_calibration(id, &v);
        }
        self.parts.changed.notify_waiters();
    }

    /// Why nothing else may start now (goals open, fault, a calibration).
    pub(super) fn busy(&self) -> Option<Busy> {
        if self.fault {
            return Some(Busy::InFault);
        }
        if let Some(a) = &self.calibration {
            return Some(Busy::Calibrating(a.id));
        }
        let open = self
            .running
            .as_ref()
            .map(|r| r.id)
            .or_else(|| self.queue.front().map(|q| q.id));
        open.map(Busy::GoalOpen)
    }

    /// Starts a calibration of `session` (checked by the handler): its
    /// entry, `running`, or `aborted` at once when its poses cannot be
    /// reached from here.
    pub(super) fn calibrate(&mut self, session: Box<Session>) -> Result<CalibrationView, Busy> {
        if let Some(e) = self.busy() {
            return Err(e);
        }
        let id = self.parts.journal.next_calibration_id();
        let (here, now) = {
            let s = self.parts.state.get();
            (Vector3::from(s.reference), s.time)
        };
        let groups = session.groups();
        let view = CalibrationView::running(id, session.poses().len(), &groups, now);
        locked(&self.parts.calibrations).put(view.clone());
        let layout = super::keeper::locked(&self.parts.book).projected_layout();
        let run = match session.goal_run(here, &layout) {
            Ok(run) => run,
            Err(e) => {
                self.calibration_book(id, |v| {
                    v.finish(CalibrationStatus::Aborted, now, Some(e.to_string()))
                });
                return Ok(self.calibration_entry(id).unwrap_or(view));
            }
        };
        let (samples_tx, samples) = bounded(TAP_CAPACITY);
        let (copies_tx, copies) = bounded(4);
        let tap = Box::new(Tap {
            samples: samples_tx,
            copies: copies_tx,
        });
        let cmd = Command::Run {
            goal: id,
            run: Box::new(run),
            tap: Some(tap),
        };
        if self.parts.to_loop.try_send(cmd).is_err() {
            self.calibration_book(id, |v| {
                v.finish(
                    CalibrationStatus::Aborted,
                    now,
                    Some("the control loop is busy".into()),
                )
            });
            return Ok(self.calibration_entry(id).unwrap_or(view));
        }
        self.calibration = Some(Active {
            id,
            session,
            samples,
            copies,
            next_seq: 0,
            on_loop: true,
            canceled: false,
            fit: None,
        });
        self.calibration_book(id, |_| {});
        self.show_poses(id, Vec::new());
        Ok(self.calibration_entry(id).unwrap_or(view))
    }

    /// The calibration's poses to the Rerun scene: planned, and `measured`.
    fn show_poses(&self, id: u64, measured: Vec<[f64; 3]>) {
        let (Some(tx), Some(a)) = (&self.parts.rerun, &self.calibration) else {
            return;
        };
        let planned = a.session.poses().iter().map(|p| (*p).into()).collect();
        let _ = tx.try_send(crate::runtime::rerun_log::RerunMsg::CalibrationPoses {
            id,
            planned,
            measured,
        });
    }

    fn calibration_entry(&self, id: u64) -> Option<CalibrationView> {
        locked(&self.parts.calibrations).get(id).cloned()
    }

    /// Cancels calibration `id`: the robot is brought to rest, the entry
    /// is `canceled` at once, the fit (if it runs) is dropped.
    pub(super) fn cancel_calibration(
        &mut self,
        id: u64,
    ) -> Result<CalibrationView, CalibrationRefusal> {
        let entry = self
            .calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)?;
        let Some(a) = self
            .calibration
            .as_mut()
            .filter(|a| a.id == id && !a.canceled)
        else {
            return Err(CalibrationRefusal::Status(status_word(entry.status)));
        };
        a.canceled = true;
        a.fit = None;
        let on_loop = a.on_loop;
        if on_loop {
            let _ = self.parts.to_loop.try_send(Command::Halt);
        } else {
            self.calibration = None;
        }
        let now = self.now();
        self.calibration_book(id, |v| {
            v.finish(CalibrationStatus::Canceled, now, Some("canceled".into()))
        });
        self.calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)
    }

    /// Whether calibration `id` may be applied now: its result.
    pub(super) fn applicable(&self, id: u64) -> Result<CalibrationResult, CalibrationRefusal> {
        let entry = self
            .calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)?;
        if entry.status != CalibrationStatus::Succeeded {
            return Err(CalibrationRefusal::Status(status_word(entry.status)));
        }
        if entry.applied.is_some() {
            return Err(CalibrationRefusal::Applied);
        }
        if let Some(e) = self.busy() {
            return Err(CalibrationRefusal::Busy(e));
        }
        entry
            .result
            .ok_or(CalibrationRefusal::Status("without a result"))
    }

    /// The loop took over the new model of calibration `id`: re-planning
    /// uses it from now on.
    pub(super) fn applied(&mut self, id: u64, config: Config) {
        self.parts.config = config;
        let now = self.now();
        self.calibration_book(id, |v| v.applied = Some(now));
    }

    /// Drains the tap: the session fed, each measurement answered, the
    /// controller copy handed over; then the fit's result.
    pub(super) fn poll_calibration(&mut self) {
        let Some(a) = self.calibration.as_mut() else {
            return;
        };
        while let Ok(c) = a.copies.try_recv() {
            a.session.controller_before_swing(*c);
        }
        let mut lost = None;
        let mut answers = Vec::new();
        while let Ok(t) = a.samples.try_recv() {
            if t.seq != a.next_seq && lost.is_none() {
                lost = Some(t.seq - a.next_seq);
            }
            a.next_seq = t.seq + 1;
            if a.canceled {
                continue;
            }
            if a.session.sample(&t.raw, t.stage, t.phase).is_some() {
                answers.push(a.session.wants_controller());
            }
        }
        let (id, canceled) = (a.id, a.canceled);
        if let (Some(n), false) = (lost, canceled) {
            // The swing's replay and the stillness windows need every period.
            let _ = self.parts.to_loop.try_send(Command::Halt);
            a.canceled = true;
            let now = self.now();
            self.calibration_book(id, |v| {
                v.finish(
                    CalibrationStatus::Aborted,
                    now,
                    Some(format!(
                        "{n} control periods' readings were lost on their way from the control \
                         loop (the goals thread fell behind); calibrate again"
                    )),
                )
            });
            return;
        }
        if !answers.is_empty() {
            for copy in answers {
                let _ = self
                    .parts
                    .to_loop
                    .try_send(Command::Answer { goal: id, copy });
            }
            let (pose, swing) = self
                .calibration
                .as_ref()
                .map(|a| {
                    let n = a.session.poses().len();
                    let done = a.session.measured_stages();
                    (done.min(n), done >= n)
                })
                .unwrap_or_default();
            self.calibration_book(id, |v| {
                v.pose = pose;
                if swing {
                    v.step = Some(CalibrationStep::Swing);
                }
            });
        }
        self.poll_fit();
    }

    fn poll_fit(&mut self) {
        let Some(a) = self.calibration.as_mut() else {
            return;
        };
        let Some(rx) = &a.fit else {
            return;
        };
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => return,
            Err(TryRecvError::Disconnected) => Err(CalibrationError::Fit("the fit failed".into())),
        };
        let id = a.id;
        if let Ok(result) = &r {
            self.show_poses(id, result.poses_m.clone());
        }
        self.calibration = None;
        let now = self.now();
        self.calibration_book(id, |v| match r {
            Ok(result) => {
                v.finish(CalibrationStatus::Succeeded, now, None);
                v.result = Some(result);
            }
            Err(e) => v.finish(
                CalibrationStatus::Aborted,
                now,
                Some(format!("the fit: {e}")),
            ),
        });
    }

    /// The loop ended the calibration's run: on to the fit, or its end.
    pub(super) fn calibration_run_done(&mut self, d: GoalDone) {
        let Some(a) = self
            .calibration
            .as_mut()
            .filter(|a| a.on_loop && a.id == d.goal)
        else {
            return;
        };
        a.on_loop = false;
        let id = a.id;
        if a.canceled {
            self.calibration = None;
            return;
        }
        let why = match d.ended {
            Ended::Run(Outcome::Succeeded) => match a.session.measured() {
                Ok(measured) => {
                    for (k, sw) in measured.swings.iter().enumerate() {
                        tracing::debug!(
                            "calibration {id}: swing {k}: {} samples from t = {:.3} s, controller copy {}",
                            sw.samples.len(),
                            sw.samples.first().map_or(f64::NAN, |s| s.time),
                            sw.controller
                                .as_ref()
                                .map_or("none".to_string(), |c| format!("at t = {:.3} s", c.controller().time()))
                        );
                    }
                    let session = a.session.clone();
                    let (tx, rx) = bounded(1);
                    let spawned = std::thread::Builder::new()
                        .name("calibration-fit".into())
                        .spawn(move || {
                            let _ = tx.send(session.solve(&measured));
                        });
                    match spawned {
                        Ok(_) => {
                            a.fit = Some(rx);
                            self.calibration_book(id, |v| v.step = Some(CalibrationStep::Fitting));
                            return;
                        }
                        Err(e) => format!("the fit could not start: {e}"),
                    }
                }
                Err(e) => e.to_string(),
            },
            Ended::Run(Outcome::Canceled) => "canceled".into(),
            Ended::Run(Outcome::Aborted { stage, reason }) => format!(
                "pose {} of {}: {}",
                stage + 1,
                a.session.stages(),
                aborted_why(reason)
            ),
            Ended::Fault => "fault".into(),
            Ended::Superseded => "superseded".into(),
        };
        self.calibration = None;
        self.calibration_book(id, |v| {
            v.finish(CalibrationStatus::Aborted, d.time, Some(why))
        });
    }

    /// A fault: the loop dropped the run.
    pub(super) fn calibration_fault(&mut self, time: f64) {
        let Some(a) = self.calibration.as_ref().filter(|a| a.on_loop) else {
            return;
        };
        let (id, canceled) = (a.id, a.canceled);
        self.calibration = None;
        if !canceled {
            self.calibration_book(id, |v| {
                v.finish(CalibrationStatus::Aborted, time, Some("fault".into()))
            });
        }
    }
}

/// A status as the API spells it.
fn status_word(s: CalibrationStatus) -> &'static str {
    match s {
        CalibrationStatus::Running => "running",
        CalibrationStatus::Succeeded => "succeeded",
        CalibrationStatus::Aborted => "aborted",
        CalibrationStatus::Canceled => "canceled",
    }
}

/// The calibrations' book, shared.
pub type SharedBook = Arc<Mutex<CalibrationBook>>;
