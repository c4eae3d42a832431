#!/usr/bin/env bash
# Fig. 9 where the paper's fraction grid runs away: ZD-RL with N = 2, 4, 6, 8, 10 quantiles and both
# grids (paper i/N, midpoint (2i-1)/2N) in the 7,680-frame batch regime (512 scenarios x 15 slots per
# batch, 128 updates each, batch 512, a 2,000-transition buffer that every batch refills), where the
# paper's grid diverged between 75k and 100k gradient steps at N = 8 (docs/results.md, *ZD-RL at the
# paper's budget*), for 150,016 gradient steps (1,172 batches), s_curve, recipe=paper, seed 1, one
# thread per run. With tau_N = 1 a runaway top atom weighs 1/N in the quantile mean: if it freezes
# the greedy policy, that alone could make the error depend on N (the paper's Fig. 9 claim).
#
# Each run goes through benchmarks/zdrl_long_run.py (loss, gradient norm and atoms every 5,000
# steps into the run's long_run.csv) in runs/fig09_runaway/nN_GRID/seed1; its final policy is then
# evaluated on the scaling study's 8,192 scenarios and merged into OUT/fig09_runaway.json
# (benchmarks/large_eval.py), its long_run.csv copied to OUT/fig09_nN_GRID_long_run.csv.
# Resumable: a run continues from its checkpoint (every 25 batches), a finished one is skipped, and
# several workers may run at once (each takes the runs no other worker holds):
#
#   bash scripts/fig09_runaway.sh      # REPRO_NS="2 10" REPRO_GRIDS=paper for a part
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/fig09_runaway}
OUT=${REPRO_OUT:-docs/figures/paper_budget}
NS=${REPRO_NS:-2 4 6 8 10}
GRIDS=${REPRO_GRIDS:-paper midpoint}
SEED=1
mkdir -p "$ROOT"
. scripts/scaling_json.sh  # evaluated, merge_eval
for grid in $GRIDS; do
  for n in $NS; do
    name=n${n}_$grid dir=$ROOT/n${n}_$grid/seed$SEED
    mkdir -p "$dir"
    exec 8> "$dir.lock"
    flock -n 8 || { echo "$name: another worker has it"; continue; }
    if ! evaluated "$OUT/fig09_runaway.json" "$dir"; then
      if [ ! -f "$dir/DONE" ]; then
        resume=""; [ -f "$dir/checkpoint.pt" ] && resume=--resume
        python benchmarks/zdrl_long_run.py --grid "$grid" --seed "$SEED" --out "$dir" $resume \
            algo.n_quantiles="$n" num_envs=512 train.total_frames=9000960 train.frames_per_batch=7680 \
            train.updates_per_batch=128 train.eval_every_batches=25 train.checkpoint_every_batches=25 \
            train.save_buffer=false >> "$dir.log" 2>&1
        touch "$dir/DONE"
      fi
      cp "$dir/long_run.csv" "$OUT/fig09_${name}_long_run.csv"
      merge_eval "$OUT/fig09_runaway.json" "$dir" "$ROOT/.evaluate.lock"
    fi
    echo "$name: $(tail -n 1 "$dir.log")"
    exec 8>&-
  done
done
