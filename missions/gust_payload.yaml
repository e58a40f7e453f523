# Gust and payload: hover and two short hops on the SIH quadrotor in a (2, 1, 0) m/s wind with 0.8 m/s
# gusts, picking up a 0.2 kg payload (1.0 -> 1.2 kg) at t = 20 s of simulated time (the gusty_sih
# scenario; that is about 13 s into the mission after the pre-stream and take-off). The L1 adaptation
# absorbs the wind drag and the 20 % heavier airframe; the summary reports how much thrust it added
# (thrust_mismatch_absorbed_*). Mission frame: NED metres from the arming position raised by
# flight.takeoff_altitude_m (negative z is up).
name: gust_payload
description: Hover and hops in gusty wind with a 0.2 kg payload picked up mid-flight (SIH quadrotor)
vehicle: px4_sih_quadx      # the controller believes 1.0 kg throughout: the payload is unknown to it
scenario: gusty_sih         # wind (2, 1, 0) m/s + 0.8 m/s gusts, mass 1.0 -> 1.2 kg at t = 20 s
controller: l1              # l1 | l1-paper | l1-onboard | backstepping | pid
rate_hz: 250                # control rate, Hz
trajectory:
  type: setpoints
  filter: {order: 5, bandwidth_rad_s: 2.0}
  setpoints:
    - {t: 0.0, position: [0.0, 0.0, 0.0]}
    - {t: 4.0, position: [1.0, 0.0, 0.0]}    # upwind hop
    - {t: 9.0, position: [1.0, 1.0, -0.5]}
    - {t: 18.0, position: [0.0, 0.0, 0.0]}   # back home after the pick-up
  duration_s: 26.0
  yaw_rate: 0.0
limits:
  max_tilt_deg: 35.0
  max_body_rate_rad_s: 5.0
  geofence: {min: [-3.0, -3.0, -4.0], max: [4.0, 4.0, 1.0]}   # m NED box around the arming position
flight:
  takeoff_altitude_m: 1.0
  takeoff_duration_s: 4.0
  settle_s: 1.0
  land_speed_m_s: 0.5
  prestream_s: 1.5
