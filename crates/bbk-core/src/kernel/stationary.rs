//! Stationary kernels with automatic relevance determination (one scale per input dimension).

use faer::{MatMut, MatRef};

use super::{HyperParameter, Kernel, Points};
use crate::error::{Error, Result, ensure_len, ensure_positive};

/// The radial profile of a stationary kernel: `k(x, y) = profile(Σ_d w_d (x_d − y_d)²)`.
pub trait Profile: Copy + Clone + Default + Send + Sync + std::fmt::Debug + 'static {
    /// Name of the per-dimension hyper-parameter (`rho`, `length_scale`).
    const PARAMETER: &'static str;
    /// The kernel's [`Kernel::label`] (`se`, `matern`: the spellings of the command line).
    const LABEL: &'static str;
    /// Default search bounds of that parameter on its natural scale.
    const DEFAULT_BOUNDS: (f64, f64);
    /// The weight `w_d` of the weighted squared distance, from the parameter.
    fn weight(parameter: f64) -> f64;
    /// `∂w_d/∂(log parameter)`, from the parameter.
    fn weight_log_derivative(parameter: f64) -> f64;
    /// The correlation at weighted squared distance `r2 ≥ 0`.
    fn correlation(r2: f64) -> f64;
    /// `∂k/∂r²` at `r2 ≥ 0` (finite at 0).
    fn correlation_slope(r2: f64) -> f64;
}

/// `k = exp(−½ r²)` with `r² = Σ ρ_d Δ_d²`: the paper's squared exponential with precisions `ρ_d`.
#[derive(Debug, Clone, Copy, Default)]
pub struct SquaredExponentialProfile;

impl Profile for SquaredExponentialProfile {
    const PARAMETER: &'static str = "rho";
    const LABEL: &'static str = "se";
    /// ρ = 1/ℓ², so these are scikit-learn's default length-scale bounds (1e-5, 1e5) expressed as precisions.
    const DEFAULT_BOUNDS: (f64, f64) = (1e-10, 1e10);
    #[inline]
    fn weight(rho: f64) -> f64 {
        rho
    }
    #[inline]
    fn weight_log_derivative(rho: f64) -> f64 {
        rho
    }
    #[inline]
    fn correlation(r2: f64) -> f64 {
        (-0.5 * r2).exp()
    }
    #[inline]
    fn correlation_slope(r2: f64) -> f64 {
        -0.5 * (-0.5 * r2).exp()
    }
}

/// `k = (1 + √5 r + 5r²/3) exp(−√5 r)` with `r² = Σ Δ_d²/ℓ_d²`: Matérn with ν = 5/2.
#[derive(Debug, Clone, Copy, Default)]
pub struct Matern52Profile;

impl Profile for Matern52Profile {
    const PARAMETER: &'static str = "length_scale";
    const LABEL: &'static str = "matern";
    /// scikit-learn's default length-scale bounds.
    const DEFAULT_BOUNDS: (f64, f64) = (1e-5, 1e5);
    #[inline]
    fn weight(length_scale: f64) -> f64 {
        1.0 / (length_scale * length_scale)
    }
    /// `w = ℓ⁻²`, so `∂w/∂log ℓ = −2ℓ⁻²`.
    #[inline]
    fn weight_log_derivative(length_scale: f64) -> f64 {
        -2.0 / (length_scale * length_scale)
    }
    /// With `s = √(5r²)`: `dk/ds = −s(1 + s)e^{−s}/3` and `ds/dr² = 5/(2s)`, so `dk/dr² = −5(1 + s)e^{−s}/6`.
    #[inline]
    fn correlation_slope(r2: f64) -> f64 {
        let s = (5.0 * r2).sqrt();
        if s >= 800.0 {
            return 0.0;
        }
        -5.0 / 6.0 * (1.0 + s) * (-s).exp()
    }
    #[inline]
    fn correlation(r2: f64) -> f64 {
        let s = (5.0 * r2).sqrt();
        // exp(−s) underflows to zero long before this; the cut keeps an infinite distance from giving ∞·0.
        if s >= 800.0 {
            return 0.0;
        }
        (1.0 + s + s * s / 3.0) * (-s).exp()
    }
}

/// A stationary ARD kernel over points in ℝᵈ; use the aliases [`SquaredExponential`] and [`Matern52`].
#[derive(Debug, Clone)]
pub struct Stationary<P: Profile> {
    parameters: Vec<HyperParameter>,
    /// `w_d`, kept in step with `parameters`.
    weights: Vec<f64>,
    _profile: P,
}

/// Squared exponential kernel `exp(−½ (x−y)ᵀ diag(ρ) (x−y))` with per-dimension precisions ρ, as in
/// Wilson, Fern & Tadepalli (2011).
pub type SquaredExponential = Stationary<SquaredExponentialProfile>;

/// Matérn 5/2 kernel with per-dimension length-scales.
pub type Matern52 = Stationary<Matern52Profile>;

impl SquaredExponential {
    /// A squared exponential with precisions `rho` (one per input dimension, each > 0).
    ///
    /// ```
    /// use bbk_core::kernel::SquaredExponential;
    /// let k = SquaredExponential::new(&[1.0, 4.0])?;
    /// assert_eq!(k.dim(), 2);
    /// assert!(SquaredExponential::new(&[1.0, -1.0]).is_err());
    /// # Ok::<(), bbk_core::Error>(())
    /// ```
    pub fn new(rho: &[f64]) -> Result<Self> {
        Self::from_parameters(rho)
    }

    /// The precisions ρ.
    pub fn precisions(&self) -> Vec<f64> {
        self.parameter_values()
    }
}

impl Matern52 {
    /// A Matérn 5/2 kernel with `length_scales` (one per input dimension, each > 0).
    pub fn new(length_scales: &[f64]) -> Result<Self> {
        Self::from_parameters(length_scales)
    }

    /// The length-scales ℓ.
    pub fn length_scales(&self) -> Vec<f64> {
        self.parameter_values()
    }
}

impl<P: Profile> Stationary<P> {
    fn from_parameters(values: &[f64]) -> Result<Self> {
        if values.is_empty() {
            return Err(Error::Empty {
                what: "kernel scale parameters",
            });
        }
        for &v in values {
            ensure_positive(P::PARAMETER, v)?;
        }
        let (lo, hi) = P::DEFAULT_BOUNDS;
        let parameters = values
            .iter()
            .enumerate()
            .map(|(d, &v)| {
                HyperParameter::new(format!("{}[{d}]", P::PARAMETER), v, lo.min(v), hi.max(v))
            })
            .collect();
        let weights = values.iter().map(|&v| P::weight(v)).collect();
        Ok(Self {
            parameters,
            weights,
            _profile: P::default(),
        })
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.weights.len()
    }

    fn parameter_values(&self) -> Vec<f64> {
        self.parameters.iter().map(HyperParameter::value).collect()
    }

    /// The kernel between two points (for tests and one-off use; batch methods are the fast path).
    #[inline]
    pub fn eval(&self, x: &[f64], y: &[f64]) -> f64 {
        P::correlation(weighted_squared_distance(x, y, &self.weights))
    }
}

#[inline]
fn weighted_squared_distance(x: &[f64], y: &[f64], w: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .zip(w)
        .map(|((a, b), w)| w * (a - b) * (a - b))
        .sum()
}

impl<P: Profile> Kernel for Stationary<P> {
    type Data = Points;
    type Query = Points;

    fn query_len(&self, query: &Points) -> usize {
        query.len()
    }

    fn check_data(&self, data: &Points) -> Result<()> {
        ensure_len(
            "training point dimension vs kernel dimension",
            self.dim(),
            data.dim(),
        )
    }

    fn check_query(&self, query: &Points, _data: &Points) -> Result<()> {
        ensure_len(
            "query point dimension vs kernel dimension",
            self.dim(),
            query.dim(),
        )
    }

    fn gram(&self, data: &Points, mut out: MatMut<'_, f64>) {
        let n = data.len();
        for j in 0..n {
            let xj = data.row(j);
            out[(j, j)] = P::correlation(0.0);
            for i in j + 1..n {
                let k = P::correlation(weighted_squared_distance(data.row(i), xj, &self.weights));
                out[(i, j)] = k;
                out[(j, i)] = k;
            }
        }
    }

    fn gram_row(&self, data: &Points, i: usize, out: &mut [f64]) {
        let xi = data.row(i);
        for (j, o) in out.iter_mut().enumerate() {
            *o = P::correlation(weighted_squared_distance(xi, data.row(j), &self.weights));
        }
    }

    fn cross(&self, query: &Points, data: &Points, mut out: MatMut<'_, f64>) {
        for (j, xj) in data.rows().enumerate() {
            for (a, qa) in query.rows().enumerate() {
                out[(a, j)] = P::correlation(weighted_squared_distance(qa, xj, &self.weights));
            }
        }
    }

    fn query_diagonal(&self, _query: &Points, out: &mut [f64]) {
        out.fill(P::correlation(0.0));
    }

    /// `∂k/∂log θ_d = k'(r²) · Δ_d² · ∂w_d/∂log θ_d`, summed over the pairs below the diagonal (twice,
    /// by symmetry; the diagonal's Δ is 0). O(n² d), no n × n temporary.
    fn gram_gradient_contractions(
        &self,
        data: &Points,
        weights: MatRef<'_, f64>,
        out: &mut [f64],
    ) -> bool {
        let d = self.dim();
        out[..d].fill(0.0);
        for j in 0..data.len() {
            let xj = data.row(j);
            for i in j + 1..data.len() {
                let weight = weights[(i, j)];
                // A zero weight contributes nothing (the slope is finite); skipping it before the
                // slope's exp makes the fit's check for derivatives, a contraction with zeros, cheap.
                if weight == 0.0 {
                    continue;
                }
                let xi = data.row(i);
                let slope = P::correlation_slope(weighted_squared_distance(xi, xj, &self.weights));
                let w = 2.0 * weight * slope;
                if w != 0.0 {
                    for ((o, a), b) in out[..d].iter_mut().zip(xi).zip(xj) {
                        *o += w * (a - b) * (a - b);
                    }
                }
            }
        }
        for (o, p) in out[..d].iter_mut().zip(&self.parameters) {
            *o *= P::weight_log_derivative(p.value());
        }
        true
    }

    fn label(&self) -> &'static str {
        P::LABEL
    }

    fn hyperparameters(&self) -> Vec<HyperParameter> {
        self.parameters.clone()
    }

    fn set_log_hyperparameters(&mut self, log_values: &[f64]) -> Result<()> {
        ensure_len(
            "kernel hyper-parameters",
            self.parameters.len(),
            log_values.len(),
        )?;
        for &lv in log_values {
            ensure_positive(P::PARAMETER, lv.exp())?;
        }
        for ((p, w), &lv) in self
            .parameters
            .iter_mut()
            .zip(&mut self.weights)
            .zip(log_values)
        {
            p.log_value = lv;
            *w = P::weight(lv.exp());
        }
        Ok(())
    }

    fn set_fixed(&mut self, index: usize, fixed: bool) -> Result<()> {
        let n = self.parameters.len();
        let p = self
            .parameters
            .get_mut(index)
            .ok_or(Error::DimensionMismatch {
                what: "hyper-parameter index (must be below the count)",
                expected: n,
                got: index,
            })?;
        p.fixed = fixed;
        Ok(())
    }

    fn set_log_bounds(&mut self, index: usize, lower: f64, upper: f64) -> Result<()> {
        let n = self.parameters.len();
        super::validate_log_bounds(lower, upper)?;
        let p = self
            .parameters
            .get_mut(index)
            .ok_or(Error::DimensionMismatch {
                what: "hyper-parameter index (must be below the count)",
                expected: n,
                got: index,
            })?;
        p.log_bounds = (lower, upper);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_exponential_matches_formula() {
        let k = SquaredExponential::new(&[2.0, 0.5]).expect("valid");
        // exp(−½ (2·1² + 0.5·2²)) = exp(−2)
        assert!((k.eval(&[0.0, 0.0], &[1.0, 2.0]) - (-2.0f64).exp()).abs() < 1e-15);
    }

    #[test]
    fn matern_matches_formula() {
        let k = Matern52::new(&[2.0]).expect("valid");
        // r = 1/2 → (1 + √5/2 + 5/12) exp(−√5/2)
        let s = 5f64.sqrt() / 2.0;
        let expected = (1.0 + s + 5.0 / 12.0) * (-s).exp();
        assert!((k.eval(&[0.0], &[1.0]) - expected).abs() < 1e-15);
    }

    #[test]
    fn hyperparameters_round_trip_in_log_space() {
        let mut k = Matern52::new(&[0.5, 3.0]).expect("valid");
        let logs: Vec<f64> = k.hyperparameters().iter().map(|p| p.log_value).collect();
        assert!((logs[1] - 3f64.ln()).abs() < 1e-15);
        k.set_log_hyperparameters(&[0.0, 1.0]).expect("valid");
        assert!((k.length_scales()[1] - 1f64.exp()).abs() < 1e-15);
        assert!(k.set_log_hyperparameters(&[0.0]).is_err());
        assert!(k.set_log_hyperparameters(&[f64::NAN, 0.0]).is_err());
        assert!(k.set_fixed(2, true).is_err());
    }
}
