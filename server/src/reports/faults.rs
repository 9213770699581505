//! `cabletwin experiment faults`: the `headline` move under each fault a
//! real cell meets (docs/experiments.md), per controller: beams lost, an
//! outlier, a stuck encoder, lost frames. The rows and the figures are
//! core's ([`cabletwin_core::faults`]); this module runs the controllers in
//! parallel and prints the table.

use cabletwin_core::config::Config;
use cabletwin_core::experiments::faults::{experiment_rows, run_rows, FaultRow};
use cabletwin_core::ControllerKind;
use rayon::prelude::*;
use serde_json::json;

use super::{failed, header, progress, Report, ReportError};

/// The controllers of the experiment without `--controller`.
pub const CONTROLLERS: [ControllerKind; 2] = [ControllerKind::ElLqr, ControllerKind::Flat];

/// Runs the experiment for `controllers` on the robot of `cfg`.
pub fn faults(cfg: &Config, controllers: &[ControllerKind]) -> Result<Report, ReportError> {
    let name = "faults";
    let rows = experiment_rows(cfg);
    let pb = progress(controllers.len(), "faults");
    let runs: Vec<Result<Vec<FaultRow>, _>> = controllers
        .par_iter()
        .map(|c| {
            let r = run_rows(&cfg.with_controller(*c), &rows);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let mut done = Vec::new();
    for (c, r) in controllers.iter().zip(runs) {
        done.extend(
            r.map_err(|e| failed(name, e))?
                .into_iter()
                .map(|row| (*c, row)),
        );
    }
    let mut table = header(name, cfg).replace(&format!("controller {}, ", cfg.controller), "");
    table += &format!(
        "  {:<8} {:<26} {:>11} {:>10} {:>11} {:>10} {:>10} {:>11} {:>9} {:>5} {:>5}\n",
        "",
        "fault",
        "tracking mm",
        "static µm",
        "estimate mm",
        "shift µm",
        "recovery s",
        "vs free s",
        "degraded",
        "sat",
        "fault"
    );
    let mut json_rows = Vec::new();
    for (controller, row) in done {
        let m = row.metrics.as_ref();
        let num = |v: Option<f64>, k: f64, p: usize| {
            v.map_or("-".to_string(), |v| format!("{:.*}", p, v * k))
        };
        table += &format!(
            "  {:<8} {:<26} {:>11} {:>10} {:>11.3} {:>10.1} {:>10} {:>11} {:>9} {:>5} {:>5}\n",
            controller,
            row.name,
            num(m.map(|m| m.max_tracking_error_m), 1e3, 3),
            num(m.map(|m| m.static_rmse_m), 1e6, 2),
            row.max_estimate_error_m * 1e3,
            row.max_estimate_shift_m * 1e6,
            num(row.recovery_s, 1.0, 3),
            num(row.recovery_vs_fault_free_s, 1.0, 3),
            row.degraded_ticks,
            m.map_or("-".into(), |m| m.saturated_ticks.to_string()),
            if row.mode_fault { "YES" } else { "no" },
        );
        if let Some(why) = &row.reason {
            table += &format!("           {why}\n");
        }
        let mut v = serde_json::to_value(&row).map_err(|e| failed(name, e))?;
        v["controller"] = json!(controller);
        json_rows.push(v);
    }
    let json = json!({
        "disturbance": cfg.disturbance.name(),
        "rows": json_rows,
    });
    Ok(Report { table, json })
}
