#!/usr/bin/env bash
# The `quick` reproduction of REPRODUCTION.md: every experiment of conf/experiment/ as its own
# multirun (joblib, two one-thread jobs), one after another, each figure drawn into docs/figures/
# as soon as its experiment finishes. Resumable: a finished experiment (runs/repro/NAME/DONE) is
# skipped; a killed one is rerun into the same folder, where every job continues from its own
# checkpoint (auto_resume).
#
#   bash scripts/reproduce_quick.sh                 # all, in the order below
#   bash scripts/reproduce_quick.sh fig05_speed     # some
#
# Wall time per experiment goes to docs/figures/wall_times.csv.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${REPRO_ROOT:-runs/repro}
OUT=${REPRO_OUT:-docs/figures}
JOBS=${REPRO_JOBS:-2}
ALL=(fig12_learning_curves fig05_speed fig06_distance fig07_snr fig08_duration fig11_flight_energy
     fig10_channel fig04_trajectories fig09_quantiles)
NAMES=("${@:-${ALL[@]}}")
# Extra overrides per experiment, e.g. REPRO_EXTRA_fig09_quantiles="env=s_curve" halves Fig. 9
# (the lever if the whole set does not fit in about two hours: cut trainings, never seeds).
mkdir -p "$ROOT" "$OUT"
[ -f "$OUT/wall_times.csv" ] || echo "experiment,trainings,wall_s,load_avg_end" > "$OUT/wall_times.csv"
for name in "${NAMES[@]}"; do
  dir="$ROOT/$name"
  if [ -f "$dir/DONE" ]; then echo "$name: done already ($dir)"; continue; fi
  start=$(date +%s)
  # shellcheck disable=SC2086
  python train.py -m +experiment="$name" preset=quick $(printenv "REPRO_EXTRA_$name" || true) hydra/launcher=joblib \
      hydra.launcher.n_jobs="$JOBS" hydra.sweep.dir="$dir" > "$ROOT/$name.log" 2>&1
  wall=$(( $(date +%s) - start ))
  n=$(find "$dir" -name results.json | wc -l)
  echo "$name,$n,$wall,$(cut -d' ' -f1 /proc/loadavg)" >> "$OUT/wall_times.csv"
  python -m uavtrack_rl.figures "$name" "$dir" --out "$OUT"
  if [ "$name" = fig12_learning_curves ]; then
    python -m uavtrack_rl.figures table4_complexity "$dir" --out "$OUT"
  fi
  touch "$dir/DONE"
  echo "$name: $n trainings, $wall s"
done
