//! What the control thread asks of the OS in real-time mode (spinning
//! waits, the default; `--no-spin` asks for none of it, for tests and for a
//! desk where the loop may share its core):
//!
//! 1. **memory locked**: `mlockall(MCL_CURRENT | MCL_FUTURE)` once at start,
//!    on the whole process before its threads start, so no page the loop
//!    touches is ever swapped out or faulted in (needs root, CAP_IPC_LOCK or
//!    a large enough `RLIMIT_MEMLOCK`);
//! 2. **pinned**: the control thread runs on one CPU only (config
//!    `control_cpu`, default the last one), where it keeps its caches;
//! 3. **SCHED_FIFO** at [`RT_PRIORITY`] (root or CAP_SYS_NICE): the thread
//!    preempts everything at normal priority when its deadline comes; it
//!    sleeps most of each period, so it cannot starve the others.
//!
//! Each step that the OS refuses is a warning, and the loop runs without it;
//! with `--rt-strict` the server refuses to start instead.

/// SCHED_FIFO priority the control thread asks for (1-99).
pub const RT_PRIORITY: u8 = 50;

/// What real-time mode asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RtOptions {
    /// Real-time mode at all (the loop spins before deadlines).
    pub enabled: bool,
    /// Refuse to run when any step is refused.
    pub strict: bool,
    /// The CPU to pin the control thread to (`None`: the last one).
    pub cpu: Option<usize>,
}

/// A step the OS refused, with its reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{step}: {reason}")]
pub struct RtRefused {
    /// `mlockall`, `pin to CPU n` or `SCHED_FIFO`.
    pub step: String,
    /// What the OS said, and what would allow it.
    pub reason: String,
}

/// A CPU named (a config field, a flag) that this machine does not have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {cpu}, but this machine has {cpus} CPU{} (0 to {})", if *cpus == 1 { "" } else { "s" }, cpus - 1)]
pub struct NoSuchCpu {
    /// Where it was named: `config field `control_cpu``, `--realtime-cpu`.
    pub what: String,
    /// The CPU named.
    pub cpu: usize,
    /// How many this process may run on.
    pub cpus: usize,
}

/// The number of CPUs this process may run on.
pub fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The CPU the control thread goes on: `cpu`, checked, or the last one.
pub fn control_cpu(cpu: Option<usize>) -> Result<usize, NoSuchCpu> {
    match cpu {
        None => Ok(cpus() - 1),
        Some(c) => existing_cpu("config field `control_cpu`", c),
    }
}

/// `cpu` if this machine has it; else the error names `what` (a config
/// field, a flag) and the CPUs there are.
pub fn existing_cpu(what: &str, cpu: usize) -> Result<usize, NoSuchCpu> {
    let n = cpus();
    if cpu < n {
        return Ok(cpu);
    }
    Err(NoSuchCpu {
        what: what.to_string(),
        cpu,
        cpus: n,
    })
}

/// Step 1, for the whole process: call before any thread starts.
#[cfg(target_os = "linux")]
pub fn lock_memory() -> Result<(), RtRefused> {
    use rustix::mm::{mlockall, MlockAllFlags};
    mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE).map_err(|e| RtRefused {
        step: "mlockall".into(),
        reason: format!(
            "{e} (needs root, CAP_IPC_LOCK or `ulimit -l unlimited`); pages may be swapped out under the loop"
        ),
    })
}

/// Step 1 where the OS has no `mlockall` we call.
#[cfg(not(target_os = "linux"))]
pub fn lock_memory() -> Result<(), RtRefused> {
    Err(RtRefused {
        step: "mlockall".into(),
        reason: "only on Linux".into(),
    })
}

/// Steps 2 and 3, for the calling thread (the control thread, at its start).
pub fn setup_control_thread(cpu: usize) -> Vec<RtRefused> {
    [pin(cpu), elevate()]
        .into_iter()
        .filter_map(Result::err)
        .collect()
}

#[cfg(target_os = "linux")]
fn pin(cpu: usize) -> Result<(), RtRefused> {
    use rustix::thread::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    set.set(cpu);
    sched_setaffinity(None, &set).map_err(|e| RtRefused {
        step: format!("pin to CPU {cpu}"),
        reason: e.to_string(),
    })
}

#[cfg(not(target_os = "linux"))]
fn pin(cpu: usize) -> Result<(), RtRefused> {
    Err(RtRefused {
        step: format!("pin to CPU {cpu}"),
        reason: "only on Linux".into(),
    })
}

#[cfg(unix)]
fn elevate() -> Result<(), RtRefused> {
    use thread_priority::{
        set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
        ThreadPriority, ThreadSchedulePolicy,
    };
    let refused = |reason: String| RtRefused {
        step: "SCHED_FIFO".into(),
        reason: format!("{reason} (needs root or CAP_SYS_NICE)"),
    };
    let p = ThreadPriority::Crossplatform(RT_PRIORITY.try_into().map_err(refused)?);
    set_thread_priority_and_policy(
        thread_native_id(),
        p,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| refused(format!("{e:?}")))
}

#[cfg(not(unix))]
fn elevate() -> Result<(), RtRefused> {
    Err(RtRefused {
        step: "SCHED_FIFO".into(),
        reason: "real-time priority only on unix".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_cpu_defaults_to_the_last_and_refuses_a_missing_one() {
        let n = cpus();
        assert_eq!(control_cpu(None), Ok(n - 1));
        assert_eq!(control_cpu(Some(0)), Ok(0));
        let e = control_cpu(Some(n)).unwrap_err().to_string();
        assert!(
            e.contains("control_cpu") && e.contains(&n.to_string()),
            "{e}"
        );
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn pinning_puts_the_thread_on_that_cpu() {
        let cpu = control_cpu(None).unwrap();
        let on = std::thread::spawn(move || {
            pin(cpu).expect("pin");
            // Spin a little so the scheduler moves us there if it had not.
            let t = std::time::Instant::now();
            while t.elapsed() < std::time::Duration::from_millis(5) {
                std::hint::spin_loop();
            }
            rustix::thread::sched_getcpu()
        })
        .join()
        .unwrap();
        assert_eq!(on, cpu);
    }
}
