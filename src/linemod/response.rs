//! Spreading, response maps and linearized memories (LINE-2D paper §2.3–2.5; OpenCV
//! `spread`, `computeResponseMaps`, `linearize`).
//!
//! Unlike OpenCV, the spread image is linearized once and the 8 response memories are
//! computed from it with contiguous table lookups (same bytes, 8× fewer strided copies).

use rayon::prelude::*;

use super::simd::{apply_response_lut, or_assign_u8, Kernel};
use super::{MAX_RESPONSE, NUM_ORIENTATIONS};
use crate::vision::Image;

/// Cells the local search of the coarse-to-fine refinement spans (OpenCV 16 × 16).
pub const LOCAL_SEARCH_CELLS: usize = 16;

/// Response of template orientation `o` to one label `l`: 4 − circular bin distance,
/// 0 at 90° (a discretised |cos Δθ|).
const fn label_response(o: usize, l: usize) -> u8 {
    let d = o.abs_diff(l);
    let d = if d < NUM_ORIENTATIONS - d { d } else { NUM_ORIENTATIONS - d };
    (MAX_RESPONSE as usize - d) as u8
}

/// Response of orientation `o` to a spread byte (any set of labels): the best label.
pub const fn spread_response(o: usize, spread: u8) -> u8 {
    let mut best = 0;
    let mut l = 0;
    while l < NUM_ORIENTATIONS {
        if spread & (1 << l) != 0 {
            let r = label_response(o, l);
            if r > best {
                best = r;
            }
        }
        l += 1;
    }
    best
}

/// OpenCV's `SIMILARITY_LUT`: for each orientation, 16 entries for the low nibble (labels
/// 0–3) then 16 for the high nibble (labels 4–7).
pub const fn similarity_lut() -> [[[u8; 16]; 2]; NUM_ORIENTATIONS] {
    let mut t = [[[0u8; 16]; 2]; NUM_ORIENTATIONS];
    let mut o = 0;
    while o < NUM_ORIENTATIONS {
        let mut v = 0;
        while v < 16 {
            t[o][0][v] = spread_response(o, v as u8);
            t[o][1][v] = spread_response(o, (v as u8) << 4);
            v += 1;
        }
        o += 1;
    }
    t
}

const LUT: [[[u8; 16]; 2]; NUM_ORIENTATIONS] = similarity_lut();

/// `J(r, c) = OR_{0 ≤ dr, dc < T} Q(r + dr, c + dc)` (one-sided window, clipped at the
/// image edge), computed as a horizontal then a vertical running OR. `tmp` and `dst` are
/// resized as needed.
pub fn spread(q: &Image<u8>, t: usize, tmp: &mut Vec<u8>, dst: &mut Vec<u8>) {
    let (w, h) = (q.width(), q.height());
    tmp.truncate(w * h);
    dst.truncate(w * h);
    // Every byte is written (the dc = 0 / dr = 0 terms are copies), so no zeroing.
    tmp.resize(w * h, 0);
    dst.resize(w * h, 0);
    let src = q.data();
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let s = &src[y * w..(y + 1) * w];
        row.copy_from_slice(s);
        for dc in 1..t.min(w) {
            or_assign_u8(&mut row[..w - dc], &s[dc..]);
        }
    });
    let tmp: &[u8] = tmp;
    dst.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        row.copy_from_slice(&tmp[y * w..(y + 1) * w]);
        for dr in 1..t.min(h - y) {
            or_assign_u8(row, &tmp[(y + dr) * w..(y + dr + 1) * w]);
        }
    });
}

/// Linearized response memories of one pyramid level.
#[derive(Debug, Clone, Default)]
pub struct LevelMemory {
    /// Spreading step T.
    pub t: usize,
    /// Width of the level's quantized image.
    pub width: usize,
    /// Height of the level's quantized image.
    pub height: usize,
    /// Decimated width W = ⌊width / T⌋.
    pub mem_w: usize,
    /// Decimated height H = ⌊height / T⌋.
    pub mem_h: usize,
    /// `NUM_ORIENTATIONS × T² × (W·H)` bytes, then zero padding so that the 16 × 16 local
    /// search may read past the last cell (as OpenCV reads into the next memory row).
    pub data: Vec<u8>,
    lin_spread: Vec<u8>,
    /// Per level column x: the part of [`Self::index`] that depends on x.
    col_part: Vec<usize>,
    /// Per level row y: the part of [`Self::index`] that depends on y.
    row_part: Vec<usize>,
}

impl LevelMemory {
    /// Bytes per linear memory (W·H).
    pub fn cells(&self) -> usize {
        self.mem_w * self.mem_h
    }

    /// Offset of the response of orientation `label` at level pixel (x, y) in [`Self::data`]
    /// (x, y ≥ 0; OpenCV `accessLinearMemory`).
    #[inline]
    pub fn index(&self, label: u8, x: usize, y: usize) -> usize {
        let t = self.t;
        let grid = (y % t) * t + (x % t);
        (usize::from(label) * t * t + grid) * self.cells() + (y / t) * self.mem_w + x / t
    }

    /// [`Self::index`] from two table lookups (no divisions), for (x, y) inside the level;
    /// `None` outside it.
    #[inline]
    pub fn index_fast(&self, label: u8, x: usize, y: usize) -> Option<usize> {
        let per_label = self.t * self.t * self.cells();
        Some(usize::from(label) * per_label + self.row_part.get(y)? + self.col_part.get(x)?)
    }

    /// Rebuilds the memories from a spread image of `width × height` (reusing buffers).
    pub fn build(&mut self, spread: &[u8], width: usize, height: usize, t: usize, kernel: Kernel) {
        self.t = t;
        self.width = width;
        self.height = height;
        self.mem_w = width / t;
        self.mem_h = height / t;
        let cells = self.cells();
        let mem_w = self.mem_w;
        self.col_part.clear();
        self.col_part.extend((0..width).map(|x| (x % t) * cells + x / t));
        self.row_part.clear();
        self.row_part.extend((0..height).map(|y| (y % t) * t * cells + (y / t) * mem_w));
        let per_label = t * t * cells;
        // Fully overwritten below: resize only (no clearing memset on reuse).
        self.lin_spread.resize(per_label, 0);
        // Linearize the spread image: memory (r0, c0) holds J[r0::T, c0::T] row-major.
        self.lin_spread.par_chunks_mut(cells.max(1)).enumerate().for_each(|(k, mem)| {
            let (r0, c0) = (k / t, k % t);
            for (i, out_row) in mem.chunks_mut(mem_w.max(1)).enumerate() {
                let row = &spread[(r0 + i * t) * width..];
                for (j, o) in out_row.iter_mut().enumerate() {
                    *o = row[c0 + j * t];
                }
            }
        });
        let pad = LOCAL_SEARCH_CELLS * (self.mem_w + 1);
        // The memories are fully overwritten; only the padding must be zero. Keep the
        // buffer when its size is unchanged (the common case: same camera every frame).
        let len = NUM_ORIENTATIONS * per_label + pad;
        if self.data.len() != len {
            self.data.clear();
            self.data.resize(len, 0);
        }
        let lin = &self.lin_spread;
        self.data[..NUM_ORIENTATIONS * per_label]
            .par_chunks_mut(per_label.max(1))
            .enumerate()
            .for_each(|(o, out)| apply_response_lut(lin, &LUT[o][0], &LUT[o][1], out, kernel));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lut_matches_opencv_table_rows() {
        // First 32 entries of OpenCV's SIMILARITY_LUT (orientation 0).
        let lo0 = [0, 4, 3, 4, 2, 4, 3, 4, 1, 4, 3, 4, 2, 4, 3, 4];
        let hi0 = [0, 0, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 3, 3, 3, 3];
        assert_eq!(LUT[0][0], lo0);
        assert_eq!(LUT[0][1], hi0);
        // Orientation 3, high nibble (labels 4–7): OpenCV row 3 second half.
        assert_eq!(LUT[3][1], [0, 3, 2, 3, 1, 3, 2, 3, 0, 3, 2, 3, 1, 3, 2, 3]);
        assert_eq!(spread_response(2, 0), 0);
        assert_eq!(spread_response(0, 0b1000_0000), 3);
    }

    #[test]
    fn spread_is_a_one_sided_or() {
        let mut q = Image::<u8>::zeros(6, 5, 1).unwrap();
        q.set(3, 2, 0, 4);
        q.set(0, 0, 0, 1);
        let (mut tmp, mut dst) = (Vec::new(), Vec::new());
        spread(&q, 2, &mut tmp, &mut dst);
        for y in 0..5 {
            for x in 0..6 {
                let mut expect = 0u8;
                for dy in 0..2 {
                    for dx in 0..2 {
                        expect |= q.get(x + dx, y + dy, 0).unwrap_or(0);
                    }
                }
                assert_eq!(dst[y * 6 + x], expect, "({x}, {y})");
            }
        }
    }

    #[test]
    fn linear_memory_indexing_reads_the_response_map() {
        let (w, h, t) = (10, 8, 2);
        let sp: Vec<u8> = (0..w * h).map(|i| (i * 37 % 256) as u8).collect();
        let mut m = LevelMemory::default();
        m.build(&sp, w, h, t, Kernel::Auto);
        let mut s = LevelMemory::default();
        s.build(&sp, w, h, t, Kernel::Scalar);
        assert_eq!(m.data, s.data);
        for o in 0..8u8 {
            for y in 0..h {
                for x in 0..w {
                    let v = m.data[m.index(o, x, y)];
                    assert_eq!(m.index_fast(o, x, y), Some(m.index(o, x, y)));
                    assert_eq!(v, spread_response(usize::from(o), sp[y * w + x]));
                }
            }
        }
        assert_eq!(m.index_fast(0, w, 0), None);
        assert_eq!(m.index_fast(0, 0, h), None);
    }
}
