//! State estimation: the connection point `r1`, the reflector centre `r2`,
//! their velocities and the pendulum angles and rates, from the cable lengths
//! and the laser trackers' path lengths (the paper's section 3.3, "Measuring
//! angles": "the direct kinematics are realized by an Extended Kalman
//! Filter").
//!
//! ## Blocks
//!
//! | type | input | state | output |
//! | --- | --- | --- | --- |
//! | [`CableEkf`] | 3 cable lengths, acceleration hint | `[r1, ṙ1]`, 6×6 `P` | `r1`, `ṙ1` |
//! | [`TrackerEkf`] | 4 tracker paths, predicted `r̈2` | `[r2, ṙ2]`, 6×6 `P` | `r2`, `ṙ2` |
//! | [`pendulum_state`] | `r1`, `ṙ1`, `r2`, `ṙ2` | none | θ, φ, θ̇, φ̇ (eq. 11) |
//! | [`StateEstimator`] | [`Measurement`], hint, `dt` | both filters | [`Estimate`] |
//!
//! Each tick the facade predicts both filters over `dt` (the connection
//! point with the caller's acceleration hint, e.g. the controller's commanded
//! acceleration; the reflector with the pendulum model's acceleration
//! [`pendulum_reflector_acceleration`], which needs no extra state), updates
//! them with the measurement and evaluates the observer. The first
//! measurement after `new`/`reset` instead runs Gauss-Newton direct
//! kinematics (the cable robot's [`CableGeometry::direct_kinematics`], the
//! trackers' [`range_direct_kinematics`]) so the filters start converged.
//! The paper's high-pass filter on the angles belongs to its "dynamics of
//! the pendulum" block on the controller side, not here.
//!
//! ## Why two 6-state EKFs, and what else was considered
//!
//! The paper does exactly this: one direct kinematics per sensor, each an
//! EKF. The range equations are nonlinear but, at µm errors and metre
//! ranges, the EKF's linearisation error (~`|δp|²/range` ≈ 1e-10 m) is far
//! below the noise, so a UKF (13 sigma points per filter) would cost more for
//! nothing. The alternatives:
//!
//! - Gauss-Newton direct kinematics every tick with finite differences: no
//!   filtering, so the raw fix noise (17.5 µm RMS for `r1`, 9.6 µm for `r2`
//!   on the built-in robot) and differenced velocities of σ√2/dt ≈ 10 mm/s
//!   per axis: rates of ~50 mrad/s of noise, unusable for the damping.
//! - One joint 10-state EKF on the pendulum model (`[r1, θ, φ, ṙ1, θ̇, φ̇]`,
//!   all seven ranges): the rod constraint would let the accurate trackers
//!   sharpen `r1` too, so better in theory, but a 10×10 covariance costs
//!   about 5× per tick, and the estimate would then rest on the model masses
//!   and rod length that the robustness experiments vary on purpose.
//! - Constant-acceleration (9-state) filters: not needed, since the hint
//!   gives `r̈1` and the pendulum model gives `r̈2`; they would cost ~2× and
//!   lag less only where those are wrong.
//! - A fixed-gain (steady-state, α-β) filter: cheapest, but its gain
//!   depends on the pose through the cable and tracker geometry.
//!
//! ## Tuning ([`EstimatorParams`])
//!
//! The measurement variances are the sensor σ's (`sensors` profile: 10 µm
//! per cable, 5 µm per tracker), floored at `sigma_floor` = 1 nm so the
//! `ideal` profile (σ = 0) stays well posed. The process noise is not a
//! sensor property but the size of what the prediction model misses: for
//! `r1` the error of the hint (rod reaction on m1, force lag, friction: up to
//! a few 0.1 m/s² in the `fast` move), for `r2` the pendulum model's error.
//! The defaults `q1` = 1e-3 m²/s³ and `q2` = 1e-5 m²/s³ give, at 1 kHz on the
//! built-in robot at its start pose, filter bandwidths `(q λ / σ² dt)^¼` of
//! 310-330 rad/s for `r1` and 110-160 rad/s for `r2` (λ: eigenvalues of
//! `Σ n_j n_jᵀ`, 0.89/0.89/1.23 for the cables, 1.80/1.80/0.39 for the
//! trackers, whose z is least well seen). What that buys (discrete
//! steady state, true error with the filter's gain at rest, checked by the
//! tests):
//!
//! | quantity | raw fix | filtered |
//! | --- | --- | --- |
//! | `r1` RMS (3-D) | 17.5 µm | 9.4 µm |
//! | `r2` RMS (3-D) | 9.6 µm | 3.4 µm |
//! | θ, φ σ each | | 19.5 µrad |
//! | θ̇, φ̇ σ each | | 3.6 mrad/s |
//! | lag per m/s² of unmodelled acceleration (x) | | `r1` 8.6 µm, `r2` 33 µm |
//!
//! A constant velocity gives no lag at all (the model is exact for it). With
//! an exact hint `q1` = 1e-4 would give 7.3 µm and 1.5 mrad/s instead, but
//! 30 µm of lag per m/s² of hint error; 1e-3 was chosen to be robust to a
//! poor or absent hint: in a simulated `fast` move (0.4 m in 2 s, pivot
//! prescribed, pendulum swinging freely) setting the hint to zero costs
//! 0.15 µm RMS in `r1` with 1e-3 (9.54 → 9.69 µm) and 2.3 µm with 1e-4.
//! Without the pendulum prediction the reflector, swinging, would lag by
//! 23 µm RMS (74 µrad in θ) in that move with `q2` = 1e-5, and still by
//! 6.5 µm (21 µrad) with `q2` = 1e-4; with it (and the exact hint) by
//! 0.07 µm.
//!
//! ## Cost
//!
//! Static sizes only, no allocation. The `N` range rows are reduced,
//! losslessly, to one 3-D position fix, so each update is 3×3 algebra (five
//! products, two symmetric inverses); `P` is kept as three 3×3 blocks. The
//! covariance update is the Joseph form's value for the optimal gain,
//! written so that no large terms cancel and `P` stays exactly symmetric
//! (see [`RangeEkf`]); the literal Joseph congruence, even block-wise, needs
//! nine more 3×3 products and doubles the cost of a filter update (+20 % on
//! the whole step) for no change in the result here: a test checks the
//! filter against a literal `N`-row, 6×6 Joseph-form EKF.
//!
//! At rest, and moving slowly, the covariance does not change from one
//! period to the next: the gain is the Kalman filter's steady state. Once
//! a full update with every range finds the covariance where the last one
//! left it (one prediction apart, to [`STEADY_TOLERANCE`]), its gain is
//! kept on the ranges' residuals directly ([`RangeEkf::update_steady`]:
//! `6N` products instead of the reduction, two inverses and five 3×3
//! products) and the covariance stays that update's posterior, for up to
//! [`STEADY_PERIODS`] periods while the point stays within
//! [`STEADY_MOVE_M`] of where it was made; any period with a range
//! missing or refused, without readings, or after an error runs the full
//! update, which makes it again once converged. It differs from the full
//! update's estimate by a thousandth of the filter's σ at most (a test
//! runs both side by side); in a move the point leaves the 0.1 mm within a
//! period or two and the full update runs. The predicted ranges are made
//! once a period for the health screen, a returning tracker's reference
//! and the update ([`RangeEkf::lines`]). Measured with callgrind on the
//! throughput experiment's run (60 s, the headline move then a hold):
//! ~2,550 instructions per [`StateEstimator::update`] against ~3,800
//! before the steady-state gain (~2,320 on `tick_blocks` since the
//! observer's angles are a series, [`pendulum_state`]); see
//! `benches/estimator.rs` for the time.

use nalgebra::Vector3;

use crate::geometry::CableGeometry;
use crate::sensors::{Measurement, Validity};

/// Smallest determinant of `M = Σ n_j n_jᵀ` (the Gram matrix of the unit
/// range directions) for which a filter accepts a fix: below it the anchors
/// are (nearly) coplanar with the point and one direction is unobserved.
pub const MIN_FIX_DET: f64 = 1e-9;

mod blind;
mod error;
pub mod fidelity;
mod health;
mod params;
mod pendulum;
mod range;

use blind::Plumb;
pub use blind::{PLUMB_WINDOWS, PLUMB_WINDOW_S, REJOIN_PERIODS};
pub use error::EstimatorError;
pub use fidelity::{ModelFidelity, ModelResidual, Reading};
use health::screen_along;
pub use health::{
    screen, stuck, SensorHealth, SensorState, OUTLIER_FLOOR_M, OUTLIER_NIS, STUCK_MOTION_M,
    STUCK_PERIODS,
};
pub use params::EstimatorParams;
pub use pendulum::{pendulum_reflector_acceleration, pendulum_state, PendulumState};
pub use range::{
    range_direct_kinematics, CableEkf, RangeEkf, RangeLines, Steady, TrackerEkf, STEADY_MOVE_M,
    STEADY_PERIODS, STEADY_TOLERANCE,
};

/// Everything the controller needs from the sensors, one control period
/// (plain data of the models' layer, where the simulated plant sensed
/// exactly hands one out: [`crate::sim::SimPlant::exact_estimate`]).
pub use crate::plant::Estimate;

/// The estimator block: a [`CableEkf`] for `r1`, a [`TrackerEkf`] for `r2`
/// and the pendulum observer ([`pendulum_state`]).
///
/// Inputs per period: [`Measurement`], the acceleration hint for `r1`, `dt`.
/// State: both filters, the initial guesses. Output: [`Estimate`].
#[derive(Debug, Clone)]
pub struct StateEstimator {
    params: EstimatorParams,
    geometry: CableGeometry,
    cable: CableEkf,
    tracker: TrackerEkf,
    guess_r1: Vector3<f64>,
    guess_r2: Vector3<f64>,
    last: Option<Estimate>,
    health: SensorHealth,
    /// The bookkeeping a period changes on its way ([`Ledger`]).
    ledger: Ledger,
    /// Each tracker's path-length reference: subtracted from its readings,
    /// set when its beam returns (an interferometer counts from wherever
    /// it re-acquires the reflector).
    tracker_offset: [f64; 4],
    /// Each tracker had its beam last period.
    tracker_had_beam: [bool; 4],
    /// The last readings (how many periods each has not changed is in the
    /// [`Ledger`]).
    last_readings: Option<Measurement>,
    /// Consecutive periods with neither a cable nor a tracker fix.
    blind_periods: u32,
    /// What the filters' updates have told of their steady states: a cache
    /// of their gains ([`RangeEkf::update_steady`]), started again after
    /// a period that fails.
    steady_c: Steady<3>,
    steady_t: Steady<4>,
}

/// The estimator's bookkeeping that a period changes before it has
/// succeeded (the returning trackers' references, the blind ones' window,
/// the readings' repeat counts and the stuck ones, the reflector's
/// acceleration): kept by [`StateEstimator::update`] and put back where the
/// period fails, so that a failing period changes nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ledger {
    /// The reflector's velocity of the last period with a tracker fix, and
    /// its acceleration low-passed over [`ACCEL_TAU_S`].
    reflector_accel: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Periods each returning tracker still averages its reference.
    rejoin_left: [u32; 4],
    /// Trackers referenced to the prediction alone (more than one beam was
    /// lost), refined by the pendulum's physics ([`Plumb`]).
    blind: [bool; 4],
    /// The window over which blind references are being refined.
    plumb: Plumb,
    /// For how many periods each reading has not changed.
    repeats_c: [u32; 3],
    repeats_t: [u32; 4],
    /// Readings refused as stuck, until they change.
    stuck_c: [bool; 3],
    stuck_t: [bool; 4],
}

/// Periods the estimator rides on its prediction with neither three
/// encoders nor three trackers (lost frames, or sensors lost on both sides)
/// before it gives up ([`EstimatorError::TooFewSensors`]; the server then
/// holds the robot in `fault`).
pub const BLIND_LIMIT_PERIODS: u32 = 200;

/// Time constant of the reflector acceleration a missing encoder's
/// stand-in is made from, s.
pub const ACCEL_TAU_S: f64 = 0.02;

/// σ of that stand-in for the connection point, m.
pub const ROD_FIX_SIGMA_M: f64 = 1e-3;

impl StateEstimator {
    /// An estimator for `params`; `r1`, `r2` are the initial guesses for the
    /// direct kinematics run on the first measurement (they pick, among
    /// others, the side of the tracker plane the reflector is on).
    pub fn new(
        params: EstimatorParams,
        r1: Vector3<f64>,
        r2: Vector3<f64>,
    ) -> Result<Self, EstimatorError> {
        params.validate()?;
        let sc = params.sigma_cable.max(params.sigma_floor);
        let st = params.sigma_tracker.max(params.sigma_floor);
        Ok(Self {
            params,
            geometry: CableGeometry::new(params.pulleys),
            cable: CableEkf::new(params.pulleys, sc, params.accel_psd_connection),
            tracker: TrackerEkf::new(params.trackers, st, params.accel_psd_reflector),
            guess_r1: r1,
            guess_r2: r2,
            last: None,
            health: SensorHealth::ALL_OK,
            ledger: Ledger {
                reflector_accel: None,
                rejoin_left: [0; 4],
                blind: [false; 4],
                plumb: Plumb::default(),
                repeats_c: [0; 3],
                repeats_t: [0; 4],
                stuck_c: [false; 3],
                stuck_t: [false; 4],
            },
            tracker_offset: [0.0; 4],
            tracker_had_beam: [true; 4],
            last_readings: None,
            blind_periods: 0,
            steady_c: Steady::NONE,
            steady_t: Steady::NONE,
        })
    }

    /// Forgets the filters' state: the next [`StateEstimator::update`]
    /// re-initialises from its measurement, with `r1`, `r2` as guesses.
    pub fn reset(&mut self, r1: Vector3<f64>, r2: Vector3<f64>) {
        self.guess_r1 = r1;
        self.guess_r2 = r2;
        self.last = None;
    }

    /// Takes over `from`'s state, an estimator of the same cell on another
    /// model (a calibration's geometry given to the loop at rest): the
    /// filters, their steady states' caches forgotten, and the sensors'
    /// bookkeeping (the trackers' references, the blind and stuck
    /// readings, the last readings) carry on, so the next period is an
    /// ordinary update, not a first fix that needs every sensor's reading.
    /// The reflector is the trackers', which the model's pulleys and zeros
    /// do not change; the connection point is moved to where this model
    /// puts the encoders' ranges `from`'s estimate predicts (the raw
    /// readings, its zeros added back). Where `from` has no fix yet, or
    /// this model's direct kinematics fails there, it is refused and this
    /// estimator is unchanged (it then starts from its next measurement).
    pub fn carry_over(&mut self, from: &StateEstimator) -> Result<(), EstimatorError> {
        let Some(last) = from.last else {
            return Err(EstimatorError::Degenerate(
                "nothing to carry over: no fix yet",
            ));
        };
        let was = from.cable.position();
        let raw = from.geometry.cable_lengths(&was) + Vector3::from(from.params.cable_offsets);
        let zeroed = raw - Vector3::from(self.params.cable_offsets);
        let r1 =
            self.geometry
                .direct_kinematics(&zeroed, &was)
                .ok_or(EstimatorError::Degenerate(
                    "the encoders' ranges give no connection point on the new model",
                ))?;
        let shift = r1 - was;
        self.cable = from.cable.moved(self.params.pulleys, r1);
        self.tracker = from
            .tracker
            .moved(self.params.trackers, from.tracker.position());
        self.guess_r1 = r1;
        self.guess_r2 = from.tracker.position();
        self.last = Some(Estimate {
            connection_point: last.connection_point + shift,
            ..last
        });
        self.health = from.health;
        self.ledger = from.ledger;
        self.tracker_offset = from.tracker_offset;
        self.tracker_had_beam = from.tracker_had_beam;
        self.last_readings = from.last_readings;
        self.blind_periods = from.blind_periods;
        (self.steady_c, self.steady_t) = (Steady::NONE, Steady::NONE);
        Ok(())
    }

    /// One control period: predict both filters over `dt` and update them
    /// with `m`. `acc_hint` is the caller's best prediction of `r̈1` over the
    /// period (e.g. the controller's commanded acceleration), zero if none.
    /// With the one-period measurement delay of the `sensors` profile the
    /// period in question is the one between the two measurement instants,
    /// so pass the command that acted then (the previous tick's).
    /// The first call after [`StateEstimator::new`] or
    /// [`StateEstimator::reset`] instead solves the direct kinematics of `m`
    /// and starts both filters there at rest.
    ///
    /// A non-finite measurement, hint or `dt` is refused and the state is
    /// left untouched, as on every error.
    pub fn update(
        &mut self,
        m: &Measurement,
        acc_hint: &Vector3<f64>,
        dt: f64,
    ) -> Result<Estimate, EstimatorError> {
        let before = self.ledger;
        let r = self.update_filters(m, acc_hint, dt);
        if r.is_err() {
            // The filters are as they were (worked on as copies), and so is
            // the bookkeeping the period changed on its way; what their
            // updates told of their steady states is forgotten with it.
            self.ledger = before;
            (self.steady_c, self.steady_t) = (Steady::NONE, Steady::NONE);
        }
        r
    }

    /// [`StateEstimator::update`], but for the steady states' cache.
    fn update_filters(
        &mut self,
        m: &Measurement,
        acc_hint: &Vector3<f64>,
        dt: f64,
    ) -> Result<Estimate, EstimatorError> {
        check_measurement(m)?;
        check_step(acc_hint, dt)?;
        // The encoders count from their zeros: the lengths the geometry has.
        let zeroed;
        let m = if self.params.cable_offsets == [0.0; 3] {
            m
        } else {
            zeroed = Measurement {
                cable_lengths: m.cable_lengths - Vector3::from(self.params.cable_offsets),
                ..*m
            };
            &zeroed
        };
        let mut health = SensorHealth::ALL_OK;
        let mut offsets = self.tracker_offset;
        let mut blind = 0;
        // Worked on as copies, put back once the period has succeeded.
        let mut cable = self.cable;
        let mut tracker = self.tracker;
        if self.last.is_none() {
            if !m.valid.all() {
                return Err(EstimatorError::Degenerate(
                    "the first fix needs every sensor's reading",
                ));
            }
            (cable, tracker) = self.initial_fix(m)?;
            (self.steady_c, self.steady_t) = (Steady::NONE, Steady::NONE);
        } else {
            let a2 = if self.params.pendulum_prediction {
                pendulum_reflector_acceleration(
                    &cable.position(),
                    &cable.velocity(),
                    &tracker.position(),
                    &tracker.velocity(),
                    acc_hint,
                    self.params.gravity,
                )
            } else {
                *acc_hint
            };
            // Both checked above (a2 is finite for a finite state and hint).
            cable.predict_checked(acc_hint, dt);
            tracker.predict_checked(&a2, dt);
            self.steady_c.predicted(dt);
            self.steady_t.predicted(dt);
            let lengths: [f64; 3] = m.cable_lengths.into();
            // An interferometer whose beam returns counts from wherever it
            // re-acquired the reflector: it is re-referenced (`rejoin`).
            let mut paths = m.tracker_paths;
            // The predicted ranges and directions, made once for the
            // references, the screen and the update of this period.
            let (lines_c, lines_t) = (cable.lines(), tracker.lines());
            let mut rejoining = [false; 4];
            if self.params.rereference_trackers {
                rejoining = self.rejoin(
                    &tracker,
                    &lines_t.len,
                    &cable,
                    m,
                    dt,
                    &mut offsets,
                    &mut paths,
                );
            }
            let (repeats_c, repeats_t) = self.count_repeats(m);
            stuck(&cable, &repeats_c, dt, &mut self.ledger.stuck_c);
            stuck(&tracker, &repeats_t, dt, &mut self.ledger.stuck_t);
            let (cables, used_c) = screen_along(
                &cable,
                &lines_c.len,
                &lengths,
                m.valid.cables,
                &self.ledger.stuck_c,
                SensorState::Missing,
            );
            let (mut trackers, mut used_t) = screen_along(
                &tracker,
                &lines_t.len,
                &paths,
                m.valid.trackers,
                &self.ledger.stuck_t,
                SensorState::NoBeam,
            );
            for j in (0..4).filter(|&j| rejoining[j]) {
                trackers[j] = SensorState::Rejoining;
                used_t[j] = false;
            }
            let steady_c = &mut self.steady_c;
            if !(used_c.iter().all(|&u| u)
                && cable.update_steady(&lengths, &lines_c, steady_c).is_some())
            {
                cable.update_rows_along(&lengths, &used_c, &lines_c, Some(steady_c))?;
            }
            let n_t = used_t.iter().filter(|&&u| u).count();
            let n_c = used_c.iter().filter(|&&u| u).count();
            blind = if n_c < 3 && n_t < 3 {
                self.blind_periods + 1
            } else {
                0
            };
            if blind > BLIND_LIMIT_PERIODS {
                return Err(EstimatorError::TooFewSensors {
                    periods: blind,
                    what: "fewer than three encoders and fewer than three laser trackers: \
                           the connection point and the reflector are not observable",
                });
            }
            if n_t >= 3 {
                let steady_t = &mut self.steady_t;
                if !(used_t.iter().all(|&u| u)
                    && tracker.update_steady(&paths, &lines_t, steady_t).is_some())
                {
                    tracker.update_rows_along(&paths, &used_t, &lines_t, Some(steady_t))?;
                }
                self.track_reflector_acceleration(&tracker.velocity(), dt);
                if used_c.iter().filter(|&&u| u).count() < 3 {
                    self.connection_point_from_rod(&mut cable, &used_c, &tracker.position())?;
                }
            } else {
                // Fewer than three trackers cannot fix the reflector (those
                // left are set aside): it stays on the rod's sphere about
                // the connection point, the pendulum model's prediction
                // moving it across.
                tracker.hold_on_rod(&cable.position(), &cable.velocity(), self.params.rod_length);
            }
            health = SensorHealth {
                trackers,
                encoders: cables,
                degraded: !(used_c.iter().all(|&u| u) && used_t.iter().all(|&u| u)),
            };
        }
        let (r1, v1, r2, v2) = (
            cable.position(),
            cable.velocity(),
            tracker.position(),
            tracker.velocity(),
        );
        let pend = pendulum_state(&r1, &v1, &r2, &v2)?;
        let est = Estimate {
            connection_point: r1,
            connection_point_velocity: v1,
            reflector: r2,
            reflector_velocity: v2,
            theta: pend.theta,
            phi: pend.phi,
            theta_dot: pend.theta_dot,
            phi_dot: pend.phi_dot,
        };
        self.cable = cable;
        self.tracker = tracker;
        self.last = Some(est);
        self.health = health;
        self.tracker_offset = offsets;
        self.blind_periods = blind;
        // A period without any reading is a frame lost on the link, not
        // every beam broken at once: the counts are intact.
        if m.valid != Validity::NONE {
            self.tracker_had_beam = m.valid.trackers;
        }
        self.last_readings = Some(*m);
        Ok(est)
    }

    /// Updates and returns for how many periods each reading has repeated
    /// itself bit for bit.
    fn count_repeats(&mut self, m: &Measurement) -> ([u32; 3], [u32; 4]) {
        if let Some(prev) = self.last_readings {
            for j in 0..3 {
                let same = m.valid.cables[j]
                    && prev.valid.cables[j]
                    && m.cable_lengths[j].to_bits() == prev.cable_lengths[j].to_bits();
                self.ledger.repeats_c[j] = if same {
                    self.ledger.repeats_c[j] + 1
                } else {
                    0
                };
            }
            for j in 0..4 {
                let same = m.valid.trackers[j]
                    && prev.valid.trackers[j]
                    && m.tracker_paths[j].to_bits() == prev.tracker_paths[j].to_bits();
                self.ledger.repeats_t[j] = if same {
                    self.ledger.repeats_t[j] + 1
                } else {
                    0
                };
            }
        }
        (self.ledger.repeats_c, self.ledger.repeats_t)
    }

    /// Low-passes the reflector's acceleration from its filter's velocity.
    fn track_reflector_acceleration(&mut self, v2: &Vector3<f64>, dt: f64) {
        self.ledger.reflector_accel = Some(match self.ledger.reflector_accel {
            None => (*v2, Vector3::zeros()),
            Some((last, a)) => {
                let raw = (v2 - last) * (1.0 / dt);
                (*v2, a + (raw - a) * (dt / ACCEL_TAU_S).min(1.0))
            }
        });
    }

    /// With an encoder missing or refused, the connection point is not
    /// fixed across the two cables left. The rod supplies it: the rod pulls
    /// the reflector along itself only, so `m2 r̈2 = m2 g − T e` and the rod
    /// direction is `e = (g − r̈2)/|g − r̈2|`, from the reflector the
    /// trackers see; the connection point is `r2 − l e`, used along the
    /// direction the cables left leave open (σ [`ROD_FIX_SIGMA_M`]).
    fn connection_point_from_rod(
        &self,
        cable: &mut CableEkf,
        used: &[bool; 3],
        r2: &Vector3<f64>,
    ) -> Result<(), EstimatorError> {
        let Some((_, a2)) = self.ledger.reflector_accel else {
            return Ok(());
        };
        let g = Vector3::new(0.0, 0.0, -self.params.gravity);
        let e = (g - a2).normalize();
        let r1 = r2 - e * self.params.rod_length;
        let here = cable.position();
        // The unit directions of the cables left (no allocation: the loop
        // thread runs this).
        let mut dirs = [Vector3::zeros(); 3];
        let mut n = 0;
        for j in (0..3).filter(|&j| used[j]) {
            dirs[n] = (self.params.pulleys[j] - here).normalize();
            n += 1;
        }
        let mut open = [Vector3::x(), Vector3::y(), Vector3::z()];
        let k = match n {
            2 => {
                open[0] = dirs[0].cross(&dirs[1]).normalize();
                1
            }
            1 => {
                let t = dirs[0].cross(&Vector3::z()).normalize();
                open[0] = t;
                open[1] = dirs[0].cross(&t).normalize();
                2
            }
            _ => 3,
        };
        for u in &open[..k] {
            if u.iter().all(|x| x.is_finite()) {
                cable.update_along(u, u.dot(&r1), ROD_FIX_SIGMA_M * ROD_FIX_SIGMA_M)?;
            }
        }
        Ok(())
    }

    /// Which sensors the last estimate rests on.
    pub fn health(&self) -> SensorHealth {
        self.health
    }

    /// Direct kinematics of both sensors from the guesses; both filters
    /// started there at rest. Does not modify `self`.
    fn initial_fix(&self, m: &Measurement) -> Result<(CableEkf, TrackerEkf), EstimatorError> {
        let g1 = self.guess_r1;
        let g2 = self.guess_r2;
        let fail = |sensor, g: Vector3<f64>, why: String| EstimatorError::DirectKinematics {
            sensor,
            guess: [g.x, g.y, g.z],
            why,
        };
        let r1 = self
            .geometry
            .direct_kinematics(&m.cable_lengths, &g1)
            .ok_or_else(|| fail("cable robot", g1, "Gauss-Newton did not converge".into()))?;
        // The trackers' ranges have mirror solutions. From the guess, and
        // where that finds none a rod's length from the encoders' fix (a
        // restart away from the middle, a recover at a calibration's pose,
        // found the mirror), from the reflector plumb below that fix: the
        // rod hangs within a few centimetres of it at rest. The guess's
        // failure is the one told where both fail.
        let rod = |r2: &Vector3<f64>| {
            let len = (r2 - r1).norm();
            ((len - self.params.rod_length).abs() <= self.params.rod_length_tolerance)
                .then_some(*r2)
                .ok_or(len)
        };
        let from = |g: &Vector3<f64>| {
            range_direct_kinematics(&self.params.trackers, &m.tracker_paths, g)
                .ok_or_else(|| fail("laser trackers", *g, "Gauss-Newton did not converge".into()))
                .and_then(|r2| {
                    rod(&r2).map_err(|len| {
                        fail(
                            "laser trackers",
                            *g,
                            format!(
                                "|r2 - r1| = {len:.4} m at r1 = {:?}, r2 = {:?}, rod length is {} m",
                                [r1.x, r1.y, r1.z],
                                [r2.x, r2.y, r2.z],
                                self.params.rod_length
                            ),
                        )
                    })
                })
        };
        let plumb = r1 - Vector3::new(0.0, 0.0, self.params.rod_length);
        let r2 = from(&g2).or_else(|e| from(&plumb).map_err(|_| e))?;
        let mut cable = self.cable;
        let mut tracker = self.tracker;
        let sv = self.params.initial_velocity_sigma;
        cable.initialize(&r1, &Vector3::zeros(), sv)?;
        tracker.initialize(&r2, &Vector3::zeros(), sv)?;
        Ok((cable, tracker))
    }

    /// The last estimate, `None` before the first fix (or after a reset).
    pub fn last(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    /// The connection point filter.
    pub fn cable_filter(&self) -> &CableEkf {
        &self.cable
    }

    /// The reflector filter.
    pub fn tracker_filter(&self) -> &TrackerEkf {
        &self.tracker
    }

    /// The parameters in use.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }
}

fn check_measurement(m: &Measurement) -> Result<(), EstimatorError> {
    if let Some((index, &value)) = m
        .cable_lengths
        .iter()
        .zip(m.valid.cables)
        .enumerate()
        .find(|(_, (v, ok))| *ok && !v.is_finite())
        .map(|(i, (v, _))| (i, v))
    {
        return Err(EstimatorError::NonFiniteMeasurement {
            which: "cable length",
            index,
            value,
        });
    }
    if let Some((index, &value)) = m
        .tracker_paths
        .iter()
        .zip(m.valid.trackers)
        .enumerate()
        .find(|(_, (v, ok))| *ok && !v.is_finite())
        .map(|(i, (v, _))| (i, v))
    {
        return Err(EstimatorError::NonFiniteMeasurement {
            which: "tracker path",
            index,
            value,
        });
    }
    Ok(())
}

fn check_step(acc: &Vector3<f64>, dt: f64) -> Result<(), EstimatorError> {
    if !acc.iter().all(|v| v.is_finite()) {
        return Err(EstimatorError::NonFiniteAcceleration([acc.x, acc.y, acc.z]));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(EstimatorError::InvalidTimeStep(dt));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
