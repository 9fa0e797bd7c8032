"""The envelope certificate of a balancing loop: the region and the sector chosen together.

A loop certificate of ``rip-mujoco`` (or of a rig's system) bounds the residual ``ψ`` of MuJoCo's
dynamics in the sector form ``‖ψ‖ ≤ ‖L x‖``, which holds only on a region. The fixed ``L = I``
of the design system holds on a large box and costs the certificate most of the loop's margin
(``docs/loop-analysis.md``). Here the region is the one the certificate itself proves the loop
never leaves, from the scenario's start:

1. on a box ``|xᵢ| ≤ rᵢ``, ``L`` is the sampled matrix sector of ``ψ`` there
   (:func:`riplmi.design.mujoco_system.sector_on`: the weight goes to the coordinates ``ψ`` grows
   with and to their products, ``α`` and ``α θ̇`` on the pendulum, where ``ℓ I`` spreads it over
   all four);
2. the envelope LMI (``loop_envelope``: Jensen's functional, or at order 1 Wirtinger's with the
   box of the augmented ``P̂``, with ``V ≤ 1`` at the constant
   history ``x ≡ x₀`` and ``xᵀPx ≤ 1`` as deep inside the box as it goes) gives the box
   ``√(V(0) (P⁻¹)ᵢᵢ)`` the solution never leaves;
3. when that box lies inside the first, the bound holds all along and the certificate is a proof
   for that start; else the next box is that box, ``GROWTH`` wider, and the sector is found again.

The first box's shape decides the ellipsoid's: the first boxes are fractions of the peaks of the
delay-free linear loop's response from ``x₀`` (a box given first, where there is one: the last
certificate's in a search).

The sector is found on :data:`ITERATION_SAMPLES` samples of each box, and checked on
:data:`CHECK_SAMPLES` of the accepted one; where it fails there, the same box is tried with the
sector widened until it holds. :func:`margin` bisects the largest loop-delay bound with such a
certificate.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._util import cache, checks
from riplmi.design import certificates, mujoco_system

__all__ = ["applies", "at", "certified_at", "margin", "verify", "sector_text", "GROWTH", "MAX_ITERATIONS", "CHECK_SAMPLES", "START_FRACTIONS", "CLASS"]

#: The next box: the certificate's own box, this much wider (a fixed point needs some room).
GROWTH = 1.05
#: Boxes tried for one delay bound before it counts as not certified.
MAX_ITERATIONS = 12
#: Samples of the sector on each box of the iteration (a guess: the accepted box is checked on
#: :data:`CHECK_SAMPLES`, and so is every stored one before its use).
ITERATION_SAMPLES = 1000
#: Samples of the final check of the sector on the accepted box (5× the region search's).
CHECK_SAMPLES = 20000
#: The resolution (s) of :func:`margin`'s search (each probe is a few solves and samplings; the
#: rollout runs whole control periods of 2 ms).
MARGIN_RESOLUTION = 5e-4
#: The delay class and functional of an envelope certificate at order 0 (:func:`at`, through an
#: observer); :func:`margin` names the order of the certificate it found
#: (:func:`riplmi.design.certificates.loop_class`).
CLASS: dict[str, Any] = certificates.loop_class(0)
#: The functional's order of :func:`margin`'s state loop: Jensen's search first, then Wirtinger's
#: (order 1) above it from its box (:func:`_refine`): on ``balance`` 54.0 ms against 51.5 for
#: ``di``, each order-1 solve about 4× an order-0 one (at the analysis settings), so it only
#: refines.
MARGIN_ORDER = 1


#: The first boxes tried, as fractions of the peaks of the linear loop's response from ``x0``
#: (:func:`_peaks`): their shape decides the ellipsoid's, and the box ``1.5 |x₀|`` (too thin in the
#: rates) led it to a box with no solution where these find one (balance's ``di``: 45 ms against
#: 31.7).
START_FRACTIONS = (0.3, 0.6)
#: The linear loop's response: this long, in steps of ``PEAK_STEP``.
PEAK_SPAN, PEAK_STEP = 10.0, 0.005


def _peaks(sys: _native.System, F: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The peaks of ``|xᵢ(t)|`` of the delay-free linear loop ``ẋ = (A + A1 + B F) x`` from ``x0``
    over :data:`PEAK_SPAN` seconds (each at least 1e-3 of ``‖x0‖∞``): the shape of the first
    boxes."""
    Acl = np.asarray(sys.A) + np.asarray(sys.A1) + np.asarray(sys.B) @ F
    E = np.asarray(_native.expm(Acl * PEAK_STEP))
    x, peak = x0.copy(), np.abs(x0)
    for _ in range(int(round(PEAK_SPAN / PEAK_STEP))):
        x = E @ x
        peak = np.maximum(peak, np.abs(x))
    if not np.all(np.isfinite(peak)):
        return np.full_like(x0, np.max(np.abs(x0)))
    return np.maximum(peak, 1e-3 * np.max(np.abs(x0)))


def _starts(sys: _native.System, F: np.ndarray, x0: np.ndarray) -> list[list[float]]:
    """The first boxes of :data:`START_FRACTIONS` (a box given goes before them)."""
    peaks = _peaks(sys, F, x0)
    return [(f * peaks).tolist() for f in START_FRACTIONS]


def _given(box: Any) -> list[list[float]]:
    return [] if box is None else [[float(r) for r in box]]


def _initial(x0: np.ndarray, loop: dict[str, Any]) -> np.ndarray:
    """The loop's state at rest at ``x0``: ``x0``, and through an observer its state ``ξ = x̂ − K y``
    after it, the filter holding ``x̂ = x0`` (its first estimate of a rig at rest, ``C⁺ y₀``)."""
    obs = loop.get("observer")
    if obs is None:
        return x0
    C, K = np.asarray(obs[3], dtype=float), np.asarray(obs[4], dtype=float)
    return np.concatenate([x0, x0 - K @ (C @ x0)])


def _solve(sys: _native.System, F: np.ndarray, x0: np.ndarray, h: float, loop: dict[str, Any], starts: list[list[float]],
           checked: bool, order: int = 0) -> dict[str, Any] | None:
    """The first certificate the iteration finds from each first box of ``starts`` in turn
    (:func:`_starts`), with the functional of ``order``, or None."""
    for start in starts:
        got = _iterate(sys, F, x0, h, loop, start, checked, order)
        if got is not None:
            return got
    return None


def _iterate(sys: _native.System, F: np.ndarray, x0: np.ndarray, h: float, loop: dict[str, Any], cur: list[float],
             checked: bool, order: int = 0) -> dict[str, Any] | None:
    rig = mujoco_system._rig_of(sys)
    z0 = _initial(x0, loop)
    free = [math.inf] * (len(z0) - len(x0))
    scale = 1.0  # how much the check on the current box widened its sector, once it has been made
    for k in range(MAX_ITERATIONS):
        if cur[0] > mujoco_system.REGION_CAP:
            return None
        d = mujoco_system.sector_on(cur, rig, samples=ITERATION_SAMPLES) * scale
        s = mujoco_system.with_region(sys, d, cur)
        r = json.loads(_native.loop_envelope(s, F, h, z0.tolist(), cur + free, certificate=True, order=order, **loop))
        if not r["certified"]:
            return None
        bounds = [float(b) for b in r["bounds"][:len(x0)]]
        if r["inside"]:
            need = _need(d, cur, rig) if checked else None
            if need is None or need <= 1.0:
                return {"h": h, "sector": d.tolist(), "region": cur, "bounds": bounds,
                        "ratio": r["ratio"], "sector_checked": need, "level": r["level"], "iterations": k + 1,
                        "margin_found": r["margin_found"], "x0": x0.tolist(), "kind": r["kind"],
                        "order": int(r["order"]), "certificate": r["certificate"]}
            scale *= need  # the same box again, its sector widened to hold on the check's samples
            continue
        cur = [b * GROWTH for b in bounds]
        scale = 1.0
    return None


def _need(d: Any, box: list[float], rig: Any) -> float:
    """How much the sector ``L`` must widen to hold, with the margin, on
    :data:`CHECK_SAMPLES` samples of ``box`` (at most 1: it holds)."""
    return mujoco_system.sector_ratio(d, box, rig, samples=CHECK_SAMPLES) / mujoco_system.REGION_MARGIN


def _loop(jitter: Any, observer: Any, delay_class: str = "fast-varying", period: Any = None) -> dict[str, Any]:
    """The loop arguments of the native calls; in the sampled class with the class and the state
    loop's ``period`` (``h`` then the state loop's latency, or the observer loop's extra output
    delay, a constant: docs/loop-analysis.md)."""
    if jitter is not None and observer is not None:
        raise _native.RiplmiError("observer: give jitter (the state loop) or observer, not both (the observer carries its own)")
    loop: dict[str, Any] = {"observer": observer} if observer is not None else {"jitter": jitter}
    if delay_class != "fast-varying" or period is not None:
        loop["delay_class"] = delay_class
        if period is not None:
            loop["period"] = checks.number("period", period, gt=0.0)
    return loop


def sector_text(d: Any) -> str:
    """The sector of an envelope as its lines print it: ``L = [row; row; …]`` (2 digits), or
    ``L = diag(d₁, …, d₄)`` for a diagonal one: the bound ``‖ψ‖ ≤ ‖L x‖`` on its box."""
    L = np.asarray(d, dtype=float)
    if L.ndim == 1 or not np.any(L - np.diag(np.diag(L))):
        return "L = diag(" + ", ".join(f"{float(v):.3g}" for v in (L if L.ndim == 1 else np.diag(L))) + ")"
    return "L = [" + "; ".join(" ".join(f"{float(v):.2g}" for v in row) for row in L) + "]"


def applies(sys: Any) -> bool:
    """Whether ``sys`` has an envelope: ``rip-mujoco`` or a rig's system (its residual ``ψ`` is
    MuJoCo's)."""
    return isinstance(sys, _native.System) and (sys.name == "rip-mujoco" or sys.name.startswith(mujoco_system.RIG_PREFIX))


def _args(sys: Any, F: Any, x0: Any) -> tuple[np.ndarray, np.ndarray]:
    if not applies(sys):
        raise _native.RiplmiError("system: an envelope needs rip-mujoco or a rig's system (its residual is MuJoCo's)")
    F = np.ascontiguousarray(np.atleast_2d(np.asarray(F, dtype=float)))
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.shape != (sys.nstates,) or not np.all(np.isfinite(x0)) or not np.any(x0 != 0):
        raise _native.RiplmiError(f"x0: must be {sys.nstates} finite numbers, not all 0, got {x0.tolist()}")
    return F, x0


def at(sys: _native.System, F: Any, x0: Any, h: float, *, jitter: Any = None, observer: Any = None,
       box: Any = None, order: int = 0, delay_class: str = "fast-varying", period: Any = None) -> dict[str, Any] | None:
    """The envelope certificate of ``u = F x(t − h(t))``, ``0 ≤ h(t) ≤ h``, on ``sys``
    (``rip-mujoco`` or a rig's system; ``ψ`` bounded by its MuJoCo model) started at rest at
    ``x0`` (``observer``: through that observer, the ``observer`` argument of ``loop_margin``, ``h``
    then the extra actuation delay on top of its own loop, the filter starting from ``x̂ = x0``),
    or None when the iteration finds none (the LMI infeasible on a box, a box past
    ``|α| ≤ π/2``, or none it fits in :data:`MAX_ITERATIONS` tries, from each first box).
    ``box``: the first box tried (then those of :data:`START_FRACTIONS`). The dict: ``h``,
    ``sector`` (``L``, 4 × 4, rows), ``region`` (the box the sector holds on), ``bounds``
    (the box the solution never leaves), ``ratio`` (max ``bounds/region``), ``sector_checked``
    (how much the sector would have to widen to hold on :data:`CHECK_SAMPLES` samples of the box,
    at most 1), ``level`` (``V(0)``), ``iterations``, ``order`` and ``certificate`` (the matrices
    :func:`verify` checks). ``order``: the functional, 0 (Jensen) or 1 (Wirtinger: ``V`` carries
    ``∫_{t−h}^t x``, and the box is that of the augmented ``P̂``). ``delay_class="sampled"``: the
    loop as the sample-and-hold runs it (``period``: the state loop's; ``h`` its latency, or the
    observer loop's extra output delay: the certificate is for that one)."""
    F, x0 = _args(sys, F, x0)
    h = checks.number("h", h, ge=0.0)
    return _solve(sys, F, x0, h, _loop(jitter, observer, delay_class, period), _given(box) + _starts(sys, F, x0), True, _order(order))


def _order(order: Any) -> int:
    if isinstance(order, bool) or order not in (0, 1):
        raise _native.RiplmiError(f"order: must be 0 (Jensen) or 1 (Wirtinger), got {order!r}")
    return int(order)


def verify(sys: _native.System, F: Any, result: dict[str, Any], *, jitter: Any = None, observer: Any = None,
           delay_class: str = "fast-varying", period: Any = None) -> bool:
    """Whether ``result`` (of :func:`at`) proves what it claims, from its numbers alone: its
    sector bounds ``ψ`` on its box again (:func:`~riplmi.design.mujoco_system.sector_ratio`, on
    :data:`CHECK_SAMPLES` samples), ``Ψ`` of
    the loop on that system at ``h`` rebuilt from the matrices and checked by eigenvalues, and
    ``V(0)`` at the start and the box the solution never leaves recomputed from ``P`` and the
    functional's weights (``loop_verify`` with ``initial``; at order 1 the box from the augmented
    ``P̂``): inside the box, and the ``level``, ``bounds`` and ``ratio`` the result states are
    those (to round-off)."""
    F, x0 = _args(sys, F, result["x0"])
    loop = _loop(jitter, observer, delay_class, period)
    box = [float(r) for r in result["region"]]
    if not (len(box) == len(x0) and box[0] <= mujoco_system.REGION_CAP):
        return False
    d = np.asarray(result.get("sector", []), dtype=float)
    if not (d.shape == (len(x0), len(x0)) and np.all(np.isfinite(d))
            and _need(d, box, mujoco_system._rig_of(sys)) <= 1.0):
        return False
    s = mujoco_system.with_region(sys, d, box)
    cert = result["certificate"]
    if int(cert.get("order", 0)) not in (0, 1) or int(cert.get("order", 0)) != int(result.get("order", 0)):
        return False
    r = json.loads(_native.loop_verify(s, F, h=float(result["h"]), certificate=cert,
                                       initial=_initial(x0, loop).tolist(), **loop))
    bounds = r["bounds"][:len(x0)]
    if not (r["verified"] and r["level"] > 0 and all(b is not None and b <= q for b, q in zip(bounds, box))):
        return False
    # the figures the result states (what the margins print) are the recomputed ones
    same = lambda a, b: abs(float(a) - float(b)) <= 1e-9 * max(abs(float(b)), 1e-300)  # noqa: E731
    stated = [float(b) for b in result.get("bounds", [])]
    ratio = max(b / q for b, q in zip(bounds, box))
    return bool(len(stated) == len(bounds) and all(same(a, b) for a, b in zip(stated, bounds))
                and same(result.get("level", math.nan), r["level"]) and float(result.get("ratio", math.inf)) >= ratio * (1 - 1e-9))


def certified_at(sys: _native.System, F: Any, x0: Any, h: float, *, jitter: Any = None,
                 observer: Any = None, box: Any = None, delay_class: str = "fast-varying", period: Any = None) -> dict[str, Any] | None:
    """:func:`at`, cached with its matrices (:mod:`riplmi._util.cache`; read back only when
    :func:`verify` passes) and returned without them: one delay bound, as ``riplmi run`` asks
    whether its own loop is covered (a fraction of a margin search). ``box``: the first box, as in
    :func:`at` (a part of the cache's key). ``delay_class``, ``period``: as in :func:`at`."""
    F, x0 = _args(sys, F, x0)
    h = checks.number("h", h, ge=0.0)
    loop = _loop(jitter, observer, delay_class, period)
    box = None if box is None else [float(r) for r in box]
    inputs = _inputs(sys, F, x0, loop, h=h, box=box)
    v = cache.cached("envelope_at", inputs, lambda: {"best": _solve(sys, F, x0, h, loop, _given(box) + _starts(sys, F, x0), True)},
                     verify=lambda v: v["best"] is None or verify(sys, F, v["best"], **loop))
    return _without(v["best"])


def _inputs(sys: _native.System, F: np.ndarray, x0: np.ndarray, loop: dict[str, Any], **more: Any) -> dict[str, Any]:
    """The cache's key of an envelope: the inputs and the iteration's settings."""
    return {"system": certificates._system(sys), "F": F, "x0": x0, "loop": loop, **more,
            "growth": GROWTH, "iterations": MAX_ITERATIONS, "starts": START_FRACTIONS, "sector": "matrix, by Clarabel",
            "floor": mujoco_system.SECTOR_FLOOR}


def _without(c: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if c is None else {k: v for k, v in c.items() if k != "certificate"}


def margin(sys: _native.System, F: Any, x0: Any, *, jitter: Any = None, observer: Any = None, upper: float = 0.2,
           resolution: float = MARGIN_RESOLUTION, order: int | None = None) -> dict[str, Any]:
    """The largest loop-delay bound ``h`` (to ``resolution``, up to ``upper``) with an envelope
    certificate (:func:`at`) from ``x0``: ``{"margin": h, "certificate": ...}`` (the dict of
    :func:`at` without the matrices), ``margin`` None when there is none even at ``h = 0``; with
    the delay class and order of the certificate found (``loop_class``). Each bisection step
    starts from the box of the last certificate found; the sector on :data:`CHECK_SAMPLES` samples
    is checked on the one returned (and the search made again with that check at every step where
    it fails). At ``order`` 1 (the default, :data:`MARGIN_ORDER`, of the state loop; through an
    observer the default is 0) the bisection goes on above Jensen's margin with Wirtinger's
    functional (:func:`_refine`): never below order 0's, which ``jensen`` gives. Cached with its matrices
    (:mod:`riplmi._util.cache`), read back only when :func:`verify` passes."""
    F, x0 = _args(sys, F, x0)
    upper = checks.number("upper", upper, gt=0.0)
    resolution = checks.number("resolution", resolution, gt=0.0)
    order = _order((MARGIN_ORDER if observer is None else 0) if order is None else order)
    loop = _loop(jitter, observer)
    # (order 1's entries keep Jensen's margin beside theirs)
    inputs = _inputs(sys, F, x0, loop, upper=upper, resolution=resolution, **({"order": order, "with": "jensen"} if order else {}))

    def check(v: dict[str, Any]) -> bool:
        # the margin is the certificate's own delay, and Jensen's stage below it
        if v["margin"] is None:
            return True
        jensen = v.get("jensen", v["margin"])
        return (float(v["best"]["h"]) == float(v["margin"]) and (jensen is None or float(jensen) <= float(v["margin"]))
                and verify(sys, F, v["best"], **loop))

    def jensen() -> dict[str, Any]:
        for checked in (False, True):
            got = _search(sys, F, x0, loop, upper, resolution, checked)
            if got is None:
                return {"margin": None, "best": None}
            h, best = got
            if checked:
                return {"margin": h, "best": best}
            need = _need(best["sector"], best["region"], mujoco_system._rig_of(sys))
            if need <= 1.0:
                return {"margin": h, "best": {**best, "sector_checked": need}}
        raise AssertionError("unreachable")

    def compute() -> dict[str, Any]:
        v = jensen()
        if order == 0 or v["margin"] is None:
            return {**v, "jensen": v["margin"]}
        return {**_refine(sys, F, x0, loop, upper, resolution, v["margin"], v["best"]), "jensen": v["margin"]}

    v = cache.cached("envelope_margin", inputs, compute, verify=check)
    found = 0 if v["best"] is None else int(v["best"].get("order", 0))
    return {"margin": v["margin"], "jensen": v.get("jensen"), "certificate": _without(v["best"]),
            **certificates.loop_class(found)}


def _refine(sys, F, x0, loop, upper, resolution, h0, best) -> dict[str, Any]:
    """Wirtinger's envelope (order 1) above Jensen's margin ``h0`` (its certificate ``best``):
    the bisection of :func:`_search` on ``(h0, upper]``, each probe from the box of the last
    certificate found (only that box: Jensen's search has found its shape), the sector checked on
    :data:`CHECK_SAMPLES` samples of every box accepted. ``best`` stands where order 1 finds
    nothing above it."""
    # (hi one step past upper: order 0 failed at upper, order 1 is not known to)
    lo, hi = round(h0 / resolution), max(1, math.ceil(upper / resolution)) + 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        got = _solve(sys, F, x0, mid * resolution, loop, [best["region"]], True, 1)
        if got is None:
            hi = mid
        else:
            lo, best = mid, got
    return {"margin": lo * resolution, "best": best}


def _search(sys, F, x0, loop, upper, resolution, checked) -> tuple[float, dict[str, Any]] | None:
    starts = _starts(sys, F, x0)
    best = _solve(sys, F, x0, 0.0, loop, starts, checked)
    if best is None:
        return None
    lo, hi = 0, max(1, math.ceil(upper / resolution))
    top = _solve(sys, F, x0, hi * resolution, loop, [best["region"]] + starts, checked)
    if top is not None:
        return hi * resolution, top
    while hi - lo > 1:
        mid = (lo + hi) // 2
        got = _solve(sys, F, x0, mid * resolution, loop, [best["region"]] + starts, checked)
        if got is None:
            hi = mid
        else:
            lo, best = mid, got
    return lo * resolution, best
