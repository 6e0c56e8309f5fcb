//! Scene-side gradient quantization (LINE-2D paper §2.2; OpenCV `quantizedOrientations` +
//! `hysteresisGradient`), the per-frame part of [`super::Detector::prepare_into`]. Same
//! bytes as [`super::quantize_color_gradients`]`(..).quantized`, faster:
//!
//! - it streams over row bands with small ring buffers (7×7 `GaussianBlur` rows, 3×3 Sobel
//!   rows, 3×3 vote rows) kept in a reusable [`QuantizeWorkspace`], so nothing is allocated
//!   per frame and the intermediates stay in cache;
//! - it keeps only what the scene needs: a bin and a strong flag per pixel (no magnitude or
//!   derivative images);
//! - every row kernel is branch-free over planar rows (the source row is deinterleaved
//!   once): strongest channel by select, `fastAtan2` by select, the nibble vote, so LLVM
//!   vectorizes them; with [`Kernel::Auto`] the whole band is compiled for AVX2 when the CPU
//!   has it (x86_64), otherwise the portable build runs (the scalar reference).

use rayon::prelude::*;

use super::quantize::{
    round_half_even_small, BINS_360, NIBBLE_BITS, NIBBLE_GE5_BIAS, NIBBLE_TOP_BITS,
};
use super::simd::Kernel;
use super::LinemodError;
#[cfg(target_arch = "x86_64")]
use crate::vision::filter_rows::has_avx2;
use crate::vision::filter_rows::{
    blur_h_row_generic, blur_v_row_generic, clamp_index, BLUR_RADIUS, BLUR_TAPS,
};
use crate::vision::gradient::{ATAN2_EPS, ATAN2_P1, ATAN2_P3, ATAN2_P5, ATAN2_P7};
use crate::vision::{pyr_down_into, FilterScratch, Image};

/// Most interleaved channels the quantizer accepts (OpenCV `ColorGradient` takes 1–4).
pub const MAX_CHANNELS: usize = 4;
/// Smallest image side: the 3×3 Sobel and vote need an interior.
const MIN_SIDE: usize = 3;
/// Slots of the horizontal-blur ring (≥ [`BLUR_TAPS`] rows; a power of two).
const H_RING: usize = 8;
/// Slots of the blurred-row ring (≥ the 3 rows of a Sobel; a power of two).
const B_RING: usize = 4;
/// Slots of the vote-row ring (≥ the 3 rows of a vote; a power of two).
const V_RING: usize = 4;
/// Row bands per rayon thread (load balance; results do not depend on the banding).
const BANDS_PER_THREAD: usize = 4;
/// Fewest rows per band (each band recomputes a few halo rows).
const MIN_BAND_ROWS: usize = 16;
/// Angles of `fastAtan2`'s octant reflections, in degrees.
const QUARTER_TURN_DEG: f32 = 90.0;
/// Half a turn in degrees.
const HALF_TURN_DEG: f32 = 180.0;
/// A full turn in degrees.
const FULL_TURN_DEG: f32 = 360.0;
/// Orientation bins over 360° are folded to 8 (opposite directions) with this mask.
const FOLD_MASK: u8 = 7;
/// Bit position of the top bit of the nibble of bin 0 in a vote word.
const NIBBLE_TOP_SHIFT: u32 = NIBBLE_BITS - 1;

/// Reusable buffers of [`quantize_pyramid_into`]: once warm, quantizing frames of the same
/// size allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct QuantizeWorkspace {
    /// Per band ring buffers.
    bands: Vec<BandScratch>,
    /// Source images of the pyramid levels ≥ 1 (`pyrDown` of the previous level).
    levels: Vec<Image<u8>>,
    /// `pyrDown` intermediates.
    filter: FilterScratch,
}

/// Ring buffers of one row band.
#[derive(Debug, Clone, Default)]
struct BandScratch {
    /// One source row, deinterleaved: `c` planes of `w` bytes.
    planes: Vec<u8>,
    /// [`H_RING`] horizontal-blur rows, `c` planes each.
    hring: Vec<u16>,
    /// [`B_RING`] blurred rows, `c` planes each.
    bring: Vec<u8>,
    /// Bins of one row (0 on the border).
    label: Vec<u8>,
    /// `1 << 4·bin` of one row.
    packed: Vec<u32>,
    /// [`V_RING`] rows of horizontal 3-sums of `packed`.
    hsum: Vec<u32>,
    /// [`V_RING`] rows of strong flags (1 where |∇|² > threshold², 0 on the border).
    strong: Vec<u8>,
}

impl BandScratch {
    fn reserve(&mut self, w: usize, c: usize) {
        self.planes.resize(c * w, 0);
        self.hring.resize(H_RING * c * w, 0);
        self.bring.resize(B_RING * c * w, 0);
        self.label.resize(w, 0);
        self.packed.resize(w, 0);
        self.hsum.resize(V_RING * w, 0);
        self.strong.resize(V_RING * w, 0);
    }
}

/// `cv::fastAtan2(y, x)` as [`crate::vision::fast_atan2_deg`] (same operations in the same
/// order, so the same f32), with selects instead of branches so that it vectorizes.
#[inline(always)]
fn fast_atan2_deg_select(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ax < ay;
    let (num, den) = if steep { (ax, ay) } else { (ay, ax) };
    let c = num / (den + ATAN2_EPS);
    let c2 = c * c;
    let p = (((ATAN2_P7 * c2 + ATAN2_P5) * c2 + ATAN2_P3) * c2 + ATAN2_P1) * c;
    let a = if steep { QUARTER_TURN_DEG - p } else { p };
    let a = if x < 0.0 { HALF_TURN_DEG - a } else { a };
    if y < 0.0 {
        FULL_TURN_DEG - a
    } else {
        a
    }
}

/// The one-hot byte `1 << b` of a vote word whose only set bit is the top bit of nibble b
/// (0 for 0): gathers bits 3, 7, …, 31 into bits 0..8 (a branch-free `pext`).
#[inline(always)]
fn nibble_tops_to_bits(ge5: u32) -> u8 {
    /// Bit 4b: the nibble-top bits shifted down to bit 0 of each nibble.
    const NIBBLE_LOW_BITS: u32 = 0x1111_1111;
    /// After folding pairs of nibbles: two bits per byte.
    const PAIR_BITS: u32 = 0x0303_0303;
    /// After folding pairs of bytes: four bits per half word.
    const QUAD_BITS: u32 = 0x000F_000F;
    /// After folding the half words: the eight bits.
    const BYTE_BITS: u32 = 0x0000_00FF;
    let t = (ge5 >> NIBBLE_TOP_SHIFT) & NIBBLE_LOW_BITS;
    let t = (t | (t >> 3)) & PAIR_BITS;
    let t = (t | (t >> 6)) & QUAD_BITS;
    ((t | (t >> 12)) & BYTE_BITS) as u8
}

/// The `w − 2` bytes from column `o` of each of the `C` planes (of `w` bytes) of `rows`.
#[inline(always)]
fn taps<const C: usize>(rows: &[u8], w: usize, o: usize) -> [&[u8]; C] {
    let n = w - 2;
    std::array::from_fn(|ch| &rows[ch * w + o..ch * w + o + n])
}

/// Strongest-channel Sobel, strong flag and bin of the interior pixels of one row from the
/// blurred rows above, at and below it (`C` planes of `w` bytes each). OpenCV keeps the
/// first channel whose dx² + dy² is ≥ all others; the bin is `cvRound(fastAtan2 · 16/360)`
/// folded to 8. Border pixels get bin 0 and are never strong.
#[inline(always)]
fn label_row<const C: usize>(
    (up, mid, down): (&[u8], &[u8], &[u8]),
    w: usize,
    threshold_sq: f32,
    label: &mut [u8],
    strong: &mut [u8],
) {
    let n = w - 2;
    let scale = BINS_360 / FULL_TURN_DEG;
    let (ul, uc, ur) = (taps::<C>(up, w, 0), taps::<C>(up, w, 1), taps::<C>(up, w, 2));
    let (ml, mr) = (taps::<C>(mid, w, 0), taps::<C>(mid, w, 2));
    let (dl, dc, dr) = (taps::<C>(down, w, 0), taps::<C>(down, w, 1), taps::<C>(down, w, 2));
    let (lab, st) = (&mut label[1..1 + n], &mut strong[1..1 + n]);
    for i in 0..n {
        let (mut best, mut gx, mut gy) = (-1i32, 0i32, 0i32);
        for ch in 0..C {
            let p = |t: &[&[u8]; C]| i32::from(t[ch][i]);
            let dx = (p(&ur) - p(&ul)) + 2 * (p(&mr) - p(&ml)) + (p(&dr) - p(&dl));
            let dy = (p(&dl) - p(&ul)) + 2 * (p(&dc) - p(&uc)) + (p(&dr) - p(&ur));
            let m = dx * dx + dy * dy;
            let better = m > best;
            best = if better { m } else { best };
            gx = if better { dx } else { gx };
            gy = if better { dy } else { gy };
        }
        st[i] = u8::from(best as f32 > threshold_sq);
        let angle = fast_atan2_deg_select(gy as f32, gx as f32);
        lab[i] = round_half_even_small(angle * scale) & FOLD_MASK;
    }
    for x in [0, w - 1] {
        label[x] = 0;
        strong[x] = 0;
    }
}

/// Horizontal 3-sums of the packed vote words `1 << 4·bin` of one row (interior pixels).
#[inline(always)]
fn hsum_row(label: &[u8], packed: &mut [u32], hsum: &mut [u32]) {
    let w = label.len().min(packed.len()).min(hsum.len());
    for (p, &l) in packed[..w].iter_mut().zip(&label[..w]) {
        *p = 1u32 << (NIBBLE_BITS * u32::from(l));
    }
    let n = w - 2;
    let (a, b, c) = (&packed[..n], &packed[1..1 + n], &packed[2..2 + n]);
    for (i, o) in hsum[1..1 + n].iter_mut().enumerate() {
        *o = a[i] + b[i] + c[i];
    }
}

/// 3×3 majority vote (OpenCV `hysteresisGradient`) of one row: at most one bin can reach
/// [`super::quantize::NEIGHBOR_THRESHOLD`] = 5 of 9 votes, so "the first bin with the most
/// votes, if ≥ 5" is "the bin whose count is ≥ 5"; strong pixels keep it as a one-hot byte.
#[inline(always)]
fn vote_row((hu, hm, hd): (&[u32], &[u32], &[u32]), strong: &[u8], out: &mut [u8]) {
    let w = out.len();
    let n = w - 2;
    let (hu, hm, hd, st) = (&hu[1..1 + n], &hm[1..1 + n], &hd[1..1 + n], &strong[1..1 + n]);
    for (i, o) in out[1..1 + n].iter_mut().enumerate() {
        let votes = hu[i] + hm[i] + hd[i];
        let ge5 = (votes + NIBBLE_GE5_BIAS) & NIBBLE_TOP_BITS;
        *o = nibble_tops_to_bits(ge5) & 0u8.wrapping_sub(st[i]);
    }
    out[0] = 0;
    out[w - 1] = 0;
}

/// Splits a row of `w` pixels with `C` interleaved channels into `C` planes of `w` bytes.
#[inline(always)]
fn deinterleave<const C: usize>(row: &[u8], w: usize, planes: &mut [u8]) {
    let mut it = planes.chunks_exact_mut(w);
    let mut planes: [&mut [u8]; C] = std::array::from_fn(|_| it.next().unwrap_or_default());
    let row = &row[..w * C];
    for (ch, plane) in planes.iter_mut().enumerate() {
        for (o, px) in plane.iter_mut().zip(row.chunks_exact(C)) {
            *o = px[ch];
        }
    }
}

/// Quantizes the output rows `y0 .. y0 + out.len() / w` of a `C`-channel image into `out`.
#[inline(always)]
fn quantize_band<const C: usize>(
    src: &Image<u8>,
    threshold_sq: f32,
    y0: usize,
    out: &mut [u8],
    s: &mut BandScratch,
) {
    let (w, h) = (src.width(), src.height());
    let y1 = y0 + out.len() / w;
    for y in [0, h - 1] {
        if (y0..y1).contains(&y) {
            out[(y - y0) * w..(y - y0 + 1) * w].fill(0);
        }
    }
    // Interior output rows [ya, yb) need vote rows ya − 1 ..= yb, whose interior ones
    // (la ..= lb) need blurred rows la − 1 ..= lb + 1.
    let (ya, yb) = (y0.max(1), y1.min(h - 1));
    if ya >= yb {
        return;
    }
    let plane = C * w;
    let la = (ya - 1).max(1);
    let mut next_b = la - 1;
    let mut next_h = next_b.saturating_sub(BLUR_RADIUS);
    for r in ya - 1..=yb {
        let slot = r % V_RING;
        if r == 0 || r == h - 1 {
            s.label.fill(0);
        } else {
            while next_b <= r + 1 {
                let b = next_b;
                // Horizontal pass (per plane) of every source row the blurred row b reads.
                while next_h <= (b + BLUR_RADIUS).min(h - 1) {
                    let row = src.row(next_h);
                    let hslot = &mut s.hring[(next_h % H_RING) * plane..][..plane];
                    if C == 1 {
                        blur_h_row_generic(row, 1, hslot);
                    } else {
                        deinterleave::<C>(row, w, &mut s.planes);
                        for ch in 0..C {
                            let p = &s.planes[ch * w..(ch + 1) * w];
                            blur_h_row_generic(p, 1, &mut hslot[ch * w..(ch + 1) * w]);
                        }
                    }
                    next_h += 1;
                }
                let brow = &mut s.bring[(b % B_RING) * plane..][..plane];
                for ch in 0..C {
                    let rows: [&[u16]; BLUR_TAPS] = std::array::from_fn(|k| {
                        let sy = clamp_index(b as isize + k as isize - BLUR_RADIUS as isize, h);
                        &s.hring[(sy % H_RING) * plane + ch * w..][..w]
                    });
                    blur_v_row_generic(rows, &mut brow[ch * w..(ch + 1) * w]);
                }
                next_b += 1;
            }
            let b = |y: usize| &s.bring[(y % B_RING) * plane..][..plane];
            let strong = &mut s.strong[slot * w..(slot + 1) * w];
            label_row::<C>((b(r - 1), b(r), b(r + 1)), w, threshold_sq, &mut s.label, strong);
        }
        hsum_row(&s.label, &mut s.packed, &mut s.hsum[slot * w..(slot + 1) * w]);
        if r > ya {
            let y = r - 1;
            let v = |y: usize| &s.hsum[(y % V_RING) * w..][..w];
            let strong = &s.strong[(y % V_RING) * w..][..w];
            vote_row((v(y - 1), v(y), v(r)), strong, &mut out[(y - y0) * w..(y - y0 + 1) * w]);
        }
    }
}

/// [`quantize_band`] for a runtime channel count in 1..=[`MAX_CHANNELS`].
#[inline(always)]
fn quantize_band_any(
    src: &Image<u8>,
    threshold_sq: f32,
    y0: usize,
    out: &mut [u8],
    s: &mut BandScratch,
) {
    match src.channels() {
        1 => quantize_band::<1>(src, threshold_sq, y0, out, s),
        2 => quantize_band::<2>(src, threshold_sq, y0, out, s),
        3 => quantize_band::<3>(src, threshold_sq, y0, out, s),
        _ => quantize_band::<4>(src, threshold_sq, y0, out, s),
    }
}

/// [`quantize_band_any`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn quantize_band_avx2(
    src: &Image<u8>,
    threshold_sq: f32,
    y0: usize,
    out: &mut [u8],
    s: &mut BandScratch,
) {
    quantize_band_any(src, threshold_sq, y0, out, s)
}

fn quantize_band_dispatch(
    src: &Image<u8>,
    threshold_sq: f32,
    y0: usize,
    out: &mut [u8],
    s: &mut BandScratch,
    kernel: Kernel,
) {
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Auto && has_avx2() {
        // SAFETY: AVX2 was detected at runtime just above, the only requirement of the
        // AVX2 copy.
        unsafe { quantize_band_avx2(src, threshold_sq, y0, out, s) };
        return;
    }
    let _ = kernel;
    quantize_band_any(src, threshold_sq, y0, out, s)
}

fn check_image(image: &Image<u8>) -> Result<(), LinemodError> {
    let (w, h, c) = (image.width(), image.height(), image.channels());
    if c > MAX_CHANNELS || w < MIN_SIDE || h < MIN_SIDE {
        return Err(LinemodError::BadInput {
            what: "image",
            detail: format!("{w}x{h}x{c}: need at least 3x3 and 1-4 channels"),
        });
    }
    Ok(())
}

/// Makes `img` a zeroed-on-creation `w × h × c` image, keeping it when it already is one.
fn reshape(img: &mut Image<u8>, w: usize, h: usize, c: usize) -> Result<(), LinemodError> {
    if img.width() != w || img.height() != h || img.channels() != c {
        *img = Image::zeros(w, h, c)?;
    }
    Ok(())
}

/// Quantizes one level with bands of `band_rows` rows.
fn quantize_level(
    src: &Image<u8>,
    weak_threshold: f32,
    out: &mut Image<u8>,
    bands: &mut Vec<BandScratch>,
    band_rows: usize,
    kernel: Kernel,
) -> Result<(), LinemodError> {
    check_image(src)?;
    let (w, h, c) = (src.width(), src.height(), src.channels());
    reshape(out, w, h, 1)?;
    let band_rows = band_rows.clamp(1, h);
    let n = h.div_ceil(band_rows);
    if bands.len() < n {
        bands.resize_with(n, BandScratch::default);
    }
    let threshold_sq = weak_threshold * weak_threshold;
    out.data_mut().par_chunks_mut(band_rows * w).zip(bands.par_iter_mut()).enumerate().for_each(
        |(i, (rows, s))| {
            s.reserve(w, c);
            quantize_band_dispatch(src, threshold_sq, i * band_rows, rows, s, kernel);
        },
    );
    Ok(())
}

/// Rows per band for an image of `h` rows on the current rayon pool.
fn default_band_rows(h: usize) -> usize {
    h.div_ceil(rayon::current_num_threads() * BANDS_PER_THREAD).max(MIN_BAND_ROWS)
}

/// The quantized orientations of `image` (1–4 interleaved channels), equal to
/// [`super::quantize_color_gradients`]`(image, weak_threshold)?.quantized`, into `out`
/// (reshaped to `w × h × 1` if needed), reusing `ws`.
///
/// # Errors
/// [`LinemodError::BadInput`] for more than 4 channels or an image under 3×3.
pub fn quantize_scene_into(
    image: &Image<u8>,
    weak_threshold: f32,
    out: &mut Image<u8>,
    ws: &mut QuantizeWorkspace,
    kernel: Kernel,
) -> Result<(), LinemodError> {
    let band_rows = default_band_rows(image.height());
    quantize_level(image, weak_threshold, out, &mut ws.bands, band_rows, kernel)
}

/// [`quantize_scene_into`] of every level of the pyramid of `image` (level l + 1 is
/// `pyrDown` of level l to ⌊w/2⌋ × ⌊h/2⌋, OpenCV `ColorGradientPyramid::pyrDown`), into
/// `out` (resized to `levels` images), reusing `ws`.
///
/// # Errors
/// [`LinemodError::BadInput`] for a level under 3×3 or more than 4 channels.
pub fn quantize_pyramid_into(
    image: &Image<u8>,
    weak_threshold: f32,
    levels: usize,
    out: &mut Vec<Image<u8>>,
    ws: &mut QuantizeWorkspace,
    kernel: Kernel,
) -> Result<(), LinemodError> {
    check_image(image)?;
    out.truncate(levels);
    while out.len() < levels {
        out.push(Image::zeros(1, 1, 1)?);
    }
    let sources = levels.saturating_sub(1);
    while ws.levels.len() < sources {
        ws.levels.push(Image::zeros(1, 1, 1)?);
    }
    for l in 0..sources {
        let (done, rest) = ws.levels.split_at_mut(l);
        let prev = if l == 0 { image } else { &done[l - 1] };
        let (w, h, c) = (prev.width() / 2, prev.height() / 2, prev.channels());
        check_image(prev)?;
        reshape(&mut rest[0], w, h, c)?;
        pyr_down_into(prev, &mut rest[0], &mut ws.filter)?;
    }
    for (l, q) in out.iter_mut().enumerate() {
        let src = if l == 0 { image } else { &ws.levels[l - 1] };
        let band_rows = default_band_rows(src.height());
        quantize_level(src, weak_threshold, q, &mut ws.bands, band_rows, kernel)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linemod::quantize_color_gradients;
    use crate::vision::{fast_atan2_deg, pyr_down};
    use rand::{Rng, SeedableRng};

    /// Random rectangles on a noisy background: long straight edges (majorities) and
    /// noise (weak, ambiguous and tied gradients).
    fn blocky(rng: &mut rand_chacha::ChaCha8Rng, w: usize, h: usize, c: usize) -> Image<u8> {
        let mut im = Image::<u8>::zeros(w, h, c).unwrap();
        for v in im.data_mut() {
            *v = rng.random_range(0..40);
        }
        for _ in 0..(w * h / 64).max(2) {
            let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
            let (x1, y1) =
                ((x0 + rng.random_range(1..=w)).min(w), (y0 + rng.random_range(1..=h)).min(h));
            let col: Vec<u8> = (0..c).map(|_| rng.random()).collect();
            for y in y0..y1 {
                for x in x0..x1 {
                    for (ch, &v) in col.iter().enumerate() {
                        im.set(x, y, ch, v);
                    }
                }
            }
        }
        im
    }

    #[test]
    fn select_atan2_equals_fast_atan2_on_every_sobel_pair() {
        // |dx|, |dy| ≤ 4·255 for 8-bit Sobel.
        let lim = 1020i32;
        for dy in -lim..=lim {
            for dx in -lim..=lim {
                let (x, y) = (dx as f32, dy as f32);
                let a = fast_atan2_deg_select(y, x);
                assert_eq!(a.to_bits(), fast_atan2_deg(y, x).to_bits(), "({dx}, {dy})");
            }
        }
    }

    #[test]
    fn nibble_tops_compress_to_one_hot() {
        assert_eq!(nibble_tops_to_bits(0), 0);
        for b in 0..8u32 {
            assert_eq!(nibble_tops_to_bits(1 << (NIBBLE_BITS * b + NIBBLE_TOP_SHIFT)), 1 << b);
        }
    }

    #[test]
    fn scene_quantizer_equals_the_reference_path() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut ws = QuantizeWorkspace::default();
        let mut out = Image::zeros(1, 1, 1).unwrap();
        let mut edges = 0usize;
        let sizes =
            [(3usize, 3usize), (4, 5), (5, 3), (7, 7), (8, 9), (13, 11), (37, 23), (64, 40)];
        for c in 1..=MAX_CHANNELS {
            for &(w, h) in &sizes {
                let im = blocky(&mut rng, w, h, c);
                for weak in [0.0f32, 10.0, 30.0] {
                    let expect = quantize_color_gradients(&im, weak).unwrap().quantized;
                    edges += expect.data().iter().filter(|&&v| v != 0).count();
                    for kernel in [Kernel::Scalar, Kernel::Auto] {
                        for band_rows in [1usize, 2, 3, 5, 16, h] {
                            let bands = &mut ws.bands;
                            quantize_level(&im, weak, &mut out, bands, band_rows, kernel).unwrap();
                            assert_eq!(
                                out, expect,
                                "{w}x{h}x{c} weak {weak} {kernel:?} {band_rows}"
                            );
                        }
                    }
                    quantize_scene_into(&im, weak, &mut out, &mut ws, Kernel::Auto).unwrap();
                    assert_eq!(out, expect, "{w}x{h}x{c} weak {weak}");
                }
            }
        }
        assert!(edges > 1000, "too few accepted gradients ({edges}) to test anything");
    }

    #[test]
    fn pyramid_equals_pyr_down_then_quantize() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        let mut ws = QuantizeWorkspace::default();
        let mut out = Vec::new();
        for (w, h, c) in [(101usize, 67usize, 3usize), (64, 48, 1), (23, 13, 4), (101, 67, 3)] {
            let im = blocky(&mut rng, w, h, c);
            quantize_pyramid_into(&im, 10.0, 2, &mut out, &mut ws, Kernel::Auto).unwrap();
            assert_eq!(out.len(), 2);
            assert_eq!(out[0], quantize_color_gradients(&im, 10.0).unwrap().quantized);
            let down = pyr_down(&im, w / 2, h / 2).unwrap();
            assert_eq!(out[1], quantize_color_gradients(&down, 10.0).unwrap().quantized);
        }
        let tiny = Image::<u8>::zeros(5, 5, 3).unwrap();
        assert!(quantize_pyramid_into(&tiny, 10.0, 2, &mut out, &mut ws, Kernel::Auto).is_err());
        let five = Image::<u8>::zeros(9, 9, 5).unwrap();
        assert!(quantize_scene_into(&five, 10.0, &mut out[0], &mut ws, Kernel::Auto).is_err());
    }

    #[test]
    fn same_size_frames_reuse_every_buffer() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let mut ws = QuantizeWorkspace::default();
        let mut out = Vec::new();
        let a = blocky(&mut rng, 96, 64, 3);
        let b = blocky(&mut rng, 96, 64, 3);
        quantize_pyramid_into(&a, 10.0, 3, &mut out, &mut ws, Kernel::Auto).unwrap();
        let ptrs = |out: &[Image<u8>], ws: &QuantizeWorkspace| -> Vec<*const u8> {
            let mut p: Vec<*const u8> = out.iter().map(|q| q.data().as_ptr()).collect();
            p.extend(ws.levels.iter().map(|l| l.data().as_ptr()));
            p.extend(ws.bands.iter().map(|s| s.hring.as_ptr().cast::<u8>()));
            p.extend(ws.bands.iter().map(|s| s.hsum.as_ptr().cast::<u8>()));
            p
        };
        let before = ptrs(&out, &ws);
        quantize_pyramid_into(&b, 10.0, 3, &mut out, &mut ws, Kernel::Auto).unwrap();
        assert_eq!(ptrs(&out, &ws), before, "a same-size frame reallocated a buffer");
        assert_eq!(out[0], quantize_color_gradients(&b, 10.0).unwrap().quantized);
    }

    #[test]
    fn prepare_into_equals_memories_of_the_reference_quantization() {
        use crate::linemod::{Detector, Line2dParams, PreparedImage};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
        let det = Detector::new(Line2dParams::default()).unwrap();
        let mut prepared = PreparedImage::default();
        for (w, h) in [(120usize, 90usize), (67, 41), (120, 90)] {
            let im = blocky(&mut rng, w, h, 3);
            det.prepare_into(&im, &mut prepared).unwrap();
            let down = pyr_down(&im, w / 2, h / 2).unwrap();
            let reference = vec![
                quantize_color_gradients(&im, 10.0).unwrap().quantized,
                quantize_color_gradients(&down, 10.0).unwrap().quantized,
            ];
            let mut expect = PreparedImage::default();
            expect.build_from_quantized(reference.clone(), &det.params().t_pyramid, det.kernel());
            assert_eq!(prepared.quantized, reference, "{w}x{h}");
            for (l, (m, e)) in prepared.levels.iter().zip(&expect.levels).enumerate() {
                assert_eq!(m.data, e.data, "{w}x{h} level {l} memories");
            }
        }
    }
}
