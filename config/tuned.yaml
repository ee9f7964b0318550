# Gains tuned with `etilc sweep` for the experiment of section VI: an overlay on paper.yaml,
# with the same plant, reference, payload and initial-state spread. Use after paper.yaml:
#   etilc offline --config config/paper.yaml --config config/tuned.yaml --iterations 100
# Measured (README, "A tuned configuration"): J_19 <= 3.3e-4 rad and J_99 <= J_19 for seeds 0-7,
# peak |tau| 27 N m over 100 iterations for seeds 0-2 (the paper's gains: 28 N m, J_19 = 0.017).
etilc_controller:
  ros__parameters:
    gains:
      lambda: 20.0     # paper 5: z decays 4x faster once s is small, so less of the initial error is left at t_eps
      gamma1: 20.0     # paper 5
      gamma2: 100.0    # paper 2: theta (constant) learns the arm; eta is left the payload
      gamma3: 5.0      # paper 2
      mu: 0.3          # paper 0.9: more of (14) in the time domain
      eta_bar: 2.0     # paper 30: the bound of |eta| (m_p <= 1.5 kg); at 30 every tuned setting diverged
