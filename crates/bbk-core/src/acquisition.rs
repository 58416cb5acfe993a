//! Acquisition functions for Bayesian optimisation (maximisation convention).
//!
//! The Gaussian-process posterior at a candidate is N(μ, σ²) over the *return to maximise*; `best`
//! is the incumbent (largest observed return) and `xi` (ξ ≥ 0) an optional improvement margin.
//! With d = μ − best − ξ and z = d/σ:
//!
//! | function | formula |
//! | --- | --- |
//! | [`expected_improvement`] | EI = d·Φ(z) + σ·φ(z) = σ·h(z), h(z) = φ(z) + z·Φ(z) |
//! | [`log_expected_improvement`] | ln EI = ln σ + ln h(z), finite far into the tail |
//! | [`probability_of_improvement`] | PI = Φ(z) |
//! | [`log_probability_of_improvement`] | ln PI = ln Φ(z) |
//! | [`upper_confidence_bound`] | UCB = μ + √β·σ (GP-UCB convention of Srinivas et al. 2010) |
//!
//! **σ = 0** is handled exactly by the σ → 0⁺ limit: EI = max(d, 0), PI = 1, ½ or 0 for d > 0, = 0,
//! < 0. Tiny σ never produces NaN (z = ±∞ is handled).
//!
//! **log-EI numerics** follow Ament et al. 2023, "Unexpected Improvements to Expected Improvement
//! for Bayesian Optimization" (LogEI), with the far tail by the asymptotic series instead of its
//! first term only:
//!
//! * z ≥ −1: ln h(z) with h evaluated directly (at most a factor ~3 of cancellation);
//! * −15 < z < −1: ln h = −z²/2 − ln√(2π) + ln(1 − r), r = |z|·√(π/2)·erfcx(|z|/√2) (r is the
//!   Mills-ratio form of |z|Φ(z)/φ(z); 1 − r loses ~log₁₀ z² digits, i.e. ≤ 2.4, *absolute* in
//!   ln h, so ≤ a few ulp of ln h);
//! * z ≤ −15: ln h = −z²/2 − ln√(2π) − 2 ln|z| + log1p(S(1/z²)), S(w) = Σₙ₌₁¹⁸ (−1)ⁿ(2n+1)!!·wⁿ —
//!   the asymptotic expansion of h, truncated where its first omitted term is < 1e-18. This is
//!   exact to rounding for every |z| ≥ 15 (Ament et al.'s −2 ln|z| is its first term).
//!
//! The scalar functions do not validate: σ < 0 or a NaN argument gives NaN. The batch API,
//! [`Acquisition::evaluate_batch`], validates and reports typed errors.
//!
//! ```
//! use bbk_core::acquisition::{expected_improvement, log_expected_improvement, Acquisition};
//!
//! // Ordinary values: ln EI agrees with EI.
//! let ei = expected_improvement(1.0, 0.5, 0.8, 0.0);
//! assert!((log_expected_improvement(1.0, 0.5, 0.8, 0.0) - ei.ln()).abs() < 1e-14);
//!
//! // Far in the tail EI underflows to 0 (a flat surface for an optimiser), log-EI does not:
//! assert_eq!(expected_improvement(0.0, 1e-3, 1.0, 0.0), 0.0);
//! let far = log_expected_improvement(0.0, 1e-3, 1.0, 0.0); // z = −1000
//! let farther = log_expected_improvement(-1e-3, 1e-3, 1.0, 0.0); // z = −1001
//! assert!(far.is_finite() && farther < far);
//!
//! // Batch form for the optimiser's hot loop: validated, allocation-free.
//! let acq = Acquisition::log_expected_improvement(0.01)?;
//! let (mean, std) = ([0.1, 0.5, 2.0], [0.2, 0.0, 1e-9]);
//! let mut out = [0.0; 3];
//! acq.evaluate_batch(&mean, &std, 0.4, &mut out)?;
//! assert!(out[0].is_finite() && out[1].is_finite() && out[2].is_finite());
//! assert!(acq.evaluate_batch(&mean, &[0.2, -1.0, 0.1], 0.4, &mut out).is_err());
//! # Ok::<(), bbk_core::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::special::{
    FRAC_1_SQRT_2PI, LN_SQRT_2PI, erfcx, log_ndtr, norm_cdf, norm_pdf, scaled_exp_neg_half_square,
};

/// √(π/2).
const SQRT_FRAC_PI_2: f64 =
    1.253_314_137_315_500_251_207_882_642_405_522_626_503_493_370_304_969_158_314;

/// Below this z (i.e. |z| above it) h is taken from its asymptotic series.
const Z_ASYMPTOTIC: f64 = -15.0;

/// Number of terms of the asymptotic series S(w) of h (see the module docs).
const N_SERIES: usize = 18;

/// Coefficients (−1)ⁿ(2n+1)!! of S(w), n = 1..=N_SERIES.
const SERIES: [f64; N_SERIES] = {
    let mut c = [0.0; N_SERIES];
    let mut k = 0;
    let mut dfact = 1.0; // (2n+1)!!
    while k < N_SERIES {
        let n = (k + 1) as f64;
        dfact *= 2.0 * n + 1.0;
        c[k] = if k % 2 == 0 { -dfact } else { dfact };
        k += 1;
    }
    c
};

/// S(w) = Σₙ₌₁ (−1)ⁿ(2n+1)!! wⁿ by Horner.
#[inline]
fn tail_series(w: f64) -> f64 {
    let mut s = 0.0;
    for &c in SERIES.iter().rev() {
        s = w * (c + s);
    }
    s
}

/// 1 − |z|·Φ(z)/φ(z) = 1 − r for z < 0, via the Mills ratio r/|z| = √(π/2)·erfcx(|z|/√2).
#[inline]
fn one_minus_r(t: f64) -> f64 {
    1.0 - t * SQRT_FRAC_PI_2 * erfcx(t * core::f64::consts::FRAC_1_SQRT_2)
}

/// σ·h(z) = σ·(φ(z) + zΦ(z)) for z < −1 (this is EI), without cancellation, and rounded once in
/// the subnormal range.
#[inline]
fn std_times_h_negative(std: f64, z: f64) -> f64 {
    let t = -z;
    let k = if z > Z_ASYMPTOTIC {
        one_minus_r(t)
    } else {
        let w = 1.0 / (t * t);
        w * (1.0 + tail_series(w))
    };
    scaled_exp_neg_half_square(z, FRAC_1_SQRT_2PI * std * k)
}

/// ln h(z), finite for every finite z with |z| ≲ 1.3e154.
#[inline]
fn log_h(z: f64) -> f64 {
    if z >= -1.0 {
        libm::log(z * norm_cdf(z) + norm_pdf(z))
    } else if z > Z_ASYMPTOTIC {
        let t = -z;
        -0.5 * z * z - LN_SQRT_2PI + libm::log(one_minus_r(t))
    } else {
        let t = -z;
        let w = 1.0 / (t * t);
        -0.5 * (t * t) - (LN_SQRT_2PI + 2.0 * libm::log(t) - libm::log1p(tail_series(w)))
    }
}

/// Expected improvement E[max(f − best − ξ, 0)] for f ~ N(mean, std²).
///
/// Closed form (μ − best − ξ)Φ(z) + σφ(z), evaluated as σ·h(z) without cancellation for z < −1.
/// `std == 0` gives the exact limit max(μ − best − ξ, 0); tiny `std` gives that limit smoothly
/// (z = ±∞ is handled). Underflows to 0 for z ≲ −38 (σ ≈ 1) to −50 (σ ≈ 1e300); use
/// [`log_expected_improvement`] there.
/// NaN if `std < 0` or any argument is NaN.
#[inline]
#[must_use]
pub fn expected_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let d = mean - best - xi;
    if std > 0.0 {
        let z = d / std;
        if z >= -1.0 {
            d * norm_cdf(z) + std * norm_pdf(z)
        } else {
            std_times_h_negative(std, z)
        }
    } else if std == 0.0 {
        // max(d, 0) propagating NaN.
        if d > 0.0 {
            d
        } else if d.is_nan() {
            f64::NAN
        } else {
            0.0
        }
    } else {
        f64::NAN
    }
}

/// Natural logarithm of [`expected_improvement`], numerically stable far into the tail.
///
/// ln σ + ln h(z) with the regime split described in the [module docs](self). Finite for every
/// std > 0 and finite mean, best, ξ as long as the true value is representable (|z| ≲ 1.3e154;
/// beyond that ln EI ≈ −z²/2 overflows to −∞). Strictly increasing in `mean` up to rounding, also
/// where EI itself underflows. −∞ only when std = 0 and μ − best − ξ ≤ 0. NaN if `std < 0` or any
/// argument is NaN.
#[inline]
#[must_use]
pub fn log_expected_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let d = mean - best - xi;
    if std > 0.0 {
        let z = d / std;
        if z > 40.0 {
            // Φ(z) = 1 and φ(z)/z < 1e-350: EI = d to all digits (also when d/σ overflowed to +∞).
            libm::log(d)
        } else {
            libm::log(std) + log_h(z)
        }
    } else if std == 0.0 {
        if d > 0.0 {
            libm::log(d)
        } else if d.is_nan() {
            f64::NAN
        } else {
            f64::NEG_INFINITY
        }
    } else {
        f64::NAN
    }
}

/// Value of Φ(d/σ) in the σ → 0⁺ limit: 1, ½ or 0 for d > 0, d = 0, d < 0 (NaN for NaN d).
#[inline]
fn pi_zero_std(d: f64) -> f64 {
    if d > 0.0 {
        1.0
    } else if d < 0.0 {
        0.0
    } else if d.is_nan() {
        f64::NAN
    } else {
        0.5
    }
}

/// Probability of improvement P(f > best + ξ) = Φ((μ − best − ξ)/σ), in [0, 1].
///
/// `std == 0` gives the σ → 0⁺ limit (1, ½ or 0 as μ − best − ξ is > 0, = 0, < 0). Relative
/// accuracy of a few ulp in both tails (see [`norm_cdf`]); underflows to 0 for z < −38.
/// NaN if `std < 0` or any argument is NaN.
#[inline]
#[must_use]
pub fn probability_of_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let d = mean - best - xi;
    if std > 0.0 {
        norm_cdf(d / std)
    } else if std == 0.0 {
        pi_zero_std(d)
    } else {
        f64::NAN
    }
}

/// ln of [`probability_of_improvement`], via [`log_ndtr`]: finite far into the lower tail.
///
/// `std == 0` gives the logarithm of the σ → 0⁺ limit (0, −ln 2 or −∞).
/// NaN if `std < 0` or any argument is NaN.
#[inline]
#[must_use]
pub fn log_probability_of_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let d = mean - best - xi;
    if std > 0.0 {
        log_ndtr(d / std)
    } else if std == 0.0 {
        libm::log(pi_zero_std(d))
    } else {
        f64::NAN
    }
}

/// Upper confidence bound μ + √β·σ.
///
/// β is the exploration weight in the GP-UCB convention of Srinivas et al. (2010): the bound is
/// √β standard deviations above the mean (β = 4 → two σ). NaN if `std < 0`, `beta < 0` or any
/// argument is NaN.
#[inline]
#[must_use]
pub fn upper_confidence_bound(mean: f64, std: f64, beta: f64) -> f64 {
    if std < 0.0 {
        return f64::NAN;
    }
    mean + beta.sqrt() * std
}

/// An acquisition function with its parameter, for evaluation on many candidates at once.
///
/// Build it with the validating constructors ([`Acquisition::expected_improvement`] …);
/// [`Acquisition::evaluate_batch`] re-checks the parameter, so a hand-built variant with an invalid
/// ξ or β is reported as an error rather than producing NaN.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum Acquisition {
    /// [`expected_improvement`] with margin ξ ≥ 0.
    ExpectedImprovement {
        /// Improvement margin ξ ≥ 0.
        xi: f64,
    },
    /// [`log_expected_improvement`] with margin ξ ≥ 0 — the one to optimise (Ament et al. 2023).
    LogExpectedImprovement {
        /// Improvement margin ξ ≥ 0.
        xi: f64,
    },
    /// [`probability_of_improvement`] with margin ξ ≥ 0.
    ProbabilityOfImprovement {
        /// Improvement margin ξ ≥ 0.
        xi: f64,
    },
    /// [`upper_confidence_bound`] with exploration weight β ≥ 0.
    UpperConfidenceBound {
        /// Exploration weight β ≥ 0 (the bound is μ + √β·σ).
        beta: f64,
    },
}

/// Checks that a parameter is finite and ≥ 0.
fn ensure_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

impl Acquisition {
    /// Expected improvement with margin `xi`. Error unless `xi` is finite and ≥ 0.
    pub fn expected_improvement(xi: f64) -> Result<Self> {
        ensure_non_negative("xi", xi)?;
        Ok(Self::ExpectedImprovement { xi })
    }

    /// Log expected improvement with margin `xi`. Error unless `xi` is finite and ≥ 0.
    pub fn log_expected_improvement(xi: f64) -> Result<Self> {
        ensure_non_negative("xi", xi)?;
        Ok(Self::LogExpectedImprovement { xi })
    }

    /// Probability of improvement with margin `xi`. Error unless `xi` is finite and ≥ 0.
    pub fn probability_of_improvement(xi: f64) -> Result<Self> {
        ensure_non_negative("xi", xi)?;
        Ok(Self::ProbabilityOfImprovement { xi })
    }

    /// Upper confidence bound with exploration weight `beta`. Error unless `beta` is finite and ≥ 0.
    pub fn upper_confidence_bound(beta: f64) -> Result<Self> {
        ensure_non_negative("beta", beta)?;
        Ok(Self::UpperConfidenceBound { beta })
    }

    /// Checks this value's parameter (for variants built by hand).
    fn validate(&self) -> Result<()> {
        match *self {
            Self::ExpectedImprovement { xi }
            | Self::LogExpectedImprovement { xi }
            | Self::ProbabilityOfImprovement { xi } => ensure_non_negative("xi", xi),
            Self::UpperConfidenceBound { beta } => ensure_non_negative("beta", beta),
        }
    }

    /// The acquisition value at one candidate (no validation; see the scalar functions).
    #[inline]
    #[must_use]
    pub fn evaluate(&self, mean: f64, std: f64, best: f64) -> f64 {
        match *self {
            Self::ExpectedImprovement { xi } => expected_improvement(mean, std, best, xi),
            Self::LogExpectedImprovement { xi } => log_expected_improvement(mean, std, best, xi),
            Self::ProbabilityOfImprovement { xi } => {
                probability_of_improvement(mean, std, best, xi)
            }
            Self::UpperConfidenceBound { beta } => upper_confidence_bound(mean, std, beta),
        }
    }

    /// Evaluates the acquisition at every candidate: `out[i] = f(mean[i], std[i], best)`.
    ///
    /// Allocation-free. All inputs are validated before anything is written, so on error `out` is
    /// left untouched:
    ///
    /// * [`Error::DimensionMismatch`] if `std` or `out` is not as long as `mean`;
    /// * [`Error::InvalidParameter`] if `best` is not finite or the variant's ξ/β is negative,
    ///   NaN or infinite;
    /// * [`Error::NonFinite`] for a NaN or infinite `mean[i]` or `std[i]` (with its index);
    /// * [`Error::OutOfDomain`] for a negative `std[i]` (with its index).
    ///
    /// With valid inputs no output is NaN. (Outputs can be ±∞ only through overflow: EI/UCB when
    /// μ − best is ~1e308, log-EI/log-PI −∞ when σ = 0 without improvement or |z| ≳ 1.3e154.)
    pub fn evaluate_batch(
        &self,
        mean: &[f64],
        std: &[f64],
        best: f64,
        out: &mut [f64],
    ) -> Result<()> {
        self.validate()?;
        if std.len() != mean.len() {
            return Err(Error::DimensionMismatch {
                what: "std (against mean)",
                expected: mean.len(),
                got: std.len(),
            });
        }
        if out.len() != mean.len() {
            return Err(Error::DimensionMismatch {
                what: "out (against mean)",
                expected: mean.len(),
                got: out.len(),
            });
        }
        if !best.is_finite() {
            return Err(Error::InvalidParameter {
                name: "best",
                value: best,
                reason: "must be finite",
            });
        }
        crate::error::ensure_finite("mean", mean)?;
        crate::error::ensure_finite("std", std)?;
        if let Some(index) = std.iter().position(|&s| s < 0.0) {
            return Err(Error::OutOfDomain {
                what: "std",
                index,
                value: std[index],
                reason: "must be >= 0",
            });
        }
        // One match outside the loop so each loop body is a straight call the compiler can inline.
        let it = out.iter_mut().zip(mean.iter().zip(std));
        match *self {
            Self::ExpectedImprovement { xi } => {
                it.for_each(|(o, (&m, &s))| *o = expected_improvement(m, s, best, xi))
            }
            Self::LogExpectedImprovement { xi } => {
                it.for_each(|(o, (&m, &s))| *o = log_expected_improvement(m, s, best, xi));
            }
            Self::ProbabilityOfImprovement { xi } => {
                it.for_each(|(o, (&m, &s))| *o = probability_of_improvement(m, s, best, xi));
            }
            Self::UpperConfidenceBound { beta } => {
                it.for_each(|(o, (&m, &s))| *o = upper_confidence_bound(m, s, beta))
            }
        }
        Ok(())
    }
}

/// The names [`Acquisition`]'s text form accepts.
const ACQUISITION_NAMES: &str = "log-ei[=XI], ei[=XI], pi[=XI], ucb=BETA";

impl std::str::FromStr for Acquisition {
    type Err = Error;

    /// Parses `log-ei`, `ei` or `pi`, each with an optional margin (`log-ei=0.01`), or `ucb=BETA`; the
    /// form `bbk-cli run --acquisition` and the wheel's `acquisition=` take.
    ///
    /// ```
    /// use bbk_core::acquisition::Acquisition;
    /// assert_eq!("ucb=4".parse(), Ok(Acquisition::UpperConfidenceBound { beta: 4.0 }));
    /// assert_eq!("log-ei".parse(), Ok(Acquisition::LogExpectedImprovement { xi: 0.0 }));
    /// assert!("ucb".parse::<Acquisition>().is_err());
    /// assert!("ei=-1".parse::<Acquisition>().is_err());
    /// let text = Acquisition::ProbabilityOfImprovement { xi: 0.5 }.to_string();
    /// assert_eq!(text.parse(), Ok(Acquisition::ProbabilityOfImprovement { xi: 0.5 }));
    /// ```
    ///
    /// # Errors
    /// [`Error::UnknownName`] for an unknown name or a value that is not a number,
    /// [`Error::InvalidParameter`] for a negative or non-finite one.
    fn from_str(text: &str) -> Result<Self> {
        let text = text.trim();
        let unknown = || Error::UnknownName {
            what: "acquisition",
            name: text.to_string(),
            known: ACQUISITION_NAMES.to_string(),
        };
        let (name, value) = match text.split_once('=') {
            Some((name, value)) => (
                name.trim(),
                Some(value.trim().parse::<f64>().map_err(|_| unknown())?),
            ),
            None => (text, None),
        };
        let margin = value.unwrap_or(0.0);
        let acquisition = match name.to_ascii_lowercase().as_str() {
            "log-ei" | "logei" => Self::LogExpectedImprovement { xi: margin },
            "ei" => Self::ExpectedImprovement { xi: margin },
            "pi" => Self::ProbabilityOfImprovement { xi: margin },
            "ucb" => Self::UpperConfidenceBound {
                beta: value.ok_or_else(unknown)?,
            },
            _ => return Err(unknown()),
        };
        acquisition.validate()?;
        Ok(acquisition)
    }
}

impl std::fmt::Display for Acquisition {
    /// The text [`Acquisition::from_str`](std::str::FromStr) reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (name, value) = match *self {
            Self::LogExpectedImprovement { xi } => ("log-ei", xi),
            Self::ExpectedImprovement { xi } => ("ei", xi),
            Self::ProbabilityOfImprovement { xi } => ("pi", xi),
            Self::UpperConfidenceBound { beta } => return write!(f, "ucb={beta}"),
        };
        if value == 0.0 {
            f.write_str(name)
        } else {
            write!(f, "{name}={value}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_coefficients() {
        assert_eq!(SERIES[0].to_bits(), (-3.0f64).to_bits());
        assert_eq!(SERIES[1].to_bits(), 15.0f64.to_bits());
        assert_eq!(SERIES[2].to_bits(), (-105.0f64).to_bits());
    }

    #[test]
    fn regimes_join_continuously() {
        // Across z = −1 and z = −15 the two formulas agree to a few ulp of ln h.
        for z0 in [-1.0f64, Z_ASYMPTOTIC] {
            let below = log_h(z0 - 1e-12);
            let at = log_h(z0);
            let above = log_h(z0 + 1e-12);
            assert!(below < at && at < above, "{below} {at} {above}");
            assert!((above - below).abs() < 1e-10 * (1.0 + z0.abs()));
        }
    }
}
