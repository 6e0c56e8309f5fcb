//! Seeded noise helpers shared by the depth, shading and segmentation models.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// One standard-normal sample.
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// Standard normal CDF Φ(x) via the Abramowitz–Stegun 7.1.26 erf (|error| < 1.5e-7).
pub(crate) fn std_normal_cdf(x: f64) -> f64 {
    let z = x / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf_abs = 1.0 - poly * (-z * z).exp();
    let erf = if z >= 0.0 { erf_abs } else { -erf_abs };
    0.5 * (1.0 + erf)
}

/// A spatially coherent random field whose value at every pixel is exactly Uniform(0, 1):
/// i.i.d. standard normals on a coarse lattice (spacing `cell_px`), bilinearly interpolated,
/// renormalized by the interpolation weights' L2 norm (so each pixel is again N(0, 1)) and
/// mapped through Φ. Thresholding it at p marks a fraction p of pixels in blobs ~`cell_px` wide.
pub(crate) struct CoherentField {
    lattice: Vec<f64>,
    lattice_w: usize,
    cell_px: f64,
}

impl CoherentField {
    /// Draws a field covering `width × height` pixels.
    pub(crate) fn new(width: u32, height: u32, cell_px: f64, rng: &mut ChaCha8Rng) -> Self {
        let cell_px = cell_px.max(1.0);
        let lattice_w = (width as f64 / cell_px).ceil() as usize + 2;
        let lattice_h = (height as f64 / cell_px).ceil() as usize + 2;
        let lattice = (0..lattice_w * lattice_h).map(|_| normal(rng)).collect();
        Self { lattice, lattice_w, cell_px }
    }

    /// The standard-normal value at pixel (u, v).
    pub(crate) fn normal_at(&self, u: usize, v: usize) -> f64 {
        let x = u as f64 / self.cell_px;
        let y = v as f64 / self.cell_px;
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let w = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
        let i = y0 * self.lattice_w + x0;
        let g = [
            self.lattice[i],
            self.lattice[i + 1],
            self.lattice[i + self.lattice_w],
            self.lattice[i + self.lattice_w + 1],
        ];
        let num: f64 = w.iter().zip(&g).map(|(a, b)| a * b).sum();
        let norm = w.iter().map(|a| a * a).sum::<f64>().sqrt();
        num / norm
    }

    /// The Uniform(0, 1) value at pixel (u, v).
    pub(crate) fn uniform_at(&self, u: usize, v: usize) -> f64 {
        std_normal_cdf(self.normal_at(u, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn cdf_matches_known_values() {
        assert!((std_normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((std_normal_cdf(1.0) - 0.841_344_746).abs() < 1e-6);
        assert!((std_normal_cdf(-1.959_964) - 0.025).abs() < 1e-6);
    }

    #[test]
    fn coherent_field_is_uniform_and_coherent() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (400u32, 300u32);
        let f = CoherentField::new(w, h, 8.0, &mut rng);
        let mut below = 0usize;
        let mut neighbour_diff = 0.0;
        for v in 0..h as usize {
            for u in 0..w as usize {
                let x = f.uniform_at(u, v);
                assert!((0.0..=1.0).contains(&x));
                if x < 0.3 {
                    below += 1;
                }
                if u > 0 {
                    neighbour_diff += (x - f.uniform_at(u - 1, v)).abs();
                }
            }
        }
        let frac = below as f64 / (w * h) as f64;
        assert!((frac - 0.3).abs() < 0.05, "fraction below 0.3: {frac}");
        // Independent uniforms differ by 1/3 on average; a coherent field far less.
        let mean_diff = neighbour_diff / ((w - 1) * h) as f64;
        assert!(mean_diff < 0.1, "neighbour difference {mean_diff}");
    }
}
