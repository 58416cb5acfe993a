//! The scalar numerics of the policies: log σ, σ and the exp/log1p they are built from, and dot
//! products that cannot overflow into NaN. Kept apart from the policy shapes so that the numerics, their
//! accuracy claims and their tests read as one unit.

/// ln σ(z) = −ln(1 + e^(−z)), computed as `min(z, 0) − log1p(exp(−|z|))`.
///
/// Accurate to a few ulp everywhere, with the exact asymptotics: ≈ z − e^z for z → −∞ (so finite for every
/// finite z, e.g. −1e300 at z = −1e300) and ≈ −e^(−z) for z → +∞ (−0 once e^(−z) underflows). The limits at
/// ±∞ are 0 and −∞; NaN gives NaN.
///
/// ```
/// use bbk_core::policy::log_sigmoid;
/// assert_eq!(log_sigmoid(-1e300), -1e300);
/// assert_eq!(log_sigmoid(40.0), -(-40f64).exp());
/// assert!((log_sigmoid(0.0) + std::f64::consts::LN_2).abs() < 1e-16);
/// ```
#[inline]
pub fn log_sigmoid(z: f64) -> f64 {
    // NaN propagates through exp/log1p (f64::min would drop it, the subtraction does not).
    z.min(0.0) - libm::log1p(libm::exp(-z.abs()))
}

/// [`log_sigmoid`] with its own branch-free `exp` and `log1p` (no libm calls), so that a loop over a
/// contiguous block of logits vectorises. This is the function behind every log-probability of the
/// logistic and factored-logistic policies (scalar and batched alike).
///
/// Same formula, `min(z, 0) − log1p(e^(−|z|))`: e^(−|z|) by the reduction `x = k·ln2 + r`, |r| ≤ ln2/2
/// (k by the 1.5·2⁵² rounding trick, 2^k assembled from bits in two exact steps so that subnormal results
/// are rounded once), a degree-13 Taylor polynomial in r; `log1p(u)` for u ∈ [0, 1] by fdlibm's
/// `s = f/(2 + f)` kernel (minimax in s², |s| ≤ 0.1716) after `1 + u → (1 + u)/2` when u > √2 − 1.
/// Relative error against the libm [`log_sigmoid`] below 4·2⁻⁵² on normal results (tested over
/// [−800, 800] and the tails); the tails keep their exact asymptotics (z for z ≪ 0, −e^(−z) → −0 for
/// z ≫ 0), ±∞ give 0 and −∞. The argument must not be NaN (the policies' logits never are); a NaN gives
/// an unspecified value.
///
/// ```
/// use bbk_core::policy::{log_sigmoid, log_sigmoid_fast};
/// assert_eq!(log_sigmoid_fast(-1e300), -1e300);
/// assert_eq!(log_sigmoid_fast(f64::INFINITY), 0.0);
/// for z in [-30.0, -1.0, 0.0, 0.5, 7.0, 40.0] {
///     assert!((log_sigmoid_fast(z) / log_sigmoid(z) - 1.0).abs() < 1e-15);
/// }
/// ```
#[inline(always)]
pub fn log_sigmoid_fast(z: f64) -> f64 {
    z.min(0.0) - log1p_unit(exp_nonpositive(-z.abs()))
}

/// e^x for x ≤ 0 (or −∞), branch-free; e^x < 2⁻¹⁰⁷⁵ rounds to 0.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f64) -> f64 {
    exp_nonpositive_by(x, |a, b, c| a * b + c)
}

/// [`exp_nonpositive`] with every multiply-add fused (`f64::mul_add`, rounded once): a third fewer
/// operations in the block sums, and at least as accurate. Only for code compiled under
/// [`pulp::Arch::dispatch`] with FMA (AVX2 and AVX-512 machines): elsewhere `mul_add` is a call to a
/// software fma, correctly rounded and so the same bits, but many times slower.
#[inline(always)]
pub(crate) fn exp_nonpositive_fused(x: f64) -> f64 {
    exp_nonpositive_by(x, f64::mul_add)
}

/// `1 + e^x` for x ≤ 0 (or −∞), within an ulp of the result (an ulp of a value in [1, 2] is 2⁻⁵²),
/// branch-free and fused (FMA): the factor of the log-σ block sums, `Σ log(1 + e^(−|z|))` in product form.
///
/// Cheaper than `1 + e^x` by [`exp_nonpositive_fused`] (15 multiplications and FMAs instead of 21), because only
/// the sum's absolute accuracy matters here:
/// - x is clamped at −700 (below, 1 + e^x is 1 to the last bit), so 2^k is normal and scales in one step;
/// - the reduction `r = x − k·ln 2` uses one FMA with ln 2 rounded to f64, not fdlibm's two-part ln 2: that
///   costs a relative error of at most |k|·2.3e-17 in e^x, which is at most 2.3e-17·|k|·2^(−k) ≤ 1.6e-17
///   of absolute error in 1 + e^x;
/// - e^r − 1, |r| ≤ ln2/2, is r + r²·Q(r), Q of degree 9 a Chebyshev fit of (e^r − 1 − r)/r² (relative
///   error of e^r 1.6e-17, `crates/bbk-core/tools/exp_polynomial.py`), by Estrin's scheme;
/// - the result is `(1 + 2^k) + 2^k·(e^r − 1)` in one FMA, so the only rounding near 1 is the last.
///
/// On a 2-core AVX2 EPYC the block sum's exp pass is 15–18 % faster than with
/// `1 + exp_nonpositive_fused(x)`, whose bits it does not keep.
#[inline(always)]
#[allow(clippy::excessive_precision, clippy::unreadable_literal)] // the fit's output, verbatim
pub(crate) fn one_plus_exp_nonpositive_fused(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2: f64 = std::f64::consts::LN_2;
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²: adding it rounds to an integer
    const C: [f64; 12] = [
        1.0,
        1.0,
        0.5000000000000001,
        0.16666666666666669,
        0.041666666666624164,
        0.008333333333330065,
        0.0013888888917196719,
        0.00019841269863040545,
        2.4801521322368692e-05,
        2.7557268480310024e-06,
        2.7620075879983367e-07,
        2.5100375832561234e-08,
    ];
    let x = x.max(-700.0);
    let kf = x.mul_add(LOG2E, SHIFT);
    let k = kf - SHIFT;
    let r = (-k).mul_add(LN2, x);
    let r2 = r * r;
    let r4 = r2 * r2;
    // Q(r) = Σ_j C[j + 2]·r^j ≈ (e^r − 1 − r)/r², by pairs, then powers r² and r⁴.
    let pair: [f64; 5] = std::array::from_fn(|i| C[2 * i + 3].mul_add(r, C[2 * i + 2]));
    let low = pair[1].mul_add(r2, pair[0]);
    let high = pair[4].mul_add(r4, pair[3].mul_add(r2, pair[2]));
    let q = high.mul_add(r4, low);
    let expm1_r = r2.mul_add(q, r);
    // 2^k from the low bits of kf, k ∈ [−1010, 0]: a normal number.
    let scale = f64::from_bits(kf.to_bits().wrapping_add(1023) << 52);
    // 1 + 2^k·e^r = (1 + 2^k) + 2^k·(e^r − 1): 1 + 2^k is exact for k ≥ −52 (and 1 below), and the FMA
    // rounds once, so the only rounding near 1 is the last.
    scale.mul_add(expm1_r, 1.0 + scale)
}

/// The body of [`exp_nonpositive`], with `madd(a, b, c)` for every `a·b + c`.
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, verbatim
fn exp_nonpositive_by(x: f64, madd: impl Fn(f64, f64, f64) -> f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has 32 trailing zero bits, so k·LN2_HI is exact for |k| < 2²⁰.
    const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²: adding it rounds to an integer
    const TWO_M512: f64 = 7.458_340_731_200_207e-155; // 2⁻⁵¹²
    let x = x.max(-746.0);
    let kf = madd(x, LOG2E, SHIFT);
    let k = kf - SHIFT;
    // −k·LN2_HI is exact, so `x + (−k)·LN2_HI` is x − k·LN2_HI rounded once, fused or not.
    let r = madd(-k, LN2_LO, madd(-k, LN2_HI, x));
    // Taylor to degree 13: the remainder r¹⁴/14! < 5e-18 for |r| ≤ 0.347. Evaluated by Estrin's scheme
    // (pairs, then powers r², r⁴, r⁸) rather than Horner's: the same number of operations but a
    // dependency chain of depth 4 instead of 13, which is what limits the vectorised block sums.
    const C: [f64; 14] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let q: [f64; 7] = std::array::from_fn(|i| madd(C[2 * i + 1], r, C[2 * i]));
    let q0 = madd(q[1], r2, q[0]);
    let q1 = madd(q[3], r2, q[2]);
    let q2 = madd(q[5], r2, q[4]);
    let q3 = q[6];
    let p = madd(madd(q3, r4, q2), r8, madd(q1, r4, q0));
    // 2^(k + 512) from the low bits of kf (k ∈ [−1077, 0] so the biased exponent is in [458, 1535]):
    // exact; the final ·2⁻⁵¹² rounds once when the result is subnormal.
    let scale = f64::from_bits(kf.to_bits().wrapping_add(1023 + 512) << 52);
    p * scale * TWO_M512
}

/// log(1 + u) for u ∈ [0, 1], branch-free (fdlibm's `log1p` kernel with the reduction done by a select).
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, verbatim
fn log1p_unit(u: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
    const LG1: f64 = 6.666_666_666_666_735_13e-1;
    const LG2: f64 = 3.999_999_999_940_941_908e-1;
    const LG3: f64 = 2.857_142_874_366_239_149e-1;
    const LG4: f64 = 2.222_219_843_214_978_396e-1;
    const LG5: f64 = 1.818_357_216_161_805_012e-1;
    const LG6: f64 = 1.531_383_769_920_937_332e-1;
    const LG7: f64 = 1.479_819_860_511_658_591e-1;
    let big = u > std::f64::consts::SQRT_2 - 1.0;
    // log(1 + u) = ln 2 + log(1 + f) with f = (u − 1)/2 ∈ [−0.293, 0] when u > √2 − 1.
    let f = if big { (u - 1.0) * 0.5 } else { u };
    let k = if big { 1.0 } else { 0.0 };
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
}

/// σ(z) = 1 / (1 + e^(−z)), with full relative accuracy in both tails (e^z / (1 + e^z) for z < 0).
/// NaN gives NaN.
///
/// ```
/// use bbk_core::policy::sigmoid;
/// assert_eq!(sigmoid(0.0), 0.5);
/// assert_eq!(sigmoid(-800.0), 0.0); // e^-800 underflows
/// assert!((sigmoid(-700.0) / (-700f64).exp() - 1.0).abs() < 1e-15);
/// ```
#[inline]
pub fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + libm::exp(-z))
    } else {
        let e = libm::exp(z);
        e / (1.0 + e)
    }
}

/// Plain dot product, summed left to right.
#[inline(always)]
pub(crate) fn dot(w: &[f64], x: &[f64]) -> f64 {
    let mut s = 0.0;
    for (a, b) in w.iter().zip(x) {
        s += a * b;
    }
    s
}

/// Σ (wᵢ·sw)(xᵢ·sx), summed left to right. With sw = sx = 1 this is [`dot`] bit for bit.
#[inline(always)]
pub(crate) fn scaled_dot(w: &[f64], x: &[f64], sw: f64, sx: f64) -> f64 {
    let mut s = 0.0;
    for (a, b) in w.iter().zip(x) {
        s += (a * sw) * (b * sx);
    }
    s
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m: f64, x| m.max(x.abs()))
}

/// The smallest e ≥ 0 with v < 2^e, for finite v ≥ 0.
fn exponent_above(v: f64) -> i32 {
    if v < 1.0 { 0 } else { libm::frexp(v).1 }
}

/// Power-of-two scales (sw, sx) that bring every |wᵢ·sw| and |xᵢ·sx| below 1, and the exponent E with
/// sw·sx = 2^(−E). Scaling by a power of two is exact (barring underflow of negligible terms).
pub(crate) fn rescaling(w: &[f64], x: &[f64]) -> (f64, f64, i32) {
    let (ew, ex) = (exponent_above(max_abs(w)), exponent_above(max_abs(x)));
    (libm::scalbn(1.0, -ew), libm::scalbn(1.0, -ex), ew + ex)
}

/// θ·x for a dot product whose plain evaluation overflowed: the scaled sum has magnitude below k, and the
/// result is ±∞ only when the true value exceeds f64::MAX; never NaN.
#[cold]
#[inline(never)]
pub(crate) fn dot_rescaled(w: &[f64], x: &[f64]) -> f64 {
    let (sw, sx, e) = rescaling(w, x);
    libm::scalbn(scaled_dot(w, x, sw, sx), e)
}
