use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;

fn blobs(centers: &[&[f64]], per: usize, sigma: f64, seed: u64) -> DMatrix<f64> {
    let d = centers[0].len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!());
    DMatrix::from_fn(centers.len() * per, d, |i, j| centers[i / per][j]).map(|v| v)
        + DMatrix::from_fn(centers.len() * per, d, |_, _| noise.sample(&mut rng))
}

#[test]
fn recovers_three_blobs_in_3d() {
    let x = blobs(&[&[0.0, 0.0, 0.0], &[5.0, 0.0, 0.0], &[0.0, 5.0, 5.0]], 100, 0.4, 3);
    let fit = Bgmm::fit(&x, &BgmmParams::with_components(6)).unwrap();
    assert_eq!(fit.effective_components(EFFECTIVE_WEIGHT_THRESHOLD), 3);
    assert!(fit.converged());
    let labels = fit.predict(&x).unwrap();
    for b in 0..3 {
        assert!(labels[b * 100..(b + 1) * 100].iter().all(|&l| l == labels[b * 100]));
    }
    // Responsibilities are rows summing to one; the plug-in density integrates ≈ 1 nowhere
    // negative; the full ELBO is finite and below the sklearn bound's scale.
    let r = fit.responsibilities(&x).unwrap();
    for i in 0..x.nrows() {
        assert!((r.row(i).sum() - 1.0).abs() < 1e-12);
    }
    assert!(fit.elbo().is_finite() && fit.lower_bound().is_finite());
    let s = fit.sample(2000, &mut ChaCha8Rng::seed_from_u64(9));
    assert_eq!(s.points.nrows(), 2000);
    let ld = fit.log_density(&s.points).unwrap();
    assert!(ld.iter().all(|v| v.is_finite()));
}

#[test]
fn errors_are_reported() {
    let p = BgmmParams::with_components(2);
    assert_eq!(Bgmm::fit(&DMatrix::zeros(0, 3), &p).unwrap_err(), BgmmError::Empty);
    assert_eq!(Bgmm::fit(&DMatrix::zeros(4, 0), &p).unwrap_err(), BgmmError::ZeroDimension);
    let mut x = DMatrix::from_element(5, 2, 1.0);
    assert_eq!(
        Bgmm::fit(&x, &BgmmParams::with_components(0)).unwrap_err(),
        BgmmError::ZeroComponents
    );
    x[(3, 1)] = f64::NAN;
    assert!(matches!(
        Bgmm::fit(&x, &p).unwrap_err(),
        BgmmError::NonFinite { sample: 3, coord: 1, .. }
    ));
    let fit = Bgmm::fit(&blobs(&[&[0.0, 0.0]], 10, 1.0, 1), &p).unwrap();
    assert!(matches!(
        fit.predict(&DMatrix::zeros(1, 3)).unwrap_err(),
        BgmmError::DimensionMismatch { expected: 2, got: 3, .. }
    ));
    let bad = BgmmParams { degrees_of_freedom_prior: Some(0.5), ..p };
    assert!(matches!(Bgmm::fit(&x.map(|_| 1.0), &bad), Err(BgmmError::InvalidParam { .. })));
}

#[test]
fn degenerate_inputs_stay_finite() {
    let cases = [
        DMatrix::from_element(1, 3, 2.0),                     // one sample
        DMatrix::from_element(50, 3, -1.5),                   // identical samples
        DMatrix::from_fn(4, 3, |i, j| (i + j) as f64),        // N < K, collinear
        DMatrix::from_fn(30, 1, |i, _| (i % 2) as f64 * 3.0), // 1-D duplicates
    ];
    for init in [BgmmInit::KMeans, BgmmInit::Random] {
        for x in &cases {
            let p = BgmmParams { init: init.clone(), ..BgmmParams::with_components(10) };
            let fit = Bgmm::fit(x, &p).unwrap();
            assert!(fit.weights().iter().all(|w| w.is_finite()));
            assert!(fit.means().iter().all(|m| m.iter().all(|v| v.is_finite())));
            assert!(fit.lower_bound().is_finite(), "{x}");
            assert!(fit.score_samples(x).unwrap().iter().all(|v| v.is_finite()));
            assert!(fit.predict(x).unwrap().iter().all(|&l| l < 10));
        }
    }
}

#[test]
fn seeded_fits_are_deterministic() {
    let x = blobs(&[&[0.0], &[3.0]], 40, 0.5, 5);
    for init in [BgmmInit::KMeans, BgmmInit::Random] {
        let p = BgmmParams { init, seed: 11, ..BgmmParams::with_components(4) };
        let a = Bgmm::fit(&x, &p).unwrap();
        let b = Bgmm::fit(&x, &p).unwrap();
        assert_eq!(a.lower_bound(), b.lower_bound());
        assert_eq!(a.means(), b.means());
    }
}

/// The full PRML bound (10.70–10.77) and scikit-learn's simplified one differ by terms that
/// are constant within a fit, and coordinate ascent never decreases the bound.
#[test]
fn full_elbo_is_monotone_and_offset_from_sklearn_bound() {
    let x = blobs(&[&[0.0, 0.0, 0.0], &[2.0, 0.0, 0.0], &[0.0, 2.5, 1.0]], 60, 0.6, 21);
    let mut prev = f64::NEG_INFINITY;
    let mut offset = None;
    for max_iter in 1..=12 {
        let p = BgmmParams { max_iter, tol: 0.0, ..BgmmParams::with_components(6) };
        let fit = Bgmm::fit(&x, &p).unwrap();
        assert!(fit.elbo() >= prev - 1e-9, "iteration {max_iter}: {} < {prev}", fit.elbo());
        prev = fit.elbo();
        let off = fit.elbo() - fit.lower_bound();
        let first = *offset.get_or_insert(off);
        assert!((off - first).abs() < 1e-8 * first.abs().max(1.0), "offset {off} vs {first}");
    }
}
