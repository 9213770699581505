//! The normalized rest-to-rest polynomials, their exact peaks, and the
//! shortest duration of a move within kinematic limits.
//!
//! A rest-to-rest move from `p0` to `p1` in time `T` is
//! `p(t) = p0 + (p1 − p0) s(t/T)` with `s(0) = 0`, `s(1) = 1` and, for a
//! profile of degree `2m + 1`, `s⁽ᵏ⁾(0) = s⁽ᵏ⁾(1) = 0` for `k = 1..m`. Its
//! `k`-th time derivative has magnitude `D |s⁽ᵏ⁾(τ)| / T^k` with
//! `D = |p1 − p0|`, so the peaks of `|s⁽ᵏ⁾|` on `[0, 1]` ([`Peaks`]) give the
//! move's peak velocity, acceleration, jerk and snap exactly.

use super::{finite, PlanError, RefSample};
use serde::{Deserialize, Serialize};

/// Shape of a rest-to-rest segment (and of the segments of a [`super::Path`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Spong's cubic, the paper's (sec. 3.1): `s = 3τ² − 2τ³`. Position cubic,
    /// velocity quadratic, acceleration linear; at rest (zero velocity) at
    /// both ends, where the acceleration steps (from 0 to `6D/T²` at the
    /// start, from `−6D/T²` to 0 at the end), so the jerk has Dirac
    /// impulses there.
    Cubic,
    /// Degree 5, `s = 10τ³ − 15τ⁴ + 6τ⁵`: zero velocity and acceleration at
    /// both ends; the jerk steps there.
    Quintic,
    /// Degree 7, `s = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`: zero velocity,
    /// acceleration and jerk at both ends; the snap steps there.
    Septic,
    /// Degree 9, `s = 126τ⁵ − 420τ⁶ + 540τ⁷ − 315τ⁸ + 70τ⁹`
    /// (`s' = 630 τ⁴ (1 − τ)⁴`): zero velocity, acceleration, jerk and snap
    /// at both ends, so a flatness-based controller that feeds the snap
    /// forward sees no step in its input.
    Nonic,
}

/// Peaks of `|s'|`, `|s''|`, `|s'''|`, `|s''''|` of a normalized profile on
/// `[0, 1]`, or (from [`super::sampled_peaks`]) the largest magnitudes of
/// velocity, acceleration, jerk and snap of a reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peaks {
    /// Peak of `|s'|` (velocity).
    pub vel: f64,
    /// Peak of `|s''|` (acceleration).
    pub acc: f64,
    /// Peak of `|s'''|` (jerk).
    pub jerk: f64,
    /// Peak of `|s''''|` (snap).
    pub snap: f64,
}

// Coefficients c_0..c_deg (ascending powers of τ) of the normalized
// rest-to-rest polynomial `s` and of the two velocity Hermite basis functions
// of the same degree: `h0` has h0'(0) = 1, `h1` has h1'(1) = 1, and both have
// value 0 and derivatives 2..m zero at both ends (and h0'(1) = h1'(0) = 0).
// Derived symbolically (sympy) from those end conditions.
const CUBIC_S: [f64; 4] = [0.0, 0.0, 3.0, -2.0];
const CUBIC_H0: [f64; 4] = [0.0, 1.0, -2.0, 1.0];
const CUBIC_H1: [f64; 4] = [0.0, 0.0, -1.0, 1.0];
const QUINTIC_S: [f64; 6] = [0.0, 0.0, 0.0, 10.0, -15.0, 6.0];
const QUINTIC_H0: [f64; 6] = [0.0, 1.0, 0.0, -6.0, 8.0, -3.0];
const QUINTIC_H1: [f64; 6] = [0.0, 0.0, 0.0, -4.0, 7.0, -3.0];
const SEPTIC_S: [f64; 8] = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
const SEPTIC_H0: [f64; 8] = [0.0, 1.0, 0.0, 0.0, -20.0, 45.0, -36.0, 10.0];
const SEPTIC_H1: [f64; 8] = [0.0, 0.0, 0.0, 0.0, -15.0, 39.0, -34.0, 10.0];
const NONIC_S: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];
const NONIC_H0: [f64; 10] = [0.0, 1.0, 0.0, 0.0, 0.0, -70.0, 224.0, -280.0, 160.0, -35.0];
const NONIC_H1: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, -56.0, 196.0, -260.0, 155.0, -35.0];

/// Peak of the nonic's `|s''''|`: `√(2099520/7 + 559872·√30/35)`, at
/// `τ = 1/2 ± √((15 − 2√30)/140)`.
const NONIC_SNAP_PEAK: f64 = 622.532_735_505_424_2;

impl Profile {
    /// All profiles, from the paper's cubic to the smoothest.
    pub const ALL: [Profile; 4] = [
        Profile::Cubic,
        Profile::Quintic,
        Profile::Septic,
        Profile::Nonic,
    ];

    /// Polynomial degree: 3, 5, 7, 9.
    pub fn degree(self) -> usize {
        match self {
            Profile::Cubic => 3,
            Profile::Quintic => 5,
            Profile::Septic => 7,
            Profile::Nonic => 9,
        }
    }

    /// Exact peaks of `|s⁽ᵏ⁾|` on `[0, 1]`:
    ///
    /// | profile | `|s'|` | `|s''|` | `|s'''|` | `|s''''|` |
    /// | --- | --- | --- | --- | --- |
    /// | cubic | 3/2 (τ = ½) | 6 (ends) | 12 (inside; Dirac impulses at the ends) | 0 |
    /// | quintic | 15/8 (τ = ½) | 10/√3 ≈ 5.7735 (τ = ½ ± √3/6) | 60 (ends) | 360 (ends) |
    /// | septic | 35/16 (τ = ½) | 84√5/25 ≈ 7.5132 (τ = ½ ± 1/√20) | 105/2 (τ = ½) | 840 (ends) |
    /// | nonic | 315/128 (τ = ½) | 1215√7/343 ≈ 9.3720 (τ = ½ ± 1/√28) | 315/4 (τ = ½) | ≈ 622.5327 (τ = ½ ± √((15 − 2√30)/140)) |
    ///
    /// Derivation: with `u = τ − ½` and `w = ¼ − u²`, `s' = c·w^m` for the
    /// profile of degree `2m + 1` (`c` = 6, 30, 140, 630), so
    /// `s'' = −2mc·u·w^(m−1)` etc.; the peaks are at the roots of the next
    /// derivative or at the ends.
    pub fn peaks(self) -> Peaks {
        match self {
            Profile::Cubic => Peaks {
                vel: 1.5,
                acc: 6.0,
                jerk: 12.0,
                snap: 0.0,
            },
            Profile::Quintic => Peaks {
                vel: 15.0 / 8.0,
                acc: 10.0 / 3f64.sqrt(),
                jerk: 60.0,
                snap: 360.0,
            },
            Profile::Septic => Peaks {
                vel: 35.0 / 16.0,
                acc: 84.0 * 5f64.sqrt() / 25.0,
                jerk: 52.5,
                snap: 840.0,
            },
            Profile::Nonic => Peaks {
                vel: 315.0 / 128.0,
                acc: 1215.0 * 7f64.sqrt() / 343.0,
                jerk: 78.75,
                snap: NONIC_SNAP_PEAK,
            },
        }
    }

    /// `[s, s', s'', s''', s'''']` at `τ`; `τ < 0` gives the start at rest
    /// `[0, 0, 0, 0, 0]`, `τ > 1` the end at rest `[1, 0, 0, 0, 0]`.
    pub fn shape(self, tau: f64) -> [f64; 5] {
        if tau < 0.0 {
            [0.0; 5]
        } else if tau > 1.0 {
            [1.0, 0.0, 0.0, 0.0, 0.0]
        } else {
            poly_derivatives(self.basis().0, tau)
        }
    }

    /// The coefficient tables `(s, h0, h1)`, ascending powers of τ.
    pub(crate) fn basis(self) -> (&'static [f64], &'static [f64], &'static [f64]) {
        match self {
            Profile::Cubic => (&CUBIC_S, &CUBIC_H0, &CUBIC_H1),
            Profile::Quintic => (&QUINTIC_S, &QUINTIC_H0, &QUINTIC_H1),
            Profile::Septic => (&SEPTIC_S, &SEPTIC_H0, &SEPTIC_H1),
            Profile::Nonic => (&NONIC_S, &NONIC_H0, &NONIC_H1),
        }
    }

    /// Peaks of `|σ'|` and `|σ''|` of the velocity ramp `σ` of this
    /// profile's accelerating phase ([`cruise_duration`]): the Hermite
    /// segment of degree `2m + 1` from rest to a speed `V` over `V T/2` has
    /// the velocity `V σ(τ)`, with `σ` the smoothstep of degree `2m − 1`
    /// (`σ = τ`, `3τ² − 2τ³`, `10τ³ − 15τ⁴ + 6τ⁵`, `35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`),
    /// whose slope peaks are the previous profile's velocity peaks (1, 3/2,
    /// 15/8, 35/16) and whose curvature peaks its acceleration peaks (the
    /// cubic's ramp has none: its acceleration steps, the jerk is an impulse).
    pub fn ramp_peaks(self) -> (f64, f64) {
        match self {
            Profile::Cubic => (1.0, 0.0),
            Profile::Quintic => (Profile::Cubic.peaks().vel, Profile::Cubic.peaks().acc),
            Profile::Septic => (Profile::Quintic.peaks().vel, Profile::Quintic.peaks().acc),
            Profile::Nonic => (Profile::Septic.peaks().vel, Profile::Septic.peaks().acc),
        }
    }

    /// The transition of the acceleration in a jerk-limited ramp
    /// ([`Cruise::rise`]) and the peak of its slope: the smoothstep `τ_s`
    /// whose derivatives `1..m−2` vanish at both ends, so that the move keeps
    /// the profile's smoothness (`τ` for the quintic, `3τ² − 2τ³` for the
    /// septic, `10τ³ − 15τ⁴ + 6τ⁵` for the nonic: slope peaks 1, 3/2, 15/8);
    /// `None` for the cubic, whose acceleration steps anyway.
    pub fn transition(self) -> Option<(f64, &'static [f64])> {
        const LINEAR: [f64; 2] = [0.0, 1.0];
        match self {
            Profile::Cubic => None,
            Profile::Quintic => Some((1.0, &LINEAR)),
            Profile::Septic => Some((Profile::Cubic.peaks().vel, &CUBIC_S)),
            Profile::Nonic => Some((Profile::Quintic.peaks().vel, &QUINTIC_S)),
        }
    }

    /// Largest `c` such that a segment of this profile with slope `k > 0`
    /// and end velocities `v0, v1 ∈ [0, c·k]` is monotone (never overshoots
    /// its end points). For the cubic this is Fritsch and Carlson's 3; for the
    /// others it was found the same way (the derivative is linear in
    /// `(v0, v1)`, so it suffices that it is non-negative at the corners of
    /// the square), exactly: 15/7, 35/19, 315/187.
    pub(crate) fn via_limit(self) -> f64 {
        match self {
            Profile::Cubic => 3.0,
            Profile::Quintic => 15.0 / 7.0,
            Profile::Septic => 35.0 / 19.0,
            Profile::Nonic => 315.0 / 187.0,
        }
    }
}

/// Value and first four derivatives of `Σ c_i x^i` (Horner's scheme for the
/// derivatives, as in Numerical Recipes' `ddpoly`). No allocation.
pub(crate) fn poly_derivatives<T>(c: &[T], x: f64) -> [T; 5]
where
    T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>,
{
    // A fixed length lets the compiler unroll the loops (Path::sample
    // spends most of its time here).
    match c.len() {
        4 => horner::<T, 4>(c.first_chunk().expect("length checked"), x),
        6 => horner::<T, 6>(c.first_chunk().expect("length checked"), x),
        8 => horner::<T, 8>(c.first_chunk().expect("length checked"), x),
        10 => horner::<T, 10>(c.first_chunk().expect("length checked"), x),
        _ => horner_dyn(c, x),
    }
}

fn horner<T, const N: usize>(c: &[T; N], x: f64) -> [T; 5]
where
    T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>,
{
    horner_dyn(c, x)
}

#[inline(always)]
fn horner_dyn<T>(c: &[T], x: f64) -> [T; 5]
where
    T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>,
{
    let n = c.len() - 1;
    let zero = c[0] * 0.0;
    let mut d = [zero; 5];
    d[0] = c[n];
    for i in (0..n).rev() {
        // With d[1..] starting at zero, updating all four higher terms
        // every step gives the same result as ddpoly's min(4, n − i) bound.
        for j in (1..5).rev() {
            d[j] = d[j] * x + d[j - 1];
        }
        d[0] = d[0] * x + c[i];
    }
    // d[j] holds p^(j)(x) / j!.
    d[2] = d[2] * 2.0;
    d[3] = d[3] * 6.0;
    d[4] = d[4] * 24.0;
    d
}

/// Kinematic limits on the magnitude of the reference's velocity,
/// acceleration and jerk: the config's (`[limits]`), one type for the file
/// and the planner. A limit of `+inf` means none (a jerk limit is
/// `+inf` for a profile whose jerk is not bounded). For the cubic `j_max`
/// bounds the constant jerk `12 D/T³` inside the move; the Dirac impulses
/// at its ends cannot be bounded by any duration.
pub use crate::config::Limits;

/// A sample that exceeds a [`Limits`] bound.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{quantity} {value:.6} exceeds {field} = {limit}")]
pub struct LimitViolation {
    /// `velocity`, `acceleration` or `jerk`.
    pub quantity: &'static str,
    /// `v_max`, `a_max` or `j_max`.
    pub field: &'static str,
    /// The sample's magnitude.
    pub value: f64,
    /// The limit.
    pub limit: f64,
}

impl Limits {
    /// Checks that every limit is positive (NaN, zero and negative are
    /// refused; `+inf` is accepted as "no limit").
    pub fn validate(&self) -> Result<(), PlanError> {
        let check = |field: &'static str, value: f64| {
            if value > 0.0 {
                Ok(())
            } else {
                Err(PlanError::Limit { field, value })
            }
        };
        check("v_max", self.v_max)?;
        check("a_max", self.a_max)?;
        check("j_max", self.j_max)?;
        Ok(())
    }

    /// Whether a sample keeps within the limits, with a relative margin of
    /// 1e-9 so that a move of exactly [`min_duration`] passes.
    pub fn admits(&self, s: &RefSample) -> Result<(), LimitViolation> {
        let tol = 1.0 + 1e-9;
        let test = |quantity, field, value: f64, limit: f64| {
            if value <= limit * tol {
                Ok(())
            } else {
                Err(LimitViolation {
                    quantity,
                    field,
                    value,
                    limit,
                })
            }
        };
        test("velocity", "v_max", s.vel.norm(), self.v_max)?;
        test("acceleration", "a_max", s.acc.norm(), self.a_max)?;
        if self.j_max.is_finite() {
            test("jerk", "j_max", s.jerk.norm(), self.j_max)?;
        }
        Ok(())
    }
}

/// Shortest duration of a rest-to-rest move over `distance` (m; its sign is
/// ignored) with `profile` that keeps within `limits`:
///
/// `T = max(σ_v D / v_max, √(σ_a D / a_max), ∛(σ_j D / j_max))`
///
/// with `σ` the profile's [`Peaks`], so the binding limit is met exactly
/// (peak |v| = σ_v D/T etc.). Zero for zero distance. The limits apply to the
/// norm of the 3-D vectors, since a straight move scales one direction.
///
/// Errors: non-finite `distance`, or a limit that is not positive.
pub fn min_duration(distance: f64, profile: Profile, limits: &Limits) -> Result<f64, PlanError> {
    let d = finite(|| "distance".into(), distance)?.abs();
    limits.validate()?;
    let pk = profile.peaks();
    let mut t = (pk.vel * d / limits.v_max).max((pk.acc * d / limits.a_max).sqrt());
    if limits.j_max.is_finite() {
        t = t.max((pk.jerk * d / limits.j_max).cbrt());
    }
    Ok(t)
}

/// How a leg between rests speeds up to its cruise speed and slows down
/// again, in fractions of the leg's duration (so a time-scaled leg keeps its
/// shape): built by [`super::Path::with_cruise`], chosen by
/// [`cruise_duration`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cruise {
    /// Fraction of the leg spent speeding up (and again slowing down), in
    /// `(0, ½]` (½: the leg never cruises).
    pub ramp: f64,
    /// `None`: each ramp is one Hermite segment of the profile (its velocity
    /// the profile's smoothstep ramp, [`Profile::ramp_peaks`]). `Some(ρ)`:
    /// a jerk-limited ramp (an S-curve), the acceleration rising along the
    /// profile's transition ([`Profile::transition`]) for `ρ T`, holding,
    /// and falling for `ρ T` (`0 ≤ 2ρ ≤ ramp`).
    pub rise: Option<f64>,
}

/// The shortest rest-to-rest move over `distance` (m; sign ignored) with a
/// cruise phase, within `limits`: its duration `T` and shape ([`Cruise`]).
///
/// The move speeds up in `T_a` to a speed `V`, cruises, and slows down the
/// same way; a ramp covers `V T_a / 2`. Two ramps are weighed and the
/// shorter move is taken:
///
/// - the profile's Hermite segment from rest to `V`, velocity `V σ(t/T_a)`
///   ([`Profile::ramp_peaks`] `c_a`, `c_j`): acceleration peak `c_a V/T_a`,
///   jerk peak `c_j V/T_a²`, so `T_a(V) = max(c_a V/a_max, √(c_j V/j_max))`;
/// - with a jerk limit (and a profile above the cubic), the S-curve: the
///   acceleration rises along the profile's transition `τ_s`
///   ([`Profile::transition`], slope peak `c`) to `A` in `T_r = c A/j_max`,
///   holds, and falls back: `T_a = V/a_max + c a_max/j_max` where
///   `V ≥ c a_max²/j_max`, else (never reaching `a_max`) `T_a = 2√(c V/j_max)`.
///
/// Where the distance allows a ramp to `v_max` and back
/// (`D ≥ v_max T_a(v_max)`), `V = v_max` and `T = D/V + T_a`; otherwise the
/// move never cruises (`ramp = ½`) and `V` solves `V T_a(V) = D`,
/// `T = 2D/V`. Never longer than the polynomial's [`min_duration`]: the
/// nonic needs `√(9.37 D/a_max)` or `2.46 D/v_max`, its Hermite cruise
/// `√(8.75 D/a_max)` or `D/v_max + 2.19 v_max/a_max`. Zero distance gives
/// `(0, ramp ½)`.
///
/// Errors: non-finite `distance`, or a limit that is not positive.
pub fn cruise_duration(
    distance: f64,
    profile: Profile,
    limits: &Limits,
) -> Result<(f64, Cruise), PlanError> {
    let d = finite(|| "distance".into(), distance)?.abs();
    limits.validate()?;
    let (vm, am) = (limits.v_max, limits.a_max);
    if d == 0.0 {
        let rise = None;
        return Ok((0.0, Cruise { ramp: 0.5, rise }));
    }
    // (T, ramp fraction) of a move whose ramp to a speed V takes `ta(V)`,
    // with `v_short` the speed a move too short to cruise peaks at (it
    // solves V ta(V) = D).
    let mv = |ta: &dyn Fn(f64) -> f64, v_short: f64| {
        let full = ta(vm);
        if d >= vm * full {
            let t = d / vm + full;
            (t, full / t)
        } else {
            (2.0 * d / v_short, 0.5)
        }
    };
    let (ca, cj) = profile.ramp_peaks();
    let jerk = Some(limits.j_max).filter(|j| j.is_finite() && cj > 0.0);
    let hermite_ta = |v: f64| {
        let ta = ca * v / am;
        jerk.map_or(ta, |j| ta.max((cj * v / j).sqrt()))
    };
    let mut v_h = (d * am / ca).sqrt();
    if let Some(j) = jerk {
        v_h = v_h.min((d * d * j / cj).cbrt());
    }
    let (t_h, ramp_h) = mv(&hermite_ta, v_h);
    let hermite = (
        t_h,
        Cruise {
            ramp: ramp_h,
            rise: None,
        },
    );
    let Some(((c, _), j)) = profile.transition().zip(jerk) else {
        return Ok(hermite);
    };
    // S-curve: A = a_max with a hold where V ≥ c a²/j.
    let tr_full = c * am / j;
    let s_ta = |v: f64| {
        if v >= am * tr_full {
            v / am + tr_full
        } else {
            2.0 * (c * v / j).sqrt()
        }
    };
    let s_tr = |v: f64, ta: f64| if v >= am * tr_full { tr_full } else { ta / 2.0 };
    let b = tr_full;
    let v_hold = 0.5 * am * (-b + (b * b + 4.0 * d / am).sqrt());
    let v_s = if v_hold >= am * tr_full {
        v_hold
    } else {
        (d * d * j / (4.0 * c)).cbrt()
    };
    let (t_s, ramp_s) = mv(&s_ta, v_s);
    let v = if ramp_s < 0.5 { vm } else { v_s };
    let rise = s_tr(v, ramp_s * t_s) / t_s;
    if t_s < t_h {
        Ok((
            t_s,
            Cruise {
                ramp: ramp_s,
                rise: Some(rise),
            },
        ))
    } else {
        Ok(hermite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Path, Reference};
    use nalgebra::Vector3;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    fn assert_shape(p: Profile, tau: f64, want: [f64; 5]) {
        let got = p.shape(tau);
        for k in 0..5 {
            assert!(
                close(got[k], want[k], 1e-12),
                "{p:?} s^({k})({tau}) = {} want {}",
                got[k],
                want[k]
            );
        }
    }

    #[test]
    fn boundary_and_midpoint_values_hand_derived() {
        use Profile::*;
        // Cubic: s' = 6τ(1−τ), s'' = 6 − 12τ, s''' = −12.
        assert_shape(Cubic, 0.0, [0.0, 0.0, 6.0, -12.0, 0.0]);
        assert_shape(Cubic, 0.5, [0.5, 1.5, 0.0, -12.0, 0.0]);
        assert_shape(Cubic, 1.0, [1.0, 0.0, -6.0, -12.0, 0.0]);
        // Quintic: s' = 30τ²(1−τ)², s''' = 60 − 360τ + 360τ², s'''' = 720τ − 360.
        assert_shape(Quintic, 0.0, [0.0, 0.0, 0.0, 60.0, -360.0]);
        assert_shape(Quintic, 0.5, [0.5, 1.875, 0.0, -30.0, 0.0]);
        assert_shape(Quintic, 1.0, [1.0, 0.0, 0.0, 60.0, 360.0]);
        // Septic (u = τ − ½, w = ¼ − u²): s' = 140w³, s''' = −840w(w − 4u²),
        // s'''' = 840u(3 − 20u²).
        assert_shape(Septic, 0.0, [0.0, 0.0, 0.0, 0.0, 840.0]);
        assert_shape(Septic, 0.5, [0.5, 2.1875, 0.0, -52.5, 0.0]);
        assert_shape(Septic, 1.0, [1.0, 0.0, 0.0, 0.0, -840.0]);
        // Nonic: s' = 630w⁴, s''' = −5040w²(¼ − 7u²), s'''' = 10080uw(9/4 − 21u²).
        assert_shape(Nonic, 0.0, [0.0; 5]);
        assert_shape(Nonic, 0.5, [0.5, 630.0 / 256.0, 0.0, -78.75, 0.0]);
        assert_shape(Nonic, 1.0, [1.0, 0.0, 0.0, 0.0, 0.0]);
        // Outside [0, 1]: at rest.
        assert_eq!(Septic.shape(-0.1), [0.0; 5]);
        assert_eq!(Septic.shape(1.1), [1.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn hermite_bases_meet_their_end_conditions() {
        for p in Profile::ALL {
            let m = (p.degree() - 1) / 2;
            let (s, h0, h1) = p.basis();
            for (name, c, at0, at1) in [
                ("s", s, [0.0, 0.0], [1.0, 0.0]),
                ("h0", h0, [0.0, 1.0], [0.0, 0.0]),
                ("h1", h1, [0.0, 0.0], [0.0, 1.0]),
            ] {
                let d0 = poly_derivatives(c, 0.0);
                let d1 = poly_derivatives(c, 1.0);
                assert!(
                    close(d0[0], at0[0], 1e-12) && close(d0[1], at0[1], 1e-12),
                    "{p:?} {name}"
                );
                assert!(
                    close(d1[0], at1[0], 1e-12) && close(d1[1], at1[1], 1e-12),
                    "{p:?} {name}"
                );
                for k in 2..=m.min(4) {
                    assert!(
                        d0[k].abs() < 1e-9 && d1[k].abs() < 1e-9,
                        "{p:?} {name} k={k}"
                    );
                }
            }
        }
    }

    #[test]
    fn peaks_match_closed_forms_and_dense_sampling() {
        // Closed forms of the irrational peaks.
        let n = Profile::Nonic.peaks();
        let snap = (2_099_520.0 / 7.0 + 559_872.0 * 30f64.sqrt() / 35.0).sqrt();
        assert!(close(n.snap, snap, 1e-15));
        assert!(close(
            Profile::Quintic.peaks().acc,
            5.773_502_691_896_258,
            1e-15
        ));
        assert!(close(
            Profile::Septic.peaks().acc,
            7.513_188_404_399_293,
            1e-15
        ));
        assert!(close(n.acc, 9.371_976_218_494_104, 1e-15));
        // The peaks are attained where the doc says.
        let u = ((15.0 - 2.0 * 30f64.sqrt()) / 140.0).sqrt();
        assert!(close(Profile::Nonic.shape(0.5 - u)[4].abs(), snap, 1e-12));
        assert!(close(
            Profile::Septic.shape(0.5 - 1.0 / 20f64.sqrt())[2],
            84.0 * 5f64.sqrt() / 25.0,
            1e-12
        ));
        assert!(close(
            Profile::Nonic.shape(0.5 - 1.0 / 28f64.sqrt())[2],
            1215.0 * 7f64.sqrt() / 343.0,
            1e-12
        ));
        assert!(close(
            Profile::Quintic.shape(0.5 - 3f64.sqrt() / 6.0)[2],
            10.0 / 3f64.sqrt(),
            1e-12
        ));
        // Dense sampling never exceeds them and comes within 1e-6 of them.
        for p in Profile::ALL {
            let pk = p.peaks();
            let want = [pk.vel, pk.acc, pk.jerk, pk.snap];
            let mut got = [0.0f64; 4];
            let n = 200_000;
            for i in 0..=n {
                let d = p.shape(i as f64 / n as f64);
                for k in 0..4 {
                    got[k] = got[k].max(d[k + 1].abs());
                }
            }
            for k in 0..4 {
                assert!(
                    got[k] <= want[k] * (1.0 + 1e-12),
                    "{p:?} k={}: {} > {}",
                    k + 1,
                    got[k],
                    want[k]
                );
                assert!(
                    got[k] >= want[k] * (1.0 - 1e-6) - 1e-12,
                    "{p:?} k={}: {} < {}",
                    k + 1,
                    got[k],
                    want[k]
                );
            }
        }
    }

    #[test]
    fn cubic_move_peaks_are_1_5_d_over_t_and_6_d_over_t2() {
        // The `headline` move: 0.4 m along +x in 5 s.
        let (d, t) = (0.4, 5.0);
        let p0 = Vector3::new(0.0, 0.0, 0.7);
        let path =
            Path::rest_to_rest(p0, p0 + Vector3::new(d, 0.0, 0.0), t, Profile::Cubic).unwrap();
        let mid = path.sample(t / 2.0);
        assert!(close(mid.vel.x, 1.5 * d / t, 1e-14)); // 0.12 m/s
        assert!(close(mid.vel.x, 0.12, 1e-14));
        assert!(close(path.sample(0.0).acc.x, 6.0 * d / (t * t), 1e-14)); // 0.096 m/s²
        assert!(close(path.sample(t).acc.x, -0.096, 1e-14));
        assert!(close(mid.pos.x, 0.2, 1e-14));
        // Septic and nonic: 35/16 and 315/128 D/T at the middle, and the
        // peak accelerations where derived.
        let s = Path::rest_to_rest(p0, p0 + Vector3::new(d, 0.0, 0.0), t, Profile::Septic).unwrap();
        assert!(close(s.sample(t / 2.0).vel.x, 35.0 / 16.0 * d / t, 1e-14));
        let ts = t * (0.5 - 1.0 / 20f64.sqrt());
        assert!(close(
            s.sample(ts).acc.x,
            84.0 * 5f64.sqrt() / 25.0 * d / (t * t),
            1e-12
        ));
        let n = Path::rest_to_rest(p0, p0 + Vector3::new(d, 0.0, 0.0), t, Profile::Nonic).unwrap();
        assert!(close(n.sample(t / 2.0).vel.x, 315.0 / 128.0 * d / t, 1e-14));
        assert!(close(
            n.sample(t / 2.0).jerk.x,
            -78.75 * d / t.powi(3),
            1e-12
        ));
    }

    #[test]
    fn min_duration_meets_the_binding_limit_exactly() {
        let d = 0.4;
        // Velocity binds: T = 1.5·0.4/0.2 = 3 s (acc would need √4.8 = 2.19 s).
        let l = Limits {
            v_max: 0.2,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let t = min_duration(d, Profile::Cubic, &l).unwrap();
        assert!(close(t, 3.0, 1e-15));
        // Acceleration binds: a_max = 0.1 → T = √(6·0.4/0.1) = √24.
        let l2 = Limits { a_max: 0.1, ..l };
        let t2 = min_duration(d, Profile::Cubic, &l2).unwrap();
        assert!(close(t2, 24f64.sqrt(), 1e-15));
        // Jerk binds for the quintic: ∛(60·0.4/0.2) = ∛120.
        let l3 = Limits {
            v_max: 10.0,
            a_max: 10.0,
            j_max: 0.2,
            ..Limits::BUILT_IN
        };
        let t3 = min_duration(d, Profile::Quintic, &l3).unwrap();
        assert!(close(t3, 120f64.cbrt(), 1e-15));
        // Check on the moves themselves, for every profile and limit set: the
        // binding quantity's sampled peak equals its limit, none exceeds its own.
        for p in Profile::ALL {
            for lim in [l, l2, l3] {
                let t = min_duration(d, p, &lim).unwrap();
                let a = Vector3::new(0.1, 0.2, 0.8);
                let dir = Vector3::new(1.0, 2.0, -2.0) / 3.0;
                let path = Path::rest_to_rest(a, a + d * dir, t, p).unwrap();
                let pk = p.peaks();
                let peak = [
                    pk.vel * d / t,
                    pk.acc * d / (t * t),
                    pk.jerk * d / t.powi(3),
                ];
                let lims = [lim.v_max, lim.a_max, lim.j_max];
                let binding = (0..3).filter(|&k| close(peak[k], lims[k], 1e-12)).count();
                assert!(binding >= 1, "{p:?} {lim:?}: peaks {peak:?}");
                for k in 0..3 {
                    assert!(peak[k] <= lims[k] * (1.0 + 1e-12));
                }
                // Sampled at 1e-4 T, the move stays within the limits.
                let step = t * 1e-4;
                crate::trajectory::check_path(&path, step, |_, s| lim.admits(s)).unwrap();
            }
        }
        assert_eq!(min_duration(0.0, Profile::Nonic, &l).unwrap(), 0.0);
        assert!(close(
            min_duration(-0.4, Profile::Cubic, &l).unwrap(),
            3.0,
            1e-15
        ));
        let none = Limits {
            v_max: f64::INFINITY,
            a_max: f64::INFINITY,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        assert_eq!(min_duration(1.0, Profile::Cubic, &none).unwrap(), 0.0);
    }

    #[test]
    fn bad_limits_and_distance_are_named() {
        let l = Limits {
            v_max: 0.2,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let e = min_duration(0.1, Profile::Cubic, &Limits { v_max: 0.0, ..l }).unwrap_err();
        assert_eq!(
            e,
            PlanError::Limit {
                field: "v_max",
                value: 0.0
            }
        );
        assert!(e.to_string().contains("v_max"));
        let e = min_duration(0.1, Profile::Cubic, &Limits { a_max: -1.0, ..l }).unwrap_err();
        assert!(e.to_string().contains("a_max"), "{e}");
        let e = min_duration(
            0.1,
            Profile::Cubic,
            &Limits {
                j_max: f64::NAN,
                ..l
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("j_max"), "{e}");
        let e = min_duration(f64::INFINITY, Profile::Cubic, &l).unwrap_err();
        assert_eq!(e.to_string(), "distance is not finite");
    }

    #[test]
    fn limits_admit_and_refuse() {
        let l = Limits {
            v_max: 0.2,
            a_max: 0.5,
            j_max: 2.0,
            ..Limits::BUILT_IN
        };
        let mut s = RefSample::rest(Vector3::zeros());
        s.vel = Vector3::new(0.12, 0.16, 0.0); // |v| = 0.2
        assert!(l.admits(&s).is_ok());
        s.vel *= 1.001;
        let e = l.admits(&s).unwrap_err();
        assert_eq!(e.field, "v_max");
        assert!(close(e.value, 0.2002, 1e-12));
        s.vel = Vector3::zeros();
        s.jerk = Vector3::new(0.0, 0.0, -3.0);
        assert_eq!(l.admits(&s).unwrap_err().field, "j_max");
    }

    #[test]
    fn profile_names_in_json() {
        assert_eq!(
            serde_json::to_string(&Profile::Septic).unwrap(),
            "\"septic\""
        );
        let p: Profile = serde_json::from_str("\"cubic\"").unwrap();
        assert_eq!(p, Profile::Cubic);
    }
}
