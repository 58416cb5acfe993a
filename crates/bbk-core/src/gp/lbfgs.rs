//! Limited-memory BFGS in a box: the gradient search of the marginal-likelihood fit.
//!
//! The hyper-parameters are searched in log space inside bounds, so the optimiser must respect a box.
//! No well-kept Rust crate does that: argmin's L-BFGS is unconstrained, and the ports of L-BFGS-B on
//! crates.io are young single-author crates. This is the projected variant (Kim, Sra & Dhillon 2010, as
//! used for box-constrained likelihoods): a coordinate at a bound whose gradient points out of the box
//! is held there (the active set); the two-loop recursion gives a quasi-Newton direction in the other
//! coordinates; a backtracking line search along the projected path `P(x + t·d)` accepts a step that
//! decreases the objective sufficiently (Armijo). The problems are small (a few to a few dozen
//! hyper-parameters), so the simple projection suffices where L-BFGS-B's generalised Cauchy point
//! would add little.
//!
//! **Warm curvature.** A run may start from the correction pairs another run ended with
//! ([`LbfgsResult::pairs`]): a refit after one more observation faces nearly the same likelihood, and
//! its quasi-Newton model from the last fit makes the first step nearly right, where steepest descent
//! from the last optimum overshoots by one to two orders of magnitude and then rebuilds the model
//! over many small steps (at n = 500, d = 5: 9–21 evaluations a warm SE refit instead of 2–5). A
//! model that has gone stale shows itself at once: if its first step is rejected, the carried pairs
//! are dropped and the run goes on as a cold one.
//!
//! Deterministic: no randomness, and the same objective and pairs give the same iterates.

use crate::error::Result;

/// Settings of one run.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LbfgsSettings {
    /// Objective evaluations allowed (each also gives the gradient).
    pub max_evaluations: usize,
    /// Stop when an accepted step lowers the objective by at most `relative_tolerance·max(|f|, 1)`.
    pub relative_tolerance: f64,
    /// Stop when the projected gradient's largest entry is at most this (scipy's `pgtol`).
    pub gradient_tolerance: f64,
    /// Correction pairs kept.
    pub memory: usize,
}

/// One correction pair of the quasi-Newton model: a step `s` and the change `y` of the gradient along
/// it (`sᵀy > 0`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct CorrectionPair {
    pub s: Vec<f64>,
    pub y: Vec<f64>,
}

/// Where a run ended.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LbfgsResult {
    pub x: Vec<f64>,
    /// Objective at `x` (`+∞` if no finite value was found).
    pub value: f64,
    pub evaluations: usize,
    /// The model's correction pairs at the end, oldest first, for a later run to start from.
    pub pairs: Vec<CorrectionPair>,
}

/// Minimises `objective` over the box `[lower, upper]` from `x0` (projected onto the box), starting
/// the quasi-Newton model from `warm_pairs` (empty for a cold start; pairs of another dimension, or
/// with `sᵀy ≤ 0`, are ignored; at most `settings.memory` of the newest are used).
/// `objective(x, gradient)` returns the value and fills the gradient; a non-finite value marks a point
/// the objective cannot be evaluated at (the line search backs away from it).
///
/// # Errors
/// Only an interrupt ([`crate::interrupt`]), polled once per iteration.
pub(crate) fn minimize_in_box(
    objective: &mut impl FnMut(&[f64], &mut [f64]) -> f64,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    settings: LbfgsSettings,
    warm_pairs: &[CorrectionPair],
) -> Result<LbfgsResult> {
    let d = x0.len();
    let project = |x: &mut [f64]| {
        for ((v, &lo), &hi) in x.iter_mut().zip(lower).zip(upper) {
            *v = v.clamp(lo, hi);
        }
    };
    let mut x = x0.to_vec();
    project(&mut x);
    let mut gradient = vec![0.0; d];
    let mut value = objective(&x, &mut gradient);
    let mut evaluations = 1;
    if !value.is_finite() {
        return Ok(LbfgsResult {
            x,
            value: f64::INFINITY,
            evaluations,
            pairs: Vec::new(),
        });
    }
    // Correction pairs (s, y, 1/(yᵀs)), oldest first.
    let mut pairs: std::collections::VecDeque<(Vec<f64>, Vec<f64>, f64)> =
        std::collections::VecDeque::with_capacity(settings.memory);
    let usable = warm_pairs
        .iter()
        .filter(|p| p.s.len() == d && p.y.len() == d)
        .filter_map(|p| {
            let sy = dot(&p.s, &p.y);
            (sy > 0.0 && sy.is_finite()).then(|| (p.s.clone(), p.y.clone(), 1.0 / sy))
        })
        .collect::<Vec<_>>();
    pairs.extend(usable.into_iter().rev().take(settings.memory).rev());
    // True until the first accepted step of a run that started from carried pairs.
    let mut carried = !pairs.is_empty();
    let mut direction = vec![0.0; d];
    let mut trial = vec![0.0; d];
    let mut trial_gradient = vec![0.0; d];
    let mut coefficients = vec![0.0; settings.memory];

    while evaluations < settings.max_evaluations {
        crate::interrupt::poll()?;
        // The active set: at a bound, with the descent direction pointing out of the box.
        let active: Vec<bool> = (0..d)
            .map(|i| {
                (x[i] <= lower[i] && gradient[i] > 0.0) || (x[i] >= upper[i] && gradient[i] < 0.0)
            })
            .collect();
        let projected_norm = (0..d)
            .filter(|&i| !active[i])
            .map(|i| gradient[i].abs())
            .fold(0.0, f64::max);
        if projected_norm <= settings.gradient_tolerance {
            break;
        }

        // Two-loop recursion on the free coordinates: direction = −H·g.
        for i in 0..d {
            direction[i] = if active[i] { 0.0 } else { gradient[i] };
        }
        for (k, (s, y, rho)) in pairs.iter().enumerate().rev() {
            let a = rho * dot_free(s, &direction, &active);
            coefficients[k] = a;
            axpy_free(-a, y, &mut direction, &active);
        }
        if let Some((s, y, _)) = pairs.back() {
            let (sy, yy) = (dot_free(s, y, &active), dot_free(y, y, &active));
            if sy > 0.0 && yy > 0.0 {
                direction.iter_mut().for_each(|v| *v *= sy / yy);
            }
        }
        for (k, (s, y, rho)) in pairs.iter().enumerate() {
            let b = rho * dot_free(y, &direction, &active);
            axpy_free(coefficients[k] - b, s, &mut direction, &active);
        }
        direction.iter_mut().for_each(|v| *v = -*v);
        let slope = dot(&gradient, &direction);
        if slope >= 0.0 || !slope.is_finite() {
            // Not a descent direction (curvature information gone stale): steepest descent, afresh.
            pairs.clear();
            for i in 0..d {
                direction[i] = if active[i] { 0.0 } else { -gradient[i] };
            }
        }

        // Backtracking along the projected path. Steepest descent has no natural length, so the first
        // step of a run moves at most FIRST_STEP in log space: from a warm start (the last fit's
        // optimum, nearly right) a longer step overshoots and backtracking spends an evaluation per
        // halving; from a cold start the short step is accepted at once and the next one is scaled by
        // the curvature it measured.
        let mut step = if pairs.is_empty() {
            (FIRST_STEP / projected_norm).min(1.0)
        } else {
            1.0
        };
        let mut accepted = None;
        let mut stale = false;
        for _ in 0..40 {
            if evaluations >= settings.max_evaluations {
                break;
            }
            for i in 0..d {
                trial[i] = x[i] + step * direction[i];
            }
            project(&mut trial);
            let moved: f64 = (0..d).map(|i| gradient[i] * (trial[i] - x[i])).sum();
            // A descent step whose first-order decrease is below the tolerance cannot lower the
            // objective by more than the tolerance, nor by more than its rounding noise (at n = 500 the
            // likelihood's last digits vary by 1e-5 from one step of 1e-10 to the next, where the
            // tolerance asks for 2e-5): converged. (A projected step can point uphill, `moved > 0`; it
            // is shortened until it does not.)
            let negligible =
                moved <= 0.0 && -moved <= settings.relative_tolerance * value.abs().max(1.0);
            if trial == x || negligible {
                break;
            }
            let trial_value = objective(&trial, &mut trial_gradient);
            evaluations += 1;
            // Armijo on the projected step (its first-order decrease is gᵀ(P(x + t·d) − x) ≤ 0).
            if trial_value.is_finite() && trial_value <= value + 1e-4 * moved.min(0.0) {
                accepted = Some(trial_value);
                break;
            }
            if carried {
                stale = true;
                break;
            }
            step *= backtracking_factor(value, moved, trial_value);
        }
        if stale {
            // The carried model's first step failed: forget it and go on from steepest descent.
            pairs.clear();
            carried = false;
            continue;
        }
        carried = false;
        let Some(new_value) = accepted else {
            break;
        };
        let s: Vec<f64> = (0..d).map(|i| trial[i] - x[i]).collect();
        let y: Vec<f64> = (0..d).map(|i| trial_gradient[i] - gradient[i]).collect();
        let sy = dot(&s, &y);
        // Keep a pair only with positive curvature, so that H stays positive definite.
        if sy > 1e-10 * dot(&y, &y).max(f64::MIN_POSITIVE) {
            if pairs.len() == settings.memory {
                pairs.pop_front();
            }
            pairs.push_back((s, y, 1.0 / sy));
        }
        let decrease = value - new_value;
        x.copy_from_slice(&trial);
        gradient.copy_from_slice(&trial_gradient);
        value = new_value;
        if decrease <= settings.relative_tolerance * value.abs().max(1.0) {
            break;
        }
    }
    Ok(LbfgsResult {
        x,
        value,
        evaluations,
        pairs: pairs
            .into_iter()
            .map(|(s, y, _)| CorrectionPair { s, y })
            .collect(),
    })
}

/// Length (in log space, the projected gradient's norm) of the first step of steepest descent.
const FIRST_STEP: f64 = 0.05;

/// The factor by which a rejected step shrinks: the minimiser of the parabola through the objective at
/// the start (`value`), its first-order change along the step (`moved`, negative) and the rejected
/// value, kept in [0.01, 0.5] (Nocedal & Wright, *Numerical Optimization*, 2nd ed., §3.5, whose
/// safeguard is [0.1, 0.5]; a warm start's first step of steepest descent overshoots a nearby minimum
/// by a factor 10–100, so the lower end is lower). A point that could not be evaluated, or a step
/// along which the parabola has no minimum, is halved.
fn backtracking_factor(value: f64, moved: f64, trial_value: f64) -> f64 {
    let curvature = trial_value - value - moved;
    if !trial_value.is_finite() || moved >= 0.0 || curvature <= 0.0 {
        return 0.5;
    }
    (-moved / (2.0 * curvature)).clamp(0.01, 0.5)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn dot_free(a: &[f64], b: &[f64], active: &[bool]) -> f64 {
    a.iter()
        .zip(b)
        .zip(active)
        .filter(|(_, active)| !**active)
        .map(|((x, y), _)| x * y)
        .sum()
}

fn axpy_free(a: f64, x: &[f64], y: &mut [f64], active: &[bool]) {
    for ((yi, xi), active) in y.iter_mut().zip(x).zip(active) {
        if !active {
            *yi += a * xi;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SETTINGS: LbfgsSettings = LbfgsSettings {
        max_evaluations: 2000,
        relative_tolerance: 1e-15,
        gradient_tolerance: 1e-10,
        memory: 10,
    };

    fn rosenbrock(x: &[f64], g: &mut [f64]) -> f64 {
        let (a, b) = (x[0], x[1]);
        g[0] = -400.0 * a * (b - a * a) - 2.0 * (1.0 - a);
        g[1] = 200.0 * (b - a * a);
        100.0 * (b - a * a).powi(2) + (1.0 - a).powi(2)
    }

    #[test]
    fn finds_rosenbrocks_minimum_inside_the_box() {
        let result = minimize_in_box(
            &mut rosenbrock,
            &[-1.2, 1.0],
            &[-2.0, -2.0],
            &[2.0, 2.0],
            SETTINGS,
            &[],
        )
        .expect("no interrupt check");
        assert!(result.value < 1e-12, "f = {}", result.value);
        assert!((result.x[0] - 1.0).abs() < 1e-6 && (result.x[1] - 1.0).abs() < 1e-6);
        // A quasi-Newton method needs far fewer evaluations than the simplex search (about 200 here).
        assert!(
            result.evaluations < 120,
            "{} evaluations",
            result.evaluations
        );
    }

    #[test]
    fn stops_on_the_bounds_when_the_minimum_is_outside() {
        // Minimum of Rosenbrock in [-2, 0.5]²: on the edge a = 0.5 (b = 0.25).
        let result = minimize_in_box(
            &mut rosenbrock,
            &[-1.2, 1.0],
            &[-2.0, -2.0],
            &[0.5, 0.5],
            SETTINGS,
            &[],
        )
        .expect("no interrupt check");
        assert!((result.x[0] - 0.5).abs() < 1e-9, "{:?}", result.x);
        assert!((result.x[1] - 0.25).abs() < 1e-6, "{:?}", result.x);
        let mut f = |x: &[f64], g: &mut [f64]| {
            g.iter_mut().zip(x).for_each(|(g, x)| *g = 2.0 * (x - 5.0));
            x.iter().map(|x| (x - 5.0).powi(2)).sum()
        };
        let corner = minimize_in_box(
            &mut f,
            &[0.0, 0.0, 0.0],
            &[-1.0; 3],
            &[1.0; 3],
            SETTINGS,
            &[],
        )
        .expect("no interrupt check");
        assert_eq!(corner.x, [1.0, 1.0, 1.0]);
    }

    /// An ill-conditioned quadratic in 5 dimensions (curvatures 1 to 10⁴) with its minimum at `centre`.
    fn valley(centre: [f64; 5]) -> impl FnMut(&[f64], &mut [f64]) -> f64 {
        move |x: &[f64], g: &mut [f64]| {
            let mut f = 0.0;
            for i in 0..5 {
                let c = 10f64.powi(i as i32);
                let e = x[i] - centre[i];
                g[i] = c * e;
                f += 0.5 * c * e * e;
            }
            f
        }
    }

    const WARM: LbfgsSettings = LbfgsSettings {
        max_evaluations: 500,
        relative_tolerance: 1e-12,
        gradient_tolerance: 1e-8,
        memory: 10,
    };

    #[test]
    fn a_run_started_from_the_last_runs_curvature_converges_in_a_few_evaluations() {
        // A refit's situation: the last run converged near 0; the objective's minimum has since moved a
        // little, and the new run starts at the old optimum.
        let (lower, upper) = ([-10.0; 5], [10.0; 5]);
        let first = minimize_in_box(&mut valley([0.0; 5]), &[3.0; 5], &lower, &upper, WARM, &[])
            .expect("no interrupt");
        assert!(!first.pairs.is_empty());
        let moved = [1e-3, -2e-3, 1e-3, 5e-4, -1e-3];
        let cold = minimize_in_box(&mut valley(moved), &first.x, &lower, &upper, WARM, &[])
            .expect("no interrupt");
        let warm = minimize_in_box(
            &mut valley(moved),
            &first.x,
            &lower,
            &upper,
            WARM,
            &first.pairs,
        )
        .expect("no interrupt");
        // The runs stop once a step gains at most 1e-12 (`relative_tolerance` · max(|f|, 1)).
        for result in [&cold, &warm] {
            assert!(result.value < 1e-10, "f = {}", result.value);
        }
        // Measured: cold 26 evaluations, warm 7 (to a gain of 1e-12 from 5e-3).
        assert!(
            warm.evaluations <= 10 && 3 * warm.evaluations < cold.evaluations,
            "warm {} evaluations, cold {}",
            warm.evaluations,
            cold.evaluations
        );
    }

    #[test]
    fn curvature_that_no_longer_fits_is_dropped_and_the_run_still_converges() {
        // Pairs learned on curvatures 1..10⁴, carried to a function whose curvatures are reversed
        // (10⁴..1): the first quasi-Newton step overshoots along the first axis by a factor of 10⁴.
        let (lower, upper) = ([-10.0; 5], [10.0; 5]);
        let learned = minimize_in_box(&mut valley([0.0; 5]), &[3.0; 5], &lower, &upper, WARM, &[])
            .expect("no interrupt");
        let mut reversed = |x: &[f64], g: &mut [f64]| {
            let mut f = 0.0;
            for i in 0..5 {
                let c = 10f64.powi(4 - i as i32);
                g[i] = c * (x[i] - 1.0);
                f += 0.5 * c * (x[i] - 1.0) * (x[i] - 1.0);
            }
            f
        };
        let result = minimize_in_box(
            &mut reversed,
            &[0.5; 5],
            &lower,
            &upper,
            WARM,
            &learned.pairs,
        )
        .expect("no interrupt");
        assert!(result.value < 1e-10, "f = {}", result.value);
        assert!(
            result.x.iter().all(|v| (v - 1.0).abs() < 1e-6),
            "{:?}",
            result.x
        );
        // Pairs of another dimension are ignored.
        let other = [CorrectionPair {
            s: vec![1.0],
            y: vec![1.0],
        }];
        let plain = minimize_in_box(&mut reversed, &[0.5; 5], &lower, &upper, WARM, &[])
            .expect("no interrupt");
        let ignored = minimize_in_box(&mut reversed, &[0.5; 5], &lower, &upper, WARM, &other)
            .expect("no interrupt");
        assert_eq!(plain, ignored);
    }

    #[test]
    fn backs_away_from_points_it_cannot_evaluate() {
        // Undefined (+∞) for x > 1: the minimum of (x − 3)² on the defined part is at 1.
        let mut f = |x: &[f64], g: &mut [f64]| {
            g[0] = 2.0 * (x[0] - 3.0);
            if x[0] > 1.0 {
                f64::INFINITY
            } else {
                (x[0] - 3.0).powi(2)
            }
        };
        let result = minimize_in_box(&mut f, &[0.0], &[-10.0], &[10.0], SETTINGS, &[])
            .expect("no interrupt");
        assert!(result.value.is_finite() && result.x[0] <= 1.0 && result.x[0] > 0.9);
    }
}
