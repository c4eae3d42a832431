# Fig. 10(b): Al-Hourani et al. 2014 urban: (a, b) = (9.61, 0.16), (eta_LoS, eta_NLoS) = (1.0, 20) dB.
name: urban
los_x: 9.61
los_y: 0.16
eta_los_db: 1.0
eta_nlos_db: 20.0
