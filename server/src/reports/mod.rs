//! `cabletwin experiment NAME`: the experiments of `docs/experiments.md`, run in
//! simulated time as fast as the CPU allows.
//!
//! The closed loop and the figures are computed in
//! [`cabletwin_core::experiments::scenario`]; this module picks the runs, spreads
//! independent ones over all cores (rayon) with a progress bar on a terminal
//! (indicatif hides it when stderr is piped), prints a table or one JSON
//! object, and writes plots and recordings under `--out`.
//!
//! | experiment | what it measures |
//! | --- | --- |
//! | `headline` | 0.4 m along +x in 5 s: tracking, static error, residual swing |
//! | `fast` | the same move in 2 s |
//! | `robustness` | the paper's tables 1-4: model masses varied, excitation near resonance |
//! | `pickplace` | every payload of the cell picked, set down 120° round and back |
//! | `compare` | `headline` (or `--scenario fast|pickplace`) for every controller, side by side |
//! | `throughput` | closed-loop ticks per second on one thread |
//! | `faults` | the headline move under lost beams, an outlier, a stuck encoder, lost frames |
//! | `preview` | the preview of a move beside the run that follows, per controller |
//! | `min_time` | the pickplace job's legs and 50 random moves planned at minimum time, for the reference solver |
//! | `online_calibration` | the on-line calibration through goals: a correct cell for 10 minutes with faults, each pulley moved 0.5 mm |
//! | `calibration` | a model off its plant calibrated on every robot: the errors left, the `fast` move before, after and on the true model |

pub mod calibration;
mod faults;
mod online;
mod plots;
mod preview;

use cabletwin_core::ControllerKind;
use std::path::{Path, PathBuf};
use std::time::Instant;

use cabletwin_core::calibration::CalibrationError;
use cabletwin_core::closed_loop::Tick;
use cabletwin_core::config::{Config, ConfigError};
use cabletwin_core::control::{ControlError, Controller};
use cabletwin_core::experiments::pickplace::PickPlaceReport;
use cabletwin_core::experiments::scenario::{
    self, AxisRmse, MassVariation, MoveMetrics, MoveScenario, ScenarioError, EXCITATION_FACTORS,
    MASS_FACTORS,
};
use cabletwin_core::planning::settle::Settle;
use indicatif::{ProgressBar, ProgressStyle};
use plots::PlotError;
use rayon::prelude::*;
use serde_json::json;

/// An experiment of docs/experiments.md, with its own arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Experiment {
    /// 0.4 m along +x in 5 s.
    Headline,
    /// The same move in 2 s.
    Fast,
    /// The paper's tables 1-4.
    Robustness,
    /// Every payload of the cell picked, set down 120° round and back.
    Pickplace,
    /// A scenario for every controller, side by side.
    Compare(CompareScenario),
    /// Closed-loop ticks per second on one thread.
    Throughput,
    /// The preview of a move beside the run that follows.
    Preview,
    /// The headline move under each fault.
    Faults,
    /// A calibration on every robot and model error, with this many poses,
    /// over this many noise seeds.
    Calibration(usize, usize),
    /// The job's legs and random moves planned at minimum time.
    MinTime,
    /// The on-line calibration through goals, a pulley moved.
    OnlineCalibration,
}

impl Experiment {
    /// The experiment's name on the command line and in its output.
    pub fn name(self) -> &'static str {
        match self {
            Self::Headline => "headline",
            Self::Fast => "fast",
            Self::Robustness => "robustness",
            Self::Pickplace => "pickplace",
            Self::Compare(_) => "compare",
            Self::Throughput => "throughput",
            Self::Preview => "preview",
            Self::Faults => "faults",
            Self::Calibration(..) => "calibration",
            Self::MinTime => "min_time",
            Self::OnlineCalibration => "online_calibration",
        }
    }
}

/// What `compare` runs for every controller (`--scenario`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum CompareScenario {
    /// The `headline` move.
    #[default]
    Headline,
    /// The `fast` move.
    Fast,
    /// The `pickplace` job.
    Pickplace,
}

/// Options of `cabletwin experiment`.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// The robot.
    pub config: Config,
    /// Controller override (`--controller`; not for `compare`).
    pub controller: Option<ControllerKind>,
    /// Where plots and recordings go (`--out`).
    pub out: Option<PathBuf>,
    /// The robot's name where it came from `--config` (the file's stem);
    /// `None`: the built-in robot. `calibration` runs this robot only
    /// where it is given, every robot otherwise.
    pub config_name: Option<String>,
    /// The goals' swing tolerance, rad (`pickplace --swing-tolerance`);
    /// `None`: the goals' default.
    pub swing_tolerance: Option<f64>,
}

/// What an experiment produced.
#[derive(Debug, Clone)]
pub struct Report {
    /// The printed table.
    pub table: String,
    /// The `--json` object.
    pub json: serde_json::Value,
}

/// Why an experiment did not run.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A bad option or argument.
    #[error("experiment `{name}`: {message}")]
    BadArgument {
        /// The experiment.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// `--out` names a folder that cannot be made.
    #[error("--out {}: {cause}", dir.display())]
    Out {
        /// The folder.
        dir: PathBuf,
        /// Why it cannot be made.
        cause: std::io::Error,
    },
    /// The experiment failed.
    #[error("experiment `{name}`: {cause}")]
    Failed {
        /// The experiment.
        name: String,
        /// What went wrong.
        cause: RunError,
    },
}

/// Why a run of an experiment, or the writing of its outputs, failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The controller of the config cannot be built.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The closed loop or the experiment's plan failed.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The calibration of the experiment failed to run (not a calibration
    /// that ended aborted: that is a row of the report).
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// The config (the experiment's case of it) is not valid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Not one calibration of the experiment succeeded: the first one's reason.
    #[error("no calibration succeeded: {0}")]
    NoneSucceeded(Box<RunError>),
    /// A result could not be put into JSON.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A figure could not be drawn.
    #[error("{}: {cause}", path.display())]
    Plot {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        cause: PlotError,
    },
    /// An output file could not be written.
    #[error("{}: {cause}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        cause: std::io::Error,
    },
}

fn failed(name: &str, e: impl Into<RunError>) -> ReportError {
    ReportError::Failed {
        name: name.to_string(),
        cause: e.into(),
    }
}

fn bad(name: &str, message: impl Into<String>) -> ReportError {
    ReportError::BadArgument {
        name: name.to_string(),
        message: message.into(),
    }
}

/// Runs experiment `which`.
pub fn run(which: Experiment, opts: &ReportOptions) -> Result<Report, ReportError> {
    let name = which.name();
    let mut cfg = opts.config.clone();
    if let Some(c) = opts.controller {
        if let Experiment::Compare(_) = which {
            return Err(bad(
                name,
                "compare runs every controller; --controller picks one for the other experiments",
            ));
        }
        // The config's gains drive the chosen controller (they are one set
        // for all controllers; `mass_adaptation_s = 0` in the config holds
        // for `--controller flat` too).
        cfg = cfg.with_controller(c);
    }
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir).map_err(|cause| ReportError::Out {
            dir: dir.clone(),
            cause,
        })?;
    }
    let out = opts.out.as_deref();
    match which {
        Experiment::Headline => single_move(name, &cfg, &MoveScenario::headline(), out),
        Experiment::Fast => single_move(name, &cfg, &MoveScenario::fast(), out),
        Experiment::Robustness => robustness(&cfg, out),
        Experiment::Pickplace => pickplace(&cfg, opts.swing_tolerance),
        Experiment::Compare(CompareScenario::Headline) => {
            compare(&cfg, "headline", &MoveScenario::headline(), out)
        }
        Experiment::Compare(CompareScenario::Fast) => {
            compare(&cfg, "fast", &MoveScenario::fast(), out)
        }
        Experiment::Compare(CompareScenario::Pickplace) => compare_pickplace(&cfg),
        Experiment::Throughput => throughput(&cfg),
        Experiment::Preview => preview::preview(&cfg, &chosen(opts, preview::CONTROLLERS)),
        Experiment::Faults => faults::faults(&cfg, &chosen(opts, faults::CONTROLLERS)),
        Experiment::Calibration(poses, seeds) => {
            calibration::calibration(&cfg, opts.config_name.as_deref(), poses, seeds)
        }
        Experiment::MinTime => min_time(&cfg, opts.config_name.as_deref()),
        Experiment::OnlineCalibration => online::online(&cfg),
    }
}

/// The controller of `--controller`, or the experiment's own set.
fn chosen(opts: &ReportOptions, default: [ControllerKind; 2]) -> Vec<ControllerKind> {
    match opts.controller {
        Some(c) => vec![c],
        None => default.to_vec(),
    }
}

/// One recorded move: metrics and the ticks, decimated for plots.
struct MoveRun {
    metrics: MoveMetrics,
    ticks: Vec<Tick>,
}

fn run_one_move(cfg: &Config, sc: &MoveScenario, keep_every: usize) -> Result<MoveRun, RunError> {
    let ctrl = Controller::new(cfg)?;
    let mut ticks = Vec::new();
    let mut k = 0usize;
    let metrics = scenario::run_move(cfg, ctrl, sc, |t| {
        if k.is_multiple_of(keep_every) {
            ticks.push(*t);
        }
        k += 1;
    })?;
    Ok(MoveRun { metrics, ticks })
}

fn fmt_opt(v: Option<f64>, scale: f64, unit: &str) -> String {
    v.map_or_else(
        || "never".to_string(),
        |x| format!("{:.3} {unit}", x * scale),
    )
}

fn metric_rows(m: &MoveMetrics) -> Vec<(&'static str, String)> {
    vec![
        (
            "max_tracking_error_m",
            format!("{:.3} mm", m.max_tracking_error_m * 1e3),
        ),
        ("static_rmse_m", format!("{:.2} µm", m.static_rmse_m * 1e6)),
        (
            "static_rmse_measured_m",
            format!("{:.2} µm", m.static_rmse_measured_m * 1e6),
        ),
        (
            "residual_swing_rad",
            format!("{:.3} mrad", m.residual_swing_rad * 1e3),
        ),
        ("settling_time_s", fmt_opt(m.settling_time_s, 1.0, "s")),
        ("min_cable_force_n", format!("{:.3} N", m.min_cable_force_n)),
        ("max_cable_force_n", format!("{:.3} N", m.max_cable_force_n)),
        ("saturated_ticks", m.saturated_ticks.to_string()),
    ]
}

fn header(name: &str, cfg: &Config) -> String {
    format!(
        "experiment {name}: controller {}, disturbance {}, m1 {} kg, m2 {} kg, l {} m, {} Hz\n",
        cfg.controller,
        cfg.disturbance.name(),
        cfg.m1,
        cfg.m2,
        cfg.l,
        cfg.control_rate_hz
    )
}

fn single_move(
    name: &str,
    cfg: &Config,
    sc: &MoveScenario,
    out: Option<&Path>,
) -> Result<Report, ReportError> {
    let run = run_one_move(cfg, sc, 5).map_err(|e| failed(name, e))?;
    let mut table = header(name, cfg);
    for (k, v) in metric_rows(&run.metrics) {
        table += &format!("  {k:<24} {v:>14}\n");
    }
    if let Some(dir) = out {
        let files = write_move_outputs(dir, name, &run.ticks).map_err(|e| failed(name, e))?;
        table += &format!("  wrote {}\n", files.join(", "));
    }
    let mut json = serde_json::to_value(run.metrics).map_err(|e| failed(name, e))?;
    json["controller"] = json!(cfg.controller);
    json["disturbance"] = json!(cfg.disturbance.name());
    Ok(Report { table, json })
}

fn write_move_outputs(dir: &Path, name: &str, ticks: &[Tick]) -> Result<Vec<String>, RunError> {
    let svg = dir.join(format!("{name}.svg"));
    plots::move_figure(&svg, name, ticks).map_err(|cause| RunError::Plot {
        path: svg.clone(),
        cause,
    })?;
    let csv = dir.join(format!("{name}.csv"));
    let mut text = String::from("time,ref_x,ref_y,ref_z,refl_x,refl_y,refl_z,meas_x,meas_y,meas_z,cp_x,cp_y,cp_z,theta,phi,f1,f2,f3,saturated\n");
    for t in ticks {
        let v: Vec<String> = [t.time]
            .iter()
            .chain(&t.reference)
            .chain(&t.reflector)
            .chain(&t.reflector_measured)
            .chain(&t.connection_point)
            .chain(&t.angles)
            .chain(&t.forces)
            .map(|x| format!("{x:.9}"))
            .collect();
        text += &v.join(",");
        text += &format!(",{}\n", u8::from(t.saturated));
    }
    std::fs::write(&csv, text).map_err(|cause| RunError::Write {
        path: csv.clone(),
        cause,
    })?;
    Ok(vec![svg.display().to_string(), csv.display().to_string()])
}

fn progress(n: usize, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n as u64);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} runs, {elapsed}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// The paper's tables 1-4 (RMSE x, y, z in mm), for the side-by-side print.
const PAPER_T1: [[f64; 3]; 7] = [
    [1.34, 1.84, 1.48],
    [1.05, 1.43, 1.16],
    [1.07, 1.39, 1.23],
    [1.05, 1.32, 0.31],
    [1.00, 1.31, 1.24],
    [1.04, 1.39, 1.28],
    [1.01, 1.25, 1.23],
];
const PAPER_T2: [[f64; 3]; 7] = [
    [1.12, 1.37, 0.44],
    [1.11, 1.36, 1.44],
    [1.23, 1.35, 0.43],
    [1.05, 1.32, 0.31],
    [1.12, 1.34, 0.43],
    [1.12, 1.36, 1.44],
    [1.12, 1.37, 0.45],
];
const PAPER_T3: [[f64; 3]; 7] = [
    [1.12, 1.25, 0.41],
    [0.93, 1.41, 1.18],
    [0.94, 1.41, 1.19],
    [1.05, 1.32, 0.31],
    [0.95, 1.34, 1.19],
    [0.95, 1.42, 1.19],
    [0.95, 1.42, 1.18],
];
const PAPER_T4: [[f64; 3]; 4] = [
    [0.31, 0.65, 0.60],
    [2.32, 41.60, 1.07],
    [2.09, 67.82, 2.94],
    [1.50, 65.54, 3.10],
];

#[derive(Clone, Copy)]
enum Job {
    Mass(MassVariation, f64),
    Excitation(f64),
}

fn robustness(cfg: &Config, out: Option<&Path>) -> Result<Report, ReportError> {
    let name = "robustness";
    let mut jobs = Vec::new();
    for which in [
        MassVariation::M1InD,
        MassVariation::M1InDamping,
        MassVariation::M2InDamping,
    ] {
        for f in MASS_FACTORS {
            jobs.push(Job::Mass(which, f));
        }
    }
    for f in EXCITATION_FACTORS {
        jobs.push(Job::Excitation(f));
    }
    let pb = progress(jobs.len(), "robustness");
    let results: Vec<Result<AxisRmse, ScenarioError>> = jobs
        .par_iter()
        .map(|job| {
            let r = match *job {
                Job::Mass(which, f) => scenario::mass_row(cfg, which, f),
                Job::Excitation(f) => scenario::excitation_row(cfg, f),
            };
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let rows: Vec<AxisRmse> = results
        .into_iter()
        .collect::<Result<_, _>>()
        .map_err(|e| failed(name, e))?;
    let (t1, rest) = rows.split_at(7);
    let (t2, rest) = rest.split_at(7);
    let (t3, t4) = rest.split_at(7);
    let mut table = header(name, cfg);
    for (title, ours, paper, label) in [
        ("Table 1: m1 in D(x)", t1, &PAPER_T1[..], "m1"),
        ("Table 2: m1 in the damping design", t2, &PAPER_T2[..], "m1"),
        ("Table 3: m2 in the damping design", t3, &PAPER_T3[..], "m2"),
        ("Table 4: sinusoid along y at f/f0", t4, &PAPER_T4[..], "f0"),
    ] {
        table += &format!("\n{title} (RMSE, mm; the paper's beside)\n");
        table += &format!(
            "  {:>8} {:>9} {:>9} {:>9}   {:>7} {:>7} {:>7}\n",
            "factor", "x", "y", "z", "paper x", "y", "z"
        );
        for (r, p) in ours.iter().zip(paper) {
            table += &format!(
                "  {:>5.1}·{label} {:>9.3} {:>9.3} {:>9.3}   {:>7.2} {:>7.2} {:>7.2}\n",
                r.factor,
                r.rmse_x_m * 1e3,
                r.rmse_y_m * 1e3,
                r.rmse_z_m * 1e3,
                p[0],
                p[1],
                p[2]
            );
        }
    }
    if let Some(dir) = out {
        let svg = dir.join("robustness.svg");
        plots::robustness_figure(&svg, [t1, t2, t3, t4]).map_err(|cause| {
            failed(
                name,
                RunError::Plot {
                    path: svg.clone(),
                    cause,
                },
            )
        })?;
        table += &format!("\n  wrote {}\n", svg.display());
    }
    let json = json!({
        "controller": cfg.controller,
        "disturbance": cfg.disturbance.name(),
        "tables": {
            "m1_in_D": t1,
            "m1_in_damping": t2,
            "m2_in_damping": t3,
            "excitation": t4,
        }
    });
    Ok(Report { table, json })
}

fn compare(
    cfg: &Config,
    scenario_name: &str,
    sc: &MoveScenario,
    out: Option<&Path>,
) -> Result<Report, ReportError> {
    let name = "compare";
    let controllers = ControllerKind::ALL;
    let pb = progress(controllers.len(), "compare");
    let runs: Vec<Result<MoveRun, RunError>> = controllers
        .par_iter()
        .map(|c| {
            let r = run_one_move(&cfg.with_controller(*c), sc, 5);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let runs: Vec<MoveRun> = runs
        .into_iter()
        .collect::<Result<_, _>>()
        .map_err(|e| failed(name, e))?;
    let mut table = header(name, cfg).replace(&format!("controller {}, ", cfg.controller), "");
    table += &format!("  scenario {scenario_name}\n");
    table += &format!("  {:<24}", "");
    for c in controllers {
        table += &format!(" {c:>14}");
    }
    table += "\n";
    let rows: Vec<Vec<(&str, String)>> = runs.iter().map(|r| metric_rows(&r.metrics)).collect();
    for i in 0..rows[0].len() {
        table += &format!("  {:<24}", rows[0][i].0);
        for r in &rows {
            table += &format!(" {:>14}", r[i].1);
        }
        table += "\n";
    }
    let mut map = serde_json::Map::new();
    for (c, r) in controllers.iter().zip(&runs) {
        map.insert(
            c.to_string(),
            serde_json::to_value(r.metrics).map_err(|e| failed(name, e))?,
        );
    }
    if let Some(dir) = out {
        let svg = dir.join(format!("compare_{scenario_name}.svg"));
        let series: Vec<(&str, &[Tick])> = controllers
            .iter()
            .zip(&runs)
            .map(|(c, r)| (c.name(), &r.ticks[..]))
            .collect();
        plots::compare_figure(&svg, &series).map_err(|cause| {
            failed(
                name,
                RunError::Plot {
                    path: svg.clone(),
                    cause,
                },
            )
        })?;
        table += &format!("  wrote {}\n", svg.display());
    }
    let json = json!({
        "scenario": scenario_name,
        "disturbance": cfg.disturbance.name(),
        "controllers": map,
    });
    Ok(Report { table, json })
}

fn pickplace_rows(r: &PickPlaceReport) -> Vec<(&'static str, String)> {
    vec![
        ("cycles", r.cycles.to_string()),
        ("cycle_time_s", format!("{:.3} s", r.cycle_time_s)),
        ("picks_per_minute", format!("{:.2}", r.picks_per_minute)),
        (
            "max_place_error_m",
            format!("{:.3} mm", r.max_place_error_m * 1e3),
        ),
        (
            "max_release_swing_rad",
            format!("{:.3} mrad", r.max_release_swing_rad * 1e3),
        ),
        (
            "max_tracking_error_m",
            format!("{:.3} mm", r.max_tracking_error_m * 1e3),
        ),
        ("max_cable_force_n", format!("{:.3} N", r.max_cable_force_n)),
        ("saturated_ticks", r.saturated_ticks.to_string()),
    ]
}

fn run_pickplace(cfg: &Config) -> Result<PickPlaceReport, RunError> {
    let ctrl = Controller::new(cfg)?;
    Ok(cabletwin_core::experiments::pickplace::run_pickplace(
        cfg, ctrl,
    )?)
}

fn pickplace(cfg: &Config, swing_tolerance: Option<f64>) -> Result<Report, ReportError> {
    let name = "pickplace";
    let r = match swing_tolerance {
        None => run_pickplace(cfg),
        Some(swing_rad) => Controller::new(cfg)
            .map_err(RunError::from)
            .and_then(|ctrl| {
                let settle = Settle {
                    swing_rad,
                    ..Settle::default()
                };
                Ok(
                    cabletwin_core::experiments::pickplace::run_pickplace_settled(
                        cfg, ctrl, settle,
                    )?,
                )
            }),
    }
    .map_err(|e| failed(name, e))?;
    let mut table = header(name, cfg);
    for (k, v) in pickplace_rows(&r) {
        table += &format!(
            "  {k:<24} {v:>14}
"
        );
    }
    table += "  placements (name, error, swing at release):\n";
    for p in &r.placements {
        table += &format!(
            "    {:<8} {:>9.1} µm {:>9.4} mrad\n",
            p.name,
            p.error * 1e6,
            p.release_swing_rad * 1e3
        );
    }
    let mut json = serde_json::to_value(&r).map_err(|e| failed(name, e))?;
    json["disturbance"] = json!(cfg.disturbance.name());
    if let Some(t) = swing_tolerance {
        json["swing_tolerance_rad"] = json!(t);
    }
    Ok(Report { table, json })
}

fn compare_pickplace(cfg: &Config) -> Result<Report, ReportError> {
    let name = "compare";
    let controllers = ControllerKind::ALL;
    let pb = progress(controllers.len(), "compare pickplace");
    let runs: Vec<Result<PickPlaceReport, RunError>> = controllers
        .par_iter()
        .map(|c| {
            let r = run_pickplace(&cfg.with_controller(*c));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let mut table = header(name, cfg).replace(&format!("controller {}, ", cfg.controller), "");
    table += "  scenario pickplace\n";
    table += &format!("  {:<24}", "");
    for c in controllers {
        table += &format!(" {c:>14}");
    }
    table += "\n";
    let rows: Vec<Option<Vec<(&str, String)>>> = runs
        .iter()
        .map(|r| r.as_ref().ok().map(pickplace_rows))
        .collect();
    // The row labels (a failed run has none of its own).
    let template = pickplace_rows(&PickPlaceReport::new(ControllerKind::default()));
    for (i, (label, _)) in template.iter().enumerate() {
        table += &format!("  {label:<24}");
        for r in &rows {
            let cell = r.as_ref().map_or("failed", |r| r[i].1.as_str());
            table += &format!(" {cell:>14}");
        }
        table += "\n";
    }
    let mut map = serde_json::Map::new();
    for (c, r) in controllers.iter().zip(&runs) {
        let v = match r {
            Ok(r) => serde_json::to_value(r).map_err(|e| failed(name, e))?,
            Err(e) => json!({ "error": e.to_string() }),
        };
        map.insert(c.to_string(), v);
    }
    for (c, r) in controllers.iter().zip(&runs) {
        if let Err(e) = r {
            table += &format!("  {c}: {e}\n");
        }
    }
    let json = json!({
        "scenario": "pickplace",
        "disturbance": cfg.disturbance.name(),
        "controllers": map,
    });
    Ok(Report { table, json })
}

/// `min_time`: every robot's (or `--config`'s) job legs and random moves,
/// planned at minimum time.
fn min_time(cfg: &Config, config_name: Option<&str>) -> Result<Report, ReportError> {
    use cabletwin_core::experiments::min_time as mt;
    let name = "min_time";
    let robots = match config_name {
        Some(n) => vec![(n.to_string(), cfg.clone())],
        None => calibration::robots(),
    };
    let mut table = String::new();
    let mut groups = Vec::new();
    for (robot, rcfg) in &robots {
        let legs: Vec<mt::LegSpec> = mt::pickplace_legs(rcfg)
            .into_iter()
            .chain(mt::random_legs(rcfg))
            .collect();
        let rows: Vec<mt::LegRow> = legs
            .into_par_iter()
            .map(|leg| {
                mt::plan_leg(rcfg, &leg)
                    .map(|p| mt::row(leg.clone(), &p))
                    .map_err(|e| bad(name, format!("{robot}: {}: {e}", leg.name)))
            })
            .collect::<Result<_, _>>()?;
        table += &format!("  robot {robot}: {} legs\n", rows.len());
        for r in &rows {
            table += &format!(
                "    {:<16} {:>7.3} m {:>8.4} s  rise {:.3}\n",
                r.leg.name, r.distance_m, r.duration_s, r.rise
            );
        }
        groups.push(json!({
            "name": robot,
            "robot": mt::RobotModel::of(rcfg),
            "legs": rows,
        }));
    }
    Ok(Report {
        table: header(name, cfg) + &table,
        json: json!({ "seed": mt::SEED, "groups": groups }),
    })
}

fn throughput(cfg: &Config) -> Result<Report, ReportError> {
    let name = "throughput";
    // 60 simulated seconds of the headline scenario: its move, then a hold.
    let base = MoveScenario::headline();
    let sc = MoveScenario {
        hold_after: 60.0 - base.hold_before - base.duration,
        ..base
    };
    // The best of five runs of each, the closed loop's and the bare
    // plant's in turn: the machine's other work only slows a run, and
    // alike for both.
    let mut best = f64::INFINITY;
    let mut bare = 0.0f64;
    let mut ticks = 0u64;
    for _ in 0..5 {
        let ctrl = Controller::new(cfg).map_err(|e| failed(name, e))?;
        let mut n = 0u64;
        let start = Instant::now();
        scenario::run_move(cfg, ctrl, &sc, |_| n += 1).map_err(|e| failed(name, e))?;
        best = best.min(start.elapsed().as_secs_f64());
        ticks = n;
        bare = bare.max(bare_plant_steps_per_second(cfg, ticks));
    }
    let wall = best;
    let tps = ticks as f64 / wall;
    let rtf = 60.0 / wall;
    let ratio = tps / bare;
    let table = header(name, cfg)
        + &format!(
            "  simulated 60 s = {ticks} closed-loop ticks in {wall:.3} s wall on one thread (best of 5)\n  ticks_per_second            {tps:>14.0}\n  realtime_factor             {rtf:>14.1}\n  bare_plant_steps_per_second {bare:>14.0}\n  ratio                       {ratio:>14.3}  (closed-loop tick against a bare 5-DoF RK4 step of the same plant)\n"
        );
    let json = json!({
        "ticks": ticks,
        "wall_seconds": wall,
        "ticks_per_second": tps,
        "realtime_factor": rtf,
        "bare_plant_steps_per_second": bare,
        "ratio": ratio,
        "controller": cfg.controller,
        "disturbance": cfg.disturbance.name(),
    });
    Ok(Report { table, json })
}

/// Steps per second of the bare 5-DoF model (eq. 1-5 integrated by RK4 at
/// the control period, constant forces holding it up: no drives, sensors,
/// estimator or controller), in the same process: what a closed-loop tick
/// is measured against. The best of three runs of `steps` steps each.
fn bare_plant_steps_per_second(cfg: &Config, steps: u64) -> f64 {
    use cabletwin_core::plant::{bare_steps, PendulumParams};
    use nalgebra::Vector3;
    let p = PendulumParams {
        m1: cfg.m1,
        m2: cfg.m2,
        l: cfg.l,
        g: cfg.g,
    };
    let f = Vector3::new(0.01, 0.0, cfg.total_mass() * cfg.g);
    let dt = cfg.dt();
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let mut s = PendulumParams::rest_at(&cfg.start_connection_point());
        s[3] = 0.01;
        let start = Instant::now();
        s = bare_steps(&p, std::hint::black_box(s), &f, dt, steps);
        std::hint::black_box(&s);
        best = best.min(start.elapsed().as_secs_f64());
    }
    steps as f64 / best
}
