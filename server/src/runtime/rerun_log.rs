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
//! | `world/beams` | LineStrips3D | tracker → reflector beams: only trackers with a beam, red when refused as an outlier |
//! | `world/payloads` | Boxes3D | the resting payloads, named (updated at each grip and release) |
//! | `world/payload_held` | Boxes3D | the held payload, at the reflector (cleared when none) |
//! | `plots/pendulum/{theta,phi}` | Scalars | pendulum angles, rad |
//! | `plots/forces/{f1,f2,f3}` | Scalars | commanded cable forces, N |
//! | `plots/tracking_error/{x,y,z,norm}` | Scalars | reference − reflector, m |
//! | `plots/saturated` | Scalars | 1 when a force hit a limit |
//! | `plots/sensors/degraded` | Scalars | 1 when the estimate runs on fewer sensors than all |
//! | `plots/model/{cables_m,trackers_m}` | Scalars | the model's fidelity: what the encoders and trackers read minus what the model predicts, RMS over the last second, m (while judged) |
//! | `plots/model/inconsistent` | Scalars | 1 when that is beyond the sensors' noise (calibrate) |
//! | `world/preview_path` | LineStrips3D | the predicted reflector path of the last preview (a ghost) |
//! | `world/calibration/{planned,measured}` | Points3D | a calibration's rest poses as planned, and where the fit puts the reflector at each |

use std::path::PathBuf;
use std::thread::JoinHandle;

use cabletwin_core::estimator::SensorState;
use crossbeam_channel::{Receiver, Sender};
use rerun::{Color, LineStrips3D, Points3D, RecordingStream, Scalars, SeriesLines};

use crate::model::Config;
use crate::runtime::snapshot::Snapshot;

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
    /// A preview's predicted reflector path (`POST /api/goals/preview`),
    /// drawn as a ghost beside the planned one.
    Preview {
        /// Points of the predicted (true, simulated) reflector path.
        points: Vec<[f64; 3]>,
    },
    /// A calibration's rest poses: the planned ones (at its start), and
    /// where the reflector rested at each (the fit's, once it succeeded).
    CalibrationPoses {
        /// Calibration id.
        id: u64,
        /// The planned poses.
        planned: Vec<[f64; 3]>,
        /// Where it rested at each pose and after each swing (empty until
        /// the fit).
        measured: Vec<[f64; 3]>,
    },
    /// The cell's payloads changed (and at start): `(name, position, held)`.
    Payloads(Vec<(String, [f64; 3], bool)>),
    /// Finish the recording and end the thread.
    Finish,
}

/// Half the edge of a payload's box in the scene, m.
const PAYLOAD_HALF: f32 = 0.015;
const PAYLOAD_COLOR: (u8, u8, u8) = (190, 120, 60);

/// Where the recording goes (any combination).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RerunSinks {
    /// `--rerun-save FILE.rrd`.
    pub save: Option<PathBuf>,
    /// `--rerun-connect URL` (a viewer's gRPC proxy URL).
    pub connect: Option<String>,
    /// `--rerun-serve`: host a gRPC server viewers connect to, and the web
    /// viewer, on these ports.
    pub serve: Option<ServePorts>,
}

/// The ports of `--rerun-serve` (0: any free port; the bound ones are
/// printed and reported in `GET /api/health`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServePorts {
    /// The gRPC server viewers connect to (`--rerun-grpc-port`).
    pub grpc: u16,
    /// The built-in web viewer (`--rerun-web-port`).
    pub web: u16,
}

impl RerunSinks {
    /// No sink at all.
    pub fn is_off(&self) -> bool {
        self.save.is_none() && self.connect.is_none() && self.serve.is_none()
    }
}

/// Default port of the gRPC server of `--rerun-serve` (Rerun's own default).
pub const GRPC_PORT: u16 = 9876;

/// Default port of the web viewer of `--rerun-serve` (the viewer is built
/// into the binary: no network needed).
pub const WEB_VIEWER_PORT: u16 = 9090;

/// A running logger.
pub struct RerunLogger {
    /// Feed it here.
    pub tx: Sender<RerunMsg>,
    /// The web viewer's page, connected to the gRPC server (`--rerun-serve`).
    pub web_url: Option<String>,
    /// The gRPC server's proxy URL viewers connect to (`--rerun-serve`).
    pub grpc_url: Option<String>,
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
    let (rec, grpc_url) = open(sinks, cfg)?;
    let (web, web_url) = match (sinks.serve, &grpc_url) {
        (Some(ports), Some(proxy)) => {
            let (w, url) = web_viewer(ports.web, proxy)?;
            (Some(w), Some(url))
        }
        _ => (None, None),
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
        grpc_url,
        handle,
        _web: web,
    })
}

/// The viewer's layout, made active when a viewer opens the stream or the
/// recording: the 3-D scene large on the left, with an orbit camera that
/// frames the cell ([`cell_camera`]), and the pendulum angles, cable forces
/// and tracking errors stacked on the right.
///
/// Written out as the blueprint archetypes themselves: the SDK's `Blueprint`
/// builder (0.36) has no setter for a 3-D view's eye, and without one the
/// viewer opens far out with the robot small in the middle.
fn send_blueprint(rec: &RecordingStream, cfg: &Config) -> rerun::RecordingStreamResult<()> {
    use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg, RecordingId};
    use rerun::external::re_sdk_types::blueprint::archetypes::{
        ContainerBlueprint, EyeControls3D, ViewBlueprint, ViewContents, ViewportBlueprint,
    };
    use rerun::external::re_sdk_types::blueprint::components::{
        ColumnShare, ContainerKind, IncludedContent, QueryExpression, RootContainer, ViewClass,
    };
    use rerun::external::uuid::Uuid;

    let (bp, storage) = rerun::RecordingStreamBuilder::new("cabletwin")
        .recording_id(RecordingId::random())
        .blueprint()
        .memory()?;
    bp.set_time_sequence("blueprint", 0);
    // Fixed ids: one layout, the same in every recording.
    let id = |n: u128| Uuid::from_u128(0xc0ab_1e00_0000_0000_0000_0000_0000_0000 | n);
    let view =
        |n: u128, class: &str, name: &str, origin: &str| -> rerun::RecordingStreamResult<String> {
            let path = format!("view/{}", id(n));
            bp.log(
                format!("{path}/ViewContents"),
                &ViewContents::new([QueryExpression("$origin/**".into())]),
            )?;
            bp.log(
                path.as_str(),
                &ViewBlueprint::new(ViewClass(class.into()))
                    .with_display_name(rerun::components::Name(name.into()))
                    .with_space_origin(origin.to_string()),
            )?;
            Ok(path)
        };
    let scene = view(1, "3D", "robot", "/world")?;
    let (eye, target) = cell_camera(cfg);
    bp.log(
        format!("{scene}/EyeControls3D"),
        &EyeControls3D::new()
            .with_position(eye)
            .with_look_target(target)
            .with_eye_up([0.0, 0.0, 1.0]),
    )?;
    let plots = [
        view(2, "TimeSeries", "pendulum angles [rad]", "/plots/pendulum")?,
        view(3, "TimeSeries", "cable forces [N]", "/plots/forces")?,
        view(
            4,
            "TimeSeries",
            "tracking error [m]",
            "/plots/tracking_error",
        )?,
    ];
    let (column, root) = (id(10), id(11));
    bp.log(
        format!("container/{column}"),
        &ContainerBlueprint::new(ContainerKind::Vertical)
            .with_contents(plots.iter().map(|p| IncludedContent(p.as_str().into()))),
    )?;
    bp.log(
        format!("container/{root}"),
        &ContainerBlueprint::new(ContainerKind::Horizontal)
            .with_contents([
                IncludedContent(scene.as_str().into()),
                IncludedContent(format!("container/{column}").into()),
            ])
            .with_col_shares([ColumnShare(0.6.into()), ColumnShare(0.4.into())]),
    )?;
    bp.log(
        "viewport",
        &ViewportBlueprint::new().with_root_container(RootContainer(root.into())),
    )?;
    let msgs = storage.take();
    let Some(LogMsg::SetStoreInfo(info)) = msgs.first() else {
        return Ok(());
    };
    let blueprint_id = info.info.store_id.clone();
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

/// The eye and look target of the 3-D view: looking at the middle of the
/// cell (pulleys, trackers and the start pose) from the front, a little
/// above, far enough out that the whole cell fits the view.
pub fn cell_camera(cfg: &Config) -> ([f32; 3], [f32; 3]) {
    let points: Vec<[f64; 3]> = cfg
        .pulleys
        .iter()
        .chain(cfg.trackers.iter())
        .copied()
        .chain([cfg.start, cfg.start_reflector().into()])
        .collect();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let center = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let radius = points
        .iter()
        .map(|p| {
            (0..3)
                .map(|k| (p[k] - center[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
        .max(0.1);
    // From the front (-y), a little to the side and above; 2.2 radii out
    // fits the cell in the viewer's default field of view.
    let dir: [f64; 3] = [0.45, -0.8, 0.4];
    let norm = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
    let eye = [0, 1, 2].map(|k| center[k] + 2.2 * radius * dir[k] / norm);
    (v(eye), v(center))
}

/// The plots' series: entity path, legend name and colour. Distinct colours
/// within each plot.
const SERIES: [(&str, &str, [u8; 3]); 13] = [
    ("plots/pendulum/theta", "θ", [31, 119, 180]),
    ("plots/pendulum/phi", "φ", [255, 127, 14]),
    ("plots/forces/f1", "F1", [214, 39, 40]),
    ("plots/forces/f2", "F2", [44, 160, 44]),
    ("plots/forces/f3", "F3", [31, 119, 180]),
    ("plots/tracking_error/x", "e_x", [214, 39, 40]),
    ("plots/tracking_error/y", "e_y", [44, 160, 44]),
    ("plots/tracking_error/z", "e_z", [31, 119, 180]),
    ("plots/tracking_error/norm", "|e|", [127, 127, 127]),
    ("plots/saturated", "saturated", [148, 103, 189]),
    ("plots/model/cables_m", "encoders − model", [214, 39, 40]),
    ("plots/model/trackers_m", "trackers − model", [31, 119, 180]),
    ("plots/model/inconsistent", "inconsistent", [255, 0, 0]),
];

/// Hosts the web viewer on 127.0.0.1:`port` (0: any free port), pointed at
/// the gRPC server's `proxy` URL; returns it and the page's URL.
fn web_viewer(
    port: u16,
    proxy: &str,
) -> Result<(re_web_viewer_server::WebViewerServer, String), RerunError> {
    let server = rerun::web_viewer::WebViewerConfig {
        bind_ip: "127.0.0.1".into(),
        web_port: re_web_viewer_server::WebViewerServerPort(port),
        connect_to: vec![proxy.to_string()],
        open_browser: false,
        ..Default::default()
    }
    .host_web_viewer()
    .map_err(|e| {
        RerunError(format!(
            "--rerun-web-port {port}: cannot host the Rerun web viewer: {e}"
        ))
    })?;
    // The viewer's own encoding of its `url` argument (re_sdk's web_viewer).
    let url = format!(
        "{}/?url={}",
        server.server_url(),
        percent_encoding::utf8_percent_encode(proxy, percent_encoding::NON_ALPHANUMERIC)
    );
    println!("rerun web viewer at {url}");
    tracing::info!("rerun: web viewer at {url}");
    Ok((server, url))
}

/// A port for the gRPC server: `port` if it is free, any free one for 0.
/// The gRPC sink binds on its own thread and reports a busy port only in a
/// log line, so the port is tried here first (and named in the error).
fn grpc_port(port: u16) -> Result<u16, RerunError> {
    let probe = std::net::TcpListener::bind(("127.0.0.1", port)).map_err(|e| {
        RerunError(format!(
            "--rerun-grpc-port {port}: the port is busy ({e}); pick another, or 0 for any free one"
        ))
    })?;
    probe
        .local_addr()
        .map(|a| a.port())
        .map_err(|e| RerunError(format!("--rerun-grpc-port {port}: {e}")))
}

/// Opens the recording on its sinks; returns it and, with `--rerun-serve`,
/// the bound gRPC server's proxy URL.
fn open(sinks: &RerunSinks, cfg: &Config) -> Result<(RecordingStream, Option<String>), RerunError> {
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
    let mut grpc_url = None;
    if let Some(ports) = sinks.serve {
        let port = grpc_port(ports.grpc)?;
        let sink = rerun::grpc_server::GrpcServerSink::new("127.0.0.1", port, Default::default())
            .map_err(|e| {
            RerunError(format!(
                "--rerun-serve: cannot start the gRPC server on port {port}: {e}"
            ))
        })?;
        list.push(Box::new(sink));
        let url = format!("rerun+http://127.0.0.1:{port}/proxy");
        println!("rerun gRPC at {url}");
        tracing::info!("rerun: serving gRPC at {url} (rerun --connect {url})");
        grpc_url = Some(url);
    }
    let rec = rerun::RecordingStreamBuilder::new("cabletwin")
        .set_sinks(list)
        .map_err(|e| RerunError(format!("rerun: {e}")))?;
    send_blueprint(&rec, cfg).map_err(|e| RerunError(format!("rerun: the layout: {e}")))?;
    Ok((rec, grpc_url))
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
    // The held payload's name, drawn at the reflector with each sample.
    let mut held: Option<String> = None;
    for msg in rx.iter() {
        let r = match msg {
            RerunMsg::Sample(s) => log_sample(&rec, cfg, &s).and_then(|()| match &held {
                Some(name) => rec.log(
                    "world/payload_held",
                    &payload_boxes([(name.as_str(), s.reflector)]),
                ),
                None => Ok(()),
            }),
            RerunMsg::Payloads(marks) => {
                let was_held = held.is_some();
                held = marks.iter().find(|m| m.2).map(|m| m.0.clone());
                let resting = marks.iter().filter(|m| !m.2).map(|m| (m.0.as_str(), m.1));
                rec.log("world/payloads", &payload_boxes(resting))
                    .and_then(|()| {
                        if was_held && held.is_none() {
                            rec.log("world/payload_held", &rerun::Clear::flat())
                        } else {
                            Ok(())
                        }
                    })
            }
            RerunMsg::Path { id, points } => rec.log(
                "world/planned_path",
                &LineStrips3D::new([points.iter().map(|p| v(*p)).collect::<Vec<_>>()])
                    .with_labels([format!("goal {id}")])
                    .with_colors([Color::from_rgb(0, 200, 0)]),
            ),
            RerunMsg::Preview { points } => rec.log(
                "world/preview_path",
                &LineStrips3D::new([points.iter().map(|p| v(*p)).collect::<Vec<_>>()])
                    .with_labels(["preview"])
                    .with_colors([Color::from_unmultiplied_rgba(170, 120, 255, 140)]),
            ),
            RerunMsg::CalibrationPoses {
                id,
                planned,
                measured,
            } => rec
                .log(
                    "world/calibration/planned",
                    &Points3D::new(planned.iter().map(|p| v(*p)))
                        .with_radii([0.012])
                        .with_colors([Color::from_unmultiplied_rgba(120, 120, 120, 160)])
                        .with_labels(
                            (1..=planned.len()).map(|k| format!("calibration {id} pose {k}")),
                        ),
                )
                .and_then(|()| {
                    rec.log(
                        "world/calibration/measured",
                        &Points3D::new(measured.iter().map(|p| v(*p)))
                            .with_radii([0.008])
                            .with_colors([Color::from_rgb(230, 160, 0)]),
                    )
                }),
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

/// Payloads as small named boxes around the point where they are gripped.
fn payload_boxes<'a>(items: impl IntoIterator<Item = (&'a str, [f64; 3])>) -> rerun::Boxes3D {
    let (names, centres): (Vec<&str>, Vec<[f32; 3]>) =
        items.into_iter().map(|(n, p)| (n, v(p))).unzip();
    let n = centres.len();
    let (r, g, b) = PAYLOAD_COLOR;
    rerun::Boxes3D::from_centers_and_half_sizes(centres, vec![[PAYLOAD_HALF; 3]; n])
        .with_labels(names)
        .with_colors([Color::from_rgb(r, g, b)])
        .with_fill_mode(rerun::FillMode::Solid)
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
    for (path, name, [r, g, b]) in SERIES {
        rec.log_static(
            path,
            &SeriesLines::new()
                .with_names([name])
                .with_colors([Color::from_rgb(r, g, b)]),
        )?;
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
    // A beam per tracker that has one: yellow when used, red when its
    // reading was refused; none while it has no beam.
    let (beams, colors): (Vec<Vec<[f32; 3]>>, Vec<Color>) = cfg
        .trackers
        .iter()
        .zip(s.sensors.trackers)
        .filter(|(_, st)| *st != SensorState::NoBeam)
        .map(|(p, st)| {
            let c = if st == SensorState::Rejected {
                Color::from_rgb(230, 40, 40)
            } else {
                Color::from_rgb(255, 200, 0)
            };
            (vec![v(*p), v(s.reflector)], c)
        })
        .unzip();
    rec.log(
        "world/beams",
        &LineStrips3D::new(beams)
            .with_colors(colors)
            .with_radii([0.001]),
    )?;
    rec.log(
        "plots/sensors/degraded",
        &Scalars::single(if s.sensors.degraded { 1.0 } else { 0.0 }),
    )?;
    let r = &s.model_residual;
    if r.consistent.is_some() {
        rec.log("plots/model/cables_m", &Scalars::single(r.cables_m))?;
        rec.log("plots/model/trackers_m", &Scalars::single(r.trackers_m))?;
        rec.log(
            "plots/model/inconsistent",
            &Scalars::single(if r.consistent == Some(false) {
                1.0
            } else {
                0.0
            }),
        )?;
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_in_one_plot_have_distinct_colours() {
        for (i, (a, _, ca)) in SERIES.iter().enumerate() {
            for (b, _, cb) in &SERIES[i + 1..] {
                let same_plot = a.rsplit_once('/').map(|p| p.0) == b.rsplit_once('/').map(|p| p.0);
                assert!(!(same_plot && ca == cb), "{a} and {b} share a colour");
            }
        }
    }

    #[test]
    fn camera_sees_the_whole_cell_from_outside_it() {
        let wide = Config {
            pulleys: [[0.0, 3.0, 4.0], [-2.6, -1.5, 4.0], [2.6, -1.5, 4.0]],
            ..Config::default()
        };
        for cfg in [Config::default(), wide] {
            let (eye, target) = cell_camera(&cfg);
            let d =
                |p: [f64; 3]| ((0..3).map(|k| (p[k] - eye[k] as f64).powi(2)).sum::<f64>()).sqrt();
            let to_target = d(target.map(f64::from));
            // Every pulley and tracker lies in front of the eye, inside a
            // cone of 30° half-angle about the view direction.
            let fwd = [0, 1, 2].map(|k| (target[k] - eye[k]) as f64 / to_target);
            for p in cfg.pulleys.iter().chain(cfg.trackers.iter()) {
                let rel = [0, 1, 2].map(|k| p[k] - eye[k] as f64);
                let along: f64 = (0..3).map(|k| rel[k] * fwd[k]).sum();
                let angle = (along / d(*p)).acos().to_degrees();
                assert!(along > 0.0 && angle < 30.0, "{p:?} at {angle:.1}°");
            }
            // And the robot is not tiny: the eye is within 4 cell radii.
            let radius = cfg
                .pulleys
                .iter()
                .map(|p| {
                    ((0..3)
                        .map(|k| (p[k] - target[k] as f64).powi(2))
                        .sum::<f64>())
                    .sqrt()
                })
                .fold(0.0, f64::max);
            assert!(to_target < 4.0 * radius, "{to_target} vs {radius}");
        }
    }
}
