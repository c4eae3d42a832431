# @package _global_
# The paper's literal setting (no recipe): the observation of SPEC 10, the paper's reward as the
# only learning signal, the preset's update schedule. python train.py algo=zdrl env=s_curve recipe=paper
