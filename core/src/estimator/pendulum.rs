//! The pendulum's angles and rates from the two points (paper, section 3.3,
//! "Measuring angles").

use nalgebra::Vector3;

use super::EstimatorError;

/// Pendulum angles and rates (singularity-free form of the paper's eq. 11).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PendulumState {
    /// θ (rad), rotation about y.
    pub theta: f64,
    /// φ (rad), rotation about x.
    pub phi: f64,
    /// θ̇ (rad/s).
    pub theta_dot: f64,
    /// φ̇ (rad/s).
    pub phi_dot: f64,
}

/// The pendulum observer: angles and rates from the connection point `r1`,
/// the reflector `r2` and their velocities.
///
/// With `d = r2 - r1` and `e = d / |d|` (normalised, since under noise
/// `|d|` is not exactly `l`), eq. 11 reads `e = [sθ cφ, sφ, -cθ cφ]`, so
/// `φ = atan2(e_y, √(e_x² + e_z²))` (= asin e_y, better conditioned) and
/// `θ = atan2(e_x, -e_z)` (both by `atan2_near_axis`, its series near the
/// axis). The rates come from `ė = (I - e eᵀ) ḋ / |d|`:
/// `θ̇ = e_θ·ė / cos²φ`, `φ̇ = e_φ·ė` with `e_θ = ∂e/∂θ = [cθcφ, 0, sθcφ]`,
/// `e_φ = ∂e/∂φ = [-sθsφ, cφ, cθsφ]` (both ⊥ `e`, so the projection drops
/// out). Written without trigonometric functions:
/// `θ̇ = (e_x ḋ_z - e_z ḋ_x) / ((e_x² + e_z²) |d|)`,
/// `φ̇ = ((e_x² + e_z²) ḋ_y - e_y (e_x ḋ_x + e_z ḋ_z)) / (√(e_x² + e_z²) |d|)`.
///
/// The measured `|d|` is used in place of the nominal rod length `l`: it
/// is the exact derivative of the normalised direction, and it does not
/// carry a calibration error of `l` into the rates. Errors if `|d|` is
/// (nearly) zero or the rod points along ±y (cos φ = 0, θ undefined).
pub fn pendulum_state(
    r1: &Vector3<f64>,
    v1: &Vector3<f64>,
    r2: &Vector3<f64>,
    v2: &Vector3<f64>,
) -> Result<PendulumState, EstimatorError> {
    let d = r2 - r1;
    let n = d.norm();
    if n.is_nan() || n <= 1e-9 {
        return Err(EstimatorError::Degenerate(
            "reflector at the connection point",
        ));
    }
    let e = d * (1.0 / n);
    let c2 = e.x * e.x + e.z * e.z;
    if c2.is_nan() || c2 <= 1e-18 {
        return Err(EstimatorError::Degenerate("rod along ±y: theta undefined"));
    }
    let c = c2.sqrt();
    let dd = v2 - v1;
    Ok(PendulumState {
        theta: atan2_near_axis(e.x, -e.z),
        phi: atan2_near_axis(e.y, c),
        theta_dot: (e.x * dd.z - e.z * dd.x) / (c2 * n),
        phi_dot: (c2 * dd.y - e.y * (e.x * dd.x + e.z * dd.z)) / (c * n),
    })
}

/// Largest `|y / x|` for which [`atan2_near_axis`] sums its series.
pub const ATAN_SERIES_MAX: f64 = 0.1;

/// `atan2(y, x)`: for `x > 0` and `|t| = |y / x| ≤` [`ATAN_SERIES_MAX`]
/// (the pendulum within 0.1 rad of hanging straight, where it swings) the
/// series `atan t = t − t³/3 + t⁵/5 − …` to `t¹⁵` (the first term left
/// out, `t¹⁷/17`, is below 6e-19), within a few units of the last place
/// of `atan2`'s at a fifth of its cost; `atan2` itself elsewhere.
#[inline]
pub fn atan2_near_axis(y: f64, x: f64) -> f64 {
    if x > 0.0 {
        let t = y / x;
        if t.abs() <= ATAN_SERIES_MAX {
            let t2 = t * t;
            let mut s = -1.0 / 15.0;
            for c in [
                1.0 / 13.0,
                -1.0 / 11.0,
                1.0 / 9.0,
                -1.0 / 7.0,
                1.0 / 5.0,
                -1.0 / 3.0,
                1.0,
            ] {
                s = s * t2 + c;
            }
            return t * s;
        }
    }
    y.atan2(x)
}

/// The reflector's acceleration under the paper's pendulum model (two point
/// masses joined by a massless rod, eq. 8-11), given the connection point's
/// acceleration `a1`: the rod force acts along `e`, so across the rod only
/// gravity acts, and along it the rod constraint `d·d̈ + |ḋ|² = 0` holds:
/// `a2 = (I - e eᵀ)(-g ẑ) + e (e·a1 - |ḋ⊥|² / |d|)`.
pub fn pendulum_reflector_acceleration(
    r1: &Vector3<f64>,
    v1: &Vector3<f64>,
    r2: &Vector3<f64>,
    v2: &Vector3<f64>,
    a1: &Vector3<f64>,
    gravity: f64,
) -> Vector3<f64> {
    let d = r2 - r1;
    let n = d.norm();
    if n.is_nan() || n <= 1e-9 {
        return *a1;
    }
    let e = d * (1.0 / n);
    let dd = v2 - v1;
    let dd_perp = dd - e * e.dot(&dd);
    let g = Vector3::new(0.0, 0.0, -gravity);
    g - e * e.dot(&g) + e * (e.dot(a1) - dd_perp.norm_squared() / n)
}
