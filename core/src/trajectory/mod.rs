//! Reference generators of the controller: the trajectory planning block of
//! the paper's Fig. 4 (sec. 3.1, "Trajectory Planning").
//!
//! The paper plans "a cubic polynomial trajectory for the reference position
//! (see Spong (2012)). This results in a quadratic profile of the velocity and
//! a linear profile of the acceleration." [`Profile::Cubic`] is that profile;
//! [`Profile::Quintic`], [`Profile::Septic`] and [`Profile::Nonic`] are the
//! smoother ones a flatness-based controller needs (it feeds the reference's
//! jerk and snap forward).
//!
//! Every reference implements [`Reference`]: `sample(t)` returns position and
//! its first four time derivatives ([`RefSample`]) at `t` seconds after the
//! reference's start. Sampling is allocation-free and cheap (it runs on every
//! 1 ms control tick); building a reference may allocate.
//!
//! | item | what it is |
//! | --- | --- |
//! | [`Profile`], [`Peaks`], [`Limits`], [`min_duration`] | the normalized rest-to-rest polynomials, their exact peaks, the shortest duration within kinematic limits |
//! | [`cruise_duration`] | the shortest rest-to-rest move with a cruise phase: speed up along the profile's ramp, cruise at `v_max`, slow down |
//! | [`Path`], [`TimedLeg`], [`ViaVelocity`], [`Piece`] | legs with their durations decided, velocity continuous through them (Spong's heuristic), legs between rests optionally with a cruise phase |
//! | [`Sinusoid`] | the excitation of the `robustness` experiment (docs/experiments.md, Table 4) with a smoothstep amplitude ramp |
//! | [`Hold`] | a fixed point |
//! | [`Shaper`], [`Shaped`] | ZV / ZVD input shaping (Singer & Seering) of any reference |
//! | [`check_path`], [`sampled_peaks`] | dense checks of a reference (workspace, cable forces, limits) |
//! | [`min_duration_feasible`], [`plan_path`], [`search_duration`], [`SearchOptions`] | shortest duration that passes a caller's feasibility test (cable forces, workspace) |
//!
//! Time convention of every reference: before `t = 0` it holds its start at
//! rest, on `[0, duration]` it follows its law (so the samples at exactly `0`
//! and `duration` are the one-sided limits from inside, e.g. the cubic's
//! acceleration steps show there), after `duration` it holds its end at rest.

mod path;
mod profile;
mod search;
mod shaper;
mod sinusoid;

pub use path::{Knot, Path, Piece, TimedLeg, ViaVelocity};
pub use profile::{cruise_duration, min_duration, Cruise, LimitViolation, Limits, Peaks, Profile};
pub use search::{min_duration_feasible, plan_path, search_duration, Leg, SearchOptions};
pub use shaper::{Shaped, Shaper};
pub use sinusoid::Sinusoid;

use nalgebra::Vector3;

/// The reference at one instant: position and its time derivatives up to the
/// fourth. A derivative a profile does not have (or has only as a Dirac
/// impulse, like the cubic's jerk at its ends) is reported as its value away
/// from the impulse, zero for a polynomial of too low a degree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefSample {
    /// Position (m).
    pub pos: Vector3<f64>,
    /// Velocity (m/s).
    pub vel: Vector3<f64>,
    /// Acceleration (m/s²).
    pub acc: Vector3<f64>,
    /// Jerk (m/s³).
    pub jerk: Vector3<f64>,
    /// Snap (m/s⁴).
    pub snap: Vector3<f64>,
}

impl RefSample {
    /// At rest at `pos`: every derivative zero.
    pub fn rest(pos: Vector3<f64>) -> Self {
        Self {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
            jerk: Vector3::zeros(),
            snap: Vector3::zeros(),
        }
    }

    /// The position and its derivatives as an array `[pos, vel, acc, jerk, snap]`.
    pub fn derivatives(&self) -> [Vector3<f64>; 5] {
        [self.pos, self.vel, self.acc, self.jerk, self.snap]
    }

    /// Builds a sample from `[pos, vel, acc, jerk, snap]`.
    pub fn from_derivatives(d: [Vector3<f64>; 5]) -> Self {
        Self {
            pos: d[0],
            vel: d[1],
            acc: d[2],
            jerk: d[3],
            snap: d[4],
        }
    }

    /// `self += a · other`, every derivative (used to superpose references).
    pub(crate) fn add_scaled(&mut self, a: f64, other: &RefSample) {
        self.pos += a * other.pos;
        self.vel += a * other.vel;
        self.acc += a * other.acc;
        self.jerk += a * other.jerk;
        self.snap += a * other.snap;
    }

    /// True when every component of every derivative is finite.
    pub fn is_finite(&self) -> bool {
        self.derivatives()
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }
}

/// A reference signal for the connection point or the reflector.
///
/// Inputs: time `t` since the reference's start (s). Output: [`RefSample`].
/// No state: `sample` is a pure function of `t`, so references can be
/// sampled out of order (the planner's dense checks do).
///
/// Contract: for `t < 0`, `sample(t)` is `RefSample::rest(start)`; for
/// `t > duration()`, `RefSample::rest(end)`. Implementations do not
/// allocate in `sample`.
pub trait Reference {
    /// The reference at time `t` (s) since its start.
    fn sample(&self, t: f64) -> RefSample;
    /// Length of the reference (s); after it the reference holds its end.
    fn duration(&self) -> f64;
    /// The position's fifth derivative (the crackle, m/s⁵) at `t`: what
    /// the flat controller needs to lead the drives' lag (the rate of the
    /// cable forces follows the snap's rate). The default is the central
    /// difference of the snap over [`CRACKLE_STEP_S`]; a reference that has
    /// it exactly (a [`Path`]: polynomial pieces) gives it exactly, zero at
    /// rest.
    fn crackle(&self, t: f64) -> Vector3<f64> {
        let h = CRACKLE_STEP_S;
        (self.sample(t + h).snap - self.sample(t - h).snap) / (2.0 * h)
    }
}

/// The step of [`Reference::crackle`]'s default central difference, s.
pub const CRACKLE_STEP_S: f64 = 1e-4;

impl<R: Reference + ?Sized> Reference for &R {
    fn sample(&self, t: f64) -> RefSample {
        (**self).sample(t)
    }
    fn duration(&self) -> f64 {
        (**self).duration()
    }
    fn crackle(&self, t: f64) -> Vector3<f64> {
        (**self).crackle(t)
    }
}

impl<R: Reference + ?Sized> Reference for Box<R> {
    fn sample(&self, t: f64) -> RefSample {
        (**self).sample(t)
    }
    fn duration(&self) -> f64 {
        (**self).duration()
    }
    fn crackle(&self, t: f64) -> Vector3<f64> {
        (**self).crackle(t)
    }
}

/// Why a reference could not be built or planned. Every message names the
/// offending field as the API's JSON spells it where there is one (e.g.
/// `waypoints[2].duration`), so the server can pass it on in a 422 answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A number (or a component of a vector) is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// The offending input.
        field: String,
    },
    /// A duration is zero or negative.
    #[error("{field} must be a positive duration in seconds, got {value}")]
    Duration {
        /// The offending input.
        field: String,
        /// Its value.
        value: f64,
    },
    /// A path needs at least one waypoint after its start.
    #[error("waypoints is empty: a path needs at least one waypoint after the start")]
    EmptyWaypoints,
    /// A kinematic limit is zero, negative or NaN.
    #[error("limit {field} must be > 0 (or +inf for none), got {value}")]
    Limit {
        /// `v_max`, `a_max` or `j_max`.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// Another parameter outside its valid range.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The offending input.
        field: String,
        /// Its value.
        value: f64,
        /// What is required.
        expected: &'static str,
    },
    /// A path with all durations given fails the limits or the feasibility
    /// test, first at `time`.
    #[error("the path fails the limits or the feasibility check at t = {time:.3} s")]
    Infeasible {
        /// First failing sample (s since the path's start).
        time: f64,
    },
    /// An option this goal cannot have, and why.
    #[error("{field}: {reason}")]
    Unsupported {
        /// The offending input.
        field: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// No duration up to the search's maximum passes the feasibility test.
    #[error("no duration in [{min:.4}, {max:.4}] s passes the feasibility check along the path")]
    NoFeasibleDuration {
        /// The kinematic minimum the search started at (s).
        min: f64,
        /// The largest duration tried (s).
        max: f64,
    },
}

pub(crate) fn finite(field: impl FnOnce() -> String, x: f64) -> Result<f64, PlanError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(PlanError::NonFinite { field: field() })
    }
}

pub(crate) fn finite_vec(
    field: impl FnOnce() -> String,
    v: &Vector3<f64>,
) -> Result<Vector3<f64>, PlanError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(*v)
    } else {
        Err(PlanError::NonFinite { field: field() })
    }
}

pub(crate) fn positive_duration(field: impl Fn() -> String, x: f64) -> Result<f64, PlanError> {
    finite(&field, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(PlanError::Duration {
            field: field(),
            value: x,
        })
    }
}

/// A fixed point, held for `duration` (and, like every reference, after it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    pos: Vector3<f64>,
    duration: f64,
}

impl Hold {
    /// Holds `pos` (m) for `duration` (s, ≥ 0; zero is a hold without end of
    /// its own, since every reference holds its end afterwards).
    pub fn new(pos: Vector3<f64>, duration: f64) -> Result<Self, PlanError> {
        finite_vec(|| "target".into(), &pos)?;
        finite(|| "duration".into(), duration)?;
        if duration < 0.0 {
            return Err(PlanError::Duration {
                field: "duration".into(),
                value: duration,
            });
        }
        Ok(Self { pos, duration })
    }

    /// The held point.
    pub fn pos(&self) -> Vector3<f64> {
        self.pos
    }
}

impl Reference for Hold {
    fn sample(&self, _t: f64) -> RefSample {
        RefSample::rest(self.pos)
    }
    fn duration(&self) -> f64 {
        self.duration
    }
}

/// Why [`check_path`] refused a reference.
#[derive(Debug, Clone, PartialEq)]
pub enum CheckError<E> {
    /// The sampling step is not a positive finite number.
    Step(PlanError),
    /// The check failed first at `time` (s since the reference's start).
    Failed {
        /// First failing sample time (s).
        time: f64,
        /// What the check reported.
        reason: E,
    },
}

impl<E: std::fmt::Display> std::fmt::Display for CheckError<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CheckError::Step(e) => write!(f, "{e}"),
            CheckError::Failed { time, reason } => write!(f, "at t = {time:.3} s: {reason}"),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for CheckError<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            CheckError::Step(e) => Some(e),
            CheckError::Failed { reason, .. } => Some(reason),
        }
    }
}

/// Dense check of a reference: calls `check(t, &sample(t))` at
/// `t = 0, step, 2·step, …` and at `t = duration` (always both ends, also for
/// a zero-length reference), in increasing order, and stops at the first
/// failure.
///
/// Used to refuse paths that leave the wrench-feasible workspace or need a
/// cable force outside its limits. Times are computed as `k · step` (no
/// accumulated rounding). Between samples nothing is checked: pick `step` at
/// most the control period.
///
/// Errors: [`CheckError::Step`] when `step` is not positive and finite,
/// [`CheckError::Failed`] with the first failing time and the check's reason.
pub fn check_path<R: Reference + ?Sized, E>(
    path: &R,
    step: f64,
    mut check: impl FnMut(f64, &RefSample) -> Result<(), E>,
) -> Result<(), CheckError<E>> {
    positive_duration(|| "step".into(), step).map_err(CheckError::Step)?;
    let duration = path.duration().max(0.0);
    let n = (duration / step).floor();
    if !n.is_finite() || n > 1e12 {
        return Err(CheckError::Step(PlanError::OutOfRange {
            field: "step".into(),
            value: step,
            expected: "at most 1e12 samples per reference",
        }));
    }
    let n = n as u64;
    let mut run =
        |t: f64| check(t, &path.sample(t)).map_err(|reason| CheckError::Failed { time: t, reason });
    for k in 0..=n {
        run(k as f64 * step)?;
    }
    if (n as f64) * step < duration {
        run(duration)?;
    }
    Ok(())
}

/// The largest magnitudes of velocity, acceleration, jerk and snap of a
/// reference, found by sampling it every `step` seconds (and at its ends).
/// For the profiles' exact peaks use [`Profile::peaks`]; this is for paths
/// with via-point velocities, shaped references and sinusoids.
pub fn sampled_peaks<R: Reference + ?Sized>(path: &R, step: f64) -> Result<Peaks, PlanError> {
    let mut p = Peaks {
        vel: 0.0,
        acc: 0.0,
        jerk: 0.0,
        snap: 0.0,
    };
    check_path(path, step, |_, s| {
        p.vel = p.vel.max(s.vel.norm());
        p.acc = p.acc.max(s.acc.norm());
        p.jerk = p.jerk.max(s.jerk.norm());
        p.snap = p.snap.max(s.snap.norm());
        Ok::<(), ()>(())
    })
    .map_err(|e| match e {
        CheckError::Step(e) => e,
        CheckError::Failed { .. } => unreachable!("the check never fails"),
    })?;
    Ok(p)
}

/// Central-difference helpers and shared fixtures for the tests.
#[cfg(test)]
pub(crate) mod testutil {
    use super::*;

    /// Asserts each derivative of `r` at `t` agrees with the central
    /// difference of the one below it with step `h`, within `rel` of the
    /// derivative's scale `scale[k]` (a typical magnitude, e.g. D k!/T^k).
    pub fn assert_fd_consistent<R: Reference + ?Sized>(
        r: &R,
        t: f64,
        h: f64,
        scale: [f64; 4],
        rel: f64,
    ) {
        let a = r.sample(t - h).derivatives();
        let b = r.sample(t + h).derivatives();
        let m = r.sample(t).derivatives();
        for k in 0..4 {
            let fd = (b[k] - a[k]) / (2.0 * h);
            let err = (fd - m[k + 1]).norm();
            assert!(
                err <= rel * scale[k] + 1e-12,
                "derivative {} at t = {t}: analytic {:?}, finite difference {:?}, error {err:e} > {:e}",
                k + 1,
                m[k + 1],
                fd,
                rel * scale[k]
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x(v: f64) -> Vector3<f64> {
        Vector3::new(v, 0.0, 1.0)
    }

    #[test]
    fn hold_is_at_rest_everywhere() {
        let h = Hold::new(Vector3::new(0.1, -0.2, 0.7), 2.0).unwrap();
        for t in [-1.0, 0.0, 1.0, 2.0, 5.0] {
            assert_eq!(h.sample(t), RefSample::rest(Vector3::new(0.1, -0.2, 0.7)));
        }
        assert_eq!(h.duration(), 2.0);
        assert!(matches!(
            Hold::new(x(0.0), -1.0),
            Err(PlanError::Duration { .. })
        ));
        let e = Hold::new(Vector3::new(f64::NAN, 0.0, 0.0), 1.0).unwrap_err();
        assert_eq!(e.to_string(), "target is not finite");
    }

    #[test]
    fn check_path_reports_the_first_failing_sample() {
        // Cubic 0 → 0.4 m in 5 s; forbid x > 0.1. s(τ) = 1/4 at
        // τ = 1/2 − sin(π/18) = 0.326352 (roots of x³ − 3x/4 − 1/8 = 0 with
        // τ = 1/2 + x are x = cos(π/9), cos(5π/9), cos(7π/9)), i.e. t = 1.63176 s,
        // so with a 10 ms step the first failing sample is t = 1.64 s.
        let p = Path::rest_to_rest(x(0.0), x(0.4), 5.0, Profile::Cubic).unwrap();
        let tau = 0.5 - (std::f64::consts::PI / 18.0).sin();
        assert!((p.sample(5.0 * tau).pos.x - 0.1).abs() < 1e-12);
        let r = check_path(&p, 0.01, |_, s| {
            if s.pos.x > 0.1 {
                Err("x > 0.1")
            } else {
                Ok(())
            }
        });
        match r {
            Err(CheckError::Failed { time, reason }) => {
                assert!((time - 1.64).abs() < 1e-12, "time {time}");
                assert_eq!(reason, "x > 0.1");
            }
            other => panic!("expected a failure, got {other:?}"),
        }
        // The samples are 0, 0.01, …, 5.0: 501 of them, ends included.
        let mut times = Vec::new();
        check_path(&p, 0.01, |t, _| {
            times.push(t);
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(times.len(), 501);
        assert_eq!(times[0], 0.0);
        assert!((times[500] - 5.0).abs() < 1e-12);
        // A step that does not divide the duration still checks the end.
        let mut last = 0.0;
        check_path(&p, 0.3, |t, _| {
            last = t;
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(last, 5.0);
        assert!(matches!(
            check_path(&p, 0.0, |_, _| Ok::<(), ()>(())),
            Err(CheckError::Step(PlanError::Duration { .. }))
        ));
        assert!(matches!(
            check_path(&p, f64::NAN, |_, _| Ok::<(), ()>(())),
            Err(CheckError::Step(PlanError::NonFinite { .. }))
        ));
    }

    #[test]
    fn sampled_peaks_of_a_cubic_move() {
        // 1 ms sampling of a 5 s move hits τ = 1/2 and both ends exactly.
        let p = Path::rest_to_rest(x(0.0), x(0.4), 5.0, Profile::Cubic).unwrap();
        let pk = sampled_peaks(&p, 1e-3).unwrap();
        assert!((pk.vel - 1.5 * 0.4 / 5.0).abs() < 1e-12);
        assert!((pk.acc - 6.0 * 0.4 / 25.0).abs() < 1e-12);
        assert!((pk.jerk - 12.0 * 0.4 / 125.0).abs() < 1e-12);
        assert_eq!(pk.snap, 0.0);
    }

    #[test]
    fn boxed_and_borrowed_references_forward() {
        let p = Path::rest_to_rest(x(0.0), x(0.4), 5.0, Profile::Quintic).unwrap();
        let b: Box<dyn Reference> = Box::new(p.clone());
        assert_eq!(b.sample(1.3), p.sample(1.3));
        assert_eq!(b.duration(), 5.0);
        fn at<R: Reference>(r: R, t: f64) -> RefSample {
            r.sample(t)
        }
        assert_eq!(at(&p, 2.0), p.sample(2.0));
    }
}
