//! End-to-end: the control thread's supervision (issue 33, deliverable 3).
//! The loop's failures are made on purpose through the hidden test hook
//! (`serve --debug-hooks`, `POST /api/debug/loop`): a panic, a stall, a
//! non-finite command. Each puts the server in `fault` with its reason on
//! `/api/health` (503), in the state and in the audit.

use std::time::Duration;

use cabletwin_e2e::{start_server, Server};
use serde_json::{json, Value};

use crate::BIN;

/// The audit's `FAULT` records (the goals thread writes them, never waited on).
async fn fault_records(s: &Server) -> Vec<Value> {
    let until = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let (status, a) = s.get("/api/audit?limit=1000").await;
        assert_eq!(status, 200, "{a}");
        let faults: Vec<Value> = a
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["method"] == "FAULT")
            .cloned()
            .collect();
        if !faults.is_empty() || std::time::Instant::now() > until {
            return faults;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Starts a move, triggers `hook` while it runs, and checks what the
/// operator is told: /api/health 503 naming `named`, the state in fault
/// with the same reason, the goal aborted, the audit's record.
async fn told(s: &Server, hook: Value, named: &str) -> Value {
    let g = s
        .submit(&json!({"target": [0.1, 0.0, 0.7], "duration": 2.0}))
        .await;
    s.wait_for("/api/state", Duration::from_secs(10), |v| {
        v["mode"] == "moving"
    })
    .await;
    let (status, r) = s.post("/api/debug/loop", &hook).await;
    assert_eq!(status, 202, "{r}");
    // A panic is seen as a stall first, while the thread unwinds.
    let h = s
        .wait_for("/api/health", Duration::from_secs(10), |v| {
            v["reason"].as_str().unwrap_or("").contains(named)
        })
        .await;
    assert_eq!(h["status"], "fault", "{h}");
    let (code, h2) = s.get("/api/health").await;
    assert_eq!(code, 503, "{h2}");
    assert!(
        h["reason"].as_str().unwrap_or("").contains(named),
        "health names {named}: {h}"
    );
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["mode"] == "fault"
        })
        .await;
    assert_eq!(st["mode"], "fault", "{st}");
    assert!(
        st["fault_reason"].as_str().unwrap_or("").contains(named),
        "the state names {named}: {st}"
    );
    let id = g["id"].as_u64().unwrap();
    let g = s
        .wait_for(&format!("/api/goals/{id}"), Duration::from_secs(5), |v| {
            v["status"] == "aborted"
        })
        .await;
    assert_eq!(g["status"], "aborted", "{g}");
    let faults = fault_records(s).await;
    assert!(
        faults
            .iter()
            .any(|r| r["status"] == 503 && r["summary"].as_str().unwrap_or("").contains(named)),
        "the audit names {named}: {faults:?}"
    );
    st
}

#[tokio::test]
async fn the_loops_panic_is_a_fault_for_good_on_health_state_and_audit() {
    let s = start_server(BIN, &["--debug-hooks"]).await;
    let st = told(&s, json!({"hook": "panic"}), "panicked").await;
    // No loop runs: the state stands still, recover cannot help.
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(s.state().await["time"], st["time"], "no loop runs");
    let (status, _) = s.post("/api/recover", &json!({})).await;
    assert_ne!(status, 200, "a recover cannot bring the loop back");
    assert_eq!(s.get("/api/health").await.0, 503);
}

#[tokio::test]
async fn a_stall_is_seen_while_it_lasts_and_faults_the_loop_when_it_wakes() {
    let s = start_server(BIN, &["--debug-hooks"]).await;
    // Seen from outside while the loop sleeps, then the loop's own finding.
    told(&s, json!({"hook": "stall", "seconds": 1.0}), "stalled").await;
    let (status, r) = s.post("/api/recover", &json!({})).await;
    assert_eq!(status, 200, "{r}");
    let h = s
        .wait_for("/api/health", Duration::from_secs(5), |v| {
            v["status"] == "ok"
        })
        .await;
    assert_eq!(h["reason"], Value::Null, "{h}");
    assert_eq!(s.get("/api/health").await.0, 200);
}

#[tokio::test]
async fn a_non_finite_command_is_a_fault_never_silence() {
    let s = start_server(BIN, &["--debug-hooks"]).await;
    told(&s, json!({"hook": "nan"}), "non-finite command").await;
    // The simulated drives made their safe reaction: the cell at rest.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let a = s.state().await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let b = s.state().await;
    let moved = cabletwin_e2e::dist(
        cabletwin_e2e::vec3(&a["connection_point_true"]),
        cabletwin_e2e::vec3(&b["connection_point_true"]),
    );
    assert!(
        moved < 1e-4,
        "still moving after the safe reaction: {moved} m"
    );
}

#[tokio::test]
async fn the_hooks_are_not_there_without_the_flag() {
    let s = start_server(BIN, &[]).await;
    let (status, e) = s.post("/api/debug/loop", &json!({"hook": "panic"})).await;
    assert_eq!(status, 404, "{e}");
    let s = start_server(BIN, &["--debug-hooks"]).await;
    for body in [
        json!({"hook": "dance"}),
        json!({"hook": "stall"}),
        json!({"hook": "stall", "seconds": 60}),
    ] {
        let (status, e) = s.post("/api/debug/loop", &body).await;
        assert_eq!(
            (status, e["error"].as_str()),
            (422, Some("invalid_hook")),
            "{body}: {e}"
        );
    }
    assert_eq!(s.get("/api/health").await.0, 200, "nothing changed");
}
