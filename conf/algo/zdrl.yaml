# ZD-RL (paper section III): per-UAV quantile networks, ZD mixer (eq. 17), quantile Huber loss (eq. 18).
name: zdrl
n_quantiles: 8
tau_grid: paper      # [D] paper (i/N) | midpoint ((2i-1)/2N)
huber_eta: 1.0       # [D]
mean_mixer: sum      # sum (eq. 17) | qmix (DMIX extension)
double_q: false      # [D] target argmax with the target network (DFAC)
