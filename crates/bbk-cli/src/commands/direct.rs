//! `bbk-cli direct`: DIRECT on the standard test functions.

use std::process::ExitCode;

use anyhow::{Context, bail};
use bbk_core::direct::{self, DirectOptions, test_functions};

use crate::UsageError;
use crate::cli::DirectArgs;

/// Runs `bbk-cli direct`.
pub fn run_direct(args: &DirectArgs) -> anyhow::Result<ExitCode> {
    let Some(function) = test_functions::by_name(&args.function) else {
        let known: Vec<&str> = test_functions::ALL.iter().map(|f| f.name).collect();
        bail!(UsageError(format!(
            "unknown test function `{}`; known: {}",
            args.function,
            known.join(", ")
        )));
    };
    let variant = args.variant.to_core();
    let mut options = DirectOptions::default()
        .with_variant(variant)
        .with_max_evaluations(args.max_evaluations)?;
    if args.target_tolerance > 0.0 {
        options = options
            .with_target(function.f_min)?
            .with_target_relative_tolerance(args.target_tolerance)?;
    } else if args.target_tolerance.is_nan() || args.target_tolerance < 0.0 {
        bail!(UsageError(format!(
            "--target-tolerance must be ≥ 0, got {}",
            args.target_tolerance
        )));
    } else {
        options = options.without_target();
    }
    let result =
        direct::minimize_scalar(&options, function.bounds, function.f).context("DIRECT failed")?;
    if args.json {
        let json = serde_json::json!({
            "function": function.name,
            "variant": format!("{variant:?}"),
            "x": result.x,
            "fun": result.fun,
            "known_minimum": function.f_min,
            "evaluations": result.evaluations,
            "best_evaluation": result.best_evaluation,
            "iterations": result.iterations,
            "stop": format!("{:?}", result.stop),
        });
        println!("{json}");
    } else {
        println!("function     {} (d = {})", function.name, function.dim());
        println!("variant      {variant:?}");
        println!(
            "best value   {:.10} (known minimum {:.10})",
            result.fun, function.f_min
        );
        println!("at           {:?}", result.x);
        println!(
            "evaluations  {} (best found at evaluation {})",
            result.evaluations,
            result.best_evaluation + 1
        );
        println!("iterations   {}", result.iterations);
        println!("stopped      {:?}", result.stop);
    }
    Ok(ExitCode::SUCCESS)
}
