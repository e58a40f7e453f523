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
gains:                      # tuned for PX4's rate loop, not Table I's (see offboard/vehicles/px4_sih_quadx.yaml:
                            # PX4 answers a rate step after ~46 ms of dead time with a ~48 ms lag, 63 % at ~100 ms)
  A_x: -1.5                 # (8) position error pole, 1/s: the outer loop, 5x slower than the A_t loop; faster
                            # than hover's -1.3: the gusts need a stiffer position loop more than a quiet hover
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
                            # still below the 8 rad/s A_t loop. The gusts and the payload are compensated within
                            # this bandwidth: 0.45x holds 5.6-6.6 cm RMS here (simulated, 50-250 Hz), hover's
                            # quieter 0.35x 9-10 cm
  d_omega: 56.0
  bias_compensation: true   # feed e^{-A_v Ts} sigma^ to the filter: no sampling sag (docs/paper-readings.md)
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
