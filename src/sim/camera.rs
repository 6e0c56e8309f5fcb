//! Sim camera placement (DESIGN.md §4): a D415 looking down at the tote from 0.5–0.9 m, with
//! seeded tilt, lateral offset, roll and a small perturbation of the colour intrinsics.
//!
//! Camera frame: OpenCV (x right, y down, z forward). World frame: that of [`super::drop`]
//! (z up, tote inner floor centre at the origin).

use nalgebra::{Isometry3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::pinhole::Intrinsics;

/// Placement and intrinsics jitter.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraParams {
    /// Lowest camera height above the tote's inner floor, metres.
    pub height_min_m: f64,
    /// Highest camera height above the tote's inner floor, metres.
    pub height_max_m: f64,
    /// Largest tilt of the optical axis from straight down, radians (uniform direction).
    pub tilt_max_rad: f64,
    /// Largest lateral offset of the camera centre from above the tote centre, metres (per axis).
    pub lateral_offset_max_m: f64,
    /// Largest roll about the optical axis, radians.
    pub roll_max_rad: f64,
    /// Largest relative perturbation of fx, fy (uniform, e.g. 0.01 = ±1 %).
    pub focal_jitter_rel: f64,
    /// Largest perturbation of cx, cy, pixels.
    pub principal_jitter_px: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            height_min_m: 0.5,
            height_max_m: 0.9,
            tilt_max_rad: 3f64.to_radians(),
            lateral_offset_max_m: 0.02,
            roll_max_rad: 3f64.to_radians(),
            focal_jitter_rel: 0.01,
            principal_jitter_px: 4.0,
        }
    }
}

/// A placed camera.
#[derive(Debug, Clone, PartialEq)]
pub struct SimCamera {
    /// World → camera (OpenCV camera frame).
    pub cam_t_world: Isometry3<f64>,
    /// Colour intrinsics (1280×720).
    pub intrinsics: Intrinsics,
    /// Camera centre height above the inner floor, metres.
    pub height_m: f64,
}

/// Places the camera for a seed. The nominal pose looks straight down with image x along world
/// x and image y along −world y; then tilt (random axis in the floor plane), roll and offset.
pub fn place_camera(params: &CameraParams, seed: u64) -> SimCamera {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = if params.height_min_m <= params.height_max_m {
        (params.height_min_m, params.height_max_m)
    } else {
        (params.height_max_m, params.height_min_m)
    };
    let height_m = rng.random_range(lo..=hi);
    let off = params.lateral_offset_max_m.abs();
    let centre = Vector3::new(rng.random_range(-off..=off), rng.random_range(-off..=off), height_m);
    // Columns: camera axes in world coordinates.
    let world_r_nominal = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        Vector3::x(),
        -Vector3::y(),
        -Vector3::z(),
    ]));
    let tilt = params.tilt_max_rad.abs() * rng.random::<f64>().sqrt();
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt_axis = Unit::new_normalize(Vector3::new(azimuth.cos(), azimuth.sin(), 0.0));
    let roll_max = params.roll_max_rad.abs();
    let roll = rng.random_range(-roll_max..=roll_max);
    let world_r_cam = UnitQuaternion::from_axis_angle(&tilt_axis, tilt)
        * UnitQuaternion::from_rotation_matrix(&world_r_nominal)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    let world_t_cam = Isometry3::from_parts(Translation3::from(centre), world_r_cam);
    let nominal = Intrinsics::d415_color_1280x720();
    let f = params.focal_jitter_rel.abs();
    let c = params.principal_jitter_px.abs();
    let mut intrinsics = nominal;
    intrinsics.fx = nominal.fx * (1.0 + rng.random_range(-f..=f));
    intrinsics.fy = nominal.fy * (1.0 + rng.random_range(-f..=f));
    intrinsics.cx = nominal.cx + rng.random_range(-c..=c);
    intrinsics.cy = nominal.cy + rng.random_range(-c..=c);
    SimCamera { cam_t_world: world_t_cam.inverse(), intrinsics, height_m }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn camera_looks_down_at_the_tote_and_is_seeded() {
        let params = CameraParams::default();
        for seed in 0..20 {
            let cam = place_camera(&params, seed);
            assert!((0.5..=0.9).contains(&cam.height_m));
            let world_t_cam = cam.cam_t_world.inverse();
            let axis = world_t_cam.rotation * Vector3::z();
            let tilt = axis.angle(&-Vector3::z());
            assert!(tilt <= params.tilt_max_rad + 1e-9, "tilt {tilt}");
            // The tote centre projects near the image centre, most of its floor inside the image
            // (at 0.5 m the 0.30 m side spans 546 of 720 rows before jitter).
            let k = &cam.intrinsics;
            let c = k.project(&(cam.cam_t_world * Point3::origin())).unwrap();
            assert!((c.x - k.cx).abs() < 150.0 && (c.y - k.cy).abs() < 150.0);
            for (x, y) in [(-0.18, -0.12), (0.18, 0.12), (0.18, -0.12), (-0.18, 0.12)] {
                let p = k.project(&(cam.cam_t_world * Point3::new(x, y, 0.0))).unwrap();
                assert!(
                    p.x > 0.0 && p.x < f64::from(k.width) && p.y > 0.0 && p.y < f64::from(k.height)
                );
            }
            assert!((k.fx / Intrinsics::d415_color_1280x720().fx - 1.0).abs() <= 0.01 + 1e-12);
        }
        assert_eq!(place_camera(&params, 5), place_camera(&params, 5));
        assert_ne!(place_camera(&params, 5), place_camera(&params, 6));
    }
}
