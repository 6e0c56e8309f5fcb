//! The window Chamfer error e_i of paper §III-C: the Chamfer distance, inside one crop
//! window, between the rendered points of the perturbed pose set Tⁱ and of T⁰. Points are the
//! window's rendered depth pixels back-projected with the camera intrinsics (every object
//! rendered in the window, so an object that did not move contributes zero distances);
//! distances are plain L2 (not squared) and the two directed means are added, as Chen et al.'s
//! CD (reference/algorithms.md §1), in metres.

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::geometry::Intrinsics;
use crate::render::CropWindow;

/// Camera-frame points of the rendered pixels of a window-sized depth buffer (metres; 0 =
/// nothing rendered), in scan order. Pixel `(x, y)` of the window is full-image pixel
/// `(x0 + x, y0 + y)`.
pub fn window_points(k: &Intrinsics, window: &CropWindow, depth_m: &[f32]) -> Vec<[f64; 3]> {
    let w = window.width as usize;
    depth_m
        .iter()
        .enumerate()
        .filter(|(_, &z)| z > 0.0)
        .map(|(i, &z)| {
            let u = f64::from(window.x0) + (i % w) as f64;
            let v = f64::from(window.y0) + (i / w) as f64;
            let p = k.deproject(u, v, f64::from(z));
            [p.x, p.y, p.z]
        })
        .collect()
}

/// A point set with its kd-tree, for repeated nearest-neighbour queries.
pub struct PointCloud {
    points: Vec<[f64; 3]>,
    tree: ImmutableKdTree<f64, 3>,
}

impl std::fmt::Debug for PointCloud {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointCloud").field("points", &self.points.len()).finish()
    }
}

impl PointCloud {
    /// Indexes `points`; `None` when there are none.
    pub fn new(points: Vec<[f64; 3]>) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let tree = ImmutableKdTree::new_from_slice(&points);
        Some(Self { points, tree })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false (an empty cloud cannot be built).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Mean over this cloud's points of the distance to the nearest point of `other`, metres.
    pub fn mean_distance_to(&self, other: &PointCloud) -> f64 {
        let sum: f64 = self
            .points
            .iter()
            .map(|p| other.tree.nearest_one::<SquaredEuclidean>(p).distance.sqrt())
            .sum();
        sum / self.points.len() as f64
    }

    /// Symmetric Chamfer distance `mean_a min_b ‖a − b‖ + mean_b min_a ‖b − a‖`, metres.
    pub fn chamfer(&self, other: &PointCloud) -> f64 {
        self.mean_distance_to(other) + other.mean_distance_to(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_of_a_shifted_set_is_twice_the_shift_when_nothing_overlaps() {
        let a: Vec<[f64; 3]> = (0..10).map(|i| [f64::from(i), 0.0, 1.0]).collect();
        let b: Vec<[f64; 3]> = a.iter().map(|p| [p[0], p[1] + 0.25, p[2]]).collect();
        let (ca, cb) = (PointCloud::new(a.clone()).unwrap(), PointCloud::new(b).unwrap());
        assert!((ca.chamfer(&cb) - 0.5).abs() < 1e-12);
        assert_eq!(ca.chamfer(&PointCloud::new(a).unwrap()), 0.0);
        assert!(PointCloud::new(Vec::new()).is_none());
    }

    #[test]
    fn window_points_back_project_the_window_pixels() {
        let k = Intrinsics::new(100.0, 100.0, 10.0, 10.0, 20, 20).unwrap();
        let win = CropWindow { x0: 10, y0: 10, width: 2, height: 2 };
        let pts = window_points(&k, &win, &[0.0, 2.0, 0.0, 1.0]);
        assert_eq!(pts.len(), 2);
        // Pixel (1, 0) of the window is image pixel (11, 10): x = (11 − 10)/100 · 2.
        assert!((pts[0][0] - 0.02).abs() < 1e-12 && pts[0][1].abs() < 1e-12);
        assert!((pts[1][1] - 0.01).abs() < 1e-12 && pts[1][2] == 1.0);
    }
}
