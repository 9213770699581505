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
//! Grouped by what runs where:
//!
//! | module | what it holds |
//! | --- | --- |
//! | [`twin`] | [`twin::Twin`]: starts and stops the threads below; hands out the [`AppState`] |
//! | [`runtime`] | the threads beside the async workers and what crosses between them: the control loop ([`runtime::control_loop`], with [`ticker`] and [`runtime::realtime`]), the snapshot it publishes ([`runtime::snapshot`] through [`runtime::latest`]), the collector ([`runtime::telemetry`]) and the Rerun logger ([`runtime::rerun_log`]) |
//! | [`plant`] | the `Plant` trait (ros2_control style lifecycle) and its adapters: the in-process simulation, hardware over UDP ([`plant::udp`], frames in [`plant::protocol`]), and `cabletwin emulate` ([`plant::emulate`]) |
//! | [`model`] | the server's door into `cabletwin-core`: its config, gains, controller, planner (one entry, `GoalSpec::plan`) and the design calls |
//! | [`pilot`] | the loop's controller block ([`pilot::Pilot`]) |
//! | [`goals`] | the goals thread ([`goals::keeper`]), the one owner of the lifecycle queued → active → (canceling) → succeeded/canceled/aborted: the queue, each goal handed to the loop whole (all its stages, on core's stage engine), re-planning, and the goal book ([`goals::book`]: records, placements, the cell's payloads) |
//! | [`journal`] | the journal (SQLite, its own writer thread): goals, idempotency keys, faults, gains, calibrations and the audit, across restarts |
//! | [`api`] | the HTTP/WebSocket API on the async workers, one file per resource, errors, auth, OpenAPI |
//! | `opcua` | the OPC UA server beside the API (`serve --opcua ADDR`, feature `opcua`, on by default): the `Cell` object, its variables from the snapshot, its methods through the API's functions |
//! | [`reports`] | `cabletwin experiment NAME`: the tables, JSON and plots over core's experiments (docs/experiments.md) |
//! | [`calibration`] | calibrations on the server (the request, the view, the book the goals thread writes) and `cabletwin calibrate` ([`calibration::cli`]: the config's model calibrated, the calibrated config written; docs/calibration.md) |
//!
//! [`run`] serves an [`AppState`] on a listener until a shutdown future
//! resolves; `main` and the end-to-end tests share it.

pub mod api;
pub mod calibration;
pub mod goals;
pub mod journal;
pub mod model;
#[cfg(feature = "opcua")]
pub mod opcua;
pub mod ops;
pub mod pilot;
pub mod plant;
pub mod reports;
pub mod runtime;
pub mod sync;
pub mod ticker;
pub mod twin;

#[cfg(all(test, feature = "opcua"))]
mod transports_agree;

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
        let (stream, remote) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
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
        // The client's address, for the audit.
        let service =
            hyper_util::service::TowerToHyperService::new(tower::ServiceExt::map_request(
                router.clone(),
                move |mut req: axum::http::Request<_>| {
                    req.extensions_mut()
                        .insert(axum::extract::ConnectInfo(remote));
                    req
                },
            ));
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
