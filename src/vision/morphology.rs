//! Binary/grey morphology: erosion and dilation with a structuring element, replicated
//! border (for min/max filters this equals OpenCV's default of ignoring outside pixels).

use super::image::Image;
use super::VisionError;

/// Largest structuring element side accepted (a 1024×1024 window is already absurd).
const MAX_ELEMENT_SIDE: usize = 1025;

/// A structuring element: a `width × height` boolean window whose anchor is its centre
/// (`width / 2, height / 2`), as OpenCV's `Point(-1, -1)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StructuringElement {
    width: usize,
    height: usize,
    on: Vec<bool>,
    rect: bool,
}

impl StructuringElement {
    /// A full rectangle (OpenCV `MORPH_RECT`; `Mat()` is 3×3).
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] for a zero or huge side.
    pub fn rect(width: usize, height: usize) -> Result<Self, VisionError> {
        Self::check(width, height)?;
        Ok(StructuringElement { width, height, on: vec![true; width * height], rect: true })
    }

    /// A disk of radius `r` pixels: offsets with dx² + dy² ≤ r² (side 2r+1).
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] for a huge radius.
    pub fn disk(radius: usize) -> Result<Self, VisionError> {
        let side = 2 * radius + 1;
        Self::check(side, side)?;
        let r2 = (radius * radius) as isize;
        let on = (0..side * side)
            .map(|i| {
                let dx = (i % side) as isize - radius as isize;
                let dy = (i / side) as isize - radius as isize;
                dx * dx + dy * dy <= r2
            })
            .collect();
        Ok(StructuringElement { width: side, height: side, on, rect: false })
    }

    /// An arbitrary element from a row-major boolean window.
    ///
    /// # Errors
    /// [`VisionError::InvalidParameter`] for a bad size or a length mismatch.
    pub fn from_mask(width: usize, height: usize, on: Vec<bool>) -> Result<Self, VisionError> {
        Self::check(width, height)?;
        if on.len() != width * height {
            return Err(VisionError::InvalidParameter {
                operation: "StructuringElement::from_mask",
                name: "on.len()",
                value: on.len().to_string(),
            });
        }
        let rect = on.iter().all(|&b| b);
        Ok(StructuringElement { width, height, on, rect })
    }

    fn check(width: usize, height: usize) -> Result<(), VisionError> {
        if width == 0 || height == 0 || width > MAX_ELEMENT_SIDE || height > MAX_ELEMENT_SIDE {
            return Err(VisionError::InvalidParameter {
                operation: "StructuringElement",
                name: "size",
                value: format!("{width}x{height}"),
            });
        }
        Ok(())
    }

    fn offsets(&self) -> Vec<(isize, isize)> {
        let (ax, ay) = ((self.width / 2) as isize, (self.height / 2) as isize);
        (0..self.width * self.height)
            .filter(|&i| self.on[i])
            .map(|i| ((i % self.width) as isize - ax, (i / self.width) as isize - ay))
            .collect()
    }
}

#[derive(Clone, Copy)]
enum Op {
    Min,
    Max,
}

fn apply(op: Op, a: u8, b: u8) -> u8 {
    match op {
        Op::Min => a.min(b),
        Op::Max => a.max(b),
    }
}

/// 1-D running min/max along rows (`horizontal`) or columns over a window
/// `[-before, +after]`, replicated border.
fn pass_1d(src: &Image<u8>, op: Op, before: usize, after: usize, horizontal: bool) -> Image<u8> {
    let (w, h, c) = (src.width(), src.height(), src.channels());
    let mut dst = Image::zeros_like(src);
    let d = dst.data_mut();
    let s = src.data();
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let (pos, n) = if horizontal { (x, w) } else { (y, h) };
                let lo = pos.saturating_sub(before);
                let hi = (pos + after).min(n - 1);
                let mut v = s[(y * w + x) * c + ch];
                for q in lo..=hi {
                    let (xx, yy) = if horizontal { (q, y) } else { (x, q) };
                    v = apply(op, v, s[(yy * w + xx) * c + ch]);
                }
                d[(y * w + x) * c + ch] = v;
            }
        }
    }
    dst
}

fn morph(src: &Image<u8>, element: &StructuringElement, op: Op, iterations: usize) -> Image<u8> {
    let mut cur = src.clone();
    for _ in 0..iterations {
        cur = if element.rect {
            // Dilation reflects the element about its anchor; for an odd rectangle that is
            // the same window, for an even one the anchor side swaps.
            let (bx, ax) = match op {
                Op::Min => (element.width / 2, element.width - 1 - element.width / 2),
                Op::Max => (element.width - 1 - element.width / 2, element.width / 2),
            };
            let (by, ay) = match op {
                Op::Min => (element.height / 2, element.height - 1 - element.height / 2),
                Op::Max => (element.height - 1 - element.height / 2, element.height / 2),
            };
            let tmp = pass_1d(&cur, op, bx, ax, true);
            pass_1d(&tmp, op, by, ay, false)
        } else {
            general(&cur, element, op)
        };
    }
    cur
}

fn general(src: &Image<u8>, element: &StructuringElement, op: Op) -> Image<u8> {
    let (w, h, c) = (src.width(), src.height(), src.channels());
    let offs = element.offsets();
    let sign = match op {
        Op::Min => 1,
        Op::Max => -1,
    };
    let mut dst = Image::zeros_like(src);
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let mut v = match op {
                    Op::Min => u8::MAX,
                    Op::Max => 0,
                };
                for &(dx, dy) in &offs {
                    let xx = x as isize + sign * dx;
                    let yy = y as isize + sign * dy;
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        v = apply(op, v, src.data()[(yy as usize * w + xx as usize) * c + ch]);
                    }
                }
                dst.data_mut()[(y * w + x) * c + ch] = v;
            }
        }
    }
    dst
}

/// Erosion (`cv::erode(src, dst, element, Point(-1,-1), iterations, BORDER_REPLICATE)`):
/// the minimum over the element placed at each pixel.
pub fn erode(src: &Image<u8>, element: &StructuringElement, iterations: usize) -> Image<u8> {
    morph(src, element, Op::Min, iterations)
}

/// Dilation (`cv::dilate`): the maximum over the element placed at each pixel.
pub fn dilate(src: &Image<u8>, element: &StructuringElement, iterations: usize) -> Image<u8> {
    morph(src, element, Op::Max, iterations)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(n: usize, lo: usize, hi: usize) -> Image<u8> {
        let mut im = Image::<u8>::zeros(n, n, 1).unwrap();
        for y in lo..hi {
            for x in lo..hi {
                im.set(x, y, 0, 255);
            }
        }
        im
    }

    #[test]
    fn rect_erode_dilate_square() {
        let im = square(10, 3, 7);
        let k = StructuringElement::rect(3, 3).unwrap();
        let e = erode(&im, &k, 1);
        assert_eq!(e, square(10, 4, 6));
        let d = dilate(&im, &k, 1);
        assert_eq!(d, square(10, 2, 8));
        assert_eq!(dilate(&im, &k, 2), square(10, 1, 9));
        // The general path agrees with the separable one.
        let g = StructuringElement::from_mask(3, 3, vec![true; 9]).unwrap();
        assert_eq!(general(&im, &g, Op::Max), d);
        assert_eq!(general(&im, &g, Op::Min), e);
    }

    #[test]
    fn disk_dilation_of_a_point() {
        let mut im = Image::<u8>::zeros(9, 9, 1).unwrap();
        im.set(4, 4, 0, 1);
        let d = dilate(&im, &StructuringElement::disk(2).unwrap(), 1);
        let count = d.data().iter().filter(|&&v| v == 1).count();
        assert_eq!(count, 13); // lattice points with dx²+dy² ≤ 4
        assert_eq!(d.get(6, 4, 0), Some(1));
        assert_eq!(d.get(6, 5, 0), Some(0));
        assert!(StructuringElement::rect(0, 3).is_err());
    }
}
