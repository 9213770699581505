//! How much one source may ask: a token bucket per source address and
//! class of caller ([`Limiter`]), charged by every transport for every
//! request it reads (REST: each request, whatever it asks; the WebSocket:
//! each message), before the request is looked at. Over the limit the
//! answer is 429 `too_many_requests`, naming the limit, with the seconds
//! until the request would pass ([`ApiError::retry_after`]).
//!
//! The operator (the token's holder, or everyone where the server has no
//! token) has buckets of its own ([`RateLimits::operator_per_s`], none by
//! default): strangers flooding from the operator's own address (behind
//! one NAT) use up theirs, never the operator's.
//!
//! Memory is bounded: at most [`MAX_SOURCES`] buckets; a new source beyond
//! them first evicts the buckets that are full again (sources gone quiet),
//! and else shares one overflow bucket with every other such source.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Instant;

use axum::http::StatusCode;

use super::access::{Caller, Role};
use super::error::ApiError;
use crate::sync::Locked;

/// Sources with a bucket of their own at most.
pub const MAX_SOURCES: usize = 4096;

/// A token bucket: `take` succeeds while tokens are left; they refill at
/// `rate` per second up to `burst`.
#[derive(Debug, Clone)]
pub struct Bucket {
    tokens: f64,
    burst: f64,
    rate: f64,
    last: Instant,
}

impl Bucket {
    /// A full bucket.
    pub fn new(burst: f64, rate: f64, now: Instant) -> Self {
        Self {
            tokens: burst,
            burst,
            rate,
            last: now,
        }
    }

    /// Takes one token, if there is one.
    pub fn take(&mut self, now: Instant) -> bool {
        self.take_n(1.0, now)
    }

    /// Takes `n` tokens, if there are as many; none otherwise.
    pub fn take_n(&mut self, n: f64, now: Instant) -> bool {
        self.refill(now);
        if self.tokens >= n {
            self.tokens -= n;
            true
        } else {
            false
        }
    }

    /// Seconds until `n` tokens are there (0 when they are).
    pub fn wait_for(&self, n: f64) -> f64 {
        if self.tokens >= n || self.rate <= 0.0 {
            0.0
        } else {
            (n - self.tokens) / self.rate
        }
    }

    fn refill(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
    }

    /// Whether it is full at `now` (its source has been quiet).
    fn full(&mut self, now: Instant) -> bool {
        self.refill(now);
        self.tokens >= self.burst
    }
}

/// The request rates one source may use (`serve --rate-limit`,
/// `--operator-rate-limit`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimits {
    /// Requests a second, on average, of a source that is not the
    /// operator (anonymous, the viewer's token); 0: no limit.
    pub per_s: f64,
    /// The same for the operator; 0: no limit. Each burst is twice its
    /// rate.
    pub operator_per_s: f64,
}

impl RateLimits {
    /// No limit at all (a benchmark of the server's own speed).
    pub const OFF: RateLimits = RateLimits {
        per_s: 0.0,
        operator_per_s: 0.0,
    };
}

/// Default [`RateLimits::per_s`]: the web UI of a viewer asks a few a
/// second.
pub const REQUESTS_PER_S: f64 = 50.0;

/// Default [`RateLimits::operator_per_s`]: none (the token's holder may
/// drive the cell anyway; an orchestrator may poll hard).
pub const OPERATOR_REQUESTS_PER_S: f64 = 0.0;

impl Default for RateLimits {
    fn default() -> Self {
        Self {
            per_s: REQUESTS_PER_S,
            operator_per_s: OPERATOR_REQUESTS_PER_S,
        }
    }
}

/// The per-source buckets ([`Limiter::admit`]).
#[derive(Debug)]
pub struct Limiter {
    limits: RateLimits,
    buckets: Mutex<Buckets>,
}

#[derive(Debug)]
struct Buckets {
    /// By source (the address without its port) and whether the operator.
    by_source: HashMap<(String, bool), Bucket>,
    /// Shared by the sources beyond [`MAX_SOURCES`], one per class.
    overflow: [Option<Bucket>; 2],
}

/// The address of `remote` without its port: `127.0.0.1:5000` →
/// `127.0.0.1`, `[::1]:5000` → `::1`; anything else as it is.
pub fn source_of(remote: &str) -> &str {
    if let Some(rest) = remote.strip_prefix('[') {
        if let Some(end) = rest.find(']') {
            return &rest[..end];
        }
    }
    match remote.rsplit_once(':') {
        Some((ip, port)) if !ip.contains(':') && port.chars().all(|c| c.is_ascii_digit()) => ip,
        _ => remote,
    }
}

impl Limiter {
    /// Buckets for `limits`, none yet.
    pub fn new(limits: RateLimits) -> Self {
        Self {
            limits,
            buckets: Mutex::new(Buckets {
                by_source: HashMap::new(),
                overflow: [None, None],
            }),
        }
    }

    /// The limits it keeps.
    pub fn limits(&self) -> RateLimits {
        self.limits
    }

    /// Charges `cost` requests to the caller's source; the 429 if its
    /// bucket does not hold as many (nothing taken then).
    pub fn admit(&self, caller: &Caller, cost: u32) -> Result<(), ApiError> {
        self.admit_at(caller, cost, Instant::now())
    }

    /// [`Limiter::admit`] at `now`.
    pub fn admit_at(&self, caller: &Caller, cost: u32, now: Instant) -> Result<(), ApiError> {
        let operator = caller.role == Role::Operator;
        let rate = if operator {
            self.limits.operator_per_s
        } else {
            self.limits.per_s
        };
        if rate <= 0.0 {
            return Ok(());
        }
        let n = f64::from(cost.max(1));
        let source = source_of(&caller.remote);
        let mut b = self.buckets.locked();
        let b = &mut *b;
        let fresh = || Bucket::new(2.0 * rate, rate, now);
        let key = (source.to_string(), operator);
        if !b.by_source.contains_key(&key) && b.by_source.len() >= MAX_SOURCES {
            b.by_source.retain(|_, bucket| !bucket.full(now));
        }
        let bucket = if b.by_source.len() < MAX_SOURCES || b.by_source.contains_key(&key) {
            b.by_source.entry(key).or_insert_with(fresh)
        } else {
            b.overflow[usize::from(operator)].get_or_insert_with(fresh)
        };
        if bucket.take_n(n, now) {
            return Ok(());
        }
        let wait = bucket.wait_for(n);
        Err(too_many_requests(
            if operator {
                "the operator's"
            } else {
                "a client's"
            },
            rate,
            wait,
        ))
    }

    /// Sources with a bucket of their own now.
    pub fn sources(&self) -> usize {
        self.buckets.locked().by_source.len()
    }
}

/// 429 `too_many_requests`: over `rate` requests a second from one
/// source (`whose` limit), the request would pass in `wait` seconds.
pub fn too_many_requests(whose: &str, rate: f64, wait: f64) -> ApiError {
    let retry = wait.ceil().max(1.0) as u32;
    ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too_many_requests",
        format!(
            "over {whose} limit of {rate} requests a second from one address (bursts of {}); \
             this one was not carried out: retry in {retry} s",
            2.0 * rate
        ),
    )
    .retry_after(retry)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn caller(role: Role, remote: &str) -> Caller {
        Caller {
            role,
            remote: remote.into(),
        }
    }

    #[test]
    fn bucket_allows_a_burst_then_the_rate() {
        let t0 = Instant::now();
        let mut b = Bucket::new(3.0, 10.0, t0);
        assert!((0..3).all(|_| b.take(t0)));
        assert!(!b.take(t0));
        assert!((b.wait_for(1.0) - 0.1).abs() < 1e-9);
        // 0.1 s later one more token, not two.
        let t1 = t0 + Duration::from_millis(100);
        assert!(b.take(t1));
        assert!(!b.take(t1));
        // A long pause refills to the burst, no further.
        let t2 = t1 + Duration::from_secs(60);
        assert_eq!((0..10).filter(|_| b.take(t2)).count(), 3);
    }

    #[test]
    fn sources_are_addresses_without_ports() {
        assert_eq!(source_of("127.0.0.1:5000"), "127.0.0.1");
        assert_eq!(source_of("[::1]:5000"), "::1");
        assert_eq!(source_of("unknown"), "unknown");
        assert_eq!(source_of("::1"), "::1");
    }

    #[test]
    fn a_source_over_its_limit_is_refused_naming_it_and_others_are_not() {
        let l = Limiter::new(RateLimits {
            per_s: 10.0,
            operator_per_s: 100.0,
        });
        let t0 = Instant::now();
        let stranger = caller(Role::Anonymous, "10.0.0.9:4000");
        // Another port of the same host is the same source.
        let again = caller(Role::Anonymous, "10.0.0.9:4001");
        for _ in 0..10 {
            l.admit_at(&stranger, 1, t0).unwrap();
            l.admit_at(&again, 1, t0).unwrap();
        }
        let e = l.admit_at(&stranger, 1, t0).unwrap_err();
        assert_eq!((e.status.as_u16(), e.code), (429, "too_many_requests"));
        assert!(e.message.contains("10 requests a second"), "{}", e.message);
        assert_eq!(e.retry_after, Some(1));
        // The operator at the same address, and another host, pass.
        l.admit_at(&caller(Role::Operator, "10.0.0.9:4002"), 1, t0)
            .unwrap();
        l.admit_at(&caller(Role::Viewer, "10.0.0.8:1"), 1, t0)
            .unwrap();
        // A refused request takes nothing: a cost of 5 waits for 5 tokens.
        let t1 = t0 + Duration::from_millis(300);
        let e = l.admit_at(&stranger, 5, t1).unwrap_err();
        assert_eq!(e.retry_after, Some(1));
        l.admit_at(&stranger, 3, t1).unwrap();
    }

    #[test]
    fn buckets_are_bounded_and_quiet_sources_evicted() {
        let l = Limiter::new(RateLimits {
            per_s: 1.0,
            operator_per_s: 1.0,
        });
        let t0 = Instant::now();
        for k in 0..MAX_SOURCES + 10 {
            let c = caller(Role::Anonymous, &format!("10.{}.{}.1:1", k / 256, k % 256));
            l.admit_at(&c, 1, t0).unwrap_or_else(|e| {
                // Beyond the cap the overflow bucket (burst 2) runs dry.
                assert!(k >= MAX_SOURCES + 2, "{k}: {e:?}");
            });
        }
        assert_eq!(l.sources(), MAX_SOURCES);
        // Ten seconds later every bucket is full again: a new source
        // evicts them and gets its own.
        let t1 = t0 + Duration::from_secs(10);
        l.admit_at(&caller(Role::Anonymous, "192.0.2.1:1"), 1, t1)
            .unwrap();
        assert_eq!(l.sources(), 1);
    }

    #[test]
    fn limits_off_admit_everything() {
        let l = Limiter::new(RateLimits::OFF);
        let t0 = Instant::now();
        let c = caller(Role::Anonymous, "10.0.0.1:1");
        assert!((0..10_000).all(|_| l.admit_at(&c, 1, t0).is_ok()));
        assert_eq!(l.sources(), 0);
    }
}
