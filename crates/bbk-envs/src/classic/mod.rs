//! Gymnasium's classic-control environments, reproduced bit for bit (gymnasium 1.4.0): the three
//! with discrete actions and the two with a box of actions.

pub mod acrobot;
pub mod cartpole;
pub mod continuous_mountain_car;
pub mod mountain_car;
pub mod numpy_float32;
pub mod pendulum;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use continuous_mountain_car::ContinuousMountainCar;
pub use mountain_car::MountainCar;
pub use pendulum::Pendulum;
