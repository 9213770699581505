//! The journal's figures (docs/journal.md): restart to serving with a large
//! journal, the control loop's `tick_us` and the cost of `GET /api/state`
//! with the journal on and off.
//!
//! ```sh
//! cargo build -p cabletwin && cargo run -p cabletwin --example journal_bench -- \
//!     [--goals 100000] [--seconds 10] [--bin target/debug/cabletwin]
//! ```
//!
//! 1. Fills a journal in a temp folder with `--goals` finished goals (each
//!    with its status changes and an audit record), through the journal's
//!    own writer, as the goals thread and the handlers write them.
//! 2. Starts the real binary on it five times and on `--journal none` five
//!    times: wall time from spawn to the first `GET /api/health` answer.
//! 3. Serves under a load of goals (one posted with an Idempotency-Key every
//!    500 ms, each answered once on disk; their latency) for `--seconds`,
//!    with the journal and without, alternated three times: `GET
//!    /api/timing`'s `tick_us` and 2000 sequential `GET /api/state` (mean
//!    and p99 µs), idle and under the load.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cabletwin::goals::{GoalStatus, GoalView, Waypoint};
use cabletwin::journal::{now_rfc3339, AuditRecord, Journal};
use cabletwin::model::Frame;
use serde_json::{json, Value};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|k| args.get(k + 1).cloned())
}

fn fill(path: &std::path::Path, n: u64) {
    let t = Instant::now();
    let (j, _) = Journal::open(path, 1000).expect("open");
    let legs = vec![
        Waypoint {
            target: [0.3, 0.2, 0.35],
            duration: None,
            action: Some(cabletwin::model::Action::Grip),
        },
        Waypoint {
            target: [0.1, 0.25, 0.55],
            duration: None,
            action: Some(cabletwin::model::Action::Release),
        },
        Waypoint {
            target: [0.0, 0.0, 0.7],
            duration: Some(2.0),
            action: None,
        },
    ];
    for id in 1..=n {
        let mut g = GoalView::planned(
            legs.clone(),
            Frame::Reflector,
            &Default::default(),
            id as f64,
            &[],
        );
        g.id = id;
        j.goal(&g);
        g.status = GoalStatus::Active;
        g.started = Some(id as f64 + 0.1);
        j.goal(&g);
        g.status = GoalStatus::Succeeded;
        g.finished = Some(id as f64 + 5.0);
        g.final_error = Some(2e-5);
        j.goal(&g);
        j.audit(AuditRecord {
            id: 0,
            time: now_rfc3339(),
            role: "operator".into(),
            remote: "127.0.0.1:40000".into(),
            method: "POST".into(),
            path: "/api/goals".into(),
            status: 201,
            summary: format!("goal {id} active"),
            count: None,
        });
        if id % 5000 == 0 {
            j.durable_blocking().expect("written");
        }
    }
    j.durable_blocking().expect("written");
    j.close();
    let size = std::fs::metadata(path).map_or(0, |m| m.len())
        + std::fs::metadata(path.with_extension("sqlite-wal")).map_or(0, |m| m.len());
    println!(
        "filled {n} goals in {:.1} s ({:.0} MB with the WAL)",
        t.elapsed().as_secs_f64(),
        size as f64 / 1e6
    );
}

/// Spawns `bin serve` and returns it with its address once it prints it.
fn spawn(bin: &str, args: &[&str]) -> (Child, String) {
    let mut child = Command::new(bin)
        .args(["serve", "--listen", "127.0.0.1:0", "--no-spin"])
        .args(args)
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn");
    let out = child.stdout.take().unwrap();
    let mut lines = BufReader::new(out).lines();
    let addr = loop {
        let line = lines.next().expect("output").expect("line");
        if let Some(a) = line.split("listening on http://").nth(1) {
            break a.trim().to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    (child, addr)
}

fn stop(mut c: Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status();
    let _ = c.wait();
}

async fn restart_time(bin: &str, args: &[&str], http: &reqwest::Client) -> f64 {
    let t = Instant::now();
    let (child, addr) = spawn(bin, args);
    loop {
        if let Ok(r) = http.get(format!("http://{addr}/api/health")).send().await {
            if r.status() == 200 {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let s = t.elapsed().as_secs_f64();
    stop(child);
    s
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

async fn state_cost(http: &reqwest::Client, addr: &str) -> (f64, f64) {
    let mut us = Vec::with_capacity(2000);
    for _ in 0..2000 {
        let t = Instant::now();
        let r = http
            .get(format!("http://{addr}/api/state"))
            .send()
            .await
            .unwrap();
        let _ = r.bytes().await.unwrap();
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    (mean, pct(&mut us, 0.99))
}

async fn under_load(bin: &str, args: &[&str], seconds: f64, http: &reqwest::Client) -> Value {
    let (child, addr) = spawn(bin, args);
    let (idle_mean, idle_p99) = state_cost(http, &addr).await;
    let stop_at = Instant::now() + Duration::from_secs_f64(seconds);
    let poster = {
        let (http, addr) = (http.clone(), addr.clone());
        tokio::spawn(async move {
            let mut n = 0u64;
            let mut ms = Vec::new();
            while Instant::now() < stop_at {
                let x = 0.02 * (n % 5) as f64 - 0.04;
                let t = Instant::now();
                let r = http
                    .post(format!("http://{addr}/api/goals"))
                    .header("Idempotency-Key", format!("bench-{n}"))
                    .json(&json!({"target": [x, 0.0, 0.7], "duration": 1.0}))
                    .send()
                    .await;
                match r {
                    Ok(r) if r.status().is_success() => ms.push(t.elapsed().as_secs_f64() * 1e3),
                    Ok(r) => eprintln!(
                        "POST /api/goals: {} {}",
                        r.status(),
                        r.text().await.unwrap_or_default()
                    ),
                    Err(e) => eprintln!("POST /api/goals: {e}"),
                }
                n += 1;
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
            ms
        })
    };
    tokio::time::sleep(Duration::from_secs_f64(seconds / 2.0)).await;
    let (load_mean, load_p99) = state_cost(http, &addr).await;
    let mut post_ms = poster.await.unwrap();
    let goals = post_ms.len();
    let post_mean = post_ms.iter().sum::<f64>() / goals.max(1) as f64;
    let post_p99 = if goals > 0 {
        pct(&mut post_ms, 0.99)
    } else {
        0.0
    };
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let timing: Value = http
        .get(format!("http://{addr}/api/timing"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    stop(child);
    json!({
        "goals_posted": goals,
        "post_goal_ms": {"mean": (post_mean * 100.0).round() / 100.0, "p99": (post_p99 * 100.0).round() / 100.0},
        "tick_us": timing["tick_us"],
        "state_us_idle": {"mean": idle_mean.round(), "p99": idle_p99.round()},
        "state_us_under_load": {"mean": load_mean.round(), "p99": load_p99.round()},
    })
}

#[tokio::main]
async fn main() {
    let goals: u64 = arg("--goals")
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let seconds: f64 = arg("--seconds")
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let bin = arg("--bin").unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../target/debug/cabletwin").to_string()
    });
    let dir = std::env::temp_dir().join(format!("cabletwin-journal-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("journal.sqlite");
    fill(&path, goals);
    let http = reqwest::Client::new();
    let journal = path.to_str().unwrap();
    for (what, args) in [
        ("journal of the goals above", vec!["--journal", journal]),
        ("--journal none", vec!["--journal", "none"]),
    ] {
        let mut t = Vec::new();
        for _ in 0..5 {
            t.push(restart_time(&bin, &args, &http).await);
        }
        println!(
            "restart to serving, {what}: median {:.3} s, max {:.3} s",
            pct(&mut t.clone(), 0.5),
            pct(&mut t, 1.0)
        );
    }
    // Alternated, three times each: the machine is shared.
    for round in 0..3 {
        let fresh = dir.join(format!("load-{round}.sqlite"));
        for (what, args) in [
            ("journal", vec!["--journal", fresh.to_str().unwrap()]),
            ("none", vec!["--journal", "none"]),
        ] {
            let r = under_load(&bin, &args, seconds, &http).await;
            println!("under load, {what}: {r}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
