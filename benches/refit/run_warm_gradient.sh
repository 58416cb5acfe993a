#!/bin/bash
# Paired runs of the refit default (A) against the warm gradient schedule (F), after warm refits began
# to start from the last fit's curvature (docs/gp.md, "The refit default again"). Resumable: a finished
# run (its summary.json exists) is skipped; runs go seed by seed, so an interrupted study is still
# paired, and two run at a time. From the repository root:
#   cargo build --release -p bbk-cli && benches/refit/run_warm_gradient.sh OUT_DIR [SEEDS] \
#     && python3 benches/refit/analyse.py OUT_DIR/runs
# SEEDS defaults to 0–9. The behaviour kernel at its default (α = 1 fixed, the paper's estimator), SE
# with --fit-rho; 50 episodes on cart-pole and 100 on the others, as run.sh.
set -u
BIN=$(pwd)/target/release/bbk-cli
SEEDS=${2:-"0 1 2 3 4 5 6 7 8 9"}
mkdir -p "$1" && cd "$1"
for seed in $SEEDS; do
for env in cartpole mountain-car acrobot arm; do
  eps=100; [ $env = cartpole ] && eps=50
  for variant in "behavior:A:every=1" "behavior:F:fresh-every=10,method=gradient" \
      "se:A:every=1" "se:F:fresh-every=10,method=gradient"; do
    IFS=: read kernel name refit <<< "$variant"
    extra=""; [ $kernel = se ] && extra="--fit-rho"
    out=runs/$env.$kernel.$name.$seed
    [ -f $out/summary.json ] && continue
    echo "$BIN run --env $env --kernel $kernel $extra --episodes $eps --seed $seed --refit $refit --out $out --force --quiet"
  done
done
done | xargs -P 2 -I{} bash -c 'RAYON_NUM_THREADS=1 {} > /dev/null 2>> errors.log || echo "failed: {}" >> errors.log'
echo done >> errors.log
