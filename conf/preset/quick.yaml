# @package _global_
# Minutes on 2 CPU cores: README's main job and the project's reproduction report.
# [D] buffer 20000 joint transitions (Table III's 2000 holds less than one collected batch here).
num_envs: 256
train:
  total_frames: 102400
  frames_per_batch: 2560
  updates_per_batch: 8
  batch_size: 512
  buffer_size: 20000
  eval_every_batches: 5
  eval_episodes: 2048  # [D] the report's verdicts: fixed-policy ratios swing 0.8-1.2 between 128-scenario sets
  checkpoint_every_batches: 5
  threads: 2
sweep_mode: evaluate  # [D] experiments whose swept key allows it train once and evaluate at every value
