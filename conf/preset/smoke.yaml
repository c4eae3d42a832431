# @package _global_
# Seconds per run: used by the tests for every method and experiment.
num_envs: 16
train:
  total_frames: 960
  frames_per_batch: 480
  updates_per_batch: 2
  batch_size: 64
  buffer_size: 2000
  eval_every_batches: 1
  eval_episodes: 8
  checkpoint_every_batches: 1
  progress: false
sweep_mode: evaluate  # [D] experiments whose swept key allows it train once and evaluate at every value
