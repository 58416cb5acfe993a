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
//! Deterministic: no randomness, and the same objective gives the same iterates.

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

/// Where a run ended.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LbfgsResult {
    pub x: Vec<f64>,
    /// Objective at `x` (`+∞` if no finite value was found).
    pub value: f64,
    pub evaluations: usize,
}

/// Minimises `objective` over the box `[lower, upper]` from `x0` (projected onto the box).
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
        });
    }
    // Correction pairs (s, y, 1/(yᵀs)), oldest first.
    let mut pairs: std::collections::VecDeque<(Vec<f64>, Vec<f64>, f64)> =
        std::collections::VecDeque::with_capacity(settings.memory);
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
        for _ in 0..40 {
            if evaluations >= settings.max_evaluations {
                break;
            }
            for i in 0..d {
                trial[i] = x[i] + step * direction[i];
            }
            project(&mut trial);
            let moved: f64 = (0..d).map(|i| gradient[i] * (trial[i] - x[i])).sum();
            if trial == x {
                break;
            }
            let trial_value = objective(&trial, &mut trial_gradient);
            evaluations += 1;
            // Armijo on the projected step (its first-order decrease is gᵀ(P(x + t·d) − x) ≤ 0).
            if trial_value.is_finite() && trial_value <= value + 1e-4 * moved.min(0.0) {
                accepted = Some(trial_value);
                break;
            }
            step *= 0.5;
        }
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
    })
}

/// Length (in log space, the projected gradient's norm) of the first step of steepest descent.
const FIRST_STEP: f64 = 0.05;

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
        )
        .expect("no interrupt check");
        assert!((result.x[0] - 0.5).abs() < 1e-9, "{:?}", result.x);
        assert!((result.x[1] - 0.25).abs() < 1e-6, "{:?}", result.x);
        let mut f = |x: &[f64], g: &mut [f64]| {
            g.iter_mut().zip(x).for_each(|(g, x)| *g = 2.0 * (x - 5.0));
            x.iter().map(|x| (x - 5.0).powi(2)).sum()
        };
        let corner = minimize_in_box(&mut f, &[0.0, 0.0, 0.0], &[-1.0; 3], &[1.0; 3], SETTINGS)
            .expect("no interrupt check");
        assert_eq!(corner.x, [1.0, 1.0, 1.0]);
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
        let result =
            minimize_in_box(&mut f, &[0.0], &[-10.0], &[10.0], SETTINGS).expect("no interrupt");
        assert!(result.value.is_finite() && result.x[0] <= 1.0 && result.x[0] > 0.9);
    }
}
