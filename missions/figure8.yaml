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
