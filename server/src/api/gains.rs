//! `GET /api/gains`, `PATCH /api/gains` ([`crate::ops::gains`]: merged,
//! validated, designed, then applied by the control loop at the start of a
//! tick), `GET /api/gains/lqr`.

use axum::extract::State;
use axum::response::Response;
use axum::Json;
use serde_json::Value;

use super::error::ErrorBody;
use super::json::JsonBody;
use super::AppState;
use crate::model::{lqr_report, Gains};
use crate::ops::{Caller, Operation};

/// The controller gains in use.
#[utoipa::path(get, path = "/api/gains", tag = "gains",
    responses((status = 200, description = "the gains in use", body = crate::model::Gains)))]
pub async fn get_gains(State(app): State<AppState>) -> Json<Gains> {
    Json(app.services().model.gains())
}

/// Change any subset of the gains; applied at a control tick without a step
/// in the cable forces.
#[utoipa::path(patch, path = "/api/gains", tag = "gains", request_body = crate::model::Gains,
    security(("bearer" = [])),
    responses((status = 200, description = "the full new gains", body = crate::model::Gains),
              (status = 400, description = "not JSON, wrong types or unknown fields", body = ErrorBody),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`goal_open`: a controller switch while a goal is open (queued, active or canceling), naming the goal; `calibrating`: a calibration runs; `gains_refused`: the loop refused them (in fault)", body = ErrorBody),
              (status = 422, description = "`invalid_gains`: unstable, non-finite or negative, naming the field: the gains in use stay", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn patch_gains(
    State(app): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    super::perform(&app, caller, Operation::gains(body)).await
}

/// The pendulum damping's LQR design: `A`, `B` (linearized at the hanging
/// equilibrium, eq. 42-44), `design_A`, `design_B`, `Q`, `R`, `K`
/// (`u_p = -K x_p`; state `[x y z theta phi xd yd zd thetad phid]`, input
/// `[Fx Fy Fz]`).
#[utoipa::path(get, path = "/api/gains/lqr", tag = "gains",
    responses((status = 200, description = "A 10x10, B 10x3, design_A, design_B, Q 10x10, R 3x3, K 3x10", body = Object)))]
pub async fn lqr(State(app): State<AppState>) -> Json<Value> {
    // The design in use, kept since start or the last change.
    Json(
        serde_json::to_value(lqr_report(&app.services().model.in_use().design)).unwrap_or_default(),
    )
}
