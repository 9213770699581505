//! The end-to-end tests that can share the machine, in one test binary:
//! each module starts the real `cabletwin` binary (and `cabletwin emulate`
//! where it needs a plant over UDP) on free ports through the helpers of
//! `cabletwin_e2e` and talks to it over HTTP, WebSocket and UDP only.
//!
//! One binary rather than one per file: Cargo builds and links each
//! integration-test file as its own crate and runs the binaries one after
//! another, so fourteen of them cost fourteen links and their long tests
//! (the journal's crash test, the on-line calibration, the security suite)
//! waited for each other: 96 s one after another, 68 s here, where libtest
//! runs them side by side on its threads. The tests that need the machine
//! to themselves stay binaries of their own, which cargo runs one after
//! another: the plant over a real-time UDP link (`e2e_udp`, `e2e_faults`,
//! `e2e_link_auth`, `e2e_safe_stop`, `e2e_failure_matrix`,
//! `e2e_calibration_udp`), where a loop that misses periods because a
//! neighbour is busy loses the link; the floods with the operator's
//! latency measured (`e2e_abuse`); every experiment on every core
//! (`results_drift`); a counting global allocator (`alloc`); and the
//! in-process `props` and `layers`.

/// The binary under test; Cargo gives its path to this package's
/// integration tests only.
const BIN: &str = env!("CARGO_BIN_EXE_cabletwin");

#[path = "../calibration_common/mod.rs"]
mod calibration_common;

mod api;
mod calibration;
mod cli_calibrate;
mod journal;
mod journal_full;
mod online_calibration;
mod pickplace;
mod preview;
mod realtime;
mod rerun;
mod security;
mod supervision;
mod systemd;
mod ws;
