//! Template-set build and cache-load time for one glint part with the DEFAULT
//! `TemplateSetParams` (level-2 icosphere, full sphere, 15° in-plane, four distances
//! 0.50 / 0.60 / 0.72 / 0.86 m, D415 1280×720). Prints the set's statistics (views,
//! templates, skipped views, size).
//! Run: `cargo bench --bench linemod_templates`.
//!
//! There is no external anchor for this step (OpenCV's LINE-2D has no model renderer), so
//! the absolute times are reported, with the template count, as a rate (ms per view).

#![allow(clippy::unwrap_used, clippy::expect_used)] // benchmark harness

use criterion::{criterion_group, criterion_main, Criterion};
use glint::linemod::templates::{TemplateSet, TemplateSetParams};
use glint::parts;

fn bench(c: &mut Criterion) {
    let part = parts::by_name("zigzag").unwrap();
    let params = TemplateSetParams::default();
    let set = TemplateSet::build(&part.mesh, &params).unwrap();
    let s = set.stats();
    let threads = rayon::current_num_threads();
    eprintln!(
        "zigzag, default params: {} views, {} templates, {} skipped, {:.2} s build \
         ({:.3} ms/view on {threads} threads), {:.2} MB",
        s.views,
        s.templates,
        s.skipped_few_features,
        s.build_seconds,
        1e3 * s.build_seconds / s.views as f64,
        s.size_bytes as f64 / 1e6
    );
    let dir = tempfile::tempdir().unwrap();
    set.write_cache(dir.path()).unwrap();
    let loaded = TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap();
    assert!(loaded.stats().from_cache);
    eprintln!("cache load: {:.3} s", loaded.stats().load_seconds);

    let mut g = c.benchmark_group("linemod_templates");
    g.sample_size(10);
    g.bench_function("build_default_zigzag", |b| {
        b.iter(|| TemplateSet::build(&part.mesh, &params).unwrap())
    });
    g.bench_function("load_cache_default_zigzag", |b| {
        b.iter(|| TemplateSet::load_or_build(&part.mesh, &params, dir.path()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
