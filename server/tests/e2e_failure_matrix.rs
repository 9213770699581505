//! End-to-end: the failure matrix (issue 33, deliverable 6). The server
//! drives `cabletwin emulate --record` over UDP (through a relay this test
//! can cut); at the fast move's top speed (0.4 m in 2 s, half way) one
//! thing fails. The emulator's record of its true state shows what the
//! cell did after it (the connection point's travel, the time to rest, the
//! cable forces, the pendulum's swing once at rest); the server's
//! `/api/health`, state and audit show what the operator was told. Each row
//! asserts its targets and prints itself as a table row
//! (`cargo test -p cabletwin --test e2e_failure_matrix -- --nocapture`);
//! with `CABLETWIN_MATRIX_JSON=FILE` it writes the rows as JSON
//! (docs/results/failure_matrix.json, the table of docs/results.md), and
//! with `CABLETWIN_MATRIX_KEEP=DIR` it keeps each attempt's record there
//! (`DIR/<failure>-<attempt>.csv`).
//!
//! The rows run one after the other (each a server and an emulator in real
//! time: side by side they would share two cores).

mod record_common;

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use cabletwin_e2e::{start_emulator_realtime, temp_dir, vec3, Proc, Server};
use record_common::{after, read_record, After, Approach, Timing};
use serde_json::{json, Value};

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

/// A UDP relay between the server and the emulator that can drop
/// everything, both ways (the link cut).
struct Relay {
    addr: String,
    cut: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

impl Relay {
    fn new(emulator: &str) -> Relay {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(5)))
            .unwrap();
        let addr = sock.local_addr().unwrap().to_string();
        let emu: std::net::SocketAddr = emulator.parse().unwrap();
        let (cut, stop) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let (c, s) = (cut.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut server = None;
            let mut buf = [0u8; 2048];
            while !s.load(Ordering::Relaxed) {
                let Ok((n, from)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                if c.load(Ordering::Relaxed) {
                    continue;
                }
                if from == emu {
                    if let Some(to) = server {
                        let _ = sock.send_to(&buf[..n], to);
                    }
                } else {
                    server = Some(from);
                    let _ = sock.send_to(&buf[..n], emu);
                }
            }
        });
        Relay { addr, cut, stop }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The server, real time, over the relay, with the tests' hooks, started
/// with SIGXFSZ ignored so a journal past the file-size limit fails its
/// writes instead of killing it, its log on the piped stdout (see
/// e2e/journal_full.rs).
fn serve(plant: &str, journal: &str) -> Server {
    let cmd = format!(
        "trap '' XFSZ; exec {BIN} serve --listen 127.0.0.1:0 --plant udp://{plant} \
         --journal {journal} --debug-hooks 2>&1"
    );
    let proc = Proc::spawn("sh", &["-c", &cmd], "cabletwin listening on http://");
    Server {
        base: format!("http://{}", proc.addr),
        proc,
        http: reqwest::Client::builder()
            .timeout(Duration::from_secs(20))
            .build()
            .unwrap(),
        token: None,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Failure {
    Kill,
    Freeze,
    Panic,
    CutBriefly,
    CutForGood,
    NanReading,
    JournalFull,
    /// The operator's quick stop (`{"quick": true}`) while the goals thread
    /// plans a full queue again.
    StopUnderQueue,
    /// The controlled stop (no body) there: the reflector brought to rest
    /// along its path, the pendulum quiet; it travels its braking distance
    /// at `limits.a_max` and is not held to the failures' 50 mm.
    ControlledStopUnderQueue,
    AbsurdGain,
}

impl Failure {
    /// Whether the failure stops the cell: the server sends no more
    /// commands and the drives brake. The journal's failure and the refused
    /// gain stop nothing, and the controlled stop keeps commanding (its
    /// smooth brake at the planner's a_max).
    fn stops_the_cell(self) -> bool {
        !matches!(
            self,
            Failure::JournalFull | Failure::ControlledStopUnderQueue | Failure::AbsurdGain
        )
    }

    fn name(self) -> &'static str {
        match self {
            Failure::Kill => "server killed (SIGKILL)",
            Failure::Freeze => "server frozen 2 s (SIGSTOP, SIGCONT)",
            Failure::Panic => "the control loop's panic",
            Failure::CutBriefly => "link cut 1 s",
            Failure::CutForGood => "link cut for good",
            Failure::NanReading => "a NaN reading",
            Failure::JournalFull => "journal on a full disk, a gains change",
            Failure::StopUnderQueue => "quick stop under a full queue",
            Failure::ControlledStopUnderQueue => "controlled stop under a full queue",
            Failure::AbsurdGain => "an absurd gain (dither 1e6 N at 20 Hz)",
        }
    }
}

/// What the operator was told, once the failure had its effect.
#[derive(Debug, Default)]
struct Told {
    health: String,
    state: String,
    audit: String,
}

async fn told(s: &Server, reason_has: &str) -> Told {
    let h = s
        .wait_for("/api/health", Duration::from_secs(10), |v| {
            v["reason"].as_str().unwrap_or("").contains(reason_has)
        })
        .await;
    let (code, _) = s.get("/api/health").await;
    let st = s.state().await;
    let (_, audit) = s.get("/api/audit?limit=1000").await;
    let fault = audit
        .as_array()
        .and_then(|a| a.iter().rev().find(|r| r["method"] == "FAULT"))
        .cloned()
        .unwrap_or(Value::Null);
    Told {
        health: format!("{code} {}", h["reason"].as_str().unwrap_or("")),
        state: format!(
            "{} ({})",
            st["mode"].as_str().unwrap_or(""),
            st["fault_reason"].as_str().unwrap_or("")
        ),
        audit: format!(
            "{} {}",
            fault["status"],
            fault["summary"].as_str().unwrap_or("")
        ),
    }
}

/// Attempts of a row whose move a busy machine spoiled before the failure
/// ([`Approach::planned`]); the last one is asserted whatever it was.
const ATTEMPTS: usize = 3;

/// One row: the fast move, the failure at its top speed, the record read
/// 2.5 s later, what the operator was told.
async fn row(f: Failure, attempt: usize) -> (After, Told, Approach) {
    let dir = temp_dir(&format!("matrix-{f:?}"));
    let record = dir.join("truth.csv");
    let emu = start_emulator_realtime(BIN, "127.0.0.1:0", &["--record", record.to_str().unwrap()]);
    let relay = Relay::new(&emu.addr);
    let journal = dir.join("journal.sqlite");
    let journal_arg = if f == Failure::JournalFull {
        journal.to_str().unwrap().to_string()
    } else {
        "none".to_string()
    };
    let mut s = serve(&relay.addr, &journal_arg);
    let st = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap_or(0.0) > 1.0
        })
        .await;
    assert_eq!(st["mode"], "holding", "{f:?}: {st}");
    let start = vec3(&st["reflector"]);
    let target = [start[0] + 0.4, start[1], start[2]];
    let timing_at_start = Timing::of(&s).await;
    s.submit(&json!({"target": target, "duration": 2.0})).await;
    let queue = matches!(
        f,
        Failure::StopUnderQueue | Failure::ControlledStopUnderQueue
    );
    if queue {
        for k in 0..8 {
            let x = if k % 2 == 0 { start[0] } else { target[0] };
            s.submit(&json!({"target": [x, start[1], start[2]], "duration": 2.0}))
                .await;
        }
    }
    s.wait_for("/api/state", Duration::from_secs(20), |v| {
        vec3(&v["reflector"])[0] > start[0] + 0.2
    })
    .await;
    let timing_at_act = Timing::of(&s).await;
    let mut at = read_record(&record).last().expect("rows").time;
    let pid = s.proc.pid().to_string();
    let signal = |sig: &str| {
        let _ = std::process::Command::new("kill")
            .args([sig, &pid])
            .status();
    };
    let mut told_ = Told::default();
    // The stop's answer: its mode and round trip.
    let mut answered = String::new();
    match f {
        Failure::Kill => {
            s.proc.kill();
            told_ = Told {
                health: "no answer (the server is gone; systemd restarts it)".into(),
                state: "no answer".into(),
                audit: "none (a new server's journal keeps what was committed)".into(),
            };
        }
        Failure::Freeze => {
            signal("-STOP");
            tokio::time::sleep(Duration::from_secs(2)).await;
            signal("-CONT");
        }
        Failure::Panic => {
            let (status, r) = s.post("/api/debug/loop", &json!({"hook": "panic"})).await;
            assert_eq!(status, 202, "{r}");
        }
        Failure::CutBriefly => {
            relay.cut.store(true, Ordering::Relaxed);
            tokio::time::sleep(Duration::from_secs(1)).await;
            relay.cut.store(false, Ordering::Relaxed);
        }
        Failure::CutForGood => relay.cut.store(true, Ordering::Relaxed),
        Failure::NanReading => {
            let (status, r) = s
                .post("/api/debug/loop", &json!({"hook": "nan_reading"}))
                .await;
            assert_eq!(status, 202, "{r}");
        }
        Failure::JournalFull => {
            let ok = std::process::Command::new("prlimit")
                .args(["--pid", &pid, "--fsize=1"])
                .status()
                .expect("prlimit")
                .success();
            assert!(ok);
            let before = s.get("/api/gains").await.1;
            let (status, e) = s.patch("/api/gains", &json!({"integral": 0.5})).await;
            assert_eq!(
                (status, e["error"].as_str()),
                (503, Some("journal_failed")),
                "{e}"
            );
            assert_eq!(s.get("/api/gains").await.1, before, "unchanged");
            told_.health = format!(
                "{} (the journal is not the loop's)",
                s.get("/api/health").await.0
            );
            told_.state = format!(
                "{} (the move went on)",
                s.state().await["mode"].as_str().unwrap_or("")
            );
            told_.audit = format!(
                "the PATCH answered 503 {}",
                e["message"].as_str().unwrap_or("")
            );
        }
        Failure::AbsurdGain => {
            let before = s.get("/api/gains").await.1;
            let (status, e) = s
                .patch("/api/gains", &json!({"dither": 1e6, "dither_hz": 20}))
                .await;
            assert_eq!(status, 422, "{e}");
            assert!(
                e["message"].as_str().unwrap_or("").contains("dither"),
                "{e}"
            );
            assert_eq!(s.get("/api/gains").await.1, before, "unchanged");
            told_.health = format!("{} ok", s.get("/api/health").await.0);
            told_.state = format!(
                "{} (the move went on)",
                s.state().await["mode"].as_str().unwrap_or("")
            );
            told_.audit = format!(
                "the PATCH answered 422 {}",
                e["message"].as_str().unwrap_or("")
            );
        }
        Failure::StopUnderQueue | Failure::ControlledStopUnderQueue => {
            let quick = f == Failure::StopUnderQueue;
            let t = std::time::Instant::now();
            let (status, r) = s.post("/api/stop", &json!({"quick": quick})).await;
            assert_eq!(status, 200, "{r}");
            answered = format!(
                "{} (answered in {:.1} ms)",
                r["mode"].as_str().unwrap_or(""),
                t.elapsed().as_secs_f64() * 1e3
            );
            if !quick {
                told_.health = format!("{} ok", s.get("/api/health").await.0);
            }
            told_.state = answered.clone();
        }
    }
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let rows = read_record(&record);
    // Where the server's commands stop (`Failure::stops_the_cell`), the failure
    // reaches the cell where the drives took their last command, as the
    // emulator recorded it: not the record's row read before the act, which
    // lags the cell by however late the emulator wrote it, nor the act's
    // request (a hook fires at the loop's next period after its answer).
    if f.stops_the_cell() {
        let stopped = rows
            .last()
            .and_then(|r| r.last_command)
            .expect("the drives took commands");
        assert!(
            stopped >= at - 0.01,
            "{f:?}: the commands stopped at {stopped} s, before the act at {at} s"
        );
        at = stopped;
    }
    let a = after(&rows, at);
    let approach = Approach::between(timing_at_start, timing_at_act, &rows, at);
    let reason = match f {
        Failure::Freeze => Some("stalled"),
        Failure::Panic => Some("panicked"),
        Failure::CutBriefly | Failure::CutForGood => Some("watchdog"),
        Failure::NanReading => Some(""),
        Failure::StopUnderQueue => Some("quick stop"),
        _ => None,
    };
    if let Some(r) = reason {
        told_ = told(&s, r).await;
        if !answered.is_empty() {
            told_.state = format!("{}; the stop answered {answered}", told_.state);
        }
        assert!(told_.health.starts_with("503"), "{f:?}: {told_:?}");
        assert!(told_.state.starts_with("fault"), "{f:?}: {told_:?}");
        assert!(told_.audit.starts_with("503"), "{f:?}: {told_:?}");
        assert!(
            told_.health.contains(r) && told_.audit.contains(r),
            "{f:?}: {told_:?}"
        );
    }
    if queue {
        let (_, goals) = s.get("/api/goals").await;
        let open = goals
            .as_array()
            .unwrap()
            .iter()
            .filter(|g| matches!(g["status"].as_str(), Some("queued" | "active")))
            .count();
        assert_eq!(open, 0, "the queue dropped: {goals}");
        if f == Failure::ControlledStopUnderQueue {
            told_.audit = "POST /api/stop 200".into();
        }
    }
    drop(s);
    drop(relay);
    drop(emu);
    if let Ok(keep) = std::env::var("CABLETWIN_MATRIX_KEEP") {
        let to = std::path::Path::new(&keep).join(format!("{f:?}-{attempt}.csv"));
        std::fs::copy(&record, &to).unwrap_or_else(|e| panic!("{}: {e}", to.display()));
    }
    let _ = std::fs::remove_dir_all(&dir);
    (a, told_, approach)
}

#[tokio::test]
async fn every_failure_leaves_the_cell_at_rest_and_the_operator_told() {
    println!(
        "| failure | speed at it | travel after | at rest after | cable forces after | swing at rest | /api/health | state | audit |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut rows = Vec::new();
    for f in [
        Failure::Kill,
        Failure::Freeze,
        Failure::Panic,
        Failure::CutBriefly,
        Failure::CutForGood,
        Failure::NanReading,
        Failure::StopUnderQueue,
        Failure::ControlledStopUnderQueue,
        Failure::JournalFull,
        Failure::AbsurdGain,
    ] {
        let mut attempt = 1;
        let (a, t, approach) = loop {
            let (a, t, approach) = row(f, attempt).await;
            if approach.planned() || attempt == ATTEMPTS {
                break (a, t, approach);
            }
            eprintln!(
                "{f:?}: attempt {attempt} of {ATTEMPTS} left out, the machine spoiled the move \
                 before the failure ({approach:?}; it gave {a:?})"
            );
            // Not again inside the host's burst, if it is one.
            let took = cabletwin_e2e::quiet_host(Duration::from_secs(20)).await;
            eprintln!("{f:?}: the host's steal in the last second before the next: {took:?} ticks");
            attempt += 1;
        };
        println!(
            "| {} | {:.2} m/s | {:.1} mm | {:.2} s | {:.2}-{:.2} N | {:.2} deg | {} | {} | {} |",
            f.name(),
            a.speed,
            a.travel * 1e3,
            a.rest,
            a.forces.0,
            a.forces.1,
            a.swing.to_degrees(),
            t.health,
            t.state,
            t.audit
        );
        rows.push(json!({
            "failure": f.name(),
            "speed_m_per_s": a.speed,
            "travel_m": a.travel,
            "rest_s": a.rest,
            "force_min_n": a.forces.0,
            "force_max_n": a.forces.1,
            "swing_rad": a.swing,
            "stops_the_cell": f.stops_the_cell(),
            "health": t.health,
            "state": t.state,
            "audit": t.audit,
        }));
        assert!(
            a.speed > 0.2,
            "{f:?}: at {} m/s, not at speed ({approach:?})",
            a.speed
        );
        assert!(
            a.forces.0 >= 0.5 - 1e-9 && a.forces.1 <= 50.0 + 1e-9,
            "{f:?}: forces {:?} ({approach:?})",
            a.forces
        );
        // A controlled stop brakes at the planner's a_max, a failure and
        // the quick stop at the drives' quick stop; the journal's failure
        // and the refused gain stop nothing (the move goes on).
        if f.stops_the_cell() {
            assert!(
                a.travel <= 0.05,
                "{f:?}: travelled {} m ({approach:?})",
                a.travel
            );
            assert!(
                a.rest <= 1.0,
                "{f:?}: at rest after {} s ({approach:?})",
                a.rest
            );
        }
    }
    // The table of docs/results.md (scripts/results.py renders it).
    if let Ok(path) = std::env::var("CABLETWIN_MATRIX_JSON") {
        let out = json!({"force_min_n": 0.5, "force_max_n": 50.0, "rows": rows});
        std::fs::write(&path, serde_json::to_string_pretty(&out).unwrap() + "\n").unwrap();
    }
}
