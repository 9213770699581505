//! The one middleware every request passes ([`edge`]): the request rate of
//! its source ([`crate::ops::limits`], 429), the origin and host checks
//! ([`super::guard`], 403), the audit of every change and refused upgrade
//! ([`super::audit`]), the JSON error body for any 4xx/5xx
//! ([`super::error::normalize`]) and, on the web UI's pages, the
//! [`CONTENT_SECURITY_POLICY`].
//!
//! One middleware, not several: each `from_fn` layer boxes the rest of the
//! stack and its own future on every request. Measured in process
//! (`cargo run --release -p cabletwin --example loop_load -- router`), three
//! cost about 1.8 µs a request, more than the state's handler itself. A
//! plain read that passes the checks costs here the token's comparison,
//! one bucket's update, two header lookups and one status test.

use axum::body::Body;
use axum::extract::{ConnectInfo, State};
use axum::http::{header, HeaderValue, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::audit::Pending;
use super::AppState;
use crate::ops::Caller;

/// The web UI's `Content-Security-Policy`: its own scripts, styles and
/// connections only (the inline `style` attributes of its legends aside),
/// never inside another site's frame (`frame-ancestors 'none'`, as
/// `X-Frame-Options: DENY` says to older browsers).
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; \
     style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; \
     object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// The rate limit, the checks, then the rest of the stack, then the audit
/// and the error body, in that order: a request refused here is audited
/// and answered in JSON like any other refusal.
pub async fn edge(State(app): State<AppState>, req: Request<Body>, next: Next) -> Response {
    let audit = Pending::begin(&app, &req);
    // A router served without the accept loop (in process) has no sources.
    let limited = req
        .extensions()
        .get::<ConnectInfo<std::net::SocketAddr>>()
        .and_then(|c| {
            let caller = Caller {
                role: super::auth::role(&app, super::auth::bearer(req.headers())),
                remote: c.0.to_string(),
            };
            app.services().limits.admit(&caller, 1).err()
        });
    let page = !req.uri().path().starts_with("/api");
    let mut res = match limited {
        Some(e) => e.into_response(),
        None => match app.inner.guard.check(req.method(), req.headers()) {
            Ok(()) => next.run(req).await,
            Err(e) => e.into_response(),
        },
    };
    if let Some(audit) = audit {
        audit.finish(&app, &res);
    }
    if page {
        let h = res.headers_mut();
        h.insert(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        );
        h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
        h.insert(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        );
    }
    super::error::normalize(res).await
}
