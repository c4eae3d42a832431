# Fig. 10(c): Al-Hourani et al. 2014 dense urban: (a, b) = (12.08, 0.11), (eta_LoS, eta_NLoS) = (1.6, 23) dB.
name: dense_urban
los_x: 12.08
los_y: 0.11
eta_los_db: 1.6
eta_nlos_db: 23.0
