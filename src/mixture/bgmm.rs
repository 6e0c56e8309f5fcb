//! Variational Bayesian Gaussian mixture with full covariances (Bishop, PRML §10.2,
//! Eq. 10.46–10.77), numerically matching scikit-learn's
//! `BayesianGaussianMixture(weight_concentration_prior_type='dirichlet_distribution')`.
//!
//! Parity with scikit-learn is by construction: the same priors and defaults
//! ([`BgmmParams::default`]), the same update order (initial M-step from the initial
//! responsibilities, then E-step → M-step → lower bound per iteration), the same
//! `N_k + 10·eps`, `reg_covar` on S_k, `covariances_ = W⁻¹/ν` and the same convergence test
//! on scikit-learn's *simplified* lower bound ([`BgmmFit::lower_bound`]). The complete PRML
//! bound (10.70–10.77) of the final posterior is reported separately ([`BgmmFit::elbo`]).
//!
//! Data are `N×D` matrices (one sample per row, like scikit-learn's `X`); D is any runtime
//! dimension (D ≤ 6 take unrolled kernels). The fit allocates its buffers once; no loop
//! allocates per sample.

pub(crate) mod kmeans;
mod setup;
pub(crate) mod special;
pub(crate) mod vb;

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

pub(crate) use setup::{build_prior, check_shape, mean_and_cov_prior};
use setup::{check_finite, columns, initial_resp};
use vb::{NormScratch, Posterior, Stats};

pub use kmeans::{KMEANS_MAX_ITER, KMEANS_REL_TOL};

/// A component counts as effective (used by the data) when its weight exceeds this.
pub const EFFECTIVE_WEIGHT_THRESHOLD: f64 = 1e-2;
/// Two effective components belong to the same mode when either mean lies within this many
/// standard deviations (Mahalanobis) of the other component. Variational GMMs with a finite
/// Dirichlet prior often leave one blob split over 2–3 components (scikit-learn does the
/// same); [`BgmmFit::modes`] counts such a blob once.
pub const MODE_MERGE_SIGMA: f64 = 2.0;
/// Refuse fits whose responsibility matrix (N·K cells) would exceed this (2 GiB of f64).
pub const MAX_RESPONSIBILITY_CELLS: usize = 1 << 28;
/// `½ ln 2π`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// How the initial responsibilities are chosen (scikit-learn `init_params`).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum BgmmInit {
    /// Seeded k-means (k-means++ seeding, Lloyd), one-hot responsibilities.
    #[default]
    KMeans,
    /// Uniform random responsibilities, row-normalized.
    Random,
    /// Given `N×K` responsibilities (rows are normalized); for parity runs.
    Responsibilities(DMatrix<f64>),
}

/// Parameters of [`Bgmm::fit`]; `Default` is scikit-learn's (`n_components = 1`).
#[derive(Debug, Clone, PartialEq)]
pub struct BgmmParams {
    /// Maximum number of components K.
    pub n_components: usize,
    /// Convergence: stop when the lower bound changes by less than this (absolute).
    pub tol: f64,
    /// Added to the diagonal of every S_k.
    pub reg_covar: f64,
    /// Maximum EM iterations.
    pub max_iter: usize,
    /// Initialization.
    pub init: BgmmInit,
    /// Seed of the k-means / random initialization.
    pub seed: u64,
    /// α0; `None` → 1/K.
    pub weight_concentration_prior: Option<f64>,
    /// β0; `None` → 1.
    pub mean_precision_prior: Option<f64>,
    /// m0; `None` → data mean.
    pub mean_prior: Option<DVector<f64>>,
    /// ν0 (must exceed D − 1); `None` → D.
    pub degrees_of_freedom_prior: Option<f64>,
    /// W0⁻¹; `None` → data covariance (ddof = 1). A singular data covariance (one sample,
    /// identical or collinear samples) gets `reg_covar·I` added — scikit-learn would fail or
    /// return NaN there.
    pub covariance_prior: Option<DMatrix<f64>>,
}

impl Default for BgmmParams {
    fn default() -> Self {
        Self {
            n_components: 1,
            tol: 1e-3,
            reg_covar: 1e-6,
            max_iter: 100,
            init: BgmmInit::KMeans,
            seed: 0,
            weight_concentration_prior: None,
            mean_precision_prior: None,
            mean_prior: None,
            degrees_of_freedom_prior: None,
            covariance_prior: None,
        }
    }
}

impl BgmmParams {
    /// Defaults with `k` components.
    pub fn with_components(k: usize) -> Self {
        Self { n_components: k, ..Self::default() }
    }
}

/// Errors of the BGMM.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BgmmError {
    /// No samples.
    #[error("BGMM data is empty (0 samples)")]
    Empty,
    /// Zero columns.
    #[error("BGMM data has dimension 0")]
    ZeroDimension,
    /// K = 0.
    #[error("n_components must be at least 1")]
    ZeroComponents,
    /// N·K too large.
    #[error("{samples} samples × {components} components exceed {max} responsibility cells")]
    TooLarge {
        /// N.
        samples: usize,
        /// K.
        components: usize,
        /// The limit.
        max: usize,
    },
    /// A NaN or infinity in the input.
    #[error("non-finite value {value} at sample {sample}, coordinate {coord}")]
    NonFinite {
        /// Row.
        sample: usize,
        /// Column.
        coord: usize,
        /// The value.
        value: f64,
    },
    /// The input's dimension does not match the model or a prior.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which input.
        what: &'static str,
        /// Expected.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// A parameter outside its domain.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParam {
        /// Field name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// A covariance lost positive definiteness (should not happen with `reg_covar > 0`).
    #[error(
        "covariance of component {component} is not positive definite at iteration {iteration}"
    )]
    NotPositiveDefinite {
        /// Component.
        component: usize,
        /// Iteration (0 = initialization).
        iteration: usize,
    },
}

/// The variational BGMM (namespace of [`Bgmm::fit`]).
#[derive(Debug, Clone, Copy)]
pub struct Bgmm;

/// A fitted BGMM: scikit-learn's fitted attributes and the query methods.
#[derive(Debug, Clone)]
pub struct BgmmFit {
    post: Posterior,
    weights: Vec<f64>,
    means: Vec<DVector<f64>>,
    covariances: Vec<DMatrix<f64>>,
    precisions: Vec<DMatrix<f64>>,
    /// Cholesky factors of `covariances` (row-major, lower), for sampling.
    chol: Vec<f64>,
    /// `ln ρ` constants of the variational predictive (scikit-learn `_estimate_weighted_log_prob`).
    rho_consts: Vec<f64>,
    /// Plug-in mixture constants `ln w_k + ½ ln|Σ_k⁻¹| − (D/2) ln 2π`.
    plugin_consts: Vec<f64>,
    lower_bound: f64,
    elbo: f64,
    n_iter: usize,
    converged: bool,
}

/// Samples drawn from a fit.
#[derive(Debug, Clone)]
pub struct BgmmSamples {
    /// `n×D`, one sample per row.
    pub points: DMatrix<f64>,
    /// The component each sample came from.
    pub components: Vec<usize>,
}

/// A component and a Mahalanobis distance to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComponentDistance {
    /// Component index.
    pub component: usize,
    /// `√((x−m_k)ᵀ Σ_k⁻¹ (x−m_k))` under `covariances_`.
    pub mahalanobis: f64,
}

impl Bgmm {
    /// Fits the mixture to `data` (`N×D`, one sample per row).
    ///
    /// # Errors
    /// Empty data, D = 0, K = 0, NaN/inf, a prior of the wrong dimension or outside its
    /// domain, or (never with `reg_covar > 0` in practice) a non-positive-definite covariance.
    pub fn fit(data: &DMatrix<f64>, params: &BgmmParams) -> Result<BgmmFit, BgmmError> {
        let (n, d, k) = (data.nrows(), data.ncols(), params.n_components);
        check_shape(n, d, k)?;
        check_finite(data)?;
        let cols = columns(data);
        let (data_mean, data_cov) = mean_and_cov_prior(&cols, params.reg_covar);
        let mean0: Vec<f64> = match &params.mean_prior {
            None => data_mean,
            Some(m) => {
                if m.len() != d {
                    return Err(BgmmError::DimensionMismatch {
                        what: "mean_prior",
                        expected: d,
                        got: m.len(),
                    });
                }
                m.iter().copied().collect()
            }
        };
        let prior = build_prior(params, d, data_cov)?;
        let mut resp = initial_resp(&cols, n, params)?;

        let mut post = Posterior::new(k, d);
        let mut stats = Stats::new(k, d);
        let mut xbar = vec![0.0; k * d];
        let mut chol = vec![0.0; d * d];
        let mut w = vec![0.0; k * n];
        let mut consts = vec![0.0; k];
        let mut scratch = NormScratch::new(n);
        let m_step = |post: &mut Posterior,
                      stats: &mut Stats,
                      xbar: &mut [f64],
                      chol: &mut [f64],
                      resp: &[f64],
                      iteration: usize|
         -> Result<(), BgmmError> {
            vb::euclidean_stats(&cols, resp, k, &mean0, params.reg_covar, stats, xbar);
            post.update(&prior, stats, chol)
                .map_err(|component| BgmmError::NotPositiveDefinite { component, iteration })?;
            for c in 0..k {
                for j in 0..d {
                    // (10.61)
                    post.means[c * d + j] =
                        (prior.beta0 * mean0[j] + stats.nk[c] * xbar[c * d + j]) / post.beta[c];
                }
            }
            Ok(())
        };
        m_step(&mut post, &mut stats, &mut xbar, &mut chol, &resp, 0)?;
        let mut lower_bound = f64::NEG_INFINITY;
        let mut converged = false;
        let mut n_iter = 0;
        let mut sum_r_ln_r = 0.0;
        for iteration in 1..=params.max_iter {
            n_iter = iteration;
            let prev = lower_bound;
            // E-step (10.46–10.49).
            post.log_rho_consts(&mut consts);
            vb::log_rho_rows(&cols, &post.means, &post.linv, &consts, &mut w);
            sum_r_ln_r = vb::normalize(&w, k, &mut resp, &mut scratch).sum_r_ln_r;
            // M-step (10.51–10.63).
            m_step(&mut post, &mut stats, &mut xbar, &mut chol, &resp, iteration)?;
            lower_bound = post.sklearn_lower_bound(sum_r_ln_r);
            if (lower_bound - prev).abs() < params.tol {
                converged = true;
                break;
            }
        }
        if params.max_iter == 0 {
            lower_bound = f64::NEG_INFINITY;
        }
        let mut mean_offsets = vec![0.0; k * d];
        let mut xbar_offsets = vec![0.0; k * d];
        for c in 0..k {
            for j in 0..d {
                mean_offsets[c * d + j] = post.means[c * d + j] - mean0[j];
                xbar_offsets[c * d + j] = xbar[c * d + j] - post.means[c * d + j];
            }
        }
        let elbo = post.full_lower_bound(&prior, &stats, &mean_offsets, &xbar_offsets, sum_r_ln_r);
        BgmmFit::from_posterior(post, lower_bound, elbo, n_iter, converged)
    }

    /// The initial responsibilities the fit would start from (`N×K`), e.g. to hand the very
    /// same initialization to scikit-learn.
    ///
    /// # Errors
    /// As [`Bgmm::fit`].
    pub fn initial_responsibilities(
        data: &DMatrix<f64>,
        params: &BgmmParams,
    ) -> Result<DMatrix<f64>, BgmmError> {
        let (n, d, k) = (data.nrows(), data.ncols(), params.n_components);
        check_shape(n, d, k)?;
        check_finite(data)?;
        let resp = initial_resp(&columns(data), n, params)?;
        Ok(DMatrix::from_fn(n, k, |i, c| resp[c * n + i]))
    }
}

impl BgmmFit {
    /// The fit's accessors from a final posterior.
    ///
    /// # Errors
    /// [`BgmmError::NotPositiveDefinite`] (iteration = `n_iter`) when a final covariance has no
    /// Cholesky factor; the last `update()` succeeded on the same matrices, so this is only
    /// reachable through a bug, but it is reported rather than leaving a zero factor behind.
    pub(crate) fn from_posterior(
        post: Posterior,
        lower_bound: f64,
        elbo: f64,
        n_iter: usize,
        converged: bool,
    ) -> Result<Self, BgmmError> {
        let (k, d) = (post.k, post.d);
        let total: f64 = post.alpha.iter().sum();
        let weights: Vec<f64> = post.alpha.iter().map(|a| a / total).collect();
        let means =
            (0..k).map(|c| DVector::from_row_slice(&post.means[c * d..(c + 1) * d])).collect();
        let covariances = (0..k)
            .map(|c| DMatrix::from_row_slice(d, d, &post.cov[c * d * d..(c + 1) * d * d]))
            .collect();
        let precisions =
            (0..k).map(|c| DMatrix::from_row_slice(d, d, &post.precision(c))).collect();
        let mut chol = vec![0.0; k * d * d];
        let mut li = vec![0.0; d * d];
        for c in 0..k {
            vb::cholesky_inverse(
                &post.cov[c * d * d..(c + 1) * d * d],
                d,
                &mut chol[c * d * d..(c + 1) * d * d],
                &mut li,
            )
            .ok_or(BgmmError::NotPositiveDefinite { component: c, iteration: n_iter })?;
        }
        let mut rho_consts = vec![0.0; k];
        post.log_rho_consts(&mut rho_consts);
        let plugin_consts = (0..k)
            .map(|c| weights[c].ln() + post.half_log_det_prec[c] - d as f64 * HALF_LN_2PI)
            .collect();
        Ok(Self {
            post,
            weights,
            means,
            covariances,
            precisions,
            chol,
            rho_consts,
            plugin_consts,
            lower_bound,
            elbo,
            n_iter,
            converged,
        })
    }

    /// Dimension D.
    pub fn dim(&self) -> usize {
        self.post.d
    }
    /// Number of components K (including unused ones).
    pub fn n_components(&self) -> usize {
        self.post.k
    }
    /// `weights_ = α/Σα` (expected mixing weights, 10.69).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// `means_` = m_k (10.61).
    pub fn means(&self) -> &[DVector<f64>] {
        &self.means
    }
    /// `covariances_ = W_k⁻¹/ν_k`.
    pub fn covariances(&self) -> &[DMatrix<f64>] {
        &self.covariances
    }
    /// `precisions_ = ν_k W_k` (inverse of `covariances_`).
    pub fn precisions(&self) -> &[DMatrix<f64>] {
        &self.precisions
    }
    /// α_k (`weight_concentration_`).
    pub fn alpha(&self) -> &[f64] {
        &self.post.alpha
    }
    /// β_k (`mean_precision_`).
    pub fn beta(&self) -> &[f64] {
        &self.post.beta
    }
    /// ν_k (`degrees_of_freedom_`).
    pub fn nu(&self) -> &[f64] {
        &self.post.nu
    }
    /// scikit-learn's simplified lower bound (`lower_bound_`) at the last iteration: the
    /// quantity of the convergence test, without the constant terms.
    pub fn lower_bound(&self) -> f64 {
        self.lower_bound
    }
    /// The complete PRML variational lower bound (10.70–10.77) of the final posterior with
    /// the responsibilities it was computed from.
    pub fn elbo(&self) -> f64 {
        self.elbo
    }
    /// EM iterations run (`n_iter_`).
    pub fn n_iter(&self) -> usize {
        self.n_iter
    }
    /// Whether the lower bound changed by less than `tol` (`converged_`).
    pub fn converged(&self) -> bool {
        self.converged
    }

    /// Number of components with weight above `threshold`
    /// (see [`EFFECTIVE_WEIGHT_THRESHOLD`]).
    pub fn effective_components(&self, threshold: f64) -> usize {
        self.weights.iter().filter(|&&w| w > threshold).count()
    }

    /// Effective components (weight > `weight_threshold`) grouped into modes: two are in the
    /// same mode when either mean is within `merge_sigma` Mahalanobis distance of the other
    /// component (transitively). See [`MODE_MERGE_SIGMA`].
    pub fn modes(&self, weight_threshold: f64, merge_sigma: f64) -> Vec<Vec<usize>> {
        let effective: Vec<usize> =
            (0..self.post.k).filter(|&c| self.weights[c] > weight_threshold).collect();
        group_modes(&effective, |a, b| {
            let near = |p: usize, q: usize| {
                self.mahalanobis(p, self.means[q].as_slice()).is_some_and(|m| m <= merge_sigma)
            };
            near(a, b) || near(b, a)
        })
    }

    fn rows(&self, x: &DMatrix<f64>, consts: &[f64]) -> Result<Vec<f64>, BgmmError> {
        let d = self.post.d;
        if x.ncols() != d {
            return Err(BgmmError::DimensionMismatch {
                what: "query",
                expected: d,
                got: x.ncols(),
            });
        }
        check_finite(x)?;
        let (n, k) = (x.nrows(), self.post.k);
        let mut w = vec![0.0; k * n];
        if n == 0 {
            return Ok(w);
        }
        vb::log_rho_rows(&columns(x), &self.post.means, &self.post.linv, consts, &mut w);
        Ok(w)
    }

    /// Posterior responsibilities `r_nk` (scikit-learn `predict_proba`), `N×K`.
    ///
    /// # Errors
    /// Dimension mismatch or non-finite input.
    pub fn responsibilities(&self, x: &DMatrix<f64>) -> Result<DMatrix<f64>, BgmmError> {
        let w = self.rows(x, &self.rho_consts)?;
        let (n, k) = (x.nrows(), self.post.k);
        let mut resp = vec![0.0; k * n];
        if n > 0 {
            vb::normalize(&w, k, &mut resp, &mut NormScratch::new(n));
        }
        Ok(DMatrix::from_fn(n, k, |i, c| resp[c * n + i]))
    }

    /// Most responsible component per sample (scikit-learn `predict`).
    ///
    /// # Errors
    /// Dimension mismatch or non-finite input.
    pub fn predict(&self, x: &DMatrix<f64>) -> Result<Vec<usize>, BgmmError> {
        let w = self.rows(x, &self.rho_consts)?;
        let (n, k) = (x.nrows(), self.post.k);
        Ok((0..n)
            .map(|i| {
                let mut best = 0;
                for c in 1..k {
                    if w[c * n + i] > w[best * n + i] {
                        best = c;
                    }
                }
                best
            })
            .collect())
    }

    /// scikit-learn's `score_samples`: `ln Σ_k ρ_nk` with the *variational* ρ (10.46 with
    /// E[ln π], E[ln|Λ|] and the D/β term) — not a normalized density.
    ///
    /// # Errors
    /// Dimension mismatch or non-finite input.
    pub fn score_samples(&self, x: &DMatrix<f64>) -> Result<Vec<f64>, BgmmError> {
        let w = self.rows(x, &self.rho_consts)?;
        Ok(logsumexp_columns(&w, x.nrows(), self.post.k))
    }

    /// Log density of the plug-in Gaussian mixture `Σ_k weights_k N(x | means_k,
    /// covariances_k)` — a normalized density (what MoPR samples from), unlike
    /// [`BgmmFit::score_samples`].
    ///
    /// # Errors
    /// Dimension mismatch or non-finite input.
    pub fn log_density(&self, x: &DMatrix<f64>) -> Result<Vec<f64>, BgmmError> {
        let w = self.rows(x, &self.plugin_consts)?;
        Ok(logsumexp_columns(&w, x.nrows(), self.post.k))
    }

    /// Mahalanobis distance of `x` (length D) to component `k` under `covariances_`, or
    /// `None` for a bad index or length.
    pub fn mahalanobis(&self, component: usize, x: &[f64]) -> Option<f64> {
        let d = self.post.d;
        if component >= self.post.k || x.len() != d {
            return None;
        }
        let li = &self.post.linv[component * d * d..(component + 1) * d * d];
        let m = &self.post.means[component * d..(component + 1) * d];
        let mut maha = 0.0;
        for i in 0..d {
            let y: f64 = (0..=i).map(|j| li[i * d + j] * (x[j] - m[j])).sum();
            maha += y * y;
        }
        Some(maha.sqrt())
    }

    /// The effective component (weight > `weight_threshold`) closest to `x` in Mahalanobis
    /// distance, or `None` when `x` has the wrong length or no component is effective.
    pub fn nearest_component(&self, x: &[f64], weight_threshold: f64) -> Option<ComponentDistance> {
        let mut best: Option<ComponentDistance> = None;
        for c in 0..self.post.k {
            if self.weights[c] <= weight_threshold {
                continue;
            }
            let m = self.mahalanobis(c, x)?;
            if best.is_none_or(|b| m < b.mahalanobis) {
                best = Some(ComponentDistance { component: c, mahalanobis: m });
            }
        }
        best
    }

    /// Draws `n` samples from the plug-in mixture (component by `weights_`, then
    /// `means_k + L_k z`, `z ~ N(0, I)`, `covariances_k = L_k L_kᵀ`).
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> BgmmSamples {
        let (k, d) = (self.post.k, self.post.d);
        let mut points = DMatrix::zeros(n, d);
        let mut components = Vec::with_capacity(n);
        let mut z = vec![0.0; d];
        for i in 0..n {
            let u = rng.random::<f64>();
            let mut acc = 0.0;
            let mut c = k - 1;
            for (j, w) in self.weights.iter().enumerate() {
                acc += w;
                if u < acc {
                    c = j;
                    break;
                }
            }
            for v in z.iter_mut() {
                *v = StandardNormal.sample(rng);
            }
            let l = &self.chol[c * d * d..(c + 1) * d * d];
            for r in 0..d {
                let off: f64 = (0..=r).map(|j| l[r * d + j] * z[j]).sum();
                points[(i, r)] = self.post.means[c * d + r] + off;
            }
            components.push(c);
        }
        BgmmSamples { points, components }
    }
}

/// Union-find grouping of `effective` components under the relation `close(a, b)`.
#[allow(clippy::needless_range_loop)] // union-find over positions
pub(crate) fn group_modes(
    effective: &[usize],
    close: impl Fn(usize, usize) -> bool,
) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..effective.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for a in 0..effective.len() {
        for b in a + 1..effective.len() {
            if close(effective[a], effective[b]) {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut index_of_root = vec![usize::MAX; effective.len()];
    for a in 0..effective.len() {
        let r = root(&mut parent, a);
        if index_of_root[r] == usize::MAX {
            index_of_root[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[index_of_root[r]].push(effective[a]);
    }
    groups
}

fn logsumexp_columns(w: &[f64], n: usize, k: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let m = (0..k).map(|c| w[c * n + i]).fold(f64::NEG_INFINITY, f64::max);
            m + (0..k).map(|c| (w[c * n + i] - m).exp()).sum::<f64>().ln()
        })
        .collect()
}

#[cfg(test)]
mod tests;
