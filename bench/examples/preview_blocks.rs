//! The preview of a 5 s move (what `scripts/preview-bench.py` asks the
//! server for, as `benches/preview.rs` builds it) block by block, for a
//! profiler: the plan, the fresh controller taking the design, and the
//! copy's run, each `N` times (default 1), with the periods the run took,
//! and a digest of the report (an FNV-1a hash of its `Debug` text, whose
//! numbers round-trip: equal digests, the same figures and samples to the
//! bit) for checking a change that should move nothing.
//! Under callgrind the instructions of each are load-independent:
//!
//! ```sh
//! cargo build --release -p cabletwin-bench --example preview_blocks
//! valgrind --tool=callgrind target/release/examples/preview_blocks 1
//! ```
use cabletwin_bench::PreviewMove;
use cabletwin_core::control::Controller;
use cabletwin_core::planning::settle::Settle;
use cabletwin_core::preview::preview;
use std::hint::black_box;
use std::io::{ErrorKind, Write};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| {
            s.parse()
                .expect("preview_blocks N: N, the runs of each block, is a whole number")
        })
        .unwrap_or(1);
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
    let (mut plan, mut ctrl, mut run) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut periods = 0;
    let mut digest = String::new();
    for _ in 0..n {
        let t = Instant::now();
        let stages = black_box(spec.plan(&cfg, black_box(from), &layout).unwrap());
        plan = plan.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let c =
            black_box(Controller::with_design(&cfg, gains.clone(), model, design.clone()).unwrap());
        ctrl = ctrl.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let r = preview(&cfg, c, &start, stages, Settle::default());
        run = run.min(t.elapsed().as_secs_f64());
        assert_eq!(r.outcome, "succeeded", "{:?}", r.reason);
        periods = r.samples.time.len();
        let text = format!("{r:?}");
        let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
        digest = format!(
            "report {hash:016x}: tracking {:e} m, swing {:e} rad, residual {:e} rad, \
             forces {:e}..{:e} N, settled after {:?} s",
            r.max_tracking_error_m,
            r.max_swing_rad,
            r.residual_swing_rad,
            r.min_cable_force_n,
            r.max_cable_force_n,
            r.settling_time_s
        );
        black_box(r);
    }
    // A reader that has gone (`| head -1`) ends the output, not the run
    // with a panic, as println! would.
    let mut out = std::io::stdout().lock();
    let written = writeln!(
        out,
        "ms (best of {n}): plan {:.3}, controller {:.3}, the copy's run {:.3} ({periods} samples at 50 Hz)",
        plan * 1e3,
        ctrl * 1e3,
        run * 1e3
    )
    .and_then(|()| writeln!(out, "{digest}"));
    match written {
        Err(e) if e.kind() != ErrorKind::BrokenPipe => panic!("preview_blocks: stdout: {e}"),
        _ => {}
    }
}
