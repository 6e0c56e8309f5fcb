//! ICP benchmarks (criterion). Two shapes of work:
//! - `icp_p2plane_10k`: one point-to-plane ICP, 10k-point source and target, a realistic
//!   offset (3°, 2 mm), single-threaded and with the default (parallel) path; plus the target
//!   build (kd-tree) alone, which Open3D repeats inside every `registration_icp` call.
//! - `icp_mopr_100x500`: the MoPR shape (DESIGN.md §5.4): one target tree, 100 ICPs of a
//!   500-point model from different starts, serially on one thread and parallel over
//!   candidates (one workspace per rayon worker).
//!
//! Before timing, the bench writes every cloud, start pose and its own final errors to
//! `$GLINT_ICP_BENCH_DIR` (default `<repo>/target/icp_bench`) so that
//! `bench/icp_vs_open3d.py` runs Open3D on the identical data.

use criterion::{criterion_group, criterion_main, Criterion};
use glint::geometry::lie::{geodesic_distance, so3_exp};
use glint::registration::icp::{run, IcpParams, IcpResult, IcpTarget, IcpWorkspace};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::hint::black_box;
use std::path::PathBuf;

/// Depth noise of the synthetic observations (m).
const NOISE_SIGMA_M: f64 = 0.0005;

/// The benchmark part: a 60 × 40 × 20 mm block with a Ø24 × 30 mm boss on top (m, model
/// frame), sampled uniformly by area, with outward normals.
fn sample_part(n: usize, rng: &mut ChaCha8Rng) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let h = Vector3::new(0.03, 0.02, 0.01);
    let (r, len) = (0.012, 0.03);
    let box_faces = [(0, 4.0 * h.y * h.z), (1, 4.0 * h.x * h.z), (2, 4.0 * h.x * h.y)];
    let box_area: f64 = box_faces.iter().map(|f| 2.0 * f.1).sum();
    let cyl_area = 2.0 * std::f64::consts::PI * r * len + std::f64::consts::PI * r * r;
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    while pts.len() < n {
        if rng.random::<f64>() * (box_area + cyl_area) < box_area {
            let mut u = rng.random::<f64>() * box_area;
            let mut axis = 2;
            for (a, area) in box_faces {
                if u < 2.0 * area {
                    axis = a;
                    break;
                }
                u -= 2.0 * area;
            }
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let mut p = Vector3::new(
                rng.random_range(-h.x..h.x),
                rng.random_range(-h.y..h.y),
                rng.random_range(-h.z..h.z),
            );
            p[axis] = sign * h[axis];
            // The top face inside the boss footprint is covered.
            if axis == 2 && sign > 0.0 && p.x * p.x + p.y * p.y < r * r {
                continue;
            }
            let mut n = Vector3::zeros();
            n[axis] = sign;
            pts.push(Point3::from(p));
            nrm.push(n);
        } else if rng.random::<f64>() * cyl_area < 2.0 * std::f64::consts::PI * r * len {
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let z = h.z + rng.random_range(0.0..len);
            pts.push(Point3::new(r * phi.cos(), r * phi.sin(), z));
            nrm.push(Vector3::new(phi.cos(), phi.sin(), 0.0));
        } else {
            let (rr, phi) =
                (r * rng.random::<f64>().sqrt(), rng.random_range(0.0..std::f64::consts::TAU));
            pts.push(Point3::new(rr * phi.cos(), rr * phi.sin(), h.z + len));
            nrm.push(Vector3::z());
        }
    }
    (pts, nrm)
}

/// The camera-visible side of the part at `cam_t_obj`, `n` points, noisy, with normals
/// estimated from the noisy points (20 neighbours, oriented to the camera).
fn observe(cam_t_obj: &Isometry3<f64>, n: usize, rng: &mut ChaCha8Rng) -> IcpTarget {
    let (dense, dense_n) = sample_part(8 * n, rng);
    let noise = Normal::new(0.0, NOISE_SIGMA_M).unwrap_or_else(|_| unreachable!());
    let pts: Vec<Point3<f64>> = dense
        .iter()
        .zip(&dense_n)
        .map(|(p, nn)| (cam_t_obj * p, cam_t_obj * nn))
        .filter(|(p, nn)| nn.dot(&(-p.coords).normalize()) > 0.1)
        .take(n)
        .map(|(p, _)| p + Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng)))
        .collect();
    assert_eq!(pts.len(), n, "not enough visible samples");
    IcpTarget::new(pts, None).unwrap_or_else(|e| panic!("{e}"))
}

fn random_offset(
    gt: &Isometry3<f64>,
    max_rad: f64,
    max_m: f64,
    rng: &mut ChaCha8Rng,
) -> Isometry3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let dir = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let c = gt.translation.vector;
    let rot = UnitQuaternion::from_rotation_matrix(&so3_exp(&(axis * max_rad)));
    Translation3::from(dir * max_m + c) * rot * Translation3::from(-c) * gt
}

fn gt_pose() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.02, -0.01, 0.5), Vector3::new(2.0, 0.3, -0.4))
}

struct Data {
    target: IcpTarget,
    source: Vec<Point3<f64>>,
    inits: Vec<Isometry3<f64>>,
    gt: Isometry3<f64>,
}

fn data_p2plane_10k() -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(10_000);
    let gt = gt_pose();
    let target = observe(&gt, 10_000, &mut rng);
    let (source, _) = sample_part(10_000, &mut rng);
    let inits = vec![random_offset(&gt, 3f64.to_radians(), 0.002, &mut rng)];
    Data { target, source, inits, gt }
}

fn data_mopr() -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(500);
    let gt = gt_pose();
    let target = observe(&gt, 3000, &mut rng);
    let (source, _) = sample_part(500, &mut rng);
    let inits = (0..100)
        .map(|_| {
            let a = rng.random_range(0.5..3.0f64).to_radians();
            let t = rng.random_range(0.0005..0.002);
            random_offset(&gt, a, t, &mut rng)
        })
        .collect();
    Data { target, source, inits, gt }
}

fn out_dir() -> PathBuf {
    std::env::var_os("GLINT_ICP_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/icp_bench"))
}

fn write_f64(name: &str, values: impl IntoIterator<Item = f64>) {
    let bytes: Vec<u8> = values.into_iter().flat_map(f64::to_le_bytes).collect();
    let path = out_dir().join(name);
    std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn pose_values(poses: &[Isometry3<f64>]) -> Vec<f64> {
    // Row-major 4×4 per pose.
    poses
        .iter()
        .flat_map(|p| {
            let m = p.to_homogeneous();
            (0..16).map(move |k| m[(k / 4, k % 4)])
        })
        .collect()
}

fn points_values(p: &[Point3<f64>]) -> Vec<f64> {
    p.iter().flat_map(|q| [q.x, q.y, q.z]).collect()
}

/// Writes the clouds and the Rust final errors for `bench/icp_vs_open3d.py`.
fn export(prefix: &str, d: &Data, params: &IcpParams) {
    write_f64(&format!("{prefix}_target_points.f64"), points_values(d.target.points()));
    write_f64(
        &format!("{prefix}_target_normals.f64"),
        d.target.normals().iter().flat_map(|n| [n.x, n.y, n.z]),
    );
    write_f64(&format!("{prefix}_source.f64"), points_values(&d.source));
    write_f64(&format!("{prefix}_inits.f64"), pose_values(&d.inits));
    write_f64(&format!("{prefix}_gt.f64"), pose_values(&[d.gt]));
    let mut ws = IcpWorkspace::new();
    let results: Vec<serde_json::Value> = d
        .inits
        .iter()
        .map(|init| {
            let r =
                run(&d.target, &d.source, init, params, &mut ws).unwrap_or_else(|e| panic!("{e}"));
            let (er, et) = error(&r, &d.gt);
            serde_json::json!({
                "rot_err_deg": er.to_degrees(), "trans_err_mm": et * 1e3,
                "fitness": r.fitness, "inlier_rmse_m": r.inlier_rmse_m,
                "iterations": r.iterations, "converged": r.converged,
            })
        })
        .collect();
    let json = serde_json::json!({
        "max_correspondence_distance_m": params.max_correspondence_distance_m,
        "max_iterations": params.max_iterations,
        "relative_fitness": params.relative_fitness,
        "relative_rmse": params.relative_rmse_m,
        "results": results,
    });
    let path = out_dir().join(format!("{prefix}_rust.json"));
    std::fs::write(&path, json.to_string()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn error(r: &IcpResult, gt: &Isometry3<f64>) -> (f64, f64) {
    (
        geodesic_distance(
            &r.target_t_source.rotation.to_rotation_matrix(),
            &gt.rotation.to_rotation_matrix(),
        ),
        (r.target_t_source.translation.vector - gt.translation.vector).norm(),
    )
}

fn bench(c: &mut Criterion) {
    std::fs::create_dir_all(out_dir()).unwrap_or_else(|e| panic!("{e}"));
    let params = IcpParams::default();
    let single = IcpParams { parallel_min_source_points: usize::MAX, ..params };

    let d = data_p2plane_10k();
    export("p2plane_10k", &d, &params);
    let mut g = c.benchmark_group("icp_p2plane_10k");
    g.sample_size(20);
    let mut ws = IcpWorkspace::new();
    g.bench_function("single_thread", |b| {
        b.iter(|| run(&d.target, &d.source, &d.inits[0], &single, &mut ws))
    });
    g.bench_function("default", |b| {
        b.iter(|| run(&d.target, &d.source, &d.inits[0], &params, &mut ws))
    });
    let (pts, nrm) = (d.target.points().to_vec(), d.target.normals().to_vec());
    g.bench_function("target_build", |b| {
        b.iter(|| IcpTarget::new(black_box(pts.clone()), Some(nrm.clone())))
    });
    g.finish();

    let d = data_mopr();
    export("mopr_100x500", &d, &params);
    let mut g = c.benchmark_group("icp_mopr_100x500");
    g.sample_size(20);
    g.bench_function("serial", |b| {
        b.iter(|| {
            let mut ws = IcpWorkspace::new();
            d.inits
                .iter()
                .map(|init| run(&d.target, &d.source, init, &params, &mut ws).map(|r| r.fitness))
                .sum::<Result<f64, _>>()
        })
    });
    g.bench_function("parallel_candidates", |b| {
        b.iter(|| {
            d.inits
                .par_iter()
                .map_init(IcpWorkspace::new, |ws, init| {
                    run(&d.target, &d.source, init, &params, ws).map(|r| r.fitness)
                })
                .collect::<Result<Vec<f64>, _>>()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
