//! Beyond the paper: an online estimate of the masses the laws invert (the
//! `m` of `D(x) = U(x)/m`, eq. 31, and the reflector's `m2` of the flat law).
//!
//! The paper's tables 1-3 show what a wrong model mass costs; the mass of a
//! cable robot's end effector is also the quantity most likely to change in
//! use (a tool, a payload). Newton's law of the whole end effector is linear
//! in its masses:
//!
//! ```text
//! U(x) f = m1 (r̈1 + g ẑ) + m2 (r̈2 + g ẑ) = M φ + m2 ψ,
//! M = m1 + m2,   φ = r̈1 + g ẑ,   ψ = r̈2 − r̈1
//! ```
//!
//! The regressor `φ` of the whole mass `M` is kept well away from zero by
//! gravity at any pose, so `M` is identifiable at rest as well as in motion;
//! the pendulum's relative acceleration `ψ` (horizontal, while it swings)
//! tells `m2` apart. `φ` is measured; `ψ` is taken from the plan where the
//! law plans the swing (`flat`; where it does not, `ψ = 0` and `m2` stays the
//! model's): a measured `ψ` carries the sensor noise, to which the commanded
//! force answers through the loop, and a regression on it comes out biased
//! (by +25 % on the built-in robot with the `sensors` noise), one on the
//! plan does not. Both sides pass through the same first-order low-pass
//! `Q(s) = ω/(s + ω)` (the filtered-regressor form: `Q s` turns the
//! estimated velocity into an acceleration without differencing noise), and
//! `θ = [M, m2]` is the exponentially weighted least-squares solution
//!
//! ```text
//! (Σ λᵏ Φᵀ Φ + W) θ̂ = Σ λᵏ Φᵀ y + W θ_model,   Φ = [φ ψ],   λ = e^(−dt/T)
//! ```
//!
//! The model's `M` enters as a prior worth [`PRIOR_S`] of data that is
//! forgotten like the data (a wrong model is corrected as soon as the first
//! accelerations show); the model's `m2` is a lasting regularisation `W` of
//! [`M2_WEIGHT`], so that `m2` stays put while the pendulum hangs still
//! (nothing then tells it apart) and moves to the data while it swings. The
//! force side uses the commanded forces through the drives' modelled lag and
//! the measurement delay, so that it lines up with the measured velocities.
//! What the law cannot know (winch friction) enters as noise of a few
//! hundredths of a newton against a weight of several newtons.
//!
//! The estimate stops while a force is clamped or `D(x)` is singular (the
//! applied force is then not the commanded one) and while the caller holds it
//! (at rest and settled, where the integrators take over, so that it does not
//! follow the stick-slip); each mass stays within [`MASS_RANGE`] of the
//! model's, and `m2` below `M`.

use super::filters::ExpOf;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Each estimated mass stays within these multiples of the model's.
pub const MASS_RANGE: (f64, f64) = (0.1, 10.0);

/// Longest measurement delay the estimator lines up with, periods (the
/// config's limit).
pub const MAX_DELAY: usize = 100;

/// Weight of the model's whole mass as a prior, in seconds of data at rest:
/// short, so that a wrong model is corrected as soon as the first
/// accelerations are seen (gravity makes every period informative).
pub const PRIOR_S: f64 = 0.02;

/// Lasting weight of the model's `m2`, (m/s²)²·s: about 0.1 s of a swing
/// with 0.3 m/s² of relative acceleration.
pub const M2_WEIGHT: f64 = 0.01;

/// The `m2` row of the estimate remembers this many times longer than the
/// whole mass's (see [`MassEstimator::step`]).
pub const M2_MEMORY: f64 = 10.0;

/// Corner of the low-pass `Q(s)` on both sides of Newton's law, Hz.
pub const FILTER_HZ: f64 = 20.0;

/// Online least-squares estimate of the end effector's masses.
///
/// Inputs per period: the estimated velocity of the connection point, the
/// unit matrix `U(x)` at the estimate, the commanded cable forces, the
/// planned relative acceleration of the reflector (if any) and whether to
/// update. State: the drive-lag model, the delay
/// line, the filters, the weighted sums. Output: `M̂` and `m̂2`.
#[derive(Debug, Clone, PartialEq)]
pub struct MassEstimator {
    model: Vector2<f64>,
    g: f64,
    forget_s: f64,
    lag_s: f64,
    omega: f64,
    lagged: Vector3<f64>,
    /// Known force of the last `delay + 1` periods, a ring at `head`
    /// (fixed size: cloning the law at a gains change does not allocate).
    line: [Vector3<f64>; MAX_DELAY + 1],
    delay: usize,
    head: usize,
    started: bool,
    /// Filtered `ṙ1`, known force and planned `ψ`.
    filtered: Option<[Vector3<f64>; 3]>,
    info: Matrix2<f64>,
    moment: Vector2<f64>,
    estimate: Vector2<f64>,
    /// The period's decays: the drive lag's, the filter's, the two
    /// forgetting factors.
    decays: [ExpOf; 4],
}

impl MassEstimator {
    /// An estimator starting at the model's whole mass `whole` and reflector
    /// mass `reflector` (kg), gravity `g`, forgetting time constant
    /// `forget_s` (s, > 0), drive lag `lag_s` (s, ≥ 0) and measurement delay
    /// `delay` periods. Before its first period the drives are taken to be
    /// at the first commanded forces.
    pub fn new(
        whole: f64,
        reflector: f64,
        g: f64,
        forget_s: f64,
        lag_s: f64,
        delay: usize,
    ) -> Self {
        let model = Vector2::new(whole, reflector);
        let info = Matrix2::new(g * g * PRIOR_S, 0.0, 0.0, 0.0);
        Self {
            model,
            g,
            forget_s,
            lag_s,
            omega: 2.0 * std::f64::consts::PI * FILTER_HZ,
            lagged: Vector3::zeros(),
            line: [Vector3::zeros(); MAX_DELAY + 1],
            delay: delay.min(MAX_DELAY),
            head: 0,
            started: false,
            filtered: None,
            info,
            moment: info * model,
            estimate: model,
            decays: [ExpOf::new(); 4],
        }
    }

    /// The estimated whole mass `M̂ = m̂1 + m̂2`, kg.
    pub fn mass(&self) -> f64 {
        self.estimate.x
    }

    /// The estimated reflector mass `m̂2`, kg.
    pub fn reflector_mass(&self) -> f64 {
        self.estimate.y
    }

    /// The end effector gained `delta` kg at its reflector (a payload
    /// gripped, or released with `delta < 0`): the whole mass and `m2`, the
    /// model's and the estimate's, move by `delta` at once. The sums are
    /// moved with them (`moment += info · δ`), so the estimate goes on from
    /// there instead of unlearning the old mass at the forgetting rate.
    pub fn shift(&mut self, delta: f64) {
        let d = Vector2::new(delta, delta);
        self.model += d;
        self.estimate += d;
        self.moment += self.info * d;
    }

    /// Changes the forgetting time constant, keeping the estimate: the sums
    /// are rescaled to the new horizon.
    pub fn set_forgetting(&mut self, forget_s: f64) {
        let k = forget_s / self.forget_s;
        self.info *= k;
        self.moment *= k;
        self.forget_s = forget_s;
    }

    /// One period `dt`: `velocity` is the estimated `ṙ1` of this period,
    /// `unit` the matrix `U(x)` at the estimate, `forces` the cable forces
    /// commanded this period, `planned` the planned relative acceleration
    /// `ψ = r̈2 − r̈1` where the law has a plan of the swing (without one `ψ`
    /// is taken as zero and `m2` stays the model's), and `update` false
    /// holds the estimate (the filters still run).
    pub fn step(
        &mut self,
        velocity: &Vector3<f64>,
        unit: &Matrix3<f64>,
        forces: &Vector3<f64>,
        planned: Option<&Vector3<f64>>,
        update: bool,
        dt: f64,
    ) {
        // Drive lag, exact for a command held over the period.
        let b = if self.lag_s > 0.0 {
            1.0 - self.decays[0].of(-dt / self.lag_s)
        } else {
            1.0
        };
        if !self.started {
            self.started = true;
            self.lagged = *forces;
            self.line = [unit * self.lagged; MAX_DELAY + 1];
        }
        self.lagged += (forces - self.lagged) * b;
        // The velocity measured now answers the force of `delay + 1`
        // periods ago: the ring slot about to be overwritten.
        let known = self.line[self.head];
        self.line[self.head] = unit * self.lagged;
        self.head = (self.head + 1) % (self.delay + 1);
        let a = 1.0 - self.decays[1].of(-self.omega * dt);
        let raw = [*velocity, known, planned.copied().unwrap_or_default()];
        let old = self.filtered.unwrap_or(raw);
        let new = [0, 1, 2].map(|i| old[i] + (raw[i] - old[i]) * a);
        self.filtered = Some(new);
        if !update {
            return;
        }
        // `Q s ṙ1`, the filtered acceleration over this period, and the
        // planned `ψ` through the same `Q` (see the module doc).
        let phi = (new[0] - old[0]) * (1.0 / dt) + Vector3::new(0.0, 0.0, self.g);
        let y = new[1];
        let psi = new[2];
        let lambda = self.decays[2].of(-dt / self.forget_s);
        let gram = Matrix2::new(
            phi.norm_squared(),
            phi.dot(&psi),
            phi.dot(&psi),
            psi.norm_squared(),
        );
        // Each moment equation forgets at its own pace: m2 is told apart
        // only while the pendulum swings, so its row keeps a longer memory.
        let lambda2 = self.decays[3].of(-dt / (M2_MEMORY * self.forget_s));
        let decay = Matrix2::new(lambda, 0.0, 0.0, lambda2);
        self.info = decay * self.info + gram * dt;
        self.moment = decay * self.moment + Vector2::new(phi.dot(&y), psi.dot(&y)) * dt;
        let w = Matrix2::new(0.0, 0.0, 0.0, M2_WEIGHT);
        if let Some(theta) = solve2(&(self.info + w), &(self.moment + w * self.model)) {
            let (lo, hi) = MASS_RANGE;
            let whole = theta.x.clamp(lo * self.model.x, hi * self.model.x);
            let reflector = theta
                .y
                .clamp(lo * self.model.y, hi * self.model.y)
                .min(0.9 * whole);
            if whole.is_finite() && reflector.is_finite() {
                self.estimate = Vector2::new(whole, reflector);
            }
        }
    }
}

/// `a x = b` for a 2×2 `a` by Cramer's rule; `None` where `a` is singular.
#[inline]
fn solve2(a: &Matrix2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    Some(Vector2::new(
        (b.x * a[(1, 1)] - a[(0, 1)] * b.y) / det,
        (a[(0, 0)] * b.y - a[(1, 0)] * b.x) / det,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    /// A pendulum-free end effector: the connection point and the reflector
    /// as one rigid body `m1 + m2` pushed by a sinusoidal force, plus a
    /// relative acceleration `psi(t)` of the reflector with its reaction on
    /// the connection point, so that `U f = M φ + m2 ψ` holds exactly.
    fn converge(m: (f64, f64), model: (f64, f64), lag: f64, delay: usize) -> (f64, f64) {
        let dt = 1e-3;
        let (m1, m2) = m;
        let mut est = MassEstimator::new(model.0 + model.1, model.1, G, 0.2, lag, delay);
        let mut v1 = Vector3::zeros();
        let whole = m1 + m2;
        let mut applied = Vector3::new(0.0, 0.0, whole * G);
        let mut history = vec![v1; delay + 1];
        for k in 0..4000 {
            let t = k as f64 * dt;
            // The reflector's acceleration relative to the point.
            let psi = Vector3::new(0.4 * (9.0 * t).sin(), -0.3 * (7.0 * t).cos(), 0.0);
            let push = Vector3::new(0.3 * (3.0 * t).sin(), 0.2 * (5.0 * t).cos(), 0.1);
            let cmd = push + Vector3::new(0.0, 0.0, whole * G) + psi * m2;
            let b = if lag > 0.0 {
                1.0 - (-dt / lag).exp()
            } else {
                1.0
            };
            applied += (cmd - applied) * b;
            // Newton: U f − m2 ψ = M (r̈1 + g ẑ).
            let a1 = (applied - psi * m2) / whole - Vector3::new(0.0, 0.0, G);
            v1 += a1 * dt;
            history.push(v1);
            let measured = history.remove(0);
            est.step(&measured, &Matrix3::identity(), &cmd, Some(&psi), true, dt);
        }
        (est.mass(), est.reflector_mass())
    }

    #[test]
    fn converges_from_a_tenth_and_from_twice_the_masses() {
        for model in [(0.05, 0.02), (1.0, 0.4)] {
            let (whole, reflector) = converge((0.5, 0.2), model, 0.0, 0);
            assert!((whole - 0.7).abs() < 2e-3, "from {model:?}: M = {whole}");
            assert!(
                (reflector - 0.2).abs() < 0.02,
                "from {model:?}: m2 = {reflector}"
            );
        }
    }

    #[test]
    fn the_lag_and_delay_models_keep_it_unbiased() {
        let (whole, reflector) = converge((0.5, 0.2), (0.2, 0.1), 0.005, 2);
        assert!((whole - 0.7).abs() < 5e-3, "M = {whole}");
        assert!((reflector - 0.2).abs() < 0.03, "m2 = {reflector}");
    }

    #[test]
    fn held_it_stays_and_it_stays_within_range() {
        let mut est = MassEstimator::new(0.7, 0.2, G, 0.2, 0.0, 0);
        let f = Vector3::new(0.0, 0.0, 100.0 * G);
        let z = Vector3::zeros();
        for _ in 0..1000 {
            est.step(&z, &Matrix3::identity(), &f, Some(&z), false, 1e-3);
        }
        assert_eq!((est.mass(), est.reflector_mass()), (0.7, 0.2));
        for _ in 0..5000 {
            est.step(&z, &Matrix3::identity(), &f, Some(&z), true, 1e-3);
        }
        assert_eq!(est.mass(), 7.0, "clamped at 10x the model");
        // Nothing told m2 apart: it stayed at the model's.
        assert!((est.reflector_mass() - 0.2).abs() < 1e-9);
    }
}
