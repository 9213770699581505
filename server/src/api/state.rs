//! `GET /api/state` and `GET /api/timing`.

use axum::extract::State;
use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;

use super::AppState;
use crate::runtime::snapshot::Snapshot;
use crate::sync::Locked;

/// The latest state snapshot.
#[utoipa::path(get, path = "/api/state", tag = "robot",
    responses((status = 200, description = "state snapshot", body = Snapshot)))]
pub async fn state(State(app): State<AppState>) -> Json<Snapshot> {
    Json(app.snapshot())
}

/// Control loop timing figures.
#[derive(Debug, Serialize, ToSchema)]
pub struct Timing {
    /// Deadline misses since start.
    pub deadline_misses: u64,
    /// Wall-clock periods run (as of the last hand-over, about once a second).
    pub wall_ticks: u64,
    /// Control ticks run (simulated periods).
    pub control_ticks: u64,
    /// Telemetry samples dropped because the collector was behind.
    pub telemetry_dropped: u64,
    /// Wake-up lateness (jitter) of the loop, µs.
    pub jitter_us: Percentiles,
    /// The loop's own work per period (plant exchange, estimator,
    /// controller, publishing), µs: a slow tick shows here, a late wake-up in
    /// `jitter_us`.
    pub tick_us: Percentiles,
    /// The UDP link's counters (null on the simulated plant): frames
    /// accepted, bad, stale (late, reordered, repeated), missed (sequence
    /// gaps), periods without a new frame, commands sent, send errors.
    pub link: Option<crate::plant::udp::LinkStats>,
}

/// Percentiles of a histogram.
#[derive(Debug, Serialize, ToSchema)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
}

/// Loop timing: deadline misses, the wake-up jitter's and the loop's own
/// work's percentiles (merged from the loop about once a second).
#[utoipa::path(get, path = "/api/timing", tag = "server",
    responses((status = 200, description = "control loop timing", body = Timing)))]
pub async fn timing(State(app): State<AppState>) -> Json<Timing> {
    let t = app.inner.shared.timing.locked().clone();
    let pct = |h: &hdrhistogram::Histogram<u64>| Percentiles {
        count: h.len(),
        p50: h.value_at_quantile(0.5),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
    };
    Json(Timing {
        deadline_misses: app
            .inner
            .shared
            .deadline_misses
            .load(std::sync::atomic::Ordering::Relaxed),
        wall_ticks: t.wall_ticks,
        control_ticks: t.control_ticks,
        telemetry_dropped: t.telemetry_dropped,
        jitter_us: pct(&t.jitter_us),
        tick_us: pct(&t.tick_us),
        link: t.link,
    })
}
