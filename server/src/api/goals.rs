//! `POST /api/goals`, `GET /api/goals`, `GET /api/goals/{id}`,
//! `DELETE /api/goals/{id}`.
//!
//! Submitting and canceling are operations ([`crate::ops::Operation::Goal`],
//! [`crate::ops::Operation::Cancel`], planned and queued in
//! [`crate::ops::goals`]); the reads come from the goal book and the
//! journal.

use std::time::Duration;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};
use utoipa::IntoParams;

use super::error::{ApiError, ErrorBody};
use super::json::JsonBody;
use super::AppState;
use crate::goals::GoalView;
use crate::ops::goals::{find, invalid_idempotency_key, unknown};
use crate::ops::{Caller, Operation};
use crate::sync::Locked;

/// Submit a goal: one target, or waypoints run one after another. The whole
/// path is checked before anything is queued. With an `Idempotency-Key`, a
/// second POST with the same key within 10 minutes answers the first goal
/// (same id, `200`) and queues nothing, so an orchestrator may retry safely.
#[utoipa::path(post, path = "/api/goals", tag = "goals", request_body = crate::goals::GoalBody,
    security(("bearer" = [])),
    params(("Idempotency-Key" = Option<String>, Header, min_length = 1, max_length = 255,
        pattern = r"^[!-~]+$",
        description = "1 to 255 printable ASCII characters; a repeat within 10 minutes answers the first goal")),
    responses(
        (status = 200, description = "the goal an earlier POST with this Idempotency-Key created", body = GoalView),
        (status = 201, description = "queued (or already active)", body = GoalView),
        (status = 400, description = "not JSON, wrong types, or a malformed Idempotency-Key", body = ErrorBody),
        (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
        (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
        (status = 409, description = "`in_fault`: the server is in fault; `queue_full`: 256 goals are queued; `calibrating`: a calibration runs", body = ErrorBody),
        (status = 413, description = "body over the size limit", body = ErrorBody),
        (status = 422, description = "`invalid_goal`: neither or both of target and waypoints, a duration or tolerance out of range, over 100 waypoints; `goal_infeasible`: outside the workspace, infeasible forces, where the laser trackers cannot measure the reflector", body = ErrorBody),
        (status = 503, description = "`journal_failed`: the journal could not take the goal, or `control_loop_unavailable`: the goals thread did not answer", body = ErrorBody)))]
pub async fn create(
    State(app): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    JsonBody(body): JsonBody<Value>,
) -> Response {
    let key = headers
        .get("idempotency-key")
        .map(|k| {
            k.to_str()
                .map(str::to_string)
                .map_err(|_| invalid_idempotency_key())
        })
        .transpose();
    let op = key.and_then(|key| Operation::goal(body, key));
    super::perform(&app, caller, op).await
}

/// The goals in the book (the last 1,000; open ones are never dropped), newest last.
#[utoipa::path(get, path = "/api/goals", tag = "goals",
    responses((status = 200, description = "the last 1,000 goals (open ones never dropped; after a restart, the goals of the journal before it), newest last", body = Vec<GoalView>)))]
pub async fn list(State(app): State<AppState>) -> Result<Json<Vec<Value>>, ApiError> {
    let book = app.services().goals.book.locked().all();
    // After a restart the book starts empty: the goals before it, as the
    // journal had them, come first.
    let first = book.first().map_or(u64::MAX, |g| g.id);
    let room = crate::goals::BOOK_CAPACITY.saturating_sub(book.len());
    let restored = app.services().journal.restored_goals();
    let before: Vec<&Value> = restored
        .iter()
        .filter(|(id, _)| *id < first)
        .map(|(_, g)| g)
        .collect();
    let skip = before.len().saturating_sub(room);
    let mut all: Vec<Value> = before.into_iter().skip(skip).cloned().collect();
    all.extend(book.iter().map(|g| json!(g)));
    Ok(Json(all))
}

/// Query of `GET /api/goals/{id}`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct WaitQuery {
    /// Seconds to wait for the goal to finish (`succeeded`, `canceled` or
    /// `aborted`) before answering with it as it is then; 0 to 60, default 0.
    #[param(minimum = 0.0, maximum = 60.0)]
    pub wait: Option<f64>,
}

/// Longest long poll, s.
pub const MAX_WAIT_S: f64 = 60.0;

/// When a long poll's `?wait=S` runs out (a goal's or a calibration's):
/// 400 for a query that is not a number, 422 outside `[0, MAX_WAIT_S]`.
pub fn wait_deadline(
    q: Result<Query<WaitQuery>, QueryRejection>,
) -> Result<tokio::time::Instant, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request("invalid_query", e.body_text()))?;
    let wait = q.wait.unwrap_or(0.0);
    if !(wait.is_finite() && (0.0..=MAX_WAIT_S).contains(&wait)) {
        return Err(ApiError::unprocessable(
            "invalid_wait",
            format!("wait must be in [0, {MAX_WAIT_S}] s"),
        ));
    }
    Ok(tokio::time::Instant::now() + Duration::from_secs_f64(wait))
}

/// One goal; with `?wait=S` a long poll: answers as soon as the goal has
/// finished, or after S seconds with the goal as it is then.
#[utoipa::path(get, path = "/api/goals/{id}", tag = "goals",
    params(("id" = u64, Path, description = "goal id"), WaitQuery),
    responses((status = 200, description = "the goal", body = GoalView),
              (status = 400, description = "wait is not a number", body = ErrorBody),
              (status = 404, description = "unknown goal id", body = ErrorBody),
              (status = 422, description = "wait outside [0, 60] s", body = ErrorBody),
              (status = 503, description = "the journal could not be read (`journal_failed`)", body = ErrorBody)))]
pub async fn get_one(
    State(app): State<AppState>,
    Path(id): Path<String>,
    q: Result<Query<WaitQuery>, QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let deadline = wait_deadline(q)?;
    let n: u64 = id.parse().map_err(|_| unknown(&id))?;
    loop {
        // Registered before the look, so a change right after it is not missed.
        let changed = app.services().goals.changed.notified();
        tokio::pin!(changed);
        changed.as_mut().enable();
        let goal = app.services().goals.book.locked().get(n).cloned();
        let Some(goal) = goal else {
            // Not in the book: finished before it (or before a restart).
            return find(app.services(), n)
                .await?
                .map(Json)
                .ok_or_else(|| unknown(&id));
        };
        if goal.status.is_terminal() || tokio::time::Instant::now() >= deadline {
            return Ok(Json(json!(goal)));
        }
        let _ = tokio::time::timeout_at(deadline, changed).await;
    }
}

/// Cancel a queued goal (it becomes `canceled`) or an active one (`canceling`
/// while it comes to rest smoothly, then `canceled`).
#[utoipa::path(delete, path = "/api/goals/{id}", tag = "goals",
    params(("id" = u64, Path, description = "goal id")),
    security(("bearer" = [])),
    responses((status = 200, description = "the goal, canceled or canceling", body = GoalView),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "`goal_not_found`: unknown goal id", body = ErrorBody),
              (status = 409, description = "`goal_finished`: the goal has already finished", body = ErrorBody),
              (status = 503, description = "`journal_failed`: the journal could not take the change, or `control_loop_unavailable`: the control loop did not answer", body = ErrorBody)))]
pub async fn cancel(
    State(app): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Response {
    super::perform(&app, caller, Operation::with_id("cancel", &id)).await
}
