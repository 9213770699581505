//! The real-time control loop, on its own OS thread (never on tokio).
//!
//! Each wall-clock period (`1 / control_rate_hz`, absolute deadlines, see
//! [`crate::ticker`]):
//!
//! 1. drain the command channel (`try_recv`, never blocks);
//! 2. run `n` control ticks, each `plant.read()` → [`Pilot::tick`] →
//!    `plant.write()`, then the goal's progress (core's stage engine, `goal.rs`). For the simulated plant `n`
//!    follows `--speed F`: each wall period advances `F` control periods of
//!    simulated time (an accumulator handles fractional `F`; at `F = 20` and
//!    1 kHz that is 20 simulated ticks per wall millisecond). The UDP plant
//!    runs exactly one tick per period;
//! 3. publish: the latest [`Snapshot`] into a [`Latest`] cell (the writer
//!    only `try_lock`s; HTTP handlers and each WebSocket stream read it at
//!    their own pace, see [`crate::runtime::latest`] for why not `watch`/`broadcast`), and every
//!    `telemetry_every` simulated ticks a sample to the collector thread
//!    (`try_send`: dropped and counted when the collector is behind). A
//!    goal's progress and end, a fault and a recovery go to the goals thread
//!    ([`LoopEvent`], `try_send` likewise);
//! 4. record the wake-up jitter and the period's own work (`tick_us`: plant
//!    exchange, estimator, controller, publishing), and count a deadline miss
//!    when the work ran past the next deadline. Misses are logged at most
//!    once a second.
//!
//! Nothing here allocates per tick, takes a lock that someone else may hold
//! (`try_lock` only), or waits on anything but the clock. Allocation happens
//! only on events: a stage that starts, a reply.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use hdrhistogram::Histogram;
use tokio::sync::oneshot;

use crate::model::{Config, Controller, Design, Gains, GainsError, GoalRun};
use crate::pilot::Pilot;
use crate::plant::{Plant, PlantError};
use crate::runtime::latest::Latest;
use crate::runtime::snapshot::{EstimatedMass, FaultReason, Mode, Pendulum, Snapshot};
use crate::runtime::supervision::Heartbeat;
use crate::sync::Locked;
use crate::ticker::{jitter_histogram, Ticker, JITTER_MAX_US};
use cabletwin_core::estimator::EstimatorError;

mod goal;
mod readings_clock;

use readings_clock::ReadingsClock;

pub use crate::model::{Settle, MIN_DWELL_S};
pub use goal::{Ended, GoalDone, Progress, Tap, Tapped};

/// Why the loop refused a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// The plant still does not answer (recover refused).
    #[error("the plant still sends no valid sensor frames")]
    PlantSilent,
}

/// Why the loop refused a new model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RemodelError {
    /// In fault.
    #[error("the server is in fault; POST /api/recover first")]
    Fault,
    /// A goal runs or the reference still moves.
    #[error("the robot is not at rest")]
    Moving,
}

/// A controller change a measuring run asks for ([`Command::Retune`]).
pub enum Retune {
    /// Gains with their design.
    Gains(Box<Gains>, Box<Design>),
    /// Another model's controller: the loop takes it over where the
    /// reference holds ([`Pilot::adopt_at_rest`]; the loop's config and
    /// payloads stay) and the pilot it replaced goes back on `spent`, to
    /// be dropped or restored off the control thread.
    Model {
        /// The controller block.
        next: Box<Pilot>,
        /// Where the replaced one goes.
        spent: Sender<Box<Pilot>>,
    },
}

/// A request to the control loop, with its reply channel.
pub enum Command {
    /// Carry out a goal, stage by stage (from the goals thread); its end
    /// comes back as a [`LoopEvent::GoalDone`].
    Run {
        /// The goal's id.
        goal: u64,
        /// Its stages on core's engine.
        run: Box<GoalRun>,
        /// A measuring run's tap (a calibration's): its measurements are
        /// answered by the goals thread ([`Command::Answer`]), not at once.
        tap: Option<Box<Tap>>,
    },
    /// A measuring run's answer: the stage the engine waits on (a pose, a
    /// swing) is measured; where `copy`, first a copy of the controller at rest
    /// goes back on the tap (the swing that follows is replayed from it).
    Answer {
        /// The measuring run.
        goal: u64,
        /// Copy the controller before the engine goes on.
        copy: bool,
    },
    /// A measuring run's controller change (a calibration's: the free
    /// swing's gains, the run's own back, the swings' rod in the model),
    /// built off the control thread. Taken at rest: held until the
    /// reference is at rest, before the next tick; dropped where another
    /// goal runs or in fault.
    Retune {
        /// The measuring run (or the one just ended, to restore).
        goal: u64,
        /// The change.
        to: Retune,
    },
    /// A new model (a calibration applied): the loop takes over `next`
    /// (the new model's controller, built off the control thread) at rest.
    Remodel {
        /// The model.
        config: Box<Config>,
        /// Its controller block.
        next: Box<Pilot>,
        /// The cell's payload masses under the new model, kg (the built-in
        /// cell's follow `m2`).
        masses: Vec<f64>,
        /// Ok with the pilot it replaced (dropped by the caller), or why not.
        reply: oneshot::Sender<Result<Box<Pilot>, RemodelError>>,
    },
    /// Come to rest: the goal running ends `canceled` (from the goals
    /// thread: a cancel or a stop).
    Halt,
    /// Apply validated gains with their design (made off the control thread).
    SetGains {
        /// The new gains.
        gains: Box<Gains>,
        /// Their design.
        design: Box<Design>,
        /// Ok once applied, or why the controller refused them.
        reply: oneshot::Sender<Result<(), GainsError>>,
    },
    /// Leave fault with a fresh controller (built off the control thread).
    Recover {
        /// The controller to restart with.
        fresh: Box<Controller>,
        /// Ok with the controller it replaced (dropped by the caller), or why not.
        reply: oneshot::Sender<Result<Box<Controller>, CommandError>>,
    },
    /// A test's trigger (only with `serve --debug-hooks`; ignored
    /// otherwise): the loop's panic, a stall, a non-finite command.
    Debug(DebugHook),
    /// Inject a sensor fault into the plant (simulated only), starting now.
    InjectFault {
        /// The fault; `start_s` is its delay from now.
        fault: cabletwin_core::faults::SensorFault,
        /// Its start in the plant's simulated time, or why not.
        reply: oneshot::Sender<Result<f64, cabletwin_core::faults::FaultError>>,
    },
    /// The simulated plant's true values change (`PATCH /api/sim/plant`):
    /// the model whose `[plant]` table is the new truth (validated).
    SetPlant {
        /// The model with the new table.
        model: Box<cabletwin_core::config::ValidConfig>,
        /// Ok with the plant's former model (dropped by the caller), or
        /// the same one back: the plant is hardware.
        reply: oneshot::Sender<
            Result<
                Box<cabletwin_core::config::ValidConfig>,
                Box<cabletwin_core::config::ValidConfig>,
            >,
        >,
    },
}

/// A failure the loop makes on purpose, for the tests of its supervision
/// (`serve --debug-hooks`, `POST /api/debug/loop`); a server started
/// without the flag has no route to it and the loop ignores it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DebugHook {
    /// Panic on the control thread.
    Panic,
    /// Sleep on the control thread this long (a stall).
    Stall(Duration),
    /// The next command's forces NaN.
    NanCommand,
    /// The next reading's first cable length NaN, as the estimator gets it
    /// (over the link a frame with a NaN is refused whole at decoding).
    NanReading,
}

/// A grip or release the control loop did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionDone {
    /// Which.
    pub action: crate::model::Action,
    /// The payload's index in the cell.
    pub payload: usize,
    /// Where the reflector was (the payload's position at a release), m.
    pub position: [f64; 3],
    /// The leg's target (reflector), m.
    pub target: [f64; 3],
    /// The estimated pendulum swing `√(θ² + φ²)` when the gripper closed
    /// or opened, rad.
    pub swing_rad: f64,
}

/// What the loop tells the goals thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEvent {
    /// The goal running entered a stage or a phase.
    Progress(Progress),
    /// It gripped or released.
    Acted {
        /// The goal.
        goal: u64,
        /// What the gripper did.
        done: ActionDone,
    },
    /// It ended.
    GoalDone(GoalDone),
    /// The loop entered fault: the goal running (if any) is dropped and
    /// the robot holds; goals are refused until a recovery.
    Fault {
        /// Simulated time, s.
        time: f64,
        /// Why.
        reason: FaultReason,
    },
    /// A stop came by its own path ([`StopLatch`]): the loop halted (the
    /// goal running, if any, ends `canceled` at rest, in a
    /// [`LoopEvent::GoalDone`] after this); sent before anything the halt
    /// brings, so the goals thread drops its queue before it could start
    /// the next goal.
    Stopped {
        /// Simulated time, s.
        time: f64,
    },
    /// The loop left fault with a fresh controller (it holds where its
    /// first estimate puts the reflector).
    Recovered {
        /// Simulated time, s.
        time: f64,
    },
}

/// Timing figures of the loop, shared with the API (`GET /api/timing`).
#[derive(Debug, Clone)]
pub struct TimingStats {
    /// Wake-up lateness histogram, µs (merged from the loop about once a second).
    pub jitter_us: Histogram<u64>,
    /// The loop's own work per wall period, µs (merged likewise).
    pub tick_us: Histogram<u64>,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Wall-clock periods run.
    pub wall_ticks: u64,
    /// Control ticks run (simulated periods).
    pub control_ticks: u64,
    /// Telemetry samples dropped because the collector was behind.
    pub telemetry_dropped: u64,
    /// The UDP link's counters (hardware plant only).
    pub link: Option<crate::plant::udp::LinkStats>,
}

/// A stop's own way to the loop: any thread asks ([`StopLatch::ask`]:
/// one atomic add, never waits on a lock or a channel), the loop acts at
/// its next period, whatever the goals thread or the journal are doing, and
/// says so ([`StopLatch::acted`]); the goals thread reads it too and drops
/// its queue ([`StopLatch::asked`]). A quick stop ([`StopLatch::ask_quick`])
/// takes the same way and asks more of the loop: the drives' quick stop.
#[derive(Debug, Default)]
pub struct StopLatch {
    asked: AtomicU64,
    acted: AtomicU64,
    /// Quick stops asked (each also counted in `asked`).
    quick: AtomicU64,
}

impl StopLatch {
    /// Asks the loop to come to rest (the goal running ends `canceled`);
    /// the stop's number, which [`StopLatch::acted`] reaches once the loop
    /// has acted on it.
    pub fn ask(&self) -> u64 {
        self.asked.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// Asks for a quick stop: every goal canceled as by [`StopLatch::ask`],
    /// and the loop sends the plant no more forces, so its drives bring the
    /// winches to rest along their ramp and hold the cable lengths (the
    /// plant's safe reaction); the loop is in `fault` ("quick stop") until a
    /// recover takes over from where the cell stands. The stop's number, as
    /// [`StopLatch::ask`]'s.
    pub fn ask_quick(&self) -> u64 {
        self.quick.fetch_add(1, Ordering::AcqRel);
        self.ask()
    }

    /// Stops asked so far.
    pub fn asked(&self) -> u64 {
        self.asked.load(Ordering::Acquire)
    }

    /// Quick stops asked so far.
    pub fn quick_asked(&self) -> u64 {
        self.quick.load(Ordering::Acquire)
    }

    /// Stops the loop has acted on (its reference coming to rest, the goal
    /// running canceled, the snapshot published).
    pub fn acted(&self) -> u64 {
        self.acted.load(Ordering::Acquire)
    }
}

/// What the loop shares with the rest of the server.
pub struct LoopShared {
    /// Set to stop the loop.
    pub stop: AtomicBool,
    /// Stops asked and acted on (the stop's path, around every channel).
    pub stops: StopLatch,
    /// Timing figures.
    pub timing: Mutex<TimingStats>,
    /// Deadline misses, updated every period.
    pub deadline_misses: AtomicU64,
    /// The control thread's heartbeat (its supervision).
    pub heartbeat: Heartbeat,
    /// The CPU time the host took since the start (read off this thread).
    pub steal: crate::runtime::steal::StealWatch,
}

impl crate::runtime::steal::Watched for LoopShared {
    fn steal(&self) -> &crate::runtime::steal::StealWatch {
        &self.steal
    }
    fn deadline_misses(&self) -> u64 {
        self.deadline_misses.load(Ordering::Relaxed)
    }
    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

impl LoopShared {
    /// Fresh counters.
    pub fn new() -> Self {
        Self {
            stop: AtomicBool::new(false),
            stops: StopLatch::default(),
            timing: Mutex::new(TimingStats {
                jitter_us: jitter_histogram(),
                tick_us: jitter_histogram(),
                deadline_misses: 0,
                wall_ticks: 0,
                control_ticks: 0,
                telemetry_dropped: 0,
                link: None,
            }),
            deadline_misses: AtomicU64::new(0),
            heartbeat: Heartbeat::default(),
            steal: Default::default(),
        }
    }
}

impl Default for LoopShared {
    fn default() -> Self {
        Self::new()
    }
}

/// Outputs of the loop.
pub struct LoopOutputs {
    /// Latest state (HTTP and WebSocket read it; the loop never waits).
    pub state: Arc<Latest<Snapshot>>,
    /// Telemetry samples to the collector.
    pub samples: Sender<Snapshot>,
    /// Goals' progress and ends, faults and recoveries to the goals thread.
    pub events: Sender<LoopEvent>,
}

/// Options of the loop.
pub struct LoopOptions {
    /// Simulated periods per wall period (sim plant only).
    pub speed: f64,
    /// Send a telemetry sample every this many control ticks.
    pub telemetry_every: u64,
    /// Spin before deadlines (low jitter; costs CPU).
    pub spin: bool,
    /// Act on [`Command::Debug`] (`serve --debug-hooks`, tests only).
    pub debug_hooks: bool,
}

/// The loop's state.
pub struct ControlLoop {
    cfg: Config,
    plant: Box<dyn Plant>,
    pilot: Pilot,
    commands: Receiver<Command>,
    out: LoopOutputs,
    shared: Arc<LoopShared>,
    opts: LoopOptions,
    /// The goal being carried out.
    goal: Option<goal::Running>,
    /// A measuring run's controller change waiting for rest.
    retune: Option<(u64, Retune)>,
    /// The cell's payload names (the state's `payload`).
    payload_names: Vec<crate::runtime::snapshot::PayloadName>,
    /// Their masses, kg.
    payload_masses: Vec<f64>,
    fault: Option<FaultReason>,
    forces: [f64; 3],
    lengths: [f64; 3],
    saturated: bool,
    hold: [f64; 3],
    last_measurement: Option<crate::model::Measurement>,
    ticks: u64,
    telemetry_dropped: u64,
    event_dropped: u64,
    /// The payload the gripper holds.
    held: Option<usize>,
    /// Stops and quick stops acted on ([`StopLatch`]).
    stops_acted: u64,
    quick_acted: u64,
    /// Deadline misses counted when the last period began, and how many
    /// periods in a row have missed.
    misses_seen: u64,
    misses_in_a_row: u64,
    /// A debug hook's NaN for the next command.
    nan_next: bool,
    /// A debug hook's NaN for the next reading.
    nan_reading: bool,
    /// The plant's clock as the estimator has followed it, where the
    /// plant keeps one ([`Plant::readings_time`]): a jump of more than a
    /// period is told to the estimator ([`Pilot::periods_lost`]).
    readings_clock: ReadingsClock,
    /// When the last tick ended (its command sent, or none in fault).
    last_tick: Option<std::time::Instant>,
    /// Two ticks further apart than this are a stall.
    stall_limit: Duration,
    /// The snapshot published last: what a non-finite number shows instead
    /// ([`Snapshot::finite_or`]).
    shown: Snapshot,
}

impl ControlLoop {
    /// A loop over `plant` with `pilot` (the controller of `cfg`).
    pub fn new(
        cfg: Config,
        pilot: Pilot,
        plant: Box<dyn Plant>,
        commands: Receiver<Command>,
        out: LoopOutputs,
        shared: Arc<LoopShared>,
        opts: LoopOptions,
    ) -> Self {
        let hold = pilot.hold_forces();
        let e0 = pilot.estimate();
        let shown = Snapshot::initial(e0.connection_point.into(), e0.reflector.into());
        let cell = cfg.effective_payloads();
        let payload_names = cell
            .iter()
            .map(|p| crate::runtime::snapshot::PayloadName::new(&p.name))
            .collect();
        let payload_masses = cell.iter().map(|p| p.mass).collect();
        let (cfg_stall_periods, cfg_rate_hz) = (cfg.deadline_misses_in_a_row, cfg.control_rate_hz);
        Self {
            cfg,
            plant,
            pilot,
            commands,
            out,
            shared,
            opts,
            goal: None,
            retune: None,
            payload_names,
            payload_masses,
            fault: None,
            forces: hold,
            lengths: [0.0; 3],
            saturated: false,
            hold,
            last_measurement: None,
            readings_clock: ReadingsClock::default(),
            ticks: 0,
            telemetry_dropped: 0,
            event_dropped: 0,
            held: None,
            stops_acted: 0,
            quick_acted: 0,
            misses_seen: 0,
            misses_in_a_row: 0,
            nan_next: false,
            nan_reading: false,
            last_tick: None,
            stall_limit: Duration::from_secs_f64(f64::from(cfg_stall_periods) / cfg_rate_hz),
            shown,
        }
    }

    /// Runs on the current thread until `shared.stop` is set.
    pub fn run(mut self) {
        let period = Duration::from_secs_f64(1.0 / self.cfg.control_rate_hz);
        let mut ticker = Ticker::new(period, self.opts.spin);
        let sim = self.plant.kind() == crate::plant::PlantKind::Sim;
        let mut due = 0.0f64;
        let mut wall_ticks = 0u64;
        let mut local = jitter_histogram();
        let mut work = jitter_histogram();
        let mut merged_misses = 0u64;
        let mut logged = (std::time::Instant::now(), 0u64);
        // The misses when the plant was last asked about the phase.
        let mut phase_asked = 0u64;
        // A stall: as many periods without one as misses in a row allowed.
        self.shared
            .heartbeat
            .stall_after(period * self.cfg.deadline_misses_in_a_row);
        self.shared.heartbeat.beat();
        self.publish(0);
        while !self.shared.stop.load(Ordering::Relaxed) {
            let late = ticker.wait();
            self.shared.heartbeat.beat();
            let started = std::time::Instant::now();
            wall_ticks += 1;
            let n = if sim {
                due += self.opts.speed;
                let n = due.floor();
                due -= n;
                n as u64
            } else {
                1
            };
            self.supervise(ticker.misses, late, period);
            self.period(n, ticker.misses);
            work.saturating_record((started.elapsed().as_micros() as u64).clamp(1, JITTER_MAX_US));
            ticker.finish();
            // About once a second: should the phase move against the
            // plant's (a link whose frames arrive as the loop reads them)?
            if wall_ticks.is_multiple_of(1000) {
                let on_time = ticker.misses == phase_asked;
                if let Some(share) = self.plant.phase_shift(on_time) {
                    ticker.shift(period.mul_f64(share));
                }
                phase_asked = ticker.misses;
            }
            // Missed cycles, at most one log line a second (ros2_control's habit).
            if ticker.misses > logged.1 && logged.0.elapsed() >= Duration::from_secs(1) {
                tracing::warn!(
                    "control loop: {} deadline misses in the last {:.1} s ({} since start)",
                    ticker.misses - logged.1,
                    logged.0.elapsed().as_secs_f64(),
                    ticker.misses
                );
                logged = (std::time::Instant::now(), ticker.misses);
            }
            self.shared
                .deadline_misses
                .store(ticker.misses, Ordering::Relaxed);
            // About once a second, hand the jitter figures over (try_lock only).
            if wall_ticks.is_multiple_of(1000) || merged_misses != ticker.misses {
                if let Some(mut t) = self.shared.timing.try_locked() {
                    let _ = local.add(&ticker.jitter);
                    ticker.jitter.reset();
                    let _ = t.jitter_us.add(&local);
                    local.reset();
                    let _ = t.tick_us.add(&work);
                    work.reset();
                    t.deadline_misses = ticker.misses;
                    t.wall_ticks = wall_ticks;
                    t.control_ticks = self.ticks;
                    t.telemetry_dropped = self.telemetry_dropped;
                    t.link = self.plant.link_stats();
                    merged_misses = ticker.misses;
                }
            }
        }
        self.plant.finalize();
    }

    /// One wall period's work, without the wait: the commands that came in,
    /// `n` control ticks (plant exchange, estimator, controller, goal
    /// bookkeeping), the published snapshot. In steady state it allocates
    /// nothing (test `alloc` in `server/tests`).
    pub fn period(&mut self, n: u64, misses: u64) {
        self.drain_commands();
        // A stop asked since the last period, after the commands (a goal
        // sent before the stop is canceled by it).
        // The quick stop's count is read first: one asked after it is
        // counted in `stops` too, and acted on in full at the next period.
        let quick = self.shared.stops.quick_asked();
        let stops = self.shared.stops.asked();
        if stops > self.stops_acted {
            self.send(LoopEvent::Stopped {
                time: self.pilot.time(),
            });
            self.halt();
        }
        if quick > self.quick_acted {
            self.quick_acted = quick;
            if self.fault.is_none() {
                self.enter_fault(FaultReason::QuickStop);
            }
        }
        for _ in 0..n {
            self.retune_at_rest();
            self.tick();
        }
        self.publish(misses);
        if stops > self.stops_acted {
            self.stops_acted = stops;
            self.shared.stops.acted.store(stops, Ordering::Release);
        }
    }

    /// More deadline misses in a row than allowed is a fault: periods
    /// that missed back to back, or a wake-up so late it skipped as many
    /// (a stall, the thread or the process held up).
    fn supervise(&mut self, misses: u64, late: Duration, period: Duration) {
        let new = misses.saturating_sub(self.misses_seen);
        self.misses_seen = misses;
        self.misses_in_a_row = if new > 0 {
            self.misses_in_a_row + new
        } else {
            0
        };
        let limit = self.cfg.deadline_misses_in_a_row;
        if self.misses_in_a_row > u64::from(limit) && self.fault.is_none() {
            self.enter_fault(if late > period * limit {
                FaultReason::Stalled {
                    ms: late.as_millis().min(u128::from(u32::MAX)) as u32,
                }
            } else {
                FaultReason::DeadlineMisses { limit }
            });
        }
    }

    fn send(&mut self, ev: LoopEvent) {
        if self.out.events.try_send(ev).is_err() {
            self.event_dropped += 1;
        }
    }

    fn drain_commands(&mut self) {
        while let Ok(cmd) = self.commands.try_recv() {
            self.handle(cmd);
        }
    }

    fn handle(&mut self, cmd: Command) {
        match cmd {
            Command::Run { goal, run, tap } => self.run_goal(goal, run, tap),
            Command::Answer { goal, copy } => self.answer(goal, copy),
            Command::Retune { goal, to } => self.retune = Some((goal, to)),
            Command::Remodel {
                config,
                next,
                mut masses,
                reply,
            } => {
                let r = if self.fault.is_some() {
                    Err(RemodelError::Fault)
                } else if self.goal.is_some() || !self.pilot.motion_done() {
                    Err(RemodelError::Moving)
                } else {
                    self.cfg = *config;
                    std::mem::swap(&mut self.payload_masses, &mut masses);
                    let old = self.pilot.adopt(*next);
                    // The new pilot starts bare: it carries what the gripper
                    // still holds.
                    if let Some(kg) = self.held.and_then(|i| self.payload_masses.get(i)) {
                        self.pilot.carry(*kg);
                    }
                    Ok(Box::new(old))
                };
                let _ = reply.send(r);
            }
            Command::Halt => self.halt(),
            Command::SetGains {
                gains,
                design,
                reply,
            } => {
                let _ = reply.send(self.pilot.set_gains(*gains, *design));
            }
            Command::Recover { fresh, reply } => {
                let r = if self.fault.is_none() {
                    Ok(fresh)
                } else if self.plant.reset_fault() {
                    self.fault = None;
                    let old = self.pilot.restart(*fresh);
                    // The fresh controller starts bare: it carries what the
                    // gripper still holds.
                    if let Some(kg) = self.held.and_then(|i| self.payload_masses.get(i)) {
                        self.pilot.carry(*kg);
                    }
                    self.send(LoopEvent::Recovered {
                        time: self.pilot.time(),
                    });
                    Ok(Box::new(old))
                } else {
                    Err(CommandError::PlantSilent)
                };
                let _ = reply.send(r);
            }
            Command::Debug(hook) if self.opts.debug_hooks => {
                tracing::warn!("debug hook: {hook:?}");
                match hook {
                    DebugHook::Panic => panic!("debug hook: the control loop's panic"),
                    DebugHook::Stall(d) => std::thread::sleep(d),
                    DebugHook::NanCommand => self.nan_next = true,
                    DebugHook::NanReading => self.nan_reading = true,
                }
            }
            Command::Debug(hook) => {
                tracing::warn!(
                    "debug hook {hook:?} ignored: the server runs without --debug-hooks"
                );
            }
            Command::InjectFault { fault, reply } => {
                let _ = reply.send(self.plant.inject_fault(fault));
            }
            Command::SetPlant { model, reply } => {
                let _ = reply.send(self.plant.set_plant(model));
            }
        }
    }

    fn enter_fault(&mut self, reason: FaultReason) {
        if self.fault.is_some() {
            return;
        }
        self.fault = Some(reason);
        self.hold = self.pilot.hold_forces();
        self.goal = None;
        // No request outlives its goal: after a recover the frames would
        // carry it again.
        self.plant.gripper_withdraw();
        self.send(LoopEvent::Fault {
            time: self.pilot.time(),
            reason,
        });
        tracing::error!("fault: {reason}");
        self.pilot.hold();
    }

    /// Plant periods the readings just read come after the last tick's
    /// beyond one, by the plant's own clock (0 where it keeps none): the
    /// loop was held up (a late wake-up, a host that took its CPU) while
    /// the plant ran on, and the newest frame is several periods on. At
    /// most the misses in a row allowed, beyond which the loop is in fault.
    /// Periods it ran without a frame it predicted over already
    /// ([`ReadingsClock`]).
    fn readings_lost(&mut self) -> u32 {
        let Some(t) = self.plant.readings_time() else {
            return 0;
        };
        self.readings_clock
            .lost(t, self.cfg.dt(), self.cfg.deadline_misses_in_a_row)
    }

    fn tick(&mut self) {
        // The command the drives held up to this period.
        let held = self.forces;
        let mut read = self.plant.read();
        // The hook waits for a period with a cable reading that is there: a
        // period without one (a frame lost or late on the link comes as a
        // measurement with nothing valid) would otherwise use it up unseen.
        if let (true, Ok(m)) = (self.nan_reading, read.as_mut()) {
            if let Some(i) = m.valid.cables.iter().position(|&there| there) {
                m.cable_lengths[i] = f64::NAN;
                self.nan_reading = false;
            }
        }
        let fresh = read.as_ref().ok().copied();
        match read {
            Ok(m) => {
                self.lengths = m.cable_lengths.into();
                self.last_measurement = Some(m);
                if let (None, Some(missed)) = (self.fault, self.plant.missed_command()) {
                    self.pilot.make_up(missed);
                }
                let lost = self.readings_lost();
                if self.fault.is_none() {
                    if lost > 0 {
                        self.pilot.periods_lost(lost);
                    }
                    match self.pilot.tick(&m) {
                        Ok(Some(mut out)) => {
                            if std::mem::take(&mut self.nan_next) {
                                out.forces[0] = f64::NAN;
                            }
                            let e = self.pilot.estimate();
                            if !(e.connection_point.iter().all(|x| x.is_finite())
                                && e.reflector.iter().all(|x| x.is_finite()))
                            {
                                self.enter_fault(FaultReason::NonFinite { what: "estimate" });
                            } else if !out.forces.iter().all(|f| f.is_finite()) {
                                self.enter_fault(FaultReason::NonFinite { what: "command" });
                            } else {
                                self.forces = out.forces.into();
                                self.saturated = out.saturated;
                            }
                        }
                        // Just restarted: hold this period.
                        Ok(None) => {
                            self.hold = self.pilot.hold_forces();
                            self.forces = self.hold;
                            self.saturated = false;
                        }
                        Err(crate::model::ControlError::Measurement(
                            EstimatorError::TooFewSensors { what, .. },
                        )) => self.enter_fault(FaultReason::Sensors { what }),
                        Err(e) => {
                            // Once, as the loop enters the fault: why, and where
                            // the estimate stood, for the log.
                            let was = self.pilot.estimate();
                            tracing::error!(
                                "the estimator refused the measurement: {e} (the estimate \
                                 before it: connection point {:?}, velocity {:?}, reflector \
                                 {:?}, velocity {:?}; the readings: cables {:?}, trackers \
                                 {:?}, valid {:?}; {lost} plant periods lost before it)",
                                was.connection_point.as_slice(),
                                was.connection_point_velocity.as_slice(),
                                was.reflector.as_slice(),
                                was.reflector_velocity.as_slice(),
                                m.cable_lengths.as_slice(),
                                m.tracker_paths,
                                m.valid,
                            );
                            self.enter_fault(FaultReason::BadData {
                                field: "measurement (refused by the estimator)",
                            })
                        }
                    }
                } else {
                    self.pilot.idle();
                }
            }
            Err(PlantError::NotReady) => {
                self.pilot.idle();
            }
            Err(PlantError::Silent { .. }) => {
                self.pilot.idle();
                self.enter_fault(FaultReason::Watchdog {
                    periods: self.cfg.watchdog_periods,
                });
            }
            Err(PlantError::BadData { field }) => {
                self.pilot.idle();
                self.enter_fault(FaultReason::BadData { field });
            }
            Err(PlantError::Crashed(c)) => {
                self.pilot.idle();
                self.enter_fault(FaultReason::Crashed(c));
            }
        }
        if self.fault.is_some() || self.last_measurement.is_none() {
            self.forces = self.hold;
            self.saturated = false;
        }
        if self.fault.is_none() && !self.forces.iter().all(|f| f.is_finite()) {
            self.enter_fault(FaultReason::NonFinite { what: "command" });
        }
        // Held up since the last tick (the process frozen anywhere in the
        // loop, its wake-up on time or not): the plant has been braking
        // since its command timeout, and these forces are of a controller
        // that has not seen the cell meanwhile; the plant gets none of them.
        if let (None, Some(t0)) = (self.fault, self.last_tick) {
            let held = t0.elapsed();
            if held > self.stall_limit {
                self.enter_fault(FaultReason::Stalled {
                    ms: held.as_millis().min(u128::from(u32::MAX)) as u32,
                });
            }
        }
        if self.fault.is_some() || !self.forces.iter().all(|f| f.is_finite()) {
            // In fault no command: whatever the server could send is not
            // to be trusted (it cannot see the cell, or is not on time); the
            // plant's safe reaction brings the winches to rest and holds
            // the cable lengths (plant::safe).
            self.plant.release();
        } else {
            self.plant.write(self.forces);
        }
        self.last_tick = Some(std::time::Instant::now());
        self.ticks += 1;
        self.goal_progress();
        if let Some(m) = fresh.filter(|_| self.fault.is_none()) {
            self.tap(m, held);
        }
        if self.opts.telemetry_every > 0 && self.ticks.is_multiple_of(self.opts.telemetry_every) {
            let s = self.snapshot(self.shared.deadline_misses.load(Ordering::Relaxed));
            if self.out.samples.try_send(s).is_err() {
                self.telemetry_dropped += 1;
            }
        }
    }

    /// The state now, with the last finite number wherever one is not
    /// ([`Snapshot::finite_or`]).
    fn snapshot(&mut self, misses: u64) -> Snapshot {
        let s = self.observed(misses).finite_or(&self.shown);
        self.shown = s;
        s
    }

    fn observed(&self, misses: u64) -> Snapshot {
        let e = self.pilot.estimate();
        let r = self.pilot.reference();
        let truth = self.plant.truth();
        let mode = if self.fault.is_some() {
            Mode::Fault
        } else if self.goal.is_some() || !self.pilot.motion_done() {
            Mode::Moving
        } else {
            Mode::Holding
        };
        Snapshot {
            time: self.pilot.time(),
            mode,
            fault_reason: self.fault,
            active_goal: self
                .goal
                .as_ref()
                .filter(|g| !g.measuring())
                .map(|g| g.id()),
            connection_point: e.connection_point.into(),
            connection_point_velocity: e.connection_point_velocity.into(),
            reflector: e.reflector.into(),
            reflector_true: truth.map(|t| t.reflector.into()),
            connection_point_true: truth.map(|t| t.connection_point.into()),
            reference: r.into(),
            tracking_error: (r - e.reflector).into(),
            pendulum: Pendulum {
                theta: e.theta,
                phi: e.phi,
                theta_dot: e.theta_dot,
                phi_dot: e.phi_dot,
            },
            cable_forces: self.forces,
            cable_lengths: self.lengths,
            saturated: self.saturated,
            deadline_misses: misses,
            payload: self.held.and_then(|i| self.payload_names.get(i).copied()),
            sensors: self.pilot.sensor_health(),
            model_residual: self.pilot.model_residual(),
            link: self.plant.link_stats(),
            estimated_mass: self
                .pilot
                .mass_estimate()
                .map(|(end_effector_kg, reflector_kg)| EstimatedMass {
                    end_effector_kg,
                    reflector_kg,
                }),
        }
    }

    fn publish(&mut self, misses: u64) {
        let s = self.snapshot(misses);
        self.out.state.publish(s);
    }
}
