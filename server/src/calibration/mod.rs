//! Calibrations on the server: what a request says, how a calibration
//! shows, and the book of them.
//!
//! One owner: the goals thread ([`crate::goals::keeper`]) runs a
//! calibration's poses on the control loop (core's stage engine, fed the
//! loop's raw readings through a [`crate::runtime::control_loop::Tap`]),
//! answers each measurement, starts the fit on a thread of its own and is
//! the only writer of the [`CalibrationBook`]; the handlers check a
//! request, hand it over and read the book. The procedure, the fits and
//! what the poses can tell apart are core's ([`cabletwin_core::calibration`]).

pub mod cli;
pub mod job;
pub mod online;

use std::collections::BTreeMap;

use cabletwin_core::calibration::{
    CalibrationError, CalibrationResult, Groups, Region, Request, POSES_DEFAULT,
};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Calibrations the book keeps (the oldest finished ones go first).
pub const BOOK_CAPACITY: usize = 256;

/// The body of `POST /api/calibration`: every field optional.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"poses": 16, "parameters": ["pulleys", "cable_offsets", "l", "masses"]}))]
pub struct CalibrationRequest {
    /// Rest poses, 6 to 100 (default 16).
    /// (An integral number such as `16.0` is an integer, as JSON Schema
    /// counts it.)
    #[serde(default)]
    #[schema(value_type = Option<i64>, minimum = 6, maximum = 100)]
    pub poses: Option<f64>,
    /// What to identify: `pulleys`, `cable_offsets`, `l`, `masses`
    /// (default all). Read as names, so an unknown one is a 422 naming
    /// `parameters`.
    #[serde(default)]
    #[schema(value_type = Option<Vec<cabletwin_core::calibration::Group>>, min_items = 1)]
    pub parameters: Option<Vec<String>>,
    /// Where the poses may lie (reflector positions, m); default: the safe
    /// part of the workspace.
    #[serde(default)]
    pub region: Option<Region>,
}

impl CalibrationRequest {
    /// Core's request, or what is wrong, naming the field (`poses`,
    /// `parameters`; `region` is checked against the workspace when the
    /// poses are planned).
    pub fn checked(&self) -> Result<Request, CalibrationError> {
        let poses = match self.poses {
            None => POSES_DEFAULT,
            Some(n) if n.fract() != 0.0 || !n.is_finite() => {
                return Err(CalibrationError::Invalid {
                    field: "poses",
                    message: format!("must be a whole number 6 to 100, got {n}"),
                })
            }
            // Below 0 or beyond usize: out of range all the same.
            Some(n) if n < 0.0 => 0,
            Some(n) => n.min(usize::MAX as f64) as usize,
        };
        let groups = match &self.parameters {
            None => Groups::ALL,
            Some(names) => Groups::parse(names)?,
        };
        Ok(Request {
            poses,
            groups,
            region: self.region,
        })
    }
}

/// Lifecycle of a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationStatus {
    /// Moving through the poses, measuring, or fitting.
    Running,
    /// Fitted: `result` holds the parameters.
    Succeeded,
    /// Given up (a pose unreachable or never still, a fault, a fit that did
    /// not converge): `reason` says why; the model is as it was.
    Aborted,
    /// Canceled by a request; the robot was brought to rest.
    Canceled,
}

/// What a running calibration is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationStep {
    /// Moving to a rest pose, or waiting there until the raw readings are
    /// still.
    Poses,
    /// Exciting the pendulum and recording its swing.
    Swing,
    /// Fitting the parameters (off the control thread).
    Fitting,
}

/// A calibration as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibrationView {
    /// Id, increasing from 1 (never reused, across restarts too).
    pub id: u64,
    /// Lifecycle status.
    pub status: CalibrationStatus,
    /// Why it was aborted or canceled.
    pub reason: Option<String>,
    /// What it does while running (null once finished).
    pub step: Option<CalibrationStep>,
    /// Rest poses measured so far.
    pub pose: usize,
    /// Rest poses planned.
    pub poses: usize,
    /// The parameter groups asked for.
    pub parameters: Vec<String>,
    /// Simulated (plant) time it started, s.
    pub started: f64,
    /// Simulated time it finished, s.
    pub finished: Option<f64>,
    /// Simulated time its result was applied, s (null: not applied).
    pub applied: Option<f64>,
    /// The identified parameters, once succeeded.
    pub result: Option<CalibrationResult>,
}

impl CalibrationView {
    /// A calibration just started.
    pub fn running(id: u64, poses: usize, groups: &Groups, now: f64) -> Self {
        Self {
            id,
            status: CalibrationStatus::Running,
            reason: None,
            step: Some(CalibrationStep::Poses),
            pose: 0,
            poses,
            parameters: groups.names().into_iter().map(String::from).collect(),
            started: now,
            finished: None,
            applied: None,
            result: None,
        }
    }

    /// Ends it with `status` at `now`.
    pub fn finish(&mut self, status: CalibrationStatus, now: f64, reason: Option<String>) {
        self.status = status;
        self.reason = reason;
        self.step = None;
        self.finished = Some(now);
    }
}

/// Every calibration: written by the goals thread alone, read by the
/// handlers.
#[derive(Debug, Default)]
pub struct CalibrationBook {
    entries: BTreeMap<u64, CalibrationView>,
}

impl CalibrationBook {
    /// A book holding what the journal kept.
    pub fn restored(entries: impl IntoIterator<Item = CalibrationView>) -> Self {
        let mut b = Self::default();
        for e in entries {
            b.put(e);
        }
        b
    }

    /// Stores (or replaces) an entry; beyond [`BOOK_CAPACITY`] the oldest
    /// finished one goes.
    pub fn put(&mut self, view: CalibrationView) {
        self.entries.insert(view.id, view);
        while self.entries.len() > BOOK_CAPACITY {
            let oldest = self
                .entries
                .values()
                .find(|v| v.status != CalibrationStatus::Running)
                .map(|v| v.id);
            match oldest {
                Some(id) => self.entries.remove(&id),
                None => break,
            };
        }
    }

    /// One calibration.
    pub fn get(&self, id: u64) -> Option<&CalibrationView> {
        self.entries.get(&id)
    }

    /// Changes one in place; `None` for an unknown id.
    pub fn update<T>(&mut self, id: u64, f: impl FnOnce(&mut CalibrationView) -> T) -> Option<T> {
        self.entries.get_mut(&id).map(f)
    }

    /// Every calibration, oldest first.
    pub fn all(&self) -> Vec<CalibrationView> {
        self.entries.values().cloned().collect()
    }

    /// The calibration running, if any.
    pub fn running(&self) -> Option<&CalibrationView> {
        self.entries
            .values()
            .find(|v| v.status == CalibrationStatus::Running)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_is_read_with_its_defaults_and_names_what_is_wrong() {
        let r = CalibrationRequest::default().checked().unwrap();
        assert_eq!((r.poses, r.groups, r.region), (16, Groups::ALL, None));
        let body: CalibrationRequest =
            serde_json::from_str(r#"{"poses": 8, "parameters": ["l"]}"#).unwrap();
        let r = body.checked().unwrap();
        assert_eq!(r.poses, 8);
        assert!(r.groups.l && !r.groups.pulleys);
        let bad = CalibrationRequest {
            parameters: Some(vec!["lengths".into()]),
            ..Default::default()
        };
        assert!(matches!(
            bad.checked(),
            Err(CalibrationError::Invalid {
                field: "parameters",
                ..
            })
        ));
        assert!(serde_json::from_str::<CalibrationRequest>(r#"{"pose": 8}"#).is_err());
        let whole: CalibrationRequest = serde_json::from_str(r#"{"poses": 21.0}"#).unwrap();
        assert_eq!(whole.checked().unwrap().poses, 21);
        let half: CalibrationRequest = serde_json::from_str(r#"{"poses": 20.5}"#).unwrap();
        assert!(matches!(
            half.checked(),
            Err(CalibrationError::Invalid { field: "poses", .. })
        ));
    }

    #[test]
    fn the_book_keeps_the_newest_and_never_drops_the_running_one() {
        let mut b = CalibrationBook::default();
        b.put(CalibrationView::running(1, 16, &Groups::ALL, 0.0));
        for id in 2..=(BOOK_CAPACITY as u64 + 5) {
            let mut v = CalibrationView::running(id, 16, &Groups::ALL, 0.0);
            v.finish(CalibrationStatus::Canceled, 1.0, None);
            b.put(v);
        }
        assert_eq!(b.all().len(), BOOK_CAPACITY);
        assert_eq!(b.running().map(|v| v.id), Some(1));
        assert!(b.get(2).is_none() && b.get(BOOK_CAPACITY as u64 + 5).is_some());
    }
}
