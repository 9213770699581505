//! Records what happens at the end of each leg of the pick-and-place job
//! (`flat`, minimum-time legs, the robot of `CONFIG`): the cable speeds
//! (planned and true), the winches' modes, the friction force against the
//! controller's Coulomb feed-forward, the commanded forces, the swing
//! (truth and estimate, less the plan) and the damping's force.
//!
//! `cargo run --release -p cabletwin-core --example leg_end -- CONFIG [STAGE] [WAIT_S] [CSV]`
//! prints a line a stage (the swing at the path's end and its largest
//! after, when the estimated swing was last at or above 0.2 mrad and the
//! reflector last outside 0.1 mm, the share of the periods each winch was
//! stuck) and writes `STAGE`'s periods from 0.3 s before its path's end to
//! `WAIT_S` s after it to `CSV` (default `leg_end.csv`). Unlike the job,
//! each stage waits `WAIT_S` after its path instead of settling (the
//! physics at a leg's end is the same; the cycle times are not).

use std::io::Write;

use cabletwin_core::closed_loop::ClosedLoop;
use cabletwin_core::config::{Config, ControllerKind, Timing};
use cabletwin_core::control::flat::FlatFeedForward;
use cabletwin_core::control::Controller;
use cabletwin_core::experiments::pickplace::place_spot;
use cabletwin_core::payload::Action;
use cabletwin_core::planning::planner::{Frame, GoalSpec};
use cabletwin_core::trajectory::{Leg, Reference};
use cabletwin_core::winch::WinchMode;
use nalgebra::Vector3;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).unwrap();
    let dump: usize = args.get(2).map_or(0, |s| s.parse().unwrap());
    let wait: f64 = args.get(3).map_or(1.5, |s| s.parse().unwrap());
    let mut cfg = Config::from_toml_str(&text).unwrap();
    cfg = cfg.with_controller(ControllerKind::Flat);
    cfg.limits.profile = Timing::MinTime;
    let tol = 2e-4;
    let ptol = 1e-4;
    let ctrl = Controller::new(&cfg).unwrap();
    let mut cl = ClosedLoop::with_controller(&cfg, ctrl).unwrap();
    let cell = cfg.effective_payloads();
    let start = cfg.start_reflector();
    let there = cell
        .iter()
        .enumerate()
        .map(|(i, p)| (i, place_spot(&cfg, p.position)));
    let back = cell
        .iter()
        .enumerate()
        .map(|(i, p)| (i, Vector3::from(p.position)));
    let jobs: Vec<(usize, Vector3<f64>)> = there.chain(back).collect();
    let out = args.get(4).map_or("leg_end.csv", String::as_str);
    let mut csv = std::fs::File::create(out).unwrap();
    writeln!(
        csv,
        "t,ldot_plan0,ldot_plan1,ldot_plan2,ldot0,ldot1,ldot2,mode0,mode1,mode2,\
         fric0,fric1,fric2,ff0,ff1,ff2,cmd0,cmd1,cmd2,swing_true,swing_est,\
         theta,phi,theta_est,phi_est,dtheta,dphi,dtheta_est,dphi_est,damp0,damp1,damp2,\
         cp_err_x,cp_err_y,cp_err_z,refl_err"
    )
    .unwrap();
    let mut stage_no = 0;
    let coulomb = cfg.effective_friction().coulomb_n * cfg.gains.friction_compensation;
    let model_m2 = cfg.m2;
    for (payload, place) in jobs {
        let pick = cl.plant.payloads().rest(payload);
        let legs = [pick, place, start].map(|target| Leg {
            target,
            duration: None,
        });
        let actions = [Some(Action::Grip), Some(Action::Release), None];
        let from = cl.controller.reference_now().pos;
        let stages = GoalSpec::new(
            legs.to_vec(),
            actions.to_vec(),
            Frame::Reflector,
            ControllerKind::Flat.profile(),
        )
        .plan(&cfg, from, cl.plant.payloads())
        .unwrap();
        for st in stages {
            let dur = st.path.duration();
            let path = st.path.clone();
            let r = cl.controller.shape(st.path);
            cl.controller.start_motion(r);
            let t0 = cl.plant.pose().time;
            let mut end_swing = 0.0;
            let (mut last_sw, mut last_out) = (0.0f64, 0.0f64);
            let mut max_after: f64 = 0.0;
            let mut stuck_ticks = [0usize; 3];
            let mut n_after = 0usize;
            let flat = FlatFeedForward {
                l: cfg.l,
                g: cfg.g,
                m2: model_m2 + cl.controller.carried(),
            };
            loop {
                let (tick, out) = cl.step_with_output().unwrap();
                let t = tick.time - t0;
                let truth = cl.plant.truth();
                let swing = tick.angles[0].hypot(tick.angles[1]);
                let est = &out.estimate;
                let sw_est = est.theta.hypot(est.phi);
                let after = t - dur;
                if (0.0..1e-3).contains(&after) {
                    end_swing = swing;
                }
                if after >= 0.0 {
                    n_after += 1;
                    max_after = max_after.max(swing);
                    if sw_est >= tol {
                        last_sw = after;
                    }
                    if (est.reflector - out.reference.pos).norm() >= ptol {
                        last_out = after;
                    }
                    let robot = cl.plant.robot();
                    for (i, m) in robot.winches.modes.iter().enumerate() {
                        stuck_ticks[i] += usize::from(*m == WinchMode::Stuck);
                    }
                }
                if stage_no == dump && after > -0.3 {
                    let robot = cl.plant.robot();
                    let w = path.sample(t.min(dur + 1.0));
                    let cr = path.crackle(t);
                    let unit = robot.geometry.unit_matrix(&truth.connection_point);
                    let (ldot_plan, planned) = match flat.eval(&w, &cr) {
                        Ok(fr) => (-(unit.transpose() * fr.connection_point.vel), fr.angles),
                        Err(_) => (Vector3::zeros(), (0.0, 0.0, 0.0, 0.0)),
                    };
                    let ldot = -(unit.transpose() * truth.connection_point_velocity);
                    let fric = truth.tensions - robot.winches.motor;
                    let ff = ldot_plan.map(|v| -coulomb * (v / 1e-4).tanh());
                    let mode = |m: WinchMode| match m {
                        WinchMode::Stuck => 0,
                        WinchMode::Sliding(s) => i32::from(s),
                    };
                    let s = truth.state;
                    let cpe = est.connection_point - truth.connection_point;
                    writeln!(
                        csv,
                        "{:.4},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:.5},{:.5},{:.5},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                        after,
                        ldot_plan[0], ldot_plan[1], ldot_plan[2],
                        ldot[0], ldot[1], ldot[2],
                        mode(robot.winches.modes[0]), mode(robot.winches.modes[1]), mode(robot.winches.modes[2]),
                        fric[0], fric[1], fric[2],
                        ff[0], ff[1], ff[2],
                        out.forces[0], out.forces[1], out.forces[2],
                        swing, sw_est,
                        s[3] - planned.0, s[4] - planned.1, est.theta - planned.0, est.phi - planned.1,
                        s[8], s[9], est.theta_dot, est.phi_dot,
                        out.damping.force[0], out.damping.force[1], out.damping.force[2],
                        cpe.x, cpe.y, cpe.z,
                        (truth.reflector - w.pos).norm(),
                    )
                    .unwrap();
                }
                if after >= wait {
                    break;
                }
            }
            println!(
                "stage {stage_no:2} T {dur:.3} s  swing at end {:.3} mrad, max after {:.3}, est last >= tol {:.3} s, outside {:.3} s, stuck share {:.2} {:.2} {:.2}",
                end_swing * 1e3,
                max_after * 1e3,
                last_sw,
                last_out,
                stuck_ticks[0] as f64 / n_after as f64,
                stuck_ticks[1] as f64 / n_after as f64,
                stuck_ticks[2] as f64 / n_after as f64,
            );
            match st.action {
                Some(Action::Grip) => {
                    let i = cl.plant.grip(cfg.grip_radius, st.payload).unwrap();
                    cl.controller.carry(cl.plant.payloads().mass(i));
                }
                Some(Action::Release) => {
                    cl.plant.release().unwrap();
                    cl.controller.carry(0.0);
                }
                None => {}
            }
            stage_no += 1;
        }
    }
}
