//! End-to-end: `--rerun-save` writes a recording that rerun's own decoder
//! reads back, finished on SIGTERM.

use std::collections::BTreeMap;
use std::time::Duration;

use cabletwin_e2e::{start_server, temp_dir};
use serde_json::json;

const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

#[tokio::test]
async fn rrd_file_is_written_and_readable() {
    let dir = temp_dir("rrd");
    let path = dir.join("run.rrd");
    let mut s = start_server(
        BIN,
        &["--speed", "10", "--rerun-save", path.to_str().unwrap()],
    )
    .await;
    let (status, _) = s
        .post(
            "/api/goals",
            &json!({"target": [0.05, 0.0, 0.7], "duration": 0.5}),
        )
        .await;
    assert_eq!(status, 201);
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["time"].as_f64().unwrap() > 1.5
    })
    .await;
    assert!(
        tokio::task::spawn_blocking(move || s.proc.terminate())
            .await
            .unwrap(),
        "clean exit on SIGTERM"
    );

    let file = std::io::BufReader::new(std::fs::File::open(&path).expect("rrd exists"));
    let decoder =
        rerun::external::re_log_encoding::DecoderApp::decode_eager(file).expect("rrd header");
    let mut rows: BTreeMap<String, usize> = BTreeMap::new();
    let mut blueprint_chunks = 0;
    for msg in decoder {
        let msg = msg.expect("valid message");
        if let rerun::log::LogMsg::ArrowMsg(store, arrow) = msg {
            if store.kind() == rerun::StoreKind::Blueprint {
                blueprint_chunks += 1;
                continue;
            }
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).expect("chunk");
            *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    // The layout travels with the recording.
    assert!(blueprint_chunks > 0, "no blueprint in the recording");
    for e in [
        "/world/pulleys",
        "/world/cables",
        "/world/reflector",
        "/world/reference",
        "/world/planned_path",
        "/plots/pendulum/theta",
        "/plots/forces/f1",
        "/plots/tracking_error/norm",
        "/plots/saturated",
    ] {
        assert!(
            rows.contains_key(e),
            "{e} missing; have {:?}",
            rows.keys().collect::<Vec<_>>()
        );
    }
    // 100 samples per simulated second for > 1.5 s.
    assert!(rows["/plots/forces/f1"] >= 150, "{rows:?}");
}

/// `--rerun-serve` hosts the built-in web viewer next to the gRPC server;
/// `/api/health` links it (the web UI shows the link) and the page loads
/// without any network.
#[tokio::test]
async fn rerun_serve_hosts_the_web_viewer() {
    let s = start_server(BIN, &["--speed", "10", "--rerun-serve"]).await;
    let (status, h) = s.get("/api/health").await;
    assert_eq!(status, 200);
    let url = h["rerun_web_url"]
        .as_str()
        .expect("rerun_web_url")
        .to_string();
    assert!(
        url.starts_with(
            "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A9876%2Fproxy"
        ),
        "{url}"
    );
    let page = s.http.get(&url).send().await.expect("the viewer answers");
    assert_eq!(page.status().as_u16(), 200);
    let html = page.text().await.unwrap();
    assert!(
        html.contains("re_viewer"),
        "not the viewer's page: {html:.200}"
    );
    // Without --rerun-serve there is no viewer to link.
    let plain = start_server(BIN, &["--speed", "10"]).await;
    assert!(plain.get("/api/health").await.1["rerun_web_url"].is_null());
}
