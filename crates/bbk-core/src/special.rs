//! Gaussian special functions accurate in both tails.
//!
//! These are the building blocks of the acquisition functions in [`crate::acquisition`]:
//!
//! | function | value | notes |
//! | --- | --- | --- |
//! | [`norm_pdf`] | φ(z) = exp(−z²/2)/√(2π) | z² carried in double-double, so no ε·z² error in the tails |
//! | [`log_norm_pdf`] | ln φ(z) | |
//! | [`norm_cdf`] | Φ(z) = ½ erfc(−z/√2) | lower tail via `exp(−z²/2)·erfcx`, which also removes the rounding error of z/√2 |
//! | [`log_ndtr`] | ln Φ(z) | finite down to z ≈ −1.3e154 (beyond that the true value overflows); `log1p` for z > 0 |
//! | [`erfcx`] | exp(x²)·erfc(x) | `exp(x²)·erfc(x)` with x² in double-double for x < 25, asymptotic series beyond |
//! | [`log1mexp`] | ln(1 − eˣ), x ≤ 0 | Mächler's switch at −ln 2 |
//!
//! `erf`/`erfc`/`exp`/`log1p`/`expm1` come from `libm` (the musl port, < 1 ulp on their own).
//! Measured accuracy against mpmath at 50 digits (`tests/acquisition_reference.rs`, reproduce with
//! `cargo test -p bbk-core --test integration acquisition_reference:: -- --nocapture`) is a few ulp for every function
//! over its whole normal (non-subnormal) range; see `docs/acquisition.md` for the table.
//!
//! All functions are total: NaN in gives NaN out, and infinities give the mathematical limits.
//!
//! ```
//! use bbk_core::special::{erfcx, log_ndtr, norm_cdf, norm_pdf};
//!
//! assert!((norm_cdf(0.0) - 0.5).abs() < 1e-16);
//! assert!((norm_pdf(0.0) - 0.398_942_280_401_432_7).abs() < 1e-16);
//! // Φ(−40) underflows, but its logarithm is fine:
//! assert!(norm_cdf(-40.0) == 0.0);
//! assert!((log_ndtr(-40.0) / -804.608_442_013_753_8 - 1.0).abs() < 1e-15);
//! assert!((log_ndtr(-1e5) / -5_000_000_012.431_864 - 1.0).abs() < 1e-15);
//! // erfcx stays accurate where erfc underflows: erfcx(x) ≈ 1/(x√π).
//! assert!((erfcx(1e6) * 1e6 * std::f64::consts::PI.sqrt() - 1.0).abs() < 1e-12);
//! ```

use core::f64::consts::{FRAC_1_SQRT_2, LN_2};

/// 1/√(2π).
pub const FRAC_1_SQRT_2PI: f64 =
    0.398_942_280_401_432_677_939_946_059_934_381_868_475_858_631_164_934_657_665_925_8;
/// ln √(2π) = ½ ln(2π).
pub const LN_SQRT_2PI: f64 =
    0.918_938_533_204_672_741_780_329_736_405_617_639_861_397_473_637_783_412_817_151_5;
/// 1/√π.
const FRAC_1_SQRT_PI: f64 =
    0.564_189_583_547_756_286_948_079_451_560_772_585_844_050_629_328_998_856_844_085_7;

/// Largest |x| for which [`two_square`] is exact (its splitting constant times x must not overflow).
const TWO_SQUARE_MAX: f64 = 1e150;

/// x² as an unevaluated sum `hi + lo` with `hi = fl(x²)` (Dekker's exact product).
///
/// Exact for |x| ≤ [`TWO_SQUARE_MAX`]; beyond that `lo` is returned as 0 (the caller only uses such
/// values in a logarithm, where `lo` is far below one ulp of the result).
#[inline]
pub(crate) fn two_square(x: f64) -> (f64, f64) {
    let hi = x * x;
    if x.abs() > TWO_SQUARE_MAX || !x.is_finite() {
        return (hi, 0.0);
    }
    const SPLIT: f64 = 134_217_729.0; // 2^27 + 1
    let c = SPLIT * x;
    let xh = c - (c - x);
    let xl = x - xh;
    let lo = ((xh * xh - hi) + 2.0 * xh * xl) + xl * xl;
    (hi, lo)
}

/// e⁻⁵¹² rounded to nearest (relative error < 2⁻⁵³).
const EXP_NEG_512: f64 = 4.377_491_037_053_051e-223;

/// k·exp(−x²/2) with x² in double-double and at most one rounding in the subnormal range.
///
/// When exp(−x²/2) would be subnormal (x²/2 > 708) it is computed as e⁵¹²·exp(−x²/2) — the sum
/// −x²/2 + 512 is exact, as both lie on the grid of ulp(x²/2) — multiplied by `k` and only then by
/// e⁻⁵¹², so that a result that is normal (large `k`) keeps full precision and a subnormal one is
/// rounded once. Relative error a few ulp for every normal result; 0 once the true value underflows.
#[inline]
pub(crate) fn scaled_exp_neg_half_square(x: f64, k: f64) -> f64 {
    let (hi, lo) = two_square(x);
    let a = -0.5 * hi;
    // exp(−(hi+lo)/2) = e·exp(−lo/2) ≈ e·(1 − lo/2); |lo/2| ≤ ulp(hi)/4 so the next term is ~1e-32.
    if a >= -708.0 {
        let e = libm::exp(a);
        (e - e * (0.5 * lo)) * k
    } else {
        let e = libm::exp(a + 512.0);
        ((e - e * (0.5 * lo)) * k) * EXP_NEG_512
    }
}

/// exp(x²) with x² in double-double (+∞ once exp(x²) overflows).
#[inline]
fn exp_square(x: f64) -> f64 {
    let (hi, lo) = two_square(x);
    let e = libm::exp(hi);
    if e.is_infinite() {
        return e; // e·lo would be ∞ − ∞ for lo < 0
    }
    e + e * lo
}

/// Standard normal density φ(z) = exp(−z²/2)/√(2π).
///
/// Accurate to a few ulp for every z where the result is a normal float (|z| ≤ 37.5), rounded once
/// where it is subnormal; 0 for |z| > 38.6.
#[inline]
#[must_use]
pub fn norm_pdf(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    scaled_exp_neg_half_square(z, FRAC_1_SQRT_2PI)
}

/// Natural logarithm of the standard normal density, ln φ(z) = −z²/2 − ln√(2π).
///
/// −∞ for infinite z; relative accuracy ~1 ulp everywhere else.
#[inline]
#[must_use]
pub fn log_norm_pdf(z: f64) -> f64 {
    let (hi, lo) = two_square(z);
    -0.5 * hi - (LN_SQRT_2PI + 0.5 * lo)
}

/// Standard normal cumulative distribution function Φ(z) = ½ erfc(−z/√2).
///
/// Relative accuracy of a few ulp in both tails: for z < −1 it is evaluated as
/// ½·exp(−z²/2)·erfcx(−z/√2) with z² in double-double, which avoids the ε·z² relative error that
/// the rounding of −z/√2 causes in the plain `erfc` formula. Subnormal for −38.5 ≲ z < −37.5 and 0
/// below (Φ(−40) ≈ 3.7e-350 underflows); use [`log_ndtr`] there.
#[inline]
#[must_use]
pub fn norm_cdf(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    if z < -1.0 {
        scaled_exp_neg_half_square(z, 0.5 * erfcx(-z * FRAC_1_SQRT_2))
    } else {
        0.5 * libm::erfc(-z * FRAC_1_SQRT_2)
    }
}

/// ln Φ(z), the logarithm of the standard normal CDF, accurate in both tails.
///
/// * z > 0: `log1p(−Φ(−z))`, so values near 0 keep full relative accuracy (≈ −φ(z)/z for large z).
/// * −1 ≤ z ≤ 0: `ln Φ(z)`.
/// * z < −1: −z²/2 + ln(erfcx(−z/√2)/2) with z² in double-double — no underflow: finite for
///   |z| up to ≈ 1.3e154, beyond which the true value (≈ −z²/2) itself overflows to −∞.
#[inline]
#[must_use]
pub fn log_ndtr(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    if z > 0.0 {
        libm::log1p(-norm_cdf(-z))
    } else if z >= -1.0 {
        libm::log(norm_cdf(z))
    } else {
        let (hi, lo) = two_square(z);
        -0.5 * hi + (libm::log(erfcx(-z * FRAC_1_SQRT_2)) - LN_2 - 0.5 * lo)
    }
}

/// Scaled complementary error function erfcx(x) = exp(x²)·erfc(x).
///
/// * x < −26.63: +∞ (the true value, ≈ 2·exp(x²), overflows).
/// * −26.63 ≤ x < 25: `exp(x²)·erfc(x)` with x² in double-double (so the huge factor exp(x²) carries
///   no ε·x² error) and musl's `erfc`, which is accurate to < 1 ulp far into its tail.
/// * x ≥ 25: the asymptotic series (1/(x√π))·Σₙ (−1)ⁿ(2n−1)!!/(2x²)ⁿ to n = 9; the first omitted
///   term is < 1e-21 relative at x = 25, and the series only gets better as x grows.
///   Tends to 1/(x√π) and is 0 at +∞.
///
/// Measured relative error against mpmath: a few ulp over the whole finite range.
#[must_use]
pub fn erfcx(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < -26.7 {
        // 2·exp(x²) > f64::MAX already for x < −26.63.
        return f64::INFINITY;
    }
    if x < 25.0 {
        return exp_square(x) * libm::erfc(x);
    }
    // v = 1/(2x²), 0 once 2x² overflows (x > 9.5e153), where the series is 1 anyway.
    let v = 0.5 / (x * x);
    // Coefficients (−1)ⁿ (2n−1)!! for n = 1..=9.
    const C: [f64; 9] = [
        -1.0,
        3.0,
        -15.0,
        105.0,
        -945.0,
        10_395.0,
        -135_135.0,
        2_027_025.0,
        -34_459_425.0,
    ];
    let mut s = 0.0;
    for &c in C.iter().rev() {
        s = v * (c + s);
    }
    FRAC_1_SQRT_PI / x * (1.0 + s)
}

/// ln(1 − eˣ) for x ≤ 0, computed without cancellation (Mächler 2012).
///
/// Uses `ln(−expm1(x))` for −ln 2 < x ≤ 0 and `log1p(−exp(x))` for x ≤ −ln 2. Returns −∞ at x = 0
/// and NaN for x > 0 or NaN.
#[inline]
#[must_use]
pub fn log1mexp(x: f64) -> f64 {
    if x.is_nan() || x > 0.0 {
        f64::NAN
    } else if x > -LN_2 {
        libm::log(-libm::expm1(x))
    } else {
        libm::log1p(-libm::exp(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_square_is_exact() {
        let x = 1.0 + f64::EPSILON;
        let (hi, lo) = two_square(x);
        // (1+ε)² = 1 + 2ε + ε²; hi = 1 + 2ε, lo = ε².
        assert_eq!(hi.to_bits(), (1.0 + 2.0 * f64::EPSILON).to_bits());
        assert_eq!(lo.to_bits(), (f64::EPSILON * f64::EPSILON).to_bits());
    }

    #[test]
    fn limits() {
        assert_eq!(norm_cdf(f64::INFINITY).to_bits(), 1.0f64.to_bits());
        assert_eq!(norm_cdf(f64::NEG_INFINITY).to_bits(), 0.0f64.to_bits());
        assert_eq!(norm_pdf(f64::INFINITY).to_bits(), 0.0f64.to_bits());
        assert_eq!(log_ndtr(f64::INFINITY).abs().to_bits(), 0.0f64.to_bits()); // −0.0
        assert_eq!(
            log_ndtr(f64::NEG_INFINITY).to_bits(),
            f64::NEG_INFINITY.to_bits()
        );
        assert_eq!(erfcx(f64::INFINITY).to_bits(), 0.0f64.to_bits());
        assert_eq!(erfcx(f64::NEG_INFINITY).to_bits(), f64::INFINITY.to_bits());
        assert_eq!(log1mexp(0.0).to_bits(), f64::NEG_INFINITY.to_bits());
        assert!(log1mexp(1.0).is_nan());
        for f in [norm_pdf, norm_cdf, log_ndtr, erfcx, log1mexp, log_norm_pdf] {
            assert!(f(f64::NAN).is_nan());
        }
    }
}
