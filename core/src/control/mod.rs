//! The controllers, block by block as in the paper's figures 4 and 5.
//!
//! | module | block | paper |
//! | --- | --- | --- |
//! | [`position`] | exact linearization, pole placement, tracking, output-feedback integrator | eq. 22-41, fig. 4 |
//! | [`damping`] | high-pass angles, control signal selection, LQR, low-pass "integrator", superposition; geometric feed-forward with `k_i,p` | sec. 3.2-3.3, fig. 5 |
//! | [`filters`] | the first-order filters of the coupling | sec. 3.3 |
//! | [`design`] | linearization, LQR design, coupled stability check | eq. 42-46 |
//! | [`flat`] | the reflector as a flat output: the full pendulum model inverted | beyond the paper |
//! | [`adaptation`] | online estimate of the mass in `D(x)` | beyond the paper (eq. 31) |
//!
//! The law that superposes them (fig. 5) is `law.rs`. [`Controller`]
//! composes them with the estimator ([`crate::estimator`]) and
//! the reflector's reference into one periodic discrete block: input the
//! [`Measurement`] of one period, output the cable forces.

pub mod adaptation;
pub mod damping;
pub mod design;
pub mod filters;
pub mod flat;
pub mod position;

mod law;
use law::Law;

use nalgebra::Vector3;

use crate::config::gains::{Gains, GainsError};
use crate::config::{Config, ControllerKind};
use crate::estimator::{Estimate, EstimatorError, EstimatorParams, StateEstimator};
use crate::geometry::CableGeometry;
use crate::sensors::Measurement;
use crate::trajectory::{RefSample, Reference};

use adaptation::MassEstimator;
use damping::{DampingInput, DampingOutput, GeometricFeedForward, PendulumDamping};
use design::{Design, ModelParams};
use flat::FlatFeedForward;
use position::{AxisReference, PositionInput, PositionLoop};

/// After this long at rest the integrators run whatever the error, s.
pub const INTEGRAL_DELAY: f64 = 1.0;

/// Time constant of the bumpless transfer after a gains change, s.
pub const BUMPLESS_TAU: f64 = 0.2;

impl ControllerKind {
    /// The mass the exact linearization inverts (eq. 31) on `model`: the
    /// flat controller the connection point's alone (the reflector's
    /// reaction is compensated through the rod), the others the whole end
    /// effector's.
    pub fn position_mass(self, model: &ModelParams) -> f64 {
        match self {
            Self::Flat => model.position_mass - model.damping_m2,
            _ => model.position_mass,
        }
    }

    /// Whether the pendulum damping acts.
    pub fn damps(self) -> bool {
        self != Self::El
    }

    /// The reference profile the controller plans its moves with: the
    /// paper's cubic, or the degree-9 polynomial whose snap the flat
    /// controller feeds forward.
    pub fn profile(self) -> crate::trajectory::Profile {
        match self {
            Self::Flat => crate::trajectory::Profile::Nonic,
            _ => crate::trajectory::Profile::Cubic,
        }
    }
}

/// Output of one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Cable forces to command, N.
    pub forces: Vector3<f64>,
    /// A force hit a limit.
    pub saturated: bool,
    /// `D(x)` was near singular and the forces were held.
    pub singular: bool,
    /// The reflector's reference this period.
    pub reference: RefSample,
    /// The connection point's reference this period (after feed-forward and damping).
    pub connection_point_reference: Vector3<f64>,
    /// The estimate the law used.
    pub estimate: Estimate,
    /// The damping's contribution.
    pub damping: DampingOutput,
}

/// Why a control period failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The measurement was refused by the estimator.
    #[error("bad measurement: {0}")]
    Measurement(#[from] EstimatorError),
    /// The gains cannot be used.
    #[error(transparent)]
    Gains(#[from] GainsError),
}

struct Motion {
    reference: Box<dyn Reference + Send>,
    start: f64,
}

/// The whole controller: estimator, reference, control law.
///
/// Inputs per period: the [`Measurement`]. State: the estimator, the active
/// reference and its start time, the law's integrators and filters, the
/// bumpless-transfer offset. Output: [`ControlOutput`]. Time advances by the
/// control period at each [`Controller::update`]: the controller has no clock.
pub struct Controller {
    dt: f64,
    model: ModelParams,
    gains: Gains,
    design: Design,
    estimator: StateEstimator,
    law: Law,
    pending_old: Option<Law>,
    bump: Vector3<f64>,
    /// The bump's decay over a period, `e^(−dt/τ)`.
    bump_decay: filters::ExpOf,
    motion: Option<Motion>,
    hold: Vector3<f64>,
    time: f64,
    last_accel: Vector3<f64>,
    /// Force impulse (N over one period) that commands lost on the link
    /// owed the drives: added to the next command ([`Controller::make_up`]).
    owed: Vector3<f64>,
    coulomb: f64,
    static_friction: f64,
    l: f64,
    /// Measurement delay of the sensors, periods (the mass estimate lines up with it).
    delay: usize,
    /// The payload the reflector carries, kg.
    carried: f64,
    /// Plant periods the next measurement comes after beyond the one it
    /// is for ([`Controller::periods_lost`]).
    lost: u32,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("kind", &self.kind())
            .field("time", &self.time)
            .field("gains", &self.gains)
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// The controller of `cfg` (its `controller` and `gains`), nominal model.
    pub fn new(cfg: &Config) -> Result<Self, ControlError> {
        Self::with_model(cfg, cfg.start_gains(), ModelParams::nominal(cfg))
    }

    /// A controller with explicit gains and model masses (the robustness
    /// experiment varies them).
    pub fn with_model(
        cfg: &Config,
        gains: Gains,
        model: ModelParams,
    ) -> Result<Self, ControlError> {
        let design = Design::new(&gains, &model)?;
        Self::with_design(cfg, gains, model, design)
    }

    /// The state estimator's parameters for the model `cfg`: its pulleys,
    /// trackers, rod, gravity, encoders' zeros and sensors' noise.
    pub fn estimator_params(cfg: &Config) -> EstimatorParams {
        let sensors = cfg.effective_sensors();
        EstimatorParams {
            rereference_trackers: sensors.tracker_interferometer,
            cable_offsets: cfg.cable_offsets,
            ..EstimatorParams::new(
                cfg.pulley_vectors(),
                cfg.tracker_vectors(),
                cfg.l,
                cfg.g,
                sensors.cable_sigma_m,
                sensors.tracker_sigma_m,
            )
        }
    }

    /// [`Controller::with_model`] with the design of `gains` already made
    /// ([`Design::new`] for `model`, e.g. off the control thread), at rest
    /// at the start of `cfg`.
    pub fn with_design(
        cfg: &Config,
        gains: Gains,
        model: ModelParams,
        design: Design,
    ) -> Result<Self, ControlError> {
        let kind = gains.controller;
        let estimator = StateEstimator::new(
            Self::estimator_params(cfg),
            cfg.start_connection_point(),
            cfg.start_reflector(),
        )?;
        let geometry = cfg.geometry();
        let start = cfg.start_connection_point();
        let hold_forces = geometry
            .forces_for(&start, &Vector3::new(0.0, 0.0, model.position_mass * cfg.g))
            .unwrap_or_else(|| Vector3::repeat(cfg.force_min));
        let d = &gains.damping;
        let law = Law {
            ff: GeometricFeedForward::new(
                model.l,
                cfg.g,
                gains.reflector_integral,
                gains.feedforward_tilt,
            ),
            flat: flat_for(kind, &model),
            damping: PendulumDamping::new(
                design.k_applied,
                design.velocity_path,
                d.highpass_hz,
                d.lowpass_hz,
                kind.position_mass(&model),
                d.enabled,
            ),
            position: PositionLoop::new(
                geometry,
                kind.position_mass(&model),
                cfg.g,
                gains.position_coefficients(),
                gains.integral,
                (cfg.force_min, cfg.force_max),
                hold_forces,
            ),
            mass: mass_estimator_for(
                &model,
                &gains,
                cfg.effective_sensors().delay_periods as usize,
            ),
            damping_on: kind.damps() && d.enabled,
            friction_ff: gains.friction_compensation * cfg.effective_friction().coulomb_n,
            integral_band: gains.integral_band,
            dither: (
                gains.dither * cfg.effective_friction().static_n,
                gains.dither_hz,
                gains.dither_vertical,
            ),
            ticks: 0,
            rest_time: 0.0,
            geometry,
            lead: law::lead_of(model.force_lag, cfg.dt(), gains.lead_hold),
        };
        Ok(Self {
            dt: cfg.dt(),
            model,
            gains,
            design,
            estimator,
            law,
            pending_old: None,
            bump: Vector3::zeros(),
            bump_decay: filters::ExpOf::new(),
            motion: None,
            hold: cfg.start_reflector(),
            time: 0.0,
            last_accel: Vector3::zeros(),
            owed: Vector3::zeros(),
            coulomb: cfg.effective_friction().coulomb_n,
            static_friction: cfg.effective_friction().static_n,
            l: cfg.l,
            delay: cfg.effective_sensors().delay_periods as usize,
            carried: 0.0,
            lost: 0,
        })
    }

    /// Starts again at connection point `r1`, reflector `r2` (a controller
    /// that takes over a robot standing elsewhere than the start, as the
    /// preview's copy of the twin does): the estimator re-initialises from
    /// the next measurement with these as its guesses and the reference
    /// holds at `r2`.
    pub fn start_at(&mut self, r1: Vector3<f64>, r2: Vector3<f64>) {
        self.estimator.reset(r1, r2);
        self.hold_at(r2);
    }

    /// Carries `from`'s estimate over to this controller, which takes over
    /// its robot at rest on another model (a calibration's geometry given
    /// to the loop, after [`Controller::start_at`]): the estimator's state
    /// ([`StateEstimator::carry_over`]), the acceleration hint of its last
    /// period and the force the drives are owed. The next period is then an
    /// ordinary update: a start again would need a first fix of every
    /// sensor's reading, which a period without a frame on a real link does
    /// not give. Refused, this controller unchanged, where `from` has no fix
    /// or this model finds no connection point for its ranges.
    pub fn carry_estimate(&mut self, from: &Controller) -> Result<(), EstimatorError> {
        self.estimator.carry_over(&from.estimator)?;
        self.last_accel = from.last_accel;
        self.owed = from.owed;
        Ok(())
    }

    /// The reflector now carries a payload of `kg` (0: nothing), gripped
    /// or released this period: the model's `m2` and whole mass change at
    /// once, in every block that uses them (the position loop's `D(x)` mass
    /// of eq. 31, the damping's, the flat law's `m2`, the online mass
    /// estimate, which refines it from there), and designs made from now on
    /// ([`Controller::prepare_gains`]) are made for it. The damping gains in
    /// use stay; the config check verifies the coupled loop with them for
    /// every payload of the cell.
    pub fn carry(&mut self, kg: f64) {
        let delta = kg - self.carried;
        if delta == 0.0 {
            return;
        }
        self.carried = kg;
        self.model.plant_m2 += delta;
        self.model.position_mass += delta;
        self.model.damping_m2 += delta;
        self.law.carry(delta);
        if let Some(old) = self.pending_old.as_mut() {
            old.carry(delta);
        }
    }

    /// The payload the reflector carries, kg.
    pub fn carried(&self) -> f64 {
        self.carried
    }

    /// Whether the estimator has made its first fix (which needs every
    /// sensor's reading) since it was built or restarted.
    pub fn has_fix(&self) -> bool {
        self.estimator.last().is_some()
    }

    /// Which sensors the last estimate rests on.
    pub fn sensor_health(&self) -> crate::estimator::SensorHealth {
        self.estimator.health()
    }

    /// The gains in use.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The design of the gains in use.
    pub fn design(&self) -> &Design {
        &self.design
    }

    /// The controller's model.
    pub fn model(&self) -> &ModelParams {
        &self.model
    }

    /// The mass the exact linearization inverts now (eq. 31): the model's,
    /// or its online estimate where `mass_adaptation_s` is on, kg.
    pub fn position_mass(&self) -> f64 {
        self.law.position.mass
    }

    /// The online estimate of the end effector's whole mass and of the
    /// reflector's mass (kg), where `mass_adaptation_s` is on.
    pub fn mass_estimate(&self) -> Option<(f64, f64)> {
        self.law
            .mass
            .as_ref()
            .map(|m| (m.mass(), m.reflector_mass()))
    }

    /// Which law runs.
    pub fn kind(&self) -> ControllerKind {
        self.gains.controller
    }

    /// Controller time: periods done times the period, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The control period, s.
    pub fn period(&self) -> f64 {
        self.dt
    }

    /// Rod length of the model, m.
    pub fn rod_length(&self) -> f64 {
        self.l
    }

    /// Validates and designs `gains` without applying them (for callers that
    /// design off the control thread).
    pub fn prepare_gains(&self, gains: &Gains) -> Result<Design, GainsError> {
        Design::new(gains, &self.model)
    }

    /// Applies new gains at the next period, without a step in the cable
    /// forces: the old and the new law are both evaluated once and their
    /// difference fades out with [`BUMPLESS_TAU`].
    pub fn set_gains(&mut self, gains: Gains) -> Result<(), GainsError> {
        let design = Design::new(&gains, &self.model)?;
        self.apply_design(gains, design)
    }

    /// Applies gains already designed by [`Controller::prepare_gains`].
    pub fn apply_design(&mut self, gains: Gains, design: Design) -> Result<(), GainsError> {
        let (kind, same_law) = (gains.controller, gains.controller == self.kind());
        if !same_law && self.motion.is_some() {
            return Err(GainsError::new(
                "controller",
                "the controller can be switched only at rest (no active goal)",
            ));
        }
        if self.pending_old.is_none() {
            self.pending_old = Some(self.law.clone());
        }
        let d = &gains.damping;
        self.law
            .position
            .set_gains(gains.position_coefficients(), gains.integral);
        self.law.ff.set_gain(gains.reflector_integral);
        self.law.ff.tilt = gains.feedforward_tilt;
        self.law.damping.retune(
            design.k_applied,
            design.velocity_path,
            d.highpass_hz,
            d.lowpass_hz,
            d.enabled,
        );
        self.law.damping_on = kind.damps() && d.enabled;
        self.law.flat = flat_for(kind, &self.model);
        // The mass estimate carries over while it estimates the same mass
        // (same law) and stays on; otherwise the law starts from the model.
        match (self.law.mass.as_mut(), gains.mass_adaptation_s > 0.0) {
            (Some(m), true) if same_law => m.set_forgetting(gains.mass_adaptation_s),
            _ => {
                self.law.mass = mass_estimator_for(&self.model, &gains, self.delay);
                self.law.position.mass = kind.position_mass(&self.model);
                self.law.damping.mass = self.law.position.mass;
            }
        }
        self.law.friction_ff = gains.friction_compensation * self.coulomb;
        self.law.integral_band = gains.integral_band;
        self.law.dither = (
            gains.dither * self.static_friction,
            gains.dither_hz,
            gains.dither_vertical,
        );
        self.law.lead = law::lead_of(self.model.force_lag, self.dt, gains.lead_hold);
        self.gains = gains;
        self.design = design;
        Ok(())
    }

    /// The reference the controller follows for a planned path: the path
    /// itself, or for `el_lqr_zv`/`el_lqr_zvd` the path convolved with a
    /// ZV/ZVD shaper tuned to the least damped oscillatory mode of the
    /// coupled loop (frequency and damping ratio from its eigenvalue).
    pub fn shape(&self, path: crate::trajectory::Path) -> Box<dyn Reference + Send> {
        use crate::trajectory::{Shaped, Shaper};
        let mode = self
            .design
            .coupled_eigenvalues
            .iter()
            .filter(|c| c.im > 1.0)
            .max_by(|a, b| (a.re / a.norm()).total_cmp(&(b.re / b.norm())))
            .copied();
        let shaper = match (self.kind(), mode) {
            (ControllerKind::ElLqrZv, Some(c)) => Shaper::zv(c.norm(), -c.re / c.norm()).ok(),
            (ControllerKind::ElLqrZvd, Some(c)) => Shaper::zvd(c.norm(), -c.re / c.norm()).ok(),
            _ => None,
        };
        match shaper {
            Some(s) => Box::new(Shaped::new(path, s)),
            None => Box::new(path),
        }
    }

    /// Starts following `reference` (of the reflector) now. A reference
    /// already running is replaced; the caller plans the new one from
    /// [`Controller::reference_now`] so the switch is continuous.
    pub fn start_motion(&mut self, reference: Box<dyn Reference + Send>) {
        self.motion = Some(Motion {
            reference,
            start: self.time,
        });
    }

    /// A copy of the whole controller (estimator, law, integrators and
    /// filters) while it holds at rest, no motion running: what a
    /// calibration's swing replays on candidate plants. `None` while a
    /// motion runs.
    pub fn at_rest(&self) -> Option<Controller> {
        if self.motion.is_some() {
            return None;
        }
        Some(Controller {
            dt: self.dt,
            model: self.model,
            gains: self.gains.clone(),
            design: self.design.clone(),
            estimator: self.estimator.clone(),
            law: self.law.clone(),
            pending_old: self.pending_old.clone(),
            bump: self.bump,
            bump_decay: self.bump_decay,
            motion: None,
            hold: self.hold,
            time: self.time,
            last_accel: self.last_accel,
            owed: self.owed,
            coulomb: self.coulomb,
            static_friction: self.static_friction,
            l: self.l,
            delay: self.delay,
            carried: self.carried,
            lost: self.lost,
        })
    }

    /// The reflector's reference at the controller's current time.
    pub fn reference_now(&self) -> RefSample {
        match &self.motion {
            Some(m) => m.reference.sample(self.time - m.start),
            None => RefSample::rest(self.hold),
        }
    }

    /// Whether a motion is running (its reference not yet at its end).
    pub fn is_moving(&self) -> bool {
        self.motion.is_some()
    }

    /// Brings the reference to rest smoothly from where it is now (cancel, stop).
    pub fn brake(&mut self, a_max: f64) {
        let now = self.reference_now();
        if now.vel.norm() < 1e-12 && now.acc.norm() < 1e-12 {
            self.hold = now.pos;
            self.motion = None;
            return;
        }
        // Where the motion would have come to rest, from here: a brake at
        // `a_max` from a leg faster than `a_max` stops (a least-time leg
        // riding the force bounds) would run past the leg's end, out of
        // the region it was planned in (a calibration canceled on its way
        // to a pose was left at the pulleys' cone so).
        let ahead = self
            .motion
            .as_ref()
            .map(|m| m.reference.sample(m.reference.duration()).pos - now.pos);
        let brake = Brake::within(&now, a_max, ahead);
        self.start_motion(Box::new(brake));
    }

    /// Holds the reflector at `pos` (e.g. where it came to rest).
    pub fn hold_at(&mut self, pos: Vector3<f64>) {
        self.motion = None;
        self.hold = pos;
    }

    /// Commands that never acted (lost on the link, or overtaken by a
    /// newer one) left the drives holding an older one for a period each,
    /// as a plant that acknowledges the command it applied reports:
    /// `missed` is what they owed, the forces of those commands less the
    /// ones held, summed over their periods (N). The next update's command
    /// carries it (added before the force limits), so the impulse arrives
    /// late instead of never. Reports add up until then.
    pub fn make_up(&mut self, missed: &Vector3<f64>) {
        self.owed += missed;
    }

    /// The next measurement comes `k` plant periods later than the one
    /// after the last (a loop held up on its way, a host that took its CPU,
    /// while the plant ran on: its readings' clock jumped): the estimator
    /// predicts over those periods too, so the motion they hold is not taken
    /// for a period's (a velocity `k + 1` times too high). The law and the
    /// reference go on by one period.
    pub fn periods_lost(&mut self, k: u32) {
        self.lost = k;
    }

    /// One control period.
    pub fn update(&mut self, m: &Measurement) -> Result<ControlOutput, ControlError> {
        let dt = if self.lost == 0 {
            self.dt
        } else {
            self.dt * f64::from(self.lost.saturating_add(1))
        };
        let est = self.estimator.update(m, &self.last_accel, dt)?;
        self.lost = 0;
        Ok(self.update_on(est))
    }

    /// One control period on an estimate given whole, the estimator left
    /// as it is (the preview's exact sensing: the plant's own state as the
    /// sensors' delay line has it, [`crate::sim::SimPlant::sense_exactly`]).
    pub fn update_on(&mut self, est: Estimate) -> ControlOutput {
        let dt = self.dt;
        let w = self.reference_now();
        // The flat law leads the drives' lag with the force's rate, which
        // needs the reference's fifth derivative.
        let crackle = match &self.motion {
            Some(mo) if self.law.flat.is_some() && self.law.lead > 0.0 => {
                mo.reference.crackle(self.time - mo.start)
            }
            _ => Vector3::zeros(),
        };
        if let Some(old) = self.pending_old.as_mut() {
            let (o, _, _) = old.step(&est, &w, &crackle, &self.bump, dt);
            let mut probe = self.law.clone();
            let (n, _, _) = probe.step(&est, &w, &crackle, &self.bump, dt);
            // Difference before clamping is what the new law must carry over.
            self.bump += o.forces - n.forces;
            self.pending_old = None;
        }
        let (out, axis, d) = if self.owed == Vector3::zeros() {
            self.law.step(&est, &w, &crackle, &self.bump, dt)
        } else {
            let offset = self.bump + std::mem::take(&mut self.owed);
            self.law.step(&est, &w, &crackle, &offset, dt)
        };
        self.bump *= self.bump_decay.of(-dt / BUMPLESS_TAU);
        self.last_accel = out.accel;
        self.time += dt;
        if let Some(mo) = &self.motion {
            if self.time - mo.start >= mo.reference.duration() {
                let end = mo.reference.sample(mo.reference.duration() + 1.0);
                self.hold = end.pos;
                self.motion = None;
            }
        }
        ControlOutput {
            forces: out.forces,
            saturated: out.saturated,
            singular: out.singular,
            reference: w,
            connection_point_reference: axis.pos,
            estimate: est,
            damping: d,
        }
    }
}

/// The flatness map of a controller kind, if it uses one.
fn flat_for(kind: ControllerKind, model: &ModelParams) -> Option<FlatFeedForward> {
    (kind == ControllerKind::Flat).then_some(FlatFeedForward {
        l: model.l,
        g: model.g,
        m2: model.damping_m2,
    })
}

/// The online estimate of the end effector's mass, where the gains switch it on.
fn mass_estimator_for(model: &ModelParams, gains: &Gains, delay: usize) -> Option<MassEstimator> {
    (gains.mass_adaptation_s > 0.0).then(|| {
        MassEstimator::new(
            model.position_mass,
            model.damping_m2,
            model.g,
            gains.mass_adaptation_s,
            model.force_lag,
            delay,
        )
    })
}

/// A smooth stop: a quintic from the reference's current position, velocity
/// and acceleration to rest, with the stopping distance of a constant
/// deceleration, over `T = max(0.2 s, 2 |v| / a_max)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Brake {
    c: [Vector3<f64>; 6],
    t: f64,
}

impl Brake {
    /// Plans the stop from `now`.
    pub fn new(now: &RefSample, a_max: f64) -> Self {
        Self::within(now, a_max, None)
    }

    /// Plans the stop from `now`, and where `ahead` (the motion's end
    /// less `now`'s position) lies in the direction of travel, no farther
    /// along it than that: the stop is shortened (a harder deceleration
    /// than `a_max`) where `a_max` would carry it past the motion's end.
    /// Along the velocity the quintic travels `|v| T/2 + (a₀·v̂) T²/12`;
    /// `T` is the positive root of that against the distance ahead, never
    /// below 0.2 s.
    pub fn within(now: &RefSample, a_max: f64, ahead: Option<Vector3<f64>>) -> Self {
        let v0 = now.vel;
        let a0 = now.acc;
        let speed = v0.norm();
        let mut t = (2.0 * speed / a_max.max(1e-6)).max(0.2);
        if let Some(d) = ahead.filter(|_| speed > 1e-9) {
            let dir = v0 / speed;
            let room = d.dot(&dir);
            let (b, q) = (speed / 2.0, a0.dot(&dir) / 12.0);
            if room > 0.0 && b * t + q * t * t > room {
                let disc = b * b + 4.0 * q * room;
                if disc >= 0.0 {
                    t = (2.0 * room / (b + disc.sqrt())).clamp(0.2, t);
                }
            }
        }
        let h = v0 * (t / 2.0) + a0 * (t * t / 12.0);
        let c3 = (h * 20.0 - v0 * (12.0 * t) - a0 * (3.0 * t * t)) / (2.0 * t.powi(3));
        let c4 = (h * -30.0 + v0 * (16.0 * t) + a0 * (3.0 * t * t)) / (2.0 * t.powi(4));
        let c5 = (h * 12.0 - v0 * (6.0 * t) - a0 * (t * t)) / (2.0 * t.powi(5));
        Self {
            c: [now.pos, v0, a0 / 2.0, c3, c4, c5],
            t,
        }
    }
}

impl Reference for Brake {
    fn sample(&self, t: f64) -> RefSample {
        let t = t.clamp(0.0, self.t);
        let c = &self.c;
        let pos = c[0] + (c[1] + (c[2] + (c[3] + (c[4] + c[5] * t) * t) * t) * t) * t;
        let vel = c[1] + (c[2] * 2.0 + (c[3] * 3.0 + (c[4] * 4.0 + c[5] * (5.0 * t)) * t) * t) * t;
        let acc = c[2] * 2.0 + (c[3] * 6.0 + (c[4] * 12.0 + c[5] * (20.0 * t)) * t) * t;
        let jerk = c[3] * 6.0 + (c[4] * 24.0 + c[5] * (60.0 * t)) * t;
        let snap = c[4] * 24.0 + c[5] * (120.0 * t);
        if t >= self.t {
            return RefSample::rest(pos);
        }
        RefSample {
            pos,
            vel,
            acc,
            jerk,
            snap,
        }
    }

    fn duration(&self) -> f64 {
        self.t
    }

    fn crackle(&self, t: f64) -> Vector3<f64> {
        if (0.0..self.t).contains(&t) {
            self.c[5] * 120.0
        } else {
            Vector3::zeros()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::ClosedLoop;
    use crate::config::Disturbance;
    use crate::trajectory::{Path, Profile};

    fn ideal() -> Config {
        Config {
            disturbance: Disturbance::Ideal,
            ..Config::default()
        }
    }

    /// The RMS (N) of the drives' forces (the simulated winches' tensions,
    /// lagged 5 ms, no friction) less the planned cable forces, and of the
    /// planned forces' change over the lag, `τ ḟ`, while `flat` follows the
    /// built-in cell's first min_time pick on the `sensors` plant without
    /// its noise (the measurement delay kept), leading the lag or not.
    fn drive_force_error(lead: bool) -> (f64, f64) {
        drive_force_error_led(lead.then_some(0.005))
    }

    /// [`drive_force_error`] with the law leading the lag by `lead` s
    /// (`None`: not at all).
    fn drive_force_error_led(lead: Option<f64>) -> (f64, f64) {
        let mut cfg = Config {
            controller: ControllerKind::Flat,
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        cfg.sensors.tracker_sigma_m = 0.0;
        cfg.sensors.cable_sigma_m = 0.0;
        let leg = &crate::experiments::min_time::pickplace_legs(&cfg)[0];
        let path = crate::experiments::min_time::plan_leg(&cfg, leg)
            .unwrap()
            .path(Vector3::from(leg.from), Vector3::from(leg.to))
            .unwrap();
        let check = crate::planning::planner::SampleCheck::new(&cfg);
        let planned = |t: f64| check.check(&path.sample(t)).unwrap();
        let mut ctrl = Controller::new(&cfg).unwrap();
        let tau = cfg.sensors.force_lag_s;
        assert_eq!(ctrl.law.lead, tau);
        ctrl.law.lead = lead.unwrap_or(0.0);
        let mut cl = ClosedLoop::with_controller(&cfg, ctrl).unwrap();
        cl.run_until(0.3, |_| {}).unwrap();
        cl.controller.start_motion(Box::new(path.clone()));
        let (dt, h) = (cfg.dt(), 1e-5);
        let (mut err, mut rate, mut n) = (0.0, 0.0, 0.0);
        let mut t = 0.0;
        while t < path.duration() {
            cl.step().unwrap();
            t += dt;
            err += (cl.plant.truth().tensions - planned(t)).norm_squared();
            rate += ((planned(t + h) - planned(t - h)) * (tau / (2.0 * h))).norm_squared();
            n += 1.0;
        }
        ((err / n).sqrt(), (rate / n).sqrt())
    }

    /// `flat` commands the planned cable forces `f` and their rate over the
    /// drives' lag `τ` (5 ms), `f + τ ḟ`: the lagging drives then give the
    /// planned forces within a third of what they miss by without the lead,
    /// which is most of `τ ḟ` (what the feedback does not make up). The
    /// half period a held command lags is little of what is left
    /// (`the_held_lead_takes_the_half_period_off_the_drives_error`).
    #[test]
    fn the_flat_law_leads_the_drives_lag() {
        let (with, rate) = drive_force_error(true);
        let (without, _) = drive_force_error(false);
        assert!(
            without > 0.5 * rate && with < 0.4 * without,
            "with the lead {with} N, without {without} N, τ ḟ {rate} N"
        );
    }

    /// Under a command held over the period `h`, a drive of lag `τ`
    /// commanded `F0 + τ_h Ḟ` (`lead_hold`) ends the period at the planned
    /// `F0 + h Ḟ`, to rounding; commanded `F0 + τ Ḟ` it ends short by about
    /// `h Ḟ · h / 2τ`.
    #[test]
    fn the_held_lead_reaches_the_planned_force_at_the_periods_end() {
        let (tau, h, f0, rate): (f64, f64, f64, f64) = (0.005, 0.001, 3.0, 40.0);
        let after = |u: f64| u + (f0 - u) * (-h / tau).exp();
        let held = law::lead_of(tau, h, true);
        assert!((held - (tau + h / 2.0)).abs() < 0.02 * h, "{held}");
        assert!((after(f0 + held * rate) - (f0 + h * rate)).abs() < 1e-12);
        let short = f0 + h * rate - after(f0 + tau * rate);
        assert!(
            (short - h * rate * h / (2.0 * tau)).abs() < 0.1 * short,
            "{short}"
        );
        assert_eq!(law::lead_of(tau, h, false), tau);
        assert_eq!(law::lead_of(0.0, h, true), 0.0);
    }

    /// `flat` leading the lag for the held command (`lead_hold`) gives the
    /// planned forces closer than leading it by `τ` (31.8 against
    /// 33.7 mN RMS): what either leaves is mostly the feedback's.
    #[test]
    fn the_held_lead_takes_the_half_period_off_the_drives_error() {
        let (plain, _) = drive_force_error_led(Some(0.005));
        let (held, _) = drive_force_error_led(Some(law::lead_of(0.005, 1e-3, true)));
        assert!(held < 0.97 * plain, "held {held} N, plain {plain} N");
    }

    /// The vertical dither's cable forces pull the connection point
    /// straight up and down (no horizontal net force at all, where the
    /// turning dither's is as large as its vertical one), the largest at
    /// the amplitude; near a pulley, where a cable would get less than a
    /// third of the largest, there is none.
    #[test]
    fn the_vertical_dither_has_no_horizontal_force() {
        let cfg = Config::default();
        let geometry = cfg.geometry();
        let unit = geometry.unit_matrix(&cfg.start_connection_point());
        let g = law::vertical_dither(&unit).unwrap();
        assert!((g.max() - 1.0).abs() < 1e-12 && g.min() > 1.0 / 3.0, "{g}");
        let f = unit * g;
        assert!(f.xy().norm() < 1e-12 * f.z.abs() && f.z > 0.5, "{f}");
        let turning = unit * Vector3::new(1.0, -0.5, -0.5);
        assert!(turning.xy().norm() > 0.5, "{turning}");
        // Under pulley 0: its cable holds nearly all the weight.
        let p = cfg.pulley_vectors()[0];
        let under = Vector3::new(0.9 * p.x, 0.9 * p.y, cfg.start_connection_point().z);
        assert_eq!(law::vertical_dither(&geometry.unit_matrix(&under)), None);
    }

    /// The pendulum's swing (RMS of the true angles) while `flat` holds
    /// the realistic robot at its start, 0.5 to 2.5 s, with the dither
    /// (8 × the static friction, 20 Hz) turning or vertical.
    fn swing_at_rest(vertical: bool) -> f64 {
        let mut cfg = Config {
            controller: ControllerKind::Flat,
            ..Config::default()
        };
        cfg.gains = Gains {
            dither: 8.0,
            dither_vertical: vertical,
            ..Gains::default_for(ControllerKind::Flat)
        };
        let mut cl = ClosedLoop::new(&cfg).unwrap();
        cl.run_until(0.5, |_| {}).unwrap();
        let (mut sum, mut n) = (0.0, 0.0);
        cl.run_until(2.5, |t| {
            sum += t.angles[0].powi(2) + t.angles[1].powi(2);
            n += 1.0;
        })
        .unwrap();
        (sum / n).sqrt()
    }

    /// The vertical dither breaks the winches away without shaking the
    /// pendulum: at rest its swing is a fraction of the turning dither's.
    #[test]
    fn the_vertical_dither_leaves_the_pendulum_still() {
        let (turning, vertical) = (swing_at_rest(false), swing_at_rest(true));
        assert!(
            vertical < 0.5 * turning && turning > 1e-5,
            "turning {turning} rad, vertical {vertical} rad"
        );
    }

    #[test]
    fn a_brake_from_a_fast_leg_ends_within_the_leg() {
        // 1 m/s along x with 0.3 m of the leg left: at 0.5 m/s² the stop
        // would take 4 s and 2 m; within the leg it ends by its end.
        let now = RefSample {
            pos: Vector3::zeros(),
            vel: Vector3::new(1.0, 0.0, 0.0),
            acc: Vector3::new(0.5, 0.0, 0.0),
            jerk: Vector3::zeros(),
            snap: Vector3::zeros(),
        };
        let free = Brake::new(&now, 0.5);
        assert!(free.sample(free.duration()).pos.x > 2.0);
        let b = Brake::within(&now, 0.5, Some(Vector3::new(0.3, 0.01, 0.0)));
        let end = b.sample(b.duration());
        assert!((end.pos.x - 0.3).abs() < 1e-9, "{:?}", end.pos);
        assert_eq!(end.vel, Vector3::zeros());
        // The end behind (a motion turning back) or far ahead: the stop
        // at a_max as before.
        for ahead in [Vector3::new(-0.3, 0.0, 0.0), Vector3::new(5.0, 0.0, 0.0)] {
            let b = Brake::within(&now, 0.5, Some(ahead));
            assert_eq!(b.duration(), free.duration());
        }
        // Never shorter than 0.2 s.
        let b = Brake::within(&now, 0.5, Some(Vector3::new(1e-4, 0.0, 0.0)));
        assert!((b.duration() - 0.2).abs() < 1e-12);
    }

    #[test]
    fn brake_continues_the_reference_smoothly_and_ends_at_rest() {
        let mut now = RefSample::rest(Vector3::new(0.1, 0.0, 0.7));
        now.vel = Vector3::new(0.2, -0.1, 0.0);
        now.acc = Vector3::new(0.3, 0.0, 0.05);
        let b = Brake::new(&now, 0.5);
        let s0 = b.sample(0.0);
        assert!((s0.pos - now.pos).norm() < 1e-15);
        assert!((s0.vel - now.vel).norm() < 1e-12);
        assert!((s0.acc - now.acc).norm() < 1e-12);
        let end = b.sample(b.duration() - 1e-9);
        assert!(end.vel.norm() < 1e-6 && end.acc.norm() < 1e-5, "{end:?}");
        assert_eq!(b.sample(b.duration() + 1.0).vel, Vector3::zeros());
        // It keeps going the way it went: no reversal along the velocity.
        let d = b.sample(b.duration()).pos - now.pos;
        assert!(d.dot(&now.vel) > 0.0);
    }

    /// The largest change of a cable force from one period to the next
    /// around a gains change in the middle of a move.
    fn force_step_at_gains_change() -> f64 {
        let cfg = ideal();
        let mut cl = ClosedLoop::new(&cfg).unwrap();
        let s = cfg.start_reflector();
        let path =
            Path::rest_to_rest(s, s + Vector3::new(0.3, 0.0, 0.0), 1.5, Profile::Cubic).unwrap();
        cl.controller.start_motion(Box::new(path));
        let mut last = Vector3::zeros();
        for _ in 0..700 {
            last = Vector3::from(cl.step().unwrap().forces);
        }
        let mut g = cl.controller.gains().clone();
        g.position.poles = [-20.0, -16.0];
        g.damping.q_reflector = [2e3; 3];
        cl.controller.set_gains(g.clone()).unwrap();
        let next = Vector3::from(cl.step().unwrap().forces);
        assert_eq!(cl.controller.gains(), &g);
        (next - last).amax()
    }

    #[test]
    fn a_gains_change_does_not_step_the_cable_forces() {
        let step = force_step_at_gains_change();
        // One period's change along the move (a few mN), not a jump.
        assert!(step < 0.01, "step of {step} N");
    }

    #[test]
    fn the_controller_switches_only_at_rest() {
        let cfg = ideal();
        let mut c = Controller::new(&cfg).unwrap();
        let s = cfg.start_reflector();
        let path =
            Path::rest_to_rest(s, s + Vector3::new(0.1, 0.0, 0.0), 1.0, Profile::Cubic).unwrap();
        c.start_motion(Box::new(path));
        let flat = Gains::default_for(ControllerKind::Flat);
        let err = c.set_gains(flat.clone()).unwrap_err();
        assert_eq!(err.field, "controller");
        assert_eq!(c.kind(), ControllerKind::ElLqr);
        c.hold_at(s);
        c.set_gains(flat).unwrap();
        assert_eq!(c.kind(), ControllerKind::Flat);
    }

    #[test]
    fn unstable_gains_are_refused_and_the_old_ones_stay() {
        let mut c = Controller::new(&ideal()).unwrap();
        let before = c.gains().clone();
        let mut g = before.clone();
        g.integral = 1e5; // beyond a1·a0: the position loop itself is unstable
        assert!(c.set_gains(g).is_err());
        assert_eq!(c.gains(), &before);
    }

    /// The paper's lumped `D(x)` mass, wrong by 10x in the model, is found
    /// at rest from the cable forces within a second, and a gains change
    /// keeps the estimate.
    #[test]
    fn the_whole_mass_is_found_at_rest_and_kept_across_a_gains_change() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let model = crate::experiments::scenario::varied_model(
            &cfg,
            crate::experiments::scenario::MassVariation::M1InD,
            0.1,
        );
        let ctrl = Controller::with_model(&cfg, cfg.gains.clone(), model).unwrap();
        assert_eq!(ctrl.position_mass(), 0.25);
        let mut cl = ClosedLoop::with_controller(&cfg, ctrl).unwrap();
        cl.run_until(1.0, |_| {}).unwrap();
        let (whole, _) = cl.controller.mass_estimate().unwrap();
        assert!((whole - 0.7).abs() < 0.01, "{whole}");
        assert_eq!(cl.controller.position_mass(), whole);
        let mut g = cl.controller.gains().clone();
        g.position.poles = [-12.0, -12.0];
        cl.controller.set_gains(g.clone()).unwrap();
        assert_eq!(cl.controller.mass_estimate().unwrap().0, whole);
        // Off: back to the model's mass.
        g.mass_adaptation_s = 0.0;
        cl.controller.set_gains(g).unwrap();
        assert_eq!(cl.controller.mass_estimate(), None);
        assert_eq!(cl.controller.position_mass(), 0.25);
    }

    /// A measurement 20 periods after the last (the loop held up while the
    /// plant ran on, the drives holding the last command) told as such is
    /// predicted over them: the connection point's velocity stays the
    /// plant's; taken for one period's, it came out several times too
    /// high. Half a second into the built-in cell's first least-time pick.
    #[test]
    fn periods_lost_are_predicted_over() {
        let cfg = ideal();
        let leg = &crate::experiments::min_time::pickplace_legs(&cfg)[0];
        let path = crate::experiments::min_time::plan_leg(&cfg, leg)
            .unwrap()
            .path(Vector3::from(leg.from), Vector3::from(leg.to))
            .unwrap();
        let run = || {
            let mut cl = ClosedLoop::new(&cfg).unwrap();
            cl.run_until(0.3, |_| {}).unwrap();
            cl.controller.start_motion(Box::new(path.clone()));
            for _ in 0..500 {
                cl.step().unwrap();
            }
            for _ in 0..19 {
                cl.plant.step();
            }
            cl
        };
        let (mut told, mut untold) = (run(), run());
        let was = told.plant.pose().connection_point;
        let mut ahead = run();
        ahead.plant.step();
        let truth = (ahead.plant.pose().connection_point - was) / cfg.dt();
        told.controller.periods_lost(19);
        let m = told.plant.measure();
        let v = |o: ControlOutput| o.estimate.connection_point_velocity;
        let (a, b) = (
            v(told.controller.update(&m).unwrap()),
            v(untold.controller.update(&m).unwrap()),
        );
        assert!(truth.norm() > 0.3, "{truth:?}");
        let (ea, eb) = ((a - truth).norm(), (b - truth).norm());
        assert!(ea < 0.05 * truth.norm(), "told: {a:?} against {truth:?}");
        assert!(eb > 2.0 * truth.norm(), "untold: {b:?} against {truth:?}");
    }

    /// A grip moves the model's mass at once in the law and in the online
    /// estimate; the release moves it back; with the estimate off, the law's
    /// D(x) mass moves alike.
    #[test]
    fn a_carried_payload_changes_the_model_mass_at_once() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let mut cl = ClosedLoop::new(&cfg).unwrap();
        cl.run_until(0.5, |_| {}).unwrap();
        let (whole, m2) = cl.controller.mass_estimate().unwrap();
        cl.controller.carry(0.4);
        assert_eq!(cl.controller.carried(), 0.4);
        let (w, r) = cl.controller.mass_estimate().unwrap();
        assert!((w - whole - 0.4).abs() < 1e-12 && (r - m2 - 0.4).abs() < 1e-12);
        cl.controller.carry(0.0);
        let (w, r) = cl.controller.mass_estimate().unwrap();
        assert!((w - whole).abs() < 1e-12 && (r - m2).abs() < 1e-12);
        let mut g = cfg.gains.clone();
        g.mass_adaptation_s = 0.0;
        let mut ctrl = Controller::with_model(&cfg, g, ModelParams::nominal(&cfg)).unwrap();
        let before = ctrl.position_mass();
        ctrl.carry(0.25);
        assert!((ctrl.position_mass() - before - 0.25).abs() < 1e-12);
        assert_eq!(ctrl.model().damping_m2, cfg.m2 + 0.25);
    }
}
