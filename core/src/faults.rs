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

use crate::config::Config;
use crate::control::Controller;
use crate::scenario::{run_move_perturbed, MoveMetrics, MoveScenario, Perturbation};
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

/// The rows of the `faults` experiment (docs/experiments.md): the
/// `headline` move under each fault, the fault beginning 1 s into the move.
/// The rows named `IFM: ...` run with interferometer trackers
/// ([`crate::config::SensorNoise::tracker_interferometer`], [`for_row`]).
pub fn experiment_rows(cfg: &Config) -> Vec<(&'static str, Perturbation)> {
    let sc = MoveScenario::headline();
    let start_s = sc.hold_before + 1.0;
    let beam = |index: usize, duration_s: f64| SensorFault {
        sensor: FaultSensor::Tracker,
        index,
        kind: FaultKind::BeamLoss,
        start_s,
        duration_s,
        magnitude_m: 0.0,
    };
    let faults = |f: Vec<SensorFault>| Perturbation {
        faults: f,
        ..Perturbation::default()
    };
    vec![
        ("no fault", Perturbation::default()),
        ("one beam lost 2 s", faults(vec![beam(0, 2.0)])),
        (
            "two beams lost 2 s",
            faults(vec![beam(0, 2.0), beam(2, 2.0)]),
        ),
        (
            "all beams lost 2 s",
            faults((0..4).map(|i| beam(i, 2.0)).collect()),
        ),
        (
            "IFM: one beam lost 2 s",
            faults(vec![SensorFault {
                magnitude_m: 0.003,
                ..beam(0, 2.0)
            }]),
        ),
        (
            "IFM: all beams lost 2 s",
            faults(
                (0..4)
                    .map(|i| SensorFault {
                        magnitude_m: 0.001 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 },
                        ..beam(i, 2.0)
                    })
                    .collect(),
            ),
        ),
        (
            "outlier 5 mm, one sample",
            faults(vec![SensorFault {
                kind: FaultKind::Outlier,
                duration_s: 0.0,
                magnitude_m: 0.005,
                ..beam(1, 0.0)
            }]),
        ),
        (
            "encoder stuck 1 s",
            faults(vec![SensorFault {
                sensor: FaultSensor::Encoder,
                kind: FaultKind::Stuck,
                ..beam(0, 1.0)
            }]),
        ),
        (
            "5 % of frames lost",
            Perturbation {
                frame_loss: 0.05,
                seed: cfg.seed ^ 0x105e,
                ..Perturbation::default()
            },
        ),
    ]
}

/// The robot of a row: `cfg`, with interferometer trackers for the
/// `IFM: ...` rows (each beam comes back off by its fault's magnitude).
pub fn for_row(cfg: &Config, name: &str) -> Config {
    let mut c = cfg.clone();
    c.sensors.tracker_interferometer = name.starts_with("IFM:");
    c
}

/// One row of the `faults` experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRow {
    /// The fault.
    pub name: String,
    /// The `headline` fields (absent when the run failed).
    #[serde(flatten)]
    pub metrics: Option<MoveMetrics>,
    /// |estimated − true reflector|, max over the run, m.
    pub max_estimate_error_m: f64,
    /// Largest difference of the estimate from the fault-free run's at the
    /// same instant, m: what the fault did to the estimate.
    pub max_estimate_shift_m: f64,
    /// From the fault's end until the estimate error is back within 2× its
    /// value before the fault (its largest in the second before) for good,
    /// s; `None` for a fault without an end (lost frames). During a move the
    /// error grows by itself, so this can be long without any fault of the
    /// estimator: see [`FaultRow::recovery_vs_fault_free_s`].
    pub recovery_s: Option<f64>,
    /// From the fault's end until the estimate error is back within 2× the
    /// fault-free run's at the same instant (plus 10 µm) for good, s;
    /// `None` for a fault without an end.
    pub recovery_vs_fault_free_s: Option<f64>,
    /// The server would have gone to `fault` (the controller refused the
    /// measurements, or the loop diverged).
    pub mode_fault: bool,
    /// Why, where it would have.
    pub reason: Option<String>,
    /// Control periods the estimator reported itself degraded.
    pub degraded_ticks: u64,
}

/// A run's figures (or why it failed), its estimate and estimate error
/// tick by tick, and its degraded periods.
type Estimates = (Result<MoveMetrics, String>, Trace, u64);

/// The reflector estimate and its error (m), tick by tick.
type Trace = Vec<([f64; 3], f64)>;

/// The estimate and its error, tick by tick.
fn estimates(cfg: &Config, p: &Perturbation) -> Result<Estimates, String> {
    let controller = Controller::new(cfg).map_err(|e| e.to_string())?;
    let mut ticks = Vec::with_capacity(12_000);
    let mut degraded = 0u64;
    let run = run_move_perturbed(cfg, controller, &MoveScenario::headline(), p, |t| {
        let e = (0..3)
            .map(|i| (t.reflector_measured[i] - t.reflector[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        ticks.push((t.reflector_measured, e));
        degraded += u64::from(t.degraded);
    })
    .map_err(|e| e.to_string());
    Ok((run, ticks, degraded))
}

/// Runs `rows` (e.g. [`experiment_rows`]): the `headline` move with the
/// controller of `cfg` under each, beside the same robot's run without
/// faults (made once per robot of [`for_row`]).
pub fn run_rows(cfg: &Config, rows: &[(&str, Perturbation)]) -> Result<Vec<FaultRow>, String> {
    let mut free: Vec<(Config, Trace)> = Vec::new();
    rows.iter()
        .map(|(name, p)| {
            let robot = for_row(cfg, name);
            let i = match free.iter().position(|(c, _)| *c == robot) {
                Some(i) => i,
                None => {
                    let (_, ticks, _) = estimates(&robot, &Perturbation::default())?;
                    free.push((robot.clone(), ticks));
                    free.len() - 1
                }
            };
            run_row(&robot, name, p, &free[i].1)
        })
        .collect()
}

/// One row on `cfg` (already the row's robot) under `p`; `free`: the
/// estimate and its error tick by tick in the same robot's fault-free run.
fn run_row(
    cfg: &Config,
    name: &str,
    p: &Perturbation,
    free: &[([f64; 3], f64)],
) -> Result<FaultRow, String> {
    let (run, ticks, degraded_ticks) = estimates(cfg, p)?;
    let dt = cfg.dt();
    let start = p.faults.iter().map(|f| f.start_s).reduce(f64::min);
    let end = p
        .faults
        .iter()
        .map(|f| f.start_s + f.duration_s.max(dt))
        .reduce(f64::max);
    let time = |k: usize| k as f64 * dt;
    // The error's largest value in the second before the fault.
    let before = start.map_or(0.0, |s| {
        (0..ticks.len())
            .filter(|&k| time(k) >= s - 1.0 && time(k) < s - 1e-9)
            .map(|k| ticks[k].1)
            .fold(0.0, f64::max)
    });
    let mut max_err = 0f64;
    let mut shift = 0f64;
    let (mut above_before, mut above_free): (Option<f64>, Option<f64>) = (None, None);
    for (k, ((est, e), (est0, e0))) in ticks.iter().zip(free).enumerate() {
        let t = time(k);
        max_err = max_err.max(*e);
        let d = (0..3)
            .map(|i| (est[i] - est0[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        shift = shift.max(d);
        if end.is_some_and(|end| t >= end - 1e-9) {
            if *e > 2.0 * before {
                above_before = Some(t);
            }
            if *e > 2.0 * e0 + 1e-5 {
                above_free = Some(t);
            }
        }
    }
    let since_end = |last: Option<f64>| end.map(|end| last.map_or(0.0, |t| t + dt - end));
    let (recovery_s, recovery_vs_fault_free_s) = (since_end(above_before), since_end(above_free));
    let (metrics, reason) = match run {
        Ok(m) => (Some(m), None),
        Err(e) => (None, Some(e)),
    };
    let mode_fault = metrics.is_none();
    Ok(FaultRow {
        name: name.to_string(),
        metrics,
        max_estimate_error_m: max_err,
        max_estimate_shift_m: shift,
        recovery_s: if mode_fault { None } else { recovery_s },
        recovery_vs_fault_free_s: if mode_fault {
            None
        } else {
            recovery_vs_fault_free_s
        },
        mode_fault,
        reason,
        degraded_ticks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Validity;
    use crate::ControllerKind;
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

    /// The `faults` experiment's rows with the paper's scheme and the flat
    /// controller on the built-in robot, `realistic`: nothing puts the
    /// server in fault; lost beams cost the estimate little (one or two:
    /// within 0.3 mm; all four: within 2 mm, back within a second, with
    /// interferometers too); an
    /// outlier moves it by less than 50 µm; a stuck encoder and lost frames
    /// leave the static error within 1.5× the fault-free run's.
    #[test]
    fn the_cell_rides_through_every_fault_of_the_experiment() {
        for controller in [ControllerKind::ElLqr, ControllerKind::Flat] {
            let cfg = Config::default().with_controller(controller);
            let rows = run_rows(&cfg, &experiment_rows(&cfg)).unwrap();
            let free = rows[0].metrics.unwrap();
            for r in &rows {
                let m = r
                    .metrics
                    .unwrap_or_else(|| panic!("{controller} {}: {:?}", r.name, r.reason));
                assert!(!r.mode_fault && m.max_cable_force_n.is_finite());
                let ends = !r.name.contains("frames") && r.name != "no fault";
                assert_eq!(r.recovery_s.is_some(), ends, "{controller} {r:?}");
                let est = r.max_estimate_error_m;
                match r.name.as_str() {
                    "one beam lost 2 s" | "two beams lost 2 s" => {
                        assert!(est < 3e-4, "{controller} {}: {est}", r.name);
                        assert!(m.max_tracking_error_m <= 1.2 * free.max_tracking_error_m);
                    }
                    "all beams lost 2 s" => {
                        assert!(est < 2e-3, "{controller} {}: {est}", r.name);
                        assert!(r.recovery_vs_fault_free_s.unwrap() <= 1.0);
                    }
                    // Interferometers come back off by millimetres: re-referenced
                    // without a jump; after all four, the references come from
                    // the model and are refined against the pendulum's physics
                    // within a second, in motion.
                    "IFM: one beam lost 2 s" => {
                        assert!(
                            est < 3e-4 && r.recovery_vs_fault_free_s.unwrap() <= 1.0,
                            "{controller} {r:?}"
                        );
                        assert!(
                            m.static_rmse_m <= 1.2 * free.static_rmse_m,
                            "{controller} {r:?}"
                        );
                    }
                    "IFM: all beams lost 2 s" => {
                        assert!(
                            est < 2e-3 && r.recovery_vs_fault_free_s.unwrap() <= 1.0,
                            "{controller} {r:?}"
                        );
                        assert!(
                            m.static_rmse_m <= 1.5 * free.static_rmse_m,
                            "{controller} {r:?}"
                        );
                    }
                    "outlier 5 mm, one sample" => {
                        assert!(r.max_estimate_shift_m < 50e-6, "{controller}: {r:?}");
                        assert_eq!(r.degraded_ticks, 1);
                    }
                    "encoder stuck 1 s" | "5 % of frames lost" => {
                        assert!(
                            m.static_rmse_m <= 1.5 * free.static_rmse_m,
                            "{controller} {r:?}"
                        );
                        assert!(r.degraded_ticks > 0);
                    }
                    _ => assert_eq!(r.degraded_ticks, 0),
                }
            }
        }
    }
}
