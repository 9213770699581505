//! `cabletwin experiment online_calibration`: the on-line calibration
//! ([`crate::calibration::online`]) through ordinary goals of pick and
//! place. On a correct cell, ten minutes of goals, payloads and sensor
//! faults: no flag, no proposal. With a pulley that moves half a
//! millimetre during the run (the plant changed between two goals, as
//! `PATCH /api/sim/plant` changes the server's): how long until it is
//! flagged and a correction proposed, and whether the model the proposal
//! makes fits the moved cell (its goals settle, nothing flagged).

use nalgebra::Vector3;
use serde::Serialize;

use crate::calibration::online::{OnlineGeometry, Sample};
use crate::closed_loop::{run_goal, ClosedLoop, Release, StageObserver, Tick};
use crate::config::{Config, PlantTable};
use crate::control::ControlOutput;
use crate::estimator::fidelity::QUIET_S;
use crate::experiments::scenario::ScenarioError;
use crate::faults::SensorFault;
use crate::payload::Action;
use crate::planning::planner::{Frame, GoalSpec};
use crate::planning::settle::{dwell_s, Settle};
use crate::planning::stages::{Arrival, GoalRun, Outcome};
use crate::trajectory::Leg;

/// A case of the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineCase {
    /// Its name in the table.
    pub name: String,
    /// Which pulley moves and by how much (m), at [`MOVE_AT_S`]; `None`: a
    /// correct cell.
    pub moved: Option<(usize, [f64; 3])>,
    /// How long the goals run, simulated s.
    pub seconds: f64,
    /// A sensor fault injected at the start of each goal.
    pub faults: bool,
}

/// When the pulley moves (at the first goal boundary after), s.
pub const MOVE_AT_S: f64 = 20.0;

/// How long the proposal applied is run on the moved cell, s.
pub const APPLIED_S: f64 = 40.0;

/// The cases: a correct cell for ten minutes with faults, and each pulley
/// moved half a millimetre, down, sideways and along a diagonal.
pub fn cases() -> Vec<OnlineCase> {
    let h = 0.5e-3;
    let d = h / 3f64.sqrt();
    let mut v = vec![OnlineCase {
        name: "correct cell, faults".into(),
        moved: None,
        seconds: 600.0,
        faults: true,
    }];
    for (i, by, words) in [
        (0, [0.0, 0.0, -h], "down"),
        (1, [0.0, 0.0, -h], "down"),
        (2, [0.0, 0.0, -h], "down"),
        (0, [h, 0.0, 0.0], "+x"),
        (1, [0.0, h, 0.0], "+y"),
        (2, [d, d, d], "diagonal"),
    ] {
        v.push(OnlineCase {
            name: format!("pulley {i} 0.5 mm {words}"),
            moved: Some((i, by)),
            seconds: 90.0,
            faults: false,
        });
    }
    v
}

/// What a case measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OnlineRow {
    /// The case's name.
    pub name: String,
    /// Simulated seconds of goals.
    pub seconds: f64,
    /// Goals run and those that succeeded.
    pub goals: u32,
    /// Of [`OnlineRow::goals`].
    pub succeeded: u32,
    /// Rest readings taken.
    pub readings: u32,
    /// The largest residual of a rest reading while the cell was correct
    /// (before the move), m.
    pub worst_correct_m: f64,
    /// When the pulley moved, s (`None`: a correct cell).
    pub moved_at: Option<f64>,
    /// The first flag after the move (or on a correct cell: a false one),
    /// s after the move (after the start on a correct cell).
    pub flagged_after_s: Option<f64>,
    /// The first proposal, s after the move (after the start on a correct
    /// cell: a false one).
    pub proposed_after_s: Option<f64>,
    /// The proposal applied, on the moved cell for [`APPLIED_S`].
    pub applied: Option<Applied>,
}

/// The proposal applied to the model, run on the moved cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Applied {
    /// Goals run and those that succeeded.
    pub goals: u32,
    /// Of [`Applied::goals`].
    pub succeeded: u32,
    /// The model no longer fits (a flag).
    pub flagged: bool,
    /// The largest residual of a rest reading, m.
    pub worst_m: f64,
}

/// Feeds the on-line estimate from a closed-loop run, as the server does
/// from its telemetry.
struct Watch {
    online: OnlineGeometry,
    now: f64,
    quiet_until: f64,
    worst: f64,
    flagged_at: Option<f64>,
    proposed_at: Option<f64>,
    /// The plant is the model's (no pulley moved yet).
    correct: bool,
}

impl StageObserver for Watch {
    fn tick(&mut self, t: &Tick, out: &ControlOutput, _moving: bool) {
        self.now = t.time;
        let e = &out.estimate;
        let taken = self.online.observe(&Sample {
            time: t.time,
            connection_point: e.connection_point,
            reflector: e.reflector,
            rests: Sample::rests(
                e.connection_point_velocity.norm(),
                e.reflector_velocity.norm(),
                [e.theta_dot, e.phi_dot],
            ),
            full: !t.degraded && t.time >= self.quiet_until,
        });
        if taken {
            let est = self.online.estimate();
            if est.flagged && self.flagged_at.is_none() {
                self.flagged_at = Some(t.time);
            }
            if est.proposal && self.proposed_at.is_none() {
                self.proposed_at = Some(t.time);
            }
            if self.correct {
                if let Some(r) = self.online.last_residual() {
                    self.worst = r.iter().fold(self.worst, |w, x| w.max(x.abs()));
                }
            }
        }
    }
    fn gripped(&mut self, _: usize) {
        self.quiet_until = self.now + QUIET_S;
    }
    fn released(&mut self, _: &Release) {
        self.quiet_until = self.now + QUIET_S;
    }
}

/// What a run of goals saw.
struct Run {
    watch: Watch,
    goals: u32,
    succeeded: u32,
    moved_at: Option<f64>,
}

/// Pick and place on `cfg`'s robot (the model; its `[plant]` the truth)
/// for `seconds`, a fault injected at the start of each goal when
/// `faults`; at the first goal boundary after `moved.0` the plant becomes
/// `moved.1`'s.
fn run(
    cfg: &Config,
    seconds: f64,
    faults: bool,
    mut moved: Option<(f64, Config)>,
) -> Result<Run, ScenarioError> {
    let mut cl = ClosedLoop::new(cfg)?;
    let mut r = Run {
        watch: Watch {
            online: OnlineGeometry::new(cfg),
            now: 0.0,
            quiet_until: 0.0,
            worst: 0.0,
            flagged_at: None,
            proposed_at: None,
            correct: true,
        },
        goals: 0,
        succeeded: 0,
        moved_at: None,
    };
    // The job as an orchestrator sends it, one goal a leg: a payload
    // gripped where it lies, set down at a spot, the robot away, the
    // payload taken back to its pad, home. A goal that does not settle
    // ends aborted and the next one goes on from where the robot is.
    let home = cfg.start_reflector();
    let pad = Vector3::from(cfg.effective_payloads()[0].position);
    let spot = home + Vector3::new(-0.2, 0.2, -0.1);
    let far = home + Vector3::new(0.3, -0.2, 0.05);
    let job = [
        (None, Some(Action::Grip)),
        (Some(spot), Some(Action::Release)),
        (Some(far), None),
        (None, Some(Action::Grip)),
        (Some(pad), Some(Action::Release)),
        (Some(home), None),
    ];
    while cl.plant.pose().time < seconds {
        let now = cl.plant.pose().time;
        if moved.as_ref().is_some_and(|(at, _)| now >= *at) {
            if let Some((_, plant)) = moved.take() {
                cl.plant.set_body(&plant.plant());
                r.moved_at = Some(now);
                r.watch.correct = false;
            }
        }
        if faults {
            cl.plant
                .inject(SensorFault::in_turn(r.goals as usize, now + 0.5))
                .expect("the experiment's faults are valid");
        }
        let (target, action) = job[r.goals as usize % job.len()];
        let held = cl.plant.payloads().held().is_some();
        if (action == Some(Action::Grip) && held) || (action == Some(Action::Release) && !held) {
            // What the leg was for went wrong before it: skip it.
            r.goals += 1;
            continue;
        }
        // A grip goes where the payload lies.
        let target = target.unwrap_or_else(|| cl.plant.payloads().rest(0));
        let from = cl.controller.reference_now().pos;
        let stages = GoalSpec::new(
            vec![Leg {
                target,
                duration: None,
            }],
            vec![action],
            Frame::Reflector,
            cl.controller.kind().profile(),
        )
        .plan(cfg, from, cl.plant.payloads())
        .map_err(|e| ScenarioError::Goal {
            cycle: r.goals as usize,
            message: e.to_string(),
        })?;
        let arrival = Arrival::Settle(Settle::default(), dwell_s(cfg.l, cfg.g));
        let mut goal = GoalRun::new(stages, arrival);
        let outcome = run_goal(&mut cl, cfg, &mut goal, &mut r.watch)?;
        r.goals += 1;
        if outcome == Outcome::Succeeded {
            r.succeeded += 1;
        }
    }
    Ok(r)
}

/// `cfg`'s plant with pulley `i` moved `by` (m), every value of the truth
/// written out: a model moved later (the proposal applied) leaves it.
pub fn pulley_moved(cfg: &Config, i: usize, by: [f64; 3]) -> Config {
    let truth = cfg.plant();
    let mut p = truth.pulleys;
    for k in 0..3 {
        p[i][k] += by[k];
    }
    Config {
        plant: Some(PlantTable {
            pulleys: Some(p),
            l: Some(truth.l),
            m1: Some(truth.m1),
            m2: Some(truth.m2),
            cable_offsets: Some(truth.cable_offsets),
        }),
        ..cfg.clone()
    }
}

/// Runs `case` on the robot of `cfg`.
pub fn run_case(cfg: &Config, case: &OnlineCase) -> Result<OnlineRow, ScenarioError> {
    let moved = case
        .moved
        .map(|(i, by)| (MOVE_AT_S, pulley_moved(cfg, i, by)));
    let truth = moved.as_ref().map(|m| m.1.clone());
    let r = run(cfg, case.seconds, case.faults, moved)?;
    let since = r.moved_at.unwrap_or(0.0);
    let after = |t: Option<f64>| t.map(|t| t - since);
    let applied = match (r.watch.online.proposed(cfg), truth) {
        (Some(mut model), Some(truth)) => {
            model.plant = truth.plant;
            let a = run(&model, APPLIED_S, false, None)?;
            Some(Applied {
                goals: a.goals,
                succeeded: a.succeeded,
                flagged: a.watch.flagged_at.is_some(),
                worst_m: a.watch.worst,
            })
        }
        _ => None,
    };
    Ok(OnlineRow {
        name: case.name.clone(),
        seconds: case.seconds,
        goals: r.goals,
        succeeded: r.succeeded,
        readings: r.watch.online.estimate().readings,
        worst_correct_m: r.watch.worst,
        moved_at: r.moved_at,
        flagged_after_s: after(r.watch.flagged_at),
        proposed_after_s: after(r.watch.proposed_at),
        applied,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pulley moved half a millimetre is flagged within 10 s and a
    /// correction proposed within 60 s; applied, the model fits the moved
    /// cell (goals settle, nothing flagged).
    #[test]
    fn a_moved_pulley_is_flagged_proposed_and_its_correction_fits() {
        let cfg = Config::default();
        let case = &cases()[2];
        let row = run_case(&cfg, case).unwrap();
        eprintln!("{row:?}");
        let flagged = row.flagged_after_s.expect("flagged");
        assert!((0.0..=10.0).contains(&flagged), "{row:?}");
        let proposed = row.proposed_after_s.expect("proposed");
        assert!(proposed <= 60.0, "{row:?}");
        let a = row.applied.as_ref().expect("applied");
        assert!(
            !a.flagged && a.succeeded == a.goals && a.goals > 0,
            "{row:?}"
        );
    }

    /// Two minutes of goals with faults on a correct cell: no flag, no
    /// proposal, and readings taken.
    #[test]
    fn a_correct_cell_is_never_flagged_through_goals_payloads_and_faults() {
        let cfg = Config::default();
        let case = OnlineCase {
            seconds: 120.0,
            ..cases()[0].clone()
        };
        let row = run_case(&cfg, &case).unwrap();
        assert!(row.readings > 15, "{row:?}");
        assert_eq!(
            (row.flagged_after_s, row.proposed_after_s),
            (None, None),
            "{row:?}"
        );
        assert!(
            row.worst_correct_m < 0.5 * crate::calibration::online::FLAG_M,
            "{row:?}"
        );
    }

    /// Every case of the experiment (the figures are the experiment's).
    #[test]
    #[ignore = "the experiment's figures: cabletwin experiment online_calibration"]
    fn every_case() {
        for case in cases() {
            eprintln!("{:?}", run_case(&Config::default(), &case).unwrap());
        }
    }
}
