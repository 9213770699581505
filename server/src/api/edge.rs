//! The one middleware every request passes ([`edge`]): the origin and host
//! checks ([`super::guard`], 403), the audit of every change and refused
//! upgrade ([`super::audit`]) and the JSON error body for any 4xx/5xx
//! ([`super::error::normalize`]).
//!
//! One middleware, not three: each `from_fn` layer boxes the rest of the
//! stack and its own future on every request. Measured in process
//! (`cargo run --release -p cabletwin --example loop_load -- router`), the three
//! cost about 1.8 µs a request, more than the state's handler itself. A
//! plain read that passes the checks costs here two header lookups and one
//! status test.

use axum::body::Body;
use axum::extract::State;
use axum::http::Request;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::audit::Pending;
use super::AppState;

/// The checks, then the rest of the stack, then the audit and the error
/// body, in that order: a request the guard refuses is audited and
/// answered in JSON like any other refusal.
pub async fn edge(State(app): State<AppState>, req: Request<Body>, next: Next) -> Response {
    let audit = Pending::begin(&app, &req);
    let res = match app.inner.guard.check(req.method(), req.headers()) {
        Ok(()) => next.run(req).await,
        Err(e) => e.into_response(),
    };
    if let Some(audit) = audit {
        audit.finish(&app, &res);
    }
    super::error::normalize(res).await
}
