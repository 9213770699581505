//! End-to-end: the hardware path over UDP with `cabletwin emulate` in a
//! second process, and the watchdog.

use std::time::Duration;

use cabletwin_e2e::{dist, payload, start_emulator, start_server, vec3};
use serde_json::json;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

#[tokio::test]
async fn udp_plant_moves_the_robot_and_the_watchdog_trips() {
    let mut emu = start_emulator(BIN, "127.0.0.1:0", &[]);
    let udp = emu.addr.clone();
    let s = start_server(BIN, &["--plant", &format!("udp://{udp}")]).await;
    let (_, h) = s.get("/api/health").await;
    assert_eq!(h["plant"], "udp");

    // The robot moves over UDP as it does in process.
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["time"].as_f64().unwrap() > 0.2
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    assert!(
        st["reflector_true"].is_null(),
        "no ground truth on hardware"
    );
    // At rest it measures and commands what the in-process plant does.
    let sim = start_server(BIN, &[]).await;
    let ss = sim
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["time"].as_f64().unwrap() > 0.2
        })
        .await;
    assert!(
        dist(vec3(&st["cable_lengths"]), vec3(&ss["cable_lengths"])) < 1e-4,
        "{st}\n{ss}"
    );
    // Forces carry the controller's dither (about 0.1 N at 20 Hz): compare loosely.
    assert!(
        dist(vec3(&st["cable_forces"]), vec3(&ss["cable_forces"])) < 0.5,
        "{st}\n{ss}"
    );
    assert!(
        dist(vec3(&st["reflector"]), vec3(&ss["reflector"])) < 1e-4,
        "{st}\n{ss}"
    );
    drop(sim);
    let start = vec3(&st["reflector"]);
    let target = [start[0] + 0.05, start[1], start[2]];
    let g = s.submit(&json!({"target": target, "duration": 1.0})).await;
    let id = g["id"].as_u64().unwrap();
    let g = s
        .wait_for(&format!("/api/goals/{id}"), Duration::from_secs(30), |g| {
            g["status"] != "queued" && g["status"] != "active"
        })
        .await;
    assert_eq!(g["status"], "succeeded", "{g}");
    let st = s.state().await;
    assert!(dist(vec3(&st["reflector"]), target) < 2e-3, "{st}");

    // Kill the emulator: the watchdog trips, goals are refused, recover is 409.
    emu.kill();
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["mode"] == "fault"
        })
        .await;
    assert_eq!(st["mode"], "fault", "{st}");
    let reason = st["fault_reason"].as_str().unwrap();
    assert!(reason.contains("watchdog"), "{reason}");
    let (status, e) = s.post("/api/goals", &json!({"target": start})).await;
    assert_eq!(status, 409, "{e}");
    let (status, e) = s.post("/api/recover", &json!({})).await;
    assert_eq!(status, 409, "{e}");
    assert_eq!(e["error"], "plant_silent");
    // It stays in fault by itself.
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(s.state().await["mode"], "fault");

    // The emulator is back on the same port: recover succeeds.
    let _emu2 = start_emulator(BIN, &udp, &[]);
    let mut ok = false;
    for _ in 0..100 {
        let (status, _) = s.post("/api/recover", &json!({})).await;
        if status == 200 {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ok, "recover did not succeed after the emulator came back");
    let st = s.state().await;
    assert_ne!(st["mode"], "fault", "{st}");
    assert!(st["fault_reason"].is_null());
}

/// Pick-and-place over the link: the gripper request rides on the command
/// frames and the emulator's gripper answers in its sensor frames.
#[tokio::test]
async fn a_payload_is_picked_and_placed_over_udp() {
    let _emu = start_emulator(BIN, "127.0.0.1:0", &[]);
    let udp = _emu.addr.clone();
    let s = start_server(BIN, &["--plant", &format!("udp://{udp}")]).await;
    let (_, cell) = s.get("/api/payloads").await;
    let from = vec3(&payload(&cell, "a")["position"]);
    let to = [from[0] - 0.02, from[1], from[2]];
    let g = s
        .submit(&json!({"waypoints": [
            {"target": from, "action": "grip"},
            {"target": to, "action": "release"},
        ]}))
        .await;
    let id = g["id"].as_u64().unwrap();
    let held = s
        .wait_for("/api/state", Duration::from_secs(30), |st| {
            st["payload"] == "a"
        })
        .await;
    assert_eq!(held["payload"], "a", "never held over the link: {held}");
    let g = s
        .wait_for(&format!("/api/goals/{id}"), Duration::from_secs(30), |g| {
            g["status"] != "queued" && g["status"] != "active"
        })
        .await;
    assert_eq!(g["status"], "succeeded", "{g}");
    let p = &g["placements"][0];
    assert_eq!(p["name"], "a", "{g}");
    assert!(p["error"].as_f64().unwrap() < 1e-3, "{g}");
    let (_, cell) = s.get("/api/payloads").await;
    let a = payload(&cell, "a");
    assert_eq!(a["held"], false, "{cell}");
    assert!(dist(vec3(&a["position"]), to) < 1e-3, "{cell}");
}

/// Over a link that loses, reorders and repeats frames (5 %, 2 %, 2 % each
/// way), a goal still succeeds, the server never faults, and the counters
/// say what the link did.
#[tokio::test]
async fn a_lossy_link_is_ridden_through_and_counted() {
    let emu = start_emulator(
        BIN,
        "127.0.0.1:0",
        &["--loss", "0.05", "--reorder", "0.02", "--duplicate", "0.02"],
    );
    let s = start_server(BIN, &["--plant", &format!("udp://{}", emu.addr)]).await;
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["time"].as_f64().unwrap() > 0.3
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    let here = vec3(&st["reference"]);
    let (code, g) = s
        .post(
            "/api/goals",
            &json!({"target": [here[0] + 0.05, here[1], here[2]], "duration": 1.0, "tolerance": 5e-4}),
        )
        .await;
    assert_eq!(code, 201, "{g}");
    let id = g["id"].as_u64().unwrap();
    let (_, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_ne!(s.state().await["mode"], "fault");
    let t = s
        .wait_for("/api/timing", Duration::from_secs(5), |t| {
            t["link"]["periods_without_frame"].as_u64().unwrap_or(0) > 0
        })
        .await;
    let link = &t["link"];
    for k in [
        "frames_ok",
        "frames_stale",
        "frames_missed",
        "periods_without_frame",
    ] {
        assert!(link[k].as_u64().unwrap() > 0, "{k}: {link}");
    }
}

/// Bad link probabilities are refused with the flag named.
#[test]
fn emulate_refuses_a_probability_out_of_range() {
    let err = cabletwin_e2e::refused(
        BIN,
        &["emulate", "--listen", "127.0.0.1:0", "--loss", "1.5"],
    );
    assert!(err.contains("--loss 1.5"), "{err}");
}

/// A cell keeps real time whatever holds its emulator's thread back: the
/// emulator stopped (SIGSTOP) for 0.8 s comes back and runs the periods it
/// missed, so the time its record reaches is the wall time it ran, where
/// before it came back 0.8 s behind (a frozen cell, which hardware never
/// is: the server's estimate ran on over the stall and met a cell that
/// had not moved).
#[test]
fn a_stalled_emulator_catches_up_real_time() {
    let dir = cabletwin_e2e::temp_dir("catch-up");
    let record = dir.join("record.jsonl");
    let mut emu = start_emulator(BIN, "127.0.0.1:0", &["--record", record.to_str().unwrap()]);
    let started = std::time::Instant::now();
    std::thread::sleep(Duration::from_millis(300));
    let signal = |s: &str| {
        let ok = std::process::Command::new("kill")
            .args([s, &emu.pid().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill {s}");
    };
    signal("-STOP");
    std::thread::sleep(Duration::from_millis(800));
    signal("-CONT");
    std::thread::sleep(Duration::from_millis(300));
    let ran = started.elapsed().as_secs_f64();
    assert!(emu.terminate(), "the emulator exits cleanly");
    let text = std::fs::read_to_string(&record).unwrap();
    let last: serde_json::Value =
        serde_json::from_str(text.lines().last().expect("a record")).unwrap();
    let reached = last["time"].as_f64().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    // Its thread starts a moment after it prints its address, and runs on
    // from the signal to the stop flag: within 0.2 s of the wall time.
    assert!(
        reached >= ran - 0.2,
        "the emulated cell reached {reached:.3} s in {ran:.3} s of wall time: it fell behind"
    );
}
