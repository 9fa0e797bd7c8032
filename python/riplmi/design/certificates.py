"""The certificates of a given gain's loop (the analysis LMI of docs/loop-analysis.md), through the
certificate cache.

Each function here is the compiled core's of the same name (``riplmi._native``), its JSON parsed,
and its result kept in :mod:`riplmi._util.cache` under the exact inputs: the design system's
matrices, the gain, every argument. A second run of the same loop reads the result back instead
of solving the LMI again (seconds each through a Kalman filter).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._util import cache

__all__ = ["loop_margin", "loop_certified", "loop_ultimate_bound"]


def _system(sys_: Any) -> dict[str, Any]:
    """What of a system an analysis LMI reads (its nonlinearity only through ``L`` and ``G``)."""
    out: dict[str, Any] = {"name": sys_.name, "tau": float(sys_.tau),
                           "disturbance_bound": sys_.disturbance_bound, "region": sys_.region}
    for k in ("A", "A1", "B", "C", "L", "G", "f0", "DA", "EA", "DB", "EB"):
        out[k] = np.asarray(getattr(sys_, k), dtype=float)
    return out


def _call(name: str, sys_: Any, F: Any, *args: Any, **kwargs: Any) -> dict[str, Any]:
    fn = getattr(_native, name)
    F = np.ascontiguousarray(np.atleast_2d(F), dtype=float)
    inputs = {"system": _system(sys_), "F": F, "args": list(args), "kwargs": kwargs}
    return cache.cached(name, inputs, lambda: json.loads(fn(sys_, F, *args, **kwargs)))


def loop_margin(sys_: Any, F: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_margin`, parsed and cached."""
    return _call("loop_margin", sys_, F, **kwargs)


def loop_certified(sys_: Any, F: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_certified`, parsed and cached."""
    return _call("loop_certified", sys_, F, **kwargs)


def loop_ultimate_bound(sys_: Any, F: Any, h: float, disturbances: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`riplmi._native.loop_ultimate_bound`, parsed and cached."""
    return _call("loop_ultimate_bound", sys_, F, h, disturbances, **kwargs)
