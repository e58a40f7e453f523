# Square: four 1.5 m legs at the take-off altitude, each corner a smoothed set point.
# Set points x_C (mission frame: NED metres from the mission origin = arming position raised by
# flight.takeoff_altitude_m; negative z is up) are filtered by a 5th-order critically damped filter into
# a C^4 reference x_T, so each leg starts and ends at rest.
name: square
description: 1.5 m square at take-off altitude, 4 s per corner, Table I airframe
vehicle: paper              # nominal airframe (offboard/vehicles/NAME.yaml); --vehicle overrides
scenario: paper_table1      # true plant for simulate / built-in emulator (fly uses its _ground variant)
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate, Hz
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
