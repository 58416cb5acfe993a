//! Paired comparisons of two methods over the same runs: `bbk-cli experiment`'s `paired.csv`.
//!
//! Run r of every method has the same seed (common random numbers, docs/experiments.md), so the runs of
//! two methods pair up, and the difference run by run removes what the runs share (the start states,
//! the episode seeds). For a sample of paired differences d₁…dₙ (b − a):
//!
//! - the mean difference d̄, summed in run order;
//! - a 95 % bootstrap percentile interval: [`BOOTSTRAP_RESAMPLES`] resamples of the n runs with
//!   replacement, the 2.5 % and 97.5 % points of their means (order statistics ⌊0.025·B⌋ and
//!   ⌈0.975·B⌉ − 1, counted from 0);
//! - the two-sided sign-flip (randomisation) test of "no difference": under the null each dᵢ is as
//!   likely to have either sign, and p is the share of sign patterns whose |Σ ± dᵢ| is at least the
//!   observed |Σ dᵢ|. Exact (all 2ⁿ patterns) up to n = [`EXACT_SIGN_FLIP_RUNS`]; beyond, the patterns
//!   are [`RANDOM_SIGN_PATTERNS`] random ones and p = (1 + hits)/(1 + patterns), the usual unbiased
//!   Monte Carlo estimate;
//! - Holm's step-down adjustment over every comparison the file makes ([`holm`]).
//!
//! The random draws come from `bbk_core::random::Pcg64` seeded by the caller, so the same run files
//! give the same bytes.

use bbk_core::random::Pcg64;

/// Bootstrap resamples per interval.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// Up to this many runs the sign-flip test enumerates every pattern (2¹⁶ = 65 536).
pub const EXACT_SIGN_FLIP_RUNS: usize = 16;
/// Random sign patterns of the test beyond [`EXACT_SIGN_FLIP_RUNS`] runs (its p is then within about
/// ±0.004 of the exact one, one standard error at p = 0.5).
pub const RANDOM_SIGN_PATTERNS: usize = 20_000;

/// One paired comparison of method b against method a.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paired {
    /// Number of pairs.
    pub runs: usize,
    /// Mean of a, and of b.
    pub mean_a: f64,
    /// Mean of b.
    pub mean_b: f64,
    /// Mean of b − a.
    pub mean_difference: f64,
    /// The bootstrap interval's ends.
    pub low: f64,
    /// Upper end.
    pub high: f64,
    /// The sign-flip test's two-sided p.
    pub p: f64,
}

/// Compares paired samples `a` and `b` (the same length ≥ 1, run r of each at index r), drawing the
/// bootstrap and, beyond [`EXACT_SIGN_FLIP_RUNS`] runs, the sign patterns from `rng`.
pub fn compare(a: &[f64], b: &[f64], rng: &mut Pcg64) -> Paired {
    debug_assert_eq!(a.len(), b.len());
    let n = a.len();
    let differences: Vec<f64> = b.iter().zip(a).map(|(y, x)| y - x).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (low, high) = bootstrap_interval(&differences, rng);
    Paired {
        runs: n,
        mean_a: mean(a),
        mean_b: mean(b),
        mean_difference: mean(&differences),
        low,
        high,
        p: sign_flip_p(&differences, rng),
    }
}

/// A uniform index below `n` (> 0): the high word of a 64 × 64-bit product (bias below n / 2⁶⁴).
fn below(rng: &mut Pcg64, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

fn bootstrap_interval(differences: &[f64], rng: &mut Pcg64) -> (f64, f64) {
    let n = differences.len();
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| differences[below(rng, n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let lower = BOOTSTRAP_RESAMPLES * 25 / 1000;
    let upper = (BOOTSTRAP_RESAMPLES * 975).div_ceil(1000) - 1;
    (means[lower], means[upper])
}

/// The two-sided sign-flip p of `differences` (see the module documentation).
fn sign_flip_p(differences: &[f64], rng: &mut Pcg64) -> f64 {
    let n = differences.len();
    let observed = differences.iter().sum::<f64>().abs();
    // Sums equal to the observed one up to rounding count as at least as extreme.
    let tolerance = 1e-9 * differences.iter().map(|d| d.abs()).sum::<f64>();
    let signed_sum = |signs: u64| -> f64 {
        differences
            .iter()
            .enumerate()
            .map(|(i, d)| if signs >> i & 1 == 1 { -d } else { *d })
            .sum::<f64>()
    };
    if n <= EXACT_SIGN_FLIP_RUNS {
        let patterns = 1_u64 << n;
        let hits = (0..patterns)
            .filter(|&signs| signed_sum(signs).abs() >= observed - tolerance)
            .count();
        return hits as f64 / patterns as f64;
    }
    let mut hits = 0usize;
    for _ in 0..RANDOM_SIGN_PATTERNS {
        // One random bit per run (n ≤ 64 bits a word; more runs reuse words, each its own draw).
        let sum: f64 = differences
            .chunks(64)
            .map(|chunk| {
                let signs = rng.next_u64();
                chunk
                    .iter()
                    .enumerate()
                    .map(|(i, d)| if signs >> i & 1 == 1 { -d } else { *d })
                    .sum::<f64>()
            })
            .sum();
        if sum.abs() >= observed - tolerance {
            hits += 1;
        }
    }
    (1 + hits) as f64 / (1 + RANDOM_SIGN_PATTERNS) as f64
}

/// Holm's step-down adjustment of `p`: sorted ascending, the k-th smallest (from 0) becomes
/// max over j ≤ k of min(1, (m − j)·p₍ⱼ₎); returned in the input's order.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p[i].total_cmp(&p[j]).then(i.cmp(&j)));
    let mut adjusted = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exact_sign_flip_test_counts_the_patterns_at_least_as_extreme() {
        let mut rng = Pcg64::from_seed(0);
        // d = (1, 2, 3): of the 8 sign patterns only (+,+,+) and (−,−,−) reach |Σ| = 6.
        assert!((sign_flip_p(&[1.0, 2.0, 3.0], &mut rng) - 0.25).abs() < 1e-15);
        // d = (1, 1, 1, −1): |Σ| = 2 is reached by the patterns with three of one sign or four (10 of 16).
        assert!((sign_flip_p(&[1.0, 1.0, 1.0, -1.0], &mut rng) - 10.0 / 16.0).abs() < 1e-15);
        // No difference at all: every pattern ties, p = 1.
        assert!((sign_flip_p(&[0.0; 5], &mut rng) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn the_random_sign_flip_test_agrees_with_the_exact_one() {
        // 17 runs: the exact p over 2¹⁷ patterns, by enumeration here, against the Monte Carlo p of
        // 20 000 patterns (standard error ≤ 0.0036): within 0.015 is over four standard errors.
        let d: Vec<f64> = (0..17).map(|i| ((i * 7) % 5) as f64 - 1.3).collect();
        let observed = d.iter().sum::<f64>().abs();
        let exact = (0..1_u64 << 17)
            .filter(|signs| {
                let s: f64 = d
                    .iter()
                    .enumerate()
                    .map(|(i, v)| if signs >> i & 1 == 1 { -v } else { *v })
                    .sum();
                s.abs() >= observed - 1e-9
            })
            .count() as f64
            / (1_u64 << 17) as f64;
        let estimate = sign_flip_p(&d, &mut Pcg64::from_seed(3));
        assert!((estimate - exact).abs() < 0.015, "{estimate} vs {exact}");
    }

    #[test]
    fn the_bootstrap_interval_matches_normal_theory_for_a_large_sample() {
        // 400 differences, uniform on [0, 1): the mean's standard error is √(1/12)/20 = 0.01443, so the
        // 95 % interval is about ±0.0283. The percentile bootstrap's ends carry Monte Carlo error
        // (10 000 resamples) and the sample's own skew: within 10 % of the half-width.
        let mut draws = Pcg64::from_seed(5);
        let d: Vec<f64> = (0..400).map(|_| draws.next_f64()).collect();
        let mean = d.iter().sum::<f64>() / 400.0;
        let (low, high) = bootstrap_interval(&d, &mut Pcg64::from_seed(6));
        let half = 1.96 * (1.0_f64 / 12.0).sqrt() / 20.0;
        assert!(
            ((mean - low) / half - 1.0).abs() < 0.1,
            "{low} {mean} {half}"
        );
        assert!(
            ((high - mean) / half - 1.0).abs() < 0.1,
            "{high} {mean} {half}"
        );
        // A constant difference has a point interval.
        assert_eq!(
            bootstrap_interval(&[2.5; 7], &mut Pcg64::from_seed(0)),
            (2.5, 2.5)
        );
    }

    #[test]
    fn holm_steps_down_and_keeps_the_order() {
        let adjusted = holm(&[0.01, 0.04, 0.03]);
        let expected = [0.03, 0.06, 0.06];
        for (a, e) in adjusted.iter().zip(expected) {
            assert!((a - e).abs() < 1e-15, "{adjusted:?}");
        }
        assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }

    #[test]
    fn compare_reports_the_means_and_the_difference() {
        let paired = compare(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0], &mut Pcg64::from_seed(1));
        assert_eq!(paired.runs, 3);
        assert!((paired.mean_a - 2.0).abs() < 1e-15 && (paired.mean_b - 4.0).abs() < 1e-15);
        assert!((paired.mean_difference - 2.0).abs() < 1e-15);
        assert!(paired.low >= 1.0 && paired.high <= 3.0 && paired.low <= paired.high);
        assert!((paired.p - 0.25).abs() < 1e-15);
    }
}
