//! The winch drives between the commanded cable forces and the cable tensions
//! that act on the connection point: a first-order force lag and stick-slip
//! friction on the cable (`docs/experiments.md`, profiles `sensors` and `realistic`).
//!
//! # Friction model
//!
//! An elasto-plastic (pre-sliding) model in the family of Dupont et al.'s,
//! chosen over LuGre because LuGre's bristle equation is stiff at sliding
//! speeds (rate constant σ0 |v| / F_c ≈ 10⁵ s⁻¹ here) and would need steps
//! of microseconds, while this one is resolved by the plant's 1 kHz RK4:
//!
//! * **stuck**: the drum holds. A change of cable length `δ` since it stuck
//!   deflects the drum's pre-sliding spring, `ż = ℓ̇`, and the friction force
//!   is `F_f = σ0 z + σ1 ℓ̇ + σ_v ℓ̇`. The connection point is held to within
//!   `F_s / σ0` (about 0.2 µm on the built-in robot) until the spring force
//!   `|σ0 z|` exceeds the static friction `F_s`: then the winch breaks away;
//! * **sliding** in direction `s = ±1` (+1: cable paying out):
//!   `F_f = s F_c + σ_v ℓ̇`; since `F_c < F_s` the force drops at breakaway,
//!   which is what makes stick-slip. When `ℓ̇` reverses or stops, the winch
//!   sticks again with `σ0 z = s F_c`, so the force is continuous.
//!
//! The friction resists the drum's motion, so it adds to the tension when the
//! cable pays out and subtracts when it reels in: tension `T = F_m + F_f`,
//! where `F_m` is the motor's force after the lag. Modes switch at the end of
//! each integration step (a hybrid automaton with events on the step grid),
//! which keeps the run deterministic.

use nalgebra::Vector3;

use crate::config::Friction;

/// Whether a winch is held by static friction or sliding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WinchMode {
    /// Held by static friction.
    Stuck,
    /// Sliding: `+1` paying out, `-1` reeling in.
    Sliding(i8),
}

/// Friction parameters resolved for one integration step size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionParams {
    /// Static (breakaway) force `F_s`, N.
    pub f_static: f64,
    /// Coulomb force `F_c`, N.
    pub f_coulomb: f64,
    /// Viscous coefficient `σ_v`, N·s/m.
    pub viscous: f64,
    /// Pre-sliding stiffness `σ0`, N/m.
    pub stiffness: f64,
    /// Pre-sliding damping `σ1`, N·s/m.
    pub damping: f64,
}

impl FrictionParams {
    /// Resolves the configured friction for a plant step `h` and the smallest
    /// mass the spring acts on, `m1`. A zero configured stiffness picks
    /// `σ0 = m1 (0.5 / h)²`: the stuck-winch mode then has `ω h = 0.5` per
    /// cable (≤ 0.87 for all three together), inside RK4's stability region with
    /// margin. `σ1` damps that mode at ζ = 0.5.
    pub fn resolve(f: &Friction, h: f64, m1: f64) -> Self {
        let stiffness = if f.stiffness_n_per_m > 0.0 {
            f.stiffness_n_per_m
        } else {
            m1 * (0.5 / h).powi(2)
        };
        Self {
            f_static: f.static_n,
            f_coulomb: f.coulomb_n,
            viscous: f.viscous_ns_per_m,
            stiffness,
            damping: 2.0 * 0.5 * (stiffness * m1).sqrt(),
        }
    }

    /// Whether any friction acts.
    pub fn is_active(&self) -> bool {
        self.f_static > 0.0 || self.viscous > 0.0
    }
}

/// The friction of the three winches in the modes they are in:
/// `F_f,i = σ_i z_i + d_i ℓ̇_i + b_i` and `ż_i = k_i ℓ̇_i` (stuck:
/// `σ0`, `σ1 + σ_v`, 0 and 1; sliding in direction `s`: 0, `σ_v`, `s F_c`
/// and 0; no friction: all 0), [`Winches::friction_law`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrictionLaw {
    /// `σ_i`, N/m.
    pub stiffness: [f64; 3],
    /// `d_i`, N·s/m.
    pub damping: [f64; 3],
    /// `b_i`, N.
    pub bias: [f64; 3],
    /// `k_i`: 1 while the drum holds (the spring follows the cable), else 0.
    pub follow: [f64; 3],
}

impl FrictionLaw {
    /// The friction forces for the deflections `z` and cable speeds
    /// `ldot`, and `ż`.
    #[inline]
    pub fn at(&self, z: &[f64; 3], ldot: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
        let f = std::array::from_fn(|i| {
            self.stiffness[i] * z[i] + self.damping[i] * ldot[i] + self.bias[i]
        });
        let zdot = std::array::from_fn(|i| self.follow[i] * ldot[i]);
        (f, zdot)
    }
}

/// The three winches: force lag and friction. Inputs: commanded forces and
/// cable speeds; state: motor forces, pre-sliding deflections, modes; output:
/// cable tensions.
#[derive(Debug, Clone, PartialEq)]
pub struct Winches {
    /// Friction parameters.
    pub friction: FrictionParams,
    /// Force lag time constant, s (0: none).
    pub lag: f64,
    /// Motor forces after the lag, N.
    pub motor: Vector3<f64>,
    /// Commanded forces (held over the control period), N.
    pub command: Vector3<f64>,
    /// Pre-sliding deflections `z`, m.
    pub deflection: Vector3<f64>,
    /// Mode of each winch.
    pub modes: [WinchMode; 3],
}

impl Winches {
    /// Winches at rest holding `forces`.
    pub fn new(friction: FrictionParams, lag: f64, forces: Vector3<f64>) -> Self {
        Self {
            friction,
            lag,
            motor: forces,
            command: forces,
            deflection: Vector3::zeros(),
            modes: [WinchMode::Stuck; 3],
        }
    }

    /// The lag's decay `e^(−τ/T)` over `τ` seconds, `None` without a lag (the
    /// motor follows the command at once). A step takes the few it needs
    /// once ([`crate::sim::CableRobot::step`]: the RK4 nodes' three) instead
    /// of an exponential at each stage.
    #[inline]
    pub fn lag_decay(&self, tau: f64) -> Option<f64> {
        if self.lag <= 0.0 {
            None
        } else {
            Some((-tau / self.lag).exp())
        }
    }

    /// Motor forces `τ` seconds into a step that started with `self.motor`,
    /// `decay` being [`Winches::lag_decay`] of `τ`: the exact solution of
    /// the first-order lag under a held command.
    #[inline]
    pub fn motor_after(&self, decay: Option<f64>) -> Vector3<f64> {
        match decay {
            None => self.command,
            Some(k) => self.command + (self.motor - self.command) * k,
        }
    }

    /// Friction force of each cable for the pre-sliding deflection `z` and
    /// cable speeds `ldot` (positive: paying out), and `ż`.
    #[inline]
    pub fn friction(&self, z: &Vector3<f64>, ldot: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let p = &self.friction;
        let mut f = Vector3::zeros();
        let mut zdot = Vector3::zeros();
        if !p.is_active() {
            return (f, zdot);
        }
        for i in 0..3 {
            match self.modes[i] {
                WinchMode::Stuck => {
                    f[i] = p.stiffness * z[i] + (p.damping + p.viscous) * ldot[i];
                    zdot[i] = ldot[i];
                }
                WinchMode::Sliding(s) => {
                    f[i] = f64::from(s) * p.f_coulomb + p.viscous * ldot[i];
                }
            }
        }
        (f, zdot)
    }

    /// The friction of each winch over a step, whose modes hold until its
    /// end ([`Winches::end_step`]): [`Winches::friction`] as the linear
    /// law [`FrictionLaw`], made once a step instead of matching the three
    /// modes at each RK4 stage; the same forces to the bit.
    #[inline]
    pub fn friction_law(&self) -> FrictionLaw {
        let p = &self.friction;
        let mut law = FrictionLaw::default();
        if !p.is_active() {
            return law;
        }
        for i in 0..3 {
            match self.modes[i] {
                WinchMode::Stuck => {
                    law.stiffness[i] = p.stiffness;
                    law.damping[i] = p.damping + p.viscous;
                    law.follow[i] = 1.0;
                }
                WinchMode::Sliding(s) => {
                    law.damping[i] = p.viscous;
                    law.bias[i] = f64::from(s) * p.f_coulomb;
                }
            }
        }
        law
    }

    /// Ends an integration step: advances the lag exactly by the step's
    /// `decay` ([`Winches::lag_decay`] of its length), takes the new
    /// deflections and switches modes on the cable speeds at the step's end.
    pub fn end_step(&mut self, decay: Option<f64>, z: Vector3<f64>, ldot: &Vector3<f64>) {
        self.motor = self.motor_after(decay);
        self.deflection = z;
        let p = self.friction;
        if !p.is_active() {
            return;
        }
        for i in 0..3 {
            match self.modes[i] {
                WinchMode::Stuck => {
                    if (p.stiffness * z[i]).abs() > p.f_static {
                        let s: i8 = if z[i] > 0.0 { 1 } else { -1 };
                        self.modes[i] = WinchMode::Sliding(s);
                        self.deflection[i] = f64::from(s) * p.f_coulomb / p.stiffness;
                    }
                }
                WinchMode::Sliding(s) => {
                    if ldot[i] * f64::from(s) <= 0.0 {
                        self.modes[i] = WinchMode::Stuck;
                        self.deflection[i] = f64::from(s) * p.f_coulomb / p.stiffness;
                    }
                }
            }
        }
    }

    /// How many winches are stuck.
    pub fn stuck_count(&self) -> usize {
        self.modes
            .iter()
            .filter(|m| **m == WinchMode::Stuck)
            .count()
    }
}
