# @package _global_
# Fig. 10 (a-c): sum of rewards vs iterations in the suburban, urban and dense-urban channels,
# ZD-RL and VDN. Learning curves: retrain only.
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig10_channel
sweep_mode: retrain
train:
  threads: 1
hydra:
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      channel: suburban,urban,dense_urban
      algo: zdrl,vdn
      seed: 0,1,2
