//! Cost of the preview of a 5 s move (what `scripts/preview-bench.py` asks
//! the server for: 0.4 m along +x from the start, `duration` 5 s, the
//! built-in robot in the `realistic` profile, the gains in use and their
//! design): the plan (`GoalSpec::plan`), the fresh controller taking the
//! design (`Controller::with_design`) and the copy of the twin's run
//! (`preview::preview`: the move, its settling and the tail), apart, so a
//! change in one shows in its own figure.

use std::hint::black_box;

use cabletwin_bench::PreviewMove;
use cabletwin_core::control::Controller;
use cabletwin_core::planning::settle::Settle;
use cabletwin_core::preview::preview;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let PreviewMove {
        cfg,
        from,
        layout,
        spec,
        gains,
        model,
        design,
        start,
    } = PreviewMove::new();
    let stages = spec.plan(&cfg, from, &layout).unwrap();
    let mut group = c.benchmark_group("preview of a 5 s move");
    group.sample_size(10);
    group.bench_function("plan (GoalSpec::plan)", |b| {
        b.iter(|| black_box(spec.plan(&cfg, black_box(from), &layout).unwrap()))
    });
    group.bench_function("controller (Controller::with_design)", |b| {
        b.iter(|| {
            black_box(Controller::with_design(&cfg, gains.clone(), model, design.clone()).unwrap())
        })
    });
    group.bench_function("the copy's run (preview::preview)", |b| {
        b.iter(|| {
            let ctrl = Controller::with_design(&cfg, gains.clone(), model, design.clone());
            let r = preview(
                &cfg,
                ctrl.unwrap(),
                &start,
                stages.clone(),
                Settle::default(),
            );
            assert_eq!(r.outcome, "succeeded", "{:?}", r.reason);
            black_box(r)
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
