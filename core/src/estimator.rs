//! State estimation: the connection point `r1`, the reflector centre `r2`,
//! their velocities and the pendulum angles and rates, from the cable lengths
//! and the laser trackers' path lengths (the paper's section 3.3, "Measuring
//! angles": "the direct kinematics are realized by an Extended Kalman
//! Filter").
//!
//! ## Blocks
//!
//! | type | input | state | output |
//! | --- | --- | --- | --- |
//! | [`CableEkf`] | 3 cable lengths, acceleration hint | `[r1, ṙ1]`, 6×6 `P` | `r1`, `ṙ1` |
//! | [`TrackerEkf`] | 4 tracker paths, predicted `r̈2` | `[r2, ṙ2]`, 6×6 `P` | `r2`, `ṙ2` |
//! | [`pendulum_state`] | `r1`, `ṙ1`, `r2`, `ṙ2` | none | θ, φ, θ̇, φ̇ (eq. 11) |
//! | [`StateEstimator`] | [`Measurement`], hint, `dt` | both filters | [`Estimate`] |
//!
//! Each tick the facade predicts both filters over `dt` (the connection
//! point with the caller's acceleration hint, e.g. the controller's commanded
//! acceleration; the reflector with the pendulum model's acceleration
//! [`pendulum_reflector_acceleration`], which needs no extra state), updates
//! them with the measurement and evaluates the observer. The first
//! measurement after `new`/`reset` instead runs Gauss-Newton direct
//! kinematics (the cable robot's [`CableGeometry::direct_kinematics`], the
//! trackers' [`range_direct_kinematics`]) so the filters start converged.
//! The paper's high-pass filter on the angles belongs to its "dynamics of
//! the pendulum" block on the controller side, not here.
//!
//! ## Why two 6-state EKFs, and what else was considered
//!
//! The paper does exactly this: one direct kinematics per sensor, each an
//! EKF. The range equations are nonlinear but, at µm errors and metre
//! ranges, the EKF's linearisation error (~`|δp|²/range` ≈ 1e-10 m) is far
//! below the noise, so a UKF (13 sigma points per filter) would cost more for
//! nothing. The alternatives:
//!
//! - Gauss-Newton direct kinematics every tick with finite differences: no
//!   filtering, so the raw fix noise (17.5 µm RMS for `r1`, 9.6 µm for `r2`
//!   on the built-in robot) and differenced velocities of σ√2/dt ≈ 10 mm/s
//!   per axis: rates of ~50 mrad/s of noise, unusable for the damping.
//! - One joint 10-state EKF on the pendulum model (`[r1, θ, φ, ṙ1, θ̇, φ̇]`,
//!   all seven ranges): the rod constraint would let the accurate trackers
//!   sharpen `r1` too, so better in theory, but a 10×10 covariance costs
//!   about 5× per tick, and the estimate would then rest on the model masses
//!   and rod length that the robustness experiments vary on purpose.
//! - Constant-acceleration (9-state) filters: not needed, since the hint
//!   gives `r̈1` and the pendulum model gives `r̈2`; they would cost ~2× and
//!   lag less only where those are wrong.
//! - A fixed-gain (steady-state, α-β) filter: cheapest, but its gain
//!   depends on the pose through the cable and tracker geometry.
//!
//! ## Tuning ([`EstimatorParams`])
//!
//! The measurement variances are the sensor σ's (`sensors` profile: 10 µm
//! per cable, 5 µm per tracker), floored at `sigma_floor` = 1 nm so the
//! `ideal` profile (σ = 0) stays well posed. The process noise is not a
//! sensor property but the size of what the prediction model misses: for
//! `r1` the error of the hint (rod reaction on m1, force lag, friction: up to
//! a few 0.1 m/s² in the `fast` move), for `r2` the pendulum model's error.
//! The defaults `q1` = 1e-3 m²/s³ and `q2` = 1e-5 m²/s³ give, at 1 kHz on the
//! built-in robot at its start pose, filter bandwidths `(q λ / σ² dt)^¼` of
//! 310-330 rad/s for `r1` and 110-160 rad/s for `r2` (λ: eigenvalues of
//! `Σ n_j n_jᵀ`, 0.89/0.89/1.23 for the cables, 1.80/1.80/0.39 for the
//! trackers, whose z is least well seen). What that buys (discrete
//! steady state, true error with the filter's gain at rest, checked by the
//! tests):
//!
//! | quantity | raw fix | filtered |
//! | --- | --- | --- |
//! | `r1` RMS (3-D) | 17.5 µm | 9.4 µm |
//! | `r2` RMS (3-D) | 9.6 µm | 3.4 µm |
//! | θ, φ σ each | | 19.5 µrad |
//! | θ̇, φ̇ σ each | | 3.6 mrad/s |
//! | lag per m/s² of unmodelled acceleration (x) | | `r1` 8.6 µm, `r2` 33 µm |
//!
//! A constant velocity gives no lag at all (the model is exact for it). With
//! an exact hint `q1` = 1e-4 would give 7.3 µm and 1.5 mrad/s instead, but
//! 30 µm of lag per m/s² of hint error; 1e-3 was chosen to be robust to a
//! poor or absent hint: in a simulated `fast` move (0.4 m in 2 s, pivot
//! prescribed, pendulum swinging freely) setting the hint to zero costs
//! 0.15 µm RMS in `r1` with 1e-3 (9.54 → 9.69 µm) and 2.3 µm with 1e-4.
//! Without the pendulum prediction the reflector, swinging, would lag by
//! 23 µm RMS (74 µrad in θ) in that move with `q2` = 1e-5, and still by
//! 6.5 µm (21 µrad) with `q2` = 1e-4; with it (and the exact hint) by
//! 0.07 µm.
//!
//! ## Cost
//!
//! Static sizes only, no allocation. The `N` range rows are reduced,
//! losslessly, to one 3-D position fix, so each update is 3×3 algebra (five
//! products, two symmetric inverses); `P` is kept as three 3×3 blocks. The
//! covariance update is the Joseph form's value for the optimal gain,
//! written so that no large terms cancel and `P` stays exactly symmetric
//! (see [`RangeEkf`]); the literal Joseph congruence, even block-wise, needs
//! nine more 3×3 products and doubles the cost of a filter update (+20 % on
//! the whole step) for no change in the result here: a test checks the
//! filter against a literal `N`-row, 6×6 Joseph-form EKF. Measured with
//! callgrind: ~2,900 instructions per [`StateEstimator::update`], of which
//! ~850 per filter update, ~200 per prediction and ~250 for the observer
//! (two `atan2`); see `benches/estimator.rs` for the time.

use nalgebra::{Matrix3, Matrix6, Vector3};

use crate::geometry::CableGeometry;
use crate::sensors::{default_trackers, Measurement};

/// Smallest determinant of `M = Σ n_j n_jᵀ` (the Gram matrix of the unit
/// range directions) for which a filter accepts a fix: below it the anchors
/// are (nearly) coplanar with the point and one direction is unobserved.
pub const MIN_FIX_DET: f64 = 1e-9;

/// Why an estimator step or set-up failed. The estimator state is untouched
/// whenever one of these is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A reading of the measurement is NaN or infinite.
    #[error("non-finite measurement: {which} {index} = {value}")]
    NonFiniteMeasurement {
        /// `"cable length"`, `"tracker path"` or `"range"`.
        which: &'static str,
        /// Index (0-based) of the reading.
        index: usize,
        /// The reading.
        value: f64,
    },
    /// The acceleration hint is not finite.
    #[error("non-finite acceleration hint {0:?}")]
    NonFiniteAcceleration([f64; 3]),
    /// The time step is not a finite positive number.
    #[error("time step must be finite and > 0, got {0}")]
    InvalidTimeStep(f64),
    /// A parameter is out of its valid range.
    #[error("estimator parameter {name} = {value} is invalid: {why}")]
    InvalidParameter {
        /// Field name in [`EstimatorParams`].
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What it must satisfy.
        why: &'static str,
    },
    /// Direct kinematics (Gauss-Newton) from the initial guess did not
    /// converge, or converged to a pose inconsistent with the rod length.
    #[error("direct kinematics of the {sensor} failed from guess {guess:?}: {why}")]
    DirectKinematics {
        /// `"cable robot"` or `"laser trackers"`.
        sensor: &'static str,
        /// The initial guess used.
        guess: [f64; 3],
        /// What went wrong.
        why: String,
    },
    /// The estimate reached a degenerate geometry: a point on a pulley or
    /// tracker, a singular innovation covariance, or the rod along ±y where
    /// θ of eq. 11 is undefined.
    #[error("degenerate geometry: {0}")]
    Degenerate(&'static str),
}

/// Gauss-Newton least-squares multilateration: the point whose distances to
/// the `anchors` best match `ranges` (sum of squared range residuals), from
/// `guess`. This is the direct kinematics of the laser trackers; with `N = 3`
/// it is the cable robot's (see [`CableGeometry::direct_kinematics`]).
///
/// With all anchors in one plane (the built-in trackers all have z = 0) the
/// problem has a mirror solution on the other side of that plane: the guess
/// picks the side. Returns `None` if it does not converge in 50 steps.
pub fn range_direct_kinematics<const N: usize>(
    anchors: &[Vector3<f64>; N],
    ranges: &[f64; N],
    guess: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let mut p = *guess;
    for _ in 0..50 {
        // Normal equations Jᵀ J δ = -Jᵀ ρ, row j of J = (p - a_j)ᵀ / |p - a_j|.
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for (a, &range) in anchors.iter().zip(ranges) {
            let d = p - a;
            let n = d.norm();
            if n < 1e-12 {
                return None;
            }
            let row = d / n;
            jtj += row * row.transpose();
            jtr += row * (n - range);
        }
        let step = jtj.cholesky()?.solve(&jtr);
        p -= step;
        if !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        if step.norm() < 1e-13 {
            return Some(p);
        }
    }
    None
}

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
    fn predict_checked(&mut self, acc: &Vector3<f64>, dt: f64) {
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
        if let Some((index, &value)) = ranges.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(EstimatorError::NonFiniteMeasurement {
                which: "range",
                index,
                value,
            });
        }
        // Linearised rows n_jᵀ and residuals y_j, reduced to M = Σ n nᵀ and
        // g = Σ n y (the Gauss-Newton normal equations; M: upper triangle).
        let mut m = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut yy = 0.0;
        for (a, &range) in self.anchors.iter().zip(ranges) {
            let d = self.pos - a;
            let len = d.norm();
            if len.is_nan() || len <= 1e-9 {
                return Err(EstimatorError::Degenerate("estimate on an anchor"));
            }
            let n = d / len;
            let y = range - len;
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

        self.pos += m3::mv(&a, &gz);
        self.vel += m3::tmv(&b, &gz);
        self.ppp = ppp;
        self.ppv = ppv;
        self.pvv = pvv;
        self.nis = nis;
        Ok(nis)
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

/// Pendulum angles and rates (singularity-free form of the paper's eq. 11).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PendulumState {
    /// θ (rad), rotation about y.
    pub theta: f64,
    /// φ (rad), rotation about x.
    pub phi: f64,
    /// θ̇ (rad/s).
    pub theta_dot: f64,
    /// φ̇ (rad/s).
    pub phi_dot: f64,
}

/// The pendulum observer: angles and rates from the connection point `r1`,
/// the reflector `r2` and their velocities.
///
/// With `d = r2 - r1` and `e = d / |d|` (normalised, since under noise
/// `|d|` is not exactly `l`), eq. 11 reads `e = [sθ cφ, sφ, -cθ cφ]`, so
/// `φ = atan2(e_y, √(e_x² + e_z²))` (= asin e_y, better conditioned) and
/// `θ = atan2(e_x, -e_z)`. The rates come from `ė = (I - e eᵀ) ḋ / |d|`:
/// `θ̇ = e_θ·ė / cos²φ`, `φ̇ = e_φ·ė` with `e_θ = ∂e/∂θ = [cθcφ, 0, sθcφ]`,
/// `e_φ = ∂e/∂φ = [-sθsφ, cφ, cθsφ]` (both ⊥ `e`, so the projection drops
/// out). Written without trigonometric functions:
/// `θ̇ = (e_x ḋ_z - e_z ḋ_x) / ((e_x² + e_z²) |d|)`,
/// `φ̇ = ((e_x² + e_z²) ḋ_y - e_y (e_x ḋ_x + e_z ḋ_z)) / (√(e_x² + e_z²) |d|)`.
///
/// The measured `|d|` is used in place of the nominal rod length `l`: it
/// is the exact derivative of the normalised direction, and it does not
/// carry a calibration error of `l` into the rates. Errors if `|d|` is
/// (nearly) zero or the rod points along ±y (cos φ = 0, θ undefined).
pub fn pendulum_state(
    r1: &Vector3<f64>,
    v1: &Vector3<f64>,
    r2: &Vector3<f64>,
    v2: &Vector3<f64>,
) -> Result<PendulumState, EstimatorError> {
    let d = r2 - r1;
    let n = d.norm();
    if n.is_nan() || n <= 1e-9 {
        return Err(EstimatorError::Degenerate(
            "reflector at the connection point",
        ));
    }
    let e = d / n;
    let c2 = e.x * e.x + e.z * e.z;
    if c2.is_nan() || c2 <= 1e-18 {
        return Err(EstimatorError::Degenerate("rod along ±y: theta undefined"));
    }
    let c = c2.sqrt();
    let dd = v2 - v1;
    Ok(PendulumState {
        theta: e.x.atan2(-e.z),
        phi: e.y.atan2(c),
        theta_dot: (e.x * dd.z - e.z * dd.x) / (c2 * n),
        phi_dot: (c2 * dd.y - e.y * (e.x * dd.x + e.z * dd.z)) / (c * n),
    })
}

/// The reflector's acceleration under the paper's pendulum model (two point
/// masses joined by a massless rod, eq. 8-11), given the connection point's
/// acceleration `a1`: the rod force acts along `e`, so across the rod only
/// gravity acts, and along it the rod constraint `d·d̈ + |ḋ|² = 0` holds:
/// `a2 = (I - e eᵀ)(-g ẑ) + e (e·a1 - |ḋ⊥|² / |d|)`.
pub fn pendulum_reflector_acceleration(
    r1: &Vector3<f64>,
    v1: &Vector3<f64>,
    r2: &Vector3<f64>,
    v2: &Vector3<f64>,
    a1: &Vector3<f64>,
    gravity: f64,
) -> Vector3<f64> {
    let d = r2 - r1;
    let n = d.norm();
    if n.is_nan() || n <= 1e-9 {
        return *a1;
    }
    let e = d / n;
    let dd = v2 - v1;
    let dd_perp = dd - e * e.dot(&dd);
    let g = Vector3::new(0.0, 0.0, -gravity);
    g - e * e.dot(&g) + e * (e.dot(a1) - dd_perp.norm_squared() / n)
}

/// Tuning and geometry of the [`StateEstimator`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorParams {
    /// Cable detachment points (pulleys) `X_D,i`.
    pub pulleys: [Vector3<f64>; 3],
    /// Laser tracker positions.
    pub trackers: [Vector3<f64>; 4],
    /// Nominal rod length `l` (m): used to check the initial fix (the
    /// running estimate uses the measured `|r2 - r1|`, see
    /// [`pendulum_state`]).
    pub rod_length: f64,
    /// How far (m) the initial `|r2 - r1|` may differ from `rod_length`;
    /// default 0.02 m. Catches, among others, the trackers' mirror solution.
    pub rod_length_tolerance: f64,
    /// Gravity g (m/s², along -z) for the pendulum prediction.
    pub gravity: f64,
    /// Cable length noise σ assumed by the filter (m); 0 allowed.
    pub sigma_cable: f64,
    /// Tracker path noise σ assumed by the filter (m); 0 allowed.
    pub sigma_tracker: f64,
    /// Lower bound on both σ's (m), so an `ideal` setting keeps the filters
    /// well posed; default 1e-9 (the filters then follow the measurement to
    /// ~1 nm).
    pub sigma_floor: f64,
    /// White-acceleration spectral density `q1` (m²/s³) of the connection
    /// point about the acceleration hint; default 1e-3 (see the module doc).
    pub accel_psd_connection: f64,
    /// White-acceleration spectral density `q2` (m²/s³) of the reflector
    /// about its predicted acceleration; default 1e-5 (see the module doc).
    pub accel_psd_reflector: f64,
    /// σ (m/s) of the initial velocity, which the first fix sets to 0;
    /// default 0.05 m/s.
    pub initial_velocity_sigma: f64,
    /// Predict the reflector with the pendulum model
    /// ([`pendulum_reflector_acceleration`]); if false it gets the same
    /// acceleration hint as the connection point.
    pub pendulum_prediction: bool,
}

impl EstimatorParams {
    /// Default tuning for the given robot and sensor noise σ's (m): the
    /// filters assume the sensors' σ's, the other fields get the defaults
    /// documented on each field.
    pub fn new(
        pulleys: [Vector3<f64>; 3],
        trackers: [Vector3<f64>; 4],
        rod_length: f64,
        gravity: f64,
        sigma_cable: f64,
        sigma_tracker: f64,
    ) -> Self {
        Self {
            pulleys,
            trackers,
            rod_length,
            rod_length_tolerance: 0.02,
            gravity,
            sigma_cable,
            sigma_tracker,
            sigma_floor: 1e-9,
            accel_psd_connection: 1e-3,
            accel_psd_reflector: 1e-5,
            initial_velocity_sigma: 0.05,
            pendulum_prediction: true,
        }
    }

    /// Checks every field; the first bad one is named in the error.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad =
            |name, value: f64, why| Err(EstimatorError::InvalidParameter { name, value, why });
        for p in self.pulleys.iter().chain(&self.trackers) {
            for &v in p.iter() {
                if !v.is_finite() {
                    return bad("pulleys/trackers", v, "positions must be finite");
                }
            }
        }
        let positive = [
            ("rod_length", self.rod_length),
            ("rod_length_tolerance", self.rod_length_tolerance),
            ("gravity", self.gravity),
            ("sigma_floor", self.sigma_floor),
            ("accel_psd_connection", self.accel_psd_connection),
            ("accel_psd_reflector", self.accel_psd_reflector),
            ("initial_velocity_sigma", self.initial_velocity_sigma),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be finite and > 0");
            }
        }
        for (name, v) in [
            ("sigma_cable", self.sigma_cable),
            ("sigma_tracker", self.sigma_tracker),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "must be finite and >= 0");
            }
        }
        Ok(())
    }
}

impl Default for EstimatorParams {
    /// The built-in robot of docs/experiments.md (pulleys at z = 2 m on a 1.2 m
    /// circle at 90°, 210°, 330°; trackers at (±1.5, ±1.5, 0); l = 0.3 m;
    /// g = 9.81) with the `sensors` noise (σ_cable = 10 µm, σ_tracker = 5 µm).
    fn default() -> Self {
        let pulleys = [90.0f64, 210.0, 330.0].map(|az| {
            let a = az.to_radians();
            Vector3::new(1.2 * a.cos(), 1.2 * a.sin(), 2.0)
        });
        Self::new(pulleys, default_trackers(), 0.3, 9.81, 10e-6, 5e-6)
    }
}

/// Everything the controller needs from the sensors, one control period.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimate {
    /// Connection point `r1 = X_T` (m).
    pub connection_point: Vector3<f64>,
    /// `ṙ1` (m/s).
    pub connection_point_velocity: Vector3<f64>,
    /// Reflector centre `r2` (m).
    pub reflector: Vector3<f64>,
    /// `ṙ2` (m/s).
    pub reflector_velocity: Vector3<f64>,
    /// Pendulum angle θ (rad, about y).
    pub theta: f64,
    /// Pendulum angle φ (rad, about x).
    pub phi: f64,
    /// θ̇ (rad/s).
    pub theta_dot: f64,
    /// φ̇ (rad/s).
    pub phi_dot: f64,
}

/// The estimator block: a [`CableEkf`] for `r1`, a [`TrackerEkf`] for `r2`
/// and the pendulum observer ([`pendulum_state`]).
///
/// Inputs per period: [`Measurement`], the acceleration hint for `r1`, `dt`.
/// State: both filters, the initial guesses. Output: [`Estimate`].
#[derive(Debug, Clone)]
pub struct StateEstimator {
    params: EstimatorParams,
    geometry: CableGeometry,
    cable: CableEkf,
    tracker: TrackerEkf,
    guess_r1: Vector3<f64>,
    guess_r2: Vector3<f64>,
    last: Option<Estimate>,
}

impl StateEstimator {
    /// An estimator for `params`; `r1`, `r2` are the initial guesses for the
    /// direct kinematics run on the first measurement (they pick, among
    /// others, the side of the tracker plane the reflector is on).
    pub fn new(
        params: EstimatorParams,
        r1: Vector3<f64>,
        r2: Vector3<f64>,
    ) -> Result<Self, EstimatorError> {
        params.validate()?;
        let sc = params.sigma_cable.max(params.sigma_floor);
        let st = params.sigma_tracker.max(params.sigma_floor);
        Ok(Self {
            params,
            geometry: CableGeometry::new(params.pulleys),
            cable: CableEkf::new(params.pulleys, sc, params.accel_psd_connection),
            tracker: TrackerEkf::new(params.trackers, st, params.accel_psd_reflector),
            guess_r1: r1,
            guess_r2: r2,
            last: None,
        })
    }

    /// Forgets the filters' state: the next [`StateEstimator::update`]
    /// re-initialises from its measurement, with `r1`, `r2` as guesses.
    pub fn reset(&mut self, r1: Vector3<f64>, r2: Vector3<f64>) {
        self.guess_r1 = r1;
        self.guess_r2 = r2;
        self.last = None;
    }

    /// One control period: predict both filters over `dt` and update them
    /// with `m`. `acc_hint` is the caller's best prediction of `r̈1` over the
    /// period (e.g. the controller's commanded acceleration), zero if none.
    /// With the one-period measurement delay of the `sensors` profile the
    /// period in question is the one between the two measurement instants,
    /// so pass the command that acted then (the previous tick's).
    /// The first call after [`StateEstimator::new`] or
    /// [`StateEstimator::reset`] instead solves the direct kinematics of `m`
    /// and starts both filters there at rest.
    ///
    /// A non-finite measurement, hint or `dt` is refused and the state is
    /// left untouched, as on every error.
    pub fn update(
        &mut self,
        m: &Measurement,
        acc_hint: &Vector3<f64>,
        dt: f64,
    ) -> Result<Estimate, EstimatorError> {
        check_measurement(m)?;
        check_step(acc_hint, dt)?;
        let (cable, tracker) = if self.last.is_none() {
            self.initial_fix(m)?
        } else {
            let mut cable = self.cable;
            let mut tracker = self.tracker;
            let a2 = if self.params.pendulum_prediction {
                pendulum_reflector_acceleration(
                    &cable.position(),
                    &cable.velocity(),
                    &tracker.position(),
                    &tracker.velocity(),
                    acc_hint,
                    self.params.gravity,
                )
            } else {
                *acc_hint
            };
            // Both checked above (a2 is finite for a finite state and hint).
            cable.predict_checked(acc_hint, dt);
            tracker.predict_checked(&a2, dt);
            cable.update(&m.cable_lengths.into())?;
            tracker.update(&m.tracker_paths)?;
            (cable, tracker)
        };
        let (r1, v1, r2, v2) = (
            cable.position(),
            cable.velocity(),
            tracker.position(),
            tracker.velocity(),
        );
        let pend = pendulum_state(&r1, &v1, &r2, &v2)?;
        let est = Estimate {
            connection_point: r1,
            connection_point_velocity: v1,
            reflector: r2,
            reflector_velocity: v2,
            theta: pend.theta,
            phi: pend.phi,
            theta_dot: pend.theta_dot,
            phi_dot: pend.phi_dot,
        };
        self.cable = cable;
        self.tracker = tracker;
        self.last = Some(est);
        Ok(est)
    }

    /// Direct kinematics of both sensors from the guesses; both filters
    /// started there at rest. Does not modify `self`.
    fn initial_fix(&self, m: &Measurement) -> Result<(CableEkf, TrackerEkf), EstimatorError> {
        let g1 = self.guess_r1;
        let g2 = self.guess_r2;
        let fail = |sensor, g: Vector3<f64>, why: String| EstimatorError::DirectKinematics {
            sensor,
            guess: [g.x, g.y, g.z],
            why,
        };
        let r1 = self
            .geometry
            .direct_kinematics(&m.cable_lengths, &g1)
            .ok_or_else(|| fail("cable robot", g1, "Gauss-Newton did not converge".into()))?;
        let r2 = range_direct_kinematics(&self.params.trackers, &m.tracker_paths, &g2)
            .ok_or_else(|| fail("laser trackers", g2, "Gauss-Newton did not converge".into()))?;
        let len = (r2 - r1).norm();
        if (len - self.params.rod_length).abs() > self.params.rod_length_tolerance {
            return Err(fail(
                "laser trackers",
                g2,
                format!(
                    "|r2 - r1| = {len:.4} m at r1 = {:?}, r2 = {:?}, rod length is {} m",
                    [r1.x, r1.y, r1.z],
                    [r2.x, r2.y, r2.z],
                    self.params.rod_length
                ),
            ));
        }
        let mut cable = self.cable;
        let mut tracker = self.tracker;
        let sv = self.params.initial_velocity_sigma;
        cable.initialize(&r1, &Vector3::zeros(), sv)?;
        tracker.initialize(&r2, &Vector3::zeros(), sv)?;
        Ok((cable, tracker))
    }

    /// The last estimate, `None` before the first fix (or after a reset).
    pub fn last(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    /// The connection point filter.
    pub fn cable_filter(&self) -> &CableEkf {
        &self.cable
    }

    /// The reflector filter.
    pub fn tracker_filter(&self) -> &TrackerEkf {
        &self.tracker
    }

    /// The parameters in use.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }
}

fn check_measurement(m: &Measurement) -> Result<(), EstimatorError> {
    if let Some((index, &value)) = m
        .cable_lengths
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
    {
        return Err(EstimatorError::NonFiniteMeasurement {
            which: "cable length",
            index,
            value,
        });
    }
    if let Some((index, &value)) = m
        .tracker_paths
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
    {
        return Err(EstimatorError::NonFiniteMeasurement {
            which: "tracker path",
            index,
            value,
        });
    }
    Ok(())
}

fn check_step(acc: &Vector3<f64>, dt: f64) -> Result<(), EstimatorError> {
    if !acc.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFiniteAcceleration([acc.x, acc.y, acc.z]));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(EstimatorError::InvalidTimeStep(dt));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::SensorModel;
    use nalgebra::{SMatrix, SVector};
    use proptest::prelude::*;

    const DT: f64 = 1e-3;
    const L: f64 = 0.3;
    const R1: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
    const R2: Vector3<f64> = Vector3::new(0.0, 0.0, 0.7);

    /// Eq. 11, singularity-free form: `e(θ, φ)` and its partials.
    fn e_of(th: f64, ph: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (st, ct, sp, cp) = (th.sin(), th.cos(), ph.sin(), ph.cos());
        (
            Vector3::new(st * cp, sp, -ct * cp),
            Vector3::new(ct * cp, 0.0, st * cp),
            Vector3::new(-st * sp, cp, ct * sp),
        )
    }

    fn sensors(params: &EstimatorParams, sc: f64, st: f64, seed: u64) -> SensorModel {
        SensorModel::new(params.pulleys, params.trackers, sc, st, seed).unwrap()
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn observer_matches_a_hand_built_pendulum_pose_and_motion() {
        let (th, ph, thd, phd) = (0.1, -0.05, 0.3, 0.2);
        let (e, et, ep) = e_of(th, ph);
        let r1 = Vector3::new(0.1, -0.2, 1.0);
        let v1 = Vector3::new(0.05, 0.02, -0.01);
        let r2 = r1 + e * L;
        let v2 = v1 + (et * thd + ep * phd) * L;
        let s = pendulum_state(&r1, &v1, &r2, &v2).unwrap();
        assert!((s.theta - th).abs() < 1e-9, "{s:?}");
        assert!((s.phi - ph).abs() < 1e-9, "{s:?}");
        assert!((s.theta_dot - thd).abs() < 1e-9, "{s:?}");
        assert!((s.phi_dot - phd).abs() < 1e-9, "{s:?}");
        // A rod 5 % long (|r2 - r1| is measured, not l): same angles, rates.
        let s2 = pendulum_state(
            &r1,
            &v1,
            &(r1 + e * L * 1.05),
            &(v1 + (et * thd + ep * phd) * L * 1.05),
        )
        .unwrap();
        assert!(
            (s2.theta - th).abs() < 1e-9 && (s2.theta_dot - thd).abs() < 1e-9,
            "{s2:?}"
        );
        // Hanging straight down, at rest: all zero.
        let z = pendulum_state(&R1, &Vector3::zeros(), &R2, &Vector3::zeros()).unwrap();
        assert_eq!(
            (z.theta, z.phi, z.theta_dot, z.phi_dot),
            (0.0, 0.0, 0.0, 0.0)
        );
        // Degenerate: rod along y, or no rod.
        let y = Vector3::new(0.0, L, 0.0);
        assert!(pendulum_state(&R1, &Vector3::zeros(), &(R1 + y), &Vector3::zeros()).is_err());
        assert!(pendulum_state(&R1, &Vector3::zeros(), &R1, &Vector3::zeros()).is_err());
    }

    /// Fixed-pivot spherical pendulum in the angles of eq. 11 (Lagrange):
    /// `θ̈ = (2 sφ φ̇ θ̇ - (g/l) sθ) / cφ`, `φ̈ = -cφ sφ θ̇² - (g/l) cθ sφ`.
    fn angle_rhs(s: [f64; 4], g: f64) -> [f64; 4] {
        let [th, ph, thd, phd] = s;
        let (st, ct, sp, cp) = (th.sin(), th.cos(), ph.sin(), ph.cos());
        [
            thd,
            phd,
            (2.0 * sp * phd * thd - g / L * st) / cp,
            -cp * sp * thd * thd - g / L * ct * sp,
        ]
    }

    fn rk4(s: [f64; 4], h: f64, g: f64) -> [f64; 4] {
        let add = |a: [f64; 4], b: [f64; 4], k: f64| {
            [
                a[0] + k * b[0],
                a[1] + k * b[1],
                a[2] + k * b[2],
                a[3] + k * b[3],
            ]
        };
        let k1 = angle_rhs(s, g);
        let k2 = angle_rhs(add(s, k1, h / 2.0), g);
        let k3 = angle_rhs(add(s, k2, h / 2.0), g);
        let k4 = angle_rhs(add(s, k3, h), g);
        let mut o = s;
        for i in 0..4 {
            o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        o
    }

    fn reflector_of(s: [f64; 4]) -> (Vector3<f64>, Vector3<f64>) {
        let (e, et, ep) = e_of(s[0], s[1]);
        (R1 + e * L, (et * s[2] + ep * s[3]) * L)
    }

    #[test]
    fn pendulum_acceleration_is_the_spherical_pendulum() {
        // The Cartesian acceleration of the predictor equals the second
        // derivative of the angle-coordinate solution (central differences).
        let g = 9.81;
        let mut s = [0.2, -0.1, 0.5, 1.0];
        let h = 1e-4;
        for _ in 0..200 {
            let sm = rk4(s, -h, g);
            let sp = rk4(s, h, g);
            let (xm, _) = reflector_of(sm);
            let (x0, v0) = reflector_of(s);
            let (xp, _) = reflector_of(sp);
            let fd = (xp - x0 * 2.0 + xm) / (h * h);
            let a = pendulum_reflector_acceleration(
                &R1,
                &Vector3::zeros(),
                &x0,
                &v0,
                &Vector3::zeros(),
                g,
            );
            // Central difference error ~ h² x⁗ / 12 ≈ 1e-8 · O(100) m/s⁴.
            assert!((fd - a).norm() < 1e-5, "{fd} vs {a}");
            s = sp;
        }
        // Hanging at rest under a vertical pivot acceleration: the reflector follows it.
        let a1 = Vector3::new(0.3, 0.0, 2.0);
        let a =
            pendulum_reflector_acceleration(&R1, &Vector3::zeros(), &R2, &Vector3::zeros(), &a1, g);
        assert!((a - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-15, "{a}");
    }

    proptest! {
        /// Noise-free measurements anywhere in a box of the workspace, with
        /// any pendulum angle up to 0.3 rad: the first fix gives the exact
        /// pose (and angles) back, from the start pose as the guess.
        #[test]
        fn noise_free_measurement_gives_the_exact_pose(x in -0.4..0.4f64, y in -0.4..0.4f64, z in 0.6..1.5f64,
                                                       th in -0.3..0.3f64, ph in -0.3..0.3f64) {
            let params = EstimatorParams::default();
            let s = sensors(&params, 0.0, 0.0, 0);
            let r1 = Vector3::new(x, y, z);
            let (e, _, _) = e_of(th, ph);
            let r2 = r1 + e * L;
            let mut est = StateEstimator::new(params, R1, R2).unwrap();
            let out = est.update(&s.exact(&r1, &r2), &Vector3::zeros(), DT).unwrap();
            prop_assert!((out.connection_point - r1).norm() < 1e-9, "r1 {} vs {}", out.connection_point, r1);
            prop_assert!((out.reflector - r2).norm() < 1e-9, "r2 {} vs {}", out.reflector, r2);
            prop_assert!((out.theta - th).abs() < 1e-8 && (out.phi - ph).abs() < 1e-8);
        }

        /// Hanging still anywhere in the box: the filters then stay on the
        /// exact pose, at zero velocity, tick after tick.
        #[test]
        fn noise_free_rest_stays_exact(x in -0.4..0.4f64, y in -0.4..0.4f64, z in 0.6..1.5f64) {
            let params = EstimatorParams::default();
            let s = sensors(&params, 0.0, 0.0, 0);
            let r1 = Vector3::new(x, y, z);
            let r2 = r1 - Vector3::z() * L;
            let m = s.exact(&r1, &r2);
            let mut est = StateEstimator::new(params, R1, R2).unwrap();
            for k in 0..20 {
                let out = est.update(&m, &Vector3::zeros(), DT).unwrap();
                prop_assert!((out.connection_point - r1).norm() < 1e-9 && (out.reflector - r2).norm() < 1e-9, "tick {}", k);
                prop_assert!(out.connection_point_velocity.norm() < 1e-9 && out.reflector_velocity.norm() < 1e-9, "tick {}", k);
                prop_assert!(out.theta.abs() < 1e-9 && out.phi.abs() < 1e-9);
            }
        }
    }

    #[test]
    fn at_rest_with_sensor_noise_the_errors_match_the_derived_bounds() {
        // σ_cable = 10 µm, σ_tracker = 5 µm, 1 kHz, at the start pose. The
        // true error covariance of the filter at rest (steady-state gain of
        // the default q's, no real process noise, per eigen-direction of
        // Σ n nᵀ) is: r1 5.64/5.64/4.96 µm, 3-D RMS 9.39 µm; r2
        // 1.49/1.49/2.68 µm, 3-D 3.41 µm; θ, φ σ = √(5.64² + 1.49²)/0.3 =
        // 19.45 µrad; θ̇, φ̇ σ = √(1.069² + 0.147²) mm/s / 0.3 m = 3.6 mrad/s.
        // With ~100 independent samples per axis in a second, the sample RMS
        // scatters by ~4 %: the bounds are ±20 %. The raw direct kinematics
        // (17.5 µm and 9.6 µm RMS) would fail them.
        let params = EstimatorParams::default();
        let mut s = sensors(&params, 10e-6, 5e-6, 11);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let (mut e1, mut e2, mut ea, mut er) = (vec![], vec![], vec![], vec![]);
        for k in 0..2000 {
            let out = est
                .update(&s.measure(&R1, &R2), &Vector3::zeros(), DT)
                .unwrap();
            if k >= 1000 {
                e1.push((out.connection_point - R1).norm());
                e2.push((out.reflector - R2).norm());
                ea.extend([out.theta, out.phi]);
                er.extend([out.theta_dot, out.phi_dot]);
            }
        }
        let (r1, r2, ra, rr) = (rms(&e1), rms(&e2), rms(&ea), rms(&er));
        eprintln!(
            "rest: r1 {:.2} µm, r2 {:.2} µm, angle {:.2} µrad, rate {:.3} mrad/s",
            r1 * 1e6,
            r2 * 1e6,
            ra * 1e6,
            rr * 1e3
        );
        assert!((7.5e-6..11.3e-6).contains(&r1), "r1 RMS {r1:e}");
        assert!((2.7e-6..4.1e-6).contains(&r2), "r2 RMS {r2:e}");
        assert!((15.5e-6..23.4e-6).contains(&ra), "angle RMS {ra:e}");
        assert!((2.9e-3..4.3e-3).contains(&rr), "rate RMS {rr:e}");
        // The filter's own covariance is an upper bound at rest (it assumes
        // process noise the plant does not have): 10.5 µm and 3.9 µm.
        let p1 = est
            .cable_filter()
            .covariance()
            .fixed_view::<3, 3>(0, 0)
            .trace()
            .sqrt();
        let p2 = est
            .tracker_filter()
            .covariance()
            .fixed_view::<3, 3>(0, 0)
            .trace()
            .sqrt();
        assert!(
            (p1 - 10.49e-6).abs() < 0.3e-6 && (p2 - 3.88e-6).abs() < 0.15e-6,
            "{p1:e} {p2:e}"
        );
    }

    /// Rigid translation of the hanging pendulum at 0.1 m/s from (-0.1, -0.05, 0.95).
    fn cv_pose(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let v = Vector3::new(0.08, 0.05, 0.0346);
        let v = v * (0.1 / v.norm());
        let r1 = Vector3::new(-0.1, -0.05, 0.95) + v * t;
        (r1, r1 - Vector3::z() * L, v)
    }

    #[test]
    fn constant_velocity_motion_has_no_lag() {
        // The constant-velocity model is exact here, so the steady-state lag
        // is zero. The filters start at rest (v = 0 vs 0.1 m/s, 2 σ of the
        // initial velocity spread); the initial error decays with the filter
        // poles (|z| < 0.9 per tick), so after 1 s a noise-free run is exact
        // to rounding: bound 1e-9 m.
        let params = EstimatorParams::default();
        let ideal = sensors(&params, 0.0, 0.0, 0);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let (r1, r2, v) = cv_pose(k as f64 * DT);
            let out = est
                .update(&ideal.exact(&r1, &r2), &Vector3::zeros(), DT)
                .unwrap();
            if k >= 1000 {
                worst = worst
                    .max((out.connection_point - r1).norm())
                    .max((out.reflector - r2).norm())
                    .max((out.connection_point_velocity - v).norm() * DT)
                    .max((out.reflector_velocity - v).norm() * DT);
            }
        }
        assert!(worst < 1e-9, "noise-free error {worst:e}");

        // With noise: the mean error along the motion over the second second
        // is the lag. Its sampling σ is ~σ_axis/√100: 0.6 µm for r1, 0.2 µm
        // for r2. Bounds 2 µm and 1 µm (a filter without a velocity state
        // would lag by v/ω ≈ 0.1/300 = 330 µm); mean velocity error 0.2 mm/s.
        let mut noisy = sensors(&params, 10e-6, 5e-6, 5);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let (mut lag1, mut lag2, mut dv) = (0.0, 0.0, Vector3::zeros());
        for k in 0..2000 {
            let (r1, r2, v) = cv_pose(k as f64 * DT);
            let out = est
                .update(&noisy.measure(&r1, &r2), &Vector3::zeros(), DT)
                .unwrap();
            if k >= 1000 {
                let u = v.normalize();
                lag1 += (r1 - out.connection_point).dot(&u) / 1000.0;
                lag2 += (r2 - out.reflector).dot(&u) / 1000.0;
                dv += (out.connection_point_velocity - v) / 1000.0;
            }
        }
        eprintln!(
            "cv lag: r1 {:.3} µm, r2 {:.3} µm, v1 {:.4} mm/s",
            lag1 * 1e6,
            lag2 * 1e6,
            dv.norm() * 1e3
        );
        assert!(lag1.abs() < 2e-6, "r1 lag {lag1:e}");
        assert!(lag2.abs() < 1e-6, "r2 lag {lag2:e}");
        assert!(dv.norm() < 0.2e-3, "mean velocity error {dv}");
    }

    #[test]
    fn the_acceleration_hint_removes_the_lag_of_an_accelerating_point() {
        // Cable filter alone, noise-free, 0.2 m/s² along x from rest for 0.5 s.
        // With the exact hint the model is exact: error < 1e-9 m. Without,
        // the steady lag of the discrete filter at the start pose is
        // 8.56 µm per m/s² (closed form of the error recursion): 1.71 µm;
        // the geometry changes little over the 2.5 cm travelled: ±15 %.
        let params = EstimatorParams::default();
        let geo = CableGeometry::new(params.pulleys);
        let a = Vector3::new(0.2, 0.0, 0.0);
        for hint in [true, false] {
            let mut f = CableEkf::new(params.pulleys, 10e-6, params.accel_psd_connection);
            f.initialize(&R1, &Vector3::zeros(), 0.05).unwrap();
            let mut err = Vector3::zeros();
            for k in 1..=500 {
                let t = k as f64 * DT;
                let p = R1 + a * (0.5 * t * t);
                f.predict(&if hint { a } else { Vector3::zeros() }, DT)
                    .unwrap();
                f.update(&geo.cable_lengths(&p).into()).unwrap();
                err = f.position() - p;
            }
            if hint {
                assert!(err.norm() < 1e-9, "with hint: {err}");
            } else {
                assert!((-err.x - 1.71e-6).abs() < 0.26e-6, "lag {:e}", -err.x);
                assert!(err.y.abs() < 0.1e-6 && err.z.abs() < 0.3e-6, "{err}");
            }
        }
    }

    fn swing_run(pendulum_prediction: bool) -> (f64, f64) {
        // Fixed pivot, reflector swinging (θ0 = 0.05, φ̇0 = 0.15 rad/s: an
        // ellipse), noise-free readings, filters tuned for the `sensors`
        // noise. Max angle and rate error over 0.5-2.5 s.
        let params = EstimatorParams {
            pendulum_prediction,
            ..Default::default()
        };
        let sens = sensors(&params, 0.0, 0.0, 0);
        let mut s = [0.05, 0.0, 0.0, 0.15];
        let (r2, _) = reflector_of(s);
        let mut est = StateEstimator::new(params, R1, r2).unwrap();
        let (mut ang, mut rate): (f64, f64) = (0.0, 0.0);
        for k in 0..2500 {
            let (r2, _) = reflector_of(s);
            let out = est
                .update(&sens.exact(&R1, &r2), &Vector3::zeros(), DT)
                .unwrap();
            if k >= 500 {
                ang = ang
                    .max((out.theta - s[0]).abs())
                    .max((out.phi - s[1]).abs());
                rate = rate
                    .max((out.theta_dot - s[2]).abs())
                    .max((out.phi_dot - s[3]).abs());
            }
            for _ in 0..10 {
                s = rk4(s, DT / 10.0, params.gravity);
            }
        }
        (ang, rate)
    }

    #[test]
    fn pendulum_prediction_tracks_a_swinging_reflector() {
        // With the pendulum model the only model error is the prediction's
        // discretisation (acceleration held over the tick, ~jerk·dt³/6 per
        // tick ≈ 1e-10 m): bound 1 µrad and 0.2 mrad/s. Without it the
        // reflector's 0.5 m/s² swing acceleration is unmodelled: lag ≈
        // 33 µm per m/s² (module doc) → ~16 µm, ~50 µrad; bound > 20 µrad.
        let (ang, rate) = swing_run(true);
        eprintln!(
            "swing with model: {:.3} µrad, {:.4} mrad/s",
            ang * 1e6,
            rate * 1e3
        );
        assert!(ang < 1e-6 && rate < 0.2e-3, "{ang:e} rad, {rate:e} rad/s");
        let (ang, rate) = swing_run(false);
        eprintln!(
            "swing without model: {:.3} µrad, {:.4} mrad/s",
            ang * 1e6,
            rate * 1e3
        );
        assert!(ang > 20e-6, "{ang:e} rad, {rate:e} rad/s");
    }

    /// The literal N-row EKF update, full 6×6 Joseph congruence: reference.
    fn reference_update<const N: usize>(
        anchors: &[Vector3<f64>; N],
        x: &mut SVector<f64, 6>,
        p: &mut SMatrix<f64, 6, 6>,
        ranges: &[f64; N],
        r: f64,
    ) {
        let mut h = SMatrix::<f64, N, 6>::zeros();
        let mut y = SVector::<f64, N>::zeros();
        let pos = x.fixed_rows::<3>(0).into_owned();
        for j in 0..N {
            let d = pos - anchors[j];
            h.fixed_view_mut::<1, 3>(j, 0)
                .copy_from(&(d / d.norm()).transpose());
            y[j] = ranges[j] - d.norm();
        }
        let rm = SMatrix::<f64, N, N>::identity() * r;
        let s = h * *p * h.transpose() + rm;
        let k = *p * h.transpose() * s.try_inverse().unwrap();
        let a = SMatrix::<f64, 6, 6>::identity() - k * h;
        *p = a * *p * a.transpose() + k * rm * k.transpose();
        *x += k * y;
    }

    fn compare_with_reference<const N: usize>(anchors: [Vector3<f64>; N], truth: Vector3<f64>) {
        let (sigma, q) = (10e-6, 1e-3);
        let mut f = RangeEkf::<N>::new(anchors, sigma, q);
        // A start with correlated, non-trivial covariance: a few steps of
        // an off-truth, moving state.
        f.initialize(
            &(truth + Vector3::new(3e-5, -2e-5, 1e-5)),
            &Vector3::new(0.01, 0.0, -0.02),
            0.05,
        )
        .unwrap();
        let mut x = SVector::<f64, 6>::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&f.position());
        x.fixed_rows_mut::<3>(3).copy_from(&f.velocity());
        let mut p = f.covariance();
        let fm = {
            let mut m = SMatrix::<f64, 6, 6>::identity();
            m.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(Matrix3::identity() * DT));
            m
        };
        let qm = {
            let mut m = SMatrix::<f64, 6, 6>::zeros();
            m.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(Matrix3::identity() * q * DT.powi(3) / 3.0));
            m.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(Matrix3::identity() * q * DT.powi(2) / 2.0));
            m.fixed_view_mut::<3, 3>(3, 0)
                .copy_from(&(Matrix3::identity() * q * DT.powi(2) / 2.0));
            m.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(Matrix3::identity() * q * DT));
            m
        };
        let acc = Vector3::new(0.1, -0.2, 0.05);
        for k in 0..20 {
            let t = (k + 1) as f64 * DT;
            let ranges: [f64; N] = anchors.map(|a| {
                (truth + Vector3::new(0.01, 0.0, -0.02) * t - a).norm() + 3e-6 * (k as f64).sin()
            });
            f.predict(&acc, DT).unwrap();
            f.update(&ranges).unwrap();
            let mut u = SVector::<f64, 6>::zeros();
            u.fixed_rows_mut::<3>(0).copy_from(&(acc * (0.5 * DT * DT)));
            u.fixed_rows_mut::<3>(3).copy_from(&(acc * DT));
            x = fm * x + u;
            p = fm * p * fm.transpose() + qm;
            reference_update(&anchors, &mut x, &mut p, &ranges, sigma * sigma);
            let dx = (f.position() - x.fixed_rows::<3>(0)).norm();
            let dv = (f.velocity() - x.fixed_rows::<3>(3)).norm();
            let dp = (f.covariance() - p).abs().max() / p.abs().max();
            assert!(
                dx < 1e-13 && dv < 1e-11 && dp < 1e-9,
                "N={N} tick {k}: dx {dx:e} dv {dv:e} dP {dp:e}"
            );
        }
    }

    #[test]
    fn reduced_update_equals_the_literal_n_row_joseph_ekf() {
        let params = EstimatorParams::default();
        compare_with_reference(params.pulleys, Vector3::new(0.1, -0.2, 0.9));
        compare_with_reference(params.trackers, Vector3::new(0.1, -0.2, 0.6));
    }

    #[test]
    fn ideal_sensors_keep_the_covariance_symmetric_positive_definite() {
        // σ = 0 (floored at 1 nm) over 10 s of a 0.2 m circle at 1 rad/s:
        // the dynamic range of P is ~1e12; P must stay exactly symmetric and
        // positive definite. With R this small the gain on the position is
        // 1 - R/P_pp,pred ≈ 1 - 1e-18/1e-14, so an unmodelled acceleration
        // (0.2 m/s² centripetal, unhinted; for r2 also the pendulum model,
        // which a rigidly carried reflector violates) leaves an error of
        // ~1e-4 · a dt²/2 = 1e-11 m. Bound 1e-10 m after the first ticks (the
        // first is off by 1.5e-8 m: it starts at rest, the truth at 0.2 m/s).
        let params = EstimatorParams {
            sigma_cable: 0.0,
            sigma_tracker: 0.0,
            ..Default::default()
        };
        let s = sensors(&params, 0.0, 0.0, 0);
        let pose = |t: f64| {
            let r1 = R1 + Vector3::new(0.2 * t.cos() - 0.2, 0.2 * t.sin(), 0.0);
            (r1, r1 - Vector3::z() * L)
        };
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..10_000 {
            let (r1, r2) = pose(k as f64 * DT);
            let out = est
                .update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
                .unwrap();
            if k >= 10 {
                worst = worst
                    .max((out.connection_point - r1).norm())
                    .max((out.reflector - r2).norm());
            }
        }
        assert!(worst < 1e-10, "{worst:e}");
        for p in [
            est.cable_filter().covariance(),
            est.tracker_filter().covariance(),
        ] {
            assert_eq!(p, p.transpose());
            let ev = p.symmetric_eigenvalues();
            assert!(ev.min() > 0.0, "{ev}");
            assert!(
                ev.max() / ev.min() > 1e9,
                "dynamic range {:e}",
                ev.max() / ev.min()
            );
        }
    }

    #[test]
    fn non_finite_input_is_refused_and_leaves_the_state_untouched() {
        let params = EstimatorParams::default();
        let mut s = sensors(&params, 10e-6, 5e-6, 3);
        let ms: Vec<_> = (0..50).map(|_| s.measure(&R1, &R2)).collect();
        let mut a = StateEstimator::new(params, R1, R2).unwrap();
        let mut b = StateEstimator::new(params, R1, R2).unwrap();
        for (k, m) in ms.iter().enumerate() {
            if k == 20 {
                let mut bad = *m;
                bad.tracker_paths[2] = f64::NAN;
                let before = (*b.last().unwrap(), b.cable_filter().covariance());
                let err = b.update(&bad, &Vector3::zeros(), DT).unwrap_err();
                assert!(
                    matches!(err, EstimatorError::NonFiniteMeasurement { which: "tracker path", index: 2, value } if value.is_nan()),
                    "{err}"
                );
                let mut bad = *m;
                bad.cable_lengths[0] = f64::INFINITY;
                assert!(matches!(
                    b.update(&bad, &Vector3::zeros(), DT),
                    Err(EstimatorError::NonFiniteMeasurement {
                        which: "cable length",
                        index: 0,
                        ..
                    })
                ));
                assert!(matches!(
                    b.update(m, &Vector3::new(f64::NAN, 0.0, 0.0), DT),
                    Err(EstimatorError::NonFiniteAcceleration(_))
                ));
                assert!(matches!(
                    b.update(m, &Vector3::zeros(), 0.0),
                    Err(EstimatorError::InvalidTimeStep(_))
                ));
                assert!(matches!(
                    b.update(m, &Vector3::zeros(), f64::NAN),
                    Err(EstimatorError::InvalidTimeStep(_))
                ));
                assert_eq!((*b.last().unwrap(), b.cable_filter().covariance()), before);
            }
            let ea = a.update(m, &Vector3::zeros(), DT).unwrap();
            let eb = b.update(m, &Vector3::zeros(), DT).unwrap();
            assert_eq!(ea, eb, "tick {k}");
        }
        // Also before the first fix.
        let mut c = StateEstimator::new(params, R1, R2).unwrap();
        let mut bad = ms[0];
        bad.cable_lengths[1] = f64::NAN;
        assert!(c.update(&bad, &Vector3::zeros(), DT).is_err());
        assert!(c.last().is_none());
    }

    #[test]
    fn reset_starts_again_from_the_next_measurement() {
        let params = EstimatorParams::default();
        let s = sensors(&params, 0.0, 0.0, 0);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        for k in 0..100 {
            let (r1, r2, _) = cv_pose(k as f64 * DT);
            est.update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
                .unwrap();
        }
        assert!(est.last().unwrap().connection_point_velocity.norm() > 0.09);
        // Jump elsewhere: after a reset the first estimate is the fix, at rest.
        let (r1, r2) = (Vector3::new(0.3, 0.2, 0.8), Vector3::new(0.3, 0.2, 0.5));
        est.reset(
            Vector3::new(0.25, 0.25, 0.85),
            Vector3::new(0.25, 0.25, 0.55),
        );
        assert!(est.last().is_none());
        let out = est
            .update(&s.exact(&r1, &r2), &Vector3::zeros(), DT)
            .unwrap();
        assert!(
            (out.connection_point - r1).norm() < 1e-12 && (out.reflector - r2).norm() < 1e-12,
            "{out:?}"
        );
        assert_eq!(out.connection_point_velocity, Vector3::zeros());
        assert_eq!(out.reflector_velocity, Vector3::zeros());
    }

    #[test]
    fn a_fix_on_the_wrong_side_of_the_tracker_plane_is_refused() {
        // All trackers at z = 0: the reflector's mirror image at z = -0.7 has
        // the same path lengths. A guess below the plane finds it; the rod
        // length check (|r2 - r1| = 1.7 m, not 0.3) refuses it.
        let params = EstimatorParams::default();
        let s = sensors(&params, 0.0, 0.0, 0);
        let mut est = StateEstimator::new(params, R1, Vector3::new(0.0, 0.0, -0.5)).unwrap();
        let err = est
            .update(&s.exact(&R1, &R2), &Vector3::zeros(), DT)
            .unwrap_err();
        assert!(
            matches!(
                err,
                EstimatorError::DirectKinematics {
                    sensor: "laser trackers",
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("1.7000"), "{err}");
        assert!(est.last().is_none());
    }

    #[test]
    fn range_direct_kinematics_matches_the_cable_robots() {
        let params = EstimatorParams::default();
        let geo = CableGeometry::new(params.pulleys);
        let p = Vector3::new(0.2, -0.1, 0.8);
        let l = geo.cable_lengths(&p);
        let a = range_direct_kinematics(&params.pulleys, &l.into(), &R1).unwrap();
        let b = geo.direct_kinematics(&l, &R1).unwrap();
        assert!((a - p).norm() < 1e-12 && (b - p).norm() < 1e-12, "{a} {b}");
        // Four trackers, inconsistent ranges (1 mm on one): the least-squares
        // point, whose residuals are orthogonal to the Jacobian's columns.
        let q = Vector3::new(0.1, 0.2, 0.6);
        let mut rng: [f64; 4] = params.trackers.map(|t| (q - t).norm());
        rng[1] += 1e-3;
        let x = range_direct_kinematics(&params.trackers, &rng, &R2).unwrap();
        let mut jtr = Vector3::zeros();
        for (t, r) in params.trackers.iter().zip(rng) {
            jtr += (x - t).normalize() * ((x - t).norm() - r);
        }
        assert!(
            jtr.norm() < 1e-14 && (x - q).norm() > 1e-4 && (x - q).norm() < 2e-3,
            "{jtr} {x}"
        );
        // An anchor as the guess, or no convergence: None, no panic.
        assert!(range_direct_kinematics(&params.trackers, &rng, &params.trackers[0]).is_none());
        assert!(range_direct_kinematics(&params.trackers, &[f64::NAN; 4], &R2).is_none());
    }

    #[test]
    fn nis_flags_an_outlier() {
        let params = EstimatorParams::default();
        let mut s = sensors(&params, 10e-6, 5e-6, 9);
        let mut est = StateEstimator::new(params, R1, R2).unwrap();
        let mut max_nis: f64 = 0.0;
        for _ in 0..1000 {
            est.update(&s.measure(&R1, &R2), &Vector3::zeros(), DT)
                .unwrap();
            max_nis = max_nis.max(est.tracker_filter().last_nis());
        }
        // χ²(4) exceeds 25 with probability 5e-5; the filter's S is
        // pessimistic at rest, so 1000 ticks stay below.
        assert!(max_nis < 25.0, "{max_nis}");
        let mut m = s.measure(&R1, &R2);
        m.tracker_paths[3] += 100e-6; // a 20 σ jump of one beam
        est.update(&m, &Vector3::zeros(), DT).unwrap();
        assert!(
            est.tracker_filter().last_nis() > 200.0,
            "{}",
            est.tracker_filter().last_nis()
        );
    }

    #[test]
    fn invalid_parameters_are_named() {
        let p = EstimatorParams {
            accel_psd_reflector: 0.0,
            ..Default::default()
        };
        let e = StateEstimator::new(p, R1, R2).unwrap_err();
        assert!(
            matches!(
                e,
                EstimatorError::InvalidParameter {
                    name: "accel_psd_reflector",
                    ..
                }
            ),
            "{e}"
        );
        let p = EstimatorParams {
            sigma_cable: -1e-6,
            ..Default::default()
        };
        let e = StateEstimator::new(p, R1, R2).unwrap_err();
        assert!(
            matches!(
                e,
                EstimatorError::InvalidParameter {
                    name: "sigma_cable",
                    ..
                }
            ),
            "{e}"
        );
        let mut p = EstimatorParams::default();
        p.trackers[1].x = f64::NAN;
        assert!(StateEstimator::new(p, R1, R2).is_err());
        assert!(EstimatorParams::default().validate().is_ok());
    }
}
