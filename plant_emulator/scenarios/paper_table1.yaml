# Table I of the paper: the TRUE plant the L1 controller is evaluated on.
# Model (NED world, FRD body, SI units; see plant_emulator/scenario.py):
#   v_dot = -diag(drag)(v - wind)/m + g e_z + (eta/m)(-T R e_z) + zeta_v(t)      (2)
#   w_dot = J^-1 (J w x w) + J^-1 E tau + zeta_omega(t)                         (5)
# so kappa_v = eta/m and kappa_omega = J^-1 E.
name: paper_table1
description: >-
  Table I true plant: m = 0.45 kg, J = diag(6.8, 6.8, 11.2)e-3, drag 0.36 v (acceleration),
  kappa_v = 0.78 kappa_v_hat (eta = 0.624), kappa_omega_ij = r_ij kappa_hat_ii, time-varying zeta_v and
  zeta_omega; in the air at the origin, no wind, no ground, no sensor noise.
seed: 0                       # seeds gusts and sensor noise (none here)

mass_kg: 0.45                 # m = 0.8 m_hat, m_hat = 0.5625 kg
inertia: [6.8e-3, 6.8e-3, 11.2e-3]   # kg m^2, diagonal (J = 1.4 J_hat)
gravity: 9.81                 # m/s^2
drag_n_per_mps: 0.162         # N/(m/s) per axis: 0.36 /s * 0.45 kg, i.e. f(v) = -0.36 v as acceleration
thrust_efficiency: 0.624      # eta: kappa_v = eta/m = 1.3867 1/kg = 0.78/m_hat; hover thrust 7.07 N
torque_effectiveness:         # E = 1.4 r, so J^-1 E has entries r_ij * 1.4/J_ii = r_ij * kappa_hat_ii
  scale: 1.4
  matrix:
    - [0.75, 0.00, 0.42]
    - [0.00, 0.74, 0.04]
    - [0.01, 0.00, 0.80]

zeta_v:                       # m/s^2: [1, 1 - sin(t) - 0.5 sin(5t) + 0.2 sin(10t), 0]
  constant: [1.0, 1.0, 0.0]
  sines:                      # each term: amplitude * sin(omega t + phase) on axis 0|1|2 (x|y|z)
    - {axis: 1, amplitude: -1.0, omega: 1.0, phase: 0.0}
    - {axis: 1, amplitude: -0.5, omega: 5.0, phase: 0.0}
    - {axis: 1, amplitude: 0.2, omega: 10.0, phase: 0.0}
zeta_omega:                   # rad/s^2: [0, 1 + 0.1 sin(t) + 0.05 sin(5t) - 0.02 sin(10t), 0]
  constant: [0.0, 1.0, 0.0]
  sines:
    - {axis: 1, amplitude: 0.1, omega: 1.0}
    - {axis: 1, amplitude: 0.05, omega: 5.0}
    - {axis: 1, amplitude: -0.02, omega: 10.0}

wind:
  mean_mps: [0.0, 0.0, 0.0]   # NED, m/s
  gust_sigma_mps: 0.0         # no gusts

mass_changes: []              # list of {t_s, mass_kg}

actuator:
  thrust_max_n: 20.0          # N, collective at full throttle
  thr_mdl_fac: 0.0            # PX4 THR_MDL_FAC (its model of the rotor curve)
  motor_curve_fac: 0.0        # the rotors' true curve factor: linear
  motor_tau_s: 0.0            # s, no motor lag (the paper neglects it)
  torque_max_nm: 1.0          # N m per axis: effectively unsaturated
  torque_tau_s: 0.0

rate_controller:              # PX4-like rate loop used by offboard (rate + thrust) setpoints
  mode: pid                   # pid | first_order
  hz: 1000.0
  p: [40.0, 40.0, 20.0]       # 1/s
  i: [20.0, 20.0, 10.0]       # 1/s^2
  d: [0.2, 0.2, 0.0]          # s (on the measurement)
  ff: [0.0, 0.0, 0.0]         # 1/s
  i_limit: 50.0               # rad/s^2, clamp of the integral term
  d_cutoff_hz: 30.0           # derivative low-pass (PX4 IMU_DGYRO_CUTOFF)
  tau_s: 0.02                 # s, only for mode first_order
  # inertia: defaults to the true inertia above (the loop does not know E)

sensors:
  enabled: false              # measurements are the exact truth

initial:
  position: [0.0, 0.0, 0.0]   # m NED
  velocity: [0.0, 0.0, 0.0]
  quaternion: [1.0, 0.0, 0.0, 0.0]   # level, heading north
  body_rates: [0.0, 0.0, 0.0]
  landed: false
  thrust_n: hover             # start at the hover thrust g m / eta

ground:
  enabled: false
  z: 0.0

estimator:                    # timing of PX4 EKF2's outputs (plant_emulator.estimator)
  startup_s: 1.0              # s: position valid and arming possible after 1 s (PX4 SITL SIH: 36 s)
  attitude_startup_s: 0.0     # s: attitude telemetry from boot
  imu_hz: 250.0               # IMU_INTEG_RATE: vehicle_attitude at every IMU sample
  position_every_n_imu: 2     # filter update every 2nd sample (EKF2_PREDICT_US 10000): position at 125 Hz
