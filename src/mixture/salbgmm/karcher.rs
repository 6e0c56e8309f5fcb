//! Karcher (Fréchet) means on SO(3) and seeded geodesic k-means, the SO(3) counterparts of
//! the data mean and the k-means initializer of the Euclidean BGMM.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;

use crate::geometry::lie::{exp_at, geodesic_distance, log_at};
use crate::mixture::bgmm::kmeans::kmeans_plus_plus_seeds;

/// Gauss–Newton steps of the Karcher mean stop below this step norm (rad).
pub const KARCHER_TOL_RAD: f64 = 1e-12;
/// At most this many Karcher steps.
pub const KARCHER_MAX_ITER: usize = 50;
/// At most this many Lloyd iterations of geodesic k-means.
pub const GEODESIC_KMEANS_MAX_ITER: usize = 100;

/// Chordal starting point: the sign-aligned quaternion average, weighted.
fn chordal_mean(rots: &[Rotation3<f64>], weights: Option<&[f64]>) -> Rotation3<f64> {
    let Some(first) = rots.first() else {
        return Rotation3::identity();
    };
    let q0 = UnitQuaternion::from_rotation_matrix(first);
    let mut acc = nalgebra::Vector4::zeros();
    for (i, r) in rots.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        let q = UnitQuaternion::from_rotation_matrix(r);
        let c = q.coords;
        let s = if c.dot(&q0.coords) < 0.0 { -1.0 } else { 1.0 };
        acc += c * (s * w);
    }
    if acc.norm() < 1e-300 {
        return *first;
    }
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(acc)).to_rotation_matrix()
}

/// Weighted Karcher mean `argmin_m Σ w_i d(m, R_i)²` by `m ← Exp_m(Σ w Log_m R_i / Σ w)`,
/// started from the chordal mean. Uniform weights when `weights` is `None`.
pub fn karcher_mean(rots: &[Rotation3<f64>], weights: Option<&[f64]>) -> Rotation3<f64> {
    let mut m = chordal_mean(rots, weights);
    let total: f64 = weights.map_or(rots.len() as f64, |w| w.iter().sum());
    if total <= 0.0 {
        return m;
    }
    for _ in 0..KARCHER_MAX_ITER {
        let mut step = Vector3::zeros();
        for (i, r) in rots.iter().enumerate() {
            step += log_at(&m, r) * weights.map_or(1.0, |w| w[i]);
        }
        step /= total;
        m = exp_at(&m, &step);
        if step.norm() < KARCHER_TOL_RAD {
            break;
        }
    }
    m
}

/// Result of [`geodesic_kmeans`].
#[derive(Debug, Clone)]
pub struct GeodesicKMeans {
    /// Label in `0..k` of every rotation.
    pub labels: Vec<usize>,
    /// Cluster centres (Karcher means of their members).
    pub centers: Vec<Rotation3<f64>>,
}

/// Seeded k-means on SO(3) with the squared geodesic distance: greedy k-means++ seeding
/// (`2 + ln k` trials), Lloyd with Karcher-mean centres until the labels stop changing.
/// Duplicates and `n < k` are fine (empty clusters keep their seed).
pub fn geodesic_kmeans(rots: &[Rotation3<f64>], k: usize, rng: &mut ChaCha8Rng) -> GeodesicKMeans {
    let n = rots.len();
    let mut centers = Vec::with_capacity(k);
    if n == 0 || k == 0 {
        return GeodesicKMeans { labels: vec![0; n], centers: vec![Rotation3::identity(); k] };
    }
    let seeds = kmeans_plus_plus_seeds(n, k, rng, |i, out| {
        for (d, r) in out.iter_mut().zip(rots) {
            *d = geodesic_distance(&rots[i], r).powi(2);
        }
    });
    centers.extend(seeds.iter().map(|&i| rots[i]));
    let mut labels = vec![usize::MAX; n];
    for _ in 0..GEODESIC_KMEANS_MAX_ITER {
        let mut changed = false;
        for (i, r) in rots.iter().enumerate() {
            let mut best = (f64::INFINITY, 0);
            for (c, m) in centers.iter().enumerate() {
                let d = geodesic_distance(m, r);
                if d < best.0 {
                    best = (d, c);
                }
            }
            if labels[i] != best.1 {
                labels[i] = best.1;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        for (c, center) in centers.iter_mut().enumerate() {
            let members: Vec<Rotation3<f64>> =
                rots.iter().zip(&labels).filter(|(_, &l)| l == c).map(|(r, _)| *r).collect();
            if !members.is_empty() {
                *center = karcher_mean(&members, None);
            }
        }
    }
    GeodesicKMeans { labels, centers }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::lie::so3_exp;
    use rand::SeedableRng;

    #[test]
    fn karcher_mean_across_pi() {
        // Rotations about x at π ± 0.1: the mean is the half-turn, although rotation vectors
        // of the two sit at opposite ends of the ball.
        let a = so3_exp(&Vector3::new(std::f64::consts::PI - 0.1, 0.0, 0.0));
        let b = so3_exp(&Vector3::new(-(std::f64::consts::PI - 0.1), 0.0, 0.0));
        let m = karcher_mean(&[a, b], None);
        let half = so3_exp(&Vector3::new(std::f64::consts::PI, 0.0, 0.0));
        assert!(geodesic_distance(&m, &half) < 1e-9);
    }

    #[test]
    fn kmeans_two_groups() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut rots = Vec::new();
        for i in 0..10 {
            rots.push(so3_exp(&Vector3::new(0.01 * i as f64, 0.0, 0.0)));
            rots.push(so3_exp(&Vector3::new(0.0, 2.0 + 0.01 * i as f64, 0.0)));
        }
        let km = geodesic_kmeans(&rots, 2, &mut rng);
        for i in 0..10 {
            assert_eq!(km.labels[2 * i], km.labels[0]);
            assert_eq!(km.labels[2 * i + 1], km.labels[1]);
        }
        assert_ne!(km.labels[0], km.labels[1]);
    }
}
