//! `GET /api/config`.

use axum::extract::State;
use axum::Json;

use super::AppState;

/// The configuration in use: robot, sensors, disturbance profile, limits,
/// controller, with the field names of the `--config` TOML file.
#[utoipa::path(get, path = "/api/config", tag = "robot",
    responses((status = 200, description = "the configuration in use (same fields as the --config TOML)", body = Object)))]
pub async fn config(State(app): State<AppState>) -> Json<serde_json::Value> {
    Json(serde_json::to_value(&app.inner.config).unwrap_or_default())
}
