//! `MountainCar-v0`, bit for bit as Gymnasium 1.4.0's `MountainCarEnv`.
//!
//! Source of every constant and of the order of operations:
//! `gymnasium/envs/classic_control/mountain_car.py` (gymnasium 1.4.0), after Moore (1990).

use crate::env::{Dynamics, Transition};
use crate::seeding::Pcg64;
use crate::spaces::{ActionSpace, BoxSpace};

/// Left end of the track (`self.min_position = -1.2`).
pub const MIN_POSITION: f64 = -1.2;
/// Right end of the track (`self.max_position = 0.6`).
pub const MAX_POSITION: f64 = 0.6;
/// Speed limit (`self.max_speed = 0.07`).
pub const MAX_SPEED: f64 = 0.07;
/// Position of the flag (`self.goal_position = 0.5`).
pub const GOAL_POSITION: f64 = 0.5;
/// Velocity needed at the flag (`goal_velocity=0` by default).
pub const GOAL_VELOCITY: f64 = 0.0;
/// Acceleration per unit of action (`self.force = 0.001`).
pub const FORCE: f64 = 0.001;
/// Gravity coefficient (`self.gravity = 0.0025`).
pub const GRAVITY: f64 = 0.0025;
/// Start position interval (`reset`: `uniform(low=-0.6, high=-0.4)`).
pub const START_POSITION: (f64, f64) = (-0.6, -0.4);
/// `max_episode_steps=200` in Gymnasium's registration of `MountainCar-v0`.
pub const MAX_EPISODE_STEPS: usize = 200;
/// Every episode's return lies in `[−200, −1]`: the reward is −1 on every step, the one at the flag
/// included, and an episode takes at least one step and at most [`MAX_EPISODE_STEPS`].
pub const RETURN_RANGE: (f64, f64) = (-(MAX_EPISODE_STEPS as f64), -1.0);

/// One step of the car: `state = [position, velocity]`, actions 0 (push left), 1 (none), 2 (right).
/// Returns the new state and whether the car is at the flag.
///
/// Gymnasium writes `velocity += (action - 1) * force + cos(3 * position) * (-gravity)`: the sum of
/// the two terms is formed first and then added to the velocity, which is kept here (it is not the
/// same as adding them one by one).
#[inline]
pub fn mountain_car_step(state: &[f64; 2], push: f64) -> ([f64; 2], bool) {
    let [mut position, mut velocity] = *state;
    velocity += push * FORCE + (3.0 * position).cos() * (-GRAVITY);
    velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
    position += velocity;
    position = position.clamp(MIN_POSITION, MAX_POSITION);
    if position <= MIN_POSITION && velocity < 0.0 {
        velocity = 0.0;
    }
    let at_goal = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
    ([position, velocity], at_goal)
}

/// The observation space `[-1.2, 0.6] × [-0.07, 0.07]`.
pub fn mountain_car_observation_space() -> BoxSpace {
    BoxSpace {
        low: vec![MIN_POSITION as f32, -MAX_SPEED as f32],
        high: vec![MAX_POSITION as f32, MAX_SPEED as f32],
    }
}

/// `MountainCar-v0`: reward −1 per step, terminates at the flag, 200-step limit.
#[derive(Debug, Clone, Copy, Default)]
pub struct MountainCar;

impl Dynamics for MountainCar {
    type Action<'a> = usize;

    fn id(&self) -> &'static str {
        "MountainCar-v0"
    }
    fn state_dim(&self) -> usize {
        2
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::discrete(3)
    }
    fn observation_space(&self) -> BoxSpace {
        mountain_car_observation_space()
    }
    fn max_episode_steps(&self) -> usize {
        MAX_EPISODE_STEPS
    }
    fn initial_state(&self, rng: &mut Pcg64, state: &mut [f64]) {
        state[0] = rng.uniform_valid(START_POSITION.0, START_POSITION.1);
        state[1] = 0.0;
    }
    fn step(&self, state: &[f64], action: usize, next: &mut [f64]) -> Transition {
        // `(action - 1)` is a Python int, so the push is exactly −1, 0 or +1.
        let push = action as f64 - 1.0;
        let (new, terminated) = mountain_car_step(&[state[0], state[1]], push);
        next.copy_from_slice(&new);
        Transition {
            reward: -1.0,
            terminated,
        }
    }
    fn observe(&self, state: &[f64], observation: &mut [f32]) {
        super::cartpole::cast_observation(state, observation);
    }
}
