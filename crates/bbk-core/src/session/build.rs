//! The builder: the one place that turns a kernel choice into a running optimiser.
//!
//! To add a kernel, add a [`KernelSpec`] variant and one arm here; the session, the checkpoints and
//! every front end then work with it unchanged.

use crate::bo::{BayesOpt, BayesOptConfig, HyperPolicy, LearnedMean};
use crate::error::Result;
use crate::gp::{FitOptions, GpConfig};
use crate::kernel::{
    BehaviorData, BehaviorKernel, BehaviorPlusSe, BehaviorTimesSe, Estimator, Kernel, Matern52,
    Points, SquaredExponential,
};
use crate::linalg::JitterLadder;
use crate::model::ModelMean;

use super::optimizer::{ObservationData, Optimizer};
use super::spec::{KernelSpec, PolicyFamily, RefitPolicy, Scale, Scales, SearchSpec};
use crate::policy::TrajectoryPolicy;

impl SearchSpec {
    /// Validates the specification and builds its optimiser.
    ///
    /// Every tell through the result may carry a θ that was not asked (an existing evaluation seeding
    /// the search); asked points leave the pending set when told.
    ///
    /// # Errors
    /// The errors of [`SearchSpec::validate`] and of the kernels' constructors.
    pub fn build(&self) -> Result<Box<dyn Optimizer>> {
        self.validate()?;
        let dim = self.dim();
        let config = BayesOptConfig::new(self.bounds.clone())?
            .with_initial_design(self.initial_design)?
            .with_acquisition(self.acquisition)?
            .with_inner_variant(self.inner.variant)
            .with_inner_budget(self.inner.budget)?
            .with_inner_volume_tolerance(self.inner.volume_tolerance)?
            .with_hyperparameters(self.hyper_policy()?)?
            .with_trust_region(self.trust_region)?
            .with_foreign_points(true);
        let jitter = JitterLadder::new(1e-12, 10.0, self.max_jitter)?;
        match &self.kernel {
            KernelSpec::Behavior { alpha, estimator } => {
                // `validate` checked that the behaviour kernel has a policy.
                let family = self
                    .policy
                    .ok_or(crate::Error::Empty { what: "policy" })?
                    .family()?;
                match family {
                    PolicyFamily::Discrete(policy) => {
                        self.behavior(config, jitter, policy, *alpha, *estimator)
                    }
                    PolicyFamily::Gaussian(policy) => {
                        self.behavior(config, jitter, policy, *alpha, *estimator)
                    }
                }
            }
            KernelSpec::Se { rho } => {
                let mut kernel = SquaredExponential::new(&rho.values(dim)?)?;
                fix_all(&mut kernel, !rho.is_fitted())?;
                self.on_parameters(config, kernel, jitter)
            }
            KernelSpec::Matern { length_scales } => {
                let mut kernel = Matern52::new(&length_scales.values(dim)?)?;
                fix_all(&mut kernel, !length_scales.is_fitted())?;
                self.on_parameters(config, kernel, jitter)
            }
            KernelSpec::BehaviorTimesSe {
                alpha,
                estimator,
                rho,
            } => self.combined(
                config,
                jitter,
                BehaviorTimesSe::from_parts,
                *alpha,
                *estimator,
                rho,
            ),
            KernelSpec::BehaviorPlusSe {
                alpha,
                estimator,
                rho,
            } => self.combined(
                config,
                jitter,
                BehaviorPlusSe::from_parts,
                *alpha,
                *estimator,
                rho,
            ),
        }
    }

    /// The behaviour kernel alone over the policy family `P`.
    fn behavior<P: TrajectoryPolicy>(
        &self,
        config: BayesOptConfig,
        jitter: JitterLadder,
        policy: P,
        alpha: Scale,
        estimator: Estimator,
    ) -> Result<Box<dyn Optimizer>> {
        let mut kernel = behavior_kernel::<P>(alpha, estimator)?;
        fix_all(&mut kernel, !alpha.is_fitted())?;
        optimizer(
            config,
            kernel,
            jitter,
            BehaviorData::for_family(policy, estimator)?,
            self.learned_mean()?,
        )
    }

    /// A behaviour kernel combined with an SE on θ by `combine`, with the halves the specification
    /// does not fit fixed by name.
    fn combined<K>(
        &self,
        config: BayesOptConfig,
        jitter: JitterLadder,
        combine: fn(BehaviorKernel, SquaredExponential) -> K,
        alpha: Scale,
        estimator: Estimator,
        rho: &Scales,
    ) -> Result<Box<dyn Optimizer>>
    where
        K: Kernel<Data = BehaviorData, Query = Points> + 'static,
    {
        let mut kernel = combine(
            behavior_kernel(alpha, estimator)?,
            SquaredExponential::new(&rho.values(self.dim())?)?,
        );
        for h in kernel.hyperparameters() {
            let fitted = if h.name.starts_with("behavior.") {
                alpha.is_fitted()
            } else {
                rho.is_fitted()
            };
            kernel.set_fixed_by_name(&h.name, !fitted)?;
        }
        optimizer(
            config,
            kernel,
            jitter,
            self.behavior_data(estimator)?,
            self.learned_mean()?,
        )
    }

    /// The optimiser of a kernel on θ alone.
    fn on_parameters<K>(
        &self,
        config: BayesOptConfig,
        kernel: K,
        jitter: JitterLadder,
    ) -> Result<Box<dyn Optimizer>>
    where
        K: Kernel<Data = Points, Query = Points> + 'static,
    {
        let data = Points::new(self.dim())?;
        optimizer(config, kernel, jitter, data, self.learned_mean()?)
    }

    /// The model-based prior mean the specification asks for (`validate` checked its shapes).
    fn learned_mean(&self) -> Result<Option<Box<dyn LearnedMean>>> {
        let Some(model_mean) = &self.model_mean else {
            return Ok(None);
        };
        let policy = self
            .policy
            .ok_or(crate::Error::Empty { what: "policy" })?
            .policy()?;
        Ok(Some(Box::new(ModelMean::new(
            policy,
            model_mean.features.clone(),
        )?)))
    }

    /// The empty training data of the behaviour kernels (`validate` checked that there is a policy).
    fn behavior_data(&self, estimator: Estimator) -> Result<BehaviorData> {
        let policy = self
            .policy
            .ok_or(crate::Error::Empty { what: "policy" })?
            .policy()?;
        Ok(BehaviorData::new(policy, estimator))
    }

    fn hyper_policy(&self) -> Result<HyperPolicy> {
        match self.refit {
            RefitPolicy::Never => Ok(HyperPolicy::Fixed),
            RefitPolicy::Every {
                every,
                starts,
                evaluations_per_start,
                fresh_starts_every,
                restart_factor,
                method,
            } => HyperPolicy::refit_schedule(
                every,
                fresh_starts_every,
                restart_factor.unwrap_or(f64::INFINITY),
                FitOptions::default()
                    .with_starts(starts)?
                    .with_max_evaluations_per_start(evaluations_per_start)?
                    .with_method(method),
            ),
        }
    }
}

/// The behaviour kernel with α as `alpha` says: fixed, the start of a fit, or from the data.
fn behavior_kernel<P: TrajectoryPolicy>(
    alpha: Scale,
    estimator: Estimator,
) -> Result<BehaviorKernel<P>> {
    let kernel = BehaviorKernel::<P>::for_family(alpha.initial(), estimator)?;
    Ok(if alpha.is_median() {
        kernel.with_median_alpha()
    } else {
        kernel
    })
}

fn fix_all<K: Kernel>(kernel: &mut K, fixed: bool) -> Result<()> {
    for index in 0..kernel.hyperparameters().len() {
        kernel.set_fixed(index, fixed)?;
    }
    Ok(())
}

fn optimizer<K>(
    config: BayesOptConfig,
    kernel: K,
    jitter: JitterLadder,
    data: K::Data,
    learned_mean: Option<Box<dyn LearnedMean>>,
) -> Result<Box<dyn Optimizer>>
where
    K: Kernel<Query = Points> + 'static,
    K::Data: ObservationData,
{
    let gp = GpConfig::new(kernel).with_jitter(jitter);
    let optimizer = BayesOpt::new(config, gp, data)?;
    Ok(Box::new(match learned_mean {
        Some(learned) => optimizer.with_learned_mean(learned)?,
        None => optimizer,
    }))
}
