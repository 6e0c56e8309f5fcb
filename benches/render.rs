//! Rasterizer benchmarks: (a) a 10-instance 1280×720 tote render, (b) 200×200 crops of one
//! ~5k-triangle part, on a rayon pool of one thread and on the default pool.
//!
//! The part is a procedural "knobbly" icosphere (level 4: 5120 triangles, ~50 mm across, its
//! radius modulated so that it is non-convex), built here so the benchmark needs no files.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glint::geometry::{Intrinsics, TriMesh};
use glint::render::{CropWindow, RenderInput, RenderInstance, RenderMesh, RenderParams, Renderer};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Radius of the part before modulation, metres.
const PART_RADIUS_M: f64 = 0.025;
/// Relative depth of the radius modulation.
const KNOB_DEPTH: f64 = 0.15;
/// Camera distance of the tote, metres.
const TOTE_DISTANCE_M: f64 = 0.6;

fn knobbly_part(levels: usize) -> TriMesh {
    let (v, f) = glint::geometry::primitives::icosphere_directions(levels);
    let vertices = v
        .iter()
        .map(|d| {
            let r = PART_RADIUS_M * (1.0 + KNOB_DEPTH * (5.0 * d.x).sin() * (4.0 * d.y).cos());
            Point3::from(d * r)
        })
        .collect();
    TriMesh::new(vertices, f).unwrap_or_default()
}

fn tote_poses(n: usize, rng: &mut ChaCha8Rng) -> Vec<Isometry3<f64>> {
    (0..n)
        .map(|i| {
            let (col, row) = ((i % 5) as f64, (i / 5) as f64);
            let axis = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            );
            Isometry3::from_parts(
                Translation3::new(
                    -0.16 + 0.08 * col + rng.random_range(-0.01..0.01),
                    -0.04 + 0.08 * row + rng.random_range(-0.01..0.01),
                    TOTE_DISTANCE_M + rng.random_range(-0.03..0.03),
                ),
                UnitQuaternion::from_scaled_axis(axis),
            )
        })
        .collect()
}

/// CPU time (user + system) of the calling thread, seconds, from /proc (10 ms ticks): on a
/// shared, oversubscribed machine this measures the work, not the waiting.
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / CLOCK_TICKS_PER_S)
}

/// USER_HZ of Linux /proc.
const CLOCK_TICKS_PER_S: f64 = 100.0;
/// Renders timed by [`thread_cpu_s`] (enough for ~1 s of CPU time).
const CPU_TIMED_RENDERS: u32 = 3000;

fn benches(c: &mut Criterion) {
    let k = Intrinsics::d415_color_1280x720();
    let part = knobbly_part(4);
    let mesh = match RenderMesh::new(&part) {
        Ok(m) => m,
        Err(e) => panic!("bench mesh: {e}"),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let poses = tote_poses(10, &mut rng);
    let instances: Vec<RenderInstance<'_>> =
        poses.iter().map(|p| RenderInstance { mesh: &mesh, cam_t_obj: *p }).collect();
    let one_thread = match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(p) => p,
        Err(e) => panic!("rayon pool: {e}"),
    };
    let params = RenderParams::default();
    let mut renderer = Renderer::new();

    let mut g = c.benchmark_group("render");
    g.sample_size(30);
    g.measurement_time(std::time::Duration::from_secs(4));
    g.throughput(Throughput::Elements(1));

    // (a) full tote render.
    let full = RenderInput { intrinsics: k, instances: &instances, window: None };
    g.bench_function(format!("tote_10x{}tri_1280x720_parallel", mesh.triangle_count()), |b| {
        b.iter(|| renderer.render(&full, &params).map(|o| o.stats()[0].pixel_count))
    });
    g.bench_function(format!("tote_10x{}tri_1280x720_1thread", mesh.triangle_count()), |b| {
        one_thread.install(|| {
            b.iter(|| renderer.render(&full, &params).map(|o| o.stats()[0].pixel_count))
        })
    });

    // (b) a 200×200 crop centred on one part.
    let single = [RenderInstance { mesh: &mesh, cam_t_obj: poses[2] }];
    let centre = poses[2].translation.vector;
    let uv = k.project(&Point3::from(centre)).unwrap_or(Point3::origin().xy());
    let crop = CropWindow {
        x0: (uv.x.round() as u32).saturating_sub(100),
        y0: (uv.y.round() as u32).saturating_sub(100),
        width: 200,
        height: 200,
    };
    let crop_input = RenderInput { intrinsics: k, instances: &single, window: Some(crop) };
    if let Ok(o) = renderer.render(&crop_input, &params) {
        eprintln!(
            "crop {crop:?}: {} px of the part visible, {} edge px",
            o.stats()[0].pixel_count,
            o.stats()[0].edge_count
        );
    }
    one_thread.install(|| {
        let t0 = thread_cpu_s();
        for _ in 0..CPU_TIMED_RENDERS {
            let _ = renderer.render(&crop_input, &params);
        }
        if let (Some(a), Some(b)) = (t0, thread_cpu_s()) {
            eprintln!(
                "crop_200x200_1part_1thread: {:.1} us CPU time per render ({CPU_TIMED_RENDERS} renders)",
                (b - a) / f64::from(CPU_TIMED_RENDERS) * 1e6
            );
        }
    });
    g.bench_function("crop_200x200_1part_1thread", |b| {
        one_thread.install(|| {
            b.iter(|| renderer.render(&crop_input, &params).map(|o| o.stats()[0].pixel_count))
        })
    });
    let parallel = RenderParams { parallel_min_pixels: 0, ..params };
    g.bench_function("crop_200x200_1part_parallel_bands", |b| {
        b.iter(|| renderer.render(&crop_input, &parallel).map(|o| o.stats()[0].pixel_count))
    });
    let depth_only = RenderParams { normals: false, edges: false, ..params };
    g.bench_function("crop_200x200_1part_1thread_depth_ids_only", |b| {
        one_thread.install(|| {
            b.iter(|| renderer.render(&crop_input, &depth_only).map(|o| o.stats()[0].pixel_count))
        })
    });
    g.finish();
}

criterion_group!(render_benches, benches);
criterion_main!(render_benches);
