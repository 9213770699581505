//! The control loop's controller block.
//!
//! [`Pilot`] is one block for the control loop: input the measurement of a
//! period; state core's [`Controller`] (estimator, reference, law) and the
//! last estimate; output the cable forces. It also answers what the loop's
//! goal bookkeeping needs (is the reference still moving, where is it, where
//! is the reflector). No allocation per tick; starting a goal allocates once
//! (core's `shape` boxes the reference). What it names of `cabletwin-core`
//! comes through [`crate::model`].

use cabletwin_core::sensors::Validity;
use nalgebra::Vector3;

use crate::model::{
    Config, ControlError, ControlOutput, Controller, Design, Estimate, Gains, GainsError,
    Measurement, ModelFidelity, ModelParams, ModelResidual, Path, Reading,
};

/// Core's controller with what the control loop keeps beside it: the last
/// estimate and the model's fidelity (core's [`ModelFidelity`], fed each
/// period from the estimate).
pub struct Pilot {
    cfg: Config,
    controller: Controller,
    estimate: Estimate,
    fidelity: ModelFidelity,
    time: f64,
    /// At the start and after a restart: hold where the first estimate
    /// finds the cell (the reflector's rest point under the connection point).
    rehold: bool,
}

/// Why the pilot could not be built.
pub type PilotError = ControlError;

impl Pilot {
    /// The controller of `cfg` with `gains`, at rest at the configured start.
    pub fn new(cfg: &Config, gains: &Gains) -> Result<Self, PilotError> {
        let controller = Controller::with_model(cfg, gains.clone(), ModelParams::nominal(cfg))?;
        let estimate = Estimate {
            connection_point: cfg.start_connection_point(),
            connection_point_velocity: Vector3::zeros(),
            reflector: cfg.start_reflector(),
            reflector_velocity: Vector3::zeros(),
            theta: 0.0,
            phi: 0.0,
            theta_dot: 0.0,
            phi_dot: 0.0,
        };
        Ok(Self {
            cfg: cfg.clone(),
            controller,
            estimate,
            fidelity: ModelFidelity::new(cfg.pulley_vectors(), cfg.tracker_vectors(), cfg.l, cfg.g),
            time: 0.0,
            // Hold where the first fix finds the reflector: a plant that
            // braked after a server died is taken over where it stands.
            rehold: true,
        })
    }

    /// Time of the next tick, s (ticks × period; runs on in fault, unlike
    /// the controller's own clock).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// One control period. `Ok(None)`: the controller was just restarted and
    /// holds this period (the caller sends the safe hold forces).
    pub fn tick(&mut self, m: &Measurement) -> Result<Option<ControlOutput>, ControlError> {
        self.time += self.cfg.dt();
        if !self.controller.has_fix() && !m.valid.all() {
            // The first fix needs every reading: hold until a period has them.
            self.rehold = true;
            return Ok(None);
        }
        let out = self.controller.update(m)?;
        self.estimate = out.estimate;
        let degraded = self.controller.sensor_health().degraded;
        let reading = Reading::of(degraded, m.valid != Validity::NONE);
        self.fidelity
            .update(self.time, self.cfg.dt(), &out.estimate, reading);
        if self.rehold {
            self.rehold = false;
            // Where the reflector comes to rest under the connection point
            // (a swing at the first fix is damped about it, not held).
            let below = out.estimate.connection_point - Vector3::new(0.0, 0.0, self.cfg.l);
            self.controller.hold_at(below);
            return Ok(None);
        }
        Ok(Some(out))
    }

    /// The next measurement comes `k` plant periods later than one after
    /// the last ([`Controller::periods_lost`]): the estimator predicts over
    /// them too.
    pub fn periods_lost(&mut self, k: u32) {
        self.controller.periods_lost(k);
    }

    /// Advances time without running the controller (no measurement this period).
    pub fn idle(&mut self) {
        self.time += self.cfg.dt();
    }

    /// Starts following `path` now (shaped as the controller wants it).
    pub fn follow(&mut self, path: Path) {
        let r = self.controller.shape(path);
        self.controller.start_motion(r);
    }

    /// Brings the reference to rest smoothly from where it is now.
    pub fn stop(&mut self) {
        self.controller.brake(self.cfg.limits.a_max);
    }

    /// Holds the reference where it is now.
    pub fn hold(&mut self) {
        let p = self.controller.reference_now().pos;
        self.controller.hold_at(p);
    }

    /// Whether the reference has reached the end of its motion.
    pub fn motion_done(&self) -> bool {
        !self.controller.is_moving()
    }

    /// The reflector reference now.
    pub fn reference(&self) -> Vector3<f64> {
        self.controller.reference_now().pos
    }

    /// The estimate of the last tick.
    pub fn estimate(&self) -> Estimate {
        self.estimate
    }

    /// How well the model fits what the sensors read, over the last second.
    pub fn model_residual(&self) -> ModelResidual {
        self.fidelity.residual()
    }

    /// Which sensors the last estimate rests on.
    pub fn sensor_health(&self) -> cabletwin_core::estimator::SensorHealth {
        self.controller.sensor_health()
    }

    /// The online estimate of the end effector's and the reflector's mass
    /// (kg), where the gains switch it on.
    pub fn mass_estimate(&self) -> Option<(f64, f64)> {
        self.controller.mass_estimate()
    }

    /// The design in use (the LQR of the pendulum damping).
    pub fn design(&self) -> &Design {
        self.controller.design()
    }

    /// The gains in use.
    pub fn gains(&self) -> &Gains {
        self.controller.gains()
    }

    /// A fresh controller for [`Pilot::restart`], built (and its LQR solved)
    /// off the control thread with the gains in use.
    pub fn fresh_controller(cfg: &Config, gains: &Gains) -> Result<Controller, ControlError> {
        Controller::with_model(cfg, gains.clone(), ModelParams::nominal(cfg))
    }

    /// Swaps in `fresh` (after a fault): its estimator starts again from the
    /// next measurement and it holds there. Returns the old controller, to
    /// be dropped off the control thread.
    pub fn restart(&mut self, fresh: Controller) -> Controller {
        self.rehold = true;
        self.fidelity.reset();
        std::mem::replace(&mut self.controller, fresh)
    }

    /// A copy of the controller while it holds at rest (a calibration's
    /// swing replays it); `None` while a motion runs.
    pub fn controller_at_rest(&self) -> Option<Controller> {
        self.controller.at_rest()
    }

    /// Takes over `next`'s model, controller and fidelity test (a
    /// calibration applied: built off the control thread with the new
    /// model), keeping the clock; the new controller's estimator starts
    /// again from the next measurement and it holds there, as after
    /// [`Pilot::restart`]. Returns the pilot it replaced, to be dropped off
    /// the control thread.
    pub fn adopt(&mut self, mut next: Pilot) -> Pilot {
        next.time = self.time;
        next.estimate = self.estimate;
        next.rehold = true;
        std::mem::replace(self, next)
    }

    /// Takes over `next`'s model, controller and fidelity test where the
    /// reference holds (a calibration's model so far, at rest): the
    /// estimator's state is carried over to the new model
    /// ([`Controller::carry_estimate`]; where that is refused it starts
    /// again from the reflector at the reference and the connection point
    /// `l` above it), and it holds there, as core's calibration driver
    /// does. Returns the pilot it replaced, to be dropped off the control
    /// thread.
    pub fn adopt_at_rest(&mut self, mut next: Pilot) -> Pilot {
        let at = self.controller.reference_now().pos;
        next.controller
            .start_at(at + Vector3::new(0.0, 0.0, next.cfg.l), at);
        // Refused (no fix yet): the estimator starts from the next
        // measurement that has every reading.
        let _ = next.controller.carry_estimate(&self.controller);
        next.time = self.time;
        next.estimate = self.estimate;
        next.rehold = false;
        std::mem::replace(self, next)
    }

    /// Static forces that hold the estimated pose, clamped to the limits: the
    /// safe hold. The weight is the online mass estimate's where it runs (a
    /// payload heavier than configured is held, not dropped), else the
    /// configured one.
    pub fn hold_forces(&self) -> [f64; 3] {
        let cfg = &self.cfg;
        let mass = self.controller.mass_estimate().map_or(
            cfg.total_mass() + self.controller.carried(),
            |(whole, _)| whole,
        );
        cfg.geometry()
            .forces_for(
                &self.estimate.connection_point,
                &Vector3::new(0.0, 0.0, mass * cfg.g),
            )
            .unwrap_or(Vector3::repeat(cfg.force_min))
            .map(|f| f.clamp(cfg.force_min, cfg.force_max))
            .into()
    }

    /// The reflector now carries `kg` (0: nothing), gripped or released
    /// this period: the controller's model changes at once.
    pub fn carry(&mut self, kg: f64) {
        self.controller.carry(kg);
        // A payload on its pad pushes the reflector: not a model error.
        self.fidelity.quiet(self.time);
    }

    /// Commands that never acted owed the drives `missed` (N, summed over
    /// their periods): the next command carries it.
    pub fn make_up(&mut self, missed: [f64; 3]) {
        self.controller.make_up(&Vector3::from(missed));
    }

    /// Applies gains designed off the control thread, without a step in the forces.
    pub fn set_gains(&mut self, gains: Gains, design: Design) -> Result<(), GainsError> {
        self.controller.apply_design(gains, design)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cabletwin_core::config::Disturbance;
    use cabletwin_core::sim::SimPlant;

    /// The robot carries 0.5 kg more than its config says: after a second
    /// under control the safe hold carries the real weight.
    #[test]
    fn the_safe_hold_carries_the_estimated_weight() {
        let cfg = Config {
            disturbance: Disturbance::Sensors,
            ..Config::default()
        };
        let heavier = Config {
            m1: cfg.m1 + 0.5,
            ..cfg.clone()
        };
        let mut plant = SimPlant::new(&heavier.clone().validated().unwrap());
        let mut pilot = Pilot::new(&cfg, &cfg.gains).unwrap();
        let weight = |p: &Pilot| {
            let f = Vector3::from(p.hold_forces());
            let u = cfg.geometry().unit_matrix(&p.estimate().connection_point);
            (u * f).z / cfg.g
        };
        assert!((weight(&pilot) - cfg.total_mass()).abs() < 1e-6);
        for _ in 0..1000 {
            let m = plant.measure();
            if let Some(out) = pilot.tick(&m).unwrap() {
                plant.apply(&out.forces);
            }
            plant.step();
        }
        let w = weight(&pilot);
        assert!((w - heavier.total_mass()).abs() < 0.02, "holds {w} kg");
    }
}
