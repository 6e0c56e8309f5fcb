//! Collision constraint L_C (paper §III-B-1, DESIGN §5.1): `L_C(i, j) = sum(gⁱ ∘ gʲ) /
//! sum(gⁱ)`, the fraction of object i's occupancy grid that lies inside object j's, for the
//! two posed models on a common voxel grid.
//!
//! Each model's solid occupancy is precomputed once ([`crate::geometry::model::VoxelGrid`],
//! voxel ≈ 1.5 mm). The common grid is j's: the centres of i's occupied voxels are carried into
//! j's model frame (`obj_j_T_cam · cam_T_obj_i`) and looked up in j's grid, so `sum(gⁱ ∘ gʲ)`
//! counts i's voxels whose centre falls in an occupied voxel of j. The paper's threshold is 0
//! (any overlap rejects); the depth noise of a resting contact and the voxelization would make
//! touching parts overlap by a voxel layer, so j's grid is first **eroded by the tolerance**
//! ([`DEFAULT_COLLISION_TOLERANCE_M`]): only penetration deeper than the tolerance counts, and
//! then threshold 0 applies as in the paper.

use nalgebra::{Isometry3, Point3};

use crate::geometry::model::VoxelGrid;

/// Default penetration tolerance, m: one voxel of the default grid (1.5 mm). Parts resting on
/// each other touch; with LC depth noise of about 1 mm and 1.5 mm voxels, an exact contact
/// is often estimated 1–2 mm deep.
pub const DEFAULT_COLLISION_TOLERANCE_M: f64 = 0.0015;

/// The occupancy of one model prepared for L_C.
#[derive(Debug, Clone)]
pub struct CollisionModel {
    /// Centres of the occupied voxels, model frame, m.
    centres: Vec<Point3<f64>>,
    /// The grid eroded by the tolerance (occupied = deeper inside than the tolerance).
    eroded: VoxelGrid,
    /// Radius of a sphere about the model origin containing every voxel, m.
    radius_m: f64,
}

/// Erodes an occupancy grid by `layers` voxel layers (6-neighbourhood, the grid border counts
/// as outside).
fn erode(grid: &VoxelGrid, layers: usize) -> VoxelGrid {
    let [nx, ny, nz] = grid.dims;
    let mut cur = grid.occupied.clone();
    for _ in 0..layers {
        let prev = cur.clone();
        let at = |i: isize, j: isize, k: isize| -> bool {
            i >= 0
                && j >= 0
                && k >= 0
                && (i as usize) < nx
                && (j as usize) < ny
                && (k as usize) < nz
                && prev[grid.index([i as usize, j as usize, k as usize])]
        };
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let idx = grid.index([i, j, k]);
                    if !prev[idx] {
                        continue;
                    }
                    let (a, b, c) = (i as isize, j as isize, k as isize);
                    let inner = at(a - 1, b, c)
                        && at(a + 1, b, c)
                        && at(a, b - 1, c)
                        && at(a, b + 1, c)
                        && at(a, b, c - 1)
                        && at(a, b, c + 1);
                    cur[idx] = inner;
                }
            }
        }
    }
    VoxelGrid { occupied: cur, ..grid.clone() }
}

impl CollisionModel {
    /// Prepares a model's grid: voxel centres, and the grid eroded by
    /// `ceil(tolerance_m / pitch)` layers (0 layers for a zero tolerance).
    pub fn new(grid: &VoxelGrid, tolerance_m: f64) -> Self {
        let centres = grid.centres();
        let radius_m = centres.iter().map(|c| c.coords.norm()).fold(0.0, f64::max) + grid.pitch_m;
        let layers =
            if tolerance_m > 0.0 { (tolerance_m / grid.pitch_m).ceil() as usize } else { 0 };
        Self { centres, eroded: erode(grid, layers), radius_m }
    }

    /// Occupied voxels.
    pub fn voxel_count(&self) -> usize {
        self.centres.len()
    }

    /// Bounding radius about the model origin, m.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }
}

/// `L_C(i, j)` (module docs) in [0, 1]: 0 when the bounding spheres are apart (no voxel is
/// tested) or i has no voxel.
pub fn collision_loss(
    i: &CollisionModel,
    cam_t_i: &Isometry3<f64>,
    j: &CollisionModel,
    cam_t_j: &Isometry3<f64>,
) -> f64 {
    let gap = (cam_t_i.translation.vector - cam_t_j.translation.vector).norm();
    if i.centres.is_empty() || gap > i.radius_m + j.radius_m {
        return 0.0;
    }
    let j_t_i = cam_t_j.inv_mul(cam_t_i);
    let hits = i.centres.iter().filter(|c| j.eroded.is_occupied_at(&(j_t_i * *c))).count();
    hits as f64 / i.centres.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::cuboid;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn boxed(size_m: f64, pitch_m: f64) -> VoxelGrid {
        VoxelGrid::from_mesh(&cuboid(size_m, size_m, size_m), pitch_m).unwrap()
    }

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    }

    #[test]
    fn two_overlapping_boxes_overlap_by_their_shared_volume() {
        // Two 20 mm cubes, the second shifted by 10 mm along x: half of each lies in the other.
        let g = boxed(0.02, 0.001);
        let m = CollisionModel::new(&g, 0.0);
        let a = at(0.0, 0.0, 0.5);
        let b = at(0.01, 0.0, 0.5);
        let l = collision_loss(&m, &a, &m, &b);
        assert!((l - 0.5).abs() < 0.06, "L_C = {l}");
        // Symmetric for equal boxes; disjoint boxes do not collide; identical poses fully.
        assert!((collision_loss(&m, &b, &m, &a) - l).abs() < 1e-9);
        assert_eq!(collision_loss(&m, &a, &m, &at(0.03, 0.0, 0.5)), 0.0);
        assert!((collision_loss(&m, &a, &m, &a) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn contact_within_the_tolerance_is_not_a_collision() {
        let g = boxed(0.02, 0.001);
        let strict = CollisionModel::new(&g, 0.0);
        let tolerant = CollisionModel::new(&g, 0.0015);
        let a = at(0.0, 0.0, 0.5);
        // 1 mm interpenetration: a collision without tolerance, none with 1.5 mm.
        let b = at(0.019, 0.0, 0.5);
        assert!(collision_loss(&strict, &a, &strict, &b) > 0.0);
        assert_eq!(collision_loss(&tolerant, &a, &tolerant, &b), 0.0);
        // 5 mm interpenetration collides either way.
        let c = at(0.015, 0.0, 0.5);
        assert!(collision_loss(&tolerant, &a, &tolerant, &c) > 0.05);
        // Rotations are honoured: a cube rotated 45° about z reaches √2·10 mm along x.
        let r = Isometry3::from_parts(
            Translation3::new(0.023, 0.0, 0.5),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_4),
        );
        assert!(collision_loss(&strict, &a, &strict, &r) > 0.0);
        assert_eq!(collision_loss(&strict, &a, &strict, &at(0.023, 0.0, 0.5)), 0.0);
    }
}
