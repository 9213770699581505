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

/// The identified value of `name` in a result.
pub fn identified(result: &Value, name: &str) -> f64 {
    parameter(result, name).0
}

pub fn worst_pulley_error(result: &Value, truth: &[[f64; 3]; 3]) -> f64 {
    let mut worst: f64 = 0.0;
    for (i, row) in truth.iter().enumerate() {
        for (k, t) in row.iter().enumerate() {
            worst = worst.max((identified(result, &format!("pulleys[{i}][{k}]")) - t).abs());
        }
    }
    worst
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
