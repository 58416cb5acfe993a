//! Hyper-parameter fitting by maximum marginal likelihood (type-II maximum likelihood).
//!
//! The free hyper-parameters (kernel's, signal variance, noise variance; fixed ones excluded) are
//! searched in log space inside their bounds, from several starts: the first is the configuration's
//! current values, the others are drawn uniformly in the log-space box from the caller's generator, so
//! a seed determines the result.
//!
//! Each start runs a bounded Nelder–Mead simplex search ([`FitMethod::NelderMead`], the default;
//! adaptive coefficients of Gao & Han 2012, vertices projected onto the box), or L-BFGS in the box
//! ([`FitMethod::Gradient`]) with the likelihood's analytic gradient,
//! `½ Σ_ij (ααᵀ − C⁻¹)_ij ∂C_ij/∂log θ`. Every kernel here has derivatives
//! ([`Kernel::gram_gradient_contractions`]), the behaviour kernel's from its stored divergences
//! (`∂K/∂log α = −α·D∘K`); one without them gets the simplex. A trial whose covariance cannot be
//! factorised counts as a log likelihood of −∞: it loses every comparison and never aborts the search.

use faer::Mat;
use rand::{Rng, RngExt};

use super::lbfgs::{CorrectionPair, LbfgsSettings, minimize_in_box};
use super::{Gp, GpConfig};
use crate::error::{Error, Result};
use crate::kernel::{Dataset, Kernel};
use crate::linalg::Repair;

/// How each start searches the marginal likelihood.
///
/// On the same data the two reach the same optimum from most starts, the gradient search usually with
/// 4–10× fewer likelihood evaluations (1.5× to 17× over 36 fits), each two to four times as costly (it
/// also forms `C⁻¹`); from some starts either finds the better local optimum. The default stays the
/// simplex, whose optima every committed result was made with, until measurements of whole searches
/// choose between them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitMethod {
    /// L-BFGS in the box with the likelihood's analytic gradient
    /// ([`GpConfig::log_marginal_likelihood_with_gradient`]) for kernels that have derivatives
    /// ([`Kernel::gram_gradient_contractions`]); Nelder–Mead for the others. Where the covariance
    /// needed eigenvalue clipping the gradient goes through the clip.
    Gradient,
    /// The derivative-free Nelder–Mead simplex for every kernel.
    #[default]
    NelderMead,
}

/// Settings of the marginal-likelihood search.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    starts: usize,
    max_evaluations_per_start: usize,
    tolerance: f64,
    method: FitMethod,
}

impl Default for FitOptions {
    /// 5 starts of at most 500 likelihood evaluations by the simplex ([`FitMethod::NelderMead`]),
    /// converged when its values agree to 1e-8.
    fn default() -> Self {
        Self {
            starts: 5,
            max_evaluations_per_start: 500,
            tolerance: 1e-8,
            method: FitMethod::NelderMead,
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

    /// Convergence tolerance (> 0): on the relative gain of an L-BFGS step, or on the spread of
    /// log-likelihood values in the simplex.
    pub fn with_tolerance(mut self, tolerance: f64) -> Result<Self> {
        crate::error::ensure_positive("tolerance", tolerance)?;
        self.tolerance = tolerance;
        Ok(self)
    }

    /// How each start searches.
    pub fn with_method(mut self, method: FitMethod) -> Self {
        self.method = method;
        self
    }

    /// The number of starts.
    pub fn starts(&self) -> usize {
        self.starts
    }

    /// Likelihood evaluations allowed per start.
    pub fn max_evaluations_per_start(&self) -> usize {
        self.max_evaluations_per_start
    }

    /// How each start searches.
    pub fn method(&self) -> FitMethod {
        self.method
    }
}

/// The largest entry of the projected gradient (in log space) at which an L-BFGS start has converged,
/// scipy's default `pgtol`.
const GRADIENT_TOLERANCE: f64 = 1e-5;

/// Correction pairs L-BFGS keeps (scipy's default `maxcor`).
const LBFGS_MEMORY: usize = 10;

/// What the search did.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Log marginal likelihood at the chosen hyper-parameters.
    pub log_marginal_likelihood: f64,
    /// Index of the start that won (0 is the configuration's own values).
    pub best_start: usize,
    /// Log likelihood reached by each start (−∞ where a start never found a factorisable point). For
    /// a profile search (one free hyper-parameter of the kernel's own, see
    /// [`GpConfig::fit_hyperparameters`]), the profile at each grid point, the configuration's own
    /// value first.
    pub start_values: Vec<f64>,
    /// Starts the search ran: [`FitOptions::starts`], or 1 with nothing free. A profile search's grid
    /// covers the whole box for more than one start and the configuration's neighbourhood for one.
    pub starts: usize,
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
    /// The quasi-Newton model the winning start ended with, for the next fit to start from
    /// ([`GpConfig::fit_hyperparameters_warm`]); `None` unless the search was by L-BFGS
    /// ([`FitMethod::Gradient`] over some of the kernel's own hyper-parameters).
    pub curvature: Option<Curvature>,
}

/// The curvature of the negative log likelihood that an L-BFGS fit learned: its correction pairs
/// (steps in the free log hyper-parameters and the gradient's changes along them), and which
/// hyper-parameters were free.
///
/// A refit after one more observation faces nearly the same likelihood. Started from the last fit's
/// optimum *and* this model, its first quasi-Newton step is nearly right; started from the optimum
/// alone, steepest descent overshoots and the model is rebuilt over many short steps (docs/gp.md: at
/// n = 500, d = 5, 2–5 likelihood evaluations a warm SE refit instead of 9–21). A model that no longer
/// fits is dropped after one rejected step. Serialisable, so that a checkpoint keeps it and a resumed
/// search continues bit for bit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curvature {
    free: Vec<usize>,
    pairs: Vec<CorrectionPair>,
}

impl Curvature {
    /// Number of correction pairs.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// True when the model holds no pair.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
}

impl<K: Kernel> GpConfig<K> {
    /// Chooses the free hyper-parameters by maximising the log marginal likelihood, then fits.
    ///
    /// Deterministic for a given `rng` state. With no free hyper-parameter this is [`GpConfig::fit`].
    /// The search depends on what is free:
    /// - only the signal and noise variances: one eigendecomposition of the kernel's Gram matrix, then
    ///   every start's search costs O(n) per evaluation;
    /// - exactly one of the kernel's own hyper-parameters (the behaviour kernel's α, a single free
    ///   length scale), with or without the variances: its *profile* likelihood, the likelihood
    ///   maximised over the free variances at each value, by a grid and then golden-section search
    ///   ([`FitReport::start_values`]). Each point costs one eigendecomposition and an O(n) search
    ///   over the variances, where a multistart over all of them factorised afresh at every
    ///   evaluation (a 300-episode mountain-car run with α fitted, docs/gp.md: 119 episodes in about
    ///   3.5 minutes before, all 300 in 84 s with the profile). The random generator gives only the
    ///   variances' random starts;
    /// - otherwise: `starts` searches by [`FitOptions::method`], from the configuration's values and
    ///   from uniform random points of the box, in parallel.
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
        self.fit_hyperparameters_warm(data, y, options, None, rng)
    }

    /// [`GpConfig::fit_hyperparameters`], with the first start (the configuration's own values)
    /// searched from `curvature`, the quasi-Newton model of an earlier fit ([`HyperFit::curvature`]),
    /// when the search is by L-BFGS over the same free hyper-parameters; otherwise `curvature` is
    /// ignored. The random starts begin without one, as they begin far from the earlier optimum.
    ///
    /// ```
    /// use bbk_core::gp::{FitMethod, FitOptions, GpConfig};
    /// use bbk_core::kernel::{Points, SquaredExponential};
    /// use rand::SeedableRng;
    ///
    /// # fn main() -> bbk_core::Result<()> {
    /// let x: Vec<f64> = (0..40).map(|i| i as f64 / 40.0).collect();
    /// let y: Vec<f64> = x.iter().map(|v| (6.0 * v).sin()).collect();
    /// let options = FitOptions::default().with_method(FitMethod::Gradient).with_starts(1)?;
    /// let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    /// let config = GpConfig::new(SquaredExponential::new(&[1.0])?);
    /// let first = config.fit_hyperparameters(Points::from_flat(1, x.clone())?, &y, &options, &mut rng)?;
    /// // One more observation: refit from the last optimum and its curvature.
    /// let (mut x, mut y) = (x, y);
    /// x.push(0.99);
    /// y.push((6.0f64 * 0.99).sin());
    /// let again = first.gp.config().fit_hyperparameters_warm(
    ///     Points::from_flat(1, x)?, &y, &options, first.curvature.as_ref(), &mut rng)?;
    /// assert!(again.report.evaluations < first.report.evaluations);
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// As [`GpConfig::fit_hyperparameters`].
    pub fn fit_hyperparameters_warm<R: Rng + ?Sized>(
        &self,
        data: K::Data,
        y: &[f64],
        options: &FitOptions,
        curvature: Option<&Curvature>,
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
        let kernel_count = all.len() - 2;
        // With the kernel's own hyper-parameters fixed, one eigendecomposition of its Gram matrix makes
        // every likelihood evaluation O(n) (`Spectrum`), where the general path factorises afresh.
        let spectrum = if !free.is_empty() && free.iter().all(|&i| i >= kernel_count) {
            Some(Spectrum::new(self, &data, &standardized)?)
        } else {
            None
        };
        // −log likelihood at the free values `x` (set into `trial`, a start's own copy of the
        // configuration), and with `gradient` its gradient over them.
        let negative_lml = |trial: &mut Self, x: &[f64], gradient: Option<&mut [f64]>| -> f64 {
            let mut logs = base.clone();
            for (&i, &v) in free.iter().zip(x) {
                logs[i] = v;
            }
            if trial.set_log_hyperparameters(&logs).is_err() {
                return f64::INFINITY;
            }
            if let Some(spectrum) = &spectrum {
                let (signal, noise) = (trial.signal_variance(), trial.noise_variance());
                return match spectrum.likelihood(self, signal, noise) {
                    Some((value, d_signal, d_noise)) => {
                        if let Some(out) = gradient {
                            for (o, &i) in out.iter_mut().zip(&free) {
                                *o = -if i == kernel_count { d_signal } else { d_noise };
                            }
                        }
                        -value
                    }
                    None => f64::INFINITY,
                };
            }
            let want_gradient = gradient.is_some();
            match likelihood_and_gradient(trial, &data, &standardized, want_gradient) {
                Ok((value, all)) => {
                    // The gradient is asked for only of kernels that have one (`use_gradient`).
                    if let (Some(out), Some(all)) = (gradient, all) {
                        for (o, &i) in out.iter_mut().zip(&free) {
                            *o = -all[i];
                        }
                    }
                    -value
                }
                Err(_) => f64::INFINITY,
            }
        };
        let use_gradient = options.method == FitMethod::Gradient
            && !free.is_empty()
            && (spectrum.is_some() || has_gradient(&self.kernel, &data));
        // One free hyper-parameter of the kernel's own (the behaviour kernel's α, a single free scale):
        // searched over its profile likelihood, each point one eigendecomposition (`profile_search`).
        let profiled: Option<usize> = {
            let mut own = free.iter().copied().filter(|&i| i < kernel_count);
            match (own.next(), own.next()) {
                (Some(i), None) if spectrum.is_none() => Some(i),
                _ => None,
            }
        };

        let mut best: Option<(f64, Vec<f64>, usize)> = None;
        // The winning L-BFGS start's correction pairs (the general path with gradients only).
        let mut best_pairs: Option<Vec<CorrectionPair>> = None;
        let mut start_values = Vec::with_capacity(options.starts);
        let mut evaluations = 0usize;
        if free.is_empty() {
            let value = negative_lml(&mut self.clone(), &[], None);
            evaluations += 1;
            start_values.push(-value);
            if value.is_finite() {
                best = Some((value, Vec::new(), 0));
            }
        } else if let Some(own) = profiled {
            let position = free.iter().position(|&i| i == own).unwrap_or(0);
            let variances: Vec<usize> = free.iter().copied().filter(|&i| i != own).collect();
            let inner_bounds: (Vec<f64>, Vec<f64>) = free
                .iter()
                .zip(lower.iter().zip(&upper))
                .filter(|(i, _)| **i != own)
                .map(|(_, (&lo, &hi))| (lo, hi))
                .unzip();
            // The variances' starts, the same at every point of the profile: the configuration's own
            // values, `starts − 1` uniform draws from the box (the only use of `rng`), and with more
            // than one start a grid of 3 values per variance (its bounds and midpoint) so that the
            // box's corners, such as all noise and no signal, are always searched.
            let mut inner_starts: Vec<Vec<f64>> = (0..options.starts.max(1))
                .map(|start| {
                    variances
                        .iter()
                        .zip(inner_bounds.0.iter().zip(&inner_bounds.1))
                        .map(|(&i, (&lo, &hi))| {
                            if start == 0 {
                                base[i].clamp(lo, hi)
                            } else if hi > lo {
                                rng.random_range(lo..=hi)
                            } else {
                                lo
                            }
                        })
                        .collect()
                })
                .collect();
            if options.starts > 1 {
                let corners = 3usize.pow(variances.len() as u32);
                inner_starts.extend((0..corners).map(|code| {
                    inner_bounds
                        .0
                        .iter()
                        .zip(&inner_bounds.1)
                        .enumerate()
                        .map(|(v, (&lo, &hi))| {
                            let level = (code / 3usize.pow(v as u32)) % 3;
                            lo + (hi - lo) * level as f64 / 2.0
                        })
                        .collect()
                }));
            }
            // The best free variances at one value `t` of the kernel's log hyper-parameter: one
            // eigendecomposition, then L-BFGS searches over the variances on its O(n) likelihood from
            // each of `inner_starts` (on an indefinite Gram matrix the likelihood over the variances
            // has poor local optima, as the clip floor takes over). A pure function of `t`, so the grid
            // can run in parallel.
            let profile = |t: f64, _stopped: &dyn Fn() -> bool| -> Result<ProfilePoint> {
                let mut trial = self.clone();
                let mut logs = base.clone();
                logs[own] = t;
                let failed = ProfilePoint {
                    value: f64::INFINITY,
                    x: Vec::new(),
                    evaluations: 0,
                };
                if trial.set_log_hyperparameters(&logs).is_err() {
                    return Ok(failed);
                }
                let Ok(spectrum) = Spectrum::new(&trial, &data, &standardized) else {
                    return Ok(failed);
                };
                let mut count = 0usize;
                let mut inner = |x: &[f64], gradient: &mut [f64]| -> f64 {
                    count += 1;
                    for (&i, &v) in variances.iter().zip(x) {
                        logs[i] = v;
                    }
                    if trial.set_log_hyperparameters(&logs).is_err() {
                        return f64::INFINITY;
                    }
                    let (signal, noise) = (trial.signal_variance(), trial.noise_variance());
                    match spectrum.likelihood(&trial, signal, noise) {
                        Some((value, d_signal, d_noise)) => {
                            for (g, &i) in gradient.iter_mut().zip(&variances) {
                                *g = -if i == kernel_count { d_signal } else { d_noise };
                            }
                            -value
                        }
                        None => f64::INFINITY,
                    }
                };
                let (x, value) = if variances.is_empty() {
                    (Vec::new(), inner(&[], &mut []))
                } else {
                    let settings = LbfgsSettings {
                        max_evaluations: options.max_evaluations_per_start,
                        relative_tolerance: options.tolerance,
                        gradient_tolerance: GRADIENT_TOLERANCE,
                        memory: LBFGS_MEMORY,
                    };
                    let mut best: (Vec<f64>, f64) = (Vec::new(), f64::INFINITY);
                    for x0 in &inner_starts {
                        let found = minimize_in_box(
                            &mut inner,
                            x0,
                            &inner_bounds.0,
                            &inner_bounds.1,
                            settings,
                            &[],
                        )?;
                        if found.value < best.1 || best.0.is_empty() {
                            best = (found.x, found.value);
                        }
                    }
                    best
                };
                let mut full = x;
                full.insert(position, t);
                Ok(ProfilePoint {
                    value,
                    x: full,
                    evaluations: count,
                })
            };
            let found = profile_search(
                &profile,
                base[own].clamp(lower[position], upper[position]),
                (lower[position], upper[position]),
                options.starts,
            )?;
            evaluations += found.evaluations;
            start_values = found.grid_values.iter().map(|v| -v).collect();
            if found.best.value.is_finite() {
                best = Some((found.best.value, found.best.x, found.best_grid_point));
            }
        } else {
            // Every start's point first, drawn in start order (the only use of `rng`), then the starts
            // run in parallel, each on its own copy of the configuration: each start's search is the
            // same sequence of operations as when they ran one after another, and the results are
            // combined in start order, so the fit is the same bit for bit on any number of threads.
            let starting_points: Vec<Vec<f64>> = (0..options.starts)
                .map(|start| {
                    if start == 0 {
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
                    }
                })
                .collect();
            // `stopped` says that the fit was interrupted: the remaining evaluations of the start return
            // at once, and its search ends at its next poll (its result is never used then).
            // The earlier fit's model, for the first start only, and only over the same free set.
            let warm_pairs: &[CorrectionPair] = match curvature {
                Some(c) if c.free == free => &c.pairs,
                _ => &[],
            };
            let search = |x0: &Vec<f64>, stopped: &dyn Fn() -> bool| {
                let pairs = if std::ptr::eq(x0, &starting_points[0]) {
                    warm_pairs
                } else {
                    &[]
                };
                let mut trial = self.clone();
                let mut count = 0usize;
                let mut objective = |x: &[f64], gradient: Option<&mut [f64]>| {
                    if stopped() {
                        return f64::INFINITY;
                    }
                    count += 1;
                    negative_lml(&mut trial, x, gradient)
                };
                let (x, value, learned) = if use_gradient {
                    let settings = LbfgsSettings {
                        max_evaluations: options.max_evaluations_per_start,
                        relative_tolerance: options.tolerance,
                        gradient_tolerance: GRADIENT_TOLERANCE,
                        memory: LBFGS_MEMORY,
                    };
                    let mut with_gradient = |x: &[f64], g: &mut [f64]| objective(x, Some(g));
                    let result =
                        minimize_in_box(&mut with_gradient, x0, &lower, &upper, settings, pairs)?;
                    (result.x, result.value, Some(result.pairs))
                } else {
                    let (x, value) = nelder_mead_in_box(
                        &mut |x: &[f64]| objective(x, None),
                        x0,
                        &lower,
                        &upper,
                        options.max_evaluations_per_start,
                        options.tolerance,
                    )?;
                    (x, value, None)
                };
                Ok::<_, Error>((x, value, count, learned))
            };
            let searched = run_starts(&starting_points, &search);
            crate::interrupt::poll()?;
            for (start, result) in searched.into_iter().enumerate() {
                let (x, value, count, learned) = result?;
                evaluations += count;
                start_values.push(-value);
                if value.is_finite() && best.as_ref().is_none_or(|(b, _, _)| value < *b) {
                    best = Some((value, x, start));
                    best_pairs = learned;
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
            starts: if free.is_empty() { 1 } else { options.starts },
            evaluations,
        };
        let curvature = best_pairs.map(|pairs| Curvature { free, pairs });
        Ok(HyperFit {
            gp,
            report,
            curvature,
        })
    }
}

/// Points of the profile grid over the whole box at a full fit (besides the configuration's own value).
const PROFILE_GRID: usize = 9;

/// Spacing of the profile grid around the configuration's own value at a warm refit (one start), in log
/// space: a factor e^0.5 ≈ 1.65.
const PROFILE_WARM_SPACING: f64 = 0.5;

/// Width in log space to which Brent's refinement narrows the optimum: the hyper-parameter to within
/// about 0.5 %, far below the likelihood's resolution of it.
const PROFILE_TOLERANCE: f64 = 0.01;

/// One point of the profile likelihood: the value (−log likelihood, +∞ where the covariance cannot be
/// factorised), the free hyper-parameters there, and the likelihood evaluations spent.
struct ProfilePoint {
    value: f64,
    x: Vec<f64>,
    evaluations: usize,
}

/// What [`profile_search`] found.
struct ProfileFound {
    best: ProfilePoint,
    /// The profile at the grid points, the configuration's own value first, then the rest of the grid
    /// and the points it was extended by.
    grid_values: Vec<f64>,
    /// The grid point whose neighbourhood held the optimum.
    best_grid_point: usize,
    evaluations: usize,
}

/// Minimises a profile `f(t)` over `t ∈ [lo, hi]` (log space) from `own`, the configuration's value.
///
/// With more than one start: a grid of [`PROFILE_GRID`] evenly spaced points over the box plus `own`.
/// With one (a warm refit): `own` and its neighbours at ±1 and ±2 steps of [`PROFILE_WARM_SPACING`],
/// the grid extended a step at a time while its best point is at an end that is not a bound (so that an
/// optimum that moved is followed), and the whole box's grid added when the profile is flat there. The
/// grid runs in parallel ([`run_starts`]); then Brent's search ([`brent_minimise`]) between the best grid
/// point's neighbours down to [`PROFILE_TOLERANCE`]. A second optimum narrower than one grid step can be
/// missed, as it can by a multistart.
fn profile_search(
    f: &(impl Fn(f64, &dyn Fn() -> bool) -> Result<ProfilePoint> + Sync),
    own: f64,
    (lo, hi): (f64, f64),
    starts: usize,
) -> Result<ProfileFound> {
    let mut grid = vec![own];
    if starts > 1 {
        grid.extend(
            (0..PROFILE_GRID).map(|i| lo + (hi - lo) * i as f64 / (PROFILE_GRID - 1) as f64),
        );
    } else {
        for step in [-2.0, -1.0, 1.0, 2.0] {
            grid.push((own + step * PROFILE_WARM_SPACING).clamp(lo, hi));
        }
    }
    let mut points: Vec<ProfilePoint> = Vec::new();
    let mut at: Vec<f64> = Vec::new();
    let mut evaluate_grid = |grid: &[f64], points: &mut Vec<ProfilePoint>| -> Result<()> {
        let starting: Vec<Vec<f64>> = grid.iter().map(|&t| vec![t]).collect();
        for (t, point) in grid
            .iter()
            .zip(run_starts(&starting, &|x, stopped| f(x[0], stopped)))
        {
            crate::interrupt::poll()?;
            points.push(point?);
            at.push(*t);
        }
        Ok(())
    };
    evaluate_grid(&grid, &mut points)?;
    let mut starts = starts;
    if starts <= 1 {
        // A flat neighbourhood (a length scale far below the points' distances, where the kernel is
        // the identity) says nothing of where the optimum is: search the whole box instead.
        let finite = points.iter().map(|p| p.value).filter(|v| v.is_finite());
        let (low, high) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
        // (All infinite: high − low = −∞, flat too.)
        if high - low <= 1e-9 * low.abs().max(1.0) {
            let whole: Vec<f64> = (0..PROFILE_GRID)
                .map(|i| lo + (hi - lo) * i as f64 / (PROFILE_GRID - 1) as f64)
                .collect();
            evaluate_grid(&whole, &mut points)?;
            starts = PROFILE_GRID;
        }
    }
    let mut evaluations: usize = points.iter().map(|p| p.evaluations).sum();
    // The grid in increasing t (a repeated point keeps its first, the configuration's own value), and
    // its best (of equal values, the earliest evaluated: the configuration's own value first).
    let mut order: Vec<usize> = (0..at.len()).collect();
    order.sort_by(|&a, &b| at[a].total_cmp(&at[b]));
    // The same point twice (a neighbour clamped onto a bound) is the same bits.
    order.dedup_by(|a, b| at[*a].to_bits() == at[*b].to_bits());
    let best_of = |order: &[usize], points: &[ProfilePoint]| {
        (0..order.len())
            .min_by(|&a, &b| {
                points[order[a]]
                    .value
                    .total_cmp(&points[order[b]].value)
                    .then(order[a].cmp(&order[b]))
            })
            .unwrap_or(0)
    };
    let mut rank = best_of(&order, &points);
    if starts <= 1 {
        // Follow an optimum at an end of the warm grid.
        loop {
            let (t, outward) = if rank == 0 {
                (at[order[0]] - PROFILE_WARM_SPACING, true)
            } else if rank + 1 == order.len() {
                (at[order[rank]] + PROFILE_WARM_SPACING, true)
            } else {
                (0.0, false)
            };
            let t = t.clamp(lo, hi);
            if !outward || order.iter().any(|&i| at[i].to_bits() == t.to_bits()) {
                break;
            }
            let point = f(t, &|| false)?;
            crate::interrupt::poll()?;
            evaluations += point.evaluations;
            points.push(point);
            at.push(t);
            let index = points.len() - 1;
            if rank == 0 {
                order.insert(0, index);
            } else {
                order.push(index);
            }
            rank = best_of(&order, &points);
        }
    }
    let best_grid_point = order[rank];
    let grid_values: Vec<f64> = points.iter().map(|p| p.value).collect();
    // Brent's minimisation between the best grid point's neighbours, from the three grid points.
    let (below, above) = (
        order[rank.saturating_sub(1)],
        order[(rank + 1).min(order.len() - 1)],
    );
    let bracket = [
        (at[below], points[below].value),
        (at[best_grid_point], points[best_grid_point].value),
        (at[above], points[above].value),
    ];
    let mut best = std::mem::replace(
        &mut points[best_grid_point],
        ProfilePoint {
            value: f64::INFINITY,
            x: Vec::new(),
            evaluations: 0,
        },
    );
    if best.value.is_finite() {
        brent_minimise(bracket, PROFILE_TOLERANCE / 4.0, |t| {
            let point = f(t, &|| false)?;
            crate::interrupt::poll()?;
            evaluations += point.evaluations;
            let value = point.value;
            // Of equal values the earliest evaluated stays (the grid point first).
            if value < best.value {
                best = point;
            }
            Ok(value)
        })?;
    }
    Ok(ProfileFound {
        best,
        grid_values,
        best_grid_point,
        evaluations,
    })
}

/// Brent's minimisation of `f` (Brent, *Algorithms for Minimization without Derivatives*, 1973, ch. 5:
/// parabolic interpolation through the three best points, golden-section steps when a parabola is not
/// trusted) inside `[(a, f(a)), (x, f(x)), (b, f(b))]`, a ≤ x ≤ b and f(x) ≤ f(a), f(b), all three
/// already evaluated (the parabola through them is the first step). Stops when x is known to within about
/// 2·`tolerance` of a local minimum. `f` keeps its own record of the best point; its error ends the search.
///
/// Against the golden section it replaced (the bracket shrunk to the same width, 0.01 in log space), a
/// smooth profile needs about half the evaluations: each is an eigendecomposition.
fn brent_minimise(
    [(a, fa), (x, fx), (b, fb)]: [(f64, f64); 3],
    tolerance: f64,
    mut f: impl FnMut(f64) -> Result<f64>,
) -> Result<()> {
    const GOLDEN: f64 = 0.381_966_011_250_105_1; // (3 − √5)/2
    let (mut a, mut b) = (a, b);
    let (mut x, mut fx) = (x, fx);
    // w: the second best point, v: the previous w; the bracket's ends to begin with.
    let ((mut w, mut fw), (mut v, mut fv)) = if fa <= fb {
        ((a, fa), (b, fb))
    } else {
        ((b, fb), (a, fa))
    };
    // e: the step before last (a parabolic first step is allowed), d: the last step.
    let (mut e, mut d) = (b - a, 0.0f64);
    loop {
        let m = 0.5 * (a + b);
        let tol1 = tolerance + 1e-10 * x.abs();
        let tol2 = 2.0 * tol1;
        if (x - m).abs() <= tol2 - 0.5 * (b - a) {
            return Ok(());
        }
        let mut parabolic = false;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            let mut q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            } else {
                q = -q;
            }
            // Accept the parabola's minimum if it lies inside the bracket and the step is less than
            // half the step before last (so that the steps shrink); NaN (from an infinite value) fails
            // every comparison, which gives a golden step.
            if p.abs() < (0.5 * q * e).abs() && p > q * (a - x) && p < q * (b - x) {
                e = d;
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(m - x);
                }
                parabolic = true;
            }
        }
        if !parabolic {
            e = if x >= m { a - x } else { b - x };
            d = GOLDEN * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(u)?;
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv) = (w, fw);
            (w, fw) = (x, fx);
            (x, fx) = (u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w.to_bits() == x.to_bits() {
                (v, fv) = (w, fw);
                (w, fw) = (u, fu);
            } else if fu <= fv || v.to_bits() == x.to_bits() || v.to_bits() == w.to_bits() {
                (v, fv) = (u, fu);
            }
        }
    }
}

/// Runs `search` from every starting point on rayon's threads and returns the results in start order.
///
/// The interrupt check (see [`crate::interrupt`]) is this thread's, so this thread polls it while the
/// starts run; when it trips, a shared flag makes the starts' remaining evaluations return at once, ends
/// their searches at their next poll and keeps the queued ones from beginning (the caller's next poll
/// then returns [`Error::Interrupted`]). On a rayon thread already (a fit inside a parallel loop), the
/// starts simply run in parallel, and no check is polled during them. Each start is independent of
/// the others and of where it runs, so the results are the same on any number of threads.
fn run_starts<T: Send>(
    points: &[Vec<f64>],
    search: &(impl Fn(&Vec<f64>, &dyn Fn() -> bool) -> Result<T> + Sync),
) -> Vec<Result<T>> {
    use std::sync::atomic::{AtomicBool, Ordering};
    if points.len() < 2 || rayon::current_thread_index().is_some() {
        use rayon::prelude::*;
        return points.par_iter().map(|x0| search(x0, &|| false)).collect();
    }
    let mut results: Vec<Option<Result<T>>> = (0..points.len()).map(|_| None).collect();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let (done, finished) = std::sync::mpsc::channel::<()>();
    rayon::in_place_scope(|scope| {
        for (slot, x0) in results.iter_mut().zip(points) {
            let stop = std::sync::Arc::clone(&stop);
            let done = done.clone();
            scope.spawn(move |_| {
                let stopped = || stop.load(Ordering::Relaxed);
                *slot = Some(if stopped() {
                    // Queued when the fit was interrupted: it does not begin.
                    Err(Error::Interrupted)
                } else {
                    let check = {
                        let stop = std::sync::Arc::clone(&stop);
                        move || stop.load(Ordering::Relaxed)
                    };
                    crate::interrupt::with_interrupt_check(std::time::Duration::ZERO, check, || {
                        search(x0, &stopped)
                    })
                });
                // The receiver outlives the scope; a failed send cannot happen.
                let _ = done.send(());
            });
        }
        // Polled whenever a start finishes and every 10 ms between (the check limits its own rate).
        let mut remaining = points.len();
        while remaining > 0 {
            if finished
                .recv_timeout(std::time::Duration::from_millis(10))
                .is_ok()
            {
                remaining -= 1;
            }
            if crate::interrupt::poll().is_err() {
                stop.store(true, Ordering::Relaxed);
            }
        }
    });
    results
        .into_iter()
        .map(|r| r.unwrap_or(Err(Error::Interrupted)))
        .collect()
}

impl<K: Kernel> GpConfig<K> {
    /// The log marginal likelihood of `y` (as [`super::Gp::log_marginal_likelihood`]) and its gradient
    /// with respect to the log of every hyper-parameter, in the order of
    /// [`GpConfig::hyperparameters`] (fixed ones included). `None` for the gradient when the kernel has
    /// no analytic derivatives ([`Kernel::gram_gradient_contractions`]).
    ///
    /// With `C = σ_f²K + σ_n²I`, `α = C⁻¹r` and `W = ααᵀ − C⁻¹`, the derivative along `log θ` is
    /// `½ Σ_ij W_ij ∂C_ij/∂log θ`: `½σ_f² Σ W∘∂K/∂log θ` for the kernel's, `½σ_f² Σ W∘K` for the
    /// signal variance and `½σ_n² tr W` for the noise. One factorisation and one inverse, O(n³).
    ///
    /// # Errors
    /// The errors of [`GpConfig::fit`].
    pub fn log_marginal_likelihood_with_gradient(
        &self,
        data: &K::Data,
        y: &[f64],
    ) -> Result<(f64, Option<Vec<f64>>)> {
        super::validate_training(&self.kernel, data, y)?;
        let s = super::Standardization::of(y);
        let m = self.mean.value();
        let r: Vec<f64> = y.iter().map(|v| (v - s.offset) / s.scale - m).collect();
        likelihood_and_gradient(self, data, &r, true)
    }
}

/// The log marginal likelihood of standardised residuals `r` and, when `gradient` is asked for and
/// the kernel has derivatives, its gradient in log space over every hyper-parameter (the kernel's,
/// then signal and noise variance).
///
/// # Errors
/// The factorisation's, and [`Error::NonFinite`] for a likelihood or gradient that is not finite.
fn likelihood_and_gradient<K: Kernel>(
    config: &GpConfig<K>,
    data: &K::Data,
    r: &[f64],
    gradient: bool,
) -> Result<(f64, Option<Vec<f64>>)> {
    let n = r.len();
    let mut gram = Mat::<f64>::zeros(n, n);
    config.kernel.gram(data, gram.as_mut());
    let covariance = config.covariance_from_gram(&gram);
    let factor = config.factorise(covariance.as_ref())?;
    let alpha = factor.solve_vec(r);
    let fit: f64 = r.iter().zip(&alpha).map(|(a, b)| a * b).sum();
    let value = -0.5 * fit
        - 0.5 * factor.log_determinant()
        - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    crate::error::ensure_finite("log marginal likelihood", &[value])?;
    if !gradient {
        return Ok((value, None));
    }
    // W = ααᵀ − C⁻¹ (of the factorised matrix, so jitter is accounted for).
    let mut w = factor.inverse();
    for j in 0..n {
        for i in 0..n {
            w[(i, j)] = alpha[i] * alpha[j] - w[(i, j)];
        }
    }
    // The repair ladder adds multiples of the mean diagonal m = mean(diag A): jitter `relative·m`, and
    // a clip floor `floor_relative·m` for the clipped eigenvalues. Their share of the gradient is
    // `on_mean_diagonal · ∂m/∂log θ`.
    let trace_before: f64 = (0..n).map(|i| w[(i, i)]).sum();
    let mean_diagonal = (0..n).map(|i| covariance[(i, i)]).sum::<f64>() / n as f64;
    let on_mean_diagonal = match factor.repair() {
        Repair::None => 0.0,
        Repair::Jitter { relative } => 0.5 * trace_before * relative,
        Repair::EigenvalueClip {
            floor,
            relative_jitter,
            ..
        } => {
            let (through, at_floor) =
                through_eigenvalue_clip(covariance.as_ref(), w.as_ref(), floor)?;
            w = through;
            0.5 * at_floor * floor / mean_diagonal + 0.5 * trace_before * relative_jitter
        }
    };
    let kernel_count = config.kernel.hyperparameters().len();
    let mut out = vec![0.0; kernel_count + 2];
    if !config
        .kernel
        .gram_gradient_contractions(data, w.as_ref(), &mut out[..kernel_count])
    {
        return Ok((value, None));
    }
    let (signal, noise) = (config.signal_variance(), config.noise_variance());
    out[..kernel_count]
        .iter_mut()
        .for_each(|g| *g *= 0.5 * signal);
    let mut weighted_gram = 0.0;
    let mut trace = 0.0;
    for j in 0..n {
        for i in 0..n {
            weighted_gram += w[(i, j)] * gram[(i, j)];
        }
        trace += w[(j, j)];
    }
    out[kernel_count] = 0.5 * signal * weighted_gram;
    out[kernel_count + 1] = 0.5 * noise * trace;
    if on_mean_diagonal != 0.0 {
        // ∂m/∂log θ: σ_f² times the kernel's mean-diagonal derivative (its contraction with I/n), σ_f²
        // times mean(diag K) for the signal variance, σ_n² for the noise.
        let mut diagonal = vec![0.0; kernel_count];
        let identity = Mat::<f64>::from_fn(n, n, |i, j| if i == j { 1.0 / n as f64 } else { 0.0 });
        config
            .kernel
            .gram_gradient_contractions(data, identity.as_ref(), &mut diagonal);
        let mean_gram_diagonal = (0..n).map(|i| gram[(i, i)]).sum::<f64>() / n as f64;
        for (o, d) in out.iter_mut().zip(&diagonal) {
            *o += on_mean_diagonal * signal * d;
        }
        out[kernel_count] += on_mean_diagonal * signal * mean_gram_diagonal;
        out[kernel_count + 1] += on_mean_diagonal * noise;
    }
    crate::error::ensure_finite("log marginal likelihood gradient", &out)?;
    Ok((value, Some(out)))
}

/// The weights of `dA` in `d log p` when the likelihood was evaluated at the clipped `Â = U f(Λ) Uᵀ`
/// (`f = max(·, floor)`, [`crate::linalg::repair_psd`]) of the covariance `A = U Λ Uᵀ`, given the
/// weights `w` of `dÂ`. By the Daleckii–Krein formula `dÂ = U (F ∘ Uᵀ dA U) Uᵀ` with the divided
/// differences `F_ij = (f(λ_i) − f(λ_j))/(λ_i − λ_j)` (`f'(λ_i)` where they coincide), so the weights of
/// `dA` are `U (F ∘ UᵀwU) Uᵀ`. The clipped eigenvalues sit at the floor, which moves with the
/// hyper-parameters too: also returns `Σ_{λ_i < floor} (UᵀwU)_ii`, the weight of `d floor`. One more
/// eigendecomposition, O(n³), only when clipping happened.
fn through_eigenvalue_clip(
    covariance: faer::MatRef<'_, f64>,
    w: faer::MatRef<'_, f64>,
    floor: f64,
) -> Result<(Mat<f64>, f64)> {
    let evd = covariance
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| Error::InvalidParameter {
            name: "covariance",
            value: covariance.nrows() as f64,
            reason: "the self-adjoint eigendecomposition did not converge",
        })?;
    let (u, lambda) = (evd.U(), evd.S().column_vector());
    let clip = |l: f64| l.max(floor);
    let mut m = u.transpose() * w * u;
    let at_floor: f64 = (0..m.nrows())
        .filter(|&i| lambda[i] < floor)
        .map(|i| m[(i, i)])
        .sum();
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let (a, b) = (lambda[i], lambda[j]);
            let divided = if (a - b).abs() > 1e-12 * a.abs().max(b.abs()).max(floor) {
                (clip(a) - clip(b)) / (a - b)
            } else if a > floor {
                1.0
            } else {
                0.0
            };
            m[(i, j)] *= divided;
        }
    }
    Ok((u * &m * u.transpose(), at_floor))
}

/// The eigendecomposition `K = U Λ Uᵀ` of a fixed kernel's Gram matrix and the residuals in its basis,
/// `r̃ = Uᵀr`: for every signal and noise variance the covariance `σ_f²K + σ_n²I` has eigenvalues
/// `σ_f²λ_i + σ_n²` in the same basis, so the likelihood and its two derivatives cost O(n) after one
/// O(n³) decomposition.
///
/// The repair ladder of [`GpConfig::fit`] acts on the eigenvalues alone (jitter shifts them all, clipping
/// raises those below the floor), so it is applied here to them, rung by rung, in the same order: no
/// repair when the smallest eigenvalue is positive, else the first jitter rung that makes it positive,
/// else eigenvalues raised to the clip floor. Only where a Cholesky factorisation and the sign of an
/// eigenvalue disagree (eigenvalues within rounding of 0) can the two differ; the chosen values are fitted
/// by [`GpConfig::fit`] in the end, whose likelihood is the one reported.
struct Spectrum {
    eigenvalues: Vec<f64>,
    squared_residuals: Vec<f64>,
    mean_gram_diagonal: f64,
}

impl Spectrum {
    fn new<K: Kernel>(config: &GpConfig<K>, data: &K::Data, r: &[f64]) -> Result<Self> {
        let n = r.len();
        let mut gram = Mat::<f64>::zeros(n, n);
        config.kernel.gram(data, gram.as_mut());
        crate::error::ensure_finite(
            "kernel Gram matrix",
            &(0..n).map(|i| gram[(i, i)]).collect::<Vec<f64>>(),
        )?;
        let mean_gram_diagonal = (0..n).map(|i| gram[(i, i)]).sum::<f64>() / n as f64;
        // Only the eigenvalues and the residuals' coordinates are needed, not the eigenvectors.
        let (eigenvalues, coordinates) =
            crate::linalg::eigenvalues_and_coordinates(gram.as_mut(), r).map_err(|_| {
                Error::InvalidParameter {
                    name: "kernel Gram matrix",
                    value: n as f64,
                    reason: "the self-adjoint eigendecomposition did not converge",
                }
            })?;
        let squared_residuals = coordinates.iter().map(|c| c * c).collect();
        Ok(Self {
            eigenvalues,
            squared_residuals,
            mean_gram_diagonal,
        })
    }

    /// The log likelihood at signal variance `signal` and noise variance `noise`, and its derivatives
    /// along their logs; `None` where the ladder of `config` would fail.
    fn likelihood<K: Kernel>(
        &self,
        config: &GpConfig<K>,
        signal: f64,
        noise: f64,
    ) -> Option<(f64, f64, f64)> {
        let n = self.eigenvalues.len();
        let smallest = signal
            * self
                .eigenvalues
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
            + noise;
        let mean_diagonal = signal * self.mean_gram_diagonal + noise;
        let scale = if mean_diagonal > 0.0 {
            mean_diagonal
        } else {
            1.0
        };
        // `relative` jitter added to every eigenvalue, or the clip floor (relative to `scale`).
        let jitter = std::iter::once(0.0)
            .chain(config.jitter.steps())
            .find(|&relative| smallest + relative * scale > 0.0);
        let (relative_jitter, floor) = match (jitter, &config.clip) {
            (Some(relative), _) => (relative, None),
            (None, Some(clip)) => (0.0, Some(clip.floor_relative() * scale)),
            (None, None) => return None,
        };
        // ∂scale/∂log σ_f² and ∂scale/∂log σ_n² (0 where scale is the fallback 1).
        let (scale_signal, scale_noise) = if mean_diagonal > 0.0 {
            (signal * self.mean_gram_diagonal, noise)
        } else {
            (0.0, 0.0)
        };
        let (mut value, mut d_signal, mut d_noise) = (0.0, 0.0, 0.0);
        for (&lambda, &r2) in self.eigenvalues.iter().zip(&self.squared_residuals) {
            let raw = signal * lambda + noise;
            let (c, dc_signal, dc_noise) = match floor {
                Some(floor) if raw < floor => {
                    let relative = floor / scale;
                    (floor, relative * scale_signal, relative * scale_noise)
                }
                _ => (
                    raw + relative_jitter * scale,
                    signal * lambda + relative_jitter * scale_signal,
                    noise + relative_jitter * scale_noise,
                ),
            };
            value -= 0.5 * (r2 / c + c.ln());
            let weight = 0.5 * (r2 / (c * c) - 1.0 / c);
            d_signal += weight * dc_signal;
            d_noise += weight * dc_noise;
        }
        value -= 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        (value.is_finite() && d_signal.is_finite() && d_noise.is_finite())
            .then_some((value, d_signal, d_noise))
    }
}

/// Whether `kernel` has analytic derivatives on `data` ([`Kernel::gram_gradient_contractions`]).
fn has_gradient<K: Kernel>(kernel: &K, data: &K::Data) -> bool {
    let n = data.len();
    let mut out = vec![0.0; kernel.hyperparameters().len()];
    kernel.gram_gradient_contractions(data, Mat::<f64>::zeros(n, n).as_ref(), &mut out)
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

    /// The O(n) spectral likelihood (one decomposition of the Gram matrix, `Spectrum`) against the
    /// factorised one (`likelihood_and_gradient`, itself checked against scikit-learn in
    /// `tests/gp_reference.rs`), value and both log-variance derivatives, over signal and noise
    /// variances from well conditioned to a noise 1e-6 of the signal (condition ~1e6·n). Tolerance
    /// 1e-8 relative (to 1 + |value|): both are backward stable, and the likelihood's sensitivity to a
    /// relative perturbation ε of the covariance is about n·ε·cond.
    #[test]
    fn the_spectral_likelihood_is_the_factorised_one() {
        for n in [1usize, 2, 15, 60] {
            let (x, y, config) = smooth_2d_problem(n);
            let r: Vec<f64> = y.iter().map(|v| v - 0.7).collect();
            let spectrum = Spectrum::new(&config, &x, &r).expect("decomposes");
            for (signal, noise) in [(1.0, 0.1), (3.0, 1e-3), (0.2, 2.0), (1.0, 1e-6)] {
                let trial = config
                    .clone()
                    .with_signal_variance(signal)
                    .and_then(|c| c.with_noise_variance(noise))
                    .expect("valid");
                let (value, d_signal, d_noise) =
                    spectrum.likelihood(&trial, signal, noise).expect("finite");
                let (want, gradient) =
                    likelihood_and_gradient(&trial, &x, &r, true).expect("factorises");
                let gradient = gradient.expect("the SE kernel has a gradient");
                let k = gradient.len() - 2;
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-8 * (1.0 + b.abs());
                assert!(
                    close(value, want),
                    "n = {n}, {signal}/{noise}: {value} vs {want}"
                );
                assert!(
                    close(d_signal, gradient[k]) && close(d_noise, gradient[k + 1]),
                    "n = {n}, {signal}/{noise}: ({d_signal}, {d_noise}) vs ({}, {})",
                    gradient[k],
                    gradient[k + 1]
                );
            }
        }
    }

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

    /// `n` scattered points in 2-d of a smooth function, and an SE model with both precisions free.
    fn smooth_2d_problem(n: usize) -> (Points, Vec<f64>, GpConfig<SquaredExponential>) {
        let rows: Vec<[f64; 2]> = (0..n)
            .map(|i| [i as f64 * 0.37 % 2.0, (i * i) as f64 * 0.11 % 1.5])
            .collect();
        let x = Points::from_rows(&rows).expect("valid");
        let y = rows
            .iter()
            .map(|r| (2.0 * r[0]).sin() + r[1] * r[1])
            .collect();
        let config = GpConfig::new(SquaredExponential::new(&[1.0, 1.0]).expect("valid"));
        (x, y, config)
    }

    /// `config`'s fit of the smooth problem with `options`, inside a 1-thread pool (a rayon thread: the
    /// plain parallel iterator, which runs the starts one after another there) and from this thread
    /// (which polls while the global pool runs the starts); asserts that the two are the same, the
    /// report and every hyper-parameter's bits, and returns the first.
    fn same_fit_on_one_thread_and_two(
        config: &GpConfig<SquaredExponential>,
        (x, y): (&Points, &[f64]),
        options: &FitOptions,
        what: &str,
    ) -> HyperFit<SquaredExponential> {
        let fit = || {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
            config
                .fit_hyperparameters(x.clone(), y, options, &mut rng)
                .expect("fit")
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a thread pool")
            .install(fit);
        let two = fit();
        assert_eq!(one.report, two.report, "{what}");
        let bits = |f: &HyperFit<SquaredExponential>| {
            f.gp.config()
                .hyperparameters()
                .iter()
                .map(|p| p.log_value.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&one), bits(&two), "{what}");
        one
    }

    /// The starts run in parallel: the fit (values, report, every start's likelihood) must not depend on
    /// the number of threads or on the path that runs them, for both searches, on a kernel fitted by
    /// the general path.
    #[test]
    fn parallel_starts_give_the_fit_of_one_thread_bit_for_bit() {
        let (x, y, config) = smooth_2d_problem(12);
        for method in [FitMethod::NelderMead, FitMethod::Gradient] {
            let options = FitOptions::default().with_method(method);
            let fit =
                same_fit_on_one_thread_and_two(&config, (&x, &y), &options, &format!("{method:?}"));
            assert_eq!(fit.report.start_values.len(), options.starts());
        }
    }

    /// The profile search (one free kernel hyper-parameter: here the second scale is fixed) runs its
    /// grid in parallel: the same test, at a full fit (5 starts: the whole box) and at a warm one
    /// (1 start: a neighbourhood).
    #[test]
    fn the_profile_search_gives_the_fit_of_one_thread_bit_for_bit() {
        let (x, y, mut config) = smooth_2d_problem(12);
        config.kernel_mut().set_fixed(1, true).expect("valid");
        for starts in [5, 1] {
            let options = FitOptions::default().with_starts(starts).expect("valid");
            let fit =
                same_fit_on_one_thread_and_two(&config, (&x, &y), &options, &format!("{starts}"));
            // The profile's grid: the own value and 9 points, or the own value and 4 neighbours
            // (perhaps extended).
            assert!(
                fit.report.start_values.len() >= if starts > 1 { 10 } else { 5 },
                "{:?}",
                fit.report
            );
            assert_eq!(fit.report.starts, starts);
        }
    }

    /// `config`'s default fit of the smooth problem (30 points) under an interrupt check that says stop
    /// at its third poll; asserts that it ended with `Error::Interrupted` at exactly that poll.
    fn stopped_at_the_third_poll(config: &GpConfig<SquaredExponential>) {
        let (x, y, _) = smooth_2d_problem(30);
        let polls = std::rc::Rc::new(std::cell::Cell::new(0usize));
        let counted = std::rc::Rc::clone(&polls);
        let result = crate::interrupt::with_interrupt_check(
            std::time::Duration::ZERO,
            move || {
                counted.set(counted.get() + 1);
                counted.get() >= 3
            },
            || {
                let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
                config.fit_hyperparameters(x.clone(), &y, &FitOptions::default(), &mut rng)
            },
        );
        assert!(matches!(result, Err(Error::Interrupted)), "{result:?}");
        assert_eq!(polls.get(), 3);
    }

    /// A stop asked while the starts run ends the fit with `Error::Interrupted`: the calling thread
    /// polls its check while the starts run on rayon's threads (at least once as each finishes), and
    /// they stop on its signal. Here the check says stop at its third poll, which comes before the five
    /// starts are all done (a fit that polled only after its parallel starts would poll once and
    /// finish).
    #[test]
    fn a_stop_during_the_parallel_starts_interrupts_the_fit() {
        stopped_at_the_third_poll(&smooth_2d_problem(30).2);
    }

    /// The same for the profile search, during its grid or its golden-section steps (each polls).
    #[test]
    fn a_stop_during_the_profile_search_interrupts_the_fit() {
        let mut config = smooth_2d_problem(30).2;
        config.kernel_mut().set_fixed(1, true).expect("valid");
        stopped_at_the_third_poll(&config);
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
