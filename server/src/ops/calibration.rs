//! Calibrations: start one, cancel it, apply what it found.
//!
//! Starting checks the request, makes the session (its poses planned off
//! the async workers) and hands it to the goals thread, which runs it
//! ([`crate::calibration::job`]). Apply builds the new model's controller
//! (its gains designed anew and checked with every payload) off the
//! workers and hands it to the control loop, which takes it over at rest.
//! Starting and applying hold the planning and the gains locks: no goal is
//! planned and no gain changes in between.

use cabletwin_core::calibration::session::Session;
use cabletwin_core::calibration::{CalibrationError, Request};
use serde_json::Value;

use super::error::ApiError;
use super::json::from_value;
use super::services::{off_the_workers, GainsInUse, Services};
use crate::calibration::job::{Busy, CalibrationCommand, CalibrationRefusal};
use crate::calibration::{CalibrationRequest, CalibrationView};
use crate::goals::keeper::GoalCommand;
use crate::model::Config;
use crate::pilot::Pilot;
use crate::runtime::control_loop::{Command, RemodelError};
use crate::sync::{Locked, RwLocked};

pub fn unknown(id: &str) -> ApiError {
    ApiError::not_found(
        "calibration_not_found",
        format!("no calibration with id {id}"),
    )
}

fn busy(e: &Busy) -> ApiError {
    let code = match e {
        Busy::InFault => "in_fault",
        Busy::GoalOpen(_) => "goal_open",
        Busy::Calibrating(_) => "calibrating",
    };
    ApiError::conflict(code, e.to_string())
}

fn refused(id: &str, e: CalibrationRefusal) -> ApiError {
    match e {
        CalibrationRefusal::Unknown => unknown(id),
        CalibrationRefusal::Busy(b) => busy(&b),
        CalibrationRefusal::Status(_) => {
            ApiError::conflict("calibration_finished", format!("calibration {id}: {e}"))
        }
        CalibrationRefusal::Applied => {
            ApiError::conflict("calibration_applied", format!("calibration {id}: {e}"))
        }
    }
}

/// Reads a calibration's body: 400 for wrong types or unknown fields, 422
/// `invalid_calibration` naming the field for a request out of range.
pub fn parse(body: Value) -> Result<Request, ApiError> {
    let req: CalibrationRequest = from_value(body)?;
    req.checked().map_err(invalid)
}

fn invalid(e: CalibrationError) -> ApiError {
    match e {
        CalibrationError::Invalid { field, message } => {
            ApiError::unprocessable("invalid_calibration", format!("`{field}`: {message}"))
        }
        other => ApiError::unprocessable("invalid_calibration", other.to_string()),
    }
}

/// Starts a calibration: `201` and the calibration, `running` (or
/// `aborted` at once with the reason when its poses cannot be reached from
/// where the robot is).
pub async fn start(s: &Services, req: Request) -> Result<CalibrationView, ApiError> {
    let _one_at_a_time = s.goals.planning.lock().await;
    let _gains_stay = s.model.gains_lock.lock().await;
    let (cfg, gains) = (s.config(), s.model.gains());
    let session = off_the_workers("planning the calibration's poses", move || {
        Session::new(&cfg, &gains, &req)
    })
    .await?
    .map_err(invalid)?;
    let view = s
        .goals
        .ask(|reply| GoalCommand::Calibration(CalibrationCommand::Start(Box::new(session), reply)))
        .await?
        .map_err(|e| busy(&e))?;
    s.durable().await?;
    Ok(view)
}

/// Cancels a calibration (shared with the WebSocket `calibration_cancel`).
pub async fn cancel(s: &Services, id: u64) -> Result<CalibrationView, ApiError> {
    let v = s
        .goals
        .ask(|reply| GoalCommand::Calibration(CalibrationCommand::Cancel(id, reply)))
        .await?
        .map_err(|e| refused(&id.to_string(), e))?;
    s.durable().await?;
    Ok(v)
}

/// Applies a calibration's result (shared with the WebSocket
/// `calibration_apply`): the new model as `GET /api/config` shows it.
pub async fn apply(s: &Services, id: u64) -> Result<Value, ApiError> {
    let _one_at_a_time = s.goals.planning.lock().await;
    let _gains_stay = s.model.gains_lock.lock().await;
    let result = s
        .goals
        .ask(|reply| GoalCommand::Calibration(CalibrationCommand::Applicable(id, reply)))
        .await?
        .map_err(|e| refused(&id.to_string(), e))?;
    let cfg = s.config();
    let model = remodel(s, result.applied_to(&cfg)).await?;
    s.goals
        .ask(|reply| GoalCommand::Calibration(CalibrationCommand::Applied(id, reply)))
        .await?;
    s.durable().await?;
    Ok(super::config::config_json(&model, s.model.plant))
}

/// Applies the on-line calibration's proposal (`POST
/// /api/calibration/online/apply`) as a calibration's apply does: at rest,
/// no goal open, out of fault. Answers the new model as `GET /api/config`
/// shows it, and the audit's note.
pub async fn apply_online(s: &Services) -> Result<(Value, String), ApiError> {
    let _one_at_a_time = s.goals.planning.lock().await;
    let _gains_stay = s.model.gains_lock.lock().await;
    if let Some(g) = s.goals.book.locked().first_open() {
        return Err(ApiError::conflict(
            "goal_open",
            format!(
                "goal {} is open ({}); the proposal is applied at rest with no goal open",
                g.id,
                g.progress_words()
            ),
        ));
    }
    let cfg = s.config();
    let estimate = s.online.estimate();
    let Some(model) = s.online.proposed(&cfg) else {
        return Err(ApiError::conflict(
            "no_proposal",
            format!(
                "the on-line calibration proposes nothing: {}",
                estimate.reason.unwrap_or_default()
            ),
        ));
    };
    let model = remodel(s, model).await?;
    s.durable().await?;
    let moved: Vec<String> = estimate
        .parameters
        .iter()
        .filter(|p| (p.identified - p.model).abs() > 1e-7)
        .map(|p| format!("{} {:+.3} mm", p.name, (p.identified - p.model) * 1e3))
        .collect();
    Ok((
        super::config::config_json(&model, s.model.plant),
        format!("on-line calibration applied: {}", moved.join(", ")),
    ))
}

/// The model in use becomes `model` (a calibration's or the on-line
/// proposal's): its controller designed off the workers, taken by the
/// loop at rest, the gains' design and the goals thread told, the on-line
/// estimate started again about it. The caller holds the planning and
/// gains locks.
async fn remodel(s: &Services, model: Config) -> Result<std::sync::Arc<Config>, ApiError> {
    let gains = s.model.gains();
    let built = off_the_workers("designing the new model's controller", move || {
        model
            .validate()
            .map_err(|e| format!("the identified model is not a valid config: {e}"))?;
        let pilot =
            Pilot::new(&model, &gains).map_err(|e| format!("the new model's controller: {e}"))?;
        crate::model::check_cell(&model, &gains, pilot.design())
            .map_err(|e| format!("the gains with the new model: {e}"))?;
        let masses: Vec<f64> = model.effective_payloads().iter().map(|p| p.mass).collect();
        Ok::<_, String>((model, pilot, masses))
    })
    .await?
    .map_err(|m| ApiError::unprocessable("invalid_model", m))?;
    let (model, pilot, masses) = built;
    let design = pilot.design().clone();
    let replaced = s
        .control
        .ask(|reply| Command::Remodel {
            config: Box::new(model.clone()),
            next: Box::new(pilot),
            masses,
            reply,
        })
        .await?
        .map_err(|e| match e {
            RemodelError::Fault => ApiError::conflict("in_fault", e.to_string()),
            RemodelError::Moving => ApiError::conflict(
                "not_at_rest",
                "the robot is not at rest; apply once it holds still",
            ),
        })?;
    // The old controller block is dropped here, off the control thread.
    drop(replaced);
    let model = std::sync::Arc::new(model);
    *s.model.config.write_locked() = model.clone();
    let gains = s.model.gains();
    *s.model.gains.locked() = std::sync::Arc::new(GainsInUse { gains, design });
    s.goals
        .ask(|reply| GoalCommand::Remodeled(Box::new((*model).clone()), reply))
        .await?;
    s.online.rebase(&model, s.snapshot().time);
    Ok(model)
}

/// A status as the API spells it.
pub fn status_word(s: crate::calibration::CalibrationStatus) -> String {
    serde_json::json!(s)
        .as_str()
        .unwrap_or_default()
        .to_string()
}
