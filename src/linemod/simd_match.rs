//! The matching kernels of LINE-2D (OpenCV `similarity`, `similarityLocal` and the scans
//! after them), register-blocked: each output block stays in SIMD registers while every
//! feature's memory row is added into it, so the accumulator is written once instead of
//! once per feature.
//!
//! Paths: x86_64 AVX-512BW (the coarse row sums), AVX2 (both runtime detected) and SSE2
//! (x86_64 baseline); other targets (aarch64) use portable fixed-size block loops that LLVM
//! lowers to NEON; and the plain scalar references (`*_scalar`), selected with [`Kernel::Scalar`]. `tests` check every
//! path gives identical bytes on random inputs of all lengths (tails included).

use super::simd::{add_assign_u8_scalar, Kernel};

/// Rows of the local search window (OpenCV 16 × 16).
const LOCAL_ROWS: usize = 16;
/// Bytes per row of the local search window.
const LOCAL_COLS: usize = 16;
/// Bytes of the local search window.
pub const LOCAL_BYTES: usize = LOCAL_ROWS * LOCAL_COLS;
/// Block of the portable [`sum_rows`] path (four NEON registers).
const PORTABLE_BLOCK: usize = 64;

/// `acc[i] = Σ_k data[starts[k] + i]` (wrapping bytes) for every `i < acc.len()`; starts
/// whose row `start..start + acc.len()` leaves `data` contribute nothing.
pub fn sum_rows(data: &[u8], starts: &[usize], acc: &mut [u8], kernel: Kernel) {
    let n = acc.len();
    let in_range = starts.iter().all(|&s| s.checked_add(n).is_some_and(|e| e <= data.len()));
    if kernel == Kernel::Scalar || !in_range {
        sum_rows_scalar(data, starts, acc);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    let done = if std::arch::is_x86_feature_detected!("avx512bw") {
        // SAFETY: AVX-512BW was detected just above; `in_range` as below.
        unsafe { sum_rows_avx512(data, starts, acc) }
    } else if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above; every start has start + n <= data.len()
        // (`in_range`), which is what `sum_rows_avx2` requires.
        unsafe { sum_rows_avx2(data, starts, acc) }
    } else {
        // SAFETY: SSE2 is part of the x86_64 baseline; `in_range` holds as above.
        unsafe { sum_rows_sse2(data, starts, acc) }
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = sum_rows_portable(data, starts, acc);
    sum_rows_tail(data, starts, acc, done);
}

/// Scalar reference of [`sum_rows`].
pub fn sum_rows_scalar(data: &[u8], starts: &[usize], acc: &mut [u8]) {
    acc.fill(0);
    let n = acc.len();
    for &s in starts {
        if let Some(row) = s.checked_add(n).and_then(|e| data.get(s..e)) {
            add_assign_u8_scalar(acc, row);
        }
    }
}

/// `acc[from..]` of [`sum_rows`] (every start in range).
fn sum_rows_tail(data: &[u8], starts: &[usize], acc: &mut [u8], from: usize) {
    let n = acc.len();
    let tail = &mut acc[from..];
    tail.fill(0);
    for &s in starts {
        add_assign_u8_scalar(tail, &data[s + from..s + n]);
    }
}

/// Portable blocked [`sum_rows`] prefix (multiple of [`PORTABLE_BLOCK`]); returns its
/// length. Bounds-checked slices, auto-vectorized.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
fn sum_rows_portable(data: &[u8], starts: &[usize], acc: &mut [u8]) -> usize {
    let n = acc.len();
    let mut i = 0;
    while i + PORTABLE_BLOCK <= n {
        let mut block = [0u8; PORTABLE_BLOCK];
        for &s in starts {
            let row = &data[s + i..s + i + PORTABLE_BLOCK];
            for (b, &v) in block.iter_mut().zip(row) {
                *b = b.wrapping_add(v);
            }
        }
        acc[i..i + PORTABLE_BLOCK].copy_from_slice(&block);
        i += PORTABLE_BLOCK;
    }
    i
}

/// Defines an x86_64 [`sum_rows`] prefix kernel over one vector type: blocks of four
/// registers, then single registers; returns the length done (a multiple of the width).
macro_rules! sum_rows_x86 {
    ($(#[$attr:meta])* $name:ident, $width:literal, $vec:ident, $zero:ident, $add:ident,
     $load:ident, $store:ident) => {
        $(#[$attr])*
        #[cfg(target_arch = "x86_64")]
        unsafe fn $name(data: &[u8], starts: &[usize], acc: &mut [u8]) -> usize {
            use std::arch::x86_64::{$add, $load, $store, $vec, $zero};
            const W: usize = $width;
            let n = acc.len();
            let (base, out) = (data.as_ptr(), acc.as_mut_ptr());
            let mut i = 0;
            // SAFETY (whole body): reads are at s + i + k·W .. + W <= s + n <= data.len() by
            // the caller's contract since i + 4·W (resp. W) <= n; writes at i .. i + 4·W (W)
            // <= n.
            unsafe {
                while i + 4 * W <= n {
                    let mut a = [$zero(); 4];
                    for &s in starts {
                        let p = base.add(s + i);
                        for (k, acc) in a.iter_mut().enumerate() {
                            *acc = $add(*acc, $load(p.add(k * W).cast::<$vec>()));
                        }
                    }
                    for (k, acc) in a.iter().enumerate() {
                        $store(out.add(i + k * W).cast::<$vec>(), *acc);
                    }
                    i += 4 * W;
                }
                while i + W <= n {
                    let mut a = $zero();
                    for &s in starts {
                        a = $add(a, $load(base.add(s + i).cast::<$vec>()));
                    }
                    $store(out.add(i).cast::<$vec>(), a);
                    i += W;
                }
            }
            i
        }
    };
}

sum_rows_x86!(
    /// AVX-512BW [`sum_rows`] prefix (multiple of 64); returns its length.
    ///
    /// # Safety
    /// AVX-512BW available; `start + acc.len() <= data.len()` for every start.
    #[target_feature(enable = "avx512bw")]
    sum_rows_avx512, 64, __m512i, _mm512_setzero_si512, _mm512_add_epi8, _mm512_loadu_si512,
    _mm512_storeu_si512
);

sum_rows_x86!(
    /// AVX2 [`sum_rows`] prefix (multiple of 32); returns its length.
    ///
    /// # Safety
    /// AVX2 available; `start + acc.len() <= data.len()` for every start.
    #[target_feature(enable = "avx2")]
    sum_rows_avx2, 32, __m256i, _mm256_setzero_si256, _mm256_add_epi8, _mm256_loadu_si256,
    _mm256_storeu_si256
);

sum_rows_x86!(
    /// SSE2 [`sum_rows`] prefix (multiple of 16); returns its length.
    ///
    /// # Safety
    /// `start + acc.len() <= data.len()` for every start.
    sum_rows_sse2, 16, __m128i, _mm_setzero_si128, _mm_add_epi8, _mm_loadu_si128,
    _mm_storeu_si128
);

/// Calls `f(i, v[i])` for every `i` with `v[i] > threshold`, in increasing `i`. The SIMD
/// paths skip 16-byte chunks with no such byte.
pub fn for_each_above(v: &[u8], threshold: u8, kernel: Kernel, mut f: impl FnMut(usize, u8)) {
    if kernel == Kernel::Scalar {
        for (i, &x) in v.iter().enumerate() {
            if x > threshold {
                f(i, x);
            }
        }
        return;
    }
    let mut chunks = v.chunks_exact(LOCAL_COLS);
    let mut base = 0;
    for chunk in &mut chunks {
        if chunk_any_above(chunk, threshold) {
            for (j, &x) in chunk.iter().enumerate() {
                if x > threshold {
                    f(base + j, x);
                }
            }
        }
        base += LOCAL_COLS;
    }
    for (j, &x) in chunks.remainder().iter().enumerate() {
        if x > threshold {
            f(base + j, x);
        }
    }
}

/// Whether any of 16 bytes exceeds `threshold`.
#[inline]
fn chunk_any_above(chunk: &[u8], threshold: u8) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            __m128i, _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_set1_epi8,
            _mm_setzero_si128, _mm_subs_epu8,
        };
        if chunk.len() >= LOCAL_COLS {
            // SAFETY: the 16-byte load is inside `chunk` (length checked); SSE2 is x86_64
            // baseline. `subs_epu8(v, t)` is nonzero exactly where v > t.
            let mask = unsafe {
                let x = _mm_loadu_si128(chunk.as_ptr().cast::<__m128i>());
                let d = _mm_subs_epu8(x, _mm_set1_epi8(threshold as i8));
                _mm_movemask_epi8(_mm_cmpeq_epi8(d, _mm_setzero_si128()))
            };
            return mask != 0xFFFF;
        }
    }
    chunk.iter().fold(0u8, |m, &x| m.max(x)) > threshold
}

/// The 16 × 16 local similarity (OpenCV `similarityLocal`): for row r in 0..16,
/// `dst[16r..16r+16] = Σ_k src[starts[k] + r·stride ..][..16]` (wrapping). Rows that
/// would read past `src` contribute nothing.
pub fn local_sum(
    src: &[u8],
    starts: &[usize],
    stride: usize,
    dst: &mut [u8; LOCAL_BYTES],
    kernel: Kernel,
) {
    let reach = (LOCAL_ROWS - 1).checked_mul(stride).and_then(|r| r.checked_add(LOCAL_COLS));
    let in_range = reach.is_some_and(|reach| {
        starts.iter().all(|&s| s.checked_add(reach).is_some_and(|e| e <= src.len()))
    });
    if kernel == Kernel::Scalar || !in_range {
        local_sum_scalar(src, starts, stride, dst);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 detected just above; `in_range` is the bound `local_sum_avx2`
            // requires.
            unsafe { local_sum_avx2(src, starts, stride, dst) };
        } else {
            // SAFETY: SSE2 is x86_64 baseline; `in_range` as above.
            unsafe { local_sum_sse2(src, starts, stride, dst) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    local_sum_portable(src, starts, stride, dst);
}

/// Scalar reference of [`local_sum`].
pub fn local_sum_scalar(src: &[u8], starts: &[usize], stride: usize, dst: &mut [u8; LOCAL_BYTES]) {
    dst.fill(0);
    for &s in starts {
        for r in 0..LOCAL_ROWS {
            let row =
                s.checked_add(r * stride).and_then(|a| a.checked_add(LOCAL_COLS).map(|b| (a, b)));
            if let Some(row) = row.and_then(|(a, b)| src.get(a..b)) {
                add_assign_u8_scalar(&mut dst[LOCAL_COLS * r..LOCAL_COLS * (r + 1)], row);
            }
        }
    }
}

/// Portable blocked [`local_sum`] (all rows in range), auto-vectorized.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
fn local_sum_portable(src: &[u8], starts: &[usize], stride: usize, dst: &mut [u8; LOCAL_BYTES]) {
    /// Rows kept in registers at once.
    const HALF: usize = LOCAL_ROWS / 2;
    for half in 0..2 {
        let mut acc = [[0u8; LOCAL_COLS]; HALF];
        for &s in starts {
            for (r, a) in acc.iter_mut().enumerate() {
                let o = s + (half * HALF + r) * stride;
                for (x, &v) in a.iter_mut().zip(&src[o..o + LOCAL_COLS]) {
                    *x = x.wrapping_add(v);
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            let o = (half * HALF + r) * LOCAL_COLS;
            dst[o..o + LOCAL_COLS].copy_from_slice(a);
        }
    }
}

/// SSE2 body of [`local_sum`]: two passes of 8 rows held in registers.
///
/// # Safety
/// `start + 15·stride + 16 <= src.len()` for every start.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn local_sum_body(src: &[u8], starts: &[usize], stride: usize, dst: &mut [u8; LOCAL_BYTES]) {
    use std::arch::x86_64::{
        __m128i, _mm_add_epi8, _mm_loadu_si128, _mm_setzero_si128, _mm_storeu_si128,
    };
    let (base, out) = (src.as_ptr(), dst.as_mut_ptr());
    for half in 0..2 {
        // SAFETY: rows r = 8·half + k <= 15, so every read lies in s..s + 15·stride + 16,
        // inside `src` by the caller's contract; writes are at r·16 .. + 16 <= 256.
        unsafe {
            let mut a = [_mm_setzero_si128(); 8];
            for &s in starts {
                let p = base.add(s + half * 8 * stride);
                for (k, acc) in a.iter_mut().enumerate() {
                    *acc = _mm_add_epi8(*acc, _mm_loadu_si128(p.add(k * stride).cast::<__m128i>()));
                }
            }
            for (k, acc) in a.iter().enumerate() {
                _mm_storeu_si128(out.add((half * 8 + k) * LOCAL_COLS).cast::<__m128i>(), *acc);
            }
        }
    }
}

/// [`local_sum_body`] compiled with AVX2 enabled (VEX encoding folds the loads into adds).
///
/// # Safety
/// AVX2 available, and the bound of [`local_sum_body`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn local_sum_avx2(src: &[u8], starts: &[usize], stride: usize, dst: &mut [u8; LOCAL_BYTES]) {
    // SAFETY: forwarded contract.
    unsafe { local_sum_body(src, starts, stride, dst) }
}

/// [`local_sum_body`] with the x86_64 baseline (SSE2).
///
/// # Safety
/// The bound of [`local_sum_body`].
#[cfg(target_arch = "x86_64")]
unsafe fn local_sum_sse2(src: &[u8], starts: &[usize], stride: usize, dst: &mut [u8; LOCAL_BYTES]) {
    // SAFETY: forwarded contract.
    unsafe { local_sum_body(src, starts, stride, dst) }
}

/// Several overlapping local searches at once: `dst[r·W + c] = Σ_k src[starts[k] + r·stride
/// + c]` (wrapping) for r < `rows`, c < W = 16·`chunks`. Returns `false`, leaving `dst`
/// unspecified, when `dst` is too small or some row would leave `src`.
pub fn window_sum(
    src: &[u8],
    starts: &[usize],
    (stride, rows, chunks): (usize, usize, usize),
    dst: &mut [u8],
    kernel: Kernel,
) -> bool {
    let width = chunks * LOCAL_COLS;
    let Some(reach) = rows.checked_sub(1).and_then(|r| r.checked_mul(stride)) else {
        return false;
    };
    let reach = reach + width;
    if chunks == 0
        || dst.len() < rows * width
        || !starts.iter().all(|&s| s.checked_add(reach).is_some_and(|e| e <= src.len()))
    {
        return false;
    }
    let dst = &mut dst[..rows * width];
    if kernel == Kernel::Scalar {
        dst.fill(0);
        for &s in starts {
            for r in 0..rows {
                let o = s + r * stride;
                add_assign_u8_scalar(&mut dst[r * width..(r + 1) * width], &src[o..o + width]);
            }
        }
        return true;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 detected just above; every start satisfies start + (rows − 1)·stride
        // + width <= src.len() (checked above) and dst holds rows·width bytes.
        unsafe { window_sum_avx2(src, starts, (stride, rows, chunks), dst) };
        return true;
    }
    window_sum_portable(src, starts, (stride, rows, chunks), dst);
    true
}

/// Rows of a [`window_sum`] accumulated together (eight registers).
const WINDOW_GROUP: usize = 8;

/// Portable blocked [`window_sum`] (bounds-checked slices, auto-vectorized); `dst` holds
/// `rows · 16 · chunks` bytes and every row is inside `src`.
fn window_sum_portable(
    src: &[u8],
    starts: &[usize],
    (stride, rows, chunks): (usize, usize, usize),
    dst: &mut [u8],
) {
    const GROUP: usize = WINDOW_GROUP;
    let width = chunks * LOCAL_COLS;
    for c in 0..chunks {
        let mut r0 = 0;
        while r0 < rows {
            let nr = (rows - r0).min(GROUP);
            let mut acc = [[0u8; LOCAL_COLS]; GROUP];
            for &s in starts {
                for (r, a) in acc.iter_mut().enumerate().take(nr) {
                    let o = s + (r0 + r) * stride + c * LOCAL_COLS;
                    for (x, &v) in a.iter_mut().zip(&src[o..o + LOCAL_COLS]) {
                        *x = x.wrapping_add(v);
                    }
                }
            }
            for (r, a) in acc.iter().enumerate().take(nr) {
                let o = (r0 + r) * width + c * LOCAL_COLS;
                dst[o..o + LOCAL_COLS].copy_from_slice(a);
            }
            r0 += nr;
        }
    }
}

/// AVX2 [`window_sum`]: 32-byte column blocks (two chunks) then a 16-byte one, each over
/// groups of [`WINDOW_GROUP`] rows held in registers while every start is added.
///
/// # Safety
/// AVX2 available; `start + (rows − 1)·stride + 16·chunks <= src.len()` for every start;
/// `dst.len() >= rows · 16 · chunks`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn window_sum_avx2(
    src: &[u8],
    starts: &[usize],
    (stride, rows, chunks): (usize, usize, usize),
    dst: &mut [u8],
) {
    use std::arch::x86_64::{
        __m128i, __m256i, _mm256_add_epi8, _mm256_loadu_si256, _mm256_setzero_si256,
        _mm256_storeu_si256, _mm_add_epi8, _mm_loadu_si128, _mm_setzero_si128, _mm_storeu_si128,
    };
    let width = chunks * LOCAL_COLS;
    let (base, out) = (src.as_ptr(), dst.as_mut_ptr());
    let mut col = 0;
    // SAFETY (whole body): a read at s + r·stride + col .. + 32 (resp. 16) has r < rows and
    // col + 32 (16) <= width, so it ends by s + (rows − 1)·stride + width <= src.len(); a
    // write at r·width + col .. + 32 (16) ends by rows·width <= dst.len().
    unsafe {
        // One column block (one register wide) over all rows, WINDOW_GROUP rows at a time.
        macro_rules! column_block {
            ($vec:ident, $zero:ident, $add:ident, $load:ident, $store:ident) => {{
                let mut r0 = 0;
                while r0 < rows {
                    let nr = (rows - r0).min(WINDOW_GROUP);
                    let mut acc = [$zero(); WINDOW_GROUP];
                    for &s in starts {
                        let p = base.add(s + r0 * stride + col);
                        for (r, a) in acc.iter_mut().enumerate().take(nr) {
                            *a = $add(*a, $load(p.add(r * stride).cast()));
                        }
                    }
                    for (r, a) in acc.iter().enumerate().take(nr) {
                        $store(out.add((r0 + r) * width + col).cast::<$vec>(), *a);
                    }
                    r0 += nr;
                }
            }};
        }
        while col + 2 * LOCAL_COLS <= width {
            column_block!(
                __m256i,
                _mm256_setzero_si256,
                _mm256_add_epi8,
                _mm256_loadu_si256,
                _mm256_storeu_si256
            );
            col += 2 * LOCAL_COLS;
        }
        if col < width {
            column_block!(
                __m128i,
                _mm_setzero_si128,
                _mm_add_epi8,
                _mm_loadu_si128,
                _mm_storeu_si128
            );
        }
    }
}

/// Copies the 16 × 16 window at (`col`, `row`) of a `width`-wide [`window_sum`] result.
/// Returns `false` if it does not fit.
pub fn extract_window(
    src: &[u8],
    width: usize,
    (col, row): (usize, usize),
    dst: &mut [u8; LOCAL_BYTES],
) -> bool {
    if col + LOCAL_COLS > width || (row + LOCAL_ROWS) * width > src.len() {
        return false;
    }
    for (r, out) in dst.chunks_exact_mut(LOCAL_COLS).enumerate() {
        let o = (row + r) * width + col;
        out.copy_from_slice(&src[o..o + LOCAL_COLS]);
    }
    true
}

/// The first index of the largest byte and that byte, or `None` when all are 0 (OpenCV's
/// strict `>` scan from 0).
pub fn argmax_first(v: &[u8; LOCAL_BYTES], kernel: Kernel) -> Option<(usize, u8)> {
    if kernel == Kernel::Scalar {
        let mut best: Option<(usize, u8)> = None;
        for (i, &x) in v.iter().enumerate() {
            if x > best.map_or(0, |b| b.1) {
                best = Some((i, x));
            }
        }
        return best;
    }
    // Vectorized max (LLVM: pmaxub / umaxv), then the first position holding it.
    let max = v.chunks_exact(LOCAL_COLS).fold([0u8; LOCAL_COLS], |mut m, c| {
        for (a, &b) in m.iter_mut().zip(c) {
            *a = (*a).max(b);
        }
        m
    });
    let max = max.iter().copied().fold(0, u8::max);
    if max == 0 {
        return None;
    }
    v.iter().position(|&x| x == max).map(|i| (i, max))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sum_rows_paths_agree_on_all_lengths() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let data: Vec<u8> = (0..3000).map(|_| rng.random::<u8>()).collect();
        for n in (0..300).chain([1000, 2000]) {
            let k = rng.random_range(0..40);
            let starts: Vec<usize> = (0..k).map(|_| rng.random_range(0..=data.len() - n)).collect();
            let mut a = vec![9u8; n];
            let mut b = vec![7u8; n];
            sum_rows(&data, &starts, &mut a, Kernel::Auto);
            sum_rows_scalar(&data, &starts, &mut b);
            assert_eq!(a, b, "n {n}");
            let mut c = vec![5u8; n];
            let done = sum_rows_portable(&data, &starts, &mut c);
            sum_rows_tail(&data, &starts, &mut c, done);
            assert_eq!(c, b, "portable n {n}");
            #[cfg(target_arch = "x86_64")]
            {
                // The SSE2 and AVX2 paths too (Auto takes the widest available).
                // SAFETY: every start has start + n <= data.len(); SSE2 is baseline.
                let done = unsafe { sum_rows_sse2(&data, &starts, &mut c) };
                sum_rows_tail(&data, &starts, &mut c, done);
                assert_eq!(c, b, "sse2 n {n}");
                if std::arch::is_x86_feature_detected!("avx2") {
                    c.fill(1);
                    // SAFETY: AVX2 detected; starts in range as above.
                    let done = unsafe { sum_rows_avx2(&data, &starts, &mut c) };
                    sum_rows_tail(&data, &starts, &mut c, done);
                    assert_eq!(c, b, "avx2 n {n}");
                }
            }
        }
        // An out-of-range start contributes nothing.
        let mut a = vec![0u8; 10];
        sum_rows(&data, &[0, data.len() - 5], &mut a, Kernel::Auto);
        assert_eq!(a, data[..10]);
    }

    #[test]
    fn for_each_above_paths_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        for n in [0usize, 5, 16, 17, 100, 3600, 3601] {
            let v: Vec<u8> = (0..n).map(|_| rng.random_range(0..=255)).collect();
            for t in [0u8, 100, 230, 254, 255] {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                for_each_above(&v, t, Kernel::Auto, |i, x| a.push((i, x)));
                for_each_above(&v, t, Kernel::Scalar, |i, x| b.push((i, x)));
                assert_eq!(a, b, "n {n} t {t}");
                assert_eq!(b.len(), v.iter().filter(|&&x| x > t).count());
            }
        }
    }

    #[test]
    fn local_sum_paths_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let src: Vec<u8> = (0..5000).map(|_| rng.random::<u8>()).collect();
        for stride in [16usize, 31, 80, 256] {
            for k in [0usize, 1, 7, 63] {
                let max_start = src.len() - 15 * stride - 16;
                let mut starts: Vec<usize> =
                    (0..k).map(|_| rng.random_range(0..=max_start)).collect();
                let mut a = [1u8; LOCAL_BYTES];
                let mut b = [2u8; LOCAL_BYTES];
                let mut c = [3u8; LOCAL_BYTES];
                local_sum(&src, &starts, stride, &mut a, Kernel::Auto);
                local_sum_scalar(&src, &starts, stride, &mut b);
                local_sum_portable(&src, &starts, stride, &mut c);
                assert_eq!(a, b, "stride {stride} k {k}");
                assert_eq!(c, b, "portable stride {stride} k {k}");
                #[cfg(target_arch = "x86_64")]
                {
                    // SAFETY: every start is <= src.len() − 15·stride − 16; SSE2 is baseline.
                    unsafe { local_sum_sse2(&src, &starts, stride, &mut c) };
                    assert_eq!(c, b, "sse2 stride {stride} k {k}");
                }
                // A start whose last rows leave `src`: those rows are skipped.
                starts.push(src.len() - 3 * stride);
                local_sum(&src, &starts, stride, &mut a, Kernel::Auto);
                local_sum_scalar(&src, &starts, stride, &mut b);
                assert_eq!(a, b, "partial stride {stride} k {k}");
            }
        }
    }

    #[test]
    fn window_sum_paths_agree_and_contain_the_local_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        let src: Vec<u8> = (0..20000).map(|_| rng.random::<u8>()).collect();
        let stride = 200;
        for (rows, chunks) in [(16usize, 1usize), (17, 2), (23, 3), (40, 3), (20, 4), (48, 1)] {
            let max_start = src.len() - (rows - 1) * stride - 16 * chunks;
            let starts: Vec<usize> = (0..30).map(|_| rng.random_range(0..=max_start)).collect();
            let mut a = vec![1u8; rows * chunks * 16];
            let mut b = vec![2u8; rows * chunks * 16];
            assert!(window_sum(&src, &starts, (stride, rows, chunks), &mut a, Kernel::Auto));
            assert!(window_sum(&src, &starts, (stride, rows, chunks), &mut b, Kernel::Scalar));
            assert_eq!(a, b, "rows {rows} chunks {chunks}");
            let mut p = vec![3u8; rows * chunks * 16];
            window_sum_portable(&src, &starts, (stride, rows, chunks), &mut p);
            assert_eq!(p, b, "portable rows {rows} chunks {chunks}");
            // Each 16 × 16 sub-window is the local sum at the shifted starts.
            let (col, row) = (16 * chunks - 16, rows - 16);
            let mut w = [0u8; LOCAL_BYTES];
            assert!(extract_window(&a, 16 * chunks, (col, row), &mut w));
            let shifted: Vec<usize> = starts.iter().map(|s| s + row * stride + col).collect();
            let mut l = [0u8; LOCAL_BYTES];
            local_sum_scalar(&src, &shifted, stride, &mut l);
            assert_eq!(w, l);
            assert!(!extract_window(&a, 16 * chunks, (col + 1, row), &mut w));
        }
        let mut d = vec![0u8; 256];
        assert!(!window_sum(&src, &[src.len() - 20], (stride, 16, 1), &mut d, Kernel::Auto));
        assert!(!window_sum(&src, &[0], (stride, 16, 2), &mut d, Kernel::Auto));
    }

    #[test]
    fn argmax_paths_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        for hi in [0u8, 1, 5, 255] {
            for _ in 0..50 {
                let v: [u8; LOCAL_BYTES] = std::array::from_fn(|_| rng.random_range(0..=hi));
                assert_eq!(argmax_first(&v, Kernel::Auto), argmax_first(&v, Kernel::Scalar));
            }
        }
        let mut v = [0u8; LOCAL_BYTES];
        assert_eq!(argmax_first(&v, Kernel::Auto), None);
        v[40] = 3;
        v[200] = 3;
        assert_eq!(argmax_first(&v, Kernel::Auto), Some((40, 3)));
    }
}
