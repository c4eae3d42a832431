#!/usr/bin/env bash
# ZD-RL and VDN at the paper's budget (preset=paper: 200,064 iterations, one new transition per
# update, buffer 2,000), one-thread single-seed trainings, REPRO_JOBS of them at a time (default 2).
# Resumable: every run lives in runs/paper_budget/NAME/seedK and continues from its own checkpoint
# (auto_resume); a finished run (DONE beside its results.json, or its final policy in OUT's scaling
# JSON, where a run whose folder is gone is known to have finished) is skipped. To go on later or on
# another machine, `--park` copies every unfinished run's checkpoint, gzipped (the buffer's action
# masks are constant: 7.7 MB -> 3.7 MB for ZD-RL), and ZD-RL's long_run.csv into
# checkpoints/paper_budget/NAME/seedK/, which is committed, and drops those of finished runs; a run
# without a checkpoint of its own starts from its parked one.
#
#   bash scripts/reproduce_paper_budget.sh            # every run, in the queue's order
#   REPRO_SEEDS="0 1" bash scripts/reproduce_paper_budget.sh
#   bash scripts/reproduce_paper_budget.sh --park     # before the machine goes away
#   bash scripts/reproduce_paper_budget.sh --others   # QMIX, IDQN, QTRAN, MAPPO at 32,000 iterations
#
# The queue: per seed, ZD-RL with the paper's fraction grid (tau_i = i/N) and VDN; then, per seed,
# ZD-RL with the midpoint grid. Each run's log is runs/paper_budget/NAME/seedK.log; the ZD-RL runs go through
# benchmarks/zdrl_long_run.py, which also writes the loss and the quantile atoms' range every 5,000
# iterations to the run's long_run.csv. A finished run's final policy is then evaluated on the budget
# scaling study's 8,192 scenarios and merged into OUT/scaling_200064.json (benchmarks/large_eval.py).
#
# `--others`: the other four methods of Fig. 12, five seeds each in one process (train.num_seeds=5,
# seeds 0-4 into runs/paper_budget/NAME/seedK), at the budget scaling study's 32,000 iterations, so
# that ZD-RL and VDN's scaling runs (scripts/budget_scaling.sh) are their comparison at an equal
# budget: the off-policy ones under preset=paper with 32,496 frames (31 batches fill the buffer, then
# 2,000 batches of 16 updates); MAPPO, on-policy, with the quick preset's batch shape (256 scenarios x
# 10 slots, 4 epochs x 4 minibatches = 16 updates per batch) for 2,000 batches. All evaluate every
# 8,000 iterations on 256 scenarios, as the scaling runs do. Resumable (auto_resume from the seeds'
# checkpoints); each finished seed gets DONE and its final policy is evaluated on the 8,192 scenarios
# into OUT/scaling_32000.json.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/paper_budget}
JOBS=${REPRO_JOBS:-2}
SEEDS=${REPRO_SEEDS:-0 1 2 3 4}
PARKED=${REPRO_PARKED:-checkpoints/paper_budget}
OUT=${REPRO_OUT:-docs/figures/paper_budget}
mkdir -p "$ROOT"
. scripts/scaling_json.sh  # evaluated, merge_eval
if [ "${1:-}" = --park ]; then
  for dir in "$ROOT"/*/seed*/; do
    dir=${dir%/}; rel=${dir#"$ROOT"/}
    if [ -f "$dir/DONE" ]; then rm -rf "${PARKED:?}/$rel"; continue; fi
    [ -f "$dir/checkpoint.pt" ] || continue
    mkdir -p "$PARKED/$rel"
    gzip -c "$dir/checkpoint.pt" > "$PARKED/$rel/checkpoint.pt.gz"
    [ -f "$dir/long_run.csv" ] && cp "$dir/long_run.csv" "$PARKED/$rel/"
    echo "parked $rel"
  done
  exit 0
fi
queue() {  # the paper's pair for every seed first, then the midpoint-grid variant
  for seed in $SEEDS; do
    echo "zdrl $seed paper"
    echo "vdn $seed"
  done
  for seed in $SEEDS; do echo "zdrl_midpoint $seed midpoint"; done
}
unpark() {  # NAME/seedK: a run without a checkpoint of its own starts from its parked one
  dir="$ROOT/$1" parked="$PARKED/$1"
  mkdir -p "$dir"
  if [ ! -f "$dir/checkpoint.pt" ] && [ -f "$parked/checkpoint.pt.gz" ]; then
    gunzip -c "$parked/checkpoint.pt.gz" > "$dir/checkpoint.pt"
    if [ -f "$parked/long_run.csv" ]; then cp "$parked/long_run.csv" "$dir/"; fi
  fi
}
run_one() {
  name=$1 seed=$2; shift 2
  dir="$ROOT/$name/seed$seed"
  if evaluated "$OUT/scaling_200064.json" "$dir"; then echo "$name seed $seed: done and evaluated already"; return 0; fi
  if [ -f "$dir/DONE" ]; then echo "$name seed $seed: done already"; evaluate "$dir"; return 0; fi
  unpark "$name/seed$seed"
  if [ "$#" -gt 0 ]; then  # ZD-RL with the fraction grid $1
    resume=""; [ -f "$dir/checkpoint.pt" ] && resume=--resume
    cmd=(python benchmarks/zdrl_long_run.py --grid "$1" --seed "$seed" --out "$dir" $resume)
  else
    cmd=(python train.py "algo=$name" env=s_curve recipe=paper preset=paper seed="$seed" train.threads=1
         train.progress=false hydra.run.dir="$dir")
  fi
  "${cmd[@]}" >> "$ROOT/$name/seed$seed.log" 2>&1 \
    && touch "$dir/DONE" && echo "$name seed $seed: $(tail -n 1 "$ROOT/$name/seed$seed.log")"
  evaluate "$dir"
}
evaluate() {  # a finished run's final policy on the scaling study's 8,192 scenarios, merged into its JSON
  json=${OUT_JSON:-$OUT/scaling_200064.json}
  [ -f "$1/DONE" ] || return 0
  evaluated "$json" "$1" && return 0
  merge_eval "$json" "$1" "$ROOT/.evaluate.lock"
}
others() {
  for name in qmix idqn qtran mappo; do
    job="$ROOT/$name"
    if [ -f "$job/seed4/DONE" ] || evaluated "$OUT/scaling_32000.json" "$job"/seed{0..4}; then
      echo "$name: done already"
    else
      for seed in 0 1 2 3 4; do unpark "$name/seed$seed"; done
      if [ "$name" = mappo ]; then
        shape=(preset=quick train.total_frames=5120000 train.eval_every_batches=500 train.eval_episodes=256)
      else
        shape=(preset=paper train.total_frames=32496)
      fi
      python train.py "algo=$name" env=s_curve recipe=paper "${shape[@]}" train.num_seeds=5 seed=0 train.threads=1 \
          train.checkpoint_every_batches=125 train.progress=false hydra.run.dir="$job" >> "$job.log" 2>&1 \
        && for seed in 0 1 2 3 4; do touch "$job/seed$seed/DONE"; done \
        && echo "$name: $(tail -n 1 "$job.log")"
    fi
    # evaluated once finished, also on a later start if the machine went away before that
    for seed in 0 1 2 3 4; do OUT_JSON=$OUT/scaling_32000.json evaluate "$job/seed$seed"; done
  done
}
if [ "${1:-}" = --others ]; then others; exit 0; fi
export -f evaluated merge_eval unpark run_one evaluate
export ROOT PARKED OUT
queue | xargs -P "$JOBS" -L 1 bash -c 'run_one "$@"' _
