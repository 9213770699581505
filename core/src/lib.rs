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
//! state and outputs:
//!
//! | module | block | paper |
//! | --- | --- | --- |
//! | [`config`] | robot, controller and disturbance parameters | scenarios.md |
//! | [`geometry`] | cable vectors, angles, `D(x)`, kinematics, wrench feasibility | eq. 5-7, 31, 38 |
//! | [`sensors`] | cable lengths and laser-tracker path lengths, seeded noise | sec. 3.3 |
//! | [`estimator`] | EKF direct kinematics of cables and trackers, pendulum angles | sec. 3.3, eq. 11 |
#![warn(missing_docs)]

pub mod estimator;
pub mod geometry;
pub mod sensors;
