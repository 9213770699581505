//! The goal book: every goal submitted (the last [`BOOK_CAPACITY`]) as the
//! API shows it, and the cell's payloads as the server knows them.
//!
//! Written by the goals thread alone ([`super::keeper`]), through the
//! transitions of the lifecycle (`insert`, `replanned`, `activate`,
//! `progress`, `canceling`, `action_done`, `finish`); the handlers only read
//! it.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::{GoalStatus, GoalView, Placement};
use crate::model::{Action, Layout, Phase, Stage};
use crate::runtime::control_loop::ActionDone;

/// The cell's payloads as the server knows them: their names and where
/// each rests, or which one is held. Kept by the goal book from the
/// grips and releases the control loop reports ([`ActionDone`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Names, by index.
    pub names: Vec<String>,
    /// Masses, kg.
    pub masses: Vec<f64>,
    /// Where they are.
    pub layout: Layout,
    /// Grip radius, m.
    pub grip_radius: f64,
}

/// Goals kept in the book at most: the oldest finished ones are dropped
/// beyond it.
pub const BOOK_CAPACITY: usize = 1000;

/// Every goal, by id (the last [`BOOK_CAPACITY`]), and the cell's payloads.
#[derive(Debug, Default)]
pub struct GoalBook {
    goals: BTreeMap<u64, GoalView>,
    last_id: u64,
    cell: Option<Cell>,
    /// Goals written since [`GoalBook::take_changed`] last ran (for the journal).
    changed: Vec<u64>,
}

impl GoalBook {
    /// The book of a cell with these payloads.
    pub fn with_cell(cell: Cell) -> Self {
        Self {
            cell: Some(cell),
            ..Self::default()
        }
    }

    /// Goal ids continue after `last_id` (the journal's highest: ids are
    /// never reused across restarts).
    pub fn resume_after(&mut self, last_id: u64) {
        self.last_id = self.last_id.max(last_id);
    }

    /// The goals written since the last call, each once, oldest first.
    pub fn take_changed(&mut self) -> Vec<u64> {
        let mut ids = std::mem::take(&mut self.changed);
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Adds a goal as `queued` under the next id (increasing from 1), and
    /// drops the oldest finished one beyond [`BOOK_CAPACITY`]. Returns its
    /// entry.
    pub fn insert(&mut self, mut goal: GoalView) -> &GoalView {
        self.last_id += 1;
        goal.id = self.last_id;
        goal.status = GoalStatus::Queued;
        self.goals.insert(goal.id, goal);
        self.changed.push(self.last_id);
        while self.goals.len() > BOOK_CAPACITY {
            let Some(old) = self
                .goals
                .values()
                .find(|g| g.status.is_terminal())
                .map(|g| g.id)
            else {
                break;
            };
            self.goals.remove(&old);
        }
        &self.goals[&self.last_id]
    }

    /// `queued → active` at simulated time `time`.
    pub fn activate(&mut self, id: u64, time: f64) {
        if let Some(g) = self.open_mut(id) {
            g.status = GoalStatus::Active;
            g.started.get_or_insert(time);
        }
    }

    /// A queued goal was planned again as `stages`.
    pub fn replanned(&mut self, id: u64, stages: &[Stage]) {
        if let Some(g) = self.open_mut(id) {
            g.replanned(stages);
        }
    }

    /// The running goal entered stage `stage` (from 0) or a new `phase` of it.
    pub fn progress(&mut self, id: u64, stage: usize, phase: Phase) {
        if let Some(g) = self.open_mut(id) {
            g.stage = Some(stage);
            g.phase = Some(phase);
        }
    }

    /// `active → canceling`: the robot is being brought to rest.
    pub fn canceling(&mut self, id: u64) {
        if let Some(g) = self.open_mut(id) {
            g.status = GoalStatus::Canceling;
            g.reason = Some("canceled".into());
        }
    }

    /// Ends a goal (`status` succeeded, canceled or aborted) at `time`.
    /// A goal already finished stays as it ended.
    pub fn finish(
        &mut self,
        id: u64,
        status: GoalStatus,
        time: f64,
        final_error: Option<f64>,
        reason: Option<&str>,
    ) {
        debug_assert!(status.is_terminal());
        if let Some(g) = self.open_mut(id) {
            g.status = status;
            g.phase = None;
            g.finished = Some(time);
            g.final_error = final_error;
            if let Some(r) = reason {
                g.reason = Some(r.to_string());
            }
        }
    }

    /// A grip or release of goal `id` is done: the cell's layout follows it,
    /// and a release is one more placement of the goal.
    pub fn action_done(&mut self, id: u64, a: &ActionDone) {
        let Some(g) = self.goals.get_mut(&id) else {
            return;
        };
        g.actions_done += 1;
        self.changed.push(id);
        let Some(cell) = self.cell.as_mut() else {
            return;
        };
        let at = Vector3::from(a.position);
        match a.action {
            Action::Grip => {
                let _ = cell.layout.hold(a.payload);
            }
            Action::Release => {
                let _ = cell.layout.release(&at);
                g.placements.push(Placement::new(
                    cell.names.get(a.payload).cloned().unwrap_or_default(),
                    a.position,
                    a.target,
                    a.swing_rad,
                ));
            }
        }
    }

    /// An open goal's entry, to write (marked changed).
    fn open_mut(&mut self, id: u64) -> Option<&mut GoalView> {
        let g = self
            .goals
            .get_mut(&id)
            .filter(|g| !g.status.is_terminal())?;
        self.changed.push(id);
        Some(g)
    }

    /// The cell, as the loop's grips and releases have left it.
    pub fn cell(&self) -> Option<&Cell> {
        self.cell.as_ref()
    }

    /// Every payload as the Rerun scene shows it: name, where it rests (or
    /// was picked up), held.
    pub fn payload_marks(&self) -> Vec<(String, [f64; 3], bool)> {
        self.cell.as_ref().map_or_else(Vec::new, |c| {
            c.names
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    (
                        n.clone(),
                        c.layout.rest(i).into(),
                        c.layout.held() == Some(i),
                    )
                })
                .collect()
        })
    }

    /// Where the payloads will be once the open goals' remaining actions
    /// are done (a new goal is planned against it).
    pub fn projected_layout(&self) -> Layout {
        self.layout_before(u64::MAX)
    }

    /// Where the payloads will be when goal `id` starts: as the grips and
    /// releases done left them, then the remaining actions of the open goals
    /// before it.
    pub fn layout_before(&self, id: u64) -> Layout {
        let Some(cell) = &self.cell else {
            return Layout::new(&[]);
        };
        let mut l = cell.layout.clone();
        for g in self
            .goals
            .range(..id)
            .map(|(_, g)| g)
            .filter(|g| !g.status.is_terminal())
        {
            for (a, at) in g.actions.iter().skip(g.actions_done) {
                let at = Vector3::from(*at);
                let _ = match a {
                    Action::Grip => l.grip(&at, cell.grip_radius, None),
                    Action::Release => l.release(&at),
                };
            }
        }
        l
    }

    /// One goal.
    pub fn get(&self, id: u64) -> Option<&GoalView> {
        self.goals.get(&id)
    }

    /// The oldest goal that is not finished, if any.
    pub fn first_open(&self) -> Option<&GoalView> {
        self.goals.values().find(|g| !g.status.is_terminal())
    }

    /// Where the last goal that is not finished ends, if any.
    pub fn last_open_end(&self) -> Option<[f64; 3]> {
        self.goals
            .values()
            .rev()
            .find(|g| !g.status.is_terminal())
            .map(|g| g.end)
    }

    /// All goals, oldest first.
    pub fn all(&self) -> Vec<GoalView> {
        self.goals.values().cloned().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Frame;

    fn goal() -> GoalView {
        let mut g = GoalView::planned(vec![], Frame::Reflector, &Default::default(), 0.0, &[]);
        g.end = [0.1, 0.0, 0.7];
        g
    }

    #[test]
    fn ids_increase_and_a_finished_goal_stays_as_it_ended() {
        let mut b = GoalBook::default();
        assert_eq!(b.insert(goal()).id, 1);
        let id = b.insert(goal()).id;
        assert_eq!(id, 2);
        b.activate(id, 1.0);
        b.canceling(id);
        b.finish(id, GoalStatus::Canceled, 2.0, Some(1e-5), None);
        // Nothing moves a finished goal again.
        b.activate(id, 3.0);
        b.canceling(id);
        b.finish(id, GoalStatus::Aborted, 4.0, None, Some("fault"));
        let g = b.get(id).unwrap();
        assert_eq!(g.status, GoalStatus::Canceled);
        assert_eq!(g.reason.as_deref(), Some("canceled"));
        assert_eq!((g.started, g.finished), (Some(1.0), Some(2.0)));
        assert_eq!(g.final_error, Some(1e-5));
        // Unknown ids are ignored.
        b.activate(99, 1.0);
        assert_eq!(b.all().len(), 2);
        assert_eq!(b.last_open_end(), Some([0.1, 0.0, 0.7]), "goal 1 is open");
    }

    #[test]
    fn the_book_keeps_the_last_thousand_and_never_drops_an_open_goal() {
        let mut b = GoalBook::default();
        let open = b.insert(goal()).id;
        for _ in 0..BOOK_CAPACITY + 10 {
            let id = b.insert(goal()).id;
            b.finish(id, GoalStatus::Succeeded, 1.0, None, None);
        }
        assert_eq!(b.all().len(), BOOK_CAPACITY);
        assert!(b.get(open).is_some(), "the open goal is kept");
        assert!(b.get(2).is_none(), "the oldest finished one is gone");
    }

    #[test]
    fn every_write_is_marked_for_the_journal_and_ids_resume() {
        let mut b = GoalBook::default();
        b.resume_after(41);
        let id = b.insert(goal()).id;
        assert_eq!(id, 42);
        b.activate(id, 1.0);
        b.progress(id, 0, Phase::Following);
        assert_eq!(b.take_changed(), vec![42]);
        assert!(b.take_changed().is_empty());
        b.finish(id, GoalStatus::Succeeded, 2.0, None, None);
        b.finish(id, GoalStatus::Aborted, 3.0, None, None);
        assert_eq!(
            b.take_changed(),
            vec![42],
            "a finished goal is not written again"
        );
        b.activate(id, 4.0);
        assert!(b.take_changed().is_empty());
    }
}
