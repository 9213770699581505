//! The record the audit keeps of what a caller asked ([`record`]),
//! whichever transport ([`Via`]) carried it, and the refusals it counts
//! rather than records one by one ([`Refusals`]).
//!
//! **Bounded whatever arrives.** A record's path and summary are cut to
//! [`RECORD_CHARS`]. A refusal that a stranger can cause at will (any
//! refusal of a caller who is not the operator, and every refusal made
//! before an operation looked at the request: the rate and connection
//! limits, the host and origin checks, a path or method the API does not
//! have, the body limit) is not recorded per request: it is counted by source address, role, method, status and code, and each
//! count becomes one record (`count` set, the first path cut to
//! [`REFUSED_PATH_CHARS`]) per window of [`REFUSAL_WINDOW`], at most
//! [`MAX_REFUSAL_KEYS`] counts a window (beyond, one count per role,
//! status and code for every further source). The journal keeps these
//! records in their own budget ([`crate::journal::Retention`]), so a flood
//! of refusals never pushes the operator's records out.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::access::{Caller, Role};
use super::limits::source_of;
use crate::journal::{now_rfc3339, AuditRecord, Journal};
use crate::sync::Locked;

/// Characters of a record's path and summary at most (the rest cut, `…`).
pub const RECORD_CHARS: usize = 256;

/// Characters of a counted refusal's path at most.
pub const REFUSED_PATH_CHARS: usize = 64;

/// The window a count of refusals covers: one record per source, reason
/// and window.
pub const REFUSAL_WINDOW: Duration = Duration::from_secs(10);

/// Counts of one window at most.
pub const MAX_REFUSAL_KEYS: usize = 1024;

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
    /// A connection refused before anything of it was read.
    Connection,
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
            Via::Connection => ("TCP".into(), "(connection)".into()),
        }
    }
}

/// `text` cut to `max` characters (the cut marked `…`).
pub fn cut(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text.to_string(),
        Some((at, _)) => format!("{}…", &text[..at]),
    }
}

/// Whether an operation's refusal is counted rather than recorded one by
/// one: that of a caller who is not the operator. (A transport counts the
/// refusals it makes before an operation looks at the request itself:
/// [`Refusals::count`].)
pub fn counted(role: Role, status: u16) -> bool {
    status >= 400 && role != Role::Operator
}

/// Records in the journal's audit what `caller` asked by `via` of an
/// operation and how it was answered (`status`, the HTTP status the answer
/// stands for; `summary`, what it did or the refusal's code), or counts it
/// ([`counted`], [`Refusals`]). Never waits: the journal thread commits it.
pub fn record(
    journal: &Journal,
    refusals: &Refusals,
    caller: &Caller,
    via: Via<'_>,
    status: u16,
    summary: String,
) {
    if counted(caller.role, status) {
        refusals.count(journal, caller, via, status, &summary);
        return;
    }
    let (method, path) = via.method_and_path();
    journal.audit(AuditRecord {
        id: 0,
        time: now_rfc3339(),
        role: caller.role.name().into(),
        remote: cut(&caller.remote, RECORD_CHARS),
        method: cut(&method, RECORD_CHARS),
        path: cut(&path, RECORD_CHARS),
        status,
        summary: cut(&summary, RECORD_CHARS),
        count: None,
    });
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    source: String,
    role: Role,
    method: String,
    status: u16,
    reason: String,
}

#[derive(Debug)]
struct Count {
    n: u64,
    first: String,
    path: String,
}

#[derive(Debug, Default)]
struct Window {
    started: Option<Instant>,
    counts: HashMap<Key, Count>,
    /// Refusals counted since the start, all windows.
    total: u64,
}

/// The refusals of the current window, counted ([`Refusals::count`]) and
/// written as one record per count when the window is over (at the first
/// refusal after it, at [`Refusals::flush`]: a read of the audit, the
/// server's stop).
#[derive(Debug, Default)]
pub struct Refusals {
    window: Mutex<Window>,
}

impl Refusals {
    /// Counts one refusal (the window's records written first if it is
    /// over).
    pub fn count(
        &self,
        journal: &Journal,
        caller: &Caller,
        via: Via<'_>,
        status: u16,
        reason: &str,
    ) {
        self.count_at(journal, caller, via, status, reason, Instant::now());
    }

    fn count_at(
        &self,
        journal: &Journal,
        caller: &Caller,
        via: Via<'_>,
        status: u16,
        reason: &str,
        now: Instant,
    ) {
        let mut w = self.window.locked();
        if w.started
            .is_some_and(|t| now.saturating_duration_since(t) >= REFUSAL_WINDOW)
        {
            write(journal, &mut w);
        }
        w.started.get_or_insert(now);
        w.total += 1;
        let (method, path) = via.method_and_path();
        let mut key = Key {
            source: cut(source_of(&caller.remote), 64),
            role: caller.role,
            method: cut(&method, 16),
            status,
            reason: cut(reason, 64),
        };
        if !w.counts.contains_key(&key) && w.counts.len() >= MAX_REFUSAL_KEYS {
            key.source = "(other sources)".into();
            key.method = "*".into();
        }
        w.counts
            .entry(key)
            .or_insert_with(|| Count {
                n: 0,
                first: now_rfc3339(),
                path: cut(&path, REFUSED_PATH_CHARS),
            })
            .n += 1;
    }

    /// Writes the counts of the window so far and starts a new one.
    pub fn flush(&self, journal: &Journal) {
        write(journal, &mut self.window.locked());
    }

    /// Refusals counted since the server started.
    pub fn total(&self) -> u64 {
        self.window.locked().total
    }
}

fn write(journal: &Journal, w: &mut Window) {
    let secs = w
        .started
        .take()
        .map_or(0.0, |t| t.elapsed().as_secs_f64().max(0.0));
    for (k, c) in w.counts.drain() {
        journal.audit(AuditRecord {
            id: 0,
            time: c.first,
            role: k.role.name().into(),
            remote: k.source,
            method: k.method,
            path: c.path,
            status: k.status,
            summary: format!("{}: {} refused within {:.0} s", k.reason, c.n, secs.ceil()),
            count: Some(c.n),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::journal::store;

    fn rows(j: &Journal) -> Vec<AuditRecord> {
        j.durable_blocking().unwrap();
        j.read_blocking(|c| store::audit(c, 0, 100_000))
            .unwrap()
            .unwrap()
    }

    #[test]
    fn refusals_are_counted_per_source_and_reason_with_the_path_cut_short() {
        let (j, _) = Journal::in_memory().unwrap();
        let r = Refusals::default();
        let long = format!("/api/{}", "x".repeat(60_000));
        let t0 = Instant::now();
        for k in 0..1000u32 {
            let who = Caller {
                role: Role::Anonymous,
                remote: format!("10.0.0.{}:{}", k % 2, 40_000 + k),
            };
            let via = Via::Rest {
                method: "POST",
                path: &long,
            };
            let code = if k % 10 == 0 {
                "too_many_requests"
            } else {
                "unauthorized"
            };
            let status = if k % 10 == 0 { 429 } else { 401 };
            r.count_at(&j, &who, via, status, code, t0);
        }
        assert!(rows(&j).is_empty(), "nothing written within the window");
        r.flush(&j);
        let got = rows(&j);
        // Two sources; the 429s (every tenth) all come from the first.
        assert_eq!(got.len(), 3, "{got:?}");
        assert_eq!(got.iter().map(|a| a.count.unwrap()).sum::<u64>(), 1000);
        for a in &got {
            assert!(a.remote == "10.0.0.0" || a.remote == "10.0.0.1", "{a:?}");
            assert_eq!(
                a.path.chars().count(),
                REFUSED_PATH_CHARS + 1,
                "cut, marked …"
            );
            assert!(a.path.ends_with('…'));
            let n = a.count.unwrap();
            assert!(
                a.summary.starts_with(&format!(
                    "{}: {n} refused within",
                    if a.status == 429 {
                        "too_many_requests"
                    } else {
                        "unauthorized"
                    }
                )),
                "{a:?}"
            );
        }
        assert_eq!(r.total(), 1000);
        j.close();
    }

    #[test]
    fn a_window_over_is_written_at_the_next_refusal_and_counts_are_bounded() {
        let (j, _) = Journal::in_memory().unwrap();
        let r = Refusals::default();
        let t0 = Instant::now();
        let via = Via::WebSocket { op: "" };
        for k in 0..(MAX_REFUSAL_KEYS + 500) {
            let who = Caller {
                role: Role::Viewer,
                remote: format!("10.{}.{}.1:1", k / 256, k % 256),
            };
            r.count_at(&j, &who, via, 403, "forbidden_role", t0);
        }
        // The next window's first refusal writes the last window's counts.
        let late = Caller {
            role: Role::Anonymous,
            remote: "192.0.2.9:1".into(),
        };
        r.count_at(&j, &late, via, 401, "unauthorized", t0 + REFUSAL_WINDOW);
        let got = rows(&j);
        assert_eq!(
            got.len(),
            MAX_REFUSAL_KEYS + 1,
            "the cap, and one for the rest"
        );
        let rest = got.iter().find(|a| a.remote == "(other sources)").unwrap();
        assert_eq!(rest.count, Some(500));
        r.flush(&j);
        assert_eq!(rows(&j).last().unwrap().remote, "192.0.2.9");
        j.close();
    }

    #[test]
    fn a_record_of_one_request_is_cut_and_the_operators_kept_whole() {
        assert_eq!(cut("abc", 3), "abc");
        assert_eq!(cut("abcd", 3), "abc…");
        assert_eq!(cut("ééé", 2), "éé…");
        assert!(counted(Role::Anonymous, 401));
        assert!(counted(Role::Viewer, 403));
        assert!(
            !counted(Role::Operator, 404),
            "an operation's refusal of the operator"
        );
        assert!(!counted(Role::Anonymous, 200));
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
