#!/usr/bin/env bash
# Run every benchmark and keep its output in bench/results/ (the README's tables come from these
# files). Usage: bash bench/run_all.sh [quick|milp|milp-cuts|planner|planner-suite|demos|all]   (default: all; long: about 2 h on 2 cores)
# Each MILP solve is single-threaded (PuLP's SCIP_PY); MILP_LANES=2 (default) runs two solves side by
# side, one per core; MILP_LANES=1 runs them one after another (leaves a core free, takes twice as long).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
out=bench/results
mkdir -p "$out"
what=${1:-all}
machine() { echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%Y-%m-%dT%H:%MZ)"; }

if [[ $what == quick || $what == all ]]; then
  { machine; $PY bench/bench_itm.py; } | tee "$out/itm.md"
  { machine; $PY bench/bench_link.py; } | tee "$out/link.md"
  { machine; $PY bench/bench_env.py --steps 4000 --repeats 3 --no-profile; } | tee "$out/env.md"
  { machine; $PY bench/bench_lp_bound.py; echo; $PY bench/bench_lp_bound.py -N 50; } 2>&1 | grep -v -e "^Running HiGHS" -e "^Includes" | tee "$out/lp_bound.md"
  { machine; $PY bench/bench_tin.py; } | tee "$out/tin.md"
fi

milp() {  # name, then bench_milp.py arguments
  local name=$1; shift
  # A solve without a plan (e.g. no solution at the time limit) exits non-zero: record it, go on.
  { machine; $PY bench/bench_milp.py --factory bench.paper_instance:paper_instance --json "$out/milp_$name.json" "$@" \
      || echo "exit status $?"; } > "$out/milp_$name.txt" 2>&1
  tail -n 8 "$out/milp_$name.txt"
}
j_chain_of() {  # J_chain of a finished run (for the bound (46))
  $PY -c "import json,sys; print(json.load(open(sys.argv[1]))['solve']['cost_terms']['chain'])" "$out/milp_$1.json"
}
if [[ $what == milp || $what == all ]]; then
  LIMIT=${MILP_LIMIT:-600}
  # Tables II/III setting: N = 100, dt = 3 s, R = 3500 everywhere; vary one factor at a time
  # against the best configuration.
  # These rows are the model without the travel cuts (baselines/milp/travel.py, measured before
  # the cuts existed); milp-cuts below adds the rows with them.
  common=(-N 100 -R 3500 --time-limit "$LIMIT" --travel-cuts off)
  lane1() {
    milp best   "${common[@]}" --solver SCIP  --formulation compact
    milp highs  "${common[@]}" --solver HIGHS --formulation compact
    milp alg1   "${common[@]}" --solver SCIP  --formulation compact --preprocess-comm
    # Table IV: R = 3400 with the bound (46) from the R = 3500 solution, J_chain <= J_prev + 60 eps
    jc=$(j_chain_of best)
    for eps in 1 3; do
      milp "bound_eps$eps" -N 100 -R 3400 --time-limit "$LIMIT" --solver SCIP --formulation compact \
        --travel-cuts off --j-chain-max "$($PY -c "print($jc + 60 * $eps)")"
    done
  }
  lane2() {
    milp paper  "${common[@]}" --solver SCIP  --formulation paper
    milp cbc    "${common[@]}" --solver CBC   --formulation compact
    milp alg2   "${common[@]}" --solver SCIP  --formulation compact --preprocess-tin
    milp nowarm "${common[@]}" --solver SCIP  --formulation compact --no-warm-start
    milp nobound -N 100 -R 3400 --time-limit "$LIMIT" --solver SCIP --formulation compact --travel-cuts off
  }
  if [[ ${MILP_LANES:-2} == 1 ]]; then
    lane1; lane2
  else
    lane1 & lane2 & wait
  fi
fi
if [[ $what == milp-cuts || $what == all ]]; then
  LIMIT=${MILP_LIMIT:-600}
  # The same setting with the travel cuts (compact's default since they exist); the factors again.
  cuts=(-N 100 --time-limit "$LIMIT" --formulation compact --travel-cuts on)
  cuts_lane1() {
    milp cuts_best  -R 3500 "${cuts[@]}" --solver SCIP
    milp cuts_nobound -R 3400 "${cuts[@]}" --solver SCIP
    jc=$(j_chain_of cuts_best)
    milp cuts_bound_eps1 -R 3400 "${cuts[@]}" --solver SCIP --j-chain-max "$($PY -c "print($jc + 60)")"
    milp cuts_alg1 -R 3500 "${cuts[@]}" --solver SCIP --preprocess-comm
    milp cuts_nowarm -R 3500 "${cuts[@]}" --solver SCIP --no-warm-start
  }
  cuts_lane2() {
    milp cuts_highs -R 3500 "${cuts[@]}" --solver HIGHS
    milp cuts_alg2 -R 3500 "${cuts[@]}" --solver SCIP --preprocess-tin
    milp cuts_cbc -R 3500 "${cuts[@]}" --solver CBC
    # a shorter case: N = 50, 120 s, with and without the cuts
    for tc in on off; do
      milp "n50_cuts_$tc" -N 50 -R 3500 --time-limit 120 --formulation compact --solver SCIP --travel-cuts "$tc"
    done
  }
  if [[ ${MILP_LANES:-2} == 1 ]]; then
    cuts_lane1; cuts_lane2
  else
    cuts_lane1 & cuts_lane2 & wait
  fi
fi
if [[ $what == planner || $what == all ]]; then
  { machine; $PY bench/bench_planner.py --json "$out/planner.json"; } | tee "$out/planner.md"
fi
if [[ $what == demos || $what == all ]]; then
  # seconds per label of the receding-horizon expert on the two short scenarios of configs/demos_tiny.yaml (N = 8)
  $PY bench/bench_expert_labels.py --json "$out/expert_labels.json" 2>/dev/null | grep -v -e "^Running HiGHS" -e "^Includes" \
    | tee "$out/expert_labels.md"
fi
if [[ $what == planner-suite ]]; then  # not part of "all": 34 plans of up to a 300 s budget each, up to about 2 h on 2 lanes
  $PY bench/bench_planner_suite.py --lanes "${SUITE_LANES:-2}" --out "$out/planner_suite"
fi
