//! Learning-curve summary of the policy-search baselines on the paper's domains: for each method and
//! domain, the mean over seeds of the best and the last-five-episode mean return within N episodes,
//! and the wall-clock seconds. `cargo run -p bbk-envs --release --example baseline_curves [N] [SEEDS]`.

use std::time::Instant;

use bbk_envs::baselines::EpisodeMethod;
use bbk_envs::baselines::cma_es::CmaEsMethod;
use bbk_envs::baselines::lspi::Lspi;
use bbk_envs::baselines::random_search::RandomSearch;
use bbk_envs::registry;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let episodes: usize = args.next().map_or(Ok(30), |a| a.parse())?;
    let seeds: u64 = args.next().map_or(Ok(5), |a| a.parse())?;
    let methods: Vec<Box<dyn EpisodeMethod>> = vec![
        Box::new(RandomSearch),
        Box::new(CmaEsMethod::default()),
        Box::new(Lspi::default()),
    ];
    println!("| method | domain | best return | mean of last 5 | seconds per run |");
    println!("| --- | --- | ---: | ---: | ---: |");
    for method in &methods {
        for domain in registry::domain_names() {
            let (mut best, mut last, mut seconds) = (0.0, 0.0, 0.0);
            for seed in 0..seeds {
                let mut returns = Vec::with_capacity(episodes);
                let start = Instant::now();
                method.run(domain, episodes, seed, &mut |e| {
                    returns.push(e.episode_return)
                })?;
                seconds += start.elapsed().as_secs_f64();
                best += returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let tail = &returns[returns.len().saturating_sub(5)..];
                last += tail.iter().sum::<f64>() / tail.len() as f64;
            }
            let s = seeds as f64;
            println!(
                "| {} | {domain} | {:.1} | {:.1} | {:.2} |",
                method.name(),
                best / s,
                last / s,
                seconds / s
            );
        }
    }
    Ok(())
}
