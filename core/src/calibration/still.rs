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
//! Averaged over a whole period, what swing is left cancels. Otherwise the
//! second half becomes the first and the next half is gathered.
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
    a: Option<Half>,
    b: Half,
    /// Passing windows still to be let go ([`SETTLE_WINDOWS`]).
    settling: u32,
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
            a: None,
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
        if s.time - h.start.unwrap_or(s.time) < self.half_s {
            return None;
        }
        let b = std::mem::take(&mut self.b);
        let a = self.a.replace(b)?;
        let r = self.still(&a, &b, &origin)?;
        if self.settling > 0 {
            // The transient's tail: both halves let go, the test again.
            self.settling -= 1;
            self.a = None;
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
