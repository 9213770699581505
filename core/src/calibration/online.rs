//! On-line calibration: during ordinary goals (no dedicated poses) the
//! model's residuals feed a running estimate of the geometry, the pulleys
//! and the encoders' zeros, so a cell that drifts (a pulley's mount
//! settling, a cable stretching) is flagged and a correction proposed.
//! Beyond the paper.
//!
//! **The residual.** The estimator puts the connection point `r1` from the
//! encoders alone (its cable filter) and the reflector `r2` from the laser
//! trackers alone. At rest the rod hangs plumb, so the trackers put the
//! connection point at `r2 + l e_z`; the cables' `r1` is off that by
//! `δ = r1 − r2 − l e_z`, and encoder `i` (unit vector `u_i` from the
//! connection point to pulley `X_D,i`) reads `e_i = −u_i · δ` more than the
//! model predicts for where the trackers put the robot. A pulley off by
//! `δX_i` and a zero off by `δz_i` give, to first order,
//!
//! `e_i = u_i(r1) · δX_i + δz_i`,
//!
//! linear in the four unknowns of each cable with the regressor
//! `[u_i(r1), 1]` known from where the connection point rests. Ordinary
//! goals rest at every arrival, grip and release; each stretch of rest
//! gives one reading per period of the pendulum (its mean, and its σ from the
//! scatter with a floor, [`FLOOR_M`]), which adds its weighted outer
//! product to the cable's information matrix. A weak prior ([`PRIOR_M`]
//! on each unknown, centred on the model) keeps the directions the rests
//! do not tell apart at the model's values.
//!
//! **What the data tell apart**: the pulley's move along the cable
//! directions of the spots where the goals rest, and the zero, as far as
//! those directions differ between the spots (a cell whose goals all rest
//! in a small region sees a pulley's move and its encoder's zero as one);
//! what they do not (the move across every direction the spots see)
//! changes no reading there, and its `sigma` stays the prior's. The rod's
//! length and the masses are not estimated: at rest `l` moves every
//! cable's residual along `u_i · e_z` alike, which the zeros and the
//! pulley heights absorb (a dedicated calibration's swing tells them
//! apart).
//!
//! **Flag**: [`FLAG_RUN`] readings in a row in which some cable's residual
//! exceeds [`FLAG_SIGMAS`] of its σ and [`FLAG_M`]. The data gathered
//! before describe the cell before its change: the estimate starts again
//! from the readings of the run that raised the flag.
//! **Proposal**: flagged, at least [`PROPOSAL_READINGS`] readings since
//! from [`PROPOSAL_SPOTS`] spots, and the estimate off the model by more
//! than its uncertainty allows
//! (`χ² = Σ δθᵢᵀ Λᵢ δθᵢ` above [`PROPOSAL_CHI2`], twelve unknowns).
//!
//! A periodic block: input a [`Sample`] (the time, the estimate's
//! connection point and reflector, whether the robot rests and every
//! sensor is used); state the rest stretch being averaged, each cable's
//! information and the flag; output [`OnlineEstimate`]. Not for the
//! control loop's thread (its output allocates); the server feeds it
//! from the telemetry.

use nalgebra::{Matrix4, Vector3, Vector4};
use serde::Serialize;

use super::{Param, ParameterResult};
use crate::config::Config;

/// Shortest rest reading, s. A reading lasts one period of the pendulum
/// (at least this): what is left of its swing after an arrival tilts the
/// rod by a fraction of a milliradian, tens of µm at the connection point,
/// too slow for the rate test to see and gone from a mean over a period.
pub const REST_WINDOW_S: f64 = 0.5;

/// How long the robot must have rested before its samples count, s: the
/// estimator's filters settle after an arrival.
pub const REST_SETTLE_S: f64 = 0.5;

/// Fastest the connection point and the reflector may move at rest, m/s.
pub const REST_SPEED: f64 = 0.01;

/// Fastest the pendulum may turn at rest, rad/s.
pub const REST_RATE: f64 = 0.03;

/// Fewest samples in a rest reading.
pub const REST_SAMPLES_MIN: u32 = 10;

/// Smallest residual of a cable that raises the flag, m: twice the largest
/// a correct cell leaves in a single reading (30 µm: what is left of the
/// pendulum's swing within the default `swing_tolerance` when a goal has
/// settled, `cabletwin experiment online_calibration`). A misfit of 60 µm
/// across the built-in robot's rod is that tolerance (0.2 mrad) on a
/// pendulum that does not swing: goals stop settling well before a
/// millimetre.
pub const FLAG_M: f64 = 6e-5;

/// How many of its σ a cable's residual must exceed to raise the flag.
pub const FLAG_SIGMAS: f64 = 4.0;

/// Readings in a row above the flag's threshold that raise it.
pub const FLAG_RUN: usize = 3;

/// The prior's standard deviation of each unknown about the model's value,
/// m: weak next to what the data tell apart, strong next to nothing.
pub const PRIOR_M: f64 = 1e-3;

/// What each cable's rest reading carries besides its own scatter, m: on a
/// correct cell the readings scatter by this much from spot to spot (what
/// is left of the swing when a goal has settled, within its
/// `swing_tolerance`; the same with the true connection point and
/// reflector in place of the estimates), far more than the sensors' noise
/// averaged over a period.
pub const FLOOR_M: f64 = 1.5e-5;

/// Readings after the flag before a proposal.
pub const PROPOSAL_READINGS: u32 = 12;

/// Distinct spots (at least [`SPOT_M`] apart) the readings since the flag
/// must come from before a proposal: at one spot a pulley's move along its
/// cable and the encoder's zero read alike, and a correction made there
/// can be tens of µm off a few decimetres away.
pub const PROPOSAL_SPOTS: usize = 3;

/// How far apart two rest spots must be to count as two, m.
pub const SPOT_M: f64 = 0.1;

/// Spots remembered (enough for [`PROPOSAL_SPOTS`]).
const SPOTS_KEPT: usize = 8;

/// `χ²` of the estimate's shift from the model above which it is proposed
/// (twelve unknowns: a false proposal on noise alone has odds below 1e-7).
pub const PROPOSAL_CHI2: f64 = 70.0;

/// The data's memory, s: older readings weigh less by `e^(−age / MEMORY_S)`,
/// so a slow drift is followed.
pub const MEMORY_S: f64 = 600.0;

/// One sample for [`OnlineGeometry::observe`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// When, s.
    pub time: f64,
    /// The estimated connection point `r1` (the cables'), m.
    pub connection_point: Vector3<f64>,
    /// The estimated reflector `r2` (the trackers'), m.
    pub reflector: Vector3<f64>,
    /// The robot rests: the connection point and the reflector slower
    /// than [`REST_SPEED`], the pendulum than [`REST_RATE`]
    /// ([`Sample::rests`]).
    pub rests: bool,
    /// The estimate runs on every sensor (no lost beam, no rejected or
    /// missing encoder) and no grip or release is under way.
    pub full: bool,
}

impl Sample {
    /// Whether speeds `v1`, `v2` (m/s) and pendulum rates (rad/s) are
    /// those of a robot at rest.
    pub fn rests(v1: f64, v2: f64, rates: [f64; 2]) -> bool {
        v1 < REST_SPEED && v2 < REST_SPEED && rates.iter().all(|r| r.abs() < REST_RATE)
    }
}

/// What the estimate says ([`OnlineGeometry::estimate`]; the API's
/// `GET /api/calibration/online`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct OnlineEstimate {
    /// The twelve parameters of the geometry (`pulleys[i][k]`,
    /// `cable_offsets[i]`): the model's value, the running estimate and
    /// its σ.
    pub parameters: Vec<ParameterResult>,
    /// The estimate differs from the model by more than its uncertainty
    /// allows: `POST /api/calibration/online/apply` applies it.
    pub proposal: bool,
    /// The residuals say the model no longer fits (the flag).
    pub flagged: bool,
    /// Since when the estimate gathers its data, s (the flag restarts it).
    pub since: f64,
    /// Rest readings in the estimate.
    pub readings: u32,
    /// What the estimate rests on or lacks, and why it proposes (or not).
    pub reason: Option<String>,
}

/// One rest reading of the three cables: per cable the regressor
/// `[u_i, 1]`, the weight `1/σ²` and the residual.
type Row = [(Vector4<f64>, f64, f64); 3];

/// A stretch of rest being averaged.
#[derive(Debug, Clone, Copy, Default)]
struct Stretch {
    /// Since when the robot rests, s.
    since: f64,
    /// The samples counted (after [`REST_SETTLE_S`]): their number, the
    /// first's time, and per cable `Σ e`, `Σ e²`; `Σ r1`.
    n: u32,
    first: f64,
    sum: [f64; 3],
    sum2: [f64; 3],
    r1: Vector3<f64>,
}

/// The running estimate (module doc).
#[derive(Debug, Clone)]
pub struct OnlineGeometry {
    pulleys: [Vector3<f64>; 3],
    offsets: [f64; 3],
    l: f64,
    /// The length of a rest reading, s: a period of the pendulum.
    window: f64,
    /// Per cable, the data's information matrix and vector in
    /// `[δX_i, δz_i]` (the prior apart).
    info: [Matrix4<f64>; 3],
    rhs: [Vector4<f64>; 3],
    readings: u32,
    since: f64,
    last: Option<f64>,
    stretch: Option<Stretch>,
    /// The last readings' regressors, weights and residuals and where
    /// they were taken, newest last: the run that may raise the flag.
    recent: Vec<(Row, Vector3<f64>)>,
    /// The distinct spots of the readings in the estimate.
    spots: [Vector3<f64>; SPOTS_KEPT],
    nspots: usize,
    /// Readings in a row above the threshold.
    run: usize,
    flagged_at: Option<f64>,
    /// Each cable's residual and σ in the last reading, m.
    last_residual: Option<([f64; 3], [f64; 3])>,
}

impl OnlineGeometry {
    /// An estimate about the model `cfg` (its pulleys and zeros), no data.
    pub fn new(cfg: &Config) -> Self {
        Self {
            pulleys: cfg.pulley_vectors(),
            offsets: cfg.cable_offsets,
            l: cfg.l,
            window: (std::f64::consts::TAU * (cfg.l / cfg.g).sqrt()).max(REST_WINDOW_S),
            info: [Matrix4::zeros(); 3],
            rhs: [Vector4::zeros(); 3],
            readings: 0,
            since: 0.0,
            last: None,
            stretch: None,
            recent: Vec::with_capacity(FLAG_RUN),
            spots: [Vector3::zeros(); SPOTS_KEPT],
            nspots: 0,
            run: 0,
            flagged_at: None,
            last_residual: None,
        }
    }

    /// Starts again about a new model (a calibration applied, on-line or
    /// not) at time `now`.
    pub fn rebase(&mut self, cfg: &Config, now: f64) {
        *self = Self::new(cfg);
        self.since = now;
    }

    /// Takes a sample; returns whether it completed a rest reading.
    pub fn observe(&mut self, s: &Sample) -> bool {
        let finite = s.time.is_finite()
            && s.connection_point.iter().all(|v| v.is_finite())
            && s.reflector.iter().all(|v| v.is_finite());
        if !(finite && s.rests && s.full) {
            self.stretch = None;
            return false;
        }
        let st = self.stretch.get_or_insert(Stretch {
            since: s.time,
            ..Stretch::default()
        });
        if s.time - st.since < REST_SETTLE_S {
            return false;
        }
        if st.n == 0 {
            st.first = s.time;
        }
        let delta = s.connection_point - s.reflector - Vector3::new(0.0, 0.0, self.l);
        for (i, p) in self.pulleys.iter().enumerate() {
            let e = -(p - s.connection_point).normalize().dot(&delta);
            st.sum[i] += e;
            st.sum2[i] += e * e;
        }
        st.r1 += s.connection_point;
        st.n += 1;
        if s.time - st.first < self.window || st.n < REST_SAMPLES_MIN {
            return false;
        }
        let done = *st;
        self.stretch = Some(Stretch {
            since: done.since,
            ..Stretch::default()
        });
        self.reading(s.time, &done);
        true
    }

    /// One rest reading at time `now` from the stretch `st`.
    fn reading(&mut self, now: f64, st: &Stretch) {
        if let Some(t) = self.last {
            let keep = (-(now - t) / MEMORY_S).exp();
            for i in 0..3 {
                self.info[i] *= keep;
                self.rhs[i] *= keep;
            }
        } else if self.readings == 0 && self.since == 0.0 {
            self.since = now;
        }
        self.last = Some(now);
        let n = f64::from(st.n);
        let r1 = st.r1 / n;
        let mut row: Row = [(Vector4::zeros(), 0.0, 0.0); 3];
        let mut above = false;
        let mut residual = [0.0; 3];
        let mut sigmas = [0.0; 3];
        for (i, p) in self.pulleys.iter().enumerate() {
            let u = (p - r1).normalize();
            let e = st.sum[i] / n;
            let scatter = ((st.sum2[i] / n - e * e).max(0.0) / (n - 1.0)).max(0.0);
            let var = scatter + FLOOR_M * FLOOR_M;
            row[i] = (Vector4::new(u.x, u.y, u.z, 1.0), 1.0 / var, e);
            residual[i] = e;
            sigmas[i] = var.sqrt();
            above |= e.abs() > FLAG_M.max(FLAG_SIGMAS * var.sqrt());
        }
        self.last_residual = Some((residual, sigmas));
        self.run = if above { self.run + 1 } else { 0 };
        if self.recent.len() == FLAG_RUN {
            self.recent.remove(0);
        }
        self.recent.push((row, r1));
        if self.flagged_at.is_none() && self.run >= FLAG_RUN {
            // The cell changed: what was gathered before describes the
            // cell it was. Start from the run that raised the flag.
            self.flagged_at = Some(now);
            self.info = [Matrix4::zeros(); 3];
            self.rhs = [Vector4::zeros(); 3];
            self.readings = 0;
            self.nspots = 0;
            self.since = now;
            let recent = std::mem::take(&mut self.recent);
            for (r, at) in &recent {
                self.add(r, at);
            }
            self.recent = recent;
        } else {
            self.add(&row, &r1);
        }
    }

    fn add(&mut self, row: &Row, at: &Vector3<f64>) {
        for (i, (phi, w, e)) in row.iter().enumerate() {
            self.info[i] += phi * phi.transpose() * *w;
            self.rhs[i] += phi * (*w * *e);
        }
        self.readings += 1;
        let known = self.spots[..self.nspots]
            .iter()
            .any(|s| (s - at).norm() < SPOT_M);
        if !known && self.nspots < SPOTS_KEPT {
            self.spots[self.nspots] = *at;
            self.nspots += 1;
        }
    }

    /// Per cable, the estimate's shift `[δX_i, δz_i]` from the model, its
    /// covariance (prior and data) and its `χ²` (`δθᵀ Λ δθ`).
    fn solve(&self) -> [(Vector4<f64>, Matrix4<f64>, f64); 3] {
        let prior = Matrix4::identity() / (PRIOR_M * PRIOR_M);
        std::array::from_fn(|i| {
            let lambda = prior + self.info[i];
            match lambda.cholesky() {
                Some(c) => {
                    let d = c.solve(&self.rhs[i]);
                    (d, c.inverse(), d.dot(&self.rhs[i]))
                }
                None => (
                    Vector4::zeros(),
                    Matrix4::identity() * PRIOR_M * PRIOR_M,
                    0.0,
                ),
            }
        })
    }

    /// Each cable's residual in the last rest reading, m.
    pub fn last_residual(&self) -> Option<[f64; 3]> {
        self.last_residual.map(|(e, _)| e)
    }

    /// The estimate now.
    pub fn estimate(&self) -> OnlineEstimate {
        let solved = self.solve();
        let mut parameters = Vec::with_capacity(12);
        for (i, (d, cov, _)) in solved.iter().enumerate() {
            for k in 0..3 {
                parameters.push(ParameterResult {
                    name: Param::Pulley(i, k).name(),
                    model: self.pulleys[i][k],
                    identified: self.pulleys[i][k] + d[k],
                    sigma: cov[(k, k)].sqrt(),
                });
            }
        }
        for (i, (d, cov, _)) in solved.iter().enumerate() {
            parameters.push(ParameterResult {
                name: Param::Offset(i).name(),
                model: self.offsets[i],
                identified: self.offsets[i] + d[3],
                sigma: cov[(3, 3)].sqrt(),
            });
        }
        let chi2: f64 = solved.iter().map(|s| s.2).sum();
        let flagged = self.flagged_at.is_some();
        let proposal = flagged
            && self.readings >= PROPOSAL_READINGS
            && self.nspots >= PROPOSAL_SPOTS
            && chi2 > PROPOSAL_CHI2;
        let worst = self.last_residual.map(|(e, s)| {
            let i = (0..3)
                .max_by(|&a, &b| e[a].abs().total_cmp(&e[b].abs()))
                .unwrap_or(0);
            (i, e[i], s[i])
        });
        let reason = match (self.readings, self.flagged_at, worst) {
            (0, None, _) => Some(
                "no rest reading yet: the residuals are read at rest (arrivals, grips, \
                 releases) with every sensor"
                    .to_string(),
            ),
            (_, None, Some((i, e, s))) => Some(format!(
                "the model fits: cable {i}'s residual {:.1} um (sigma {:.1} um) within the flag's \
                 {:.0} um and {FLAG_SIGMAS} sigma",
                e * 1e6,
                s * 1e6,
                FLAG_M * 1e6
            )),
            (n, Some(at), _)
                if !proposal && (n < PROPOSAL_READINGS || self.nspots < PROPOSAL_SPOTS) =>
            {
                Some(format!(
                    "flagged at {at:.1} s: the encoders disagree with the trackers; {n} of \
                     {PROPOSAL_READINGS} rest readings gathered since, at {} of {PROPOSAL_SPOTS} \
                     spots {:.0} cm apart",
                    self.nspots,
                    SPOT_M * 100.0
                ))
            }
            (_, Some(at), _) if !proposal => Some(format!(
                "flagged at {at:.1} s, but the estimate does not differ from the model by more \
                 than its uncertainty (chi2 {chi2:.1} of {PROPOSAL_CHI2})"
            )),
            (_, Some(at), _) => Some(format!(
                "flagged at {at:.1} s; the estimate differs from the model beyond its \
                 uncertainty (chi2 {chi2:.1} over {PROPOSAL_CHI2}): apply it at rest"
            )),
            _ => None,
        };
        OnlineEstimate {
            parameters,
            proposal,
            flagged,
            since: self.since,
            readings: self.readings,
            reason,
        }
    }

    /// The model `cfg` with the estimate's pulleys and zeros, if it is a
    /// proposal.
    pub fn proposed(&self, cfg: &Config) -> Option<Config> {
        let est = self.estimate();
        est.proposal.then(|| {
            let mut c = cfg.clone();
            for (p, r) in Param::ALL.iter().zip(&est.parameters) {
                p.set(&mut c, r.identified);
            }
            c
        })
    }
}

#[cfg(test)]
mod tests;
