# MAPPO (docs/methods.md §2): TorchRL's multi-agent PPO pieces. Masked per-UAV actor (separate weights),
# centralised critic, GAE, ClipPPOLoss; trained by the on-policy loop on the same env and protocol.
name: mappo
centralized_critic: true
ppo_epochs: 4
num_minibatches: 4
clip_epsilon: 0.2
entropy_coef: 0.01
critic_coef: 1.0
gae_lambda: 0.95
reward_scale: 0.01   # [D] returns are hundreds of metres: scale the value target (no optimum changes)
