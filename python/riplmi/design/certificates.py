"""The certificates of a given gain's loop (the analysis LMI of docs/loop-analysis.md), through the
certificate cache.

Each function here is the compiled core's of the same name (``riplmi._native``), its JSON parsed,
and its result kept in :mod:`riplmi._util.cache` under the exact inputs: the design system's
matrices, the gain, every argument. A second run of the same loop reads the result back instead
of solving the LMI again (seconds each through a Kalman filter).

A margin or a coverage that was certified is stored with its certificate's matrices
(``certificate=True``), and read back only when :func:`riplmi._native.loop_verify` finds that
they still prove it: the loop rebuilt from the same inputs, ``Ψ`` rebuilt from the matrices and
checked by eigenvalues at the stated relative margin. The value returned is the same dict
without the matrices, so that what a report shows is the same, cached or not.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._util import cache

__all__ = ["loop_margin", "loop_certified", "loop_ultimate_bound", "delay_margin", "class_label", "loop_class", "LOOP_CLASS",
           "STATE_LOOP_ORDER", "SAMPLED_LOOP_CLASS"]

def class_label(cls: str, order: int | None = None, rate: float | None = None) -> str:
    """A delay class and its functional, as every output names a certificate's
    (docs/delay-classes.md)."""
    if cls == "constant":
        return f"constant, Bessel-Legendre order {order}" + (" (Jensen)" if order == 0 else "")
    if cls == "fast-varying":
        if order is not None and order >= 2:
            return f"fast-varying, Bessel-Legendre order {order} + reciprocally convex (a sum of squares in h(t))"
        return "fast-varying, " + ("Wirtinger (order 1)" if order == 1 else "Jensen") + " + reciprocally convex"
    if cls == "rate-bounded":
        if order is not None and order >= 2:
            return f"rate-bounded (dh/dt <= {rate:g}), Bessel-Legendre order {order} + reciprocally convex (a sum of squares in h(t))"
        return (f"rate-bounded (dh/dt <= {rate:g}), " + ("Wirtinger (order 1)" if order == 1 else "Jensen")
                + " + reciprocally convex")
    return f"{cls}, lifted discrete-time functional"


#: The sampled class of a scenario's loop (``riplmi margin --scenario S --class sampled``): each
#: held signal's delay the sawtooth of its sample, from its constant part (docs/loop-analysis.md).
SAMPLED_LOOP_CLASS: dict[str, Any] = {
    "class": "sampled", "order": 0,
    "label": "sampled-and-held, Jensen + reciprocally convex + Wirtinger's sawtooth term",
    "delays": "each held signal's delay the sawtooth from its constant part up by one period "
              "(a command applied late by the jitter held longer by it); each certificate covers its own latency"}


def loop_class(order: int = 0) -> dict[str, Any]:
    """The delay class of a loop certificate of ``order`` (0: Jensen's inequality on every delay
    segment; 1: Wirtinger's on the loop delays from 0; docs/loop-analysis.md): any loop delay
    ``h(t)`` in ``[0, h]``, varying however fast."""
    return {"class": "fast-varying", "order": int(order), "label": class_label("fast-varying", int(order)),
            "delays": "every loop delay h(t) in [0, h], varying however fast"}


#: The delay class of every loop certificate at order 0 (``loop_certified`` and ``loop_margin``
#: through an estimator, ``loop_ultimate_bound``); the state loop's margins are certified at
#: :data:`STATE_LOOP_ORDER` and name the order of the certificate found (``loop_class``).
LOOP_CLASS: dict[str, Any] = loop_class(0)

#: The functional's order of the state loop's margin (``riplmi margin``, ``riplmi run``, the
#: suite's margins): Wirtinger's, which certifies more than Jensen's on the RIP loops (about 3 ms
#: against 2.5 for ``balance``; docs/loop-analysis.md). Through an estimator the loops have several
#: delays (the order-1 LMI one copy per vertex of them) and stay at order 0.
STATE_LOOP_ORDER = 1

#: The arguments of ``loop_margin`` that choose the loop (the rest, ``upper`` and ``resolution``,
#: only the search); ``loop_verify`` takes these.
_LOOP_ARGS = ("jitter", "filtered", "observer", "relative_margin", "delay_class", "period")


def _system(sys_: Any) -> dict[str, Any]:
    """What of a system an analysis LMI reads (its nonlinearity only through ``L`` and ``G``)."""
    out: dict[str, Any] = {"name": sys_.name, "tau": float(sys_.tau),
                           "disturbance_bound": sys_.disturbance_bound, "region": sys_.region}
    for k in ("A", "A1", "B", "C", "L", "G", "f0", "DA", "EA", "DB", "EB"):
        out[k] = np.asarray(getattr(sys_, k), dtype=float)
    return out


def _call(name: str, sys_: Any, F: Any, *args: Any, verify: Any = None, native_kwargs: dict[str, Any] | None = None,
          **kwargs: Any) -> dict[str, Any]:
    fn = getattr(_native, name)
    F = np.ascontiguousarray(np.atleast_2d(F), dtype=float)
    inputs = {"system": _system(sys_), "F": F, "args": list(args), "kwargs": kwargs}
    check = None if verify is None else (lambda v: verify(sys_, F, v))
    return cache.cached(name, inputs, lambda: json.loads(fn(sys_, F, *args, **kwargs, **(native_kwargs or {}))),
                        verify=check)


def _without_certificate(value: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in value.items() if k != "certificate"}


def _verifier(h_key: str, ok_key: str, kwargs: dict[str, Any]):
    """A check of a stored result: one that claims a certificate must carry its matrices, and
    they must verify on the loop of the same arguments at the claimed ``h``."""
    loop_kwargs = {k: v for k, v in kwargs.items() if k in _LOOP_ARGS}

    def verify(sys_: Any, F: np.ndarray, value: dict[str, Any]) -> bool:
        claimed = value.get(ok_key)
        if claimed is None or claimed is False:
            return True  # nothing certified, nothing to check
        cert = value.get("certificate")
        if cert is None:
            return False
        r = json.loads(_native.loop_verify(sys_, F, h=float(value[h_key]), certificate=cert, **loop_kwargs))
        return bool(r["verified"])

    return verify


def loop_margin(sys_: Any, F: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_margin`, parsed and cached (its certificate verified when read)."""
    return _without_certificate(_call("loop_margin", sys_, F, verify=_verifier("margin", "margin", kwargs),
                                      native_kwargs={"certificate": True}, **kwargs))


def loop_certified(sys_: Any, F: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_certified`, parsed and cached (its certificate verified when read)."""
    return _without_certificate(_call("loop_certified", sys_, F, verify=_verifier("h", "certified", kwargs),
                                      native_kwargs={"certificate": True}, **kwargs))


def loop_ultimate_bound(sys_: Any, F: Any, h: float, disturbances: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_ultimate_bound`, parsed and cached."""
    return _call("loop_ultimate_bound", sys_, F, h, disturbances, **kwargs)


def delay_margin(system: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.delay_margin` of a :class:`riplmi.design.delay_systems.DelaySystem`
    (its ``A`` and ``Ad``; with several delayed terms :func:`riplmi._native.multi_delay_margin` of
    its ``delayed``), parsed and cached; a stored result that claims a window is read back only
    when :func:`riplmi._native.delay_verify` (``multi_delay_verify``) finds that its matrices still
    prove it."""
    A = np.ascontiguousarray(system.A, dtype=float)
    cls = kwargs.get("delay_class", "constant")
    if getattr(system, "delayed", ()):
        delayed = [d.native() for d in system.delayed]
        solve = lambda: json.loads(_native.multi_delay_margin(A, delayed, certificate=True, **kwargs))  # noqa: E731
        check = lambda cert: json.loads(_native.multi_delay_verify(A, delayed, cert, delay_class=cls))  # noqa: E731
        inputs: dict[str, Any] = {"A": A, "delayed": delayed, "kwargs": kwargs}
    else:
        Ad = np.ascontiguousarray(system.Ad, dtype=float)
        solve = lambda: json.loads(_native.delay_margin(A, Ad, certificate=True, **kwargs))  # noqa: E731
        check = lambda cert: json.loads(_native.delay_verify(A, Ad, cert, delay_class=cls))  # noqa: E731
        inputs = {"A": A, "Ad": Ad, "kwargs": kwargs}

    def verify(value: dict[str, Any]) -> bool:
        if value.get("certified") is None:
            return True
        cert = value.get("certificate")
        if cert is None:
            return False
        r = check(cert)
        return bool(r["verified"]) and list(r["certified"]) == list(value["certified"])

    value = cache.cached("delay_margin", inputs, solve, verify=verify)
    return _without_certificate(value)
