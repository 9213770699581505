//! The control thread's supervision: whether it is alive and on time,
//! from the outside, and the systemd watchdog kept on that.
//!
//! The loop stamps a heartbeat each period ([`Heartbeat::beat`]: one
//! atomic store, nothing to wait on). Anyone may ask [`Heartbeat::verdict`]:
//! the thread panicked (set by the thread's own catcher,
//! [`Heartbeat::panicked`]), or it has run no period for longer than the
//! stall limit (`deadline_misses_in_a_row` periods). `/api/health` answers
//! 503 with that reason; the loop, if it runs again, finds its own late
//! wake-up and enters `fault` itself (more misses in a row than allowed).
//!
//! Under systemd ([`spawn_watchdog`]): `READY=1` once the server serves
//! ([`notify_ready`]), then `WATCHDOG=1` every half `WatchdogSec` (read
//! from `WATCHDOG_USEC`) only while the verdict is clean and the loop is
//! not in fault for a reason of its own. A panicked or stalled loop stops
//! the pings, and systemd restarts the server. Without systemd (no
//! `NOTIFY_SOCKET`, no `WATCHDOG_USEC`) nothing is sent.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::runtime::snapshot::FaultReason;

/// The control thread's heartbeat, shared by the loop and its watchers.
#[derive(Debug)]
pub struct Heartbeat {
    epoch: Instant,
    /// When the last period began, ns after `epoch` (0: none yet).
    beat_ns: AtomicU64,
    /// A period-less stretch longer than this is a stall, ns.
    stall_ns: AtomicU64,
    panicked: AtomicBool,
}

impl Default for Heartbeat {
    fn default() -> Self {
        Self {
            epoch: Instant::now(),
            beat_ns: AtomicU64::new(0),
            stall_ns: AtomicU64::new(u64::MAX),
            panicked: AtomicBool::new(false),
        }
    }
}

impl Heartbeat {
    /// A period began (the loop, each period).
    pub fn beat(&self) {
        let ns = self.epoch.elapsed().as_nanos() as u64;
        self.beat_ns.store(ns.max(1), Ordering::Release);
    }

    /// Sets the stall limit (the loop at its start).
    pub fn stall_after(&self, limit: Duration) {
        self.stall_ns
            .store(limit.as_nanos() as u64, Ordering::Release);
    }

    /// The control thread panicked (its catcher).
    pub fn panicked(&self) {
        self.panicked.store(true, Ordering::Release);
    }

    /// Time since the last period began (none before the first).
    pub fn age(&self) -> Option<Duration> {
        let beat = self.beat_ns.load(Ordering::Acquire);
        (beat > 0).then(|| {
            let now = self.epoch.elapsed().as_nanos() as u64;
            Duration::from_nanos(now.saturating_sub(beat))
        })
    }

    /// What the supervision finds wrong with the control thread: panicked,
    /// or no period for longer than the stall limit.
    pub fn verdict(&self) -> Option<FaultReason> {
        if self.panicked.load(Ordering::Acquire) {
            return Some(FaultReason::Panicked);
        }
        let limit = self.stall_ns.load(Ordering::Acquire);
        let age = self.age()?;
        (age.as_nanos() as u64 > limit).then(|| FaultReason::Stalled {
            ms: age.as_millis().min(u32::MAX as u128) as u32,
        })
    }
}

/// Tells systemd the server is up (`READY=1`); nothing without systemd.
pub fn notify_ready() {
    if let Err(e) = sd_notify::notify(&[sd_notify::NotifyState::Ready]) {
        tracing::warn!("systemd: READY=1 not sent: {e}");
    }
}

/// Keeps the systemd watchdog while `healthy()` holds (the heartbeat's
/// verdict clean: the control thread alive and on time): a thread that
/// sends `WATCHDOG=1` every half `WatchdogSec`. None when the service has
/// no watchdog (no `WATCHDOG_USEC` for this process). Ends once
/// `running()` is false.
pub fn spawn_watchdog(
    healthy: impl Fn() -> bool + Send + 'static,
    running: impl Fn() -> bool + Send + 'static,
) -> Option<std::thread::JoinHandle<()>> {
    let every = sd_notify::watchdog_enabled()? / 2;
    tracing::info!(
        "systemd watchdog: WATCHDOG=1 every {:.0} ms while the control loop is alive and on time",
        every.as_secs_f64() * 1e3
    );
    std::thread::Builder::new()
        .name("watchdog".into())
        .spawn(move || {
            let mut withheld = false;
            while running() {
                if healthy() {
                    let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                    withheld = false;
                } else if !withheld {
                    tracing::error!(
                        "systemd watchdog: WATCHDOG=1 withheld (the control loop is not alive \
                         and on time); systemd restarts the server at WatchdogSec"
                    );
                    withheld = true;
                }
                std::thread::sleep(every);
            }
        })
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeat_goes_stale_after_its_limit_and_a_panic_is_for_good() {
        // The limits are far from the test's own pauses either way, so a
        // busy machine that stops it for a while changes nothing: a fresh
        // beat is judged against 10 s, a stale one against 1 ms after 5.
        let h = Heartbeat::default();
        assert_eq!(h.verdict(), None, "no period yet: nothing to judge");
        h.stall_after(Duration::from_secs(10));
        h.beat();
        assert_eq!(h.verdict(), None);
        std::thread::sleep(Duration::from_millis(5));
        h.stall_after(Duration::from_millis(1));
        match h.verdict() {
            Some(FaultReason::Stalled { ms }) => assert!(ms >= 5, "{ms}"),
            v => panic!("{v:?}"),
        }
        h.stall_after(Duration::from_secs(10));
        h.beat();
        assert_eq!(h.verdict(), None, "on time again");
        h.panicked();
        h.beat();
        assert_eq!(h.verdict(), Some(FaultReason::Panicked));
    }
}
