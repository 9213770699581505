//! The audit trail: every request that changes something, and every refusal
//! of one, recorded in the journal ([`crate::journal::AuditRecord`]), and
//! `GET /api/audit` (the operator's).
//!
//! The audit ([`Pending`], in [`super::edge`]) sees every request with a method that changes
//! something (POST, PUT, PATCH, DELETE), whatever its answer (the origin,
//! host and token checks and the body limit included), and WebSocket
//! upgrades that are refused (401, 403). WebSocket commands and OPC UA
//! calls are recorded where the operations layer runs them
//! ([`crate::ops::perform_recorded`]). A handler says what it did with an
//! [`AuditNote`] in its answer's extensions (`goal 12 queued`); a refusal is
//! summed up by its error code (every [`super::error::ApiError`] answer
//! carries an [`super::error::ErrorCode`]).

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, Method, Request};
use axum::response::Response;
use axum::Json;
use serde::Deserialize;
use utoipa::IntoParams;

use super::auth;
use super::error::{ApiError, ErrorBody};
use super::AppState;
use crate::journal::{store, AuditRecord};
use crate::ops::audit::record;
use crate::ops::{Caller, Role, Via};

/// What a handler did, for the audit (`goal 12 queued`).
#[derive(Debug, Clone)]
pub struct AuditNote(pub String);

/// The `token` of a query string (the WebSocket's `?token=`), decoded.
fn query_token(query: Option<&str>) -> Option<String> {
    query?.split('&').find_map(|kv| {
        let v = kv.strip_prefix("token=")?;
        Some(
            percent_encoding::percent_decode_str(&v.replace('+', " "))
                .decode_utf8_lossy()
                .into_owned(),
        )
    })
}

/// What the audit keeps of a request that changes something (or asks for a
/// WebSocket upgrade) while it is answered: [`Pending::begin`] before,
/// [`Pending::finish`] with the answer ([`super::edge`]).
pub struct Pending {
    method: Method,
    changes: bool,
    path: String,
    remote: String,
    role: Role,
}

impl Pending {
    /// `None` for a plain read: nothing of it is recorded.
    pub fn begin(app: &AppState, req: &Request<Body>) -> Option<Self> {
        let method = req.method().clone();
        let changes = matches!(
            method,
            Method::POST | Method::PUT | Method::PATCH | Method::DELETE
        );
        let upgrade = req.headers().contains_key(axum::http::header::UPGRADE);
        if !changes && !upgrade {
            return None;
        }
        let token = auth::bearer(req.headers())
            .map(str::to_string)
            .or_else(|| query_token(req.uri().query()));
        Some(Self {
            method,
            changes,
            path: req.uri().path().to_string(),
            remote: auth::remote_of(req.extensions()),
            role: auth::role(app, token.as_deref()),
        })
    }

    /// Records every change and every refused upgrade (401, 403) with
    /// what `res` says of it.
    pub fn finish(self, app: &AppState, res: &Response) {
        let status = res.status();
        if !self.changes && !matches!(status.as_u16(), 401 | 403) {
            return;
        }
        let summary = if let Some(n) = res.extensions().get::<AuditNote>() {
            n.0.clone()
        } else if let Some(c) = res.extensions().get::<super::error::ErrorCode>() {
            c.0.to_string()
        } else if status.is_client_error() || status.is_server_error() {
            super::error::default_for(status).0.to_string()
        } else {
            "ok".to_string()
        };
        let caller = Caller {
            role: self.role,
            remote: self.remote,
        };
        let via = Via::Rest {
            method: self.method.as_str(),
            path: &self.path,
        };
        record(
            &app.services().journal,
            &caller,
            via,
            status.as_u16(),
            summary,
        );
    }
}

/// Query of `GET /api/audit`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AuditQuery {
    /// Records after this id (default 0: from the oldest kept; at most 2^63 − 1).
    #[param(minimum = 0, maximum = 9223372036854775807_i64)]
    pub since: Option<u64>,
    /// At most this many (1 to 1000, default 100).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<usize>,
}

/// Most records one `GET /api/audit` answers.
pub const MAX_LIMIT: usize = 1000;

/// The audit trail, oldest first: every request that changed something or
/// was refused (REST and WebSocket commands), with wall-clock time, role,
/// remote address, method, path, status and a summary. Operator only.
#[utoipa::path(get, path = "/api/audit", tag = "server", params(AuditQuery),
    security(("bearer" = [])),
    responses((status = 200, description = "audit records after `since`, oldest first", body = [AuditRecord]),
              (status = 400, description = "since or limit is not a number", body = ErrorBody),
              (status = 401, description = "`unauthorized`: missing or wrong token", body = ErrorBody),
              (status = 403, description = "`forbidden_role`: the viewer's token", body = ErrorBody),
              (status = 422, description = "limit outside [1, 1000], since over 2^63 − 1", body = ErrorBody),
              (status = 500, description = "the journal could not be read", body = ErrorBody)))]
pub async fn list(
    State(app): State<AppState>,
    headers: HeaderMap,
    q: Result<Query<AuditQuery>, QueryRejection>,
) -> Result<Json<Vec<AuditRecord>>, ApiError> {
    match auth::role(&app, auth::bearer(&headers)) {
        Role::Operator => {}
        Role::Viewer => return Err(ApiError::forbidden_role()),
        Role::Anonymous => return Err(ApiError::unauthorized()),
    }
    let Query(q) = q.map_err(|e| ApiError::bad_request("invalid_query", e.body_text()))?;
    let limit = q.limit.unwrap_or(100);
    if !(1..=MAX_LIMIT).contains(&limit) {
        return Err(ApiError::unprocessable(
            "invalid_limit",
            format!("limit must be 1 to {MAX_LIMIT}, got {limit}"),
        ));
    }
    let since = q.since.unwrap_or(0);
    if since > i64::MAX as u64 {
        return Err(ApiError::unprocessable(
            "invalid_since",
            format!("since must be 0 to {}, got {since}", i64::MAX),
        ));
    }
    let records = app
        .services()
        .journal
        .read(move |c| store::audit(c, since, limit))
        .await
        .map_err(|e| crate::ops::services::journal_error(&e))?
        .unwrap_or_default();
    Ok(Json(records))
}
