//! The preview's two sensings side by side: each move of the built-in
//! robot (`realistic`), for each controller, previewed from rest with the
//! noisy sensors and the estimator (`Sensing::Noisy`, the preview before)
//! and sensed exactly (`Sensing::Exact`, the preview now), the reported
//! figures of the two and their differences, and each run's wall time
//! (best of `N`, default 1):
//!
//! ```sh
//! cargo run --release -p cabletwin-bench --example preview_sensing [N]
//! ```
use cabletwin_core::config::{Config, ControllerKind};
use cabletwin_core::control::Controller;
use cabletwin_core::experiments::pickplace::place_spot;
use cabletwin_core::payload::{Action, Layout};
use cabletwin_core::planning::planner::{Frame, GoalSpec};
use cabletwin_core::planning::settle::Settle;
use cabletwin_core::preview::{preview_sensed, GoalReport, PreviewStart, Sensing};
use cabletwin_core::trajectory::Leg;
use nalgebra::Vector3;
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("preview_sensing N: N is a whole number"))
        .unwrap_or(1);
    let kinds = [
        ControllerKind::ElLqr,
        ControllerKind::ElLqrZvd,
        ControllerKind::Flat,
    ];
    println!("controller | move | figure: noisy / exact (difference) ... | ms noisy / exact");
    let (mut worst, mut seeds, mut quiet) = ([0.0f64; 6], [0.0f64; 6], [0.0f64; 6]);
    for kind in kinds {
        let cfg = Config {
            controller: kind,
            ..Config::default()
        };
        let s = cfg.start_reflector();
        let layout = Layout::new(&cfg.effective_payloads());
        let mut moves: Vec<(String, Vec<Leg>, Vec<Option<Action>>)> = vec![];
        for (name, d, dur) in [
            ("0.4 m +x, 5 s", Vector3::new(0.4, 0.0, 0.0), Some(5.0)),
            ("0.4 m +x, shortest", Vector3::new(0.4, 0.0, 0.0), None),
            ("0.1 m +y, 3 s", Vector3::new(0.0, 0.1, 0.0), Some(3.0)),
            ("0.2 m xyz, shortest", Vector3::new(0.12, -0.12, 0.1), None),
        ] {
            moves.push((
                name.into(),
                vec![Leg {
                    target: s + d,
                    duration: dur,
                }],
                vec![None],
            ));
        }
        if let Some(p) = cfg.effective_payloads().first() {
            let legs = [Vector3::from(p.position), place_spot(&cfg, p.position)]
                .map(|target| Leg {
                    target,
                    duration: None,
                })
                .to_vec();
            moves.push((
                format!("pick {} and place", p.name),
                legs,
                vec![Some(Action::Grip), Some(Action::Release)],
            ));
        }
        for (name, legs, actions) in moves {
            let spec = GoalSpec::new(legs, actions, Frame::Reflector, kind.profile());
            let stages = spec.plan(&cfg, s, &layout).expect("the move plans");
            let start = PreviewStart::at_rest(&cfg, s, layout.clone());
            let other = Config {
                seed: cfg.seed.wrapping_add(1),
                ..cfg.clone()
            };
            let run = |sensing, cfg: &Config| {
                let mut best = f64::INFINITY;
                let mut r = None;
                for _ in 0..n {
                    let c = Controller::new(cfg).unwrap();
                    let t = Instant::now();
                    let rep =
                        preview_sensed(cfg, c, &start, stages.clone(), Settle::default(), sensing);
                    best = best.min(t.elapsed().as_secs_f64() * 1e3);
                    r = Some(rep);
                }
                (r.unwrap(), best)
            };
            let (a, ta) = run(Sensing::Noisy, &cfg);
            let (b, tb) = run(Sensing::Exact, &cfg);
            let (c, _) = run(Sensing::Noisy, &other);
            let (d, _) = run(Sensing::NoiseFree, &cfg);
            let f = |r: &GoalReport| {
                [
                    r.max_tracking_error_m * 1e6,
                    r.max_swing_rad * 1e3,
                    r.max_cable_force_n,
                    r.min_cable_force_n,
                    r.settling_time_s.unwrap_or(f64::NAN),
                    r.releases
                        .iter()
                        .map(|x| (x.position - x.target).norm() * 1e6)
                        .fold(0.0, f64::max),
                ]
            };
            let (fa, fb, fc, fd) = (f(&a), f(&b), f(&c), f(&d));
            let names = [
                "track um",
                "swing mrad",
                "Fmax N",
                "Fmin N",
                "settle s",
                "place um",
            ];
            let mut line = format!("{kind:?} | {name} | {} / {} |", a.outcome, b.outcome);
            for i in 0..6 {
                let d = fb[i] - fa[i];
                let e = fc[i] - fa[i];
                let q = fd[i] - fa[i];
                if d.is_finite() {
                    worst[i] = worst[i].max(d.abs());
                    seeds[i] = seeds[i].max(e.abs());
                    quiet[i] = quiet[i].max(q.abs());
                }
                line += &format!(
                    " {}: {:.4} / {:.4} ({:+.4}; another seed {:+.4}, noise-free {:+.4})",
                    names[i], fa[i], fb[i], d, e, q
                );
            }
            line += &format!(
                " | residual swing urad {:.1} / {:.1}, final um {:.2} / {:.2}, sat {} / {}, samples {} / {} | {ta:.2} / {tb:.2} ms",
                a.residual_swing_rad * 1e6,
                b.residual_swing_rad * 1e6,
                a.final_error_m * 1e6,
                b.final_error_m * 1e6,
                a.saturated_ticks,
                b.saturated_ticks,
                a.samples.time.len(),
                b.samples.time.len()
            );
            println!("{line}");
        }
    }
    println!(
        "largest |exact - noisy|: tracking {:.2} um, swing {:.4} mrad, Fmax {:.4} N, Fmin {:.4} N, settle {:.3} s, placement {:.2} um",
        worst[0], worst[1], worst[2], worst[3], worst[4], worst[5]
    );
    println!(
        "largest |noisy, another seed - noisy|: tracking {:.2} um, swing {:.4} mrad, Fmax {:.4} N, Fmin {:.4} N, settle {:.3} s, placement {:.2} um",
        seeds[0], seeds[1], seeds[2], seeds[3], seeds[4], seeds[5]
    );
    println!(
        "largest |noise-free - noisy|: tracking {:.2} um, swing {:.4} mrad, Fmax {:.4} N, Fmin {:.4} N, settle {:.3} s, placement {:.2} um",
        quiet[0], quiet[1], quiet[2], quiet[3], quiet[4], quiet[5]
    );
}
