//! Beyond the paper: the reflector as a flat output of the pendulum.
//!
//! The paper's future work is the exact linearization of the whole pendulum
//! model. For a point mass `m2` on a massless rod of length `l` hanging from a
//! force-driven point `m1` (the load of a 3-D overhead crane), the reflector
//! position `r2` is a flat output: every state and the input follow from
//! `r2` and its derivatives up to the fourth. From `m2 r̈2 = m2 g − S e`
//! (rod force `S` along the rod direction `e`, pointing from `r1` to `r2`):
//!
//! ```text
//! n = g − r̈2,   e = n / |n|,   S = m2 |n|,   r1 = r2 − l e
//! F = m1 (r̈1 − g) − S e = (m1 + m2)(r̈2 − g) − m1 l ë
//! ```
//!
//! with `g = [0, 0, −g]`, `ė = (ṅ − e ṡ)/s`, `ë = (n̈ − s̈ e − 2 ṡ ė)/s`,
//! `s = |n|`, `ṡ = e·ṅ`, `s̈ = ė·ṅ + e·n̈`, `ṅ = −r2⁽³⁾`, `n̈ = −r2⁽⁴⁾`.
//!
//! The `flat` controller uses this map as its feed-forward: the connection
//! point's reference `r1`, `ṙ1`, `r̈1` and the planned pendulum angles and rates
//! come from the reflector's reference (a degree-9 profile, so the snap is
//! continuous), the pendulum's reaction `S e` on the connection point is
//! compensated with the planned `S` and the measured `e`, so that the
//! exact linearization of the connection point holds with the mass `m1`
//! alone, and the LQR damping acts on the deviations from the planned
//! pendulum motion. With the reference followed exactly, positioning and
//! damping happen together: the pendulum swings as planned and arrives at
//! rest. The map is singular where the rod force vanishes (`|n| → 0`, free
//! fall): such a reference is refused, never turned into NaN.
//!
//! The drives give the commanded force through a first-order lag `τ`
//! (`sensors.force_lag_s`): a drive commanded `F + τ Ḟ` gives `F` on time.
//! With the reference's fifth derivative (`n⃛ = −r2⁽⁵⁾`,
//! [`crate::trajectory::Reference::crackle`]) the map gives the planned
//! force's rate too, `Ḟ = m1 r1⁽³⁾ − Ṡ e − S ė` with `r1⁽³⁾ = r2⁽³⁾ − l e⃛`,
//! `e⃛ = (n⃛ − s⃛ e − 3 s̈ ė − 3 ṡ ë)/s`, `s⃛ = ë·ṅ + 2 ė·n̈ + e·n⃛`
//! ([`FlatReference::cable_force`]), and the law commands the cable forces'
//! `f + τ ḟ` (the model's `force_lag`; the feedback is not led: the
//! coupled design already holds the lag).

use nalgebra::Vector3;

use super::position::AxisReference;
use crate::plant::angles_of;
use crate::trajectory::RefSample;

/// Smallest `|g − r̈2|` (m/s²) the flatness map accepts: below it the rod
/// would go slack (a quarter of gravity).
pub const MIN_ROD_ACCEL_FRACTION: f64 = 0.25;

/// The planned state of the pendulum for one reference sample of the reflector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatReference {
    /// The connection point's reference (position, velocity, acceleration).
    pub connection_point: AxisReference,
    /// Planned rod direction `e`.
    pub rod: Vector3<f64>,
    /// Its rate `ė`.
    pub rod_rate: Vector3<f64>,
    /// Planned rod force `S`, N.
    pub rod_force: f64,
    /// Planned angles `(θ, φ)` and rates `(θ̇, φ̇)`, rad and rad/s.
    pub angles: (f64, f64, f64, f64),
    /// The connection point's planned jerk `r1⁽³⁾ = r2⁽³⁾ − l e⁽³⁾` (from the
    /// reference's crackle), m/s³.
    pub connection_point_jerk: Vector3<f64>,
    /// The planned rod force's rate `Ṡ`, N/s.
    pub rod_force_rate: f64,
}

impl FlatReference {
    /// The Cartesian force the cables must put on the connection point of
    /// mass `m1` (gravity `g`) for the planned motion,
    /// `F = m1 (r̈1 − g) − S e`, and its rate `Ḟ = m1 r1⁽³⁾ − Ṡ e − S ė`.
    pub fn cable_force(&self, m1: f64, g: f64) -> (Vector3<f64>, Vector3<f64>) {
        let cp = &self.connection_point;
        let f = (cp.acc + Vector3::new(0.0, 0.0, g)) * m1 - self.rod * self.rod_force;
        let fd = self.connection_point_jerk * m1
            - self.rod * self.rod_force_rate
            - self.rod_rate * self.rod_force;
        (f, fd)
    }
}

/// Why a reference sample has no flat inverse.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the reference needs |g − r̈| = {value:.3} m/s², below {min:.3}: the rod would go slack")]
pub struct SlackRod {
    /// `|g − r̈2|` of the sample.
    pub value: f64,
    /// The smallest accepted.
    pub min: f64,
}

/// The flatness map of the module doc. Parameters: rod length, gravity and
/// the model's reflector mass. Input: the reflector's reference sample.
/// Output: [`FlatReference`]. No state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatFeedForward {
    /// Rod length, m.
    pub l: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Model mass of the reflector, kg.
    pub m2: f64,
}

impl FlatFeedForward {
    /// Evaluates the map for one sample, whose position's fifth derivative
    /// is `crackle` ([`crate::trajectory::Reference::crackle`]; it gives the
    /// connection point's jerk and the force's rate alone).
    pub fn eval(&self, w: &RefSample, crackle: &Vector3<f64>) -> Result<FlatReference, SlackRod> {
        let n = Vector3::new(-w.acc.x, -w.acc.y, -self.g - w.acc.z);
        let nd = -w.jerk;
        let ndd = -w.snap;
        let nddd = -crackle;
        let s = n.norm();
        let min = MIN_ROD_ACCEL_FRACTION * self.g;
        if s.is_nan() || s < min {
            return Err(SlackRod { value: s, min });
        }
        let e = n / s;
        let sd = e.dot(&nd);
        let ed = (nd - e * sd) / s;
        let sdd = ed.dot(&nd) + e.dot(&ndd);
        let edd = (ndd - e * sdd - ed * (2.0 * sd)) / s;
        // s e = n three times differentiated.
        let sddd = edd.dot(&nd) + 2.0 * ed.dot(&ndd) + e.dot(&nddd);
        let eddd = (nddd - e * sddd - ed * (3.0 * sdd) - edd * (3.0 * sd)) / s;
        let l = self.l;
        let connection_point = AxisReference {
            pos: w.pos - e * l,
            vel: w.vel - ed * l,
            acc: w.acc - edd * l,
        };
        let (theta, phi) = angles_of(&e);
        // θ̇ = e_θ·ė / cos²φ, φ̇ = e_φ·ė (see crate::plant::rod_direction).
        let (_, e_t, e_p) = crate::plant::rod_direction(theta, phi);
        let cp = phi.cos();
        let angles = (theta, phi, e_t.dot(&ed) / (cp * cp), e_p.dot(&ed));
        Ok(FlatReference {
            connection_point,
            rod: e,
            rod_rate: ed,
            rod_force: self.m2 * s,
            angles,
            connection_point_jerk: w.jerk - eddd * l,
            rod_force_rate: self.m2 * sd,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{rk4, PendulumParams};
    use crate::trajectory::{Path, Profile, Reference};

    #[test]
    fn at_rest_the_rod_hangs_straight_with_the_weight_of_the_reflector() {
        let ff = FlatFeedForward {
            l: 0.3,
            g: 9.81,
            m2: 0.2,
        };
        let r = ff
            .eval(
                &RefSample::rest(Vector3::new(0.1, 0.2, 0.7)),
                &Vector3::zeros(),
            )
            .unwrap();
        assert!((r.connection_point.pos - Vector3::new(0.1, 0.2, 1.0)).norm() < 1e-15);
        assert!((r.rod_force - 0.2 * 9.81).abs() < 1e-12);
        assert_eq!(r.angles, (0.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn free_fall_is_refused() {
        let ff = FlatFeedForward {
            l: 0.3,
            g: 9.81,
            m2: 0.2,
        };
        let mut w = RefSample::rest(Vector3::zeros());
        w.acc.z = -9.0;
        assert!(ff.eval(&w, &Vector3::zeros()).is_err());
        w.acc.z = f64::NAN;
        assert!(ff.eval(&w, &Vector3::zeros()).is_err());
    }

    /// The planned force's rate (from the crackle) is the time derivative
    /// of the planned force along a nonic move: central differences agree
    /// to 1e-6 of its scale.
    #[test]
    fn the_force_rate_is_the_forces_derivative() {
        let ff = FlatFeedForward {
            l: 0.3,
            g: 9.81,
            m2: 0.2,
        };
        let start = Vector3::new(0.0, 0.0, 0.7);
        let path = Path::rest_to_rest(
            start,
            start + Vector3::new(0.4, -0.1, 0.05),
            0.8,
            Profile::Nonic,
        )
        .unwrap();
        let at = |t: f64| ff.eval(&path.sample(t), &path.crackle(t)).unwrap();
        let h = 1e-5;
        let mut largest: f64 = 0.0;
        for k in 1..100 {
            let t = 0.8 * k as f64 / 100.0;
            let (_, fd) = at(t).cable_force(0.5, 9.81);
            let d = (at(t + h).cable_force(0.5, 9.81).0 - at(t - h).cable_force(0.5, 9.81).0)
                / (2.0 * h);
            assert!(
                (d - fd).norm() < 1e-6 * (1.0 + fd.norm()),
                "{t}: {d:?} {fd:?}"
            );
            largest = largest.max(fd.norm());
        }
        assert!(largest > 1.0, "{largest}");
    }

    /// Driving the 5-DoF plant with the flat input along a nonic move makes
    /// the reflector follow the reference: the map is the model's inverse.
    #[test]
    fn the_flat_input_makes_the_plant_follow_the_reference() {
        let p = PendulumParams {
            m1: 0.5,
            m2: 0.2,
            l: 0.3,
            g: 9.81,
        };
        let ff = FlatFeedForward {
            l: p.l,
            g: p.g,
            m2: p.m2,
        };
        let start = Vector3::new(0.0, 0.0, 0.7);
        let path = Path::rest_to_rest(
            start,
            start + Vector3::new(0.4, -0.1, 0.05),
            2.0,
            Profile::Nonic,
        )
        .unwrap();
        let mut s = PendulumParams::rest_at(&Vector3::new(0.0, 0.0, 1.0));
        let h = 1e-4;
        let mut worst: f64 = 0.0;
        let force = |t: f64| {
            let w = path.sample(t);
            let r = ff.eval(&w, &path.crackle(t)).unwrap();
            // F = m1 (r̈1 − g) − S e
            (r.connection_point.acc - Vector3::new(0.0, 0.0, -p.g)) * p.m1 - r.rod * r.rod_force
        };
        let mut t = 0.0;
        for _ in 0..25_000 {
            // Input evaluated at the RK4 stage times: exact up to the integrator.
            let f0 = force(t);
            let fm = force(t + 0.5 * h);
            let f1 = force(t + h);
            let mut k = 0;
            s = rk4(&s, h, |x| {
                let f = [f0, fm, fm, f1][k];
                k += 1;
                p.derivatives(x, &f)
            });
            t += h;
            worst = worst.max((p.reflector(&s) - path.sample(t).pos).norm());
        }
        assert!(worst < 1e-9, "open-loop flat tracking error {worst}");
    }
}
