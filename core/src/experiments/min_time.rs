//! The `min_time` experiment (docs/experiments.md): the legs of the
//! `pickplace` job and 50 seeded random rest-to-rest moves, each planned
//! with [`Timing::MinTime`](crate::config::Timing::MinTime), as JSON a
//! general optimal-control solver reads (`scripts/min-time-ref.sh` solves
//! each leg's least time T* by direct collocation on the same model and
//! bounds, and gives T/T*).

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::pickplace::place_spot;
use crate::config::Config;
use crate::planning::min_time::{min_time_leg, LegCheck, MinTimeLeg, Shape};
use crate::planning::planner::SampleCheck;
use crate::trajectory::PlanError;

/// Random moves a robot.
pub const RANDOM_MOVES: usize = 50;

/// The seed of the random moves.
pub const SEED: u64 = 36;

/// The robot as the reference solver needs it (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotModel {
    /// The three pulleys, m.
    pub pulleys: [[f64; 3]; 3],
    /// Connection point and platform, kg.
    pub m1: f64,
    /// Reflector, kg (a leg adds what it carries).
    pub m2: f64,
    /// Rod, m.
    pub l: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Cable force bounds, N, and the margin kept free inside them.
    pub force_min: f64,
    /// See `force_min`.
    pub force_max: f64,
    /// See `force_min`.
    pub margin: f64,
    /// Height of the lowest pulley, m (the connection point stays 5 cm below).
    pub top: f64,
    /// The drives' force lag, s (the planner's force-rate bound; the
    /// reference solver has none).
    pub force_lag_s: f64,
}

impl RobotModel {
    /// The model of `cfg`'s robot.
    pub fn of(cfg: &Config) -> Self {
        Self {
            pulleys: cfg.pulleys,
            m1: cfg.m1,
            m2: cfg.m2,
            l: cfg.l,
            g: cfg.g,
            force_min: cfg.force_min,
            force_max: cfg.force_max,
            margin: cfg.force_margin(),
            top: cfg
                .pulleys
                .iter()
                .map(|p| p[2])
                .fold(f64::INFINITY, f64::min),
            force_lag_s: cfg.sensors.force_lag_s,
        }
    }
}

/// A rest-to-rest leg of the reflector.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LegSpec {
    /// `pick a`, `place a`, `home a`, ... or `random 7`.
    pub name: String,
    /// From, m.
    pub from: [f64; 3],
    /// To, m.
    pub to: [f64; 3],
    /// Payload carried, kg.
    pub carried: f64,
}

/// A leg as planned.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LegRow {
    /// The leg.
    #[serde(flatten)]
    pub leg: LegSpec,
    /// Its length, m.
    pub distance_m: f64,
    /// The planned duration T, s.
    pub duration_s: f64,
    /// `s_curve`, `split`, `sweep` or `ride` ([`Shape`]).
    pub shape: &'static str,
    /// The shape's rise ([`Shape::rise`]).
    pub rise: f64,
}

/// The legs of the `pickplace` job on `cfg`'s cell: for each payload there
/// and back, the pick (from the start), the carry, the way home.
pub fn pickplace_legs(cfg: &Config) -> Vec<LegSpec> {
    let start = cfg.start_reflector();
    let cell = cfg.effective_payloads();
    let mut out = Vec::new();
    let there = cell
        .iter()
        .map(|p| (p, Vector3::from(p.position), place_spot(cfg, p.position)));
    let back = cell
        .iter()
        .map(|p| (p, place_spot(cfg, p.position), Vector3::from(p.position)));
    for (k, (p, pick, place)) in there.chain(back).enumerate() {
        let way = if k < cell.len() { "" } else { " back" };
        let leg = |name: &str, a: Vector3<f64>, b: Vector3<f64>, kg: f64| LegSpec {
            name: format!("{name} {}{way}", p.name),
            from: a.into(),
            to: b.into(),
            carried: kg,
        };
        out.push(leg("pick", start, pick, 0.0));
        out.push(leg("carry", pick, place, p.mass));
        out.push(leg("home", place, start, 0.0));
    }
    out
}

/// [`RANDOM_MOVES`] seeded rest-to-rest moves of the bare reflector
/// between poses it can hold: uniform in a box about the start, `0.3 R`
/// to each side and from `0.3 R` below to `0.1 R` above it (`R` the
/// pulleys' mean distance from the start's vertical), at least 5 cm long.
pub fn random_legs(cfg: &Config) -> Vec<LegSpec> {
    let start = cfg.start_reflector();
    let r = cfg
        .pulley_vectors()
        .iter()
        .map(|p| ((p.x - start.x).powi(2) + (p.y - start.y).powi(2)).sqrt())
        .sum::<f64>()
        / 3.0;
    let check = SampleCheck::new(cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let pose = |rng: &mut rand_chacha::ChaCha8Rng| loop {
        let p = start
            + Vector3::new(
                rng.random_range(-0.3..0.3) * r,
                rng.random_range(-0.3..0.3) * r,
                rng.random_range(-0.3..0.1) * r,
            );
        if check.check(&crate::trajectory::RefSample::rest(p)).is_ok() {
            return p;
        }
    };
    let mut out = Vec::with_capacity(RANDOM_MOVES);
    while out.len() < RANDOM_MOVES {
        let (a, b) = (pose(&mut rng), pose(&mut rng));
        if (b - a).norm() < 0.05 {
            continue;
        }
        out.push(LegSpec {
            name: format!("random {}", out.len() + 1),
            from: a.into(),
            to: b.into(),
            carried: 0.0,
        });
    }
    out
}

/// Plans `leg` on `cfg`'s robot with [`min_time_leg`], as the planner does
/// a stage of one leg.
pub fn plan_leg(cfg: &Config, leg: &LegSpec) -> Result<MinTimeLeg, PlanError> {
    let check = SampleCheck::carrying(cfg, leg.carried, leg.carried);
    let legs = LegCheck::new(cfg, &check);
    min_time_leg(
        cfg,
        &legs,
        Vector3::from(leg.from),
        Vector3::from(leg.to),
        60.0,
    )
}

/// `leg` planned, as a row.
pub fn row(leg: LegSpec, planned: &MinTimeLeg) -> LegRow {
    LegRow {
        distance_m: (Vector3::from(leg.to) - Vector3::from(leg.from)).norm(),
        duration_s: planned.duration,
        shape: match planned.shape {
            Shape::SCurve(_) => "s_curve",
            Shape::Sweep { .. } => "sweep",
            Shape::Split { .. } => "split",
            Shape::Ride { .. } => "ride",
        },
        rise: planned.shape.rise(),
        leg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::ClosedLoop;
    use crate::config::{ControllerKind, Disturbance};
    use crate::control::Controller;

    /// Saturated ticks, the largest pendulum swing (rad) and tracking error
    /// (m) of `kind` following the job's first min_time leg for 1.5 s.
    fn follow_first_pick(kind: ControllerKind, disturbance: Disturbance) -> (usize, f64, f64) {
        let cfg = Config {
            controller: kind,
            disturbance,
            ..Config::default()
        };
        let leg = &pickplace_legs(&cfg)[0];
        let path = plan_leg(&cfg, leg)
            .unwrap()
            .path(Vector3::from(leg.from), Vector3::from(leg.to))
            .unwrap();
        let mut cl = ClosedLoop::with_controller(&cfg, Controller::new(&cfg).unwrap()).unwrap();
        let r = cl.controller.shape(path);
        cl.controller.start_motion(r);
        let (mut saturated, mut swing, mut tracking) = (0, 0.0f64, 0.0f64);
        for _ in 0..1500 {
            let (t, _) = cl.step_with_output().unwrap();
            saturated += usize::from(t.saturated);
            swing = swing.max(t.angles[0].hypot(t.angles[1]));
            let e = Vector3::from(t.reference) - Vector3::from(t.reflector);
            tracking = tracking.max(e.norm());
        }
        (saturated, swing, tracking)
    }

    /// Why a min_time goal needs `flat` (the planner's 422 naming
    /// `profile`): fed the job's first min_time leg, `el_lqr` (whose
    /// feed-forward knows no pendulum dynamics) holds a cable at its lower
    /// force limit for hundreds of periods and the pendulum swings far past
    /// the planned swing, even on the ideal plant; `flat` tracks the same leg
    /// on the realistic one within a few millimetres, no force at a limit.
    #[test]
    fn el_lqr_saturates_on_a_min_time_leg_that_flat_tracks() {
        let (sat, swing, tracking) = follow_first_pick(ControllerKind::ElLqr, Disturbance::Ideal);
        assert!(
            sat > 300 && swing > 0.45 && tracking > 0.05,
            "{sat} {swing} {tracking}"
        );
        let (sat, swing, tracking) =
            follow_first_pick(ControllerKind::Flat, Disturbance::Realistic);
        assert!(
            sat == 0 && swing < 0.4 && tracking < 2e-3,
            "{sat} {swing} {tracking}"
        );
    }
}
