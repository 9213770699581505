//! The linear filters of the coupling (section 3.3, fig. 5): the high-pass on
//! the measured pendulum angles and the low-pass "integrator" on the damping
//! signal. Both are first order and discretized exactly for a signal held over
//! the control period (zero-order hold), so they are exact at any `dt`.

use nalgebra::Vector3;

/// `e^x` of the last argument, kept: a filter's decay over a control period
/// is the same every period, and its exponential costs more than the rest of
/// its step. Bit for bit what `x.exp()` gives: computed again whenever the
/// argument's bits change. A cache, not part of a filter's value: any two
/// compare equal.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ExpOf {
    x: f64,
    value: f64,
}

impl ExpOf {
    /// Holds `e^0 = 1`.
    pub(crate) const fn new() -> Self {
        Self { x: 0.0, value: 1.0 }
    }

    /// `e^x`.
    #[inline]
    pub(crate) fn of(&mut self, x: f64) -> f64 {
        if x.to_bits() != self.x.to_bits() {
            self.x = x;
            self.value = x.exp();
        }
        self.value
    }
}

impl PartialEq for ExpOf {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// First-order high-pass `H(s) = s / (s + ω)`, `ω = 2π f_c`.
///
/// Input: a signal `x`. State: its low-pass part `x_lp` (`ẋ_lp = ω (x − x_lp)`).
/// Output: `x − x_lp`. It removes the constant offset a calibration error puts
/// on the measured angles (section 3.3, "Measuring angles").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighPass {
    omega: f64,
    low: f64,
    decay: ExpOf,
}

impl HighPass {
    /// A filter with corner frequency `f_c` Hz, its state at `x0` (output 0).
    pub fn new(f_c: f64, x0: f64) -> Self {
        Self {
            omega: 2.0 * std::f64::consts::PI * f_c,
            low: x0,
            decay: ExpOf::new(),
        }
    }

    /// One period `dt` with input `x`; returns the output.
    #[inline]
    pub fn step(&mut self, x: f64, dt: f64) -> f64 {
        self.low += (1.0 - self.decay.of(-self.omega * dt)) * (x - self.low);
        x - self.low
    }

    /// One period with the state frozen: the output against the last bias estimate.
    #[inline]
    pub fn hold(&self, x: f64) -> f64 {
        x - self.low
    }

    /// The internal low-pass state.
    pub fn state(&self) -> f64 {
        self.low
    }

    /// Changes the corner frequency, keeping the state (bumpless).
    pub fn set_corner(&mut self, f_c: f64) {
        self.omega = 2.0 * std::f64::consts::PI * f_c;
    }
}

/// The low-pass that "approximately works as an integrator" (section 3.3):
/// `ξ̇ = u − ω ξ`, i.e. `1 / (s + ω)`, `ω = 2π f_c`. Above `f_c` it integrates;
/// below, its DC gain `1/ω` bounds the drift a pure integrator would have
/// after the high-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakyIntegrator {
    omega: f64,
    state: Vector3<f64>,
    decay: ExpOf,
}

impl LeakyIntegrator {
    /// A leaky integrator with corner `f_c` Hz, at zero.
    pub fn new(f_c: f64) -> Self {
        Self {
            omega: 2.0 * std::f64::consts::PI * f_c,
            state: Vector3::zeros(),
            decay: ExpOf::new(),
        }
    }

    /// One period `dt` with input `u` held over it; returns `ξ`.
    #[inline]
    pub fn step(&mut self, u: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        let k = self.decay.of(-self.omega * dt);
        let gain = if self.omega > 0.0 {
            (1.0 - k) / self.omega
        } else {
            dt
        };
        self.state = self.state * k + u * gain;
        self.state
    }

    /// The state `ξ`.
    pub fn state(&self) -> Vector3<f64> {
        self.state
    }

    /// Changes the corner frequency, keeping the state (bumpless).
    pub fn set_corner(&mut self, f_c: f64) {
        self.omega = 2.0 * std::f64::consts::PI * f_c;
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.state = Vector3::zeros();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn high_pass_removes_an_offset_with_its_time_constant() {
        let mut hp = HighPass::new(0.05, 0.0);
        let dt = 1e-3;
        let tau = 1.0 / (2.0 * PI * 0.05);
        let n = (tau / dt).round() as usize;
        let mut y = 0.0;
        for _ in 0..n {
            y = hp.step(0.01, dt);
        }
        // A step of 0.01 decays to 0.01 e^-1 after one time constant.
        let t = n as f64 * dt;
        assert!((y - 0.01 * (-t / tau).exp()).abs() < 1e-12, "{y}");
    }

    #[test]
    fn high_pass_passes_a_fast_sine_with_the_analytic_gain() {
        let fc = 0.05;
        let f = 2.0;
        let mut hp = HighPass::new(fc, 0.0);
        let dt = 1e-3;
        let mut peak: f64 = 0.0;
        for i in 0..200_000 {
            let t = i as f64 * dt;
            let y = hp.step((2.0 * PI * f * t).sin(), dt);
            if t > 190.0 {
                peak = peak.max(y.abs());
            }
        }
        let gain = f / (f * f + fc * fc).sqrt();
        assert!((peak - gain).abs() < 2e-3, "{peak} vs {gain}");
    }

    #[test]
    fn leaky_integrator_integrates_fast_and_saturates_slow() {
        let mut li = LeakyIntegrator::new(0.02);
        let dt = 1e-3;
        let u = Vector3::new(1.0, -2.0, 0.5);
        for _ in 0..100 {
            li.step(&u, dt);
        }
        // After 0.1 s ≪ 1/ω ≈ 8 s it is nearly an integrator: ξ ≈ u t.
        let w = 2.0 * PI * 0.02;
        let exact = u * (1.0 - (-w * 0.1f64).exp()) / w;
        assert!((li.state() - exact).norm() < 1e-12);
        assert!((li.state() - u * 0.1).norm() < 0.01 * 0.1 * u.norm());
        for _ in 0..200_000 {
            li.step(&u, dt);
        }
        // DC gain 1/ω.
        assert!((li.state() - u / w).norm() < 1e-6);
    }
}
