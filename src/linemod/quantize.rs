//! Gradient orientation quantization (LINE-2D paper §2.2 "Computing the Gradient
//! Orientations"; OpenCV `quantizedOrientations` + `hysteresisGradient`).

use rayon::prelude::*;

use super::LinemodError;
use crate::vision::{fast_atan2_deg, gaussian_blur_7x7, pyr_down, Image};

/// Orientation bins over 360° before folding opposite directions (16 → 8 with `& 7`).
const BINS_360: f32 = 16.0;
/// A pixel keeps its bin only if at least this many of its 3×3 neighbours agree.
pub const NEIGHBOR_THRESHOLD: u8 = 5;

/// Quantized gradients of one image.
#[derive(Debug, Clone)]
pub struct QuantizedGradients {
    /// Per pixel `1 << bin` (bin in 0..8), or 0 where the gradient is weak or ambiguous.
    pub quantized: Image<u8>,
    /// Squared gradient norm dx² + dy² of the strongest channel.
    pub magnitude_sq: Image<f32>,
}

/// Round half to even of 0 ≤ v ≤ 255 (`cvRound`/`saturate_cast<uchar>`), branch-free: adding
/// and subtracting 2²³ leaves the f32 rounded to an integer in the default rounding mode.
#[inline]
fn round_half_even_small(v: f32) -> u8 {
    /// 2²³: f32 values at or above it have no fractional bits.
    const F32_INTEGER_LIMIT: f32 = 8_388_608.0;
    ((v.clamp(0.0, 255.0) + F32_INTEGER_LIMIT) - F32_INTEGER_LIMIT) as u8
}

/// Strongest-channel derivatives at interior/border pixel `x` of one row triple.
#[inline]
fn strongest(up: &[u8], mid: &[u8], down: &[u8], x: usize, w: usize, c: usize) -> (i32, i32, i32) {
    let xl = x.saturating_sub(1);
    let xr = (x + 1).min(w - 1);
    let mut best = (0i32, 0i32, -1i32);
    for ch in 0..c {
        let p = |row: &[u8], xx: usize| i32::from(row[xx * c + ch]);
        let dx =
            (p(up, xr) - p(up, xl)) + 2 * (p(mid, xr) - p(mid, xl)) + (p(down, xr) - p(down, xl));
        let dy =
            (p(down, xl) - p(up, xl)) + 2 * (p(down, x) - p(up, x)) + (p(down, xr) - p(up, xr));
        let m = dx * dx + dy * dy;
        // OpenCV keeps the first channel whose magnitude is ≥ all others.
        if m > best.2 {
            best = (dx, dy, m);
        }
    }
    best
}

/// Quantized orientations of an 8-bit image with 1–4 interleaved channels: 7×7 Gaussian
/// blur, 3×3 Sobel per channel, strongest channel by dx² + dy², `fastAtan2` angle in
/// degrees, 16 bins folded to 8, border rows/columns zeroed, and a pixel accepted iff
/// dx² + dy² > `weak_threshold`² and ≥ [`NEIGHBOR_THRESHOLD`] of its 3×3 neighbours share
/// the majority bin (ties: lowest bin).
///
/// # Errors
/// [`LinemodError::BadInput`] for more than 4 channels or an image under 3×3.
pub fn quantize_color_gradients(
    image: &Image<u8>,
    weak_threshold: f32,
) -> Result<QuantizedGradients, LinemodError> {
    let (w, h, c) = (image.width(), image.height(), image.channels());
    if c > 4 || w < 3 || h < 3 {
        return Err(LinemodError::BadInput {
            what: "image",
            detail: format!("{w}x{h}x{c}: need at least 3x3 and 1-4 channels"),
        });
    }
    let scale = BINS_360 / 360.0;
    let smoothed = gaussian_blur_7x7(image);
    let mut magnitude_sq: Image<f32> = Image::zeros(w, h, 1)?;
    let mut grad: Vec<[i32; 2]> = vec![[0, 0]; w * h];
    magnitude_sq.data_mut().par_chunks_mut(w).zip(grad.par_chunks_mut(w)).enumerate().for_each(
        |(y, (mag_row, g_row))| {
            let up = smoothed.row(y.saturating_sub(1));
            let mid = smoothed.row(y);
            let down = smoothed.row((y + 1).min(h - 1));
            for x in 0..w {
                let (dx, dy, m) = strongest(up, mid, down, x, w, c);
                mag_row[x] = m as f32;
                g_row[x] = [dx, dy];
            }
        },
    );
    let threshold_sq = weak_threshold * weak_threshold;
    // The bin of a pixel is only ever read by the 3×3 vote of a strong interior neighbour
    // (or itself), so the angle is computed only there; the output is unchanged.
    let mut raw: Image<u8> = Image::zeros(w, h, 1)?;
    let magd = magnitude_sq.data();
    // 1 on strong interior pixels, 0 elsewhere (the border never votes).
    let strong: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let interior = x > 0 && y > 0 && x < w - 1 && y < h - 1;
            u8::from(interior && magd[i] > threshold_sq)
        })
        .collect();
    raw.data_mut().par_chunks_mut(w).enumerate().for_each(|(y, q_row)| {
        if y == 0 || y == h - 1 {
            return;
        }
        let (su, sm, sd) = (
            &strong[(y - 1) * w..y * w],
            &strong[y * w..(y + 1) * w],
            &strong[(y + 1) * w..(y + 2) * w],
        );
        for x in 1..w - 1 {
            let needed = su[x - 1]
                | su[x]
                | su[x + 1]
                | sm[x - 1]
                | sm[x]
                | sm[x + 1]
                | sd[x - 1]
                | sd[x]
                | sd[x + 1];
            if needed == 0 {
                continue;
            }
            let [dx, dy] = grad[y * w + x];
            let angle = fast_atan2_deg(dy as f32, dx as f32);
            q_row[x] = round_half_even_small(angle * scale) & 7;
        }
    });
    let mut quantized: Image<u8> = Image::zeros(w, h, 1)?;
    let rawd = raw.data();
    quantized.data_mut().par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        if y == 0 || y == h - 1 {
            return;
        }
        for x in 1..w - 1 {
            if magd[y * w + x] <= threshold_sq {
                continue;
            }
            let mut hist = [0u8; 8];
            for yy in y - 1..=y + 1 {
                for xx in x - 1..=x + 1 {
                    hist[usize::from(rawd[yy * w + xx] & 7)] += 1;
                }
            }
            // First bin with the most votes (OpenCV scans with a strict `<`).
            let mut best = 0usize;
            for (b, &votes) in hist.iter().enumerate().skip(1) {
                if votes > hist[best] {
                    best = b;
                }
            }
            if hist[best] >= NEIGHBOR_THRESHOLD {
                out[x] = 1u8 << best;
            }
        }
    });
    Ok(QuantizedGradients { quantized, magnitude_sq })
}

/// The source images of a pyramid: level 0 is `image`, level l+1 is `pyrDown` of level l
/// to ⌊w/2⌋ × ⌊h/2⌋ (OpenCV `ColorGradientPyramid::pyrDown`).
///
/// # Errors
/// Propagates [`crate::vision::VisionError`] for degenerate sizes.
pub fn image_pyramid(image: &Image<u8>, levels: usize) -> Result<Vec<Image<u8>>, LinemodError> {
    let mut out: Vec<Image<u8>> = Vec::with_capacity(levels);
    out.push(image.clone());
    for l in 1..levels {
        let prev = &out[l - 1];
        let next = pyr_down(prev, prev.width() / 2, prev.height() / 2)?;
        out.push(next);
    }
    Ok(out)
}

/// Index of the single bit of a one-hot orientation byte.
pub fn label_of(quantized: u8) -> Option<u8> {
    if quantized.count_ones() == 1 {
        Some(quantized.trailing_zeros() as u8)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::{sobel_3x3, SobelDirection};

    fn disk_image(w: usize, h: usize) -> Image<u8> {
        let mut im = Image::<u8>::zeros(w, h, 3).unwrap();
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 20.0, y as f64 - 16.0);
                let inside = dx * dx + dy * dy < 100.0;
                im.set(x, y, 0, if inside { 200 } else { 30 });
                im.set(x, y, 1, if inside { 60 } else { 90 });
                im.set(x, y, 2, 10);
            }
        }
        im
    }

    #[test]
    fn fused_sobel_matches_vision_sobel() {
        let im = disk_image(40, 32);
        let s = gaussian_blur_7x7(&im);
        let dx = sobel_3x3(&s, SobelDirection::X);
        let dy = sobel_3x3(&s, SobelDirection::Y);
        for y in 0usize..32 {
            let (up, mid, down) = (s.row(y.saturating_sub(1)), s.row(y), s.row((y + 1).min(31)));
            for x in 0..40 {
                let (gx, gy, m) = strongest(up, mid, down, x, 40, 3);
                let mags: Vec<i32> = (0..3)
                    .map(|c| {
                        let a = i32::from(dx.get(x, y, c).unwrap());
                        let b = i32::from(dy.get(x, y, c).unwrap());
                        a * a + b * b
                    })
                    .collect();
                let best = (0..3).find(|&c| mags.iter().all(|&o| mags[c] >= o)).unwrap();
                assert_eq!(m, mags[best]);
                assert_eq!(gx, i32::from(dx.get(x, y, best).unwrap()));
                assert_eq!(gy, i32::from(dy.get(x, y, best).unwrap()));
            }
        }
    }

    #[test]
    fn disk_edges_are_quantized_by_direction() {
        let q = quantize_color_gradients(&disk_image(40, 32), 10.0).unwrap();
        // Rightmost edge of the disk (x ≈ 30, y = 16): horizontal gradient → bin 0.
        assert_eq!(q.quantized.get(30, 16, 0), Some(1));
        // Bottom edge (x = 20, y ≈ 26): vertical gradient, 90° → bin 4.
        assert_eq!(q.quantized.get(20, 26, 0), Some(1 << 4));
        // Far from the edge nothing survives; border pixels are always zero.
        assert_eq!(q.quantized.get(2, 2, 0), Some(0));
        assert!(q.quantized.row(0).iter().all(|&v| v == 0));
        assert!(q.quantized.data().iter().all(|&v| v == 0 || label_of(v).is_some()));
    }

    #[test]
    fn magic_rounding_is_half_even() {
        for (v, r) in [(0.5f32, 0u8), (1.5, 2), (2.5, 2), (2.4999, 2), (15.6, 16), (300.0, 255)] {
            assert_eq!(round_half_even_small(v), r, "{v}");
            assert_eq!(round_half_even_small(v), v.round_ties_even().clamp(0.0, 255.0) as u8);
        }
    }

    #[test]
    fn rejects_bad_images() {
        assert!(quantize_color_gradients(&Image::zeros(2, 9, 3).unwrap(), 10.0).is_err());
        assert!(quantize_color_gradients(&Image::zeros(9, 9, 5).unwrap(), 10.0).is_err());
    }
}
