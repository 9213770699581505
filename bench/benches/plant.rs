//! Cost of one plant step and of one closed-loop tick on the built-in robot:
//! the bare 5-DoF RK4 step, the simulated robot's control period (RK4 with
//! drives and stick-slip friction), and the whole closed loop (plant,
//! sensors, estimator, controller) in the `realistic` profile.

use std::hint::black_box;

use cabletwin_core::closed_loop::ClosedLoop;
use cabletwin_core::config::Config;
use cabletwin_core::plant::{rk4, PendulumParams};
use cabletwin_core::sim::CableRobot;
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let p = PendulumParams {
        m1: cfg.m1,
        m2: cfg.m2,
        l: cfg.l,
        g: cfg.g,
    };
    let mut s = PendulumParams::rest_at(&cfg.start_connection_point());
    s[3] = 0.01;
    s[9] = 0.1;
    let f = Vector3::new(0.01, 0.0, cfg.total_mass() * cfg.g);
    c.bench_function("5-DoF RK4 step (bare)", |b| {
        b.iter(|| {
            s = rk4(black_box(&s), 1e-3, |x| p.derivatives(x, &f));
            black_box(&s);
        })
    });
    let mut robot = CableRobot::new(&cfg);
    let hold = robot.winches.command;
    c.bench_function("CableRobot::step (drives, friction)", |b| {
        b.iter(|| {
            robot.command(black_box(&hold));
            robot.step();
        })
    });
    let mut cl = ClosedLoop::new(&cfg).expect("default config is valid");
    c.bench_function("closed-loop tick (realistic)", |b| {
        b.iter(|| black_box(cl.step().expect("the loop holds still")))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
