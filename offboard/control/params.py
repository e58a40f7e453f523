"""Parameters of the control laws as data: the nominal model the controller believes and its gains.

Defaults are Table I of the paper (SI units). ``A_*`` gains are scalars multiplying I (Table I's form).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .types import GRAVITY


@dataclass(frozen=True)
class NominalModel:
    """What the controller assumes about the airframe (Table I's hatted values).

    mass_kg: m^ (kg); kappa_v_hat = 1 / m^ (1/kg).
    inertia: (3,) diagonal of J^ (kg m^2); kappa_omega_hat = J^-1.
    drag_accel_per_mps: (3,) d^ with nominal drag f^(v) = -diag(d^) v, an acceleration (1/s).
    thrust_min_n, thrust_max_n: the thrust range the law may command (Remark 1), N.
    """

    mass_kg: float = 0.45 / 0.8
    inertia: tuple[float, float, float] = (6.8e-3 / 1.4, 6.8e-3 / 1.4, 11.2e-3 / 1.4)
    drag_accel_per_mps: tuple[float, float, float] = (0.18, 0.18, 0.18)
    gravity: float = GRAVITY
    thrust_min_n: float = 0.5
    thrust_max_n: float = 15.0

    @property
    def kappa_v_hat(self) -> float:
        return 1.0 / self.mass_kg

    @property
    def kappa_omega_hat(self) -> np.ndarray:
        return np.diag(1.0 / np.asarray(self.inertia, dtype=float))

    @property
    def hover_thrust_n(self) -> float:
        """g / kappa_v_hat: the thrust the nominal model needs to hover (N)."""
        return self.gravity * self.mass_kg

    def drag(self, v: np.ndarray) -> np.ndarray:
        """f^(v), nominal drag acceleration (m/s^2)."""
        return -np.asarray(self.drag_accel_per_mps) * v


AXIS_NAMES = ("x", "y", "z")


@dataclass(frozen=True)
class VerticalGains:
    """The down axis's own A_x, A_v, A_t (1/s) and d_v (dv_num, dv_den of (15)); None keeps the value of
    the horizontal axes. A diagonal A_x, A_v, A_t and a diagonal C_v(s) keep the paper's structure: (8),
    (13), (23) hold axis by axis, and the error system (43) stays Hurwitz when each axis' gains are.

    Why: the horizontal loop closes through the autopilot's rate loop (on PX4 ~0.1 s to 63 %), the vertical
    one through the collective thrust (a motor lag of ~0.05 s), so the vertical loop can be faster.
    """

    A_x: float | None = None
    A_v: float | None = None
    A_t: float | None = None
    dv_num: float | None = None
    dv_den: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("A_x", "A_v", "A_t"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v < 0):
                raise ValueError(f"vertical {name} must be negative (Hurwitz), got {v}")
        if self.dv_num is not None and not (np.isfinite(self.dv_num) and self.dv_num > 0):
            raise ValueError(f"vertical dv_num must be positive, got {self.dv_num}")
        if self.dv_den is not None and (len(self.dv_den) != 3 or not all(np.isfinite(x) and x >= 0
                                                                          for x in self.dv_den)):
            raise ValueError(f"vertical dv_den must be 3 non-negative numbers, got {self.dv_den}")


@dataclass(frozen=True)
class L1Gains:
    """Gains and filters of the L1 backstepping law (Table I).

    A_x, A_v, A_t, A_r, a_wz: Hurwitz gains of (8), (13), (23), (30), (31) (1/s), each times I (A_x, A_v,
        A_t: diag(a, a, a_z) with ``vertical``).
    dv_num, dv_den: d_v(s) = dv_num / (s^3 + dv_den[0] s^2 + dv_den[1] s + dv_den[2]) of (15).
    d_omega: d_w(s) = d_omega / s of (34).
    bias_compensation: feed e^{-A_v Ts} sigma^_v into the thrust filter, removing the steady-state
        adaptation bias (1 - e^{A_v Ts}) sigma_v of the piecewise-constant law at MAVLink rates (see
        docs/paper-readings.md). False gives the paper-literal law.
    reference_feedforward: filter sigma^_v - sigma_r instead of sigma^_v and add sigma_r back after the
        filter, T_d = -(C^_v (sigma^ - sigma_r) + sigma_r) / kappa^, with sigma_r = -D^ v_r - a_r the part of
        sigma_v the reference and the nominal drag give (its derivatives from the reference's jerk and snap):
        a manoeuvre reaches the thrust without C^_v's lag. Not in the paper (whose sigma carries -v_d',
        reference acceleration included, through the filter); False gives the paper's law.
    adaptive: False turns the law into the nonadaptive baseline (sigma from the nominal model).
    max_body_rate: |omega_d| clamp per axis, rad/s.
    max_tilt_deg: the offboard law keeps the thrust vector it asks for (T_d of (16), and T_d' with it) within
        this angle of vertical, deg, as PX4's MPC_TILTMAX_AIR bounds its own position controller's; the
        adaptation and the predictor see the true thrust vector, so nothing winds up. None: no bound.
    vertical: the down axis's own A_x, A_v, A_t, d_v (:class:`VerticalGains`), or None (the same as x, y).
    """

    A_x: float = -1.0
    A_v: float = -3.0
    A_t: float = -30.0
    A_r: float = -60.0
    a_wz: float = -3.0
    dv_num: float = 18280.0
    dv_den: tuple[float, float, float] = (96.0, 3069.0, 0.0)
    d_omega: float = 56.0
    bias_compensation: bool = True
    reference_feedforward: bool = False
    adaptive: bool = True
    max_body_rate: float = 6.0
    max_tilt_deg: float | None = None
    vertical: VerticalGains | None = None

    def __post_init__(self) -> None:
        for name in ("A_x", "A_v", "A_t", "A_r", "a_wz"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v < 0):
                raise ValueError(f"{name} must be negative (Hurwitz), got {v}")
        if not (self.dv_num > 0 and self.d_omega > 0 and self.max_body_rate > 0):
            raise ValueError("dv_num, d_omega and max_body_rate must be positive")
        if self.max_tilt_deg is not None and not (0.0 < self.max_tilt_deg < 90.0):
            raise ValueError(f"max_tilt_deg must be in (0, 90) deg, got {self.max_tilt_deg}")

    def for_axis(self, axis: str) -> L1Gains:
        """The gains one axis ("x", "y" or "z") flies with, as scalars (no ``vertical`` block)."""
        if axis not in AXIS_NAMES:
            raise ValueError(f"axis must be one of {AXIS_NAMES}, got {axis!r}")
        v = self.vertical
        if axis != "z" or v is None:
            return replace(self, vertical=None)
        pick = lambda name: getattr(self, name) if getattr(v, name) is None else getattr(v, name)  # noqa: E731
        return replace(self, A_x=pick("A_x"), A_v=pick("A_v"), A_t=pick("A_t"), dv_num=pick("dv_num"),
                       dv_den=tuple(pick("dv_den")), vertical=None)

    def per_axis(self, name: str) -> np.ndarray:
        """A_x, A_v or A_t per NED axis, (3,) 1/s: the diagonal the law multiplies by."""
        return np.array([getattr(self.for_axis(a), name) for a in AXIS_NAMES], dtype=float)

    @property
    def vertical_differs(self) -> bool:
        """True when the down axis has gains of its own."""
        return self.for_axis("z") != self.for_axis("x")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a controller is built from: the nominal model, gains and the control period."""

    nominal: NominalModel = field(default_factory=NominalModel)
    gains: L1Gains = field(default_factory=L1Gains)
    rate_hz: float = 250.0

    @property
    def Ts(self) -> float:
        return 1.0 / self.rate_hz
