//! `GET /api/telemetry?seconds=N`.

use axum::extract::{Query, State};
use axum::Json;
use serde::Deserialize;
use utoipa::IntoParams;

use super::error::ApiError;
use super::AppState;
use crate::runtime::telemetry::TELEMETRY_SPAN_S;
use crate::sync::Locked;

/// Query of `GET /api/telemetry`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TelemetryQuery {
    /// Seconds of simulated time back from the newest sample (default 10,
    /// at most the ring's span of 120 s).
    #[param(exclusive_minimum = 0.0, maximum = 120.0)]
    pub seconds: Option<f64>,
}

/// Recent history, one array per numeric state field, sampled at 100 Hz of
/// simulated time (`sample_rate_hz`); vectors as arrays of `[x, y, z]`.
#[utoipa::path(get, path = "/api/telemetry", tag = "robot", params(TelemetryQuery),
    responses((status = 200, description = "columns of recent samples", body = crate::runtime::telemetry::Columns),
              (status = 400, description = "seconds is not a number", body = super::error::ErrorBody),
              (status = 422, description = "seconds out of range", body = super::error::ErrorBody)))]
pub async fn telemetry(
    State(app): State<AppState>,
    q: Result<Query<TelemetryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<crate::runtime::telemetry::Columns>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request("invalid_query", e.body_text()))?;
    let seconds = q.seconds.unwrap_or(10.0);
    if !seconds.is_finite() || seconds <= 0.0 || seconds > TELEMETRY_SPAN_S {
        return Err(ApiError::unprocessable(
            "invalid_seconds",
            format!("seconds must be in (0, {TELEMETRY_SPAN_S}] (the ring's span)"),
        ));
    }
    let ring = app.inner.ring.locked();
    Ok(Json(ring.columns(seconds)))
}
