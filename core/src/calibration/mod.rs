//! Calibration: the twin learns the cell it drives. Beyond the paper.
//!
//! A real cell never matches its drawing; every number the estimator and the
//! model-based controllers use (the pulleys `X_D,i`, the encoders' zeros,
//! the rod `l`, the masses) comes from the config. A calibration moves the
//! robot through well-spread rest poses ([`poses`]), waits at each until the
//! raw readings are still enough (the model being calibrated cannot be
//! trusted to say when the pendulum is at rest: [`still`]), averages them
//! with the pendulum's tilt taken out, excites the
//! pendulum and records its swing where `l` or the masses are asked for,
//! then fits the parameters by nonlinear least squares ([`fit`], [`swing`])
//! and says what the data cannot tell apart.
//!
//! | module | what |
//! | --- | --- |
//! | [`poses`] | the request checked, the poses planned inside the safe workspace, the excitation |
//! | [`still`] | one pose's raw readings: still, averaged |
//! | [`session`] | the procedure over a run of the stage engine, fed raw samples by its driver (the server's goals thread, or [`run`] in simulation) |
//! | [`fit`] | the statics: cables, trackers and cable forces at rest, fitted with Levenberg-Marquardt; conditioning, covariance, unidentifiable combinations |
//! | [`pivot`] | the rod: the reflector as a pendulum on the connection point's recorded path, no controller in the model |
//! | [`reaction`] | the masses: the cable forces against both bodies' accelerations during the swing (the pivot's reaction), no controller in the model |
//! | [`swing`] | the dynamics: the recorded swing matched by the closed loop simulated on candidate `l`, `m1`, `m2` (the mass split where the reaction is too small to see it) |
//! | [`run`] | a whole calibration on the simulated plant in simulated time |
//!
//! What the data can tell apart (see [`fit`]): per cable, its pulley (3)
//! and its encoder's zero (1) enter only its own equation, so poses must
//! spread in height or `p_iz` and `offset_i` blur; with `l` unknown the
//! statics see only `p_iz − l` (a rod longer by δ and every pulley higher
//! by δ fit the same), which the swing resolves; the forces at rest see
//! `m1 + m2`, the swing's momentum (the cable forces against the
//! reflector's and the connection point's accelerations) splits them.

pub mod fit;
pub mod online;
pub mod pivot;
pub mod poses;
pub mod reaction;
pub mod run;
pub mod session;
pub mod still;
pub mod swing;

use serde::{Deserialize, Serialize};

use crate::config::Config;

/// Poses a calibration may ask for.
pub const POSES_MIN: usize = 6;
/// Poses a calibration may ask for at most.
pub const POSES_MAX: usize = 100;
/// Default number of poses.
pub const POSES_DEFAULT: usize = 16;

/// A parameter group a calibration may identify (the API's `parameters`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Group {
    /// The three pulleys, 3 × 3 coordinates.
    Pulleys,
    /// The encoders' zeros, 3.
    CableOffsets,
    /// The rod's length.
    L,
    /// `m1` and `m2`.
    Masses,
}

impl Group {
    /// Every group, in the order of the parameter vector.
    pub const ALL: [Group; 4] = [Group::Pulleys, Group::CableOffsets, Group::L, Group::Masses];
}

/// Which parameters are identified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Groups {
    /// The pulleys.
    pub pulleys: bool,
    /// The encoders' zeros.
    pub cable_offsets: bool,
    /// The rod.
    pub l: bool,
    /// The masses.
    pub masses: bool,
}

impl Groups {
    /// All of them.
    pub const ALL: Self = Self {
        pulleys: true,
        cable_offsets: true,
        l: true,
        masses: true,
    };

    /// Of a list of groups.
    pub fn of(list: &[Group]) -> Self {
        let has = |g| list.contains(&g);
        Self {
            pulleys: has(Group::Pulleys),
            cable_offsets: has(Group::CableOffsets),
            l: has(Group::L),
            masses: has(Group::Masses),
        }
    }

    /// Of the API's and the command line's names (`pulleys`,
    /// `cable_offsets`, `l`, `masses`); an empty list or an unknown name is
    /// an error naming `parameters`.
    pub fn parse<S: AsRef<str>>(names: &[S]) -> Result<Self, CalibrationError> {
        const NAMES: &str = "pulleys, cable_offsets, l, masses";
        if names.is_empty() {
            return Err(CalibrationError::invalid(
                "parameters",
                format!("is empty: name at least one of {NAMES}"),
            ));
        }
        let mut list = Vec::with_capacity(names.len());
        for n in names {
            let g = match n.as_ref() {
                "pulleys" => Group::Pulleys,
                "cable_offsets" => Group::CableOffsets,
                "l" => Group::L,
                "masses" => Group::Masses,
                other => {
                    return Err(CalibrationError::invalid(
                        "parameters",
                        format!("unknown parameter {other:?}: one of {NAMES}"),
                    ))
                }
            };
            list.push(g);
        }
        Ok(Self::of(&list))
    }

    /// The names of the groups identified, in [`Group::ALL`]'s order.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        for (on, name) in [
            (self.pulleys, "pulleys"),
            (self.cable_offsets, "cable_offsets"),
            (self.l, "l"),
            (self.masses, "masses"),
        ] {
            if on {
                v.push(name);
            }
        }
        v
    }

    /// Whether the pendulum's swing is needed (the rod or the masses).
    pub fn dynamic(&self) -> bool {
        self.l || self.masses
    }

    /// Whether parameter `p` (index into [`Param::ALL`]) is identified.
    pub fn has(&self, p: Param) -> bool {
        match p {
            Param::Pulley(..) => self.pulleys,
            Param::Offset(_) => self.cable_offsets,
            Param::L => self.l,
            Param::M1 | Param::M2 => self.masses,
        }
    }
}

/// One scalar parameter of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// Pulley `i`, coordinate `k` (x, y, z).
    Pulley(usize, usize),
    /// Cable `i`'s encoder zero.
    Offset(usize),
    /// The rod.
    L,
    /// The connection point and platform.
    M1,
    /// The reflector.
    M2,
}

impl Param {
    /// All fifteen, in the order of the parameter vector.
    pub const ALL: [Param; 15] = [
        Param::Pulley(0, 0),
        Param::Pulley(0, 1),
        Param::Pulley(0, 2),
        Param::Pulley(1, 0),
        Param::Pulley(1, 1),
        Param::Pulley(1, 2),
        Param::Pulley(2, 0),
        Param::Pulley(2, 1),
        Param::Pulley(2, 2),
        Param::Offset(0),
        Param::Offset(1),
        Param::Offset(2),
        Param::L,
        Param::M1,
        Param::M2,
    ];

    /// The API's name: `pulleys[i][k]`, `cable_offsets[i]`, `l`, `m1`, `m2`.
    pub fn name(self) -> String {
        match self {
            Param::Pulley(i, k) => format!("pulleys[{i}][{k}]"),
            Param::Offset(i) => format!("cable_offsets[{i}]"),
            Param::L => "l".into(),
            Param::M1 => "m1".into(),
            Param::M2 => "m2".into(),
        }
    }

    /// Its value in `cfg`.
    pub fn get(self, cfg: &Config) -> f64 {
        match self {
            Param::Pulley(i, k) => cfg.pulleys[i][k],
            Param::Offset(i) => cfg.cable_offsets[i],
            Param::L => cfg.l,
            Param::M1 => cfg.m1,
            Param::M2 => cfg.m2,
        }
    }

    /// Sets it in `cfg`.
    pub fn set(self, cfg: &mut Config, v: f64) {
        match self {
            Param::Pulley(i, k) => cfg.pulleys[i][k] = v,
            Param::Offset(i) => cfg.cable_offsets[i] = v,
            Param::L => cfg.l = v,
            Param::M1 => cfg.m1 = v,
            Param::M2 => cfg.m2 = v,
        }
    }

    /// A typical size of an error of it, for scaling: 1 mm for lengths,
    /// 1 % of the model's value for masses.
    pub fn scale(self, cfg: &Config) -> f64 {
        match self {
            Param::M1 | Param::M2 => 0.01 * self.get(cfg),
            _ => 1e-3,
        }
    }
}

/// A box of reflector positions, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Region {
    /// The lower corner, m.
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub min: [f64; 3],
    /// The upper corner, m.
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub max: [f64; 3],
}

/// What a calibration is asked for (the API's body, checked).
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Rest poses, [`POSES_MIN`] to [`POSES_MAX`].
    pub poses: usize,
    /// What to identify.
    pub groups: Groups,
    /// Where the poses may lie; `None`: the safe part of the workspace.
    pub region: Option<Region>,
}

impl Default for Request {
    fn default() -> Self {
        Self {
            poses: POSES_DEFAULT,
            groups: Groups::ALL,
            region: None,
        }
    }
}

/// Why a calibration cannot be done, or was given up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A field of the request is wrong (422 naming it).
    #[error("`{field}`: {message}")]
    Invalid {
        /// The field: `poses`, `parameters`, `region`.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The measurements did not come as needed (a pose never still, a
    /// sensor missing throughout).
    #[error("{0}")]
    Measurement(String),
    /// The fit failed (did not converge, or nothing is identifiable).
    #[error("{0}")]
    Fit(String),
}

impl CalibrationError {
    fn invalid(field: &'static str, message: impl Into<String>) -> Self {
        Self::Invalid {
            field,
            message: message.into(),
        }
    }
}

/// One identified parameter of the result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ParameterResult {
    /// `pulleys[i][k]`, `cable_offsets[i]`, `l`, `m1`, `m2`.
    pub name: String,
    /// The model's value before.
    pub model: f64,
    /// The fitted value (the model's along what the poses cannot tell
    /// apart: [`CalibrationResult::unidentifiable`]).
    pub identified: f64,
    /// Its standard deviation from the fit's covariance.
    pub sigma: f64,
}

/// The RMS of the residuals of the rest poses (each reading against what
/// the parameters predict from the others), m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Residuals {
    /// Of the cable encoders.
    pub cables_m: f64,
    /// Of the laser trackers.
    pub trackers_m: f64,
}

/// What a calibration found (the API's `result`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CalibrationResult {
    /// Every parameter asked for.
    pub parameters: Vec<ParameterResult>,
    /// With the model's values.
    pub residual_rms_before: Residuals,
    /// With the identified ones.
    pub residual_rms_after: Residuals,
    /// Of the scaled parameter Jacobian (largest / smallest singular value
    /// of the directions it tells apart).
    pub condition_number: f64,
    /// Parameter combinations the data cannot tell apart, e.g. `l +
    /// pulleys[0][2] + ...`; they keep the model's values.
    pub unidentifiable: Vec<String>,
    /// How long the calibration ran, simulated (or plant) s.
    pub duration_s: f64,
    /// Where the reflector rested at each pose, m (the trackers'
    /// readings, averaged).
    pub poses_m: Vec<[f64; 3]>,
}

impl CalibrationResult {
    /// The model of `cfg` with the identified values. The simulated plant
    /// stays the cell it was: every value of `[plant]` is written out (the
    /// true pulleys, `l`, masses and zeros `cfg` simulated), so a model that
    /// moves does not move the simulated truth with it. On hardware the
    /// table is unused.
    pub fn applied_to(&self, cfg: &Config) -> Config {
        let truth = cfg.plant();
        let mut c = cfg.clone();
        c.plant = Some(crate::config::PlantTable {
            pulleys: Some(truth.pulleys),
            l: Some(truth.l),
            m1: Some(truth.m1),
            m2: Some(truth.m2),
            cable_offsets: Some(truth.cable_offsets),
        });
        for p in Param::ALL {
            if let Some(r) = self.parameters.iter().find(|r| r.name == p.name()) {
                p.set(&mut c, r.identified);
            }
        }
        c
    }
}

/// The tests' pulleys off their drawing: every coordinate of `drawn` 3 mm
/// off, the sign alternating.
#[cfg(test)]
pub(crate) fn pulleys_off(drawn: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut p = drawn;
    for (i, q) in p.iter_mut().enumerate() {
        for (k, c) in q.iter_mut().enumerate() {
            *c += if (i * 3 + k) % 2 == 0 { 3e-3 } else { -3e-3 };
        }
    }
    p
}

/// The tests' cell off its drawing: the robot of `base` with its plant's
/// pulleys off ([`pulleys_off`]), zeros, masses 15 % and the rod 1 % off,
/// `disturbance`, noise `seed` (shared by the pivot's and the reaction's
/// tests).
#[cfg(test)]
pub(crate) fn off_its_drawing(
    base: crate::config::Config,
    disturbance: crate::config::Disturbance,
    seed: u64,
) -> crate::config::Config {
    let p = pulleys_off(base.pulleys);
    crate::config::Config {
        disturbance,
        seed,
        plant: Some(crate::config::PlantTable {
            pulleys: Some(p),
            cable_offsets: Some([4e-3, -2e-3, 3e-3]),
            m1: Some(base.m1 / 1.15),
            m2: Some(base.m2 / 0.85),
            l: Some(base.l * 1.01),
        }),
        ..base
    }
}

/// The tests' calibration of `cfg` on its simulated plant (every
/// parameter, the default request): what it measured, and the statics
/// fitted with the rod held, the geometry the swings are fitted on
/// (shared by the pivot's and the reaction's tests).
#[cfg(test)]
pub(crate) fn measured_on_statics(
    cfg: &crate::config::Config,
) -> (session::Measured, fit::StaticFit) {
    let m = run::measure(cfg, &Request::default())
        .and_then(|s| s.measured())
        .unwrap();
    let statics = Groups {
        l: false,
        ..Groups::ALL
    };
    let first = fit::fit_statics(cfg, &m.readings, statics, None).unwrap();
    (m, first)
}

/// `plant`'s record as a loop reads it behind a link: in the loop's period
/// `j` the plant is `ahead(j)` periods on (it ran a period more now and
/// then, or the loop woke late and skipped periods), and in the loop's
/// periods with `lost(j)` no frame comes (the readings invalid, timed as
/// the plant timed them). Each sample is timed by the loop, its readings by
/// the plant.
#[cfg(test)]
pub(crate) fn through_a_link(
    plant: &[still::RawSample],
    ahead: impl Fn(usize) -> usize,
    lost: impl Fn(usize) -> bool,
    dt: f64,
) -> Vec<still::RawSample> {
    let t0 = plant[0].time;
    (0..)
        .map(|j: usize| (j, j + ahead(j)))
        .take_while(|(_, k)| *k < plant.len())
        .map(|(j, k)| {
            let mut s = still::RawSample {
                time: t0 + j as f64 * dt,
                ..plant[k]
            };
            if lost(j) {
                s.m.valid = crate::sensors::Validity::NONE;
            }
            s
        })
        .collect()
}

/// `plant`'s record as a loop reads it where the plant runs a period
/// ahead every `every` of the loop's ([`through_a_link`]: loop period `j`
/// reads the plant's `j + j / every`), and the same record with the
/// readings timed by the loop too (the pivot's and the reaction's tests).
#[cfg(test)]
pub(crate) fn read_through_a_link(
    plant: &[still::RawSample],
    every: usize,
    dt: f64,
) -> (Vec<still::RawSample>, Vec<still::RawSample>) {
    let linked = through_a_link(plant, |j| j / every, |_| false, dt);
    let by_loop = linked
        .iter()
        .map(|s| still::RawSample {
            readings_time: s.time,
            ..*s
        })
        .collect();
    (linked, by_loop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_names_are_read_and_a_wrong_list_names_the_field() {
        let g = Groups::parse(&["l", "pulleys"]).unwrap();
        assert_eq!(g.names(), vec!["pulleys", "l"]);
        assert!(g.dynamic() && !g.cable_offsets && !g.masses);
        assert_eq!(
            Groups::parse(&["pulleys", "cable_offsets", "l", "masses"]).unwrap(),
            Groups::ALL
        );
        for bad in [vec![], vec!["pulleys", "offsets"]] {
            match Groups::parse(&bad) {
                Err(CalibrationError::Invalid { field, message }) => {
                    assert_eq!(field, "parameters");
                    assert!(
                        bad.is_empty() || message.contains("\"offsets\""),
                        "{message}"
                    );
                }
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }
}
