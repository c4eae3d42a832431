# @package _global_
# Fig. 6: mean error vs the start distance d (every controlled UAV at exactly d from the target),
# S-curve, ZD-RL, VDN, IDQN; the figure overlays Lemma 2's 1.5 (d + d) sqrt(k) and the CRLB of the
# flown geometry. evaluate: trained at the nominal d = 500 m [D], evaluated at every d.
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
env:
  init:
    mode: distance
    distance_m: 500.0
experiment:
  name: fig06_distance
  swept_key: env.init.distance_m
  values: [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0, 900.0, 1000.0]
  nominal: 500.0        # [D] the middle of the sweep
  evaluable: true
train:
  threads: 1            # [D] experiments run as a pool of parallel one-thread jobs
  eval_every_batches: 1000000  # [D] evaluate at the start and the end only: the figure reads the final policy
hydra:
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      algo: zdrl,vdn,idqn
      seed: 0,1,2
      env.init.distance_m: ${uavtrack_sweep:${sweep_mode},${experiment.values},${experiment.nominal}}
