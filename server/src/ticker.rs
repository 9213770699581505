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
        self.woke(Instant::now())
    }

    /// The bookkeeping of a wake-up at `woke` for the deadline `self.next`:
    /// its lateness recorded and returned, the next deadline set, and the
    /// periods `woke` skipped whole counted as misses. No clock is read here,
    /// so the tests give the instants.
    fn woke(&mut self, woke: Instant) -> Duration {
        let deadline = self.next;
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
        self.finished(Instant::now());
    }

    /// [`Ticker::finish`] with the work done at `now`.
    fn finished(&mut self, now: Instant) {
        if now > self.next {
            self.misses += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(2);
    const US: Duration = Duration::from_micros(1);

    /// A ticker whose first deadline is `P` after the instant it returns.
    /// The tests below give every wake-up's instant, so a busy machine that
    /// wakes them late changes nothing.
    fn ticker() -> (Ticker, Instant) {
        let t = Ticker::new(P, false);
        let start = t.next - P;
        (t, start)
    }

    #[test]
    fn a_wake_on_time_records_its_lateness_and_moves_one_period() {
        let (mut t, start) = ticker();
        assert_eq!(t.woke(start + P + 30 * US), 30 * US);
        assert_eq!(t.next, start + 2 * P);
        assert_eq!(t.misses, 0);
        assert_eq!(t.jitter.len(), 1);
        // Early (the deadline is still ahead): lateness 0, no drift.
        assert_eq!(t.woke(start + 2 * P - 5 * US), Duration::ZERO);
        assert_eq!(t.next, start + 3 * P);
    }

    #[test]
    fn overrun_counts_a_miss_and_skips_whole_periods() {
        let (mut t, start) = ticker();
        t.woke(start + P);
        t.finished(start + P + 1500 * US);
        assert_eq!(t.misses, 0, "work within its period");
        // Work that takes 2.5 periods: the next deadline passed.
        t.finished(start + P + 5 * P / 2);
        assert_eq!(t.misses, 1);
        // The next wake-up is 1.5 periods past its deadline (start + 2P):
        // the deadline at 3P is lost whole, and the ticker re-anchors on 4P,
        // the first one still ahead, instead of a burst of late ticks.
        t.woke(start + 2 * P + 3 * P / 2);
        assert_eq!(t.misses, 2);
        assert_eq!(t.next, start + 4 * P);
        // Exactly on a later deadline: that one is lost too.
        t.woke(start + 5 * P);
        assert_eq!(t.misses, 3);
        assert_eq!(t.next, start + 6 * P);
    }

    #[test]
    fn a_shift_moves_every_deadline_after_it() {
        let (mut t, start) = ticker();
        t.woke(start + P);
        assert_eq!(t.next, start + 2 * P);
        t.shift(700 * US);
        assert_eq!(t.next, start + 2 * P + 700 * US);
        // Woken at the shifted deadline: on time, one longer period, no miss.
        assert_eq!(t.woke(start + 2 * P + 700 * US), Duration::ZERO);
        assert_eq!(t.next, start + 3 * P + 700 * US);
        assert_eq!(t.misses, 0);
    }

    #[test]
    fn wait_sleeps_to_the_deadline() {
        // The one test on the real clock: asserts only what lateness cannot
        // break (the wait never returns before its deadline).
        let mut t = Ticker::new(P, false);
        let deadline = t.next;
        t.wait();
        assert!(Instant::now() >= deadline);
        assert!(t.next > deadline);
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
