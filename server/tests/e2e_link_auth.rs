//! End to end: the authenticated plant link holds against someone else on
//! the network. `serve --plant udp://` talks to `cabletwin emulate` (both
//! with `--plant-key`) through a relay in this test that forwards every
//! datagram both ways and keeps a copy (what a host on the path could
//! capture). Then, for about two seconds: a third socket's command frames
//! (under the well-known key of an unauthenticated link: hellos and
//! commands), frames under a wrong key, the captured frames replayed from
//! the relay's own (pinned) addresses, and the captured frames from
//! another port on loopback (a spoofed source). Every one is refused: the
//! emulator's `rejected` and the server's `link.rejected` count exactly
//! the ones each was sent, the emulator applies only the server's
//! commands, the reflector stays within 1 mm of where the server holds it
//! (`emulate --record`), and the server stays `holding`, with the burst
//! flagged (`link.rejecting`).

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

mod record_common;

use cabletwin_e2e::{dist, start_server};
use record_common::read_record;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cabletwin-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn keygen(path: &std::path::Path) {
    let out = Command::new(BIN)
        .args(["keygen", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
}

/// The first 16 bytes of HMAC-SHA-256 under `key` over the frame up to its
/// MAC, written with the nonces into the frame's 32-byte trailer: what
/// the C reference in server/README.md does.
fn seal(key: &[u8; 32], sn: u64, pn: u64, frame: &mut [u8]) {
    use hmac::{Hmac, Mac};
    let n = frame.len();
    frame[n - 32..n - 24].copy_from_slice(&sn.to_le_bytes());
    frame[n - 24..n - 16].copy_from_slice(&pn.to_le_bytes());
    let mut mac = <Hmac<sha2::Sha256> as Mac>::new_from_slice(key).unwrap();
    mac.update(&frame[..n - 16]);
    let tag = mac.finalize().into_bytes();
    frame[n - 16..].copy_from_slice(&tag[..16]);
}

/// A command frame of version 5 (80 bytes) pulling hard on cable 1.
fn command(seq: u64) -> [u8; 80] {
    let mut f = [0u8; 80];
    f[0..4].copy_from_slice(b"CTWN");
    f[4] = 5;
    f[5] = 2;
    f[8..16].copy_from_slice(&seq.to_le_bytes());
    for (i, force) in [80.0f64, 1.0, 1.0].iter().enumerate() {
        f[16 + 8 * i..24 + 8 * i].copy_from_slice(&force.to_le_bytes());
    }
    f
}

/// Forwards server ⇄ emulator, keeping a copy of each datagram by
/// direction (commands from the server, sensor frames from the plant).
struct Relay {
    front: UdpSocket,
    back: UdpSocket,
    server: Arc<Mutex<Option<SocketAddr>>>,
    commands: Arc<Mutex<Vec<Vec<u8>>>>,
    sensors: Arc<Mutex<Vec<Vec<u8>>>>,
    stop: Arc<AtomicBool>,
}

impl Relay {
    fn start(emulator: SocketAddr) -> Relay {
        let front = UdpSocket::bind("127.0.0.1:0").unwrap();
        let back = UdpSocket::bind("127.0.0.1:0").unwrap();
        back.connect(emulator).unwrap();
        let r = Relay {
            front,
            back,
            server: Arc::default(),
            commands: Arc::default(),
            sensors: Arc::default(),
            stop: Arc::default(),
        };
        let (f, b) = (r.front.try_clone().unwrap(), r.back.try_clone().unwrap());
        let (server, commands, stop) = (r.server.clone(), r.commands.clone(), r.stop.clone());
        f.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while !stop.load(Ordering::Relaxed) {
                if let Ok((n, from)) = f.recv_from(&mut buf) {
                    *server.lock().unwrap() = Some(from);
                    let _ = b.send(&buf[..n]);
                    commands.lock().unwrap().push(buf[..n].to_vec());
                }
            }
        });
        let (f, b) = (r.front.try_clone().unwrap(), r.back.try_clone().unwrap());
        let (server, sensors, stop) = (r.server.clone(), r.sensors.clone(), r.stop.clone());
        b.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = b.recv(&mut buf) {
                    if let Some(to) = *server.lock().unwrap() {
                        let _ = f.send_to(&buf[..n], to);
                    }
                    sensors.lock().unwrap().push(buf[..n].to_vec());
                }
            }
        });
        r
    }
}

/// The emulator, its stdout read for the address and the final counters.
struct Emulator {
    child: std::process::Child,
    addr: SocketAddr,
    lines: mpsc::Receiver<String>,
}

impl Drop for Emulator {
    /// A test that fails leaves no emulator behind.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Emulator {
    fn start(key: &std::path::Path, record: &std::path::Path) -> Emulator {
        let mut child = Command::new(BIN)
            .args(["emulate", "--listen", "127.0.0.1:0", "--plant-key"])
            .arg(key)
            .arg("--record")
            .arg(record)
            .env("RUST_LOG", "error")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let out = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let first = lines.recv_timeout(Duration::from_secs(60)).unwrap();
        let addr = first
            .split("udp://")
            .nth(1)
            .unwrap_or_else(|| panic!("{first}"))
            .trim()
            .parse()
            .unwrap();
        Emulator { child, addr, lines }
    }

    /// SIGTERM; the counters it printed when it stopped, by name.
    fn stop(mut self) -> std::collections::HashMap<String, u64> {
        Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        let line = loop {
            let l = self.lines.recv_timeout(Duration::from_secs(30)).unwrap();
            if let Some(rest) = l.strip_prefix("cabletwin emulate stopped:") {
                break rest.to_string();
            }
        };
        let _ = self.child.wait();
        let words: Vec<&str> = line.split_whitespace().collect();
        words
            .chunks(2)
            .map(|w| (w[0].to_string(), w[1].parse().unwrap()))
            .collect()
    }
}

/// The reflector's true position at each recorded time.
fn reflector(record: &std::path::Path) -> Vec<(f64, [f64; 3])> {
    read_record(record)
        .into_iter()
        .map(|r| (r.time, r.reflector))
        .collect()
}

/// Sends `frames` to `to` from `from`, paced (a few at a time, then a
/// millisecond) so no socket buffer overflows; returns how many.
fn send_all(from: &UdpSocket, to: SocketAddr, frames: &[Vec<u8>]) -> u64 {
    for (i, f) in frames.iter().enumerate() {
        from.send_to(f, to).unwrap();
        if i % 4 == 3 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    frames.len() as u64
}

#[tokio::test]
async fn strangers_replays_spoofs_and_wrong_keys_command_nothing() {
    let dir = temp_dir("link-auth");
    let key_file = dir.join("plant.key");
    keygen(&key_file);
    let record = dir.join("record.csv");
    let emu = Emulator::start(&key_file, &record);
    let relay = Relay::start(emu.addr);
    let plant = relay.front.local_addr().unwrap();
    let s = start_server(
        BIN,
        &[
            "--plant",
            &format!("udp://{plant}"),
            "--plant-key",
            key_file.to_str().unwrap(),
        ],
    )
    .await;
    let st = s
        .wait_for("/api/state", Duration::from_secs(20), |v| {
            v["time"].as_f64().unwrap_or(0.0) > 1.0 && v["link"].is_object()
        })
        .await;
    assert_eq!(st["mode"], "holding", "{st}");
    assert_eq!(st["link"]["rejected"], 0, "{st}");
    let server_at = relay.server.lock().unwrap().expect("the server said hello");

    // Where the server holds the reflector, before the attack.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = reflector(&record);
    let (t0, held) = *before.last().expect("rows");

    let attack = tokio::task::spawn_blocking({
        let (commands, sensors) = (relay.commands.clone(), relay.sensors.clone());
        let relay_front = relay.front.try_clone().unwrap();
        let relay_back = relay.back.try_clone().unwrap();
        let emu_at = emu.addr;
        move || {
            let (mut to_emu, mut to_server) = (0u64, 0u64);
            // Frames by probe, for the report.
            let mut kinds = std::collections::BTreeMap::<&str, u64>::new();
            let third = UdpSocket::bind("127.0.0.1:0").unwrap();
            let wrong = [0x5au8; 32];
            let well_known = [0u8; 32];
            for round in 0..12u64 {
                // A third host: hellos and commands under the well-known key
                // (guessed nonces), and under a wrong key.
                let mut frames = Vec::new();
                for i in 0..40u64 {
                    let seq = 1_000_000 + round * 100 + i;
                    let mut f = command(seq);
                    let pn = if i % 2 == 0 { 0 } else { seq };
                    seal(
                        if i % 4 < 2 { &well_known } else { &wrong },
                        seq,
                        pn,
                        &mut f,
                    );
                    frames.push(f.to_vec());
                }
                let n = send_all(&third, emu_at, &frames);
                *kinds
                    .entry("third_host_commands_guessed_nonces_well_known_or_wrong_key")
                    .or_default() += n;
                to_emu += n;
                // The captured command frames (past the hello), replayed from
                // the relay's own address (pinned) and from another port.
                let captured: Vec<Vec<u8>> = {
                    let c = commands.lock().unwrap();
                    c[50..].iter().rev().step_by(7).take(40).cloned().collect()
                };
                let n = send_all(&relay_back, emu_at, &captured);
                *kinds
                    .entry("commands_replayed_from_the_servers_spoofed_address")
                    .or_default() += n;
                to_emu += n;
                let n = send_all(&third, emu_at, &captured);
                *kinds
                    .entry("commands_replayed_from_a_third_host")
                    .or_default() += n;
                to_emu += n;
                // The captured sensor frames, to the server, from the plant's
                // (pinned) address and from another port; forged ones.
                let captured: Vec<Vec<u8>> = {
                    let c = sensors.lock().unwrap();
                    c[50..].iter().rev().step_by(7).take(40).cloned().collect()
                };
                let n = send_all(&relay_front, server_at, &captured);
                *kinds
                    .entry("sensors_replayed_from_the_plants_spoofed_address")
                    .or_default() += n;
                to_server += n;
                let n = send_all(&third, server_at, &captured);
                *kinds
                    .entry("sensors_replayed_from_a_third_host")
                    .or_default() += n;
                to_server += n;
                let mut forged: Vec<Vec<u8>> = captured.clone();
                for f in &mut forged {
                    seal(&wrong, 1, 2, f);
                }
                let n = send_all(&relay_front, server_at, &forged);
                *kinds
                    .entry("sensors_under_a_wrong_key_from_the_plants_address")
                    .or_default() += n;
                to_server += n;
                std::thread::sleep(Duration::from_millis(100));
            }
            (to_emu, to_server, kinds)
        }
    });
    // The burst is flagged while it lasts (the loop hands its link counters
    // over about once a second), and the cell held.
    let mut flagged = false;
    while !attack.is_finished() {
        let st = s.state().await;
        assert_eq!(st["mode"], "holding", "{st}");
        flagged |= st["link"]["rejecting"] == true;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (to_emu, to_server, kinds) = attack.await.unwrap();
    let st = s
        .wait_for("/api/state", Duration::from_secs(10), |v| {
            v["link"]["rejected"].as_u64() == Some(to_server)
        })
        .await;
    // `/api/timing` gets the loop's figures about once a second.
    let timing = s
        .wait_for("/api/timing", Duration::from_secs(10), |v| {
            v["link"]["rejected"].as_u64() == Some(to_server)
        })
        .await;
    assert!(flagged, "link.rejecting never set: {st}");
    assert_eq!(st["mode"], "holding", "{st}");
    assert_eq!(st["fault_reason"], serde_json::Value::Null, "{st}");
    assert_eq!(timing["link"]["rejected"], to_server, "{timing}");
    assert_eq!(st["link"]["rejected"], to_server, "{st}");

    let rows = reflector(&record);
    let worst = rows
        .iter()
        .filter(|(t, _)| *t >= t0)
        .map(|(_, p)| dist(*p, held))
        .fold(0.0, f64::max);
    let span = rows.last().unwrap().0 - t0;
    // The relay stops forwarding; once the loop's figures are handed over
    // again, every command the emulator applied must be one the server sent.
    relay.stop.store(true, Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = timing["control_ticks"].as_u64().unwrap();
    let timing = s
        .wait_for("/api/timing", Duration::from_secs(10), |v| {
            v["control_ticks"].as_u64().unwrap_or(0) > before + 1000
        })
        .await;
    let commands_sent = timing["link"]["commands_sent"].as_u64().unwrap();
    let counters = emu.stop();
    drop(s);
    println!(
        "link probes: {to_emu} frames to the emulator, {to_server} to the server, over {span:.2} s; \
         reflector within {:.3} mm of where the server held it; emulator {counters:?}",
        worst * 1e3
    );
    // The report (docs/results.md, `scripts/security.sh`).
    let report = serde_json::json!({
        "about": "server/tests/e2e_link_auth.rs: serve --plant udp (through a relay that records the frames) and cabletwin emulate, one --plant-key; a third socket sends 12 rounds of frames 0.1 s apart",
        "frames": kinds,
        "frames_to_the_emulator": to_emu,
        "frames_to_the_server": to_server,
        "seconds": span,
        "emulator": counters,
        "emulator_rejected_every_foreign_frame": counters["rejected"] == to_emu,
        "commands_applied": counters["commands"],
        "commands_the_server_sent": commands_sent,
        "commands_accepted_from_others": to_emu.saturating_sub(counters["rejected"]),
        "server_rejected": st["link"]["rejected"],
        "server_warned": flagged,
        "server_mode": st["mode"],
        "reflector_max_mm_from_held": worst * 1e3,
    });
    if let Ok(dir) = std::env::var("CABLETWIN_SECURITY_DIR") {
        let path = std::path::Path::new(&dir).join("security_link.json");
        std::fs::write(&path, format!("{report:#}\n")).expect("the report is written");
    }
    assert!(span > 1.0, "{span}");
    assert!(worst < 1e-3, "the reflector moved {worst} m");
    assert_eq!(counters["rejected"], to_emu, "{counters:?}");
    // Every command the emulator applied is one the server sent.
    assert!(
        counters["commands"] <= commands_sent,
        "{counters:?} {commands_sent}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_link_off_loopback_needs_a_key_and_a_key_file_open_to_others_is_refused() {
    let run = |args: &[&str]| {
        let out = Command::new(BIN)
            .args(args)
            .env("RUST_LOG", "error")
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} started");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--journal",
        "none",
        "--plant",
        "udp://192.0.2.1:9000",
    ]);
    assert!(
        e.contains("--plant udp://192.0.2.1:9000") && e.contains("--plant-key"),
        "{e}"
    );
    let e = run(&["emulate", "--listen", "0.0.0.0:0"]);
    assert!(
        e.contains("--listen 0.0.0.0:0") && e.contains("--plant-key"),
        "{e}"
    );
    let dir = temp_dir("link-key-mode");
    let key = dir.join("k");
    keygen(&key);
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = run(&[
        "emulate",
        "--listen",
        "127.0.0.1:0",
        "--plant-key",
        key.to_str().unwrap(),
    ]);
    assert!(
        e.contains(key.to_str().unwrap()) && e.contains("0644"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
