//! The plant's clock as the estimator has followed it: which plant periods
//! the readings of a tick come after, beyond the one the estimator predicts
//! over each tick ([`crate::plant::Plant::readings_time`]). A loop held up
//! while the plant ran on (a late wake-up, a host that took its CPU) reads
//! a frame several periods on: those periods are told to the estimator
//! ([`crate::pilot::Pilot::periods_lost`]). Periods the loop ran without a
//! frame (the link or the plant held them back) it has predicted over
//! already, one a tick: the frames that then come in a burst are not on
//! from them, even where the burst is read over two ticks.

/// The plant time the estimator's state is at, by the readings' clock.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ReadingsClock {
    at: Option<f64>,
}

impl ReadingsClock {
    /// The readings of this tick carry plant time `t` (a period is `dt`):
    /// the periods beyond one since the last tick's that the estimator has
    /// not predicted over, at most `cap` (the misses in a row allowed,
    /// beyond which the loop is in fault). The estimator's clock then
    /// stands one period on and `lost` more: never back at an older
    /// frame's time (the first frames of a burst read over two ticks), but
    /// at `t` where the plant's clock went back further than `cap` periods
    /// (a plant that started again) or jumped on by more.
    pub(super) fn lost(&mut self, t: f64, dt: f64, cap: u32) -> u32 {
        let Some(was) = self.at else {
            self.at = Some(t);
            return 0;
        };
        let periods = ((t - was) / dt).round();
        let lost = if periods >= 2.0 {
            (periods - 1.0).min(f64::from(cap)) as u32
        } else {
            0
        };
        let next = was + dt * f64::from(lost + 1);
        let behind = next - t;
        self.at = Some(if behind > 0.5 * dt && behind <= f64::from(cap) * dt {
            next
        } else {
            t
        });
        lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;
    const CAP: u32 = 50;

    /// Plant time `k` periods in.
    fn at(k: u32) -> f64 {
        f64::from(k) * DT
    }

    #[test]
    fn a_frame_each_period_loses_nothing_and_a_jump_is_told() {
        let mut c = ReadingsClock::default();
        for k in 0..10 {
            assert_eq!(c.lost(at(k), DT, CAP), 0);
        }
        // The loop held up 5 periods: the frame read is 6 on.
        assert_eq!(c.lost(at(15), DT, CAP), 5);
        assert_eq!(c.lost(at(16), DT, CAP), 0);
        // More than the cap: the cap, and the clock at the frame's time.
        assert_eq!(c.lost(at(116), DT, CAP), CAP);
        assert_eq!(c.lost(at(117), DT, CAP), 0);
    }

    /// Forty periods without a frame (the loop predicted over each, the
    /// plant's readings' time one period on each, as the UDP plant gives
    /// it), then their frames in a burst read over two ticks: nothing is
    /// lost, where the clock put back at the burst's first part told 20
    /// periods more (predicted twice: the estimate ran tens of millimetres
    /// ahead of the cell).
    #[test]
    fn a_burst_after_a_silence_read_over_two_ticks_loses_nothing() {
        let mut c = ReadingsClock::default();
        for k in 0..=100 {
            assert_eq!(c.lost(at(k), DT, CAP), 0);
        }
        for k in 101..=140 {
            assert_eq!(c.lost(at(k), DT, CAP), 0, "silent period {k}");
        }
        // Tick 141 reads the burst up to the frame of period 120, tick 142
        // the rest, up to 142.
        assert_eq!(c.lost(at(120), DT, CAP), 0);
        assert_eq!(c.lost(at(142), DT, CAP), 0);
        assert_eq!(c.lost(at(143), DT, CAP), 0);
        assert_eq!(c.lost(at(146), DT, CAP), 2);
    }

    /// A plant that started again (its clock back at zero) is followed
    /// from there.
    #[test]
    fn a_plant_clock_that_starts_again_is_followed() {
        let mut c = ReadingsClock::default();
        for k in 1000..1010 {
            assert_eq!(c.lost(at(k), DT, CAP), 0);
        }
        assert_eq!(c.lost(at(0), DT, CAP), 0);
        assert_eq!(c.lost(at(1), DT, CAP), 0);
        assert_eq!(c.lost(at(4), DT, CAP), 2);
    }
}
