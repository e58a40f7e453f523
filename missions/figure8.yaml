# Figure eight (lemniscate of Gerono) on PX4 SITL's SIH quadrotor: x = a sin(th), y = (b/2) sin(2 th),
# two loops of 10 s, the loop rate ramped in and out over 3 s so that the reference is C^4 and starts and
# ends at rest at the mission origin. Mission frame: NED metres from the arming position raised by
# flight.takeoff_altitude_m (negative z is up).
name: figure8
description: 2 x 1 m figure eight, 2 loops of 10 s, on the SIH quadrotor
vehicle: px4_sih_quadx      # nominal airframe (offboard/vehicles/NAME.yaml); --vehicle overrides
scenario: px4_sih_quadx     # true plant for simulate / built-in emulator; --scenario overrides
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate, Hz
gains:                      # tuned for PX4's rate loop, not Table I's (see offboard/vehicles/px4_sih_quadx.yaml:
                            # PX4 answers a rate step after ~46 ms of dead time with a ~48 ms lag, 63 % at ~100 ms)
  A_x: -1.5                 # (8) position error pole, 1/s: the outer loop, 5x slower than the A_t loop; faster
                            # than hover's -1.3 because this path needs tracking more than a quiet hover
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
                            # still below the 8 rad/s A_t loop. Without reference_feedforward (below) the reference
                            # acceleration reached the thrust only through sigma^ and this filter, so its lag set the
                            # tracking error: 0.35x (hover's, quieter) tracked this figure eight at 8-9 cm RMS, 0.45x
                            # at 5-6 cm, 0.5x at 4-5 cm but with a 55 ms delay margin and twice the rate noise when
                            # PX4's P is 0.7x. With it the filter only has the unknown part of sigma to follow
  d_omega: 56.0
  bias_compensation: true   # feed e^{-A_v Ts} sigma^ to the filter: no sampling sag (docs/paper-readings.md)
  reference_feedforward: true  # filter only the unknown part of sigma: the reference's acceleration and nominal
                            # drag (-D^ v_r - a_r) go around C^_v, unfiltered (docs/paper-readings.md, departures from the paper).
                            # The loop around the reference is the same, so are `offboard design`'s margins.
                            # On the twin (in-process, seeds 0-3, position every
                            # 2nd period) 7.6 -> 6.1 cm RMS, and with its sensor errors off 4.6 -> 0.34 cm.
                            # On PX4 SITL (two flights without, three with) 8.4-8.7 -> 7.3-8.1 cm RMS,
                            # 18.7-19.2 -> 14.5-16.1 cm max
                            # Off-nominal on PX4 SITL with it: rate P 0.7x 8.8 / 19.1 cm (8.9 / 18.8 without it),
                            # SIH_MASS 1.25 9.1 / 18.6. With it the vehicle file's velocity observer at 3 rad/s
                            # instead of 2 flew 6.6-6.9 cm nominal but 14.5 cm and 33.5 deg of tilt with rate P
                            # 0.7x (4 rad/s: 7.2 cm, 20 deg nominal), so the observer stays at 2 rad/s
trajectory:
  type: figure8
  length_m: 2.0             # a: half-extent along x (north), m
  width_m: 1.0              # b: half-extent along y (east), m
  period_s: 10.0            # s per loop
  laps: 2.0                 # loops
  z_m: 0.0                  # depth of the figure (NED, mission frame), m
  ramp_s: 3.0               # loop-rate ramp in and out, s
  yaw_rate: 0.0             # rad/s
limits:
  max_tilt_deg: 35.0
  max_body_rate_rad_s: 5.0
  geofence: {min: [-4.0, -3.0, -4.0], max: [4.0, 3.0, 1.0]}   # m NED box around the arming position
flight:
  takeoff_altitude_m: 1.5   # mission origin 1.5 m above the arming position
  takeoff_duration_s: 5.0
  settle_s: 1.0
  land_speed_m_s: 0.5
  prestream_s: 1.5
