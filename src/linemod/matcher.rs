//! The LINE-2D detector: prepare an image once (quantize, spread, response maps,
//! linearize), then match many templates coarse to fine (OpenCV `Detector::match`,
//! `matchClass`, `similarity`, `similarityLocal`).

use rayon::prelude::*;

use super::quantize_fast::{quantize_pyramid_into, QuantizeWorkspace};
use super::response::{spread, LevelMemory, LOCAL_SEARCH_CELLS};
use super::simd::Kernel;
use super::simd_match::{
    argmax_first, extract_window, for_each_above, local_sum, sum_rows, window_sum, LOCAL_BYTES,
};
use super::template::{extract_template, Template, TemplateLevel};
use super::{Line2dParams, LinemodError, MAX_FEATURES_PER_LEVEL, MAX_RESPONSE};
use crate::vision::{Image, Roi};

/// Half the local search window, in cells (OpenCV's `-8` offsets).
const LOCAL_HALF: i32 = (LOCAL_SEARCH_CELLS / 2) as i32;
/// Largest side, in cells, of the union of overlapping local-search windows that are
/// summed together (neighbouring coarse candidates of one template overlap by ~13/16).
const UNION_MAX_CELLS: i32 = 48;
/// Similarity is reported in percent.
const PERCENT: f32 = 100.0;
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

/// Per-thread scratch of the matcher (no allocation per template once warm).
struct Scratch {
    /// Coarse-level similarity map.
    acc: Vec<u8>,
    /// Local-search similarity.
    local: [u8; LOCAL_BYTES],
    /// Memory offsets of the features being summed.
    starts: Vec<usize>,
    /// Per feature of the level being refined: its position and its memory offset.
    bases: Vec<FeatureBase>,
    /// Candidates of the template being matched.
    candidates: Vec<Match>,
    /// Their clamped refinement centres at the level being refined.
    windows: Vec<(i32, i32)>,
    /// Union of overlapping local-search windows.
    union: Vec<u8>,
}

/// A feature's position at its level and [`LevelMemory::index`] of it.
#[derive(Debug, Clone, Copy)]
struct FeatureBase {
    x: i32,
    y: i32,
    offset: usize,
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
                    local: [0; LOCAL_BYTES],
                    starts: Vec::with_capacity(MAX_FEATURES_PER_LEVEL),
                    bases: Vec::with_capacity(MAX_FEATURES_PER_LEVEL),
                    candidates: Vec::new(),
                    windows: Vec::new(),
                    union: Vec::new(),
                },
                |s, (id, t)| match_one(prepared, t, id, threshold, roi, self.kernel, s),
            )
            .flatten()
            .collect();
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

/// Offset from a cell's corner to the pixel a coarse position reports (OpenCV
/// `T / 2 + (T % 2 − 1)`).
fn cell_offset(t: i32) -> i32 {
    t / 2 + (t % 2 - 1)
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
        lv.features
            .iter()
            .filter(|f| (f.x as usize) < mem.width && (f.y as usize) < mem.height)
            .map(|f| mem.index(f.label, f.x as usize, f.y as usize)),
    );
    sum_rows(&mem.data, starts, &mut acc[..positions], kernel);
    Some((span_x, span_y))
}

/// [`FeatureBase`]s of a level's features.
fn feature_bases(mem: &LevelMemory, lv: &TemplateLevel, bases: &mut Vec<FeatureBase>) {
    bases.clear();
    bases.extend(lv.features.iter().map(|f| FeatureBase {
        x: f.x,
        y: f.y,
        offset: mem.index(f.label, f.x as usize, f.y as usize),
    }));
}

/// 16 × 16 local similarity around `(cx, cy)` (OpenCV `similarityLocal`). The window's
/// corner is a whole number of cells (kx, ky) from each feature's own position, so a
/// feature's memory offset moves by ky·W + kx: no per-candidate divisions.
fn similarity_local(
    mem: &LevelMemory,
    bases: &[FeatureBase],
    (cx, cy): (i32, i32),
    starts: &mut Vec<usize>,
    dst: &mut [u8; LOCAL_BYTES],
    kernel: Kernel,
) {
    let t = mem.t as i32;
    let (kx, ky) = (cx / t - LOCAL_HALF, cy / t - LOCAL_HALF);
    let (ox, oy) = (kx * t, ky * t);
    let shift = ky as isize * mem.mem_w as isize + kx as isize;
    starts.clear();
    for f in bases {
        let (x, y) = (f.x + ox, f.y + oy);
        if x < 0 || y < 0 || x as usize >= mem.width || y as usize >= mem.height {
            continue;
        }
        // x, y ≥ 0 inside the level: the offset of (x, y) is ≥ 0 and equals this sum.
        starts.push((f.offset as isize + shift) as usize);
    }
    local_sum(&mem.data, starts, mem.mem_w, dst, kernel);
}

/// How a refined candidate is written back from its 16 × 16 local similarity.
struct Finish {
    t: i32,
    offset: i32,
    nf: f32,
    kernel: Kernel,
}

impl Finish {
    /// Best cell of the window (first maximum, OpenCV's strict `>` scan) → position and score.
    fn apply(&self, m: &mut Match, (x, y): (i32, i32), local: &[u8; LOCAL_BYTES]) {
        let (best, best_r, best_c) = match argmax_first(local, self.kernel) {
            Some((i, v)) => (v, (i / LOCAL_SEARCH_CELLS) as i32, (i % LOCAL_SEARCH_CELLS) as i32),
            None => (0, -1, -1),
        };
        let t = self.t;
        m.x = (x / t - LOCAL_HALF + best_c) * t + self.offset;
        m.y = (y / t - LOCAL_HALF + best_r) * t + self.offset;
        m.similarity = f32::from(best) * PERCENT / (MAX_RESPONSE as f32 * self.nf);
    }
}

/// Top-left cell of the local-search window around `(x, y)`.
fn window_cell((x, y): (i32, i32), t: i32) -> (i32, i32) {
    (x / t - LOCAL_HALF, y / t - LOCAL_HALF)
}

/// How many leading windows fit together in a [`UNION_MAX_CELLS`]-sided box.
fn union_run(windows: &[(i32, i32)], t: i32) -> usize {
    let Some(&first) = windows.first() else { return 0 };
    let (kx, ky) = window_cell(first, t);
    let (mut x0, mut x1, mut y0, mut y1) = (kx, kx, ky, ky);
    let side = LOCAL_SEARCH_CELLS as i32;
    for (n, &w) in windows.iter().enumerate().skip(1) {
        let (kx, ky) = window_cell(w, t);
        let (a0, a1, b0, b1) = (x0.min(kx), x1.max(kx), y0.min(ky), y1.max(ky));
        if a1 - a0 + side > UNION_MAX_CELLS || b1 - b0 + side > UNION_MAX_CELLS {
            return n;
        }
        (x0, x1, y0, y1) = (a0, a1, b0, b1);
    }
    windows.len()
}

/// Refines candidates whose windows share one union box: every feature is summed over the
/// box once and each candidate takes its own 16 × 16 part. Returns `false` (nothing
/// changed) when some feature leaves the level for some window or the box leaves the
/// memory; the caller then refines them one by one.
fn refine_union(
    mem: &LevelMemory,
    bases: &[FeatureBase],
    windows: &[(i32, i32)],
    cands: &mut [Match],
    (starts, union, local): (&mut Vec<usize>, &mut Vec<u8>, &mut [u8; LOCAL_BYTES]),
    finish: &Finish,
) -> bool {
    let t = finish.t;
    let (mut x0, mut x1, mut y0, mut y1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for &w in windows {
        let (kx, ky) = window_cell(w, t);
        (x0, x1, y0, y1) = (x0.min(kx), x1.max(kx), y0.min(ky), y1.max(ky));
    }
    let (w, h) = (mem.width as i32, mem.height as i32);
    // A feature inside the level at the box's extreme corners is inside for every window.
    if bases
        .iter()
        .any(|f| f.x + x0 * t < 0 || f.y + y0 * t < 0 || f.x + x1 * t >= w || f.y + y1 * t >= h)
    {
        return false;
    }
    let side = LOCAL_SEARCH_CELLS;
    let rows = (y1 - y0) as usize + side;
    let chunks = ((x1 - x0) as usize + side).div_ceil(side);
    let shift = y0 as isize * mem.mem_w as isize + x0 as isize;
    starts.clear();
    starts.extend(bases.iter().map(|f| (f.offset as isize + shift) as usize));
    union.resize(rows * chunks * side, 0);
    if !window_sum(&mem.data, starts, (mem.mem_w, rows, chunks), union, finish.kernel) {
        return false;
    }
    for (m, &win) in cands.iter_mut().zip(windows) {
        let (kx, ky) = window_cell(win, t);
        // Inside the box by construction of (x0, y0, rows, chunks).
        if extract_window(union, chunks * side, ((kx - x0) as usize, (ky - y0) as usize), local) {
            finish.apply(m, win, local);
        }
    }
    true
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

fn match_one(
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
    let candidates = &mut s.candidates;
    candidates.clear();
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
    for l in (0..nlev - 1).rev() {
        if candidates.is_empty() {
            break;
        }
        let mem = &prepared.levels[l];
        let lv = &templ.levels[l];
        feature_bases(mem, lv, &mut s.bases);
        let t = mem.t as i32;
        let border = LOCAL_HALF * t;
        let offset = cell_offset(t);
        let max_x = mem.width as i32 - lv.width - border;
        let max_y = mem.height as i32 - lv.height - border;
        let nf = lv.features.len() as f32;
        s.windows.clear();
        s.windows.extend(
            candidates.iter().map(|m| {
                ((m.x * 2 + 1).max(border).min(max_x), (m.y * 2 + 1).max(border).min(max_y))
            }),
        );
        let finish = Finish { t, offset, nf, kernel };
        let mut i = 0;
        while i < candidates.len() {
            // The scalar reference refines one candidate at a time; the fast path sums runs
            // of overlapping windows once (same bytes per window, so the same matches).
            let j =
                if kernel == Kernel::Scalar { i + 1 } else { i + union_run(&s.windows[i..], t) };
            let united = j - i > 1
                && refine_union(
                    mem,
                    &s.bases,
                    &s.windows[i..j],
                    &mut candidates[i..j],
                    (&mut s.starts, &mut s.union, &mut s.local),
                    &finish,
                );
            if !united {
                for (m, &w) in candidates[i..j].iter_mut().zip(&s.windows[i..j]) {
                    similarity_local(mem, &s.bases, w, &mut s.starts, &mut s.local, kernel);
                    finish.apply(m, w, &s.local);
                }
            }
            i = j;
        }
        candidates.retain(|m| m.similarity >= threshold);
    }
    if let Some(roi) = &roi {
        candidates.retain(|m| in_roi(roi, m.x, m.y, 0));
    }
    std::mem::take(candidates)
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
