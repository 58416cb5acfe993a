//! A trust region for the acquisition's maximisation, in the manner of TuRBO (Eriksson et al. 2019,
//! "Scalable Global Optimization via Local Bayesian Optimization", NeurIPS).
//!
//! The acquisition is maximised over a box around the best evaluated θ instead of the whole box. Its
//! side, a fraction L of every dimension's width, doubles after `successes` model-based evaluations in a
//! row that improved on the best and halves after `failures` in a row that did not. When L falls below
//! `min_side` it starts again at `initial_side` (TuRBO restarts with a new design; here the data are kept,
//! because every episode is expensive and the GP can still use them).
//!
//! Two departures from TuRBO, both because the kernel need not be a kernel on θ:
//! * the region's shape is the box's, not stretched by ARD length-scales (the behaviour kernel has none);
//! * while every value is the same (the −500 plateau at the start of mountain car and acrobot) there is
//!   no region: the best θ is then an arbitrary one, and shrinking around it would stop the exploration
//!   that has to find the first return that differs.
//!
//! The state is a function of the sequence of observed values, so it is recomputed from them at each ask
//! and a restored optimiser has the region of the uninterrupted one without saving anything.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The settings of the trust region ([`BayesOptConfig::with_trust_region`](super::BayesOptConfig::with_trust_region)).
///
/// The defaults are TuRBO-1's (Eriksson et al. 2019, §3 and its reference code): L starts at 0.8 of the
/// box, lies in [0.5⁷, 1.6], doubles after 3 successes and halves after max(4, d) failures.
///
/// ```
/// use bbk_core::bo::TrustRegion;
/// let region = TrustRegion::default();
/// assert_eq!(region.failures_for(2), 4);
/// assert_eq!(region.failures_for(9), 9);
/// assert!(TrustRegion { initial_side: 2.0, ..region }.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TrustRegion {
    /// The side at the start and after a restart, as a fraction of the box's width (in (0, max_side]).
    pub initial_side: f64,
    /// Below this side the region restarts (in (0, initial_side)).
    pub min_side: f64,
    /// The largest side (≥ initial_side; sides above 1 still end at the box).
    pub max_side: f64,
    /// Improvements in a row that double the side (≥ 1).
    pub successes: usize,
    /// Evaluations without improvement in a row that halve the side; `None` for max(4, d).
    pub failures: Option<usize>,
}

impl TrustRegion {
    /// TuRBO-1's settings ([`TrustRegion::default`]).
    pub const TURBO: Self = Self {
        initial_side: 0.8,
        min_side: 0.0078125, // 0.5⁷
        max_side: 1.6,
        successes: 3,
        failures: None,
    };
}

impl Default for TrustRegion {
    fn default() -> Self {
        Self::TURBO
    }
}

/// An improvement must exceed the best by this much relative to max(|best|, 1) (TuRBO's 1e-3 of |best|,
/// kept from vanishing near zero).
const IMPROVEMENT: f64 = 1e-3;

impl TrustRegion {
    /// The failures that halve the side in `dim` dimensions.
    pub fn failures_for(&self, dim: usize) -> usize {
        self.failures.unwrap_or_else(|| dim.max(4))
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the setting out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.max_side.is_finite() && self.max_side > 0.0) {
            return bad(
                "trust_region.max_side",
                self.max_side,
                "must be finite and > 0",
            );
        }
        if !(self.initial_side > 0.0 && self.initial_side <= self.max_side) {
            return bad(
                "trust_region.initial_side",
                self.initial_side,
                "must be > 0 and <= max_side",
            );
        }
        if !(self.min_side > 0.0 && self.min_side < self.initial_side) {
            return bad(
                "trust_region.min_side",
                self.min_side,
                "must be > 0 and < initial_side",
            );
        }
        if self.successes == 0 {
            return bad("trust_region.successes", 0.0, "must be >= 1");
        }
        if self.failures == Some(0) {
            return bad("trust_region.failures", 0.0, "must be >= 1");
        }
        Ok(())
    }

    /// The side after the observed `values` (in order), of which the first `initial` were the initial
    /// design, in `dim` dimensions; `None` while every value is the same (no region).
    pub fn side(&self, values: &[f64], initial: usize, dim: usize) -> Option<f64> {
        let first = *values.first()?;
        if values.iter().all(|v| v.to_bits() == first.to_bits()) {
            return None;
        }
        let initial = initial.clamp(1, values.len());
        let mut best = values[..initial]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let failures = self.failures_for(dim);
        let (mut side, mut up, mut down) = (self.initial_side, 0, 0);
        for &value in &values[initial..] {
            if value > best + IMPROVEMENT * best.abs().max(1.0) {
                (up, down) = (up + 1, 0);
            } else {
                (up, down) = (0, down + 1);
            }
            best = best.max(value);
            if up == self.successes {
                (side, up) = ((2.0 * side).min(self.max_side), 0);
            } else if down == failures {
                (side, down) = (side / 2.0, 0);
                if side < self.min_side {
                    side = self.initial_side;
                }
            }
        }
        Some(side)
    }

    /// The region of side `side` around `center` inside `bounds`: each dimension `center ± side/2 ·
    /// width`, cut at the box.
    pub fn region(side: f64, center: &[f64], bounds: &[(f64, f64)]) -> Vec<(f64, f64)> {
        center
            .iter()
            .zip(bounds)
            .map(|(&c, &(lower, upper))| {
                let half = 0.5 * side * (upper - lower);
                let (lo, hi) = ((c - half).max(lower), (c + half).min(upper));
                // A centre on the boundary with a tiny side still leaves DIRECT a cell to divide.
                if hi > lo { (lo, hi) } else { (lower, upper) }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region() -> TrustRegion {
        TrustRegion::default()
    }

    #[test]
    fn no_region_while_every_value_is_the_same() {
        assert_eq!(region().side(&[], 3, 2), None);
        assert_eq!(region().side(&[-500.0; 20], 3, 2), None);
        assert_eq!(region().side(&[-500.0, -500.0, -499.0], 3, 2), Some(0.8));
    }

    #[test]
    fn three_improvements_double_and_four_failures_halve() {
        // Design [0, 1, 2] (best 2), then improvements 3, 4, 5: doubled to 1.6 (the maximum).
        let up = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(region().side(&up, 3, 2), Some(1.6));
        assert_eq!(
            region().side(&up[..5], 3, 2),
            Some(0.8),
            "two are not enough"
        );
        // Four without improvement halve; a gain below 1e-3·max(|best|, 1) is no improvement.
        let down = [0.0, 1.0, 2.0, 2.0005, 1.0, 0.0, 2.0];
        assert_eq!(region().side(&down, 3, 2), Some(0.4));
        // In 6 dimensions the failures are 6.
        assert_eq!(region().side(&down, 3, 6), Some(0.8));
    }

    #[test]
    fn an_improvement_resets_the_failure_count() {
        let values = [0.0, 1.0, 2.0, 1.0, 1.0, 1.0, 3.0, 1.0, 1.0, 1.0];
        assert_eq!(region().side(&values, 3, 2), Some(0.8));
    }

    #[test]
    fn below_the_minimum_side_the_region_restarts() {
        // 7 halvings from 0.8 reach 0.00625 < 0.5⁷ = 0.0078125: the side is back to 0.8; 6 leave 0.0125.
        let mut values = vec![0.0, 1.0, 2.0];
        values.extend(std::iter::repeat_n(0.0, 24));
        assert_eq!(region().side(&values, 3, 2), Some(0.8 / 64.0));
        values.extend(std::iter::repeat_n(0.0, 4));
        assert_eq!(region().side(&values, 3, 2), Some(0.8));
    }

    #[test]
    fn the_region_is_cut_at_the_box() {
        let bounds = [(-5.0, 5.0), (0.0, 1.0)];
        let got = TrustRegion::region(0.4, &[4.5, 0.5], &bounds);
        assert_eq!(got, vec![(2.5, 5.0), (0.3, 0.7)]);
        assert_eq!(
            TrustRegion::region(2.0, &[0.0, 0.5], &bounds),
            bounds.to_vec()
        );
    }

    #[test]
    fn settings_out_of_range_are_named() {
        let cases = [
            (
                TrustRegion {
                    initial_side: 0.0,
                    ..region()
                },
                "trust_region.initial_side",
            ),
            (
                TrustRegion {
                    min_side: 0.9,
                    ..region()
                },
                "trust_region.min_side",
            ),
            (
                TrustRegion {
                    max_side: f64::NAN,
                    ..region()
                },
                "trust_region.max_side",
            ),
            (
                TrustRegion {
                    successes: 0,
                    ..region()
                },
                "trust_region.successes",
            ),
            (
                TrustRegion {
                    failures: Some(0),
                    ..region()
                },
                "trust_region.failures",
            ),
        ];
        for (settings, name) in cases {
            match settings.validate() {
                Err(Error::InvalidParameter { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(region().validate().is_ok());
    }
}
