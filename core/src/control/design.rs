//! Design and stability check of the coupled controller.
//!
//! [`Design::new`] turns validated [`Gains`] into everything the control law
//! needs: the linearized plant `A, B` (eq. 42-44) for the controller's model
//! masses, the model the LQR is solved on (`design_A, design_B`), `Q, R`, the
//! gain `K` (eq. 45-46) and its selected columns, and the eigenvalues of the
//! whole coupled loop. It refuses gains whose coupled loop is not stable.
//!
//! # The coupled linear loop
//!
//! Deviations from the hanging equilibrium, reference at rest. States:
//!
//! | states | block |
//! | --- | --- |
//! | `x_p` = `[x y z θ φ ẋ ẏ ż θ̇ φ̇]` | plant (eq. 43) |
//! | `η` (3) | output-feedback integrator, `η̇ = w − y` (if `k_I > 0`) |
//! | `ξ` (3) | low-pass "integrator" of the damping (free-plant design) |
//! | `θ_lp, φ_lp` | high-pass filter states (if enabled) |
//! | `ζ` (3, or 1 for z without damping) | reflector integral, `ζ̇ = −r2` (if `k_i,p > 0`) |
//! | `F` (3) | force lag of the drives (if `τ > 0`) |
//!
//! with `u* = −K [y − w, θ − θ_lp, φ − φ_lp, ẏ, θ̇, φ̇]` (connection-point
//! columns zero in the free-plant design), `w = k_i,p ζ`, `ẇ = ξ`,
//! `v = u*/m + a1 (ẇ − ẏ) + a0 (w − y) + k_I η` and the drive force `m v`.
//!
//! The loop is accepted when every eigenvalue has real part below
//! `−COUPLED_MARGIN`; with the damping off the pendulum is undamped by
//! design, so its two pairs may sit on the imaginary axis (|Re| ≤ 1e-6).

use nalgebra::{Complex, DMatrix, SMatrix};

use crate::config::gains::{DampingDesign, Gains, GainsError};
use crate::config::ControllerKind;
use crate::lqr;
use crate::plant::PendulumParams;

/// The masses and rod of the controller's model (equal to the plant's unless
/// an experiment varies them, as the paper's section 5 does).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelParams {
    /// `m1` of the robot in use (the plant `A`, `B` and the coupled check), kg.
    pub plant_m1: f64,
    /// `m2` of the robot in use, kg.
    pub plant_m2: f64,
    /// Mass in `D(x)` (eq. 31): the whole endeffector, kg.
    pub position_mass: f64,
    /// `m1` in the damping design, kg.
    pub damping_m1: f64,
    /// `m2` in the damping design, kg.
    pub damping_m2: f64,
    /// Rod length, m.
    pub l: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Drive force lag assumed in the stability check, s.
    pub force_lag: f64,
}

impl ModelParams {
    /// The nominal model of a config: the plant's own masses.
    pub fn nominal(cfg: &crate::config::Config) -> Self {
        Self {
            plant_m1: cfg.m1,
            plant_m2: cfg.m2,
            position_mass: cfg.m1 + cfg.m2,
            damping_m1: cfg.m1,
            damping_m2: cfg.m2,
            l: cfg.l,
            g: cfg.g,
            force_lag: cfg.effective_sensors().force_lag_s,
        }
    }
}

/// A designed controller: matrices of `GET /api/gains/lqr` and the coupled check.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The plant linearized at the hanging equilibrium (eq. 42-44), 10×10.
    pub a: DMatrix<f64>,
    /// Its input matrix, 10×3 (input `[Fx Fy Fz]`).
    pub b: DMatrix<f64>,
    /// The model the LQR is solved on, 10×10.
    pub design_a: DMatrix<f64>,
    /// Its input matrix, 10×3.
    pub design_b: DMatrix<f64>,
    /// State weight, 10×10.
    pub q: DMatrix<f64>,
    /// Input weight, 3×3.
    pub r: DMatrix<f64>,
    /// LQR gain, 3×10, `u_p = −K x_p`.
    pub k: DMatrix<f64>,
    /// The gain the damping applies, on `[y − w, θ_hp, φ_hp, ẏ − ẇ, θ̇, φ̇]`:
    /// `K` with its connection-point columns set to zero for the free-plant
    /// design (control signal selection), all of `K` for the position-loop design.
    pub k_applied: SMatrix<f64, 3, 10>,
    /// Whether the damping's low-pass integral feeds the velocity reference.
    pub velocity_path: bool,
    /// Eigenvalues of the coupled closed loop, least damped first.
    pub coupled_eigenvalues: Vec<Complex<f64>>,
}

/// Smallest stability margin (1/s) the coupled loop must keep: its slowest
/// eigenvalue must have real part below `−COUPLED_MARGIN`.
pub const COUPLED_MARGIN: f64 = 1e-3;

impl Design {
    /// Designs the controller for `gains` on `model`, or says why not.
    pub fn new(gains: &Gains, model: &ModelParams) -> Result<Self, GainsError> {
        gains.validate()?;
        // The robot in use, and the controller's model of it for the damping design.
        let (a, b) = linearized(model.plant_m1, model.plant_m2, model);
        let (a_m, b_m) = linearized(model.damping_m1, model.damping_m2, model);
        let loop_ = LoopShape::of(gains, model);
        let (flat, m) = (loop_.compensate, loop_.mass);
        let comp = |b: &DMatrix<f64>, m2: f64| {
            // B times the compensating force −S e ≈ −m2 g [θ, φ, ·].
            let mut c = DMatrix::<f64>::zeros(3, 10);
            c[(0, 3)] = -m2 * model.g;
            c[(1, 4)] = -m2 * model.g;
            b * c
        };
        let (design_a, design_b) = match gains.damping.design {
            DampingDesign::FreePlant => (a_m, b_m),
            DampingDesign::PositionLoop => {
                // Close the PD part of the position loop: F = −m (a0 y + a1 ẏ).
                let (a1, a0) = gains.position_coefficients();
                let mut f = DMatrix::zeros(3, 10);
                for i in 0..3 {
                    f[(i, i)] = -m * a0;
                    f[(i, i + 5)] = -m * a1;
                }
                let mut ad = &a_m + &b_m * f;
                if flat {
                    ad += comp(&b_m, model.damping_m2);
                }
                (ad, b_m)
            }
        };
        let mut q = lqr::diag_weights(&gains.damping.q, 10)
            .map_err(|e| GainsError::new("damping.q", e.to_string()))?;
        // The reflector's deviation c_i x_p: x + l θ, y + l φ, z.
        for (i, w) in gains.damping.q_reflector.iter().enumerate() {
            let mut c = nalgebra::DVector::<f64>::zeros(10);
            c[i] = 1.0;
            if i < 2 {
                c[3 + i] = model.l;
            }
            q += &c * c.transpose() * *w;
        }
        // `r` weighs the acceleration F/m the force gives the endeffector
        // (the damping model's m1 + m2), so one set of weights suits any
        // robot: R = diag(r) / m².
        let r = lqr::diag_weights_positive(&gains.damping.r, 3)
            .map_err(|e| GainsError::new("damping.r", e.to_string()))?
            / (model.damping_m1 + model.damping_m2).powi(2);
        let (damping_on, velocity_path) = (loop_.damping_on, loop_.velocity_path);
        let (k, k_applied) = if damping_on {
            let sol = lqr::lqr(&design_a, &design_b, &q, &r).map_err(|e| {
                GainsError::new("damping", format!("no LQR for these weights: {e}"))
            })?;
            let mut ka = SMatrix::<f64, 3, 10>::zeros();
            for i in 0..3 {
                for j in 0..10 {
                    ka[(i, j)] = sol.k[(i, j)];
                }
            }
            if gains.damping.design == DampingDesign::FreePlant {
                for j in [0usize, 1, 2, 5, 6, 7] {
                    ka.column_mut(j).fill(0.0);
                }
            }
            (sol.k, ka)
        } else {
            (DMatrix::zeros(3, 10), SMatrix::zeros())
        };
        let (coupled_eigenvalues, bad) =
            coupled_eigenvalues(gains, model, &a, &b, &k_applied, &loop_);
        if let Some(bad) = bad {
            return Err(GainsError::new(
                "damping",
                format!(
                    "the coupled loop of position control and pendulum damping is unstable: eigenvalue {:.4}{:+.4}i has real part >= -{COUPLED_MARGIN} \
                     (the two loops fight; design the damping on the position loop or slow the poles)",
                    bad.re, bad.im
                ),
            ));
        }
        Ok(Self {
            a,
            b,
            design_a,
            design_b,
            q,
            r,
            k,
            k_applied,
            velocity_path,
            coupled_eigenvalues,
        })
    }
}

impl Design {
    /// The coupled loop of this design (the damping gain `K` in use) on the
    /// robot carrying `kg` more at its reflector, with the law's masses
    /// moved as [`super::Controller::carry`] moves them: its eigenvalues
    /// sorted as in [`Design::coupled_eigenvalues`], or the one that leaves
    /// the margin. A payload is gripped without a new design, so each
    /// payload of a cell is checked this way before the robot may carry it.
    pub fn check_carrying(
        &self,
        gains: &Gains,
        model: &ModelParams,
        kg: f64,
    ) -> Result<Vec<Complex<f64>>, GainsError> {
        let carrying = ModelParams {
            plant_m2: model.plant_m2 + kg,
            position_mass: model.position_mass + kg,
            damping_m2: model.damping_m2 + kg,
            ..*model
        };
        let (a, b) = linearized(carrying.plant_m1, carrying.plant_m2, &carrying);
        let shape = LoopShape::of(gains, &carrying);
        match coupled_eigenvalues(gains, &carrying, &a, &b, &self.k_applied, &shape) {
            (eig, None) => Ok(eig),
            (_, Some(bad)) => Err(GainsError::new(
                "damping",
                format!(
                    "carrying a {kg} kg payload the coupled loop of position control and \
                     pendulum damping is unstable: eigenvalue {:.4}{:+.4}i has real part >= \
                     -{COUPLED_MARGIN} (the damping designed for the bare reflector fights \
                     the heavier pendulum)",
                    bad.re, bad.im
                ),
            )),
        }
    }
}

/// The plant of masses `m1`, `m2` (rod and gravity of `model`) linearized
/// at the hanging equilibrium (eq. 42-44), as `(A, B)`.
fn linearized(m1: f64, m2: f64, model: &ModelParams) -> (DMatrix<f64>, DMatrix<f64>) {
    let (a, b) = PendulumParams {
        m1,
        m2,
        l: model.l,
        g: model.g,
    }
    .linearize_hanging();
    (
        DMatrix::from_column_slice(10, 10, a.as_slice()),
        DMatrix::from_column_slice(10, 3, b.as_slice()),
    )
}

/// The coupled loop's eigenvalues, least stable first, and the first one
/// outside the margin ([`COUPLED_MARGIN`]; without damping, an undamped
/// pendulum mode on the imaginary axis is accepted), if any.
fn coupled_eigenvalues(
    gains: &Gains,
    model: &ModelParams,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    k_applied: &SMatrix<f64, 3, 10>,
    shape: &LoopShape,
) -> (Vec<Complex<f64>>, Option<Complex<f64>>) {
    let cl = coupled_matrix(gains, model, a, b, k_applied, shape);
    let mut eig = lqr::eigenvalues(&cl);
    eig.sort_by(|x, y| y.re.total_cmp(&x.re).then(x.im.total_cmp(&y.im)));
    let margin = |c: &Complex<f64>| {
        c.re < -COUPLED_MARGIN || (!shape.damping_on && c.re.abs() <= 1e-6 && c.im.abs() > 1e-3)
    };
    let bad = eig.iter().find(|c| !margin(c)).copied();
    (eig, bad)
}

/// Which parts the coupled loop has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopShape {
    /// The damping acts.
    pub damping_on: bool,
    /// The damping's low-pass integral feeds the velocity reference.
    pub velocity_path: bool,
    /// The mass the exact linearization inverts, kg.
    pub mass: f64,
    /// The pendulum's reaction `−m2 g [θ, φ, 0]` is compensated (flat).
    pub compensate: bool,
}

impl LoopShape {
    /// The loop `gains` close on `model`: damping on unless disabled or `el`;
    /// the flat controller compensates the pendulum's reaction and inverts
    /// the connection point's mass alone.
    pub fn of(gains: &Gains, model: &ModelParams) -> Self {
        let flat = gains.controller == ControllerKind::Flat;
        let damping_on = gains.damping.enabled && gains.controller.damps();
        Self {
            damping_on,
            velocity_path: damping_on && gains.damping.design == DampingDesign::FreePlant,
            mass: gains.controller.position_mass(model),
            compensate: flat,
        }
    }
}

/// The coupled closed-loop matrix of the module doc.
pub fn coupled_matrix(
    gains: &Gains,
    model: &ModelParams,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    k_applied: &SMatrix<f64, 3, 10>,
    shape: &LoopShape,
) -> DMatrix<f64> {
    let (a1, a0) = gains.position_coefficients();
    let m = shape.mass;
    let damping_on = shape.damping_on;
    let velocity_path = shape.velocity_path;
    let ki = gains.integral;
    let kip = gains.reflector_integral;
    let damp = damping_on;
    let lag = model.force_lag;
    let mut n = 10;
    let mut take = |cond: bool, k: usize| {
        if cond {
            let at = n;
            n += k;
            Some(at)
        } else {
            None
        }
    };
    let eta = take(ki > 0.0, 3);
    let xi = take(damp && velocity_path, 3);
    let hp = take(damp, 2);
    // Without damping the horizontal reflector integrals are frozen (an
    // integral through an undamped pendulum is unstable): only z runs.
    let z_axes: &[usize] = if damp { &[0, 1, 2] } else { &[2] };
    let zeta = take(kip > 0.0, z_axes.len());
    let zi = |axis: usize| -> Option<usize> {
        let z = zeta?;
        z_axes.iter().position(|a| *a == axis).map(|k| z + k)
    };
    let force = take(lag > 0.0, 3);
    let mut cl = DMatrix::<f64>::zeros(n, n);
    // v as a 3×n row block.
    let mut v = DMatrix::<f64>::zeros(3, n);
    for i in 0..3 {
        v[(i, i)] -= a0;
        v[(i, i + 5)] -= a1;
        if let Some(e) = eta {
            v[(i, e + i)] += ki;
        }
        if let Some(x) = xi {
            v[(i, x + i)] += a1;
        }
        if let Some(z) = zi(i) {
            v[(i, z)] += a0 * kip;
        }
    }
    // u* = −K [y − w, θ − θ_lp, φ − φ_lp, ẏ, θ̇, φ̇], w = k_i,p ζ
    let mut ustar = DMatrix::<f64>::zeros(3, n);
    if let Some(h) = hp {
        for i in 0..3 {
            for j in 0..10 {
                ustar[(i, j)] -= k_applied[(i, j)];
            }
            ustar[(i, h)] += k_applied[(i, 3)];
            ustar[(i, h + 1)] += k_applied[(i, 4)];
            // The connection-point columns act on the error y − w, w = k_i,p ζ.
            for j in 0..3 {
                if let Some(z) = zi(j) {
                    ustar[(i, z)] += k_applied[(i, j)] * kip;
                }
            }
        }
        v += &ustar / m;
    }
    let mut f_cmd = &v * m;
    if shape.compensate {
        f_cmd[(0, 3)] -= model.damping_m2 * model.g;
        f_cmd[(1, 4)] -= model.damping_m2 * model.g;
    }
    // Plant rows.
    cl.view_mut((0, 0), (10, 10)).copy_from(a);
    match force {
        Some(f) => {
            cl.view_mut((0, f), (10, 3)).copy_from(b);
            for i in 0..3 {
                for j in 0..n {
                    cl[(f + i, j)] += f_cmd[(i, j)] / lag;
                }
                cl[(f + i, f + i)] -= 1.0 / lag;
            }
        }
        None => {
            let bf = b * &f_cmd;
            let mut top = cl.view_mut((0, 0), (10, n));
            top += bf;
        }
    }
    if let Some(e) = eta {
        for i in 0..3 {
            cl[(e + i, i)] -= 1.0;
            if let Some(z) = zi(i) {
                cl[(e + i, z)] += kip;
            }
        }
    }
    if let Some(x) = xi {
        let w_lp = 2.0 * std::f64::consts::PI * gains.damping.lowpass_hz;
        for i in 0..3 {
            for j in 0..n {
                cl[(x + i, j)] += ustar[(i, j)] / m;
            }
            cl[(x + i, x + i)] -= w_lp;
        }
    }
    if let Some(h) = hp {
        let w_hp = 2.0 * std::f64::consts::PI * gains.damping.highpass_hz;
        cl[(h, 3)] += w_hp;
        cl[(h, h)] -= w_hp;
        cl[(h + 1, 4)] += w_hp;
        cl[(h + 1, h + 1)] -= w_hp;
    }
    // ζ̇ = w_R − r2 with w_R = 0: r2 ≈ [x + l θ, y + l φ, z].
    if let Some(z) = zi(0) {
        cl[(z, 0)] -= 1.0;
        cl[(z, 3)] -= model.l;
    }
    if let Some(z) = zi(1) {
        cl[(z, 1)] -= 1.0;
        cl[(z, 4)] -= model.l;
    }
    if let Some(z) = zi(2) {
        cl[(z, 2)] -= 1.0;
    }
    cl
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Carrying nothing, the check is the design's own coupled loop; the
    /// default gains hold every controller stable with each payload of the
    /// built-in cell.
    #[test]
    fn the_coupled_loop_is_checked_with_each_payload() {
        let cfg = crate::config::Config::default();
        let model = ModelParams::nominal(&cfg);
        for c in ControllerKind::ALL {
            let gains = Gains {
                controller: c,
                ..Gains::default()
            };
            let d = Design::new(&gains, &model).unwrap();
            let same = d.check_carrying(&gains, &model, 0.0).unwrap();
            assert_eq!(same.len(), d.coupled_eigenvalues.len(), "{c}");
            for (a, b) in same.iter().zip(&d.coupled_eigenvalues) {
                assert!((a - b).norm() < 1e-9 * (1.0 + b.norm()), "{c}: {a} vs {b}");
            }
            for p in cfg.effective_payloads() {
                let e = d.check_carrying(&gains, &model, p.mass).unwrap();
                assert!(
                    e[0].re < -COUPLED_MARGIN || c == ControllerKind::El,
                    "{c} {}: {}",
                    p.name,
                    e[0]
                );
            }
        }
    }
    use crate::config::Config;

    fn nominal() -> ModelParams {
        ModelParams::nominal(&Config::default())
    }

    #[test]
    fn default_gains_design_and_are_stable() {
        let d = Design::new(&Gains::default(), &nominal()).unwrap();
        assert_eq!(d.k.shape(), (3, 10));
        assert!(d.coupled_eigenvalues[0].re < -COUPLED_MARGIN);
        // K solves the Riccati equation of the design model.
        let p = lqr::solve_care(&d.design_a, &d.design_b, &d.q, &d.r).unwrap();
        assert!(lqr::care_residual(&d.design_a, &d.design_b, &d.q, &d.r, &p) < 1e-9);
    }

    #[test]
    fn position_loop_alone_has_the_chosen_poles() {
        let g = Gains {
            controller: ControllerKind::El,
            integral: 0.0,
            reflector_integral: 0.0,
            ..Gains::default()
        };
        let mut m = nominal();
        m.force_lag = 0.0;
        // A negligible pendulum, so the connection point alone is controlled.
        m.plant_m2 = 1e-9;
        m.position_mass = m.plant_m1 + m.plant_m2;
        let d = Design::new(&g, &m).unwrap();
        // The loop contains the double pole at -10 (three axes); the pendulum
        // modes are separate.
        let near = d
            .coupled_eigenvalues
            .iter()
            .filter(|c| (c.re + 10.0).abs() < 1e-3 && c.im.abs() < 1e-3)
            .count();
        assert!(near >= 4, "{:?}", d.coupled_eigenvalues);
    }

    #[test]
    fn the_loops_fight_with_a_free_plant_design_and_not_with_the_loop_design() {
        // Heavy angle weights, both integrators on, poles at -6: the damping
        // designed on the free plant makes the coupled loop unstable ...
        let mut g = Gains::default();
        g.position.poles = [-6.0, -6.0];
        g.integral = 20.0;
        g.reflector_integral = 1.0;
        g.damping.q = [10.0, 10.0, 10.0, 1000.0, 1000.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        g.damping.q_reflector = [0.0; 3];
        g.damping.r = [0.49; 3];
        g.damping.design = DampingDesign::FreePlant;
        let err = Design::new(&g, &nominal()).unwrap_err();
        assert!(err.message.contains("unstable"), "{err}");
        // ... while the same weights designed on the loop the damping acts in
        // give a stable coupled loop.
        g.damping.design = DampingDesign::PositionLoop;
        let d = Design::new(&g, &nominal()).unwrap();
        assert!(
            d.coupled_eigenvalues[0].re < -0.1,
            "{:?}",
            d.coupled_eigenvalues[0]
        );
    }

    #[test]
    fn damping_can_be_switched_off_with_the_integrators_on() {
        let mut g = Gains::default();
        assert!(g.reflector_integral > 0.0 && g.integral > 0.0);
        g.damping.enabled = false;
        let d = Design::new(&g, &nominal()).unwrap();
        // The pendulum is nearly undamped then (damping ratio below 5 %),
        // and nothing is unstable.
        let pendulum = d.coupled_eigenvalues.iter().find(|c| c.im > 4.0).unwrap();
        assert!(-pendulum.re / pendulum.norm() < 0.05, "{pendulum}");
        assert!(d.coupled_eigenvalues.iter().all(|c| c.re < 0.0));
    }

    #[test]
    fn free_plant_design_uses_the_plant_and_selects_angle_columns() {
        let mut g = Gains::default();
        g.damping.q = [10.0, 10.0, 10.0, 50.0, 50.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        g.damping.q_reflector = [0.0; 3];
        g.damping.r = [0.49; 3];
        g.damping.design = DampingDesign::FreePlant;
        let d = Design::new(&g, &nominal()).unwrap();
        assert_eq!(d.design_a, d.a);
        assert_eq!(d.design_b, d.b);
        assert!(d.velocity_path);
        for j in [0usize, 1, 2, 5, 6, 7] {
            assert!(d.k_applied.column(j).iter().all(|x| *x == 0.0));
        }
        assert!(d.k_applied[(0, 3)].abs() > 0.1, "{}", d.k_applied);
    }
}
