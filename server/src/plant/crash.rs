//! Where a simulated cell has crashed: a real one would have hit its
//! pulleys or its frame there, and the simulation, carried on past it,
//! runs off to numbers without meaning. Both simulated plants, the
//! emulator ([`crate::plant::emulate`]) and the in-process one
//! ([`crate::plant::SimPlantAdapter`]), stop their cell there.

use nalgebra::Vector3;

use cabletwin_core::plant::PendulumState;
use cabletwin_core::sim::{Pose, SimPlant};

/// Closer than this to a pulley the connection point has hit it, m.
pub const PULLEY_CLEARANCE_M: f64 = 0.02;

/// The rod's angle from plumb past which the simulation no longer holds:
/// the 5-DoF model's angles are singular at 90° (`θ̈` is divided by
/// `cos² φ`), and a reflector swung that high has hit the carriage, rad.
pub const SWING_LIMIT_RAD: f64 = 80.0 * std::f64::consts::PI / 180.0;

/// Where a simulated cell has crashed: a real one would have hit its frame
/// or its pulleys there, and a simulation carried on past it runs off to
/// numbers without meaning (the connection point through a pulley, the
/// pendulum through its singular angle: 1e39 m within a second of a
/// runaway, sent as frames the server can only refuse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Crash {
    /// A value of the state is not a number.
    NotFinite,
    /// The connection point within [`PULLEY_CLEARANCE_M`] of pulley `i`.
    Pulley {
        /// Which pulley.
        i: usize,
        /// How far from it, m.
        distance: f64,
    },
    /// The rod past [`SWING_LIMIT_RAD`] from plumb.
    Swing {
        /// Its angle from plumb, rad.
        angle: f64,
    },
}

impl Crash {
    /// Whether the simulated cell `sim` has crashed, on the plant's pulleys
    /// `pulleys`: its pose and 5-DoF state as its last period left them
    /// (read, nothing computed again: it is asked every period).
    pub fn of(sim: &SimPlant, pulleys: &[Vector3<f64>; 3]) -> Option<Crash> {
        Self::at(&sim.pose(), sim.robot().state(), pulleys)
    }

    /// [`Crash::of`] for a cell at `pose` with the 5-DoF state `state`.
    pub fn at(pose: &Pose, state: &PendulumState, pulleys: &[Vector3<f64>; 3]) -> Option<Crash> {
        let (r1, r2) = (pose.connection_point, pose.reflector);
        if !(r1.iter().chain(r2.iter()).all(|x| x.is_finite())
            && state.iter().all(|x| x.is_finite()))
        {
            return Some(Crash::NotFinite);
        }
        for (i, p) in pulleys.iter().enumerate() {
            let distance = (p - r1).norm();
            if distance < PULLEY_CLEARANCE_M {
                return Some(Crash::Pulley { i, distance });
            }
        }
        let rod = r2 - r1;
        let angle = (-rod.z / rod.norm()).clamp(-1.0, 1.0).acos();
        (angle > SWING_LIMIT_RAD).then_some(Crash::Swing { angle })
    }
}

impl std::fmt::Display for Crash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Crash::NotFinite => write!(f, "left the numbers (a value of its state is not finite)"),
            Crash::Pulley { i, distance } => write!(
                f,
                "hit pulley {i} (the connection point {:.1} mm from it)",
                distance * 1e3
            ),
            Crash::Swing { angle } => write!(
                f,
                "swung its pendulum {:.0}° from plumb, past the {:.0}° its simulation holds",
                angle.to_degrees(),
                SWING_LIMIT_RAD.to_degrees()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cabletwin_core::config::Config;

    fn cell() -> (SimPlant, [Vector3<f64>; 3]) {
        let cfg = Config::default().validated().unwrap();
        (SimPlant::new(&cfg), cfg.pulley_vectors())
    }

    #[test]
    fn a_cell_at_rest_has_not_crashed_and_each_crash_is_named() {
        let (sim, pulleys) = cell();
        assert_eq!(Crash::of(&sim, &pulleys), None);
        let (t, state) = (sim.pose(), *sim.robot().state());
        assert_eq!(Crash::at(&t, &state, &pulleys), None);
        let mut at_pulley = t;
        at_pulley.connection_point = pulleys[2] + Vector3::new(0.0, 0.01, 0.0);
        at_pulley.reflector = at_pulley.connection_point - Vector3::new(0.0, 0.0, 0.3);
        let c = Crash::at(&at_pulley, &state, &pulleys).unwrap();
        assert!(matches!(c, Crash::Pulley { i: 2, .. }), "{c:?}");
        assert_eq!(
            c.to_string(),
            "hit pulley 2 (the connection point 10.0 mm from it)"
        );
        let mut swung = t;
        let a = 85f64.to_radians();
        swung.reflector = t.connection_point + Vector3::new(a.sin(), 0.0, -a.cos()) * 0.3;
        let c = Crash::at(&swung, &state, &pulleys).unwrap();
        assert!(
            matches!(c, Crash::Swing { angle } if (angle - a).abs() < 1e-9),
            "{c:?}"
        );
        assert!(
            c.to_string().contains("85° from plumb, past the 80°"),
            "{c}"
        );
        let mut lost = state;
        lost[8] = f64::NAN;
        assert_eq!(Crash::at(&t, &lost, &pulleys), Some(Crash::NotFinite));
    }

    /// A cell pulled hard on one cable runs off (carried on, its
    /// simulation's numbers ran off too: 1e39 m 0.8 s in, measured): the
    /// crash is seen first, while the cell is still where it could be
    /// (within a few metres), and as a pulley or the swing.
    #[test]
    fn a_runaway_is_a_crash_before_its_numbers_run_off() {
        let (mut sim, pulleys) = cell();
        sim.apply(&Vector3::new(50.0, 1.0, 1.0));
        let mut crash = None;
        for _ in 0..3000 {
            sim.step();
            let t = sim.pose();
            if let Some(c) = Crash::of(&sim, &pulleys) {
                assert!(t.connection_point.norm() < 5.0, "{:?}", t.connection_point);
                crash = Some(c);
                break;
            }
        }
        let c = crash.expect("a crash within 3 s");
        assert!(c != Crash::NotFinite, "seen only once the numbers ran off");
    }
}
