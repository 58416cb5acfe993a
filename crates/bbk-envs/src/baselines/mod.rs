//! Learning methods run episode by episode on the paper's domains, so that their learning curves can be
//! compared with Bayesian optimisation's: the paper's baselines and what a user would try instead of BO.
//!
//! Every method implements [`EpisodeMethod`]: it runs a given number of episodes on a domain with all
//! randomness drawn from one seed, and reports each episode it *executed* ([`ExecutedEpisode`]) in order.
//! The paper's x-axis is episodes, and the y-axis the return of the episode actually run (exploration
//! included), which is what the experiment runner aggregates.
//!
//! The methods besides BO ([`BayesianOptimisation`]): [`q_learning::QLearning`] (`q-learning`, over
//! [`tiles`] coding; `docs/baselines.md`), [`lspi::Lspi`] (`lspi`), [`random_search::RandomSearch`]
//! (`random`) and [`cma_es::CmaEsMethod`] (`cma-es`); the last three are described, with their test
//! figures, in `docs/baselines_policy_search.md`.
//!
//! Start states: episode i (zero-based) of every method is reset with
//! [`episode_seed`]`(seed, i)`, as [`run_search`] does, so that for one seed all methods face the
//! same sequence of start states.

pub mod cma_es;
pub mod lspi;
pub mod q_learning;
pub mod random_search;
pub mod registry;
pub mod tiles;

pub use registry::{method, method_names};

use crate::search::{KernelChoice, SearchConfig, SearchError, episode_seed, run_search};

/// One episode a method executed.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedEpisode {
    /// Episodes run so far, this one included (1..=N).
    pub episode: usize,
    /// This episode's undiscounted return.
    pub episode_return: f64,
    /// This episode's number of steps.
    pub length: usize,
    /// The episode ended by the task (goal or failure) rather than the time limit.
    pub terminated: bool,
}

/// A learning method that runs episodes on a domain.
pub trait EpisodeMethod: Send + Sync {
    /// The method's short name, as `bbk-cli experiment --methods` spells it.
    fn name(&self) -> &'static str;

    /// Runs `episodes` episodes (≥ 1) on `domain` (one of [`crate::registry::names`]) with all randomness
    /// drawn from `seed`, resetting episode i with [`episode_seed`]`(seed, i)`, and hands every executed
    /// episode to `sink` as soon as it ends, in order.
    ///
    /// # Errors
    /// [`SearchError::UnknownDomain`], [`SearchError::InvalidConfig`] for settings out of range, and the
    /// environment's or the optimiser's errors.
    fn run(
        &self,
        domain: &str,
        episodes: usize,
        seed: u64,
        sink: &mut dyn FnMut(&ExecutedEpisode),
    ) -> Result<(), SearchError>;
}

/// Bayesian optimisation as an [`EpisodeMethod`]: [`run_search`] with the given kernel and otherwise
/// [`SearchConfig::new`]'s defaults (one episode per θ). Named after its kernel (`behavior`, `se`,
/// `matern`).
#[derive(Debug, Clone, PartialEq)]
pub struct BayesianOptimisation {
    /// The GP's kernel.
    pub kernel: KernelChoice,
}

impl EpisodeMethod for BayesianOptimisation {
    fn name(&self) -> &'static str {
        self.kernel.name()
    }

    fn run(
        &self,
        domain: &str,
        episodes: usize,
        seed: u64,
        sink: &mut dyn FnMut(&ExecutedEpisode),
    ) -> Result<(), SearchError> {
        let mut config = SearchConfig::new(domain, self.kernel.clone());
        config.episodes = episodes;
        config.seed = seed;
        run_search(&config, &mut |record| {
            sink(&ExecutedEpisode {
                episode: record.episode,
                episode_return: record.episode_return,
                length: record.length,
                terminated: record.terminated,
            });
        })?;
        Ok(())
    }
}

/// The reset seed of episode `index` (zero-based) of a run seeded with `seed`; the same as
/// [`run_search`]'s, re-exported here for the methods.
pub fn reset_seed(seed: u64, index: usize) -> u64 {
    episode_seed(seed, index as u64)
}

/// Runs a domain's policy with given parameters θ for one episode at a time, executed
/// deterministically as Bayesian optimisation executes it: the shared machinery of the methods that
/// search the policy parameters directly (random search, CMA-ES).
pub(crate) struct ParameterEpisodes {
    env: Box<dyn crate::domains::DomainEnv>,
    policy: bbk_core::policy::Policy,
    trajectory: crate::rollout::Trajectory,
    seed: u64,
    parameter_box: Vec<(f64, f64)>,
}

impl ParameterEpisodes {
    /// The runner for `domain` (as [`run_search`] accepts it), with episode seeds from `seed`.
    pub(crate) fn new(domain: &str, episodes: usize, seed: u64) -> Result<Self, SearchError> {
        let env = crate::search::search_domain(domain)?;
        if episodes == 0 {
            return Err(SearchError::InvalidConfig {
                setting: "episodes",
                reason: "must be at least 1".into(),
            });
        }
        let policy = env.policy();
        let parameter_box = env.parameter_box();
        Ok(Self {
            env,
            policy,
            trajectory: crate::rollout::Trajectory::default(),
            seed,
            parameter_box,
        })
    }

    /// The domain's policy parameter box.
    pub(crate) fn parameter_box(&self) -> &[(f64, f64)] {
        &self.parameter_box
    }

    /// Runs episode `index` (zero-based) with θ = `theta`, reset with [`reset_seed`]`(seed, index)`.
    pub(crate) fn run(
        &mut self,
        theta: &[f64],
        index: usize,
    ) -> Result<ExecutedEpisode, SearchError> {
        crate::rollout::rollout_into(
            self.env.as_mut(),
            &self.policy,
            theta,
            crate::rollout::ActionMode::Deterministic,
            reset_seed(self.seed, index),
            &mut self.trajectory,
        )?;
        Ok(ExecutedEpisode {
            episode: index + 1,
            episode_return: self.trajectory.episode_return(),
            length: self.trajectory.len(),
            terminated: self.trajectory.terminated(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bayesian_optimisation_reports_every_episode_in_order() {
        let method = BayesianOptimisation {
            kernel: KernelChoice::behavior(),
        };
        assert_eq!(method.name(), "behavior");
        let mut seen = Vec::new();
        method
            .run("cartpole", 4, 1, &mut |e| seen.push(e.clone()))
            .expect("runs");
        assert_eq!(
            seen.iter().map(|e| e.episode).collect::<Vec<_>>(),
            [1, 2, 3, 4]
        );
        assert!(
            seen.iter()
                .all(|e| e.length >= 1 && e.episode_return.is_finite())
        );
        assert!(matches!(
            method.run("nowhere", 4, 1, &mut |_| {}),
            Err(SearchError::UnknownDomain { .. })
        ));
    }
}
