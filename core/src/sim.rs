//! The simulated robot: the 5-DoF plant of [`crate::plant`] driven through the
//! [`crate::winch`] drives by three cables, integrated with fixed-step RK4 at
//! `plant_substeps` steps per control period.
//!
//! [`CableRobot`] is the physics alone (input: commanded cable forces; state:
//! pendulum, drives, friction; output: the true poses). The measuring side
//! (sensors with noise and delay) is composed on top of it in [`SimPlant`].

#[cfg(test)]
use nalgebra::SVector;
use nalgebra::{Matrix3, Vector3};

use crate::config::{Config, ValidConfig};
use crate::faults::{FaultError, FaultSchedule, SensorFault};
use crate::geometry::CableGeometry;
use crate::payload::{ActionError, Layout};
#[cfg(test)]
use crate::plant::rk4;
use crate::plant::{Estimate, PendulumParams, PendulumState, Trig};
use crate::sensors::{Measurement, SensorModel};
use crate::winch::{FrictionLaw, FrictionParams, Winches};

/// Steps of the simulated robot after which the sines and cosines of its
/// angles are made by `sin_cos` again rather than carried over from the
/// step before ([`Trig::near`]).
pub const TRIG_RESYNC_STEPS: u32 = 100;

/// Longest measurement delay the simulation holds, in periods.
pub const MAX_DELAY: usize = 101;

/// The simulated robot as a controller sees it: [`CableRobot`] plus the
/// sensors of the disturbance profile, with their noise and measurement delay.
///
/// Inputs: commanded cable forces ([`SimPlant::apply`]). State: the robot,
/// the sensors' RNG, the delay line. Output: the [`Measurement`] of each
/// period ([`SimPlant::measure`]) and the ground truth ([`SimPlant::truth`]).
/// Each period: `measure`, control, `apply`, `step`.
#[derive(Debug, Clone)]
pub struct SimPlant {
    robot: CableRobot,
    sensors: SensorModel,
    delay: usize,
    line: [Measurement; MAX_DELAY],
    head: usize,
    force_min: f64,
    force_max: f64,
    dt: f64,
    faults: FaultSchedule,
    /// The encoders count from the robot's own pulleys: they read the
    /// cable lengths it has ([`CableRobot::cable_lengths`]).
    robot_lengths: bool,
    /// The robot's pose at the end of the last period (or at the start),
    /// the one the sensors sampled: computed once per period, read by the
    /// loop as often as it likes ([`SimPlant::pose`]).
    pose: Pose,
    /// Exact sensing ([`SimPlant::sense_exactly`]): the robot's own state
    /// of each period's end, delayed as the sensors' readings are; `None`:
    /// the sensors measure.
    exact: Option<ExactLine>,
}

/// The delay line of exact sensing: the estimates of the last
/// `delay + 1` periods' ends, a ring at `head`.
#[derive(Debug, Clone)]
struct ExactLine {
    line: Vec<Estimate>,
    head: usize,
}

impl SimPlant {
    /// The simulated plant of `cfg` (its `[plant]` table where it differs
    /// from the model: [`Config::plant`]) at rest at its start, sensors
    /// seeded with `cfg.seed`.
    pub fn new(cfg: &ValidConfig) -> Self {
        let plant = cfg.plant();
        Self::with_robot(&plant, CableRobot::new(&plant))
    }

    /// `robot` measured by the sensors of `cfg` (its pulleys and encoder
    /// zeros, seeded with `cfg.seed`), the delay line filled with what they
    /// see of it now. `cfg`'s pulleys, trackers and noise levels must be
    /// those of a [`ValidConfig`] (the preview's seeded copy and the
    /// calibration's candidate rods and masses are: they change neither).
    pub(crate) fn with_robot(cfg: &Config, robot: CableRobot) -> Self {
        let s = cfg.effective_sensors();
        let mut sensors = SensorModel::new(
            cfg.pulley_vectors(),
            cfg.tracker_vectors(),
            s.cable_sigma_m,
            s.tracker_sigma_m,
            cfg.seed,
        )
        .expect("a validated config has finite positions and noise levels")
        .with_cable_offsets(cfg.cable_offsets);
        let pose = robot.pose();
        let first = sensors.measure(&pose.connection_point, &pose.reflector);
        Self {
            robot_lengths: *sensors.pulleys() == robot.geometry.pulleys,
            robot,
            sensors,
            delay: (s.delay_periods as usize).min(MAX_DELAY - 1),
            line: [first; MAX_DELAY],
            head: 0,
            force_min: cfg.force_min,
            force_max: cfg.force_max,
            dt: cfg.dt(),
            faults: FaultSchedule::default(),
            pose,
            exact: None,
        }
    }

    /// From now on the plant is sensed exactly: no readings, no noise, no
    /// faults, but the robot's own state at the end of each period
    /// ([`CableRobot::estimate`]) delayed by the sensors' `delay_periods`
    /// ([`SimPlant::exact_estimate`]), what an estimator with perfect
    /// sensors and model would have. The preview's nominal closed loop
    /// ([`crate::preview::Sensing::Exact`]): its estimator is skipped
    /// ([`crate::control::Controller::update_on`]). The line starts full
    /// of the state now, as the sensors' does.
    pub fn sense_exactly(&mut self) {
        self.exact = Some(ExactLine {
            line: vec![self.robot.estimate(); self.delay + 1],
            head: 0,
        });
    }

    /// Under [`SimPlant::sense_exactly`], the exact estimate this period
    /// (the state of `delay_periods` periods ago); `None` otherwise.
    #[inline]
    pub fn exact_estimate(&self) -> Option<Estimate> {
        self.exact
            .as_ref()
            .map(|e| e.line[(e.head + 1) % e.line.len()])
    }

    /// Injects a sensor fault ([`crate::faults`]), acting on the samples
    /// from its start on; returns its index. An invalid one changes nothing.
    pub fn inject(&mut self, fault: SensorFault) -> Result<usize, FaultError> {
        self.faults.inject(fault)
    }

    /// The faults injected.
    pub fn faults(&self) -> &FaultSchedule {
        &self.faults
    }

    /// The measurement the controller receives this period: the one taken
    /// `delay_periods` periods ago.
    pub fn measure(&self) -> Measurement {
        self.line[(self.head + MAX_DELAY - self.delay) % MAX_DELAY]
    }

    /// Commands cable forces for the next period; the drives clamp them to
    /// their limits.
    pub fn apply(&mut self, forces: &Vector3<f64>) {
        let f = forces.map(|x| {
            if x.is_finite() {
                x.clamp(self.force_min, self.force_max)
            } else {
                self.force_min
            }
        });
        self.robot.command(&f);
    }

    /// The command the drives hold (the last one that reached them, as
    /// clamped), N.
    pub fn applied(&self) -> Vector3<f64> {
        self.robot.commanded()
    }

    /// Advances one control period and samples the sensors at its end.
    pub fn step(&mut self) {
        self.robot.step();
        let t = self.robot.pose();
        if let Some(e) = &mut self.exact {
            e.head = (e.head + 1) % e.line.len();
            e.line[e.head] = self.robot.estimate();
            self.pose = t;
            return;
        }
        self.head = (self.head + 1) % MAX_DELAY;
        let mut m = if self.robot_lengths {
            self.sensors
                .measure_lengths(&self.robot.cable_lengths(), &t.reflector)
        } else {
            self.sensors.measure(&t.connection_point, &t.reflector)
        };
        self.faults.apply(t.time, self.dt, &mut m);
        self.line[self.head] = m;
        self.pose = t;
    }

    /// The ground truth.
    pub fn truth(&self) -> Truth {
        self.robot.truth()
    }

    /// The simulated robot itself: its drives' forces, the winches' modes
    /// and deflections (what a recording of the friction reads).
    pub fn robot(&self) -> &CableRobot {
        &self.robot
    }

    /// Where the robot is ([`CableRobot::pose`]): the time, the connection
    /// point and the reflector of [`SimPlant::truth`], as the last period
    /// left them. Only [`SimPlant::step`] moves the robot (a grip or a
    /// release changes the mass it carries, not where it is), so this is
    /// the pose the sensors sampled, computed once per period however often
    /// it is read.
    #[inline]
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The plant becomes `plant`'s from the next period on: its pulleys,
    /// rod, masses and encoder zeros (a `[plant]` table changed while it
    /// runs, the drift a real cell has: a pulley's mount settling, a cable
    /// stretching). Where the robot is, its angles, speeds, drives and the
    /// payloads stay as they were; a longer rod puts the reflector lower.
    /// `plant` must be a validated config's [`Config::plant`] with the
    /// same trackers, noise and control rate (only those fields are read).
    /// Called on an event, never in a steady tick.
    pub fn set_body(&mut self, plant: &Config) {
        self.robot.set_body(plant);
        self.sensors
            .set_cables(plant.pulley_vectors(), plant.cable_offsets);
        self.robot_lengths = *self.sensors.pulleys() == self.robot.geometry.pulleys;
        self.pose = self.robot.pose();
    }

    /// The gripper closes ([`CableRobot::grip`]); returns the payload's index.
    pub fn grip(&mut self, radius: f64, prefer: Option<usize>) -> Result<usize, ActionError> {
        self.robot.grip(radius, prefer)
    }

    /// The gripper opens ([`CableRobot::release`]); returns the payload's index.
    pub fn release(&mut self) -> Result<usize, ActionError> {
        self.robot.release()
    }

    /// Where the payloads are.
    pub fn payloads(&self) -> &Layout {
        self.robot.payloads()
    }
}

/// Stiffness of the surface a payload rests on, N/m: a 0.4 kg payload
/// presses it 0.2 mm.
pub const SURFACE_STIFFNESS: f64 = 2e4;

/// Damping of that surface, N·s/m.
pub const SURFACE_DAMPING: f64 = 100.0;

/// A gripped payload counts as lifted (its surface no longer touches it)
/// once the reflector is this far above where the surface lets go, m.
pub const LIFT_OFF_M: f64 = 1e-3;

/// Radius of the pad a payload rests on, m: dragged sideways, it slides
/// off the pad's rounded edge, its weight passing to the rod smoothly over
/// the outer half of the radius (a payload is not carried across the cell
/// on a table).
pub const PAD_RADIUS_M: f64 = 0.02;

/// Ground truth of the simulated robot at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time, s.
    pub time: f64,
    /// The 5-DoF state `[x y z θ φ ẋ ẏ ż θ̇ φ̇]`.
    pub state: PendulumState,
    /// Connection point `r1`, m.
    pub connection_point: Vector3<f64>,
    /// Its velocity, m/s.
    pub connection_point_velocity: Vector3<f64>,
    /// Reflector centre `r2`, m.
    pub reflector: Vector3<f64>,
    /// Its velocity, m/s.
    pub reflector_velocity: Vector3<f64>,
    /// Cable lengths, m.
    pub cable_lengths: Vector3<f64>,
    /// Cable tensions acting on the connection point, N.
    pub tensions: Vector3<f64>,
    /// Number of winches held by static friction.
    pub stuck_winches: usize,
}

/// Where the robot is at an instant: the fields of [`Truth`] of the same
/// names, computed alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Simulated time, s.
    pub time: f64,
    /// Connection point `r1`, m.
    pub connection_point: Vector3<f64>,
    /// Reflector centre `r2`, m.
    pub reflector: Vector3<f64>,
    /// The pendulum angles θ, φ of the rod from `r1` to `r2`, rad, as
    /// [`crate::plant::angles_of`] gives them (θ in (−π, π], φ in
    /// [−π/2, π/2]): the state's own where they lie there.
    pub angles: [f64; 2],
}

/// The physics of the cable robot with its pendulum and drives.
#[derive(Debug, Clone)]
pub struct CableRobot {
    /// Pendulum parameters of the plant (the truth, not the controller's model).
    pub params: PendulumParams,
    /// Pulleys.
    pub geometry: CableGeometry,
    /// Drives and friction.
    pub winches: Winches,
    state: PendulumState,
    time: f64,
    h: f64,
    substeps: u32,
    /// The reflector's own mass, kg (`params.m2` adds the held payload's).
    reflector_m2: f64,
    payloads: Layout,
    /// The pad under a gripped, not yet lifted payload: its centre (where
    /// the payload rested) and the height at which it carries nothing, m.
    support: Option<(Vector3<f64>, f64)>,
    /// The sines and cosines of the state's angles (`state[3]`,
    /// `state[4]`), kept with the state: a step's stages take theirs from
    /// them ([`Trig::near`]) and the pose its rod direction.
    trig: Trig,
    /// Steps since `trig` was made by `sin_cos` ([`TRIG_RESYNC_STEPS`]).
    trig_age: u32,
    /// A connection point (the state's, but where it was set since), the
    /// cable directions there and the cables' lengths: a step's first
    /// stage is where the last one ended, and the encoders read there.
    unit: (Vector3<f64>, Matrix3<f64>, [f64; 3]),
    /// The drives' lag decay at the RK4 nodes (0, h/2, h/2, h) and the lag
    /// they are of: the same every step while the lag is.
    decays: (f64, [Option<f64>; 4]),
}

/// What the robot's accelerations need of its masses, rod and gravity,
/// made once a step (its reciprocals: no division but one per stage).
#[derive(Debug, Clone, Copy)]
struct Body {
    m2: f64,
    l: f64,
    g: f64,
    /// `m1 g`.
    m1g: f64,
    /// `m2 / (m1 + m2)`.
    mu: f64,
    inv_m1: f64,
    inv_m2: f64,
    inv_l: f64,
}

impl Body {
    fn of(p: &PendulumParams) -> Self {
        Self {
            m2: p.m2,
            l: p.l,
            g: p.g,
            m1g: p.m1 * p.g,
            mu: p.m2 / (p.m1 + p.m2),
            inv_m1: 1.0 / p.m1,
            inv_m2: 1.0 / p.m2,
            inv_l: 1.0 / p.l,
        }
    }

    /// [`PendulumParams::accelerations_trig`] (the closed form of
    /// `crate::plant`'s module doc) at the rates `td` = θ̇, `pd` = φ̇ for
    /// the resultant cable force `f` and a force `f2` on the reflector, with
    /// the centripetal term's projections written out: `e_θ·a_c =
    /// −2 θ̇ φ̇ cφ sφ` and `e_φ·a_c = θ̇² sφ cφ` (`e_θ·e_θθ = e_φ·e_θφ = 0`,
    /// `e_θ, e_φ ⊥ e`), so `a_c` itself is not formed; the same to
    /// rounding (a test compares them).
    #[inline(always)]
    fn accelerations(
        &self,
        td: f64,
        pd: f64,
        trig: &Trig,
        f: &Vector3<f64>,
        f2: Option<&Vector3<f64>>,
    ) -> (Vector3<f64>, f64, f64) {
        let Trig { st, ct, sp, cp } = *trig;
        let e = Vector3::new(st * cp, sp, -ct * cp);
        let omega2 = cp * cp * td * td + pd * pd;
        let g2 = match f2 {
            None => Vector3::new(0.0, 0.0, -self.g),
            Some(f2) => Vector3::new(0.0, 0.0, -self.g) + f2 * self.inv_m2,
        };
        let rhs =
            Vector3::new(f.x, f.y, f.z - self.m1g) + e * (self.m2 * (e.dot(&g2) + self.l * omega2));
        let acc1 = (rhs - e * (self.mu * e.dot(&rhs))) * self.inv_m1;
        let w = g2 - acc1;
        let (cs, l) = (cp * sp, self.l);
        let thdd = (ct * cp * w.x + st * cp * w.z + 2.0 * l * td * pd * cs) / (l * cp * cp);
        let phdd = (-st * sp * w.x + cp * w.y + ct * sp * w.z - l * td * td * cs) * self.inv_l;
        (acc1, thdd, phdd)
    }
}

/// [`Winches::lag_decay`] of `w` at the RK4 nodes of a step `h`.
fn node_decays(w: &Winches, h: f64) -> [Option<f64>; 4] {
    let half = w.lag_decay(0.5 * h);
    [w.lag_decay(0.0), half, half, w.lag_decay(h)]
}

/// The robot's 13 states (the 5-DoF state, then the winches'
/// deflections) or their derivatives, as an RK4 step forms them.
type Stages = [f64; 13];

#[cfg(test)]
type Full = SVector<f64, 13>;

/// The 5-DoF state, the first 10 of the robot's 13.
#[cfg(test)]
fn pendulum_part(y: &Full) -> PendulumState {
    let mut s = [0.0; 10];
    s.copy_from_slice(&y.as_slice()[..10]);
    PendulumState::from(s)
}

impl CableRobot {
    /// The robot of `cfg` at rest at its start pose, its drives holding the
    /// static cable forces.
    pub fn new(cfg: &Config) -> Self {
        let start = PendulumParams::rest_at(&cfg.start_connection_point());
        Self::starting_from(cfg, start, Layout::new(&cfg.effective_payloads()))
    }

    /// The robot of `cfg` in `state` with the payloads where `layout` has
    /// them (the one it holds already lifted), its drives holding the
    /// static cable forces of the whole mass there: the copy of the twin a
    /// preview runs.
    pub fn starting_from(cfg: &Config, state: PendulumState, layout: Layout) -> Self {
        let params = PendulumParams {
            m1: cfg.m1,
            m2: cfg.m2 + layout.carried_mass(),
            l: cfg.l,
            g: cfg.g,
        };
        let geometry = cfg.geometry();
        let at = Vector3::new(state[0], state[1], state[2]);
        let weight = (params.m1 + params.m2) * cfg.g;
        let hold = geometry
            .forces_for(&at, &Vector3::new(0.0, 0.0, weight))
            .unwrap_or_else(|| Vector3::repeat(cfg.force_min));
        let h = cfg.dt() / f64::from(cfg.plant_substeps);
        let friction = FrictionParams::resolve(&cfg.effective_friction(), h, cfg.m1);
        let winches = Winches::new(friction, cfg.effective_sensors().force_lag_s, hold);
        Self {
            params,
            geometry,
            decays: (winches.lag, node_decays(&winches, h)),
            winches,
            state,
            time: 0.0,
            h,
            substeps: cfg.plant_substeps,
            reflector_m2: cfg.m2,
            payloads: layout,
            support: None,
            trig: Trig::of(state[3], state[4]),
            trig_age: 0,
            unit: (
                at,
                geometry.unit_matrix(&at),
                geometry.cable_lengths(&at).into(),
            ),
        }
    }

    /// Where the payloads are.
    pub fn payloads(&self) -> &Layout {
        &self.payloads
    }

    /// The robot's body becomes `cfg`'s: pulleys, rod, masses (the held
    /// payload's still added); the state, the drives and the payloads stay
    /// ([`SimPlant::set_body`]).
    pub fn set_body(&mut self, cfg: &Config) {
        let carried = self.params.m2 - self.reflector_m2;
        self.reflector_m2 = cfg.m2;
        self.params = PendulumParams {
            m1: cfg.m1,
            m2: cfg.m2 + carried,
            l: cfg.l,
            g: cfg.g,
        };
        self.geometry = cfg.geometry();
        let at = self.unit.0;
        let (u, len) = self.cables_at(&at);
        self.unit = (at, u, len);
    }

    /// The gripper closes on the payload resting nearest the reflector
    /// within `radius` (or on `prefer`, see [`Layout::grip`]): from now on it hangs at the reflector as a point
    /// mass (`m2` grows by its mass). It still rests on its surface, which
    /// carries its whole weight at this instant and less as the reflector
    /// rises (a spring of [`SURFACE_STIFFNESS`]): the weight passes to the
    /// rod as the robot lifts it, with no jump in the forces. The reflector
    /// is taken to be at rest (a goal grips only once settled), so no
    /// momentum is exchanged.
    pub fn grip(&mut self, radius: f64, prefer: Option<usize>) -> Result<usize, ActionError> {
        let r2 = self.params.reflector(&self.state);
        let i = self.payloads.grip(&r2, radius, prefer)?;
        let m = self.payloads.mass(i);
        self.params.m2 = self.reflector_m2 + m;
        self.support = Some((
            self.payloads.rest(i),
            r2.z + m * self.params.g / SURFACE_STIFFNESS,
        ));
        Ok(i)
    }

    /// The gripper opens: the held payload stays where the reflector is.
    pub fn release(&mut self) -> Result<usize, ActionError> {
        let r2 = self.params.reflector(&self.state);
        let i = self.payloads.release(&r2)?;
        self.params.m2 = self.reflector_m2;
        self.support = None;
        Ok(i)
    }

    /// The reflector `r2` of state `s` whose angles' sines and cosines are
    /// `trig` ([`PendulumParams::reflector`]).
    #[inline]
    fn reflector_of(&self, s: &PendulumState, trig: &Trig) -> Vector3<f64> {
        PendulumParams::connection_point(s) + trig.rod() * self.params.l
    }

    /// The upward force of the surface under a gripped payload on the
    /// reflector (zero once lifted, or pulled up off it).
    #[inline]
    fn support_force(&self, s: &PendulumState, trig: &Trig) -> Option<Vector3<f64>> {
        let (centre, top) = self.support?;
        let r2 = self.reflector_of(s, trig);
        let vz2 = self.params.reflector_velocity(s).z;
        let n = if r2.z < top {
            (SURFACE_STIFFNESS * (top - r2.z) - SURFACE_DAMPING * vz2).max(0.0)
        } else {
            0.0
        };
        // Over the pad's rounded edge (smoothstep from half its radius out).
        let d = (r2.xy() - centre.xy()).norm() / PAD_RADIUS_M;
        let k = ((d - 0.5) / 0.5).clamp(0.0, 1.0);
        let on_pad = 1.0 - k * k * (3.0 - 2.0 * k);
        Some(Vector3::new(0.0, 0.0, n * on_pad))
    }

    /// The 5-DoF state.
    pub fn state(&self) -> &PendulumState {
        &self.state
    }

    /// Overwrites the 5-DoF state (tests, experiments that start perturbed).
    pub fn set_state(&mut self, s: PendulumState) {
        self.state = s;
        self.trig = Trig::of(s[3], s[4]);
        self.trig_age = 0;
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Holds `forces` as the drives' command over the next period.
    pub fn command(&mut self, forces: &Vector3<f64>) {
        self.winches.command = *forces;
    }

    /// The command the drives hold, N.
    pub fn commanded(&self) -> Vector3<f64> {
        self.winches.command
    }

    /// Cable speeds `ℓ̇_i = −u_i · ṙ1` (positive: paying out) and the unit matrix.
    #[inline]
    fn cable_rates(
        &self,
        r1: &Vector3<f64>,
        v1: &Vector3<f64>,
    ) -> (nalgebra::Matrix3<f64>, Vector3<f64>) {
        let u = self.geometry.unit_matrix(r1);
        (u, -(u.transpose() * v1))
    }

    /// `ẏ` of the robot's 13 states `y` (the 5-DoF state, the winches'
    /// deflections) with the drives' force `motor` at the stage's instant
    /// ([`Winches::motor_after`]), the winches' friction `law` over the
    /// step, the pendulum's `body`, the angles' sines and cosines `trig` and
    /// the cable directions `u` at `y`.
    #[inline(always)]
    fn stage(
        &self,
        y: &Stages,
        motor: &Vector3<f64>,
        law: &FrictionLaw,
        body: &Body,
        trig: &Trig,
        u: &Matrix3<f64>,
    ) -> Stages {
        let mut s = [0.0; 10];
        s.copy_from_slice(&y[..10]);
        let s = PendulumState::from(s);
        let v1 = Vector3::new(y[5], y[6], y[7]);
        let ldot = -(u.transpose() * v1);
        let (ff, zdot) = law.at(&[y[10], y[11], y[12]], &ldot.into());
        // A cable can pull but not push: a slack cable carries nothing.
        let t = Vector3::new(
            (motor.x + ff[0]).max(0.0),
            (motor.y + ff[1]).max(0.0),
            (motor.z + ff[2]).max(0.0),
        );
        let f2 = self.support_force(&s, trig);
        let (a, thdd, phdd) = body.accelerations(y[8], y[9], trig, &(u * t), f2.as_ref());
        [
            y[5], y[6], y[7], y[8], y[9], a.x, a.y, a.z, thdd, phdd, zdot[0], zdot[1], zdot[2],
        ]
    }

    /// The cable directions (the columns of the unit matrix) and lengths
    /// at `r1`: [`CableGeometry::unit_matrix`] and
    /// [`CableGeometry::cable_lengths`] from one difference and one norm
    /// per cable.
    #[inline]
    fn cables_at(&self, r1: &Vector3<f64>) -> (Matrix3<f64>, [f64; 3]) {
        let d = self.geometry.cable_vectors(r1);
        let len = d.map(|d| d.norm());
        let u = Matrix3::from_columns(&[
            d[0] * (1.0 / len[0]),
            d[1] * (1.0 / len[1]),
            d[2] * (1.0 / len[2]),
        ]);
        (u, len)
    }

    /// The cable lengths `|X_D,i − r1|` now, m: those the last step ended
    /// with (what [`SimPlant`]'s encoders read), computed where the state
    /// was set since.
    #[inline]
    pub fn cable_lengths(&self) -> [f64; 3] {
        let r1 = PendulumParams::connection_point(&self.state);
        if self.unit.0 == r1 {
            self.unit.2
        } else {
            self.cables_at(&r1).1
        }
    }

    /// The sines and cosines of the state's angles after a step from
    /// angles `theta`, `phi` whose are `base`: [`Trig::near`] the step
    /// before's (a fraction of a step's cost of two `sin_cos`), made by
    /// `sin_cos` again every [`TRIG_RESYNC_STEPS`] steps so that the
    /// rounding of the angle-addition formulas cannot add up (it stays
    /// within 1e-14 of `sin_cos` of the state's angles).
    #[inline]
    fn trig_after(&mut self, base: &Trig, theta: f64, phi: f64) -> Trig {
        let (t, p) = (self.state[3], self.state[4]);
        self.trig_age += 1;
        if self.trig_age < TRIG_RESYNC_STEPS {
            base.near(t - theta, p - phi, t, p)
        } else {
            self.trig_age = 0;
            Trig::of(t, p)
        }
    }

    /// Advances one control period (`plant_substeps` RK4 steps).
    pub fn step(&mut self) {
        for _ in 0..self.substeps {
            self.substep();
        }
    }

    /// One RK4 step of the 13 states: the 5-DoF state and the winches'
    /// deflections. The drives' force at the RK4 nodes (0, h/2, h/2, h)
    /// is the lag's exact solution under the held command, and the
    /// winches' modes hold over the step (their friction is linear in
    /// it, [`Winches::friction_law`]): both made once a step. The first
    /// stage is at the state, whose angles' sines and cosines and cable
    /// directions are kept; the others are a fraction of a step away
    /// ([`Trig::near`]). Then the modes switch on the cable speeds at the
    /// step's end ([`Winches::end_step`]).
    #[inline]
    fn substep(&mut self) {
        let h = self.h;
        if self.decays.0.to_bits() != self.winches.lag.to_bits() {
            self.decays = (self.winches.lag, node_decays(&self.winches, h));
        }
        let decays = self.decays.1;
        let w = &self.winches;
        let (m0, m_half, m1) = (
            w.motor_after(decays[0]),
            w.motor_after(decays[1]),
            w.motor_after(decays[3]),
        );
        let law = w.friction_law();
        let body = Body::of(&self.params);
        let mut y = [0.0; 13];
        y[..10].copy_from_slice(self.state.as_slice());
        y[10] = w.deflection.x;
        y[11] = w.deflection.y;
        y[12] = w.deflection.z;
        let (theta, phi) = (y[3], y[4]);
        let base = self.trig;
        let r0 = Vector3::new(y[0], y[1], y[2]);
        if self.unit.0 != r0 {
            let (u, len) = self.cables_at(&r0);
            self.unit = (r0, u, len);
        }
        let at = |x: &Stages, motor: &Vector3<f64>| {
            let trig = base.near(x[3] - theta, x[4] - phi, x[3], x[4]);
            let (u, _) = self.cables_at(&Vector3::new(x[0], x[1], x[2]));
            self.stage(x, motor, &law, &body, &trig, &u)
        };
        // The classic RK4 step, as plant::rk4 forms it.
        let k1 = self.stage(&y, &m0, &law, &body, &base, &self.unit.1);
        let k2 = at(&std::array::from_fn(|i| y[i] + k1[i] * (0.5 * h)), &m_half);
        let k3 = at(&std::array::from_fn(|i| y[i] + k2[i] * (0.5 * h)), &m_half);
        let k4 = at(&std::array::from_fn(|i| y[i] + k3[i] * h), &m1);
        let y1: Stages =
            std::array::from_fn(|i| y[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * (h / 6.0));
        let mut s = [0.0; 10];
        s.copy_from_slice(&y1[..10]);
        self.state = PendulumState::from(s);
        self.trig = self.trig_after(&base, theta, phi);
        let r1 = Vector3::new(y1[0], y1[1], y1[2]);
        let v1 = Vector3::new(y1[5], y1[6], y1[7]);
        let (u1, len) = self.cables_at(&r1);
        let ldot = -(u1.transpose() * v1);
        self.unit = (r1, u1, len);
        self.winches
            .end_step(decays[3], Vector3::new(y1[10], y1[11], y1[12]), &ldot);
        self.time += h;
        if let Some((centre, top)) = self.support {
            let r2 = self.reflector_of(&self.state, &self.trig);
            if r2.z > top + LIFT_OFF_M || (r2.xy() - centre.xy()).norm() > PAD_RADIUS_M {
                self.support = None;
            }
        }
    }

    /// Where the robot is now: the part of [`CableRobot::truth`] a control
    /// period needs (the time, the connection point, the reflector), at the
    /// cost of one rod direction instead of the cable rates and friction.
    #[inline]
    pub fn pose(&self) -> Pose {
        let r1 = PendulumParams::connection_point(&self.state);
        let r2 = self.reflector_of(&self.state, &self.trig);
        let (theta, phi) = (self.state[3], self.state[4]);
        // The rod direction's angles are the state's (to rounding) while
        // they are in atan2's and asin's ranges; beyond, wrapped.
        let angles = if theta.abs() < 3.0 && phi.abs() < 1.5 {
            [theta, phi]
        } else {
            let (t, p) = crate::plant::angles_of(&(r2 - r1));
            [t, p]
        };
        Pose {
            time: self.time,
            connection_point: r1,
            reflector: r2,
            angles,
        }
    }

    /// What an estimator with perfect sensors and model would give now:
    /// the connection point, the reflector, their velocities and the
    /// pendulum's angles and rates of the state (the angles as
    /// [`CableRobot::pose`] gives them), from the step's sines and cosines.
    #[inline]
    pub fn estimate(&self) -> Estimate {
        let s = &self.state;
        let Trig { st, ct, sp, cp } = self.trig;
        let l = self.params.l;
        let r1 = PendulumParams::connection_point(s);
        let v1 = Vector3::new(s[5], s[6], s[7]);
        let e = self.trig.rod();
        let e_theta = Vector3::new(ct * cp, 0.0, st * cp);
        let e_phi = Vector3::new(-st * sp, cp, ct * sp);
        let (theta, phi) = if s[3].abs() < 3.0 && s[4].abs() < 1.5 {
            (s[3], s[4])
        } else {
            crate::plant::angles_of(&e)
        };
        Estimate {
            connection_point: r1,
            connection_point_velocity: v1,
            reflector: r1 + e * l,
            reflector_velocity: v1 + (e_theta * s[8] + e_phi * s[9]) * l,
            theta,
            phi,
            theta_dot: s[8],
            phi_dot: s[9],
        }
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        let s = self.state;
        let r1 = PendulumParams::connection_point(&s);
        let v1 = Vector3::new(s[5], s[6], s[7]);
        let (u, ldot) = self.cable_rates(&r1, &v1);
        let _ = u;
        let (ff, _) = self.winches.friction(&self.winches.deflection, &ldot);
        Truth {
            time: self.time,
            state: s,
            connection_point: r1,
            connection_point_velocity: v1,
            reflector: self.reflector_of(&s, &self.trig),
            reflector_velocity: self.params.reflector_velocity(&s),
            cable_lengths: self.geometry.cable_lengths(&r1),
            tensions: (self.winches.motor + ff).map(|x| x.max(0.0)),
            stuck_winches: self.winches.stuck_count(),
        }
    }
}

/// The robot's step as it was before [`CableRobot::substep`]'s rewrite
/// (nalgebra's 13-vectors through [`rk4`], the friction matched by mode at
/// each stage), kept to test the rewrite against; with the accelerations
/// and the sines and cosines of the step as it is now, which their own
/// tests compare with the model's and `sin_cos`.
#[cfg(test)]
impl CableRobot {
    fn derivatives_before(
        &self,
        y: &Full,
        decay: Option<f64>,
        trig: &Trig,
        u: &Matrix3<f64>,
    ) -> Full {
        let s = pendulum_part(y);
        let z = Vector3::new(y[10], y[11], y[12]);
        let v1 = Vector3::new(s[5], s[6], s[7]);
        let ldot = -(u.transpose() * v1);
        let (ff, zdot) = self.winches.friction(&z, &ldot);
        let t = (self.winches.motor_after(decay) + ff).map(|x| x.max(0.0));
        let f2 = self.support_force(&s, trig);
        let (a, thdd, phdd) =
            Body::of(&self.params).accelerations(s[8], s[9], trig, &(u * t), f2.as_ref());
        let d = crate::plant::state_derivative(&s, &a, thdd, phdd);
        let mut out = Full::zeros();
        out.fixed_rows_mut::<10>(0).copy_from(&d);
        out[10] = zdot.x;
        out[11] = zdot.y;
        out[12] = zdot.z;
        out
    }

    pub(crate) fn step_before(&mut self) {
        for _ in 0..self.substeps {
            let mut y = Full::zeros();
            y.fixed_rows_mut::<10>(0).copy_from(&self.state);
            y[10] = self.winches.deflection.x;
            y[11] = self.winches.deflection.y;
            y[12] = self.winches.deflection.z;
            let h = self.h;
            if self.decays.0.to_bits() != self.winches.lag.to_bits() {
                self.decays = (self.winches.lag, node_decays(&self.winches, h));
            }
            let decays = self.decays.1;
            let whole = decays[3];
            let (theta, phi) = (self.state[3], self.state[4]);
            let base = self.trig;
            let r0 = PendulumParams::connection_point(&self.state);
            if self.unit.0 != r0 {
                self.unit = (r0, self.geometry.unit_matrix(&r0), [0.0; 3]);
            }
            let u0 = self.unit.1;
            let mut node = 0usize;
            let y1 = rk4(&y, h, |x| {
                let (trig, u) = if node == 0 {
                    (base, u0)
                } else {
                    let trig = base.near(x[3] - theta, x[4] - phi, x[3], x[4]);
                    (
                        trig,
                        self.geometry.unit_matrix(&Vector3::new(x[0], x[1], x[2])),
                    )
                };
                let d = self.derivatives_before(x, decays[node], &trig, &u);
                node += 1;
                d
            });
            self.state = pendulum_part(&y1);
            self.trig = self.trig_after(&base, theta, phi);
            let r1 = Vector3::new(y1[0], y1[1], y1[2]);
            let v1 = Vector3::new(y1[5], y1[6], y1[7]);
            let (u1, ldot) = self.cable_rates(&r1, &v1);
            self.unit = (r1, u1, self.geometry.cable_lengths(&r1).into());
            self.winches
                .end_step(whole, Vector3::new(y1[10], y1[11], y1[12]), &ldot);
            self.time += h;
            if let Some((centre, top)) = self.support {
                let r2 = self.reflector_of(&self.state, &self.trig);
                if r2.z > top + LIFT_OFF_M || (r2.xy() - centre.xy()).norm() > PAD_RADIUS_M {
                    self.support = None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Disturbance;

    fn robot(d: Disturbance) -> CableRobot {
        CableRobot::new(&Config {
            disturbance: d,
            ..Config::default()
        })
    }

    #[test]
    fn rests_on_its_static_forces() {
        for d in [Disturbance::Ideal, Disturbance::Realistic] {
            let mut r = robot(d);
            let start = r.truth();
            for _ in 0..2000 {
                r.step();
            }
            let t = r.truth();
            assert!(
                (t.connection_point - start.connection_point).norm() < 1e-9,
                "{d:?}: drifted {}",
                (t.connection_point - start.connection_point).norm()
            );
            assert!((t.time - 2.0).abs() < 1e-9);
        }
    }

    /// The pose a plant hands out is the robot's own, as the last period
    /// left it: at the start, after periods of a move, and across a grip
    /// (which changes the mass, not the place).
    #[test]
    fn the_pose_is_the_robots_after_each_period() {
        let cfg = Config::default().validated().unwrap();
        let mut plant = SimPlant::new(&cfg);
        let same = |p: &SimPlant| {
            let (a, t) = (p.pose(), p.truth());
            assert_eq!(a.time, t.time);
            assert_eq!(a.connection_point, t.connection_point);
            assert_eq!(a.reflector, t.reflector);
            let (theta, phi) = crate::plant::angles_of(&(t.reflector - t.connection_point));
            assert!(
                (a.angles[0] - theta).abs() < 1e-12 && (a.angles[1] - phi).abs() < 1e-12,
                "{:?} against {theta}, {phi}",
                a.angles
            );
        };
        same(&plant);
        let push = plant.applied() + Vector3::new(0.3, -0.2, 0.1);
        plant.apply(&push);
        for _ in 0..50 {
            plant.step();
            same(&plant);
        }
        assert!(plant.pose().time > 0.049);
        let _ = plant.grip(10.0, None);
        same(&plant);
    }

    /// Sensed exactly, a plant hands out the robot's own state of
    /// `delay_periods` periods ago: the truth's connection point,
    /// reflector, velocities and angles (to rounding), through a push that
    /// swings the pendulum, and the estimate of the state now before the
    /// line has filled; it samples no readings meanwhile.
    #[test]
    fn sensed_exactly_the_plant_gives_its_state_delayed_as_the_sensors() {
        for delay in [0u32, 1, 3] {
            let mut cfg = Config::default();
            cfg.sensors.delay_periods = delay;
            let mut plant = SimPlant::new(&cfg.validated().unwrap());
            assert_eq!(plant.exact_estimate(), None);
            plant.sense_exactly();
            let first = plant.measure();
            let mut truths = vec![plant.truth()];
            let push = plant.applied() + Vector3::new(0.4, -0.3, 0.2);
            plant.apply(&push);
            for k in 0..60usize {
                let e = plant.exact_estimate().unwrap();
                let t = truths[k.saturating_sub(delay as usize)];
                let (theta, phi) = crate::plant::angles_of(&(t.reflector - t.connection_point));
                assert_eq!(e.connection_point, t.connection_point, "delay {delay}, {k}");
                assert_eq!(e.connection_point_velocity, t.connection_point_velocity);
                assert!((e.reflector - t.reflector).norm() < 1e-14, "{k}");
                assert!(
                    (e.reflector_velocity - t.reflector_velocity).norm() < 1e-13,
                    "{k}"
                );
                assert!((e.theta - theta).abs() < 1e-12 && (e.phi - phi).abs() < 1e-12);
                assert_eq!([e.theta_dot, e.phi_dot], [t.state[8], t.state[9]]);
                plant.step();
                truths.push(plant.truth());
            }
            assert!(truths[60].state[3].abs() > 1e-4, "the push swings the rod");
            assert_eq!(plant.measure(), first, "no readings are sampled");
        }
    }

    /// The rewritten step ([`CableRobot::substep`]) is the one before it
    /// ([`CableRobot::step_before`], the sines and cosines carried over
    /// alike) to the bit: every profile, a push
    /// that makes the winches break away and stick again, a grip that
    /// rests on its pad and a release, two substeps a period.
    #[test]
    fn the_step_is_the_one_before_it_to_the_bit() {
        for (d, substeps) in [
            (Disturbance::Ideal, 1),
            (Disturbance::Sensors, 1),
            (Disturbance::Realistic, 1),
            (Disturbance::Realistic, 2),
        ] {
            let cfg = Config {
                disturbance: d,
                plant_substeps: substeps,
                payloads: vec![crate::payload::PayloadSpec {
                    name: "p".into(),
                    mass: 0.4,
                    position: [0.0, 0.0, 0.7],
                }],
                ..Config::default()
            };
            let mut a = CableRobot::new(&cfg);
            let mut b = a.clone();
            let hold = a.winches.command;
            let mut switches = 0;
            for i in 0..3000 {
                let push = match i / 500 {
                    0 => hold,
                    1 => hold * 1.02 + Vector3::new(0.4, -0.3, 0.0),
                    2 => hold * 0.99 - Vector3::new(0.2, 0.5, 0.0),
                    3 => hold * 1.3,
                    _ => hold,
                };
                if i == 200 {
                    assert_eq!(a.grip(0.005, None), b.grip(0.005, None));
                }
                if i == 2600 {
                    assert_eq!(a.release(), b.release());
                }
                a.command(&push);
                b.command(&push);
                let modes = a.winches.modes;
                a.step();
                b.step_before();
                switches += usize::from(modes != a.winches.modes);
                assert_eq!(a.truth(), b.truth(), "{d:?} x{substeps}, period {i}");
                assert_eq!(a.winches, b.winches, "{d:?} x{substeps}, period {i}");
                assert_eq!(a.support, b.support);
                assert_eq!(a.cable_lengths(), b.unit.2);
            }
            if d == Disturbance::Realistic {
                assert!(switches > 2, "{d:?}: the modes switched {switches} times");
            }
        }
    }

    /// The robot's accelerations ([`Body::accelerations`]) are the
    /// model's ([`PendulumParams::accelerations_trig`]) to rounding, with
    /// and without a force on the reflector, swinging and spinning fast.
    #[test]
    fn the_robots_accelerations_are_the_models() {
        let p = PendulumParams {
            m1: 0.5,
            m2: 0.27,
            l: 0.31,
            g: 9.81,
        };
        let body = Body::of(&p);
        for v in [
            [0.1, -0.2, 1.0, 0.3, -0.4, 0.2, 0.1, -0.3, 1.5, -0.7],
            [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.4, 0.1, 0.5, 2.0, -1.2, -1.0, 0.5, 0.2, -5.5, 8.1],
            [0.0, 0.3, 1.2, -0.01, 0.02, 0.3, 0.0, -0.2, 0.05, -0.02],
        ] {
            let s = PendulumState::from_column_slice(&v);
            let trig = Trig::of(s[3], s[4]);
            let f = Vector3::new(0.3, -1.2, 7.5);
            let f2 = Vector3::new(-0.4, 0.25, 1.7);
            for load in [None, Some(&f2)] {
                let (a, td, pd) = body.accelerations(s[8], s[9], &trig, &f, load);
                let (a0, td0, pd0) =
                    p.accelerations_trig(&s, &trig, &f, load.unwrap_or(&Vector3::zeros()));
                let scale = 1.0 + a0.norm() + td0.abs() + pd0.abs();
                let err = (a - a0).norm() + (td - td0).abs() + (pd - pd0).abs();
                assert!(err < 1e-13 * scale, "{v:?} {load:?}: {err:e}");
            }
        }
    }

    /// The sines and cosines a step carries over stay those of the
    /// state's angles, swinging for 200 s (the resync every
    /// TRIG_RESYNC_STEPS steps and the steps in between).
    #[test]
    fn the_angles_sines_and_cosines_stay_the_states() {
        let mut r = robot(Disturbance::Realistic);
        let mut s = *r.state();
        s[3] = 0.3;
        s[4] = -0.2;
        s[9] = 1.0;
        r.set_state(s);
        let mut worst = 0.0f64;
        let mut resyncs = 0;
        for _ in 0..200_000 {
            r.step();
            resyncs += usize::from(r.trig_age == 0);
            let exact = Trig::of(r.state[3], r.state[4]);
            for (a, b) in [
                (r.trig.st, exact.st),
                (r.trig.ct, exact.ct),
                (r.trig.sp, exact.sp),
                (r.trig.cp, exact.cp),
            ] {
                worst = worst.max((a - b).abs());
            }
        }
        assert_eq!(resyncs, 2000);
        assert!(worst < 1e-14, "{worst:e}");
        assert!(worst > 0.0, "never differed: the series is not used");
        assert!(
            r.state[8].abs().max(r.state[9].abs()) > 1e-3,
            "stopped swinging: {}",
            r.state
        );
    }

    /// The encoders read the robot's own cable lengths where they count
    /// from its pulleys: the readings of the sensors' own geometry, bit for
    /// bit, and with the same draws.
    #[test]
    fn the_encoders_read_the_robots_lengths() {
        let cfg = Config {
            cable_offsets: [1e-4, -2e-4, 3e-5],
            ..Config::default()
        }
        .validated()
        .unwrap();
        let mut plant = SimPlant::new(&cfg);
        let mut other = plant.clone();
        other.robot_lengths = false;
        assert!(plant.robot_lengths);
        let push = plant.applied() + Vector3::new(0.3, -0.2, 0.1);
        plant.apply(&push);
        other.apply(&push);
        for _ in 0..200 {
            plant.step();
            other.step();
            assert_eq!(plant.measure(), other.measure());
        }
    }

    /// Scales all three commands by `1 + eps` from the static forces and
    /// returns how far the connection point rose in 2 s and how many winches
    /// were stuck at the end.
    fn rise_after_scaling(eps: f64) -> (f64, usize) {
        let mut r = robot(Disturbance::Realistic);
        let z0 = r.truth().connection_point.z;
        let f = r.winches.command * (1.0 + eps);
        r.command(&f);
        for _ in 0..2000 {
            r.step();
        }
        let t = r.truth();
        (t.connection_point.z - z0, t.stuck_winches)
    }

    #[test]
    fn a_stuck_winch_holds_until_the_force_difference_exceeds_static_friction() {
        let cfg = Config::default();
        let f_static = cfg.friction.static_n;
        let hold = CableRobot::new(&cfg).winches.command[0];
        // The force difference each winch must hold is eps * hold.
        let eps_break = f_static / hold;
        let (rise, stuck) = rise_after_scaling(0.7 * eps_break);
        assert_eq!(stuck, 3);
        // Held to the pre-sliding deflection, F_s / σ0 (well below a micrometre).
        assert!(rise.abs() < 1e-6, "moved {rise} m while stuck");
        let (rise, _) = rise_after_scaling(1.3 * eps_break);
        assert!(rise > 1e-3, "only rose {rise} m after breakaway");
        // Without friction the same small imbalance moves it at once.
        let mut r = robot(Disturbance::Sensors);
        let f = r.winches.command * (1.0 + 0.7 * eps_break);
        r.command(&f);
        for _ in 0..2000 {
            r.step();
        }
        assert!(r.truth().connection_point.z - 1.0 > 1e-3);
    }

    #[test]
    fn force_lag_is_first_order_with_the_configured_time_constant() {
        let mut r = robot(Disturbance::Sensors);
        let f0 = r.winches.motor;
        let f1 = f0 * 1.1;
        r.command(&f1);
        // 5 periods of 1 ms = one time constant of 5 ms.
        for _ in 0..5 {
            r.step();
        }
        let expect = f1 + (f0 - f1) * (-1.0f64).exp();
        assert!((r.winches.motor - expect).norm() < 1e-12);
    }

    /// A gripped payload still rests on its pad: held with the bare
    /// robot's forces nothing moves; with forces for the heavier robot the
    /// pad lets go as the reflector rises, and the cables carry it all.
    #[test]
    fn a_gripped_payload_passes_its_weight_to_the_rod_as_it_is_lifted() {
        let cfg = Config {
            disturbance: Disturbance::Ideal,
            payloads: vec![crate::payload::PayloadSpec {
                name: "p".into(),
                mass: 0.4,
                position: [0.0, 0.0, 0.7],
            }],
            ..Config::default()
        };
        let mut r = CableRobot::new(&cfg);
        let z0 = r.truth().reflector.z;
        assert_eq!(r.grip(0.005, None), Ok(0));
        assert_eq!(r.params.m2, cfg.m2 + 0.4);
        assert_eq!(r.grip(0.005, None), Err(ActionError::AlreadyHolding));
        for _ in 0..500 {
            r.step();
        }
        assert!(
            (r.truth().reflector.z - z0).abs() < 1e-9,
            "moved on its pad"
        );
        assert!(r.support.is_some());
        let heavy = r
            .geometry
            .forces_for(
                &r.truth().connection_point,
                &Vector3::new(0.0, 0.0, (cfg.total_mass() + 0.4) * cfg.g * 1.01),
            )
            .unwrap();
        r.command(&heavy);
        let mut lowest = f64::INFINITY;
        for _ in 0..1000 {
            r.step();
            lowest = lowest.min(r.truth().reflector.z);
        }
        assert!(r.support.is_none(), "still on its pad");
        assert!(lowest > z0 - 1e-9, "sank {} m", z0 - lowest);
        assert!(r.truth().reflector.z > z0 + LIFT_OFF_M);
        // Set down up there: it stays where it was released.
        let at = r.truth().reflector;
        assert_eq!(r.release(), Ok(0));
        assert_eq!(r.payloads().rest(0), at);
        assert_eq!(r.params.m2, cfg.m2);
        assert_eq!(r.release(), Err(ActionError::NothingHeld));
    }

    #[test]
    fn slack_cable_pushes_nothing() {
        let mut r = robot(Disturbance::Ideal);
        r.command(&Vector3::new(-10.0, -10.0, -10.0));
        r.step();
        // Free fall: the connection point (and the rod, which stays vertical) accelerates at -g.
        let t = r.truth();
        assert!((t.connection_point_velocity.z + 9.81 * 1e-3).abs() < 1e-9);
        assert_eq!(t.tensions, Vector3::zeros());
    }
}
