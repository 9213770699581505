//! A gains patch: any subset of the gains object, merged into the gains in
//! use (objects field by field, arrays and numbers replaced whole), parsed
//! (400 for wrong types or unknown fields) and validated (422 for unstable
//! poles, non-finite numbers or negative weights), and only then handed to
//! the control loop, which applies it at the start of a tick. A refused
//! patch leaves the gains in use as they were.

use std::sync::Arc;

use serde_json::Value;

use super::error::ApiError;
use super::json::from_value;
use super::services::{off_the_workers, GainsInUse, Services};
use crate::model::{design, Gains};
use crate::runtime::control_loop::Command;
use crate::sync::Locked;

fn merge(into: &mut Value, patch: Value) {
    match (into, patch) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, v) in b {
                match a.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        a.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// `patch` (any subset of the gains object) merged into `gains` and parsed:
/// 400 for a patch that is not an object, wrong types or unknown fields, 422
/// for an unknown controller name. Not validated (the design does that).
pub fn merged(gains: &Gains, patch: Value) -> Result<Gains, ApiError> {
    check_patch(&patch)?;
    let mut v = serde_json::to_value(gains).unwrap_or_default();
    merge(&mut v, patch);
    from_value(v)
}

/// What a patch can be refused for before it meets the gains in use: 400
/// for a patch that is not an object, 422 for an unknown controller name.
pub fn check_patch(patch: &Value) -> Result<(), ApiError> {
    if !patch.is_object() {
        return Err(ApiError::bad_request(
            "invalid_body",
            "a gains patch is a JSON object with any subset of the gains fields",
        ));
    }
    // A controller is a name, not a shape: an unknown one is a refused
    // gain (422 naming the field), as the design's refusals are.
    if let Some(Value::String(name)) = patch.get("controller") {
        if let Err(e) = name.parse::<cabletwin_core::ControllerKind>() {
            return Err(ApiError::unprocessable(
                "invalid_gains",
                format!("gains field `controller`: {e}"),
            ));
        }
    }
    Ok(())
}

/// The audit's summary of a gains patch: the fields it sets,
/// `gains: controller, damping`.
pub fn gains_summary(patch: &Value) -> String {
    let keys: Vec<&str> = patch
        .as_object()
        .map(|o| o.keys().map(String::as_str).collect())
        .unwrap_or_default();
    format!("gains: {}", keys.join(", "))
}

/// Merges, validates and applies a gains patch (shared by REST and the
/// WebSocket `gains` command). Returns the full new gains.
pub async fn patch(s: &Services, patch: Value) -> Result<Gains, ApiError> {
    let _serial = s.model.gains_lock.lock().await;
    let old = s.model.gains();
    let new = merged(&old, patch)?;
    // A calibration runs with the gains it started with (its swing is
    // replayed with them); it starts holding this lock, so none starts
    // between this look and the change.
    let running = s.calibrations.locked().running().map(|c| c.id);
    if let Some(id) = running {
        return Err(ApiError::conflict(
            "calibrating",
            format!(
                "calibration {id} is running with the gains in use; they cannot change until it \
                 has ended (DELETE /api/calibration/{id} cancels it)"
            ),
        ));
    }
    // Every open goal was planned and is run for the controller in use: a
    // switch waits until none is open. Held until the switch is applied, so
    // no goal is planned meanwhile for the controller that goes.
    let _no_goal_planned = if new.controller != old.controller {
        let planning = s.goals.planning.lock().await;
        let book = s.goals.book.locked();
        if let Some(g) = book.first_open() {
            return Err(ApiError::conflict(
                "goal_open",
                format!(
                    "gains field `controller` cannot change while goal {} is open ({}): \
                     its stages were planned for {}; cancel it (POST /api/stop cancels \
                     every goal) or wait until it has ended",
                    g.id,
                    g.progress_words(),
                    old.controller
                ),
            ));
        }
        Some(planning)
    } else {
        None
    };
    // Validation and the LQR design (with the coupled stability check) run
    // on the blocking pool: off the control thread and the async workers.
    let d = {
        let (cfg, gains) = (s.config(), new.clone());
        off_the_workers("the gains design", move || design(&cfg, &gains))
            .await?
            .map_err(|e| ApiError::unprocessable("invalid_gains", e.to_string()))?
    };
    let taken = Arc::new(GainsInUse {
        gains: new.clone(),
        design: d.clone(),
    });
    // The record first: a change whose record cannot be committed is
    // refused before it takes effect (503 journal_failed, the gains in use
    // stay); a change the loop then refuses gets the old gains recorded
    // back.
    s.journal.gains(&new);
    s.durable().await?;
    let taken_by_the_loop = s
        .control
        .ask(|reply| Command::SetGains {
            gains: Box::new(new.clone()),
            design: Box::new(d),
            reply,
        })
        .await
        .and_then(|r| r.map_err(|e| ApiError::conflict("gains_refused", e.to_string())));
    if let Err(e) = taken_by_the_loop {
        s.journal.gains(&old);
        if let Err(j) = s.durable().await {
            tracing::error!(
                "gains refused by the loop ({}), and the gains in use could not be recorded \
                 back: {}; the journal names gains that were never used",
                e.message,
                j.message
            );
        }
        return Err(e);
    }
    *s.model.gains.locked() = taken;
    Ok(new)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn merge_is_deep_for_objects_and_whole_for_arrays() {
        let mut v = json!({"position": {"poles": [-1, -2]}, "damping": {"enabled": true, "q": [1, 2]}, "integral": 0});
        merge(
            &mut v,
            json!({"damping": {"q": [5]}, "integral": 3, "position": {"poles": [-4, -4]}}),
        );
        assert_eq!(
            v,
            json!({"position": {"poles": [-4, -4]}, "damping": {"enabled": true, "q": [5]}, "integral": 3})
        );
    }
}
