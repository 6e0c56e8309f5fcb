//! Seeded k-means (greedy k-means++ seeding, then Lloyd iterations), the initializer of
//! scikit-learn's `init_params='kmeans'`: one-hot responsibilities from the labels.
//!
//! Data are column-major (`cols[j][n]` = coordinate `j` of sample `n`) so the distance loops
//! run over contiguous memory.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Lloyd stops when the summed squared centre shift falls below this fraction of the mean
/// per-coordinate data variance (scikit-learn's `tol=1e-4` convention).
pub const KMEANS_REL_TOL: f64 = 1e-4;
/// At most this many Lloyd iterations (scikit-learn's `max_iter=300`).
pub const KMEANS_MAX_ITER: usize = 300;

/// Labels in `0..k` for each of the `n` samples.
pub fn kmeans_labels(cols: &[Vec<f64>], n: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let d = cols.len();
    let mut centers = seed_plus_plus(cols, n, k, rng);
    let mut labels = vec![0usize; n];
    let mut best = vec![f64::INFINITY; n];
    let mut dist = vec![0.0; n];
    let mut sums = vec![0.0; k * d];
    let mut counts = vec![0.0; k];
    let tol = KMEANS_REL_TOL * mean_variance(cols, n);
    for iter in 0..KMEANS_MAX_ITER {
        best.iter_mut().for_each(|b| *b = f64::INFINITY);
        let mut changed = false;
        for c in 0..k {
            sq_dist_to(cols, &centers[c * d..(c + 1) * d], &mut dist);
            for i in 0..n {
                if dist[i] < best[i] {
                    best[i] = dist[i];
                    if labels[i] != c {
                        labels[i] = c;
                        changed = true;
                    }
                }
            }
        }
        if iter > 0 && !changed {
            break;
        }
        sums.iter_mut().for_each(|s| *s = 0.0);
        counts.iter_mut().for_each(|s| *s = 0.0);
        for i in 0..n {
            let c = labels[i];
            counts[c] += 1.0;
            for j in 0..d {
                sums[c * d + j] += cols[j][i];
            }
        }
        let mut shift = 0.0;
        for c in 0..k {
            // An empty cluster keeps its centre (its component starts with N_k = 10·eps).
            if counts[c] > 0.0 {
                for j in 0..d {
                    let new = sums[c * d + j] / counts[c];
                    shift += (new - centers[c * d + j]).powi(2);
                    centers[c * d + j] = new;
                }
            }
        }
        if shift <= tol {
            // Final assignment to the moved centres.
            best.iter_mut().for_each(|b| *b = f64::INFINITY);
            for c in 0..k {
                sq_dist_to(cols, &centers[c * d..(c + 1) * d], &mut dist);
                for i in 0..n {
                    if dist[i] < best[i] {
                        best[i] = dist[i];
                        labels[i] = c;
                    }
                }
            }
            break;
        }
    }
    labels
}

fn mean_variance(cols: &[Vec<f64>], n: usize) -> f64 {
    if cols.is_empty() || n == 0 {
        return 0.0;
    }
    let mut total = 0.0;
    for col in cols {
        let mean = col.iter().sum::<f64>() / n as f64;
        total += col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    }
    total / cols.len() as f64
}

fn sq_dist_to(cols: &[Vec<f64>], center: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|o| *o = 0.0);
    for (col, &c) in cols.iter().zip(center) {
        for (o, &v) in out.iter_mut().zip(col) {
            let diff = v - c;
            *o += diff * diff;
        }
    }
}

/// Greedy k-means++ (Arthur & Vassilvitskii; `2 + ln k` local trials as scikit-learn): the
/// first centre uniformly, each next one drawn ∝ D² among the trials, keeping the trial that
/// lowers the potential most. With duplicate points (potential 0) it draws uniformly.
/// `sq_dist_from(i, out)` writes the squared distance of every point to point `i`; the
/// result holds the indices of the `k` seeds (shared by Euclidean and geodesic k-means).
pub(crate) fn kmeans_plus_plus_seeds(
    n: usize,
    k: usize,
    rng: &mut ChaCha8Rng,
    mut sq_dist_from: impl FnMut(usize, &mut [f64]),
) -> Vec<usize> {
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let mut seeds = Vec::with_capacity(k);
    seeds.push(rng.random_range(0..n));
    let mut closest = vec![0.0; n];
    sq_dist_from(seeds[0], &mut closest);
    let trials = 2 + (k as f64).ln().floor() as usize;
    let mut dist = vec![0.0; n];
    let mut best_dist = vec![0.0; n];
    while seeds.len() < k {
        let potential: f64 = closest.iter().sum();
        let mut best = (f64::INFINITY, 0usize);
        for _ in 0..trials {
            let idx = if potential > 0.0 {
                let target = rng.random::<f64>() * potential;
                let mut acc = 0.0;
                let mut pick = n - 1;
                for (i, &p) in closest.iter().enumerate() {
                    acc += p;
                    if acc > target {
                        pick = i;
                        break;
                    }
                }
                pick
            } else {
                rng.random_range(0..n)
            };
            sq_dist_from(idx, &mut dist);
            let pot: f64 = dist.iter().zip(&closest).map(|(a, b)| a.min(*b)).sum();
            if pot < best.0 {
                best = (pot, idx);
                best_dist.copy_from_slice(&dist);
            }
        }
        seeds.push(best.1);
        for (cl, b) in closest.iter_mut().zip(&best_dist) {
            *cl = cl.min(*b);
        }
    }
    seeds
}

/// k-means++ seeds of the columns as a row-major `k × d` centre array.
fn seed_plus_plus(cols: &[Vec<f64>], n: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let d = cols.len();
    let mut point = vec![0.0; d];
    let seeds = kmeans_plus_plus_seeds(n, k, rng, |i, out| {
        for (p, col) in point.iter_mut().zip(cols) {
            *p = col[i];
        }
        sq_dist_to(cols, &point, out);
    });
    let mut centers = vec![0.0; k * d];
    for (c, &idx) in seeds.iter().enumerate() {
        for j in 0..d {
            centers[c * d + j] = cols[j][idx];
        }
    }
    centers
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn separates_two_blobs_and_handles_duplicates() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> =
            (0..40).map(|i| if i < 20 { 0.0 } else { 10.0 } + 0.01 * i as f64).collect();
        let labels = kmeans_labels(&[xs], 40, 2, &mut rng);
        assert!(labels[..20].iter().all(|&l| l == labels[0]));
        assert!(labels[20..].iter().all(|&l| l == labels[20]));
        assert_ne!(labels[0], labels[20]);
        // All identical, more clusters than points: no panic, valid labels.
        let same = vec![vec![1.0; 3], vec![2.0; 3]];
        let labels = kmeans_labels(&same, 3, 5, &mut rng);
        assert!(labels.iter().all(|&l| l < 5));
    }
}
