//! Pose overlays for the dashboard (issue 15 item 6): the rendered contours of posed models
//! drawn on a colour image, coloured by score, doubtful poses in their own colour, and the
//! next pick highlighted (thicker contour) with its grasp axis.
//!
//! Pure image code: it knows meshes, poses and intrinsics, nothing of results, picks or HTTP
//! (the server maps a scene's results and next pick to [`OverlayObject`]s and a
//! [`GraspMarker`]). All posed objects are rendered together, so each contour is the outline
//! of what is visible of that model given the others ([`RenderOutput::edges`]).
//!
//! Colours:
//! - score: the red–yellow–green ramp of [`score_colour`] (0 = red, 0.5 = yellow, 1 = green);
//!   the dashboard's legend shows the same ramp;
//! - doubtful (a grasp failed there; the next-pick policy skips it): [`DOUBTFUL_RGB`];
//! - the next pick: contour [`NEXT_PICK_CONTOUR_PX`] thick instead of
//!   [`CONTOUR_PX`], and the grasp axis in [`GRASP_AXIS_RGB`]: a line from the projected grasp
//!   point back along the approach axis (grasp frame −z, towards the pre-grasp) with a dot of
//!   [`GRASP_POINT_RADIUS_PX`] on the grasp point.

use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Point2, Point3, Vector3};

use super::viz::{draw_contours, score_colour};
use super::{RenderError, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer};
use crate::geometry::{InstanceId, Intrinsics, NO_INSTANCE};

/// Contour thickness of an ordinary pose, px.
pub const CONTOUR_PX: u32 = 3;
/// Contour thickness of the next pick, px.
pub const NEXT_PICK_CONTOUR_PX: u32 = 5;
/// Colour of a doubtful pose's contour (magenta: off the score ramp).
pub const DOUBTFUL_RGB: [u8; 3] = [230, 60, 230];
/// Colour of the grasp axis and grasp point (cyan: off the score ramp).
pub const GRASP_AXIS_RGB: [u8; 3] = [40, 230, 255];
/// Thickness of the grasp axis line, px.
pub const GRASP_AXIS_PX: u32 = 3;
/// Radius of the dot on the projected grasp point, px.
pub const GRASP_POINT_RADIUS_PX: u32 = 5;
/// A line longer than this many image perimeters (an end point near the camera plane
/// projects far away) is not drawn.
const MAX_LINE_IMAGE_PERIMETERS: f64 = 2.0;
/// Default length of the drawn approach axis, metres (a few centimetres: visible at the
/// D415's working distance without covering the neighbours).
pub const DEFAULT_GRASP_AXIS_LENGTH_M: f64 = 0.05;

/// How one posed object is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OverlayStyle {
    /// A pose with its score in [0, 1] (coloured by [`score_colour`]).
    Scored(f64),
    /// A doubtful pose ([`DOUBTFUL_RGB`]).
    Doubtful,
}

impl OverlayStyle {
    /// The contour colour.
    pub fn colour(self) -> [u8; 3] {
        match self {
            Self::Scored(s) => score_colour(if s.is_finite() { s } else { 0.0 }),
            Self::Doubtful => DOUBTFUL_RGB,
        }
    }
}

/// One posed model to outline.
#[derive(Debug, Clone, Copy)]
pub struct OverlayObject<'a> {
    /// Its render mesh.
    pub mesh: &'a RenderMesh,
    /// Its pose in the colour camera frame.
    pub cam_t_obj: Isometry3<f64>,
    /// Its colour.
    pub style: OverlayStyle,
    /// The next pick: drawn [`NEXT_PICK_CONTOUR_PX`] thick.
    pub next_pick: bool,
}

/// The grasp of the next pick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspMarker {
    /// The grasp pose in the colour camera frame; the gripper approaches along its +z.
    pub cam_t_grasp: Isometry3<f64>,
    /// Length of the drawn axis, metres.
    pub axis_length_m: f64,
}

impl GraspMarker {
    /// The projected grasp point and the projected end of the approach axis (the grasp point
    /// moved back along −z by [`GraspMarker::axis_length_m`]); `None` when either lies
    /// behind the camera.
    pub fn projected(&self, k: &Intrinsics) -> Option<(Point2<f64>, Point2<f64>)> {
        let at = self.cam_t_grasp * Point3::origin();
        let back = self.cam_t_grasp * Point3::from(-Vector3::z() * self.axis_length_m);
        Some((k.project(&at)?, k.project(&back)?))
    }
}

/// Draws `objects` (and `grasp`) onto `img`, an image of the camera `k` (same size).
///
/// # Errors
/// The renderer's: invalid intrinsics, size or a non-finite pose.
pub fn draw_pose_overlay(
    img: &mut RgbImage,
    k: &Intrinsics,
    objects: &[OverlayObject<'_>],
    grasp: Option<&GraspMarker>,
    renderer: &mut Renderer,
) -> Result<(), RenderError> {
    if !objects.is_empty() {
        let instances: Vec<RenderInstance<'_>> = objects
            .iter()
            .map(|o| RenderInstance { mesh: o.mesh, cam_t_obj: o.cam_t_obj })
            .collect();
        let params = RenderParams { normals: false, ..RenderParams::default() };
        let out = renderer.render(
            &RenderInput { intrinsics: *k, instances: &instances, window: None },
            &params,
        )?;
        // Ordinary contours first, the next pick's thick one last (on top).
        for next in [false, true] {
            let colours: Vec<Option<[u8; 3]>> =
                objects.iter().map(|o| (o.next_pick == next).then(|| o.style.colour())).collect();
            let px = if next { NEXT_PICK_CONTOUR_PX } else { CONTOUR_PX };
            draw_contours(img, out, &colours, px);
        }
    }
    if let Some((at, back)) = grasp.and_then(|g| g.projected(k)) {
        draw_line(img, at, back, GRASP_AXIS_PX, GRASP_AXIS_RGB);
        draw_disc(img, at, GRASP_POINT_RADIUS_PX, GRASP_AXIS_RGB);
    }
    Ok(())
}

/// Weight of an instance's colour over the image in [`draw_mask_layer`] by default.
pub const MASK_LAYER_ALPHA: f32 = 0.45;

/// Tints each instance of `masks` (`width × height` of `img`, [`NO_INSTANCE`] = none) in its
/// own colour ([`super::viz::instance_colour`]) with weight `alpha`, and draws its boundary
/// (a pixel whose 4-neighbour belongs to another instance or none) in full colour: the
/// segmentation layer under the pose contours.
pub fn draw_mask_layer(img: &mut RgbImage, masks: &[InstanceId], alpha: f32) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if masks.len() != w * h {
        return;
    }
    for (p, &id) in masks.iter().enumerate() {
        if id == NO_INSTANCE {
            continue;
        }
        let (x, y) = (p % w, p / w);
        let boundary = (x == 0 || masks[p - 1] != id)
            || (x + 1 == w || masks[p + 1] != id)
            || (y == 0 || masks[p - w] != id)
            || (y + 1 == h || masks[p + w] != id);
        let c = super::viz::instance_colour(id);
        let a = if boundary { 1.0 } else { alpha };
        let px = img.get_pixel_mut(x as u32, y as u32);
        for ch in 0..3 {
            px[ch] = (a * f32::from(c[ch]) + (1.0 - a) * f32::from(px[ch])).round() as u8;
        }
    }
}

/// Sets the pixels within `radius_px` of `centre` (pixel-centre convention) to `colour`.
pub fn draw_disc(img: &mut RgbImage, centre: Point2<f64>, radius_px: u32, colour: [u8; 3]) {
    let r = f64::from(radius_px);
    let (w, h) = (f64::from(img.width()), f64::from(img.height()));
    let (x0, x1) = ((centre.x - r).floor().max(0.0), (centre.x + r).ceil().min(w - 1.0));
    let (y0, y1) = ((centre.y - r).floor().max(0.0), (centre.y + r).ceil().min(h - 1.0));
    if x0 > x1 || y0 > y1 {
        return;
    }
    for y in (y0 as u32)..=(y1 as u32) {
        for x in (x0 as u32)..=(x1 as u32) {
            let (dx, dy) = (f64::from(x) - centre.x, f64::from(y) - centre.y);
            if dx * dx + dy * dy <= r * r {
                img.put_pixel(x, y, Rgb(colour));
            }
        }
    }
}

/// Draws a line `thickness_px` wide from `a` to `b` (a disc stamped every pixel of the way;
/// the parts outside the image are clipped).
pub fn draw_line(
    img: &mut RgbImage,
    a: Point2<f64>,
    b: Point2<f64>,
    thickness_px: u32,
    colour: [u8; 3],
) {
    let radius = thickness_px / 2;
    let steps = (b - a).abs().max().ceil().max(1.0);
    // A line far outside the image (a grasp point near the camera plane) is not walked.
    let perimeter = 2.0 * f64::from(img.width() + img.height());
    if !steps.is_finite() || steps > perimeter * MAX_LINE_IMAGE_PERIMETERS {
        return;
    }
    for i in 0..=(steps as u32) {
        let t = f64::from(i) / steps;
        draw_disc(img, a + (b - a) * t, radius, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_layer_tints_instances_and_outlines_them() {
        let mut img = RgbImage::from_pixel(8, 8, Rgb([0, 0, 0]));
        let mut masks = vec![NO_INSTANCE; 64];
        for y in 2..6 {
            for x in 2..6 {
                masks[y * 8 + x] = 3;
            }
        }
        draw_mask_layer(&mut img, &masks, 0.5);
        let c = super::super::viz::instance_colour(3);
        assert_eq!(img.get_pixel(2, 2).0, c, "boundary in full colour");
        let inner = img.get_pixel(3, 3).0;
        for ch in 0..3 {
            assert_eq!(inner[ch], (0.5 * f32::from(c[ch])).round() as u8);
        }
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
    }
    use crate::geometry::TriMesh;

    const W: u32 = 160;
    const H: u32 = 120;
    const GREY: [u8; 3] = [90, 90, 90];

    fn camera() -> Intrinsics {
        Intrinsics { fx: 200.0, fy: 200.0, cx: 79.5, cy: 59.5, width: W, height: H }
    }

    /// A 4 cm square plate facing the camera (two triangles, both windings: an open mesh).
    fn plate() -> RenderMesh {
        let s = 0.02;
        let v = vec![
            Point3::new(-s, -s, 0.0),
            Point3::new(s, -s, 0.0),
            Point3::new(s, s, 0.0),
            Point3::new(-s, s, 0.0),
        ];
        let mesh = TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap();
        RenderMesh::new(&mesh).unwrap()
    }

    fn grey() -> RgbImage {
        RgbImage::from_pixel(W, H, Rgb(GREY))
    }

    fn coloured(img: &RgbImage, c: [u8; 3]) -> Vec<(u32, u32)> {
        img.enumerate_pixels().filter(|(_, _, p)| p.0 == c).map(|(x, y, _)| (x, y)).collect()
    }

    /// The plate 0.5 m in front projects to a 16 px square around the image centre: its
    /// contour pixels lie on that square's border, in the colour of the score.
    #[test]
    fn contours_appear_where_the_pose_projects_in_the_score_colour() {
        let (k, mesh) = (camera(), plate());
        let mut r = Renderer::new();
        for score in [0.1, 0.9] {
            let mut img = grey();
            let o = OverlayObject {
                mesh: &mesh,
                cam_t_obj: Isometry3::translation(0.0, 0.0, 0.5),
                style: OverlayStyle::Scored(score),
                next_pick: false,
            };
            draw_pose_overlay(&mut img, &k, &[o], None, &mut r).unwrap();
            let px = coloured(&img, score_colour(score));
            assert!(px.len() > 40, "{score}: {} contour pixels", px.len());
            // Half side 0.02 · 200 / 0.5 = 8 px around (79.5, 59.5); the contour is thickened
            // by one pixel each way.
            for &(x, y) in &px {
                let (dx, dy) = ((f64::from(x) - 79.5).abs(), (f64::from(y) - 59.5).abs());
                assert!(dx <= 10.0 && dy <= 10.0, "({x}, {y}) is off the square");
                assert!(dx >= 5.0 || dy >= 5.0, "({x}, {y}) is inside the square");
            }
            // The centre and far corners stay untouched.
            assert_eq!(img.get_pixel(80, 60).0, GREY);
            assert_eq!(img.get_pixel(2, 2).0, GREY);
        }
        assert_ne!(score_colour(0.1), score_colour(0.9));
    }

    #[test]
    fn doubtful_and_next_pick_are_drawn_differently() {
        let (k, mesh) = (camera(), plate());
        let mut r = Renderer::new();
        let objects = [
            OverlayObject {
                mesh: &mesh,
                cam_t_obj: Isometry3::translation(-0.06, 0.0, 0.5),
                style: OverlayStyle::Doubtful,
                next_pick: false,
            },
            OverlayObject {
                mesh: &mesh,
                cam_t_obj: Isometry3::translation(0.06, 0.0, 0.5),
                style: OverlayStyle::Scored(0.5),
                next_pick: true,
            },
        ];
        let mut img = grey();
        draw_pose_overlay(&mut img, &k, &objects, None, &mut r).unwrap();
        let doubtful = coloured(&img, DOUBTFUL_RGB);
        let next = coloured(&img, score_colour(0.5));
        assert!(!doubtful.is_empty() && doubtful.iter().all(|&(x, _)| x < 80));
        assert!(!next.is_empty() && next.iter().all(|&(x, _)| x > 80));
        // The next pick's contour is thicker: more pixels for the same square.
        assert!(next.len() > doubtful.len(), "{} vs {}", next.len(), doubtful.len());
    }

    /// The grasp point at the image centre, approaching along +z (away from the camera): the
    /// axis back towards the pre-grasp projects onto the same pixel, so rotate the grasp to
    /// approach along +x and the axis runs from the grasp point to the left.
    #[test]
    fn grasp_axis_is_drawn_from_the_projected_grasp_point() {
        let k = camera();
        let along_x = nalgebra::UnitQuaternion::from_axis_angle(
            &Vector3::y_axis(),
            std::f64::consts::FRAC_PI_2,
        );
        let g = GraspMarker {
            cam_t_grasp: Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.5), along_x),
            axis_length_m: 0.05,
        };
        let (at, back) = g.projected(&k).unwrap();
        assert!((at - Point2::new(79.5, 59.5)).norm() < 1e-9, "{at}");
        assert!((back - Point2::new(79.5 - 20.0, 59.5)).norm() < 1e-9, "{back}");
        let mut img = grey();
        draw_pose_overlay(&mut img, &k, &[], Some(&g), &mut Renderer::new()).unwrap();
        let px = coloured(&img, GRASP_AXIS_RGB);
        assert_eq!(img.get_pixel(80, 60).0, GRASP_AXIS_RGB, "dot on the grasp point");
        assert_eq!(img.get_pixel(62, 60).0, GRASP_AXIS_RGB, "axis towards the pre-grasp");
        assert_eq!(img.get_pixel(100, 60).0, GREY, "nothing beyond the grasp point");
        let x_min = px.iter().map(|p| p.0).min().unwrap();
        assert!((57..=61).contains(&x_min), "axis ends at {x_min}");
        // Behind the camera: nothing drawn, no error.
        let behind = GraspMarker { cam_t_grasp: Isometry3::translation(0.0, 0.0, -0.5), ..g };
        let mut img = grey();
        draw_pose_overlay(&mut img, &k, &[], Some(&behind), &mut Renderer::new()).unwrap();
        assert!(coloured(&img, GRASP_AXIS_RGB).is_empty());
    }
}
