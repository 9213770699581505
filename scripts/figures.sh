#!/usr/bin/env bash
# Re-runs the experiments of docs/results.md with their plots, writing the
# tables, JSON and plots under out/figures/.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p cabletwin
bin=./target/release/cabletwin
out=out/figures
mkdir -p "$out"
run() { local name=$1; shift; echo "== cabletwin experiment $*"; "$bin" experiment "$@" | tee "$out/$name.txt"; }
run compare_headline_sensors compare --config configs/sensors.toml --out "$out/compare_headline_sensors"
run compare_headline_realistic compare --out "$out/compare_headline_realistic"
run compare_fast_sensors compare --scenario fast --config configs/sensors.toml
run compare_fast_realistic compare --scenario fast
run compare_pickplace_realistic compare --scenario pickplace
run compare_pickplace_sweep compare --scenario pickplace --config configs/payload-sweep.toml
run headline_ideal headline --config configs/ideal.toml --out "$out/headline_ideal"
run compare_headline_heavy compare --config configs/heavy.toml
for r in heavy short-rod long-rod; do run "compare_fast_$r" compare --scenario fast --config "configs/$r.toml"; done
run robustness_el_lqr robustness --out "$out/robustness_el_lqr"
for c in el el_lqr_zv el_lqr_zvd flat; do run "robustness_$c" robustness --controller "$c"; done
run robustness_flat_fixed_mass robustness --controller flat --config configs/fixed-mass.toml
run throughput throughput
