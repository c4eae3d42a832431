# @package _global_
# Fig. 8: error averaged over the episode vs its length V, S-curve, ZD-RL, VDN, IDQN.
# evaluate: trained at the paper's V = 30, evaluated at every V (the observation carries no time
# unless env.obs.include_time, and then as slot / V: the spaces stay the same).
defaults:
  - override /env: s_curve
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig08_duration
  swept_key: env.episode_slots
  values: [10, 20, 30, 40, 50, 60]
  nominal: 30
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
      env.episode_slots: ${uavtrack_sweep:${sweep_mode},${experiment.values},${experiment.nominal}}
