//! The shortest duration that passes a caller's feasibility test (cable
//! forces within limits, the wrench-feasible workspace, …) on a dense
//! sampling of the path: what the planner uses when a goal leaves its
//! `duration` out (docs/api.md, `POST /api/goals`).
//!
//! Feasibility need not be monotone in the duration (a slower move is
//! usually easier, but a constraint on, say, a resonance need not be), so
//! the search is a scan and a bisection: from the kinematic minimum `T0`
//! the duration grows geometrically (`× growth`) until a duration passes,
//! then the interval between it and the last failing one is bisected to
//! `tol`. The answer always passed the test itself and lies within `tol` of
//! a duration that failed; a feasible island narrower than one scan step
//! below the answer can be missed, never an infeasible answer returned.

use super::{
    check_path, cruise_duration, finite_vec, min_duration, CheckError, Limits, Path, PlanError,
    Profile, RefSample, Reference, TimedLeg, ViaVelocity,
};
use nalgebra::Vector3;

/// Parameters of the duration search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchOptions {
    /// Bisection tolerance on the duration (s, > 0). Default 1 ms.
    pub tol: f64,
    /// Largest sampling step of the feasibility check (s, > 0); a path is
    /// sampled at least 100 times. Default 1 ms, the control period.
    pub step: f64,
    /// Scan growth factor (> 1). Default 1.25.
    pub growth: f64,
    /// Longest duration tried (s); beyond it the search fails with
    /// [`PlanError::NoFeasibleDuration`]. Default 60 s.
    pub max_duration: f64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            tol: 1e-3,
            step: 1e-3,
            growth: 1.25,
            max_duration: 60.0,
        }
    }
}

impl SearchOptions {
    fn validate(&self) -> Result<(), PlanError> {
        let bad = |field: &str, value: f64, expected| PlanError::OutOfRange {
            field: field.into(),
            value,
            expected,
        };
        if !(self.tol > 0.0 && self.tol.is_finite()) {
            return Err(bad("tol", self.tol, "a positive finite tolerance (s)"));
        }
        if !(self.step > 0.0 && self.step.is_finite()) {
            return Err(bad("step", self.step, "a positive finite step (s)"));
        }
        if !(self.growth > 1.0 && self.growth.is_finite()) {
            return Err(bad("growth", self.growth, "a finite factor > 1"));
        }
        if !(self.max_duration > 0.0 && self.max_duration.is_finite()) {
            return Err(bad(
                "max_duration",
                self.max_duration,
                "a positive finite duration (s)",
            ));
        }
        Ok(())
    }

    /// The sampling step for a path of `duration`: `step`, or finer so the
    /// path gets at least 100 samples.
    fn step_for(&self, duration: f64) -> f64 {
        self.step.min(duration / 100.0).max(f64::MIN_POSITIVE)
    }
}

/// Scan-then-bisect search (see the module doc) for the smallest duration
/// `T ≥ t_min` (`t_min ≥ 0`; zero starts at `tol`) with `ok(T)`, up to
/// `opts.max_duration`.
///
/// Errors: bad options, non-finite or negative `t_min`, or
/// [`PlanError::NoFeasibleDuration`] when nothing up to the maximum passes
/// (also when `t_min` itself exceeds it).
pub fn search_duration(
    t_min: f64,
    opts: &SearchOptions,
    mut ok: impl FnMut(f64) -> bool,
) -> Result<f64, PlanError> {
    opts.validate()?;
    if !(t_min >= 0.0 && t_min.is_finite()) {
        return Err(PlanError::OutOfRange {
            field: "t_min".into(),
            value: t_min,
            expected: "a finite duration ≥ 0",
        });
    }
    let start = if t_min > 0.0 { t_min } else { opts.tol };
    let fail = PlanError::NoFeasibleDuration {
        min: start,
        max: opts.max_duration,
    };
    if start > opts.max_duration {
        return Err(fail);
    }
    if ok(start) {
        return Ok(start);
    }
    let mut lo = start;
    loop {
        let mut hi = (lo * opts.growth).min(opts.max_duration);
        if ok(hi) {
            while hi - lo > opts.tol {
                let mid = 0.5 * (lo + hi);
                if ok(mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return Ok(hi);
        }
        if hi >= opts.max_duration {
            return Err(fail);
        }
        lo = hi;
    }
}

/// Shortest duration of a rest-to-rest move `p0 → p1` with `profile` that
/// keeps within `limits` and for which `feasible` holds at every sample
/// (every `opts.step` s, at least 100 per move, ends included).
///
/// Starts at [`min_duration`] and searches upwards by [`search_duration`].
/// A zero-length move returns 0 if `feasible` holds at rest at `p0`.
///
/// Errors: non-finite `p0`/`p1`, bad limits or options,
/// [`PlanError::NoFeasibleDuration`] when no duration up to
/// `opts.max_duration` passes.
pub fn min_duration_feasible(
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    profile: Profile,
    limits: &Limits,
    mut feasible: impl FnMut(&RefSample) -> bool,
    opts: &SearchOptions,
) -> Result<f64, PlanError> {
    finite_vec(|| "p0".into(), &p0)?;
    finite_vec(|| "p1".into(), &p1)?;
    opts.validate()?;
    let t0 = min_duration((p1 - p0).norm(), profile, limits)?;
    if p1 == p0 {
        return if feasible(&RefSample::rest(p0)) {
            Ok(0.0)
        } else {
            Err(PlanError::NoFeasibleDuration { min: 0.0, max: 0.0 })
        };
    }
    search_duration(t0, opts, |t| match Path::rest_to_rest(p0, p1, t, profile) {
        Ok(path) => check_path(&path, opts.step_for(t), |_, s| {
            if feasible(s) {
                Ok(())
            } else {
                Err(())
            }
        })
        .is_ok(),
        Err(_) => false,
    })
}

/// One leg of [`plan_path`]: a target and, optionally, the leg's duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Where the leg ends (m).
    pub target: Vector3<f64>,
    /// The leg's duration (s), or `None` for the planner to choose.
    pub duration: Option<f64>,
}

/// A path through `legs` (docs/api.md's `waypoints`, durations optional) that
/// keeps within `limits` and passes `feasible` at every sample.
///
/// Legs with a duration keep it, and only `feasible` binds them (the caller
/// chose that pace); `limits` bind the others, which get `λ · T_i`, with `T_i`
/// the shortest duration of the leg alone: where it starts and ends at rest
/// ([`Path::rests`]) the [`cruise_duration`] (it speeds up, cruises at
/// `v_max` where the distance allows, and slows down; its [`super::Cruise`]
/// shape, fractions of the leg, kept as `λ` scales it), elsewhere the polynomial's [`min_duration`] (a
/// zero-length leg counts `opts.tol`), and one common factor `λ` searched by [`search_duration`]
/// over the free legs' total. With via-point velocities a leg's peaks differ
/// from the rest-to-rest ones (lower on a straight run, higher at a sharp
/// change of slope), so the search starts below `λ = 1`, at the bound
/// `λ ≥ D_i / (v_max T_i)` (no leg is faster on average than `v_max`), and
/// runs even without a `feasible` test. If no leg is free, the path is
/// checked once.
///
/// Errors: those of [`Path::new`] (the field names are
/// `waypoints[i].target` / `.duration`), bad limits or options,
/// [`PlanError::Infeasible`] when the given durations fail the check,
/// [`PlanError::NoFeasibleDuration`] when no `λ` up to the one that makes
/// the free legs last `opts.max_duration` in total works.
pub fn plan_path(
    start: Vector3<f64>,
    legs: &[Leg],
    profile: Profile,
    via: ViaVelocity,
    limits: &Limits,
    mut feasible: impl FnMut(&RefSample) -> bool,
    opts: &SearchOptions,
) -> Result<Path, PlanError> {
    opts.validate()?;
    limits.validate()?;
    finite_vec(|| "start".into(), &start)?;
    if legs.is_empty() {
        return Err(PlanError::EmptyWaypoints);
    }
    // Base durations: given ones as they are, free ones at their kinematic minimum.
    for (i, leg) in legs.iter().enumerate() {
        finite_vec(|| format!("waypoints[{i}].target"), &leg.target)?;
    }
    let rests = Path::rests(start, legs.iter().map(|l| l.target), via);
    let mut base = Vec::with_capacity(legs.len());
    let mut cruise = vec![None; legs.len()];
    let mut free_total = 0.0;
    let mut lambda_lo: f64 = 0.0;
    let mut prev = start;
    for (i, leg) in legs.iter().enumerate() {
        let t = match leg.duration {
            Some(d) => d,
            None => {
                let d = (leg.target - prev).norm();
                let t = if rests[i] && rests[i + 1] && d > 0.0 {
                    let (t, shape) = cruise_duration(d, profile, limits)?;
                    cruise[i] = Some(shape);
                    t
                } else {
                    min_duration(d, profile, limits)?
                }
                .max(opts.tol);
                free_total += t;
                lambda_lo = lambda_lo.max(d / limits.v_max / t);
                t
            }
        };
        base.push(t);
        prev = leg.target;
    }
    let build = |lambda: f64| -> Result<Path, PlanError> {
        let w: Vec<TimedLeg> = legs
            .iter()
            .zip(&base)
            .map(|(leg, &t)| TimedLeg {
                target: leg.target,
                duration: if leg.duration.is_some() {
                    t
                } else {
                    lambda * t
                },
            })
            .collect();
        Path::with_cruise(start, &w, profile, via, &cruise)
    };
    // The kinematic limits bind the legs the planner times (between their
    // knots); a leg with a given duration is the caller's pace and passes
    // `feasible` only.
    let mut check = |path: &Path| {
        let knots = path.knots();
        let windows: Vec<(f64, f64)> = legs
            .iter()
            .zip(knots.iter().zip(knots.iter().skip(1)))
            .filter(|(leg, _)| leg.duration.is_none())
            .map(|(_, (a, b))| (a.time, b.time))
            .collect();
        check_path(path, opts.step_for(path.duration()), |t, s| {
            let limited = windows.iter().any(|&(a, b)| t >= a && t <= b);
            if (!limited || limits.admits(s).is_ok()) && feasible(s) {
                Ok(())
            } else {
                Err(())
            }
        })
    };
    if free_total == 0.0 {
        let path = build(1.0)?;
        return match check(&path) {
            Ok(()) => Ok(path),
            Err(CheckError::Failed { time, .. }) => Err(PlanError::Infeasible { time }),
            Err(CheckError::Step(e)) => Err(e),
        };
    }
    // Validate the given durations once (the search below only sees bools).
    build(1.0)?;
    let lambda_lo = if lambda_lo > 0.0 {
        lambda_lo.min(1.0)
    } else {
        1.0
    };
    let total = search_duration(lambda_lo * free_total, opts, |f| {
        match build(f / free_total) {
            Ok(path) => check(&path).is_ok(),
            Err(_) => false,
        }
    })?;
    build(total / free_total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x(v: f64) -> Vector3<f64> {
        Vector3::new(v, 0.0, 0.7)
    }

    const LIM: Limits = Limits {
        v_max: 1.0,
        a_max: 1.0,
        j_max: f64::INFINITY,
        ..Limits::BUILT_IN
    };

    #[test]
    fn kinematic_minimum_is_returned_when_feasible() {
        // 0.4 m cubic with v_max = a_max = 1: T0 = max(0.6, √2.4) = √2.4 s.
        let t = min_duration_feasible(
            x(0.0),
            x(0.4),
            Profile::Cubic,
            &LIM,
            |_| true,
            &SearchOptions::default(),
        )
        .unwrap();
        assert_eq!(t, 2.4f64.sqrt());
    }

    #[test]
    fn a_speed_test_the_limits_do_not_know_is_met_to_tol() {
        // Feasible iff |v| ≤ 0.1 m/s: a cubic 0.4 m move needs
        // 1.5·0.4/T ≤ 0.1, T ≥ 6 s; a septic 35/16·0.4/0.1 = 8.75 s.
        let opts = SearchOptions::default();
        for (profile, want) in [(Profile::Cubic, 6.0), (Profile::Septic, 8.75)] {
            let mut calls = 0;
            let t = min_duration_feasible(
                x(0.0),
                x(0.4),
                profile,
                &LIM,
                |s| {
                    calls += 1;
                    s.vel.norm() <= 0.1
                },
                &opts,
            )
            .unwrap();
            // Passed, within tol of a failure: T ∈ [6, 6 + tol] (the peak is
            // sampled at 1 ms, so a hair below 6 can pass: (π·1ms/T)² effect).
            assert!(t >= want - 1e-6 && t <= want + opts.tol, "{profile:?}: {t}");
            let path = Path::rest_to_rest(x(0.0), x(0.4), t, profile).unwrap();
            assert!(check_path(&path, 1e-3, |_, s| if s.vel.norm() <= 0.1 {
                Ok(())
            } else {
                Err(())
            })
            .is_ok());
            assert!(calls > 0);
        }
    }

    #[test]
    fn non_monotone_test_returns_a_passing_duration() {
        // Feasible iff the peak speed is ≤ 0.1 or in [0.3, 0.35] m/s: for a
        // cubic 0.4 m move the passing durations are T ∈ [1.714, 2] ∪ [6, ∞).
        // From T0 = √2.4 = 1.549 the scan (×1.25) reaches 1.936 first, which
        // passes: the bisection then finds the island's lower end 1.714.
        let peak = std::cell::Cell::new(0.0f64);
        let opts = SearchOptions::default();
        let t = search_duration(2.4f64.sqrt(), &opts, |t| {
            peak.set(1.5 * 0.4 / t);
            let p = peak.get();
            p <= 0.1 || (0.3..=0.35).contains(&p)
        })
        .unwrap();
        assert!((t - 0.6 / 0.35).abs() <= opts.tol, "{t}");
        // The answer passes; a duration within tol below it fails.
        let v = 0.6 / t;
        assert!((0.3..=0.35).contains(&v));
        assert!(0.6 / (t - opts.tol) > 0.35);
    }

    #[test]
    fn errors() {
        let opts = SearchOptions::default();
        // Never feasible: fails at the stated maximum.
        let e = min_duration_feasible(x(0.0), x(0.4), Profile::Cubic, &LIM, |_| false, &opts)
            .unwrap_err();
        assert_eq!(
            e,
            PlanError::NoFeasibleDuration {
                min: 2.4f64.sqrt(),
                max: 60.0
            }
        );
        assert!(e.to_string().contains("[1.5492, 60.0000] s"), "{e}");
        // Zero-length moves: 0 s if the point itself is feasible.
        assert_eq!(
            min_duration_feasible(x(0.2), x(0.2), Profile::Cubic, &LIM, |_| true, &opts),
            Ok(0.0)
        );
        assert!(
            min_duration_feasible(x(0.2), x(0.2), Profile::Cubic, &LIM, |_| false, &opts).is_err()
        );
        // Kinematic minimum beyond the maximum.
        let slow = Limits {
            v_max: 0.001,
            ..LIM
        };
        assert!(matches!(
            min_duration_feasible(x(0.0), x(0.4), Profile::Cubic, &slow, |_| true, &opts),
            Err(PlanError::NoFeasibleDuration { .. })
        ));
        let e = min_duration_feasible(x(0.0), x(f64::NAN), Profile::Cubic, &LIM, |_| true, &opts)
            .unwrap_err();
        assert_eq!(e.to_string(), "p1 is not finite");
        let e = min_duration_feasible(
            x(0.0),
            x(0.4),
            Profile::Cubic,
            &Limits { a_max: 0.0, ..LIM },
            |_| true,
            &opts,
        )
        .unwrap_err();
        assert!(e.to_string().contains("a_max"));
        let bad = SearchOptions {
            growth: 1.0,
            ..opts
        };
        let e = search_duration(1.0, &bad, |_| true).unwrap_err();
        assert!(e.to_string().starts_with("growth = 1"), "{e}");
    }

    /// A free leg between rests (a pick-and-place stage) gets the cruise
    /// move: its kinematic minimum (to the search's tolerance), 2.69 s for
    /// 0.4 m at v_max = 0.25, a_max = 0.5 (1.6 s cruising and the nonic ramp
    /// 35/16 · 0.25/0.5 s), not the nonic polynomial's 3.94 s;
    /// a force test that caps the acceleration at 0.25 m/s² slows it down
    /// until it passes, to the search's tolerance.
    #[test]
    fn plan_path_gives_a_leg_between_rests_a_cruise_phase() {
        let lim = Limits {
            v_max: 0.25,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let leg = [Leg {
            target: x(0.4),
            duration: None,
        }];
        let opts = SearchOptions::default();
        let plan = |ok: &dyn Fn(&RefSample) -> bool| {
            plan_path(
                x(0.0),
                &leg,
                Profile::Nonic,
                ViaVelocity::Spong,
                &lim,
                ok,
                &opts,
            )
            .unwrap()
        };
        let p = plan(&|_| true);
        let want = 0.4 / 0.25 + 35.0 / 16.0 * 0.25 / 0.5;
        assert!(
            p.duration() >= want && p.duration() <= want + opts.tol,
            "{}",
            p.duration()
        );
        assert!(p.duration() < min_duration(0.4, Profile::Nonic, &lim).unwrap() - 1.2);
        assert!((p.sample(1.2).vel.x - 0.25).abs() < 1e-3);
        let q = plan(&|s| s.acc.norm() <= 0.25);
        let pk = crate::trajectory::sampled_peaks(&q, 1e-3).unwrap();
        assert!(pk.acc <= 0.25 && q.duration() > want, "{pk:?}");
        let faster = q.time_scaled(1.0 - 2e-3 / q.duration()).unwrap();
        assert!(crate::trajectory::sampled_peaks(&faster, 1e-3).unwrap().acc > 0.25);
    }

    #[test]
    fn plan_path_fills_free_legs_within_limits() {
        // A staircase (every axis moving forward, so the via velocities are
        // not zero), one leg's duration given; cubic, Spong via velocities,
        // v_max = 0.3, a_max = 0.5.
        let lim = Limits {
            v_max: 0.3,
            a_max: 0.5,
            j_max: f64::INFINITY,
            ..Limits::BUILT_IN
        };
        let legs = [
            Leg {
                target: Vector3::new(0.2, 0.1, 0.7),
                duration: None,
            },
            Leg {
                target: Vector3::new(0.3, 0.3, 0.75),
                duration: None,
            },
            Leg {
                target: Vector3::new(0.35, 0.5, 0.8),
                duration: Some(2.0),
            },
            Leg {
                target: Vector3::new(0.5, 0.55, 0.8),
                duration: None,
            },
        ];
        let opts = SearchOptions::default();
        let p = plan_path(
            x(0.0),
            &legs,
            Profile::Cubic,
            ViaVelocity::Spong,
            &lim,
            |_| true,
            &opts,
        )
        .unwrap();
        assert_eq!(p.legs()[2].duration, 2.0);
        // a_max binds (to the search's tolerance), and thanks to the via
        // velocities leg 0 is faster than its rest-to-rest minimum
        // √(6·√0.05/0.5) = 1.638 s (found: 1.438 s).
        let pk = crate::trajectory::sampled_peaks(&p, 1e-3).unwrap();
        assert!(pk.acc <= 0.5 * (1.0 + 1e-9) && pk.acc > 0.499, "{pk:?}");
        assert!(pk.vel < 0.3);
        let d0 = (6.0 * 0.05f64.sqrt() / 0.5).sqrt();
        assert!(p.legs()[0].duration < d0 - 0.1, "{:?}", p.legs());
        // No leg is faster on average than v_max: leg 0 is √0.05 m long.
        assert!(p.legs()[0].duration >= 0.05f64.sqrt() / 0.3);
        assert!(p.knots()[1].vel.norm() > 0.05);
        check_path(&p, 1e-3, |_, s| lim.admits(s)).unwrap();
        // A 2 % faster version of the free legs breaks a limit (the search is tight).
        let w: Vec<TimedLeg> = p
            .legs()
            .iter()
            .enumerate()
            .map(|(i, w)| TimedLeg {
                target: w.target,
                duration: if i == 2 {
                    w.duration
                } else {
                    w.duration * 0.98
                },
            })
            .collect();
        let q = Path::new(x(0.0), &w, Profile::Cubic, ViaVelocity::Spong).unwrap();
        assert!(check_path(&q, 1e-3, |_, s| lim.admits(s)).is_err());
        // All durations given and faster than the limits: the caller's pace,
        // kept while `feasible` holds; refused with the failing time when
        // `feasible` fails (here: a test that enforces the same limits).
        let fixed: Vec<Leg> = legs
            .iter()
            .map(|l| Leg {
                duration: Some(0.5),
                ..*l
            })
            .collect();
        let kept = plan_path(
            x(0.0),
            &fixed,
            Profile::Cubic,
            ViaVelocity::Spong,
            &lim,
            |_| true,
            &opts,
        )
        .unwrap();
        assert!(check_path(&kept, 1e-3, |_, s| lim.admits(s)).is_err());
        let e = plan_path(
            x(0.0),
            &fixed,
            Profile::Cubic,
            ViaVelocity::Spong,
            &lim,
            |s| lim.admits(s).is_ok(),
            &opts,
        )
        .unwrap_err();
        assert!(
            matches!(e, PlanError::Infeasible { time } if time == 0.0),
            "{e}"
        );
        let e = plan_path(
            x(0.0),
            &[],
            Profile::Cubic,
            ViaVelocity::Spong,
            &lim,
            |_| true,
            &opts,
        )
        .unwrap_err();
        assert_eq!(e, PlanError::EmptyWaypoints);
        let bad = [Leg {
            target: x(0.1),
            duration: Some(-1.0),
        }];
        let e = plan_path(
            x(0.0),
            &bad,
            Profile::Cubic,
            ViaVelocity::Spong,
            &lim,
            |_| true,
            &opts,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("waypoints[0].duration"), "{e}");
    }
}
