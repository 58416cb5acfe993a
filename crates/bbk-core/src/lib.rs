//! # bbk-core: the Bayesian-optimisation engine of bbk
//!
//! Policy search treats a policy's parameters θ as the input of an expensive black box, the expected
//! return η(θ). Bayesian optimisation models η with a Gaussian process and picks the next θ by maximising
//! an acquisition function such as Expected Improvement. This crate holds the pieces, each usable on its
//! own and each checked against an implementation nobody here wrote:
//!
//! | module | what | checked against |
//! | --- | --- | --- |
//! | [`gp`] | Gaussian-process regression on standardised targets, O(n²) incremental append, hyper-parameters by maximum marginal likelihood | scikit-learn 1.9.1 |
//! | [`kernel`] | the [`Kernel`](kernel::Kernel) abstraction (batched, over an associated data type), squared exponential with precisions ρ, Matérn 5/2, scale/sum/product | closed forms |
//! | [`linalg`] | the one Cholesky (faer), its PSD repair ladder (jitter, then eigenvalue clipping) and the O(n²) append | fresh factorisations |
//! | [`bo`] | the ask/tell Bayesian optimiser: initial random points, then the acquisition maximised by DIRECT over the GP, ML-II refits, observers | benchmark functions vs random search |
//! | [`acquisition`] | EI, a log-EI that stays finite far in the tail, PI, UCB; batch forms | mpmath at 80 digits |
//! | [`special`] | φ, Φ, log Φ, erfcx, log1mexp, accurate in both tails | mpmath, scipy |
//! | [`direct`] | DIRECT and DIRECT-L with a batch objective | scipy.optimize.direct 1.17.1 |
//! | [`model`] | a k-nearest-neighbour model of the environment from stored steps, and the returns it predicts for policies not yet run | exact rollouts of known systems, brute-force neighbours |
//! | [`policy`] | logistic, softmax and factored-logistic policies with batched log-probabilities | naive formulas, exact asymptotics |
//! | [`session`] | the search specification, its one builder, the object-safe [`Optimizer`](session::Optimizer), the episode loop with observers, and checkpoints restored without replay | the uninterrupted run, bit for bit |
//! | [`random`] | numpy's `SeedSequence` and `PCG64`, bit for bit, and the seed streams | numpy 2.4.6 |
//! | [`error`] | the typed [`Error`] every fallible function returns | |
//!
//! Conventions: returns are *maximised*; DIRECT *minimises*, so the acquisition is negated for it. All
//! randomness comes from a generator the caller passes in (`rng: &mut R`). Bad input is a typed
//! [`Error`] that names the problem; nothing panics on user input and nothing returns a silent NaN.
//!
//! ## A complete Bayesian-optimisation loop
//!
//! Maximise a function on a box with a GP, log-EI and DIRECT (the loop of Wilson, Fern & Tadepalli
//! with a squared-exponential kernel; the behaviour kernel plugs into the same optimiser), through the
//! ask/tell interface of [`bo`]:
//!
//! ```
//! use bbk_core::bo::{BayesOpt, BayesOptConfig};
//! use bbk_core::direct;
//! use bbk_core::gp::GpConfig;
//! use bbk_core::kernel::SquaredExponential;
//! use rand::SeedableRng;
//!
//! # fn main() -> bbk_core::Result<()> {
//! // The "return" to maximise: minus the Branin function (best value −0.397887).
//! let episode_return = |x: &[f64]| -direct::test_functions::branin(x);
//! let config = BayesOptConfig::new(vec![(-5.0, 10.0), (0.0, 15.0)])?
//!     .with_initial_points(3)? // uniform random points before the model is used
//!     .with_inner_budget(400)?; // DIRECT-L evaluations of log-EI per ask, in batches
//! let gp = GpConfig::new(SquaredExponential::new(&[0.1, 0.1])?);
//! let mut optimiser = BayesOpt::for_points(config, gp)?;
//!
//! let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
//! for _ in 0..25 {
//!     // Hyper-parameters are refitted by maximum marginal likelihood before each model-based ask.
//!     let theta = optimiser.ask(&mut rng)?;
//!     optimiser.tell_point(&theta, episode_return(&theta))?;
//! }
//! let (_, best) = optimiser.best().expect("25 observations");
//! // 25 evaluations in all bring the best return within 0.02 of the optimum −0.397887.
//! assert!(best > -0.397887 - 0.02, "best return {best}");
//! # Ok(())
//! # }
//! ```
//!
//! The docs in the repository's `docs/` folder give the formulas, the numerics and the measured
//! accuracy and speed of each part.

pub mod acquisition;
pub mod bo;
pub mod direct;
pub mod error;
pub mod gp;
pub mod interrupt;
pub mod kernel;
pub mod limits;
pub mod linalg;
pub mod model;
pub mod policy;
pub mod random;
pub mod session;
pub mod special;

pub use error::{Error, Result};
