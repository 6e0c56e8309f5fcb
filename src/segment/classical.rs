//! The classical instance-segmentation baseline of issue #17: no learning, only the geometry
//! of a tote seen from above and the discontinuities between parts.
//!
//! Stages, each with its thresholds in [`ClassicalParams`]:
//! 1. **Background planes** ([`super::planes`]): sequential RANSAC on the back-projected depth
//!    finds the large planes — tote floor, the ground around the tote, walls, rims — and every
//!    pixel within the depth-scaled tolerance of one of them is background. The floor (the
//!    large plane nearest the camera parallel to the largest) bounds the tote interior: the
//!    convex hull of its largest connected inlier set, plus a margin; outside is background
//!    (the inner faces of the walls, seen at grazing angles with holey depth, and the rims,
//!    which RANSAC alone does not always take). Why planes and not
//!    a depth-range gate: the camera is tilted by a few degrees and the tote walls span the
//!    whole depth range of the parts, so no depth interval separates parts from tote; planes
//!    are the tote's actual shape and need no calibration of its pose.
//! 2. **Discontinuities** ([`super::edges`]): depth jumps (threshold growing with z like the
//!    stereo noise and the pixel footprint), normal creases of the smoothed depth, and colour
//!    edges (Sobel of the blurred gray image). The foreground pixels with valid depth and no
//!    edge are the seeds.
//! 3. **Regions**: 4-connected components of the seeds; fragments under `min_seed_px` are
//!    dropped, then the regions grow breadth-first into the remaining foreground pixels (the
//!    edge pixels and dropped fragments: each joins the neighbouring region whose depth it
//!    continues), at most `grow_max_px` steps.
//! 4. **Depth holes** (the D415's missing depth on specular metal): the regions grow into
//!    pixels without depth, stopped by colour edges, at most `hole_fill_max_px` steps. A hole
//!    never seeds a region, so holes alone create no instance. Then neighbouring regions
//!    whose shared boundary is depth-continuous and crosses no colour edge are merged (the
//!    pieces of one part that holes cut apart meet inside the hole, where neither cue is).
//! 5. **Filter and relabel**: regions under `min_instance_px` or over `max_instance_fraction`
//!    of the image (an unmodelled background surface) are dropped; the rest get consecutive
//!    ids. Each instance's score (its rank for AP) is its pixel count: big, unbroken regions
//!    are the ones this method gets right, slivers the ones it gets wrong.
//!
//! Deterministic: RANSAC draws from a seeded ChaCha8 stream and the region growth visits
//! pixels in a fixed order.

use std::time::Instant;

use super::edges::{colour_edges, depth_edges, gray_of, normal_edges, EdgeParams};
use super::planes::{
    back_project, find_planes, floor_index, interior_rows, PlaneParams, PointGrid,
};
use super::regions::{finish, grow, merge_adjacent, seed_regions, MergeRule};
use super::{SegmentError, SegmentFrame, Segmentation, StageTimes};

/// D415 stereo baseline, metres (reference/realsense.md; also the simulator's LC model).
pub const D415_BASELINE_M: f64 = 0.055;
/// Disparity noise σ_d of the D415, px (the simulator's LC model default).
pub const D415_DISPARITY_NOISE_PX: f64 = 0.08;

/// Parameters of [`run`], defaults tuned on simulated totes (README "Segmentation baseline").
#[derive(Debug, Clone, PartialEq)]
pub struct ClassicalParams {
    /// Background plane search.
    pub planes: PlaneParams,
    /// Discontinuity cues.
    pub edges: EdgeParams,
    /// Use the normal creases (stage 2).
    pub normal_edges: bool,
    /// Use the colour edges (stage 2).
    pub colour_edges: bool,
    /// Seed components under this many pixels are dropped before growing.
    pub min_seed_px: usize,
    /// Most steps of the growth into edge pixels, px.
    pub grow_max_px: usize,
    /// Most steps of the growth into depth holes, px.
    pub hole_fill_max_px: usize,
    /// Smallest instance, px.
    pub min_instance_px: usize,
    /// Largest instance as a fraction of the image.
    pub max_instance_fraction: f64,
    /// Smallest share of the plane subsample for the tote floor (stage 1).
    pub floor_min_fraction: f64,
    /// Largest angle between the floor's normal and the largest plane's, degrees.
    pub floor_max_tilt_deg: f64,
    /// Margin of the tote interior around the floor's convex hull, px.
    pub interior_margin_px: usize,
    /// Merging of neighbouring regions (stage 4).
    pub merge_min_shared_px: usize,
    /// See [`Self::merge_min_shared_px`]: the depth-continuous share of their boundary.
    pub merge_min_continuity: f64,
    /// See [`Self::merge_min_shared_px`]: the largest mean colour-edge magnitude along it.
    pub merge_max_mean_sobel: f64,
    /// Seed of RANSAC.
    pub seed: u64,
}

impl Default for ClassicalParams {
    fn default() -> Self {
        Self {
            planes: PlaneParams {
                max_planes: 8,
                min_fraction: 0.015,
                iterations: 200,
                sample_stride_px: 4,
                sample_window_px: 200,
                tolerance_min_m: 0.0015,
                tolerance_sigmas: 1.5,
                disparity_noise_px: D415_DISPARITY_NOISE_PX,
                baseline_m: D415_BASELINE_M,
            },
            edges: EdgeParams {
                jump_min_m: 0.002,
                jump_slope: 3.0,
                jump_sigmas: 3.0,
                disparity_noise_px: D415_DISPARITY_NOISE_PX,
                baseline_m: D415_BASELINE_M,
                smooth_radius_px: 2,
                normal_step_px: 2,
                normal_edge_deg: 40.0,
                colour_edge_sobel: 60.0,
            },
            normal_edges: true,
            colour_edges: true,
            min_seed_px: 40,
            grow_max_px: 12,
            hole_fill_max_px: 20,
            min_instance_px: 150,
            max_instance_fraction: 0.1,
            floor_min_fraction: 0.05,
            floor_max_tilt_deg: 20.0,
            interior_margin_px: 4,
            merge_min_shared_px: 8,
            merge_min_continuity: 0.7,
            merge_max_mean_sobel: 30.0,
            seed: 0,
        }
    }
}

impl ClassicalParams {
    /// Checks every field's range.
    ///
    /// # Errors
    /// [`SegmentError::Param`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let positive = [
            ("planes.min_fraction", self.planes.min_fraction),
            ("planes.sample_stride_px", self.planes.sample_stride_px as f64),
            ("planes.sample_window_px", self.planes.sample_window_px as f64),
            ("planes.disparity_noise_px", self.planes.disparity_noise_px),
            ("planes.baseline_m", self.planes.baseline_m),
            ("edges.baseline_m", self.edges.baseline_m),
            ("edges.normal_step_px", self.edges.normal_step_px as f64),
            ("max_instance_fraction", self.max_instance_fraction),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SegmentError::Param { field, value, reason: "expected > 0" });
            }
        }
        let non_negative = [
            ("planes.tolerance_min_m", self.planes.tolerance_min_m),
            ("planes.tolerance_sigmas", self.planes.tolerance_sigmas),
            ("edges.jump_min_m", self.edges.jump_min_m),
            ("edges.jump_slope", self.edges.jump_slope),
            ("edges.jump_sigmas", self.edges.jump_sigmas),
            ("edges.disparity_noise_px", self.edges.disparity_noise_px),
            ("edges.colour_edge_sobel", self.edges.colour_edge_sobel),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SegmentError::Param { field, value, reason: "expected ≥ 0" });
            }
        }
        let fractions = [
            ("planes.min_fraction", self.planes.min_fraction),
            ("max_instance_fraction", self.max_instance_fraction),
        ];
        for (field, value) in fractions {
            if value > 1.0 {
                return Err(SegmentError::Param {
                    field,
                    value,
                    reason: "expected a fraction ≤ 1",
                });
            }
        }
        let deg = self.edges.normal_edge_deg;
        if !(deg.is_finite() && deg > 0.0 && deg < 180.0) {
            return Err(SegmentError::Param {
                field: "edges.normal_edge_deg",
                value: deg,
                reason: "expected an angle in (0, 180) degrees",
            });
        }
        Ok(())
    }
}

/// Segments one frame (module docs).
///
/// # Errors
/// Buffers that do not match the intrinsics, invalid parameters.
pub fn run(
    frame: &SegmentFrame<'_>,
    params: &ClassicalParams,
) -> Result<Segmentation, SegmentError> {
    let start = Instant::now();
    let (w, h) = frame.checked_size()?;
    params.validate()?;
    let k = &frame.intrinsics;
    let depth = frame.depth_m;
    let valid = |p: usize| depth[p] > 0.0 && depth[p].is_finite();

    // 1. Background planes.
    let grid = PointGrid::new(k, depth, params.planes.sample_stride_px);
    let planes = find_planes(k, &grid, &params.planes, params.seed);
    let floor = floor_index(
        &planes,
        grid.point.len(),
        params.floor_min_fraction,
        params.floor_max_tilt_deg,
    );
    let interior: Vec<(usize, usize)> = match floor {
        Some(f) => interior_rows(
            k,
            &grid,
            &planes[f],
            &params.planes,
            params.planes.sample_stride_px,
            params.interior_margin_px,
        ),
        None => vec![(0, w); h],
    };
    let inside = |p: usize| {
        let (x0, x1) = interior[p / w];
        (x0..x1).contains(&(p % w))
    };
    let foreground: Vec<bool> = (0..w * h)
        .map(|p| {
            if !valid(p) || !inside(p) {
                return false;
            }
            let z = f64::from(depth[p]);
            let pt = back_project(k, p % w, p / w, z);
            let tol = params.planes.tolerance_m(k, z);
            !planes.iter().any(|pl| pl.distance_m(&pt).abs() <= tol)
        })
        .collect();
    let t_planes = start.elapsed().as_secs_f64();

    // 2. Discontinuities.
    let mut edge = depth_edges(k, depth, &params.edges);
    if params.normal_edges {
        for (e, n) in edge.iter_mut().zip(normal_edges(k, depth, &params.edges)) {
            *e |= n;
        }
    }
    let gray = gray_of(frame.rgb, w, h)?;
    let (mut colour, sobel) = colour_edges(&gray, &params.edges);
    if !params.colour_edges {
        colour.fill(false);
    }
    for (e, &c) in edge.iter_mut().zip(&colour) {
        *e |= c;
    }
    let t_edges = start.elapsed().as_secs_f64();

    // 3. Seed regions and growth into the rest of the foreground.
    let seed: Vec<bool> = foreground.iter().zip(&edge).map(|(&f, &e)| f && !e).collect();
    let mut labels = seed_regions(&seed, w, h, params.min_seed_px)?;
    let ep = &params.edges;
    grow(&mut labels, w, h, params.grow_max_px, |from, to| {
        foreground[to] && {
            let z = f64::from(depth[from]);
            (f64::from(depth[to]) - z).abs() <= ep.jump_m(k, z)
        }
    });
    // 4. Depth holes.
    grow(&mut labels, w, h, params.hole_fill_max_px, |_, to| {
        !valid(to) && !colour[to] && inside(to)
    });
    let rule = MergeRule {
        min_shared_px: params.merge_min_shared_px,
        min_continuity: params.merge_min_continuity,
        max_mean_sobel: params.merge_max_mean_sobel,
    };
    merge_adjacent(&mut labels, w, depth, &sobel, &rule, |p, q| {
        let z = f64::from(depth[p]);
        (f64::from(depth[q]) - z).abs() <= ep.jump_m(k, z)
    });
    // 5. Filter and relabel.
    let max_px = (params.max_instance_fraction * (w * h) as f64) as usize;
    let (masks, instances) = finish(&labels, params.min_instance_px, max_px);
    let total = start.elapsed().as_secs_f64();
    Ok(Segmentation {
        masks,
        instances,
        planes,
        timings: StageTimes {
            total_s: total,
            stages: vec![
                ("planes", t_planes),
                ("edges", t_edges - t_planes),
                ("regions", total - t_edges),
            ],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Intrinsics, NO_INSTANCE};

    const W: u32 = 640;
    const H: u32 = 480;
    const FLOOR_Z_M: f32 = 0.7;

    fn camera() -> Intrinsics {
        Intrinsics::new(600.0, 600.0, 319.5, 239.5, W, H).unwrap()
    }

    /// A floor at 0.7 m with two axis-aligned boxes (tops at `z1`, `z2`), gray floor and
    /// brighter box tops. Returns (rgb, depth, box masks).
    fn two_boxes(z1: f32, z2: f32) -> (Vec<u8>, Vec<f32>, Vec<u32>) {
        let n = (W * H) as usize;
        let mut depth = vec![FLOOR_Z_M; n];
        let mut rgb = vec![90u8; 3 * n];
        let mut truth = vec![NO_INSTANCE; n];
        let boxes = [(200usize, 150usize, 250usize, 210usize, z1), (330, 250, 390, 300, z2)];
        for (id, &(x0, y0, x1, y1, z)) in boxes.iter().enumerate() {
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = y * W as usize + x;
                    depth[p] = z;
                    rgb[3 * p..3 * p + 3].copy_from_slice(&[160, 160, 165]);
                    truth[p] = id as u32;
                }
            }
        }
        (rgb, depth, truth)
    }

    fn frame<'a>(rgb: &'a [u8], depth: &'a [f32]) -> SegmentFrame<'a> {
        SegmentFrame { intrinsics: camera(), rgb, depth_m: depth }
    }

    /// The segment of the mask that covers most of truth instance `id`, and its IoU.
    fn best_iou(masks: &[u32], truth: &[u32], id: u32) -> f64 {
        let mut best = 0.0f64;
        let ids: std::collections::BTreeSet<u32> =
            masks.iter().copied().filter(|&m| m != NO_INSTANCE).collect();
        for m in ids {
            let inter = masks.iter().zip(truth).filter(|(&a, &b)| a == m && b == id).count();
            let union = masks.iter().zip(truth).filter(|(&a, &b)| a == m || b == id).count();
            best = best.max(inter as f64 / union as f64);
        }
        best
    }

    #[test]
    fn two_boxes_on_a_plane_are_two_instances() -> Result<(), SegmentError> {
        let (rgb, depth, truth) = two_boxes(0.66, 0.68);
        let seg = run(&frame(&rgb, &depth), &ClassicalParams::default())?;
        assert_eq!(seg.instances.len(), 2, "{:?}", seg.instances);
        assert!(!seg.planes.is_empty());
        for id in 0..2 {
            let iou = best_iou(&seg.masks, &truth, id);
            assert!(iou > 0.9, "box {id}: IoU {iou}");
        }
        Ok(())
    }

    #[test]
    fn deterministic() -> Result<(), SegmentError> {
        let (rgb, depth, _) = two_boxes(0.66, 0.68);
        let a = run(&frame(&rgb, &depth), &ClassicalParams::default())?;
        let b = run(&frame(&rgb, &depth), &ClassicalParams::default())?;
        assert_eq!(a.masks, b.masks);
        assert_eq!(a.planes, b.planes);
        Ok(())
    }

    #[test]
    fn depth_holes_create_no_instance() -> Result<(), SegmentError> {
        let (rgb, mut depth, _) = two_boxes(0.66, 0.68);
        // A hole in the floor far from both boxes, and a hole inside box 0.
        for y in 380..430 {
            for x in 40..140 {
                depth[y * W as usize + x] = 0.0;
            }
        }
        for y in 170..186 {
            for x in 215..231 {
                depth[y * W as usize + x] = 0.0;
            }
        }
        let seg = run(&frame(&rgb, &depth), &ClassicalParams::default())?;
        assert_eq!(seg.instances.len(), 2, "{:?}", seg.instances);
        let floor_hole = 400 * W as usize + 60;
        assert_eq!(seg.masks[floor_hole], NO_INSTANCE);
        // The hole inside box 0 is filled with box 0's id.
        let inside = 178 * W as usize + 223;
        assert_ne!(seg.masks[inside], NO_INSTANCE);
        assert_eq!(seg.masks[inside], seg.masks[155 * W as usize + 205]);
        Ok(())
    }

    #[test]
    fn bad_buffer_sizes_are_errors() {
        let (rgb, depth, _) = two_boxes(0.66, 0.68);
        let err = run(&frame(&rgb[..rgb.len() - 3], &depth), &ClassicalParams::default());
        assert!(matches!(err, Err(SegmentError::BufferSize { buffer: "rgb", .. })), "{err:?}");
        let err = run(&frame(&rgb, &depth[1..]), &ClassicalParams::default());
        let msg = err.as_ref().map(|_| String::new()).unwrap_or_else(|e| e.to_string());
        assert!(msg.contains("depth_m") && msg.contains("640x480"), "{msg}");
    }

    #[test]
    fn bad_params_are_errors() {
        let (rgb, depth, _) = two_boxes(0.66, 0.68);
        let mut p = ClassicalParams::default();
        p.edges.normal_edge_deg = 0.0;
        let err = run(&frame(&rgb, &depth), &p);
        assert!(matches!(err, Err(SegmentError::Param { field: "edges.normal_edge_deg", .. })));
    }
}
