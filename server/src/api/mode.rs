//! `POST /api/stop` and `POST /api/recover`.

use axum::extract::State;
use axum::{Extension, Json};
use serde::Serialize;
use serde_json::json;
use utoipa::ToSchema;

use super::audit::AuditNote;
use super::error::{ApiError, ErrorBody};
use super::AppState;
use crate::goals::keeper::GoalCommand;
use crate::pilot::Pilot;
use crate::runtime::control_loop::{Command, CommandError};
use crate::runtime::snapshot::Mode;

/// Answer of stop and recover.
#[derive(Debug, Serialize, ToSchema)]
pub struct ModeAnswer {
    /// The mode after the command.
    pub mode: Mode,
}

/// Cancels every goal and comes to rest (shared with the WebSocket `stop`).
pub async fn do_stop(app: &AppState) -> Result<ModeAnswer, ApiError> {
    app.ask_goals(GoalCommand::Stop).await?;
    // The goals canceled are on disk before the answer says so.
    super::durable(app).await?;
    Ok(ModeAnswer {
        mode: app.snapshot().mode,
    })
}

/// Leaves fault once the plant answers again (shared with the WebSocket `recover`).
pub async fn do_recover(app: &AppState) -> Result<ModeAnswer, ApiError> {
    if app.snapshot().mode != Mode::Fault {
        return Ok(ModeAnswer {
            mode: app.snapshot().mode,
        });
    }
    // The fresh controller (its LQR solved) is built here, on the blocking
    // pool, never on the control thread; gain changes wait meanwhile.
    let _serial = app.inner.gains_lock.lock().await;
    let (cfg, gains) = (app.inner.config(), super::gains::current(app));
    let fresh = super::off_the_workers("building the controller", move || {
        Pilot::fresh_controller(&cfg, &gains)
    })
    .await?
    .map_err(|e| ApiError::conflict("recover_refused", e.to_string()))?;
    match app
        .ask(|reply| Command::Recover {
            fresh: Box::new(fresh),
            reply,
        })
        .await?
    {
        Ok(_replaced) => Ok(ModeAnswer {
            mode: if app.snapshot().mode == Mode::Fault {
                Mode::Holding
            } else {
                app.snapshot().mode
            },
        }),
        Err(CommandError::PlantSilent) => Err(ApiError::conflict(
            "plant_silent",
            "the plant still sends no valid sensor frames; the fault stays",
        )),
    }
}

/// Cancel every goal and hold the reflector where it comes to rest.
#[utoipa::path(post, path = "/api/stop", tag = "goals", security(("bearer" = [])),
    responses((status = 200, description = "every goal canceled", body = ModeAnswer),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody)))]
pub async fn stop(
    State(app): State<AppState>,
) -> Result<(Extension<AuditNote>, Json<ModeAnswer>), ApiError> {
    let m = do_stop(&app).await?;
    Ok((
        Extension(AuditNote("stop: every goal canceled".into())),
        Json(m),
    ))
}

/// Leave `fault` once the plant answers again; a fault never clears by itself.
#[utoipa::path(post, path = "/api/recover", tag = "server", security(("bearer" = [])),
    responses((status = 200, description = "not (or no longer) in fault", body = ModeAnswer),
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 409, description = "the plant is still silent", body = ErrorBody)))]
pub async fn recover(
    State(app): State<AppState>,
) -> Result<(Extension<AuditNote>, Json<ModeAnswer>), ApiError> {
    let m = do_recover(&app).await?;
    let note = AuditNote(format!("recover: {}", json!(m.mode)));
    Ok((Extension(note), Json(m)))
}
