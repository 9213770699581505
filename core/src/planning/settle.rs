//! When a goal (or one stage of it, before a grip or a release) counts as
//! reached: the reflector settled on its target and the pendulum at rest.
//!
//! Beyond the paper, which ends a move with its reference. Used by the
//! server's control loop, the experiments and the preview alike.

/// When a goal counts as reached, after its path has ended: at every tick
/// of a dwell of half a pendulum period ([`dwell_s`]) without a break, the
/// estimated reflector within `position_m` of the target and the pendulum's
/// angle `√(θ² + φ²)` below `swing_rad`. A swing reaches its amplitude
/// within any half period, so this bounds the swing, not only the angle of
/// the moment, and a reflector that stays within the tolerance that long
/// is at rest; no noisy rate estimate is needed. A goal that has not
/// settled `timeout_s` after its path ended is aborted with the reason. The
/// defaults suit pick-and-place: a gripper that closes or opens once
/// settled finds the payload at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settle {
    /// Reflector to target, m (the goal's `tolerance`).
    pub position_m: f64,
    /// Pendulum angle, rad (the goal's `swing_tolerance`).
    pub swing_rad: f64,
    /// Time allowed after the path ends, s.
    pub timeout_s: f64,
}

/// The shortest settle dwell, s (robots with a very short rod).
pub const MIN_DWELL_S: f64 = 0.1;

impl Default for Settle {
    fn default() -> Self {
        Self {
            position_m: 1e-4,
            swing_rad: 2e-4,
            timeout_s: 5.0,
        }
    }
}

/// How long the settle conditions must hold: half a pendulum period
/// `π √(l/g)` of rod `l` under gravity `g`, at least [`MIN_DWELL_S`].
pub fn dwell_s(l: f64, g: f64) -> f64 {
    (std::f64::consts::PI * (l / g).sqrt()).max(MIN_DWELL_S)
}

/// What [`SettleWatch::update`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Not yet.
    Waiting,
    /// Settled: the conditions held for the whole dwell.
    Settled,
    /// Not settled `timeout_s` after the path ended; why.
    TimedOut(SettleMiss),
}

/// Which settle condition a goal that timed out was missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettleMiss {
    /// The pendulum kept swinging above the swing tolerance.
    Swinging,
    /// The reflector stayed outside the position tolerance.
    Outside,
    /// Both.
    SwingingOutside,
}

impl std::fmt::Display for SettleMiss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::SwingingOutside => {
                "did not settle in time: the pendulum kept swinging above the goal's \
                 swing_tolerance, and the reflector outside its tolerance"
            }
            Self::Outside => {
                "did not settle in time: the reflector stayed outside the goal's tolerance"
            }
            Self::Swinging => {
                "did not settle in time: the pendulum kept swinging above the goal's \
                 swing_tolerance"
            }
        })
    }
}

/// The settle test of one target. Input per tick: the time, the reflector's
/// distance from the target and the pendulum angle, after the path has
/// ended. State: when the path ended, since when the conditions hold.
/// Output: a [`Verdict`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleWatch {
    settle: Settle,
    dwell_s: f64,
    path_done_at: Option<f64>,
    settled_since: Option<f64>,
}

impl SettleWatch {
    /// A watch for `settle` with a dwell of `dwell_s`.
    pub fn new(settle: Settle, dwell_s: f64) -> Self {
        Self {
            settle,
            dwell_s,
            path_done_at: None,
            settled_since: None,
        }
    }

    /// The conditions.
    pub fn settle(&self) -> Settle {
        self.settle
    }

    /// One tick after the path ended, at time `now`, with the reflector
    /// `error` (m) from its target and the pendulum at `swing` (rad).
    pub fn update(&mut self, now: f64, error: f64, swing: f64) -> Verdict {
        let done_at = *self.path_done_at.get_or_insert(now);
        let s = self.settle;
        let (near, calm) = (error < s.position_m, swing < s.swing_rad);
        if near && calm {
            let since = *self.settled_since.get_or_insert(now);
            if now - since >= self.dwell_s - 1e-9 {
                return Verdict::Settled;
            }
            return Verdict::Waiting;
        }
        self.settled_since = None;
        if now - done_at > s.timeout_s {
            return Verdict::TimedOut(match (near, calm) {
                (false, false) => SettleMiss::SwingingOutside,
                (false, true) => SettleMiss::Outside,
                _ => SettleMiss::Swinging,
            });
        }
        Verdict::Waiting
    }

    /// Starts over for the next stage's target.
    pub fn restart(&mut self) {
        self.path_done_at = None;
        self.settled_since = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settles_after_an_unbroken_dwell_and_times_out_with_the_reason() {
        let s = Settle::default();
        let mut w = SettleWatch::new(s, 0.2);
        assert_eq!(w.update(0.0, 1e-3, 0.0), Verdict::Waiting);
        assert_eq!(w.update(0.1, 5e-5, 1e-4), Verdict::Waiting);
        // A break in the dwell starts it again.
        assert_eq!(w.update(0.2, 5e-5, 3e-4), Verdict::Waiting);
        assert_eq!(w.update(0.3, 5e-5, 1e-4), Verdict::Waiting);
        assert_eq!(w.update(0.45, 5e-5, 1e-4), Verdict::Waiting);
        assert_eq!(w.update(0.5, 5e-5, 1e-4), Verdict::Settled);
        w.restart();
        assert_eq!(w.update(1.0, 1e-3, 0.0), Verdict::Waiting);
        assert_eq!(
            w.update(6.01, 1e-3, 0.0),
            Verdict::TimedOut(SettleMiss::Outside)
        );
        assert_eq!(
            w.update(6.02, 1e-5, 1.0),
            Verdict::TimedOut(SettleMiss::Swinging)
        );
        assert_eq!(
            w.update(6.03, 1e-3, 1.0),
            Verdict::TimedOut(SettleMiss::SwingingOutside)
        );
        assert!(SettleMiss::Outside
            .to_string()
            .contains("reflector stayed outside"));
        assert!(SettleMiss::Swinging
            .to_string()
            .ends_with("swing_tolerance"));
        assert!((dwell_s(0.3, 9.81) - 0.549_3).abs() < 1e-3);
        assert_eq!(dwell_s(1e-4, 9.81), MIN_DWELL_S);
    }
}
