//! `GET /api/config` and `GET /api/config.toml`.

use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};

use super::AppState;
use crate::plant::PlantKind;

/// The configuration in use: the model of the robot (what the controller
/// and the estimator use), sensors, disturbance profile, limits,
/// controller, with the field names of the `--config` TOML file; on the
/// simulated plant also `plant`, the values the simulation really has
/// (the `[plant]` table over the model).
#[utoipa::path(get, path = "/api/config", tag = "robot",
    responses((status = 200, description = "the configuration in use (same fields as the --config TOML); `plant`: the simulated plant's true pulleys, l, m1, m2 and cable_offsets (simulated plant only)", body = Object)))]
pub async fn config(State(app): State<AppState>) -> Json<Value> {
    Json(config_json(&app.inner.config(), app.inner.plant))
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
    let mut cfg = (*app.inner.config()).clone();
    if app.inner.plant != PlantKind::Sim {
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

/// The config as `GET /api/config` shows it.
pub fn config_json(cfg: &crate::pilot::Config, plant: PlantKind) -> Value {
    let mut v = serde_json::to_value(cfg).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.remove("plant");
        if plant == PlantKind::Sim {
            let p = cfg.plant();
            o.insert(
                "plant".into(),
                json!({
                    "pulleys": p.pulleys,
                    "l": p.l,
                    "m1": p.m1,
                    "m2": p.m2,
                    "cable_offsets": p.cable_offsets,
                }),
            );
        }
    }
    v
}
