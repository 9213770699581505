//! The plant models of the paper's section 2: the 3-DoF connection-point model
//! (eq. 1-5) and the 5-DoF Lagrangian model of the connection point carrying a
//! spherical pendulum (eq. 9-21) in the singularity-free angles θ (about y) and
//! φ (about x).
//!
//! # Derivation of the 5-DoF model (the printed eq. 13 has sign errors)
//!
//! Generalised coordinates `q = [x, y, z, θ, φ]` (eq. 9). The connection point
//! is `r1 = [x, y, z]` (eq. 10) and the reflector `r2 = r1 + l e(θ, φ)` with the
//! rod direction (eq. 11)
//!
//! ```text
//! e   = [ sθ cφ,  sφ,  −cθ cφ ]
//! e_θ = ∂e/∂θ = [ cθ cφ,  0,   sθ cφ ]        |e_θ| = cφ
//! e_φ = ∂e/∂φ = [ −sθ sφ, cφ,  cθ sφ ]        |e_φ| = 1,  e·e_θ = e·e_φ = e_θ·e_φ = 0
//! ```
//!
//! so `ṙ2 = ṙ1 + l (e_θ θ̇ + e_φ φ̇)`. The transcription of the paper we work
//! from agrees with this term by term; printed versions are reported to carry
//! sign errors in eq. 13, so nothing here is copied from it: the tests check
//! `ṙ2` against a finite difference of `r2`, and the equations of motion
//! against the mass-matrix form and against energy conservation.
//!
//! For point masses, Lagrange's equations (eq. 20) with `T` of eq. 17, `V` of
//! eq. 18 and the generalised forces of eq. 14-16 (the cable resultant `F` acts
//! at `r1` only) are `Σ_i m_i (r̈_i − g)·∂r_i/∂q_j = Q_j`, with `g = [0, 0, −g]`:
//!
//! ```text
//! rows x, y, z:  m1 r̈1 + m2 r̈2 = F + (m1 + m2) g
//! row θ:         m2 (r̈2 − g)·l e_θ = 0
//! row φ:         m2 (r̈2 − g)·l e_φ = 0
//! r̈2 = r̈1 + l (e_θ θ̈ + e_φ φ̈ + a_c),   a_c = e_θθ θ̇² + 2 e_θφ θ̇ φ̇ + e_φφ φ̇²
//! ```
//!
//! The angle rows give `θ̈ = e_θ·(g − r̈1 − l a_c) / (l c²φ)` and
//! `φ̈ = e_φ·(g − r̈1 − l a_c) / l`. Because `e_θ/cφ`, `e_φ` and `e` are
//! orthonormal, `l (e_θ θ̈ + e_φ φ̈) = P (g − r̈1 − l a_c)` with the projector
//! `P = I − e eᵀ`, and `e·a_c = −(c²φ θ̇² + φ̇²) = −ω²`. The translational rows
//! then read
//!
//! ```text
//! (m1 I + m2 e eᵀ) r̈1 = F + m1 g + m2 e (e·g + l ω²)
//! r̈1 = (1/m1) (I − μ e eᵀ) (F + m1 g + m2 e (e·g + l ω²)),   μ = m2 / (m1 + m2)
//! ```
//!
//! (Sherman–Morrison). `m2 (l ω² + e·(g − r̈1))` is the rod force. This closed
//! form costs a few dozen flops; [`mass_matrix`] and [`bias_forces`] give the
//! textbook `M(q) q̈ = Q − h(q, q̇)` form of the same equations, and the tests
//! check one against the other and against energy conservation.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Parameters of the 5-DoF model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendulumParams {
    /// Mass of the connection point and platform, kg.
    pub m1: f64,
    /// Mass of the reflector, kg.
    pub m2: f64,
    /// Rod length, m.
    pub l: f64,
    /// Gravitational acceleration (along −z), m/s².
    pub g: f64,
}

/// State of the 5-DoF model in the order of eq. 43:
/// `[x, y, z, θ, φ, ẋ, ẏ, ż, θ̇, φ̇]`.
pub type PendulumState = SVector<f64, 10>;

/// Rod direction `e(θ, φ)` and its partial derivatives `e_θ`, `e_φ`.
#[inline]
pub fn rod_direction(theta: f64, phi: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    (
        Vector3::new(st * cp, sp, -ct * cp),
        Vector3::new(ct * cp, 0.0, st * cp),
        Vector3::new(-st * sp, cp, ct * sp),
    )
}

/// The sines and cosines of the pendulum angles θ and φ: what eq. 11 and
/// the equations of motion need of them. [`Trig::near`] turns them into
/// those of angles a small step away without a trigonometric call, so a
/// plant step takes one `sin_cos` per angle instead of one per RK4 stage
/// ([`crate::sim::CableRobot::step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trig {
    /// `sin θ`.
    pub st: f64,
    /// `cos θ`.
    pub ct: f64,
    /// `sin φ`.
    pub sp: f64,
    /// `cos φ`.
    pub cp: f64,
}

/// Largest step `|δ|` (rad) [`Trig::near`] takes by its series; beyond it
/// it calls `sin_cos`. At 1e-2 the series' first dropped terms,
/// `δ⁷/5040` and `δ⁸/40320`, are below 2e-18: under the rounding of the
/// angle-addition formulas that follow (1e-16).
pub const TRIG_SERIES_MAX: f64 = 1e-2;

impl Trig {
    /// The sines and cosines of `theta`, `phi`.
    #[inline]
    pub fn of(theta: f64, phi: f64) -> Self {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        Self { st, ct, sp, cp }
    }

    /// Those of `θ + dθ`, `φ + dφ` from these of `θ`, `φ`: the angle
    /// addition formulas with `sin δ`, `cos δ` from their Taylor series
    /// (to `δ⁵` and `δ⁶`) where `|δ| ≤` [`TRIG_SERIES_MAX`], agreeing with
    /// `sin_cos` of the new angle to a few units of the last place;
    /// `theta`, `phi` (the new angles) are used where a step is larger.
    #[inline]
    pub fn near(&self, d_theta: f64, d_phi: f64, theta: f64, phi: f64) -> Self {
        #[inline]
        fn step(s0: f64, c0: f64, d: f64, at: f64) -> (f64, f64) {
            if d == 0.0 {
                return (s0, c0);
            }
            if d.abs() > TRIG_SERIES_MAX {
                return at.sin_cos();
            }
            // The series' coefficients as products (a division costs
            // several multiplications' time).
            let d2 = d * d;
            let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
            let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
            (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
        }
        let (st, ct) = step(self.st, self.ct, d_theta, theta);
        let (sp, cp) = step(self.sp, self.cp, d_phi, phi);
        Self { st, ct, sp, cp }
    }

    /// The rod direction `e` (eq. 11).
    #[inline]
    pub fn rod(&self) -> Vector3<f64> {
        Vector3::new(self.st * self.cp, self.sp, -self.ct * self.cp)
    }
}

/// Angles `(θ, φ)` of a rod direction (any length): the inverse of eq. 11,
/// `φ = asin(e_y)`, `θ = atan2(e_x, −e_z)`.
#[inline]
pub fn angles_of(d: &Vector3<f64>) -> (f64, f64) {
    let e = d.normalize();
    (e.x.atan2(-e.z), e.y.clamp(-1.0, 1.0).asin())
}

impl PendulumParams {
    /// Position of the connection point `r1` (eq. 10).
    #[inline]
    pub fn connection_point(s: &PendulumState) -> Vector3<f64> {
        Vector3::new(s[0], s[1], s[2])
    }

    /// Position of the reflector `r2` (eq. 11).
    #[inline]
    pub fn reflector(&self, s: &PendulumState) -> Vector3<f64> {
        let (e, _, _) = rod_direction(s[3], s[4]);
        Self::connection_point(s) + self.l * e
    }

    /// Velocity of the reflector `ṙ2` (eq. 13, derived in the module doc).
    #[inline]
    pub fn reflector_velocity(&self, s: &PendulumState) -> Vector3<f64> {
        let (_, et, ep) = rod_direction(s[3], s[4]);
        Vector3::new(s[5], s[6], s[7]) + self.l * (et * s[8] + ep * s[9])
    }

    /// State at rest with the connection point at `r1` and the rod hanging straight down.
    pub fn rest_at(r1: &Vector3<f64>) -> PendulumState {
        let mut s = PendulumState::zeros();
        s[0] = r1.x;
        s[1] = r1.y;
        s[2] = r1.z;
        s
    }

    /// Kinetic plus potential energy `T + V` (eq. 17-18).
    pub fn energy(&self, s: &PendulumState) -> f64 {
        let v1 = Vector3::new(s[5], s[6], s[7]);
        let v2 = self.reflector_velocity(s);
        let r2 = self.reflector(s);
        0.5 * self.m1 * v1.norm_squared()
            + 0.5 * self.m2 * v2.norm_squared()
            + self.g * (self.m1 * s[2] + self.m2 * r2.z)
    }

    /// Accelerations `(r̈1, θ̈, φ̈)` of the 5-DoF model for the resultant cable force `f`
    /// at the connection point (closed form derived in the module doc; eq. 21).
    #[inline]
    pub fn accelerations(&self, s: &PendulumState, f: &Vector3<f64>) -> (Vector3<f64>, f64, f64) {
        self.accelerations_loaded(s, f, &Vector3::zeros())
    }

    /// [`PendulumParams::accelerations`] with a force `f2` acting on the
    /// reflector besides gravity (a surface that still carries part of a
    /// gripped payload). Its generalised forces `f2·∂r2/∂q` enter exactly
    /// as a change of the reflector's gravity, `g → g + f2/m2`, in every
    /// row of the derivation above.
    #[inline]
    pub fn accelerations_loaded(
        &self,
        s: &PendulumState,
        f: &Vector3<f64>,
        f2: &Vector3<f64>,
    ) -> (Vector3<f64>, f64, f64) {
        self.accelerations_trig(s, &Trig::of(s[3], s[4]), f, f2)
    }

    /// [`PendulumParams::accelerations_loaded`] with the sines and cosines
    /// of the state's angles given (`trig`, those of `s[3]`, `s[4]`).
    #[inline]
    pub fn accelerations_trig(
        &self,
        s: &PendulumState,
        trig: &Trig,
        f: &Vector3<f64>,
        f2: &Vector3<f64>,
    ) -> (Vector3<f64>, f64, f64) {
        let (td, pd) = (s[8], s[9]);
        let Trig { st, ct, sp, cp } = *trig;
        let e = Vector3::new(st * cp, sp, -ct * cp);
        let e_t = Vector3::new(ct * cp, 0.0, st * cp);
        let e_p = Vector3::new(-st * sp, cp, ct * sp);
        let e_tt = Vector3::new(-st * cp, 0.0, ct * cp);
        let e_tp = Vector3::new(-ct * sp, 0.0, -st * sp);
        let e_pp = -e;
        let a_c = e_tt * (td * td) + e_tp * (2.0 * td * pd) + e_pp * (pd * pd);
        let omega2 = cp * cp * td * td + pd * pd;
        let gv = Vector3::new(0.0, 0.0, -self.g);
        let (m1, m2, l) = (self.m1, self.m2, self.l);
        // Reciprocals: one division each instead of one per component.
        let g2 = gv + f2 * (1.0 / m2);
        let mu = m2 / (m1 + m2);
        let rhs = f + gv * m1 + e * (m2 * (e.dot(&g2) + l * omega2));
        let acc1 = (rhs - e * (mu * e.dot(&rhs))) * (1.0 / m1);
        let w = g2 - acc1 - a_c * l;
        let thdd = e_t.dot(&w) / (l * cp * cp);
        let phdd = e_p.dot(&w) / l;
        (acc1, thdd, phdd)
    }

    /// `ẋ = f(x, F)` of the 5-DoF model, with the resultant cable force `f` at `r1`.
    #[inline]
    pub fn derivatives(&self, s: &PendulumState, f: &Vector3<f64>) -> PendulumState {
        self.derivatives_loaded(s, f, &Vector3::zeros())
    }

    /// [`PendulumParams::derivatives`] with a force `f2` on the reflector
    /// ([`PendulumParams::accelerations_loaded`]).
    #[inline]
    pub fn derivatives_loaded(
        &self,
        s: &PendulumState,
        f: &Vector3<f64>,
        f2: &Vector3<f64>,
    ) -> PendulumState {
        let (a, thdd, phdd) = self.accelerations_loaded(s, f, f2);
        state_derivative(s, &a, thdd, phdd)
    }

    /// The force the rod exerts on the connection point, along `e`
    /// (`m2 (l ω² + e·(g − r̈1))` times `e`): the pendulum's disturbance on the
    /// position loop of the paper's figure 5.
    pub fn rod_force(&self, s: &PendulumState, f: &Vector3<f64>) -> Vector3<f64> {
        let (acc1, _, _) = self.accelerations(s, f);
        let (e, _, _) = rod_direction(s[3], s[4]);
        let omega2 = s[4].cos().powi(2) * s[8] * s[8] + s[9] * s[9];
        let gv = Vector3::new(0.0, 0.0, -self.g);
        e * (self.m2 * (self.l * omega2 + e.dot(&(gv - acc1))))
    }

    /// Linearization at the hanging equilibrium (eq. 42-44): `ẋ_p = A x_p + B u_p`
    /// with `x_p` in the order of eq. 43 and `u_p = [F_x, F_y, F_z]` the deviation
    /// of the resultant force from the static `(m1 + m2) g` upward. Derived from the
    /// closed form above; the tests check it against finite differences.
    pub fn linearize_hanging(&self) -> (SMatrix<f64, 10, 10>, SMatrix<f64, 10, 3>) {
        let (m1, m2, l, g) = (self.m1, self.m2, self.l, self.g);
        let mut a = SMatrix::<f64, 10, 10>::zeros();
        let mut b = SMatrix::<f64, 10, 3>::zeros();
        for i in 0..5 {
            a[(i, i + 5)] = 1.0;
        }
        let w2 = g * (m1 + m2) / (m1 * l);
        // ẍ = (F_x + m2 g θ)/m1, ÿ = (F_y + m2 g φ)/m1, z̈ = F_z/(m1 + m2)
        a[(5, 3)] = m2 * g / m1;
        a[(6, 4)] = m2 * g / m1;
        b[(5, 0)] = 1.0 / m1;
        b[(6, 1)] = 1.0 / m1;
        b[(7, 2)] = 1.0 / (m1 + m2);
        // θ̈ = −w² θ − F_x/(m1 l), φ̈ = −w² φ − F_y/(m1 l)
        a[(8, 3)] = -w2;
        a[(9, 4)] = -w2;
        b[(8, 0)] = -1.0 / (m1 * l);
        b[(9, 1)] = -1.0 / (m1 * l);
        (a, b)
    }
}

/// Mass matrix `M(q)` of the 5-DoF model (the Lagrangian form `M q̈ + h = Q`).
pub fn mass_matrix(p: &PendulumParams, q: &SVector<f64, 5>) -> SMatrix<f64, 5, 5> {
    let (_, et, ep) = rod_direction(q[3], q[4]);
    let mut m = SMatrix::<f64, 5, 5>::zeros();
    let mt = p.m1 + p.m2;
    for i in 0..3 {
        m[(i, i)] = mt;
        m[(i, 3)] = p.m2 * p.l * et[i];
        m[(i, 4)] = p.m2 * p.l * ep[i];
        m[(3, i)] = m[(i, 3)];
        m[(4, i)] = m[(i, 4)];
    }
    m[(3, 3)] = p.m2 * p.l * p.l * q[4].cos().powi(2);
    m[(4, 4)] = p.m2 * p.l * p.l;
    m
}

/// Generalised forces minus velocity and gravity terms: the right-hand side
/// `Q − h(q, q̇)` of `M(q) q̈ = Q − h(q, q̇)`, for the cable resultant `f` at `r1`.
pub fn bias_forces(p: &PendulumParams, s: &PendulumState, f: &Vector3<f64>) -> SVector<f64, 5> {
    let (theta, phi, td, pd) = (s[3], s[4], s[8], s[9]);
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    let (e, et, ep) = rod_direction(theta, phi);
    let e_tt = Vector3::new(-st * cp, 0.0, ct * cp);
    let e_tp = Vector3::new(-ct * sp, 0.0, -st * sp);
    let a_c = e_tt * (td * td) + e_tp * (2.0 * td * pd) - e * (pd * pd);
    let gv = Vector3::new(0.0, 0.0, -p.g);
    let lin = f + gv * (p.m1 + p.m2) - a_c * (p.m2 * p.l);
    let ang = gv - a_c * p.l;
    SVector::<f64, 5>::new(
        lin.x,
        lin.y,
        lin.z,
        p.m2 * p.l * et.dot(&ang),
        p.m2 * p.l * ep.dot(&ang),
    )
}

/// The 3-DoF connection-point model of section 2.1 (eq. 1-5): a point mass `m`
/// pulled by three cables, state `[x, y, z, v_x, v_y, v_z]` (eq. 2), input the
/// cable forces (eq. 4), output the position (eq. 8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassModel {
    /// The mass, kg.
    pub m: f64,
    /// Gravitational acceleration, m/s².
    pub g: f64,
}

impl PointMassModel {
    /// `ẋ = a(x) + B(x) u` (eq. 1) with `a(x)` of eq. 3 and `B(x)` of eq. 5:
    /// the unit matrix `U(x)` of the cable directions (columns) over `m`.
    pub fn derivatives(
        &self,
        s: &SVector<f64, 6>,
        unit_matrix: &Matrix3<f64>,
        cable_forces: &Vector3<f64>,
    ) -> SVector<f64, 6> {
        let acc = unit_matrix * cable_forces / self.m + Vector3::new(0.0, 0.0, -self.g);
        SVector::<f64, 6>::new(s[3], s[4], s[5], acc.x, acc.y, acc.z)
    }
}

/// One classic Runge–Kutta step of `ẋ = f(x)` with step `h`.
#[inline]
pub fn rk4<const N: usize>(
    x: &SVector<f64, N>,
    h: f64,
    mut f: impl FnMut(&SVector<f64, N>) -> SVector<f64, N>,
) -> SVector<f64, N> {
    let k1 = f(x);
    let k2 = f(&(x + k1 * (0.5 * h)));
    let k3 = f(&(x + k2 * (0.5 * h)));
    let k4 = f(&(x + k3 * h));
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// `n` bare steps of the 5-DoF model (eq. 1-5 by [`rk4`], step `h`) under
/// constant forces `f`, from `s`: no drives, sensors, estimator or
/// controller. The yardstick a closed-loop tick is measured against
/// (`cabletwin experiment throughput`); here, so it is built as the closed
/// loop is (this crate's optimisation, not the caller's).
#[inline(never)]
pub fn bare_steps(
    p: &PendulumParams,
    mut s: PendulumState,
    f: &Vector3<f64>,
    h: f64,
    n: u64,
) -> PendulumState {
    for _ in 0..n {
        s = rk4(&s, h, |x| p.derivatives(x, f));
    }
    s
}

/// `ẋ` of the 10-state model: the velocities of `s` (its rows 5–9), then
/// the connection point's acceleration `a` and the angles' `θ̈`, `φ̈`.
#[inline]
pub(crate) fn state_derivative(
    s: &PendulumState,
    a: &Vector3<f64>,
    thdd: f64,
    phdd: f64,
) -> PendulumState {
    let mut d = PendulumState::zeros();
    d.fixed_rows_mut::<5>(0).copy_from(&s.fixed_rows::<5>(5));
    d[5] = a.x;
    d[6] = a.y;
    d[7] = a.z;
    d[8] = thdd;
    d[9] = phdd;
    d
}

/// Everything the controller needs from the sensors, one control period:
/// the estimator's output ([`crate::estimator`]), or the simulated plant's
/// own state where it is sensed exactly.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_steps_are_rk4_steps() {
        let f = Vector3::new(0.01, 0.0, (P.m1 + P.m2) * P.g);
        let mut s = PendulumParams::rest_at(&Vector3::new(0.0, 0.0, 1.0));
        s[3] = 0.01;
        let mut by_hand = s;
        for _ in 0..10 {
            by_hand = rk4(&by_hand, 1e-3, |x| P.derivatives(x, &f));
        }
        assert_eq!(bare_steps(&P, s, &f, 1e-3, 10), by_hand);
    }

    /// The sines and cosines a small step away agree with `sin_cos` of the
    /// new angles to a few units of the last place, on both sides of the
    /// series' limit (beyond it `near` calls `sin_cos` itself).
    #[test]
    fn trig_near_is_sin_cos_of_the_new_angles() {
        for (theta, phi) in [(0.0, 0.0), (0.3, -0.2), (-2.9, 1.4), (1.0e-7, -3.0e-9)] {
            let base = Trig::of(theta, phi);
            for d in [0.0, 1e-12, -3e-6, 4e-4, -0.0099, 0.01, 0.02, -0.7] {
                let (dt, dp) = (d, -0.5 * d);
                let near = base.near(dt, dp, theta + dt, phi + dp);
                let exact = Trig::of(theta + dt, phi + dp);
                for (a, b) in [
                    (near.st, exact.st),
                    (near.ct, exact.ct),
                    (near.sp, exact.sp),
                    (near.cp, exact.cp),
                ] {
                    assert!((a - b).abs() < 1e-15, "θ {theta} φ {phi} δ {d}: {a} vs {b}");
                }
            }
        }
    }

    const P: PendulumParams = PendulumParams {
        m1: 0.5,
        m2: 0.2,
        l: 0.3,
        g: 9.81,
    };

    fn state(v: [f64; 10]) -> PendulumState {
        PendulumState::from_column_slice(&v)
    }

    #[test]
    fn closed_form_equals_mass_matrix_form() {
        for v in [
            [0.1, -0.2, 1.0, 0.3, -0.4, 0.2, 0.1, -0.3, 1.5, -0.7],
            [0.0, 0.0, 1.0, -1.0, 0.9, 0.0, 0.0, 0.0, 2.0, 3.0],
            [0.4, 0.1, 0.5, 2.0, -1.2, -1.0, 0.5, 0.2, -0.5, 0.1],
        ] {
            let s = state(v);
            let f = Vector3::new(0.3, -1.2, 7.5);
            let (a, td, pd) = P.accelerations(&s, &f);
            let q = SVector::<f64, 5>::from_column_slice(&v[..5]);
            let m = mass_matrix(&P, &q);
            let qdd = m.lu().solve(&bias_forces(&P, &s, &f)).unwrap();
            let closed = SVector::<f64, 5>::new(a.x, a.y, a.z, td, pd);
            assert!((qdd - closed).abs().max() < 1e-10, "{qdd} vs {closed}");
        }
    }

    /// A force on the reflector enters as the generalised forces
    /// `J2ᵀ f2`, `J2 = ∂r2/∂q = [I, l e_θ, l e_φ]`, of the mass-matrix form.
    #[test]
    fn a_force_on_the_reflector_enters_through_its_jacobian() {
        for v in [
            [0.1, -0.2, 1.0, 0.3, -0.4, 0.2, 0.1, -0.3, 1.5, -0.7],
            [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.4, 0.1, 0.5, 2.0, -1.2, -1.0, 0.5, 0.2, -0.5, 0.1],
        ] {
            let s = state(v);
            let f = Vector3::new(0.3, -1.2, 7.5);
            let f2 = Vector3::new(-0.4, 0.25, 1.7);
            let (a, td, pd) = P.accelerations_loaded(&s, &f, &f2);
            let q = SVector::<f64, 5>::from_column_slice(&v[..5]);
            let (_, et, ep) = rod_direction(q[3], q[4]);
            let mut rhs = bias_forces(&P, &s, &f);
            for i in 0..3 {
                rhs[i] += f2[i];
            }
            rhs[3] += P.l * et.dot(&f2);
            rhs[4] += P.l * ep.dot(&f2);
            let qdd = mass_matrix(&P, &q).lu().solve(&rhs).unwrap();
            let closed = SVector::<f64, 5>::new(a.x, a.y, a.z, td, pd);
            assert!((qdd - closed).abs().max() < 1e-10, "{qdd} vs {closed}");
        }
        // The reflector's weight carried by a support: the robot at rest
        // needs no cable force for it.
        let s = PendulumParams::rest_at(&Vector3::new(0.0, 0.0, 1.0));
        let f = Vector3::new(0.0, 0.0, P.m1 * P.g);
        let (a, td, pd) = P.accelerations_loaded(&s, &f, &Vector3::new(0.0, 0.0, P.m2 * P.g));
        assert!(a.norm() < 1e-12 && td.abs() < 1e-12 && pd.abs() < 1e-12);
    }

    #[test]
    fn reflector_velocity_is_the_derivative_of_its_position() {
        let s = state([0.1, -0.2, 1.0, 0.3, -0.4, 0.2, 0.1, -0.3, 1.5, -0.7]);
        let h = 1e-6;
        let mut sp = s;
        let mut sm = s;
        for i in 0..5 {
            sp[i] += h * s[i + 5];
            sm[i] -= h * s[i + 5];
        }
        let fd = (P.reflector(&sp) - P.reflector(&sm)) / (2.0 * h);
        assert!((fd - P.reflector_velocity(&s)).norm() < 1e-8);
    }

    #[test]
    fn energy_is_conserved_without_cable_force_for_10_s() {
        let s0 = state([0.0, 0.0, 1.0, 0.4, -0.3, 0.1, -0.2, 0.5, 1.0, 0.8]);
        let e0 = P.energy(&s0);
        let h = 1e-3;
        let mut s = s0;
        let mut worst = 0.0f64;
        for _ in 0..10_000 {
            s = rk4(&s, h, |x| P.derivatives(x, &Vector3::zeros()));
            worst = worst.max((P.energy(&s) - e0).abs());
        }
        // RK4 at 1 kHz on a system with ~6 rad/s dynamics: drift ~ (ωh)^4.
        assert!(
            worst / e0.abs() < 1e-9,
            "relative drift {}",
            worst / e0.abs()
        );
        // And the rod keeps its length (trivially, by construction) while the
        // system free-falls: the centre of mass accelerates at -g.
    }

    /// Zero crossings of θ give the period of small oscillations.
    fn measured_frequency(
        mut s: PendulumState,
        force: impl Fn(&PendulumState) -> Vector3<f64>,
    ) -> f64 {
        let h = 1e-4;
        let mut crossings = Vec::new();
        let mut t = 0.0;
        let mut last = s[3];
        while crossings.len() < 11 && t < 30.0 {
            let f = force(&s);
            s = rk4(&s, h, |x| P.derivatives(x, &f));
            t += h;
            if last < 0.0 && s[3] >= 0.0 {
                // linear interpolation of the crossing time
                crossings.push(t - h * s[3] / (s[3] - last));
            }
            last = s[3];
        }
        let periods = (crossings[10] - crossings[0]) / 10.0;
        2.0 * std::f64::consts::PI / periods
    }

    #[test]
    fn small_oscillation_with_held_connection_point_is_sqrt_g_over_l() {
        // Holding the connection point: the cable force cancels its acceleration
        // exactly (computed from the 5-DoF model itself).
        let mut s = PendulumParams::rest_at(&Vector3::new(0.0, 0.0, 1.0));
        s[3] = 1e-3;
        let hold = |x: &PendulumState| {
            // Force with r̈1 = 0: F = -m1 g - rod force on m1 at r̈1 = 0.
            let (e, _, _) = rod_direction(x[3], x[4]);
            let omega2 = x[4].cos().powi(2) * x[8] * x[8] + x[9] * x[9];
            let gv = Vector3::new(0.0, 0.0, -P.g);
            let rod = e * (P.m2 * (P.l * omega2 + e.dot(&gv)));
            -(gv * P.m1) - rod
        };
        let w = measured_frequency(s, hold);
        let expect = (P.g / P.l).sqrt();
        assert!((w - expect).abs() / expect < 1e-4, "{w} vs {expect}");
    }

    #[test]
    fn small_oscillation_with_free_horizontal_point_is_the_two_mass_frequency() {
        let mut s = PendulumParams::rest_at(&Vector3::new(0.0, 0.0, 1.0));
        s[3] = 1e-3;
        // Vertical support only: F = (m1 + m2) g along z.
        let f = Vector3::new(0.0, 0.0, (P.m1 + P.m2) * P.g);
        let w = measured_frequency(s, |_| f);
        let expect = (P.g * (P.m1 + P.m2) / (P.m1 * P.l)).sqrt();
        assert!((w - expect).abs() / expect < 1e-3, "{w} vs {expect}");
    }

    #[test]
    fn linearization_matches_finite_differences() {
        let (a, b) = P.linearize_hanging();
        let s0 = PendulumParams::rest_at(&Vector3::new(0.1, 0.2, 1.0));
        let f0 = Vector3::new(0.0, 0.0, (P.m1 + P.m2) * P.g);
        let h = 1e-6;
        for j in 0..10 {
            let mut sp = s0;
            let mut sm = s0;
            sp[j] += h;
            sm[j] -= h;
            let col = (P.derivatives(&sp, &f0) - P.derivatives(&sm, &f0)) / (2.0 * h);
            assert!((col - a.column(j)).abs().max() < 1e-6, "A col {j}: {col}");
        }
        for j in 0..3 {
            let mut fp = f0;
            let mut fm = f0;
            fp[j] += h;
            fm[j] -= h;
            let col = (P.derivatives(&s0, &fp) - P.derivatives(&s0, &fm)) / (2.0 * h);
            assert!((col - b.column(j)).abs().max() < 1e-6, "B col {j}: {col}");
        }
    }

    #[test]
    fn angles_of_inverts_rod_direction() {
        for (t, p) in [(0.1, -0.05), (-1.2, 0.7), (0.0, 0.0), (2.5, 1.3)] {
            let (e, _, _) = rod_direction(t, p);
            let (t2, p2) = angles_of(&(e * 3.0));
            assert!((t - t2).abs() < 1e-12 && (p - p2).abs() < 1e-12);
        }
    }

    #[test]
    fn point_mass_model_hovers_on_its_static_forces() {
        let geo = crate::config::Config::default().geometry();
        let p = Vector3::new(0.0, 0.0, 1.0);
        let m = PointMassModel { m: 0.7, g: 9.81 };
        let f = geo
            .feasible_forces(&p, 0.7, 9.81, &Vector3::zeros(), 0.5, 50.0)
            .unwrap();
        let s = SVector::<f64, 6>::new(p.x, p.y, p.z, 0.0, 0.0, 0.0);
        let d = m.derivatives(&s, &geo.unit_matrix(&p), &f);
        assert!(d.abs().max() < 1e-12, "{d}");
    }
}
