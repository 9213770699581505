//! Sensor faults injected into the simulated plant: a laser tracker that
//! loses its beam, a reading that jumps (a grazing reflection), an encoder
//! that sticks. Beyond the paper, which assumes every sensor delivers every
//! period.
//!
//! A [`FaultSchedule`] holds up to [`MAX_FAULTS`] faults in a fixed array
//! (injecting and applying them does not allocate) and applies those
//! active at a sampling instant to the readings of that instant
//! ([`FaultSchedule::apply`]), which [`crate::sim::SimPlant`] does as it
//! samples its sensors.

use serde::{Deserialize, Serialize};

use crate::sensors::Measurement;

/// Faults a schedule holds at most.
pub const MAX_FAULTS: usize = 64;

/// Which kind of sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultSensor {
    /// A laser tracker (index 0-3).
    Tracker,
    /// A winch encoder (index 0-2).
    Encoder,
}

impl FaultSensor {
    /// How many there are.
    pub fn count(self) -> usize {
        match self {
            FaultSensor::Tracker => 4,
            FaultSensor::Encoder => 3,
        }
    }
}

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// No reading (a tracker's beam is interrupted; an encoder that does
    /// not answer); with a `magnitude`, the sensor comes back off by it for
    /// good (an interferometer that lost its count and must be
    /// re-referenced).
    BeamLoss,
    /// The reading is off by `magnitude` metres.
    Outlier,
    /// The reading stays at its value when the fault began, plus
    /// `magnitude` metres.
    Stuck,
}

/// One fault: from `start_s` (simulated time) for `duration_s` (0: the one
/// sample taken at `start_s`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorFault {
    /// Which kind of sensor.
    pub sensor: FaultSensor,
    /// Which one, from 0.
    pub index: usize,
    /// What goes wrong.
    pub kind: FaultKind,
    /// When it begins, s.
    pub start_s: f64,
    /// How long it lasts, s (0: one sample).
    pub duration_s: f64,
    /// Metres, for `outlier` and `stuck`.
    pub magnitude_m: f64,
}

/// A fault that cannot be injected: the field and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FaultError {
    /// The field (`index`, `duration`, `magnitude`, ...).
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
}

/// Longest fault, s.
pub const MAX_DURATION_S: f64 = 3600.0;

/// Largest magnitude, m.
pub const MAX_MAGNITUDE_M: f64 = 1.0;

impl SensorFault {
    /// The `k`-th of the four faults a cell meets, in turn, starting at
    /// `start_s`: a tracker's beam lost for 2 s, another's for 2 s, a 5 mm
    /// outlier, an encoder stuck for 1 s (the runs of goals through faults
    /// of the fidelity monitor's tests and the on-line calibration's
    /// experiment).
    pub fn in_turn(k: usize, start_s: f64) -> Self {
        let (sensor, index, kind, duration_s, magnitude_m) = match k % 4 {
            0 => (FaultSensor::Tracker, 1, FaultKind::BeamLoss, 2.0, 0.0),
            1 => (FaultSensor::Tracker, 2, FaultKind::BeamLoss, 2.0, 0.0),
            2 => (FaultSensor::Tracker, 0, FaultKind::Outlier, 0.0, 5e-3),
            _ => (FaultSensor::Encoder, 1, FaultKind::Stuck, 1.0, 0.0),
        };
        Self {
            sensor,
            index,
            kind,
            start_s,
            duration_s,
            magnitude_m,
        }
    }

    /// Checks the fault; the error names the field.
    pub fn validate(&self) -> Result<(), FaultError> {
        let bad = |field, message: String| Err(FaultError { field, message });
        if self.index >= self.sensor.count() {
            return bad(
                "index",
                format!(
                    "there are {} {}s (0 to {}), got {}",
                    self.sensor.count(),
                    match self.sensor {
                        FaultSensor::Tracker => "tracker",
                        FaultSensor::Encoder => "encoder",
                    },
                    self.sensor.count() - 1,
                    self.index
                ),
            );
        }
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return bad(
                "start",
                format!("must be a time >= 0 s, got {}", self.start_s),
            );
        }
        if !(self.duration_s.is_finite() && (0.0..=MAX_DURATION_S).contains(&self.duration_s)) {
            return bad(
                "duration",
                format!(
                    "must be in [0, {MAX_DURATION_S}] s, got {}",
                    self.duration_s
                ),
            );
        }
        if !(self.magnitude_m.is_finite() && self.magnitude_m.abs() <= MAX_MAGNITUDE_M) {
            return bad(
                "magnitude",
                format!(
                    "must be a finite number of metres within ±{MAX_MAGNITUDE_M}, got {}",
                    self.magnitude_m
                ),
            );
        }
        Ok(())
    }

    /// Whether the fault acts on the sample taken at `t` (control period `dt`).
    pub fn active(&self, t: f64, dt: f64) -> bool {
        let end = self.start_s + self.duration_s.max(dt * 0.5);
        t >= self.start_s - 1e-9 && t < end - 1e-9
    }
}

/// The faults of a plant, applied to each sample.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSchedule {
    faults: [Option<SensorFault>; MAX_FAULTS],
    /// For a stuck sensor: the reading it sticks at.
    held: [Option<f64>; MAX_FAULTS],
    len: usize,
}

impl Default for FaultSchedule {
    fn default() -> Self {
        Self {
            faults: [None; MAX_FAULTS],
            held: [None; MAX_FAULTS],
            len: 0,
        }
    }
}

impl FaultSchedule {
    /// Adds a fault; returns its slot. With every slot taken, one whose
    /// fault ended before this one starts is used again. Refuses an invalid
    /// fault, or one beyond [`MAX_FAULTS`] still to come, and changes
    /// nothing.
    pub fn inject(&mut self, f: SensorFault) -> Result<usize, FaultError> {
        f.validate()?;
        if self.len == MAX_FAULTS {
            let over = (0..MAX_FAULTS).find(|&k| {
                self.faults[k].is_some_and(|g| g.start_s + g.duration_s < f.start_s - 1.0)
            });
            if let Some(k) = over {
                self.faults[k] = Some(f);
                self.held[k] = None;
                return Ok(k);
            }
            return Err(FaultError {
                field: "sensor",
                message: format!(
                    "{MAX_FAULTS} faults are active or still to come: the schedule is full"
                ),
            });
        }
        self.faults[self.len] = Some(f);
        self.len += 1;
        Ok(self.len - 1)
    }

    /// The faults injected, in order.
    pub fn iter(&self) -> impl Iterator<Item = &SensorFault> {
        self.faults[..self.len].iter().flatten()
    }

    /// Applies the faults active at `t` to the sample `m` taken then.
    pub fn apply(&mut self, t: f64, dt: f64, m: &mut Measurement) {
        for k in 0..self.len {
            let Some(f) = self.faults[k] else { continue };
            if !f.active(t, dt) {
                // An interferometer that lost its count comes back off by
                // the beam loss's magnitude, for good.
                if f.kind == FaultKind::BeamLoss && f.magnitude_m != 0.0 && t >= f.start_s {
                    match f.sensor {
                        FaultSensor::Tracker => m.tracker_paths[f.index] += f.magnitude_m,
                        FaultSensor::Encoder => m.cable_lengths[f.index] += f.magnitude_m,
                    }
                }
                continue;
            }
            let (value, valid) = match f.sensor {
                FaultSensor::Tracker => (
                    &mut m.tracker_paths[f.index],
                    &mut m.valid.trackers[f.index],
                ),
                FaultSensor::Encoder => {
                    (&mut m.cable_lengths[f.index], &mut m.valid.cables[f.index])
                }
            };
            match f.kind {
                FaultKind::BeamLoss => *valid = false,
                FaultKind::Outlier => *value += f.magnitude_m,
                FaultKind::Stuck => {
                    let held = *self.held[k].get_or_insert(*value + f.magnitude_m);
                    *value = held;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Validity;
    use nalgebra::Vector3;

    fn m() -> Measurement {
        Measurement {
            cable_lengths: Vector3::new(1.0, 2.0, 3.0),
            tracker_paths: [4.0, 5.0, 6.0, 7.0],
            valid: Validity::ALL,
        }
    }

    fn fault(sensor: FaultSensor, index: usize, kind: FaultKind) -> SensorFault {
        SensorFault {
            sensor,
            index,
            kind,
            start_s: 1.0,
            duration_s: 0.5,
            magnitude_m: 0.005,
        }
    }

    #[test]
    fn each_kind_acts_on_its_sensor_while_active_only() {
        let mut s = FaultSchedule::default();
        s.inject(fault(FaultSensor::Tracker, 2, FaultKind::BeamLoss))
            .unwrap();
        s.inject(fault(FaultSensor::Tracker, 0, FaultKind::Outlier))
            .unwrap();
        s.inject(fault(FaultSensor::Encoder, 1, FaultKind::Stuck))
            .unwrap();
        let mut before = m();
        s.apply(0.999, 0.001, &mut before);
        assert_eq!(before, m());
        let mut during = m();
        s.apply(1.0, 0.001, &mut during);
        assert!(!during.valid.trackers[2] && during.valid.trackers[0]);
        assert_eq!(during.tracker_paths[0], 4.005);
        assert_eq!(during.cable_lengths[1], 2.005);
        // Stuck: the value of its first sample, whatever the sensor reads now.
        let mut later = m();
        later.cable_lengths[1] = 2.5;
        s.apply(1.2, 0.001, &mut later);
        assert_eq!(later.cable_lengths[1], 2.005);
        // After: only the tracker whose beam was lost is off, by its
        // magnitude (an interferometer that lost its count), for good.
        for t in [1.5, 100.0] {
            let mut after = m();
            s.apply(t, 0.001, &mut after);
            let mut want = m();
            want.tracker_paths[2] += 0.005;
            assert_eq!(after, want);
        }
    }

    #[test]
    fn a_zero_duration_is_one_sample() {
        let mut s = FaultSchedule::default();
        let f = SensorFault {
            duration_s: 0.0,
            ..fault(FaultSensor::Tracker, 1, FaultKind::Outlier)
        };
        s.inject(f).unwrap();
        let hits = (0..3000)
            .filter(|k| {
                let mut x = m();
                s.apply(*k as f64 * 0.001, 0.001, &mut x);
                x != m()
            })
            .count();
        assert_eq!(hits, 1);
    }

    #[test]
    fn bad_faults_name_the_field_and_change_nothing() {
        let mut s = FaultSchedule::default();
        let ok = fault(FaultSensor::Encoder, 0, FaultKind::Stuck);
        for (f, field) in [
            (SensorFault { index: 3, ..ok }, "index"),
            (
                SensorFault {
                    duration_s: -1.0,
                    ..ok
                },
                "duration",
            ),
            (
                SensorFault {
                    duration_s: f64::NAN,
                    ..ok
                },
                "duration",
            ),
            (
                SensorFault {
                    magnitude_m: f64::INFINITY,
                    ..ok
                },
                "magnitude",
            ),
            (
                SensorFault {
                    magnitude_m: 2.0,
                    ..ok
                },
                "magnitude",
            ),
        ] {
            assert_eq!(s.inject(f).unwrap_err().field, field);
        }
        assert_eq!(s.iter().count(), 0);
        for _ in 0..MAX_FAULTS {
            s.inject(ok).unwrap();
        }
        assert!(s.inject(ok).is_err());
        // Full, but a fault long over gives its slot to a later one.
        let later = SensorFault {
            start_s: 100.0,
            ..ok
        };
        assert_eq!(s.inject(later), Ok(0));
        assert_eq!(s.iter().next(), Some(&later));
    }
}
