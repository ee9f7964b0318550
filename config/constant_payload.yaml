# Overlay for Comparison B with a constant payload (the mean mass of the paper's ramp).
etilc_sim:
  ros__parameters:
    payload:
      mass0_kg: 0.75
      rate_kgps: 0.0
