//! One pose's raw readings: when are they still enough, and what do they
//! average to.
//!
//! A model that may be wrong cannot say when the pendulum is at rest (its
//! estimate shows a tilt that is not there), so stillness is judged on the
//! raw readings: the three encoders and the four trackers. The readings are
//! gathered in two halves; the robot is still enough when, on every
//! sensor, the halves' means agree within [`DRIFT_FLOOR_M`] and neither
//! half spreads beyond [`SPREAD_FLOOR_M`] (the robot has arrived, what swing
//! is left is small). The halves are gathered in [`STEPS_PER_HALF`] steps
//! each and the test is made at every step's end on the last two halves,
//! so a pose is seen within a step of it, not a half.
//!
//! **The reading is kinematic.** Encoders and trackers are read at the
//! same instant, and the only force on the reflector besides gravity is
//! the rod's pull, so wherever the robot is and however it still moves,
//! the connection point is `r1 = r2 + l ẑ + (l/g) r̈2` (sideways, to first
//! order in the rod's tilt). The window's samples are averaged with a
//! weight `w` that vanishes with its derivative at both ends
//! (`weighted`), and the reflector's mean acceleration comes with them
//! from the trackers' paths (`∫w ρ̈ = ∫ẅ ρ`: no derivative of the noisy
//! readings is taken). So a pose need not wait for the pendulum and the
//! drives to come to rest, nor for the integrators to pull the robot the
//! last few hundred micrometres to where the model puts the reference:
//! any still-enough window is a pose of the statics ([`super::fit`] takes
//! the tilt into account). Measured on the built-in robot and heavy with no
//! noise at all (`ideal`): the cables' residual against the true
//! parameters is 0.04-0.06 µm on the first window that passes, where a
//! plain mean with the robot taken for plumb was 1.27 µm on it and
//! 0.03 µm only on the next one, a second or more later
//! (docs/calibration.md). What is left is the sensors' noise, which the
//! reading's length sets ([`super::session::READING_S`]).
//!
//! Input per control period: a [`RawSample`]. State: the two halves' sums
//! and their samples. Output, once still enough: the [`PoseReading`].

use std::collections::VecDeque;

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
    /// The trackers' paths' mean second derivative over the window, m/s²
    /// (where the reflector's mean acceleration puts the pendulum off
    /// plumb: [`Stillness`]); zero for a reading at rest.
    #[serde(default)]
    pub tracker_accel: [f64; 4],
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
    /// The samples of the filled steps and the one being gathered, oldest
    /// first: the reading is weighted over them.
    window: VecDeque<RawSample>,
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

/// The least spread a sensor is allowed, m (above its noise): what swing
/// may be left, whose tilt the reading takes out; its second order (the
/// rod's height, `l θ² / 2`, and the cables' curvature) stays below
/// 0.1 µm.
pub const SPREAD_FLOOR_M: f64 = 300e-6;

/// The least drift between the halves counted as motion, m: the robot
/// still coming to its rest (the integrators pulling it the last few
/// hundred micrometres, a drum creeping) is a pose like any other, the
/// reading being kinematic (module doc); a robot that has not arrived yet
/// is not.
pub const DRIFT_FLOOR_M: f64 = 1e-3;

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
            window: VecDeque::new(),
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
        self.window.push_back(*s);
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
            let gone = self.steps[0].samples as usize;
            self.window.drain(..gone.min(self.window.len()));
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
        self.still(&a, &b)?;
        Some(PoseReading {
            time: s.time,
            ..weighted(&self.window, &origin)
        })
    }

    /// Whether halves `a`, `b` are still over both.
    fn still(&self, a: &Half, b: &Half) -> Option<()> {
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
        }
        Some(())
    }
}

/// The reading of `window` (one sample a control period): each sensor's
/// mean weighted by `w(t) = sin²(π t / T)` over the window's length `T`,
/// and the trackers' paths' weighted mean second derivative, `∫ẅ ρ / ∫w`
/// (`w` and `ẇ` vanish at both ends, so `∫w ρ̈ = ∫ẅ ρ`: no derivative of
/// the noisy readings is taken). The pendulum hangs off plumb by the
/// reflector's acceleration, `r1 − r2 = l ẑ + (l/g) r̈2` sideways, so the
/// same weighted means of the cables and the trackers are one pose of the
/// statics once that tilt is taken into account ([`super::fit`]), whatever
/// swing or creep is left in the window.
fn weighted(window: &VecDeque<RawSample>, origin: &[f64; 7]) -> PoseReading {
    let n = window.len().max(1);
    let span = match (window.front(), window.back()) {
        (Some(a), Some(b)) if n > 1 => (b.time - a.time) * n as f64 / (n - 1) as f64,
        _ => 1.0,
    };
    let k2 = (std::f64::consts::PI / span).powi(2) * 2.0;
    let (mut sw, mut sum, mut acc) = ([0.0; 7], [0.0; 7], [0.0; 4]);
    let (mut fw, mut forces) = (0.0, [0.0; 3]);
    for (k, s) in window.iter().enumerate() {
        let phase = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / n as f64;
        let (w, wdd) = (0.5 * (1.0 - phase.cos()), k2 * phase.cos());
        let (vals, ok) = Stillness::values(&s.m);
        for i in 0..7 {
            if ok[i] && vals[i].is_finite() {
                let d = vals[i] - origin[i];
                sw[i] += w;
                sum[i] += w * d;
                if i >= 3 {
                    acc[i - 3] += wdd * d;
                }
            }
        }
        fw += w;
        for (f, sf) in forces.iter_mut().zip(s.forces) {
            *f += w * sf;
        }
    }
    let mean = |i: usize| origin[i] + sum[i] / sw[i].max(1e-300);
    let accel = |j: usize| acc[j] / sw[j + 3].max(1e-300);
    PoseReading {
        cable_lengths: [mean(0), mean(1), mean(2)],
        tracker_paths: [mean(3), mean(4), mean(5), mean(6)],
        forces: forces.map(|f| f / fw.max(1e-300)),
        tracker_accel: [accel(0), accel(1), accel(2), accel(3)],
        samples: n as u32,
        time: 0.0,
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

    /// Readings that move (0.1 m/s) until 0.93 s, then stand still: the
    /// first pair of halves after the motion is the reading (the test
    /// slides by a step, so it ends within a step of two halves after the
    /// motion), its mean the still value.
    #[test]
    fn a_pose_is_read_two_halves_after_it_stands_still() {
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
        // step of the motion's end (the last step that moved by less than
        // the drift floor may be in it).
        let step = half / STEPS_PER_HALF as f64;
        assert!(
            r.time > still_at + 2.0 * half - step - 2.0 * dt
                && r.time < still_at + 2.0 * half + 2.0 * step,
            "read at {} s",
            r.time
        );
        // (the stop's kink, where the weight starts from nought, is all
        // that is left of the motion)
        assert!(
            (r.cable_lengths[0] - 1.0).abs() < 2e-5,
            "{:?}",
            r.cable_lengths
        );
        assert!((r.tracker_paths[2] - 2.2).abs() < 2e-5);
        assert!((r.forces[0] - 1.0).abs() < 1e-12 && (r.forces[2] - 3.0).abs() < 1e-12);
        assert!(
            r.tracker_accel.iter().all(|a| a.abs() < 1e-2),
            "{:?}",
            r.tracker_accel
        );
        assert!(f64::from(r.samples) * dt > 2.0 * half - 2.0 * dt);
    }

    /// A swing left in the window (40 µm at 1 Hz) over a creep (100 µm/s):
    /// still enough; the reading's acceleration is the window's weighted
    /// mean of the swing's, `∫w ẍ / ∫w`, taken from the readings alone,
    /// and its mean the weighted mean of the readings.
    #[test]
    fn a_reading_holds_its_swings_mean_acceleration() {
        let (half, dt) = (0.4, 1e-3);
        let (a, w, phase, creep) = (40e-6, 2.0 * std::f64::consts::PI, 0.7, 1e-4);
        let x = |t: f64| a * (w * t + phase).sin() + creep * t;
        let mut s = Stillness::new(half, 1e-6, 1e-6);
        let mut t = 0.0;
        let mut seen = Vec::new();
        let r = loop {
            t += dt;
            seen.push(t);
            if let Some(r) = s.push(&at(t, x(t))) {
                break r;
            }
            assert!(t < 5.0, "never still");
        };
        let n = f64::from(r.samples);
        let window = &seen[seen.len() - r.samples as usize..];
        let (mut sw, mut sx, mut sa) = (0.0, 0.0, 0.0);
        for (k, &t) in window.iter().enumerate() {
            let wk = (std::f64::consts::PI * (k as f64 + 0.5) / n).sin().powi(2);
            sw += wk;
            sx += wk * x(t);
            sa += wk * -a * w * w * (w * t + phase).sin();
        }
        let (mean, accel) = (sx / sw, sa / sw);
        assert!(
            accel.abs() > 1e-5,
            "the swing's phase leaves an acceleration"
        );
        assert!(
            (r.tracker_accel[0] - accel).abs() < 2e-2 * a * w * w,
            "{} against {accel}",
            r.tracker_accel[0]
        );
        assert!((r.tracker_accel[2] + accel).abs() < 2e-2 * a * w * w);
        assert!(r.tracker_accel[1].abs() < 1e-9 && r.tracker_accel[3].abs() < 1e-9);
        assert!((r.cable_lengths[0] - 1.0 - mean).abs() < 1e-9);
        assert!((r.tracker_paths[0] - 2.0 - mean).abs() < 1e-9);
    }
}
