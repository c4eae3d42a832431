#!/usr/bin/env bash
# Budget scaling at the paper's data regime: ZD-RL (the paper's fraction grid) and VDN trained for
# 320, 3,200 and 32,000 iterations (preset=paper with fewer frames: the buffer fills for 31
# batches, then 16 updates per 16-frame batch), five seeds each, one-thread runs REPRO_JOBS at a
# time; the 200,064-iteration point is scripts/reproduce_paper_budget.sh's. Then every final
# policy, random, pursuit, the planner and the best fixed move are evaluated on 8,192 fresh
# scenarios (benchmarks/large_eval.py) into docs/figures/paper_budget/scaling_ITERATIONS.json.
# Resumable: a finished run (DONE, or its final policy in the JSON) is skipped, and so is an
# evaluation that holds every finished run; after each seed's pair its runs are evaluated and
# merged into the JSON (large_eval.py --merge), so a study can go on later, on another machine,
# with the seeds still missing (REPRO_SEEDS).
#
#   bash scripts/budget_scaling.sh                      # 320 3200 32000
#   REPRO_BUDGETS="320 3200" bash scripts/budget_scaling.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/scaling}
OUT=${REPRO_OUT:-docs/figures/paper_budget}
JOBS=${REPRO_JOBS:-1}
BUDGETS=${REPRO_BUDGETS:-320 3200 32000}
SEEDS=${REPRO_SEEDS:-0 1 2 3 4}
LOCK=${REPRO_LOCK:-runs/paper_budget/.evaluate.lock}  # reproduce_paper_budget.sh's
mkdir -p "$ROOT" "$OUT" "$(dirname "$LOCK")"
. scripts/scaling_json.sh  # evaluated
train_one() {
  iterations=$1 algo=$2 seed=$3
  dir="$ROOT/it$iterations/${algo}_s$seed"
  [ -f "$dir/DONE" ] && return 0
  evaluated "$OUT/scaling_$iterations.json" "$dir/" && return 0
  frames=$(( 16 * (31 + iterations / 16) ))
  python train.py "algo=$algo" env=s_curve recipe=paper preset=paper train.total_frames="$frames" seed="$seed" \
      train.threads=1 train.progress=false hydra.run.dir="$dir" > "$dir.log" 2>&1 && touch "$dir/DONE"
}
export -f evaluated train_one
export ROOT OUT
for iterations in $BUDGETS; do
  mkdir -p "$ROOT/it$iterations"
  json="$OUT/scaling_$iterations.json"
  for seed in $SEEDS; do  # each seed's pair, then its evaluation merged into the budget's JSON
    for algo in zdrl vdn; do echo "$iterations $algo $seed"; done | xargs -P "$JOBS" -L 1 bash -c 'train_one "$@"' _
    runs=$(ls -d "$ROOT/it$iterations"/*_s*/DONE 2>/dev/null | xargs -r -n 1 dirname | sed 's|$|/|' || true)
    [ -n "$runs" ] || continue
    if evaluated "$json" $runs; then
      continue  # evaluated already, with every finished run
    fi
    merge=(); [ -f "$json" ] && merge=(--merge "$json")
    (flock 9  # one writer at a time: scripts/reproduce_paper_budget.sh merges into scaling_32000.json too
     python benchmarks/large_eval.py $runs --episodes 8192 --threads "$JOBS" "${merge[@]}" \
         > "$ROOT/it$iterations/large_eval.log" 2>&1
     tail -n 1 "$ROOT/it$iterations/large_eval.log" > "$json.tmp" && mv "$json.tmp" "$json"
    ) 9> "$LOCK"
    echo "$iterations iterations: $(grep ' x pursuit' "$ROOT/it$iterations/large_eval.log" | tr '\n' ';')"
  done
done
