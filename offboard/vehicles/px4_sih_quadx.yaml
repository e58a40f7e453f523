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
  px4_params:                            # PX4's rate-controller gains when the steps were recorded: v1.15.2's
    # defaults (mc_rate_control_params.c; the sihsim_quadx airframe keeps them). `offboard check` compares
    # the vehicle's with these: a gain more than 10 % off means this fitted loop no longer describes it.
    MC_ROLLRATE_P: 0.15
    MC_ROLLRATE_I: 0.2
    MC_ROLLRATE_D: 0.003
    MC_ROLLRATE_FF: 0.0
    MC_ROLLRATE_K: 1.0
    MC_PITCHRATE_P: 0.15
    MC_PITCHRATE_I: 0.2
    MC_PITCHRATE_D: 0.003
    MC_PITCHRATE_FF: 0.0
    MC_PITCHRATE_K: 1.0
    MC_YAWRATE_P: 0.2
    MC_YAWRATE_I: 0.1
    MC_YAWRATE_D: 0.0
    MC_YAWRATE_FF: 0.0
    MC_YAWRATE_K: 1.0
estimator:                               # what the companion does with PX4's estimate (offboard.control.velocity_observer)
  # EKF2's velocity on PX4 v1.15.2 SITL SIH drifts 0.1-0.15 m/s (std) off SIH's truth with a correlation time
  # of 1.5-2.5 s, and its logged velocity integrates to a path 0.5-3 m away from its own logged position
  # over a 10-25 s flight. With A_x -1 that bias alone holds the vehicle ~10 cm from the reference (the
  # estimate-relative hover error followed it with a correlation of 0.8-0.9). The observer replaces the
  # velocity below this bandwidth by the derivative of the position; it is transparent when they agree.
  # Measured on PX4 SITL (RMS against the estimate, one flight each): hover 11.7 cm at 1 rad/s, 9.1 at 3,
  # 8.4 at 4, 6.9-7.2 at 5, 5.9 at 8, 5.8 at 10; figure8 9.3-10.2 at 1, 7.4 at 2, 8.0 at 3, 7.7-7.8 at 4,
  # 9.2 at 6 (rates busier) and a growing 1 Hz roll oscillation at 8 (tilt failsafe). Fig. 3's set points
  # at 4 rad/s: 6.6 cm nominal, but with MC_ROLLRATE_P 0.7x the same oscillation (from the take-off) and with
  # SIH_MASS 1.25 a geofence stop; at 2 rad/s 7.6 and 7.7 cm, calm. In a manoeuvre EKF2's velocity and the
  # derivative of its position part by 0.1-0.25 m/s, and a fast observer feeds that to the law (it is
  # outside the design check's loop). 2 rad/s is the manoeuvring default; a hover mission raises it
  # (missions/hover.yaml).
  velocity_bias_bandwidth_rad_s: 2.0
  source: PX4 v1.15.2 SITL SIH hovers and figure-8s, LOCAL_POSITION_NED against HIL_STATE_QUATERNION
