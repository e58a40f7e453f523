"""PX4's control allocation for a multirotor (``control_allocator``: ``ActuatorEffectivenessRotors``,
``ControlAllocationPseudoInverse``, ``ControlAllocationSequentialDesaturation``).

* Effectiveness: rotor i at position p_i (CA_ROTORi_PX/PY/PZ, m, FRD) with thrust axis a_i = (0, 0, -1),
  thrust coefficient CT (CA_ROTORi_CT) and moment ratio KM (CA_ROTORi_KM) gives the column
  ``[CT (p_i x a_i) - CT KM a_i ; CT a_i]`` of the 6 x n matrix (roll, pitch, yaw, Fx, Fy, Fz).
* Mix: its pseudo-inverse, normalized as PX4 does: roll and pitch columns by
  ``sqrt(|col|^2 / (n_nonzero / 2))`` (the larger of the two), yaw by its largest entry, thrust by the
  mean absolute entry; entries below 1e-3 are zeroed. For the SIH quad X this is +-0.707 per motor
  for a unit roll/pitch torque, +-1 for yaw and 1 for collective thrust.
* Desaturation with MC_AIRMODE 0 (the default): mix roll/pitch/thrust; shift along thrust (increase
  only), then along roll, then pitch, each by PX4's two-pass gain; then add yaw, desaturate yaw with
  15 % head-room above the maximum, and thrust again (increase only). Outputs are finally clipped to
  [0, 1] (motor outputs). The torque the motors do not produce is reported so the rate controller can
  stop integrating into the saturation.

Defaults: the SIH quadrotor X of airframe 10040 (rotors at (+-1, +-1) m, KM +-0.05, CT 6.5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from . import jit
from .jit import kernel

__all__ = ["CA_PARAMS", "ControlAllocator", "allocate_into", "rotor_effectiveness", "normalized_mix"]

# PX4 v1.15 airframe 10040_sihsim_quadx: CA_ROTOR_COUNT 4, rotor positions and yaw moment ratios.
CA_PARAMS: dict[str, float] = {
    "CA_ROTOR_COUNT": 4,
    "CA_ROTOR0_PX": 1.0, "CA_ROTOR0_PY": 1.0, "CA_ROTOR0_KM": 0.05, "CA_ROTOR0_CT": 6.5,
    "CA_ROTOR1_PX": -1.0, "CA_ROTOR1_PY": -1.0, "CA_ROTOR1_KM": 0.05, "CA_ROTOR1_CT": 6.5,
    "CA_ROTOR2_PX": 1.0, "CA_ROTOR2_PY": -1.0, "CA_ROTOR2_KM": -0.05, "CA_ROTOR2_CT": 6.5,
    "CA_ROTOR3_PX": -1.0, "CA_ROTOR3_PY": 1.0, "CA_ROTOR3_KM": -0.05, "CA_ROTOR3_CT": 6.5,
    "MC_AIRMODE": 0,
}
INT_PARAMS = ("CA_ROTOR_COUNT", "MC_AIRMODE")


def rotor_effectiveness(params: Mapping[str, float]) -> np.ndarray:
    """(6, n) effectiveness matrix of the rotors described by CA_ROTOR* parameters."""
    n = int(params["CA_ROTOR_COUNT"])
    cols = []
    axis = np.array([0.0, 0.0, -1.0])
    for i in range(n):
        p = np.array([params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"], params.get(f"CA_ROTOR{i}_PZ", 0.0)])
        ct, km = params[f"CA_ROTOR{i}_CT"], params[f"CA_ROTOR{i}_KM"]
        moment = ct * np.cross(p, axis) - ct * km * axis
        cols.append(np.concatenate([moment, ct * axis]))
    return np.array(cols).T


def normalized_mix(effectiveness: np.ndarray) -> np.ndarray:
    """(n, 6) pseudo-inverse of the effectiveness, normalized like ControlAllocationPseudoInverse."""
    mix = np.linalg.pinv(effectiveness)
    nz_r = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
    nz_p = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
    sr = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_r / 2.0)) if nz_r else 1.0
    sp = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_p / 2.0)) if nz_p else 1.0
    scale = np.ones(6)
    scale[0] = scale[1] = max(sr, sp)
    scale[2] = float(mix[:, 2].max())
    for ax in (5, 4, 3):
        col = np.abs(mix[:, ax])
        nz = int(np.sum(col > np.finfo(np.float32).eps))
        scale[ax] = float(col.sum()) / nz if nz else scale[5]
    out = mix.copy()
    if scale[0] > 0:
        out[:, 0] /= scale[0]
        out[:, 1] /= scale[1]
    if scale[2] > 0:
        out[:, 2] /= scale[2]
    if scale[3] > 0:
        out[:, 3:6] /= scale[3:6]
    out[np.abs(out) < 1e-3] = 0.0
    return out


class ControlAllocator:
    """Normalized torque + thrust -> motor commands 0..1 (MC_AIRMODE 0).

    Args:
        params: CA_* / MC_AIRMODE values (missing ones: airframe 10040's).
    """

    def __init__(self, params: Mapping[str, float] | None = None) -> None:
        self.params: dict[str, float] = dict(CA_PARAMS)
        if params:
            self.set_params(params)
        else:
            self._rebuild()
        self.unallocated = [0.0, 0.0, 0.0]

    def set_params(self, params: Mapping[str, float]) -> None:
        for name, v in params.items():
            if name not in CA_PARAMS:
                raise KeyError(name)
            self.params[name] = float(v)
        self._rebuild()

    def _rebuild(self) -> None:
        self.effectiveness = rotor_effectiveness(self.params)
        self.mix = normalized_mix(self.effectiveness)
        self.n = self.mix.shape[0]
        m = self.mix
        # the kernel's arrays: mix rows roll, pitch, yaw, thrust z; which entries take part in the
        # desaturation gains (|v| >= 0.2, as PX4); the effectiveness rows and the normalized torque the
        # allocation produces per unit command (for the unallocated-torque report)
        self.mix_rows = np.ascontiguousarray(np.array([m[:, 0], m[:, 1], m[:, 2], m[:, 5]], dtype=float))
        self.active = np.where(np.abs(self.mix_rows) < 0.2, 0.0, 1.0)
        self.eff_rows = np.ascontiguousarray(self.effectiveness[:3], dtype=float)
        self.eff_n = np.ascontiguousarray((self.effectiveness[:3] @ self.mix[:, :3]).diagonal(), dtype=float)

    def allocate(self, torque: tuple[float, float, float], thrust: float) -> list[float]:
        """Motor commands 0..1 for a normalized torque (3,) and collective thrust 0..1 (thrust_body z = -thrust).

        Also sets :attr:`unallocated` (normalized torque asked minus produced, per axis).
        """
        r, p, y, thr = float(torque[0]), float(torque[1]), float(torque[2]), float(thrust)
        if jit.enabled():  # the compiled kernel (and the compiled kernels it calls) on arrays
            ua, una = np.zeros(self.n), np.zeros(3)
            allocate_into(self.mix_rows, self.active, self.eff_rows, self.eff_n, r, p, y, thr, np.zeros(self.n), ua,
                          una, 0)
            self.unallocated = una.tolist()
            return ua.tolist()
        u, un = [0.0] * self.n, [0.0, 0.0, 0.0]
        allocate_into(self.mix_rows.tolist(), self.active.tolist(), self.eff_rows.tolist(), self.eff_n.tolist(),
                      r, p, y, thr, [0.0] * self.n, u, un, 0)
        self.unallocated = un
        return u


@kernel
def _gain(vec, act, sp, hi):
    """PX4's desaturation gain (ControlAllocationSequentialDesaturation::computeDesaturationGain) along vec,
    over its entries with act != 0 (|v| >= 0.2), for outputs sp in [0, hi]."""
    k_min = 0.0
    k_max = 0.0
    for i in range(len(sp)):
        if act[i] == 0.0:
            continue
        v = vec[i]
        s = sp[i]
        if s < 0.0:
            k = (0.0 - s) / v
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
        if s > hi:
            k = (hi - s) / v
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
    return k_min + k_max


@kernel
def _desaturate(sp, vec, act, hi, increase_only):
    """Shift sp (in place) along vec by PX4's two-pass gain (desaturateActuators)."""
    g = _gain(vec, act, sp, hi)
    if increase_only and g < 0.0:
        return
    if g != 0.0:
        for i in range(len(sp)):
            sp[i] += g * vec[i]
    g = 0.5 * _gain(vec, act, sp, hi)
    if g != 0.0:
        for i in range(len(sp)):
            sp[i] += g * vec[i]


@kernel
def allocate_into(mix, act, eff_rows, eff_n, r, p, y, thrust, sp, u, un, o_un):
    """ControlAllocationSequentialDesaturation with MC_AIRMODE 0 (module docstring): motor commands into u (n,)
    and the unallocated normalized torque into un[o_un:o_un + 3], for the normalized torque (r, p, y) and
    thrust 0..1. mix, act: (4, n) rows roll, pitch, yaw, thrust z; eff_rows (3, n); eff_n (3,); sp: (n,) work
    space. Arrays (compiled) or lists (Python)."""
    n = len(u)
    tz = -thrust
    for i in range(n):
        sp[i] = mix[0][i] * r + mix[1][i] * p + mix[3][i] * tz
    _desaturate(sp, mix[3], act[3], 1.0, True)
    _desaturate(sp, mix[0], act[0], 1.0, False)
    _desaturate(sp, mix[1], act[1], 1.0, False)
    for i in range(n):
        sp[i] = sp[i] + mix[2][i] * y
    _desaturate(sp, mix[2], act[2], 1.15, False)
    _desaturate(sp, mix[3], act[3], 1.0, True)
    for i in range(n):
        u[i] = min(max(sp[i], 0.0), 1.0)
    for k in range(3):
        asked = r if k == 0 else (p if k == 1 else y)
        e = eff_n[k]
        if e != 0.0:
            got = 0.0
            row = eff_rows[k]
            for i in range(n):
                got += row[i] * u[i]
            un[o_un + k] = asked - got / e
        else:
            un[o_un + k] = asked - 0.0
