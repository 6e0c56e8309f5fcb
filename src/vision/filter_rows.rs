//! Row kernels of the separable 8-bit filters in [`super::filter`] (OpenCV `GaussianBlur`
//! 7×7 and `pyrDown`), written so that LLVM vectorizes them: the image border is handled
//! per pixel, the interior is a straight loop over interleaved bytes in u16/u32.
//!
//! Every kernel has a portable body (`#[inline(always)]`, so it can be inlined into callers
//! compiled with more target features) and a dispatcher that runs it compiled for AVX2 when
//! the CPU has it (x86_64 only; the arithmetic is integer, so both give the same bytes).

/// The 7-tap Gaussian of `GaussianBlur(ksize = 7, sigma = 0)` in Q8 (see
/// [`super::filter::GAUSSIAN7_Q8`]), as u16: a pass sums to at most 255·256 < 2¹⁶.
const G7: [u16; 7] = [8, 28, 56, 72, 56, 28, 8];
/// Radius of the 7×7 blur.
pub(crate) const BLUR_RADIUS: usize = 3;
/// Taps of the 7×7 blur.
pub(crate) const BLUR_TAPS: usize = 2 * BLUR_RADIUS + 1;
/// Both blur passes are Q8: the product is Q16, rounded half up once.
const BLUR_SHIFT: u32 = 16;
/// `pyrDown`'s 5-tap binomial kernel (sum 16 per pass, 256 for both).
const PYR: [u16; 5] = [1, 4, 6, 4, 1];
/// Radius of `pyrDown`'s kernel.
pub(crate) const PYR_RADIUS: usize = 2;
/// Taps of `pyrDown`'s kernel.
pub(crate) const PYR_TAPS: usize = 2 * PYR_RADIUS + 1;
/// `pyrDown` divides the 2-D sum by 256 = 2⁸ with rounding half up.
const PYR_SHIFT: u32 = 8;

/// `BORDER_REPLICATE` index.
#[inline(always)]
pub(crate) fn clamp_index(i: isize, n: usize) -> usize {
    i.clamp(0, n as isize - 1) as usize
}

/// OpenCV `BORDER_REFLECT_101` index (`gfedcb|abcdefgh|gfedcba`).
#[inline]
pub(crate) fn reflect101(mut i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

/// True when the AVX2 copies of the kernels may run.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// Horizontal pass of the 7×7 blur over one row of `c` interleaved channels: `out[i]` is the
/// exact Q8 sum of the 7 samples around byte i (`BORDER_REPLICATE`), ≤ 255·256.
#[inline(always)]
pub(crate) fn blur_h_row_generic(row: &[u8], c: usize, out: &mut [u16]) {
    let n = row.len().min(out.len());
    let w = n / c.max(1);
    let r = BLUR_RADIUS;
    // Border pixels: replicated samples, per pixel.
    let border = |x: usize, out: &mut [u16]| {
        for ch in 0..c {
            let mut acc = 0u16;
            for (k, &kv) in G7.iter().enumerate() {
                let sx = clamp_index(x as isize + k as isize - r as isize, w);
                acc += kv * u16::from(row[sx * c + ch]);
            }
            out[x * c + ch] = acc;
        }
    };
    if w <= 2 * r {
        (0..w).for_each(|x| border(x, out));
        return;
    }
    (0..r).chain(w - r..w).for_each(|x| border(x, out));
    // Interior bytes r·c .. (w − r)·c: tap k of byte i is row[i + (k − r)·c]; symmetric pairs.
    let m = (w - 2 * r) * c;
    let tap = |k: usize| &row[k * c..k * c + m];
    let (t0, t1, t2, t3, t4, t5, t6) = (tap(0), tap(1), tap(2), tap(3), tap(4), tap(5), tap(6));
    let out = &mut out[r * c..r * c + m];
    for i in 0..m {
        let p = |t: &[u8]| u16::from(t[i]);
        out[i] = G7[0] * (p(t0) + p(t6))
            + G7[1] * (p(t1) + p(t5))
            + G7[2] * (p(t2) + p(t4))
            + G7[3] * p(t3);
    }
}

/// Vertical pass of the 7×7 blur: rounds the Q16 sum of the 7 horizontal-pass rows half up,
/// `(Σ G·H + 2¹⁵) >> 16`, in u16 lanes (twice as many per vector as u32, no 32-bit
/// multiplies). With H = 256·Hhi + Hlo the sum is 256·Thi + Tlo, Thi = Σ G·Hhi and
/// Tlo = Σ G·Hlo each ≤ 256·255; so the result is `(Thi + (Tlo >> 8) + 2⁷) >> 8` (nested
/// floors), whose partial sums stay ≤ 255·256 + 2⁷ because every H ≤ 255·256.
#[inline(always)]
pub(crate) fn blur_v_row_generic(rows: [&[u16]; BLUR_TAPS], out: &mut [u8]) {
    /// Bits of the low part of a horizontal sum.
    const LOW_BITS: u32 = 8;
    const LOW_MASK: u16 = (1 << LOW_BITS) - 1;
    let n = rows.iter().map(|r| r.len()).fold(out.len(), usize::min);
    let [r0, r1, r2, r3, r4, r5, r6] = rows.map(|r| &r[..n]);
    let round = 1u16 << (BLUR_SHIFT - LOW_BITS - 1);
    for (i, o) in out[..n].iter_mut().enumerate() {
        let (hi, lo) = (|t: &[u16]| t[i] >> LOW_BITS, |t: &[u16]| t[i] & LOW_MASK);
        let t_hi = G7[0] * (hi(r0) + hi(r6))
            + G7[1] * (hi(r1) + hi(r5))
            + G7[2] * (hi(r2) + hi(r4))
            + G7[3] * hi(r3);
        let t_lo = G7[0] * (lo(r0) + lo(r6))
            + G7[1] * (lo(r1) + lo(r5))
            + G7[2] * (lo(r2) + lo(r4))
            + G7[3] * lo(r3);
        *o = ((t_hi + (t_lo >> LOW_BITS) + round) >> (BLUR_SHIFT - LOW_BITS)) as u8;
    }
}

/// Vertical pass of `pyrDown` (done first; the sums are exact, so the order does not matter):
/// the 5-tap sum of the rows, ≤ 16·255.
#[inline(always)]
pub(crate) fn pyr_v_row_generic(rows: [&[u8]; PYR_TAPS], out: &mut [u16]) {
    let n = rows.iter().map(|r| r.len()).fold(out.len(), usize::min);
    let [r0, r1, r2, r3, r4] = rows.map(|r| &r[..n]);
    for (i, o) in out[..n].iter_mut().enumerate() {
        let p = |t: &[u8]| u16::from(t[i]);
        *o = PYR[0] * (p(r0) + p(r4)) + PYR[1] * (p(r1) + p(r3)) + PYR[2] * p(r2);
    }
}

/// Horizontal pass of `pyrDown` on a vertical-pass row `v` of `w = v.len() / C` pixels into
/// the `dw` output pixels of `out` (`BORDER_REFLECT_101`, rounding `(v + 128) >> 8`). The
/// interior is filtered at full resolution into `full` (contiguous, vectorizes) and then
/// every other pixel is kept.
#[inline(always)]
pub(crate) fn pyr_h_row_generic<const C: usize>(v: &[u16], full: &mut [u8], out: &mut [u8]) {
    let w = v.len() / C;
    let dw = out.len() / C;
    let r = PYR_RADIUS;
    let round = 1u16 << (PYR_SHIFT - 1);
    let border = |x: usize, out: &mut [u8]| {
        for ch in 0..C {
            let mut acc = round;
            for (k, &kv) in PYR.iter().enumerate() {
                let sx = reflect101((2 * x + k) as isize - r as isize, w);
                acc += kv * v[sx * C + ch];
            }
            out[x * C + ch] = (acc >> PYR_SHIFT) as u8;
        }
    };
    // Interior output pixels x: 2x − r ≥ 0 and 2x + r ≤ w − 1.
    let (x0, x1) = (1usize, if w > 2 * r { ((w - 1 - r) / 2 + 1).min(dw) } else { 0 });
    if x1 <= x0 {
        (0..dw).for_each(|x| border(x, out));
        return;
    }
    (0..x0).chain(x1..dw).for_each(|x| border(x, out));
    // Full-resolution pixels 2·x0 ..= 2·(x1 − 1), i.e. bytes from b0, m of them.
    let b0 = 2 * x0 * C;
    let m = (2 * (x1 - 1) - 2 * x0 + 1) * C;
    let tap = |k: usize| &v[b0 + k * C - r * C..b0 + k * C - r * C + m];
    let (t0, t1, t2, t3, t4) = (tap(0), tap(1), tap(2), tap(3), tap(4));
    let full = &mut full[..m];
    for (i, o) in full.iter_mut().enumerate() {
        let acc = PYR[0] * (t0[i] + t4[i]) + PYR[1] * (t1[i] + t3[i]) + PYR[2] * t2[i] + round;
        *o = (acc >> PYR_SHIFT) as u8;
    }
    let dst = &mut out[x0 * C..x1 * C];
    for (o, f) in dst.chunks_exact_mut(C).zip(full.chunks(2 * C)) {
        o.copy_from_slice(&f[..C]);
    }
}

/// [`pyr_h_row_generic`] for a runtime channel count (`full` needs `v.len()` bytes).
#[inline(always)]
fn pyr_h_row_any(v: &[u16], c: usize, full: &mut [u8], out: &mut [u8]) {
    match c {
        1 => pyr_h_row_generic::<1>(v, full, out),
        2 => pyr_h_row_generic::<2>(v, full, out),
        3 => pyr_h_row_generic::<3>(v, full, out),
        4 => pyr_h_row_generic::<4>(v, full, out),
        _ => {
            // Rare channel counts: per pixel with reflected indices.
            let (w, dw) = (v.len() / c, out.len() / c);
            for x in 0..dw {
                for ch in 0..c {
                    let mut acc = 1u16 << (PYR_SHIFT - 1);
                    for (k, &kv) in PYR.iter().enumerate() {
                        let sx = reflect101((2 * x + k) as isize - PYR_RADIUS as isize, w);
                        acc += kv * v[sx * c + ch];
                    }
                    out[x * c + ch] = (acc >> PYR_SHIFT) as u8;
                }
            }
        }
    }
}

/// Declares `$name`, which runs `$generic` compiled for AVX2 when available, else as is.
macro_rules! dispatch {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $generic:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) {
            $generic($($arg),*)
        }

        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if has_avx2() {
                // SAFETY: AVX2 was detected at runtime just above, the only requirement of
                // the AVX2 copy.
                unsafe { $avx2($($arg),*) };
                return;
            }
            $generic($($arg),*)
        }
    };
}

dispatch!(
    /// [`blur_h_row_generic`], AVX2 when available.
    blur_h_row, blur_h_row_avx2, blur_h_row_generic, (row: &[u8], c: usize, out: &mut [u16])
);
dispatch!(
    /// [`blur_v_row_generic`], AVX2 when available.
    blur_v_row, blur_v_row_avx2, blur_v_row_generic, (rows: [&[u16]; BLUR_TAPS], out: &mut [u8])
);
dispatch!(
    /// [`pyr_v_row_generic`], AVX2 when available.
    pyr_v_row, pyr_v_row_avx2, pyr_v_row_generic, (rows: [&[u8]; PYR_TAPS], out: &mut [u16])
);
dispatch!(
    /// [`pyr_h_row_generic`] for any channel count, AVX2 when available.
    pyr_h_row, pyr_h_row_avx2, pyr_h_row_any, (v: &[u16], c: usize, full: &mut [u8], out: &mut [u8])
);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Largest horizontal-pass sum, 255·256.
    const H_MAX: u16 = 255 * 256;

    /// Straight per-pixel references with clamped / reflected indices.
    fn blur_h_ref(row: &[u8], c: usize) -> Vec<u16> {
        let w = row.len() / c;
        (0..row.len())
            .map(|i| {
                let (x, ch) = (i / c, i % c);
                (0..BLUR_TAPS)
                    .map(|k| {
                        let sx = clamp_index(x as isize + k as isize - BLUR_RADIUS as isize, w);
                        G7[k] * u16::from(row[sx * c + ch])
                    })
                    .sum()
            })
            .collect()
    }

    fn pyr_h_ref(v: &[u16], c: usize, dw: usize) -> Vec<u8> {
        let w = v.len() / c;
        (0..dw * c)
            .map(|i| {
                let (x, ch) = (i / c, i % c);
                let s: u16 = (0..PYR_TAPS)
                    .map(|k| {
                        let sx = reflect101((2 * x + k) as isize - PYR_RADIUS as isize, w);
                        PYR[k] * v[sx * c + ch]
                    })
                    .sum();
                ((s + 128) >> 8) as u8
            })
            .collect()
    }

    #[test]
    fn row_kernels_match_per_pixel_references() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for c in 1..=5usize {
            for w in [1usize, 2, 3, 5, 6, 7, 8, 9, 13, 40, 67] {
                let row: Vec<u8> = (0..w * c).map(|_| rng.random()).collect();
                let expect = blur_h_ref(&row, c);
                let mut a = vec![0u16; w * c];
                let mut b = vec![0u16; w * c];
                blur_h_row_generic(&row, c, &mut a);
                blur_h_row(&row, c, &mut b);
                assert_eq!(a, expect, "blur h c {c} w {w}");
                assert_eq!(b, expect, "blur h dispatch c {c} w {w}");
                let v: Vec<u16> = (0..w * c).map(|_| rng.random_range(0..=4080)).collect();
                for dw in [w / 2, w.div_ceil(2), w / 2 + 1] {
                    if dw == 0 || (2 * dw).abs_diff(w) > 2 {
                        continue;
                    }
                    let expect = pyr_h_ref(&v, c, dw);
                    let (mut full, mut a, mut b) =
                        (vec![0u8; w * c], vec![0; dw * c], vec![0; dw * c]);
                    pyr_h_row_any(&v, c, &mut full, &mut a);
                    pyr_h_row(&v, c, &mut full, &mut b);
                    assert_eq!(a, expect, "pyr h c {c} w {w} dw {dw}");
                    assert_eq!(b, expect, "pyr h dispatch c {c} w {w} dw {dw}");
                }
            }
        }
    }

    #[test]
    fn vertical_kernels_match_references() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let n = 77;
        // Random sums, plus columns at the extremes (all 255·256, all 0, one 255·256).
        let mut hrows: Vec<Vec<u16>> =
            (0..BLUR_TAPS).map(|_| (0..n).map(|_| rng.random_range(0..=H_MAX)).collect()).collect();
        for (k, row) in hrows.iter_mut().enumerate() {
            row[0] = H_MAX;
            row[1] = 0;
            row[2] = if k == 3 { H_MAX } else { 0 };
            row[3] = H_MAX - 255 * (k as u16 % 2);
        }
        let rows: [&[u16]; BLUR_TAPS] = std::array::from_fn(|k| &hrows[k][..]);
        let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
        blur_v_row_generic(rows, &mut a);
        blur_v_row(rows, &mut b);
        for i in 0..n {
            let s: u32 = (0..BLUR_TAPS).map(|k| u32::from(G7[k]) * u32::from(rows[k][i])).sum();
            assert_eq!(u32::from(a[i]), (s + (1 << 15)) >> 16);
        }
        assert_eq!(a, b);
        let srows: Vec<Vec<u8>> =
            (0..PYR_TAPS).map(|_| (0..n).map(|_| rng.random()).collect()).collect();
        let rows: [&[u8]; PYR_TAPS] = std::array::from_fn(|k| &srows[k][..]);
        let (mut a, mut b) = (vec![0u16; n], vec![0u16; n]);
        pyr_v_row_generic(rows, &mut a);
        pyr_v_row(rows, &mut b);
        for i in 0..n {
            let s: u16 = (0..PYR_TAPS).map(|k| PYR[k] * u16::from(rows[k][i])).sum();
            assert_eq!(a[i], s);
        }
        assert_eq!(a, b);
    }
}
