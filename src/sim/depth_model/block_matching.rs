//! Window effects of the D415's block matching (steps R1–R2 of the `realistic` LC model, see
//! the parent module): the matcher assigns each pixel the disparity that best explains a
//! whole window of `2·match_window_half_px + 1` pixels around it, not the pixel itself.
//!
//! * **Smoothing of fine structure** ([`smooth_fine_structure`]): on a continuous surface the
//!   winning disparity is, to first order, the window's mean disparity, so relief narrower than
//!   the window (ridges, threads, teeth, chamfers) is averaged with its surroundings: thin
//!   features are pulled towards the background and their edges rounded. Only neighbours within
//!   `smoothing_max_step_m` of the centre take part; across larger steps the matcher does not
//!   average but picks one side (bleeding, below).
//! * **Foreground bleeding** ([`bleed_foreground`]): where a window straddles a depth edge, the
//!   nearer, better-textured and brighter surface dominates the matching cost, so background
//!   pixels within the window half-size of a foreground edge take the foreground's disparity
//!   ("foreground fattening"). The far side of an object's left edge is stereo shadow already
//!   (no match at all); bleeding shows on the other sides.

use rayon::prelude::*;

use super::PixelStatus;

/// Mean *disparity* (1/z, up to the constant fx·b) of the valid pixels within the window whose
/// depth is within `max_step_m` of the centre's, returned as depth; invalid pixels keep their
/// input value. `depth_m` is the ideal depth, `status` says which pixels are measured.
pub(super) fn smooth_fine_structure(
    depth_m: &[f32],
    status: &[PixelStatus],
    width: usize,
    half_px: usize,
    max_step_m: f64,
) -> Vec<f32> {
    let height = depth_m.len() / width.max(1);
    let mut out = depth_m.to_vec();
    out.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        let (v0, v1) = (v.saturating_sub(half_px), (v + half_px + 1).min(height));
        for (u, z_out) in row.iter_mut().enumerate() {
            let i = v * width + u;
            if status[i] != PixelStatus::Valid {
                continue;
            }
            let z = f64::from(depth_m[i]);
            let (u0, u1) = (u.saturating_sub(half_px), (u + half_px + 1).min(width));
            let (mut sum_disp, mut n) = (0.0, 0usize);
            for vv in v0..v1 {
                for uu in u0..u1 {
                    let j = vv * width + uu;
                    let zj = f64::from(depth_m[j]);
                    if status[j] == PixelStatus::Valid && (zj - z).abs() <= max_step_m {
                        sum_disp += 1.0 / zj;
                        n += 1;
                    }
                }
            }
            // n ≥ 1: the centre itself always counts.
            *z_out = (n as f64 / sum_disp) as f32;
        }
    });
    out
}

/// Per pixel, the smallest depth among the valid pixels of the (2·half_px + 1)² window
/// (`f32::INFINITY` where the window has none): separable min filter, rows then columns.
pub(super) fn window_min_depth(
    depth_m: &[f32],
    status: &[PixelStatus],
    width: usize,
    half_px: usize,
) -> Vec<f32> {
    let height = depth_m.len() / width.max(1);
    let valid_or_inf = |i: usize| {
        if status[i] == PixelStatus::Valid {
            depth_m[i]
        } else {
            f32::INFINITY
        }
    };
    let mut rows = vec![f32::INFINITY; depth_m.len()];
    rows.par_chunks_mut(width).enumerate().for_each(|(v, out)| {
        for (u, o) in out.iter_mut().enumerate() {
            let (u0, u1) = (u.saturating_sub(half_px), (u + half_px + 1).min(width));
            *o = (u0..u1).map(|uu| valid_or_inf(v * width + uu)).fold(f32::INFINITY, f32::min);
        }
    });
    let mut out = vec![f32::INFINITY; depth_m.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(v, o)| {
        let (v0, v1) = (v.saturating_sub(half_px), (v + half_px + 1).min(height));
        for (u, x) in o.iter_mut().enumerate() {
            *x = (v0..v1).map(|vv| rows[vv * width + u]).fold(f32::INFINITY, f32::min);
        }
    });
    out
}

/// The foreground depth a valid background pixel `i` takes by bleeding, if any: the nearest
/// (smallest) valid depth of its window when that is more than `jump_m` in front of it.
pub(super) fn bleed_foreground(
    depth_m: &[f32],
    window_min_m: &[f32],
    i: usize,
    jump_m: f64,
) -> Option<f32> {
    let (z, z_min) = (f64::from(depth_m[i]), window_min_m[i]);
    (z_min.is_finite() && f64::from(z_min) < z - jump_m).then_some(z_min)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 20;

    /// A 20 × 9 floor at 0.7 m with a 2-px ridge (columns 9–10) at `ridge_m`.
    fn ridge(ridge_m: f32) -> (Vec<f32>, Vec<PixelStatus>) {
        let mut d = vec![0.7f32; W * 9];
        for v in 0..9 {
            d[v * W + 9] = ridge_m;
            d[v * W + 10] = ridge_m;
        }
        (d, vec![PixelStatus::Valid; W * 9])
    }

    #[test]
    fn smoothing_pulls_a_thin_ridge_towards_the_background() {
        let (d, s) = ridge(0.696);
        let out = smooth_fine_structure(&d, &s, W, 3, 0.01);
        let centre = 4 * W + 9;
        // 7 × 7 window: 2 of 7 columns on the ridge → mean disparity of 14 + 35 pixels.
        let expected = 49.0 / (14.0 / 0.696 + 35.0 / 0.7);
        assert!((f64::from(out[centre]) - expected).abs() < 1e-6, "{}", out[centre]);
        assert!(out[centre] > 0.698, "ridge lowered by less than 2 mm: {}", out[centre]);
        // Narrower than the window, it is smeared over it: columns 7–12 see both ridge columns,
        // column 6 one (a rounded edge), column 2 none.
        assert_eq!(out[4 * W + 7], out[centre]);
        assert!(out[4 * W + 6] < 0.7 && out[4 * W + 6] > out[centre]);
        assert_eq!(out[4 * W + 2], 0.7);
    }

    #[test]
    fn smoothing_does_not_average_across_large_steps_or_invalid_pixels() {
        let (d, mut s) = ridge(0.65);
        let out = smooth_fine_structure(&d, &s, W, 3, 0.01);
        assert_eq!(out, d, "a 5 cm step is not averaged");
        let (d, _) = ridge(0.696);
        s.iter_mut().enumerate().filter(|(i, _)| d[*i] < 0.7).for_each(|(_, x)| {
            *x = PixelStatus::Hole;
        });
        assert_eq!(smooth_fine_structure(&d, &s, W, 3, 0.01), d, "holes do not vote");
    }

    #[test]
    fn window_min_and_bleeding_reach_exactly_the_half_window() {
        let (d, s) = ridge(0.6);
        let m = window_min_depth(&d, &s, W, 3);
        let row = 4 * W;
        let bled: Vec<usize> =
            (0..W).filter(|&u| bleed_foreground(&d, &m, row + u, 0.01).is_some()).collect();
        // Columns 6–8 and 11–13: three pixels each side of the ridge.
        assert_eq!(bled, vec![6, 7, 8, 11, 12, 13]);
        assert_eq!(bleed_foreground(&d, &m, row + 7, 0.01), Some(0.6));
        // The ridge itself and a small step do not bleed.
        assert_eq!(bleed_foreground(&d, &m, row + 9, 0.01), None);
        let (d, s) = ridge(0.695);
        let m = window_min_depth(&d, &s, W, 3);
        assert_eq!(bleed_foreground(&d, &m, row + 8, 0.01), None);
    }
}
