//! Sensor faults injected into the simulated plant, to see the estimator
//! and the controller ride through them (core's [`cabletwin_core::faults`]).
//! A fault starts when the control loop takes it; its end is in simulated
//! time.

use serde_json::{json, Value};

use super::error::ApiError;
use super::injected::{FaultView, FAULT_LIST};
use super::services::Services;
use crate::plant::PlantKind;
use crate::runtime::control_loop::Command;
use crate::sync::Locked;
use cabletwin_core::faults::{
    FaultKind, FaultSensor, SensorFault, MAX_DURATION_S, MAX_MAGNITUDE_M,
};

/// The body of `POST /api/sim/faults` as the OpenAPI spec describes it:
/// one form per sensor, so the spec says which indices each has (trackers
/// 0 to 3, encoders 0 to 2), from the same counts [`read`] checks against.
/// Only the spec uses it.
pub struct FaultBody;

impl utoipa::PartialSchema for FaultBody {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{
            AdditionalProperties, ObjectBuilder, OneOfBuilder, SchemaType, Type,
        };
        let number = |min: f64, max: f64, description: &str| {
            ObjectBuilder::new()
                .schema_type(Type::Number)
                .minimum(Some(min))
                .maximum(Some(max))
                .description(Some(description))
        };
        let form = |sensor: FaultSensor, name: &str| {
            ObjectBuilder::new()
                .property(
                    "sensor",
                    ObjectBuilder::new()
                        .schema_type(Type::String)
                        .enum_values(Some([name])),
                )
                .required("sensor")
                .property(
                    "index",
                    ObjectBuilder::new()
                        .schema_type(Type::Integer)
                        .minimum(Some(0.0))
                        .maximum(Some((sensor.count() - 1) as f64))
                        .description(Some("Which one, from 0")),
                )
                .required("index")
                .property(
                    "kind",
                    ObjectBuilder::new()
                        .schema_type(Type::String)
                        .enum_values(Some(["beam_loss", "outlier", "stuck"])),
                )
                .required("kind")
                .property(
                    "duration",
                    number(0.0, MAX_DURATION_S, "How long, s (0: one sample)"),
                )
                .required("duration")
                .property(
                    "magnitude",
                    number(
                        -MAX_MAGNITUDE_M,
                        MAX_MAGNITUDE_M,
                        "Metres, for `outlier` (the offset) and `stuck` (added to the value it \
                         sticks at); default 0",
                    )
                    .schema_type(SchemaType::from_iter([Type::Number, Type::Null])),
                )
                .additional_properties(Some(AdditionalProperties::FreeForm(false)))
        };
        OneOfBuilder::new()
            .item(form(FaultSensor::Tracker, "tracker"))
            .item(form(FaultSensor::Encoder, "encoder"))
            .into()
    }
}

impl utoipa::ToSchema for FaultBody {}

fn invalid(field: &str, message: impl std::fmt::Display) -> ApiError {
    ApiError::unprocessable("invalid_fault", format!("`{field}`: {message}"))
}

/// Reads a fault body; every wrong field is a 422 that names it.
pub fn read(body: Value) -> Result<SensorFault, ApiError> {
    let Value::Object(obj) = body else {
        return Err(ApiError::bad_request(
            "invalid_body",
            "a fault is a JSON object: {\"sensor\", \"index\", \"kind\", \"duration\", \"magnitude\"}",
        ));
    };
    if let Some(k) = obj
        .keys()
        .find(|k| !["sensor", "index", "kind", "duration", "magnitude"].contains(&k.as_str()))
    {
        return Err(ApiError::bad_request(
            "invalid_body",
            format!("unknown field `{k}` (sensor, index, kind, duration, magnitude)"),
        ));
    }
    let sensor = match obj.get("sensor").and_then(Value::as_str) {
        Some("tracker") => FaultSensor::Tracker,
        Some("encoder") => FaultSensor::Encoder,
        _ => {
            return Err(invalid(
                "sensor",
                format!(
                    "must be \"tracker\" or \"encoder\", got {}",
                    show(obj.get("sensor"))
                ),
            ))
        }
    };
    let count = sensor.count();
    // An integral number is an integer, as JSON Schema counts it (`2.0`).
    let integral = |v: &Value| {
        v.as_u64().or_else(|| {
            v.as_f64()
                .filter(|f| f.fract() == 0.0 && *f >= 0.0 && *f < 1e15)
                .map(|f| f as u64)
        })
    };
    let index = match obj.get("index").and_then(integral) {
        Some(i) if (i as usize) < count => i as usize,
        _ => {
            return Err(invalid(
                "index",
                format!(
                    "must be an integer 0 to {}, got {}",
                    count - 1,
                    show(obj.get("index"))
                ),
            ))
        }
    };
    let kind = match obj.get("kind").and_then(Value::as_str) {
        Some("beam_loss") => FaultKind::BeamLoss,
        Some("outlier") => FaultKind::Outlier,
        Some("stuck") => FaultKind::Stuck,
        _ => {
            return Err(invalid(
                "kind",
                format!(
                    "must be \"beam_loss\", \"outlier\" or \"stuck\", got {}",
                    show(obj.get("kind"))
                ),
            ))
        }
    };
    let duration = match obj.get("duration").and_then(Value::as_f64) {
        Some(d) if d.is_finite() && (0.0..=MAX_DURATION_S).contains(&d) => d,
        _ => {
            return Err(invalid(
                "duration",
                format!(
                    "must be a number of seconds in [0, {MAX_DURATION_S}] (0: one sample), got {}",
                    show(obj.get("duration"))
                ),
            ))
        }
    };
    let magnitude = match obj.get("magnitude") {
        None | Some(Value::Null) => 0.0,
        Some(v) => match v.as_f64() {
            Some(m) if m.is_finite() && m.abs() <= MAX_MAGNITUDE_M => m,
            _ => {
                return Err(invalid(
                    "magnitude",
                    format!("must be a number of metres within ±{MAX_MAGNITUDE_M}, got {v}"),
                ))
            }
        },
    };
    Ok(SensorFault {
        sensor,
        index,
        kind,
        start_s: 0.0,
        duration_s: duration,
        magnitude_m: magnitude,
    })
}

fn show(v: Option<&Value>) -> String {
    v.map_or("nothing".into(), Value::to_string)
}

/// Injects `fault` into the simulated plant, starting when the control
/// loop takes it; answers once it is in the journal.
pub async fn inject(s: &Services, fault: SensorFault) -> Result<FaultView, ApiError> {
    if s.model.plant != PlantKind::Sim {
        return Err(ApiError::conflict(
            "not_simulated",
            "faults are injected into the simulated plant only; this server drives hardware",
        ));
    }
    // The server's time (the state's), which the list compares with; the
    // plant keeps its own. The loop takes the fault at its next period.
    let start = s.snapshot().time;
    let dt = s.config().dt();
    // Ids from the journal: never one given before, across restarts.
    let id = s.journal.next_fault_id();
    let mut view = FaultView {
        id,
        sensor: fault.sensor,
        index: fault.index,
        kind: fault.kind,
        duration: fault.duration_s,
        magnitude: fault.magnitude_m,
        start,
        end: start + fault.duration_s.max(dt),
        active: true,
    };
    // The record first: a fault whose record cannot be committed is
    // refused before the plant takes it (503 journal_failed); one the
    // loop then refuses is recorded again as never active.
    s.journal.fault(id, &view);
    s.durable().await?;
    let taken = s
        .control
        .ask(|reply| Command::InjectFault { fault, reply })
        .await
        .and_then(|r| r.map_err(|e| ApiError::conflict("faults_full", e.to_string())));
    if let Err(e) = taken {
        view.active = false;
        view.end = view.start;
        s.journal.fault(id, &view);
        let _ = s.durable().await;
        return Err(e);
    }
    {
        let mut list = s.control.faults.locked();
        list.push(view.clone());
        if list.len() > FAULT_LIST {
            list.remove(0);
        }
    }
    Ok(view)
}

/// The audit's summary of an injected fault: `fault 3: tracker 1 beam_loss for 2 s`.
pub fn fault_summary(view: &FaultView) -> String {
    format!(
        "fault {}: {} {} {} for {} s",
        view.id,
        json!(view.sensor).as_str().unwrap_or("?"),
        view.index,
        json!(view.kind).as_str().unwrap_or("?"),
        view.duration
    )
}
