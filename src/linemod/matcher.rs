//! The LINE-2D detector: prepare an image once (quantize, spread, response maps,
//! linearize), then match many templates coarse to fine (OpenCV `Detector::match`,
//! `matchClass`, `similarity`, `similarityLocal`).

use rayon::prelude::*;

use super::quantize_fast::{quantize_pyramid_into, QuantizeWorkspace};
use super::refine::{cell_offset, refine_level, LOCAL_HALF, PERCENT};
use super::response::{spread, LevelMemory};
use super::simd::Kernel;
use super::simd_match::{for_each_above, sum_rows};
use super::template::{extract_template, Template, TemplateLevel};
use super::{Line2dParams, LinemodError, MAX_FEATURES_PER_LEVEL, MAX_RESPONSE};
use crate::vision::{Image, Roi};

/// OpenCV rounds coarse-level scores by adding this before truncation.
const COARSE_ROUNDING: f32 = 0.5;

/// One detection: template `template_id` with its top-left corner at (x, y) (level-0
/// pixels) and a similarity in [0, 100].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index into the template slice given to the matcher.
    pub template_id: usize,
    /// Column of the template's top-left corner.
    pub x: i32,
    /// Row of the template's top-left corner.
    pub y: i32,
    /// 100 · Σ responses / (4 · features).
    pub similarity: f32,
}

/// An image prepared for matching: the quantized orientations and linearized response
/// memories of every pyramid level. Reuse one across frames with [`Detector::prepare_into`]
/// to keep its buffers (same-size frames then allocate nothing).
#[derive(Debug, Clone, Default)]
pub struct PreparedImage {
    /// Quantized orientations per level (one-hot bytes), finest first.
    pub quantized: Vec<Image<u8>>,
    /// Linear memories per level.
    pub levels: Vec<LevelMemory>,
    spread_tmp: Vec<u8>,
    spread: Vec<u8>,
    /// Pyramid and quantizer buffers of [`Detector::prepare_into`].
    workspace: QuantizeWorkspace,
}

impl PreparedImage {
    /// Level-0 width.
    pub fn width(&self) -> usize {
        self.levels.first().map_or(0, |l| l.width)
    }

    /// Level-0 height.
    pub fn height(&self) -> usize {
        self.levels.first().map_or(0, |l| l.height)
    }

    /// Rebuilds the memories from already quantized levels (used by the occlusion-aware
    /// matcher after removing gradients).
    pub(crate) fn build_from_quantized(
        &mut self,
        quantized: Vec<Image<u8>>,
        t_pyramid: &[usize],
        kernel: Kernel,
    ) {
        self.quantized = quantized;
        self.build_memories(t_pyramid, kernel);
    }

    /// Spreads and linearizes [`Self::quantized`] into [`Self::levels`] (reusing buffers).
    fn build_memories(&mut self, t_pyramid: &[usize], kernel: Kernel) {
        self.levels.resize_with(self.quantized.len(), LevelMemory::default);
        for (l, q) in self.quantized.iter().enumerate() {
            spread(q, t_pyramid[l], &mut self.spread_tmp, &mut self.spread);
            self.levels[l].build(&self.spread, q.width(), q.height(), t_pyramid[l], kernel);
        }
    }
}

/// The LINE-2D detector (OpenCV `getDefaultLINE()` with [`Line2dParams::default`]).
#[derive(Debug, Clone)]
pub struct Detector {
    params: Line2dParams,
    kernel: Kernel,
}

/// Per-thread scratch of the coarse pass (no allocation per template once warm).
struct Scratch {
    /// Coarse-level similarity map.
    acc: Vec<u8>,
    /// Memory offsets of the features being summed.
    starts: Vec<usize>,
}

impl Detector {
    /// A detector with validated parameters.
    ///
    /// # Errors
    /// [`LinemodError::InvalidParams`].
    pub fn new(params: Line2dParams) -> Result<Self, LinemodError> {
        params.validate()?;
        Ok(Detector { params, kernel: Kernel::Auto })
    }

    /// Forces the scalar (or best available) byte kernels; results are identical.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// The byte-kernel choice.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The parameters.
    pub fn params(&self) -> &Line2dParams {
        &self.params
    }

    /// [`extract_template`] with this detector's parameters.
    ///
    /// # Errors
    /// As [`extract_template`].
    pub fn extract_template(
        &self,
        image: &Image<u8>,
        mask: &Image<u8>,
    ) -> Result<Template, LinemodError> {
        extract_template(image, mask, &self.params)
    }

    /// The quantized orientations of every level of `image` (no mask), as OpenCV's
    /// `ColorGradient::process(image).quantize()` after 0, 1, … `pyrDown`s.
    ///
    /// # Errors
    /// [`LinemodError::BadInput`] for an image too small for the pyramid.
    pub fn quantize(&self, image: &Image<u8>) -> Result<Vec<Image<u8>>, LinemodError> {
        let mut out = Vec::new();
        self.quantize_into(image, &mut out, &mut QuantizeWorkspace::default())?;
        Ok(out)
    }

    /// [`Detector::quantize`] into `out`, reusing `ws` (the scene quantizer of
    /// [`super::quantize_fast`], with this detector's kernel choice).
    fn quantize_into(
        &self,
        image: &Image<u8>,
        out: &mut Vec<Image<u8>>,
        ws: &mut QuantizeWorkspace,
    ) -> Result<(), LinemodError> {
        let n = self.params.t_pyramid.len();
        let coarse = 1usize << (n - 1);
        if image.width() / coarse < 3 || image.height() / coarse < 3 {
            return Err(LinemodError::BadInput {
                what: "image",
                detail: format!("{}x{} too small for {n} levels", image.width(), image.height()),
            });
        }
        quantize_pyramid_into(image, self.params.weak_threshold, n, out, ws, self.kernel)
    }

    /// Prepares `image` for matching.
    ///
    /// # Errors
    /// As [`Detector::quantize`].
    pub fn prepare(&self, image: &Image<u8>) -> Result<PreparedImage, LinemodError> {
        let mut p = PreparedImage::default();
        self.prepare_into(image, &mut p)?;
        Ok(p)
    }

    /// Prepares `image` into `prepared`, reusing its buffers.
    ///
    /// # Errors
    /// As [`Detector::quantize`].
    pub fn prepare_into(
        &self,
        image: &Image<u8>,
        prepared: &mut PreparedImage,
    ) -> Result<(), LinemodError> {
        self.quantize_into(image, &mut prepared.quantized, &mut prepared.workspace)?;
        prepared.build_memories(&self.params.t_pyramid, self.kernel);
        Ok(())
    }

    fn check_templates(&self, templates: &[Template]) -> Result<(), LinemodError> {
        let n = self.params.t_pyramid.len();
        for (index, t) in templates.iter().enumerate() {
            if t.levels.len() != n {
                return Err(LinemodError::BadTemplate {
                    index,
                    detail: format!("{} levels, detector has {n}", t.levels.len()),
                });
            }
            for lv in &t.levels {
                if lv.features.is_empty() || lv.features.len() > MAX_FEATURES_PER_LEVEL {
                    return Err(LinemodError::BadTemplate {
                        index,
                        detail: format!("{} features in a level (1..=63)", lv.features.len()),
                    });
                }
                if lv.features.iter().any(|f| f.x < 0 || f.y < 0 || f.label >= 8) {
                    return Err(LinemodError::BadTemplate {
                        index,
                        detail: "negative feature position or label ≥ 8".into(),
                    });
                }
            }
        }
        Ok(())
    }

    /// Matches every template against a prepared image and returns the detections with
    /// similarity ≥ `threshold` (0–100), sorted by similarity (desc) then template id, with
    /// OpenCV's duplicate removal ([`dedupe_matches`]). With `roi`, only detections whose
    /// top-left corner lies inside it are returned (and searched).
    ///
    /// Like OpenCV, coarse positions where the template wraps around the right image edge
    /// are refined too (clamped into the image by the local search).
    ///
    /// # Errors
    /// [`LinemodError::BadTemplate`] for templates that do not fit this detector;
    /// [`LinemodError::BadInput`] for an unprepared image.
    pub fn match_templates(
        &self,
        prepared: &PreparedImage,
        templates: &[Template],
        threshold: f32,
        roi: Option<Roi>,
    ) -> Result<Vec<Match>, LinemodError> {
        self.check_templates(templates)?;
        if prepared.levels.len() != self.params.t_pyramid.len() {
            return Err(LinemodError::BadInput {
                what: "prepared image",
                detail: format!("{} levels", prepared.levels.len()),
            });
        }
        let cells = prepared.levels.last().map_or(0, LevelMemory::cells);
        let mut matches: Vec<Match> = templates
            .par_iter()
            .enumerate()
            .map_init(
                || Scratch {
                    acc: vec![0; cells],
                    starts: Vec::with_capacity(MAX_FEATURES_PER_LEVEL),
                },
                |s, (id, t)| coarse_candidates(prepared, t, id, threshold, roi, self.kernel, s),
            )
            .flatten()
            .collect();
        // Coarse to fine (OpenCV `matchClass`): all templates' candidates level by level.
        for l in (0..prepared.levels.len() - 1).rev() {
            if matches.is_empty() {
                break;
            }
            refine_level(&prepared.levels[l], templates, l, &mut matches, threshold, self.kernel);
        }
        if let Some(roi) = &roi {
            matches.retain(|m| in_roi(roi, m.x, m.y, 0));
        }
        dedupe_matches(&mut matches);
        Ok(matches)
    }
}

/// Sorts by similarity (desc) then template id (asc), and removes consecutive matches with
/// equal (x, y, similarity) as OpenCV's `std::unique` after `std::sort`.
pub fn dedupe_matches(matches: &mut Vec<Match>) {
    matches.sort_by(|a, b| {
        b.similarity.total_cmp(&a.similarity).then(a.template_id.cmp(&b.template_id))
    });
    matches.dedup_by(|b, a| a.x == b.x && a.y == b.y && a.similarity == b.similarity);
}

/// Keeps the best match and drops every later one whose corner lies within `radius_px`
/// (Chebyshev) of a kept one, whatever its template: one hypothesis per place.
pub fn non_max_suppression(matches: &[Match], radius_px: i32) -> Vec<Match> {
    let mut kept: Vec<Match> = Vec::new();
    for m in matches {
        if kept.iter().all(|k| (k.x - m.x).abs() > radius_px || (k.y - m.y).abs() > radius_px) {
            kept.push(*m);
        }
    }
    kept
}

/// Whole-level similarity into `acc` (OpenCV `similarity`); returns the span (W − wf,
/// H − hf) or `None` if the template is larger than the level.
fn similarity_map(
    mem: &LevelMemory,
    lv: &TemplateLevel,
    acc: &mut [u8],
    starts: &mut Vec<usize>,
    kernel: Kernel,
) -> Option<(i32, i32)> {
    let t = mem.t as i32;
    let (w, h) = (mem.mem_w as i32, mem.mem_h as i32);
    let wf = (lv.width - 1) / t + 1;
    let hf = (lv.height - 1) / t + 1;
    let (span_x, span_y) = (w - wf, h - hf);
    if span_x < 0 || span_y < 0 {
        return None;
    }
    let positions = (span_y * w + span_x + 1) as usize;
    starts.clear();
    // Features inside the template box always read inside the memory; a hand-made template
    // with features beyond its width/height is skipped where it would read past the end
    // (`sum_rows` drops such rows).
    starts.extend(
        lv.features.iter().filter_map(|f| mem.index_fast(f.label, f.x as usize, f.y as usize)),
    );
    sum_rows(&mem.data, starts, &mut acc[..positions], kernel);
    Some((span_x, span_y))
}

/// Level-0 margin around a ROI within which a coarse candidate may still refine into it.
fn refine_margin(levels: &[LevelMemory]) -> i32 {
    let mut m = 0;
    for (l, mem) in levels.iter().enumerate() {
        m += ((LOCAL_HALF + 1) * (mem.t as i32)) << l;
    }
    m
}

fn in_roi(roi: &Roi, x: i32, y: i32, margin: i32) -> bool {
    x >= roi.x as i32 - margin
        && y >= roi.y as i32 - margin
        && x < (roi.x + roi.width) as i32 + margin
        && y < (roi.y + roi.height) as i32 + margin
}

/// Candidates of one template at the coarsest level (OpenCV `matchClass` up to the
/// refinement loop): positions whose rounded similarity reaches `threshold`.
fn coarse_candidates(
    prepared: &PreparedImage,
    templ: &Template,
    template_id: usize,
    threshold: f32,
    roi: Option<Roi>,
    kernel: Kernel,
    s: &mut Scratch,
) -> Vec<Match> {
    let nlev = prepared.levels.len();
    let lowest = &prepared.levels[nlev - 1];
    let lv = &templ.levels[nlev - 1];
    let Some((span_x, span_y)) = similarity_map(lowest, lv, &mut s.acc, &mut s.starts, kernel)
    else {
        return Vec::new();
    };
    let nf = lv.features.len() as f32;
    let raw_threshold = (2.0 * nf + (threshold / PERCENT) * (2.0 * nf) + COARSE_ROUNDING) as i32;
    let t = lowest.t as i32;
    let offset = cell_offset(t);
    let w = lowest.mem_w.max(1);
    let margin = refine_margin(&prepared.levels);
    let scale = 1i32 << (nlev - 1);
    let mut candidates = Vec::new();
    // As OpenCV, every accumulated position is a candidate, including the ones where the
    // template wraps around the right edge (c > span_x); the refinement clamps them back
    // into the image. Skipping them would be cleaner but changes the match set.
    let positions = (span_y * w as i32 + span_x + 1) as usize;
    let mut push = |i: usize, raw: u8| {
        let (r, c) = ((i / w) as i32, (i % w) as i32);
        let (x, y) = (c * t + offset, r * t + offset);
        if let Some(roi) = &roi {
            if !in_roi(roi, x * scale, y * scale, margin) {
                return;
            }
        }
        let score = f32::from(raw) * PERCENT / (MAX_RESPONSE as f32 * nf) + COARSE_ROUNDING;
        candidates.push(Match { template_id, x, y, similarity: score });
    };
    let acc = &s.acc[..positions];
    if raw_threshold < 0 {
        acc.iter().enumerate().for_each(|(i, &raw)| push(i, raw));
    } else if raw_threshold < i32::from(u8::MAX) {
        for_each_above(acc, raw_threshold as u8, kernel, push);
    }
    candidates
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(w: usize, h: usize, cx: f64, cy: f64) -> (Image<u8>, Image<u8>) {
        let mut im = Image::<u8>::zeros(w, h, 3).unwrap();
        let mut mask = Image::<u8>::zeros(w, h, 1).unwrap();
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let ell = (dx / 28.0).powi(2) + (dy / 18.0).powi(2) < 1.0;
                let bar = dx > -10.0 && dx < 40.0 && dy > -30.0 && dy < -12.0;
                let inside = ell || bar;
                im.set(
                    x,
                    y,
                    0,
                    if ell {
                        200
                    } else if bar {
                        140
                    } else {
                        30
                    },
                );
                im.set(x, y, 1, if inside { 90 } else { 60 });
                im.set(x, y, 2, if bar { 220 } else { 20 });
                if inside {
                    mask.set(x, y, 0, 255);
                }
            }
        }
        (im, mask)
    }

    #[test]
    fn finds_the_template_where_the_object_moved() {
        let det = Detector::new(Line2dParams::default()).unwrap();
        let (im, mask) = scene(160, 120, 70.0, 60.0);
        let t = det.extract_template(&im, &mask).unwrap();
        let (scene_im, _) = scene(240, 200, 130.0, 110.0);
        let p = det.prepare(&scene_im).unwrap();
        let m = det.match_templates(&p, std::slice::from_ref(&t), 80.0, None).unwrap();
        assert!(!m.is_empty());
        let best = m[0];
        // The object moved by (+60, +50); positions live on the level-0 grid of step T = 5
        // (offset 2), so the error is at most T / 2.
        assert!((best.x - (t.source_x + 60)).abs() <= 2, "{best:?} vs {}", t.source_x + 60);
        assert!((best.y - (t.source_y + 50)).abs() <= 2, "{best:?} vs {}", t.source_y + 50);
        assert_eq!((best.x - 2) % 5, 0);
        assert!(best.similarity > 95.0, "{best:?}");
        // ROI excluding the object: nothing.
        let roi = Roi { x: 0, y: 0, width: 40, height: 40 };
        let none = det.match_templates(&p, std::slice::from_ref(&t), 80.0, Some(roi)).unwrap();
        assert!(none.is_empty());
        // The scalar kernels give identical results.
        let ds = Detector::new(Line2dParams::default()).unwrap().with_kernel(Kernel::Scalar);
        let ps = ds.prepare(&scene_im).unwrap();
        assert_eq!(ps.levels[0].data, p.levels[0].data);
        assert_eq!(ds.match_templates(&ps, &[t], 80.0, None).unwrap(), m);
        // Reusing a prepared image's buffers gives the same memories as a fresh one.
        let mut reused = det.prepare(&im).unwrap();
        det.prepare_into(&scene_im, &mut reused).unwrap();
        assert_eq!(reused.levels[0].data, p.levels[0].data);
        assert_eq!(reused.levels[1].data, p.levels[1].data);
        assert_eq!(reused.quantized, p.quantized);
    }

    #[test]
    fn dedupe_and_nms() {
        let mk = |id, x, s| Match { template_id: id, x, y: 0, similarity: s };
        let mut v = vec![mk(1, 5, 90.0), mk(0, 5, 90.0), mk(2, 9, 95.0), mk(3, 30, 80.0)];
        dedupe_matches(&mut v);
        assert_eq!(v, vec![mk(2, 9, 95.0), mk(0, 5, 90.0), mk(3, 30, 80.0)]);
        assert_eq!(non_max_suppression(&v, 5), vec![mk(2, 9, 95.0), mk(3, 30, 80.0)]);
    }

    #[test]
    fn rejects_mismatched_templates() {
        let det = Detector::new(Line2dParams::default()).unwrap();
        let (im, _) = scene(64, 64, 30.0, 30.0);
        let p = det.prepare(&im).unwrap();
        let t = Template { levels: vec![], source_x: 0, source_y: 0, metadata: None };
        assert!(matches!(
            det.match_templates(&p, &[t], 80.0, None),
            Err(LinemodError::BadTemplate { index: 0, .. })
        ));
        let bad = Line2dParams { num_features: 64, ..Default::default() };
        assert!(Detector::new(bad).is_err());
    }
}
