//! Sensor health: which readings of a period the estimate may rest on. An
//! innovation test refuses outliers (a grazing reflection, a stuck encoder
//! in motion), a latch refuses a reading that repeats itself while its
//! filter sees it move, and [`SensorHealth`] says what was used.

use super::RangeEkf;

/// A reading is refused as an outlier when its innovation `y` exceeds
/// both `√OUTLIER_NIS` standard deviations of its prediction
/// (`y² > OUTLIER_NIS · s`, χ² with one degree of freedom: 5σ, a chance of
/// 6·10⁻⁷ for a consistent filter) and [`OUTLIER_FLOOR_M`] (so a filter
/// tuned to ideal sensors does not refuse its model's own errors).
pub const OUTLIER_NIS: f64 = 25.0;

/// The smallest innovation refused as an outlier, m (see [`OUTLIER_NIS`]):
/// far above any sensor's noise and a period's prediction error, far below
/// the millimetres of a grazing reflection or a stuck encoder in motion.
pub const OUTLIER_FLOOR_M: f64 = 1e-3;

/// What the estimator made of one sensor's reading this period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SensorState {
    /// Used.
    Ok,
    /// A laser tracker without its beam (no reading).
    NoBeam,
    /// An encoder reading that did not arrive.
    Missing,
    /// Refused as an outlier (innovation test; a stuck encoder in motion).
    Rejected,
    /// A tracker whose beam is back, its path length being re-referenced
    /// before it is used again (interferometers only).
    Rejoining,
}

/// Which sensors the estimate of a period rests on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SensorHealth {
    /// The four laser trackers.
    pub trackers: [SensorState; 4],
    /// The three winch encoders.
    pub encoders: [SensorState; 3],
    /// The estimate runs on fewer sensors than the full set. With fewer
    /// than three trackers the reflector comes from the pendulum model,
    /// held on the rod's sphere about the connection point.
    pub degraded: bool,
}

impl SensorHealth {
    /// Every sensor used.
    pub const ALL_OK: Self = Self {
        trackers: [SensorState::Ok; 4],
        encoders: [SensorState::Ok; 3],
        degraded: false,
    };
}

/// A reading that has not changed by a single bit for at least this many
/// periods, while its filter expects it to have moved by more than
/// [`STUCK_MOTION_M`] meanwhile, is refused as stuck (and stays refused
/// until it changes): noisy sensors in motion never repeat themselves.
pub const STUCK_PERIODS: u32 = 3;

/// How far (m) a repeating reading's range must have moved by its filter's
/// rate over the repeats to count as stuck: 2 µm, more than an encoder's
/// count, so a quantized encoder that legitimately repeats while it creeps
/// is not refused, yet a cable creeping at 1 mm/s (a move across its
/// pulley's direction) is caught within three periods. A reading at rest
/// (the `ideal` profile's exact repeats) never counts.
pub const STUCK_MOTION_M: f64 = 2e-6;

/// Latches `stuck[j]` for a reading that has repeated itself for
/// [`STUCK_PERIODS`] or more while the filter (its prediction for this
/// period) sees its range move by more than [`STUCK_MOTION_M`] over the
/// repeats; releases it once the reading changes.
pub fn stuck<const N: usize>(f: &RangeEkf<N>, repeats: &[u32; N], dt: f64, stuck: &mut [bool; N]) {
    for j in 0..N {
        if repeats[j] == 0 {
            stuck[j] = false;
        } else if repeats[j] >= STUCK_PERIODS {
            let d = f.position() - f.anchors()[j];
            let rate = d.dot(&f.velocity()) / d.norm();
            stuck[j] |= rate.abs() * f64::from(repeats[j]) * dt > STUCK_MOTION_M;
        }
    }
}

/// Which of a filter's `N` readings to use: those that are there and pass
/// the innovation test ([`OUTLIER_NIS`], [`OUTLIER_FLOOR_M`]), each one's
/// state for [`SensorHealth`]. When every reading there fails it (three or
/// more), the prediction, not the sensors, has gone astray (after a long
/// outage): all of them are used.
pub fn screen<const N: usize>(
    f: &RangeEkf<N>,
    ranges: &[f64; N],
    valid: [bool; N],
    stuck: &[bool; N],
    absent: SensorState,
) -> ([SensorState; N], [bool; N]) {
    screen_along(f, &f.lines().len, ranges, valid, stuck, absent)
}

/// [`screen`] with the filter's predicted ranges `predicted` given
/// ([`RangeEkf::lines`]).
pub(super) fn screen_along<const N: usize>(
    f: &RangeEkf<N>,
    predicted: &[f64; N],
    ranges: &[f64; N],
    valid: [bool; N],
    stuck: &[bool; N],
    absent: SensorState,
) -> ([SensorState; N], [bool; N]) {
    let mut state = [SensorState::Ok; N];
    let mut used = valid;
    // The floor first: within it (every period of a sound sensor) the
    // innovation's χ² need not be formed.
    let outlier = |j: usize| {
        let y = ranges[j] - predicted[j];
        y.abs() > OUTLIER_FLOOR_M && f.row_nis(j, ranges[j]) > OUTLIER_NIS
    };
    for j in 0..N {
        if !valid[j] {
            state[j] = absent;
        } else if stuck[j] || outlier(j) {
            state[j] = SensorState::Rejected;
            used[j] = false;
        }
    }
    let there = valid.iter().filter(|&&v| v).count();
    if there >= 3 && !used.iter().any(|&u| u) {
        for (s, v) in state.iter_mut().zip(valid) {
            if v {
                *s = SensorState::Ok;
            }
        }
        return (state, valid);
    }
    (state, used)
}
