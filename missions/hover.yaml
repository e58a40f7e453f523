# Hover: take off to 1 m above the arming position, hold the mission origin for 10 s, land.
# The simplest flight, and the first one to try on a new airframe or on PX4 SITL:
#   offboard fly missions/hover.yaml --vehicle px4_sih_quadx --connect udpin:0.0.0.0:14540
# Positions are NED metres relative to the mission origin = arming position raised by
# flight.takeoff_altitude_m (negative z is up).
name: hover
description: Take off to 1 m, hover 10 s at the mission origin, land
vehicle: paper              # nominal airframe (offboard/vehicles/NAME.yaml); --vehicle overrides
scenario: paper_table1      # true plant for `offboard simulate` and the built-in emulator; --scenario overrides
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate: telemetry is requested at this rate and each sample is answered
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
flight:                     # the legs `offboard fly` adds around the trajectory
  takeoff_altitude_m: 1.0   # climb above the arming position: the mission origin
  takeoff_duration_s: 4.0   # s of C^4 climb
  settle_s: 1.0             # s holding the first mission point before the mission clock starts
  land_speed_m_s: 0.5       # descent speed after the mission
  prestream_s: 1.5          # s of setpoints streamed before asking for OFFBOARD (PX4 needs about 1 s)
