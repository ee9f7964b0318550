# The paper's arm without its safety bounds, for the laws' math offline: no effort or rate limit
# reached, no abort on |tau| or J_k. `etilc offline --config config/paper.yaml --config
# config/unbounded.yaml --law ptype` runs the 20 iterations of fig. 18 (J_19 ~ 494 rad) that the
# bounded arm stops at the first clipped iteration (docs/safety.md). Not for a real arm.
/**:
  ros__parameters:
    limits:
      effort_nm: [1.0e9, 1.0e9]
      effort_rate_nm_per_s: 1.0e15
    abort:
      max_tau_nm: 1.0e15
etilc_trial_manager:
  ros__parameters:
    abort:
      max_j_rad: 1.0e9
