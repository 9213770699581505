//! The statics of the rest poses, fitted: the pulleys, the encoders' zeros,
//! the rod and the total mass from what the sensors read at rest.
//!
//! At rest the pendulum hangs plumb: `r1 = r2 + l ẑ`. Per pose `k` the
//! unknowns are the reflector `r2,k` (a nuisance, fixed mostly by the four
//! trackers, whose positions are the metrology frame) and, shared by all
//! poses, the parameters asked for. Residuals, each over its sensor's σ:
//!
//! - cable `i`: `ℓ_ik − (|p_i − r2,k − l ẑ| + offset_i)`;
//! - tracker `j`: `ρ_jk − |t_j − r2,k|`;
//! - where the masses are asked for, the force balance of the whole robot:
//!   `Σ_i F_ik u_ik − (m1 + m2) g ẑ` (`u_ik` the unit vector from `r1,k` to
//!   `p_i`), over the drives' stick-slip (their static friction);
//! - where the swing was fitted ([`super::swing`]), its estimate of `l`,
//!   `m1`, `m2` with its covariance (a prior).
//!
//! The σ's are then re-estimated per sensor from the residuals and the fit
//! repeated (variance components), so the covariance `(JᵀWJ)⁻¹` speaks of
//! the scatter the data really have.
//!
//! **Solver.** `levenberg-marquardt` (the Rust port of MINPACK's `lmder`,
//! over nalgebra): a few millimetres of model error converge in a few
//! iterations from the model's values; its trust region handles the rank
//! deficiency below. It is built on nalgebra 0.34 (this crate uses 0.35),
//! so the vectors cross at this module's boundary by slice. The Jacobian
//! is central differences (the residuals are a handful of norms; 60-odd
//! unknowns). argmin, the other well-kept choice, has no Levenberg-Marquardt
//! and brings `anyhow` into a library.
//!
//! **What the poses cannot tell apart.** The nuisances are eliminated (a
//! Schur complement of the normal equations) and the parameters' normal
//! matrix, each parameter scaled by a typical error of it (1 mm, 1 % of a
//! mass) and then to unit diagonal, is decomposed. Directions whose
//! eigenvalue is below [`NULL_RATIO`] of the largest are combinations the
//! data do not see (with `l` free and no swing, `Δp_iz = Δl` for all `i`:
//! the statics see `p_iz − l` only): the fit's step along them is removed,
//! so along them the parameters keep the model's values (the smallest
//! change that fits), and they are reported by name. The
//! condition number is that of the rest (`√(λ_max / λ_min)`); the
//! covariance is the pseudo-inverse over the rest.

use nalgebra::{DMatrix, DVector, Vector3};

use super::still::PoseReading;
use super::{CalibrationError, Groups, Param, Residuals};
use crate::config::Config;

/// Eigenvalues of the scaled normal matrix below this fraction of the
/// largest are directions the data do not see (a condition number above
/// `10⁶` in singular values).
pub const NULL_RATIO: f64 = 1e-12;

/// The swing's estimate of some combinations of the parameters, with its
/// covariance: brought into the statics as a prior.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    /// Each combination: `Σ coefficient · parameter`.
    pub rows: Vec<Vec<(Param, f64)>>,
    /// Their estimates.
    pub values: Vec<f64>,
    /// Their covariance.
    pub cov: DMatrix<f64>,
}

/// The fit of the statics.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticFit {
    /// Every parameter ([`Param::ALL`] order): identified where asked for
    /// and seen, the model's elsewhere.
    pub theta: [f64; 15],
    /// The parameters fitted ([`Param::ALL`] order).
    pub free: Vec<Param>,
    /// Their covariance.
    pub cov: DMatrix<f64>,
    /// The reflector at each pose, m.
    pub r2: Vec<Vector3<f64>>,
    /// With the model's values.
    pub before: Residuals,
    /// With the identified ones.
    pub after: Residuals,
    /// Of the directions the data see.
    pub condition_number: f64,
    /// The combinations they do not, by name.
    pub unidentifiable: Vec<String>,
}

impl StaticFit {
    /// The model's own values as a fit of nothing (no parameter free, no
    /// pose): what the swings are seen through before the statics are
    /// fitted ([`super::session::Session::loop_rod`]).
    pub fn of_model(cfg: &Config) -> Self {
        let none = Residuals {
            cables_m: 0.0,
            trackers_m: 0.0,
        };
        Self {
            theta: Param::ALL.map(|p| p.get(cfg)),
            free: Vec::new(),
            cov: DMatrix::zeros(0, 0),
            r2: Vec::new(),
            before: none,
            after: none,
            condition_number: 1.0,
            unidentifiable: Vec::new(),
        }
    }
}

/// The σ's of the residuals, m and N.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sigmas {
    cable: f64,
    tracker: f64,
    force: f64,
}

/// The least-squares problem: residuals of the unknowns `x` (the free
/// parameters' steps in their scales, then each pose's reflector's step
/// from its first fix in mm).
struct Problem<'a> {
    cfg: &'a Config,
    readings: &'a [PoseReading],
    trackers: [Vector3<f64>; 4],
    base: [f64; 15],
    free: Vec<usize>,
    scales: Vec<f64>,
    r2_0: Vec<Vector3<f64>>,
    /// Each pose's reflector's mean acceleration sideways over its
    /// reading, over `g` (the pendulum's tilt per metre of rod).
    tilt: Vec<Vector3<f64>>,
    /// The rod the tilt is taken for: held through each minimization (so
    /// the tilt, noise mostly, lends the rod no weight of its own and what
    /// the statics cannot see stays unseen), set to the fit's between them.
    tilt_l: f64,
    sig: Sigmas,
    forces: bool,
    /// Prior: its rows as coefficients of the parameter vector, mean, and
    /// the inverse of its covariance's Cholesky factor.
    prior: Option<(DMatrix<f64>, DVector<f64>, DMatrix<f64>)>,
    /// The parameters are held at `base` (only the reflectors move).
    hold_params: bool,
    x: Vec<f64>,
}

impl Problem<'_> {
    fn n_free(&self) -> usize {
        if self.hold_params {
            0
        } else {
            self.free.len()
        }
    }

    fn theta(&self, x: &[f64]) -> [f64; 15] {
        let mut t = self.base;
        for (k, &i) in self.free.iter().enumerate().take(self.n_free()) {
            t[i] += x[k] * self.scales[k];
        }
        t
    }

    fn r2(&self, x: &[f64], k: usize) -> Vector3<f64> {
        let o = self.n_free() + 3 * k;
        self.r2_0[k] + Vector3::new(x[o], x[o + 1], x[o + 2]) * 1e-3
    }

    /// The residuals in metres and newtons (unweighted), grouped per pose:
    /// 3 cables, 4 trackers, 3 forces (if used); then the prior's.
    fn raw(&self, x: &[f64], out: &mut Vec<f64>) {
        out.clear();
        let t = self.theta(x);
        let p = [0, 1, 2].map(|i| Vector3::new(t[3 * i], t[3 * i + 1], t[3 * i + 2]));
        let (l, m) = (t[12], t[13] + t[14]);
        let up = Vector3::new(0.0, 0.0, l);
        for (k, r) in self.readings.iter().enumerate() {
            let r2 = self.r2(x, k);
            let r1 = r2 + up + self.tilt[k] * self.tilt_l;
            for i in 0..3 {
                out.push(r.cable_lengths[i] - ((p[i] - r1).norm() + t[9 + i]));
            }
            for j in 0..4 {
                out.push(r.tracker_paths[j] - (self.trackers[j] - r2).norm());
            }
            if self.forces {
                let mut f = Vector3::new(0.0, 0.0, -m * self.cfg.g);
                for (pi, fi) in p.iter().zip(r.forces) {
                    f += (pi - r1).normalize() * fi;
                }
                out.extend_from_slice(f.as_slice());
            }
        }
    }

    fn per_pose(&self) -> usize {
        if self.forces {
            10
        } else {
            7
        }
    }

    /// The weighted residuals.
    fn weighted(&self, x: &[f64], out: &mut Vec<f64>) {
        self.raw(x, out);
        let n = self.per_pose();
        for (q, v) in out.iter_mut().enumerate() {
            let s = match q % n {
                0..=2 => self.sig.cable,
                3..=6 => self.sig.tracker,
                _ => self.sig.force,
            };
            *v /= s;
        }
        if let (Some((rows, mean, linv)), false) = (&self.prior, self.hold_params) {
            let theta = DVector::from_column_slice(&self.theta(x));
            let d = rows * theta - mean;
            out.extend((linv * d).iter());
        }
    }

    fn jacobian(&self, x: &[f64]) -> DMatrix<f64> {
        let mut a = Vec::new();
        let mut b = Vec::new();
        self.weighted(x, &mut a);
        let mut j = DMatrix::zeros(a.len(), x.len());
        let mut xp = x.to_vec();
        const H: f64 = 1e-5;
        for c in 0..x.len() {
            xp[c] = x[c] + H;
            self.weighted(&xp, &mut a);
            xp[c] = x[c] - H;
            self.weighted(&xp, &mut b);
            xp[c] = x[c];
            for r in 0..a.len() {
                j[(r, c)] = (a[r] - b[r]) / (2.0 * H);
            }
        }
        j
    }
}

type V34 = nalgebra034::DVector<f64>;
type M34 = nalgebra034::DMatrix<f64>;

impl levenberg_marquardt::LeastSquaresProblem<f64, nalgebra034::Dyn, nalgebra034::Dyn>
    for Problem<'_>
{
    type ResidualStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::U1>;
    type JacobianStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::Dyn>;
    type ParameterStorage = nalgebra034::VecStorage<f64, nalgebra034::Dyn, nalgebra034::U1>;

    fn set_params(&mut self, x: &V34) {
        self.x.clear();
        self.x.extend(x.iter());
    }

    fn params(&self) -> V34 {
        V34::from_column_slice(&self.x)
    }

    fn residuals(&self) -> Option<V34> {
        let mut out = Vec::new();
        self.weighted(&self.x, &mut out);
        out.iter()
            .all(|v| v.is_finite())
            .then(|| V34::from_vec(out))
    }

    fn jacobian(&self) -> Option<M34> {
        let j = Problem::jacobian(self, &self.x);
        j.iter()
            .all(|v| v.is_finite())
            .then(|| M34::from_column_slice(j.nrows(), j.ncols(), j.as_slice()))
    }
}

fn minimize(p: Problem<'_>) -> Result<Problem<'_>, CalibrationError> {
    let (p, report) = levenberg_marquardt::LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(p);
    if report.termination.was_successful() {
        Ok(p)
    } else {
        Err(CalibrationError::Fit(format!(
            "the least squares did not converge ({:?})",
            report.termination
        )))
    }
}

/// RMS of the cable and the tracker residuals of `p` at its `x`, m.
fn rms(p: &Problem<'_>) -> Residuals {
    let mut r = Vec::new();
    p.raw(&p.x, &mut r);
    let n = p.per_pose();
    let (mut c, mut t, mut nc, mut nt) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (q, v) in r.iter().enumerate() {
        match q % n {
            0..=2 => {
                c += v * v;
                nc += 1.0;
            }
            3..=6 => {
                t += v * v;
                nt += 1.0;
            }
            _ => {}
        }
    }
    Residuals {
        cables_m: (c / nc.max(1.0)).sqrt(),
        trackers_m: (t / nt.max(1.0)).sqrt(),
    }
}

/// How far the pendulum hung off plumb over reading `r` (the reflector
/// near `r2`), per metre of rod: the connection point is `(l/g) a` off
/// the reflector's plumb line where the reflector accelerates by `a`
/// sideways (the rod's pull is the only force on it), and `a` is what the
/// trackers' paths' second derivatives say, `ρ̈_j = n_j · a` (the
/// centripetal part, `|v|² / ρ`, is below a nanometre per second² at the
/// speeds a reading allows).
fn tilt_of(
    cfg: &Config,
    trackers: &[Vector3<f64>; 4],
    r: &PoseReading,
    r2: &Vector3<f64>,
) -> Vector3<f64> {
    let mut ntn = nalgebra::Matrix3::zeros();
    let mut ntr = Vector3::zeros();
    for (t, acc) in trackers.iter().zip(r.tracker_accel) {
        let n = (r2 - t).normalize();
        ntn += n * n.transpose();
        ntr += n * acc;
    }
    let a = ntn.try_inverse().map_or(Vector3::zeros(), |m| m * ntr);
    Vector3::new(a.x, a.y, 0.0) / cfg.g
}

/// The reflector fixed by the four trackers alone, m.
fn tracker_fix(cfg: &Config, r: &PoseReading) -> Result<Vector3<f64>, CalibrationError> {
    crate::geometry::range_direct_kinematics(
        &cfg.tracker_vectors(),
        &r.tracker_paths,
        &cfg.start_reflector(),
    )
    .ok_or_else(|| {
        CalibrationError::Measurement("the trackers' readings of a pose have no fix".into())
    })
}

/// Fits the statics of `readings` for the parameters of `groups` from the
/// model `cfg` (module doc), with the swing's `prior` where there is one.
pub fn fit_statics(
    cfg: &Config,
    readings: &[PoseReading],
    groups: Groups,
    prior: Option<&Prior>,
) -> Result<StaticFit, CalibrationError> {
    if readings.is_empty() {
        return Err(CalibrationError::Measurement("no pose was measured".into()));
    }
    let base: [f64; 15] = Param::ALL.map(|p| p.get(cfg));
    let free: Vec<usize> = (0..15).filter(|&i| groups.has(Param::ALL[i])).collect();
    if free.is_empty() {
        return Err(CalibrationError::Fit("no parameter to identify".into()));
    }
    let scales: Vec<f64> = free.iter().map(|&i| Param::ALL[i].scale(cfg)).collect();
    let r2_0 = readings
        .iter()
        .map(|r| tracker_fix(cfg, r))
        .collect::<Result<Vec<_>, _>>()?;
    let trackers = cfg.tracker_vectors();
    let tilt = readings
        .iter()
        .zip(&r2_0)
        .map(|(r, r2)| tilt_of(cfg, &trackers, r, r2))
        .collect();
    let s = cfg.effective_sensors();
    let sig = Sigmas {
        cable: s.cable_sigma_m.max(1e-6),
        tracker: s.tracker_sigma_m.max(5e-7),
        force: cfg.effective_friction().static_n.max(1e-3),
    };
    let prior = prior.map(|pr| {
        let k = pr.rows.len();
        let rows = DMatrix::from_fn(k, 15, |r, c| {
            pr.rows[r]
                .iter()
                .filter(|(p, _)| *p == Param::ALL[c])
                .map(|(_, w)| w)
                .sum()
        });
        let mean = DVector::from_column_slice(&pr.values);
        let linv = pr
            .cov
            .clone()
            .cholesky()
            .and_then(|c| c.l().try_inverse())
            .unwrap_or_else(|| DMatrix::zeros(k, k));
        (rows, mean, linv)
    });
    let n_x = free.len() + 3 * readings.len();
    let mut p = Problem {
        cfg,
        readings,
        trackers,
        base,
        free,
        scales,
        r2_0,
        tilt,
        tilt_l: cfg.l,
        sig,
        forces: groups.masses,
        prior,
        hold_params: true,
        x: Vec::new(),
    };
    // Before: the model's values, the reflectors fitted.
    p.x = vec![0.0; 3 * readings.len()];
    p = minimize(p)?;
    let before = rms(&p);
    // The fit, twice: the second with each sensor's σ from the first.
    p.hold_params = false;
    let mut x = vec![0.0; n_x];
    x[p.free.len()..].copy_from_slice(&p.x);
    p.x = x;
    p = minimize(p)?;
    p.sig = rescaled(&p);
    p.tilt_l = p.theta(&p.x)[12];
    p = minimize(p)?;
    // What the data cannot tell apart keeps the model's values.
    let (condition_number, null, cov) = conditioning(&p);
    let nf = p.free.len();
    let mut step = DVector::from_column_slice(&p.x[..nf]);
    for v in &null {
        step -= v * v.dot(&step);
    }
    p.x[..nf].copy_from_slice(step.as_slice());
    let theta = p.theta(&p.x);
    // The reflectors again, for the parameters as they are now.
    let mut q = Problem {
        base: theta,
        hold_params: true,
        x: p.x[nf..].to_vec(),
        ..p
    };
    q = minimize(q)?;
    let after = rms(&q);
    let r2 = (0..readings.len()).map(|k| q.r2(&q.x, k)).collect();
    let free_params: Vec<Param> = q.free.iter().map(|&i| Param::ALL[i]).collect();
    let unidentifiable = null.iter().map(|v| describe(v, &free_params)).collect();
    Ok(StaticFit {
        theta,
        free: free_params,
        cov,
        r2,
        before,
        after,
        condition_number,
        unidentifiable,
    })
}

/// Each sensor's σ from the fit's residuals.
fn rescaled(p: &Problem<'_>) -> Sigmas {
    let mut r = Vec::new();
    p.raw(&p.x, &mut r);
    let n = p.per_pose();
    let mut acc = [(0.0f64, 0.0f64); 3];
    for (q, v) in r.iter().enumerate() {
        let g = match q % n {
            0..=2 => 0,
            3..=6 => 1,
            _ => 2,
        };
        acc[g].0 += v * v;
        acc[g].1 += 1.0;
    }
    let s = |g: usize, floor: f64| ((acc[g].0 / acc[g].1.max(1.0)).sqrt()).max(floor);
    Sigmas {
        cable: s(0, 1e-7),
        tracker: s(1, 5e-8),
        force: if p.forces { s(2, 1e-4) } else { p.sig.force },
    }
}

/// The parameters' conditioning at the solution: the condition number of
/// the directions seen, the unseen directions (unit vectors in the steps'
/// scaled coordinates) and the covariance of the parameters (their units).
fn conditioning(p: &Problem<'_>) -> (f64, Vec<DVector<f64>>, DMatrix<f64>) {
    let j = p.jacobian(&p.x);
    let nf = p.free.len();
    let jt = j.columns(0, nf).into_owned();
    let jr = j.columns(nf, j.ncols() - nf).into_owned();
    let ntt = jt.transpose() * &jt;
    let ntr = jt.transpose() * &jr;
    let nrr = jr.transpose() * &jr;
    let reduced = match nrr.clone().cholesky() {
        Some(c) => &ntt - &ntr * c.solve(&ntr.transpose()),
        None => ntt,
    };
    // To unit diagonal, then decomposed.
    let d: DVector<f64> = reduced.diagonal().map(|v| v.max(1e-300).sqrt());
    let unit = DMatrix::from_fn(nf, nf, |a, b| reduced[(a, b)] / (d[a] * d[b]));
    let eig = unit.symmetric_eigen();
    let top = eig.eigenvalues.max();
    let mut null = Vec::new();
    let mut seen_min = f64::INFINITY;
    let mut pinv = DMatrix::zeros(nf, nf);
    for k in 0..nf {
        let lambda = eig.eigenvalues[k];
        let v = eig.eigenvectors.column(k).into_owned();
        if lambda <= NULL_RATIO * top {
            // Back to the steps' coordinates, unit length.
            let u = v.component_div(&d);
            null.push(u.normalize());
        } else {
            seen_min = seen_min.min(lambda);
            pinv += &v * v.transpose() / lambda;
        }
    }
    // Orthonormal (Gram-Schmidt) in the steps' coordinates.
    let mut basis: Vec<DVector<f64>> = Vec::new();
    for mut u in null {
        for b in &basis {
            u -= b * b.dot(&u);
        }
        if u.norm() > 1e-9 {
            basis.push(u.normalize());
        }
    }
    let cond = (top / seen_min).sqrt();
    let cov = DMatrix::from_fn(nf, nf, |a, b| {
        pinv[(a, b)] / (d[a] * d[b]) * p.scales[a] * p.scales[b]
    });
    (cond, basis, cov)
}

/// A direction the data do not see, by name: `pulleys[0][2] + l + ...`
/// (coefficients of one sign and size dropped).
fn describe(v: &DVector<f64>, free: &[Param]) -> String {
    let big = v.amax();
    let mut terms: Vec<(f64, String)> = v
        .iter()
        .zip(free)
        .filter(|(c, _)| c.abs() > 0.2 * big)
        .map(|(c, p)| (c / big, p.name()))
        .collect();
    terms.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    let lead = terms.first().map_or(1.0, |t| t.0.signum());
    let mut s = String::new();
    for (k, (c, name)) in terms.iter().enumerate() {
        let c = c * lead;
        let sign = if c < 0.0 {
            "- "
        } else if k > 0 {
            "+ "
        } else {
            ""
        };
        let size = if (c.abs() - 1.0).abs() < 0.05 {
            String::new()
        } else {
            format!("{:.2} ", c.abs())
        };
        if k > 0 {
            s.push(' ');
        }
        s.push_str(&format!("{sign}{size}{name}"));
    }
    format!("{s}: moved together they fit the data equally well (left as the model has them along this combination)")
}
