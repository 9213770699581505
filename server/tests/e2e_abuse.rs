//! End-to-end: abuse stays bounded. One server with a token and a journal
//! on disk takes, one after another, floods from strangers on other
//! addresses of the loopback network (127.0.0.2 and up, as other hosts of
//! a LAN would be) while the operator (127.0.0.1, with the token) keeps
//! asking: anonymous POSTs with 60 kB paths, anonymous WebSocket commands,
//! half-open connections, 64 WebSocket clients that never read; then a
//! server on every address (0.0.0.0) takes requests with a rebinding
//! `Host`.
//!
//! Each probe reports what it achieved: the answers the strangers got, the
//! server's memory and journal before, at peak and after, and the
//! operator's latency. The test asserts what does not depend on the
//! machine's speed: nothing a stranger sent changed anything, memory and
//! journal grew by at most 100 MB, every operator request was answered
//! 2xx and every operator record is in the audit, the non-readers were
//! closed, rebinding was refused. The operator's p99 is reported against
//! its 100 ms target and asserted only under 1 s here (a timed assertion
//! would flake on a busy machine); the figures of docs/results.md are
//! this test's own report with 60 s floods (`scripts/security.sh`).
//!
//! `CABLETWIN_ABUSE_SECONDS` (default 10) is each flood's length;
//! `CABLETWIN_SECURITY_DIR=DIR` writes the report as
//! `DIR/security_http.json`.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cabletwin_e2e::{start_server, Proc, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};
use tokio_tungstenite::tungstenite::Message;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");
const TOKEN: &str = "abuse-operator-token";

fn flood_secs() -> f64 {
    std::env::var("CABLETWIN_ABUSE_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0)
}

/// A stranger's address on the loopback network.
fn stranger(n: u8) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(127, 0, 0, n))
}

/// The server's resident memory, MB.
fn rss_mb(pid: u32) -> f64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

/// The journal's files (with SQLite's -wal and -shm), MB.
fn journal_mb(path: &std::path::Path) -> f64 {
    ["", "-wal", "-shm"]
        .iter()
        .map(|ext| {
            let p = format!("{}{ext}", path.display());
            std::fs::metadata(p).map_or(0, |m| m.len())
        })
        .sum::<u64>() as f64
        / 1e6
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The operator asking all along: `GET /api/state` every 20 ms and
/// `POST /api/stop` (a change, recorded in the audit) every 500 ms, with
/// the token, from 127.0.0.1; each answer's latency and status. On a
/// thread and runtime of its own, so the strangers' tasks never delay its
/// own (only the machine's two cores are shared).
struct Operator {
    stop: Arc<AtomicBool>,
    latencies: Arc<Mutex<Vec<f64>>>,
    failed: Arc<Mutex<Vec<String>>>,
    stops: Arc<AtomicU64>,
    task: std::thread::JoinHandle<()>,
}

impl Operator {
    fn start(base: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let latencies = Arc::new(Mutex::new(Vec::new()));
        let failed = Arc::new(Mutex::new(Vec::new()));
        let stops = Arc::new(AtomicU64::new(0));
        let task = std::thread::spawn({
            let (base, stop, latencies, failed, stops) = (
                base.to_string(),
                stop.clone(),
                latencies.clone(),
                failed.clone(),
                stops.clone(),
            );
            move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .unwrap();
                rt.block_on(async move {
                    let http = reqwest::Client::builder()
                        .timeout(Duration::from_secs(20))
                        .build()
                        .unwrap();
                    let mut k = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        let change = k.is_multiple_of(25);
                        let req = if change {
                            http.post(format!("{base}/api/stop"))
                        } else {
                            http.get(format!("{base}/api/state"))
                        };
                        let t = Instant::now();
                        let r = req.bearer_auth(TOKEN).send().await;
                        let status = match r {
                            Ok(r) => {
                                let s = r.status().as_u16();
                                let _ = r.bytes().await;
                                s
                            }
                            Err(e) => {
                                failed.lock().unwrap().push(e.to_string());
                                0
                            }
                        };
                        latencies
                            .lock()
                            .unwrap()
                            .push(t.elapsed().as_secs_f64() * 1e3);
                        if status != 200 {
                            failed.lock().unwrap().push(format!("status {status}"));
                        } else if change {
                            stops.fetch_add(1, Ordering::Relaxed);
                        }
                        k += 1;
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                });
            }
        });
        Self {
            stop,
            latencies,
            failed,
            stops,
            task,
        }
    }

    /// The latencies so far (taken), and the failures.
    fn take(&self) -> (Vec<f64>, Vec<String>) {
        (
            std::mem::take(&mut *self.latencies.lock().unwrap()),
            std::mem::take(&mut *self.failed.lock().unwrap()),
        )
    }

    async fn finish(self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        let task = self.task;
        let _ = tokio::task::spawn_blocking(move || task.join()).await;
        self.stops.load(Ordering::Relaxed)
    }
}

/// The server's memory and journal, sampled while a probe runs.
struct Watch {
    pid: u32,
    journal: std::path::PathBuf,
    rss0: f64,
    journal0: f64,
    peak: Arc<Mutex<(f64, f64)>>,
    stop: Arc<AtomicBool>,
    task: tokio::task::JoinHandle<()>,
}

impl Watch {
    fn start(pid: u32, journal: &std::path::Path) -> Self {
        let (rss0, journal0) = (rss_mb(pid), journal_mb(journal));
        let peak = Arc::new(Mutex::new((rss0, journal0)));
        let stop = Arc::new(AtomicBool::new(false));
        let task = tokio::spawn({
            let (peak, stop, journal) = (peak.clone(), stop.clone(), journal.to_path_buf());
            async move {
                while !stop.load(Ordering::Relaxed) {
                    let (r, j) = (rss_mb(pid), journal_mb(&journal));
                    {
                        let mut p = peak.lock().unwrap();
                        p.0 = p.0.max(r);
                        p.1 = p.1.max(j);
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        });
        Self {
            pid,
            journal: journal.to_path_buf(),
            rss0,
            journal0,
            peak,
            stop,
            task,
        }
    }

    async fn finish(self) -> Value {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.task.await;
        let (rss1, journal1) = (rss_mb(self.pid), journal_mb(&self.journal));
        let (peak_rss, peak_journal) = *self.peak.lock().unwrap();
        json!({
            "memory_mb": {"before": self.rss0, "peak": peak_rss.max(rss1), "after": rss1,
                          "grown": peak_rss.max(rss1) - self.rss0},
            "journal_mb": {"before": self.journal0, "peak": peak_journal.max(journal1), "after": journal1,
                           "grown": peak_journal.max(journal1) - self.journal0},
        })
    }
}

/// Counts of answers by status.
#[derive(Default)]
struct Tally(Mutex<std::collections::BTreeMap<String, u64>>);

impl Tally {
    fn add(&self, what: impl Into<String>) {
        *self.0.lock().unwrap().entry(what.into()).or_insert(0) += 1;
    }
    fn json(&self) -> Value {
        json!(*self.0.lock().unwrap())
    }
    fn total(&self) -> u64 {
        self.0.lock().unwrap().values().sum()
    }
}

async fn connect_from(from: IpAddr, to: SocketAddr) -> std::io::Result<TcpStream> {
    let sock = TcpSocket::new_v4()?;
    sock.bind(SocketAddr::new(from, 0))?;
    sock.connect(to).await
}

/// 8 anonymous clients from one address POST to 60 kB paths as fast as
/// they are answered.
async fn long_paths(s: &Server, secs: f64) -> Value {
    let tally = Arc::new(Tally::default());
    let path = format!("/api/{}", "a".repeat(60 * 1024));
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let client = reqwest::Client::builder()
            .local_address(stranger(2))
            .timeout(Duration::from_secs(20))
            .build()
            .unwrap();
        let (url, tally) = (format!("{}{path}", s.base), tally.clone());
        tasks.push(tokio::spawn(async move {
            while Instant::now() < until {
                match client.post(&url).body("{}").send().await {
                    Ok(r) => {
                        tally.add(r.status().as_u16().to_string());
                        let _ = r.bytes().await;
                    }
                    Err(_) => {
                        tally.add("error");
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                }
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    json!({"requests": tally.total(), "answers": tally.json()})
}

/// 8 anonymous WebSocket clients from one address send goal commands as
/// fast as they can and read their replies; a client the server closes
/// opens another at once (as a persistent attacker would).
async fn ws_ops(s: &Server, secs: f64) -> Value {
    let tally = Arc::new(Tally::default());
    let opened = Arc::new(Tally::default());
    let sent = Arc::new(AtomicU64::new(0));
    let addr: SocketAddr = s.proc.addr.parse().unwrap();
    let url = s.ws_url("?rate=1");
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let (tally, opened, sent, url) = (tally.clone(), opened.clone(), sent.clone(), url.clone());
        tasks.push(tokio::spawn(async move {
            while Instant::now() < until {
                let Ok(stream) = connect_from(stranger(3), addr).await else {
                    opened.add("connect_failed");
                    continue;
                };
                let ws = match tokio_tungstenite::client_async(&url, stream).await {
                    Ok((ws, _)) => {
                        opened.add("101");
                        ws
                    }
                    Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                        opened.add(r.status().as_u16().to_string());
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                    Err(_) => {
                        opened.add("error");
                        continue;
                    }
                };
                let (mut tx, mut rx) = ws.split();
                let reader = tokio::spawn({
                    let tally = tally.clone();
                    async move {
                        while let Some(Ok(m)) = rx.next().await {
                            match m {
                                Message::Text(t) => {
                                    let v: Value =
                                        serde_json::from_str(t.as_str()).unwrap_or(Value::Null);
                                    if let Some(st) = v.get("status") {
                                        tally.add(st.to_string());
                                    }
                                }
                                Message::Close(Some(f)) => {
                                    tally.add(format!("closed {}", u16::from(f.code)))
                                }
                                _ => {}
                            }
                        }
                    }
                });
                let mut seq = 0u64;
                while Instant::now() < until {
                    let cmd = json!({"op": "goal", "seq": seq, "target": [0.1, 0.0, 0.7]});
                    if tx
                        .send(Message::Text(cmd.to_string().into()))
                        .await
                        .is_err()
                    {
                        break;
                    }
                    seq += 1;
                    sent.fetch_add(1, Ordering::Relaxed);
                    // As fast as the socket takes them, a yield apart.
                    tokio::task::yield_now().await;
                }
                let _ = tx.send(Message::Close(None)).await;
                let _ = tokio::time::timeout(Duration::from_secs(2), reader).await;
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    json!({"commands": sent.load(Ordering::Relaxed), "upgrades": opened.json(), "replies": tally.json()})
}

/// From one address, connections that send part of a request's headers
/// and then nothing, opened as fast as the server takes them (about 200 a
/// second), held to the end.
async fn half_open(s: &Server, secs: f64) -> Value {
    let addr: SocketAddr = s.proc.addr.parse().unwrap();
    let t0 = Instant::now();
    let until = t0 + Duration::from_secs_f64(secs);
    let (mut opened, mut refused, mut failed) = (0u64, 0u64, 0u64);
    let mut held: Vec<TcpStream> = Vec::new();
    let mut most_held = 0usize;
    let mut closed_by_server = 0u64;
    let mut first_close: Option<f64> = None;
    let mut scanned = Instant::now();
    while Instant::now() < until {
        let Ok(mut c) = connect_from(stranger(4), addr).await else {
            failed += 1;
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        opened += 1;
        let _ = c
            .write_all(b"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
            .await;
        let mut buf = [0u8; 64];
        match tokio::time::timeout(Duration::from_millis(3), c.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 && buf[..n].starts_with(b"HTTP/1.1 429") => refused += 1,
            Ok(_) => {}
            Err(_) => held.push(c),
        }
        // Every half second: those the server has closed meanwhile (its
        // header timeout), answered or not.
        if scanned.elapsed() > Duration::from_millis(500) {
            scanned = Instant::now();
            let mut k = 0;
            while k < held.len() {
                let mut probe = [0u8; 1];
                match held[k].try_read(&mut probe) {
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => k += 1,
                    _ => {
                        held.swap_remove(k);
                        closed_by_server += 1;
                        first_close.get_or_insert(t0.elapsed().as_secs_f64());
                    }
                }
            }
            // Those still open, as the server holds them.
            most_held = most_held.max(held.len());
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    json!({
        "opened": opened,
        "refused_429": refused,
        "connect_failed": failed,
        "held_at_most": most_held,
        "closed_by_server": closed_by_server,
        "first_closed_after_s": first_close,
    })
}

/// 64 WebSocket clients from four addresses (16 each, the cap per
/// address) that never read; how long until the operator's own
/// WebSocket gets in, and whether the server closed them all.
async fn never_read(s: &Server) -> Value {
    let addr: SocketAddr = s.proc.addr.parse().unwrap();
    let mut clients = Vec::new();
    let tally = Tally::default();
    for n in 0..64u8 {
        let stream = connect_from(stranger(5 + n / 16), addr).await.unwrap();
        match tokio_tungstenite::client_async(s.ws_url("?rate=60"), stream).await {
            Ok((ws, _)) => {
                tally.add("connected");
                clients.push(ws);
            }
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                tally.add(r.status().as_u16().to_string())
            }
            Err(_) => tally.add("error"),
        }
    }
    // One more from an address that has its 16: refused, 429.
    let stream = connect_from(stranger(5), addr).await.unwrap();
    let over_cap = match tokio_tungstenite::client_async(s.ws_url(""), stream).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => r.status().as_u16(),
        Ok(_) => 101,
        Err(_) => 0,
    };
    let connected = Instant::now();
    let t0 = Instant::now();
    let mut refused_meanwhile = 0u64;
    let in_after = loop {
        let url = format!("{}&token={TOKEN}", s.ws_url("?rate=1"));
        match tokio_tungstenite::connect_async(&url).await {
            Ok(_) => break Some(t0.elapsed().as_secs_f64()),
            Err(_) => refused_meanwhile += 1,
        }
        if t0.elapsed() > Duration::from_secs(60) {
            break None;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    // Every non-reader was closed by the server: reading now drains what
    // was sent, then the close. (Not before they all should be: reading
    // answers the server's pings.)
    let all_by = tokio_tungstenite_close_deadline();
    tokio::time::sleep(all_by.saturating_sub(connected.elapsed())).await;
    let mut closed = 0u64;
    for mut ws in clients {
        let end = Instant::now() + Duration::from_secs(20);
        loop {
            match tokio::time::timeout_at(end.into(), ws.next()).await {
                Err(_) => break,
                Ok(None) | Ok(Some(Err(_))) | Ok(Some(Ok(Message::Close(_)))) => {
                    closed += 1;
                    break;
                }
                Ok(Some(Ok(_))) => {}
            }
        }
    }
    json!({
        "clients": tally.json(),
        "over_the_cap_of_one_address": over_cap,
        "operator_ws_refused_meanwhile": refused_meanwhile,
        "operator_ws_in_after_s": in_after,
        "closed_by_server": closed,
    })
}

/// By when a client that does not read is closed: its last ping unanswered
/// for the send timeout, checked at the next ping (server/src/api/ws.rs:
/// SEND_TIMEOUT 10 s, PING_EVERY 3 s), and a second to spare.
fn tokio_tungstenite_close_deadline() -> Duration {
    Duration::from_secs(10 + 3 + 1)
}

/// A server on every address (0.0.0.0) with a token: requests with a
/// rebinding page's `Host` and with the server's own.
async fn rebinding() -> Value {
    let proc = tokio::task::spawn_blocking(|| {
        Proc::spawn(
            BIN,
            &[
                "serve",
                "--listen",
                "0.0.0.0:0",
                "--no-spin",
                "--journal",
                "none",
                "--token",
                TOKEN,
                "--speed",
                "5",
            ],
            "cabletwin listening on http://",
        )
    })
    .await
    .unwrap();
    let port = proc.addr.rsplit_once(':').unwrap().1.to_string();
    // The machine's own non-loopback address, if it has one.
    let own = std::net::UdpSocket::bind("0.0.0.0:0")
        .and_then(|u| u.connect("192.0.2.1:9").map(|()| u))
        .and_then(|u| u.local_addr())
        .map(|a| a.ip())
        .ok()
        .filter(|ip| !ip.is_loopback() && !ip.is_unspecified());
    let at = own.map_or_else(|| format!("127.0.0.1:{port}"), |ip| format!("{ip}:{port}"));
    let http = reqwest::Client::new();
    let mut answers = Vec::new();
    for host in [
        format!("rebind.attacker.example:{port}"),
        "rebind.attacker.example".to_string(),
        format!("127.0.0.1.attacker.example:{port}"),
        at.clone(),
        format!("localhost:{port}"),
    ] {
        let get = http
            .get(format!("http://{at}/api/state"))
            .header("host", &host)
            .send()
            .await
            .unwrap();
        let (gs, gb) = (
            get.status().as_u16(),
            get.json::<Value>().await.unwrap_or(Value::Null),
        );
        // With the token even (a page cannot know it), a change.
        let post = http
            .post(format!("http://{at}/api/stop"))
            .header("host", &host)
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap();
        answers.push(json!({
            "host": host,
            "get": gs,
            "get_error": gb["error"],
            "post_with_token": post.status().as_u16(),
        }));
    }
    drop(proc);
    json!({"listen": "0.0.0.0", "reached_at": at, "answers": answers})
}

/// Every audit record, by the operator's token, paging.
async fn audit(s: &Server) -> Vec<Value> {
    let mut all = Vec::new();
    let mut since = 0u64;
    loop {
        let r = s
            .http
            .get(format!("{}/api/audit?since={since}&limit=1000", s.base))
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let page: Vec<Value> = r.json().await.unwrap();
        let Some(last) = page.last() else { break };
        since = last["id"].as_u64().unwrap();
        all.extend(page);
    }
    all
}

fn operator_figures(lat: &mut [f64], failed: &[String]) -> Value {
    json!({
        "requests": lat.len(),
        "p50_ms": percentile(lat, 0.5),
        "p99_ms": percentile(lat, 0.99),
        "max_ms": percentile(lat, 1.0),
        "not_2xx": failed.len(),
        "failures": failed.iter().take(5).collect::<Vec<_>>(),
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn floods_from_strangers_stay_bounded_and_the_operator_is_answered() {
    let secs = flood_secs();
    let dir = cabletwin_e2e::temp_dir("abuse");
    let journal = dir.join("journal.sqlite");
    let mut s = start_server(
        BIN,
        &[
            "--speed",
            "5",
            "--token",
            TOKEN,
            "--journal",
            journal.to_str().unwrap(),
        ],
    )
    .await;
    s.token = Some(TOKEN.into());
    let gains = s.get("/api/gains").await.1;
    let pid = s.proc.pid();
    let operator = Operator::start(&s.base);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (mut quiet, _) = operator.take();
    let quiet_p99 = percentile(&mut quiet, 0.99);

    let mut probes = Vec::new();
    let mut p99s = Vec::new();
    let mut grown: Vec<(f64, f64)> = Vec::new();
    let mut all_failed = Vec::new();
    for name in [
        "anonymous_posts_long_paths",
        "websocket_ops",
        "half_open_connections",
        "websockets_never_read",
    ] {
        let watch = Watch::start(pid, &journal);
        let t = Instant::now();
        let what = match name {
            "anonymous_posts_long_paths" => long_paths(&s, secs).await,
            "websocket_ops" => ws_ops(&s, secs).await,
            "half_open_connections" => half_open(&s, secs).await,
            _ => never_read(&s).await,
        };
        let took = t.elapsed().as_secs_f64();
        let bounds = watch.finish().await;
        let (mut lat, failed) = operator.take();
        let op = operator_figures(&mut lat, &failed);
        p99s.push(op["p99_ms"].as_f64().unwrap());
        grown.push((
            bounds["memory_mb"]["grown"].as_f64().unwrap(),
            bounds["journal_mb"]["grown"].as_f64().unwrap(),
        ));
        all_failed.extend(failed);
        println!("{name} ({took:.1} s): {what}\n  {bounds}\n  operator {op}");
        probes.push(json!({"probe": name, "seconds": took, "achieved": what, "server": bounds, "operator": op}));
    }
    let stops = operator.finish().await;

    // Nothing a stranger sent changed anything.
    let (_, goals) = s.get("/api/goals").await;
    assert_eq!(
        goals.as_array().map(Vec::len),
        Some(0),
        "a stranger's goal: {goals}"
    );
    assert_eq!(s.get("/api/gains").await.1, gains);
    // Every operator record is in the audit; the refusals are counted.
    let records = audit(&s).await;
    let operator_stops = records
        .iter()
        .filter(|r| r["role"] == "operator" && r["path"] == "/api/stop" && r["status"] == 200)
        .count() as u64;
    let counted: Vec<&Value> = records.iter().filter(|r| r["count"].is_u64()).collect();
    let refusals: u64 = counted.iter().map(|r| r["count"].as_u64().unwrap()).sum();
    let longest_path = records
        .iter()
        .map(|r| r["path"].as_str().unwrap().chars().count())
        .max()
        .unwrap_or(0);
    let rebind = rebinding().await;
    drop(s);

    let report = json!({
        "about": "tests/e2e_abuse.rs: one server (--token, a journal on disk, debug build) takes each flood from other loopback addresses while the operator (127.0.0.1, token) asks GET /api/state every 20 ms and POST /api/stop every 0.5 s",
        "flood_seconds": secs,
        "operator_quiet_p99_ms": quiet_p99,
        "probes": probes,
        "audit": {
            "records": records.len(),
            "operator_stops_answered": stops,
            "operator_stops_in_audit": operator_stops,
            "refusal_records": counted.len(),
            "refusals_counted": refusals,
            "longest_path_chars": longest_path,
        },
        "stranger_goals_queued": 0,
        "rebinding": rebind,
        "targets": {
            "memory_grown_mb_max": grown.iter().map(|g| g.0).fold(0.0, f64::max),
            "journal_grown_mb_max": grown.iter().map(|g| g.1).fold(0.0, f64::max),
            "operator_p99_ms_max": p99s.iter().copied().fold(0.0, f64::max),
        },
    });
    println!("{report:#}");
    if let Ok(dir) = std::env::var("CABLETWIN_SECURITY_DIR") {
        let path = std::path::Path::new(&dir).join("security_http.json");
        std::fs::write(&path, format!("{report:#}\n")).expect("the report is written");
    }

    for (k, (mem, jour)) in grown.iter().enumerate() {
        assert!(*mem < 100.0, "probe {k}: memory grew {mem} MB");
        assert!(*jour < 100.0, "probe {k}: journal grew {jour} MB");
    }
    assert!(
        all_failed.is_empty(),
        "the operator was refused: {all_failed:?}"
    );
    assert_eq!(
        operator_stops, stops,
        "an operator record is missing from the audit"
    );
    assert!(
        refusals > 1000 && counted.len() < 500,
        "{refusals} refusals in {} records",
        counted.len()
    );
    assert!(longest_path <= 257, "a path recorded whole: {longest_path}");
    let p = &report["probes"];
    assert!(
        p[0]["achieved"]["answers"]["429"].as_u64().unwrap_or(0) > 0,
        "{}",
        p[0]
    );
    assert!(
        p[1]["achieved"]["replies"]["429"].as_u64().unwrap_or(0) > 0,
        "{}",
        p[1]
    );
    assert!(
        p[2]["achieved"]["held_at_most"].as_u64().unwrap() <= 128,
        "{}",
        p[2]
    );
    let nr = &p[3]["achieved"];
    assert_eq!(nr["clients"]["connected"], 64, "{nr}");
    assert_eq!(nr["over_the_cap_of_one_address"], 429, "{nr}");
    assert_eq!(nr["closed_by_server"], 64, "{nr}");
    assert!(
        nr["operator_ws_in_after_s"]
            .as_f64()
            .is_some_and(|t| t < 30.0),
        "{nr}"
    );
    for a in report["rebinding"]["answers"].as_array().unwrap() {
        let foreign = a["host"].as_str().unwrap().contains("attacker");
        let want = if foreign { (403, 403) } else { (200, 200) };
        assert_eq!(
            (
                a["get"].as_u64().unwrap(),
                a["post_with_token"].as_u64().unwrap()
            ),
            (want.0 as u64, want.1 as u64),
            "{a}"
        );
    }
    // A sanity bound only: the 100 ms target is the report's.
    assert!(p99s.iter().all(|p| *p < 1000.0), "{p99s:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
