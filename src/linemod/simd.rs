//! The two byte kernels of LINE-2D matching, with an x86_64 SSSE3 path (runtime detected)
//! and the scalar path kept; `tests` check both give identical bytes.
//!
//! - [`apply_response_lut`]: response map from spread orientations through the split
//!   nibble table (OpenCV `computeResponseMaps`, `_mm_shuffle_epi8`).
//! - [`add_assign_u8`]: wrapping byte accumulation (OpenCV `similarity`), written as a plain
//!   zip loop that the compiler vectorizes with SSE2 (x86_64 baseline) or NEON.

/// Which implementation [`apply_response_lut`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Portable per-byte table lookup.
    Scalar,
    /// The best the CPU supports (SSSE3 `pshufb` on x86_64 when detected, else scalar).
    Auto,
}

/// `dst[i] = max(lo[src[i] & 15], hi[src[i] >> 4])` for every byte.
pub fn apply_response_lut(
    src: &[u8],
    lo: &[u8; 16],
    hi: &[u8; 16],
    dst: &mut [u8],
    kernel: Kernel,
) {
    let n = src.len().min(dst.len());
    let (src, dst) = (&src[..n], &mut dst[..n]);
    #[cfg(target_arch = "x86_64")]
    {
        if kernel == Kernel::Auto && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the `avx2` target feature was detected at runtime just above, which is
            // the only requirement of `lut_avx2`.
            unsafe { lut_avx2(src, lo, hi, dst) };
            return;
        }
        if kernel == Kernel::Auto && std::arch::is_x86_feature_detected!("ssse3") {
            // SAFETY: the `ssse3` target feature was detected at runtime just above, which is
            // the only requirement of `lut_ssse3`.
            unsafe { lut_ssse3(src, lo, hi, dst) };
            return;
        }
    }
    let _ = kernel;
    lut_scalar(src, lo, hi, dst);
}

fn lut_scalar(src: &[u8], lo: &[u8; 16], hi: &[u8; 16], dst: &mut [u8]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = lo[usize::from(s & 15)].max(hi[usize::from(s >> 4)]);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "ssse3")]
unsafe fn lut_ssse3(src: &[u8], lo: &[u8; 16], hi: &[u8; 16], dst: &mut [u8]) {
    use std::arch::x86_64::{
        __m128i, _mm_and_si128, _mm_loadu_si128, _mm_max_epu8, _mm_set1_epi8, _mm_shuffle_epi8,
        _mm_srli_epi16, _mm_storeu_si128,
    };
    let n = src.len().min(dst.len());
    let chunks = n / 16;
    // SAFETY: `lo`/`hi` are 16-byte arrays, so the unaligned 16-byte loads stay in bounds;
    // SSSE3 is enabled for this function and guaranteed by the caller.
    let (tlo, thi, nib) = unsafe {
        (
            _mm_loadu_si128(lo.as_ptr().cast::<__m128i>()),
            _mm_loadu_si128(hi.as_ptr().cast::<__m128i>()),
            _mm_set1_epi8(0x0f),
        )
    };
    for k in 0..chunks {
        let off = k * 16;
        // SAFETY: off + 16 <= chunks·16 <= n <= src.len(), dst.len(), so both 16-byte
        // unaligned accesses are inside their slices.
        unsafe {
            let v = _mm_loadu_si128(src.as_ptr().add(off).cast::<__m128i>());
            let l = _mm_and_si128(v, nib);
            let h = _mm_and_si128(_mm_srli_epi16(v, 4), nib);
            let r = _mm_max_epu8(_mm_shuffle_epi8(tlo, l), _mm_shuffle_epi8(thi, h));
            _mm_storeu_si128(dst.as_mut_ptr().add(off).cast::<__m128i>(), r);
        }
    }
    lut_scalar(&src[chunks * 16..n], lo, hi, &mut dst[chunks * 16..n]);
}

/// [`lut_ssse3`] 32 bytes at a time (`vpshufb` shuffles within each 128-bit lane, so both
/// lanes hold the same 16-entry table).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lut_avx2(src: &[u8], lo: &[u8; 16], hi: &[u8; 16], dst: &mut [u8]) {
    use std::arch::x86_64::{
        __m128i, __m256i, _mm256_and_si256, _mm256_broadcastsi128_si256, _mm256_loadu_si256,
        _mm256_max_epu8, _mm256_set1_epi8, _mm256_shuffle_epi8, _mm256_srli_epi16,
        _mm256_storeu_si256, _mm_loadu_si128,
    };
    let n = src.len().min(dst.len());
    let chunks = n / 32;
    // SAFETY: `lo`/`hi` are 16-byte arrays, so the 16-byte loads stay in bounds; AVX2 is
    // enabled for this function and guaranteed by the caller.
    let (tlo, thi, nib) = unsafe {
        (
            _mm256_broadcastsi128_si256(_mm_loadu_si128(lo.as_ptr().cast::<__m128i>())),
            _mm256_broadcastsi128_si256(_mm_loadu_si128(hi.as_ptr().cast::<__m128i>())),
            _mm256_set1_epi8(0x0f),
        )
    };
    for k in 0..chunks {
        let off = k * 32;
        // SAFETY: off + 32 <= chunks·32 <= n <= src.len(), dst.len(), so both 32-byte
        // unaligned accesses are inside their slices.
        unsafe {
            let v = _mm256_loadu_si256(src.as_ptr().add(off).cast::<__m256i>());
            let l = _mm256_and_si256(v, nib);
            let h = _mm256_and_si256(_mm256_srli_epi16(v, 4), nib);
            let r = _mm256_max_epu8(_mm256_shuffle_epi8(tlo, l), _mm256_shuffle_epi8(thi, h));
            _mm256_storeu_si256(dst.as_mut_ptr().add(off).cast::<__m256i>(), r);
        }
    }
    lut_scalar(&src[chunks * 32..n], lo, hi, &mut dst[chunks * 32..n]);
}

/// `dst[i] = dst[i].wrapping_add(src[i])` over the common length: SSE2 (x86_64 baseline,
/// no detection needed) 16 bytes at a time, scalar tail and scalar on other targets.
#[inline]
pub fn add_assign_u8(dst: &mut [u8], src: &[u8]) {
    let n = dst.len().min(src.len());
    let (dst, src) = (&mut dst[..n], &src[..n]);
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        if n >= 64 && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected at runtime just above, the only requirement of
            // `add_avx2`.
            done = unsafe { add_avx2(dst, src) };
        }
        use std::arch::x86_64::{__m128i, _mm_add_epi8, _mm_loadu_si128, _mm_storeu_si128};
        while done + 16 <= n {
            // SAFETY: done + 16 <= n = dst.len() = src.len(), so both unaligned 16-byte
            // accesses are in bounds; SSE2 is part of the x86_64 baseline.
            unsafe {
                let a = _mm_loadu_si128(dst.as_ptr().add(done).cast::<__m128i>());
                let b = _mm_loadu_si128(src.as_ptr().add(done).cast::<__m128i>());
                _mm_storeu_si128(dst.as_mut_ptr().add(done).cast::<__m128i>(), _mm_add_epi8(a, b));
            }
            done += 16;
        }
    }
    add_assign_u8_scalar(&mut dst[done..], &src[done..]);
}

/// Adds the longest multiple-of-32 prefix with AVX2; returns its length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_avx2(dst: &mut [u8], src: &[u8]) -> usize {
    use std::arch::x86_64::{__m256i, _mm256_add_epi8, _mm256_loadu_si256, _mm256_storeu_si256};
    let n = dst.len().min(src.len());
    let mut i = 0;
    while i + 32 <= n {
        // SAFETY: i + 32 <= n <= dst.len(), src.len(): both unaligned 32-byte accesses are
        // in bounds; AVX2 is enabled for this function and guaranteed by the caller.
        unsafe {
            let a = _mm256_loadu_si256(dst.as_ptr().add(i).cast::<__m256i>());
            let b = _mm256_loadu_si256(src.as_ptr().add(i).cast::<__m256i>());
            _mm256_storeu_si256(dst.as_mut_ptr().add(i).cast::<__m256i>(), _mm256_add_epi8(a, b));
        }
        i += 32;
    }
    i
}

/// Local-search accumulation: for row r in 0..16, `dst[16r..16r+16] += src[start + r·stride
/// ..][..16]` (wrapping). Rows that would read past `src` are skipped. One bounds check for
/// the common case, then 16 SSE2 adds on x86_64.
#[inline]
pub fn add_rows_16(dst: &mut [u8; 256], src: &[u8], start: usize, stride: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if start + 15 * stride + 16 <= src.len() {
            use std::arch::x86_64::{__m128i, _mm_add_epi8, _mm_loadu_si128, _mm_storeu_si128};
            for r in 0..16 {
                // SAFETY: start + r·stride + 16 <= start + 15·stride + 16 <= src.len() (checked
                // above) and 16·r + 16 <= 256 = dst.len(); SSE2 is x86_64 baseline.
                unsafe {
                    let d = dst.as_mut_ptr().add(16 * r).cast::<__m128i>();
                    let v = _mm_loadu_si128(src.as_ptr().add(start + r * stride).cast::<__m128i>());
                    _mm_storeu_si128(d, _mm_add_epi8(_mm_loadu_si128(d), v));
                }
            }
            return;
        }
    }
    add_rows_16_scalar(dst, src, start, stride);
}

/// Scalar reference of [`add_rows_16`].
pub fn add_rows_16_scalar(dst: &mut [u8; 256], src: &[u8], start: usize, stride: usize) {
    for r in 0..16 {
        let s = start + r * stride;
        if let Some(row) = src.get(s..s + 16) {
            add_assign_u8_scalar(&mut dst[16 * r..16 * r + 16], row);
        }
    }
}

/// Scalar reference of [`add_assign_u8`].
#[inline]
pub fn add_assign_u8_scalar(dst: &mut [u8], src: &[u8]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = d.wrapping_add(s);
    }
}

/// `dst[i] |= src[i]` over the common length (auto-vectorized).
#[inline]
pub fn or_assign_u8(dst: &mut [u8], src: &[u8]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d |= s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn simd_and_scalar_lut_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let lo: [u8; 16] = std::array::from_fn(|_| rng.random_range(0..5));
        let hi: [u8; 16] = std::array::from_fn(|_| rng.random_range(0..5));
        for n in (0..100).chain([1037, 4096]) {
            let src: Vec<u8> = (0..n).map(|_| rng.random::<u8>()).collect();
            let mut a = vec![0u8; src.len()];
            let mut b = vec![0u8; src.len()];
            apply_response_lut(&src, &lo, &hi, &mut a, Kernel::Scalar);
            apply_response_lut(&src, &lo, &hi, &mut b, Kernel::Auto);
            assert_eq!(a, b, "n {n}");
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("ssse3") {
                // The SSSE3 path too (Auto takes AVX2 where available).
                // SAFETY: SSSE3 detected just above.
                unsafe { lut_ssse3(&src, &lo, &hi, &mut b) };
                assert_eq!(a, b, "ssse3 n {n}");
            }
            if n > 5 {
                assert_eq!(a[5], lo[usize::from(src[5] & 15)].max(hi[usize::from(src[5] >> 4)]));
            }
        }
    }

    #[test]
    fn simd_and_scalar_adds_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let src: Vec<u8> = (0..1000).map(|_| rng.random::<u8>()).collect();
        let mut a: Vec<u8> = (0..1000).map(|_| rng.random::<u8>()).collect();
        let mut b = a.clone();
        add_assign_u8(&mut a[3..], &src[..990]);
        add_assign_u8_scalar(&mut b[3..], &src[..990]);
        assert_eq!(a, b);
    }

    #[test]
    fn simd_and_scalar_row_adds_agree() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let src: Vec<u8> = (0..2000).map(|_| rng.random::<u8>()).collect();
        for start in [0usize, 17, 1500, 1900] {
            let mut a = [7u8; 256];
            let mut b = [7u8; 256];
            add_rows_16(&mut a, &src, start, 31);
            add_rows_16_scalar(&mut b, &src, start, 31);
            assert_eq!(a, b, "start {start}");
        }
    }

    #[test]
    fn byte_adds_wrap() {
        let mut d = vec![250u8, 1, 2];
        add_assign_u8(&mut d, &[10, 2]);
        assert_eq!(d, vec![4, 3, 2]);
        or_assign_u8(&mut d, &[1, 4, 8]);
        assert_eq!(d, vec![5, 7, 10]);
    }
}
