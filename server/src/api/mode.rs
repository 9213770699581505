//! `POST /api/stop` and `POST /api/recover` ([`crate::ops::mode`]).

use axum::extract::State;
use axum::response::Response;

use super::error::ErrorBody;
use super::AppState;
use crate::ops::mode::ModeAnswer;
use crate::ops::{Caller, Operation};

/// Cancel every goal and hold the reflector where it comes to rest.
#[utoipa::path(post, path = "/api/stop", tag = "goals", security(("bearer" = [])),
    responses((status = 200, description = "every goal canceled", body = ModeAnswer),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn stop(State(app): State<AppState>, caller: Caller) -> Response {
    super::perform(&app, caller, Ok(Operation::Stop)).await
}

/// Leave `fault` once the plant answers again; a fault never clears by itself.
#[utoipa::path(post, path = "/api/recover", tag = "server", security(("bearer" = [])),
    responses((status = 200, description = "not (or no longer) in fault", body = ModeAnswer),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`plant_silent`: the plant is still silent; `recover_refused`: a fresh controller could not be built", body = ErrorBody),
              (status = 503, description = "`control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn recover(State(app): State<AppState>, caller: Caller) -> Response {
    super::perform(&app, caller, Ok(Operation::Recover)).await
}
