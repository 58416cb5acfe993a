//! What `bbk-cli experiment` and a program that writes its run files from outside must agree on: the
//! run seeds, the start states, the execution of a θ and the text of a run file.
//!
//! `bbk-cli experiment --external NAME` aggregates run files that another program writes (the peer
//! libraries of `benches/peers/`, through the wheel's `bbk.experiment`). Their runs are comparable with
//! bbk's only if run r of a peer starts every episode from the state bbk's methods start run r from
//! and executes its θ as bbk's θ-methods do, and they are read back only if their files have the exact
//! shape bbk's have. Everything that decides those lives here, once, for both:
//!
//! * [`run_seed`]: the seed of run r on a domain (the same for every method: common random numbers);
//! * [`ThetaRun`]: one run of a method that executes one θ per episode, as
//!   [`random_search`](crate::baselines::random_search) and [`cma_es`](crate::baselines::cma_es) run
//!   theirs: episode i reset with [`reset_seed`]`(run seed, i)`, the domain's policy executed
//!   deterministically (the most probable action) on its parameter box, until its time limit;
//! * [`run_csv`]: the run file of a run's episodes (`RUN_HEADER`, then `theta_0,…`).
//!
//! The formulas are documented in `docs/experiments.md`.

use bbk_core::session::EpisodeRecord;

use crate::baselines::{ParameterEpisodes, reset_seed};
use crate::search::SearchError;
use crate::seeding::SeedSequence;

/// The entropy word that keeps the experiment's run seeds apart from every other stream derived from
/// the same user seed (all the tags live in `bbk_core::random::streams`).
pub const RUN_STREAM_TAG: u32 = bbk_core::random::streams::RUN;

/// The header of every run file, followed by `theta_0,…,theta_{d−1}` for a method that executes one
/// parameter vector θ per episode (the BO methods, random search, CMA-ES, the peers; not Q-learning or
/// LSPI).
pub const RUN_HEADER: &str = "episode,return,length,terminated,best_return";

/// The seed of run `run` (zero-based) on `env` in an experiment seeded with `seed`, for every method:
/// the first 64-bit word of numpy's `SeedSequence(entropy).generate_state(1, np.uint64)` for the
/// entropy words `[seed lo, seed hi, run lo, run hi, RUN_STREAM_TAG, len(env), env…]`, where the name
/// is its UTF-8 bytes packed four to a little-endian word (the last zero-padded) and preceded by its
/// byte count. Fixed-width numbers and the counted name make distinct (seed, run, env) give distinct
/// entropy; the seed depends on nothing else (not the method, not the job count, not the order runs
/// finish in).
///
/// The method is left out on purpose: run r of every method resets its episodes with the same seeds,
/// so the methods face the same start states and can be compared run by run (common random numbers,
/// the paired comparisons of docs/experiments.md). Until 2026-12-22 the method's name was part of the
/// entropy; the first runs of docs/results.md were made that way (they were replaced on that day).
pub fn run_seed(seed: u64, env: &str, run: u64) -> u64 {
    let halves = |x: u64| [(x & 0xFFFF_FFFF) as u32, (x >> 32) as u32];
    let mut words = Vec::with_capacity(16);
    words.extend(halves(seed));
    words.extend(halves(run));
    words.push(RUN_STREAM_TAG);
    let bytes = env.as_bytes();
    words.push(bytes.len() as u32);
    words.extend(bytes.chunks(4).map(|chunk| {
        let mut word = [0_u8; 4];
        word[..chunk.len()].copy_from_slice(chunk);
        u32::from_le_bytes(word)
    }));
    SeedSequence::from_entropy_words(&words).generate_state_u64(1)[0]
}

/// The run file of `episodes` (in order, numbered from 1): [`RUN_HEADER`], `theta_0…` as many as the
/// first episode's θ has, then one row per episode with `best_return` the running maximum of the
/// returns. Numbers are printed as Rust prints `f64` (the shortest text that reads back to the same
/// bits, never an exponent). The caller checks that every θ has the same length.
pub fn run_csv(episodes: &[EpisodeRecord]) -> String {
    let dim = episodes.first().map_or(0, |e| e.theta.len());
    let mut csv = String::from(RUN_HEADER);
    for d in 0..dim {
        csv.push_str(&format!(",theta_{d}"));
    }
    csv.push('\n');
    let mut best = f64::NEG_INFINITY;
    for e in episodes {
        best = best.max(e.episode_return);
        csv.push_str(&format!(
            "{},{},{},{},{}",
            e.episode, e.episode_return, e.length, e.terminated, best
        ));
        for v in &e.theta {
            csv.push_str(&format!(",{v}"));
        }
        csv.push('\n');
    }
    csv
}

/// One run of a method that executes one θ per episode, with θ chosen outside bbk: episode i (from 0)
/// runs the domain's policy with the i-th θ given to [`episode`](Self::episode), deterministically,
/// reset with [`reset_seed`]`(run seed, i)`, exactly as `random` and `cma-es` run theirs.
pub struct ThetaRun {
    episodes: ParameterEpisodes,
    run_seed: u64,
    records: Vec<EpisodeRecord>,
}

impl ThetaRun {
    /// A run on `env` (a name [`crate::search::search_domain`] accepts) seeded with `run_seed` (from
    /// [`run_seed`] for an experiment's run).
    ///
    /// # Errors
    /// [`SearchError::UnknownDomain`] listing the supported names.
    pub fn new(env: &str, run_seed: u64) -> Result<Self, SearchError> {
        Ok(Self {
            episodes: ParameterEpisodes::new(env, 1, run_seed)?,
            run_seed,
            records: Vec::new(),
        })
    }

    /// The domain's parameter box, one `(lo, hi)` per coordinate of θ.
    pub fn parameter_box(&self) -> &[(f64, f64)] {
        self.episodes.parameter_box()
    }

    /// The run seed.
    pub fn run_seed(&self) -> u64 {
        self.run_seed
    }

    /// The reset seed of the next episode: [`reset_seed`]`(run seed, episodes so far)`.
    pub fn next_reset_seed(&self) -> u64 {
        reset_seed(self.run_seed, self.records.len())
    }

    /// Runs the next episode with `theta` and returns its record (numbered from 1, with the running
    /// best return).
    ///
    /// # Errors
    /// [`SearchError::InvalidConfig`] (setting `theta`) for a θ of the wrong length, with a non-finite
    /// coordinate, or outside the parameter box (naming the coordinate), and for an episode beyond
    /// [`MAX_EPISODES`](bbk_core::limits::MAX_EPISODES); the environment's errors. A refused θ runs
    /// nothing and leaves the run as it was.
    pub fn episode(&mut self, theta: &[f64]) -> Result<&EpisodeRecord, SearchError> {
        let invalid = |reason: String| SearchError::InvalidConfig {
            setting: "theta",
            reason,
        };
        let bounds = self.parameter_box();
        if theta.len() != bounds.len() {
            return Err(invalid(format!(
                "{} coordinates, the parameter box has {}",
                theta.len(),
                bounds.len()
            )));
        }
        for (d, (&t, &(lo, hi))) in theta.iter().zip(bounds).enumerate() {
            if !t.is_finite() {
                return Err(invalid(format!("coordinate {d} is {t}")));
            }
            if !(lo..=hi).contains(&t) {
                return Err(invalid(format!(
                    "coordinate {d} is {t}, outside the parameter box [{lo}, {hi}]"
                )));
            }
        }
        if self.records.len() >= bbk_core::limits::MAX_EPISODES {
            return Err(SearchError::InvalidConfig {
                setting: "episodes",
                reason: format!(
                    "a run has at most {} episodes (bbk_core::limits)",
                    bbk_core::limits::MAX_EPISODES
                ),
            });
        }
        let record = self.episodes.run(theta, self.records.len())?;
        self.records.push(record);
        Ok(self.records.last().expect("just pushed"))
    }

    /// The episodes run so far, in order.
    pub fn records(&self) -> &[EpisodeRecord] {
        &self.records
    }

    /// The run file of the episodes so far ([`run_csv`]).
    pub fn csv(&self) -> String {
        run_csv(&self.records)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::EpisodeMethod;
    use crate::baselines::random_search::RandomSearch;

    /// A θ-run fed the θ's that `random` executed gives `random`'s records and its run file, byte for
    /// byte: the execution and the start states are the methods' own.
    #[test]
    fn a_theta_run_replays_random_search_exactly() {
        for domain in crate::registry::domain_names() {
            let seed = run_seed(3, domain, 1);
            let mut recorded = Vec::new();
            RandomSearch
                .run(domain, 6, seed, &mut |e| recorded.push(e.clone()))
                .expect("runs");
            let mut run = ThetaRun::new(domain, seed).expect("known domain");
            for (i, e) in recorded.iter().enumerate() {
                assert_eq!(run.next_reset_seed(), reset_seed(seed, i));
                let replayed = run.episode(&e.theta).expect("in the box");
                assert_eq!(
                    (replayed.episode, replayed.length, replayed.terminated),
                    (e.episode, e.length, e.terminated),
                    "{domain}"
                );
                assert_eq!(
                    replayed.episode_return.to_bits(),
                    e.episode_return.to_bits(),
                    "{domain}"
                );
            }
            assert_eq!(run.csv(), run_csv(&recorded), "{domain}");
        }
    }

    #[test]
    fn a_theta_run_refuses_a_theta_it_would_not_run_as_bbk_does() {
        let mut run = ThetaRun::new("cartpole", 5).expect("known domain");
        let dim = run.parameter_box().len();
        let (lo, hi) = run.parameter_box()[0];
        let mut wrong = vec![vec![0.0; dim + 1], vec![f64::NAN; dim]];
        let mut outside = vec![0.0; dim];
        outside[0] = hi + 1e-9;
        wrong.push(outside);
        let mut below = vec![0.0; dim];
        below[0] = lo - 1.0;
        wrong.push(below);
        for theta in &wrong {
            let error = run.episode(theta).expect_err("refused");
            assert!(
                matches!(
                    error,
                    SearchError::InvalidConfig {
                        setting: "theta",
                        ..
                    }
                ),
                "{error}"
            );
        }
        assert!(run.records().is_empty(), "a refused θ runs nothing");
        run.episode(&vec![hi; dim]).expect("the box is closed");
        assert_eq!(run.records()[0].episode, 1);
        assert!(matches!(
            ThetaRun::new("nowhere", 0),
            Err(SearchError::UnknownDomain { .. })
        ));
    }

    #[test]
    fn run_files_print_numbers_as_rust_does_with_the_running_best() {
        let record = |episode: usize, episode_return: f64, theta: Vec<f64>| EpisodeRecord {
            episode,
            evaluation: episode - 1,
            theta,
            episode_return,
            length: 7,
            terminated: episode == 1,
            truncated: false,
            best_return: f64::NAN,
            seconds: 0.0,
        };
        let csv = run_csv(&[
            record(1, -3.0, vec![0.5, 1e-5]),
            record(2, -4.25, vec![-0.0, 1e20]),
        ]);
        assert_eq!(
            csv,
            "episode,return,length,terminated,best_return,theta_0,theta_1\n\
             1,-3,7,true,-3,0.5,0.00001\n\
             2,-4.25,7,false,-3,-0,100000000000000000000\n"
        );
        assert_eq!(run_csv(&[]), format!("{RUN_HEADER}\n"));
    }
}
