//! End-to-end: the real binary over HTTP (simulated plant, `--speed` 20).

use std::time::Duration;

use cabletwin_e2e::{dist, start_server, start_server_logging_to, vec3, Server};
use serde_json::{json, Value};

use crate::BIN;

async fn sim() -> Server {
    start_server(BIN, &["--speed", "20"]).await
}

async fn wait_goal(s: &Server, id: u64, wall: Duration, done: &[&str]) -> Value {
    s.wait_for(&format!("/api/goals/{id}"), wall, |g| {
        done.iter().any(|d| g["status"] == *d)
    })
    .await
}

#[tokio::test]
async fn health_answers() {
    let s = sim().await;
    let (status, v) = s.get("/api/health").await;
    assert_eq!(status, 200);
    assert_eq!(v["status"], "ok");
    assert_eq!(v["plant"], "sim");
    assert!(v["time"].as_f64().unwrap() >= 0.0);
    let (status, cfg) = s.get("/api/config").await;
    assert_eq!(status, 200);
    for f in [
        "pulleys",
        "m1",
        "m2",
        "l",
        "g",
        "force_min",
        "force_max",
        "control_rate_hz",
        "disturbance",
        "controller",
    ] {
        assert!(cfg.get(f).is_some(), "config lacks {f}: {cfg}");
    }
    let st = s.state().await;
    for f in [
        "time",
        "mode",
        "fault_reason",
        "active_goal",
        "connection_point",
        "connection_point_velocity",
        "reflector",
        "reflector_true",
        "connection_point_true",
        "reference",
        "tracking_error",
        "pendulum",
        "cable_forces",
        "cable_lengths",
        "saturated",
        "deadline_misses",
    ] {
        assert!(st.get(f).is_some(), "state lacks {f}: {st}");
    }
    assert_eq!(st["mode"], "holding");
    assert!(st["fault_reason"].is_null());
    // Beyond the v1 state fields: the online mass estimate finds the built-in robot's
    // 0.5 + 0.2 kg from the cable forces at rest.
    let m = &st["estimated_mass"];
    let whole = m["end_effector_kg"].as_f64().unwrap_or(f64::NAN);
    assert!((whole - 0.7).abs() < 0.02, "estimated mass {m}");
    assert_eq!(m["reflector_kg"].as_f64(), Some(0.2), "{m}");
    let h = s.get("/api/health").await.1;
    assert!(
        h["controllers"]
            .as_array()
            .is_some_and(|c| c.iter().any(|x| x == "flat")),
        "{h}"
    );
}

/// A goal of 0.1 m along +x in 1.5 s: succeeded, and the true reflector is
/// within 2 mm of the target 1 s (simulated) after it reported success.
#[tokio::test]
async fn goal_reaches_target_and_succeeds() {
    let s = sim().await;
    let start = vec3(&s.state().await["reflector_true"]);
    let target = [start[0] + 0.1, start[1], start[2]];
    let g = s.submit(&json!({"target": target, "duration": 1.5})).await;
    assert!(g["status"] == "queued" || g["status"] == "active", "{g}");
    let id = g["id"].as_u64().unwrap();
    let g = wait_goal(
        &s,
        id,
        Duration::from_secs(60),
        &["succeeded", "aborted", "canceled"],
    )
    .await;
    assert_eq!(g["status"], "succeeded", "{g}");
    assert!(g["final_error"].as_f64().unwrap() < 1e-3, "{g}");
    assert!(g["started"].as_f64().unwrap() >= g["created"].as_f64().unwrap());
    assert!(g["finished"].as_f64().unwrap() >= g["started"].as_f64().unwrap() + 1.5 - 1e-9);
    let t_done = g["finished"].as_f64().unwrap();
    let st = s
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            v["time"].as_f64().unwrap() > t_done + 1.0
        })
        .await;
    let err = dist(vec3(&st["reflector_true"]), target);
    assert!(err < 2e-3, "true reflector {err} m from the target: {st}");
    assert_eq!(st["mode"], "holding");
    assert!(st["active_goal"].is_null());
    let (_, all) = s.get("/api/goals").await;
    assert_eq!(all.as_array().unwrap().len(), 1);
}

/// Goals run one after another in order.
#[tokio::test]
async fn goals_run_in_order() {
    let s = sim().await;
    let a = s
        .post(
            "/api/goals",
            &json!({"target": [0.05, 0.0, 0.7], "duration": 0.5}),
        )
        .await
        .1;
    let b = s.post("/api/goals", &json!({"waypoints": [{"target": [0.05, 0.05, 0.7], "duration": 0.5}, {"target": [0.0, 0.0, 0.7], "duration": 0.5}]})).await.1;
    assert_eq!(b["status"], "queued", "{b}");
    let (ia, ib) = (a["id"].as_u64().unwrap(), b["id"].as_u64().unwrap());
    assert!(ib > ia);
    let gb = wait_goal(
        &s,
        ib,
        Duration::from_secs(60),
        &["succeeded", "aborted", "canceled"],
    )
    .await;
    assert_eq!(gb["status"], "succeeded", "{gb}");
    let ga = s.get(&format!("/api/goals/{ia}")).await.1;
    assert_eq!(ga["status"], "succeeded");
    assert!(gb["started"].as_f64().unwrap() >= ga["finished"].as_f64().unwrap());
}

/// Canceling an active goal brings it to rest short of its target.
#[tokio::test]
async fn canceled_goal_comes_to_rest() {
    let s = sim().await;
    let g = s
        .submit(&json!({"target": [0.3, 0.0, 0.7], "duration": 6.0}))
        .await;
    let id = g["id"].as_u64().unwrap();
    // Let it get going: 2 simulated seconds into the move.
    let active = wait_goal(&s, id, Duration::from_secs(30), &["active"]).await;
    let t0 = active["started"].as_f64().unwrap();
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["time"].as_f64().unwrap() > t0 + 2.0
    })
    .await;
    let (status, c) = s.delete(&format!("/api/goals/{id}")).await;
    assert_eq!(status, 200, "{c}");
    assert!(
        c["status"] == "canceling" || c["status"] == "canceled",
        "{c}"
    );
    let g = wait_goal(
        &s,
        id,
        Duration::from_secs(30),
        &["canceled", "succeeded", "aborted"],
    )
    .await;
    assert_eq!(g["status"], "canceled", "{g}");
    let t1 = g["finished"].as_f64().unwrap();
    let a = s
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            v["time"].as_f64().unwrap() > t1 + 2.0
        })
        .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let b = s.state().await;
    assert_eq!(b["mode"], "holding", "{b}");
    assert_eq!(
        vec3(&a["reference"]),
        vec3(&b["reference"]),
        "the reference stands still"
    );
    let x = vec3(&b["reflector_true"])[0];
    assert!(
        x > 0.02 && x < 0.28,
        "stopped part way, not at the start or the target: x = {x}"
    );
    let v = vec3(&b["connection_point_velocity"]);
    assert!(dist(v, [0.0; 3]) < 5e-3, "at rest: {v:?}");
    // A second cancel of a finished goal is refused.
    let (status, e) = s.delete(&format!("/api/goals/{id}")).await;
    assert_eq!(status, 409, "{e}");
    assert_eq!(e["error"], "goal_finished");
}

/// A goal outside the workspace is 422, nothing is queued and the robot holds.
#[tokio::test]
async fn out_of_workspace_goal_is_refused_and_robot_holds() {
    let s = sim().await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = s.state().await;
    for body in [
        json!({"target": [3.0, 0.0, 0.7]}),
        json!({"target": [0.0, 0.0, 2.5]}),
        json!({"target": [0.1, 0.0, 0.7], "duration": 0.01}),
        json!({"target": [0.1, 0.0, 0.7], "duration": -1.0}),
        json!({"waypoints": []}),
        json!({"waypoints": [{"target": [0.1, 0.0, 0.7]}, {"target": [5.0, 0.0, 0.7]}]}),
    ] {
        let (status, e) = s.post("/api/goals", &body).await;
        assert_eq!(status, 422, "{body} → {e}");
        assert!(e["error"].is_string() && e["message"].is_string(), "{e}");
    }
    let (_, goals) = s.get("/api/goals").await;
    assert_eq!(goals, json!([]));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let after = s.state().await;
    assert!(after["time"].as_f64() > before["time"].as_f64());
    assert_eq!(after["mode"], "holding");
    assert_eq!(vec3(&after["reference"]), vec3(&before["reference"]));
    let moved = dist(
        vec3(&after["reflector_true"]),
        vec3(&before["reflector_true"]),
    );
    assert!(moved < 1e-4, "the robot moved {moved} m");
}

#[tokio::test]
async fn bad_gains_are_refused_and_unchanged() {
    let s = sim().await;
    let (status, before) = s.get("/api/gains").await;
    assert_eq!(status, 200);
    for (body, code) in [
        (json!({"position": {"poles": [1.0, -10.0]}}), 422),
        (json!({"damping": {"r": [0.0, 1.0, 1.0]}}), 422),
        (
            json!({"damping": {"q": [-1, 1, 1, 1, 1, 1, 1, 1, 1, 1]}}),
            422,
        ),
        (json!({"integral": -1.0}), 422),
        (json!({"integral": "much"}), 400),
        (json!({"position": {"poles": [-1.0]}}), 400),
        (json!({"no_such_gain": 1}), 400),
        (json!([1, 2]), 400),
    ] {
        let (status, e) = s.patch("/api/gains", &body).await;
        assert_eq!(status, code, "{body} → {e}");
        assert!(e["error"].is_string(), "{e}");
        assert_eq!(
            s.get("/api/gains").await.1,
            before,
            "gains changed by {body}"
        );
    }
    // Past the robot's physical bounds: refused naming the field (a dither
    // of 1e6 × the static friction would swing the forces over their whole
    // range, 20 times a second).
    for (body, field) in [
        (json!({"dither": 1e6, "dither_hz": 20}), "dither"),
        (json!({"dither_hz": 400.0}), "dither_hz"),
        (
            json!({"position": {"poles": [-5000.0, -10.0]}}),
            "position.poles[0]",
        ),
    ] {
        let (status, e) = s.patch("/api/gains", &body).await;
        assert_eq!(status, 422, "{body} → {e}");
        assert_eq!(e["error"], "invalid_gains", "{e}");
        let message = e["message"].as_str().unwrap();
        assert!(
            message.starts_with(&format!("gains field `{field}`")),
            "{body} → {e}"
        );
        assert_eq!(
            s.get("/api/gains").await.1,
            before,
            "gains changed by {body}"
        );
    }
    // A good partial patch merges.
    let (status, after) = s
        .patch("/api/gains", &json!({"position": {"poles": [-8.0, -9.0]}}))
        .await;
    assert_eq!(status, 200, "{after}");
    assert_eq!(after["position"]["poles"], json!([-8.0, -9.0]));
    assert_eq!(after["damping"], before["damping"]);
    assert_eq!(s.get("/api/gains").await.1, after);
    let (status, lqr) = s.get("/api/gains/lqr").await;
    assert_eq!(status, 200);
    for (k, r, c) in [
        ("A", 10, 10),
        ("B", 10, 3),
        ("design_A", 10, 10),
        ("design_B", 10, 3),
        ("Q", 10, 10),
        ("R", 3, 3),
        ("K", 3, 10),
    ] {
        let m = lqr[k].as_array().unwrap_or_else(|| panic!("{k}"));
        assert_eq!(m.len(), r, "{k} rows");
        assert!(
            m.iter().all(|row| row.as_array().unwrap().len() == c),
            "{k} cols"
        );
    }
}

#[tokio::test]
async fn writes_need_the_token() {
    let mut s = start_server(BIN, &["--speed", "20", "--token", "s3cret"]).await;
    let goal = json!({"target": [0.05, 0.0, 0.7]});
    for (status, e) in [
        s.post("/api/goals", &goal).await,
        s.patch("/api/gains", &json!({"integral": 0.0})).await,
        s.delete("/api/goals/1").await,
        s.post("/api/stop", &json!({})).await,
        s.post("/api/recover", &json!({})).await,
    ] {
        assert_eq!(status, 401, "{e}");
        assert_eq!(e["error"], "unauthorized");
    }
    s.token = Some("wrong".into());
    assert_eq!(s.post("/api/goals", &goal).await.0, 401);
    assert_eq!(s.get("/api/goals").await.1, json!([]), "nothing queued");
    // Reads need no token.
    assert_eq!(s.get("/api/state").await.0, 200);
    s.token = Some("s3cret".into());
    s.submit(&goal).await;
    assert_eq!(s.post("/api/stop", &json!({})).await.0, 200);
}

#[tokio::test]
async fn error_bodies_everywhere() {
    let s = sim().await;
    let check = |status: u16, v: &Value, want: u16| {
        assert_eq!(status, want, "{v}");
        assert!(
            v["error"].is_string() && v["message"].is_string(),
            "not an error body: {v}"
        );
    };
    let (st, v) = s.get("/api/nope").await;
    check(st, &v, 404);
    let (st, v) = s.request(reqwest::Method::PUT, "/api/state").await;
    check(st, &v, 405);
    let (st, v) = s.post_raw("/api/goals", b"{not json".to_vec()).await;
    check(st, &v, 400);
    assert_eq!(v["error"], "invalid_json");
    let (st, v) = s
        .post_raw("/api/goals", br#"{"target": "here"}"#.to_vec())
        .await;
    check(st, &v, 400);
    // The server answers 413 before reading the whole body and closes the
    // connection: send it on a client of its own, so the shared client's
    // pool does not hand that dead connection to the next request.
    let r = reqwest::Client::new()
        .post(format!("{}/api/goals", s.base))
        .header("content-type", "application/json")
        .body(vec![b' '; 200_000])
        .send()
        .await
        .expect("the 413 answer");
    let st = r.status().as_u16();
    let v: Value = r.json().await.expect("a JSON error body");
    check(st, &v, 413);
    let (st, v) = s.get("/api/goals/12345").await;
    check(st, &v, 404);
    let (st, v) = s.get("/api/goals/abc").await;
    check(st, &v, 404);
    let (st, v) = s.delete("/api/goals/777").await;
    check(st, &v, 404);
    let (st, v) = s.get("/api/telemetry?seconds=abc").await;
    check(st, &v, 400);
    let (st, v) = s.get("/api/telemetry?seconds=100000").await;
    check(st, &v, 422);
    let (st, v) = s.post("/api/recover", &json!({})).await;
    assert_eq!(st, 200, "recover when not in fault is a no-op: {v}");
}

#[tokio::test]
async fn telemetry_has_every_numeric_state_field() {
    let s = sim().await;
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["time"].as_f64().unwrap() > 1.0
    })
    .await;
    let (status, t) = s.get("/api/telemetry?seconds=1").await;
    assert_eq!(status, 200);
    let n = t["time"].as_array().unwrap().len();
    // 100 Hz of simulated time over 1 s.
    assert!((95..=102).contains(&n), "{n} samples");
    for f in [
        "connection_point",
        "connection_point_velocity",
        "reflector",
        "reflector_true",
        "connection_point_true",
        "reference",
        "tracking_error",
        "cable_forces",
        "cable_lengths",
        "saturated",
        "deadline_misses",
    ] {
        assert_eq!(t[f].as_array().map(|a| a.len()), Some(n), "{f}");
    }
    for f in ["theta", "phi", "theta_dot", "phi_dot"] {
        assert_eq!(
            t["pendulum"][f].as_array().map(|a| a.len()),
            Some(n),
            "pendulum.{f}"
        );
    }
    let times: Vec<f64> = t["time"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "time increases");
}

#[tokio::test]
async fn openapi_lists_every_path() {
    let s = sim().await;
    let (status, doc) = s.get("/api/openapi.json").await;
    assert_eq!(status, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for (p, methods) in [
        ("/api/health", &["get"][..]),
        ("/api/config", &["get"]),
        ("/api/state", &["get"]),
        ("/api/telemetry", &["get"]),
        ("/api/goals", &["get", "post"]),
        ("/api/goals/{id}", &["get", "delete"]),
        ("/api/stop", &["post"]),
        ("/api/recover", &["post"]),
        ("/api/gains", &["get", "patch"]),
        ("/api/gains/lqr", &["get"]),
        ("/api/ws", &["get"]),
        ("/api/openapi.json", &["get"]),
    ] {
        let entry = paths
            .get(p)
            .unwrap_or_else(|| panic!("{p} missing from the spec"));
        for m in methods {
            assert!(entry.get(*m).is_some(), "{m} {p} missing");
        }
    }
    // Any request may be over its source's rate: a 429 with Retry-After.
    for (p, item) in paths {
        for (m, op) in item.as_object().unwrap() {
            let r = &op["responses"]["429"];
            assert!(
                r["headers"]["Retry-After"].is_object(),
                "{m} {p}: no 429 with Retry-After"
            );
        }
    }
    assert!(doc["components"]["schemas"]["Snapshot"].is_object());
}

#[tokio::test]
async fn web_ui_is_served_at_root() {
    // Built into the binary: a copy run outside the source tree serves it.
    let installed = cabletwin_e2e::temp_dir("installed");
    let bin = installed.join("cabletwin");
    std::fs::copy(BIN, &bin).unwrap();
    let s = start_server(bin.to_str().unwrap(), &["--speed", "5"]).await;
    let r = s.http.get(format!("{}/", s.base)).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let ct = r.headers()["content-type"].to_str().unwrap().to_string();
    assert!(ct.starts_with("text/html"), "{ct}");
    // Never inside another site's frame; its own scripts only.
    let csp = r.headers()["content-security-policy"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        csp.contains("frame-ancestors 'none'") && csp.contains("script-src 'self'"),
        "{csp}"
    );
    assert_eq!(r.headers()["x-frame-options"], "DENY");
    assert!(r.text().await.unwrap().contains("cabletwin"));
    for (path, mime) in [("/app.js", "text/javascript"), ("/style.css", "text/css")] {
        let r = s
            .http
            .get(format!("{}{path}", s.base))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200, "{path}");
        let ct = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.starts_with(mime), "{path}: {ct}");
    }
    let r = s
        .http
        .get(format!("{}/nothing.js", s.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
    drop(s);
    std::fs::remove_dir_all(&installed).unwrap();
    // From the folder --web-dir names (working on the page).
    let dir = cabletwin_e2e::temp_dir("webdir");
    std::fs::write(dir.join("index.html"), "<title>a copied UI</title>").unwrap();
    let s = start_server(BIN, &["--speed", "5", "--web-dir", dir.to_str().unwrap()]).await;
    let page = s.http.get(format!("{}/", s.base)).send().await.unwrap();
    assert!(page.text().await.unwrap().contains("a copied UI"));
    // A folder without the UI is refused at start, naming the flag.
    let err = cabletwin_e2e::serve_refused(BIN, &["--web-dir", "/nonexistent/web"]);
    assert!(err.contains("--web-dir /nonexistent/web"), "{err}");
}

#[test]
fn bad_config_is_refused_naming_the_field() {
    let dir = cabletwin_e2e::temp_dir("badcfg");
    for (text, field) in [
        ("l = -0.5\n", "l"),
        ("m1 = \"heavy\"\n", "m1"),
        ("wheels = 4\n", "wheels"),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, text).unwrap();
        let err = cabletwin_e2e::serve_refused(BIN, &["--config".as_ref(), path.as_os_str()]);
        assert!(
            err.contains(field),
            "message for {text:?} does not name `{field}`: {err}"
        );
    }
    let err = cabletwin_e2e::serve_refused(BIN, &["--plant", "tcp://x"]);
    assert!(err.contains("udp://"), "{err}");
    let err = cabletwin_e2e::refused(BIN, &["experiment", "nonesuch"]);
    assert!(err.contains("unrecognized subcommand 'nonesuch'"), "{err}");
    let err = cabletwin_e2e::refused(BIN, &["experiment", "compare", "--controller", "flat"]);
    assert!(err.contains("unexpected argument '--controller'"), "{err}");
    for (bad, says) in [
        ("0", "above 0 and at most 0.5"),
        ("0.7", "above 0 and at most 0.5"),
        ("NaN", "above 0 and at most 0.5"),
        ("wide", "not a number of radians"),
    ] {
        let err =
            cabletwin_e2e::refused(BIN, &["experiment", "pickplace", "--swing-tolerance", bad]);
        assert!(
            err.contains("--swing-tolerance") && err.contains(says),
            "--swing-tolerance {bad}: {err}"
        );
    }
}

/// A goal queued behind one that is canceled on its way was planned from
/// where that one would have ended; at its turn the planner thread (not the
/// control loop) plans it again from where the robot came to rest, and it
/// reaches its target.
#[tokio::test]
async fn a_goal_behind_a_canceled_one_is_replanned_and_reaches_its_target() {
    let s = sim().await;
    let a = s
        .submit(&json!({"target": [0.3, 0.0, 0.7], "duration": 6.0}))
        .await;
    let (status, b) = s
        .post(
            "/api/goals",
            &json!({"target": [0.0, 0.1, 0.7], "duration": 2.0}),
        )
        .await;
    assert_eq!((status, b["status"].as_str()), (201, Some("queued")), "{b}");
    let (a, b) = (a["id"].as_u64().unwrap(), b["id"].as_u64().unwrap());
    let active = wait_goal(&s, a, Duration::from_secs(30), &["active"]).await;
    let t0 = active["started"].as_f64().unwrap();
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["time"].as_f64().unwrap() > t0 + 2.0
    })
    .await;
    assert_eq!(s.delete(&format!("/api/goals/{a}")).await.0, 200);
    let done = wait_goal(
        &s,
        b,
        Duration::from_secs(60),
        &["succeeded", "aborted", "canceled"],
    )
    .await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let st = s.state().await;
    assert!(
        dist(vec3(&st["reflector_true"]), [0.0, 0.1, 0.7]) < 2e-3,
        "{st}"
    );
    // The loop's own work per period is measured beside its wake-up jitter
    // (handed over to the API about once a second).
    let t = s
        .wait_for("/api/timing", Duration::from_secs(20), |t| {
            t["tick_us"]["count"].as_u64().unwrap_or(0) > 100
        })
        .await;
    for h in ["tick_us", "jitter_us"] {
        assert!(t[h]["count"].as_u64().unwrap() > 100, "{t}");
        assert!(t[h]["p50"].as_u64().unwrap() <= t[h]["max"].as_u64().unwrap());
    }
    // The host's steal since the start, from /proc/stat (Linux): every CPU
    // counted, the loop not pinned (`--no-spin`).
    if std::path::Path::new("/proc/stat").exists() {
        let steal = &t["host_steal"];
        let per_cpu = steal["per_cpu_ms"].as_array().expect("per CPU");
        assert!(!per_cpu.is_empty(), "{t}");
        assert!(steal["total_ms"].is_u64(), "{t}");
        assert!(steal["worst_second_ms"].is_u64(), "{t}");
        assert!(steal["control_cpu"].is_null(), "not pinned: {t}");
    }
}

/// A goal succeeds only once the robot has settled: reflector within the
/// goal's `tolerance` and the pendulum's angle below its `swing_tolerance`
/// for half a pendulum period. The paper's scheme damps the swing of a fast
/// move and succeeds at rest; the controller without damping (`el`) leaves
/// the pendulum swinging, and the same goal is aborted with the reason,
/// unless the goal allows that swing.
#[tokio::test]
async fn a_goal_succeeds_only_when_the_pendulum_has_settled() {
    let s = sim().await;
    let fast = |x: f64, extra: Value| {
        let mut g = json!({"target": [x, 0.0, 0.7], "duration": 1.0});
        if let (Some(g), Some(e)) = (g.as_object_mut(), extra.as_object()) {
            g.extend(e.clone());
        }
        g
    };
    // el_lqr (default): succeeds, and then the robot is at rest.
    let g = s.submit(&fast(0.1, json!({}))).await;
    assert_eq!(
        (g["tolerance"].as_f64(), g["swing_tolerance"].as_f64()),
        (Some(1e-4), Some(2e-4))
    );
    let id = g["id"].as_u64().unwrap();
    let done = wait_goal(&s, id, Duration::from_secs(60), &["succeeded", "aborted"]).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let st = s.state().await;
    let p = &st["pendulum"];
    let swing = p["theta"]
        .as_f64()
        .unwrap()
        .hypot(p["phi"].as_f64().unwrap());
    assert!(swing < 5e-4, "swinging at success: {swing} rad");
    assert!(
        dist(vec3(&st["reflector_true"]), [0.1, 0.0, 0.7]) < 2e-4,
        "{st}"
    );

    // An unknown controller is refused naming the field and the names
    // there are; the gains in use stay.
    let (_, before) = s.get("/api/gains").await;
    let (status, e) = s.patch("/api/gains", &json!({"controller": "pid"})).await;
    assert_eq!(status, 422, "{e}");
    let msg = e["message"].as_str().unwrap();
    assert!(
        msg.contains("`controller`") && msg.contains("\"pid\"") && msg.contains("flat"),
        "{msg}"
    );
    assert_eq!(s.get("/api/gains").await.1, before);
    // Without damping the same kind of move leaves the pendulum swinging.
    let (status, g) = s.patch("/api/gains", &json!({"controller": "el"})).await;
    assert_eq!(status, 200, "{g}");
    let (_, g) = s.post("/api/goals", &fast(0.0, json!({}))).await;
    let id = g["id"].as_u64().unwrap();
    let done = wait_goal(&s, id, Duration::from_secs(60), &["succeeded", "aborted"]).await;
    assert_eq!(done["status"], "aborted", "{done}");
    assert!(
        done["reason"].as_str().unwrap().contains("swing_tolerance"),
        "{done}"
    );
    // A goal that allows the swing (el's grows from move to move) and the
    // offset it causes is reached: the goal's own tolerances are the ones used.
    let loose = json!({"tolerance": 0.1, "swing_tolerance": 0.5});
    let g = s.submit(&fast(0.1, loose)).await;
    let id = g["id"].as_u64().unwrap();
    let done = wait_goal(&s, id, Duration::from_secs(60), &["succeeded", "aborted"]).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    // Tolerances out of range are refused, naming the field, nothing queued.
    let before = s.get("/api/goals").await.1.as_array().unwrap().len();
    for (bad, field) in [
        (json!({"tolerance": 0.0}), "tolerance"),
        (json!({"swing_tolerance": 2.0}), "swing_tolerance"),
    ] {
        let (status, e) = s.post("/api/goals", &fast(0.0, bad)).await;
        assert_eq!(
            (status, e["error"].as_str()),
            (422, Some("invalid_goal")),
            "{e}"
        );
        assert!(e["message"].as_str().unwrap().contains(field), "{e}");
    }
    assert_eq!(
        s.get("/api/goals").await.1.as_array().unwrap().len(),
        before
    );
}

/// An orchestrator's calls: a POST retried with the same `Idempotency-Key`
/// queues nothing and answers the first goal; `GET /api/goals/{id}?wait=S`
/// answers as soon as the goal has finished.
#[tokio::test]
async fn an_orchestrator_retries_a_post_safely_and_long_polls_the_goal() {
    let s = sim().await;
    let post = |key: &str| {
        s.http
            .post(format!("{}/api/goals", s.base))
            .header("Idempotency-Key", key)
            .json(&json!({"target": [0.05, 0.0, 0.7], "duration": 1.0}))
            .send()
    };
    let first = post("job-17/pick").await.unwrap();
    assert_eq!(first.status().as_u16(), 201);
    let first: Value = first.json().await.unwrap();
    let again = post("job-17/pick").await.unwrap();
    assert_eq!(again.status().as_u16(), 200, "a replay answers 200");
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], first["id"]);
    assert_eq!(s.get("/api/goals").await.1.as_array().unwrap().len(), 1);
    let bad = post("no spaces allowed").await.unwrap();
    assert_eq!(bad.status().as_u16(), 400);
    assert_eq!(s.get("/api/goals").await.1.as_array().unwrap().len(), 1);

    let id = first["id"].as_u64().unwrap();
    let t0 = std::time::Instant::now();
    let (status, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(status, 200, "{done}");
    assert_eq!(done["status"], "succeeded", "{done}");
    assert!(
        t0.elapsed() < Duration::from_secs(25),
        "answered at the finish, not the timeout"
    );
    // A finished goal answers at once; a wait out of range is refused.
    let (status, _) = s.get(&format!("/api/goals/{id}?wait=60")).await;
    assert_eq!(status, 200);
    let (status, e) = s.get(&format!("/api/goals/{id}?wait=61")).await;
    assert_eq!(
        (status, e["error"].as_str()),
        (422, Some("invalid_wait")),
        "{e}"
    );
    let (status, _) = s.get(&format!("/api/goals/{id}?wait=soon")).await;
    assert_eq!(status, 400);
    // A long poll of a goal still queued answers after the wait, as it is.
    let (_, g) = s
        .post(
            "/api/goals",
            &json!({"target": [0.0, 0.0, 0.7], "duration": 30.0}),
        )
        .await;
    let (_, q) = s
        .post(
            "/api/goals",
            &json!({"target": [0.05, 0.0, 0.7], "duration": 1.0}),
        )
        .await;
    let (status, q) = s.get(&format!("/api/goals/{}?wait=0.2", q["id"])).await;
    assert_eq!(
        (status, q["status"].as_str()),
        (200, Some("queued")),
        "{q} behind {g}"
    );
}

/// The quick stop: every goal canceled, the simulated drives' quick stop
/// (the connection point stops short, the cable lengths held), the server
/// in fault naming it on the state and /api/health until a recover takes
/// over where the cell stands; a stop's body other than `quick` changes
/// nothing.
#[tokio::test]
async fn a_quick_stop_brakes_short_and_holds_until_a_recover() {
    let s = sim().await;
    for (body, field) in [
        (json!({"quick": 1}), "quick"),
        (json!({"fast": true}), "fast"),
        (json!([true]), "JSON object"),
    ] {
        let (status, e) = s
            .post_raw("/api/stop", serde_json::to_vec(&body).unwrap())
            .await;
        assert_eq!(status, 400, "{body}: {e}");
        assert_eq!(e["error"], "invalid_body", "{e}");
        assert!(e["message"].as_str().unwrap().contains(field), "{e}");
    }
    // A stop without a body is the controlled stop.
    assert_eq!(s.post_raw("/api/stop", Vec::new()).await.0, 200);
    assert_eq!(s.state().await["mode"], "holding");
    let start = vec3(&s.state().await["reflector"]);
    let g = s
        .submit(&json!({"target": [start[0] + 0.3, start[1], start[2]], "duration": 2.0}))
        .await;
    let (_, queued) = s
        .post(
            "/api/goals",
            &json!({"target": [start[0], start[1], start[2]], "duration": 2.0}),
        )
        .await;
    let at_speed = s
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            vec3(&v["reflector"])[0] > start[0] + 0.1
        })
        .await;
    let (status, m) = s.post("/api/stop", &json!({"quick": true})).await;
    assert_eq!(status, 200, "{m}");
    assert_eq!(m["mode"], "fault", "{m}");
    let cp0 = vec3(&at_speed["connection_point_true"]);
    tokio::time::sleep(Duration::from_millis(600)).await;
    let a = s.state().await;
    assert_eq!(a["mode"], "fault", "{a}");
    assert!(
        a["fault_reason"].as_str().unwrap().contains("quick stop"),
        "{a}"
    );
    let (status, h) = s.get("/api/health").await;
    assert_eq!(status, 503, "{h}");
    assert!(h["reason"].as_str().unwrap().contains("quick stop"), "{h}");
    for id in [&g["id"], &queued["id"]] {
        let g = wait_goal(
            &s,
            id.as_u64().unwrap(),
            Duration::from_secs(10),
            &["canceled", "aborted", "succeeded"],
        )
        .await;
        assert_eq!(
            (g["status"].as_str(), g["reason"].as_str()),
            (Some("canceled"), Some("stopped")),
            "{g}"
        );
    }
    // Braked: the connection point stopped short of the goal and stands.
    let cp = vec3(&a["connection_point_true"]);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let b = s.state().await;
    assert!(
        dist(cp, vec3(&b["connection_point_true"])) < 1e-3,
        "held: {cp:?} then {}",
        b["connection_point_true"]
    );
    assert!(
        cp[0] - start[0] < 0.3 - 0.05 && dist(cp, cp0) < 0.1,
        "stopped short: from {cp0:?} to {cp:?}"
    );
    // A goal waits for the recover, which takes over where the cell stands.
    let (status, e) = s
        .post("/api/goals", &json!({"target": start, "duration": 2.0}))
        .await;
    assert_eq!(status, 409, "{e}");
    let (status, r) = s.post("/api/recover", &json!({})).await;
    assert_eq!(status, 200, "{r}");
    assert_eq!(r["mode"], "holding", "{r}");
    let held = s
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            v["mode"] == "holding" && v["pendulum"]["theta_dot"].as_f64().unwrap().abs() < 0.01
        })
        .await;
    let l = s.get("/api/config").await.1["l"].as_f64().unwrap();
    assert!(
        dist(vec3(&held["reflector_true"]), [cp[0], cp[1], cp[2] - l]) < 0.1,
        "held near where it stopped: {held}"
    );
}

/// A log that cannot be written (stderr on a full device) costs the log,
/// not the server: it starts, answers and runs a goal.
#[tokio::test]
async fn a_server_whose_log_cannot_be_written_still_answers() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let s = start_server_logging_to(BIN, &["--speed", "20"], full.into()).await;
    // Errors log at any level the tests run with: the fault a quick stop
    // enters, the 503 of /api/health in it (tower-http's trace).
    assert_eq!(s.post("/api/stop", &json!({"quick": true})).await.0, 200);
    assert_eq!(s.get("/api/health").await.0, 503);
    assert_eq!(s.post("/api/recover", &json!({})).await.0, 200);
    let g = s
        .submit(&json!({"target": [0.05, 0.0, 0.7], "duration": 1.0}))
        .await;
    let g = wait_goal(
        &s,
        g["id"].as_u64().unwrap(),
        Duration::from_secs(30),
        &["succeeded", "aborted"],
    )
    .await;
    assert_eq!(g["status"], "succeeded", "{g}");
    assert_eq!(s.get("/api/health").await.0, 200);
}
