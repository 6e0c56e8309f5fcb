//! BGMM / SaL-BGMM integration tests: scikit-learn parity on shared seeded datasets, and the
//! paper's Fig. 4(a) comparison (rotation-vector BGMM vs Lie-group BGMM vs SaL-BGMM).

use std::fmt::Write as _;
use std::process::Command;

use glint::geometry::lie::{so3_exp, so3_log};
use glint::geometry::symmetry::{SymmetrySet, DEFAULT_CONTINUOUS_STEP_RAD};
use glint::mixture::bgmm::{
    Bgmm, BgmmFit, BgmmInit, BgmmParams, EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA,
};
use glint::mixture::salbgmm::{SalBgmm, So3Bgmm, So3BgmmParams};
use nalgebra::{DMatrix, Isometry3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::support;

/// Relative lower-bound tolerance of the parity test (the brief's 0.1 %).
const LOWER_BOUND_REL_TOL: f64 = 1e-3;
/// Absolute tolerance on matched effective means (data units ~ 1).
const MEAN_TOL: f64 = 1e-3;
/// Absolute tolerance on matched weights.
const WEIGHT_TOL: f64 = 1e-3;

struct Case {
    name: &'static str,
    x: DMatrix<f64>,
    params: BgmmParams,
}

fn gaussian_blobs(centers: &[Vec<f64>], sigmas: &[f64], per: usize, seed: u64) -> DMatrix<f64> {
    let d = centers[0].len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let std = Normal::new(0.0, 1.0).unwrap_or_else(|e| panic!("{e:?}"));
    let mut x = DMatrix::zeros(centers.len() * per, d);
    for (b, c) in centers.iter().enumerate() {
        for i in 0..per {
            for j in 0..d {
                x[(b * per + i, j)] = c[j] + sigmas[b] * std.sample(&mut rng);
            }
        }
    }
    x
}

fn cases() -> Vec<Case> {
    let k = |k: usize| BgmmParams { n_components: k, seed: 7, ..BgmmParams::default() };
    vec![
        Case {
            name: "sep1d",
            x: gaussian_blobs(&[vec![-5.0], vec![0.0], vec![6.0]], &[0.5, 0.4, 0.6], 100, 1),
            params: k(5),
        },
        Case {
            name: "ovl1d",
            x: gaussian_blobs(&[vec![0.0], vec![1.2]], &[0.7, 0.5], 150, 2),
            params: k(5),
        },
        Case {
            name: "sep3d",
            x: gaussian_blobs(
                &[
                    vec![0.0, 0.0, 0.0],
                    vec![4.0, 0.0, 1.0],
                    vec![0.0, 5.0, -2.0],
                    vec![3.0, 3.0, 3.0],
                ],
                &[0.4, 0.5, 0.3, 0.6],
                80,
                3,
            ),
            params: k(10),
        },
        Case {
            name: "ovl3d",
            x: gaussian_blobs(
                &[vec![0.0, 0.0, 0.0], vec![1.0, 0.5, 0.0], vec![-0.5, 1.5, 0.5]],
                &[0.6, 0.5, 0.7],
                120,
                4,
            ),
            params: k(10),
        },
        Case {
            name: "sep3d_random",
            x: gaussian_blobs(
                &[vec![0.0, 0.0, 0.0], vec![4.0, 0.0, 1.0], vec![0.0, 5.0, -2.0]],
                &[0.4, 0.5, 0.3],
                60,
                5,
            ),
            params: BgmmParams { init: BgmmInit::Random, ..k(6) },
        },
    ]
}

fn write_csv(path: &std::path::Path, m: &DMatrix<f64>) {
    let mut s = String::new();
    for i in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols()).map(|j| format!("{:.17e}", m[(i, j)])).collect();
        writeln!(s, "{}", row.join(",")).unwrap_or_else(|e| panic!("{e:?}"));
    }
    std::fs::write(path, s).unwrap_or_else(|e| panic!("{e:?}"));
}

fn effective(fit_w: &[f64]) -> Vec<usize> {
    (0..fit_w.len()).filter(|&c| fit_w[c] > EFFECTIVE_WEIGHT_THRESHOLD).collect()
}

fn check_parity(name: &str, fit: &BgmmFit, sk: &serde_json::Value) {
    let sk_w: Vec<f64> =
        serde_json::from_value(sk["weights"].clone()).unwrap_or_else(|e| panic!("{e:?}"));
    let sk_means: Vec<Vec<f64>> =
        serde_json::from_value(sk["means"].clone()).unwrap_or_else(|e| panic!("{e:?}"));
    let sk_lb = sk["lower_bound"].as_f64().unwrap_or_else(|| panic!("missing field"));
    let sk_iter = sk["n_iter"].as_u64().unwrap_or_else(|| panic!("missing field")) as usize;
    let ours = effective(fit.weights());
    let theirs = effective(&sk_w);
    assert_eq!(ours.len(), theirs.len(), "{name}: effective components differ");
    let rel = (fit.lower_bound() - sk_lb).abs() / sk_lb.abs();
    assert!(rel < LOWER_BOUND_REL_TOL, "{name}: lower bound {} vs {sk_lb}", fit.lower_bound());
    // Match effective means up to permutation (greedy nearest).
    let mut used = vec![false; sk_w.len()];
    for &c in &ours {
        let m = &fit.means()[c];
        let (best, dist) = theirs
            .iter()
            .filter(|&&t| !used[t])
            .map(|&t| {
                let d: f64 = (0..m.len()).map(|j| (m[j] - sk_means[t][j]).powi(2)).sum();
                (t, d.sqrt())
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_else(|| panic!("{name}: no scikit-learn component left to match"));
        used[best] = true;
        assert!(dist < MEAN_TOL, "{name}: mean {c} is {dist} from scikit-learn's");
        assert!((fit.weights()[c] - sk_w[best]).abs() < WEIGHT_TOL, "{name}: weight {c}");
    }
    let sk_score: Vec<f64> =
        serde_json::from_value(sk["score_samples"].clone()).unwrap_or_else(|e| panic!("{e:?}"));
    let ours_score =
        fit.score_samples(&DMatrix::zeros(0, fit.dim())).unwrap_or_else(|e| panic!("{e:?}"));
    assert!(ours_score.is_empty());
    println!(
        "{name}: K_eff {} (sklearn {}), lower bound {:.10} (sklearn {:.10}, rel {:.1e}), \
         n_iter {} (sklearn {sk_iter}), full PRML ELBO {:.6}, {} score samples",
        ours.len(),
        theirs.len(),
        fit.lower_bound(),
        sk_lb,
        rel,
        fit.n_iter(),
        fit.elbo(),
        sk_score.len()
    );
}

#[test]
fn bgmm_matches_sklearn() {
    let dir = tempfile::tempdir().unwrap();
    let cases = cases();
    let mut manifest = Vec::new();
    for c in &cases {
        write_csv(&dir.path().join(format!("{}_X.csv", c.name)), &c.x);
        let resp = Bgmm::initial_responsibilities(&c.x, &c.params).unwrap();
        write_csv(&dir.path().join(format!("{}_resp.csv", c.name)), &resp);
        manifest.push(serde_json::json!({
            "name": c.name, "k": c.params.n_components, "tol": c.params.tol,
            "max_iter": c.params.max_iter, "reg_covar": c.params.reg_covar,
        }));
    }
    std::fs::write(
        dir.path().join("manifest.json"),
        serde_json::json!({ "cases": manifest }).to_string(),
    )
    .unwrap();
    let script = support::repo_root().join("tests/python/bgmm_sklearn.py");
    let out = Command::new(support::python()).arg(&script).arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for c in &cases {
        let fit = Bgmm::fit(&c.x, &c.params).unwrap();
        let text = std::fs::read_to_string(dir.path().join(format!("{}_sk.json", c.name))).unwrap();
        let sk: serde_json::Value = serde_json::from_str(&text).unwrap();
        check_parity(c.name, &fit, &sk);
        // Same update order ⇒ same iteration count (±1 where a bound change sits at tol).
        let sk_iter = sk["n_iter"].as_u64().unwrap() as i64;
        assert!((fit.n_iter() as i64 - sk_iter).abs() <= 1, "{}: n_iter", c.name);
        assert_eq!(fit.converged(), sk["converged"].as_bool().unwrap(), "{}", c.name);
        let sk_score: Vec<f64> = serde_json::from_value(sk["score_samples"].clone()).unwrap();
        let score = fit.score_samples(&c.x).unwrap();
        for (a, b) in score.iter().zip(&sk_score) {
            assert!((a - b).abs() < 1e-3 * (1.0 + b.abs()), "{}: score_samples {a} vs {b}", c.name);
        }
        let sk_pred: Vec<usize> = serde_json::from_value(sk["predict"].clone()).unwrap();
        let agree = fit.predict(&c.x).unwrap().iter().zip(&sk_pred).filter(|(a, b)| a == b).count();
        assert!(
            agree as f64 >= 0.99 * sk_pred.len() as f64,
            "{}: predict agreement {agree}",
            c.name
        );
    }
}

fn rz(angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, angle),
    )
}

/// Fig. 4(a): a part with a 2-fold symmetry about z, two true pose modes, one of them a
/// rotation of angle ≈ π − 0.05 whose samples cross the ±π boundary of rotation vectors.
/// Samples: `R_mode · exp(noise) · S` with S drawn from the symmetry group.
#[test]
fn fig4a_rotation_vector_vs_lie_vs_sal_bgmm() {
    let symmetry =
        SymmetrySet::new(&[rz(std::f64::consts::PI)], &[], DEFAULT_CONTINUOUS_STEP_RAD).unwrap();
    let mode_a = so3_exp(&(Vector3::new(1.0, 0.0, 0.0) * (std::f64::consts::PI - 0.05)));
    let mode_b = so3_exp(&Vector3::new(0.9, -0.6, 0.3));
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let noise = Normal::new(0.0, 0.06).unwrap();
    let mut rots: Vec<Rotation3<f64>> = Vec::new();
    let mut truth = Vec::new();
    for i in 0..240 {
        let mode = if i % 2 == 0 { &mode_a } else { &mode_b };
        let s = symmetry.transforms()[rng.random_range(0..symmetry.len())]
            .rotation
            .to_rotation_matrix();
        let eps = Vector3::from_fn(|_, _| noise.sample(&mut rng));
        rots.push(mode * so3_exp(&eps) * s);
        truth.push(i % 2);
    }
    let params = So3BgmmParams::default();
    let (w, merge) = (EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA);
    // Left: Euclidean BGMM on rotation vectors.
    let rv = DMatrix::from_fn(rots.len(), 3, |i, j| so3_log(&rots[i])[j]);
    let plain_params = BgmmParams { n_components: params.n_components, ..BgmmParams::default() };
    let plain = Bgmm::fit(&rv, &plain_params).unwrap();
    let plain_counts = (plain.effective_components(w), plain.modes(w, merge).len());
    // Mid: Lie-group BGMM without symmetry awareness.
    let lie = So3Bgmm::fit(&rots, &params).unwrap();
    let lie_counts = (lie.effective_components(w), lie.modes(w, merge).len());
    // Right: SaL-BGMM.
    let sal = SalBgmm::fit_rotations(&rots, &symmetry, &params).unwrap();
    let sal_counts = (sal.fit.effective_components(w), sal.fit.modes(w, merge).len());
    let true_modes = 2;
    println!(
        "Fig. 4(a) reproduction: 240 samples, 2 true modes of a 2-fold symmetric part, \
         mode A at angle π − 0.05, σ = 0.06 rad"
    );
    println!(
        "| method                       | components (w > {w}) | clusters (modes) | redundant |"
    );
    println!(
        "|------------------------------|---------------------|------------------|-----------|"
    );
    for (name, (c, m)) in [
        ("BGMM on rotation vectors", plain_counts),
        ("Lie-group BGMM (no symmetry)", lie_counts),
        ("SaL-BGMM (full)", sal_counts),
    ] {
        println!("| {name:<28} | {c:>19} | {m:>16} | {:>9} |", m.saturating_sub(true_modes));
    }
    assert_eq!(sal_counts.1, true_modes, "SaL-BGMM finds the two modes");
    // Without symmetry awareness each mode appears once per symmetric copy.
    assert_eq!(lie_counts.1, 2 * true_modes);
    // Rotation vectors split the near-π copies across the ±π boundary.
    assert!(plain_counts.1 > lie_counts.1, "rotation-vector BGMM: {plain_counts:?}");
    // The SaL-BGMM means are the true modes up to symmetry.
    for m in [&mode_a, &mode_b] {
        let best = (0..sal.fit.n_components())
            .filter(|&c| sal.fit.weights()[c] > EFFECTIVE_WEIGHT_THRESHOLD)
            .map(|c| symmetry.rotation_distance(&sal.fit.means()[c], m))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 0.05, "mode recovered within {best} rad");
    }
}
