//! The initial design: the points a search evaluates before its model is used.
//!
//! A Latin hypercube of n points cuts every coordinate's range into n equal strata and puts exactly
//! one point in each stratum of each coordinate, the strata paired across coordinates by independent
//! random permutations and each point placed uniformly inside its cell (McKay, Beckman & Conover 1979,
//! "A comparison of three methods for selecting values of input variables in the analysis of output
//! from a computer code", Technometrics 21(2)). Every coordinate is then spread over its whole range,
//! which n independent uniform draws are not; and the design comes from the run's seed, so two runs
//! start from different designs and their searches are independent (docs/method.md, "The initial
//! design").

use std::fmt;
use std::str::FromStr;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the initial points are placed in the box, and how many there are.
///
/// Written as text (`bbk-cli run --initial-design`, the wheel's `initial_design=`) as
/// `latin-hypercube:N` or `uniform:N`:
///
/// ```
/// use bbk_core::bo::InitialDesign;
///
/// let design: InitialDesign = "latin-hypercube:6".parse().unwrap();
/// assert_eq!(design, InitialDesign::LatinHypercube { points: 6 });
/// assert_eq!(design.to_string(), "latin-hypercube:6");
/// assert_eq!("uniform:1".parse::<InitialDesign>().unwrap().points(), 1);
/// assert!("sobol:4".parse::<InitialDesign>().unwrap_err().to_string().contains("`sobol:4`"));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialDesign {
    /// `points` (≥ 1) independent uniform draws in the box, drawn one per ask (the paper's design,
    /// with 1 point).
    Uniform {
        /// How many.
        points: usize,
    },
    /// A Latin hypercube of `points` (≥ 1) points, drawn whole at the first ask and handed out in
    /// order.
    LatinHypercube {
        /// How many.
        points: usize,
    },
}

impl InitialDesign {
    /// Number of points of the design.
    pub fn points(self) -> usize {
        match self {
            Self::Uniform { points } | Self::LatinHypercube { points } => points,
        }
    }

    /// The same kind of design with `points` points.
    pub fn with_points(self, points: usize) -> Self {
        match self {
            Self::Uniform { .. } => Self::Uniform { points },
            Self::LatinHypercube { .. } => Self::LatinHypercube { points },
        }
    }

    /// The kind's name as text writes it.
    pub fn kind(self) -> &'static str {
        match self {
            Self::Uniform { .. } => "uniform",
            Self::LatinHypercube { .. } => "latin-hypercube",
        }
    }
}

impl fmt::Display for InitialDesign {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind(), self.points())
    }
}

impl FromStr for InitialDesign {
    type Err = Error;

    /// `latin-hypercube:N` or `uniform:N` with N ≥ 1 (`lhs:N` is accepted for the former).
    fn from_str(text: &str) -> Result<Self> {
        let invalid = || Error::UnknownName {
            what: "initial design",
            name: text.to_string(),
            known: "latin-hypercube:N (or lhs:N) or uniform:N, with N a whole number >= 1"
                .to_string(),
        };
        let (kind, points) = text.trim().split_once(':').ok_or_else(invalid)?;
        let points: usize = points.trim().parse().map_err(|_| invalid())?;
        if points == 0 {
            return Err(invalid());
        }
        match kind.trim() {
            "latin-hypercube" | "lhs" => Ok(Self::LatinHypercube { points }),
            "uniform" => Ok(Self::Uniform { points }),
            _ => Err(invalid()),
        }
    }
}

/// A Latin hypercube of `points` points in `bounds`, row-major (`points × bounds.len()` values).
///
/// The random draws, in order: for each coordinate a Fisher–Yates shuffle of the strata (`points − 1`
/// draws), then for each point and coordinate one uniform offset inside its stratum. Each value lies in
/// `[lower, upper)` of its coordinate.
///
/// ```
/// use bbk_core::bo::latin_hypercube;
/// use rand::SeedableRng;
///
/// let design = latin_hypercube(&[(0.0, 1.0), (-5.0, 5.0)], 4, &mut rand_pcg::Pcg64::seed_from_u64(1));
/// // One point in each quarter of every coordinate's range.
/// let mut strata: Vec<usize> = design.chunks(2).map(|p| (p[0] * 4.0) as usize).collect();
/// strata.sort();
/// assert_eq!(strata, [0, 1, 2, 3]);
/// ```
pub fn latin_hypercube<R: Rng + ?Sized>(
    bounds: &[(f64, f64)],
    points: usize,
    rng: &mut R,
) -> Vec<f64> {
    let dim = bounds.len();
    let mut strata: Vec<Vec<usize>> = Vec::with_capacity(dim);
    for _ in 0..dim {
        let mut order: Vec<usize> = (0..points).collect();
        for i in (1..points).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        strata.push(order);
    }
    let mut design = Vec::with_capacity(points * dim);
    for point in 0..points {
        for (d, &(lower, upper)) in bounds.iter().enumerate() {
            let u: f64 = rng.random_range(0.0..1.0);
            let fraction = (strata[d][point] as f64 + u) / points as f64;
            // Rounding can put lower + width·fraction on `upper` itself; the box is half-open.
            let value = lower + (upper - lower) * fraction;
            design.push(if value < upper {
                value
            } else {
                upper.next_down()
            });
        }
    }
    design
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;

    proptest! {
        /// Every coordinate has exactly one point in each of its `points` strata, and every value lies
        /// in the box.
        #[test]
        fn every_stratum_of_every_coordinate_holds_exactly_one_point(
            seed in any::<u64>(),
            points in 1_usize..40,
            bounds in proptest::collection::vec((-1e3_f64..1e3, 1e-3_f64..1e3), 1..8),
        ) {
            let bounds: Vec<(f64, f64)> = bounds.iter().map(|&(lo, w)| (lo, lo + w)).collect();
            let design = latin_hypercube(&bounds, points, &mut rand_pcg::Pcg64::seed_from_u64(seed));
            prop_assert_eq!(design.len(), points * bounds.len());
            for (d, &(lower, upper)) in bounds.iter().enumerate() {
                let mut seen = vec![false; points];
                for point in design.chunks_exact(bounds.len()) {
                    let x = point[d];
                    prop_assert!(lower <= x && x < upper, "{x} outside [{lower}, {upper})");
                    // The stratum from the value, allowing for the rounding of lower + width·fraction.
                    let fraction = (x - lower) / (upper - lower) * points as f64;
                    let stratum = (fraction.floor() as usize).min(points - 1);
                    let near_edge = (fraction - fraction.round()).abs() < 1e-9;
                    if !near_edge {
                        prop_assert!(!seen[stratum], "stratum {stratum} of coordinate {d} twice");
                        seen[stratum] = true;
                    }
                }
            }
        }
    }

    /// The strata are paired at random: over many designs each of the n! pairings of two coordinates'
    /// strata appears (here n = 3, 6 pairings, each with probability 1/6; 600 designs miss one with
    /// probability below 6·(5/6)^600 ≈ 1e-47).
    #[test]
    fn strata_are_paired_by_independent_permutations() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut pairings = std::collections::BTreeSet::new();
        for _ in 0..600 {
            let design = latin_hypercube(&[(0.0, 1.0), (0.0, 1.0)], 3, &mut rng);
            let mut pairs: Vec<(usize, usize)> = design
                .chunks_exact(2)
                .map(|p| ((p[0] * 3.0) as usize, (p[1] * 3.0) as usize))
                .collect();
            pairs.sort_unstable();
            pairings.insert(pairs);
        }
        assert_eq!(pairings.len(), 6);
    }

    /// The offset inside a cell is uniform: the mean of a one-point design's coordinate over many seeds
    /// is the box centre (a constant offset, say the cell centre, would give exactly 0.5 every time; the
    /// bound is 5 standard errors of a uniform mean, 5·(1/√12)/√4000 ≈ 0.023).
    #[test]
    fn points_are_uniform_inside_their_cells() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let values: Vec<f64> = (0..4000)
            .map(|_| latin_hypercube(&[(0.0, 1.0)], 1, &mut rng)[0])
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert!((mean - 0.5).abs() < 0.023, "mean {mean}");
        let spread = values
            .iter()
            .filter(|&&v| !(0.25..0.75).contains(&v))
            .count();
        assert!(
            (1800..2200).contains(&spread),
            "{spread} of 4000 outside the middle half"
        );
    }

    #[test]
    fn text_round_trips_and_bad_text_names_the_problem() {
        for design in [
            InitialDesign::Uniform { points: 1 },
            InitialDesign::LatinHypercube { points: 12 },
        ] {
            assert_eq!(
                design.to_string().parse::<InitialDesign>().expect("parses"),
                design
            );
        }
        assert_eq!(
            "lhs:3".parse::<InitialDesign>().expect("parses"),
            InitialDesign::LatinHypercube { points: 3 }
        );
        for text in [
            "latin-hypercube",
            "latin-hypercube:0",
            "uniform:-1",
            "halton:5",
        ] {
            let message = text
                .parse::<InitialDesign>()
                .expect_err("refused")
                .to_string();
            assert!(
                message.contains(&format!("`{text}`")) && message.contains("latin-hypercube:N"),
                "{text}: {message}"
            );
        }
    }
}
