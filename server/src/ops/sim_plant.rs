//! The simulated plant's true values changed while it runs (`PATCH
//! /api/sim/plant`): the drift a real cell has (a pulley's mount settling,
//! a cable stretching), to try the on-line calibration
//! ([`crate::calibration::online`]) and the estimator against. The model
//! the controller uses does not change; the plant's `[plant]` table does.

use serde_json::{json, Value};

use super::error::ApiError;
use super::services::Services;
use crate::model::Config;
use crate::plant::PlantKind;
use crate::runtime::control_loop::Command;
use crate::sync::RwLocked;
use cabletwin_core::config::PlantTable;

/// Reads a patch of the `[plant]` table: 400 for what is not an object of
/// its fields (an unknown field, a wrong type), with serde's words naming
/// the field.
pub fn read(body: Value) -> Result<PlantTable, ApiError> {
    if !body.is_object() {
        return Err(ApiError::bad_request(
            "invalid_body",
            "a plant patch is a JSON object of the [plant] fields: pulleys, l, m1, m2, \
             cable_offsets",
        ));
    }
    super::json::from_value(body)
}

/// The plant's true values as `GET /api/config`'s `plant` shows them.
pub fn plant_json(cfg: &Config) -> Value {
    let p = cfg.plant();
    json!({
        "pulleys": p.pulleys,
        "l": p.l,
        "m1": p.m1,
        "m2": p.m2,
        "cable_offsets": p.cable_offsets,
    })
}

/// The summary the audit keeps: `plant: l 0.31, pulleys changed`.
pub fn summary(patch: &PlantTable) -> String {
    let mut parts = Vec::new();
    if let Some(p) = patch.pulleys {
        parts.push(format!("pulleys {p:?}"));
    }
    if let Some(l) = patch.l {
        parts.push(format!("l {l}"));
    }
    if let Some(m) = patch.m1 {
        parts.push(format!("m1 {m}"));
    }
    if let Some(m) = patch.m2 {
        parts.push(format!("m2 {m}"));
    }
    if let Some(o) = patch.cable_offsets {
        parts.push(format!("cable_offsets {o:?}"));
    }
    if parts.is_empty() {
        "plant: nothing changed".into()
    } else {
        format!("plant: {}", parts.join(", "))
    }
}

/// Changes the simulated plant's true values to `patch` over the ones it
/// has, validated as the config's `[plant]` table is (422 `invalid_plant`
/// naming the field, nothing changed); answers the plant's values once
/// the control loop has taken them (they act from its next period).
pub async fn patch(s: &Services, patch: PlantTable) -> Result<Value, ApiError> {
    if s.model.plant != PlantKind::Sim {
        return Err(ApiError::conflict(
            "not_simulated",
            "the plant's true values are the simulated plant's; this server drives hardware",
        ));
    }
    // One change of the model's config at a time (a calibration's apply
    // takes the same lock).
    let _one_at_a_time = s.model.gains_lock.lock().await;
    let cfg = s.config();
    let truth = cfg.plant();
    let mut next = (*cfg).clone();
    next.plant = Some(PlantTable {
        pulleys: Some(patch.pulleys.unwrap_or(truth.pulleys)),
        l: Some(patch.l.unwrap_or(truth.l)),
        m1: Some(patch.m1.unwrap_or(truth.m1)),
        m2: Some(patch.m2.unwrap_or(truth.m2)),
        cable_offsets: Some(patch.cable_offsets.unwrap_or(truth.cable_offsets)),
    });
    let valid = next
        .clone()
        .validated()
        .map_err(|e| ApiError::unprocessable("invalid_plant", e.to_string()))?;
    let old = s
        .control
        .ask(|reply| Command::SetPlant {
            model: Box::new(valid),
            reply,
        })
        .await?
        .map_err(|_| {
            ApiError::conflict(
                "not_simulated",
                "the plant's true values are the simulated plant's; this server drives hardware",
            )
        })?;
    // The plant's former model is dropped here, off the control thread.
    drop(old);
    let body = plant_json(&next);
    *s.model.config.write_locked() = std::sync::Arc::new(next);
    Ok(body)
}
