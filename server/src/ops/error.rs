//! The error of an operation, whichever transport carried it: an HTTP
//! status, a machine code and what a person reads. REST answers it as is
//! (`crate::api::error`), a WebSocket command in its reply's `status` and
//! `body`, an OPC UA method as the status code the status stands for
//! (`crate::opcua::methods::status_of`).

use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The body of every error answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    /// Machine-readable code, e.g. `invalid_json`, `unauthorized`,
    /// `goal_not_found`, `goal_infeasible`, `invalid_gains`, `in_fault`.
    pub error: String,
    /// What a person reads.
    pub message: String,
}

/// An error answer.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Machine code.
    pub code: &'static str,
    /// Message.
    pub message: String,
}

impl ApiError {
    /// Any status.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
        }
    }
    /// 400: the body is not JSON or has wrong types.
    pub fn bad_request(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, code, message)
    }
    /// 401.
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "missing or wrong token: send `Authorization: Bearer <token>`",
        )
    }
    /// 403: a foreign origin or host.
    pub fn forbidden(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::FORBIDDEN, code, message)
    }
    /// 403 `forbidden_role`: the viewer's token on a change.
    pub fn forbidden_role() -> Self {
        Self::new(
            StatusCode::FORBIDDEN,
            "forbidden_role",
            "the viewer's token may read and stream, not change anything; send the operator's token",
        )
    }
    /// 503 `journal_failed`: the journal did not take a change's records.
    pub fn journal_failed(what: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "journal_failed",
            format!(
                "{what}; the change may have been made but is not on disk: see the server's log"
            ),
        )
    }
    /// 404.
    pub fn not_found(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, code, message)
    }
    /// 409.
    pub fn conflict(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, code, message)
    }
    /// 422.
    pub fn unprocessable(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, message)
    }
    /// 503 `journal_failed`: a change refused before it was made, the
    /// journal taking no write.
    pub fn journal_refused(what: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "journal_failed",
            format!("{what}; refused, nothing was changed (a change is made only when its record can be kept)"),
        )
    }
    /// 503: the control loop did not answer.
    pub fn loop_unavailable() -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "control_loop_unavailable",
            "the control loop did not answer",
        )
    }
    /// The body.
    pub fn body(&self) -> ErrorBody {
        ErrorBody {
            error: self.code.to_string(),
            message: self.message.clone(),
        }
    }
}

impl From<crate::goals::GoalRequestError> for ApiError {
    /// 422 `invalid_goal`, naming what is wrong.
    fn from(e: crate::goals::GoalRequestError) -> Self {
        Self::unprocessable("invalid_goal", e.to_string())
    }
}
