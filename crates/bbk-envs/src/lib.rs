//! bbk-envs: environments for policy search.
//!
//! Pure-Rust environments with Gymnasium's semantics ([`Env`]: `reset(seed)`, `step(action)` →
//! reward, `terminated`, `truncated`): the classic-control tasks reproduced bit for bit
//! ([`classic`]: `CartPole-v1`, `MountainCar-v0`, `Acrobot-v1`, and with a box of actions
//! `Pendulum-v1`, `MountainCarContinuous-v0`; float64 states identical to Gymnasium 1.4.0's after every
//! step, start states identical for every seed), and the four domains
//! of Wilson, Fern & Tadepalli (2011) ([`domains`]: `cartpole`, `mountain-car`, `acrobot`, `arm`),
//! looked up by name with [`make`] and [`make_domain`]; [`registry`] holds one [`EnvSpec`] per id
//! (threshold, goal flag, time limit, constructors), from which every list of names is derived. [`seeding`] is a numpy-exact generator
//! (SeedSequence → PCG64), which is what makes `reset(seed)` agree with Gymnasium.
//!
//! Each environment is a [`Dynamics`] (pure functions of state and action, every constant named with
//! its source) wrapped in [`Episode`], the one place that keeps time limits, seeding and misuse checks.
//! [`rollout()`](rollout()) (or [`rollout_into`], reusing buffers) runs a `bbk_core::policy::Policy` for an episode and records, contiguously, the features
//! and actions the behaviour kernel needs. [`search`] runs Algorithm 1 of the paper (Bayesian-optimisation
//! policy search) on a domain: a [`DomainSearch`], which runs the search session of `bbk_core::session`.
//!
//! ```
//! use bbk_envs::{ActionMode, Env, make, make_domain, rollout};
//!
//! // Gymnasium semantics, Gymnasium's numbers: CartPole-v1's start state for seed 42.
//! let mut env = make("CartPole-v1")?;
//! env.reset(Some(42))?;
//! let step = env.step(1.into())?;
//! assert!(step.reward == 1.0 && !step.terminated && !step.truncated);
//!
//! // A paper domain with its policy family, parameter box and solved threshold.
//! let mut domain = make_domain("mountain-car")?;
//! let policy = domain.policy(); // logistic over [position, velocity, 1]
//! let theta = [0.0, 5.0, 0.0]; // push in the direction of motion
//! let trajectory = rollout(domain.as_mut(), &policy, &theta, ActionMode::Deterministic, 0)?;
//! assert!(trajectory.terminated()); // reached the flag
//! assert!(trajectory.episode_return() >= domain.solved_threshold());
//! assert_eq!(trajectory.features().len(), trajectory.len() * policy.feature_dim());
//! # Ok::<(), bbk_envs::EnvError>(())
//! ```

pub mod baselines;
pub mod classic;
pub mod domains;
pub mod env;
pub mod error;
pub mod experiment;
pub mod observation_policy;
pub mod registry;
pub mod rollout;
pub mod search;
pub mod seeding;
pub mod spaces;

pub use bbk_core;
pub use domains::{DomainEnv, PolicyDomain};
pub use env::{Dynamics, Env, Episode, Step, Transition};
pub use error::{EnvError, Result};
pub use registry::{EnvKind, EnvSpec, make, make_domain, names};
pub use rollout::{ActionMode, Trajectory, rollout, rollout_into};
pub use search::{DomainEvaluator, DomainSearch, EpisodeRecord, SearchError};
