//! Tote geometry: floor and four walls as boxes, plus a ground slab around it.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};

use super::DropError;
use crate::geometry::mesh::TriMesh;

/// Tote dimensions (a typical small-parts bin).
#[derive(Debug, Clone, PartialEq)]
pub struct ToteParams {
    /// Inner size along world x, metres.
    pub inner_size_x_m: f64,
    /// Inner size along world y, metres.
    pub inner_size_y_m: f64,
    /// Wall height above the inner floor, metres.
    pub wall_height_m: f64,
    /// Wall thickness, metres.
    pub wall_thickness_m: f64,
    /// Floor thickness, metres.
    pub floor_thickness_m: f64,
    /// Half size of the square ground slab the tote stands on (renderer background), metres.
    pub ground_half_size_m: f64,
}

impl Default for ToteParams {
    fn default() -> Self {
        Self {
            inner_size_x_m: 0.40,
            inner_size_y_m: 0.30,
            wall_height_m: 0.15,
            wall_thickness_m: 0.01,
            floor_thickness_m: 0.01,
            ground_half_size_m: 1.0,
        }
    }
}

/// Largest accepted tote dimension, metres.
const MAX_TOTE_SIZE_M: f64 = 10.0;

impl ToteParams {
    pub(super) fn validate(&self) -> Result<(), DropError> {
        let fields = [
            ("inner_size_x_m", self.inner_size_x_m),
            ("inner_size_y_m", self.inner_size_y_m),
            ("wall_height_m", self.wall_height_m),
            ("wall_thickness_m", self.wall_thickness_m),
            ("floor_thickness_m", self.floor_thickness_m),
            ("ground_half_size_m", self.ground_half_size_m),
        ];
        for (field, value) in fields {
            if !(value.is_finite() && value > 0.0 && value <= MAX_TOTE_SIZE_M) {
                return Err(DropError::Param {
                    field,
                    value,
                    reason: "expected a positive size up to 10 m",
                });
            }
        }
        Ok(())
    }
}

/// One solid box of the tote, world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ToteBox {
    /// Pose of the box centre (axis-aligned: rotation identity).
    pub world_t_box: Isometry3<f64>,
    /// Half extents, metres.
    pub half_extents_m: Vector3<f64>,
}

/// The tote: inner floor top at z = 0 centred at the origin; boxes = floor, 4 walls.
#[derive(Debug, Clone, PartialEq)]
pub struct Tote {
    /// Its dimensions.
    pub params: ToteParams,
    /// Floor then walls (−x, +x, −y, +y): the colliders of the drop.
    pub boxes: Vec<ToteBox>,
}

impl Tote {
    /// Builds the boxes of a tote.
    pub fn new(params: &ToteParams) -> Self {
        let (ix, iy) = (0.5 * params.inner_size_x_m, 0.5 * params.inner_size_y_m);
        let (t, f, h) = (params.wall_thickness_m, params.floor_thickness_m, params.wall_height_m);
        let b = |x: f64, y: f64, z: f64, hx: f64, hy: f64, hz: f64| ToteBox {
            world_t_box: Isometry3::from_parts(Translation3::new(x, y, z), Default::default()),
            half_extents_m: Vector3::new(hx, hy, hz),
        };
        let wall_z = 0.5 * (h - f);
        let wall_hz = 0.5 * (h + f);
        let boxes = vec![
            b(0.0, 0.0, -0.5 * f, ix + t, iy + t, 0.5 * f),
            b(-ix - 0.5 * t, 0.0, wall_z, 0.5 * t, iy + t, wall_hz),
            b(ix + 0.5 * t, 0.0, wall_z, 0.5 * t, iy + t, wall_hz),
            b(0.0, -iy - 0.5 * t, wall_z, ix, 0.5 * t, wall_hz),
            b(0.0, iy + 0.5 * t, wall_z, ix, 0.5 * t, wall_hz),
        ];
        Self { params: params.clone(), boxes }
    }

    /// Whether a world point lies inside the inner box (floor to wall top), with tolerance.
    pub fn contains(&self, p: &Point3<f64>, tolerance_m: f64) -> bool {
        self.violation_m(p) <= tolerance_m
    }

    /// How far a world point lies outside the inner volume (below the floor or beyond a wall
    /// plane), metres; 0 inside. Height above the walls is not a violation.
    pub fn violation_m(&self, p: &Point3<f64>) -> f64 {
        let (ix, iy) = (0.5 * self.params.inner_size_x_m, 0.5 * self.params.inner_size_y_m);
        [p.x.abs() - ix, p.y.abs() - iy, -p.z].into_iter().fold(0.0_f64, f64::max)
    }

    /// Floor, walls and ground slab (top at z = −floor thickness) as one outward-oriented mesh
    /// for the renderer.
    pub fn mesh(&self) -> TriMesh {
        let mut mesh = TriMesh::default();
        for b in &self.boxes {
            mesh.append(&box_mesh(&b.world_t_box, &b.half_extents_m));
        }
        let g = self.params.ground_half_size_m;
        let slab_half_m = 0.5 * self.params.floor_thickness_m;
        let ground = Isometry3::translation(0.0, 0.0, -self.params.floor_thickness_m - slab_half_m);
        mesh.append(&box_mesh(&ground, &Vector3::new(g, g, slab_half_m)));
        mesh
    }
}

/// An axis-aligned (in its own frame) closed box mesh, counter-clockwise from outside.
fn box_mesh(world_t_box: &Isometry3<f64>, h: &Vector3<f64>) -> TriMesh {
    crate::geometry::primitives::cuboid(2.0 * h.x, 2.0 * h.y, 2.0 * h.z).transformed(world_t_box)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tote_mesh_is_closed_per_box_and_inner_floor_at_zero() {
        let tote = Tote::new(&ToteParams::default());
        assert_eq!(tote.boxes.len(), 5);
        let floor = &tote.boxes[0];
        assert!((floor.world_t_box.translation.z + floor.half_extents_m.z).abs() < 1e-12);
        let mesh = tote.mesh();
        assert_eq!(mesh.triangles.len(), 6 * 12);
        assert!(mesh.topology().is_watertight());
        assert!(mesh.signed_volume() > 0.0);
        assert!(tote.contains(&Point3::new(0.19, 0.14, 0.01), 0.0));
        assert!(!tote.contains(&Point3::new(0.21, 0.0, 0.01), 0.005));
        assert!((tote.violation_m(&Point3::new(0.0, 0.0, -0.002)) - 0.002).abs() < 1e-12);
    }
}
