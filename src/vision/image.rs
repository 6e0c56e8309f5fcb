//! A row-major, channel-interleaved image (OpenCV `Mat` layout without padding).

use super::VisionError;

/// Largest number of samples (`width·height·channels`) an image may hold: 2²⁸ (a 16k×16k
/// RGB image fits); larger requests are refused rather than allocated.
pub const MAX_SAMPLES: usize = 1 << 28;

/// A `width × height` image with `channels` interleaved samples per pixel, rows contiguous.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<T> {
    width: usize,
    height: usize,
    channels: usize,
    data: Vec<T>,
}

/// An integer pixel position (x = column, y = row).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Pixel {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
}

/// An axis-aligned rectangle in pixels: columns `x..x+width`, rows `y..y+height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

impl Roi {
    /// The rectangle grown by `margin` on every side, clipped to a `width × height` image.
    pub fn expanded_clipped(&self, margin: usize, width: usize, height: usize) -> Roi {
        let x0 = self.x.saturating_sub(margin).min(width);
        let y0 = self.y.saturating_sub(margin).min(height);
        let x1 = (self.x + self.width + margin).min(width);
        let y1 = (self.y + self.height + margin).min(height);
        Roi { x: x0, y: y0, width: x1.saturating_sub(x0), height: y1.saturating_sub(y0) }
    }
}

fn check_size(width: usize, height: usize, channels: usize) -> Result<usize, VisionError> {
    let n = width.checked_mul(height).and_then(|n| n.checked_mul(channels));
    match n {
        Some(n) if width > 0 && height > 0 && channels > 0 && n <= MAX_SAMPLES => Ok(n),
        _ => Err(VisionError::InvalidSize { width, height, channels, max_samples: MAX_SAMPLES }),
    }
}

impl<T: Copy + Default> Image<T> {
    /// An image filled with `T::default()` (zero).
    ///
    /// # Errors
    /// [`VisionError::InvalidSize`] for a zero or too large size.
    pub fn zeros(width: usize, height: usize, channels: usize) -> Result<Self, VisionError> {
        let n = check_size(width, height, channels)?;
        Ok(Image { width, height, channels, data: vec![T::default(); n] })
    }

    /// Wraps an interleaved buffer.
    ///
    /// # Errors
    /// [`VisionError::InvalidSize`] or [`VisionError::DataLength`].
    pub fn from_vec(
        width: usize,
        height: usize,
        channels: usize,
        data: Vec<T>,
    ) -> Result<Self, VisionError> {
        let expected = check_size(width, height, channels)?;
        if data.len() != expected {
            return Err(VisionError::DataLength {
                width,
                height,
                channels,
                expected,
                actual: data.len(),
            });
        }
        Ok(Image { width, height, channels, data })
    }

    /// An image of the same size and channel count, zero-filled.
    pub fn zeros_like<U: Copy + Default>(other: &Image<U>) -> Self {
        Image {
            width: other.width,
            height: other.height,
            channels: other.channels,
            data: vec![T::default(); other.data.len()],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Interleaved channels per pixel.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// All samples, row-major, interleaved.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// All samples, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the image, returning its buffer.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Row `y` (`width·channels` samples). Panics if `y >= height` (indexing).
    pub fn row(&self, y: usize) -> &[T] {
        let s = self.width * self.channels;
        &self.data[y * s..(y + 1) * s]
    }

    /// Row `y`, mutable.
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        let s = self.width * self.channels;
        &mut self.data[y * s..(y + 1) * s]
    }

    /// Sample at (x, y, channel c), `None` outside the image.
    pub fn get(&self, x: usize, y: usize, c: usize) -> Option<T> {
        if x < self.width && y < self.height && c < self.channels {
            self.data.get((y * self.width + x) * self.channels + c).copied()
        } else {
            None
        }
    }

    /// Sets the sample at (x, y, c); ignored outside the image.
    pub fn set(&mut self, x: usize, y: usize, c: usize, value: T) {
        if x < self.width && y < self.height && c < self.channels {
            let i = (y * self.width + x) * self.channels + c;
            self.data[i] = value;
        }
    }

    /// Same size?
    pub fn same_size<U>(&self, other: &Image<U>) -> bool {
        self.width == other.width && self.height == other.height
    }

    /// A copy of the rectangle `roi` (clipped to the image).
    ///
    /// # Errors
    /// [`VisionError::InvalidSize`] if the clipped rectangle is empty.
    pub fn crop(&self, roi: Roi) -> Result<Self, VisionError> {
        let x1 = (roi.x + roi.width).min(self.width);
        let y1 = (roi.y + roi.height).min(self.height);
        let w = x1.saturating_sub(roi.x);
        let h = y1.saturating_sub(roi.y);
        let mut out = Image::zeros(w, h, self.channels)?;
        let c = self.channels;
        for y in 0..h {
            let src = &self.row(roi.y + y)[roi.x * c..x1 * c];
            out.row_mut(y).copy_from_slice(src);
        }
        Ok(out)
    }
}

/// Returns `Ok(())` if `image` has `expected` channels.
pub(crate) fn require_channels<T>(
    image: &Image<T>,
    operation: &'static str,
    expected: usize,
) -> Result<(), VisionError> {
    if image.channels == expected {
        Ok(())
    } else {
        Err(VisionError::Channels { operation, expected, actual: image.channels })
    }
}

/// Returns `Ok(())` if the two images have the same width and height.
pub(crate) fn require_same_size<T, U>(
    a: &Image<T>,
    b: &Image<U>,
    operation: &'static str,
) -> Result<(), VisionError> {
    if a.width == b.width && a.height == b.height {
        Ok(())
    } else {
        Err(VisionError::SizeMismatch {
            operation,
            width: a.width,
            height: a.height,
            other_width: b.width,
            other_height: b.height,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn construction_checks() {
        assert!(Image::<u8>::zeros(0, 3, 1).is_err());
        assert!(Image::<u8>::zeros(1 << 20, 1 << 20, 3).is_err());
        assert!(matches!(
            Image::from_vec(2, 2, 1, vec![0u8; 3]),
            Err(VisionError::DataLength { expected: 4, actual: 3, .. })
        ));
        let mut im = Image::from_vec(3, 2, 2, (0u8..12).collect()).unwrap();
        assert_eq!(im.get(1, 1, 1), Some(9));
        assert_eq!(im.get(3, 0, 0), None);
        im.set(2, 0, 0, 100);
        assert_eq!(im.row(0), &[0, 1, 2, 3, 100, 5]);
        let c = im.crop(Roi { x: 1, y: 1, width: 5, height: 5 }).unwrap();
        assert_eq!((c.width(), c.height()), (2, 1));
        assert_eq!(c.data(), &[8, 9, 10, 11]);
    }

    #[test]
    fn roi_expansion_clips() {
        let r = Roi { x: 2, y: 3, width: 4, height: 4 }.expanded_clipped(5, 8, 100);
        assert_eq!(r, Roi { x: 0, y: 0, width: 8, height: 12 });
    }
}
