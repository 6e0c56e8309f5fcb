//! Crop preparation (paper §III-C, DESIGN §6): the native S×S window planes — u16 depth codes
//! and u8 n·v shading of a render (I_r), the u8 gray crop of the camera image (I_g) — become
//! the 2×128×128 float32 network inputs, exactly as `training/metric_io.json` (`crop`) defines
//! them and as `training/glint_metric/crop.py` computes them.
//!
//! Every float step is an IEEE float32 element-wise operation in the contract's order
//! (products first, then the sum; Rust never fuses a multiply-add on its own), so the inputs
//! equal the Python pipeline's bit for bit; `tests/metric.rs` checks it on a data file.

use crate::metric::MetricIo;

/// Errors of crop preparation: planes whose size does not match the window.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CropError {
    /// A plane has the wrong number of pixels for an S×S window.
    #[error("{what}: {len} values for a {s}x{s} window (expected {})", s * s)]
    PlaneSize {
        /// Which plane.
        what: &'static str,
        /// Values given.
        len: usize,
        /// Window side S, px.
        s: usize,
    },
    /// A window of side 0.
    #[error("window side S must be > 0")]
    EmptyWindow,
}

/// One axis of the half-pixel bilinear resize from `src_px` to `dst_px`: for each destination
/// index the two source taps and their weights `(i0, i1, 1 − f, f)`.
#[derive(Debug, Clone, PartialEq)]
struct Taps {
    i0: Vec<usize>,
    i1: Vec<usize>,
    w0: Vec<f32>,
    w1: Vec<f32>,
}

impl Taps {
    /// `src = (o + 0.5)·(S / dst) − 0.5` in f64, clamped to `[0, S − 1]`; `f = f32(src − i0)`.
    fn new(src_px: usize, dst_px: usize) -> Self {
        let ratio = src_px as f64 / dst_px as f64;
        let last = src_px.saturating_sub(1);
        let mut t = Self {
            i0: Vec::with_capacity(dst_px),
            i1: Vec::with_capacity(dst_px),
            w0: Vec::with_capacity(dst_px),
            w1: Vec::with_capacity(dst_px),
        };
        for o in 0..dst_px {
            let src = ((o as f64 + 0.5) * ratio - 0.5).clamp(0.0, last as f64);
            let i0 = src.floor();
            let f = (src - i0) as f32;
            let i0 = i0 as usize;
            t.i0.push(i0);
            t.i1.push((i0 + 1).min(last));
            t.w0.push(1.0f32 - f);
            t.w1.push(f);
        }
        t
    }
}

/// The contract's preparation for one window side S: the resize taps, computed once.
#[derive(Debug, Clone)]
pub struct CropPreparer {
    io: MetricIo,
    s: usize,
    size: usize,
    taps: Taps,
}

impl CropPreparer {
    /// A preparer for S×S windows.
    ///
    /// # Errors
    /// [`CropError::EmptyWindow`] for S = 0.
    pub fn new(io: &MetricIo, window_px: u32) -> Result<Self, CropError> {
        let s = window_px as usize;
        if s == 0 {
            return Err(CropError::EmptyWindow);
        }
        let size = io.crop.size_px as usize;
        Ok(Self { io: io.clone(), s, size, taps: Taps::new(s, size) })
    }

    /// Window side S, px.
    pub fn window_px(&self) -> usize {
        self.s
    }

    /// Values of one prepared input (2 × 128 × 128).
    pub fn input_len(&self) -> usize {
        2 * self.size * self.size
    }

    fn check(&self, what: &'static str, len: usize) -> Result<(), CropError> {
        if len == self.s * self.s {
            Ok(())
        } else {
            Err(CropError::PlaneSize { what, len, s: self.s })
        }
    }

    /// I_r of one render: depth codes and shading (S×S each, row-major) → `[2, 128, 128]`
    /// appended to `out` (`crop.py::prepare_render` for one sample).
    ///
    /// # Errors
    /// [`CropError::PlaneSize`] when a plane is not S×S.
    pub fn push_render(
        &self,
        depth: &[u16],
        shade: &[u8],
        diameter_m: f64,
        out: &mut Vec<f32>,
    ) -> Result<(), CropError> {
        self.check("render depth", depth.len())?;
        self.check("render shade", shade.len())?;
        let d = normalize_depth(&self.io, depth, diameter_m);
        self.resize_into(&d, out);
        let sh = &self.io.crop.shade;
        let s = normalize_u8(shade, sh.scale as f32, sh.offset as f32);
        self.resize_into(&s, out);
        Ok(())
    }

    /// I_g of one gray crop (S×S u8) → `[2, 128, 128]` (gray, sharpened gray) appended to
    /// `out` (`crop.py::prepare_image`).
    ///
    /// # Errors
    /// [`CropError::PlaneSize`] when the crop is not S×S.
    pub fn push_image(&self, gray: &[u8], out: &mut Vec<f32>) -> Result<(), CropError> {
        self.check("gray crop", gray.len())?;
        let ng = &self.io.crop.normalize_gray;
        let (scale, offset) = (ng.scale as f32, ng.offset as f32);
        self.resize_into(&normalize_u8(gray, scale, offset), out);
        let sharp = sharpen(&self.io, gray, self.s);
        self.resize_into(&normalize_u8(&sharp, scale, offset), out);
        Ok(())
    }

    /// Separable bilinear resize of one S×S plane to 128×128, appended to `out`: the
    /// horizontal pass first, then the vertical one.
    fn resize_into(&self, plane: &[f32], out: &mut Vec<f32>) {
        let (s, n, t) = (self.s, self.size, &self.taps);
        let mut h = vec![0.0f32; s * n];
        for (row, hrow) in plane.chunks_exact(s).zip(h.chunks_exact_mut(n)) {
            for (o, v) in hrow.iter_mut().enumerate() {
                *v = row[t.i0[o]] * t.w0[o] + row[t.i1[o]] * t.w1[o];
            }
        }
        out.reserve(n * n);
        for o in 0..n {
            let (r0, r1) = (&h[t.i0[o] * n..][..n], &h[t.i1[o] * n..][..n]);
            let (w0, w1) = (t.w0[o], t.w1[o]);
            out.extend(r0.iter().zip(r1).map(|(&a, &b)| a * w0 + b * w1));
        }
    }
}

/// `v = f32(x)·scale + offset`.
fn normalize_u8(x: &[u8], scale: f32, offset: f32) -> Vec<f32> {
    x.iter().map(|&v| f32::from(v) * scale + offset).collect()
}

/// Depth codes → float32: `clip(0.5 + f32(q_ref − q)·f32(unit / d), 0, 1)` on object pixels,
/// the background value elsewhere; q_ref = the median element (index n / 2 of the sorted
/// nonzero codes).
fn normalize_depth(io: &MetricIo, depth: &[u16], diameter_m: f64) -> Vec<f32> {
    let k32 = (io.crop.depth.unit_m / diameter_m) as f32;
    let background = io.crop.depth.background as f32;
    let mut nz: Vec<u16> = depth.iter().copied().filter(|&q| q > 0).collect();
    let q_ref = if nz.is_empty() {
        0i64
    } else {
        let mid = nz.len() / 2;
        i64::from(*nz.select_nth_unstable(mid).1)
    };
    depth
        .iter()
        .map(|&q| {
            if q == 0 {
                background
            } else {
                ((q_ref - i64::from(q)) as f32 * k32 + 0.5f32).clamp(0.0, 1.0)
            }
        })
        .collect()
}

/// The contract's 3×3 integer sharpening of an S×S u8 crop, border replicate, clipped to u8.
fn sharpen(io: &MetricIo, gray: &[u8], s: usize) -> Vec<u8> {
    let kernel = &io.crop.sharpen.kernel;
    let last = s as isize - 1;
    let at = |y: isize, x: isize| {
        i32::from(gray[y.clamp(0, last) as usize * s + x.clamp(0, last) as usize])
    };
    let mut out = Vec::with_capacity(s * s);
    for y in 0..s as isize {
        for x in 0..s as isize {
            let mut acc = 0i32;
            for (dy, row) in kernel.iter().enumerate() {
                for (dx, &k) in row.iter().enumerate() {
                    if k != 0 {
                        acc += k * at(y + dy as isize - 1, x + dx as isize - 1);
                    }
                }
            }
            out.push(acc.clamp(0, i32::from(u8::MAX)) as u8);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prep(s: u32) -> CropPreparer {
        CropPreparer::new(&MetricIo::pinned().unwrap(), s).unwrap()
    }

    #[test]
    fn resize_of_a_constant_is_the_constant_and_identity_at_128() {
        let p = prep(92);
        let mut out = Vec::new();
        p.resize_into(&vec![0.25f32; 92 * 92], &mut out);
        assert_eq!(out.len(), 128 * 128);
        assert!(out.iter().all(|&v| v == 0.25));
        // S = 128: the taps fall on the pixel centres (f = 0), the resize is the identity.
        let p = prep(128);
        let plane: Vec<f32> = (0..128 * 128).map(|i| i as f32 * 0.5).collect();
        let mut out = Vec::new();
        p.resize_into(&plane, &mut out);
        assert_eq!(out, plane);
    }

    #[test]
    fn resize_of_a_horizontal_ramp_interpolates_linearly() {
        // A ramp v = x downsampled 256 → 128: o maps to src 2o + 0.5, the mean of 2o and 2o+1.
        let p = prep(256);
        let plane: Vec<f32> = (0..256 * 256).map(|i| (i % 256) as f32).collect();
        let mut out = Vec::new();
        p.resize_into(&plane, &mut out);
        for o in 0..128 {
            assert_eq!(out[5 * 128 + o], 2.0 * o as f32 + 0.5, "column {o}");
        }
    }

    #[test]
    fn depth_is_centred_on_the_median_and_clipped() {
        let io = MetricIo::pinned().unwrap();
        // d = unit · 400: 100 codes nearer than the reference add 0.25.
        let d = io.crop.depth.unit_m * 400.0;
        let v = normalize_depth(&io, &[0, 100, 200, 300, 2000], d);
        // Sorted nonzero codes 100, 200, 300, 2000: element 4 / 2 = 300 is the reference.
        assert_eq!(v[0], -1.0);
        assert_eq!(v[3], 0.5);
        assert!((v[2] - 0.75).abs() < 1e-6, "{}", v[2]);
        assert!((v[1] - 1.0).abs() < 1e-6, "{}", v[1]);
        assert_eq!(v[4], 0.0, "far behind the reference clips to 0");
    }

    #[test]
    fn sharpening_leaves_flat_regions_and_clips_edges() {
        let io = MetricIo::pinned().unwrap();
        let flat = vec![77u8; 9];
        assert_eq!(sharpen(&io, &flat, 3), flat);
        // A bright centre pixel: 5·200 − 4·10 = 960 → 255; its neighbours 5·10 − 200 − … < 0 → 0.
        let mut g = vec![10u8; 9];
        g[4] = 200;
        let s = sharpen(&io, &g, 3);
        assert_eq!(s[4], 255);
        assert_eq!(s[1], 0);
    }

    #[test]
    fn wrong_plane_sizes_are_named() {
        let p = prep(10);
        let err = p.push_image(&[0u8; 99], &mut Vec::new()).unwrap_err();
        assert_eq!(err, CropError::PlaneSize { what: "gray crop", len: 99, s: 10 });
        let err = p.push_render(&[0u16; 100], &[0u8; 3], 0.05, &mut Vec::new()).unwrap_err();
        assert!(err.to_string().contains("render shade"), "{err}");
        assert!(CropPreparer::new(&MetricIo::pinned().unwrap(), 0).is_err());
    }
}
