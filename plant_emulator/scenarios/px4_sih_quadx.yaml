# PX4 SITL's SIH quadrotor (sih_quadx airframe defaults): a 1 kg quad with 4 x 5 N rotors.
# Model (NED world, FRD body, SI units; see plant_emulator/scenario.py):
#   v_dot = -diag(drag)(v - wind)/m + g e_z + (eta/m)(-T R e_z) + zeta_v(t)      (2)
#   w_dot = J^-1 (J w x w) + J^-1 E tau + zeta_omega(t)                         (5)
name: px4_sih_quadx
description: >-
  PX4 SIH quadx: 1.0 kg, J = diag(0.025, 0.025, 0.030), 4 x 5 N rotors, linear thrust curve, 50 ms
  motor lag, drag 1 N/(m/s), no disturbances; starts landed on the ground with sensor noise.
seed: 0
# The twin of PX4 v1.15 SITL SIH: PX4's mc_rate_control (MC_* parameters), control_allocator (airframe
# 10040's rotor geometry), the IMU_GYRO_CUTOFF / IMU_DGYRO_CUTOFF gyro filters and SIH's motors, rigid
# body, damping, ground and sensor noise, ticking at 250 Hz (plant_emulator/simulator_sih.py). The fields
# below give the truth (mass, inertia, drag, 4 x SIH_T_MAX, SIH_T_TAU); `rate_controller` is not used.
model: px4_sih
px4_params: {}                # PX4 parameter overrides, e.g. {SIH_MASS: 1.25, MC_ROLLRATE_P: 0.105}

mass_kg: 1.0                  # SIH_MASS
inertia: [0.025, 0.025, 0.030]   # kg m^2, SIH_IXX / SIH_IYY / SIH_IZZ
gravity: 9.81
drag_n_per_mps: 1.0           # N/(m/s), linear drag on the air-relative velocity
thrust_efficiency: 1.0        # eta: the thrust curve is known exactly
torque_effectiveness: 1.0     # E = I

zeta_v: {constant: [0.0, 0.0, 0.0], sines: []}       # m/s^2
zeta_omega: {constant: [0.0, 0.0, 0.0], sines: []}   # rad/s^2

wind:
  mean_mps: [0.0, 0.0, 0.0]
  gust_sigma_mps: 0.0

mass_changes: []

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

sensors:                      # EKF2's errors against SIH's truth, measured on PX4 v1.15.2 SITL SIH hovers
  enabled: true               # (LOCAL_POSITION_NED minus HIL_STATE_QUATERNION over the 10 s of seven hovers,
                              # position detrended): velocity std 4-6 cm/s north, 5-8 cm/s down; position
                              # std 2-4.5 cm north, 3-4 cm down. The position error is the velocity error
                              # integrated: EKF2's position and velocity agree at high frequency (|p' - v|
                              # between 2 and 20 Hz: 0.5-3.2 cm/s per axis), so they are not two independent noises.
  integrate_velocity_error: true   # p_e' = v_e - p_e / position_error_tau_s (below)
  velocity_std_mps: [0.07, 0.07, 0.1]   # 1.4x the measured std: with it the twin's closed-loop hover error
                              # matches PX4 SITL's per axis, with the velocity observer at 1 and at 8 rad/s
                              # (SITL 11.7 / 5.9 cm RMS, twin 11.7 / 6.2, seeds 1-3); with the measured
                              # std the twin flew 2x better than PX4 (what else PX4 adds is not modelled)
  velocity_tau_s: 0.5
  position_std_m: [0.002, 0.002, 0.002]   # an independent part on top; slow offsets of up to 20 cm (mostly
  position_tau_s: 1.3                      # down) over a flight are not modelled
  # EKF2's attitude error and what it does (the SIH twin's tilt-error model, SensorParams). On PX4 SITL SIH
  # the estimated roll is off by 0.45-0.86 deg (std, ~1.3 s), pitch by 0.12-0.48 deg, over 13 flights; the
  # velocity, integrated with that attitude, runs 0.11-0.18 m/s off in y (roll) and 0.03-0.11 in x for
  # 1-2.5 s, and no longer integrates to the reported position (0.3-3 m apart after 10-25 s). The vehicle,
  # flown on that attitude, really drifts.
  tilt_error_std_rad: [0.014, 0.005, 0.0]
  tilt_error_tau_s: 1.3
  velocity_error_tau_s: 1.5   # GPS velocity fusion pulling the integrated error back
  position_error_tau_s: 0.7   # GPS position fusion pulling the position back
  attitude_std_rad: 0.002
  gyro_std_radps: 0.0         # not used by the SIH twin: it has SIH's own gyro and accelerometer noise
  accel_std_mps2: 0.0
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

estimator:                    # timing of PX4 EKF2's outputs (plant_emulator.estimator), PX4 v1.15.2 SITL SIH
  startup_s: 36.0             # s: first ATTITUDE_QUATERNION 35-38 s after boot; arming refused before
  imu_hz: 250.0               # IMU_INTEG_RATE 250 (set by the SITL start-up): attitude at 250 Hz
  position_every_n_imu: 2     # filter update every 2nd sample (EKF2_PREDICT_US 10000): position at 125 Hz
