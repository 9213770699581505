//! The closed-loop tick of `cabletwin experiment throughput` (60 s
//! simulated: the headline move, then a hold) block by block: the whole
//! loop, then its blocks replayed on one recorded run (the simulated plant
//! with its sensors under the run's forces, the estimator and the whole
//! controller on its measurements), and the bare 5-DoF RK4 step the tick
//! is measured against. Nanoseconds per tick, the best of N runs of each
//! (default 10), and the ratio bare / loop:
//!
//! ```sh
//! cargo run --release -p cabletwin-bench --example tick_blocks -- 10
//! ```
//!
//! The plant's own share bounds the ratio: with a controller that cost
//! nothing it would be bare / (plant + sensors).
use cabletwin_core::closed_loop::ClosedLoop;
use cabletwin_core::config::Config;
use cabletwin_core::control::Controller;
use cabletwin_core::estimator::StateEstimator;
use cabletwin_core::experiments::scenario::{self, MoveScenario};
use cabletwin_core::sim::SimPlant;
use cabletwin_core::trajectory::Path;
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Instant;

fn best(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut b = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        b = b.min(t.elapsed().as_secs_f64());
    }
    b / 60000.0 * 1e9
}

fn main() {
    let cfg = Config::default();
    let reps: usize = std::env::args()
        .nth(1)
        .map(|s| {
            s.parse()
                .expect("tick_blocks N: N, the runs of each block, is a whole number")
        })
        .unwrap_or(10);
    let base = MoveScenario::headline();
    let sc = MoveScenario {
        hold_after: 60.0 - base.hold_before - base.duration,
        ..base
    };
    // Record one run (the estimator replayed alone gets no acceleration
    // hint; the controller passes its command).
    let mut ms = Vec::with_capacity(60000);
    let mut fs = Vec::with_capacity(60000);
    {
        let mut cl = ClosedLoop::new(&cfg).unwrap();
        let start = cfg.start_reflector();
        let path = Path::rest_to_rest(
            start,
            start + sc.displacement,
            sc.duration,
            cfg.controller.profile(),
        )
        .unwrap();
        for i in 0..60000 {
            if i == 2000 {
                let r = cl.controller.shape(path.clone());
                cl.controller.start_motion(r);
            }
            ms.push(cl.plant.measure());
            let (_, out) = cl.step_with_output().unwrap();
            fs.push(out.forces);
        }
    }
    let loop_ns = best(reps, || {
        let ctrl = Controller::new(&cfg).unwrap();
        scenario::run_move(&cfg, ctrl, &sc, |_| ()).unwrap();
    });
    let valid = cfg.clone().validated().unwrap();
    let plant_ns = best(reps, || {
        let mut p = SimPlant::new(&valid);
        for f in &fs {
            black_box(p.measure());
            p.apply(f);
            p.step();
        }
        black_box(p.pose());
    });
    let est_params = Controller::estimator_params(&cfg);
    let est_ns = best(reps, || {
        let mut e = StateEstimator::new(
            est_params,
            cfg.start_connection_point(),
            cfg.start_reflector(),
        )
        .unwrap();
        let z = Vector3::zeros();
        for m in &ms {
            black_box(e.update(black_box(m), &z, 1e-3).unwrap());
        }
    });
    let ctrl_ns = best(reps, || {
        let mut c = Controller::new(&cfg).unwrap();
        let start = cfg.start_reflector();
        let path = Path::rest_to_rest(
            start,
            start + sc.displacement,
            sc.duration,
            cfg.controller.profile(),
        )
        .unwrap();
        for (i, m) in ms.iter().enumerate() {
            if i == 2000 {
                let r = c.shape(path.clone());
                c.start_motion(r);
            }
            black_box(c.update(black_box(m)).unwrap());
        }
    });
    let p = cabletwin_core::plant::PendulumParams {
        m1: cfg.m1,
        m2: cfg.m2,
        l: cfg.l,
        g: cfg.g,
    };
    let bare_ns = best(reps, || {
        let mut s = cabletwin_core::plant::PendulumParams::rest_at(&cfg.start_connection_point());
        s[3] = 0.01;
        let f = Vector3::new(0.01, 0.0, cfg.total_mass() * cfg.g);
        black_box(cabletwin_core::plant::bare_steps(
            &p,
            black_box(s),
            &f,
            1e-3,
            60000,
        ));
    });
    println!(
        "ns per tick: loop {loop_ns:.1}, plant and sensors {plant_ns:.1}, controller {ctrl_ns:.1} \
         (estimator {est_ns:.1}), bare step {bare_ns:.1}; ratio {:.3}, at most {:.3} with a free controller",
        bare_ns / loop_ns,
        bare_ns / plant_ns
    );
}
