//! Range measurements to a point: direct kinematics by Gauss–Newton and the
//! 6-state EKF of the point (the laser trackers' reflector, the cables'
//! connection point).

use nalgebra::{Matrix3, Matrix6, Vector3};

use super::*;

/// Re-exported: the Gauss-Newton lives with the geometry it solves.
pub use crate::geometry::range_direct_kinematics;

/// Extended Kalman filter of one point from its distances to `N ≥ 3` fixed
/// anchors: the shared core of [`CableEkf`] (anchors = pulleys, `N = 3`) and
/// [`TrackerEkf`] (anchors = laser trackers, `N = 4`).
///
/// State `x = [p, v]` (position, velocity; 6), covariance `P` (6×6, kept as
/// three 3×3 blocks `P_pp`, `P_pv`, `P_vv`).
///
/// Prediction: constant velocity plus a known acceleration input `a` (zero
/// allowed) with white-acceleration process noise of spectral density `q`
/// (m²/s³): `p' = p + v dt + a dt²/2`, `v' = v + a dt`, `P' = F P Fᵀ + Q`
/// with `F = [[I, dt I], [0, I]]`, `Q = q [[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]]`.
///
/// Measurement: `h_j(x) = |p - a_j|`, independent noise of variance `σ²`
/// each; Jacobian row `j` is `[n_jᵀ, 0]` with `n_j = (p - a_j)/|p - a_j|`
/// (for the cables this is `-u_jᵀ`, `u_j` the unit vector from `r1` to
/// pulley `j`). The update is computed in an equivalent 3-dimensional form:
/// the `N` linearised rows `y = H_p δp + w` are reduced to their
/// least-squares (Gauss-Newton) position fix `z = M⁻¹ H_pᵀ y`, `M = H_pᵀ H_p`,
/// with covariance `R_p = σ² M⁻¹`. Since `H_p` has full column rank this
/// reduction loses no information: the gain, state and covariance are those
/// of the `N`-row EKF update to rounding (a test checks it against a direct
/// `N`-row implementation), at the cost of 3×3 instead of `N`×`N` and 6×6
/// algebra.
///
/// Covariance update: with `H = [I 0]`, `S = P_pp + R_p`, `G = S⁻¹` and the
/// optimal gain `K = [P_pp; P_vp] G`, the Joseph form
/// `(I - K H) P (I - K H)ᵀ + K R_p Kᵀ` equals `(I - K H) P`, and since
/// `I - P_pp G = R_p G` it is written as `P_pp' = P_pp G R_p`,
/// `P_pv' = R_p G P_pv`, `P_vv' = P_vv - P_vp G P_pv`: no two large terms
/// cancel, and the two diagonal blocks are computed as exactly symmetric
/// products. This matters with an ideal sensor (σ at `sigma_floor`), where
/// `P` spans 12 decades: there a plain `a P aᵀ` product, not being
/// bit-symmetric, let an antisymmetric rounding residue grow ~2.6× per
/// tick until `P` was indefinite after 60 ticks. A test runs such a case
/// for 10 s and checks `P` stays symmetric positive definite.
///
/// Inputs: ranges, acceleration, `dt`. State: `x`, `P`. Outputs: position,
/// velocity, covariance. No allocation: all sizes are static.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeEkf<const N: usize> {
    anchors: [Vector3<f64>; N],
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    /// `P_pp`, position block.
    ppp: Matrix3<f64>,
    /// `P_pv`, position-velocity block (`P_vp = P_pvᵀ`).
    ppv: Matrix3<f64>,
    /// `P_vv`, velocity block.
    pvv: Matrix3<f64>,
    r: f64,
    q: f64,
    nis: f64,
}

/// The predicted ranges `|p − a_j|` of a [`RangeEkf`]'s anchors at one
/// position ([`RangeEkf::lines`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeLines<const N: usize> {
    /// `|p − a_j|`, m.
    pub len: [f64; N],
}

/// Relative change of the covariance's blocks between two updates with
/// every range below which a filter counts as at its steady state
/// ([`RangeEkf::update_steady`]): its gain then changes by as little.
pub const STEADY_TOLERANCE: f64 = 1e-4;

/// Updates a steady-state gain is used for before it is made again, at
/// most.
pub const STEADY_PERIODS: u32 = 100;

/// How far (m) the filter's point may move from where its steady-state
/// gain was made before it is made again (the range directions, and with
/// them the gain, turn by about this over a metre).
pub const STEADY_MOVE_M: f64 = 1e-4;

/// The gain of a filter at its steady state, applied to the `N` range
/// residuals directly, and the posterior covariance it keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SteadyGain<const N: usize> {
    /// What the gains are made of, at its first use (in motion the point
    /// moves on before one is used): the prior's `P_pp`, `G P_pv`, `M⁻¹`,
    /// `G`, the predicted ranges.
    parts: [Matrix3<f64>; 4],
    len: [f64; N],
    /// The gains below are made.
    made: bool,
    /// Position and velocity gain of each range's residual.
    kp: [Vector3<f64>; N],
    kv: [Vector3<f64>; N],
    /// `S⁻¹` of the `N` ranges, for their normalised innovation squared.
    w: [[f64; N]; N],
    /// The posterior blocks `P_pp`, `P_pv`, `P_vv` of the update it was
    /// made at: the covariance after each update it makes.
    post: [Matrix3<f64>; 3],
    /// Where it was made, m.
    at: Vector3<f64>,
    /// The prediction's period it was made for, s.
    dt: f64,
    /// Updates made with it.
    age: u32,
}

impl<const N: usize> SteadyGain<N> {
    /// A gain with nothing in it yet: [`RangeEkf::update_rows_along`]
    /// writes its parts in, [`SteadyGain::make`] its gains at first use.
    fn unmade() -> Self {
        Self {
            parts: [Matrix3::zeros(); 4],
            len: [0.0; N],
            made: false,
            kp: [Vector3::zeros(); N],
            kv: [Vector3::zeros(); N],
            w: [[0.0; N]; N],
            post: [Matrix3::zeros(); 3],
            at: Vector3::zeros(),
            dt: 0.0,
            age: 0,
        }
    }

    /// The gains on the residuals, from the update's parts: `δp = P_pp G
    /// M⁻¹ Hᵀ y`, `δv = P_vp G M⁻¹ Hᵀ y`, and the `N` ranges'
    /// `S⁻¹ = C_iᵀ G C_j + (δ_ij − n_iᵀ C_j)/σ²` with `C = M⁻¹ Hᵀ`.
    fn make(&mut self, anchors: &[Vector3<f64>; N], r: f64) {
        let [a, gb, m_inv, gs] = self.parts;
        let ag = m3::mul(&a, &gs);
        let n: [Vector3<f64>; N] =
            std::array::from_fn(|j| (self.at - anchors[j]) * (1.0 / self.len[j]));
        let c = n.map(|nj| m3::mv(&m_inv, &nj));
        for i in 0..N {
            let gc = m3::mv(&gs, &c[i]);
            for (j, cj) in c.iter().enumerate() {
                let delta = if i == j { 1.0 } else { 0.0 };
                self.w[i][j] = gc.dot(cj) + (delta - n[i].dot(cj)) / r;
            }
            self.kp[i] = m3::mv(&ag, &c[i]);
            self.kv[i] = m3::tmv(&gb, &c[i]);
        }
        self.made = true;
    }
}

/// What a filter's updates have told of its steady state: kept beside
/// the filter by its caller ([`RangeEkf::update_rows_along`],
/// [`RangeEkf::update_steady`]), who tells it of each prediction
/// ([`Steady::predicted`]) and starts it again ([`Steady::NONE`]) after
/// anything else that changes the filter's covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steady<const N: usize> {
    /// The last update used every range (fully or with the steady gain).
    armed: bool,
    /// Predictions since the last update.
    predicts: u8,
    /// The period of the last prediction, s.
    dt: f64,
    /// The posterior blocks of the last full update with every range, and
    /// the period it followed.
    prev: Option<([Matrix3<f64>; 3], f64)>,
    /// The steady-state gain, once the covariance has stopped changing.
    gain: Option<SteadyGain<N>>,
}

impl<const N: usize> Steady<N> {
    /// Nothing known: the next updates are full ones.
    pub const NONE: Self = Self {
        armed: false,
        predicts: 0,
        dt: 0.0,
        prev: None,
        gain: None,
    };

    /// The filter was predicted over `dt`.
    pub fn predicted(&mut self, dt: f64) {
        self.predicts = self.predicts.saturating_add(1);
        self.dt = dt;
    }

    /// One prediction after an update with every range, nothing else.
    fn chained(&self) -> bool {
        self.armed && self.predicts == 1
    }
}

/// Largest absolute entry of `a − b` against that of `a`: nalgebra's
/// `(a − b).amax() / a.amax()` (`INFINITY` where `a` is zero), the same
/// fold over the same entries written out on the arrays (nalgebra's goes
/// through its generic iterator and a call per `abs`: a third of the
/// instructions of a full update's steady-state test).
#[inline]
pub(super) fn rel_change(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a.as_slice(), b.as_slice());
    // `amax`'s fold: the first entry's magnitude, then each larger one
    // (`>=` keeps the one so far, as simba's `simd_max` does).
    #[inline(always)]
    fn amax(f: impl Fn(usize) -> f64) -> f64 {
        let mut m = f(0).abs();
        for i in 1..9 {
            let v = f(i).abs();
            m = if m >= v { m } else { v };
        }
        m
    }
    let scale = amax(|i| a[i]);
    if scale > 0.0 {
        amax(|i| a[i] - b[i]) / scale
    } else {
        f64::INFINITY
    }
}

/// Cable-robot EKF: state `[r1, ṙ1]`, measurement the three cable lengths.
pub type CableEkf = RangeEkf<3>;

/// Laser-tracker EKF: state `[r2, ṙ2]`, measurement the four path lengths.
pub type TrackerEkf = RangeEkf<4>;

impl<const N: usize> RangeEkf<N> {
    /// A filter for the given anchors, measurement noise σ (m, > 0) and
    /// process noise spectral density `accel_psd` (m²/s³, > 0). The state
    /// starts at the origin with unit covariance: call
    /// [`RangeEkf::initialize`] before use.
    pub fn new(anchors: [Vector3<f64>; N], sigma: f64, accel_psd: f64) -> Self {
        Self {
            anchors,
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            ppp: Matrix3::identity(),
            ppv: Matrix3::zeros(),
            pvv: Matrix3::identity(),
            r: sigma * sigma,
            q: accel_psd,
            nis: 0.0,
        }
    }

    /// Sets the state to `position` with velocity `velocity`, and the
    /// covariance to what one measurement at `position` gives,
    /// `σ² (H_pᵀ H_p)⁻¹`, for the position, and `velocity_sigma² I` for the
    /// velocity (uncorrelated). The filter then starts converged in position.
    pub fn initialize(
        &mut self,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
        velocity_sigma: f64,
    ) -> Result<(), EstimatorError> {
        if !(position
            .iter()
            .chain(velocity.iter())
            .all(|v| v.is_finite())
            && velocity_sigma.is_finite())
        {
            return Err(EstimatorError::Degenerate("non-finite initial state"));
        }
        let mut m = Matrix3::zeros();
        for a in &self.anchors {
            let d = position - a;
            let n2 = d.norm_squared();
            if n2.is_nan() || n2 <= 1e-18 {
                return Err(EstimatorError::Degenerate("position on an anchor"));
            }
            m += d * d.transpose() / n2;
        }
        let m_inv = match m3::inv_sym(&m) {
            Some((inv, det)) if det >= MIN_FIX_DET => inv,
            _ => return Err(EstimatorError::Degenerate("anchors give no 3-D fix here")),
        };
        self.ppp = m_inv * self.r;
        self.ppv = Matrix3::zeros();
        self.pvv = Matrix3::from_diagonal_element(velocity_sigma * velocity_sigma);
        self.pos = *position;
        self.vel = *velocity;
        self.nis = 0.0;
        Ok(())
    }

    /// Prediction over `dt` with the known acceleration `acc` (see the type's
    /// doc), `F P Fᵀ + Q` formed block-wise. Refuses a non-finite `acc` or a
    /// `dt` that is not finite and > 0, leaving the filter unchanged.
    pub fn predict(&mut self, acc: &Vector3<f64>, dt: f64) -> Result<(), EstimatorError> {
        check_step(acc, dt)?;
        self.predict_checked(acc, dt);
        Ok(())
    }

    /// [`RangeEkf::predict`] for inputs the caller has already checked.
    pub(super) fn predict_checked(&mut self, acc: &Vector3<f64>, dt: f64) {
        let dt2 = dt * dt;
        self.pos += self.vel * dt + acc * (0.5 * dt2);
        self.vel += acc * dt;
        let q = self.q;
        let (a, b, d) = (self.ppp, self.ppv, self.pvv);
        self.ppp = m3::add_diag(a + (b + b.transpose()) * dt + d * dt2, q * dt2 * dt / 3.0);
        self.ppv = m3::add_diag(b + d * dt, q * dt2 / 2.0);
        self.pvv = m3::add_diag(d, q * dt);
    }

    /// Measurement update with the `N` ranges. Returns the normalised
    /// innovation squared `yᵀ S⁻¹ y` of the `N` ranges (χ² with `N` degrees
    /// of freedom for a consistent filter). On error the filter is unchanged.
    pub fn update(&mut self, ranges: &[f64; N]) -> Result<f64, EstimatorError> {
        self.update_rows(ranges, &[true; N])
    }

    /// The normalised innovation squared of range `j` alone before an
    /// update, `y_j² / (n_jᵀ P_pp n_j + σ²)`: χ² with one degree of freedom
    /// for a consistent filter, the test an outlier fails.
    pub fn row_nis(&self, j: usize, range: f64) -> f64 {
        let d = self.pos - self.anchors[j];
        let len = d.norm();
        let n = d / len;
        let y = range - len;
        y * y / (n.dot(&m3::mv(&self.ppp, &n)) + self.r)
    }

    /// Measurement update with the ranges whose `rows` are true (the others
    /// are not there, or refused). All `N`: [`RangeEkf::update`]. Three or
    /// more that fix the point in 3-D: the same reduced update over them.
    /// Fewer: one scalar update per range ([`RangeEkf::update_range_to`]);
    /// none: nothing (the prediction stands). Returns the normalised
    /// innovation squared of the rows used. On error the filter is unchanged.
    pub fn update_rows(
        &mut self,
        ranges: &[f64; N],
        rows: &[bool; N],
    ) -> Result<f64, EstimatorError> {
        let lines = self.lines();
        self.update_rows_along(ranges, rows, &lines, None)
    }

    /// The predicted range of each anchor and its unit direction, at the
    /// filter's position now: what the health screen, a returning
    /// tracker's reference and the update of a period each need, made
    /// once ([`RangeEkf::update_rows_along`]).
    #[inline]
    pub fn lines(&self) -> RangeLines<N> {
        RangeLines {
            len: self.anchors.map(|a| (self.pos - a).norm()),
        }
    }

    /// [`RangeEkf::update_rows`] with the [`RangeEkf::lines`] of the
    /// filter as it is (the caller made them, unchanged since), and where
    /// `steady` is given, what the update tells of the filter's steady
    /// state kept there for [`RangeEkf::update_steady`] (on error it is
    /// left as it was).
    pub fn update_rows_along(
        &mut self,
        ranges: &[f64; N],
        rows: &[bool; N],
        lines: &RangeLines<N>,
        steady: Option<&mut Steady<N>>,
    ) -> Result<f64, EstimatorError> {
        if let Some((index, &value)) = ranges
            .iter()
            .zip(rows)
            .enumerate()
            .find(|(_, (v, &used))| used && !v.is_finite())
            .map(|(i, (v, _))| (i, v))
        {
            return Err(EstimatorError::NonFiniteMeasurement {
                which: "range",
                index,
                value,
            });
        }
        let used = rows.iter().filter(|&&u| u).count();
        if used < 3 {
            let mut next = *self;
            let mut nis = 0.0;
            for (j, &range) in ranges.iter().enumerate().filter(|&(j, _)| rows[j]) {
                nis += next.update_range_to(&self.anchors[j], range, self.r)?;
            }
            *self = next;
            if let Some(st) = steady {
                *st = Steady::NONE;
            }
            return Ok(nis);
        }
        // Linearised rows n_jᵀ and residuals y_j, reduced to M = Σ n nᵀ and
        // g = Σ n y (the Gauss-Newton normal equations; M: upper triangle).
        let mut m = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut yy = 0.0;
        for j in (0..N).filter(|&j| rows[j]) {
            let len = lines.len[j];
            if len.is_nan() || len <= 1e-9 {
                return Err(EstimatorError::Degenerate("estimate on an anchor"));
            }
            let n = (self.pos - self.anchors[j]) * (1.0 / len);
            let y = ranges[j] - len;
            for c in 0..3 {
                for r in 0..=c {
                    m[(r, c)] += n[r] * n[c];
                }
            }
            g += n * y;
            yy += y * y;
        }
        let m_inv = match m3::inv_sym(&m) {
            Some((inv, det)) if det >= MIN_FIX_DET => inv,
            _ => return Err(EstimatorError::Degenerate("anchors give no 3-D fix here")),
        };
        // Position fix z (innovation of the position) with covariance R_p.
        let z = m3::mv(&m_inv, &g);
        let rp = m_inv * self.r;
        let (a, b, d) = (self.ppp, self.ppv, self.pvv);
        // G = S⁻¹ with S = P_pp + R_p; K = [P_pp; P_vp] G.
        let (gs, _) = m3::inv_sym(&(a + rp)).ok_or(EstimatorError::Degenerate(
            "innovation covariance not positive definite",
        ))?;
        let gz = m3::mv(&gs, &z);
        // Covariance: the Joseph form (I-KH)P(I-KH)ᵀ + K R_p Kᵀ for this
        // optimal K, written without cancellation: I - K1 = R_p G, so
        // P_pp' = P_pp G R_p, P_pv' = R_p G P_pv, P_vv' = P_vv - P_vp G P_pv.
        let gb = m3::mul(&gs, &b);
        let ppp = m3::mul_sym(&m3::mul(&a, &gs), &rp);
        let ppv = m3::mul(&rp, &gb);
        let pvv = d - m3::tmul_sym(&b, &gb);
        // NIS of the N rows: zᵀ G z plus the part of y the position cannot
        // explain, (|y|² - gᵀ M⁻¹ g) / σ².
        let nis = z.dot(&gz) + (yy - g.dot(&z)).max(0.0) / self.r;

        if let Some(st) = steady {
            let all = rows.iter().all(|&u| u);
            let post = [ppp, ppv, pvv];
            // At its steady state (the covariance after this update is
            // that after the last one, one prediction apart, to
            // STEADY_TOLERANCE) the gain is kept for the next updates
            // (`update_steady`).
            let converged = all
                && st.chained()
                && st.prev.is_some_and(|(p, dt)| {
                    dt.to_bits() == st.dt.to_bits()
                        && rel_change(&ppp, &p[0]) <= STEADY_TOLERANCE
                        && rel_change(&ppv, &p[1]) <= STEADY_TOLERANCE
                        && rel_change(&pvv, &p[2]) <= STEADY_TOLERANCE
                });
            // Field by field (the period's `dt` stays): a new `Steady`
            // written whole is a kilobyte's copy each full update, where
            // mostly only the flags change and the gain is `None`.
            let dt = st.dt;
            st.armed = all;
            st.predicts = 0;
            st.prev = all.then_some((post, dt));
            if converged {
                // Into the gain kept from before where there is one (in a
                // move a converged update makes one each period, which
                // the point has left by the next): its gains are made
                // again from these parts at their first use, so only
                // the parts are written, not the zeroed gains.
                let g = st.gain.get_or_insert_with(SteadyGain::unmade);
                g.parts = [a, gb, m_inv, gs];
                g.len = lines.len;
                g.made = false;
                g.post = post;
                g.at = self.pos;
                g.dt = dt;
                g.age = 0;
            } else {
                st.gain = None;
            }
        }

        self.pos += m3::mv(&a, &gz);
        self.vel += m3::tmv(&b, &gz);
        self.ppp = ppp;
        self.ppv = ppv;
        self.pvv = pvv;
        self.nis = nis;
        Ok(nis)
    }

    /// The update with every range at the filter's steady state: where the
    /// last full update ([`RangeEkf::update_rows_along`] with all `N`
    /// ranges, one prediction ago) found the covariance no longer changing
    /// ([`STEADY_TOLERANCE`]), its gain is applied to the residuals of the
    /// predicted ranges `lines`, and the covariance is that update's
    /// posterior again: the Kalman filter's own steady state, with the
    /// ranges' directions of up to [`STEADY_MOVE_M`] ago, for up to
    /// [`STEADY_PERIODS`] updates before a full one makes it again. `None`
    /// (nothing changed) where it does not apply: the caller makes the
    /// full update. Returns the normalised innovation squared of the `N`
    /// ranges.
    pub fn update_steady(
        &mut self,
        ranges: &[f64; N],
        lines: &RangeLines<N>,
        steady: &mut Steady<N>,
    ) -> Option<f64> {
        let chained = steady.chained();
        let dt = steady.dt;
        let g = steady.gain.as_mut()?;
        if !(chained
            && g.dt.to_bits() == dt.to_bits()
            && g.age < STEADY_PERIODS
            && (self.pos - g.at).norm_squared() < STEADY_MOVE_M * STEADY_MOVE_M)
        {
            return None;
        }
        let y: [f64; N] = std::array::from_fn(|j| ranges[j] - lines.len[j]);
        if !y.iter().all(|v| v.is_finite()) {
            return None;
        }
        if !g.made {
            g.make(&self.anchors, self.r);
        }
        let mut dp = Vector3::zeros();
        let mut dv = Vector3::zeros();
        let mut nis = 0.0;
        for i in 0..N {
            dp += g.kp[i] * y[i];
            dv += g.kv[i] * y[i];
            let wy: f64 = (0..N).map(|j| g.w[i][j] * y[j]).sum();
            nis += y[i] * wy;
        }
        let [ppp, ppv, pvv] = g.post;
        self.pos += dp;
        self.vel += dv;
        self.ppp = ppp;
        self.ppv = ppv;
        self.pvv = pvv;
        self.nis = nis;
        g.age += 1;
        steady.armed = true;
        steady.predicts = 0;
        Some(nis)
    }

    /// One scalar update with the distance `range` (variance `var`) of the
    /// point from `anchor` (one of the anchors, or another point such as the
    /// connection point the rod hangs from): gain `K = P Hᵀ / s`,
    /// `s = nᵀ P_pp n + var`, covariance `P − K s Kᵀ` block by block. Returns
    /// the innovation's `y² / s`. On error the filter is unchanged.
    pub fn update_range_to(
        &mut self,
        anchor: &Vector3<f64>,
        range: f64,
        var: f64,
    ) -> Result<f64, EstimatorError> {
        if !(range.is_finite() && var.is_finite() && var > 0.0) {
            return Err(EstimatorError::NonFiniteMeasurement {
                which: "range",
                index: 0,
                value: range,
            });
        }
        let d = self.pos - anchor;
        let len = d.norm();
        if len.is_nan() || len <= 1e-9 {
            return Err(EstimatorError::Degenerate("estimate on an anchor"));
        }
        let n = d / len;
        let y = range - len;
        let pn = m3::mv(&self.ppp, &n);
        let vn = m3::tmv(&self.ppv, &n);
        let s = n.dot(&pn) + var;
        if !(s.is_finite() && s > 0.0) {
            return Err(EstimatorError::Degenerate(
                "innovation covariance not positive definite",
            ));
        }
        self.pos += pn * (y / s);
        self.vel += vn * (y / s);
        self.ppp -= pn * pn.transpose() / s;
        self.ppv -= pn * vn.transpose() / s;
        self.pvv -= vn * vn.transpose() / s;
        // Exactly symmetric diagonal blocks.
        self.ppp = (self.ppp + self.ppp.transpose()) * 0.5;
        self.pvv = (self.pvv + self.pvv.transpose()) * 0.5;
        self.nis = y * y / s;
        Ok(self.nis)
    }

    /// One linear scalar update: the point's position along the unit
    /// vector `u` is `value` (variance `var`). Returns `y² / s`. On error
    /// the filter is unchanged.
    pub fn update_along(
        &mut self,
        u: &Vector3<f64>,
        value: f64,
        var: f64,
    ) -> Result<f64, EstimatorError> {
        let far = self.pos - u * 1e6;
        // A range from an anchor a megametre away along −u is, to first
        // order, the position along u.
        let range = value - u.dot(&far);
        self.update_range_to(&far, range, var)
    }

    /// Puts the point back on the sphere of `radius` about `centre` (moving
    /// with `centre_velocity`): the position projected onto it, the
    /// velocity relative to the centre stripped of its radial part. The
    /// reflector at the end of its rod when no tracker fixes it: the
    /// pendulum model moves it across the rod, the connection point
    /// carries it. The covariance is left as the prediction made it.
    pub fn hold_on_rod(
        &mut self,
        centre: &Vector3<f64>,
        centre_velocity: &Vector3<f64>,
        radius: f64,
    ) {
        let d = self.pos - centre;
        let n = d.norm();
        if !(n.is_finite() && n > 1e-9) {
            return;
        }
        let e = d / n;
        self.pos = centre + e * radius;
        let rel = self.vel - centre_velocity;
        self.vel = centre_velocity + rel - e * e.dot(&rel);
    }

    /// Estimated position.
    pub fn position(&self) -> Vector3<f64> {
        self.pos
    }

    /// Estimated velocity.
    pub fn velocity(&self) -> Vector3<f64> {
        self.vel
    }

    /// State covariance `P` (6×6, order `[p, v]`).
    pub fn covariance(&self) -> Matrix6<f64> {
        let mut p = Matrix6::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.ppp);
        p.fixed_view_mut::<3, 3>(0, 3).copy_from(&self.ppv);
        p.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&self.ppv.transpose());
        p.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.pvv);
        p
    }

    /// Normalised innovation squared of the last update (0 before any).
    pub fn last_nis(&self) -> f64 {
        self.nis
    }

    /// The anchors (pulleys or trackers).
    pub fn anchors(&self) -> &[Vector3<f64>; N] {
        &self.anchors
    }

    /// This filter on other `anchors` (a model's pulleys given again),
    /// its position moved to `position` (what the same ranges give with
    /// them): the velocity, the covariance and the noise are kept.
    pub fn moved(&self, anchors: [Vector3<f64>; N], position: Vector3<f64>) -> Self {
        Self {
            anchors,
            pos: position,
            ..*self
        }
    }
}

/// Small fixed-size kernels for the filters' hot path. nalgebra's generic
/// product of two `Matrix3` goes through its `gemm` loop; these are fully
/// unrolled and cost a third as many instructions (measured with callgrind).
mod m3 {
    use nalgebra::{Matrix3, Vector3};

    /// `a b`.
    #[inline(always)]
    pub fn mul(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
        let (a, b) = (&a.data.0, &b.data.0);
        let mut c = [[0.0; 3]; 3];
        for (cj, bj) in c.iter_mut().zip(b) {
            for (i, cij) in cj.iter_mut().enumerate() {
                *cij = a[0][i] * bj[0] + a[1][i] * bj[1] + a[2][i] * bj[2];
            }
        }
        Matrix3::from(c)
    }

    /// `a v`.
    #[inline(always)]
    pub fn mv(a: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let a = &a.data.0;
        Vector3::new(
            a[0][0] * v.x + a[1][0] * v.y + a[2][0] * v.z,
            a[0][1] * v.x + a[1][1] * v.y + a[2][1] * v.z,
            a[0][2] * v.x + a[1][2] * v.y + a[2][2] * v.z,
        )
    }

    /// `aᵀ v`.
    #[inline(always)]
    pub fn tmv(a: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let a = &a.data.0;
        Vector3::new(
            a[0][0] * v.x + a[0][1] * v.y + a[0][2] * v.z,
            a[1][0] * v.x + a[1][1] * v.y + a[1][2] * v.z,
            a[2][0] * v.x + a[2][1] * v.y + a[2][2] * v.z,
        )
    }

    /// Inverse of a symmetric matrix (upper triangle read) by cofactors,
    /// with its determinant; `None` unless `det > 0` and the result is
    /// finite (the matrices inverted here are positive definite).
    #[inline(always)]
    pub fn inv_sym(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, f64)> {
        let (a, b, c) = (m[(0, 0)], m[(0, 1)], m[(0, 2)]);
        let (d, e, f) = (m[(1, 1)], m[(1, 2)], m[(2, 2)]);
        let c11 = d * f - e * e;
        let c12 = c * e - b * f;
        let c13 = b * e - c * d;
        let det = a * c11 + b * c12 + c * c13;
        if det.is_nan() || det <= 0.0 {
            return None;
        }
        let k = 1.0 / det;
        let c22 = (a * f - c * c) * k;
        let c23 = (b * c - a * e) * k;
        let c33 = (a * d - b * b) * k;
        let (c11, c12, c13) = (c11 * k, c12 * k, c13 * k);
        // Finite inputs and a finite 1/det give finite cofactors.
        k.is_finite().then(|| {
            (
                Matrix3::new(c11, c12, c13, c12, c22, c23, c13, c23, c33),
                det,
            )
        })
    }

    /// `a b` for a product known to be symmetric: the upper triangle is
    /// computed and mirrored, so the result is exactly symmetric.
    #[inline(always)]
    pub fn mul_sym(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
        let (a, b) = (&a.data.0, &b.data.0);
        let e = |i: usize, j: usize| a[0][i] * b[j][0] + a[1][i] * b[j][1] + a[2][i] * b[j][2];
        let (c00, c01, c02, c11, c12, c22) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
        Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22)
    }

    /// `aᵀ b` for a product known to be symmetric (see [`mul_sym`]).
    #[inline(always)]
    pub fn tmul_sym(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
        let (a, b) = (&a.data.0, &b.data.0);
        let e = |i: usize, j: usize| a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
        let (c00, c01, c02, c11, c12, c22) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
        Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22)
    }

    /// `s I` added to `a`.
    #[inline(always)]
    pub fn add_diag(mut a: Matrix3<f64>, s: f64) -> Matrix3<f64> {
        a[(0, 0)] += s;
        a[(1, 1)] += s;
        a[(2, 2)] += s;
        a
    }
}
