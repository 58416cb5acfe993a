//! bbk-cli: the command-line front end of bbk.
//!
//! Results go to stdout (as text, or as JSON with `--json`); diagnostics and the progress bar go to
//! stderr. Bad input exits with code 2 and a one-line message that names the problem.

mod cli;
mod commands;
mod lock;
mod output;
mod paired;
mod plot;
mod progress;
mod stats;

use std::process::ExitCode;

use clap::Parser;

use crate::cli::{Cli, Command};

/// Input the user got wrong: reported with exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("bbk-cli: {error:#}");
            ExitCode::from(exit_code(&error))
        }
    }
}

/// 2 for input the user got wrong, 3 for an experiment waiting for the runs of its external methods,
/// 1 for failures.
fn exit_code(error: &anyhow::Error) -> u8 {
    if error
        .chain()
        .any(|e| e.is::<commands::experiment::ExternalRunsMissing>())
    {
        return commands::experiment::EXIT_EXTERNAL_MISSING;
    }
    // A numerical failure (a covariance that cannot be factorised) is not the user's mistake.
    let usage = error.chain().any(|e| {
        e.is::<UsageError>()
            || e.downcast_ref::<bbk_core::Error>()
                .is_some_and(bbk_core::Error::is_input_error)
    });
    if usage { 2 } else { 1 }
}

/// Runs a parsed command line.
fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Run(args) => commands::run::run_search_command(&args),
        Command::Experiment(args) => commands::experiment::run_experiment(&args),
        Command::Direct(args) => commands::direct::run_direct(&args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn unknown_function_is_a_usage_error_listing_the_known_ones() {
        let cli =
            Cli::try_parse_from(["bbk-cli", "direct", "--function", "rosenbrock"]).expect("parses");
        let error = run(cli).expect_err("unknown function");
        assert!(error.chain().any(|e| e.is::<UsageError>()));
        assert!(error.to_string().contains("shubert"));
    }

    #[test]
    fn zero_budget_is_a_typed_core_error() {
        let cli = Cli::try_parse_from([
            "bbk-cli",
            "direct",
            "--function",
            "branin",
            "--max-evaluations",
            "0",
        ])
        .expect("parses");
        let error = run(cli).expect_err("zero budget");
        assert!(error.chain().any(|e| e.is::<bbk_core::Error>()));
    }

    fn run_error(args: &[&str]) -> anyhow::Error {
        let mut argv = vec!["bbk-cli", "run", "--quiet"];
        argv.extend_from_slice(args);
        let cli = Cli::try_parse_from(argv).expect("parses");
        run(cli).expect_err("bad input")
    }

    #[test]
    fn bad_run_input_is_a_usage_error() {
        for args in [
            &["--env", "pendulum", "--kernel", "behavior"][..],
            &["--env", "acrobot", "--kernel", "behavior", "--alpha", "0"],
            &["--env", "acrobot", "--kernel", "behavior", "--alpha", "-1"],
            &[
                "--env",
                "acrobot",
                "--kernel",
                "behavior",
                "--episodes",
                "0",
            ],
            &["--env", "acrobot", "--kernel", "se", "--rho", "-2"],
            &["--env", "acrobot", "--kernel", "se", "--alpha", "2"],
            &["--env", "acrobot", "--kernel", "behavior", "--fit-rho"],
        ] {
            let error = run_error(args);
            assert_eq!(exit_code(&error), 2, "{args:?}: {error:#}");
        }
        let error = run_error(&["--env", "pendulum", "--kernel", "behavior"]);
        assert!(error.to_string().contains("mountain-car"), "{error}");
    }

    #[test]
    fn conflicting_flags_are_refused_by_the_parser() {
        let parse = |args: &[&str]| {
            let mut argv = vec!["bbk-cli", "run", "--env", "acrobot", "--kernel", "behavior"];
            argv.extend_from_slice(args);
            Cli::try_parse_from(argv).map(|_| ())
        };
        assert!(parse(&[]).is_ok());
        // --alpha is the start of the fit with --fit-alpha.
        assert!(parse(&["--alpha", "2", "--fit-alpha"]).is_ok());
        assert!(parse(&["--force"]).is_err()); // --force needs --out
        assert!(parse(&["--resume"]).is_err()); // so does --resume
        assert!(parse(&["--out", "x", "--resume", "--force"]).is_err());
        // The kernel defaults to the behaviour kernel and takes the documented aliases.
        let kernel = |argv: &[&str]| match Cli::try_parse_from(argv).expect("parses").command {
            Command::Run(args) => args.kernel,
            _ => unreachable!("a run"),
        };
        use bbk_core::session::KernelKind;
        assert_eq!(
            kernel(&["bbk-cli", "run", "--env", "acrobot"]),
            KernelKind::Behavior
        );
        for (alias, kind) in [
            ("behaviour", KernelKind::Behavior),
            ("rbf", KernelKind::Se),
            ("matern52", KernelKind::Matern),
        ] {
            assert_eq!(
                kernel(&["bbk-cli", "run", "--env", "acrobot", "--kernel", alias]),
                kind
            );
        }
        let unknown_kernel =
            Cli::try_parse_from(["bbk-cli", "run", "--env", "acrobot", "--kernel", "linear"]);
        let error = unknown_kernel.expect_err("unknown kernel").to_string();
        assert!(
            error.contains("behavior") && error.contains("matern"),
            "{error}"
        );
    }
}
