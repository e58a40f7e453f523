# PX4 SITL's SIH quadrotor (sih_quadx airframe defaults): a 1 kg quad with 4 x 5 N rotors.
# Model (NED world, FRD body, SI units; see plant_emulator/scenario.py):
#   v_dot = -diag(drag)(v - wind)/m + g e_z + (eta/m)(-T R e_z) + zeta_v(t)      (2)
#   w_dot = J^-1 (J w x w) + J^-1 E tau + zeta_omega(t)                         (5)
name: gusty_sih
description: >-
  px4_sih_quadx in a (2, 1, 0) m/s mean wind with 0.8 m/s Gauss-Markov gusts, picking up a 0.2 kg
  payload at t = 20 s (1.0 -> 1.2 kg).
seed: 0

mass_kg: 1.0                  # SIH_MASS
inertia: [0.025, 0.025, 0.030]   # kg m^2, SIH_IXX / SIH_IYY / SIH_IZZ
gravity: 9.81
drag_n_per_mps: 1.0           # N/(m/s), linear drag on the air-relative velocity
thrust_efficiency: 1.0        # eta: the thrust curve is known exactly
torque_effectiveness: 1.0     # E = I

zeta_v: {constant: [0.0, 0.0, 0.0], sines: []}       # m/s^2
zeta_omega: {constant: [0.0, 0.0, 0.0], sines: []}   # rad/s^2

wind:
  mean_mps: [2.0, 1.0, 0.0]   # NED m/s (blowing towards north-east)
  gust_sigma_mps: 0.8         # 1-sigma of the gust per axis (a number or [x, y, z])
  gust_time_constant_s: 2.0   # correlation time tau; alternatively gust_length_scale_m (+ gust_reference_speed_mps)

mass_changes:                 # payload pick-up: the mass steps at t_s (inertia unchanged)
  - {t_s: 20.0, mass_kg: 1.2}

actuator:
  thrust_max_n: 20.0          # 4 x SIH_T_MAX (5 N)
  thr_mdl_fac: 0.0            # PX4 THR_MDL_FAC
  motor_curve_fac: 0.0        # true rotor curve: linear
  motor_tau_s: 0.05           # s, SIH_T_TAU
  torque_max_nm: [1.0, 1.0, 0.3]   # N m: roll, pitch, yaw (SIH_L_ROLL * T_max etc., SIH_Q_MAX)
  torque_tau_s: 0.0

rate_controller:
  mode: pid                   # pid | first_order
  hz: 1000.0
  p: [40.0, 40.0, 20.0]       # 1/s
  i: [20.0, 20.0, 10.0]       # 1/s^2
  d: [0.2, 0.2, 0.0]          # s
  ff: [0.0, 0.0, 0.0]
  i_limit: 50.0               # rad/s^2
  d_cutoff_hz: 30.0           # Hz
  tau_s: 0.02                 # first_order mode only

sensors:                      # Gaussian noise, 1-sigma per axis (PX4-EKF-like magnitudes)
  enabled: true
  position_std_m: 0.01
  velocity_std_mps: 0.02
  position_tau_s: 1.0         # EKF-like: the errors drift (Gauss-Markov) instead of jumping
  velocity_tau_s: 0.2
  attitude_std_rad: 0.002
  gyro_std_radps: 0.003       # also seen by the rate loop
  accel_std_mps2: 0.05
  gyro_bias_radps: 0.0
  accel_bias_mps2: 0.0

initial:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
  quaternion: [1.0, 0.0, 0.0, 0.0]
  body_rates: [0.0, 0.0, 0.0]
  landed: true                # on the ground, motors idle
  thrust_n: 0.0

ground:
  enabled: true
  z: 0.0                      # NED z of the ground plane, m

estimator:                    # timing of PX4 EKF2's outputs (plant_emulator.estimator)
  startup_s: 1.0              # s: position valid and arming possible after 1 s (PX4 SITL SIH: 36 s)
  attitude_startup_s: 0.0     # s: attitude telemetry from boot
  imu_hz: 250.0               # IMU_INTEG_RATE: vehicle_attitude at every IMU sample
  position_every_n_imu: 2     # filter update every 2nd sample (EKF2_PREDICT_US 10000): position at 125 Hz
