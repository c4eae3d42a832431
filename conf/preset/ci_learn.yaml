# @package _global_
# The CI-sized learning budget of tests/test_learning.py (about a minute per method on 2 cores).
num_envs: 64
train:
  total_frames: 25600
  frames_per_batch: 640
  updates_per_batch: 4
  batch_size: 256
  buffer_size: 20000
  eval_every_batches: 10
  eval_episodes: 64
  checkpoint_every_batches: 40
  progress: false
  threads: 2
