//! Goal planning: from a goal of the API (a target or waypoints, optional
//! durations, a frame) to the reflector's reference path, refused with a
//! reason when any part of it leaves the wrench-feasible workspace.
//!
//! The check runs on the path of the *connection point* that the geometric
//! feed-forward will command (the reflector's reference lifted by the rod,
//! tilted by the reference's acceleration), and asks, at every control period
//! of the path, for the three cable forces that give the whole endeffector
//! the reference's acceleration: all must lie inside
//! `[force_min + margin, force_max − margin]`, the margin leaving room for the
//! feedback and the pendulum damping.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::min_time::{min_time_leg, LegCheck};
use crate::config::{Config, Timing};
use crate::geometry::WorkspaceError;
use crate::payload::{Action, Layout};
use crate::trajectory::{
    check_path, plan_path, CheckError, Leg, Path, PlanError, Profile, RefSample, SearchOptions,
    ViaVelocity,
};

/// Which point a goal's targets are of (the API's `frame`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "openapi", schema(rename_all = "snake_case"))]
pub enum Frame {
    /// The reflector centre (the default).
    #[default]
    Reflector,
    /// The connection point of the cables; the reflector hangs `l` below it
    /// at rest.
    ConnectionPoint,
}

/// Why a goal cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GoalError {
    /// The path itself is malformed (non-finite, negative duration, empty...).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A waypoint, or the path between, leaves the wrench-feasible workspace.
    #[error("{what} leaves the workspace: {reason}")]
    Workspace {
        /// Which part: `waypoints[1].target`, `the path at t = 0.812 s`, ...
        what: String,
        /// Why (which cable needs which force, or a singular pose).
        reason: WorkspaceError,
    },
}

/// Force margin kept free for feedback and damping: 1 % of the force range
/// ([`Config::force_margin`]).
pub fn force_margin(cfg: &Config) -> f64 {
    cfg.force_margin()
}

/// The connection point the feed-forward commands for a reflector reference
/// sample: the rod hanging along the steady-acceleration direction.
pub fn connection_point_of(cfg: &Config, s: &RefSample) -> Vector3<f64> {
    let down = Vector3::new(-s.acc.x, -s.acc.y, -cfg.g - s.acc.z);
    s.pos - down.normalize() * cfg.l
}

/// The connection point's acceleration where the reflector follows `s`
/// exactly (the pendulum as the flat system of sec. 2: the rod, of length
/// `l`, points along `n = w/|w|`, `w = ÿ + g e_z`, so `c = y + l n` and
/// `c̈ = ÿ + l n̈`), from the reference's jerk `ẇ` and snap `ẅ`:
/// `ṅ = P ẇ/|w|`, `n̈ = (P ẅ − n (ṅ·ẇ) − 2 ṅ (n·ẇ))/|w|`, `P = I − n nᵀ`.
pub fn connection_point_acc(cfg: &Config, s: &RefSample) -> Vector3<f64> {
    let w = s.acc + Vector3::new(0.0, 0.0, cfg.g);
    let r = w.norm();
    let n = w / r;
    let (wd, wdd) = (s.jerk, s.snap);
    let nd = (wd - n * n.dot(&wd)) / r;
    let ndd = (wdd - n * n.dot(&wdd) - n * nd.dot(&wd) - nd * (2.0 * n.dot(&wd))) / r;
    s.acc + ndd * cfg.l
}

/// Longest leg a goal may ask for, s: long enough for any move of a cell,
/// short enough that planning it stays well under a second.
pub const MAX_LEG_DURATION_S: f64 = 600.0;

/// Most waypoints one goal may have (each untimed one costs a duration search).
pub const MAX_WAYPOINTS: usize = 100;

/// The workspace check of one reference sample of the reflector: the cables
/// can carry it, the laser trackers can measure it
/// ([`crate::geometry::tracker_conditioning`]), on the side of their plane
/// the robot starts on. What depends on the config alone is worked out once,
/// in [`SampleCheck::new`]: the planner runs the check at every control
/// period of every path it tries.
pub struct SampleCheck<'a> {
    cfg: &'a Config,
    geometry: crate::geometry::CableGeometry,
    /// Height of the lowest pulley, m.
    top: f64,
    margin: f64,
    trackers: [Vector3<f64>; 4],
    /// The whole mass the cables carry: the lightest and the heaviest it
    /// may be (equal where it is known), kg. The cable forces of a sample
    /// are linear in it, so a sample feasible at both is feasible between.
    mass: (f64, f64),
    /// The trackers' plane (`n·x = d`) and the start's signed distance from
    /// it, where the trackers share one.
    mirror: Option<(Vector3<f64>, f64, f64)>,
}

/// The cables' directions at a connection point, LU-factored for the
/// forces' solves, and the error such a solve reports where it fails.
struct Cables {
    lu: nalgebra::LU<f64, nalgebra::U3, nalgebra::U3>,
    singular: WorkspaceError,
}

impl Cables {
    fn solve(&self, v: Vector3<f64>) -> Result<Vector3<f64>, WorkspaceError> {
        self.lu.solve(&v).ok_or_else(|| self.singular.clone())
    }
}

impl<'a> SampleCheck<'a> {
    /// The check for the robot of `cfg`, carrying nothing.
    pub fn new(cfg: &'a Config) -> Self {
        Self::carrying(cfg, 0.0, 0.0)
    }

    /// The check for the robot of `cfg` carrying a payload of `lo` to `hi` kg.
    pub fn carrying(cfg: &'a Config, lo: f64, hi: f64) -> Self {
        let trackers = cfg.tracker_vectors();
        let mirror = crate::geometry::tracker_plane(&trackers)
            .map(|(n, d)| (n, d, n.dot(&cfg.start_reflector()) - d));
        Self {
            cfg,
            geometry: cfg.geometry(),
            top: cfg
                .pulleys
                .iter()
                .map(|p| p[2])
                .fold(f64::INFINITY, f64::min),
            margin: force_margin(cfg),
            trackers,
            mass: (cfg.total_mass() + lo, cfg.total_mass() + hi),
            mirror,
        }
    }

    /// The robot's rod length, m.
    pub fn rod(&self) -> f64 {
        self.cfg.l
    }

    /// The cable forces that carry sample `s`, or why it leaves the workspace.
    pub fn check(&self, s: &RefSample) -> Result<Vector3<f64>, WorkspaceError> {
        let cfg = self.cfg;
        let cp = self.below_pulleys(s)?;
        // The cables carry m1 at the connection point's acceleration and the
        // rest (reflector and payload) at the reference's: one mass at their
        // mass-weighted mean.
        let cp_acc = connection_point_acc(cfg, s);
        let at = |mass: f64| {
            let acc = (cp_acc * cfg.m1 + s.acc * (mass - cfg.m1)) / mass;
            self.geometry.feasible_forces(
                &cp,
                mass,
                cfg.g,
                &acc,
                cfg.force_min + self.margin,
                cfg.force_max - self.margin,
            )
        };
        let (lo, hi) = self.mass;
        let forces = at(hi)?;
        if lo != hi {
            at(lo)?;
        }
        self.in_view(s)?;
        Ok(forces)
    }

    /// The cable forces that carry sample `s` at the heaviest and the
    /// lightest mass it may be, whatever their bounds (what
    /// [`Self::check`] bounds), or why it leaves the workspace otherwise:
    /// the connection point too near the pulleys, the cables singular, out
    /// of the trackers' view.
    pub fn forces(&self, s: &RefSample) -> Result<[Vector3<f64>; 2], WorkspaceError> {
        let cp = self.below_pulleys(s)?;
        let f = self.forces_at(s, &cp)?;
        self.in_view(s)?;
        Ok(f)
    }

    /// The cable forces of [`Self::forces`] with the connection point at
    /// `cp` (of `s`), only the cables' own singularity checked.
    fn forces_at(
        &self,
        s: &RefSample,
        cp: &Vector3<f64>,
    ) -> Result<[Vector3<f64>; 2], WorkspaceError> {
        let cables = self.cables_at(cp)?;
        self.carry(s, &cables, &connection_point_acc(self.cfg, s))
    }

    /// The cables' directions at the connection point `cp`, factored, with
    /// the error a solve with them reports; the error where they are
    /// singular.
    fn cables_at(&self, cp: &Vector3<f64>) -> Result<Cables, WorkspaceError> {
        let u = self.geometry.unit_matrix(cp);
        let det = u.determinant().abs();
        let singular = WorkspaceError::Singular {
            pose: [cp.x, cp.y, cp.z],
            det,
            min: crate::geometry::MIN_UNIT_DET,
        };
        if det < crate::geometry::MIN_UNIT_DET {
            return Err(singular);
        }
        Ok(Cables {
            lu: u.lu(),
            singular,
        })
    }

    /// The cable forces that carry `s` with the heaviest and the lightest
    /// pendulum, the connection point accelerating at `cp_acc`.
    fn carry(
        &self,
        s: &RefSample,
        cables: &Cables,
        cp_acc: &Vector3<f64>,
    ) -> Result<[Vector3<f64>; 2], WorkspaceError> {
        let cfg = self.cfg;
        let g = Vector3::new(0.0, 0.0, cfg.g);
        let at = |mass: f64| cables.solve(cp_acc * cfg.m1 + s.acc * (mass - cfg.m1) + g * mass);
        let (lo, hi) = self.mass;
        let heavy = at(hi)?;
        let light = if lo != hi { at(lo)? } else { heavy };
        Ok([heavy, light])
    }

    /// The cable forces of [`Self::forces`] wherever the cables are not
    /// singular (near the pulleys, out of the trackers' view too): for a
    /// search that may pass there on its way.
    pub fn forces_anywhere(&self, s: &RefSample) -> Result<[Vector3<f64>; 2], WorkspaceError> {
        self.forces_at(s, &connection_point_of(self.cfg, s))
    }

    /// The cable forces of [`Self::forces_anywhere`] at `s` with its snap
    /// taken as zero and the rod `l` m long, and how they change with the
    /// snap along `dir`: the forces of `s` with the snap `σ dir` are
    /// `f + σ slope` (the snap enters only through the rod's curvature,
    /// linearly; [`connection_point_acc`]). One solve, for the bound
    /// rider's interval of the snap at each of its states (which may take
    /// the rod longer on its way to the robot's own). With `workspace`,
    /// the error where [`Self::forces`] gives one (with the robot's rod).
    pub fn forces_affine(
        &self,
        s: &RefSample,
        dir: &Vector3<f64>,
        l: f64,
        workspace: bool,
    ) -> Result<([Vector3<f64>; 2], Vector3<f64>), WorkspaceError> {
        let cfg = self.cfg;
        if workspace {
            self.below_pulleys(s)?;
            self.in_view(s)?;
        }
        let w = s.acc + Vector3::new(0.0, 0.0, cfg.g);
        let r = w.norm();
        let n = w / r;
        let cables = self.cables_at(&(s.pos + n * l))?;
        let wd = s.jerk;
        let nd = (wd - n * n.dot(&wd)) / r;
        let cp_acc = s.acc - (n * nd.dot(&wd) + nd * (2.0 * n.dot(&wd))) * (l / r);
        let d_cp_acc = (dir - n * n.dot(dir)) * (l / r);
        let forces = self.carry(s, &cables, &cp_acc)?;
        Ok((forces, cables.solve(d_cp_acc * cfg.m1)?))
    }

    /// The connection point of sample `s`, or the error when it comes
    /// within 5 cm of the lowest pulley's height.
    fn below_pulleys(&self, s: &RefSample) -> Result<Vector3<f64>, WorkspaceError> {
        let cp = connection_point_of(self.cfg, s);
        if cp.z >= self.top - 0.05 {
            return Err(WorkspaceError::Singular {
                pose: [cp.x, cp.y, cp.z],
                det: 0.0,
                min: crate::geometry::MIN_UNIT_DET,
            });
        }
        Ok(cp)
    }

    /// Whether the trackers see sample `s` (on the start's side of their
    /// plane), or why not.
    fn in_view(&self, s: &RefSample) -> Result<(), WorkspaceError> {
        // Trackers in one plane (the built-in ones stand on the floor) cannot
        // tell a pose from its mirror image: stay on the start's side.
        let across = self
            .mirror
            .is_some_and(|(n, d, start)| (n.dot(&s.pos) - d) * start <= 0.0);
        let min = crate::geometry::MIN_TRACKER_CONDITIONING;
        if across || !crate::geometry::trackers_see(&self.trackers, &s.pos, min) {
            return Err(WorkspaceError::Unobservable {
                pose: [s.pos.x, s.pos.y, s.pos.z],
                sigma: crate::geometry::tracker_conditioning(&self.trackers, &s.pos),
                min,
                side: if across {
                    "; it is across the trackers' plane from the start"
                } else {
                    ""
                },
            });
        }
        Ok(())
    }
}

/// The tests' shorthand for a goal without actions: the path from the
/// reflector at rest at `start` through `legs` (in `frame`), with the
/// reference `profile`. Legs without a duration get the
/// shortest one within the config's `limits` and the cable force limits;
/// given durations are kept and only checked against the workspace and the
/// forces (also when the goal mixes timed and untimed legs).
#[cfg(test)]
fn plan_goal(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    frame: Frame,
    profile: Profile,
) -> Result<Path, GoalError> {
    plan_goal_carrying(cfg, start, legs, frame, profile, (0.0, 0.0))
}

/// The tests' `plan_goal` with a payload of `carried` kg (`(lo, hi)`: checked for
/// both, and so for every mass between).
#[cfg(test)]
fn plan_goal_carrying(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    frame: Frame,
    profile: Profile,
    carried: (f64, f64),
) -> Result<Path, GoalError> {
    let legs = lifted(cfg, legs, frame)?;
    plan_carrying(cfg, start, &legs, 0, profile, carried)
}

/// The legs in the reflector's frame, bounded in number.
fn lifted(cfg: &Config, legs: &[Leg], frame: Frame) -> Result<Vec<Leg>, GoalError> {
    let lift = match frame {
        Frame::Reflector => Vector3::zeros(),
        Frame::ConnectionPoint => Vector3::new(0.0, 0.0, -cfg.l),
    };
    if legs.is_empty() {
        return Err(PlanError::EmptyWaypoints.into());
    }
    if legs.len() > MAX_WAYPOINTS {
        return Err(PlanError::OutOfRange {
            field: "waypoints".into(),
            value: legs.len() as f64,
            expected: "at most 100 waypoints a goal",
        }
        .into());
    }
    Ok(legs
        .iter()
        .map(|l| Leg {
            target: l.target + lift,
            duration: l.duration,
        })
        .collect())
}

/// One part of a goal with gripper actions: the path to a leg that ends in
/// an action (or to the goal's last leg), the action, and the payload mass
/// the path was checked with (the lightest and the heaviest it may be).
#[derive(Debug, Clone)]
pub struct Stage {
    /// The reflector's path.
    pub path: Path,
    /// What the gripper does once the reflector has settled at its end.
    pub action: Option<Action>,
    /// Payload carried along the path, kg: `(lo, hi)`, equal where known.
    pub carried: (f64, f64),
    /// For a grip: the payload the plan expects to find there.
    pub payload: Option<usize>,
}

/// A goal as asked for, before it is planned: its legs (in `frame`), the
/// gripper action at the end of each (if any), and the reference profile of
/// the controller it is planned for. Kept beside its stages so that the
/// goal can be planned again from elsewhere ([`GoalSpec::plan`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GoalSpec {
    /// The legs, as submitted.
    pub legs: Vec<Leg>,
    /// `actions[i]`: what the gripper does at the end of leg `i`.
    pub actions: Vec<Option<Action>>,
    /// Frame of the legs' targets.
    pub frame: Frame,
    /// The reference profile of the controller.
    pub profile: Profile,
    /// How its untimed legs are timed (the API's `profile`); `None`: the
    /// config's `[limits] profile`.
    pub timing: Option<Timing>,
    /// Every leg a stage of its own, the robot at rest at its end (a
    /// calibration's poses); else only legs with an action end a stage.
    pub stop_each_leg: bool,
}

impl GoalSpec {
    /// A goal of `legs` (in `frame`), the gripper action at the end of each
    /// (`actions[i]` for leg `i`; missing ones are none), planned with the
    /// reference `profile`; only legs with an action end a stage.
    pub fn new(
        legs: Vec<Leg>,
        actions: Vec<Option<Action>>,
        frame: Frame,
        profile: Profile,
    ) -> Self {
        Self {
            legs,
            actions,
            frame,
            profile,
            timing: None,
            stop_each_leg: false,
        }
    }

    /// This goal timed by `timing` (`None`: the config's default).
    pub fn with_timing(self, timing: Option<Timing>) -> Self {
        Self { timing, ..self }
    }

    /// How the goal's untimed legs are timed with the config `cfg`.
    pub fn timing(&self, cfg: &Config) -> Timing {
        self.timing.unwrap_or(cfg.limits.profile)
    }

    /// The goal's stages from the reflector at rest at `start`, with the
    /// payloads where `layout` has them: the one way the server, the
    /// preview, the experiments and calibration plan a goal. The goal is
    /// cut after each action into [`Stage`]s, each planned from the end of
    /// the one before and checked for the workspace and the cable forces
    /// with the mass it carries (see `plan_stages` in the source).
    pub fn plan(
        &self,
        cfg: &Config,
        start: Vector3<f64>,
        layout: &Layout,
    ) -> Result<Vec<Stage>, GoalError> {
        cut_stages(
            cfg,
            start,
            &self.legs,
            &self.actions,
            self.frame,
            (self.profile, self.timing(cfg)),
            layout,
            self.stop_each_leg,
        )
    }
}

/// The tests' shorthand for [`GoalSpec::plan`]: plans a goal whose legs may end in gripper actions (`actions[i]` at the
/// end of leg `i`), from the reflector at rest at `start`, with the payloads
/// where `layout` has them when the goal starts. The goal is cut after each
/// action into [`Stage`]s, each planned from the end of the one before and
/// checked for the workspace and the cable forces with the mass it carries:
/// after a grip, the payload resting within `cfg.grip_radius` of that leg's
/// target (where none rests there now, it may be one an earlier goal puts
/// there: the stage is checked for every payload of the cell); after a
/// release, nothing. Whether a grip finds a payload is decided when it is
/// done, not here (`nothing_to_grip` aborts the goal then).
#[cfg(test)]
fn plan_stages(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    actions: &[Option<Action>],
    frame: Frame,
    profile: Profile,
    layout: &Layout,
) -> Result<Vec<Stage>, GoalError> {
    cut_stages(
        cfg,
        start,
        legs,
        actions,
        frame,
        (profile, Timing::Default),
        layout,
        false,
    )
}

/// `plan_stages`, with every leg a stage of its own where `each`.
#[allow(clippy::too_many_arguments)]
fn cut_stages(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    actions: &[Option<Action>],
    frame: Frame,
    (profile, timing): (Profile, Timing),
    layout: &Layout,
    each: bool,
) -> Result<Vec<Stage>, GoalError> {
    let legs = lifted(cfg, legs, frame)?;
    if timing == Timing::MinTime && profile != Profile::Nonic {
        return Err(PlanError::Unsupported {
            field: "profile",
            reason: "min_time legs need the flat controller (the nonic reference and the \
                     flatness feed-forward); the paper's schemes, fed the cubic, do not track legs \
                     at the cable forces' limits (el_lqr, fed the pickplace job's first leg, holds a \
                     cable at its lower limit and swings the pendulum past 0.45 rad)",
        }
        .into());
    }
    let mut projection = Projection::new(layout);
    let mut stages = Vec::new();
    let (mut from, mut first) = (start, 0usize);
    for i in 0..legs.len() {
        let action = actions.get(i).copied().flatten();
        if !each && action.is_none() && i + 1 < legs.len() {
            continue;
        }
        let carried = projection.carried;
        let path = match timing {
            Timing::Default => plan_carrying(cfg, from, &legs[first..=i], first, profile, carried)?,
            Timing::MinTime => plan_min_time(cfg, from, &legs[first..=i], first, carried)?,
        };
        from = path.end();
        first = i + 1;
        let payload = projection.act(cfg, action, &from);
        stages.push(Stage {
            path,
            action,
            carried,
            payload,
        });
    }
    Ok(stages)
}

/// Whether `stages` (planned by [`GoalSpec::plan`]) still hold from `start`
/// with the payloads where `layout` has them: they start there, and the
/// layout gives every stage the mass it was checked with and every grip the
/// payload it expects. Where they do, planning again gives the same stages;
/// where not (an earlier goal ended without its grips and releases, or was
/// brought to rest elsewhere), they must be planned again.
pub fn stages_hold(cfg: &Config, start: Vector3<f64>, stages: &[Stage], layout: &Layout) -> bool {
    let Some(first) = stages.first() else {
        return false;
    };
    if (first.path.start() - start).norm() >= 1e-9 {
        return false;
    }
    let mut projection = Projection::new(layout);
    stages.iter().all(|s| {
        s.carried == projection.carried && {
            let payload = projection.act(cfg, s.action, &s.path.end());
            s.action != Some(Action::Grip) || payload == s.payload
        }
    })
}

/// The payloads as a goal's actions leave them, stage by stage: what each
/// stage carries and the payload each grip expects. After a grip, the
/// payload resting within `cfg.grip_radius` of the stage's end; where none
/// rests there (it may be one an earlier goal puts there), any payload of
/// the cell, so the stages after it are checked for every mass between the
/// lightest and the heaviest. After a release, nothing.
#[derive(Debug, Clone)]
struct Projection {
    layout: Layout,
    /// Carried along the next stage, kg: `(lo, hi)`, equal where known.
    carried: (f64, f64),
    /// The projection no longer knows which payload is held.
    unknown: bool,
}

impl Projection {
    fn new(layout: &Layout) -> Self {
        let kg = layout.carried_mass();
        Self {
            layout: layout.clone(),
            carried: (kg, kg),
            unknown: false,
        }
    }

    /// `action` done at `at`: returns the payload a grip expects there.
    fn act(&mut self, cfg: &Config, action: Option<Action>, at: &Vector3<f64>) -> Option<usize> {
        match action {
            Some(Action::Grip) => match self.layout.grip(at, cfg.grip_radius, None) {
                Ok(p) if !self.unknown => {
                    self.carried = (self.layout.mass(p), self.layout.mass(p));
                    Some(p)
                }
                _ => {
                    self.unknown = true;
                    self.carried = self.layout.mass_range();
                    None
                }
            },
            Some(Action::Release) => {
                if !self.unknown {
                    let _ = self.layout.release(at);
                }
                self.carried = (0.0, 0.0);
                None
            }
            None => None,
        }
    }
}

/// [`plan_goal`] for legs already in the reflector's frame, named from
/// `waypoints[offset]` on, with a payload of `carried` kg (`(lo, hi)`).
fn plan_carrying(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    offset: usize,
    profile: Profile,
    carried: (f64, f64),
) -> Result<Path, GoalError> {
    let check = SampleCheck::carrying(cfg, carried.0, carried.1);
    let carrying = carrying_note(carried);
    check_legs(cfg, &check, legs, offset, &carrying)?;
    // The limits bind only the legs the planner times (see `plan_path`).
    let limits = cfg.limits;
    let opts = SearchOptions {
        step: cfg.dt().max(1e-3),
        ..SearchOptions::default()
    };
    let path = plan_path(
        start,
        legs,
        profile,
        ViaVelocity::Spong,
        &limits,
        |s| check.check(s).is_ok(),
        &opts,
    );
    match path {
        Ok(p) => Ok(p),
        Err(PlanError::Infeasible { .. }) | Err(PlanError::NoFeasibleDuration { .. }) => {
            // Name the first failing sample of the path as given (or at its
            // slowest tried pace) and why.
            let slow = crate::trajectory::Path::new(
                start,
                &legs
                    .iter()
                    .map(|l| crate::trajectory::TimedLeg {
                        target: l.target,
                        duration: l.duration.unwrap_or(60.0),
                    })
                    .collect::<Vec<_>>(),
                profile,
                ViaVelocity::Spong,
            )?;
            match check_path(&slow, opts.step, |_, s| check.check(s).map(|_| ())) {
                Err(CheckError::Failed { time, reason }) => Err(GoalError::Workspace {
                    what: if offset > 0 || !carrying.is_empty() {
                        format!(
                            "the path from waypoints[{}] on{carrying}, at t = {time:.3} s,",
                            offset
                        )
                    } else {
                        format!("the path at t = {time:.3} s")
                    },
                    reason,
                }),
                Err(CheckError::Step(e)) => Err(e.into()),
                Ok(()) => Err(PlanError::Infeasible { time: 0.0 }.into()),
            }
        }
        Err(e) => Err(e.into()),
    }
}

/// ` carrying 0.4 kg` where a payload is carried, for the messages.
fn carrying_note(carried: (f64, f64)) -> String {
    if carried.1 > 0.0 {
        format!(" carrying {} kg", carried.1)
    } else {
        String::new()
    }
}

/// [`plan_carrying`] with [`Timing::MinTime`]: every leg rest to rest; an
/// untimed one as short as the forces allow ([`min_time_leg`]), a timed
/// one the nonic over its duration, checked for the workspace and forces.
fn plan_min_time(
    cfg: &Config,
    start: Vector3<f64>,
    legs: &[Leg],
    offset: usize,
    carried: (f64, f64),
) -> Result<Path, GoalError> {
    let check = SampleCheck::carrying(cfg, carried.0, carried.1);
    let carrying = carrying_note(carried);
    check_legs(cfg, &check, legs, offset, &carrying)?;
    let leg_check = LegCheck::new(cfg, &check);
    let mut timed = Vec::with_capacity(legs.len());
    let mut shapes = Vec::with_capacity(legs.len());
    let mut from = start;
    for (k, l) in legs.iter().enumerate() {
        let i = k + offset;
        let (duration, shape) = match l.duration {
            Some(d) => (d, None),
            None => {
                let leg = min_time_leg(cfg, &leg_check, from, l.target, MAX_LEG_DURATION_S / 10.0)
                    .map_err(|_| {
                        // Name the first failing sample of the leg at a slow pace.
                        let slow = Path::rest_to_rest(from, l.target, 60.0, Profile::Nonic);
                        let reason = slow.ok().and_then(|p| {
                            match check_path(&p, cfg.dt(), |_, s| check.check(s).map(|_| ())) {
                                Err(CheckError::Failed { time, reason }) => Some((time, reason)),
                                _ => None,
                            }
                        });
                        match reason {
                            Some((time, reason)) => GoalError::Workspace {
                                what: format!(
                                    "the leg to waypoints[{i}]{carrying}, at t = {time:.3} s of it at its slowest,"
                                ),
                                reason,
                            },
                            None => GoalError::Plan(PlanError::NoFeasibleDuration {
                                min: cfg.dt(),
                                max: MAX_LEG_DURATION_S / 10.0,
                            }),
                        }
                    })?;
                (leg.duration, Some(leg.pieces))
            }
        };
        timed.push(crate::trajectory::TimedLeg {
            target: l.target,
            duration,
        });
        shapes.push(shape);
        from = l.target;
    }
    let path = Path::with_pieces(start, &timed, &shapes)?;
    // The legs given a duration: the workspace and the forces (the planner's
    // own legs passed that and the drives' rate already).
    let knots = path.knots();
    for (k, l) in legs.iter().enumerate() {
        if l.duration.is_none() {
            continue;
        }
        let (a, b) = (knots[k].time, knots[k + 1].time);
        let leg = Path::rest_to_rest(knots[k].pos, knots[k + 1].pos, b - a, Profile::Nonic)?;
        if let Err(e) = check_path(&leg, cfg.dt(), |_, s| check.check(s).map(|_| ())) {
            return Err(match e {
                CheckError::Failed { time, reason } => GoalError::Workspace {
                    what: format!(
                        "the path{}{carrying}, at t = {:.3} s,",
                        if offset > 0 {
                            format!(" from waypoints[{offset}] on")
                        } else {
                            String::new()
                        },
                        a + time
                    ),
                    reason,
                },
                CheckError::Step(e) => e.into(),
            });
        }
    }
    Ok(path)
}

/// The legs' targets and durations: finite, in range, each target a pose
/// the robot can hold carrying the stage's mass.
fn check_legs(
    cfg: &Config,
    check: &SampleCheck,
    legs: &[Leg],
    offset: usize,
    carrying: &str,
) -> Result<(), GoalError> {
    for (k, l) in legs.iter().enumerate() {
        let i = k + offset;
        if !l.target.iter().all(|x| x.is_finite()) {
            return Err(PlanError::NonFinite {
                field: format!("waypoints[{i}].target"),
            }
            .into());
        }
        if let Some(d) = l.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(PlanError::Duration {
                    field: format!("waypoints[{i}].duration"),
                    value: d,
                }
                .into());
            }
            if d < cfg.dt() || d > MAX_LEG_DURATION_S {
                return Err(PlanError::OutOfRange {
                    field: format!("waypoints[{i}].duration"),
                    value: d,
                    expected: "a leg lasts at least one control period and at most 600 s",
                }
                .into());
            }
        }
        check
            .check(&RefSample::rest(l.target))
            .map_err(|reason| GoalError::Workspace {
                what: format!("waypoints[{i}].target{carrying}"),
                reason,
            })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Reference;

    fn leg(x: f64, y: f64, z: f64, d: Option<f64>) -> Leg {
        Leg {
            target: Vector3::new(x, y, z),
            duration: d,
        }
    }

    /// A goal with a grip and a release is cut after each action, each
    /// stage planned with the mass it carries: a leg fast enough for the
    /// bare reflector but not for it with a heavy payload is refused, naming
    /// the stage and the mass.
    #[test]
    fn stages_are_cut_at_actions_and_checked_with_the_mass_they_carry() {
        let cfg = Config::default();
        let layout = Layout::new(&cfg.effective_payloads());
        let c = layout.rest(2); // 0.4 kg
        let start = cfg.start_reflector();
        let legs = [
            Leg {
                target: c,
                duration: None,
            },
            leg(0.0, 0.0, 0.9, None),
            leg(0.1, 0.0, 0.9, None),
        ];
        let actions = [Some(Action::Grip), None, Some(Action::Release)];
        let stages = plan_stages(
            &cfg,
            start,
            &legs,
            &actions,
            Frame::Reflector,
            Profile::Cubic,
            &layout,
        )
        .unwrap();
        assert_eq!(stages.len(), 2);
        assert_eq!(stages[0].action, Some(Action::Grip));
        assert_eq!(
            (stages[0].carried, stages[0].payload),
            ((0.0, 0.0), Some(2))
        );
        assert_eq!(stages[1].carried, (0.4, 0.4));
        assert_eq!(stages[1].path.start(), c);
        assert_eq!(stages[1].path.end(), Vector3::new(0.1, 0.0, 0.9));
        // The carrying stage is slower than the same legs bare (the cable
        // forces bind, not only the limits).
        let bare = plan_goal(&cfg, c, &legs[1..], Frame::Reflector, Profile::Cubic).unwrap();
        assert!(stages[1].path.duration() >= bare.duration());
        // Straight up 0.2 m in 0.5 s on drives of at most 10 N: feasible
        // bare, not with 0.4 kg more.
        let weak = Config {
            force_max: 10.0,
            ..cfg.clone()
        };
        let lift = Leg {
            target: c + Vector3::new(0.0, 0.0, 0.2),
            duration: Some(0.5),
        };
        let fast = plan_goal(&weak, c, &[lift], Frame::Reflector, Profile::Cubic);
        assert!(fast.is_ok(), "{fast:?}");
        let up = [
            Leg {
                target: c,
                duration: None,
            },
            lift,
        ];
        let e = plan_stages(
            &weak,
            start,
            &up,
            &[Some(Action::Grip), None],
            Frame::Reflector,
            Profile::Cubic,
            &layout,
        )
        .unwrap_err();
        assert!(e.to_string().contains("carrying 0.4 kg"), "{e}");
        // A grip where nothing rests now is checked for every payload of the cell.
        let empty = [leg(0.05, 0.0, 0.65, None), leg(0.0, 0.0, 0.7, None)];
        let s = plan_stages(
            &cfg,
            start,
            &empty,
            &[Some(Action::Grip), None],
            Frame::Reflector,
            Profile::Cubic,
            &layout,
        )
        .unwrap();
        assert_eq!(s[1].carried, (0.1, 0.4));
        assert_eq!(s[0].payload, None);
    }

    /// Stages hold where the layout gives every stage the mass it was
    /// planned with; a payload held, or one elsewhere, asks for a new plan.
    #[test]
    fn stages_hold_only_for_their_start_and_the_payloads_they_were_planned_for() {
        let cfg = Config::default();
        let layout = Layout::new(&cfg.effective_payloads());
        let c = layout.rest(2);
        let start = cfg.start_reflector();
        let spec = GoalSpec {
            legs: vec![
                Leg {
                    target: c,
                    duration: None,
                },
                leg(0.1, 0.0, 0.9, None),
            ],
            actions: vec![Some(Action::Grip), Some(Action::Release)],
            frame: Frame::Reflector,
            profile: Profile::Cubic,
            timing: None,
            stop_each_leg: false,
        };
        let stages = spec.plan(&cfg, start, &layout).unwrap();
        assert!(stages_hold(&cfg, start, &stages, &layout));
        // From elsewhere.
        let moved = start + Vector3::new(0.01, 0.0, 0.0);
        assert!(!stages_hold(&cfg, moved, &stages, &layout));
        // Holding payload a: the first stage carries it, the grip finds the
        // gripper full.
        let mut holding = layout.clone();
        holding.hold(0).unwrap();
        assert!(!stages_hold(&cfg, start, &stages, &holding));
        // Payload c set down 10 mm away (beyond the grip radius): the grip
        // no longer finds it.
        let mut shifted = layout.clone();
        shifted.hold(2).unwrap();
        shifted
            .release(&(c + Vector3::new(0.01, 0.0, 0.0)))
            .unwrap();
        assert!(!stages_hold(&cfg, start, &stages, &shifted));
        // Set down 10 um off (a real release), it still holds.
        let mut close = layout.clone();
        close.hold(2).unwrap();
        close.release(&(c + Vector3::new(1e-5, 0.0, 0.0))).unwrap();
        assert!(stages_hold(&cfg, start, &stages, &close));
        // Planned again for a held payload: another plan, which holds.
        let again = spec.plan(&cfg, start, &holding).unwrap();
        assert!(stages_hold(&cfg, start, &again, &holding));
        assert_eq!(again[0].carried, (layout.mass(0), layout.mass(0)));
        assert!(
            !stages_hold(&cfg, start, &[], &layout),
            "no stages never hold"
        );
    }

    #[test]
    fn a_goal_the_trackers_cannot_measure_is_refused() {
        let cfg = Config::default();
        let start = cfg.start_reflector();
        // In the floor's plane (the trackers' plane) and across it.
        for z in [0.0, 0.05, -0.3] {
            let e = plan_goal(
                &cfg,
                start,
                &[leg(0.0, 0.0, z, Some(2.0))],
                Frame::Reflector,
                Profile::Cubic,
            )
            .unwrap_err();
            let GoalError::Workspace { what, reason } = &e else {
                panic!("{e}");
            };
            assert_eq!(what, "waypoints[0].target");
            assert!(matches!(reason, WorkspaceError::Unobservable { .. }), "{e}");
            assert!(e.to_string().contains("laser trackers"), "{e}");
        }
        // And a path that dips there on its way is refused as well.
        let e = plan_goal(
            &cfg,
            start,
            &[leg(0.0, 0.0, 0.05, None), leg(0.0, 0.0, 0.7, None)],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        assert!(e.to_string().contains("laser trackers"), "{e}");
    }

    #[test]
    fn durations_and_waypoints_are_bounded() {
        let cfg = Config::default();
        let start = cfg.start_reflector();
        for d in [5e-324, 1e-4, 600.5, 1e9] {
            let e = plan_goal(
                &cfg,
                start,
                &[leg(0.1, 0.0, 0.7, Some(d))],
                Frame::Reflector,
                Profile::Cubic,
            )
            .unwrap_err();
            assert!(
                matches!(e, GoalError::Plan(PlanError::OutOfRange { .. })),
                "{d}: {e}"
            );
            assert!(e.to_string().contains("waypoints[0].duration"), "{e}");
        }
        let many: Vec<Leg> = (0..=MAX_WAYPOINTS)
            .map(|_| leg(0.0, 0.0, 0.7, Some(1.0)))
            .collect();
        let e = plan_goal(&cfg, start, &many, Frame::Reflector, Profile::Cubic).unwrap_err();
        assert!(e.to_string().contains("at most 100 waypoints"), "{e}");
        // The bounds themselves are fine.
        plan_goal(
            &cfg,
            start,
            &[leg(0.1, 0.0, 0.7, Some(600.0))],
            Frame::Reflector,
            Profile::Cubic,
        )
        .expect("a slow leg");
    }

    #[test]
    fn a_reachable_goal_is_planned_and_ends_at_its_target() {
        let cfg = Config::default();
        let p = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.1, 0.05, 0.7, Some(2.0))],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap();
        assert!((p.duration() - 2.0).abs() < 1e-12);
        assert!((p.sample(3.0).pos - Vector3::new(0.1, 0.05, 0.7)).norm() < 1e-12);
    }

    #[test]
    fn no_duration_gets_the_shortest_within_limits() {
        let cfg = Config::default();
        let p = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.4, 0.0, 0.7, None)],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap();
        // A leg between rests cruises: the cubic's ramp is constant
        // acceleration, v/a = 0.5 s, so T = D/v + v/a = 2.1 s (the cubic
        // polynomial alone needs max(1.5 D/v, √(6 D/a)) = 2.4 s).
        assert!(
            p.duration() >= 2.1 && p.duration() < 2.1 + 1e-3,
            "{}",
            p.duration()
        );
    }

    /// A leg the reference alone would pass but whose connection point
    /// the cables cannot swing: 1 mm in 50 ms (the nonic's snap asks the
    /// connection point for ~10⁴ m/s²; the cubic's jerk for ~10² m/s²) is
    /// refused, naming the cable; 1 mm in 1 s passes.
    #[test]
    fn a_leg_that_swings_the_connection_point_too_hard_is_refused() {
        let cfg = Config::default();
        for profile in [Profile::Cubic, Profile::Nonic] {
            let plan = |d| {
                plan_goal(
                    &cfg,
                    cfg.start_reflector(),
                    &[leg(0.001, 0.0, 0.7, Some(d))],
                    Frame::Reflector,
                    profile,
                )
            };
            let e = plan(0.05).unwrap_err().to_string();
            assert!(
                e.contains("cable") && e.contains("would need force"),
                "{profile:?}: {e}"
            );
            assert!(plan(1.0).is_ok(), "{profile:?}");
        }
    }

    /// The connection point's acceleration of the exact pendulum is the
    /// second time derivative of [`connection_point_of`] along a smooth
    /// move (central differences, h = 1 ms), here a jerk-limited nonic move
    /// whose snap moves the connection point by several m/s².
    #[test]
    fn connection_point_acc_is_the_second_derivative_of_the_connection_point() {
        let cfg = Config::default();
        let p = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.3, 0.1, 0.6, None)],
            Frame::Reflector,
            Profile::Nonic,
        )
        .unwrap();
        let h = 1e-3;
        let cp = |t: f64| connection_point_of(&cfg, &p.sample(t));
        let mut largest: f64 = 0.0;
        for i in 1..200 {
            let t = p.duration() * i as f64 / 200.0;
            let fd = (cp(t + h) - cp(t) * 2.0 + cp(t - h)) / (h * h);
            let got = connection_point_acc(&cfg, &p.sample(t));
            assert!(
                (fd - got).norm() < 1e-3 * (1.0 + got.norm()),
                "t={t}: {fd:?} vs {got:?}"
            );
            largest = largest.max((got - p.sample(t).acc).norm());
        }
        assert!(largest > 0.1, "the snap term matters: {largest}");
    }

    #[test]
    fn a_goal_outside_the_workspace_is_refused_with_a_reason() {
        let cfg = Config::default();
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(5.0, 0.0, 0.7, None)],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("waypoints[0].target") && msg.contains("cable"),
            "{msg}"
        );
        // Too close to the pulley plane.
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.0, 0.0, 1.8, Some(3.0))],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        assert!(matches!(e, GoalError::Workspace { .. }), "{e}");
    }

    #[test]
    fn a_path_too_fast_for_the_cables_is_refused_between_waypoints() {
        let cfg = Config::default();
        // 0.3 m in 0.15 s needs 80 m/s²: the cables cannot pull that hard.
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.3, 0.0, 0.7, Some(0.15))],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        match e {
            GoalError::Workspace { what, .. } => {
                assert!(what.starts_with("the path at t ="), "{what}")
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn connection_point_frame_lowers_by_the_rod() {
        let cfg = Config::default();
        let p = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.0, 0.0, 1.1, Some(1.0))],
            Frame::ConnectionPoint,
            Profile::Cubic,
        )
        .unwrap();
        assert!((p.sample(2.0).pos - Vector3::new(0.0, 0.0, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn bad_numbers_are_refused_by_field() {
        let cfg = Config::default();
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(f64::NAN, 0.0, 0.7, None)],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        assert!(e.to_string().contains("waypoints[0].target"), "{e}");
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[leg(0.1, 0.0, 0.7, Some(-1.0))],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        assert!(e.to_string().contains("waypoints[0].duration"), "{e}");
        let e = plan_goal(
            &cfg,
            cfg.start_reflector(),
            &[],
            Frame::Reflector,
            Profile::Cubic,
        )
        .unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }

    /// With `min_time` every leg is rest to rest and far shorter than the
    /// default limits make it; a timed leg keeps its duration; a goal for a
    /// controller fed the cubic is refused, naming `profile`.
    #[test]
    fn a_min_time_goal_stops_at_each_waypoint_and_beats_the_limits() {
        let cfg = Config::default();
        let s = cfg.start_reflector();
        let legs = vec![
            leg(0.3, 0.0, 0.7, None),
            leg(0.3, 0.2, 0.7, Some(2.0)),
            leg(0.0, 0.0, 0.7, None),
        ];
        let layout = Layout::new(&cfg.effective_payloads());
        let spec = GoalSpec::new(
            legs.clone(),
            vec![None; 3],
            Frame::Reflector,
            Profile::Nonic,
        )
        .with_timing(Some(Timing::MinTime));
        let stages = spec.plan(&cfg, s, &layout).unwrap();
        let p = &stages[0].path;
        let knots = p.knots();
        assert!(knots.iter().all(|k| k.vel == Vector3::zeros()));
        let d: Vec<f64> = p.legs().iter().map(|l| l.duration).collect();
        assert_eq!(d[1], 2.0);
        let slow = GoalSpec::new(
            legs.clone(),
            vec![None; 3],
            Frame::Reflector,
            Profile::Nonic,
        )
        .plan(&cfg, s, &layout)
        .unwrap();
        let d_slow: Vec<f64> = slow[0].path.legs().iter().map(|l| l.duration).collect();
        assert!(d[0] < 0.7 * d_slow[0], "{d:?} {d_slow:?}");
        // The config's default applies where the goal does not say.
        let by_config = Config {
            limits: crate::config::Limits {
                profile: Timing::MinTime,
                ..cfg.limits
            },
            ..cfg.clone()
        };
        let again = GoalSpec::new(
            legs.clone(),
            vec![None; 3],
            Frame::Reflector,
            Profile::Nonic,
        )
        .plan(&by_config, s, &layout)
        .unwrap();
        assert_eq!(again[0].path.legs(), p.legs());
        let e = GoalSpec::new(legs, vec![None; 3], Frame::Reflector, Profile::Cubic)
            .with_timing(Some(Timing::MinTime))
            .plan(&cfg, s, &layout)
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("profile: min_time legs need the flat"),
            "{e}"
        );
    }

    /// A goal mixing a leg timed faster than `limits.v_max` with an untimed
    /// one: the timed leg keeps its pace (only the forces bind it), the
    /// untimed one is planned within the limits.
    #[test]
    fn a_timed_leg_faster_than_the_limits_keeps_its_pace_beside_an_untimed_one() {
        let cfg = Config::default();
        let s = cfg.start_reflector();
        // 0.2 m in 0.6 s: a cubic peaks at 1.5 · 0.2 / 0.6 = 0.5 m/s > v_max 0.25.
        let legs = [
            leg(s.x + 0.2, s.y, s.z, Some(0.6)),
            leg(s.x + 0.2, s.y + 0.1, s.z, None),
        ];
        let p = plan_goal(&cfg, s, &legs, Frame::Reflector, Profile::Cubic).unwrap();
        assert!(p.duration() > 0.6);
        let peak = |a: f64, b: f64| {
            let mut v: f64 = 0.0;
            let mut t = a;
            while t <= b {
                v = v.max(p.sample(t).vel.norm());
                t += 1e-3;
            }
            v
        };
        assert!(peak(0.0, 0.3) > 0.4, "the timed leg is as fast as asked");
        assert!(
            peak(0.7, p.duration()) <= cfg.limits.v_max * (1.0 + 1e-6),
            "the untimed leg keeps to v_max"
        );
    }
}
