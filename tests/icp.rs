//! Integration tests of `registration::icp` on the real CAD meshes (BOP layout, mm → m) with
//! sparse, noisy, partial observations: the camera-visible side of the surface, cut by an
//! occluding half-space, subsampled, with 0.5 mm Gaussian noise and outliers.

// Test fixtures: helpers outside `#[test]` fns unwrap like the tests (a failure is a test
// failure), which `allow-unwrap-in-tests` does not cover.
#![allow(clippy::unwrap_used)]

use crate::support::shared_models;
use glint::geometry::lie::{geodesic_distance, so3_exp};
use glint::geometry::mesh::TriMesh;
use glint::geometry::mesh_io::load_bop_model;
use glint::geometry::model::sample_surface;
use glint::geometry::models_info::{read_models_info, MM_PER_M};
use glint::geometry::symmetry::SymmetrySet;
use glint::registration::icp::{
    correspondences, estimate_normals, run, IcpMethod, IcpParams, IcpStop, IcpTarget, IcpWorkspace,
    RobustKernel,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Observation noise, DESIGN-level D415 depth noise at ~0.5 m.
const NOISE_SIGMA_M: f64 = 0.0005;
/// Points kept in one observation.
const OBSERVED_POINTS: usize = 1500;
/// Model surface samples used as the ICP source (MoPR-sized).
const MODEL_POINTS: usize = 500;
/// Fraction of observation points replaced by outliers.
const OUTLIER_FRACTION: f64 = 0.03;
/// The occluding half-space starts this fraction of the object radius from its centre
/// (hides roughly the outer 20 % of the visible side).
const OCCLUDER_OFFSET_REL: f64 = 0.5;
/// Largest initial rotation offset tested (rad).
const MAX_OFFSET_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// Largest initial translation offset tested (m).
const MAX_OFFSET_M: f64 = 0.005;
/// Point-to-point is tested from offsets half as large: its basin on sparse partial
/// observations is narrower (from 10° it ends up to 5.4 % of the diameter off on obj 3).
const POINT_TO_POINT_OFFSET_SCALE: f64 = 0.5;
/// Required final rotation accuracy (rad), modulo the model's symmetries.
const ROT_TOL_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;
/// Required final translation accuracy (m).
const TRANS_TOL_M: f64 = 0.001;
/// Alternative accuracy criterion for point-to-plane: ADD (modulo symmetries) below this
/// fraction of the diameter (4 %: 1.3–3.5 mm for these parts, 2.5× tighter than BOP's 10 %).
const ADD_TOL_REL: f64 = 0.04;
/// The same for point-to-point, which has a narrower basin and the sampling bias of matching
/// points to a sparse cloud: 5 % (1.6–4.3 mm).
const ADD_TOL_REL_POINT_TO_POINT: f64 = 0.05;
/// Iteration cap of the coarse-to-fine stages: point-to-point converges only linearly, so
/// Open3D's 30 can stop it short of the minimum from a 10° start.
const SCHEDULE_MAX_ITERATIONS: usize = 100;
/// The kernel of the 4 mm stage: Tukey at half the limit.
const FINE_KERNEL: RobustKernel = RobustKernel::Tukey { scale_m: 0.002 };

/// `n` area-uniform surface samples of `mesh` with face normals, seeded from `rng`.
fn samples(
    mesh: &TriMesh,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let s = sample_surface(mesh, n, rng.random::<u64>());
    assert_eq!(s.points.len(), n);
    (s.points, s.normals)
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v: Vector3<f64> = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n2 = v.norm_squared();
        if n2 > 1e-6 && n2 <= 1.0 {
            return v / n2.sqrt();
        }
    }
}

/// A camera-frame observation of `model` at `cam_t_obj`: the visible side (normal facing the
/// camera at the origin), minus an occluded half-space, subsampled, noisy, with outliers.
fn observe(
    samples: &(Vec<Point3<f64>>, Vec<Vector3<f64>>),
    cam_t_obj: &Isometry3<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<Point3<f64>> {
    let centre = cam_t_obj * centroid(&samples.0);
    // Occluder: drops the part of the object beyond a plane through the centre shifted by
    // OCCLUDER_OFFSET_REL of its radius, along a random direction across the line of sight.
    let view = centre.coords.normalize();
    let cut_dir = random_unit(rng).cross(&view).normalize();
    let radius = samples.0.iter().map(|p| (cam_t_obj * p - centre).norm()).fold(0.0, f64::max);
    let mut visible: Vec<Point3<f64>> = samples
        .0
        .iter()
        .zip(&samples.1)
        .map(|(p, n)| (cam_t_obj * p, cam_t_obj * n))
        .filter(|(p, n)| n.dot(&(-p.coords).normalize()) > 0.1)
        .filter(|(p, _)| (p - centre).dot(&cut_dir) < OCCLUDER_OFFSET_REL * radius)
        .map(|(p, _)| p)
        .collect();
    assert!(visible.len() > OBSERVED_POINTS, "{} visible", visible.len());
    // Subsample without replacement (partial Fisher–Yates).
    for i in 0..OBSERVED_POINTS {
        let j = rng.random_range(i..visible.len());
        visible.swap(i, j);
    }
    visible.truncate(OBSERVED_POINTS);
    let noise = Normal::new(0.0, NOISE_SIGMA_M).unwrap();
    for p in visible.iter_mut() {
        *p += Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng));
    }
    // Outliers uniformly in the object's bounding cube enlarged by 1 cm.
    let n_out = (OUTLIER_FRACTION * OBSERVED_POINTS as f64) as usize;
    for i in 0..n_out {
        let half = radius + 0.01;
        let p = centre
            + Vector3::new(
                rng.random_range(-half..half),
                rng.random_range(-half..half),
                rng.random_range(-half..half),
            );
        visible[i * (OBSERVED_POINTS / n_out)] = p;
    }
    visible
}

/// The model samples whose normal faces the camera at `cam_t_obj`: what MoPR feeds ICP for a
/// candidate (the model surface it would render), never the hidden back side, which has no
/// counterpart in the observation and would be pulled onto the front of thin parts.
fn visible_source(
    samples: &(Vec<Point3<f64>>, Vec<Vector3<f64>>),
    cam_t_obj: &Isometry3<f64>,
) -> Vec<Point3<f64>> {
    samples
        .0
        .iter()
        .zip(&samples.1)
        .filter(|(p, n)| (cam_t_obj * *n).dot(&(-(cam_t_obj * *p).coords)) > 0.0)
        .map(|(p, _)| *p)
        .collect()
}

fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    let s: Vector3<f64> = points.iter().map(|p| p.coords).sum();
    Point3::from(s / points.len() as f64)
}

/// Rotation and translation errors of `est` against the closest symmetric version of `gt`.
fn pose_error(est: &Isometry3<f64>, gt: &Isometry3<f64>, syms: &SymmetrySet) -> (f64, f64) {
    syms.transforms()
        .iter()
        .map(|s| {
            let g = gt * s;
            (
                geodesic_distance(
                    &est.rotation.to_rotation_matrix(),
                    &g.rotation.to_rotation_matrix(),
                ),
                (est.translation.vector - g.translation.vector).norm(),
            )
        })
        .fold((f64::INFINITY, f64::INFINITY), |a, b| if b.0 < a.0 { b } else { a })
}

/// ADD modulo symmetries: the mean distance between the model samples moved by `est` and by
/// the closest symmetric version of `gt` (m).
fn add_error(
    est: &Isometry3<f64>,
    gt: &Isometry3<f64>,
    syms: &SymmetrySet,
    pts: &[Point3<f64>],
) -> f64 {
    syms.transforms()
        .iter()
        .map(|s| {
            let g = gt * s;
            pts.iter().map(|p| (est * p - g * p).norm()).sum::<f64>() / pts.len() as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// `gt` perturbed by a rotation of up to `max_rad` about the object centre and a translation of
/// up to `max_m`.
fn offset_pose(
    gt: &Isometry3<f64>,
    model_centroid: &Point3<f64>,
    max_rad: f64,
    max_m: f64,
    rng: &mut ChaCha8Rng,
) -> Isometry3<f64> {
    let c = gt * model_centroid;
    let rot = so3_exp(&(random_unit(rng) * rng.random_range(0.3..1.0) * max_rad));
    let about_c = Translation3::from(c.coords)
        * UnitQuaternion::from_rotation_matrix(&rot)
        * Translation3::from(-c.coords);
    let t = random_unit(rng) * rng.random_range(0.3..1.0) * max_m;
    Translation3::from(t) * about_c * gt
}

/// `unit` = gt·(offset drawn with max 1 rad / 1 m), rescaled to at most `max_rad` / `max_m`.
fn scaled_offset(case: &Case, unit: &Isometry3<f64>, max_rad: f64, max_m: f64) -> Isometry3<f64> {
    let c = case.gt * case.model_centroid;
    // unit = Tr(t)·Tr(c)·R·Tr(−c)·gt: recover R and t, scale both.
    let delta = unit * case.gt.inverse();
    let r = delta.rotation;
    let t = delta.translation.vector - (c.coords - r * c.coords);
    let r_scaled = UnitQuaternion::from_scaled_axis(r.scaled_axis() * max_rad);
    Translation3::from(t * max_m + c.coords) * r_scaled * Translation3::from(-c.coords) * case.gt
}

struct Case {
    /// All model samples (model frame) and their normals.
    model_all: (Vec<Point3<f64>>, Vec<Vector3<f64>>),
    /// The source for starts near `gt`: model samples visible from the camera at `gt`.
    model: Vec<Point3<f64>>,
    model_centroid: Point3<f64>,
    target: IcpTarget,
    gt: Isometry3<f64>,
    syms: SymmetrySet,
    diameter_m: f64,
}

fn cases(seed: u64) -> Vec<Case> {
    let root = shared_models();
    let infos = read_models_info(&root.join("models_info.json")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    infos
        .iter()
        .map(|(id, info)| {
            let mesh = load_bop_model(&root.join(format!("obj_{id:06}.ply"))).unwrap();
            let dense = samples(&mesh, 20_000, &mut rng);
            let model_all = samples(&mesh, 2 * MODEL_POINTS, &mut rng);
            let model_centroid = centroid(&model_all.0);
            let gt = Isometry3::from_parts(
                Translation3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(0.45..0.6),
                ),
                UnitQuaternion::from_scaled_axis(
                    random_unit(&mut rng) * rng.random_range(0.0..3.1),
                ),
            ) * Translation3::from(-model_centroid.coords);
            let scene = observe(&dense, &gt, &mut rng);
            let normals = estimate_normals(&scene, 20, &Point3::origin()).unwrap();
            let target = IcpTarget::new(scene, Some(normals)).unwrap();
            let syms = SymmetrySet::from_bop(info, 0.5_f64.to_radians()).unwrap();
            let model = visible_source(&model_all, &gt);
            Case {
                model_all,
                model,
                model_centroid,
                target,
                gt,
                syms,
                diameter_m: info.diameter / MM_PER_M,
            }
        })
        .collect()
}

/// Whether `est` is accurate: rotation < 1° and translation < 1 mm, or (for the weakly
/// constrained cases the sparse partial observation leaves) ADD modulo symmetries below
/// [`ADD_TOL_REL`] (point-to-plane) or [`ADD_TOL_REL_POINT_TO_POINT`] of the diameter.
fn accurate(case: &Case, est: &Isometry3<f64>, method: IcpMethod) -> (bool, f64, f64, f64) {
    let (er, et) = pose_error(est, &case.gt, &case.syms);
    let add = add_error(est, &case.gt, &case.syms, &case.model_all.0) / case.diameter_m;
    let add_tol = match method {
        IcpMethod::PointToPlane => ADD_TOL_REL,
        IcpMethod::PointToPoint => ADD_TOL_REL_POINT_TO_POINT,
    };
    ((er < ROT_TOL_RAD && et < TRANS_TOL_M) || add < add_tol, er, et, add)
}

/// The schedule the accuracy tests use. DESIGN.md §5.4's 4 mm limit cannot see a 10°/5 mm
/// offset of a 3–9 cm part (points move up to ~12 mm), so the refinement is coarse-to-fine:
/// one ICP at 12 mm, then one at the default 4 mm. Both use a Tukey kernel: with plain least
/// squares, the 2–4 mm mismatches of a partial, noisy observation (occlusion boundary,
/// outliers near the surface) bias the optimum by 1–4 % of the diameter even when started at
/// the ground truth; Tukey at half the distance limit removes most of that bias.
fn coarse_to_fine(
    case: &Case,
    init: &Isometry3<f64>,
    method: IcpMethod,
    ws: &mut IcpWorkspace,
) -> glint::registration::icp::IcpResult {
    let coarse = IcpParams {
        method,
        max_correspondence_distance_m: 0.012,
        robust_kernel: RobustKernel::Tukey { scale_m: 0.006 },
        max_iterations: SCHEDULE_MAX_ITERATIONS,
        ..IcpParams::default()
    };
    let fine = IcpParams {
        method,
        robust_kernel: FINE_KERNEL,
        max_iterations: SCHEDULE_MAX_ITERATIONS,
        ..IcpParams::default()
    };
    let source = visible_source(&case.model_all, init);
    let r1 = run(&case.target, &source, init, &coarse, ws).unwrap();
    run(&case.target, &source, &r1.target_t_source, &fine, ws).unwrap()
}

#[test]
fn converges_on_cad_models_from_offsets_both_methods() {
    let mut ws = IcpWorkspace::new();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut worst = [(0.0_f64, 0.0_f64, 0.0_f64); 2];
    let mut runs = 0;
    for case in cases(2026) {
        for _ in 0..6 {
            let unit_offset = offset_pose(&case.gt, &case.model_centroid, 1.0, 1.0, &mut rng);
            for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
                let scale = match method {
                    IcpMethod::PointToPlane => 1.0,
                    IcpMethod::PointToPoint => POINT_TO_POINT_OFFSET_SCALE,
                };
                let init = scaled_offset(
                    &case,
                    &unit_offset,
                    MAX_OFFSET_RAD * scale,
                    MAX_OFFSET_M * scale,
                );
                let res = coarse_to_fine(&case, &init, method, &mut ws);
                let (ok, er, et, add) = accurate(&case, &res.target_t_source, method);
                assert!(
                    ok,
                    "{method:?}, diameter {:.3} m: {:.3}° {:.3} mm ADD {:.2}% after {res:?}",
                    case.diameter_m,
                    er.to_degrees(),
                    et * 1e3,
                    add * 100.0
                );
                assert!(res.fitness > 0.3, "{res:?}");
                let w = &mut worst[method as usize];
                *w = (w.0.max(er), w.1.max(et), w.2.max(add));
                runs += 1;
            }
        }
    }
    for (name, w) in ["point-to-point", "point-to-plane"].iter().zip(worst) {
        eprintln!(
            "icp {name}: {} runs, worst {:.3}° {:.3} mm ADD {:.2}% of diameter",
            runs / 2,
            w.0.to_degrees(),
            w.1 * 1e3,
            w.2 * 100.0
        );
    }
}

#[test]
fn single_4mm_call_converges_from_small_offsets() {
    // Within the 4 mm basin (≤ 3°, ≤ 2 mm) one call at the default limit suffices.
    let mut ws = IcpWorkspace::new();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for case in cases(7) {
        for _ in 0..4 {
            let init =
                offset_pose(&case.gt, &case.model_centroid, 3f64.to_radians(), 0.002, &mut rng);
            let params = IcpParams { robust_kernel: FINE_KERNEL, ..IcpParams::default() };
            let source = visible_source(&case.model_all, &init);
            let res = run(&case.target, &source, &init, &params, &mut ws).unwrap();
            let (ok, er, et, add) = accurate(&case, &res.target_t_source, IcpMethod::PointToPlane);
            assert!(ok, "{er} rad {et} m ADD {add} {res:?}");
            assert!(res.converged, "{res:?}");
        }
    }
}

#[test]
fn correspondence_limit_is_respected() {
    let case = cases(11).remove(1);
    let mut ws = IcpWorkspace::new();
    let init = case.gt;
    let params = IcpParams::default();
    let res = run(&case.target, &case.model, &init, &params, &mut ws).unwrap();
    let mut corr = Vec::new();
    correspondences(
        &case.target,
        &case.model,
        &res.target_t_source,
        params.max_correspondence_distance_m,
        &mut corr,
    );
    assert_eq!(corr.len(), res.inliers);
    assert!(corr.iter().all(|c| c.distance_m <= params.max_correspondence_distance_m));
    // A limit smaller than the noise keeps only a few inliers.
    let tight = IcpParams { max_correspondence_distance_m: 1e-5, ..params };
    let res_tight = run(&case.target, &case.model, &init, &tight, &mut ws).unwrap();
    assert!(res_tight.inliers < res.inliers / 10, "{res_tight:?}");
}

#[test]
fn far_away_cloud_gives_zero_inliers_and_no_movement() {
    let case = cases(13).remove(0);
    let mut ws = IcpWorkspace::new();
    // The model placed 10 cm beside its observation.
    let init = Translation3::new(0.1, 0.0, 0.0) * case.gt;
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let params = IcpParams { method, ..IcpParams::default() };
        let res = run(&case.target, &case.model, &init, &params, &mut ws).unwrap();
        assert_eq!(res.inliers, 0);
        assert_eq!(res.fitness, 0.0);
        assert_eq!(res.stop, IcpStop::TooFewCorrespondences);
        assert!(!res.converged);
        assert_eq!(res.target_t_source, init);
    }
}

#[test]
fn outliers_beyond_the_limit_do_not_change_the_result() {
    let case = cases(17).remove(2);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let init = offset_pose(&case.gt, &case.model_centroid, 3f64.to_radians(), 0.002, &mut rng);
    let mut ws = IcpWorkspace::new();
    let params = IcpParams::default();
    let clean_target =
        IcpTarget::new(case.target.points().to_vec(), Some(case.target.normals().to_vec()))
            .unwrap();
    let clean = run(&clean_target, &case.model, &init, &params, &mut ws).unwrap();
    // 2000 outliers on a shell 8–15 cm from the object: never within 4 mm of a source point.
    let c = case.gt * case.model_centroid;
    let mut points = case.target.points().to_vec();
    let mut normals = case.target.normals().to_vec();
    for _ in 0..2000 {
        points.push(c + random_unit(&mut rng) * rng.random_range(0.08..0.15));
        normals.push(random_unit(&mut rng));
    }
    let noisy_target = IcpTarget::new(points, Some(normals)).unwrap();
    let noisy = run(&noisy_target, &case.model, &init, &params, &mut ws).unwrap();
    assert_eq!(clean, noisy);
}

#[test]
fn robust_kernel_tolerates_near_outliers() {
    // Multipath "ghost" depth of shiny metal: on one side of the part every other point is
    // pushed 3 mm towards the camera, inside the 4 mm limit; Tukey at 2 mm keeps the pose
    // accurate and closer than plain least squares (0.75 % vs 1.38 % of the diameter here).
    let case = cases(19).remove(3);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let c = case.gt * case.model_centroid;
    let side = random_unit(&mut rng).cross(&c.coords).normalize();
    let mut points = case.target.points().to_vec();
    for (i, p) in points.iter_mut().enumerate() {
        if i % 2 == 0 && (*p - c).dot(&side) > 0.0 {
            *p -= p.coords.normalize() * 0.003;
        }
    }
    let target = IcpTarget::new(points, None).unwrap();
    let mut ws = IcpWorkspace::new();
    let init = offset_pose(&case.gt, &case.model_centroid, 2f64.to_radians(), 0.001, &mut rng);
    let params = IcpParams { robust_kernel: FINE_KERNEL, ..IcpParams::default() };
    let res = run(&target, &case.model, &init, &params, &mut ws).unwrap();
    let (ok, er, et, add) = accurate(&case, &res.target_t_source, IcpMethod::PointToPlane);
    assert!(ok, "{er} rad {et} m ADD {add} {res:?}");
    let l2 = run(&target, &case.model, &init, &IcpParams::default(), &mut ws).unwrap();
    let add_l2 =
        add_error(&l2.target_t_source, &case.gt, &case.syms, &case.model_all.0) / case.diameter_m;
    eprintln!(
        "ghost depth: ADD Tukey {:.2}% vs L2 {:.2}% of diameter",
        add * 100.0,
        add_l2 * 100.0
    );
    assert!(add < add_l2, "Tukey ADD {add} vs L2 {add_l2}");
}

mod allocation {
    //! A warmed-up single-threaded ICP allocates nothing (counted per thread, so other tests
    //! running concurrently do not interfere).
    use super::*;
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    struct Counting;
    thread_local! {
        static ALLOCS: Cell<usize> = const { Cell::new(0) };
    }
    // SAFETY: forwards to the system allocator; only counts.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }
    #[global_allocator]
    static GLOBAL: Counting = Counting;

    #[test]
    fn warmed_up_icp_allocates_nothing() {
        let case = cases(23).remove(4);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let inits: Vec<_> = (0..20)
            .map(|_| {
                offset_pose(&case.gt, &case.model_centroid, 5f64.to_radians(), 0.003, &mut rng)
            })
            .collect();
        let mut ws = IcpWorkspace::new();
        for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
            let params = IcpParams { method, ..IcpParams::default() };
            run(&case.target, &case.model, &inits[0], &params, &mut ws).unwrap();
            let before = ALLOCS.with(|c| c.get());
            let mut iterations = 0;
            for init in &inits {
                iterations +=
                    run(&case.target, &case.model, init, &params, &mut ws).unwrap().iterations;
            }
            let after = ALLOCS.with(|c| c.get());
            assert!(iterations > inits.len());
            assert_eq!(after - before, 0, "{method:?} allocated");
        }
    }
}
