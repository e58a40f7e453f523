"""Linear-system helpers: exact zero-order-hold discretisation and the sampled-data matrices of (63).

Pure numpy/scipy; shapes are given in each docstring.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of x' = A x + B u with u held over [k Ts, (k+1) Ts).

    A: (n, n), B: (n, m), Ts > 0 in s. Returns (Ad, Bd) with Ad = e^{A Ts}, Bd = int_0^Ts e^{A s} ds B,
    computed from one matrix exponential of the augmented matrix [[A, B], [0, 0]] (Van Loan).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    n, m = A.shape[0], B.shape[1]
    if Ts <= 0 or not np.isfinite(Ts):
        raise ValueError(f"Ts must be a positive finite time, got {Ts}")
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def phi(A: np.ndarray, Ts: float) -> np.ndarray:
    """Phi(Ts) = A^{-1} (e^{A Ts} - I) of (63), computed without inverting A (valid for singular A).

    A: (n, n); returns (n, n).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    _, Bd = zoh(A, np.eye(A.shape[0]), Ts)
    return Bd
