"""Body rates that bring the vehicle level: the landing's last centimetres, where the position law is off.

Zero body rates hold the attitude the vehicle has; they do not level it. Fed to PX4's rate loop, a zero
command keeps a tilt of a few degrees, and the thrust along it accelerates the vehicle sideways for as
long as it lasts. This module gives the proportional attitude law that removes the tilt instead (yaw is
left alone): with b = R' e_z the world's down axis seen in the body frame (the third row of R),

    w_xy = k (e_z x b)_xy = k (-b_y, b_x),

which is exponential decay of b_x and b_y at rate k for small tilts (b' = -w x b).
"""

from __future__ import annotations

from .types import rotmat_rows


def leveling_rates(attitude, gain_per_s: float, max_rate: float) -> tuple[float, float, float]:
    """Body rates (p, q, r) in rad/s, FRD, that level the vehicle.

    attitude: quaternion (w, x, y, z), body FRD -> NED (normalised here).
    gain_per_s: k, 1/s: the tilt decays as exp(-k t) through an ideal rate loop.
    max_rate: rad/s; each rate is clamped to +-max_rate.
    A non-finite or zero quaternion gives zero rates (nothing to level against).
    """
    _, _, (b_x, b_y, _) = rotmat_rows(attitude)
    p, q = -gain_per_s * b_y, gain_per_s * b_x
    if not (p == p and q == q):  # NaN
        return 0.0, 0.0, 0.0
    return min(max(p, -max_rate), max_rate), min(max(q, -max_rate), max_rate), 0.0
