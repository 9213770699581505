//! The closed loop in simulated time and the experiments of `docs/experiments.md`
//! as pure functions: plant, sensors, estimator and controller stepped as fast
//! as the CPU allows, with the figures that count computed on the plant's
//! ground truth. The `cabletwin experiment` command prints and plots them.

use nalgebra::Vector3;
use serde::Serialize;

use crate::closed_loop::{ClosedLoop, LoopError, Tick};
use crate::config::Config;
use crate::control::design::ModelParams;
use crate::control::{ControlError, Controller};
use crate::trajectory::{Path, PlanError, Profile, Reference, Sinusoid, TimedLeg};

mod goal;
pub use goal::{run_move_goal, GoalMove};

/// Why an experiment could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The controller refused its gains or a measurement.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The reference could not be planned.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The closed loop failed (a refused measurement, divergence).
    #[error(transparent)]
    Loop(#[from] LoopError),
    /// A goal of the experiment could not be planned.
    #[error("cycle {cycle}: {message}")]
    Goal {
        /// Which cycle (from 0).
        cycle: usize,
        /// The planner's reason.
        message: String,
    },
    /// A goal of the experiment was aborted (did not settle, nothing to grip...).
    #[error("cycle {cycle} aborted: {reason}")]
    Aborted {
        /// Which cycle (from 0).
        cycle: usize,
        /// Why.
        reason: String,
    },
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The figures of the `headline` and `fast` experiments (docs/experiments.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MoveMetrics {
    /// max |reference − reflector| from the move's start to 1 s after its end, m.
    pub max_tracking_error_m: f64,
    /// RMSE of |reference − reflector| over the last 3 s, m.
    pub static_rmse_m: f64,
    /// The same as the laser trackers see it, m.
    pub static_rmse_measured_m: f64,
    /// Max pendulum angle magnitude √(θ² + φ²) over the last 3 s, rad.
    pub residual_swing_rad: f64,
    /// Time from the move's end until the error stays below 50 µm, s (null if it never does).
    pub settling_time_s: Option<f64>,
    /// Smallest commanded cable force, N.
    pub min_cable_force_n: f64,
    /// Largest commanded cable force, N.
    pub max_cable_force_n: f64,
    /// Control periods with a force at a limit.
    pub saturated_ticks: u64,
}

/// A point-to-point move of the reflector: hold, move, hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveScenario {
    /// Hold before the move, s.
    pub hold_before: f64,
    /// Displacement of the reflector, m.
    pub displacement: Vector3<f64>,
    /// Duration of the move, s.
    pub duration: f64,
    /// Hold after the move, s.
    pub hold_after: f64,
}

impl MoveScenario {
    /// `headline`: 0.4 m along +x in 5 s.
    pub fn headline() -> Self {
        Self {
            hold_before: 2.0,
            displacement: Vector3::new(0.4, 0.0, 0.0),
            duration: 5.0,
            hold_after: 5.0,
        }
    }

    /// `fast`: the same move in 2 s.
    pub fn fast() -> Self {
        Self {
            duration: 2.0,
            ..Self::headline()
        }
    }
}

/// Settling threshold of [`MoveMetrics::settling_time_s`], m.
pub const SETTLE_BAND: f64 = 50e-6;

/// Runs a move scenario with `controller` on the robot of `cfg`, the move
/// planned with the controller's own profile and shaping; `record` receives
/// every tick (for plots).
pub fn run_move(
    cfg: &Config,
    controller: Controller,
    sc: &MoveScenario,
    record: impl FnMut(&Tick),
) -> Result<MoveMetrics, ScenarioError> {
    run_move_perturbed(cfg, controller, sc, &Perturbation::default(), record)
}

/// What goes wrong during a [`run_move_perturbed`]: sensor faults injected
/// into the plant, and frames lost at random on the link, each direction
/// with probability `frame_loss` per period (drawn from `seed`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Perturbation {
    /// Injected into the simulated plant before the run.
    pub faults: Vec<crate::faults::SensorFault>,
    /// Probability that a period's sensor frame, and independently its
    /// command frame, is lost.
    pub frame_loss: f64,
    /// Seed of the losses.
    pub seed: u64,
}

/// [`run_move`] with sensor faults and a lossy link ([`Perturbation`]).
pub fn run_move_perturbed(
    cfg: &Config,
    controller: Controller,
    sc: &MoveScenario,
    perturbation: &Perturbation,
    mut record: impl FnMut(&Tick),
) -> Result<MoveMetrics, ScenarioError> {
    use rand::{Rng, SeedableRng};
    let profile = controller.kind().profile();
    let mut cl = ClosedLoop::with_controller(cfg, controller)?;
    for f in &perturbation.faults {
        cl.plant.inject(*f).map_err(|e| ScenarioError::Goal {
            cycle: 0,
            message: e.to_string(),
        })?;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(perturbation.seed);
    let loss = perturbation.frame_loss;
    let start = cfg.start_reflector();
    let path = cl.controller.shape(Path::rest_to_rest(
        start,
        start + sc.displacement,
        sc.duration,
        profile,
    )?);
    let dt = cfg.dt();
    let mut meter = MoveMeter::new(sc, dt);
    let mut path = Some(path);
    let mut started = false;
    while cl.plant.pose().time < meter.total - 0.5 * dt {
        if !started && cl.plant.pose().time >= sc.hold_before - 0.5 * dt {
            cl.controller
                .start_motion(Box::new(path.take().expect("started once")));
            started = true;
        }
        let t = if loss > 0.0 {
            let (s, c) = (rng.random_bool(loss), rng.random_bool(loss));
            cl.step_over_link(s, c)?.0
        } else {
            cl.step()?
        };
        record(&t);
        meter.push(&t);
    }
    Ok(meter.finish())
}

/// The figures of a [`MoveScenario`], gathered tick by tick from the
/// plant's ground truth ([`MoveMetrics`]' windows: the move's start to 1 s
/// after its end, the last 3 s of the scenario). Ticks past the scenario's
/// end are not counted.
#[derive(Debug, Clone)]
pub(crate) struct MoveMeter {
    m: MoveMetrics,
    t_move: f64,
    t_end: f64,
    pub(crate) total: f64,
    dt: f64,
    sq: f64,
    sq_meas: f64,
    n_static: u64,
    last_outside: Option<f64>,
}

impl MoveMeter {
    pub(crate) fn new(sc: &MoveScenario, dt: f64) -> Self {
        let t_move = sc.hold_before;
        let t_end = t_move + sc.duration;
        Self {
            m: MoveMetrics {
                max_tracking_error_m: 0.0,
                static_rmse_m: 0.0,
                static_rmse_measured_m: 0.0,
                residual_swing_rad: 0.0,
                settling_time_s: None,
                min_cable_force_n: f64::INFINITY,
                max_cable_force_n: f64::NEG_INFINITY,
                saturated_ticks: 0,
            },
            t_move,
            t_end,
            total: t_end + sc.hold_after,
            dt,
            sq: 0.0,
            sq_meas: 0.0,
            n_static: 0,
            last_outside: None,
        }
    }

    pub(crate) fn push(&mut self, t: &Tick) {
        let (dt, total, m) = (self.dt, self.total, &mut self.m);
        if t.time >= total - 0.5 * dt {
            return;
        }
        let e = dist(&t.reference, &t.reflector);
        if t.time >= self.t_move - 0.5 * dt && t.time <= self.t_end + 1.0 {
            m.max_tracking_error_m = m.max_tracking_error_m.max(e);
        }
        if t.time >= total - 3.0 - 0.5 * dt {
            self.sq += e * e;
            self.sq_meas += dist(&t.reference, &t.reflector_measured).powi(2);
            self.n_static += 1;
            m.residual_swing_rad = m.residual_swing_rad.max(t.angles[0].hypot(t.angles[1]));
        }
        if t.time >= self.t_end && e >= SETTLE_BAND {
            self.last_outside = Some(t.time);
        }
        for f in t.forces {
            m.min_cable_force_n = m.min_cable_force_n.min(f);
            m.max_cable_force_n = m.max_cable_force_n.max(f);
        }
        m.saturated_ticks += u64::from(t.saturated);
    }

    pub(crate) fn finish(self) -> MoveMetrics {
        let mut m = self.m;
        let n = self.n_static.max(1) as f64;
        m.static_rmse_m = (self.sq / n).sqrt();
        m.static_rmse_measured_m = (self.sq_meas / n).sqrt();
        m.settling_time_s = match self.last_outside {
            None => Some(0.0),
            Some(t) if t < self.total - 1.0 => Some(t + self.dt - self.t_end),
            Some(_) => None,
        };
        m
    }
}

/// RMSE of each axis of the reflector against its reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AxisRmse {
    /// The varied factor (mass factor or fraction of f0).
    pub factor: f64,
    /// RMSE of x, m.
    pub rmse_x_m: f64,
    /// RMSE of y, m.
    pub rmse_y_m: f64,
    /// RMSE of z, m.
    pub rmse_z_m: f64,
}

/// The path of the robustness tables 1-3: (0,0,0.7) → (0.3,0,0.7) →
/// (0.3,0.3,0.8) → (0,0.3,0.7) → (0,0,0.7) relative to the start reflector
/// (0, 0, 0.7) on the built-in robot, 1.5 s a leg.
pub fn robustness_path(cfg: &Config, profile: Profile) -> Result<Path, PlanError> {
    let s = cfg.start_reflector();
    let legs = [
        Vector3::new(0.3, 0.0, 0.0),
        Vector3::new(0.3, 0.3, 0.1),
        Vector3::new(0.0, 0.3, 0.0),
        Vector3::new(0.0, 0.0, 0.0),
    ];
    let wps: Vec<TimedLeg> = legs
        .iter()
        .map(|d| TimedLeg {
            target: s + d,
            duration: 1.5,
        })
        .collect();
    Path::new(s, &wps, profile, crate::trajectory::ViaVelocity::Spong)
}

/// Holds the start for `hold` seconds (simulated), then follows `reference`
/// and returns the per-axis RMSE over `[from, until]`, times counted from
/// the reference's start (s).
pub fn run_reference(
    cfg: &Config,
    controller: Controller,
    reference: Box<dyn Reference + Send>,
    hold: f64,
    from: f64,
    until: f64,
    factor: f64,
) -> Result<AxisRmse, ScenarioError> {
    let mut cl = ClosedLoop::with_controller(cfg, controller)?;
    cl.run_until(hold, |_| {})?;
    cl.controller.start_motion(reference);
    let start = cl.plant.pose().time;
    let (from, until) = (from + start, until + start);
    let mut sq = [0.0f64; 3];
    let mut n = 0u64;
    cl.run_until(until, |t| {
        if t.time >= from {
            for (s, (r, y)) in sq
                .iter_mut()
                .zip(t.reference.iter().zip(t.reflector.iter()))
            {
                *s += (r - y).powi(2);
            }
            n += 1;
        }
    })?;
    let k = n.max(1) as f64;
    Ok(AxisRmse {
        factor,
        rmse_x_m: (sq[0] / k).sqrt(),
        rmse_y_m: (sq[1] / k).sqrt(),
        rmse_z_m: (sq[2] / k).sqrt(),
    })
}

/// Which model mass a robustness row varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MassVariation {
    /// m1 in `D(x)` (Table 1).
    M1InD,
    /// m1 in the damping design (Table 2).
    M1InDamping,
    /// m2 in the damping design (Table 3).
    M2InDamping,
}

/// The factors of the paper's tables 1-3.
pub const MASS_FACTORS: [f64; 7] = [0.1, 0.5, 0.9, 1.0, 1.1, 1.5, 1.9];
/// The fractions of f0 of the paper's table 4.
pub const EXCITATION_FACTORS: [f64; 4] = [0.1, 0.5, 0.9, 1.0];

/// The controller's model with one mass scaled.
pub fn varied_model(cfg: &Config, which: MassVariation, factor: f64) -> ModelParams {
    let mut m = ModelParams::nominal(cfg);
    match which {
        MassVariation::M1InD => m.position_mass = factor * cfg.m1 + cfg.m2,
        MassVariation::M1InDamping => m.damping_m1 = factor * cfg.m1,
        MassVariation::M2InDamping => m.damping_m2 = factor * cfg.m2,
    }
    m
}

/// How long the controller holds the start before the path of tables 1-3,
/// s: on the real robot the controller runs before a trajectory starts, so a
/// wrong model mass shows in the tracking, not in a start from open loop.
pub const MASS_ROW_HOLD_S: f64 = 2.0;

/// One row of tables 1-3, the path planned with the controller's profile and
/// shaping, after [`MASS_ROW_HOLD_S`] at the start; the RMSE over the path
/// and 1 s after it.
pub fn mass_row(
    cfg: &Config,
    which: MassVariation,
    factor: f64,
) -> Result<AxisRmse, ScenarioError> {
    let ctrl = Controller::with_model(cfg, cfg.start_gains(), varied_model(cfg, which, factor))?;
    let path = ctrl.shape(robustness_path(cfg, ctrl.kind().profile())?);
    let until = path.duration() + 1.0;
    run_reference(cfg, ctrl, path, MASS_ROW_HOLD_S, 0.0, until, factor)
}

/// The pendulum's resonance frequency under a held connection point, f0 = √(g/l) / 2π, Hz.
pub fn pendulum_f0(cfg: &Config) -> f64 {
    (cfg.g / cfg.l).sqrt() / (2.0 * std::f64::consts::PI)
}

/// One row of table 4: a sinusoid along y about the start at `fraction` of
/// f0, amplitude 0.1 m reached over 2 s by a smoothstep, 10 s, RMSE over the
/// last 8 s.
pub fn excitation_row(cfg: &Config, fraction: f64) -> Result<AxisRmse, ScenarioError> {
    let f = fraction * pendulum_f0(cfg);
    let s = Sinusoid::new(cfg.start_reflector(), Vector3::y(), 0.1, f, 2.0, 10.0)?;
    let ctrl = Controller::new(cfg)?;
    run_reference(cfg, ctrl, Box::new(s), 0.0, 2.0, 10.0, fraction)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Disturbance;

    fn cfg(d: Disturbance) -> Config {
        Config {
            disturbance: d,
            ..Config::default()
        }
    }

    fn headline(c: &Config) -> MoveMetrics {
        run_move(
            c,
            Controller::new(c).unwrap(),
            &MoveScenario::headline(),
            |_| {},
        )
        .unwrap()
    }

    #[test]
    fn ideal_closed_loop_settles_within_a_micrometre() {
        let m = headline(&cfg(Disturbance::Ideal));
        assert!(m.static_rmse_m < 1e-6, "{m:?}");
        assert!(m.residual_swing_rad < 1e-5, "{m:?}");
        assert_eq!(m.saturated_ticks, 0);
    }

    #[test]
    fn sensors_headline_keeps_the_papers_figures() {
        let m = headline(&cfg(Disturbance::Sensors));
        assert!(m.max_tracking_error_m < 5e-3, "{m:?}");
        assert!(m.static_rmse_m < 15e-6, "{m:?}");
        assert!(m.residual_swing_rad < 1e-3, "{m:?}");
        assert_eq!(m.saturated_ticks, 0, "{m:?}");
    }

    fn record(c: &Config, seconds: f64) -> Vec<Tick> {
        let mut cl = ClosedLoop::new(c).unwrap();
        let start = c.start_reflector();
        let path = Path::rest_to_rest(
            start,
            start + Vector3::new(0.1, 0.05, 0.0),
            1.0,
            Profile::Cubic,
        )
        .unwrap();
        cl.controller.start_motion(Box::new(path));
        let mut out = Vec::new();
        cl.run_until(seconds, |t| out.push(*t)).unwrap();
        out
    }

    #[test]
    fn the_same_seed_gives_the_same_run_bit_for_bit() {
        let c = cfg(Disturbance::Realistic);
        let a = record(&c, 2.0);
        let b = record(&c, 2.0);
        assert_eq!(a.len(), 2000);
        assert!(
            a.iter().zip(&b).all(|(x, y)| x == y),
            "runs with one seed differ"
        );
        let other = Config { seed: 2, ..c };
        let d = record(&other, 2.0);
        assert!(a
            .iter()
            .zip(&d)
            .any(|(x, y)| x.reflector_measured != y.reflector_measured));
    }

    /// A command lost on the link, the drives holding the one before: the
    /// controller told of it ([`Controller::make_up`], what
    /// `step_over_link` does) delivers the missed impulse with its next
    /// command, so a few periods on the robot moves as in the run without
    /// the loss; not told, it carries the lost impulse's momentum until the
    /// feedback has worked it off.
    #[test]
    fn a_lost_command_is_made_up_by_the_next() {
        let c = cfg(Disturbance::Ideal);
        let run = |lose: Option<u64>, told: bool| {
            let mut cl = ClosedLoop::new(&c).unwrap();
            let start = c.start_reflector();
            let path = Path::rest_to_rest(
                start,
                start + Vector3::new(0.2, 0.0, 0.0),
                1.0,
                cl.controller.kind().profile(),
            )
            .unwrap();
            cl.controller.start_motion(Box::new(path));
            // Lose the command of a tick where the forces change fast.
            for k in 0..105u64 {
                if Some(k) == lose {
                    let m = cl.plant.measure();
                    let out = cl.controller.update(&m).unwrap();
                    if told {
                        cl.controller.make_up(&(out.forces - cl.plant.applied()));
                    }
                    cl.plant.step();
                } else {
                    cl.step().unwrap();
                }
            }
            cl.plant.truth().connection_point_velocity
        };
        let free = run(None, false);
        let lost = (run(Some(100), false) - free).norm();
        let made_up = (run(Some(100), true) - free).norm();
        assert!(lost > 1e-6, "the loss changed the motion: {lost:e} m/s");
        assert!(
            made_up < 0.2 * lost,
            "made up {made_up:e} m/s vs not {lost:e} m/s"
        );
    }

    #[test]
    fn excitation_reference_starts_at_rest_and_is_followed() {
        let c = cfg(Disturbance::Ideal);
        let r = excitation_row(&c, 0.1).unwrap();
        // Far below resonance the reflector follows the 0.1 m sinusoid closely.
        assert!(r.rmse_y_m < 2e-3 && r.rmse_x_m < 1e-4, "{r:?}");
    }
}

#[cfg(test)]
mod controller_tests {
    use super::*;
    use crate::config::Disturbance;
    use crate::ControllerKind;

    fn fast(controller: ControllerKind, d: Disturbance) -> MoveMetrics {
        let c = Config {
            disturbance: d,
            controller,
            gains: crate::config::gains::Gains::default_for(controller),
            ..Config::default()
        };
        run_move(
            &c,
            Controller::new(&c).unwrap(),
            &MoveScenario::fast(),
            |_| {},
        )
        .unwrap()
    }

    #[test]
    fn flat_moves_and_damps_at_once_where_the_papers_scheme_lags() {
        let flat = fast(ControllerKind::Flat, Disturbance::Sensors);
        let paper = fast(ControllerKind::ElLqr, Disturbance::Sensors);
        assert!(flat.max_tracking_error_m < 1e-3, "{flat:?}");
        assert!(flat.residual_swing_rad < 2e-4, "{flat:?}");
        assert_eq!(flat.saturated_ticks, 0);
        assert!(
            paper.max_tracking_error_m > 5.0 * flat.max_tracking_error_m,
            "{paper:?}"
        );
    }

    #[test]
    fn shaped_controllers_follow_a_longer_reference() {
        let c = Config {
            controller: ControllerKind::ElLqrZvd,
            ..Config::default()
        };
        let ctrl = Controller::new(&c).unwrap();
        let s = c.start_reflector();
        let path =
            Path::rest_to_rest(s, s + Vector3::new(0.1, 0.0, 0.0), 1.0, Profile::Cubic).unwrap();
        let shaped = ctrl.shape(path.clone());
        // ZVD adds one damped period of the pendulum mode (about 1 s here).
        assert!(
            shaped.duration() > path.duration() + 0.5,
            "{}",
            shaped.duration()
        );
        assert!((shaped.sample(10.0).pos - path.sample(10.0).pos).norm() < 1e-12);
    }

    fn flat(d: Disturbance, adaptation: f64) -> Config {
        let mut c = Config {
            controller: ControllerKind::Flat,
            disturbance: d,
            gains: crate::config::gains::Gains::default_for(ControllerKind::Flat),
            ..Config::default()
        };
        c.gains.mass_adaptation_s = adaptation;
        c
    }

    fn worst_ratio(a: &AxisRmse, b: &AxisRmse) -> f64 {
        (a.rmse_x_m / b.rmse_x_m)
            .max(a.rmse_y_m / b.rmse_y_m)
            .max(a.rmse_z_m / b.rmse_z_m)
    }

    /// Table 1 of the paper for the flat law: with the mass estimate on, a
    /// model of m1 wrong by 10x or 1.9x tracks within 1.5x of the right
    /// model on every axis; with it off, the same rows are far off.
    #[test]
    fn a_wrong_mass_in_d_is_learned_and_the_tracking_stays_nominal() {
        let on = flat(Disturbance::Realistic, 0.5);
        let nominal = mass_row(&on, MassVariation::M1InD, 1.0).unwrap();
        for f in [0.1, 1.9] {
            let row = mass_row(&on, MassVariation::M1InD, f).unwrap();
            assert!(
                worst_ratio(&row, &nominal) < 1.5,
                "{f}: {row:?} vs {nominal:?}"
            );
        }
        let off = flat(Disturbance::Realistic, 0.0);
        let nominal_off = mass_row(&off, MassVariation::M1InD, 1.0).unwrap();
        let row = mass_row(&off, MassVariation::M1InD, 0.1).unwrap();
        assert!(
            worst_ratio(&row, &nominal_off) > 3.0,
            "{row:?} vs {nominal_off:?}"
        );
    }

    /// Table 3 for the flat law: a model of m2 wrong by 10x splits the force
    /// between the connection point and the reflector wrongly until the
    /// swing of the path tells m2 apart; the estimate then finds it.
    #[test]
    fn the_reflector_mass_is_told_apart_by_the_swing() {
        let c = flat(Disturbance::Sensors, 0.5);
        let model = varied_model(&c, MassVariation::M2InDamping, 0.1);
        let ctrl = Controller::with_model(&c, c.gains.clone(), model).unwrap();
        let path = ctrl.shape(robustness_path(&c, ctrl.kind().profile()).unwrap());
        let mut cl = ClosedLoop::with_controller(&c, ctrl).unwrap();
        cl.run_until(1.0, |_| {}).unwrap();
        // At rest nothing tells m2 apart: it is still the model's.
        let (whole, m2) = cl.controller.mass_estimate().unwrap();
        assert!(
            (whole - 0.7).abs() < 0.01 && (m2 - 0.02).abs() < 1e-3,
            "{whole} {m2}"
        );
        cl.controller.start_motion(path);
        cl.run_until(8.0, |_| {}).unwrap();
        let (whole, m2) = cl.controller.mass_estimate().unwrap();
        assert!((whole - 0.7).abs() < 0.01, "M = {whole}");
        assert!((m2 - 0.2).abs() < 0.02, "m2 = {m2}");
    }
}
