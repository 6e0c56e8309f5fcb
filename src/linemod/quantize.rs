//! Gradient orientation quantization (LINE-2D paper §2.2 "Computing the Gradient
//! Orientations"; OpenCV `quantizedOrientations` + `hysteresisGradient`).

use rayon::prelude::*;

use super::LinemodError;
use crate::vision::{fast_atan2_deg, gaussian_blur_7x7, pyr_down, Image};

/// Orientation bins over 360° before folding opposite directions (16 → 8 with `& 7`).
pub(super) const BINS_360: f32 = 16.0;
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
/// 2²³ leaves the f32 rounded to an integer in the default rounding mode, and as 2²³ ≤ the
/// sum < 2²⁴ that integer is the low mantissa byte (no float-to-int conversion, which LLVM
/// does not vectorize for a saturating `as`).
#[inline(always)]
pub(super) fn round_half_even_small(v: f32) -> u8 {
    /// 2²³: f32 values at or above it have no fractional bits.
    const F32_INTEGER_LIMIT: f32 = 8_388_608.0;
    /// The mantissa bits that hold an integer ≤ 255 once 2²³ is added.
    const LOW_BYTE: u32 = 0xFF;
    ((v.clamp(0.0, 255.0) + F32_INTEGER_LIMIT).to_bits() & LOW_BYTE) as u8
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

/// Per-thread row buffers of [`gradient_row`].
#[derive(Default)]
struct RowScratch {
    dx: Vec<i16>,
    dy: Vec<i16>,
    mag: Vec<i32>,
}

/// The left, centre and right neighbours of the `n` interior bytes of a `C`-channel row.
fn taps<const C: usize>(row: &[u8], n: usize) -> (&[u8], &[u8], &[u8]) {
    (&row[..n], &row[C..C + n], &row[2 * C..2 * C + n])
}

/// [`strongest`] for every pixel of row triple (up, mid, down) with `C` channels (same
/// values). The interior is computed per interleaved byte in three plain loops that LLVM
/// vectorizes (Sobel in i16, |∇|² in i32), then the strongest channel is picked per pixel.
fn gradient_row<const C: usize>(
    (up, mid, down): (&[u8], &[u8], &[u8]),
    mag_row: &mut [f32],
    g_row: &mut [[i32; 2]],
    ws: &mut RowScratch,
) {
    let w = mag_row.len();
    for x in [0, w - 1] {
        let (dx, dy, m) = strongest(up, mid, down, x, w, C);
        mag_row[x] = m as f32;
        g_row[x] = [dx, dy];
    }
    // Interior byte k + C (pixel k / C + 1): left neighbour at k, right at k + 2C.
    let n = (w - 2) * C;
    ws.dx.resize(n, 0);
    ws.dy.resize(n, 0);
    ws.mag.resize(n, 0);
    let ((ul, uc, ur), (ml, _, mr), (dl, dc, dr)) =
        (taps::<C>(up, n), taps::<C>(mid, n), taps::<C>(down, n));
    let (dxs, dys, mags) = (&mut ws.dx[..n], &mut ws.dy[..n], &mut ws.mag[..n]);
    let v = |a: &[u8], k: usize| i16::from(a[k]);
    for (k, o) in dxs.iter_mut().enumerate() {
        *o = (v(ur, k) - v(ul, k)) + 2 * (v(mr, k) - v(ml, k)) + (v(dr, k) - v(dl, k));
    }
    for (k, o) in dys.iter_mut().enumerate() {
        *o = (v(dl, k) - v(ul, k)) + 2 * (v(dc, k) - v(uc, k)) + (v(dr, k) - v(ur, k));
    }
    for (o, (&gx, &gy)) in mags.iter_mut().zip(dxs.iter().zip(dys.iter())) {
        let (gx, gy) = (i32::from(gx), i32::from(gy));
        *o = gx * gx + gy * gy;
    }
    let interior = mag_row[1..w - 1].iter_mut().zip(&mut g_row[1..w - 1]);
    for (p, (mag, g)) in interior.enumerate() {
        // OpenCV keeps the first channel whose magnitude is ≥ all others.
        let mut best = p * C;
        for (k, &mv) in mags.iter().enumerate().take((p + 1) * C).skip(p * C + 1) {
            if mv > mags[best] {
                best = k;
            }
        }
        *mag = mags[best] as f32;
        *g = [i32::from(dxs[best]), i32::from(dys[best])];
    }
}

/// Per-bin vote counts of a 3×3 window, 4 bits per bin (bin b in bits 4b..4b+4): the
/// packed form of a pixel with bin b is `1 << 4b`, and 9 votes never overflow a nibble.
pub(super) const NIBBLE_BITS: u32 = 4;
/// Adding 3 to a nibble n ≤ 9 sets its top bit iff n ≥ [`NEIGHBOR_THRESHOLD`] (= 5).
pub(super) const NIBBLE_GE5_BIAS: u32 = 0x3333_3333;
/// The top bit of every nibble.
pub(super) const NIBBLE_TOP_BITS: u32 = 0x8888_8888;
const _: () = assert!(NEIGHBOR_THRESHOLD == 5, "the nibble test hard-codes 5 votes");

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
    magnitude_sq
        .data_mut()
        .par_chunks_mut(w)
        .zip(grad.par_chunks_mut(w))
        .enumerate()
        .for_each_init(RowScratch::default, |ws, (y, (mag_row, g_row))| {
            let rows = (
                smoothed.row(y.saturating_sub(1)),
                smoothed.row(y),
                smoothed.row((y + 1).min(h - 1)),
            );
            match c {
                1 => gradient_row::<1>(rows, mag_row, g_row, ws),
                2 => gradient_row::<2>(rows, mag_row, g_row, ws),
                3 => gradient_row::<3>(rows, mag_row, g_row, ws),
                _ => gradient_row::<4>(rows, mag_row, g_row, ws),
            }
        });
    let threshold_sq = weak_threshold * weak_threshold;
    // The bin of a pixel is only ever read by the 3×3 vote of a strong interior neighbour
    // (or itself), so the angle is computed only there; the output is unchanged.
    let mut raw: Image<u8> = Image::zeros(w, h, 1)?;
    let magd = magnitude_sq.data();
    // 1 on strong interior pixels, 0 elsewhere (the border never votes).
    let mut strong = vec![0u8; w * h];
    for y in 1..h - 1 {
        let (s_row, m_row) = (&mut strong[y * w..(y + 1) * w], &magd[y * w..(y + 1) * w]);
        for (s, &m) in s_row[1..w - 1].iter_mut().zip(&m_row[1..w - 1]) {
            *s = u8::from(m > threshold_sq);
        }
    }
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
    // 3×3 majority vote (OpenCV `hysteresisGradient`) on packed nibble counts: horizontal
    // 3-sums per row, then vertical. At most one bin can reach 5 of 9 votes, so "the first
    // bin with the most votes, if ≥ 5" is "the bin whose count is ≥ 5".
    let rawd = raw.data();
    let mut hsum = vec![0u32; w * h];
    hsum.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let r = &rawd[y * w..(y + 1) * w];
        let packed = |v: u8| 1u32 << (NIBBLE_BITS * u32::from(v & 7));
        for (x, o) in out.iter_mut().enumerate().take(w - 1).skip(1) {
            *o = packed(r[x - 1]) + packed(r[x]) + packed(r[x + 1]);
        }
    });
    let mut quantized: Image<u8> = Image::zeros(w, h, 1)?;
    quantized.data_mut().par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        if y == 0 || y == h - 1 {
            return;
        }
        let (hu, hm, hd) =
            (&hsum[(y - 1) * w..y * w], &hsum[y * w..(y + 1) * w], &hsum[(y + 1) * w..(y + 2) * w]);
        let mrow = &magd[y * w..(y + 1) * w];
        for x in 1..w - 1 {
            let votes = hu[x] + hm[x] + hd[x];
            let ge5 = (votes + NIBBLE_GE5_BIAS) & NIBBLE_TOP_BITS;
            if mrow[x] > threshold_sq && ge5 != 0 {
                out[x] = 1u8 << (ge5.trailing_zeros() / NIBBLE_BITS);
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
    fn gradient_rows_match_strongest() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for c in 1..=4usize {
            for w in [3usize, 4, 17, 40] {
                // Small values make equal channel magnitudes (ties) common.
                let hi = if w == 17 { 2 } else { 255 };
                let rows: Vec<Vec<u8>> = (0..3)
                    .map(|_| (0..w * c).map(|_| rng.random_range(0..=hi)).collect())
                    .collect();
                let mut mag = vec![0f32; w];
                let mut g = vec![[0i32; 2]; w];
                let mut ws = RowScratch::default();
                let r = (&rows[0][..], &rows[1][..], &rows[2][..]);
                match c {
                    1 => gradient_row::<1>(r, &mut mag, &mut g, &mut ws),
                    2 => gradient_row::<2>(r, &mut mag, &mut g, &mut ws),
                    3 => gradient_row::<3>(r, &mut mag, &mut g, &mut ws),
                    _ => gradient_row::<4>(r, &mut mag, &mut g, &mut ws),
                }
                for x in 0..w {
                    let (dx, dy, m) = strongest(r.0, r.1, r.2, x, w, c);
                    assert_eq!((g[x], mag[x]), ([dx, dy], m as f32), "c {c} w {w} x {x}");
                }
            }
        }
    }

    #[test]
    fn nibble_vote_is_the_histogram_majority() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        for _ in 0..5000 {
            // Few distinct labels so that majorities of 5+ occur often.
            let k = rng.random_range(1..=8u8);
            let labels: [u8; 9] = std::array::from_fn(|_| rng.random_range(0..k));
            let mut hist = [0u8; 8];
            let mut votes = 0u32;
            for &l in &labels {
                hist[usize::from(l)] += 1;
                votes += 1 << (NIBBLE_BITS * u32::from(l));
            }
            let mut best = 0usize;
            for (b, &votes) in hist.iter().enumerate().skip(1) {
                if votes > hist[best] {
                    best = b;
                }
            }
            let expect = (hist[best] >= NEIGHBOR_THRESHOLD).then_some(best as u32);
            let ge5 = (votes + NIBBLE_GE5_BIAS) & NIBBLE_TOP_BITS;
            let got = (ge5 != 0).then(|| ge5.trailing_zeros() / NIBBLE_BITS);
            assert_eq!(got, expect, "{labels:?}");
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
        for k in -64..=300 * 64 {
            let v = k as f32 / 64.0;
            assert_eq!(round_half_even_small(v), v.round_ties_even().clamp(0.0, 255.0) as u8);
        }
    }

    #[test]
    fn rejects_bad_images() {
        assert!(quantize_color_gradients(&Image::zeros(2, 9, 3).unwrap(), 10.0).is_err());
        assert!(quantize_color_gradients(&Image::zeros(9, 9, 5).unwrap(), 10.0).is_err());
    }
}
