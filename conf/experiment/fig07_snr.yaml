# @package _global_
# Fig. 7: mean error vs the sensing SNR (noise.model=fixed_snr), S-curve, start at d = 900 m,
# ZD-RL, VDN, IDQN. evaluate: trained at the nominal 15 dB [D], evaluated at every SNR.
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
env:
  init:
    mode: distance
    distance_m: 900.0
  noise:
    model: fixed_snr
    fixed_snr_db: 15.0
experiment:
  name: fig07_snr
  swept_key: env.noise.fixed_snr_db
  values: [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
  nominal: 15.0         # [D] the middle of the sweep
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
      env.noise.fixed_snr_db: ${uavtrack_sweep:${sweep_mode},${experiment.values},${experiment.nominal}}
