//! The plant interface of the control loop (after ros2_control's hardware
//! components): the loop calls [`Plant::read`], runs the controller, then
//! [`Plant::write`], once per control period. A plant has an explicit
//! lifecycle [`PlantState`] with a fault path.
//!
//! Two plants: [`SimPlantAdapter`] (the simulated robot of `cabletwin-core`,
//! in process; `write` also advances it one control period of simulated time)
//! and [`crate::plant::udp::UdpPlant`] (hardware, or `cabletwin emulate`, over
//! the protocol of [`crate::plant::protocol`]).

pub mod auth;
pub mod crash;
pub mod emulate;
pub mod link;
pub mod protocol;
pub mod safe;
pub mod udp;

use crate::model::{Action, ActionError, Measurement, SimPlant};
use cabletwin_core::config::ValidConfig;
use cabletwin_core::faults::{FaultError, SensorFault};
pub use cabletwin_core::sim::Truth;
use nalgebra::Vector3;
use thiserror::Error;

/// Lifecycle state of a plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantState {
    /// Configured, but no measurement has arrived yet.
    Inactive,
    /// Measurements arrive; commands are applied.
    Active,
    /// The plant went silent or sent bad data; see the last [`PlantError`].
    Fault,
    /// Shut down; no more reads or writes.
    Finalized,
}

/// Which kind of plant (the `plant` field of `GET /api/health`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// In-process simulation.
    Sim,
    /// Hardware (or the emulator) over UDP.
    Udp,
}

/// Why a read gave no measurement.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlantError {
    /// No measurement has arrived yet (and the watchdog has not run out).
    #[error("no measurement yet")]
    NotReady,
    /// No valid sensor frame for `periods` control periods.
    #[error("no valid sensor frame for {periods} control periods")]
    Silent {
        /// Periods without a valid frame.
        periods: u32,
    },
    /// A frame decoded but holds an impossible value.
    #[error("impossible measurement in {field}")]
    BadData {
        /// Which field.
        field: &'static str,
    },
    /// The simulated cell crashed ([`crash::Crash`]) and stands there.
    #[error("the simulated cell {0}")]
    Crashed(crash::Crash),
}

/// What the gripper did (core's type: the stage engine takes it as the
/// gripper's answer).
pub use cabletwin_core::payload::Gripped;

/// A plant the control loop drives. Implementations do not block and do not
/// allocate in `read` or `write`.
pub trait Plant: Send {
    /// Sim or UDP.
    fn kind(&self) -> PlantKind;
    /// Current lifecycle state.
    fn state(&self) -> PlantState;
    /// The newest measurement (called once per control period).
    fn read(&mut self) -> Result<Measurement, PlantError>;
    /// Commands cable forces, N (called once per control period, after `read`).
    fn write(&mut self, forces: [f64; 3]);
    /// No command this period, in its place (the server in fault): the
    /// plant makes its safe reaction ([`crate::plant::safe`]). Over the
    /// link that is sending no command the plant would apply (its command
    /// timeout runs out; hellos only while the session is not agreed); the
    /// simulated plant's drives carry it out themselves.
    fn release(&mut self) {}
    /// Ground truth, where the plant knows it (a simulated one; none on
    /// hardware).
    fn truth(&self) -> Option<Truth> {
        None
    }
    /// Whether the plant answers again after a fault (for `POST /api/recover`).
    fn answering(&self) -> bool {
        self.state() == PlantState::Active
    }
    /// Leaves `Fault` for `Active` when the plant answers again.
    fn reset_fault(&mut self) -> bool;
    /// Shuts down.
    fn finalize(&mut self) {}
    /// Asks the gripper to grip (the payload resting within `radius` of the
    /// reflector; `prefer`: the one the goal was planned for, if in reach)
    /// or release. The answer comes from [`Plant::gripper_done`], at once
    /// on the simulated plant, some periods later over the link. Called on
    /// an event (a settled goal stage), never in a steady tick.
    fn gripper_request(
        &mut self,
        action: Action,
        radius: f64,
        prefer: Option<usize>,
    ) -> Result<(), ActionError> {
        let _ = (action, radius, prefer);
        Err(ActionError::NoGripper)
    }
    /// The outcome of the standing gripper request, once there is one.
    fn gripper_done(&mut self) -> Option<Result<Gripped, ActionError>> {
        None
    }
    /// Withdraws the standing gripper request (its goal timed out, was
    /// canceled or stopped, or the server is in fault): the command frames
    /// stop carrying it, so a slow plant does not grip or release later on
    /// its own. An answer the plant had already sent is still taken by
    /// [`Plant::gripper_done`] (the sensor frames say what the gripper holds
    /// either way). The simulated gripper answers at once: nothing stands.
    fn gripper_withdraw(&mut self) {}
    /// The link's counters, for a plant behind one.
    fn link_stats(&self) -> Option<crate::plant::udp::LinkStats> {
        None
    }
    /// Found by the last `read`: commands sent that never acted (lost, or
    /// overtaken by a newer one on the link), the drives holding an older
    /// one meanwhile: the forces they owed, those commands' less the held
    /// one's, summed over their periods (N). The simulated plant applies
    /// every command.
    fn missed_command(&self) -> Option<[f64; 3]> {
        None
    }
    /// Whether the loop should move its phase against the plant's, and by
    /// what share of a period: asked about once a second (never in a
    /// steady tick), `on_time` where the loop kept every deadline since
    /// the last call. A plant behind a link, whose frames reach the loop at
    /// the instant it reads them (by turns just before and just after: two
    /// in one period, none in the next) or whose drives take the commands
    /// at the instant they arrive (some never act), says so; the loop's
    /// next deadline then comes that much later, once, and the plant's
    /// frames fall mid-period. `None`: keep the phase (the simulated plant
    /// steps with the loop).
    fn phase_shift(&mut self, on_time: bool) -> Option<f64> {
        let _ = on_time;
        None
    }
    /// The plant's own clock at the readings the last `read` returned, s,
    /// where it keeps one apart from the loop's (a link's frames carry
    /// it): a plant that ran a period more or less than the loop (one
    /// skipped on either side, two frames in one period) moved by its own
    /// clock, so what is fitted to its motion (a calibration's swings,
    /// whose period gives the rod) is timed by it. `None`: the loop's
    /// clock is the plant's (the simulated plant steps once a tick).
    fn readings_time(&self) -> Option<f64> {
        None
    }
    /// The readings the last `read` found beside the ones it returned,
    /// older, oldest first, each with the plant's clock at it: frames that
    /// queued while the loop was held up (a late wake-up, a host that took
    /// its CPU), overtaken by the newest. The estimate rests on the newest;
    /// a recording of every period (a calibration's swings and poses) takes
    /// these too, so a late loop leaves no hole in it. Empty for a plant
    /// that steps with the loop.
    fn overtaken(&self) -> &[(f64, Measurement)] {
        &[]
    }
    /// Injects a sensor fault starting `fault.start_s` seconds from now
    /// (simulated plant only); returns its start in the plant's time.
    /// Called on an event (`POST /api/sim/faults`), never in a steady tick.
    fn inject_fault(&mut self, fault: SensorFault) -> Result<f64, FaultError> {
        let _ = fault;
        Err(FaultError {
            field: "sensor",
            message: "faults are injected into the simulated plant only".into(),
        })
    }
    /// The simulated plant becomes the one of `model`'s `[plant]` table
    /// from the next period on (`PATCH /api/sim/plant`: the drift a real
    /// cell has), the robot where it is; `model` is swapped with the one
    /// the plant had, which goes back to the caller to be dropped off the
    /// control thread. Hardware cannot: `model` comes back unchanged as
    /// the error. Called on an event, never in a steady tick.
    fn set_plant(&mut self, model: Box<ValidConfig>) -> Result<Box<ValidConfig>, Box<ValidConfig>> {
        Err(model)
    }
}

/// The in-process simulated robot. `write` applies the forces and advances one
/// control period of simulated time.
pub struct SimPlantAdapter {
    sim: SimPlant,
    /// The simulated drives' safe reaction, when released.
    brakes: crate::plant::safe::Brakes,
    /// The cable lengths when the last period began, m.
    lengths: [f64; 3],
    /// To put a simulation that crashed back at its start on recovery.
    config: ValidConfig,
    /// The plant's pulleys, where its cell crashes ([`crash::Crash`]).
    pulleys: [Vector3<f64>; 3],
    /// Where the cell crashed, once it has: it stands there (told once).
    crash: Option<crash::Crash>,
    state: PlantState,
    /// The outcome of the last gripper request, until collected.
    gripper: Option<Result<Gripped, ActionError>>,
}

impl SimPlantAdapter {
    /// A simulated robot at the configured start pose.
    pub fn new(config: ValidConfig) -> Self {
        let sim = SimPlant::new(&config);
        let lengths: [f64; 3] = sim.truth().cable_lengths.into();
        Self {
            sim,
            brakes: crate::plant::safe::Brakes::holding(lengths),
            lengths,
            pulleys: config.plant().pulley_vectors(),
            crash: None,
            config,
            state: PlantState::Active,
            gripper: None,
        }
    }
}

impl SimPlantAdapter {
    /// One period of the physics, and whether the cell crashed in it: it
    /// then stands there, and the loop's next reading shows it.
    fn step(&mut self) {
        self.sim.step();
        if let Some(c) = crash::Crash::of(&self.sim, &self.pulleys) {
            tracing::error!(
                "the simulated cell {c}: it stands there until a recover puts it back at its start"
            );
            self.crash = Some(c);
        }
    }
}

impl Plant for SimPlantAdapter {
    fn kind(&self) -> PlantKind {
        PlantKind::Sim
    }
    fn state(&self) -> PlantState {
        self.state
    }
    fn read(&mut self) -> Result<Measurement, PlantError> {
        match self.crash {
            Some(c) => Err(PlantError::Crashed(c)),
            None => Ok(self.sim.measure()),
        }
    }
    fn write(&mut self, forces: [f64; 3]) {
        if self.state == PlantState::Active && self.crash.is_none() {
            self.brakes.command();
            self.lengths = self.sim.truth().cable_lengths.into();
            self.sim.apply(&Vector3::from(forces));
            self.step();
        }
    }
    fn release(&mut self) {
        if self.state == PlantState::Finalized {
            return;
        }
        // As the emulator's drives do: a quick stop along the cables'
        // speeds, then the lengths held, over the weight where the cell is.
        let cfg = self.config.plant();
        let dt = self.config.dt();
        let truth = self.sim.truth();
        let now: [f64; 3] = truth.cable_lengths.into();
        let speeds = [0, 1, 2].map(|i| (now[i] - self.lengths[i]) / dt);
        self.brakes.timeout(now, speeds);
        let mass = cfg.total_mass()
            + self
                .sim
                .payloads()
                .held()
                .map_or(0.0, |i| self.sim.payloads().mass(i));
        let weight = cfg
            .geometry()
            .forces_for(
                &truth.connection_point,
                &Vector3::new(0.0, 0.0, mass * cfg.g),
            )
            .map_or([cfg.force_min; 3], Into::into);
        let forces = self
            .brakes
            .forces(now, speeds, weight, dt)
            .unwrap_or(weight);
        // A cell that crashed (the loop ran it off before the fault) is no
        // physics any more: it stands where it crashed until a recover
        // puts it back at its start; the drives' forces stay within
        // their range.
        if self.crash.is_some() {
            return;
        }
        let forces = forces.map(|f| {
            if f.is_finite() {
                f.clamp(cfg.force_min, cfg.force_max)
            } else {
                cfg.force_min
            }
        });
        self.sim.apply(&Vector3::from(forces));
        self.step();
        self.lengths = now;
    }
    fn truth(&self) -> Option<Truth> {
        Some(self.sim.truth())
    }
    fn reset_fault(&mut self) -> bool {
        // A simulated cell that crashed (the loop ran it off before the
        // fault) is put back at rest at its start, without its faults.
        if let Some(c) = self.crash.take() {
            self.sim = SimPlant::new(&self.config);
            self.lengths = self.sim.truth().cable_lengths.into();
            self.brakes = crate::plant::safe::Brakes::holding(self.lengths);
            tracing::warn!("the simulated cell had crashed ({c}): put back at rest at its start");
        }
        self.state = PlantState::Active;
        true
    }
    fn finalize(&mut self) {
        self.state = PlantState::Finalized;
    }
    fn gripper_request(
        &mut self,
        action: Action,
        radius: f64,
        prefer: Option<usize>,
    ) -> Result<(), ActionError> {
        let sim = &mut self.sim;
        self.gripper = Some(match action {
            Action::Grip => sim.grip(radius, prefer).map(|payload| Gripped {
                payload,
                carried_kg: sim.payloads().mass(payload),
                position: Some(sim.truth().reflector.into()),
            }),
            Action::Release => sim.release().map(|payload| Gripped {
                payload,
                carried_kg: 0.0,
                position: Some(sim.payloads().rest(payload).into()),
            }),
        });
        Ok(())
    }
    fn gripper_done(&mut self) -> Option<Result<Gripped, ActionError>> {
        self.gripper.take()
    }
    fn set_plant(
        &mut self,
        mut model: Box<ValidConfig>,
    ) -> Result<Box<ValidConfig>, Box<ValidConfig>> {
        self.sim.set_body(&model.plant());
        // Kept for the safe reaction's weight and a recover's restart.
        std::mem::swap(&mut self.config, &mut *model);
        Ok(model)
    }
    fn inject_fault(&mut self, fault: SensorFault) -> Result<f64, FaultError> {
        let start_s = self.sim.truth().time + fault.start_s;
        self.sim
            .inject(SensorFault { start_s, ..fault })
            .map(|_| start_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Run off (50 N on one cable), the in-process cell crashes, says so
    /// at its next reading, stands there whatever it is commanded, and a
    /// recover puts it back at rest at its start.
    #[test]
    fn a_crashed_simulated_cell_stands_and_a_recover_puts_it_back() {
        let config = cabletwin_core::config::Config::default()
            .validated()
            .unwrap();
        let start = SimPlant::new(&config).truth().connection_point;
        let mut plant = SimPlantAdapter::new(config);
        let crash = (0..3000).find_map(|_| {
            plant.write([50.0, 1.0, 1.0]);
            plant.read().err()
        });
        let Some(PlantError::Crashed(c)) = crash else {
            panic!("no crash within 3 s: {crash:?}");
        };
        assert_ne!(c, crash::Crash::NotFinite);
        let there = plant.truth().unwrap();
        plant.write([1.0, 50.0, 1.0]);
        plant.release();
        assert_eq!(
            plant.truth().unwrap().connection_point,
            there.connection_point
        );
        assert!(matches!(plant.read(), Err(PlantError::Crashed(_))));
        assert!(plant.reset_fault());
        assert!(plant.read().is_ok());
        assert_eq!(plant.truth().unwrap().connection_point, start);
    }
}
