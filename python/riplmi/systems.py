"""Systems of the form (1): built-in ones by name, or read from a TOML system file.

``ẋ = f(x) + (A + ΔA) x + A1 x(t − τ) + (B + ΔB) u``, ``y = C x``, with
``f(x) − f(0) = G ψ(x)``, ``ψᵀψ ≤ xᵀLᵀLx``, ``ΔA = D_A Δ_A E_A``, ``ΔB = D_B Δ_B E_B``.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from riplmi._native import RiplmiError, System, builtin_systems

__all__ = ["names", "get", "load", "resolve", "from_matrices", "lipschitz_check"]


#: Built-in systems made in Python (from the MuJoCo model) rather than in Rust.
PYTHON_BUILTIN = ("rip-mujoco",)


def names() -> list[str]:
    """Names of the built-in systems."""
    return list(builtin_systems()) + list(PYTHON_BUILTIN)


def get(
    name: str,
    *,
    uncertainty_scale: float = 1.0,
    lipschitz: float = 1.0,
    tau: float | None = None,
) -> System:
    """A built-in system.

    Parameters
    ----------
    name : {"example-a", "rip-paper", "rip-linearized"}
    uncertainty_scale : float
        Multiplies the uncertainty of ``example-a`` (10 for the paper's second scenario).
    lipschitz : float
        ``ℓ`` of ``rip-linearized`` (``L = ℓ I``); its region of validity is in ``.region``.
    tau : float, optional
        Overrides the delay (seconds).
    """
    if name == "rip-mujoco":
        from riplmi.mujoco_system import rip_mujoco

        return rip_mujoco(lipschitz=lipschitz, tau=tau)
    return System.builtin(name, uncertainty_scale=uncertainty_scale, lipschitz=lipschitz, tau=tau)


def load(path: str | os.PathLike[str], *, tau: float | None = None) -> System:
    """A system from a TOML system file (the format of ``riplmi system show``)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as e:
        raise RiplmiError(f"--system: cannot read {path}: {e.strerror}") from None
    sys = System.from_toml(text, path)
    if tau is not None:
        sys = _with_tau(sys, tau)
    return sys


def resolve(spec: str, **options: Any) -> System:
    """A built-in system by name, or a system file when ``spec`` is a path."""
    if spec in names():
        return get(spec, **options)
    if spec.endswith(".toml") or os.path.sep in spec or os.path.exists(spec):
        return load(spec, tau=options.get("tau"))
    raise RiplmiError(f"system: unknown system '{spec}' (known: {', '.join(names())}, or a .toml file)")


def _with_tau(sys: System, tau: float) -> System:
    return from_matrices(
        A=sys.A, A1=sys.A1, B=sys.B, C=sys.C, L=sys.L, tau=tau, G=sys.G, f0=sys.f0,
        DA=sys.DA if sys.DA.size else None, EA=sys.EA if sys.DA.size else None,
        DB=sys.DB if sys.DB.size else None, EB=sys.EB if sys.DB.size else None,
        disturbance_bound=sys.disturbance_bound, name=sys.name,
    )


def _mat(name: str, value: Any) -> np.ndarray:
    try:
        a = np.array(value, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise RiplmiError(f"{name}: not a numeric matrix") from None
    if a.ndim != 2:
        raise RiplmiError(f"{name}: expected a 2-D matrix, got {a.ndim} dimensions")
    return np.ascontiguousarray(a)


def from_matrices(
    *,
    A: Any,
    A1: Any,
    B: Any,
    C: Any,
    L: Any,
    tau: float,
    G: Any = None,
    f0: Any = None,
    DA: Any = None,
    EA: Any = None,
    DB: Any = None,
    EB: Any = None,
    disturbance_bound: float = 0.0,
    name: str = "custom",
    notes: list[str] | None = None,
    region: list[float] | None = None,
) -> System:
    """A system from matrices; ``f`` is then known only through ``L`` and ``f0``."""
    opt = {k: (None if v is None else _mat(k, v)) for k, v in dict(G=G, DA=DA, EA=EA, DB=DB, EB=EB).items()}
    f0a = None if f0 is None else np.ascontiguousarray(np.asarray(f0, dtype=float).ravel())
    return System.from_matrices(
        A=_mat("A", A), A1=_mat("A1", A1), B=_mat("B", B), C=_mat("C", C), L=_mat("L", L),
        tau=float(tau), f0=f0a, disturbance_bound=float(disturbance_bound), name=name, notes=notes,
        region=None if region is None else [float(r) for r in region], **opt,
    )


def lipschitz_check(sys: System, *, half_widths: list[float] | None = None, samples: int = 20000) -> dict:
    """Sample ``‖ψ(x)‖ / ‖Lx‖`` (sector form (4)) and the incremental ratio on a box.

    Returns a dict with ``checked``, ``holds``, ``sector_ratio``, ``sector_worst_x``,
    ``incremental_ratio``, ``region`` and ``samples``.
    """
    if sys.name == "rip-mujoco":
        from riplmi.mujoco_system import lipschitz_check as mj_check

        return mj_check(sys, half_widths=half_widths, samples=samples)
    return json.loads(sys.lipschitz_check(half_widths, samples))
