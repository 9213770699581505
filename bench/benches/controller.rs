//! Cost of the blocks of a control period beyond the plant and the
//! estimator (`benches/plant.rs`, `benches/estimator.rs`): the sensor
//! health screen of one filter's readings, and the whole controller
//! (`Controller::update`: estimator, health, the law of fig. 5) holding the
//! built-in robot at its start under the `sensors` noise. The law's own
//! share is this figure less `StateEstimator::update`'s.

use std::hint::black_box;

use cabletwin_core::config::Config;
use cabletwin_core::control::Controller;
use cabletwin_core::estimator::{screen, EstimatorParams, SensorState, StateEstimator};
use cabletwin_core::sensors::SensorModel;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let r1 = cfg.start_connection_point();
    let r2 = cfg.start_reflector();
    let s = cfg.effective_sensors();
    let mut sensors = SensorModel::new(
        cfg.pulley_vectors(),
        cfg.tracker_vectors(),
        s.cable_sigma_m,
        s.tracker_sigma_m,
        cfg.seed,
    )
    .unwrap();
    // A ring of pre-drawn measurements, so the loop times the controller only.
    let ms: Vec<_> = (0..1024).map(|_| sensors.measure(&r1, &r2)).collect();
    let mut ctrl = Controller::new(&cfg).unwrap();
    ctrl.update(&ms[0]).unwrap();
    let mut i = 0;
    c.bench_function("Controller::update (estimator, health, law)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(ctrl.update(black_box(&ms[i])).unwrap())
        })
    });
    let mut est = StateEstimator::new(EstimatorParams::default(), r1, r2).unwrap();
    est.update(&ms[0], &nalgebra::Vector3::zeros(), cfg.dt())
        .unwrap();
    let cables = *est.cable_filter();
    let ranges = [
        ms[1].cable_lengths[0],
        ms[1].cable_lengths[1],
        ms[1].cable_lengths[2],
    ];
    c.bench_function("health::screen (three encoders)", |b| {
        b.iter(|| {
            black_box(screen(
                black_box(&cables),
                black_box(&ranges),
                [true; 3],
                &[false; 3],
                SensorState::Missing,
            ))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
