//! The controller gains as one validated type: the gains object of `docs/api.md`.
//!
//! Validation here checks each field on its own (finite, signs, ranges);
//! [`crate::control::design::Design::new`] then checks the gains together: it solves
//! the LQR and refuses gains whose coupled closed loop is not stable.

use serde::{Deserialize, Serialize};

use super::ControllerKind;

/// Poles of the exact-linearization position loop, per axis (eq. 33-34, 39).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct PositionGains {
    /// The two closed-loop poles of each axis, real, < 0 (1/s).
    #[cfg_attr(feature = "openapi", schema(min_items = 2, max_items = 2))]
    pub poles: [f64; 2],
}

impl Default for PositionGains {
    fn default() -> Self {
        Self {
            poles: [-10.0, -10.0],
        }
    }
}

/// Which linear model the pendulum-damping LQR is solved on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DampingDesign {
    /// The free plant linearized at the hanging equilibrium (eq. 42-44), as
    /// the paper does. Fights a stiff position loop: the coupled check refuses
    /// such combinations.
    FreePlant,
    /// The plant with the position loop closed around it: the loop the
    /// damping really acts in.
    #[default]
    PositionLoop,
}

/// The pendulum damping of section 3.2-3.3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct DampingGains {
    /// Whether the damping acts at all.
    pub enabled: bool,
    /// Diagonal of the LQR state weight `Q`, order `[x y z θ φ ẋ ẏ ż θ̇ φ̇]`, ≥ 0.
    #[cfg_attr(feature = "openapi", schema(min_items = 10, max_items = 10))]
    pub q: [f64; 10],
    /// Weight of the reflector's deviation `[x + l θ, y + l φ, z]` in the LQR
    /// cost, added to `Q` as `Σ q_r,i c_iᵀ c_i` (off-diagonal terms between the
    /// connection point and the angles), ≥ 0. The reflector is a flat output of
    /// the pendulum, so weighting it lets the LQR be fast without the slow
    /// mode an angle-only weight leaves (the transmission zeros of θ).
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub q_reflector: [f64; 3],
    /// Diagonal of the LQR input weight, order `[Fx Fy Fz]`, > 0, on the
    /// acceleration `F/m` a force gives the whole endeffector (`m = m1 + m2`
    /// of the damping design's model):
    /// the matrix `R` of the design is `diag(r) / m²`, so one set of weights
    /// suits robots of any mass.
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub r: [f64; 3],
    /// Corner of the high-pass on the measured angles, Hz (> 0).
    pub highpass_hz: f64,
    /// Corner of the low-pass "integrator", Hz (≥ 0; 0 is a pure integrator).
    pub lowpass_hz: f64,
    /// The model the LQR is solved on.
    pub design: DampingDesign,
}

impl Default for DampingGains {
    fn default() -> Self {
        Self {
            enabled: true,
            q: [1.0, 1.0, 1.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0],
            q_reflector: [1e4, 1e4, 1e4],
            r: [0.049, 0.049, 0.049],
            highpass_hz: 0.05,
            lowpass_hz: 0.02,
            design: DampingDesign::PositionLoop,
        }
    }
}

/// Shortest time constant of the mass estimate, s: faster, it would follow
/// the winch friction and the sensor noise.
pub const MIN_MASS_ADAPTATION_S: f64 = 0.05;

/// All gains of the controller in use (`GET /api/gains`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Gains {
    /// The controller these gains drive.
    pub controller: ControllerKind,
    /// Position loop poles.
    pub position: PositionGains,
    /// Gain of the output-feedback integrator on the connection point error (1/s³).
    pub integral: f64,
    /// Pendulum damping.
    pub damping: DampingGains,
    /// `k_i,p`: integral gain of the geometric feed-forward on the reflector error (1/s).
    pub reflector_integral: f64,
    /// The integrators (`integral`, `reflector_integral`) run only while the
    /// reference is at rest and the reflector is within this distance of it
    /// (or has been at rest for a second), m.
    pub integral_band: f64,
    /// Geometric feed-forward with the rod tilted by the reference's
    /// acceleration (`false`: straight down, as the paper).
    pub feedforward_tilt: bool,
    /// Amplitude of a sinusoidal dither added to each cable force, as a
    /// multiple of the configured static winch friction (0: off; no friction
    /// configured: no dither). A dither above the static friction keeps stuck
    /// winches breaking away, so the small damping forces get through the
    /// stick-slip.
    pub dither: f64,
    /// Frequency of the dither, Hz (cables at 0°, 120°, 240° of phase).
    pub dither_hz: f64,
    /// The dither in phase on the three cables, each in proportion to the
    /// force it holds the weight with (the largest `dither` × the static
    /// friction): its net force on the connection point is vertical, the
    /// one direction the pendulum has no mode in, so it breaks the winches
    /// away without shaking the pendulum (`false`: the cables at 0°, 120°,
    /// 240°, a net force that turns in the horizontal). Where a cable's
    /// share would be below a third of the largest, the turning dither.
    pub dither_vertical: bool,
    /// Fraction (0 to 1) of the configured Coulomb winch friction the
    /// controller feeds forward on the planned cable speed.
    pub friction_compensation: f64,
    /// The flat law leads the drives' lag `τ` for a command held over the
    /// control period `h`: it commands `F + τ_h Ḟ` with
    /// `τ_h = h / (1 − e^(−h/τ)) ≈ τ + h/2` (the drive then reaches the
    /// planned force at the period's end) instead of `τ` (which leaves the
    /// force half a period late).
    pub lead_hold: bool,
    /// Time constant of the online estimate of the masses in `D(x)` (eq. 31)
    /// from Newton's law of the end effector, s (see [`crate::control::adaptation`]);
    /// 0 keeps the model's masses as configured. At least
    /// [`MIN_MASS_ADAPTATION_S`] where on.
    pub mass_adaptation_s: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            controller: ControllerKind::ElLqr,
            position: PositionGains::default(),
            integral: 50.0,
            damping: DampingGains::default(),
            reflector_integral: 2.0,
            integral_band: 5e-5,
            feedforward_tilt: true,
            dither: 10.0 / 3.0,
            dither_hz: 20.0,
            dither_vertical: false,
            friction_compensation: 0.0,
            lead_hold: false,
            mass_adaptation_s: 0.5,
        }
    }
}

/// Gains that cannot be used, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("gains field `{field}`: {message}")]
pub struct GainsError {
    /// The field as the JSON spells it (`position.poles[1]`, `damping.q[3]`, ...).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl GainsError {
    /// An error about `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

impl Gains {
    /// The default gains of a controller (the same for all of them; without
    /// damping, as in `el`, the horizontal reflector integrals are frozen, an
    /// integral through an undamped pendulum being unstable).
    pub fn default_for(controller: ControllerKind) -> Self {
        Self {
            controller,
            ..Self::default()
        }
    }

    /// Field-by-field checks; the coupled stability check is in
    /// [`crate::control::design::Design::new`].
    pub fn validate(&self) -> Result<(), GainsError> {
        for (i, p) in self.position.poles.iter().enumerate() {
            if !p.is_finite() || *p >= 0.0 {
                return Err(GainsError::new(
                    format!("position.poles[{i}]"),
                    format!("a pole must be finite with negative real part, got {p}"),
                ));
            }
        }
        let finite_nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(GainsError::new(
                    field,
                    format!("must be a finite number >= 0, got {v}"),
                ))
            }
        };
        finite_nonneg("integral", self.integral)?;
        finite_nonneg("reflector_integral", self.reflector_integral)?;
        finite_nonneg("friction_compensation", self.friction_compensation)?;
        finite_nonneg("dither", self.dither)?;
        if !(self.dither_hz.is_finite() && self.dither_hz > 0.0) {
            return Err(GainsError::new(
                "dither_hz",
                format!("must be a finite number > 0, got {}", self.dither_hz),
            ));
        }
        if !(self.integral_band.is_finite() && self.integral_band > 0.0) {
            return Err(GainsError::new(
                "integral_band",
                format!("must be a finite number > 0, got {}", self.integral_band),
            ));
        }
        finite_nonneg("mass_adaptation_s", self.mass_adaptation_s)?;
        if self.mass_adaptation_s > 0.0 && self.mass_adaptation_s < MIN_MASS_ADAPTATION_S {
            return Err(GainsError::new(
                "mass_adaptation_s",
                format!(
                    "must be 0 (off) or at least {MIN_MASS_ADAPTATION_S} s, got {}",
                    self.mass_adaptation_s
                ),
            ));
        }
        if self.friction_compensation > 1.0 {
            return Err(GainsError::new(
                "friction_compensation",
                format!("must be at most 1, got {}", self.friction_compensation),
            ));
        }
        let d = &self.damping;
        for (i, q) in d.q.iter().enumerate() {
            finite_nonneg(&format!("damping.q[{i}]"), *q)?;
        }
        for (i, q) in d.q_reflector.iter().enumerate() {
            finite_nonneg(&format!("damping.q_reflector[{i}]"), *q)?;
        }
        for (i, r) in d.r.iter().enumerate() {
            if !(r.is_finite() && *r > 0.0) {
                return Err(GainsError::new(
                    format!("damping.r[{i}]"),
                    format!("must be a finite number > 0, got {r}"),
                ));
            }
        }
        if !(d.highpass_hz.is_finite() && d.highpass_hz > 0.0) {
            return Err(GainsError::new(
                "damping.highpass_hz",
                format!("must be a finite number > 0, got {}", d.highpass_hz),
            ));
        }
        finite_nonneg("damping.lowpass_hz", d.lowpass_hz)?;
        // Routh-Hurwitz of one axis with the integrator: s³ + a1 s² + a0 s + k_I.
        let (a1, a0) = self.position_coefficients();
        if self.integral >= a1 * a0 {
            return Err(GainsError::new(
                "integral",
                format!(
                    "{} makes the position loop unstable: it must be below a1·a0 = {:.3} for poles {:?}",
                    self.integral,
                    a1 * a0,
                    self.position.poles
                ),
            ));
        }
        Ok(())
    }

    /// Coefficients `(a1, a0)` of `s² + a1 s + a0 = (s − p1)(s − p2)` (eq. 39).
    pub fn position_coefficients(&self) -> (f64, f64) {
        let [p1, p2] = self.position.poles;
        (-(p1 + p2), p1 * p2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_the_api_shape() {
        let g = Gains::default();
        g.validate().unwrap();
        let j = serde_json::to_value(&g).unwrap();
        for key in ["position", "integral", "damping", "reflector_integral"] {
            assert!(j.get(key).is_some(), "{key} missing in {j}");
        }
        assert_eq!(j["position"]["poles"].as_array().unwrap().len(), 2);
        assert_eq!(j["damping"]["q"].as_array().unwrap().len(), 10);
        assert_eq!(j["damping"]["r"].as_array().unwrap().len(), 3);
        assert_eq!(g.position_coefficients(), (20.0, 100.0));
    }

    #[test]
    fn every_controller_has_valid_defaults() {
        for c in ControllerKind::ALL {
            let g = Gains::default_for(c);
            assert_eq!(g.controller, c);
            g.validate().unwrap();
        }
    }

    /// One name per controller: serde, `FromStr` and `name` agree, and an
    /// unknown name is refused with the names there are.
    #[test]
    fn controller_names_round_trip_and_unknown_ones_are_refused() {
        for c in ControllerKind::ALL {
            assert_eq!(serde_json::to_value(c).unwrap(), c.name());
            assert_eq!(c.name().parse::<ControllerKind>(), Ok(c));
            assert_eq!(c.to_string(), c.name());
        }
        let e = "magic".parse::<ControllerKind>().unwrap_err().to_string();
        assert!(e.contains("\"magic\"") && e.contains("el_lqr_zvd"), "{e}");
        let e = serde_json::from_str::<Gains>(r#"{"controller": "magic"}"#).unwrap_err();
        assert!(e.to_string().contains("unknown variant `magic`"), "{e}");
    }

    #[test]
    fn each_bad_field_is_named() {
        type Mutation = Box<dyn Fn(&mut Gains)>;
        let cases: Vec<(Mutation, &str)> = vec![
            (Box::new(|g| g.position.poles[1] = 1.0), "position.poles[1]"),
            (
                Box::new(|g| g.position.poles[0] = f64::NAN),
                "position.poles[0]",
            ),
            (Box::new(|g| g.integral = -1.0), "integral"),
            (Box::new(|g| g.integral = 5000.0), "integral"),
            (Box::new(|g| g.damping.q[3] = -1.0), "damping.q[3]"),
            (Box::new(|g| g.damping.r[2] = 0.0), "damping.r[2]"),
            (
                Box::new(|g| g.damping.highpass_hz = 0.0),
                "damping.highpass_hz",
            ),
            (
                Box::new(|g| g.reflector_integral = f64::INFINITY),
                "reflector_integral",
            ),
            (
                Box::new(|g| g.friction_compensation = 2.0),
                "friction_compensation",
            ),
            (
                Box::new(|g| g.mass_adaptation_s = 0.01),
                "mass_adaptation_s",
            ),
            (
                Box::new(|g| g.mass_adaptation_s = f64::NAN),
                "mass_adaptation_s",
            ),
        ];
        for (mutate, field) in cases {
            let mut g = Gains::default();
            mutate(&mut g);
            assert_eq!(g.validate().unwrap_err().field, field);
        }
    }
}
