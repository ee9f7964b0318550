# The overlay of the 60-trial search of README "Tuning", as `etilc tune` wrote it (its --out was
# /tmp/h18/paper/tuned.yaml there). tests/test_tune.py checks seed 0's J_19 against the figure below.
# Found by `etilc tune`: study 'tuned' (sqlite:////tmp/h18/paper/tuned.db), trial 59.
# etilc tune --config config/paper.yaml --param gains.lambda=log:1:50 --param gains.gamma1=log:1:50 --param gains.gamma2=log:0.5:300 --param gains.gamma3=log:0.5:100 --param gains.mu=0.05:0.95 --param gains.eta_bar=log:0.5:50 --seeds 0-2 --iterations 20 --trials 60 --sampler-seed 0 --out /tmp/h18/paper/tuned.yaml --report /tmp/h18/paper/report
# Objective J_last (worst of seeds 0-2, 20 iterations): 0.00010518234621663923
# J_19 per seed: 0.000104877, 0.000103048, 0.000105182
# Use after the tuned configs: etilc offline --config config/paper.yaml --config /tmp/h18/paper/tuned.yaml
etilc_controller:
  ros__parameters:
    gains:
      lambda: 48.973207547426604
      gamma1: 40.58940431226024
      gamma2: 215.15732793256768
      gamma3: 22.354377935463962
      mu: 0.5405332639733476
      eta_bar: 42.855170333593556
