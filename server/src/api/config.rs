//! `GET /api/config` and `GET /api/config.toml`.

use axum::extract::State;
use axum::Json;
use serde_json::Value;

use super::AppState;
use crate::ops::config::config_json;
use crate::plant::PlantKind;

/// The configuration in use: the model of the robot (what the controller
/// and the estimator use), sensors, disturbance profile, limits,
/// controller, with the field names of the `--config` TOML file; on the
/// simulated plant also `plant`, the values the simulation really has
/// (the `[plant]` table over the model).
#[utoipa::path(get, path = "/api/config", tag = "robot",
    responses((status = 200, description = "the configuration in use (same fields as the --config TOML); `plant`: the simulated plant's true pulleys, l, m1, m2 and cable_offsets (simulated plant only)", body = Object)))]
pub async fn config(State(app): State<AppState>) -> Json<Value> {
    Json(config_json(
        &app.services().config(),
        app.services().model.plant,
    ))
}

/// The model in use as a `--config` file: what to keep after a calibration
/// was applied (a restart reads the config file again). On hardware without
/// the `[plant]` table (the simulated cell's truth, unused there).
#[utoipa::path(get, path = "/api/config.toml", tag = "robot",
    responses((status = 200, description = "the model in use as a TOML config file (`serve --config` reads it back)", content_type = "application/toml", body = String),
              (status = 500, description = "the config could not be written as TOML", body = super::error::ErrorBody)))]
pub async fn config_toml(
    State(app): State<AppState>,
) -> Result<([(axum::http::header::HeaderName, &'static str); 1], String), super::error::ApiError> {
    let mut cfg = (*app.services().config()).clone();
    if app.services().model.plant != PlantKind::Sim {
        cfg.plant = None;
    }
    let text = toml::to_string(&cfg).map_err(|e| {
        super::error::ApiError::new(
            axum::http::StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("the config as TOML: {e}"),
        )
    })?;
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/toml")],
        text,
    ))
}
