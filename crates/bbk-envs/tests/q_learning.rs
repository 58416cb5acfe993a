//! Q-learning with tile coding learns: Sutton & Barto's mountain-car set-up on Gymnasium's
//! `MountainCar-v0`, and the per-domain defaults on the paper's domains.
//!
//! Sutton & Barto (2018), Example 10.1 and Figure 10.2, run semi-gradient Sarsa with 8 tilings of
//! 8 × 8, zero (optimistic) weights and ε = 0 on mountain car without a time limit, for
//! α ∈ {0.1/8, 0.2/8, 0.5/8}; their curves fall from hundreds of steps per episode towards ~150 and
//! below within the first 100–200 episodes, faster for the larger step sizes (the figure as recalled,
//! not re-read here; the thresholds below rest on the measurement, not on the book's numbers). With ε = 0 the
//! behaviour is greedy and Q-learning's update is Sarsa's. `MountainCar-v0` adds a 200-step limit, so
//! an episode that fails is cut at 200 (and bootstrapped, not treated as terminal). The thresholds
//! below come from `cargo test -p bbk-envs --test integration q_learning:: -- --ignored --nocapture` (20 seeds,
//! figures in docs/baselines.md): α = 0.5/8 gives mean lengths of 200.0 over episodes 1–10 and
//! 142.5 over episodes 101–200 (worst seed 149.0).

use bbk_envs::baselines::EpisodeMethod;
use bbk_envs::baselines::q_learning::{QLearning, QLearningSettings, run_q_learning};
use bbk_envs::make;

/// Episode lengths of one Q-learning run on `MountainCar-v0`.
fn mountain_car_lengths(alpha: f64, episodes: usize, seed: u64) -> Vec<usize> {
    let mut settings = QLearningSettings::sutton_barto_mountain_car();
    settings.alpha = alpha;
    let mut env = make("MountainCar-v0").expect("registered");
    let mut lengths = Vec::with_capacity(episodes);
    run_q_learning(env.as_mut(), &settings, episodes, seed, &mut |e| {
        lengths.push(e.length);
    })
    .expect("runs");
    lengths
}

/// Mean of episodes `first..=last` (one-based, as the paper counts them).
fn mean(lengths: &[usize], first: usize, last: usize) -> f64 {
    lengths[first - 1..last].iter().sum::<usize>() as f64 / (last - first + 1) as f64
}

#[test]
fn q_learning_learns_mountain_car_with_the_standard_settings_in_the_usual_number_of_episodes() {
    let mut late = Vec::new();
    for seed in 0..5 {
        let lengths = mountain_car_lengths(0.5, 200, seed);
        let (early, after) = (mean(&lengths, 1, 10), mean(&lengths, 101, 200));
        println!("seed {seed}: mean length episodes 1-10 {early:.1}, 101-200 {after:.1}");
        // The first episodes fail: the greedy policy has not yet found the goal.
        assert!(early >= 195.0, "seed {seed}: episodes 1-10 average {early}");
        // By episodes 101-200 it reaches the flag in well under the limit.
        assert!(
            after < 160.0,
            "seed {seed}: episodes 101-200 average {after}"
        );
        late.push(after);
    }
    let pooled = late.iter().sum::<f64>() / late.len() as f64;
    assert!(
        pooled < 150.0,
        "episodes 101-200 average {pooled} over 5 seeds"
    );
}

#[test]
fn larger_step_sizes_learn_faster_as_in_sutton_and_bartos_figure_10_2() {
    let area = |alpha: f64| {
        (0..5)
            .map(|seed| mean(&mountain_car_lengths(alpha, 200, seed), 1, 200))
            .sum::<f64>()
            / 5.0
    };
    let (slow, middle, fast) = (area(0.1), area(0.2), area(0.5));
    println!(
        "mean length over episodes 1-200: α=0.1/8 {slow:.1}, 0.2/8 {middle:.1}, 0.5/8 {fast:.1}"
    );
    assert!(
        fast + 10.0 < middle && middle + 10.0 < slow,
        "{slow} {middle} {fast}"
    );
}

#[test]
fn the_episode_method_reports_exploring_episodes_on_mountain_car_v0_too() {
    let mut seen = Vec::new();
    QLearning::default()
        .run("MountainCar-v0", 40, 2, &mut |e| seen.push(e.clone()))
        .expect("runs");
    assert_eq!(seen.len(), 40);
    assert!(
        seen.iter()
            .all(|e| (e.episode_return + e.length as f64).abs() < 0.5)
    );
    // The same seed and settings through run_q_learning give the same episodes.
    let lengths = mountain_car_lengths(0.5, 40, 2);
    assert_eq!(seen.iter().map(|e| e.length).collect::<Vec<_>>(), lengths);
}

/// The figures of docs/baselines.md: `cargo test -p bbk-envs --test integration q_learning:: -- --ignored --nocapture`.
#[test]
#[ignore = "measurement; prints the tables of docs/baselines.md"]
fn measure_learning_curves() {
    let start = std::time::Instant::now();
    println!("MountainCar-v0, S&B settings, 20 seeds x 300 episodes: mean episode length");
    println!(
        "| α | 1-10 | 51-100 | 101-200 (worst seed) | 201-300 | first episode < 200 steps (mean, worst) |"
    );
    for alpha in [0.1, 0.2, 0.5] {
        let runs: Vec<Vec<usize>> = (0..20)
            .map(|seed| mountain_car_lengths(alpha, 300, seed))
            .collect();
        let avg = |a, b| runs.iter().map(|l| mean(l, a, b)).sum::<f64>() / runs.len() as f64;
        let worst = runs.iter().map(|l| mean(l, 101, 200)).fold(0.0, f64::max);
        let firsts: Vec<usize> = runs
            .iter()
            .map(|l| {
                l.iter()
                    .position(|&x| x < 200)
                    .map_or(usize::MAX, |p| p + 1)
            })
            .collect();
        println!(
            "| {alpha}/8 | {:.1} | {:.1} | {:.1} ({worst:.1}) | {:.1} | {:.1}, {} |",
            avg(1, 10),
            avg(51, 100),
            avg(101, 200),
            avg(201, 300),
            firsts.iter().sum::<usize>() as f64 / firsts.len() as f64,
            firsts.iter().max().copied().unwrap_or(0)
        );
    }
    println!("paper domains, defaults, 10 seeds x 200 episodes: mean return (mean length)");
    println!("| domain | 1-20 | 81-100 | 181-200 | best episode |");
    for domain in bbk_envs::registry::domain_names() {
        let mut sums = [(0.0, 0usize); 3];
        let mut best = f64::NEG_INFINITY;
        for seed in 0..10 {
            let mut episodes = Vec::new();
            QLearning::default()
                .run(domain, 200, seed, &mut |e| episodes.push(e.clone()))
                .expect("runs");
            for (k, (a, b)) in [(1, 20), (81, 100), (181, 200)].into_iter().enumerate() {
                for e in &episodes[a - 1..b] {
                    sums[k].0 += e.episode_return;
                    sums[k].1 += e.length;
                }
            }
            best = episodes
                .iter()
                .map(|e| e.episode_return)
                .fold(best, f64::max);
        }
        let cell = |(r, l): (f64, usize)| format!("{:.1} ({:.0})", r / 200.0, l as f64 / 200.0);
        println!(
            "| `{domain}` | {} | {} | {} | {best:.1} |",
            cell(sums[0]),
            cell(sums[1]),
            cell(sums[2])
        );
    }
    println!("{:.1} s", start.elapsed().as_secs_f64());
}
