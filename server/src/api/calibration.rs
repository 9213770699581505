//! `/api/calibration`: start a calibration, follow it, cancel it, apply
//! what it found (docs/api.md, "Calibration"). Starting, canceling and
//! applying are operations ([`crate::ops::calibration`]); the reads come
//! from the calibration book the goals thread writes.

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::response::Response;
use axum::Json;
use serde_json::Value;

use super::error::{ApiError, ErrorBody};
use super::goals::{wait_deadline, WaitQuery};
use super::json::JsonBody;
use super::AppState;
use crate::calibration::{CalibrationRequest, CalibrationStatus, CalibrationView};
use crate::ops::calibration::unknown;
use crate::ops::{Caller, Operation};
use crate::sync::Locked;

/// Start a calibration: rest poses planned inside the safe workspace,
/// measured while still, the swing recorded where `l` or the masses are
/// asked for, the parameters fitted with their covariance.
#[utoipa::path(post, path = "/api/calibration", tag = "calibration",
    request_body = CalibrationRequest, security(("bearer" = [])),
    responses((status = 201, description = "the calibration, `running` (or `aborted` at once with the reason: poses unreachable from here)", body = CalibrationView),
              (status = 400, description = "not JSON, wrong types or unknown fields", body = ErrorBody),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`goal_open`, `in_fault` or `calibrating` (another runs)", body = ErrorBody),
              (status = 413, description = "body over 64 KiB", body = ErrorBody),
              (status = 422, description = "`invalid_calibration`: poses outside 6-100, an empty or unknown parameter list, a region outside the workspace; the message names the field", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn create(
    State(app): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    super::perform(&app, caller, Operation::calibrate(body)).await
}

/// Every calibration, oldest first.
#[utoipa::path(get, path = "/api/calibration", tag = "calibration",
    responses((status = 200, description = "every calibration, oldest first", body = [CalibrationView])))]
pub async fn list(State(app): State<AppState>) -> Json<Vec<CalibrationView>> {
    Json(book(&app).all())
}

fn book(app: &AppState) -> std::sync::MutexGuard<'_, crate::calibration::CalibrationBook> {
    // Written by the goals thread alone, which never panics holding it.
    app.services().calibrations.locked()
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
        let changed = app.services().goals.changed.notified();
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
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "`calibration_not_found`: unknown calibration id", body = ErrorBody),
              (status = 409, description = "`calibration_finished`: it has ended", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn cancel(
    State(app): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Response {
    super::perform(&app, caller, Operation::with_id("calibration_cancel", &id)).await
}

/// Apply a succeeded calibration: the identified values replace the
/// model's, the gains are designed anew and checked with every payload,
/// the estimator restarts from the sensors. At rest only.
#[utoipa::path(post, path = "/api/calibration/{id}/apply", tag = "calibration",
    params(("id" = u64, Path, description = "calibration id")),
    security(("bearer" = [])),
    responses((status = 200, description = "the new model, as GET /api/config", body = Object),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "`calibration_not_found`: unknown calibration id", body = ErrorBody),
              (status = 409, description = "`calibration_finished` (it did not succeed), `calibration_applied`, `goal_open`, `calibrating`, `in_fault` or `not_at_rest`", body = ErrorBody),
              (status = 422, description = "`invalid_model`: the identified model is not a valid config, or the gains are unstable with it; the model in use stays", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn apply(
    State(app): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Response {
    super::perform(&app, caller, Operation::with_id("calibration_apply", &id)).await
}

/// The on-line calibration: the running estimate of the geometry (the
/// pulleys and the encoders' zeros) fed by the rests of ordinary goals,
/// whether the residuals flag the model, and whether the estimate differs
/// from the model by more than its uncertainty allows (`proposal`).
#[utoipa::path(get, path = "/api/calibration/online", tag = "calibration",
    responses((status = 200, description = "the running estimate", body = cabletwin_core::calibration::online::OnlineEstimate)))]
pub async fn online(
    State(app): State<AppState>,
) -> Json<cabletwin_core::calibration::online::OnlineEstimate> {
    Json(app.services().online.estimate())
}

/// Apply the on-line calibration's proposal as a calibration's apply does:
/// the proposed pulleys and zeros replace the model's, the gains are
/// designed anew and checked with every payload. At rest with no goal open.
#[utoipa::path(post, path = "/api/calibration/online/apply", tag = "calibration",
    security(("bearer" = [])),
    responses((status = 200, description = "the new model, as GET /api/config", body = Object),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`no_proposal` (the estimate proposes nothing), `goal_open`, `calibrating`, `in_fault` or `not_at_rest`", body = ErrorBody),
              (status = 422, description = "`invalid_model`: the proposed model is not a valid config, or the gains are unstable with it; the model in use stays", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn online_apply(State(app): State<AppState>, caller: Caller) -> Response {
    super::perform(&app, caller, Ok(Operation::OnlineApply)).await
}
