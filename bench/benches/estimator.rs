//! Cost of one `StateEstimator::update` (both EKFs and the pendulum
//! observer) on the built-in robot with the `sensors` noise, and of the
//! sensor model's `measure`.

use std::hint::black_box;

use cabletwin_core::estimator::{EstimatorParams, StateEstimator};
use cabletwin_core::sensors::SensorModel;
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;

fn bench(c: &mut Criterion) {
    let params = EstimatorParams::default();
    let r1 = Vector3::new(0.0, 0.0, 1.0);
    let r2 = Vector3::new(0.0, 0.0, 0.7);
    let mut sensors = SensorModel::new(params.pulleys, params.trackers, 10e-6, 5e-6, 1).unwrap();
    // A ring of pre-drawn measurements, so the loop times the estimator only.
    let ms: Vec<_> = (0..1024).map(|_| sensors.measure(&r1, &r2)).collect();
    let mut est = StateEstimator::new(params, r1, r2).unwrap();
    let zero = Vector3::zeros();
    est.update(&ms[0], &zero, 1e-3).unwrap();
    let mut i = 0;
    c.bench_function("StateEstimator::update", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(
                est.update(black_box(&ms[i]), black_box(&zero), 1e-3)
                    .unwrap(),
            )
        })
    });
    c.bench_function("SensorModel::measure", |b| {
        b.iter(|| black_box(sensors.measure(black_box(&r1), black_box(&r2))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
