//! `POST /api/sim/faults`, `GET /api/sim/faults`: sensor faults injected
//! into the simulated plant ([`crate::ops::faults`]), to see the estimator
//! and the controller ride through them; `PATCH /api/sim/plant`: the
//! simulated plant's true values changed while it runs
//! ([`crate::ops::sim_plant`]).

use axum::extract::State;
use axum::response::Response;
use axum::Json;
use serde_json::Value;

use super::error::{ApiError, ErrorBody};
use super::json::JsonBody;
use super::AppState;
use crate::ops::faults::FaultBody;
use crate::ops::injected::FaultView;
use crate::ops::{Caller, Operation};
use crate::sync::Locked;

/// Injects a fault into the simulated plant, starting now.
#[utoipa::path(post, path = "/api/sim/faults", tag = "robot", request_body = FaultBody,
    security(("bearer" = [])),
    responses(
        (status = 201, description = "injected; it acts from now", body = FaultView),
        (status = 400, description = "not a JSON object, or an unknown field", body = ErrorBody),
        (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
        (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
        (status = 409, description = "`not_simulated`: the plant is hardware; `faults_full`: 64 faults are active or still to come", body = ErrorBody),
        (status = 413, description = "body over the size limit", body = ErrorBody),
        (status = 422, description = "`invalid_fault`: an unknown sensor, index or kind, or a duration or magnitude out of range (nothing injected)", body = ErrorBody),
        (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn inject(
    State(app): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    super::perform(&app, caller, Operation::fault(body)).await
}

/// The faults injected since start (the last 1,000), oldest first, each
/// with whether it acts now.
#[utoipa::path(get, path = "/api/sim/faults", tag = "robot",
    responses((status = 200, description = "every fault injected", body = [FaultView])))]
pub async fn list(State(app): State<AppState>) -> Result<Json<Vec<FaultView>>, ApiError> {
    let now = app.snapshot().time;
    let list = app.services().control.faults.locked();
    Ok(Json(
        list.iter()
            .map(|f| FaultView {
                active: now + 1e-9 >= f.start && now < f.end - 1e-9,
                ..f.clone()
            })
            .collect(),
    ))
}

/// Changes the simulated plant's true values (any subset of the `[plant]`
/// fields) from the next control period on: the drift a real cell has (a
/// pulley's mount settling, a cable stretching). The model the controller
/// uses stays; `GET /api/config`'s `plant` shows the new values.
#[utoipa::path(patch, path = "/api/sim/plant", tag = "robot",
    request_body = cabletwin_core::config::PlantTable,
    security(("bearer" = [])),
    responses(
        (status = 200, description = "the plant's true values now: {\"pulleys\", \"l\", \"m1\", \"m2\", \"cable_offsets\"}", body = Object),
        (status = 400, description = "`invalid_body`: not a JSON object, an unknown field or a wrong type", body = ErrorBody),
        (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
        (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
        (status = 409, description = "`not_simulated`: the plant is hardware", body = ErrorBody),
        (status = 413, description = "body over the size limit", body = ErrorBody),
        (status = 422, description = "`invalid_plant`: a value the config's `[plant]` table refuses, named (nothing changed)", body = ErrorBody),
        (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn patch_plant(
    State(app): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    super::perform(
        &app,
        caller,
        crate::ops::sim_plant::read(body).map(Operation::SimPlant),
    )
    .await
}
