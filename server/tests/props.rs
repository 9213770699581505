//! Property tests on the request bodies and WebSocket commands, in process
//! (the real router and control loop, no sockets): no input panics, and an
//! input that is refused changes nothing (no goal queued, gains as they were).

use axum::body::Body;
use axum::http::{Method, Request};
use cabletwin::model::Config;
use cabletwin::twin::{Twin, TwinOptions};
use cabletwin::AppState;
use proptest::prelude::*;
use serde_json::{Map, Value};
use tower::ServiceExt;

fn twin() -> Twin {
    Twin::start(TwinOptions {
        speed: 5.0,
        ..TwinOptions::simulated(Config::default().validated().unwrap())
    })
    .expect("twin starts")
}

const KEYS: [&str; 18] = [
    "target",
    "duration",
    "waypoints",
    "frame",
    "op",
    "seq",
    "id",
    "position",
    "poles",
    "damping",
    "q",
    "r",
    "enabled",
    "integral",
    "reflector_integral",
    "highpass_hz",
    "lowpass_hz",
    "x",
];

fn json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        prop_oneof![any::<f64>(), -2.0f64..2.0]
            .prop_filter_map("finite", |f| serde_json::Number::from_f64(f)
                .map(Value::Number)),
        any::<i64>().prop_map(|i| Value::Number(i.into())),
        prop_oneof![
            Just("goal".to_string()),
            Just("cancel".to_string()),
            Just("gains".to_string()),
            Just("reflector".to_string()),
            Just("connection_point".to_string()),
            "[a-z_]{0,6}"
        ]
        .prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::vec((prop::sample::select(&KEYS[..]), inner), 0..6).prop_map(|kv| {
                Value::Object(
                    kv.into_iter()
                        .map(|(k, v)| (k.to_string(), v))
                        .collect::<Map<_, _>>(),
                )
            }),
        ]
    })
}

fn bodies() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        json().prop_map(|v| v.to_string().into_bytes()),
        prop::collection::vec(any::<u8>(), 0..64),
        // Goal-shaped, numbers anywhere (some valid, most not).
        (
            prop::array::uniform3(-5.0f64..5.0),
            prop::option::of(-2.0f64..10.0),
            prop::bool::ANY
        )
            .prop_map(|(t, d, cp)| {
                let mut o = serde_json::json!({"target": t});
                if let Some(d) = d {
                    o["duration"] = d.into();
                }
                if cp {
                    o["frame"] = "connection_point".into();
                }
                o.to_string().into_bytes()
            }),
    ]
}

struct Probe {
    goals: usize,
    gains: Value,
}

fn probe(app: &AppState) -> Probe {
    Probe {
        goals: app.services().goals.book.lock().unwrap().all().len(),
        gains: serde_json::to_value(&app.services().model.gains.lock().unwrap().gains).unwrap(),
    }
}

async fn send(app: &AppState, method: Method, path: &str, body: Vec<u8>) -> (u16, Value) {
    let req = Request::builder()
        .method(method)
        .uri(path)
        .header("content-type", "application/json")
        .body(Body::from(body))
        .unwrap();
    let res = cabletwin::api::router(app.clone())
        .oneshot(req)
        .await
        .unwrap();
    let status = res.status().as_u16();
    let bytes = axum::body::to_bytes(res.into_body(), 1 << 20)
        .await
        .unwrap();
    (
        status,
        serde_json::from_slice(&bytes).unwrap_or(Value::Null),
    )
}

fn check_refusal(before: &Probe, after: &Probe, status: u16, body: &Value, what: &str) {
    if status >= 400 {
        assert!(
            body["error"].is_string() && body["message"].is_string(),
            "{what}: no error body: {body}"
        );
        assert!(status < 500, "{what}: server error {status}: {body}");
        assert_eq!(
            before.goals, after.goals,
            "{what}: refused ({status}) but a goal was queued"
        );
        assert_eq!(
            before.gains, after.gains,
            "{what}: refused ({status}) but the gains changed"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn rest_bodies_never_panic_nor_change_state_when_refused(bodies in prop::collection::vec(bodies(), 1..4)) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        let t = twin();
        let app = t.app();
        rt.block_on(async {
            for b in bodies {
                for (m, p) in [(Method::POST, "/api/goals"), (Method::PATCH, "/api/gains")] {
                    let before = probe(&app);
                    let (status, body) = send(&app, m.clone(), p, b.clone()).await;
                    let after = probe(&app);
                    check_refusal(&before, &after, status, &body, &format!("{m} {p} {}", String::from_utf8_lossy(&b)));
                }
            }
        });
        t.shutdown();
    }

    #[test]
    fn ws_commands_never_panic_nor_change_state_when_refused(cmds in prop::collection::vec(prop_oneof![
        bodies(),
        (prop::sample::select(&["goal", "cancel", "stop", "gains", "recover", "x"][..]), json()).prop_map(|(op, mut v)| {
            if let Value::Object(o) = &mut v { o.insert("op".into(), op.into()); o.insert("seq".into(), 1.into()); }
            v.to_string().into_bytes()
        }),
    ], 1..5)) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        let t = twin();
        let app = t.app();
        rt.block_on(async {
            for c in cmds {
                let before = probe(&app);
                let reply = cabletwin::api::ws::command(
                    &app,
                    &c,
                    &cabletwin::api::auth::Caller {
                        role: cabletwin::api::auth::Role::Operator,
                        remote: "test".into(),
                    },
                )
                .await;
                let after = probe(&app);
                let status = reply["status"].as_u64().unwrap() as u16;
                assert!(reply.get("reply_to").is_some(), "{reply}");
                check_refusal(&before, &after, status, &reply["body"], &String::from_utf8_lossy(&c));
            }
        });
        t.shutdown();
    }
}
