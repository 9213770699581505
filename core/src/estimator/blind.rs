//! Trackers that lost their beam and come back: an interferometer's count
//! restarts from an unknown reference, which is re-established against the
//! other trackers ([`REJOIN_PERIODS`]) or, with every beam lost, against
//! the connection point the cables fix and the rod that pulls the
//! reflector ([`Plumb`], [`PLUMB_WINDOW_S`]). Part of
//! [`StateEstimator`]'s update.

use nalgebra::Vector3;

use super::*;

/// Readings a returning interferometer's reference is averaged over while
/// three other trackers fix the reflector.
pub const REJOIN_PERIODS: u32 = 500;

/// Length of a window over which blind tracker references are refined (a
/// fit of the trackers' positions to the pendulum's equation about the
/// connection point the cables fix: `StateEstimator::rejoin`), s.
pub const PLUMB_WINDOW_S: f64 = 0.5;

/// Windows after which a blind reference counts as refined (their
/// corrections averaged).
pub const PLUMB_WINDOWS: u32 = 4;

/// Where the reflector really is, from the pendulum's own physics, when
/// every tracker's reference came from the model (all four interferometers
/// lost their count): a bias `e` of the reflector estimate `r̂2 = r2 + e`
/// shifts it off the rod's end. The rod pulls the reflector along itself,
/// so its lateral acceleration is `r̈2 = −(g/l)(r2 − r1)` (massless rod,
/// small angles; eq. 9-10 about the connection point). Integrated twice
/// over a window from its start: `r̂2(t) = a + b t − (g/l) DD(t) +
/// (g/l) e t²/2`, with `DD` the double integral of `r̂2 − r1` (the
/// connection point the cables fix, absolutely): per lateral axis a least
/// squares fit of `a`, `b`, `e` to the trackers' positions, which a
/// reference error shifts but does not bend. Along the rod, its length:
/// `e_z = l − mean|r̂2 − r1|`. It holds in motion and while the pendulum
/// swings, unlike a plumb line at rest.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Plumb {
    /// Which trackers had their beam when the window began (a change
    /// starts it again).
    valid: [bool; 4],
    /// Periods summed.
    n: u32,
    /// `∫ (r̂2 − r1) dt` and `∫∫`, from the window's start (x, y), m·s, m·s².
    integral: [f64; 2],
    double: [f64; 2],
    /// The last `r̂2 − r1` (x, y), m.
    last_d: [f64; 2],
    /// Normal equations of the fit in `(1, t, g t²/2l)`, shared by both
    /// axes, and their right-hand sides per axis.
    gram: [[f64; 3]; 3],
    rhs: [[f64; 3]; 2],
    /// `Σ |r̂2 − r1|`, m.
    sum_len: f64,
    /// Windows done since the references went blind.
    windows: u32,
}

impl StateEstimator {
    /// Re-references the trackers whose beam is back: the first reading
    /// sets the path length's reference where the prediction puts the
    /// reflector; while three other trackers fix it, the reference is the
    /// mean of [`REJOIN_PERIODS`] readings against the estimate and the
    /// tracker is not used (`Rejoining`), so no jump and no bias comes in.
    /// Without three others (more than one beam was lost) the trackers are
    /// used at once, referenced to the prediction ("blind"), and their
    /// references are refined against the only absolute reference left:
    /// the connection point the cables fix, with the reflector on the rod
    /// that pulls it ([`Plumb`], [`PLUMB_WINDOW_S`]), moving or not.
    /// Returns which are rejoining; `offsets` and `paths` (the readings
    /// less their reference) are updated.
    /// `predicted`: the tracker filter's predicted path lengths
    /// ([`RangeEkf::lines`]).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn rejoin(
        &mut self,
        tracker: &TrackerEkf,
        predicted: &[f64; 4],
        cable: &CableEkf,
        m: &Measurement,
        dt: f64,
        offsets: &mut [f64; 4],
        paths: &mut [f64; 4],
    ) -> [bool; 4] {
        let back: [bool; 4] =
            [0, 1, 2, 3].map(|j| m.valid.trackers[j] && !self.tracker_had_beam[j]);
        for j in (0..4).filter(|&j| back[j]) {
            offsets[j] = paths[j] - predicted[j];
            self.ledger.rejoin_left[j] = REJOIN_PERIODS;
        }
        let good = |k: usize, left: &[u32; 4]| m.valid.trackers[k] && left[k] == 0;
        let left = self.ledger.rejoin_left;
        let mut rejoining = [false; 4];
        for j in (0..4).filter(|&j| m.valid.trackers[j]) {
            let predicted = predicted[j];
            if left[j] > 0 {
                let others = (0..4).filter(|&k| k != j && good(k, &left)).count();
                if others >= 3 {
                    let n = f64::from(REJOIN_PERIODS - left[j] + 1);
                    offsets[j] += (paths[j] - predicted - offsets[j]) / n;
                    rejoining[j] = true;
                    self.ledger.rejoin_left[j] -= 1;
                } else {
                    self.ledger.rejoin_left[j] = 0;
                    self.ledger.blind[j] = true;
                }
            }
        }
        self.refine_blind(tracker, cable, m, &back, dt, offsets);
        for j in (0..4).filter(|&j| m.valid.trackers[j]) {
            paths[j] -= offsets[j];
        }
        rejoining
    }

    /// Refines blind tracker references over windows of [`PLUMB_WINDOW_S`]
    /// ([`Plumb`]); each window's correction is averaged with those before,
    /// and after [`PLUMB_WINDOWS`] the references count as refined. A window
    /// holds while the same three or more trackers have their beam.
    pub(super) fn refine_blind(
        &mut self,
        tracker: &TrackerEkf,
        cable: &CableEkf,
        m: &Measurement,
        back: &[bool; 4],
        dt: f64,
        offsets: &mut [f64; 4],
    ) {
        let seen = m.valid.trackers.iter().filter(|&&v| v).count();
        if !self.ledger.blind.iter().any(|&b| b) || seen < 3 {
            self.ledger.plumb = Plumb::default();
            return;
        }
        let (r1, r2) = (cable.position(), tracker.position());
        let (l, g) = (self.params.rod_length, self.params.gravity);
        let p = &mut self.ledger.plumb;
        let returned = back.iter().any(|&b| b);
        if returned || p.valid != m.valid.trackers {
            *p = Plumb {
                valid: m.valid.trackers,
                windows: if returned { 0 } else { p.windows },
                ..Plumb::default()
            };
        }
        let d = r2 - r1;
        let t = f64::from(p.n) * dt;
        let q = g / l * t * t / 2.0;
        let basis = [1.0, t, q];
        for (i, bi) in basis.iter().enumerate() {
            for (j, bj) in basis.iter().enumerate() {
                p.gram[i][j] += bi * bj;
            }
        }
        for axis in 0..2 {
            // The integrals up to now (trapezoids), then what the fit
            // explains: r̂2 + (g/l) DD = a + b t + e q.
            if p.n > 0 {
                let before = p.integral[axis];
                p.integral[axis] += (p.last_d[axis] + d[axis]) / 2.0 * dt;
                p.double[axis] += (before + p.integral[axis]) / 2.0 * dt;
            }
            p.last_d[axis] = d[axis];
            let y = r2[axis] + g / l * p.double[axis];
            for (i, bi) in basis.iter().enumerate() {
                p.rhs[axis][i] += bi * y;
            }
        }
        p.sum_len += d.norm();
        p.n += 1;
        if f64::from(p.n) * dt < PLUMB_WINDOW_S - 0.5 * dt {
            return;
        }
        let gram = nalgebra::Matrix3::from_fn(|i, j| p.gram[i][j]);
        let Some(lu) = Some(gram.lu()).filter(|lu| lu.is_invertible()) else {
            *p = Plumb::default();
            return;
        };
        let mut e = Vector3::new(0.0, 0.0, l - p.sum_len / f64::from(p.n));
        for axis in 0..2 {
            let rhs = Vector3::from(p.rhs[axis]);
            match lu.solve(&rhs) {
                Some(x) if x.z.is_finite() => e[axis] = x.z,
                _ => {
                    *p = Plumb::default();
                    return;
                }
            }
        }
        p.windows += 1;
        let k = 1.0 / f64::from(p.windows);
        let done = p.windows >= PLUMB_WINDOWS;
        *p = Plumb {
            valid: m.valid.trackers,
            windows: if done { 0 } else { p.windows },
            ..Plumb::default()
        };
        // Readings less reference match the estimate, off by `e`: each
        // reference takes the range change `e` makes along its beam.
        let blind = self.ledger.blind;
        for j in (0..4).filter(|&j| blind[j] && m.valid.trackers[j]) {
            let u = (r2 - self.params.trackers[j]).normalize();
            offsets[j] += u.dot(&e) * k;
            if done {
                self.ledger.blind[j] = false;
            }
        }
    }
}
