# Root config. The schema (uavtrack_rl.config.RootConfig) validates every key and type;
# uavtrack_rl.config.validate_* check the ranges before anything runs.
defaults:
  - base_config
  - _self_
  - env: s_curve
  - localization: tswls
  - channel: paper
  - algo: zdrl
  - preset: quick
  - recipe: planner_hint   # [D] the learning recipe (conf/recipe/): planner_hint (issue 8) | paper (the literal setting)

seed: 0
device: cpu
num_envs: 256
resume: null
