# Fig. 10(a): Al-Hourani et al. 2014 suburban: (a, b) = (4.88, 0.43), (eta_LoS, eta_NLoS) = (0.1, 21) dB.
name: suburban
los_x: 4.88
los_y: 0.43
eta_los_db: 0.1
eta_nlos_db: 21.0
