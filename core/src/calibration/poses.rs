//! Where a calibration takes its readings: well-spread rest poses inside the
//! safe workspace, and a short excitation of the pendulum.
//!
//! Candidates on a grid over the region (default: a box about the start
//! reaching 30 % of the pulleys' radius sideways and a quarter of the way
//! to the pulleys up and down) are kept where the robot can hold the
//! reflector at rest with the planner's force margin and the trackers see
//! it ([`SampleCheck`]), and clear of the cell's payloads. Of those the
//! poses are picked farthest-first (heights counted double: only poses at
//! several heights separate each pulley's height from its encoder's zero),
//! then visited nearest-first from the start, so each pose is approached
//! from another direction (which evens out the drives' stick-slip in the
//! forces), the tour then shortened by 2-opt. Where the rod or the masses are asked for, three excitations
//! come first, from the start: steps of the reference of [`EXCITATION_M`]
//! towards the region's middle (along x where the start is the middle),
//! across, and back to the start, each followed by a swing the
//! calibration records; their rod can go into the loop's model before
//! the poses are visited ([`super::session::Session::loop_rod`]).

use nalgebra::Vector3;

use super::{CalibrationError, Region, Request, POSES_MAX, POSES_MIN};
use crate::config::Config;
use crate::planning::planner::{GoalSpec, SampleCheck};
use crate::trajectory::{Leg, Profile, RefSample};

/// How far the excitation steps the reference, m.
pub const EXCITATION_M: f64 = 0.08;

/// Grid points per axis over the region (sideways, and in height).
const GRID: usize = 9;
const GRID_Z: usize = 5;

/// How close to a resting payload no pose may come, m.
pub const PAYLOAD_CLEARANCE_M: f64 = 0.08;

/// The poses and the excitation of a calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The reflector's rest poses, in the order visited, m.
    pub poses: Vec<Vector3<f64>>,
    /// Where the excitations step the reference to, one after the other,
    /// from the start and back to it, before the poses (where the rod or
    /// the masses are asked for).
    pub excitation: Vec<Vector3<f64>>,
    /// The region the poses were picked in.
    pub region: Region,
}

impl Plan {
    /// The goals that visit them, one after the other: the excitations
    /// (their steps timed within the limits on `swings`, the profile of
    /// the controller they run on), then one leg per pose, `poses` (the
    /// poses' controller's profile and how their legs are timed: a
    /// `min_time` leg ends with the pendulum at rest). Each leg at the
    /// planner's shortest duration.
    pub fn specs(
        &self,
        swings: Profile,
        (poses, timing): (Profile, crate::config::Timing),
    ) -> [GoalSpec; 2] {
        let goal = |targets: &[Vector3<f64>], profile, timing| {
            let legs: Vec<Leg> = targets
                .iter()
                .map(|&target| Leg {
                    target,
                    duration: None,
                })
                .collect();
            GoalSpec {
                actions: vec![None; legs.len()],
                legs,
                frame: crate::planning::planner::Frame::Reflector,
                profile,
                // The calibration's own pace, whatever the config's default.
                timing: Some(timing),
                stop_each_leg: true,
            }
        };
        [
            goal(&self.excitation, swings, crate::config::Timing::Default),
            goal(&self.poses, poses, timing),
        ]
    }
}

/// The least a region may span in x and y, m: over a few centimetres
/// the cables' directions hardly change and the pulleys' coordinates come
/// out with millimetres of σ.
pub const MIN_SPAN_XY_M: f64 = 0.1;

/// The least a region may span in z, m.
pub const MIN_SPAN_Z_M: f64 = 0.05;

/// The default region of the robot of `cfg`.
pub fn default_region(cfg: &Config) -> Region {
    let c = cfg.start_reflector();
    let r1 = cfg.start_connection_point();
    let radius = cfg
        .pulley_vectors()
        .iter()
        .map(|p| (p.xy() - r1.xy()).norm())
        .fold(f64::INFINITY, f64::min);
    let top = cfg
        .pulleys
        .iter()
        .map(|p| p[2])
        .fold(f64::INFINITY, f64::min);
    let side = 0.3 * radius;
    let up = 0.25 * (top - r1.z);
    Region {
        min: [c.x - side, c.y - side, c.z - up],
        max: [c.x + side, c.y + side, c.z + up],
    }
}

/// Checks `req` for the robot of `cfg` and plans its poses; the error names
/// the field (`poses`, `region`).
pub fn plan(cfg: &Config, req: &Request) -> Result<Plan, CalibrationError> {
    if !(POSES_MIN..=POSES_MAX).contains(&req.poses) {
        return Err(CalibrationError::invalid(
            "poses",
            format!("must be {POSES_MIN} to {POSES_MAX}, got {}", req.poses),
        ));
    }
    let region = match req.region {
        Some(r) => {
            for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                if !(r.min[k].is_finite() && r.max[k].is_finite()) {
                    return Err(CalibrationError::invalid(
                        "region",
                        format!(
                            "its corners must be finite (min.{axis} = {}, max.{axis} = {})",
                            r.min[k], r.max[k]
                        ),
                    ));
                }
                if r.min[k] >= r.max[k] {
                    return Err(CalibrationError::invalid(
                        "region",
                        format!(
                            "min.{axis} = {} is not below max.{axis} = {}",
                            r.min[k], r.max[k]
                        ),
                    ));
                }
                let need = if k == 2 { MIN_SPAN_Z_M } else { MIN_SPAN_XY_M };
                if r.max[k] - r.min[k] < need {
                    return Err(CalibrationError::invalid(
                        "region",
                        format!(
                            "it spans {:.3} m in {axis}, poses closer than {need} m cannot tell the pulleys apart",
                            r.max[k] - r.min[k]
                        ),
                    ));
                }
            }
            r
        }
        None => default_region(cfg),
    };
    let check = SampleCheck::new(cfg);
    let pads: Vec<Vector3<f64>> = cfg
        .effective_payloads()
        .iter()
        .map(|p| Vector3::from(p.position))
        .collect();
    let at = |i: usize, n: usize, k: usize| {
        if n == 1 {
            0.5 * (region.min[k] + region.max[k])
        } else {
            region.min[k] + (region.max[k] - region.min[k]) * i as f64 / (n - 1) as f64
        }
    };
    let mut feasible = Vec::new();
    for i in 0..GRID {
        for j in 0..GRID {
            for k in 0..GRID_Z {
                let p = Vector3::new(at(i, GRID, 0), at(j, GRID, 1), at(k, GRID_Z, 2));
                let clear = pads.iter().all(|q| (p - q).norm() >= PAYLOAD_CLEARANCE_M);
                if clear && check.check(&RefSample::rest(p)).is_ok() {
                    feasible.push(p);
                }
            }
        }
    }
    let tried = GRID * GRID * GRID_Z;
    if feasible.is_empty() {
        return Err(CalibrationError::invalid(
            "region",
            format!(
                "no rest pose in it is inside the workspace (of {tried} tried: the cable forces, \
                 the pulleys' clearance, the trackers' view, {PAYLOAD_CLEARANCE_M} m from the payloads)"
            ),
        ));
    }
    if feasible.len() < req.poses {
        return Err(CalibrationError::invalid(
            "region",
            format!(
                "only {} rest poses in it are inside the workspace, {} asked for: widen it or ask for fewer poses",
                feasible.len(),
                req.poses
            ),
        ));
    }
    let dist = |a: &Vector3<f64>, b: &Vector3<f64>| {
        let d = a - b;
        (d.x * d.x + d.y * d.y + 4.0 * d.z * d.z).sqrt()
    };
    // Farthest first, from the start.
    let start = cfg.start_reflector();
    let mut picked: Vec<Vector3<f64>> = Vec::with_capacity(req.poses);
    let mut nearest: Vec<f64> = feasible.iter().map(|p| dist(p, &start)).collect();
    while picked.len() < req.poses {
        let (i, _) = nearest
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("candidates left");
        let p = feasible[i];
        picked.push(p);
        for (q, n) in feasible.iter().zip(nearest.iter_mut()) {
            *n = n.min(dist(q, &p));
        }
    }
    // Visited nearest first, then the tour shortened by 2-opt.
    let mut poses = Vec::with_capacity(picked.len());
    let mut here = start;
    while !picked.is_empty() {
        let (i, _) = picked
            .iter()
            .enumerate()
            .min_by(|a, b| dist(a.1, &here).total_cmp(&dist(b.1, &here)))
            .expect("poses left");
        here = picked.swap_remove(i);
        poses.push(here);
    }
    two_opt(start, &mut poses);
    let excitation = if req.groups.dynamic() {
        // From the start, before the poses: towards the region's middle
        // (or along x from there), across, and back, each step swinging
        // the pendulum about another axis.
        let last = start;
        let middle = Vector3::from(region.min).lerp(&Vector3::from(region.max), 0.5);
        let toward = Vector3::new(middle.x - last.x, middle.y - last.y, 0.0);
        let d = if toward.norm() > 1e-6 {
            toward.normalize()
        } else {
            Vector3::x()
        };
        let across = Vector3::new(-d.y, d.x, 0.0);
        let steps = [
            last + d * EXCITATION_M,
            last + (d + across) * EXCITATION_M,
            last,
        ];
        if steps
            .iter()
            .any(|to| check.check(&RefSample::rest(*to)).is_err())
        {
            return Err(CalibrationError::invalid(
                "region",
                "the pendulum cannot be excited from the start inside the workspace",
            ));
        }
        steps.to_vec()
    } else {
        Vec::new()
    };
    Ok(Plan {
        poses,
        excitation,
        region,
    })
}

/// Shortens the open tour from `start` through `poses` (in that order) by
/// 2-opt: a stretch of the tour reversed wherever that makes it shorter,
/// until none does. The legs are most of a calibration's downtime, and
/// their cruise is most of each (docs/calibration.md).
fn two_opt(start: Vector3<f64>, poses: &mut [Vector3<f64>]) {
    let n = poses.len();
    let at = |p: &[Vector3<f64>], k: usize| if k == 0 { start } else { p[k - 1] };
    // Passes over every pair until one changes nothing (at most n² pairs a
    // pass; a few passes for the 16 poses).
    for _ in 0..100 {
        let mut better = false;
        for i in 1..=n {
            for k in i + 1..=n {
                // Reversing poses i..=k (1-based: the tour's points after
                // the start) changes the legs into i and out of k.
                let before = (at(poses, i - 1) - at(poses, i)).norm()
                    + if k < n {
                        (at(poses, k) - at(poses, k + 1)).norm()
                    } else {
                        0.0
                    };
                let after = (at(poses, i - 1) - at(poses, k)).norm()
                    + if k < n {
                        (at(poses, i) - at(poses, k + 1)).norm()
                    } else {
                        0.0
                    };
                if after < before - 1e-9 {
                    poses[i - 1..k].reverse();
                    better = true;
                }
            }
        }
        if !better {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tour that doubles back is untangled, keeps every pose, and is
    /// never longer than it was.
    #[test]
    fn the_tour_is_shortened_by_two_opt() {
        let start = Vector3::zeros();
        let length = |p: &[Vector3<f64>]| {
            let mut here = start;
            p.iter().fold(0.0, |sum, q| {
                let d = (q - here).norm();
                here = *q;
                sum + d
            })
        };
        // Along a line, visited 1, 3, 2, 4: 1 + 2 + 1 + 2 = 6; in order 4.
        let mut tour = [1.0, 3.0, 2.0, 4.0].map(|x| Vector3::new(x, 0.0, 0.0));
        two_opt(start, &mut tour);
        assert!((length(&tour) - 4.0).abs() < 1e-12, "{tour:?}");
        let cfg = Config::default();
        let p = plan(&cfg, &Request::default()).unwrap();
        let mut again = p.poses.clone();
        two_opt(cfg.start_reflector(), &mut again);
        assert_eq!(again, p.poses, "the plan's tour is 2-opt already");
        assert_eq!(p.poses.len(), 16);
    }
}
