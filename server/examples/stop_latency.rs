//! The stop's round trip under a full queue of long goals being planned
//! again (not a test; the figure of docs/results.md):
//!
//! ```text
//! cargo run --release -p cabletwin --example stop_latency -- [ROUNDS=30] [QUEUE=8] [json]
//! ```
//!
//! In one process, on loopback: the twin (simulated plant, real time) and
//! its API. Each round queues a goal `A` (0.1 m in 3 s) and QUEUE goals of
//! 100 waypoints each (50 s each) behind it, cancels `A` on its way and,
//! the moment `A` reads `canceled` (the goals thread has started to plan
//! the whole queue again from where `A` stopped, about 0.15 s a goal),
//! sends `POST /api/stop` and times its answer. Then it times how long the
//! goals thread took to drop the queue (every goal `canceled`) and waits
//! for the robot to rest. Before the rounds, as many stops of an idle
//! server, for comparison. Prints p50 / p99 / max of each in ms; with
//! `json`, one JSON object after the text (docs/results/stop_latency.json).

use std::time::{Duration, Instant};

use cabletwin::model::Config;
use cabletwin::twin::{Twin, TwinOptions};
use serde_json::{json, Value};

fn quantiles(mut v: Vec<f64>) -> Value {
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() as f64 - 1.0) * q).round() as usize];
    json!({"count": v.len(), "p50": at(0.5), "p99": at(0.99), "max": v[v.len() - 1]})
}

/// 100 legs around the cell's middle, 0.5 s each (the first 1 s).
fn long_goal() -> Value {
    let waypoints: Vec<Value> = (0..100)
        .map(|i| {
            let a = i as f64 * 0.3;
            let d = if i == 0 { 1.0 } else { 0.5 };
            json!({"target": [0.03 * a.cos(), 0.03 * a.sin(), 0.7], "duration": d})
        })
        .collect();
    json!({ "waypoints": waypoints })
}

struct Client {
    http: reqwest::Client,
    base: String,
}

impl Client {
    async fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<&Value>,
    ) -> (u16, Value) {
        let mut r = self.http.request(method, format!("{}{path}", self.base));
        if let Some(b) = body {
            r = r.json(b);
        }
        let resp = r.send().await.expect("the server answers");
        let status = resp.status().as_u16();
        (status, resp.json().await.unwrap_or(Value::Null))
    }

    async fn stop(&self) -> f64 {
        let t = Instant::now();
        let (status, body) = self
            .send(reqwest::Method::POST, "/api/stop", Some(&json!({})))
            .await;
        assert_eq!(status, 200, "stop: {body}");
        t.elapsed().as_secs_f64() * 1e3
    }

    async fn open_goals(&self) -> usize {
        let (_, goals) = self.send(reqwest::Method::GET, "/api/goals", None).await;
        goals
            .as_array()
            .map(|g| {
                g.iter()
                    .filter(|g| {
                        matches!(
                            g["status"].as_str(),
                            Some("queued" | "active" | "canceling")
                        )
                    })
                    .count()
            })
            .unwrap_or(0)
    }

    async fn rest(&self) {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(20) {
            let (_, s) = self.send(reqwest::Method::GET, "/api/state", None).await;
            if s["mode"] == "holding" && self.open_goals().await == 0 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        panic!("the robot did not come to rest");
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rounds: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(30);
    let queue: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let with_json = args.iter().any(|a| a == "json");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let twin = Twin::start(TwinOptions::simulated(
        Config::default()
            .validated()
            .expect("the built-in robot is valid"),
    ))
    .unwrap();
    let app = twin.app();
    let out = rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(cabletwin::run(listener, app.clone(), async move {
            let _ = rx.await;
        }));
        let c = Client {
            http: reqwest::Client::new(),
            base: format!("http://{addr}"),
        };
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut idle = Vec::new();
        for _ in 0..rounds {
            idle.push(c.stop().await);
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let long = long_goal();
        let (mut loaded, mut dropped, mut behind) = (Vec::new(), Vec::new(), Vec::new());
        for round in 0..rounds {
            let (status, a) = c
                .send(
                    reqwest::Method::POST,
                    "/api/goals",
                    Some(&json!({"target": [0.1, 0.0, 0.7], "duration": 3.0})),
                )
                .await;
            assert_eq!(status, 201, "{a}");
            let a = a["id"].as_u64().unwrap();
            for _ in 0..queue {
                let (status, g) = c
                    .send(reqwest::Method::POST, "/api/goals", Some(&long))
                    .await;
                assert_eq!(status, 201, "{g}");
            }
            c.send(reqwest::Method::DELETE, &format!("/api/goals/{a}"), None)
                .await;
            let t = Instant::now();
            loop {
                let (_, g) = c
                    .send(reqwest::Method::GET, &format!("/api/goals/{a}"), None)
                    .await;
                if g["status"] == "canceled" {
                    break;
                }
                assert!(t.elapsed() < Duration::from_secs(10), "round {round}: {g}");
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            loaded.push(c.stop().await);
            let t = Instant::now();
            // Goals still open at the answer: the goals thread was busy.
            let open = c.open_goals().await;
            behind.push(open as f64);
            while c.open_goals().await > 0 {
                assert!(t.elapsed() < Duration::from_secs(20), "the queue stays");
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            dropped.push(t.elapsed().as_secs_f64() * 1e3);
            c.rest().await;
        }
        let _ = tx.send(());
        let _ = server.await;
        json!({
            "rounds": rounds,
            "queue": queue,
            "waypoints": 100,
            "idle_stop_ms": quantiles(idle),
            "stop_ms": quantiles(loaded),
            "queue_dropped_after_ms": quantiles(dropped),
            "open_at_answer": quantiles(behind),
        })
    });
    twin.shutdown();
    println!(
        "stop's round trip, idle: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        out["idle_stop_ms"]["p50"].as_f64().unwrap(),
        out["idle_stop_ms"]["p99"].as_f64().unwrap(),
        out["idle_stop_ms"]["max"].as_f64().unwrap()
    );
    println!(
        "stop's round trip, {queue} goals of 100 waypoints being planned again: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; the queue dropped {:.0} ms (p50) after the answer",
        out["stop_ms"]["p50"].as_f64().unwrap(),
        out["stop_ms"]["p99"].as_f64().unwrap(),
        out["stop_ms"]["max"].as_f64().unwrap(),
        out["queue_dropped_after_ms"]["p50"].as_f64().unwrap()
    );
    if with_json {
        println!("{}", serde_json::to_string(&out).unwrap());
    }
}
