//! The plant's safe reaction to a silent server (protocol rule, version 5):
//! a quick stop, then the brakes, as CiA 402 drives do.
//!
//! When no valid command frame has come for the command timeout the last
//! one asked for ([`crate::plant::protocol::CommandFrame::timeout_s`], 50 ms
//! by default), the drives stop following the server's forces. Each
//! winch's cable speed then ramps down linearly to rest (quick stop), the
//! three together, at [`QUICK_STOP_DECEL`] for the fastest and
//! proportionally less for the others, so the connection point stops along
//! the line it was moving on; then the drives hold the cable lengths where
//! the ramp ended (the brakes). A new valid command frame ends the reaction
//! at once: the server takes over from where the cell is.
//!
//! [`Brakes`] is that reaction as the emulator carries it out: a drive-side
//! servo on each cable's length (its encoder) along the ramp, on top of the
//! forces that hold the cell's weight where it is. Inputs: the true cable
//! lengths and speeds, the forces that hold the weight. State: the phase.
//! Output: the three cable forces (the simulated drives clamp them to
//! `force_min`/`force_max`).

use crate::plant::protocol::QUICK_STOP_DECEL;

/// Stiffness of the drives' length servo, N/m per cable: with the cell's
/// 0.7 kg about 12 Hz, below what the drives' 5 ms lag allows; the
/// pendulum's swing then moves the braked connection point by a tenth of
/// a millimetre.
pub const HOLD_STIFFNESS: f64 = 4000.0;
/// Damping of the drives' length servo, N·s/m per cable (about critical).
pub const HOLD_DAMPING: f64 = 110.0;

/// Where the drives are in their safe reaction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Following the server's commands.
    Commanded,
    /// Ramping the cable speeds from `speeds` at `lengths` to rest over
    /// `duration` seconds; `elapsed` so far.
    QuickStop {
        /// Cable lengths when the ramp began, m.
        lengths: [f64; 3],
        /// Cable speeds when the ramp began, m/s.
        speeds: [f64; 3],
        /// The ramp's length, s.
        duration: f64,
        /// Time on the ramp, s.
        elapsed: f64,
    },
    /// Holding these cable lengths, m (the brakes).
    Holding([f64; 3]),
}

/// The drives' safe reaction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Brakes {
    phase: Phase,
}

impl Brakes {
    /// Drives holding `lengths` (a plant at start, before any command).
    pub fn holding(lengths: [f64; 3]) -> Self {
        Self {
            phase: Phase::Holding(lengths),
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Whether the server's commands drive the winches.
    pub fn commanded(&self) -> bool {
        self.phase == Phase::Commanded
    }

    /// A valid command arrived: follow the server from here.
    pub fn command(&mut self) {
        self.phase = Phase::Commanded;
    }

    /// The command timeout ran out with the cables at `lengths` moving at
    /// `speeds`: start the quick stop (a plant already stopping or holding
    /// goes on).
    pub fn timeout(&mut self, lengths: [f64; 3], speeds: [f64; 3]) {
        if self.phase != Phase::Commanded {
            return;
        }
        let fastest = speeds.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.phase = Phase::QuickStop {
            lengths,
            speeds,
            duration: fastest / QUICK_STOP_DECEL,
            elapsed: 0.0,
        };
    }

    /// The reference (length, speed) of each cable now.
    fn reference(&self) -> Option<([f64; 3], [f64; 3])> {
        match self.phase {
            Phase::Commanded => None,
            Phase::Holding(l) => Some((l, [0.0; 3])),
            Phase::QuickStop {
                lengths,
                speeds,
                duration,
                elapsed,
            } => {
                let t = elapsed.min(duration);
                let slow = if duration > 0.0 {
                    1.0 - t / duration
                } else {
                    0.0
                };
                let along = if duration > 0.0 {
                    t - 0.5 * t * t / duration
                } else {
                    0.0
                };
                Some((
                    [0, 1, 2].map(|i| lengths[i] + speeds[i] * along),
                    [0, 1, 2].map(|i| speeds[i] * slow),
                ))
            }
        }
    }

    /// The drives' forces for the next period of `dt` seconds with the
    /// cables at `lengths` moving at `speeds`, `weight` the forces that
    /// hold the cell where it is; `None` while commanded (the server's
    /// forces apply).
    pub fn forces(
        &mut self,
        lengths: [f64; 3],
        speeds: [f64; 3],
        weight: [f64; 3],
        dt: f64,
    ) -> Option<[f64; 3]> {
        let (l_ref, v_ref) = self.reference()?;
        if let Phase::QuickStop {
            lengths,
            speeds,
            duration,
            elapsed,
        } = &mut self.phase
        {
            *elapsed += dt;
            if *elapsed >= *duration {
                // Where the ramp ends.
                let end = [0, 1, 2].map(|i| lengths[i] + 0.5 * speeds[i] * *duration);
                self.phase = Phase::Holding(end);
            }
        }
        // A cable longer than its reference is pulled in, one paying out
        // faster than its reference is slowed.
        Some([0, 1, 2].map(|i| {
            weight[i]
                + HOLD_STIFFNESS * (lengths[i] - l_ref[i])
                + HOLD_DAMPING * (speeds[i] - v_ref[i])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ramp brings every cable to rest together, in the time the
    /// fastest needs at the stated deceleration, at the distance a linear
    /// ramp covers, and holds there.
    #[test]
    fn the_quick_stop_ramps_each_cable_to_rest_and_holds() {
        let mut b = Brakes::holding([1.0; 3]);
        b.command();
        assert_eq!(b.forces([1.0; 3], [0.0; 3], [2.0; 3], 1e-3), None);
        let (l0, v0) = ([1.0, 1.1, 1.2], [0.3, -0.15, 0.0]);
        b.timeout(l0, v0);
        let Phase::QuickStop { duration, .. } = b.phase() else {
            panic!("{:?}", b.phase())
        };
        assert!((duration - 0.3 / QUICK_STOP_DECEL).abs() < 1e-12);
        // On the reference the forces are the weight's.
        let f = b.forces(l0, v0, [2.0; 3], 1e-3).unwrap();
        assert!(f.iter().all(|f| (f - 2.0).abs() < 1e-9), "{f:?}");
        for _ in 0..100 {
            b.forces(l0, v0, [2.0; 3], 1e-3);
        }
        let Phase::Holding(l) = b.phase() else {
            panic!("{:?}", b.phase())
        };
        for i in 0..3 {
            let travel = 0.5 * v0[i] * duration;
            assert!((l[i] - l0[i] - travel).abs() < 1e-9, "{l:?}");
        }
        // Held: a cable paid out beyond the hold is pulled in.
        let f = b.forces([l[0] + 0.01, l[1], l[2]], [0.0; 3], [2.0; 3], 1e-3);
        assert!((f.unwrap()[0] - (2.0 + HOLD_STIFFNESS * 0.01)).abs() < 1e-9);
        // A timeout while holding changes nothing; a command ends the hold.
        b.timeout([0.0; 3], [1.0; 3]);
        assert_eq!(b.phase(), Phase::Holding(l));
        b.command();
        assert!(b.commanded());
    }
}
