//! The handles an operation runs against: the model in use, the control
//! loop, the goals thread with its book, the calibrations, the journal.
//! Each is the way in to one owner of state (ARCHITECTURE.md, "One owner per
//! piece of state"); no transport reaches past them.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::http::StatusCode;
use tokio::sync::oneshot;

use super::error::ApiError;
use crate::calibration::CalibrationBook;
use crate::goals::keeper::GoalCommand;
use crate::goals::GoalBook;
use crate::journal::{Journal, JournalError};
use crate::model::{Config, Design, Gains};
use crate::plant::PlantKind;
use crate::runtime::control_loop::{Command, LoopShared};
use crate::runtime::latest::Latest;
use crate::runtime::rerun_log::RerunMsg;
use crate::runtime::snapshot::Snapshot;
use crate::sync::{Locked, RwLocked};

/// What every operation may use. Cheap to share (`Arc<Services>`).
pub struct Services {
    /// The model in use and the gains with their design.
    pub model: ModelHandle,
    /// The control loop: its commands, the state it publishes, its timing.
    pub control: LoopHandle,
    /// The goals thread and the goal book it writes.
    pub goals: GoalsHandle,
    /// Every calibration: written by the goals thread alone, read here.
    pub calibrations: Arc<Mutex<CalibrationBook>>,
    /// The on-line calibration, fed by the telemetry of ordinary goals.
    pub online: Arc<crate::calibration::online::OnlineCalibration>,
    /// The journal: goals, keys, faults, gains, calibrations, the audit.
    pub journal: Journal,
    /// Planned paths and previews to the Rerun logger.
    pub rerun: Option<crossbeam_channel::Sender<RerunMsg>>,
    /// Requests per source address ([`super::limits`]).
    pub limits: super::limits::Limiter,
    /// The refusals of the current window, counted ([`super::audit`]).
    pub refusals: super::audit::Refusals,
}

/// The model in use (a calibration applied replaces it) and the gains.
pub struct ModelHandle {
    /// The config in use; read it with [`ModelHandle::config`].
    pub config: std::sync::RwLock<Arc<Config>>,
    /// Sim or UDP: what the model drives.
    pub plant: PlantKind,
    /// The gains in use and their design, replaced whole when the loop has
    /// taken a change.
    pub gains: Mutex<Arc<GainsInUse>>,
    /// Serializes gain changes (read-merge-validate-apply) and what must
    /// not see the gains change under it (recover, calibration).
    pub gains_lock: tokio::sync::Mutex<()>,
}

/// The gains the controller uses and their design (the LQR of the pendulum
/// damping, checked for coupled stability with every payload of the cell):
/// what `GET /api/gains` and `GET /api/gains/lqr` answer and a preview
/// starts from without redesigning.
#[derive(Debug, Clone)]
pub struct GainsInUse {
    /// The gains.
    pub gains: Gains,
    /// Their design.
    pub design: Design,
}

impl ModelHandle {
    /// The model in use now (take one copy per operation).
    pub fn config(&self) -> Arc<Config> {
        self.config.read_locked().clone()
    }

    /// The gains in use and their design.
    pub fn in_use(&self) -> Arc<GainsInUse> {
        self.gains.locked().clone()
    }

    /// The gains in use.
    pub fn gains(&self) -> Gains {
        self.in_use().gains.clone()
    }
}

/// The control loop, as the other threads see it.
pub struct LoopHandle {
    /// Commands to the loop (gains, recover, injected faults, a new model).
    pub commands: crossbeam_channel::Sender<Command>,
    /// The latest state the loop published.
    pub state: Arc<Latest<Snapshot>>,
    /// The loop's timing figures.
    pub timing: Arc<LoopShared>,
    /// The sensor faults injected (`/api/sim/faults`), oldest first.
    pub faults: Mutex<Vec<super::injected::FaultView>>,
}

impl LoopHandle {
    /// The latest snapshot.
    pub fn snapshot(&self) -> Snapshot {
        self.state.get()
    }

    /// Stops the robot on the stop's own path
    /// ([`crate::runtime::control_loop::StopLatch`]): asked with one atomic
    /// add, then the loop's period that acted on it awaited (at
    /// most 2 s, looked at every half millisecond), neither the goals thread nor
    /// the journal on the way. The goals thread drops its queue when it
    /// next looks.
    /// With `quick` the loop's quick stop ([`StopLatch::ask_quick`]).
    ///
    /// [`StopLatch::ask_quick`]: crate::runtime::control_loop::StopLatch::ask_quick
    pub async fn stop(&self, quick: bool) -> Result<(), ApiError> {
        let stops = &self.timing.stops;
        let asked = if quick {
            stops.ask_quick()
        } else {
            stops.ask()
        };
        let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
        while stops.acted() < asked {
            if tokio::time::Instant::now() >= deadline {
                return Err(ApiError::loop_unavailable());
            }
            tokio::time::sleep(Duration::from_micros(500)).await;
        }
        Ok(())
    }

    /// Sends a command built around a reply channel and waits (at most
    /// 2 s) for its answer.
    pub async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<T>) -> Command,
    ) -> Result<T, ApiError> {
        request(&self.commands, make).await
    }
}

/// The goals thread and what it writes.
pub struct GoalsHandle {
    /// Requests to the goals thread.
    pub keeper: crossbeam_channel::Sender<GoalCommand>,
    /// Every goal: written by the goals thread alone, read here.
    pub book: Arc<Mutex<GoalBook>>,
    /// Notified whenever a goal's entry changes (long polls wait on it).
    pub changed: Arc<tokio::sync::Notify>,
    /// `Idempotency-Key` → the goal it created, and when (wall clock, ms
    /// since the Unix epoch); the journal holds them across restarts.
    pub idempotency: tokio::sync::Mutex<HashMap<String, (u64, i64)>>,
    /// Goals are planned one at a time, each from where the one before ends.
    pub planning: tokio::sync::Mutex<()>,
}

impl GoalsHandle {
    /// Sends a request built around a reply channel to the goals thread and
    /// waits (at most 2 s) for its answer.
    pub async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<T>) -> GoalCommand,
    ) -> Result<T, ApiError> {
        request(&self.keeper, make).await
    }
}

impl Services {
    /// The model in use now.
    pub fn config(&self) -> Arc<Config> {
        self.model.config()
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> Snapshot {
        self.control.snapshot()
    }

    /// Waits until the journal holds every record sent so far (a change is
    /// on disk before its answer reports it); 503 `journal_failed` otherwise.
    pub async fn durable(&self) -> Result<(), ApiError> {
        self.journal.durable().await.map_err(|e| journal_error(&e))
    }
}

async fn request<C, T>(
    to: &crossbeam_channel::Sender<C>,
    make: impl FnOnce(oneshot::Sender<T>) -> C,
) -> Result<T, ApiError> {
    let (tx, rx) = oneshot::channel();
    to.try_send(make(tx))
        .map_err(|_| ApiError::loop_unavailable())?;
    tokio::time::timeout(Duration::from_secs(2), rx)
        .await
        .map_err(|_| ApiError::loop_unavailable())?
        .map_err(|_| ApiError::loop_unavailable())
}

/// Runs `work` on the blocking pool, off the async workers and the control
/// thread: planning, gains design, building a controller. A panic there is
/// a 500 naming `what`.
pub async fn off_the_workers<T: Send + 'static>(
    what: &'static str,
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(work).await.map_err(|_| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("{what} failed"),
        )
    })
}

/// The answer to a journal that failed a read or a write.
pub fn journal_error(e: &JournalError) -> ApiError {
    ApiError::journal_failed(e)
}
