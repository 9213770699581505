//! `POST /api/debug/loop`: the tests' triggers of the control loop's
//! failures (its panic, a stall, a non-finite command), so the supervision
//! can be shown to work. The route exists only on a server started with
//! the hidden `serve --debug-hooks` (and the loop acts on them only then);
//! it is not in the OpenAPI document. Never on a production server.

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};

use super::AppState;
use crate::ops::ApiError;
use crate::runtime::control_loop::{Command, DebugHook};

/// The body: `{"hook": "panic"}`, `{"hook": "stall", "seconds": 0.5}`
/// (at most 10 s), `{"hook": "nan"}` (the next command),
/// `{"hook": "nan_reading"}` (the next reading that holds a cable length).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HookRequest {
    hook: String,
    seconds: Option<f64>,
}

/// Hands the hook to the loop (acted on at its next period); 202.
pub async fn loop_hook(
    State(app): State<AppState>,
    Json(r): Json<HookRequest>,
) -> Result<(StatusCode, Json<Value>), ApiError> {
    let hook = match (r.hook.as_str(), r.seconds) {
        ("panic", None) => DebugHook::Panic,
        ("nan", None) => DebugHook::NanCommand,
        ("nan_reading", None) => DebugHook::NanReading,
        ("stall", Some(s)) if s.is_finite() && s > 0.0 && s <= 10.0 => {
            DebugHook::Stall(std::time::Duration::from_secs_f64(s))
        }
        ("stall", _) => {
            return Err(ApiError::unprocessable(
                "invalid_hook",
                "stall needs `seconds` in (0, 10]",
            ))
        }
        (h, _) => {
            return Err(ApiError::unprocessable(
                "invalid_hook",
                format!(
                "unknown hook `{h}` (panic, stall, nan, nan_reading; only stall takes `seconds`)"
            ),
            ))
        }
    };
    app.services()
        .control
        .commands
        .try_send(Command::Debug(hook))
        .map_err(|_| ApiError::loop_unavailable())?;
    Ok((StatusCode::ACCEPTED, Json(json!({"hook": r.hook}))))
}
