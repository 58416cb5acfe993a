//! The policy family the search uses for a Gymnasium environment, which has no features of its own:
//! a logistic or softmax policy over the observation scaled to about unit size.

use bbk_core::model::{FeatureMap, FeatureSource};
use bbk_core::policy::Policy;

use crate::domains::PolicyDomain;
use crate::env::{Dynamics, Transition};
use crate::seeding::Pcg64;
use crate::spaces::{ActionSpace, BoxSpace};

/// Observation bounds at or beyond this magnitude count as unbounded (Gymnasium writes `inf` or
/// `float32` max) and leave the coordinate unscaled.
pub const UNBOUNDED: f32 = 1e6;

/// A Gymnasium environment with the policy family the search uses for it: logistic (two actions) or
/// softmax (more) over the features `[x₀, …, x_{d−1}, 1]`, where each observation coordinate `x_i` is
/// mapped from its observation-space interval to [−1, 1] when the interval is bounded (below
/// [`UNBOUNDED`]) and used as it is otherwise (cart-pole's velocities). The dynamics, rewards and time
/// limits are Gymnasium's; the solved threshold is Gymnasium's `reward_threshold`.
#[derive(Debug, Clone)]
pub struct ObservationPolicy<D: Dynamics> {
    dynamics: D,
    /// (centre, half-width) per coordinate; half-width 1 and centre 0 for unbounded ones.
    scale: Vec<(f64, f64)>,
    solved: f64,
}

impl<D: Dynamics> ObservationPolicy<D> {
    /// Wraps `dynamics`, with `solved` the return that counts as solving it.
    pub fn new(dynamics: D, solved: f64) -> Self {
        let scale = observation_scale(&dynamics.observation_space());
        Self {
            dynamics,
            scale,
            solved,
        }
    }
}

/// (centre, half-width) of every coordinate of `space`; (0, 1), no scaling, for unbounded ones.
fn observation_scale(space: &BoxSpace) -> Vec<(f64, f64)> {
    space
        .low
        .iter()
        .zip(&space.high)
        .map(|(&lo, &hi)| {
            if lo.abs() < UNBOUNDED && hi.abs() < UNBOUNDED && hi > lo {
                let (lo, hi) = (f64::from(lo), f64::from(hi));
                (0.5 * (lo + hi), 0.5 * (hi - lo))
            } else {
                (0.0, 1.0)
            }
        })
        .collect()
}

fn scaled_features(scale: &[(f64, f64)], observation: &[f32], features: &mut [f64]) {
    for ((f, &o), &(centre, half)) in features.iter_mut().zip(observation).zip(scale) {
        *f = (f64::from(o) - centre) / half;
    }
    features[scale.len()] = 1.0;
}

/// [`ObservationPolicy`]'s features of `D::default()`, as a plain function of the observation (what
/// [`crate::registry::EnvSpec::features`] holds). It recomputes the scale on every call, which is
/// cheap next to the Python call that needs it; the search itself uses the wrapper's stored scale.
pub(crate) fn observation_features<D: Dynamics + Default>(
    observation: &[f32],
    features: &mut [f64],
) {
    let scale = observation_scale(&D::default().observation_space());
    scaled_features(&scale, observation, features);
}

impl<D: Dynamics> Dynamics for ObservationPolicy<D> {
    type Action<'a> = D::Action<'a>;

    fn id(&self) -> &'static str {
        self.dynamics.id()
    }
    fn state_dim(&self) -> usize {
        self.dynamics.state_dim()
    }
    fn cache_dim(&self) -> usize {
        self.dynamics.cache_dim()
    }
    fn fill_cache(&self, state: &mut [f64]) {
        self.dynamics.fill_cache(state);
    }
    fn action_space(&self) -> ActionSpace {
        self.dynamics.action_space()
    }
    fn observation_space(&self) -> BoxSpace {
        self.dynamics.observation_space()
    }
    fn max_episode_steps(&self) -> usize {
        self.dynamics.max_episode_steps()
    }
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]) {
        self.dynamics.initial_state(rng, state);
    }
    fn step(&self, state: &[f64], action: D::Action<'_>, next: &mut [f64]) -> Transition {
        self.dynamics.step(state, action, next)
    }
    fn observe(&self, state: &[f64], observation: &mut [f32]) {
        self.dynamics.observe(state, observation);
    }
    fn step_and_observe(
        &self,
        state: &[f64],
        action: D::Action<'_>,
        next: &mut [f64],
        observation: &mut [f32],
    ) -> Transition {
        self.dynamics
            .step_and_observe(state, action, next, observation)
    }
    fn observe_initial(&self, state: &[f64], observation: &mut [f32]) {
        self.dynamics.observe_initial(state, observation);
    }
}

/// The discrete families only: a Gymnasium environment with a box of actions needs a Gaussian policy.
impl<D> PolicyDomain for ObservationPolicy<D>
where
    D: for<'a> Dynamics<Action<'a> = usize>,
{
    fn feature_dim(&self) -> usize {
        self.scale.len() + 1
    }
    fn features(&self, observation: &[f32], features: &mut [f64]) {
        scaled_features(&self.scale, observation, features);
    }
    fn feature_map(&self) -> FeatureMap {
        let mut sources: Vec<FeatureSource> = (self.scale.iter().enumerate())
            .map(|(i, &(centre, half))| crate::domains::scaled(i, centre, half))
            .collect();
        sources.push(FeatureSource::Bias);
        crate::domains::domain_map(self.scale.len(), sources)
    }
    fn policy(&self) -> Policy {
        let k = self.feature_dim();
        // A discrete action type has a `Discrete(n)` space (`Dynamics::action_space`).
        match self.dynamics.action_space().num_discrete().unwrap_or(0) {
            2 => Policy::logistic(k),
            a => Policy::softmax(a, k),
        }
        .expect("a discrete Gymnasium environment has at least two actions and some features")
    }
    fn solved_threshold(&self) -> f64 {
        self.solved
    }
}
