# Scripted reference (no training), docs/methods.md §5 [D]: one-step CRLB-greedy model-predictive control.
# Each slot the UAVs in turn pick the move minimising the CRLB at the BS's last estimate plus the
# reward's violation penalty (coordinate descent), the active UAV at full power.
name: planner
oracle: false   # true: the true next target position instead of the estimate (analysis only)
passes: 2       # [D] coordinate-descent sweeps over the UAVs per slot
