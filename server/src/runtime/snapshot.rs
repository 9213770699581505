//! The state snapshot the control loop publishes once per wall-clock tick:
//! the JSON of `GET /api/state`, of each WebSocket frame and of each telemetry
//! row. `Copy`, fixed size: building and sending one does not allocate.

use serde::Serialize;
use utoipa::ToSchema;

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// At rest on a set point.
    Holding,
    /// A goal is active (or being canceled).
    Moving,
    /// Something failed (the state's `fault_reason` says what): goals are
    /// refused, the plant is sent no commands and makes its safe reaction
    /// (the winches brought to rest, the cable lengths held).
    Fault,
}

/// Why the server is in `fault`. Displayed as the state's `fault_reason`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultReason {
    /// No valid sensor frame for this many control periods.
    Watchdog {
        /// The configured watchdog, periods.
        periods: u32,
    },
    /// The plant sent a value that cannot be a measurement.
    BadData {
        /// Which field.
        field: &'static str,
    },
    /// Too few sensors left to observe the robot (see the state's `sensors`).
    Sensors {
        /// What is missing.
        what: &'static str,
    },
    /// The estimate or the command was not finite (NaN or infinite): the
    /// plant is sent nothing more (its safe reaction follows).
    NonFinite {
        /// `estimate` or `command`.
        what: &'static str,
    },
    /// More deadline misses in a row than `deadline_misses_in_a_row`: the
    /// plant is sent nothing more.
    DeadlineMisses {
        /// The configured limit.
        limit: u32,
    },
    /// The control thread ran no period for this long (the supervision's
    /// finding): the plant is sent nothing more.
    Stalled {
        /// How long it had run none when found, ms.
        ms: u32,
    },
    /// The control thread panicked: no loop runs, the plant is sent
    /// nothing more; only a restart of the server helps.
    Panicked,
    /// The operator's quick stop (`POST /api/stop {"quick": true}`): the
    /// plant is sent nothing more, its drives brake; a recover takes over.
    QuickStop,
    /// The in-process simulated cell crashed (the loop ran it into a
    /// pulley, or swung its pendulum past what the simulation holds): it
    /// stands there; a recover puts it back at rest at its start.
    Crashed(crate::plant::crash::Crash),
}

impl std::fmt::Display for FaultReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultReason::Watchdog { periods } => write!(
                f,
                "watchdog: no valid sensor frame from the plant for {periods} control periods"
            ),
            FaultReason::BadData { field } => {
                write!(f, "plant sent an impossible measurement ({field})")
            }
            FaultReason::Sensors { what } => write!(f, "too few sensors: {what}"),
            FaultReason::NonFinite { what } => write!(
                f,
                "non-finite {what} (NaN or infinite): the plant is sent no more commands"
            ),
            FaultReason::DeadlineMisses { limit } => write!(
                f,
                "control loop: more than {limit} deadline misses in a row: the plant is sent \
                 no more commands"
            ),
            FaultReason::Stalled { ms } => write!(
                f,
                "control loop stalled: no period for {ms} ms: the plant is sent no more commands"
            ),
            FaultReason::Panicked => write!(
                f,
                "control loop panicked: no loop runs and the plant is sent no more commands; \
                 restart the server"
            ),
            FaultReason::Crashed(c) => write!(
                f,
                "the simulated cell {c}: it stands there; recover to put it back at rest at \
                 its start"
            ),
            FaultReason::QuickStop => write!(
                f,
                "quick stop (the operator's): the plant is sent no more commands, its drives \
                 bring the winches to rest and hold the cable lengths; recover to take over"
            ),
        }
    }
}

fn fault_reason_ser<S: serde::Serializer>(
    r: &Option<FaultReason>,
    s: S,
) -> Result<S::Ok, S::Error> {
    match r {
        None => s.serialize_none(),
        Some(r) => s.collect_str(r),
    }
}

/// The pendulum's estimated angles and rates (the paper's θ, φ, eq. 8).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, ToSchema)]
pub struct Pendulum {
    /// rad
    pub theta: f64,
    /// rad
    pub phi: f64,
    /// rad/s
    pub theta_dot: f64,
    /// rad/s
    pub phi_dot: f64,
}

/// The controller's online estimate of the end effector's masses
/// (`gains.mass_adaptation_s`; see `cabletwin_core::control::adaptation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct EstimatedMass {
    /// The whole end effector, connection point and reflector, kg.
    pub end_effector_kg: f64,
    /// The reflector, kg: told apart while a planned swing runs (`flat`),
    /// else the model's.
    pub reflector_kg: f64,
}

/// A payload's name in a fixed-size buffer (names are at most 64 bytes),
/// so a snapshot stays `Copy`; serialized as the string.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct PayloadName {
    bytes: [u8; 64],
    len: u8,
}

impl PayloadName {
    /// The name (cut at 64 bytes, on a character boundary).
    pub fn new(name: &str) -> Self {
        let mut end = name.len().min(64);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; 64];
        bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
        Self {
            bytes,
            len: end as u8,
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or("")
    }
}

impl std::fmt::Debug for PayloadName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl Serialize for PayloadName {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// One state sample (docs/api.md, "State fields").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct Snapshot {
    /// Simulated (or plant) time, s.
    pub time: f64,
    /// `holding`, `moving` or `fault`.
    pub mode: Mode,
    /// Null unless in fault.
    #[serde(serialize_with = "fault_reason_ser")]
    #[schema(value_type = Option<String>)]
    pub fault_reason: Option<FaultReason>,
    /// Id of the active goal, or null.
    pub active_goal: Option<u64>,
    /// Estimated connection point, m.
    pub connection_point: [f64; 3],
    /// Estimated connection point velocity, m/s.
    pub connection_point_velocity: [f64; 3],
    /// Estimated reflector (what the controller uses), m.
    pub reflector: [f64; 3],
    /// Ground-truth reflector of the simulated plant; null on hardware.
    pub reflector_true: Option<[f64; 3]>,
    /// Ground-truth connection point of the simulated plant; null on hardware.
    pub connection_point_true: Option<[f64; 3]>,
    /// Reflector set point now, m.
    pub reference: [f64; 3],
    /// `reference - reflector`, m.
    pub tracking_error: [f64; 3],
    /// Pendulum angles and rates.
    pub pendulum: Pendulum,
    /// Commanded cable forces, N.
    pub cable_forces: [f64; 3],
    /// Measured cable lengths, m.
    pub cable_lengths: [f64; 3],
    /// A force hit a limit this tick.
    pub saturated: bool,
    /// Deadline misses of the control loop since start.
    pub deadline_misses: u64,
    /// The online mass estimate; null while `gains.mass_adaptation_s` is 0.
    pub estimated_mass: Option<EstimatedMass>,
    /// The payload the gripper holds, or null.
    #[schema(value_type = Option<String>)]
    pub payload: Option<PayloadName>,
    /// Which sensors the estimate rests on: per laser tracker `ok`,
    /// `no_beam` or `rejected`, per encoder `ok`, `missing` or `rejected`,
    /// and `degraded` when it runs on fewer than all of them.
    pub sensors: cabletwin_core::estimator::SensorHealth,
    /// How well the model fits the machine, over the last second: the RMS
    /// of what the encoders (`cables_m`) and the trackers (`trackers_m`)
    /// read minus what the model predicts for them, the misfit of the
    /// connection point behind both (`misfit_m`), and `consistent`: within
    /// what the sensors' noise explains (null while it cannot be judged).
    pub model_residual: cabletwin_core::estimator::ModelResidual,
    /// The UDP link's counters (null on the simulated plant), as in
    /// `GET /api/timing`: `rejected` counts the datagrams the link refused,
    /// `rejecting` flags a burst of them.
    pub link: Option<crate::plant::udp::LinkStats>,
}

impl Snapshot {
    /// A snapshot at rest at `reflector` below `connection_point` before the
    /// first tick.
    pub fn initial(connection_point: [f64; 3], reflector: [f64; 3]) -> Self {
        Self {
            time: 0.0,
            mode: Mode::Holding,
            fault_reason: None,
            active_goal: None,
            connection_point,
            connection_point_velocity: [0.0; 3],
            reflector,
            reflector_true: None,
            connection_point_true: None,
            reference: reflector,
            tracking_error: [0.0; 3],
            pendulum: Pendulum::default(),
            cable_forces: [0.0; 3],
            cable_lengths: [0.0; 3],
            saturated: false,
            deadline_misses: 0,
            estimated_mass: None,
            payload: None,
            sensors: cabletwin_core::estimator::SensorHealth::ALL_OK,
            model_residual: cabletwin_core::estimator::ModelResidual::UNKNOWN,
            link: None,
        }
    }

    /// This snapshot with every number that is not finite (the NaN of a
    /// reading or an estimate that put the loop in fault, a diverged
    /// simulation) replaced by `shown`'s, the one published before it: the
    /// state and the telemetry carry the numbers their schema says, the last
    /// finite ones, while `fault_reason` names what went non-finite.
    pub fn finite_or(mut self, shown: &Snapshot) -> Self {
        fn finite(v: &[f64]) -> bool {
            v.iter().all(|x| x.is_finite())
        }
        fn keep(x: &mut [f64; 3], shown: [f64; 3]) {
            if !finite(x) {
                *x = shown;
            }
        }
        fn keep_opt(x: &mut Option<[f64; 3]>, shown: Option<[f64; 3]>) {
            if x.is_some_and(|v| !finite(&v)) {
                *x = shown;
            }
        }
        fn keep_one(x: &mut f64, shown: f64) {
            if !x.is_finite() {
                *x = shown;
            }
        }
        keep_one(&mut self.time, shown.time);
        keep(&mut self.connection_point, shown.connection_point);
        keep(
            &mut self.connection_point_velocity,
            shown.connection_point_velocity,
        );
        keep(&mut self.reflector, shown.reflector);
        keep_opt(&mut self.reflector_true, shown.reflector_true);
        keep_opt(&mut self.connection_point_true, shown.connection_point_true);
        keep(&mut self.reference, shown.reference);
        keep(&mut self.tracking_error, shown.tracking_error);
        let (p, q) = (&mut self.pendulum, shown.pendulum);
        keep_one(&mut p.theta, q.theta);
        keep_one(&mut p.phi, q.phi);
        keep_one(&mut p.theta_dot, q.theta_dot);
        keep_one(&mut p.phi_dot, q.phi_dot);
        keep(&mut self.cable_forces, shown.cable_forces);
        keep(&mut self.cable_lengths, shown.cable_lengths);
        if self
            .estimated_mass
            .is_some_and(|m| !finite(&[m.end_effector_kg, m.reflector_kg]))
        {
            self.estimated_mass = shown.estimated_mass;
        }
        let (r, q) = (&mut self.model_residual, shown.model_residual);
        keep_one(&mut r.cables_m, q.cables_m);
        keep_one(&mut r.trackers_m, q.trackers_m);
        keep(&mut r.misfit_m, q.misfit_m);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_number_shows_the_last_finite_one_and_nothing_else_changes() {
        let mut shown = Snapshot::initial([0.1, 0.2, 1.0], [0.1, 0.2, 0.7]);
        shown.connection_point_true = Some([0.1, 0.2, 1.0]);
        let mut s = Snapshot::initial([0.3, 0.4, 1.1], [0.3, 0.4, 0.8]);
        s.time = 2.0;
        s.reflector = [f64::NAN, 0.4, 0.8];
        s.connection_point_true = Some([0.0, f64::INFINITY, 1.0]);
        s.reflector_true = Some([0.3, 0.4, 0.8]);
        s.pendulum.theta = f64::NAN;
        s.pendulum.phi = 0.01;
        s.cable_forces = [1.0, f64::NEG_INFINITY, 2.0];
        s.estimated_mass = Some(EstimatedMass {
            end_effector_kg: f64::NAN,
            reflector_kg: 0.2,
        });
        s.model_residual.cables_m = f64::NAN;
        let f = s.finite_or(&shown);
        // The non-finite ones are the last shown, whole vectors at a time.
        assert_eq!(f.reflector, shown.reflector);
        assert_eq!(f.connection_point_true, shown.connection_point_true);
        assert_eq!(f.pendulum.theta, shown.pendulum.theta);
        assert_eq!(f.cable_forces, shown.cable_forces);
        assert_eq!(f.estimated_mass, shown.estimated_mass);
        assert_eq!(f.model_residual.cables_m, shown.model_residual.cables_m);
        // The finite ones are this snapshot's.
        assert_eq!(f.time, 2.0);
        assert_eq!(f.connection_point, [0.3, 0.4, 1.1]);
        assert_eq!(f.reflector_true, Some([0.3, 0.4, 0.8]));
        assert_eq!(f.pendulum.phi, 0.01);
        // The JSON has numbers only (serde writes a NaN as null).
        let v = serde_json::to_value(f).unwrap();
        assert!(v["pendulum"]["theta"].is_number());
        assert!(v["model_residual"]["cables_m"].is_number());
        for field in ["reflector", "cable_forces", "connection_point_true"] {
            assert!(v[field].as_array().unwrap().iter().all(|x| x.is_number()));
        }
    }

    #[test]
    fn serializes_with_api_field_names() {
        let mut s = Snapshot::initial([0.0, 0.0, 1.0], [0.0, 0.0, 0.7]);
        s.mode = Mode::Fault;
        s.fault_reason = Some(FaultReason::Watchdog { periods: 50 });
        let v = serde_json::to_value(s).unwrap();
        let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        let mut want = vec![
            "time",
            "mode",
            "fault_reason",
            "active_goal",
            "connection_point",
            "connection_point_velocity",
            "reflector",
            "reflector_true",
            "connection_point_true",
            "reference",
            "tracking_error",
            "pendulum",
            "cable_forces",
            "cable_lengths",
            "saturated",
            "deadline_misses",
            "estimated_mass",
            "payload",
            "sensors",
            "model_residual",
            "link",
        ];
        want.sort();
        assert_eq!(keys, want);
        assert_eq!(v["mode"], "fault");
        assert!(v["fault_reason"]
            .as_str()
            .unwrap()
            .contains("50 control periods"));
        assert!(v["reflector_true"].is_null());
        assert_eq!(v["reflector"][2], 0.7);
        let p = v["pendulum"].as_object().unwrap();
        assert_eq!(p.len(), 4);
        assert!(p.contains_key("theta_dot"));
    }
}
