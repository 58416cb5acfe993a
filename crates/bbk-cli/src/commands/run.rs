//! `bbk-cli run`: policy search on one of the paper's domains.

use std::process::ExitCode;

use anyhow::bail;
use bbk_core::gp::RepairStats;
use bbk_core::kernel::Estimator;
use bbk_envs::search::{DEFAULT_ALPHA, DEFAULT_SCALE, KernelChoice, SearchConfig, SearchError};
use bbk_envs::{SearchSummary, run_search};
use serde_json::{Value, json};

use crate::UsageError;
use crate::cli::{EstimatorArg, KernelArg, RunArgs};
use crate::output::OutDir;
use crate::progress::Progress;

/// Runs `bbk-cli run`.
pub fn run_search_command(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let (config, parameter_box) = resolve(args)?;
    let threshold = bbk_envs::registry::spec(&config.domain)
        .map(|s| s.solved_threshold)
        .map_err(|e| UsageError(e.to_string()))?;
    let mut out = match &args.out {
        Some(dir) => Some(OutDir::create(
            dir,
            args.force,
            &config_json(&config, &parameter_box),
            parameter_box.len(),
        )?),
        None => None,
    };
    let mut progress = Progress::new(config.episodes, args.quiet);
    let result = run_search(&config, &mut |record| {
        if let Some(out) = out.as_mut() {
            out.episode(record);
        }
        progress.episode(record);
    });
    progress.finish();
    let summary = match result {
        Ok(summary) => summary,
        Err(e) if e.is_config_error() => bail!(UsageError(e.to_string())),
        Err(e) => bail!("policy search failed: {e}"),
    };
    let mut summary_json = summary_json(&config, &summary, threshold);
    // The one wall-clock value in the files: everything else is a function of the configuration.
    summary_json["seconds"] = json!(summary.seconds);
    if let Some(out) = out {
        out.finish(&summary_json)?;
    }
    if args.json {
        println!("{summary_json}");
    } else {
        print_summary(&config, &summary, threshold);
    }
    Ok(ExitCode::SUCCESS)
}

fn usage(e: SearchError) -> anyhow::Error {
    UsageError(e.to_string()).into()
}

/// The validated configuration and the domain's parameter box.
fn resolve(args: &RunArgs) -> anyhow::Result<(SearchConfig, Vec<(f64, f64)>)> {
    let estimator = match args.estimator {
        EstimatorArg::Paper => Estimator::Paper,
        EstimatorArg::PerStep => Estimator::PerStep,
        EstimatorArg::ExactKl => Estimator::ExactKl,
    };
    let vector_kernel = args.kernel != KernelArg::Behavior;
    if vector_kernel && (args.alpha.is_some() || args.fit_alpha) {
        bail!(UsageError(
            "--alpha and --fit-alpha apply to --kernel behavior only".into()
        ));
    }
    if !vector_kernel && (args.rho.is_some() || args.fit_rho) {
        bail!(UsageError(
            "--rho and --fit-rho apply to --kernel se and matern only".into()
        ));
    }
    let kernel = match args.kernel {
        KernelArg::Behavior => KernelChoice::Behavior {
            alpha: (!args.fit_alpha).then(|| args.alpha.unwrap_or(DEFAULT_ALPHA)),
            estimator,
        },
        KernelArg::Se => KernelChoice::SquaredExponential { rho: None },
        KernelArg::Matern => KernelChoice::Matern {
            length_scales: None,
        },
    };
    let mut config = SearchConfig::new(args.env.clone(), kernel);
    config.episodes = args.episodes;
    config.episodes_per_theta = args.episodes_per_theta;
    config.seed = args.seed;
    config.initial_points = args.initial_points;
    config.direct_variant = args.direct_variant.to_core();
    config.direct_budget = args.direct_budget;
    config.max_jitter = args.max_jitter;
    let parameter_box = config.validate().map_err(usage)?;
    if vector_kernel && !args.fit_rho {
        let scales = vec![args.rho.unwrap_or(DEFAULT_SCALE); parameter_box.len()];
        config.kernel = match args.kernel {
            KernelArg::Se => KernelChoice::SquaredExponential { rho: Some(scales) },
            _ => KernelChoice::Matern {
                length_scales: Some(scales),
            },
        };
        config.validate().map_err(usage)?;
    }
    Ok((config, parameter_box))
}

fn estimator_name(estimator: Estimator) -> &'static str {
    match estimator {
        Estimator::Paper => "paper",
        Estimator::PerStep => "per-step",
        Estimator::ExactKl => "exact-kl",
        _ => "other",
    }
}

fn kernel_json(kernel: &KernelChoice) -> Value {
    match kernel {
        KernelChoice::Behavior { alpha, estimator } => json!({
            "name": "behavior",
            "alpha": alpha,
            "fit_alpha": alpha.is_none(),
            "initial_alpha": alpha.unwrap_or(DEFAULT_ALPHA),
            "estimator": estimator_name(*estimator),
        }),
        KernelChoice::SquaredExponential { rho } => json!({
            "name": "se",
            "rho": rho,
            "fit_rho": rho.is_none(),
            "initial_rho": DEFAULT_SCALE,
        }),
        KernelChoice::Matern { length_scales } => json!({
            "name": "matern",
            "length_scales": length_scales,
            "fit_length_scales": length_scales.is_none(),
            "initial_length_scale": DEFAULT_SCALE,
        }),
    }
}

fn config_json(config: &SearchConfig, parameter_box: &[(f64, f64)]) -> Value {
    json!({
        "bbk_version": env!("CARGO_PKG_VERSION"),
        "env": config.domain,
        "kernel": kernel_json(&config.kernel),
        "episodes": config.episodes,
        "episodes_per_theta": config.episodes_per_theta,
        "evaluations": config.evaluations(),
        "seed": config.seed,
        "episode_seeds": "bbk_envs::search::episode_seed(seed, episode index from 0)",
        "action_mode": "deterministic",
        "initial_points": config.initial_points,
        "acquisition": "log expected improvement, xi = 0",
        "gp_hyperparameters": "signal and noise variances refitted by marginal likelihood before every model-based ask",
        "max_relative_jitter": config.max_jitter,
        "direct": {
            "variant": format!("{:?}", config.direct_variant),
            "budget": config.direct_budget,
        },
        "parameter_box": parameter_box.iter().map(|&(lo, hi)| [lo, hi]).collect::<Vec<_>>(),
    })
}

fn summary_json(config: &SearchConfig, summary: &SearchSummary, threshold: f64) -> Value {
    json!({
        "env": config.domain,
        "kernel": config.kernel.name(),
        "seed": config.seed,
        "episodes": summary.episodes,
        "best_return": summary.best_return,
        "best_episode": summary.best_episode,
        "best_theta": summary.best_theta,
        "steps_to_goal": summary.steps_to_goal,
        "solved_threshold": threshold,
        "solved": summary.best_return >= threshold,
        "gram_repairs": gram_repairs_json(&summary.gram_repairs),
        // null, not 0, for the vector kernels: they estimate nothing that could be clipped.
        "clipped_divergences": summary.clipped_divergences.map(|c| c.clipped),
        "divergence_pairs": summary.clipped_divergences.map(|c| c.pairs),
    })
}

fn gram_repairs_json(repairs: &RepairStats) -> Value {
    json!({
        "factorisations": repairs.factorisations,
        "jitter": repairs.jitter,
        "eigenvalue_clip": repairs.eigenvalue_clip,
        "fast_appends": repairs.fast_appends,
        "refactoring_appends": repairs.refactoring_appends,
    })
}

fn print_summary(config: &SearchConfig, summary: &SearchSummary, threshold: f64) {
    let kernel = match &config.kernel {
        KernelChoice::Behavior { alpha, estimator } => format!(
            "behavior (α {}, {} estimator)",
            alpha.map_or("fitted".to_string(), |a| format!("= {a} fixed")),
            estimator_name(*estimator)
        ),
        KernelChoice::SquaredExponential { rho } => format!(
            "se (ρ {})",
            rho.as_ref()
                .map_or("fitted".to_string(), |r| format!("= {} fixed", r[0]))
        ),
        KernelChoice::Matern { length_scales } => format!(
            "matern (length-scale {})",
            length_scales
                .as_ref()
                .map_or("fitted".to_string(), |r| format!("= {} fixed", r[0]))
        ),
    };
    println!("env            {}", config.domain);
    println!("kernel         {kernel}");
    println!(
        "episodes       {} ({} per policy), seed {}",
        summary.episodes, config.episodes_per_theta, config.seed
    );
    println!(
        "best return    {:.4} at episode {} ({} the solved threshold {threshold})",
        summary.best_return,
        summary.best_episode,
        if summary.best_return >= threshold {
            "reaches"
        } else {
            "below"
        }
    );
    if bbk_envs::registry::spec(&config.domain).is_ok_and(|s| s.goal) {
        match summary.steps_to_goal {
            Some(steps) => println!("steps to goal  {steps}"),
            None => println!("steps to goal  goal not reached"),
        }
    }
    println!("best θ         {:?}", summary.best_theta);
    let repairs = summary.gram_repairs;
    if repairs.repaired() > 0 {
        println!(
            "gram repairs   {} of {} factorisations ({} jitter, {} eigenvalue clipping)",
            repairs.repaired(),
            repairs.factorisations,
            repairs.jitter,
            repairs.eigenvalue_clip
        );
    }
    if let Some(c) = summary.clipped_divergences.filter(|c| c.clipped > 0) {
        println!(
            "clipped        {} of {} divergence estimates (negative, set to 0)",
            c.clipped, c.pairs
        );
    }
    println!(
        "time           {:.2} s ({:.3} s per episode)",
        summary.seconds,
        summary.seconds / summary.episodes.max(1) as f64
    );
}
