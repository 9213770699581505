//! Bearer-token auth and roles. The operator's token (`--token` or
//! `CABLETWIN_TOKEN`) may do everything; the viewer's (`--viewer-token` or
//! `CABLETWIN_VIEWER_TOKEN`) may read everything and stream. Every request
//! that changes something (POST, PUT, PATCH, DELETE) needs the operator's
//! token when the server has one: without it (or with a wrong one) 401, with
//! the viewer's 403 `forbidden_role`. GET and HEAD never need a token.
//! WebSocket commands follow the same rule with the token of the upgrade
//! (header or `?token=`), see [`super::ws`]. Tokens are compared in constant
//! time (both, always) and never printed ([`Token`]'s `Debug` hides it; the
//! request log leaves out query strings).

use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderMap, Method, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use serde::Serialize;
use utoipa::ToSchema;

use std::net::SocketAddr;

use axum::extract::ConnectInfo;

use super::AppState;
pub use crate::ops::{ApiError, Caller, Role, Token};

/// The bearer token of a request's headers, if any.
pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(str::trim)
}

/// The client's address as the accept loop saw it, or `unknown` (a router
/// served without [`crate::run`], as in the in-process tests).
pub fn remote_of(ext: &axum::http::Extensions) -> String {
    ext.get::<ConnectInfo<SocketAddr>>()
        .map_or_else(|| "unknown".to_string(), |c| c.0.to_string())
}

/// The role of a request bearing `given` ([`crate::ops::Tokens::role`]).
pub fn role(app: &AppState, given: Option<&str>) -> Role {
    app.inner.tokens.role(given)
}

/// Whether `given` is the operator's (always, when the server has no token).
pub fn authorized(app: &AppState, given: Option<&str>) -> bool {
    role(app, given) == Role::Operator
}

/// The refusal of a change for `role`, if it may not make one.
pub fn may_change(role: Role) -> Result<(), ApiError> {
    role.may(Role::Operator)
}

/// The caller of a REST request: the role of its bearer token, the
/// client's address.
impl FromRequestParts<AppState> for Caller {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(
        parts: &mut Parts,
        app: &AppState,
    ) -> Result<Self, Self::Rejection> {
        Ok(Caller {
            role: role(app, bearer(&parts.headers)),
            remote: remote_of(&parts.extensions),
        })
    }
}

/// Middleware: 401 for a changing request without the operator's token,
/// 403 `forbidden_role` with the viewer's.
pub async fn require_token(
    State(app): State<AppState>,
    req: Request<Body>,
    next: Next,
) -> Response {
    let changes = matches!(
        *req.method(),
        Method::POST | Method::PUT | Method::PATCH | Method::DELETE
    );
    if changes {
        if let Err(e) = may_change(role(&app, bearer(req.headers()))) {
            return e.into_response();
        }
    }
    next.run(req).await
}

/// Answer of `GET /api/whoami`.
#[derive(Debug, Serialize, ToSchema)]
pub struct WhoAmI {
    /// The role of this request's token: `operator`, `viewer` or
    /// `anonymous` (no token, or a wrong one, where the server has one).
    pub role: Role,
    /// The server has an operator token (changes need it).
    pub token_required: bool,
    /// Whether this role may change something (the web UI shows commands).
    pub may_change: bool,
}

/// Which role the request's token has (the web UI hides the commands of a
/// viewer). Never refused: a wrong token is `anonymous`.
#[utoipa::path(get, path = "/api/whoami", tag = "server",
    responses((status = 200, description = "the role of the request's bearer token", body = WhoAmI)))]
pub async fn whoami(State(app): State<AppState>, headers: HeaderMap) -> axum::Json<WhoAmI> {
    let r = role(&app, bearer(&headers));
    axum::Json(WhoAmI {
        role: r,
        token_required: app.inner.tokens.operator.is_some(),
        may_change: r == Role::Operator,
    })
}
