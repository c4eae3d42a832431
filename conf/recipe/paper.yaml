# @package _global_
# The default: the paper's setting (no project recipe): the observation of docs/model.md §10, the
# paper's reward as the only learning signal, the preset's budget; the env step never runs the
# planner. python train.py algo=zdrl env=s_curve
