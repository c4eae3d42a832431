#!/usr/bin/env bash
# ZD-RL and VDN at the paper's budget (preset=paper: 200,064 iterations, one new transition per
# update, buffer 2,000), one-thread single-seed trainings, REPRO_JOBS of them at a time (default 2).
# Resumable: every run lives in runs/paper_budget/NAME/seedK and continues from its own checkpoint
# (auto_resume); a finished run (results.json beside a checkpoint at the full frame count) is
# skipped. A run continued on another machine: copy its folder's checkpoint.pt into the same place.
#
#   bash scripts/reproduce_paper_budget.sh            # every run, in the queue's order
#   REPRO_SEEDS="0 1" bash scripts/reproduce_paper_budget.sh
#
# The queue: per seed, ZD-RL with the paper's fraction grid (tau_i = i/N), VDN, ZD-RL with the
# midpoint grid. Each run's log is runs/paper_budget/NAME/seedK.log; the ZD-RL runs go through
# benchmarks/zdrl_long_run.py, which also writes the loss and the quantile atoms' range every 5,000
# iterations to the run's long_run.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/paper_budget}
JOBS=${REPRO_JOBS:-2}
SEEDS=${REPRO_SEEDS:-0 1 2 3 4}
mkdir -p "$ROOT"
queue() {
  for seed in $SEEDS; do
    echo "zdrl $seed paper"
    echo "vdn $seed"
    echo "zdrl_midpoint $seed midpoint"
  done
}
run_one() {
  name=$1 seed=$2; shift 2
  dir="$ROOT/$name/seed$seed"
  if [ -f "$dir/DONE" ]; then echo "$name seed $seed: done already"; return 0; fi
  mkdir -p "$dir"
  if [ "$#" -gt 0 ]; then  # ZD-RL with the fraction grid $1
    resume=""; [ -f "$dir/checkpoint.pt" ] && resume=--resume
    cmd=(python benchmarks/zdrl_long_run.py --grid "$1" --seed "$seed" --out "$dir" $resume)
  else
    cmd=(python train.py "algo=$name" env=s_curve recipe=paper preset=paper seed="$seed" train.threads=1
         train.progress=false hydra.run.dir="$dir")
  fi
  "${cmd[@]}" >> "$ROOT/$name/seed$seed.log" 2>&1 \
    && touch "$dir/DONE" && echo "$name seed $seed: $(tail -n 1 "$ROOT/$name/seed$seed.log")"
}
export -f run_one
export ROOT
queue | xargs -P "$JOBS" -L 1 bash -c 'run_one "$@"' _
