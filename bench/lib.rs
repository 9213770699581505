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
