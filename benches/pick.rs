//! The sim camera's pick (issue #6): removing one instance and re-settling the rest
//! ([`settle_after_pick`]) for totes of 4 and 12 `zigzag` parts, against the fresh drop of the
//! same tote as the anchor (no external physics engine in the reference environment, so the
//! ratio pick / drop is what to read: how much cheaper the incremental loop is than a refill).
//!
//! Run: `cargo bench --bench pick`.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use glint::sim::drop::{
    drop_instances, settle_after_pick, DecompositionParams, DropParams, PartModel,
};

/// Drop seed of the benchmarked totes.
const SEED: u64 = 7;

fn bench_pick(c: &mut Criterion) {
    let Ok(part) = glint::parts::by_name("zigzag") else { return };
    let Ok(model) = PartModel::new(&part.mesh, &DecompositionParams::default()) else { return };
    let mut group = c.benchmark_group("pick");
    group.sample_size(10);
    for count in [4usize, 12] {
        let params = DropParams {
            instance_count_min: count,
            instance_count_max: count,
            ..Default::default()
        };
        group.bench_function(format!("drop_{count}_zigzag"), |b| {
            b.iter(|| drop_instances(&model, &params, SEED).map(|s| s.scene().report.steps))
        });
        group.bench_function(format!("pick_resettle_{count}_zigzag"), |b| {
            b.iter_batched(
                || drop_instances(&model, &params, SEED),
                |state| state.and_then(|mut s| settle_after_pick(&mut s, 0)).map(|r| r.steps),
                BatchSize::PerIteration,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench_pick);
criterion_main!(benches);
