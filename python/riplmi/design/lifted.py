"""The exact sampled loop of a gain, independent of any LMI: ``ẋ = A x + B u`` with
``u = F x(tₖ)`` held on ``[tₖ + η, tₖ₊₁ + η)``, periodic ``T``, lifted over one period.

With ``η = m T + r`` (``0 ≤ r < T``) the input over ``[tₖ, tₖ₊₁)`` is ``F x_{k−m−1}`` for its
first ``r`` seconds and ``F x_{k−m}`` after, so ``x_{k+1} = e^{AT} x_k + Γ₁ F x_{k−m−1} +
Γ₂ F x_{k−m}`` with ``Γ₁ = ∫_{T−r}^{T} e^{As} ds B`` and ``Γ₂ = ∫_0^{T−r} e^{As} ds B``: the loop
is stable exactly when the companion matrix of ``(x_k, …, x_{k−m−1})`` has spectral radius below 1.
What a sampled-class design (``riplmi synth --period``) certifies is checked against this.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError
from riplmi._util import checks

__all__ = ["radius", "latency_limit"]

#: The most delayed samples the lifted state holds (``η / T``): its matrix has side ``n (m + 2)``.
MAX_STEPS = 400


def _inputs(A: Any, B: Any, F: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A, B, F = checks.matrix("A", A), checks.matrix("B", B), checks.matrix("F", F)
    n, m = A.shape[0], B.shape[1]
    if A.shape != (n, n):
        raise RiplmiError(f"A: must be square, got {A.shape}")
    if B.shape[0] != n:
        raise RiplmiError(f"B: must have {n} rows, got {B.shape}")
    if F.shape != (m, n):
        raise RiplmiError(f"F: must be {m} x {n}, got {F.shape}")
    return A, B, F


def _held(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``e^{At}`` and ``∫₀ᵗ e^{As} ds B``, from one exponential of ``[[A, B], [0, 0]] t``."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * t, B * t
    E = np.array(_native.expm(M))
    return E[:n, :n], E[:n, n:]


def radius(A: Any, B: Any, F: Any, period: float, latency: float) -> float:
    """The spectral radius of the lifted loop (module doc): below 1 exactly when it is stable."""
    A, B, F = _inputs(A, B, F)
    T = checks.number("period", period, gt=0.0)
    eta = checks.number("latency", latency, ge=0.0)
    steps = math.floor(eta / T + 1e-12)
    if steps > MAX_STEPS:
        raise RiplmiError(f"latency: at most {MAX_STEPS} periods ({MAX_STEPS * T:g} s), got {eta:g} s")
    r = max(eta - steps * T, 0.0)
    n = A.shape[0]
    Phi, G_all = _held(A, B, T)
    _, G2 = _held(A, B, T - r)  # ∫₀^{T−r}
    G1 = G_all - G2  # ∫_{T−r}^{T}
    k = steps + 2
    L = np.zeros((n * k, n * k))
    L[:n, :n] = Phi
    L[:n, n * steps:n * (steps + 1)] += G2 @ F
    L[:n, n * (steps + 1):] += G1 @ F
    for i in range(1, k):
        L[n * i:n * (i + 1), n * (i - 1):n * i] = np.eye(n)
    return float(np.max(np.abs(np.linalg.eigvals(L))))


def latency_limit(A: Any, B: Any, F: Any, period: float, *, upper: float, points: int = 100,
                  resolution: float | None = None) -> float | None:
    """The first latency in ``[0, upper]`` at which the lifted loop is not stable: scanned on
    ``points`` equal steps, then bisected to ``resolution`` (default ``upper · 1e-5``); None when
    it is stable on the whole scan, 0.0 when not even at ``η = 0``."""
    upper = checks.number("upper", upper, gt=0.0)
    points = checks.integer("points", points, ge=2, le=10000)
    res = checks.number("resolution", resolution, gt=0.0, none=True) or upper * 1e-5
    stable = lambda eta: radius(A, B, F, period, eta) < 1.0  # noqa: E731
    if not stable(0.0):
        return 0.0
    lo = 0.0
    for i in range(1, points + 1):
        eta = upper * i / points
        if not stable(eta):
            hi = eta
            while hi - lo > res:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if stable(mid) else (lo, mid)
            return hi
        lo = eta
    return None
