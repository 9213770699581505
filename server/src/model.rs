//! The server's door into `cabletwin-core`: the one module that names
//! core's config, gains, controller, planner, stage engine and simulated
//! plant for the rest of the server, and the design calls the services
//! make off the control thread (a goal as it is planned for the
//! controller of a set of gains, its run on the stage engine, gains
//! designed and checked with every payload, the LQR report). Planning has
//! one entry: [`GoalSpec::plan`]. The control loop's controller block is
//! [`crate::pilot::Pilot`].

pub use cabletwin_core::calibration::still::RawSample;
pub use cabletwin_core::config::gains::{Gains, GainsError};
pub use cabletwin_core::config::ControllerKind;
pub use cabletwin_core::config::{Config, ConfigError, Timing};
pub use cabletwin_core::control::design::{Design, ModelParams};
pub use cabletwin_core::control::{ControlError, ControlOutput, Controller};
pub use cabletwin_core::estimator::{Estimate, ModelFidelity, ModelResidual, Reading};
pub use cabletwin_core::payload::Placement;
pub use cabletwin_core::payload::{Action, ActionError, Layout};
pub use cabletwin_core::planning::planner::{stages_hold, Frame, GoalError, GoalSpec, Stage};
pub use cabletwin_core::planning::settle::{dwell_s, Settle, MIN_DWELL_S};
pub use cabletwin_core::planning::stages::{
    AbortReason, Acted, Answer, Arrival, GoalRun, Input, Outcome, Phase, Step, Task,
};
pub use cabletwin_core::sensors::Measurement;
pub use cabletwin_core::sim::SimPlant;
pub use cabletwin_core::trajectory::{Leg, Path, Reference};

use nalgebra::DMatrix;
use serde::Serialize;

/// The reference profile of the controller a set of gains selects.
pub fn profile_of(gains: &Gains) -> cabletwin_core::trajectory::Profile {
    gains.controller.profile()
}

/// The goal of `legs` (with their gripper `actions`, in `frame`) as it is
/// planned for the controller of `gains`.
pub fn goal_spec(
    gains: &Gains,
    legs: Vec<Leg>,
    actions: Vec<Option<Action>>,
    frame: Frame,
) -> GoalSpec {
    GoalSpec {
        legs,
        actions,
        frame,
        profile: profile_of(gains),
        timing: None,
        stop_each_leg: false,
    }
}

/// The run of a goal's `stages` on core's stage engine, each stage settled
/// by `settle` (for half a pendulum period of the robot of `cfg`).
pub fn goal_run(cfg: &Config, stages: Vec<Stage>, settle: Settle) -> GoalRun {
    GoalRun::new(stages, Arrival::Settle(settle, dwell_s(cfg.l, cfg.g)))
}

/// Validates gains against the robot's physical bounds
/// ([`Config::check_gains`]: the one check of every gains change), designs
/// them for the robot of `cfg` (off the control thread), and checks the
/// coupled loop with them carrying each payload of the cell (a payload is
/// gripped without a new design).
pub fn design(cfg: &Config, gains: &Gains) -> Result<Design, GainsError> {
    cfg.check_gains(gains)?;
    let d = Design::new(gains, &ModelParams::nominal(cfg))?;
    check_cell(cfg, gains, &d)?;
    Ok(d)
}

/// Checks the coupled loop of design `d` (of `gains`) carrying each payload
/// of the cell of `cfg`; the error names the payload.
pub fn check_cell(cfg: &Config, gains: &Gains, d: &Design) -> Result<(), GainsError> {
    let model = ModelParams::nominal(cfg);
    for p in cfg.effective_payloads() {
        d.check_carrying(gains, &model, p.mass).map_err(|e| {
            GainsError::new(&e.field, format!("payload {:?}: {}", p.name, e.message))
        })?;
    }
    Ok(())
}

/// The matrices of `GET /api/gains/lqr`.
#[derive(Debug, Clone, Serialize)]
#[allow(non_snake_case)]
pub struct LqrReport {
    /// Plant linearized at the hanging equilibrium (eq. 42-44), 10×10.
    pub A: Vec<Vec<f64>>,
    /// Its input matrix, 10×3.
    pub B: Vec<Vec<f64>>,
    /// The model the LQR is solved on, 10×10.
    pub design_A: Vec<Vec<f64>>,
    /// Its input matrix, 10×3.
    pub design_B: Vec<Vec<f64>>,
    /// State weights, 10×10.
    pub Q: Vec<Vec<f64>>,
    /// Input weights, 3×3.
    pub R: Vec<Vec<f64>>,
    /// The Riccati solution's gain, 3×10 (`u_p = -K x_p`).
    pub K: Vec<Vec<f64>>,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// The LQR report of a design.
pub fn lqr_report(d: &Design) -> LqrReport {
    LqrReport {
        A: rows(&d.a),
        B: rows(&d.b),
        design_A: rows(&d.design_a),
        design_B: rows(&d.design_b),
        Q: rows(&d.q),
        R: rows(&d.r),
        K: rows(&d.k),
    }
}
