//! Who asks ([`Role`], [`Caller`]) and the record the audit keeps of what
//! they asked ([`record`]), whichever transport carried it.

use serde::Serialize;
use utoipa::ToSchema;

use super::error::ApiError;
use crate::journal::{now_rfc3339, AuditRecord, Journal};

/// Who a request is, by its token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// May do everything: the operator's token, or any request where the
    /// server has no token.
    Operator,
    /// The viewer's token: reads and streams, changes nothing.
    Viewer,
    /// No token, or a wrong one, where the server has one: reads and streams.
    Anonymous,
}

impl Role {
    /// As the API and the audit write it.
    pub fn name(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Viewer => "viewer",
            Role::Anonymous => "anonymous",
        }
    }

    /// The refusal of an operation that needs `needed`, if this role may
    /// not run it: 401 without a token (or with a wrong one), 403
    /// `forbidden_role` with the viewer's.
    pub fn may(self, needed: Role) -> Result<(), ApiError> {
        match (needed, self) {
            (_, Role::Operator) | (Role::Anonymous, _) | (Role::Viewer, Role::Viewer) => Ok(()),
            (_, Role::Viewer) => Err(ApiError::forbidden_role()),
            (_, Role::Anonymous) => Err(ApiError::unauthorized()),
        }
    }
}

/// Who asks: their role and their address (`unknown` where the transport
/// does not know it).
#[derive(Debug, Clone)]
pub struct Caller {
    /// The role.
    pub role: Role,
    /// The remote address, or `unknown`.
    pub remote: String,
}

/// The transport a request came by, as the audit names it.
#[derive(Debug, Clone, Copy)]
pub enum Via<'a> {
    /// An HTTP request: its method and path.
    Rest {
        /// `POST`, `PATCH`, ...
        method: &'a str,
        /// The path, without the query.
        path: &'a str,
    },
    /// A WebSocket command: its `op` (empty when it had none).
    WebSocket {
        /// The command's `op`.
        op: &'a str,
    },
    /// An OPC UA method call of the `Cell` object.
    OpcUa {
        /// The method's name (`MoveTo`).
        method: &'a str,
    },
}

impl Via<'_> {
    /// The record's method and path: `POST /api/goals`, `WS /api/ws goal`,
    /// `OPCUA opc.tcp Cell.MoveTo`.
    fn method_and_path(self) -> (String, String) {
        match self {
            Via::Rest { method, path } => (method.into(), path.into()),
            Via::WebSocket { op: "" } => ("WS".into(), "/api/ws".into()),
            Via::WebSocket { op } => ("WS".into(), format!("/api/ws {op}")),
            Via::OpcUa { method } => ("OPCUA".into(), format!("opc.tcp Cell.{method}")),
        }
    }
}

/// Records in the journal's audit what `caller` asked by `via` and how it
/// was answered (`status`, the HTTP status the answer stands for;
/// `summary`, what it did or the refusal's code). Never waits: the journal
/// thread commits it.
pub fn record(journal: &Journal, caller: &Caller, via: Via<'_>, status: u16, summary: String) {
    let (method, path) = via.method_and_path();
    journal.audit(AuditRecord {
        id: 0,
        time: now_rfc3339(),
        role: caller.role.name().into(),
        remote: caller.remote.clone(),
        method,
        path,
        status,
        summary,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_operator_may_everything_the_others_only_reads() {
        for needed in [Role::Operator, Role::Viewer, Role::Anonymous] {
            assert!(Role::Operator.may(needed).is_ok());
        }
        assert_eq!(
            Role::Viewer.may(Role::Operator).unwrap_err().code,
            "forbidden_role"
        );
        assert_eq!(
            Role::Anonymous.may(Role::Operator).unwrap_err().code,
            "unauthorized"
        );
        assert!(Role::Anonymous.may(Role::Anonymous).is_ok());
        assert!(Role::Viewer.may(Role::Viewer).is_ok());
        assert!(Role::Anonymous.may(Role::Viewer).is_err());
    }

    #[test]
    fn each_transport_names_its_records() {
        assert_eq!(
            Via::Rest {
                method: "POST",
                path: "/api/goals"
            }
            .method_and_path(),
            ("POST".into(), "/api/goals".into())
        );
        assert_eq!(
            Via::WebSocket { op: "goal" }.method_and_path(),
            ("WS".into(), "/api/ws goal".into())
        );
        assert_eq!(
            Via::WebSocket { op: "" }.method_and_path(),
            ("WS".into(), "/api/ws".into())
        );
        assert_eq!(
            Via::OpcUa { method: "MoveTo" }.method_and_path(),
            ("OPCUA".into(), "opc.tcp Cell.MoveTo".into())
        );
    }
}
