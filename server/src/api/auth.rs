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

use super::AppState;
pub use crate::ops::{ApiError, Caller, Role};

/// The server's bearer token. Its `Debug` does not show it, so no log line
/// or panic message can.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    /// A token; `None` for an empty string (an empty `CABLETWIN_TOKEN` means
    /// no token, not the empty one).
    pub fn new(token: impl Into<String>) -> Option<Self> {
        let t = token.into();
        (!t.is_empty()).then_some(Self(t))
    }

    /// Whether `given` is this token, in time independent of where they
    /// differ (`subtle`; only the length can show).
    pub fn matches(&self, given: &str) -> bool {
        use subtle::ConstantTimeEq;
        self.0.as_bytes().ct_eq(given.as_bytes()).into()
    }
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<hidden>)")
    }
}

/// The bearer token of a request's headers, if any.
pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(str::trim)
}

/// The role of a request bearing `given` (both tokens compared, in constant
/// time, whatever matches).
pub fn role(app: &AppState, given: Option<&str>) -> Role {
    let Some(operator) = &app.inner.token else {
        return Role::Operator;
    };
    let Some(g) = given else {
        return Role::Anonymous;
    };
    let is_operator = operator.matches(g);
    let is_viewer = app
        .inner
        .viewer_token
        .as_ref()
        .is_some_and(|v| v.matches(g));
    if is_operator {
        Role::Operator
    } else if is_viewer {
        Role::Viewer
    } else {
        Role::Anonymous
    }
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
            remote: super::audit::remote_of(&parts.extensions),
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
        token_required: app.inner.token.is_some(),
        may_change: r == Role::Operator,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_comparison() {
        let t = Token::new("secret").unwrap();
        assert!(t.matches("secret"));
        assert!(!t.matches("secreT"));
        assert!(!t.matches("secret2"));
        assert!(!t.matches("secre"));
        assert!(!t.matches(""));
        assert!(Token::new("").is_none());
    }

    #[test]
    fn token_is_never_printed() {
        let t = Token::new("hunter2").unwrap();
        assert!(!format!("{t:?} {:?}", Some(&t)).contains("hunter2"));
    }
}
