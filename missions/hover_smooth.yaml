# Smooth hover: the hover mission's flight with gains that trade tracking for a calm attitude.
# Take off to 1 m above the arming position, hold the mission origin for 10 s, land, like missions/hover.yaml,
# but with the position loop, the velocity loop and the adaptation's filter slowed so that the vehicle tilts
# about as little as PX4's own position controller does (for a camera, or an airframe that must not rock):
#   offboard fly missions/hover_smooth.yaml --connect udpin:0.0.0.0:14540
# Why it cannot have both: the hover's error is EKF2's wander (its position and velocity estimate move by
# centimetres at 0.2-2 Hz). Holding the *estimate* within 5 cm means moving the vehicle as the estimate
# moves, and that needs tilt. docs/rate-loop.md gives the trade measured on PX4 SITL SIH and on the twin.
# Positions are NED metres relative to the mission origin = arming position raised by
# flight.takeoff_altitude_m (negative z is up).
name: hover_smooth
description: Take off to 1 m, hover 10 s at the mission origin with a calm attitude, land
vehicle: px4_sih_quadx      # nominal airframe (offboard/vehicles/NAME.yaml); --vehicle overrides
scenario: px4_sih_quadx     # true plant for `offboard simulate` and the built-in emulator; --scenario overrides
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate: telemetry is requested at this rate and each sample is answered
gains:                      # tuned for PX4's rate loop, not Table I's (see offboard/vehicles/px4_sih_quadx.yaml:
                            # PX4 answers a rate step after ~46 ms of dead time with a ~48 ms lag, 63 % at ~100 ms)
  A_x: -0.5                 # (8) position error pole, 1/s: half the hover mission's
  A_v: -1.0                 # (13) velocity error pole, 1/s (hover: -1.5)
  A_t: -8.0                 # (23) thrust-vector error pole, 1/s: as in missions/hover.yaml (this loop closes
                            # through PX4's ~0.1 s rate loop; `offboard design` bounds it, see that file)
  A_r: -60.0                # (30), a_wz (31), d_omega (34): used by the onboard law only (Table I)
  a_wz: -3.0
  dv_num: 900.0             # (15)-(17) C^_v = 900 / (s^3 + 61 s^2 + 960 s + 900) with kappa^_v = 1/kg:
  dv_den: [61.0, 960.0, 0.0]  # one slow pole at 1 rad/s and two fast ones at 30 rad/s (the hover's slow pole
                            # is at 3.5 rad/s): the adaptation follows the estimate's wander up to ~1 rad/s only.
                            # On the twin (offboard simulate, seeds 0-3; RMS / max cm, max estimated tilt):
                            # the hover's gains 4.0 / 8.4, 5.8 deg; slow pole 1.5: 5.8 / 12.2, 4.2 deg; 1.0:
                            # 6.9 / 13.7, 3.5 deg; 1.0 with A_x -0.5, A_v -1.0 (these): 7.7 / 14.3, 2.9 deg.
                            # Slower still (0.8 rad/s, or A_x -0.4 / A_v -0.8): 2.8-2.9 deg for 8-9 cm, so the
                            # trade flattens here. On PX4 SITL SIH (revisions 14f31f4 and c3fe0fc): these gains
                            # 10.4-10.7 / 17.9-19.3 cm, 2.7-3.3 deg (SIH_MASS 1.25: 12.5-14.6 / 23.6-25.0, 2.6-3.4
                            # deg: the slow filter absorbs the mass error slowly); slow pole 1.3 with A_x -0.6, A_v -1.2
                            # (one flight each):
                            # 7.6 / 12.1, 3.5 deg (mass 1.25: 10.4 / 16.6, 3.1 deg); the hover's gains 4.2 /
                            # 10.3, 8.0 deg. PX4's own position controller on the same flight plan
                            # (bench/px4_position_hover.py, four flights): 22.1-24.8 / 37-47 cm, 2.9-3.0 deg
  d_omega: 56.0
  bias_compensation: true   # feed e^{-A_v Ts} sigma^ to the filter: no sampling sag (docs/paper-readings.md)
  vertical:                 # the down axis's own gains: its loop closes through the collective thrust (SIH_T_TAU
                            # 0.05 s), not through PX4's ~0.1 s rate loop, so it can be faster than x and y
    A_x: -1.5               # (8), 1/s
    A_v: -3.0               # (13), 1/s
    A_t: -20.0              # (23), 1/s
    dv_num: 18280.0         # (15)-(17): Table I's C^_v (poles 26-35 rad/s) on the down axis
    dv_den: [96.0, 3069.0, 0.0]
                            # `offboard design`: z stable with a gain margin x3.7-3.9 (11 dB) and a delay margin
                            # of 78-83 ms at 50-250 Hz (A_x -2, A_v -4: 44 ms; A_x -3, A_v -4, A_t -20 with the
                            # filter at half bandwidth: unstable, and the twin diverges). On the twin the height
                            # error against the estimate drops from 4.3 to 2.0 cm RMS (seeds 1-3); on PX4 SITL from
                            # 3.5 to 1.0 cm (one flight each)
estimator:                  # overrides the vehicle file's observer for this flight (offboard/vehicles/px4_sih_quadx.yaml)
  velocity_bias_bandwidth_rad_s: 8.0   # rad/s. Holding still, EKF2's velocity bias is slow (its attitude error,
                            # seconds) and its velocity and position agree at high frequency, so the law may take
                            # the position's derivative up to 8 rad/s: PX4 SITL hover 5.8-6.5 cm RMS over five
                            # flights (nominal, SIH_MASS 1.25, rate P 0.7x / 1.3x) against 11.7 at 1 rad/s and
                            # 8.4 at 4 (the vehicle's default is 2). Not for manoeuvres: figure8 at 8 rad/s
                            # oscillated (tilt 35 deg)
trajectory:
  type: hover               # hold `position` for `duration_s`
  position: [0.0, 0.0, 0.0] # m, mission frame
  duration_s: 10.0          # s of mission after take-off and settling
  filter: {order: 5, bandwidth_rad_s: 2.0}   # reference smoothing (5th-order, rad/s)
  yaw_rate: 0.0             # rad/s commanded yaw rate (omega_zd of (31))
limits:                     # the daemon's failsafe envelope (exceeding it -> stop commanding, PX4 Hold)
  max_tilt_deg: 35.0        # measured tilt
  max_body_rate_rad_s: 4.0  # measured |rate| per axis; commanded rates are clamped to it
  geofence: {min: [-3.0, -3.0, -3.0], max: [3.0, 3.0, 1.0]}   # m NED box around the arming position
                            # (no floor while landing: EKF2's height drifts; touchdown ends the descent)
  max_position_error_m: 1.5 # |x - x_ref| during the mission (vs the estimate): past it, stop (safe action)
  warn_position_error_m: 0.5  # past it, a WARNING in the events (once per excursion)
flight:                     # the legs `offboard fly` adds around the trajectory
  takeoff_altitude_m: 1.0   # climb above the arming position: the mission origin
  takeoff_duration_s: 4.0   # s of C^4 climb
  settle_s: 1.0             # s holding the first mission point before the mission clock starts
  land_speed_m_s: 0.5       # descent speed after the mission
  prestream_s: 1.5          # s of setpoints streamed before asking for OFFBOARD (PX4 needs about 1 s)
