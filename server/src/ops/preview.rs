//! A preview: what a goal would do, before the robot does it.
//!
//! The body is a goal's (`POST /api/goals`), optionally with candidate
//! `gains` (a partial gains object merged as `PATCH /api/gains` merges it),
//! and `payload` (a payload of the cell) or `mass` (kg) for what the
//! reflector would carry, and `sensing`: `"noisy"` (the default: the
//! sensors' noise models and the estimator, as the loop runs) or
//! `"exact"` (the quick preview, core's [`preview_exact_first`]: the copy
//! sensed exactly, again with the noise where it may decide the settle). It is planned as the real call plans it and run
//! on a copy of the twin (core's [`preview`]): the config's simulated plant
//! in the state the estimator has now (or, with goals still open, at rest
//! where the last one ends, the payloads where they will have left them),
//! a fresh controller of those gains, the goal's stages settled and their
//! grips and releases done as the control loop does them, in simulated
//! time. All of it runs on the blocking pool: never on the control loop,
//! never on an async worker. Nothing is queued, applied or moved.
//!
//! Bodies are answered as the real calls answer them (400 for wrong types,
//! 422 `invalid_goal` for a malformed goal); what the planner or the gains
//! design would refuse is `200` with `feasible: false` and the `reason`.

use cabletwin_core::ControllerKind;
use std::time::Instant;

use nalgebra::Vector3;
use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;

use super::error::ApiError;
use super::json::from_value;
use super::services::{off_the_workers, Services};
use crate::goals::{GoalRequest, Placement};
use crate::model::{
    design, goal_spec, Config, Controller, Design, Frame, GainsError, GoalError, Layout, Leg,
    ModelParams, Settle, Stage,
};
use crate::runtime::rerun_log::RerunMsg;
use crate::sync::Locked;
use cabletwin_core::preview::{
    preview as run_preview, preview_exact_first, GoalReport, PreviewSamples, PreviewStart,
    SEED_OFFSET,
};

/// Largest `mass` a preview accepts, kg.
pub const MAX_MASS_KG: f64 = 100.0;

/// Where the copy of the twin started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PreviewFrom {
    /// The state the estimator has now (no goal open).
    Now,
    /// At rest where the last open goal ends (the goal would run after it).
    QueueEnd,
}

/// The answer of `POST /api/goals/preview`. With `feasible: false` only
/// `reason` (and `field`, for refused gains), `from`, `controller` and
/// `compute_ms` are there.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct PreviewView {
    /// The planner and the gains design accept the goal.
    pub feasible: bool,
    /// Why not (`feasible: false`), or why the goal would be aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The gains field the design refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// Where the copy of the twin started.
    pub from: PreviewFrom,
    /// The controller of the preview (the gains in use, or the candidate ones).
    pub controller: ControllerKind,
    /// Mass the reflector carries at the start, kg.
    pub carried_kg: f64,
    /// The copy's sensor seed (of a `noisy` run).
    pub seed: u64,
    /// How the copy's figures were sensed: `noisy` (the sensors' noise
    /// models and the estimator) or `exact` (the plant's own state; a
    /// quick preview whose noise would not decide the settle). Absent
    /// where nothing ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensing: Option<&'static str>,
    /// `succeeded`, `aborted` (the goal would be aborted: did not settle in
    /// time, nothing to grip, ...) or `fault` (the server would go to
    /// fault); `reason` says why.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outcome: Option<&'static str>,
    /// Planned duration of the goal's paths, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub planned_duration: Option<f64>,
    /// Largest |reference − reflector| until the goal ended, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_tracking_error_m: Option<f64>,
    /// Largest pendulum swing √(θ² + φ²), rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_swing_rad: Option<f64>,
    /// Largest swing in the second after the goal ended, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_swing_rad: Option<f64>,
    /// |target − reflector| a second after the goal ended, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_error_m: Option<f64>,
    /// From the end of the path until settled, s (null: it would not settle).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settling_time_s: Option<Option<f64>>,
    /// Smallest commanded cable force, N.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_cable_force_n: Option<f64>,
    /// Largest commanded cable force, N.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_cable_force_n: Option<f64>,
    /// Control periods with a force at a limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturated_ticks: Option<u64>,
    /// The payloads the goal would set down, where.
    pub placements: Vec<Placement>,
    /// Wall time of the preview on the server (design, plan, run), ms.
    pub compute_ms: f64,
    /// The predicted trajectories at 50 Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub samples: Option<PreviewSamples>,
}

/// What the request asks, checked; the copy's start and the gains.
struct Asked {
    legs: Vec<Leg>,
    actions: Vec<Option<crate::model::Action>>,
    frame: Frame,
    timing: Option<crate::model::Timing>,
    settle: Settle,
    gains: crate::model::Gains,
    /// The design of `gains` where they are the gains in use.
    design: Option<Design>,
    load: Load,
    /// The quick preview: sensed exactly first.
    exact_first: bool,
}

/// What the reflector would carry.
enum Load {
    /// What it carries now.
    AsNow,
    /// This payload of the cell.
    Payload(usize),
    /// An anonymous mass, kg.
    Mass(f64),
}

fn invalid(field: &str, message: impl std::fmt::Display) -> ApiError {
    ApiError::unprocessable("invalid_preview", format!("`{field}`: {message}"))
}

/// A preview's request, read and checked against everything that does
/// not depend on the cell's state: the goal's fields as `POST /api/goals`
/// reads them, and `gains`, `payload`, `mass`.
#[derive(Debug, Clone)]
pub struct PreviewRequest {
    goal: GoalRequest,
    gains: Option<Value>,
    load: LoadAsked,
    /// The quick preview (`"sensing": "exact"`).
    exact_first: bool,
}

/// What the request asks the reflector to carry.
#[derive(Debug, Clone)]
enum LoadAsked {
    AsNow,
    Payload(String),
    Mass(f64),
}

impl PreviewRequest {
    /// Reads a preview's body: 400 for wrong types or unknown fields, 422
    /// for a malformed goal, `mass` out of range or with gripper actions,
    /// or both `payload` and `mass`.
    pub fn parse(body: Value) -> Result<Self, ApiError> {
        let Value::Object(mut obj) = body else {
            return Err(ApiError::bad_request(
                "invalid_body",
                "a preview is a JSON object: a goal's body with optional `gains`, `payload` or `mass`",
            ));
        };
        // `null` is absent, as for the goal's own optional fields.
        let mut take = |k: &str| obj.remove(k).filter(|v| !v.is_null());
        let (gains, payload, mass) = (take("gains"), take("payload"), take("mass"));
        let exact_first = match take("sensing") {
            None => false,
            Some(Value::String(v)) if v == "noisy" => false,
            Some(Value::String(v)) if v == "exact" => true,
            Some(Value::String(v)) => {
                return Err(invalid(
                    "sensing",
                    format!("is `noisy` or `exact`, got `{v}`"),
                ))
            }
            Some(_) => {
                return Err(ApiError::bad_request(
                    "invalid_body",
                    "`sensing` is `noisy` or `exact` (a string)",
                ))
            }
        };
        let goal: GoalRequest = from_value(Value::Object(obj))?;
        let legs = goal.legs()?;
        goal.settle()?;
        let load = match (payload, mass) {
            (Some(_), Some(_)) => {
                return Err(invalid("payload", "give `payload` or `mass`, not both"));
            }
            (Some(Value::String(name)), None) => LoadAsked::Payload(name),
            (Some(_), None) => {
                return Err(ApiError::bad_request(
                    "invalid_body",
                    "`payload` is a payload's name (a string)",
                ))
            }
            (None, Some(m)) => match m.as_f64() {
                Some(kg) if kg.is_finite() && (0.0..=MAX_MASS_KG).contains(&kg) => {
                    if legs.iter().any(|w| w.action.is_some()) {
                        return Err(invalid(
                            "mass",
                            "a goal that grips or releases carries the cell's payloads: \
                             give `payload` (or nothing) instead",
                        ));
                    }
                    LoadAsked::Mass(kg)
                }
                Some(kg) => {
                    return Err(invalid(
                        "mass",
                        format!("must be in [0, {MAX_MASS_KG}] kg, got {kg}"),
                    ))
                }
                None => {
                    return Err(ApiError::bad_request(
                        "invalid_body",
                        "`mass` is a number of kilograms",
                    ))
                }
            },
            (None, None) => LoadAsked::AsNow,
        };
        if let Some(patch) = &gains {
            super::gains::check_patch(patch)?;
        }
        Ok(Self {
            goal,
            gains,
            load,
            exact_first,
        })
    }
}

/// The request against the cell: its payload named, the candidate gains
/// merged into the gains in use.
fn read(s: &Services, req: PreviewRequest, names: &[String]) -> Result<Asked, ApiError> {
    let PreviewRequest {
        goal,
        gains,
        load,
        exact_first,
    } = req;
    // Checked when the request was read.
    let legs = goal.legs()?;
    let settle = goal.settle()?;
    let frame = goal.frame.unwrap_or_default();
    let actions: Vec<_> = legs.iter().map(|w| w.action).collect();
    let load = match load {
        LoadAsked::AsNow => Load::AsNow,
        LoadAsked::Mass(kg) => Load::Mass(kg),
        LoadAsked::Payload(name) => match names.iter().position(|n| *n == name) {
            Some(i) => Load::Payload(i),
            None => {
                return Err(ApiError::unprocessable(
                    "unknown_payload",
                    format!("`payload`: no payload {name:?} in the cell ({names:?})"),
                ))
            }
        },
    };
    let in_use = s.model.in_use();
    let (gains, design) = match gains {
        None => (in_use.gains.clone(), Some(in_use.design.clone())),
        Some(p) => (super::gains::merged(&in_use.gains, p)?, None),
    };
    Ok(Asked {
        legs: legs
            .iter()
            .map(|w| Leg {
                target: Vector3::from(w.target),
                duration: w.duration,
            })
            .collect(),
        actions,
        frame,
        timing: goal.profile,
        settle,
        gains,
        design,
        load,
        exact_first,
    })
}

/// What the blocking job found.
enum Outcome {
    Refused {
        reason: String,
        field: Option<String>,
    },
    Ran(Box<GoalReport>),
}

/// Designs, plans and runs the preview (on the blocking pool).
fn run(cfg: &Config, asked: &Asked, start: &PreviewStart) -> Result<Outcome, ApiError> {
    let refused = |e: GainsError| Outcome::Refused {
        reason: format!("gains: {}", e.message),
        field: Some(e.field),
    };
    let d = match asked
        .design
        .clone()
        .map_or_else(|| design(cfg, &asked.gains), Ok)
    {
        Ok(d) => d,
        Err(e) => return Ok(refused(e)),
    };
    // A mass that is not one of the cell's: the coupled loop carrying it
    // was never checked.
    if let Load::Mass(kg) = asked.load {
        if let Err(e) = d.check_carrying(&asked.gains, &ModelParams::nominal(cfg), kg) {
            return Ok(refused(GainsError::new(
                &e.field,
                format!("carrying {kg} kg: {}", e.message),
            )));
        }
    }
    let spec = goal_spec(
        &asked.gains,
        asked.legs.clone(),
        asked.actions.clone(),
        asked.frame,
    )
    .with_timing(asked.timing);
    let stages: Vec<Stage> = match spec.plan(cfg, start.reference, &start.layout) {
        Ok(s) => s,
        Err(e @ GoalError::Plan(_)) => {
            return Err(ApiError::unprocessable("invalid_goal", e.to_string()))
        }
        Err(e @ GoalError::Workspace { .. }) => {
            return Ok(Outcome::Refused {
                reason: e.to_string(),
                field: None,
            })
        }
    };
    let controller =
        match Controller::with_design(cfg, asked.gains.clone(), ModelParams::nominal(cfg), d) {
            Ok(c) => c,
            Err(e) => {
                return Ok(Outcome::Refused {
                    reason: e.to_string(),
                    field: None,
                })
            }
        };
    let run = if asked.exact_first {
        preview_exact_first
    } else {
        run_preview
    };
    Ok(Outcome::Ran(Box::new(run(
        cfg,
        controller,
        start,
        stages,
        asked.settle,
    ))))
}

/// The copy's start: the estimate now, or at rest where the open goals
/// end; with the payloads where the book has (or will have) them, and the
/// load of the request.
fn start_of(s: &Services, load: &Load) -> Result<(PreviewStart, PreviewFrom), ApiError> {
    let cfg = &s.config();
    let snap = s.snapshot();
    let book = s.goals.book.locked();
    let (mut start, from) = match book.last_open_end() {
        Some(end) => (
            PreviewStart::at_rest(cfg, Vector3::from(end), book.projected_layout()),
            PreviewFrom::QueueEnd,
        ),
        None => {
            let layout = book
                .cell()
                .map_or_else(|| Layout::new(&[]), |c| c.layout.clone());
            let est = cabletwin_core::estimator::Estimate {
                connection_point: Vector3::from(snap.connection_point),
                connection_point_velocity: Vector3::from(snap.connection_point_velocity),
                reflector: Vector3::from(snap.reflector),
                reflector_velocity: Vector3::zeros(),
                theta: snap.pendulum.theta,
                phi: snap.pendulum.phi,
                theta_dot: snap.pendulum.theta_dot,
                phi_dot: snap.pendulum.phi_dot,
            };
            (
                PreviewStart::from_estimate(&est, Vector3::from(snap.reference), layout),
                PreviewFrom::Now,
            )
        }
    };
    drop(book);
    let reflector = start.reference;
    let unload = |l: &mut Layout| {
        if let Some(j) = l.held() {
            let at = l.rest(j);
            let _ = l.release(&at);
        }
    };
    match *load {
        Load::AsNow => {}
        Load::Payload(i) if start.layout.held() == Some(i) => {}
        Load::Payload(i) => {
            unload(&mut start.layout);
            start
                .layout
                .hold(i)
                .map_err(|e| ApiError::unprocessable(e.reason(), e.to_string()))?;
        }
        Load::Mass(kg) => {
            unload(&mut start.layout);
            if kg > 0.0 {
                start.layout = start
                    .layout
                    .carrying(kg, reflector)
                    .map_err(|e| ApiError::unprocessable(e.reason(), e.to_string()))?;
            }
        }
    }
    Ok((start, from))
}

/// Previews a goal (shared by REST and the WebSocket `preview` command).
pub async fn preview(s: &Services, req: PreviewRequest) -> Result<PreviewView, ApiError> {
    // The cell's payload names: the body may name one, the placements do.
    let names: Vec<String> = {
        let book = s.goals.book.locked();
        book.cell().map(|c| c.names.clone()).unwrap_or_default()
    };
    let asked = read(s, req, &names)?;
    if s.snapshot().mode == crate::runtime::snapshot::Mode::Fault {
        return Err(ApiError::conflict(
            "in_fault",
            "the server is in fault (see the state's fault_reason): the estimate a preview \
             starts from is not to be trusted; POST /api/recover first",
        ));
    }
    let (start, from) = start_of(s, &asked.load)?;
    let cfg = s.config();
    let began = Instant::now();
    let controller = asked.gains.controller;
    let carried_kg = start.layout.carried_mass();
    let (outcome, compute_ms) = off_the_workers("the preview", move || {
        let r = run(&cfg, &asked, &start);
        (r, began.elapsed().as_secs_f64() * 1e3)
    })
    .await?;
    let mut view = PreviewView {
        feasible: false,
        reason: None,
        field: None,
        from,
        controller,
        carried_kg,
        seed: s.config().seed.wrapping_add(SEED_OFFSET),
        sensing: None,
        outcome: None,
        planned_duration: None,
        max_tracking_error_m: None,
        max_swing_rad: None,
        residual_swing_rad: None,
        final_error_m: None,
        settling_time_s: None,
        min_cable_force_n: None,
        max_cable_force_n: None,
        saturated_ticks: None,
        placements: Vec::new(),
        compute_ms,
        samples: None,
    };
    match outcome? {
        Outcome::Refused { reason, field } => {
            view.reason = Some(reason);
            view.field = field;
        }
        Outcome::Ran(r) => {
            let r = *r;
            if let Some(tx) = &s.rerun {
                let _ = tx.try_send(RerunMsg::Preview {
                    points: r.samples.reflector.clone(),
                });
            }
            view.feasible = true;
            view.sensing = Some(r.sensing);
            view.reason = r.reason;
            view.outcome = Some(r.outcome);
            view.planned_duration = Some(r.planned_duration);
            view.max_tracking_error_m = Some(r.max_tracking_error_m);
            view.max_swing_rad = Some(r.max_swing_rad);
            view.residual_swing_rad = Some(r.residual_swing_rad);
            view.final_error_m = Some(r.final_error_m);
            view.settling_time_s = Some(r.settling_time_s);
            view.min_cable_force_n = Some(r.min_cable_force_n);
            view.max_cable_force_n = Some(r.max_cable_force_n);
            view.saturated_ticks = Some(r.saturated_ticks);
            view.placements = r
                .releases
                .iter()
                .map(|p| {
                    p.placement(
                        names
                            .get(p.payload)
                            .cloned()
                            .unwrap_or_else(|| "mass".into()),
                    )
                })
                .collect();
            view.samples = Some(r.samples);
        }
    }
    Ok(view)
}
