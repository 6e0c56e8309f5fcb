//! The variational core shared by the Euclidean BGMM and SaL-BGMM (PRML §10.2 in
//! scikit-learn's parametrization): the posterior hyper-parameters α, β, ν, W (stored as
//! scikit-learn's `covariances_ = W⁻¹/ν` with its Cholesky factor), the E-step kernels
//! (10.46–10.49, 10.64–10.66), the Wishart update (10.58–10.63) and both lower bounds.
//!
//! Storage is component-major and column-major so every hot loop runs over contiguous
//! samples: `w[k·n + i]` is the weighted log-probability of sample `i` under component `k`,
//! data coordinate `j` of sample `i` is `cols[j][i]`.

use rayon::prelude::*;

use super::special::{digamma, exp_nonpositive, ln_gamma};

/// scikit-learn adds `10·eps` to every N_k so empty components stay finite.
pub const NK_EPS: f64 = 10.0 * f64::EPSILON;
/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;
/// Problems with at least this many responsibility cells (N·K) run the per-component loops
/// on the rayon pool; smaller ones stay on the calling thread (fork-join costs more).
pub const PAR_MIN_CELLS: usize = 1 << 14;
/// Reduction lanes (independent partial sums so the compiler can vectorize).
const LANES: usize = 4;

/// The priors: Dir(α0), N(m0, (β0Λ)⁻¹), W(W0, ν0) with `cov0 = W0⁻¹`.
#[derive(Debug, Clone)]
pub struct Prior {
    /// α0.
    pub alpha0: f64,
    /// β0.
    pub beta0: f64,
    /// ν0.
    pub nu0: f64,
    /// W0⁻¹, `d×d` row-major.
    pub cov0: Vec<f64>,
}

/// Posterior hyper-parameters of the K components.
#[derive(Debug, Clone)]
pub struct Posterior {
    /// Components.
    pub k: usize,
    /// Dimension.
    pub d: usize,
    /// α_k (10.58).
    pub alpha: Vec<f64>,
    /// β_k (10.60).
    pub beta: Vec<f64>,
    /// ν_k (10.63).
    pub nu: Vec<f64>,
    /// m_k, `k×d` (Euclidean; SaL-BGMM keeps its SO(3) means itself).
    pub means: Vec<f64>,
    /// `W_k⁻¹/ν_k`, `k×d×d` row-major (scikit-learn `covariances_`).
    pub cov: Vec<f64>,
    /// `L_k⁻¹` (lower) with `cov_k = L_k L_kᵀ`; precision `ν_k W_k = L⁻ᵀL⁻¹`.
    pub linv: Vec<f64>,
    /// `−Σ ln diag(L_k)` = ½ ln|ν_k W_k| (scikit-learn `log_det_precisions_chol`).
    pub half_log_det_prec: Vec<f64>,
}

/// Sufficient statistics (10.51–10.53) of one responsibility matrix.
#[derive(Debug, Clone)]
pub struct Stats {
    /// N_k + 10·eps.
    pub nk: Vec<f64>,
    /// x̄_k − m0 (in the chart the caller uses), `k×d`.
    pub diff: Vec<f64>,
    /// S_k + reg_covar·I, `k×d×d`.
    pub sk: Vec<f64>,
}

impl Stats {
    /// Zeroed statistics.
    pub fn new(k: usize, d: usize) -> Self {
        Self { nk: vec![0.0; k], diff: vec![0.0; k * d], sk: vec![0.0; k * d * d] }
    }
}

/// In-place Cholesky of a row-major `d×d` SPD matrix into `l` (lower), then `linv = L⁻¹`.
/// Returns `−Σ ln L_ii`, or `None` when the matrix is not positive definite.
pub fn cholesky_inverse(a: &[f64], d: usize, l: &mut [f64], linv: &mut [f64]) -> Option<f64> {
    l.iter_mut().for_each(|v| *v = 0.0);
    for i in 0..d {
        for j in 0..=i {
            let mut s = a[i * d + j];
            for p in 0..j {
                s -= l[i * d + p] * l[j * d + p];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 || !s.is_finite() {
                    return None;
                }
                l[i * d + i] = s.sqrt();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
    }
    linv.iter_mut().for_each(|v| *v = 0.0);
    let mut half_log_det = 0.0;
    for i in 0..d {
        linv[i * d + i] = 1.0 / l[i * d + i];
        half_log_det -= l[i * d + i].ln();
        for j in 0..i {
            let mut s = 0.0;
            for p in j..i {
                s -= l[i * d + p] * linv[p * d + j];
            }
            linv[i * d + j] = s / l[i * d + i];
        }
    }
    Some(half_log_det)
}

impl Posterior {
    /// Unset posterior of `k` components in dimension `d`.
    pub fn new(k: usize, d: usize) -> Self {
        Self {
            k,
            d,
            alpha: vec![0.0; k],
            beta: vec![0.0; k],
            nu: vec![0.0; k],
            means: vec![0.0; k * d],
            cov: vec![0.0; k * d * d],
            linv: vec![0.0; k * d * d],
            half_log_det_prec: vec![0.0; k],
        }
    }

    /// The M-step without the means: α (10.58), β (10.60), ν (10.63) and
    /// `W_k⁻¹ = W0⁻¹ + N_k S_k + β0N_k/(β0+N_k)(x̄_k−m0)(x̄_k−m0)ᵀ` (10.62), divided by ν_k.
    /// `Err(k)` names a component whose covariance is not positive definite.
    pub fn update(&mut self, prior: &Prior, stats: &Stats, chol: &mut [f64]) -> Result<(), usize> {
        let d = self.d;
        let dd = d * d;
        for k in 0..self.k {
            let nk = stats.nk[k];
            self.alpha[k] = prior.alpha0 + nk;
            self.beta[k] = prior.beta0 + nk;
            self.nu[k] = prior.nu0 + nk;
            let shrink = nk * prior.beta0 / self.beta[k];
            let diff = &stats.diff[k * d..(k + 1) * d];
            let cov = &mut self.cov[k * dd..(k + 1) * dd];
            for i in 0..d {
                for j in 0..d {
                    cov[i * d + j] = (prior.cov0[i * d + j]
                        + nk * stats.sk[k * dd + i * d + j]
                        + shrink * diff[i] * diff[j])
                        / self.nu[k];
                }
            }
            let h =
                cholesky_inverse(cov, d, chol, &mut self.linv[k * dd..(k + 1) * dd]).ok_or(k)?;
            self.half_log_det_prec[k] = h;
        }
        Ok(())
    }

    /// `E[ln π_k]` (10.66): ψ(α_k) − ψ(Σα).
    pub fn log_weights(&self) -> Vec<f64> {
        let total: f64 = self.alpha.iter().sum();
        let dg = digamma(total);
        self.alpha.iter().map(|&a| digamma(a) - dg).collect()
    }

    /// `ln Λ̃_k` (10.65) = Σᵢ ψ((ν_k − i)/2) + D ln 2 + ln|W_k|.
    pub fn log_lambda_tilde(&self, k: usize) -> f64 {
        let d = self.d;
        let psi: f64 = (0..d).map(|i| digamma(0.5 * (self.nu[k] - i as f64))).sum();
        // ln|W_k| = ln|ν_k W_k| − D ln ν_k.
        psi + d as f64 * 2f64.ln() + 2.0 * self.half_log_det_prec[k] - d as f64 * self.nu[k].ln()
    }

    /// Per-component constants `c_k` of the weighted log-probability
    /// `ln ρ_nk = c_k − ½ (x−m_k)ᵀ ν_kW_k (x−m_k)` (10.46 with 10.64–10.66), exactly as
    /// scikit-learn's `_estimate_weighted_log_prob`.
    pub fn log_rho_consts(&self, out: &mut [f64]) {
        let d = self.d as f64;
        let lw = self.log_weights();
        for k in 0..self.k {
            let psi: f64 = (0..self.d).map(|i| digamma(0.5 * (self.nu[k] - i as f64))).sum::<f64>();
            let log_lambda = d * 2f64.ln() + psi;
            out[k] = self.half_log_det_prec[k] - 0.5 * d * self.nu[k].ln() - 0.5 * d * LN_2PI
                + 0.5 * (log_lambda - d / self.beta[k])
                + lw[k];
        }
    }

    /// scikit-learn's simplified lower bound (valid right after the M-step, constants
    /// dropped): `−Σ r ln r − Σ_k ln B(W_k, ν_k) − ln C(α) − (D/2) Σ_k ln β_k`, where its
    /// `ln B` omits the `D(D−1)/4 ln π` term. Used for the convergence test.
    pub fn sklearn_lower_bound(&self, sum_r_ln_r: f64) -> f64 {
        let d = self.d as f64;
        let mut log_wishart = 0.0;
        for k in 0..self.k {
            let nu = self.nu[k];
            let ldpc = self.half_log_det_prec[k] - 0.5 * d * nu.ln();
            let gl: f64 = (0..self.d).map(|i| ln_gamma(0.5 * (nu - i as f64))).sum();
            log_wishart -= nu * ldpc + nu * d * 0.5 * 2f64.ln() + gl;
        }
        let log_norm_weight = log_dirichlet_norm(&self.alpha);
        let sum_ln_beta: f64 = self.beta.iter().map(|b| b.ln()).sum();
        -sum_r_ln_r - log_wishart - log_norm_weight - 0.5 * d * sum_ln_beta
    }

    /// Precision `ν_k W_k` of component `k`, row-major.
    pub fn precision(&self, k: usize) -> Vec<f64> {
        let d = self.d;
        let li = &self.linv[k * d * d..(k + 1) * d * d];
        let mut p = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                p[i * d + j] = (0..d).map(|r| li[r * d + i] * li[r * d + j]).sum();
            }
        }
        p
    }

    /// The full PRML lower bound (10.70–10.77) for the posterior computed from `stats`,
    /// whose responsibilities had entropy term `Σ r ln r = sum_r_ln_r`. `mean_offsets[k]`
    /// is `m_k − m0` in the chart of component `k` (10.74) and `xbar_offsets[k]` is
    /// `x̄_k − m_k` (10.71).
    pub fn full_lower_bound(
        &self,
        prior: &Prior,
        stats: &Stats,
        mean_offsets: &[f64],
        xbar_offsets: &[f64],
        sum_r_ln_r: f64,
    ) -> f64 {
        let d = self.d;
        let df = d as f64;
        let kf = self.k as f64;
        let lw = self.log_weights();
        let mut chol = vec![0.0; d * d];
        let mut w0 = vec![0.0; d * d];
        let half_log_det_w0 = match cholesky_inverse(&prior.cov0, d, &mut chol, &mut w0) {
            Some(h) => h,
            None => return f64::NAN,
        };
        // w0 now holds L0⁻¹ with W0 = L0⁻ᵀL0⁻¹; ln|W0| = 2·half_log_det_w0.
        let ln_b_prior = ln_wishart_b(2.0 * half_log_det_w0, prior.nu0, d);
        let quad = |k: usize, v: &[f64]| -> f64 {
            // vᵀ ν_kW_k v = |L_k⁻¹ v|².
            let li = &self.linv[k * d * d..(k + 1) * d * d];
            (0..d)
                .map(|i| {
                    let y: f64 = (0..=i).map(|j| li[i * d + j] * v[j]).sum();
                    y * y
                })
                .sum()
        };
        let (mut e_lik, mut e_pz, mut e_pmu, mut e_qmu) = (0.0, 0.0, 0.0, 0.0);
        let mut sum_lnpi = 0.0;
        let mut sum_lnlam = 0.0;
        for k in 0..self.k {
            let p = self.precision(k);
            let lnlam = self.log_lambda_tilde(k);
            let nk = stats.nk[k];
            let (beta, nu) = (self.beta[k], self.nu[k]);
            let sk = &stats.sk[k * d * d..(k + 1) * d * d];
            let tr_sp: f64 = (0..d * d).map(|i| sk[i] * p[i]).sum();
            let tr_w0inv_p: f64 = (0..d * d).map(|i| prior.cov0[i] * p[i]).sum();
            let xo = &xbar_offsets[k * d..(k + 1) * d];
            let mo = &mean_offsets[k * d..(k + 1) * d];
            // (10.71)
            e_lik += 0.5 * nk * (lnlam - df / beta - tr_sp - quad(k, xo) - df * LN_2PI);
            // (10.72)
            e_pz += nk * lw[k];
            // (10.74), first sum and the trace term.
            e_pmu += 0.5
                * (df * (prior.beta0 / (2.0 * std::f64::consts::PI)).ln() + lnlam
                    - df * prior.beta0 / beta
                    - prior.beta0 * quad(k, mo))
                - 0.5 * tr_w0inv_p;
            // (10.77) with H[q(Λ_k)] = −ln B(W_k, ν_k) − (ν_k−D−1)/2 E ln|Λ_k| + ν_kD/2.
            let ln_w = lnlam
                - df * 2f64.ln()
                - (0..d).map(|i| digamma(0.5 * (nu - i as f64))).sum::<f64>();
            let entropy =
                -ln_wishart_b(ln_w, nu, d) - 0.5 * (nu - df - 1.0) * lnlam + 0.5 * nu * df;
            e_qmu += 0.5 * lnlam + 0.5 * df * (beta / (2.0 * std::f64::consts::PI)).ln()
                - 0.5 * df
                - entropy;
            sum_lnpi += lw[k];
            sum_lnlam += lnlam;
        }
        e_pmu += kf * ln_b_prior + 0.5 * (prior.nu0 - df - 1.0) * sum_lnlam;
        // (10.73)
        let e_ppi =
            log_dirichlet_norm(&vec![prior.alpha0; self.k]) + (prior.alpha0 - 1.0) * sum_lnpi;
        // (10.76)
        let e_qpi: f64 = self.alpha.iter().zip(&lw).map(|(a, l)| (a - 1.0) * l).sum::<f64>()
            + log_dirichlet_norm(&self.alpha);
        e_lik + e_pz + e_ppi + e_pmu - sum_r_ln_r - e_qpi - e_qmu
    }
}

/// `ln C(α) = ln Γ(Σα) − Σ ln Γ(α_k)` (Dirichlet normalizer, B.23).
pub fn log_dirichlet_norm(alpha: &[f64]) -> f64 {
    ln_gamma(alpha.iter().sum()) - alpha.iter().map(|&a| ln_gamma(a)).sum::<f64>()
}

/// `ln B(W, ν)` (B.79) from `ln|W|`, including the `D(D−1)/4 ln π` term.
pub fn ln_wishart_b(ln_det_w: f64, nu: f64, d: usize) -> f64 {
    let df = d as f64;
    -0.5 * nu * ln_det_w
        - 0.5 * nu * df * 2f64.ln()
        - 0.25 * df * (df - 1.0) * std::f64::consts::PI.ln()
        - (0..d).map(|i| ln_gamma(0.5 * (nu - i as f64))).sum::<f64>()
}

/// `out[i] = c − ½ |L⁻¹(x_i − m)|²` for every sample `i` (the E-step row of one component).
/// `cols` may be the data (Euclidean) or one component's tangent coordinates (SaL-BGMM,
/// `mean = 0`).
pub fn log_rho_row(cols: &[&[f64]], mean: &[f64], linv: &[f64], c: f64, out: &mut [f64]) {
    match cols.len() {
        1 => row_fixed::<1>(cols, mean, linv, c, out),
        2 => row_fixed::<2>(cols, mean, linv, c, out),
        3 => row_fixed::<3>(cols, mean, linv, c, out),
        4 => row_fixed::<4>(cols, mean, linv, c, out),
        5 => row_fixed::<5>(cols, mean, linv, c, out),
        6 => row_fixed::<6>(cols, mean, linv, c, out),
        d => row_dynamic(cols, d, mean, linv, c, out),
    }
}

#[inline(always)]
#[allow(clippy::needless_range_loop)] // index form mirrors the triangular algebra
fn row_fixed<const D: usize>(cols: &[&[f64]], mean: &[f64], linv: &[f64], c: f64, out: &mut [f64]) {
    let n = out.len();
    let mut l = [[0.0; D]; D];
    let mut m = [0.0; D];
    let mut x: [&[f64]; D] = [&[]; D];
    for i in 0..D {
        m[i] = mean[i];
        x[i] = &cols[i][..n];
        for j in 0..=i {
            l[i][j] = linv[i * D + j];
        }
    }
    for (s, o) in out.iter_mut().enumerate() {
        let mut diff = [0.0; D];
        for j in 0..D {
            diff[j] = x[j][s] - m[j];
        }
        let mut maha = 0.0;
        for i in 0..D {
            let mut y = 0.0;
            for j in 0..=i {
                y += l[i][j] * diff[j];
            }
            maha += y * y;
        }
        *o = c - 0.5 * maha;
    }
}

fn row_dynamic(cols: &[&[f64]], d: usize, mean: &[f64], linv: &[f64], c: f64, out: &mut [f64]) {
    let mut diff = vec![0.0; d];
    for (s, o) in out.iter_mut().enumerate() {
        for j in 0..d {
            diff[j] = cols[j][s] - mean[j];
        }
        let mut maha = 0.0;
        for i in 0..d {
            let y: f64 = (0..=i).map(|j| linv[i * d + j] * diff[j]).sum();
            maha += y * y;
        }
        *o = c - 0.5 * maha;
    }
}

/// Scratch buffers of the normalization pass.
#[derive(Debug, Clone)]
pub struct NormScratch {
    max: Vec<f64>,
    sum: Vec<f64>,
}

impl NormScratch {
    /// Buffers for `n` samples.
    pub fn new(n: usize) -> Self {
        Self { max: vec![0.0; n], sum: vec![0.0; n] }
    }
}

/// Result of [`normalize`].
#[derive(Debug, Clone, Copy)]
pub struct NormOut {
    /// `Σ_nk r_nk ln r_nk`.
    pub sum_r_ln_r: f64,
}

/// 10.49: `resp[k·n+i] = ρ_ik / Σ_j ρ_ij` from `w = ln ρ` (log-sum-exp), returning the
/// entropy term.
pub fn normalize(w: &[f64], k: usize, resp: &mut [f64], scratch: &mut NormScratch) -> NormOut {
    let n = scratch.max.len();
    let max = &mut scratch.max;
    let sum = &mut scratch.sum;
    max.copy_from_slice(&w[..n]);
    for c in 1..k {
        for (m, &v) in max.iter_mut().zip(&w[c * n..(c + 1) * n]) {
            *m = m.max(v);
        }
    }
    sum.iter_mut().for_each(|s| *s = 0.0);
    for c in 0..k {
        let row = &w[c * n..(c + 1) * n];
        let out = &mut resp[c * n..(c + 1) * n];
        for ((o, &v), (&m, s)) in out.iter_mut().zip(row).zip(max.iter().zip(sum.iter_mut())) {
            let e = exp_nonpositive(v - m);
            *o = e;
            *s += e;
        }
    }
    for (m, s) in max.iter_mut().zip(sum.iter_mut()) {
        // max ← max + ln Σ (the log normalizer); sum ← 1/Σ.
        *m += s.ln();
        *s = 1.0 / *s;
    }
    let mut acc = [0.0; LANES];
    for c in 0..k {
        let row = &w[c * n..(c + 1) * n];
        let out = &mut resp[c * n..(c + 1) * n];
        let mut i = 0;
        while i + LANES <= n {
            for l in 0..LANES {
                let r = out[i + l] * sum[i + l];
                out[i + l] = r;
                acc[l] += r * (row[i + l] - max[i + l]);
            }
            i += LANES;
        }
        while i < n {
            let r = out[i] * sum[i];
            out[i] = r;
            acc[0] += r * (row[i] - max[i]);
            i += 1;
        }
    }
    NormOut { sum_r_ln_r: acc.iter().sum() }
}

/// Σ_i r_i·a_i with `LANES` partial sums.
#[inline(always)]
pub fn weighted_sum(r: &[f64], a: &[f64]) -> f64 {
    let mut acc = [0.0; LANES];
    let mut rc = r.chunks_exact(LANES);
    let mut ac = a.chunks_exact(LANES);
    for (rr, aa) in (&mut rc).zip(&mut ac) {
        for l in 0..LANES {
            acc[l] += rr[l] * aa[l];
        }
    }
    let tail: f64 = rc.remainder().iter().zip(ac.remainder()).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f64>() + tail
}

/// Σ_i r_i·(a_i − ma)·(b_i − mb) with `LANES` partial sums.
#[inline(always)]
pub fn weighted_cross(r: &[f64], a: &[f64], ma: f64, b: &[f64], mb: f64) -> f64 {
    let mut acc = [0.0; LANES];
    let n = r.len();
    let (a, b) = (&a[..n], &b[..n]);
    let mut i = 0;
    while i + LANES <= n {
        for l in 0..LANES {
            acc[l] += r[i + l] * (a[i + l] - ma) * (b[i + l] - mb);
        }
        i += LANES;
    }
    let mut tail = 0.0;
    while i < n {
        tail += r[i] * (a[i] - ma) * (b[i] - mb);
        i += 1;
    }
    acc.iter().sum::<f64>() + tail
}

/// Σ_i r_i with `LANES` partial sums.
#[inline(always)]
pub fn plain_sum(r: &[f64]) -> f64 {
    let mut acc = [0.0; LANES];
    let mut rc = r.chunks_exact(LANES);
    for rr in &mut rc {
        for l in 0..LANES {
            acc[l] += rr[l];
        }
    }
    acc.iter().sum::<f64>() + rc.remainder().iter().sum::<f64>()
}

/// Euclidean statistics (10.51–10.53, scikit-learn `_estimate_gaussian_parameters`) of the
/// responsibilities `resp` for data `cols`, with `reg_covar` on the diagonal of S_k.
/// `xbar` receives x̄_k (k×d); `stats.diff` receives x̄_k − `mean0`.
pub fn euclidean_stats(
    cols: &[&[f64]],
    resp: &[f64],
    k: usize,
    mean0: &[f64],
    reg_covar: f64,
    stats: &mut Stats,
    xbar: &mut [f64],
) {
    let d = cols.len();
    let n = resp.len() / k.max(1);
    let one = |c: usize, nk_out: &mut f64, diff: &mut [f64], sk: &mut [f64], xb: &mut [f64]| {
        let r = &resp[c * n..(c + 1) * n];
        let nk = plain_sum(r) + NK_EPS;
        *nk_out = nk;
        for j in 0..d {
            let m = weighted_sum(r, cols[j]) / nk;
            xb[j] = m;
            diff[j] = m - mean0[j];
        }
        for i in 0..d {
            for j in 0..=i {
                let s = weighted_cross(r, cols[i], xb[i], cols[j], xb[j]) / nk;
                let s = if i == j { s + reg_covar } else { s };
                sk[i * d + j] = s;
                sk[j * d + i] = s;
            }
        }
    };
    let dd = d * d;
    if n * k >= PAR_MIN_CELLS {
        stats
            .nk
            .par_iter_mut()
            .zip(stats.diff.par_chunks_mut(d))
            .zip(stats.sk.par_chunks_mut(dd))
            .zip(xbar.par_chunks_mut(d))
            .enumerate()
            .for_each(|(c, (((nk, diff), sk), xb))| one(c, nk, diff, sk, xb));
    } else {
        for (c, (((nk, diff), sk), xb)) in stats
            .nk
            .iter_mut()
            .zip(stats.diff.chunks_mut(d))
            .zip(stats.sk.chunks_mut(dd))
            .zip(xbar.chunks_mut(d))
            .enumerate()
        {
            one(c, nk, diff, sk, xb);
        }
    }
}

/// E-step rows of all components: `w[c·n + i] = consts[c] − ½|L_c⁻¹(x_i − m_c)|²`, in
/// parallel over components when the problem is large (results do not depend on threads).
pub fn log_rho_rows(cols: &[&[f64]], means: &[f64], linv: &[f64], consts: &[f64], w: &mut [f64]) {
    let d = cols.len();
    let n = cols.first().map_or(0, |c| c.len());
    if n == 0 {
        return;
    }
    let row = |(c, out): (usize, &mut [f64])| {
        log_rho_row(
            cols,
            &means[c * d..(c + 1) * d],
            &linv[c * d * d..(c + 1) * d * d],
            consts[c],
            out,
        )
    };
    if w.len() >= PAR_MIN_CELLS {
        w.par_chunks_mut(n).enumerate().for_each(row);
    } else {
        w.chunks_mut(n).enumerate().for_each(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_inverse_roundtrip() {
        let a = [4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let mut l = [0.0; 9];
        let mut li = [0.0; 9];
        let h = cholesky_inverse(&a, 3, &mut l, &mut li).unwrap_or(f64::NAN);
        // L⁻¹ L = I
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|p| li[i * 3 + p] * l[p * 3 + j]).sum();
                assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        let det = 4.0 * (3.0 * 2.0 - 0.25) - 2.0 * (4.0 - 0.2) + 0.4 * (1.0 - 1.2);
        assert!((h + 0.5 * f64::ln(det)).abs() < 1e-12);
        assert!(cholesky_inverse(&[1.0, 2.0, 2.0, 1.0], 2, &mut l, &mut li).is_none());
    }
}
