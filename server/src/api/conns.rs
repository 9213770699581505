//! Open connections per source address: the HTTP connections the accept
//! loop serves ([`crate::run`]) and the WebSockets ([`super::ws`]), each
//! counted against a cap per source and a cap in all ([`Conns`]). A
//! connection beyond either is answered 429 `too_many_connections`, with
//! `Retry-After`, and closed; nothing of it is read.
//!
//! What a connection that sends nothing holds is bounded in time as well:
//! hyper closes one whose headers have not come within
//! [`crate::HEADER_TIMEOUT`], so a source that opens connections and
//! leaves them half-open holds at most its cap of them for that long.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};

use axum::http::StatusCode;

use super::error::ApiError;
use crate::sync::Locked;

/// Default HTTP connections open at once from one address.
pub const MAX_CONNECTIONS_PER_SOURCE: usize = 128;

/// Default HTTP connections open at once in all.
pub const MAX_CONNECTIONS: usize = 1024;

/// Default WebSockets open at once from one address.
pub const MAX_WS_PER_SOURCE: usize = 16;

/// What a connection beyond the caps is told to wait, seconds.
pub const RETRY_AFTER_S: u32 = 1;

/// The connections open now, by source, against the caps.
#[derive(Debug)]
pub struct Conns {
    what: &'static str,
    per_source: usize,
    total: usize,
    open: Mutex<Open>,
}

#[derive(Debug, Default)]
struct Open {
    by_source: HashMap<IpAddr, usize>,
    total: usize,
}

/// One open connection: counted until dropped.
#[derive(Debug)]
pub struct Held {
    conns: Arc<Conns>,
    source: IpAddr,
}

impl Drop for Held {
    fn drop(&mut self) {
        let mut o = self.conns.open.locked();
        o.total = o.total.saturating_sub(1);
        if let Some(n) = o.by_source.get_mut(&self.source) {
            *n -= 1;
            if *n == 0 {
                o.by_source.remove(&self.source);
            }
        }
    }
}

impl Conns {
    /// Caps of `per_source` from one address and `total` in all, for
    /// connections called `what` in refusals (`HTTP connections`).
    pub fn new(what: &'static str, per_source: usize, total: usize) -> Arc<Self> {
        Arc::new(Self {
            what,
            per_source,
            total,
            open: Mutex::new(Open::default()),
        })
    }

    /// Counts a connection from `source`, or the refusal naming the cap it
    /// is over (nothing counted then).
    pub fn open(self: &Arc<Self>, source: IpAddr) -> Result<Held, ApiError> {
        let mut o = self.open.locked();
        let from_source = o.by_source.get(&source).copied().unwrap_or(0);
        if from_source >= self.per_source {
            return Err(self.refusal(format!(
                "{} {} from one address are open, the most it may have",
                self.per_source, self.what
            )));
        }
        if o.total >= self.total {
            return Err(self.refusal(format!(
                "{} {} are open, the most the server takes",
                self.total, self.what
            )));
        }
        o.total += 1;
        *o.by_source.entry(source).or_insert(0) += 1;
        Ok(Held {
            conns: self.clone(),
            source,
        })
    }

    fn refusal(&self, why: String) -> ApiError {
        ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "too_many_connections",
            format!("{why}; close one, or retry in {RETRY_AFTER_S} s"),
        )
        .retry_after(RETRY_AFTER_S)
    }

    /// Connections open now: from `source`, and in all.
    pub fn count(&self, source: IpAddr) -> (usize, usize) {
        let o = self.open.locked();
        (o.by_source.get(&source).copied().unwrap_or(0), o.total)
    }
}

/// The whole answer of a connection refused before anything of it is read
/// (`Connection: close`), for the accept loop to write.
pub fn refusal_bytes(e: &ApiError) -> Vec<u8> {
    let body = serde_json::to_string(&e.body()).unwrap_or_default();
    let mut head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n",
        e.status.as_u16(),
        e.status.canonical_reason().unwrap_or(""),
        body.len()
    );
    if let Some(s) = e.retry_after {
        head.push_str(&format!("Retry-After: {s}\r\n"));
    }
    head.push_str("\r\n");
    head.push_str(&body);
    head.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_per_source_and_in_all_and_a_closed_connection_frees_its_place() {
        let c = Conns::new("HTTP connections", 2, 3);
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let a1 = c.open(a).unwrap();
        let _a2 = c.open(a).unwrap();
        let e = c.open(a).unwrap_err();
        assert_eq!((e.status.as_u16(), e.code), (429, "too_many_connections"));
        assert!(
            e.message.contains("2 HTTP connections from one address"),
            "{}",
            e.message
        );
        assert_eq!(e.retry_after, Some(RETRY_AFTER_S));
        let _b1 = c.open(b).unwrap();
        let e = c.open(b).unwrap_err();
        assert!(
            e.message.contains("3 HTTP connections are open"),
            "{}",
            e.message
        );
        assert_eq!(c.count(a), (2, 3));
        drop(a1);
        assert_eq!(c.count(a), (1, 2));
        let _b2 = c.open(b).unwrap();
        assert_eq!(c.count(b), (2, 3));
    }

    #[test]
    fn the_refusal_is_a_whole_http_answer() {
        let c = Conns::new("WebSockets", 0, 1);
        let e = c.open("::1".parse().unwrap()).unwrap_err();
        let text = String::from_utf8(refusal_bytes(&e)).unwrap();
        assert!(
            text.starts_with("HTTP/1.1 429 Too Many Requests\r\n"),
            "{text}"
        );
        assert!(text.contains("\r\nRetry-After: 1\r\n"), "{text}");
        let (head, body) = text.split_once("\r\n\r\n").unwrap();
        assert!(head.contains(&format!("Content-Length: {}", body.len())));
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["error"], "too_many_connections");
    }
}
