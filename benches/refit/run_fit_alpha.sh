#!/bin/bash
# Paired runs of the refit schedules with α fitted (--fit-alpha), the pilot of docs/gp.md ("Choosing the
# refit default"). Resumable: a finished run (its summary.json exists) is skipped. From the repository root:
#   cargo build --release -p bbk-cli && benches/refit/run_fit_alpha.sh OUT_DIR [SEEDS] \
#     && python3 benches/refit/analyse.py OUT_DIR/runs
# SEEDS defaults to "0 1 2"; runs go seed by seed, so that an interrupted study is still paired.
# Candidates: A = the default (every start at every refit), B = fresh-every=5 (simplex), C = fresh-every=5
# with the gradient. VARIANTS="A B" runs a subset (with α fitted by its profile likelihood, C is the same
# search as B: `method` does not apply to a single free kernel hyper-parameter).
set -u
BIN=$(pwd)/target/release/bbk-cli
SEEDS=${2:-"0 1 2"}
VARIANTS=${VARIANTS:-"A B C"}
mkdir -p "$1" && cd "$1"
for seed in $SEEDS; do
for env in cartpole mountain-car acrobot arm; do
  eps=100; [ $env = cartpole ] && eps=50
  for variant in "A:every=1" "B:fresh-every=5" "C:fresh-every=5,method=gradient"; do
    IFS=: read name refit <<< "$variant"
    [[ " $VARIANTS " == *" $name "* ]] || continue
    out=runs/$env.behavior-alpha.$name.$seed
    [ -f $out/summary.json ] && continue
    $BIN run --env $env --kernel behavior --fit-alpha --episodes $eps --seed $seed --refit $refit --out $out --force --quiet > /dev/null 2>> errors.log || echo "failed $out" >> errors.log
  done
done
done
echo done >> errors.log
