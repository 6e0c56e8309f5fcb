//! Pick points of the library parts (issue 15 item 3): where and along which axis a gripper
//! takes each part. A part lying in a tote rests on its broad faces, so every library part
//! is grasped at the centre of its bounding box along its thinnest bounding-box axis, from
//! either side (the grasp frame's +z is the approach direction, so the two grasps approach
//! along −axis and +axis). Both are valid for every representative of the part's symmetry
//! class: the library's symmetry axes are the model axes, and a rotation about the thin axis
//! or a flip across it maps the two grasps onto each other. User CAD models get theirs from
//! `[[pick.part]]` in the config instead.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::Part;

/// The grasps `obj_t_grasp` of `part` (two, opposite approaches).
pub fn grasp_points(part: &Part) -> Vec<Isometry3<f64>> {
    let v = &part.mesh.vertices;
    let Some(first) = v.first() else {
        return Vec::new();
    };
    let (mut lo, mut hi): (Point3<f64>, Point3<f64>) = (*first, *first);
    for p in v {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let extent = hi - lo;
    let thin = (0..3).min_by(|&a, &b| extent[a].total_cmp(&extent[b])).unwrap_or(2);
    let mut axis = Vector3::zeros();
    axis[thin] = 1.0;
    let centre = Translation3::from(nalgebra::center(&lo, &hi).coords);
    [-axis, axis]
        .iter()
        .map(|a| {
            // Antiparallel to +z has no unique shortest rotation: a half turn about x.
            let flip = || UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let r = UnitQuaternion::rotation_between(&Vector3::z(), a).unwrap_or_else(flip);
            Isometry3::from_parts(centre, r)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_library_part_has_two_opposite_grasps_along_its_thin_axis() {
        for name in super::super::PART_NAMES {
            let part = super::super::by_name(name).unwrap();
            let g = grasp_points(&part);
            assert_eq!(g.len(), 2, "{name}");
            let a0 = g[0].rotation * Vector3::z();
            let a1 = g[1].rotation * Vector3::z();
            assert!((a0 + a1).norm() < 1e-9, "{name}: {a0:?} {a1:?}");
            assert!((g[0].translation.vector - g[1].translation.vector).norm() < 1e-12);
        }
    }
}
