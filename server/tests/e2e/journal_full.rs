//! End-to-end: no change without its record (issue 33, deliverable 5).
//! The journal's disk stops taking writes while the server runs: a change
//! is then refused (503 `journal_failed`, naming the journal's file) before
//! it takes effect; a stop is still answered.
//!
//! The disk: a journal on a tiny filesystem needs a mount (root and a
//! kernel that allows it), and a file made read-only changes nothing for a
//! connection already open (nor for root). The honest equivalent used here
//! is the file-size limit: `prlimit --fsize=1` on the running server makes
//! every write past a file's first byte fail (`EFBIG`, as `ENOSPC` on a
//! full disk), SQLite's commits included; the server is started with
//! SIGXFSZ ignored (inherited across `exec`), so the failed write is an
//! error, not the signal's kill.

use std::time::Duration;

use cabletwin_e2e::{temp_dir, Proc, Server};
use serde_json::json;

use crate::BIN;

/// `serve` with a journal file, SIGXFSZ ignored, its log on the piped
/// stdout (a log file would hit the limit too).
pub fn serve_with_journal(journal: &std::path::Path, extra: &str) -> Server {
    let cmd = format!(
        "trap '' XFSZ; exec {BIN} serve --listen 127.0.0.1:0 --no-spin --journal {} {extra} 2>&1",
        journal.display()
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

/// The disk takes no more writes of the server's.
pub fn disk_full(pid: u32) {
    let ok = std::process::Command::new("prlimit")
        .args(["--pid", &pid.to_string(), "--fsize=1"])
        .status()
        .expect("prlimit (util-linux)")
        .success();
    assert!(ok, "prlimit --fsize=1 on the server");
}

#[tokio::test]
async fn a_change_whose_record_cannot_be_committed_is_refused_and_changes_nothing() {
    let dir = temp_dir("journal-full");
    let journal = dir.join("journal.sqlite");
    let s = serve_with_journal(&journal, "");
    s.submit(&json!({"target": [0.05, 0.0, 0.7], "duration": 1.0}))
        .await;
    let (status, before) = s.get("/api/gains").await;
    assert_eq!(status, 200, "{before}");
    disk_full(s.proc.pid());
    let (status, e) = s.patch("/api/gains", &json!({"integral": 0.5})).await;
    assert_eq!(
        (status, e["error"].as_str()),
        (503, Some("journal_failed")),
        "{e}"
    );
    assert!(
        e["message"]
            .as_str()
            .unwrap_or("")
            .contains("journal.sqlite"),
        "names the journal: {e}"
    );
    assert_eq!(s.get("/api/gains").await.1, before, "the gains unchanged");
    let (status, e) = s
        .post("/api/goals", &json!({"target": [0.0, 0.0, 0.7]}))
        .await;
    assert_eq!(
        (status, e["error"].as_str()),
        (503, Some("journal_failed")),
        "{e}"
    );
    let (_, goals) = s.get("/api/goals").await;
    assert_eq!(
        goals.as_array().unwrap().len(),
        1,
        "nothing queued: {goals}"
    );
    let (status, e) = s
        .post(
            "/api/sim/faults",
            &json!({"sensor": "tracker", "index": 0, "kind": "beam_loss", "duration": 1}),
        )
        .await;
    assert_eq!(
        (status, e["error"].as_str()),
        (503, Some("journal_failed")),
        "{e}"
    );
    // A stop never waits on the journal.
    let (status, r) = s.post("/api/stop", &json!({})).await;
    assert_eq!(status, 200, "{r}");
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}
