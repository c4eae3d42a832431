# @package _global_
# Fig. 12: sum of rewards vs iterations on the S-curve, the six methods, five seeds.
# Table IV is drawn from the same runs (python -m uavtrack_rl.figures table4_complexity DIR).
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig12_learning_curves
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
