//! CMA-ES (Hansen & Ostermeier 2001; Hansen, "The CMA Evolution Strategy: A Tutorial", 2016) over the
//! policy parameters, one candidate θ per episode.
//!
//! # The optimiser
//! [`CmaEs`] is the (μ/μ_w, λ)-CMA-ES of the tutorial's Algorithm (its appendix A and table 1), with
//! its default constants: λ = 4 + ⌊3 ln n⌋, μ = ⌊λ/2⌋, log-rank weights `ln(μ + ½) − ln i` normalised
//! to sum 1, cumulation constants `c_c`, `c_σ`, learning rates `c_1`, `c_μ` and damping `d_σ` as in the
//! tutorial, weighted recombination of the mean, the evolution paths `p_σ` (conjugate, through
//! `C^{−½} = B D⁻¹ Bᵀ`) and `p_c` with the `h_σ` stall of `p_c`, the rank-one and rank-μ updates of C
//! (with the tutorial's `(1 − h_σ²) c_c (2 − c_c)` correction of `c_1`), and cumulative step-size
//! adaptation. C is eigendecomposed (faer's self-adjoint eigensolver, lower triangle) after every
//! generation, which is cheap at the few parameters of the policies; eigenvalues below 1e-14 of the
//! largest (rounding can make them slightly negative) are raised to that floor.
//!
//! It is an ask/tell optimiser that *minimises*: [`CmaEs::ask`] hands out the candidates of the
//! current generation one at a time, and [`CmaEs::tell`] takes their values in the same order; after
//! the λ-th value the distribution is updated. All normal draws come from the generator passed in
//! (Box–Muller on `random_range(0.0..1.0)` pairs).
//!
//! # Bounds
//! With a box, a sampled candidate is *clipped* to it coordinate-wise, and the clipped point is both
//! evaluated and used in the update (a "Lamarckian" repair): the mean is a convex combination of
//! points in the box and so stays in it. The alternative, Hansen's box transformation, would keep
//! the distribution unclipped but bends the fitness landscape near the walls; clipping is the simpler
//! rule to state and the policies' walls are soft anyway (only θ's direction changes the executed
//! action).
//!
//! # As an episode method
//! [`CmaEsMethod`] (name `cma-es`) runs one candidate per episode (one episode = one fitness
//! evaluation, fitness = −return) on the domain's parameter box, starting from the box centre with
//! σ₀ = [`CmaEsSettings::sigma0_fraction`] · (hi − lo) (0.3 by default; the boxes are cubes, so one σ
//! serves every coordinate — for a box with unequal sides the largest side is used). A generation
//! left incomplete by the episode budget is not told.

use faer::{Mat, Side};
use rand::{Rng, RngExt};

use super::{EpisodeMethod, MethodResult, ParameterEpisodes, Sink};
use crate::search::SearchError;
use crate::seeding::Pcg64;

/// Relative floor of C's eigenvalues (see the module documentation).
pub const EIGENVALUE_FLOOR: f64 = 1e-14;

/// The default population size λ = 4 + ⌊3 ln n⌋ for `n` parameters.
pub fn default_population(n: usize) -> usize {
    4 + (3.0 * (n as f64).ln()).floor() as usize
}

/// The CMA-ES state (see the module documentation).
#[derive(Debug, Clone)]
pub struct CmaEs {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mueff: f64,
    cc: f64,
    cs: f64,
    c1: f64,
    cmu: f64,
    damps: f64,
    chi_n: f64,
    mean: Vec<f64>,
    sigma: f64,
    /// Covariance, row-major n × n.
    c: Vec<f64>,
    /// Eigenvectors of C, row-major (column j is eigenvector j).
    b: Vec<f64>,
    /// Square roots of C's eigenvalues.
    d: Vec<f64>,
    pc: Vec<f64>,
    ps: Vec<f64>,
    bounds: Option<Vec<(f64, f64)>>,
    generation: usize,
    /// The current generation's candidates, row-major λ × n, and how many were asked and told.
    population: Vec<f64>,
    asked: usize,
    values: Vec<f64>,
}

impl CmaEs {
    /// CMA-ES from `mean` with step size `sigma`, λ = `population` (≥ 2; `None` for
    /// [`default_population`]) and optional `bounds` (one `(lo, hi)` per coordinate, lo < hi; the mean
    /// must lie inside).
    ///
    /// # Errors
    /// [`SearchError::InvalidConfig`] for an empty or non-finite mean, a σ that is not finite and
    /// positive, λ < 2, or bounds of the wrong length, inverted, non-finite or not containing the mean.
    pub fn new(
        mean: &[f64],
        sigma: f64,
        population: Option<usize>,
        bounds: Option<&[(f64, f64)]>,
    ) -> Result<Self, SearchError> {
        let invalid =
            |setting: &'static str, reason: String| SearchError::InvalidConfig { setting, reason };
        let n = mean.len();
        if n == 0 {
            return Err(invalid("mean", "needs at least one coordinate".into()));
        }
        if let Some(v) = mean.iter().find(|v| !v.is_finite()) {
            return Err(invalid("mean", format!("must be finite, got {v}")));
        }
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(invalid(
                "sigma",
                format!("must be finite and > 0, got {sigma}"),
            ));
        }
        let lambda = population.unwrap_or_else(|| default_population(n));
        if lambda < 2 {
            return Err(invalid(
                "population",
                format!("must be at least 2, got {lambda}"),
            ));
        }
        if let Some(bounds) = bounds {
            if bounds.len() != n {
                return Err(invalid(
                    "bounds",
                    format!("needs {n} intervals, got {}", bounds.len()),
                ));
            }
            for (i, (&(lo, hi), &m)) in bounds.iter().zip(mean).enumerate() {
                if !(lo.is_finite() && hi.is_finite() && lo < hi && (lo..=hi).contains(&m)) {
                    return Err(invalid(
                        "bounds",
                        format!(
                            "coordinate {i}: [{lo}, {hi}] must be finite, lo < hi, and contain the mean {m}"
                        ),
                    ));
                }
            }
        }
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| (mu as f64 + 0.5).ln() - (i as f64).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let nf = n as f64;
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let damps = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let mut identity = vec![0.0; n * n];
        for i in 0..n {
            identity[i * n + i] = 1.0;
        }
        Ok(Self {
            n,
            lambda,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n,
            mean: mean.to_vec(),
            sigma,
            c: identity.clone(),
            b: identity,
            d: vec![1.0; n],
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            bounds: bounds.map(<[_]>::to_vec),
            generation: 0,
            population: Vec::with_capacity(lambda * n),
            asked: 0,
            values: Vec::with_capacity(lambda),
        })
    }

    /// Population size λ.
    pub fn population_size(&self) -> usize {
        self.lambda
    }

    /// The distribution mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Completed generations.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// The next candidate to evaluate (clipped to the bounds, if any). The first ask of a generation
    /// draws all λ candidates.
    ///
    /// # Errors
    /// [`SearchError::InvalidConfig`] (setting `tell`) when the λ candidates of the generation have all
    /// been asked and not all told.
    pub fn ask<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<Vec<f64>, SearchError> {
        if self.asked == self.lambda {
            return Err(SearchError::InvalidConfig {
                setting: "tell",
                reason: "every candidate of the generation was asked; tell their values first"
                    .into(),
            });
        }
        if self.asked == 0 {
            self.sample_population(rng);
        }
        let n = self.n;
        let x = self.population[self.asked * n..(self.asked + 1) * n].to_vec();
        self.asked += 1;
        Ok(x)
    }

    fn sample_population<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        let n = self.n;
        self.population.clear();
        let mut z = vec![0.0; n];
        for _ in 0..self.lambda {
            standard_normals(rng, &mut z);
            for i in 0..n {
                // y = B D z
                let y: f64 = (0..n).map(|j| self.b[i * n + j] * self.d[j] * z[j]).sum();
                let mut x = self.mean[i] + self.sigma * y;
                if let Some(bounds) = &self.bounds {
                    x = x.clamp(bounds[i].0, bounds[i].1);
                }
                self.population.push(x);
            }
        }
    }

    /// The value (to be minimised) of the oldest asked candidate not yet told; the λ-th value of a
    /// generation updates the distribution.
    ///
    /// # Errors
    /// [`SearchError::InvalidConfig`] (setting `tell`) for a value with no asked candidate or a NaN
    /// value (±∞ are ranked as they are), and [`SearchError::Core`] when the update breaks down
    /// numerically (non-finite σ or C, or the eigendecomposition fails).
    pub fn tell(&mut self, value: f64) -> Result<(), SearchError> {
        if self.values.len() >= self.asked {
            return Err(SearchError::InvalidConfig {
                setting: "tell",
                reason: "no asked candidate is waiting for its value".into(),
            });
        }
        if value.is_nan() {
            return Err(SearchError::InvalidConfig {
                setting: "tell",
                reason: "the value is NaN".into(),
            });
        }
        self.values.push(value);
        if self.values.len() == self.lambda {
            self.update()?;
            self.values.clear();
            self.asked = 0;
            self.generation += 1;
        }
        Ok(())
    }

    fn update(&mut self) -> Result<(), SearchError> {
        let n = self.n;
        let mut order: Vec<usize> = (0..self.lambda).collect();
        order.sort_by(|&a, &b| self.values[a].total_cmp(&self.values[b]));
        let old = self.mean.clone();
        let sigma = self.sigma;
        // Steps y_i = (x_i:λ − m_old)/σ of the μ best.
        let steps: Vec<Vec<f64>> = order[..self.weights.len()]
            .iter()
            .map(|&k| {
                (0..n)
                    .map(|i| (self.population[k * n + i] - old[i]) / sigma)
                    .collect()
            })
            .collect();
        let mut yw = vec![0.0; n];
        for (w, y) in self.weights.iter().zip(&steps) {
            for i in 0..n {
                yw[i] += w * y[i];
            }
        }
        for i in 0..n {
            self.mean[i] = old[i] + sigma * yw[i];
        }
        // C^{-1/2} y_w = B D⁻¹ Bᵀ y_w
        let bt_yw: Vec<f64> = (0..n)
            .map(|j| (0..n).map(|i| self.b[i * n + j] * yw[i]).sum::<f64>() / self.d[j])
            .collect();
        let cs_norm = (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        for i in 0..n {
            let c_inv_half: f64 = (0..n).map(|j| self.b[i * n + j] * bt_yw[j]).sum();
            self.ps[i] = (1.0 - self.cs) * self.ps[i] + cs_norm * c_inv_half;
        }
        let ps_norm = self.ps.iter().map(|p| p * p).sum::<f64>().sqrt();
        let generations = (self.generation + 1) as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - self.cs).powf(2.0 * generations)).sqrt() / self.chi_n
            < 1.4 + 2.0 / (n as f64 + 1.0);
        let h = if h_sigma { 1.0 } else { 0.0 };
        let cc_norm = (self.cc * (2.0 - self.cc) * self.mueff).sqrt();
        for i in 0..n {
            self.pc[i] = (1.0 - self.cc) * self.pc[i] + h * cc_norm * yw[i];
        }
        // The tutorial's c1·(1 − h_σ²)·c_c(2 − c_c) puts back the variance the stalled p_c misses.
        let c1a = self.c1 * (1.0 - (1.0 - h * h) * self.cc * (2.0 - self.cc));
        let weight_sum: f64 = self.weights.iter().sum();
        let keep = 1.0 - c1a - self.cmu * weight_sum;
        for i in 0..n {
            for j in 0..=i {
                let rank_mu: f64 = self
                    .weights
                    .iter()
                    .zip(&steps)
                    .map(|(w, y)| w * y[i] * y[j])
                    .sum();
                let v = keep * self.c[i * n + j]
                    + self.c1 * self.pc[i] * self.pc[j]
                    + self.cmu * rank_mu;
                self.c[i * n + j] = v;
                self.c[j * n + i] = v;
            }
        }
        self.sigma *= ((self.cs / self.damps) * (ps_norm / self.chi_n - 1.0)).exp();
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return Err(numerical("CMA-ES step size", self.sigma));
        }
        if let Some((index, &value)) = self.c.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SearchError::Core(bbk_core::Error::NonFinite {
                what: "CMA-ES covariance",
                index,
                value,
            }));
        }
        self.decompose()
    }

    fn decompose(&mut self) -> Result<(), SearchError> {
        let n = self.n;
        let matrix = Mat::from_fn(n, n, |i, j| self.c[i * n + j]);
        let evd = matrix
            .self_adjoint_eigen(Side::Lower)
            .map_err(|_| numerical("CMA-ES covariance eigendecomposition", n as f64))?;
        let (u, s) = (evd.U(), evd.S());
        let largest = (0..n).map(|i| s[i]).fold(0.0_f64, f64::max);
        if !(largest.is_finite() && largest > 0.0) {
            return Err(numerical("CMA-ES covariance eigenvalues", largest));
        }
        let floor = largest * EIGENVALUE_FLOOR;
        for j in 0..n {
            self.d[j] = s[j].max(floor).sqrt();
            for i in 0..n {
                self.b[i * n + j] = u[(i, j)];
            }
        }
        Ok(())
    }
}

fn numerical(what: &'static str, value: f64) -> SearchError {
    SearchError::Core(bbk_core::Error::NonFinite {
        what,
        index: 0,
        value,
    })
}

/// Fills `out` with standard normal draws (Box–Muller, two per pair of uniforms).
fn standard_normals<R: Rng + ?Sized>(rng: &mut R, out: &mut [f64]) {
    let mut i = 0;
    while i < out.len() {
        // 1 − u is in (0, 1], so its logarithm is finite.
        let u1: f64 = 1.0 - rng.random_range(0.0..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        let r = (-2.0 * u1.ln()).sqrt();
        let angle = std::f64::consts::TAU * u2;
        out[i] = r * angle.cos();
        if i + 1 < out.len() {
            out[i + 1] = r * angle.sin();
        }
        i += 2;
    }
}

/// Settings of [`CmaEsMethod`].
#[derive(Debug, Clone, PartialEq)]
pub struct CmaEsSettings {
    /// σ₀ as a fraction of the box's (largest) side, finite and > 0 (default 0.3).
    pub sigma0_fraction: f64,
    /// λ (≥ 2); `None` for [`default_population`] of the parameter count.
    pub population: Option<usize>,
}

impl Default for CmaEsSettings {
    fn default() -> Self {
        Self {
            sigma0_fraction: 0.3,
            population: None,
        }
    }
}

/// CMA-ES as an [`EpisodeMethod`] (name `cma-es`; see the module documentation). Normal draws come
/// from `Pcg64::from_seed(seed)`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CmaEsMethod {
    /// The settings; `None` takes [`CmaEsSettings::default`].
    pub settings: Option<CmaEsSettings>,
}

impl EpisodeMethod for CmaEsMethod {
    fn name(&self) -> &'static str {
        "cma-es"
    }

    fn run(&self, domain: &str, episodes: usize, seed: u64, sink: Sink<'_>) -> MethodResult {
        let settings = self.settings.clone().unwrap_or_default();
        let fraction = settings.sigma0_fraction;
        if !(fraction.is_finite() && fraction > 0.0) {
            return Err(SearchError::InvalidConfig {
                setting: "sigma0_fraction",
                reason: format!("must be finite and > 0, got {fraction}"),
            });
        }
        let mut runner = ParameterEpisodes::new(domain, episodes, seed)?;
        let bounds = runner.parameter_box().to_vec();
        let centre: Vec<f64> = bounds.iter().map(|&(lo, hi)| 0.5 * (lo + hi)).collect();
        let side = bounds.iter().map(|&(lo, hi)| hi - lo).fold(0.0, f64::max);
        let mut cma = CmaEs::new(&centre, fraction * side, settings.population, Some(&bounds))?;
        let mut rng = Pcg64::from_seed(seed);
        for index in 0..episodes {
            let theta = cma.ask(&mut rng)?;
            let episode = runner.run(&theta, index)?;
            cma.tell(-episode.episode_return)?;
            sink(&episode);
        }
        Ok(())
    }

    /// The settings (the defaults unless given), as their debug text, and the domain's box.
    fn definition(&self, domain: &str, _episodes: usize) -> Result<serde_json::Value, SearchError> {
        let settings = self.settings.clone().unwrap_or_default();
        let bounds = crate::search::search_domain(domain)?.parameter_box();
        Ok(serde_json::json!({ "cma-es": format!("{settings:?}"), "box": bounds }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| v * v).sum()
    }

    fn rosenbrock(x: &[f64]) -> f64 {
        x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }

    /// Hansen's `felli`: condition number 1e6.
    fn ellipsoid(x: &[f64]) -> f64 {
        let n = x.len();
        x.iter()
            .enumerate()
            .map(|(i, v)| 1e6_f64.powf(i as f64 / (n - 1) as f64) * v * v)
            .sum()
    }

    /// Evaluations until the best value is below `target`, or `None` within `budget`.
    fn evaluations_to(
        f: fn(&[f64]) -> f64,
        x0: &[f64],
        sigma: f64,
        target: f64,
        budget: usize,
        seed: u64,
    ) -> Option<usize> {
        let mut cma = CmaEs::new(x0, sigma, None, None).expect("valid");
        let mut rng = Pcg64::from_seed(seed);
        for evaluation in 1..=budget {
            let x = cma.ask(&mut rng).expect("asks");
            let value = f(&x);
            if value < target {
                return Some(evaluation);
            }
            cma.tell(value).expect("tells");
        }
        None
    }

    /// Median over five seeds of the evaluations to 1e-8, with all five required to succeed.
    fn median_evaluations(f: fn(&[f64]) -> f64, x0: &[f64], sigma: f64, budget: usize) -> usize {
        let mut counts: Vec<usize> = (0..5)
            .map(|seed| {
                evaluations_to(f, x0, sigma, 1e-8, budget, seed)
                    .unwrap_or_else(|| panic!("seed {seed}: no 1e-8 within {budget}"))
            })
            .collect();
        counts.sort_unstable();
        eprintln!("evaluations to 1e-8: {counts:?}");
        counts[2]
    }

    // Reference figures (approximate, from Hansen's tutorial and the `cmaes.m`/`purecma` demos; not
    // re-measured against pycma here): for n = 10 with the default λ = 10, sphere ≈ 1 000–1 500,
    // ellipsoid (condition 1e6) and Rosenbrock ≈ 5 000–7 000 evaluations to 1e-8. Measured here
    // (medians of five seeds): sphere 1 335, ellipsoid 5 752, Rosenbrock 5 765. The windows are
    // about ±20 % around the measured medians: with the rank-μ update removed the ellipsoid takes a
    // median 7 570 evaluations and fails its window.
    #[test]
    fn sphere_in_ten_dimensions_reaches_1e_8_at_the_reference_speed() {
        let median = median_evaluations(sphere, &[1.0; 10], 0.5, 5000);
        assert!((1_100..=1_600).contains(&median), "{median}");
    }

    #[test]
    fn ellipsoid_in_ten_dimensions_reaches_1e_8_at_the_reference_speed() {
        let median = median_evaluations(ellipsoid, &[1.0; 10], 0.5, 20_000);
        assert!((4_600..=6_900).contains(&median), "{median}");
    }

    #[test]
    fn rosenbrock_in_ten_dimensions_reaches_1e_8_at_the_reference_speed() {
        let median = median_evaluations(rosenbrock, &[0.0; 10], 0.5, 30_000);
        assert!((4_600..=6_900).contains(&median), "{median}");
    }

    #[test]
    fn default_constants_match_the_tutorial() {
        let cma = CmaEs::new(&[0.0; 10], 1.0, None, None).expect("valid");
        // Table 1 of the tutorial for n = 10: λ = 10, μ = 5, μ_eff ≈ 3.17.
        assert_eq!(cma.population_size(), 10);
        assert_eq!(cma.weights.len(), 5);
        assert!((cma.mueff - 3.1672).abs() < 1e-3, "{}", cma.mueff);
        assert!((cma.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(cma.weights.windows(2).all(|w| w[0] > w[1]));
    }

    #[test]
    fn candidates_stay_in_the_box_and_the_mean_with_them() {
        let bounds = vec![(-1.0, 1.0); 3];
        let mut cma = CmaEs::new(&[0.0; 3], 5.0, None, Some(&bounds)).expect("valid");
        let mut rng = Pcg64::from_seed(3);
        let mut clipped = 0;
        for _ in 0..20 * cma.population_size() {
            let x = cma.ask(&mut rng).expect("asks");
            assert!(x.iter().all(|v| (-1.0..=1.0).contains(v)), "{x:?}");
            clipped += x.iter().filter(|v| v.abs() >= 1.0).count();
            // Minimum at a corner outside-ish: pushes every coordinate to +1.
            cma.tell(-x.iter().sum::<f64>()).expect("tells");
            assert!(cma.mean().iter().all(|v| (-1.0..=1.0).contains(v)));
        }
        // σ = 5 on a box of side 2: most draws leave it, so clipping was exercised.
        assert!(clipped > 0);
        assert!(cma.mean().iter().all(|&v| v > 0.9), "{:?}", cma.mean());
    }

    #[test]
    fn misuse_and_bad_settings_are_typed_errors() {
        let mut cma = CmaEs::new(&[0.0; 2], 1.0, Some(2), None).expect("valid");
        assert!(cma.tell(1.0).is_err(), "nothing asked");
        let mut rng = Pcg64::from_seed(0);
        cma.ask(&mut rng).expect("asks");
        cma.ask(&mut rng).expect("asks");
        assert!(cma.ask(&mut rng).is_err(), "generation exhausted");
        assert!(cma.tell(f64::NAN).is_err());
        assert!(CmaEs::new(&[], 1.0, None, None).is_err());
        assert!(CmaEs::new(&[0.0], 0.0, None, None).is_err());
        assert!(CmaEs::new(&[0.0], 1.0, Some(1), None).is_err());
        assert!(CmaEs::new(&[f64::NAN], 1.0, None, None).is_err());
        assert!(CmaEs::new(&[2.0], 1.0, None, Some(&[(-1.0, 1.0)])).is_err());
        assert!(CmaEs::new(&[0.0], 1.0, None, Some(&[(1.0, -1.0)])).is_err());
        for settings in [
            CmaEsSettings {
                sigma0_fraction: 0.0,
                population: None,
            },
            CmaEsSettings {
                sigma0_fraction: f64::INFINITY,
                population: None,
            },
            CmaEsSettings {
                sigma0_fraction: 0.3,
                population: Some(1),
            },
        ] {
            let method = CmaEsMethod {
                settings: Some(settings),
            };
            assert!(matches!(
                method.run("cartpole", 2, 0, &mut |_| panic!("must not run")),
                Err(SearchError::InvalidConfig { .. })
            ));
        }
    }

    #[test]
    fn cma_es_runs_every_domain_and_reports_each_episode_in_order() {
        for domain in crate::registry::domain_names() {
            let method = CmaEsMethod::default();
            assert_eq!(method.name(), "cma-es");
            let mut seen = Vec::new();
            method
                .run(domain, 12, 4, &mut |e| seen.push(e.clone()))
                .expect("runs");
            assert_eq!(
                seen.iter().map(|e| e.episode).collect::<Vec<_>>(),
                (1..=12).collect::<Vec<_>>()
            );
            assert!(
                seen.iter()
                    .all(|e| e.length >= 1 && e.episode_return.is_finite())
            );
            let mut again = Vec::new();
            method
                .run(domain, 12, 4, &mut |e| again.push(e.clone()))
                .expect("runs");
            assert_eq!(seen, again, "{domain}");
        }
    }

    #[test]
    fn cma_es_solves_mountain_car() {
        // An end-to-end check of the wiring (fitness = −return, one episode per candidate): pushing
        // with the velocity solves mountain car, and the search must find such a θ within 60
        // episodes. Random draws find one too, so this does not test the update itself; the
        // benchmark functions above do.
        let mut best = f64::NEG_INFINITY;
        CmaEsMethod::default()
            .run("mountain-car", 60, 1, &mut |e| {
                best = best.max(e.episode_return)
            })
            .expect("runs");
        assert!(best >= -100.0, "{best}");
    }
}
