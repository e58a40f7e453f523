# Fig. 3's set points (missions/paper_fig3.yaml: x_C = [0,0,0] -> [1,1,-1] m at t = 1 s -> [2,0,-2] m at
# t = 11 s, smoothed by a 5th-order critically damped 2 rad/s filter into x_T in C^4; 25 s) flown on PX4
# SITL's SIH quadrotor through PX4's rate loop, with gains for that loop instead of Table I's (Table I's
# A_t = -30 limit-cycles on PX4). Positions are NED metres relative to the mission origin = arming position
# raised by flight.takeoff_altitude_m (negative z is up).
#   offboard fly missions/paper_fig3_sih.yaml --connect udpin:0.0.0.0:14540
name: paper_fig3_sih
description: Fig. 3 set-point transitions on the SIH quadrotor, gains for PX4's rate loop
vehicle: px4_sih_quadx      # nominal airframe: 1 kg, 4 x 5 N, with PX4's fitted rate loop (rate_loop block)
scenario: px4_sih_quadx     # true plant for `offboard simulate` and the built-in emulator (the SIH twin)
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control period Ts = 1 / rate_hz (PX4 delivers ~236 Hz attitude, 125 Hz position)
gains:                      # tuned for PX4's rate loop, not Table I's (see offboard/vehicles/px4_sih_quadx.yaml:
                            # PX4 answers a rate step after ~46 ms of dead time with a ~48 ms lag, 63 % at ~100 ms)
  A_x: -1.5                 # (8) position error pole, 1/s: the outer loop, 5x slower than the A_t loop; faster
                            # than hover's -1.0: Fig. 3's 1.7 m transitions need tracking more than a quiet hover
  A_v: -2.5                 # (13) velocity error pole, 1/s: 3x slower than A_t (hover: -1.5)
  A_t: -8.0                 # (23) thrust-vector error pole, 1/s: this loop closes through PX4's rate loop. Its
                            # crossover (~8 rad/s) sits where the rate loop's ~0.1 s lag costs ~40 deg, and
                            # `offboard design` (FOPDT rate loop) gives stability for -24.6 < A_t < 0 at
                            # 250 Hz (-20.4 at 50 Hz), a gain margin >= 2.5 (8 dB) and a delay margin
                            # >= 68 ms at 50-250 Hz. Table I's -30 is unstable on PX4 (the 2 Hz limit cycle).
  A_r: -60.0                # (30), a_wz (31), d_omega (34): used by the onboard law only (Table I)
  a_wz: -3.0
  dv_num: 2961.4            # (15)-(17) C^_v = 2961.4 / (s^3 + 43.2 s^2 + 621.5 s + 2961.4) with kappa^_v = 1/kg:
  dv_den: [43.2, 621.5, 0.0]  # Table I's filter slowed 0.45x (poles 11.8, 15.7 +- 2.1j rad/s, -3 dB at 7.3 rad/s),
                            # still below the 8 rad/s A_t loop. The reference acceleration reaches the thrust only
                            # through sigma^ and this filter, so its lag sets the tracking error in the transitions
  d_omega: 56.0
  bias_compensation: true   # feed e^{-A_v Ts} sigma^ to the filter: no sampling sag (docs/paper-readings.md)
trajectory:
  type: setpoints
  filter: {order: 5, bandwidth_rad_s: 2.0}
  setpoints:
    - {t: 0.0, position: [0.0, 0.0, 0.0]}
    - {t: 1.0, position: [1.0, 1.0, -1.0]}
    - {t: 11.0, position: [2.0, 0.0, -2.0]}
  duration_s: 25.0
  yaw_rate: 0.0             # omega_zd of (31), rad/s
limits:
  max_tilt_deg: 35.0
  max_body_rate_rad_s: 5.0
  geofence: {min: [-3.0, -3.0, -5.0], max: [4.0, 3.0, 1.0]}   # m NED box around the arming position
flight:                     # used by `offboard fly`
  takeoff_altitude_m: 1.0   # the mission origin 1 m above the arming position; x_T climbs 2 m more
  takeoff_duration_s: 4.0
  settle_s: 1.0
  land_speed_m_s: 0.5
  prestream_s: 1.5
