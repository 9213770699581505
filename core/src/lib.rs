//! # cabletwin-core
//!
//! The physics, sensor models, estimators, trajectory planning and controllers
//! of a 3-cable robot carrying a pendulum with a laser-tracked reflector, after
//! "Model-Based Control of a Pendulum by a 3-DoF Cable Robot Using Exact
//! Linearization" (the paper). Plain synchronous Rust over nalgebra: no I/O,
//! no async, no clock. The caller owns simulated time and passes `dt`.
//!
//! ## Layout
//!
//! Each block of the paper's figures 4 and 5 is a type with explicit inputs,
//! state and outputs. The modules stand in layers, bottom first; a module
//! uses only its own layer and those below (`tests/layers.rs` checks it on
//! the source, and that no two modules use each other in a circle):
//!
//! | layer | module | block | paper |
//! | --- | --- | --- | --- |
//! | plain data | [`config`] | robot, controller and disturbance parameters; the gains ([`config::gains`]) and the controller's name ([`ControllerKind`]) | docs/experiments.md |
//! | | [`payload`] | payloads of a pick-and-place cell, gripped and released | beyond the paper (`m2` of eq. 9-21 changes) |
//! | models | [`geometry`] | cable vectors, angles, `D(x)`, kinematics, wrench feasibility | eq. 5-7, 31, 38 |
//! | | [`plant`] | 3-DoF point-mass and 5-DoF pendulum models, linearization | eq. 1-21, 42-44 |
//! | | [`winch`] | drive force lag and stick-slip friction of each cable | docs/experiments.md |
//! | | [`sensors`] | cable encoders and laser trackers with seeded noise | sec. 3.3 |
//! | | [`faults`] | sensor faults of the simulated plant: a lost beam, an outlier, a stuck encoder | beyond the paper |
//! | | [`sim`] | the simulated robot: plant, drives, friction and sensors | fig. 5 "dynamics" |
//! | estimation, trajectories, control | [`estimator`] | EKFs for the connection point and the reflector, pendulum angles | sec. 3.3 "Measuring angles" |
//! | | [`trajectory`] | cubic and smoother profiles, paths, sinusoid, input shaping | sec. 3.1 |
//! | | [`lqr`] | Riccati and Lyapunov solvers, eigenvalues, controllability | eq. 45-46 |
//! | | [`control`] | exact linearization, damping, coupling, design | eq. 22-46, fig. 4-5 |
//! | planning and the closed loop | [`planning`] | a config's reach ([`planning::feasibility`]), the goal planner (feasibility of every period), the settle test, the stage engine that runs a goal | beyond the paper |
//! | | [`closed_loop`] | plant and controller stepped together in simulated time; a goal run on the stage engine | fig. 5 |
//! | | [`preview`] | what a goal would do, simulated from the estimated state before it is sent | beyond the paper |
//! | | [`calibration`] | the cell's pulleys, encoder zeros, rod and masses identified from rest poses and a swing | beyond the paper |
//! | experiments | [`experiments`] | the runs and figures of `cabletwin experiment` | docs/experiments.md |

#![warn(missing_docs)]

pub mod calibration;
pub mod closed_loop;
pub mod config;
pub mod control;
pub mod estimator;
pub mod experiments;
pub mod faults;
pub mod geometry;
pub mod lqr;
pub mod payload;
pub mod planning;
pub mod plant;
pub mod preview;
pub mod sensors;
pub mod sim;
pub mod trajectory;
pub mod winch;

pub use config::ControllerKind;
