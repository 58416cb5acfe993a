#!/bin/bash
# Paired episodes-to-solve runs that chose the refit default (docs/gp.md, "Choosing the refit default").
# Resumable: a finished run (its summary.json exists) is skipped. Usage, from the repository root:
#   cargo build --release -p bbk-cli && benches/refit/run.sh OUT_DIR && python3 benches/refit/analyse.py OUT_DIR/runs
# Candidates: A = the default, B/E = fresh-every=5 (simplex), C = fresh-every=5 with the gradient,
# D = the gradient with every start at every refit. B and A for the behaviour kernel (α fixed, the
# default), all five for SE with fitted precisions (--fit-rho).
set -u
BIN=$(pwd)/target/release/bbk-cli
mkdir -p "$1" && cd "$1"
for seed in 0 1 2 3 4 5 6 7 8 9; do
for env in cartpole mountain-car acrobot arm; do
  eps=100; [ $env = cartpole ] && eps=50
  for variant in "behavior:A:every=1" "behavior:B:fresh-every=5" "se:A:every=1" \
      "se:C:fresh-every=5,method=gradient" "se:D:method=gradient" "se:E:fresh-every=5"; do
    IFS=: read kernel name refit <<< "$variant"
    extra=""; [ $kernel = se ] && extra="--fit-rho"
    out=runs/$env.$kernel.$name.$seed
    [ -f $out/summary.json ] && continue
    $BIN run --env $env --kernel $kernel $extra --episodes $eps --seed $seed --refit $refit --out $out --force --quiet > /dev/null 2>> errors.log || echo "failed $out" >> errors.log
  done
done
done
echo done >> errors.log
