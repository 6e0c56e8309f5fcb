//! Depth → colour registration as librealsense's `align` processing block does it
//! (`src/proc/align.cpp`, reference/realsense.md §5): every valid depth pixel's two
//! corners (±0.5 px) are deprojected, moved into the colour frame and projected; the
//! colour pixels of the covered rectangle receive the depth, keeping the nearest.

use nalgebra::Point3;

use super::intrinsics::{Extrinsics, StreamIntrinsics};

/// Half a pixel: the corner offsets librealsense projects.
const PIXEL_HALF: f64 = 0.5;

/// Errors of [`align_depth_to_color`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AlignError {
    /// The depth buffer does not match the depth intrinsics' size.
    #[error("depth buffer has {got} pixels, depth intrinsics say {expected}")]
    DepthSize {
        /// `width × height` of the depth intrinsics.
        expected: usize,
        /// Buffer length.
        got: usize,
    },
}

/// Registers `depth_m` (depth image, metres, 0 = missing) into the colour image. `out` is
/// resized to the colour size and overwritten (0 = no depth), so a caller can reuse it.
///
/// # Errors
/// [`AlignError::DepthSize`] when `depth_m` does not match `depth`'s size.
pub fn align_depth_to_color(
    depth_m: &[f32],
    depth: &StreamIntrinsics,
    color: &StreamIntrinsics,
    color_t_depth: &Extrinsics,
    out: &mut Vec<f32>,
) -> Result<(), AlignError> {
    let (dw, dh) = (depth.pinhole.width as usize, depth.pinhole.height as usize);
    if depth_m.len() != dw * dh {
        return Err(AlignError::DepthSize { expected: dw * dh, got: depth_m.len() });
    }
    let (cw, ch) = (color.pinhole.width as i64, color.pinhole.height as i64);
    out.clear();
    out.resize((cw * ch) as usize, 0.0);
    for v in 0..dh {
        for u in 0..dw {
            let z = depth_m[v * dw + u];
            if z <= 0.0 || !z.is_finite() {
                continue;
            }
            let corner = |du: f64| {
                let p = depth.deproject(u as f64 + du, v as f64 + du, f64::from(z));
                color.project(&color_t_depth.transform_point(&Point3::from(p.coords)))
            };
            let (Some(a), Some(b)) = (corner(-PIXEL_HALF), corner(PIXEL_HALF)) else {
                continue;
            };
            // librealsense truncates `(x + 0.5)` and skips rectangles not fully inside.
            let x0 = (a.x + PIXEL_HALF) as i64;
            let y0 = (a.y + PIXEL_HALF) as i64;
            let x1 = (b.x + PIXEL_HALF) as i64;
            let y1 = (b.y + PIXEL_HALF) as i64;
            if x0 < 0 || y0 < 0 || x1 >= cw || y1 >= ch {
                continue;
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let cell = &mut out[(y * cw + x) as usize];
                    if *cell == 0.0 || z < *cell {
                        *cell = z;
                    }
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pinhole::Intrinsics;

    #[test]
    fn identity_alignment_splats_like_librealsense() {
        let k = StreamIntrinsics::undistorted(Intrinsics {
            fx: 50.0,
            fy: 50.0,
            cx: 3.5,
            cy: 2.5,
            width: 8,
            height: 6,
        });
        let mut depth = vec![0.0f32; 48];
        depth[2 * 8 + 3] = 1.25;
        depth[4 * 8 + 6] = 0.5;
        let mut out = Vec::new();
        align_depth_to_color(&depth, &k, &k, &Extrinsics::identity(), &mut out).unwrap();
        // librealsense truncates `corner + 0.5`: the bottom-right corner of pixel u lands on
        // the boundary u + 1, so each pixel fills a 2×2 block (u..=u+1, v..=v+1).
        let mut expected = vec![0.0f32; 48];
        for (u, v, z) in [(3, 2, 1.25), (6, 4, 0.5)] {
            for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                expected[(v + dv) * 8 + u + du] = z;
            }
        }
        assert_eq!(out, expected);
        assert!(
            align_depth_to_color(&depth[1..], &k, &k, &Extrinsics::identity(), &mut out).is_err()
        );
    }

    #[test]
    fn nearer_depth_wins_on_collisions() {
        let depth_k = StreamIntrinsics::undistorted(Intrinsics {
            fx: 2.0,
            fy: 2.0,
            cx: 1.5,
            cy: 1.5,
            width: 4,
            height: 4,
        });
        // A colour camera at half resolution: depth pixels 0..=2 of a row cover colour
        // pixels {0}, {0, 1}, {1}; pixel 3 falls off the image and is skipped.
        let color_k = StreamIntrinsics::undistorted(Intrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.5,
            cy: 0.5,
            width: 2,
            height: 2,
        });
        #[rustfmt::skip]
        let depth = vec![
            2.0f32, 8.0, 3.0, 0.0,
            2.0, 8.0, 3.0, 0.0,
            5.0, 8.0, 6.0, 0.0,
            0.0, 0.0, 0.0, 0.0,
        ];
        let mut out = Vec::new();
        align_depth_to_color(&depth, &depth_k, &color_k, &Extrinsics::identity(), &mut out)
            .unwrap();
        assert_eq!(out, vec![2.0, 3.0, 2.0, 3.0]);
    }
}
