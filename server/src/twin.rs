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
use crate::journal::Journal;
use crate::ops::services::{GainsInUse, GoalsHandle, LoopHandle, ModelHandle, Services};
use crate::ops::Token;
use crate::pilot::{Config, Pilot};
use crate::plant::udp::UdpPlant;
use crate::plant::{Plant, PlantKind, SimPlantAdapter};
use crate::runtime::control_loop::{ControlLoop, LoopOptions, LoopOutputs, LoopShared};
use crate::runtime::rerun_log::{RerunLogger, RerunSinks};
use crate::runtime::snapshot::Snapshot;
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
    /// Rerun sink error.
    #[error("{0}")]
    Rerun(String),
    /// `--rt-strict`, and the OS refused a step of real-time mode (or the
    /// config names a CPU that does not exist).
    #[error("{0}")]
    Realtime(String),
    /// `--web-dir` names a folder without the web UI.
    #[error("{0}")]
    WebDir(String),
    /// The journal cannot be opened (the message names the file and what to do).
    #[error("{0}")]
    Journal(String),
    /// A viewer token without an operator token.
    #[error(
        "--viewer-token needs --token: without an operator token everyone may change everything"
    )]
    ViewerWithoutOperator,
    /// The controller of the config cannot be built.
    #[error("controller: {0}")]
    Controller(String),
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
    shared: Arc<LoopShared>,
}

impl Twin {
    /// Starts the control thread, the collector and the Rerun logger.
    pub fn start(opts: TwinOptions) -> Result<Self, StartError> {
        let valid = opts.config;
        let cfg = Config::clone(&valid);
        let cpu =
            crate::runtime::realtime::control_cpu(cfg.control_cpu).map_err(StartError::Realtime)?;
        let web_dir = crate::api::web_dir(opts.web_dir).map_err(StartError::WebDir)?;
        if opts.rt_strict && !opts.spin {
            return Err(StartError::Realtime(
                "--rt-strict asks for real-time mode, which --no-spin turns off".into(),
            ));
        }
        if !(opts.speed.is_finite() && opts.speed > 0.0 && opts.speed <= 1000.0) {
            return Err(StartError::Speed(
                opts.speed,
                "must be a number in (0, 1000]",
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
        // The journal first: a start it refuses starts nothing.
        let (journal, restart) = match &opts.journal {
            JournalAt::File(path) => Journal::open(path, crate::goals::BOOK_CAPACITY),
            JournalAt::Memory => Journal::in_memory(),
        }
        .map_err(|e| StartError::Journal(e.to_string()))?;
        if let (Some(first), Some(last)) = (restart.aborted.first(), restart.aborted.last()) {
            tracing::warn!(
                journal = journal.name(),
                "{} goal(s) open when the server stopped (ids {first} to {last}) are now \
                 aborted with reason server_restarted",
                restart.aborted.len(),
            );
        }
        let (plant, kind): (Box<dyn Plant>, PlantKind) = match opts.plant {
            PlantChoice::Sim => (Box::new(SimPlantAdapter::new(valid)), PlantKind::Sim),
            PlantChoice::Udp(addr) => {
                if opts.speed != 1.0 {
                    return Err(StartError::Speed(
                        opts.speed,
                        "only the simulated plant runs faster than real time",
                    ));
                }
                let masses = cfg.effective_payloads().iter().map(|p| p.mass).collect();
                let key = opts
                    .plant_key
                    .clone()
                    .unwrap_or_else(crate::plant::auth::Key::well_known);
                let p = UdpPlant::connect(addr, cfg.watchdog_periods, masses, key)
                    .map_err(|e| StartError::Udp(addr, e))?;
                (Box::new(p), PlantKind::Udp)
            }
        };
        // Real-time mode, step 1: the whole process's memory, before the
        // control thread and the rest start.
        let mut refused = Vec::new();
        if opts.spin {
            if let Err(e) = crate::runtime::realtime::lock_memory() {
                refused.push(e);
            }
        }
        let strict_refusal = |refused: &[crate::runtime::realtime::RtRefused]| {
            let list: Vec<String> = refused.iter().map(ToString::to_string).collect();
            StartError::Realtime(format!(
                "--rt-strict: the OS refused real-time mode: {}",
                list.join("; ")
            ))
        };
        if opts.rt_strict && !refused.is_empty() {
            return Err(strict_refusal(&refused));
        }
        let rerun = if opts.rerun.is_off() {
            None
        } else {
            Some(
                crate::runtime::rerun_log::spawn(&opts.rerun, &cfg)
                    .map_err(|e| StartError::Rerun(e.to_string()))?,
            )
        };
        let gains = cfg.start_gains();
        let pilot = Pilot::new(&cfg, &gains).map_err(|e| StartError::Controller(e.to_string()))?;
        // The gains must hold the coupled loop stable with every payload of the cell.
        crate::pilot::check_cell(&cfg, &gains, pilot.design())
            .map_err(|e| StartError::Controller(e.to_string()))?;
        let in_use = Arc::new(GainsInUse {
            gains: gains.clone(),
            design: pilot.design().clone(),
        });
        let start = Snapshot::initial(
            cfg.start_connection_point().into(),
            cfg.start_reflector().into(),
        );
        let state = Arc::new(Latest::new(start));
        let (samples_tx, samples_rx) = crossbeam_channel::bounded(4096);
        let (events_tx, events_rx) = crossbeam_channel::bounded(4096);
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
            layout: crate::pilot::Layout::new(&cell),
            grip_radius: cfg.grip_radius,
        });
        book.resume_after(restart.last_goal);
        let book = Arc::new(Mutex::new(book));
        let goals_changed = Arc::new(tokio::sync::Notify::new());
        let shared = Arc::new(LoopShared::new());
        let collector = spawn_collector(
            samples_rx,
            ring.clone(),
            rerun.as_ref().map(|r| r.tx.clone()),
        )?;
        let calibrations = Arc::new(Mutex::new(restore_calibrations(&journal)));
        let goals = crate::goals::keeper::spawn(crate::goals::keeper::KeeperParts {
            config: cfg.clone(),
            book: book.clone(),
            changed: goals_changed.clone(),
            commands: keeper_rx,
            events: events_rx,
            to_loop: cmd_tx.clone(),
            state: state.clone(),
            rerun: rerun.as_ref().map(|r| r.tx.clone()),
            journal: journal.clone(),
            calibrations: calibrations.clone(),
        })?;
        let control_loop = ControlLoop::new(
            cfg.clone(),
            pilot,
            plant,
            cmd_rx,
            LoopOutputs {
                state: state.clone(),
                samples: samples_tx,
                events: events_tx,
            },
            shared.clone(),
            LoopOptions {
                speed: opts.speed,
                telemetry_every,
                spin: opts.spin,
            },
        );
        // Steps 2 and 3 on the control thread itself, reported before it
        // runs: with --rt-strict a refusal stops it there.
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
        let (spin, strict) = (opts.spin, opts.rt_strict);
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
                    control_loop.run();
                }
            })?;
        refused.extend(ready_rx.recv().unwrap_or_default());
        if opts.rt_strict && !refused.is_empty() {
            let _ = control.join();
            return Err(strict_refusal(&refused));
        }
        if opts.spin {
            for r in &refused {
                tracing::warn!("real-time mode: {r}; running without it");
            }
            if refused.is_empty() {
                tracing::info!(
                    "real-time mode: memory locked, control thread on CPU {cpu} under SCHED_FIFO {}",
                    crate::runtime::realtime::RT_PRIORITY
                );
            }
        }
        let (closing, _) = watch::channel(false);
        let services = Arc::new(Services {
            model: ModelHandle {
                config: std::sync::RwLock::new(Arc::new(cfg)),
                plant: kind,
                gains: Mutex::new(in_use),
                gains_lock: tokio::sync::Mutex::new(()),
            },
            control: LoopHandle {
                commands: cmd_tx,
                state,
                timing: shared.clone(),
                faults: Mutex::new(Vec::new()),
            },
            goals: GoalsHandle {
                keeper: keeper_tx,
                book,
                changed: goals_changed,
                idempotency: Default::default(),
                planning: tokio::sync::Mutex::new(()),
            },
            calibrations,
            journal: journal.clone(),
            rerun: rerun.as_ref().map(|r| r.tx.clone()),
        });
        let app = AppState {
            inner: Arc::new(Inner {
                services,
                tokens: crate::ops::Tokens {
                    operator: opts.token,
                    viewer: opts.viewer_token,
                },
                guard: opts.access.guard,
                ws_clients: Arc::new(tokio::sync::Semaphore::new(opts.access.max_ws_clients)),
                state_json: Default::default(),
                ring,
                rerun_web_url: rerun.as_ref().and_then(|r| r.web_url.clone()),
                rerun_grpc_url: rerun.as_ref().and_then(|r| r.grpc_url.clone()),
                web_dir,
            }),
            closing: Arc::new(closing),
        };
        Ok(Self {
            app,
            journal,
            control: Some(control),
            collector: Some(collector),
            goals: Some(goals),
            rerun,
            shared,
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
        if let Some(h) = self.collector.take() {
            let _ = h.join();
        }
        // Ends once the loop (and with it the event channel) is gone.
        if let Some(h) = self.goals.take() {
            let _ = h.join();
        }
        // Everything recorded is written before the process ends.
        self.journal.close();
        if let Some(r) = self.rerun.take() {
            r.finish();
        }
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
