//! [`Twin`]: the running digital twin without its HTTP front: the control
//! thread, the goals thread, the collector thread and the Rerun logger, and
//! the [`AppState`]
//! the API serves. `main` starts one, serves it with [`crate::run`], then
//! calls [`Twin::shutdown`], which stops the loop and finishes the recording.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use tokio::sync::watch;

use crate::runtime::latest::Latest;

use crate::api::{Access, AppState, Inner};
use crate::goals::GoalBook;
use crate::journal::{Journal, Restart};
use crate::model::Config;
use crate::ops::services::{GainsInUse, GoalsHandle, LoopHandle, ModelHandle, Services};
use crate::ops::Token;
use crate::pilot::Pilot;
use crate::plant::udp::UdpPlant;
use crate::plant::{Plant, PlantKind, SimPlantAdapter};
use crate::runtime::control_loop::{ControlLoop, LoopEvent, LoopOptions, LoopOutputs, LoopShared};
use crate::runtime::realtime::RtRefused;
use crate::runtime::rerun_log::{RerunLogger, RerunSinks};
use crate::runtime::snapshot::{FaultReason, Mode, Snapshot};
use crate::runtime::telemetry::{spawn_collector, Ring, TELEMETRY_HZ, TELEMETRY_SPAN_S};
use cabletwin_core::config::ValidConfig;

/// Which plant to drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantChoice {
    /// In-process simulation.
    Sim,
    /// Hardware or `cabletwin emulate` at this address.
    Udp(SocketAddr),
}

/// Everything `cabletwin serve` is started with, besides the listen address.
#[derive(Debug, Clone)]
pub struct TwinOptions {
    /// The configuration, validated.
    pub config: ValidConfig,
    /// The plant.
    pub plant: PlantChoice,
    /// Simulated seconds per wall second (sim only).
    pub speed: f64,
    /// Required bearer token (the operator's).
    pub token: Option<Token>,
    /// The viewer's token: reads and streams, changes nothing.
    pub viewer_token: Option<Token>,
    /// Where the journal is kept.
    pub journal: JournalAt,
    /// Origin and host checks, WebSocket limits.
    pub access: Access,
    /// Rerun sinks.
    pub rerun: RerunSinks,
    /// Spin before deadlines (low jitter) and ask for real-time mode
    /// ([`crate::runtime::realtime`]). Off saves a core in tests.
    pub spin: bool,
    /// Refuse to start when the OS refuses a step of real-time mode.
    pub rt_strict: bool,
    /// The web UI's folder (`--web-dir`); none: the source tree's, if there.
    pub web_dir: Option<std::path::PathBuf>,
    /// The plant link's pre-shared key (`--plant-key`); none: the
    /// well-known key, for a plant on loopback only
    /// ([`crate::plant::link`]).
    pub plant_key: Option<crate::plant::auth::Key>,
    /// The tests' triggers of the loop's failures (`serve --debug-hooks`,
    /// hidden: `POST /api/debug/loop`); never on a production server.
    pub debug_hooks: bool,
}

impl TwinOptions {
    /// `config` on the simulated plant in real time, with the journal in
    /// memory, no token, no Rerun sink, no real-time mode and the web UI
    /// built in: what a test or a benchmark starts from, changing the
    /// fields it needs.
    pub fn simulated(config: ValidConfig) -> Self {
        Self {
            config,
            plant: PlantChoice::Sim,
            speed: 1.0,
            token: None,
            viewer_token: None,
            journal: JournalAt::Memory,
            access: Default::default(),
            rerun: RerunSinks::default(),
            spin: false,
            rt_strict: false,
            web_dir: None,
            plant_key: None,
            debug_hooks: false,
        }
    }
}

/// Why the twin did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// `--speed` is not a positive finite number, or given with a UDP plant.
    #[error("--speed {0}: {1}")]
    Speed(f64, &'static str),
    /// The UDP socket could not be opened.
    #[error("--plant udp://{0}: {1}")]
    Udp(SocketAddr, std::io::Error),
    /// A plant off loopback without `--plant-key`.
    #[error(
        "--plant udp://{0}: not a loopback address, and no --plant-key: anyone on the \
         network could command the cell. Make a key with `cabletwin keygen FILE`, give \
         it to the plant and pass --plant-key FILE"
    )]
    PlantKeyMissing(SocketAddr),
    /// A Rerun sink could not be opened.
    #[error(transparent)]
    Rerun(#[from] crate::runtime::rerun_log::RerunError),
    /// The config names a CPU that does not exist.
    #[error(transparent)]
    Cpu(#[from] crate::runtime::realtime::NoSuchCpu),
    /// `--rt-strict` with `--no-spin`: real-time mode asked for and turned off.
    #[error("--rt-strict asks for real-time mode, which --no-spin turns off")]
    StrictWithoutSpin,
    /// `--rt-strict`, and the OS refused these steps of real-time mode.
    #[error("--rt-strict: the OS refused real-time mode: {}", list(.0))]
    Realtime(Vec<RtRefused>),
    /// `--web-dir` names a folder without the web UI.
    #[error(transparent)]
    WebDir(#[from] crate::api::NoWebUi),
    /// The journal cannot be opened (the message names the file and what to do).
    #[error(transparent)]
    Journal(#[from] crate::journal::JournalError),
    /// A viewer token without an operator token.
    #[error(
        "--viewer-token needs --token: without an operator token everyone may change everything"
    )]
    ViewerWithoutOperator,
    /// The controller of the config cannot be built.
    #[error("controller: {0}")]
    Controller(#[from] crate::pilot::PilotError),
    /// The config's start gains do not hold the loop stable with a payload
    /// of the cell.
    #[error("controller: {0}")]
    Unstable(#[from] crate::model::GainsError),
    /// A thread could not be spawned.
    #[error("cannot start a thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// Where the journal is kept (`--journal FILE` or `--journal none`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JournalAt {
    /// In this file (created where none is).
    File(std::path::PathBuf),
    /// In memory: nothing survives the process.
    Memory,
}

impl Default for JournalAt {
    /// [`crate::journal::DEFAULT_FILE`] in the working folder.
    fn default() -> Self {
        Self::File(crate::journal::DEFAULT_FILE.into())
    }
}

/// The running twin.
pub struct Twin {
    app: AppState,
    journal: Journal,
    control: Option<JoinHandle<()>>,
    collector: Option<JoinHandle<()>>,
    goals: Option<JoinHandle<()>>,
    rerun: Option<RerunLogger>,
    steal_watch: Option<JoinHandle<()>>,
    shared: Arc<LoopShared>,
}

impl Twin {
    /// Starts the twin, in steps (each its own function below, each
    /// testable alone): the options checked, the journal opened, the plant
    /// connected, real-time mode's first step and Rerun, the controller,
    /// the threads, and the API's state over them. A step that fails starts
    /// nothing after it (and stops what it started).
    pub fn start(opts: TwinOptions) -> Result<Self, StartError> {
        let checked = check_options(&opts)?;
        let (journal, restart) = open_journal(&opts.journal)?;
        let (plant, kind) = connect_plant(&opts)?;
        let mut refused = lock_memory(&opts)?;
        let rerun = start_rerun(&opts.rerun, &checked.config)?;
        let (pilot, in_use) = controller(&checked.config)?;
        let threads = spawn_threads(&opts, &checked, &journal, &restart, plant, pilot, &rerun)?;
        refused.extend(threads.refused.iter().cloned());
        if let Err(e) = real_time_taken(&opts, checked.cpu, &refused) {
            let _ = threads.control.join();
            return Err(e);
        }
        if opts.spin && !refused.iter().any(|r| r.step.starts_with("pin")) {
            threads.shared.steal.pinned(checked.cpu);
        }
        let steal_watch = crate::runtime::steal::spawn_watcher(threads.shared.clone());
        let services = Arc::new(Services {
            model: ModelHandle {
                config: std::sync::RwLock::new(Arc::new(checked.config.clone())),
                plant: kind,
                gains: Mutex::new(in_use),
                gains_lock: tokio::sync::Mutex::new(()),
            },
            control: threads.control_handle,
            goals: threads.goals_handle,
            calibrations: threads.calibrations,
            online: threads.online.clone(),
            journal: journal.clone(),
            rerun: rerun.as_ref().map(|r| r.tx.clone()),
            limits: crate::ops::limits::Limiter::new(opts.access.rate_limits),
            refusals: Default::default(),
        });
        let app = api_state(
            opts,
            checked.web_dir,
            services,
            threads.ring,
            rerun.as_ref(),
        );
        Ok(Self {
            app,
            journal,
            control: Some(threads.control),
            collector: Some(threads.collector),
            goals: Some(threads.goals),
            rerun,
            steal_watch,
            shared: threads.shared,
        })
    }

    /// The state the API serves.
    pub fn app(&self) -> AppState {
        self.app.clone()
    }

    /// Stops the control loop, drains the collector, ends the goals thread
    /// and finishes the Rerun
    /// recording (the `.rrd` file is complete when this returns).
    pub fn shutdown(mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.control.take() {
            let _ = h.join();
        }
        if let Some(h) = self.steal_watch.take() {
            let _ = h.join();
        }
        if let Some(h) = self.collector.take() {
            let _ = h.join();
        }
        // Ends once the loop (and with it the event channel) is gone.
        if let Some(h) = self.goals.take() {
            let _ = h.join();
        }
        // Everything recorded is written before the process ends, the
        // refusals counted so far with it.
        self.app.services().refusals.flush(&self.journal);
        self.journal.close();
        if let Some(r) = self.rerun.take() {
            r.finish();
        }
    }
}

/// What step 1 found: the config, the control thread's CPU, the web UI's
/// folder.
pub struct Checked {
    /// The model.
    pub config: Config,
    /// The CPU the control thread is pinned to in real-time mode.
    pub cpu: usize,
    /// The web UI's folder, if one was given.
    pub web_dir: Option<std::path::PathBuf>,
}

/// Step 1: the options that need no resource, checked (a wrong one starts
/// nothing).
pub fn check_options(opts: &TwinOptions) -> Result<Checked, StartError> {
    let config = Config::clone(&opts.config);
    let cpu = crate::runtime::realtime::control_cpu(config.control_cpu)?;
    let web_dir = crate::api::web_dir(opts.web_dir.clone())?;
    if opts.rt_strict && !opts.spin {
        return Err(StartError::StrictWithoutSpin);
    }
    if !(opts.speed.is_finite() && opts.speed > 0.0 && opts.speed <= 1000.0) {
        return Err(StartError::Speed(
            opts.speed,
            "must be a number in (0, 1000]",
        ));
    }
    if matches!(opts.plant, PlantChoice::Udp(_)) && opts.speed != 1.0 {
        return Err(StartError::Speed(
            opts.speed,
            "only the simulated plant runs faster than real time",
        ));
    }
    if opts.viewer_token.is_some() && opts.token.is_none() {
        return Err(StartError::ViewerWithoutOperator);
    }
    if let PlantChoice::Udp(addr) = opts.plant {
        if opts.plant_key.is_none() && !addr.ip().is_loopback() {
            return Err(StartError::PlantKeyMissing(addr));
        }
    }
    Ok(Checked {
        config,
        cpu,
        web_dir,
    })
}

/// Step 2: the journal, first of the resources: a start it refuses starts
/// nothing. The goals open when the server stopped are aborted, and said.
pub fn open_journal(at: &JournalAt) -> Result<(Journal, Restart), StartError> {
    let (journal, restart) = match at {
        JournalAt::File(path) => Journal::open(path, crate::goals::BOOK_CAPACITY),
        JournalAt::Memory => Journal::in_memory(),
    }?;
    if let (Some(first), Some(last)) = (restart.aborted.first(), restart.aborted.last()) {
        tracing::warn!(
            journal = journal.name(),
            "{} goal(s) open when the server stopped (ids {first} to {last}) are now \
             aborted with reason server_restarted",
            restart.aborted.len(),
        );
    }
    Ok((journal, restart))
}

/// Step 3: the plant, simulated or over UDP.
pub fn connect_plant(opts: &TwinOptions) -> Result<(Box<dyn Plant>, PlantKind), StartError> {
    Ok(match opts.plant {
        PlantChoice::Sim => (
            Box::new(SimPlantAdapter::new(opts.config.clone())),
            PlantKind::Sim,
        ),
        PlantChoice::Udp(addr) => {
            let cfg = &opts.config;
            let masses = cfg.effective_payloads().iter().map(|p| p.mass).collect();
            let key = opts
                .plant_key
                .clone()
                .unwrap_or_else(crate::plant::auth::Key::well_known);
            let p = UdpPlant::connect(addr, cfg.watchdog_periods, cfg.dt(), masses, key)
                .map_err(|e| StartError::Udp(addr, e))?;
            (Box::new(p), PlantKind::Udp)
        }
    })
}

/// Step 4: real-time mode's first step, the whole process's memory locked
/// before the control thread and the rest start: what the OS refused
/// (with `--rt-strict`, a refusal stops the start).
pub fn lock_memory(opts: &TwinOptions) -> Result<Vec<RtRefused>, StartError> {
    let mut refused = Vec::new();
    if opts.spin {
        if let Err(e) = crate::runtime::realtime::lock_memory() {
            refused.push(e);
        }
    }
    if opts.rt_strict && !refused.is_empty() {
        return Err(strict_refusal(&refused));
    }
    Ok(refused)
}

fn list(refused: &[RtRefused]) -> String {
    let list: Vec<String> = refused.iter().map(ToString::to_string).collect();
    list.join("; ")
}

fn strict_refusal(refused: &[RtRefused]) -> StartError {
    StartError::Realtime(refused.to_vec())
}

/// Step 4 too: the Rerun logger, where a sink is asked for.
pub fn start_rerun(sinks: &RerunSinks, cfg: &Config) -> Result<Option<RerunLogger>, StartError> {
    if sinks.is_off() {
        return Ok(None);
    }
    crate::runtime::rerun_log::spawn(sinks, cfg)
        .map(Some)
        .map_err(StartError::from)
}

/// Step 5: the controller of the config's start gains, which must hold the
/// coupled loop stable with every payload of the cell.
pub fn controller(cfg: &Config) -> Result<(Pilot, Arc<GainsInUse>), StartError> {
    let gains = cfg.start_gains();
    let pilot = Pilot::new(cfg, &gains)?;
    crate::model::check_cell(cfg, &gains, pilot.design())?;
    let in_use = Arc::new(GainsInUse {
        gains,
        design: pilot.design().clone(),
    });
    Ok((pilot, in_use))
}

/// What step 6 started: the threads, and the handles to them the services
/// take.
pub struct Threads {
    /// The control thread.
    pub control: JoinHandle<()>,
    /// The collector thread.
    pub collector: JoinHandle<()>,
    /// The goals thread.
    pub goals: JoinHandle<()>,
    /// The loop's commands, state, timing.
    pub control_handle: LoopHandle,
    /// The goals thread's requests and book.
    pub goals_handle: GoalsHandle,
    /// The calibrations' book.
    pub calibrations: Arc<Mutex<crate::calibration::CalibrationBook>>,
    /// The telemetry ring.
    pub ring: Arc<Mutex<Ring>>,
    /// The on-line calibration the collector feeds.
    pub online: Arc<crate::calibration::online::OnlineCalibration>,
    /// The loop's timing and stop flag.
    pub shared: Arc<LoopShared>,
    /// What the OS refused of real-time mode on the control thread.
    pub refused: Vec<RtRefused>,
}

/// Step 6: the channels, the goal book, the collector, the goals thread
/// and the control thread (which takes real-time mode's steps 2 and 3 on
/// itself and reports them before it runs; with `--rt-strict` a refusal
/// stops it there).
pub fn spawn_threads(
    opts: &TwinOptions,
    checked: &Checked,
    journal: &Journal,
    restart: &Restart,
    plant: Box<dyn Plant>,
    pilot: Pilot,
    rerun: &Option<RerunLogger>,
) -> Result<Threads, StartError> {
    let cfg = &checked.config;
    let start = Snapshot::initial(
        cfg.start_connection_point().into(),
        cfg.start_reflector().into(),
    );
    let state = Arc::new(Latest::new(start));
    let (samples_tx, samples_rx) = crossbeam_channel::bounded(4096);
    let (events_tx, events_rx) = crossbeam_channel::bounded(4096);
    let events_tx_catcher = events_tx.clone();
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(256);
    let (keeper_tx, keeper_rx) = crossbeam_channel::bounded(256);
    // One sample every `telemetry_every` control ticks: the ring's rate
    // is what that gives (100 Hz at 1 kHz), its span TELEMETRY_SPAN_S.
    let telemetry_every = (cfg.control_rate_hz / TELEMETRY_HZ).round().max(1.0) as u64;
    let telemetry_hz = cfg.control_rate_hz / telemetry_every as f64;
    let ring = Arc::new(Mutex::new(Ring::with_rate(
        (telemetry_hz * TELEMETRY_SPAN_S).ceil() as usize,
        telemetry_hz,
    )));
    let cell = cfg.effective_payloads();
    let mut book = GoalBook::with_cell(crate::goals::Cell {
        names: cell.iter().map(|p| p.name.clone()).collect(),
        masses: cell.iter().map(|p| p.mass).collect(),
        layout: crate::model::Layout::new(&cell),
        grip_radius: cfg.grip_radius,
    });
    book.resume_after(restart.last_goal);
    let book = Arc::new(Mutex::new(book));
    let goals_changed = Arc::new(tokio::sync::Notify::new());
    let shared = Arc::new(LoopShared::new());
    let rerun_tx = rerun.as_ref().map(|r| r.tx.clone());
    let online = Arc::new(crate::calibration::online::OnlineCalibration::new(
        &checked.config,
    ));
    let feed = online.clone();
    let collector = spawn_collector(
        samples_rx,
        ring.clone(),
        Box::new(move |s| feed.observe(s)),
        rerun_tx.clone(),
    )?;
    let calibrations = Arc::new(Mutex::new(restore_calibrations(journal)));
    let goals = crate::goals::keeper::spawn(crate::goals::keeper::KeeperParts {
        config: cfg.clone(),
        book: book.clone(),
        changed: goals_changed.clone(),
        commands: keeper_rx,
        events: events_rx,
        to_loop: cmd_tx.clone(),
        state: state.clone(),
        rerun: rerun_tx,
        journal: journal.clone(),
        calibrations: calibrations.clone(),
        shared: shared.clone(),
    })?;
    let control_loop = ControlLoop::new(
        cfg.clone(),
        pilot,
        plant,
        cmd_rx,
        LoopOutputs {
            state: state.clone(),
            samples: samples_tx,
            events: events_tx.clone(),
        },
        shared.clone(),
        LoopOptions {
            speed: opts.speed,
            telemetry_every,
            spin: opts.spin,
            debug_hooks: opts.debug_hooks,
        },
    );
    // What the control thread's catcher tells when it panics.
    let (fault_state, fault_events, fault_shared) =
        (state.clone(), events_tx_catcher, shared.clone());
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let (spin, strict, cpu) = (opts.spin, opts.rt_strict, checked.cpu);
    let control = std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            let refused = if spin {
                crate::runtime::realtime::setup_control_thread(cpu)
            } else {
                Vec::new()
            };
            let run = !strict || refused.is_empty();
            let _ = ready_tx.send(refused);
            if run {
                let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    control_loop.run();
                }));
                if ran.is_err() {
                    // The loop is gone (its plant dropped: no more commands,
                    // the plant's safe reaction follows); this thread is the
                    // state's one writer now.
                    control_panicked(&fault_shared, &fault_state, &fault_events);
                }
            }
        })?;
    let refused = ready_rx.recv().unwrap_or_default();
    Ok(Threads {
        control,
        collector,
        goals,
        control_handle: LoopHandle {
            commands: cmd_tx,
            state,
            timing: shared.clone(),
            faults: Mutex::new(Vec::new()),
        },
        goals_handle: GoalsHandle {
            keeper: keeper_tx,
            book,
            changed: goals_changed,
            idempotency: Default::default(),
            planning: tokio::sync::Mutex::new(()),
        },
        calibrations,
        ring,
        online,
        shared,
        refused,
    })
}

/// The control thread panicked: the supervision's verdict, the state in
/// `fault` naming it, the goals thread told (it aborts the open goals and
/// writes the audit's record).
fn control_panicked(
    shared: &LoopShared,
    state: &Latest<Snapshot>,
    events: &crossbeam_channel::Sender<LoopEvent>,
) {
    shared.heartbeat.panicked();
    let reason = FaultReason::Panicked;
    tracing::error!("{reason}");
    let mut s = state.get();
    s.mode = Mode::Fault;
    s.fault_reason = Some(reason);
    s.active_goal = None;
    state.publish(s);
    let _ = events.try_send(LoopEvent::Fault {
        time: s.time,
        reason,
    });
}

/// Step 6's end: with `--rt-strict`, every refusal of real-time mode stops
/// the start; otherwise each is logged, or the mode taken is.
pub fn real_time_taken(
    opts: &TwinOptions,
    cpu: usize,
    refused: &[RtRefused],
) -> Result<(), StartError> {
    if opts.rt_strict && !refused.is_empty() {
        return Err(strict_refusal(refused));
    }
    if opts.spin {
        for r in refused {
            tracing::warn!("real-time mode: {r}; running without it");
        }
        if refused.is_empty() {
            tracing::info!(
                "real-time mode: memory locked, control thread on CPU {cpu} under SCHED_FIFO {}",
                crate::runtime::realtime::RT_PRIORITY
            );
        }
    }
    Ok(())
}

/// Step 7: the API's state over the services, with what only HTTP has.
pub fn api_state(
    opts: TwinOptions,
    web_dir: Option<std::path::PathBuf>,
    services: Arc<Services>,
    ring: Arc<Mutex<Ring>>,
    rerun: Option<&RerunLogger>,
) -> AppState {
    let (closing, _) = watch::channel(false);
    AppState {
        inner: Arc::new(Inner {
            services,
            tokens: crate::ops::Tokens {
                operator: opts.token,
                viewer: opts.viewer_token,
            },
            guard: opts.access.guard,
            ws_clients: Arc::new(tokio::sync::Semaphore::new(opts.access.max_ws_clients)),
            // The cap in all is the semaphore's above (503 beyond).
            ws_sources: crate::api::conns::Conns::new(
                "WebSockets",
                opts.access.max_ws_per_source,
                usize::MAX,
            ),
            connections: crate::api::conns::Conns::new(
                "HTTP connections",
                opts.access.max_connections_per_source,
                opts.access.max_connections,
            ),
            state_json: Default::default(),
            ring,
            rerun_web_url: rerun.and_then(|r| r.web_url.clone()),
            rerun_grpc_url: rerun.and_then(|r| r.grpc_url.clone()),
            web_dir,
            debug_hooks: opts.debug_hooks,
        }),
        closing: Arc::new(closing),
    }
}

/// The calibrations the journal kept; one running when the server stopped
/// is aborted `server_restarted` (its poses cannot be resumed).
fn restore_calibrations(journal: &Journal) -> crate::calibration::CalibrationBook {
    use crate::calibration::{CalibrationStatus, CalibrationView};
    let kept = match journal.calibrations_blocking() {
        Ok(kept) => kept,
        Err(e) => {
            tracing::warn!("the journal's calibrations could not be read: {e}");
            Vec::new()
        }
    };
    let views = kept.into_iter().filter_map(|(id, v)| {
        let mut view: CalibrationView = match serde_json::from_value(v) {
            Ok(view) => view,
            Err(e) => {
                tracing::warn!("the journal's calibration {id} is unreadable ({e}); left out");
                return None;
            }
        };
        if view.status == CalibrationStatus::Running {
            let at = view.started;
            view.finish(
                CalibrationStatus::Aborted,
                at,
                Some("server_restarted".into()),
            );
            journal.put_calibration(id, &view);
        }
        Some(view)
    });
    crate::calibration::CalibrationBook::restored(views.collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> TwinOptions {
        TwinOptions::simulated(Config::default().validated().expect("the built-in robot"))
    }

    #[test]
    fn the_options_are_checked_before_anything_starts() {
        assert!(check_options(&options()).is_ok());
        let refused = |o: TwinOptions| check_options(&o).err().map(|e| e.to_string());
        let mut o = options();
        o.speed = 0.0;
        assert!(refused(o).unwrap().contains("--speed 0"));
        let mut o = options();
        o.speed = 2.0;
        o.plant = PlantChoice::Udp("127.0.0.1:9".parse().unwrap());
        assert!(refused(o).unwrap().contains("faster than real time"));
        let mut o = options();
        o.plant = PlantChoice::Udp("192.0.2.7:9000".parse().unwrap());
        assert!(refused(o).unwrap().contains("192.0.2.7:9000"));
        let mut o = options();
        o.viewer_token = Token::new("v");
        assert!(refused(o).unwrap().contains("--viewer-token needs --token"));
        let mut o = options();
        o.rt_strict = true;
        assert!(refused(o).unwrap().contains("--no-spin"));
        let mut o = options();
        o.web_dir = Some("/nonexistent-web-ui".into());
        assert!(refused(o).unwrap().contains("index.html"));
    }

    #[test]
    fn each_step_stands_alone() {
        let (journal, restart) = open_journal(&JournalAt::Memory).expect("a journal in memory");
        assert_eq!((restart.last_goal, restart.aborted.len()), (0, 0));
        drop(journal);
        let (_plant, kind) = connect_plant(&options()).expect("the simulated plant");
        assert_eq!(kind, PlantKind::Sim);
        assert!(lock_memory(&options())
            .expect("no real-time mode asked")
            .is_empty());
        assert!(start_rerun(&RerunSinks::default(), &Config::default())
            .expect("no sink")
            .is_none());
        let (pilot, in_use) = controller(&Config::default()).expect("the start gains hold");
        assert_eq!(in_use.gains, Config::default().start_gains());
        drop(pilot);
        assert!(real_time_taken(&options(), 0, &[]).is_ok());
    }
}
