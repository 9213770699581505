//! The controller's name: which control law runs. Plain data; what each
//! law needs of it (its position mass, its reference profile) is
//! implemented beside the laws, in [`crate::control`].

use serde::{Deserialize, Serialize};

/// Which control law runs: the one name of a controller, in the config
/// (`controller`), the gains (`controller`), the API and the CLI
/// (`--controller`), written as in [`ControllerKind::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "openapi", schema(rename_all = "snake_case"))]
pub enum ControllerKind {
    /// Exact linearization of the connection point alone, with the geometric
    /// feed-forward: the pendulum swings freely.
    El,
    /// The paper's full scheme: exact linearization plus LQR pendulum damping.
    #[default]
    ElLqr,
    /// `el_lqr` with its references shaped by a zero-vibration (ZV) shaper
    /// tuned to the least damped pendulum mode of the coupled loop.
    ElLqrZv,
    /// The same with a zero-vibration-derivative (ZVD) shaper.
    ElLqrZvd,
    /// The full pendulum model inverted through the reflector's flat output
    /// ([`crate::control::flat`]): moves and damps at once.
    Flat,
}

/// A controller name that is none of [`ControllerKind::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller {name:?}; one of {names}", name = .0, names = ControllerKind::ALL.map(ControllerKind::name).join(", "))]
pub struct UnknownController(pub String);

impl std::str::FromStr for ControllerKind {
    type Err = UnknownController;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| UnknownController(name.to_string()))
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl ControllerKind {
    /// Every controller, the paper's schemes first.
    pub const ALL: [ControllerKind; 5] = [
        Self::El,
        Self::ElLqr,
        Self::ElLqrZv,
        Self::ElLqrZvd,
        Self::Flat,
    ];

    /// The controller's name in configs, the API and the CLI.
    pub fn name(self) -> &'static str {
        match self {
            Self::El => "el",
            Self::ElLqr => "el_lqr",
            Self::ElLqrZv => "el_lqr_zv",
            Self::ElLqrZvd => "el_lqr_zvd",
            Self::Flat => "flat",
        }
    }
}
