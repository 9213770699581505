//! Bearer-token auth for every request that changes something: POST, PUT,
//! PATCH and DELETE need `Authorization: Bearer <token>` when the server has a
//! token (`--token` or `CABLETWIN_TOKEN`). GET and HEAD never do. WebSocket
//! commands check the same token (header on the upgrade or `?token=`), see
//! [`super::ws`].

use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderMap, Method, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;
use super::AppState;

/// Compares in time independent of where the strings differ.
pub fn token_matches(expected: &str, given: &str) -> bool {
    let (a, b) = (expected.as_bytes(), given.as_bytes());
    let mut diff = (a.len() ^ b.len()) as u8 | u8::from(a.len() != b.len());
    for i in 0..a.len().max(b.len()) {
        diff |= a.get(i).copied().unwrap_or(0) ^ b.get(i).copied().unwrap_or(0);
    }
    diff == 0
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
        Some(t) => given.is_some_and(|g| token_matches(t, g)),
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
        assert!(token_matches("secret", "secret"));
        assert!(!token_matches("secret", "secreT"));
        assert!(!token_matches("secret", "secret2"));
        assert!(!token_matches("secret", ""));
        assert!(token_matches("", ""));
    }
}
