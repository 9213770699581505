//! A whole calibration on the simulated plant, in simulated time: the
//! driver `cabletwin calibrate` and the `calibration` experiment use. The
//! closed loop is the config's (the plant its `[plant]` table, the
//! controller and the estimator its model); the goal of the session runs on
//! the stage engine as the server runs it, the session measuring at each
//! pose, then the fits.

use super::session::{Session, POSE_TIMEOUT_S};
use super::still::RawSample;
use super::{CalibrationError, CalibrationResult, Request};
use crate::closed_loop::ClosedLoop;
use crate::config::Config;
use crate::planning::stages::{Answer, Input, Outcome, Step, Task};

/// How long the robot holds at its start before the calibration begins
/// (the estimator settles), s.
pub const HOLD_BEFORE_S: f64 = 1.0;

/// Calibrates the model of `cfg` against its simulated plant as `req`
/// asks. `Err` for a request that cannot be done (naming its field), for a
/// calibration aborted (a pose never still, the loop failed) and for a fit
/// that did not converge.
pub fn calibrate(cfg: &Config, req: &Request) -> Result<CalibrationResult, CalibrationError> {
    let session = measure(cfg, req)?;
    session.solve(&session.measured()?)
}

/// The measuring part of [`calibrate`]: the session once every pose and
/// the swing are measured.
pub fn measure(cfg: &Config, req: &Request) -> Result<Session, CalibrationError> {
    measure_with(cfg, req, true)
}

/// [`measure`], the swings free (the damping off) where `free`, or with the
/// damping on as a driver that does not switch the gains records them.
pub(crate) fn measure_with(
    cfg: &Config,
    req: &Request,
    free: bool,
) -> Result<Session, CalibrationError> {
    let gains = cfg.start_gains();
    let mut session = Session::new(cfg, &gains, req)?;
    let mut cl = ClosedLoop::new(cfg)
        .map_err(|e| CalibrationError::Measurement(format!("the controller: {e}")))?;
    let failed = |e: crate::closed_loop::LoopError| {
        CalibrationError::Measurement(format!("the closed loop failed: {e}"))
    };
    cl.run_until(HOLD_BEFORE_S, |_| {}).map_err(failed)?;
    let from = cl.controller.reference_now().pos;
    let mut run = session.goal_run(from, cl.plant.payloads())?;
    let mut last: Option<(Input, RawSample)> = None;
    release(&mut session, &mut cl, free);
    poses_gains(&mut session, &mut cl);
    loop {
        let mut answer = None;
        let mut unlabelled = last.map(|(_, raw)| raw);
        loop {
            let input = match last {
                Some((i, _)) => Input {
                    moving: cl.controller.is_moving(),
                    answer: answer.take(),
                    ..i
                },
                None => Input {
                    now: cl.plant.pose().time,
                    reflector: cl.controller.reference_now().pos,
                    swing: 0.0,
                    moving: cl.controller.is_moving(),
                    answer: None,
                },
            };
            match run.tick(&input) {
                Step::Wait => {
                    // The period's sample, with the stage and phase the
                    // engine has after it.
                    if let Some(raw) = unlabelled.take() {
                        if let Some(a) = session.sample(&raw, run.stage(), run.phase()) {
                            release(&mut session, &mut cl, free);
                            // The swings' rod, then the geometry the
                            // readings so far show (with that rod).
                            let rod = session.loop_rod();
                            let next = session
                                .loop_geometry()
                                .or_else(|| rod.map(|l| Config { l, ..cfg.clone() }));
                            if let Some(m) = next {
                                remodel(&m, &session, &mut cl)?;
                            }
                            answer = Some(a);
                            continue;
                        }
                    }
                    break;
                }
                Step::Follow(path) => {
                    let r = cl.controller.shape(path);
                    cl.controller.start_motion(r);
                }
                Step::Ask(Task::Measure) | Step::Settled | Step::Acted(_) => {}
                Step::Ask(Task::Gripper { .. }) => {
                    answer = Some(Answer::Gripper(Err(crate::payload::ActionError::NoGripper)));
                }
                Step::Halt => cl.controller.brake(cfg.limits.a_max),
                Step::Done(Outcome::Succeeded) => return Ok(session),
                Step::Done(Outcome::Canceled) => {
                    return Err(CalibrationError::Measurement("canceled".into()))
                }
                Step::Done(Outcome::Aborted { stage, reason }) => {
                    return Err(CalibrationError::Measurement(format!(
                        "{}: {}",
                        session.stage_name(stage),
                        aborted_why(reason)
                    )))
                }
            }
        }
        poses_gains(&mut session, &mut cl);
        let m = cl.plant.measure();
        let (t, out) = cl.step_with_output().map_err(|e| {
            let at = match run.stage() {
                Some(k) => format!("on the way to {}", session.stage_name(k)),
                None => "before the first stage".into(),
            };
            CalibrationError::Measurement(format!("{at}: the closed loop failed: {e}"))
        })?;
        let e = out.estimate;
        last = Some((
            Input {
                now: t.time,
                reflector: e.reflector,
                swing: e.theta.hypot(e.phi),
                moving: cl.controller.is_moving(),
                answer: None,
            },
            RawSample {
                time: t.time,
                readings_time: t.time,
                m,
                forces: out.forces.into(),
            },
        ));
    }
}

/// Before an excitation (where [`Session::wants_controller`]): the
/// controller switched to the free swing's gains (the damping off), then
/// copied for the swing's replay.
fn release(session: &mut Session, cl: &mut ClosedLoop, free: bool) {
    if !session.wants_controller() {
        return;
    }
    if free && cl.controller.set_gains(session.swing_gains()).is_ok() {
        session.swing_released();
    }
    if let Some(c) = cl.controller.at_rest() {
        session.controller_before_swing(c);
    }
}

/// Where [`Session::wants_poses_gains`] and the reference is at rest (a
/// controller is switched only there): the controller switched to
/// [`Session::poses_gains`].
fn poses_gains(session: &mut Session, cl: &mut ClosedLoop) {
    if session.wants_poses_gains()
        && !cl.controller.is_moving()
        && cl.controller.set_gains(session.poses_gains()).is_ok()
    {
        session.poses_gains_taken();
    }
}

/// The loop's model becomes `model` (the swings' rod, [`Session::loop_rod`],
/// then the geometry the readings so far show, [`Session::loop_geometry`]),
/// at rest before the next leg: a controller of it with the poses' gains
/// ([`Session::poses_gains`]) takes over where the reference holds, its
/// estimator carried over from the one it replaces
/// ([`crate::control::Controller::carry_estimate`]; started again from the
/// reflector at the reference and the connection point the model's rod
/// above it where that is refused), as the server's loop does.
fn remodel(model: &Config, session: &Session, cl: &mut ClosedLoop) -> Result<(), CalibrationError> {
    let mut c = crate::control::Controller::with_model(
        model,
        session.poses_gains(),
        crate::control::design::ModelParams::nominal(model),
    )
    .map_err(|e| {
        CalibrationError::Measurement(format!(
            "the controller on the calibration's model so far: {e}"
        ))
    })?;
    let at = cl.controller.reference_now().pos;
    c.start_at(at + nalgebra::Vector3::new(0.0, 0.0, model.l), at);
    // Refused (no fix yet, no connection point on the new model): the
    // estimator starts from the next measurement instead.
    let _ = c.carry_estimate(&cl.controller);
    cl.controller = c;
    Ok(())
}

/// Why a pose was given up, in words.
pub fn aborted_why(reason: crate::planning::stages::AbortReason) -> String {
    match reason {
        crate::planning::stages::AbortReason::MeasureTimeout => {
            format!("the raw readings did not come to rest within {POSE_TIMEOUT_S} s")
        }
        r => r.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{fit::fit_statics, Group, Groups, Param, Region};
    use crate::config::PlantTable;

    /// Every pulley coordinate 3 mm off, the encoders' zeros and the masses
    /// off too, `realistic`: identified within the targets.
    #[test]
    fn a_cell_off_its_drawing_is_identified() {
        let base = Config::default();
        let p = crate::calibration::pulleys_off(base.pulleys);
        let cfg = Config {
            plant: Some(PlantTable {
                pulleys: Some(p),
                cable_offsets: Some([4e-3, -2e-3, 3e-3]),
                m1: Some(base.m1 / 1.15),
                m2: Some(base.m2 / 0.85),
                ..Default::default()
            }),
            ..base.clone()
        };
        let session = measure(&cfg, &Request::default()).unwrap();
        let measured = session.measured().unwrap();
        // Where the time went: every stage's leg, wait and reading add up
        // to the calibration's duration (less the hold before the first
        // stage), each leg recorded for the masses.
        let times = session.times();
        assert_eq!(times.len(), 3 + 16);
        let sum: f64 = times
            .iter()
            .map(|t| t.leg_s() + t.wait_s() + t.reading_s())
            .sum();
        assert!(
            (measured.duration_s - sum).abs() < 0.05 + 19.0 * 2e-3,
            "{} s against {sum} s",
            measured.duration_s
        );
        // The first two swings run back to back: no rest reading after
        // them, the last one's and every pose's read.
        assert!(times.iter().all(|t| t.leg_s() > 0.0));
        assert!(times[..2].iter().all(|t| t.reading_s() == 0.0));
        assert!(times[2..].iter().all(|t| t.reading_s() > 0.5));
        assert_eq!(measured.swing_rests, vec![Some(16), None, None]);
        // The poses' gains were taken once the last swing's record was
        // complete (its step's end and two periods: the switch never falls
        // inside a record) and before the rest after it was read.
        let period = 2.0 * std::f64::consts::PI * (cfg.l / cfg.g).sqrt();
        let since = session.poses_gains_since().unwrap();
        let recorded = times[2].arrived + crate::calibration::session::FREE_SWING_PERIODS * period;
        assert!(
            since >= recorded - 2e-3 && since <= times[2].reading,
            "{since} s against the record's end {recorded} s and the reading {} s",
            times[2].reading
        );
        assert_eq!(measured.legs.len(), 16);
        assert!(measured.legs.iter().all(|l| l.len() > 1000));
        let r = session.solve(&measured).unwrap();
        let truth = cfg.plant();
        assert_eq!(r.parameters.len(), 15);
        assert!(r
            .parameters
            .iter()
            .all(|p| p.name != "l" || (p.model - base.l).abs() < 1e-12));
        assert!(r.unidentifiable.is_empty(), "{:?}", r.unidentifiable);
        // The three free swings back to back (the last damped back to
        // rest and read), then 16 poses, each read once the robot has
        // arrived (162.7 s with the pendulum waited for at each).
        assert!(r.duration_s <= 90.0, "{} s", r.duration_s);
        for p in &r.parameters {
            let q = Param::ALL.iter().find(|q| q.name() == p.name).unwrap();
            let err = (p.identified - q.get(&truth)).abs();
            let tol = match q {
                // The swings' and the legs' momentum (it was 5 % with
                // the swings' alone, 0.4 % measured).
                Param::M1 | Param::M2 => 0.01 * q.get(&truth),
                // The free swings' rod (it was 50 µm with the damping on).
                Param::L => 1e-5,
                _ => 2e-5,
            };
            assert!(
                err < tol,
                "{}: off by {err:e} (sigma {:e})",
                p.name,
                p.sigma
            );
            assert!(p.sigma > 0.0 && p.sigma.is_finite(), "{}", p.name);
        }
        assert!(
            r.residual_rms_before.cables_m > 1e-3,
            "{:?}",
            r.residual_rms_before
        );
        assert!(
            r.residual_rms_after.cables_m < 1e-5,
            "{:?}",
            r.residual_rms_after
        );
        assert!(r.condition_number > 1.0 && r.condition_number < 1e4);
        assert_eq!(
            r.poses_m.len(),
            16 + 1,
            "the poses, then the rest after the swings"
        );
        // One pose's tilt read 100 µm wrong (what a window skewed in time
        // did over a link: the reflector's acceleration off by 100 µm
        // times g / l): the readings no longer agree with one geometry,
        // and the self-check refuses the result.
        let mut bad = measured.clone();
        bad.readings[5].tracker_accel[0] += 100e-6 * cfg.g / cfg.l;
        let why = session.solve(&bad).unwrap_err().to_string();
        assert!(
            why.contains("self-check") && why.contains("cables'"),
            "{why}"
        );
        // Applied, the model is the plant's, and the simulated plant the
        // same cell as before.
        let applied = r.applied_to(&cfg);
        assert!((applied.l - truth.l).abs() < 3e-4);
        let (was, is) = (cfg.plant(), applied.plant());
        assert_eq!(
            (was.pulleys, was.l, was.m1, was.m2, was.cable_offsets),
            (is.pulleys, is.l, is.m1, is.m2, is.cable_offsets)
        );
    }

    /// The model's pulleys 10 mm off (the experiment's `pulleys_10mm`): the
    /// loop's model takes the geometry the readings so far show, so after
    /// the first poses the robot arrives where the loop's integrators hold
    /// it and every pose is read on the first window after it arrives. On
    /// the model's pulleys half of the poses waited 1.7-2.6 s for the
    /// integrators' pull (up to 10 mm between a reading's halves), 19.7 s
    /// in all on heavy (docs/calibration.md).
    #[test]
    fn the_loop_takes_the_geometry_the_readings_show() {
        let base = Config::default();
        let off = crate::calibration::pulleys_off(base.pulleys);
        let pulleys = std::array::from_fn(|i| {
            std::array::from_fn(|k| {
                base.pulleys[i][k] + (off[i][k] - base.pulleys[i][k]) * 10.0 / 3.0
            })
        });
        let cfg = Config {
            pulleys,
            plant: Some(PlantTable {
                pulleys: Some(base.pulleys),
                ..Default::default()
            }),
            ..base.clone()
        };
        let session = measure(&cfg, &Request::default()).unwrap();
        let times = session.times();
        assert_eq!(times.len(), 3 + 16);
        // The first window after the robot arrives passes (a step of the
        // test is a quarter of a half, 0.15 s) at every pose after the
        // first two.
        for (k, t) in times.iter().enumerate().skip(3 + 2) {
            assert!(
                t.wait_s() < 0.4,
                "{}: {} s",
                session.stage_name(k),
                t.wait_s()
            );
        }
        // The loop's geometry is the plant's to a quarter of a millimetre
        // (90 µm measured; the model's: 10 mm), its zeros too; the pulleys' heights as the statics
        // see them, less the rod (the loop's is the swings' on the model's
        // geometry, some tenths of a millimetre off). It is given again only
        // where it moves by over `LOOP_GEOMETRY_MIN_M`.
        let m = session.loop_model().expect("a geometry given");
        let mut worst = 0.0f64;
        for i in 0..3 {
            for k in 0..3 {
                let (is, was) = match k {
                    2 => (m.pulleys[i][k] - m.l, base.pulleys[i][k] - base.l),
                    _ => (m.pulleys[i][k], base.pulleys[i][k]),
                };
                worst = worst.max((is - was).abs());
            }
            worst = worst.max(m.cable_offsets[i].abs());
        }
        assert!(worst < 0.25e-3, "{worst:e} m");
        // The fits start from the model as given: the result is against it,
        // and identifies the plant.
        let r = session.solve(&session.measured().unwrap()).unwrap();
        for p in r
            .parameters
            .iter()
            .filter(|p| p.name.starts_with("pulleys"))
        {
            let q = Param::ALL.iter().find(|q| q.name() == p.name).unwrap();
            assert_eq!(p.model, q.get(&cfg));
            assert!((p.identified - q.get(&cfg.plant())).abs() < 2e-5, "{p:?}");
        }
        assert!(r.duration_s < 60.0, "{} s", r.duration_s);
    }

    /// The long rod (0.6 m, a 0.1 kg reflector on a 2 kg connection
    /// point) with its model's rod 2 % long: on the model's rod the loop
    /// lost the robot on the way to pose 7 (a corner at the region's
    /// lowest height: the damping tuned to another pendulum). The free
    /// swings come first and their rod goes into the loop's model before
    /// the poses, so every pose is reached; the rod is the plant's.
    #[test]
    fn the_long_rod_with_its_model_rod_2_percent_long_reaches_every_pose() {
        let base = Config::parse_toml(include_str!("../../../configs/long-rod.toml")).unwrap();
        let cfg = Config {
            l: base.l * 1.02,
            plant: Some(PlantTable {
                l: Some(base.l),
                ..Default::default()
            }),
            ..base.clone()
        };
        let r = calibrate(&cfg, &Request::default()).unwrap();
        assert_eq!(r.poses_m.len(), 16 + 1);
        let l = r.parameters.iter().find(|p| p.name == "l").unwrap();
        assert!((l.identified - base.l).abs() < 1e-5, "{l:?}");
    }

    /// The statics alone see each pulley's height less the rod's length:
    /// asked for both without the swing, the combination is named and kept
    /// at the model's values.
    #[test]
    fn the_statics_alone_cannot_tell_the_rod_from_the_pulleys_heights() {
        let cfg = Config {
            plant: Some(PlantTable {
                cable_offsets: Some([2e-3, 0.0, -1e-3]),
                ..Default::default()
            }),
            ..Config::default()
        };
        let req = Request {
            groups: Groups::of(&[Group::Pulleys, Group::CableOffsets]),
            ..Request::default()
        };
        let session = measure(&cfg, &req).unwrap();
        let m = session.measured().unwrap();
        assert!(m.swings.is_empty(), "no swing without l or the masses");
        assert!(m.legs.is_empty(), "no leg recorded without the masses");
        let groups = Groups::of(&[Group::Pulleys, Group::CableOffsets, Group::L]);
        let fit = fit_statics(&cfg, &m.readings, groups, None).unwrap();
        assert_eq!(fit.unidentifiable.len(), 1, "{:?}", fit.unidentifiable);
        let combo = &fit.unidentifiable[0];
        for name in ["l", "pulleys[0][2]", "pulleys[1][2]", "pulleys[2][2]"] {
            assert!(combo.contains(name), "{combo}");
        }
        // Along the combination (each height and l moved alike) the fit
        // did not move: the change in their sum is nil, and the cables
        // are still fitted to their noise.
        let moved: f64 = [2, 5, 8, 12]
            .iter()
            .map(|&i| fit.theta[i] - Param::ALL[i].get(&cfg))
            .sum();
        assert!(moved.abs() < 1e-9, "{moved:e}");
        assert!(fit.after.cables_m < 1e-5, "{:?}", fit.after);
        // Without the rod, the offsets are found.
        let r = session.solve(&m).unwrap();
        assert!(r.unidentifiable.is_empty());
        let off = r
            .parameters
            .iter()
            .find(|p| p.name == "cable_offsets[0]")
            .unwrap();
        assert!((off.identified - 2e-3).abs() < 5e-5, "{off:?}");
    }

    #[test]
    fn a_bad_request_is_refused_naming_the_field() {
        let cfg = Config::default();
        for (req, field) in [
            (
                Request {
                    poses: 5,
                    ..Request::default()
                },
                "poses",
            ),
            (
                Request {
                    poses: 101,
                    ..Request::default()
                },
                "poses",
            ),
            (
                Request {
                    region: Some(Region {
                        min: [5.0, 5.0, 0.5],
                        max: [6.0, 6.0, 0.8],
                    }),
                    ..Request::default()
                },
                "region",
            ),
            (
                Request {
                    region: Some(Region {
                        min: [0.1, -0.1, 0.5],
                        max: [0.0, 0.1, 0.8],
                    }),
                    ..Request::default()
                },
                "region",
            ),
            (
                Request {
                    region: Some(Region {
                        min: [-0.01, -0.01, 0.69],
                        max: [0.01, 0.01, 0.71],
                    }),
                    ..Request::default()
                },
                "region",
            ),
        ] {
            match calibrate(&cfg, &req) {
                Err(CalibrationError::Invalid { field: f, message }) => {
                    assert_eq!(f, field, "{message}")
                }
                other => panic!("{req:?}: {other:?}"),
            }
        }
    }
}

#[cfg(test)]
mod rest_readings {
    use super::*;
    use crate::calibration::fit::{fit_statics, StaticFit};
    use crate::calibration::{Group, Groups, Param};
    use crate::config::{Disturbance, PlantTable};

    /// The built-in robot (or `base`) with every pulley coordinate 3 mm
    /// off and the encoders' zeros off, its model the drawing; the
    /// readings' residual against the truth (the reflectors fitted, the
    /// parameters the plant's), the statics' fit and its worst pulley and
    /// zero error, m.
    fn statics(
        base: &Config,
        disturbance: Disturbance,
        seed: u64,
    ) -> (f64, StaticFit, f64, f64, f64) {
        let p = crate::calibration::pulleys_off(base.pulleys);
        let cfg = Config {
            plant: Some(PlantTable {
                pulleys: Some(p),
                cable_offsets: Some([4e-3, -2e-3, 3e-3]),
                ..Default::default()
            }),
            disturbance,
            seed,
            ..base.clone()
        };
        let req = Request {
            groups: Groups::of(&[Group::Pulleys, Group::CableOffsets]),
            ..Request::default()
        };
        let m = measure(&cfg, &req).unwrap().measured().unwrap();
        let truth = cfg.plant();
        let at_truth = fit_statics(&truth, &m.readings, Groups::of(&[Group::Pulleys]), None)
            .unwrap()
            .before
            .cables_m;
        let fit = fit_statics(&cfg, &m.readings, req.groups, None).unwrap();
        let (mut pulley, mut zero) = (0.0f64, 0.0f64);
        for q in &fit.free {
            let i = Param::ALL.iter().position(|x| x == q).unwrap();
            let e = (fit.theta[i] - q.get(&truth)).abs();
            if i < 9 {
                pulley = pulley.max(e);
            } else {
                zero = zero.max(e);
            }
        }
        (at_truth, fit, pulley, zero, m.duration_s)
    }

    /// With no noise, lag or friction the rest readings are the geometry's
    /// to a fraction of a micrometre on the first window that passes: the
    /// pendulum's tilt over it is taken out (a plain mean of that window,
    /// the robot taken for plumb, left the cables' residual against the
    /// truth at 1.27 µm and the pulleys and zeros 6-7 µm off).
    #[test]
    fn the_first_still_window_is_the_geometrys() {
        let (at_truth, fit, pulley, zero, _) = statics(&Config::default(), Disturbance::Ideal, 1);
        assert!(at_truth < 0.2e-6, "{at_truth:e} m against the truth");
        assert!(fit.after.cables_m < 0.2e-6, "{:?}", fit.after);
        assert!(pulley < 2e-6 && zero < 2e-6, "{pulley:e} {zero:e}");
    }

    /// The same on a robot and profile of the environment's choosing
    /// (`CAL_ROBOT` a config file, `CAL_PROFILE`, `CAL_SEEDS` a list),
    /// printed: `cargo test -p cabletwin-core --release --lib
    /// rest_readings -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn rest_readings_by_profile_and_seed() {
        let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.into());
        let base = match env("CAL_ROBOT", "").as_str() {
            "" => Config::default(),
            f => Config::parse_toml(&std::fs::read_to_string(f).unwrap()).unwrap(),
        };
        let disturbance = match env("CAL_PROFILE", "realistic").as_str() {
            "ideal" => Disturbance::Ideal,
            "sensors" => Disturbance::Sensors,
            _ => Disturbance::Realistic,
        };
        for seed in env("CAL_SEEDS", "1,2,3,4,5").split(',') {
            let (at_truth, fit, pulley, zero, duration) =
                statics(&base, disturbance, seed.parse().unwrap());
            println!(
                "seed {seed}: {duration:.1} s; cables against the truth {:.2} µm, after the fit {:.2} µm; worst pulley {:.1} µm, zero {:.1} µm",
                at_truth * 1e6,
                fit.after.cables_m * 1e6,
                pulley * 1e6,
                zero * 1e6,
            );
        }
    }
}

#[cfg(test)]
mod downtime {
    use super::*;
    use crate::calibration::{Param, Request};
    use crate::config::PlantTable;

    fn cell(truth: &Config, seed: u64, profile: &str) -> Config {
        // The model's pulleys off by `CAL_PULLEYS_MM` (3 mm unless told);
        // with `CAL_CASE=pulleys` nothing else.
        let mm: f64 = std::env::var("CAL_PULLEYS_MM")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(3.0);
        let off = crate::calibration::pulleys_off(truth.pulleys);
        let pulleys = std::array::from_fn(|i| {
            std::array::from_fn(|k| {
                truth.pulleys[i][k] + (off[i][k] - truth.pulleys[i][k]) * mm / 3.0
            })
        });
        let plant = PlantTable {
            pulleys: Some(truth.pulleys),
            cable_offsets: Some([4e-3, -2e-3, 3e-3]),
            l: Some(truth.l),
            m1: Some(truth.m1),
            m2: Some(truth.m2),
        };
        if std::env::var("CAL_CASE").as_deref() == Ok("pulleys") {
            return Config {
                pulleys,
                seed,
                plant: Some(PlantTable {
                    pulleys: Some(truth.pulleys),
                    ..Default::default()
                }),
                ..truth.clone()
            };
        }
        Config {
            pulleys,
            l: truth.l * 1.02,
            m1: truth.m1 * 1.15,
            m2: truth.m2 * 0.85,
            seed,
            disturbance: match profile {
                "ideal" => crate::config::Disturbance::Ideal,
                "sensors" => crate::config::Disturbance::Sensors,
                "realistic" => crate::config::Disturbance::Realistic,
                _ => truth.disturbance,
            },
            plant: Some(plant),
            ..truth.clone()
        }
    }

    /// Where a calibration's time goes, stage by stage, on the robots of
    /// the environment's choosing (`CAL_ROBOTS` config files, `-` the
    /// built-in one; `CAL_SEEDS`; `CAL_PROFILE`), the `all` case's model
    /// errors (the pulleys `CAL_PULLEYS_MM` off; with `CAL_CASE=pulleys`
    /// the pulleys alone, the experiment's `pulleys_3mm` / `pulleys_10mm`):
    /// `cargo test -p cabletwin-core --release --lib downtime --
    /// --ignored --nocapture`.
    #[test]
    #[ignore]
    fn where_the_time_goes() {
        let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.into());
        let verbose = std::env::var("CAL_VERBOSE").is_ok();
        for robot in env("CAL_ROBOTS", "-").split(',') {
            let truth = match robot {
                "-" => Config::default(),
                f => Config::parse_toml(&std::fs::read_to_string(f).unwrap()).unwrap(),
            };
            let mut worst = [0.0f64; 5];
            for seed in env("CAL_SEEDS", "1").split(',') {
                let cfg = cell(&truth, seed.parse().unwrap(), &env("CAL_PROFILE", ""));
                let s = match measure(&cfg, &Request::default()) {
                    Ok(s) => s,
                    Err(e) => {
                        println!("{robot} seed {seed}: {e}");
                        continue;
                    }
                };
                let m = s.measured().unwrap();
                let mut sums = [[0.0; 3]; 2];
                for (k, t) in s.times().iter().enumerate() {
                    if verbose {
                        println!(
                            "{:<18} leg {:5.2} s, wait {:5.2} s, reading {:5.2} s",
                            s.stage_name(k),
                            t.leg_s(),
                            t.wait_s(),
                            t.reading_s()
                        );
                    }
                    let g = usize::from(k >= 3);
                    sums[g][0] += t.leg_s();
                    sums[g][1] += t.wait_s();
                    sums[g][2] += t.reading_s();
                }
                let r = match s.solve(&m) {
                    Ok(r) => r,
                    Err(e) => {
                        println!("{robot} seed {seed}: {e}");
                        continue;
                    }
                };
                let tc = cfg.plant();
                let mut e = [0.0f64; 5];
                let mut cov = (0, 0);
                for p in &r.parameters {
                    let q = Param::ALL.iter().find(|q| q.name() == p.name).unwrap();
                    let d = p.identified - q.get(&tc);
                    cov.1 += 1;
                    cov.0 += usize::from(d.abs() <= 3.0 * p.sigma);
                    let g = match q {
                        Param::Pulley(..) => 0,
                        Param::Offset(_) => 1,
                        Param::L => 2,
                        _ => 3,
                    };
                    let v = if g == 3 {
                        d.abs() / q.get(&tc) * 100.0
                    } else {
                        d.abs() * 1e6
                    };
                    e[g] = e[g].max(v);
                }
                e[4] = m.duration_s;
                for k in 0..5 {
                    worst[k] = worst[k].max(e[k]);
                }
                println!(
                    "{robot} seed {seed}: {:.1} s (swings {:.1?}, poses {:.1?}); pulley {:.1} um, zero {:.1} um, l {:.1} um, masses {:.2} %, {}/{} within 3 sigma",
                    m.duration_s, sums[0], sums[1], e[0], e[1], e[2], e[3], cov.0, cov.1
                );
            }
            println!(
                "WORST {robot}: pulley {:.1} um, zero {:.1} um, l {:.1} um, masses {:.2} %, {:.1} s",
                worst[0], worst[1], worst[2], worst[3], worst[4]
            );
        }
    }
}
