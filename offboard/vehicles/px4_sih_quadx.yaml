# PX4 SITL's SIH quadrotor (make px4_sitl sihsim_quadx): 1 kg, 4 x 5 N, linear thrust in the normalized
# command (THR_MDL_FAC = 0). SI units, PX4 frames.
name: px4_sih_quadx
description: PX4 SIH quadrotor (SIH_MASS 1 kg, SIH_T_MAX 5 N per rotor)
mass_kg: 1.0
inertia: [0.025, 0.025, 0.030]           # SIH_IXX, SIH_IYY, SIH_IZZ, kg m^2
drag_accel_per_mps: [1.0, 1.0, 1.0]      # SIH_KDV = 1 N/(m/s) at 1 kg
thrust_min_n: 1.0
thrust_max_n: 19.0
thrust_model:
  type: linear                           # 0.49 hovers in SIH: 9.81 / 20
  thrust_max_n: 20.0                     # 4 x SIH_T_MAX
rate_loop:                               # PX4's body-rate loop as the companion sees it (design check, simulate)
  # Fitted (bench/fit_rate_loop.py, least squares, K = 1) to PX4 v1.15.2 SITL SIH rate steps: 1 rad/s
  # steps streamed at 250 Hz with SET_ATTITUDE_TARGET type_mask 128 (tests/data/rate_steps_px4_sih.csv.gz).
  # Model per axis: w = e^{-L s} / (tau s + 1) w_sp. PX4's recorded 63 % times: 104 / 98 / 398 ms
  # (model 94 / 94 / 401 ms). PX4's loop is 3x slower than the emulator's 1 kHz PID (63 % at 35 ms).
  type: fopdt
  tau_s: [0.0464, 0.0492, 0.3609]        # roll, pitch, yaw time constants, s
  delay_s: [0.0477, 0.0444, 0.0399]      # dead times, s, from the telemetry sample: MAVLink transport included
  thrust_tau_s: 0.05                     # SIH_T_TAU: first-order motor lag of the collective thrust
  thrust_delay_s: 0.005                  # not measured: the rate path's transport (recorded 63 % time, ~100 ms,
                                         # minus PX4's loop structure simulated without transport, 90 ms)
                                         # less the 40 Hz gyro filter's ~4 ms, rounded
  source: PX4 v1.15.2 SITL SIH rate steps, tests/data/rate_steps_px4_sih.csv.gz
