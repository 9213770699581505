//! The estimator's tuning and geometry ([`EstimatorParams`]); the module
//! doc of [`super`] says how the defaults were chosen.

use nalgebra::Vector3;

use super::EstimatorError;
use crate::sensors::default_trackers;

/// Tuning and geometry of the [`super::StateEstimator`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorParams {
    /// Cable detachment points (pulleys) `X_D,i`.
    pub pulleys: [Vector3<f64>; 3],
    /// Laser tracker positions.
    pub trackers: [Vector3<f64>; 4],
    /// Nominal rod length `l` (m): used to check the initial fix (the
    /// running estimate uses the measured `|r2 - r1|`, see
    /// [`super::pendulum_state`]).
    pub rod_length: f64,
    /// How far (m) the initial `|r2 - r1|` may differ from `rod_length`;
    /// default 0.02 m. Catches, among others, the trackers' mirror solution.
    pub rod_length_tolerance: f64,
    /// Gravity g (m/s², along -z) for the pendulum prediction.
    pub gravity: f64,
    /// Cable length noise σ assumed by the filter (m); 0 allowed.
    pub sigma_cable: f64,
    /// Tracker path noise σ assumed by the filter (m); 0 allowed.
    pub sigma_tracker: f64,
    /// Lower bound on both σ's (m), so an `ideal` setting keeps the filters
    /// well posed; default 1e-9 (the filters then follow the measurement to
    /// ~1 nm).
    pub sigma_floor: f64,
    /// White-acceleration spectral density `q1` (m²/s³) of the connection
    /// point about the acceleration hint; default 1e-3 (see the module doc).
    pub accel_psd_connection: f64,
    /// White-acceleration spectral density `q2` (m²/s³) of the reflector
    /// about its predicted acceleration; default 1e-5 (see the module doc).
    pub accel_psd_reflector: f64,
    /// σ (m/s) of the initial velocity, which the first fix sets to 0;
    /// default 0.05 m/s.
    pub initial_velocity_sigma: f64,
    /// Predict the reflector with the pendulum model
    /// ([`super::pendulum_reflector_acceleration`]); if false it gets the same
    /// acceleration hint as the connection point.
    pub pendulum_prediction: bool,
    /// Re-reference a tracker whose beam returns (interferometers, which
    /// count from wherever they re-acquire the reflector); default false.
    pub rereference_trackers: bool,
    /// The encoders' zeros (m): subtracted from each cable's reading, which
    /// counts `|X_D,i − r1| + offset_i`; default 0.
    #[serde(default)]
    pub cable_offsets: [f64; 3],
}

impl EstimatorParams {
    /// Default tuning for the given robot and sensor noise σ's (m): the
    /// filters assume the sensors' σ's, the other fields get the defaults
    /// documented on each field.
    pub fn new(
        pulleys: [Vector3<f64>; 3],
        trackers: [Vector3<f64>; 4],
        rod_length: f64,
        gravity: f64,
        sigma_cable: f64,
        sigma_tracker: f64,
    ) -> Self {
        Self {
            pulleys,
            trackers,
            rod_length,
            rod_length_tolerance: 0.02,
            gravity,
            sigma_cable,
            sigma_tracker,
            sigma_floor: 1e-9,
            accel_psd_connection: 1e-3,
            accel_psd_reflector: 1e-5,
            initial_velocity_sigma: 0.05,
            pendulum_prediction: true,
            rereference_trackers: false,
            cable_offsets: [0.0; 3],
        }
    }

    /// Checks every field; the first bad one is named in the error.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad =
            |name, value: f64, why| Err(EstimatorError::InvalidParameter { name, value, why });
        for p in self.pulleys.iter().chain(&self.trackers) {
            for &v in p.iter() {
                if !v.is_finite() {
                    return bad("pulleys/trackers", v, "positions must be finite");
                }
            }
        }
        let positive = [
            ("rod_length", self.rod_length),
            ("rod_length_tolerance", self.rod_length_tolerance),
            ("gravity", self.gravity),
            ("sigma_floor", self.sigma_floor),
            ("accel_psd_connection", self.accel_psd_connection),
            ("accel_psd_reflector", self.accel_psd_reflector),
            ("initial_velocity_sigma", self.initial_velocity_sigma),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be finite and > 0");
            }
        }
        for &o in &self.cable_offsets {
            if !o.is_finite() {
                return bad("cable_offsets", o, "must be finite");
            }
        }
        for (name, v) in [
            ("sigma_cable", self.sigma_cable),
            ("sigma_tracker", self.sigma_tracker),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "must be finite and >= 0");
            }
        }
        Ok(())
    }
}

impl Default for EstimatorParams {
    /// The built-in robot of docs/experiments.md (pulleys at z = 2 m on a 1.2 m
    /// circle at 90°, 210°, 330°; trackers at (±1.5, ±1.5, 0); l = 0.3 m;
    /// g = 9.81) with the `sensors` noise (σ_cable = 10 µm, σ_tracker = 5 µm).
    fn default() -> Self {
        let pulleys = [90.0f64, 210.0, 330.0].map(|az| {
            let a = az.to_radians();
            Vector3::new(1.2 * a.cos(), 1.2 * a.sin(), 2.0)
        });
        Self::new(pulleys, default_trackers(), 0.3, 9.81, 10e-6, 5e-6)
    }
}
