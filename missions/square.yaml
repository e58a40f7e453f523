# Square: four 1.5 m legs at the take-off altitude, each corner a smoothed set point.
# Set points x_C (mission frame: NED metres from the mission origin = arming position raised by
# flight.takeoff_altitude_m; negative z is up) are filtered by a 5th-order critically damped filter into
# a C^4 reference x_T, so each leg starts and ends at rest.
name: square
description: 1.5 m square at take-off altitude, 4 s per corner, on the SIH quadrotor
vehicle: px4_sih_quadx      # nominal airframe (offboard/vehicles/NAME.yaml); --vehicle overrides
scenario: px4_sih_quadx     # true plant for simulate / built-in emulator (the SIH twin)
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate, Hz
gains:                      # tuned for PX4's rate loop, not Table I's (see offboard/vehicles/px4_sih_quadx.yaml:
                            # PX4 answers a rate step after ~46 ms of dead time with a ~48 ms lag, 63 % at ~100 ms)
  A_x: -1.5                 # (8) position error pole, 1/s: the outer loop, 5x slower than the A_t loop; faster
                            # than hover's -1.0: the square's corners need tracking more than a quiet hover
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
                            # through sigma^ and this filter, so its lag sets the tracking error at the corners
  d_omega: 56.0
  bias_compensation: true   # feed e^{-A_v Ts} sigma^ to the filter: no sampling sag (docs/paper-readings.md)
trajectory:
  type: setpoints
  filter: {order: 5, bandwidth_rad_s: 2.0}   # x_T = w^5/(s+w)^5 x_C per axis
  setpoints:                # t: when x_C switches (s of mission time), position: m (mission frame)
    - {t: 0.0, position: [0.0, 0.0, 0.0]}
    - {t: 1.0, position: [1.5, 0.0, 0.0]}
    - {t: 5.0, position: [1.5, 1.5, 0.0]}
    - {t: 9.0, position: [0.0, 1.5, 0.0]}
    - {t: 13.0, position: [0.0, 0.0, 0.0]}
  duration_s: 18.0          # mission length (s); the last set point is held to the end
  yaw_rate: 0.0             # rad/s
limits:                     # the daemon's failsafe envelope
  max_tilt_deg: 35.0        # measured tilt, deg
  max_body_rate_rad_s: 5.0  # measured |rate| per axis; commanded rates are clamped to it
  geofence: {min: [-3.0, -3.0, -4.0], max: [4.5, 4.5, 1.0]}   # m NED box around the arming position
flight:
  takeoff_altitude_m: 1.0   # mission origin above the arming position, m
  takeoff_duration_s: 4.0   # C^4 climb, s
  settle_s: 1.0             # hold before the mission clock starts, s
  land_speed_m_s: 0.5       # descent after the mission, m/s
  prestream_s: 1.5          # setpoints streamed before asking for OFFBOARD, s
