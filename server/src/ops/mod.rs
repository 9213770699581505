//! The operations layer: every command the server takes, parsed,
//! authorised, run and summed up for the audit in one place, whichever
//! transport carried it (REST in [`crate::api`], a WebSocket command in
//! [`crate::api::ws`], an OPC UA method in `crate::opcua::methods`).
//!
//! An [`Operation`] is one command with its request read and checked
//! ([`Operation::parse`] for a WebSocket command's or an OPC UA call's
//! fields; [`Operation::goal`] and the like for a REST body). It knows the
//! role it needs ([`Operation::role`]), what it costs a client's command
//! rate ([`Operation::cost`]), the answers it may refuse with
//! ([`Operation::refusals`]) and how the audit sums up what it did
//! ([`Outcome::note`]); [`perform`] authorises and runs it against the
//! [`Services`]. A transport is an adapter: it turns its own request into
//! an `Operation` and the [`Outcome`] (or [`ApiError`]) into its own answer,
//! so a limit or a rule cannot differ between transports.
//!
//! | module | what |
//! | --- | --- |
//! | [`services`] | the handles operations run against: the model, the loop, the goals, the journal |
//! | [`goals`], [`mode`], [`gains`], [`preview`], [`faults`], [`calibration`] | each operation's work |
//! | [`injected`] | the sensor faults injected so far |
//! | [`access`], [`audit`] | tokens, roles and the caller; the audit's record, refusals counted |
//! | [`limits`] | requests per source address: a token bucket each, 429 beyond |
//! | [`error`], [`mod@json`] | the error every transport answers, reading JSON into request types |
//!
//! Layers: the transports (`api`, `opcua`) use this module; it uses the
//! services below it (`goals`, `calibration`, `journal`, `runtime`, `pilot`)
//! and never a transport.

pub mod access;
pub mod audit;
pub mod calibration;
pub mod config;
pub mod error;
pub mod faults;
pub mod gains;
pub mod goals;
pub mod injected;
pub mod json;
pub mod limits;
pub mod mode;
pub mod preview;
pub mod services;
pub mod sim_plant;

use axum::http::StatusCode;
use serde_json::{json, Map, Value};

pub use access::{Caller, Role, Token, Tokens};
pub use audit::Via;
pub use error::{ApiError, ErrorBody};
pub use services::{GainsInUse, Services};

use crate::goals::GoalRequest;
use cabletwin_core::faults::SensorFault;

/// One command, its request read and checked.
#[derive(Debug, Clone)]
pub enum Operation {
    /// Plan a goal and queue it (`POST /api/goals`, `goal`, `MoveTo`).
    Goal {
        /// The goal.
        request: GoalRequest,
        /// Its idempotency key: a repeat within 10 minutes answers the
        /// first goal.
        key: Option<String>,
    },
    /// What a goal would do (`POST /api/goals/preview`, `preview`).
    Preview(preview::PreviewRequest),
    /// Cancel a goal (`DELETE /api/goals/{id}`, `cancel`, `Cancel`).
    Cancel {
        /// The goal.
        id: u64,
    },
    /// Cancel every goal and hold (`POST /api/stop`, `stop`, `Stop`); with
    /// `quick` (`{"quick": true}`, `QuickStop`) the drives' quick stop: the
    /// plant is sent no more forces, its drives bring the winches to rest
    /// along their ramp and hold the cable lengths, the loop in `fault`
    /// ("quick stop") until a recover.
    Stop {
        /// The drives' quick stop rather than the reference brought to rest.
        quick: bool,
    },
    /// Leave fault (`POST /api/recover`, `recover`, `Recover`).
    Recover,
    /// Change any subset of the gains (`PATCH /api/gains`, `gains`).
    Gains {
        /// The patch: a JSON object.
        patch: Value,
    },
    /// Inject a sensor fault into the simulated plant (`POST
    /// /api/sim/faults`, `fault`).
    Fault(SensorFault),
    /// Start a calibration (`POST /api/calibration`, `calibrate`).
    Calibrate(cabletwin_core::calibration::Request),
    /// Cancel a calibration (`DELETE /api/calibration/{id}`,
    /// `calibration_cancel`).
    CalibrationCancel {
        /// The calibration.
        id: u64,
    },
    /// Apply a calibration's result (`POST /api/calibration/{id}/apply`,
    /// `calibration_apply`).
    CalibrationApply {
        /// The calibration.
        id: u64,
    },
    /// Apply the on-line calibration's proposal (`POST
    /// /api/calibration/online/apply`, `calibration_online_apply`).
    OnlineApply,
    /// Change the simulated plant's true values (`PATCH /api/sim/plant`,
    /// `sim_plant`).
    SimPlant(cabletwin_core::config::PlantTable),
}

/// What an operation did: the status it answers with, its body, and what
/// the audit records of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// 200, or 201 for what it created.
    pub status: StatusCode,
    /// The answer (REST's body, the WebSocket reply's `body`).
    pub body: Value,
    /// What it did, for the audit (`goal 12 queued`).
    pub note: String,
}

/// The names a WebSocket command (and this module's [`Operation::parse`])
/// takes, in the order the docs list them.
pub const NAMES: [&str; 12] = [
    "goal",
    "preview",
    "cancel",
    "stop",
    "gains",
    "recover",
    "fault",
    "calibrate",
    "calibration_cancel",
    "calibration_apply",
    "calibration_online_apply",
    "sim_plant",
];

/// An operation's possible refusals beside the ones every operation may
/// answer (401, 403 `forbidden_role`, 400 for a body that is not JSON, 503
/// when the loop or the journal fail): status and code.
pub type Refusals = &'static [(u16, &'static str)];

impl Operation {
    /// Reads the command `name` from its fields (a JSON object: a
    /// WebSocket command's fields besides `op` and `seq`, or what an OPC UA
    /// call's arguments make). 400 `unknown_op` for a name not in
    /// [`NAMES`].
    pub fn parse(name: &str, fields: Value) -> Result<Self, ApiError> {
        match name {
            "goal" => {
                let mut fields = fields;
                let key = match fields
                    .as_object_mut()
                    .and_then(|o| o.remove("idempotency_key"))
                {
                    None | Some(Value::Null) => None,
                    Some(Value::String(k)) => Some(k),
                    Some(_) => return Err(goals::invalid_idempotency_key()),
                };
                Self::goal(fields, key)
            }
            "preview" => Self::preview(fields),
            "cancel" => Ok(Self::Cancel {
                id: id_only(&fields, name, "goal_not_found", "goal")?,
            }),
            "stop" => Self::stop(fields),
            "recover" => no_fields(&fields, name).map(|()| Self::Recover),
            "gains" => Self::gains(fields),
            "fault" => Self::fault(fields),
            "calibrate" => Self::calibrate(fields),
            "calibration_cancel" => Ok(Self::CalibrationCancel {
                id: id_only(&fields, name, "calibration_not_found", "calibration")?,
            }),
            "calibration_apply" => Ok(Self::CalibrationApply {
                id: id_only(&fields, name, "calibration_not_found", "calibration")?,
            }),
            "calibration_online_apply" => no_fields(&fields, name).map(|()| Self::OnlineApply),
            "sim_plant" => sim_plant::read(fields).map(Self::SimPlant),
            other => Err(ApiError::bad_request(
                "unknown_op",
                format!("unknown op `{other}` ({})", NAMES.join(", ")),
            )),
        }
    }

    /// A command that takes only an `id`, from a path's (REST's
    /// `/api/goals/{id}`): read as [`Operation::parse`] reads `{"id": n}`,
    /// so an id that is no number names no goal (404) on every transport.
    pub fn with_id(name: &str, id: &str) -> Result<Self, ApiError> {
        let id = id
            .parse::<u64>()
            .map_or_else(|_| Value::String(id.to_string()), Value::from);
        Self::parse(name, json!({ "id": id }))
    }

    /// A goal from its body (either form of `POST /api/goals`) and its
    /// idempotency key: 400 for wrong types or unknown fields or a malformed
    /// key, 422 `invalid_goal` for a duration or tolerance out of range,
    /// neither or both of `target` and `waypoints`, over 100 waypoints.
    pub fn goal(body: Value, key: Option<String>) -> Result<Self, ApiError> {
        let request: GoalRequest = json::from_value(body)?;
        if let Some(k) = &key {
            goals::check_key(k)?;
        }
        request.legs()?;
        request.settle()?;
        Ok(Self::Goal { request, key })
    }

    /// A preview from its body (a goal's with `gains`, `payload`, `mass`).
    pub fn preview(body: Value) -> Result<Self, ApiError> {
        preview::PreviewRequest::parse(body).map(Self::Preview)
    }

    /// A stop from its body (`{}`, or `{"quick": true}`): 400 naming a
    /// field other than `quick` or a `quick` that is not a boolean.
    pub fn stop(body: Value) -> Result<Self, ApiError> {
        let empty = Map::new();
        let Some(obj) = body.as_object().or(body.is_null().then_some(&empty)) else {
            return Err(ApiError::bad_request(
                "invalid_body",
                "a stop's body is a JSON object: {} or {\"quick\": true}",
            ));
        };
        if let Some(k) = obj.keys().find(|k| *k != "quick") {
            return Err(ApiError::bad_request(
                "invalid_body",
                format!("unknown field `{k}`: a stop takes only `quick` (true or false)"),
            ));
        }
        let quick = match obj.get("quick") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => *b,
            Some(v) => {
                return Err(ApiError::bad_request(
                    "invalid_body",
                    format!("`quick` must be true or false, got {v}"),
                ))
            }
        };
        Ok(Self::Stop { quick })
    }

    /// A gains patch: 400 unless a JSON object, 422 for an unknown
    /// controller.
    pub fn gains(patch: Value) -> Result<Self, ApiError> {
        gains::check_patch(&patch)?;
        Ok(Self::Gains { patch })
    }

    /// A sensor fault from its body; 422 naming a wrong field.
    pub fn fault(body: Value) -> Result<Self, ApiError> {
        faults::read(body).map(Self::Fault)
    }

    /// A calibration from its body; 422 `invalid_calibration` naming the
    /// field.
    pub fn calibrate(body: Value) -> Result<Self, ApiError> {
        calibration::parse(body).map(Self::Calibrate)
    }

    /// Its name, as a WebSocket command's `op` spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Goal { .. } => "goal",
            Self::Preview(_) => "preview",
            Self::Cancel { .. } => "cancel",
            Self::Stop { .. } => "stop",
            Self::Recover => "recover",
            Self::Gains { .. } => "gains",
            Self::Fault(_) => "fault",
            Self::Calibrate(_) => "calibrate",
            Self::CalibrationCancel { .. } => "calibration_cancel",
            Self::CalibrationApply { .. } => "calibration_apply",
            Self::OnlineApply => "calibration_online_apply",
            Self::SimPlant(_) => "sim_plant",
        }
    }

    /// The role it needs: every operation changes something (a preview
    /// runs the twin on the server's CPU), so each is the operator's.
    pub fn role(&self) -> Role {
        Role::Operator
    }

    /// Whether it is refused (503 `journal_failed`) before it runs while
    /// the journal takes no write: every change that leaves a record
    /// (a goal, gains, an injected fault, a calibration and its
    /// application). A preview changes nothing; a stop, a cancel, a
    /// recover and a calibration's cancel bring the robot to rest or out
    /// of fault and are never refused for the journal (their records
    /// follow if it takes them again; its failure is logged).
    pub fn needs_its_record(&self) -> bool {
        matches!(
            self,
            Self::Goal { .. }
                | Self::Gains { .. }
                | Self::Fault(_)
                | Self::Calibrate(_)
                | Self::CalibrationApply { .. }
                | Self::OnlineApply
                | Self::SimPlant(_)
        )
    }

    /// What it costs against a client's command rate, in commands: a
    /// preview runs thousands of control periods and a calibration plans
    /// its poses, each five; the others one.
    pub fn cost(&self) -> u32 {
        match self {
            Self::Preview(_) | Self::Calibrate(_) => 5,
            _ => 1,
        }
    }

    /// What it may refuse with once read (status, code), beside the
    /// refusals every operation shares.
    pub fn refusals(&self) -> Refusals {
        match self {
            Self::Goal { .. } => &[
                (409, "in_fault"),
                (409, "queue_full"),
                (409, "calibrating"),
                (422, "invalid_goal"),
                (422, "goal_infeasible"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::Preview(_) => &[
                (409, "in_fault"),
                (422, "invalid_goal"),
                (422, "invalid_preview"),
                (422, "unknown_payload"),
            ],
            Self::Cancel { .. } => &[
                (404, "goal_not_found"),
                (409, "goal_finished"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::Stop { .. } => &[(400, "invalid_body"), (503, "control_loop_unavailable")],
            Self::Recover => &[
                (409, "recover_refused"),
                (409, "plant_silent"),
                (503, "control_loop_unavailable"),
            ],
            Self::Gains { .. } => &[
                (409, "goal_open"),
                (409, "calibrating"),
                (409, "gains_refused"),
                (422, "invalid_gains"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::Fault(_) => &[
                (409, "not_simulated"),
                (409, "faults_full"),
                (422, "invalid_fault"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::Calibrate(_) => &[
                (409, "goal_open"),
                (409, "in_fault"),
                (409, "calibrating"),
                (422, "invalid_calibration"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::CalibrationCancel { .. } => &[
                (404, "calibration_not_found"),
                (409, "calibration_finished"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::CalibrationApply { .. } => &[
                (404, "calibration_not_found"),
                (409, "calibration_finished"),
                (409, "calibration_applied"),
                (409, "goal_open"),
                (409, "calibrating"),
                (409, "in_fault"),
                (409, "not_at_rest"),
                (422, "invalid_model"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::OnlineApply => &[
                (409, "no_proposal"),
                (409, "goal_open"),
                (409, "calibrating"),
                (409, "in_fault"),
                (409, "not_at_rest"),
                (422, "invalid_model"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
            Self::SimPlant(_) => &[
                (400, "invalid_body"),
                (409, "not_simulated"),
                (422, "invalid_plant"),
                (503, "journal_failed"),
                (503, "control_loop_unavailable"),
            ],
        }
    }

    /// Runs it against the services (the caller already authorised:
    /// [`perform`]).
    async fn run(self, s: &Services) -> Result<Outcome, ApiError> {
        let ok = |body: Value, note: String| Outcome {
            status: StatusCode::OK,
            body,
            note,
        };
        match self {
            Self::Goal { request, key } => {
                let (status, body) = goals::create_once(s, key.as_deref(), request).await?;
                let note = goals::create_note(status, &body);
                Ok(Outcome { status, body, note })
            }
            Self::Preview(req) => {
                let view = preview::preview(s, req).await?;
                let note = format!("preview: feasible {}", view.feasible);
                Ok(ok(json!(view), note))
            }
            Self::Cancel { id } => {
                let body = json!(goals::cancel_goal(s, id).await?);
                let note = goals::goal_summary(&body);
                Ok(ok(body, note))
            }
            Self::Stop { quick } => Ok(ok(
                json!(mode::stop(s, quick).await?),
                if quick {
                    "quick stop: every goal canceled, the drives brake".into()
                } else {
                    "stop: every goal canceled".into()
                },
            )),
            Self::Recover => {
                let m = mode::recover(s).await?;
                let note = format!("recover: {}", json!(m.mode));
                Ok(ok(json!(m), note))
            }
            Self::Gains { patch } => {
                let note = gains::gains_summary(&patch);
                Ok(ok(json!(gains::patch(s, patch).await?), note))
            }
            Self::Fault(fault) => {
                let view = faults::inject(s, fault).await?;
                Ok(Outcome {
                    status: StatusCode::CREATED,
                    note: faults::fault_summary(&view),
                    body: json!(view),
                })
            }
            Self::Calibrate(req) => {
                let v = calibration::start(s, req).await?;
                Ok(Outcome {
                    status: StatusCode::CREATED,
                    note: format!(
                        "calibration {} {}",
                        v.id,
                        calibration::status_word(v.status)
                    ),
                    body: json!(v),
                })
            }
            Self::CalibrationCancel { id } => Ok(ok(
                json!(calibration::cancel(s, id).await?),
                format!("calibration {id} canceled"),
            )),
            Self::CalibrationApply { id } => Ok(ok(
                calibration::apply(s, id).await?,
                format!("calibration {id} applied"),
            )),
            Self::OnlineApply => {
                let (body, note) = calibration::apply_online(s).await?;
                Ok(ok(body, note))
            }
            Self::SimPlant(patch) => {
                let note = sim_plant::summary(&patch);
                Ok(ok(sim_plant::patch(s, patch).await?, note))
            }
        }
    }
}

/// Authorises `caller` for the operation read (or refused while being
/// read) and runs it. The refusal of a caller that may not run it comes
/// before the refusal of its request: a stranger learns nothing of the
/// limits.
pub async fn perform(
    s: &Services,
    caller: &Caller,
    op: Result<Operation, ApiError>,
) -> Result<Outcome, ApiError> {
    caller.role.may(Role::Operator)?;
    let op = op?;
    caller.role.may(op.role())?;
    if op.needs_its_record() {
        // No change without its record: refused, nothing changed, while
        // the journal takes no write.
        s.journal
            .writable()
            .await
            .map_err(|e| ApiError::journal_refused(&e))?;
    }
    op.run(s).await
}

/// [`perform`], then the audit's record of it by `via` (the WebSocket and
/// OPC UA adapters; REST's record is written by the edge middleware, which
/// also sees the requests refused before a handler).
pub async fn perform_recorded(
    s: &Services,
    caller: &Caller,
    via: Via<'_>,
    op: Result<Operation, ApiError>,
) -> Result<Outcome, ApiError> {
    let result = perform(s, caller, op).await;
    let (status, summary) = summary(&result);
    audit::record(&s.journal, &s.refusals, caller, via, status, summary);
    result
}

/// The status and the audit's summary of an operation's result: what it
/// did, or its refusal's code.
pub fn summary(result: &Result<Outcome, ApiError>) -> (u16, String) {
    match result {
        Ok(o) => (o.status.as_u16(), o.note.clone()),
        Err(e) => (e.status.as_u16(), e.code.to_string()),
    }
}

/// The `id` of a command that takes only that; a non-integer id names no
/// `what` (404 `code`).
fn id_only(fields: &Value, name: &str, code: &'static str, what: &str) -> Result<u64, ApiError> {
    let empty = Map::new();
    let obj = fields.as_object().unwrap_or(&empty);
    if obj.keys().any(|k| k != "id") {
        return Err(ApiError::bad_request(
            "invalid_body",
            format!("{name} takes only `id`"),
        ));
    }
    match obj.get("id") {
        Some(v) => v.as_u64().ok_or_else(|| {
            let shown = v.as_str().map_or_else(|| v.to_string(), str::to_string);
            ApiError::not_found(code, format!("no {what} with id {shown}"))
        }),
        None => Err(ApiError::bad_request(
            "invalid_body",
            format!("{name} needs `id`"),
        )),
    }
}

fn no_fields(fields: &Value, name: &str) -> Result<(), ApiError> {
    if fields.as_object().is_some_and(|o| !o.is_empty()) {
        Err(ApiError::bad_request(
            "invalid_body",
            format!("{name} takes no fields besides op and seq"),
        ))
    } else {
        Ok(())
    }
}

/// Fields that make a valid operation of each name (the tests' samples).
#[cfg(test)]
pub(crate) fn sample_fields(name: &str) -> Value {
    match name {
        "goal" | "preview" => json!({"target": [0.1, 0.0, 0.7]}),
        "cancel" | "calibration_cancel" | "calibration_apply" => json!({"id": 3}),
        "gains" => json!({"controller": "flat"}),
        "sim_plant" => json!({"l": 0.3}),
        "fault" => {
            json!({"sensor": "tracker", "index": 1, "kind": "beam_loss", "duration": 1.0})
        }
        _ => json!({}),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_to_its_operation() {
        let fields = sample_fields;
        for name in NAMES {
            let op =
                Operation::parse(name, fields(name)).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            assert_eq!(op.name(), name);
            assert_eq!(op.role(), Role::Operator);
            assert!(op.cost() >= 1);
        }
        let op = Operation::with_id("calibration_apply", "12").unwrap();
        assert!(matches!(op, Operation::CalibrationApply { id: 12 }));
        let e = Operation::with_id("cancel", "x1").unwrap_err();
        assert_eq!((e.status.as_u16(), e.code), (404, "goal_not_found"));
        assert_eq!(e.message, "no goal with id x1");
        let e = Operation::parse("launch", json!({})).unwrap_err();
        assert_eq!((e.status.as_u16(), e.code), (400, "unknown_op"));
    }

    #[test]
    fn a_request_is_refused_while_read_and_named() {
        let code = |name: &str, fields: Value| Operation::parse(name, fields).unwrap_err().code;
        assert_eq!(
            code("goal", json!({"target": [0.1, 0.0, 0.7], "waypoints": []})),
            "invalid_goal"
        );
        assert_eq!(
            code("goal", json!({"target": [0.1, 0.0, 0.7], "tolerance": 5.0})),
            "invalid_goal"
        );
        assert_eq!(
            code(
                "goal",
                json!({"target": [0.1, 0.0, 0.7], "idempotency_key": 5})
            ),
            "invalid_idempotency_key"
        );
        assert_eq!(
            code(
                "goal",
                json!({"target": [0.1, 0.0, 0.7], "idempotency_key": ""})
            ),
            "invalid_idempotency_key"
        );
        assert_eq!(
            code("goal", json!({"target": [0.1, 0.0, 0.7], "speed": 1})),
            "invalid_body"
        );
        assert_eq!(code("cancel", json!({"id": "x"})), "goal_not_found");
        assert_eq!(code("cancel", json!({})), "invalid_body");
        assert_eq!(code("stop", json!({"now": true})), "invalid_body");
        assert_eq!(code("gains", json!([1])), "invalid_body");
        assert_eq!(code("gains", json!({"controller": "pid"})), "invalid_gains");
        assert_eq!(
            code(
                "fault",
                json!({"sensor": "encoder", "index": 3, "kind": "stuck", "duration": 1.0})
            ),
            "invalid_fault"
        );
        assert_eq!(
            code("calibrate", json!({"parameters": ["bogus"]})),
            "invalid_calibration"
        );
        assert_eq!(
            code("preview", json!({"target": [0.1, 0.0, 0.7], "mass": 500.0})),
            "invalid_preview"
        );
        assert_eq!(
            code("calibration_apply", json!({"id": -1})),
            "calibration_not_found"
        );
    }

    #[test]
    fn a_stop_is_controlled_unless_quick_and_takes_no_other_field() {
        for (body, quick) in [
            (Value::Null, false),
            (json!({}), false),
            (json!({"quick": null}), false),
            (json!({"quick": false}), false),
            (json!({"quick": true}), true),
        ] {
            assert!(
                matches!(Operation::stop(body.clone()).unwrap(), Operation::Stop { quick: q } if q == quick),
                "{body}"
            );
        }
        assert!(matches!(
            Operation::parse("stop", json!({"quick": true})).unwrap(),
            Operation::Stop { quick: true }
        ));
        for (body, names) in [
            (json!({"quick": "yes"}), "`quick` must be true or false"),
            (json!({"quick": true, "now": 1}), "unknown field `now`"),
            (json!(true), "JSON object"),
        ] {
            let e = Operation::stop(body.clone()).unwrap_err();
            assert_eq!((e.status.as_u16(), e.code), (400, "invalid_body"), "{body}");
            assert!(e.message.contains(names), "{body}: {}", e.message);
        }
    }

    #[test]
    fn every_refusal_an_operation_names_is_a_client_error_or_unavailable() {
        let ops = [
            Operation::parse("goal", json!({"target": [0.1, 0.0, 0.7]})).unwrap(),
            Operation::Stop { quick: false },
            Operation::Stop { quick: true },
            Operation::Recover,
            Operation::Cancel { id: 1 },
            Operation::CalibrationApply { id: 1 },
        ];
        for op in ops {
            for (status, code) in op.refusals() {
                assert!(
                    (400..500).contains(status) || *status == 503,
                    "{}: {status} {code}",
                    op.name()
                );
                assert!(!code.is_empty());
            }
        }
    }
}
