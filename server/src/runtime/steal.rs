//! The CPU time the host took from this machine (its "steal"): on a virtual
//! machine the hypervisor runs someone else on our virtual CPUs now and then,
//! and a control thread whose CPU is taken for tens of milliseconds misses
//! its deadlines however little its own work takes. Linux counts it per CPU
//! in `/proc/stat` (the 8th number of each `cpu` line, in `USER_HZ` ticks);
//! on bare metal it stays 0.
//!
//! Never read on the control thread: `GET /api/timing` reads `/proc/stat`
//! itself (a small procfs read, in the handler) against the counters at the
//! server's start ([`StealWatch::since_start`]), and the steal watcher's
//! thread ([`spawn_watcher`]) samples it once a second, keeps the worst
//! second, and says in the log when the host took more than
//! [`LOG_ABOVE_MS`] in a second in which the loop missed deadlines: those
//! misses are the host's, not a slow tick's.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;
use utoipa::ToSchema;

/// Steal over one second above which, with deadline misses in it, the
/// watcher logs that the host took the time, ms.
pub const LOG_ABOVE_MS: u64 = 20;

/// The steal counters of one `/proc/stat` read, in `USER_HZ` ticks.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StealTicks {
    /// The aggregate `cpu` line's (every CPU), or the sum of the per-CPU
    /// lines where it is missing or malformed.
    pub total: u64,
    /// Per CPU, indexed by the CPU's number; `None` where its line is
    /// missing or malformed.
    pub per_cpu: Vec<Option<u64>>,
}

/// The steal counters in a `/proc/stat` text; `None` when no `cpu` line
/// has a steal column (not Linux's `/proc/stat`, a kernel before 2.6.11).
/// A malformed line is skipped, never a panic.
pub fn parse_proc_stat(text: &str) -> Option<StealTicks> {
    let mut total = None;
    let mut per_cpu: Vec<Option<u64>> = Vec::new();
    for line in text.lines() {
        let mut words = line.split_ascii_whitespace();
        let Some(name) = words.next().and_then(|w| w.strip_prefix("cpu")) else {
            continue;
        };
        // user nice system idle iowait irq softirq steal [guest guest_nice]
        let steal = words.nth(7).and_then(|w| w.parse::<u64>().ok());
        if name.is_empty() {
            total = steal.or(total);
        } else if let Ok(cpu) = name.parse::<usize>() {
            // A CPU number far beyond any machine's is a malformed line.
            if cpu >= 4096 {
                continue;
            }
            if per_cpu.len() <= cpu {
                per_cpu.resize(cpu + 1, None);
            }
            per_cpu[cpu] = steal;
        }
    }
    if total.is_none() && per_cpu.iter().all(Option::is_none) {
        return None;
    }
    let total = total.unwrap_or_else(|| per_cpu.iter().flatten().sum());
    Some(StealTicks { total, per_cpu })
}

/// `/proc/stat`'s steal counters now (`None`: not readable, not Linux).
pub fn read() -> Option<StealTicks> {
    parse_proc_stat(&std::fs::read_to_string("/proc/stat").ok()?)
}

/// Ticks of `/proc/stat` per second (`USER_HZ`).
fn ticks_per_second() -> u64 {
    #[cfg(target_os = "linux")]
    {
        rustix::param::clock_ticks_per_second().max(1)
    }
    #[cfg(not(target_os = "linux"))]
    {
        100
    }
}

/// Ticks to ms.
fn ms(ticks: u64) -> u64 {
    ticks.saturating_mul(1000) / ticks_per_second()
}

/// The CPU time the host took since the server started (`GET /api/timing`'s
/// `host_steal`): on bare metal every figure is 0.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct HostSteal {
    /// On every CPU together, ms.
    pub total_ms: u64,
    /// Per CPU (index: the CPU's number), ms; null for a CPU whose counter
    /// is not there.
    pub per_cpu_ms: Vec<Option<u64>>,
    /// The CPU the control thread is pinned to (real-time mode), null when
    /// it is not pinned.
    pub control_cpu: Option<usize>,
    /// On the control thread's CPU, ms (null when it is not pinned): what
    /// the loop lost to the host.
    pub control_cpu_ms: Option<u64>,
    /// The most the host took in one second on every CPU together, ms
    /// (sampled once a second; 0 in the first second).
    pub worst_second_ms: u64,
}

/// The steal counters at the server's start, and the watcher's figures.
#[derive(Debug)]
pub struct StealWatch {
    start: Option<StealTicks>,
    /// The control thread's pinned CPU (`usize::MAX`: not pinned).
    control_cpu: AtomicUsize,
    worst_second_ms: AtomicU64,
}

impl Default for StealWatch {
    fn default() -> Self {
        Self::new(read())
    }
}

impl StealWatch {
    /// From the counters at the start (`None`: no `/proc/stat`).
    pub fn new(start: Option<StealTicks>) -> Self {
        Self {
            start,
            control_cpu: AtomicUsize::new(usize::MAX),
            worst_second_ms: AtomicU64::new(0),
        }
    }

    /// The control thread is pinned to `cpu`.
    pub fn pinned(&self, cpu: usize) {
        self.control_cpu.store(cpu, Ordering::Relaxed);
    }

    /// The control thread's pinned CPU.
    pub fn control_cpu(&self) -> Option<usize> {
        let c = self.control_cpu.load(Ordering::Relaxed);
        (c != usize::MAX).then_some(c)
    }

    /// The host's steal since the start, read now (`None`: no `/proc/stat`).
    pub fn since_start(&self) -> Option<HostSteal> {
        self.between_start_and(&read()?)
    }

    /// The host's steal from the start to `now`.
    pub fn between_start_and(&self, now: &StealTicks) -> Option<HostSteal> {
        let start = self.start.as_ref()?;
        let d = diff(start, now);
        let control_cpu = self.control_cpu();
        Some(HostSteal {
            total_ms: ms(d.total),
            per_cpu_ms: d.per_cpu.iter().map(|t| t.map(ms)).collect(),
            control_cpu,
            control_cpu_ms: control_cpu.and_then(|c| d.per_cpu.get(c).copied().flatten().map(ms)),
            worst_second_ms: self.worst_second_ms.load(Ordering::Relaxed),
        })
    }
}

/// `now - then`, per counter (a counter that went back, or is missing at
/// either end, counts none).
fn diff(then: &StealTicks, now: &StealTicks) -> StealTicks {
    StealTicks {
        total: now.total.saturating_sub(then.total),
        per_cpu: now
            .per_cpu
            .iter()
            .enumerate()
            .map(|(i, n)| {
                Some(
                    n.as_ref()?
                        .saturating_sub(then.per_cpu.get(i).copied().flatten()?),
                )
            })
            .collect(),
    }
}

/// What the steal watcher watches beside the host: the loop's deadline
/// misses and its stop flag, and where its figures go (the control loop's
/// shared state, which names this module, not this module it).
pub trait Watched: Send + Sync + 'static {
    /// Where the watcher's figures go.
    fn steal(&self) -> &StealWatch;
    /// The loop's deadline misses since start.
    fn deadline_misses(&self) -> u64;
    /// Whether the server is stopping (the watcher ends).
    fn stopped(&self) -> bool;
}

/// The steal watcher: once a second, the host's steal over that second
/// (the worst kept for `/api/timing`) and, when it passes
/// [`LOG_ABOVE_MS`] (on the control thread's CPU when it is pinned, on
/// every CPU otherwise) while the loop missed deadlines, a warning that
/// says the misses are the host's. Ends once the loop's stop flag is set;
/// none without `/proc/stat`.
pub fn spawn_watcher<W: Watched>(shared: Arc<W>) -> Option<std::thread::JoinHandle<()>> {
    let mut last = read()?;
    std::thread::Builder::new()
        .name("steal-watch".into())
        .spawn(move || {
            let mut at = Instant::now();
            let mut misses = shared.deadline_misses();
            while !shared.stopped() {
                std::thread::sleep(Duration::from_millis(100));
                if at.elapsed() < Duration::from_secs(1) {
                    continue;
                }
                let Some(now) = read() else { continue };
                let seconds = at.elapsed().as_secs_f64();
                at = Instant::now();
                let d = diff(&last, &now);
                last = now;
                let total = ms(d.total);
                shared
                    .steal()
                    .worst_second_ms
                    .fetch_max((total as f64 / seconds) as u64, Ordering::Relaxed);
                let m = shared.deadline_misses();
                let missed = m.saturating_sub(misses);
                misses = m;
                let cpu = shared.steal().control_cpu();
                let on_cpu = cpu.and_then(|c| d.per_cpu.get(c).copied().flatten().map(ms));
                if missed > 0 && on_cpu.unwrap_or(total) > LOG_ABOVE_MS {
                    let on = match (cpu, on_cpu) {
                        (Some(c), Some(t)) => {
                            format!(" ({t} ms of it on CPU {c}, the control loop's)")
                        }
                        _ => String::new(),
                    };
                    tracing::warn!(
                        "the hypervisor took {total} ms of CPU time in the last {seconds:.1} s \
                         (steal){on}: the {missed} deadline misses there are the host's, not \
                         the loop's"
                    );
                }
            }
        })
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "\
cpu  10132153 290696 3084719 46828483 16683 0 25195 175628 0 0
cpu0 1393280 32966 572056 13343292 6130 0 17875 95000 0 0
cpu1 1335 2 3
cpu1x 1 2 3 4 5 6 7 8
cpu2 1 2 3 4 5 6 7 not-a-number
cpu3 1 2 3 4 5 6 7 80628 0 0
intr 1462898 0 0
ctxt 115315133
btime 1700000000
cpu
";

    #[test]
    fn the_steal_column_is_read_and_a_malformed_line_skipped() {
        let t = parse_proc_stat(SAMPLE).expect("a cpu line with steal");
        assert_eq!(t.total, 175628);
        // cpu1's line is too short, cpu2's steal not a number: unknown;
        // `cpu1x` is no CPU; the bare `cpu` line at the end changes nothing.
        assert_eq!(t.per_cpu, vec![Some(95000), None, None, Some(80628)]);
        // No aggregate line: the CPUs' sum.
        let t = parse_proc_stat("cpu0 0 0 0 0 0 0 0 5\ncpu1 0 0 0 0 0 0 0 7\n").unwrap();
        assert_eq!(t.total, 12);
        assert_eq!(parse_proc_stat(""), None);
        assert_eq!(
            parse_proc_stat("cpu 1 2 3\nintr 5\n"),
            None,
            "no steal column"
        );
        assert_eq!(parse_proc_stat("cpu99999999 0 0 0 0 0 0 0 5\n"), None);
    }

    #[test]
    fn steal_since_the_start_is_per_cpu_and_on_the_control_cpu() {
        let start = parse_proc_stat(
            "cpu 0 0 0 0 0 0 0 100\ncpu0 0 0 0 0 0 0 0 40\ncpu1 0 0 0 0 0 0 0 60\n",
        );
        let w = StealWatch::new(start);
        let now = parse_proc_stat(
            "cpu 0 0 0 0 0 0 0 130\ncpu0 0 0 0 0 0 0 0 45\ncpu1 0 0 0 0 0 0 0 85\n",
        )
        .unwrap();
        let hz = ticks_per_second();
        let s = w.between_start_and(&now).unwrap();
        assert_eq!(s.total_ms, 30 * 1000 / hz);
        assert_eq!(
            s.per_cpu_ms,
            vec![Some(5 * 1000 / hz), Some(25 * 1000 / hz)]
        );
        assert_eq!(
            (s.control_cpu, s.control_cpu_ms),
            (None, None),
            "not pinned"
        );
        w.pinned(1);
        let s = w.between_start_and(&now).unwrap();
        assert_eq!(
            (s.control_cpu, s.control_cpu_ms),
            (Some(1), Some(25 * 1000 / hz))
        );
        // Without /proc/stat at the start: nothing to tell.
        assert_eq!(StealWatch::new(None).between_start_and(&now), None);
    }

    #[test]
    fn this_machine_s_proc_stat_parses_where_there_is_one() {
        if std::path::Path::new("/proc/stat").exists() {
            let t = read().expect("Linux's /proc/stat has a steal column");
            assert!(!t.per_cpu.is_empty(), "{t:?}");
        }
    }
}
