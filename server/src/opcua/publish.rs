//! The cell's variables, kept at [`RATE_HZ`] from the state snapshot: a
//! tokio task reads the snapshot cell the API reads
//! ([`Services::snapshot`], never waiting on the control loop) and writes
//! every variable; async-opcua passes each value that changed to the
//! monitored items that watch it.
//!
//! Each value carries the instant it was taken as its source timestamp, on
//! the task's 50 ms grid (the interval's deadline, not the moment the task
//! happened to run): a monitored item sampling at the minimum interval
//! ([`super::MIN_INTERVAL_MS`]) then takes every value, jitter or not.

use std::sync::Arc;
use std::time::Duration;

use opcua::server::node_manager::memory::InMemoryNodeManager;
use opcua::server::SubscriptionCache;
use opcua::types::{DataValue, DateTime, NodeId, Variant};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use super::nodes::{CellNodes, Var};
use super::{node_id, RATE_HZ};

use crate::ops::Services;
use crate::runtime::snapshot::{Mode, Snapshot};

/// How often async-opcua looks at its subscriptions, ms: a fifth of the
/// update period, so a subscription publishing at [`super::MIN_INTERVAL_MS`] is
/// late by at most that.
pub const POLL_MS: u64 = 10;

/// The values of every variable of [`Var::ALL`] in `s`, in that order.
pub fn values(s: &Snapshot) -> [Variant; 10] {
    Var::ALL.map(|v| match v {
        Var::Mode => Variant::from(match s.mode {
            Mode::Holding => "holding",
            Mode::Moving => "moving",
            Mode::Fault => "fault",
        }),
        Var::Time => Variant::Double(s.time),
        Var::Reflector => Variant::from(s.reflector.to_vec()),
        Var::ConnectionPoint => Variant::from(s.connection_point.to_vec()),
        Var::Reference => Variant::from(s.reference.to_vec()),
        Var::CableForces => Variant::from(s.cable_forces.to_vec()),
        Var::Pendulum => Variant::from(vec![
            s.pendulum.theta,
            s.pendulum.phi,
            s.pendulum.theta_dot,
            s.pendulum.phi_dot,
        ]),
        Var::Payload => Variant::from(s.payload.as_ref().map_or("", |p| p.as_str())),
        Var::Degraded => Variant::Boolean(s.sensors.degraded),
        Var::ActiveGoal => Variant::UInt64(s.active_goal.unwrap_or(0)),
    })
}

/// Starts the task that writes the variables of `cell` from `app`'s
/// snapshot until aborted.
pub fn spawn(
    services: Arc<Services>,
    cell: Arc<InMemoryNodeManager<CellNodes>>,
    subscriptions: Arc<SubscriptionCache>,
) -> JoinHandle<()> {
    let ns = cell.inner().namespace();
    let ids: Vec<NodeId> = Var::ALL.iter().map(|v| node_id(ns, v.name())).collect();
    tokio::spawn(async move {
        let period = Duration::from_secs_f64(1.0 / RATE_HZ);
        let mut ticker = tokio::time::interval(period);
        ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let (start, start_ticks) = (Instant::now(), DateTime::now().ticks());
        loop {
            let at = ticker.tick().await;
            // 100 ns ticks since the start, on the interval's grid.
            let taken = DateTime::from(start_ticks + (at - start).as_nanos() as i64 / 100);
            let snapshot = services.snapshot();
            let updates = ids
                .iter()
                .zip(values(&snapshot))
                .map(|(id, v)| (id, None, DataValue::new_at(v, taken)));
            if let Err(e) = cell.set_values(&subscriptions, updates) {
                tracing::warn!("OPC UA: cannot update the cell's variables: {e}");
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_follow_the_snapshot() {
        let mut s = Snapshot::initial([0.0, 0.0, 1.0], [0.0, 0.0, 0.7]);
        let v = values(&s);
        assert_eq!(v[0], Variant::from("holding"));
        assert_eq!(v[2], Variant::from(vec![0.0, 0.0, 0.7]));
        assert_eq!(v[7], Variant::from(""));
        assert_eq!(v[8], Variant::Boolean(false));
        assert_eq!(v[9], Variant::UInt64(0));
        s.mode = Mode::Moving;
        s.active_goal = Some(12);
        s.payload = Some(crate::runtime::snapshot::PayloadName::new("a"));
        s.pendulum.phi_dot = 0.5;
        s.time = 3.25;
        let v = values(&s);
        assert_eq!(v[0], Variant::from("moving"));
        assert_eq!(v[1], Variant::Double(3.25));
        assert_eq!(v[6], Variant::from(vec![0.0, 0.0, 0.0, 0.5]));
        assert_eq!(v[7], Variant::from("a"));
        assert_eq!(v[9], Variant::UInt64(12));
    }

    #[test]
    fn mode_names_are_the_apis() {
        for m in [Mode::Holding, Mode::Moving, Mode::Fault] {
            let mut s = Snapshot::initial([0.0; 3], [0.0; 3]);
            s.mode = m;
            let json = serde_json::to_value(m).unwrap();
            assert_eq!(values(&s)[0], Variant::from(json.as_str().unwrap()));
        }
    }
}
