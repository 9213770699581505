//! The robot, disturbance and controller configuration.
//!
//! One type, [`Config`], is the TOML file of `cabletwin --config` and the JSON of
//! `GET /api/config`, with the same field names. Every field left out takes the
//! built-in default of `docs/experiments.md`, so a file that sets only `l = 0.5` is
//! valid. Loading refuses unknown fields and wrong types (serde), and
//! [`Config::validate`] refuses physically impossible robots with a
//! [`ConfigError`] that names the field; [`ValidConfig`] is a config that
//! passed it, what a simulated plant is built from.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::payload::PayloadSpec;

pub mod gains;
mod kind;

use gains::Gains;
pub use kind::{ControllerKind, UnknownController};

/// A [`Config`] that passed [`Config::validate`] (every field, the start
/// pose, the payloads, a `[plant]` table's robot): what a simulated plant
/// is built from ([`crate::sim::SimPlant::new`]), so nothing downstream
/// meets an impossible robot. Made only by [`Config::validated`]; read
/// through `Deref`, changed by taking the config out ([`ValidConfig::into_inner`])
/// and validating it again.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(transparent)]
pub struct ValidConfig(Config);

impl ValidConfig {
    /// `cfg`, which the caller has validated ([`Config::validated`] is the
    /// one caller).
    pub(crate) fn vouched(cfg: Config) -> Self {
        Self(cfg)
    }

    /// The config, to change it.
    pub fn into_inner(self) -> Config {
        self.0
    }
}

impl std::ops::Deref for ValidConfig {
    type Target = Config;

    fn deref(&self) -> &Config {
        &self.0
    }
}

/// The largest encoder zero error a config may give, m.
pub const MAX_CABLE_OFFSET_M: f64 = 0.1;

/// The physical bounds of the fields that command the cell, checked for the
/// config file ([`Config::check_fields`]) and for every gains change
/// ([`Config::check_gains`]: the API, the WebSocket, OPC UA and the UI all
/// change gains through it), so no input can ask the drives for what they
/// cannot do or the loop for what it cannot run.
pub mod bounds {
    /// Control rates the loop can run, Hz.
    pub const CONTROL_RATE_HZ: (f64, f64) = (100.0, 10_000.0);
    /// The longest sensor silence the watchdog may wait before the fault, s
    /// (`watchdog_periods` control periods): longer and a cell at full speed
    /// runs blind for a metre.
    pub const WATCHDOG_S: f64 = 0.5;
    /// The largest planner speed, m/s.
    pub const V_MAX: f64 = 5.0;
    /// The largest planner acceleration, m/s² (about 5 g).
    pub const A_MAX: f64 = 50.0;
    /// The largest planner jerk, m/s³.
    pub const J_MAX: f64 = 10_000.0;
    /// The bound rider's time constants, in drive lags (`[limits.ride]`):
    /// faster than 2 lags and the drive cannot follow its switch.
    pub const RIDE_LAGS: (f64, f64) = (2.0, 100.0);
    /// The bound rider's insets, shares of the force range.
    pub const RIDE_INSET: (f64, f64) = (0.0, 0.2);
    /// A dither completes a period in at least this many control periods.
    pub const DITHER_SAMPLES: f64 = 4.0;
}

/// The disturbance profile of `docs/experiments.md`: which of the configured
/// measurement, drive and friction effects the simulated plant applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Disturbance {
    /// No noise, no friction, no lag.
    Ideal,
    /// Sensor noise, first-order force lag and one period of measurement delay.
    Sensors,
    /// `sensors` plus winch stick-slip friction.
    #[default]
    Realistic,
}

impl Disturbance {
    /// The profile's name as written in the config.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ideal => "ideal",
            Self::Sensors => "sensors",
            Self::Realistic => "realistic",
        }
    }
}

/// Measurement and drive effects of the `sensors` profile (also part of `realistic`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Standard deviation of each laser tracker's path length, m.
    pub tracker_sigma_m: f64,
    /// Standard deviation of each cable length (winch encoder), m.
    pub cable_sigma_m: f64,
    /// Time constant of the first-order lag between commanded and actual cable force, s.
    pub force_lag_s: f64,
    /// Measurement delay in control periods.
    pub delay_periods: u32,
    /// The laser trackers measure with interferometers, which lose their
    /// count when the beam is interrupted: a tracker whose beam returns is
    /// re-referenced by the estimator. False (the default): absolute
    /// distance meters, whose readings are good as soon as the beam is back.
    pub tracker_interferometer: bool,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            tracker_sigma_m: 5e-6,
            cable_sigma_m: 10e-6,
            force_lag_s: 0.005,
            delay_periods: 1,
            tracker_interferometer: false,
        }
    }
}

/// Winch stick-slip friction of the `realistic` profile, acting on each cable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Friction {
    /// Static (breakaway) friction force, N.
    pub static_n: f64,
    /// Coulomb (sliding) friction force, N.
    pub coulomb_n: f64,
    /// Viscous friction on cable speed, N·s/m.
    pub viscous_ns_per_m: f64,
    /// Pre-sliding stiffness of a stuck winch, N/m; 0 picks the stiffest
    /// value the plant integrator resolves (see [`crate::winch`]).
    pub stiffness_n_per_m: f64,
}

impl Default for Friction {
    fn default() -> Self {
        Self {
            static_n: 0.03,
            coulomb_n: 0.02,
            viscous_ns_per_m: 0.05,
            stiffness_n_per_m: 0.0,
        }
    }
}

/// Kinematic limits the trajectory planner keeps to when a goal has no
/// duration (the file's `[limits]`, each positive and finite there; the
/// trajectory's own checks, [`crate::trajectory::min_duration`] and the
/// path checks, also take `+inf` as no limit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// How a leg without a `duration` is timed when its goal does not say
    /// ([`Timing`]; a goal's `profile` overrides it).
    pub profile: Timing,
    /// Largest reference speed, m/s.
    pub v_max: f64,
    /// Largest reference acceleration, m/s².
    pub a_max: f64,
    /// Largest reference jerk, m/s³: it sets how fast the acceleration of a
    /// move may build up (the ramps of [`crate::trajectory::cruise_duration`]).
    pub j_max: f64,
    /// How the bound rider of a [`Timing::MinTime`] leg makes its switches
    /// and how far it keeps off the force bounds (`[limits.ride]`).
    pub ride: RideSettings,
}

/// The bound rider's settings ([`crate::planning::min_time`], `[limits.ride]`):
/// the time constant of the snap's approach after each switch and of the
/// last arc's fade, in drive lags (`sensors.force_lag_s`), and the insets
/// of the force bounds (less the margin) it rides first, shares of the
/// force range. Faster switches and smaller insets give shorter legs;
/// the built-in [`RideSettings::SMOOTH`] leaves the controller room on a
/// plant with the winches' friction, [`RideSettings::FAST`] is the
/// shorter legs' (docs/results.md, "Minimum-time legs").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RideSettings {
    /// The snap's approach to each arc's end: its time constant in drive lags.
    pub switch_lags: f64,
    /// The last arc's snap goes to zero over this many drive lags.
    pub end_lags: f64,
    /// The first inset of the lower bound, a share of the force range.
    pub inset_lower: f64,
    /// The first inset of the upper bound, a share of the force range.
    pub inset_upper: f64,
    /// Whether the solve goes on where its first leg does not pass and
    /// where its three starts fail (the rod's continuation:
    /// `planning/ride.rs`): more legs ridden, planning a little longer.
    pub continued: bool,
}

impl RideSettings {
    /// The built-in settings: switches over 16 drive lags, the end over 32,
    /// the bounds drawn in by 2 % of the force range, the solve not
    /// continued.
    pub const SMOOTH: RideSettings = RideSettings {
        switch_lags: 16.0,
        end_lags: 32.0,
        inset_lower: 0.02,
        inset_upper: 0.02,
        continued: false,
    };

    /// The shorter legs' settings: switches over 4 drive lags, the end over
    /// 8, the lower bound drawn in by 0.3 %, the upper by 2 %, the solve
    /// continued.
    pub const FAST: RideSettings = RideSettings {
        switch_lags: 4.0,
        end_lags: 8.0,
        inset_lower: 0.003,
        inset_upper: 0.02,
        continued: true,
    };
}

impl Default for RideSettings {
    fn default() -> Self {
        Self::SMOOTH
    }
}

impl Limits {
    /// The built-in limits: what shapes a `default` leg (docs/api.md).
    pub const BUILT_IN: Limits = Limits {
        profile: Timing::Default,
        v_max: 0.25,
        a_max: 0.5,
        j_max: 4.0,
        ride: RideSettings::SMOOTH,
    };

    /// The kinematic limits that bind a [`Timing::MinTime`] leg: those the
    /// config sets away from their built-in values ([`Limits::BUILT_IN`]),
    /// the others none (`+inf`): left at their defaults, only the cable
    /// forces, the workspace, the trackers and the drives bind.
    pub fn given(&self) -> Limits {
        let b = Limits::BUILT_IN;
        let pick = |v: f64, built_in: f64| if v == built_in { f64::INFINITY } else { v };
        Limits {
            profile: self.profile,
            v_max: pick(self.v_max, b.v_max),
            a_max: pick(self.a_max, b.a_max),
            j_max: pick(self.j_max, b.j_max),
            ride: self.ride,
        }
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self::BUILT_IN
    }
}

/// How the planner times a leg left without a `duration` (a goal's
/// `profile`, `[limits] profile` for the goals that do not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "openapi", schema(as = LegTiming, rename_all = "snake_case"))]
pub enum Timing {
    /// Shaped within `limits` (`v_max`, `a_max`, `j_max`) and the cable
    /// forces: the controller's own profile, cruising at `v_max`.
    #[default]
    Default,
    /// The least time the cable forces allow: each leg rest to rest, the
    /// reflector's C⁴ S-curve as fast as the forces (less the margin), the
    /// workspace, the trackers' view and the drives' lag allow at every
    /// control period, the pendulum at rest on arrival by construction;
    /// `limits` bind only where set away from their built-in values
    /// ([`Limits::given`]). See [`crate::planning::min_time`].
    MinTime,
}

impl Timing {
    /// The name in the API and the config.
    pub fn name(self) -> &'static str {
        match self {
            Timing::Default => "default",
            Timing::MinTime => "min_time",
        }
    }
}

/// The whole configuration: robot, sensors, disturbances, limits, controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Cable detachment points `X_D,i` (pulleys), m.
    pub pulleys: [[f64; 3]; 3],
    /// Mass of the connection point and platform, kg.
    pub m1: f64,
    /// Mass of the reflector at the end of the rod, kg.
    pub m2: f64,
    /// Rod length `l = |r2 - r1|`, m.
    pub l: f64,
    /// Gravitational acceleration (along -z), m/s².
    pub g: f64,
    /// Smallest cable force the drives may command, N.
    pub force_min: f64,
    /// Largest cable force the drives may command, N (at most
    /// `drive_force_max`).
    pub force_max: f64,
    /// The drives' rated cable force, N: what the hardware can pull.
    /// `force_max` may not exceed it.
    pub drive_force_max: f64,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Plant integration steps per control period (RK4), at least 1.
    pub plant_substeps: u32,
    /// Connection point at the start, at rest with the reflector hanging below, m.
    pub start: [f64; 3],
    /// Laser tracker positions, m.
    pub trackers: [[f64; 3]; 4],
    /// The disturbance profile.
    pub disturbance: Disturbance,
    /// Sensor noise, force lag and delay (applied in `sensors` and `realistic`).
    pub sensors: SensorNoise,
    /// Winch friction (applied in `realistic`).
    pub friction: Friction,
    /// Planner limits.
    pub limits: Limits,
    /// The controller: `el_lqr` (the paper's scheme) by default.
    pub controller: ControllerKind,
    /// Seed of the simulated sensor noise: the same seed gives the same run.
    pub seed: u64,
    /// Control periods without a valid sensor frame before the server faults.
    pub watchdog_periods: u32,
    /// Deadline misses in a row the control loop tolerates: one more (or
    /// that many periods without one, a stall) puts the server in fault
    /// and the plant is sent no more commands. 1 to 1000.
    pub deadline_misses_in_a_row: u32,
    /// The CPU the server's control thread is pinned to in real-time mode
    /// (absent: the last one). Checked against the machine at start.
    pub control_cpu: Option<usize>,
    /// The controller's gains at start (`GET /api/gains`); its `controller`
    /// field follows the top-level `controller`.
    pub gains: Gains,
    /// How close the reflector must be to a resting payload to grip it, m.
    pub grip_radius: f64,
    /// The cell's payloads (`[[payloads]]`); none given: the built-in cell
    /// ([`crate::payload::builtin_cell`]).
    pub payloads: Vec<PayloadSpec>,
    /// The encoders' zeros, m: each cable's reading counts
    /// `|X_D,i − r1| + cable_offsets[i]` (what a calibration identifies).
    pub cable_offsets: [f64; 3],
    /// The true values of the simulated plant where they differ from the
    /// model (`[plant]`): everything outside it is the model the controller
    /// and the estimator use; the simulated plant (in process, `cabletwin
    /// emulate`, every experiment) is the model with this table's values.
    pub plant: Option<PlantTable>,
}

/// The `[plant]` table: the true values of a simulated plant that differs
/// from its model. Any subset may be given; what is left out is the
/// model's.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PlantTable {
    /// Pulleys `X_D,i`, m.
    #[cfg_attr(feature = "openapi", schema(schema_with = openapi_pulleys))]
    pub pulleys: Option<[[f64; 3]; 3]>,
    /// Rod length, m.
    pub l: Option<f64>,
    /// Mass of the connection point and platform, kg.
    pub m1: Option<f64>,
    /// Mass of the reflector, kg.
    pub m2: Option<f64>,
    /// The encoders' zero errors, m, added to each measured cable length.
    #[cfg_attr(feature = "openapi", schema(schema_with = openapi_vec3))]
    pub cable_offsets: Option<[f64; 3]>,
}

/// The OpenAPI schema of three numbers (or null: the field left out).
#[cfg(feature = "openapi")]
fn openapi_vec3() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, SchemaType, Type};
    ArrayBuilder::new()
        .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
        .items(ObjectBuilder::new().schema_type(Type::Number))
        .min_items(Some(3))
        .max_items(Some(3))
        .build()
}

/// The OpenAPI schema of three points of three numbers (or null).
#[cfg(feature = "openapi")]
fn openapi_pulleys() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, SchemaType, Type};
    let point = ArrayBuilder::new()
        .items(ObjectBuilder::new().schema_type(Type::Number))
        .min_items(Some(3))
        .max_items(Some(3));
    ArrayBuilder::new()
        .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
        .items(point)
        .min_items(Some(3))
        .max_items(Some(3))
        .build()
}

impl Default for Config {
    fn default() -> Self {
        // Radius 1.2 m at azimuths 90°, 210°, 330°, height 2 m; 1.2 cos 30° written out.
        const C30: f64 = 1.039_230_484_541_326_3;
        Self {
            pulleys: [[0.0, 1.2, 2.0], [-C30, -0.6, 2.0], [C30, -0.6, 2.0]],
            m1: 0.5,
            m2: 0.2,
            l: 0.3,
            g: 9.81,
            force_min: 0.5,
            force_max: 50.0,
            drive_force_max: 100.0,
            control_rate_hz: 1000.0,
            plant_substeps: 1,
            start: [0.0, 0.0, 1.0],
            trackers: [
                [1.5, 1.5, 0.0],
                [-1.5, 1.5, 0.0],
                [-1.5, -1.5, 0.0],
                [1.5, -1.5, 0.0],
            ],
            disturbance: Disturbance::default(),
            sensors: SensorNoise::default(),
            friction: Friction::default(),
            limits: Limits::default(),
            controller: ControllerKind::ElLqr,
            seed: 1,
            watchdog_periods: 50,
            deadline_misses_in_a_row: 50,
            control_cpu: None,
            gains: Gains::default(),
            grip_radius: crate::payload::DEFAULT_GRIP_RADIUS,
            payloads: Vec::new(),
            cable_offsets: [0.0; 3],
            plant: None,
        }
    }
}

/// A configuration that cannot be used, naming the field and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML or JSON could not be read into a [`Config`]: syntax, an unknown
    /// field or a wrong type. The message names the key.
    #[error("config: {0}")]
    Parse(String),
    /// A field holds a value the robot cannot have.
    #[error("config field `{field}`: {message}")]
    Invalid {
        /// The field, as written in the config (`pulleys`, `friction.static_n`, ...).
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

impl ConfigError {
    pub(crate) fn invalid(field: &str, message: impl Into<String>) -> Self {
        Self::Invalid {
            field: field.to_string(),
            message: message.into(),
        }
    }

    /// The offending field, where the error names one.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid { field, .. } => Some(field),
            Self::Parse(_) => None,
        }
    }
}

fn v3(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

impl Config {
    /// Parses a TOML file of this type and checks its fields one by one
    /// ([`Config::check_fields`]); [`Config::from_toml_str`] also checks
    /// that the robot can hold its start and its payloads.
    pub fn parse_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.check_fields()?;
        Ok(cfg)
    }

    /// The pulleys as vectors.
    pub fn pulley_vectors(&self) -> [Vector3<f64>; 3] {
        self.pulleys.map(|p| v3(&p))
    }

    /// The trackers as vectors.
    pub fn tracker_vectors(&self) -> [Vector3<f64>; 4] {
        self.trackers.map(|p| v3(&p))
    }

    /// The connection point at the start.
    pub fn start_connection_point(&self) -> Vector3<f64> {
        v3(&self.start)
    }

    /// The reflector at the start, hanging `l` below the connection point.
    pub fn start_reflector(&self) -> Vector3<f64> {
        self.start_connection_point() - Vector3::new(0.0, 0.0, self.l)
    }

    /// Control period, s.
    pub fn dt(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// The gains the controller starts with: `gains`, driving `controller`
    /// (the config names the controller once, at the top level).
    pub fn start_gains(&self) -> Gains {
        Gains {
            controller: self.controller,
            ..self.gains.clone()
        }
    }

    /// This config running controller `kind` with its gains (one set of
    /// gains serves every controller; the config's `controller` and the
    /// gains' name it together).
    pub fn with_controller(&self, kind: ControllerKind) -> Self {
        let mut c = self.clone();
        c.controller = kind;
        c.gains.controller = kind;
        c
    }

    /// Total mass carried by the cables, kg.
    pub fn total_mass(&self) -> f64 {
        self.m1 + self.m2
    }

    /// The configuration of the simulated plant: the model with the
    /// `[plant]` table's values (itself without a table), the cell's
    /// payloads as the model has them.
    pub fn plant(&self) -> Config {
        let mut c = self.clone();
        if let Some(t) = c.plant.take() {
            // The cell is the same: the built-in one's masses follow the
            // model's `m2`, not the plant's.
            c.payloads = self.effective_payloads();
            if let Some(p) = t.pulleys {
                c.pulleys = p;
            }
            if let Some(l) = t.l {
                c.l = l;
            }
            if let Some(m) = t.m1 {
                c.m1 = m;
            }
            if let Some(m) = t.m2 {
                c.m2 = m;
            }
            if let Some(o) = t.cable_offsets {
                c.cable_offsets = o;
            }
        }
        c
    }

    /// The cell's payloads: the config's, or the built-in cell where it gives none.
    pub fn effective_payloads(&self) -> Vec<PayloadSpec> {
        if self.payloads.is_empty() {
            crate::payload::builtin_cell(self.m2)
        } else {
            self.payloads.clone()
        }
    }

    /// Sensor effects in force for the profile (all zero in `ideal`).
    pub fn effective_sensors(&self) -> SensorNoise {
        match self.disturbance {
            Disturbance::Ideal => SensorNoise {
                tracker_sigma_m: 0.0,
                cable_sigma_m: 0.0,
                force_lag_s: 0.0,
                delay_periods: 0,
                tracker_interferometer: self.sensors.tracker_interferometer,
            },
            _ => self.sensors,
        }
    }

    /// Friction in force for the profile (zero unless `realistic`).
    pub fn effective_friction(&self) -> Friction {
        match self.disturbance {
            Disturbance::Realistic => self.friction,
            _ => Friction {
                static_n: 0.0,
                coulomb_n: 0.0,
                viscous_ns_per_m: 0.0,
                stiffness_n_per_m: self.friction.stiffness_n_per_m,
            },
        }
    }

    /// Checks each field on its own and the geometry's shape (finite,
    /// positive, in range; pulleys and trackers apart, the pulleys not in a
    /// line); the error names the field. What the robot can do with these
    /// numbers (hold its start and its payloads) is
    /// [`Config::validate`]'s, in [`crate::planning::feasibility`].
    pub fn check_fields(&self) -> Result<(), ConfigError> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::invalid(
                    field,
                    format!("must be a positive finite number, got {v}"),
                ))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::invalid(
                    field,
                    format!("must be a finite number >= 0, got {v}"),
                ))
            }
        };
        positive("m1", self.m1)?;
        positive("m2", self.m2)?;
        positive("l", self.l)?;
        positive("g", self.g)?;
        positive("force_min", self.force_min)?;
        positive("force_max", self.force_max)?;
        positive("drive_force_max", self.drive_force_max)?;
        if self.force_max > self.drive_force_max {
            return Err(ConfigError::invalid(
                "force_max",
                format!(
                    "must be within the drives' rated force drive_force_max ({} > {})",
                    self.force_max, self.drive_force_max
                ),
            ));
        }
        let (lo, hi) = bounds::CONTROL_RATE_HZ;
        if !(lo..=hi).contains(&self.control_rate_hz) {
            return Err(ConfigError::invalid(
                "control_rate_hz",
                format!("must be {lo} to {hi} Hz, got {}", self.control_rate_hz),
            ));
        }
        if self.force_min >= self.force_max {
            return Err(ConfigError::invalid(
                "force_min",
                format!(
                    "must be below force_max ({} >= {})",
                    self.force_min, self.force_max
                ),
            ));
        }
        if !(1..=100).contains(&self.plant_substeps) {
            return Err(ConfigError::invalid(
                "plant_substeps",
                format!("must be 1 to 100, got {}", self.plant_substeps),
            ));
        }
        let most = (bounds::WATCHDOG_S * self.control_rate_hz).floor() as u32;
        if !(1..=most).contains(&self.watchdog_periods) {
            return Err(ConfigError::invalid(
                "watchdog_periods",
                format!(
                    "must be 1 to {most} ({} s at {} Hz), got {}",
                    bounds::WATCHDOG_S,
                    self.control_rate_hz,
                    self.watchdog_periods
                ),
            ));
        }
        if !(1..=1000).contains(&self.deadline_misses_in_a_row) {
            return Err(ConfigError::invalid(
                "deadline_misses_in_a_row",
                format!("must be 1 to 1000, got {}", self.deadline_misses_in_a_row),
            ));
        }
        for (name, pts) in [
            ("pulleys", &self.pulleys[..]),
            ("trackers", &self.trackers[..]),
        ] {
            for (i, p) in pts.iter().enumerate() {
                if p.iter().any(|c| !c.is_finite()) {
                    return Err(ConfigError::invalid(
                        &format!("{name}[{i}]"),
                        format!("non-finite coordinate in {p:?}"),
                    ));
                }
            }
        }
        for (i, o) in self.cable_offsets.iter().enumerate() {
            if !(o.is_finite() && o.abs() <= MAX_CABLE_OFFSET_M) {
                return Err(ConfigError::invalid(
                    &format!("cable_offsets[{i}]"),
                    format!("must be finite and within ±{MAX_CABLE_OFFSET_M} m, got {o}"),
                ));
            }
        }
        if self.start.iter().any(|c| !c.is_finite()) {
            return Err(ConfigError::invalid("start", "non-finite coordinate"));
        }
        let p = self.pulley_vectors();
        for i in 0..3 {
            for j in i + 1..3 {
                if (p[i] - p[j]).norm() < 1e-3 {
                    return Err(ConfigError::invalid(
                        "pulleys",
                        format!("pulleys {} and {} coincide", i + 1, j + 1),
                    ));
                }
            }
        }
        let span = (p[1] - p[0]).cross(&(p[2] - p[0])).norm()
            / ((p[1] - p[0]).norm() * (p[2] - p[0]).norm());
        if span < 1e-3 {
            return Err(ConfigError::invalid(
                "pulleys",
                "the three pulleys are collinear: the cables cannot span 3-D forces",
            ));
        }
        let t = self.tracker_vectors();
        for i in 0..4 {
            for j in i + 1..4 {
                if (t[i] - t[j]).norm() < 1e-3 {
                    return Err(ConfigError::invalid(
                        "trackers",
                        format!("trackers {} and {} coincide", i + 1, j + 1),
                    ));
                }
            }
        }
        let s = &self.sensors;
        non_negative("sensors.tracker_sigma_m", s.tracker_sigma_m)?;
        non_negative("sensors.cable_sigma_m", s.cable_sigma_m)?;
        non_negative("sensors.force_lag_s", s.force_lag_s)?;
        if s.delay_periods > 100 {
            return Err(ConfigError::invalid(
                "sensors.delay_periods",
                format!("must be at most 100, got {}", s.delay_periods),
            ));
        }
        let f = &self.friction;
        non_negative("friction.static_n", f.static_n)?;
        non_negative("friction.coulomb_n", f.coulomb_n)?;
        non_negative("friction.viscous_ns_per_m", f.viscous_ns_per_m)?;
        non_negative("friction.stiffness_n_per_m", f.stiffness_n_per_m)?;
        if f.coulomb_n > f.static_n {
            return Err(ConfigError::invalid(
                "friction.coulomb_n",
                format!(
                    "must not exceed friction.static_n ({} > {})",
                    f.coulomb_n, f.static_n
                ),
            ));
        }
        for (field, v, most) in [
            ("limits.v_max", self.limits.v_max, bounds::V_MAX),
            ("limits.a_max", self.limits.a_max, bounds::A_MAX),
            ("limits.j_max", self.limits.j_max, bounds::J_MAX),
        ] {
            positive(field, v)?;
            if v > most {
                return Err(ConfigError::invalid(
                    field,
                    format!("must be at most {most}, got {v}"),
                ));
            }
        }
        let r = &self.limits.ride;
        for (field, v, (least, most)) in [
            ("limits.ride.switch_lags", r.switch_lags, bounds::RIDE_LAGS),
            ("limits.ride.end_lags", r.end_lags, bounds::RIDE_LAGS),
            ("limits.ride.inset_lower", r.inset_lower, bounds::RIDE_INSET),
            ("limits.ride.inset_upper", r.inset_upper, bounds::RIDE_INSET),
        ] {
            if !(least..=most).contains(&v) {
                return Err(ConfigError::invalid(
                    field,
                    format!("must be in [{least}, {most}], got {v}"),
                ));
            }
        }
        self.check_gains(&self.gains)
            .map_err(|e| ConfigError::invalid(&format!("gains.{}", e.field), e.message))?;
        Ok(())
    }

    /// Force margin kept free for feedback, damping and the dither: 1 % of
    /// the force range, N.
    pub fn force_margin(&self) -> f64 {
        0.01 * (self.force_max - self.force_min)
    }

    /// Checks `gains` on their own ([`Gains::validate`]) and against this
    /// robot's physical bounds: a dither whose amplitude fits the force
    /// margin ([`Config::force_margin`]) and whose frequency the control
    /// rate can make ([`bounds::DITHER_SAMPLES`] periods a cycle), position
    /// poles the control rate can realise (`|p| ≤ control_rate_hz`). The
    /// one check of every gains change: the config file, `PATCH
    /// /api/gains`, the WebSocket, OPC UA and a preview's candidate gains.
    pub fn check_gains(&self, gains: &Gains) -> Result<(), gains::GainsError> {
        use gains::GainsError;
        for (i, p) in gains.position.poles.iter().enumerate() {
            if *p < -self.control_rate_hz {
                return Err(GainsError::new(
                    format!("position.poles[{i}]"),
                    format!(
                        "{p} is faster than the control rate can realise (limit -{} at {} Hz)",
                        self.control_rate_hz, self.control_rate_hz
                    ),
                ));
            }
        }
        gains.validate()?;
        let static_n = self.friction.static_n;
        let amplitude = gains.dither * static_n;
        let margin = self.force_margin();
        if amplitude > margin {
            return Err(GainsError::new(
                "dither",
                format!(
                    "{} × friction.static_n ({static_n} N) = {amplitude} N exceeds the force \
                     margin ({margin} N, 1 % of force_max − force_min): at most {}",
                    gains.dither,
                    margin / static_n
                ),
            ));
        }
        let most_hz = self.control_rate_hz / bounds::DITHER_SAMPLES;
        if gains.dither_hz > most_hz {
            return Err(GainsError::new(
                "dither_hz",
                format!(
                    "must be at most {most_hz} Hz ({} control periods a cycle at {} Hz), got {}",
                    bounds::DITHER_SAMPLES,
                    self.control_rate_hz,
                    gains.dither_hz
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_reference_robot_and_valid() {
        let c = Config::default();
        c.validate().unwrap();
        for (p, az) in c.pulleys.iter().zip([90.0f64, 210.0, 330.0]) {
            let a = az.to_radians();
            assert!((p[0] - 1.2 * a.cos()).abs() < 1e-15, "{p:?}");
            assert!((p[1] - 1.2 * a.sin()).abs() < 1e-15, "{p:?}");
            assert_eq!(p[2], 2.0);
        }
        assert_eq!(c.start_reflector(), Vector3::new(0.0, 0.0, 0.7));
        assert_eq!(c.disturbance, Disturbance::Realistic);
    }

    #[test]
    fn a_file_with_one_field_is_valid() {
        let c = Config::from_toml_str("l = 0.5").unwrap();
        assert_eq!(c.l, 0.5);
        assert_eq!(c.m1, 0.5);
    }

    /// `[limits.ride]` selects the bound rider's settings; left out, the
    /// built-in ones.
    #[test]
    fn the_riders_settings_are_read_from_limits_ride() {
        assert_eq!(Config::default().limits.ride, RideSettings::SMOOTH);
        let c = Config::from_toml_str(
            "[limits.ride]\nswitch_lags = 4.0\nend_lags = 8.0\ninset_lower = 0.003\ninset_upper = 0.02\ncontinued = true",
        )
        .unwrap();
        assert_eq!(c.limits.ride, RideSettings::FAST);
        assert_eq!(c.limits.given().ride, RideSettings::FAST);
        let half = Config::from_toml_str("[limits.ride]\nswitch_lags = 8.0").unwrap();
        assert_eq!(half.limits.ride.switch_lags, 8.0);
        assert_eq!(half.limits.ride.end_lags, RideSettings::SMOOTH.end_lags);
    }

    #[test]
    fn toml_and_json_round_trip() {
        let c = Config::default();
        let t = toml::to_string(&c).unwrap();
        let mut back = Config::from_toml_str(&t).unwrap();
        // The TOML reader may round the last digit of a float: compare those
        // to 1e-15, everything else exactly.
        for (a, b) in back
            .pulleys
            .iter()
            .flatten()
            .zip(c.pulleys.iter().flatten())
        {
            assert!((a - b).abs() <= 1e-15 * b.abs().max(1.0), "{a} vs {b}");
        }
        back.pulleys = c.pulleys;
        assert_eq!(back, c);
        let j = serde_json::to_string(&c).unwrap();
        let back: Config = serde_json::from_str(&j).unwrap();
        assert_eq!(back, c);
    }

    fn refused(toml: &str) -> String {
        Config::from_toml_str(toml).unwrap_err().to_string()
    }

    #[test]
    fn unknown_field_is_named() {
        let e = refused("mass = 1.0");
        assert!(e.contains("mass"), "{e}");
        let e = refused("[friction]\nstatic = 1.0");
        assert!(e.contains("static"), "{e}");
    }

    #[test]
    fn wrong_type_is_named() {
        let e = refused("m1 = \"heavy\"");
        assert!(e.contains("m1") && e.contains("invalid type"), "{e}");
        let e = refused("pulleys = [[0, 0], [1, 1, 1], [2, 2, 2]]");
        assert!(e.contains("pulleys"), "{e}");
    }

    #[test]
    fn a_cell_is_checked_payload_by_payload_and_the_field_named() {
        let one = |body: &str| format!("[[payloads]]\n{body}\n");
        let ok = "name = \"a\"\nmass = 0.2\nposition = [0.3, 0.0, 0.55]";
        let c = Config::from_toml_str(&one(ok)).unwrap();
        assert_eq!(c.effective_payloads().len(), 1);
        assert_eq!(Config::default().effective_payloads().len(), 3);
        for (toml, field) in [
            (
                one("name = \"\"\nmass = 0.2\nposition = [0.3, 0.0, 0.55]"),
                "payloads[0].name",
            ),
            (
                one(ok) + &one("name = \"a\"\nmass = 0.1\nposition = [0.0, 0.3, 0.55]"),
                "payloads[1].name",
            ),
            (
                one("name = \"a\"\nmass = 0.0\nposition = [0.3, 0.0, 0.55]"),
                "payloads[0].mass",
            ),
            (
                one("name = \"a\"\nmass = -1.0\nposition = [0.3, 0.0, 0.55]"),
                "payloads[0].mass",
            ),
            // Out of the cables' reach, and too heavy to hold anywhere.
            (
                one("name = \"a\"\nmass = 0.2\nposition = [3.0, 0.0, 0.55]"),
                "payloads[0].position",
            ),
            (
                one("name = \"a\"\nmass = 50.0\nposition = [0.3, 0.0, 0.55]"),
                "payloads[0].position",
            ),
            ("grip_radius = 0.0".to_string(), "grip_radius"),
        ] {
            let err = Config::from_toml_str(&toml).unwrap_err();
            assert_eq!(err.field(), Some(field), "{toml}: {err}");
        }
        let err = Config::from_toml_str(&one("name = \"a\"\nmass = 0.2")).unwrap_err();
        assert!(err.to_string().contains("position"), "{err}");
        // The built-in cell is checked too, and named as such.
        // (With a dither that fits the narrow force range's margin.)
        let err = Config::from_toml_str("force_max = 6.0\n[gains]\ndither = 1.0").unwrap_err();
        assert!(err.field().unwrap().contains("built-in cell"), "{err}");
    }

    /// The `[plant]` table moves the simulated plant, not the model; any
    /// subset may be given; without it the plant is the model.
    #[test]
    fn the_plant_table_is_the_simulations_truth_over_the_model() {
        let c = Config::from_toml_str("l = 0.32").unwrap();
        assert_eq!(c.plant(), c, "no table: the plant is the model");
        let c = Config::from_toml_str(
            "m2 = 0.25\ncable_offsets = [0.001, 0.0, 0.0]\n[plant]\nl = 0.31\nm1 = 0.52\ncable_offsets = [0.002, -0.001, 0.0]",
        )
        .unwrap();
        let p = c.plant();
        assert_eq!((c.l, c.m1, c.m2), (0.3, 0.5, 0.25), "the model");
        assert_eq!((p.l, p.m1, p.m2), (0.31, 0.52, 0.25), "the plant");
        assert_eq!(p.cable_offsets, [0.002, -0.001, 0.0]);
        assert_eq!(p.pulleys, c.pulleys);
        assert_eq!(p.plant, None);
        assert_eq!(
            p.effective_payloads(),
            c.effective_payloads(),
            "the same cell"
        );
        let e = Config::from_toml_str("[plant]\nrod = 0.3").unwrap_err();
        assert!(e.to_string().contains("rod"), "{e}");
    }

    #[test]
    fn the_bounds_scale_with_the_robot() {
        // A faster loop realises faster poles and dithers, and waits as
        // long in more periods; a wider force range takes a larger dither.
        let c = Config::from_toml_str(
            "control_rate_hz = 2000.0\nwatchdog_periods = 1000\n[gains]\ndither_hz = 500.0\n[gains.position]\npoles = [-1500.0, -5.0]",
        );
        assert!(c.is_ok(), "{c:?}");
        let c = Config::from_toml_str("force_min = 0.5\nforce_max = 90.0\n[gains]\ndither = 25.0");
        assert!(c.is_ok(), "{c:?}");
        // At the bound itself: accepted.
        let c = Config::default();
        let most = c.force_margin() / c.friction.static_n;
        let mut g = c.gains.clone();
        g.dither = most;
        assert_eq!(c.check_gains(&g), Ok(()));
        g.dither = most * 1.01;
        assert_eq!(c.check_gains(&g).unwrap_err().field, "dither");
    }

    #[test]
    fn each_physical_error_names_its_field() {
        for (toml, field) in [
            ("m1 = 0.0", "m1"),
            ("m2 = -1.0", "m2"),
            ("l = 0.0", "l"),
            ("g = -9.81", "g"),
            ("control_rate_hz = 0.0", "control_rate_hz"),
            ("force_min = 60.0", "force_min"),
            ("force_min = 5.0\nforce_max = 5.0", "force_min"),
            ("plant_substeps = 0", "plant_substeps"),
            ("pulleys = [[0, 0, 2], [1, 0, 2], [2, 0, 2]]", "pulleys"),
            ("pulleys = [[0, 0, 2], [0, 0, 2], [1, 1, 2]]", "pulleys"),
            ("start = [0.0, 0.0, 2.5]", "start"),
            ("start = [3.0, 0.0, 1.0]", "start"),
            ("[friction]\ncoulomb_n = 0.5", "friction.coulomb_n"),
            (
                "[sensors]\ntracker_sigma_m = -1e-6",
                "sensors.tracker_sigma_m",
            ),
            ("[limits]\nv_max = 0.0", "limits.v_max"),
            ("[limits]\nj_max = -1.0", "limits.j_max"),
            ("watchdog_periods = 0", "watchdog_periods"),
            // The physical bounds (config::bounds).
            ("force_max = 120.0", "force_max"),
            ("drive_force_max = 40.0", "force_max"),
            ("drive_force_max = 0.0", "drive_force_max"),
            ("control_rate_hz = 50.0", "control_rate_hz"),
            ("control_rate_hz = 1e6", "control_rate_hz"),
            ("watchdog_periods = 501", "watchdog_periods"),
            ("[limits]\nv_max = 100.0", "limits.v_max"),
            ("[limits]\na_max = 1e3", "limits.a_max"),
            ("[limits]\nj_max = 1e9", "limits.j_max"),
            (
                "[limits.ride]\nswitch_lags = 1.0",
                "limits.ride.switch_lags",
            ),
            ("[limits.ride]\nend_lags = 1e3", "limits.ride.end_lags"),
            (
                "[limits.ride]\ninset_lower = -0.01",
                "limits.ride.inset_lower",
            ),
            (
                "[limits.ride]\ninset_upper = 0.5",
                "limits.ride.inset_upper",
            ),
            ("[gains]\ndither = 1e6", "gains.dither"),
            ("[gains]\ndither = 17.0", "gains.dither"),
            ("[gains]\ndither_hz = 251.0", "gains.dither_hz"),
            (
                "[gains.position]\npoles = [-1001.0, -5.0]",
                "gains.position.poles[0]",
            ),
            ("deadline_misses_in_a_row = 0", "deadline_misses_in_a_row"),
            (
                "deadline_misses_in_a_row = 1001",
                "deadline_misses_in_a_row",
            ),
            (
                "[gains.position]\npoles = [-1.0, 2.0]",
                "gains.position.poles[1]",
            ),
            ("cable_offsets = [0.0, 0.2, 0.0]", "cable_offsets[1]"),
            ("[plant]\nl = -0.3", "plant.l"),
            ("[plant]\nm2 = 0.0", "plant.m2"),
            (
                "[plant]\ncable_offsets = [0.0, 0.0, nan]",
                "plant.cable_offsets[2]",
            ),
            (
                "[plant]\npulleys = [[0, 0, 2], [1, 0, 2], [2, 0, 2]]",
                "plant.pulleys",
            ),
        ] {
            let err = Config::from_toml_str(toml).unwrap_err();
            assert_eq!(err.field(), Some(field), "{toml}: {err}");
        }
        // A controller is a name of the enum: the parser's message shows
        // the line and the names there are.
        let err = Config::from_toml_str("controller = \"pid\"")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("controller = \"pid\"") && err.contains("expected one of `el`"),
            "{err}"
        );
    }

    #[test]
    fn profiles_switch_effects() {
        let mut c = Config {
            disturbance: Disturbance::Ideal,
            ..Config::default()
        };
        assert_eq!(c.effective_sensors().tracker_sigma_m, 0.0);
        assert_eq!(c.effective_friction().static_n, 0.0);
        c.disturbance = Disturbance::Sensors;
        assert_eq!(c.effective_sensors().tracker_sigma_m, 5e-6);
        assert_eq!(c.effective_friction().static_n, 0.0);
        c.disturbance = Disturbance::Realistic;
        assert_eq!(c.effective_friction().static_n, 0.03);
    }

    /// The configs docs/results.md's figures use all load, and each designs a
    /// controller (a refused gain or robot would break `scripts/figures.sh`).
    #[test]
    fn every_shipped_config_loads_and_designs() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let cfg = Config::from_toml_str(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                crate::control::Controller::new(&cfg)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 6, "{n} configs in {}", dir.display());
    }
}
