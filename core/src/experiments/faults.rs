//! The `faults` experiment (docs/experiments.md): the `headline` move under
//! each sensor fault of [`crate::faults`], injected into the simulated
//! plant 1 s into the move, and what the estimate and the loop make of it.

use serde::Serialize;

use super::scenario::{run_move_perturbed, MoveMetrics, MoveScenario, Perturbation, ScenarioError};
use crate::config::Config;
use crate::control::{ControlError, Controller};
use crate::faults::{FaultKind, FaultSensor, SensorFault};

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
type Estimates = (Result<MoveMetrics, ScenarioError>, Trace, u64);

/// The reflector estimate and its error (m), tick by tick.
type Trace = Vec<([f64; 3], f64)>;

/// The estimate and its error, tick by tick.
fn estimates(cfg: &Config, p: &Perturbation) -> Result<Estimates, ControlError> {
    let controller = Controller::new(cfg)?;
    let mut ticks = Vec::with_capacity(12_000);
    let mut degraded = 0u64;
    let run = run_move_perturbed(cfg, controller, &MoveScenario::headline(), p, |t| {
        let e = (0..3)
            .map(|i| (t.reflector_measured[i] - t.reflector[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        ticks.push((t.reflector_measured, e));
        degraded += u64::from(t.degraded);
    });
    Ok((run, ticks, degraded))
}

/// Runs `rows` (e.g. [`experiment_rows`]): the `headline` move with the
/// controller of `cfg` under each, beside the same robot's run without
/// faults (made once per robot of [`for_row`]).
///
/// Fails only where the config's controller cannot be built; a run that
/// fails is a row with its `reason`.
pub fn run_rows(
    cfg: &Config,
    rows: &[(&str, Perturbation)],
) -> Result<Vec<FaultRow>, ControlError> {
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
) -> Result<FaultRow, ControlError> {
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
        Err(e) => (None, Some(e.to_string())),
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
    use crate::ControllerKind;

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
