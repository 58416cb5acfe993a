#!/usr/bin/env bash
# The development runs of the default's selection (docs/method_selection.md): each candidate on the
# paper's four domains, 30 runs, seed 0, 50 episodes on cart-pole and 100 on the others, one experiment
# per domain and candidate into docs/method_selection/data/<env>-<candidate>/. Resumable: rerun it.
# The candidates that docs/results.md already ran are read from there (benches/method_selection/score.py).
#
# Usage: docs/method_selection/run.sh [CANDIDATE...]   (default: every candidate run here, stages A-D)
#   JOBS=2 (default) runs in parallel; BBK_CLI=PATH runs another binary (a copy, so that a build
#   during the runs cannot change them).
set -euo pipefail
cd "$(dirname "$0")/../.."
[ -z "${BBK_CLI:-}" ] && cargo build --release -p bbk-cli
bbk_cli=${BBK_CLI:-./target/release/bbk-cli}
jobs=${JOBS:-2}
candidates=("$@")
[ ${#candidates[@]} -eq 0 ] && candidates=(
  behavior-exact-kl-fit-alpha behavior-plus-se-ard behavior-times-se-ard
  behavior-exact-kl-median-alpha behavior-per-step-trust-region behavior-per-step-median-alpha
  behavior-per-step-design-6 behavior-per-step-ucb
  behavior-exact-kl-median-alpha-trust-region behavior-exact-kl-median-alpha-design-6
  behavior-exact-kl-median-alpha-ucb
  behavior-rao-blackwell-kl-median-alpha-trust-region)
for candidate in "${candidates[@]}"; do
  for env in cartpole mountain-car acrobot arm; do
    episodes=100
    [ "$env" = cartpole ] && episodes=50
    "$bbk_cli" experiment --env "$env" --methods "$candidate" --runs 30 --episodes "$episodes" \
      --seed 0 --jobs "$jobs" --out "docs/method_selection/data/$env-$candidate" --quiet
  done
done
