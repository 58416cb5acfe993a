//! The behaviour kernel combined with a squared exponential on the policies' parameters.
//!
//! `exp(−α·D(θi, θj))` compares how two policies behave, `exp(−½ Σ_d ρ_d (θi_d − θj_d)²)` how close
//! their parameters are. Both read the same [`BehaviorData`] (the SE through [`OnParameters`]), so the
//! generic [`Product`] and [`Sum`] combine them, and the marginal-likelihood fit sees α and every ρ_d
//! as one vector of hyper-parameters, named `behavior.alpha` and `se.rho[d]`.

use super::{BehaviorData, BehaviorKernel, OnParameters, Product, SquaredExponential, Sum};

#[cfg(test)]
mod tests;

/// The squared exponential on the θ's of evaluated policies.
pub type SeOnBehaviorData = OnParameters<SquaredExponential, BehaviorData>;

/// Behaviour × SE: `exp(−α·D(θi, θj)) · exp(−½ Σ_d ρ_d (θi_d − θj_d)²)`, hyper-parameters
/// `behavior.alpha`, `se.rho[0]`, …, `se.rho[p−1]`.
pub type BehaviorTimesSe = Product<BehaviorKernel, SeOnBehaviorData>;

/// Behaviour + SE: `exp(−α·D(θi, θj)) + exp(−½ Σ_d ρ_d (θi_d − θj_d)²)`, hyper-parameters named as
/// for [`BehaviorTimesSe`].
pub type BehaviorPlusSe = Sum<BehaviorKernel, SeOnBehaviorData>;

impl BehaviorTimesSe {
    /// The product of `behavior` and `se` (whose dimension must be the policy's number of parameters;
    /// [`Kernel::check_data`](super::Kernel::check_data) says so otherwise).
    pub fn from_parts(behavior: BehaviorKernel, se: SquaredExponential) -> Self {
        Product::new(behavior, OnParameters::new(se))
    }

    /// The behaviour factor.
    pub fn behavior(&self) -> &BehaviorKernel {
        self.left()
    }

    /// The squared-exponential factor.
    pub fn se(&self) -> &SquaredExponential {
        self.right().inner()
    }
}

impl BehaviorPlusSe {
    /// The sum of `behavior` and `se` (whose dimension must be the policy's number of parameters;
    /// [`Kernel::check_data`](super::Kernel::check_data) says so otherwise).
    pub fn from_parts(behavior: BehaviorKernel, se: SquaredExponential) -> Self {
        Sum::new(behavior, OnParameters::new(se))
    }

    /// The behaviour summand.
    pub fn behavior(&self) -> &BehaviorKernel {
        self.left()
    }

    /// The squared-exponential summand.
    pub fn se(&self) -> &SquaredExponential {
        self.right().inner()
    }
}
