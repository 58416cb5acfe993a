//! Hyper-parameter fitting by maximum marginal likelihood (type-II maximum likelihood).
//!
//! The free hyper-parameters (kernel's, signal variance, noise variance; fixed ones excluded) are
//! searched in log space inside their bounds. Each start runs a bounded Nelder–Mead simplex search
//! (adaptive coefficients of Gao & Han 2012, vertices projected onto the box); the first start is the
//! configuration's current values, the others are drawn uniformly in the log-space box from the caller's
//! generator, so a seed determines the result. A trial whose covariance cannot be factorised counts as a
//! log likelihood of −∞: it loses every comparison and never aborts the search.
//!
//! The search is derivative-free so that it works unchanged for every kernel, including the behaviour
//! kernel whose divergence estimates have no convenient gradient.

use rand::{Rng, RngExt};

use super::{Gp, GpConfig};
use crate::error::{Error, Result};
use crate::kernel::Kernel;

/// Settings of the marginal-likelihood search.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    starts: usize,
    max_evaluations_per_start: usize,
    tolerance: f64,
}

impl Default for FitOptions {
    /// 5 starts of at most 500 likelihood evaluations, converged when the simplex's likelihood values agree
    /// to 1e-8.
    fn default() -> Self {
        Self {
            starts: 5,
            max_evaluations_per_start: 500,
            tolerance: 1e-8,
        }
    }
}

impl FitOptions {
    /// Number of starts (≥ 1): the current values plus `starts − 1` random points.
    pub fn with_starts(mut self, starts: usize) -> Result<Self> {
        crate::limits::check_count("starts", starts as u64, crate::limits::MAX_FIT_STARTS)?;
        self.starts = starts;
        Ok(self)
    }

    /// Likelihood evaluations allowed per start (≥ 1).
    pub fn with_max_evaluations_per_start(mut self, evaluations: usize) -> Result<Self> {
        crate::limits::check_count(
            "max_evaluations_per_start",
            evaluations as u64,
            crate::limits::MAX_FIT_EVALUATIONS,
        )?;
        self.max_evaluations_per_start = evaluations;
        Ok(self)
    }

    /// Convergence tolerance on the spread of log-likelihood values in the simplex (> 0).
    pub fn with_tolerance(mut self, tolerance: f64) -> Result<Self> {
        crate::error::ensure_positive("tolerance", tolerance)?;
        self.tolerance = tolerance;
        Ok(self)
    }
}

/// What the search did.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Log marginal likelihood at the chosen hyper-parameters.
    pub log_marginal_likelihood: f64,
    /// Index of the start that won (0 is the configuration's own values).
    pub best_start: usize,
    /// Log likelihood reached by each start (−∞ where a start never found a factorisable point).
    pub start_values: Vec<f64>,
    /// Likelihood evaluations over all starts.
    pub evaluations: usize,
}

/// A GP fitted with hyper-parameters chosen by maximum marginal likelihood.
#[derive(Debug, Clone)]
pub struct HyperFit<K: Kernel> {
    /// The fitted model; its [`Gp::config`] holds the chosen hyper-parameters.
    pub gp: Gp<K>,
    /// How the search went.
    pub report: FitReport,
}

impl<K: Kernel> GpConfig<K> {
    /// Chooses the free hyper-parameters by maximising the log marginal likelihood, then fits.
    ///
    /// Deterministic for a given `rng` state. With no free hyper-parameter this is [`GpConfig::fit`].
    ///
    /// # Errors
    /// The input errors of [`GpConfig::fit`], and [`Error::FitFailed`] when no start reaches a
    /// factorisable covariance.
    pub fn fit_hyperparameters<R: Rng + ?Sized>(
        &self,
        data: K::Data,
        y: &[f64],
        options: &FitOptions,
        rng: &mut R,
    ) -> Result<HyperFit<K>> {
        super::validate_training(&self.kernel, &data, y)?;
        let all = self.hyperparameters();
        let free: Vec<usize> = (0..all.len()).filter(|&i| !all[i].fixed).collect();
        let base: Vec<f64> = all.iter().map(|p| p.log_value).collect();
        let lower: Vec<f64> = free.iter().map(|&i| all[i].log_bounds.0).collect();
        let upper: Vec<f64> = free.iter().map(|&i| all[i].log_bounds.1).collect();

        let standardized = {
            let s = super::Standardization::of(y);
            let m = self.mean.value();
            y.iter()
                .map(|v| (v - s.offset) / s.scale - m)
                .collect::<Vec<f64>>()
        };
        let mut trial = self.clone();
        let mut evaluations = 0usize;
        let mut negative_lml = |x: &[f64]| -> f64 {
            evaluations += 1;
            let mut logs = base.clone();
            for (&i, &v) in free.iter().zip(x) {
                logs[i] = v;
            }
            if trial.set_log_hyperparameters(&logs).is_err() {
                return f64::INFINITY;
            }
            match log_likelihood(&trial, &data, &standardized) {
                Some(v) => -v,
                None => f64::INFINITY,
            }
        };

        let mut best: Option<(f64, Vec<f64>, usize)> = None;
        let mut start_values = Vec::with_capacity(options.starts);
        if free.is_empty() {
            let value = negative_lml(&[]);
            start_values.push(-value);
            if value.is_finite() {
                best = Some((value, Vec::new(), 0));
            }
        } else {
            for start in 0..options.starts {
                crate::interrupt::poll()?;
                let x0: Vec<f64> = if start == 0 {
                    free.iter()
                        .zip(lower.iter().zip(&upper))
                        .map(|(&i, (&lo, &hi))| base[i].clamp(lo, hi))
                        .collect()
                } else {
                    lower
                        .iter()
                        .zip(&upper)
                        .map(|(&lo, &hi)| {
                            if hi > lo {
                                rng.random_range(lo..=hi)
                            } else {
                                lo
                            }
                        })
                        .collect()
                };
                let (x, value) = nelder_mead_in_box(
                    &mut negative_lml,
                    &x0,
                    &lower,
                    &upper,
                    options.max_evaluations_per_start,
                    options.tolerance,
                )?;
                start_values.push(-value);
                if value.is_finite() && best.as_ref().is_none_or(|(b, _, _)| value < *b) {
                    best = Some((value, x, start));
                }
            }
        }
        let Some((_, x, best_start)) = best else {
            return Err(Error::FitFailed {
                starts: start_values.len(),
            });
        };
        let mut chosen = self.clone();
        let mut logs = base;
        for (&i, &v) in free.iter().zip(&x) {
            logs[i] = v;
        }
        chosen.set_log_hyperparameters(&logs)?;
        let gp = chosen.fit(data, y)?;
        let report = FitReport {
            log_marginal_likelihood: gp.log_marginal_likelihood(),
            best_start,
            start_values,
            evaluations,
        };
        Ok(HyperFit { gp, report })
    }
}

/// Log marginal likelihood of standardised residuals `r`, or `None` when the covariance is not
/// factorisable (the repair ladder is still applied, as it would be by `fit`, so an eigenvalue-clipped
/// covariance is scored by the likelihood of the clipped matrix).
fn log_likelihood<K: Kernel>(config: &GpConfig<K>, data: &K::Data, r: &[f64]) -> Option<f64> {
    let gram = config.covariance(data);
    let factor = config.factorise(gram.as_ref()).ok()?;
    let alpha = factor.solve_vec(r);
    let fit: f64 = r.iter().zip(&alpha).map(|(a, b)| a * b).sum();
    let value = -0.5 * fit
        - 0.5 * factor.log_determinant()
        - 0.5 * r.len() as f64 * (2.0 * std::f64::consts::PI).ln();
    value.is_finite().then_some(value)
}

/// Minimises `f` over the box `[lower, upper]` by Nelder–Mead from `x0`, projecting every vertex onto the
/// box. Returns the best vertex and its value (`+∞` if no finite value was found).
fn nelder_mead_in_box(
    f: &mut impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    max_evaluations: usize,
    tolerance: f64,
) -> Result<(Vec<f64>, f64)> {
    let d = x0.len();
    let dn = d as f64;
    // Adaptive coefficients (Gao & Han 2012) keep the simplex from collapsing in higher dimension.
    let (reflect, expand, contract, shrink) =
        (1.0, 1.0 + 2.0 / dn, 0.75 - 1.0 / (2.0 * dn), 1.0 - 1.0 / dn);
    let project = |x: &mut [f64]| {
        for ((v, &lo), &hi) in x.iter_mut().zip(lower).zip(upper) {
            *v = v.clamp(lo, hi);
        }
    };

    let mut evaluations = 0usize;
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(d + 1);
    let mut first = x0.to_vec();
    project(&mut first);
    let f0 = f(&first);
    evaluations += 1;
    simplex.push((first.clone(), f0));
    for k in 0..d {
        let mut x = first.clone();
        let width = upper[k] - lower[k];
        // A step of 1 in log space (a factor e) or a quarter of the box, whichever is smaller, taken away
        // from the nearer bound so the vertex stays distinct after projection.
        let step = 1.0f64.min(0.25 * width);
        x[k] = if x[k] + step <= upper[k] {
            x[k] + step
        } else {
            x[k] - step
        };
        project(&mut x);
        let fx = f(&x);
        evaluations += 1;
        simplex.push((x, fx));
    }

    let mut centroid = vec![0.0; d];
    let mut trial = vec![0.0; d];
    let mut second = vec![0.0; d];
    let order = |s: &mut Vec<(Vec<f64>, f64)>| s.sort_by(|a, b| a.1.total_cmp(&b.1));
    while evaluations < max_evaluations {
        // Each step costs a factorisation or two: the caller may stop here.
        crate::interrupt::poll()?;
        order(&mut simplex);
        let (best, worst) = (simplex[0].1, simplex[d].1);
        if best.is_finite()
            && worst.is_finite()
            && (worst - best).abs() <= tolerance * (1.0 + best.abs())
        {
            break;
        }
        centroid.iter_mut().for_each(|c| *c = 0.0);
        for (x, _) in &simplex[..d] {
            for (c, v) in centroid.iter_mut().zip(x) {
                *c += v / dn;
            }
        }
        let worst_x = simplex[d].0.clone();
        let point_along = |out: &mut Vec<f64>, t: f64| {
            for ((o, c), w) in out.iter_mut().zip(&centroid).zip(&worst_x) {
                *o = c + t * (c - w);
            }
            project(out);
        };
        point_along(&mut trial, reflect);
        let f_reflect = f(&trial);
        evaluations += 1;
        if f_reflect < simplex[0].1 {
            point_along(&mut second, reflect * expand);
            let f_expand = f(&second);
            evaluations += 1;
            simplex[d] = if f_expand < f_reflect {
                (second.clone(), f_expand)
            } else {
                (trial.clone(), f_reflect)
            };
            continue;
        }
        if f_reflect < simplex[d - 1].1 {
            simplex[d] = (trial.clone(), f_reflect);
            continue;
        }
        // Contract outside when the reflection helped a little, inside otherwise.
        let outside = f_reflect < worst;
        point_along(
            &mut second,
            if outside {
                reflect * contract
            } else {
                -contract
            },
        );
        let f_contract = f(&second);
        evaluations += 1;
        if (outside && f_contract <= f_reflect) || (!outside && f_contract < worst) {
            simplex[d] = (second.clone(), f_contract);
            continue;
        }
        let best_x = simplex[0].0.clone();
        for (x, fx) in simplex.iter_mut().skip(1) {
            for (v, b) in x.iter_mut().zip(&best_x) {
                *v = b + shrink * (*v - b);
            }
            project(x);
            *fx = f(x);
            evaluations += 1;
        }
    }
    order(&mut simplex);
    let (x, fx) = simplex.swap_remove(0);
    Ok((x, fx))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Points, SquaredExponential};
    use rand::SeedableRng;

    #[test]
    fn nelder_mead_finds_rosenbrock_minimum_inside_box() {
        let mut f = |x: &[f64]| 100.0 * (x[1] - x[0] * x[0]).powi(2) + (1.0 - x[0]).powi(2);
        let (x, fx) = nelder_mead_in_box(
            &mut f,
            &[-1.2, 1.0],
            &[-2.0, -2.0],
            &[2.0, 2.0],
            2000,
            1e-14,
        )
        .expect("no interrupt check");
        assert!(fx < 1e-8, "f = {fx}");
        assert!((x[0] - 1.0).abs() < 1e-3 && (x[1] - 1.0).abs() < 1e-3);
    }

    #[test]
    fn nelder_mead_respects_bounds_when_minimum_is_outside() {
        let mut f = |x: &[f64]| (x[0] - 5.0).powi(2) + (x[1] + 5.0).powi(2);
        let (x, _) =
            nelder_mead_in_box(&mut f, &[0.0, 0.0], &[-1.0, -1.0], &[1.0, 1.0], 2000, 1e-14)
                .expect("no interrupt check");
        assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] + 1.0).abs() < 1e-6);
    }

    #[test]
    fn fitting_improves_likelihood_and_is_deterministic() {
        let rows: Vec<[f64; 1]> = (0..20).map(|i| [i as f64 / 4.0]).collect();
        let y: Vec<f64> = rows.iter().map(|r| (3.0 * r[0]).sin()).collect();
        let x = Points::from_rows(&rows).expect("valid");
        let config = GpConfig::new(SquaredExponential::new(&[1e-3]).expect("valid"));
        let initial = config
            .fit(x.clone(), &y)
            .expect("fit")
            .log_marginal_likelihood();
        let fit = |seed| {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            config
                .fit_hyperparameters(x.clone(), &y, &FitOptions::default(), &mut rng)
                .expect("fit")
        };
        let (a, b) = (fit(7), fit(7));
        assert!(a.report.log_marginal_likelihood > initial + 1.0);
        assert_eq!(a.report, b.report);
        // scikit-learn 1.9.1 (C·RBF + White, 20 restarts, same bounds) finds ρ = 1/1.0772² = 0.8618 here.
        let rho = a.gp.config().kernel().precisions()[0];
        assert!((rho / 0.8618 - 1.0).abs() < 0.01, "rho = {rho}");
    }

    #[test]
    fn all_fixed_is_a_plain_fit() {
        let x = Points::from_rows(&[[0.0], [1.0]]).expect("valid");
        let mut config = GpConfig::new(SquaredExponential::new(&[1.0]).expect("valid"))
            .with_fixed_noise(true)
            .with_fixed_signal_variance(true);
        config
            .kernel_mut()
            .set_fixed(0, true)
            .expect("index 0 exists");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let fit = config
            .fit_hyperparameters(x.clone(), &[1.0, 2.0], &FitOptions::default(), &mut rng)
            .expect("fit");
        let plain = config.fit(x, &[1.0, 2.0]).expect("fit");
        assert!(
            (fit.report.log_marginal_likelihood - plain.log_marginal_likelihood()).abs() < 1e-12
        );
    }
}
