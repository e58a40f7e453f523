# The SIH vehicle's flight envelope: the figure eight of missions/figure8.yaml (its gains, whatever
# revision is checked out: the report records the mission's sha256 and git state) flown on PX4 SITL's
# SIH twin by the L1 law and both baselines over
#   mass +-40 %, kappa_v 0.6-1.4 (thrust-model error), wind 0-8 m/s from any direction with 0-1.5 m/s
#   gusts, PX4's rate-loop gains 0.6-1.4x nominal (MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K), and a
#   control rate of 50, 100, 125, 250 or 500 Hz.
# 200 samples + the nominal point, 3 controllers: 603 runs, 23 s each (about 2 000 CPU-s on this
# repository's 2-core machine; `--workers 2` halves the wall time).
# Note: the twin ticks at IMU_INTEG_RATE 250 Hz, so at 500 Hz every second control step sees the same
# sample (as a 500 Hz request against PX4 SITL would); heavy + weak-rotor corners cannot hover at all
# and are reported as "infeasible".
name: envelope_sih
description: >-
  SIH twin envelope: mass +-40 %, kappa_v 0.6-1.4, wind 0-8 m/s + gusts, PX4 rate gains 0.6-1.4x,
  50-500 Hz; figure eight; l1 vs backstepping vs pid
seed: 20261215
mode: simulate
missions: [figure8]
controllers: [l1, backstepping, pid]
samples: 200
nominal: true
warmup_s: 2.0               # hover at the first point before the mission clock starts (adaptation converged)
parameters:
  mass_ratio: {uniform: [0.6, 1.4]}
  kappa_v_ratio: {uniform: [0.6, 1.4]}
  wind_mps: {uniform: [0.0, 8.0]}
  wind_direction_deg: {uniform: [0.0, 360.0]}
  gust_sigma_mps: {uniform: [0.0, 1.5]}
  rate_gain_ratio: {uniform: [0.6, 1.4]}
  rate_hz: {choice: [50, 100, 125, 250, 500]}
