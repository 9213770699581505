//! Whether a config's robot can do what the config asks of it: hold the
//! reflector at its start and at each payload's resting place carrying it,
//! within the cable-force limits and the trackers' view, as the planner
//! checks a goal's target. The fields themselves are checked in
//! [`crate::config`] ([`Config::check_fields`]); these checks need the
//! geometry and the planner's force check, so they live here, above both.

use nalgebra::Vector3;

use crate::config::{Config, ConfigError, ValidConfig};
use crate::payload::MAX_PAYLOADS;

impl Config {
    /// Reads a TOML document; absent fields take their defaults. The result
    /// is validated ([`Config::validate`]).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg = Config::parse_toml(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// This config as a [`ValidConfig`], once [`Config::validate`] passes.
    pub fn validated(self) -> Result<ValidConfig, ConfigError> {
        self.validate()?;
        Ok(ValidConfig::vouched(self))
    }

    /// Checks that the robot is physically possible: every field
    /// ([`Config::check_fields`]), the start pose (clear of the pulleys,
    /// held with forces inside the limits), the payloads and a `[plant]`
    /// table's robot alike. The error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_fields()?;
        let p = self.pulley_vectors();
        // The start pose: the whole robot at rest there needs cable forces
        // inside the limits, and the reflector must hang clear of the pulleys.
        let geo = self.geometry();
        let start = self.start_connection_point();
        if let Some(top) = p.iter().map(|q| q.z).reduce(f64::min) {
            if start.z >= top {
                return Err(ConfigError::invalid(
                    "start",
                    format!(
                        "connection point z = {} is not below the lowest pulley (z = {top})",
                        start.z
                    ),
                ));
            }
        }
        geo.feasible_forces(
            &start,
            self.total_mass(),
            self.g,
            &Vector3::zeros(),
            self.force_min,
            self.force_max,
        )
        .map_err(|e| {
            ConfigError::invalid(
                "start",
                format!("outside the wrench-feasible workspace: {e}"),
            )
        })?;
        self.validate_payloads()?;
        self.validate_plant()
    }

    /// The `[plant]` table: the plant it makes must itself be a valid
    /// robot (the error names `plant.<field>`).
    fn validate_plant(&self) -> Result<(), ConfigError> {
        if self.plant.is_none() {
            return Ok(());
        }
        self.plant().validate().map_err(|e| match e {
            ConfigError::Invalid { field, message } => {
                let ours = ["pulleys", "l", "m1", "m2", "cable_offsets"]
                    .iter()
                    .any(|f| field == *f || field.starts_with(&format!("{f}[")));
                if ours {
                    ConfigError::invalid(&format!("plant.{field}"), message)
                } else {
                    ConfigError::invalid(
                        &field,
                        format!("with the [plant] table's values: {message}"),
                    )
                }
            }
            other => other,
        })
    }

    /// The cell: a grip radius in (0, 0.1] m; at most [`MAX_PAYLOADS`]
    /// payloads with unique names, positive masses, and resting places the
    /// robot can reach carrying them (cable forces and trackers, as the
    /// planner checks a goal's target). The built-in cell is checked alike,
    /// and named as such.
    fn validate_payloads(&self) -> Result<(), ConfigError> {
        let r = self.grip_radius;
        if !(r.is_finite() && r > 0.0 && r <= 0.1) {
            return Err(ConfigError::invalid(
                "grip_radius",
                format!("must be in (0, 0.1] m, got {r}"),
            ));
        }
        if self.payloads.len() > MAX_PAYLOADS {
            return Err(ConfigError::invalid(
                "payloads",
                format!(
                    "at most {MAX_PAYLOADS} payloads, got {}",
                    self.payloads.len()
                ),
            ));
        }
        let builtin = self.payloads.is_empty();
        let cell = self.effective_payloads();
        let field = |i: usize, what: &str| {
            if builtin {
                format!(
                    "payloads (the built-in cell's `{}`: give [[payloads]] for this robot).{what}",
                    cell[i].name
                )
            } else {
                format!("payloads[{i}].{what}")
            }
        };
        for (i, p) in cell.iter().enumerate() {
            if p.name.trim().is_empty() || p.name.len() > 64 {
                return Err(ConfigError::invalid(
                    &field(i, "name"),
                    "must be 1 to 64 characters, not blank",
                ));
            }
            if let Some(j) = cell[..i].iter().position(|q| q.name == p.name) {
                return Err(ConfigError::invalid(
                    &field(i, "name"),
                    format!("{:?} is also the name of payloads[{j}]", p.name),
                ));
            }
            if !(p.mass.is_finite() && p.mass > 0.0) {
                return Err(ConfigError::invalid(
                    &field(i, "mass"),
                    format!("must be a positive finite number, got {}", p.mass),
                ));
            }
            if p.position.iter().any(|c| !c.is_finite()) {
                return Err(ConfigError::invalid(
                    &field(i, "position"),
                    format!("non-finite coordinate in {:?}", p.position),
                ));
            }
            let check = super::planner::SampleCheck::carrying(self, p.mass, p.mass);
            check
                .check(&crate::trajectory::RefSample::rest(Vector3::from(
                    p.position,
                )))
                .map_err(|e| {
                    ConfigError::invalid(
                        &field(i, "position"),
                        format!(
                            "the robot cannot hold the reflector there carrying {} kg: {e}",
                            p.mass
                        ),
                    )
                })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::closed_loop::{ClosedLoop, LoopError};
    use crate::config::Config;

    /// A simulated plant is built only from a validated config: an
    /// impossible one is refused, naming the field, by `validated` and by
    /// the closed loop that would have built its plant.
    #[test]
    fn only_a_valid_config_builds_a_simulated_plant() {
        let bad = Config {
            l: -0.3,
            ..Config::default()
        };
        assert_eq!(bad.clone().validated().unwrap_err().field(), Some("l"));
        match ClosedLoop::new(&bad) {
            Err(LoopError::Config(e)) => assert_eq!(e.field(), Some("l")),
            Err(e) => panic!("another refusal: {e}"),
            Ok(_) => panic!("an impossible robot was simulated"),
        }
        let good = Config::default().validated().unwrap();
        assert_eq!(*good, Config::default());
        assert_eq!(good.into_inner(), Config::default());
    }

    #[test]
    fn a_start_the_cables_cannot_hold_is_refused_by_validate_not_by_the_field_check() {
        let c = Config {
            start: [0.0, 0.0, 1.99],
            ..Config::default()
        };
        c.check_fields().unwrap();
        let e = c.validate().unwrap_err();
        assert_eq!(e.field(), Some("start"), "{e}");
    }
}
