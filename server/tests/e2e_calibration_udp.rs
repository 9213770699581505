//! End-to-end: a cell calibrated over the hardware protocol: `cabletwin
//! emulate` simulates the true cell, `serve` has the drawing's model.

use std::time::Duration;

use cabletwin_e2e::{start_emulator_realtime, start_server_realtime};
use serde_json::json;

mod calibration_common;
use calibration_common::*;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

// The server runs in its real-time mode, as it would drive hardware, and
// the emulator keeps its time as hardware does: with `--no-spin` and a
// plant thread at normal priority, on a busy 2-core machine the loop
// missed tens of periods a second, the emulated plant fell behind real
// time, and a pose never came to rest (docs/calibration.md).
#[tokio::test]
async fn a_cell_is_calibrated_over_udp() {
    // The emulator simulates the true cell: the drawing's pulleys and
    // encoders whose zeros are off; the server's model has neither right.
    // A millimetre: over the real-time link, on this test's 2-core machine
    // with its deadline misses, a model further off can keep the pendulum
    // from coming to rest at a pose (the estimate's false tilt, damped
    // against); docs/calibration.md.
    let truth = write_config(
        "calibration-udp-plant",
        "[plant]\ncable_offsets = [0.001, -0.0005, 0.0008]\n",
    );
    let model = write_config(
        "calibration-udp-model",
        &format!("pulleys = {}\n", toml_pulleys(&moved(1e-3))),
    );
    // The emulated cell keeps its time as hardware would (its thread on
    // CPU 0 under SCHED_FIFO), the server's control thread on the last CPU.
    let mut emu = start_emulator_realtime(BIN, "127.0.0.1:0", &["--config", &truth]);
    let udp = emu.addr.clone();
    let s = start_server_realtime(
        BIN,
        &["--config", &model, "--plant", &format!("udp://{udp}")],
    )
    .await;
    s.wait_for("/api/state", Duration::from_secs(20), |v| {
        v["time"].as_f64().unwrap() > 1.0
    })
    .await;
    let (_, c) = s.get("/api/config").await;
    assert!(c["plant"].is_null(), "no simulated truth over UDP: {c}");
    // Every parameter: the three free swings, then the 16 poses, in real
    // time (about 66 s).
    let (status, c) = s.post("/api/calibration", &json!({})).await;
    assert_eq!(status, 201, "{c}");
    let id = c["id"].as_u64().unwrap();
    let c = finished(&s, id, Duration::from_secs(400)).await;
    let r = &c["result"];
    // Each parameter against the truth, for the log (`--nocapture`).
    let truth_of = |name: &str| -> f64 {
        let offsets = [0.001, -0.0005, 0.0008];
        let at = |k: usize| name.as_bytes()[k] - b'0';
        match name {
            "l" => 0.3,
            "m1" => 0.5,
            "m2" => 0.2,
            _ if name.starts_with("pulleys") => {
                builtin_pulleys()[usize::from(at(8))][usize::from(at(11))]
            }
            _ => offsets[usize::from(at(14))],
        }
    };
    for p in r["parameters"].as_array().into_iter().flatten() {
        let name = p["name"].as_str().unwrap_or("?");
        let (id, sigma) = parameter(r, name);
        let unit = if name.starts_with('m') { 1e3 } else { 1e6 };
        eprintln!(
            "{name}: error {:+.2}, sigma {:.2} ({})",
            (id - truth_of(name)) * unit,
            sigma * unit,
            if unit > 1e4 { "µm" } else { "g" }
        );
    }
    eprintln!(
        "duration {} s simulated, residual after {}",
        r["duration_s"], r["residual_rms_after"]
    );
    assert_eq!(c["status"], "succeeded", "{c}");
    // Every parameter near the truth and within its own sigma
    // (calibration_common::SIGMAS; the targets are the experiment's).
    for p in r["parameters"].as_array().into_iter().flatten() {
        let name = p["name"].as_str().unwrap_or("?");
        let (bound, sigma_max) = match name {
            "l" => (50e-6, 50e-6),
            // The masses within 1 %: fitted on the plant's own periods
            // they came out within 0.11 % in three runs by hand (before,
            // on the loop's, up to 1.3 % and 3.2 %; docs/calibration.md).
            "m1" | "m2" => (0.01 * truth_of(name), 0.01 * truth_of(name)),
            _ => (GEOMETRY_BOUND_M, 20e-6),
        };
        assert_identified(r, name, truth_of(name), bound, sigma_max);
    }
    assert_eq!(
        r["parameters"].as_array().map(Vec::len),
        Some(15),
        "every parameter: {r}"
    );
    let (status, m) = s
        .post(&format!("/api/calibration/{id}/apply"), &json!({}))
        .await;
    assert_eq!(status, 200, "{m}");
    let st = consistent_soon(&s).await;
    assert_eq!(st["model_residual"]["consistent"], true, "{st}");
    emu.kill();
}
