//! The bound-riding leg ([`super::min_time::Shape::Ride`]): the shape of
//! the least time along a segment, as the reference solver finds it.
//!
//! Along the segment `y = p0 + D s u` the cable forces are affine in the
//! reflector's snap once its position, velocity, acceleration and jerk are
//! given (the snap enters through the rod's curvature, `c̈ = ÿ + l n̈`,
//! [`super::planner::connection_point_acc`]): at each state the bounds
//! less an inset allow the snap an interval `[σ⁻(x), σ⁺(x)]`. As for the
//! chain of four integrators it is, the least time rest to rest takes the
//! snap at one end of its interval in four arcs, `σ⁺ σ⁻ σ⁺ σ⁻`: every
//! arc keeps a cable at a bound (the optimum of the collocation rides a
//! cable's lower bound most of the leg). Here each switch is made
//! continuous for the drives: the snap approaches its new end with the
//! time constant of `[limits.ride] switch_lags` drive lags (a drive of lag `τ` then gives it on
//! time, the command `F + τ Ḟ` within the bounds), from rest at the
//! start, and the last arc's snap is brought to zero over `end_lags`
//! at the end ([`crate::config::RideSettings`]). The three switch times and the duration are found by
//! Newton's method on the arrival (at `D`, at rest: four conditions), the
//! state integrated exactly with the snap linear over fixed steps; the leg
//! is those steps' polynomials (C⁴), which the caller checks as any leg.
//!
//! Where Newton's method fails ([`Why`]): no step along its direction
//! lowers the miss, or a start's leg leaves the workspace, most often on
//! the robot whose rod is short (its reflector swings fast about a cable
//! riding its bound, so the arrival oscillates in the switches);
//! [`Ride::solve_screened`] (tests) tries more starts. The switches and
//! insets are slow and wide because faster, tighter legs leave more swing
//! after the leg on a plant with the winches' friction (docs/results.md,
//! "Minimum-time legs").

use nalgebra::{Matrix4, Vector3, Vector4};

use super::min_time::LegCheck;
use crate::trajectory::{Piece, RefSample};

/// The snap's bound in the search, in units of the leg's duration
/// (`SNAP_CAP / T⁴`, a share of the leg per s⁴): a trial that would ride
/// a bound up to a free fall stays finite.
const SNAP_CAP: f64 = 5000.0;

/// Steps of the snap's approach after each switch, of each arc's rest
/// and of the fade at the end.
const FINE_STEPS: usize = 18;
const ARC_STEPS: usize = 24;
const FADE_STEPS: usize = 8;
/// Steps a leg, at most.
const STEPS: usize = 4 * (FINE_STEPS + ARC_STEPS) + FADE_STEPS;

/// The starts of [`Ride::solve`]: the chain of four integrators' own
/// switches, `(1 − cos kπ/4)/2`, and two the collocation's optima come
/// near.
const STARTS: [[f64; 3]; 3] = [
    [
        0.5 * (1.0 - std::f64::consts::FRAC_1_SQRT_2),
        0.5,
        0.5 * (1.0 + std::f64::consts::FRAC_1_SQRT_2),
    ],
    [0.33, 0.44, 0.78],
    [0.22, 0.56, 0.67],
];

/// The rod's lengths, shares of the robot's, [`Ride::solve`] takes the
/// leg through on its way to the robot's own rod.
const ROD_STEPS: [f64; 5] = [4.0, 2.8, 2.0, 1.5, 1.2];

/// Newton iterations on the switch times and the duration ...
const ITERS: usize = 14;

/// ... to an arrival within this (each derivative in units of the leg's
/// own time).
const CONVERGED: f64 = 1e-8;

/// The same on the way along the rod's continuation, where a solve is
/// only the next one's start.
const ROD_ITERS: usize = 8;
/// See [`ROD_ITERS`].
const ROD_CONVERGED: f64 = 1e-5;

/// Blend time constants after a switch taken in short steps.
const FINE_BLENDS: f64 = 6.0;

/// The state along the segment: `s` (a share of the leg), its velocity,
/// acceleration and jerk (per second).
type State = [f64; 4];

/// The leg's construction: its segment and what binds it.
#[derive(Clone, Copy)]
pub(super) struct Ride<'a, 'b> {
    check: &'a LegCheck<'b>,
    p0: Vector3<f64>,
    /// `D u`: the segment.
    d: Vector3<f64>,
    /// The bounds' insets, N: the lower's and the upper's.
    inset: (f64, f64),
    /// The snap's approach time constant, s.
    blend: f64,
    /// The last arc's fade, s.
    end_blend: f64,
    /// The rod's length, m: the robot's, or longer on the way to it
    /// ([`ROD_STEPS`]).
    rod: f64,
    /// Whether a trial's leg may leave the workspace on its way (the
    /// answer is checked as any leg): set for [`Ride::solve`]'s `continued`.
    anywhere: bool,
}

/// Why [`Ride::solve`] has no leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Unsolved {
    /// Newton's method did not converge (or left the workspace).
    Failed(Why),
    /// Near its answer, the leg is longer than the caller's.
    Slower,
    /// It converged, and the caller did not take the leg.
    Rejected,
}

/// Why Newton's method failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Why {
    /// The start's leg leaves the workspace (or an arc runs backwards).
    Start,
    /// A trial's leg left the workspace while computing the Jacobian.
    Workspace,
    /// The Jacobian is singular.
    Singular,
    /// No step along Newton's direction lowers the miss.
    Stalled,
    /// The iterations ran out before the arrival converged.
    Iterations,
}

/// A solved leg: its duration, switch times (shares of it), pieces.
pub(super) struct Rode {
    pub duration: f64,
    pub switches: [f64; 3],
    pub pieces: Vec<Piece>,
}

impl<'a, 'b> Ride<'a, 'b> {
    /// The construction for the leg from `p0` to `p1`, the bounds drawn in
    /// by `inset` N (the lower bound's, the upper's), the snap's approach
    /// time constant and its fade at the end in drive lags, `(blend, end)`.
    pub(super) fn with_blend(
        check: &'a LegCheck<'b>,
        p0: Vector3<f64>,
        p1: Vector3<f64>,
        inset: (f64, f64),
        (lags, end_lags): (f64, f64),
    ) -> Self {
        Self {
            check,
            p0,
            d: p1 - p0,
            inset,
            blend: lags * check.lag(),
            end_blend: end_lags * check.lag(),
            rod: check.sample_check().rod(),
            anywhere: false,
        }
    }

    fn sample(&self, x: &State, snap: f64) -> RefSample {
        RefSample {
            pos: self.p0 + self.d * x[0],
            vel: self.d * x[1],
            acc: self.d * x[2],
            jerk: self.d * x[3],
            snap: self.d * snap,
        }
    }

    /// The snap's interval at `x` ([`None`] outside the workspace).
    fn snap_range(&self, x: &State) -> Option<(f64, f64)> {
        let (f0, slope) = self
            .check
            .sample_check()
            .forces_affine(&self.sample(x, 0.0), &self.d, self.rod, !self.anywhere)
            .ok()?;
        let (lo, hi) = self.check.bounds();
        let (lo, hi) = (lo + self.inset.0, hi - self.inset.1);
        let (mut smin, mut smax) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in &f0 {
            for i in 0..3 {
                let (fa, slope) = (a[i], slope[i]);
                if slope.abs() < 1e-15 {
                    continue;
                }
                let (mut l, mut h) = ((lo - fa) / slope, (hi - fa) / slope);
                if slope < 0.0 {
                    std::mem::swap(&mut l, &mut h);
                }
                smin = smin.max(l);
                smax = smax.min(h);
            }
        }
        Some((smin, smax))
    }

    /// Integrates the leg of duration `t` with switches at shares `sw`:
    /// the arrival state, and the steps' times, states and snaps into
    /// `nodes` where given. `None` outside the workspace.
    fn run(&self, sw: &[f64; 3], t: f64, mut pieces: Option<&mut Vec<Piece>>) -> Option<State> {
        let times = [0.0, sw[0] * t, sw[1] * t, sw[2] * t, t];
        let end_blend = self.end_blend.max(t / 50.0);
        let mut x: State = [0.0; 4];
        let mut snap_prev = 0.0;
        if let Some(p) = pieces.as_deref_mut() {
            p.clear();
        }
        for arc in 0..4 {
            let (ta, tb) = (times[arc], times[arc + 1]);
            if tb < ta {
                return None;
            }
            let upper = arc % 2 == 0;
            let law = |x: &State| {
                self.snap_range(x)
                    .map(|(lo, hi)| if upper { hi } else { lo })
            };
            let offset = snap_prev - law(&x)?;
            let blend = self.blend.max(t / 400.0);
            let snap = |tt: f64, x: &State| -> Option<f64> {
                let cap = SNAP_CAP / (t * t * t * t);
                let base = (law(x)? + offset * (-(tt - ta) / blend).exp()).clamp(-cap, cap);
                let to_end = (t - tt) / end_blend;
                let fade = if to_end >= 1.0 {
                    1.0
                } else {
                    let q = to_end.max(0.0);
                    q * q * (3.0 - 2.0 * q)
                };
                Some(base * fade)
            };
            // Short steps while the snap approaches its end and while it
            // fades at the leg's end.
            let fine_until = (ta + FINE_BLENDS * blend).min(tb);
            let fade_from = (t - end_blend).clamp(fine_until, tb);
            // Fixed counts of steps, so the arrival moves smoothly with
            // the switches and the duration (Newton's method needs it).
            let spans = [
                (ta, fine_until, FINE_STEPS),
                (fine_until, fade_from, ARC_STEPS),
                (fade_from, tb, FADE_STEPS),
            ];
            let steps = spans.iter().flat_map(|&(a, b, n)| {
                let n = if b > a { n } else { 0 };
                let h = (b - a) / n.max(1) as f64;
                (0..n).map(move |i| (a + i as f64 * h, h))
            });
            for (tt, h) in steps {
                // The snap linear over the step, its end the law's at the
                // state it reaches (two passes).
                let mut s1 = snap_prev;
                for _ in 0..2 {
                    s1 = snap(tt + h, &advance(&x, snap_prev, s1, h))?;
                }
                if let Some(nd) = pieces.as_deref_mut() {
                    let c = [
                        x[0],
                        x[1] * h,
                        x[2] * h * h / 2.0,
                        x[3] * h.powi(3) / 6.0,
                        snap_prev * h.powi(4) / 24.0,
                        (s1 - snap_prev) * h.powi(4) / 120.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                    ];
                    nd.push(Piece {
                        fraction: h / t,
                        s: c,
                    });
                }
                x = advance(&x, snap_prev, s1, h);
                snap_prev = s1;
                if !x.iter().all(|v| v.is_finite()) {
                    return None;
                }
            }
        }
        Some(x)
    }

    /// How far the arrival of duration `t`, switches `sw`, is from rest at
    /// the leg's end, each derivative in units of the leg's own time.
    fn miss(&self, sw: &[f64; 3], t: f64) -> Option<Vector4<f64>> {
        let x = self.run(sw, t, None)?;
        Some(Vector4::new(
            x[0] - 1.0,
            x[1] * t,
            x[2] * t * t,
            x[3] * t * t * t,
        ))
    }

    /// Newton's method from duration `t0` and, in turn, `warm` (a leg's
    /// switches and duration, where given) and three sets of switches (the
    /// chain of four integrators' own, `(1 − cos kπ/4)/2`, and two the
    /// collocation's optima come near): the leg it converges to if
    /// `accept` takes it (what `accept` gives with the leg), or why not
    /// ([`Unsolved::Slower`]: one converged to a leg longer than `than`).
    /// Without `continued`, the first leg converged to is the answer (and
    /// `warm`, where given, the only start); with
    /// it, a leg `accept` refuses is passed over for the next start, and
    /// where every start fails the rod's continuation ([`ROD_STEPS`]) gives
    /// one more.
    pub(super) fn solve<A>(
        &self,
        t0: f64,
        than: f64,
        warm: Option<([f64; 3], f64)>,
        continued: bool,
        mut accept: impl FnMut(&Rode) -> Option<A>,
    ) -> Result<(Rode, A), Unsolved> {
        let this = Ride {
            anywhere: continued,
            ..*self
        };
        let me = &this;
        let mut last = Unsolved::Failed(Why::Start);
        // Some: the answer (or, without `continued`, the solve's end).
        let mut attempt =
            |sw: &[f64; 3], t: f64, last: &mut Unsolved| -> Option<Result<(Rode, A), Unsolved>> {
                match me.newton(sw, t, than, (ITERS, CONVERGED)) {
                    Ok(r) => match accept(&r) {
                        Some(a) => return Some(Ok((r, a))),
                        None if continued => *last = Unsolved::Rejected,
                        None => return Some(Err(Unsolved::Rejected)),
                    },
                    Err(Unsolved::Failed(w)) => {
                        if let Unsolved::Failed(_) = last {
                            *last = Unsolved::Failed(w);
                        }
                    }
                    Err(e) if continued => *last = e,
                    Err(e) => return Some(Err(e)),
                }
                None
            };
        // Without `continued`, a warm start alone where given.
        let cold = if warm.is_none() || continued {
            &STARTS[..]
        } else {
            &[]
        };
        for (sw, t) in warm.into_iter().chain(cold.iter().map(|sw| (*sw, t0))) {
            if let Some(done) = attempt(&sw, t, &mut last) {
                return done;
            }
        }
        if !continued {
            return Err(last);
        }
        // The rod made longer, then brought back to the robot's in steps,
        // each solve from the last one's answer (loosely: a start).
        let mut prev: Option<([f64; 3], f64)> = None;
        for f in ROD_STEPS {
            let longer = Ride {
                rod: self.rod * f,
                ..this
            };
            let loose = (ROD_ITERS, ROD_CONVERGED);
            let solved = match prev {
                Some((sw, t)) => longer.newton(&sw, t, f64::INFINITY, loose).ok(),
                None => STARTS
                    .iter()
                    .find_map(|sw| longer.newton(sw, t0, f64::INFINITY, loose).ok()),
            };
            match solved {
                Some(r) => prev = Some((r.switches, r.duration)),
                None if prev.is_none() => continue,
                None => break,
            }
        }
        if let Some((sw, t)) = prev {
            if let Some(done) = attempt(&sw, t, &mut last) {
                return done;
            }
        }
        Err(last)
    }

    /// Newton's method from switches `sw0` and duration `t0`, at most
    /// `iters` iterations to an arrival within `tol`; gives up as soon as
    /// it is near its answer (the arrival within 10⁻³) with a duration over
    /// `than` s: a leg no shorter than one the caller has.
    fn newton(
        &self,
        sw0: &[f64; 3],
        t0: f64,
        than: f64,
        (iters, tol): (usize, f64),
    ) -> Result<Rode, Unsolved> {
        let fail = |w| Unsolved::Failed(w);
        let mut z = Vector4::new(sw0[0], sw0[1], sw0[2], t0);
        let unpack = |z: &Vector4<f64>| ([z[0], z[1], z[2]], z[3]);
        let valid =
            |z: &Vector4<f64>| 0.0 < z[0] && z[0] < z[1] && z[1] < z[2] && z[2] < 1.0 && z[3] > 0.0;
        let (sw, t) = unpack(&z);
        let mut r = self.miss(&sw, t).ok_or(fail(Why::Start))?;
        for _ in 0..iters {
            if r.norm() < 1e-2 * tol {
                break;
            }
            if r.norm() < 1e-3 && z[3] > than {
                return Err(Unsolved::Slower);
            }
            let mut jac = Matrix4::zeros();
            for j in 0..4 {
                let h = if j == 3 { 1e-6 * z[3] } else { 1e-6 };
                let mut zj = z;
                zj[j] += h;
                let (sw, t) = unpack(&zj);
                let rj = self.miss(&sw, t).ok_or(fail(Why::Workspace))?;
                jac.set_column(j, &((rj - r) / h));
            }
            let step = jac.lu().solve(&-r).ok_or(fail(Why::Singular))?;
            let mut scale = 1.0;
            let mut taken = false;
            for _ in 0..8 {
                let zn = z + step * scale;
                if valid(&zn) {
                    let (sw, t) = unpack(&zn);
                    if let Some(rn) = self.miss(&sw, t) {
                        if rn.norm() < r.norm() {
                            z = zn;
                            r = rn;
                            taken = true;
                            break;
                        }
                    }
                }
                scale *= 0.5;
            }
            if !taken {
                return Err(fail(Why::Stalled));
            }
        }
        if r.norm() >= tol {
            return Err(fail(Why::Iterations));
        }
        let (sw, t) = unpack(&z);
        let mut pieces = Vec::with_capacity(2 * STEPS);
        self.run(&sw, t, Some(&mut pieces))
            .ok_or(fail(Why::Workspace))?;
        Ok(Rode {
            duration: t,
            switches: sw,
            pieces,
        })
    }
}

/// The state `h` s on from `x` with the snap going linearly from `s0` to
/// `s1`: the exact integral.
fn advance(x: &State, s0: f64, s1: f64, h: f64) -> State {
    let c = (s1 - s0) / h;
    let h2 = h * h;
    let h3 = h2 * h;
    let h4 = h3 * h;
    [
        x[0] + x[1] * h + x[2] * h2 / 2.0 + x[3] * h3 / 6.0 + s0 * h4 / 24.0 + c * h4 * h / 120.0,
        x[1] + x[2] * h + x[3] * h2 / 2.0 + s0 * h3 / 6.0 + c * h4 / 24.0,
        x[2] + x[3] * h + s0 * h2 / 2.0 + c * h3 / 6.0,
        x[3] + s0 * h + c * h2 / 2.0,
    ]
}
