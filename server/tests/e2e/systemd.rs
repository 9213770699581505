//! End-to-end: the systemd protocol, without systemd. The server is
//! started as systemd starts a `Type=notify` unit with `WatchdogSec=`: a
//! datagram socket in `NOTIFY_SOCKET` (this test's) and `WATCHDOG_USEC`
//! (200 ms). It says `READY=1` once it serves, then `WATCHDOG=1` about every
//! 100 ms while its control loop is alive and on time; after the loop's
//! panic (the test hook) the pings stop, so systemd would restart it.

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use cabletwin_e2e::{temp_dir, Proc, Server};
use serde_json::json;

use crate::BIN;

/// The messages that arrive within `window`.
fn heard(sock: &UnixDatagram, window: Duration) -> Vec<String> {
    let until = Instant::now() + window;
    let mut out = Vec::new();
    let mut buf = [0u8; 512];
    while Instant::now() < until {
        if let Ok(n) = sock.recv(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).trim().to_string());
        }
    }
    out
}

#[tokio::test]
async fn ready_then_watchdog_pings_that_stop_with_the_loop() {
    let dir = temp_dir("systemd");
    let path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let cmd = format!(
        "NOTIFY_SOCKET={} WATCHDOG_USEC=200000 exec {BIN} serve --listen 127.0.0.1:0 \
         --no-spin --journal none --debug-hooks",
        path.display()
    );
    let proc = Proc::spawn("sh", &["-c", &cmd], "cabletwin listening on http://");
    let s = Server {
        base: format!("http://{}", proc.addr),
        proc,
        http: reqwest::Client::new(),
        token: None,
    };
    let first = heard(&sock, Duration::from_millis(1000));
    assert!(first.iter().any(|m| m == "READY=1"), "{first:?}");
    let pings = first.iter().filter(|m| *m == "WATCHDOG=1").count();
    assert!(pings >= 5, "about 10 pings a second while well: {first:?}");
    let (status, r) = s.post("/api/debug/loop", &json!({"hook": "panic"})).await;
    assert_eq!(status, 202, "{r}");
    // Let a ping already on its way arrive, then none.
    heard(&sock, Duration::from_millis(300));
    let after = heard(&sock, Duration::from_millis(600));
    assert!(
        !after.iter().any(|m| m == "WATCHDOG=1"),
        "pinged after the loop's panic: {after:?}"
    );
    assert_eq!(s.get("/api/health").await.0, 503);
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}
