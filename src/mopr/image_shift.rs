//! The image half of incremental MoPR's camera check (step 1 of [`super::incremental`]'s
//! docs, DESIGN §5.5): the integer image shift that best lines up the previous frame's mask
//! edges with the new frame's.
//!
//! ```text
//! band      = previous-frame pixels q with a 4-neighbour on the other side of a mask edge
//!             (foreground = any instance; both sides of every edge), except at the edges
//!             of the masks the new frame no longer has (the picked part)
//! agree(s)  = |{q ∈ band : fg_new(q + s) = fg_prev(q)}| / |{q ∈ band : q + s in the image}|
//! shift     = argmax over |s_x|, |s_y| ≤ radius, ties to the shorter shift
//! ```
//!
//! Why the edges and not the masks' centroids: a segmenter's boundary noise moves the
//! centroid of a part that lay still by 1–4 px from one frame to the next (the simulator's
//! degraded masks on the tune sequences, `bench/incremental.sh OUT 1 6 500`: 0 to 3.9 px on
//! parts that moved 0.0 mm), and the median over the 3–6 masks left late in a sequence
//! reached 2.2–7.3 px, so the camera check took re-settles for camera moves and fell back to
//! full runs. The edge band has thousands of pixels whose noise cancels, and the parts that
//! lay still outnumber the ones a pick disturbed. The removed part's own edges are left out:
//! they disagree at every shift, lowering every agreement and flattening the peak of a frame
//! with few parts left. On the tune sequences the best shift of a fixed camera was (0, 0) or
//! one pixel; with `--camera-jitter` it was 2–13 px. A shift counts as a camera move only
//! when it is longer than the camera check's limit *and* raises the agreement clearly
//! ([`ImageShift::gain_z`], [`DEFAULT_MIN_SHIFT_Z`]): on a held-out fixed-camera set two
//! best shifts of 2.2 and 2.8 px raised it by 0.011 and 0.026 only.

use super::MoprError;
use crate::geometry::{InstanceId, NO_INSTANCE};
use crate::vision::is_boundary_pixel;

/// Default search radius of [`image_shift`], px: `glint synth --camera-jitter` moves the
/// camera by up to 5 mm and 0.5° per image, about 15 px at the tote's 0.65 m. A larger move
/// peaks at the border of the search window (or nowhere), which is still a shift.
pub const DEFAULT_SHIFT_SEARCH_PX: usize = 16;

/// Default smallest [`ImageShift::gain_z`] of a shift taken for a camera move: a best shift
/// that lines the edges up barely better than no shift is the segmenter's boundary noise.
/// On the fixed-camera sequences (`bench/incremental.sh OUT 1 6 500` and `… 1 6 3000`) the
/// shifts longer than 2 px reached z 0.6 and 1.2 (agreement +0.011 over 634 band pixels,
/// +0.026 over 546); with `--camera-jitter` (seed 600) every shift longer than 2 px that
/// the background depth did not already give away had z ≥ 2.1. Chosen on those two sets
/// after the seed-3000 run; the band's pixels are not independent, so this is a threshold
/// on a score, not a significance level.
pub const DEFAULT_MIN_SHIFT_Z: f64 = 2.0;

/// The best-aligning shift between two instance maps.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImageShift {
    /// New − previous, px (a point at `q` in the previous frame is at `q + (dx, dy)`).
    pub dx_px: i32,
    /// New − previous, px.
    pub dy_px: i32,
    /// `agree` at the shift, in [0, 1].
    pub agreement: f64,
    /// `agree` at (0, 0): how well the frames line up as they are.
    pub agreement_unshifted: f64,
    /// Pixels in the previous frame's edge band.
    pub edge_pixels: usize,
}

impl ImageShift {
    /// Length of the shift, px.
    pub fn length_px(&self) -> f64 {
        f64::from(self.dx_px).hypot(f64::from(self.dy_px))
    }

    /// How far the shift raises the agreement, in standard errors of a proportion over the
    /// band: `(agreement − agreement_unshifted) / sqrt(p (1 − p) / n)`, `p` the unshifted
    /// agreement, `n` the band's pixels (`p (1 − p)` floored at `1 / n`, so a band that
    /// agreed perfectly or not at all still gives a finite score). 0 for no shift.
    pub fn gain_z(&self) -> f64 {
        let n = self.edge_pixels.max(1) as f64;
        let p = self.agreement_unshifted;
        let standard_error = ((p * (1.0 - p)).max(1.0 / n) / n).sqrt();
        (self.agreement - self.agreement_unshifted) / standard_error
    }
}

/// The shift of the module docs between `previous` and `new` (instance maps of `w × h`,
/// [`NO_INSTANCE`] = background), searched within ±`radius_px`, without the edges of the
/// previous masks in `removed`; `None` when the previous frame has no other mask edge.
///
/// # Errors
/// [`MoprError::BadFrame`] when a map is not `w × h`.
pub fn image_shift(
    previous: &[InstanceId],
    new: &[InstanceId],
    removed: &[InstanceId],
    (w, h): (usize, usize),
    radius_px: usize,
) -> Result<Option<ImageShift>, MoprError> {
    for (what, len) in [("previous masks", previous.len()), ("masks", new.len())] {
        if len != w * h {
            return Err(MoprError::BadFrame(format!(
                "{what} has {len} entries, expected {} for {w}x{h}",
                w * h
            )));
        }
    }
    // Foreground (1) or background (0): a boundary pixel of this map
    // ([`is_boundary_pixel`]) lies on either side of a foreground/background edge.
    let fg_prev: Vec<InstanceId> =
        previous.iter().map(|&b| InstanceId::from(b != NO_INSTANCE)).collect();
    let gone = |p: usize| removed.contains(&previous[p]);
    let mut band: Vec<(i64, i64, bool)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if !is_boundary_pixel(&fg_prev, w, h, x, y, false) {
                continue;
            }
            let p = y * w + x;
            let neighbours = [
                (x > 0).then(|| p - 1),
                (x + 1 < w).then(|| p + 1),
                (y > 0).then(|| p - w),
                (y + 1 < h).then(|| p + w),
            ];
            if !gone(p) && !neighbours.into_iter().flatten().any(gone) {
                band.push((x as i64, y as i64, fg_prev[p] == 1));
            }
        }
    }
    if band.is_empty() {
        return Ok(None);
    }
    let (wi, hi) = (w as i64, h as i64);
    let agree = |dx: i64, dy: i64| -> f64 {
        let (mut inside, mut same) = (0usize, 0usize);
        for &(x, y, f) in &band {
            let (u, v) = (x + dx, y + dy);
            if (0..wi).contains(&u) && (0..hi).contains(&v) {
                inside += 1;
                same += usize::from((new[(v * wi + u) as usize] != NO_INSTANCE) == f);
            }
        }
        if inside == 0 {
            0.0
        } else {
            same as f64 / inside as f64
        }
    };
    // Shifts in order of length, so a tie keeps the shorter one.
    let r = radius_px as i64;
    let mut shifts: Vec<(i64, i64)> =
        (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (dx, dy))).collect();
    shifts.sort_by_key(|&(dx, dy)| (dx * dx + dy * dy, dy, dx));
    let unshifted = agree(0, 0);
    let (mut best, mut best_agree) = ((0, 0), unshifted);
    for &(dx, dy) in shifts.iter().skip(1) {
        let a = agree(dx, dy);
        if a > best_agree {
            (best, best_agree) = ((dx, dy), a);
        }
    }
    Ok(Some(ImageShift {
        dx_px: best.0 as i32,
        dy_px: best.1 as i32,
        agreement: best_agree,
        agreement_unshifted: unshifted,
        edge_pixels: band.len(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const W: usize = 160;
    const H: usize = 120;

    /// Axis-aligned boxes `(id, x0, y0, x1, y1)` (exclusive ends), shifted by `(dx, dy)`.
    fn boxes(list: &[(InstanceId, i64, i64, i64, i64)], dx: i64, dy: i64) -> Vec<InstanceId> {
        let mut m = vec![NO_INSTANCE; W * H];
        for &(id, x0, y0, x1, y1) in list {
            for y in (y0 + dy).max(0)..(y1 + dy).min(H as i64) {
                for x in (x0 + dx).max(0)..(x1 + dx).min(W as i64) {
                    m[y as usize * W + x as usize] = id;
                }
            }
        }
        m
    }

    const TOTE: [(InstanceId, i64, i64, i64, i64); 5] = [
        (1, 10, 10, 40, 30),
        (2, 50, 12, 70, 50),
        (3, 90, 20, 130, 35),
        (4, 20, 60, 45, 100),
        (5, 80, 70, 140, 95),
    ];

    #[test]
    fn the_same_frame_is_unshifted_and_agrees_everywhere() {
        let m = boxes(&TOTE, 0, 0);
        let s = image_shift(&m, &m, &[], (W, H), 8).unwrap().unwrap();
        assert_eq!((s.dx_px, s.dy_px), (0, 0));
        assert_eq!(s.agreement, 1.0);
        assert_eq!(s.agreement_unshifted, 1.0);
        assert!(s.edge_pixels > 0);
    }

    #[test]
    fn a_camera_shift_is_found_exactly() {
        let before = boxes(&TOTE, 0, 0);
        for (dx, dy) in [(5, -3), (-7, 0), (0, 2), (8, 8)] {
            let after = boxes(&TOTE, dx, dy);
            let s = image_shift(&before, &after, &[], (W, H), 8).unwrap().unwrap();
            assert_eq!((s.dx_px, s.dy_px), (dx as i32, dy as i32));
            assert_eq!(s.agreement, 1.0, "({dx}, {dy})");
            assert!(s.agreement_unshifted < 0.9);
            assert!((s.length_px() - (dx as f64).hypot(dy as f64)).abs() < 1e-12);
            assert!(s.gain_z() > DEFAULT_MIN_SHIFT_Z, "({dx}, {dy}): {}", s.gain_z());
        }
    }

    /// The score by hand: +0.01 over 600 pixels at p = 0.6 is 0.01 / sqrt(0.24 / 600) = 0.5
    /// standard errors; a band that agreed perfectly unshifted uses the 1/n floor.
    #[test]
    fn gain_z_is_the_agreement_gain_in_standard_errors() {
        let shift = |agreement, agreement_unshifted, edge_pixels| ImageShift {
            dx_px: 3,
            dy_px: 0,
            agreement,
            agreement_unshifted,
            edge_pixels,
        };
        assert!((shift(0.61, 0.60, 600).gain_z() - 0.5).abs() < 1e-9);
        assert!((shift(0.70, 0.60, 2400).gain_z() - 10.0).abs() < 1e-9);
        assert_eq!(shift(0.60, 0.60, 600).gain_z(), 0.0);
        // p (1 − p) = 0 → floored at 1/n: SE = sqrt(1/100 / 100) = 0.01.
        assert!((shift(1.0, 1.0 - 1e-12, 100).gain_z() - 1e-10).abs() < 1e-9);
        assert!(shift(0.5, 0.0, 100).gain_z().is_finite());
    }

    /// A pick: one part gone, its neighbour slid 6 px, and every boundary pixel of the new
    /// frame flipped with probability 0.3 (segmenter noise): the camera did not move.
    #[test]
    fn a_pick_with_boundary_noise_is_not_a_camera_move() {
        let before = boxes(&TOTE, 0, 0);
        let mut after_list: Vec<_> = TOTE.iter().copied().filter(|b| b.0 != 3).collect();
        after_list[1].1 += 6;
        after_list[1].3 += 6;
        let mut after = boxes(&after_list, 0, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let clean = after.clone();
        for y in 1..H - 1 {
            for x in 1..W - 1 {
                let p = y * W + x;
                let edge = [p - 1, p + 1, p - W, p + W].iter().any(|&q| clean[q] != clean[p]);
                if edge && rng.random_bool(0.3) {
                    after[p] = if clean[p] == NO_INSTANCE { 9 } else { NO_INSTANCE };
                }
            }
        }
        let s = image_shift(&before, &after, &[3], (W, H), 8).unwrap().unwrap();
        assert_eq!((s.dx_px, s.dy_px), (0, 0), "{s:?}");
        // Without the picked part's edges the rest agrees better.
        let with = image_shift(&before, &after, &[], (W, H), 8).unwrap().unwrap();
        assert!(s.agreement_unshifted > with.agreement_unshifted, "{s:?} {with:?}");
        assert!(s.edge_pixels < with.edge_pixels);
    }

    #[test]
    fn no_edges_no_shift_and_bad_sizes_are_named() {
        let empty = vec![NO_INSTANCE; W * H];
        assert_eq!(image_shift(&empty, &empty, &[], (W, H), 4).unwrap(), None);
        let one = boxes(&TOTE[..1], 0, 0);
        assert_eq!(image_shift(&one, &empty, &[1], (W, H), 4).unwrap(), None, "only removed");
        let err = image_shift(&empty, &empty[1..], &[], (W, H), 4).unwrap_err();
        assert!(err.to_string().contains("masks has"), "{err}");
    }
}
