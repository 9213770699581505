//! Payloads of a pick-and-place cell: point masses that rest in the cell
//! until the reflector's gripper holds them (beyond the paper, whose
//! robustness tables vary `m2` from 0.1 to 1.9× by hand; here it changes at
//! a grip).
//!
//! [`PayloadSpec`] is the config's `[[payloads]]` entry. [`Layout`] is where
//! every payload of the cell is: resting at a position, or held. The
//! simulated robot owns the true layout ([`crate::sim::CableRobot`]); the
//! planner works on a projected one (where the payloads will be when a goal
//! runs). A held payload hangs at the reflector as a point mass: the
//! pendulum's `m2` grows by its mass (eq. 9-21 with `m2 + m_p`).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// How close the reflector must be to a resting payload to grip it, m
/// (the config's `grip_radius` when it gives none).
pub const DEFAULT_GRIP_RADIUS: f64 = 0.005;

/// Most payloads a cell may have.
pub const MAX_PAYLOADS: usize = 64;

/// One payload of the config (`[[payloads]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadSpec {
    /// Unique name.
    pub name: String,
    /// Mass, kg (> 0).
    pub mass: f64,
    /// Where the reflector grips it as it rests (world frame), m.
    pub position: [f64; 3],
}

/// The built-in cell: three payloads of 0.5, 1.0 and 2.0 × the reflector
/// mass `m2`, 0.35 m from the axis at 120° steps, at `z = 0.55` m (docs/experiments.md,
/// `pickplace`).
pub fn builtin_cell(m2: f64) -> Vec<PayloadSpec> {
    const R: f64 = 0.35;
    const Z: f64 = 0.55;
    [("a", 0.5, 0.0f64), ("b", 1.0, 120.0), ("c", 2.0, 240.0)]
        .into_iter()
        .map(|(name, k, deg)| {
            let (s, c) = deg.to_radians().sin_cos();
            PayloadSpec {
                name: name.to_string(),
                mass: k * m2,
                position: [R * c, R * s, Z],
            }
        })
        .collect()
}

/// What a gripper does at the end of a leg, once the reflector has settled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Action {
    /// Hold the payload resting within the grip radius.
    Grip,
    /// Set the held payload down where the reflector is.
    Release,
}

/// Why a grip or a release could not be done (the goal is aborted with
/// [`ActionError::reason`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ActionError {
    /// No payload rests within the grip radius.
    #[error("no payload rests within the grip radius")]
    NothingToGrip,
    /// The gripper already holds a payload.
    #[error("the gripper already holds a payload")]
    AlreadyHolding,
    /// The gripper holds nothing.
    #[error("the gripper holds nothing")]
    NothingHeld,
    /// The plant has no gripper (hardware without one).
    #[error("the plant has no gripper")]
    NoGripper,
    /// The plant reports holding a payload the cell does not have.
    #[error("the plant holds a payload the cell does not have")]
    UnknownPayload,
}

impl ActionError {
    /// The machine-readable reason of an aborted goal.
    pub fn reason(self) -> &'static str {
        match self {
            Self::NothingToGrip => "nothing_to_grip",
            Self::AlreadyHolding => "already_holding",
            Self::NothingHeld => "nothing_held",
            Self::NoGripper => "no_gripper",
            Self::UnknownPayload => "unknown_payload",
        }
    }
}

/// What a gripper did: a grip or a release done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gripped {
    /// The payload's index in the cell.
    pub payload: usize,
    /// The mass the reflector carries from now on, kg.
    pub carried_kg: f64,
    /// Where the payload is (the true reflector of a simulated plant; none
    /// on hardware, where the estimate is the best there is), m.
    pub position: Option<[f64; 3]>,
}

/// Where each payload of a cell is. Fixed size after [`Layout::new`]:
/// gripping and releasing do not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    masses: Vec<f64>,
    rest: Vec<Vector3<f64>>,
    held: Option<usize>,
}

impl Layout {
    /// Every payload of `specs` resting at its position, nothing held.
    pub fn new(specs: &[PayloadSpec]) -> Self {
        Self {
            masses: specs.iter().map(|p| p.mass).collect(),
            rest: specs.iter().map(|p| Vector3::from(p.position)).collect(),
            held: None,
        }
    }

    /// This layout with one more payload, of `kg` and held, at `at`: a
    /// mass hung at the reflector that is not one of the cell's (a
    /// preview's `mass`). Its index is this layout's [`Layout::len`].
    /// `AlreadyHolding` where a payload is held.
    pub fn carrying(&self, kg: f64, at: Vector3<f64>) -> Result<Self, ActionError> {
        if self.held.is_some() {
            return Err(ActionError::AlreadyHolding);
        }
        let mut l = self.clone();
        l.masses.push(kg);
        l.rest.push(at);
        l.held = Some(self.len());
        Ok(l)
    }

    /// Number of payloads.
    pub fn len(&self) -> usize {
        self.masses.len()
    }

    /// Whether the cell has no payloads.
    pub fn is_empty(&self) -> bool {
        self.masses.is_empty()
    }

    /// The held payload's index.
    pub fn held(&self) -> Option<usize> {
        self.held
    }

    /// Mass of payload `i`, kg.
    pub fn mass(&self, i: usize) -> f64 {
        self.masses[i]
    }

    /// The mass the reflector carries now, kg (0 with nothing held).
    pub fn carried_mass(&self) -> f64 {
        self.held.map_or(0.0, |i| self.masses[i])
    }

    /// Where payload `i` rests (for the held one: where it was picked up).
    pub fn rest(&self, i: usize) -> Vector3<f64> {
        self.rest[i]
    }

    /// The resting payload nearest to `at` within `radius`.
    pub fn within(&self, at: &Vector3<f64>, radius: f64) -> Option<usize> {
        (0..self.len())
            .filter(|&i| Some(i) != self.held)
            .map(|i| (i, (self.rest[i] - at).norm()))
            .filter(|&(_, d)| d <= radius)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// Grips payload `prefer` if it rests within `radius` of `at` (the one
    /// a goal was planned for: two payloads set down close together are
    /// told apart), else the one resting nearest within `radius`.
    pub fn grip(
        &mut self,
        at: &Vector3<f64>,
        radius: f64,
        prefer: Option<usize>,
    ) -> Result<usize, ActionError> {
        if self.held.is_some() {
            return Err(ActionError::AlreadyHolding);
        }
        let i = prefer
            .filter(|&i| i < self.len() && (self.rest[i] - at).norm() <= radius)
            .or_else(|| self.within(at, radius))
            .ok_or(ActionError::NothingToGrip)?;
        self.hold(i)
    }

    /// Payload `i` is held from now on, wherever it rests (a gripper that
    /// reported gripping it); returns `i`.
    pub fn hold(&mut self, i: usize) -> Result<usize, ActionError> {
        if self.held.is_some() {
            return Err(ActionError::AlreadyHolding);
        }
        if i >= self.len() {
            return Err(ActionError::UnknownPayload);
        }
        self.held = Some(i);
        Ok(i)
    }

    /// Sets the held payload down at `at`; returns its index.
    pub fn release(&mut self, at: &Vector3<f64>) -> Result<usize, ActionError> {
        let i = self.held.take().ok_or(ActionError::NothingHeld)?;
        self.rest[i] = *at;
        Ok(i)
    }

    /// The lightest and the heaviest payload, kg (0, 0 for an empty cell):
    /// the range a grip may carry where it is not known which payload it finds.
    pub fn mass_range(&self) -> (f64, f64) {
        let lo = self.masses.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.masses.iter().copied().fold(0.0, f64::max);
        if lo.is_finite() {
            (lo, hi)
        } else {
            (0.0, 0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_cell_is_three_payloads_at_120_degrees() {
        let c = builtin_cell(0.2);
        assert_eq!(c.len(), 3);
        assert_eq!(
            c.iter().map(|p| p.mass).collect::<Vec<_>>(),
            [0.1, 0.2, 0.4]
        );
        for p in &c {
            assert!((p.position[0].hypot(p.position[1]) - 0.35).abs() < 1e-12);
            assert_eq!(p.position[2], 0.55);
        }
        assert!((c[1].position[0] + 0.175).abs() < 1e-12);
        assert!((c[1].position[1] - 0.303_108_891).abs() < 1e-6);
        assert!((c[2].position[1] + 0.303_108_891).abs() < 1e-6);
    }

    #[test]
    fn grip_takes_the_nearest_resting_payload_and_release_sets_it_down() {
        let mut l = Layout::new(&builtin_cell(0.2));
        let at = Vector3::new(0.352, 0.0, 0.55);
        assert_eq!(
            l.grip(&Vector3::new(0.0, 0.0, 0.7), 0.005, None),
            Err(ActionError::NothingToGrip)
        );
        assert_eq!(l.grip(&at, 0.005, None), Ok(0));
        assert_eq!(l.carried_mass(), 0.1);
        assert_eq!(l.grip(&at, 0.005, None), Err(ActionError::AlreadyHolding));
        // The held one is not resting: nothing else is near.
        assert_eq!(l.within(&at, 0.005), None);
        let down = Vector3::new(-0.175, 0.3, 0.55);
        assert_eq!(l.release(&down), Ok(0));
        assert_eq!(l.rest(0), down);
        assert_eq!(l.release(&down), Err(ActionError::NothingHeld));
        assert_eq!(l.carried_mass(), 0.0);
        // Two in reach: the nearer one.
        assert_eq!(l.within(&Vector3::new(-0.175, 0.301, 0.55), 0.01), Some(0));
        assert_eq!(l.within(&Vector3::new(-0.175, 0.3025, 0.55), 0.01), Some(1));
        // The planned one wins where both are in reach.
        let mut m = l.clone();
        assert_eq!(
            m.grip(&Vector3::new(-0.175, 0.3025, 0.55), 0.01, Some(0)),
            Ok(0)
        );
        let mut m = l.clone();
        assert_eq!(
            m.grip(&Vector3::new(-0.175, 0.3025, 0.55), 0.01, Some(2)),
            Ok(1)
        );
        assert_eq!(l.mass_range(), (0.1, 0.4));
        // Held as reported, wherever it rests.
        let mut m = l.clone();
        assert_eq!(m.hold(9), Err(ActionError::UnknownPayload));
        assert_eq!(m.hold(2), Ok(2));
        assert_eq!(m.hold(1), Err(ActionError::AlreadyHolding));
        assert_eq!(Layout::new(&[]).mass_range(), (0.0, 0.0));
    }
}

/// A payload set down: where, against where it was to go, and how still
/// it hung (the experiments' and the API's `placements`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Placement {
    /// The payload.
    pub name: String,
    /// Where it was set down (the reflector at the release: the truth in
    /// an experiment, the estimate on a running cell), m.
    pub position: [f64; 3],
    /// The release leg's target (reflector), m.
    pub target: [f64; 3],
    /// `|position − target|`, m.
    pub error: f64,
    /// Pendulum swing `√(θ² + φ²)` when the gripper opened (as `position`:
    /// truth or estimate), rad.
    pub release_swing_rad: f64,
}

impl Placement {
    /// `name` set down at `position` for `target`, swinging
    /// `release_swing_rad`.
    pub fn new(name: String, position: [f64; 3], target: [f64; 3], release_swing_rad: f64) -> Self {
        let error = (Vector3::from(position) - Vector3::from(target)).norm();
        Self {
            name,
            position,
            target,
            error,
            release_swing_rad,
        }
    }
}
