# IPPO: MAPPO with a decentralised critic (each UAV's value sees only its own observation).
name: ippo
centralized_critic: false
ppo_epochs: 4
num_minibatches: 4
clip_epsilon: 0.2
entropy_coef: 0.01
critic_coef: 1.0
gae_lambda: 0.95
reward_scale: 0.01   # [D] returns are hundreds of metres: scale the value target (no optimum changes)
