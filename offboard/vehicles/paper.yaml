# Table I's NOMINAL quadrotor: what the controller believes (the true plant differs, see the
# paper_table1 scenario). SI units, PX4 frames.
name: paper
description: Table I nominal quadrotor (m^ = 0.45/0.8 kg, J^ = J/1.4, f^(v) = -0.18 v)
mass_kg: 0.5625                          # m^ = m / 0.8
inertia: [0.0048571, 0.0048571, 0.008]   # diag(J^) = diag(6.8, 6.8, 11.2) 1e-3 / 1.4, kg m^2
drag_accel_per_mps: [0.18, 0.18, 0.18]   # f^(v) = -0.18 v (half the true drag), 1/s
thrust_min_n: 0.5                        # Remark 1: T >= T_min > 0
thrust_max_n: 18.0                       # the law never commands more
thrust_model:                            # newtons <-> PX4 normalized thrust, used only on MAVLink
  type: linear                           # thrust_n = thrust_max_n * u
  thrust_max_n: 20.0                     # full-scale thrust the companion assumes
