# @package _global_
# Fig. 11: mean error vs the controlled UAVs' speed under a 500 J per-slot flight-energy cap,
# C-curve, ZD-RL, VDN, IDQN. evaluate: trained at the paper's 10 m/s, evaluated at every speed (the
# speed changes how far an action flies, not the observation or action space).
defaults:
  - override /env: c_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
env:
  energy:
    flight_cap_j: 500.0
experiment:
  name: fig11_flight_energy
  swept_key: env.kinematics.speed_mps
  values: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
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
      env.kinematics.speed_mps: ${uavtrack_sweep:${sweep_mode},${experiment.values},${experiment.nominal}}
