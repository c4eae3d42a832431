# Root config. The schema (uavtrack_rl.config.RootConfig) validates every key and type.
defaults:
  - base_config
  - env: s_curve
  - channel: paper
  - _self_

seed: 0
device: cpu
num_envs: 256
