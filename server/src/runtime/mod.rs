//! What runs on the server's own threads, beside the async workers of the
//! API, and what crosses between them (ARCHITECTURE.md draws it):
//!
//! | module | thread | what crosses |
//! | --- | --- | --- |
//! | [`control_loop`] | the control thread: read → update → write every period, never waits | commands in over a bounded channel; a [`snapshot::Snapshot`] out each tick |
//! | [`realtime`] (and [`crate::ticker`]) | the control thread: absolute deadlines, memory locking, CPU pinning, SCHED_FIFO | |
//! | [`latest`] | | the single-writer cell the loop publishes the snapshot into without waiting |
//! | [`snapshot`] | | the state of `GET /api/state` |
//! | [`steal`] | the steal watcher: the CPU time the host (a hypervisor) took, once a second | `/proc/stat` read off the control thread |
//! | [`supervision`] | the watchdog thread (under systemd) | the loop's heartbeat: alive and on time, or why not |
//! | [`telemetry`] | the collector: snapshots into the telemetry ring and the goal book | |
//! | [`rerun_log`] | the Rerun logger: the 3D scene and time series on `sim_time` | |

pub mod control_loop;
pub mod latest;
pub mod realtime;
pub mod rerun_log;
pub mod snapshot;
pub mod steal;
pub mod supervision;
pub mod telemetry;
