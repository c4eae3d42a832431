# @package _global_
# The paper's scale and data regime (Table III / IV): about 2e5 iterations, batch 512, buffer 2000.
# [D] One new joint transition per gradient step, as the paper's single-env loop: 16 scenarios step
# one slot per batch and 16 updates follow, so a transition stays in the 2,000-transition buffer for
# about 2,000 updates and the buffer holds about 67 episodes (the paper's 2000 / V). docs/decisions.md.
num_envs: 16
train:
  total_frames: 200560  # 12,535 batches; updates start once the buffer holds a batch (the 32nd): 12,504 x 16 = 200,064 iterations
  frames_per_batch: 16
  updates_per_batch: 16
  batch_size: 512
  buffer_size: 2000
  eval_every_batches: 500  # every 8,000 iterations
  eval_episodes: 256
  checkpoint_every_batches: 250
  save_buffer: true  # a resumed run continues with its replay buffer
sweep_mode: retrain  # the paper protocol: one training per swept value
