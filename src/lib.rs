//! bbk: sample-efficient reinforcement-learning policy search by Bayesian optimisation with a
//! behaviour-based kernel (Wilson, Fern & Tadepalli 2011).
//!
//! This umbrella crate re-exports the workspace's libraries so that one dependency brings them all:
//! the engine of [`bbk_core`] at the top level (`bbk::gp`, `bbk::kernel`, `bbk::acquisition`,
//! `bbk::direct`, ...) and the environments as [`envs`]. It also owns the cross-crate tests and the
//! benchmarks of the repository.

pub use bbk_core::*;
pub use bbk_envs as envs;

/// The README's Rust code, compiled and run as a doctest so that it cannot go stale.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
