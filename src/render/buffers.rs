//! Window buffer helpers shared by the raster loop ([`super::raster`]) and the edge pass
//! ([`super::edges`]): the drawn region of a render and the partial clear that restores
//! background only where the previous render drew.

/// Inclusive window-local pixel rectangle; empty when `x_lo > x_hi`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Region {
    pub x_lo: usize,
    pub x_hi: usize,
    pub y_lo: usize,
    pub y_hi: usize,
}

impl Region {
    pub fn is_empty(&self) -> bool {
        self.x_lo > self.x_hi || self.y_lo > self.y_hi
    }
}

/// Restores background values in the rows `row0..` of a band buffer: everywhere (`None`) or only
/// inside `Some(region)` (window-local).
pub(crate) fn clear_rows<T: Copy>(
    buf: &mut [T],
    width: usize,
    row0: usize,
    clear: Option<Region>,
    value: T,
) {
    match clear {
        None => buf.fill(value),
        Some(r) => {
            if r.is_empty() || width == 0 {
                return;
            }
            let rows = buf.len() / width;
            for y in row0.max(r.y_lo)..(row0 + rows).min(r.y_hi + 1) {
                let base = (y - row0) * width;
                buf[base + r.x_lo..=base + r.x_hi].fill(value);
            }
        }
    }
}
