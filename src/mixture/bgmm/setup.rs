//! Input validation, priors and initial responsibilities of the BGMM (shared with SaL-BGMM).

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::vb::{self, Prior};
use super::{kmeans, BgmmError, BgmmInit, BgmmParams, MAX_RESPONSIBILITY_CELLS};

pub(crate) fn check_finite(data: &DMatrix<f64>) -> Result<(), BgmmError> {
    for j in 0..data.ncols() {
        for i in 0..data.nrows() {
            let v = data[(i, j)];
            if !v.is_finite() {
                return Err(BgmmError::NonFinite { sample: i, coord: j, value: v });
            }
        }
    }
    Ok(())
}

pub(crate) fn columns(data: &DMatrix<f64>) -> Vec<&[f64]> {
    let n = data.nrows();
    data.as_slice().chunks_exact(n.max(1)).take(data.ncols()).collect()
}

/// Data mean and covariance (ddof = 1, zeros for one sample), `reg_covar·I` added when the
/// covariance is not positive definite.
pub(crate) fn mean_and_cov_prior(cols: &[&[f64]], reg_covar: f64) -> (Vec<f64>, Vec<f64>) {
    let d = cols.len();
    let n = cols.first().map_or(0, |c| c.len());
    let mean: Vec<f64> = cols.iter().map(|c| c.iter().sum::<f64>() / n.max(1) as f64).collect();
    let mut cov = vec![0.0; d * d];
    if n >= 2 {
        for i in 0..d {
            for j in 0..=i {
                let s: f64 = cols[i]
                    .iter()
                    .zip(cols[j])
                    .map(|(a, b)| (a - mean[i]) * (b - mean[j]))
                    .sum::<f64>()
                    / (n - 1) as f64;
                cov[i * d + j] = s;
                cov[j * d + i] = s;
            }
        }
    }
    regularize_if_singular(&mut cov, d, reg_covar);
    (mean, cov)
}

/// Adds `reg·I` to a symmetric matrix that is not positive definite.
pub(crate) fn regularize_if_singular(cov: &mut [f64], d: usize, reg: f64) {
    let mut l = vec![0.0; d * d];
    let mut li = vec![0.0; d * d];
    if vb::cholesky_inverse(cov, d, &mut l, &mut li).is_none() {
        for i in 0..d {
            cov[i * d + i] += reg;
        }
    }
}

/// Validated prior hyper-parameters shared by the Euclidean and SO(3) fits.
pub(crate) fn build_prior(
    params: &BgmmParams,
    d: usize,
    data_cov: Vec<f64>,
) -> Result<Prior, BgmmError> {
    let k = params.n_components;
    let alpha0 = params.weight_concentration_prior.unwrap_or(1.0 / k as f64);
    let beta0 = params.mean_precision_prior.unwrap_or(1.0);
    let nu0 = params.degrees_of_freedom_prior.unwrap_or(d as f64);
    let positive = |name: &'static str, v: f64| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(BgmmError::InvalidParam { name, value: v, reason: "must be positive and finite" })
        }
    };
    positive("weight_concentration_prior", alpha0)?;
    positive("mean_precision_prior", beta0)?;
    positive("reg_covar", params.reg_covar)?;
    if params.tol.is_nan() || params.tol < 0.0 {
        return Err(BgmmError::InvalidParam {
            name: "tol",
            value: params.tol,
            reason: "must be ≥ 0",
        });
    }
    if nu0.is_nan() || nu0 <= d as f64 - 1.0 || !nu0.is_finite() {
        return Err(BgmmError::InvalidParam {
            name: "degrees_of_freedom_prior",
            value: nu0,
            reason: "must exceed D − 1",
        });
    }
    let cov0 = match &params.covariance_prior {
        None => data_cov,
        Some(m) => {
            if m.nrows() != d || m.ncols() != d {
                return Err(BgmmError::DimensionMismatch {
                    what: "covariance_prior",
                    expected: d,
                    got: m.nrows(),
                });
            }
            check_finite(m)?;
            let mut c = vec![0.0; d * d];
            for i in 0..d {
                for j in 0..d {
                    c[i * d + j] = m[(i, j)];
                }
            }
            let (mut l, mut li) = (vec![0.0; d * d], vec![0.0; d * d]);
            if vb::cholesky_inverse(&c, d, &mut l, &mut li).is_none() {
                return Err(BgmmError::InvalidParam {
                    name: "covariance_prior",
                    value: f64::NAN,
                    reason: "must be symmetric positive definite",
                });
            }
            c
        }
    };
    Ok(Prior { alpha0, beta0, nu0, cov0 })
}

/// Initial responsibilities, component-major (`resp[k·n + i]`).
pub(crate) fn initial_resp(
    cols: &[&[f64]],
    n: usize,
    params: &BgmmParams,
) -> Result<Vec<f64>, BgmmError> {
    let k = params.n_components;
    let mut resp = vec![0.0; k * n];
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    match &params.init {
        BgmmInit::KMeans => {
            let owned: Vec<Vec<f64>> = cols.iter().map(|c| c.to_vec()).collect();
            let labels = kmeans::kmeans_labels(&owned, n, k, &mut rng);
            for (i, &l) in labels.iter().enumerate() {
                resp[l * n + i] = 1.0;
            }
        }
        BgmmInit::Random => {
            for i in 0..n {
                let mut s = 0.0;
                for c in 0..k {
                    let v = rng.random::<f64>();
                    resp[c * n + i] = v;
                    s += v;
                }
                for c in 0..k {
                    resp[c * n + i] /= s;
                }
            }
        }
        BgmmInit::Responsibilities(m) => {
            if m.nrows() != n || m.ncols() != k {
                return Err(BgmmError::DimensionMismatch {
                    what: "initial responsibilities (rows = samples, cols = components)",
                    expected: n * k,
                    got: m.nrows() * m.ncols(),
                });
            }
            check_finite(m)?;
            for i in 0..n {
                let s: f64 = (0..k).map(|c| m[(i, c)].max(0.0)).sum();
                for c in 0..k {
                    resp[c * n + i] = if s > 0.0 { m[(i, c)].max(0.0) / s } else { 1.0 / k as f64 };
                }
            }
        }
    }
    Ok(resp)
}

/// Shape checks common to both fits.
pub(crate) fn check_shape(n: usize, d: usize, k: usize) -> Result<(), BgmmError> {
    if n == 0 {
        return Err(BgmmError::Empty);
    }
    if d == 0 {
        return Err(BgmmError::ZeroDimension);
    }
    if k == 0 {
        return Err(BgmmError::ZeroComponents);
    }
    if n.saturating_mul(k) > MAX_RESPONSIBILITY_CELLS {
        return Err(BgmmError::TooLarge {
            samples: n,
            components: k,
            max: MAX_RESPONSIBILITY_CELLS,
        });
    }
    Ok(())
}
