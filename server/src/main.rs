//! `cabletwin`: serve the digital twin, run an experiment, emulate the
//! hardware, or calibrate a model (see `docs/api.md`, "Binary and command
//! line", and `docs/calibration.md`).

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use cabletwin::api::guard::Guard;
use cabletwin::api::Access;
use cabletwin::calibration::cli::{self as calibrate, CalibrateOptions};
use cabletwin::model::Config;
use cabletwin::ops::Token;
use cabletwin::plant::emulate::{EmulateOptions, Emulator, LinkFaults};
use cabletwin::reports::{self, CompareScenario, Experiment, ReportOptions};
use cabletwin::runtime::rerun_log::{self, RerunSinks, ServePorts};
use cabletwin::runtime::supervision;
use cabletwin::twin::{JournalAt, PlantChoice, Twin, TwinOptions};
use cabletwin_core::calibration::{Group, POSES_DEFAULT};
use cabletwin_core::config::ValidConfig;
use cabletwin_core::ControllerKind;
use clap::{Args, Parser, Subcommand};
use tracing_subscriber::EnvFilter;

/// Digital twin and control server of a 3-cable robot carrying a pendulum.
#[derive(Debug, Parser)]
#[command(
    name = "cabletwin",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// `serve` is the default: its flags work without the subcommand.
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the controller against a plant and serve the API and web UI.
    Serve(Box<ServeArgs>),
    /// Run a named experiment in simulated time as fast as the CPU allows.
    Experiment {
        #[command(subcommand)]
        which: ExperimentCmd,
    },
    /// Serve the simulated plant over the hardware UDP protocol.
    Emulate(EmulateArgs),
    /// Write a new pre-shared key for the plant link to FILE (mode 0600;
    /// an existing file is kept).
    Keygen {
        /// The key file to create.
        file: PathBuf,
    },
    /// Calibrate the config's model against its simulated plant (in
    /// simulated time) or the plant behind `--plant udp://` (in real time)
    /// and write the calibrated config.
    Calibrate(CalibrateArgs),
}

#[derive(Debug, Args)]
struct ServeArgs {
    /// HTTP address to listen on (port 0: any free port, printed at start).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// Robot/controller/disturbance config (TOML); absent: the built-in robot.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// `sim` (in process) or `udp://HOST:PORT` (hardware or `cabletwin emulate`).
    #[arg(long, default_value = "sim", value_parser = parse_plant)]
    plant: PlantChoice,
    /// The plant link's pre-shared key (made by `cabletwin keygen`; mode
    /// 0600). Needed for a plant off loopback.
    #[arg(long, value_name = "FILE")]
    plant_key: Option<PathBuf>,
    /// Simulated plant only: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// When set, every request that changes something needs `Authorization: Bearer T`.
    #[arg(long, env = "CABLETWIN_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// The viewer's token: may read everything and stream; every change is
    /// refused with 403 `forbidden_role`. Needs --token (the operator's).
    #[arg(
        long,
        env = "CABLETWIN_VIEWER_TOKEN",
        hide_env_values = true,
        value_name = "V"
    )]
    viewer_token: Option<String>,
    /// The journal (SQLite) that keeps goals, idempotency keys, faults, gains,
    /// calibrations and the audit across restarts; `none`: kept in memory only.
    #[arg(long, value_name = "FILE", default_value = cabletwin::journal::DEFAULT_FILE)]
    journal: String,
    /// Run without a token on a non-loopback address (anyone who reaches the
    /// port can drive the robot).
    #[arg(long)]
    no_auth: bool,
    /// Also accept requests that change something from this browser origin
    /// (`scheme://host[:port]`; repeatable).
    #[arg(long, value_name = "ORIGIN")]
    allow_origin: Vec<String>,
    /// Also answer requests for this host name (any port; repeatable). The
    /// loopback names and the listen address are answered without it; a
    /// server on the LAN reached by a name needs it (DNS rebinding fails on
    /// every other name).
    #[arg(long, value_name = "NAME")]
    allow_host: Vec<String>,
    /// Serve the web UI from this folder instead of the files built into
    /// the binary (working on the page: `--web-dir web`).
    #[arg(long, value_name = "DIR", env = "CABLETWIN_WEB_DIR")]
    web_dir: Option<PathBuf>,
    /// Concurrent WebSocket clients at most (503 beyond).
    #[arg(long, value_name = "N", default_value_t = cabletwin::api::MAX_WS_CLIENTS)]
    max_ws_clients: usize,
    /// WebSocket clients from one address at most (429 beyond).
    #[arg(long, value_name = "N", default_value_t = cabletwin::api::conns::MAX_WS_PER_SOURCE)]
    max_ws_per_source: usize,
    /// HTTP connections open at once from one address at most (429 beyond).
    #[arg(long, value_name = "N", default_value_t = cabletwin::api::conns::MAX_CONNECTIONS_PER_SOURCE)]
    max_connections_per_source: usize,
    /// HTTP connections open at once in all at most (429 beyond).
    #[arg(long, value_name = "N", default_value_t = cabletwin::api::conns::MAX_CONNECTIONS)]
    max_connections: usize,
    /// Requests a second one address may send, on average (bursts of twice
    /// as many), without the operator's token; 0: no limit (429 beyond).
    #[arg(long, value_name = "R", default_value_t = cabletwin::ops::limits::REQUESTS_PER_S)]
    rate_limit: f64,
    /// The same for requests with the operator's token (everyone's, where
    /// the server has no token).
    #[arg(long, value_name = "R", default_value_t = cabletwin::ops::limits::OPERATOR_REQUESTS_PER_S)]
    operator_rate_limit: f64,
    /// Stream to a Rerun recording file.
    #[arg(long, value_name = "FILE.rrd")]
    rerun_save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, value_name = "URL")]
    rerun_connect: Option<String>,
    /// Host a Rerun gRPC server on 127.0.0.1 that viewers connect to, and the
    /// Rerun web viewer (built in); the bound addresses are printed and in
    /// `GET /api/health`.
    #[arg(long)]
    rerun_serve: bool,
    /// Port of the `--rerun-serve` gRPC server (0: any free port).
    #[arg(long, value_name = "PORT", default_value_t = rerun_log::GRPC_PORT, requires = "rerun_serve")]
    rerun_grpc_port: u16,
    /// Port of the `--rerun-serve` web viewer (0: any free port).
    #[arg(long, value_name = "PORT", default_value_t = rerun_log::WEB_VIEWER_PORT, requires = "rerun_serve")]
    rerun_web_port: u16,
    /// Sleep-only waits in the control loop (less CPU, more jitter), and no
    /// real-time mode (memory locking, CPU pinning, SCHED_FIFO).
    #[arg(long)]
    no_spin: bool,
    /// Tests only: route `POST /api/debug/loop`, which makes the control
    /// loop panic, stall or command NaN (server/README.md, "Supervision").
    /// Never on a production server.
    #[arg(long, hide = true)]
    debug_hooks: bool,
    /// Refuse to run when the OS refuses any step of real-time mode, instead
    /// of warning and running without it.
    #[arg(long, conflicts_with = "no_spin")]
    rt_strict: bool,
    /// Also serve the cell over OPC UA at this address (e.g. 127.0.0.1:4840;
    /// endpoint opc.tcp://ADDR/; port 0: any free port, printed at start).
    #[arg(long, value_name = "ADDR")]
    opcua: Option<String>,
    /// The OPC UA server's PKI folder: its certificate (made at first start),
    /// private key, and the trusted and rejected client certificates.
    #[arg(
        long,
        value_name = "DIR",
        default_value = "cabletwin-pki",
        requires = "opcua"
    )]
    opcua_pki: PathBuf,
}

/// The experiments of docs/experiments.md.
#[derive(Debug, Subcommand)]
enum ExperimentCmd {
    /// 0.4 m along +x in 5 s: tracking, static error, residual swing.
    Headline(RunArgs),
    /// The same move in 2 s.
    Fast(RunArgs),
    /// The paper's tables 1-4: model masses varied, excitation near resonance.
    Robustness(RunArgs),
    /// Every payload of the cell picked, set down 120° round and back.
    Pickplace(PickplaceArgs),
    /// A scenario for every controller, side by side.
    Compare(CompareArgs),
    /// Closed-loop ticks per second on one thread.
    Throughput(RunArgs),
    /// The preview of a move beside the run that follows (el_lqr and flat,
    /// or --controller).
    Preview(RunArgs),
    /// The headline move under lost beams, an outlier, a stuck encoder and
    /// lost frames (el_lqr and flat, or --controller).
    Faults(RunArgs),
    /// A model off its plant calibrated, on every robot (or --config's):
    /// the errors left, the fast move before, after and on the true model.
    Calibration(CalibrationArgs),
    /// The pickplace job's legs and 50 random moves planned at minimum
    /// time, on every robot (or --config's), as the reference solver reads
    /// them (scripts/min-time-ref.sh).
    #[command(name = "min_time")]
    MinTime(RunArgs),
    /// The on-line calibration through ordinary goals: a correct cell for
    /// ten minutes of goals, payloads and faults (no flag, no proposal),
    /// and each pulley moved 0.5 mm during a run (flagged, a correction
    /// proposed and applied).
    #[command(name = "online_calibration")]
    OnlineCalibration(RunArgs),
}

/// `experiment calibration`.
#[derive(Debug, Args)]
struct CalibrationArgs {
    /// The one robot to run (TOML; its `[plant]`, if any, is its truth);
    /// absent: the built-in robot, heavy, long rod and short rod.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Rest poses of each calibration (6 to 100).
    #[arg(long, value_name = "N", default_value_t = POSES_DEFAULT)]
    poses: usize,
    /// Noise seeds per robot and case (1 to 100): the config's seed and
    /// the N − 1 after it.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seeds: usize,
}

/// `cabletwin calibrate`.
#[derive(Debug, Args)]
struct CalibrateArgs {
    /// The model to calibrate and its simulated plant (`[plant]`: the true
    /// values where they differ from the model), TOML; absent: the
    /// built-in robot.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Rest poses (6 to 100).
    #[arg(long, value_name = "N", default_value_t = POSES_DEFAULT)]
    poses: usize,
    /// What to identify, comma-separated: pulleys, cable_offsets, l,
    /// masses (default: all of them).
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_parser = calibrate::parse_parameter)]
    parameters: Vec<Group>,
    /// Print the result as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Where the calibrated config goes (TOML; written only when the
    /// calibration succeeded).
    #[arg(long, value_name = "G.toml")]
    out: PathBuf,
    /// `sim`: the config's simulated plant in simulated time;
    /// `udp://HOST:PORT`: hardware or `cabletwin emulate`, in real time
    /// (the server's control loop, without HTTP).
    #[arg(long, value_name = "PLANT", default_value = "sim")]
    plant: String,
    /// With `--plant udp://`: the link's pre-shared key (needed off
    /// loopback), as for `serve`.
    #[arg(long, value_name = "FILE")]
    plant_key: Option<PathBuf>,
}

/// What every experiment takes.
#[derive(Debug, Args)]
struct OutputArgs {
    /// Robot/controller/disturbance config (TOML).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Folder for plots and recordings.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// How the experiment's legs without a duration are timed (`default`
    /// or `min_time`), over the config's `limits.profile`.
    #[arg(long, value_parser = timing_name())]
    profile: Option<cabletwin_core::config::Timing>,
}

/// An experiment of one controller.
#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    output: OutputArgs,
    /// The controller to run (default: the config's).
    #[arg(long, value_parser = controller_name())]
    controller: Option<ControllerKind>,
}

/// `pickplace`: one controller's job.
#[derive(Debug, Args)]
struct PickplaceArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Each stage settled once the estimated swing stays below this, rad
    /// (a goal's `swing_tolerance`: above 0, at most 0.5; default: the
    /// goals' 2e-4).
    #[arg(long, value_name = "RAD", value_parser = swing_tolerance)]
    swing_tolerance: Option<f64>,
}

/// `--swing-tolerance`: a goal's range.
fn swing_tolerance(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|e| format!("`{s}` is not a number of radians ({e})"))?;
    if v.is_finite() && v > 0.0 && v <= 0.5 {
        Ok(v)
    } else {
        Err(format!(
            "{v} rad: a swing tolerance is above 0 and at most 0.5 rad"
        ))
    }
}

/// `compare`: every controller.
#[derive(Debug, Args)]
struct CompareArgs {
    #[command(flatten)]
    output: OutputArgs,
    /// What every controller runs.
    #[arg(long, value_enum, default_value_t)]
    scenario: CompareScenario,
}

#[derive(Debug, Args)]
struct EmulateArgs {
    /// UDP address to listen on (port 0: any free port, printed at start).
    #[arg(long)]
    listen: String,
    /// Robot/controller/disturbance config (TOML).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Send sensor frames to this address instead of to the last command's sender.
    #[arg(long, value_name = "ADDR")]
    peer: Option<String>,
    /// Probability that the link loses a frame, each direction.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    loss: f64,
    /// Probability that a frame arrives one period late (after the next), each direction.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    reorder: f64,
    /// Probability that a frame arrives twice, each direction.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    duplicate: f64,
    /// Run the plant's thread as hardware keeps time: memory locked, the
    /// thread pinned to CPU N under SCHED_FIFO (a step the OS refuses is a
    /// warning). For a busy machine, where the emulated plant would
    /// otherwise fall behind real time.
    #[arg(long, value_name = "N")]
    realtime_cpu: Option<usize>,
    /// Write the plant's true state at 100 Hz to FILE (CSV with a header
    /// row; JSON lines for a name ending in `.jsonl` or `.json`).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// The plant link's pre-shared key (made by `cabletwin keygen`; mode
    /// 0600). Needed to listen off loopback.
    #[arg(long, value_name = "FILE")]
    plant_key: Option<PathBuf>,
}

/// An address of a flag that names no socket address.
#[derive(Debug, thiserror::Error)]
#[error("{flag} {addr}: {}", reason.as_ref().map_or_else(|| "no address".to_string(), ToString::to_string))]
struct BadAddress {
    flag: &'static str,
    addr: String,
    reason: Option<std::io::Error>,
}

fn resolve(flag: &'static str, addr: &str) -> Result<SocketAddr, BadAddress> {
    let bad = |reason| BadAddress {
        flag,
        addr: addr.to_string(),
        reason,
    };
    addr.to_socket_addrs()
        .map_err(|e| bad(Some(e)))?
        .next()
        .ok_or_else(|| bad(None))
}

/// `--plant`'s value parser (clap wants its error as a string).
fn parse_plant(s: &str) -> Result<PlantChoice, String> {
    if s == "sim" {
        return Ok(PlantChoice::Sim);
    }
    match s.strip_prefix("udp://") {
        Some(addr) => resolve("udp://", addr)
            .map(PlantChoice::Udp)
            .map_err(|e| e.to_string()),
        None => Err(format!("`{s}`: expected `sim` or `udp://HOST:PORT`")),
    }
}

/// The config of `--config` (or the built-in robot), validated once.
fn load_config(path: Option<&Path>) -> Result<ValidConfig> {
    let Some(path) = path else {
        return Config::default().validated().context("the built-in robot");
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--config {}: cannot read the file", path.display()))?;
    Config::parse_toml(&text)
        .and_then(Config::validated)
        .with_context(|| format!("--config {}", path.display()))
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutting down");
}

async fn serve(a: ServeArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    let listener = tokio::net::TcpListener::bind(&a.listen)
        .await
        .with_context(|| format!("--listen {}", a.listen))?;
    let addr = listener.local_addr()?;
    let token = a.token.and_then(Token::new);
    let viewer_token = a.viewer_token.and_then(Token::new);
    if viewer_token.is_some() && viewer_token == token {
        bail!("--viewer-token is the same as --token: give the viewer a token of its own");
    }
    let journal = match a.journal.as_str() {
        "none" => JournalAt::Memory,
        "" => bail!("--journal: give a file, or `none` for no journal"),
        file => JournalAt::File(file.into()),
    };
    let loopback = addr.ip().is_loopback();
    if !loopback && token.is_none() && !a.no_auth {
        bail!(
            "--listen {addr}: not a loopback address, and no --token: anyone who reaches \
             this port could drive the robot. Give --token T (or CABLETWIN_TOKEN), \
             or --no-auth to run open anyway"
        );
    }
    for (flag, n) in [
        ("--max-ws-clients", a.max_ws_clients),
        ("--max-ws-per-source", a.max_ws_per_source),
        ("--max-connections-per-source", a.max_connections_per_source),
        ("--max-connections", a.max_connections),
    ] {
        if n == 0 {
            bail!("{flag} 0: must be at least 1");
        }
    }
    for (flag, r) in [
        ("--rate-limit", a.rate_limit),
        ("--operator-rate-limit", a.operator_rate_limit),
    ] {
        if !r.is_finite() || r < 0.0 {
            bail!("{flag} {r}: requests a second, 0 or more (0: no limit)");
        }
    }
    let guard = Guard::new(addr.ip(), &a.allow_host, &a.allow_origin)?;
    let plant_key = load_plant_key(a.plant_key.as_deref())?;
    let opcua = opcua::bind(a.opcua.as_deref(), &a.opcua_pki, a.no_auth, token.clone()).await?;
    let twin = Twin::start(TwinOptions {
        config,
        plant: a.plant,
        speed: a.speed,
        token,
        viewer_token,
        journal,
        access: Access {
            guard,
            max_ws_clients: a.max_ws_clients,
            max_ws_per_source: a.max_ws_per_source,
            max_connections_per_source: a.max_connections_per_source,
            max_connections: a.max_connections,
            rate_limits: cabletwin::ops::limits::RateLimits {
                per_s: a.rate_limit,
                operator_per_s: a.operator_rate_limit,
            },
        },
        rerun: RerunSinks {
            save: a.rerun_save,
            connect: a.rerun_connect,
            serve: a.rerun_serve.then_some(ServePorts {
                grpc: a.rerun_grpc_port,
                web: a.rerun_web_port,
            }),
        },
        spin: !a.no_spin,
        rt_strict: a.rt_strict,
        web_dir: a.web_dir,
        plant_key,
        debug_hooks: a.debug_hooks,
    })?;
    if a.debug_hooks {
        tracing::warn!("--debug-hooks: POST /api/debug/loop can make the control loop fail");
    }
    tracing::info!(%addr, "listening");
    println!("cabletwin listening on http://{addr}");
    // Under systemd: ready, and the watchdog kept while the loop is alive
    // and on time.
    let shared = twin.app().services().control.timing.clone();
    let running = shared.clone();
    let _watchdog = supervision::spawn_watchdog(
        move || shared.heartbeat.verdict().is_none(),
        move || !running.stop.load(std::sync::atomic::Ordering::Relaxed),
    );
    supervision::notify_ready();
    let opcua = opcua::start(opcua, &twin)?;
    let signalled = Arc::new(tokio::sync::Notify::new());
    let notify = signalled.clone();
    let shutdown = async move {
        shutdown_signal().await;
        notify.notify_one();
    };
    tokio::select! {
        r = cabletwin::run(listener, twin.app(), shutdown) => r?,
        _ = async { signalled.notified().await; tokio::time::sleep(Duration::from_secs(5)).await } => {
            tracing::warn!("connections still open after 5 s; closing anyway");
        }
    }
    opcua::shutdown(opcua).await;
    tokio::task::spawn_blocking(move || twin.shutdown()).await?;
    Ok(())
}

/// `--opcua`: the OPC UA server beside the HTTP API (docs/opcua.md).
#[cfg(feature = "opcua")]
mod opcua {
    use std::path::Path;

    use anyhow::{Context, Result};
    use cabletwin::opcua::{Bound, OpcUa, OpcUaOptions};
    use cabletwin::ops::Token;
    use cabletwin::twin::Twin;

    use super::resolve;

    /// Checks `--opcua`'s address, binds it and readies the certificate in
    /// `pki`, before the twin starts.
    pub async fn bind(
        addr: Option<&str>,
        pki: &Path,
        no_auth: bool,
        token: Option<Token>,
    ) -> Result<Option<Bound>> {
        let Some(addr) = addr else {
            return Ok(None);
        };
        let resolved = resolve("--opcua", addr)?;
        let bound = cabletwin::opcua::bind(OpcUaOptions {
            addr: resolved,
            pki: pki.to_path_buf(),
            token,
            no_auth,
        })
        .await
        .with_context(|| format!("--opcua {addr}"))?;
        Ok(Some(bound))
    }

    /// Starts the server over the twin's state.
    pub fn start(bound: Option<Bound>, twin: &Twin) -> Result<Option<OpcUa>> {
        let Some(bound) = bound else {
            return Ok(None);
        };
        let server = bound
            .start(twin.app().inner.services.clone())
            .context("--opcua")?;
        tracing::info!(endpoint = %server.endpoint_url(), "OPC UA listening");
        println!("cabletwin OPC UA on {}", server.endpoint_url());
        Ok(Some(server))
    }

    pub async fn shutdown(server: Option<OpcUa>) {
        if let Some(s) = server {
            s.shutdown().await;
        }
    }
}

/// `--opcua` in a binary built without the `opcua` feature: refused.
#[cfg(not(feature = "opcua"))]
mod opcua {
    use std::path::Path;

    use anyhow::{bail, Result};
    use cabletwin::ops::Token;
    use cabletwin::twin::Twin;

    pub async fn bind(
        addr: Option<&str>,
        _pki: &Path,
        _no_auth: bool,
        _token: Option<Token>,
    ) -> Result<Option<()>> {
        if let Some(addr) = addr {
            bail!("--opcua {addr}: this binary was built without OPC UA (cargo feature `opcua`)");
        }
        Ok(None)
    }

    pub fn start(_bound: Option<()>, _twin: &Twin) -> Result<Option<()>> {
        Ok(None)
    }

    pub async fn shutdown(_server: Option<()>) {}
}

/// `--plant-key FILE`, checked as ssh checks a private key.
fn load_plant_key(path: Option<&Path>) -> Result<Option<cabletwin::plant::auth::Key>> {
    path.map(|p| cabletwin::plant::auth::Key::load(p).context("--plant-key"))
        .transpose()
}

fn keygen(file: &std::path::Path) -> Result<()> {
    let key = cabletwin::plant::auth::Key::generate().context("the OS's random source")?;
    key.write_new(file)
        .with_context(|| format!("keygen {}", file.display()))?;
    println!(
        "wrote a new plant-link key to {} (mode 0600)",
        file.display()
    );
    Ok(())
}

async fn emulate(a: EmulateArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    let listen = resolve("--listen", &a.listen)?;
    let peer = a
        .peer
        .as_deref()
        .map(|p| resolve("--peer", p))
        .transpose()?;
    let link = LinkFaults {
        loss: a.loss,
        reorder: a.reorder,
        duplicate: a.duplicate,
    };
    link.validate()?;
    let key = load_plant_key(a.plant_key.as_deref())?;
    if key.is_none() && !listen.ip().is_loopback() {
        bail!(
            "--listen {listen}: not a loopback address, and no --plant-key: anyone on the \
             network could command the cell. Make a key with `cabletwin keygen FILE`, give \
             the server the same file and pass --plant-key FILE"
        );
    }
    let realtime = a
        .realtime_cpu
        .map(|c| cabletwin::runtime::realtime::existing_cpu("--realtime-cpu", c))
        .transpose()?;
    if realtime.is_some() {
        if let Err(r) = cabletwin::runtime::realtime::lock_memory() {
            tracing::warn!("emulator real-time mode: {} refused: {}", r.step, r.reason);
        }
    }
    let emu = Emulator::bind(EmulateOptions {
        listen,
        peer,
        config,
        link,
        record: a.record,
        key: key.unwrap_or_else(cabletwin::plant::auth::Key::well_known),
    })?;
    let addr = emu.local_addr()?;
    println!("cabletwin emulate listening on udp://{addr}");
    tracing::info!(%addr, "emulating the plant");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::Builder::new()
        .name("emulator".into())
        .spawn(move || {
            if let Some(cpu) = realtime {
                for r in cabletwin::runtime::realtime::setup_control_thread(cpu) {
                    tracing::warn!("emulator real-time mode: {} refused: {}", r.step, r.reason);
                }
                tracing::info!(
                    cpu,
                    "emulator real-time mode: the plant's thread pinned, SCHED_FIFO"
                );
            }
            emu.run(s)
        })?;
    shutdown_signal().await;
    stop.store(true, Ordering::Relaxed);
    let stats = tokio::task::spawn_blocking(move || thread.join())
        .await?
        .map_err(|_| anyhow::anyhow!("emulator thread panicked"))?;
    tracing::info!(?stats, "emulator stopped");
    println!(
        "cabletwin emulate stopped: commands {} rejected {} bad {} hellos {} periods {} \
         caught_up {} fell_behind {} crashed {}",
        stats.commands,
        stats.rejected,
        stats.bad,
        stats.hellos,
        stats.periods,
        stats.caught_up,
        stats.fell_behind,
        u8::from(stats.crashed)
    );
    Ok(())
}

/// `--controller`: one of [`ControllerKind::ALL`] by name (clap lists them
/// in the help and in the error for any other).
fn controller_name() -> impl clap::builder::TypedValueParser<Value = ControllerKind> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(ControllerKind::ALL.map(ControllerKind::name)).map(
        |name| {
            name.parse::<ControllerKind>()
                .expect("a possible value is a controller's name")
        },
    )
}

/// `--profile`: `default` or `min_time`.
fn timing_name() -> impl clap::builder::TypedValueParser<Value = cabletwin_core::config::Timing> {
    use cabletwin_core::config::Timing;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new([Timing::Default.name(), Timing::MinTime.name()]).map(
        |name| {
            if name == Timing::MinTime.name() {
                Timing::MinTime
            } else {
                Timing::Default
            }
        },
    )
}

fn experiment(cmd: ExperimentCmd) -> Result<()> {
    use ExperimentCmd as C;
    let mut swing_tolerance = None;
    let (which, run) = match cmd {
        C::Headline(r) => (Experiment::Headline, r),
        C::Fast(r) => (Experiment::Fast, r),
        C::Robustness(r) => (Experiment::Robustness, r),
        C::Pickplace(p) => {
            swing_tolerance = p.swing_tolerance;
            (Experiment::Pickplace, p.run)
        }
        C::Throughput(r) => (Experiment::Throughput, r),
        C::Preview(r) => (Experiment::Preview, r),
        C::Faults(r) => (Experiment::Faults, r),
        C::MinTime(r) => (Experiment::MinTime, r),
        C::OnlineCalibration(r) => (Experiment::OnlineCalibration, r),
        C::Calibration(c) => (
            Experiment::Calibration(c.poses, c.seeds),
            RunArgs {
                output: OutputArgs {
                    config: c.config,
                    json: c.json,
                    out: None,
                    profile: None,
                },
                controller: None,
            },
        ),
        C::Compare(c) => (
            Experiment::Compare(c.scenario),
            RunArgs {
                output: c.output,
                controller: None,
            },
        ),
    };
    let mut config = load_config(run.output.config.as_deref())?.into_inner();
    if let Some(p) = run.output.profile {
        config.limits.profile = p;
    }
    let config_name = run.output.config.as_deref().map(|p| {
        p.file_stem()
            .unwrap_or(p.as_os_str())
            .to_string_lossy()
            .into_owned()
    });
    let report = reports::run(
        which,
        &ReportOptions {
            config,
            controller: run.controller,
            out: run.output.out,
            config_name,
            swing_tolerance,
        },
    )?;
    if run.output.json {
        println!("{}", serde_json::to_string_pretty(&report.json)?);
    } else {
        println!("{}", report.table);
    }
    Ok(())
}

fn calibrate_cmd(a: CalibrateArgs) -> Result<()> {
    let udp = match a.plant.as_str() {
        "sim" => None,
        p => match p
            .strip_prefix("udp://")
            .map(str::parse::<std::net::SocketAddr>)
        {
            Some(Ok(addr)) => Some(addr),
            Some(Err(e)) => bail!("calibrate --plant {p}: not HOST:PORT ({e})"),
            None => bail!("calibrate --plant {p}: expected `sim` or `udp://HOST:PORT`"),
        },
    };
    let opts = CalibrateOptions {
        config: load_config(a.config.as_deref())?.into_inner(),
        poses: a.poses,
        parameters: a.parameters,
        out: a.out,
    };
    let result = match udp {
        None => calibrate::calibrate(&opts)?,
        Some(addr) => {
            let key = load_plant_key(a.plant_key.as_deref())?;
            calibrate::calibrate_udp(&opts, addr, key.as_ref())?
        }
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", calibrate::table(&result, &opts.out));
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // A log that cannot be written (a full disk, a closed stderr) is
        // lost, never a panic: tracing's own report of the failure would
        // go to the same stderr, and a failed `eprintln!` panics.
        .log_internal_errors(false)
        .init();
    let command = cli.command.unwrap_or(Command::Serve(Box::new(cli.serve)));
    match command {
        Command::Experiment { which } => experiment(which),
        Command::Serve(a) => runtime()?.block_on(serve(*a)),
        Command::Emulate(a) => runtime()?.block_on(emulate(a)),
        Command::Calibrate(a) => calibrate_cmd(a),
        Command::Keygen { file } => keygen(&file),
    }
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}
