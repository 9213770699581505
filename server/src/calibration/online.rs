//! The on-line calibration on the server: core's running estimate of the
//! geometry ([`cabletwin_core::calibration::online`]) fed by the telemetry
//! of ordinary goals, read by `GET /api/calibration/online` and applied by
//! `POST /api/calibration/online/apply`.
//!
//! One writer per event: the collector thread feeds it every telemetry
//! sample (100 a second) under its mutex, which the handlers lock briefly
//! to read it or to start it again about a new model. Never the control
//! thread.

use std::sync::Mutex;

use cabletwin_core::calibration::online::{OnlineEstimate, OnlineGeometry, Sample};
use nalgebra::Vector3;

use crate::model::Config;
use crate::runtime::snapshot::{Mode, Snapshot};
use crate::sync::Locked;

/// The running estimate (module doc).
pub struct OnlineCalibration {
    estimate: Mutex<OnlineGeometry>,
}

impl OnlineCalibration {
    /// An estimate about the model `cfg`, no data yet.
    pub fn new(cfg: &Config) -> Self {
        Self {
            estimate: Mutex::new(OnlineGeometry::new(cfg)),
        }
    }

    /// One telemetry sample: counted at rest, with every sensor, out of
    /// fault, and while the model fidelity monitor judges (not in the
    /// quiet after a grip or a release).
    pub fn observe(&self, s: &Snapshot) {
        let v = Vector3::from(s.connection_point_velocity).norm();
        let p = &s.pendulum;
        let sample = Sample {
            time: s.time,
            connection_point: Vector3::from(s.connection_point),
            reflector: Vector3::from(s.reflector),
            // The state has no reflector velocity: at rest the pendulum's
            // rates bound it with the connection point's.
            rests: Sample::rests(v, v, [p.theta_dot, p.phi_dot]),
            full: s.mode != Mode::Fault
                && !s.sensors.degraded
                && s.model_residual.consistent.is_some(),
        };
        self.estimate.locked().observe(&sample);
    }

    /// The estimate now.
    pub fn estimate(&self) -> OnlineEstimate {
        self.estimate.locked().estimate()
    }

    /// The model `cfg` with the estimate's pulleys and zeros, if it is a
    /// proposal.
    pub fn proposed(&self, cfg: &Config) -> Option<Config> {
        self.estimate.locked().proposed(cfg)
    }

    /// Starts again about the model `cfg` (a calibration applied) at `now`.
    pub fn rebase(&self, cfg: &Config, now: f64) {
        self.estimate.locked().rebase(cfg, now);
    }
}
