//! Absolute-deadline periodic waits for the control thread and the emulator.
//!
//! Deadline `k` is `start + k · period`: waits never accumulate drift. A wait
//! sleeps until [`SPIN`] before the deadline (the OS wakes a sleeping thread
//! late by tens of microseconds), then spins on the clock for the rest. The
//! lateness of each wake-up (the jitter) goes into an HDR histogram.
//!
//! A *deadline miss* is a tick whose work was not finished when the next
//! deadline came (the tick overran its period); every period skipped whole is
//! a miss too, and the ticker then re-anchors on the next future deadline
//! instead of running a burst of late ticks.

use std::time::{Duration, Instant};

use hdrhistogram::Histogram;

/// How long before a deadline the sleep ends and the spin begins.
pub const SPIN: Duration = Duration::from_micros(100);

/// Highest jitter value the histogram records exactly (larger ones saturate), µs.
pub const JITTER_MAX_US: u64 = 10_000_000;

/// A new jitter histogram in microseconds (1 µs .. 10 s, 3 significant digits).
/// Recording into it never allocates.
pub fn jitter_histogram() -> Histogram<u64> {
    // The bounds are constants that `new_with_bounds` accepts.
    Histogram::new_with_bounds(1, JITTER_MAX_US, 3).unwrap_or_else(|_| unreachable!())
}

/// Periodic absolute-deadline ticker.
pub struct Ticker {
    period: Duration,
    next: Instant,
    /// Spin before each deadline (false: sleep only, for tests and low-CPU use).
    spin: bool,
    /// Ticks that overran their period or periods skipped whole.
    pub misses: u64,
    /// Wake-up lateness, µs.
    pub jitter: Histogram<u64>,
}

impl Ticker {
    /// A ticker with the first deadline one period from now.
    pub fn new(period: Duration, spin: bool) -> Self {
        Self {
            period,
            next: Instant::now() + period,
            spin,
            misses: 0,
            jitter: jitter_histogram(),
        }
    }

    /// The control period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Waits for the next deadline; returns its lateness (jitter).
    pub fn wait(&mut self) -> Duration {
        let deadline = self.next;
        let now = Instant::now();
        if deadline > now {
            let left = deadline - now;
            if self.spin {
                if left > SPIN {
                    std::thread::sleep(left - SPIN);
                }
                while Instant::now() < deadline {
                    std::hint::spin_loop();
                }
            } else {
                std::thread::sleep(left);
            }
        }
        let woke = Instant::now();
        let late = woke.saturating_duration_since(deadline);
        self.jitter
            .saturating_record((late.as_micros() as u64).clamp(1, JITTER_MAX_US));
        self.next = deadline + self.period;
        // Woke a whole period or more late: those periods are lost.
        if woke >= self.next {
            let behind = woke - self.next;
            let skipped = behind.as_nanos() / self.period.as_nanos().max(1) + 1;
            self.misses += skipped as u64;
            self.next += self.period * skipped as u32;
        }
        late
    }

    /// Moves the phase: the next deadline, and every one after it, comes
    /// `by` later (one longer period, not a miss).
    pub fn shift(&mut self, by: Duration) {
        self.next += by;
    }

    /// Call when the tick's work is done: counts a miss when it ran past the
    /// next deadline.
    pub fn finish(&mut self) {
        if Instant::now() > self.next {
            self.misses += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrun_counts_a_miss_and_skips_whole_periods() {
        let mut t = Ticker::new(Duration::from_millis(2), false);
        t.wait();
        assert_eq!(t.misses, 0);
        // Work that takes 2.5 periods: finish() sees the next deadline passed.
        std::thread::sleep(Duration::from_millis(5));
        t.finish();
        assert_eq!(t.misses, 1);
        // The next wait wakes late by more than a period: skipped periods counted.
        t.wait();
        assert!(t.misses >= 2, "misses {}", t.misses);
        assert!(t.next > Instant::now(), "re-anchored on a future deadline");
    }

    #[test]
    fn a_shift_moves_every_deadline_after_it() {
        let mut t = Ticker::new(Duration::from_millis(2), false);
        t.wait();
        let before = t.next;
        t.shift(Duration::from_micros(700));
        assert_eq!(t.next, before + Duration::from_micros(700));
        t.wait();
        assert_eq!(t.next, before + Duration::from_micros(2700));
        assert_eq!(t.misses, 0);
    }

    #[test]
    fn histogram_records_without_resize() {
        let mut h = jitter_histogram();
        h.saturating_record(5);
        h.saturating_record(JITTER_MAX_US * 10);
        assert_eq!(h.len(), 2);
        assert!(h.max() >= JITTER_MAX_US - JITTER_MAX_US / 500);
    }
}
