//! Separable filters with OpenCV's bit-exact 8-bit behaviour: `GaussianBlur` 7×7,
//! `Sobel` 3×3 to 16-bit, `pyrDown`, and nearest-neighbour `resize`.

use rayon::prelude::*;

use super::filter_rows::{
    blur_h_row, blur_v_row, clamp_index, pyr_h_row, pyr_v_row, reflect101, BLUR_RADIUS, BLUR_TAPS,
    PYR_RADIUS, PYR_TAPS,
};
use super::image::{require_channels, require_same_size, Image};
use super::VisionError;

/// The 7-tap Gaussian OpenCV uses for `ksize = 7, sigma = 0` (its fixed small-kernel table
/// `[1, 3.5, 7, 9, 7, 3.5, 1] / 32`), in its 8-bit fixed point (8 fractional bits). The
/// brief's formula σ = 0.3·((k−1)/2 − 1) + 0.8 = 1.4 is only used by OpenCV for k > 7 or as
/// an explicit σ; for k = 7 with σ = 0 the table wins (checked against `cv2.GaussianBlur`).
pub const GAUSSIAN7_Q8: [u32; 7] = [8, 28, 56, 72, 56, 28, 8];
/// Fractional bits of each pass of [`GAUSSIAN7_Q8`].
#[cfg(test)]
const GAUSSIAN_Q_BITS: u32 = 8;

/// Which derivative [`sobel_3x3`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SobelDirection {
    /// ∂/∂x: `[-1 0 1]` across, `[1 2 1]` down.
    X,
    /// ∂/∂y: `[1 2 1]` across, `[-1 0 1]` down.
    Y,
}

/// Reusable intermediate buffers of [`gaussian_blur_7x7_into`] and [`pyr_down_into`]: once
/// warm, filtering same-size images allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct FilterScratch {
    /// Exact 16-bit sums of the first pass, one row per row it feeds.
    wide: Vec<u16>,
    /// Full-resolution bytes of `pyrDown`'s horizontal pass before decimation.
    bytes: Vec<u8>,
}

/// `cv::GaussianBlur(src, dst, Size(7,7), 0, 0, BORDER_REPLICATE)` for 8-bit images with any
/// number of interleaved channels, bit-exact: each pass multiplies by [`GAUSSIAN7_Q8`]
/// exactly, and the result is rounded once, half up, `(v + 2¹⁵) >> 16`.
pub fn gaussian_blur_7x7(src: &Image<u8>) -> Image<u8> {
    let mut dst = Image::zeros_like(src);
    blur_into_unchecked(src, &mut dst, &mut FilterScratch::default());
    dst
}

/// [`gaussian_blur_7x7`] into `dst` (same size and channels as `src`), reusing `scratch`.
///
/// # Errors
/// [`VisionError::SizeMismatch`] / [`VisionError::Channels`] if `dst` does not match `src`.
pub fn gaussian_blur_7x7_into(
    src: &Image<u8>,
    dst: &mut Image<u8>,
    scratch: &mut FilterScratch,
) -> Result<(), VisionError> {
    require_same_size(src, dst, "gaussian_blur_7x7_into")?;
    require_channels(dst, "gaussian_blur_7x7_into", src.channels())?;
    blur_into_unchecked(src, dst, scratch);
    Ok(())
}

fn blur_into_unchecked(src: &Image<u8>, dst: &mut Image<u8>, scratch: &mut FilterScratch) {
    let (h, c) = (src.height(), src.channels());
    let stride = src.width() * c;
    // Horizontal pass into exact Q8 sums (≤ 255·256, fits u16); every sample is written.
    scratch.wide.resize(stride * h, 0);
    let tmp = &mut scratch.wide[..stride * h];
    tmp.par_chunks_mut(stride).enumerate().for_each(|(y, out)| blur_h_row(src.row(y), c, out));
    let tmp: &[u16] = tmp;
    dst.data_mut().par_chunks_mut(stride).enumerate().for_each(|(y, out)| {
        let rows: [&[u16]; BLUR_TAPS] = std::array::from_fn(|k| {
            let sy = clamp_index(y as isize + k as isize - BLUR_RADIUS as isize, h);
            &tmp[sy * stride..(sy + 1) * stride]
        });
        blur_v_row(rows, out);
    });
}

/// `cv::Sobel(src, dst, CV_16S, dx, dy, 3, 1, 0, BORDER_REPLICATE)` with (dx, dy) = (1, 0)
/// or (0, 1), per interleaved channel (exact integers).
pub fn sobel_3x3(src: &Image<u8>, direction: SobelDirection) -> Image<i16> {
    let (w, h, c) = (src.width(), src.height(), src.channels());
    let stride = w * c;
    let mut dst: Image<i16> = Image::zeros_like(src);
    dst.data_mut().par_chunks_mut(stride).enumerate().for_each(|(y, out)| {
        let up = src.row(clamp_index(y as isize - 1, h));
        let mid = src.row(y);
        let down = src.row(clamp_index(y as isize + 1, h));
        for x in 0..w {
            let xl = clamp_index(x as isize - 1, w);
            let xr = clamp_index(x as isize + 1, w);
            for ch in 0..c {
                let p = |row: &[u8], xx: usize| i32::from(row[xx * c + ch]);
                let v = match direction {
                    SobelDirection::X => {
                        (p(up, xr) - p(up, xl))
                            + 2 * (p(mid, xr) - p(mid, xl))
                            + (p(down, xr) - p(down, xl))
                    }
                    SobelDirection::Y => {
                        (p(down, xl) - p(up, xl))
                            + 2 * (p(down, x) - p(up, x))
                            + (p(down, xr) - p(up, xr))
                    }
                };
                out[x * c + ch] = v as i16;
            }
        }
    });
    dst
}

/// `cv::pyrDown(src, dst, Size(dst_width, dst_height))` for 8-bit images (5×5 binomial,
/// `BORDER_REFLECT_101`, rounding `(v + 128) >> 8`), bit-exact.
///
/// # Errors
/// [`VisionError::InvalidParameter`] unless `|2·dst − src| ≤ 2` in both axes (OpenCV's rule).
pub fn pyr_down(
    src: &Image<u8>,
    dst_width: usize,
    dst_height: usize,
) -> Result<Image<u8>, VisionError> {
    check_pyr_size(src, dst_width, dst_height)?;
    let mut dst = Image::zeros(dst_width, dst_height, src.channels())?;
    pyr_down_into(src, &mut dst, &mut FilterScratch::default())?;
    Ok(dst)
}

fn check_pyr_size(src: &Image<u8>, dst_width: usize, dst_height: usize) -> Result<(), VisionError> {
    let (w, h) = (src.width(), src.height());
    if (2 * dst_width).abs_diff(w) > 2 || (2 * dst_height).abs_diff(h) > 2 {
        return Err(VisionError::InvalidParameter {
            operation: "pyr_down",
            name: "dst size",
            value: format!("{dst_width}x{dst_height} for source {w}x{h}"),
        });
    }
    Ok(())
}

/// [`pyr_down`] into `dst`, whose size is the target size, reusing `scratch`. The vertical
/// pass runs first (exact sums, so the order does not change the result), then the
/// horizontal one at full resolution, then every other column is kept.
///
/// # Errors
/// As [`pyr_down`]; [`VisionError::Channels`] if `dst` has other channels than `src`.
pub fn pyr_down_into(
    src: &Image<u8>,
    dst: &mut Image<u8>,
    scratch: &mut FilterScratch,
) -> Result<(), VisionError> {
    let (dw, dh) = (dst.width(), dst.height());
    check_pyr_size(src, dw, dh)?;
    require_channels(dst, "pyr_down_into", src.channels())?;
    let (h, c) = (src.height(), src.channels());
    let stride = src.width() * c;
    scratch.wide.resize(stride * dh, 0);
    scratch.bytes.resize(stride * dh, 0);
    let wide = &mut scratch.wide[..stride * dh];
    let bytes = &mut scratch.bytes[..stride * dh];
    dst.data_mut()
        .par_chunks_mut(dw * c)
        .zip(wide.par_chunks_mut(stride).zip(bytes.par_chunks_mut(stride)))
        .enumerate()
        .for_each(|(y, (out, (v, full)))| {
            let rows: [&[u8]; PYR_TAPS] = std::array::from_fn(|k| {
                src.row(reflect101((2 * y + k) as isize - PYR_RADIUS as isize, h))
            });
            pyr_v_row(rows, v);
            pyr_h_row(v, c, full, out);
        });
    Ok(())
}

/// `cv::resize(src, dst, Size(w, h), 0, 0, INTER_NEAREST)`: dst(x, y) =
/// src(⌊x·sw/w⌋, ⌊y·sh/h⌋) (clamped), for any sample type.
///
/// # Errors
/// [`VisionError::InvalidSize`] for a zero or too large target.
pub fn resize_nearest<T: Copy + Default + Send + Sync>(
    src: &Image<T>,
    dst_width: usize,
    dst_height: usize,
) -> Result<Image<T>, VisionError> {
    let c = src.channels();
    let mut dst = Image::zeros(dst_width, dst_height, c)?;
    let fx = src.width() as f64 / dst_width as f64;
    let fy = src.height() as f64 / dst_height as f64;
    let xs: Vec<usize> =
        (0..dst_width).map(|x| ((x as f64 * fx).floor() as usize).min(src.width() - 1)).collect();
    for y in 0..dst_height {
        let sy = ((y as f64 * fy).floor() as usize).min(src.height() - 1);
        let srow = src.row(sy);
        let drow = dst.row_mut(y);
        for (x, &sx) in xs.iter().enumerate() {
            drow[x * c..x * c + c].copy_from_slice(&srow[sx * c..sx * c + c]);
        }
    }
    Ok(dst)
}

/// Converts an interleaved RGB/BGR image to one channel per pixel by taking channel `ch`.
///
/// # Errors
/// [`VisionError::InvalidParameter`] if `ch` is not a channel of `src`.
pub fn extract_channel(src: &Image<u8>, ch: usize) -> Result<Image<u8>, VisionError> {
    if ch >= src.channels() {
        return Err(VisionError::InvalidParameter {
            operation: "extract_channel",
            name: "ch",
            value: ch.to_string(),
        });
    }
    let data = src.data().iter().skip(ch).step_by(src.channels()).copied().collect();
    Image::from_vec(src.width(), src.height(), 1, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_of_delta_is_the_kernel_outer_product() {
        let mut im = Image::<u8>::zeros(15, 15, 1).unwrap();
        im.set(7, 7, 0, 255);
        let b = gaussian_blur_7x7(&im);
        // Matches cv2.GaussianBlur(delta, (7,7), 0, borderType=BORDER_REPLICATE)[7].
        assert_eq!(&b.row(7)[4..11], &[2, 8, 16, 20, 16, 8, 2]);
        let total: u32 = GAUSSIAN7_Q8.iter().sum();
        assert_eq!(total, 1 << GAUSSIAN_Q_BITS);
        // A constant image is a fixed point (replicated border).
        let flat = Image::from_vec(9, 4, 3, vec![77u8; 108]).unwrap();
        assert_eq!(gaussian_blur_7x7(&flat), flat);
    }

    #[test]
    fn sobel_of_a_ramp() {
        // I(x, y) = 3x + 5y: interior dx = 8·3 = 24, dy = 8·5 = 40; replicated borders halve.
        let data: Vec<u8> =
            (0..6).flat_map(|y| (0..7).map(move |x| (3 * x + 5 * y) as u8)).collect();
        let im = Image::from_vec(7, 6, 1, data).unwrap();
        let dx = sobel_3x3(&im, SobelDirection::X);
        let dy = sobel_3x3(&im, SobelDirection::Y);
        assert_eq!(dx.get(3, 3, 0), Some(24));
        assert_eq!(dy.get(3, 3, 0), Some(40));
        assert_eq!(dx.get(0, 3, 0), Some(12));
        assert_eq!(dy.get(3, 5, 0), Some(20));
    }

    #[test]
    fn pyr_down_of_constant_and_size_rule() {
        let im = Image::from_vec(8, 6, 1, vec![200u8; 48]).unwrap();
        let p = pyr_down(&im, 4, 3).unwrap();
        assert!(p.data().iter().all(|&v| v == 200));
        assert!(pyr_down(&im, 2, 3).is_err());
        // Reflect-101 of index -1 is 1, of n is n-2.
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(5, 5), 3);
    }

    #[test]
    fn nearest_resize_picks_floor_samples() {
        let im = Image::from_vec(4, 2, 1, vec![0u8, 1, 2, 3, 4, 5, 6, 7]).unwrap();
        let r = resize_nearest(&im, 2, 1).unwrap();
        assert_eq!(r.data(), &[0, 2]);
        let g = extract_channel(&Image::from_vec(2, 1, 2, vec![1u8, 2, 3, 4]).unwrap(), 1).unwrap();
        assert_eq!(g.data(), &[2, 4]);
    }

    /// Per-pixel references (the pre-vectorization implementations).
    fn blur_ref(src: &Image<u8>) -> Image<u8> {
        let (w, h, c) = (src.width(), src.height(), src.channels());
        let mut dst = Image::zeros_like(src);
        for y in 0..h {
            for x in 0..w {
                for ch in 0..c {
                    let mut acc = 0u32;
                    for (j, kj) in GAUSSIAN7_Q8.iter().enumerate() {
                        let sy = clamp_index(y as isize + j as isize - 3, h);
                        for (i, ki) in GAUSSIAN7_Q8.iter().enumerate() {
                            let sx = clamp_index(x as isize + i as isize - 3, w);
                            acc += kj * ki * u32::from(src.get(sx, sy, ch).unwrap());
                        }
                    }
                    dst.set(x, y, ch, ((acc + (1 << 15)) >> 16) as u8);
                }
            }
        }
        dst
    }

    fn pyr_ref(src: &Image<u8>, dw: usize, dh: usize) -> Image<u8> {
        let (w, h, c) = (src.width(), src.height(), src.channels());
        let k = [1u32, 4, 6, 4, 1];
        let mut dst = Image::zeros(dw, dh, c).unwrap();
        for y in 0..dh {
            for x in 0..dw {
                for ch in 0..c {
                    let mut acc = 0u32;
                    for (j, kj) in k.iter().enumerate() {
                        let sy = reflect101(2 * y as isize + j as isize - 2, h);
                        for (i, ki) in k.iter().enumerate() {
                            let sx = reflect101(2 * x as isize + i as isize - 2, w);
                            acc += kj * ki * u32::from(src.get(sx, sy, ch).unwrap());
                        }
                    }
                    dst.set(x, y, ch, ((acc + 128) >> 8) as u8);
                }
            }
        }
        dst
    }

    #[test]
    fn blur_and_pyr_down_match_references_on_random_images() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut scratch = FilterScratch::default();
        for c in 1..=5usize {
            for (w, h) in [(1usize, 1usize), (2, 5), (3, 3), (6, 7), (7, 4), (9, 8), (31, 17)] {
                let data = (0..w * h * c).map(|_| rng.random()).collect();
                let im = Image::from_vec(w, h, c, data).unwrap();
                let expect = blur_ref(&im);
                assert_eq!(gaussian_blur_7x7(&im), expect, "blur {w}x{h}x{c}");
                let mut dst = Image::zeros_like(&im);
                gaussian_blur_7x7_into(&im, &mut dst, &mut scratch).unwrap();
                assert_eq!(dst, expect, "blur_into {w}x{h}x{c}");
                for (dw, dh) in [(w / 2, h / 2), (w.div_ceil(2), h.div_ceil(2))] {
                    if dw == 0 || dh == 0 {
                        continue;
                    }
                    let expect = pyr_ref(&im, dw, dh);
                    assert_eq!(pyr_down(&im, dw, dh).unwrap(), expect, "pyr {w}x{h}x{c}");
                    let mut dst = Image::zeros(dw, dh, c).unwrap();
                    pyr_down_into(&im, &mut dst, &mut scratch).unwrap();
                    assert_eq!(dst, expect, "pyr_into {w}x{h}x{c}");
                }
            }
        }
        let im = Image::<u8>::zeros(8, 8, 3).unwrap();
        assert!(
            gaussian_blur_7x7_into(&im, &mut Image::zeros(8, 8, 1).unwrap(), &mut scratch).is_err()
        );
        assert!(pyr_down_into(&im, &mut Image::zeros(4, 4, 1).unwrap(), &mut scratch).is_err());
        assert!(pyr_down_into(&im, &mut Image::zeros(2, 4, 3).unwrap(), &mut scratch).is_err());
    }
}
