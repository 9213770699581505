//! Helpers for the end-to-end tests: start the real `cabletwin` binary (a
//! server on port 0, an emulator on UDP port 0), find the port it printed,
//! talk to it over HTTP, stop it.
//!
//! The tests themselves live in `server/tests/` (the modules of `e2e/` and
//! the `e2e_*.rs` binaries that need the machine to themselves): Cargo gives
//! the path of a crate's binary (`CARGO_BIN_EXE_cabletwin`) only to that
//! crate's own integration tests, so each test passes `env!(...)` to
//! [`start_server`]; this crate holds what they share. They use nothing but
//! the binary's command line, HTTP, WebSocket and UDP.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// A running child process of the binary.
pub struct Proc {
    child: Child,
    /// What the process printed as its address (`127.0.0.1:PORT`).
    pub addr: String,
}

impl Proc {
    /// Starts `bin ARGS` and waits (at most 60 s) until it prints `marker`;
    /// what follows the marker on that line is its address.
    pub fn spawn(bin: &str, args: &[&str], marker: &str) -> Proc {
        Self::spawn_logging_to(bin, args, marker, Stdio::inherit())
    }

    /// As [`Proc::spawn`], with the process's log (its stderr) going to
    /// `stderr`.
    pub fn spawn_logging_to(bin: &str, args: &[&str], marker: &str, stderr: Stdio) -> Proc {
        let mut child = Command::new(bin)
            .args(args)
            .env(
                "RUST_LOG",
                std::env::var("CABLETWIN_TEST_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {bin}: {e}"));
        let stdout = child.stdout.take().expect("stdout piped");
        let (tx, rx) = mpsc::channel();
        let want = marker.to_string();
        std::thread::spawn(move || {
            let mut sent = false;
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if !sent {
                    if let Some(rest) = line.split(&want).nth(1) {
                        let _ = tx.send(rest.trim().to_string());
                        sent = true;
                    }
                }
            }
        });
        let addr = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(a) => a,
            Err(_) => {
                let _ = child.kill();
                panic!("{bin} {args:?} did not print `{marker}` within 60 s");
            }
        };
        Proc { child, addr }
    }

    /// The OS process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends SIGTERM (graceful shutdown) and waits for the exit; returns
    /// whether the process exited with status 0.
    pub fn terminate(&mut self) -> bool {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return status.success(),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    return false;
                }
            }
        }
    }

    /// Kills the process at once (SIGKILL), as a crash would.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A running server and an HTTP client for it.
pub struct Server {
    /// The process.
    pub proc: Proc,
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// HTTP client.
    pub http: reqwest::Client,
    /// Token sent with [`Server::post`] and friends, if any.
    pub token: Option<String>,
}

/// Starts `bin serve --listen 127.0.0.1:0 --no-spin ARGS` and waits until it
/// prints its address and answers `GET /api/health`. Without `--journal` in
/// `args` the server keeps its journal in memory (`--journal none`), so
/// tests run in parallel never share one.
pub async fn start_server(bin: &str, args: &[&str]) -> Server {
    start(bin, args, false, Stdio::inherit()).await
}

/// As [`start_server`], its log (stderr) going to `stderr`.
pub async fn start_server_logging_to(bin: &str, args: &[&str], stderr: Stdio) -> Server {
    start(bin, args, false, stderr).await
}

/// As [`start_server`], in the server's real-time mode (without
/// `--no-spin`: memory locked, the control thread spinning on its own CPU
/// under SCHED_FIFO where the OS allows it), as a server driving hardware
/// runs: for a test whose plant runs in real time on the other side of the
/// UDP link, where a loop that misses its periods on a busy machine keeps
/// the robot from coming to rest.
pub async fn start_server_realtime(bin: &str, args: &[&str]) -> Server {
    start(bin, args, true, Stdio::inherit()).await
}

async fn start(bin: &str, args: &[&str], realtime: bool, stderr: Stdio) -> Server {
    let mut all: Vec<String> = ["serve", "--listen", "127.0.0.1:0"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if !realtime {
        all.push("--no-spin".to_string());
    }
    if !args.contains(&"--journal") {
        all.extend(["--journal".to_string(), "none".to_string()]);
    }
    all.extend(args.iter().map(|s| s.to_string()));
    let bin = bin.to_string();
    let proc = tokio::task::spawn_blocking(move || {
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        Proc::spawn_logging_to(&bin, &refs, "cabletwin listening on http://", stderr)
    })
    .await
    .expect("spawn");
    let base = format!("http://{}", proc.addr);
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(20))
        .build()
        .expect("client");
    let server = Server {
        proc,
        base,
        http,
        token: None,
    };
    let (status, body) = server.get("/api/health").await;
    assert_eq!(status, 200, "health: {body}");
    server
}

/// Starts `bin emulate --listen ADDR ARGS` and returns it with its UDP address.
pub fn start_emulator(bin: &str, listen: &str, args: &[&str]) -> Proc {
    let mut all = vec!["emulate", "--listen", listen];
    all.extend_from_slice(args);
    Proc::spawn(bin, &all, "cabletwin emulate listening on udp://")
}

/// [`start_emulator`] with the plant's thread in real time
/// (`--realtime-cpu 0`: pinned to CPU 0 under SCHED_FIFO where the OS
/// allows it; a [`start_server_realtime`] server's loop takes the last
/// CPU), as a real cell's drives are: a busy machine then cannot hold the
/// physics back while the server's commands run on, for a test that
/// measures what the cell does from the emulator's record. On one CPU it
/// is [`start_emulator`].
pub fn start_emulator_realtime(bin: &str, listen: &str, args: &[&str]) -> Proc {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut all = args.to_vec();
    if cpus >= 2 {
        all.extend(["--realtime-cpu", "0"]);
    }
    start_emulator(bin, listen, &all)
}

/// The host's steal on every CPU together (`/proc/stat`'s first line, its
/// eighth value), in USER_HZ ticks (100 a second on Linux); `None` where
/// it cannot be read (not Linux).
fn host_steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let line = stat.lines().next().filter(|l| l.starts_with("cpu "))?;
    line.split_whitespace().nth(8)?.parse().ok()
}

/// Waits, up to `at_most`, for a second in which the host took less than
/// a tenth of a second from this machine (steal, on a virtual machine)
/// while every CPU kept a 1 kHz deadline as the control loop does, before
/// a test takes again an attempt the machine spoiled: an attempt started
/// in a bad spell is likely spoiled too. The probe sleeps to each deadline
/// as the loop does: on this VM a CPU that halts and wakes a thousand
/// times a second lost 15-42 ticks a second to the host where one that
/// spins throughout lost 4-6 (an idle CPU asks for nothing and loses
/// nothing). Returns the ticks taken in the last second it measured
/// (`None`: nothing to read, no wait).
pub async fn quiet_host(at_most: Duration) -> Option<u64> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let start = std::time::Instant::now();
    loop {
        let took = tokio::task::spawn_blocking(move || {
            let before = host_steal_ticks()?;
            let keep_time = || {
                let t = Instant::now();
                let mut next = t;
                while t.elapsed() < Duration::from_secs(1) {
                    next += Duration::from_millis(1);
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                }
            };
            std::thread::scope(|s| {
                for _ in 1..cpus {
                    s.spawn(keep_time);
                }
                keep_time();
            });
            Some(host_steal_ticks()?.saturating_sub(before))
        })
        .await
        .ok()??;
        if took < 10 || start.elapsed() >= at_most {
            return Some(took);
        }
    }
}

async fn answer(r: reqwest::Result<reqwest::Response>) -> (u16, Value) {
    let r = r.expect("request");
    let status = r.status().as_u16();
    let text = r.text().await.expect("body");
    let v = serde_json::from_str(&text).unwrap_or(Value::String(text));
    (status, v)
}

impl Server {
    fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    fn auth(&self, b: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match &self.token {
            Some(t) => b.bearer_auth(t),
            None => b,
        }
    }

    /// GET, returning status and JSON body (a string if not JSON).
    pub async fn get(&self, path: &str) -> (u16, Value) {
        answer(self.http.get(self.url(path)).send().await).await
    }

    /// POST a JSON body (with the token, if set).
    pub async fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        answer(
            self.auth(self.http.post(self.url(path)).json(body))
                .send()
                .await,
        )
        .await
    }

    /// POSTs a goal to `/api/goals`, which must be accepted (201): the goal
    /// as the server answered it; panics with the answer otherwise.
    pub async fn submit(&self, goal: &Value) -> Value {
        let (status, g) = self.post("/api/goals", goal).await;
        assert_eq!(status, 201, "the goal {goal} was not accepted: {g}");
        g
    }

    /// POST raw bytes as `application/json` (with the token, if set).
    pub async fn post_raw(&self, path: &str, body: Vec<u8>) -> (u16, Value) {
        answer(
            self.auth(
                self.http
                    .post(self.url(path))
                    .header("content-type", "application/json")
                    .body(body),
            )
            .send()
            .await,
        )
        .await
    }

    /// PATCH a JSON body.
    pub async fn patch(&self, path: &str, body: &Value) -> (u16, Value) {
        answer(
            self.auth(self.http.patch(self.url(path)).json(body))
                .send()
                .await,
        )
        .await
    }

    /// DELETE.
    pub async fn delete(&self, path: &str) -> (u16, Value) {
        answer(self.auth(self.http.delete(self.url(path))).send().await).await
    }

    /// Any request, no token.
    pub async fn request(&self, method: reqwest::Method, path: &str) -> (u16, Value) {
        answer(self.http.request(method, self.url(path)).send().await).await
    }

    /// The state snapshot.
    pub async fn state(&self) -> Value {
        let (s, v) = self.get("/api/state").await;
        assert_eq!(s, 200, "state: {v}");
        v
    }

    /// Polls `GET path` until `done(body)` holds or `timeout` passes; returns
    /// the last body.
    pub async fn wait_for(
        &self,
        path: &str,
        timeout: Duration,
        done: impl Fn(&Value) -> bool,
    ) -> Value {
        let until = Instant::now() + timeout;
        loop {
            let (_, v) = self.get(path).await;
            if done(&v) || Instant::now() > until {
                return v;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
    }

    /// The WebSocket URL with a query string.
    pub fn ws_url(&self, query: &str) -> String {
        format!("ws://{}/api/ws{query}", self.proc.addr)
    }
}

/// The payload named `name` in a `GET /api/payloads` answer.
pub fn payload<'a>(list: &'a Value, name: &str) -> &'a Value {
    list.as_array()
        .expect("a list")
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no payload {name} in {list}"))
}

/// Reads a JSON `[x, y, z]`.
pub fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    [
        a[0].as_f64().expect("x"),
        a[1].as_f64().expect("y"),
        a[2].as_f64().expect("z"),
    ]
}

/// The standard error of `bin ARGS`, a run that must fail (a flag, a config
/// or a subcommand refused); panics naming the arguments where it succeeds.
pub fn refused<S: AsRef<std::ffi::OsStr>>(bin: &str, args: &[S]) -> String {
    let out = Command::new(bin)
        .args(args)
        .output()
        .expect("run the binary");
    let shown: Vec<_> = args.iter().map(|a| a.as_ref().to_string_lossy()).collect();
    assert!(!out.status.success(), "{shown:?} was accepted");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The standard error of `bin serve --journal none --listen 127.0.0.1:0
/// ARGS`, a server that must refuse to start (see [`refused`]).
pub fn serve_refused<S: AsRef<std::ffi::OsStr>>(bin: &str, args: &[S]) -> String {
    let mut all: Vec<std::ffi::OsString> =
        ["serve", "--journal", "none", "--listen", "127.0.0.1:0"]
            .iter()
            .map(Into::into)
            .collect();
    all.extend(args.iter().map(|a| a.as_ref().to_owned()));
    refused(bin, &all)
}

/// Euclidean distance.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A fresh empty folder under the system's temp dir.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cabletwin-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A WebSocket client of the server.
pub type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Opens a WebSocket to `url`.
pub async fn connect(url: &str) -> Ws {
    tokio_tungstenite::connect_async(url)
        .await
        .expect("connect")
        .0
}

/// Sends a command frame and waits (20 s at most) for the reply with its
/// `seq`, skipping the state frames in between.
pub async fn call(ws: &mut Ws, cmd: Value) -> Value {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let seq = cmd["seq"].clone();
    ws.send(Message::Text(cmd.to_string().into()))
        .await
        .unwrap();
    let until = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let msg = tokio::time::timeout_at(until.into(), ws.next())
            .await
            .expect("reply in time")
            .unwrap()
            .unwrap();
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v.get("reply_to") == Some(&seq) {
                return v;
            }
        }
    }
}
