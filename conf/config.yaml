# Root config. The schema (uavtrack_rl.config.RootConfig) validates every key and type;
# uavtrack_rl.config.validate_* check the ranges before anything runs.
defaults:
  - base_config
  - _self_
  - env: s_curve
  - localization: tswls
  - channel: paper
  - algo: zdrl
  # [D] the learning recipe (conf/recipe/): paper (the paper's observation, reward and methods; the
  # env step never runs the planner) | planner_hint (the documented opt-in beyond the paper)
  - recipe: paper
  # the budget (conf/preset/): composed after the recipe, so a preset's budget keys always hold
  - preset: quick

seed: 0
device: cpu
num_envs: 256
resume: null
