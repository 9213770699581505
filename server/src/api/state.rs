//! `GET /api/state` and `GET /api/timing`.

use std::sync::Mutex;

use axum::extract::ws::Utf8Bytes;
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;

use super::{ApiError, AppState};
use crate::runtime::latest::Latest;
use crate::runtime::snapshot::Snapshot;
use crate::sync::Locked;

/// The latest state snapshot.
#[utoipa::path(get, path = "/api/state", tag = "robot",
    responses((status = 200, description = "state snapshot", body = Snapshot)))]
pub async fn state(State(app): State<AppState>) -> Result<Response, ApiError> {
    let text = app.snapshot_json()?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        axum::body::Bytes::from(text),
    )
        .into_response())
}

/// The newest snapshot's JSON, serialised once per snapshot the loop
/// publishes for every reader: `GET /api/state` and each WebSocket stream.
/// The loop publishes 1,000 a second; clients poll and stream tens of
/// thousands, and serialising is most of what answering one costs. A
/// reader whose snapshot is already here clones the text (a reference
/// count); one that finds it stale reads the snapshot and serialises it,
/// outside the lock, and keeps it unless a newer one came first. So the
/// text a thread gets is never older than one it got before, and never
/// older than the snapshot published when it asked.
pub struct SnapshotJson {
    /// The newest text serialised, and its snapshot's number
    /// ([`Latest::get_numbered`]).
    newest: Mutex<Option<(u64, Utf8Bytes)>>,
}

impl SnapshotJson {
    /// Holds nothing yet: the first read serialises.
    pub fn new() -> Self {
        Self {
            newest: Mutex::new(None),
        }
    }

    /// The JSON of the newest snapshot in `latest`. An error is serde's
    /// (a snapshot has no field it could refuse: non-finite numbers are
    /// written as null).
    pub fn get(&self, latest: &Latest<Snapshot>) -> Result<Utf8Bytes, serde_json::Error> {
        let published = latest.version();
        if let Some((n, text)) = &*self.newest.locked() {
            if *n >= published {
                return Ok(text.clone());
            }
        }
        let (snapshot, n) = latest.get_numbered();
        let text = Utf8Bytes::from(serde_json::to_string(&snapshot)?);
        let mut newest = self.newest.locked();
        if newest.as_ref().is_none_or(|(m, _)| *m < n) {
            *newest = Some((n, text.clone()));
        }
        Ok(text)
    }
}

impl Default for SnapshotJson {
    fn default() -> Self {
        Self::new()
    }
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
    /// The CPU time the host (a hypervisor) took from this machine since
    /// the server started, read from `/proc/stat` at this request: on a
    /// virtual machine, deadline misses while it took the control CPU are
    /// the host's, not a slow tick's (`tick_us`). 0 on bare metal; null
    /// where `/proc/stat` is not readable (not Linux).
    pub host_steal: Option<crate::runtime::steal::HostSteal>,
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
/// work's percentiles (merged from the loop about once a second), and the
/// CPU time the host took (read here, never on the control thread).
#[utoipa::path(get, path = "/api/timing", tag = "server",
    responses((status = 200, description = "control loop timing", body = Timing)))]
pub async fn timing(State(app): State<AppState>) -> Json<Timing> {
    let t = app.services().control.timing.timing.locked().clone();
    let pct = |h: &hdrhistogram::Histogram<u64>| Percentiles {
        count: h.len(),
        p50: h.value_at_quantile(0.5),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
    };
    Json(Timing {
        deadline_misses: app
            .services()
            .control
            .timing
            .deadline_misses
            .load(std::sync::atomic::Ordering::Relaxed),
        wall_ticks: t.wall_ticks,
        control_ticks: t.control_ticks,
        telemetry_dropped: t.telemetry_dropped,
        jitter_us: pct(&t.jitter_us),
        tick_us: pct(&t.tick_us),
        link: t.link,
        host_steal: app.services().control.timing.steal.since_start(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(time: f64) -> Snapshot {
        Snapshot {
            time,
            ..Snapshot::initial([0.0, 0.0, 0.7], [0.0, 0.0, 0.4])
        }
    }

    #[test]
    fn the_text_is_the_newest_snapshot_serialised_once() {
        let latest = Latest::new(at(0.0));
        let json = SnapshotJson::new();
        let first = json.get(&latest).unwrap();
        assert_eq!(first.as_str(), serde_json::to_string(&at(0.0)).unwrap());
        // No new snapshot: the same text, shared, not serialised again.
        let again = json.get(&latest).unwrap();
        assert_eq!(again.as_str().as_ptr(), first.as_str().as_ptr());
        // Each published snapshot is read at once.
        for k in 1..5 {
            let t = f64::from(k) * 1e-3;
            latest.publish(at(t));
            let text = json.get(&latest).unwrap();
            assert_eq!(text.as_str(), serde_json::to_string(&at(t)).unwrap());
            assert_ne!(text.as_str().as_ptr(), first.as_str().as_ptr());
        }
    }

    #[test]
    fn readers_under_a_publishing_writer_never_go_back() {
        let latest = std::sync::Arc::new(Latest::new(at(0.0)));
        let json = std::sync::Arc::new(SnapshotJson::new());
        let (w, done) = (
            latest.clone(),
            std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
        );
        let stop = done.clone();
        let writer = std::thread::spawn(move || {
            for k in 1..=5_000u32 {
                w.publish(at(f64::from(k)));
            }
            stop.store(true, std::sync::atomic::Ordering::Release);
        });
        let readers: Vec<_> = (0..3)
            .map(|_| {
                let (l, j, d) = (latest.clone(), json.clone(), done.clone());
                std::thread::spawn(move || {
                    let mut last = -1.0;
                    while !d.load(std::sync::atomic::Ordering::Acquire) {
                        let text = j.get(&l).unwrap();
                        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                        let t = v["time"].as_f64().unwrap();
                        assert!(t >= last, "went back from {last} to {t}");
                        assert_eq!(text.as_str(), serde_json::to_string(&at(t)).unwrap());
                        last = t;
                    }
                })
            })
            .collect();
        writer.join().unwrap();
        for r in readers {
            r.join().unwrap();
        }
        // Once the writer is done, every reader gets its last snapshot.
        let v: serde_json::Value = serde_json::from_str(&json.get(&latest).unwrap()).unwrap();
        assert_eq!(v["time"].as_f64(), Some(5000.0));
    }
}
