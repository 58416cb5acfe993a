#!/bin/bash
# The paired study that chose the default initial-design size (docs/method.md, §4a): Latin hypercubes
# of 1, 3, 6 and 10 points for the behaviour kernel at its defaults, on the paper's four domains, seeds
# 0–29 (a seed fixes the start states, so sizes are paired seed by seed). Resumable: a finished run
# (its summary.json exists) is skipped; runs go seed by seed, so an interrupted study is still paired;
# two run at a time. From the repository root:
#   cargo build --release -p bbk-cli && benches/initial_design/run.sh OUT_DIR [SEEDS] \
#     && python3 benches/initial_design/analyse.py OUT_DIR/runs
set -u
# A copy of the binary, so that a rebuild during the study cannot change it half-way.
mkdir -p "$1" && cp target/release/bbk-cli "$1/bbk-cli"
BIN=$(cd "$1" && pwd)/bbk-cli
SEEDS=${2:-$(seq 0 29)}
SIZES=${SIZES:-"1 3 6 10"}
mkdir -p "$1" && cd "$1"
for seed in $SEEDS; do
for env in cartpole mountain-car acrobot arm; do
  eps=100; [ $env = cartpole ] && eps=50
  for size in $SIZES; do
    out=runs/$env.behavior.lhs$size.$seed
    [ -f $out/summary.json ] && continue
    echo "$BIN run --env $env --kernel behavior --episodes $eps --seed $seed --initial-design latin-hypercube --initial-points $size --out $out --force --quiet"
  done
done
done | xargs -P 2 -I{} bash -c 'RAYON_NUM_THREADS=1 {} > /dev/null 2>> errors.log || echo "failed: {}" >> errors.log'
echo done >> errors.log
