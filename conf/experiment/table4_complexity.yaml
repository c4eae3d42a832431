# @package _global_
# Table IV: time per iteration, iterations to converge (docs/experiments.md rule: experiment.converge_*),
# total time to converge; S-curve, the six methods, five seeds (the same runs as Fig. 12).
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: table4_complexity
sweep_mode: retrain
train:
  threads: 1
hydra:
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: zdrl,vdn,qmix,qtran,idqn,mappo
      seed: 0,1,2,3,4
