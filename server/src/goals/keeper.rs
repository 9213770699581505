//! The goals thread: the one owner of the goal lifecycle.
//!
//! It holds the queue and the goal running, writes the [`GoalBook`] (the
//! only writer) and wakes the long polls when it changes. The handlers hand
//! it planned goals, cancels and stops ([`GoalCommand`], each answered once
//! the book shows it). It hands the control loop one stage at a time
//! ([`Command::Follow`]) or asks it to come to rest ([`Command::Halt`]), and
//! hears back how each stage ended, a fault, a recovery ([`LoopEvent`]).
//!
//! A queued goal planned from where the goal before it was to end, while the
//! robot stands elsewhere (that one was canceled on its way), has its first
//! stage re-planned here when its turn comes: this thread is not real-time,
//! the loop never plans.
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
use crate::pilot::{plan_goal_carrying, Config, Frame, Leg, Stage};
use crate::runtime::control_loop::{Command, LoopEvent, Motion, MotionDone, Outcome, Settle};
use crate::runtime::latest::Latest;
use crate::runtime::rerun_log::RerunMsg;
use crate::runtime::snapshot::Snapshot;
use cabletwin_core::trajectory::Profile;

/// How often the goals thread looks at its channels.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(1);

/// Goals queued at most (the one running not counted).
pub const QUEUE_CAPACITY: usize = 256;

/// A goal planned by a handler, for the queue.
pub struct NewGoal {
    /// The book's entry (its id and status are the keeper's to set).
    pub view: GoalView,
    /// Its stages, planned from `view`'s start, at least one.
    pub stages: Vec<Stage>,
    /// The first stage's legs, to re-plan it from elsewhere at its turn.
    pub first_legs: Vec<Leg>,
    /// Frame of the legs.
    pub frame: Frame,
    /// When each stage counts as settled.
    pub settle: Settle,
    /// The reference profile the stages were planned for.
    pub profile: Profile,
}

/// Why a goal was not queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SubmitError {
    /// The server is in fault.
    #[error("the server is in fault; POST /api/recover first")]
    InFault,
    /// The queue is full.
    #[error("goal queue is full ({QUEUE_CAPACITY})")]
    QueueFull,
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
    /// Cancel every goal and come to rest.
    Stop(oneshot::Sender<()>),
}

/// A goal waiting for its turn.
struct Queued {
    id: u64,
    stages: VecDeque<Stage>,
    first_legs: Vec<Leg>,
    frame: Frame,
    settle: Settle,
    profile: Profile,
}

/// The goal running: the stage the loop carries out, those after it.
struct Running {
    id: u64,
    stage: usize,
    rest: VecDeque<Stage>,
    settle: Settle,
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
    /// Motions and halts to the loop.
    pub to_loop: Sender<Command>,
    /// The loop's latest state (simulated time, the reference at rest).
    pub state: Arc<Latest<Snapshot>>,
    /// The payloads' marks to the Rerun logger after each grip or release.
    pub rerun: Option<Sender<RerunMsg>>,
}

/// The goals thread's state.
pub struct GoalKeeper {
    parts: KeeperParts,
    queue: VecDeque<Queued>,
    running: Option<Running>,
    fault: bool,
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
        if let Some(tx) = &parts.rerun {
            let marks = locked(&parts.book).payload_marks();
            let _ = tx.try_send(RerunMsg::Payloads(marks));
        }
        Self {
            parts,
            queue: VecDeque::new(),
            running: None,
            fault: false,
        }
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

    fn now(&self) -> f64 {
        self.parts.state.get().time
    }

    /// Writes the book, then wakes the long polls.
    fn book<T>(&self, f: impl FnOnce(&mut GoalBook) -> T) -> T {
        let r = f(&mut locked(&self.parts.book));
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
            GoalCommand::Stop(reply) => {
                self.stop();
                let _ = reply.send(());
            }
        }
    }

    fn submit(&mut self, goal: NewGoal) -> Result<GoalView, SubmitError> {
        if self.fault {
            return Err(SubmitError::InFault);
        }
        if self.queue.len() >= QUEUE_CAPACITY {
            return Err(SubmitError::QueueFull);
        }
        let NewGoal {
            view,
            stages,
            first_legs,
            frame,
            settle,
            profile,
        } = goal;
        let queued = self.book(|b| b.insert(view).clone());
        let id = queued.id;
        self.queue.push_back(Queued {
            id,
            stages: stages.into(),
            first_legs,
            frame,
            settle,
            profile,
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
        } else {
            let _ = self.parts.to_loop.try_send(Command::Halt);
        }
    }

    fn on_event(&mut self, ev: LoopEvent) {
        match ev {
            LoopEvent::MotionDone(done) => self.motion_done(done),
            LoopEvent::Fault { time } => {
                self.fault = true;
                let aborted: Vec<u64> = self
                    .running
                    .take()
                    .map(|r| r.id)
                    .into_iter()
                    .chain(self.queue.drain(..).map(|q| q.id))
                    .collect();
                for id in aborted {
                    self.abort(id, time, "fault");
                }
            }
            LoopEvent::Recovered { .. } => self.fault = false,
        }
    }

    fn motion_done(&mut self, d: MotionDone) {
        if !self
            .running
            .as_ref()
            .is_some_and(|r| r.id == d.goal && r.stage == d.stage)
        {
            return; // a goal that a fault ended meanwhile
        }
        let id = d.goal;
        if let Some(a) = d.action {
            self.book(|b| b.action_done(id, &a));
            if let Some(tx) = &self.parts.rerun {
                let marks = locked(&self.parts.book).payload_marks();
                let _ = tx.try_send(RerunMsg::Payloads(marks));
            }
        }
        let Some(r) = self.running.as_mut() else {
            return;
        };
        let end = match d.outcome {
            Outcome::Settled if r.canceling => Some((GoalStatus::Canceled, Some("canceled"))),
            Outcome::Settled => match r.rest.pop_front() {
                Some(next) => {
                    r.stage += 1;
                    let m = motion(id, r.stage, next, r.settle, r.rest.is_empty());
                    match self.parts.to_loop.try_send(m) {
                        Ok(()) => None,
                        Err(_) => Some((GoalStatus::Aborted, Some("the control loop is busy"))),
                    }
                }
                None => Some((GoalStatus::Succeeded, None)),
            },
            Outcome::Canceled => Some((GoalStatus::Canceled, Some("canceled"))),
            Outcome::Aborted(reason) => Some((GoalStatus::Aborted, Some(reason))),
        };
        if let Some((status, reason)) = end {
            self.running = None;
            self.book(|b| b.finish(id, status, d.time, Some(d.error), reason));
            self.start_next(Vector3::from(d.reference), d.time);
        }
    }

    /// Starts the next queued goal from `here` (the reference at rest): its
    /// first stage re-planned from there if it was planned from elsewhere.
    fn start_next(&mut self, here: Vector3<f64>, now: f64) {
        while self.running.is_none() {
            let Some(mut q) = self.queue.pop_front() else {
                return;
            };
            let Some(first) = q.stages.front_mut() else {
                continue;
            };
            if (first.path.start() - here).norm() >= 1e-9 {
                match plan_goal_carrying(
                    &self.parts.config,
                    here,
                    &q.first_legs,
                    q.frame,
                    q.profile,
                    first.carried,
                ) {
                    Ok(path) => first.path = path,
                    Err(_) => {
                        self.abort(q.id, now, "infeasible from where the previous goal ended");
                        continue;
                    }
                }
            }
            let Some(first) = q.stages.pop_front() else {
                continue;
            };
            let m = motion(q.id, 0, first, q.settle, q.stages.is_empty());
            if self.parts.to_loop.try_send(m).is_err() {
                self.abort(q.id, now, "the control loop is busy");
                continue;
            }
            self.book(|b| b.activate(q.id, now));
            self.running = Some(Running {
                id: q.id,
                stage: 0,
                rest: q.stages,
                settle: q.settle,
                canceling: false,
            });
        }
    }
}

/// The book, locked. This thread is its only writer, so a reader that
/// panicked holding the lock left it whole: a poisoned lock is taken as is.
fn locked(book: &Mutex<GoalBook>) -> std::sync::MutexGuard<'_, GoalBook> {
    book.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The loop's command for one stage.
fn motion(goal: u64, stage: usize, s: Stage, settle: Settle, last: bool) -> Command {
    Command::Follow(Box::new(Motion {
        goal,
        stage,
        path: s.path,
        settle,
        action: s.action.map(|a| (a, s.payload)),
        last,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::goals::Cell;
    use crate::pilot::{plan, Action, Layout};

    /// A keeper with the loop played by the test: what the keeper sends the
    /// loop comes out of `to_loop`, what the loop reports goes into `events`.
    struct Rig {
        keeper: GoalKeeper,
        book: Arc<Mutex<GoalBook>>,
        commands: Sender<GoalCommand>,
        events: Sender<LoopEvent>,
        to_loop: Receiver<Command>,
        cfg: Config,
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
        let keeper = GoalKeeper::new(KeeperParts {
            config: cfg.clone(),
            book: book.clone(),
            changed: Arc::new(Notify::new()),
            commands: commands_rx,
            events: events_rx,
            to_loop: to_loop_tx,
            state,
            rerun: None,
        });
        Rig {
            keeper,
            book,
            commands,
            events,
            to_loop,
            cfg,
        }
    }

    impl Rig {
        /// A goal through `targets` from `from`, planned as the handler does.
        fn goal(&self, from: Vector3<f64>, targets: &[([f64; 3], Option<Action>)]) -> NewGoal {
            let legs: Vec<Leg> = targets
                .iter()
                .map(|(t, _)| Leg {
                    target: Vector3::from(*t),
                    duration: Some(1.0),
                })
                .collect();
            let actions: Vec<_> = targets.iter().map(|(_, a)| *a).collect();
            let gains = self.cfg.start_gains();
            let layout = self.book.lock().unwrap().projected_layout();
            let stages = plan(
                &self.cfg,
                &gains,
                from,
                &legs,
                &actions,
                Frame::Reflector,
                &layout,
            )
            .expect("plan");
            let view =
                GoalView::planned(vec![], Frame::Reflector, &Settle::default(), 0.0, &stages);
            NewGoal {
                view,
                stages,
                first_legs: legs[..1].to_vec(),
                frame: Frame::Reflector,
                settle: Settle::default(),
                profile: gains.controller.profile(),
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

        /// The motion the keeper sent the loop (and that it sent only one).
        fn follow(&self) -> Box<Motion> {
            match self.to_loop.try_recv() {
                Ok(Command::Follow(m)) => {
                    assert!(self.to_loop.is_empty(), "one command at a time");
                    m
                }
                Ok(_) => panic!("expected a motion"),
                Err(_) => panic!("nothing sent to the loop"),
            }
        }

        /// Goal 1 from the start to `a`, running, and goal 2 back,
        /// queued: goal 1's motion, the start and `a`.
        fn there_and_back(&mut self) -> (Box<Motion>, Vector3<f64>, [f64; 3]) {
            let start = self.cfg.start_reflector();
            let a = [0.1, 0.0, 0.7];
            let g1 = self.goal(start, &[(a, None)]);
            let g2 = self.goal(Vector3::from(a), &[(start.into(), None)]);
            self.submit(g1).unwrap();
            let m = self.follow();
            self.submit(g2).unwrap();
            (m, start, a)
        }

        fn status(&self, id: u64) -> GoalView {
            self.book.lock().unwrap().get(id).cloned().unwrap()
        }
    }

    fn done(m: &Motion, outcome: Outcome, time: f64) -> LoopEvent {
        LoopEvent::MotionDone(MotionDone {
            goal: m.goal,
            stage: m.stage,
            outcome,
            time,
            error: 2e-5,
            reference: m.path.end().into(),
            action: None,
        })
    }

    #[test]
    fn a_goal_runs_stage_by_stage_and_succeeds() {
        let mut r = rig();
        let start = r.cfg.start_reflector();
        let pad = r.cfg.effective_payloads()[0].position;
        let g = r.goal(start, &[(pad, Some(Action::Grip)), ([0.1, 0.0, 0.7], None)]);
        let v = r.submit(g).unwrap();
        assert_eq!((v.id, v.status), (1, GoalStatus::Active));
        let m = r.follow();
        assert_eq!((m.goal, m.stage, m.last), (1, 0, false));
        assert_eq!(m.action.map(|a| a.0), Some(Action::Grip));
        // The grip done: the book holds the payload, the next stage goes out.
        let mut ev = done(&m, Outcome::Settled, 1.5);
        if let LoopEvent::MotionDone(d) = &mut ev {
            d.action = Some(crate::goals::ActionDone {
                action: Action::Grip,
                payload: 0,
                position: m.path.end().into(),
                target: m.path.end().into(),
            });
        }
        r.report(ev);
        assert_eq!(
            r.book.lock().unwrap().cell().unwrap().layout.held(),
            Some(0)
        );
        let m2 = r.follow();
        assert_eq!((m2.stage, m2.last), (1, true));
        assert!((m2.path.start() - m.path.end()).norm() < 1e-12);
        assert_eq!(r.status(1).status, GoalStatus::Active);
        r.report(done(&m2, Outcome::Settled, 3.0));
        let g = r.status(1);
        assert_eq!(g.status, GoalStatus::Succeeded);
        assert_eq!((g.finished, g.final_error), (Some(3.0), Some(2e-5)));
        assert!(r.to_loop.is_empty());
        // A late report of it changes nothing.
        r.report(done(&m2, Outcome::Aborted("settle_timeout"), 4.0));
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
        let m = r.follow();
        assert_eq!(r.submit(second).unwrap().status, GoalStatus::Queued);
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
        let part_way = Vector3::new(0.05, 0.0, 0.7);
        r.report(LoopEvent::MotionDone(MotionDone {
            reference: part_way.into(),
            ..match done(&m, Outcome::Canceled, 0.6) {
                LoopEvent::MotionDone(d) => d,
                _ => unreachable!(),
            }
        }));
        let g1 = r.status(1);
        assert_eq!(
            (g1.status, g1.reason.as_deref()),
            (GoalStatus::Canceled, Some("canceled"))
        );
        let m = r.follow();
        assert_eq!(m.goal, 2);
        assert!(
            (m.path.start() - part_way).norm() < 1e-12,
            "re-planned from where it stands"
        );
        assert!((m.path.end() - Vector3::new(0.0, 0.1, 0.7)).norm() < 1e-9);
        assert_eq!(r.status(2).status, GoalStatus::Active);
    }

    #[test]
    fn a_fault_aborts_every_open_goal_and_refuses_new_ones_until_recovered() {
        let mut r = rig();
        let (m, start, a) = r.there_and_back();
        r.report(LoopEvent::Fault { time: 0.4 });
        for id in [1, 2] {
            let g = r.status(id);
            assert_eq!(
                (g.status, g.reason.as_deref()),
                (GoalStatus::Aborted, Some("fault"))
            );
        }
        // The loop's report of the motion it dropped changes nothing.
        r.report(done(&m, Outcome::Aborted("fault"), 0.4));
        let g3 = r.goal(start, &[(a, None)]);
        assert_eq!(r.submit(g3).unwrap_err(), SubmitError::InFault);
        assert_eq!(r.book.lock().unwrap().all().len(), 2, "nothing queued");
        r.report(LoopEvent::Recovered { time: 1.0 });
        let g3 = r.goal(start, &[(a, None)]);
        assert_eq!(r.submit(g3).unwrap().status, GoalStatus::Active);
        assert_eq!(r.follow().goal, 3);
    }

    #[test]
    fn stop_cancels_the_queue_and_halts_the_loop() {
        let mut r = rig();
        let (m, _, _) = r.there_and_back();
        let (tx, mut rx) = oneshot::channel();
        r.commands.send(GoalCommand::Stop(tx)).unwrap();
        assert!(r.keeper.poll());
        assert!(rx.try_recv().is_ok());
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        let g2 = r.status(2);
        assert_eq!(
            (g2.status, g2.reason.as_deref()),
            (GoalStatus::Canceled, Some("stopped"))
        );
        assert_eq!(r.status(1).status, GoalStatus::Canceling);
        // Settled before the halt reached the loop: still canceled.
        r.report(done(&m, Outcome::Settled, 1.2));
        assert_eq!(r.status(1).status, GoalStatus::Canceled);
        assert!(r.to_loop.is_empty());
        // Idle, a stop still tells the loop to rest.
        let (tx, _rx) = oneshot::channel();
        r.commands.send(GoalCommand::Stop(tx)).unwrap();
        assert!(r.keeper.poll());
        assert!(matches!(r.to_loop.try_recv(), Ok(Command::Halt)));
        // The loop gone, the keeper ends.
        drop(r.events);
        assert!(!r.keeper.poll());
    }
}
