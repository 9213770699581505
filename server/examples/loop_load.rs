//! Load benchmark for the loop figures of server/README.md (not a test):
//!
//! ```text
//! cargo run --release -p cabletwin --example loop_load -- [SECONDS] [CONNECTIONS] [WS_CLIENTS] [hog] [json]
//! ```
//!
//! In one process, on loopback only:
//! 1. starts the twin (simulated plant, 1 kHz, real-time mode: spinning
//!    waits, memory locked, the control thread pinned and SCHED_FIFO where
//!    permitted) and its API;
//! 2. for SECONDS (default 60) runs WS_CLIENTS (default 50) WebSocket clients at 50 Hz
//!    and an orchestrator (a goal and a gains change every second, a stop
//!    and a recover every minute; with `hog`, also one thread per CPU
//!    spinning at normal priority), and CONNECTIONS (default 8) keep-alive
//!    clients hitting `GET /api/state` as fast as they can, in 16
//!    alternating rounds on the twin and on a bare axum handler that
//!    returns the same JSON (one snapshot serialized per request): both
//!    under the same load of the process and the machine. Reports the
//!    loop's deadline misses, its own work per period (`tick_us`) and its
//!    wake-up jitter (from the loop's own histograms over the window), the
//!    commands' answers and the requests/s of each;
//! 3. then, with the twin still running, SECONDS/2 of the GET load alone
//!    in eight alternating rounds on each, and their requests/s.
//!
//! With `json`, the figures are printed as one JSON object after the text
//! (what docs/results/loop_load.json keeps). Every loop is bounded by time;
//! the program stops by itself.
//!
//! ```text
//! cargo run --release -p cabletwin --example loop_load -- router [REQUESTS=200000]
//! ```
//!
//! What a request costs in the router alone, without network or client:
//! `GET /api/state` sent straight into the server's router
//! (`tower::ServiceExt::oneshot`, the headers a client sends), then into a
//! bare axum router whose one handler returns the same snapshot's JSON, on
//! one thread, in alternating rounds; prints the best round's ns per
//! request of each, body read. The difference is what the server's layers
//! (the edge middleware, body limits, tracing) and its handler add.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::routing::get;
use cabletwin::model::Config;
use cabletwin::runtime::snapshot::Snapshot;
use cabletwin::twin::{Twin, TwinOptions};
use futures_util::StreamExt;

async fn hammer(url: String, conns: usize, secs: f64) -> (u64, f64) {
    let count = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(conns)
        .build()
        .unwrap();
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..conns {
        let (c, n, s, u) = (client.clone(), count.clone(), stop.clone(), url.clone());
        tasks.push(tokio::spawn(async move {
            while !s.load(Ordering::Relaxed) {
                if let Ok(r) = c.get(&u).send().await {
                    if r.bytes().await.is_ok() {
                        n.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }));
    }
    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        let _ = t.await;
    }
    let n = count.load(Ordering::Relaxed);
    (n, n as f64 / t0.elapsed().as_secs_f64())
}

/// The GET load for `secs` in all, in `rounds` alternating rounds on
/// `twin` and on `bare`, each half the time: both see the same load of the
/// rest of the process and the machine. Returns (requests, requests/s) of
/// the twin, then of the bare handler.
async fn alternate(
    twin: &str,
    bare: &str,
    conns: usize,
    secs: f64,
    rounds: u32,
) -> (u64, f64, u64, f64) {
    let round = secs / 2.0 / f64::from(rounds);
    let (mut tn, mut tt, mut bn, mut bt) = (0u64, 0.0, 0u64, 0.0);
    for _ in 0..rounds {
        let t = Instant::now();
        tn += hammer(twin.to_string(), conns, round).await.0;
        tt += t.elapsed().as_secs_f64();
        let t = Instant::now();
        bn += hammer(bare.to_string(), conns, round).await.0;
        bt += t.elapsed().as_secs_f64();
    }
    (tn, tn as f64 / tt, bn, bn as f64 / bt)
}

async fn ws_clients(addr: String, clients: usize, rate: u32, secs: f64) -> u64 {
    let frames = Arc::new(AtomicU64::new(0));
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let (f, a) = (frames.clone(), addr.clone());
        tasks.push(tokio::spawn(async move {
            let url = format!("ws://{a}/api/ws?rate={rate}");
            let Ok((mut ws, _)) = tokio_tungstenite::connect_async(url).await else {
                return;
            };
            let until = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
            while let Ok(Some(Ok(_))) = tokio::time::timeout_at(until, ws.next()).await {
                f.fetch_add(1, Ordering::Relaxed);
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    frames.load(Ordering::Relaxed)
}

/// A goal and a gains change every second, a stop and a recover every
/// minute, for `secs`; returns (requests, answers that were not 2xx).
async fn orchestrator(addr: String, secs: f64) -> (u64, u64) {
    let c = reqwest::Client::new();
    let base = format!("http://{addr}/api");
    let (mut sent, mut refused) = (0u64, 0u64);
    let t0 = Instant::now();
    let mut k = 0u64;
    while t0.elapsed().as_secs_f64() < secs {
        let x = if k.is_multiple_of(2) { 0.02 } else { -0.02 };
        let goal = serde_json::json!({"target": [x, 0.0, 0.7], "duration": 0.4,
            "tolerance": 1e-3, "swing_tolerance": 5e-3});
        let gains = serde_json::json!({"integral": if k.is_multiple_of(2) { 45.0 } else { 50.0 }});
        let mut calls = vec![
            c.post(format!("{base}/goals")).json(&goal),
            c.patch(format!("{base}/gains")).json(&gains),
        ];
        if k % 60 == 59 {
            calls.push(c.post(format!("{base}/stop")));
            calls.push(c.post(format!("{base}/recover")));
        }
        for call in calls {
            sent += 1;
            match call.send().await {
                Ok(r) if r.status().is_success() => {}
                _ => refused += 1,
            }
        }
        k += 1;
        let next = Duration::from_secs(k);
        if let Some(wait) = next.checked_sub(t0.elapsed()) {
            tokio::time::sleep(wait).await;
        }
    }
    (sent, refused)
}

/// One busy thread per CPU at normal priority until `stop`.
fn hog(stop: Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    let n = std::thread::available_parallelism().map_or(2, |n| n.get());
    (0..n)
        .map(|_| {
            let s = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !s.load(Ordering::Relaxed) {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                    std::hint::black_box(x);
                }
            })
        })
        .collect()
}

fn state_request() -> axum::http::Request<axum::body::Body> {
    axum::http::Request::get("/api/state")
        .header("host", "127.0.0.1:8080")
        .header("accept", "*/*")
        .header("user-agent", "loop_load")
        .body(axum::body::Body::empty())
        .unwrap()
}

/// ns per request over `n` requests into `router`, body read.
async fn router_round(router: &axum::Router, n: u32) -> f64 {
    use tower::ServiceExt;
    let t = Instant::now();
    for _ in 0..n {
        let res = router.clone().oneshot(state_request()).await.unwrap();
        assert!(res.status().is_success());
        let body = axum::body::to_bytes(res.into_body(), usize::MAX)
            .await
            .unwrap();
        std::hint::black_box(body);
    }
    t.elapsed().as_secs_f64() * 1e9 / f64::from(n)
}

/// The `router` mode (see the module doc).
fn router_cost(requests: u32) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let twin = Twin::start(options(false)).unwrap();
    let app = twin.app();
    let ours = cabletwin::api::router(app.clone());
    let snap = app.snapshot();
    let bare =
        axum::Router::new().route("/api/state", get(move || async move { axum::Json(snap) }));
    rt.block_on(async {
        let (mut best_ours, mut best_bare) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            best_ours = best_ours.min(router_round(&ours, requests / 5).await);
            best_bare = best_bare.min(router_round(&bare, requests / 5).await);
        }
        println!(
            "GET /api/state in process, best of 5 rounds of {}: the server's router {best_ours:.0} ns, \
             a bare axum handler serialising the same snapshot {best_bare:.0} ns per request (ratio {:.2})",
            requests / 5,
            best_bare / best_ours
        );
    });
    twin.shutdown();
}

/// The twin of the built-in robot on the simulated plant at 1 kHz, its
/// loop in real-time mode if `spin`; no limit on what one source asks
/// (every client here is on 127.0.0.1: the figures are the server's speed,
/// not its abuse limits).
fn options(spin: bool) -> TwinOptions {
    TwinOptions {
        spin,
        access: cabletwin::api::Access {
            max_ws_per_source: cabletwin::api::MAX_WS_CLIENTS,
            rate_limits: cabletwin::ops::limits::RateLimits::OFF,
            ..Default::default()
        },
        ..TwinOptions::simulated(
            Config::default()
                .validated()
                .expect("the built-in robot is valid"),
        )
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("router") {
        let requests = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(200_000);
        router_cost(requests);
        return;
    }
    let secs: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let conns: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let ws_n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    let with_hog = args.iter().any(|a| a == "hog");
    let with_json = args.iter().any(|a| a == "json");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let twin = Twin::start(options(true)).unwrap();
    let app = twin.app();
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(cabletwin::run(listener, app.clone(), async move {
            let _ = rx.await;
        }));
        // Bare axum handler returning the same JSON.
        let bare_listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let bare_addr = bare_listener.local_addr().unwrap().to_string();
        let snap: Snapshot = app.snapshot();
        let bare = axum::Router::new().route("/api/state", get(move || async move { axum::Json(snap) }));
        tokio::spawn(async move { axum::serve(bare_listener, bare).await });
        tokio::time::sleep(Duration::from_millis(500)).await;

        // The window's own figures: the histograms start empty here.
        {
            let mut t = app.services().control.timing.timing.lock().unwrap();
            t.jitter_us.reset();
            t.tick_us.reset();
        }
        let t_before = timing(&app);
        let hog_stop = Arc::new(AtomicBool::new(false));
        let hogs = if with_hog { hog(hog_stop.clone()) } else { Vec::new() };
        let ws = tokio::spawn(ws_clients(addr.clone(), ws_n, 50, secs));
        let orch = tokio::spawn(orchestrator(addr.clone(), secs));
        let twin_url = format!("http://{addr}/api/state");
        let bare_url = format!("http://{bare_addr}/api/state");
        let (n, rps, bn, brps) = alternate(&twin_url, &bare_url, conns, secs, 16).await;
        let frames = ws.await.unwrap();
        let (sent, refused) = orch.await.unwrap();
        // The loop hands its histograms over about once a second.
        tokio::time::sleep(Duration::from_millis(1100)).await;
        let t_after = timing(&app);
        hog_stop.store(true, Ordering::Relaxed);
        for h in hogs {
            let _ = h.join();
        }
        let (qn, qrps, qbn, qbrps) = alternate(&twin_url, &bare_url, conns, secs / 2.0, 8).await;
        let h = &t_after.0;
        let w = &t_after.2;
        println!(
            "window: {secs} s at 1 kHz, {conns} GET connections, {ws_n} WebSocket clients at 50 Hz, \
             a goal and a gains change a second, a stop and recover a minute{}",
            if with_hog { ", a normal-priority busy thread per CPU" } else { "" }
        );
        println!("deadline misses: {}", t_after.1 - t_before.1);
        for (name, h) in [("tick_us (the loop's own work)", w), ("jitter_us (wake-up lateness)", h)] {
            println!(
                "{name}: p50 {} p99 {} p99.9 {} max {} (n = {})",
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.99),
                h.value_at_quantile(0.999),
                h.max(),
                h.len()
            );
        }
        println!("orchestrator: {sent} requests, {refused} not answered 2xx");
        println!("GET /api/state under the load: {n} requests, {rps:.0} req/s");
        println!("WebSocket frames received: {frames} ({:.1} per client per s)", frames as f64 / ws_n.max(1) as f64 / secs);
        println!("bare axum handler, same JSON, under the same load: {bn} requests, {brps:.0} req/s");
        println!("GET /api/state without the WebSocket load: {qn} requests, {qrps:.0} req/s");
        println!("bare axum handler without the WebSocket load: {qbn} requests, {qbrps:.0} req/s");
        println!("ratio to the bare handler under the load: {:.2}; without the WebSocket load: {:.2}", rps / brps, qrps / qbrps);
        if with_json {
            let pct = |h: &hdrhistogram::Histogram<u64>| {
                serde_json::json!({
                    "p50": h.value_at_quantile(0.5),
                    "p99": h.value_at_quantile(0.99),
                    "p999": h.value_at_quantile(0.999),
                    "max": h.max(),
                    "count": h.len(),
                })
            };
            let report = serde_json::json!({
                "seconds": secs,
                "connections": conns,
                "ws_clients": ws_n,
                "hog": with_hog,
                "deadline_misses": t_after.1 - t_before.1,
                "tick_us": pct(w),
                "jitter_us": pct(h),
                "orchestrator_requests": sent,
                "orchestrator_refused": refused,
                "state_requests_per_s": rps,
                "ws_frames_per_client_per_s": frames as f64 / ws_n.max(1) as f64 / secs,
                "bare_requests_per_s": brps,
                "state_requests_per_s_without_ws": qrps,
                "bare_requests_per_s_without_ws": qbrps,
                "ratio": rps / brps,
                "ratio_without_ws": qrps / qbrps,
            });
            println!("{report}");
        }
        let _ = tx.send(());
        let _ = server.await;
    });
    twin.shutdown();
}

fn timing(
    app: &cabletwin::AppState,
) -> (
    hdrhistogram::Histogram<u64>,
    u64,
    hdrhistogram::Histogram<u64>,
) {
    let t = app.services().control.timing.timing.lock().unwrap().clone();
    (
        t.jitter_us,
        app.services()
            .control
            .timing
            .deadline_misses
            .load(Ordering::Relaxed),
        t.tick_us,
    )
}
