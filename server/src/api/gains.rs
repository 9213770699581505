//! `GET /api/gains`, `PATCH /api/gains`, `GET /api/gains/lqr`.
//!
//! A PATCH body is any subset of the gains object: it is merged into the
//! gains in use (objects field by field, arrays and numbers replaced whole),
//! the result is parsed (400 for wrong types or unknown fields) and validated
//! (422 for unstable poles, non-finite numbers or negative weights), and only
//! then handed to the control loop, which applies it at the start of a tick.
//! A refused PATCH leaves the gains in use as they were.

use std::sync::Arc;

use axum::extract::State;
use axum::{Extension, Json};
use serde_json::Value;

use super::audit::{gains_summary, AuditNote};
use super::error::{ApiError, ErrorBody};
use super::json::{from_value, JsonBody};
use super::{AppState, GainsInUse};
use crate::pilot::{design, lqr_report, Gains};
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

/// The gains in use and their design (also after a panic elsewhere
/// poisoned their lock).
pub fn in_use(app: &AppState) -> Arc<GainsInUse> {
    app.inner.gains.locked().clone()
}

/// The gains in use.
pub fn current(app: &AppState) -> Gains {
    in_use(app).gains.clone()
}

/// `patch` (any subset of the gains object) merged into `gains` and parsed:
/// 400 for a patch that is not an object, wrong types or unknown fields, 422
/// for an unknown controller name. Not validated (the design does that).
pub fn merged(gains: &Gains, patch: Value) -> Result<Gains, ApiError> {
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
    let mut v = serde_json::to_value(gains).unwrap_or_default();
    merge(&mut v, patch);
    from_value(v)
}

/// Merges, validates and applies a gains patch (shared by REST and the
/// WebSocket `gains` command). Returns the full new gains.
pub async fn patch(app: &AppState, patch: Value) -> Result<Gains, ApiError> {
    let _serial = app.inner.gains_lock.lock().await;
    let old = current(app);
    let new = merged(&old, patch)?;
    // A calibration runs with the gains it started with (its swing is
    // replayed with them); it starts holding this lock, so none starts
    // between this look and the change.
    let running = app.inner.calibrations.locked().running().map(|c| c.id);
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
        let planning = app.inner.planning.lock().await;
        let book = app.inner.goals.locked();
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
        let (cfg, gains) = (app.inner.config(), new.clone());
        super::off_the_workers("the gains design", move || design(&cfg, &gains))
            .await?
            .map_err(|e| ApiError::unprocessable("invalid_gains", e.to_string()))?
    };
    let taken = Arc::new(GainsInUse {
        gains: new.clone(),
        design: d.clone(),
    });
    app.ask(|reply| Command::SetGains {
        gains: Box::new(new.clone()),
        design: Box::new(d),
        reply,
    })
    .await?
    .map_err(|e| ApiError::conflict("gains_refused", e.to_string()))?;
    *app.inner.gains.locked() = taken;
    app.inner.journal.gains(&new);
    super::durable(app).await?;
    Ok(new)
}

/// The controller gains in use.
#[utoipa::path(get, path = "/api/gains", tag = "gains",
    responses((status = 200, description = "the gains in use", body = crate::pilot::Gains)))]
pub async fn get_gains(State(app): State<AppState>) -> Json<Gains> {
    Json(current(&app))
}

/// Change any subset of the gains; applied at a control tick without a step
/// in the cable forces.
#[utoipa::path(patch, path = "/api/gains", tag = "gains", request_body = crate::pilot::Gains,
    security(("bearer" = [])),
    responses((status = 200, description = "the full new gains", body = crate::pilot::Gains),
              (status = 400, description = "not JSON, wrong types or unknown fields", body = ErrorBody),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "`goal_open`: a controller switch while a goal is open (queued, active or canceling), naming the goal; `calibrating`: a calibration runs", body = ErrorBody),
              (status = 422, description = "unstable, non-finite or negative: the gains in use stay", body = ErrorBody)))]
pub async fn patch_gains(
    State(app): State<AppState>,
    JsonBody(body): JsonBody<Value>,
) -> Result<(Extension<AuditNote>, Json<Gains>), ApiError> {
    let note = AuditNote(gains_summary(&body));
    let g = patch(&app, body).await?;
    Ok((Extension(note), Json(g)))
}

/// The pendulum damping's LQR design: `A`, `B` (linearized at the hanging
/// equilibrium, eq. 42-44), `design_A`, `design_B`, `Q`, `R`, `K`
/// (`u_p = -K x_p`; state `[x y z theta phi xd yd zd thetad phid]`, input
/// `[Fx Fy Fz]`).
#[utoipa::path(get, path = "/api/gains/lqr", tag = "gains",
    responses((status = 200, description = "A 10x10, B 10x3, design_A, design_B, Q 10x10, R 3x3, K 3x10", body = Object)))]
pub async fn lqr(State(app): State<AppState>) -> Json<Value> {
    // The design in use, kept since start or the last change.
    Json(serde_json::to_value(lqr_report(&in_use(&app).design)).unwrap_or_default())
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
