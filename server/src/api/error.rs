//! The error body of every 4xx/5xx answer, `{"error": "<machine_code>",
//! "message": "<what a person reads>"}`, and the middleware that gives it to
//! answers the handlers did not write (unknown routes, wrong methods, path and
//! query rejections, the body limit layer).

pub use crate::ops::error::{ApiError, ErrorBody};
use axum::body::Body;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// The machine code of an error answer, for the audit.
#[derive(Debug, Clone, Copy)]
pub struct ErrorCode(pub &'static str);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut res = (self.status, axum::Json(self.body())).into_response();
        res.extensions_mut().insert(ErrorCode(self.code));
        if let Some(s) = self.retry_after {
            res.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        res
    }
}

/// The machine code and message for an error status nobody described.
pub fn default_for(status: StatusCode) -> (&'static str, &'static str) {
    match status.as_u16() {
        400 => ("bad_request", "the request is malformed"),
        401 => ("unauthorized", "missing or wrong token"),
        403 => ("forbidden", "the request is not allowed"),
        404 => ("not_found", "no such resource"),
        405 => ("method_not_allowed", "method not allowed on this path"),
        408 => ("timeout", "the request took too long"),
        413 => (
            "payload_too_large",
            "the request body is over the size limit",
        ),
        415 => ("unsupported_media_type", "the body must be JSON"),
        422 => ("unprocessable", "the request cannot be carried out"),
        429 => ("too_many_requests", "too many requests"),
        500 => ("internal", "internal server error"),
        503 => ("unavailable", "service unavailable"),
        _ if status.is_client_error() => ("client_error", "the request was refused"),
        _ => ("server_error", "the server failed"),
    }
}

/// Any 4xx/5xx answer that is not already JSON gets the error body
/// ([`super::edge`] passes every answer through here). The original text
/// (axum's rejection message) becomes the message.
pub async fn normalize(res: Response) -> Response {
    let status = res.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return res;
    }
    let is_json = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return res;
    }
    let (mut parts, body) = res.into_parts();
    let text = axum::body::to_bytes(body, 16 * 1024)
        .await
        .ok()
        .and_then(|b| String::from_utf8(b.to_vec()).ok())
        .filter(|s| !s.trim().is_empty());
    let (code, default) = default_for(status);
    let body = ErrorBody {
        error: code.to_string(),
        message: text.unwrap_or_else(|| default.to_string()),
    };
    let bytes = serde_json::to_vec(&body).unwrap_or_default();
    parts.headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    parts.headers.remove(header::CONTENT_LENGTH);
    Response::from_parts(parts, Body::from(bytes))
}
