# @package env.localization
# Tracking filter at the BS (docs/model.md §6.5, uavtrack_rl/localization/tracking.py): an iterated EKF with a
# constant-velocity model fed by the range sums, gated, restarted from the robust per-slot estimate
# when the track is lost. Its yardstick, the posterior CRLB, is logged as pcrlb_m.
name: tracking
accel_psd_m2ps3: 5.0        # acceleration power spectral density q of the CV model (m^2/s^3)
initial_speed_std_mps: 10.0 # prior std of each velocity component of a new track (m/s)
max_position_std_m: 1000.0  # prior std of each position component of a new track (m)
ml_max_steps: 3             # Levenberg-Marquardt steps (per-slot candidates and the MAP update)
ml_step_tol_m: 1.0e-3
residual_gate_prob: 0.999   # chi-square gate (M - 3 dof) on the weighted range residual
