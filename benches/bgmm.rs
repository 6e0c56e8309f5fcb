//! BGMM fit benchmark: 500 and 5000 3-D points, 10 components, seeded data.
//!
//! The data, the initial responsibilities and glint's iteration count are written to
//! `$BGMM_BENCH_DIR` (default `<repo>/target/bgmm_bench`) so `bench/bgmm_vs_sklearn.py` can
//! time scikit-learn on the identical problem from the identical initialization.

use std::fmt::Write as _;
use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use glint::mixture::bgmm::{Bgmm, BgmmInit, BgmmParams};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Sizes benchmarked.
const SIZES: [usize; 2] = [500, 5000];
/// Components (N_c).
const COMPONENTS: usize = 10;
/// Data seed.
const SEED: u64 = 2025;

/// Five anisotropic blobs in a 0.4 m cube (bin-picking translations, metres).
fn data(n: usize) -> DMatrix<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let unit = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!());
    let centers: Vec<[f64; 3]> = (0..5)
        .map(|_| {
            [
                0.2 * unit.sample(&mut rng),
                0.2 * unit.sample(&mut rng),
                0.6 + 0.1 * unit.sample(&mut rng),
            ]
        })
        .collect();
    DMatrix::from_fn(n, 3, |i, j| {
        let s = [0.02, 0.015, 0.01][j] * (1.0 + (i % 5) as f64 * 0.2);
        centers[i % 5][j] + s * unit.sample(&mut rng)
    })
}

fn bench_dir() -> PathBuf {
    std::env::var_os("BGMM_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/bgmm_bench"))
}

fn write_csv(path: PathBuf, m: &DMatrix<f64>) {
    let mut s = String::new();
    for i in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols()).map(|j| format!("{:.17e}", m[(i, j)])).collect();
        let _ = writeln!(s, "{}", row.join(","));
    }
    if let Err(e) = std::fs::write(&path, s) {
        eprintln!("cannot write {}: {e}", path.display());
    }
}

fn bench(c: &mut Criterion) {
    let dir = bench_dir();
    let _ = std::fs::create_dir_all(&dir);
    let mut group = c.benchmark_group("bgmm_fit");
    group.sample_size(20);
    for &n in &SIZES {
        let x = data(n);
        let params = BgmmParams { n_components: COMPONENTS, seed: 7, ..BgmmParams::default() };
        let resp = Bgmm::initial_responsibilities(&x, &params).unwrap_or_else(|e| panic!("{e}"));
        let fit = Bgmm::fit(&x, &params).unwrap_or_else(|e| panic!("{e}"));
        write_csv(dir.join(format!("n{n}_X.csv")), &x);
        write_csv(dir.join(format!("n{n}_resp.csv")), &resp);
        let info = serde_json::json!({
            "n": n, "k": COMPONENTS, "n_iter": fit.n_iter(), "converged": fit.converged(),
            "lower_bound": fit.lower_bound(), "tol": params.tol, "max_iter": params.max_iter,
            "reg_covar": params.reg_covar,
        });
        let _ = std::fs::write(dir.join(format!("n{n}_rust.json")), info.to_string());
        // Full fit: k-means initialization included.
        group.bench_with_input(BenchmarkId::new("kmeans_init", n), &x, |b, x| {
            b.iter(|| Bgmm::fit(x, &params))
        });
        // EM only, from the given initial responsibilities (what scikit-learn gets injected).
        let given = BgmmParams { init: BgmmInit::Responsibilities(resp.clone()), ..params.clone() };
        group.bench_with_input(BenchmarkId::new("given_init", n), &x, |b, x| {
            b.iter(|| Bgmm::fit(x, &given))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
