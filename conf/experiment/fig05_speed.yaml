# @package _global_
# Fig. 5: mean positioning error vs target speed on the S-curve, ZD-RL, VDN, IDQN.
# sweep_mode=evaluate (quick, smoke): one training per method and seed at 10 m/s, evaluated at every
# speed; sweep_mode=retrain (paper): one training per speed. The target speed changes neither the
# observation nor the action space, so both are valid.
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig05_speed
  swept_key: env.trajectory.speed_mps
  values: [10.0, 13.0, 16.0, 19.0, 22.0, 25.0]
  nominal: 10.0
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
      env.trajectory.speed_mps: ${uavtrack_sweep:${sweep_mode},${experiment.values},${experiment.nominal}}
