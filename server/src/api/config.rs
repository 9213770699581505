//! `GET /api/config`.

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
    Json(config_json(&app.inner.config, app.inner.plant))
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
