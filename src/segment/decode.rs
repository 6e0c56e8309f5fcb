//! Network outputs → class-agnostic instance masks (`training/segment_io.json` `decode`,
//! bit-exact with `training/glint_segment/io.py`): centre-heatmap peaks and offset voting in
//! the manner of Panoptic-DeepLab (Cheng et al., CVPR 2020), without classes.
//!
//! ```text
//! 1. part pixels   foreground logit > threshold
//! 2. peaks         centre ≥ threshold and the maximum of its (2r+1)² window (equal values:
//!                  the lowest raster index wins); strongest first, at most max_instances
//! 3. voting        each part pixel p goes to the peak nearest to p + offset(p), if within
//!                  max_vote_distance (float32 arithmetic, ties: the stronger peak)
//! 4. fragments     of each instance only its largest 4-connected piece; small ones dropped
//! 5. score         the centre value at the peak
//! 6. full res      nearest output pixel (integer arithmetic)
//! 7. ids           0, 1, … in raster order of each instance's first frame pixel
//! ```
//!
//! Why voting and not a threshold on a boundary map: two touching parts of the same grey
//! metal have no colour edge and often no depth step (the D415 smooths across them), while
//! their centres stay apart; every part pixel votes for one centre, so a mask never leaks
//! into its neighbour through a gap in a predicted boundary.

use super::io::DecodeSpec;
use super::{SegmentError, SegmentInstance};
use crate::geometry::{InstanceId, NO_INSTANCE};

/// The three output planes of one frame (`[1, c, h, w]` each, row-major).
#[derive(Debug, Clone, Copy)]
pub struct SegmentOutputs<'a> {
    /// Foreground logits, `h × w`.
    pub foreground: &'a [f32],
    /// Centre heatmap, `h × w`.
    pub center: &'a [f32],
    /// Offsets: dx plane then dy plane, `2 × h × w`.
    pub offset: &'a [f32],
}

/// A decoded frame: the full-resolution mask map and its instances.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// `width × height`, [`NO_INSTANCE`] = background.
    pub masks: Vec<InstanceId>,
    /// The instances, by id.
    pub instances: Vec<SegmentInstance>,
}

/// Peaks of the centre heatmap (step 2): raster indices, strongest first.
fn peaks(center: &[f32], w: usize, h: usize, spec: &DecodeSpec) -> Vec<usize> {
    let r = spec.nms_radius as usize;
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let c = center[p];
            if c.is_nan() || c < spec.center_threshold {
                continue;
            }
            let is_peak = (y.saturating_sub(r)..(y + r + 1).min(h)).all(|qy| {
                (x.saturating_sub(r)..(x + r + 1).min(w)).all(|qx| {
                    let q = qy * w + qx;
                    let v = center[q];
                    v < c || (v == c && q >= p)
                })
            });
            if is_peak {
                out.push(p);
            }
        }
    }
    // Stable sort by value, descending: equal values stay in raster order.
    out.sort_by(|&a, &b| center[b].total_cmp(&center[a]));
    out.truncate(spec.max_instances);
    out
}

/// Step 4: keeps each label's largest 4-connected piece (ties: the piece found first in
/// raster order), clears the rest; returns each label's kept size.
fn keep_largest_pieces(labels: &mut [u32], w: usize, h: usize, n_labels: usize) -> Vec<usize> {
    let mut piece = vec![u32::MAX; labels.len()];
    // Per label: (best piece id, its size).
    let mut best: Vec<(u32, usize)> = vec![(u32::MAX, 0); n_labels];
    let mut stack = Vec::new();
    let mut next_piece = 0u32;
    for start in 0..labels.len() {
        let l = labels[start];
        if l == u32::MAX || piece[start] != u32::MAX {
            continue;
        }
        let id = next_piece;
        next_piece += 1;
        let mut size = 0usize;
        piece[start] = id;
        stack.push(start);
        while let Some(p) = stack.pop() {
            size += 1;
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if labels[q] == l && piece[q] == u32::MAX {
                    piece[q] = id;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        let b = &mut best[l as usize];
        if size > b.1 {
            *b = (id, size);
        }
    }
    for (l, p) in labels.iter_mut().zip(&piece) {
        if *l != u32::MAX && best[*l as usize].0 != *p {
            *l = u32::MAX;
        }
    }
    best.into_iter().map(|(_, s)| s).collect()
}

/// Step 6: the output index of frame index `u` of `width` over `w` output pixels — the
/// output block whose preparation range ([`super::prepare::block_range`]) holds `u` when `width` is a
/// multiple of `w`.
fn output_pixel_of(u: usize, width: usize, w: usize) -> usize {
    u * w / width
}

/// Decodes one frame's outputs into masks of a `width × height` frame.
///
/// # Errors
/// [`SegmentError::BufferSize`] when an output plane does not have the contract's size.
pub fn decode(
    out: &SegmentOutputs<'_>,
    spec: &DecodeSpec,
    width: usize,
    height: usize,
) -> Result<Decoded, SegmentError> {
    let (w, h) = (spec.output_width as usize, spec.output_height as usize);
    let n = w * h;
    for (buffer, len, expected) in [
        ("foreground", out.foreground.len(), n),
        ("center", out.center.len(), n),
        ("offset", out.offset.len(), 2 * n),
    ] {
        if len != expected {
            return Err(SegmentError::BufferSize {
                buffer,
                len,
                expected,
                width: spec.output_width,
                height: spec.output_height,
            });
        }
    }
    let peaks = peaks(out.center, w, h, spec);
    let centres: Vec<(f32, f32)> =
        peaks.iter().map(|&p| ((p % w) as f32, (p / w) as f32)).collect();
    let max_d2 = spec.max_vote_distance_px * spec.max_vote_distance_px;
    let mut labels = vec![u32::MAX; n];
    if !centres.is_empty() {
        for (p, label) in labels.iter_mut().enumerate() {
            let logit = out.foreground[p];
            if logit.is_nan() || logit <= spec.foreground_logit_threshold {
                continue;
            }
            let cx = (p % w) as f32 + out.offset[p];
            let cy = (p / w) as f32 + out.offset[n + p];
            let mut best = (f32::INFINITY, u32::MAX);
            for (k, &(px, py)) in centres.iter().enumerate() {
                let (ex, ey) = (cx - px, cy - py);
                let d2 = ex * ex + ey * ey;
                if d2 < best.0 {
                    best = (d2, k as u32);
                }
            }
            if best.0 <= max_d2 {
                *label = best.1;
            }
        }
    }
    let sizes = keep_largest_pieces(&mut labels, w, h, centres.len());
    for l in &mut labels {
        if *l != u32::MAX && sizes[*l as usize] < spec.min_pixels {
            *l = u32::MAX;
        }
    }
    // Steps 6–7: full resolution, ids in raster order of the first frame pixel.
    let mut id_of = vec![NO_INSTANCE; centres.len()];
    let mut instances: Vec<SegmentInstance> = Vec::new();
    let mut masks = vec![NO_INSTANCE; width * height];
    let cols: Vec<usize> = (0..width).map(|u| output_pixel_of(u, width, w)).collect();
    for v in 0..height {
        let oy = output_pixel_of(v, height, h);
        for (u, &ox) in cols.iter().enumerate() {
            let l = labels[oy * w + ox];
            if l == u32::MAX {
                continue;
            }
            let id = &mut id_of[l as usize];
            if *id == NO_INSTANCE {
                *id = instances.len() as InstanceId;
                instances.push(SegmentInstance {
                    id: *id,
                    pixel_count: 0,
                    score: f64::from(out.center[peaks[l as usize]]),
                });
            }
            instances[*id as usize].pixel_count += 1;
            masks[v * width + u] = *id;
        }
    }
    Ok(Decoded { masks, instances })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::io::SegmentIo;
    use crate::segment::prepare::block_range;

    struct Planes {
        fg: Vec<f32>,
        center: Vec<f32>,
        offset: Vec<f32>,
    }

    const W: usize = 320;
    const H: usize = 180;

    fn empty() -> Planes {
        Planes { fg: vec![-1.0; W * H], center: vec![0.0; W * H], offset: vec![0.0; 2 * W * H] }
    }

    impl Planes {
        /// A square part of side `s` at (x0, y0) whose pixels all point at (cx, cy).
        fn part(&mut self, x0: usize, y0: usize, s: usize, (cx, cy): (usize, usize), peak: f32) {
            for y in y0..y0 + s {
                for x in x0..x0 + s {
                    let p = y * W + x;
                    self.fg[p] = 2.0;
                    self.offset[p] = cx as f32 - x as f32;
                    self.offset[W * H + p] = cy as f32 - y as f32;
                }
            }
            let c = &mut self.center[cy * W + cx];
            *c = c.max(peak);
        }

        fn decode(&self, spec: &DecodeSpec) -> Decoded {
            let o =
                SegmentOutputs { foreground: &self.fg, center: &self.center, offset: &self.offset };
            decode(&o, spec, 1280, 720).unwrap()
        }
    }

    fn spec() -> DecodeSpec {
        SegmentIo::pinned().unwrap().decode
    }

    #[test]
    fn two_touching_parts_are_two_instances_in_raster_order() {
        let mut p = empty();
        p.part(100, 50, 10, (104, 54), 0.9);
        p.part(110, 50, 10, (114, 54), 0.5);
        let d = p.decode(&spec());
        assert_eq!(d.instances.len(), 2);
        // Raster order of the first frame pixel: the left part first, whatever its score.
        assert_eq!(d.instances[0].score, f64::from(0.9f32));
        assert_eq!(d.instances[1].score, f64::from(0.5f32));
        assert!(d.instances.iter().all(|i| i.pixel_count == 10 * 10 * 16));
        assert_eq!(d.masks[(50 * 4) * 1280 + 100 * 4], 0);
        assert_eq!(d.masks[(50 * 4) * 1280 + 110 * 4], 1);
        assert_eq!(d.masks[(50 * 4) * 1280 + 120 * 4], NO_INSTANCE);
    }

    #[test]
    fn equal_neighbouring_peaks_keep_the_first_in_raster_order() {
        let mut p = empty();
        p.part(100, 50, 10, (104, 54), 0.7);
        p.center[54 * W + 105] = 0.7;
        let peaks = peaks(&p.center, W, H, &spec());
        assert_eq!(peaks, vec![54 * W + 104]);
        // Below the threshold: no peak, nothing decoded.
        let mut q = empty();
        q.part(100, 50, 10, (104, 54), 0.05);
        assert!(q.decode(&spec()).instances.is_empty());
    }

    #[test]
    fn a_detached_fragment_and_a_small_instance_are_dropped() {
        let mut p = empty();
        p.part(100, 50, 10, (104, 54), 0.9);
        // A 2×2 fragment far from the part, voting for its centre.
        p.part(112, 50, 2, (104, 54), 0.0);
        // A 3×3 instance (9 < min_pixels 12) with its own peak.
        p.part(200, 100, 3, (201, 101), 0.8);
        let d = p.decode(&spec());
        assert_eq!(d.instances.len(), 1);
        assert_eq!(d.instances[0].pixel_count, 100 * 16);
        assert_eq!(d.masks[(50 * 4) * 1280 + 112 * 4], NO_INSTANCE);
    }

    #[test]
    fn votes_beyond_the_distance_stay_background() {
        let mut p = empty();
        p.part(100, 50, 10, (104, 54), 0.9);
        // Part pixels that point 40 px away from every peak.
        for x in 140..150 {
            for y in 50..60 {
                let q = y * W + x;
                p.fg[q] = 2.0;
                p.offset[q] = 40.0;
            }
        }
        let d = p.decode(&spec());
        assert_eq!(d.instances.len(), 1);
        assert_eq!(d.masks[(50 * 4) * 1280 + 140 * 4], NO_INSTANCE);
    }

    #[test]
    fn outputs_of_the_wrong_size_are_an_error() {
        let p = empty();
        let o = SegmentOutputs { foreground: &p.fg[1..], center: &p.center, offset: &p.offset };
        let e = decode(&o, &spec(), 1280, 720).unwrap_err().to_string();
        assert!(e.contains("foreground"), "{e}");
    }

    #[test]
    fn the_full_resolution_map_agrees_with_the_preparation_blocks() {
        for (width, w) in [(1280, 320), (1280, 640), (720, 180)] {
            for u in 0..width {
                let o = output_pixel_of(u, width, w);
                assert!(block_range(o, width, w).contains(&u));
            }
        }
    }
}
