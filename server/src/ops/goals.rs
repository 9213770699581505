//! Goals: planned, queued once per idempotency key, canceled, found.
//!
//! A goal is planned here, before anything is queued: from the end of the
//! last unfinished goal, or from the reference now. The whole path is checked
//! for workspace and cable-force feasibility (422 otherwise, and nothing is
//! queued), then handed to the goals thread ([`crate::goals::keeper`]),
//! which queues it, runs it and keeps its entry in the book.

use std::time::Duration;

use axum::http::StatusCode;
use nalgebra::Vector3;
use serde_json::{json, Value};

use super::error::ApiError;
use super::services::{journal_error, off_the_workers, Services};
use crate::goals::keeper::{CancelError, GoalCommand, NewGoal, SubmitError};
use crate::goals::{GoalRequest, GoalView};
use crate::model::Reference as _;
use crate::model::{goal_spec, GoalError, Leg};
use crate::runtime::rerun_log::RerunMsg;
use crate::sync::Locked;

/// How long a replayed `Idempotency-Key` is remembered.
pub const IDEMPOTENCY_WINDOW: Duration = Duration::from_secs(600);

/// Keys remembered at most (the oldest are forgotten first beyond).
pub const IDEMPOTENCY_KEYS: usize = 10_000;

/// A goal's summary: `goal 12 queued`.
pub fn goal_summary(goal: &Value) -> String {
    format!(
        "goal {} {}",
        goal["id"],
        goal["status"].as_str().unwrap_or("?")
    )
}

/// Plans a goal and hands it to the goals thread (shared by REST and the
/// WebSocket `goal` command); answers once the goal is in the journal.
pub async fn create_goal(
    s: &Services,
    req: GoalRequest,
) -> Result<(StatusCode, GoalView), ApiError> {
    let queued = submit_goal(s, req).await?;
    s.durable().await?;
    Ok(queued)
}

/// Plans a goal and hands it to the goals thread; its journal record may
/// not be on disk yet.
async fn submit_goal(s: &Services, req: GoalRequest) -> Result<(StatusCode, GoalView), ApiError> {
    let legs = req.legs()?;
    let settle = req.settle()?;
    let frame = req.frame.unwrap_or_default();
    let snap = s.snapshot();
    if snap.mode == crate::runtime::snapshot::Mode::Fault {
        return Err(in_fault());
    }
    let _one_at_a_time = s.goals.planning.lock().await;
    // From where the last open goal ends, with the payloads where the open
    // goals will have left them.
    let (start, layout) = {
        let book = s.goals.book.locked();
        (
            book.last_open_end().unwrap_or(snap.reference),
            book.projected_layout(),
        )
    };
    let actions: Vec<_> = legs.iter().map(|w| w.action).collect();
    let core_legs: Vec<Leg> = legs
        .iter()
        .map(|w| Leg {
            target: Vector3::from(w.target),
            duration: w.duration,
        })
        .collect();
    let spec = goal_spec(&s.model.gains(), core_legs, actions, frame).with_timing(req.profile);
    // Planning checks every control period of the path: off the async
    // workers, on the blocking pool.
    let planned = {
        let (cfg, spec) = (s.config(), spec.clone());
        off_the_workers("the planner", move || {
            spec.plan(&cfg, Vector3::from(start), &layout)
        })
        .await?
    };
    let stages = planned.map_err(|e| match e {
        GoalError::Plan(_) => ApiError::unprocessable("invalid_goal", e.to_string()),
        GoalError::Workspace { .. } => ApiError::unprocessable("goal_infeasible", e.to_string()),
    })?;
    if stages.is_empty() {
        return Err(ApiError::unprocessable(
            "invalid_goal",
            "`waypoints` is empty",
        ));
    }
    let mut view = GoalView::planned(legs, frame, &settle, snap.time, &stages);
    view.profile = spec.timing(&s.config());
    let points: Option<Vec<[f64; 3]>> = s.rerun.as_ref().map(|_| {
        stages
            .iter()
            .flat_map(|s| {
                let total = s.path.duration();
                (0..=100).map(move |k| s.path.sample(total * k as f64 / 100.0).pos.into())
            })
            .collect()
    });
    let goal = NewGoal {
        view,
        spec,
        stages,
        settle,
    };
    let view = s
        .goals
        .ask(|reply| GoalCommand::Submit(Box::new(goal), reply))
        .await?
        .map_err(|e| match e {
            SubmitError::InFault => in_fault(),
            SubmitError::QueueFull => ApiError::conflict("queue_full", e.to_string()),
            SubmitError::Infeasible(m) => ApiError::unprocessable("goal_infeasible", m),
            SubmitError::Calibrating(_) => ApiError::conflict("calibrating", e.to_string()),
        })?;
    if let (Some(tx), Some(points)) = (&s.rerun, points) {
        let _ = tx.try_send(RerunMsg::Path {
            id: view.id,
            points,
        });
    }
    Ok((StatusCode::CREATED, view))
}

fn in_fault() -> ApiError {
    ApiError::conflict(
        "in_fault",
        "the server is in fault (see the state's fault_reason); POST /api/recover first",
    )
}

pub fn invalid_idempotency_key() -> ApiError {
    ApiError::bad_request(
        "invalid_idempotency_key",
        "an idempotency key is 1 to 255 printable ASCII characters",
    )
}

/// 400 `invalid_idempotency_key` unless `key` is 1 to 255 printable ASCII
/// characters.
pub fn check_key(key: &str) -> Result<(), ApiError> {
    if key.is_empty() || key.len() > 255 || !key.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(invalid_idempotency_key());
    }
    Ok(())
}

/// 404 `goal_not_found`.
pub fn unknown(id: &str) -> ApiError {
    ApiError::not_found("goal_not_found", format!("no goal with id {id}"))
}

/// Cancels a goal (shared by REST and the WebSocket `cancel` command);
/// answers once its new status is in the journal.
pub async fn cancel_goal(s: &Services, id: u64) -> Result<GoalView, ApiError> {
    let g = s
        .goals
        .ask(|reply| GoalCommand::Cancel(id, reply))
        .await?
        .map_err(|e| match e {
            CancelError::Unknown => unknown(&id.to_string()),
            CancelError::Finished(status) => ApiError::conflict(
                "goal_finished",
                format!("goal {id} is already {status:?}").to_lowercase(),
            ),
        })?;
    s.durable().await?;
    Ok(g)
}

/// The audit's summary of a goal created (`goal 12 queued`) or answered
/// again for its key (`goal 12: repeated Idempotency-Key`).
pub fn create_note(status: StatusCode, g: &Value) -> String {
    if status == StatusCode::OK {
        format!("goal {}: repeated Idempotency-Key", g["id"])
    } else {
        goal_summary(g)
    }
}

/// Plans and queues a goal once per `key` (REST's `Idempotency-Key`, the
/// WebSocket's `idempotency_key`): a repeat within [`IDEMPOTENCY_WINDOW`]
/// (wall clock, across restarts: the journal holds the keys) answers the
/// first goal with `200` and queues nothing. Answers once the goal and its
/// key are on disk.
pub async fn create_once(
    s: &Services,
    key: Option<&str>,
    req: GoalRequest,
) -> Result<(StatusCode, Value), ApiError> {
    let Some(key) = key else {
        return create_goal(s, req)
            .await
            .map(|(status, g)| (status, json!(g)));
    };
    check_key(key)?;
    let window = IDEMPOTENCY_WINDOW.as_millis() as i64;
    // Held across the creation: two requests with one key cannot both create.
    let mut keys = s.goals.idempotency.lock().await;
    let now = crate::journal::wall_ms();
    keys.retain(|_, (_, at)| now - *at < window);
    let earlier = match keys.get(key) {
        Some((id, _)) => Some(*id),
        None => {
            let k = key.to_string();
            s.journal
                .read(move |c| crate::journal::store::key(c, &k, now - window))
                .await
                .map_err(|e| journal_error(&e))?
                .flatten()
        }
    };
    if let Some(id) = earlier {
        if let Some(goal) = find(s, id).await? {
            return Ok((StatusCode::OK, goal));
        }
    }
    let (status, view) = submit_goal(s, req).await?;
    if keys.len() >= IDEMPOTENCY_KEYS {
        if let Some(oldest) = keys
            .iter()
            .min_by_key(|(_, (_, at))| *at)
            .map(|(k, _)| k.clone())
        {
            keys.remove(&oldest);
        }
    }
    keys.insert(key.to_string(), (view.id, now));
    s.journal.key(key, view.id, now);
    s.durable().await?;
    Ok((status, json!(view)))
}

/// Goal `id` as the API shows it: from the book, else as the journal had
/// it at start, else from the journal (a goal the book no longer holds).
pub async fn find(s: &Services, id: u64) -> Result<Option<Value>, ApiError> {
    if let Some(g) = s.goals.book.locked().get(id) {
        return Ok(Some(json!(g)));
    }
    if let Some(g) = s.journal.restored_goal(id) {
        return Ok(Some(g.clone()));
    }
    s.journal
        .read(move |c| crate::journal::store::goal(c, id))
        .await
        .map(Option::flatten)
        .map_err(|e| journal_error(&e))
}
