//! End-to-end: the WebSocket stream and its commands.

use std::time::{Duration, Instant};

use cabletwin_e2e::{call, connect, start_server, Ws};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;

use crate::BIN;

/// Counts state frames (not replies) over `wall` of wall-clock time.
async fn count_frames(ws: &mut Ws, wall: Duration) -> (usize, Option<Value>) {
    let until = Instant::now() + wall;
    let mut n = 0;
    let mut last = None;
    while let Ok(Some(Ok(msg))) = tokio::time::timeout_at(until.into(), ws.next()).await {
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v.get("reply_to").is_none() {
                n += 1;
                last = Some(v);
            }
        }
    }
    (n, last)
}

/// Frames arrive near the requested rate. Loose bounds (±40 %): this checks
/// the decimation, not the machine's timing.
#[tokio::test]
async fn frames_arrive_at_the_requested_rate() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    for rate in [10.0, 40.0] {
        let mut ws = connect(&s.ws_url(&format!("?rate={rate}"))).await;
        // Skip the first frames (connection set-up).
        count_frames(&mut ws, Duration::from_millis(200)).await;
        let wall = Duration::from_secs(2);
        let (n, last) = count_frames(&mut ws, wall).await;
        let want = rate * wall.as_secs_f64();
        assert!(
            (n as f64) > 0.6 * want && (n as f64) < 1.4 * want,
            "rate {rate}: {n} frames in {wall:?}"
        );
        let last = last.unwrap();
        for f in [
            "time",
            "mode",
            "reflector",
            "cable_forces",
            "pendulum",
            "deadline_misses",
        ] {
            assert!(last.get(f).is_some(), "frame lacks {f}");
        }
    }
    // Default 30 Hz.
    let mut ws = connect(&s.ws_url("")).await;
    count_frames(&mut ws, Duration::from_millis(200)).await;
    let (n, _) = count_frames(&mut ws, Duration::from_secs(2)).await;
    assert!((36..=84).contains(&n), "default rate: {n} frames in 2 s");
    // A bad rate refuses the upgrade with an error body.
    let (status, e) = s.get("/api/ws?rate=-3").await;
    assert_eq!(status, 422, "{e}");
}

#[tokio::test]
async fn commands_answer_like_rest() {
    let s = start_server(BIN, &["--speed", "20", "--token", "tok"]).await;
    // Without the token: frames flow, commands are 401.
    let mut anon = connect(&s.ws_url("?rate=5")).await;
    let r = call(&mut anon, json!({"op": "stop", "seq": 1})).await;
    assert_eq!(r["status"], 401, "{r}");
    assert_eq!(r["body"]["error"], "unauthorized");
    // A wrong token refuses the upgrade.
    assert!(tokio_tungstenite::connect_async(s.ws_url("?token=nope"))
        .await
        .is_err());

    let mut ws = connect(&s.ws_url("?rate=5&token=tok")).await;
    let r = call(
        &mut ws,
        json!({"op": "goal", "seq": 7, "target": [0.05, 0.0, 0.7], "duration": 0.5}),
    )
    .await;
    assert_eq!(r["status"], 201, "{r}");
    let id = r["body"]["id"].as_u64().unwrap();
    let r = call(
        &mut ws,
        json!({"op": "goal", "seq": 8, "target": [9.0, 0.0, 0.7]}),
    )
    .await;
    assert_eq!(r["status"], 422, "{r}");
    assert!(r["body"]["error"].is_string());
    let r = call(&mut ws, json!({"op": "goal", "seq": 9, "target": "x"})).await;
    assert_eq!(r["status"], 400, "{r}");
    let r = call(&mut ws, json!({"op": "cancel", "seq": 10, "id": 4242})).await;
    assert_eq!(r["status"], 404, "{r}");
    let r = call(
        &mut ws,
        json!({"op": "gains", "seq": 11, "position": {"poles": [2.0, -1.0]}}),
    )
    .await;
    assert_eq!(r["status"], 422, "{r}");
    let r = call(&mut ws, json!({"op": "gains", "seq": 12, "integral": 0.5})).await;
    assert_eq!(r["status"], 200, "{r}");
    assert_eq!(r["body"]["integral"], 0.5);
    let r = call(&mut ws, json!({"op": "dance", "seq": "s"})).await;
    assert_eq!(r["status"], 400, "{r}");
    assert_eq!(r["reply_to"], "s");
    let r = call(&mut ws, json!({"op": "recover", "seq": 13})).await;
    assert_eq!(r["status"], 200, "{r}");
    let r = call(&mut ws, json!({"op": "cancel", "seq": 14, "id": id})).await;
    assert!(r["status"] == 200 || r["status"] == 409, "{r}");
    let r = call(&mut ws, json!({"op": "stop", "seq": 15})).await;
    assert_eq!(r["status"], 200, "{r}");
    // Not JSON: a reply with reply_to null and 400.
    ws.send(Message::Text("{oops".into())).await.unwrap();
    let r = call(&mut ws, json!({"op": "stop", "seq": 16})).await;
    assert_eq!(r["status"], 200);
    // REST sees what the WebSocket did.
    let (_, goals) = s.get("/api/goals").await;
    assert_eq!(
        goals.as_array().unwrap().len(),
        1,
        "only the valid goal was queued: {goals}"
    );
    assert_eq!(s.get("/api/gains").await.1["integral"], 0.5);
}

/// The WebSocket `goal` command takes the REST call's Idempotency-Key as
/// `idempotency_key`: a repeat answers the first goal (200) and queues
/// nothing; the same key over REST is the same key.
#[tokio::test]
async fn a_repeated_goal_command_with_one_idempotency_key_queues_once() {
    let s = start_server(BIN, &["--speed", "5"]).await;
    let mut ws = connect(&s.ws_url("?rate=1")).await;
    let goal = |seq: u64, key: Value| {
        json!({"op": "goal", "seq": seq, "idempotency_key": key,
               "target": [0.05, 0.0, 0.7], "duration": 1.0})
    };
    let first = call(&mut ws, goal(1, json!("orchestrator-7"))).await;
    assert_eq!(first["status"], 201, "{first}");
    let again = call(&mut ws, goal(2, json!("orchestrator-7"))).await;
    assert_eq!(again["status"], 200, "{again}");
    assert_eq!(again["body"]["id"], first["body"]["id"]);
    let bad = call(&mut ws, goal(3, json!(17))).await;
    assert_eq!(bad["status"], 400, "{bad}");
    assert_eq!(bad["body"]["error"], "invalid_idempotency_key");
    // One key space for REST and the WebSocket.
    let rest = s
        .http
        .post(format!("{}/api/goals", s.base))
        .header("Idempotency-Key", "orchestrator-7")
        .json(&json!({"target": [0.05, 0.0, 0.7], "duration": 1.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(rest.status().as_u16(), 200);
    let (_, goals) = s.get("/api/goals").await;
    assert_eq!(goals.as_array().unwrap().len(), 1, "{goals}");
}
