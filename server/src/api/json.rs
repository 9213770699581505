//! The JSON body extractor: the same parsing (and the same 400/413 answers)
//! for REST bodies and WebSocket commands.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::StatusCode;
use serde::de::DeserializeOwned;

use super::error::ApiError;
pub use crate::ops::json::{from_value, parse};

/// Largest request body accepted, bytes (413 above).
pub const BODY_LIMIT: usize = 64 * 1024;

/// Time a client has to send its whole body (408 `timeout` after), so a
/// client that sends a byte a second holds nothing for long. The headers
/// have [`crate::HEADER_TIMEOUT`].
pub const BODY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// A JSON body parsed into `T`; anything that is not JSON of that shape is a
/// 400 with the parser's message, a body over [`BODY_LIMIT`] a 413.
pub struct JsonBody<T>(pub T);

impl<S, T> FromRequest<S> for JsonBody<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        parse(&body_bytes(req, state).await?).map(JsonBody)
    }
}

/// A JSON body that may be left out: no body (or only white space) is
/// `null`; anything else is read as [`JsonBody`] reads it.
pub struct OptionalJsonBody(pub serde_json::Value);

impl<S> FromRequest<S> for OptionalJsonBody
where
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = body_bytes(req, state).await?;
        if bytes.iter().all(u8::is_ascii_whitespace) {
            return Ok(Self(serde_json::Value::Null));
        }
        parse(&bytes).map(Self)
    }
}

/// The whole body, within [`BODY_TIMEOUT`] and [`BODY_LIMIT`].
async fn body_bytes<S: Send + Sync>(req: Request, state: &S) -> Result<Bytes, ApiError> {
    let read = tokio::time::timeout(BODY_TIMEOUT, Bytes::from_request(req, state));
    let bytes = read.await.map_err(|_| {
        ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            format!(
                "the request body did not arrive within {} s",
                BODY_TIMEOUT.as_secs()
            ),
        )
    })?;
    bytes.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload_too_large",
                format!("the request body is over the limit of {BODY_LIMIT} bytes"),
            )
        } else {
            ApiError::bad_request("invalid_body", e.body_text())
        }
    })
}
