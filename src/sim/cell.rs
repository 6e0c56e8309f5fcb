//! How a bin cell is set up (issue 15 item 7): the tote the simulated camera watches and how
//! the camera is mounted over it, as an installer would do it.
//!
//! - [`CellLayout::Pile`], the appliance's default: a heap of [`PILE_INSTANCES_MIN`]–
//!   [`PILE_INSTANCES_MAX`] parts dropped over the tote's centre
//!   ([`PILE_SPAWN_REGION_FRACTION`]), so parts lean on and occlude each other. The camera is
//!   mounted as near as the D415 allows: the pile's top ([`PILE_HEIGHT_DIAMETERS`] part
//!   diameters above the floor) stays [`MIN_Z_MARGIN_M`] beyond the sensor's Min-Z
//!   (`LcDepthParams::min_depth_m`, 0.45 m at 1280×720), or farther if a tote of
//!   [`PILE_TOTE_Y_DIAMETERS`] part diameters would not fit the image. The tote is the one
//!   that then fills [`FRAME_FILL`] of the image rows, [`TOTE_ASPECT`] long: for the library's
//!   40–75 mm parts a 0.61 × 0.41 m tote (a 600 × 400 Euro container) seen from 0.58–0.60 m
//!   (a 52 mm zigzag about 60–90 px across, depending on how it lies).
//! - [`CellLayout::Sparse`]: the datasets' tote ([`SceneParams::default`]): 8–12 parts lying
//!   apart in a 0.40 × 0.30 m tote, the camera 0.5–0.9 m above the floor, the tote filling
//!   under half of the image. Cheaper to simulate and reason about (fewer, unoccluded parts).
//!
//! Both keep every part inside the default LINE-2D template distances (0.45–0.95 m), so the
//! daemon's templates need no rebuild when the layout changes.

use super::camera::CameraParams;
use super::scene::SceneParams;
use crate::geometry::pinhole::Intrinsics;

/// Smallest tote the pile's camera framing asks for, in part diameters across the image rows.
pub const PILE_TOTE_Y_DIAMETERS: f64 = 6.0;
/// Tote length over width (a 600 × 400 Euro container).
pub const TOTE_ASPECT: f64 = 1.5;
/// Most of the image columns the tote's inner length may span.
pub const FRAME_FILL_X: f64 = 0.9;
/// Fraction of the image rows the tote's inner width spans at floor level (pile).
pub const FRAME_FILL: f64 = 0.9;
/// Wall height as a fraction of the tote's inner width (pile), at most [`MAX_WALL_HEIGHT_M`].
pub const PILE_WALL_HEIGHT_FRACTION: f64 = 0.4;
/// Highest tote wall, metres (the datasets' tote).
pub const MAX_WALL_HEIGHT_M: f64 = 0.15;
/// Fewest parts of a pile.
pub const PILE_INSTANCES_MIN: usize = 16;
/// Most parts of a pile.
pub const PILE_INSTANCES_MAX: usize = 20;
/// Fraction of the tote's free half-size the pile's parts are dropped over: small, so they
/// land on each other (the datasets' sparse tote uses 0.4).
pub const PILE_SPAWN_REGION_FRACTION: f64 = 0.15;
/// Highest the parts of a pile reach above the floor, in part diameters (the nearest depth
/// the camera must still measure).
pub const PILE_HEIGHT_DIAMETERS: f64 = 2.0;
/// Depth beyond the sensor's Min-Z kept for the pile's top, metres.
pub const MIN_Z_MARGIN_M: f64 = 0.02;
/// Relative spread of the mounting height between totes (a camera is remounted, not moved).
pub const MOUNT_HEIGHT_JITTER_REL: f64 = 0.02;
/// Largest lateral offset of the mount from the tote centre, metres (pile).
pub const MOUNT_LATERAL_OFFSET_M: f64 = 0.01;

/// A cell's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellLayout {
    /// A heap in a tote sized to the part, the camera framing the tote (the default).
    #[default]
    Pile,
    /// Parts lying apart in the datasets' tote, the camera far above it.
    Sparse,
}

impl CellLayout {
    /// Its name in configuration files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pile => "pile",
            Self::Sparse => "sparse",
        }
    }
}

/// Scene parameters of a cell with `layout` for a part of diameter `part_diameter_m`
/// (everything else as [`SceneParams::default`]).
pub fn cell_scene_params(layout: CellLayout, part_diameter_m: f64) -> SceneParams {
    let mut p = SceneParams::default();
    if layout == CellLayout::Sparse {
        return p;
    }
    let k = Intrinsics::d415_color_1280x720();
    let near_mount_m = p.lc.min_depth_m + MIN_Z_MARGIN_M + PILE_HEIGHT_DIAMETERS * part_diameter_m;
    let part_tote_mount_m = framing_height_m(PILE_TOTE_Y_DIAMETERS * part_diameter_m, &k);
    // The nominal height is the lowest of the jittered range.
    let low_m = near_mount_m.max(part_tote_mount_m);
    let nominal_m = low_m / (1.0 - MOUNT_HEIGHT_JITTER_REL);
    let rows_m = f64::from(k.height) * low_m / k.fy;
    let cols_m = f64::from(k.width) * low_m / k.fx;
    let tote = &mut p.drop.tote;
    tote.inner_size_y_m = FRAME_FILL * rows_m;
    tote.inner_size_x_m = (TOTE_ASPECT * tote.inner_size_y_m).min(FRAME_FILL_X * cols_m);
    tote.wall_height_m = (PILE_WALL_HEIGHT_FRACTION * tote.inner_size_y_m).min(MAX_WALL_HEIGHT_M);
    p.drop.instance_count_min = PILE_INSTANCES_MIN;
    p.drop.instance_count_max = PILE_INSTANCES_MAX;
    p.drop.spawn_region_fraction = PILE_SPAWN_REGION_FRACTION;
    p.camera = CameraParams {
        height_min_m: low_m,
        height_max_m: nominal_m * (1.0 + MOUNT_HEIGHT_JITTER_REL),
        lateral_offset_max_m: MOUNT_LATERAL_OFFSET_M,
        ..CameraParams::default()
    };
    p
}

/// Camera height above the floor at which a floor width of `width_m` spans [`FRAME_FILL`] of
/// the image rows of `k` (pinhole: rows = fy · width / height).
pub fn framing_height_m(width_m: f64, k: &Intrinsics) -> f64 {
    k.fy * width_m / (FRAME_FILL * f64::from(k.height))
}

/// Nearest and farthest camera-to-part distance of a cell, metres: what LINE-2D templates
/// must cover (the pile's top, or a part lying on the floor, to the floor, over the mounting
/// range).
pub fn working_distances_m(
    params: &SceneParams,
    part_diameter_m: f64,
    layout: CellLayout,
) -> (f64, f64) {
    let c = &params.camera;
    let (lo, hi) = (c.height_min_m.min(c.height_max_m), c.height_min_m.max(c.height_max_m));
    let reach = match layout {
        CellLayout::Pile => PILE_HEIGHT_DIAMETERS * part_diameter_m,
        CellLayout::Sparse => 0.0,
    };
    ((lo - reach).max(part_diameter_m), hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::place_camera;
    use nalgebra::Point3;

    /// Diameter of the library's zigzag, metres.
    const ZIGZAG_DIAMETER_M: f64 = 0.05235;

    #[test]
    fn sparse_is_the_dataset_tote() {
        let p = cell_scene_params(CellLayout::Sparse, ZIGZAG_DIAMETER_M);
        let d = SceneParams::default();
        assert_eq!(p.drop.tote.inner_size_x_m, d.drop.tote.inner_size_x_m);
        assert_eq!(p.camera.height_min_m, d.camera.height_min_m);
        assert_eq!(p.drop.instance_count_max, d.drop.instance_count_max);
    }

    #[test]
    fn pile_tote_fills_the_image_and_stays_beyond_min_z() {
        let p = cell_scene_params(CellLayout::Pile, ZIGZAG_DIAMETER_M);
        let t = &p.drop.tote;
        assert!(p.drop.instance_count_min > SceneParams::default().drop.instance_count_max);
        let (near, far) = working_distances_m(&p, ZIGZAG_DIAMETER_M, CellLayout::Pile);
        assert!(near >= p.lc.min_depth_m + MIN_Z_MARGIN_M - 1e-12, "pile top at {near} m");
        // The default templates cover the cell.
        assert_eq!(
            crate::linemod::templates::TemplateSetParams::distances_covering(near, far),
            crate::linemod::templates::TemplateSetParams::default().distances_m
        );
        for seed in 0..10 {
            let cam = place_camera(&p.camera, seed);
            let k = &cam.intrinsics;
            let row = |y: f64| k.project(&(cam.cam_t_world * Point3::new(0.0, y, 0.0))).unwrap().y;
            let rows = (row(-t.inner_size_y_m / 2.0) - row(t.inner_size_y_m / 2.0)).abs();
            let fill = rows / f64::from(k.height);
            assert!((0.8..=0.92).contains(&fill), "seed {seed}: floor spans {fill:.2} of the rows");
            for (x, y) in [(-1.0, -1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, 1.0)] {
                let q = cam.cam_t_world
                    * Point3::new(x * t.inner_size_x_m / 2.0, y * t.inner_size_y_m / 2.0, 0.0);
                let px = k.project(&q).unwrap();
                assert!(px.x > 0.0 && px.x < f64::from(k.width), "seed {seed}: corner u {}", px.x);
            }
        }
    }

    #[test]
    fn big_parts_get_a_bigger_tote_and_a_higher_camera() {
        let small = cell_scene_params(CellLayout::Pile, ZIGZAG_DIAMETER_M);
        let big = cell_scene_params(CellLayout::Pile, 0.15);
        assert!(big.drop.tote.inner_size_y_m >= PILE_TOTE_Y_DIAMETERS * 0.15 * 0.999);
        assert!(big.camera.height_min_m > small.camera.height_min_m);
        assert!(big.drop.tote.wall_height_m <= MAX_WALL_HEIGHT_M);
    }

    #[test]
    fn sparse_keeps_the_default_templates() {
        let p = cell_scene_params(CellLayout::Sparse, ZIGZAG_DIAMETER_M);
        let (near, far) = working_distances_m(&p, ZIGZAG_DIAMETER_M, CellLayout::Sparse);
        assert_eq!(
            crate::linemod::templates::TemplateSetParams::distances_covering(near, far),
            crate::linemod::templates::TemplateSetParams::default().distances_m
        );
    }
}
