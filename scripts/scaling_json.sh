# Sourced by scripts/reproduce_paper_budget.sh, scripts/budget_scaling.sh and scripts/fig09_runaway.sh.
# evaluated JSON RUN...: whether every RUN's final policy is in the scaling JSON
# (benchmarks/large_eval.py's output); then RUN finished, even where its folder is gone with its
# machine. A missing JSON holds nothing.
evaluated() {
  python -c "import json, sys; held = json.load(open(sys.argv[1]))['policies']; sys.exit(any(r not in held for r in sys.argv[2:]))" \
      "$@" 2>/dev/null
}
# merge_eval JSON RUN LOCK: RUN's final policy on the 8,192 scenarios (one thread, no fixed-move
# selection: the JSON keeps its own) merged into JSON, one writer at a time (flock on LOCK).
merge_eval() {
  (flock 9
   python benchmarks/large_eval.py "$2" --episodes 8192 --threads 1 --selection-episodes 0 --merge "$1" \
     > "$2/large_eval.log" 2>&1 && tail -n 1 "$2/large_eval.log" > "$1.tmp" && mv "$1.tmp" "$1"
  ) 9> "$3"
}
