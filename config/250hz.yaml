# Overlay: the loop at 250 Hz (trial.dt_s = 4 ms) instead of 1 kHz, as a UR arm at 125-500 Hz or a
# loaded machine that cannot hold 1 kHz. Everything else (T, the laws, the arm) as in the file it
# overlays:  etilc launch --config config/paper.yaml --config config/250hz.yaml
# The realtime end-to-end tests run here: a rate a noisy shared machine holds (README, "Rates").
/**:
  ros__parameters:
    trial:
      dt_s: 0.004
