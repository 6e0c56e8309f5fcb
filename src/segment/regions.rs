//! Region bookkeeping of the classical segmenter: connected components of the seed pixels,
//! breadth-first growth of labelled regions into unlabelled pixels, and the final filter and
//! relabelling to consecutive instance ids.

use std::collections::VecDeque;

use super::{SegmentError, SegmentInstance};
use crate::geometry::{InstanceId, NO_INSTANCE};
use crate::vision::{connected_components, Connectivity, Image};

/// Label of a pixel in no region (labels are 1-based while regions are built).
pub(super) const UNLABELLED: u32 = 0;

/// 4-connected components of `seed`, with those under `min_px` pixels dropped (unlabelled).
pub(super) fn seed_regions(
    seed: &[bool],
    w: usize,
    h: usize,
    min_px: usize,
) -> Result<Vec<u32>, SegmentError> {
    let img = Image::from_vec(w, h, 1, seed.iter().map(|&s| u8::from(s)).collect())?;
    let cc = connected_components(&img, Connectivity::Four)?;
    let mut labels = cc.labels.into_vec();
    for l in &mut labels {
        if *l != UNLABELLED && cc.areas[*l as usize - 1] < min_px {
            *l = UNLABELLED;
        }
    }
    Ok(labels)
}

/// Grows the labelled regions breadth-first (4-neighbours, raster order of the sources: the
/// result is deterministic) into unlabelled pixels `to` reached from a labelled `from` with
/// `enter(from, to)`, at most `max_steps` pixels from where the growth started.
pub(super) fn grow(
    labels: &mut [u32],
    w: usize,
    h: usize,
    max_steps: usize,
    enter: impl Fn(usize, usize) -> bool,
) {
    let mut queue: VecDeque<(usize, usize)> = VecDeque::new();
    for (p, &l) in labels.iter().enumerate() {
        if l != UNLABELLED {
            queue.push_back((p, 0));
        }
    }
    while let Some((p, steps)) = queue.pop_front() {
        if steps >= max_steps {
            continue;
        }
        let (x, y) = (p % w, p / w);
        let neighbours = [
            (x > 0).then(|| p - 1),
            (x + 1 < w).then(|| p + 1),
            (y > 0).then(|| p - w),
            (y + 1 < h).then(|| p + w),
        ];
        for q in neighbours.into_iter().flatten() {
            if labels[q] == UNLABELLED && enter(p, q) {
                labels[q] = labels[p];
                queue.push_back((q, steps + 1));
            }
        }
    }
}

/// Drops regions outside `[min_px, max_px]` pixels and relabels the rest 0, 1, … in raster
/// order of their first pixel; each instance's score is its pixel count.
pub(super) fn finish(
    labels: &[u32],
    min_px: usize,
    max_px: usize,
) -> (Vec<InstanceId>, Vec<SegmentInstance>) {
    let top = labels.iter().copied().max().unwrap_or(UNLABELLED) as usize;
    let mut area = vec![0usize; top + 1];
    for &l in labels {
        area[l as usize] += 1;
    }
    let mut new_id = vec![NO_INSTANCE; top + 1];
    let mut instances: Vec<SegmentInstance> = Vec::new();
    for &l in labels {
        let l = l as usize;
        if l == UNLABELLED as usize || new_id[l] != NO_INSTANCE {
            continue;
        }
        if (min_px..=max_px).contains(&area[l]) {
            let id = instances.len() as InstanceId;
            new_id[l] = id;
            instances.push(SegmentInstance { id, pixel_count: area[l], score: area[l] as f64 });
        }
    }
    let masks = labels.iter().map(|&l| new_id[l as usize]).collect();
    (masks, instances)
}

/// Thresholds of [`merge_adjacent`].
#[derive(Debug, Clone, Copy)]
pub(super) struct MergeRule {
    /// Shared boundary (4-adjacent pixel pairs) for two regions to be compared.
    pub min_shared_px: usize,
    /// Fraction of the boundary pairs with depth on both sides that must be depth-continuous.
    pub min_continuity: f64,
    /// Largest mean colour-edge magnitude along the boundary.
    pub max_mean_sobel: f64,
}

/// Shared-boundary statistics of two regions.
#[derive(Debug, Clone, Copy, Default)]
struct Border {
    shared: usize,
    with_depth: usize,
    continuous: usize,
    sobel_sum: f64,
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        parent[a as usize] = parent[parent[a as usize] as usize];
        a = parent[a as usize];
    }
    a
}

/// Merges neighbouring regions whose shared boundary is neither a depth step nor a colour
/// edge (the pieces of one part that depth holes or weak creases cut apart): a pair merges
/// when its boundary has at least `min_shared_px` pairs, at least `min_continuity` of the
/// pairs with depth on both sides satisfy `continuous(p, q)` (or none has depth), and the mean
/// of `sobel` over the boundary pixels is at most `max_mean_sobel`. Returns the merge count.
pub(super) fn merge_adjacent(
    labels: &mut [u32],
    w: usize,
    depth_m: &[f32],
    sobel: &[f32],
    rule: &MergeRule,
    continuous: impl Fn(usize, usize) -> bool,
) -> usize {
    let mut borders: std::collections::BTreeMap<(u32, u32), Border> =
        std::collections::BTreeMap::new();
    let mut visit = |p: usize, q: usize, labels: &[u32]| {
        let (a, b) = (labels[p], labels[q]);
        if a == UNLABELLED || b == UNLABELLED || a == b {
            return;
        }
        let e = borders.entry((a.min(b), a.max(b))).or_default();
        e.shared += 1;
        e.sobel_sum += f64::from(sobel[p].max(sobel[q]));
        if depth_m[p] > 0.0 && depth_m[q] > 0.0 {
            e.with_depth += 1;
            e.continuous += usize::from(continuous(p, q));
        }
    };
    for p in 0..labels.len() {
        if (p + 1) % w != 0 && p + 1 < labels.len() {
            visit(p, p + 1, labels);
        }
        if p + w < labels.len() {
            visit(p, p + w, labels);
        }
    }
    let top = labels.iter().copied().max().unwrap_or(UNLABELLED);
    let mut parent: Vec<u32> = (0..=top).collect();
    let mut merges = 0;
    for (&(a, b), e) in &borders {
        let continuity_ok =
            e.with_depth == 0 || e.continuous as f64 >= rule.min_continuity * e.with_depth as f64;
        if e.shared >= rule.min_shared_px
            && continuity_ok
            && e.sobel_sum / e.shared as f64 <= rule.max_mean_sobel
        {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
                merges += 1;
            }
        }
    }
    for l in labels.iter_mut() {
        if *l != UNLABELLED {
            *l = find(&mut parent, *l);
        }
    }
    merges
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grow_stops_at_barriers_and_distance() {
        // 6×1 row: region at 0, barrier at 4.
        let mut labels = vec![1, 0, 0, 0, 0, 0];
        grow(&mut labels, 6, 1, 2, |_, q| q != 4);
        assert_eq!(labels, vec![1, 1, 1, 0, 0, 0]);
        let mut labels = vec![1, 0, 0, 0, 0, 0];
        grow(&mut labels, 6, 1, 10, |_, q| q != 4);
        assert_eq!(labels, vec![1, 1, 1, 1, 0, 0]);
    }

    #[test]
    fn finish_filters_and_relabels_in_raster_order() {
        let labels = vec![3, 3, 0, 7, 7, 7, 5];
        let (masks, inst) = finish(&labels, 2, 10);
        assert_eq!(masks, vec![0, 0, NO_INSTANCE, 1, 1, 1, NO_INSTANCE]);
        assert_eq!(inst.len(), 2);
        assert_eq!(inst[1].pixel_count, 3);
    }
}
