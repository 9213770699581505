//! End-to-end: no web page of another site may drive the robot, and no
//! client may hold the server. Foreign `Origin`s on requests that change
//! something and on WebSocket upgrades, rebinding `Host`s, a non-loopback
//! listen without a token, the WebSocket client cap and command rate, slow
//! clients, and the token kept out of the log.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cabletwin_e2e::{start_server, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::{self, Message};

use crate::BIN;

/// One raw HTTP/1.1 request (`Connection: close`) with exactly these
/// headers; returns the status and the body as JSON.
async fn raw(
    s: &Server,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> (u16, Value) {
    let mut stream = TcpStream::connect(&s.proc.addr).await.expect("connect");
    let mut req = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if !body.is_empty() {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            body.len()
        ));
    }
    req.push_str("\r\n");
    req.push_str(body);
    stream.write_all(req.as_bytes()).await.unwrap();
    let mut answer = String::new();
    tokio::time::timeout(Duration::from_secs(20), stream.read_to_string(&mut answer))
        .await
        .expect("answer in time")
        .expect("read");
    let status: u16 = answer
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {answer:.200}"));
    let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    // Bodies come with a length or chunked; the JSON is the part in braces.
    let json = match (body.find(['{', '[']), body.rfind(['}', ']'])) {
        (Some(a), Some(b)) if b >= a => serde_json::from_str(&body[a..=b]).unwrap_or(Value::Null),
        _ => Value::Null,
    };
    (status, json)
}

/// What a child started with piped stdout printed first (its address line).
async fn first_output(child: &mut std::process::Child) -> String {
    let mut out = child.stdout.take().expect("stdout piped");
    tokio::task::spawn_blocking(move || {
        use std::io::Read;
        let mut buf = [0u8; 256];
        let n = out.read(&mut buf).unwrap_or(0);
        String::from_utf8_lossy(&buf[..n]).to_string()
    })
    .await
    .expect("reader")
}

/// The status and error body of a WebSocket upgrade the server refuses;
/// panics naming `what` if it is accepted.
async fn refused_upgrade<R>(req: R, what: &str) -> (u16, Value)
where
    R: IntoClientRequest + Unpin,
{
    match tokio_tungstenite::connect_async(req).await {
        Err(tungstenite::Error::Http(resp)) => {
            let body = resp.body().as_deref().unwrap_or(b"{}");
            (
                resp.status().as_u16(),
                serde_json::from_slice(body).unwrap(),
            )
        }
        other => panic!("{what} was not refused: {:?}", other.map(|c| c.1.status())),
    }
}

async fn goal_count(s: &Server) -> usize {
    let (status, goals) = s.get("/api/goals").await;
    assert_eq!(status, 200);
    goals.as_array().expect("list").len()
}

#[tokio::test]
async fn a_foreign_origin_may_read_but_not_drive_the_robot() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let own_host = s.proc.addr.clone();
    let own = format!("http://{own_host}");
    let goal = json!({"target": [0.02, 0.0, 0.7], "duration": 0.5}).to_string();
    let foreign = [
        ("Host", own_host.as_str()),
        ("Origin", "http://evil.example"),
    ];

    // Every kind of change is refused, and nothing changes.
    let (status, body) = raw(&s, "POST", "/api/goals", &foreign, &goal).await;
    assert_eq!(
        (status, body["error"].as_str()),
        (403, Some("forbidden_origin")),
        "{body}"
    );
    assert!(body["message"].as_str().unwrap().contains("evil.example"));
    let gains_before = s.get("/api/gains").await.1;
    let (status, _) = raw(&s, "PATCH", "/api/gains", &foreign, r#"{"integral": 1.0}"#).await;
    assert_eq!(status, 403);
    for (method, path) in [
        ("POST", "/api/stop"),
        ("POST", "/api/recover"),
        ("DELETE", "/api/goals/1"),
    ] {
        let (status, body) = raw(&s, method, path, &foreign, "").await;
        assert_eq!(
            (status, body["error"].as_str()),
            (403, Some("forbidden_origin")),
            "{method} {path}"
        );
    }
    for sneaky in ["null", "http://127.0.0.1", "http://127.0.0.1:1"] {
        let h = [("Host", own_host.as_str()), ("Origin", sneaky)];
        assert_eq!(
            raw(&s, "POST", "/api/goals", &h, &goal).await.0,
            403,
            "{sneaky}"
        );
    }
    assert_eq!(goal_count(&s).await, 0, "a refused goal was queued");
    assert_eq!(
        s.get("/api/gains").await.1,
        gains_before,
        "refused gains applied"
    );
    // Reading is no change: a foreign page may GET (the browser keeps the
    // answer from it without CORS headers).
    let (status, state) = raw(&s, "GET", "/api/state", &foreign, "").await;
    assert_eq!(status, 200);
    assert!(state["time"].is_number());

    // The server's own page, and clients with no Origin, drive it.
    let same = [("Host", own_host.as_str()), ("Origin", own.as_str())];
    let (status, body) = raw(&s, "POST", "/api/goals", &same, &goal).await;
    assert_eq!(status, 201, "{body}");
    s.submit(&json!({"target": [0.0, 0.0, 0.7]})).await;
    assert_eq!(goal_count(&s).await, 2);
}

#[tokio::test]
async fn allow_origin_trusts_a_named_origin_only() {
    let s = start_server(
        BIN,
        &["--speed", "5", "--allow-origin", "http://app.example:3000"],
    )
    .await;
    let host = s.proc.addr.clone();
    let goal = json!({"target": [0.02, 0.0, 0.7], "duration": 0.5}).to_string();
    let at = |o: &'static str| [("Host", host.clone()), ("Origin", o.to_string())];
    let h = at("http://app.example:3000");
    let refs: Vec<(&str, &str)> = h.iter().map(|(k, v)| (*k, v.as_str())).collect();
    assert_eq!(raw(&s, "POST", "/api/goals", &refs, &goal).await.0, 201);
    let h = at("http://app.example:3001");
    let refs: Vec<(&str, &str)> = h.iter().map(|(k, v)| (*k, v.as_str())).collect();
    assert_eq!(raw(&s, "POST", "/api/goals", &refs, &goal).await.0, 403);
    // A malformed flag is refused at start, naming it.
    let err = cabletwin_e2e::serve_refused(BIN, &["--allow-origin", "app.example"]);
    assert!(err.contains("--allow-origin app.example"), "{err}");
}

#[tokio::test]
async fn a_websocket_from_a_foreign_origin_is_refused() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let url = s.ws_url("");
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("origin", "http://evil.example".parse().unwrap());
    let (status, body) = refused_upgrade(req, "a foreign WebSocket").await;
    assert_eq!(
        (status, body["error"].as_str()),
        (403, Some("forbidden_origin")),
        "{body}"
    );
    // From the server's own origin (the web UI) the socket opens and drives.
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("origin", format!("http://{}", s.proc.addr).parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req)
        .await
        .expect("own origin");
    let cmd = json!({"op": "goal", "seq": 1, "target": [0.02, 0.0, 0.7], "duration": 0.5});
    ws.send(Message::Text(cmd.to_string().into()))
        .await
        .unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    let reply = loop {
        let msg = tokio::time::timeout_at(until.into(), ws.next())
            .await
            .expect("reply")
            .unwrap()
            .unwrap();
        // The server's pings (answered by the client library) are not JSON.
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(text.as_str()).unwrap();
        if v["reply_to"] == 1 {
            break v;
        }
    };
    assert_eq!(reply["status"], 201, "{reply}");
    assert_eq!(goal_count(&s).await, 1);
}

#[tokio::test]
async fn a_rebinding_host_is_refused_on_loopback() {
    let s = start_server(BIN, &["--speed", "5", "--allow-host", "robot.lab"]).await;
    let port = s.proc.addr.rsplit(':').next().unwrap().to_string();
    for host in [
        "evil.example",
        "127.0.0.1.evil.example",
        "localhost.evil.example",
    ] {
        let h = format!("{host}:{port}");
        let (status, body) = raw(&s, "GET", "/api/state", &[("Host", &h)], "").await;
        assert_eq!(
            (status, body["error"].as_str()),
            (403, Some("forbidden_host")),
            "{host}: {body}"
        );
        let (status, _) = raw(&s, "GET", "/", &[("Host", &h)], "").await;
        assert_eq!(status, 403, "the web UI too");
        let goal = json!({"target": [0.02, 0.0, 0.7]}).to_string();
        let o = format!("http://{h}");
        let (status, _) = raw(
            &s,
            "POST",
            "/api/goals",
            &[("Host", &h), ("Origin", &o)],
            &goal,
        )
        .await;
        assert_eq!(status, 403);
    }
    assert_eq!(goal_count(&s).await, 0);
    for host in ["localhost", "127.0.0.1", "[::1]", "robot.lab", "ROBOT.LAB"] {
        let h = format!("{host}:{port}");
        let (status, body) = raw(&s, "GET", "/api/state", &[("Host", &h)], "").await;
        assert_eq!(status, 200, "{host}: {body}");
    }
}

#[test]
fn an_open_lan_server_is_refused_without_a_token() {
    let err = cabletwin_e2e::refused(
        BIN,
        &["serve", "--journal", "none", "--listen", "0.0.0.0:0"],
    );
    assert!(
        err.contains("--token") && err.contains("--no-auth"),
        "{err}"
    );
}

#[tokio::test]
async fn an_open_lan_server_starts_with_no_auth_or_a_token() {
    for args in [&["--no-auth"][..], &["--token", "t0ken"][..]] {
        let mut all = vec!["--speed", "5"];
        all.extend_from_slice(args);
        // start_server listens on 127.0.0.1; this one on every interface.
        let mut child = Command::new(BIN)
            .args([
                "serve",
                "--journal",
                "none",
                "--listen",
                "0.0.0.0:0",
                "--no-spin",
            ])
            .args(&all)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let line = first_output(&mut child).await;
        let port = line
            .trim()
            .rsplit(':')
            .next()
            .and_then(|p| p.parse::<u16>().ok())
            .unwrap_or_else(|| panic!("{args:?}: no address in {line:?}"));
        let url = format!("http://127.0.0.1:{port}/api/health");
        let ok = reqwest::get(&url)
            .await
            .map(|r| r.status().as_u16())
            .unwrap_or(0);
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(ok, 200, "{args:?}");
    }
}

#[tokio::test]
async fn websocket_clients_are_capped_and_their_commands_rate_limited() {
    let s = start_server(BIN, &["--speed", "5", "--max-ws-clients", "2"]).await;
    let url = s.ws_url("?rate=1");
    let (mut a, _) = tokio_tungstenite::connect_async(&url).await.expect("first");
    let (b, _) = tokio_tungstenite::connect_async(&url)
        .await
        .expect("second");
    let (status, body) = refused_upgrade(&url, "a third client").await;
    assert_eq!(
        (status, body["error"].as_str()),
        (503, Some("too_many_clients")),
        "{body}"
    );
    // A closed client gives its place back.
    drop(b);
    let mut third = None;
    for _ in 0..100 {
        if let Ok((ws, _)) = tokio_tungstenite::connect_async(&url).await {
            third = Some(ws);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        third.is_some(),
        "the place of a closed client was not given back"
    );

    // 200 commands at once: a burst is answered, the rest 429 and not run.
    let n = 200;
    for seq in 0..n {
        let cmd = json!({"op": "cancel", "seq": seq, "id": 999_999});
        a.send(Message::Text(cmd.to_string().into())).await.unwrap();
    }
    let (mut limited, mut answered) = (0, 0);
    let until = Instant::now() + Duration::from_secs(30);
    while limited + answered < n {
        let msg = tokio::time::timeout_at(until.into(), a.next())
            .await
            .expect("replies")
            .unwrap()
            .unwrap();
        // The server's pings (answered by the client library) are not JSON.
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(text.as_str()).unwrap();
        if v.get("reply_to").is_none() {
            continue;
        }
        assert!(v["reply_to"].as_u64().is_some_and(|q| q < n), "{v}");
        match v["status"].as_u64() {
            Some(429) => {
                assert_eq!(v["body"]["error"], "too_many_requests", "{v}");
                limited += 1;
            }
            Some(404) => answered += 1,
            _ => panic!("unexpected reply {v}"),
        }
    }
    assert!(answered >= 40, "the burst was not let through: {answered}");
    assert!(
        limited > 0,
        "no command was rate limited ({answered} answered)"
    );
}

#[tokio::test]
async fn slow_clients_are_cut_off_and_hold_nothing() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let t0 = Instant::now();
    // Headers that never end, and a body that never comes.
    let mut headers = TcpStream::connect(&s.proc.addr).await.unwrap();
    headers
        .write_all(b"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        .await
        .unwrap();
    let mut body = TcpStream::connect(&s.proc.addr).await.unwrap();
    body.write_all(
        b"POST /api/goals HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{",
    )
    .await
    .unwrap();
    // Meanwhile the server answers everyone else.
    assert_eq!(s.get("/api/health").await.0, 200);
    let mut buf = Vec::new();
    let closed = tokio::time::timeout(Duration::from_secs(40), headers.read_to_end(&mut buf)).await;
    assert!(
        closed.is_ok(),
        "a client that never ends its headers was kept"
    );
    let mut answer = String::new();
    tokio::time::timeout(Duration::from_secs(40), body.read_to_string(&mut answer))
        .await
        .expect("a client that never ends its body was kept")
        .unwrap();
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer:.200}");
    assert!(answer.contains(r#""error":"timeout""#), "{answer}");
    // Neither was cut off at once: both had their time (10 s).
    assert!(t0.elapsed() >= Duration::from_secs(5), "{:?}", t0.elapsed());
    // On a connection of its own: the shared client's pooled one has idled
    // those same 10 s, and the server closes idle keep-alive connections then.
    let (status, goals) = raw(&s, "GET", "/api/goals", &[("Host", "127.0.0.1")], "").await;
    assert_eq!((status, goals.as_array().map(Vec::len)), (200, Some(0)));
}

#[tokio::test]
async fn the_token_is_never_logged() {
    let log = std::env::temp_dir().join(format!("cabletwin-token-log-{}", std::process::id()));
    let secret = "s3cr3t-t0ken-that-must-not-show";
    let mut child = Command::new(BIN)
        .args([
            "serve",
            "--journal",
            "none",
            "--listen",
            "127.0.0.1:0",
            "--no-spin",
            "--speed",
            "5",
            "--token",
            secret,
        ])
        .env("RUST_LOG", "trace")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let line = first_output(&mut child).await;
    let addr = line.trim().rsplit("http://").next().unwrap().to_string();
    let http = reqwest::Client::new();
    let r = http
        .post(format!("http://{addr}/api/goals"))
        .bearer_auth(secret)
        .json(&json!({"target": [0.02, 0.0, 0.7]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let wrong = http
        .post(format!("http://{addr}/api/stop"))
        .bearer_auth(format!("{secret}x"))
        .send()
        .await
        .unwrap();
    assert_eq!(wrong.status().as_u16(), 401);
    let (mut ws, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws?token={secret}"))
            .await
            .expect("ws");
    ws.send(Message::Text(
        json!({"op": "stop", "seq": 1}).to_string().into(),
    ))
    .await
    .unwrap();
    let _ = tokio::time::timeout(Duration::from_secs(5), ws.next()).await;
    drop(ws);
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
    let text = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    assert!(
        text.contains("request"),
        "the trace log is empty: {text:.300}"
    );
    assert!(!text.contains(secret), "the token is in the log");
}
