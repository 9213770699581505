//! Minimum-time legs within the cable forces ([`Timing::MinTime`], a
//! goal's `"profile": "min_time"`): a rest-to-rest leg from `p0` to `p1`
//! as short as the cable forces, the workspace, the trackers' view and the
//! drives allow. Beyond the paper.
//!
//! The reflector is the flat output (sec. 2 and [`super::planner::connection_point_acc`]):
//! along a reference `y(t)` followed exactly, the rod points along
//! `ÿ + g e_z`, the connection point is `c = y + l n`, and the three cable
//! forces are those that give `m1` the acceleration `c̈` (which needs the
//! reference's jerk and snap) and the reflector (with what it carries) `ÿ`
//! ([`SampleCheck::check`]). A reference whose snap is continuous (C⁴)
//! therefore gives continuous cable forces, and one that ends at rest with
//! its acceleration, jerk and snap zero leaves the pendulum hanging still:
//! at rest on arrival by construction, not by the controller's damping.
//!
//! The leg is the straight segment with the jerk-limited S-curve of the
//! nonic profile ([`crate::trajectory::Cruise`] with a `rise`): the
//! acceleration rises along the quintic smoothstep for `ρ T`, holds,
//! falls, and the same mirrored to brake (a cruise between only where a
//! `v_max` is given), so the reference is C⁴; the sweeps
//! ([`Shape::Sweep`]) and the split S-curves ([`Shape::Split`]: the
//! acceleration's and the braking's bumps of different lengths and
//! heights, where gravity lets the forces give more one way) besides. For
//! each shape the
//! duration is bisected to the shortest that passes, at every sample, the
//! planner's [`SampleCheck`] (cable forces within
//! `[force_min + margin, force_max − margin]` carrying the stage's mass,
//! the connection point clear of the pulleys, the trackers' view) and the
//! drives' lag: the commanded forces change by at most `margin / τ` a
//! second (`τ` = `sensors.force_lag_s`), so the lagging drive stays within
//! the margin of what is commanded; the user's [`Limits::given`] bind too.
//! A shape whose best cannot beat the best so far is dropped after one
//! check. Then the bound rider ([`Shape::Ride`], `planning/ride.rs`):
//! the least time's own structure, the snap at the end of what the bounds
//! (less an inset, [`RIDE_INSETS`]) allow in four arcs, solved by Newton's
//! method on its switches and duration; it is taken where it passes and is
//! shorter. The search samples every [`COARSE_STEP_S`]; the answer is
//! then checked at every control period and lengthened until it passes.
//!
//! Plain computation: no clock, no I/O. A leg takes a few milliseconds
//! (`bench/benches/min_time.rs`, docs/results.md).

use nalgebra::Vector3;

use super::planner::SampleCheck;
use crate::config::{Config, Limits, RideSettings};
use crate::trajectory::{
    check_path, Cruise, Path, Piece, PlanError, Profile, RefSample, Reference, TimedLeg,
    ViaVelocity,
};

#[cfg(doc)]
use crate::config::Timing;

/// The sampling step of the duration search, s; the answer is checked
/// again at every control period.
pub const COARSE_STEP_S: f64 = 0.004;

/// The rise fractions of the S-curves tried, as a share of the ramp's half
/// (`1`: the acceleration never holds, a smooth bump).
const RISES: [f64; 7] = [1.0, 0.8, 0.6, 0.45, 0.3, 0.2, 0.12];

/// The rises of the sweeps tried, a share of the leg's half.
const SWEEPS: [f64; 6] = [0.3, 0.45, 0.6, 0.72, 0.84, 0.94];

/// The accelerating phase's shares of the split S-curves tried
/// ([`Shape::Split`]).
const SPLITS: [f64; 6] = [0.3, 0.38, 0.44, 0.56, 0.62, 0.7];

/// The rises of the split S-curves tried, shares of each phase.
const SPLIT_RISES: [f64; 3] = [0.5, 0.3, 0.15];

/// The bends of the sweeps tried ([`Shape::Sweep`]).
const BENDS: [f64; 4] = [0.0, 3.0, 8.0, 20.0];

/// Bisection tolerance on a leg's duration, s.
const TOL_S: f64 = 5e-4;

/// The shape of a min-time leg, in fractions of its duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// The nonic's jerk-limited S-curve ([`Cruise`] with a `rise`).
    SCurve(Cruise),
    /// The sweep: the acceleration rises along a quintic (its value, slope
    /// and curvature matched) for `rise` of the leg's half, then falls
    /// through zero at the middle to its negative along `α u + β u³`
    /// (`β` the `bend`; `0`: linear, a constant jerk), and the same
    /// mirrored to rest: the shape of the least time along a segment (a
    /// slow rise, a sharp turn, a sweep at nearly constant jerk). C⁴, at
    /// rest at both ends.
    Sweep {
        /// The rise, a share of the leg's half, in `(0, 1)`.
        rise: f64,
        /// The middle's cubic share `β`.
        bend: f64,
    },
    /// The split S-curve: the acceleration's bump over `split` of the leg,
    /// the braking's over the rest, `split / (1 − split)` times as high
    /// (the velocity back to zero), each rising and falling along the
    /// quintic smoothstep over `rise` of its phase: where gravity makes the
    /// forces allow more acceleration one way than the other (a leg down
    /// or up), the symmetric S-curve is held to the lesser. C⁴, at rest at
    /// both ends.
    Split {
        /// The accelerating phase's share of the leg, in `(0, 1)`.
        split: f64,
        /// Each rise's share of its phase, in `(0, ½]`.
        rise: f64,
    },
    /// The bound-riding leg of the leg's own forces (`planning/ride.rs`):
    /// the snap at one end of what the bounds allow in four arcs, as the
    /// least time takes it; its pieces are the leg's own
    /// ([`MinTimeLeg::pieces`]; [`Shape::pieces`] has none).
    Ride {
        /// The three switches between the arcs, shares of the leg.
        switches: [f64; 3],
    },
}

impl Shape {
    /// The leg's pieces along its segment ([`Path::with_pieces`]).
    pub fn pieces(&self) -> Vec<Piece> {
        match *self {
            Shape::SCurve(c) => {
                let unit = Path::with_cruise(
                    Vector3::zeros(),
                    &[TimedLeg {
                        target: Vector3::x(),
                        duration: 1.0,
                    }],
                    Profile::Nonic,
                    ViaVelocity::Rest,
                    &[Some(c)],
                );
                unit.map(|p| p.leg_pieces(0)).unwrap_or_default()
            }
            Shape::Sweep { rise, bend } => sweep(rise, bend),
            Shape::Split { split, rise } => split_curve(split, rise),
            Shape::Ride { .. } => Vec::new(),
        }
    }

    /// The shortest phase of the shape, a fraction of the leg: how fast its
    /// acceleration changes.
    fn shortest(&self) -> f64 {
        match *self {
            Shape::SCurve(c) => c.rise.unwrap_or(c.ramp),
            Shape::Sweep { rise, .. } => rise / 2.0,
            Shape::Split { split, rise } => rise * split.min(1.0 - split),
            Shape::Ride { switches } => switches[0],
        }
    }

    /// `r`: the S-curve's rise or the sweep's, for the report.
    pub fn rise(&self) -> f64 {
        match *self {
            Shape::SCurve(c) => c.rise.unwrap_or(0.0),
            Shape::Sweep { rise, .. } => rise,
            Shape::Split { split, .. } => split,
            Shape::Ride { switches } => switches[0],
        }
    }
}

/// The split S-curve's pieces (T = 1, D = 1; see [`Shape::Split`]).
fn split_curve(split: f64, rise: f64) -> Vec<Piece> {
    // The acceleration of each piece in its own u ∈ [0, 1]: a polynomial.
    let up = [0.0, 0.0, 0.0, 10.0, -15.0, 6.0];
    let down = [1.0, 0.0, 0.0, -10.0, 15.0, -6.0];
    let hold = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let brake = split / (1.0 - split);
    let mut spans: Vec<(f64, f64, [f64; 6])> = Vec::with_capacity(6);
    for (phase, level) in [(split, 1.0), (1.0 - split, -brake)] {
        spans.push((rise * phase, level, up));
        if rise < 0.5 {
            spans.push(((1.0 - 2.0 * rise) * phase, level, hold));
        }
        spans.push((rise * phase, level, down));
    }
    let (mut pos, mut vel) = (0.0, 0.0);
    let mut out: Vec<Piece> = spans
        .iter()
        .map(|&(f, level, q)| {
            let mut c = [0.0; 10];
            c[0] = pos;
            c[1] = vel * f;
            for (k, qk) in q.iter().enumerate() {
                c[k + 2] = level * qk * f * f / ((k + 1) * (k + 2)) as f64;
            }
            pos = c.iter().sum();
            vel = c.iter().enumerate().map(|(k, x)| k as f64 * x).sum::<f64>() / f;
            Piece { fraction: f, s: c }
        })
        .collect();
    for p in &mut out {
        for c in &mut p.s {
            *c /= pos;
        }
    }
    out
}

/// The sweep's three pieces (T = 1, D = 1; see [`Shape::Sweep`]).
fn sweep(rise: f64, bend: f64) -> Vec<Piece> {
    let t1 = 0.5 * rise;
    let mid = 1.0 - 2.0 * t1;
    // The middle's acceleration (A = 1) in u = σ − ½ over its span:
    // α u + β u³, odd, 1 at its start: α = −2 − β/4.
    let beta = bend;
    let alpha = -2.0 - beta / 4.0;
    // The rise's acceleration q(τ): zero value, slope and curvature at 0;
    // at 1 the middle's value, slope and curvature (a quintic).
    let (m, kappa) = if mid > 0.0 {
        (
            t1 / mid * (alpha + 0.75 * beta),
            -3.0 * beta * t1 * t1 / (mid * mid),
        )
    } else {
        (0.0, 0.0)
    };
    let sys = nalgebra::Matrix3::new(1.0, 1.0, 1.0, 3.0, 4.0, 5.0, 6.0, 12.0, 20.0);
    let c = sys
        .lu()
        .solve(&Vector3::new(1.0, m, kappa))
        .unwrap_or_else(|| Vector3::new(10.0, -15.0, 6.0));
    let q = [0.0, 0.0, 0.0, c.x, c.y, c.z];
    let mut s1 = [0.0; 10];
    for (k, qk) in q.iter().enumerate() {
        s1[k + 2] = qk * t1 * t1 / ((k + 1) * (k + 2)) as f64;
    }
    let end1: f64 = s1.iter().sum();
    let slope1: f64 = s1.iter().enumerate().map(|(k, c)| k as f64 * c).sum();
    // The middle in its own σ: from the rise's end at its speed, the
    // acceleration α(σ − ½) + β(σ − ½)³ expanded in σ.
    let v1 = slope1 / t1 * mid;
    let e = [
        -alpha / 2.0 - beta / 8.0,
        alpha + 0.75 * beta,
        -1.5 * beta,
        beta,
    ];
    let mut s2 = [0.0; 10];
    s2[0] = end1;
    s2[1] = v1;
    for (k, ek) in e.iter().enumerate() {
        s2[k + 2] = ek * mid * mid / ((k + 1) * (k + 2)) as f64;
    }
    // Scale A so the middle passes half the leg at half the time.
    let half: f64 = s2
        .iter()
        .enumerate()
        .map(|(k, c)| c * 0.5f64.powi(k as i32))
        .sum();
    let a = 0.5 / half;
    for c in s1.iter_mut().chain(s2.iter_mut()) {
        *c *= a;
    }
    // The braking mirrors the rise: s3(τ) = 1 − s1(1 − τ).
    let mut s3 = [0.0; 10];
    for (k, &c) in s1.iter().enumerate() {
        let mut binom = 1.0;
        for (j, s3j) in s3.iter_mut().enumerate().take(k + 1) {
            *s3j -= c * binom * if j % 2 == 0 { 1.0 } else { -1.0 };
            binom = binom * (k - j) as f64 / (j + 1) as f64;
        }
    }
    s3[0] += 1.0;
    let mut out = vec![Piece {
        fraction: t1,
        s: s1,
    }];
    if mid > 0.0 {
        out.push(Piece {
            fraction: mid,
            s: s2,
        });
    }
    out.push(Piece {
        fraction: t1,
        s: s3,
    });
    out
}

/// A min-time leg: how long, and its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct MinTimeLeg {
    /// The leg's duration, s.
    pub duration: f64,
    /// Its shape.
    pub shape: Shape,
    /// The shape's pieces.
    pub pieces: Vec<Piece>,
}

impl MinTimeLeg {
    /// The leg as a path from `p0` to `p1` (at rest at both ends).
    pub fn path(&self, p0: Vector3<f64>, p1: Vector3<f64>) -> Result<Path, PlanError> {
        leg_path(p0, p1, self.duration, &self.pieces)
    }
}

fn leg_path(
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    t: f64,
    pieces: &[Piece],
) -> Result<Path, PlanError> {
    Path::with_pieces(
        p0,
        &[TimedLeg {
            target: p1,
            duration: t,
        }],
        &[Some(pieces.to_vec())],
    )
}

/// What a min-time leg must keep to at every sample: the planner's
/// workspace and force check, the drives' lag, the given limits.
pub struct LegCheck<'a> {
    check: &'a SampleCheck<'a>,
    limits: Limits,
    /// The drives' force lag, s.
    lag: f64,
    /// The forces' bounds less the margin, N.
    bounds: (f64, f64),
}

/// A leg's acceleration rises over at least this many drive lags, so the
/// forces' content stays well within the drives' bandwidth.
pub const RISE_LAGS: f64 = 10.0;

impl<'a> LegCheck<'a> {
    /// The check for the robot of `cfg` with the workspace and force check
    /// `check` (carrying the stage's mass).
    pub fn new(cfg: &Config, check: &'a SampleCheck<'a>) -> Self {
        let m = cfg.force_margin();
        Self {
            check,
            limits: cfg.limits.given(),
            lag: cfg.sensors.force_lag_s.max(0.0),
            bounds: (cfg.force_min + m, cfg.force_max - m),
        }
    }

    /// The shortest rise of a leg's acceleration the drives allow, s.
    pub fn min_rise_s(&self) -> f64 {
        RISE_LAGS * self.lag
    }

    /// The drives' force lag `τ`, s.
    pub(super) fn lag(&self) -> f64 {
        self.lag
    }

    /// The forces' bounds less the margin, N.
    pub(super) fn bounds(&self) -> (f64, f64) {
        self.bounds
    }

    /// The planner's workspace and force check.
    pub(super) fn sample_check(&self) -> &SampleCheck<'a> {
        self.check
    }

    /// Whether `path` passes at every sample `step` apart (and its end).
    pub fn passes(&self, path: &Path, step: f64) -> bool {
        let mut prev: Option<(f64, Vector3<f64>)> = None;
        check_path(path, step, |t, s: &RefSample| {
            if self.limits.admits(s).is_err() {
                return Err(());
            }
            let f = self.check.check(s).map_err(|_| ())?;
            // A drive of lag τ gives the force F on time when commanded
            // F + τ Ḟ: that command too stays within the bounds.
            if let Some((t0, f0)) = prev {
                let lead = f + (f - f0) * (self.lag / (t - t0));
                let (lo, hi) = self.bounds;
                if lead.iter().any(|&x| !(lo - 1e-9..=hi + 1e-9).contains(&x)) {
                    return Err(());
                }
            }
            prev = Some((t, f));
            Ok(())
        })
        .is_ok()
    }
}

/// The insets of the bounds (less the margin) the bound-riding leg is
/// tried with, shares of the force range, the lower bound's and the
/// upper's: the config's first ([`RideSettings`], `[limits.ride]`), then
/// these where wider, the first whose leg passes. The rider keeps a cable
/// at its bound most of the leg, where the smooth shapes touch it at a few
/// instants: the feedback needs room beyond the margin there, most at the
/// upper bound, where a cable ridden is pushed onto it by the feedback
/// (docs/results.md: the saturated ticks of `flat`'s jobs with faster
/// switches and smaller insets). The least time rides the lower bound
/// (`force_min` plus the margin) most of the leg: its inset is what the
/// leg's duration pays for.
pub const RIDE_INSETS: [(f64, f64); 2] = [(0.04, 0.04), (0.08, 0.08)];

/// The insets [`ride`] tries in turn: `first`, then each of
/// [`RIDE_INSETS`] (no narrower than `first`).
fn ride_insets(first: &RideSettings) -> [(f64, f64); 3] {
    let (l, u) = (first.inset_lower, first.inset_upper);
    let wider = |(a, b): (f64, f64)| (a.max(l), b.max(u));
    [(l, u), wider(RIDE_INSETS[0]), wider(RIDE_INSETS[1])]
}

/// Why [`ride`] gives no leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum NoRide {
    /// Newton's method failed at every inset: why, at the last.
    Failed(super::ride::Why),
    /// Its leg is no shorter than the caller's.
    Slower,
    /// Its leg, lengthened up to the caller's, does not pass the check.
    Fails,
}

/// The bound-riding leg ([`Shape::Ride`]) from `p0` to `p1` where it is
/// shorter than `than` s: the first of [`ride_insets`] whose leg,
/// lengthened by 0.5 % steps (while shorter than `than`), passes every
/// `step` s and then every `fine` s.
pub(super) fn ride(
    check: &LegCheck<'_>,
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    (step, fine): (f64, f64),
    than: f64,
) -> Result<MinTimeLeg, NoRide> {
    let (lo, hi) = check.bounds;
    let settings = check.limits.ride;
    let lags = (settings.switch_lags, settings.end_lags);
    // From the starts of [`super::ride::Ride::solve`] until a leg is
    // solved, then from the last leg solved first.
    let mut warm: Option<([f64; 3], f64)> = None;
    let mut why = NoRide::Failed(super::ride::Why::Start);
    for (low, high) in ride_insets(&settings) {
        let inset = (low * (hi - lo), high * (hi - lo));
        let rider = super::ride::Ride::with_blend(check, p0, p1, inset, lags);
        // The leg solved, lengthened by 0.5 % steps while shorter than
        // `than`, until it passes.
        let mut seen = None;
        let passing = |r: &super::ride::Rode| {
            seen = Some((r.switches, r.duration));
            let mut t = r.duration.max(check.min_rise_s());
            while t < than {
                let path = leg_path(p0, p1, t, &r.pieces).ok()?;
                if check.passes(&path, step.min(t / 50.0)) && check.passes(&path, fine) {
                    return Some(t);
                }
                t *= 1.005;
            }
            None
        };
        match rider.solve(0.85 * than, than, warm, settings.continued, passing) {
            Ok((r, t)) => {
                return Ok(MinTimeLeg {
                    duration: t,
                    shape: Shape::Ride {
                        switches: r.switches,
                    },
                    pieces: r.pieces,
                })
            }
            Err(super::ride::Unsolved::Failed(w)) => {
                if matches!(why, NoRide::Failed(_)) {
                    why = NoRide::Failed(w);
                }
            }
            // A wider inset only makes the leg longer.
            Err(super::ride::Unsolved::Slower) => return Err(NoRide::Slower),
            Err(super::ride::Unsolved::Rejected) => why = NoRide::Fails,
        }
        warm = seen.or(warm);
    }
    Err(why)
}

/// The shortest leg from rest at `p0` to rest at `p1` that `check` passes
/// at every control period of `cfg` (module doc). A zero-length leg lasts
/// one control period.
///
/// Errors: non-finite points, or [`PlanError::NoFeasibleDuration`] when no
/// duration up to `max_duration` s passes.
pub fn min_time_leg(
    cfg: &Config,
    check: &LegCheck<'_>,
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    max_duration: f64,
) -> Result<MinTimeLeg, PlanError> {
    let dt = cfg.dt();
    let d = (p1 - p0).norm();
    let coarse = COARSE_STEP_S.max(dt);
    let mut leg = smooth_leg(cfg, check, p0, p1, max_duration)?;
    if d == 0.0 {
        leg.duration = dt;
    } else if ![check.limits.v_max, check.limits.a_max, check.limits.j_max]
        .iter()
        .any(|x| x.is_finite())
    {
        // The bound rider keeps to the forces alone: not where a limit is given.
        if let Ok(r) = ride(
            check,
            p0,
            p1,
            (coarse, dt.min(leg.duration / 100.0)),
            leg.duration,
        ) {
            leg = r;
        }
    }
    // Every control period: lengthen until it passes.
    let fine = dt.min(leg.duration / 100.0);
    for _ in 0..200 {
        if check.passes(&leg.path(p0, p1)?, fine) {
            return Ok(leg);
        }
        leg.duration *= 1.002;
    }
    Err(PlanError::NoFeasibleDuration {
        min: dt,
        max: max_duration,
    })
}

/// The shortest S-curve or sweep from rest at `p0` to rest at `p1` at
/// the coarse step ([`min_time_leg`] before the bound rider).
fn smooth_leg(
    cfg: &Config,
    check: &LegCheck<'_>,
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    max_duration: f64,
) -> Result<MinTimeLeg, PlanError> {
    let dt = cfg.dt();
    let d = (p1 - p0).norm();
    if !d.is_finite() {
        return Err(PlanError::NonFinite {
            field: "target".into(),
        });
    }
    let fail = || PlanError::NoFeasibleDuration {
        min: dt,
        max: max_duration,
    };
    let ramps: &[f64] = if check.limits.v_max.is_finite() {
        &[0.5, 0.35, 0.2, 0.1]
    } else {
        &[0.5]
    };
    let mut shapes: Vec<Shape> = SWEEPS
        .iter()
        .flat_map(|&rise| BENDS.iter().map(move |&bend| Shape::Sweep { rise, bend }))
        .collect();
    for &split in &SPLITS {
        for &rise in &SPLIT_RISES {
            shapes.push(Shape::Split { split, rise });
        }
    }
    for &ramp in ramps {
        for &q in &RISES {
            shapes.push(Shape::SCurve(Cruise {
                ramp,
                rise: Some(q * ramp / 2.0),
            }));
        }
    }
    // No cable pulls harder than force_max: the whole mass cannot be given
    // more than 3 force_max / m (nor the leg be shorter than that allows).
    let a_cap = 3.0 * cfg.force_max / cfg.total_mass() + cfg.g;
    let coarse = COARSE_STEP_S.max(dt);
    let mut best: Option<MinTimeLeg> = None;
    for shape in shapes {
        let pieces = shape.pieces();
        if pieces.is_empty() {
            continue;
        }
        let short = shape.shortest();
        let ok = |t: f64| {
            short * t >= check.min_rise_s()
                && leg_path(p0, p1, t, &pieces)
                    .is_ok_and(|p| check.passes(&p, coarse.min(t / 50.0)))
        };
        // Peak acceleration of the unit leg: the leg lasts at least
        // √(D peak / a_cap).
        let unit = leg_path(Vector3::zeros(), Vector3::x(), 1.0, &pieces)?;
        let peak = (0..=200)
            .map(|k| unit.sample(k as f64 / 200.0).acc.norm())
            .fold(0.0, f64::max);
        let lo = (d * peak / a_cap)
            .sqrt()
            .max(dt)
            .max(check.min_rise_s() / short);
        let hi = match &best {
            // Cannot beat the best so far: next.
            Some(b) if !ok(b.duration) => continue,
            Some(b) => b.duration,
            None => {
                let mut hi = lo * 1.5;
                while !ok(hi) {
                    hi *= 1.5;
                    if hi > max_duration {
                        return Err(fail());
                    }
                }
                hi
            }
        };
        let (mut a, mut b) = (lo, hi);
        if ok(a) {
            b = a;
        }
        while b - a > TOL_S {
            let m = 0.5 * (a + b);
            if ok(m) {
                b = m;
            } else {
                a = m;
            }
        }
        if best.as_ref().is_none_or(|x| b < x.duration) {
            best = Some(MinTimeLeg {
                duration: b,
                shape,
                pieces,
            });
        }
    }
    best.ok_or_else(fail)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Reference;

    fn forces_along(cfg: &Config, check: &SampleCheck, path: &Path) -> Vec<Vector3<f64>> {
        let n = (path.duration() / cfg.dt()).ceil() as usize;
        (0..=n)
            .map(|k| check.check(&path.sample(k as f64 * cfg.dt())).unwrap())
            .collect()
    }

    /// The leg keeps every force within the limits less the margin at every
    /// control period, with the force rate the drives' lag allows, and 2 %
    /// shorter it no longer does: a cable force (or its rate) is at its
    /// bound, so the leg is as short as its shape allows.
    #[test]
    fn a_leg_is_as_short_as_the_forces_allow() {
        let cfg = Config::default();
        let check = SampleCheck::new(&cfg);
        let legs = LegCheck::new(&cfg, &check);
        let p0 = cfg.start_reflector();
        let p1 = Vector3::new(0.35, 0.0, 0.55);
        let leg = min_time_leg(&cfg, &legs, p0, p1, 60.0).unwrap();
        let path = leg.path(p0, p1).unwrap();
        let f = forces_along(&cfg, &check, &path);
        let m = cfg.force_margin();
        for fk in &f {
            for &x in fk.iter() {
                assert!(x >= cfg.force_min + m - 1e-9 && x <= cfg.force_max - m + 1e-9);
            }
        }
        // What a drive of lag τ must be commanded (F + τ Ḟ) stays inside too.
        let tau = cfg.sensors.force_lag_s;
        for w in f.windows(2) {
            for x in (w[1] + (w[1] - w[0]) * (tau / cfg.dt())).iter() {
                assert!(*x >= cfg.force_min + m - 1e-6 && *x <= cfg.force_max - m + 1e-6);
            }
        }
        let shorter = leg.path(p0, p1).unwrap().time_scaled(0.98).unwrap();
        assert!(!legs.passes(&shorter, cfg.dt()), "{leg:?}");
        // Far faster than the default limits' 2.0 s.
        assert!(leg.duration < 1.2, "{leg:?}");
        // At rest at both ends: acceleration, jerk and snap zero.
        for t in [0.0, path.duration()] {
            let s = path.sample(t);
            for v in [s.vel, s.acc, s.jerk, s.snap] {
                assert!(v.norm() < 1e-9, "{t}: {s:?}");
            }
        }
    }

    /// Across the cell the slack side binds: a higher `force_min` makes the
    /// leg slower; a leg the cables cannot make at any pace is refused.
    #[test]
    fn a_higher_force_min_takes_longer_and_an_impossible_leg_is_refused() {
        let cfg = Config::default();
        let p0 = cfg.start_reflector();
        let p1 = p0 + Vector3::new(0.3, 0.0, 0.0);
        let check = SampleCheck::new(&cfg);
        let strong = min_time_leg(&cfg, &LegCheck::new(&cfg, &check), p0, p1, 60.0).unwrap();
        let weak = Config {
            force_min: 1.5,
            ..cfg.clone()
        };
        let wcheck = SampleCheck::new(&weak);
        let slow = min_time_leg(&weak, &LegCheck::new(&weak, &wcheck), p0, p1, 60.0).unwrap();
        assert!(slow.duration > strong.duration, "{slow:?} {strong:?}");
        // Out of reach: at (5, 0, 0.7) no forces hold the robot.
        let far = Vector3::new(5.0, 0.0, 0.7);
        assert!(matches!(
            min_time_leg(&cfg, &LegCheck::new(&cfg, &check), p0, far, 10.0),
            Err(PlanError::NoFeasibleDuration { .. })
        ));
    }

    /// A `v_max` set away from its built-in value binds the leg; at its
    /// built-in value it does not.
    #[test]
    fn a_given_limit_binds() {
        let cfg = Config::default();
        let p0 = cfg.start_reflector();
        let p1 = p0 + Vector3::new(0.4, 0.0, 0.0);
        let check = SampleCheck::new(&cfg);
        let free = min_time_leg(&cfg, &LegCheck::new(&cfg, &check), p0, p1, 60.0).unwrap();
        let capped = Config {
            limits: Limits {
                v_max: 0.3,
                ..cfg.limits
            },
            ..cfg.clone()
        };
        let ccheck = SampleCheck::new(&capped);
        let slow = min_time_leg(&capped, &LegCheck::new(&capped, &ccheck), p0, p1, 60.0).unwrap();
        assert!(slow.duration > free.duration + 0.3, "{slow:?} {free:?}");
        let path = slow.path(p0, p1).unwrap();
        let peak = (0..=1000)
            .map(|k| path.sample(path.duration() * k as f64 / 1000.0).vel.norm())
            .fold(0.0, f64::max);
        assert!(peak <= 0.3 * (1.0 + 1e-6), "{peak}");
    }
}

#[cfg(test)]
mod ride_tests {
    use super::*;
    use crate::trajectory::Reference;

    /// The bound rider of the built-in cell's first pick, as solved: C⁴
    /// and at rest at both ends, a cable's force within 2 % of the force
    /// range of a bound (less the inset) for most of the leg; and as
    /// `ride` takes it (lengthened until it passes), it passes the leg's
    /// check at every control period.
    #[test]
    fn the_bound_rider_rides_a_bound() {
        let cfg = Config::default();
        let check = SampleCheck::new(&cfg);
        let legs = LegCheck::new(&cfg, &check);
        let p0 = cfg.start_reflector();
        let p1 = Vector3::new(0.35, 0.0, 0.55);
        let smooth = min_time_leg(&cfg, &legs, p0, p1, 60.0).unwrap().duration;
        let taken = ride(&legs, p0, p1, (COARSE_STEP_S, cfg.dt()), 1.2 * smooth).unwrap();
        assert!(legs.passes(&taken.path(p0, p1).unwrap(), cfg.dt()));
        let (lo, hi) = legs.bounds();
        let first = ride_insets(&cfg.limits.ride)[0];
        let inset = (first.0 * (hi - lo), first.1 * (hi - lo));
        let lags = (cfg.limits.ride.switch_lags, cfg.limits.ride.end_lags);
        let r = super::super::ride::Ride::with_blend(&legs, p0, p1, inset, lags)
            .solve(0.85 * smooth, f64::INFINITY, None, false, |_| Some(()))
            .ok()
            .unwrap()
            .0;
        let leg = MinTimeLeg {
            duration: r.duration,
            shape: Shape::Ride {
                switches: r.switches,
            },
            pieces: r.pieces,
        };
        let path = leg.path(p0, p1).unwrap();
        for t in [0.0, path.duration()] {
            let s = path.sample(t);
            for v in [s.vel, s.acc, s.jerk, s.snap] {
                assert!(v.norm() < 1e-6, "{t}: {s:?}");
            }
        }
        let (lo, hi) = (lo + inset.0, hi - inset.1);
        let n = (path.duration() / cfg.dt()) as usize;
        let near = (0..=n)
            .filter(|&k| {
                let f = check.forces(&path.sample(k as f64 * cfg.dt())).unwrap()[0];
                f.iter().any(|&x| {
                    (x - lo).abs() < 0.02 * (hi - lo) || (hi - x).abs() < 0.02 * (hi - lo)
                })
            })
            .count();
        assert!(near * 2 > n, "{near} of {n} periods near a bound");
        // Continuous to the snap at every join of its pieces: 2 ns apart,
        // each derivative moves by the next one's 2 ns at most.
        let mut t = 0.0;
        for piece in &leg.pieces[..leg.pieces.len() - 1] {
            t += piece.fraction * leg.duration;
            let (a, b) = (path.sample(t - 1e-9), path.sample(t + 1e-9));
            let (da, db) = (a.derivatives(), b.derivatives());
            for k in 0..4 {
                let next = da[k + 1].norm().max(db[k + 1].norm());
                let tol = 1e-6 * (1.0 + db[k].norm()) + 4e-9 * next;
                assert!(
                    (da[k] - db[k]).norm() < tol,
                    "{t}, derivative {k}: {a:?} {b:?}"
                );
            }
            // The snap: a jump would be of its own size (10³ here).
            assert!((da[4] - db[4]).norm() < 1.0, "{t}: {a:?} {b:?}");
        }
    }
}

#[cfg(test)]
mod fast_ride_tests {
    use super::*;

    /// `[limits.ride]` at [`RideSettings::FAST`] gives the built-in cell's
    /// first pick as a bound-riding leg over 8 % shorter than the built-in
    /// settings' (an S-curve or sweep there), and it passes the leg's check
    /// at every control period.
    #[test]
    fn the_fast_settings_ride_a_shorter_leg_that_passes() {
        let cfg = Config::default();
        let fast = Config {
            limits: Limits {
                ride: RideSettings::FAST,
                ..cfg.limits
            },
            ..cfg.clone()
        };
        let p0 = cfg.start_reflector();
        let p1 = Vector3::new(0.35, 0.0, 0.55);
        let check = SampleCheck::new(&cfg);
        let slow = min_time_leg(&cfg, &LegCheck::new(&cfg, &check), p0, p1, 60.0).unwrap();
        let fcheck = SampleCheck::new(&fast);
        let legs = LegCheck::new(&fast, &fcheck);
        let quick = min_time_leg(&fast, &legs, p0, p1, 60.0).unwrap();
        assert!(
            matches!(quick.shape, Shape::Ride { .. }),
            "{:?}",
            quick.shape
        );
        assert!(
            quick.duration < 0.92 * slow.duration,
            "{} {}",
            quick.duration,
            slow.duration
        );
        assert!(legs.passes(&quick.path(p0, p1).unwrap(), cfg.dt()));
    }
}

#[cfg(test)]
mod sweep_tests {
    use super::*;
    use crate::trajectory::Reference;

    /// The sweep and the split S-curve are C⁴ through their pieces, at
    /// rest at both ends, and cover the leg: every derivative up to the
    /// snap continuous at each join.
    #[test]
    fn the_sweep_is_smooth_and_covers_the_leg() {
        let sweeps = SWEEPS
            .iter()
            .flat_map(|&r| BENDS.map(|b| (r, b, sweep(r, b))));
        let splits = SPLITS
            .iter()
            .flat_map(|&a| SPLIT_RISES.map(|r| (a, r, split_curve(a, r))));
        for (rise, bend, pieces) in sweeps.chain(splits) {
            let total: f64 = pieces.iter().map(|p| p.fraction).sum();
            assert!((total - 1.0).abs() < 1e-12);
            let p = leg_path(Vector3::zeros(), Vector3::x(), 1.0, &pieces).unwrap();
            let end = p.sample(1.0);
            assert!((end.pos.x - 1.0).abs() < 1e-9, "{rise}: {end:?}");
            for v in [end.vel, end.acc, end.jerk, end.snap] {
                assert!(v.norm() < 1e-6, "{rise}: {end:?}");
            }
            let mut t = 0.0;
            for piece in &pieces[..pieces.len() - 1] {
                t += piece.fraction;
                let (a, b) = (p.sample(t - 1e-9), p.sample(t + 1e-9));
                // 2 ns apart: each derivative moves by the next one's 2 ns.
                let (da, db) = (a.derivatives(), b.derivatives());
                for k in 0..5 {
                    let tol = if k < 4 {
                        let next = da[k + 1].norm().max(db[k + 1].norm());
                        1e-6 * (1.0 + db[k].norm()) + 4e-9 * next
                    } else {
                        // A jump would be of the snap's size (over 10² here).
                        1e-2
                    };
                    assert!(
                        (da[k] - db[k]).norm() < tol,
                        "{rise}, {bend} at {t}, derivative {k}: {a:?} {b:?}"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod ride_convergence {
    use super::super::ride::{Ride, Unsolved};
    use super::*;
    use crate::experiments::min_time::random_legs;

    /// How often the bound rider's Newton solve converges on the random
    /// moves of the short rod (its rod's fast swing makes the arrival
    /// steep in the switches) at [`RideSettings::FAST`]'s switches and
    /// insets: from [`Ride::solve`]'s three starts alone, and continued
    /// (the rod's continuation where they fail), which converges on more.
    #[test]
    fn the_rods_continuation_converges_where_the_three_starts_fail() {
        let cfg = Config::from_toml_str(include_str!("../../../configs/short-rod.toml")).unwrap();
        let fast = RideSettings::FAST;
        let (mut plain, mut continued) = (0, 0);
        for leg in random_legs(&cfg) {
            let check = SampleCheck::carrying(&cfg, leg.carried, leg.carried);
            let lc = LegCheck::new(&cfg, &check);
            let (p0, p1) = (Vector3::from(leg.from), Vector3::from(leg.to));
            let smooth = smooth_leg(&cfg, &lc, p0, p1, 60.0).unwrap().duration;
            let (lo, hi) = lc.bounds();
            let inset = (fast.inset_lower * (hi - lo), fast.inset_upper * (hi - lo));
            let rider = Ride::with_blend(&lc, p0, p1, inset, (fast.switch_lags, fast.end_lags));
            let converged = |r: Result<_, Unsolved>| r.is_ok();
            let t0 = 0.85 * smooth;
            let any = |_: &_| Some(());
            plain += converged(rider.solve(t0, f64::INFINITY, None, false, any)) as usize;
            continued += converged(rider.solve(t0, f64::INFINITY, None, true, any)) as usize;
        }
        eprintln!("converged: {plain} of 50 from three starts, {continued} continued");
        assert!(continued >= plain + 6, "{plain} -> {continued}");
    }
}
