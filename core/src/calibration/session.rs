//! A calibration as it runs: the procedure of the module doc over one run
//! of the stage engine, whatever drives it.
//!
//! The driver (the server's goals thread over the real or simulated plant,
//! or [`super::run::calibrate`] in simulated time) runs the goal of
//! [`Session::goal_run`] on the stage engine with [`Arrival::Measure`] and hands
//! the session every control period's [`RawSample`] with the stage and the
//! phase the engine is in after that period. The excitations come first:
//! before each, where the driver can, it switches the controller to
//! [`Session::swing_gains`] (the damping off, the connection point held
//! stiff: [`Session::swing_released`]), and the session records the free
//! swing from the step's start for [`FREE_SWING_PERIODS`] pendulum periods
//! after the step (with the damping on, [`SWING_PERIODS`]). Free swings run
//! back to back: the next excitation steps the swinging pendulum on the
//! same gains, and only after the last does the session ask for the
//! poses' gains ([`Session::wants_poses_gains`]: the flat controller, the
//! damping back on) and wait for the rest (with the damping on, each swing
//! ends at rest). Once the swings are measured their rod can go into the
//! loop's model ([`Session::loop_rod`]), and after each reading the
//! geometry the readings so far show ([`Session::loop_geometry`]), on the
//! poses' gains; the poses'
//! legs are least-time, the pendulum at rest at each leg's end
//! ([`Session::poses_gains`]). At each rest pose the session waits
//! until the raw readings are still enough ([`Stillness`]: the reading is
//! kinematic, the pendulum's tilt taken out) and answers
//! [`Answer::Measured`] with the averaged reading kept. Then
//! [`Session::solve`] (off any real-time
//! thread: it simulates the swing dozens of times) fits the statics, each
//! swing on its own (the rod from the reflector on its recorded pivot,
//! [`super::pivot`], `m2` from the swing's momentum, [`super::reaction`],
//! and from each pose's leg's, [`Measured::legs`], weighted by their σ,
//! or where that does not see it within [`MOMENTUM_SIGMA_REL`] the mass
//! split from the replay with that rod), and
//! the statics again with the swings' mean, whose
//! covariance holds their scatter; swings that disagree end the
//! calibration (`swings_prior`: the self-check).
//!
//! [`Arrival::Measure`]: crate::planning::stages::Arrival::Measure

use nalgebra::Vector3;
use serde::Serialize;

use super::fit::{fit_statics, Prior, StaticFit};
use super::pivot::fit_l;
use super::poses::{plan, Plan};
use super::reaction::fit_masses;
use super::still::{PoseReading, RawSample, Stillness};
use super::swing::{fit_swing, Swing};
use super::{CalibrationError, CalibrationResult, Groups, Param, ParameterResult, Request};
use crate::config::gains::Gains;
use crate::config::Config;
use crate::payload::Layout;
use crate::planning::planner::{Frame, GoalSpec};
use crate::planning::stages::{Answer, Arrival, GoalRun, Phase};
use crate::trajectory::{Leg, Profile};

/// Pendulum periods of the swing recorded after the step. With the
/// pendulum damping on, the swing has mostly died out after two: over the
/// experiment's 220 calibrations (`--seeds 10`) records of 8 and 12
/// periods found the rod worse (worst 31 and 38 µm, against 28 µm with 4),
/// 2 periods no worse (worst 23 µm, the masses worst 1.4 % against 1.9 %),
/// and shorter.
pub const SWING_PERIODS: f64 = 2.0;

/// Pendulum periods of a free swing recorded after its step: the driver
/// switched the pendulum damping off for it ([`Session::swing_gains`],
/// [`Session::swing_released`]), so the swing lasts and every period of it
/// carries the rod's frequency. Two periods put the rod within 2-3 µm of
/// the truth (three: 1-4 µm), and take a period less of each swing's
/// downtime (docs/calibration.md).
pub const FREE_SWING_PERIODS: f64 = 2.0;

/// How long each rest reading averages (two halves of the stillness
/// test), s. What swing and creep is left in it is taken out by the
/// reading's tilt ([`super::still`]), so its length is set by the noise
/// alone, whatever the pendulum's period.
pub const READING_S: f64 = 1.2;

/// Pendulum periods of each pose's leg recorded after the reference came
/// to rest, for the masses ([`Measured::legs`]): the pendulum's answer to
/// the leg's end.
pub const LEG_TAIL_PERIODS: f64 = 1.0;

/// How much faster than the model's `limits.v_max` the calibration's legs
/// go: the poses are 0.25-1.3 m apart, most of a leg at the built-in
/// 0.25 m/s was its cruise. Three times lost the long rod on the way to
/// pose 7 (its longest leg, to the region's lowest corner).
pub const LEG_SPEED: f64 = 2.0;

/// How much more than the model's `limits.a_max` the calibration's legs
/// accelerate (twice, with twice the speed, lost the long rod before:
/// docs/calibration.md).
pub const LEG_ACCEL: f64 = 1.5;

/// How long a pose may take to come to rest, s (then the calibration is
/// aborted: the engine's measurement timeout).
pub const POSE_TIMEOUT_S: f64 = 30.0;

/// What the session has measured (the input of [`Session::solve`]).
#[derive(Debug, Clone)]
pub struct Measured {
    /// Each rest pose's reading, then the rest after each swing that ends
    /// in one (the last of free swings run back to back; each swing with
    /// the damping on).
    pub readings: Vec<PoseReading>,
    /// The swings, where asked for.
    pub swings: Vec<Swing>,
    /// For each swing, the reading of the rest it starts from (an index
    /// into `readings`), where it starts at a measured rest: the first
    /// starts where the last ended (the same reference); a free swing run
    /// back to back after another starts in that one's swing.
    pub swing_rests: Vec<Option<usize>>,
    /// Each pose's leg, from its start to [`LEG_TAIL_PERIODS`] after the
    /// reference came to rest, where the masses are asked for: more
    /// records of the robot's momentum ([`super::reaction`]).
    pub legs: Vec<Vec<RawSample>>,
    /// From the first sample to the last, s.
    pub duration_s: f64,
}

/// One excitation as it is measured.
#[derive(Debug, Clone, Default)]
struct Excited {
    samples: Vec<RawSample>,
    /// When the swing's measuring phase began (the step ended).
    since: Option<f64>,
    /// The controller at rest before the step.
    controller: Option<super::swing::AtRest>,
    /// The rest after it, where it ends in one.
    after: Option<PoseReading>,
    /// It is measured (its record complete, and the rest after it read
    /// where it ends in one).
    done: bool,
    /// The driver runs it with the damping off ([`Session::swing_released`]).
    free: bool,
    /// Its record is complete (a free swing's samples end there).
    recorded: bool,
}

/// Where one stage's time went (the driver's clock, s): the leg from
/// `start` to `arrived` (the reference at rest), then the wait for the
/// reading (for a swing: its record, the damping back, the settle) until
/// `reading`, the reading averaged until `end`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// The stage's first period.
    pub start: f64,
    /// The reference came to rest (the engine's measuring phase began).
    pub arrived: f64,
    /// The averaged reading began.
    pub reading: f64,
    /// The stage was measured.
    pub end: f64,
}

impl StageTimes {
    /// The leg, s.
    pub fn leg_s(&self) -> f64 {
        self.arrived - self.start
    }
    /// From the reference at rest to the reading, s.
    pub fn wait_s(&self) -> f64 {
        self.reading - self.arrived
    }
    /// The reading, s.
    pub fn reading_s(&self) -> f64 {
        self.end - self.reading
    }
}

/// What a stage of the goal is: the excitations come first, then the poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Excitation `j`.
    Swing(usize),
    /// Pose `i`.
    Pose(usize),
}

/// How far the swings' rod may lie from the model's for the loop to take
/// it ([`Session::loop_rod`]), relative.
pub const LOOP_ROD_REL: f64 = 0.1;

/// How far a pulley coordinate or a zero of that geometry may lie from
/// the model's for the loop to take it, m.
pub const LOOP_GEOMETRY_MAX_M: f64 = 0.05;

/// How far that geometry must move a pulley coordinate or a zero from the
/// loop's model for the loop to take it, m: less disagrees with the
/// trackers by well under what the stillness test lets a reading spread
/// (`still::SPREAD_FLOOR_M`, 0.3 mm). From the model's pulleys 3 or 10 mm off
/// the geometry moves by millimetres over the first four or five readings,
/// then by 1-60 µm a reading (heavy, the `downtime` cell, docs/calibration.md).
pub const LOOP_GEOMETRY_MIN_M: f64 = 100e-6;

/// One calibration's procedure (module doc).
#[derive(Debug, Clone)]
pub struct Session {
    model: Config,
    gains: Gains,
    groups: Groups,
    plan: Plan,
    profile: Profile,
    period_s: f64,
    readings: Vec<Option<PoseReading>>,
    still: Option<(usize, Stillness)>,
    excited: Vec<Excited>,
    first: Option<f64>,
    last: f64,
    /// [`Session::loop_rod`] was given.
    rod_given: bool,
    /// The rod it gave, where it gave one.
    loop_l: Option<f64>,
    /// How many readings [`Session::loop_geometry`] last fitted.
    geometry_at: Option<usize>,
    /// The model [`Session::loop_geometry`] last gave.
    loop_model: Option<Config>,
    /// Since when (the last sample's time) the driver runs
    /// [`Session::poses_gains`] ([`Session::poses_gains_taken`]).
    poses_on: Option<f64>,
    /// Each stage's times (excitations, then poses), where begun.
    times: Vec<Option<StageTimes>>,
    /// Each pose's leg as recorded ([`Measured::legs`]).
    legs: Vec<Vec<RawSample>>,
}

impl Session {
    /// A calibration of the robot of `model` (run by the controller of
    /// `gains`, reference `profile`) as `req` asks; the error names the
    /// request's field.
    pub fn new(model: &Config, gains: &Gains, req: &Request) -> Result<Self, CalibrationError> {
        let plan = plan(model, req)?;
        let n = plan.poses.len();
        let k = plan.excitation.len();
        Ok(Self {
            model: model.clone(),
            gains: gains.clone(),
            groups: req.groups,
            profile: gains.controller.profile(),
            period_s: 2.0 * std::f64::consts::PI * (model.l / model.g).sqrt(),
            plan,
            readings: vec![None; n],
            still: None,
            excited: vec![Excited::default(); k],
            first: None,
            last: 0.0,
            rod_given: false,
            loop_l: None,
            geometry_at: None,
            loop_model: None,
            poses_on: None,
            times: vec![None; n + k],
            legs: vec![Vec::new(); if req.groups.masses { n } else { 0 }],
        })
    }

    /// The goals to run, one after the other: the excitations (planned
    /// with the run's own profile: they run on [`Session::swing_gains`],
    /// or on the run's gains where the driver does not switch), then the
    /// poses, planned for [`Session::poses_gains`]: on the flat
    /// controller each leg least-time (`min_time`), which ends with the
    /// pendulum at rest by construction, so a pose's reading does not wait
    /// for the damping.
    pub fn specs(&self) -> [GoalSpec; 2] {
        let poses = self.poses_gains().controller.profile();
        let timing = if poses == Profile::Nonic {
            crate::config::Timing::MinTime
        } else {
            crate::config::Timing::Default
        };
        self.plan.specs(self.profile, (poses, timing))
    }

    /// The goals of [`Session::specs`] planned from `from` (the reference
    /// at rest; the poses from where the excitations end) for the cell's
    /// `payloads`, as one run on the stage engine, each stage ending in a
    /// measurement ([`POSE_TIMEOUT_S`]). `Err` when a pose cannot be
    /// reached.
    pub fn goal_run(
        &self,
        from: Vector3<f64>,
        payloads: &crate::payload::Layout,
    ) -> Result<GoalRun, CalibrationError> {
        let mut stages = Vec::new();
        // No excitations where neither the rod nor the masses are asked for.
        for spec in self.specs().into_iter().filter(|s| !s.legs.is_empty()) {
            let start = stages
                .last()
                .map_or(from, |s: &crate::planning::planner::Stage| s.path.end());
            // A least-time leg is bound by the cable forces and the limits
            // the config sets (`Limits::given`); the others by the legs'.
            let model = match spec.timing {
                Some(crate::config::Timing::MinTime) => self.model.clone(),
                _ => self.legs_model(),
            };
            stages.extend(spec.plan(&model, start, payloads).map_err(|e| {
                CalibrationError::Measurement(format!("the poses cannot be reached: {e}"))
            })?);
        }
        Ok(GoalRun::new(
            stages,
            Arrival::Measure {
                timeout_s: POSE_TIMEOUT_S,
            },
        ))
    }

    /// The model the legs (and the excitations' steps) are planned on: the
    /// model with its reference's speed and acceleration limits
    /// [`LEG_SPEED`] and [`LEG_ACCEL`] times its own.
    fn legs_model(&self) -> Config {
        Config {
            limits: crate::config::Limits {
                v_max: self.model.limits.v_max * LEG_SPEED,
                a_max: self.model.limits.a_max * LEG_ACCEL,
                ..self.model.limits
            },
            ..self.model.clone()
        }
    }

    /// What it identifies.
    pub fn groups(&self) -> Groups {
        self.groups
    }

    /// The planned poses, m.
    pub fn poses(&self) -> &[Vector3<f64>] {
        &self.plan.poses
    }

    /// How many stages the goal has.
    pub fn stages(&self) -> usize {
        self.plan.poses.len() + self.plan.excitation.len()
    }

    /// Stages measured so far (poses, then swings).
    pub fn measured_stages(&self) -> usize {
        self.readings.iter().filter(|r| r.is_some()).count()
            + self.excited.iter().filter(|e| e.done).count()
    }

    /// The measured readings so far (where the reflector rested, by the
    /// trackers), m.
    pub fn readings(&self) -> impl Iterator<Item = &PoseReading> {
        self.readings.iter().flatten()
    }

    /// Feeds the stillness test of stage `k`; its reading once still.
    fn still(&mut self, k: usize, s: &RawSample) -> Option<PoseReading> {
        let sig = self.model.effective_sensors();
        let (half, dt) = (0.5 * READING_S, self.model.dt());
        let fresh = || Stillness::new(half, dt, sig.cable_sigma_m, sig.tracker_sigma_m);
        let (at, still) = self.still.get_or_insert_with(|| (k, fresh()));
        if *at != k {
            *at = k;
            *still = fresh();
        }
        let r = still.push(s)?;
        self.still = None;
        Some(r)
    }

    /// One control period's sample, with the engine's stage and phase after
    /// it: `Some(Measured)` once the pose or the swing is measured.
    pub fn sample(
        &mut self,
        s: &RawSample,
        stage: Option<usize>,
        phase: Option<Phase>,
    ) -> Option<Answer> {
        self.first.get_or_insert(s.time);
        self.last = s.time;
        let k = stage?;
        let dt = self.model.dt();
        if let Some(t) = self.times.get_mut(k) {
            let t = t.get_or_insert(StageTimes {
                start: s.time,
                arrived: f64::NAN,
                reading: f64::NAN,
                end: f64::NAN,
            });
            if phase == Some(Phase::Measuring) && t.arrived.is_nan() {
                t.arrived = s.time;
            }
        }
        let done = |times: &mut Vec<Option<StageTimes>>, r: &PoseReading| {
            if let Some(Some(t)) = times.get_mut(k) {
                t.end = r.time;
                t.reading = r.time - f64::from(r.samples) * dt;
            }
        };
        let j = match self.role(k)? {
            Role::Pose(i) => {
                let arrived = self
                    .times
                    .get(k)
                    .copied()
                    .flatten()
                    .map_or(f64::NAN, |t| t.arrived);
                let tail = LEG_TAIL_PERIODS * self.period_s;
                if let Some(leg) = self.legs.get_mut(i) {
                    if self.readings[i].is_none() && (arrived.is_nan() || s.time - arrived <= tail)
                    {
                        leg.push(*s);
                    }
                }
                if phase != Some(Phase::Measuring) || self.readings[i].is_some() {
                    return None;
                }
                let r = self.still(k, s)?;
                done(&mut self.times, &r);
                self.readings[i] = Some(r);
                return Some(Answer::Measured);
            }
            Role::Swing(j) => j,
        };
        // An excitation: every sample from the step's first period on,
        // until still again after at least SWING_PERIODS periods.
        let period = self.period_s;
        let last = j + 1 == self.excited.len();
        let e = self.excited.get_mut(j)?;
        if e.done {
            return None;
        }
        if !(e.free && e.recorded) {
            e.samples.push(*s);
        }
        if phase != Some(Phase::Measuring) {
            return None;
        }
        let since = *e.since.get_or_insert(s.time);
        let periods = if e.free {
            FREE_SWING_PERIODS
        } else {
            SWING_PERIODS
        };
        if s.time - since < periods * period {
            return None;
        }
        e.recorded = true;
        if e.free && !last {
            // Back to back: the next excitation steps the swinging
            // pendulum on the same gains, its record starting from the
            // state this one left (the rod's fit on the pivot and the
            // momentum fit both take the state the record begins in).
            e.done = true;
            if let Some(Some(t)) = self.times.get_mut(k) {
                t.reading = s.time;
                t.end = s.time;
            }
            if let Some(next) = self.excited.get_mut(j + 1) {
                next.free = true;
            }
            return Some(Answer::Measured);
        }
        if last && self.poses_on.is_none() {
            // The poses' gains first ([`Session::wants_poses_gains`]: for a
            // free swing the damping back on), so the rest read is the one
            // the poses' controller holds.
            return None;
        }
        let r = self.still(k, s)?;
        done(&mut self.times, &r);
        self.excited[j].after = Some(r);
        self.excited[j].done = true;
        Some(Answer::Measured)
    }

    /// Where each stage's time went, in the goal's order (the excitations,
    /// then the poses), for the stages measured.
    pub fn times(&self) -> Vec<StageTimes> {
        self.times
            .iter()
            .flatten()
            .filter(|t| t.end.is_finite())
            .copied()
            .collect()
    }

    /// What stage `k` of the goal is.
    fn role(&self, k: usize) -> Option<Role> {
        let (m, n) = (self.plan.excitation.len(), self.plan.poses.len());
        if k < m {
            Some(Role::Swing(k))
        } else if k < m + n {
            Some(Role::Pose(k - m))
        } else {
            None
        }
    }

    /// The excitation that starts next (after the stages measured so far).
    fn next_swing(&self) -> Option<usize> {
        match self.role(self.measured_stages()) {
            Some(Role::Swing(j)) => Some(j),
            _ => None,
        }
    }

    /// Stage `k` in words: `pose i of n`, `excitation j of m`.
    pub fn stage_name(&self, k: usize) -> String {
        match self.role(k) {
            Some(Role::Pose(i)) => format!("pose {} of {}", i + 1, self.plan.poses.len()),
            Some(Role::Swing(j)) => {
                format!("excitation {} of {}", j + 1, self.plan.excitation.len())
            }
            None => format!("stage {} of {}", k + 1, self.stages()),
        }
    }

    /// Once the swings are measured, before the first pose: the rod they
    /// show, each on its recorded pivot ([`super::pivot`]) through the
    /// model's pulleys and zeros (the statics come later), their mean; once
    /// (`None` after, and where the rod is not asked for or no swing
    /// fits). The driver gives it to the loop's model before the poses are
    /// visited: a model whose rod is some per cent off (the damping tuned
    /// to another pendulum) may not hold the robot at rest at the
    /// region's edges. The fits do not use it: they start from the model.
    pub fn loop_rod(&mut self) -> Option<f64> {
        let ready = self.groups.l
            && !self.rod_given
            && !self.excited.is_empty()
            && self.excited.iter().all(|e| e.done);
        if !ready {
            return None;
        }
        self.rod_given = true;
        let on_model = StaticFit::of_model(&self.model);
        let rods: Vec<f64> = self
            .excited
            .iter()
            .filter_map(|e| fit_l(&self.model, &on_model, &e.samples).ok())
            .map(|p| p.values[0])
            .filter(|l| (l / self.model.l - 1.0).abs() < LOOP_ROD_REL)
            .collect();
        let l = (!rods.is_empty()).then(|| rods.iter().sum::<f64>() / rods.len() as f64);
        self.loop_l = l;
        l
    }

    /// Once the swings are measured, and again after each pose: the
    /// loop's model with the pulleys and the encoders' zeros the readings
    /// so far show (the statics of the rest after the swings and the poses
    /// measured, on the swings' rod where [`Session::loop_rod`] gave one,
    /// the combinations they do not see yet at the model's values); once a
    /// reading (`None` until another is measured, where neither the pulleys
    /// nor the zeros are asked for, or where the fit fails or moves a
    /// pulley or a zero by more than [`LOOP_GEOMETRY_MAX_M`]). The driver
    /// gives it to the loop's model at rest before the next leg, as the
    /// swings' rod.
    ///
    /// Why: the loop puts the connection point by the encoders through the
    /// model's pulleys and zeros and the reflector by the trackers, and the
    /// horizontal integrators, a second after the robot has arrived
    /// (`control::INTEGRAL_DELAY`), pull it until the trackers' reflector
    /// is at the reference. With the model's pulleys 10 mm off, the two
    /// disagree by millimetres that differ from pose to pose, and that pull
    /// (up to 10 mm between a reading's halves) was what half of the poses
    /// waited for, 1.7-2.6 s each (docs/calibration.md, "Downtime"). On
    /// the geometry the readings so far fit, the two agree near the poses
    /// read, the robot arrives where the integrators hold it, and the
    /// first window after it arrives is read. The fits do not use it: they
    /// start from the model, and the readings are the raw sensors'.
    pub fn loop_geometry(&mut self) -> Option<Config> {
        let readings: Vec<PoseReading> = self
            .excited
            .iter()
            .filter_map(|e| e.after)
            .chain(self.readings.iter().flatten().copied())
            .collect();
        let ready = (self.groups.pulleys || self.groups.cable_offsets)
            && self.excited.iter().all(|e| e.done)
            && !readings.is_empty()
            && self.geometry_at.is_none_or(|n| readings.len() > n);
        if !ready {
            return None;
        }
        self.geometry_at = Some(readings.len());
        let on_rod = Config {
            l: self.loop_l.unwrap_or(self.model.l),
            ..self.model.clone()
        };
        let groups = Groups {
            l: false,
            masses: false,
            ..self.groups
        };
        let fit = fit_statics(&on_rod, &readings, groups, None).ok()?;
        // The loop's model now: the last one given, or the model on the rod.
        let now = self.loop_model.clone().unwrap_or_else(|| on_rod.clone());
        let mut model = now.clone();
        let mut moved = 0.0f64;
        for (i, p) in Param::ALL.iter().enumerate().take(12) {
            let v = fit.theta[i];
            if !v.is_finite() || (v - p.get(&on_rod)).abs() > LOOP_GEOMETRY_MAX_M {
                return None;
            }
            moved = moved.max((v - p.get(&now)).abs());
            p.set(&mut model, v);
        }
        // A geometry that hardly moves is not worth the loop's restart (its
        // integrators and its estimate of the masses start again).
        if moved < LOOP_GEOMETRY_MIN_M {
            return None;
        }
        self.loop_model = Some(model.clone());
        Some(model)
    }

    /// The loop's model as [`Session::loop_geometry`] last gave it, where it
    /// has.
    pub fn loop_model(&self) -> Option<&Config> {
        self.loop_model.as_ref()
    }

    /// Whether the driver should hand over a copy of the controller now
    /// ([`Session::controller_before_swing`]) and switch to
    /// [`Session::swing_gains`]: a stage has just been measured and an
    /// excitation starts next from rest (the first; a free swing's next
    /// follows it back to back on the same gains, and has no rest to be
    /// replayed from).
    pub fn wants_controller(&self) -> bool {
        self.next_swing()
            .filter(|&j| j == 0 || self.excited[j - 1].after.is_some())
            .and_then(|j| self.excited.get(j))
            .is_some_and(|e| e.controller.is_none() && e.samples.is_empty())
    }

    /// The gains a free swing runs on: the model's position loop alone
    /// (`el`: exact linearization of the connection point with the
    /// geometric feed-forward, whose horizontal reflector integrals hold
    /// their value), whatever the calibration runs otherwise: the pendulum
    /// damping off, the connection point held stiff, the pendulum free.
    pub fn swing_gains(&self) -> Gains {
        Gains {
            controller: crate::config::ControllerKind::El,
            ..self.gains.clone()
        }
    }

    /// The model calibrated (the loop's, before [`Session::loop_rod`]).
    pub fn model(&self) -> &Config {
        &self.model
    }

    /// The gains the calibration runs on otherwise (to switch back to).
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The driver has switched to [`Session::swing_gains`] for the
    /// excitation that starts next (where [`Session::wants_controller`],
    /// before [`Session::controller_before_swing`], so the copy replayed
    /// is the one that swings): its swing is recorded for
    /// [`FREE_SWING_PERIODS`] after the step (the last one's, then
    /// [`Session::wants_poses_gains`]). A driver that does not switch gets the
    /// swing with the damping on, recorded for [`SWING_PERIODS`].
    pub fn swing_released(&mut self) {
        if let Some(e) = self.next_swing().and_then(|j| self.excited.get_mut(j)) {
            e.free = true;
        }
    }

    /// The gains the poses run on: the flat controller with the run's
    /// gains. Its least-time legs (the reflector the flat output, the
    /// swings' rod in its model after [`Session::loop_rod`]) end with the
    /// pendulum hanging still, where the paper's schemes' cubic legs left
    /// it swinging by centimetres at the leg's end and each pose waited
    /// 0.9-2.9 s for the damping (docs/calibration.md, "Downtime"). The
    /// driver switches to them where [`Session::wants_poses_gains`] and
    /// builds the loop's controller on the swings' rod with them; the
    /// run's own gains ([`Session::gains`]) are the loop's again once the
    /// calibration has ended.
    pub fn poses_gains(&self) -> Gains {
        Gains {
            controller: crate::config::ControllerKind::Flat,
            ..self.gains.clone()
        }
    }

    /// Whether the driver should switch to [`Session::poses_gains`] now
    /// (once the reference is at rest: a controller is switched only
    /// there), and say so with [`Session::poses_gains_taken`]: once every
    /// excitation's swing is recorded (after a free swing this puts the
    /// damping back on; the rest after the last swing is read only then),
    /// or at the start where there is none. Once: the poses' legs are
    /// planned for those gains ([`Session::specs`]).
    pub fn wants_poses_gains(&self) -> bool {
        self.poses_on.is_none() && self.excited.iter().all(|e| e.recorded)
    }

    /// The driver runs [`Session::poses_gains`] (the last swing's record
    /// is complete, or there is none: [`Session::wants_poses_gains`]).
    pub fn poses_gains_taken(&mut self) {
        if self.excited.iter().all(|e| e.recorded) {
            self.poses_on.get_or_insert(self.last);
        }
    }

    /// When the driver took [`Session::poses_gains`]: the time of the last
    /// sample before ([`Session::poses_gains_taken`]), where it has.
    pub fn poses_gains_since(&self) -> Option<f64> {
        self.poses_on
    }

    /// The controller at rest just before the next excitation
    /// ([`crate::control::Controller::at_rest`]), which the swing's fit
    /// replays.
    pub fn controller_before_swing(&mut self, c: crate::control::Controller) {
        if let Some(e) = self.next_swing().and_then(|j| self.excited.get_mut(j)) {
            e.controller = super::swing::AtRest::new(c);
        }
    }

    /// What was measured.
    pub fn measured(&self) -> Result<Measured, CalibrationError> {
        let mut readings: Vec<PoseReading> = self.readings.iter().flatten().copied().collect();
        if readings.len() < self.plan.poses.len() {
            return Err(CalibrationError::Measurement(format!(
                "{} of {} poses were measured",
                readings.len(),
                self.plan.poses.len()
            )));
        }
        let mut swings = Vec::new();
        let mut ends = Vec::new();
        // The last excitation ends where the first began.
        let mut from = self.plan.excitation.last().copied();
        for (to, e) in self.plan.excitation.iter().zip(&self.excited) {
            let (Some(start), true) = (from, e.done) else {
                break;
            };
            let path = GoalSpec::new(
                vec![Leg {
                    target: *to,
                    duration: None,
                }],
                vec![None],
                Frame::Reflector,
                self.profile,
            )
            .with_timing(Some(crate::config::Timing::Default))
            .plan(&self.legs_model(), start, &Layout::new(&[]))
            .map(|mut stages| stages.remove(0).path)
            .map_err(|e| CalibrationError::Fit(format!("the excitation: {e}")))?;
            swings.push(Swing {
                samples: e.samples.clone(),
                path,
                rest: Vector3::zeros(),
                controller: e.controller.clone(),
            });
            ends.push(e.after.map(|after| {
                readings.push(after);
                readings.len() - 1
            }));
            from = Some(*to);
        }
        // Each swing starts from the rest the one before it ended in (the
        // first from the last's: the same reference), where there is one.
        let n = ends.len();
        let swing_rests = (0..n).map(|k| ends[(k + n - 1) % n]).collect();
        Ok(Measured {
            readings,
            swings,
            swing_rests,
            legs: self.legs.clone(),
            duration_s: self.last - self.first.unwrap_or(self.last),
        })
    }

    /// Fits what was measured (module doc): the result, or why not.
    pub fn solve(&self, measured: &Measured) -> Result<CalibrationResult, CalibrationError> {
        solve(&self.model, &self.gains, self.groups, measured)
    }
}

/// How far apart the swings' estimates of the rod may lie (largest −
/// smallest) before the calibration is given up, m.
pub const SWING_L_SPREAD_M: f64 = 500e-6;

/// How far apart their estimates of the mass split `m2 − m1` may lie,
/// relative to `m1 + m2`.
pub const SWING_SPLIT_SPREAD_REL: f64 = 0.05;

/// Student's t, two-sided 95 %, for 1 to 10 degrees of freedom.
const T95: [f64; 10] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
];

/// The swings fitted one by one (with the rest each starts from, where it
/// starts at one: the replay's start), each an independent estimate of
/// the rod and the mass split: their mean, with a covariance that holds the
/// scatter between them (the sample covariance of the mean, widened by
/// Student's t for so few swings, so that 3 σ spans the 95 % interval of
/// the mean) beside the fits' own; `Err` (the calibration aborted) when fewer than two fit or
/// they disagree beyond [`SWING_L_SPREAD_M`] / [`SWING_SPLIT_SPREAD_REL`]:
/// one swing does not predict the next, so none of them is reported.
fn swings_prior(
    model: &Config,
    gains: &Gains,
    first: &StaticFit,
    (swings, rests): (&[Swing], &[Option<Vector3<f64>>]),
    legs: &[Vec<RawSample>],
    groups: Groups,
) -> Result<Prior, CalibrationError> {
    let mut momentum = None;
    if groups.masses {
        match momentum_prior(model, first, swings, legs, groups) {
            Ok(p) => return Ok(p),
            Err(why) => momentum = Some(why),
        }
    }
    let mut fits = Vec::new();
    let mut failed = Vec::new();
    // The replay starts its plant at rest where the stage before ended, so
    // only a swing that starts at a measured rest is replayed: the first
    // swing starts where the calibration began, a hold the statics did not
    // measure (its integrators still settling), so it is replayed only
    // where it is one of two.
    let at_rest: Vec<(usize, Swing)> = swings
        .iter()
        .zip(rests)
        .enumerate()
        .filter_map(|(k, (s, r))| r.map(|rest| (k, Swing { rest, ..s.clone() })))
        .collect();
    let skip = usize::from(at_rest.len() > 2);
    if at_rest.len() < 2 {
        failed.push(format!(
            "{} of {} swings start at a measured rest, where the replay starts",
            at_rest.len(),
            swings.len()
        ));
    }
    for (k, s) in at_rest.iter().skip(skip) {
        match one_swing(model, gains, first, s, groups) {
            Ok(p) => fits.push(p),
            Err(e) => failed.push(format!("swing {}: {e}", k + 1)),
        }
    }
    if fits.len() < 2.min(swings.len()) || (fits.is_empty() && !swings.is_empty()) {
        let before = momentum.map_or(String::new(), |m| format!("the momentum: {m}; then "));
        return Err(CalibrationError::Fit(format!(
            "{before}fewer than two swings fitted ({})",
            failed.join("; ")
        )));
    }
    combine(&fits, first.theta[13] + first.theta[14])
}

/// How well the swings' momentum must see `m2` (its σ relative to it,
/// the fits' own and the swings' scatter) to be taken instead of the
/// closed loop's replay: where the pendulum's reaction is small against
/// the drums' friction (a light reflector on a heavy connection point)
/// the replay's split is used.
pub const MOMENTUM_SIGMA_REL: f64 = 0.02;

/// The rod on each swing's pivot and `m2` from each swing's momentum
/// ([`super::reaction`]), combined as [`combine`] does, then `m2` again
/// with each pose's leg's momentum (`legs`; a leg that does not fit is left
/// out), weighted by their variances ([`weighted`]); `Err` (why) where a
/// swing does not fit, they disagree, or `m2`'s σ exceeds
/// [`MOMENTUM_SIGMA_REL`] (then the replay decides the split).
fn momentum_prior(
    model: &Config,
    first: &StaticFit,
    swings: &[Swing],
    legs: &[Vec<RawSample>],
    groups: Groups,
) -> Result<Prior, String> {
    let mut fits = Vec::new();
    for (k, s) in swings.iter().enumerate() {
        let m2 = fit_masses(model, first, &s.samples)
            .map_err(|e| format!("swing {}: {e}", k + 1))?
            .m2_prior();
        let p = if groups.l {
            let rod =
                fit_l(model, first, &s.samples).map_err(|e| format!("swing {}: {e}", k + 1))?;
            let mut cov = nalgebra::DMatrix::zeros(2, 2);
            cov[(0, 0)] = rod.cov[(0, 0)];
            cov[(1, 1)] = m2.cov[(0, 0)];
            Prior {
                rows: vec![rod.rows[0].clone(), m2.rows[0].clone()],
                values: vec![rod.values[0], m2.values[0]],
                cov,
            }
        } else {
            m2
        };
        fits.push(p);
    }
    if fits.len() < 2 {
        return Err("fewer than two swings".into());
    }
    // The spread is judged against the model's total: the first statics'
    // masses are free along the split they cannot see.
    let mut p = combine(&fits, model.m1 + model.m2).map_err(|e| e.to_string())?;
    let k = p.values.len() - 1;
    // The poses' legs: more of the same equation, each weighted by its σ
    // with the swings'.
    let mut each: Vec<(f64, f64)> = fits.iter().map(|f| (f.values[k], f.cov[(k, k)])).collect();
    let before = each.len();
    each.extend(
        legs.iter()
            .filter_map(|l| fit_masses(model, first, l).ok())
            .map(|m| (m.values[1], m.cov[1][1])),
    );
    if each.len() > before {
        let (m2, var) = weighted(&each);
        p.values[k] = m2;
        for j in 0..p.values.len() {
            p.cov[(j, k)] = 0.0;
            p.cov[(k, j)] = 0.0;
        }
        p.cov[(k, k)] = var;
    }
    let sigma = p.cov[(k, k)].sqrt();
    if sigma <= MOMENTUM_SIGMA_REL * p.values[k] {
        Ok(p)
    } else {
        Err(format!(
            "m2 {:.6} kg with a sigma of {sigma:.6} kg, above {} %",
            p.values[k],
            MOMENTUM_SIGMA_REL * 100.0
        ))
    }
}

/// Estimates `(value, variance)` of one quantity as one: their mean
/// weighted by the inverse variances, and its variance, the weights' own
/// plus the weighted scatter of the mean (widened by Student's t as in
/// [`combine`]), so a σ that is too small for its scatter does not make
/// the mean look better than the estimates agree.
fn weighted(each: &[(f64, f64)]) -> (f64, f64) {
    let w: Vec<f64> = each.iter().map(|(_, v)| 1.0 / v.max(1e-30)).collect();
    let sw: f64 = w.iter().sum();
    let mean = each.iter().zip(&w).map(|((x, _), w)| w * x).sum::<f64>() / sw;
    let n = each.len();
    if n < 2 {
        return (mean, 1.0 / sw);
    }
    let scatter = each
        .iter()
        .zip(&w)
        .map(|((x, _), w)| w * (x - mean).powi(2))
        .sum::<f64>()
        / ((n - 1) as f64 * sw);
    let t = T95.get(n - 2).copied().unwrap_or(1.96);
    let widen = (t / 3.0).max(1.0).powi(2);
    (mean, 1.0 / sw + widen * scatter)
}

/// One swing's estimate: the rod from the reflector on its recorded pivot
/// ([`fit_l`], no controller in the model), then, where the masses are
/// asked for, the split `m2 − m1` from the closed loop's replay
/// ([`fit_swing`]) with the rod held at that value (the replay's own rod
/// trades against what it does not reproduce: docs/calibration.md).
fn one_swing(
    model: &Config,
    gains: &Gains,
    first: &StaticFit,
    swing: &Swing,
    groups: Groups,
) -> Result<Prior, CalibrationError> {
    if !groups.l {
        return fit_swing(model, gains, first, std::slice::from_ref(swing), groups);
    }
    let rod = fit_l(model, first, &swing.samples)?;
    if !groups.masses {
        return Ok(rod);
    }
    // The statics' geometry on that rod: every pulley's height moves with
    // it (the statics see `p_iz − l`).
    let l = rod.values[0];
    let mut on_rod = first.clone();
    let dl = l - on_rod.theta[12];
    for i in 0..3 {
        on_rod.theta[3 * i + 2] += dl;
    }
    on_rod.theta[12] = l;
    let split = fit_swing(
        model,
        gains,
        &on_rod,
        std::slice::from_ref(swing),
        Groups { l: false, ..groups },
    )?;
    let mut cov = nalgebra::DMatrix::zeros(2, 2);
    cov[(0, 0)] = rod.cov[(0, 0)];
    cov[(1, 1)] = split.cov[(0, 0)];
    Ok(Prior {
        rows: vec![rod.rows[0].clone(), split.rows[0].clone()],
        values: vec![l, split.values[0]],
        cov,
    })
}

/// The swings' estimates `fits` (at least one, alike in their rows) as one
/// (see [`swings_prior`]); `total` is `m1 + m2`, which the mass split's
/// spread is judged against.
fn combine(fits: &[Prior], total: f64) -> Result<Prior, CalibrationError> {
    let n = fits.len();
    let k = fits[0].values.len();
    let nf = n as f64;
    let mean: Vec<f64> = (0..k)
        .map(|j| fits.iter().map(|f| f.values[j]).sum::<f64>() / nf)
        .collect();
    for (j, row) in fits[0].rows.iter().enumerate() {
        let (lo, hi) = fits
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), f| {
                (a.min(f.values[j]), b.max(f.values[j]))
            });
        let is_l = row.iter().any(|(p, _)| *p == Param::L);
        let is_m2 = row.len() == 1 && row[0].0 == Param::M2;
        let (limit, what) = if is_l {
            (SWING_L_SPREAD_M, "the rod")
        } else if is_m2 {
            (SWING_SPLIT_SPREAD_REL * total, "m2")
        } else {
            (SWING_SPLIT_SPREAD_REL * total, "the mass split m2 - m1")
        };
        if hi - lo > limit {
            let list: Vec<String> = fits.iter().map(|f| format!("{:.6}", f.values[j])).collect();
            return Err(CalibrationError::Fit(format!(
                "the self-check: the swings disagree on {what} ({}, spread {:.6} > {limit:.6}): \
                 the swing's fit does not predict a repeated swing",
                list.join(", "),
                hi - lo
            )));
        }
    }
    let t = T95.get(n.saturating_sub(2)).copied().unwrap_or(1.96);
    let widen = (t / 3.0).max(1.0).powi(2);
    let cov = nalgebra::DMatrix::from_fn(k, k, |a, b| {
        let own = fits.iter().map(|f| f.cov[(a, b)]).sum::<f64>() / (nf * nf);
        let scatter = if n > 1 {
            fits.iter()
                .map(|f| (f.values[a] - mean[a]) * (f.values[b] - mean[b]))
                .sum::<f64>()
                / ((nf - 1.0) * nf)
        } else {
            0.0
        };
        own + widen * scatter
    });
    Ok(Prior {
        rows: fits[0].rows.clone(),
        values: mean,
        cov,
    })
}

/// The fits of [`Session::solve`], on their own (the model, the gains that
/// ran, what to identify, what was measured).
pub fn solve(
    model: &Config,
    gains: &Gains,
    groups: Groups,
    measured: &Measured,
) -> Result<CalibrationResult, CalibrationError> {
    let readings = &measured.readings;
    let fit: StaticFit = if groups.dynamic() && !measured.swings.is_empty() {
        // The statics with the rod held, the swings on their geometry,
        // then the statics again with the swings' estimate.
        let first = fit_statics(model, readings, Groups { l: false, ..groups }, None)?;
        // A swing starts at rest where the stage before it ended in one
        // (`None`: it follows another back to back).
        let rests: Vec<Option<Vector3<f64>>> = (0..measured.swings.len())
            .map(|k| {
                let i = measured.swing_rests.get(k).copied().flatten()?;
                first.r2.get(i).copied()
            })
            .collect();
        let prior = swings_prior(
            model,
            gains,
            &first,
            (&measured.swings, &rests),
            &measured.legs,
            groups,
        )?;
        fit_statics(model, readings, groups, Some(&prior))?
    } else {
        fit_statics(model, readings, groups, None)?
    };
    statics_check(model, readings, &fit)?;
    let parameters = fit
        .free
        .iter()
        .enumerate()
        .map(|(k, p)| ParameterResult {
            name: p.name(),
            model: p.get(model),
            identified: fit.theta[Param::ALL.iter().position(|q| q == p).unwrap_or(0)],
            sigma: fit.cov[(k, k)].max(0.0).sqrt(),
        })
        .collect();
    Ok(CalibrationResult {
        parameters,
        residual_rms_before: fit.before,
        residual_rms_after: fit.after,
        condition_number: fit.condition_number,
        unidentifiable: fit.unidentifiable,
        duration_s: measured.duration_s,
        poses_m: fit.r2.iter().map(|r| (*r).into()).collect(),
    })
}

/// How many times what the sensors' noise leaves in a reading the statics'
/// residual RMS after the fit may be (cables and trackers each, beside
/// [`STATICS_RESIDUAL_FLOOR_M`]) before the calibration is given up.
pub const STATICS_RESIDUAL_FACTOR: f64 = 5.0;

/// The least residual RMS after the fit taken as disagreement, m (a noiseless
/// cell's readings agree to well under it).
pub const STATICS_RESIDUAL_FLOOR_M: f64 = 0.5e-6;

/// The self-check of the statics: the rest readings must agree with one
/// geometry within the noise they carry. A reading's mean carries the
/// sensor's σ times `√(3/(2n))` over its `n` samples (the `sin²` weights);
/// over the experiment's 240 calibrations the cables' residual RMS after
/// the fit stays within 0.44 µm (the encoders' 10 µm averaged to 0.35 µm).
/// Readings that do not fit one geometry leave more: over the UDP link on a
/// loaded machine, with the readings on the loop's clock, 4.6-12.5 µm, with
/// the pulleys and zeros 60-320 µm off and σ's of 50-140 µm, reported
/// `succeeded` (docs/calibration.md). Beyond [`STATICS_RESIDUAL_FACTOR`]
/// times the noise (and [`STATICS_RESIDUAL_FLOOR_M`]; 2.3 µm for the
/// encoders' 10 µm) the result does not predict its own readings and is
/// not reported.
fn statics_check(
    model: &Config,
    readings: &[PoseReading],
    fit: &StaticFit,
) -> Result<(), CalibrationError> {
    let n = readings
        .iter()
        .map(|r| f64::from(r.samples))
        .fold(f64::INFINITY, f64::min)
        .max(1.0);
    let s = model.effective_sensors();
    let left = (1.5 / n).sqrt();
    for (what, after, sigma) in [
        ("cables", fit.after.cables_m, s.cable_sigma_m),
        ("trackers", fit.after.trackers_m, s.tracker_sigma_m),
    ] {
        let limit = STATICS_RESIDUAL_FACTOR * sigma * left + STATICS_RESIDUAL_FLOOR_M;
        if after.is_nan() || after > limit {
            return Err(CalibrationError::Fit(format!(
                "the self-check: the rest readings do not agree with one geometry (the {what}' \
                 residual RMS after the fit {:.2} µm, over the {:.2} µm their noise allows): \
                 the result does not predict its own readings",
                after * 1e6,
                limit * 1e6
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn one(l: f64, split: f64, sigma: f64) -> Prior {
        Prior {
            rows: vec![
                vec![(Param::L, 1.0)],
                vec![(Param::M2, 1.0), (Param::M1, -1.0)],
            ],
            values: vec![l, split],
            cov: DMatrix::from_diagonal_element(2, 2, sigma * sigma),
        }
    }

    /// Estimates weighted by their variances: the mean leans to the
    /// precise ones; where they agree within their σ the variance is about
    /// the weights' own, and where they scatter beyond it the scatter
    /// widens it.
    #[test]
    fn estimates_are_weighted_by_their_variances_and_their_scatter() {
        let agree = [(1.0, 1e-4), (1.001, 1e-4), (0.999, 1e-4), (1.0, 4e-4)];
        let (m, v) = weighted(&agree);
        assert!((m - 1.0).abs() < 1e-9, "{m}");
        let own = 1.0 / (3.0e4 + 0.25e4);
        assert!(v >= own && v < 1.05 * own, "{v:e} against {own:e}");
        let lean = [(1.0, 1e-6), (2.0, 1e-2)];
        assert!((weighted(&lean).0 - 1.0).abs() < 2e-4);
        let scatter = [(0.9, 1e-6), (1.1, 1e-6), (1.0, 1e-6)];
        let (m, v) = weighted(&scatter);
        assert!((m - 1.0).abs() < 1e-9);
        // The scatter's standard error of the mean, 0.058, widened by
        // t(2) / 3.
        let se2 = 0.02 / 6.0;
        assert!(v > se2 && v < 2.1 * se2, "{v:e} against {se2:e}");
    }

    /// Swings that agree give their mean, with a σ that holds their
    /// scatter (far above the fits' own here); one that disagrees on the
    /// rod or on the split ends the calibration with the self-check's
    /// reason.
    #[test]
    fn repeated_swings_are_combined_by_their_scatter_and_checked() {
        let fits = [
            one(0.30006, -0.3, 1e-6),
            one(0.29994, -0.3, 1e-6),
            one(0.30000, -0.3, 1e-6),
        ];
        let p = combine(&fits, 0.7).unwrap();
        assert!((p.values[0] - 0.3).abs() < 1e-12, "{:?}", p.values);
        // The scatter's standard error is 35 µm; widened by t(2) / 3.
        let sigma = p.cov[(0, 0)].sqrt();
        let se = (3.6e-9f64 / 3.0).sqrt();
        assert!(sigma > se && sigma < 1.6 * se, "{sigma:e} against {se:e}");
        assert!(p.cov[(1, 1)] < 1e-11, "the split did not scatter");
        let rod = [one(0.3, -0.3, 1e-6), one(0.3006, -0.3, 1e-6)];
        match combine(&rod, 0.7) {
            Err(CalibrationError::Fit(why)) => {
                assert!(
                    why.contains("self-check") && why.contains("the rod"),
                    "{why}"
                )
            }
            other => panic!("{other:?}"),
        }
        let split = [one(0.3, -0.3, 1e-6), one(0.3, -0.34, 1e-6)];
        match combine(&split, 0.7) {
            Err(CalibrationError::Fit(why)) => assert!(why.contains("mass split"), "{why}"),
            other => panic!("{other:?}"),
        }
    }
}
