//! The HTTP/WebSocket API of `docs/api.md`, one file per resource.
//!
//! | file | paths |
//! | --- | --- |
//! | [`health`] | `GET /api/health` |
//! | [`config`] | `GET /api/config`, `GET /api/config.toml` |
//! | [`payloads`] | `GET /api/payloads` |
//! | [`calibration`] | `POST/GET /api/calibration`, `GET/DELETE /api/calibration/{id}`, `POST /api/calibration/{id}/apply`, `GET /api/calibration/online`, `POST /api/calibration/online/apply` |
//! | [`web`] | `/` and the web UI's files, built into the binary |
//! | [`state`] | `GET /api/state`, `GET /api/timing` (loop timing figures) |
//! | [`telemetry`] | `GET /api/telemetry?seconds=N` |
//! | [`goals`] | `POST/GET /api/goals`, `GET/DELETE /api/goals/{id}` |
//! | [`preview`] | `POST /api/goals/preview` |
//! | [`faults`] | `POST/GET /api/sim/faults`, `PATCH /api/sim/plant` |
//! | [`gains`] | `GET/PATCH /api/gains`, `GET /api/gains/lqr` |
//! | [`mode`] | `POST /api/stop`, `POST /api/recover` |
//! | [`debug`] | `POST /api/debug/loop`, only under the hidden `serve --debug-hooks` (the tests' triggers of the loop's failures) |
//! | [`ws`] | `GET /api/ws` (stream and commands) |
//! | [`audit`] | `GET /api/audit` (the audit trail), and what [`edge`] records of every change and refusal |
//! | [`auth`] | `GET /api/whoami` (the role of a token), roles and the token check |
//! | [`openapi`] | `GET /api/openapi.json` (generated from these handlers by utoipa) |
//! | [`edge`], [`error`], [`json`], [`auth`], [`guard`] | the one middleware, the error body, the JSON extractor with its body limit and read timeout, token auth, origin and host checks |
//! | [`conns`] | open connections and WebSockets per source address, capped |
//!
//! Layers, outermost first: trace (paths without query strings, so a
//! `?token=` is never logged); the [`edge`]: origin and host checks
//! ([`guard`], 403), then the audit ([`audit`]: every request that changes
//! something, whatever answers it) and the error-body normalizer on the way
//! back; body limit ([`json::BODY_LIMIT`], 413); token auth and roles (401,
//! 403 `forbidden_role`) on the routes that need them. No CORS layer: browsers get the same-origin web UI from `/`;
//! cross-origin requests that change anything are refused.

pub mod audit;
pub mod auth;
pub mod calibration;
pub mod config;
pub mod conns;
pub mod debug;
pub mod edge;
pub mod error;
pub mod faults;
pub mod gains;
pub mod goals;
pub mod guard;
pub mod health;
pub mod json;
pub mod mode;
pub mod openapi;
pub mod payloads;
pub mod preview;
pub mod state;
pub mod telemetry;
pub mod web;
pub mod ws;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use axum::extract::DefaultBodyLimit;
use axum::response::{IntoResponse, Response};
use axum::routing::{any, get, patch, post};
use axum::Router;
use tokio::sync::watch;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;

use crate::ops::{self, ApiError, Caller, Operation, Services};
use crate::runtime::snapshot::Snapshot;
use crate::runtime::telemetry::Ring;

/// Who may reach the server and how much of it: the origin and host
/// checks, the requests per source, the connection and WebSocket limits.
#[derive(Debug, Clone)]
pub struct Access {
    /// Origin and host checks.
    pub guard: guard::Guard,
    /// Concurrent WebSocket clients at most (503 `too_many_clients` beyond).
    pub max_ws_clients: usize,
    /// WebSockets open at once from one address (429 beyond).
    pub max_ws_per_source: usize,
    /// HTTP connections open at once from one address (429 beyond).
    pub max_connections_per_source: usize,
    /// HTTP connections open at once in all (429 beyond).
    pub max_connections: usize,
    /// Requests per second per source ([`crate::ops::limits`]).
    pub rate_limits: crate::ops::limits::RateLimits,
}

/// Default [`Access::max_ws_clients`].
pub const MAX_WS_CLIENTS: usize = 64;

impl Default for Access {
    /// A server on loopback with no extra names or origins.
    fn default() -> Self {
        Self {
            guard: guard::Guard::default(),
            max_ws_clients: MAX_WS_CLIENTS,
            max_ws_per_source: conns::MAX_WS_PER_SOURCE,
            max_connections_per_source: conns::MAX_CONNECTIONS_PER_SOURCE,
            max_connections: conns::MAX_CONNECTIONS,
            rate_limits: Default::default(),
        }
    }
}

/// Everything the handlers share. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    /// The shared parts.
    pub inner: Arc<Inner>,
    /// Set to `true` when the server shuts down; WebSocket tasks close.
    pub closing: Arc<watch::Sender<bool>>,
}

/// The shared parts of [`AppState`]: the services every operation runs
/// against, and what only HTTP has (tokens, the origin and host checks,
/// the WebSocket slots, the state's JSON, the telemetry ring, the pages).
pub struct Inner {
    /// The model, the loop, the goals, the calibrations, the journal.
    pub services: Arc<Services>,
    /// The operator's and the viewer's bearer tokens.
    pub tokens: ops::Tokens,
    /// Origin and host checks.
    pub guard: guard::Guard,
    /// One permit per open WebSocket ([`Access::max_ws_clients`]).
    pub ws_clients: Arc<tokio::sync::Semaphore>,
    /// The WebSockets open, by source ([`Access::max_ws_per_source`]).
    pub ws_sources: Arc<conns::Conns>,
    /// The HTTP connections open, by source
    /// ([`Access::max_connections_per_source`], [`Access::max_connections`]).
    pub connections: Arc<conns::Conns>,
    /// The state's JSON, serialised once per snapshot for every reader.
    pub state_json: state::SnapshotJson,
    /// Telemetry ring.
    pub ring: Arc<Mutex<Ring>>,
    /// The Rerun web viewer's page (`--rerun-serve`).
    pub rerun_web_url: Option<String>,
    /// The Rerun gRPC server's proxy URL (`--rerun-serve`).
    pub rerun_grpc_url: Option<String>,
    /// The web UI's folder, served at `/` (none: `/` answers 404 saying so).
    pub web_dir: Option<PathBuf>,
    /// `POST /api/debug/loop` is routed (`serve --debug-hooks`, tests only).
    pub debug_hooks: bool,
}

impl AppState {
    /// The services operations run against.
    pub fn services(&self) -> &Services {
        &self.inner.services
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> Snapshot {
        self.services().snapshot()
    }

    /// The newest snapshot's JSON, serialised once for every reader
    /// ([`state::SnapshotJson`]).
    pub fn snapshot_json(&self) -> Result<axum::extract::ws::Utf8Bytes, ApiError> {
        self.inner
            .state_json
            .get(&self.services().control.state)
            .map_err(|e| {
                ApiError::new(
                    axum::http::StatusCode::INTERNAL_SERVER_ERROR,
                    "internal",
                    format!("the state did not serialise: {e}"),
                )
            })
    }
}

/// Runs an operation a REST handler read (or refused while reading) for
/// `caller` and answers it: its status and body, and its note for the
/// audit the edge records ([`edge`]).
pub async fn perform(app: &AppState, caller: Caller, op: Result<Operation, ApiError>) -> Response {
    let mut res = match ops::perform(app.services(), &caller, op).await {
        Ok(o) => {
            let mut res = (o.status, axum::Json(o.body)).into_response();
            res.extensions_mut().insert(audit::AuditNote(o.note));
            res
        }
        Err(e) => e.into_response(),
    };
    res.extensions_mut().insert(audit::Decided);
    res
}

/// `--web-dir` names a folder without the web UI's `index.html`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--web-dir {}: no index.html there (the web UI's files are the `web/` folder of the source tree)",
    .0.display()
)]
pub struct NoWebUi(pub PathBuf);

/// The folder of the web UI: `given` (`--web-dir`, or `CABLETWIN_WEB_DIR`),
/// else none: the files built into the binary ([`web`]). A given folder
/// without `index.html` is refused.
pub fn web_dir(given: Option<PathBuf>) -> Result<Option<PathBuf>, NoWebUi> {
    match given {
        Some(dir) if dir.join("index.html").is_file() => Ok(Some(dir)),
        Some(dir) => Err(NoWebUi(dir)),
        // The files built into the binary ([`web`]).
        None => Ok(None),
    }
}

/// The request log's span: method and path, never the query string (a
/// WebSocket client may carry its token there) nor the headers.
fn request_span(req: &axum::http::Request<axum::body::Body>) -> tracing::Span {
    tracing::debug_span!("request", method = %req.method(), path = %req.uri().path())
}

async fn api_not_found() -> ApiError {
    ApiError::not_found("not_found", "no such API path")
}

/// The whole router.
pub fn router(app: AppState) -> Router {
    // The token check wraps each route's handlers, not its 405 answer: a
    // method a path does not have is a 405 with or without the token, an
    // unknown path a 404.
    let auth = axum::middleware::from_fn_with_state(app.clone(), auth::require_token);
    let api = Router::new()
        .route("/api/health", get(health::health))
        .route("/api/config", get(config::config))
        .route("/api/config.toml", get(config::config_toml))
        .route("/api/state", get(state::state))
        .route("/api/timing", get(state::timing))
        .route("/api/payloads", get(payloads::payloads))
        .route("/api/telemetry", get(telemetry::telemetry))
        .route(
            "/api/goals",
            get(goals::list)
                .post(goals::create)
                .route_layer(auth.clone()),
        )
        .route(
            "/api/goals/preview",
            post(preview::create).route_layer(auth.clone()),
        )
        .route(
            "/api/goals/{id}",
            get(goals::get_one)
                .delete(goals::cancel)
                .route_layer(auth.clone()),
        )
        .route(
            "/api/gains",
            get(gains::get_gains)
                .patch(gains::patch_gains)
                .route_layer(auth.clone()),
        )
        .route("/api/gains/lqr", get(gains::lqr))
        .route(
            "/api/sim/faults",
            get(faults::list)
                .post(faults::inject)
                .route_layer(auth.clone()),
        )
        .route(
            "/api/sim/plant",
            patch(faults::patch_plant).route_layer(auth.clone()),
        )
        .route("/api/calibration/online", get(calibration::online))
        .route(
            "/api/calibration/online/apply",
            post(calibration::online_apply).route_layer(auth.clone()),
        )
        .route(
            "/api/calibration",
            get(calibration::list)
                .post(calibration::create)
                .route_layer(auth.clone()),
        )
        .route(
            "/api/calibration/{id}",
            get(calibration::get_one)
                .delete(calibration::cancel)
                .route_layer(auth.clone()),
        )
        .route(
            "/api/calibration/{id}/apply",
            post(calibration::apply).route_layer(auth.clone()),
        )
        .route("/api/stop", post(mode::stop).route_layer(auth.clone()))
        .route(
            "/api/recover",
            post(mode::recover).route_layer(auth.clone()),
        )
        .route("/api/ws", get(ws::ws))
        .route("/api/audit", get(audit::list))
        .route("/api/whoami", get(auth::whoami))
        .route("/api/openapi.json", get(openapi::openapi_json));
    // The tests' triggers, on a server started with them only.
    let api = if app.inner.debug_hooks {
        api.route("/api/debug/loop", post(debug::loop_hook).route_layer(auth))
    } else {
        api
    };
    let api = api
        // Unknown API paths answer a JSON 404 (the web UI's files are not
        // looked for under /api). The routes are flat, not nested: a
        // nested router rewrites every request's URI.
        .route("/api", any(api_not_found))
        .route("/api/{*rest}", any(api_not_found));
    api.fallback_service(match &app.inner.web_dir {
        Some(dir) => axum::routing::get_service(ServeDir::new(dir)),
        None => axum::routing::get_service(tower::service_fn(
            |req: axum::http::Request<axum::body::Body>| async move {
                Ok::<_, std::convert::Infallible>(web::serve(req.uri().clone()).await)
            },
        )),
    })
    .layer(DefaultBodyLimit::max(json::BODY_LIMIT))
    .layer(RequestBodyLimitLayer::new(json::BODY_LIMIT))
    .layer(axum::middleware::from_fn_with_state(
        app.clone(),
        edge::edge,
    ))
    .layer(TraceLayer::new_for_http().make_span_with(request_span))
    .with_state(app)
}
