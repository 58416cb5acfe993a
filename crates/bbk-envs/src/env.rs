//! The environment interface (Gymnasium's semantics) and the one episode mechanism every environment
//! shares.
//!
//! An environment's physics is a [`Dynamics`]: pure functions of (state, action) plus how a start
//! state is drawn and what the agent observes. [`Episode`] turns any `Dynamics` into an [`Env`] with
//! Gymnasium's episode semantics: seeded resets (numpy-compatible generator), a time limit that
//! *truncates*, termination by the task, float32 observations, and typed errors for misuse.

use crate::error::{EnvError, Result};
use crate::seeding::Pcg64;
use crate::spaces::{Action, ActionSpace, BoxSpace};

/// What one step produced, besides the observation (read it with [`Env::observation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The reward of this step.
    pub reward: f64,
    /// The task ended (goal reached, pole fell, ...). Gymnasium's `terminated`.
    pub terminated: bool,
    /// The time limit was reached. Gymnasium's `truncated` (it may be true together with
    /// `terminated`, as Gymnasium's `TimeLimit` reports it).
    pub truncated: bool,
}

impl Step {
    /// The episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A reinforcement-learning environment in Gymnasium's semantics, with a discrete or a box action
/// space.
pub trait Env: Send {
    /// The registered name, e.g. `"CartPole-v1"`.
    fn id(&self) -> &'static str;

    /// The action space.
    fn action_space(&self) -> ActionSpace;

    /// The observation space.
    fn observation_space(&self) -> BoxSpace;

    /// The time limit: `truncated` becomes true at this many steps.
    fn max_episode_steps(&self) -> usize;

    /// Starts an episode. `Some(seed)` reseeds the generator exactly as Gymnasium's
    /// `reset(seed=seed)` does; `None` continues the current generator (the first reset must be seeded).
    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32]>;

    /// Applies `action` and advances one step. A discrete action converts from `usize`:
    /// `env.step(1.into())`.
    ///
    /// Errors: [`EnvError::InvalidAction`] for an index outside a discrete space,
    /// [`EnvError::WrongActionKind`] for an action of the other kind, [`EnvError::NotReset`] and
    /// [`EnvError::EpisodeOver`] for a step outside an episode.
    fn step(&mut self, action: Action<'_>) -> Result<Step>;

    /// The current observation (float32, as Gymnasium returns it).
    fn observation(&self) -> &[f32];

    /// The current internal float64 state (what Gymnasium keeps in `env.unwrapped.state`).
    fn state(&self) -> &[f64];

    /// Steps taken in the current episode.
    fn elapsed_steps(&self) -> usize;
}

/// The result of one pure dynamics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Reward of the step.
    pub reward: f64,
    /// Whether the task has ended in the new state.
    pub terminated: bool,
}

/// How a [`Dynamics`] takes its actions: an index `usize` for a discrete space, a real vector
/// `&[f64]` for a box. [`Episode`] checks every action of the [`Env`] interface against the space and
/// converts it with [`StepAction::accept`] before the physics sees it, so a [`Dynamics::step`] never
/// meets an action outside its kind, its range or its dimension.
pub trait StepAction<'a>: Copy {
    /// `action` as this kind of action, checked against `space` (the environment's own).
    ///
    /// # Errors
    /// [`EnvError::WrongActionKind`] for an action of the other kind; for a discrete space
    /// [`EnvError::InvalidAction`] for an index outside it; for a box
    /// [`EnvError::DimensionMismatch`] for a vector of another length and [`EnvError::NonFinite`] for a
    /// NaN or infinite component (a finite value outside the box is the environment's to clip, as
    /// Gymnasium's continuous environments do).
    fn accept(action: Action<'a>, space: &ActionSpace, env: &'static str) -> Result<Self>;
}

impl<'a> StepAction<'a> for usize {
    fn accept(action: Action<'a>, space: &ActionSpace, env: &'static str) -> Result<Self> {
        let (Action::Discrete(action), ActionSpace::Discrete(space)) = (action, space) else {
            return Err(wrong_kind(action, env));
        };
        if !space.contains(action) {
            return Err(EnvError::InvalidAction {
                env,
                action,
                actions: space.n,
            });
        }
        Ok(action)
    }
}

impl<'a> StepAction<'a> for &'a [f64] {
    fn accept(action: Action<'a>, space: &ActionSpace, env: &'static str) -> Result<Self> {
        let (Action::Continuous(action), ActionSpace::Box(space)) = (action, space) else {
            return Err(wrong_kind(action, env));
        };
        if action.len() != space.dim() {
            return Err(EnvError::DimensionMismatch {
                what: "continuous action",
                expected: space.dim(),
                got: action.len(),
            });
        }
        crate::error::ensure_finite("continuous action", action)?;
        Ok(action)
    }
}

fn wrong_kind(action: Action<'_>, env: &'static str) -> EnvError {
    let (expected, got) = match action {
        Action::Discrete(_) => ("continuous", "discrete"),
        Action::Continuous(_) => ("discrete", "continuous"),
    };
    EnvError::WrongActionKind { env, expected, got }
}

/// An environment's physics and task, as pure functions of (state, action).
///
/// [`Episode`] turns it into an [`Env`]. The action kind is the associated [`Dynamics::Action`]:
/// `usize` for a discrete space (`0..n`), `&[f64]` for a box (already checked for its length and
/// finiteness; clipping to the box is the physics' own, as in Gymnasium).
pub trait Dynamics: Clone + Send + Sync + std::fmt::Debug + 'static {
    /// What one action is: `usize` or `&'a [f64]`.
    type Action<'a>: StepAction<'a>;

    /// The registered name.
    fn id(&self) -> &'static str;

    /// Number of state variables.
    fn state_dim(&self) -> usize;

    /// Number of derived values kept after the state variables (default none): pure functions of the
    /// state that a step would otherwise compute twice (Acrobot keeps `sin θ2`, `cos θ2`, which the next
    /// step's first derivative and the observation both need). The state slices handed to
    /// [`Dynamics::step`], [`Dynamics::step_and_observe`] and [`Dynamics::observe`] have length
    /// `state_dim() + cache_dim()`; [`Env::state`] shows the state variables only.
    fn cache_dim(&self) -> usize {
        0
    }

    /// Fills the derived values of `state` (length `state_dim() + cache_dim()`) from its variables.
    fn fill_cache(&self, _state: &mut [f64]) {}

    /// The action space: `Discrete(n)` when [`Dynamics::Action`] is `usize`, a `Box` when it is
    /// `&[f64]` (its bounds are the ones the physics clips to).
    fn action_space(&self) -> ActionSpace;

    /// The observation space (its dimension is the observation length).
    fn observation_space(&self) -> BoxSpace;

    /// The time limit of an episode.
    fn max_episode_steps(&self) -> usize;

    /// Draws a start state into `state` (length [`Dynamics::state_dim`]).
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]);

    /// Computes the successor of `state` under `action` (a valid action) into `next`, derived values
    /// included (those of `state` are valid on entry).
    fn step(&self, state: &[f64], action: Self::Action<'_>, next: &mut [f64]) -> Transition;

    /// Writes the observation of `state` into `observation`.
    fn observe(&self, state: &[f64], observation: &mut [f32]);

    /// [`Dynamics::step`] followed by [`Dynamics::observe`] of the new state, which is what an episode
    /// step does. An environment whose termination test and observation share work (Acrobot: both need
    /// `cos θ1`) overrides it to do that work once; the results must equal the two calls'.
    #[inline]
    fn step_and_observe(
        &self,
        state: &[f64],
        action: Self::Action<'_>,
        next: &mut [f64],
        observation: &mut [f32],
    ) -> Transition {
        let transition = self.step(state, action, next);
        self.observe(next, observation);
        transition
    }

    /// The observation right after a reset. Defaults to [`Dynamics::observe`]; Acrobot overrides it
    /// because Gymnasium computes that one observation in float32 arithmetic.
    fn observe_initial(&self, state: &[f64], observation: &mut [f32]) {
        self.observe(state, observation);
    }
}

/// Any [`Dynamics`] with Gymnasium's episode bookkeeping: an [`Env`].
#[derive(Debug, Clone)]
pub struct Episode<D: Dynamics> {
    dynamics: D,
    /// `dynamics.action_space()`, kept so that checking an action allocates nothing.
    action_space: ActionSpace,
    rng: Option<Pcg64>,
    state: Vec<f64>,
    next: Vec<f64>,
    observation: Vec<f32>,
    elapsed: usize,
    phase: Phase,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NeverReset,
    Running,
    Over,
}

impl<D: Dynamics> Episode<D> {
    /// Wraps `dynamics`; call [`Env::reset`] with a seed before stepping.
    pub fn new(dynamics: D) -> Self {
        let n = dynamics.state_dim() + dynamics.cache_dim();
        let m = dynamics.observation_space().dim();
        Self {
            action_space: dynamics.action_space(),
            dynamics,
            rng: None,
            state: vec![0.0; n],
            next: vec![0.0; n],
            observation: vec![0.0; m],
            elapsed: 0,
            phase: Phase::NeverReset,
        }
    }

    /// The wrapped dynamics.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }

    /// Starts an episode from a given state instead of a drawn one (for replaying recorded episodes
    /// and for tests). The generator is left as it is.
    pub fn reset_to_state(&mut self, state: &[f64]) -> Result<&[f32]> {
        let n = self.dynamics.state_dim();
        if state.len() != n {
            return Err(EnvError::DimensionMismatch {
                what: "state",
                expected: n,
                got: state.len(),
            });
        }
        crate::error::ensure_finite("state", state)?;
        self.state[..n].copy_from_slice(state);
        self.dynamics.fill_cache(&mut self.state);
        self.dynamics.observe(&self.state, &mut self.observation);
        self.elapsed = 0;
        self.phase = Phase::Running;
        Ok(&self.observation)
    }
}

impl<D: Dynamics> Env for Episode<D> {
    fn id(&self) -> &'static str {
        self.dynamics.id()
    }

    fn action_space(&self) -> ActionSpace {
        self.action_space.clone()
    }

    fn observation_space(&self) -> BoxSpace {
        self.dynamics.observation_space()
    }

    fn max_episode_steps(&self) -> usize {
        self.dynamics.max_episode_steps()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32]> {
        if let Some(seed) = seed {
            self.rng = Some(Pcg64::from_seed(seed));
        }
        let rng = self.rng.as_mut().ok_or(EnvError::MissingSeed {
            env: self.dynamics.id(),
        })?;
        let n = self.dynamics.state_dim();
        self.dynamics.initial_state(rng, &mut self.state[..n]);
        self.dynamics.fill_cache(&mut self.state);
        self.dynamics
            .observe_initial(&self.state, &mut self.observation);
        self.elapsed = 0;
        self.phase = Phase::Running;
        Ok(&self.observation)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step> {
        let env = self.dynamics.id();
        match self.phase {
            Phase::NeverReset => return Err(EnvError::NotReset { env }),
            Phase::Over => return Err(EnvError::EpisodeOver { env }),
            Phase::Running => {}
        }
        let action = D::Action::accept(action, &self.action_space, env)?;
        let transition = self.dynamics.step_and_observe(
            &self.state,
            action,
            &mut self.next,
            &mut self.observation,
        );
        std::mem::swap(&mut self.state, &mut self.next);
        self.elapsed += 1;
        let step = Step {
            reward: transition.reward,
            terminated: transition.terminated,
            truncated: self.elapsed >= self.dynamics.max_episode_steps(),
        };
        if step.done() {
            self.phase = Phase::Over;
        }
        Ok(step)
    }

    fn observation(&self) -> &[f32] {
        &self.observation
    }

    fn state(&self) -> &[f64] {
        &self.state[..self.dynamics.state_dim()]
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }
}
