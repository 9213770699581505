//! End-to-end: the plant's safe reaction (protocol version 5). The server
//! is killed (SIGKILL) at the fast move's top speed; the emulator's record
//! of its true state shows what the cell did afterwards: the quick stop,
//! then the brakes. A new server then takes over from where the cell is.
//! The braking's targets are asserted where the move up to the kill was the
//! one planned ([`Approach::planned`]; the failure matrix takes a row again
//! where it was not, and holds every failure to them); the takeover always.

use std::time::Duration;

use cabletwin_e2e::{dist, start_emulator_realtime, start_server_realtime, temp_dir, vec3};
use serde_json::json;

mod record_common;
use record_common::{after, read_record, Approach, Timing};

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

#[tokio::test]
async fn a_server_killed_at_top_speed_leaves_the_cell_braked_within_50_mm() {
    let dir = temp_dir("safe-stop");
    let record = dir.join("truth.csv");
    let emu = start_emulator_realtime(BIN, "127.0.0.1:0", &["--record", record.to_str().unwrap()]);
    let plant = format!("udp://{}", emu.addr);
    let mut s = start_server_realtime(BIN, &["--plant", &plant]).await;
    let st = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap() > 1.0
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    let start = vec3(&st["reflector"]);
    let target = [start[0] + 0.4, start[1], start[2]];
    let timing_at_start = Timing::of(&s).await;
    s.submit(&json!({"target": target, "duration": 2.0})).await;
    // Kill at mid-move (the profile's top speed).
    s.wait_for("/api/state", Duration::from_secs(20), |v| {
        vec3(&v["reflector"])[0] > start[0] + 0.2
    })
    .await;
    let timing_at_kill = Timing::of(&s).await;
    let before_kill = read_record(&record).last().copied().expect("rows").time;
    s.proc.kill();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let rows = read_record(&record);
    // The kill reaches the cell where the drives took the last command (the
    // record's row read before it lags the cell by however late the
    // emulator wrote it).
    let killed = rows
        .last()
        .and_then(|r| r.last_command)
        .expect("the drives took commands");
    assert!(
        killed >= before_kill - 0.01,
        "commands stopped at {killed} s, before the kill"
    );
    let a = after(&rows, killed);
    assert!(
        rows.iter().filter(|r| r.time >= killed).count() > 200,
        "the physics ran on"
    );
    let approach = Approach::between(timing_at_start, timing_at_kill, &rows, killed);
    let (speed, travel, (lo, hi), swing_after) = (a.speed, a.travel, a.forces, a.swing);
    println!(
        "safe stop: killed at {speed:.3} m/s; travel {:.1} mm; at rest after {:.3} s; \
         cable forces {lo:.2}..{hi:.2} N; pendulum swing after rest {:.2} deg ({approach:?})",
        travel * 1e3,
        a.rest,
        swing_after.to_degrees()
    );
    // Whatever the move was, the brakes hold the cell.
    assert!(a.rest <= 1.0, "at rest after {} s", a.rest);
    if approach.planned() {
        assert!(a.speed > 0.2, "killed at {} m/s, not at speed", a.speed);
        assert!(travel <= 0.05, "travelled {travel} m");
        assert!(lo >= 0.5 - 1e-9 && hi <= 50.0 + 1e-9, "forces {lo}..{hi}");
    } else {
        println!("safe stop: the machine spoiled the move before the kill; its braking not held to the targets");
    }

    // A new server takes over from where the cell is: no jump.
    let held = read_record(&record).last().unwrap().cp;
    let s2 = start_server_realtime(BIN, &["--plant", &plant]).await;
    let st = s2
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap() > 1.0
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    let rows = read_record(&record);
    let t0 = rows.last().unwrap().time - 1.0;
    let excursion = rows
        .iter()
        .filter(|r| r.time >= t0)
        .map(|r| dist(r.cp, held))
        .fold(0.0, f64::max);
    // Then it damps the swing about where the cell stood.
    let st = s2
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            v["time"].as_f64().unwrap() > 5.0
        })
        .await;
    let settled = read_record(&record).last().unwrap().cp;
    println!(
        "takeover: the connection point moved up to {:.1} mm damping the swing, \
         came to rest {:.1} mm from where it was braked",
        excursion * 1e3,
        dist(settled, held) * 1e3
    );
    assert_eq!(st["mode"], "holding", "{st}");
    assert!(
        dist(settled, held) < 5e-3,
        "the new server moved the cell to {settled:?} from {held:?}"
    );
    drop(s2);
    drop(emu);
    let _ = std::fs::remove_dir_all(&dir);
}
