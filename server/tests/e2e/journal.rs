//! End to end: the journal across restarts and crashes, the roles and the
//! audit, the WebSocket's message limit. The real binary on free ports,
//! each test with a journal in a temp dir of its own.
//!
//! The crash test kills the server with SIGKILL at a random moment of a
//! pick-and-place job under API load ([`KILLS`] times, or
//! `CABLETWIN_CRASH_KILLS`; `CABLETWIN_CRASH_SEED` replays a run), restarts
//! it on the same journal each time and checks that no goal a 2xx answered
//! is lost or duplicated, that ids only grow, that nothing is left open
//! (open goals are `aborted` with reason `server_restarted`), and that every
//! retried `Idempotency-Key` answered before is answered again with its
//! goal (200) and queues nothing.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cabletwin_e2e::{connect, start_server, temp_dir, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;

use crate::BIN;

/// Kills in the CI run.
const KILLS: usize = 100;

async fn post_keyed(s: &Server, key: &str, body: &Value) -> (u16, Value) {
    let r = s
        .http
        .post(format!("{}/api/goals", s.base))
        .header("Idempotency-Key", key)
        .json(body)
        .send()
        .await;
    match r {
        Ok(r) => {
            let status = r.status().as_u16();
            let v = r.json().await.unwrap_or(Value::Null);
            (status, v)
        }
        Err(_) => (0, Value::Null),
    }
}

fn is_terminal(g: &Value) -> bool {
    ["succeeded", "canceled", "aborted"].contains(&g["status"].as_str().unwrap_or(""))
}

/// A small xorshift: the crash moments, replayable from the seed.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// A goal sent with a key, and its answer if one came.
#[derive(Debug, Clone)]
struct Sent {
    key: String,
    body: Value,
    answer: Option<(u16, u64)>,
}

/// The final target of a goal body (how a goal is told from another).
fn final_target(body: &Value) -> Value {
    match body.get("waypoints") {
        Some(w) => w.as_array().unwrap().last().unwrap()["target"].clone(),
        None => body["target"].clone(),
    }
}

/// The pick-and-place job: payload a from its pad to a spot and back, as
/// an orchestrator posts it, goal after goal.
fn job_goals(pad: Value) -> Vec<Value> {
    let spot = json!([0.1, 0.25, 0.55]);
    let home = json!([0.0, 0.0, 0.7]);
    vec![
        json!({"waypoints": [{"target": pad, "action": "grip"}, {"target": spot, "action": "release"}, {"target": home}]}),
        json!({"waypoints": [{"target": spot, "action": "grip"}, {"target": pad, "action": "release"}, {"target": home}]}),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigkill_during_a_pick_and_place_job_loses_and_duplicates_no_goal() {
    let kills: usize = std::env::var("CABLETWIN_CRASH_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(KILLS);
    let seed: u64 = std::env::var("CABLETWIN_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
                | 1
        });
    eprintln!("crash test: {kills} kills, CABLETWIN_CRASH_SEED={seed}");
    let mut rng = Rng(seed);
    let dir = temp_dir("crash");
    let journal = dir.join("journal.sqlite");
    let journal = journal.to_str().unwrap().to_string();
    let args = ["--speed", "20", "--journal", journal.as_str()];
    // Every goal a 2xx answered: id -> (key, final target).
    let mut answered: BTreeMap<u64, (String, Value)> = BTreeMap::new();
    let mut last: Vec<Sent> = Vec::new();
    let mut restarted_aborts = 0usize;
    let mut retried = 0usize;
    let t0 = Instant::now();
    for round in 0..=kills {
        let s = start_server(BIN, &args).await;
        let max_before = answered.keys().next_back().copied().unwrap_or(0);
        // Nothing is left open by the kill before.
        let (status, list) = s.get("/api/goals").await;
        assert_eq!(status, 200, "{list}");
        for g in list.as_array().unwrap() {
            assert!(is_terminal(g), "round {round}: open after a restart: {g}");
            if g["reason"] == "server_restarted" {
                assert_eq!(g["status"], "aborted", "{g}");
            }
        }
        // Every goal answered in the round before is there, the same goal.
        for sent in &last {
            let Some((_, id)) = sent.answer else { continue };
            let (status, g) = s.get(&format!("/api/goals/{id}")).await;
            assert_eq!(status, 200, "round {round}: goal {id} lost: {g}");
            assert_eq!(g["id"], id);
            assert_eq!(
                g["target"],
                final_target(&sent.body),
                "goal {id} is another goal"
            );
            assert!(is_terminal(&g), "{g}");
            if g["reason"] == "server_restarted" {
                restarted_aborts += 1;
            }
        }
        // Every key of the round before, retried: the goal it took, or
        // (where no answer came) at most one goal.
        for sent in std::mem::take(&mut last) {
            let (status, g) = post_keyed(&s, &sent.key, &sent.body).await;
            retried += 1;
            match sent.answer {
                Some((_, id)) => {
                    assert_eq!(
                        status, 200,
                        "round {round}: key {} not deduplicated: {g}",
                        sent.key
                    );
                    assert_eq!(g["id"], id, "key {} answered another goal", sent.key);
                }
                None => {
                    assert!(
                        [200, 201, 409, 422].contains(&status),
                        "key {}: {status} {g}",
                        sent.key
                    );
                    if status == 201 || status == 200 {
                        let id = g["id"].as_u64().unwrap();
                        if status == 201 {
                            assert!(id > max_before, "id {id} reused (max before {max_before})");
                        }
                        match answered.get(&id) {
                            Some((k, _)) => assert_eq!(k, &sent.key, "goal {id} of two keys"),
                            None => {
                                answered.insert(id, (sent.key.clone(), final_target(&sent.body)));
                            }
                        }
                        // Asked again now: the same goal, nothing queued.
                        let (again, g2) = post_keyed(&s, &sent.key, &sent.body).await;
                        assert_eq!((again, &g2["id"]), (200, &g["id"]), "{g2}");
                    }
                }
            }
        }
        if round == kills {
            // The last restart: every goal ever answered is there.
            for (id, (_, target)) in &answered {
                let (status, g) = s.get(&format!("/api/goals/{id}")).await;
                assert_eq!(status, 200, "goal {id} lost: {g}");
                assert_eq!(&g["target"], target, "{g}");
                assert!(is_terminal(&g), "{g}");
            }
            break;
        }
        // Load: the job (one goal after another, waiting for each), moves
        // with keys from two more clients, readers; killed at a random moment.
        let (_, cell) = s.get("/api/payloads").await;
        let pad = cabletwin_e2e::payload(&cell, "a")["position"].clone();
        let ledger: Arc<Mutex<Vec<Sent>>> = Arc::default();
        let base = s.base.clone();
        let http = s.http.clone();
        let mut tasks = Vec::new();
        for client in 0..3 {
            let (ledger, http, base) = (ledger.clone(), http.clone(), base.clone());
            let job = job_goals(pad.clone());
            tasks.push(tokio::spawn(async move {
                for n in 0..20 {
                    let key = format!("r{round}-c{client}-{n}");
                    let body = if client == 0 {
                        job[n % 2].clone()
                    } else {
                        let x = 0.02 * (n % 5) as f64 - 0.04;
                        json!({"target": [x, 0.05 * client as f64 - 0.05, 0.7], "duration": 0.5})
                    };
                    // Its place in the ledger, taken under one lock: the
                    // other clients push theirs meanwhile.
                    let k = {
                        let mut l = ledger.lock().unwrap();
                        l.push(Sent {
                            key: key.clone(),
                            body: body.clone(),
                            answer: None,
                        });
                        l.len() - 1
                    };
                    let r = http
                        .post(format!("{base}/api/goals"))
                        .header("Idempotency-Key", &key)
                        .json(&body)
                        .send()
                        .await;
                    let Ok(r) = r else { return };
                    let status = r.status().as_u16();
                    let Ok(v) = r.json::<Value>().await else {
                        return;
                    };
                    if status == 201 || status == 200 {
                        let id = v["id"].as_u64().unwrap();
                        ledger.lock().unwrap()[k].answer = Some((status, id));
                        if client == 0 {
                            // The orchestrator waits for its goal.
                            let _ = http
                                .get(format!("{base}/api/goals/{id}?wait=5"))
                                .send()
                                .await;
                        }
                    }
                }
            }));
        }
        for path in ["/api/state", "/api/goals"] {
            let (http, base) = (http.clone(), base.clone());
            tasks.push(tokio::spawn(async move {
                loop {
                    if http.get(format!("{base}{path}")).send().await.is_err() {
                        return;
                    }
                }
            }));
        }
        tokio::time::sleep(Duration::from_millis(20 + rng.below(400))).await;
        let mut s = s;
        s.proc.kill();
        for t in tasks {
            t.abort();
            let _ = t.await;
        }
        last = ledger.lock().unwrap().clone();
        for sent in &last {
            if let Some((status, id)) = sent.answer {
                if status == 201 {
                    assert!(id > max_before, "round {round}: id {id} given again");
                    assert!(
                        answered
                            .insert(id, (sent.key.clone(), final_target(&sent.body)))
                            .is_none(),
                        "round {round}: goal {id} answered twice"
                    );
                } else {
                    assert_eq!(answered.get(&id).map(|(k, _)| k), Some(&sent.key));
                }
            }
        }
    }
    eprintln!(
        "crash test: {kills} kills in {:.1} s, {} goals answered (none lost or duplicated), \
         {restarted_aborts} found aborted server_restarted, {retried} keys retried",
        t0.elapsed().as_secs_f64(),
        answered.len()
    );
    assert!(answered.len() > kills, "too little load to mean anything");
    assert!(restarted_aborts > 0, "no kill caught a goal open");
}

#[tokio::test]
async fn a_restart_aborts_the_open_goal_keeps_its_id_and_answers_its_key() {
    let dir = temp_dir("restart");
    let journal = dir.join("j.sqlite");
    let args = ["--speed", "5", "--journal", journal.to_str().unwrap()];
    let body = json!({"target": [0.1, 0.0, 0.7], "duration": 5.0});
    let mut s = start_server(BIN, &args).await;
    let (status, g) = post_keyed(&s, "job-42", &body).await;
    assert_eq!(status, 201, "{g}");
    assert_eq!(g["id"], 1);
    s.proc.kill();
    let mut s = start_server(BIN, &args).await;
    let (status, g) = s.get("/api/goals/1").await;
    assert_eq!(status, 200, "{g}");
    assert_eq!(
        (&g["status"], &g["reason"]),
        (&json!("aborted"), &json!("server_restarted")),
        "{g}"
    );
    assert_eq!(g["target"], json!([0.1, 0.0, 0.7]));
    // The key still answers goal 1, and nothing is queued.
    let (status, again) = post_keyed(&s, "job-42", &body).await;
    assert_eq!((status, &again["id"]), (200, &json!(1)), "{again}");
    assert_eq!(s.state().await["active_goal"], Value::Null);
    // The next goal is 2, not 1 again.
    let (status, g2) = s.post("/api/goals", &body).await;
    assert_eq!((status, &g2["id"]), (201, &json!(2)), "{g2}");
    let (_, list) = s.get("/api/goals").await;
    let ids: Vec<u64> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, vec![1, 2]);
    // A clean stop leaves goal 2's end in the journal too.
    assert!(s.proc.terminate());
    let s = start_server(BIN, &args).await;
    let (_, g2) = s.get("/api/goals/2").await;
    assert!(is_terminal(&g2), "{g2}");
}

fn start_fails(args: &[&str]) -> String {
    let mut all = vec!["serve", "--listen", "127.0.0.1:0", "--no-spin"];
    all.extend_from_slice(args);
    cabletwin_e2e::refused(BIN, &all)
}

#[tokio::test]
async fn a_journal_that_cannot_be_opened_or_is_damaged_stops_the_start_and_is_left_as_it_is() {
    let dir = temp_dir("badjournal");
    let missing = dir.join("no/such/folder/j.sqlite");
    let e = start_fails(&["--journal", missing.to_str().unwrap()]);
    assert!(
        e.contains(missing.to_str().unwrap()) && e.contains("does not exist"),
        "{e}"
    );
    let foreign = dir.join("notes.txt");
    std::fs::write(&foreign, "shopping list\n".repeat(500)).unwrap();
    let e = start_fails(&["--journal", foreign.to_str().unwrap()]);
    assert!(
        e.contains("notes.txt") && e.contains("not a cabletwin journal"),
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(&foreign).unwrap(),
        "shopping list\n".repeat(500)
    );
    // A real journal with goals, then damaged in the middle.
    let journal = dir.join("j.sqlite");
    let args = ["--speed", "20", "--journal", journal.to_str().unwrap()];
    let mut s = start_server(BIN, &args).await;
    for k in 0..30 {
        s.submit(&json!({"target": [0.001 * k as f64, 0.0, 0.7], "duration": 0.2}))
            .await;
    }
    assert!(s.proc.terminate());
    let mut bytes = std::fs::read(&journal).unwrap();
    assert!(bytes.len() > 3 * 4096, "{} bytes", bytes.len());
    for b in &mut bytes[4096 + 100..3 * 4096] {
        *b = 0x5a;
    }
    std::fs::write(&journal, &bytes).unwrap();
    let e = start_fails(&args);
    assert!(e.contains(journal.to_str().unwrap()), "{e}");
    assert!(
        e.contains("integrity") || e.contains("not a cabletwin journal") || e.contains("malformed"),
        "{e}"
    );
    assert_eq!(std::fs::read(&journal).unwrap(), bytes, "left as it is");
    // A journal in use by another server.
    let other = dir.join("busy.sqlite");
    let _running = start_server(BIN, &["--journal", other.to_str().unwrap()]).await;
    let e = start_fails(&["--journal", other.to_str().unwrap()]);
    assert!(e.contains("another cabletwin server"), "{e}");
    // The viewer's token needs the operator's.
    let e = start_fails(&["--journal", "none", "--viewer-token", "v"]);
    assert!(e.contains("--viewer-token needs --token"), "{e}");
}

async fn call_as(
    s: &Server,
    token: Option<&str>,
    method: reqwest::Method,
    path: &str,
    body: Option<Value>,
) -> (u16, Value) {
    let mut b = s.http.request(method, format!("{}{path}", s.base));
    if let Some(t) = token {
        b = b.bearer_auth(t);
    }
    if let Some(body) = body {
        b = b.json(&body);
    }
    let r = b.send().await.unwrap();
    let status = r.status().as_u16();
    let text = r.text().await.unwrap();
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

#[tokio::test]
async fn a_viewer_reads_and_streams_but_every_change_is_refused_and_audited() {
    use reqwest::Method;
    let s = start_server(
        BIN,
        &[
            "--speed",
            "5",
            "--token",
            "op-t",
            "--viewer-token",
            "view-t",
        ],
    )
    .await;
    for path in [
        "/api/state",
        "/api/goals",
        "/api/gains",
        "/api/config",
        "/api/sim/faults",
    ] {
        assert_eq!(
            call_as(&s, Some("view-t"), Method::GET, path, None).await.0,
            200,
            "{path}"
        );
    }
    let goal = json!({"target": [0.1, 0.0, 0.7]});
    let changes = [
        (Method::POST, "/api/goals", Some(goal.clone())),
        (Method::POST, "/api/goals/preview", Some(goal.clone())),
        (Method::DELETE, "/api/goals/1", None),
        (Method::PATCH, "/api/gains", Some(json!({"integral": 0.0}))),
        (Method::POST, "/api/stop", None),
        (Method::POST, "/api/recover", None),
        (
            Method::POST,
            "/api/sim/faults",
            Some(json!({"sensor": "tracker", "index": 0, "kind": "beam_loss", "duration": 1})),
        ),
    ];
    for (m, path, body) in &changes {
        let (status, e) = call_as(&s, Some("view-t"), m.clone(), path, body.clone()).await;
        assert_eq!(
            (status, e["error"].as_str()),
            (403, Some("forbidden_role")),
            "{m} {path}: {e}"
        );
    }
    let (_, who) = call_as(&s, Some("view-t"), Method::GET, "/api/whoami", None).await;
    assert_eq!(who["role"], "viewer");
    assert_eq!(who["may_change"], false);
    let (_, who) = call_as(&s, Some("op-t"), Method::GET, "/api/whoami", None).await;
    assert_eq!(
        (&who["role"], &who["may_change"]),
        (&json!("operator"), &json!(true))
    );
    let (_, who) = call_as(&s, None, Method::GET, "/api/whoami", None).await;
    assert_eq!(who["role"], "anonymous");
    // The operator changes something.
    let (status, g) = call_as(
        &s,
        Some("op-t"),
        Method::POST,
        "/api/goals",
        Some(goal.clone()),
    )
    .await;
    assert_eq!(status, 201, "{g}");
    // The WebSocket: the viewer streams, its commands are refused.
    let mut ws = connect(&s.ws_url("?token=view-t")).await;
    let r = cabletwin_e2e::call(&mut ws, json!({"op": "stop", "seq": 7})).await;
    assert_eq!(
        (r["status"].as_u64(), r["body"]["error"].as_str()),
        (Some(403), Some("forbidden_role")),
        "{r}"
    );
    // A message over 64 KiB closes the connection with 1009.
    let big = format!(
        "{{\"op\":\"goal\",\"seq\":1,\"x\":\"{}\"}}",
        "a".repeat(70 * 1024)
    );
    ws.send(Message::Text(big.into())).await.unwrap();
    let code = loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("closed in time")
        {
            Some(Ok(Message::Close(Some(f)))) => break Some(u16::from(f.code)),
            Some(Ok(Message::Close(None))) | None | Some(Err(_)) => break None,
            Some(Ok(_)) => {}
        }
    };
    assert_eq!(code, Some(1009));
    // The audit: the operator's, oldest first; every refusal is in it.
    assert_eq!(
        call_as(&s, Some("view-t"), Method::GET, "/api/audit", None)
            .await
            .0,
        403
    );
    assert_eq!(
        call_as(&s, None, Method::GET, "/api/audit", None).await.0,
        401
    );
    let until = Instant::now() + Duration::from_secs(5);
    let audit = loop {
        let (status, a) =
            call_as(&s, Some("op-t"), Method::GET, "/api/audit?limit=1000", None).await;
        assert_eq!(status, 200, "{a}");
        // Refusals are counted: a record stands for `count` of them.
        let requests: u64 = a
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["count"].as_u64().unwrap_or(1))
            .sum();
        if requests >= changes.len() as u64 + 2 || Instant::now() > until {
            break a;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let records = audit.as_array().unwrap();
    // The viewer's refusals are counted, by source, method and code: one
    // record each with how many.
    let viewer: Vec<&Value> = records.iter().filter(|r| r["role"] == "viewer").collect();
    assert!(
        viewer.iter().all(|r| r["status"] == 403
            && r["summary"]
                .as_str()
                .unwrap()
                .starts_with("forbidden_role: ")
            && r["remote"] == "127.0.0.1"),
        "{audit:#}"
    );
    let viewer_refusals: u64 = viewer.iter().map(|r| r["count"].as_u64().unwrap()).sum();
    assert_eq!(viewer_refusals, changes.len() as u64 + 1, "{audit:#}");
    assert!(
        viewer.len() < changes.len(),
        "counted, not one record each: {audit:#}"
    );
    let created = records
        .iter()
        .find(|r| r["role"] == "operator" && r["status"] == 201)
        .expect("the goal");
    assert_eq!(created["method"], "POST");
    assert_eq!(created["path"], "/api/goals");
    assert_eq!(created["summary"], format!("goal {} active", g["id"]));
    assert!(
        created["remote"]
            .as_str()
            .unwrap()
            .starts_with("127.0.0.1:"),
        "{created}"
    );
    assert!(
        created["time"].as_str().unwrap().ends_with('Z'),
        "{created}"
    );
    let ws_refusal = records
        .iter()
        .find(|r| r["method"] == "WS")
        .expect("the WebSocket command");
    assert_eq!(ws_refusal["path"], "/api/ws stop");
    let ids: Vec<u64> = records.iter().map(|r| r["id"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:?}");
    let (_, since) = call_as(
        &s,
        Some("op-t"),
        Method::GET,
        &format!("/api/audit?since={}&limit=1", ids[0]),
        None,
    )
    .await;
    assert_eq!(since[0]["id"].as_u64(), Some(ids[1]));
    assert_eq!(
        call_as(&s, Some("op-t"), Method::GET, "/api/audit?limit=0", None)
            .await
            .0,
        422
    );
}
