//! A calibration as a job of its own on the goals thread, beside the
//! goals: it runs the session's poses on the control loop as one run of
//! core's stage engine (each stage ending in a measurement), feeds the
//! session the raw readings the loop taps each period, answers each
//! measurement once the session has it, copies the controller at rest
//! before a swing, and fits on a thread of its own once everything is
//! measured. The goals thread forwards the job its commands
//! ([`CalibrationCommand`]) and the loop's reports, and lends it what it
//! needs of the goals ([`Lent`]): a calibration starts only with no goal
//! open and out of fault, and goals are refused while it runs. It knows
//! nothing else of the goals, nor they of it.
//!
//! The controller changes the session asks for are the job's too, each
//! built here and taken by the loop at rest ([`Command::Retune`]): the
//! free swing's gains (`el`: the damping off) before each excitation
//! (before the run for the first, which has no answer before it), the
//! poses' gains (`flat`, the damping back on) once the last swing is
//! recorded ([`Session::wants_poses_gains`]; before the run where there is
//! no swing), and the model's controller on the swings' rod with the poses'
//! gains before the first pose ([`Session::loop_rod`]), then on the
//! geometry the readings so far show, after a reading where it has moved
//! ([`Session::loop_geometry`]). Once the run has
//! ended, the loop gets back the controller it had before, on its own
//! gains again (the model as configured, until a result is applied).
//!
//! The loop only follows the poses; nothing of the session runs there.

use std::sync::{Arc, Mutex};

use cabletwin_core::calibration::run::aborted_why;
use cabletwin_core::calibration::session::Session;
use cabletwin_core::calibration::{CalibrationError, CalibrationResult};
use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};
use nalgebra::Vector3;
use tokio::sync::{oneshot, Notify};

use super::{CalibrationBook, CalibrationStatus, CalibrationStep, CalibrationView};
use crate::journal::Journal;
use crate::model::{Controller, Design, Gains, Layout, ModelParams, Outcome};
use crate::pilot::Pilot;
use crate::runtime::control_loop::{Command, Ended, GoalDone, Retune, Tap, Tapped};
use crate::runtime::rerun_log::RerunMsg;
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
struct Active {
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
    /// The free swing's gains with their design (`None`: the swings are
    /// recorded with the damping on, as the design failed).
    swing: Option<(Gains, Design)>,
    /// The poses' gains with their design ([`Session::poses_gains`]).
    poses: (Gains, Design),
    /// The run's own gains with their design, to switch back to.
    own: Option<(Gains, Design)>,
    /// Which of them the loop runs (as sent: the loop takes each at rest).
    gains_on: GainsOn,
    /// The controller the loop had before the swings' rod (or the first
    /// geometry) was taken (back to the loop once the run has ended).
    before_rod: Option<Box<Pilot>>,
}

/// Which gains the job has put on the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GainsOn {
    /// The loop's own, as before the run.
    Own,
    /// The free swing's ([`Session::swing_gains`]).
    Swing,
    /// The poses' ([`Session::poses_gains`]).
    Poses,
}

impl Active {
    /// The session's progress as the entry shows it: poses measured, and
    /// whether an excitation runs (the swings come first).
    fn progress(&self) -> (usize, CalibrationStep) {
        let n = self.session.poses().len();
        let m = self.session.stages() - n;
        let done = self.session.measured_stages();
        let step = if done < m {
            CalibrationStep::Swing
        } else {
            CalibrationStep::Poses
        };
        (done.saturating_sub(m).min(n), step)
    }
}

/// `gains` designed for the model of `session` (off the control thread).
fn designed(session: &Session, gains: Gains) -> Option<(Gains, Design)> {
    match Design::new(&gains, &ModelParams::nominal(session.model())) {
        Ok(d) => Some((gains, d)),
        Err(e) => {
            tracing::warn!(
                "calibration: the gains {:?} could not be designed: {e}",
                gains.controller
            );
            None
        }
    }
}

/// A calibration's job on the goals thread: the calibration running (its
/// poses on the loop, or its fit) and the book of every calibration, which
/// it alone writes.
pub struct CalibrationJob {
    book: Arc<Mutex<CalibrationBook>>,
    journal: Journal,
    changed: Arc<Notify>,
    to_loop: Sender<Command>,
    rerun: Option<Sender<RerunMsg>>,
    active: Option<Active>,
    /// The controllers the loop replaced ([`Retune::Model`]), back from it.
    spent: (Sender<Box<Pilot>>, Receiver<Box<Pilot>>),
}

/// What the goals thread lends the job for a command: where the robot
/// stands at rest, the time, where the payloads are, and what else keeps
/// the cell.
pub struct Lent<'a> {
    /// The reference at rest.
    pub here: Vector3<f64>,
    /// The loop's time, s.
    pub now: f64,
    /// The payloads as the open goals will leave them.
    pub layout: &'a Layout,
    /// A goal open (queued, active, canceling), if any.
    pub goal_open: Option<u64>,
    /// The server is in fault.
    pub in_fault: bool,
}

/// A calibration's commands, which the goals thread forwards to its job.
pub enum CalibrationCommand {
    /// Start a calibration (the request checked, its session made).
    Start(Box<Session>, oneshot::Sender<Result<CalibrationView, Busy>>),
    /// Cancel a calibration.
    Cancel(
        u64,
        oneshot::Sender<Result<CalibrationView, CalibrationRefusal>>,
    ),
    /// Whether a calibration may be applied now: its result.
    Applicable(
        u64,
        oneshot::Sender<Result<CalibrationResult, CalibrationRefusal>>,
    ),
    /// The loop took over a calibration's model.
    Applied(u64, oneshot::Sender<()>),
}

impl CalibrationJob {
    /// A job with nothing running, writing `book`.
    pub fn new(
        book: Arc<Mutex<CalibrationBook>>,
        journal: Journal,
        changed: Arc<Notify>,
        to_loop: Sender<Command>,
        rerun: Option<Sender<RerunMsg>>,
    ) -> Self {
        Self {
            book,
            journal,
            changed,
            to_loop,
            rerun,
            active: None,
            spent: bounded(2),
        }
    }

    /// The calibration running, if any (goals wait while it does).
    pub fn running(&self) -> Option<u64> {
        self.active.as_ref().map(|a| a.id)
    }

    /// Carries out a command.
    pub fn command(&mut self, cmd: CalibrationCommand, cell: &Lent<'_>) {
        match cmd {
            CalibrationCommand::Start(session, reply) => {
                let _ = reply.send(self.start(session, cell));
            }
            CalibrationCommand::Cancel(id, reply) => {
                let _ = reply.send(self.cancel(id, cell.now));
            }
            CalibrationCommand::Applicable(id, reply) => {
                let _ = reply.send(self.applicable(id, cell));
            }
            CalibrationCommand::Applied(id, reply) => {
                self.applied(id, cell.now);
                let _ = reply.send(());
            }
        }
    }

    /// Cancels the calibration running, if any (a stop): whether one was.
    pub fn stop(&mut self, now: f64) -> bool {
        match self.running() {
            Some(id) => self.cancel(id, now).is_ok(),
            None => false,
        }
    }

    /// The loop ended a run: whether it was this job's (then handled).
    pub fn ended(&mut self, d: GoalDone) -> bool {
        let ours = self
            .active
            .as_ref()
            .is_some_and(|a| a.on_loop && a.id == d.goal);
        if ours {
            self.run_done(d);
        }
        ours
    }

    /// Writes the calibration book, journals the entry, wakes the long polls.
    fn calibration_book(&self, id: u64, f: impl FnOnce(&mut CalibrationView)) {
        let written = self.book.locked().update(id, |v| {
            f(v);
            v.clone()
        });
        if let Some(v) = written {
            self.journal.put_calibration(id, &v);
        }
        self.changed.notify_waiters();
    }

    /// A calibration `id` that ends `aborted` with `why` before its run is
    /// on the loop: its entry as booked (`view` where the book has none).
    fn aborted_at_start(
        &self,
        id: u64,
        now: f64,
        view: CalibrationView,
        why: String,
    ) -> CalibrationView {
        self.calibration_book(id, |v| v.finish(CalibrationStatus::Aborted, now, Some(why)));
        self.calibration_entry(id).unwrap_or(view)
    }

    /// Why no calibration may start (or be applied) now.
    fn busy(&self, cell: &Lent<'_>) -> Option<Busy> {
        if cell.in_fault {
            return Some(Busy::InFault);
        }
        if let Some(a) = &self.active {
            return Some(Busy::Calibrating(a.id));
        }
        cell.goal_open.map(Busy::GoalOpen)
    }

    /// Starts a calibration of `session` (checked by the handler): its
    /// entry, `running`, or `aborted` at once when its poses cannot be
    /// reached from here.
    fn start(
        &mut self,
        mut session: Box<Session>,
        cell: &Lent<'_>,
    ) -> Result<CalibrationView, Busy> {
        if let Some(e) = self.busy(cell) {
            return Err(e);
        }
        let id = self.journal.next_calibration_id();
        let (here, now) = (cell.here, cell.now);
        let groups = session.groups();
        let mut view = CalibrationView::running(id, session.poses().len(), &groups, now);
        if session.stages() > session.poses().len() {
            view.step = Some(CalibrationStep::Swing);
        }
        self.book.locked().put(view.clone());
        let run = match session.goal_run(here, cell.layout) {
            Ok(run) => run,
            Err(e) => return Ok(self.aborted_at_start(id, now, view, e.to_string())),
        };
        // A controller a run before this one handed back late.
        while self.spent.1.try_recv().is_ok() {}
        let swing = designed(&session, session.swing_gains());
        let own = designed(&session, session.gains().clone());
        // The poses' legs are planned for their gains: without them no run.
        let Some(poses) = designed(&session, session.poses_gains()) else {
            let why = "the poses' controller (flat) could not be designed";
            return Ok(self.aborted_at_start(id, now, view, why.into()));
        };
        let copy_at_start = session.wants_controller();
        let mut gains_on = GainsOn::Own;
        // Before the run: the first swing's gains, or where no swing comes
        // first the poses'.
        let first = if copy_at_start {
            swing.as_ref().map(|g| (g, GainsOn::Swing))
        } else if session.wants_poses_gains() {
            Some((&poses, GainsOn::Poses))
        } else {
            None
        };
        if let Some(((g, d), on)) = first {
            let to = Retune::Gains(Box::new(g.clone()), Box::new(d.clone()));
            if self
                .to_loop
                .try_send(Command::Retune { goal: id, to })
                .is_ok()
            {
                match on {
                    GainsOn::Swing => session.swing_released(),
                    _ => session.poses_gains_taken(),
                }
                gains_on = on;
            }
        }
        let (samples_tx, samples) = bounded(TAP_CAPACITY);
        let (copies_tx, copies) = bounded(4);
        let tap = Box::new(Tap {
            samples: samples_tx,
            copies: copies_tx,
            copy_at_start,
        });
        let cmd = Command::Run {
            goal: id,
            run: Box::new(run),
            tap: Some(tap),
        };
        if self.to_loop.try_send(cmd).is_err() {
            let why = "the control loop is busy";
            return Ok(self.aborted_at_start(id, now, view, why.into()));
        }
        self.active = Some(Active {
            id,
            session,
            samples,
            copies,
            next_seq: 0,
            on_loop: true,
            canceled: false,
            fit: None,
            swing,
            poses,
            own,
            gains_on,
            before_rod: None,
        });
        self.calibration_book(id, |_| {});
        self.show_poses(id, Vec::new());
        Ok(self.calibration_entry(id).unwrap_or(view))
    }

    /// The calibration's poses to the Rerun scene: planned, and `measured`.
    fn show_poses(&self, id: u64, measured: Vec<[f64; 3]>) {
        let (Some(tx), Some(a)) = (&self.rerun, &self.active) else {
            return;
        };
        let planned = a.session.poses().iter().map(|p| (*p).into()).collect();
        let _ = tx.try_send(RerunMsg::CalibrationPoses {
            id,
            planned,
            measured,
        });
    }

    fn calibration_entry(&self, id: u64) -> Option<CalibrationView> {
        self.book.locked().get(id).cloned()
    }

    /// Cancels calibration `id`: the robot is brought to rest, the entry
    /// is `canceled` at once, the fit (if it runs) is dropped.
    fn cancel(&mut self, id: u64, now: f64) -> Result<CalibrationView, CalibrationRefusal> {
        let entry = self
            .calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)?;
        let Some(a) = self.active.as_mut().filter(|a| a.id == id && !a.canceled) else {
            return Err(CalibrationRefusal::Status(status_word(entry.status)));
        };
        a.canceled = true;
        a.fit = None;
        let on_loop = a.on_loop;
        if on_loop {
            let _ = self.to_loop.try_send(Command::Halt);
        } else {
            self.active = None;
        }
        self.calibration_book(id, |v| {
            v.finish(CalibrationStatus::Canceled, now, Some("canceled".into()))
        });
        self.calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)
    }

    /// Whether calibration `id` may be applied now: its result.
    fn applicable(
        &self,
        id: u64,
        cell: &Lent<'_>,
    ) -> Result<CalibrationResult, CalibrationRefusal> {
        let entry = self
            .calibration_entry(id)
            .ok_or(CalibrationRefusal::Unknown)?;
        if entry.status != CalibrationStatus::Succeeded {
            return Err(CalibrationRefusal::Status(status_word(entry.status)));
        }
        if entry.applied.is_some() {
            return Err(CalibrationRefusal::Applied);
        }
        if let Some(e) = self.busy(cell) {
            return Err(CalibrationRefusal::Busy(e));
        }
        entry
            .result
            .ok_or(CalibrationRefusal::Status("without a result"))
    }

    /// The loop took over the new model of calibration `id`.
    fn applied(&mut self, id: u64, now: f64) {
        self.calibration_book(id, |v| v.applied = Some(now));
    }

    /// Drains the tap: the session fed, each measurement answered, the
    /// controller copy handed over; then the fit's result.
    pub fn poll(&mut self, now: f64) {
        let Some(a) = self.active.as_mut() else {
            return;
        };
        while let Ok(c) = a.copies.try_recv() {
            a.session.controller_before_swing(*c);
        }
        while let Ok(p) = self.spent.1.try_recv() {
            if a.before_rod.is_none() {
                a.before_rod = Some(p);
            }
        }
        let mut lost = None;
        let mut answered = false;
        while let Ok(t) = a.samples.try_recv() {
            if t.seq != a.next_seq && lost.is_none() {
                lost = Some(t.seq - a.next_seq);
            }
            a.next_seq = t.seq + 1;
            if a.canceled {
                continue;
            }
            if a.session.sample(&t.raw, t.stage, t.phase).is_none() {
                continue;
            }
            // Before the answer, as core's driver does: the free swing's
            // gains where an excitation follows (the copy after them, so
            // the replay is of the controller that swings), the swings'
            // rod into the loop's model once they are all measured.
            answered = true;
            let copy = a.session.wants_controller();
            if let (true, Some((g, d))) = (copy, &a.swing) {
                let to = Retune::Gains(Box::new(g.clone()), Box::new(d.clone()));
                if self
                    .to_loop
                    .try_send(Command::Retune { goal: a.id, to })
                    .is_ok()
                {
                    a.session.swing_released();
                    a.gains_on = GainsOn::Swing;
                }
            }
            // The swings' rod, then the geometry the readings so far show
            // (with that rod), into the loop's model at rest before the
            // next leg.
            let rod = a.session.loop_rod();
            if let Some(l) = rod {
                tracing::info!(
                    "calibration {}: the loop's model takes the swings' rod, l = {l:.6} m",
                    a.id
                );
            }
            let next = a.session.loop_geometry().or_else(|| {
                rod.map(|l| cabletwin_core::config::Config {
                    l,
                    ..a.session.model().clone()
                })
            });
            if let Some(model) = next {
                match Pilot::new(&model, &a.session.poses_gains()) {
                    Ok(p) => {
                        tracing::debug!(
                            "calibration {}: the loop's model takes the geometry of {} readings",
                            a.id,
                            a.session.readings().count()
                        );
                        let to = Retune::Model {
                            next: Box::new(p),
                            spent: self.spent.0.clone(),
                        };
                        let _ = self.to_loop.try_send(Command::Retune { goal: a.id, to });
                    }
                    Err(e) => tracing::warn!(
                        "calibration {}: no controller on the calibration's model so far: {e}",
                        a.id
                    ),
                }
            }
            let _ = self.to_loop.try_send(Command::Answer { goal: a.id, copy });
        }
        // The last swing recorded: the poses' gains, the damping back on
        // (the loop takes them at rest).
        if a.session.wants_poses_gains() && !a.canceled {
            let (g, d) = &a.poses;
            let to = Retune::Gains(Box::new(g.clone()), Box::new(d.clone()));
            if self
                .to_loop
                .try_send(Command::Retune { goal: a.id, to })
                .is_ok()
            {
                a.session.poses_gains_taken();
                a.gains_on = GainsOn::Poses;
                tracing::debug!(
                    "calibration {}: the poses' gains sent after the sample of t = {:.3} s",
                    a.id,
                    a.session.poses_gains_since().unwrap_or(f64::NAN)
                );
            }
        }
        let (id, canceled) = (a.id, a.canceled);
        if let (Some(n), false) = (lost, canceled) {
            // The swing's replay and the stillness windows need every period.
            let _ = self.to_loop.try_send(Command::Halt);
            a.canceled = true;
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
        if answered {
            if let Some((pose, step)) = self.active.as_ref().map(Active::progress) {
                self.calibration_book(id, |v| {
                    v.pose = pose;
                    v.step = Some(step);
                });
            }
        }
        self.poll_fit(now);
    }

    fn poll_fit(&mut self, now: f64) {
        let Some(a) = self.active.as_mut() else {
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
        self.active = None;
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
    fn run_done(&mut self, d: GoalDone) {
        let Some(a) = self.active.as_mut().filter(|a| a.on_loop && a.id == d.goal) else {
            return;
        };
        a.on_loop = false;
        let id = a.id;
        self.restore();
        let Some(a) = self.active.as_mut() else {
            return;
        };
        if a.canceled {
            self.active = None;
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
        self.active = None;
        self.calibration_book(id, |v| {
            v.finish(CalibrationStatus::Aborted, d.time, Some(why))
        });
    }

    /// The run has ended: the loop gets back the controller it had before
    /// the swings' rod, switched back to its own gains here (it ran the
    /// poses' when it was replaced; one change, as the loop holds one),
    /// or its own gains where the run ended before the rod was taken.
    fn restore(&mut self) {
        let Some(a) = self.active.as_mut() else {
            return;
        };
        while let Ok(p) = self.spent.1.try_recv() {
            if a.before_rod.is_none() {
                a.before_rod = Some(p);
            }
        }
        let to = match (a.before_rod.take(), &a.own) {
            (Some(mut next), own) => {
                if let Some((g, d)) = own {
                    if let Err(e) = next.set_gains(g.clone(), d.clone()) {
                        tracing::warn!("calibration {}: the loop's own gains: {e}", a.id);
                    }
                }
                Retune::Model {
                    next,
                    spent: self.spent.0.clone(),
                }
            }
            (None, Some((g, d))) if a.gains_on != GainsOn::Own => {
                Retune::Gains(Box::new(g.clone()), Box::new(d.clone()))
            }
            _ => return,
        };
        a.gains_on = GainsOn::Own;
        let _ = self.to_loop.try_send(Command::Retune { goal: a.id, to });
    }

    /// A fault: the loop dropped the run.
    pub fn fault(&mut self, time: f64) {
        let Some(a) = self.active.as_ref().filter(|a| a.on_loop) else {
            return;
        };
        let (id, canceled) = (a.id, a.canceled);
        self.active = None;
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

#[cfg(test)]
mod tests {
    use super::*;
    use cabletwin_core::calibration::Request;
    use cabletwin_core::config::{Config, ControllerKind};

    /// A calibration that starts with a swing: the free swing's gains go
    /// to the loop before its run, and the run's tap asks for the
    /// controller's copy at its start (the first swing has no answer
    /// before it).
    #[test]
    fn the_first_swing_is_free_and_copied() {
        let cfg = Config::default();
        let gains = cfg.start_gains();
        assert_ne!(gains.controller, ControllerKind::El);
        let session = Session::new(&cfg, &gains, &Request::default()).unwrap();
        assert!(session.wants_controller(), "the swings come first");
        let (to_loop, from_job) = bounded(16);
        let mut job = CalibrationJob::new(
            Default::default(),
            Journal::disabled(),
            Arc::new(Notify::new()),
            to_loop,
            None,
        );
        let layout = Layout::new(&[]);
        let cell = Lent {
            here: cfg.start_reflector(),
            now: 1.0,
            layout: &layout,
            goal_open: None,
            in_fault: false,
        };
        let view = job.start(Box::new(session), &cell).unwrap();
        assert_eq!(view.status, CalibrationStatus::Running, "{view:?}");
        assert_eq!(view.step, Some(CalibrationStep::Swing));
        match from_job.try_recv() {
            Ok(Command::Retune {
                goal,
                to: Retune::Gains(g, _),
            }) => {
                assert_eq!(goal, view.id);
                assert_eq!(g.controller, ControllerKind::El);
            }
            _ => panic!("the free swing's gains first"),
        }
        match from_job.try_recv() {
            Ok(Command::Run { goal, tap, .. }) => {
                assert_eq!(goal, view.id);
                assert!(tap.is_some_and(|t| t.copy_at_start));
            }
            _ => panic!("then the run"),
        }
        assert!(job
            .active
            .as_ref()
            .is_some_and(|a| a.gains_on == GainsOn::Swing));
    }
}
