//! The collector thread and the telemetry ring buffer.
//!
//! The control loop never touches a lock the API may hold: it `try_send`s a
//! [`Snapshot`] every `telemetry_every` control ticks into a bounded channel.
//! This thread owns the receiving end: it puts samples into the [`Ring`]
//! (behind a mutex the API locks briefly), hands each to `on_sample` (the
//! on-line calibration's feed) and forwards them to the Rerun logger.
//!
//! The ring is preallocated: `capacity = span × rate` rows, overwritten oldest
//! first.

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use serde::Serialize;
use utoipa::ToSchema;

use crate::runtime::snapshot::Snapshot;
use crate::sync::Locked;

/// Telemetry samples per simulated second.
pub const TELEMETRY_HZ: f64 = 100.0;
/// How often the collector drains its channels.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(2);
/// Span of the ring buffer, simulated seconds.
pub const TELEMETRY_SPAN_S: f64 = 120.0;

/// A fixed-capacity ring of snapshots.
pub struct Ring {
    buf: Vec<Snapshot>,
    head: usize,
    len: usize,
    /// Samples per simulated second (the control rate over the decimation).
    rate_hz: f64,
}

impl Ring {
    /// An empty ring of `capacity` rows (allocated now, once) sampled at
    /// `rate_hz` (reported as `sample_rate_hz`).
    pub fn with_rate(capacity: usize, rate_hz: f64) -> Self {
        Self {
            buf: Vec::with_capacity(capacity.max(1)),
            head: 0,
            len: 0,
            rate_hz,
        }
    }

    /// Capacity in rows.
    pub fn capacity(&self) -> usize {
        self.buf.capacity()
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No rows yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends, overwriting the oldest row when full.
    pub fn push(&mut self, s: Snapshot) {
        let cap = self.buf.capacity();
        if self.buf.len() < cap {
            self.buf.push(s);
            self.len = self.buf.len();
        } else {
            self.buf[self.head] = s;
            self.head = (self.head + 1) % cap;
        }
    }

    /// Rows oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Snapshot> {
        let (a, b) = self.buf.split_at(self.head);
        b.iter().chain(a.iter())
    }

    /// The rows of the last `seconds` of simulated time, as columns
    /// ([`Columns`]).
    pub fn columns(&self, seconds: f64) -> Columns {
        let newest = self.iter().last().map(|s| s.time).unwrap_or(0.0);
        let from = newest - seconds;
        let rows: Vec<&Snapshot> = self.iter().filter(|s| s.time > from - 1e-9).collect();
        fn col<T>(rows: &[&Snapshot], f: impl Fn(&Snapshot) -> T) -> Vec<T> {
            rows.iter().map(|s| f(s)).collect()
        }
        Columns {
            sample_rate_hz: self.rate_hz,
            time: col(&rows, |s| s.time),
            connection_point: col(&rows, |s| s.connection_point),
            connection_point_velocity: col(&rows, |s| s.connection_point_velocity),
            reflector: col(&rows, |s| s.reflector),
            reflector_true: col(&rows, |s| s.reflector_true),
            connection_point_true: col(&rows, |s| s.connection_point_true),
            reference: col(&rows, |s| s.reference),
            tracking_error: col(&rows, |s| s.tracking_error),
            pendulum: PendulumColumns {
                theta: col(&rows, |s| s.pendulum.theta),
                phi: col(&rows, |s| s.pendulum.phi),
                theta_dot: col(&rows, |s| s.pendulum.theta_dot),
                phi_dot: col(&rows, |s| s.pendulum.phi_dot),
            },
            cable_forces: col(&rows, |s| s.cable_forces),
            cable_lengths: col(&rows, |s| s.cable_lengths),
            saturated: col(&rows, |s| s.saturated),
            deadline_misses: col(&rows, |s| s.deadline_misses),
            estimated_mass: MassColumns {
                end_effector_kg: col(&rows, |s| {
                    s.estimated_mass.as_ref().map(|m| m.end_effector_kg)
                }),
                reflector_kg: col(&rows, |s| s.estimated_mass.as_ref().map(|m| m.reflector_kg)),
            },
            active_goal: col(&rows, |s| s.active_goal),
            degraded: col(&rows, |s| s.sensors.degraded),
            model_residual: ResidualColumns {
                cables_m: col(&rows, |s| s.model_residual.cables_m),
                trackers_m: col(&rows, |s| s.model_residual.trackers_m),
                consistent: col(&rows, |s| s.model_residual.consistent),
            },
        }
    }
}

/// `GET /api/telemetry`: the state's numeric fields over the last seconds,
/// one array per field, every array as long as `time` (vectors as rows of
/// `[x, y, z]`). The one shape the web UI reads.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Columns {
    /// Rows per simulated second.
    pub sample_rate_hz: f64,
    /// Simulated time, s.
    pub time: Vec<f64>,
    /// Estimated connection point, m.
    pub connection_point: Vec<[f64; 3]>,
    /// Its velocity, m/s.
    pub connection_point_velocity: Vec<[f64; 3]>,
    /// Estimated reflector, m.
    pub reflector: Vec<[f64; 3]>,
    /// Ground truth (null on hardware), m.
    pub reflector_true: Vec<Option<[f64; 3]>>,
    /// Ground truth (null on hardware), m.
    pub connection_point_true: Vec<Option<[f64; 3]>>,
    /// The reflector's reference, m.
    pub reference: Vec<[f64; 3]>,
    /// `reference − reflector`, m.
    pub tracking_error: Vec<[f64; 3]>,
    /// Pendulum angles and rates.
    pub pendulum: PendulumColumns,
    /// Commanded cable forces, N.
    pub cable_forces: Vec<[f64; 3]>,
    /// Measured cable lengths, m.
    pub cable_lengths: Vec<[f64; 3]>,
    /// A force at a limit.
    pub saturated: Vec<bool>,
    /// Deadline misses since start.
    pub deadline_misses: Vec<u64>,
    /// The online mass estimate (null while off).
    pub estimated_mass: MassColumns,
    /// The goal being executed.
    pub active_goal: Vec<Option<u64>>,
    /// The estimate ran on fewer than all sensors.
    pub degraded: Vec<bool>,
    /// The model's fidelity (the state's `model_residual`).
    pub model_residual: ResidualColumns,
}

/// The model fidelity's columns.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ResidualColumns {
    /// Encoders against the model's prediction, RMS over the last second, m.
    pub cables_m: Vec<f64>,
    /// Trackers against the model's prediction, m.
    pub trackers_m: Vec<f64>,
    /// Within the sensors' noise (null: not judged).
    pub consistent: Vec<Option<bool>>,
}

/// The pendulum's columns.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct PendulumColumns {
    /// θ, rad.
    pub theta: Vec<f64>,
    /// φ, rad.
    pub phi: Vec<f64>,
    /// θ̇, rad/s.
    pub theta_dot: Vec<f64>,
    /// φ̇, rad/s.
    pub phi_dot: Vec<f64>,
}

/// The mass estimate's columns.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct MassColumns {
    /// End effector (connection point and reflector), kg.
    pub end_effector_kg: Vec<Option<f64>>,
    /// Reflector, kg.
    pub reflector_kg: Vec<Option<f64>>,
}

/// Starts the collector thread. It ends when the sample channel is closed
/// (the control loop has ended).
pub fn spawn_collector(
    samples: Receiver<Snapshot>,
    ring: Arc<Mutex<Ring>>,
    on_sample: Box<dyn Fn(&Snapshot) + Send>,
    rerun: Option<Sender<crate::runtime::rerun_log::RerunMsg>>,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("collector".into())
        .spawn(move || loop {
            // Poll instead of blocking in `recv`: a receiver that never
            // waits never registers with the channel, so the control loop's
            // `try_send` never has a waker lock to take (no priority
            // inversion on the real-time thread).
            loop {
                match samples.try_recv() {
                    Ok(s) => {
                        ring.locked().push(s);
                        on_sample(&s);
                        if let Some(tx) = &rerun {
                            let _ = tx
                                .try_send(crate::runtime::rerun_log::RerunMsg::Sample(Box::new(s)));
                        }
                    }
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return,
                }
            }
            std::thread::sleep(POLL);
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn at(t: f64) -> Snapshot {
        let mut s = Snapshot::initial([0.0, 0.0, 1.0], [0.0, 0.0, 0.7]);
        s.time = t;
        s
    }

    #[test]
    fn columns_state_their_rate_and_carry_the_mass_estimate() {
        let mut r = Ring::with_rate(10, 125.0);
        let mut s = at(0.0);
        r.push(s);
        s.time = 0.008;
        s.estimated_mass = Some(crate::runtime::snapshot::EstimatedMass {
            end_effector_kg: 0.7,
            reflector_kg: 0.2,
        });
        r.push(s);
        let c = serde_json::to_value(r.columns(1.0)).unwrap();
        assert_eq!(c["sample_rate_hz"], 125.0);
        assert_eq!(c["time"].as_array().unwrap().len(), 2);
        assert_eq!(c["estimated_mass"]["end_effector_kg"], json!([null, 0.7]));
        assert_eq!(c["estimated_mass"]["reflector_kg"], json!([null, 0.2]));
    }

    #[test]
    fn ring_overwrites_oldest_and_selects_by_time() {
        let mut r = Ring::with_rate(5, TELEMETRY_HZ);
        for k in 0..8 {
            r.push(at(k as f64));
        }
        assert_eq!(r.len(), 5);
        let times: Vec<f64> = r.iter().map(|s| s.time).collect();
        assert_eq!(times, vec![3.0, 4.0, 5.0, 6.0, 7.0]);
        let c = serde_json::to_value(r.columns(2.0)).unwrap();
        assert_eq!(c["time"], json!([5.0, 6.0, 7.0]));
        assert_eq!(c["reflector"][0], json!([0.0, 0.0, 0.7]));
        assert_eq!(c["pendulum"]["theta"].as_array().unwrap().len(), 3);
        assert_eq!(c["saturated"], json!([false, false, false]));
    }
}
