//! Sinusoidal excitation with a smooth amplitude ramp: the reference of the
//! `robustness` experiment's Table 4 (docs/experiments.md; the paper's Table 4).

use super::{finite, finite_vec, positive_duration, PlanError, RefSample, Reference};
use nalgebra::Vector3;
use std::f64::consts::TAU;

/// `p(t) = center + axis · A(t) · sin(2π f t)` for `0 ≤ t ≤ duration`.
///
/// The envelope `A(t) = A · r(t/T_r)` rises over the ramp time `T_r` with the
/// smoothstep `r(τ) = 3τ² − 2τ³` (as docs/experiments.md specifies), then stays at
/// `A`. At `t = 0` position, velocity and acceleration are zero (the
/// reference starts at rest; the jerk starts at `18 A ω / T_r²`, ω = 2πf).
/// The smoothstep's second derivative steps from `−6/T_r²` to 0 at `T_r`, so
/// the reference's acceleration steps there by `6 A sin(ω T_r) / T_r²`
/// (position and velocity are continuous).
///
/// Optionally ([`Sinusoid::with_ramp_out`]) the envelope falls back to zero
/// over the last `T_out` seconds by the mirrored smoothstep, so the reference
/// ends at rest at `center`. Without it the reference simply stops at
/// `duration` and holds its last position at rest from then on (a velocity
/// step).
///
/// Derivatives up to the fourth are exact (Leibniz's rule on envelope × sine).
/// Inputs: `t`; no state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sinusoid {
    center: Vector3<f64>,
    axis: Vector3<f64>,
    amplitude: f64,
    omega: f64,
    ramp: f64,
    ramp_out: f64,
    duration: f64,
    end: Vector3<f64>,
}

impl Sinusoid {
    /// Sinusoid about `center` (m) along `axis` (any non-zero vector; it is
    /// normalized) with `amplitude` A (m), `frequency` f (Hz, ≥ 0), amplitude
    /// ramp `ramp` T_r (s, ≥ 0; 0 means no ramp, the velocity then starts at
    /// `A ω`) and `duration` (s, > 0, ≥ T_r).
    pub fn new(
        center: Vector3<f64>,
        axis: Vector3<f64>,
        amplitude: f64,
        frequency: f64,
        ramp: f64,
        duration: f64,
    ) -> Result<Self, PlanError> {
        finite_vec(|| "center".into(), &center)?;
        finite_vec(|| "axis".into(), &axis)?;
        let n = axis.norm();
        if n <= 1e-12 {
            return Err(PlanError::OutOfRange {
                field: "axis".into(),
                value: n,
                expected: "a non-zero direction",
            });
        }
        finite(|| "amplitude".into(), amplitude)?;
        non_negative("frequency", frequency)?;
        non_negative("ramp", ramp)?;
        positive_duration(|| "duration".into(), duration)?;
        if ramp > duration {
            return Err(PlanError::OutOfRange {
                field: "ramp".into(),
                value: ramp,
                expected: "at most the duration",
            });
        }
        let mut s = Self {
            center,
            axis: axis / n,
            amplitude,
            omega: TAU * frequency,
            ramp,
            ramp_out: 0.0,
            duration,
            end: center,
        };
        s.end = s.eval(duration).pos;
        Ok(s)
    }

    /// The same sinusoid with its amplitude falling smoothly to zero over
    /// the last `ramp_out` seconds (≥ 0, and ramp + ramp_out ≤ duration), so
    /// it ends at rest at the center.
    pub fn with_ramp_out(mut self, ramp_out: f64) -> Result<Self, PlanError> {
        non_negative("ramp_out", ramp_out)?;
        if self.ramp + ramp_out > self.duration {
            return Err(PlanError::OutOfRange {
                field: "ramp_out".into(),
                value: ramp_out,
                expected: "ramp + ramp_out at most the duration",
            });
        }
        self.ramp_out = ramp_out;
        self.end = self.eval(self.duration).pos;
        Ok(self)
    }

    /// Frequency (Hz).
    pub fn frequency(&self) -> f64 {
        self.omega / TAU
    }

    /// The unit axis.
    pub fn axis(&self) -> Vector3<f64> {
        self.axis
    }

    /// `[A, A', A'', A''', A'''']` of the envelope at `t` in `[0, duration]`.
    fn envelope(&self, t: f64) -> [f64; 5] {
        let a = self.amplitude;
        if self.ramp > 0.0 && t < self.ramp {
            smoothstep(t / self.ramp, 1.0 / self.ramp).map(|x| a * x)
        } else if self.ramp_out > 0.0 && t > self.duration - self.ramp_out {
            let mut r = smoothstep((self.duration - t) / self.ramp_out, -1.0 / self.ramp_out);
            r.iter_mut().for_each(|x| *x *= a);
            r
        } else {
            [a, 0.0, 0.0, 0.0, 0.0]
        }
    }

    fn eval(&self, t: f64) -> RefSample {
        let e = self.envelope(t);
        let w = self.omega;
        let (sn, cs) = (w * t).sin_cos();
        let s = [sn, w * cs, -w * w * sn, -w * w * w * cs, w * w * w * w * sn];
        // Leibniz: (e·s)^(n) = Σ C(n,k) e^(k) s^(n−k).
        const BINOM: [[f64; 5]; 5] = [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0, 0.0],
            [1.0, 3.0, 3.0, 1.0, 0.0],
            [1.0, 4.0, 6.0, 4.0, 1.0],
        ];
        let mut d = [0.0; 5];
        for (n, dn) in d.iter_mut().enumerate() {
            *dn = (0..=n).map(|k| BINOM[n][k] * e[k] * s[n - k]).sum();
        }
        let mut out = RefSample::from_derivatives(d.map(|x| self.axis * x));
        out.pos += self.center;
        out
    }
}

/// `[r, r', r'', r''', r'''']` of the smoothstep `r = 3τ² − 2τ³` at τ, with
/// the chain factor `dτ/dt = k`.
fn smoothstep(tau: f64, k: f64) -> [f64; 5] {
    [
        tau * tau * (3.0 - 2.0 * tau),
        6.0 * tau * (1.0 - tau) * k,
        (6.0 - 12.0 * tau) * k * k,
        -12.0 * k * k * k,
        0.0,
    ]
}

fn non_negative(field: &'static str, x: f64) -> Result<f64, PlanError> {
    finite(|| field.into(), x)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(PlanError::OutOfRange {
            field: field.into(),
            value: x,
            expected: "must be ≥ 0",
        })
    }
}

impl Reference for Sinusoid {
    fn sample(&self, t: f64) -> RefSample {
        if t.is_nan() || t < 0.0 {
            RefSample::rest(self.center)
        } else if t > self.duration {
            RefSample::rest(self.end)
        } else {
            self.eval(t)
        }
    }

    fn duration(&self) -> f64 {
        self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testutil::assert_fd_consistent;

    /// Table 4's excitation: along y about the start, 0.1 m, f0 = √(g/l)/2π
    /// of the default robot (g = 9.81, l = 0.3: f0 = 0.910 Hz), 2 s ramp, 10 s.
    fn table4(factor: f64) -> Sinusoid {
        let f0 = (9.81f64 / 0.3).sqrt() / TAU;
        Sinusoid::new(
            Vector3::new(0.0, 0.0, 0.7),
            Vector3::new(0.0, 2.0, 0.0),
            0.1,
            factor * f0,
            2.0,
            10.0,
        )
        .unwrap()
    }

    #[test]
    fn starts_at_rest_with_the_hand_derived_jerk() {
        let s = table4(1.0);
        let w = TAU * s.frequency();
        assert!((w - (9.81f64 / 0.3).sqrt()).abs() < 1e-12);
        let a = s.sample(0.0);
        assert_eq!(a.pos, Vector3::new(0.0, 0.0, 0.7));
        assert_eq!(a.vel, Vector3::zeros());
        assert_eq!(a.acc, Vector3::zeros());
        // jerk(0) = 3 A''(0) ω = 3 · (6A/T_r²) · ω along y.
        assert!((a.jerk.y - 18.0 * 0.1 * w / 4.0).abs() < 1e-12);
        assert_eq!(s.sample(-1.0), RefSample::rest(Vector3::new(0.0, 0.0, 0.7)));
        // Early in the ramp: y(0.1) = A r(0.05) sin(0.1ω), r(0.05) = 0.00725.
        assert!((s.sample(0.1).pos.y - 0.1 * 0.00725 * (0.1 * w).sin()).abs() < 1e-16);
    }

    #[test]
    fn amplitude_is_a_after_the_ramp() {
        for factor in [0.1, 0.5, 0.9, 1.0] {
            let s = table4(factor);
            let f = s.frequency();
            // Crests: sin(ωt) = 1 at t = (n + ¼)/f; take the first after T_r.
            let n = (2.0 * f - 0.25).ceil();
            let t = (n + 0.25) / f;
            if t <= 10.0 {
                assert!((s.sample(t).pos.y - 0.1).abs() < 1e-12, "factor {factor}");
            }
            // Dense maximum over [T_r, 10 s] (1 ms): A within (ω·0.5 ms)²/2.
            let mut m: f64 = 0.0;
            for k in 2000..=10_000 {
                m = m.max(s.sample(k as f64 * 1e-3).pos.y.abs());
            }
            let tol = 0.1 * (TAU * f * 5e-4).powi(2) / 2.0 + 1e-12;
            assert!(
                m <= 0.1 + 1e-12 && m >= 0.1 - tol,
                "factor {factor}: max {m}"
            );
        }
    }

    #[test]
    fn acceleration_steps_at_the_end_of_the_ramp_by_6a_sin_over_tr2() {
        let s = table4(1.0);
        let w = TAU * s.frequency();
        let eps = 1e-9;
        let (l, r) = (s.sample(2.0 - eps), s.sample(2.0 + eps));
        assert!((l.pos - r.pos).norm() < 1e-9);
        assert!((l.vel - r.vel).norm() < 1e-7);
        let jump = r.acc.y - l.acc.y;
        let want = 6.0 * 0.1 * (2.0 * w).sin() / 4.0;
        assert!((jump - want).abs() < 1e-6, "jump {jump}, want {want}");
        assert!(want.abs() > 0.1); // ≈ 0.146 m/s²: a real step
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let s = Sinusoid::new(
            Vector3::new(0.1, 0.0, 0.8),
            Vector3::new(1.0, 1.0, 0.0),
            0.05,
            1.3,
            1.5,
            6.0,
        )
        .unwrap()
        .with_ramp_out(1.0)
        .unwrap();
        let w = TAU * 1.3;
        let scale = [
            0.05 * w * 3.0,
            0.05 * w * w * 9.0,
            0.05 * w.powi(3) * 27.0,
            0.05 * w.powi(4) * 81.0,
        ];
        for t in [0.05, 0.7, 1.4, 1.6, 2.9, 4.4, 5.2, 5.95] {
            assert_fd_consistent(&s, t, 1e-6, scale, 1e-7);
        }
    }

    #[test]
    fn ramp_out_ends_at_rest_at_the_center() {
        let s = table4(0.5).with_ramp_out(2.0).unwrap();
        let e = s.sample(10.0);
        assert!((e.pos - Vector3::new(0.0, 0.0, 0.7)).norm() < 1e-15);
        assert!(e.vel.norm() < 1e-15);
        assert_eq!(s.sample(11.0), RefSample::rest(e.pos));
        // Without a ramp-out it holds where it stopped.
        let s = table4(0.5);
        assert_eq!(s.sample(11.0).pos, s.sample(10.0).pos);
        assert_eq!(s.sample(11.0).vel, Vector3::zeros());
    }

    #[test]
    fn errors_name_the_field() {
        let c = Vector3::new(0.0, 0.0, 0.7);
        let y = Vector3::y();
        let e = Sinusoid::new(c, Vector3::zeros(), 0.1, 1.0, 2.0, 10.0).unwrap_err();
        assert!(e.to_string().starts_with("axis"), "{e}");
        let e = Sinusoid::new(c, y, f64::NAN, 1.0, 2.0, 10.0).unwrap_err();
        assert_eq!(e.to_string(), "amplitude is not finite");
        let e = Sinusoid::new(c, y, 0.1, -1.0, 2.0, 10.0).unwrap_err();
        assert!(e.to_string().starts_with("frequency = -1"), "{e}");
        let e = Sinusoid::new(c, y, 0.1, 1.0, -2.0, 10.0).unwrap_err();
        assert!(e.to_string().starts_with("ramp = -2"), "{e}");
        let e = Sinusoid::new(c, y, 0.1, 1.0, 2.0, 0.0).unwrap_err();
        assert!(e.to_string().starts_with("duration must be"), "{e}");
        let e = Sinusoid::new(c, y, 0.1, 1.0, 12.0, 10.0).unwrap_err();
        assert!(e.to_string().starts_with("ramp = 12"), "{e}");
        let e = table4(1.0).with_ramp_out(9.0).unwrap_err();
        assert!(e.to_string().starts_with("ramp_out = 9"), "{e}");
    }
}
