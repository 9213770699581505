//! `GET /api/ws`: the state stream and the command channel on one WebSocket.
//!
//! **Stream.** Each connection sends the newest snapshot the control loop
//! published every `1 / rate` wall seconds (`?rate=HZ`, default 30, at most
//! the control rate) as a JSON text frame with the state fields, on its own
//! timer. A connection that cannot keep up skips ticks and loses frames; the
//! loop never waits for it nor wakes it ([`crate::runtime::latest`]).
//!
//! **Commands.** A client text frame `{"op": "goal" | "preview" | "cancel" |
//! "stop" | "gains" | "recover" | "calibrate" | "calibration_cancel" |
//! "calibration_apply", "seq": n, ...}` carries the REST body in its other
//! fields (`"id"` for cancel and the calibration's commands). It is answered by `{"reply_to": n, "status":
//! <HTTP status>, "body": <the REST answer or error body>}` with the same
//! validation as REST. Every command is a change, so where the server has a
//! token it needs the operator's token on the upgrade (`Authorization:
//! Bearer` or `?token=`): without it each command is answered 401, with the
//! viewer's 403 `forbidden_role` (the stream flows for both). A wrong token
//! refuses the upgrade with 401. Each command is recorded in the audit
//! (method `WS`, path `/api/ws OP`), as its REST twin is.
//!
//! **Limits.** At most [`Access::max_ws_clients`](super::Access) connections
//! at once (the upgrade beyond is answered 503 `too_many_clients`). A client
//! message (a frame or the frames of one message) over
//! [`super::json::BODY_LIMIT`] (64 KiB, as a REST body) is not read: the
//! connection is closed with code 1009 (message too big). Every message a
//! client sends (text, binary, ping) counts against its command rate
//! ([`COMMANDS_PER_S`] on average, bursts of [`COMMAND_BURST`]); a command
//! over the limit is answered with status 429 `too_many_requests` and not
//! carried out. Upgrades from a foreign `Origin` are refused before they get
//! here ([`super::guard`]).

use std::time::{Duration, Instant};

use axum::extract::rejection::QueryRejection;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::{json, Map, Value};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;
use utoipa::IntoParams;

use super::auth::{bearer, may_change, role, Caller, Role};
use super::error::ApiError;
use super::json::{from_value, parse, BODY_LIMIT};
use super::AppState;
use crate::goals::GoalRequest;

/// Default frames per wall second.
pub const DEFAULT_RATE_HZ: f64 = 30.0;

/// Fewest frames per wall second a stream may ask for.
pub const MIN_RATE_HZ: f64 = 0.1;

/// A connection's sustained command rate, commands per wall second.
pub const COMMANDS_PER_S: f64 = 20.0;

/// A connection's command burst.
pub const COMMAND_BURST: f64 = 40.0;

/// A token bucket: `take` succeeds while tokens are left; they refill at
/// `rate` per second up to `burst`.
#[derive(Debug, Clone)]
pub struct Bucket {
    tokens: f64,
    burst: f64,
    rate: f64,
    last: Instant,
}

impl Bucket {
    /// A full bucket.
    pub fn new(burst: f64, rate: f64, now: Instant) -> Self {
        Self {
            tokens: burst,
            burst,
            rate,
            last: now,
        }
    }

    /// Takes one token, if there is one.
    pub fn take(&mut self, now: Instant) -> bool {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Query of `GET /api/ws`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct WsQuery {
    /// Frames per wall-clock second (default 30, at least 0.1, at most the
    /// control rate).
    #[param(minimum = 0.1)]
    pub rate: Option<f64>,
    /// The token, for clients that cannot set headers.
    pub token: Option<String>,
}

/// Opens the WebSocket (state frames and commands).
#[utoipa::path(get, path = "/api/ws", tag = "stream", params(WsQuery),
    responses((status = 101, description = "switching to the WebSocket protocol"),
              (status = 400, description = "bad query, or not a WebSocket upgrade", body = super::error::ErrorBody),
              (status = 401, description = "wrong token", body = super::error::ErrorBody),
              (status = 403, description = "foreign Origin or Host", body = super::error::ErrorBody),
              (status = 422, description = "rate out of range", body = super::error::ErrorBody),
              (status = 503, description = "too many WebSocket clients", body = super::error::ErrorBody)))]
pub async fn ws(
    State(app): State<AppState>,
    q: Result<Query<WsQuery>, QueryRejection>,
    headers: HeaderMap,
    remote: Option<Extension<ConnectInfo<std::net::SocketAddr>>>,
    upgrade: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    let Query(q) = match q {
        Ok(q) => q,
        Err(e) => return ApiError::bad_request("invalid_query", e.body_text()).into_response(),
    };
    let max = app.inner.config().control_rate_hz;
    let rate = q.rate.unwrap_or(DEFAULT_RATE_HZ);
    if !rate.is_finite() || !(MIN_RATE_HZ..=max).contains(&rate) {
        return ApiError::unprocessable(
            "invalid_rate",
            format!("rate must be in [{MIN_RATE_HZ}, {max}] Hz"),
        )
        .into_response();
    }
    let given = bearer(&headers).or(q.token.as_deref());
    let role = role(&app, given);
    if given.is_some() && role == Role::Anonymous {
        return ApiError::unauthorized().into_response();
    }
    let caller = Caller {
        role,
        remote: remote.map_or_else(|| "unknown".into(), |c| c.0 .0.to_string()),
    };
    let upgrade = match upgrade {
        Ok(u) => u,
        Err(e) => {
            return ApiError::bad_request("not_websocket", e.body_text()).into_response();
        }
    };
    let Ok(permit) = app.inner.ws_clients.clone().try_acquire_owned() else {
        return ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too_many_clients",
            "too many WebSocket clients are connected; try again later",
        )
        .into_response();
    };
    upgrade
        .max_message_size(BODY_LIMIT)
        .max_frame_size(BODY_LIMIT)
        .on_upgrade(move |socket| async move {
            session(app, socket, rate, caller).await;
            drop(permit);
        })
}

/// Whether a read error is a message over the size limit.
fn too_big(e: &axum::Error) -> bool {
    let mut source: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(s) = source {
        if let Some(t) = s.downcast_ref::<tungstenite::Error>() {
            return matches!(t, tungstenite::Error::Capacity(_));
        }
        source = s.source();
    }
    false
}

async fn session(app: AppState, socket: WebSocket, rate: f64, caller: Caller) {
    let mut bucket = Bucket::new(COMMAND_BURST, COMMANDS_PER_S, Instant::now());
    let (mut sink, mut stream) = socket.split();
    let mut closing = app.closing.subscribe();
    let mut ticks = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    ticks.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let (reply_tx, mut reply_rx) = mpsc::channel::<String>(64);
    loop {
        tokio::select! {
            _ = ticks.tick() => {
                // A snapshot always serialises (`SnapshotJson::get`); were one
                // refused, the stream would go on with the next.
                let Ok(text) = app.snapshot_json() else { continue };
                // A slow client makes this await; the ticks it misses are skipped.
                if sink.send(Message::Text(text)).await.is_err() {
                    break;
                }
            }
            Some(reply) = reply_rx.recv() => {
                if sink.send(Message::Text(reply.into())).await.is_err() {
                    break;
                }
            }
            msg = stream.next() => match msg {
                Some(Ok(Message::Close(_))) | None => break,
                Some(Err(e)) => {
                    if too_big(&e) {
                        let _ = sink
                            .send(Message::Close(Some(CloseFrame {
                                code: 1009,
                                reason: format!("a message is at most {BODY_LIMIT} bytes").into(),
                            })))
                            .await;
                    }
                    break;
                }
                // Every message counts against the rate, whatever it is.
                Some(Ok(m)) if !bucket.take(Instant::now()) => {
                    let Message::Text(t) = m else { continue };
                    let seq = serde_json::from_str::<Value>(t.as_str())
                        .ok()
                        .and_then(|mut v| v.get_mut("seq").map(Value::take))
                        .unwrap_or(Value::Null);
                    let e = ApiError::new(
                        StatusCode::TOO_MANY_REQUESTS,
                        "too_many_requests",
                        format!(
                            "more than {COMMANDS_PER_S} messages a second (bursts of \
                             {COMMAND_BURST}); this one was not carried out"
                        ),
                    );
                    let _ = reply_tx.try_send(err(seq, e).to_string());
                }
                Some(Ok(Message::Text(t))) => {
                    let app = app.clone();
                    let tx = reply_tx.clone();
                    let caller = caller.clone();
                    tokio::spawn(async move {
                        let reply = command(&app, t.as_bytes(), &caller).await;
                        let _ = tx.send(reply.to_string()).await;
                    });
                }
                Some(Ok(Message::Binary(_))) => {
                    let e = ApiError::bad_request("invalid_json", "commands are JSON text frames");
                    let _ = reply_tx.try_send(reply(Value::Null, e.status, json!(e.body())).to_string());
                }
                Some(Ok(_)) => {}
            },
            _ = closing.changed() => {
                let _ = sink.send(Message::Close(None)).await;
                break;
            }
        }
    }
}

fn reply(seq: Value, status: StatusCode, body: Value) -> Value {
    json!({"reply_to": seq, "status": status.as_u16(), "body": body})
}

fn err(seq: Value, e: ApiError) -> Value {
    reply(seq, e.status, json!(e.body()))
}

/// Runs one command frame from `caller`; returns the reply frame, and
/// records it in the audit. Never panics on any input.
pub async fn command(app: &AppState, text: &[u8], caller: &Caller) -> Value {
    let (op, reply, summary) = run_command(app, text, caller).await;
    let status = reply["status"].as_u64().unwrap_or(0) as u16;
    let summary = summary.unwrap_or_else(|| {
        reply["body"]["error"]
            .as_str()
            .map_or_else(|| "ok".to_string(), str::to_string)
    });
    super::audit::command(app, caller, &op, status, summary);
    reply
}

/// The command's op (empty when it has none), its reply, and what it did
/// when it succeeded.
async fn run_command(
    app: &AppState,
    text: &[u8],
    caller: &Caller,
) -> (String, Value, Option<String>) {
    let v: Value = match parse(text) {
        Ok(v) => v,
        Err(e) => return (String::new(), err(Value::Null, e), None),
    };
    let Value::Object(mut obj) = v else {
        return (
            String::new(),
            err(
                Value::Null,
                ApiError::bad_request(
                    "invalid_body",
                    "a command is a JSON object with `op` and `seq`",
                ),
            ),
            None,
        );
    };
    let seq = obj.remove("seq").unwrap_or(Value::Null);
    let op = match obj.remove("op") {
        Some(Value::String(op)) => op,
        _ => {
            return (
                String::new(),
                err(
                    seq,
                    ApiError::bad_request("invalid_body", format!("missing `op` ({OPS})")),
                ),
                None,
            )
        }
    };
    // Only the operator's commands run (as REST's changes).
    if let Err(e) = may_change(caller.role) {
        return (op, err(seq, e), None);
    }
    let fields = Value::Object(obj);
    let gains_note = (op == "gains").then(|| super::audit::gains_summary(&fields));
    let result: Result<(StatusCode, Value), ApiError> = match op.as_str() {
        "goal" => {
            // The WebSocket's Idempotency-Key is a field of the command.
            let mut fields = fields;
            let key = match fields
                .as_object_mut()
                .and_then(|o| o.remove("idempotency_key"))
            {
                None => Ok(None),
                Some(Value::String(k)) => Ok(Some(k)),
                Some(_) => Err(ApiError::bad_request(
                    "invalid_idempotency_key",
                    "idempotency_key is a string",
                )),
            };
            match (key, from_value::<GoalRequest>(fields)) {
                (Ok(key), Ok(req)) => super::goals::create_once(app, key.as_deref(), req).await,
                (Err(e), _) | (_, Err(e)) => Err(e),
            }
        }
        "cancel" => match cancel_id(&fields) {
            Ok(id) => super::goals::cancel_goal(app, id)
                .await
                .map(|g| (StatusCode::OK, json!(g))),
            Err(e) => Err(e),
        },
        "stop" => match no_fields(&fields, "stop") {
            Ok(()) => super::mode::do_stop(app)
                .await
                .map(|m| (StatusCode::OK, json!(m))),
            Err(e) => Err(e),
        },
        "recover" => match no_fields(&fields, "recover") {
            Ok(()) => super::mode::do_recover(app)
                .await
                .map(|m| (StatusCode::OK, json!(m))),
            Err(e) => Err(e),
        },
        "gains" => super::gains::patch(app, fields)
            .await
            .map(|g| (StatusCode::OK, json!(g))),
        "preview" => super::preview::preview_goal(app, fields)
            .await
            .map(|p| (StatusCode::OK, json!(p))),
        "calibrate" => super::calibration::start(app, fields)
            .await
            .map(|c| (StatusCode::CREATED, json!(c))),
        "calibration_cancel" => match calibration_id(&fields) {
            Ok(id) => super::calibration::cancel_calibration(app, id)
                .await
                .map(|c| (StatusCode::OK, json!(c))),
            Err(e) => Err(e),
        },
        "calibration_apply" => match calibration_id(&fields) {
            Ok(id) => super::calibration::apply_calibration(app, id)
                .await
                .map(|c| (StatusCode::OK, c)),
            Err(e) => Err(e),
        },
        other => Err(ApiError::bad_request(
            "unknown_op",
            format!("unknown op `{other}` ({OPS})"),
        )),
    };
    match result {
        Ok((status, body)) => {
            let summary = match op.as_str() {
                "goal" => super::goals::create_note(status, &body).0,
                "cancel" => super::audit::goal_summary(&body),
                "stop" => "stop: every goal canceled".into(),
                "recover" => format!("recover: {}", body["mode"]),
                "gains" => gains_note.unwrap_or_default(),
                "calibrate" => format!("calibration {} {}", body["id"], body["status"]),
                "calibration_cancel" => format!("calibration {} canceled", body["id"]),
                "calibration_apply" => "calibration applied".into(),
                _ => "ok".into(),
            };
            (op, reply(seq, status, body), Some(summary))
        }
        Err(e) => (op, err(seq, e), None),
    }
}

/// The commands a client may send.
const OPS: &str = "goal, preview, cancel, stop, gains, recover, calibrate, calibration_cancel or calibration_apply";

/// The `id` of a calibration command, its only field.
fn calibration_id(fields: &Value) -> Result<u64, ApiError> {
    let obj = fields.as_object().cloned().unwrap_or_else(Map::new);
    if obj.keys().any(|k| k != "id") {
        return Err(ApiError::bad_request(
            "invalid_body",
            "a calibration command takes only `id`",
        ));
    }
    match obj.get("id") {
        Some(v) => v.as_u64().ok_or_else(|| {
            ApiError::not_found(
                "calibration_not_found",
                format!("no calibration with id {v}"),
            )
        }),
        None => Err(ApiError::bad_request(
            "invalid_body",
            "the command needs `id`",
        )),
    }
}

fn cancel_id(fields: &Value) -> Result<u64, ApiError> {
    let obj = fields.as_object().cloned().unwrap_or_else(Map::new);
    if obj.keys().any(|k| k != "id") {
        return Err(ApiError::bad_request(
            "invalid_body",
            "cancel takes only `id`",
        ));
    }
    match obj.get("id") {
        Some(v) => v
            .as_u64()
            .ok_or_else(|| ApiError::not_found("goal_not_found", format!("no goal with id {v}"))),
        None => Err(ApiError::bad_request("invalid_body", "cancel needs `id`")),
    }
}

fn no_fields(fields: &Value, op: &str) -> Result<(), ApiError> {
    if fields.as_object().is_some_and(|o| !o.is_empty()) {
        Err(ApiError::bad_request(
            "invalid_body",
            format!("{op} takes no fields besides op and seq"),
        ))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_allows_a_burst_then_the_rate() {
        let t0 = Instant::now();
        let mut b = Bucket::new(3.0, 10.0, t0);
        assert!((0..3).all(|_| b.take(t0)));
        assert!(!b.take(t0));
        // 0.1 s later one more token, not two.
        let t1 = t0 + Duration::from_millis(100);
        assert!(b.take(t1));
        assert!(!b.take(t1));
        // A long pause refills to the burst, no further.
        let t2 = t1 + Duration::from_secs(60);
        assert_eq!((0..10).filter(|_| b.take(t2)).count(), 3);
    }
}
