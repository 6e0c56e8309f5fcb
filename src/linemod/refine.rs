//! Coarse-to-fine refinement of LINE-2D candidates (OpenCV `matchClass`'s loop over finer
//! pyramid levels with `similarityLocal`): each candidate of a coarser level is searched
//! in a 16 × 16-cell window of the next finer level and keeps its best cell.
//!
//! Unlike OpenCV, which refines template by template, the candidates of all templates are
//! refined together in spatial order (tiles of [`TILE_CELLS`] cells): the windows of one
//! tile read the same rows of the level's response memories, which then stay in cache
//! instead of being fetched again for every template. Each candidate's result does not
//! depend on the order, so the matches are those of the per-template order.

use rayon::prelude::*;

use super::response::{LevelMemory, LOCAL_SEARCH_CELLS};
use super::simd::Kernel;
use super::simd_match::{argmax_first, extract_window, local_sum, window_sum, LOCAL_BYTES};
use super::template::{Template, TemplateLevel};
use super::{Match, MAX_FEATURES_PER_LEVEL, MAX_RESPONSE};

/// Half the local search window, in cells (OpenCV's `-8` offsets).
pub(crate) const LOCAL_HALF: i32 = (LOCAL_SEARCH_CELLS / 2) as i32;
/// Largest side, in cells, of the union of overlapping local-search windows that are
/// summed together (neighbouring coarse candidates of one template overlap by ~13/16).
const UNION_MAX_CELLS: i32 = 48;
/// Side, in cells of the level being refined, of the tiles that order the candidates: the
/// memory rows the windows of one tile read (8 orientations × T² memories × about
/// 16 + tile + template rows) fit in a core's L2 cache.
const TILE_CELLS: i32 = 16;
/// Candidates refined per parallel task.
const TASK_CANDIDATES: usize = 256;
/// Similarity is reported in percent.
pub(crate) const PERCENT: f32 = 100.0;

/// Offset from a cell's corner to the pixel a position reports (OpenCV
/// `T / 2 + (T % 2 − 1)`).
pub(crate) fn cell_offset(t: i32) -> i32 {
    t / 2 + (t % 2 - 1)
}

/// A feature's position at its level and [`LevelMemory::index`] of it.
#[derive(Debug, Clone, Copy)]
struct FeatureBase {
    x: i32,
    y: i32,
    offset: usize,
}

/// Per-task scratch (no allocation per candidate once warm).
struct Scratch {
    /// Local-search similarity.
    local: [u8; LOCAL_BYTES],
    /// Memory offsets of the features being summed.
    starts: Vec<usize>,
    /// Per feature of the template being refined: its position and its memory offset.
    bases: Vec<FeatureBase>,
    /// Union of overlapping local-search windows.
    union: Vec<u8>,
}

impl Scratch {
    fn new() -> Self {
        Scratch {
            local: [0; LOCAL_BYTES],
            starts: Vec::with_capacity(MAX_FEATURES_PER_LEVEL),
            bases: Vec::with_capacity(MAX_FEATURES_PER_LEVEL),
            union: Vec::new(),
        }
    }
}

/// One candidate being refined: its match (updated in place), its clamped window centre
/// at the level, and its index in the candidate list.
#[derive(Debug, Clone, Copy)]
struct Work {
    m: Match,
    centre: (i32, i32),
    index: usize,
}

/// Refines `candidates` (level-`level + 1` positions) at pyramid level `level` and keeps
/// those with similarity ≥ `threshold`, in their original order.
///
/// The candidates of each template are first grouped into runs whose windows share one
/// union box (in the coarse raster order, as a per-template refinement would); the runs
/// of all templates are then refined in the order of the tile holding their box.
pub(crate) fn refine_level(
    mem: &LevelMemory,
    templates: &[Template],
    level: usize,
    candidates: &mut Vec<Match>,
    threshold: f32,
    kernel: Kernel,
) {
    let t = mem.t as i32;
    let border = LOCAL_HALF * t;
    let work: Vec<Work> = candidates
        .iter()
        .enumerate()
        .map(|(index, m)| {
            let lv = &templates[m.template_id].levels[level];
            let max_x = mem.width as i32 - lv.width - border;
            let max_y = mem.height as i32 - lv.height - border;
            let centre =
                ((m.x * 2 + 1).max(border).min(max_x), (m.y * 2 + 1).max(border).min(max_y));
            Work { m: *m, centre, index }
        })
        .collect();
    // Runs: (tile of the box corner, template, first item, end).
    let mut runs: Vec<((i32, i32), usize, usize, usize)> = Vec::new();
    let mut i = 0;
    while i < work.len() {
        let id = work[i].m.template_id;
        let same = work[i..].iter().take_while(|w| w.m.template_id == id).count();
        let j = if kernel == Kernel::Scalar { i + 1 } else { i + union_run(&work[i..i + same], t) };
        let (mut kx, mut ky) = (i32::MAX, i32::MAX);
        for w in &work[i..j] {
            let (x, y) = window_cell(w.centre, t);
            (kx, ky) = (kx.min(x), ky.min(y));
        }
        runs.push(((ky.div_euclid(TILE_CELLS), kx.div_euclid(TILE_CELLS)), id, i, j));
        i = j;
    }
    runs.sort_unstable();
    // The runs' items in refinement order, cut into tasks of whole runs.
    let mut ordered: Vec<Work> = Vec::with_capacity(work.len());
    let mut task_ends = Vec::new();
    for &(_, _, a, b) in &runs {
        ordered.extend_from_slice(&work[a..b]);
        if ordered.len() - task_ends.last().copied().unwrap_or(0) >= TASK_CANDIDATES {
            task_ends.push(ordered.len());
        }
    }
    if task_ends.last() != Some(&ordered.len()) {
        task_ends.push(ordered.len());
    }
    let mut tasks: Vec<&mut [Work]> = Vec::with_capacity(task_ends.len());
    let (mut rest, mut at) = (ordered.as_mut_slice(), 0);
    for &end in &task_ends {
        let (task, tail) = rest.split_at_mut(end - at);
        tasks.push(task);
        (rest, at) = (tail, end);
    }
    let offset = cell_offset(t);
    tasks.into_par_iter().for_each_init(Scratch::new, |s, task| {
        let mut i = 0;
        while i < task.len() {
            let id = task[i].m.template_id;
            let end = i + task[i..].iter().take_while(|w| w.m.template_id == id).count();
            let lv = &templates[id].levels[level];
            feature_bases(mem, lv, &mut s.bases);
            let finish = Finish { t, offset, nf: lv.features.len() as f32, kernel };
            refine_run(mem, &mut task[i..end], &finish, s);
            i = end;
        }
    });
    for w in &ordered {
        candidates[w.index] = w.m;
    }
    candidates.retain(|m| m.similarity >= threshold);
}

/// Refines one template's candidates; overlapping windows are summed together.
fn refine_run(mem: &LevelMemory, run: &mut [Work], finish: &Finish, s: &mut Scratch) {
    let mut i = 0;
    while i < run.len() {
        // The scalar reference refines one candidate at a time; the fast path sums runs of
        // overlapping windows once (same bytes per window, so the same matches).
        let j = if finish.kernel == Kernel::Scalar {
            i + 1
        } else {
            i + union_run(&run[i..], finish.t)
        };
        let united = j - i > 1
            && refine_union(
                mem,
                &s.bases,
                &mut run[i..j],
                (&mut s.starts, &mut s.union, &mut s.local),
                finish,
            );
        if !united {
            for w in &mut run[i..j] {
                similarity_local(
                    mem,
                    &s.bases,
                    w.centre,
                    &mut s.starts,
                    &mut s.local,
                    finish.kernel,
                );
                finish.apply(&mut w.m, w.centre, &s.local);
            }
        }
        i = j;
    }
}

/// [`FeatureBase`]s of a level's features.
fn feature_bases(mem: &LevelMemory, lv: &TemplateLevel, bases: &mut Vec<FeatureBase>) {
    bases.clear();
    bases.extend(lv.features.iter().map(|f| {
        let (x, y) = (f.x as usize, f.y as usize);
        // Features beyond the level (hand-made templates) keep the formula's offset; the
        // window code only reads them where they land inside the level.
        let offset = mem.index_fast(f.label, x, y).unwrap_or_else(|| mem.index(f.label, x, y));
        FeatureBase { x: f.x, y: f.y, offset }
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

/// How many leading windows to sum together: they fit in a [`UNION_MAX_CELLS`]-sided box,
/// and the box has no more 16-cell row chunks per feature than the windows one by one.
fn union_run(windows: &[Work], t: i32) -> usize {
    let Some(first) = windows.first() else { return 0 };
    let (kx, ky) = window_cell(first.centre, t);
    let (mut x0, mut x1, mut y0, mut y1) = (kx, kx, ky, ky);
    let side = LOCAL_SEARCH_CELLS as i32;
    for (n, w) in windows.iter().enumerate().skip(1) {
        let (kx, ky) = window_cell(w.centre, t);
        let (a0, a1, b0, b1) = (x0.min(kx), x1.max(kx), y0.min(ky), y1.max(ky));
        let (cols, rows) = (a1 - a0 + side, b1 - b0 + side);
        let box_loads = rows * ((cols + side - 1) / side);
        if cols > UNION_MAX_CELLS || rows > UNION_MAX_CELLS || box_loads > (n as i32 + 1) * side {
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
    windows: &mut [Work],
    (starts, union, local): (&mut Vec<usize>, &mut Vec<u8>, &mut [u8; LOCAL_BYTES]),
    finish: &Finish,
) -> bool {
    let t = finish.t;
    let (mut x0, mut x1, mut y0, mut y1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for w in windows.iter() {
        let (kx, ky) = window_cell(w.centre, t);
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
    for w in windows.iter_mut() {
        let (kx, ky) = window_cell(w.centre, t);
        // Inside the box by construction of (x0, y0, rows, chunks).
        if extract_window(union, chunks * side, ((kx - x0) as usize, (ky - y0) as usize), local) {
            finish.apply(&mut w.m, w.centre, local);
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linemod::template::Feature;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A level-0 memory from a random spread image, random 2-level templates and random
    /// coarse candidates (clustered, so that windows overlap, some near the borders).
    fn setup(seed: u64) -> (LevelMemory, Vec<Template>, Vec<Match>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h, t) = (300usize, 220usize, 5usize);
        let spread: Vec<u8> = (0..w * h).map(|_| rng.random()).collect();
        let mut mem = LevelMemory::default();
        mem.build(&spread, w, h, t, Kernel::Auto);
        let templates: Vec<Template> = (0..12)
            .map(|_| {
                let (tw, th) = (rng.random_range(10..60), rng.random_range(10..60));
                let features = (0..rng.random_range(1..=MAX_FEATURES_PER_LEVEL))
                    .map(|_| Feature {
                        x: rng.random_range(0..tw),
                        y: rng.random_range(0..th),
                        label: rng.random_range(0..8),
                    })
                    .collect();
                let fine = TemplateLevel { features, width: tw, height: th };
                let coarse = TemplateLevel { features: vec![], width: tw / 2, height: th / 2 };
                Template { levels: vec![fine, coarse], source_x: 0, source_y: 0, metadata: None }
            })
            .collect();
        let mut candidates = Vec::new();
        for (template_id, _) in templates.iter().enumerate() {
            for _ in 0..rng.random_range(0..40) {
                let (x, y) = if rng.random_bool(0.7) {
                    (rng.random_range(30..50), rng.random_range(20..40))
                } else {
                    (rng.random_range(-5..160), rng.random_range(-5..120))
                };
                candidates.push(Match { template_id, x, y, similarity: 0.0 });
            }
        }
        (mem, templates, candidates)
    }

    /// The per-template, one-window-at-a-time refinement the fast path must reproduce.
    fn reference(mem: &LevelMemory, templates: &[Template], cands: &[Match]) -> Vec<Match> {
        let t = mem.t as i32;
        let border = LOCAL_HALF * t;
        let mut out = Vec::new();
        let (mut bases, mut starts, mut local) = (Vec::new(), Vec::new(), [0u8; LOCAL_BYTES]);
        for m in cands {
            let lv = &templates[m.template_id].levels[0];
            feature_bases(mem, lv, &mut bases);
            let max_x = mem.width as i32 - lv.width - border;
            let max_y = mem.height as i32 - lv.height - border;
            let c = ((m.x * 2 + 1).max(border).min(max_x), (m.y * 2 + 1).max(border).min(max_y));
            similarity_local(mem, &bases, c, &mut starts, &mut local, Kernel::Scalar);
            let mut r = *m;
            let finish = Finish {
                t,
                offset: cell_offset(t),
                nf: lv.features.len() as f32,
                kernel: Kernel::Scalar,
            };
            finish.apply(&mut r, c, &local);
            out.push(r);
        }
        out
    }

    #[test]
    fn spatial_order_and_unions_give_the_per_template_results() {
        for seed in 0..4 {
            let (mem, templates, cands) = setup(seed);
            let expect = reference(&mem, &templates, &cands);
            for kernel in [Kernel::Auto, Kernel::Scalar] {
                for threshold in [0.0, 50.0] {
                    let mut got = cands.clone();
                    refine_level(&mem, &templates, 0, &mut got, threshold, kernel);
                    let kept: Vec<Match> =
                        expect.iter().copied().filter(|m| m.similarity >= threshold).collect();
                    assert_eq!(got, kept, "seed {seed} {kernel:?} threshold {threshold}");
                }
            }
        }
    }

    #[test]
    fn union_runs_only_merge_when_cheaper() {
        let at = |x, y| Work {
            m: Match { template_id: 0, x: 0, y: 0, similarity: 0.0 },
            centre: (x, y),
            index: 0,
        };
        let t = 5;
        // Two windows one cell apart in a row: a 17 × 16 box (2 chunks × 16 rows ≤ 2 × 16);
        // one apart diagonally would need 2 × 17 > 32 chunk rows.
        assert_eq!(union_run(&[at(100, 100), at(105, 100)], t), 2);
        assert_eq!(union_run(&[at(100, 100), at(105, 105)], t), 1);
        // Many windows in one box are cheaper together.
        let many: Vec<Work> = (0..9).map(|k| at(100 + 5 * (k % 3), 100 + 5 * (k / 3))).collect();
        assert_eq!(union_run(&many, t), 9);
        // Two windows 20 cells apart: the box would cost 3 chunks × 36 rows > 32.
        assert_eq!(union_run(&[at(100, 100), at(200, 200)], t), 1);
        assert_eq!(union_run(&[], t), 0);
    }
}
