//! End-to-end pick-and-place over REST: the built-in cell of the real
//! binary (simulated plant, `--speed` 20).

use std::time::Duration;

use cabletwin_e2e::{dist, payload, start_server, vec3, Server};
use serde_json::{json, Value};

use crate::BIN;

async fn long_poll(s: &Server, id: u64) -> Value {
    for _ in 0..6 {
        let (status, g) = s.get(&format!("/api/goals/{id}?wait=20")).await;
        assert_eq!(status, 200, "{g}");
        if ["succeeded", "aborted", "canceled"].contains(&g["status"].as_str().unwrap_or("")) {
            return g;
        }
    }
    panic!("goal {id} did not finish");
}

#[tokio::test]
async fn a_payload_is_gripped_carried_and_set_down_where_the_goal_put_it() {
    let s = start_server(BIN, &["--speed", "20"]).await;
    let (status, cell) = s.get("/api/payloads").await;
    assert_eq!(status, 200, "{cell}");
    assert_eq!(cell.as_array().map(Vec::len), Some(3), "{cell}");
    let a = payload(&cell, "a");
    assert_eq!(a["held"], false);
    let (from, mass) = (vec3(&a["position"]), a["mass"].as_f64().unwrap());
    assert!(mass > 0.0);
    let to = [0.1, 0.25, 0.55];
    let g = s
        .submit(&json!({"waypoints": [
            {"target": from, "action": "grip"},
            {"target": to, "action": "release"},
            {"target": [0.0, 0.0, 0.7]},
        ]}))
        .await;
    assert_eq!(g["placements"], json!([]));
    let id = g["id"].as_u64().unwrap();
    // While carried: the state names it, and it is where the reflector is.
    let held = s
        .wait_for("/api/state", Duration::from_secs(60), |st| {
            st["payload"] == "a"
        })
        .await;
    assert_eq!(held["payload"], "a", "never held: {held}");
    // Read between two states: the held payload is where the (estimated)
    // reflector was in between, on its path from the pad to `to`.
    let (_, before) = s.get("/api/state").await;
    let (_, cell) = s.get("/api/payloads").await;
    let (_, after) = s.get("/api/state").await;
    let a = payload(&cell, "a");
    assert_eq!(a["held"], true, "{cell}");
    let (r0, r1, at) = (
        vec3(&before["reflector"]),
        vec3(&after["reflector"]),
        vec3(&a["position"]),
    );
    let gap = dist(at, r0).min(dist(at, r1));
    assert!(
        gap < 1e-3 || dist(at, r0) + dist(at, r1) < dist(r0, r1) + 1e-3,
        "payload at {at:?}, reflector from {r0:?} to {r1:?}"
    );
    let done = long_poll(&s, id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let placements = done["placements"].as_array().expect("placements");
    assert_eq!(placements.len(), 1, "{done}");
    let p = &placements[0];
    assert_eq!(p["name"], "a");
    assert_eq!(vec3(&p["target"]), to);
    let err = p["error"].as_f64().unwrap();
    assert!(err < 1e-3, "set down {err} m off: {p}");
    assert!((dist(vec3(&p["position"]), to) - err).abs() < 1e-12);
    // Released settled (within a few times the default swing tolerance, 0.2 mrad).
    let swing = p["release_swing_rad"].as_f64().expect("release_swing_rad");
    assert!(
        (0.0..1e-3).contains(&swing),
        "released swinging {swing} rad: {p}"
    );
    // It rests there now; nothing is held.
    let (_, cell) = s.get("/api/payloads").await;
    let a = payload(&cell, "a");
    assert_eq!(a["held"], false);
    assert_eq!(vec3(&a["position"]), vec3(&p["position"]));
    assert!(s.state().await["payload"].is_null());
}

#[tokio::test]
async fn a_grip_with_nothing_in_reach_and_a_release_with_nothing_held_abort_with_the_reason() {
    let s = start_server(BIN, &["--speed", "20"]).await;
    for (action, reason) in [("grip", "nothing_to_grip"), ("release", "nothing_held")] {
        let g = s
            .submit(&json!({"waypoints": [{"target": [0.05, 0.0, 0.65], "action": action}]}))
            .await;
        let done = long_poll(&s, g["id"].as_u64().unwrap()).await;
        assert_eq!(done["status"], "aborted", "{done}");
        assert_eq!(done["reason"], reason, "{done}");
        // The robot holds where it is: at the leg's end.
        let st = s.state().await;
        assert_eq!(st["mode"], "holding", "{st}");
        assert!(
            dist(vec3(&st["reference"]), [0.05, 0.0, 0.65]) < 1e-6,
            "{st}"
        );
    }
    // An unknown action is a 400 naming it, and nothing is queued.
    let (status, e) = s
        .post(
            "/api/goals",
            &json!({"waypoints": [{"target": [0.05, 0.0, 0.65], "action": "throw"}]}),
        )
        .await;
    assert_eq!(status, 400, "{e}");
    assert!(e["message"].as_str().unwrap().contains("throw"), "{e}");
    let (_, all) = s.get("/api/goals").await;
    assert_eq!(all.as_array().map(Vec::len), Some(2), "{all}");
}

/// The controller a goal was planned for cannot be switched while any goal
/// is open: queued, and at every stage and phase of a pick and place that
/// runs (following, settling, after the grip, after the release), the
/// switch is refused with 409 `goal_open` naming the goal, and the goals
/// run on undisturbed. Once none is open it is accepted.
#[tokio::test]
async fn a_controller_switch_is_refused_at_every_stage_of_an_open_goal() {
    let s = start_server(BIN, &["--speed", "4"]).await;
    let (_, cell) = s.get("/api/payloads").await;
    let pad = vec3(&payload(&cell, "a")["position"]);
    let spot = [0.1, 0.25, 0.55];
    let g1 = s
        .submit(&json!({"waypoints": [
            {"target": pad, "action": "grip"},
            {"target": spot, "action": "release"},
            {"target": [0.0, 0.0, 0.7]},
        ]}))
        .await;
    assert_eq!(g1["stages"], 3, "{g1}");
    let g2 = s.submit(&json!({"target": [0.05, 0.05, 0.7]})).await;
    assert_eq!(g2["status"], "queued");
    let mut seen = std::collections::BTreeSet::new();
    let mut switched_after = false;
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    loop {
        let (_, goals) = s.get("/api/goals").await;
        let open: Vec<&Value> = goals
            .as_array()
            .unwrap()
            .iter()
            .filter(|g| ["queued", "active", "canceling"].contains(&g["status"].as_str().unwrap()))
            .collect();
        let Some(first) = open.first() else {
            break;
        };
        let (status, e) = s.patch("/api/gains", &json!({"controller": "el"})).await;
        if status == 200 {
            // The last goal ended between the look and the switch: taken,
            // as it must be with no goal open.
            let (_, g) = s.get(&format!("/api/goals/{}", first["id"])).await;
            assert!(
                ["succeeded", "canceled", "aborted"].contains(&g["status"].as_str().unwrap()),
                "a switch with goal {} still open was taken: {g}",
                first["id"]
            );
            switched_after = true;
            break;
        }
        assert_eq!(status, 409, "a switch with goal {} open: {e}", first["id"]);
        assert_eq!(e["error"], "goal_open", "{e}");
        let msg = e["message"].as_str().unwrap();
        assert!(
            msg.contains("`controller`") && msg.contains("is open"),
            "{msg}"
        );
        for g in &open {
            seen.insert(format!(
                "{} {} {} {}",
                g["id"], g["status"], g["stage"], g["phase"]
            ));
        }
        assert!(
            std::time::Instant::now() < deadline,
            "goals never ended: {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let (_, g) = s.get("/api/gains").await;
    let want = if switched_after { "el" } else { "el_lqr" };
    assert_eq!(
        g["controller"], want,
        "the controller in use stayed while a goal was open"
    );
    for want in [
        "2 \"queued\" null null",
        "1 \"active\" 0 \"following\"",
        "1 \"active\" 0 \"settling\"",
        "1 \"active\" 1 \"following\"",
        "1 \"active\" 1 \"settling\"",
        "1 \"active\" 2 \"following\"",
        "1 \"active\" 2 \"settling\"",
        "2 \"active\" 0 \"following\"",
        "2 \"active\" 0 \"settling\"",
    ] {
        assert!(seen.contains(want), "never tried at {want}: {seen:?}");
    }
    for id in [1, 2] {
        let (_, g) = s.get(&format!("/api/goals/{id}")).await;
        assert_eq!(g["status"], "succeeded", "{g}");
    }
    let (_, g1) = s.get("/api/goals/1").await;
    assert!(
        g1["placements"][0]["error"].as_f64().unwrap() < 1e-3,
        "{g1}"
    );
    // Nothing open: the switch is taken, and back.
    let (status, g) = s.patch("/api/gains", &json!({"controller": "el"})).await;
    assert_eq!((status, &g["controller"]), (200, &json!("el")), "{g}");
    let (status, _) = s
        .patch("/api/gains", &json!({"controller": "el_lqr"}))
        .await;
    assert_eq!(status, 200);
}
