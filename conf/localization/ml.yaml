# @package env.localization
# Robust per-slot maximum likelihood (docs/model.md §6.5, uavtrack_rl/localization/robust.py): Levenberg-
# Marquardt from the TSWLS estimate and from the previous estimate, a chi-square residual gate,
# and a choice between the candidates by residual plus a motion term.
name: ml
ml_max_steps: 3           # Levenberg-Marquardt steps per candidate
ml_step_tol_m: 1.0e-3     # convergence tolerance on the last step (m)
residual_gate_prob: 0.999 # chi-square gate (M - 3 dof) on the weighted range residual
motion_scale_m: 20.0      # length scale of the motion term of the candidate choice (m)
