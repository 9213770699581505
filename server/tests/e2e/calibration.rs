//! End-to-end: a cell that differs from its model is calibrated through the
//! API on the in-process plant and the result applied; a calibration is
//! canceled. Over UDP: `e2e_calibration_udp.rs` (its own binary, so the
//! real-time run does not share the machine with these).

use std::time::Duration;

use cabletwin_e2e::{start_server, vec3};
use serde_json::{json, Value};

use crate::calibration_common::*;

use crate::BIN;

/// The plant's encoders' zeros, m.
const ZEROS: [f64; 3] = [4e-3, -2e-3, 3e-3];

#[tokio::test]
async fn a_cell_off_its_drawing_is_calibrated_through_the_api_and_applied() {
    // The plant is the drawing's robot with its encoders' zeros off; the
    // model's pulleys are 3 mm off, its rod 2 % long, its masses 15 % off
    // (the calibration experiment's `all` case, configs/off-drawing.toml).
    let cfg = write_config(
        "calibration-sim",
        &format!(
            "pulleys = {}\nl = 0.306\nm1 = 0.575\nm2 = 0.17\n[plant]\npulleys = {}\n\
             cable_offsets = [{}, {}, {}]\nl = 0.3\nm1 = 0.5\nm2 = 0.2\n",
            toml_pulleys(&moved(3e-3)),
            toml_pulleys(&builtin_pulleys()),
            ZEROS[0],
            ZEROS[1],
            ZEROS[2]
        ),
    );
    let s = start_server(BIN, &["--config", &cfg, "--speed", "10"]).await;
    let (_, c) = s.get("/api/config").await;
    assert!(
        c["plant"].is_object(),
        "the simulated plant's truth shows: {c}"
    );
    let st = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap() > 3.0
        })
        .await;
    assert_eq!(
        st["model_residual"]["consistent"], false,
        "3 mm off is flagged: {st}"
    );

    // Bad requests name the field and start nothing.
    for (body, field) in [
        (json!({"poses": 3}), "poses"),
        (json!({"poses": 101}), "poses"),
        (json!({"parameters": []}), "parameters"),
        (json!({"parameters": ["pulleys", "lengths"]}), "parameters"),
        (
            json!({"region": {"min": [5.0, 5.0, 0.1], "max": [6.0, 6.0, 0.5]}}),
            "region",
        ),
    ] {
        let (status, e) = s.post("/api/calibration", &body).await;
        assert_eq!(status, 422, "{body}: {e}");
        assert!(
            e["message"]
                .as_str()
                .unwrap()
                .contains(&format!("`{field}`")),
            "{body}: {e}"
        );
    }
    let (status, e) = s.post("/api/calibration", &json!({"posez": 8})).await;
    assert_eq!(status, 400, "unknown field: {e}");
    let (_, list) = s.get("/api/calibration").await;
    assert_eq!(list, json!([]), "nothing started");

    // Every parameter: the statics, and the swings for the rod and the
    // masses (the server's samples, as the goals thread taps them).
    let (status, c) = s.post("/api/calibration", &json!({})).await;
    assert_eq!(status, 201, "{c}");
    assert_eq!(c["status"], "running", "{c}");
    assert_eq!(c["poses"], 16);
    assert_eq!(c["step"], "swing", "the swings come first: {c}");
    let id = c["id"].as_u64().unwrap();

    // While it runs: goals, gains and a second calibration are refused.
    let here = vec3(&st["reflector"]);
    let (status, e) = s
        .post(
            "/api/goals",
            &json!({"target": [here[0] + 0.05, here[1], here[2]]}),
        )
        .await;
    assert_eq!(
        (status, e["error"].as_str()),
        (409, Some("calibrating")),
        "{e}"
    );
    let (status, e) = s.patch("/api/gains", &json!({"integral": 0.5})).await;
    assert_eq!(
        (status, e["error"].as_str()),
        (409, Some("calibrating")),
        "{e}"
    );
    let (status, e) = s.post("/api/calibration", &json!({})).await;
    assert_eq!(
        (status, e["error"].as_str()),
        (409, Some("calibrating")),
        "{e}"
    );
    let (status, e) = s
        .post(&format!("/api/calibration/{id}/apply"), &json!({}))
        .await;
    assert_eq!(status, 409, "apply while running: {e}");
    let st = s.state().await;
    assert_eq!(
        st["active_goal"],
        Value::Null,
        "a calibration is not a goal: {st}"
    );

    let c = finished(&s, id, Duration::from_secs(120)).await;
    assert_eq!(c["status"], "succeeded", "{c}");
    let r = &c["result"];
    // Every parameter near the truth and within its own sigma
    // (calibration_common::SIGMAS); the targets (the pulleys and the zeros
    // within 20 µm, the rod within 50 µm, the masses within 1 %) are the
    // experiment's and the repeatability's figures over many runs.
    for (i, row) in builtin_pulleys().iter().enumerate() {
        for (k, t) in row.iter().enumerate() {
            let name = format!("pulleys[{i}][{k}]");
            assert_identified(r, &name, *t, GEOMETRY_BOUND_M, 20e-6);
        }
    }
    for (i, t) in ZEROS.iter().enumerate() {
        let name = format!("cable_offsets[{i}]");
        assert_identified(r, &name, *t, GEOMETRY_BOUND_M, 20e-6);
    }
    let params = r["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 15, "every parameter: {r}");
    for (name, truth, tol) in [("l", 0.3, 50e-6), ("m1", 0.5, 5e-3), ("m2", 0.2, 2e-3)] {
        assert_identified(r, name, truth, tol, tol);
    }
    assert!(
        r["residual_rms_after"]["cables_m"].as_f64().unwrap()
            < r["residual_rms_before"]["cables_m"].as_f64().unwrap(),
        "{r}"
    );
    assert_eq!(c["pose"], 16, "{c}");
    assert!(c["applied"].is_null());
    // Cancel a finished one: 409; an unknown id: 404.
    let (status, _) = s.delete(&format!("/api/calibration/{id}")).await;
    assert_eq!(status, 409);
    let (status, _) = s.delete("/api/calibration/999").await;
    assert_eq!(status, 404);

    let (status, model) = s
        .post(&format!("/api/calibration/{id}/apply"), &json!({}))
        .await;
    assert_eq!(status, 200, "{model}");
    // The model applied is the result's.
    let p = &model["pulleys"];
    for i in 0..3 {
        for k in 0..3 {
            let id = identified(r, &format!("pulleys[{i}][{k}]"));
            assert!((p[i][k].as_f64().unwrap() - id).abs() < 1e-12, "{model}");
        }
    }
    let (_, again) = s.get("/api/config").await;
    assert_eq!(
        again["pulleys"], model["pulleys"],
        "GET /api/config shows the new model"
    );
    let (status, e) = s
        .post(&format!("/api/calibration/{id}/apply"), &json!({}))
        .await;
    assert_eq!(
        (status, e["error"].as_str()),
        (409, Some("calibration_applied")),
        "{e}"
    );
    let (_, c) = s.get(&format!("/api/calibration/{id}")).await;
    assert!(c["applied"].is_number(), "{c}");
    // Kept as a config file, the model comes back at the next start.
    let kept = s
        .http
        .get(format!("{}/api/config.toml", s.base))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let path = write_config("calibration-kept", &kept);
    let next = start_server(BIN, &["--config", &path]).await;
    let (_, back) = next.get("/api/config").await;
    assert_eq!(back["pulleys"], model["pulleys"], "{kept}");
    assert_eq!(
        back["plant"], model["plant"],
        "the same simulated cell: {kept}"
    );
    drop(next);

    // The twin agrees with the cell now, and a goal runs.
    let st = consistent_soon(&s).await;
    assert_eq!(st["model_residual"]["consistent"], true, "{st}");
    let here = vec3(&st["reflector"]);
    // The calibration ends at its last pose, which may be at the region's
    // edge: the goal goes back towards the middle.
    let dx = if here[0] > 0.0 { -0.17 } else { 0.17 };
    let g = s
        .submit(&json!({"target": [here[0] + dx, here[1], here[2]], "duration": 2.0}))
        .await;
    let gid = g["id"].as_u64().unwrap();
    let g = s
        .wait_for(&format!("/api/goals/{gid}"), Duration::from_secs(60), |g| {
            g["status"] != "queued" && g["status"] != "active"
        })
        .await;
    assert_eq!(g["status"], "succeeded", "{g}");
}

#[tokio::test]
async fn a_calibration_is_canceled_and_the_robot_comes_to_rest() {
    let s = start_server(BIN, &["--speed", "10"]).await;
    let start = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap() > 1.0
        })
        .await;
    let (status, c) = s
        .post(
            "/api/calibration",
            &json!({"poses": 6, "parameters": ["pulleys"]}),
        )
        .await;
    assert_eq!(status, 201, "{c}");
    let id = c["id"].as_u64().unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (status, c) = s.delete(&format!("/api/calibration/{id}")).await;
    assert_eq!(status, 200, "{c}");
    assert_eq!(c["status"], "canceled", "{c}");
    let st = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["mode"] == "holding"
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    let (status, e) = s
        .post(&format!("/api/calibration/{id}/apply"), &json!({}))
        .await;
    assert_eq!(
        (status, e["error"].as_str()),
        (409, Some("calibration_finished")),
        "{e}"
    );
    // Goals run again: back to where it started.
    s.submit(&json!({"target": start["reflector"]})).await;
}
