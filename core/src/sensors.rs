//! Sensor models: what the real robot reports each control period.
//!
//! Two kinds of sensor feed the estimators ([`crate::estimator`]), as in the
//! paper's section 3.3 ("Measuring angles"):
//!
//! - the winch encoders give the three cable lengths `|X_D,i - r1|` from the
//!   calibrated detachment points (pulleys) `X_D,i` to the connection point
//!   `r1`;
//! - four laser trackers at known positions `t_j` each give the beam path
//!   length to the reflector centre, modelled as the distance `|r2 - t_j|`.
//!
//! [`SensorModel::measure`] adds independent zero-mean Gaussian noise of the
//! configured σ to each reading (the `sensors` disturbance profile of
//! docs/experiments.md: σ = 10 µm per cable, σ = 5 µm per tracker; σ = 0 gives the
//! `ideal` profile). The noise comes from a ChaCha8 generator seeded by the
//! caller, so one seed gives the same sequence bit for bit on every machine.
//! Seven standard normal numbers are drawn per call whatever the σ's are, so
//! the stream does not shift when a σ is set to zero.
//!
//! The measurement delay of one control period is not modelled here: the
//! simulation harness holds the previous measurement back.
//!
//! Inputs: true positions `r1`, `r2`. State: the RNG. Output: [`Measurement`].

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The built-in laser tracker positions (m): (±1.5, ±1.5, 0.0), docs/experiments.md.
pub const DEFAULT_TRACKERS: [[f64; 3]; 4] = [
    [1.5, 1.5, 0.0],
    [-1.5, 1.5, 0.0],
    [-1.5, -1.5, 0.0],
    [1.5, -1.5, 0.0],
];

/// [`DEFAULT_TRACKERS`] as vectors.
pub fn default_trackers() -> [Vector3<f64>; 4] {
    DEFAULT_TRACKERS.map(Vector3::from)
}

/// One control period's readings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Measurement {
    /// Cable lengths `|X_D,i - r1|` (m) from the winch encoders, cable `i`
    /// in the order of the pulleys.
    pub cable_lengths: Vector3<f64>,
    /// Beam path lengths `|r2 - t_j|` (m) of the four laser trackers, in the
    /// order of the tracker positions.
    pub tracker_paths: [f64; 4],
    /// Which readings are there this period (a tracker without its beam, an
    /// encoder that did not answer); the others' values mean nothing.
    #[serde(default)]
    pub valid: Validity,
}

/// Which readings of a [`Measurement`] are there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Validity {
    /// Per winch encoder.
    pub cables: [bool; 3],
    /// Per laser tracker (false: no beam).
    pub trackers: [bool; 4],
}

impl Validity {
    /// Every reading there.
    pub const ALL: Self = Self {
        cables: [true; 3],
        trackers: [true; 4],
    };

    /// No reading (a sensor frame lost on the link).
    pub const NONE: Self = Self {
        cables: [false; 3],
        trackers: [false; 4],
    };

    /// Every reading is there.
    pub fn all(&self) -> bool {
        *self == Self::ALL
    }
}

impl Default for Validity {
    fn default() -> Self {
        Self::ALL
    }
}

impl Measurement {
    /// True when every reading that is there is a finite number (no NaN, no
    /// infinity). The estimators refuse a measurement for which this is false.
    pub fn is_finite(&self) -> bool {
        let v = self.valid;
        self.cable_lengths
            .iter()
            .zip(v.cables)
            .all(|(x, ok)| !ok || x.is_finite())
            && self
                .tracker_paths
                .iter()
                .zip(v.trackers)
                .all(|(x, ok)| !ok || x.is_finite())
    }
}

/// Why a sensor model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// A noise σ is negative or not finite.
    #[error("noise sigma of the {which} must be finite and >= 0, got {value}")]
    InvalidNoise {
        /// `"cable encoders"` or `"laser trackers"`.
        which: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A pulley or tracker position is not finite.
    #[error("{which} position {index} is not finite: {value:?}")]
    NonFinitePosition {
        /// `"pulley"` or `"tracker"`.
        which: &'static str,
        /// Index (0-based) of the offending position.
        index: usize,
        /// The rejected position.
        value: [f64; 3],
    },
}

/// Noisy cable-length and laser-tracker readings from true positions.
///
/// Inputs: `r1`, `r2` each call. Parameters: pulleys, tracker positions, σ's.
/// State: the seeded RNG. Output: [`Measurement`].
#[derive(Debug, Clone)]
pub struct SensorModel {
    pulleys: [Vector3<f64>; 3],
    trackers: [Vector3<f64>; 4],
    sigma_cable: f64,
    sigma_tracker: f64,
    /// Added to each cable's reading: the encoders' zero error, m.
    cable_offsets: [f64; 3],
    rng: ChaCha8Rng,
}

impl SensorModel {
    /// Builds a sensor model. `sigma_cable`, `sigma_tracker`: standard
    /// deviation (m) of the additive Gaussian noise of each reading; 0 gives
    /// exact readings. `seed` seeds the noise generator.
    pub fn new(
        pulleys: [Vector3<f64>; 3],
        trackers: [Vector3<f64>; 4],
        sigma_cable: f64,
        sigma_tracker: f64,
        seed: u64,
    ) -> Result<Self, SensorError> {
        for (which, value) in [
            ("cable encoders", sigma_cable),
            ("laser trackers", sigma_tracker),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(SensorError::InvalidNoise { which, value });
            }
        }
        let check = |which: &'static str, ps: &[Vector3<f64>]| {
            ps.iter()
                .enumerate()
                .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
                .map_or(Ok(()), |(index, p)| {
                    Err(SensorError::NonFinitePosition {
                        which,
                        index,
                        value: [p.x, p.y, p.z],
                    })
                })
        };
        check("pulley", &pulleys)?;
        check("tracker", &trackers)?;
        Ok(Self {
            pulleys,
            trackers,
            sigma_cable,
            sigma_tracker,
            cable_offsets: [0.0; 3],
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The same sensors with encoders that count from a zero off by
    /// `offsets` (m, added to each cable's reading, as a real encoder's
    /// unknown zero: `length_i = |X_D,i − r1| + offset_i`).
    pub fn with_cable_offsets(mut self, offsets: [f64; 3]) -> Self {
        self.cable_offsets = offsets;
        self
    }

    /// The encoders now count from `pulleys` with zeros off by `offsets`
    /// (the plant's drift: a pulley's mount settling, a cable stretching);
    /// the noise stream goes on where it was. Non-finite values are the
    /// caller's to refuse (a validated config has none).
    pub fn set_cables(&mut self, pulleys: [Vector3<f64>; 3], offsets: [f64; 3]) {
        self.pulleys = pulleys;
        self.cable_offsets = offsets;
    }

    /// [`SensorModel::new`] with the built-in trackers ([`DEFAULT_TRACKERS`]).
    pub fn with_default_trackers(
        pulleys: [Vector3<f64>; 3],
        sigma_cable: f64,
        sigma_tracker: f64,
        seed: u64,
    ) -> Result<Self, SensorError> {
        Self::new(
            pulleys,
            default_trackers(),
            sigma_cable,
            sigma_tracker,
            seed,
        )
    }

    /// The readings of one control period for the true connection point `r1`
    /// and reflector centre `r2`, with noise. Advances the generator by seven
    /// normal draws (three cables, then four trackers). Non-finite positions
    /// give a non-finite measurement (see [`Measurement::is_finite`]).
    pub fn measure(&mut self, r1: &Vector3<f64>, r2: &Vector3<f64>) -> Measurement {
        let m = self.exact(r1, r2);
        self.noisy(m)
    }

    /// [`SensorModel::measure`] for a connection point whose distances to
    /// the pulleys, `|X_D,i − r1|`, are `lengths` (the simulated robot has
    /// them from its cable directions): the same readings, the same draws.
    pub fn measure_lengths(&mut self, lengths: &[f64; 3], r2: &Vector3<f64>) -> Measurement {
        let o = &self.cable_offsets;
        let m = Measurement {
            cable_lengths: Vector3::new(lengths[0] + o[0], lengths[1] + o[1], lengths[2] + o[2]),
            tracker_paths: self.trackers.map(|t| (r2 - t).norm()),
            valid: Validity::ALL,
        };
        self.noisy(m)
    }

    /// `m` with the noise of one period added (seven draws).
    #[inline]
    fn noisy(&mut self, mut m: Measurement) -> Measurement {
        for i in 0..3 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            m.cable_lengths[i] += self.sigma_cable * n;
        }
        for p in &mut m.tracker_paths {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            *p += self.sigma_tracker * n;
        }
        m
    }

    /// The noise-free readings for `r1`, `r2` (does not touch the generator).
    pub fn exact(&self, r1: &Vector3<f64>, r2: &Vector3<f64>) -> Measurement {
        Measurement {
            cable_lengths: Vector3::from_fn(|i, _| {
                (self.pulleys[i] - r1).norm() + self.cable_offsets[i]
            }),
            tracker_paths: self.trackers.map(|t| (r2 - t).norm()),
            valid: Validity::ALL,
        }
    }

    /// The pulley positions.
    pub fn pulleys(&self) -> &[Vector3<f64>; 3] {
        &self.pulleys
    }

    /// The tracker positions.
    pub fn trackers(&self) -> &[Vector3<f64>; 4] {
        &self.trackers
    }

    /// Noise σ of each cable length (m).
    pub fn sigma_cable(&self) -> f64 {
        self.sigma_cable
    }

    /// Noise σ of each tracker path length (m).
    pub fn sigma_tracker(&self) -> f64 {
        self.sigma_tracker
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pulleys() -> [Vector3<f64>; 3] {
        [90.0f64, 210.0, 330.0].map(|az| {
            let a = az.to_radians();
            Vector3::new(1.2 * a.cos(), 1.2 * a.sin(), 2.0)
        })
    }

    const R1: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
    const R2: Vector3<f64> = Vector3::new(0.0, 0.0, 0.7);

    #[test]
    fn exact_readings_at_the_start_pose() {
        let s = SensorModel::with_default_trackers(pulleys(), 0.0, 0.0, 1).unwrap();
        let m = s.exact(&R1, &R2);
        // Pulleys 1.2 m off axis and 1.0 m above r1: √(1.44 + 1).
        for l in m.cable_lengths.iter() {
            assert!((l - 2.44f64.sqrt()).abs() < 1e-15, "{l}");
        }
        // Trackers at (±1.5, ±1.5, 0), reflector at z = 0.7: √(4.5 + 0.49).
        for p in m.tracker_paths {
            assert!((p - 4.99f64.sqrt()).abs() < 1e-15, "{p}");
        }
        // σ = 0: measure equals exact.
        let mut s = s;
        assert_eq!(s.measure(&R1, &R2), m);
    }

    #[test]
    fn same_seed_same_sequence_other_seed_other_sequence() {
        let run = |seed| {
            let mut s = SensorModel::with_default_trackers(pulleys(), 10e-6, 5e-6, seed).unwrap();
            (0..100).map(|_| s.measure(&R1, &R2)).collect::<Vec<_>>()
        };
        let (a, b, c) = (run(7), run(7), run(8));
        // Bit for bit.
        assert!(a.iter().zip(&b).all(|(x, y)| {
            x.cable_lengths
                .iter()
                .zip(y.cable_lengths.iter())
                .all(|(p, q)| p.to_bits() == q.to_bits())
                && x.tracker_paths
                    .iter()
                    .zip(&y.tracker_paths)
                    .all(|(p, q)| p.to_bits() == q.to_bits())
        }));
        let differing = a
            .iter()
            .zip(&c)
            .filter(|(x, y)| x.tracker_paths[0] != y.tracker_paths[0])
            .count();
        assert_eq!(differing, 100);
    }

    #[test]
    fn noise_statistics_match_the_setting() {
        let (sc, st) = (10e-6, 5e-6);
        let mut s = SensorModel::with_default_trackers(pulleys(), sc, st, 42).unwrap();
        let exact = s.exact(&R1, &R2);
        let n = 10_000;
        let mut sum = [0.0; 7];
        let mut sum2 = [0.0; 7];
        for _ in 0..n {
            let m = s.measure(&R1, &R2);
            for i in 0..3 {
                let e = m.cable_lengths[i] - exact.cable_lengths[i];
                sum[i] += e;
                sum2[i] += e * e;
            }
            for j in 0..4 {
                let e = m.tracker_paths[j] - exact.tracker_paths[j];
                sum[3 + j] += e;
                sum2[3 + j] += e * e;
            }
        }
        let nf = n as f64;
        for k in 0..7 {
            let sigma = if k < 3 { sc } else { st };
            let mean = sum[k] / nf;
            let sd = (sum2[k] / nf - mean * mean).sqrt();
            // σ of the sample σ is σ/√(2n) = 0.7 %: 10 % is > 14 of those.
            assert!(
                (sd / sigma - 1.0).abs() < 0.10,
                "channel {k}: sd {sd:e} vs {sigma:e}"
            );
            // σ of the mean is σ/√n = 1 % of σ: 5 % is 5 of those.
            assert!(mean.abs() < 0.05 * sigma, "channel {k}: mean {mean:e}");
        }
    }

    #[test]
    fn invalid_settings_are_refused() {
        let e = SensorModel::with_default_trackers(pulleys(), -1e-6, 0.0, 0).unwrap_err();
        assert!(
            matches!(
                e,
                SensorError::InvalidNoise {
                    which: "cable encoders",
                    ..
                }
            ),
            "{e}"
        );
        let e = SensorModel::with_default_trackers(pulleys(), 0.0, f64::NAN, 0).unwrap_err();
        assert!(
            matches!(
                e,
                SensorError::InvalidNoise {
                    which: "laser trackers",
                    ..
                }
            ),
            "{e}"
        );
        let mut t = default_trackers();
        t[2].y = f64::INFINITY;
        let e = SensorModel::new(pulleys(), t, 0.0, 0.0, 0).unwrap_err();
        assert!(
            matches!(
                e,
                SensorError::NonFinitePosition {
                    which: "tracker",
                    index: 2,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn non_finite_positions_give_a_non_finite_measurement() {
        let mut s = SensorModel::with_default_trackers(pulleys(), 0.0, 0.0, 0).unwrap();
        assert!(s.measure(&R1, &R2).is_finite());
        let m = s.measure(&R1, &Vector3::new(f64::NAN, 0.0, 0.7));
        assert!(!m.is_finite());
        assert!(m.cable_lengths.iter().all(|v| v.is_finite()));
    }
}
