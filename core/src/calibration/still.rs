//! One pose's raw readings: when are they still, and what do they average
//! to.
//!
//! A model that may be wrong cannot say when the pendulum is at rest (its
//! estimate shows a tilt that is not there), so stillness is judged on the
//! raw readings: the three encoders and the four trackers. The readings are
//! gathered in two halves of half a pendulum period each; the robot is
//! still when, on every sensor, the halves' means agree within what the
//! noise explains (no creep of the connection point, the drives' stick-slip
//! having settled) and neither half spreads beyond it (no swing left: a
//! swing of amplitude `A` spreads a tracker's reading by about `A/√2`).
//! Averaged over a whole period, what swing is left cancels. The halves
//! are gathered in [`STEPS_PER_HALF`] steps each and the test is made at
//! every step's end on the last two halves, so a pose that comes to rest
//! is seen within a step of it, not a half.
//!
//! The first pair of halves that passes is not the reading: it still holds
//! the tail of the settle transient (the pendulum and the drives coming to
//! rest within the test's floors), which the statics take for geometry.
//! The test starts again and the next pair that passes is averaged
//! ([`SETTLE_WINDOWS`]). Measured on the built-in robot with no noise at all
//! (`ideal`): the cables' residual against the true parameters was 1.27 µm
//! on the first passing window and 0.03 µm on the next, the pulleys and
//! zeros 6-7 µm off and 0.3 µm (docs/calibration.md).
//!
//! Input per control period: a [`RawSample`]. State: the two halves' sums.
//! Output, once still: the [`PoseReading`].

use serde::{Deserialize, Serialize};

use crate::sensors::Measurement;

/// What the driver hands the calibration each control period: the raw
/// readings (the encoders' counts as they come, with their zeros) and the
/// cable forces commanded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RawSample {
    /// Time, s (the driver's clock: one control period a sample).
    pub time: f64,
    /// When the readings were taken by the plant's own clock, s, where it
    /// keeps one apart from the driver's (a cell behind a link, which may
    /// run a period more or less than the loop now and then); `time`
    /// otherwise. What is fitted to the plant's physics alone (a free
    /// swing's period, which gives the rod: [`super::pivot`]) is timed by
    /// it; what replays the loop period by period, by `time`.
    pub readings_time: f64,
    /// The readings.
    pub m: Measurement,
    /// The commanded cable forces, N.
    pub forces: [f64; 3],
}

/// One pose's readings, averaged while still.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseReading {
    /// The encoders' mean readings, m.
    pub cable_lengths: [f64; 3],
    /// The trackers' mean readings, m.
    pub tracker_paths: [f64; 4],
    /// The mean commanded forces, N.
    pub forces: [f64; 3],
    /// Samples averaged.
    pub samples: u32,
    /// When the window ended, s.
    pub time: f64,
}

/// Sums of one half.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Half {
    /// Per sensor (3 encoders, 4 trackers): count, sum, sum of squares
    /// about the first value seen (numerically safe).
    n: [u32; 7],
    sum: [f64; 7],
    sq: [f64; 7],
    forces: [f64; 3],
    samples: u32,
    start: Option<f64>,
}

/// The stillness test of one pose (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Stillness {
    half_s: f64,
    sigma: [f64; 7],
    /// Each sensor's reading when the pose began (sums are about it).
    origin: Option<[f64; 7]>,
    /// The last steps' sums, oldest first (at most two halves' worth).
    steps: [Half; 2 * STEPS_PER_HALF],
    /// How many of `steps` are filled.
    filled: usize,
    /// The step being gathered.
    b: Half,
    /// Passing windows still to be let go ([`SETTLE_WINDOWS`]).
    settling: u32,
}

/// Steps a half is gathered in: the test is made on the last two halves
/// at the end of each step, so it slides by a quarter of a half instead of
/// a whole one. Over the experiment's robots (the `all` case, five seeds)
/// that saved 3-11 s of 130-225 s with the pulleys and zeros no worse
/// (docs/calibration.md).
pub const STEPS_PER_HALF: usize = 4;

impl Half {
    fn add(&mut self, o: &Half) {
        for i in 0..7 {
            self.n[i] += o.n[i];
            self.sum[i] += o.sum[i];
            self.sq[i] += o.sq[i];
        }
        for k in 0..3 {
            self.forces[k] += o.forces[k];
        }
        self.samples += o.samples;
        self.start = match (self.start, o.start) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
    }
}

/// The least spread a sensor is allowed, m (above its noise: what swing
/// may be left, averaged out over the window).
pub const SPREAD_FLOOR_M: f64 = 60e-6;

/// The least drift between the halves counted as motion, m.
pub const DRIFT_FLOOR_M: f64 = 20e-6;

/// Windows that pass the test before the one that is averaged: the settle
/// transient's tail (module doc).
pub const SETTLE_WINDOWS: u32 = 1;

impl Stillness {
    /// A test over halves of `half_s` (half a pendulum period) for sensors
    /// of noise `sigma_cable`, `sigma_tracker` (m).
    pub fn new(half_s: f64, sigma_cable: f64, sigma_tracker: f64) -> Self {
        let (c, t) = (sigma_cable.max(1e-7), sigma_tracker.max(1e-7));
        Self {
            half_s,
            sigma: [c, c, c, t, t, t, t],
            origin: None,
            steps: [Half::default(); 2 * STEPS_PER_HALF],
            filled: 0,
            b: Half::default(),
            settling: SETTLE_WINDOWS,
        }
    }

    fn values(m: &Measurement) -> ([f64; 7], [bool; 7]) {
        let l = m.cable_lengths;
        let t = m.tracker_paths;
        let v = m.valid;
        (
            [l[0], l[1], l[2], t[0], t[1], t[2], t[3]],
            [
                v.cables[0],
                v.cables[1],
                v.cables[2],
                v.trackers[0],
                v.trackers[1],
                v.trackers[2],
                v.trackers[3],
            ],
        )
    }

    /// One sample; the averaged reading once the robot is still.
    pub fn push(&mut self, s: &RawSample) -> Option<PoseReading> {
        let (vals, ok) = Self::values(&s.m);
        let origin = *self.origin.get_or_insert(vals);
        let h = &mut self.b;
        h.start.get_or_insert(s.time);
        for i in 0..7 {
            if ok[i] && vals[i].is_finite() {
                let d = vals[i] - origin[i];
                h.n[i] += 1;
                h.sum[i] += d;
                h.sq[i] += d * d;
            }
        }
        for k in 0..3 {
            h.forces[k] += s.forces[k];
        }
        h.samples += 1;
        if s.time - h.start.unwrap_or(s.time) < self.half_s / STEPS_PER_HALF as f64 {
            return None;
        }
        let step = std::mem::take(&mut self.b);
        let n = 2 * STEPS_PER_HALF;
        if self.filled == n {
            self.steps.copy_within(1..n, 0);
            self.filled -= 1;
        }
        self.steps[self.filled] = step;
        self.filled += 1;
        if self.filled < n {
            return None;
        }
        let (mut a, mut b) = (Half::default(), Half::default());
        for (k, h) in self.steps[..n].iter().enumerate() {
            if k < STEPS_PER_HALF {
                a.add(h);
            } else {
                b.add(h);
            }
        }
        let r = self.still(&a, &b, &origin)?;
        if self.settling > 0 {
            // The transient's tail: both halves let go, the test again.
            self.settling -= 1;
            self.filled = 0;
            return None;
        }
        Some(PoseReading { time: s.time, ..r })
    }

    /// The reading of halves `a`, `b`, if still over both.
    fn still(&self, a: &Half, b: &Half, origin: &[f64; 7]) -> Option<PoseReading> {
        let mut mean = [0.0; 7];
        for i in 0..7 {
            let (na, nb) = (f64::from(a.n[i]), f64::from(b.n[i]));
            if na < 10.0 || nb < 10.0 {
                return None;
            }
            let (ma, mb) = (a.sum[i] / na, b.sum[i] / nb);
            let spread = |h: &Half, m: f64, n: f64| (h.sq[i] / n - m * m).max(0.0).sqrt();
            let s = self.sigma[i];
            let drift_tol = 4.0 * s * (1.0 / na + 1.0 / nb).sqrt() + DRIFT_FLOOR_M;
            let spread_tol = 3.0 * s + SPREAD_FLOOR_M;
            if (ma - mb).abs() > drift_tol
                || spread(a, ma, na) > spread_tol
                || spread(b, mb, nb) > spread_tol
            {
                return None;
            }
            mean[i] = origin[i] + (a.sum[i] + b.sum[i]) / (na + nb);
        }
        let n = f64::from(a.samples + b.samples);
        let f = |k: usize| (a.forces[k] + b.forces[k]) / n;
        Some(PoseReading {
            cable_lengths: [mean[0], mean[1], mean[2]],
            tracker_paths: [mean[3], mean[4], mean[5], mean[6]],
            forces: [f(0), f(1), f(2)],
            samples: a.samples + b.samples,
            time: 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Validity;
    use nalgebra::Vector3;

    fn at(time: f64, x: f64) -> RawSample {
        RawSample {
            time,
            readings_time: time,
            m: Measurement {
                cable_lengths: Vector3::new(1.0 + x, 1.2 - x, 1.4 + 2.0 * x),
                tracker_paths: [2.0 + x, 2.1, 2.2 - x, 2.3],
                valid: Validity::ALL,
            },
            forces: [1.0, 2.0, 3.0],
        }
    }

    /// Readings that move (0.1 m/s) until 0.93 s, then stand still: the first pair
    /// of halves after the motion passes and is let go, the next pair is
    /// the reading, its mean the still value; the test slides by a step,
    /// so the reading ends within a step of four halves after the motion.
    #[test]
    fn a_pose_is_read_four_halves_after_it_stands_still() {
        let (half, dt, still_at) = (0.2, 1e-3, 0.93);
        let mut s = Stillness::new(half, 1e-6, 1e-6);
        let mut t = 0.0;
        let r = loop {
            t += dt;
            let x = if t < still_at {
                0.1 * (still_at - t)
            } else {
                0.0
            };
            if let Some(r) = s.push(&at(t, x)) {
                break r;
            }
            assert!(t < 5.0, "never still");
        };
        // A step closes on the sample that reaches its length (a sample
        // or two past it), and the first passing pair begins within a
        // step of the motion's end.
        let step = half / STEPS_PER_HALF as f64;
        assert!(
            r.time > still_at + 4.0 * half - 2.0 * dt
                && r.time < still_at + 4.0 * half + 2.0 * step,
            "read at {} s",
            r.time
        );
        assert!(
            (r.cable_lengths[0] - 1.0).abs() < 1e-12,
            "{:?}",
            r.cable_lengths
        );
        assert!((r.tracker_paths[2] - 2.2).abs() < 1e-12);
        assert_eq!(r.forces, [1.0, 2.0, 3.0]);
        assert!(f64::from(r.samples) * dt > 2.0 * half - 2.0 * dt);
    }
}
