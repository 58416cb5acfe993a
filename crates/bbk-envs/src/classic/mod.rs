//! Gymnasium's classic-control environments, reproduced bit for bit (gymnasium 1.4.0).

pub mod acrobot;
pub mod cartpole;
pub mod mountain_car;
pub mod numpy_float32;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use mountain_car::MountainCar;
