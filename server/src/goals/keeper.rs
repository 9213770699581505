//! The goals thread: the one owner of the goal lifecycle.
//!
//! It holds the queue and the goal running, writes the [`GoalBook`] (the
//! only writer) and wakes the long polls when it changes. The handlers hand
//! it planned goals, cancels and stops ([`GoalCommand`], each answered once
//! the book shows it). It hands the control loop one whole goal at a time
//! ([`Command::Run`]: its stages on core's stage engine, which the loop
//! drives) or asks it to come to rest ([`Command::Halt`]), and hears back
//! each goal's progress, grips and releases and end, a fault, a recovery
//! ([`LoopEvent`]).
//!
//! Goals are queued, never run here. A queued goal was planned from where
//! the goals before it were to leave the robot and the payloads; when one
//! of them ends otherwise (canceled on its way, aborted before its grips
//! and releases were done), every queued goal is checked against what really
//! happened ([`stages_hold`]) and planned again where it no longer holds, or
//! aborted at once, with the planner's reason, where it cannot be. This
//! thread is not real-time: the loop never plans.
//!
//! It polls its two channels (every [`POLL`]) instead of blocking: a receiver
//! that never waits never registers with the channel, so the control loop's
//! `try_send` never takes a waker lock.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use nalgebra::Vector3;
use tokio::sync::{oneshot, Notify};

use super::{GoalBook, GoalStatus, GoalView};
use crate::calibration::job::{CalibrationCommand, CalibrationJob, Lent};
use crate::calibration::CalibrationBook;
use crate::journal::Journal;
use crate::model::{goal_run, stages_hold, Config, GoalSpec, Outcome, Stage};
use crate::runtime::control_loop::{Command, Ended, GoalDone, LoopEvent, LoopShared, Settle};
use crate::runtime::latest::Latest;
use crate::runtime::rerun_log::RerunMsg;
use crate::runtime::snapshot::Snapshot;
use crate::sync::Locked;

/// How often the goals thread looks at its channels.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(1);

/// Goals queued at most (the one running not counted).
pub const QUEUE_CAPACITY: usize = 256;

/// A goal planned by a handler, for the queue.
pub struct NewGoal {
    /// The book's entry (its id and status are the keeper's to set).
    pub view: GoalView,
    /// The goal as asked for, to plan it again from elsewhere.
    pub spec: GoalSpec,
    /// Its stages, planned from where the open goals were to end with the
    /// payloads where they were to leave them (the book's projection), at
    /// least one.
    pub stages: Vec<Stage>,
    /// When each stage counts as settled.
    pub settle: Settle,
}

/// Why a goal was not queued.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubmitError {
    /// The server is in fault.
    #[error("the server is in fault; POST /api/recover first")]
    InFault,
    /// The queue is full.
    #[error("goal queue is full ({QUEUE_CAPACITY})")]
    QueueFull,
    /// An open goal ended otherwise than planned while this one was
    /// planned, and from where it left things this one is infeasible.
    #[error("{0}")]
    Infeasible(String),
    /// A calibration runs.
    #[error("calibration {0} is running; goals wait until it has ended (DELETE /api/calibration/{0} cancels it)")]
    Calibrating(u64),
}

/// Why a goal cannot be canceled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CancelError {
    /// No goal with this id in the book.
    #[error("no such goal")]
    Unknown,
    /// It has finished.
    #[error("goal is already {0:?}")]
    Finished(GoalStatus),
}

/// A request to the goals thread, with its reply channel.
pub enum GoalCommand {
    /// Queue a planned goal; replies its entry (`queued`, or `active` when
    /// it started at once).
    Submit(Box<NewGoal>, oneshot::Sender<Result<GoalView, SubmitError>>),
    /// Cancel a goal; replies its entry (`canceled`, or `canceling` while
    /// the robot comes to rest).
    Cancel(u64, oneshot::Sender<Result<GoalView, CancelError>>),
    /// A calibration's command, for its job.
    Calibration(CalibrationCommand),
    /// The loop took over a new model (a calibration applied): re-planning
    /// uses it from now on.
    Remodeled(Box<Config>, oneshot::Sender<()>),
}

/// A goal waiting for its turn.
pub(super) struct Queued {
    pub(super) id: u64,
    spec: GoalSpec,
    stages: Vec<Stage>,
    settle: Settle,
}

/// The goal running.
pub(super) struct ActiveGoal {
    pub(super) id: u64,
    canceling: bool,
}

/// What the goals thread is started with.
pub struct KeeperParts {
    /// The configuration (re-planning).
    pub config: Config,
    /// The book it writes.
    pub book: Arc<Mutex<GoalBook>>,
    /// Notified after each change of the book.
    pub changed: Arc<Notify>,
    /// Requests from the handlers.
    pub commands: Receiver<GoalCommand>,
    /// What the loop reports.
    pub events: Receiver<LoopEvent>,
    /// Goals and halts to the loop.
    pub to_loop: Sender<Command>,
    /// The loop's latest state (simulated time, the reference at rest).
    pub state: Arc<Latest<Snapshot>>,
    /// The payloads' marks to the Rerun logger after each grip or release.
    pub rerun: Option<Sender<RerunMsg>>,
    /// Each goal's entry after every write of the book (never waited on).
    pub journal: Journal,
    /// The calibrations' book it writes (notified on `changed` too).
    pub calibrations: Arc<Mutex<CalibrationBook>>,
    /// What the loop shares: the stops asked
    /// ([`crate::runtime::control_loop::StopLatch`]), which this thread
    /// reads at each poll, before it starts a goal and between two goals it
    /// plans again.
    pub shared: Arc<LoopShared>,
}

/// The goals thread's state.
pub struct GoalKeeper {
    pub(super) parts: KeeperParts,
    pub(super) queue: VecDeque<Queued>,
    pub(super) running: Option<ActiveGoal>,
    pub(super) fault: bool,
    /// The calibrations: their job and their book.
    pub(super) calibration: CalibrationJob,
    /// Stops taken (the latch's `asked` when last read).
    stops_seen: u64,
}

/// Starts the goals thread. It ends when the control loop has ended (its
/// event channel closed).
pub fn spawn(parts: KeeperParts) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("goals".into())
        .spawn(move || GoalKeeper::new(parts).run())
}

impl GoalKeeper {
    /// A keeper with an empty queue.
    pub fn new(parts: KeeperParts) -> Self {
        let calibration = CalibrationJob::new(
            parts.calibrations.clone(),
            parts.journal.clone(),
            parts.changed.clone(),
            parts.to_loop.clone(),
            parts.rerun.clone(),
        );
        let keeper = Self {
            parts,
            queue: VecDeque::new(),
            running: None,
            fault: false,
            calibration,
            stops_seen: 0,
        };
        keeper.mark_payloads();
        keeper
    }

    /// Serves until the loop's event channel closes.
    pub fn run(mut self) {
        loop {
            if !self.poll() {
                return;
            }
            std::thread::sleep(POLL);
        }
    }

    /// Handles what has come in on both channels; false once the loop is gone.
    pub fn poll(&mut self) -> bool {
        // A calibration's readings first: its measurements are answered
        // before the loop's report of its end is read.
        let now = self.now();
        self.calibration.poll(now);
        self.take_stop();
        loop {
            match self.parts.events.try_recv() {
                Ok(ev) => self.on_event(ev),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return false,
            }
        }
        while let Ok(cmd) = self.parts.commands.try_recv() {
            self.on_command(cmd);
        }
        true
    }

    pub(super) fn now(&self) -> f64 {
        self.parts.state.get().time
    }

    /// Writes the book, hands the journal every entry written, then wakes
    /// the long polls.
    fn book<T>(&self, f: impl FnOnce(&mut GoalBook) -> T) -> T {
        let (r, written) = {
            let mut book = locked(&self.parts.book);
            let r = f(&mut book);
            let written: Vec<GoalView> = book
                .take_changed()
                .into_iter()
                .filter_map(|id| book.get(id).cloned())
                .collect();
            (r, written)
        };
        for g in &written {
            self.parts.journal.goal(g);
        }
        self.parts.changed.notify_waiters();
        r
    }

    /// Ends a goal that never ran, or was cut short, as `aborted`.
    fn abort(&self, id: u64, time: f64, reason: &str) {
        self.book(|b| b.finish(id, GoalStatus::Aborted, time, None, Some(reason)));
    }

    fn entry(&self, id: u64) -> Option<GoalView> {
        locked(&self.parts.book).get(id).cloned()
    }

    /// The payloads' marks to the Rerun scene.
    fn mark_payloads(&self) {
        if let Some(tx) = &self.parts.rerun {
            let marks = locked(&self.parts.book).payload_marks();
            let _ = tx.try_send(RerunMsg::Payloads(marks));
        }
    }

    fn on_command(&mut self, cmd: GoalCommand) {
        match cmd {
            GoalCommand::Submit(goal, reply) => {
                let r = self.submit(*goal);
                let _ = reply.send(r);
            }
            GoalCommand::Cancel(id, reply) => {
                let r = self.cancel(id);
                let _ = reply.send(r);
            }
            GoalCommand::Calibration(cmd) => {
                let (here, now) = {
                    let s = self.parts.state.get();
                    (Vector3::from(s.reference), s.time)
                };
                let layout = locked(&self.parts.book).projected_layout();
                let lent = Lent {
                    here,
                    now,
                    layout: &layout,
                    goal_open: self.open_goal(),
                    in_fault: self.fault,
                };
                self.calibration.command(cmd, &lent);
            }
            GoalCommand::Remodeled(config, reply) => {
                self.parts.config = *config;
                let _ = reply.send(());
            }
        }
    }

    /// The goal open first (running, else the first queued), if any.
    fn open_goal(&self) -> Option<u64> {
        self.running
            .as_ref()
            .map(|r| r.id)
            .or_else(|| self.queue.front().map(|q| q.id))
    }

    /// Where the robot stands now, or where the open goals will leave it.
    fn queue_end(&self, book: &GoalBook) -> Vector3<f64> {
        Vector3::from(
            book.last_open_end()
                .unwrap_or_else(|| self.parts.state.get().reference),
        )
    }

    fn submit(&mut self, goal: NewGoal) -> Result<GoalView, SubmitError> {
        if self.fault {
            return Err(SubmitError::InFault);
        }
        if let Some(id) = self.calibration.running() {
            return Err(SubmitError::Calibrating(id));
        }
        if self.queue.len() >= QUEUE_CAPACITY {
            return Err(SubmitError::QueueFull);
        }
        let NewGoal {
            mut view,
            spec,
            mut stages,
            settle,
        } = goal;
        // Planned against the book's projection; an open goal may have
        // ended otherwise meanwhile.
        let (from, layout) = {
            let book = locked(&self.parts.book);
            (self.queue_end(&book), book.projected_layout())
        };
        if !stages_hold(&self.parts.config, from, &stages, &layout) {
            stages = spec
                .plan(&self.parts.config, from, &layout)
                .map_err(|e| SubmitError::Infeasible(e.to_string()))?;
            view.replanned(&stages);
        }
        let queued = self.book(|b| b.insert(view).clone());
        let id = queued.id;
        self.queue.push_back(Queued {
            id,
            spec,
            stages,
            settle,
        });
        if self.running.is_none() {
            let (here, now) = {
                let s = self.parts.state.get();
                (Vector3::from(s.reference), s.time)
            };
            self.start_next(here, now);
        }
        // Inserted open, the book keeps it: the entry as it is now.
        Ok(self.entry(id).unwrap_or(queued))
    }

    fn cancel(&mut self, id: u64) -> Result<GoalView, CancelError> {
        let entry = self.entry(id).ok_or(CancelError::Unknown)?;
        if entry.status.is_terminal() {
            return Err(CancelError::Finished(entry.status));
        }
        // An open goal is queued or running.
        if let Some(pos) = self.queue.iter().position(|q| q.id == id) {
            self.queue.remove(pos);
            let now = self.now();
            self.book(|b| {
                b.finish(
                    id,
                    GoalStatus::Canceled,
                    now,
                    None,
                    Some("canceled while queued"),
                )
            });
            // The goals after it were planned from where it was to end.
            let here = Vector3::from(self.parts.state.get().reference);
            if self.running.is_none() {
                self.start_next(here, now);
            } else {
                self.recheck_queue(None, now);
            }
        } else {
            self.cancel_running();
        }
        self.entry(id).ok_or(CancelError::Unknown)
    }

    fn cancel_running(&mut self) {
        if let Some(r) = self.running.as_mut() {
            if !r.canceling {
                r.canceling = true;
                let id = r.id;
                self.book(|b| b.canceling(id));
                let _ = self.parts.to_loop.try_send(Command::Halt);
            }
        }
    }

    /// A stop asked since the last look (the loop's stop latch): the queue
    /// and the calibration dropped, the goal running canceled (the loop has
    /// halted it already, or does at its next period). Whether there was
    /// one.
    fn take_stop(&mut self) -> bool {
        let asked = self.parts.shared.stops.asked();
        if asked <= self.stops_seen {
            return false;
        }
        self.stops_seen = asked;
        self.stop();
        true
    }

    /// Whether a stop waits to be taken (planning gives way to it).
    fn stop_waits(&self) -> bool {
        self.parts.shared.stops.asked() > self.stops_seen
    }

    fn stop(&mut self) {
        let now = self.now();
        let stopped: Vec<u64> = self.queue.drain(..).map(|q| q.id).collect();
        self.book(|b| {
            for id in stopped {
                b.finish(id, GoalStatus::Canceled, now, None, Some("stopped"));
            }
        });
        if self.running.is_some() {
            self.cancel_running();
        } else if !self.calibration.stop(now) {
            let _ = self.parts.to_loop.try_send(Command::Halt);
        }
    }

    fn on_event(&mut self, ev: LoopEvent) {
        match ev {
            LoopEvent::Progress(p) if self.is_running(p.goal) => {
                self.book(|b| b.progress(p.goal, p.stage, p.phase));
            }
            LoopEvent::Progress(_) => {}
            LoopEvent::Acted { goal, done } if self.is_running(goal) => {
                self.book(|b| b.action_done(goal, &done));
                self.mark_payloads();
            }
            LoopEvent::Acted { .. } => {}
            LoopEvent::GoalDone(done) => {
                if !self.calibration.ended(done) {
                    self.goal_done(done);
                }
            }
            LoopEvent::Fault { time, reason } => {
                self.fault = true;
                // The operator reads why in the audit too, beside the state
                // and /api/health.
                self.parts.journal.audit(crate::journal::AuditRecord {
                    id: 0,
                    time: crate::journal::now_rfc3339(),
                    role: "server".into(),
                    remote: String::new(),
                    method: "FAULT".into(),
                    path: "control loop".into(),
                    status: 503,
                    summary: reason.to_string(),
                    count: None,
                });
                self.calibration.fault(time);
                let aborted: Vec<u64> = self
                    .running
                    .take()
                    .map(|r| r.id)
                    .into_iter()
                    .chain(self.queue.drain(..).map(|q| q.id))
                    .collect();
                // The operator's quick stop cancels what it stops, as a
                // stop does; any other fault aborts it.
                let quick = reason == crate::runtime::snapshot::FaultReason::QuickStop;
                for id in aborted {
                    if quick {
                        self.book(|b| {
                            b.finish(id, GoalStatus::Canceled, time, None, Some("stopped"))
                        });
                    } else {
                        self.abort(id, time, "fault");
                    }
                }
            }
            LoopEvent::Recovered { .. } => self.fault = false,
            LoopEvent::Stopped { .. } => {
                self.take_stop();
            }
        }
    }

    fn is_running(&self, id: u64) -> bool {
        self.running.as_ref().is_some_and(|r| r.id == id)
    }

    fn goal_done(&mut self, d: GoalDone) {
        let Some(r) = self.running.take_if(|r| r.id == d.goal) else {
            return; // a goal that a fault ended meanwhile
        };
        let (status, reason) = match d.ended {
            Ended::Run(Outcome::Succeeded) if r.canceling => {
                (GoalStatus::Canceled, Some("canceled".to_string()))
            }
            Ended::Run(Outcome::Succeeded) => (GoalStatus::Succeeded, None),
            Ended::Run(Outcome::Canceled) => (GoalStatus::Canceled, Some("canceled".to_string())),
            Ended::Run(Outcome::Aborted { reason, .. }) => {
                (GoalStatus::Aborted, Some(reason.to_string()))
            }
            Ended::Fault => (GoalStatus::Aborted, Some("fault".to_string())),
            Ended::Superseded => (GoalStatus::Aborted, Some("superseded".to_string())),
        };
        self.book(|b| b.finish(r.id, status, d.time, Some(d.error), reason.as_deref()));
        self.start_next(Vector3::from(d.reference), d.time);
    }

    /// Checks every queued goal against where the goals before it leave the
    /// robot (the first from `here`, the reference at rest, or from where
    /// the goal running ends) and the payloads (the book's layout as the
    /// grips and releases done left it, with the open goals' actions before
    /// it): planned again where its stages no longer hold, aborted with the
    /// planner's reason where it is infeasible now.
    fn recheck_queue(&mut self, here: Option<Vector3<f64>>, now: f64) {
        let cfg = self.parts.config.clone();
        let mut from = match here {
            Some(h) => h,
            None => {
                let running_end = self
                    .running
                    .as_ref()
                    .and_then(|r| locked(&self.parts.book).get(r.id).map(|g| g.end));
                match running_end {
                    Some(end) => Vector3::from(end),
                    None => Vector3::from(self.parts.state.get().reference),
                }
            }
        };
        let mut k = 0;
        while k < self.queue.len() {
            if self.stop_waits() {
                // The stop drops the queue: planning it further is wasted.
                return;
            }
            let id = self.queue[k].id;
            let layout = locked(&self.parts.book).layout_before(id);
            let q = &mut self.queue[k];
            if !stages_hold(&cfg, from, &q.stages, &layout) {
                match q.spec.plan(&cfg, from, &layout) {
                    Ok(stages) => {
                        q.stages = stages;
                        let planned = q.stages.clone();
                        self.book(|b| b.replanned(id, &planned));
                    }
                    Err(e) => {
                        self.queue.remove(k);
                        self.abort(
                            id,
                            now,
                            &format!(
                                "infeasible from where the goals before it left the robot \
                                 and the payloads: {e}"
                            ),
                        );
                        continue;
                    }
                }
            }
            if let Some(s) = self.queue[k].stages.last() {
                from = s.path.end();
            }
            k += 1;
        }
    }

    /// Starts the next queued goal from `here` (the reference at rest),
    /// the queue checked first against what the goals before did.
    fn start_next(&mut self, here: Vector3<f64>, now: f64) {
        if self.running.is_some() || self.calibration.running().is_some() {
            return;
        }
        self.recheck_queue(Some(here), now);
        while self.running.is_none() {
            if self.take_stop() {
                return;
            }
            let Some(q) = self.queue.pop_front() else {
                return;
            };
            // No goal moves the robot before its record is on disk (its
            // submission waits for the same commit, so this rarely waits):
            // a journal that cannot take it aborts the goal, unstarted.
            if let Err(e) = self.parts.journal.durable_blocking() {
                tracing::error!("goal {} not started: {e}", q.id);
                self.abort(q.id, now, "journal_failed");
                continue;
            }
            let run = Box::new(goal_run(&self.parts.config, q.stages, q.settle));
            let cmd = Command::Run {
                goal: q.id,
                run,
                tap: None,
            };
            if self.parts.to_loop.try_send(cmd).is_err() {
                self.abort(q.id, now, "the control loop is busy");
                continue;
            }
            self.book(|b| b.activate(q.id, now));
            self.running = Some(ActiveGoal {
                id: q.id,
                canceling: false,
            });
        }
    }
}

/// The book, locked. This thread is its only writer, so a reader that
/// panicked holding the lock left it whole: a poisoned lock is taken as is.
pub(super) fn locked(book: &Mutex<GoalBook>) -> std::sync::MutexGuard<'_, GoalBook> {
    book.locked()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::goals::Cell;
    use crate::model::{goal_spec, Action, Frame, GoalRun, Input, Layout, Leg, Phase, Step};
    use crate::runtime::control_loop::ActionDone;
    use crate::runtime::control_loop::Progress;

    /// A keeper with the loop played by the test: what the keeper sends the
    /// loop comes out of `to_loop`, what the loop reports goes into `events`.
    struct Rig {
        keeper: GoalKeeper,
        book: Arc<Mutex<GoalBook>>,
        commands: Sender<GoalCommand>,
        events: Sender<LoopEvent>,
        to_loop: Receiver<Command>,
        cfg: Config,
        shared: Arc<LoopShared>,
    }

    fn rig() -> Rig {
        let cfg = Config::default();
        let cell = cfg.effective_payloads();
        let book = Arc::new(Mutex::new(GoalBook::with_cell(Cell {
            names: cell.iter().map(|p| p.name.clone()).collect(),
            masses: cell.iter().map(|p| p.mass).collect(),
            layout: Layout::new(&cell),
            grip_radius: cfg.grip_radius,
        })));
        let (commands, commands_rx) = crossbeam_channel::bounded(16);
        let (events, events_rx) = crossbeam_channel::bounded(16);
        let (to_loop_tx, to_loop) = crossbeam_channel::bounded(16);
        let state = Arc::new(Latest::new(Snapshot::initial(
            cfg.start_connection_point().into(),
            cfg.start_reflector().into(),
        )));
        let shared = Arc::new(LoopShared::new());
        let keeper = GoalKeeper::new(KeeperParts {
            config: cfg.clone(),
            book: book.clone(),
            changed: Arc::new(Notify::new()),
            commands: commands_rx,
            events: events_rx,
            to_loop: to_loop_tx,
            state,
            rerun: None,
            journal: Journal::disabled(),
            calibrations: Default::default(),
            shared: shared.clone(),
        });
        Rig {
            keeper,
            shared,
            book,
            commands,
            events,
            to_loop,
            cfg,
        }
    }

    /// The goal the keeper sent the loop.
    struct Sent {
        goal: u64,
        run: Box<GoalRun>,
    }

    impl Sent {
        /// The engine's first step: the first stage's path.
        fn first_path(&mut self) -> crate::model::Path {
            match self.run.tick(&Input {
                now: 0.0,
                reflector: Vector3::zeros(),
                swing: 0.0,
                moving: false,
                answer: None,
            }) {
                Step::Follow(p) => p,
                s => panic!("{s:?}"),
            }
        }
    }

    impl Rig {
        /// A goal through `targets` from `from`, planned as the handler does
        /// (against the book's projection).
        fn goal(&self, from: Vector3<f64>, targets: &[([f64; 3], Option<Action>)]) -> NewGoal {
            let legs: Vec<Leg> = targets
                .iter()
                .map(|(t, _)| Leg {
                    target: Vector3::from(*t),
                    duration: Some(1.0),
                })
                .collect();
            let actions: Vec<_> = targets.iter().map(|(_, a)| *a).collect();
            let spec = goal_spec(&self.cfg.start_gains(), legs, actions, Frame::Reflector);
            let layout = self.book.lock().unwrap().projected_layout();
            let stages = spec.plan(&self.cfg, from, &layout).expect("plan");
            let view =
                GoalView::planned(vec![], Frame::Reflector, &Settle::default(), 0.0, &stages);
            NewGoal {
                view,
                spec,
                stages,
                settle: Settle::default(),
            }
        }

        fn submit(&mut self, g: NewGoal) -> Result<GoalView, SubmitError> {
            let (tx, mut rx) = oneshot::channel();
            self.commands
                .send(GoalCommand::Submit(Box::new(g), tx))
                .unwrap();
            assert!(self.keeper.poll());
            rx.try_recv().expect("answered")
        }

        fn cancel(&mut self, id: u64) -> Result<GoalView, CancelError> {
            let (tx, mut rx) = oneshot::channel();
            self.commands.send(GoalCommand::Cancel(id, tx)).unwrap();
            assert!(self.keeper.poll());
            rx.try_recv().expect("answered")
        }

        fn report(&mut self, ev: LoopEvent) {
            self.events.send(ev).unwrap();
            assert!(self.keeper.poll());
        }

        /// The goal the keeper sent the loop (and that it sent only one).
        fn sent(&self) -> Sent {
            match self.to_loop.try_recv() {
                Ok(Command::Run { goal, run, .. }) => {
                    assert!(self.to_loop.is_empty(), "one command at a time");
                    Sent { goal, run }
                }
                Ok(_) => panic!("expected a goal"),
                Err(_) => panic!("nothing sent to the loop"),
            }
        }

        /// Goal 1 from the start to `a`, running, and goal 2 back,
        /// queued: goal 1 as sent, the start and `a`.
        fn there_and_back(&mut self) -> (Sent, Vector3<f64>, [f64; 3]) {
            let start = self.cfg.start_reflector();
            let a = [0.1, 0.0, 0.7];
            let g1 = self.goal(start, &[(a, None)]);
            let g2 = self.goal(Vector3::from(a), &[(start.into(), None)]);
            self.submit(g1).unwrap();
            let sent = self.sent();
            self.submit(g2).unwrap();
            (sent, start, a)
        }

        fn status(&self, id: u64) -> GoalView {
            self.book.lock().unwrap().get(id).cloned().unwrap()
        }
    }

    fn done(goal: u64, ended: Ended, time: f64, reference: [f64; 3]) -> LoopEvent {
        LoopEvent::GoalDone(GoalDone {
            goal,
            ended,
            time,
            error: 2e-5,
            reference,
        })
    }

    #[test]
    fn a_goal_runs_on_the_loop_whole_and_the_book_follows_its_stages() {
        let mut r = rig();
        let start = r.cfg.start_reflector();
        let pad = r.cfg.effective_payloads()[0].position;
        let end = [0.1, 0.0, 0.7];
        let g = r.goal(start, &[(pad, Some(Action::Grip)), (end, None)]);
        let v = r.submit(g).unwrap();
        assert_eq!((v.id, v.status, v.stages), (1, GoalStatus::Active, 2));
        let mut sent = r.sent();
        assert_eq!((sent.goal, sent.run.stages()), (1, 2));
        assert!((sent.first_path().start() - start).norm() < 1e-12);
        // Progress shows in the book; the grip moves the payload.
        r.report(LoopEvent::Progress(Progress {
            goal: 1,
            stage: 0,
            phase: Phase::Gripping,
        }));
        let g = r.status(1);
        assert_eq!((g.stage, g.phase), (Some(0), Some(Phase::Gripping)));
        r.report(LoopEvent::Acted {
            goal: 1,
            done: ActionDone {
                action: Action::Grip,
                payload: 0,
                position: pad,
                target: pad,
                swing_rad: 0.0,
            },
        });
        assert_eq!(
            r.book.lock().unwrap().cell().unwrap().layout.held(),
            Some(0)
        );
        r.report(LoopEvent::Progress(Progress {
            goal: 1,
            stage: 1,
            phase: Phase::Following,
        }));
        assert_eq!(r.status(1).status, GoalStatus::Active);
        r.report(done(1, Ended::Run(Outcome::Succeeded), 3.0, end));
        let g = r.status(1);
        assert_eq!(g.status, GoalStatus::Succeeded);
        assert_eq!((g.finished, g.final_error), (Some(3.0), Some(2e-5)));
        assert_eq!((g.stage, g.phase), (Some(1), None));
        assert!(r.to_loop.is_empty());
        // A late report of it changes nothing.
        r.report(done(1, Ended::Fault, 4.0, end));
        assert_eq!(r.status(1).status, GoalStatus::Succeeded);
    }

    #[test]
    fn cancels_and_a_goal_replanned_behind_a_canceled_one() {
        let mut r = rig();
        let start = r.cfg.start_reflector();
        let a = [0.1, 0.0, 0.7];
        let first = r.goal(start, &[(a, None)]);
        let second = r.goal(Vector3::from(a), &[([0.0, 0.1, 0.7], None)]);
        let third = r.goal(Vector3::from(a), &[([0.0, -0.1, 0.7], None)]);
        assert_eq!(r.submit(first).unwrap().status, GoalStatus::Active);
        let _ = r.sent();
        assert_eq!(r.submit(second).unwrap().status, GoalStatus::Queued);
        // Planned from `a` as the handler does; goal 2 ends elsewhere, so
        // the keeper plans it again from goal 2's end.
        assert_eq!(r.submit(third).unwrap().status, GoalStatus::Queued);
        assert!(r.to_loop.is_empty(), "queued goals wait");
        // A queued goal is canceled at once.
        let c = r.cancel(3).unwrap();
        assert_eq!(c.status, GoalStatus::Canceled);
        assert_eq!(
            r.cancel(3).unwrap_err(),
            CancelError::Finished(GoalStatus::Canceled)
        );
        assert_eq!(r.cancel(9).unwrap_err(), CancelError::Unknown);
        // The running one: canceling, the loop told to come to rest.
        assert_eq!(r.cancel(1).unwrap().status, GoalStatus::Canceling);
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        // It comes to rest part way; goal 2 is re-planned from there.
        let part_way = [0.05, 0.0, 0.7];
        r.report(done(1, Ended::Run(Outcome::Canceled), 0.6, part_way));
        let g1 = r.status(1);
        assert_eq!(
            (g1.status, g1.reason.as_deref()),
            (GoalStatus::Canceled, Some("canceled"))
        );
        let mut sent = r.sent();
        assert_eq!(sent.goal, 2);
        let path = sent.first_path();
        assert!(
            (path.start() - Vector3::from(part_way)).norm() < 1e-12,
            "re-planned from where it stands"
        );
        assert!((path.end() - Vector3::new(0.0, 0.1, 0.7)).norm() < 1e-9);
        assert_eq!(r.status(2).status, GoalStatus::Active);
        assert_eq!(r.status(2).end, [0.0, 0.1, 0.7]);
    }

    #[test]
    fn after_an_abort_before_its_release_the_queue_is_planned_for_the_payloads_as_they_are() {
        let mut r = rig();
        let start = r.cfg.start_reflector();
        let cell = r.cfg.effective_payloads();
        let (pad, heavy_pad) = (cell[0].position, cell[2].position);
        let spot = [0.0, 0.2, 0.6];
        // Goal 1: grip payload a, set it down at the spot. Goal 2 (planned
        // for a on the spot): grip at the spot, carry it back. Goal 3:
        // grip the heaviest payload (planned for an empty gripper).
        let g1 = r.goal(
            start,
            &[(pad, Some(Action::Grip)), (spot, Some(Action::Release))],
        );
        r.submit(g1).unwrap();
        let _ = r.sent();
        let g2 = r.goal(
            Vector3::from(spot),
            &[(spot, Some(Action::Grip)), (pad, Some(Action::Release))],
        );
        assert_eq!(r.submit(g2).unwrap().status, GoalStatus::Queued);
        let g3 = r.goal(Vector3::from(pad), &[(heavy_pad, Some(Action::Grip))]);
        assert_eq!(r.submit(g3).unwrap().status, GoalStatus::Queued);
        // Goal 1 grips, then is aborted on its way: payload a is still held.
        r.report(LoopEvent::Acted {
            goal: 1,
            done: ActionDone {
                action: Action::Grip,
                payload: 0,
                position: pad,
                target: pad,
                swing_rad: 0.0,
            },
        });
        let here = [0.2, 0.1, 0.65];
        r.report(done(
            1,
            Ended::Run(Outcome::Aborted {
                stage: 1,
                reason: crate::model::AbortReason::GripperTimeout,
            }),
            2.0,
            here,
        ));
        assert_eq!(r.status(1).status, GoalStatus::Aborted);
        // Goal 2 runs from where the robot stands, planned for the mass it
        // really carries (its grip finds the gripper full: the loop's
        // engine will abort it there, not the planner).
        let mut sent = r.sent();
        assert_eq!(sent.goal, 2);
        assert!((sent.first_path().start() - Vector3::from(here)).norm() < 1e-12);
        // Goal 3 was planned for an empty gripper; with goal 2's release of
        // a done it is still one; it stays queued, planned from goal 2's end.
        assert_eq!(r.status(3).status, GoalStatus::Queued);
        // Goal 2 aborts at once (already holding): goal 3 is planned again
        // for the payload still held, and runs.
        r.report(done(
            2,
            Ended::Run(Outcome::Aborted {
                stage: 0,
                reason: crate::model::AbortReason::Gripper(
                    cabletwin_core::payload::ActionError::AlreadyHolding,
                ),
            }),
            3.0,
            here,
        ));
        assert_eq!(
            r.status(2).reason.as_deref(),
            Some("already_holding"),
            "{:?}",
            r.status(2)
        );
        let sent = r.sent();
        assert_eq!(sent.goal, 3);
    }

    #[test]
    fn a_queued_goal_infeasible_from_where_the_goal_before_stopped_is_aborted_with_the_reason() {
        let mut r = rig();
        let start = r.cfg.start_reflector();
        let a = [0.3, 0.0, 0.7];
        let leg = |target: [f64; 3], duration| Leg {
            target: Vector3::from(target),
            duration: Some(duration),
        };
        let g1 = r.goal(start, &[(a, None)]);
        r.submit(g1).unwrap();
        let _ = r.sent();
        // Goal 2: 1 cm in 0.2 s from where goal 1 ends; goal 3 after it.
        let gains = r.cfg.start_gains();
        let spec = goal_spec(
            &gains,
            vec![leg([0.31, 0.0, 0.7], 0.2)],
            vec![None],
            Frame::Reflector,
        );
        let layout = r.book.lock().unwrap().projected_layout();
        let stages = spec
            .plan(&r.cfg, Vector3::from(a), &layout)
            .expect("1 cm in 0.2 s");
        assert!(
            spec.plan(&r.cfg, start, &layout).is_err(),
            "31 cm in 0.2 s must be infeasible for this test"
        );
        let view = GoalView::planned(vec![], Frame::Reflector, &Settle::default(), 0.0, &stages);
        r.submit(NewGoal {
            view,
            spec,
            stages,
            settle: Settle::default(),
        })
        .unwrap();
        let g3 = r.goal(Vector3::new(0.31, 0.0, 0.7), &[([0.0, 0.1, 0.7], None)]);
        r.submit(g3).unwrap();
        // Goal 1 is canceled before it moved: goal 2 cannot be done from
        // there in its time, and says why; goal 3 runs from the start.
        assert_eq!(r.cancel(1).unwrap().status, GoalStatus::Canceling);
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        r.report(done(1, Ended::Run(Outcome::Canceled), 0.1, start.into()));
        let g2 = r.status(2);
        assert_eq!(g2.status, GoalStatus::Aborted);
        let reason = g2.reason.unwrap();
        assert!(reason.starts_with("infeasible from where"), "{reason}");
        assert!(reason.contains("leaves the workspace"), "{reason}");
        let mut sent = r.sent();
        assert_eq!(sent.goal, 3);
        assert!((sent.first_path().start() - start).norm() < 1e-12);
    }

    #[test]
    fn a_fault_aborts_every_open_goal_and_refuses_new_ones_until_recovered() {
        let mut r = rig();
        let (sent, start, a) = r.there_and_back();
        r.report(LoopEvent::Fault {
            time: 0.4,
            reason: crate::runtime::snapshot::FaultReason::Panicked,
        });
        for id in [1, 2] {
            let g = r.status(id);
            assert_eq!(
                (g.status, g.reason.as_deref()),
                (GoalStatus::Aborted, Some("fault"))
            );
        }
        // The loop's report of the goal it dropped changes nothing.
        r.report(done(sent.goal, Ended::Fault, 0.4, a));
        let g3 = r.goal(start, &[(a, None)]);
        assert_eq!(r.submit(g3).unwrap_err(), SubmitError::InFault);
        assert_eq!(r.book.lock().unwrap().all().len(), 2, "nothing queued");
        r.report(LoopEvent::Recovered { time: 1.0 });
        let g3 = r.goal(start, &[(a, None)]);
        assert_eq!(r.submit(g3).unwrap().status, GoalStatus::Active);
        assert_eq!(r.sent().goal, 3);
    }

    #[test]
    fn stop_cancels_the_queue_and_halts_the_loop() {
        let mut r = rig();
        let (sent, _, a) = r.there_and_back();
        r.shared.stops.ask();
        assert!(r.keeper.poll());
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        let g2 = r.status(2);
        assert_eq!(
            (g2.status, g2.reason.as_deref()),
            (GoalStatus::Canceled, Some("stopped"))
        );
        assert_eq!(r.status(1).status, GoalStatus::Canceling);
        // Succeeded before the halt reached the loop: still canceled.
        r.report(done(sent.goal, Ended::Run(Outcome::Succeeded), 1.2, a));
        assert_eq!(r.status(1).status, GoalStatus::Canceled);
        assert!(r.to_loop.is_empty());
        // Idle, a stop still tells the loop to rest.
        r.shared.stops.ask();
        assert!(r.keeper.poll());
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        // Taken once: the next poll sends nothing.
        assert!(r.keeper.poll());
        assert!(r.to_loop.is_empty());
        // The loop gone, the keeper ends.
        drop(r.events);
        assert!(!r.keeper.poll());
    }
}
