//! The three discontinuity cues of the classical segmenter, each a per-pixel boolean map:
//!
//! - **depth**: a pixel is a depth edge where a 4-neighbour with valid depth is nearer by more
//!   than [`EdgeParams::jump_m`] (the *farther* pixel is marked, so the occluder keeps its whole
//!   silhouette);
//! - **normal**: surface normals from an edge-preserving smoothing of the depth (mean over a
//!   window of the valid pixels within the jump threshold of the centre), by the cross product
//!   of central differences; a pixel is a normal edge where the normals on its two sides
//!   (± `normal_step_px` along x or y) differ by more than `normal_edge_deg`;
//! - **colour**: 3×3 Sobel magnitude of the 7×7-blurred gray image (the `crate::vision`
//!   filters, OpenCV's) above `colour_edge_sobel`.

use rayon::prelude::*;

use super::planes::back_project;
use super::SegmentError;
use crate::geometry::Intrinsics;
use crate::vision::{gaussian_blur_7x7, sobel_3x3, Image, SobelDirection};

/// BT.601 luma weights in 8-bit fixed point (R, G, B), summing to 256.
const LUMA_Q8: [u32; 3] = [77, 150, 29];

/// Thresholds of the discontinuity cues.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeParams {
    /// Constant part of the depth-jump threshold, metres.
    pub jump_min_m: f64,
    /// Depth step per pixel still treated as one surface, as a slope (tan of the steepest
    /// surface tilt): the threshold grows by z · slope / f.
    pub jump_slope: f64,
    /// Multiple of the stereo noise σ_z(z) = z² σ_d / (f b) added to the jump threshold.
    pub jump_sigmas: f64,
    /// Disparity noise σ_d, px.
    pub disparity_noise_px: f64,
    /// Stereo baseline b, metres.
    pub baseline_m: f64,
    /// Half size of the depth smoothing window for normals, px.
    pub smooth_radius_px: usize,
    /// Half distance of the central differences and of the normal comparison, px.
    pub normal_step_px: usize,
    /// Angle between the normals on the two sides of a normal edge, degrees.
    pub normal_edge_deg: f64,
    /// Sobel magnitude (of the blurred 8-bit gray image) of a colour edge.
    pub colour_edge_sobel: f64,
}

impl EdgeParams {
    /// Depth-jump threshold at depth z, metres.
    pub(super) fn jump_m(&self, k: &Intrinsics, z_m: f64) -> f64 {
        self.jump_min_m
            + z_m * self.jump_slope / k.fx
            + self.jump_sigmas * z_m * z_m * self.disparity_noise_px / (k.fx * self.baseline_m)
    }
}

/// Depth edges (module docs) among pixels with valid depth.
pub(super) fn depth_edges(k: &Intrinsics, depth_m: &[f32], p: &EdgeParams) -> Vec<bool> {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = vec![false; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let z = f64::from(depth_m[y * w + x]);
            if z <= 0.0 {
                continue;
            }
            let thr = p.jump_m(k, z);
            let nearer = |q: usize| {
                let zq = f64::from(depth_m[q]);
                zq > 0.0 && z - zq > thr
            };
            *o = (x > 0 && nearer(y * w + x - 1))
                || (x + 1 < w && nearer(y * w + x + 1))
                || (y > 0 && nearer((y - 1) * w + x))
                || (y + 1 < h && nearer((y + 1) * w + x));
        }
    });
    out
}

/// Edge-preserving smoothed depth (module docs); 0 where the input has no depth.
fn smoothed_depth(k: &Intrinsics, depth_m: &[f32], p: &EdgeParams) -> Vec<f32> {
    let (w, h) = (k.width as usize, k.height as usize);
    let r = p.smooth_radius_px;
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let z = depth_m[y * w + x];
            if z <= 0.0 {
                continue;
            }
            let thr = p.jump_m(k, f64::from(z)) as f32;
            let (mut sum, mut n) = (0.0f32, 0u32);
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                for &zq in &depth_m[yy * w + x.saturating_sub(r)..yy * w + (x + r + 1).min(w)] {
                    if zq > 0.0 && (zq - z).abs() <= thr {
                        sum += zq;
                        n += 1;
                    }
                }
            }
            *o = sum / n.max(1) as f32;
        }
    });
    out
}

/// Normal edges (module docs).
pub(super) fn normal_edges(k: &Intrinsics, depth_m: &[f32], p: &EdgeParams) -> Vec<bool> {
    let (w, h) = (k.width as usize, k.height as usize);
    let z = smoothed_depth(k, depth_m, p);
    let s = p.normal_step_px.max(1);
    let point = |x: usize, y: usize| {
        let d = f64::from(z[y * w + x]);
        (d > 0.0).then(|| back_project(k, x, y, d))
    };
    let mut normals: Vec<Option<[f64; 3]>> = vec![None; w * h];
    normals.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        if y < s || y + s >= h {
            return;
        }
        for (x, o) in row.iter_mut().enumerate().take(w.saturating_sub(s)).skip(s) {
            let (Some(l), Some(r), Some(u), Some(d)) =
                (point(x - s, y), point(x + s, y), point(x, y - s), point(x, y + s))
            else {
                continue;
            };
            let tx = [r[0] - l[0], r[1] - l[1], r[2] - l[2]];
            let ty = [d[0] - u[0], d[1] - u[1], d[2] - u[2]];
            let n = [
                tx[1] * ty[2] - tx[2] * ty[1],
                tx[2] * ty[0] - tx[0] * ty[2],
                tx[0] * ty[1] - tx[1] * ty[0],
            ];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len > 0.0 {
                *o = Some([n[0] / len, n[1] / len, n[2] / len]);
            }
        }
    });
    let cos_max = p.normal_edge_deg.to_radians().cos();
    let mut out = vec![false; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let differ = |a: Option<[f64; 3]>, b: Option<[f64; 3]>| match (a, b) {
                (Some(a), Some(b)) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2] < cos_max,
                _ => false,
            };
            let horizontal =
                x >= s && x + s < w && differ(normals[y * w + x - s], normals[y * w + x + s]);
            let vertical =
                y >= s && y + s < h && differ(normals[(y - s) * w + x], normals[(y + s) * w + x]);
            *o = horizontal || vertical;
        }
    });
    out
}

/// The 8-bit gray image of interleaved RGB (BT.601 luma).
pub(super) fn gray_of(rgb: &[u8], w: usize, h: usize) -> Result<Image<u8>, SegmentError> {
    let gray: Vec<u8> = rgb
        .chunks_exact(3)
        .map(|c| {
            let v = LUMA_Q8[0] * u32::from(c[0])
                + LUMA_Q8[1] * u32::from(c[1])
                + LUMA_Q8[2] * u32::from(c[2]);
            (v >> 8) as u8
        })
        .collect();
    Ok(Image::from_vec(w, h, 1, gray)?)
}

/// Colour edges (module docs) and the Sobel magnitude they come from.
pub(super) fn colour_edges(gray: &Image<u8>, p: &EdgeParams) -> (Vec<bool>, Vec<f32>) {
    let blurred = gaussian_blur_7x7(gray);
    let dx = sobel_3x3(&blurred, SobelDirection::X);
    let dy = sobel_3x3(&blurred, SobelDirection::Y);
    let magnitude: Vec<f32> = dx
        .data()
        .iter()
        .zip(dy.data())
        .map(|(&a, &b)| (f32::from(a).powi(2) + f32::from(b).powi(2)).sqrt())
        .collect();
    let thr = p.colour_edge_sobel as f32;
    (magnitude.iter().map(|&m| m > thr).collect(), magnitude)
}
