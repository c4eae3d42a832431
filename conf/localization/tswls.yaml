# @package env.localization
# The paper's estimator (docs/model.md §6.1): two-stage weighted least squares per slot; a failed solve
# (near-coplanar UAVs, absurd estimate) falls back to the previous estimate.
name: tswls
refine_steps: 0   # Gauss-Newton steps on the weighted range residuals after stage 2
stage2: true
