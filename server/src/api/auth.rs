//! Bearer-token auth for every request that changes something: POST, PUT,
//! PATCH and DELETE need `Authorization: Bearer <token>` when the server has a
//! token (`--token` or `CABLETWIN_TOKEN`). GET and HEAD never do. WebSocket
//! commands check the same token (header on the upgrade or `?token=`), see
//! [`super::ws`]. The token is compared in constant time and never printed
//! ([`Token`]'s `Debug` hides it; the request log leaves out query strings).

use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderMap, Method, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;
use super::AppState;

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

/// Whether `given` satisfies the server's token (always, when it has none).
pub fn authorized(app: &AppState, given: Option<&str>) -> bool {
    match &app.inner.token {
        None => true,
        Some(t) => given.is_some_and(|g| t.matches(g)),
    }
}

/// Middleware: 401 for a changing request without the right token.
pub async fn require_token(
    State(app): State<AppState>,
    req: Request<Body>,
    next: Next,
) -> Response {
    let changes = matches!(
        *req.method(),
        Method::POST | Method::PUT | Method::PATCH | Method::DELETE
    );
    if changes && !authorized(&app, bearer(req.headers())) {
        return ApiError::unauthorized().into_response();
    }
    next.run(req).await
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
