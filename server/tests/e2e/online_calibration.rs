//! End-to-end: the simulated plant's true values changed while it runs
//! (`PATCH /api/sim/plant`), and the on-line calibration
//! (`GET /api/calibration/online`, `POST /api/calibration/online/apply`)
//! flagging a pulley that moved during a run of goals, proposing a
//! correction and applying it.

use std::time::{Duration, Instant};

use cabletwin_e2e::{start_server, vec3, Server};
use serde_json::{json, Value};

use crate::BIN;

/// Runs a goal to `target` and waits for its end (whatever it is).
async fn go(s: &Server, target: [f64; 3]) -> Value {
    let (st, g) = s.post("/api/goals", &json!({ "target": target })).await;
    assert_eq!(st, 201, "{g}");
    let id = g["id"].as_u64().unwrap();
    let (st, done) = s.get(&format!("/api/goals/{id}?wait=30")).await;
    assert_eq!(st, 200, "{done}");
    done
}

/// Every bad patch names what is wrong and changes nothing; a good one
/// shows in `GET /api/config`'s `plant` (the model stays) and in what the
/// encoders read.
#[tokio::test]
async fn a_plant_patch_is_validated_shown_and_read_by_the_sensors() {
    let s = start_server(BIN, &["--journal", "none"]).await;
    let before = s.get("/api/config").await.1;
    for (body, status, code, needle) in [
        (json!({"l": -0.3}), 422, "invalid_plant", "plant.l"),
        (json!({"m2": 0.0}), 422, "invalid_plant", "plant.m2"),
        (
            json!({"pulleys": [[0, 0, 2], [1, 0, 2], [2, 0, 2]]}),
            422,
            "invalid_plant",
            "plant.pulleys",
        ),
        (json!({"rod": 0.3}), 400, "invalid_body", "rod"),
        (json!({"l": "long"}), 400, "invalid_body", "string"),
        (json!([0.3]), 400, "invalid_body", "object"),
    ] {
        let (st, e) = s.patch("/api/sim/plant", &body).await;
        assert_eq!(st, status, "{body}: {e}");
        assert_eq!(e["error"], code, "{body}: {e}");
        let message = e["message"].as_str().unwrap();
        assert!(message.contains(needle), "{body}: {message}");
    }
    assert_eq!(
        s.get("/api/config").await.1,
        before,
        "a refused patch changed the config"
    );

    let lengths = |v: &Value| vec3(&v["cable_lengths"]);
    let settled = s.state().await;
    let (st, plant) = s
        .patch(
            "/api/sim/plant",
            &json!({"cable_offsets": [0.002, 0.0, 0.0]}),
        )
        .await;
    assert_eq!(st, 200, "{plant}");
    assert_eq!(plant["cable_offsets"], json!([0.002, 0.0, 0.0]));
    assert_eq!(plant["l"], before["plant"]["l"], "{plant}");
    let cfg = s.get("/api/config").await.1;
    assert_eq!(cfg["plant"], plant);
    assert_eq!(
        cfg["cable_offsets"], before["cable_offsets"],
        "the model moved"
    );
    // The encoder counts from its new zero (the estimate follows it: the
    // connection point it puts moves, the robot does not).
    let t0 = settled["time"].as_f64().unwrap();
    let after = s
        .wait_for("/api/state", Duration::from_secs(5), |v| {
            v["time"].as_f64().unwrap() > t0 + 0.5
        })
        .await;
    let (a, b) = (lengths(&settled), lengths(&after));
    assert!(
        (b[0] - a[0] - 0.002).abs() < 2e-4 && (b[1] - a[1]).abs() < 2e-4,
        "cable lengths {a:?} -> {b:?}"
    );
    let audit = s.get("/api/audit?limit=1000").await.1;
    assert!(
        audit.to_string().contains("plant: cable_offsets"),
        "{audit}"
    );
}

/// A pulley moved half a millimetre while goals run is flagged, a
/// correction proposed and applied at rest; after it the model fits
/// again and nothing is proposed.
#[tokio::test]
async fn a_pulley_moved_during_goals_is_flagged_and_its_correction_applied() {
    let s = start_server(BIN, &["--journal", "none", "--speed", "4"]).await;
    let (st, online) = s.get("/api/calibration/online").await;
    assert_eq!(st, 200, "{online}");
    assert_eq!(online["proposal"], false, "{online}");
    assert_eq!(online["parameters"].as_array().unwrap().len(), 12);
    let (st, e) = s.post("/api/calibration/online/apply", &json!({})).await;
    assert_eq!((st, e["error"].as_str()), (409, Some("no_proposal")), "{e}");

    let cfg = s.get("/api/config").await.1;
    let home = vec3(&s.state().await["reflector"]);
    let spots = [
        [home[0] - 0.2, home[1] + 0.2, home[2] - 0.1],
        [home[0] + 0.3, home[1] - 0.2, home[2] + 0.05],
        home,
    ];
    for spot in spots {
        go(&s, spot).await;
    }
    let online = s.get("/api/calibration/online").await.1;
    assert_eq!(online["flagged"], false, "a correct cell flagged: {online}");
    assert!(online["readings"].as_u64().unwrap() > 0, "{online}");

    let mut pulleys = cfg["plant"]["pulleys"].clone();
    pulleys[1][1] = json!(pulleys[1][1].as_f64().unwrap() + 3.5e-4);
    pulleys[1][2] = json!(pulleys[1][2].as_f64().unwrap() - 3.5e-4);
    let (st, p) = s
        .patch("/api/sim/plant", &json!({ "pulleys": pulleys }))
        .await;
    assert_eq!(st, 200, "{p}");
    let moved_at = s.state().await["time"].as_f64().unwrap();

    // Goals go on (those the estimator now sees swinging end aborted);
    // the estimate is read after each.
    let mut flagged_at = None;
    let mut proposed = None;
    let until = Instant::now() + Duration::from_secs(60);
    'goals: while Instant::now() < until {
        for spot in spots {
            go(&s, spot).await;
            let o = s.get("/api/calibration/online").await.1;
            let now = s.state().await["time"].as_f64().unwrap();
            if o["flagged"] == true && flagged_at.is_none() {
                flagged_at = Some(o["since"].as_f64().unwrap());
            }
            if o["proposal"] == true {
                proposed = Some((now, o));
                break 'goals;
            }
        }
    }
    let flagged_at = flagged_at.expect("flagged");
    assert!(
        flagged_at > moved_at && flagged_at - moved_at <= 10.0,
        "flagged {:.1} s after the move",
        flagged_at - moved_at
    );
    let (at, o) = proposed.expect("a proposal within a minute of wall time");
    assert!(
        at - moved_at <= 60.0,
        "proposed {:.1} s after",
        at - moved_at
    );
    assert!(o["reason"].as_str().unwrap().contains("apply"), "{o}");
    let p = o["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "cable_offsets[1]" || p["name"] == "pulleys[1][2]")
        .unwrap();
    assert!(p["sigma"].as_f64().unwrap() > 0.0, "{p}");

    let (st, model) = s.post("/api/calibration/online/apply", &json!({})).await;
    assert_eq!(st, 200, "{model}");
    assert_ne!(model["pulleys"], cfg["pulleys"], "the model did not change");
    let after = s.get("/api/calibration/online").await.1;
    assert_eq!(
        (after["flagged"].as_bool(), after["proposal"].as_bool()),
        (Some(false), Some(false)),
        "{after}"
    );
    // The model fits again: goals settle, nothing flagged.
    for spot in spots {
        let g = go(&s, spot).await;
        assert_eq!(g["status"], "succeeded", "{g}");
    }
    let after = s.get("/api/calibration/online").await.1;
    assert_eq!(after["flagged"], false, "{after}");
    let audit = s.get("/api/audit?limit=1000").await.1;
    assert!(
        audit.to_string().contains("on-line calibration applied"),
        "{audit}"
    );
}
