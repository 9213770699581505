//! The position controller of the connection point (the subsystem
//! "Controller" of fig. 4): exact linearization (eq. 22-38), pole placement
//! (eq. 33-34), tracking feed-forward (eq. 39-41) and the output-feedback
//! integrator for stick-slip.
//!
//! With the relative degree `δ = [2, 2, 2]` (eq. 29), `c̊ = [0, 0, −g]`
//! (eq. 30) and `D(x) = U(x) / m` (eq. 31), the law `u = D⁻¹(x) (v − c̊)`
//! (eq. 32) makes each axis a double integrator `ÿ_i = v_i`. Per axis,
//!
//! ```text
//! v = ẅ + a1 (ẇ − ẏ) + a0 (w − y) + k_I ∫ (w − y) dt
//! ```
//!
//! with `s² + a1 s + a0 = (s − p1)(s − p2)` from the poles: the feed-forward
//! of `ẅ` and `ẇ` is the tracking control of eq. 41 (numerator = denominator,
//! so `Y/W = 1`), the integral the output feedback of fig. 4.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::CableGeometry;

/// Reference of the connection point for one period: position, velocity, acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisReference {
    /// `w`, m.
    pub pos: Vector3<f64>,
    /// `ẇ`, m/s.
    pub vel: Vector3<f64>,
    /// `ẅ`, m/s².
    pub acc: Vector3<f64>,
}

/// Output of the position controller for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionOutput {
    /// Cable forces after clamping to `[force_min, force_max]`, N.
    pub forces: Vector3<f64>,
    /// The commanded acceleration `v` of the linearized system, m/s².
    pub accel: Vector3<f64>,
    /// A force hit a limit this period.
    pub saturated: bool,
    /// `D(x)` was too close to singular (eq. 38): the forces were held.
    pub singular: bool,
    /// The unit matrix `U(x)` at the estimate this period (the cable
    /// directions), for blocks that need the Cartesian force `U f`.
    pub unit: Matrix3<f64>,
}

/// Exact linearization with tracking and integral control.
///
/// Inputs: estimated connection point and velocity, its reference, and an
/// additional acceleration (the bumpless-transfer offset). State: the error
/// integrators and the last forces. Output: [`PositionOutput`].
#[derive(Debug, Clone, PartialEq)]
pub struct PositionLoop {
    geometry: CableGeometry,
    /// Model mass of the connection point in `D(x)` (eq. 31), kg.
    pub mass: f64,
    g: f64,
    a1: f64,
    a0: f64,
    ki: f64,
    force_min: f64,
    force_max: f64,
    /// Largest magnitude of the integral term per axis, m/s² (anti-windup).
    pub integral_limit: f64,
    integral: Vector3<f64>,
    last_forces: Vector3<f64>,
}

/// Inputs of [`PositionLoop::step`] for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionInput {
    /// The connection point `y` (estimated), m.
    pub position: Vector3<f64>,
    /// Its velocity `ẏ`, m/s.
    pub velocity: Vector3<f64>,
    /// Its reference `w`, `ẇ`, `ẅ` (after feed-forward and damping).
    pub reference: AxisReference,
    /// A Cartesian force added at the connection point (the flat law's
    /// compensation of the pendulum's reaction), N.
    pub extra: Vector3<f64>,
    /// Added to the cable forces before clamping (friction feed-forward,
    /// dither, bumpless offset), N.
    pub force_offset: Vector3<f64>,
    /// Per axis, 1 lets the integrator run, 0 holds it (the caller's gate).
    pub integrate: Vector3<f64>,
}

impl PositionLoop {
    /// A loop for the pulleys of `geometry`, model mass `mass`, gravity `g`,
    /// coefficients `(a1, a0)`, integral gain `ki` and force limits
    /// `(force_min, force_max)`.
    pub fn new(
        geometry: CableGeometry,
        mass: f64,
        g: f64,
        (a1, a0): (f64, f64),
        ki: f64,
        (force_min, force_max): (f64, f64),
        initial_forces: Vector3<f64>,
    ) -> Self {
        Self {
            geometry,
            mass,
            g,
            a1,
            a0,
            ki,
            force_min,
            force_max,
            integral_limit: 2.0,
            integral: Vector3::zeros(),
            last_forces: initial_forces,
        }
    }

    /// Changes the gains, keeping the integrator state.
    pub fn set_gains(&mut self, (a1, a0): (f64, f64), ki: f64) {
        // Keep the integral term's value (k_I ∫e) continuous across the change.
        if ki > 0.0 && self.ki > 0.0 {
            self.integral *= self.ki / ki;
        } else if ki == 0.0 {
            self.integral = Vector3::zeros();
        }
        self.a1 = a1;
        self.a0 = a0;
        self.ki = ki;
    }

    /// The integral term `k_I ∫ (w − y) dt`, m/s².
    pub fn integral_term(&self) -> Vector3<f64> {
        self.integral * self.ki
    }

    /// The commanded acceleration `v` for estimate `(y, ẏ)` and reference `w`
    /// (before integration of this period's error).
    #[inline]
    pub fn accel(&self, y: &Vector3<f64>, yd: &Vector3<f64>, w: &AxisReference) -> Vector3<f64> {
        w.acc + (w.vel - yd) * self.a1 + (w.pos - y) * self.a0 + self.integral * self.ki
    }

    /// `u = D⁻¹(x) (v − c̊(x))` (eq. 32, 36-37): cable forces for acceleration
    /// `v` at `y`, plus a Cartesian force `extra` at the connection point
    /// (the pendulum's reaction, where a controller compensates it), before
    /// clamping; `None` where `D(x)` is singular (eq. 38).
    #[inline]
    pub fn forces_for(
        &self,
        y: &Vector3<f64>,
        v: &Vector3<f64>,
        extra: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        self.solve(&self.geometry.unit_matrix(y), v, extra)
    }

    /// [`PositionLoop::forces_for`] with `U(x)` already evaluated.
    #[inline]
    fn solve(
        &self,
        u: &Matrix3<f64>,
        v: &Vector3<f64>,
        extra: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        CableGeometry::solve_unit(
            u,
            &((v + Vector3::new(0.0, 0.0, self.g)) * self.mass + extra),
        )
    }

    /// One control period of length `dt` of [`PositionInput`]. The
    /// integrator of each axis runs where `integrate` is 1 (the caller's
    /// gate; 0 stops it) and no force is at a limit.
    pub fn step(&mut self, input: &PositionInput, dt: f64) -> PositionOutput {
        let unit = self.geometry.unit_matrix(&input.position);
        self.step_at(input, unit, dt)
    }

    /// [`PositionLoop::step`] with `U(x)` at `input.position` already
    /// evaluated (the law's friction feed-forward needs it too).
    #[inline]
    pub fn step_at(
        &mut self,
        input: &PositionInput,
        unit: Matrix3<f64>,
        dt: f64,
    ) -> PositionOutput {
        let PositionInput {
            position: y,
            velocity: yd,
            reference: w,
            extra,
            force_offset,
            integrate,
        } = input;
        let v = self.accel(y, yd, w);
        let (forces, saturated, singular) = match self.solve(&unit, &v, extra) {
            Some(f) => {
                let f = f + force_offset;
                let c = f.map(|x| x.clamp(self.force_min, self.force_max));
                (c, c != f, false)
            }
            None => (self.last_forces, false, true),
        };
        // Conditional integration: no windup while the drives cannot follow.
        if self.ki > 0.0 && !saturated && !singular {
            self.integral += (w.pos - y).component_mul(integrate) * dt;
            let lim = self.integral_limit / self.ki;
            self.integral = self.integral.map(|x| x.clamp(-lim, lim));
        }
        self.last_forces = forces;
        PositionOutput {
            forces,
            accel: v,
            saturated,
            singular,
            unit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::plant::PointMassModel;

    fn reference(pos: Vector3<f64>) -> AxisReference {
        AxisReference {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
        }
    }

    #[test]
    fn linearizes_the_point_mass_exactly() {
        // On the 3-DoF model the linearized loop is exactly ÿ = v.
        let cfg = Config::default();
        let pl = PositionLoop::new(
            cfg.geometry(),
            0.7,
            9.81,
            (20.0, 100.0),
            0.0,
            (0.5, 50.0),
            Vector3::zeros(),
        );
        let model = PointMassModel { m: 0.7, g: 9.81 };
        for p in [Vector3::new(0.1, -0.2, 0.9), Vector3::new(-0.3, 0.2, 1.3)] {
            let v = Vector3::new(0.3, -0.1, 0.2);
            let f = pl.forces_for(&p, &v, &Vector3::zeros()).unwrap();
            let s = nalgebra::SVector::<f64, 6>::new(p.x, p.y, p.z, 0.0, 0.0, 0.0);
            let d = model.derivatives(&s, &cfg.geometry().unit_matrix(&p), &f);
            assert!((Vector3::new(d[3], d[4], d[5]) - v).norm() < 1e-12);
        }
    }

    #[test]
    fn pole_placement_gives_the_step_response_of_the_chosen_poles() {
        // Closed loop on the exact double integrator, poles -10, -10:
        // y(t) = 1 - (1 + 10 t) e^{-10 t} for a unit step of w.
        let cfg = Config::default();
        let mut pl = PositionLoop::new(
            cfg.geometry(),
            0.7,
            9.81,
            (20.0, 100.0),
            0.0,
            (0.0, 1e9),
            Vector3::zeros(),
        );
        let model = PointMassModel { m: 0.7, g: 9.81 };
        let start = Vector3::new(0.0, 0.0, 1.0);
        let target = start + Vector3::new(0.01, 0.0, 0.0);
        let mut s = nalgebra::SVector::<f64, 6>::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        let dt = 1e-4;
        for _ in 0..3000 {
            let p = Vector3::new(s[0], s[1], s[2]);
            let v = Vector3::new(s[3], s[4], s[5]);
            let out = pl.step(
                &PositionInput {
                    position: p,
                    velocity: v,
                    reference: reference(target),
                    extra: Vector3::zeros(),
                    force_offset: Vector3::zeros(),
                    integrate: Vector3::repeat(1.0),
                },
                dt,
            );
            let u = cfg.geometry().unit_matrix(&p);
            s = crate::plant::rk4(&s, dt, |x| {
                // The forces are held over the step, the geometry follows the state.
                let px = Vector3::new(x[0], x[1], x[2]);
                let _ = px;
                model.derivatives(x, &u, &out.forces)
            });
        }
        let t: f64 = 0.3;
        let expect = 0.01 * (1.0 - (1.0 + 10.0 * t) * (-10.0 * t).exp());
        // Holding U over each 0.1 ms step costs a little accuracy.
        assert!((s[0] - expect).abs() < 2e-6, "{} vs {expect}", s[0]);
    }

    #[test]
    fn clamps_and_reports_saturation() {
        let cfg = Config::default();
        let mut pl = PositionLoop::new(
            cfg.geometry(),
            0.7,
            9.81,
            (20.0, 100.0),
            5.0,
            (0.5, 50.0),
            Vector3::zeros(),
        );
        let p = Vector3::new(0.0, 0.0, 1.0);
        let out = pl.step(
            &PositionInput {
                position: p,
                velocity: Vector3::zeros(),
                reference: reference(p + Vector3::new(1.0, 0.0, 0.0)),
                extra: Vector3::zeros(),
                force_offset: Vector3::zeros(),
                integrate: Vector3::repeat(1.0),
            },
            1e-3,
        );
        assert!(out.saturated);
        assert!(out.forces.iter().all(|f| (0.5..=50.0).contains(f)));
        // No windup while saturated.
        assert_eq!(pl.integral_term(), Vector3::zeros());
    }

    #[test]
    fn singular_pose_holds_the_last_forces_never_nan() {
        let cfg = Config::default();
        let hold = Vector3::new(3.0, 3.0, 3.0);
        let mut pl = PositionLoop::new(
            cfg.geometry(),
            0.7,
            9.81,
            (20.0, 100.0),
            0.0,
            (0.5, 50.0),
            hold,
        );
        let p = Vector3::new(0.0, 0.0, 2.0);
        let out = pl.step(
            &PositionInput {
                position: p,
                velocity: Vector3::zeros(),
                reference: reference(p),
                extra: Vector3::zeros(),
                force_offset: Vector3::zeros(),
                integrate: Vector3::repeat(1.0),
            },
            1e-3,
        );
        assert!(out.singular);
        assert_eq!(out.forces, hold);
    }
}
