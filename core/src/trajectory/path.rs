//! A path through waypoints: one polynomial segment of the chosen
//! [`Profile`] per leg, velocity continuous at the waypoints, at rest at the
//! start and the end.
//!
//! Via-point velocities ([`ViaVelocity::Spong`]): for each axis, the average
//! of the adjacent legs' slopes `k = Δp/T`, zero where the slope changes sign
//! (or is zero on either side) — Spong's heuristic for the paper's cubic
//! trajectories — limited to `c · min(|k_i|, |k_i+1|)` with `c` the largest
//! value that keeps every segment monotone (Fritsch and Carlson's `c = 3` for
//! the cubic; 15/7, 35/19 and 315/187 for degrees 5, 7, 9). The limit only
//! acts when adjacent slopes differ by more than a factor `2c − 1`, and it
//! guarantees that no axis overshoots its waypoints, so the path stays inside
//! the axis-aligned box of each leg's end points: a waypoint check
//! cannot be fooled by a bulge between them. Why not a C²-spline through the
//! waypoints: its accelerations are continuous, but it couples every leg to
//! every waypoint (one edited waypoint moves the whole path) and it
//! overshoots; the paper's controller only needs a continuous velocity.
//!
//! Each segment is the Hermite polynomial of the profile's degree `2m + 1`
//! with the given position and velocity at both ends and derivatives `2..m`
//! zero there. So at a waypoint the velocity is continuous and, for the
//! smoother profiles, acceleration (quintic), acceleration and jerk (septic),
//! acceleration, jerk and snap (nonic) are zero on both sides, hence
//! continuous too: a quintic path is C², a septic C³, a nonic C⁴. The cubic's
//! acceleration generally steps at a waypoint (as it does at the start and
//! end of a rest-to-rest move). With [`ViaVelocity::Rest`] every leg is a
//! rest-to-rest move instead.
//!
//! Scaling every duration by `λ` gives exactly `p(t/λ)` (the via velocities
//! scale by `1/λ`), so velocity, acceleration and jerk peaks scale by `1/λ`,
//! `1/λ²`, `1/λ³`. With via velocities the peaks are not those of
//! [`Profile::peaks`] (the cubic's acceleration at a waypoint can reach twice
//! the rest-to-rest value): check paths with [`super::sampled_peaks`] or
//! [`super::check_path`].

use super::profile::poly_derivatives;
use super::{finite_vec, positive_duration, Cruise, PlanError, Profile, RefSample, Reference};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One leg of a built path: go to `target` (m) in `duration` (s). A
/// [`super::Leg`] is a leg asked for (its duration may be left to the
/// planner); this is one whose duration is decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedLeg {
    /// Where the leg ends.
    pub target: Vector3<f64>,
    /// How long the leg takes (s, > 0).
    pub duration: f64,
}

/// How a path passes its intermediate waypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ViaVelocity {
    /// Spong's heuristic with a monotonicity limit (see the module doc).
    #[default]
    Spong,
    /// At rest at every waypoint (each leg a rest-to-rest move).
    Rest,
}

/// A piece of a rest-to-rest leg along its straight segment (see
/// [`Path::with_pieces`]): for a `fraction` of the leg's duration, the
/// share of the leg's length covered is the polynomial `s` (ascending
/// powers, degree at most 9) of the piece's own normalized time `τ ∈ [0, 1]`.
/// In fractions and normalized time, so a leg's pieces hold whatever its
/// duration and length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// Share of the leg's duration, in `(0, 1]`.
    pub fraction: f64,
    /// `s(τ)`, ascending powers of `τ`.
    pub s: [f64; 10],
}

/// A waypoint of a built path: when the path passes it, and with which velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Knot {
    /// Time since the path's start (s).
    pub time: f64,
    /// The waypoint (m).
    pub pos: Vector3<f64>,
    /// The path's velocity there (m/s).
    pub vel: Vector3<f64>,
}

#[derive(Debug, Clone, PartialEq)]
struct Segment {
    /// Start time since the path's start (s).
    t0: f64,
    /// 1 / duration (1/s).
    inv_t: f64,
    /// Coefficients of the segment's polynomial in τ = (t − t0)/T.
    c: [Vector3<f64>; 10],
}

/// Waypoints with durations, sampled allocation-free (see the module doc for
/// the shape between waypoints).
///
/// Inputs: the start pose, waypoints (target, leg duration), a [`Profile`],
/// a [`ViaVelocity`]. Output: [`Reference::sample`]. No mutable state.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    start: Vector3<f64>,
    waypoints: Vec<TimedLeg>,
    profile: Profile,
    via: ViaVelocity,
    /// Per leg, how it speeds up, cruises and slows down; `None`: one
    /// polynomial.
    cruise: Vec<Option<Cruise>>,
    segments: Vec<Segment>,
    knots: Vec<Knot>,
    total: f64,
}

impl Path {
    /// A path from `start` through `waypoints` (each with its leg duration).
    ///
    /// Errors: empty `waypoints`, non-finite `start` or
    /// `waypoints[i].target`, non-finite or non-positive
    /// `waypoints[i].duration`; the message names the field.
    pub fn new(
        start: Vector3<f64>,
        waypoints: &[TimedLeg],
        profile: Profile,
        via: ViaVelocity,
    ) -> Result<Self, PlanError> {
        Self::with_cruise(start, waypoints, profile, via, &[])
    }

    /// [`Path::new`] where leg `i` with `cruise[i] = Some(c)` (legs past
    /// the end of `cruise` count `None`) speeds up for `c.ramp · T_i`,
    /// cruises at `V = D_i/((1 − c.ramp) T_i)` along the straight line, and
    /// slows down the same way. A ramp is either the profile's Hermite
    /// segment from rest to `V` over `V T_a/2` (its velocity the profile's
    /// smoothstep ramp, [`Profile::ramp_peaks`]), or, with `c.rise`, a
    /// jerk-limited S-curve: the acceleration rises along
    /// [`Profile::transition`] to `A = V/(T_a − T_r)`, holds, and falls. The
    /// joins keep the profile's smoothness. Only a leg that starts and ends
    /// at rest can cruise ([`Path::rests`]); [`super::cruise_duration`] gives
    /// the shortest within limits.
    ///
    /// Errors: those of [`Path::new`], and `cruise[i]` with a ramp outside
    /// `(0, ½]`, a rise outside `[0, ramp/2]`, or on a leg that passes a
    /// waypoint in motion.
    pub fn with_cruise(
        start: Vector3<f64>,
        waypoints: &[TimedLeg],
        profile: Profile,
        via: ViaVelocity,
        cruise: &[Option<Cruise>],
    ) -> Result<Self, PlanError> {
        finite_vec(|| "start".into(), &start)?;
        if waypoints.is_empty() {
            return Err(PlanError::EmptyWaypoints);
        }
        for (i, w) in waypoints.iter().enumerate() {
            finite_vec(|| format!("waypoints[{i}].target"), &w.target)?;
            positive_duration(|| format!("waypoints[{i}].duration"), w.duration)?;
        }

        let n = waypoints.len();
        let pos = |i: usize| {
            if i == 0 {
                start
            } else {
                waypoints[i - 1].target
            }
        };
        let slope = |i: usize| (pos(i + 1) - pos(i)) / waypoints[i].duration; // leg i
        let limit = profile.via_limit();
        let mut vel = vec![Vector3::zeros(); n + 1];
        if via == ViaVelocity::Spong {
            for (j, v) in vel.iter_mut().enumerate().take(n).skip(1) {
                let (a, b) = (slope(j - 1), slope(j));
                *v = Vector3::from_fn(|r, _| via_velocity(a[r], b[r], limit));
            }
        }

        let shape = |i: usize| cruise.get(i).copied().flatten();
        for i in 0..cruise.len().min(n) {
            let Some(c) = shape(i) else { continue };
            let bad = |expected| PlanError::OutOfRange {
                field: format!("cruise[{i}]"),
                value: c.ramp,
                expected,
            };
            if !(c.ramp > 0.0 && c.ramp <= 0.5) {
                return Err(bad("a ramp of a fraction of the leg in (0, 0.5]"));
            }
            if c.rise.is_some_and(|r| !(r >= 0.0 && 2.0 * r <= c.ramp)) {
                return Err(bad("a rise between 0 and half the ramp"));
            }
            if vel[i] != Vector3::zeros() || vel[i + 1] != Vector3::zeros() {
                return Err(bad("no cruise on a leg that passes a waypoint in motion"));
            }
        }

        let basis = profile.basis();
        let mut segments = Vec::with_capacity(n);
        let mut knots = Vec::with_capacity(n + 1);
        let mut t0 = 0.0;
        knots.push(Knot {
            time: 0.0,
            pos: start,
            vel: Vector3::zeros(),
        });
        for (i, w) in waypoints.iter().enumerate() {
            let (p0, p1, tt) = (pos(i), w.target, w.duration);
            if let Some(c) = shape(i) {
                cruise_segments(&mut segments, basis, profile, t0, tt, [p0, p1], c);
            } else {
                segments.push(hermite(basis, t0, tt, [p0, p1], [vel[i], vel[i + 1]]));
            }
            t0 += tt;
            knots.push(Knot {
                time: t0,
                pos: p1,
                vel: vel[i + 1],
            });
        }
        Ok(Self {
            start,
            waypoints: waypoints.to_vec(),
            profile,
            via,
            cruise: (0..n).map(shape).collect(),
            segments,
            knots,
            total: t0,
        })
    }

    /// Which knots of a path from `start` through `targets` the path passes
    /// at rest (the start and the end always; with [`ViaVelocity::Spong`] a
    /// waypoint where every axis's slope changes sign or is zero on a side,
    /// whatever the durations): a leg between two can cruise.
    pub fn rests(
        start: Vector3<f64>,
        targets: impl IntoIterator<Item = Vector3<f64>>,
        via: ViaVelocity,
    ) -> Vec<bool> {
        let pts: Vec<Vector3<f64>> = std::iter::once(start).chain(targets).collect();
        let n = pts.len();
        (0..n)
            .map(|j| {
                j == 0
                    || j + 1 == n
                    || via == ViaVelocity::Rest
                    || (0..3).all(|r| {
                        // The slopes' signs are the displacements' (durations are positive).
                        stops(pts[j][r] - pts[j - 1][r], pts[j + 1][r] - pts[j][r])
                    })
            })
            .collect()
    }

    /// A rest-to-rest move from `p0` to `p1` in `duration` s:
    /// `p(t) = p0 + (p1 − p0) s(t/T)`.
    pub fn rest_to_rest(
        p0: Vector3<f64>,
        p1: Vector3<f64>,
        duration: f64,
        profile: Profile,
    ) -> Result<Self, PlanError> {
        Self::new(
            p0,
            &[TimedLeg {
                target: p1,
                duration,
            }],
            profile,
            ViaVelocity::Rest,
        )
        .map_err(|e| match e {
            PlanError::NonFinite { field } if field == "start" => {
                PlanError::NonFinite { field: "p0".into() }
            }
            PlanError::NonFinite { .. } => PlanError::NonFinite { field: "p1".into() },
            PlanError::Duration { value, .. } => PlanError::Duration {
                field: "duration".into(),
                value,
            },
            other => other,
        })
    }

    /// The same path with every leg duration multiplied by `factor` (> 0):
    /// sampled at `factor · t` it equals this path at `t` (each segment's
    /// polynomial in its normalized time is kept; only times scale).
    pub fn time_scaled(&self, factor: f64) -> Result<Self, PlanError> {
        positive_duration(|| "factor".into(), factor)?;
        let mut p = self.clone();
        for w in &mut p.waypoints {
            w.duration *= factor;
        }
        for seg in &mut p.segments {
            seg.t0 *= factor;
            seg.inv_t /= factor;
        }
        for k in &mut p.knots {
            k.time *= factor;
            k.vel /= factor;
        }
        p.total *= factor;
        Ok(p)
    }

    /// A path from `start` through `waypoints`, every leg rest to rest
    /// along its straight segment: leg `i` with `pieces[i] = Some(ps)` made
    /// of those pieces in order (their fractions summing to 1, `s` going
    /// from 0 at the first's start to 1 at the last's end, continuous
    /// between: the caller's to ensure), the others (and legs past the end
    /// of `pieces`) the nonic over their duration. The profile is the
    /// nonic's (degree 9).
    ///
    /// Errors: those of [`Path::new`], and a piece's fraction outside
    /// `(0, 1]` (`pieces[i]`).
    pub fn with_pieces(
        start: Vector3<f64>,
        waypoints: &[TimedLeg],
        pieces: &[Option<Vec<Piece>>],
    ) -> Result<Self, PlanError> {
        let mut path = Self::new(start, waypoints, Profile::Nonic, ViaVelocity::Rest)?;
        let mut segments = Vec::with_capacity(path.segments.len());
        let mut t0 = 0.0;
        let mut from = start;
        for (i, w) in waypoints.iter().enumerate() {
            match pieces.get(i).and_then(|p| p.as_ref()) {
                Some(ps) => {
                    let d = w.target - from;
                    let mut t = t0;
                    for p in ps {
                        if !(p.fraction > 0.0 && p.fraction <= 1.0) {
                            return Err(PlanError::OutOfRange {
                                field: format!("pieces[{i}]"),
                                value: p.fraction,
                                expected: "a fraction of the leg in (0, 1]",
                            });
                        }
                        let dur = p.fraction * w.duration;
                        let mut c: [Vector3<f64>; 10] = std::array::from_fn(|k| d * p.s[k]);
                        c[0] += from;
                        segments.push(Segment {
                            t0: t,
                            inv_t: 1.0 / dur,
                            c,
                        });
                        t += dur;
                    }
                }
                None => segments.push(path.segments[i].clone()),
            }
            t0 += w.duration;
            from = w.target;
        }
        path.segments = segments;
        Ok(path)
    }

    /// Leg `i`'s segments as [`Piece`]s of its straight segment (for a
    /// leg that runs along it, as every rest-to-rest leg does; empty for a
    /// leg of zero length or past the end).
    pub fn leg_pieces(&self, i: usize) -> Vec<Piece> {
        let (Some(a), Some(b)) = (self.knots.get(i), self.knots.get(i + 1)) else {
            return Vec::new();
        };
        let d = b.pos - a.pos;
        let (dd, tt) = (d.norm_squared(), b.time - a.time);
        if dd == 0.0 || tt <= 0.0 {
            return Vec::new();
        }
        let eps = 1e-12 * tt.max(1.0);
        self.segments
            .iter()
            .filter(|s| s.t0 >= a.time - eps && s.t0 < b.time - eps)
            .map(|seg| Piece {
                fraction: 1.0 / (seg.inv_t * tt),
                s: std::array::from_fn(|k| {
                    let c = if k == 0 { seg.c[0] - a.pos } else { seg.c[k] };
                    c.dot(&d) / dd
                }),
            })
            .collect()
    }

    /// The start pose.
    pub fn start(&self) -> Vector3<f64> {
        self.start
    }

    /// The last waypoint.
    pub fn end(&self) -> Vector3<f64> {
        self.knots[self.knots.len() - 1].pos
    }

    /// The profile of the segments.
    pub fn profile(&self) -> Profile {
        self.profile
    }

    /// The legs the path was built from.
    pub fn legs(&self) -> &[TimedLeg] {
        &self.waypoints
    }

    /// Start, waypoints and end with the times the path passes them and its
    /// velocity there (zero at the start and end).
    pub fn knots(&self) -> &[Knot] {
        &self.knots
    }
}

/// The Hermite segment of `basis` from `t0` for `tt` s between positions
/// `p` and velocities `v`, derivatives 2..m zero at both ends.
fn hermite(
    (s, h0, h1): (&[f64], &[f64], &[f64]),
    t0: f64,
    tt: f64,
    p: [Vector3<f64>; 2],
    v: [Vector3<f64>; 2],
) -> Segment {
    let d = p[1] - p[0];
    let mut c = [Vector3::zeros(); 10];
    for (k, ck) in c.iter_mut().enumerate().take(s.len()) {
        *ck = d * s[k] + (v[0] * h0[k] + v[1] * h1[k]) * tt;
    }
    c[0] += p[0];
    Segment {
        t0,
        inv_t: 1.0 / tt,
        c,
    }
}

/// The segments of a leg from rest at `p[0]` to rest at `p[1]` in `tt` s
/// with a cruise phase (see [`Path::with_cruise`]).
fn cruise_segments(
    out: &mut Vec<Segment>,
    basis: (&[f64], &[f64], &[f64]),
    profile: Profile,
    t0: f64,
    tt: f64,
    p: [Vector3<f64>; 2],
    c: Cruise,
) {
    let (ta, tc) = (c.ramp * tt, tt - 2.0 * c.ramp * tt);
    let v = (p[1] - p[0]) / (tt - ta);
    let (pa, pb) = (p[0] + v * (0.5 * ta), p[1] - v * (0.5 * ta));
    let zero = Vector3::zeros();
    let cruise = |t0| Segment {
        t0,
        inv_t: 1.0 / tc,
        c: std::array::from_fn(|k| match k {
            0 => pa,
            1 => v * tc,
            _ => zero,
        }),
    };
    match (c.rise, profile.transition()) {
        (Some(rise), Some((_, sigma))) => {
            let tr = rise * tt;
            let acc = v / (ta - tr);
            s_curve(out, sigma, t0, [ta, tr], p[0], zero, acc);
            if tc > 0.0 {
                out.push(cruise(t0 + ta));
            }
            s_curve(out, sigma, t0 + tt - ta, [ta, tr], pb, v, -acc);
        }
        _ => {
            out.push(hermite(basis, t0, ta, [p[0], pa], [zero, v]));
            if tc > 0.0 {
                out.push(cruise(t0 + ta));
            }
            out.push(hermite(basis, t0 + tt - ta, ta, [pb, p[1]], [v, zero]));
        }
    }
}

/// A jerk-limited ramp from `p0` at `v0` over `ta` s: the acceleration rises
/// from 0 to `acc` along the transition `sigma` (ascending coefficients)
/// for `tr` s, holds for `ta − 2 tr`, falls back along `1 − sigma`.
fn s_curve(
    out: &mut Vec<Segment>,
    sigma: &[f64],
    t0: f64,
    [ta, tr]: [f64; 2],
    p0: Vector3<f64>,
    v0: Vector3<f64>,
    acc: Vector3<f64>,
) {
    // Φ: the double integral of the acceleration shape over a phase.
    let mut rise = [0.0; 10];
    for (i, &ci) in sigma.iter().enumerate() {
        rise[i + 2] = ci / ((i + 1) * (i + 2)) as f64;
    }
    let mut hold = [0.0; 10];
    hold[2] = 0.5;
    let fall: [f64; 10] = std::array::from_fn(|k| hold[k] - rise[k]);
    let (mut t, mut p, mut v) = (t0, p0, v0);
    for (phi, dur) in [(rise, tr), (hold, ta - 2.0 * tr), (fall, tr)] {
        if dur <= 1e-12 * ta {
            continue;
        }
        let c = std::array::from_fn(|k| {
            let a = acc * (phi[k] * dur * dur);
            match k {
                0 => p + a,
                1 => v * dur + a,
                _ => a,
            }
        });
        let seg = Segment {
            t0: t,
            inv_t: 1.0 / dur,
            c,
        };
        let end = poly_derivatives(&seg.c, 1.0);
        (p, v) = (end[0], end[1] / dur);
        out.push(seg);
        t += dur;
    }
}

/// Whether Spong's heuristic stops an axis between slopes `a` and `b`: they
/// differ in sign or one is zero.
fn stops(a: f64, b: f64) -> bool {
    a * b <= 0.0
}

/// Spong's via-point velocity of one axis between slopes `a` and `b`, limited
/// to `limit · min(|a|, |b|)` so neither segment overshoots.
fn via_velocity(a: f64, b: f64, limit: f64) -> f64 {
    if stops(a, b) {
        0.0
    } else {
        let m = (0.5 * (a.abs() + b.abs())).min(limit * a.abs().min(b.abs()));
        m.copysign(a)
    }
}

impl Reference for Path {
    fn sample(&self, t: f64) -> RefSample {
        if t.is_nan() || t < 0.0 {
            return RefSample::rest(self.start);
        }
        if t > self.total {
            return RefSample::rest(self.end());
        }
        let i = self.segments.partition_point(|s| s.t0 <= t).max(1) - 1;
        let seg = &self.segments[i];
        let tau = ((t - seg.t0) * seg.inv_t).clamp(0.0, 1.0);
        let mut d = poly_derivatives(&seg.c[..=self.profile.degree()], tau);
        let mut scale = 1.0;
        for dk in d.iter_mut().skip(1) {
            scale *= seg.inv_t;
            *dk *= scale;
        }
        RefSample::from_derivatives(d)
    }

    fn duration(&self) -> f64 {
        self.total
    }

    fn crackle(&self, t: f64) -> Vector3<f64> {
        if t.is_nan() || t < 0.0 || t > self.total {
            return Vector3::zeros();
        }
        let i = self.segments.partition_point(|s| s.t0 <= t).max(1) - 1;
        let seg = &self.segments[i];
        let tau = ((t - seg.t0) * seg.inv_t).clamp(0.0, 1.0);
        // Σ_{k≥5} c_k k!/(k−5)! τ^(k−5), Horner's scheme, times (1/T)⁵.
        let c = &seg.c[..=self.profile.degree()];
        let mut d = Vector3::zeros();
        for k in (5..c.len()).rev() {
            let falling = (k - 4..=k).map(|j| j as f64).product::<f64>();
            d = d * tau + c[k] * falling;
        }
        d * seg.inv_t.powi(5)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testutil::assert_fd_consistent;
    use proptest::prelude::*;

    fn wp(x: f64, y: f64, z: f64, duration: f64) -> TimedLeg {
        TimedLeg {
            target: Vector3::new(x, y, z),
            duration,
        }
    }

    /// The `robustness` path of docs/experiments.md, 1.5 s a leg.
    fn square(profile: Profile) -> Path {
        Path::new(
            Vector3::new(0.0, 0.0, 0.7),
            &[
                wp(0.3, 0.0, 0.7, 1.5),
                wp(0.3, 0.3, 0.8, 1.5),
                wp(0.0, 0.3, 0.7, 1.5),
                wp(0.0, 0.0, 0.7, 1.5),
            ],
            profile,
            ViaVelocity::Spong,
        )
        .unwrap()
    }

    #[test]
    fn spong_via_velocities_hand_computed() {
        // x: 0 → 1 → 3 → 2, 1 s each: slopes 1, 2, −1 → via velocities
        // (1 + 2)/2 = 1.5 and 0 (sign change). y: slopes 1, 10 → average
        // 5.5, limited to 3·1 for the cubic, 315/187 for the nonic.
        let start = Vector3::new(0.0, 0.0, 0.0);
        let w = [
            wp(1.0, 1.0, 0.0, 1.0),
            wp(3.0, 11.0, 0.0, 1.0),
            wp(2.0, 11.0, 0.0, 1.0),
        ];
        let c = Path::new(start, &w, Profile::Cubic, ViaVelocity::Spong).unwrap();
        let k = c.knots();
        assert_eq!(k.len(), 4);
        assert_eq!(k[1].vel, Vector3::new(1.5, 3.0, 0.0));
        assert_eq!(k[2].vel, Vector3::new(0.0, 0.0, 0.0));
        assert_eq!(k[3].vel, Vector3::zeros());
        assert_eq!(c.sample(1.0).vel, Vector3::new(1.5, 3.0, 0.0));
        assert!((c.sample(1.0).pos - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-15);
        let n = Path::new(start, &w, Profile::Nonic, ViaVelocity::Spong).unwrap();
        assert!((n.knots()[1].vel.y - 315.0 / 187.0).abs() < 1e-15);
        assert_eq!(n.knots()[1].vel.x, 1.5); // ratio 2 < 2c − 1: not limited
                                             // Cubic segment 1 (x: 0 → 1 in 1 s, v0 = 0, v1 = 1.5): Hermite
                                             // p = 3τ² − 2τ³ + 1.5(τ³ − τ²) = 1.5τ² − 0.5τ³: at τ = ½ p = 0.3125,
                                             // p' = 3τ − 1.5τ² = 1.125, p'' = 3 − 3τ = 1.5.
        let s = c.sample(0.5);
        assert!((s.pos.x - 0.3125).abs() < 1e-15);
        assert!((s.vel.x - 1.125).abs() < 1e-15);
        assert!((s.acc.x - 1.5).abs() < 1e-15);
        assert!((s.jerk.x + 3.0).abs() < 1e-15);
        // Rest at every waypoint on request.
        let r = Path::new(start, &w, Profile::Cubic, ViaVelocity::Rest).unwrap();
        assert!(r.knots().iter().all(|k| k.vel == Vector3::zeros()));
        assert_eq!(r.sample(1.0).vel, Vector3::zeros());
    }

    #[test]
    fn collinear_equal_legs_give_a_straight_constant_speed_middle() {
        // 0 → 1 → 2 → 3 along x, 1 s each: via velocities 1, so the middle
        // cubic leg is p = 1 + τ exactly (zero acceleration).
        let w = [
            wp(1.0, 0.0, 0.0, 1.0),
            wp(2.0, 0.0, 0.0, 1.0),
            wp(3.0, 0.0, 0.0, 1.0),
        ];
        let p = Path::new(Vector3::zeros(), &w, Profile::Cubic, ViaVelocity::Spong).unwrap();
        for t in [1.0, 1.25, 1.5, 1.9] {
            let s = p.sample(t);
            assert!((s.pos.x - t).abs() < 1e-14 && (s.vel.x - 1.0).abs() < 1e-14);
            assert!(s.acc.norm() < 1e-13);
        }
    }

    #[test]
    fn rest_at_start_and_end_and_held_outside() {
        for profile in Profile::ALL {
            let p = square(profile);
            assert_eq!(p.duration(), 6.0);
            let a = p.sample(0.0);
            assert_eq!(a.pos, Vector3::new(0.0, 0.0, 0.7));
            assert_eq!(a.vel, Vector3::zeros());
            let b = p.sample(6.0);
            assert!(
                (b.pos - Vector3::new(0.0, 0.0, 0.7)).norm() < 1e-14,
                "{:?}",
                b.pos
            );
            assert!(b.vel.norm() < 1e-13);
            assert_eq!(p.sample(-1.0), RefSample::rest(Vector3::new(0.0, 0.0, 0.7)));
            assert_eq!(p.sample(7.0), RefSample::rest(Vector3::new(0.0, 0.0, 0.7)));
            assert_eq!(p.sample(f64::NAN), RefSample::rest(p.start()));
        }
    }

    #[test]
    fn continuity_at_waypoints_of_the_robustness_square() {
        // Just before and after each waypoint (ε = 1e-9 s): position and
        // velocity continuous for all profiles; acceleration for the quintic
        // and up, jerk for the septic and up, snap for the nonic.
        let eps = 1e-9;
        for profile in Profile::ALL {
            let p = square(profile);
            let smooth = (profile.degree() - 1) / 2; // derivatives zero at knots: 1..=m
            for knot in &p.knots()[1..4] {
                let a = p.sample(knot.time - eps).derivatives();
                let b = p.sample(knot.time + eps).derivatives();
                // A derivative continuous there changes by at most ~ its rate · 2ε.
                for (k, (x, y)) in a.iter().zip(b.iter()).enumerate().take(smooth + 1) {
                    assert!(
                        (x - y).norm() < 1e-5,
                        "{profile:?} t={} k={k}: {x:?} vs {y:?}",
                        knot.time
                    );
                }
                assert!((a[0] - knot.pos).norm() < 1e-8);
            }
        }
        // The cubic's acceleration does step at the second waypoint
        // (x slope 0.2 → 0: via velocity 0, rest-to-rest-like in x).
        let p = square(Profile::Cubic);
        let (a, b) = (p.sample(1.5 - eps).acc, p.sample(1.5 + eps).acc);
        assert!((a - b).norm() > 0.1, "{a:?} {b:?}");
    }

    /// A 0.6 m leg (the pick-and-place cell's chord) at the default limits
    /// `v_max` 0.25 m/s, `a_max` 0.5 m/s²: the shortest cruise move of every
    /// profile ends where it should, at rest, reaches `v_max` and `a_max`
    /// exactly and no more, keeps the profile's smoothness at the joins of
    /// its phases, and is shorter than the profile's polynomial.
    #[test]
    fn a_cruise_leg_meets_its_limits_exactly_and_beats_the_polynomial() {
        use crate::trajectory::{cruise_duration, min_duration, sampled_peaks, Limits};
        let lim = Limits {
            v_max: 0.25,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let (p0, p1) = (
            Vector3::new(0.35, 0.0, 0.55),
            Vector3::new(-0.175, 0.303, 0.55),
        );
        let d = (p1 - p0).norm();
        for profile in Profile::ALL {
            let (t, shape) = cruise_duration(d, profile, &lim).unwrap();
            // Hand-derived: ramp T_a = c_a v_max / a_max, T = D/v_max + T_a.
            let ta = profile.ramp_peaks().0 * 0.25 / 0.5;
            assert!((t - (d / 0.25 + ta)).abs() < 1e-12 && (shape.ramp * t - ta).abs() < 1e-12);
            assert_eq!(shape.rise, None);
            assert!(t < min_duration(d, profile, &lim).unwrap(), "{profile:?}");
            let w = [TimedLeg {
                target: p1,
                duration: t,
            }];
            let p = Path::with_cruise(p0, &w, profile, ViaVelocity::Rest, &[Some(shape)]).unwrap();
            assert_eq!(p.duration(), t);
            assert!((p.sample(t).pos - p1).norm() < 1e-12);
            assert!(p.sample(t).vel.norm() < 1e-13);
            let pk = sampled_peaks(&p, 1e-4).unwrap();
            assert!((pk.vel - 0.25).abs() < 1e-12, "{profile:?} {}", pk.vel);
            assert!(
                pk.acc <= 0.5 * (1.0 + 1e-9) && pk.acc > 0.5 * (1.0 - 1e-6),
                "{}",
                pk.acc
            );
            // Mid-cruise: straight at v_max, no acceleration.
            let mid = p.sample(t / 2.0);
            assert!((mid.vel - (p1 - p0) / d * 0.25).norm() < 1e-13);
            assert!(mid.acc.norm() < 1e-12 && mid.snap.norm() < 1e-9);
            // Joins at T_a and T − T_a: derivatives 0..=m continuous.
            let m = (profile.degree() - 1) / 2;
            for tj in [ta, t - ta] {
                let (a, b) = (
                    p.sample(tj - 1e-9).derivatives(),
                    p.sample(tj + 1e-9).derivatives(),
                );
                for k in 0..=m.min(4) {
                    assert!((a[k] - b[k]).norm() < 1e-5, "{profile:?} t={tj} k={k}");
                }
            }
            // A time-scaled copy keeps the cruise.
            let q = p.time_scaled(2.0).unwrap();
            assert!((q.sample(t).vel - 0.5 * mid.vel).norm() < 1e-13);
        }
    }

    /// Short legs never reach `v_max` (α = ½), and a jerk limit lengthens
    /// the ramps until the jerk peaks at it.
    #[test]
    fn short_and_jerk_limited_cruise_legs() {
        use crate::trajectory::{cruise_duration, sampled_peaks, Limits};
        let (p0, p1) = (Vector3::zeros(), Vector3::new(0.05, 0.0, 0.0));
        let free = Limits {
            v_max: 0.25,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let jerky = Limits { j_max: 2.0, ..free };
        for (lim, binds) in [(free, "acc"), (jerky, "jerk")] {
            let (t, shape) = cruise_duration(0.05, Profile::Nonic, &lim).unwrap();
            assert_eq!(shape.ramp, 0.5);
            let w = [TimedLeg {
                target: p1,
                duration: t,
            }];
            let p = Path::with_cruise(p0, &w, Profile::Nonic, ViaVelocity::Rest, &[Some(shape)])
                .unwrap();
            let pk = sampled_peaks(&p, 1e-5).unwrap();
            assert!(pk.vel < 0.25 && lim.admits(&p.sample(t / 4.0)).is_ok());
            let (got, want) = match binds {
                "acc" => (pk.acc, 0.5),
                _ => (pk.jerk, 2.0),
            };
            assert!(
                got <= want * (1.0 + 1e-9) && got > want * (1.0 - 1e-4),
                "{binds} {got}"
            );
            assert!((p.sample(t).pos - p1).norm() < 1e-12);
        }
        // Nonic triangle: √(8.75 D/a_max), below the polynomial's √(9.37 D/a_max).
        let (t, _) = cruise_duration(0.05, Profile::Nonic, &free).unwrap();
        assert!((t - (8.75f64 * 0.05 / 0.5).sqrt()).abs() < 1e-12);
    }

    /// With a jerk limit the S-curve ramp (acceleration held at `a_max`
    /// between transitions) beats the Hermite ramp where the jerk limit
    /// leaves room: 0.6 m at 0.25 m/s, 0.5 m/s², 2.5 m/s³ for the nonic:
    /// `T_a = v/a + c a/j = 0.5 + 1.875 · 0.2 = 0.875 s` (the Hermite's
    /// 1.09 s). The move meets every limit to the sampling, keeps C⁴ at each
    /// of its joins, and ends at rest where it should; short moves too.
    #[test]
    fn jerk_limited_s_curve_ramps() {
        use crate::trajectory::{cruise_duration, sampled_peaks, Limits};
        let lim = Limits {
            v_max: 0.25,
            a_max: 0.5,
            j_max: 2.5,
            ..Limits::BUILT_IN
        };
        let p0 = Vector3::new(0.35, 0.0, 0.55);
        for (d, profile) in [
            (0.6, Profile::Nonic),
            (0.6, Profile::Septic),
            (0.6, Profile::Quintic),
            (0.18, Profile::Nonic),
            (0.1, Profile::Nonic),
            (0.01, Profile::Nonic),
        ] {
            let p1 = p0 + Vector3::new(-0.6, 0.8, 0.0) * d;
            let (t, shape) = cruise_duration(d, profile, &lim).unwrap();
            let rise = shape.rise.expect("the S-curve is shorter");
            let c = profile.transition().unwrap().0;
            if d == 0.6 {
                let ta = 0.5 + c * 0.5 / 2.5;
                assert!((t - (d / 0.25 + ta)).abs() < 1e-12, "{profile:?} {t}");
                assert!((rise * t - c * 0.2).abs() < 1e-12);
            }
            let w = [TimedLeg {
                target: p1,
                duration: t,
            }];
            let p = Path::with_cruise(p0, &w, profile, ViaVelocity::Rest, &[Some(shape)]).unwrap();
            assert!((p.sample(t).pos - p1).norm() < 1e-12 && p.sample(t).vel.norm() < 1e-12);
            let pk = sampled_peaks(&p, 1e-5).unwrap();
            // The binding limits are met (0.18 m never reaches v_max, 0.1 m
            // not a_max either), none exceeded.
            for (got, lim, binds) in [
                (pk.vel, 0.25, d == 0.6),
                (pk.acc, 0.5, d >= 0.18),
                (pk.jerk, 2.5, true),
            ] {
                assert!(got <= lim * (1.0 + 1e-9), "{profile:?} {d}: {got} > {lim}");
                assert!(
                    !binds || got > lim * (1.0 - 1e-4),
                    "{profile:?} {d}: {got} < {lim}"
                );
            }
            let m = (profile.degree() - 1) / 2;
            let ta = shape.ramp * t;
            let tr = rise * t;
            for tj in [tr, ta - tr, ta, t - ta, t - ta + tr, t - tr] {
                let (a, b) = (
                    p.sample(tj - 1e-9).derivatives(),
                    p.sample(tj + 1e-9).derivatives(),
                );
                for k in 0..=m.min(4) {
                    assert!((a[k] - b[k]).norm() < 1e-5, "{profile:?} {d} t={tj} k={k}");
                }
            }
            let scale = [pk.vel, pk.acc, pk.jerk, pk.snap];
            for tj in [0.5 * tr, 0.5 * ta, t - 0.5 * tr] {
                crate::trajectory::testutil::assert_fd_consistent(&p, tj, 1e-6, scale, 1e-4);
            }
        }
    }

    #[test]
    fn only_legs_between_rests_cruise() {
        // x: 0 → 1 → 3 → 2: slopes +, +, −; the first via is in motion,
        // the second (x turns back, y and z still) at rest.
        let start = Vector3::zeros();
        let w = [
            wp(1.0, 0.0, 0.0, 1.0),
            wp(3.0, 0.0, 0.0, 1.0),
            wp(2.0, 0.0, 0.0, 1.0),
        ];
        let rests = Path::rests(start, w.iter().map(|w| w.target), ViaVelocity::Spong);
        assert_eq!(rests, [true, false, true, true]);
        assert!(
            Path::rests(start, w.iter().map(|w| w.target), ViaVelocity::Rest)
                .iter()
                .all(|&r| r)
        );
        let err = |c: &[Option<Cruise>]| {
            Path::with_cruise(start, &w, Profile::Nonic, ViaVelocity::Spong, c)
        };
        let c = |ramp, rise| Some(Cruise { ramp, rise });
        assert!(err(&[None, None, c(0.3, None)]).is_ok());
        for (cr, field) in [
            (&[c(0.3, None)][..], "cruise[0]"),
            (&[None, None, c(0.6, None)][..], "cruise[2]"),
            (&[None, None, c(0.0, None)][..], "cruise[2]"),
            (&[None, None, c(0.3, Some(0.2))][..], "cruise[2]"),
        ] {
            match err(cr).unwrap_err() {
                PlanError::OutOfRange { field: f, .. } => assert_eq!(f, field),
                e => panic!("{e:?}"),
            }
        }
        // Path::new is the path without cruise.
        assert_eq!(
            err(&[]).unwrap().sample(2.7),
            Path::new(start, &w, Profile::Nonic, ViaVelocity::Spong)
                .unwrap()
                .sample(2.7)
        );
    }

    #[test]
    fn time_scaling_is_exact() {
        let p = square(Profile::Septic);
        let q = p.time_scaled(2.0).unwrap();
        assert_eq!(q.duration(), 12.0);
        for t in [0.3, 1.5, 2.2, 4.4, 5.9] {
            let (a, b) = (p.sample(t), q.sample(2.0 * t));
            assert!((a.pos - b.pos).norm() < 1e-14);
            assert!((a.vel - 2.0 * b.vel).norm() < 1e-13);
            assert!((a.acc - 4.0 * b.acc).norm() < 1e-12);
            assert!((a.jerk - 8.0 * b.jerk).norm() < 1e-11);
            assert!((a.snap - 16.0 * b.snap).norm() < 1e-10);
        }
        assert!(matches!(
            p.time_scaled(0.0),
            Err(PlanError::Duration { .. })
        ));
    }

    #[test]
    fn errors_name_the_field() {
        let s = Vector3::zeros();
        assert_eq!(
            Path::new(s, &[], Profile::Cubic, ViaVelocity::Spong).unwrap_err(),
            PlanError::EmptyWaypoints
        );
        let e = Path::new(
            s,
            &[wp(1.0, 0.0, 0.0, 1.0), wp(2.0, 0.0, 0.0, 0.0)],
            Profile::Cubic,
            ViaVelocity::Spong,
        )
        .unwrap_err();
        assert_eq!(
            e,
            PlanError::Duration {
                field: "waypoints[1].duration".into(),
                value: 0.0
            }
        );
        assert_eq!(
            e.to_string(),
            "waypoints[1].duration must be a positive duration in seconds, got 0"
        );
        let e = Path::new(
            s,
            &[wp(1.0, 0.0, 0.0, -2.0)],
            Profile::Cubic,
            ViaVelocity::Spong,
        )
        .unwrap_err();
        assert!(e.to_string().contains("waypoints[0].duration"));
        let e = Path::new(
            s,
            &[wp(1.0, f64::NAN, 0.0, 1.0)],
            Profile::Cubic,
            ViaVelocity::Spong,
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "waypoints[0].target is not finite");
        let e = Path::new(
            s,
            &[wp(1.0, 0.0, 0.0, f64::INFINITY)],
            Profile::Cubic,
            ViaVelocity::Spong,
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "waypoints[0].duration is not finite");
        let e = Path::new(
            Vector3::new(f64::NAN, 0.0, 0.0),
            &[wp(1.0, 0.0, 0.0, 1.0)],
            Profile::Cubic,
            ViaVelocity::Spong,
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "start is not finite");
        let e = Path::rest_to_rest(s, Vector3::new(f64::NAN, 0.0, 0.0), 1.0, Profile::Cubic)
            .unwrap_err();
        assert_eq!(e.to_string(), "p1 is not finite");
        let e = Path::rest_to_rest(s, s, -1.0, Profile::Cubic).unwrap_err();
        assert_eq!(
            e.to_string(),
            "duration must be a positive duration in seconds, got -1"
        );
    }

    #[test]
    fn zero_length_leg_holds() {
        let p = Path::new(
            Vector3::new(0.1, 0.2, 0.7),
            &[wp(0.1, 0.2, 0.7, 2.0)],
            Profile::Nonic,
            ViaVelocity::Spong,
        )
        .unwrap();
        assert_eq!(p.sample(1.0), RefSample::rest(Vector3::new(0.1, 0.2, 0.7)));
    }

    fn arb_path() -> impl Strategy<Value = (Path, Vec<f64>)> {
        let leg = (-0.5f64..0.5, -0.5f64..0.5, 0.3f64..1.2, 0.2f64..3.0);
        (
            prop::collection::vec(leg, 1..6),
            0usize..4,
            any::<bool>(),
            prop::collection::vec(0.0f64..1.0, 8),
        )
            .prop_map(|(legs, prof, rest, fractions)| {
                let w: Vec<TimedLeg> = legs.iter().map(|&(x, y, z, d)| wp(x, y, z, d)).collect();
                let via = if rest {
                    ViaVelocity::Rest
                } else {
                    ViaVelocity::Spong
                };
                let p =
                    Path::new(Vector3::new(0.0, 0.0, 0.7), &w, Profile::ALL[prof], via).unwrap();
                (p, fractions)
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn derivatives_match_finite_differences((p, fractions) in arb_path()) {
            // Sample inside segments (away from knots by more than h), and
            // compare each derivative with the central difference of the one
            // below. Scales: a leg of ≤ 1.6 m in ≥ 0.2 s has derivative k of
            // order ≤ 1.6·900·5^k (snap peak ≈ 840·D/T⁴, via terms included).
            let h = 1e-6;
            for f in fractions {
                let knots = p.knots();
                let x = f * (knots.len() - 1) as f64;
                let i = (x as usize).min(knots.len() - 2);
                let (ta, tb) = (knots[i].time, knots[i + 1].time);
                let t = ta + (tb - ta) * (0.01 + 0.98 * x.fract());
                let tt = tb - ta;
                let scale = [10.0 / tt, 100.0 / tt.powi(2), 1000.0 / tt.powi(3), 10000.0 / tt.powi(4)];
                assert_fd_consistent(&p, t, h, scale, 1e-6);
            }
        }

        #[test]
        fn no_axis_overshoots_its_waypoints_and_velocity_is_continuous((p, _f) in arb_path()) {
            let knots = p.knots().to_vec();
            for w in knots.windows(2) {
                let (a, b) = (&w[0], &w[1]);
                let lo = a.pos.inf(&b.pos);
                let hi = a.pos.sup(&b.pos);
                for j in 0..=200 {
                    let t = a.time + (b.time - a.time) * j as f64 / 200.0;
                    let x = p.sample(t).pos;
                    for r in 0..3 {
                        prop_assert!(x[r] >= lo[r] - 1e-12 && x[r] <= hi[r] + 1e-12,
                            "axis {} at t={} is {} outside [{}, {}]", r, t, x[r], lo[r], hi[r]);
                    }
                }
                // Continuity of position and velocity across the knot b.
                let (m, n) = (p.sample(b.time - 1e-10), p.sample(b.time + 1e-10));
                prop_assert!((m.pos - n.pos).norm() < 1e-8);
                prop_assert!((m.vel - n.vel).norm() < 1e-6);
                // (At τ = 1 the polynomial's terms cancel: ~1e-13 rounding.)
                prop_assert!((p.sample(b.time).vel - b.vel).norm() < 1e-10);
            }
        }
    }
}
