"""Linear-system helpers: exact zero-order-hold discretisation and the sampled-data matrices of (63).

Pure numpy/scipy; shapes are given in each docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky, expm, matrix_balance, solve_continuous_lyapunov, solve_triangular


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


# ------------------------------------------------------------------------------------------------------
# State-space realisations and their algebra (used by the design report, offboard.control.design)
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StateSpace:
    """A continuous-time realisation G(s) = C (sI - A)^-1 B + D.

    A: (n, n), B: (n, m), C: (p, n), D: (p, m); n may be 0 (a static gain). Arrays are copied to float.
    ``G1 @ G2`` is the product G1(s) G2(s) (G2 acts first), ``G1 + G2`` / ``G1 - G2`` the parallel sum,
    ``-G`` the negation; ``G.scaled_left(K)`` is K G(s) and ``G.scaled_right(K)`` is G(s) K.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        C = np.asarray(self.C, dtype=float)
        D = np.asarray(self.D, dtype=float)
        if D.ndim != 2:
            raise ValueError(f"D must be 2-D, got shape {D.shape}")
        p, m = D.shape
        n = A.shape[0] if A.size else 0
        A = A.reshape(n, n)
        B = B.reshape(n, m)
        C = C.reshape(p, n)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)

    @staticmethod
    def static(K: np.ndarray) -> StateSpace:
        """The constant gain K (p, m) with no state."""
        K = np.atleast_2d(np.asarray(K, dtype=float))
        p, m = K.shape
        return StateSpace(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), K)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """(p, m): outputs, inputs."""
        return self.D.shape

    def __matmul__(self, other: StateSpace) -> StateSpace:
        """self(s) @ other(s): the series connection u -> other -> self."""
        if self.shape[1] != other.shape[0]:
            raise ValueError(f"cannot multiply {self.shape} by {other.shape}")
        n1, n2 = other.n_states, self.n_states
        A = np.zeros((n1 + n2, n1 + n2))
        A[:n1, :n1] = other.A
        A[n1:, :n1] = self.B @ other.C
        A[n1:, n1:] = self.A
        B = np.vstack([other.B, self.B @ other.D])
        C = np.hstack([self.D @ other.C, self.C])
        return StateSpace(A, B, C, self.D @ other.D)

    def __add__(self, other: StateSpace) -> StateSpace:
        if self.shape != other.shape:
            raise ValueError(f"cannot add {self.shape} and {other.shape}")
        return StateSpace(
            block_diag_(self.A, other.A),
            np.vstack([self.B, other.B]),
            np.hstack([self.C, other.C]),
            self.D + other.D,
        )

    def __neg__(self) -> StateSpace:
        return StateSpace(self.A, self.B, -self.C, -self.D)

    def __sub__(self, other: StateSpace) -> StateSpace:
        return self + (-other)

    def scaled_left(self, K: np.ndarray) -> StateSpace:
        """K G(s); K (q, p)."""
        K = np.atleast_2d(np.asarray(K, dtype=float))
        return StateSpace(self.A, self.B, K @ self.C, K @ self.D)

    def scaled_right(self, K: np.ndarray) -> StateSpace:
        """G(s) K; K (m, q)."""
        K = np.atleast_2d(np.asarray(K, dtype=float))
        return StateSpace(self.A, self.B @ K, self.C, self.D @ K)

    def times_s(self) -> StateSpace:
        """s G(s) for a strictly proper G (D = 0): the realisation (A, B, C A, C B)."""
        if np.any(self.D != 0):
            raise ValueError("s G(s) is improper when D != 0")
        return StateSpace(self.A, self.B, self.C @ self.A, self.C @ self.B)

    def poles(self) -> np.ndarray:
        """Eigenvalues of A (rad/s), sorted by real part then imaginary part."""
        if self.n_states == 0:
            return np.zeros(0, dtype=complex)
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]

    def is_stable(self) -> bool:
        """True when A is Hurwitz (all poles in the open left half-plane)."""
        return self.n_states == 0 or bool(np.max(np.linalg.eigvals(self.A).real) < 0)

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        """G(j w) for the frequencies w (k,) in rad/s; returns (k, p, m) complex."""
        w = np.atleast_1d(np.asarray(w, dtype=float))
        n = self.n_states
        if n == 0:
            return np.broadcast_to(self.D.astype(complex), (w.size,) + self.shape).copy()
        M = 1j * w[:, None, None] * np.eye(n)[None] - self.A[None]
        X = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (w.size,) + self.B.shape))
        return self.C[None] @ X + self.D[None]

    def dcgain(self) -> np.ndarray:
        """G(0) (p, m); A must be invertible."""
        if self.n_states == 0:
            return self.D.copy()
        return self.D - self.C @ np.linalg.solve(self.A, self.B)


def block_diag_(*mats: np.ndarray) -> np.ndarray:
    """Block-diagonal matrix of 2-D arrays that may have zero rows or columns."""
    mats = [np.atleast_2d(np.asarray(M, dtype=float)) if np.size(M) else np.zeros(np.shape(M)) for M in mats]
    rows = sum(M.shape[0] for M in mats)
    cols = sum(M.shape[1] for M in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for M in mats:
        out[r : r + M.shape[0], c : c + M.shape[1]] = M
        r += M.shape[0]
        c += M.shape[1]
    return out


def ss_blockdiag(*systems: StateSpace) -> StateSpace:
    """diag(G1(s), G2(s), ...): inputs and outputs stacked in order."""
    return StateSpace(
        block_diag_(*[g.A for g in systems]),
        block_diag_(*[g.B for g in systems]),
        block_diag_(*[g.C for g in systems]),
        block_diag_(*[g.D for g in systems]),
    )


# ------------------------------------------------------------------------------------------------------
# L1 norm of a stable LTI system
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class L1NormResult:
    """The L1 (induced L_inf -> L_inf) norm of a stable system and how it was computed.

    value: max_i sum_j (|D_ij| + int_0^inf |g_ij(t)| dt), g(t) = C e^{At} B (dimensionless gain, in the
        system's units).
    error_estimate: bound-like estimate of |value - exact|: the difference between the grid used and the
        grid with twice the step, plus the tail bound beyond the horizon.
    per_row: (p,) the row sums (the norm of each output channel).
    horizon_s: the integration horizon (s), chosen so that a Lyapunov bound on the tail is below tol/10.
    step_s: the smallest grid step used (s), set by the fastest pole.
    impulse_per_row: (p,) the row sums without the feed-through |D| (what an impulse() call integrates).
    n_points: grid points used.
    """

    value: float
    error_estimate: float
    per_row: np.ndarray
    horizon_s: float
    step_s: float
    impulse_per_row: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_points: int = 0

    @property
    def impulse_value(self) -> float:
        """max over rows of the impulse-response part only (feed-through D ignored)."""
        return float(np.max(self.impulse_per_row)) if self.impulse_per_row.size else 0.0


def _abs_integral(g: np.ndarray, F: np.ndarray, h: np.ndarray) -> np.ndarray:
    """int |g| over a grid, given g (k+1, p, m), its primitive F (F' = g, same shape) and steps h (k,).

    Between two samples where g keeps its sign the integral of |g| is |F(t1) - F(t0)| exactly. Where g
    changes sign, F is interpolated by the cubic Hermite polynomial through (F, g) at both ends, the
    crossing s* is the root of its derivative (bisection; one root exists in (0, 1)), and the interval
    contributes |F(s*) - F0| + |F1 - F(s*)|. Returns (p, m).
    """
    dF = F[1:] - F[:-1]
    total = np.abs(dF).sum(axis=0)
    g0, g1 = g[:-1], g[1:]
    cross = (g0 * g1) < 0
    if not np.any(cross):
        return total
    idx = np.nonzero(cross)
    hk = h[idx[0]]
    a = dF[idx]
    G0 = hk * g0[idx]
    G1 = hk * g1[idx]
    # Hermite: F(s) = F0 + G0 s + (3a - 2 G0 - G1) s^2 + (G0 + G1 - 2a) s^3, s in [0, 1]
    c2 = 3 * a - 2 * G0 - G1
    c3 = G0 + G1 - 2 * a
    lo = np.zeros_like(a)
    hi = np.ones_like(a)
    s0 = np.sign(G0)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        q = G0 + 2 * c2 * mid + 3 * c3 * mid * mid  # dF/ds
        same = np.sign(q) == s0
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    s = 0.5 * (lo + hi)
    Fs = G0 * s + c2 * s * s + c3 * s**3  # F(s*) - F0
    contrib = np.abs(Fs) + np.abs(a - Fs)
    corr = np.zeros_like(total)
    np.add.at(corr, (idx[1], idx[2]), contrib - np.abs(a))
    return total + corr


def _coarse(g: np.ndarray, F: np.ndarray, h: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """The same integral on the grid with every other point of each uniform segment dropped (step 2h).

    seg (k,): segment id of each interval; every segment has an even number of intervals.
    """
    keep = np.zeros(g.shape[0], dtype=bool)
    keep[0] = True
    ends = np.arange(1, g.shape[0])  # end point of each interval
    first = np.concatenate([[True], seg[1:] != seg[:-1]])
    start = np.maximum.accumulate(np.where(first, np.arange(seg.size), 0))  # first interval of the segment
    keep[ends[(np.arange(seg.size) - start) % 2 == 1]] = True
    kidx = np.nonzero(keep)[0]
    t = np.concatenate([[0.0], np.cumsum(h)])
    return _abs_integral(g[kidx], F[kidx], np.diff(t[kidx]))


def l1_norm(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray | None = None,
    tol: float = 1e-6,
    *,
    points_per_radian: float = 25.0,
    max_points: int = 2_000_000,
) -> L1NormResult:
    """L1 norm of the stable system (A, B, C, D): max_i sum_j (|D_ij| + int_0^inf |g_ij(t)| dt).

    A: (n, n) Hurwitz, B: (n, m), C: (p, n), D: (p, m) or None (zero). ``tol`` is the absolute accuracy
    aimed at (same units as the norm).

    Method. The impulse response g(t) = C x(t), x(t) = e^{At} B (n, m), is stepped exactly on a grid by
    repeated multiplication with Phi = e^{A h} (one expm per uniform segment). Its primitive
    F(t) = C A^-1 x(t) (F' = g, F(inf) = 0) comes for free, so the integral of |g| is exact between
    sign changes of g; only intervals with a sign change are approximated (cubic Hermite, see
    :func:`_abs_integral`). The step is chosen per segment from the fastest pole still "alive"
    (e^{Re(lambda) t} > 1e-18): h = 1 / (points_per_radian |lambda|), so fast poles (e.g. 10^4 rad/s)
    and slow ones (0.5 rad/s) coexist cheaply. The horizon is extended until the Lyapunov tail bound
    int_T^inf |c_i' e^{As} x_j(T)| ds <= 2 lambda_max(P) ||c_i||_{P^-1} ||x_j(T)||_P
    (A'P + PA = -I) is below tol / 10. The error estimate is the difference to the same computation on
    the grid with every other point dropped, plus the tail bound; if it exceeds tol the grid is refined
    (up to 4 times).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float)) if np.size(A) else np.zeros((0, 0))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1) if n else np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    if D is None:
        D = np.zeros((C.shape[0], B.shape[1]))
    D = np.atleast_2d(np.asarray(D, dtype=float))
    p, m = D.shape
    absD = np.abs(D).sum(axis=1)
    if n == 0 or not np.any(B) or not np.any(C):
        return L1NormResult(float(absD.max()) if p else 0.0, 0.0, absD, 0.0, 0.0, np.zeros(p), 0)
    B = B.reshape(n, m)
    C = C.reshape(p, n)
    if not np.all(np.isfinite(A)) or not np.all(np.isfinite(B)) or not np.all(np.isfinite(C)):
        raise ValueError("l1_norm: non-finite system matrices")
    ev = np.linalg.eigvals(A)
    if np.max(ev.real) >= 0:
        raise ValueError(f"l1_norm: A is not Hurwitz (max Re(eig) = {np.max(ev.real):.3g})")

    # balance A for accurate matrix exponentials: A_b = T^-1 A T, B_b = T^-1 B, C_b = C T
    Ab, Tb = matrix_balance(A, permute=False, separate=False)
    Bb = np.linalg.solve(Tb, B)
    Cb = C @ Tb
    CAinv = np.linalg.solve(Ab.T, Cb.T).T  # C A^-1 (p, n)

    # Lyapunov tail bound ingredients
    P = solve_continuous_lyapunov(Ab.T, -np.eye(n))
    P = 0.5 * (P + P.T)
    lam_max = float(np.max(np.linalg.eigvalsh(P)))
    L = cholesky(P, lower=True)  # P = L L'
    c_norm = np.linalg.norm(solve_triangular(L, Cb.T, lower=True), axis=0)  # ||c_i||_{P^-1} (p,)
    tail_gain = 2.0 * lam_max * c_norm

    re = -ev.real
    mag = np.abs(ev)
    alive_log = 41.4  # e^{-41.4} = 1e-18: a mode is dead once e^{Re(lambda) t} is below this
    breaks = np.unique(alive_log / re)

    def run(ppr: float):
        t = 0.0
        x = Bb.copy()
        gs = [(Cb @ x)[None]]
        Fs = [(CAinv @ x)[None]]
        hs: list[np.ndarray] = []
        segs: list[np.ndarray] = []
        h_min = np.inf
        sid = 0
        npts = 1
        while True:
            alive = re * t < alive_log
            lam = mag[alive].max() if np.any(alive) else mag.min()
            h = 1.0 / (ppr * lam)
            nxt = breaks[breaks > t * (1 + 1e-12)]
            chunk = 1024
            if nxt.size and (nxt[0] - t) <= chunk * h:
                k = max(2, int(np.ceil((nxt[0] - t) / h)))
                k += k % 2
                h = (nxt[0] - t) / k
            else:
                k = chunk
            h_min = min(h_min, h)
            Phi = expm(Ab * h)
            # powers Phi^1..Phi^K, then blocks of K steps at once
            K = min(k, 64)
            pw = np.empty((K, n, n))
            pw[0] = Phi
            for j in range(1, K):
                pw[j] = Phi @ pw[j - 1]
            done = 0
            while done < k:
                kk = min(K, k - done)
                X = pw[:kk] @ x  # (kk, n, m)
                gs.append(np.einsum("pn,knm->kpm", Cb, X))
                Fs.append(np.einsum("pn,knm->kpm", CAinv, X))
                x = X[-1]
                done += kk
            hs.append(np.full(k, h))
            segs.append(np.full(k, sid))
            sid += 1
            t += k * h
            npts += k
            xn = np.linalg.norm(L.T @ x, axis=0)  # ||x_j(T)||_P (m,)
            tail = tail_gain * xn.sum()  # (p,)
            if tail.max() <= tol / 10 or npts > max_points:
                break
        g = np.concatenate(gs)
        F = np.concatenate(Fs)
        h_all = np.concatenate(hs)
        seg_all = np.concatenate(segs)
        fine = _abs_integral(g, F, h_all)
        coarse = _coarse(g, F, h_all, seg_all)
        return fine, coarse, tail, t, h_min, npts

    ppr = points_per_radian
    for _ in range(5):
        fine, coarse, tail, horizon, h_min, npts = run(ppr)
        rows = fine.sum(axis=1)
        err_rows = np.abs(fine - coarse).sum(axis=1) + tail
        if err_rows.max() <= tol or npts > max_points:
            break
        ppr *= 2.0
    per_row = absD + rows
    i = int(np.argmax(per_row))
    return L1NormResult(
        value=float(per_row[i]),
        error_estimate=float(err_rows.max()),
        per_row=per_row,
        horizon_s=float(horizon),
        step_s=float(h_min),
        impulse_per_row=rows,
        n_points=int(npts),
    )


def l1_norm_ss(G: StateSpace, tol: float = 1e-6) -> L1NormResult:
    """:func:`l1_norm` of a :class:`StateSpace`."""
    return l1_norm(G.A, G.B, G.C, G.D, tol=tol)


def bandwidth_3db(
    G: StateSpace,
    channel: tuple[int, int] | None = None,
    w_min: float | None = None,
    w_max: float | None = None,
) -> float:
    """Lowest frequency (rad/s) at which the gain falls 3 dB below its DC value.

    channel None: the largest singular value sigma_max(G(jw)) against sigma_max(G(0));
    channel (i, j): |G_ij(jw)| against |G_ij(0)|. The search scans a log grid between w_min and w_max
    (default: 1e-3 x the slowest and 1e3 x the fastest pole) and refines the first crossing by
    bisection to a relative 1e-10. Returns inf when the gain never falls that low, nan when the DC
    gain is zero.
    """
    poles = np.abs(G.poles())
    poles = poles[poles > 0]
    lo = w_min if w_min is not None else (1e-3 * poles.min() if poles.size else 1e-3)
    hi = w_max if w_max is not None else (1e3 * poles.max() if poles.size else 1e3)

    def gain(w: np.ndarray) -> np.ndarray:
        R = G.freqresp(w)
        if channel is None:
            return np.linalg.svd(R, compute_uv=False)[:, 0]
        return np.abs(R[:, channel[0], channel[1]])

    dc = float(gain(np.array([0.0]))[0])
    if not dc > 0:
        return float("nan")
    target = dc / np.sqrt(2.0)
    w = np.geomspace(lo, hi, 2000)
    gw = gain(w)
    below = np.nonzero(gw < target)[0]
    if below.size == 0:
        return float("inf")
    k = below[0]
    if k == 0:
        return float(w[0])
    a, b = w[k - 1], w[k]
    for _ in range(80):
        mid = np.sqrt(a * b)
        if gain(np.array([mid]))[0] < target:
            b = mid
        else:
            a = mid
        if b / a - 1 < 1e-10:
            break
    return float(np.sqrt(a * b))
