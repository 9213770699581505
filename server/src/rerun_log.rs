//! Rerun logging on its own thread, fed by a channel (never from the control
//! loop: the collector forwards the telemetry samples, the goals handler the
//! planned paths).
//!
//! Everything is on the `sim_time` timeline. Entities:
//!
//! | path | archetype | what |
//! | --- | --- | --- |
//! | `world/pulleys` | Points3D (static) | the three cable detachment points |
//! | `world/trackers` | Points3D (static) | the laser trackers |
//! | `world/cables` | LineStrips3D | pulley → connection point, coloured by force (blue at `force_min`, red at `force_max`) |
//! | `world/connection_point` | Points3D | estimated connection point |
//! | `world/rod` | LineStrips3D | connection point → reflector |
//! | `world/reflector` | Points3D | estimated reflector |
//! | `world/reflector_true` | Points3D | ground truth (simulation only) |
//! | `world/reference` | Points3D | the reflector set point |
//! | `world/planned_path` | LineStrips3D | the path of the goal last submitted |
//! | `world/beams` | LineStrips3D | tracker → reflector beams |
//! | `plots/pendulum/{theta,phi}` | Scalars | pendulum angles, rad |
//! | `plots/forces/{f1,f2,f3}` | Scalars | commanded cable forces, N |
//! | `plots/tracking_error/{x,y,z,norm}` | Scalars | reference − reflector, m |
//! | `plots/saturated` | Scalars | 1 when a force hit a limit |

use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender};
use rerun::{Color, LineStrips3D, Points3D, RecordingStream, Scalars, SeriesLines};

use crate::control::Config;
use crate::snapshot::Snapshot;

/// Messages to the logger.
#[derive(Debug, Clone)]
pub enum RerunMsg {
    /// A state sample.
    Sample(Box<Snapshot>),
    /// A goal's planned path (reflector positions).
    Path {
        /// Goal id.
        id: u64,
        /// Points along the path.
        points: Vec<[f64; 3]>,
    },
    /// Finish the recording and end the thread.
    Finish,
}

/// Where the recording goes (any combination).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RerunSinks {
    /// `--rerun-save FILE.rrd`.
    pub save: Option<PathBuf>,
    /// `--rerun-connect URL` (a viewer's gRPC proxy URL).
    pub connect: Option<String>,
    /// `--rerun-serve`: host a gRPC server viewers connect to.
    pub serve: bool,
}

impl RerunSinks {
    /// No sink at all.
    pub fn is_off(&self) -> bool {
        self.save.is_none() && self.connect.is_none() && !self.serve
    }
}

/// Port of the gRPC server of `--rerun-serve`.
pub const SERVE_PORT: u16 = 9876;

/// Port of the web viewer of `--rerun-serve` (the viewer is built into the
/// binary: no network needed).
pub const WEB_VIEWER_PORT: u16 = 9090;

/// A running logger.
pub struct RerunLogger {
    /// Feed it here.
    pub tx: Sender<RerunMsg>,
    /// The web viewer's page, connected to the gRPC server (`--rerun-serve`).
    pub web_url: Option<String>,
    handle: JoinHandle<()>,
    /// Serves the web viewer until dropped.
    _web: Option<re_web_viewer_server::WebViewerServer>,
}

impl RerunLogger {
    /// Waits for the logger to drain its queue and finish the recording.
    pub fn finish(self) {
        let _ = self.tx.send(RerunMsg::Finish);
        let _ = self.handle.join();
    }
}

/// A sink that could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RerunError(pub String);

/// Opens the sinks (errors here: bad path, bad URL, busy port) and starts
/// the logger thread.
pub fn spawn(sinks: &RerunSinks, cfg: &Config) -> Result<RerunLogger, RerunError> {
    let rec = open(sinks)?;
    let (web, web_url) = if sinks.serve {
        let (w, url) = web_viewer()?;
        (Some(w), Some(url))
    } else {
        (None, None)
    };
    let (tx, rx) = crossbeam_channel::bounded::<RerunMsg>(4096);
    let cfg = cfg.clone();
    let handle = std::thread::Builder::new()
        .name("rerun".into())
        .spawn(move || logger(rec, rx, &cfg))
        .map_err(|e| RerunError(format!("cannot start the rerun thread: {e}")))?;
    Ok(RerunLogger {
        tx,
        web_url,
        handle,
        _web: web,
    })
}

/// The viewer's layout, made active when a viewer opens the stream or the
/// recording: the 3-D scene large on the left, the pendulum angles, cable
/// forces and tracking errors stacked on the right. (Sent only as the
/// default, the web viewer kept its automatic grid: it had laid that out
/// from the first data before the blueprint arrived.)
fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, ContainerLike, Horizontal, Spatial3DView, TimeSeriesView, Vertical,
    };
    let plots: Vec<ContainerLike> = [
        ("pendulum angles [rad]", "/plots/pendulum"),
        ("cable forces [N]", "/plots/forces"),
        ("tracking error [m]", "/plots/tracking_error"),
    ]
    .into_iter()
    .map(|(name, origin)| TimeSeriesView::new(name).with_origin(origin).into())
    .collect();
    Blueprint::new(
        Horizontal::new([
            Spatial3DView::new("robot").with_origin("/world").into(),
            Vertical::new(plots).into(),
        ])
        .with_column_shares([0.6, 0.4]),
    )
}

/// Hosts the web viewer on 127.0.0.1:[`WEB_VIEWER_PORT`], pointed at the
/// gRPC server; returns it and the page's URL.
fn web_viewer() -> Result<(re_web_viewer_server::WebViewerServer, String), RerunError> {
    let proxy = format!("rerun+http://127.0.0.1:{SERVE_PORT}/proxy");
    let server = rerun::web_viewer::WebViewerConfig {
        bind_ip: "127.0.0.1".into(),
        web_port: re_web_viewer_server::WebViewerServerPort(WEB_VIEWER_PORT),
        connect_to: vec![proxy.clone()],
        open_browser: false,
        ..Default::default()
    }
    .host_web_viewer()
    .map_err(|e| {
        RerunError(format!(
            "--rerun-serve: cannot host the web viewer on port {WEB_VIEWER_PORT}: {e}"
        ))
    })?;
    // The viewer's own encoding of its `url` argument (re_sdk's web_viewer).
    let url = format!(
        "{}/?url={}",
        server.server_url(),
        percent_encoding::utf8_percent_encode(&proxy, percent_encoding::NON_ALPHANUMERIC)
    );
    tracing::info!("rerun: web viewer at {url}");
    Ok((server, url))
}

fn open(sinks: &RerunSinks) -> Result<RecordingStream, RerunError> {
    let mut list: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
    if let Some(path) = &sinks.save {
        let sink = rerun::sink::FileSink::new(path).map_err(|e| {
            RerunError(format!(
                "--rerun-save {}: cannot create the file: {e}",
                path.display()
            ))
        })?;
        list.push(Box::new(sink));
    }
    if let Some(url) = &sinks.connect {
        let parsed: rerun::external::re_uri::RedapUri = url
            .parse()
            .map_err(|e| RerunError(format!("--rerun-connect {url}: not a Rerun URL: {e}")))?;
        let rerun::external::re_uri::RedapUri::Proxy(uri) = parsed else {
            return Err(RerunError(format!(
                "--rerun-connect {url}: not a proxy URL (rerun+http://HOST:PORT/proxy)"
            )));
        };
        list.push(Box::new(rerun::sink::GrpcSink::new(uri)));
    }
    if sinks.serve {
        // A busy port shows only in a background log line: check it here.
        drop(
            std::net::TcpListener::bind(("127.0.0.1", SERVE_PORT)).map_err(|e| {
                RerunError(format!("--rerun-serve: port {SERVE_PORT} is busy: {e}"))
            })?,
        );
        let sink =
            rerun::grpc_server::GrpcServerSink::new("127.0.0.1", SERVE_PORT, Default::default())
                .map_err(|e| {
                    RerunError(format!("--rerun-serve: cannot start the gRPC server: {e}"))
                })?;
        list.push(Box::new(sink));
        tracing::info!(
            "rerun: serving gRPC at rerun+http://127.0.0.1:{SERVE_PORT}/proxy (rerun --connect)"
        );
    }
    rerun::RecordingStreamBuilder::new("cabletwin")
        .with_blueprint(blueprint())
        .set_sinks(list)
        .map_err(|e| RerunError(format!("rerun: {e}")))
}

fn v(p: [f64; 3]) -> [f32; 3] {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

fn force_color(f: f64, min: f64, max: f64) -> Color {
    let t = ((f - min) / (max - min).max(1e-9)).clamp(0.0, 1.0);
    Color::from_rgb((255.0 * t) as u8, 64, (255.0 * (1.0 - t)) as u8)
}

fn logger(rec: RecordingStream, rx: Receiver<RerunMsg>, cfg: &Config) {
    if let Err(e) = log_static(&rec, cfg) {
        tracing::warn!("rerun: {e}");
    }
    let mut failures = 0u64;
    for msg in rx.iter() {
        let r = match msg {
            RerunMsg::Sample(s) => log_sample(&rec, cfg, &s),
            RerunMsg::Path { id, points } => rec.log(
                "world/planned_path",
                &LineStrips3D::new([points.iter().map(|p| v(*p)).collect::<Vec<_>>()])
                    .with_labels([format!("goal {id}")])
                    .with_colors([Color::from_rgb(0, 200, 0)]),
            ),
            RerunMsg::Finish => break,
        };
        if let Err(e) = r {
            failures += 1;
            if failures == 1 {
                tracing::warn!("rerun: {e}");
            }
        }
    }
    if let Err(e) = rec.flush_blocking() {
        tracing::warn!("rerun: flush: {e}");
    }
    drop(rec);
    tracing::info!("rerun: recording finished");
}

fn log_static(rec: &RecordingStream, cfg: &Config) -> rerun::RecordingStreamResult<()> {
    rec.log_static(
        "world/pulleys",
        &Points3D::new(cfg.pulleys.iter().map(|p| v(*p)))
            .with_radii([0.03])
            .with_labels(["pulley 1", "pulley 2", "pulley 3"])
            .with_colors([Color::from_rgb(200, 200, 200)]),
    )?;
    rec.log_static(
        "world/trackers",
        &Points3D::new(cfg.trackers.iter().map(|p| v(*p)))
            .with_radii([0.03])
            .with_colors([Color::from_rgb(255, 200, 0)]),
    )?;
    for (path, names) in [
        ("plots/pendulum/theta", "θ"),
        ("plots/pendulum/phi", "φ"),
        ("plots/forces/f1", "F1"),
        ("plots/forces/f2", "F2"),
        ("plots/forces/f3", "F3"),
        ("plots/tracking_error/x", "e_x"),
        ("plots/tracking_error/y", "e_y"),
        ("plots/tracking_error/z", "e_z"),
        ("plots/tracking_error/norm", "|e|"),
        ("plots/saturated", "saturated"),
    ] {
        rec.log_static(path, &SeriesLines::new().with_names([names]))?;
    }
    Ok(())
}

fn log_sample(
    rec: &RecordingStream,
    cfg: &Config,
    s: &Snapshot,
) -> rerun::RecordingStreamResult<()> {
    rec.set_duration_secs("sim_time", s.time);
    let cp = v(s.connection_point);
    let colors: Vec<Color> = s
        .cable_forces
        .iter()
        .map(|f| force_color(*f, cfg.force_min, cfg.force_max))
        .collect();
    rec.log(
        "world/cables",
        &LineStrips3D::new(cfg.pulleys.iter().map(|p| vec![v(*p), cp]))
            .with_colors(colors)
            .with_radii([0.004]),
    )?;
    rec.log(
        "world/connection_point",
        &Points3D::new([cp]).with_radii([0.02]),
    )?;
    rec.log("world/rod", &LineStrips3D::new([vec![cp, v(s.reflector)]]))?;
    rec.log(
        "world/reflector",
        &Points3D::new([v(s.reflector)])
            .with_radii([0.015])
            .with_colors([Color::from_rgb(255, 80, 80)]),
    )?;
    if let Some(t) = s.reflector_true {
        rec.log(
            "world/reflector_true",
            &Points3D::new([v(t)])
                .with_radii([0.01])
                .with_colors([Color::from_rgb(255, 255, 255)]),
        )?;
    }
    rec.log(
        "world/reference",
        &Points3D::new([v(s.reference)])
            .with_radii([0.01])
            .with_colors([Color::from_rgb(0, 255, 0)]),
    )?;
    rec.log(
        "world/beams",
        &LineStrips3D::new(cfg.trackers.iter().map(|p| vec![v(*p), v(s.reflector)]))
            .with_colors([Color::from_rgb(255, 200, 0)])
            .with_radii([0.001]),
    )?;
    rec.log("plots/pendulum/theta", &Scalars::single(s.pendulum.theta))?;
    rec.log("plots/pendulum/phi", &Scalars::single(s.pendulum.phi))?;
    for (i, f) in s.cable_forces.iter().enumerate() {
        rec.log(format!("plots/forces/f{}", i + 1), &Scalars::single(*f))?;
    }
    let e = s.tracking_error;
    rec.log("plots/tracking_error/x", &Scalars::single(e[0]))?;
    rec.log("plots/tracking_error/y", &Scalars::single(e[1]))?;
    rec.log("plots/tracking_error/z", &Scalars::single(e[2]))?;
    rec.log(
        "plots/tracking_error/norm",
        &Scalars::single((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()),
    )?;
    rec.log(
        "plots/saturated",
        &Scalars::single(if s.saturated { 1.0 } else { 0.0 }),
    )?;
    Ok(())
}
