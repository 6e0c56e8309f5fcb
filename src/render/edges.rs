//! Per-instance visibility statistics and contour edges from the instance-id and depth maps:
//! the rendered edges E_r and the touching boundaries O_r of MoPR's boundary loss
//! (DESIGN §5.1, paper §III-B), with the occluding/occluded side at each touching pixel
//! (the latent u_ij of Case 2).

use rayon::prelude::*;

use super::buffers::{clear_rows, Region};

use super::{
    EdgeConnectivity, EdgeFlags, EdgePixel, InstanceId, InstanceStats, PixelBox, RenderOutput,
    RenderParams, NO_INSTANCE,
};

/// Neighbour offsets, in the order that decides [`EdgePixel::neighbour`]: 4-neighbours, then
/// diagonals.
const OFFSETS: [(isize, isize); 8] =
    [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)];

/// Running statistics of one instance inside one band.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Accum {
    count: u32,
    x_min: u32,
    x_max: u32,
    y_min: u32,
    y_max: u32,
    edges: u32,
    touching: u32,
}

impl Default for Accum {
    fn default() -> Self {
        Self {
            count: 0,
            x_min: u32::MAX,
            x_max: 0,
            y_min: u32::MAX,
            y_max: 0,
            edges: 0,
            touching: 0,
        }
    }
}

/// Scratch of one row band.
#[derive(Debug, Default)]
pub(crate) struct BandScratch {
    acc: Vec<Accum>,
    edges: Vec<EdgePixel>,
}

impl BandScratch {
    pub fn reserved_bytes(&self) -> usize {
        self.acc.capacity() * std::mem::size_of::<Accum>()
            + self.edges.capacity() * std::mem::size_of::<EdgePixel>()
    }
}

/// Read-only maps of the whole window.
struct Maps<'a> {
    ids: &'a [InstanceId],
    depth: &'a [f32],
    width: usize,
    height: usize,
    offsets: &'a [(isize, isize)],
    edges: bool,
    /// Window-local region that may hold instance pixels (inclusive); nothing outside.
    region: Region,
    /// What to clear before writing (see `buffers::clear_rows`).
    clear: Option<Region>,
}

impl Maps<'_> {
    /// Scans rows `y0..y0 + rows` (window-local).
    fn band(
        &self,
        y0: usize,
        rows: usize,
        flags: &mut [EdgeFlags],
        neighbour: &mut [InstanceId],
        bs: &mut BandScratch,
        n: usize,
    ) {
        bs.acc.clear();
        bs.acc.resize(n, Accum::default());
        bs.edges.clear();
        let w = self.width;
        clear_rows(flags, w, y0, self.clear, EdgeFlags(0));
        clear_rows(neighbour, w, y0, self.clear, NO_INSTANCE);
        let r = self.region;
        if r.is_empty() {
            return;
        }
        let four = self.offsets.len() == 4;
        for y in y0.max(r.y_lo)..(y0 + rows).min(r.y_hi + 1) {
            let ly = y - y0;
            let interior_row = y > 0 && y + 1 < self.height;
            for x in r.x_lo..=r.x_hi {
                let idx = y * w + x;
                let i = self.ids[idx];
                let local = ly * w + x;
                if i == NO_INSTANCE {
                    continue;
                }
                let a = &mut bs.acc[i as usize];
                a.count += 1;
                a.x_min = a.x_min.min(x as u32);
                a.x_max = a.x_max.max(x as u32);
                a.y_min = a.y_min.min(y as u32);
                a.y_max = a.y_max.max(y as u32);
                if !self.edges {
                    continue;
                }
                // Fast path: all 4-neighbours are the same instance.
                if four && interior_row && x > 0 && x + 1 < w {
                    let same = self.ids[idx - 1] == i
                        && self.ids[idx + 1] == i
                        && self.ids[idx - w] == i
                        && self.ids[idx + w] == i;
                    if same {
                        continue;
                    }
                }
                let (f, nb) = self.classify(x, y, i);
                flags[local] = EdgeFlags(f);
                neighbour[local] = nb;
                if f != 0 {
                    a.edges += 1;
                    if f & EdgeFlags::INSTANCE != 0 {
                        a.touching += 1;
                    }
                    bs.edges.push(EdgePixel {
                        x: x as u16,
                        y: y as u16,
                        neighbour: nb,
                        flags: EdgeFlags(f),
                    });
                }
            }
        }
    }

    /// Edge flags and recorded neighbour of pixel `(x, y)` of instance `i`.
    #[inline]
    fn classify(&self, x: usize, y: usize, i: InstanceId) -> (u8, InstanceId) {
        let w = self.width;
        let idx = y * w + x;
        let mut f = 0u8;
        let mut nb = NO_INSTANCE;
        for &(dx, dy) in self.offsets {
            let nx = x as isize + dx;
            let ny = y as isize + dy;
            if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= self.height {
                continue;
            }
            let nidx = ny as usize * w + nx as usize;
            let j = self.ids[nidx];
            if j == i {
                continue;
            }
            if j == NO_INSTANCE {
                f |= EdgeFlags::BACKGROUND;
                continue;
            }
            if nb == NO_INSTANCE {
                nb = j;
                f |= EdgeFlags::INSTANCE;
            } else if j != nb {
                f |= EdgeFlags::SEVERAL;
                continue;
            }
            let (dp, dq) = (self.depth[idx], self.depth[nidx]);
            if dp < dq {
                f |= EdgeFlags::OCCLUDING;
            } else if dp > dq {
                f |= EdgeFlags::OCCLUDED;
            }
        }
        (f, nb)
    }
}

/// Fills edge maps, per-instance stats and the bucketed edge lists of `out`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    out: &mut RenderOutput,
    bands: &mut Vec<BandScratch>,
    cursor: &mut Vec<u32>,
    n: usize,
    band_rows: usize,
    n_bands: usize,
    parallel: bool,
    params: &RenderParams,
    region: Region,
    clear: Option<Region>,
) {
    let w = out.width();
    let h = out.height();
    if bands.len() < n_bands {
        bands.resize_with(n_bands, BandScratch::default);
    }
    let offsets: &[(isize, isize)] = match params.connectivity {
        EdgeConnectivity::Four => &OFFSETS[..4],
        EdgeConnectivity::Eight => &OFFSETS[..],
    };
    let maps = Maps {
        ids: &out.instance,
        depth: &out.depth_m,
        width: w,
        height: h,
        offsets,
        edges: params.edges,
        region,
        clear,
    };
    let chunk = band_rows * w;
    let bands = &mut bands[..n_bands];
    if params.edges {
        if parallel {
            out.edge_flags
                .par_chunks_mut(chunk)
                .zip(out.edge_neighbour.par_chunks_mut(chunk))
                .zip(bands.par_iter_mut())
                .enumerate()
                .for_each(|(b, ((f, nb), bs))| maps.band(b * band_rows, f.len() / w, f, nb, bs, n));
        } else {
            for (b, ((f, nb), bs)) in out
                .edge_flags
                .chunks_mut(chunk)
                .zip(out.edge_neighbour.chunks_mut(chunk))
                .zip(bands.iter_mut())
                .enumerate()
            {
                maps.band(b * band_rows, f.len() / w, f, nb, bs, n);
            }
        }
    } else {
        // Statistics only: one serial scan (cheap next to the raster); the edge maps are only
        // restored to background.
        clear_rows(&mut out.edge_flags, w, 0, clear, EdgeFlags(0));
        clear_rows(&mut out.edge_neighbour, w, 0, clear, NO_INSTANCE);
        if let Some(bs) = bands.first_mut() {
            maps.band(0, h, &mut [], &mut [], bs, n);
        }
        for bs in bands.iter_mut().skip(1) {
            bs.acc.clear();
            bs.acc.resize(n, Accum::default());
            bs.edges.clear();
        }
    }

    out.stats.clear();
    out.edge_offsets.clear();
    out.edge_offsets.push(0);
    let mut total = 0u32;
    for i in 0..n {
        let mut a = Accum::default();
        for bs in bands.iter() {
            let b = &bs.acc[i];
            a.count += b.count;
            a.x_min = a.x_min.min(b.x_min);
            a.x_max = a.x_max.max(b.x_max);
            a.y_min = a.y_min.min(b.y_min);
            a.y_max = a.y_max.max(b.y_max);
            a.edges += b.edges;
            a.touching += b.touching;
        }
        let bbox = (a.count > 0).then_some(PixelBox {
            x_min: a.x_min,
            y_min: a.y_min,
            x_max: a.x_max,
            y_max: a.y_max,
        });
        out.stats.push(InstanceStats {
            pixel_count: a.count,
            bbox,
            edge_count: a.edges,
            touching_count: a.touching,
        });
        total += a.edges;
        out.edge_offsets.push(total);
    }
    out.edge_pixels.resize(total as usize, EdgePixel::default());
    cursor.clear();
    cursor.extend_from_slice(&out.edge_offsets[..n]);
    for bs in bands.iter() {
        for e in &bs.edges {
            let i = out.instance[e.y as usize * w + e.x as usize] as usize;
            out.edge_pixels[cursor[i] as usize] = *e;
            cursor[i] += 1;
        }
    }
}
