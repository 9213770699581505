//! ⚠ PLACEHOLDER — to be replaced by `cabletwin-core` as its modules land. ⚠
//!
//! Stand-ins for the parts of core the server needs but that core does not
//! have yet: the measuring simulated plant, the controller (with its
//! estimator and gains), the goal planner and the LQR report. They exist so
//! the server, its API and its end-to-end tests run end to end; they are not
//! the paper's scheme. Nothing outside [`crate::control`] names this module,
//! so swapping in core's types touches only that file and this one.
//!
//! - [`SimPlant`]: core's [`CableRobot`] physics with *ideal* sensors (cable
//!   lengths and tracker paths of the true pose). Core's `sim::SimPlant` with
//!   the disturbance profiles replaces it.
//! - [`Controller`]: connection-point PD with gravity feed-forward through the
//!   cable geometry (core's `forces_for`), poles from `gains.position.poles`;
//!   the estimate is direct kinematics of the cable lengths; no pendulum
//!   damping. Core's `control::Controller` replaces it.
//! - [`plan`]: cubic legs, checked for wrench feasibility with core's
//!   `feasible_forces` along the path. Core's planner replaces it.

use cabletwin_core::config::Config;
use cabletwin_core::geometry::CableGeometry;
use cabletwin_core::plant::PendulumParams;
use cabletwin_core::sim::CableRobot;
use nalgebra::{SMatrix, Vector3};
use serde::{Deserialize, Serialize};

/// What the sensors report each period (core's planned `sensors::Measurement`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Cable lengths, m.
    pub cable_lengths: Vector3<f64>,
    /// Laser tracker beam path lengths, m.
    pub tracker_paths: [f64; 4],
}

/// The simulated robot with ideal sensors.
pub struct SimPlant {
    robot: CableRobot,
    trackers: [Vector3<f64>; 4],
}

/// Ground truth.
pub struct SimTruth {
    /// m
    pub connection_point: Vector3<f64>,
    /// m
    pub reflector: Vector3<f64>,
}

impl SimPlant {
    /// At the configured start pose.
    pub fn new(cfg: &Config) -> Self {
        Self {
            robot: CableRobot::new(cfg),
            trackers: cfg.tracker_vectors(),
        }
    }
    /// Ideal measurement of the true pose.
    pub fn measure(&mut self) -> Measurement {
        let t = self.robot.truth();
        let mut d = [0.0; 4];
        for (di, tr) in d.iter_mut().zip(&self.trackers) {
            *di = (t.reflector - tr).norm();
        }
        Measurement {
            cable_lengths: t.cable_lengths,
            tracker_paths: d,
        }
    }
    /// Commands the drives.
    pub fn apply(&mut self, forces: &Vector3<f64>) {
        self.robot.command(forces);
    }
    /// One control period.
    pub fn step(&mut self) {
        self.robot.step();
    }
    /// Ground truth.
    pub fn truth(&self) -> SimTruth {
        let t = self.robot.truth();
        SimTruth {
            connection_point: t.connection_point,
            reflector: t.reflector,
        }
    }
}

/// Gains object of api.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Position loop.
    pub position: PositionGains,
    /// Output-feedback integrator gain.
    pub integral: f64,
    /// Pendulum damping (LQR).
    pub damping: DampingGains,
    /// k_i,p of the geometric feed-forward's integral control.
    pub reflector_integral: f64,
}

/// Position loop gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionGains {
    /// Two closed-loop poles per axis (real, < 0).
    pub poles: [f64; 2],
}

/// Pendulum damping gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampingGains {
    /// Damping on.
    pub enabled: bool,
    /// LQR state weights (diagonal).
    pub q: [f64; 10],
    /// LQR input weights (diagonal).
    pub r: [f64; 3],
    /// High-pass corner, Hz.
    pub highpass_hz: f64,
    /// Low-pass corner, Hz.
    pub lowpass_hz: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            position: PositionGains {
                poles: [-10.0, -10.0],
            },
            integral: 0.0,
            damping: DampingGains {
                enabled: true,
                q: [10.0; 10],
                r: [1.0; 3],
                highpass_hz: 0.05,
                lowpass_hz: 0.02,
            },
            reflector_integral: 0.0,
        }
    }
}

/// Gains that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("gains field `{field}`: {message}")]
pub struct GainsError {
    /// The field.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

fn bad(field: &str, message: &str) -> GainsError {
    GainsError {
        field: field.into(),
        message: message.into(),
    }
}

impl Gains {
    /// Checks finiteness, signs and stability.
    pub fn validate(&self) -> Result<(), GainsError> {
        for (i, p) in self.position.poles.iter().enumerate() {
            if !p.is_finite() {
                return Err(bad(&format!("position.poles[{i}]"), "not finite"));
            }
            if *p >= 0.0 {
                return Err(bad(
                    &format!("position.poles[{i}]"),
                    "unstable: a pole must have a negative real part",
                ));
            }
        }
        for (name, v) in [
            ("integral", self.integral),
            ("reflector_integral", self.reflector_integral),
            ("damping.highpass_hz", self.damping.highpass_hz),
            ("damping.lowpass_hz", self.damping.lowpass_hz),
        ] {
            if !v.is_finite() {
                return Err(bad(name, "not finite"));
            }
            if v < 0.0 {
                return Err(bad(name, "must not be negative"));
            }
        }
        for (i, q) in self.damping.q.iter().enumerate() {
            if !q.is_finite() || *q < 0.0 {
                return Err(bad(
                    &format!("damping.q[{i}]"),
                    "must be finite and not negative",
                ));
            }
        }
        for (i, r) in self.damping.r.iter().enumerate() {
            if !r.is_finite() || *r <= 0.0 {
                return Err(bad(
                    &format!("damping.r[{i}]"),
                    "must be finite and positive",
                ));
            }
        }
        Ok(())
    }
}

/// The matrices of `GET /api/gains/lqr`.
#[derive(Debug, Clone, Serialize)]
#[allow(non_snake_case)]
pub struct LqrReport {
    /// Plant linearized at the hanging equilibrium (core, eq. 42-44).
    pub A: Vec<Vec<f64>>,
    /// Input matrix.
    pub B: Vec<Vec<f64>>,
    /// Design model.
    pub design_A: Vec<Vec<f64>>,
    /// Design input matrix.
    pub design_B: Vec<Vec<f64>>,
    /// State weights.
    pub Q: Vec<Vec<f64>>,
    /// Input weights.
    pub R: Vec<Vec<f64>>,
    /// PLACEHOLDER: zeros until core's Riccati solver lands.
    pub K: Vec<Vec<f64>>,
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A, B from core's linearization; K is a placeholder (zeros).
pub fn lqr_report(cfg: &Config, gains: &Gains) -> LqrReport {
    let p = PendulumParams {
        m1: cfg.m1,
        m2: cfg.m2,
        l: cfg.l,
        g: cfg.g,
    };
    let (a, b) = p.linearize_hanging();
    let q = SMatrix::<f64, 10, 10>::from_diagonal(&gains.damping.q.into());
    let r = SMatrix::<f64, 3, 3>::from_diagonal(&gains.damping.r.into());
    LqrReport {
        A: rows(&a),
        B: rows(&b),
        design_A: rows(&a),
        design_B: rows(&b),
        Q: rows(&q),
        R: rows(&r),
        K: rows(&SMatrix::<f64, 3, 10>::zeros()),
    }
}

/// One leg of a plan: a cubic from `start` to `target` in `duration`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Reflector at the leg's start, m.
    pub start: Vector3<f64>,
    /// Reflector at the leg's end, m.
    pub target: Vector3<f64>,
    /// s
    pub duration: f64,
}

/// A planned reflector path: legs one after another, at rest at each joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The legs.
    pub legs: Vec<Leg>,
}

/// Position, velocity and acceleration of a cubic rest-to-rest move.
fn cubic(leg: &Leg, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let d = leg.target - leg.start;
    if leg.duration <= 0.0 {
        return (leg.target, Vector3::zeros(), Vector3::zeros());
    }
    let s = (t / leg.duration).clamp(0.0, 1.0);
    let tt = leg.duration;
    let pos = 3.0 * s * s - 2.0 * s * s * s;
    let vel = (6.0 * s - 6.0 * s * s) / tt;
    let acc = if (0.0..1.0).contains(&s) {
        (6.0 - 12.0 * s) / (tt * tt)
    } else {
        0.0
    };
    (leg.start + d * pos, d * vel, d * acc)
}

impl Plan {
    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.legs.iter().map(|l| l.duration).sum()
    }
    /// Reflector at the start.
    pub fn start(&self) -> Vector3<f64> {
        self.legs.first().map(|l| l.start).unwrap_or_default()
    }
    /// Reflector at the end.
    pub fn end(&self) -> Vector3<f64> {
        self.legs.last().map(|l| l.target).unwrap_or_default()
    }
    /// Reference position, velocity, acceleration at time `t` after the start.
    pub fn sample(&self, mut t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        for leg in &self.legs {
            if t <= leg.duration {
                return cubic(leg, t);
            }
            t -= leg.duration;
        }
        (self.end(), Vector3::zeros(), Vector3::zeros())
    }
}

/// Why a goal cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A number is NaN or infinite, a duration negative, or no waypoints.
    #[error("{0}")]
    Invalid(String),
    /// The path leaves the wrench-feasible workspace.
    #[error("{0}")]
    Infeasible(String),
}

/// Frame of a goal's target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalFrame {
    /// Target is the reflector.
    Reflector,
    /// Target is the connection point (reflector hangs `l` below).
    ConnectionPoint,
}

/// Plans cubic legs through `waypoints` (target, optional duration) from the
/// reflector at rest at `start`; checks each leg's path for wrench feasibility.
pub fn plan(
    cfg: &Config,
    start: Vector3<f64>,
    waypoints: &[(Vector3<f64>, Option<f64>)],
    frame: GoalFrame,
) -> Result<Plan, PlanError> {
    if waypoints.is_empty() {
        return Err(PlanError::Invalid("waypoints: empty".into()));
    }
    let geometry = CableGeometry::new(cfg.pulley_vectors());
    let m = cfg.total_mass();
    let lz = Vector3::new(0.0, 0.0, cfg.l);
    let mut legs = Vec::with_capacity(waypoints.len());
    let mut from = start;
    for (i, (target, duration)) in waypoints.iter().enumerate() {
        if !target.iter().all(|v| v.is_finite()) {
            return Err(PlanError::Invalid(format!(
                "waypoint {i}: target not finite"
            )));
        }
        let target = match frame {
            GoalFrame::Reflector => *target,
            GoalFrame::ConnectionPoint => target - lz,
        };
        let dist = (target - from).norm();
        let duration = match duration {
            Some(d) if !d.is_finite() => {
                return Err(PlanError::Invalid(format!(
                    "waypoint {i}: duration not finite"
                )))
            }
            Some(d) if *d < 0.0 => {
                return Err(PlanError::Invalid(format!(
                    "waypoint {i}: negative duration"
                )))
            }
            Some(d) => *d,
            None => (1.5 * dist / cfg.limits.v_max)
                .max((6.0 * dist / cfg.limits.a_max).sqrt())
                .max(0.1),
        };
        if duration == 0.0 && dist > 1e-9 {
            return Err(PlanError::Infeasible(format!(
                "waypoint {i}: a move of {dist:.3} m in zero time"
            )));
        }
        let leg = Leg {
            start: from,
            target,
            duration,
        };
        for k in 0..=100 {
            let (p, _, a) = cubic(&leg, duration * k as f64 / 100.0);
            if let Err(e) =
                geometry.feasible_forces(&(p + lz), m, cfg.g, &a, cfg.force_min, cfg.force_max)
            {
                return Err(PlanError::Infeasible(format!(
                    "waypoint {i}: path leaves the workspace: {e}"
                )));
            }
        }
        legs.push(leg);
        from = target;
    }
    Ok(Plan { legs })
}

/// Estimated state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// m
    pub connection_point: Vector3<f64>,
    /// m/s
    pub connection_point_velocity: Vector3<f64>,
    /// m
    pub reflector: Vector3<f64>,
    /// θ, φ, θ̇, φ̇
    pub pendulum: [f64; 4],
}

/// The controller's output for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Cable forces, N.
    pub forces: Vector3<f64>,
    /// A force hit a limit.
    pub saturated: bool,
}

/// Placeholder controller: PD on the connection point with gravity feed-forward.
pub struct Controller {
    geometry: CableGeometry,
    m: f64,
    g: f64,
    l: f64,
    dt: f64,
    fmin: f64,
    fmax: f64,
    kp: f64,
    kd: f64,
    est: Estimate,
    reference: (Vector3<f64>, Vector3<f64>, Vector3<f64>),
}

impl Controller {
    /// At rest at the configured start.
    pub fn new(cfg: &Config, gains: &Gains) -> Self {
        let cp = cfg.start_connection_point();
        let r = cfg.start_reflector();
        let mut c = Self {
            geometry: CableGeometry::new(cfg.pulley_vectors()),
            m: cfg.total_mass(),
            g: cfg.g,
            l: cfg.l,
            dt: cfg.dt(),
            fmin: cfg.force_min,
            fmax: cfg.force_max,
            kp: 0.0,
            kd: 0.0,
            est: Estimate {
                connection_point: cp,
                reflector: r,
                ..Estimate::default()
            },
            reference: (r, Vector3::zeros(), Vector3::zeros()),
        };
        c.set_gains(gains);
        c
    }
    /// Applies new gains (PD from the two poles).
    pub fn set_gains(&mut self, g: &Gains) {
        let [p1, p2] = g.position.poles;
        self.kp = p1 * p2;
        self.kd = -(p1 + p2);
    }
    /// Sets the reference (reflector position, velocity, acceleration).
    pub fn set_reference(&mut self, r: (Vector3<f64>, Vector3<f64>, Vector3<f64>)) {
        self.reference = r;
    }
    /// The current reflector reference.
    pub fn reference(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        self.reference
    }
    /// The estimate of the last update.
    pub fn estimate(&self) -> Estimate {
        self.est
    }
    /// Re-initializes the estimate from a measurement and holds there.
    pub fn reset(&mut self, m: &Measurement) {
        if let Some(cp) = self
            .geometry
            .direct_kinematics(&m.cable_lengths, &self.est.connection_point)
        {
            self.est.connection_point = cp;
            self.est.connection_point_velocity = Vector3::zeros();
            self.est.reflector = cp - Vector3::new(0.0, 0.0, self.l);
        }
        self.reference = (self.est.reflector, Vector3::zeros(), Vector3::zeros());
    }
    /// The static forces that hold the estimated pose (clamped to the limits).
    pub fn hold_forces(&self) -> Vector3<f64> {
        self.geometry
            .forces_for(
                &self.est.connection_point,
                &Vector3::new(0.0, 0.0, self.m * self.g),
            )
            .unwrap_or(Vector3::repeat(self.fmin))
            .map(|f| f.clamp(self.fmin, self.fmax))
    }
    /// One control period.
    pub fn update(&mut self, m: &Measurement) -> ControlOutput {
        let prev = self.est.connection_point;
        let cp = self
            .geometry
            .direct_kinematics(&m.cable_lengths, &prev)
            .unwrap_or(prev);
        let v = (cp - prev) / self.dt;
        let v = self.est.connection_point_velocity * 0.8 + v * 0.2;
        self.est.connection_point = cp;
        self.est.connection_point_velocity = v;
        self.est.reflector = cp - Vector3::new(0.0, 0.0, self.l);
        let (r, rv, ra) = self.reference;
        let cp_ref = r + Vector3::new(0.0, 0.0, self.l);
        let f = self.m * (ra + self.kp * (cp_ref - cp) + self.kd * (rv - v))
            + Vector3::new(0.0, 0.0, self.m * self.g);
        let raw = self
            .geometry
            .forces_for(&cp, &f)
            .unwrap_or(Vector3::repeat(self.fmin));
        let forces = raw.map(|x| x.clamp(self.fmin, self.fmax));
        ControlOutput {
            forces,
            saturated: forces != raw,
        }
    }
}
