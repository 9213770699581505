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
    /// The plant's period, s.
    dt: f64,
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
    /// A test over halves of `half_s` on a plant of period `dt` for sensors
    /// of noise `sigma_cable`, `sigma_tracker` (m).
    pub fn new(half_s: f64, dt: f64, sigma_cable: f64, sigma_tracker: f64) -> Self {
        let (c, t) = (sigma_cable.max(1e-7), sigma_tracker.max(1e-7));
        Self {
            half_s,
            dt,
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
            ..weighted(self.window.make_contiguous(), &origin, self.dt)?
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

/// The record laid out on the plant's own periods, by its readings' time
/// ([`RawSample::readings_time`]): where the plant runs a period more than
/// the loop (a cell behind a link, whose clock is its own), the period the
/// loop did not read is a hole (filled as a lost frame is) and the loop's
/// command held over it, as the drives hold it; where it runs a period
/// fewer, the loop's two samples of one plant period keep the later, its
/// readings and the command that overtook the one before. Laid out on the
/// loop's periods instead, each such slip puts the readings a period off
/// the forces and bends the twice-differentiated positions: at a slip
/// every 500 periods a swing's masses came out 2.7 % off (reaction's
/// test). A record on one clock (the simulated plant) is returned as it
/// is.
pub(super) fn on_plants_periods(samples: &[RawSample], dt: f64) -> Result<Vec<RawSample>, String> {
    let Some(first) = samples.first() else {
        return Ok(Vec::new());
    };
    let t0 = first.readings_time;
    let period = |s: &RawSample| -> Option<usize> {
        let p = (s.readings_time - t0) / dt;
        let r = p.round();
        ((p - r).abs() < 0.25 && r >= 0.0).then_some(r as usize)
    };
    let one_clock = samples
        .iter()
        .enumerate()
        .all(|(k, s)| period(s) == Some(k));
    if one_clock {
        return Ok(samples.to_vec());
    }
    let last = samples.iter().filter_map(period).max().unwrap_or(0);
    if last > 2 * samples.len() {
        return Err(format!(
            "the readings' times span {:.3} s over {} control periods: the plant's clock \
             does not run with the loop's",
            last as f64 * dt,
            samples.len()
        ));
    }
    let mut out: Vec<RawSample> = Vec::with_capacity(last + 1);
    let mut held = *first;
    let mut k = 0;
    for p in 0..=last {
        // The loop's samples up to this plant period: the latest holds.
        let mut read = None;
        while k < samples.len() && period(&samples[k]).is_none_or(|q| q <= p) {
            if period(&samples[k]) == Some(p) {
                read = Some(samples[k]);
            }
            held = samples[k];
            k += 1;
        }
        let time = t0 + p as f64 * dt;
        let mut s = read.unwrap_or(held);
        if read.is_none() {
            s.m.valid = crate::sensors::Validity::NONE;
        }
        s.forces = held.forces;
        s.time = time;
        s.readings_time = time;
        out.push(s);
    }
    Ok(out)
}

/// The longest a sensor may go unread inside a reading's window, s (a
/// link's lost or late frames, a loop that missed deadlines): shorter gaps
/// are filled in on the plant's periods by linear interpolation (over 50 ms
/// of a swing left within [`SPREAD_FLOOR_M`], well under a micrometre of
/// the reading); a window with a longer one is not read (the test slides on
/// to the next).
pub const MAX_GAP_S: f64 = 0.05;

/// The reading of `window` (one sample a control period of `dt`), laid out
/// on the plant's own periods by the samples' [`RawSample::readings_time`]:
/// each sensor's mean weighted by `w(t) = sin²(π t / T)` over the window's
/// length `T`, and the trackers' paths' weighted mean second derivative,
/// `∫ẅ ρ / ∫w` (`w` and `ẇ` vanish at both ends, so `∫w ρ̈ = ∫ẅ ρ`: no
/// derivative of the noisy readings is taken). The pendulum hangs off plumb
/// by the reflector's acceleration, `r1 − r2 = l ẑ + (l/g) r̈2` sideways, so
/// the same weighted means of the cables and the trackers are one pose of
/// the statics once that tilt is taken into account ([`super::fit`]),
/// whatever swing or creep is left in the window.
///
/// The identity holds on the plant's clock only, and `∫ẅ ρ` is a large
/// cancellation: behind a link whose cell runs a period more or fewer than
/// the loop now and then, or where the loop skips periods it woke too late
/// for, every sample after such a slip sits a period or more off its weight,
/// and a period the loop did not read (a lost frame) drops its `ẅ ρ` from
/// the sum; either bent the reading's tilt by tens of micrometres over the
/// link (the tests below). So each sample goes to the plant period its
/// readings were taken in ([`on_plants_periods`], as the swings' momentum
/// is fitted), a sensor unread in a period
/// is interpolated between the periods around it, and the window is refused
/// (`None`) where a gap exceeds [`MAX_GAP_S`] or its readings' times do not
/// run with the loop's. On one clock with every sensor read (the simulated
/// plant) this is the plain weighted mean over the samples.
fn weighted(window: &[RawSample], origin: &[f64; 7], dt: f64) -> Option<PoseReading> {
    let laid = on_plants_periods(window, dt).ok()?;
    let n = laid.len();
    if n > 2 * window.len() || n < 2 {
        return None;
    }
    let t0 = laid[0].readings_time;
    // Each sensor's reading on the plant's periods, NaN where it was not
    // read (the forces held over those periods are the laid-out samples').
    let mut grid = vec![[f64::NAN; 7]; n];
    let mut t_last = t0;
    for (row, s) in grid.iter_mut().zip(&laid) {
        let (vals, ok) = Stillness::values(&s.m);
        for i in 0..7 {
            if ok[i] && vals[i].is_finite() {
                row[i] = vals[i] - origin[i];
            }
        }
        if ok.iter().any(|&o| o) {
            t_last = t_last.max(s.readings_time);
        }
    }
    let max_gap = (MAX_GAP_S / dt).round() as usize;
    // (per sensor: a column of the grid)
    #[allow(clippy::needless_range_loop)]
    for i in 0..7 {
        // Linear between the periods read; held at the window's ends.
        let mut before: Option<usize> = None;
        for p in 0..=n {
            if p < n && grid[p][i].is_nan() {
                continue;
            }
            let from = before.map_or(0, |b| b + 1);
            if p - from > max_gap {
                return None;
            }
            for q in from..p.min(n) {
                grid[q][i] = match (before, p < n) {
                    (Some(b), true) => {
                        let u = (q - b) as f64 / (p - b) as f64;
                        grid[b][i] + u * (grid[p][i] - grid[b][i])
                    }
                    (Some(b), false) => grid[b][i],
                    (None, true) => grid[p][i],
                    (None, false) => return None,
                };
            }
            before = Some(p);
        }
    }
    let span = (t_last - t0) * n as f64 / (n - 1) as f64;
    let k2 = (std::f64::consts::PI / span).powi(2) * 2.0;
    let (mut sw, mut sum, mut acc) = (0.0, [0.0; 7], [0.0; 4]);
    let mut forces = [0.0; 3];
    for (k, (d, s)) in grid.iter().zip(&laid).enumerate() {
        let phase = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / n as f64;
        let (w, wdd) = (0.5 * (1.0 - phase.cos()), k2 * phase.cos());
        sw += w;
        for i in 0..7 {
            sum[i] += w * d[i];
            if i >= 3 {
                acc[i - 3] += wdd * d[i];
            }
        }
        for (a, b) in forces.iter_mut().zip(s.forces) {
            *a += w * b;
        }
    }
    let sw = sw.max(1e-300);
    let mean = |i: usize| origin[i] + sum[i] / sw;
    PoseReading {
        cable_lengths: [mean(0), mean(1), mean(2)],
        tracker_paths: [mean(3), mean(4), mean(5), mean(6)],
        forces: forces.map(|f| f / sw),
        tracker_accel: acc.map(|a| a / sw),
        samples: window.len() as u32,
        time: 0.0,
    }
    .into()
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
        let mut s = Stillness::new(half, dt, 1e-6, 1e-6);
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
        let mut s = Stillness::new(half, dt, 1e-6, 1e-6);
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

#[cfg(test)]
mod over_a_link {
    use super::*;
    use crate::calibration::{measured_on_statics, off_its_drawing, through_a_link};
    use crate::config::{Config, Disturbance};
    use crate::sensors::Validity;

    /// The reading as it was read before it went onto the plant's periods:
    /// the weights on the loop's samples, a sample without readings left
    /// out of the sums.
    fn on_the_loops_clock(window: &[RawSample], origin: &[f64; 7]) -> PoseReading {
        let n = window.len();
        let span = (window[n - 1].time - window[0].time) * n as f64 / (n - 1) as f64;
        let k2 = (std::f64::consts::PI / span).powi(2) * 2.0;
        let (mut sw, mut sum, mut acc) = ([0.0; 7], [0.0; 7], [0.0; 4]);
        for (k, s) in window.iter().enumerate() {
            let phase = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / n as f64;
            let (w, wdd) = (0.5 * (1.0 - phase.cos()), k2 * phase.cos());
            let (vals, ok) = Stillness::values(&s.m);
            for i in (0..7).filter(|&i| ok[i]) {
                sw[i] += w;
                sum[i] += w * (vals[i] - origin[i]);
                if i >= 3 {
                    acc[i - 3] += wdd * (vals[i] - origin[i]);
                }
            }
        }
        let mean = |i: usize| origin[i] + sum[i] / sw[i];
        PoseReading {
            cable_lengths: [mean(0), mean(1), mean(2)],
            tracker_paths: [mean(3), mean(4), mean(5), mean(6)],
            forces: [0.0; 3],
            tracker_accel: [0, 1, 2, 3].map(|j| acc[j] / sw[j + 3]),
            samples: n as u32,
            time: 0.0,
        }
    }

    /// How far `r` puts the connection point from `truth`, m: its trackers'
    /// paths and the pendulum's tilt (`l/g` times the acceleration) apart,
    /// the larger, over the trackers; and its cables apart.
    fn off(r: &PoseReading, truth: &PoseReading, l_over_g: f64) -> (f64, f64) {
        let trackers = (0..4)
            .map(|j| {
                (r.tracker_paths[j] - truth.tracker_paths[j])
                    .abs()
                    .max(l_over_g * (r.tracker_accel[j] - truth.tracker_accel[j]).abs())
            })
            .fold(0.0, f64::max);
        let cables = (0..3)
            .map(|i| (r.cable_lengths[i] - truth.cable_lengths[i]).abs())
            .fold(0.0, f64::max);
        (trackers, cables)
    }

    /// A reading's window over the last 1.2 s of a free swing (the robot
    /// held; no noise; scaled to a pose's swing), read through
    /// a link that now and then slips a period, once stalls for 30 ms and
    /// loses one frame in twenty (what a loaded machine did to the loop in
    /// the end-to-end test over UDP): on the loop's clock with the lost
    /// frames left out, as the reading was, its tilt is tens of
    /// micrometres off the same plant periods read whole; on the plant's
    /// periods, the gaps filled in, within a micrometre.
    #[test]
    fn a_reading_is_timed_by_the_plants_clock() {
        let cfg = off_its_drawing(Config::default(), Disturbance::Ideal, 1);
        let (m, _) = measured_on_statics(&cfg);
        let dt = cfg.dt();
        let l_over_g = cfg.plant().l / cfg.g;
        // (the first: from rest, the later ones follow it back to back)
        let swing = &m.swings[0].samples;
        let n = (1.2 / dt).round() as usize;
        // Scaled about its first sample to 1 mm peak to peak on the first
        // tracker, about what a pose's window lets through
        // ([`SPREAD_FLOOR_M`]): the timing's errors scale with the motion.
        let tail = &swing[swing.len() - n - 100..];
        let (lo, hi) = tail
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
                let x = s.m.tracker_paths[0];
                (a.min(x), b.max(x))
            });
        let (k, m0) = (1e-3 / (hi - lo), tail[0].m);
        let plant: Vec<RawSample> = tail
            .iter()
            .map(|s| {
                let mut s = *s;
                s.m.cable_lengths = m0.cable_lengths + (s.m.cable_lengths - m0.cable_lengths) * k;
                for (p, p0) in s.m.tracker_paths.iter_mut().zip(m0.tracker_paths) {
                    *p = p0 + (*p - p0) * k;
                }
                s
            })
            .collect();
        let plant = &plant[..];
        let stalls: Vec<(usize, usize)> = [(150, 1), (380, 30), (650, 1), (900, 1)].into();
        // At each `(j, periods)` of `stalls` the loop wakes `periods` late
        // and skips them (its next sample reads the plant that much later,
        // its own clock a period on, as the ticker does).
        let ahead = |j: usize| -> usize {
            stalls
                .iter()
                .filter(|(at, _)| *at <= j)
                .map(|(_, p)| p)
                .sum()
        };
        let linked = through_a_link(plant, ahead, |j| j % 20 == 7, dt);
        let window = &linked[..n - 33];
        let (vals, _) = Stillness::values(&window[0].m);
        // The same plant periods, every one read.
        let whole = &plant[..n];
        let truth = weighted(whole, &vals, dt).unwrap();
        let (old_t, old_c) = off(&on_the_loops_clock(window, &vals), &truth, l_over_g);
        let now = weighted(window, &vals, dt).unwrap();
        let (now_t, now_c) = off(&now, &truth, l_over_g);
        println!(
            "off the whole record: trackers {:.2} µm, cables {:.2} µm on the loop's clock; \
             {:.3} µm, {:.3} µm on the plant's periods",
            old_t * 1e6,
            old_c * 1e6,
            now_t * 1e6,
            now_c * 1e6,
        );
        assert!(old_t > 10e-6, "on the loop's clock: {old_t:e}");
        assert!(now_t < 0.2e-6 && now_c < 0.2e-6, "{now_t:e} {now_c:e}");
    }

    /// A gap longer than [`MAX_GAP_S`] is not filled in: the window is not
    /// read.
    #[test]
    fn a_window_with_a_long_gap_is_not_read() {
        let dt = 1e-3;
        let window: Vec<RawSample> = (0..1200)
            .map(|k| {
                let t = k as f64 * dt;
                let mut s = RawSample {
                    time: t,
                    readings_time: t,
                    m: crate::sensors::Measurement {
                        cable_lengths: nalgebra::Vector3::new(1.0, 1.1, 1.2),
                        tracker_paths: [2.0, 2.1, 2.2, 2.3],
                        valid: Validity::ALL,
                    },
                    forces: [1.0; 3],
                };
                if (500..500 + (MAX_GAP_S / dt) as usize + 1).contains(&k) {
                    s.m.valid = Validity::NONE;
                }
                s
            })
            .collect();
        let (vals, _) = Stillness::values(&window[0].m);
        assert_eq!(weighted(&window, &vals, dt), None);
        let mut shorter = window.clone();
        shorter[500].m.valid = Validity::ALL;
        let r = weighted(&shorter, &vals, dt).unwrap();
        assert!((r.tracker_paths[2] - 2.2).abs() < 1e-12 && r.tracker_accel[1].abs() < 1e-9);
    }
}
