# Our reconstruction of Fig. 3 of the paper: set points x_C = [0,0,0] -> [1,1,-1] m at t = 1 s ->
# [2,0,-2] m at t = 11 s, smoothed by a 5th-order critically damped filter (2 rad/s) into x_T in C^4;
# 25 s in all. Positions are NED metres relative to the mission origin (negative z is up).
name: paper_fig3
description: Fig. 3 set-point transitions with Table I's controller
vehicle: paper              # nominal airframe the controller believes (offboard/vehicles/paper.yaml)
scenario: paper_table1      # default true plant for `offboard simulate` and the built-in emulator
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control period Ts = 1 / rate_hz (also the adaptation sampling time)
gains:                      # Table I
  A_x: -1.0
  A_v: -3.0
  A_t: -30.0
  A_r: -60.0
  a_wz: -3.0
  dv_num: 18280.0           # d_v(s) = 18280 / (s^3 + 96 s^2 + 3069 s)
  dv_den: [96.0, 3069.0, 0.0]
  d_omega: 56.0             # d_w(s) = 56 / s
  bias_compensation: true   # remove the piecewise-constant law's sampling bias (docs/paper-readings.md)
trajectory:
  type: setpoints
  filter: {order: 5, bandwidth_rad_s: 2.0}
  setpoints:
    - {t: 0.0, position: [0.0, 0.0, 0.0]}
    - {t: 1.0, position: [1.0, 1.0, -1.0]}
    - {t: 11.0, position: [2.0, 0.0, -2.0]}
  duration_s: 25.0
  yaw_rate: 0.0             # omega_zd of (31), rad/s
design:                     # Table I's L1 design constants (offboard design)
  rho_0: 0.3
  rho_r: 16.4
  L_rho_r: 4.8
  b: 13.6
  gamma0_bar: 0.01
  beta: 0.0001
  gamma1_bar: 0.172
limits:
  max_tilt_deg: 45.0
  max_body_rate_rad_s: 6.0
  geofence: {min: [-10.0, -10.0, -10.0], max: [10.0, 10.0, 1.0]}
flight:                     # used by `offboard fly`
  takeoff_altitude_m: 1.0
  takeoff_duration_s: 4.0
  settle_s: 1.0
  land_speed_m_s: 0.5
  prestream_s: 1.5
