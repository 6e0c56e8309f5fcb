use super::*;
use crate::geometry::lie::{geodesic_distance, se3_exp};
use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Points on the surface of an axis-aligned box with half-extents `h` (m), with outward normals.
fn box_surface(
    n: usize,
    h: Vector3<f64>,
    rng: &mut ChaCha8Rng,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    for _ in 0..n {
        let axis = rng.random_range(0..3);
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let mut p = Vector3::new(
            rng.random_range(-h.x..h.x),
            rng.random_range(-h.y..h.y),
            rng.random_range(-h.z..h.z),
        );
        p[axis] = sign * h[axis];
        let mut n = Vector3::zeros();
        n[axis] = sign;
        pts.push(Point3::from(p));
        nrm.push(n);
    }
    (pts, nrm)
}

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        geodesic_distance(&a.rotation.to_rotation_matrix(), &b.rotation.to_rotation_matrix()),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

#[test]
fn tree_nearest_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Quantized coordinates (depth-image-like ties) plus random ones.
    let pts: Vec<Point3<f64>> = (0..3000)
        .map(|i| {
            if i % 2 == 0 {
                Point3::new(
                    (rng.random_range(0..40) as f64) * 1e-3,
                    (rng.random_range(0..40) as f64) * 1e-3,
                    0.5,
                )
            } else {
                Point3::new(
                    rng.random::<f64>() * 0.04,
                    rng.random::<f64>() * 0.04,
                    0.5 + rng.random::<f64>() * 0.01,
                )
            }
        })
        .collect();
    let target = IcpTarget::new(pts.clone(), Some(vec![Vector3::z(); pts.len()])).unwrap();
    for _ in 0..2000 {
        let q = Point3::new(
            rng.random::<f64>() * 0.05 - 0.005,
            rng.random::<f64>() * 0.05 - 0.005,
            0.49 + rng.random::<f64>() * 0.03,
        );
        let d2 = target.nearest(&q).distance_sq_m2;
        let best = pts.iter().map(|p| (p - q).norm_squared()).fold(f64::INFINITY, f64::min);
        // f32 tree coordinates: a tie may resolve to a point within ~1e-7 m of the best.
        assert!(d2.sqrt() - best.sqrt() < 1e-6, "tree {d2} brute {best}");
    }
}

#[test]
fn exact_synthetic_recovery_both_methods() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (model, model_n) = box_surface(3000, Vector3::new(0.03, 0.02, 0.015), &mut rng);
    let gt = Isometry3::new(Vector3::new(0.01, -0.02, 0.6), Vector3::new(0.3, -0.2, 0.5));
    let scene: Vec<_> = model.iter().map(|p| gt * p).collect();
    let scene_n: Vec<_> = model_n.iter().map(|n| gt * n).collect();
    let target = IcpTarget::new(scene, Some(scene_n)).unwrap();
    let offset = se3_exp(&Vector6::new(0.002, -0.001, 0.0015, 0.04, -0.03, 0.05));
    let init = offset * gt;
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let params = IcpParams {
            method,
            max_correspondence_distance_m: 0.02,
            max_iterations: 100,
            relative_fitness: 0.0,
            relative_rmse_m: 0.0,
            min_update_rad: 1e-12,
            min_update_m: 1e-12,
            ..IcpParams::default()
        };
        let res = run(&target, &model, &init, &params, &mut IcpWorkspace::new()).unwrap();
        let (er, et) = pose_error(&res.target_t_source, &gt);
        assert!(er < 1e-6 && et < 1e-6, "{method:?}: {er} rad {et} m, {res:?}");
        assert!(res.converged, "{res:?}");
        assert!(res.inlier_rmse_m < 1e-6);
        assert_eq!(res.fitness, 1.0);
    }
}

#[test]
fn far_source_has_no_inliers_and_does_not_move() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (scene, n) = box_surface(500, Vector3::new(0.02, 0.02, 0.02), &mut rng);
    let target = IcpTarget::new(scene, Some(n)).unwrap();
    let (model, _) = box_surface(200, Vector3::new(0.02, 0.02, 0.02), &mut rng);
    let init = Isometry3::translation(0.5, 0.0, 0.0);
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let params = IcpParams { method, ..IcpParams::default() };
        let res = run(&target, &model, &init, &params, &mut IcpWorkspace::new()).unwrap();
        assert_eq!(res.stop, IcpStop::TooFewCorrespondences);
        assert!(!res.converged);
        assert_eq!(res.inliers, 0);
        assert_eq!(res.fitness, 0.0);
        assert_eq!(res.iterations, 0);
        assert_eq!(res.target_t_source, init);
    }
}

#[test]
fn invalid_input_is_an_error_not_a_panic() {
    let pts =
        vec![Point3::new(0.0, 0.0, 1.0), Point3::new(0.01, 0.0, 1.0), Point3::new(0.0, 0.01, 1.0)];
    assert_eq!(IcpTarget::new(vec![], None).unwrap_err(), IcpError::EmptyCloud { cloud: "target" });
    let mut bad = pts.clone();
    bad[1].y = f64::NAN;
    assert_eq!(
        IcpTarget::new(bad.clone(), None).unwrap_err(),
        IcpError::NonFinitePoint { cloud: "target", index: 1 }
    );
    assert_eq!(
        IcpTarget::new(pts.clone(), Some(vec![Vector3::z()])).unwrap_err(),
        IcpError::NormalCountMismatch { points: 3, normals: 1 }
    );
    assert_eq!(
        IcpTarget::new(pts.clone(), Some(vec![Vector3::z(), Vector3::zeros(), Vector3::z()]))
            .unwrap_err(),
        IcpError::InvalidNormal { index: 1 }
    );
    let target = IcpTarget::new(pts.clone(), None).unwrap();
    let mut ws = IcpWorkspace::new();
    let id = Isometry3::identity();
    let p = IcpParams::default();
    assert_eq!(
        run(&target, &[], &id, &p, &mut ws).unwrap_err(),
        IcpError::EmptyCloud { cloud: "source" }
    );
    assert_eq!(
        run(&target, &bad, &id, &p, &mut ws).unwrap_err(),
        IcpError::NonFinitePoint { cloud: "source", index: 1 }
    );
    let nan_pose = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert_eq!(
        run(&target, &pts, &nan_pose, &p, &mut ws).unwrap_err(),
        IcpError::NonFiniteInitialPose
    );
    let neg = IcpParams { max_correspondence_distance_m: -1.0, ..p };
    assert!(matches!(
        run(&target, &pts, &id, &neg, &mut ws),
        Err(IcpError::InvalidParam { name: "max_correspondence_distance_m", .. })
    ));
    let tukey = IcpParams { robust_kernel: RobustKernel::Tukey { scale_m: 0.0 }, ..p };
    assert!(matches!(
        run(&target, &pts, &id, &tukey, &mut ws),
        Err(IcpError::InvalidParam { name: "robust_kernel.scale_m", .. })
    ));
    assert!(matches!(
        estimate_normals(&pts, 2, &Point3::origin()),
        Err(IcpError::InvalidParam { name: "k", .. })
    ));
    // Three source points: fewer than MIN_CORRESPONDENCES, a documented non-converged outcome.
    let res = run(&target, &pts, &id, &p, &mut ws).unwrap();
    assert_eq!(res.stop, IcpStop::TooFewCorrespondences);
    assert_eq!(res.inliers, 3);
}

#[test]
fn planar_target_is_degenerate_but_stable() {
    // A plane constrains only 3 DoF: point-to-plane must not slide along it or blow up.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let scene: Vec<_> = (0..2000)
        .map(|_| Point3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 0.5))
        .collect();
    let target = IcpTarget::new(scene.clone(), None).unwrap();
    let model: Vec<_> = scene.iter().take(500).map(|p| Point3::new(p.x, p.y, 0.0)).collect();
    let init = Isometry3::translation(0.0, 0.0, 0.502);
    let res = run(&target, &model, &init, &IcpParams::default(), &mut IcpWorkspace::new()).unwrap();
    let t = res.target_t_source.translation.vector;
    assert!((t.z - 0.5).abs() < 1e-6, "{res:?}");
    assert!(t.x.abs() < 1e-4 && t.y.abs() < 1e-4, "slid along the plane: {res:?}");
    assert!(res.target_t_source.rotation.angle() < 1e-4);
}

#[test]
fn estimated_normals_of_a_sphere_point_outward_to_camera() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let centre = Point3::new(0.0, 0.0, 0.5);
    let radius = 0.05;
    let pts: Vec<_> = (0..4000)
        .map(|_| {
            let v = Vector3::new(
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() - 0.5,
            );
            centre + v.normalize() * radius
        })
        // The camera-visible part: surface normal facing the camera (origin) by > ~6°.
        .filter(|p| (p - centre).normalize().dot(&(-p.coords).normalize()) > 0.1)
        .collect();
    let normals = estimate_normals(&pts, 20, &Point3::origin()).unwrap();
    for (p, n) in pts.iter().zip(&normals) {
        let truth = (p - centre).normalize();
        assert!(n.dot(&truth) > 0.99, "{n} vs {truth}");
        assert!((n.norm() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn parallel_and_serial_paths_agree() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (model, model_n) = box_surface(6000, Vector3::new(0.03, 0.02, 0.015), &mut rng);
    let gt = Isometry3::new(Vector3::new(0.0, 0.0, 0.6), Vector3::new(0.1, 0.2, 0.3));
    let target = IcpTarget::new(
        model.iter().map(|p| gt * p).collect(),
        Some(model_n.iter().map(|n| gt * n).collect()),
    )
    .unwrap();
    let init = se3_exp(&Vector6::new(0.002, 0.001, -0.001, 0.02, 0.0, -0.03)) * gt;
    let serial = IcpParams {
        parallel_min_source_points: usize::MAX,
        max_correspondence_distance_m: 0.01,
        ..IcpParams::default()
    };
    let parallel = IcpParams { parallel_min_source_points: 1, ..serial };
    let mut ws = IcpWorkspace::new();
    let a = run(&target, &model, &init, &serial, &mut ws).unwrap();
    let b = run(&target, &model, &init, &parallel, &mut ws).unwrap();
    let c = run(&target, &model, &init, &parallel, &mut ws).unwrap();
    assert_eq!(b, c, "parallel path must be deterministic");
    assert_eq!(a.inliers, b.inliers);
    let (er, et) = pose_error(&a.target_t_source, &b.target_t_source);
    assert!(er < 1e-9 && et < 1e-9);
}

#[test]
fn robust_kernels_weigh_as_documented() {
    let h = RobustKernel::Huber { scale_m: 0.002 };
    assert_eq!(h.weight(0.001), 1.0);
    assert!((h.weight(-0.004) - 0.5).abs() < 1e-12);
    let t = RobustKernel::Tukey { scale_m: 0.002 };
    assert_eq!(t.weight(0.0), 1.0);
    assert_eq!(t.weight(0.002), 0.0);
    assert!((t.weight(0.001) - 0.5625).abs() < 1e-12);
    assert_eq!(RobustKernel::L2.weight(1.0), 1.0);
}

#[test]
fn near_grid_never_rejects_a_point_within_the_limit() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (pts, n) = box_surface(3000, Vector3::new(0.03, 0.02, 0.01), &mut rng);
    let target = IcpTarget::new(pts.clone(), Some(n)).unwrap();
    let limit = DEFAULT_MAX_CORRESPONDENCE_DISTANCE_M;
    assert!(target.has_near_grid_for(limit));
    let (mut rejected, mut near) = (0, 0);
    for _ in 0..20_000 {
        let q = Point3::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.04..0.04),
            rng.random_range(-0.03..0.03),
        );
        let best = pts.iter().map(|p| (p - q).norm()).fold(f64::INFINITY, f64::min);
        match target.nearest_if_near(&q) {
            None => {
                rejected += 1;
                assert!(best > limit, "rejected a point {best} m from the target");
            }
            Some(nn) => assert!((nn.distance_sq_m2.sqrt() - best).abs() < 1e-6),
        }
        near += usize::from(best <= limit);
    }
    assert!(rejected > 5000 && near > 1000, "{rejected} rejected, {near} near");
}
