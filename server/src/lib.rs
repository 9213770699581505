//! # cabletwin (server)
//!
//! The `cabletwin` binary's library: a digital twin and control server for a
//! 3-cable robot carrying a pendulum with a laser-tracked reflector. The
//! controller of `cabletwin-core` runs on a dedicated OS thread at the control
//! rate against a [`plant::Plant`] (the in-process simulation or hardware over
//! UDP); an axum server exposes the REST/WebSocket API of `docs/api.md` and
//! the web UI; a Rerun logger streams the scene on the simulated time line.
//!
//! ## Layout
//!
//! | module | what it holds |
//! | --- | --- |
//! | [`twin`] | [`twin::Twin`]: starts and stops the control thread, the collector and the Rerun thread; hands out the [`AppState`] |
//! | [`control_loop`] | the real-time loop: deadline-based ticks, read → update → write, commands in, snapshots out, never blocks; its goal side (stages, settle, gripper) in `control_loop/goals.rs` |
//! | [`realtime`] | real-time mode: memory locked, the control thread pinned and under SCHED_FIFO |
//! | [`ticker`] | absolute-deadline waits (sleep, then spin), deadline misses, the jitter histogram |
//! | [`plant`] | the `Plant` trait (ros2_control style lifecycle) and the in-process simulated plant |
//! | [`udp_plant`] | the hardware adapter: the UDP protocol with its watchdog |
//! | [`protocol`] | the versioned binary UDP frames (spec in its module doc) |
//! | [`emulate`] | `cabletwin emulate`: the simulated plant behind the UDP protocol |
//! | [`snapshot`] | the state snapshot the loop publishes (the JSON of `GET /api/state`) |
//! | [`latest`] | the single-writer cell the loop publishes it into without ever waiting |
//! | [`goals`] | the goal book: lifecycle queued → active → (canceling) → succeeded/canceled/aborted, placements, the cell's payloads |
//! | [`telemetry`] | the collector thread and the telemetry ring buffer |
//! | [`rerun_log`] | the Rerun logger thread: 3D scene and time series on `sim_time` |
//! | [`api`] | the HTTP/WebSocket API, one file per resource, errors, auth, OpenAPI |
//! | [`control`] | the controller glue: the one place that talks to `cabletwin-core`'s controller and planner |
//! | [`experiments`] | `cabletwin experiment NAME`: the dispatch point |
//!
//! [`run`] serves an [`AppState`] on a listener until a shutdown future
//! resolves; `main` and the end-to-end tests share it.

pub mod api;
pub mod control;
pub mod control_loop;
pub mod emulate;
pub mod experiments;
pub mod goals;
pub mod latest;
pub mod plant;
pub mod protocol;
pub mod realtime;
pub mod rerun_log;
pub mod snapshot;
pub mod telemetry;
pub mod ticker;
pub mod twin;
pub mod udp_plant;

use std::future::Future;
use std::time::Duration;

pub use api::AppState;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use tokio::net::TcpListener;

/// Time a client has to send a request's headers, and the longest a
/// keep-alive connection may sit idle: hyper closes the connection after it,
/// so a client that sends a byte a second holds nothing for long. Bodies
/// have [`api::json::BODY_TIMEOUT`].
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);

/// Serves the API and the web UI of `app` on `listener` (HTTP/1.1, with
/// WebSocket upgrades) until `shutdown` resolves, then closes WebSocket
/// streams and finishes open requests.
///
/// The accept loop is hyper's own rather than `axum::serve`, which has no
/// header read timeout.
pub async fn run(
    listener: TcpListener,
    app: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let router = api::router(app.clone());
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut http = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new()).http1_only();
    http.http1()
        .timer(TokioTimer::new())
        .header_read_timeout(HEADER_TIMEOUT);
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) => {
                    // Out of file descriptors and the like: pass, then go on.
                    tracing::warn!("accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        let service = hyper_util::service::TowerToHyperService::new(router.clone());
        let conn = graceful.watch(
            http.serve_connection_with_upgrades(TokioIo::new(stream), service)
                .into_owned(),
        );
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::trace!("connection: {e}");
            }
        });
    }
    // WebSocket tasks watch this and close their streams.
    let _ = app.closing.send(true);
    graceful.shutdown().await;
    Ok(())
}
