# @package _global_
# Fig. 4 (a-l): 3D true vs estimated target trajectory, one evaluation episode per panel,
# trajectory x method (ZD-RL, VDN, IDQN). A policy is trained on each trajectory (retrain only).
#   python train.py -m +experiment=fig04_trajectories [preset=smoke|quick|paper]
#   python -m uavtrack_rl.figures fig04_trajectories multirun/fig04_trajectories/<time> --out figures/
defaults:
  - override /recipe: paper  # the paper's methods as the paper trains them (no project recipe)
experiment:
  name: fig04_trajectories
  episode_index: 0      # the evaluation scenario every panel draws
sweep_mode: retrain
train:
  threads: 1            # [D] experiments run as a pool of parallel one-thread jobs
  eval_every_batches: 1000000  # [D] evaluate at the start and the end only: the figure reads the final policy
hydra:
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      env: line,c_curve,s_curve,random
      algo: zdrl,vdn,idqn
      seed: 0,1,2
