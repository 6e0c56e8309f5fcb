//! Sufficient statistics of one ICP evaluation and the update they determine: the 6×6
//! point-to-plane normal equations and the weighted point-to-point cross-covariance.
//! All vectors are expressed relative to the centre `c` (the transformed source centroid), so
//! the update returned by `solve` is `c_T_c`, applied as `Tr(c)·Δ·Tr(−c)`.

use super::{IcpWorkspace, RobustKernel};
use crate::geometry::lie::se3_exp;
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// Relative Levenberg damping added to the diagonal of the point-to-plane normal equations
/// (× mean diagonal). Negligible for a well-posed system (relative step change ~1e-9); for a
/// degenerate one (a planar or cylindrical observation leaves directions unconstrained) it
/// keeps the unconstrained components of the update at zero instead of amplifying round-off.
const PLANE_DAMPING_REL: f64 = 1e-9;

/// Stronger damping tried once when Cholesky fails with [`PLANE_DAMPING_REL`].
const PLANE_DAMPING_FALLBACK_REL: f64 = 1e-6;

/// Inlier count and squared-distance sum, kept alike by every accumulator.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct InlierTally {
    inliers: usize,
    sum_d2: f64,
}

impl InlierTally {
    #[inline(always)]
    fn record(&mut self, d2: f64) {
        self.inliers += 1;
        self.sum_d2 += d2;
    }

    fn merge(&mut self, o: &Self) {
        self.inliers += o.inliers;
        self.sum_d2 += o.sum_d2;
    }
}

/// The statistics an ICP iteration accumulates per inlier correspondence.
pub(super) trait Accumulator: Default + Clone + Send + Sync {
    /// Adds one correspondence: source point `p`, target point `q` (both relative to `c`),
    /// target normal `n`, squared distance `d2`.
    fn add(
        &mut self,
        p: &Vector3<f64>,
        q: &Vector3<f64>,
        n: &Vector3<f64>,
        d2: f64,
        kernel: &RobustKernel,
    );
    /// Sums another accumulator into this one.
    fn merge(&mut self, other: &Self);
    /// Inlier count and squared-distance sum so far.
    fn tally(&self) -> &InlierTally;
    /// Number of inliers added.
    fn inliers(&self) -> usize {
        self.tally().inliers
    }
    /// Sum of squared point distances of the inliers.
    fn sum_distance_sq(&self) -> f64 {
        self.tally().sum_d2
    }
    /// The update `c_T_c`, or `None` for a singular system.
    fn solve(&self) -> Option<Isometry3<f64>>;
    /// This accumulator's chunk buffer in the workspace.
    fn chunks(ws: &mut IcpWorkspace) -> &mut Vec<Self>;
}

/// Point-to-plane: `r = nᵀ(p − q)`, Jacobian w.r.t. the twist `(ρ, ω)` of a left update
/// `J = [n, p × n]`; accumulates the upper triangle of `Σ w J Jᵀ` and `Σ w J r`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct PlaneAccumulator {
    jtj: [f64; 21],
    jtr: [f64; 6],
    tally: InlierTally,
}

impl Accumulator for PlaneAccumulator {
    #[inline(always)]
    fn add(
        &mut self,
        p: &Vector3<f64>,
        q: &Vector3<f64>,
        n: &Vector3<f64>,
        d2: f64,
        kernel: &RobustKernel,
    ) {
        let r = n.dot(&(p - q));
        let w = kernel.weight(r);
        let pxn = p.cross(n);
        let j = [n.x, n.y, n.z, pxn.x, pxn.y, pxn.z];
        let mut k = 0;
        for a in 0..6 {
            let wja = w * j[a];
            for b in j.iter().skip(a) {
                self.jtj[k] += wja * b;
                k += 1;
            }
            self.jtr[a] += wja * r;
        }
        self.tally.record(d2);
    }

    fn merge(&mut self, o: &Self) {
        for (a, b) in self.jtj.iter_mut().zip(o.jtj.iter()) {
            *a += b;
        }
        for (a, b) in self.jtr.iter_mut().zip(o.jtr.iter()) {
            *a += b;
        }
        self.tally.merge(&o.tally);
    }

    fn tally(&self) -> &InlierTally {
        &self.tally
    }

    fn solve(&self) -> Option<Isometry3<f64>> {
        let mut a = Matrix6::zeros();
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                a[(i, j)] = self.jtj[k];
                a[(j, i)] = self.jtj[k];
                k += 1;
            }
        }
        let b = -Vector6::from_column_slice(&self.jtr);
        let mean_diag = a.trace() / 6.0;
        if !(mean_diag.is_finite() && mean_diag > 0.0) {
            return None;
        }
        for rel in [PLANE_DAMPING_REL, PLANE_DAMPING_FALLBACK_REL] {
            let mut damped = a;
            for i in 0..6 {
                damped[(i, i)] += rel * mean_diag;
            }
            if let Some(chol) = damped.cholesky() {
                let xi = chol.solve(&b);
                if xi.iter().all(|v| v.is_finite()) {
                    return Some(se3_exp(&xi));
                }
            }
        }
        None
    }

    fn chunks(ws: &mut IcpWorkspace) -> &mut Vec<Self> {
        &mut ws.plane_chunks
    }
}

/// Point-to-point: weighted sums for the Kabsch/Umeyama closed form.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct PointAccumulator {
    sum_w: f64,
    sum_p: Vector3<f64>,
    sum_q: Vector3<f64>,
    sum_pq: Matrix3<f64>,
    tally: InlierTally,
}

impl Accumulator for PointAccumulator {
    #[inline(always)]
    fn add(
        &mut self,
        p: &Vector3<f64>,
        q: &Vector3<f64>,
        _n: &Vector3<f64>,
        d2: f64,
        kernel: &RobustKernel,
    ) {
        let w = kernel.weight(d2.sqrt());
        self.sum_w += w;
        self.sum_p += p * w;
        self.sum_q += q * w;
        self.sum_pq += (p * w) * q.transpose();
        self.tally.record(d2);
    }

    fn merge(&mut self, o: &Self) {
        self.sum_w += o.sum_w;
        self.sum_p += o.sum_p;
        self.sum_q += o.sum_q;
        self.sum_pq += o.sum_pq;
        self.tally.merge(&o.tally);
    }

    fn tally(&self) -> &InlierTally {
        &self.tally
    }

    fn solve(&self) -> Option<Isometry3<f64>> {
        if !(self.sum_w.is_finite() && self.sum_w > 0.0) {
            return None;
        }
        let p_mean = self.sum_p / self.sum_w;
        let q_mean = self.sum_q / self.sum_w;
        // Cross-covariance H = Σ w (p − p̄)(q − q̄)ᵀ; R = V·diag(1, 1, det(V Uᵀ))·Uᵀ.
        let h = self.sum_pq - p_mean * q_mean.transpose() * self.sum_w;
        let svd = h.svd(true, true);
        let (u, v_t) = (svd.u?, svd.v_t?);
        let v = v_t.transpose();
        let mut d = Matrix3::identity();
        if (v * u.transpose()).determinant() < 0.0 {
            d[(2, 2)] = -1.0;
        }
        let r = v * d * u.transpose();
        if !r.iter().all(|x| x.is_finite()) {
            return None;
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let t = q_mean - rot * p_mean;
        Some(Isometry3::from_parts(Translation3::from(t), rot))
    }

    fn chunks(ws: &mut IcpWorkspace) -> &mut Vec<Self> {
        &mut ws.point_chunks
    }
}
