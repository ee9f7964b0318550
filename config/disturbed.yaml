# Overlay for Remark 5: a bounded, non-repeating disturbance d_k in the plant.
# Use after paper.yaml: etilc offline --config config/paper.yaml --config config/disturbed.yaml --law robust
etilc_sim:
  ros__parameters:
    disturbance:
      amplitude_nm: [0.5, 0.5]
      frequency_hz: 0.5
