//! The record the audit keeps of what a caller asked ([`record`]),
//! whichever transport ([`Via`]) carried it.

use super::access::Caller;
use crate::journal::{now_rfc3339, AuditRecord, Journal};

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
