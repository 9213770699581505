//! `POST /api/goals`, `GET /api/goals`, `GET /api/goals/{id}`,
//! `DELETE /api/goals/{id}`.
//!
//! A goal is planned here, before anything is queued: from the end of the
//! last unfinished goal, or from the reference now. The whole path is checked
//! for workspace and cable-force feasibility (422 otherwise, and nothing is
//! queued), then handed to the goals thread ([`crate::goals::keeper`]),
//! which queues it, runs it and keeps its entry in the book. It re-plans a
//! goal's first stage at its turn only when an earlier goal was canceled and
//! the reference stands elsewhere.

use std::time::Duration;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::{Extension, Json};
use nalgebra::Vector3;
use serde::Deserialize;
use serde_json::{json, Value};
use utoipa::IntoParams;

use super::audit::{goal_summary, AuditNote};
use super::error::{ApiError, ErrorBody};
use super::json::JsonBody;
use super::AppState;
use crate::goals::keeper::{CancelError, GoalCommand, NewGoal, SubmitError};
use crate::goals::{GoalRequest, GoalView};
use crate::pilot::Reference as _;
use crate::pilot::{goal_spec, plan, GoalError, Leg};
use crate::runtime::rerun_log::RerunMsg;
use crate::sync::Locked;

/// Plans a goal and hands it to the goals thread (shared by REST and the
/// WebSocket `goal` command); answers once the goal is in the journal.
pub async fn create_goal(
    app: &AppState,
    req: GoalRequest,
) -> Result<(StatusCode, GoalView), ApiError> {
    let queued = submit_goal(app, req).await?;
    super::durable(app).await?;
    Ok(queued)
}

/// Plans a goal and hands it to the goals thread; its journal record may
/// not be on disk yet.
async fn submit_goal(app: &AppState, req: GoalRequest) -> Result<(StatusCode, GoalView), ApiError> {
    let legs = req
        .legs()
        .map_err(|m| ApiError::unprocessable("invalid_goal", m))?;
    let settle = req
        .settle()
        .map_err(|m| ApiError::unprocessable("invalid_goal", m))?;
    let frame = req.frame.unwrap_or_default();
    let snap = app.snapshot();
    if snap.mode == crate::runtime::snapshot::Mode::Fault {
        return Err(in_fault());
    }
    let _one_at_a_time = app.inner.planning.lock().await;
    // From where the last open goal ends, with the payloads where the open
    // goals will have left them.
    let (start, layout) = {
        let book = app.inner.goals.locked();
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
    let spec = goal_spec(&super::gains::current(app), core_legs, actions, frame);
    // Planning checks every control period of the path: off the async
    // workers, on the blocking pool.
    let planned = {
        let (cfg, spec) = (app.inner.config(), spec.clone());
        super::off_the_workers("the planner", move || {
            plan(&cfg, &spec, Vector3::from(start), &layout)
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
    let view = GoalView::planned(legs, frame, &settle, snap.time, &stages);
    let points: Option<Vec<[f64; 3]>> = app.inner.rerun.as_ref().map(|_| {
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
    let view = app
        .ask_goals(|reply| GoalCommand::Submit(Box::new(goal), reply))
        .await?
        .map_err(|e| match e {
            SubmitError::InFault => in_fault(),
            SubmitError::QueueFull => ApiError::conflict("queue_full", e.to_string()),
            SubmitError::Infeasible(m) => ApiError::unprocessable("goal_infeasible", m),
            SubmitError::Calibrating(_) => ApiError::conflict("calibrating", e.to_string()),
        })?;
    if let (Some(tx), Some(points)) = (&app.inner.rerun, points) {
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

fn invalid_idempotency_key() -> ApiError {
    ApiError::bad_request(
        "invalid_idempotency_key",
        "an idempotency key is 1 to 255 printable ASCII characters",
    )
}

/// The goal book's lock was poisoned by a panic elsewhere.
fn unknown(id: &str) -> ApiError {
    ApiError::not_found("goal_not_found", format!("no goal with id {id}"))
}

/// Cancels a goal (shared by REST and the WebSocket `cancel` command);
/// answers once its new status is in the journal.
pub async fn cancel_goal(app: &AppState, id: u64) -> Result<GoalView, ApiError> {
    let g = app
        .ask_goals(|reply| GoalCommand::Cancel(id, reply))
        .await?
        .map_err(|e| match e {
            CancelError::Unknown => unknown(&id.to_string()),
            CancelError::Finished(status) => ApiError::conflict(
                "goal_finished",
                format!("goal {id} is already {status:?}").to_lowercase(),
            ),
        })?;
    super::durable(app).await?;
    Ok(g)
}

/// How long a replayed `Idempotency-Key` is remembered.
pub const IDEMPOTENCY_WINDOW: Duration = Duration::from_secs(600);

/// Keys remembered at most (the oldest are forgotten first beyond).
pub const IDEMPOTENCY_KEYS: usize = 10_000;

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
        (status = 401, description = "missing or wrong token", body = ErrorBody),
        (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
        (status = 409, description = "the server is in fault", body = ErrorBody),
        (status = 413, description = "body over the size limit", body = ErrorBody),
        (status = 422, description = "neither or both of target and waypoints, a duration or tolerance out of range, over 100 waypoints, outside the workspace, infeasible forces, where the laser trackers cannot measure the reflector", body = ErrorBody),
        (status = 503, description = "the journal could not take the goal (`journal_failed`)", body = ErrorBody)))]
pub async fn create(
    State(app): State<AppState>,
    headers: HeaderMap,
    JsonBody(req): JsonBody<GoalRequest>,
) -> Result<(StatusCode, Extension<AuditNote>, Json<Value>), ApiError> {
    let key = headers
        .get("idempotency-key")
        .map(|k| k.to_str().map_err(|_| invalid_idempotency_key()))
        .transpose()?;
    let (status, g) = create_once(&app, key, req).await?;
    Ok((status, Extension(create_note(status, &g)), Json(g)))
}

/// The audit's summary of a goal created (`goal 12 queued`) or answered
/// again for its key (`goal 12: repeated Idempotency-Key`).
pub fn create_note(status: StatusCode, g: &Value) -> AuditNote {
    AuditNote(if status == StatusCode::OK {
        format!("goal {}: repeated Idempotency-Key", g["id"])
    } else {
        goal_summary(g)
    })
}

/// Plans and queues a goal once per `key` (REST's `Idempotency-Key`, the
/// WebSocket's `idempotency_key`): a repeat within [`IDEMPOTENCY_WINDOW`]
/// (wall clock, across restarts: the journal holds the keys) answers the
/// first goal with `200` and queues nothing. Answers once the goal and its
/// key are on disk.
pub async fn create_once(
    app: &AppState,
    key: Option<&str>,
    req: GoalRequest,
) -> Result<(StatusCode, Value), ApiError> {
    let Some(key) = key else {
        return create_goal(app, req).await.map(|(s, g)| (s, json!(g)));
    };
    if key.is_empty() || key.len() > 255 || !key.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(invalid_idempotency_key());
    }
    let window = IDEMPOTENCY_WINDOW.as_millis() as i64;
    // Held across the creation: two requests with one key cannot both create.
    let mut keys = app.inner.idempotency.lock().await;
    let now = crate::journal::wall_ms();
    keys.retain(|_, (_, at)| now - *at < window);
    let earlier = match keys.get(key) {
        Some((id, _)) => Some(*id),
        None => {
            let k = key.to_string();
            app.inner
                .journal
                .read(move |c| crate::journal::store::key(c, &k, now - window))
                .await
                .map_err(|e| super::journal_error(&e))?
                .flatten()
        }
    };
    if let Some(id) = earlier {
        if let Some(goal) = find(app, id).await? {
            return Ok((StatusCode::OK, goal));
        }
    }
    let (status, view) = submit_goal(app, req).await?;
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
    app.inner.journal.key(key, view.id, now);
    super::durable(app).await?;
    Ok((status, json!(view)))
}

/// Goal `id` as the API shows it: from the book, else as the journal had
/// it at start, else from the journal (a goal the book no longer holds).
pub async fn find(app: &AppState, id: u64) -> Result<Option<Value>, ApiError> {
    if let Some(g) = app.inner.goals.locked().get(id) {
        return Ok(Some(json!(g)));
    }
    if let Some(g) = app.inner.journal.restored_goal(id) {
        return Ok(Some(g.clone()));
    }
    app.inner
        .journal
        .read(move |c| crate::journal::store::goal(c, id))
        .await
        .map(Option::flatten)
        .map_err(|e| super::journal_error(&e))
}

/// The goals in the book (the last 1,000; open ones are never dropped), newest last.
#[utoipa::path(get, path = "/api/goals", tag = "goals",
    responses((status = 200, description = "the last 1,000 goals (open ones never dropped; after a restart, the goals of the journal before it), newest last", body = Vec<GoalView>)))]
pub async fn list(State(app): State<AppState>) -> Result<Json<Vec<Value>>, ApiError> {
    let book = app.inner.goals.locked().all();
    // After a restart the book starts empty: the goals before it, as the
    // journal had them, come first.
    let first = book.first().map_or(u64::MAX, |g| g.id);
    let room = crate::goals::BOOK_CAPACITY.saturating_sub(book.len());
    let restored = app.inner.journal.restored_goals();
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
        let changed = app.inner.goals_changed.notified();
        tokio::pin!(changed);
        changed.as_mut().enable();
        let goal = app.inner.goals.locked().get(n).cloned();
        let Some(goal) = goal else {
            // Not in the book: finished before it (or before a restart).
            return find(&app, n).await?.map(Json).ok_or_else(|| unknown(&id));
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
              (status = 401, description = "missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 404, description = "unknown goal id", body = ErrorBody),
              (status = 409, description = "the goal has already finished", body = ErrorBody)))]
pub async fn cancel(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<(Extension<AuditNote>, Json<GoalView>), ApiError> {
    let n: u64 = id.parse().map_err(|_| unknown(&id))?;
    let g = cancel_goal(&app, n).await?;
    let note = AuditNote(goal_summary(&json!(g)));
    Ok((Extension(note), Json(g)))
}
