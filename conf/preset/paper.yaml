# @package _global_
# The paper's scale (Table III / IV: about 2e5 iterations, batch 512, buffer 2000): a GPU or a
# cluster through a Hydra launcher.
num_envs: 512
train:
  total_frames: 12003840  # 1563 batches x 128 updates = 200,064 iterations
  frames_per_batch: 7680
  updates_per_batch: 128
  batch_size: 512
  buffer_size: 2000
  eval_every_batches: 25
  eval_episodes: 256
  checkpoint_every_batches: 25
sweep_mode: retrain  # the paper protocol: one training per swept value
