//! SaL-BGMM (paper §III-B-2, Eq. 6–11): the variational Bayesian GMM generalized to SO(3),
//! its symmetry-aware two-pass form, and the PCG(3) = SO(3) × ℝ³ pose mixture MoPR samples
//! from (DESIGN §5.3).
//!
//! Every Euclidean computation of PRML 10.49–10.66 happens in the tangent space at a
//! component mean, `Log_y x = log(y⁻¹x)^∨`, `Exp_y τ = y·exp(τ^)`:
//! - Eq. 6: `x̄_k = Σ r_nk Log_{m'_k}(x_n) / N_k` at the previous mean m'_k;
//! - Eq. 8: `m_k = Exp_{m'_k}((β0 Log_{m'_k}(m0) + N_k x̄_k)/β_k)`, iterated (m'_k ← m_k)
//!   until the step vanishes;
//! - Eq. 7: `S_k = Σ r_nk (Log_{m_k}x_n − x̃_k)(…)ᵀ / N_k`, `x̃_k = Log_{m_k}(Exp_{m'_k} x̄_k)`;
//! - Eq. 9: `W_k⁻¹ = W0⁻¹ + N_k S_k + β0N_k/(β0+N_k)(x̃_k − Log_{m_k}m0)(…)ᵀ`;
//! - Eq. 10: `E[(x−μ)ᵀΛ(x−μ)] = D/β_k + ν_k Log_{m_k}(x_n)ᵀ W_k Log_{m_k}(x_n)`.
//!
//! The prior mean m0 is the Karcher mean of the data and W0⁻¹ the covariance (ddof = 1) of
//! the data in the tangent space at m0; α0, β0, ν0, `reg_covar`, `tol`, the update order and
//! the convergence test are those of [`crate::mixture::bgmm`] (scikit-learn's).
//! Clusters straddling the ±π boundary of rotation vectors are no special case: each lives
//! in the chart of its own mean.

mod karcher;
mod pcg;

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::geometry::lie::{exp_at, log_at};
use crate::mixture::bgmm::vb::{self, NormScratch, Posterior, Prior, Stats};
use crate::mixture::bgmm::{self, BgmmError, BgmmParams};

pub use karcher::{
    geodesic_kmeans, karcher_mean, GeodesicKMeans, KARCHER_MAX_ITER, KARCHER_TOL_RAD,
};
pub use pcg::{PcgCluster, PcgFit, SalBgmm, SalBgmmParams, SalRotationFit, SampledPose};

/// Maximum number of components N_c (DESIGN §5.3).
pub const DEFAULT_MAX_COMPONENTS: usize = 10;
/// MoPR's bounding volumes are the mixture's 3σ regions (paper §III-B-2, DESIGN §5.2).
pub const BOUNDING_SIGMA: f64 = 3.0;

/// Initialization of the SO(3) mixture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum So3Init {
    /// Seeded geodesic k-means, one-hot responsibilities, means start at the k-means centres.
    #[default]
    KMeans,
    /// Uniform random responsibilities, means start at the Karcher mean of the data.
    Random,
}

/// Parameters of the Lie-group BGMM on SO(3).
#[derive(Debug, Clone, PartialEq)]
pub struct So3BgmmParams {
    /// Maximum components N_c.
    pub n_components: usize,
    /// Lower-bound convergence tolerance (scikit-learn `tol`).
    pub tol: f64,
    /// Added to the diagonal of every tangent-space S_k (rad²).
    pub reg_covar: f64,
    /// Maximum EM iterations.
    pub max_iter: usize,
    /// Initialization.
    pub init: So3Init,
    /// Seed of the initialization.
    pub seed: u64,
    /// At most this many Exp/Log re-centerings per component and M-step (Eq. 6/8).
    pub mean_max_iter: usize,
    /// The re-centering stops when the tangent step is below this (rad).
    pub mean_tol_rad: f64,
}

impl Default for So3BgmmParams {
    fn default() -> Self {
        let e = BgmmParams::default();
        Self {
            n_components: DEFAULT_MAX_COMPONENTS,
            tol: e.tol,
            reg_covar: e.reg_covar,
            max_iter: e.max_iter,
            init: So3Init::KMeans,
            seed: 0,
            mean_max_iter: 20,
            mean_tol_rad: 1e-10,
        }
    }
}

/// Errors of SaL-BGMM.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SalBgmmError {
    /// No samples.
    #[error("SaL-BGMM got no samples")]
    Empty,
    /// A rotation or translation with NaN/inf entries.
    #[error("sample {index} has non-finite entries")]
    NonFinite {
        /// Sample index.
        index: usize,
    },
    /// From the shared variational core or a translation BGMM.
    #[error(transparent)]
    Bgmm(#[from] BgmmError),
}

/// A rotation drawn from a [`So3BgmmFit`].
#[derive(Debug, Clone, Copy)]
pub struct SampledRotation {
    /// The component it came from.
    pub component: usize,
    /// The rotation.
    pub rotation: Rotation3<f64>,
}

/// The Lie-group BGMM on SO(3) (namespace of [`So3Bgmm::fit`]).
#[derive(Debug, Clone, Copy)]
pub struct So3Bgmm;

/// A fitted SO(3) mixture.
#[derive(Debug, Clone)]
pub struct So3BgmmFit {
    post: Posterior,
    means: Vec<Rotation3<f64>>,
    weights: Vec<f64>,
    covariances: Vec<Matrix3<f64>>,
    chol: Vec<Matrix3<f64>>,
    rho_consts: Vec<f64>,
    prior_mean: Rotation3<f64>,
    lower_bound: f64,
    n_iter: usize,
    converged: bool,
}

fn to_bgmm_params(p: &So3BgmmParams) -> BgmmParams {
    BgmmParams {
        n_components: p.n_components,
        tol: p.tol,
        reg_covar: p.reg_covar,
        max_iter: p.max_iter,
        seed: p.seed,
        ..BgmmParams::default()
    }
}

pub(crate) fn check_rotations(rots: &[Rotation3<f64>]) -> Result<(), SalBgmmError> {
    if rots.is_empty() {
        return Err(SalBgmmError::Empty);
    }
    for (index, r) in rots.iter().enumerate() {
        if !r.matrix().iter().all(|v| v.is_finite()) {
            return Err(SalBgmmError::NonFinite { index });
        }
    }
    Ok(())
}

/// Tangent coordinates `Log_{m_k}(x_n)`, stored `tan[(k·3 + j)·n + i]`.
fn fill_tangents(means: &[Rotation3<f64>], rots: &[Rotation3<f64>], tan: &mut [f64]) {
    let n = rots.len();
    for (k, m) in means.iter().enumerate() {
        for (i, r) in rots.iter().enumerate() {
            let u = log_at(m, r);
            for j in 0..3 {
                tan[(k * 3 + j) * n + i] = u[j];
            }
        }
    }
}

impl So3Bgmm {
    /// Fits the Lie-group BGMM (Eq. 6–10) to `rotations` (one pass, no symmetry handling).
    ///
    /// # Errors
    /// No samples, non-finite matrices, K = 0 or an invalid parameter.
    pub fn fit(
        rotations: &[Rotation3<f64>],
        params: &So3BgmmParams,
    ) -> Result<So3BgmmFit, SalBgmmError> {
        check_rotations(rotations)?;
        let (n, k, d) = (rotations.len(), params.n_components, 3);
        bgmm::check_shape(n, d, k)?;
        let bp = to_bgmm_params(params);
        let m0 = karcher_mean(rotations, None);
        // W0⁻¹: covariance of the data in the tangent space at m0.
        let u0: Vec<Vec<f64>> =
            (0..3).map(|j| rotations.iter().map(|r| log_at(&m0, r)[j]).collect()).collect();
        let u0_cols: Vec<&[f64]> = u0.iter().map(|c| c.as_slice()).collect();
        let (_, cov0) = bgmm::mean_and_cov_prior(&u0_cols, params.reg_covar);
        let prior = bgmm::build_prior(&bp, d, cov0)?;

        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let mut resp = vec![0.0; k * n];
        let mut means = vec![m0; k];
        match params.init {
            So3Init::KMeans => {
                let km = geodesic_kmeans(rotations, k, &mut rng);
                for (i, &l) in km.labels.iter().enumerate() {
                    resp[l * n + i] = 1.0;
                }
                means = km.centers;
            }
            So3Init::Random => {
                for i in 0..n {
                    let row: Vec<f64> = (0..k).map(|_| rng.random::<f64>()).collect();
                    let s: f64 = row.iter().sum();
                    for c in 0..k {
                        resp[c * n + i] = row[c] / s;
                    }
                }
            }
        }
        let mut state = So3State {
            post: Posterior::new(k, d),
            stats: Stats::new(k, d),
            tan: vec![0.0; k * 3 * n],
            chol: vec![0.0; 9],
        };
        state.m_step(rotations, &resp, &mut means, &m0, &prior, params, 0)?;
        let mut w = vec![0.0; k * n];
        let mut consts = vec![0.0; k];
        let mut scratch = NormScratch::new(n);
        let zero = [0.0; 3];
        let mut lower_bound = f64::NEG_INFINITY;
        let (mut converged, mut n_iter) = (false, 0);
        for iteration in 1..=params.max_iter {
            n_iter = iteration;
            let prev = lower_bound;
            // E-step, Eq. 10: tangents at the current means (filled by the M-step).
            state.post.log_rho_consts(&mut consts);
            for c in 0..k {
                let cols: Vec<&[f64]> =
                    (0..3).map(|j| &state.tan[(c * 3 + j) * n..(c * 3 + j + 1) * n]).collect();
                vb::log_rho_row(
                    &cols,
                    &zero,
                    &state.post.linv[c * 9..(c + 1) * 9],
                    consts[c],
                    &mut w[c * n..(c + 1) * n],
                );
            }
            let sum_r_ln_r = vb::normalize(&w, k, &mut resp, &mut scratch).sum_r_ln_r;
            state.m_step(rotations, &resp, &mut means, &m0, &prior, params, iteration)?;
            lower_bound = state.post.sklearn_lower_bound(sum_r_ln_r);
            if (lower_bound - prev).abs() < params.tol {
                converged = true;
                break;
            }
        }
        Ok(So3BgmmFit::new(state.post, means, m0, lower_bound, n_iter, converged))
    }
}

struct So3State {
    post: Posterior,
    stats: Stats,
    tan: Vec<f64>,
    chol: Vec<f64>,
}

impl So3State {
    /// Eq. 6–9 for every component, then the shared Wishart update; leaves the tangents at
    /// the new means in `tan` for the next E-step.
    #[allow(clippy::too_many_arguments)]
    fn m_step(
        &mut self,
        rots: &[Rotation3<f64>],
        resp: &[f64],
        means: &mut [Rotation3<f64>],
        m0: &Rotation3<f64>,
        prior: &Prior,
        params: &So3BgmmParams,
        iteration: usize,
    ) -> Result<(), SalBgmmError> {
        let n = rots.len();
        let k = means.len();
        for c in 0..k {
            let r = &resp[c * n..(c + 1) * n];
            let nk = vb::plain_sum(r) + vb::NK_EPS;
            let beta = prior.beta0 + nk;
            let mut base = means[c];
            let mut xbar = Vector3::zeros();
            let mut new_mean = base;
            for _ in 0..params.mean_max_iter.max(1) {
                // Eq. 6 at the previous mean m'_k = base.
                xbar = Vector3::zeros();
                for (x, &ri) in rots.iter().zip(r) {
                    if ri != 0.0 {
                        xbar += log_at(&base, x) * ri;
                    }
                }
                xbar /= nk;
                // Eq. 8.
                let step = (log_at(&base, m0) * prior.beta0 + xbar * nk) / beta;
                new_mean = exp_at(&base, &step);
                if step.norm() < params.mean_tol_rad {
                    break;
                }
                base = new_mean;
            }
            means[c] = new_mean;
            // x̃_k = Log_{m_k}(Exp_{m'_k}(x̄_k)).
            let x_tilde = log_at(&new_mean, &exp_at(&base, &xbar));
            let tan = &mut self.tan[c * 3 * n..(c + 1) * 3 * n];
            for (i, x) in rots.iter().enumerate() {
                let u = log_at(&new_mean, x);
                for j in 0..3 {
                    tan[j * n + i] = u[j];
                }
            }
            // Eq. 7.
            self.stats.nk[c] = nk;
            for a in 0..3 {
                for b in 0..=a {
                    let s = vb::weighted_cross(
                        r,
                        &tan[a * n..(a + 1) * n],
                        x_tilde[a],
                        &tan[b * n..(b + 1) * n],
                        x_tilde[b],
                    ) / nk;
                    let s = if a == b { s + params.reg_covar } else { s };
                    self.stats.sk[c * 9 + a * 3 + b] = s;
                    self.stats.sk[c * 9 + b * 3 + a] = s;
                }
            }
            // Eq. 9: x̃_k − Log_{m_k}(m0).
            let diff = x_tilde - log_at(&new_mean, m0);
            for j in 0..3 {
                self.stats.diff[c * 3 + j] = diff[j];
            }
        }
        self.post
            .update(prior, &self.stats, &mut self.chol)
            .map_err(|component| BgmmError::NotPositiveDefinite { component, iteration })?;
        Ok(())
    }
}

impl So3BgmmFit {
    fn new(
        post: Posterior,
        means: Vec<Rotation3<f64>>,
        prior_mean: Rotation3<f64>,
        lower_bound: f64,
        n_iter: usize,
        converged: bool,
    ) -> Self {
        let total: f64 = post.alpha.iter().sum();
        let weights = post.alpha.iter().map(|a| a / total).collect();
        let covariances: Vec<Matrix3<f64>> =
            (0..post.k).map(|c| Matrix3::from_row_slice(&post.cov[c * 9..(c + 1) * 9])).collect();
        let chol =
            covariances.iter().map(|m| m.cholesky().map_or(Matrix3::zeros(), |c| c.l())).collect();
        let mut rho_consts = vec![0.0; post.k];
        post.log_rho_consts(&mut rho_consts);
        Self {
            post,
            means,
            weights,
            covariances,
            chol,
            rho_consts,
            prior_mean,
            lower_bound,
            n_iter,
            converged,
        }
    }

    /// Number of components (including unused ones).
    pub fn n_components(&self) -> usize {
        self.post.k
    }
    /// Mixing weights α/Σα.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// Component means on SO(3).
    pub fn means(&self) -> &[Rotation3<f64>] {
        &self.means
    }
    /// Tangent-space covariances at each mean, `W_k⁻¹/ν_k` (rad²).
    pub fn covariances(&self) -> &[Matrix3<f64>] {
        &self.covariances
    }
    /// α_k.
    pub fn alpha(&self) -> &[f64] {
        &self.post.alpha
    }
    /// β_k.
    pub fn beta(&self) -> &[f64] {
        &self.post.beta
    }
    /// ν_k.
    pub fn nu(&self) -> &[f64] {
        &self.post.nu
    }
    /// The prior mean m0 (Karcher mean of the data).
    pub fn prior_mean(&self) -> &Rotation3<f64> {
        &self.prior_mean
    }
    /// scikit-learn-style simplified lower bound at the last iteration.
    pub fn lower_bound(&self) -> f64 {
        self.lower_bound
    }
    /// EM iterations run.
    pub fn n_iter(&self) -> usize {
        self.n_iter
    }
    /// Whether the lower bound converged within `tol`.
    pub fn converged(&self) -> bool {
        self.converged
    }
    /// Components with weight above `threshold`.
    pub fn effective_components(&self, threshold: f64) -> usize {
        self.weights.iter().filter(|&&w| w > threshold).count()
    }
    /// Index of the heaviest component.
    pub fn heaviest(&self) -> usize {
        let mut best = 0;
        for (c, w) in self.weights.iter().enumerate() {
            if *w > self.weights[best] {
                best = c;
            }
        }
        best
    }

    /// Effective components grouped into modes (either mean within `merge_sigma` of the other
    /// component, transitively); see [`bgmm::MODE_MERGE_SIGMA`].
    pub fn modes(&self, weight_threshold: f64, merge_sigma: f64) -> Vec<Vec<usize>> {
        let effective: Vec<usize> =
            (0..self.post.k).filter(|&c| self.weights[c] > weight_threshold).collect();
        bgmm::group_modes(&effective, |a, b| {
            let near = |p: usize, q: usize| {
                self.mahalanobis(p, &self.means[q]).is_some_and(|m| m <= merge_sigma)
            };
            near(a, b) || near(b, a)
        })
    }

    /// Mahalanobis distance of `Log_{m_k}(r)` under component `k`'s tangent covariance, or
    /// `None` for a bad index.
    pub fn mahalanobis(&self, component: usize, r: &Rotation3<f64>) -> Option<f64> {
        let m = self.means.get(component)?;
        let u = log_at(m, r);
        let li = &self.post.linv[component * 9..(component + 1) * 9];
        let mut maha = 0.0;
        for i in 0..3 {
            let y: f64 = (0..=i).map(|j| li[i * 3 + j] * u[j]).sum();
            maha += y * y;
        }
        Some(maha.sqrt())
    }

    /// Responsibilities `r_nk` (Eq. 10 in the E-step), `N×K`.
    pub fn responsibilities(&self, rots: &[Rotation3<f64>]) -> DMatrix<f64> {
        let (n, k) = (rots.len(), self.post.k);
        if n == 0 {
            return DMatrix::zeros(0, k);
        }
        let mut tan = vec![0.0; k * 3 * n];
        fill_tangents(&self.means, rots, &mut tan);
        let mut w = vec![0.0; k * n];
        for c in 0..k {
            let cols: Vec<&[f64]> =
                (0..3).map(|j| &tan[(c * 3 + j) * n..(c * 3 + j + 1) * n]).collect();
            vb::log_rho_row(
                &cols,
                &[0.0; 3],
                &self.post.linv[c * 9..(c + 1) * 9],
                self.rho_consts[c],
                &mut w[c * n..(c + 1) * n],
            );
        }
        let mut resp = vec![0.0; k * n];
        vb::normalize(&w, k, &mut resp, &mut NormScratch::new(n));
        DMatrix::from_fn(n, k, |i, c| resp[c * n + i])
    }

    /// Most responsible component of each rotation.
    pub fn predict(&self, rots: &[Rotation3<f64>]) -> Vec<usize> {
        let r = self.responsibilities(rots);
        (0..rots.len()).map(|i| r.row(i).transpose().argmax().0).collect()
    }

    /// Draws a component by weight and a rotation `Exp_{m_k}(τ)`, `τ ~ N(0, Σ_k)`.
    pub fn sample_one<R: Rng + ?Sized>(&self, rng: &mut R) -> SampledRotation {
        let component = pick_weighted(&self.weights, rng);
        SampledRotation { component, rotation: self.sample_component(component, rng) }
    }

    /// A rotation from component `c` (`Exp_{m_c}(L_c z)`); the identity for a bad index.
    pub fn sample_component<R: Rng + ?Sized>(&self, c: usize, rng: &mut R) -> Rotation3<f64> {
        let (Some(m), Some(l)) = (self.means.get(c), self.chol.get(c)) else {
            return Rotation3::identity();
        };
        let z = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
        exp_at(m, &(l * z))
    }
}

/// Index drawn with probability ∝ `weights` (the last index if rounding leaves a gap).
pub(crate) fn pick_weighted<R: Rng + ?Sized>(weights: &[f64], rng: &mut R) -> usize {
    let total: f64 = weights.iter().sum();
    let u = rng.random::<f64>() * total;
    let mut acc = 0.0;
    for (j, w) in weights.iter().enumerate() {
        acc += w;
        if u < acc {
            return j;
        }
    }
    weights.len().saturating_sub(1)
}

#[cfg(test)]
mod tests;
