//! Boundary constraints (paper §III-B-1, DESIGN §5.1).
//!
//! **Case 1** (each pair i, j sharing an overlapping boundary O_s), Eq. 1–4:
//!
//! `L_B(i, j) = −½ Σ_{k∈{i,j}} sum(W_k ∘ cos Δ_k) / sum(M(E_s,k))`,
//! `Δ_k = Θ(E_s,k) − Θ(E_r,k)`, `W_k = λ1·M1 + λ2·M2 + λ3·M3`,
//! `M1 = M(O_s,k)∘M(O_r,k)`, `M2 = (M(E_s,k) − M(O_s,k))∘(M(E_r,k) − M(O_r,k))`,
//! `M3 = M(E_s,k)∘M(E_r,k) − M1 − M2`, λ = (1, 1, 0.3) ([`DEFAULT_LAMBDA`]).
//!
//! Θ blurs the binary edge image with OpenCV's 7×7 Gaussian (σ from the size, the fixed
//! kernel `[1, 3.5, 7, 9, 7, 3.5, 1]/32`) and takes the gradient orientation (3×3 Sobel), in
//! [0, 2π); cos Δ is computed as the dot product of the two unit gradients. Where both
//! gradients vanish (the ridge of a blurred line, where both edges lie) the orientations agree
//! by symmetry and cos Δ = 1; where only one vanishes cos Δ = 0. M blurs the same way and
//! binarizes (> 0), which for this kernel is exactly a 7×7 square dilation. E_s/O_s come from
//! the segmentation masks, E_r/O_r from the rendered id map of the two candidates (both with
//! the one definition of [`crate::vision::boundary`]). Perfectly aligned edges of the right
//! category give L_B = −1; unrelated or perpendicular edges give about 0.
//!
//! **Case 2** (each object): `L_L(i) = −R_lm`, the LINE-2D score of i's template at T_i
//! against i's boundary, with the spread gradients of the overlapping boundary parts where
//! i is occluded (u_ij = 1) masked out ([`case2_loss`], [`crate::mopr::occlusion`]).

use crate::geometry::Intrinsics;
use crate::linemod::templates::{PoseScore, TemplateSet, TemplatesError};
use crate::linemod::PreparedImage;
use crate::vision::Image;
use nalgebra::Isometry3;

/// Paper §III-B-1: λ1, λ2, λ3 = 1, 1, 0.3.
pub const DEFAULT_LAMBDA: [f64; 3] = [1.0, 1.0, 0.3];

/// Half-width of the 7×7 kernel of Θ and M, px.
pub const BLUR_RADIUS_PX: usize = 3;

/// OpenCV's fixed 7-tap Gaussian (`getGaussianKernel(7, 0)`).
const GAUSS7: [f32; 7] = [0.03125, 0.109375, 0.21875, 0.28125, 0.21875, 0.109375, 0.03125];

/// Gradients with a squared norm below this count as zero (a blurred binary image has
/// gradients of order 0.1 where an edge is near, 0 far from it).
const MIN_GRADIENT_SQ: f32 = 1e-8;

/// Θ and M of one pair of edge sets (E_k, O_k ⊆ E_k) over a pair window.
#[derive(Debug, Clone, Default)]
pub struct EdgeField {
    width: usize,
    height: usize,
    /// M(E): 7×7-dilated E.
    m_e: Vec<bool>,
    /// M(O).
    m_o: Vec<bool>,
    /// Unit gradient of the blurred E (zero where it vanishes).
    grad: Vec<[f32; 2]>,
    /// sum(M(E)).
    m_e_count: usize,
    blurred: Vec<f32>,
    tmp: Vec<f32>,
    dil: Vec<bool>,
}

/// Square dilation by `r` (separable max), `src` → `dst`, `tmp` scratch.
fn dilate_square(
    src: &[u8],
    w: usize,
    h: usize,
    r: usize,
    tmp: &mut Vec<bool>,
    dst: &mut Vec<bool>,
) {
    tmp.clear();
    tmp.resize(w * h, false);
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        let mut last_on: Option<usize> = None;
        // Forward pass records the nearest "on" to the left within r, backward to the right.
        for x in 0..w {
            if row[x] != 0 {
                last_on = Some(x);
            }
            if last_on.is_some_and(|p| x - p <= r) {
                tmp[y * w + x] = true;
            }
        }
        let mut next_on: Option<usize> = None;
        for x in (0..w).rev() {
            if row[x] != 0 {
                next_on = Some(x);
            }
            if next_on.is_some_and(|p| p - x <= r) {
                tmp[y * w + x] = true;
            }
        }
    }
    dst.clear();
    dst.resize(w * h, false);
    for x in 0..w {
        let mut last_on: Option<usize> = None;
        for y in 0..h {
            if tmp[y * w + x] {
                last_on = Some(y);
            }
            if last_on.is_some_and(|p| y - p <= r) {
                dst[y * w + x] = true;
            }
        }
        let mut next_on: Option<usize> = None;
        for y in (0..h).rev() {
            if tmp[y * w + x] {
                next_on = Some(y);
            }
            if next_on.is_some_and(|p| p - y <= r) {
                dst[y * w + x] = true;
            }
        }
    }
}

impl EdgeField {
    /// An empty field.
    pub fn new() -> Self {
        Self::default()
    }

    /// sum(M(E)).
    pub fn m_e_count(&self) -> usize {
        self.m_e_count
    }

    /// Computes M(E), M(O) and Θ(E) of the binary maps `e` and `o` (nonzero = on; O ⊆ E is
    /// not required) of a `w × h` window, reusing the buffers.
    pub fn compute(&mut self, e: &[u8], o: &[u8], w: usize, h: usize) {
        self.width = w;
        self.height = h;
        let mut tmp = std::mem::take(&mut self.dil);
        let mut m = std::mem::take(&mut self.m_e);
        dilate_square(e, w, h, BLUR_RADIUS_PX, &mut tmp, &mut m);
        self.m_e = m;
        let mut m = std::mem::take(&mut self.m_o);
        dilate_square(o, w, h, BLUR_RADIUS_PX, &mut tmp, &mut m);
        self.m_o = m;
        self.dil = tmp;
        self.m_e_count = self.m_e.iter().filter(|&&b| b).count();
        // Separable 7×7 Gaussian of E (zero outside the window).
        self.tmp.clear();
        self.tmp.resize(w * h, 0.0);
        let r = BLUR_RADIUS_PX as isize;
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0f32;
                for (k, g) in GAUSS7.iter().enumerate() {
                    let xx = x as isize + k as isize - r;
                    if xx >= 0 && (xx as usize) < w && e[y * w + xx as usize] != 0 {
                        acc += g;
                    }
                }
                self.tmp[y * w + x] = acc;
            }
        }
        self.blurred.clear();
        self.blurred.resize(w * h, 0.0);
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0f32;
                for (k, g) in GAUSS7.iter().enumerate() {
                    let yy = y as isize + k as isize - r;
                    if yy >= 0 && (yy as usize) < h {
                        acc += g * self.tmp[yy as usize * w + x];
                    }
                }
                self.blurred[y * w + x] = acc;
            }
        }
        // Sobel 3×3 (replicated border), normalized.
        self.grad.clear();
        self.grad.resize(w * h, [0.0; 2]);
        let at = |x: isize, y: isize| -> f32 {
            let xc = x.clamp(0, w as isize - 1) as usize;
            let yc = y.clamp(0, h as isize - 1) as usize;
            self.blurred[yc * w + xc]
        };
        for y in 0..h {
            for x in 0..w {
                if !self.m_e[y * w + x] {
                    continue;
                }
                let (xi, yi) = (x as isize, y as isize);
                let gx = (at(xi + 1, yi - 1) + 2.0 * at(xi + 1, yi) + at(xi + 1, yi + 1))
                    - (at(xi - 1, yi - 1) + 2.0 * at(xi - 1, yi) + at(xi - 1, yi + 1));
                let gy = (at(xi - 1, yi + 1) + 2.0 * at(xi, yi + 1) + at(xi + 1, yi + 1))
                    - (at(xi - 1, yi - 1) + 2.0 * at(xi, yi - 1) + at(xi + 1, yi - 1));
                let n2 = gx * gx + gy * gy;
                if n2 >= MIN_GRADIENT_SQ {
                    let n = n2.sqrt();
                    self.grad[y * w + x] = [gx / n, gy / n];
                }
            }
        }
    }
}

/// `sum(W_k ∘ cos Δ_k) / sum(M(E_s,k))` for one object k (module docs); 0 when E_s,k is
/// empty. `observed` and `rendered` must cover the same window.
pub fn case1_term(observed: &EdgeField, rendered: &EdgeField, lambda: [f64; 3]) -> f64 {
    if observed.m_e_count == 0
        || observed.width != rendered.width
        || observed.height != rendered.height
    {
        return 0.0;
    }
    let mut sum = 0.0f64;
    for p in 0..observed.m_e.len() {
        if !(observed.m_e[p] && rendered.m_e[p]) {
            continue;
        }
        let (os, or) = (observed.m_o[p], rendered.m_o[p]);
        let weight = if os && or {
            lambda[0]
        } else if !os && !or {
            lambda[1]
        } else {
            lambda[2]
        };
        let (gs, gr) = (observed.grad[p], rendered.grad[p]);
        let zs = gs == [0.0, 0.0];
        let zr = gr == [0.0, 0.0];
        let cos = match (zs, zr) {
            (true, true) => 1.0,
            (false, false) => f64::from(gs[0] * gr[0] + gs[1] * gr[1]),
            _ => 0.0,
        };
        sum += weight * cos;
    }
    sum / observed.m_e_count as f64
}

/// L_B(i, j) of Eq. 1 from the four fields (observed and rendered, for i and for j).
pub fn boundary_loss(
    observed_i: &EdgeField,
    rendered_i: &EdgeField,
    observed_j: &EdgeField,
    rendered_j: &EdgeField,
    lambda: [f64; 3],
) -> f64 {
    -0.5 * (case1_term(observed_i, rendered_i, lambda) + case1_term(observed_j, rendered_j, lambda))
}

/// Case 2: `L_L(i) = −R_lm` of the model at `cam_t_obj` against the instance's prepared
/// boundary image, the features under `masked_out` (the dilated occluded boundary) not
/// counted; `None` when no feature is visible.
///
/// # Errors
/// As [`TemplateSet::score_pose`].
pub fn case2_loss(
    templates: &TemplateSet,
    prepared: &PreparedImage,
    intrinsics: &Intrinsics,
    cam_t_obj: &Isometry3<f64>,
    masked_out: Option<&Image<u8>>,
) -> Result<Option<(f64, PoseScore)>, TemplatesError> {
    Ok(templates
        .score_pose(prepared, intrinsics, cam_t_obj, masked_out)?
        .map(|s| (-f64::from(s.similarity), s)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 40;
    const H: usize = 40;

    fn line(vertical: bool, at: usize, from: usize, to: usize) -> Vec<u8> {
        let mut m = vec![0u8; W * H];
        for t in from..to {
            let (x, y) = if vertical { (at, t) } else { (t, at) };
            m[y * W + x] = 1;
        }
        m
    }

    fn field(e: &[u8], o: &[u8]) -> EdgeField {
        let mut f = EdgeField::new();
        f.compute(e, o, W, H);
        f
    }

    #[test]
    fn aligned_edges_give_minus_one_and_perpendicular_edges_about_zero() {
        let e = line(true, 20, 5, 35);
        let obs = field(&e, &e);
        let l = boundary_loss(&obs, &field(&e, &e), &obs, &field(&e, &e), DEFAULT_LAMBDA);
        assert!((l + 1.0).abs() < 1e-5, "aligned: {l}");
        // Rotated by 90° (a horizontal line through the same centre).
        let h = line(false, 20, 5, 35);
        let rot = field(&h, &h);
        let l90 = boundary_loss(&obs, &rot, &obs, &rot, DEFAULT_LAMBDA);
        assert!(l90.abs() < 0.06, "perpendicular: {l90}");
        // Parallel but 2 px off: a fraction of the aligned value; 8 px off: nothing.
        let near = field(&line(true, 22, 5, 35), &line(true, 22, 5, 35));
        let l2 = boundary_loss(&obs, &near, &obs, &near, DEFAULT_LAMBDA);
        assert!(l2 > -0.9 && l2 < -0.1, "2 px: {l2}");
        let far = field(&line(true, 28, 5, 35), &line(true, 28, 5, 35));
        assert!(boundary_loss(&obs, &far, &obs, &far, DEFAULT_LAMBDA).abs() < 1e-9);
        // Nothing rendered: 0.
        let none = field(&[0; W * H], &[0; W * H]);
        assert_eq!(boundary_loss(&obs, &none, &obs, &none, DEFAULT_LAMBDA), 0.0);
    }

    #[test]
    fn matched_edges_of_the_wrong_category_weigh_lambda_3() {
        // Observed: the whole line is overlapping (O = E). Rendered: the same line, but none
        // of it overlapping (the candidates do not touch there): every matched pixel is M3.
        let e = line(true, 20, 5, 35);
        let obs = field(&e, &e);
        let wrong = field(&e, &[0; W * H]);
        let t = case1_term(&obs, &wrong, DEFAULT_LAMBDA);
        assert!((t - 0.3).abs() < 1e-5, "{t}");
        // Non-overlapping on both sides: M2, weight 1.
        let both = field(&e, &[0; W * H]);
        assert!((case1_term(&both, &both, DEFAULT_LAMBDA) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn m_is_a_seven_by_seven_dilation() {
        let mut e = vec![0u8; W * H];
        e[20 * W + 20] = 1;
        let f = field(&e, &e);
        assert_eq!(f.m_e_count(), 49);
        for y in 0..H {
            for x in 0..W {
                let inside = x.abs_diff(20) <= 3 && y.abs_diff(20) <= 3;
                assert_eq!(f.m_e[y * W + x], inside, "({x}, {y})");
            }
        }
    }
}
