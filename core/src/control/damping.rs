//! The pendulum damping and its coupling to the position loop (section 3.3,
//! fig. 5), and the geometric feed-forward from the reflector's reference to
//! the connection point's.
//!
//! # How the LQR's forces reach the position loop
//!
//! The LQR (eq. 45) asks for a force `u_p*` on the connection point. The
//! position loop turns an acceleration reference `ẅ` into the force
//! `m ẅ` (eq. 32 with `v = ẅ + …`), so adding `u_p* / m` to `ẅ` produces
//! `u_p*`. Nothing is added to `w`, so the deflection of the pendulum never
//! steps the position reference.
//!
//! * With the paper's design on the free plant
//!   ([`crate::config::gains::DampingDesign::FreePlant`]) the LQR does not know the
//!   position loop, whose `a0 (w − y) + a1 (ẇ − ẏ)` pulls the connection point
//!   back: so, as in the paper, the low-pass "integral" `ξ` of `u_p*/m`
//!   (`ξ̇ = u_p*/m − ω_lp ξ`, approximately the velocity that acceleration
//!   would give) is added to `ẇ`, and the connection-point states of the LQR
//!   are set to zero ("control signal selection").
//! * With the design on the loop it acts in
//!   ([`crate::config::gains::DampingDesign::PositionLoop`]) the LQR is solved on the
//!   plant with the position loop's PD part closed around it, so its force is
//!   applied as designed: on `ẅ` only, with its connection-point columns
//!   acting on the tracking errors `y − w`, `ẏ − ẇ` (which the position loop
//!   regulates to zero anyway) instead of being dropped.
//!
//! [`super::design`] checks the coupled loop in both cases.

use nalgebra::{SMatrix, Vector3};

use super::filters::{HighPass, LeakyIntegrator};
use crate::trajectory::RefSample;

/// What the damping adds to the connection point's references.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DampingOutput {
    /// The LQR force `u_p*` of the selected states, N.
    pub force: Vector3<f64>,
    /// Added to the acceleration reference `ẅ`: `u_p* / m`, m/s².
    pub acc: Vector3<f64>,
    /// Added to the velocity reference `ẇ`: the low-pass integral `ξ`
    /// (free-plant design only), m/s.
    pub vel: Vector3<f64>,
}

/// The pendulum damping block of fig. 5.
///
/// Inputs: measured θ, φ, θ̇, φ̇. State: the two high-pass filters and the
/// low-pass integrator. Output: [`DampingOutput`]. Parameter: the gain `K`
/// (with "control signal selection" its connection-point columns are zero).
#[derive(Debug, Clone, PartialEq)]
pub struct PendulumDamping {
    /// Gain on `[y − w, θ_hp, φ_hp, ẏ − ẇ, θ̇, φ̇]` (order of eq. 43); its
    /// connection-point columns are zero after control signal selection.
    pub k: SMatrix<f64, 3, 10>,
    /// Free-plant design: the low-pass integral feeds the velocity reference.
    pub velocity_path: bool,
    /// Model mass turning force into acceleration, kg.
    pub mass: f64,
    /// Whether the damping acts.
    pub enabled: bool,
    highpass_hz: f64,
    hp_theta: HighPass,
    hp_phi: HighPass,
    lp: LeakyIntegrator,
}

/// Inputs of [`PendulumDamping::step`] for one period: the pendulum's
/// measured angles and rates (less the planned swing, for the flat law) and
/// the position loop's tracking errors `y − w`, `ẏ − ẇ` (eq. 43's state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampingInput {
    /// θ, rad.
    pub theta: f64,
    /// φ, rad.
    pub phi: f64,
    /// θ̇, rad/s.
    pub theta_dot: f64,
    /// φ̇, rad/s.
    pub phi_dot: f64,
    /// Connection point minus its reference, m.
    pub pos_error: Vector3<f64>,
    /// Its velocity minus the reference's, m/s.
    pub vel_error: Vector3<f64>,
    /// The reference is at rest: the high-pass may learn the angles' offset.
    pub track_offset: bool,
}

impl PendulumDamping {
    /// A damping with the selected gain, corner frequencies and model mass.
    pub fn new(
        k: SMatrix<f64, 3, 10>,
        velocity_path: bool,
        highpass_hz: f64,
        lowpass_hz: f64,
        mass: f64,
        enabled: bool,
    ) -> Self {
        Self {
            k,
            velocity_path,
            mass,
            enabled,
            highpass_hz,
            hp_theta: HighPass::new(highpass_hz, 0.0),
            hp_phi: HighPass::new(highpass_hz, 0.0),
            lp: LeakyIntegrator::new(lowpass_hz),
        }
    }

    /// Changes gain and corners, keeping the filter states (bumpless).
    pub fn retune(
        &mut self,
        k: SMatrix<f64, 3, 10>,
        velocity_path: bool,
        highpass_hz: f64,
        lowpass_hz: f64,
        enabled: bool,
    ) {
        self.k = k;
        if !velocity_path {
            self.lp.reset();
        }
        self.velocity_path = velocity_path;
        self.highpass_hz = highpass_hz;
        self.hp_theta.set_corner(highpass_hz);
        self.hp_phi.set_corner(highpass_hz);
        self.lp.set_corner(lowpass_hz);
        if !enabled {
            self.lp.reset();
        }
        self.enabled = enabled;
    }

    /// Starts the high-pass filters at the given angles (no transient at start).
    pub fn reset_angles(&mut self, theta: f64, phi: f64) {
        self.hp_theta = HighPass::new(self.highpass_hz, theta);
        self.hp_phi = HighPass::new(self.highpass_hz, phi);
    }

    /// One period `dt` of [`DampingInput`]. The high-pass removes a
    /// constant offset of the measured angles (a calibration error); its
    /// estimate of that offset is updated only while `track_offset` is set
    /// (the reference at rest), because the angles of a move are no offset
    /// and would otherwise linger in it for seconds.
    pub fn step(&mut self, input: &DampingInput, dt: f64) -> DampingOutput {
        let DampingInput {
            theta,
            phi,
            theta_dot,
            phi_dot,
            pos_error,
            vel_error,
            track_offset,
        } = *input;
        let (th, ph) = if track_offset {
            (self.hp_theta.step(theta, dt), self.hp_phi.step(phi, dt))
        } else {
            (self.hp_theta.hold(theta), self.hp_phi.hold(phi))
        };
        if !self.enabled {
            return DampingOutput::default();
        }
        let (e, ed) = (&pos_error, &vel_error);
        // From the array itself: `from_column_slice` goes through nalgebra's
        // generic iterator.
        let x = nalgebra::SVector::<f64, 10>::from([
            e.x, e.y, e.z, th, ph, ed.x, ed.y, ed.z, theta_dot, phi_dot,
        ]);
        let force = -(self.k * x);
        let acc = force * (1.0 / self.mass);
        let vel = if self.velocity_path {
            self.lp.step(&acc, dt)
        } else {
            Vector3::zeros()
        };
        DampingOutput { force, acc, vel }
    }
}

/// Geometric feed-forward (section 3.3): the connection point's reference from
/// the reflector's, `w_T = w_R − l e`, plus the integral control
/// `k_i,p ∫ (w_R − r̂2) dt` on the measured reflector error, added to the
/// position reference.
///
/// The paper hangs the rod straight, `e = −ẑ`. With `tilt` on, `e` is the rod
/// direction of a pendulum in steady acceleration `ẅ_R`,
/// `e = (g − ẅ_R) / |g − ẅ_R|` (g pointing down), which removes the quasi-static
/// lag `l |ẅ| / g` of the reflector behind the connection point during a move;
/// its first-order derivatives `(l/g) w_R⁽³⁾`, `(l/g) w_R⁽⁴⁾` go to the velocity and
/// acceleration references.
///
/// Inputs: the reflector's reference and its estimate, and the integrator
/// gate of each axis (1 runs, 0 holds). State: the integral. Output: the connection point's reference. The
/// caller opens the gate only while the reference is at rest and the
/// reflector has settled: during a move and its transient the error is the
/// pendulum's lag and swing, which would wind the integral up.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricFeedForward {
    /// Rod length of the model, m.
    pub l: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Whether the rod is tilted by the reference's acceleration.
    pub tilt: bool,
    /// `k_i,p`, 1/s.
    pub k_ip: f64,
    integral: Vector3<f64>,
}

impl GeometricFeedForward {
    /// A feed-forward for rod length `l`, gravity `g`, integral gain `k_ip`.
    pub fn new(l: f64, g: f64, k_ip: f64, tilt: bool) -> Self {
        Self {
            l,
            g,
            tilt,
            k_ip,
            integral: Vector3::zeros(),
        }
    }

    /// Changes the gain keeping the integral term's value.
    pub fn set_gain(&mut self, k_ip: f64) {
        if k_ip > 0.0 && self.k_ip > 0.0 {
            self.integral *= self.k_ip / k_ip;
        } else if k_ip == 0.0 {
            self.integral = Vector3::zeros();
        }
        self.k_ip = k_ip;
    }

    /// The integral term `k_i,p ∫ e dt`, m.
    pub fn correction(&self) -> Vector3<f64> {
        self.integral * self.k_ip
    }

    /// One period: the connection point reference for the reflector reference `w`.
    pub fn step(
        &mut self,
        w: &RefSample,
        reflector: &Vector3<f64>,
        integrate: &Vector3<f64>,
        dt: f64,
    ) -> super::position::AxisReference {
        if self.k_ip > 0.0 {
            self.integral += (w.pos - reflector).component_mul(integrate) * dt;
        }
        if !self.tilt {
            return super::position::AxisReference {
                pos: w.pos + Vector3::new(0.0, 0.0, self.l) + self.correction(),
                vel: w.vel,
                acc: w.acc,
            };
        }
        let down = Vector3::new(-w.acc.x, -w.acc.y, -self.g - w.acc.z);
        let e = down / down.norm();
        let k = self.l / self.g;
        let horizontal = |v: &Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
        super::position::AxisReference {
            pos: w.pos - e * self.l + self.correction(),
            vel: w.vel + horizontal(&w.jerk) * k,
            acc: w.acc + horizontal(&w.snap) * k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damping_force_opposes_the_swing_and_its_integral_feeds_velocity() {
        let mut k = SMatrix::<f64, 3, 10>::zeros();
        k[(0, 8)] = -0.5; // F_x = +0.5 θ̇: push the platform toward the swing
        let mut d = PendulumDamping::new(k, true, 0.05, 0.02, 0.7, true);
        let z = Vector3::zeros();
        let out = d.step(
            &DampingInput {
                theta: 0.0,
                phi: 0.0,
                theta_dot: 0.2,
                phi_dot: 0.0,
                pos_error: z,
                vel_error: z,
                track_offset: true,
            },
            1e-3,
        );
        assert!((out.force.x - 0.1).abs() < 1e-12);
        assert!((out.acc.x - 0.1 / 0.7).abs() < 1e-12);
        assert!(out.vel.x > 0.0 && out.vel.x < out.acc.x * 1e-3 * 1.0001);
    }

    #[test]
    fn loop_design_acts_on_tracking_errors_without_velocity_path() {
        let mut k = SMatrix::<f64, 3, 10>::zeros();
        k[(0, 0)] = 2.0;
        k[(0, 5)] = 0.5;
        let mut d = PendulumDamping::new(k, false, 0.05, 0.02, 0.7, true);
        let (e, ed) = (Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.02, 0.0, 0.0));
        let out = d.step(
            &DampingInput {
                theta: 0.0,
                phi: 0.0,
                theta_dot: 0.0,
                phi_dot: 0.0,
                pos_error: e,
                vel_error: ed,
                track_offset: true,
            },
            1e-3,
        );
        assert!((out.force.x + 2.0 * 0.01 + 0.5 * 0.02).abs() < 1e-15);
        assert_eq!(out.vel, Vector3::zeros());
    }

    #[test]
    fn disabled_damping_adds_nothing() {
        let k = SMatrix::<f64, 3, 10>::repeat(1.0);
        let mut d = PendulumDamping::new(k, true, 0.05, 0.02, 0.7, false);
        let z = Vector3::new(0.1, 0.1, 0.1);
        assert_eq!(
            d.step(
                &DampingInput {
                    theta: 0.1,
                    phi: 0.1,
                    theta_dot: 0.1,
                    phi_dot: 0.1,
                    pos_error: z,
                    vel_error: z,
                    track_offset: true
                },
                1e-3
            ),
            DampingOutput::default()
        );
    }

    #[test]
    fn high_pass_state_starts_at_the_angle() {
        let k = SMatrix::<f64, 3, 10>::zeros();
        let mut d = PendulumDamping::new(k, true, 0.05, 0.02, 0.7, true);
        d.reset_angles(0.01, -0.02);
        assert!((d.hp_theta.state() - 0.01).abs() < 1e-15);
    }

    #[test]
    fn feed_forward_lifts_by_the_rod_and_integrates_when_gated() {
        let mut ff = GeometricFeedForward::new(0.3, 9.81, 2.0, false);
        let w = RefSample::rest(Vector3::new(0.1, 0.0, 0.7));
        let r2 = Vector3::new(0.1 - 1e-4, 0.0, 0.7);
        let out = ff.step(&w, &r2, &Vector3::repeat(1.0), 0.5);
        assert!((out.pos - Vector3::new(0.1 + 2.0 * 1e-4 * 0.5, 0.0, 1.0)).norm() < 1e-12);
        let before = ff.correction();
        ff.step(&w, &r2, &Vector3::zeros(), 0.5);
        assert_eq!(ff.correction(), before);
    }

    #[test]
    fn tilted_feed_forward_leads_by_the_steady_pendulum_angle() {
        let mut ff = GeometricFeedForward::new(0.3, 9.81, 0.0, true);
        let mut w = RefSample::rest(Vector3::new(0.0, 0.0, 0.7));
        w.acc.x = 0.981; // tan α = 0.1
        let out = ff.step(&w, &w.pos, &Vector3::repeat(1.0), 1e-3);
        let alpha = 0.1f64.atan();
        assert!((out.pos.x - 0.3 * alpha.sin()).abs() < 1e-12);
        assert!((out.pos.z - (0.7 + 0.3 * alpha.cos())).abs() < 1e-12);
    }
}
