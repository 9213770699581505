//! The experiments of `cabletwin experiment` (docs/experiments.md), on the
//! simulated robot in simulated time: the top layer of the core, which
//! nothing else in it uses.
//!
//! | module | experiment |
//! | --- | --- |
//! | [`scenario`] | `headline`, `fast`, `robustness`: a move or a reference on the closed loop, measured ([`scenario::MoveMetrics`]) |
//! | [`pickplace`] | `pickplace`: the built-in cell's job through the stage engine |
//! | [`min_time`] | `min_time`: the job's legs and random moves planned at minimum time, for the reference solver |
//! | [`faults`] | `faults`: the `headline` move under each sensor fault |
//! | [`preview`] | `preview`: a goal previewed, then run, and the two compared |
//! | [`online`] | `online_calibration`: the on-line calibration through goals, a pulley moved |

pub mod faults;
pub mod min_time;
pub mod online;
pub mod pickplace;
pub mod preview;
pub mod scenario;
