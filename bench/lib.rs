//! Criterion benchmarks of `cabletwin-core` (`cargo bench -p cabletwin-bench`):
//! `benches/plant.rs` (the bare RK4 step, the simulated robot's period, the
//! closed-loop tick) and `benches/estimator.rs` (the state estimator and the
//! sensor model) and `benches/controller.rs` (the health screen, the whole
//! controller), `benches/link_mac.rs` (the plant link's MAC) and
//! `benches/preview.rs` (a 5 s move's preview: the plan, the controller,
//! the copy's run). `scripts/bench-compare.sh COMMIT` runs each against
//! the same benchmark built from `COMMIT`, in turn, and prints the ratios.
//! Two examples split a run into its blocks for a profiler (callgrind's
//! instruction counts do not depend on the load): `examples/tick_blocks.rs`
//! the closed-loop tick (plant, estimator, controller, the bare step) and
//! `examples/preview_blocks.rs` a 5 s move's preview (plan, controller, the
//! copy's run).
//! Not a default member of the workspace, so the test build
//! does not compile criterion; CI lints it with `--workspace`.

use cabletwin_core::config::gains::Gains;
use cabletwin_core::config::Config;
use cabletwin_core::control::design::{Design, ModelParams};
use cabletwin_core::payload::Layout;
use cabletwin_core::planning::planner::{Frame, GoalSpec};
use cabletwin_core::preview::PreviewStart;
use cabletwin_core::trajectory::Leg;
use nalgebra::Vector3;

/// The 5 s move whose preview `benches/preview.rs` and
/// `examples/preview_blocks.rs` time (what `scripts/preview-bench.py` asks
/// the server for): 0.4 m along +x from the start, `duration` 5 s, the
/// built-in robot in the `realistic` profile, the gains in use and their
/// design.
pub struct PreviewMove {
    /// The built-in robot.
    pub cfg: Config,
    /// Where the move starts: the reflector at rest at the start.
    pub from: Vector3<f64>,
    /// The cell's payloads.
    pub layout: Layout,
    /// The goal.
    pub spec: GoalSpec,
    /// The gains in use.
    pub gains: Gains,
    /// The model they are designed on (the nominal).
    pub model: ModelParams,
    /// Their design.
    pub design: Design,
    /// The preview's start (at rest at `from`).
    pub start: PreviewStart,
}

impl PreviewMove {
    /// The move, its design made.
    pub fn new() -> Self {
        let cfg = Config::default();
        let from = cfg.start_reflector();
        let layout = Layout::new(&cfg.effective_payloads());
        let spec = GoalSpec::new(
            vec![Leg {
                target: from + Vector3::new(0.4, 0.0, 0.0),
                duration: Some(5.0),
            }],
            vec![None],
            Frame::Reflector,
            cfg.controller.profile(),
        );
        let gains = cfg.start_gains();
        let model = ModelParams::nominal(&cfg);
        let design = Design::new(&gains, &model).expect("the built-in gains design");
        let start = PreviewStart::at_rest(&cfg, from, layout.clone());
        Self {
            cfg,
            from,
            layout,
            spec,
            gains,
            model,
            design,
            start,
        }
    }
}

impl Default for PreviewMove {
    fn default() -> Self {
        Self::new()
    }
}
