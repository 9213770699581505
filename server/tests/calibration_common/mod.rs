//! Helpers of the calibration's end-to-end tests (`e2e/calibration.rs`, `e2e_calibration_udp.rs`).
// Each test binary uses some of them.
#![allow(dead_code)]

use std::io::Write;
use std::time::Duration;

use cabletwin_e2e::{temp_dir, Server};
use serde_json::Value;

/// The built-in robot's pulleys (docs/config.md), m.
pub fn builtin_pulleys() -> [[f64; 3]; 3] {
    const C30: f64 = 1.039_230_484_541_326_3;
    [[0.0, 1.2, 2.0], [-C30, -0.6, 2.0], [C30, -0.6, 2.0]]
}

/// The built-in robot's pulleys moved by `d` (seeded signs), m.
pub fn moved(d: f64) -> [[f64; 3]; 3] {
    let signs = [[1.0, -1.0, 1.0], [-1.0, -1.0, 1.0], [1.0, 1.0, -1.0]];
    let mut p = builtin_pulleys();
    for i in 0..3 {
        for k in 0..3 {
            p[i][k] += d * signs[i][k];
        }
    }
    p
}

/// Pulleys as a TOML array.
pub fn toml_pulleys(p: &[[f64; 3]; 3]) -> String {
    let rows: Vec<String> = p
        .iter()
        .map(|r| format!("[{}, {}, {}]", r[0], r[1], r[2]))
        .collect();
    format!("[{}]", rows.join(", "))
}

/// Writes a config file in a fresh temp folder; its path.
pub fn write_config(name: &str, body: &str) -> String {
    let dir = temp_dir(name);
    let path = dir.join("cell.toml");
    let mut f = std::fs::File::create(&path).unwrap();
    f.write_all(body.as_bytes()).unwrap();
    path.to_string_lossy().into_owned()
}

/// The identified value of `name` in a result, and its sigma.
pub fn parameter(result: &Value, name: &str) -> (f64, f64) {
    let p = result["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in {result}"));
    (
        p["identified"].as_f64().unwrap(),
        p["sigma"].as_f64().unwrap(),
    )
}

/// How many of its own sigmas an identified parameter may be from the
/// truth in one end-to-end run. The σ's coverage is the experiment's
/// figure (`cabletwin experiment calibration --seeds 10`: 98.9 % within
/// 3 σ, the worst of 3600 parameters 4.6 σ); here it only has to hold a
/// reported σ from being far too small, the failure a σ that holds is for.
pub const SIGMAS: f64 = 5.0;

/// The geometry's bound in one end-to-end run, m: 2.5× the 20 µm target.
/// The target is a distribution's figure, met over the experiment's 240
/// runs and 20 through the API (docs/results.md); one run of a server at
/// `--speed 10` is a single draw of its tail (20.2 µm once on a busy
/// machine), so the test holds it to its σ ([`SIGMAS`]) and to this.
pub const GEOMETRY_BOUND_M: f64 = 50e-6;

/// Asserts that the identified `name` is within `bound` of `truth` and
/// within [`SIGMAS`] of its sigma, and that the sigma is positive and
/// below `sigma_max`.
pub fn assert_identified(result: &Value, name: &str, truth: f64, bound: f64, sigma_max: f64) {
    let (v, sigma) = parameter(result, name);
    let e = (v - truth).abs();
    assert!(
        sigma > 0.0 && sigma < sigma_max,
        "{name}: sigma {sigma} (at most {sigma_max})\n{result}"
    );
    assert!(
        e < bound,
        "{name}: {v} against {truth}, {e} off (bound {bound})\n{result}"
    );
    assert!(
        e <= SIGMAS * sigma,
        "{name}: {v} against {truth}, {:.1} of its sigma {sigma}\n{result}",
        e / sigma
    );
}

/// The identified value of `name` in a result.
pub fn identified(result: &Value, name: &str) -> f64 {
    parameter(result, name).0
}

pub async fn finished(s: &Server, id: u64, within: Duration) -> Value {
    let until = std::time::Instant::now() + within;
    loop {
        let (status, c) = s.get(&format!("/api/calibration/{id}?wait=10")).await;
        assert_eq!(status, 200, "{c}");
        if c["status"] != "running" || std::time::Instant::now() > until {
            return c;
        }
    }
}

/// At rest after a calibration: the model's fidelity settles within a
/// few seconds.
pub async fn consistent_soon(s: &Server) -> Value {
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["model_residual"]["consistent"] == true
    })
    .await
}
