# Independent DRL = independent DQN: TorchRL DQNLoss on the per-agent keys, no mixer.
name: idqn
double_q: false
