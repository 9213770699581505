//! Goals: what a request says, how a goal shows, and who keeps them.
//!
//! Lifecycle (ROS 2 action GoalStatus): `queued → active → succeeded`, with
//! `canceling` between `active` and `canceled` while an active goal is brought
//! to rest, `queued → canceled`, and `aborted` from `queued` or `active` (a
//! fault, or a goal that did not reach its target).
//!
//! One owner: the goals thread ([`keeper`]) holds the queue, hands the
//! control loop each goal whole (all its stages, on core's stage engine),
//! hears how each ended, and is the only writer of the [`book`]. The
//! operations layer ([`crate::ops::goals`]) plans a goal (off the async
//! workers) and hands it over; the handlers read the book. A calibration
//! runs beside the goals as a job of its own ([`crate::calibration::job`]),
//! which the goals thread forwards its commands to.

pub mod book;
pub mod keeper;

pub use book::{Cell, GoalBook, BOOK_CAPACITY};

use serde::{Deserialize, Serialize};

use crate::model::Reference as _;
use crate::model::{Action, Frame, Phase, Settle, Stage, Timing};
use utoipa::ToSchema;

/// Lifecycle status of a goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum GoalStatus {
    /// Waiting for the goals before it.
    Queued,
    /// Being executed.
    Active,
    /// Canceled while active: coming to rest.
    Canceling,
    /// Reached its target.
    Succeeded,
    /// Canceled.
    Canceled,
    /// Given up (fault, or target not reached).
    Aborted,
}

impl GoalStatus {
    /// Finished (succeeded, canceled or aborted).
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            GoalStatus::Succeeded | GoalStatus::Canceled | GoalStatus::Aborted
        )
    }
}

/// One waypoint of a multi-leg goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Target `[x, y, z]`, m.
    #[schema(min_items = 3, max_items = 3)]
    pub target: [f64; 3],
    /// Duration of the leg, s (at least one control period, at most 600 s);
    /// absent: the shortest within the limits.
    #[serde(default)]
    #[schema(exclusive_minimum = 0.0, maximum = 600.0)]
    pub duration: Option<f64>,
    /// `grip` or `release`, done at the end of this leg once the reflector
    /// has settled there (the goal's `tolerance` and `swing_tolerance`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
}

/// The body of `POST /api/goals` as the OpenAPI spec describes it: one of
/// two forms. Only the spec uses it; bodies are read as [`GoalRequest`],
/// which names what is wrong in a body that fits neither form.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(untagged)]
#[schema(example = json!({"target": [0.1, 0.0, 0.7], "duration": 2.0}))]
pub enum GoalBody {
    /// One target.
    Target(TargetGoal),
    /// Legs run one after another.
    Waypoints(WaypointsGoal),
}

/// A goal with one target.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetGoal {
    /// Target `[x, y, z]`, m.
    #[schema(min_items = 3, max_items = 3)]
    pub target: [f64; 3],
    /// Duration of the move, s (at least one control period, at most 600 s);
    /// absent: the shortest within the limits.
    #[schema(exclusive_minimum = 0.0, maximum = 600.0)]
    pub duration: Option<f64>,
    /// `reflector` (default) or `connection_point`.
    pub frame: Option<Frame>,
    /// Reflector to target when it counts as reached, m (default 0.0001,
    /// at most 0.1).
    #[schema(exclusive_minimum = 0.0, maximum = 0.1)]
    pub tolerance: Option<f64>,
    /// Pendulum swing amplitude when it counts as reached, rad (default
    /// 0.0002, at most 0.5).
    #[schema(exclusive_minimum = 0.0, maximum = 0.5)]
    pub swing_tolerance: Option<f64>,
    /// `default` (shaped within the config's `limits`) or `min_time` (each
    /// leg without a `duration` as short as the cable forces, the workspace
    /// and the drives allow, rest to rest); absent: the config's
    /// `limits.profile`.
    pub profile: Option<Timing>,
}

/// A goal through waypoints.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WaypointsGoal {
    /// The legs, 1 to 100.
    #[schema(min_items = 1, max_items = 100)]
    pub waypoints: Vec<Waypoint>,
    /// `reflector` (default) or `connection_point`.
    pub frame: Option<Frame>,
    /// Reflector to target when it counts as reached, m (default 0.0001,
    /// at most 0.1).
    #[schema(exclusive_minimum = 0.0, maximum = 0.1)]
    pub tolerance: Option<f64>,
    /// Pendulum swing amplitude when it counts as reached, rad (default
    /// 0.0002, at most 0.5).
    #[schema(exclusive_minimum = 0.0, maximum = 0.5)]
    pub swing_tolerance: Option<f64>,
    /// `default` (shaped within the config's `limits`) or `min_time` (each
    /// leg without a `duration` as short as the cable forces, the workspace
    /// and the drives allow, rest to rest); absent: the config's
    /// `limits.profile`.
    pub profile: Option<Timing>,
}

/// Body of `POST /api/goals` (and of the WebSocket `goal` command): either
/// `target` (with optional `duration`) or `waypoints`, not both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GoalRequest {
    /// Single target `[x, y, z]`, m.
    #[serde(default)]
    pub target: Option<[f64; 3]>,
    /// Duration of the move, s.
    #[serde(default)]
    pub duration: Option<f64>,
    /// Several legs, run one after another.
    #[serde(default)]
    pub waypoints: Option<Vec<Waypoint>>,
    /// `reflector` (default) or `connection_point`.
    #[serde(default)]
    pub frame: Option<Frame>,
    /// Reflector to target when it counts as reached, m.
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Pendulum swing amplitude when it counts as reached, rad.
    #[serde(default)]
    pub swing_tolerance: Option<f64>,
    /// How a leg without a `duration` is timed: `default` (shaped within
    /// the config's `limits`) or `min_time` (as short as the cable forces
    /// allow, each leg rest to rest); absent: the config's `limits.profile`.
    #[serde(default)]
    pub profile: Option<Timing>,
}

/// Why a goal's body is not a goal (422 `invalid_goal` on every transport).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GoalRequestError {
    /// A tolerance outside its range.
    #[error("`{field}` must be in (0, {max}], got {value:e}")]
    OutOfRange {
        /// `tolerance` or `swing_tolerance`.
        field: &'static str,
        /// Its largest value.
        max: f64,
        /// The value given.
        value: f64,
    },
    /// Both `target` and `waypoints`.
    #[error("give either `target` or `waypoints`, not both")]
    TargetAndWaypoints,
    /// Neither `target` nor `waypoints`.
    #[error("missing `target` (or `waypoints`)")]
    NoTarget,
    /// A goal-wide `duration` beside `waypoints`.
    #[error("`duration` goes into each waypoint")]
    DurationBesideWaypoints,
    /// `waypoints: []`.
    #[error("`waypoints` is empty")]
    NoWaypoints,
}

impl GoalRequest {
    /// When the goal counts as reached: the defaults of [`Settle`] with the
    /// goal's `tolerance` and `swing_tolerance`, or which of them is wrong.
    pub fn settle(&self) -> Result<Settle, GoalRequestError> {
        let mut s = Settle::default();
        for (field, given, max, slot) in [
            ("tolerance", self.tolerance, 0.1, &mut s.position_m),
            (
                "swing_tolerance",
                self.swing_tolerance,
                0.5,
                &mut s.swing_rad,
            ),
        ] {
            if let Some(v) = given {
                if !(v.is_finite() && v > 0.0 && v <= max) {
                    return Err(GoalRequestError::OutOfRange {
                        field,
                        max,
                        value: v,
                    });
                }
                *slot = v;
            }
        }
        Ok(s)
    }
    /// The legs as (target, duration), or why the body is not a goal.
    pub fn legs(&self) -> Result<Vec<Waypoint>, GoalRequestError> {
        match (&self.target, &self.waypoints) {
            (Some(_), Some(_)) => Err(GoalRequestError::TargetAndWaypoints),
            (None, None) => Err(GoalRequestError::NoTarget),
            (Some(t), None) => Ok(vec![Waypoint {
                target: *t,
                duration: self.duration,
                action: None,
            }]),
            (None, Some(w)) => {
                if self.duration.is_some() {
                    return Err(GoalRequestError::DurationBesideWaypoints);
                }
                if w.is_empty() {
                    return Err(GoalRequestError::NoWaypoints);
                }
                Ok(w.clone())
            }
        }
    }
}

/// Each leg's planned duration across `stages`, s.
fn leg_durations(stages: &[Stage]) -> Vec<f64> {
    stages
        .iter()
        .flat_map(|s| s.path.legs().iter().map(|l| l.duration))
        .collect()
}

/// A goal as `GET /api/goals/{id}` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct GoalView {
    /// Id, increasing from 1.
    pub id: u64,
    /// Lifecycle status.
    pub status: GoalStatus,
    /// Final target `[x, y, z]` in `frame`, m.
    pub target: [f64; 3],
    /// Frame of the target.
    pub frame: Frame,
    /// Every leg as submitted.
    pub waypoints: Vec<Waypoint>,
    /// Planned duration of the whole path, s.
    pub planned_duration: f64,
    /// How its legs without a `duration` were timed (`default` or `min_time`).
    pub profile: Timing,
    /// Each leg's planned duration, s, in order.
    pub leg_durations: Vec<f64>,
    /// Reflector to target when it counts as reached, m.
    pub tolerance: f64,
    /// Pendulum swing amplitude when it counts as reached, rad.
    pub swing_tolerance: f64,
    /// Simulated time it was submitted, s.
    pub created: f64,
    /// Simulated time it became active, s.
    pub started: Option<f64>,
    /// Simulated time it finished, s.
    pub finished: Option<f64>,
    /// |target − reflector| when it finished (estimated reflector), m.
    pub final_error: Option<f64>,
    /// Why it was aborted or canceled, when it was.
    pub reason: Option<String>,
    /// One per release done so far.
    pub placements: Vec<Placement>,
    /// How many stages the goal was cut into (after each grip and release).
    pub stages: usize,
    /// The stage running or last run, from 0 (null while queued).
    pub stage: Option<usize>,
    /// What the running stage does: `following` its path, `settling` at its
    /// end, `gripping`, `releasing`, `halting` (canceled, coming to rest);
    /// null unless active or canceling.
    pub phase: Option<Phase>,
    /// Reflector at the end of the planned path (where the next goal starts).
    #[serde(skip)]
    pub end: [f64; 3],
    /// The goal's gripper actions with their legs' reflector targets, in order.
    #[serde(skip)]
    pub actions: Vec<(Action, [f64; 3])>,
    /// How many of them are done.
    #[serde(skip)]
    pub actions_done: usize,
}

impl GoalView {
    /// A goal's entry before it is queued (id 0, `queued`: the goals
    /// thread numbers it): the legs as submitted, in `frame`, to settle by
    /// `settle`, submitted at simulated time `created`, planned as `stages`
    /// (from where the goal starts).
    pub fn planned(
        waypoints: Vec<Waypoint>,
        frame: Frame,
        settle: &Settle,
        created: f64,
        stages: &[Stage],
    ) -> Self {
        Self {
            id: 0,
            status: GoalStatus::Queued,
            target: waypoints.last().map(|w| w.target).unwrap_or_default(),
            frame,
            waypoints,
            planned_duration: stages.iter().map(|s| s.path.duration()).sum(),
            profile: Timing::Default,
            leg_durations: leg_durations(stages),
            tolerance: settle.position_m,
            swing_tolerance: settle.swing_rad,
            created,
            started: None,
            finished: None,
            final_error: None,
            reason: None,
            placements: Vec::new(),
            stages: stages.len(),
            stage: None,
            phase: None,
            end: stages.last().map_or([0.0; 3], |s| s.path.end().into()),
            actions: stages
                .iter()
                .filter_map(|s| s.action.map(|a| (a, s.path.end().into())))
                .collect(),
            actions_done: 0,
        }
    }

    /// Its status and where it is, in words: `queued`, `active, stage 2 of
    /// 3, settling`, ...
    pub fn progress_words(&self) -> String {
        let status = serde_json::to_value(self.status)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        match (self.stage, self.phase) {
            (Some(k), Some(p)) if !self.status.is_terminal() => {
                let phase = serde_json::to_value(p)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default();
                format!("{status}, stage {} of {}, {phase}", k + 1, self.stages)
            }
            _ => status,
        }
    }

    /// A queued goal planned again (from elsewhere, or for another payload
    /// layout): its duration, its end and its actions' targets as `stages`
    /// have them.
    pub fn replanned(&mut self, stages: &[Stage]) {
        self.planned_duration = stages.iter().map(|s| s.path.duration()).sum();
        self.leg_durations = leg_durations(stages);
        self.stages = stages.len();
        self.end = stages.last().map_or(self.end, |s| s.path.end().into());
        self.actions = stages
            .iter()
            .filter_map(|s| s.action.map(|a| (a, s.path.end().into())))
            .collect();
    }
}

/// A payload set down by a goal (the estimate's reflector and swing at the
/// release).
pub use crate::model::Placement;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settle_takes_the_goal_tolerances_or_names_the_bad_one() {
        let req = |t: Option<f64>, s: Option<f64>| GoalRequest {
            target: Some([0.1, 0.0, 0.7]),
            duration: None,
            waypoints: None,
            frame: None,
            tolerance: t,
            swing_tolerance: s,
            profile: None,
        };
        assert_eq!(req(None, None).settle(), Ok(Settle::default()));
        let s = req(Some(1e-3), Some(1e-2)).settle().unwrap();
        assert_eq!((s.position_m, s.swing_rad), (1e-3, 1e-2));
        for (t, sw, field) in [
            (Some(0.0), None, "tolerance"),
            (Some(-1e-4), None, "tolerance"),
            (Some(0.2), None, "tolerance"),
            (None, Some(f64::NAN), "swing_tolerance"),
            (None, Some(1.0), "swing_tolerance"),
        ] {
            let e = req(t, sw).settle().unwrap_err().to_string();
            assert!(e.starts_with(&format!("`{field}`")), "{e}");
        }
    }

    #[test]
    fn request_shapes() {
        let r: GoalRequest = serde_json::from_str(r#"{"target":[0.1,0,0.7]}"#).unwrap();
        assert_eq!(r.legs().unwrap().len(), 1);
        let r: GoalRequest =
            serde_json::from_str(r#"{"waypoints":[{"target":[0.1,0,0.7]},{"target":[0,0,0.7],"duration":2}],"frame":"connection_point"}"#)
                .unwrap();
        assert_eq!(r.legs().unwrap()[1].duration, Some(2.0));
        assert_eq!(r.frame, Some(Frame::ConnectionPoint));
        let r: GoalRequest = serde_json::from_str(r#"{"waypoints":[]}"#).unwrap();
        assert_eq!(r.legs(), Err(GoalRequestError::NoWaypoints));
        let r: GoalRequest = serde_json::from_str(r#"{}"#).unwrap();
        assert!(r.legs().is_err());
        assert!(serde_json::from_str::<GoalRequest>(r#"{"target":[1,2]}"#).is_err());
        assert!(serde_json::from_str::<GoalRequest>(r#"{"target":[1,2,3],"x":1}"#).is_err());
    }
}
