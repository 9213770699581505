//! Criterion benchmarks of `cabletwin-core` (`cargo bench -p cabletwin-bench`):
//! `benches/plant.rs` (the bare RK4 step, the simulated robot's period, the
//! closed-loop tick) and `benches/estimator.rs` (the state estimator and the
//! sensor model) and `benches/controller.rs` (the health screen, the whole
//! controller). Not a default member of the workspace, so the test build
//! does not compile criterion; CI lints it with `--workspace`.
