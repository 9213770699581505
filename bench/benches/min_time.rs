//! Planning time of a minimum-time leg (`"profile": "min_time"`,
//! `cabletwin_core::planning::min_time`): the built-in cell's longest legs,
//! the carry of its heaviest payload (0.4 kg) 0.61 m round the cell and the
//! way home from its spot, each from the search to the check at every
//! control period, with the built-in bound rider and with `[limits.ride]`
//! at `RideSettings::FAST`. The target is 20 ms a leg (docs/results.md).

use std::hint::black_box;

use cabletwin_core::config::{Config, Limits, RideSettings};
use cabletwin_core::experiments::min_time::{pickplace_legs, plan_leg};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let built_in = Config::default();
    let fast = Config {
        limits: Limits {
            ride: RideSettings::FAST,
            ..built_in.limits
        },
        ..built_in.clone()
    };
    let legs = pickplace_legs(&built_in);
    for (cfg, rider) in [(&built_in, ""), (&fast, ", fast rider")] {
        for name in ["carry c", "home c"] {
            let leg = legs.iter().find(|l| l.name == name).unwrap().clone();
            c.bench_function(
                &format!("min_time_leg ({name}, built-in cell{rider})"),
                |b| b.iter(|| black_box(plan_leg(cfg, black_box(&leg)).unwrap())),
            );
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
