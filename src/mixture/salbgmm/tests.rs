use super::*;
use crate::geometry::lie::{geodesic_distance, so3_exp};
use crate::geometry::symmetry::{SymmetrySet, DEFAULT_CONTINUOUS_STEP_RAD};
use crate::mixture::bgmm::{EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand_distr::Normal;
use std::f64::consts::PI;

fn noisy(mean: &Rotation3<f64>, n: usize, sigma: f64, rng: &mut ChaCha8Rng) -> Vec<Rotation3<f64>> {
    let normal = Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!());
    (0..n).map(|_| mean * so3_exp(&Vector3::from_fn(|_, _| normal.sample(rng)))).collect()
}

fn effective_means(fit: &So3BgmmFit) -> Vec<Rotation3<f64>> {
    (0..fit.n_components())
        .filter(|&c| fit.weights()[c] > EFFECTIVE_WEIGHT_THRESHOLD)
        .map(|c| fit.means()[c])
        .collect()
}

#[test]
fn recovers_clusters_including_near_pi() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let truth = [
        so3_exp(&Vector3::new(0.3, 0.2, 0.1)),
        so3_exp(&Vector3::new(2.0, 0.0, -1.0)),
        so3_exp(&(Vector3::new(0.0, 1.0, 1.0).normalize() * (PI - 0.02))),
        so3_exp(&(Vector3::new(1.0, 0.0, 0.0) * PI)),
    ];
    let mut rots = Vec::new();
    for m in &truth {
        rots.extend(noisy(m, 60, 0.05, &mut rng));
    }
    let fit = So3Bgmm::fit(&rots, &So3BgmmParams::default()).unwrap();
    let means = effective_means(&fit);
    assert_eq!(means.len(), truth.len(), "weights {:?}", fit.weights());
    for m in &truth {
        let best = means.iter().map(|e| geodesic_distance(e, m)).fold(f64::INFINITY, f64::min);
        // β0 = 1 pulls each mean towards m0 by ~1/(N_k+1) of their distance.
        assert!(best < 0.06, "true mean missed by {best} rad");
    }
    // Tangent covariances: σ² plus the prior's W0⁻¹/ν_k (W0⁻¹ = spread of all four clusters).
    for c in (0..fit.n_components()).filter(|&c| fit.weights()[c] > EFFECTIVE_WEIGHT_THRESHOLD) {
        let var = fit.covariances()[c].trace() / 3.0;
        assert!(var > 0.8 * 0.0025 && var < 0.05, "variance {var}");
    }
    assert!(fit.converged());
    // Predict puts every sample of a true cluster in one component.
    let labels = fit.predict(&rots);
    for b in 0..truth.len() {
        assert!(labels[b * 60..(b + 1) * 60].iter().all(|&l| l == labels[b * 60]));
    }
}

#[test]
fn degenerate_inputs_stay_finite() {
    let r = so3_exp(&Vector3::new(0.0, 0.0, PI));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let cases = vec![vec![r], vec![r; 20], noisy(&r, 3, 0.1, &mut rng)];
    for init in [So3Init::KMeans, So3Init::Random] {
        for rots in &cases {
            let p = So3BgmmParams { init, ..So3BgmmParams::default() };
            let fit = So3Bgmm::fit(rots, &p).unwrap();
            assert!(fit.lower_bound().is_finite());
            assert!(fit.weights().iter().all(|w| w.is_finite()));
            assert!(fit.means().iter().all(|m| m.matrix().iter().all(|v| v.is_finite())));
            let heavy = fit.heaviest();
            assert!(geodesic_distance(&fit.means()[heavy], &rots[0]) < 0.3);
            let s = fit.sample_one(&mut rng).rotation;
            assert!(s.matrix().iter().all(|v| v.is_finite()));
        }
    }
    assert_eq!(So3Bgmm::fit(&[], &So3BgmmParams::default()).unwrap_err(), SalBgmmError::Empty);
    let bad = Rotation3::from_matrix_unchecked(Matrix3::from_element(f64::NAN));
    assert_eq!(
        So3Bgmm::fit(&[r, bad], &So3BgmmParams::default()).unwrap_err(),
        SalBgmmError::NonFinite { index: 1 }
    );
}

fn four_fold_z() -> SymmetrySet {
    let rz = |a: f64| {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, a),
        )
    };
    SymmetrySet::new(&[rz(PI / 2.0), rz(PI), rz(1.5 * PI)], &[], DEFAULT_CONTINUOUS_STEP_RAD)
        .unwrap_or_else(|_| unreachable!())
}

#[test]
fn four_fold_symmetric_part_is_one_cluster() {
    let sym = four_fold_z();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mode = so3_exp(&Vector3::new(0.4, -1.1, 0.7));
    let normal = Normal::new(0.0, 0.05).unwrap_or_else(|_| unreachable!());
    let rots: Vec<Rotation3<f64>> = (0..200)
        .map(|i| {
            let s = sym.transforms()[i % 4].rotation.to_rotation_matrix();
            mode * so3_exp(&Vector3::from_fn(|_, _| normal.sample(&mut rng))) * s
        })
        .collect();
    let params = So3BgmmParams::default();
    let sal = SalBgmm::fit_rotations(&rots, &sym, &params).unwrap();
    let first = sal.first_pass.modes(EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA);
    let second = sal.fit.modes(EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA);
    assert_eq!(first.len(), 4, "one cluster per symmetric copy before the symmetry pass");
    assert_eq!(second.len(), 1, "one cluster after it: {:?}", sal.fit.weights());
    // Every effective component of the second pass sits on the mode (up to symmetry).
    for &c in &second[0] {
        assert!(sym.rotation_distance(&sal.fit.means()[c], &mode) < 0.05);
    }
}

#[test]
fn pcg_fit_samples_and_bounds() {
    let sym = four_fold_z();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let ra = so3_exp(&Vector3::new(0.1, 0.2, 0.3));
    let rb = so3_exp(&Vector3::new(-2.0, 0.5, 0.0));
    let ta = Vector3::new(0.10, 0.00, 0.60);
    let tb = Vector3::new(-0.05, 0.08, 0.55);
    let tn = Normal::new(0.0, 0.003).unwrap_or_else(|_| unreachable!());
    let mut poses = Vec::new();
    for i in 0..120 {
        let (r, t) = if i % 2 == 0 { (ra, ta) } else { (rb, tb) };
        let r = noisy(&r, 1, 0.04, &mut rng)[0];
        let t = t + Vector3::from_fn(|_, _| tn.sample(&mut rng));
        let pose =
            Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
        poses.push(pose * sym.transforms()[i % 4]);
    }
    let fit = SalBgmm::fit_poses(&poses, &sym, &SalBgmmParams::default()).unwrap();
    assert_eq!(fit.rotation.fit.modes(EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA).len(), 2);
    let members: usize = fit.clusters.iter().map(|c| c.members.len()).sum();
    assert_eq!(members, 120);
    for c in &fit.clusters {
        // Members of a cluster all come from one true mode: same translation blob.
        let t0 = fit.aligned_poses[c.members[0]].translation.vector;
        for &m in &c.members {
            assert!((fit.aligned_poses[m].translation.vector - t0).norm() < 0.03);
        }
        assert_eq!(c.translation.modes(EFFECTIVE_WEIGHT_THRESHOLD, MODE_MERGE_SIGMA).len(), 1);
    }
    // 3σ bounds: the true modes (any symmetric copy) are inside, a far rotation is not.
    let s1 = sym.transforms()[1].rotation.to_rotation_matrix();
    assert!(fit.contains_rotation(&ra, BOUNDING_SIGMA));
    assert!(fit.contains_rotation(&(rb * s1), BOUNDING_SIGMA));
    assert!(!fit.contains_rotation(&so3_exp(&Vector3::new(0.0, 2.5, 0.0)), BOUNDING_SIGMA));
    assert!(fit.contains_translation(&ta, BOUNDING_SIGMA));
    assert!(!fit.contains_translation(&Vector3::new(0.3, 0.3, 0.3), BOUNDING_SIGMA));
    let samples = fit.sample(500, &mut rng);
    assert_eq!(samples.len(), 500);
    let inside = samples
        .iter()
        .filter(|s| {
            fit.contains_rotation(&s.cam_t_obj.rotation.to_rotation_matrix(), BOUNDING_SIGMA)
                && fit.contains_translation(&s.cam_t_obj.translation.vector, BOUNDING_SIGMA)
        })
        .count();
    // A 3-D Gaussian puts ≈ 97 % of its mass within 3σ (Mahalanobis).
    assert!(inside > 450, "{inside} of 500 samples inside the 3σ bounds");
}
