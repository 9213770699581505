//! End-to-end: `--rerun-save` writes a recording that rerun's own decoder
//! reads back, finished on SIGTERM.

use std::collections::BTreeMap;
use std::time::Duration;

use cabletwin_e2e::{start_server, temp_dir};
use serde_json::json;

use crate::BIN;

#[tokio::test]
async fn rrd_file_is_written_and_readable() {
    let dir = temp_dir("rrd");
    let path = dir.join("run.rrd");
    let mut s = start_server(
        BIN,
        &["--speed", "10", "--rerun-save", path.to_str().unwrap()],
    )
    .await;
    // A pick: the payloads are boxes in the scene, the held one at the reflector.
    s.submit(&json!({"waypoints": [
        {"target": [0.35, 0.0, 0.55], "action": "grip"},
        {"target": [0.35, 0.0, 0.6], "duration": 0.5},
    ]}))
    .await;
    let held = s
        .wait_for("/api/state", Duration::from_secs(30), |v| {
            v["payload"] == "a"
        })
        .await;
    assert_eq!(held["payload"], "a", "{held}");
    let t = held["time"].as_f64().unwrap();
    s.wait_for("/api/state", Duration::from_secs(30), |v| {
        v["time"].as_f64().unwrap() > t + 0.5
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
    let mut blueprint: Vec<String> = Vec::new();
    for msg in decoder {
        let msg = msg.expect("valid message");
        if let rerun::log::LogMsg::ArrowMsg(store, arrow) = msg {
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).expect("chunk");
            if store.kind() == rerun::StoreKind::Blueprint {
                blueprint.push(chunk.entity_path().to_string());
                continue;
            }
            *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    // The layout travels with the recording, with a camera on the cell.
    assert!(
        blueprint.iter().any(|e| e == "/viewport"),
        "no viewport in the blueprint: {blueprint:?}"
    );
    assert!(
        blueprint.iter().any(|e| e.ends_with("/EyeControls3D")),
        "no 3-D eye in the blueprint: {blueprint:?}"
    );
    for e in [
        "/world/pulleys",
        "/world/cables",
        "/world/reflector",
        "/world/reference",
        "/world/planned_path",
        "/world/payloads",
        "/world/payload_held",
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

/// `--rerun-serve` hosts the built-in web viewer next to the gRPC server,
/// both on ports of their own (0: any free one, so a Rerun viewer on the
/// default ports of this machine cannot fail the test); `/api/health` links
/// them (the web UI shows the link) and the page loads without any network.
#[tokio::test]
async fn rerun_serve_hosts_the_web_viewer() {
    let s = start_server(
        BIN,
        &[
            "--speed",
            "10",
            "--rerun-serve",
            "--rerun-grpc-port",
            "0",
            "--rerun-web-port",
            "0",
        ],
    )
    .await;
    let (status, h) = s.get("/api/health").await;
    assert_eq!(status, 200);
    let grpc = h["rerun_grpc_url"].as_str().expect("rerun_grpc_url");
    let port: u16 = grpc
        .strip_prefix("rerun+http://127.0.0.1:")
        .and_then(|r| r.strip_suffix("/proxy"))
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("not a proxy URL: {grpc}"));
    assert_ne!(port, 0, "the bound port, not the asked-for 0");
    let url = h["rerun_web_url"]
        .as_str()
        .expect("rerun_web_url")
        .to_string();
    let query = format!("/?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A{port}%2Fproxy");
    assert!(
        url.starts_with("http://127.0.0.1:") && url.ends_with(&query),
        "{url}"
    );
    assert!(!url.starts_with("http://127.0.0.1:0/"), "{url}");
    let page = s.http.get(&url).send().await.expect("the viewer answers");
    assert_eq!(page.status().as_u16(), 200);
    let html = page.text().await.unwrap();
    assert!(
        html.contains("re_viewer"),
        "not the viewer's page: {html:.200}"
    );
    // Without --rerun-serve there is no viewer to link.
    let plain = start_server(BIN, &["--speed", "10"]).await;
    let h = plain.get("/api/health").await.1;
    assert!(h["rerun_web_url"].is_null() && h["rerun_grpc_url"].is_null());
}

/// A busy `--rerun-grpc-port` stops the start with a message naming the flag
/// (the gRPC server itself would only log it in the background).
#[test]
fn busy_rerun_port_is_refused_naming_the_flag() {
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port().to_string();
    let err = cabletwin_e2e::serve_refused(
        BIN,
        &[
            "--rerun-serve",
            "--rerun-grpc-port",
            &port,
            "--rerun-web-port",
            "0",
        ],
    );
    assert!(
        err.contains("--rerun-grpc-port") && err.contains("busy"),
        "{err}"
    );
}
