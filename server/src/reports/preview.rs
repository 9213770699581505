//! `cabletwin experiment preview`: how well the preview predicts the run
//! that follows (docs/experiments.md). For each controller and move, the
//! robot holds a second, the move is previewed from the estimate then as
//! the server previews it (core's `preview_then_run`), and the same stages
//! run on the robot itself; the table sets the predicted figures beside the
//! actual ones and says which agree within the bands.

use cabletwin_core::ControllerKind;
use std::time::Instant;

use cabletwin_core::config::Config;
use cabletwin_core::experiments::pickplace::place_spot;
use cabletwin_core::experiments::preview::{preview_then_run, Agreement};
use cabletwin_core::experiments::scenario::ScenarioError;
use cabletwin_core::payload::Action;
use cabletwin_core::planning::settle::Settle;
use cabletwin_core::preview::GoalReport;
use cabletwin_core::trajectory::Leg;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde_json::json;

use super::{failed, header, progress, Report, ReportError};

/// The controllers of the experiment without `--controller`: the paper's
/// scheme and the best of ours.
pub const CONTROLLERS: [ControllerKind; 2] = [ControllerKind::ElLqr, ControllerKind::Flat];

/// One move of the experiment.
#[derive(Debug, Clone)]
struct Move {
    name: String,
    legs: Vec<Leg>,
    actions: Vec<Option<Action>>,
    /// The reflector of the robot is this much heavier than the config says.
    heavier: f64,
}

/// The model error of the last rows: the reflector 50 % heavier than the
/// config says (a payload the server does not know of).
pub const HEAVIER: f64 = 0.5;

/// The headline displacement at `scale` × the planner's shortest duration
/// (`None`: the shortest itself).
fn headline_move(cfg: &Config, shortest: Option<f64>, scale: f64) -> Move {
    let target = cfg.start_reflector() + Vector3::new(0.4, 0.0, 0.0);
    let (name, duration) = match shortest {
        None => ("0.4 m, shortest".to_string(), None),
        Some(d) => (format!("0.4 m, {scale} x shortest"), Some(d * scale)),
    };
    Move {
        name,
        legs: vec![Leg { target, duration }],
        actions: vec![None],
        heavier: 0.0,
    }
}

/// The first payload of the cell picked and set down 120° round.
fn pick_move(cfg: &Config) -> Option<Move> {
    let p = cfg.effective_payloads().first()?.clone();
    let legs = [Vector3::from(p.position), place_spot(cfg, p.position)]
        .map(|target| Leg {
            target,
            duration: None,
        })
        .to_vec();
    Some(Move {
        name: format!("pick {} and place", p.name),
        legs,
        actions: vec![Some(Action::Grip), Some(Action::Release)],
        heavier: 0.0,
    })
}

/// A row: the move, the preview's figures, the run's, their agreement.
struct Row {
    controller: ControllerKind,
    name: String,
    predicted: GoalReport,
    actual: GoalReport,
    agree: Agreement,
    heavier: f64,
    wall_ms: f64,
}

fn run_row(cfg: &Config, m: &Move) -> Result<Row, ScenarioError> {
    let began = Instant::now();
    let plant = Config {
        m2: cfg.m2 * (1.0 + m.heavier),
        ..cfg.clone()
    };
    let (predicted, actual) =
        preview_then_run(cfg, &plant, &m.legs, &m.actions, Settle::default())?;
    Ok(Row {
        controller: cfg.controller,
        name: m.name.clone(),
        agree: Agreement::of(&predicted, &actual),
        heavier: m.heavier,
        predicted,
        actual,
        wall_ms: began.elapsed().as_secs_f64() * 1e3,
    })
}

/// Runs the experiment for `controllers` on the robot of `cfg`.
pub fn preview(cfg: &Config, controllers: &[ControllerKind]) -> Result<Report, ReportError> {
    let name = "preview";
    // The shortest move first: its planned duration times the others.
    let shortest: Vec<Result<Row, ScenarioError>> = controllers
        .par_iter()
        .map(|c| run_row(&cfg.with_controller(*c), &headline_move(cfg, None, 1.0)))
        .collect();
    let mut jobs = Vec::new();
    for (c, first) in controllers.iter().zip(&shortest) {
        let ccfg = cfg.with_controller(*c);
        if let Ok(r) = first {
            for scale in [1.5, 3.0] {
                jobs.push((
                    ccfg.clone(),
                    headline_move(cfg, Some(r.predicted.planned_duration), scale),
                ));
            }
        }
        if let Some(m) = pick_move(cfg) {
            jobs.push((ccfg.clone(), m));
        }
        if let Ok(r) = first {
            let mut m = headline_move(cfg, Some(r.predicted.planned_duration), 1.5);
            m.name = format!(
                "{}, m2 +{:.0} %",
                m.name.replace(" x shortest", "x"),
                HEAVIER * 100.0
            );
            m.heavier = HEAVIER;
            jobs.push((ccfg, m));
        }
    }
    let pb = progress(jobs.len(), "preview");
    let rest: Vec<Result<Row, ScenarioError>> = jobs
        .par_iter()
        .map(|(c, m)| {
            let r = run_row(c, m);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let mut rows = Vec::new();
    for r in shortest.into_iter().chain(rest) {
        rows.push(r.map_err(|e| failed(name, e))?);
    }
    rows.sort_by(|a, b| a.controller.name().cmp(b.controller.name()));
    Ok(report(cfg, &rows))
}

fn report(cfg: &Config, rows: &[Row]) -> Report {
    let mut table = header("preview", cfg).replace(&format!("controller {}, ", cfg.controller), "");
    table += "  preview / run; agreement: within 20 %, or 50 µm, 0.2 mrad, 0.5 N\n";
    table += &format!(
        "  {:<8} {:<24} {:>7} {:>17} {:>17} {:>13} {:>13} {:>6}\n",
        "", "move", "T s", "tracking mm", "swing mrad", "F min N", "F max N", "agree"
    );
    let pair = |p: f64, a: f64, k: f64, ok: bool| {
        format!("{:.3}/{:.3}{}", p * k, a * k, if ok { " " } else { "!" })
    };
    for r in rows {
        let (p, a, g) = (&r.predicted, &r.actual, &r.agree);
        table += &format!(
            "  {:<8} {:<24} {:>7.2} {:>17} {:>17} {:>13} {:>13} {:>6}\n",
            r.controller,
            r.name,
            p.planned_duration,
            pair(
                p.max_tracking_error_m,
                a.max_tracking_error_m,
                1e3,
                g.tracking
            ),
            pair(p.max_swing_rad, a.max_swing_rad, 1e3, g.swing),
            pair(p.min_cable_force_n, a.min_cable_force_n, 1.0, g.force_min),
            pair(p.max_cable_force_n, a.max_cable_force_n, 1.0, g.force_max),
            if g.all() { "yes" } else { "NO" }
        );
        if !g.outcome {
            table += &format!(
                "           outcome: preview {} ({}), run {} ({})\n",
                p.outcome,
                p.reason.as_deref().unwrap_or("-"),
                a.outcome,
                a.reason.as_deref().unwrap_or("-")
            );
        }
    }
    let agreed = rows.iter().filter(|r| r.agree.all()).count();
    table += &format!(
        "  {agreed} of {} moves agree in every figure (the m2 rows: a robot \
        whose reflector is heavier than the config, and so the preview, says)\n",
        rows.len()
    );
    let json_rows: Vec<_> = rows
        .iter()
        .map(|r| {
            let figures = |g: &GoalReport| {
                json!({
                    "outcome": g.outcome,
                    "reason": g.reason,
                    "planned_duration": g.planned_duration,
                    "max_tracking_error_m": g.max_tracking_error_m,
                    "max_swing_rad": g.max_swing_rad,
                    "residual_swing_rad": g.residual_swing_rad,
                    "final_error_m": g.final_error_m,
                    "settling_time_s": g.settling_time_s,
                    "min_cable_force_n": g.min_cable_force_n,
                    "max_cable_force_n": g.max_cable_force_n,
                    "saturated_ticks": g.saturated_ticks,
                    "sensing": g.sensing,
                })
            };
            json!({
                "controller": r.controller,
                "move": r.name,
                "plant_m2_error": r.heavier,
                "preview": figures(&r.predicted),
                "run": figures(&r.actual),
                "agree": r.agree,
                "all_agree": r.agree.all(),
                "wall_ms": r.wall_ms,
            })
        })
        .collect();
    let json = json!({
        "disturbance": cfg.disturbance.name(),
        "rows": json_rows,
        "agreed": agreed,
        "moves": rows.len(),
    });
    Report { table, json }
}
