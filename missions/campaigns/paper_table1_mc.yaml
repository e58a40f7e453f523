# Monte Carlo around Table I: the paper's Fig. 3 mission (missions/paper_fig3.yaml) on its true plant
# (paper_table1: kappa_v = 0.78 kappa_v^, coupled kappa_omega, time-varying zeta) with every truth
# perturbed further: mass, thrust and torque gains (normal, 10-15 % sigma), torque coupling, drag, gusts
# and the rate loop's PID gains. 200 samples + the nominal point (Table I itself), 4 controllers: 804
# runs of 25 s on the generic 1 kHz RK4 plant (the slow path: about 8 CPU-s per run on this machine).
name: paper_table1_mc
description: >-
  Monte Carlo around Table I (Fig. 3 mission): mass, kappa_v, kappa_omega, coupling, drag, gusts, rate-loop
  gains; l1, l1-paper, backstepping, pid
seed: 2024
mode: simulate
missions: [paper_fig3]
controllers: [l1, l1-paper, backstepping, pid]
samples: 200
nominal: true
parameters:
  mass_ratio: {normal: [1.0, 0.1]}
  kappa_v_ratio: {normal: [1.0, 0.1]}
  kappa_omega_ratio: {normal: [1.0, 0.15]}
  kappa_omega_coupling: {uniform: [-0.1, 0.1]}
  drag_ratio: {uniform: [0.5, 1.5]}
  gust_sigma_mps: {uniform: [0.0, 0.5]}
  wind_direction_deg: {uniform: [0.0, 360.0]}
  rate_gain_ratio: {uniform: [0.7, 1.3]}
