//! The sensor faults injected into the simulated plant so far, as
//! `GET /api/sim/faults` lists them ([`super::faults`] injects them).

use serde::Serialize;
use utoipa::ToSchema;

use cabletwin_core::faults::{FaultKind, FaultSensor};

/// Faults the list keeps at most (the oldest are forgotten beyond).
pub const FAULT_LIST: usize = 1000;

/// One injected fault as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FaultView {
    /// Id, increasing from 1.
    pub id: u64,
    /// `tracker` or `encoder`.
    #[schema(value_type = String)]
    pub sensor: FaultSensor,
    /// Which one, from 0.
    pub index: usize,
    /// `beam_loss`, `outlier` or `stuck`.
    #[schema(value_type = String)]
    pub kind: FaultKind,
    /// How long, s (0: one sample).
    pub duration: f64,
    /// Metres (`outlier`, `stuck`).
    pub magnitude: f64,
    /// Simulated time it began (the state's `time`), s.
    pub start: f64,
    /// Simulated time it ends, s.
    pub end: f64,
    /// It acts now.
    pub active: bool,
}
