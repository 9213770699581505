//! Stop and recover: the server's mode.

use serde::Serialize;
use utoipa::ToSchema;

use super::error::ApiError;
use super::services::{off_the_workers, Services};
use crate::pilot::Pilot;
use crate::runtime::control_loop::{Command, CommandError};
use crate::runtime::snapshot::Mode;

/// Answer of stop and recover.
#[derive(Debug, Serialize, ToSchema)]
pub struct ModeAnswer {
    /// The mode after the command.
    pub mode: Mode,
}

/// Cancels every goal and comes to rest (REST, the WebSocket's `stop`, OPC
/// UA's `Stop`): on the stop's own path to the loop, answered once the loop
/// has acted, waiting on neither the goals thread (which drops its queue
/// when it next looks, its book and journal records following) nor the
/// journal (the audit's record is written after the answer).
pub async fn stop(s: &Services, quick: bool) -> Result<ModeAnswer, ApiError> {
    s.control.stop(quick).await?;
    Ok(ModeAnswer {
        mode: s.snapshot().mode,
    })
}

/// Leaves fault once the plant answers again (shared with the WebSocket `recover`).
pub async fn recover(s: &Services) -> Result<ModeAnswer, ApiError> {
    if s.snapshot().mode != Mode::Fault {
        return Ok(ModeAnswer {
            mode: s.snapshot().mode,
        });
    }
    // The fresh controller (its LQR solved) is built here, on the blocking
    // pool, never on the control thread; gain changes wait meanwhile.
    let _serial = s.model.gains_lock.lock().await;
    let (cfg, gains) = (s.config(), s.model.gains());
    let fresh = off_the_workers("building the controller", move || {
        Pilot::fresh_controller(&cfg, &gains)
    })
    .await?
    .map_err(|e| ApiError::conflict("recover_refused", e.to_string()))?;
    match s
        .control
        .ask(|reply| Command::Recover {
            fresh: Box::new(fresh),
            reply,
        })
        .await?
    {
        Ok(_replaced) => Ok(ModeAnswer {
            mode: if s.snapshot().mode == Mode::Fault {
                Mode::Holding
            } else {
                s.snapshot().mode
            },
        }),
        Err(CommandError::PlantSilent) => Err(ApiError::conflict(
            "plant_silent",
            "the plant still sends no valid sensor frames; the fault stays",
        )),
    }
}
