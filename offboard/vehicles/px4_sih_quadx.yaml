# PX4 SITL's SIH quadrotor (make px4_sitl sihsim_quadx): 1 kg, 4 x 5 N, linear thrust in the normalized
# command (THR_MDL_FAC = 0). SI units, PX4 frames.
name: px4_sih_quadx
description: PX4 SIH quadrotor (SIH_MASS 1 kg, SIH_T_MAX 5 N per rotor)
mass_kg: 1.0
inertia: [0.025, 0.025, 0.030]           # SIH_IXX, SIH_IYY, SIH_IZZ, kg m^2
drag_accel_per_mps: [1.0, 1.0, 1.0]      # SIH_KDV = 1 N/(m/s) at 1 kg
thrust_min_n: 1.0
thrust_max_n: 19.0
thrust_model:
  type: linear                           # 0.49 hovers in SIH: 9.81 / 20
  thrust_max_n: 20.0                     # 4 x SIH_T_MAX
