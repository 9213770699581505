//! The collector thread and the telemetry ring buffer.
//!
//! The control loop never touches a lock the API may hold: it `try_send`s a
//! [`Snapshot`] every `telemetry_every` control ticks and each goal status
//! change into bounded channels. This thread owns the receiving ends: it puts
//! samples into the [`Ring`] (behind a mutex the API locks briefly), applies
//! goal events to the [`GoalBook`], and forwards samples to the Rerun logger.
//!
//! The ring is preallocated: `capacity = span × rate` rows, overwritten oldest
//! first.

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use serde_json::{json, Map, Value};

use crate::goals::{GoalBook, GoalEvent};
use crate::snapshot::Snapshot;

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

    /// The rows of the last `seconds` of simulated time, as columns: one array
    /// per numeric field of the state (vectors as arrays of `[x, y, z]`, the
    /// pendulum as four arrays), plus `sample_rate_hz`.
    pub fn columns(&self, seconds: f64) -> Value {
        let newest = self.iter().last().map(|s| s.time).unwrap_or(0.0);
        let from = newest - seconds;
        let rows: Vec<&Snapshot> = self.iter().filter(|s| s.time > from - 1e-9).collect();
        let vec3 = |f: &dyn Fn(&Snapshot) -> [f64; 3]| -> Value {
            Value::Array(rows.iter().map(|s| json!(f(s))).collect())
        };
        let opt3 = |f: &dyn Fn(&Snapshot) -> Option<[f64; 3]>| -> Value {
            Value::Array(rows.iter().map(|s| json!(f(s))).collect())
        };
        let num = |f: &dyn Fn(&Snapshot) -> f64| -> Value {
            Value::Array(rows.iter().map(|s| json!(f(s))).collect())
        };
        let mut m = Map::new();
        m.insert("sample_rate_hz".into(), json!(self.rate_hz));
        m.insert("time".into(), num(&|s| s.time));
        m.insert("connection_point".into(), vec3(&|s| s.connection_point));
        m.insert(
            "connection_point_velocity".into(),
            vec3(&|s| s.connection_point_velocity),
        );
        m.insert("reflector".into(), vec3(&|s| s.reflector));
        m.insert("reflector_true".into(), opt3(&|s| s.reflector_true));
        m.insert(
            "connection_point_true".into(),
            opt3(&|s| s.connection_point_true),
        );
        m.insert("reference".into(), vec3(&|s| s.reference));
        m.insert("tracking_error".into(), vec3(&|s| s.tracking_error));
        m.insert(
            "pendulum".into(),
            json!({
                "theta": num(&|s| s.pendulum.theta),
                "phi": num(&|s| s.pendulum.phi),
                "theta_dot": num(&|s| s.pendulum.theta_dot),
                "phi_dot": num(&|s| s.pendulum.phi_dot),
            }),
        );
        m.insert("cable_forces".into(), vec3(&|s| s.cable_forces));
        m.insert("cable_lengths".into(), vec3(&|s| s.cable_lengths));
        m.insert(
            "saturated".into(),
            Value::Array(rows.iter().map(|s| json!(s.saturated)).collect()),
        );
        m.insert(
            "deadline_misses".into(),
            Value::Array(rows.iter().map(|s| json!(s.deadline_misses)).collect()),
        );
        let mass = |f: &dyn Fn(&crate::snapshot::EstimatedMass) -> f64| -> Value {
            Value::Array(
                rows.iter()
                    .map(|s| json!(s.estimated_mass.as_ref().map(f)))
                    .collect(),
            )
        };
        m.insert(
            "estimated_mass".into(),
            json!({
                "end_effector_kg": mass(&|e| e.end_effector_kg),
                "reflector_kg": mass(&|e| e.reflector_kg),
            }),
        );
        m.insert(
            "active_goal".into(),
            Value::Array(rows.iter().map(|s| json!(s.active_goal)).collect()),
        );
        Value::Object(m)
    }
}

/// Starts the collector thread. It ends when both input channels are closed
/// (the control loop has ended).
pub fn spawn_collector(
    samples: Receiver<Snapshot>,
    goal_events: Receiver<GoalEvent>,
    ring: Arc<Mutex<Ring>>,
    book: Arc<Mutex<GoalBook>>,
    book_changed: Arc<tokio::sync::Notify>,
    rerun: Option<Sender<crate::rerun_log::RerunMsg>>,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("collector".into())
        .spawn(move || {
            // Poll instead of blocking in `recv`: a receiver that never
            // waits never registers with the channel, so the control loop's
            // `try_send` never has a waker lock to take (no priority
            // inversion on the real-time thread).
            let payloads = |b: &GoalBook| crate::rerun_log::RerunMsg::Payloads(b.payload_marks());
            if let (Some(tx), Ok(b)) = (&rerun, book.lock()) {
                let _ = tx.try_send(payloads(&b));
            }
            loop {
                let mut open = false;
                loop {
                    match goal_events.try_recv() {
                        Ok(e) => {
                            if let Ok(mut b) = book.lock() {
                                b.apply(&e);
                                if let (Some(tx), Some(_)) = (&rerun, e.action) {
                                    let _ = tx.try_send(payloads(&b));
                                }
                            }
                            // Long polls (`GET /api/goals/{id}?wait=S`) look again.
                            book_changed.notify_waiters();
                        }
                        Err(TryRecvError::Empty) => {
                            open = true;
                            break;
                        }
                        Err(TryRecvError::Disconnected) => break,
                    }
                }
                loop {
                    match samples.try_recv() {
                        Ok(s) => {
                            if let Ok(mut r) = ring.lock() {
                                r.push(s);
                            }
                            if let Some(tx) = &rerun {
                                let _ =
                                    tx.try_send(crate::rerun_log::RerunMsg::Sample(Box::new(s)));
                            }
                        }
                        Err(TryRecvError::Empty) => {
                            open = true;
                            break;
                        }
                        Err(TryRecvError::Disconnected) => break,
                    }
                }
                if !open {
                    break;
                }
                std::thread::sleep(POLL);
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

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
        s.estimated_mass = Some(crate::snapshot::EstimatedMass {
            end_effector_kg: 0.7,
            reflector_kg: 0.2,
        });
        r.push(s);
        let c = r.columns(1.0);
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
        let c = r.columns(2.0);
        assert_eq!(c["time"], json!([5.0, 6.0, 7.0]));
        assert_eq!(c["reflector"][0], json!([0.0, 0.0, 0.7]));
        assert_eq!(c["pendulum"]["theta"].as_array().unwrap().len(), 3);
        assert_eq!(c["saturated"], json!([false, false, false]));
    }
}
