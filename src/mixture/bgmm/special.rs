//! Special functions the variational GMM needs (digamma, ln Γ) and a branch-free `exp` for
//! non-positive arguments that the compiler can vectorize in the E-step.

/// Below this argument the recurrences shift `x` up before the asymptotic series.
const ASYMPTOTIC_FROM: f64 = 20.0;
/// `½ ln 2π`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Digamma ψ(x) for `x > 0`: recurrence ψ(x) = ψ(x+1) − 1/x up to `x ≥ 20`, then the
/// asymptotic series (absolute error below 1e-15).
pub fn digamma(mut x: f64) -> f64 {
    let mut acc = 0.0;
    while x < ASYMPTOTIC_FROM {
        acc -= 1.0 / x;
        x += 1.0;
    }
    let inv = 1.0 / x;
    let inv2 = inv * inv;
    // ψ(x) ~ ln x − 1/(2x) − Σ B_2n/(2n x^2n)
    let series = inv2
        * (1.0 / 12.0
            - inv2
                * (1.0 / 120.0
                    - inv2 * (1.0 / 252.0 - inv2 * (1.0 / 240.0 - inv2 * (1.0 / 132.0)))));
    acc + x.ln() - 0.5 * inv - series
}

/// ln Γ(x) for `x > 0`: ln Γ(x) = ln Γ(x+n) − ln(x(x+1)…(x+n−1)) up to `x ≥ 20`, then
/// Stirling's series (absolute error below 1e-15).
pub fn ln_gamma(mut x: f64) -> f64 {
    let mut prod = 1.0;
    while x < ASYMPTOTIC_FROM {
        prod *= x;
        x += 1.0;
    }
    let inv = 1.0 / x;
    let inv2 = inv * inv;
    let series = inv
        * (1.0 / 12.0
            - inv2 * (1.0 / 360.0 - inv2 * (1.0 / 1260.0 - inv2 * (1.0 / 1680.0 - inv2 / 1188.0))));
    (x - 0.5) * x.ln() - x + HALF_LN_2PI + series - prod.ln()
}

/// Arguments below this are clamped (exp(−708) ≈ 3e−308 is still a normal f64; the
/// responsibilities it produces are negligible against the dominant term, which is 1).
const EXP_MIN_ARG: f64 = -708.0;
/// 1.5·2⁵²: adding it rounds to the nearest integer and leaves the integer in the low bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;
/// ln 2 split in a high part with trailing zero bits and the low remainder (Cody–Waite).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// Low part of ln 2.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);

/// `exp(x)` for `x ≤ 0` (relative error ≈ 1e-16), branch-free so loops over it vectorize:
/// Cody–Waite reduction `x = n ln 2 + r`, |r| ≤ ln2/2, a degree-13 Taylor polynomial, and
/// the 2ⁿ scale built from the exponent bits.
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    let x = x.max(EXP_MIN_ARG);
    let t = x * std::f64::consts::LOG2_E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Horner, coefficients 1/k!.
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    let ni = (t.to_bits() as i64).wrapping_sub(ROUND_MAGIC.to_bits() as i64);
    let scale = f64::from_bits(((ni + 1023) << 52) as u64);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digamma_known_values() {
        // ψ(1) = −γ, ψ(½) = −γ − 2 ln 2, ψ(10) from tables.
        let gamma = 0.577_215_664_901_532_9;
        assert!((digamma(1.0) + gamma).abs() < 1e-14);
        assert!((digamma(0.5) + gamma + 2.0 * 2f64.ln()).abs() < 1e-14);
        assert!((digamma(10.0) - 2.251_752_589_066_721).abs() < 1e-14);
        assert!((digamma(0.1) + 10.423_754_940_411_076).abs() < 1e-12);
    }

    #[test]
    fn ln_gamma_known_values() {
        assert!(ln_gamma(1.0).abs() < 1e-14);
        assert!(ln_gamma(2.0).abs() < 1e-14);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-14);
        // ln Γ(20) = ln 19!
        let f19: f64 = (1..=19).map(|i| (i as f64).ln()).sum();
        assert!((ln_gamma(20.0) - f19).abs() < 1e-12);
        assert!((ln_gamma(0.1) - 2.252_712_651_734_206).abs() < 1e-13);
        assert!((ln_gamma(1234.5) - 7_550.550_901_077_894).abs() < 1e-10);
    }

    #[test]
    fn exp_matches_std() {
        let mut x = 0.0_f64;
        while x > -750.0 {
            let want = x.max(EXP_MIN_ARG).exp();
            let got = exp_nonpositive(x);
            assert!((got - want).abs() <= 4e-16 * want, "x = {x}: {got} vs {want}");
            x -= 0.0137;
        }
        assert_eq!(exp_nonpositive(0.0), 1.0);
    }
}
