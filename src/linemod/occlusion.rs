//! Occlusion-aware LINE-2D (paper §III-B-1 Case 2, Fig. 3(b); DESIGN.md §5.1): the spread
//! gradients that come from boundary parts where the instance is *occluded* (by the
//! instance in front, u_ij = 1) do not belong to it, so they are removed before spreading,
//! and template features that fall on them are not scored.
//!
//! Given a binary "occluded boundary" mask (e.g. O_s(i, j) from
//! [`crate::vision::instance_boundaries`] for each j occluding i), the quantized gradients
//! under the mask dilated by T (per level) are zeroed inside an ROI (instance bbox +
//! margin), the ROI's memories are rebuilt, templates are matched there, and each
//! detection's level-0 score is renormalized over its *visible* features (those not under
//! the dilated mask): R_lm = 100 · Σ_visible response / (4 · n_visible).

use super::matcher::{dedupe_matches, Detector, Match, PreparedImage};
use super::template::Template;
use super::{LinemodError, MAX_RESPONSE};
use crate::vision::{dilate, Image, Roi, StructuringElement};

/// Parameters of [`Detector::match_occlusion_aware`].
#[derive(Debug, Clone, PartialEq)]
pub struct OcclusionParams {
    /// Hypotheses returned (paper: top 50).
    pub top_k: usize,
    /// Margin added around the ROI before cropping, level-0 pixels: room for the object's
    /// displacement and for OpenCV's refinement, which keeps 8 cells (8·T₀ = 40 px) between
    /// a placement and the crop edge.
    pub roi_margin_px: usize,
    /// Dilate the occluded-boundary mask by T pixels at each level (the blur and the
    /// spreading move gradients up to T pixels from the true edge); `false` uses it as is.
    pub dilate_by_t: bool,
    /// Threshold (0–100, all features counted) of the coarse-to-fine search that proposes
    /// the hypotheses before visible-feature rescoring. As in OpenCV, the coarse level
    /// keeps raw scores above 2·nf·(1 + threshold/100), so 0 already means "better than a
    /// random image" (half the maximum response).
    pub search_threshold: f32,
    /// Hypotheses with fewer visible features than this fraction of the template's are
    /// dropped (too little evidence).
    pub min_visible_fraction: f32,
}

impl Default for OcclusionParams {
    fn default() -> Self {
        OcclusionParams {
            top_k: 50,
            roi_margin_px: 48,
            dilate_by_t: true,
            search_threshold: 0.0,
            min_visible_fraction: 0.5,
        }
    }
}

/// An occlusion-aware hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcclusionMatch {
    /// The detection; `similarity` is the visible-feature score R_lm in [0, 100].
    pub detection: Match,
    /// Score of the same placement with all features counted (after gradient removal).
    pub full_similarity: f32,
    /// Level-0 features not under the dilated occluded-boundary mask.
    pub visible_features: usize,
    /// Level-0 features of the template.
    pub total_features: usize,
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn lcm(a: usize, b: usize) -> usize {
    a / gcd(a, b) * b
}

/// Any-pixel downsampling of a binary mask by 2ˡ (thin boundaries survive, unlike nearest).
fn max_pool(
    mask: &Image<u8>,
    factor: usize,
    w: usize,
    h: usize,
) -> Result<Image<u8>, LinemodError> {
    let mut out = Image::<u8>::zeros(w, h, 1)?;
    for y in 0..h {
        for x in 0..w {
            let mut v = 0u8;
            for yy in y * factor..((y + 1) * factor).min(mask.height()) {
                for xx in x * factor..((x + 1) * factor).min(mask.width()) {
                    v = v.max(mask.data()[yy * mask.width() + xx]);
                }
            }
            out.set(x, y, 0, v);
        }
    }
    Ok(out)
}

impl Detector {
    /// Top-K occlusion-aware hypotheses of `templates` for an instance occupying `roi`
    /// (its bounding box, level-0 pixels): templates are placed anywhere inside `roi` grown
    /// by [`OcclusionParams::roi_margin_px`] (module docs).
    /// `occluded_boundary` is a one-channel level-0 mask (nonzero = occluded boundary
    /// pixel) of the prepared image's size. Results are sorted by visible score (desc).
    ///
    /// # Errors
    /// [`LinemodError::BadInput`] for a mask of the wrong size or an empty ROI,
    /// [`LinemodError::InvalidParams`] for bad `params`, and as
    /// [`Detector::match_templates`].
    pub fn match_occlusion_aware(
        &self,
        prepared: &PreparedImage,
        templates: &[Template],
        occluded_boundary: &Image<u8>,
        roi: Roi,
        threshold: f32,
        params: &OcclusionParams,
    ) -> Result<Vec<OcclusionMatch>, LinemodError> {
        let (w0, h0) = (prepared.width(), prepared.height());
        if occluded_boundary.width() != w0
            || occluded_boundary.height() != h0
            || occluded_boundary.channels() != 1
        {
            return Err(LinemodError::BadInput {
                what: "occluded_boundary",
                detail: format!(
                    "{}x{}x{} for a {w0}x{h0} image",
                    occluded_boundary.width(),
                    occluded_boundary.height(),
                    occluded_boundary.channels()
                ),
            });
        }
        if !(0.0..=1.0).contains(&params.min_visible_fraction) {
            return Err(LinemodError::InvalidParams {
                field: "min_visible_fraction",
                value: params.min_visible_fraction.to_string(),
            });
        }
        let nlev = prepared.levels.len();
        // Align the crop to every level's cell grid (T_l · 2ˡ level-0 pixels) so placements
        // land on the same grid as a whole-image match.
        let align =
            self.params().t_pyramid.iter().enumerate().fold(1usize, |a, (l, &t)| lcm(a, t << l));
        let grown = roi.expanded_clipped(params.roi_margin_px, w0, h0);
        let x0 = grown.x / align * align;
        let y0 = grown.y / align * align;
        let (x1, y1) = (grown.x + grown.width, grown.y + grown.height);
        let coarse = 1usize << nlev.saturating_sub(1);
        if x1 < x0 + 3 * coarse || y1 < y0 + 3 * coarse {
            return Err(LinemodError::BadInput {
                what: "roi",
                detail: format!("{roi:?} is empty"),
            });
        }
        let mut levels = Vec::with_capacity(nlev);
        let mut visible_mask = None;
        for (l, q) in prepared.quantized.iter().enumerate() {
            let f = 1usize << l;
            let cx = x0 >> l;
            let cy = y0 >> l;
            let cw = ((x1 + f - 1) >> l).min(q.width()).saturating_sub(cx);
            let ch = ((y1 + f - 1) >> l).min(q.height()).saturating_sub(cy);
            let mut qc = q.crop(Roi { x: cx, y: cy, width: cw, height: ch })?;
            let m0 = occluded_boundary.crop(Roi {
                x: x0,
                y: y0,
                width: (cw << l).min(w0 - x0),
                height: (ch << l).min(h0 - y0),
            })?;
            let mut m = max_pool(&m0, f, cw, ch)?;
            if params.dilate_by_t {
                let r = self.params().t_pyramid[l];
                m = dilate(&m, &StructuringElement::rect(2 * r + 1, 2 * r + 1)?, 1);
            }
            for (qv, &mv) in qc.data_mut().iter_mut().zip(m.data()) {
                if mv != 0 {
                    *qv = 0;
                }
            }
            if l == 0 {
                visible_mask = Some(m);
            }
            levels.push(qc);
        }
        let mut sub = PreparedImage::default();
        sub.build_from_quantized(levels, &self.params().t_pyramid, self.kernel());
        // The crop is the search region: placements with the whole template inside it.
        let proposals = self.match_templates(&sub, templates, params.search_threshold, None)?;
        let (Some(mem), Some(occ)) = (sub.levels.first(), visible_mask) else {
            return Ok(Vec::new());
        };
        // A match reports its cell corner plus OpenCV's cell offset; score the corner, which
        // is the placement the local search evaluated.
        let t0 = mem.t as i32;
        let corner = t0 / 2 + (t0 % 2 - 1);
        let mut out: Vec<OcclusionMatch> = Vec::new();
        for m in proposals {
            let lv = &templates[m.template_id].levels[0];
            let (mut raw, mut visible) = (0u32, 0usize);
            for f in &lv.features {
                let (x, y) = (m.x - corner + f.x, m.y - corner + f.y);
                // `None` outside the level (negative coordinates wrap to huge ones).
                let index = mem.index_fast(f.label, x as usize, y as usize);
                if index.is_some() && occ.data()[y as usize * occ.width() + x as usize] != 0 {
                    continue;
                }
                visible += 1;
                if let Some(i) = index {
                    raw += u32::from(mem.data[i]);
                }
            }
            let total = lv.features.len();
            if visible == 0 || (visible as f32) < params.min_visible_fraction * total as f32 {
                continue;
            }
            let similarity = 100.0 * raw as f32 / (MAX_RESPONSE as f32 * visible as f32);
            if similarity < threshold {
                continue;
            }
            out.push(OcclusionMatch {
                detection: Match {
                    template_id: m.template_id,
                    x: m.x + x0 as i32,
                    y: m.y + y0 as i32,
                    similarity,
                },
                full_similarity: m.similarity,
                visible_features: visible,
                total_features: total,
            });
        }
        // Same ordering and duplicate rule as the plain matcher, applied to R_lm.
        let mut dets: Vec<Match> = out.iter().map(|o| o.detection).collect();
        dedupe_matches(&mut dets);
        let mut ranked: Vec<OcclusionMatch> = Vec::with_capacity(dets.len().min(params.top_k));
        for d in dets.into_iter().take(params.top_k) {
            if let Some(o) = out.iter().find(|o| o.detection == d) {
                ranked.push(*o);
            }
        }
        Ok(ranked)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_pool_keeps_thin_lines_and_grid_alignment() {
        let mut m = Image::<u8>::zeros(8, 6, 1).unwrap();
        for y in 0..6 {
            m.set(3, y, 0, 255); // a one-pixel vertical line at an odd column
        }
        let p = max_pool(&m, 2, 4, 3).unwrap();
        assert!((0..3).all(|y| p.get(1, y, 0) == Some(255)));
        assert_eq!(p.data().iter().filter(|&&v| v > 0).count(), 3);
        assert_eq!(lcm(5, 16), 80);
        assert_eq!(lcm(4, 16), 16);
    }
}
