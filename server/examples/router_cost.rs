//! What a request costs in the router alone, without the network or a
//! client (not a test):
//!
//! ```text
//! cargo run --release -p cabletwin --example router_cost -- [REQUESTS=200000]
//! ```
//!
//! Starts the twin (simulated plant, 1 kHz) and sends `GET /api/state`
//! straight into the server's router (`tower::ServiceExt::oneshot`, the
//! headers a browser's fetch sends), then into a bare axum router whose one
//! handler returns the same snapshot's JSON, on one thread, alternating
//! rounds; prints the best round's ns per request of each, body read. The
//! difference is what the server's layers (origin and host guard, body
//! limits, audit, error normalisation, tracing, the nested routes) and its
//! handler add per request; `loop_load` measures the same over TCP.

use std::time::Instant;

use axum::body::Body;
use axum::http::Request;
use axum::routing::get;
use axum::Router;
use cabletwin::pilot::Config;
use cabletwin::runtime::rerun_log::RerunSinks;
use cabletwin::twin::{PlantChoice, Twin, TwinOptions};
use tower::ServiceExt;

fn request() -> Request<Body> {
    Request::get("/api/state")
        .header("host", "127.0.0.1:8080")
        .header("accept", "*/*")
        .header("user-agent", "router_cost")
        .body(Body::empty())
        .unwrap()
}

/// ns per request over `n` requests into `router`, body read.
async fn round(router: &Router, n: u32) -> f64 {
    let t = Instant::now();
    for _ in 0..n {
        let res = router.clone().oneshot(request()).await.unwrap();
        assert!(res.status().is_success());
        let body = axum::body::to_bytes(res.into_body(), usize::MAX)
            .await
            .unwrap();
        std::hint::black_box(body);
    }
    t.elapsed().as_secs_f64() * 1e9 / f64::from(n)
}

fn main() {
    let n: u32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200_000);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let twin = Twin::start(TwinOptions {
        config: Config::default()
            .validated()
            .expect("the built-in robot is valid"),
        plant: PlantChoice::Sim,
        speed: 1.0,
        token: None,
        viewer_token: None,
        journal: cabletwin::twin::JournalAt::Memory,
        access: Default::default(),
        rerun: RerunSinks::default(),
        spin: false,
        rt_strict: false,
        web_dir: None,
    })
    .unwrap();
    let app = twin.app();
    let ours = cabletwin::api::router(app.clone());
    let snap = app.snapshot();
    let bare = Router::new().route("/api/state", get(move || async move { axum::Json(snap) }));
    rt.block_on(async {
        let (mut best_ours, mut best_bare) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            best_ours = best_ours.min(round(&ours, n / 5).await);
            best_bare = best_bare.min(round(&bare, n / 5).await);
        }
        println!(
            "GET /api/state in process, best of 5 rounds of {}: the server's router {best_ours:.0} ns, \
             a bare axum handler serialising the same snapshot {best_bare:.0} ns per request (ratio {:.2})",
            n / 5,
            best_bare / best_ours
        );
    });
    twin.shutdown();
}
