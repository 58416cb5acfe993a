//! numpy-exact seeding: [`SeedSequence`] and [`Pcg64`], re-exported from [`bbk_core::random`].
//!
//! Gymnasium seeds an environment with `np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))`;
//! the environments here draw their start states from the same generator, bit for bit. The generator
//! lives in the core because the search session owns one and checkpoints its state.
//!
//! ```
//! use bbk_envs::seeding::Pcg64;
//!
//! // `np.random.Generator(np.random.PCG64(np.random.SeedSequence(0))).random()`
//! let mut rng = Pcg64::from_seed(0);
//! assert_eq!(rng.next_f64().to_bits(), 0.6369616873214543_f64.to_bits());
//! ```

pub use bbk_core::random::{PCG64_MULTIPLIER, POOL_SIZE, Pcg64, SeedSequence, seed_to_u32_words};
