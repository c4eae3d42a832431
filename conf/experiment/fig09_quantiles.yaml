# @package _global_
# Fig. 9: ZD-RL's mean error vs its number of quantiles N, S-curve and C-curve, with the tau-grid
# ablation (paper i/N vs midpoint). N sizes the network: retrain only.
defaults:
  - override /algo: zdrl
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig09_quantiles
sweep_mode: retrain
train:
  threads: 1            # [D] experiments run as a pool of parallel one-thread jobs
  eval_every_batches: 1000000  # [D] evaluate at the start and the end only: the figure reads the final policy
hydra:
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      env: s_curve,c_curve
      algo.n_quantiles: 2,4,6,8,10
      algo.tau_grid: paper,midpoint
      seed: 0,1,2
