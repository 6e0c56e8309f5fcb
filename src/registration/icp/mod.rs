//! Local ICP refinement of a candidate pose against the observed depth points of one instance
//! (DESIGN.md §5.4, Algorithm 1 of the paper: "local ICP each (point-to-plane, max
//! correspondence 4 mm)").
//!
//! MoPR runs thousands of these per scene (K = 50 candidates × 5 × 5 rounds × objects), so the
//! roles are fixed for speed:
//! - the **target** is the observed scene cloud of one instance ([`IcpTarget`]): its kd-tree
//!   and normals are built **once** and shared (read-only, `Sync`) by every ICP against it;
//! - the **source** is the model (surface samples in the model frame), moved by the current
//!   estimate of `target_t_source` at every iteration. Pass the samples visible from the
//!   candidate pose (what the renderer would draw), not the hidden back side: it has no
//!   counterpart in the observation and on thin parts lies within the distance limit of the
//!   front surface.
//!
//! Each iteration is one fused pass over the source: transform a point, find its nearest
//! target point on the kd-tree, reject it beyond the maximum correspondence distance, and
//! accumulate the normal equations directly (no correspondence list is materialized). Before
//! the kd-tree search, an exact proximity bitmap of the target rejects source points that
//! cannot have a target point within the (default 4 mm) limit — the kd-tree search is slowest
//! exactly for those. The single-ICP path therefore allocates nothing; large sources (≥
//! [`PARALLEL_MIN_SOURCE_POINTS`]) are split into fixed chunks evaluated with rayon into
//! per-chunk accumulators held by the reusable [`IcpWorkspace`] and summed in chunk order, so
//! the result does not depend on the thread count.
//!
//! Point-to-point uses the weighted closed form of Kabsch/Umeyama (SVD of the 3×3
//! cross-covariance); point-to-plane linearizes the plane residual `nᵀ(T·s − q)` around the
//! current pose, solves the 6×6 normal equations by Cholesky and composes the small update
//! through [`se3_exp`]. Both work in a frame centred on the transformed source centroid, which
//! decouples rotation from translation and makes the linearization better conditioned than
//! rotating about the camera origin. Statistics follow Open3D's `RegistrationResult`
//! (`fitness` = inliers / source points, `inlier_rmse` = RMS point-to-point distance of the
//! inliers) and so do the stopping rules, so results are directly comparable.

mod accumulate;
mod target;

pub use target::{estimate_normals, IcpTarget, NearestPoint, DEFAULT_NORMAL_NEIGHBOURS};

use accumulate::{Accumulator, PlaneAccumulator, PointAccumulator};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

/// Default maximum correspondence distance (m): 4 mm, DESIGN.md §5.4.
pub const DEFAULT_MAX_CORRESPONDENCE_DISTANCE_M: f64 = 0.004;
/// Default iteration cap, Open3D's `ICPConvergenceCriteria` default.
pub const DEFAULT_MAX_ITERATIONS: usize = 30;
/// Default fitness-change tolerance, Open3D's default.
pub const DEFAULT_RELATIVE_FITNESS: f64 = 1e-6;
/// Default inlier-RMSE-change tolerance (m), Open3D's default.
pub const DEFAULT_RELATIVE_RMSE_M: f64 = 1e-6;
/// Default rotation-update tolerance (rad): an update smaller than this (and smaller than
/// [`DEFAULT_MIN_UPDATE_M`] in translation) ends the iteration as converged.
pub const DEFAULT_MIN_UPDATE_RAD: f64 = 1e-8;
/// Default translation-update tolerance (m), see [`DEFAULT_MIN_UPDATE_RAD`].
pub const DEFAULT_MIN_UPDATE_M: f64 = 1e-8;
/// Sources with at least this many points evaluate correspondences in parallel (rayon).
/// Below it the serial fused loop is faster than the fork/join overhead; MoPR parallelizes
/// over candidates instead, so its 500-point models always take the serial path.
pub const PARALLEL_MIN_SOURCE_POINTS: usize = 4096;
/// Source points per parallel chunk (fixed, so the summation order is deterministic).
pub const PARALLEL_CHUNK_POINTS: usize = 1024;
/// A 6-DoF update needs at least this many correspondences; fewer ends the ICP with
/// [`IcpStop::TooFewCorrespondences`] (not converged) instead of solving a degenerate system.
pub const MIN_CORRESPONDENCES: usize = 6;

/// Errors of ICP and of building its target.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IcpError {
    /// A cloud has no points.
    #[error("the {cloud} cloud is empty")]
    EmptyCloud {
        /// `"source"` or `"target"`.
        cloud: &'static str,
    },
    /// A point coordinate is NaN or infinite.
    #[error("{cloud} point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// `"source"` or `"target"`.
        cloud: &'static str,
        /// Index of the offending point.
        index: usize,
    },
    /// A given normal is NaN, infinite or (near) zero.
    #[error("target normal {index} is non-finite or zero")]
    InvalidNormal {
        /// Index of the offending normal.
        index: usize,
    },
    /// Points and normals differ in length.
    #[error("target has {points} points but {normals} normals")]
    NormalCountMismatch {
        /// Number of points.
        points: usize,
        /// Number of normals.
        normals: usize,
    },
    /// More target points than a `u32` index can address.
    #[error("target has {points} points; at most {max} are supported")]
    TooManyPoints {
        /// Number of points given.
        points: usize,
        /// Supported maximum.
        max: usize,
    },
    /// The initial pose has a non-finite entry.
    #[error("the initial pose target_t_source is not finite")]
    NonFiniteInitialPose,
    /// A parameter is out of its valid range.
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParam {
        /// Field name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
}

/// The error metric minimized by ICP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IcpMethod {
    /// Point-to-point distance, closed-form Kabsch/Umeyama update.
    PointToPoint,
    /// Point-to-plane distance along the target normal, Gauss–Newton update (the paper's and
    /// DESIGN.md §5.4's choice).
    #[default]
    PointToPlane,
}

/// Robust weighting of the residuals (iteratively reweighted least squares). The residual is
/// the plane distance for point-to-plane and the point distance for point-to-point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RobustKernel {
    /// Plain least squares (weight 1), as Open3D's default.
    #[default]
    L2,
    /// Huber: weight 1 below `scale_m`, `scale_m / |r|` above.
    Huber {
        /// Transition scale (m).
        scale_m: f64,
    },
    /// Tukey biweight: `(1 − (r/scale_m)²)²` below `scale_m`, 0 above.
    Tukey {
        /// Rejection scale (m).
        scale_m: f64,
    },
}

impl RobustKernel {
    /// The IRLS weight of a residual `r` (m).
    #[inline]
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            RobustKernel::L2 => 1.0,
            RobustKernel::Huber { scale_m } => {
                let a = r.abs();
                if a <= scale_m {
                    1.0
                } else {
                    scale_m / a
                }
            }
            RobustKernel::Tukey { scale_m } => {
                let u = r / scale_m;
                if u.abs() >= 1.0 {
                    0.0
                } else {
                    let v = 1.0 - u * u;
                    v * v
                }
            }
        }
    }
}

/// ICP parameters. Defaults: point-to-plane, 4 mm correspondence limit (DESIGN.md §5.4),
/// Open3D's convergence criteria (30 iterations, 1e-6 changes), no robust kernel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpParams {
    /// Error metric.
    pub method: IcpMethod,
    /// Source points farther than this (m) from their nearest target point are not
    /// correspondences (they neither count as inliers nor pull the pose).
    pub max_correspondence_distance_m: f64,
    /// Maximum number of pose updates.
    pub max_iterations: usize,
    /// Stop (converged) when the fitness changes by less than this between two evaluations
    /// **and** the RMSE changes by less than [`Self::relative_rmse_m`]. As in Open3D's
    /// `ICPConvergenceCriteria.relative_fitness`, the change is an absolute difference.
    pub relative_fitness: f64,
    /// Inlier-RMSE change tolerance (m), see [`Self::relative_fitness`].
    pub relative_rmse_m: f64,
    /// Stop (converged) after an update rotating less than this (rad) and translating less
    /// than [`Self::min_update_m`]; 0 disables.
    pub min_update_rad: f64,
    /// Translation-update tolerance (m), see [`Self::min_update_rad`].
    pub min_update_m: f64,
    /// Residual weighting.
    pub robust_kernel: RobustKernel,
    /// Sources with at least this many points are evaluated in parallel; `usize::MAX` forces
    /// the single-threaded path.
    pub parallel_min_source_points: usize,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            method: IcpMethod::default(),
            max_correspondence_distance_m: DEFAULT_MAX_CORRESPONDENCE_DISTANCE_M,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            relative_fitness: DEFAULT_RELATIVE_FITNESS,
            relative_rmse_m: DEFAULT_RELATIVE_RMSE_M,
            min_update_rad: DEFAULT_MIN_UPDATE_RAD,
            min_update_m: DEFAULT_MIN_UPDATE_M,
            robust_kernel: RobustKernel::default(),
            parallel_min_source_points: PARALLEL_MIN_SOURCE_POINTS,
        }
    }
}

impl IcpParams {
    fn validate(&self) -> Result<(), IcpError> {
        let check = |name: &'static str, value: f64, ok: bool, reason: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(IcpError::InvalidParam { name, value, reason })
            }
        };
        let d = self.max_correspondence_distance_m;
        check(
            "max_correspondence_distance_m",
            d,
            d.is_finite() && d > 0.0,
            "must be finite and > 0",
        )?;
        for (name, v) in [
            ("relative_fitness", self.relative_fitness),
            ("relative_rmse_m", self.relative_rmse_m),
            ("min_update_rad", self.min_update_rad),
            ("min_update_m", self.min_update_m),
        ] {
            check(name, v, v.is_finite() && v >= 0.0, "must be finite and >= 0")?;
        }
        match self.robust_kernel {
            RobustKernel::L2 => Ok(()),
            RobustKernel::Huber { scale_m } | RobustKernel::Tukey { scale_m } => check(
                "robust_kernel.scale_m",
                scale_m,
                scale_m.is_finite() && scale_m > 0.0,
                "must be finite and > 0",
            ),
        }
    }
}

/// Why the iteration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcpStop {
    /// Fitness and RMSE changed less than their tolerances (converged).
    Converged,
    /// The last update was below `min_update_rad` / `min_update_m` (converged).
    SmallUpdate,
    /// `max_iterations` updates were applied (not converged).
    MaxIterations,
    /// Fewer than [`MIN_CORRESPONDENCES`] correspondences within the distance limit: the pose
    /// is left where it was (not converged). This is the outcome for a source far from the
    /// target.
    TooFewCorrespondences,
    /// The normal equations were singular even after damping (not converged; the pose is the
    /// last one with a regular system).
    Degenerate,
}

/// The outcome of one ICP, with the statistics of the returned pose (as Open3D's
/// `RegistrationResult`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The refined pose of the source (model) in the target (camera) frame.
    pub target_t_source: Isometry3<f64>,
    /// RMS point-to-point distance of the inlier correspondences (m); 0 with no inliers.
    pub inlier_rmse_m: f64,
    /// Inliers / source points, in `[0, 1]`.
    pub fitness: f64,
    /// Number of inlier correspondences.
    pub inliers: usize,
    /// Number of pose updates applied.
    pub iterations: usize,
    /// Whether a convergence criterion (not a cap or a failure) ended the iteration.
    pub converged: bool,
    /// Why the iteration ended.
    pub stop: IcpStop,
}

/// Reusable scratch space of [`run`]: per-chunk accumulators for the parallel path. Create one
/// per thread (e.g. per rayon worker in MoPR) and reuse it; after the first call of a given
/// size no call allocates.
#[derive(Debug, Default, Clone)]
pub struct IcpWorkspace {
    plane_chunks: Vec<PlaneAccumulator>,
    point_chunks: Vec<PointAccumulator>,
}

impl IcpWorkspace {
    /// An empty workspace (allocates lazily).
    pub fn new() -> Self {
        Self::default()
    }
}

/// One nearest-neighbour correspondence within the distance limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Source point index.
    pub source: u32,
    /// Target point index.
    pub target: u32,
    /// Point-to-point distance (m).
    pub distance_m: f64,
}

/// Refines `init_target_t_source` so that `source` (model points, model frame) moved by it
/// matches `target` (paper Algorithm 1, "local ICP").
///
/// Returns an error only for invalid input (empty or non-finite source, non-finite initial
/// pose, invalid parameters); a source without enough correspondences, or a degenerate
/// geometry, is a normal outcome reported by [`IcpResult::stop`] with `converged = false`.
pub fn run(
    target: &IcpTarget,
    source: &[Point3<f64>],
    init_target_t_source: &Isometry3<f64>,
    params: &IcpParams,
    workspace: &mut IcpWorkspace,
) -> Result<IcpResult, IcpError> {
    params.validate()?;
    if source.is_empty() {
        return Err(IcpError::EmptyCloud { cloud: "source" });
    }
    let mut sum = Vector3::zeros();
    for (index, p) in source.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(IcpError::NonFinitePoint { cloud: "source", index });
        }
        sum += p.coords;
    }
    let finite_pose = init_target_t_source.translation.vector.iter().all(|v| v.is_finite())
        && init_target_t_source.rotation.coords.iter().all(|v| v.is_finite());
    if !finite_pose {
        return Err(IcpError::NonFiniteInitialPose);
    }
    let centroid = Point3::from(sum / source.len() as f64);
    let ctx = Context {
        target,
        source,
        centroid,
        max_distance_sq: params.max_correspondence_distance_m.powi(2),
        kernel: params.robust_kernel,
        parallel: source.len() >= params.parallel_min_source_points,
        use_near_grid: target.has_near_grid_for(params.max_correspondence_distance_m),
    };
    match params.method {
        IcpMethod::PointToPlane => {
            iterate::<PlaneAccumulator>(&ctx, init_target_t_source, params, workspace)
        }
        IcpMethod::PointToPoint => {
            iterate::<PointAccumulator>(&ctx, init_target_t_source, params, workspace)
        }
    }
}

/// The inlier correspondences of `source` moved by `target_t_source` (nearest target point
/// within `max_distance_m`), written into `out` (cleared first; reuses its capacity).
pub fn correspondences(
    target: &IcpTarget,
    source: &[Point3<f64>],
    target_t_source: &Isometry3<f64>,
    max_distance_m: f64,
    out: &mut Vec<Correspondence>,
) {
    out.clear();
    let max_sq = max_distance_m * max_distance_m;
    for (i, s) in source.iter().enumerate() {
        let p = target_t_source * s;
        let NearestPoint { index: j, distance_sq_m2: d2 } = target.nearest(&p);
        if d2 <= max_sq {
            out.push(Correspondence { source: i as u32, target: j as u32, distance_m: d2.sqrt() });
        }
    }
}

struct Context<'a> {
    target: &'a IcpTarget,
    source: &'a [Point3<f64>],
    centroid: Point3<f64>,
    max_distance_sq: f64,
    kernel: RobustKernel,
    parallel: bool,
    use_near_grid: bool,
}

/// The main loop; mirrors Open3D's `RegistrationICP`: evaluate, test convergence against the
/// previous evaluation, solve, update.
fn iterate<A: Accumulator>(
    ctx: &Context<'_>,
    init: &Isometry3<f64>,
    params: &IcpParams,
    ws: &mut IcpWorkspace,
) -> Result<IcpResult, IcpError> {
    let n_source = ctx.source.len() as f64;
    let mut pose = *init;
    let mut previous: Option<(f64, f64)> = None;
    let mut iterations = 0;
    let mut small_update = false;
    loop {
        let c = pose * ctx.centroid;
        let acc: A = if ctx.parallel {
            evaluate_parallel(ctx, &pose, &c, A::chunks(ws))
        } else {
            evaluate_serial(ctx, &pose, &c, 0, ctx.source.len())
        };
        let inliers = acc.inliers();
        let fitness = inliers as f64 / n_source;
        let rmse = if inliers > 0 { (acc.sum_distance_sq() / inliers as f64).sqrt() } else { 0.0 };
        let finish = |stop: IcpStop| IcpResult {
            target_t_source: pose,
            inlier_rmse_m: rmse,
            fitness,
            inliers,
            iterations,
            converged: matches!(stop, IcpStop::Converged | IcpStop::SmallUpdate),
            stop,
        };
        if let Some((f0, r0)) = previous {
            if (fitness - f0).abs() < params.relative_fitness
                && (rmse - r0).abs() < params.relative_rmse_m
            {
                return Ok(finish(IcpStop::Converged));
            }
        }
        if small_update {
            return Ok(finish(IcpStop::SmallUpdate));
        }
        if inliers < MIN_CORRESPONDENCES {
            return Ok(finish(IcpStop::TooFewCorrespondences));
        }
        if iterations >= params.max_iterations {
            return Ok(finish(IcpStop::MaxIterations));
        }
        let Some(c_t_c) = acc.solve() else {
            return Ok(finish(IcpStop::Degenerate));
        };
        // The update is expressed in the frame centred at c: T ← Tr(c)·Δ·Tr(−c)·T.
        let to_c = Translation3::from(c.coords);
        let mut next = to_c * c_t_c * to_c.inverse() * pose;
        next.rotation = UnitQuaternion::new_normalize(next.rotation.into_inner());
        pose = next;
        iterations += 1;
        small_update = c_t_c.rotation.angle() < params.min_update_rad
            && c_t_c.translation.vector.norm() < params.min_update_m;
        previous = Some((fitness, rmse));
    }
}

/// Fused transform + nearest neighbour + accumulate over `source[start..end]`.
#[inline]
fn evaluate_serial<A: Accumulator>(
    ctx: &Context<'_>,
    pose: &Isometry3<f64>,
    c: &Point3<f64>,
    start: usize,
    end: usize,
) -> A {
    let r = pose.rotation.to_rotation_matrix().into_inner();
    let t = pose.translation.vector;
    let mut acc = A::default();
    let target = ctx.target;
    for s in &ctx.source[start..end] {
        let p = r * s.coords + t;
        let found = if ctx.use_near_grid {
            target.nearest_if_near(&Point3::from(p))
        } else {
            Some(target.nearest(&Point3::from(p)))
        };
        let Some(NearestPoint { index: j, distance_sq_m2: d2 }) = found else {
            continue;
        };
        if d2 <= ctx.max_distance_sq {
            let q = target.points()[j].coords;
            let n = target.normals()[j];
            acc.add(&(p - c.coords), &(q - c.coords), &n, d2, &ctx.kernel);
        }
    }
    acc
}

fn evaluate_parallel<A: Accumulator>(
    ctx: &Context<'_>,
    pose: &Isometry3<f64>,
    c: &Point3<f64>,
    chunks: &mut Vec<A>,
) -> A {
    let n = ctx.source.len();
    let n_chunks = n.div_ceil(PARALLEL_CHUNK_POINTS);
    chunks.clear();
    chunks.resize(n_chunks, A::default());
    chunks.par_iter_mut().enumerate().for_each(|(k, slot)| {
        let start = k * PARALLEL_CHUNK_POINTS;
        let end = (start + PARALLEL_CHUNK_POINTS).min(n);
        *slot = evaluate_serial(ctx, pose, c, start, end);
    });
    let mut total = A::default();
    for a in chunks.iter() {
        total.merge(a);
    }
    total
}

#[cfg(test)]
mod tests;
