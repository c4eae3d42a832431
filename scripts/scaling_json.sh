# Sourced by scripts/reproduce_paper_budget.sh and scripts/budget_scaling.sh.
# evaluated JSON RUN...: whether every RUN's final policy is in the scaling JSON
# (benchmarks/large_eval.py's output); then RUN finished, even where its folder is gone with its
# machine. A missing JSON holds nothing.
evaluated() {
  python -c "import json, sys; held = json.load(open(sys.argv[1]))['policies']; sys.exit(any(r not in held for r in sys.argv[2:]))" \
      "$@" 2>/dev/null
}
