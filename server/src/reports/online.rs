//! `cabletwin experiment online_calibration`: the on-line calibration
//! through ordinary goals (core's [`cabletwin_core::experiments::online`]):
//! a correct cell for ten minutes of goals, payloads and faults, and each
//! pulley moved half a millimetre during a run; the cases in parallel.

use cabletwin_core::calibration::online::{FLAG_M, PROPOSAL_READINGS, PROPOSAL_SPOTS};
use cabletwin_core::config::Config;
use cabletwin_core::experiments::online::{cases, run_case, OnlineRow, APPLIED_S, MOVE_AT_S};
use rayon::prelude::*;
use serde_json::json;

use super::{header, progress, Report, ReportError};

/// Runs every case on the robot of `cfg`.
pub fn online(cfg: &Config) -> Result<Report, ReportError> {
    let name = "online_calibration";
    let cases = cases();
    let pb = progress(cases.len(), name);
    let rows: Vec<Result<OnlineRow, _>> = cases
        .par_iter()
        .map(|c| {
            let r = run_case(cfg, c);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let rows = rows
        .into_iter()
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| super::failed(name, e))?;
    let mut table = header(name, cfg);
    table += &format!(
        "  flag: 3 rest readings in a row over {:.0} um; proposal: {PROPOSAL_READINGS} readings at {PROPOSAL_SPOTS} spots since; a pulley moves at the first goal after {MOVE_AT_S} s; the proposal applied runs {APPLIED_S} s\n",
        FLAG_M * 1e6
    );
    table += &format!(
        "  {:<28} {:>7} {:>9} {:>9} {:>10} {:>11} {:>12} {:>16}\n",
        "case",
        "goals",
        "readings",
        "worst um",
        "flagged s",
        "proposed s",
        "applied ok",
        "after: worst um"
    );
    let s = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.1}"));
    for r in &rows {
        table += &format!(
            "  {:<28} {:>3}/{:<3} {:>9} {:>9.1} {:>10} {:>11} {:>12} {:>16}\n",
            r.name,
            r.succeeded,
            r.goals,
            r.readings,
            r.worst_correct_m * 1e6,
            s(r.flagged_after_s),
            s(r.proposed_after_s),
            r.applied.as_ref().map_or("-".into(), |a| format!(
                "{}/{}{}",
                a.succeeded,
                a.goals,
                if a.flagged { " flag" } else { "" }
            )),
            r.applied
                .as_ref()
                .map_or("-".into(), |a| format!("{:.1}", a.worst_m * 1e6)),
        );
    }
    Ok(Report {
        table,
        json: json!({
            "experiment": name,
            "controller": cfg.controller,
            "disturbance": cfg.disturbance.name(),
            "flag_m": FLAG_M,
            "proposal_readings": PROPOSAL_READINGS,
            "proposal_spots": PROPOSAL_SPOTS,
            "move_at_s": MOVE_AT_S,
            "applied_s": APPLIED_S,
            "rows": rows,
        }),
    })
}
