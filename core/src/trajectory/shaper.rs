//! Input shaping (Singer & Seering, "Preshaping command inputs to reduce
//! system vibration", 1990): a reference convolved with a few impulses so
//! that a lightly damped mode — here the pendulum under the connection point,
//! `ω_n ≈ √(g/l)` — is left without residual vibration.
//!
//! With `K = exp(−ζπ/√(1−ζ²))` and the damped period `T_d = 2π/(ω_n√(1−ζ²))`:
//!
//! | shaper | amplitudes | times |
//! | --- | --- | --- |
//! | ZV | `1/(1+K)`, `K/(1+K)` | `0`, `T_d/2` |
//! | ZVD | `1/(1+K)²`, `2K/(1+K)²`, `K²/(1+K)²` | `0`, `T_d/2`, `T_d` |
//!
//! The amplitudes sum to 1, so a shaped reference starts and ends where the
//! reference does. ZV cancels the mode exactly at `(ω_n, ζ)`; ZVD also
//! zeroes the residual's derivative with respect to frequency, so it is much
//! less sensitive to a wrong `ω_n` at the price of twice the delay: for an
//! undamped mode at frequency ratio `r = ω/ω_n` the residual vibration ratio
//! is `|cos(πr/2)|` (ZV) and `cos²(πr/2)` (ZVD), i.e. 0.309 and 0.095 at 20 %
//! error.

use super::{finite, PlanError, RefSample, Reference};
use std::f64::consts::PI;

/// A sequence of up to three impulses `(times[k], amplitudes[k])`,
/// `k < n`, with amplitudes summing to 1 and `times[0] = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaper {
    amplitudes: [f64; 3],
    times: [f64; 3],
    n: usize,
}

impl Shaper {
    /// No shaping: one unit impulse at 0.
    pub fn identity() -> Self {
        Self {
            amplitudes: [1.0, 0.0, 0.0],
            times: [0.0; 3],
            n: 1,
        }
    }

    /// Zero-vibration shaper for natural frequency `omega_n` (rad/s, > 0)
    /// and damping ratio `zeta` (0 ≤ ζ < 1).
    pub fn zv(omega_n: f64, zeta: f64) -> Result<Self, PlanError> {
        let (k, td) = Self::design(omega_n, zeta)?;
        Ok(Self {
            amplitudes: [1.0 / (1.0 + k), k / (1.0 + k), 0.0],
            times: [0.0, td / 2.0, 0.0],
            n: 2,
        })
    }

    /// Zero-vibration-and-derivative shaper for `omega_n` (rad/s, > 0) and
    /// `zeta` (0 ≤ ζ < 1).
    pub fn zvd(omega_n: f64, zeta: f64) -> Result<Self, PlanError> {
        let (k, td) = Self::design(omega_n, zeta)?;
        let d = (1.0 + k) * (1.0 + k);
        Ok(Self {
            amplitudes: [1.0 / d, 2.0 * k / d, k * k / d],
            times: [0.0, td / 2.0, td],
            n: 3,
        })
    }

    /// `(K, T_d)` for a mode, after validating it.
    fn design(omega_n: f64, zeta: f64) -> Result<(f64, f64), PlanError> {
        finite(|| "omega_n".into(), omega_n)?;
        finite(|| "zeta".into(), zeta)?;
        if omega_n <= 0.0 {
            return Err(PlanError::OutOfRange {
                field: "omega_n".into(),
                value: omega_n,
                expected: "a natural frequency > 0 rad/s",
            });
        }
        if !(0.0..1.0).contains(&zeta) {
            return Err(PlanError::OutOfRange {
                field: "zeta".into(),
                value: zeta,
                expected: "a damping ratio in [0, 1)",
            });
        }
        let root = (1.0 - zeta * zeta).sqrt();
        Ok(((-zeta * PI / root).exp(), 2.0 * PI / (omega_n * root)))
    }

    /// The impulse amplitudes (they sum to 1).
    pub fn amplitudes(&self) -> &[f64] {
        &self.amplitudes[..self.n]
    }

    /// The impulse times (s), the first 0.
    pub fn times(&self) -> &[f64] {
        &self.times[..self.n]
    }

    /// Time of the last impulse (s): the delay the shaper adds.
    pub fn length(&self) -> f64 {
        self.times[self.n - 1]
    }

    /// Residual vibration ratio `V(ω, ζ)` of a mode with natural frequency
    /// `omega` (rad/s) and damping `zeta` (< 1), in Singer & Seering's
    /// convention: `V = e^(−ζω t_N) |Σ A_k e^(ζω t_k) e^(i ω_d t_k)|`, the
    /// amplitude of the vibration left after the last impulse relative to
    /// that of a unit impulse (or step) applied at the last impulse's time
    /// `t_N`. For ζ = 0 it is simply the ratio to the unshaped input's.
    pub fn residual(&self, omega: f64, zeta: f64) -> f64 {
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        let tn = self.length();
        let (mut c, mut s) = (0.0, 0.0);
        for (a, t) in self.amplitudes().iter().zip(self.times()) {
            let e = a * (zeta * omega * (t - tn)).exp();
            c += e * (wd * t).cos();
            s += e * (wd * t).sin();
        }
        c.hypot(s)
    }
}

/// A reference convolved with a [`Shaper`]:
/// `sample(t) = Σ_k A_k · inner.sample(t − t_k)`.
///
/// Every derivative is the same sum of the inner reference's derivatives, so
/// they stay exact. Because the inner reference holds its start before 0
/// and its end after its duration, and the amplitudes sum to 1, the shaped
/// reference does the same, with the duration extended by the shaper's
/// length. Costs `n` inner samples per sample; no allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Shaped<R: Reference> {
    inner: R,
    shaper: Shaper,
}

impl<R: Reference> Shaped<R> {
    /// Shapes `inner` with `shaper`.
    pub fn new(inner: R, shaper: Shaper) -> Self {
        Self { inner, shaper }
    }

    /// The unshaped reference.
    pub fn inner(&self) -> &R {
        &self.inner
    }

    /// The shaper.
    pub fn shaper(&self) -> &Shaper {
        &self.shaper
    }
}

impl<R: Reference> Reference for Shaped<R> {
    fn sample(&self, t: f64) -> RefSample {
        if self.shaper.n == 1 {
            return self.inner.sample(t);
        }
        let mut out = RefSample::rest(nalgebra::Vector3::zeros());
        for (a, tk) in self.shaper.amplitudes().iter().zip(self.shaper.times()) {
            out.add_scaled(*a, &self.inner.sample(t - tk));
        }
        out
    }

    fn duration(&self) -> f64 {
        self.inner.duration() + self.shaper.length()
    }

    fn crackle(&self, t: f64) -> nalgebra::Vector3<f64> {
        if self.shaper.n == 1 {
            return self.inner.crackle(t);
        }
        self.shaper
            .amplitudes()
            .iter()
            .zip(self.shaper.times())
            .map(|(a, tk)| self.inner.crackle(t - tk) * *a)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testutil::assert_fd_consistent;
    use crate::trajectory::{Path, Profile};
    use nalgebra::Vector3;

    /// The default robot's pendulum: ω_n = √(g/l) = √(9.81/0.3) = 5.718 rad/s.
    fn omega_n() -> f64 {
        (9.81f64 / 0.3).sqrt()
    }

    /// A unit step along x at t = 0 (a reference without derivatives).
    struct Step;
    impl Reference for Step {
        fn sample(&self, t: f64) -> RefSample {
            RefSample::rest(Vector3::new(if t >= 0.0 { 1.0 } else { 0.0 }, 0.0, 0.0))
        }
        fn duration(&self) -> f64 {
            0.0
        }
    }

    /// Exact propagation over `h` of `x'' + 2ζω x' + ω² x = ω² u`, u constant.
    fn propagate(x: f64, v: f64, u: f64, h: f64, w: f64, zeta: f64) -> (f64, f64) {
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let (e0, s) = (x - u, zeta * w);
        let b = (v + s * e0) / wd;
        let (sn, cs) = (wd * h).sin_cos();
        let decay = (-s * h).exp();
        let e = decay * (e0 * cs + b * sn);
        let de = decay * (-s * (e0 * cs + b * sn) + wd * (-e0 * sn + b * cs));
        (u + e, de)
    }

    /// Amplitude of the free vibration about `u` of the state (x, v).
    fn amplitude(x: f64, v: f64, u: f64, w: f64, zeta: f64) -> f64 {
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let e = x - u;
        e.hypot((v + zeta * w * e) / wd)
    }

    /// Residual vibration after a shaped unit step on a plant (w, zeta),
    /// simulated exactly through the shaped reference's constant pieces,
    /// relative to the unshaped step's at the same time.
    fn step_residual(shaper: Shaper, w: f64, zeta: f64) -> f64 {
        let r = Shaped::new(Step, shaper);
        let (mut x, mut v) = (0.0, 0.0);
        let times = shaper.times();
        for k in 0..times.len() {
            let u = r.sample(times[k]).pos.x;
            let h = if k + 1 < times.len() {
                times[k + 1] - times[k]
            } else {
                0.0
            };
            (x, v) = propagate(x, v, u, h, w, zeta);
        }
        let tn = shaper.length();
        let (xu, vu) = propagate(0.0, 0.0, 1.0, tn, w, zeta);
        amplitude(x, v, 1.0, w, zeta) / amplitude(xu, vu, 1.0, w, zeta)
    }

    /// RK4 of `x'' = ω² (u(t) − x)` with `u` the reference's x, from rest
    /// at `u(0)` over `[0, t_end]` with `n` steps; returns the free
    /// vibration amplitude about the reference's end.
    fn rk4_residual<R: Reference>(r: &R, w: f64, t_end: f64, n: usize) -> f64 {
        let dt = t_end / n as f64;
        let f = |t: f64, x: f64, v: f64| (v, w * w * (r.sample(t).pos.x - x));
        let (mut x, mut v) = (r.sample(0.0).pos.x, 0.0);
        for i in 0..n {
            let t = i as f64 * dt;
            let k1 = f(t, x, v);
            let k2 = f(t + dt / 2.0, x + dt / 2.0 * k1.0, v + dt / 2.0 * k1.1);
            let k3 = f(t + dt / 2.0, x + dt / 2.0 * k2.0, v + dt / 2.0 * k2.1);
            let k4 = f(t + dt, x + dt * k3.0, v + dt * k3.1);
            x += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            v += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        }
        amplitude(x, v, r.sample(t_end).pos.x, w, 0.0)
    }

    #[test]
    fn amplitudes_and_times_hand_computed() {
        let w = omega_n();
        let zv = Shaper::zv(w, 0.0).unwrap();
        assert_eq!(zv.amplitudes(), &[0.5, 0.5]);
        assert!((zv.times()[1] - PI / w).abs() < 1e-15); // T_d/2 = 0.5494 s
        let zvd = Shaper::zvd(w, 0.0).unwrap();
        assert_eq!(zvd.amplitudes(), &[0.25, 0.5, 0.25]);
        assert!((zvd.length() - 2.0 * PI / w).abs() < 1e-15);
        // ζ = 0.1: K = exp(−0.1π/√0.99) = 0.729248.
        let zv = Shaper::zv(1.0, 0.1).unwrap();
        let want = [0.578_286_181_653_591_6, 0.421_713_818_346_408_4];
        for (a, b) in zv.amplitudes().iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
        assert!((zv.length() - 3.157_419_416_998_276).abs() < 1e-14);
        let zvd = Shaper::zvd(1.0, 0.1).unwrap();
        let want = [
            0.334_414_907_891_490_75,
            0.487_742_547_524_201_7,
            0.177_842_544_584_307_5,
        ];
        for (a, b) in zvd.amplitudes().iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
        assert_eq!(Shaper::identity().amplitudes(), &[1.0]);
        assert_eq!(Shaper::identity().length(), 0.0);
    }

    #[test]
    fn amplitudes_sum_to_one() {
        for zeta in [0.0, 0.02, 0.1, 0.5, 0.9] {
            for s in [
                Shaper::zv(5.7, zeta).unwrap(),
                Shaper::zvd(5.7, zeta).unwrap(),
            ] {
                let sum: f64 = s.amplitudes().iter().sum();
                assert!((sum - 1.0).abs() < 1e-15, "zeta {zeta}: {sum}");
                assert!(s.amplitudes().iter().all(|&a| a > 0.0));
            }
        }
    }

    #[test]
    fn shaped_step_leaves_no_residual_vibration() {
        let w = omega_n();
        // Unshaped: the step leaves amplitude 1 (the whole step).
        assert!((step_residual(Shaper::identity(), w, 0.0) - 1.0).abs() < 1e-15);
        for zeta in [0.0, 0.05, 0.1] {
            for s in [Shaper::zv(w, zeta).unwrap(), Shaper::zvd(w, zeta).unwrap()] {
                let r = step_residual(s, w, zeta);
                assert!(r < 1e-6, "zeta {zeta}, n {}: residual ratio {r:e}", s.n);
                assert!(r < 1e-14, "exact propagation: {r:e}");
                assert!(s.residual(w, zeta) < 1e-15);
            }
        }
    }

    #[test]
    fn zvd_is_robust_to_a_20_percent_frequency_error() {
        let w = omega_n();
        let (zv, zvd) = (Shaper::zv(w, 0.0).unwrap(), Shaper::zvd(w, 0.0).unwrap());
        for r in [1.2, 0.8] {
            let a = step_residual(zv, r * w, 0.0);
            let b = step_residual(zvd, r * w, 0.0);
            // |cos(πr/2)| = 0.309017 and cos²(πr/2) = 0.095492 for r = 1.2 or 0.8.
            assert!((a - 0.309_016_994_374_947_3).abs() < 1e-12, "ZV {a}");
            assert!((b - 0.095_491_502_812_526_2).abs() < 1e-12, "ZVD {b}");
            assert!(b < a / 3.0);
            assert!((zv.residual(r * w, 0.0) - a).abs() < 1e-12);
            assert!((zvd.residual(r * w, 0.0) - b).abs() < 1e-12);
        }
        // Damped (ζ = 0.1 designed and true), 20 % fast: the simulation
        // relative to the unshaped step at the same time equals V · e^(ζω t_N)
        // (V is relative to an input at t_N).
        let zeta = 0.1;
        for s in [Shaper::zv(w, zeta).unwrap(), Shaper::zvd(w, zeta).unwrap()] {
            let sim = step_residual(s, 1.2 * w, zeta);
            let v = s.residual(1.2 * w, zeta);
            let want = v * (zeta * 1.2 * w * s.length()).exp();
            assert!((sim - want).abs() < 1e-12, "n {}: {sim} vs {want}", s.n);
        }
        let (a, b) = (
            step_residual(Shaper::zv(w, zeta).unwrap(), 1.2 * w, zeta),
            step_residual(Shaper::zvd(w, zeta).unwrap(), 1.2 * w, zeta),
        );
        // 0.370786 and 0.137482 (cross-checked by the closed form above).
        assert!((a - 0.370_786_300_757_044_8).abs() < 1e-9, "ZV {a}");
        assert!((b - 0.137_482_480_829_093_8).abs() < 1e-9, "ZVD {b}");
    }

    #[test]
    fn shaped_smooth_move_on_rk4_oscillator() {
        // A septic 0 → 1 m move in 0.3 s (a quarter of the 1.1 s pendulum
        // period) leaves the undamped oscillator swinging with amplitude
        // |∫ u'(t) e^{−iωt} dt| = 0.959802087188974 (midpoint quadrature,
        // 2e5 points); shaped, essentially nothing.
        let w = omega_n();
        let mv = Path::rest_to_rest(Vector3::zeros(), Vector3::x(), 0.3, Profile::Septic).unwrap();
        let t_end = 3.0;
        let n = 30_000;
        let base = rk4_residual(&mv, w, t_end, n);
        assert!(
            (base - 0.959_802_087_188_974).abs() < 1e-9,
            "unshaped residual {base}"
        );
        for s in [Shaper::zv(w, 0.0).unwrap(), Shaper::zvd(w, 0.0).unwrap()] {
            let shaped = Shaped::new(mv.clone(), s);
            assert!(shaped.duration() < t_end);
            let r = rk4_residual(&shaped, w, t_end, n);
            assert!(r < 1e-6 * base, "n {}: {r:e} vs {base}", s.n);
        }
    }

    #[test]
    fn shaped_reference_is_exact_and_at_rest_outside() {
        let w = omega_n();
        let p0 = Vector3::new(0.0, 0.0, 0.7);
        let p1 = Vector3::new(0.4, 0.0, 0.7);
        let mv = Path::rest_to_rest(p0, p1, 2.0, Profile::Nonic).unwrap();
        let s = Shaped::new(mv, Shaper::zvd(w, 0.0).unwrap());
        assert!((s.duration() - (2.0 + 2.0 * PI / w)).abs() < 1e-14);
        assert_eq!(s.sample(-0.1), RefSample::rest(p0));
        let e = s.sample(s.duration() + 0.1);
        assert!((e.pos - p1).norm() < 1e-15 && e.vel.norm() == 0.0);
        let end = s.sample(s.duration());
        assert!(
            (end.pos - p1).norm() < 1e-14 && end.vel.norm() < 1e-13,
            "{end:?}"
        );
        // Peak velocity drops: the middle impulse carries half the move.
        let scale = [1.0, 5.0, 30.0, 200.0];
        for t in [0.2, 0.7, 1.3, 2.1, 2.6, 3.0] {
            assert_fd_consistent(&s, t, 1e-6, scale, 1e-7);
        }
        // At t = 1 s, the inner move at 1, 1 − T/2, 1 − T (before its start).
        let th = PI / w;
        let inner = s.inner();
        let want = 0.25 * inner.sample(1.0).vel + 0.5 * inner.sample(1.0 - th).vel;
        assert!((s.sample(1.0).vel - want).norm() < 1e-15);
    }

    #[test]
    fn bad_modes_are_refused_by_name() {
        let e = Shaper::zv(0.0, 0.0).unwrap_err();
        assert!(e.to_string().starts_with("omega_n = 0"), "{e}");
        let e = Shaper::zvd(5.0, 1.0).unwrap_err();
        assert!(e.to_string().starts_with("zeta = 1"), "{e}");
        let e = Shaper::zvd(5.0, -0.1).unwrap_err();
        assert!(e.to_string().starts_with("zeta = -0.1"), "{e}");
        let e = Shaper::zv(f64::NAN, 0.0).unwrap_err();
        assert_eq!(e.to_string(), "omega_n is not finite");
    }
}
