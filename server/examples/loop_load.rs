//! Load benchmark for the README figures of issue 4 (not a test):
//!
//! ```text
//! cargo run --release -p cabletwin --example loop_load -- [SECONDS] [CONNECTIONS] [WS_CLIENTS]
//! ```
//!
//! In one process, on loopback only:
//! 1. starts the twin (simulated plant, 1 kHz, spinning waits) and its API;
//! 2. for SECONDS (default 60) runs WS_CLIENTS (default 50) WebSocket clients at 50 Hz and
//!    CONNECTIONS (default 8) keep-alive clients hitting `GET /api/state` as
//!    fast as they can; reports the loop's deadline misses and jitter
//!    (p50/p99/max, from the loop's own histogram over that window) and the
//!    requests/s;
//! 3. then, with the twin still running, the same GET load for SECONDS/4
//!    against a bare axum handler that returns the same JSON (one snapshot
//!    serialized per request), and its requests/s; then SECONDS/4 of the
//!    GET load alone against the twin again.
//!
//! Every loop is bounded by time; the program stops by itself.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::routing::get;
use cabletwin::control::Config;
use cabletwin::rerun_log::RerunSinks;
use cabletwin::snapshot::Snapshot;
use cabletwin::twin::{PlantChoice, Twin, TwinOptions};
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

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let secs: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let conns: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let ws_n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let twin = Twin::start(TwinOptions {
        config: Config::default(),
        plant: PlantChoice::Sim,
        speed: 1.0,
        token: None,
        access: Default::default(),
        rerun: RerunSinks::default(),
        spin: true,
        rt_strict: false,
        web_dir: None,
    })
    .unwrap();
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

        let t_before = timing(&app);
        let ws = tokio::spawn(ws_clients(addr.clone(), ws_n, 50, secs));
        let (n, rps) = hammer(format!("http://{addr}/api/state"), conns, secs).await;
        let frames = ws.await.unwrap();
        let t_after = timing(&app);
        let (bn, brps) = hammer(format!("http://{bare_addr}/api/state"), conns, secs / 4.0).await;
        let (qn, qrps) = hammer(format!("http://{addr}/api/state"), conns, secs / 4.0).await;
        let h = &t_after.0;
        println!("window: {secs} s at 1 kHz, {conns} GET connections, {ws_n} WebSocket clients at 50 Hz");
        println!("deadline misses: {}", t_after.1 - t_before.1);
        println!(
            "loop jitter (wake-up lateness, µs, whole run incl. warm-up): p50 {} p99 {} p99.9 {} max {} (n = {})",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.len()
        );
        println!("GET /api/state: {n} requests, {rps:.0} req/s");
        println!("WebSocket frames received: {frames} ({:.1} per client per s)", frames as f64 / ws_n.max(1) as f64 / secs);
        println!("bare axum handler, same JSON: {bn} requests, {brps:.0} req/s");
        println!("GET /api/state without the WebSocket load: {qn} requests, {qrps:.0} req/s");
        println!("ratio under load / bare: {:.2}; without WebSocket load / bare: {:.2}", rps / brps, qrps / brps);
        let _ = tx.send(());
        let _ = server.await;
    });
    twin.shutdown();
}

fn timing(app: &cabletwin::AppState) -> (hdrhistogram::Histogram<u64>, u64) {
    let t = app.inner.shared.timing.lock().unwrap().clone();
    (
        t.jitter_us,
        app.inner.shared.deadline_misses.load(Ordering::Relaxed),
    )
}
