//! Random search over the policy parameters: every episode runs a fresh θ drawn uniformly from the
//! domain's parameter box, executed deterministically (the most probable action) as Bayesian
//! optimisation executes its policies. The simplest baseline that searches the same space as BO.

use rand::{Rng, RngExt};

use super::{EpisodeMethod, MethodResult, ParameterEpisodes, Sink};
use crate::seeding::Pcg64;

/// Random search as an [`EpisodeMethod`] (name `random`). θ of episode `i` is the `i`-th draw of
/// [`uniform_theta`] from `Pcg64::from_seed(seed)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RandomSearch;

/// A θ uniform in `parameter_box` (`random_range(lo..hi)` per coordinate, in order).
pub fn uniform_theta<R: Rng + ?Sized>(parameter_box: &[(f64, f64)], rng: &mut R) -> Vec<f64> {
    parameter_box
        .iter()
        .map(|&(lo, hi)| rng.random_range(lo..hi))
        .collect()
}

impl EpisodeMethod for RandomSearch {
    fn name(&self) -> &'static str {
        "random"
    }

    fn run(&self, domain: &str, episodes: usize, seed: u64, sink: Sink<'_>) -> MethodResult {
        let mut runner = ParameterEpisodes::new(domain, episodes, seed)?;
        let bounds = runner.parameter_box().to_vec();
        let mut rng = Pcg64::from_seed(seed);
        for index in 0..episodes {
            let theta = uniform_theta(&bounds, &mut rng);
            sink(&runner.run(&theta, index)?);
        }
        Ok(())
    }

    /// Uniform draws in the domain's box.
    fn definition(
        &self,
        domain: &str,
        _episodes: usize,
    ) -> Result<serde_json::Value, crate::search::SearchError> {
        let bounds = crate::search::search_domain(domain)?.parameter_box();
        Ok(serde_json::json!({ "random": "uniform θ in the box", "box": bounds }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::reset_seed;
    use crate::rollout::{ActionMode, rollout};
    use crate::search::SearchError;

    #[test]
    fn every_episode_is_a_deterministic_rollout_of_a_uniform_theta() {
        for domain in crate::registry::domain_names() {
            let mut seen = Vec::new();
            RandomSearch
                .run(domain, 5, 7, &mut |e| seen.push(e.clone()))
                .expect("runs");
            assert_eq!(
                seen.iter().map(|e| e.episode).collect::<Vec<_>>(),
                [1, 2, 3, 4, 5]
            );
            // Replays the draws independently and checks each record against a plain rollout.
            let mut env = crate::make_domain(domain).expect("known domain");
            let policy = env.policy();
            let bounds = env.parameter_box();
            let mut rng = Pcg64::from_seed(7);
            let mut thetas = Vec::new();
            for (index, record) in seen.iter().enumerate() {
                let theta = uniform_theta(&bounds, &mut rng);
                assert!(
                    theta
                        .iter()
                        .zip(&bounds)
                        .all(|(t, &(lo, hi))| (lo..hi).contains(t))
                );
                let trajectory = rollout(
                    env.as_mut(),
                    &policy,
                    &theta,
                    ActionMode::Deterministic,
                    reset_seed(7, index),
                )
                .expect("rolls out");
                assert_eq!(record.length, trajectory.len(), "{domain}");
                assert_eq!(
                    record.episode_return.to_bits(),
                    trajectory.episode_return().to_bits(),
                    "{domain}"
                );
                thetas.push(theta);
            }
            // Distinct draws: a generator reused without advancing would repeat θ.
            assert_ne!(thetas[0], thetas[1]);
        }
        assert_eq!(RandomSearch.name(), "random");
        assert!(matches!(
            RandomSearch.run("cartpole", 0, 0, &mut |_| {}),
            Err(SearchError::InvalidConfig {
                setting: "episodes",
                ..
            })
        ));
        assert!(matches!(
            RandomSearch.run("nowhere", 1, 0, &mut |_| {}),
            Err(SearchError::UnknownDomain { .. })
        ));
    }
}
