//! End-to-end: a cell calibrated over the hardware protocol: `cabletwin
//! emulate` simulates the true cell, `serve` has the drawing's model.
//!
//! The machine can spoil a run that is not the calibration's to fail: on a
//! virtual machine the host (the hypervisor) takes both CPUs for 5-25 s now
//! and then (`/proc/stat`'s steal: 50-213 ticks a second against 0-2), the
//! loop misses 100-790 periods a second then, and more than
//! `deadline_misses_in_a_row` of them in a row put it in `fault` (the
//! calibration `aborted`, reason `fault`; or, after such a burst, the
//! estimator refusing a measurement). Such an attempt is left out, with
//! its figures printed (`/api/timing`'s misses and `host_steal`), and the
//! calibration taken again on a fresh emulator and server, up to
//! [`ATTEMPTS`] times; the last is asserted whatever it was. An attempt
//! that fails otherwise (a parameter off, another fault, a self-check's
//! abort) fails the test at once.

use std::time::Duration;

use serde_json::Value;

use cabletwin_e2e::{start_emulator_realtime, start_server_realtime};
use serde_json::json;

mod calibration_common;
use calibration_common::*;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

/// Attempts of a calibration the machine spoiled ([`Run::spoiled`]); the
/// last one is asserted whatever it was.
const ATTEMPTS: usize = 3;

/// The most the host may take in one second (on both CPUs together, ms)
/// for a fault to be the test's own: this machine's bursts took 500-2100 ms
/// of a second, its quiet seconds 0-60 ms.
const STEAL_BURST_MS: u64 = 250;

/// The counters of the server's `/api/timing` a run takes the difference of.
#[derive(Debug, Clone, Copy)]
struct Clock {
    wall_ticks: u64,
    deadline_misses: u64,
    /// The host's steal on every CPU since the server started, ms (`None`
    /// without `/proc/stat`).
    steal_ms: Option<u64>,
    /// Of it on the control thread's CPU, ms.
    steal_control_ms: Option<u64>,
    /// The most the host took in one second, ms.
    worst_second_ms: Option<u64>,
}

impl Clock {
    async fn of(s: &cabletwin_e2e::Server) -> Clock {
        let (status, t) = s.get("/api/timing").await;
        assert_eq!(status, 200, "{t}");
        let n = |v: &Value| v.as_u64().unwrap_or_else(|| panic!("timing: {t}"));
        let steal = &t["host_steal"];
        Clock {
            wall_ticks: n(&t["wall_ticks"]),
            deadline_misses: n(&t["deadline_misses"]),
            steal_ms: steal["total_ms"].as_u64(),
            steal_control_ms: steal["control_cpu_ms"].as_u64(),
            worst_second_ms: steal["worst_second_ms"].as_u64(),
        }
    }
}

/// One calibration's run: what it ended with and how the loop kept time.
#[derive(Debug)]
struct Run {
    /// The calibration's record at its end.
    calibration: Value,
    /// The state's `fault_reason` then (null out of `fault`).
    fault_reason: Value,
    /// The loop's periods during the calibration.
    periods: u64,
    /// Its deadline misses.
    misses: u64,
    /// The host's steal during it, on every CPU and on the control
    /// thread's, ms; the worst second since the server started.
    steal_ms: Option<u64>,
    steal_control_ms: Option<u64>,
    worst_second_ms: Option<u64>,
}

impl Run {
    /// Whether the machine spoiled the run: the calibration aborted by the
    /// loop's fault for deadline misses in a row, or a stall (the thread
    /// held up: the host's), or by any fault of the loop in a run where the
    /// host took [`STEAL_BURST_MS`] or more in one second (the estimate run
    /// off after such a burst, a measurement refused), or the loop missed
    /// more than 2 % of its periods during it (as the failure matrix's
    /// `Approach::planned`). A fault on a quiet host is the test's failure.
    fn spoiled(&self) -> bool {
        let reason = self.fault_reason.as_str().unwrap_or("");
        let by_fault =
            self.calibration["status"] == "aborted" && self.calibration["reason"] == "fault";
        let timing =
            reason.contains("deadline misses in a row") || reason.contains("control loop stalled");
        let burst = self.worst_second_ms.is_some_and(|ms| ms >= STEAL_BURST_MS);
        (by_fault && (timing || burst)) || self.misses * 50 > self.periods
    }

    /// The figures, for the log.
    fn figures(&self) -> String {
        let ms = |v: Option<u64>| v.map_or("n/a".into(), |v| format!("{v} ms"));
        format!(
            "status {} ({}), fault {}, {} deadline misses in {} periods, host steal {} ({} on the \
             control CPU), worst second {}",
            self.calibration["status"],
            self.calibration["reason"],
            self.fault_reason,
            self.misses,
            self.periods,
            ms(self.steal_ms),
            ms(self.steal_control_ms),
            ms(self.worst_second_ms)
        )
    }
}

/// The true cell's cable offsets (the emulator's `[plant]`).
const OFFSETS: [f64; 3] = [0.001, -0.0005, 0.0008];

/// Each parameter's truth.
fn truth_of(name: &str) -> f64 {
    let at = |k: usize| name.as_bytes()[k] - b'0';
    match name {
        "l" => 0.3,
        "m1" => 0.5,
        "m2" => 0.2,
        _ if name.starts_with("pulleys") => {
            builtin_pulleys()[usize::from(at(8))][usize::from(at(11))]
        }
        _ => OFFSETS[usize::from(at(14))],
    }
}

/// Asserts the calibration: succeeded, every parameter near the truth.
fn assert_calibrated(c: &Value) {
    let r = &c["result"];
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
}

// The server runs in its real-time mode, as it would drive hardware, and
// the emulator keeps its time as hardware does: with `--no-spin` and a
// plant thread at normal priority, on a busy 2-core machine the loop
// missed tens of periods a second, the emulated plant fell behind real
// time, and a pose never came to rest (docs/calibration.md).
#[tokio::test]
async fn a_cell_is_calibrated_over_udp() {
    for attempt in 1..=ATTEMPTS {
        // A fresh emulator and server each attempt.
        let (run, emu, s) = calibrate().await;
        eprintln!("attempt {attempt} of {ATTEMPTS}: {}", run.figures());
        let c = &run.calibration;
        let checked =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| assert_calibrated(c)));
        match checked {
            Ok(()) => {
                let id = c["id"].as_u64().unwrap();
                let (status, m) = s
                    .post(&format!("/api/calibration/{id}/apply"), &json!({}))
                    .await;
                assert_eq!(status, 200, "{m}");
                let st = consistent_soon(&s).await;
                assert_eq!(st["model_residual"]["consistent"], true, "{st}");
                drop((emu, s));
                return;
            }
            Err(_) if run.spoiled() && attempt < ATTEMPTS => {
                eprintln!(
                    "attempt {attempt} of {ATTEMPTS} left out, the machine spoiled the run ({})",
                    run.figures()
                );
                // Not again inside the host's burst, if it is one.
                drop((emu, s));
                let took = cabletwin_e2e::quiet_host(Duration::from_secs(20)).await;
                eprintln!("the host's steal in the last second before the next: {took:?} ticks");
            }
            Err(failed) => std::panic::resume_unwind(failed),
        }
    }
}

/// One calibration on a fresh emulator and server: the run, and the two
/// processes (still running).
async fn calibrate() -> (Run, cabletwin_e2e::Proc, cabletwin_e2e::Server) {
    // The emulator simulates the true cell: the drawing's pulleys and
    // encoders whose zeros are off; the server's model has neither right.
    // A millimetre: over the real-time link, on this test's 2-core machine
    // with its deadline misses, a model further off can keep the pendulum
    // from coming to rest at a pose (the estimate's false tilt, damped
    // against); docs/calibration.md.
    let truth = write_config(
        "calibration-udp-plant",
        &format!("[plant]\ncable_offsets = {OFFSETS:?}\n"),
    );
    let model = write_config(
        "calibration-udp-model",
        &format!("pulleys = {}\n", toml_pulleys(&moved(1e-3))),
    );
    // The emulated cell keeps its time as hardware would (its thread on
    // CPU 0 under SCHED_FIFO), the server's control thread on the last CPU.
    let emu = start_emulator_realtime(BIN, "127.0.0.1:0", &["--config", &truth]);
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
    let before = Clock::of(&s).await;
    let (status, c) = s.post("/api/calibration", &json!({})).await;
    assert_eq!(status, 201, "{c}");
    let id = c["id"].as_u64().unwrap();
    let c = finished(&s, id, Duration::from_secs(400)).await;
    let after = Clock::of(&s).await;
    let (_, st) = s.get("/api/state").await;
    let r = &c["result"];
    // Each parameter against the truth, for the log (`--nocapture`).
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
    let during = |a: Option<u64>, b: Option<u64>| Some(a?.saturating_sub(b?));
    let run = Run {
        calibration: c,
        fault_reason: st["fault_reason"].clone(),
        periods: after.wall_ticks - before.wall_ticks,
        misses: after.deadline_misses - before.deadline_misses,
        steal_ms: during(after.steal_ms, before.steal_ms),
        steal_control_ms: during(after.steal_control_ms, before.steal_control_ms),
        worst_second_ms: after.worst_second_ms,
    };
    (run, emu, s)
}
