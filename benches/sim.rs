//! Benchmarks of the simulated tote: convex decomposition of a part and a drop of 10
//! instances. No external anchor exists for the physics (no Python physics engine in the
//! reference environment), so these are absolute times. The imaging of one settled tote
//! (render, shading, LC/HC depth, segmentation) with the `realistic` LC model is measured
//! against the `holes` model in the same run: their ratio is the cost of the wrong-depth
//! effects.

use criterion::{criterion_group, criterion_main, Criterion};
use glint::geometry::mesh::TriMesh;
use glint::geometry::primitives::{fan_prism, regular_polygon};
use glint::parts::by_name;
use glint::sim::depth_model::LcModel;
use glint::sim::drop::{drop_instances, DecompositionParams, DropParams, PartModel};
use glint::sim::scene::{SceneGenerator, SceneParams};

/// A closed hexagonal prism along z (radius 12 mm, length 70 mm).
fn hex_prism() -> Option<TriMesh> {
    let m = fan_prism(&regular_polygon(0.012, 6), 0.035);
    TriMesh::new(m.vertices, m.triangles).ok()
}

fn bench_drop(c: &mut Criterion) {
    let Some(mesh) = hex_prism() else { return };
    let dp = DecompositionParams::default();
    c.bench_function("sim/part_model_hex_prism", |b| b.iter(|| PartModel::new(&mesh, &dp)));
    let Ok(part) = PartModel::new(&mesh, &dp) else { return };
    let params =
        DropParams { instance_count_min: 10, instance_count_max: 10, ..Default::default() };
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    group.bench_function("drop_10_hex_prisms", |b| {
        b.iter(|| drop_instances(&part, &params, 42).map(|s| s.scene().report.steps))
    });
    group.finish();
}

fn bench_imaging(c: &mut Criterion) {
    let Ok(part) = by_name("zigzag") else { return };
    let holes = SceneParams::with_lc_model(LcModel::Holes);
    let Ok(mut generator) = SceneGenerator::new(&part.mesh, &holes) else { return };
    let Ok(tote) = generator.drop_tote(&holes, 3) else { return };
    let scene = tote.into_scene();
    let mut group = c.benchmark_group("sim/imaging_zigzag_tote");
    group.sample_size(10);
    for model in [LcModel::Holes, LcModel::Realistic] {
        let params = SceneParams::with_lc_model(model);
        group.bench_function(model.name(), |b| {
            b.iter(|| generator.render(&params, &scene, 3, 3).map(|f| f.depth_lc_m.len()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_drop, bench_imaging);
criterion_main!(benches);
