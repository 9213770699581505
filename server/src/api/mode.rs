//! `POST /api/stop` and `POST /api/recover` ([`crate::ops::mode`]).

use axum::extract::State;
use axum::response::Response;

use super::error::ErrorBody;
use super::json::OptionalJsonBody;
use super::AppState;
use crate::ops::mode::ModeAnswer;
use crate::ops::{Caller, Operation};

/// Body of `POST /api/stop` (optional: no body, `{}` and
/// `{"quick": false}` are the same stop).
#[derive(Debug, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StopRequest {
    /// The drives' quick stop instead of the reference brought to rest:
    /// the plant is sent no more forces, its drives ramp the winches to
    /// rest and hold the cable lengths (the connection point stops within
    /// centimetres, the pendulum swings on), and the server is in `fault`
    /// ("quick stop") until `POST /api/recover` takes over from where the
    /// cell stands. Default false.
    pub quick: Option<bool>,
}

/// Cancel every goal and hold the reflector where it comes to rest; with
/// `{"quick": true}`, the drives' quick stop.
#[utoipa::path(post, path = "/api/stop", tag = "goals", security(("bearer" = [])),
    request_body = Option<StopRequest>,
    responses((status = 200, description = "every goal canceled; the mode after it (`fault` after a quick stop)", body = ModeAnswer),
              (status = 400, description = "`invalid_body`: not JSON, a field other than `quick`, or `quick` not a boolean", body = ErrorBody),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 503, description = "`control_loop_unavailable`: the control loop did not act on it within 2 s", body = ErrorBody)))]
pub async fn stop(
    State(app): State<AppState>,
    caller: Caller,
    body: Result<OptionalJsonBody, super::error::ApiError>,
) -> Response {
    let op = body.and_then(|OptionalJsonBody(b)| Operation::stop(b));
    super::perform(&app, caller, op).await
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
