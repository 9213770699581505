//! The controller glue: the one module that names `cabletwin-core`'s
//! controller, planner, gains and simulated plant (today partly the stand-ins
//! of `placeholder.rs`, see there), and the reference sequencing the control
//! loop drives: hold a set point, follow a planned path, or come to rest
//! smoothly from wherever the reference is.
//!
//! [`Pilot`] is one block: input the measurement of a period; state the
//! controller and the reference motion; output the cable forces. No
//! allocation per tick.

pub use crate::placeholder::{
    lqr_report, plan, ControlOutput, Estimate, Gains, GainsError, GoalFrame, LqrReport,
    Measurement, Plan, PlanError, SimPlant,
};
pub use cabletwin_core::config::{Config, ConfigError};

use crate::placeholder::Controller;
use nalgebra::Vector3;

/// What the reference does.
#[derive(Debug, Clone, PartialEq)]
enum Motion {
    /// Hold the current reference.
    Hold,
    /// Follow `plan`, started at time `t0`.
    Follow { plan: Plan, t0: f64 },
    /// Decelerate from `p0`, `v0` at constant rate to rest over `span`, from `t0`.
    Stop {
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        t0: f64,
        span: f64,
    },
}

/// The controller with its reference motion.
pub struct Pilot {
    controller: Controller,
    motion: Motion,
    time: f64,
    dt: f64,
    a_max: f64,
}

impl Pilot {
    /// At rest at the configured start, with `gains`.
    pub fn new(cfg: &Config, gains: &Gains) -> Self {
        Self {
            controller: Controller::new(cfg, gains),
            motion: Motion::Hold,
            time: 0.0,
            dt: cfg.dt(),
            a_max: cfg.limits.a_max,
        }
    }

    /// Time of the next tick, s (ticks × period).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// One control period: advance the reference, run the controller.
    pub fn tick(&mut self, m: &Measurement) -> ControlOutput {
        let r = match &self.motion {
            Motion::Hold => {
                let (p, _, _) = self.controller.reference();
                (p, Vector3::zeros(), Vector3::zeros())
            }
            Motion::Follow { plan, t0 } => plan.sample(self.time - t0),
            Motion::Stop { p0, v0, t0, span } => {
                let t = (self.time - t0).clamp(0.0, *span);
                let s = t / span;
                (
                    p0 + v0 * (*span) * (s - 0.5 * s * s),
                    v0 * (1.0 - s),
                    if s < 1.0 {
                        -v0 / *span
                    } else {
                        Vector3::zeros()
                    },
                )
            }
        };
        self.controller.set_reference(r);
        let out = self.controller.update(m);
        self.time += self.dt;
        out
    }

    /// Advances time without running the controller (no measurement this period).
    pub fn idle(&mut self) {
        self.time += self.dt;
    }

    /// Starts following `plan` now.
    pub fn follow(&mut self, plan: Plan) {
        self.motion = Motion::Follow {
            plan,
            t0: self.time,
        };
    }

    /// Brings the reference to rest smoothly from its current position and velocity.
    pub fn stop(&mut self) {
        let (p0, v0, _) = self.controller.reference();
        let speed = v0.norm();
        // Constant deceleration at half the planner's acceleration limit.
        let span = (2.0 * speed / self.a_max.max(1e-6)).max(self.dt);
        self.motion = Motion::Stop {
            p0,
            v0,
            t0: self.time,
            span,
        };
    }

    /// Holds the reference where it is now.
    pub fn hold(&mut self) {
        let (p, _, _) = self.controller.reference();
        self.controller
            .set_reference((p, Vector3::zeros(), Vector3::zeros()));
        self.motion = Motion::Hold;
    }

    /// Whether the reference has reached the end of its motion (at rest).
    pub fn motion_done(&self) -> bool {
        match &self.motion {
            Motion::Hold => true,
            Motion::Follow { plan, t0 } => self.time - t0 >= plan.duration(),
            Motion::Stop { t0, span, .. } => self.time - t0 >= *span,
        }
    }

    /// The reflector reference now (position).
    pub fn reference(&self) -> Vector3<f64> {
        self.controller.reference().0
    }

    /// The estimate of the last tick.
    pub fn estimate(&self) -> Estimate {
        self.controller.estimate()
    }

    /// Re-initializes from a measurement and holds there (after a fault).
    pub fn reset(&mut self, m: &Measurement) {
        self.controller.reset(m);
        self.motion = Motion::Hold;
    }

    /// Static forces that hold the estimated pose: the safe hold.
    pub fn hold_forces(&self) -> [f64; 3] {
        self.controller.hold_forces().into()
    }

    /// Applies validated gains at the next tick.
    pub fn set_gains(&mut self, gains: &Gains) {
        self.controller.set_gains(gains);
    }
}
