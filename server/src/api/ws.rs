//! `GET /api/ws`: the state stream and the command channel on one WebSocket.
//!
//! **Stream.** Each connection sends the newest snapshot the control loop
//! published every `1 / rate` wall seconds (`?rate=HZ`, default 30, at most
//! the control rate) as a JSON text frame with the state fields, on its own
//! timer. A connection that cannot keep up skips ticks and loses frames; the
//! loop never waits for it nor wakes it ([`crate::runtime::latest`]).
//!
//! **Commands.** A client text frame `{"op": "goal" | "preview" | "cancel" |
//! "stop" | "gains" | "recover" | "fault" | "calibrate" | "calibration_cancel"
//! | "calibration_apply", "seq": n, ...}` carries the REST body in its other
//! fields (`"id"` for cancel and the calibration's commands). It is answered by `{"reply_to": n, "status":
//! <HTTP status>, "body": <the REST answer or error body>}`: each op is the
//! operation its REST twin runs ([`crate::ops::Operation`]), read, checked,
//! authorised and summed up for the audit by the same code. Every command is a change, so where the server has a
//! token it needs the operator's token on the upgrade (`Authorization:
//! Bearer` or `?token=`): without it each command is answered 401, with the
//! viewer's 403 `forbidden_role` (the stream flows for both). A wrong token
//! refuses the upgrade with 401. Each command is recorded in the audit
//! (method `WS`, path `/api/ws OP`), as its REST twin is.
//!
//! **Limits.** At most [`Access::max_ws_clients`](super::Access) connections
//! at once (the upgrade beyond is answered 503 `too_many_clients`), and at
//! most [`Access::max_ws_per_source`](super::Access) from one address (429
//! `too_many_connections`, with `Retry-After`). A client that does not
//! read is closed: a frame the server cannot hand over within
//! [`SEND_TIMEOUT`], or a ping ([`PING_EVERY`]) that has no answer (nor any
//! other message from the client) within [`SEND_TIMEOUT`], ends the
//! connection and frees its place. At most [`IN_FLIGHT`] commands of one
//! connection run at once (429 beyond). A client that goes on sending past
//! [`MAX_REFUSED_IN_A_ROW`] refusals in a row is closed with code 1008
//! (policy violation); opening another counts against its address's
//! request rate and WebSocket cap. A client
//! message (a frame or the frames of one message) over
//! [`super::json::BODY_LIMIT`] (64 KiB, as a REST body) is not read: the
//! connection is closed with code 1009 (message too big). Every message a
//! client sends (text, binary, ping) counts against its command rate
//! ([`COMMANDS_PER_S`] on average, bursts of [`COMMAND_BURST`]; a command
//! costs its operation's [`Operation::cost`]); a command over the limit is
//! answered with status 429 `too_many_requests` and not carried out; so is
//! a message over its source's request rate ([`crate::ops::limits`],
//! shared with its REST requests). Upgrades from a foreign `Origin` are
//! refused before they get here ([`super::guard`]).

use std::time::{Duration, Instant};

use axum::extract::rejection::QueryRejection;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::{json, Value};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;
use utoipa::IntoParams;

use super::auth::{bearer, role, Caller, Role};
use super::error::ApiError;
use super::json::{parse, BODY_LIMIT};
use super::AppState;
use crate::ops::limits::Bucket;
use crate::ops::{self, Operation, Via};

/// Default frames per wall second.
pub const DEFAULT_RATE_HZ: f64 = 30.0;

/// Fewest frames per wall second a stream may ask for.
pub const MIN_RATE_HZ: f64 = 0.1;

/// A connection's sustained command rate, commands per wall second.
pub const COMMANDS_PER_S: f64 = 20.0;

/// A connection's command burst.
pub const COMMAND_BURST: f64 = 40.0;

/// The longest a frame may wait for the client to take it, and a ping for
/// its answer: a client that does not read is closed after it.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a connection closed for a message over the size limit stays
/// open after its close frame (1009) is sent. The rest of that message is
/// still unread on the socket, and closing a socket with unread data
/// resets it: a client that has not yet read the close frame then gets
/// the reset instead, and never learns why. The linger gives it the time
/// to read it; a client reads it at once, so the linger is short.
pub const CLOSE_LINGER: Duration = Duration::from_secs(1);

/// How often the server pings a client.
pub const PING_EVERY: Duration = Duration::from_secs(3);

/// Commands of one connection running at once at most.
pub const IN_FLIGHT: usize = 64;

/// Messages refused in a row (over a rate) after which the connection is
/// closed (1008, policy violation): each costs the server work, and a
/// client that keeps sending past its 429s is not waiting for them.
pub const MAX_REFUSED_IN_A_ROW: u32 = 200;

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
    let max = app.services().config().control_rate_hz;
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
        remote: remote
            .as_ref()
            .map_or_else(|| "unknown".into(), |c| c.0 .0.to_string()),
    };
    let upgrade = match upgrade {
        Ok(u) => u,
        Err(e) => {
            return ApiError::bad_request("not_websocket", e.body_text()).into_response();
        }
    };
    let held = match remote.as_ref().map(|c| c.0 .0.ip()) {
        Some(ip) => match app.inner.ws_sources.open(ip) {
            Ok(held) => Some(held),
            Err(e) => return e.into_response(),
        },
        None => None,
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
            drop((permit, held));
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
    let mut pings = tokio::time::interval(PING_EVERY);
    pings.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut heard = Instant::now();
    let mut refused_in_a_row = 0u32;
    let in_flight = std::sync::Arc::new(tokio::sync::Semaphore::new(IN_FLIGHT));
    let (reply_tx, mut reply_rx) = mpsc::channel::<String>(64);
    // A frame the client does not take within SEND_TIMEOUT ends the session.
    macro_rules! send {
        ($m:expr) => {
            match tokio::time::timeout(SEND_TIMEOUT, sink.send($m)).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => break,
                Err(_) => {
                    tracing::debug!(remote = %caller.remote, "WebSocket client does not read; closed");
                    break;
                }
            }
        };
    }
    loop {
        tokio::select! {
            _ = ticks.tick() => {
                // A snapshot always serialises (`SnapshotJson::get`); were one
                // refused, the stream would go on with the next.
                let Ok(text) = app.snapshot_json() else { continue };
                // A slow client makes this await; the ticks it misses are skipped.
                send!(Message::Text(text));
            }
            _ = pings.tick() => {
                if heard.elapsed() > SEND_TIMEOUT {
                    tracing::debug!(remote = %caller.remote, "WebSocket client answers no ping; closed");
                    break;
                }
                send!(Message::Ping(Default::default()));
            }
            Some(reply) = reply_rx.recv() => {
                send!(Message::Text(reply.into()));
            }
            msg = stream.next() => match msg {
                Some(Ok(Message::Close(_))) | None => break,
                Some(Err(e)) => {
                    if too_big(&e) {
                        let _ = tokio::time::timeout(SEND_TIMEOUT, sink
                            .send(Message::Close(Some(CloseFrame {
                                code: 1009,
                                reason: format!("a message is at most {BODY_LIMIT} bytes").into(),
                            }))))
                            .await;
                        tokio::time::sleep(CLOSE_LINGER).await;
                    }
                    break;
                }
                Some(Ok(Message::Pong(_))) => heard = Instant::now(),
                // Every other message counts against the rates, whatever it
                // is: the connection's, then its source's.
                Some(Ok(m)) => {
                    heard = Instant::now();
                    let limited = if bucket.take(Instant::now()) {
                        app.services().limits.admit(&caller, 1).err()
                    } else {
                        Some(too_many())
                    };
                    if let Some(e) = limited {
                        let s = app.services();
                        let via = Via::WebSocket { op: "" };
                        s.refusals.count(&s.journal, &caller, via, e.status.as_u16(), e.code);
                        refused_in_a_row += 1;
                        if refused_in_a_row > MAX_REFUSED_IN_A_ROW {
                            let _ = tokio::time::timeout(SEND_TIMEOUT, sink
                                .send(Message::Close(Some(CloseFrame {
                                    code: 1008,
                                    reason: format!(
                                        "{MAX_REFUSED_IN_A_ROW} messages in a row over the rate"
                                    )
                                    .into(),
                                }))))
                                .await;
                            break;
                        }
                        let Message::Text(t) = m else { continue };
                        let _ = reply_tx.try_send(err(seq_of(t.as_str()), e).to_string());
                        continue;
                    }
                    refused_in_a_row = 0;
                    match m {
                        Message::Text(t) => {
                            let read = read_command(t.as_bytes());
                            // The message took one command; a costlier operation
                            // takes the rest of its cost, or is not carried out.
                            let extra = read.2.as_ref().map_or(0, |op| op.cost().saturating_sub(1));
                            if extra > 0 && !bucket.take_n(f64::from(extra), Instant::now()) {
                                let _ = reply_tx.try_send(err(read.0, too_many()).to_string());
                                continue;
                            }
                            let Ok(slot) = in_flight.clone().try_acquire_owned() else {
                                let _ = reply_tx.try_send(err(read.0, too_many_in_flight()).to_string());
                                continue;
                            };
                            let app = app.clone();
                            let tx = reply_tx.clone();
                            let caller = caller.clone();
                            tokio::spawn(async move {
                                let reply = run_command(&app, &caller, read).await;
                                drop(slot);
                                let _ = tx.send(reply.to_string()).await;
                            });
                        }
                        Message::Binary(_) => {
                            let e = ApiError::bad_request("invalid_json", "commands are JSON text frames");
                            let _ = reply_tx.try_send(reply(Value::Null, e.status, json!(e.body())).to_string());
                        }
                        _ => {}
                    }
                }
            },
            _ = closing.changed() => {
                let _ = tokio::time::timeout(SEND_TIMEOUT, sink.send(Message::Close(None))).await;
                break;
            }
        }
    }
}

/// The `seq` of a command frame, if it has one.
fn seq_of(text: &str) -> Value {
    serde_json::from_str::<Value>(text)
        .ok()
        .and_then(|mut v| v.get_mut("seq").map(Value::take))
        .unwrap_or(Value::Null)
}

fn too_many_in_flight() -> ApiError {
    ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too_many_requests",
        format!(
            "{IN_FLIGHT} commands of this connection are running; this one was not carried \
             out: wait for their replies"
        ),
    )
    .retry_after(1)
}

fn too_many() -> ApiError {
    ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too_many_requests",
        format!(
            "more than {COMMANDS_PER_S} commands a second (bursts of {COMMAND_BURST}; a \
             preview or a calibration counts as five); this one was not carried out"
        ),
    )
}

fn reply(seq: Value, status: StatusCode, body: Value) -> Value {
    json!({"reply_to": seq, "status": status.as_u16(), "body": body})
}

fn err(seq: Value, e: ApiError) -> Value {
    reply(seq, e.status, json!(e.body()))
}

/// A command frame read: its `seq`, its `op` (empty when it has none) and
/// the operation (or why it is refused). Never panics on any input.
pub fn read_command(text: &[u8]) -> (Value, String, Result<Operation, ApiError>) {
    let v: Value = match parse(text) {
        Ok(v) => v,
        Err(e) => return (Value::Null, String::new(), Err(e)),
    };
    let Value::Object(mut obj) = v else {
        return (
            Value::Null,
            String::new(),
            Err(ApiError::bad_request(
                "invalid_body",
                "a command is a JSON object with `op` and `seq`",
            )),
        );
    };
    let seq = obj.remove("seq").unwrap_or(Value::Null);
    match obj.remove("op") {
        Some(Value::String(op)) => {
            let parsed = Operation::parse(&op, Value::Object(obj));
            (seq, op, parsed)
        }
        _ => (
            seq,
            String::new(),
            Err(ApiError::bad_request(
                "invalid_body",
                format!("missing `op` ({})", ops::NAMES.join(", ")),
            )),
        ),
    }
}

/// Runs one command read by [`read_command`] for `caller` and records it
/// in the audit (method `WS`, path `/api/ws OP`); returns the reply frame.
pub async fn run_command(
    app: &AppState,
    caller: &Caller,
    (seq, op, parsed): (Value, String, Result<Operation, ApiError>),
) -> Value {
    let via = Via::WebSocket { op: &op };
    match ops::perform_recorded(app.services(), caller, via, parsed).await {
        Ok(o) => reply(seq, o.status, o.body),
        Err(e) => err(seq, e),
    }
}

/// Reads and runs one command frame from `caller` ([`read_command`],
/// [`run_command`]); returns the reply frame.
pub async fn command(app: &AppState, text: &[u8], caller: &Caller) -> Value {
    run_command(app, caller, read_command(text)).await
}
