//! The ε study of docs/baselines.md ("Exploration from the run's seed"): Q-learning with tile coding on
//! the paper's domains for ε = 0 (Sutton & Barto's setting for −1-per-step tasks), 0.01, 0.02 and
//! 0.05, 30 runs each with the experiment's run seeds (`--seed 0`), 100 episodes.
//!
//! `cargo run --release -p bbk-envs --example q_learning_epsilon`
//!
//! Per domain and ε: runs solved, the median episode of the first solve (unsolved = 101), and the
//! distinct runs counted as `bbk-cli experiment` counts them (sequences of return, length and
//! termination up to the first solve).

use std::collections::BTreeSet;

use bbk_envs::baselines::EpisodeMethod;
use bbk_envs::baselines::q_learning::{QLearning, QLearningSettings};
use bbk_envs::experiment::run_seed;
use bbk_envs::registry;

fn main() {
    let episodes = 100;
    println!("| domain | ε | solved | median episodes to solve | distinct runs |");
    println!("| --- | --: | --: | --: | --: |");
    for env in ["mountain-car", "acrobot", "arm", "cartpole"] {
        let threshold = registry::spec(env).expect("known").solved_threshold;
        for epsilon in [0.0, 0.01, 0.02, 0.05] {
            let mut settings = QLearningSettings::for_domain(env).expect("known");
            settings.epsilon = epsilon;
            let method = QLearning {
                settings: Some(settings),
            };
            let (mut solved, mut firsts, mut sequences) = (0, Vec::new(), BTreeSet::new());
            for run in 0..30 {
                let mut rows = Vec::new();
                method
                    .run(env, episodes, run_seed(0, env, run), &mut |e| {
                        rows.push((e.episode_return, e.length, e.terminated))
                    })
                    .expect("runs");
                let first = rows.iter().position(|r| r.0 >= threshold);
                solved += usize::from(first.is_some());
                firsts.push(first.map_or(episodes + 1, |i| i + 1));
                let end = first.map_or(rows.len(), |i| i + 1);
                sequences.insert(
                    rows[..end]
                        .iter()
                        .map(|&(r, l, t)| (r.to_bits(), l, t))
                        .collect::<Vec<_>>(),
                );
            }
            firsts.sort_unstable();
            let median = (firsts[14] + firsts[15]) as f64 / 2.0;
            println!(
                "| {env} | {epsilon} | {solved}/30 | {median} | {}/30 |",
                sequences.len()
            );
        }
    }
}
