//! Whether the gripper can reach a grasp (issue 15 item 3): the gripper is a cylinder of
//! [`Gripper::radius_m`] along the approach axis, from the grasp point back
//! [`Gripper::length_m`]; it must stay inside the tote's walls ([`BinBox`], below its rim)
//! and clear of the other posed instances' model voxels. Frames: everything in the robot
//! base frame, +z up.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Default gripper radius, metres (a 20 mm suction cup or a slim two-finger hand).
pub const DEFAULT_GRIPPER_RADIUS_M: f64 = 0.01;
/// Default gripper length checked behind the grasp, metres.
pub const DEFAULT_GRIPPER_LENGTH_M: f64 = 0.15;
/// Default edge of the voxels the other instances are reduced to, metres.
pub const DEFAULT_VOXEL_M: f64 = 0.003;
/// Samples per gripper radius along the axis when checking the walls.
const WALL_SAMPLES_PER_RADIUS: f64 = 2.0;

/// The tote interior in the robot base frame (axis-aligned), metres. Poses whose origin is
/// outside are never offered; the gripper must stay inside below `max_m[2]` (the rim).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BinBox {
    /// Lower corner (x, y, floor z), metres.
    pub min_m: [f64; 3],
    /// Upper corner (x, y, rim z), metres. The gripper must stay inside the walls and above
    /// the floor below the rim.
    pub max_m: [f64; 3],
}

impl BinBox {
    /// Whether `p` is inside (borders included).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min_m[k] && p[k] <= self.max_m[k])
    }

    /// Whether a disc of radius `r` around `p` (in x, y) is inside the walls and above the
    /// floor, or `p` is above the rim.
    fn clears_walls(&self, p: &Point3<f64>, r: f64) -> bool {
        p.z > self.max_m[2]
            || (p.z >= self.min_m[2]
                && (0..2).all(|k| p[k] - r >= self.min_m[k] && p[k] + r <= self.max_m[k]))
    }
}

/// The gripper as a cylinder along its approach axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gripper {
    /// Radius, metres; default [`DEFAULT_GRIPPER_RADIUS_M`].
    pub radius_m: f64,
    /// Length behind the grasp point, metres; default [`DEFAULT_GRIPPER_LENGTH_M`].
    pub length_m: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Self { radius_m: DEFAULT_GRIPPER_RADIUS_M, length_m: DEFAULT_GRIPPER_LENGTH_M }
    }
}

/// What blocks an approach.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blocked {
    /// The cylinder crosses a tote wall.
    Wall,
    /// The cylinder contains a voxel of another instance.
    Neighbour,
}

impl Gripper {
    /// Checks the cylinder from `grasp_m` back along `-approach` (unit, the direction the
    /// gripper moves in) against `bin` and the `obstacles` (base-frame points of the other
    /// instances).
    ///
    /// # Errors
    /// What blocks it.
    pub fn check(
        &self,
        grasp_m: &Point3<f64>,
        approach: &Vector3<f64>,
        bin: Option<&BinBox>,
        obstacles: &[Point3<f64>],
    ) -> Result<(), Blocked> {
        let back = -approach;
        if let Some(bin) = bin {
            let step = self.radius_m / WALL_SAMPLES_PER_RADIUS;
            let n = (self.length_m / step).ceil() as usize;
            for k in 0..=n {
                let s = (k as f64 * step).min(self.length_m);
                if !bin.clears_walls(&(grasp_m + back * s), self.radius_m) {
                    return Err(Blocked::Wall);
                }
            }
        }
        let r2 = self.radius_m * self.radius_m;
        let hit = obstacles.iter().any(|q| {
            let d = q - grasp_m;
            let s = d.dot(&back);
            s >= 0.0 && s <= self.length_m && (d - back * s).norm_squared() < r2
        });
        if hit {
            return Err(Blocked::Neighbour);
        }
        Ok(())
    }
}

/// `points` reduced to one per occupied voxel of edge `voxel_m` (the voxel's first point).
pub fn voxelize(points: &[Point3<f64>], voxel_m: f64) -> Vec<Point3<f64>> {
    let mut seen = std::collections::BTreeSet::new();
    points
        .iter()
        .filter(|p| {
            let key = [0, 1, 2].map(|k| (p[k] / voxel_m).floor() as i64);
            seen.insert(key)
        })
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walls_and_neighbours_block_the_cylinder() {
        let g = Gripper { radius_m: 0.01, length_m: 0.1 };
        let bin = BinBox { min_m: [-0.1, -0.1, 0.0], max_m: [0.1, 0.1, 0.05] };
        let down = Vector3::new(0.0, 0.0, -1.0);
        assert_eq!(g.check(&Point3::new(0.0, 0.0, 0.01), &down, Some(&bin), &[]), Ok(()));
        // 5 mm from a wall: the 10 mm cylinder crosses it.
        let near_wall = Point3::new(0.095, 0.0, 0.01);
        assert_eq!(g.check(&near_wall, &down, Some(&bin), &[]), Err(Blocked::Wall));
        // Tilted 45°: the cylinder leaves through the wall below the rim.
        let tilted = Vector3::new(-1.0, 0.0, -1.0).normalize();
        assert_eq!(
            g.check(&Point3::new(0.05, 0.0, 0.0), &tilted, Some(&bin), &[]),
            Err(Blocked::Wall)
        );
        // Approaching from below: the cylinder goes through the floor.
        let up = Vector3::new(0.0, 0.0, 1.0);
        assert_eq!(g.check(&Point3::new(0.0, 0.0, 0.01), &up, Some(&bin), &[]), Err(Blocked::Wall));
        // A neighbour's voxel 3 cm above the grasp, on the axis, blocks; one beside does not.
        let above = [Point3::new(0.0, 0.0, 0.04)];
        let beside = [Point3::new(0.03, 0.0, 0.04)];
        let p = Point3::new(0.0, 0.0, 0.01);
        assert_eq!(g.check(&p, &down, Some(&bin), &above), Err(Blocked::Neighbour));
        assert_eq!(g.check(&p, &down, Some(&bin), &beside), Ok(()));
        // Below the grasp (under the part) is no obstacle.
        assert_eq!(g.check(&p, &down, None, &[Point3::new(0.0, 0.0, 0.0)]), Ok(()));
    }

    #[test]
    fn voxelize_keeps_one_point_per_voxel() {
        let pts =
            [Point3::new(0.0, 0.0, 0.0), Point3::new(0.001, 0.0, 0.0), Point3::new(0.01, 0.0, 0.0)];
        assert_eq!(voxelize(&pts, 0.003).len(), 2);
    }
}
