//! SO(3) and SE(3) exponential and logarithm maps, geodesic distance, and the local
//! `Log_y` / `Exp_y` charts of paper §III-B-2 ("Given x, y ∈ SO(3) … Log_y x = log(y⁻¹x),
//! Exp_y τ = y·exp(τ)").
//!
//! Conventions: a rotation vector `ω ∈ ℝ³` has angle `‖ω‖` and axis `ω/‖ω‖`; `hat(ω)` is the
//! skew matrix with `hat(ω)·v = ω × v`. Twists are `ξ = (ρ, ω)` (translation part first, as in
//! Barfoot and Sophus). The small-angle branches use Taylor series so results stay exact to
//! machine precision near the identity, and the logarithm near π recovers the axis from the
//! symmetric part of `R` instead of dividing by `sin θ`.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Below this angle (rad) the series expansions replace the closed forms.
const SMALL_ANGLE_RAD: f64 = 1e-4;
/// Above `π − NEAR_PI_RAD` the logarithm uses the symmetric-part axis recovery.
const NEAR_PI_RAD: f64 = 1e-3;

/// Skew-symmetric matrix of `w`: `hat(w)·v = w × v`.
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of [`hat`]: the vector of the skew part of `m` (`(m − mᵀ)/2` read off).
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// `exp: so(3) → SO(3)` (Rodrigues), exact for every angle, series near zero.
pub fn so3_exp(w: &Vector3<f64>) -> Rotation3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let (a, b) = if theta < SMALL_ANGLE_RAD {
        // sin θ/θ and (1 − cos θ)/θ² to fourth order.
        (
            1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0,
            0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0,
        )
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
    };
    let k = hat(w);
    let m = Matrix3::identity() + k * a + k * k * b;
    Rotation3::from_matrix_unchecked(m)
}

/// `log: SO(3) → so(3)`, the rotation vector with angle in `[0, π]`.
///
/// At exactly π the sign of the axis is ambiguous; the axis is then returned with its largest
/// component positive, so the result is deterministic.
pub fn so3_log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let cos_theta = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let skew = vee(m); // = sin θ · axis
    let sin_theta = skew.norm();
    // atan2 keeps full precision near 0 and near π, where acos alone loses half the digits.
    let theta = sin_theta.atan2(cos_theta);
    if theta < SMALL_ANGLE_RAD {
        // θ/sin θ ≈ 1 + θ²/6.
        return skew * (1.0 + theta * theta / 6.0);
    }
    if theta < std::f64::consts::PI - NEAR_PI_RAD {
        return skew * (theta / sin_theta);
    }
    // Near π: R + Rᵀ = 2cosθ·I + 2(1 − cosθ)·a aᵀ; take the best-conditioned column.
    let sym = (m + m.transpose()) * 0.5 - Matrix3::identity() * cos_theta;
    let scale = 1.0 - cos_theta;
    let diag = Vector3::new(sym[(0, 0)], sym[(1, 1)], sym[(2, 2)]);
    let i = diag.imax();
    let mut axis: Vector3<f64> = sym.column(i).into_owned() / scale;
    let norm = axis.norm();
    if norm > 0.0 {
        axis /= norm;
    }
    // Fix the sign with the (small but informative) skew part when it carries one.
    if skew.dot(&axis) < 0.0 {
        axis = -axis;
    } else if skew.norm() < f64::EPSILON {
        let j = axis.iamax();
        if axis[j] < 0.0 {
            axis = -axis;
        }
    }
    axis * theta
}

/// Left Jacobian of SO(3), `V(ω)` in `t = V ρ` of the SE(3) exponential.
pub fn so3_left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let (b, c) = if theta < SMALL_ANGLE_RAD {
        // (1 − cos θ)/θ² and (θ − sin θ)/θ³.
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        ((1.0 - theta.cos()) / theta2, (theta - theta.sin()) / (theta2 * theta))
    };
    let k = hat(w);
    Matrix3::identity() + k * b + k * k * c
}

/// Inverse of [`so3_left_jacobian`].
pub fn so3_left_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let k = hat(w);
    let d = if theta < SMALL_ANGLE_RAD {
        1.0 / 12.0 + theta2 / 720.0
    } else {
        let half = 0.5 * theta;
        (1.0 - half * half.cos() / half.sin()) / theta2
    };
    Matrix3::identity() - k * 0.5 + k * k * d
}

/// `exp: se(3) → SE(3)` for a twist `ξ = (ρ, ω)`.
pub fn se3_exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let w = Vector3::new(xi[3], xi[4], xi[5]);
    let r = so3_exp(&w);
    let t = so3_left_jacobian(&w) * rho;
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r))
}

/// `log: SE(3) → se(3)`, the inverse of [`se3_exp`]; returns `ξ = (ρ, ω)`.
pub fn se3_log(pose: &Isometry3<f64>) -> Vector6<f64> {
    let w = so3_log(&pose.rotation.to_rotation_matrix());
    let rho = so3_left_jacobian_inv(&w) * pose.translation.vector;
    Vector6::new(rho.x, rho.y, rho.z, w.x, w.y, w.z)
}

/// Geodesic (angular) distance between two rotations in `[0, π]`:
/// `arccos((tr(R₁ᵀR₂) − 1)/2)`, computed stably through the logarithm.
pub fn geodesic_distance(r1: &Rotation3<f64>, r2: &Rotation3<f64>) -> f64 {
    so3_log(&(r1.inverse() * r2)).norm()
}

/// `Log_y(x) = log(y⁻¹x)^∨`: `x` in the tangent space at `y` (paper §III-B-2).
pub fn log_at(y: &Rotation3<f64>, x: &Rotation3<f64>) -> Vector3<f64> {
    so3_log(&(y.inverse() * x))
}

/// `Exp_y(τ) = y·exp(τ^)`: a tangent vector at `y` back onto SO(3) (paper §III-B-2).
pub fn exp_at(y: &Rotation3<f64>, tau: &Vector3<f64>) -> Rotation3<f64> {
    y * so3_exp(tau)
}

/// Re-orthonormalizes a nearly orthogonal matrix (polar projection through a quaternion), for
/// rotations read from files with a few digits.
pub fn rotation_from_matrix(m: &Matrix3<f64>) -> Rotation3<f64> {
    Rotation3::from_matrix_eps(m, 1e-12, 100, Rotation3::identity())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }

    fn assert_rot_close(a: &Rotation3<f64>, b: &Rotation3<f64>, tol: f64) {
        let d = (a.matrix() - b.matrix()).abs().max();
        assert!(d < tol, "rotations differ by {d}:\n{a}\n{b}");
    }

    #[test]
    fn hat_vee_roundtrip_and_cross_product() {
        let w = Vector3::new(0.3, -1.2, 2.5);
        let v = Vector3::new(-0.7, 0.1, 0.4);
        assert!((vee(&hat(&w)) - w).norm() < 1e-15);
        assert!((hat(&w) * v - w.cross(&v)).norm() < 1e-15);
    }

    #[test]
    fn exp_matches_nalgebra_axis_angle() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..200 {
            let axis = random_unit(&mut rng);
            let angle = rng.random_range(0.0..PI);
            let w = axis * angle;
            let reference = Rotation3::from_scaled_axis(w);
            assert_rot_close(&so3_exp(&w), &reference, 1e-12);
            let m = so3_exp(&w);
            assert!((m.matrix().determinant() - 1.0).abs() < 1e-12);
            assert!((m.matrix() * m.matrix().transpose() - Matrix3::identity()).norm() < 1e-12);
        }
    }

    #[test]
    fn exp_log_roundtrip_all_regimes() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // Generic, small-angle, tiny and near-π angles.
        let angles = [1e-12, 1e-8, 1e-5, 1e-3, 0.5, 2.0, PI - 1e-2, PI - 1e-4, PI - 1e-7];
        for &angle in &angles {
            for _ in 0..50 {
                let w = random_unit(&mut rng) * angle;
                let back = so3_log(&so3_exp(&w));
                let err = (back - w).norm();
                assert!(err < 1e-9 * angle.max(1.0), "angle {angle}: {w} -> {back} ({err})");
            }
        }
    }

    #[test]
    fn log_at_exactly_pi_is_valid() {
        for axis in
            [Vector3::x(), Vector3::y(), Vector3::z(), Vector3::new(1.0, 1.0, 0.0).normalize()]
        {
            let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), PI);
            let w = so3_log(&r);
            assert!((w.norm() - PI).abs() < 1e-12);
            assert!(w.normalize().cross(&axis).norm() < 1e-9);
            assert_rot_close(&so3_exp(&w), &r, 1e-12);
        }
    }

    #[test]
    fn log_exp_roundtrip_on_rotations() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..500 {
            let w = random_unit(&mut rng) * rng.random_range(0.0..PI);
            let r = Rotation3::from_scaled_axis(w);
            assert_rot_close(&so3_exp(&so3_log(&r)), &r, 1e-11);
        }
    }

    #[test]
    fn left_jacobian_inverse_and_finite_difference() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for &angle in &[1e-6, 0.1, 1.0, 3.0] {
            let w = random_unit(&mut rng) * angle;
            let j = so3_left_jacobian(&w);
            let ji = so3_left_jacobian_inv(&w);
            assert!((j * ji - Matrix3::identity()).norm() < 1e-9);
            // exp(w + δ) ≈ exp(J δ) exp(w) (left Jacobian definition).
            let eps = 1e-6;
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = eps;
                let lhs = so3_exp(&(w + d));
                let rhs = so3_exp(&(j * d)) * so3_exp(&w);
                assert_rot_close(&lhs, &rhs, 1e-10);
            }
        }
    }

    #[test]
    fn se3_exp_log_roundtrip() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for &angle in &[0.0, 1e-9, 1e-3, 1.0, PI - 1e-5] {
            for _ in 0..20 {
                let w = random_unit(&mut rng) * angle;
                let rho = random_unit(&mut rng) * rng.random_range(0.0..2.0);
                let xi = Vector6::new(rho.x, rho.y, rho.z, w.x, w.y, w.z);
                let back = se3_log(&se3_exp(&xi));
                assert!((back - xi).norm() < 1e-8, "{xi} -> {back}");
            }
        }
    }

    #[test]
    fn geodesic_distance_is_a_metric_angle() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for _ in 0..100 {
            let a = Rotation3::from_scaled_axis(random_unit(&mut rng) * rng.random_range(0.0..PI));
            let axis = random_unit(&mut rng);
            let angle = rng.random_range(0.0..PI);
            let b = a * Rotation3::from_scaled_axis(axis * angle);
            assert!((geodesic_distance(&a, &b) - angle).abs() < 1e-9);
            assert!((geodesic_distance(&a, &b) - geodesic_distance(&b, &a)).abs() < 1e-12);
        }
    }

    #[test]
    fn local_charts_are_inverse() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..100 {
            let y = Rotation3::from_scaled_axis(random_unit(&mut rng) * rng.random_range(0.0..PI));
            let tau = random_unit(&mut rng) * rng.random_range(0.0..3.0);
            let x = exp_at(&y, &tau);
            assert!((log_at(&y, &x) - tau).norm() < 1e-9);
            assert!((geodesic_distance(&y, &x) - tau.norm()).abs() < 1e-9);
        }
    }
}
