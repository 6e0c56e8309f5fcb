//! Instance boundaries for the boundary constraints of paper §III-B-1 (DESIGN.md §5.1) — the
//! one definition, for observed masks and rendered id maps alike (the paper's L_B compares E_s
//! with E_r, so they must mean the same thing):
//! - the **boundary** of instance i: pixels of i with a 4-neighbour of another id (another
//!   instance or background); a neighbour outside the map counts only with
//!   [`BoundaryParams::image_border_is_boundary`] (off by default: the image or window frame
//!   is not an object edge — the renderer's contour pixels follow the same rule);
//! - the **overlapping boundary** O(i, j): boundary pixels of i with a pixel of instance j
//!   within [`BoundaryParams::overlap_distance_px`] (Euclidean disk, default 2 px);
//! - the **extended boundary** E(i, j) ⊇ O(i, j): boundary pixels of i within
//!   [`BoundaryParams::extension_distance_px`] of O(i, j) (default 10 px: the paper's
//!   "non-overlapping boundaries near O_s within a threshold").
//!
//! The input is an instance-id map ([`InstanceId`] per pixel, [`NO_INSTANCE`] for
//! background), so the same function gives O_s/E_s of the segmenter's masks and O_r/E_r of
//! the rendered candidates ([`crate::render::RenderOutput::instance_ids`]).

use super::image::{require_channels, Image, Pixel};
use super::VisionError;
pub use crate::geometry::instance::{InstanceId, NO_INSTANCE};

/// Parameters of [`instance_boundaries`].
#[derive(Debug, Clone, PartialEq)]
pub struct BoundaryParams {
    /// A boundary pixel of i is "overlapping" with j if some pixel of j lies within this
    /// Euclidean distance (brief: 2 px).
    pub overlap_distance_px: f64,
    /// A boundary pixel of i belongs to E_s(i, j) if it lies within this distance of
    /// O_s(i, j) (the paper's "threshold" for non-overlapping boundaries near O_s).
    pub extension_distance_px: f64,
    /// Pixels whose 4-neighbour lies outside the image count as boundary (false: the image
    /// frame is not an object edge).
    pub image_border_is_boundary: bool,
}

impl Default for BoundaryParams {
    fn default() -> Self {
        BoundaryParams {
            overlap_distance_px: 2.0,
            extension_distance_px: 10.0,
            image_border_is_boundary: false,
        }
    }
}

/// The boundaries of one instance.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceBoundary {
    /// Instance id.
    pub id: InstanceId,
    /// Pixels of the instance with a 4-neighbour of another id (or background), raster order.
    pub boundary: Vec<Pixel>,
}

/// O_s(i, j) and E_s(i, j) for one ordered pair (i, j) with a nonempty O_s.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundaryOverlap {
    /// Instance whose boundary this is.
    pub id: InstanceId,
    /// The other instance.
    pub other: InstanceId,
    /// O_s(i, j): boundary pixels of `id` near `other`, raster order.
    pub overlapping: Vec<Pixel>,
    /// E_s(i, j) ⊇ O_s(i, j): boundary pixels of `id` near O_s(i, j), raster order.
    pub extended: Vec<Pixel>,
}

/// Result of [`instance_boundaries`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InstanceBoundaries {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// One entry per instance id present, ascending id.
    pub instances: Vec<InstanceBoundary>,
    /// Every ordered pair (i, j) with a nonempty O_s(i, j), sorted by (id, other).
    pub overlaps: Vec<BoundaryOverlap>,
}

impl InstanceBoundaries {
    /// The boundary of instance `id`.
    pub fn boundary_of(&self, id: InstanceId) -> Option<&InstanceBoundary> {
        self.instances.iter().find(|b| b.id == id)
    }

    /// O_s / E_s of the ordered pair (id, other).
    pub fn overlap(&self, id: InstanceId, other: InstanceId) -> Option<&BoundaryOverlap> {
        self.overlaps.iter().find(|o| o.id == id && o.other == other)
    }

    /// A binary mask (255 on the pixels) of a pixel list, image-sized.
    ///
    /// # Errors
    /// [`VisionError::InvalidSize`] only for a degenerate image size.
    pub fn mask_of(&self, pixels: &[Pixel]) -> Result<Image<u8>, VisionError> {
        let mut m = Image::zeros(self.width, self.height, 1)?;
        for p in pixels {
            m.set(p.x as usize, p.y as usize, 0, u8::MAX);
        }
        Ok(m)
    }
}

/// Offsets `(dx, dy)` with `dx² + dy² ≤ r²` (the disk stencil of a distance test), raster
/// order.
fn disk_offsets(radius: f64, out: &mut Vec<(isize, isize)>) {
    out.clear();
    let r = radius.max(0.0);
    let ri = r.floor() as isize;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                out.push((dx, dy));
            }
        }
    }
}

fn check_distance(name: &'static str, d: f64) -> Result<(), VisionError> {
    /// Distances beyond this many pixels are refused (a bogus value would make the disk
    /// stencil huge).
    const MAX_DISTANCE_PX: f64 = 256.0;
    if d.is_finite() && (0.0..=MAX_DISTANCE_PX).contains(&d) {
        Ok(())
    } else {
        Err(VisionError::InvalidParameter {
            operation: "instance_boundaries",
            name,
            value: d.to_string(),
        })
    }
}

/// Reusable scratch of [`InstanceBoundaries::compute_into`]: with it, computing the
/// boundaries of same-sized maps again allocates nothing once the buffers have grown.
#[derive(Debug, Default, Clone)]
pub struct BoundaryWorkspace {
    near: Vec<(isize, isize)>,
    near_radius: Option<f64>,
    ext: Vec<(isize, isize)>,
    ext_radius: Option<f64>,
    /// (id, pixel) of every boundary pixel.
    boundary: Vec<(InstanceId, Pixel)>,
    /// (id, other, pixel) of every overlapping-boundary pixel.
    overlapping: Vec<(InstanceId, InstanceId, Pixel)>,
    others: Vec<InstanceId>,
    stamp: Vec<u32>,
    generation: u32,
}

impl BoundaryWorkspace {
    /// An empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    fn stencils(&mut self, params: &BoundaryParams) {
        if self.near_radius != Some(params.overlap_distance_px) {
            disk_offsets(params.overlap_distance_px, &mut self.near);
            self.near_radius = Some(params.overlap_distance_px);
        }
        if self.ext_radius != Some(params.extension_distance_px) {
            disk_offsets(params.extension_distance_px, &mut self.ext);
            self.ext_radius = Some(params.extension_distance_px);
        }
    }
}

/// Whether pixel `(x, y)` of instance `id` is a boundary pixel: a 4-neighbour has another id
/// (another instance or background), or lies outside the map when the border counts.
#[inline]
pub fn is_boundary_pixel(
    ids: &[InstanceId],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
    image_border_is_boundary: bool,
) -> bool {
    let id = ids[y * width + x];
    let differs = |xx: usize, yy: usize| ids[yy * width + xx] != id;
    (if x > 0 { differs(x - 1, y) } else { image_border_is_boundary })
        || (if x + 1 < width { differs(x + 1, y) } else { image_border_is_boundary })
        || (if y > 0 { differs(x, y - 1) } else { image_border_is_boundary })
        || (if y + 1 < height { differs(x, y + 1) } else { image_border_is_boundary })
}

impl InstanceBoundaries {
    /// An empty result (fill it with [`InstanceBoundaries::compute_into`]).
    pub fn empty() -> Self {
        Self { width: 0, height: 0, instances: Vec::new(), overlaps: Vec::new() }
    }

    /// Computes the boundaries of a row-major id map `width × height` into `self`, reusing
    /// its vectors and `ws` (module docs give the definition; this is the one implementation,
    /// used for the observed masks (O_s, E_s) and for rendered id maps (O_r, E_r)).
    ///
    /// # Errors
    /// [`VisionError::DataLength`] when `ids` is not `width·height` long,
    /// [`VisionError::InvalidParameter`] for negative, non-finite or huge distances.
    pub fn compute_into(
        &mut self,
        ids: &[InstanceId],
        width: usize,
        height: usize,
        params: &BoundaryParams,
        ws: &mut BoundaryWorkspace,
    ) -> Result<(), VisionError> {
        if ids.len() != width * height {
            return Err(VisionError::DataLength {
                width,
                height,
                channels: 1,
                expected: width * height,
                actual: ids.len(),
            });
        }
        check_distance("overlap_distance_px", params.overlap_distance_px)?;
        check_distance("extension_distance_px", params.extension_distance_px)?;
        ws.stencils(params);
        self.width = width;
        self.height = height;
        let (w, h) = (width, height);
        let at = |x: isize, y: isize| -> Option<InstanceId> {
            (x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h)
                .then(|| ids[y as usize * w + x as usize])
        };
        // Boundary pixels, grouped by id in raster order.
        ws.boundary.clear();
        for y in 0..h {
            for x in 0..w {
                let id = ids[y * w + x];
                if id != NO_INSTANCE
                    && is_boundary_pixel(ids, w, h, x, y, params.image_border_is_boundary)
                {
                    ws.boundary.push((id, Pixel { x: x as u32, y: y as u32 }));
                }
            }
        }
        ws.boundary.sort_unstable_by_key(|&(id, p)| (id, p.y, p.x));
        // O(i, j): boundary pixels of i with a pixel of j inside the overlap disk.
        ws.overlapping.clear();
        for &(id, p) in &ws.boundary {
            ws.others.clear();
            for &(dx, dy) in &ws.near {
                if let Some(n) = at(p.x as isize + dx, p.y as isize + dy) {
                    if n != id && n != NO_INSTANCE && !ws.others.contains(&n) {
                        ws.others.push(n);
                    }
                }
            }
            for &n in &ws.others {
                ws.overlapping.push((id, n, p));
            }
        }
        ws.overlapping.sort_unstable_by_key(|&(id, n, p)| (id, n, p.y, p.x));
        // Per-instance boundary lists (reusing the vectors of the previous call).
        let mut n_inst = 0;
        for group in ws.boundary.chunk_by(|a, b| a.0 == b.0) {
            if n_inst == self.instances.len() {
                self.instances.push(InstanceBoundary { id: group[0].0, boundary: Vec::new() });
            }
            let inst = &mut self.instances[n_inst];
            inst.id = group[0].0;
            inst.boundary.clear();
            inst.boundary.extend(group.iter().map(|&(_, p)| p));
            n_inst += 1;
        }
        self.instances.truncate(n_inst);
        // E(i, j): boundary pixels of i under the extension disk stamped around O(i, j).
        if ws.stamp.len() < w * h {
            ws.stamp.clear();
            ws.stamp.resize(w * h, 0);
            ws.generation = 0;
        }
        let mut n_ov = 0;
        for group in ws.overlapping.chunk_by(|a, b| a.0 == b.0 && a.1 == b.1) {
            let (id, other) = (group[0].0, group[0].1);
            ws.generation = ws.generation.wrapping_add(1);
            if ws.generation == 0 {
                ws.stamp.fill(0);
                ws.generation = 1;
            }
            let g = ws.generation;
            for &(_, _, p) in group {
                for &(dx, dy) in &ws.ext {
                    let (x, y) = (p.x as isize + dx, p.y as isize + dy);
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        ws.stamp[y as usize * w + x as usize] = g;
                    }
                }
            }
            if n_ov == self.overlaps.len() {
                self.overlaps.push(BoundaryOverlap {
                    id,
                    other,
                    overlapping: Vec::new(),
                    extended: Vec::new(),
                });
            }
            let o = &mut self.overlaps[n_ov];
            o.id = id;
            o.other = other;
            o.overlapping.clear();
            o.overlapping.extend(group.iter().map(|&(_, _, p)| p));
            o.extended.clear();
            if let Ok(k) = self.instances.binary_search_by_key(&id, |b| b.id) {
                let stamp = &ws.stamp;
                o.extended.extend(
                    self.instances[k]
                        .boundary
                        .iter()
                        .filter(|p| stamp[p.y as usize * w + p.x as usize] == g)
                        .copied(),
                );
            }
            n_ov += 1;
        }
        self.overlaps.truncate(n_ov);
        Ok(())
    }
}

/// Boundaries, overlapping boundaries O_s and extended boundaries E_s of all instances in an
/// id map (paper §III-B-1 Case 1); a convenience over [`InstanceBoundaries::compute_into`].
///
/// # Errors
/// [`VisionError::Channels`] for a multi-channel map, [`VisionError::InvalidParameter`] for
/// negative, non-finite or huge distances.
pub fn instance_boundaries(
    ids: &Image<InstanceId>,
    params: &BoundaryParams,
) -> Result<InstanceBoundaries, VisionError> {
    require_channels(ids, "instance_boundaries", 1)?;
    let mut out = InstanceBoundaries::empty();
    out.compute_into(ids.data(), ids.width(), ids.height(), params, &mut BoundaryWorkspace::new())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 6×6 squares side by side touching along x = 5|6, on a 16×8 background.
    fn two_squares() -> Image<u32> {
        let mut im = Image::from_vec(16, 8, 1, vec![NO_INSTANCE; 128]).unwrap();
        for y in 1..7 {
            for x in 0..6 {
                im.set(x, y, 0, 3);
                im.set(x + 6, y, 0, 7);
            }
        }
        im
    }

    #[test]
    fn overlapping_and_extended_boundaries() {
        let ids = two_squares();
        let params = BoundaryParams { extension_distance_px: 1.0, ..Default::default() };
        let b = instance_boundaries(&ids, &params).unwrap();
        assert_eq!(b.instances.len(), 2);
        // Square 3 spans x 0..6, y 1..7; x = 0 touches the image frame only, so it is not
        // boundary except at the top/bottom rows: 6 (top) + 6 (bottom) + 4 (right column).
        assert_eq!(b.boundary_of(3).map(|i| i.boundary.len()), Some(16));
        let o = b.overlap(3, 7).unwrap();
        // Pixels of 3 within 2 px of 7: columns 4 and 5 of every row → 2 on the top/bottom
        // rows (boundary) + column 5 of the 4 interior rows.
        assert!(o.overlapping.iter().all(|p| p.x >= 4));
        assert_eq!(o.overlapping.len(), 2 + 2 + 4);
        // E_s with 1 px adds the top/bottom pixels at x = 3.
        assert_eq!(o.extended.len(), o.overlapping.len() + 2);
        assert!(b.overlap(7, 3).is_some());
        assert!(b.overlap(3, 3).is_none());
        let mask = b.mask_of(&o.overlapping).unwrap();
        assert_eq!(mask.data().iter().filter(|&&v| v > 0).count(), 8);
    }

    /// Brute-force reference of the module's definition: every pixel against every disk.
    fn naive(ids: &[u32], w: usize, h: usize, p: &BoundaryParams) -> InstanceBoundaries {
        let mut instances: Vec<InstanceBoundary> = Vec::new();
        let mut ids_sorted: Vec<u32> = ids.iter().copied().filter(|&i| i != NO_INSTANCE).collect();
        ids_sorted.sort_unstable();
        ids_sorted.dedup();
        let within = |x: usize, y: usize, r: f64, pred: &dyn Fn(usize, usize) -> bool| {
            let ri = r.floor() as isize;
            (-ri..=ri).any(|dy| {
                (-ri..=ri).any(|dx| {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    ((dx * dx + dy * dy) as f64) <= r * r
                        && xx >= 0
                        && yy >= 0
                        && (xx as usize) < w
                        && (yy as usize) < h
                        && pred(xx as usize, yy as usize)
                })
            })
        };
        let mut overlaps = Vec::new();
        for &id in &ids_sorted {
            let mut boundary = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    if ids[y * w + x] == id
                        && is_boundary_pixel(ids, w, h, x, y, p.image_border_is_boundary)
                    {
                        boundary.push(Pixel { x: x as u32, y: y as u32 });
                    }
                }
            }
            for &other in ids_sorted.iter().filter(|&&o| o != id) {
                let overlapping: Vec<Pixel> = boundary
                    .iter()
                    .copied()
                    .filter(|q| {
                        within(q.x as usize, q.y as usize, p.overlap_distance_px, &|x, y| {
                            ids[y * w + x] == other
                        })
                    })
                    .collect();
                if overlapping.is_empty() {
                    continue;
                }
                let extended = boundary
                    .iter()
                    .copied()
                    .filter(|q| {
                        within(q.x as usize, q.y as usize, p.extension_distance_px, &|x, y| {
                            overlapping.contains(&Pixel { x: x as u32, y: y as u32 })
                        })
                    })
                    .collect();
                overlaps.push(BoundaryOverlap { id, other, overlapping, extended });
            }
            instances.push(InstanceBoundary { id, boundary });
        }
        InstanceBoundaries { width: w, height: h, instances, overlaps }
    }

    #[test]
    fn fast_boundaries_equal_the_brute_force_definition_and_reuse_buffers() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut ws = BoundaryWorkspace::new();
        let mut out = InstanceBoundaries::empty();
        for case in 0..40 {
            let (w, h) = (rng.random_range(1..30), rng.random_range(1..24));
            // Blobs: a few random rectangles of random ids painted over background.
            let mut ids = vec![NO_INSTANCE; w * h];
            for _ in 0..rng.random_range(0..6) {
                let id = rng.random_range(0..4u32);
                let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
                let (x1, y1) = (rng.random_range(x0..w), rng.random_range(y0..h));
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        ids[y * w + x] = id;
                    }
                }
            }
            let params = BoundaryParams {
                overlap_distance_px: [1.0, 2.0, 2.5][case % 3],
                extension_distance_px: [0.0, 3.0, 10.0][case % 3],
                image_border_is_boundary: case % 2 == 0,
            };
            out.compute_into(&ids, w, h, &params, &mut ws).unwrap();
            assert_eq!(out, naive(&ids, w, h, &params), "case {case}: {w}x{h}");
        }
        // Same map again: no buffer grows.
        let ids = two_squares();
        let p = BoundaryParams::default();
        out.compute_into(ids.data(), 16, 8, &p, &mut ws).unwrap();
        let caps = (ws.boundary.capacity(), ws.overlapping.capacity(), ws.stamp.capacity());
        let first = out.clone();
        out.compute_into(ids.data(), 16, 8, &p, &mut ws).unwrap();
        assert_eq!(out, first);
        assert_eq!(caps, (ws.boundary.capacity(), ws.overlapping.capacity(), ws.stamp.capacity()));
        assert!(out.compute_into(ids.data(), 16, 7, &p, &mut ws).is_err());
    }

    #[test]
    fn rejects_bad_distance() {
        let ids = two_squares();
        let p = BoundaryParams { overlap_distance_px: f64::NAN, ..Default::default() };
        assert!(instance_boundaries(&ids, &p).is_err());
    }
}
