//! The cell's methods (docs/opcua.md, "Methods"), each through the code path
//! of its REST call, so a goal from OPC UA is the same goal (`GET
//! /api/goals`, the web UI, Rerun):
//!
//! | method | REST | operation |
//! | --- | --- | --- |
//! | `MoveTo` | `POST /api/goals` with one waypoint | [`Operation::Goal`] |
//! | `GoalStatus` | `GET /api/goals/{id}` | none: the goal book read |
//! | `Cancel` | `DELETE /api/goals/{id}` | [`Operation::Cancel`] |
//! | `Stop` | `POST /api/stop` | [`Operation::Stop`] |
//! | `QuickStop` | `POST /api/stop {"quick": true}` | [`Operation::Stop`] |
//! | `Recover` | `POST /api/recover` | [`Operation::Recover`] |
//!
//! Arguments are read ([`move_request`], [`goal_id`]) before anything is
//! asked of the operations layer: a wrong type or length, a non-finite number or an
//! unknown action is `BadInvalidArgument` (with the argument's own status in
//! the input argument results); an API error becomes the status of
//! [`status_of`]. Either way the message a person reads is the operation's
//! diagnostic (`AdditionalInfo`, returned when the request asks for it),
//! and nothing has changed.

use opcua::server::node_manager::MethodCall;
use opcua::types::{
    Argument, DataTypeId, DiagnosticInfo, LocalizedText, NodeId, StatusCode, UAString, Variant,
};

use super::node_id;
use crate::ops::{self, ApiError, Caller, Operation, Outcome, Role, Services, Via};
use crate::sync::Locked;

/// `FinalError` of a goal that has none yet.
pub const NO_FINAL_ERROR: f64 = -1.0;

/// A method of `Cell`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// `MoveTo(Target Double[3], Duration Double, Action String) → GoalId UInt64`.
    MoveTo,
    /// `GoalStatus(GoalId UInt64) → Status String, Reason String, FinalError Double`.
    GoalStatus,
    /// `Cancel(GoalId UInt64)`.
    Cancel,
    /// `Stop()`.
    Stop,
    /// `QuickStop()`.
    QuickStop,
    /// `Recover()`.
    Recover,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 6] = [
        Method::MoveTo,
        Method::GoalStatus,
        Method::Cancel,
        Method::Stop,
        Method::QuickStop,
        Method::Recover,
    ];

    /// Browse name.
    pub fn name(self) -> &'static str {
        match self {
            Method::MoveTo => "MoveTo",
            Method::GoalStatus => "GoalStatus",
            Method::Cancel => "Cancel",
            Method::Stop => "Stop",
            Method::QuickStop => "QuickStop",
            Method::Recover => "Recover",
        }
    }

    /// Whether it changes something (and so needs the operator where the
    /// server has a token).
    pub fn changes_something(self) -> bool {
        self != Method::GoalStatus
    }

    /// What it does, for a client's browser.
    pub fn description(self) -> &'static str {
        match self {
            Method::MoveTo => "queue a goal: the reflector to Target in Duration s (0: the planner picks), then Action (\"\", \"grip\" or \"release\"); answers its id",
            Method::GoalStatus => "a goal's status (queued, active, canceling, succeeded, canceled, aborted), why it was aborted or canceled, and its final error in m (-1 until it has one)",
            Method::Cancel => "cancel a queued goal, or bring an active one to rest",
            Method::Stop => "cancel every goal and hold the reflector where it comes to rest",
            Method::QuickStop => "cancel every goal and make the drives' quick stop: the winches ramped to rest and the cable lengths held, the server in fault (quick stop) until Recover",
            Method::Recover => "leave fault once the plant answers again",
        }
    }

    /// Input arguments.
    pub fn inputs(self) -> Vec<Argument> {
        match self {
            Method::MoveTo => vec![
                argument(
                    "Target",
                    DataTypeId::Double,
                    Some(3),
                    "reflector target [x, y, z], m",
                ),
                argument(
                    "Duration",
                    DataTypeId::Double,
                    None,
                    "s; 0: the shortest within the limits",
                ),
                argument(
                    "Action",
                    DataTypeId::String,
                    None,
                    "\"\", \"grip\" or \"release\", done once settled at Target",
                ),
            ],
            Method::GoalStatus | Method::Cancel => {
                vec![argument(
                    "GoalId",
                    DataTypeId::UInt64,
                    None,
                    "the goal's id",
                )]
            }
            Method::Stop | Method::QuickStop | Method::Recover => Vec::new(),
        }
    }

    /// Output arguments.
    pub fn outputs(self) -> Vec<Argument> {
        match self {
            Method::MoveTo => vec![argument(
                "GoalId",
                DataTypeId::UInt64,
                None,
                "the queued goal's id (GET /api/goals/{id})",
            )],
            Method::GoalStatus => vec![
                argument(
                    "Status",
                    DataTypeId::String,
                    None,
                    "queued, active, canceling, succeeded, canceled or aborted",
                ),
                argument(
                    "Reason",
                    DataTypeId::String,
                    None,
                    "why it was aborted or canceled; empty otherwise",
                ),
                argument(
                    "FinalError",
                    DataTypeId::Double,
                    None,
                    "|target - reflector| when it finished, m; -1 until then",
                ),
            ],
            _ => Vec::new(),
        }
    }

    /// The method a call names, if it is one of the cell's in namespace `ns`.
    pub fn of(id: &NodeId, ns: u16) -> Option<Method> {
        Method::ALL
            .into_iter()
            .find(|m| *id == node_id(ns, m.name()))
    }
}

fn argument(name: &str, data_type: DataTypeId, len: Option<u32>, description: &str) -> Argument {
    Argument {
        name: UAString::from(name),
        data_type: data_type.into(),
        value_rank: if len.is_some() { 1 } else { -1 },
        array_dimensions: len.map(|n| vec![n]),
        description: LocalizedText::new("", description),
    }
}

/// Why a call did nothing: its status, the message, and per input argument
/// its own status (empty: the arguments were not the problem).
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The call's status code.
    pub status: StatusCode,
    /// What a person reads.
    pub message: String,
    /// One status per input argument, or none.
    pub arguments: Vec<StatusCode>,
}

impl Refusal {
    /// The API's error, as the status of [`status_of`] with its message.
    pub fn api(e: &ApiError) -> Self {
        let message = if e.code == "unauthorized" {
            "this method needs the operator: a UserName identity whose password is the server's token".into()
        } else {
            e.message.clone()
        };
        Self {
            status: status_of(e),
            message,
            arguments: Vec::new(),
        }
    }

    fn argument(count: usize, bad: usize, message: String) -> Self {
        let mut arguments = vec![StatusCode::Good; count];
        arguments[bad] = StatusCode::BadInvalidArgument;
        Self {
            status: StatusCode::BadInvalidArgument,
            message,
            arguments,
        }
    }
}

/// The OPC UA status of an API error: 4xx answers that say the request
/// cannot be done as given are `BadInvalidArgument` (a refused goal: outside
/// the workspace, infeasible forces, a duration out of range); 409 (fault,
/// a finished goal, a silent plant) `BadInvalidState`; 404 `BadNotFound`;
/// the control loop not answering `BadResourceUnavailable`.
pub fn status_of(e: &ApiError) -> StatusCode {
    match e.status.as_u16() {
        400 | 413 | 422 => StatusCode::BadInvalidArgument,
        401 | 403 => StatusCode::BadUserAccessDenied,
        404 => StatusCode::BadNotFound,
        409 if e.code == "queue_full" => StatusCode::BadTooManyOperations,
        409 => StatusCode::BadInvalidState,
        429 => StatusCode::BadTooManyOperations,
        503 => StatusCode::BadResourceUnavailable,
        _ => StatusCode::BadInternalError,
    }
}

/// The HTTP status an argument refusal stands for in the audit: 400 for
/// the argument count, 422 for an argument's value.
fn http_of(r: &Refusal) -> u16 {
    if r.status == StatusCode::BadArgumentsMissing || r.status == StatusCode::BadTooManyArguments {
        400
    } else {
        422
    }
}

/// Runs `method` for `caller` with the call's arguments and sets its
/// outputs, or its status and diagnostic. A method that changes something
/// is an operation ([`crate::ops::Operation`]): read from the arguments
/// here, then authorised, run and recorded in the audit (method `OPCUA`,
/// path `opc.tcp Cell.<Method>`) by the operations layer, as its REST twin
/// is; arguments it cannot read are recorded here with their refusal.
pub async fn run(s: &Services, method: Method, caller: &Caller, call: &mut MethodCall) {
    let outcome = answer(s, method, caller, call.arguments()).await;
    finish(method, call, outcome);
}

/// What `method` called with `args` by `caller` answers: its outputs, or
/// its refusal ([`run`] without the call's bookkeeping).
pub async fn answer(
    s: &Services,
    method: Method,
    caller: &Caller,
    args: &[Variant],
) -> Result<Vec<Variant>, Refusal> {
    let via = Via::OpcUa {
        method: method.name(),
    };
    // Every call is charged to its session's bucket first, as a REST
    // request or a WebSocket message is to its source's (429,
    // BadTooManyOperations), before anything of it is read.
    if let Err(e) = s.limits.admit(caller, 1) {
        ops::audit::record(&s.journal, &s.refusals, caller, via, 429, e.message.clone());
        return Err(Refusal::api(&e));
    }
    // As for every operation, a caller who may not run it learns nothing
    // of its arguments' limits.
    if method.changes_something() {
        if let Err(e) = caller.role.may(Role::Operator) {
            let (status, summary) = ops::summary(&Err(e.clone()));
            ops::audit::record(&s.journal, &s.refusals, caller, via, status, summary);
            return Err(Refusal::api(&e));
        }
    }
    let read = check_count(method, args).and_then(|()| {
        if method == Method::GoalStatus {
            Ok(None)
        } else {
            operation(method, args).map(Some)
        }
    });
    match read {
        Ok(None) => goal_status(s, args),
        Ok(Some(op)) => ops::perform_recorded(s, caller, via, Ok(op))
            .await
            .map(|o| outputs(method, &o))
            .map_err(|e| Refusal::api(&e)),
        Err(r) => {
            if method.changes_something() {
                ops::audit::record(
                    &s.journal,
                    &s.refusals,
                    caller,
                    via,
                    http_of(&r),
                    r.message.clone(),
                );
            }
            Err(r)
        }
    }
}

/// Sets the call's outputs and status, or its refusal.
fn finish(method: Method, call: &mut MethodCall, outcome: Result<Vec<Variant>, Refusal>) {
    match outcome {
        Ok(outputs) => {
            call.set_outputs(outputs);
            call.set_status(StatusCode::Good);
        }
        Err(r) => {
            tracing::info!(
                method = method.name(),
                status = %r.status,
                "OPC UA call refused: {}",
                r.message
            );
            if r.arguments.len() == call.arguments().len() && !r.arguments.is_empty() {
                call.set_argument_error(r.arguments);
            }
            call.set_status(r.status);
            call.set_diagnostic_info(DiagnosticInfo {
                additional_info: Some(r.message.into()),
                ..Default::default()
            });
        }
    }
}

/// The operation a method that changes something asks for, read from its
/// arguments.
pub fn operation(method: Method, args: &[Variant]) -> Result<Operation, Refusal> {
    let op = match method {
        Method::MoveTo => Operation::goal(move_request(args)?, None),
        Method::Cancel => Ok(Operation::Cancel {
            id: goal_id(args, 0)?,
        }),
        Method::Stop => Ok(Operation::Stop { quick: false }),
        Method::QuickStop => Ok(Operation::Stop { quick: true }),
        Method::Recover => Ok(Operation::Recover),
        Method::GoalStatus => Err(ApiError::bad_request(
            "invalid_body",
            "GoalStatus changes nothing",
        )),
    };
    op.map_err(|e| Refusal::api(&e))
}

/// The outputs of a method whose operation ran: `MoveTo` answers the
/// goal's id, the others nothing.
fn outputs(method: Method, done: &Outcome) -> Vec<Variant> {
    match method {
        Method::MoveTo => vec![Variant::UInt64(done.body["id"].as_u64().unwrap_or(0))],
        _ => Vec::new(),
    }
}

fn check_count(method: Method, args: &[Variant]) -> Result<(), Refusal> {
    let want = method.inputs().len();
    if args.len() == want {
        return Ok(());
    }
    let names: Vec<String> = method
        .inputs()
        .iter()
        .map(|a| a.name.as_ref().to_string())
        .collect();
    Err(Refusal {
        status: if args.len() < want {
            StatusCode::BadArgumentsMissing
        } else {
            StatusCode::BadTooManyArguments
        },
        message: format!(
            "{} takes {want} argument(s) ({}), got {}",
            method.name(),
            names.join(", "),
            args.len()
        ),
        arguments: Vec::new(),
    })
}

/// `GoalStatus(GoalId)`: the goal as `GET /api/goals/{id}` reads it from
/// the book.
fn goal_status(s: &Services, args: &[Variant]) -> Result<Vec<Variant>, Refusal> {
    let id = goal_id(args, 0)?;
    let goal = s
        .goals
        .book
        .locked()
        .get(id)
        .cloned()
        .ok_or_else(|| Refusal {
            status: StatusCode::BadNotFound,
            message: format!("no goal with id {id}"),
            arguments: Vec::new(),
        })?;
    // The status's name as REST spells it.
    let status = serde_json::to_value(goal.status)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    Ok(vec![
        Variant::from(status),
        Variant::from(goal.reason.unwrap_or_default()),
        Variant::Double(goal.final_error.unwrap_or(NO_FINAL_ERROR)),
    ])
}

/// The goal of `MoveTo(Target, Duration, Action)`: the body `POST
/// /api/goals` takes, one waypoint with that action, read by the
/// operation as a REST body is (so it is the same request, whatever fields
/// the request type grows).
pub fn move_request(args: &[Variant]) -> Result<serde_json::Value, Refusal> {
    let target = target(args, 0)?;
    let duration = duration(args, 1)?;
    let action = action(args, 2)?;
    Ok(serde_json::json!({
        "waypoints": [{"target": target, "duration": duration, "action": action}],
    }))
}

fn number(v: &Variant) -> Option<f64> {
    match v {
        Variant::Double(_) | Variant::Float(_) => v.as_f64(),
        v if v.is_numeric() => v.as_f64(),
        _ => None,
    }
}

fn type_name(v: &Variant) -> String {
    match v.scalar_type_id() {
        None => "nothing".into(),
        Some(t) if v.is_array() => format!("an array of {t:?}"),
        Some(t) => format!("{t:?}"),
    }
}

/// `Target` (argument `k`): three finite numbers.
fn target(args: &[Variant], k: usize) -> Result<[f64; 3], Refusal> {
    let v = &args[k];
    let bad = |what: String| {
        Refusal::argument(
            args.len(),
            k,
            format!("`Target` must be 3 finite numbers [x, y, z] in metres; {what}"),
        )
    };
    let Variant::Array(a) = v else {
        return Err(bad(format!("got {}", type_name(v))));
    };
    if a.values.len() != 3 {
        return Err(bad(format!("got {} of them", a.values.len())));
    }
    let mut t = [0.0; 3];
    for (i, value) in a.values.iter().enumerate() {
        let x = number(value).ok_or_else(|| bad(format!("element {i} is {}", type_name(value))))?;
        if !x.is_finite() {
            return Err(bad(format!("element {i} is {x}")));
        }
        t[i] = x;
    }
    Ok(t)
}

/// `Duration` (argument `k`): 0 for the planner's choice, else a positive
/// number of seconds (the operation checks its range).
fn duration(args: &[Variant], k: usize) -> Result<Option<f64>, Refusal> {
    let v = &args[k];
    let bad = |m: String| Refusal::argument(args.len(), k, m);
    let d = number(v).ok_or_else(|| {
        bad(format!(
            "`Duration` must be a number of seconds (0: the planner picks); got {}",
            type_name(v)
        ))
    })?;
    if !d.is_finite() || d < 0.0 {
        return Err(bad(format!(
            "`Duration` must be 0 (the planner picks) or a positive number of seconds, got {d}"
        )));
    }
    Ok((d > 0.0).then_some(d))
}

/// `Action` (argument `k`): "", "grip" or "release".
fn action(args: &[Variant], k: usize) -> Result<Option<&'static str>, Refusal> {
    let v = &args[k];
    let bad = |m: String| Refusal::argument(args.len(), k, m);
    let s = match v {
        Variant::String(s) => s.as_ref(),
        Variant::Empty => "",
        _ => {
            return Err(bad(format!(
                "`Action` must be a String (\"\", \"grip\" or \"release\"); got {}",
                type_name(v)
            )))
        }
    };
    match s {
        "" => Ok(None),
        "grip" => Ok(Some("grip")),
        "release" => Ok(Some("release")),
        other => Err(bad(format!(
            "`Action` must be \"\", \"grip\" or \"release\", got {other:?}"
        ))),
    }
}

/// `GoalId` (argument `k`): a non-negative integer (any integer type, as
/// clients that infer types send Int64).
pub fn goal_id(args: &[Variant], k: usize) -> Result<u64, Refusal> {
    let v = &args[k];
    let id = match *v {
        Variant::UInt64(x) => Some(x),
        Variant::UInt32(x) => Some(x.into()),
        Variant::UInt16(x) => Some(x.into()),
        Variant::Byte(x) => Some(x.into()),
        Variant::Int64(x) => u64::try_from(x).ok(),
        Variant::Int32(x) => u64::try_from(x).ok(),
        Variant::Int16(x) => u64::try_from(x).ok(),
        Variant::SByte(x) => u64::try_from(x).ok(),
        _ => None,
    };
    id.ok_or_else(|| {
        Refusal::argument(
            args.len(),
            k,
            format!(
                "`GoalId` must be a non-negative integer (UInt64); got {} {v}",
                type_name(v)
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::goals::GoalRequest;
    use axum::http::StatusCode as Http;

    fn doubles(v: &[f64]) -> Variant {
        Variant::from(v.to_vec())
    }

    fn move_to(t: Variant, d: Variant, a: Variant) -> Result<GoalRequest, Refusal> {
        move_request(&[t, d, a]).map(|body| serde_json::from_value(body).unwrap())
    }

    #[test]
    fn a_move_is_the_rest_body_with_one_waypoint() {
        let req = move_to(
            doubles(&[0.1, 0.0, 0.7]),
            Variant::Double(2.0),
            Variant::from("grip"),
        )
        .unwrap();
        let want: GoalRequest = serde_json::from_value(serde_json::json!({
            "waypoints": [{"target": [0.1, 0.0, 0.7], "duration": 2.0, "action": "grip"}]
        }))
        .unwrap();
        assert_eq!(req, want);
        // Duration 0: the planner picks; Action "": none.
        let req = move_to(
            doubles(&[0.1, 0.0, 0.7]),
            Variant::Double(0.0),
            Variant::from(""),
        )
        .unwrap();
        let w = &req.waypoints.as_ref().unwrap()[0];
        assert_eq!(w.duration, None);
        assert_eq!(w.action, None);
        // Integers are numbers too (clients that infer types).
        assert!(move_to(
            Variant::from(vec![0i64, 0, 1]),
            Variant::Int64(3),
            Variant::from("release"),
        )
        .is_ok());
    }

    #[test]
    fn bad_arguments_name_what_is_wrong() {
        let ok_t = || doubles(&[0.1, 0.0, 0.7]);
        let cases = [
            (
                move_to(
                    doubles(&[0.1, 0.0]),
                    Variant::Double(0.0),
                    Variant::from(""),
                ),
                0,
                "got 2 of them",
            ),
            (
                move_to(
                    doubles(&[0.1, f64::NAN, 0.7]),
                    Variant::Double(0.0),
                    Variant::from(""),
                ),
                0,
                "element 1 is NaN",
            ),
            (
                move_to(
                    Variant::Double(1.0),
                    Variant::Double(0.0),
                    Variant::from(""),
                ),
                0,
                "got Double",
            ),
            (
                move_to(ok_t(), Variant::Double(-1.0), Variant::from("")),
                1,
                "positive number of seconds, got -1",
            ),
            (
                move_to(ok_t(), Variant::Double(f64::INFINITY), Variant::from("")),
                1,
                "got inf",
            ),
            (
                move_to(ok_t(), Variant::from("2"), Variant::from("")),
                1,
                "got String",
            ),
            (
                move_to(ok_t(), Variant::Double(0.0), Variant::from("drop")),
                2,
                "got \"drop\"",
            ),
            (
                move_to(ok_t(), Variant::Double(0.0), Variant::Int32(1)),
                2,
                "must be a String",
            ),
        ];
        for (r, arg, text) in cases {
            let r = r.unwrap_err();
            assert_eq!(r.status, StatusCode::BadInvalidArgument);
            assert!(r.message.contains(text), "{} lacks {text:?}", r.message);
            assert_eq!(r.arguments.len(), 3);
            assert_eq!(r.arguments[arg], StatusCode::BadInvalidArgument);
            assert_eq!(
                r.arguments.iter().filter(|s| s.is_good()).count(),
                2,
                "{r:?}"
            );
        }
    }

    #[test]
    fn goal_ids() {
        assert_eq!(goal_id(&[Variant::UInt64(7)], 0).unwrap(), 7);
        assert_eq!(goal_id(&[Variant::Int64(7)], 0).unwrap(), 7);
        assert_eq!(goal_id(&[Variant::Int32(7)], 0).unwrap(), 7);
        for bad in [
            Variant::Int64(-1),
            Variant::Double(7.0),
            Variant::from("7"),
            Variant::Empty,
        ] {
            let r = goal_id(std::slice::from_ref(&bad), 0).unwrap_err();
            assert_eq!(r.status, StatusCode::BadInvalidArgument, "{bad:?}");
            assert!(r.message.contains("GoalId"));
        }
    }

    #[test]
    fn argument_counts() {
        let r = check_count(Method::MoveTo, &[Variant::Double(1.0)]).unwrap_err();
        assert_eq!(r.status, StatusCode::BadArgumentsMissing);
        assert!(
            r.message.contains("Target, Duration, Action"),
            "{}",
            r.message
        );
        let r = check_count(Method::Stop, &[Variant::Double(1.0)]).unwrap_err();
        assert_eq!(r.status, StatusCode::BadTooManyArguments);
        assert!(check_count(Method::Stop, &[]).is_ok());
    }

    #[test]
    fn api_errors_map_to_status_codes() {
        let cases = [
            (
                ApiError::unprocessable("goal_infeasible", "outside"),
                StatusCode::BadInvalidArgument,
            ),
            (
                ApiError::unprocessable("invalid_goal", "x"),
                StatusCode::BadInvalidArgument,
            ),
            (
                ApiError::conflict("in_fault", "x"),
                StatusCode::BadInvalidState,
            ),
            (
                ApiError::conflict("queue_full", "x"),
                StatusCode::BadTooManyOperations,
            ),
            (
                ApiError::not_found("goal_not_found", "x"),
                StatusCode::BadNotFound,
            ),
            (
                ApiError::loop_unavailable(),
                StatusCode::BadResourceUnavailable,
            ),
            (
                ApiError::new(Http::INTERNAL_SERVER_ERROR, "internal", "x"),
                StatusCode::BadInternalError,
            ),
        ];
        for (e, want) in cases {
            assert_eq!(status_of(&e), want, "{e:?}");
            assert_eq!(Refusal::api(&e).message, e.message);
        }
        let r = Refusal::api(&ApiError::unauthorized());
        assert_eq!(r.status, StatusCode::BadUserAccessDenied);
        assert!(r.message.contains("UserName identity"), "{}", r.message);
        {}
    }
}
