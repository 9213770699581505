//! `cabletwin experiment calibration`: how well a calibration finds a cell
//! that differs from its drawing, and what that is worth to a move
//! (docs/calibration.md).
//!
//! For each robot (the built-in one and those of `configs/heavy.toml`,
//! `long-rod.toml`, `short-rod.toml`; with `--config` that one only) and
//! each [`Case`], the simulated plant keeps the robot's values and the
//! model is moved off them (the encoders' zeros excepted: those are the
//! cell's, see [`Case::CableZero`]); the model is calibrated against the
//! plant in simulated time (core's `calibration::run::calibrate`, every
//! parameter), and the `fast` move is run as a goal of the server (core's
//! `experiments::scenario::run_move_goal`, the default settle tolerances) three times:
//! on the mis-specified model, on the calibrated one, on the true one. The
//! runs are independent and spread over the cores.

use std::time::Instant;

use cabletwin_core::calibration::{
    run::measure, CalibrationResult, Groups, Param, Request, POSES_MAX, POSES_MIN,
};
use cabletwin_core::config::{Config, PlantTable};
use cabletwin_core::control::Controller;
use cabletwin_core::experiments::scenario::{run_move_goal, GoalMove, MoveScenario};
use cabletwin_core::planning::settle::Settle;
use rayon::prelude::*;
use serde_json::{json, Value};

use super::{bad, failed, progress, Report, ReportError, RunError};

/// Pulleys and encoder zeros are to be found within this, m.
pub const TARGET_LENGTH_M: f64 = 20e-6;
/// The stretch target of the pulleys and zeros, m.
pub const STRETCH_LENGTH_M: f64 = 5e-6;
/// The rod is to be found within this, m.
pub const TARGET_L_M: f64 = 50e-6;
/// The masses within this fraction of their value.
pub const TARGET_MASS_REL: f64 = 0.01;
/// 16 poses are to take at most this long, simulated s.
pub const TARGET_DURATION_S: f64 = 60.0;
/// The fit (the measurements to the result) within this wall time on
/// the machine the experiment runs on, s: a figure of the machine, left out
/// of the drift test as every wall time is.
pub const TARGET_FIT_WALL_S: f64 = 10.0;
/// The fast move on the calibrated model within this factor of the true
/// model's, on tracking error, residual swing and settling time.
pub const TARGET_FAST_RATIO: f64 = 1.2;

/// The encoders' zero errors of [`Case::CableZero`], m.
pub const CABLE_ZERO_M: [f64; 3] = [4e-3, -2e-3, 3e-3];

/// The seed of the pulleys' signs.
pub const PULLEY_SEED: u32 = 1;

/// The robots of the experiment without `--config`, by name.
pub fn robots() -> Vec<(String, Config)> {
    let shipped = [
        ("heavy", include_str!("../../../configs/heavy.toml")),
        ("long rod", include_str!("../../../configs/long-rod.toml")),
        ("short rod", include_str!("../../../configs/short-rod.toml")),
    ];
    let mut v = vec![("built-in".to_string(), Config::default())];
    for (name, toml) in shipped {
        let cfg = Config::from_toml_str(toml).expect("the shipped configs load");
        v.push((name.to_string(), cfg));
    }
    v
}

/// How the model differs from the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// Every pulley coordinate of the model off by ±3 mm (seeded signs).
    Pulleys3mm,
    /// The same by ±10 mm.
    Pulleys10mm,
    /// The plant's encoders read +4, −2, +3 mm long (`cable_offsets` of the
    /// plant; the model keeps the robot's zeros, 0): a zero is the cell's,
    /// what its reading counts beyond `|X_D,i − r1|`, and a model that has
    /// not been calibrated does not know it.
    CableZero,
    /// The model's rod 2 % long.
    Rod,
    /// The model's `m1` 15 % heavy, `m2` 15 % light.
    Masses,
    /// All of them at once, the pulleys by ±3 mm.
    All,
}

impl Case {
    /// Every case, in the table's order.
    pub const ALL: [Case; 6] = [
        Case::Pulleys3mm,
        Case::Pulleys10mm,
        Case::CableZero,
        Case::Rod,
        Case::Masses,
        Case::All,
    ];

    /// Its name in the table and the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Case::Pulleys3mm => "pulleys_3mm",
            Case::Pulleys10mm => "pulleys_10mm",
            Case::CableZero => "cable_zero",
            Case::Rod => "rod",
            Case::Masses => "masses",
            Case::All => "all",
        }
    }

    /// The config of the case on `robot`: its true values (`robot.plant()`)
    /// pinned in `[plant]`, the model moved.
    pub fn config(self, robot: &Config) -> Config {
        let truth = robot.plant();
        let mut c = truth.clone();
        let mut plant = PlantTable {
            pulleys: Some(truth.pulleys),
            l: Some(truth.l),
            m1: Some(truth.m1),
            m2: Some(truth.m2),
            cable_offsets: Some(truth.cable_offsets),
        };
        let pulleys = |mm: f64| {
            let mut p = truth.pulleys;
            for (i, q) in p.iter_mut().enumerate() {
                for (k, x) in q.iter_mut().enumerate() {
                    let bit = (PULLEY_SEED.wrapping_mul(2_654_435_761) >> (i * 3 + k)) & 1;
                    *x += if bit == 0 { mm * 1e-3 } else { -mm * 1e-3 };
                }
            }
            p
        };
        let zero = |o: [f64; 3]| [0, 1, 2].map(|i| o[i] + CABLE_ZERO_M[i]);
        match self {
            Case::Pulleys3mm => c.pulleys = pulleys(3.0),
            Case::Pulleys10mm => c.pulleys = pulleys(10.0),
            Case::CableZero => plant.cable_offsets = Some(zero(truth.cable_offsets)),
            Case::Rod => c.l = 1.02 * truth.l,
            Case::Masses => (c.m1, c.m2) = (1.15 * truth.m1, 0.85 * truth.m2),
            Case::All => {
                c.pulleys = pulleys(3.0);
                plant.cable_offsets = Some(zero(truth.cable_offsets));
                c.l = 1.02 * truth.l;
                (c.m1, c.m2) = (1.15 * truth.m1, 0.85 * truth.m2);
            }
        }
        c.plant = Some(plant);
        c
    }
}

/// The most noise seeds `--seeds` takes.
pub const SEEDS_MAX: usize = 100;

/// One robot and case, run on one noise seed.
struct Row {
    robot: String,
    case: Case,
    poses: usize,
    /// The noise seed it ran with (the config's `seed`).
    seed: u64,
    cfg: Config,
    result: Result<CalibrationResult, RunError>,
    /// The fit's wall time, s (the measurements made).
    fit_wall_s: Option<f64>,
    before: Result<GoalMove, RunError>,
    after: Option<Result<GoalMove, RunError>>,
    truth: Result<GoalMove, RunError>,
}

/// The errors of a result against the plant's truth.
#[derive(Debug, Clone, Copy, Default)]
struct Errors {
    pulley: f64,
    offset: f64,
    l: f64,
    mass_rel: f64,
    /// The largest |error| / sigma of each group: pulleys, zeros, rod,
    /// masses.
    sigmas: [f64; 4],
}

fn errors(cfg: &Config, r: &CalibrationResult) -> Errors {
    let truth = cfg.plant();
    let mut e = Errors::default();
    for p in Param::ALL {
        let Some(q) = r.parameters.iter().find(|q| q.name == p.name()) else {
            continue;
        };
        let err = q.identified - p.get(&truth);
        let group = match p {
            Param::Pulley(..) => {
                e.pulley = e.pulley.max(err.abs());
                0
            }
            Param::Offset(_) => {
                e.offset = e.offset.max(err.abs());
                1
            }
            Param::L => {
                e.l = err;
                2
            }
            Param::M1 | Param::M2 => {
                e.mass_rel = e.mass_rel.max((err / p.get(&truth)).abs());
                3
            }
        };
        e.sigmas[group] = e.sigmas[group].max(err.abs() / q.sigma);
    }
    e
}

fn fast(cfg: &Config) -> Result<GoalMove, RunError> {
    let c = Controller::new(cfg)?;
    Ok(run_move_goal(
        cfg,
        c,
        &MoveScenario::fast(),
        Settle::default(),
    )?)
}

/// The row of `robot` and `case` on the `k`-th seed after the robot's own
/// (`k` 0: the robot's config as it is).
fn run_row(robot: &str, case: Case, base: &Config, poses: usize, k: usize) -> Row {
    let mut cfg = case.config(base);
    cfg.seed = base.seed.wrapping_add(k as u64);
    let req = Request {
        poses,
        groups: Groups::ALL,
        region: None,
    };
    let mut fit_wall_s = None;
    let result = cfg
        .validate()
        .map_err(RunError::from)
        .and_then(|()| Ok(measure(&cfg, &req)?))
        .and_then(|session| {
            let began = Instant::now();
            let fitted = session.measured().and_then(|m| session.solve(&m));
            fit_wall_s = Some(began.elapsed().as_secs_f64());
            Ok(fitted?)
        });
    let after = result.as_ref().ok().map(|r| fast(&r.applied_to(&cfg)));
    Row {
        robot: robot.to_string(),
        case,
        poses,
        seed: cfg.seed,
        before: fast(&cfg),
        truth: fast(&cfg.plant()),
        after,
        result,
        fit_wall_s,
        cfg,
    }
}

fn fast_json(r: &Result<GoalMove, RunError>) -> Value {
    match r {
        Ok(g) => json!({
            "outcome": g.outcome,
            "max_tracking_error_m": g.metrics.max_tracking_error_m,
            "residual_swing_rad": g.metrics.residual_swing_rad,
            "settling_time_s": g.metrics.settling_time_s,
            "reason": g.reason,
        }),
        Err(e) => json!({ "outcome": "not_run", "reason": e.to_string() }),
    }
}

/// Whether the fast move on the calibrated model is within
/// [`TARGET_FAST_RATIO`] of the true model's (the same outcome; a
/// settling time the truth has, the calibrated model must have too).
fn fast_within(after: &GoalMove, truth: &GoalMove) -> bool {
    let (a, t) = (&after.metrics, &truth.metrics);
    let k = TARGET_FAST_RATIO;
    let settling = match (a.settling_time_s, t.settling_time_s) {
        (Some(a), Some(t)) => a <= k * t,
        (None, Some(_)) => false,
        (_, None) => true,
    };
    after.outcome == truth.outcome
        && a.max_tracking_error_m <= k * t.max_tracking_error_m
        && a.residual_swing_rad <= k * t.residual_swing_rad
        && settling
}

/// Which targets a row meets (`None`: not judged).
#[derive(Debug, Clone, Copy, Default)]
struct Met {
    lengths: bool,
    stretch: bool,
    l: bool,
    masses: bool,
    duration: Option<bool>,
    fit_wall: Option<bool>,
    fast: Option<bool>,
}

fn met(row: &Row, r: &CalibrationResult, e: &Errors) -> Met {
    let lengths = e.pulley.max(e.offset);
    let fast = match (&row.after, &row.truth) {
        (Some(Ok(a)), Ok(t)) => Some(fast_within(a, t)),
        _ => None,
    };
    Met {
        lengths: lengths <= TARGET_LENGTH_M,
        stretch: lengths <= STRETCH_LENGTH_M,
        l: e.l.abs() <= TARGET_L_M,
        masses: e.mass_rel <= TARGET_MASS_REL,
        duration: (row.poses == 16).then_some(r.duration_s <= TARGET_DURATION_S),
        fit_wall: row.fit_wall_s.map(|w| w <= TARGET_FIT_WALL_S),
        fast,
    }
}

fn row_json(row: &Row) -> Value {
    let mut v = json!({
        "robot": row.robot,
        "case": row.case.name(),
        "poses": row.poses,
        "controller": row.cfg.controller,
        "disturbance": row.cfg.disturbance.name(),
        "fast_before": fast_json(&row.before),
        "fast_after": row.after.as_ref().map_or(Value::Null, fast_json),
        "fast_truth": fast_json(&row.truth),
    });
    match &row.result {
        Ok(r) => {
            let e = errors(&row.cfg, r);
            let m = met(row, r, &e);
            v["duration_s"] = json!(r.duration_s);
            v["fit_wall_s"] = json!(row.fit_wall_s);
            v["max_pulley_error_m"] = json!(e.pulley);
            v["max_cable_offset_error_m"] = json!(e.offset);
            v["l_error_m"] = json!(e.l);
            v["mass_error_rel"] = json!(e.mass_rel);
            v["residual_rms_before"] = json!(r.residual_rms_before);
            v["residual_rms_after"] = json!(r.residual_rms_after);
            v["condition_number"] = json!(r.condition_number);
            v["unidentifiable"] = json!(r.unidentifiable);
            v["error_sigmas"] = json!({
                "pulleys": e.sigmas[0],
                "cable_offsets": e.sigmas[1],
                "l": e.sigmas[2],
                "masses": e.sigmas[3],
            });
            v["targets"] = json!({
                "pulleys_cable_offsets": m.lengths,
                "stretch_5um": m.stretch,
                "l": m.l,
                "masses": m.masses,
                "duration": m.duration,
                "fit_wall": m.fit_wall,
                "fast_after": m.fast,
            });
            v["error"] = Value::Null;
        }
        Err(why) => v["error"] = json!(why.to_string()),
    }
    v
}

fn abbrev(r: &Result<GoalMove, RunError>) -> &'static str {
    match r {
        Ok(g) if g.outcome == "succeeded" => "ok",
        Ok(g) if g.outcome == "aborted" => "abort",
        Ok(_) => "fault",
        Err(_) => "-",
    }
}

/// Three figures of the fast runs, before / after / truth.
fn three(row: &Row, f: impl Fn(&GoalMove) -> String) -> String {
    let one = |r: Option<&Result<GoalMove, RunError>>| match r {
        Some(Ok(g)) => f(g),
        _ => "-".to_string(),
    };
    format!(
        "{}/{}/{}",
        one(Some(&row.before)),
        one(row.after.as_ref()),
        one(Some(&row.truth))
    )
}

fn tables(rows: &[Row], poses: usize) -> String {
    let mut t = format!(
        "\nidentified − plant truth ({poses} poses, every parameter; cables and trackers: the rest poses' residual RMS before → after)\n"
    );
    t += &format!(
        "  {:<10} {:<13} {:>6} {:>9} {:>9} {:>8} {:>6} {:>17} {:>15} {:>20}  {}\n",
        "robot",
        "case",
        "sim s",
        "pulley µm",
        "offset µm",
        "l µm",
        "mass %",
        "cables µm",
        "trackers µm",
        "|err|/σ p/o/l/m",
        "misses"
    );
    for row in rows {
        let r = match &row.result {
            Ok(r) => r,
            Err(why) => {
                t += &format!(
                    "  {:<10} {:<13} failed: {why}\n",
                    row.robot,
                    row.case.name()
                );
                continue;
            }
        };
        let e = errors(&row.cfg, r);
        let m = met(row, r, &e);
        let mut misses = Vec::new();
        for (ok, what) in [
            (m.lengths, "lengths"),
            (m.l, "l"),
            (m.masses, "masses"),
            (m.duration.unwrap_or(true), "duration"),
            (m.fast.unwrap_or(true), "fast"),
        ] {
            if !ok {
                misses.push(what);
            }
        }
        let (b, a) = (r.residual_rms_before, r.residual_rms_after);
        t += &format!(
            "  {:<10} {:<13} {:>6.1} {:>9.1} {:>9.1} {:>8.1} {:>6.2} {:>17} {:>15} {:>20}  {}\n",
            row.robot,
            row.case.name(),
            r.duration_s,
            e.pulley * 1e6,
            e.offset * 1e6,
            e.l * 1e6,
            e.mass_rel * 100.0,
            format!("{:.0} → {:.1}", b.cables_m * 1e6, a.cables_m * 1e6),
            format!("{:.0} → {:.1}", b.trackers_m * 1e6, a.trackers_m * 1e6),
            e.sigmas.map(|z| format!("{z:.0}")).join("/"),
            if misses.is_empty() {
                "-".to_string()
            } else {
                misses.join(", ")
            }
        );
    }
    t += "\nthe fast move as a goal (0.4 m along +x in 2 s, default settle tolerances): before / after / truth\n";
    t += &format!(
        "  {:<10} {:<13} {:<17} {:>20} {:>20} {:>20}\n",
        "robot", "case", "outcome", "tracking mm", "swing mrad", "settling s"
    );
    for row in rows {
        let outcome = format!(
            "{}/{}/{}",
            abbrev(&row.before),
            row.after.as_ref().map_or("-", abbrev),
            abbrev(&row.truth)
        );
        t += &format!(
            "  {:<10} {:<13} {:<17} {:>20} {:>20} {:>20}\n",
            row.robot,
            row.case.name(),
            outcome,
            three(row, |g| format!(
                "{:.2}",
                g.metrics.max_tracking_error_m * 1e3
            )),
            three(row, |g| format!(
                "{:.3}",
                g.metrics.residual_swing_rad * 1e3
            )),
            three(row, |g| g
                .metrics
                .settling_time_s
                .map_or("never".into(), |s| format!("{s:.2}"))),
        );
        for (what, r) in [
            ("before", Some(&row.before)),
            ("after", row.after.as_ref()),
            ("truth", Some(&row.truth)),
        ] {
            let why = match r {
                Some(Ok(g)) => g.reason.clone(),
                Some(Err(e)) => Some(e.to_string()),
                None => None,
            };
            if let Some(why) = why {
                t += &format!("      {what}: {why}\n");
            }
        }
    }
    t
}

/// How many rows meet each target, as the summary line and the JSON say.
fn summary(rows: &[Row]) -> (String, Value) {
    let ok: Vec<(Met, &Row)> = rows
        .iter()
        .filter_map(|row| {
            let r = row.result.as_ref().ok()?;
            Some((met(row, r, &errors(&row.cfg, r)), row))
        })
        .collect();
    let count = |f: &dyn Fn(&Met) -> Option<bool>| {
        let judged: Vec<bool> = ok.iter().filter_map(|(m, _)| f(m)).collect();
        (judged.iter().filter(|b| **b).count(), judged.len())
    };
    let items = [
        ("pulleys_cable_offsets", count(&|m| Some(m.lengths))),
        ("stretch_5um", count(&|m| Some(m.stretch))),
        ("l", count(&|m| Some(m.l))),
        ("masses", count(&|m| Some(m.masses))),
        ("duration", count(&|m| m.duration)),
        ("fit_wall", count(&|m| m.fit_wall)),
        ("fast_after", count(&|m| m.fast)),
    ];
    let mut line = format!(
        "\nrows meeting each target ({} of {} calibrated):",
        ok.len(),
        rows.len()
    );
    let mut v = serde_json::Map::new();
    for (name, (n, of)) in items {
        line += &format!(" {name} {n}/{of},");
        v.insert(name.to_string(), json!({ "met": n, "judged": of }));
    }
    line.pop();
    line.push('\n');
    (line, Value::Object(v))
}

/// How many of the identified parameters of the calibrated rows lie
/// within [`COVERAGE_SIGMAS`] of their σ from the truth, per group
/// (pulleys, zeros, rod, masses) and in all: `(within, of)`.
fn coverage(rows: &[Row]) -> [(usize, usize); 5] {
    let mut c = [(0, 0); 5];
    for row in rows {
        let Ok(r) = &row.result else { continue };
        let truth = row.cfg.plant();
        for p in Param::ALL {
            let Some(q) = r.parameters.iter().find(|q| q.name == p.name()) else {
                continue;
            };
            let g = match p {
                Param::Pulley(..) => 0,
                Param::Offset(_) => 1,
                Param::L => 2,
                Param::M1 | Param::M2 => 3,
            };
            let ok = (q.identified - p.get(&truth)).abs() <= COVERAGE_SIGMAS * q.sigma;
            for k in [g, 4] {
                c[k].1 += 1;
                c[k].0 += usize::from(ok);
            }
        }
    }
    c
}

/// The σs the coverage counts errors within.
pub const COVERAGE_SIGMAS: f64 = 3.0;

/// The coverage as JSON.
fn coverage_json(rows: &[Row]) -> Value {
    let c = coverage(rows);
    let one = |(n, of): (usize, usize)| json!({ "within": n, "of": of });
    json!({
        "sigmas": COVERAGE_SIGMAS,
        "all": one(c[4]),
        "pulleys": one(c[0]),
        "cable_offsets": one(c[1]),
        "l": one(c[2]),
        "masses": one(c[3]),
    })
}

/// The worst of one robot and case over its seeds: `runs` the rows of
/// each seed.
fn worst_json(runs: &[&Row]) -> Value {
    let ok: Vec<(Errors, &CalibrationResult)> = runs
        .iter()
        .filter_map(|row| {
            let r = row.result.as_ref().ok()?;
            Some((errors(&row.cfg, r), r))
        })
        .collect();
    let max = |f: &dyn Fn(&Errors, &CalibrationResult) -> f64| {
        ok.iter()
            .map(|(e, r)| f(e, r))
            .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))))
    };
    json!({
        "runs": runs.len(),
        "aborted": runs.len() - ok.len(),
        "max_pulley_error_m": max(&|e, _| e.pulley),
        "max_cable_offset_error_m": max(&|e, _| e.offset),
        "max_abs_l_error_m": max(&|e, _| e.l.abs()),
        "mass_error_rel": max(&|e, _| e.mass_rel),
        "duration_s": max(&|_, r| r.duration_s),
        "fit_wall_s": runs
            .iter()
            .filter(|row| row.result.is_ok())
            .filter_map(|row| row.fit_wall_s)
            .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v)))),
        "error_sigmas": {
            "pulleys": max(&|e, _| e.sigmas[0]),
            "cable_offsets": max(&|e, _| e.sigmas[1]),
            "l": max(&|e, _| e.sigmas[2]),
            "masses": max(&|e, _| e.sigmas[3]),
        },
        "errors": runs
            .iter()
            .filter_map(|row| row.result.as_ref().err().map(|e| json!({ "seed": row.seed, "error": e.to_string() })))
            .collect::<Vec<_>>(),
    })
}

/// The table of the worst per robot and case over the seeds.
fn worst_table(groups: &[(String, Case, Vec<&Row>)], seeds: usize) -> String {
    let mut t = format!(
        "
worst over {seeds} seeds, identified − plant truth
"
    );
    t += &format!(
        "  {:<10} {:<13} {:>7} {:>6} {:>9} {:>9} {:>8} {:>6} {:>20}
",
        "robot",
        "case",
        "aborted",
        "sim s",
        "pulley µm",
        "offset µm",
        "|l| µm",
        "mass %",
        "|err|/σ p/o/l/m"
    );
    for (robot, case, runs) in groups {
        let w = worst_json(runs);
        let f = |k: &str, scale: f64, digits: usize| {
            w[k].as_f64()
                .map_or("-".to_string(), |v| format!("{:.*}", digits, v * scale))
        };
        let s = |k: &str| {
            w["error_sigmas"][k]
                .as_f64()
                .map_or("-".to_string(), |v| format!("{v:.0}"))
        };
        t += &format!(
            "  {:<10} {:<13} {:>7} {:>6} {:>9} {:>9} {:>8} {:>6} {:>20}
",
            robot,
            case.name(),
            format!("{}/{}", w["aborted"], w["runs"]),
            f("duration_s", 1.0, 1),
            f("max_pulley_error_m", 1e6, 1),
            f("max_cable_offset_error_m", 1e6, 1),
            f("max_abs_l_error_m", 1e6, 1),
            f("mass_error_rel", 100.0, 2),
            ["pulleys", "cable_offsets", "l", "masses"].map(s).join("/"),
        );
        for e in w["errors"].as_array().into_iter().flatten() {
            t += &format!(
                "      seed {}: {}\n",
                e["seed"],
                e["error"].as_str().unwrap_or("")
            );
        }
    }
    t
}

/// Runs the experiment with `poses` poses: on the robot of `cfg` alone
/// where it came from `--config` (`name`), on every robot of [`robots`]
/// otherwise.
pub fn calibration(
    cfg: &Config,
    name: Option<&str>,
    poses: usize,
    seeds: usize,
) -> Result<Report, ReportError> {
    let exp = "calibration";
    if !(POSES_MIN..=POSES_MAX).contains(&poses) {
        return Err(bad(
            exp,
            format!("--poses {poses}: `poses` must be {POSES_MIN} to {POSES_MAX}"),
        ));
    }
    if !(1..=SEEDS_MAX).contains(&seeds) {
        return Err(bad(
            exp,
            format!("--seeds {seeds}: `seeds` must be 1 to {SEEDS_MAX}"),
        ));
    }
    let robots = match name {
        Some(n) => vec![(n.to_string(), cfg.clone())],
        None => robots(),
    };
    let jobs: Vec<(&str, Case, &Config, usize)> = robots
        .iter()
        .flat_map(|(n, c)| Case::ALL.map(|case| (n.as_str(), case, c)))
        .flat_map(|(n, case, c)| (0..seeds).map(move |k| (n, case, c, k)))
        .collect();
    let began = Instant::now();
    let pb = progress(jobs.len(), exp);
    let mut rows: Vec<Row> = jobs
        .par_iter()
        .map(|(n, case, c, k)| {
            let r = run_row(n, *case, c, poses, *k);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let wall = began.elapsed().as_secs_f64();
    if !rows.is_empty() && rows.iter().all(|r| r.result.is_err()) {
        if let Err(why) = rows.swap_remove(0).result {
            return Err(failed(exp, RunError::NoneSucceeded(Box::new(why))));
        }
    }
    let mut table = format!(
        "experiment calibration: {} robot(s) x {} cases, {poses} poses; the plant keeps each robot's values, the model is moved\n",
        robots.len(),
        Case::ALL.len()
    );
    table += &format!(
        "targets: pulleys and offsets within {:.0} µm (stretch {:.0} µm), l within {:.0} µm, masses within {:.0} %, 16 poses within {TARGET_DURATION_S:.0} s simulated, the fit within {TARGET_FIT_WALL_S:.0} s wall, fast_after within {TARGET_FAST_RATIO}x of fast_truth (tracking, residual swing, settling; the same outcome)\n",
        TARGET_LENGTH_M * 1e6,
        STRETCH_LENGTH_M * 1e6,
        TARGET_L_M * 1e6,
        TARGET_MASS_REL * 100.0
    );
    let groups: Vec<(String, Case, Vec<&Row>)> = rows
        .chunks(seeds)
        .map(|c| (c[0].robot.clone(), c[0].case, c.iter().collect()))
        .collect();
    if seeds == 1 {
        table += &tables(&rows, poses);
    } else {
        table += &worst_table(&groups, seeds);
    }
    let (line, met) = summary(&rows);
    table += &line;
    let cov = coverage(&rows);
    table += &format!(
        "parameters within {COVERAGE_SIGMAS} σ of the truth: {}/{} (pulleys {}/{}, zeros {}/{}, l {}/{}, masses {}/{})\n",
        cov[4].0, cov[4].1, cov[0].0, cov[0].1, cov[1].0, cov[1].1, cov[2].0, cov[2].1, cov[3].0, cov[3].1
    );
    table += &format!(
        "ran {} rows in {wall:.1} s wall on {} threads\n",
        rows.len(),
        rayon::current_num_threads()
    );
    let mut json = json!({
        "poses": poses,
        "targets": {
            "length_m": TARGET_LENGTH_M,
            "stretch_length_m": STRETCH_LENGTH_M,
            "l_m": TARGET_L_M,
            "mass_rel": TARGET_MASS_REL,
            "duration_s": TARGET_DURATION_S,
            "fit_wall_s": TARGET_FIT_WALL_S,
            "fast_ratio": TARGET_FAST_RATIO,
        },
        "met": met,
        "coverage": coverage_json(&rows),
        "rows": rows.iter().map(row_json).collect::<Vec<_>>(),
    });
    if seeds > 1 {
        // Each run (with its seed), and per robot and case the worst.
        json["seeds"] = json!(seeds);
        json["rows"] = groups
            .iter()
            .map(|(robot, case, runs)| {
                json!({
                    "robot": robot,
                    "case": case.name(),
                    "worst": worst_json(runs),
                    "runs": runs
                        .iter()
                        .map(|r| {
                            let mut v = row_json(r);
                            v["seed"] = json!(r.seed);
                            v
                        })
                        .collect::<Vec<_>>(),
                })
            })
            .collect();
    }
    Ok(Report { table, json })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each case moves the model the way its name says and keeps the
    /// plant the robot's; every case is a valid config on every robot.
    #[test]
    fn each_case_moves_the_model_off_the_robots_plant() {
        for (name, robot) in robots() {
            for case in Case::ALL {
                let c = case.config(&robot);
                c.validate()
                    .unwrap_or_else(|e| panic!("{name} {}: {e}", case.name()));
                let p = c.plant();
                let pinned = |a: &Config| (a.pulleys, a.l, a.m1, a.m2);
                assert_eq!(pinned(&p), pinned(&robot), "{name} {}", case.name());
                let dp = c
                    .pulleys
                    .iter()
                    .flatten()
                    .zip(robot.pulleys.iter().flatten())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let want = match case {
                    Case::Pulleys10mm => 10e-3,
                    Case::Pulleys3mm | Case::All => 3e-3,
                    _ => 0.0,
                };
                assert!((dp - want).abs() < 1e-12, "{name} {}: {dp}", case.name());
                let zeros = matches!(case, Case::CableZero | Case::All);
                assert_eq!(p.cable_offsets, if zeros { CABLE_ZERO_M } else { [0.0; 3] });
                assert_eq!(c.cable_offsets, [0.0; 3], "the model's zeros");
            }
        }
    }

    #[test]
    fn too_few_poses_are_refused_naming_poses() {
        let e = calibration(&Config::default(), Some("x"), 5, 1).unwrap_err();
        assert!(e.to_string().contains("`poses`"), "{e}");
        for seeds in [0, SEEDS_MAX + 1] {
            let e = calibration(&Config::default(), Some("x"), 16, seeds).unwrap_err();
            assert!(e.to_string().contains("`seeds`"), "{e}");
        }
    }
}
