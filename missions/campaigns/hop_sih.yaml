# A short hop on PX4 SITL's SIH quadrotor for campaigns that must run fast (tiny, CI): 0.5 m north and
# 0.3 m up at t = 0.5 s, held to the end. The gains are those of missions/square.yaml (tuned for PX4's
# rate loop) at the time this file was written; envelope_sih flies missions/figure8.yaml itself so that
# it follows that mission's gains. Mission frame: NED metres from the arming position raised by
# flight.takeoff_altitude_m (negative z is up).
name: hop_sih
description: 0.5 m hop on the SIH quadrotor, 6 s (campaign test mission)
vehicle: px4_sih_quadx
scenario: px4_sih_quadx
controller: l1
rate_hz: 250
gains:
  A_x: -1.3
  A_v: -2.0
  A_t: -8.0
  A_r: -60.0
  a_wz: -3.0
  dv_num: 1393.4
  dv_den: [33.6, 375.9, 0.0]
  d_omega: 56.0
  bias_compensation: true
trajectory:
  type: setpoints
  filter: {order: 5, bandwidth_rad_s: 2.0}
  setpoints:
    - {t: 0.0, position: [0.0, 0.0, 0.0]}
    - {t: 0.5, position: [0.5, 0.0, -0.3]}
  duration_s: 6.0
  yaw_rate: 0.0
limits:
  max_tilt_deg: 35.0
  max_body_rate_rad_s: 5.0
  geofence: {min: [-3.0, -3.0, -4.0], max: [3.0, 3.0, 1.0]}
flight:
  takeoff_altitude_m: 1.0
  takeoff_duration_s: 4.0
  settle_s: 1.0
  land_speed_m_s: 0.5
  prestream_s: 1.5
