//! The same operations through REST, the WebSocket and OPC UA answer alike
//! and leave alike records in the audit: the transports are adapters over
//! [`crate::ops`], so a limit, a rule or a summary cannot differ between
//! them. Each transport gets a twin of its own, started alike, and the same
//! script of commands.

use axum::body::Body;
use axum::http::Request;
use opcua::types::Variant;
use serde_json::{json, Value};
use tower::ServiceExt;

use crate::journal::store;
use crate::model::Config;
use crate::opcua::methods::{self, status_of, Method};
use crate::ops::Token;
use crate::ops::{ApiError, Caller, Role};
use crate::twin::{Twin, TwinOptions};
use crate::AppState;

const OPERATOR: &str = "operator-token";
const VIEWER: &str = "viewer-token";

/// A twin on the built-in robot; with tokens for REST (whose role is the
/// request's token), without for the transports handed a role.
fn twin(tokens: bool) -> Twin {
    Twin::start(TwinOptions {
        token: tokens.then(|| Token::new(OPERATOR)).flatten(),
        viewer_token: tokens.then(|| Token::new(VIEWER)).flatten(),
        ..TwinOptions::simulated(Config::default().validated().expect("the built-in robot"))
    })
    .expect("the twin starts")
}

/// One step of the script: the WebSocket op and its fields, the REST
/// request that is its twin, and the OPC UA method (where there is one).
struct Step {
    op: &'static str,
    fields: Value,
    rest: (&'static str, String, Option<Value>),
    opcua: Option<(Method, Vec<Variant>)>,
    role: Role,
}

fn step(
    op: &'static str,
    fields: Value,
    rest: (&'static str, &str, Option<Value>),
    opcua: Option<(Method, Vec<Variant>)>,
) -> Step {
    Step {
        op,
        fields,
        rest: (rest.0, rest.1.to_string(), rest.2),
        opcua,
        role: Role::Operator,
    }
}

fn script() -> Vec<Step> {
    let target = || Variant::from(vec![0.1f64, 0.0, 0.7]);
    let mut viewer_stop = step("stop", json!({}), ("POST", "/api/stop", None), None);
    viewer_stop.role = Role::Viewer;
    vec![
        // A goal, queued (its id is 1 on every twin).
        step(
            "goal",
            json!({"waypoints": [{"target": [0.1, 0.0, 0.7], "duration": 2.0, "action": null}]}),
            (
                "POST",
                "/api/goals",
                Some(
                    json!({"waypoints": [{"target": [0.1, 0.0, 0.7], "duration": 2.0, "action": null}]}),
                ),
            ),
            Some((
                Method::MoveTo,
                vec![target(), Variant::Double(2.0), Variant::from("")],
            )),
        ),
        // Outside the workspace: refused by the planner, nothing queued.
        step(
            "goal",
            json!({"waypoints": [{"target": [5.0, 0.0, 0.7], "duration": null, "action": null}]}),
            (
                "POST",
                "/api/goals",
                Some(
                    json!({"waypoints": [{"target": [5.0, 0.0, 0.7], "duration": null, "action": null}]}),
                ),
            ),
            Some((
                Method::MoveTo,
                vec![
                    Variant::from(vec![5.0f64, 0.0, 0.7]),
                    Variant::Double(0.0),
                    Variant::from(""),
                ],
            )),
        ),
        // A duration the goal refuses.
        step(
            "goal",
            json!({"waypoints": [{"target": [0.1, 0.0, 0.7], "duration": 1000.0, "action": null}]}),
            (
                "POST",
                "/api/goals",
                Some(
                    json!({"waypoints": [{"target": [0.1, 0.0, 0.7], "duration": 1000.0, "action": null}]}),
                ),
            ),
            Some((
                Method::MoveTo,
                vec![target(), Variant::Double(1000.0), Variant::from("")],
            )),
        ),
        step(
            "cancel",
            json!({"id": 99}),
            ("DELETE", "/api/goals/99", None),
            Some((Method::Cancel, vec![Variant::UInt64(99)])),
        ),
        step(
            "cancel",
            json!({"id": 1}),
            ("DELETE", "/api/goals/1", None),
            Some((Method::Cancel, vec![Variant::UInt64(1)])),
        ),
        step(
            "stop",
            json!({}),
            ("POST", "/api/stop", None),
            Some((Method::Stop, vec![])),
        ),
        step(
            "recover",
            json!({}),
            ("POST", "/api/recover", None),
            Some((Method::Recover, vec![])),
        ),
        viewer_stop,
        // Only REST and the WebSocket carry these.
        step(
            "gains",
            json!({"integral": -1.0}),
            ("PATCH", "/api/gains", Some(json!({"integral": -1.0}))),
            None,
        ),
        step(
            "fault",
            json!({"sensor": "encoder", "index": 3, "kind": "stuck", "duration": 1.0}),
            (
                "POST",
                "/api/sim/faults",
                Some(json!({"sensor": "encoder", "index": 3, "kind": "stuck", "duration": 1.0})),
            ),
            None,
        ),
        step(
            "fault",
            json!({"sensor": "tracker", "index": 2, "kind": "beam_loss", "duration": 0.5}),
            (
                "POST",
                "/api/sim/faults",
                Some(
                    json!({"sensor": "tracker", "index": 2, "kind": "beam_loss", "duration": 0.5}),
                ),
            ),
            None,
        ),
        step(
            "calibration_apply",
            json!({"id": 7}),
            ("POST", "/api/calibration/7/apply", None),
            None,
        ),
        step(
            "preview",
            json!({"target": [0.1, 0.0, 0.7], "mass": 1000.0}),
            (
                "POST",
                "/api/goals/preview",
                Some(json!({"target": [0.1, 0.0, 0.7], "mass": 1000.0})),
            ),
            None,
        ),
    ]
}

/// What a transport answered: the status and the error code (or, for a
/// success, the body's `id` where it has one).
type Answer = (u16, String);

fn of_body(status: u16, body: &Value) -> Answer {
    if status >= 400 {
        (status, body["error"].as_str().unwrap_or("?").to_string())
    } else {
        (status, body["id"].to_string())
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Transport {
    Rest,
    WebSocket,
    OpcUa,
}

async fn rest(app: &AppState, s: &Step) -> Answer {
    let token = if s.role == Role::Operator {
        OPERATOR
    } else {
        VIEWER
    };
    let (method, path, body) = &s.rest;
    let req = Request::builder()
        .method(*method)
        .uri(path.as_str())
        .header("host", "127.0.0.1")
        .header("content-type", "application/json")
        .header("authorization", format!("Bearer {token}"))
        .body(
            body.as_ref()
                .map_or_else(Body::empty, |b| Body::from(b.to_string())),
        )
        .expect("a request");
    let res = crate::api::router(app.clone())
        .oneshot(req)
        .await
        .expect("an answer");
    let status = res.status().as_u16();
    let bytes = axum::body::to_bytes(res.into_body(), 1 << 20)
        .await
        .expect("a body");
    let v: Value = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
    of_body(status, &v)
}

async fn run(transport: Transport) -> (Vec<Answer>, Vec<(u16, String)>) {
    let twin = twin(transport == Transport::Rest);
    let app = twin.app();
    let mut answers = Vec::new();
    for s in script() {
        if transport == Transport::OpcUa && s.opcua.is_none() && s.role == Role::Operator {
            continue;
        }
        let caller = Caller {
            role: s.role,
            remote: "test".into(),
        };
        let a = match transport {
            Transport::Rest => rest(&app, &s).await,
            Transport::WebSocket => {
                let mut frame = s.fields.clone();
                frame["op"] = s.op.into();
                frame["seq"] = 1.into();
                let reply =
                    crate::api::ws::command(&app, frame.to_string().as_bytes(), &caller).await;
                of_body(reply["status"].as_u64().unwrap_or(0) as u16, &reply["body"])
            }
            Transport::OpcUa => {
                let (method, args) = s.opcua.clone().unwrap_or((Method::Stop, vec![]));
                match methods::answer(app.services(), method, &caller, &args).await {
                    Ok(out) => (
                        200,
                        match out.first() {
                            Some(Variant::UInt64(id)) => id.to_string(),
                            _ => "null".into(),
                        },
                    ),
                    // The status code stands for the refusal's status.
                    Err(r) => (0, format!("{:?}", r.status)),
                }
            }
        };
        answers.push(a);
        // A refusal counted is written at once, in its step's place.
        app.services().refusals.flush(&app.services().journal);
    }
    app.services().durable().await.expect("the journal commits");
    let records = app
        .services()
        .journal
        .read(|c| store::audit(c, 0, 1000))
        .await
        .expect("the audit reads")
        .unwrap_or_default();
    twin.shutdown();
    // A recover's summary names the mode it left the server in, which is
    // the robot's (still coming to rest after the stop, or at rest), not
    // the transport's: compared without it.
    let records = records
        .into_iter()
        .map(|r| {
            let summary = if r.summary.starts_with("recover: ") {
                "recover".to_string()
            } else if r.count.is_some() {
                // A refusal counted: its code, as a record of one names it.
                r.summary.split(':').next().unwrap_or_default().to_string()
            } else {
                r.summary
            };
            (r.status, summary)
        })
        .collect();
    (answers, records)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_websocket_and_opcua_answer_and_record_alike() {
    let (rest_answers, rest_audit) = run(Transport::Rest).await;
    let (ws_answers, ws_audit) = run(Transport::WebSocket).await;
    let (ua_answers, ua_audit) = run(Transport::OpcUa).await;
    let steps = script();
    // The script's outcomes are what the operations decide, not chance.
    let want: Vec<Answer> = vec![
        (201, "1".into()),
        (422, "goal_infeasible".into()),
        (422, "invalid_goal".into()),
        (404, "goal_not_found".into()),
        (200, "1".into()),
        (200, "null".into()),
        (200, "null".into()),
        (403, "forbidden_role".into()),
        (422, "invalid_gains".into()),
        (422, "invalid_fault".into()),
        (201, "1".into()),
        (404, "calibration_not_found".into()),
        (422, "invalid_preview".into()),
    ];
    assert_eq!(rest_answers, want, "REST");
    assert_eq!(ws_answers, want, "WebSocket");
    // The REST audit (from the edge) and the WebSocket's (from the
    // operations layer) hold the same statuses and summaries.
    assert_eq!(rest_audit, ws_audit);
    assert_eq!(rest_audit.len(), steps.len());
    // OPC UA: the same operations, their refusals as the status codes the
    // statuses stand for, and the same records.
    let on_opcua: Vec<usize> = steps
        .iter()
        .enumerate()
        .filter(|(_, s)| s.opcua.is_some() || s.role != Role::Operator)
        .map(|(k, _)| k)
        .collect();
    for (n, &k) in on_opcua.iter().enumerate() {
        let (status, what) = &want[k];
        let moves = matches!(steps[k].opcua, Some((Method::MoveTo, _)));
        let expected = if *status < 400 {
            // Only MoveTo has an output (the goal's id).
            (200, if moves { what.clone() } else { "null".into() })
        } else {
            let e = ApiError::new(axum::http::StatusCode::from_u16(*status).unwrap(), "x", "x");
            (0, format!("{:?}", status_of(&e)))
        };
        assert_eq!(ua_answers[n], expected, "OPC UA step {k} ({})", steps[k].op);
        let (ws_status, ws_summary) = &ws_audit[k];
        let (ua_status, ua_summary) = &ua_audit[n];
        assert_eq!(ua_status, ws_status, "OPC UA step {k}: audit status");
        assert_eq!(ua_summary, ws_summary, "OPC UA step {k}: audit summary");
    }
}
