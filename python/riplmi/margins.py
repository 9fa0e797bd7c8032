"""Delay margins of a controller, three ways.

Certified (``dd-loop`` designs only): the bound ``h̄`` on the loop delay that the design's
Lyapunov–Krasovskii certificate covers (every time-varying ``h(t) ∈ [0, h̄]``, docs/dd-loop.md).
As an actuation-delay margin it is ``h̄`` minus the loop's own bound (one control period, the
latency, the jitter and the measurement delay, :func:`riplmi.scenarios.loop_delay_bound`), so it
compares with the measured one.
Predicted: the largest loop delay ``h`` for which the linearised delay system of ``rip-mujoco``,
``ẋ = A x + A1 x(t − τ) + B F x(t − h)``, keeps a negative spectral abscissa (multi-delay
Chebyshev collocation with Newton refinement, in Rust); scanned in steps, then bisected.
Measured: bisection on the loop's actuation delay in MuJoCo until the scenario fails.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from riplmi import _native, closed_loop, systems
from riplmi.scenarios import Scenario

__all__ = ["predicted", "measured", "certified"]


def _abscissa(sys_, F: np.ndarray, h: float) -> float:
    BF = sys_.B @ F
    a, _ = _native.spectral_abscissa_multi(np.ascontiguousarray(sys_.A), [(np.ascontiguousarray(sys_.A1), sys_.tau),
                                                                          (np.ascontiguousarray(BF), h)])
    return a


def predicted(F: np.ndarray, *, tau: float = 2.0, h_max: float = 0.5, step: float = 0.002, tol: float = 1e-4) -> dict[str, Any]:
    """The predicted margin (s) of gain ``F`` on ``rip-mujoco`` (None: unstable at ``h = 0``)."""
    sys_ = systems.get("rip-mujoco", tau=tau)
    F = np.atleast_2d(np.asarray(F, dtype=float))
    a0 = _abscissa(sys_, F, 0.0)
    if a0 >= 0:
        return {"margin": None, "abscissa_at_zero": a0, "note": "unstable without loop delay"}
    lo, h = 0.0, step
    while h <= h_max:
        if _abscissa(sys_, F, h) >= 0:
            hi = h
            while hi - lo > tol:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _abscissa(sys_, F, mid) < 0 else (lo, mid)
            return {"margin": lo, "abscissa_at_zero": a0}
        lo, h = h, h + step
    return {"margin": None, "abscissa_at_zero": a0, "note": f"stable up to h_max = {h_max} s"}


def measured(sc: Scenario, *, h_max: float = 0.2, resolution: float = 0.001) -> dict[str, Any]:
    """The largest actuation delay (a whole number of control periods) at which ``sc`` passes."""
    def passes(h: float) -> bool:
        return closed_loop.run(sc.with_(actuation_delay=h)).passed

    dt_c = 1.0 / sc.control_rate
    res = max(resolution, dt_c)
    snap = lambda h: round(h / dt_c) * dt_c  # noqa: E731
    if not passes(0.0):
        return {"margin": None, "runs": 1, "note": "fails without loop delay"}
    # grow until it fails, then bisect between the last pass and the first failure
    lo, hi, runs = 0.0, snap(0.01), 1
    while hi <= h_max:
        runs += 1
        if not passes(hi):
            break
        lo, hi = hi, snap(2 * hi)
    else:
        return {"margin": None, "runs": runs, "note": f"passes up to {h_max} s"}
    while hi - lo > res + 1e-12:
        mid = snap(0.5 * (lo + hi))
        if mid in (lo, hi):
            break
        runs += 1
        lo, hi = (mid, hi) if passes(mid) else (lo, mid)
    return {"margin": lo, "runs": runs}


def certified(info: dict[str, Any], sc: Scenario) -> dict[str, Any]:
    """The certified margin of a resolved gain (``closed_loop.resolve_gain``'s info) in scenario
    ``sc``: ``loop`` the certified bound ``h̄`` on the total loop delay (None without a loop-delay
    certificate), ``actuation`` the actuation delay it leaves on top of ``sc``'s own loop."""
    from riplmi.scenarios import loop_delay_bound

    h = info.get("loop_delay")
    if h is None:
        return {"loop": None, "actuation": None, "note": "no loop-delay certificate (designed for u = F x(t))"}
    own = loop_delay_bound(sc.with_(actuation_delay=0.0))
    return {"loop": h, "actuation": h - own, "own_loop": own}
