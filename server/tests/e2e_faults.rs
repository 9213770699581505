//! End-to-end: sensor faults injected through `POST /api/sim/faults`, the
//! state's `sensors`, and a goal that rides through them.

use std::time::Duration;

use cabletwin_e2e::{start_emulator, start_server, vec3, Server};
use serde_json::{json, Value};

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

async fn faults(s: &Server) -> Vec<Value> {
    s.get("/api/sim/faults").await.1.as_array().unwrap().clone()
}

/// A tracker's beam lost for a while: the state says which and that the
/// estimate is degraded, the list says it is active; both clear when it
/// ends, and the robot held still all along.
#[tokio::test]
async fn a_lost_beam_shows_in_the_state_and_clears_when_it_returns() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let (st, f) = s
        .post(
            "/api/sim/faults",
            &json!({"sensor": "tracker", "index": 1, "kind": "beam_loss", "duration": 1.0}),
        )
        .await;
    assert_eq!(st, 201, "{f}");
    assert_eq!(
        (f["id"].as_u64(), f["active"].as_bool()),
        (Some(1), Some(true))
    );
    let end = f["end"].as_f64().unwrap();
    assert!((end - f["start"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    let during = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["sensors"]["degraded"] == true
        })
        .await;
    assert_eq!(
        during["sensors"]["trackers"],
        json!(["ok", "no_beam", "ok", "ok"]),
        "{during}"
    );
    assert_eq!(faults(&s).await[0]["active"], true);
    let after = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["time"].as_f64().unwrap() > end + 0.1
        })
        .await;
    assert_eq!(after["sensors"]["degraded"], false, "{after}");
    assert_eq!(
        after["sensors"]["trackers"],
        json!(["ok", "ok", "ok", "ok"])
    );
    assert_eq!(after["mode"], "holding");
    assert_eq!(faults(&s).await[0]["active"], false);
    let e = vec3(&after["tracking_error"]);
    assert!(e.iter().all(|x| x.abs() < 1e-4), "{e:?}");
}

/// Every bad fault names its field and injects nothing.
#[tokio::test]
async fn bad_faults_name_the_field_and_inject_nothing() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let ok = json!({"sensor": "encoder", "index": 2, "kind": "stuck", "duration": 0.5});
    let with = |k: &str, v: Value| {
        let mut b = ok.clone();
        b[k] = v;
        b
    };
    for (body, status, needle) in [
        (with("sensor", json!("laser")), 422, "`sensor`"),
        (with("index", json!(3)), 422, "`index`"),
        (with("index", json!(-1)), 422, "`index`"),
        (with("index", json!(1.5)), 422, "`index`"),
        (with("kind", json!("melt")), 422, "`kind`"),
        (with("duration", json!(-1.0)), 422, "`duration`"),
        (with("duration", json!(1e9)), 422, "`duration`"),
        (with("magnitude", json!(5.0)), 422, "`magnitude`"),
        (with("magnitude", json!("big")), 422, "`magnitude`"),
        (with("extra", json!(1)), 400, "`extra`"),
        (json!([1]), 400, "object"),
    ] {
        let (st, v) = s.post("/api/sim/faults", &body).await;
        assert_eq!(st, status, "{body} -> {v}");
        assert!(
            v["message"].as_str().unwrap().contains(needle),
            "{body} -> {v}"
        );
    }
    assert!(faults(&s).await.is_empty());
    assert_eq!(s.state().await["sensors"]["degraded"], false);
    // An integral number is an integer, as JSON Schema counts it.
    let (st, v) = s.post("/api/sim/faults", &with("index", json!(2.0))).await;
    assert_eq!(st, 201, "{v}");
    assert_eq!(v["index"], 2, "{v}");
}

/// All four beams lost in the middle of a move: the goal still succeeds,
/// the server never goes to fault.
#[tokio::test]
async fn a_move_rides_through_all_beams_lost() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let here = vec3(&s.state().await["reference"]);
    let (st, g) = s
        .post(
            "/api/goals",
            &json!({"target": [here[0] + 0.2, here[1], here[2]], "duration": 3.0}),
        )
        .await;
    assert_eq!(st, 201, "{g}");
    for i in 0..4 {
        let (st, v) = s
            .post(
                "/api/sim/faults",
                &json!({"sensor": "tracker", "index": i, "kind": "beam_loss", "duration": 1.0}),
            )
            .await;
        assert_eq!(st, 201, "{v}");
    }
    // The last fault acts from the next sample, seen a measurement delay later.
    let all_lost = json!(["no_beam", "no_beam", "no_beam", "no_beam"]);
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["sensors"]["trackers"] == all_lost
        })
        .await;
    assert_eq!(st["sensors"]["trackers"], all_lost, "{st}");
    let id = g["id"].as_u64().unwrap();
    let (_, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_ne!(s.state().await["mode"], "fault");
}

/// On hardware there is nothing to inject into.
#[tokio::test]
async fn faults_are_refused_on_hardware() {
    let emu = start_emulator(BIN, "127.0.0.1:0", &[]);
    let s = start_server(BIN, &["--plant", &format!("udp://{}", emu.addr)]).await;
    let (st, v) = s
        .post(
            "/api/sim/faults",
            &json!({"sensor": "tracker", "index": 0, "kind": "beam_loss", "duration": 1.0}),
        )
        .await;
    assert_eq!(st, 409, "{v}");
    assert_eq!(v["error"], "not_simulated");
    // A bad body is still named first: nothing to do with the plant.
    let (st, _) = s
        .post("/api/sim/faults", &json!({"sensor": "x", "index": 0}))
        .await;
    assert_eq!(st, 422);
}

/// Two trackers and an encoder lost at once leave neither the connection
/// point nor the reflector observable: the server holds the robot in fault
/// and says why, instead of steering on a drifting estimate; once the
/// sensors are back, recovery works and goals run again.
#[tokio::test]
async fn too_few_sensors_hold_the_robot_in_fault_until_recovered() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let start = vec3(&s.state().await["reflector_true"]);
    for (sensor, index) in [("tracker", 1), ("tracker", 2), ("encoder", 2)] {
        let (st, v) = s
            .post(
                "/api/sim/faults",
                &json!({"sensor": sensor, "index": index, "kind": "beam_loss", "duration": 1.0}),
            )
            .await;
        assert_eq!(st, 201, "{v}");
    }
    let f = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["mode"] == "fault"
        })
        .await;
    let why = f["fault_reason"].as_str().unwrap();
    assert!(why.starts_with("too few sensors"), "{why}");
    let held = vec3(&f["reflector_true"]);
    assert!(
        cabletwin_e2e::dist(held, start) < 2e-3,
        "{held:?} vs {start:?}"
    );
    // The faults over, recovery brings the robot back under control.
    let end = faults(&s)
        .await
        .iter()
        .map(|f| f["end"].as_f64().unwrap())
        .fold(0.0, f64::max);
    s.wait_for("/api/state", Duration::from_secs(10), |v| {
        v["time"].as_f64().unwrap() > end + 0.1
    })
    .await;
    let (st, v) = s.post("/api/recover", &json!({})).await;
    assert_eq!(st, 200, "{v}");
    let ok = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["mode"] == "holding"
        })
        .await;
    assert_eq!(ok["sensors"]["degraded"], false, "{ok}");
    let here = vec3(&ok["reference"]);
    let (st, g) = s
        .post(
            "/api/goals",
            &json!({"target": [here[0] + 0.05, here[1], here[2]]}),
        )
        .await;
    assert_eq!(st, 201, "{g}");
    let id = g["id"].as_u64().unwrap();
    let (_, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(done["status"], "succeeded", "{done}");
}
