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
# The queue: per seed, ZD-RL with the paper's fraction grid (tau_i = i/N), ZD-RL with the midpoint
# grid, VDN. Each run's log is runs/paper_budget/NAME/seedK.log.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/paper_budget}
JOBS=${REPRO_JOBS:-2}
SEEDS=${REPRO_SEEDS:-0 1 2 3 4}
mkdir -p "$ROOT"
queue() {
  for seed in $SEEDS; do
    echo "zdrl $seed algo=zdrl algo.tau_grid=paper"
    echo "vdn $seed algo=vdn"
    echo "zdrl_midpoint $seed algo=zdrl algo.tau_grid=midpoint"
  done
}
run_one() {
  name=$1 seed=$2; shift 2
  dir="$ROOT/$name/seed$seed"
  if [ -f "$dir/DONE" ]; then echo "$name seed $seed: done already"; return 0; fi
  mkdir -p "$dir"
  python train.py "$@" env=s_curve recipe=paper preset=paper seed="$seed" train.threads=1 \
      train.progress=false hydra.run.dir="$dir" >> "$ROOT/$name/seed$seed.log" 2>&1 \
    && touch "$dir/DONE" && echo "$name seed $seed: $(tail -n 1 "$ROOT/$name/seed$seed.log")"
}
export -f run_one
export ROOT
queue | xargs -P "$JOBS" -L 1 bash -c 'run_one "$@"' _
