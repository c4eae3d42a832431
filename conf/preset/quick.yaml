# @package _global_
# Minutes on 2 CPU cores (README's main job; the project's reproduction report).
num_envs: 256
train:
  total_frames: 307200
  frames_per_batch: 2560
  updates_per_batch: 8
  batch_size: 512
  buffer_size: 20000
  eval_every_batches: 10
  eval_episodes: 128
  checkpoint_every_batches: 10
  threads: 2
