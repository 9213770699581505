//! The closed loop in simulated time: the simulated plant and the
//! controller stepped together one control period at a time, and a goal's
//! stages run on it with the simulated gripper ([`run_goal`], the driver of
//! [`crate::planning::stages::GoalRun`] that the preview and the
//! experiments use; the server's control loop is the other). Figures come
//! from the plant's ground truth.

use nalgebra::Vector3;
use serde::Serialize;

use crate::config::Config;
use crate::control::{ControlError, ControlOutput, Controller};
use crate::payload::{Action, Gripped};
use crate::planning::stages::{Answer, GoalRun, Input, Outcome, Step, Task};
use crate::plant::angles_of;
use crate::sim::SimPlant;

/// Why the closed loop stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoopError {
    /// The controller refused a measurement.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The config describes no possible robot ([`Config::validate`]).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The closed loop left the physically meaningful range (NaN, or the
    /// connection point far outside the robot).
    #[error("the closed loop diverged at t = {time:.3} s")]
    Diverged {
        /// Simulated time of divergence, s.
        time: f64,
    },
}

/// The plant and the controller, stepped together one control period at a time.
pub struct ClosedLoop {
    /// The simulated robot.
    pub plant: SimPlant,
    /// The controller.
    pub controller: Controller,
    /// What the drives' acknowledgements over a lossy link tell
    /// ([`ClosedLoop::step_over_link`]).
    acks: Acks,
}

/// Commands lost on the link as the controller learns of them from the
/// plant's acknowledgement of the command it applied: the drives held the
/// one before for a period each (the acknowledged number stays), then a
/// command after them acted (it jumps over them); only when every sensor
/// frame from the one before the first loss to the jump arrived (a lost
/// one hides what the drives did). What the server's UDP adapter sees,
/// modelled.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Acks {
    /// The impulse the commands lost since the last one applied owed (N).
    missed: Vector3<f64>,
    /// A command after lost ones acted: the next sensor frame shows it.
    shows: bool,
    /// No sensor frame lost since the one before the first loss.
    clean: bool,
}

/// One period of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tick {
    /// Simulated time at the start of the period, s.
    pub time: f64,
    /// Reflector reference, m.
    pub reference: [f64; 3],
    /// True reflector centre, m.
    pub reflector: [f64; 3],
    /// Reflector as the laser trackers see it (the estimate), m.
    pub reflector_measured: [f64; 3],
    /// True connection point, m.
    pub connection_point: [f64; 3],
    /// True pendulum angles θ, φ, rad.
    pub angles: [f64; 2],
    /// Commanded cable forces, N.
    pub forces: [f64; 3],
    /// A force hit a limit.
    pub saturated: bool,
    /// The estimate ran on fewer sensors than the full set.
    pub degraded: bool,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl ClosedLoop {
    /// The built-in controller of `cfg` on the simulated robot of `cfg`.
    pub fn new(cfg: &Config) -> Result<Self, LoopError> {
        let valid = cfg.clone().validated()?;
        Ok(Self::from_parts(
            SimPlant::new(&valid),
            Controller::new(cfg)?,
        ))
    }

    /// A given controller on the simulated robot of `cfg` (validated first).
    pub fn with_controller(cfg: &Config, controller: Controller) -> Result<Self, LoopError> {
        let valid = cfg.clone().validated()?;
        Ok(Self::from_parts(SimPlant::new(&valid), controller))
    }

    /// A given plant and controller.
    pub fn from_parts(plant: SimPlant, controller: Controller) -> Self {
        Self {
            plant,
            controller,
            acks: Acks::default(),
        }
    }

    /// One control period: measure, control, command, integrate.
    #[inline]
    pub fn step(&mut self) -> Result<Tick, LoopError> {
        self.step_with_output().map(|(t, _)| t)
    }

    /// [`ClosedLoop::step`], with the controller's output of the period.
    #[inline]
    pub fn step_with_output(&mut self) -> Result<(Tick, ControlOutput), LoopError> {
        self.step_over_link(false, false)
    }

    /// One period over a lossy link: with `sensor_lost` the controller gets
    /// no reading this period (it runs on its prediction), with
    /// `command_lost` the drives keep the last command. The controller hears
    /// of lost commands as from a plant that acknowledges the command it
    /// applied (two periods later, from sensor frames in a row) and makes
    /// up the impulse they owed with its next command
    /// ([`Controller::make_up`]).
    #[inline]
    pub fn step_over_link(
        &mut self,
        sensor_lost: bool,
        command_lost: bool,
    ) -> Result<(Tick, ControlOutput), LoopError> {
        let truth = self.plant.pose();
        if let Some(est) = self.plant.exact_estimate() {
            // Sensed exactly (the preview's nominal loop): no readings to
            // estimate from, and no link.
            let out = self.controller.update_on(est);
            self.plant.apply(&out.forces);
            self.plant.step();
            return self.tick_of(&truth, &out).map(|t| (t, out));
        }
        let mut m = self.plant.measure();
        if sensor_lost {
            m.valid = crate::sensors::Validity::NONE;
        }
        let acks = &mut self.acks;
        acks.clean &= !sensor_lost;
        if acks.shows {
            if acks.clean {
                self.controller.make_up(&acks.missed);
            }
            acks.missed = Vector3::zeros();
            acks.shows = false;
        }
        let out = self.controller.update(&m)?;
        let acks = &mut self.acks;
        if command_lost {
            if acks.missed == Vector3::zeros() {
                acks.clean = !sensor_lost;
            }
            acks.missed += out.forces - self.plant.applied();
        } else {
            acks.shows = acks.missed != Vector3::zeros();
            self.plant.apply(&out.forces);
        }
        self.plant.step();
        self.tick_of(&truth, &out).map(|t| (t, out))
    }

    /// The tick of a period that started at `truth` and commanded `out`;
    /// `Err` if the loop diverged.
    #[inline]
    fn tick_of(&self, truth: &crate::sim::Pose, out: &ControlOutput) -> Result<Tick, LoopError> {
        let [theta, phi] = truth.angles;
        if !truth.reflector.iter().all(|x| x.is_finite()) || truth.connection_point.norm() > 1e3 {
            return Err(LoopError::Diverged { time: truth.time });
        }
        Ok(Tick {
            time: truth.time,
            reference: arr(&out.reference.pos),
            reflector: arr(&truth.reflector),
            reflector_measured: arr(&out.estimate.reflector),
            connection_point: arr(&truth.connection_point),
            angles: [theta, phi],
            forces: arr(&out.forces),
            saturated: out.saturated,
            degraded: self.controller.sensor_health().degraded,
        })
    }

    /// Runs until simulated time `until`, handing each tick to `f`.
    pub fn run_until(&mut self, until: f64, mut f: impl FnMut(&Tick)) -> Result<(), LoopError> {
        let dt = self.controller_dt();
        while self.plant.pose().time < until - 0.5 * dt {
            let t = self.step()?;
            f(&t);
        }
        Ok(())
    }

    fn controller_dt(&self) -> f64 {
        // The controller advances by its period each update.
        self.controller.period()
    }
}

/// A payload set down by a release (truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    /// Index of the payload in the cell.
    pub payload: usize,
    /// Where it was set down (the true reflector), m.
    pub position: Vector3<f64>,
    /// The release stage's target, m.
    pub target: Vector3<f64>,
    /// Pendulum swing `√(θ² + φ²)` when the gripper opened (truth), rad.
    pub swing_rad: f64,
}

impl Release {
    /// The placement it made, of the payload called `name`.
    pub fn placement(&self, name: String) -> crate::payload::Placement {
        crate::payload::Placement::new(
            name,
            self.position.into(),
            self.target.into(),
            self.swing_rad,
        )
    }
}

/// What [`run_goal`] reports while it runs; every method has a default
/// that ignores it.
pub trait StageObserver {
    /// One control period; `moving`: a stage's path is still running.
    fn tick(&mut self, _tick: &Tick, _out: &ControlOutput, _moving: bool) {}
    /// Stage `stage` (from 0) settled at time `time` (s), before its action.
    fn settled(&mut self, _stage: usize, _time: f64) {}
    /// A payload was gripped.
    fn gripped(&mut self, _payload: usize) {}
    /// A payload was set down.
    fn released(&mut self, _release: &Release) {}
}

impl StageObserver for () {}

/// Runs `run` on `cl` (the robot and cell of `cfg`) until the goal has
/// ended: the engine's paths followed (shaped as the controller wants
/// them), its grips and releases done at once by the simulated gripper
/// (within `cfg.grip_radius`) and the controller's model taking the new
/// mass in the same period ([`Controller::carry`]). `Err` only if the loop
/// failed.
pub fn run_goal(
    cl: &mut ClosedLoop,
    cfg: &Config,
    run: &mut GoalRun,
    obs: &mut impl StageObserver,
) -> Result<Outcome, LoopError> {
    let mut last: Option<(f64, Vector3<f64>, f64)> = None;
    // The swing (truth) when the gripper opened.
    let mut release_swing = 0.0;
    loop {
        let mut answer = None;
        loop {
            let (now, reflector, swing) = last
                .unwrap_or_else(|| (cl.plant.pose().time, cl.controller.reference_now().pos, 0.0));
            let input = Input {
                now,
                reflector,
                swing,
                moving: cl.controller.is_moving(),
                answer: answer.take(),
            };
            match run.tick(&input) {
                Step::Wait => break,
                Step::Follow(path) => {
                    let r = cl.controller.shape(path);
                    cl.controller.start_motion(r);
                }
                Step::Settled => obs.settled(run.stage().unwrap_or(0), now),
                Step::Ask(Task::Gripper { action, prefer }) => {
                    answer = Some(Answer::Gripper(match action {
                        Action::Grip => cl.plant.grip(cfg.grip_radius, prefer).map(|i| Gripped {
                            payload: i,
                            carried_kg: cl.plant.payloads().mass(i),
                            position: Some(arr(&cl.plant.truth().reflector)),
                        }),
                        Action::Release => {
                            let truth = cl.plant.truth();
                            let (theta, phi) =
                                angles_of(&(truth.reflector - truth.connection_point));
                            release_swing = theta.hypot(phi);
                            cl.plant.release().map(|i| Gripped {
                                payload: i,
                                carried_kg: 0.0,
                                position: Some(arr(&cl.plant.payloads().rest(i))),
                            })
                        }
                    }));
                }
                // Nothing measures in simulation but the caller's observer.
                Step::Ask(Task::Measure) => answer = Some(Answer::Measured),
                Step::Acted(a) => {
                    cl.controller.carry(a.gripped.carried_kg);
                    match a.action {
                        Action::Grip => obs.gripped(a.gripped.payload),
                        Action::Release => obs.released(&Release {
                            payload: a.gripped.payload,
                            position: cl.plant.payloads().rest(a.gripped.payload),
                            target: a.target,
                            swing_rad: release_swing,
                        }),
                    }
                }
                Step::Halt => cl.controller.brake(cfg.limits.a_max),
                Step::Done(outcome) => return Ok(outcome),
            }
        }
        let (t, out) = cl.step_with_output()?;
        let moving = cl.controller.is_moving();
        obs.tick(&t, &out, moving);
        let e = out.estimate;
        last = Some((t.time, e.reflector, e.theta.hypot(e.phi)));
    }
}
