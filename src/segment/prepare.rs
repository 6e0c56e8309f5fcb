//! Frame → input of the learned segmenter (`training/segment_io.json` `prepare`, bit-exact
//! with `training/glint_segment/io.py`): the W × H RGB-D frame is reduced to the network's
//! 640 × 360 by block averaging, colour to [−0.5, 0.5], depth relative to the frame's median
//! block depth in units of `scale_m`, plus a channel that says where depth exists.
//!
//! Relative depth makes the input independent of the camera height (the tote may be 0.45 or
//! 0.9 m away); the valid channel lets the network tell a hole (a D415 on shiny metal has
//! many) from a surface at the reference depth.

use super::io::{SegmentIo, INPUT_CHANNELS};
use super::{SegmentError, SegmentFrame};

/// The half-open source range `[floor(i·n/m), floor((i+1)·n/m))` of output index `i` of `m`
/// over a source axis of `n` (integer arithmetic, as the contract writes it).
pub(crate) fn block_range(i: usize, n: usize, m: usize) -> std::ops::Range<usize> {
    (i * n / m)..((i + 1) * n / m)
}

/// The prepared input, planar `[5, height, width]` (r, g, b, depth, valid).
///
/// # Errors
/// [`SegmentError::BufferSize`] for buffers that do not match the intrinsics,
/// [`SegmentError::FrameTooSmall`] for a frame smaller than the network input.
pub fn prepare(frame: &SegmentFrame<'_>, io: &SegmentIo) -> Result<Vec<f32>, SegmentError> {
    let (width, height) = frame.checked_size()?;
    let (iw, ih) = (io.prepare.width as usize, io.prepare.height as usize);
    if width < iw || height < ih {
        return Err(SegmentError::FrameTooSmall {
            width: width as u32,
            height: height as u32,
            min_width: iw as u32,
            min_height: ih as u32,
        });
    }
    let plane = iw * ih;
    let mut out = vec![0.0f32; INPUT_CHANNELS * plane];
    let offset = io.prepare.rgb.offset;
    // Valid blocks' mean depth (f64), NaN where a block has none.
    let mut block_depth = vec![f64::NAN; plane];
    for y in 0..ih {
        let rows = block_range(y, height, ih);
        for x in 0..iw {
            let cols = block_range(x, width, iw);
            let mut rgb_sum = [0u32; 3];
            let (mut depth_sum, mut depth_n) = (0.0f64, 0u32);
            for v in rows.clone() {
                for u in cols.clone() {
                    let p = v * width + u;
                    for (c, s) in rgb_sum.iter_mut().enumerate() {
                        *s += u32::from(frame.rgb[3 * p + c]);
                    }
                    let z = frame.depth_m[p];
                    if z > 0.0 {
                        depth_sum += f64::from(z);
                        depth_n += 1;
                    }
                }
            }
            let n = (rows.len() * cols.len()) as f32;
            let q = y * iw + x;
            for (c, s) in rgb_sum.iter().enumerate() {
                out[c * plane + q] = *s as f32 / n / 255.0 - offset;
            }
            if depth_n > 0 {
                block_depth[q] = depth_sum / f64::from(depth_n);
                out[4 * plane + q] = 1.0;
            }
        }
    }
    let mut valid: Vec<f64> = block_depth.iter().copied().filter(|d| !d.is_nan()).collect();
    if !valid.is_empty() {
        valid.sort_by(f64::total_cmp);
        let reference = valid[(valid.len() - 1) / 2];
        let scale = io.prepare.depth.scale_m;
        for (o, d) in out[3 * plane..4 * plane].iter_mut().zip(&block_depth) {
            if !d.is_nan() {
                *o = ((d - reference) / scale) as f32;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;

    fn frame_of(w: u32, h: u32) -> (Intrinsics, Vec<u8>, Vec<f32>) {
        let k =
            Intrinsics::new(500.0, 500.0, f64::from(w) / 2.0, f64::from(h) / 2.0, w, h).unwrap();
        let n = (w * h) as usize;
        (k, vec![0; 3 * n], vec![0.0; n])
    }

    #[test]
    fn blocks_of_a_1280x720_frame_are_2x2() {
        assert_eq!(block_range(0, 1280, 640), 0..2);
        assert_eq!(block_range(639, 1280, 640), 1278..1280);
        // An uneven ratio still tiles the axis.
        let ranges: Vec<_> = (0..640).map(|i| block_range(i, 848, 640)).collect();
        assert_eq!(ranges[0].start, 0);
        assert_eq!(ranges[639].end, 848);
        assert!(ranges.windows(2).all(|w| w[0].end == w[1].start && !w[0].is_empty()));
    }

    #[test]
    fn hand_computed_block_values() {
        let io = SegmentIo::pinned().unwrap();
        let (k, mut rgb, mut depth) = frame_of(1280, 720);
        // Block (0, 0): red 10, 20, 30, 41 → 101 / 4 / 255 − 0.5; depths 0.5, 0, 0.7, 0.6.
        for (i, (u, v)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
            let p = v * 1280 + u;
            rgb[3 * p] = [10, 20, 30, 41][i];
            depth[p] = [0.5, 0.0, 0.7, 0.6][i];
        }
        // Every other block at 0.8 m: the median block depth is 0.8.
        for v in 0..720 {
            for u in 0..1280 {
                if u >= 2 || v >= 2 {
                    depth[v * 1280 + u] = 0.8;
                }
            }
        }
        // Block (1, 0) has no depth at all.
        for (u, v) in [(2, 0), (3, 0), (2, 1), (3, 1)] {
            depth[v * 1280 + u] = 0.0;
        }
        let f = SegmentFrame { intrinsics: k, rgb: &rgb, depth_m: &depth };
        let x = prepare(&f, &io).unwrap();
        let plane = 640 * 360;
        assert_eq!(x[0], 101.0f32 / 4.0 / 255.0 - 0.5);
        assert_eq!(x[plane], -0.5);
        let d = (f64::from(0.5f32) + f64::from(0.7f32) + f64::from(0.6f32)) / 3.0;
        assert_eq!(x[3 * plane], ((d - f64::from(0.8f32)) / 0.1) as f32);
        assert_eq!((x[4 * plane], x[4 * plane + 1], x[4 * plane + 2]), (1.0, 0.0, 1.0));
        assert_eq!((x[3 * plane + 1], x[3 * plane + 2]), (0.0, 0.0));
    }

    #[test]
    fn a_frame_smaller_than_the_input_is_refused() {
        let io = SegmentIo::pinned().unwrap();
        let (k, rgb, depth) = frame_of(320, 240);
        let f = SegmentFrame { intrinsics: k, rgb: &rgb, depth_m: &depth };
        let e = prepare(&f, &io).unwrap_err().to_string();
        assert!(e.contains("320x240") && e.contains("640x360"), "{e}");
    }
}
