//! The figures of docs/results.md are the code's: every experiment of
//! `docs/results/runs.json` is run again (the runs are deterministic) and
//! its JSON compared with the checked-in file it was rendered from. Wall
//! times are the only fields left out. `scripts/results.py --check` (in
//! `scripts/test.sh`) checks the other half: that docs/results.md is what
//! those files render.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A field that measures this machine, not the code.
fn timing(key: &str) -> bool {
    key.contains("wall")
}

/// The first place where `fresh` differs from `kept`, as a JSON path.
fn differ(path: &str, kept: &Value, fresh: &Value) -> Option<String> {
    match (kept, fresh) {
        (Value::Object(a), Value::Object(b)) => {
            for k in a.keys().chain(b.keys()).filter(|k| !timing(k)) {
                let here = format!("{path}.{k}");
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => {
                        if let Some(d) = differ(&here, x, y) {
                            return Some(d);
                        }
                    }
                    (x, y) => return Some(format!("{here}: {x:?} against {y:?}")),
                }
            }
            None
        }
        (Value::Array(a), Value::Array(b)) => {
            if a.len() != b.len() {
                return Some(format!("{path}: {} items against {}", a.len(), b.len()));
            }
            a.iter()
                .zip(b)
                .enumerate()
                .find_map(|(i, (x, y))| differ(&format!("{path}[{i}]"), x, y))
        }
        // Numbers as f64: the checked-in files are rewritten by Python,
        // which spells some numbers differently but keeps their value.
        (Value::Number(a), Value::Number(b)) => {
            (a.as_f64() != b.as_f64()).then(|| format!("{path}: {a} in the docs, {b} now"))
        }
        (a, b) => (a != b).then(|| format!("{path}: {a} in the docs, {b} now")),
    }
}

#[test]
fn differ_finds_a_changed_figure_and_ignores_wall_times() {
    let a: Value = serde_json::json!({"x": [1.0, {"y": 2.5}], "wall_ms": 3.0});
    let b: Value = serde_json::json!({"x": [1.0, {"y": 2.5}], "wall_ms": 9.0});
    assert_eq!(differ("", &a, &b), None);
    let c: Value = serde_json::json!({"x": [1.0, {"y": 2.50001}], "wall_ms": 3.0});
    assert_eq!(
        differ("", &a, &c).as_deref(),
        Some(".x[1].y: 2.5 in the docs, 2.50001 now")
    );
    let d: Value = serde_json::json!({"x": [1.0]});
    assert!(differ("", &a, &d).unwrap().starts_with(".x: 2 items"));
}

#[test]
fn every_figure_of_the_results_is_what_the_code_gives() {
    let dir = root().join("docs/results");
    let runs: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("runs.json")).unwrap()).unwrap();
    // Timings measure the machine; `offline` runs are another solver's
    // (IPOPT's T*), checked against the compared runs' legs by
    // `scripts/results.py --check`.
    let compared: Vec<(&str, Vec<&str>)> = runs["runs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|run| {
            run["timing"].as_bool() != Some(true) && run["offline"].as_bool() != Some(true)
        })
        .map(|run| {
            let args = run["args"].as_array().unwrap();
            (
                run["name"].as_str().unwrap(),
                args.iter().map(|a| a.as_str().unwrap()).collect(),
            )
        })
        .collect();
    assert!(
        compared.len() >= 10,
        "only {} runs compared",
        compared.len()
    );
    // Each experiment is one single-threaded process: as many at once as
    // there are cores, each worker taking the next run not yet taken; the
    // verdicts then in the runs' order.
    let next = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut verdicts: Vec<(usize, Option<String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers.min(compared.len()))
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((name, args)) = compared.get(i) else {
                            return mine;
                        };
                        mine.push((i, drift(&dir, name, args)));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    verdicts.sort_by_key(|&(i, _)| i);
    let drifted: Vec<String> = verdicts.into_iter().filter_map(|(_, d)| d).collect();
    assert!(
        drifted.is_empty(),
        "docs/results/ no longer matches the code (if the change means to move the figures, \
         regenerate: scripts/results.py --run target/debug/cabletwin):\n{}",
        drifted.join("\n")
    );
}

/// Runs `cabletwin experiment ARGS --json` and compares its JSON with the
/// kept `NAME.json`: where they first differ, or `None`.
fn drift(dir: &Path, name: &str, args: &[&str]) -> Option<String> {
    let kept_path = dir.join(format!("{name}.json"));
    let kept: Value = serde_json::from_str(
        &std::fs::read_to_string(&kept_path)
            .unwrap_or_else(|e| panic!("{}: {e}", kept_path.display())),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cabletwin"))
        .arg("experiment")
        .args(args)
        .arg("--json")
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cabletwin experiment {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    let fresh: Value = serde_json::from_slice(&out.stdout).unwrap();
    differ("", &kept, &fresh)
        .map(|d| format!("{name} (cabletwin experiment {}): {d}", args.join(" ")))
}
