//! `/api/calibration`: start a calibration, follow it, cancel it, apply
//! what it found (docs/api.md, "Calibration").
//!
//! The handlers check the request, make the session (its poses planned off
//! the async workers) and hand it to the goals thread, which runs it
//! ([`crate::goals::calibrate`]). Apply builds the new model's controller
//! (its gains designed anew and checked with every payload) off the
//! workers and hands it to the control loop, which takes it over at rest.
//! Starting and applying hold the planning and the gains locks: no goal is
//! planned and no gain changes in between.

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::{Extension, Json};
use cabletwin_core::calibration::session::Session;
use cabletwin_core::calibration::CalibrationError;
use serde_json::{json, Value};

use super::audit::AuditNote;
use super::error::{ApiError, ErrorBody};
use super::goals::{wait_deadline, WaitQuery};
use super::json::JsonBody;
use super::AppState;
use crate::calibration::{CalibrationRequest, CalibrationStatus, CalibrationView};
use crate::goals::calibrate::{Busy, CalibrationRefusal};
use crate::goals::keeper::GoalCommand;
use crate::pilot::Pilot;
use crate::runtime::control_loop::{Command, RemodelError};
use crate::sync::{Locked, RwLocked};

fn unknown(id: &str) -> ApiError {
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

/// Starts a calibration (shared with the WebSocket `calibrate`): `201` and
/// the calibration, `running` (or `aborted` at once with the reason when
/// its poses cannot be reached from where the robot is).
pub async fn start(app: &AppState, body: Value) -> Result<CalibrationView, ApiError> {
    let req: CalibrationRequest = super::json::from_value(body)?;
    let invalid = |e: CalibrationError| match e {
        CalibrationError::Invalid { field, message } => {
            ApiError::unprocessable("invalid_calibration", format!("`{field}`: {message}"))
        }
        other => ApiError::unprocessable("invalid_calibration", other.to_string()),
    };
    let req = req.checked().map_err(invalid)?;
    let _one_at_a_time = app.inner.planning.lock().await;
    let _gains_stay = app.inner.gains_lock.lock().await;
    let (cfg, gains) = (app.inner.config(), super::gains::current(app));
    let session = super::off_the_workers("planning the calibration's poses", move || {
        Session::new(&cfg, &gains, &req)
    })
    .await?
    .map_err(invalid)?;
    let view = app
        .ask_goals(|reply| GoalCommand::Calibrate(Box::new(session), reply))
        .await?
        .map_err(|e| busy(&e))?;
    super::durable(app).await?;
    Ok(view)
}

/// Cancels a calibration (shared with the WebSocket `calibration_cancel`).
pub async fn cancel_calibration(app: &AppState, id: u64) -> Result<CalibrationView, ApiError> {
    let v = app
        .ask_goals(|reply| GoalCommand::CancelCalibration(id, reply))
        .await?
        .map_err(|e| refused(&id.to_string(), e))?;
    super::durable(app).await?;
    Ok(v)
}

/// Applies a calibration's result (shared with the WebSocket
/// `calibration_apply`): the new model as `GET /api/config` shows it.
pub async fn apply_calibration(app: &AppState, id: u64) -> Result<Value, ApiError> {
    let _one_at_a_time = app.inner.planning.lock().await;
    let _gains_stay = app.inner.gains_lock.lock().await;
    let result = app
        .ask_goals(|reply| GoalCommand::Applicable(id, reply))
        .await?
        .map_err(|e| refused(&id.to_string(), e))?;
    let (cfg, gains) = (app.inner.config(), super::gains::current(app));
    let built = super::off_the_workers("designing the new model's controller", move || {
        let model = result.applied_to(&cfg);
        model
            .validate()
            .map_err(|e| format!("the identified model is not a valid config: {e}"))?;
        let pilot =
            Pilot::new(&model, &gains).map_err(|e| format!("the new model's controller: {e}"))?;
        crate::pilot::check_cell(&model, &gains, pilot.design())
            .map_err(|e| format!("the gains with the new model: {e}"))?;
        let masses: Vec<f64> = model.effective_payloads().iter().map(|p| p.mass).collect();
        Ok::<_, String>((model, pilot, masses))
    })
    .await?
    .map_err(|m| ApiError::unprocessable("invalid_model", m))?;
    let (model, pilot, masses) = built;
    let design = pilot.design().clone();
    let replaced = app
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
    *app.inner.model.write_locked() = model.clone();
    let gains = super::gains::current(app);
    *app.inner.gains.locked() = std::sync::Arc::new(super::GainsInUse { gains, design });
    app.ask_goals(|reply| GoalCommand::Applied(id, Box::new((*model).clone()), reply))
        .await?;
    super::durable(app).await?;
    Ok(super::config::config_json(&model, app.inner.plant))
}

/// Start a calibration: rest poses planned inside the safe workspace,
/// measured while still, the swing recorded where `l` or the masses are
/// asked for, the parameters fitted with their covariance.
#[utoipa::path(post, path = "/api/calibration", tag = "calibration",
    request_body = CalibrationRequest, security(("bearer" = [])),
    responses((status = 201, description = "the calibration, `running` (or `aborted` at once with the reason: poses unreachable from here)", body = CalibrationView),
              (status = 400, description = "not JSON, wrong types or unknown fields", body = ErrorBody),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`goal_open`, `in_fault` or `calibrating` (another runs)", body = ErrorBody),
              (status = 413, description = "body over 64 KiB", body = ErrorBody),
              (status = 422, description = "`invalid_calibration`: poses outside 6-100, an empty or unknown parameter list, a region outside the workspace; the message names the field", body = ErrorBody)))]
pub async fn create(
    State(app): State<AppState>,
    JsonBody(body): JsonBody<Value>,
) -> Result<(StatusCode, Extension<AuditNote>, Json<CalibrationView>), ApiError> {
    let v = start(&app, body).await?;
    let note = AuditNote(format!("calibration {} {}", v.id, status_word(v.status)));
    Ok((StatusCode::CREATED, Extension(note), Json(v)))
}

/// Every calibration, oldest first.
#[utoipa::path(get, path = "/api/calibration", tag = "calibration",
    responses((status = 200, description = "every calibration, oldest first", body = [CalibrationView])))]
pub async fn list(State(app): State<AppState>) -> Json<Vec<CalibrationView>> {
    Json(book(&app).all())
}

fn book(app: &AppState) -> std::sync::MutexGuard<'_, crate::calibration::CalibrationBook> {
    // Written by the goals thread alone, which never panics holding it.
    app.inner.calibrations.locked()
}

/// One calibration; with `wait`, as soon as it has finished (or after
/// `wait` seconds, as it is then).
#[utoipa::path(get, path = "/api/calibration/{id}", tag = "calibration",
    params(("id" = u64, Path, description = "calibration id"), WaitQuery),
    responses((status = 200, description = "the calibration", body = CalibrationView),
              (status = 400, description = "wait is not a number", body = ErrorBody),
              (status = 404, description = "unknown calibration id", body = ErrorBody),
              (status = 422, description = "wait outside [0, 60] s", body = ErrorBody)))]
pub async fn get_one(
    State(app): State<AppState>,
    Path(id): Path<String>,
    q: Result<Query<WaitQuery>, QueryRejection>,
) -> Result<Json<CalibrationView>, ApiError> {
    let deadline = wait_deadline(q)?;
    let n: u64 = id.parse().map_err(|_| unknown(&id))?;
    loop {
        // Registered before the look, so a change right after it is not missed.
        let changed = app.inner.goals_changed.notified();
        tokio::pin!(changed);
        changed.as_mut().enable();
        let v = book(&app).get(n).cloned().ok_or_else(|| unknown(&id))?;
        if v.status != CalibrationStatus::Running || tokio::time::Instant::now() >= deadline {
            return Ok(Json(v));
        }
        let _ = tokio::time::timeout_at(deadline, changed).await;
    }
}

/// Cancel a running calibration: the robot is brought to rest, the model
/// stays as it was.
#[utoipa::path(delete, path = "/api/calibration/{id}", tag = "calibration",
    params(("id" = u64, Path, description = "calibration id")),
    security(("bearer" = [])),
    responses((status = 200, description = "the calibration, canceled", body = CalibrationView),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "unknown calibration id", body = ErrorBody),
              (status = 409, description = "`calibration_finished`: it has ended", body = ErrorBody)))]
pub async fn cancel(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<(Extension<AuditNote>, Json<CalibrationView>), ApiError> {
    let n: u64 = id.parse().map_err(|_| unknown(&id))?;
    let v = cancel_calibration(&app, n).await?;
    Ok((
        Extension(AuditNote(format!("calibration {n} canceled"))),
        Json(v),
    ))
}

/// Apply a succeeded calibration: the identified values replace the
/// model's, the gains are designed anew and checked with every payload,
/// the estimator restarts from the sensors. At rest only.
#[utoipa::path(post, path = "/api/calibration/{id}/apply", tag = "calibration",
    params(("id" = u64, Path, description = "calibration id")),
    security(("bearer" = [])),
    responses((status = 200, description = "the new model, as GET /api/config", body = Object),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "unknown calibration id", body = ErrorBody),
              (status = 409, description = "`calibration_finished` (it did not succeed), `calibration_applied`, `goal_open`, `calibrating`, `in_fault` or `not_at_rest`", body = ErrorBody),
              (status = 422, description = "`invalid_model`: the identified model is not a valid config, or the gains are unstable with it; the model in use stays", body = ErrorBody)))]
pub async fn apply(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<(Extension<AuditNote>, Json<Value>), ApiError> {
    let n: u64 = id.parse().map_err(|_| unknown(&id))?;
    let cfg = apply_calibration(&app, n).await?;
    Ok((
        Extension(AuditNote(format!("calibration {n} applied"))),
        Json(cfg),
    ))
}

/// A status as the API spells it.
pub fn status_word(s: CalibrationStatus) -> String {
    json!(s).as_str().unwrap_or_default().to_string()
}
