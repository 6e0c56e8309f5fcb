//! Connected components of a binary image (nonzero = foreground).

use super::image::{require_channels, Image};
use super::VisionError;

/// Pixel adjacency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// Edge neighbours only.
    Four,
    /// Edge and corner neighbours.
    Eight,
}

/// Result of [`connected_components`].
#[derive(Debug, Clone)]
pub struct Components {
    /// Label per pixel: 0 = background, 1..=count in raster order of each component's first
    /// pixel (the order `cv::connectedComponents` produces).
    pub labels: Image<u32>,
    /// Number of foreground components.
    pub count: u32,
    /// Pixel count of component `k` at index `k - 1`.
    pub areas: Vec<usize>,
}

/// Labels the connected foreground regions of a one-channel image.
///
/// # Errors
/// [`VisionError::Channels`] for a multi-channel input.
pub fn connected_components(
    src: &Image<u8>,
    connectivity: Connectivity,
) -> Result<Components, VisionError> {
    require_channels(src, "connected_components", 1)?;
    let (w, h) = (src.width(), src.height());
    let mut labels: Image<u32> = Image::zeros_like(src);
    let mut areas = Vec::new();
    let mut stack = Vec::new();
    let neigh: &[(isize, isize)] = match connectivity {
        Connectivity::Four => &[(1, 0), (-1, 0), (0, 1), (0, -1)],
        Connectivity::Eight => {
            &[(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
        }
    };
    let fg = src.data();
    let mut count = 0u32;
    for start in 0..w * h {
        if fg[start] == 0 || labels.data()[start] != 0 {
            continue;
        }
        count += 1;
        let mut area = 0usize;
        labels.data_mut()[start] = count;
        stack.push(start);
        while let Some(p) = stack.pop() {
            area += 1;
            let (x, y) = ((p % w) as isize, (p / w) as isize);
            for &(dx, dy) in neigh {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
                    continue;
                }
                let q = ny as usize * w + nx as usize;
                if fg[q] != 0 && labels.data()[q] == 0 {
                    labels.data_mut()[q] = count;
                    stack.push(q);
                }
            }
        }
        areas.push(area);
    }
    Ok(Components { labels, count, areas })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_pixels_join_only_with_eight_connectivity() {
        // 1 0 0 1
        // 0 1 0 1
        // 0 0 0 0
        let im = Image::from_vec(4, 3, 1, vec![1u8, 0, 0, 1, 0, 1, 0, 1, 0, 0, 0, 0]).unwrap();
        let c4 = connected_components(&im, Connectivity::Four).unwrap();
        assert_eq!(c4.count, 3);
        assert_eq!(c4.labels.data(), &[1, 0, 0, 2, 0, 3, 0, 2, 0, 0, 0, 0]);
        assert_eq!(c4.areas, vec![1, 2, 1]);
        let c8 = connected_components(&im, Connectivity::Eight).unwrap();
        assert_eq!(c8.count, 2);
        assert_eq!(c8.labels.data(), &[1, 0, 0, 2, 0, 1, 0, 2, 0, 0, 0, 0]);
        assert!(connected_components(&Image::zeros(2, 2, 3).unwrap(), Connectivity::Four).is_err());
    }
}
