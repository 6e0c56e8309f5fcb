//! Instance boundaries for the boundary constraints of paper §III-B-1 (DESIGN.md §5.1):
//! each instance's boundary, the overlapping boundaries O_s(i, j) (boundary pixels of i
//! within [`BoundaryParams::overlap_distance_px`] of instance j) and the extended
//! boundaries E_s(i, j) (boundary pixels of i within
//! [`BoundaryParams::extension_distance_px`] of O_s(i, j)).
//!
//! The input is an instance-id map (one `u32` per pixel, [`NO_INSTANCE`] for background),
//! so the same function serves SAM masks (O_s, E_s) and rendered id maps (O_r, E_r).

use std::collections::BTreeMap;

use super::image::{require_channels, Image, Pixel};
use super::VisionError;

/// Id of pixels that belong to no instance.
pub const NO_INSTANCE: u32 = u32::MAX;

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
    pub id: u32,
    /// Pixels of the instance with a 4-neighbour of another id (or background), raster order.
    pub boundary: Vec<Pixel>,
}

/// O_s(i, j) and E_s(i, j) for one ordered pair (i, j) with a nonempty O_s.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundaryOverlap {
    /// Instance whose boundary this is.
    pub id: u32,
    /// The other instance.
    pub other: u32,
    /// O_s(i, j): boundary pixels of `id` near `other`, raster order.
    pub overlapping: Vec<Pixel>,
    /// E_s(i, j) ⊇ O_s(i, j): boundary pixels of `id` near O_s(i, j), raster order.
    pub extended: Vec<Pixel>,
}

/// Result of [`instance_boundaries`].
#[derive(Debug, Clone, PartialEq)]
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
    pub fn boundary_of(&self, id: u32) -> Option<&InstanceBoundary> {
        self.instances.iter().find(|b| b.id == id)
    }

    /// O_s / E_s of the ordered pair (id, other).
    pub fn overlap(&self, id: u32, other: u32) -> Option<&BoundaryOverlap> {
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

fn disk_offsets(radius: f64) -> Vec<(isize, isize)> {
    let r = radius.max(0.0);
    let ri = r.floor() as isize;
    let mut v = Vec::new();
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                v.push((dx, dy));
            }
        }
    }
    v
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

/// Boundaries, overlapping boundaries O_s and extended boundaries E_s of all instances in an
/// id map (paper §III-B-1 Case 1).
///
/// # Errors
/// [`VisionError::Channels`] for a multi-channel map, [`VisionError::InvalidParameter`] for
/// negative, non-finite or huge distances.
pub fn instance_boundaries(
    ids: &Image<u32>,
    params: &BoundaryParams,
) -> Result<InstanceBoundaries, VisionError> {
    require_channels(ids, "instance_boundaries", 1)?;
    check_distance("overlap_distance_px", params.overlap_distance_px)?;
    check_distance("extension_distance_px", params.extension_distance_px)?;
    let (w, h) = (ids.width(), ids.height());
    let d = ids.data();
    let at = |x: isize, y: isize| -> Option<u32> {
        if x < 0 || y < 0 || x as usize >= w || y as usize >= h {
            None
        } else {
            Some(d[y as usize * w + x as usize])
        }
    };
    let mut boundaries: BTreeMap<u32, Vec<Pixel>> = BTreeMap::new();
    for y in 0..h {
        for x in 0..w {
            let id = d[y * w + x];
            if id == NO_INSTANCE {
                continue;
            }
            let entry = boundaries.entry(id).or_default();
            let (xi, yi) = (x as isize, y as isize);
            let is_b = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|&(dx, dy)| {
                match at(xi + dx, yi + dy) {
                    Some(n) => n != id,
                    None => params.image_border_is_boundary,
                }
            });
            if is_b {
                entry.push(Pixel { x: x as u32, y: y as u32 });
            }
        }
    }
    // O_s(i, j): scan a disk around each boundary pixel for other ids.
    let near = disk_offsets(params.overlap_distance_px);
    let mut overlapping: BTreeMap<(u32, u32), Vec<Pixel>> = BTreeMap::new();
    let mut others = Vec::new();
    for (&id, pixels) in &boundaries {
        for p in pixels {
            others.clear();
            for &(dx, dy) in &near {
                if let Some(n) = at(p.x as isize + dx, p.y as isize + dy) {
                    if n != id && n != NO_INSTANCE && !others.contains(&n) {
                        others.push(n);
                    }
                }
            }
            for &n in &others {
                overlapping.entry((id, n)).or_default().push(*p);
            }
        }
    }
    // E_s(i, j): stamp a disk around O_s and keep the boundary pixels of i under it.
    let ext = disk_offsets(params.extension_distance_px);
    let mut stamp = vec![0u32; w * h];
    let mut generation = 0u32;
    let mut overlaps = Vec::with_capacity(overlapping.len());
    for ((id, other), o) in overlapping {
        generation += 1;
        for p in &o {
            for &(dx, dy) in &ext {
                let (x, y) = (p.x as isize + dx, p.y as isize + dy);
                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                    stamp[y as usize * w + x as usize] = generation;
                }
            }
        }
        let extended = boundaries
            .get(&id)
            .map(|b| {
                b.iter()
                    .filter(|p| stamp[p.y as usize * w + p.x as usize] == generation)
                    .copied()
                    .collect()
            })
            .unwrap_or_default();
        overlaps.push(BoundaryOverlap { id, other, overlapping: o, extended });
    }
    let instances =
        boundaries.into_iter().map(|(id, boundary)| InstanceBoundary { id, boundary }).collect();
    Ok(InstanceBoundaries { width: w, height: h, instances, overlaps })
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

    #[test]
    fn rejects_bad_distance() {
        let ids = two_squares();
        let p = BoundaryParams { overlap_distance_px: f64::NAN, ..Default::default() };
        assert!(instance_boundaries(&ids, &p).is_err());
    }
}
