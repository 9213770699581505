//! Geometry of the 3-cable robot: cable vectors, the paper's angles α_i, β_i
//! (eq. 6-7), the input matrix `D(x)` (eq. 31), inverse and direct kinematics,
//! the cable forces that produce a wanted force at the connection point, and the
//! wrench-feasible workspace test.
//!
//! Conventions: world frame, z up. Cable `i` runs from the connection point
//! `X_T = r1` to its detachment point (pulley) `X_D,i`. The unit vector
//! `u_i = (X_D,i - X_T) / |X_D,i - X_T|` is the direction a positive (pulling)
//! cable force acts on the connection point.

use nalgebra::{Matrix3, Vector3};

use crate::config::Config;

/// Smallest |det| of the matrix of cable unit vectors `[u_1 u_2 u_3]` that the
/// controller accepts (eq. 38 asks for `det D ≠ 0`; this is its margin).
pub const MIN_UNIT_DET: f64 = 1e-3;

/// The three cable detachment points (pulleys), fixed in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableGeometry {
    /// Detachment points `X_D,i`, one per cable.
    pub pulleys: [Vector3<f64>; 3],
}

impl Config {
    /// The cable geometry of this config's pulleys.
    pub fn geometry(&self) -> CableGeometry {
        CableGeometry::new(self.pulley_vectors())
    }
}

/// Why a pose is not in the wrench-feasible workspace.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorkspaceError {
    /// The cable unit vectors are (nearly) linearly dependent: `D(x)` is
    /// singular (eq. 38) and no force can be produced in some direction.
    #[error("cables nearly coplanar at {pose:?}: |det[u1 u2 u3]| = {det:.2e} (< {min:.0e}), D(x) is singular (eq. 38)")]
    Singular {
        /// The connection point.
        pose: [f64; 3],
        /// |det| of the unit-vector matrix.
        det: f64,
        /// The margin required.
        min: f64,
    },
    /// The point is at or above the pulley plane, or otherwise not below all
    /// three pulleys, so the cables cannot hold it against gravity.
    #[error("connection point {pose:?} is outside the pulleys' convex cone: cable {cable} would need force {force:.3} N, outside [{min:.3}, {max:.3}] N")]
    ForceOutOfRange {
        /// The connection point.
        pose: [f64; 3],
        /// The cable index (1-based, as in the paper).
        cable: usize,
        /// The force that cable would need.
        force: f64,
        /// Lower cable force limit.
        min: f64,
        /// Upper cable force limit.
        max: f64,
    },
    /// The laser trackers see the reflector from too flat an angle to
    /// measure where it is (their lines of sight nearly in one plane: with
    /// trackers on the floor, a reflector near the floor's height), or from
    /// both sides of their plane, where a position and its mirror image give
    /// the same path lengths.
    #[error("the laser trackers cannot measure the reflector at {pose:?}: their lines of sight are too nearly coplanar (conditioning {sigma:.3}, at least {min} needed){side}")]
    Unobservable {
        /// The reflector.
        pose: [f64; 3],
        /// Smallest singular value of the stacked unit lines of sight.
        sigma: f64,
        /// The margin required.
        min: f64,
        /// Set when the pose is on the other side of the trackers' plane
        /// than the start.
        side: &'static str,
    },
}

/// Smallest singular value a reflector pose's lines of sight from the laser
/// trackers must have (see [`tracker_conditioning`]): at 0.1, a tracker's
/// 5 µm of noise becomes at most ~50 µm of position error.
pub const MIN_TRACKER_CONDITIONING: f64 = 0.1;

/// How well the trackers at `trackers` fix a reflector at `p`: the smallest
/// singular value of the matrix of unit lines of sight `(p − t_i)/|p − t_i|`
/// (the Jacobian of the path lengths, sec. 3.3). 0 where they cannot tell
/// some direction at all.
pub fn tracker_conditioning(trackers: &[Vector3<f64>], p: &Vector3<f64>) -> f64 {
    sight_matrix(trackers, p).map_or(0.0, |m| m.symmetric_eigenvalues().min().max(0.0).sqrt())
}

/// Whether [`tracker_conditioning`] at `p` is at least `min`, the same answer
/// without the eigen decomposition where Gershgorin's bound decides it: the
/// planner asks this at every control period of a path, and in the middle of
/// a cell the bound alone suffices.
pub fn trackers_see(trackers: &[Vector3<f64>], p: &Vector3<f64>, min: f64) -> bool {
    let Some(m) = sight_matrix(trackers, p) else {
        return min <= 0.0;
    };
    // Every eigenvalue lies in a disc around a diagonal entry of this radius.
    let lower = (0..3)
        .map(|i| {
            m[(i, i)]
                - (0..3)
                    .filter(|&j| j != i)
                    .map(|j| m[(i, j)].abs())
                    .sum::<f64>()
        })
        .fold(f64::INFINITY, f64::min);
    lower >= min * min || m.symmetric_eigenvalues().min().max(0.0).sqrt() >= min
}

/// `Σ u_i u_iᵀ` of the unit lines of sight from the trackers to `p`, or
/// `None` when `p` is at a tracker.
fn sight_matrix(trackers: &[Vector3<f64>], p: &Vector3<f64>) -> Option<nalgebra::Matrix3<f64>> {
    let mut m = nalgebra::Matrix3::zeros();
    for t in trackers {
        let u = (p - t).try_normalize(1e-9)?;
        m += u * u.transpose();
    }
    Some(m)
}

/// The plane all `trackers` lie in (within 1 mm), as a unit normal `n` and
/// offset `d` (`n·x = d`), or `None` when they do not share one.
pub fn tracker_plane(trackers: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
    let [a, rest @ ..] = trackers else {
        return None;
    };
    // The widest triangle from the first tracker gives the best-conditioned normal.
    let mut best: Option<Vector3<f64>> = None;
    for (i, b) in rest.iter().enumerate() {
        for c in &rest[i + 1..] {
            let n = (b - a).cross(&(c - a));
            if best.is_none_or(|m| n.norm() > m.norm()) {
                best = Some(n);
            }
        }
    }
    let n = best?.try_normalize(1e-9)?;
    let d = n.dot(a);
    trackers
        .iter()
        .all(|t| (n.dot(t) - d).abs() < 1e-3)
        .then_some((n, d))
}

impl CableGeometry {
    /// Builds the geometry from three pulley positions.
    pub fn new(pulleys: [Vector3<f64>; 3]) -> Self {
        Self { pulleys }
    }

    /// Vector `d_i = X_D,i - X_T` of eq. 7, for each cable.
    pub fn cable_vectors(&self, p: &Vector3<f64>) -> [Vector3<f64>; 3] {
        self.pulleys.map(|d| d - p)
    }

    /// Cable lengths `|X_D,i - X_T|` (inverse kinematics of the cable robot).
    pub fn cable_lengths(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let d = self.cable_vectors(p);
        Vector3::new(d[0].norm(), d[1].norm(), d[2].norm())
    }

    /// Unit vectors `u_i = d_i / |d_i|` as the columns of a 3×3 matrix `U`.
    ///
    /// With the angles of eq. 6, `u_i = [cα_i cβ_i, cα_i sβ_i, sα_i]`, so the
    /// paper's `D(x)` (eq. 31) is `U / m`.
    #[inline]
    pub fn unit_matrix(&self, p: &Vector3<f64>) -> Matrix3<f64> {
        // Scaled by the reciprocal length: three divisions, not nine.
        let d = self.cable_vectors(p).map(|d| d * (1.0 / d.norm()));
        Matrix3::from_columns(&d)
    }

    /// Elevation α_i and azimuth β_i of each cable, eq. 6:
    /// `α_i = atan2(d_z, √(d_x² + d_y²))`, `β_i = atan2(d_y, d_x)`.
    pub fn angles(&self, p: &Vector3<f64>) -> [(f64, f64); 3] {
        self.cable_vectors(p)
            .map(|d| (d.z.atan2(d.x.hypot(d.y)), d.y.atan2(d.x)))
    }

    /// `D(x)` of eq. 31 for a point mass `m`: column `i` is `u_i / m`, built
    /// from the angles of eq. 6 exactly as printed.
    pub fn d_matrix(&self, p: &Vector3<f64>, m: f64) -> Matrix3<f64> {
        let a = self.angles(p);
        Matrix3::from_fn(|row, col| {
            let (al, be) = a[col];
            let v = match row {
                0 => al.cos() * be.cos(),
                1 => al.cos() * be.sin(),
                _ => al.sin(),
            };
            v / m
        })
    }

    /// Condition number (2-norm) of `U = m D(x)`: 1 for three orthogonal
    /// cables, growing without bound toward the singular poses of eq. 38.
    pub fn condition_number(&self, p: &Vector3<f64>) -> f64 {
        let sv = self.unit_matrix(p).singular_values();
        let (max, min) = (sv.max(), sv.min());
        if min <= 0.0 {
            f64::INFINITY
        } else {
            max / min
        }
    }

    /// Cable forces `F` (tensions, N) with `U F = f`: the three forces that
    /// produce the wanted force `f` at the connection point. `None` where `U`
    /// is singular (|det U| below [`MIN_UNIT_DET`]).
    pub fn forces_for(&self, p: &Vector3<f64>, f: &Vector3<f64>) -> Option<Vector3<f64>> {
        let u = self.unit_matrix(p);
        if u.determinant().abs() < MIN_UNIT_DET {
            return None;
        }
        u.lu().solve(f)
    }

    /// The cable forces `F` with `U F = f` for the unit matrix `u` (of
    /// [`CableGeometry::unit_matrix`]), `None` where `|det U|` is below
    /// [`MIN_UNIT_DET`]. Cramer's rule on the columns `u_i`:
    /// `F_i = (u_j × u_k)·f / det U`, `det U = u_0·(u_1 × u_2)` (three cross
    /// products and four dot products; no pivoting is needed at the
    /// determinants it accepts, whose columns are unit vectors).
    #[inline]
    pub fn solve_unit(u: &Matrix3<f64>, f: &Vector3<f64>) -> Option<Vector3<f64>> {
        let (a, b, c) = (
            u.fixed_view::<3, 1>(0, 0).into_owned(),
            u.fixed_view::<3, 1>(0, 1).into_owned(),
            u.fixed_view::<3, 1>(0, 2).into_owned(),
        );
        let (bc, ca, ab) = (b.cross(&c), c.cross(&a), a.cross(&b));
        let det = a.dot(&bc);
        if det.is_nan() || det.abs() < MIN_UNIT_DET {
            return None;
        }
        Some(Vector3::new(bc.dot(f), ca.dot(f), ab.dot(f)) / det)
    }

    /// The resultant force at the connection point of cable tensions `t`.
    pub fn resultant(&self, p: &Vector3<f64>, t: &Vector3<f64>) -> Vector3<f64> {
        self.unit_matrix(p) * t
    }

    /// Wrench feasibility: are the cable forces that give a total mass `m`
    /// at `p` the acceleration `acc` (against gravity `g` along -z) all
    /// inside `[fmin, fmax]`? Returns those forces, or why not.
    pub fn feasible_forces(
        &self,
        p: &Vector3<f64>,
        m: f64,
        g: f64,
        acc: &Vector3<f64>,
        fmin: f64,
        fmax: f64,
    ) -> Result<Vector3<f64>, WorkspaceError> {
        let u = self.unit_matrix(p);
        let det = u.determinant().abs();
        let pose = [p.x, p.y, p.z];
        if det < MIN_UNIT_DET {
            return Err(WorkspaceError::Singular {
                pose,
                det,
                min: MIN_UNIT_DET,
            });
        }
        let want = m * (acc + Vector3::new(0.0, 0.0, g));
        let f = u.lu().solve(&want).ok_or(WorkspaceError::Singular {
            pose,
            det,
            min: MIN_UNIT_DET,
        })?;
        for (i, &fi) in f.iter().enumerate() {
            if !(fmin..=fmax).contains(&fi) {
                return Err(WorkspaceError::ForceOutOfRange {
                    pose,
                    cable: i + 1,
                    force: fi,
                    min: fmin,
                    max: fmax,
                });
            }
        }
        Ok(f)
    }

    /// Direct kinematics of the cable robot from an initial guess: the point
    /// whose distances to the pulleys are `lengths` ([`range_direct_kinematics`]
    /// with the pulleys as anchors). Used to check the inverse kinematics and
    /// to initialise the estimators; the running estimate comes from
    /// [`crate::estimator`]. Returns `None` when it does not converge.
    pub fn direct_kinematics(
        &self,
        lengths: &Vector3<f64>,
        guess: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        range_direct_kinematics(&self.pulleys, &[lengths.x, lengths.y, lengths.z], guess)
    }
}

/// Gauss-Newton least-squares multilateration: the point whose distances to
/// the `anchors` best match `ranges` (sum of squared range residuals), from
/// `guess`. This is the direct kinematics of the laser trackers; with `N = 3`
/// it is the cable robot's ([`CableGeometry::direct_kinematics`] calls it).
///
/// With all anchors in one plane (the built-in trackers all have z = 0) the
/// problem has a mirror solution on the other side of that plane: the guess
/// picks the side. Returns `None` if it does not converge in 50 steps.
pub fn range_direct_kinematics<const N: usize>(
    anchors: &[Vector3<f64>; N],
    ranges: &[f64; N],
    guess: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let mut p = *guess;
    for _ in 0..50 {
        // Normal equations Jᵀ J δ = -Jᵀ ρ, row j of J = (p - a_j)ᵀ / |p - a_j|.
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for (a, &range) in anchors.iter().zip(ranges) {
            let d = p - a;
            let n = d.norm();
            if n < 1e-12 {
                return None;
            }
            let row = d / n;
            jtj += row * row.transpose();
            jtr += row * (n - range);
        }
        let step = jtj.cholesky()?.solve(&jtr);
        p -= step;
        if !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        if step.norm() < 1e-13 {
            return Some(p);
        }
    }
    None
}

#[cfg(test)]
mod tests {

    #[test]
    fn tracker_conditioning_falls_to_zero_in_the_trackers_plane() {
        let floor = Config::default().tracker_vectors();
        let at = |z: f64| tracker_conditioning(&floor, &Vector3::new(0.0, 0.0, z));
        // Built-in start: well conditioned; the floor's plane: height unseen.
        assert!(at(0.7) > 0.5, "{}", at(0.7));
        assert!(at(0.0) < 1e-6, "{}", at(0.0));
        assert!(at(0.05) < MIN_TRACKER_CONDITIONING && at(0.2) > MIN_TRACKER_CONDITIONING);
        // Known value: at height h above the centre of a square of trackers at
        // horizontal distance r, the vertical singular value is 2 h / √(r² + h²).
        let (r, h) = (1.5f64 * 2f64.sqrt(), 0.7);
        let vertical = 2.0 * h / (r * r + h * h).sqrt();
        assert!((at(h) - vertical.min(at(h))).abs() < 1e-12);
        let m = floor.iter().map(|t| {
            let u = (Vector3::new(0.0, 0.0, h) - t).normalize();
            u * u.transpose()
        });
        let zz: f64 = m.map(|m| m[(2, 2)]).sum();
        assert!((zz.sqrt() - vertical).abs() < 1e-12);
    }

    proptest! {
        /// The shortcut answers as the eigen decomposition does, in the cell
        /// and far out, near the floor and across it.
        #[test]
        fn trackers_see_agrees_with_the_conditioning(
            x in -3.0..3.0f64, y in -3.0..3.0f64, z in -1.0..2.5f64, min in 0.0..0.6f64,
        ) {
            let trackers = Config::default().tracker_vectors();
            let p = Vector3::new(x, y, z);
            prop_assert_eq!(
                trackers_see(&trackers, &p, min),
                tracker_conditioning(&trackers, &p) >= min
            );
        }
    }

    #[test]
    fn trackers_see_the_start_and_not_the_floor() {
        let floor = Config::default().tracker_vectors();
        let see =
            |z: f64| trackers_see(&floor, &Vector3::new(0.0, 0.0, z), MIN_TRACKER_CONDITIONING);
        assert!(see(0.7) && see(0.2) && !see(0.05) && !see(0.0));
        // At a tracker nothing is seen.
        assert!(!trackers_see(&floor, &floor[0], MIN_TRACKER_CONDITIONING));
    }

    #[test]
    fn tracker_plane_of_coplanar_trackers_only() {
        let floor = Config::default().tracker_vectors();
        let (n, d) = tracker_plane(&floor).expect("the built-in trackers stand on the floor");
        assert!((n.z.abs() - 1.0).abs() < 1e-12 && d.abs() < 1e-12);
        let mut raised = floor;
        raised[2].z = 0.5;
        assert!(tracker_plane(&raised).is_none());
    }

    use super::*;
    use crate::config::Config;
    use proptest::prelude::*;

    /// The built-in robot's pulleys: z = 2 m, radius 1.2 m, azimuths 90°, 210°, 330°.
    fn default_geometry() -> CableGeometry {
        let p = |az: f64| {
            let a = az.to_radians();
            Vector3::new(1.2 * a.cos(), 1.2 * a.sin(), 2.0)
        };
        CableGeometry::new([p(90.0), p(210.0), p(330.0)])
    }

    #[test]
    fn d_from_angles_equals_unit_vectors_over_mass() {
        let g = default_geometry();
        let p = Vector3::new(0.1, -0.2, 0.9);
        let d = g.d_matrix(&p, 0.7);
        let u = g.unit_matrix(&p) / 0.7;
        assert!((d - u).abs().max() < 1e-14, "{d} vs {u}");
    }

    #[test]
    fn static_forces_at_start_are_positive_and_balance_gravity() {
        let g = default_geometry();
        let p = Vector3::new(0.0, 0.0, 1.0);
        let m = 0.7;
        let f = g
            .feasible_forces(&p, m, 9.81, &Vector3::zeros(), 0.5, 50.0)
            .unwrap();
        // Symmetric robot: three equal tensions, each carrying a third of m g
        // through sin α = 1 / √(1.2² + 1²).
        let sin_a = 1.0 / (1.2f64.powi(2) + 1.0).sqrt();
        for fi in f.iter() {
            assert!((fi - m * 9.81 / (3.0 * sin_a)).abs() < 1e-12, "{f}");
        }
        let res = g.resultant(&p, &f);
        assert!((res - Vector3::new(0.0, 0.0, m * 9.81)).norm() < 1e-12);
    }

    #[test]
    fn pulley_plane_is_singular_and_refused() {
        let g = default_geometry();
        let p = Vector3::new(0.0, 0.0, 2.0);
        assert!(g.condition_number(&p) > 1e12);
        let err = g
            .feasible_forces(&p, 0.7, 9.81, &Vector3::zeros(), 0.5, 50.0)
            .unwrap_err();
        assert!(matches!(err, WorkspaceError::Singular { .. }), "{err}");
        assert!(g.forces_for(&p, &Vector3::z()).is_none());
    }

    /// Cramer's rule on the unit matrix gives the forces LU gives, and
    /// refuses the singular poses alike.
    #[test]
    fn solve_unit_is_the_lu_solution() {
        let g = default_geometry();
        for p in [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.3, -0.2, 0.6),
            Vector3::new(-0.5, 0.4, 1.7),
        ] {
            let u = g.unit_matrix(&p);
            let f = Vector3::new(0.4, -1.1, 6.9);
            let lu = u.lu().solve(&f).unwrap();
            let cramer = CableGeometry::solve_unit(&u, &f).unwrap();
            assert!((lu - cramer).norm() < 1e-12 * lu.norm(), "{lu} vs {cramer}");
            assert!((u * cramer - f).norm() < 1e-12);
        }
        let flat = g.unit_matrix(&Vector3::new(0.0, 0.0, 2.0));
        assert_eq!(CableGeometry::solve_unit(&flat, &Vector3::z()), None);
        let nan = Matrix3::repeat(f64::NAN);
        assert_eq!(CableGeometry::solve_unit(&nan, &Vector3::z()), None);
    }

    #[test]
    fn point_outside_the_triangle_needs_a_pushing_cable() {
        let g = default_geometry();
        // Far outside the pulley triangle on -y: cable 1 (at +y) alone cannot
        // hold it; some cable would have to push.
        let p = Vector3::new(0.0, -1.5, 1.0);
        let err = g
            .feasible_forces(&p, 0.7, 9.81, &Vector3::zeros(), 0.5, 50.0)
            .unwrap_err();
        assert!(
            matches!(err, WorkspaceError::ForceOutOfRange { .. }),
            "{err}"
        );
    }

    #[test]
    fn condition_number_is_moderate_at_start() {
        let c = default_geometry().condition_number(&Vector3::new(0.0, 0.0, 1.0));
        assert!(c > 1.0 && c < 5.0, "cond = {c}");
    }

    proptest! {
        /// Inverse kinematics then direct kinematics returns the pose.
        #[test]
        fn ik_then_dk_returns_the_pose(x in -0.5..0.5f64, y in -0.5..0.5f64, z in 0.3..1.6f64,
                                       dx in -0.05..0.05f64, dy in -0.05..0.05f64, dz in -0.05..0.05f64) {
            let g = default_geometry();
            let p = Vector3::new(x, y, z);
            let l = g.cable_lengths(&p);
            let back = g.direct_kinematics(&l, &(p + Vector3::new(dx, dy, dz))).unwrap();
            prop_assert!((back - p).norm() < 1e-9, "{} vs {}", back, p);
        }

        /// The forces for a wanted force reproduce it.
        #[test]
        fn forces_for_reproduce_the_wanted_force(x in -0.4..0.4f64, y in -0.4..0.4f64, z in 0.3..1.6f64,
                                                fx in -5.0..5.0f64, fy in -5.0..5.0f64, fz in 0.0..20.0f64) {
            let g = default_geometry();
            let p = Vector3::new(x, y, z);
            let f = Vector3::new(fx, fy, fz);
            let t = g.forces_for(&p, &f).unwrap();
            prop_assert!((g.resultant(&p, &t) - f).norm() < 1e-9);
        }
    }
}
