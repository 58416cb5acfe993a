//! How long restoring a search from its checkpoint takes: a behaviour-kernel session with n evaluated
//! policies of T-step trajectories (5 features, a logistic policy, as `benches/bo_iteration.rs`) is
//! saved, then loaded several times; the median load time is printed with the file size.
//!
//! `cargo run --release --example checkpoint_load` (n = 200, T = 1000); `BBK_N=50,200 BBK_T=200` pick
//! other sizes. Loading parses the JSON, rebuilds the behaviour data (every divergence between stored
//! policies), and factorises the GP once; nothing is re-asked.

use std::time::Instant;

use bbk::random::Pcg64;
use bbk::session::{
    InitialDesign, KernelKind, Observation, PolicySpec, RefitPolicy, SearchSpec, Session,
    Trajectories,
};

const K: usize = 5;

fn sizes(name: &str, default: &[usize]) -> Vec<usize> {
    std::env::var(name)
        .ok()
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .filter(|v: &Vec<usize>| !v.is_empty())
        .unwrap_or_else(|| default.to_vec())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let steps = sizes("BBK_T", &[1000])[0];
    let dir = std::env::temp_dir().join(format!("bbk-checkpoint-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    println!("n     T     file MB   load s (median of 5)   per policy ms");
    for n in sizes("BBK_N", &[200]) {
        let mut spec = SearchSpec::new(vec![(-2.0, 2.0); K], KernelKind::Behavior.default_spec());
        spec.policy = Some(PolicySpec::Logistic { features: K });
        spec.initial_design = InitialDesign::Uniform { points: 1 };
        spec.refit = RefitPolicy::Never;
        let policy = spec
            .policy
            .map(PolicySpec::policy)
            .transpose()?
            .ok_or("policy")?;
        let mut session = Session::new(spec)?;
        let mut rng = Pcg64::from_seed(1);
        for _ in 0..n {
            let theta: Vec<f64> = (0..K).map(|_| -2.0 + 4.0 * rng.next_f64()).collect();
            let mut features = Vec::with_capacity(steps * K);
            let mut actions = Vec::with_capacity(steps);
            for _ in 0..steps {
                let start = features.len();
                features.push(1.0);
                for _ in 1..K {
                    features.push(2.0 * rng.next_f64() - 1.0);
                }
                actions.push(policy.act_deterministic(&theta, &features[start..])?);
            }
            let value = -theta.iter().map(|t| t * t).sum::<f64>();
            session.tell(&Observation {
                theta: &theta,
                value,
                trajectories: Some(Trajectories {
                    features: &features,
                    actions: (&actions).into(),
                    lengths: &[steps],
                }),
                model_steps: None,
            })?;
        }
        let path = dir.join(format!("n{n}.json"));
        session.save(&path)?;
        let bytes = std::fs::metadata(&path)?.len();
        let mut times = Vec::new();
        for _ in 0..5 {
            let start = Instant::now();
            let restored = Session::load(&path)?;
            times.push(start.elapsed().as_secs_f64());
            assert_eq!(restored.optimizer().len(), n);
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        println!(
            "{n:<5} {steps:<5} {:>8.1}   {median:>20.3}   {:>13.2}",
            bytes as f64 / 1e6,
            1e3 * median / n as f64
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
