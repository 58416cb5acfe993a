//! Running a parametric policy for one episode and recording what the behaviour kernel needs.
//!
//! A [`Trajectory`] keeps, for every step, the policy features of the state the action was chosen in
//! (row-major, contiguous), the action and the reward, plus how the episode ended. It can be reused
//! across rollouts: [`rollout_into`] clears it and reserves the environment's step limit once, so no
//! step allocates.

use bbk_core::policy::Policy;

use crate::domains::DomainEnv;
use crate::error::{EnvError, Result};
use crate::seeding::{Pcg64, SeedSequence, seed_to_u32_words};

/// How actions are chosen during a rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// The most probable action, as the paper executes its policies.
    Deterministic,
    /// A draw from the stochastic policy.
    Stochastic,
}

/// One episode: features and actions of every step, rewards, and how it ended.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    feature_dim: usize,
    features: Vec<f64>,
    actions: Vec<usize>,
    rewards: Vec<f64>,
    terminated: bool,
    truncated: bool,
    /// Also record the observation of every step ([`Trajectory::record_observations`]).
    recording_observations: bool,
    observation_dim: usize,
    observations: Vec<f64>,
}

impl Trajectory {
    /// An empty trajectory for features of dimension `feature_dim`, with room for `steps` steps.
    pub fn with_capacity(feature_dim: usize, steps: usize) -> Self {
        Self {
            feature_dim,
            features: Vec::with_capacity(feature_dim * steps),
            actions: Vec::with_capacity(steps),
            rewards: Vec::with_capacity(steps),
            terminated: false,
            truncated: false,
            recording_observations: false,
            observation_dim: 0,
            observations: Vec::new(),
        }
    }

    /// Whether later rollouts also record the observation of every step (a learned model of the
    /// environment needs them; the behaviour kernel does not).
    pub fn record_observations(&mut self, on: bool) {
        self.recording_observations = on;
    }

    /// The observation of every step in which the action was chosen, row-major
    /// (`len() × observation_dim()`), as f64; empty unless [`Trajectory::record_observations`].
    pub fn observations(&self) -> &[f64] {
        &self.observations
    }

    /// Components of a recorded observation (0 when none are recorded).
    pub fn observation_dim(&self) -> usize {
        self.observation_dim
    }

    fn reset(&mut self, feature_dim: usize, steps: usize) {
        self.feature_dim = feature_dim;
        self.features.clear();
        self.actions.clear();
        self.rewards.clear();
        self.features.reserve(feature_dim * steps);
        self.actions.reserve(steps);
        self.rewards.reserve(steps);
        self.terminated = false;
        self.truncated = false;
        self.observations.clear();
        self.observation_dim = 0;
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True before the first step.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Feature dimension.
    pub fn feature_dim(&self) -> usize {
        self.feature_dim
    }

    /// Features of every step, row-major (`len() × feature_dim()`): step `t`'s row is the features of
    /// the state in which action `t` was chosen.
    pub fn features(&self) -> &[f64] {
        &self.features
    }

    /// The action of every step.
    pub fn actions(&self) -> &[usize] {
        &self.actions
    }

    /// The reward of every step.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// The undiscounted return (the sum of the rewards).
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// The task ended (as opposed to the time limit).
    pub fn terminated(&self) -> bool {
        self.terminated
    }

    /// The time limit ended the episode.
    pub fn truncated(&self) -> bool {
        self.truncated
    }
}

/// The generator stochastic rollouts draw their actions from: numpy's `PCG64(SeedSequence([seed words…,
/// 0xAC7105]))`, independent of the environment's own stream, which stays exactly Gymnasium's for `seed`.
pub fn action_rng(seed: u64) -> Pcg64 {
    let mut words = seed_to_u32_words(seed);
    words.push(ACTION_STREAM_TAG);
    Pcg64::from_seed_sequence(&SeedSequence::from_entropy_words(&words))
}

/// The extra entropy word that separates the action stream from the environment's.
pub const ACTION_STREAM_TAG: u32 = bbk_core::random::streams::ACTION;

/// Runs `policy` with parameters `theta` for one episode of `env`, reset with `seed`, and returns the
/// trajectory. [`rollout_into`] does the same into a reused [`Trajectory`].
///
/// # Errors
/// As [`rollout_into`].
pub fn rollout(
    env: &mut dyn DomainEnv,
    policy: &Policy,
    theta: &[f64],
    mode: ActionMode,
    seed: u64,
) -> Result<Trajectory> {
    let mut trajectory = Trajectory::default();
    rollout_into(env, policy, theta, mode, seed, &mut trajectory)?;
    Ok(trajectory)
}

/// Runs `policy` with parameters `theta` for one episode of `env`, reset with `seed`, into `trajectory`
/// (cleared first; its buffers are kept, so repeated rollouts allocate nothing).
///
/// Deterministic rollouts depend on `seed` only through the start state; stochastic ones also draw
/// their actions from [`action_rng`]`(seed)`. The same arguments always give the same trajectory.
///
/// # Errors
/// [`EnvError::DimensionMismatch`] when the policy's features or actions do not fit the environment,
/// and the policy's typed errors for a θ of the wrong length or with non-finite values.
pub fn rollout_into(
    env: &mut dyn DomainEnv,
    policy: &Policy,
    theta: &[f64],
    mode: ActionMode,
    seed: u64,
    trajectory: &mut Trajectory,
) -> Result<()> {
    let k = env.feature_dim();
    if policy.feature_dim() != k {
        return Err(EnvError::DimensionMismatch {
            what: "policy features vs environment",
            expected: k,
            got: policy.feature_dim(),
        });
    }
    let actions = env.action_space().require_discrete(env.id())?;
    if policy.num_actions() != actions {
        return Err(EnvError::DimensionMismatch {
            what: "policy actions vs environment",
            expected: actions,
            got: policy.num_actions(),
        });
    }
    // Validates θ (length, finiteness) once, before the episode starts.
    let mut features = vec![0.0; k];
    policy.act_deterministic(theta, &features)?;
    let mut rng = match mode {
        ActionMode::Deterministic => None,
        ActionMode::Stochastic => Some(action_rng(seed)),
    };
    trajectory.reset(k, env.max_episode_steps());
    env.reset(Some(seed))?;
    loop {
        env.current_features(&mut features);
        let action = match rng.as_mut() {
            None => policy.act_deterministic(theta, &features)?,
            Some(rng) => policy.sample(theta, &features, rng)?,
        };
        if trajectory.recording_observations {
            let observation = env.observation();
            trajectory.observation_dim = observation.len();
            trajectory
                .observations
                .extend(observation.iter().map(|&o| f64::from(o)));
        }
        let step = env.step(action.into())?;
        trajectory.features.extend_from_slice(&features);
        trajectory.actions.push(action);
        trajectory.rewards.push(step.reward);
        if step.done() {
            trajectory.terminated = step.terminated;
            trajectory.truncated = step.truncated;
            return Ok(());
        }
    }
}
