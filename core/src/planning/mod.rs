//! Planning: from a goal of the API to the stages the robot runs, and the
//! engine that runs them. Above the controllers (it plans for their
//! reference profiles), below the closed loop and the experiments.
//!
//! | module | what | paper |
//! | --- | --- | --- |
//! | [`feasibility`] | a config's start and payloads within the robot's reach ([`crate::config::Config::validate`]) | |
//! | [`min_time`] | a rest-to-rest leg as short as the cable forces, the workspace and the drives allow (`"profile": "min_time"`) | beyond the paper |
//! | [`planner`] | goals to reference paths, cut at gripper actions into stages, refused outside the workspace | sec. 3.1 |
//! | [`settle`] | when a stage counts as reached: reflector on target, pendulum at rest | beyond the paper |
//! | [`stages`] | the one engine that runs a goal's stages: follow, settle, grip or release, next | beyond the paper |

pub mod feasibility;
pub mod min_time;
pub mod planner;
mod ride;
pub mod settle;
pub mod stages;
