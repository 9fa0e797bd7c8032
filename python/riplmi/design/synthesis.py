"""Synthesis of ``u = F x − B⁺ f(0)`` by LMI (``paper``, ``di``, ``dd``, ``dd-loop``), verified
independently, each certificate with a stated relative margin.

The solver runs in Rust (Clarabel's PSD cone); see the crate's ``synthesis`` module for the LMIs
and ``certificate`` for the verification in ``x`` coordinates.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError, System
from riplmi._util import checks

__all__ = ["Synthesis", "synthesize", "max_loop_delay", "METHODS", "DEFAULT_RELATIVE_MARGIN"]

METHODS = ("paper", "di", "dd", "dd-loop")

#: The stated relative margin of every certificate unless asked otherwise (the crate's
#: ``synthesis::DEFAULT_RELATIVE_MARGIN``): the LMI must hold with ``⪯ −δ diag(P, …, P, εI)``.
DEFAULT_RELATIVE_MARGIN = 1e-2


def _arr(v: Any) -> np.ndarray | None:
    return None if v is None else np.array(v, dtype=float)


@dataclass(frozen=True)
class Synthesis:
    """Result of :func:`synthesize`.

    Attributes
    ----------
    status : {"feasible", "infeasible", "inaccurate"}
        ``feasible`` only when the certificate was verified.
    F : ndarray, shape (ninputs, nstates) or None
        The gain; None unless feasible.
    P, P1, H : ndarray, shape (nstates, nstates) or None
        Lyapunov–Krasovskii matrices (``P1`` is ``S`` and ``H`` is ``S̄`` for ``dd``).
    R : ndarray or None
        The double-integral matrix of ``dd``.
    feedforward : ndarray, shape (ninputs,)
        ``B⁺ f(0)``.
    verification : dict or None
        ``lmi_max_eig``, ``P_min_eig``, ``P1_min_eig``, ``spectral_abscissa``, ``margin`` (the
        stated relative margin), ``achieved_margin`` (the one found in ``x`` coordinates),
        ``verified``, ``failures``.
    loop_delay : float or None
        The loop-delay bound ``h̄`` a ``dd-loop`` certificate covers (every ``h(t) ∈ [0, h̄]``,
        or in the sampled class the oldest sample with the jitter read as a delay).
    sampling : dict or None
        The sampled class of a ``dd-loop`` certificate (``period``, ``jitter``; ``docs/dd-loop.md``,
        "The sampled class"); None for the fast-varying class.
    claim : {"asymptotic", "ultimately_bounded", "none"}
    """

    system: str
    method: str
    status: str
    reason: str
    F: np.ndarray | None
    P: np.ndarray | None
    P1: np.ndarray | None
    H: np.ndarray | None
    R: np.ndarray | None
    feedforward: np.ndarray
    multipliers: dict[str, float]
    verification: dict[str, Any] | None
    claim: str
    claim_reason: str
    solve_time_s: float
    iterations: int
    solves: list[str] = field(default_factory=list)
    loop_delay: float | None = None
    loop_search: dict[str, Any] | None = None
    sampling: dict[str, float] | None = None

    @property
    def feasible(self) -> bool:
        """True when a verified certificate was found."""
        return self.status == "feasible"

    @property
    def delay_class(self) -> str | None:
        """The delay class of a ``dd-loop`` certificate in words (None for the other methods)."""
        if self.loop_delay is None:
            return None
        if self.sampling is None:
            return f"fast-varying, every 0 <= h(t) <= {self.loop_delay:.6g} s"
        T, j = self.sampling["period"], self.sampling["jitter"]
        eta = self.loop_delay - T - j
        return (f"sampled: samples at most {T:.6g} s apart, jitter {j:.6g} s, applied {eta:.6g} s after "
                f"their nominal instant (h <= {self.loop_delay:.6g} s)")

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists for matrices), as printed by ``riplmi synth --json``."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def _from_native(r: Any, loop_search: dict[str, Any] | None = None) -> Synthesis:
    d = json.loads(r.to_json())
    return Synthesis(
        system=d["system"],
        method=d["method"],
        status=d["status"],
        reason=d["reason"],
        F=_arr(d["F"]),
        P=_arr(d["P"]),
        P1=_arr(d["P1"]),
        H=_arr(d["H"]),
        R=_arr(d["R"]),
        feedforward=np.array(d["feedforward"], dtype=float),
        multipliers=d["multipliers"],
        verification=d["verification"],
        claim=d["claim"],
        claim_reason=d["claim_reason"],
        solve_time_s=d["solve_time_s"],
        iterations=d["iterations"],
        solves=d["solves"],
        loop_delay=d.get("loop_delay"),
        loop_search=loop_search,
        sampling=d.get("sampling"),
    )


def synthesize(
    system: System,
    method: str = "di",
    *,
    margin: float | None = None,
    relative_margin: float | None = None,
    loop_delay: float | None = None,
    moderate_gain: bool = True,
    gamma_grid: list[float] | None = None,
    dd_deltas: list[float] | None = None,
    max_iter: int | None = None,
    tol: float | None = None,
    period: float | None = None,
    jitter: float | None = None,
    gain: Any = None,
) -> Synthesis:
    """Synthesise and verify a controller for ``system``.

    Parameters
    ----------
    system : System
        From :func:`riplmi.design.systems.get` or :func:`riplmi.design.systems.load`.
    method : {"paper", "di", "dd", "dd-loop"}
        LMI (7) as printed, the corrected delay-independent LMI, the delay-dependent descriptor
        LMI, or the descriptor LMI with the loop's input delay ``u = F x(t − h(t))``,
        ``0 ≤ h(t) ≤ loop_delay`` (``docs/dd-loop.md``).
    margin : float, optional
        Strict margin ``δ`` of ``LMI ⪯ −δ I`` (normalised variables), default ``1e-3``.
    relative_margin : float, optional
        The stated relative margin of the certificate (default :data:`DEFAULT_RELATIVE_MARGIN`):
        verified only when the LMI rebuilt in ``x`` coordinates holds with
        ``⪯ −relative_margin · diag(P, …, P, εI)``.
    loop_delay : float, optional
        The bound ``h̄`` (s) on the loop delay; required by ``dd-loop``, refused by the others.
    moderate_gain : bool
        Run the second stage that minimises a bound on ``‖F‖``.
    gamma_grid : list of float, optional
        Grid of each ``γ`` of ``paper``.
    dd_deltas : list of float, optional
        Values of ``δ`` (``P3 = δ P2``) scanned by ``dd`` and ``dd-loop``.
    max_iter, tol : optional
        Solver iteration limit and tolerance.
    period, jitter : float, optional
        ``dd-loop`` only: design in the sampled class (``docs/dd-loop.md``, "The sampled
        class"): samples at most ``period`` s apart, each up to ``jitter`` s late, applied
        ``loop_delay − period − jitter`` s after its nominal instant (which must be ``≥ jitter``).
    gain : array, optional
        ``dd-loop`` only: certify this gain ``F`` (inputs × states) instead of designing one: the
        same LMI with ``Y = F X`` imposed (``docs/dd-loop.md``, "A given gain"); the result's
        ``F`` is it.
    """
    checks.system("system", system)
    method = checks.string("method", method)
    margin = checks.number("margin", margin, gt=0.0, none=True)
    moderate_gain = checks.flag("moderate_gain", moderate_gain)
    grids = {}
    for k, v in (("gamma_grid", gamma_grid), ("dd_deltas", dd_deltas)):
        if v is not None:
            if isinstance(v, (str, bytes)) or np.ndim(v) != 1:
                raise RiplmiError(f"{k}: must be a list of numbers")
            grids[k] = [checks.number(k, x, gt=0.0) for x in v]
            if not grids[k]:
                raise RiplmiError(f"{k}: must not be empty")
    max_iter = checks.integer("max_iter", max_iter, ge=1, le=10000, none=True)
    tol = checks.number("tol", tol, gt=0.0, none=True)
    r = _native.synthesize(
        system, method, margin=margin, relative_margin=relative_margin, loop_delay=loop_delay,
        moderate_gain=moderate_gain, gamma_grid=grids.get("gamma_grid"), dd_deltas=grids.get("dd_deltas"),
        max_iter=max_iter, tol=tol, period=period, jitter=jitter, gain=_gain(gain),
    )
    return _from_native(r)


def _gain(gain: Any) -> np.ndarray | None:
    """A given gain as the native call takes it (a row for a 1-D one), or None."""
    if gain is None:
        return None
    if isinstance(gain, (bool, np.bool_)):
        raise RiplmiError(f"gain: must be a numeric matrix, got {type(gain).__name__}")
    # (checks.matrix reads a 1-D gain as one row)
    return checks.matrix("gain", gain)


def max_loop_delay(
    system: System,
    *,
    upper: float = 0.2,
    resolution: float = 1e-4,
    relative_margin: float | None = None,
    moderate_gain: bool = True,
    dd_deltas: list[float] | None = None,
    period: float | None = None,
    jitter: float | None = None,
    gain: Any = None,
) -> Synthesis:
    """The ``dd-loop`` design at the largest loop-delay bound ``h̄ ≤ upper`` with a verified
    certificate (the certified loop-delay margin), found to ``resolution`` (s) by doubling from
    1 ms and bisecting; ``.loop_search`` holds ``certified``, ``refused`` and every probe. With
    ``period`` (and ``jitter``) in the sampled class, the period fixed: the search starts at
    ``period + 2 jitter`` and grows the latency. With ``gain``, the largest bound with a
    certificate of that gain (:func:`synthesize`'s ``gain``)."""
    r, search = _native.max_loop_delay(system, upper=upper, resolution=resolution, relative_margin=relative_margin,
                                       moderate_gain=moderate_gain, dd_deltas=dd_deltas, period=period, jitter=jitter,
                                       gain=_gain(gain))
    return _from_native(r, json.loads(search))
