# Default [D]: the paper's LoS-probability pair X = 11.9, Y = 0.13 with the urban excess losses
# (eta_LoS, eta_NLoS) = (1.0, 20) dB of Al-Hourani et al. 2014.
name: paper
los_x: 11.9
los_y: 0.13
eta_los_db: 1.0
eta_nlos_db: 20.0
