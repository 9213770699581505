//! End-to-end: `POST /api/goals/preview` through the real binary: it
//! predicts the run that follows, moves and queues nothing, answers bad
//! bodies as the real calls do, and works over the WebSocket.

use cabletwin_e2e::{call, connect, dist, start_server, vec3, Server};
use serde_json::{json, Value};

use crate::BIN;

fn col3(v: &Value) -> Vec<[f64; 3]> {
    v.as_array().unwrap().iter().map(vec3).collect()
}

/// Within 20 %, or `floor` where the figures are small.
fn agrees(predicted: f64, actual: f64, floor: f64) -> bool {
    (predicted - actual).abs() <= (0.2 * actual.abs()).max(floor)
}

async fn goal_count(s: &Server) -> usize {
    s.get("/api/goals").await.1.as_array().unwrap().len()
}

/// The preview of a move, then the move itself: the tracking error, the
/// swing and the force envelope the preview predicted are those of the run
/// (from the plant's truth in the telemetry), and previewing queued
/// nothing and moved nothing.
#[tokio::test]
async fn the_preview_predicts_the_move_that_follows_and_changes_nothing() {
    let s = start_server(BIN, &["--speed", "10"]).await;
    let before = s.state().await;
    let start = vec3(&before["reference"]);
    let target = [start[0] + 0.2, start[1], start[2]];
    let goal = json!({"target": target, "duration": 3.0});
    let (status, p) = s.post("/api/goals/preview", &goal).await;
    assert_eq!(status, 200, "{p}");
    assert_eq!(p["feasible"], true, "{p}");
    assert_eq!(p["outcome"], "succeeded", "{p}");
    assert_eq!(p["from"], "now");
    assert_eq!(p["sensing"], "noisy", "the loop's sensors by default");
    assert!((p["planned_duration"].as_f64().unwrap() - 3.0).abs() < 1e-9);
    assert!(p["compute_ms"].as_f64().unwrap() > 0.0);
    let samples = &p["samples"];
    let n = samples["time"].as_array().unwrap().len();
    for k in ["reference", "reflector", "cable_forces", "pendulum"] {
        assert_eq!(samples[k].as_array().unwrap().len(), n, "{k}");
    }
    let ends = col3(&samples["reflector"]);
    assert!(
        dist(*ends.last().unwrap(), target) < 2e-4,
        "ends at the target"
    );
    // The quick preview: sensed exactly (the move ends well within its
    // tolerances), its figures checked against the run's below too.
    let mut quick_goal = goal.clone();
    quick_goal["sensing"] = json!("exact");
    let (status, quick) = s.post("/api/goals/preview", &quick_goal).await;
    assert_eq!(status, 200, "{quick}");
    assert_eq!(
        (&quick["outcome"], &quick["sensing"]),
        (&json!("succeeded"), &json!("exact")),
        "{quick}"
    );
    // Nothing queued, nothing moved.
    assert_eq!(goal_count(&s).await, 0);
    let after = s.state().await;
    assert_eq!(after["reference"], before["reference"]);
    assert_eq!(after["mode"], "holding");

    let g = s.submit(&goal).await;
    let id = g["id"].as_u64().unwrap();
    let (_, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let (t0, t1) = (
        done["started"].as_f64().unwrap(),
        done["finished"].as_f64().unwrap(),
    );
    let (_, tel) = s.get("/api/telemetry?seconds=30").await;
    let time: Vec<f64> = tel["time"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    let (reference, reflector, cp, forces) = (
        col3(&tel["reference"]),
        col3(&tel["reflector_true"]),
        col3(&tel["connection_point_true"]),
        col3(&tel["cable_forces"]),
    );
    let (mut track, mut swing, mut fmin, mut fmax) = (0f64, 0f64, f64::MAX, f64::MIN);
    for i in (0..time.len()).filter(|&i| time[i] >= t0 && time[i] <= t1 + 1.0) {
        if time[i] <= t1 {
            track = track.max(dist(reference[i], reflector[i]));
        }
        let rod = [0, 1, 2].map(|k| reflector[i][k] - cp[i][k]);
        let horizontal = rod[0].hypot(rod[1]);
        swing = swing.max(horizontal.atan2(-rod[2]));
        for f in forces[i] {
            fmin = fmin.min(f);
            fmax = fmax.max(f);
        }
    }
    for p in [&p, &quick] {
        let pf = |k: &str| p[k].as_f64().unwrap();
        assert!(
            agrees(pf("max_tracking_error_m"), track, 50e-6),
            "tracking: preview {} run {track}",
            pf("max_tracking_error_m")
        );
        assert!(
            agrees(pf("max_swing_rad"), swing, 0.2e-3),
            "swing: preview {} run {swing}",
            pf("max_swing_rad")
        );
        assert!(
            agrees(pf("min_cable_force_n"), fmin, 0.5),
            "F min: preview {} run {fmin}",
            pf("min_cable_force_n")
        );
        assert!(
            agrees(pf("max_cable_force_n"), fmax, 0.5),
            "F max: preview {} run {fmax}",
            pf("max_cable_force_n")
        );
    }
}

/// Bad bodies as the real calls answer them, refusals as `feasible: false`,
/// and none of it queues anything or changes the gains.
#[tokio::test]
async fn bad_previews_are_answered_as_the_real_calls_and_change_nothing() {
    let s = start_server(BIN, &["--speed", "10"]).await;
    let gains = s.get("/api/gains").await.1;
    let here = vec3(&s.state().await["reference"]);
    let near = [here[0] + 0.1, here[1], here[2]];
    for (body, status, code) in [
        (json!({"target": near, "bogus": 1}), 400, "invalid_body"),
        (json!([1, 2]), 400, "invalid_body"),
        (
            json!({"target": near, "waypoints": [{"target": near}]}),
            422,
            "invalid_goal",
        ),
        (
            json!({"target": near, "duration": -1.0}),
            422,
            "invalid_goal",
        ),
        (
            json!({"target": near, "payload": "nope"}),
            422,
            "unknown_payload",
        ),
        (json!({"target": near, "payload": 3}), 400, "invalid_body"),
        (
            json!({"target": near, "mass": -1.0}),
            422,
            "invalid_preview",
        ),
        (
            json!({"target": near, "mass": 0.1, "payload": "a"}),
            422,
            "invalid_preview",
        ),
        (
            json!({"waypoints": [{"target": near, "action": "grip"}], "mass": 0.1}),
            422,
            "invalid_preview",
        ),
        (json!({"target": near, "gains": 5}), 400, "invalid_body"),
        (
            json!({"target": near, "sensing": "fast"}),
            422,
            "invalid_preview",
        ),
        (json!({"target": near, "sensing": 1}), 400, "invalid_body"),
        (
            json!({"target": near, "gains": {"nope": 1}}),
            400,
            "invalid_body",
        ),
    ] {
        let (st, v) = s.post("/api/goals/preview", &body).await;
        assert_eq!(st, status, "{body} -> {v}");
        assert_eq!(v["error"], code, "{body} -> {v}");
    }
    // The planner's and the design's refusals: 200, not feasible, the reason.
    let (st, v) = s
        .post(
            "/api/goals/preview",
            &json!({"target": [2.0, 0.0, here[2]]}),
        )
        .await;
    assert_eq!(st, 200);
    assert_eq!(v["feasible"], false, "{v}");
    assert!(v["reason"].as_str().unwrap().contains("workspace"), "{v}");
    assert!(v.get("samples").is_none());
    let mut q = gains["damping"]["q"].clone();
    q[0] = json!(-1.0);
    let (st, v) = s
        .post(
            "/api/goals/preview",
            &json!({"target": near, "gains": {"damping": {"q": q}}}),
        )
        .await;
    assert_eq!(st, 200);
    assert_eq!(v["feasible"], false, "{v}");
    assert_eq!(v["field"], "damping.q[0]", "{v}");
    // Candidate gains of another controller and a payload carried: run, and
    // the heavier reflector needs more force.
    let flat = json!({"controller": "flat"});
    let (_, light) = s
        .post(
            "/api/goals/preview",
            &json!({"target": near, "gains": flat}),
        )
        .await;
    let (_, heavy) = s
        .post(
            "/api/goals/preview",
            &json!({"target": near, "payload": "c", "gains": flat}),
        )
        .await;
    assert_eq!(heavy["feasible"], true, "{}", heavy["reason"]);
    assert_eq!(
        (&heavy["controller"], &light["controller"]),
        (&flat["controller"], &flat["controller"])
    );
    assert!(heavy["carried_kg"].as_f64().unwrap() > 0.3);
    let (fh, fl) = (
        heavy["max_cable_force_n"].as_f64().unwrap(),
        light["max_cable_force_n"].as_f64().unwrap(),
    );
    assert!(fh > fl + 1.0, "carrying c: {fh} N, without: {fl} N");
    assert_eq!(goal_count(&s).await, 0);
    assert_eq!(s.get("/api/gains").await.1, gains);
    assert_eq!(s.state().await["payload"], Value::Null);
}

/// With a goal still open the preview starts where it ends; the WebSocket
/// op answers as REST does.
#[tokio::test]
async fn a_preview_behind_an_open_goal_starts_where_it_ends_and_the_websocket_previews_too() {
    let s = start_server(BIN, &["--speed", "1"]).await;
    let here = vec3(&s.state().await["reference"]);
    let there = [here[0] + 0.1, here[1], here[2]];
    let (st, g) = s
        .post("/api/goals", &json!({"target": there, "duration": 20.0}))
        .await;
    assert_eq!(st, 201, "{g}");
    let back = json!({"target": here, "duration": 2.0});
    let (st, p) = s.post("/api/goals/preview", &back).await;
    assert_eq!(st, 200, "{p}");
    assert_eq!(p["from"], "queue_end", "{p}");
    let first = vec3(&p["samples"]["reference"][0]);
    assert!(dist(first, there) < 1e-9, "starts at {first:?}");
    assert_eq!(goal_count(&s).await, 1);

    let mut ws = connect(&s.ws_url("")).await;
    let mut cmd = back.clone();
    cmd["op"] = json!("preview");
    cmd["seq"] = json!(7);
    let reply = call(&mut ws, cmd).await;
    assert_eq!(reply["status"], 200, "{reply}");
    assert_eq!(reply["body"]["feasible"], true);
    assert_eq!(reply["body"]["from"], "queue_end");
    assert_eq!(
        reply["body"]["planned_duration"], p["planned_duration"],
        "the same preview"
    );
}
