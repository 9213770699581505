//! `cabletwin`: serve the digital twin, run an experiment, or emulate the
//! hardware (see `docs/api.md`, "Binary and command line").

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use cabletwin::api::auth::Token;
use cabletwin::api::guard::Guard;
use cabletwin::api::Access;
use cabletwin::control::Config;
use cabletwin::emulate::{EmulateOptions, Emulator, LinkFaults};
use cabletwin::experiments::{self, ExperimentOptions};
use cabletwin::rerun_log::{self, RerunSinks, ServePorts};
use cabletwin::twin::{PlantChoice, Twin, TwinOptions};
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
    Serve(ServeArgs),
    /// Run a named experiment in simulated time as fast as the CPU allows.
    Experiment(ExperimentArgs),
    /// Serve the simulated plant over the hardware UDP protocol.
    Emulate(EmulateArgs),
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
    /// Simulated plant only: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// When set, every request that changes something needs `Authorization: Bearer T`.
    #[arg(long, env = "CABLETWIN_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Run without a token on a non-loopback address (anyone who reaches the
    /// port can drive the robot).
    #[arg(long)]
    no_auth: bool,
    /// Also accept requests that change something from this browser origin
    /// (`scheme://host[:port]`; repeatable).
    #[arg(long, value_name = "ORIGIN")]
    allow_origin: Vec<String>,
    /// While listening on loopback, also answer requests for this host name
    /// (any port; repeatable).
    #[arg(long, value_name = "NAME")]
    allow_host: Vec<String>,
    /// The web UI's folder (default: the source tree's `web/`, where it exists).
    #[arg(long, value_name = "DIR", env = "CABLETWIN_WEB_DIR")]
    web_dir: Option<PathBuf>,
    /// Concurrent WebSocket clients at most (503 beyond).
    #[arg(long, value_name = "N", default_value_t = cabletwin::api::MAX_WS_CLIENTS)]
    max_ws_clients: usize,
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
    /// Refuse to run when the OS refuses any step of real-time mode, instead
    /// of warning and running without it.
    #[arg(long, conflicts_with = "no_spin")]
    rt_strict: bool,
}

#[derive(Debug, Args)]
struct ExperimentArgs {
    /// headline, fast, robustness, pickplace, compare or throughput.
    name: String,
    /// Robot/controller/disturbance config (TOML).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The controller to run, where the experiment runs one.
    #[arg(long)]
    controller: Option<cabletwin_core::ControllerKind>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Folder for plots and recordings.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Further arguments of the experiment (e.g. `--scenario fast`).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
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
}

fn resolve(what: &str, addr: &str) -> Result<SocketAddr, String> {
    addr.to_socket_addrs()
        .map_err(|e| format!("{what} {addr}: {e}"))?
        .next()
        .ok_or_else(|| format!("{what} {addr}: no address"))
}

fn parse_plant(s: &str) -> Result<PlantChoice, String> {
    if s == "sim" {
        return Ok(PlantChoice::Sim);
    }
    match s.strip_prefix("udp://") {
        Some(addr) => resolve("udp://", addr).map(PlantChoice::Udp),
        None => Err(format!("`{s}`: expected `sim` or `udp://HOST:PORT`")),
    }
}

fn load_config(path: Option<&Path>) -> Result<Config> {
    let Some(path) = path else {
        return Ok(Config::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--config {}: cannot read the file", path.display()))?;
    Config::from_toml_str(&text).with_context(|| format!("--config {}", path.display()))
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
    let loopback = addr.ip().is_loopback();
    if !loopback && token.is_none() && !a.no_auth {
        bail!(
            "--listen {addr}: not a loopback address, and no --token: anyone who reaches \
             this port could drive the robot. Give --token T (or CABLETWIN_TOKEN), \
             or --no-auth to run open anyway"
        );
    }
    if a.max_ws_clients == 0 {
        bail!("--max-ws-clients 0: must be at least 1");
    }
    let guard = Guard::new(loopback, &a.allow_host, &a.allow_origin)?;
    let twin = Twin::start(TwinOptions {
        config,
        plant: a.plant,
        speed: a.speed,
        token,
        access: Access {
            guard,
            max_ws_clients: a.max_ws_clients,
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
    })?;
    tracing::info!(%addr, "listening");
    println!("cabletwin listening on http://{addr}");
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
    tokio::task::spawn_blocking(move || twin.shutdown()).await?;
    Ok(())
}

async fn emulate(a: EmulateArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    let listen = resolve("--listen", &a.listen).map_err(anyhow::Error::msg)?;
    let peer = a
        .peer
        .as_deref()
        .map(|p| resolve("--peer", p))
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let link = LinkFaults {
        loss: a.loss,
        reorder: a.reorder,
        duplicate: a.duplicate,
    };
    link.validate().map_err(anyhow::Error::msg)?;
    let emu = Emulator::bind(EmulateOptions {
        listen,
        peer,
        config,
        link,
    })
    .with_context(|| format!("--listen {listen}"))?;
    let addr = emu.local_addr()?;
    println!("cabletwin emulate listening on udp://{addr}");
    tracing::info!(%addr, "emulating the plant");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::Builder::new()
        .name("emulator".into())
        .spawn(move || emu.run(s))?;
    shutdown_signal().await;
    stop.store(true, Ordering::Relaxed);
    let stats = tokio::task::spawn_blocking(move || thread.join())
        .await?
        .map_err(|_| anyhow::anyhow!("emulator thread panicked"))?;
    tracing::info!(?stats, "emulator stopped");
    Ok(())
}

/// Options written after the experiment's own arguments (`compare --scenario
/// fast --json`) land in the trailing arguments: take them out again.
fn lift_trailing(a: &mut ExperimentArgs) -> Result<()> {
    let mut rest = Vec::new();
    let mut it = std::mem::take(&mut a.args).into_iter();
    while let Some(arg) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .with_context(|| format!("experiment: {flag} needs a value"))
        };
        match arg.as_str() {
            "--json" => a.json = true,
            "--out" => a.out = Some(value("--out")?.into()),
            "--config" => a.config = Some(value("--config")?.into()),
            "--controller" => {
                let name = value("--controller")?;
                a.controller = Some(name.parse().with_context(|| "experiment: --controller")?)
            }
            _ => rest.push(arg),
        }
    }
    a.args = rest;
    Ok(())
}

fn experiment(mut a: ExperimentArgs) -> Result<()> {
    lift_trailing(&mut a)?;
    let config = load_config(a.config.as_deref())?;
    let report = experiments::run(
        &a.name,
        &ExperimentOptions {
            config,
            controller: a.controller,
            out: a.out,
            args: a.args,
        },
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report.json)?);
    } else {
        println!("{}", report.table);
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
        .init();
    let command = cli.command.unwrap_or(Command::Serve(cli.serve));
    match command {
        Command::Experiment(a) => experiment(a),
        Command::Serve(a) => runtime()?.block_on(serve(a)),
        Command::Emulate(a) => runtime()?.block_on(emulate(a)),
    }
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}
