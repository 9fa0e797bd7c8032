"""Controllers ``u = F x − B⁺ f(0)``: the paper's printed gain, a synthesised one, or a file.

The compute path itself is Rust (the crate's ``controller`` module); this module resolves what
the user asked for into a gain, its ``B⁺ f(0)`` term and, for a verified synthesis, the
Lyapunov–Krasovskii matrices for ``V(t)``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError, System
from riplmi.design.synthesis import Synthesis, max_loop_delay, synthesize

__all__ = ["Gain", "NoController", "printed", "resolve", "loop_controller"]


class NoController(RuntimeError):
    """The requested synthesis gave no verified gain (a negative result, not bad input)."""

    def __init__(self, synthesis: Synthesis):
        super().__init__(f"no controller: {synthesis.method} is {synthesis.status}: {synthesis.reason}")
        self.synthesis = synthesis


@dataclass(frozen=True)
class Gain:
    """A gain ready to simulate.

    Attributes
    ----------
    F : ndarray, shape (ninputs, nstates)
    feedforward : ndarray, shape (ninputs,)
        ``B⁺ f(0)`` of the system it is applied to.
    source : str
        ``paper``, ``di``, ``dd``, ``dd-loop`` or the file it came from.
    synthesis : Synthesis or None
        The verified synthesis it came from (then ``P``, ``P1``, ``R`` give ``V(t)``).
    """

    F: np.ndarray
    feedforward: np.ndarray
    source: str
    synthesis: Synthesis | None = None

    @property
    def functional(self) -> dict[str, np.ndarray] | None:
        """``P``, ``P1`` (and ``R``) of a verified certificate, else None."""
        s = self.synthesis
        if s is None or not s.feasible:
            return None
        out = {"P": s.P, "P1": s.P1}
        if s.R is not None:
            out["R"] = s.R
        return out


def printed(system_name: str) -> dict[str, np.ndarray] | None:
    """The matrices ``H, P, P1, F`` printed in the paper for a system, or None."""
    p = _native.printed(system_name)
    return None if p is None else {k: np.array(v) for k, v in p}


def _from_file(path: str, system: System) -> Gain:
    from riplmi._util import checks

    text = checks.read_file("controller", path)
    F = np.array(_native.parse_gain(text, path, json=path.lower().endswith(".json")))
    if F.shape != (system.ninputs, system.nstates):
        raise RiplmiError(
            f"controller: {path}: F is {F.shape[0]} x {F.shape[1]}, the system needs "
            f"{system.ninputs} x {system.nstates}"
        )
    return Gain(F=F, feedforward=system.b_inverse() @ system.f0, source=path)


def resolve(spec: str | np.ndarray, system: System, *, synthesis_system: System | None = None,
            loop_delay: float | str | None = None) -> Gain:
    """The gain named by ``spec`` for ``system``.

    Parameters
    ----------
    spec : {"paper", "di", "dd", "dd-loop"}, a path to a TOML/JSON file with ``F``, or an array
    system : System
        The plant the gain will drive.
    synthesis_system : System, optional
        The system to synthesise on (default ``system``), e.g. ``rip-linearized`` for the
        ``rip-paper`` plant.
    loop_delay : float or "max", optional
        ``dd-loop`` only (required there): the loop-delay bound ``h̄`` (s) to design for, or
        ``"max"`` for the design at the largest certified one.
    """
    from riplmi._util import checks

    checks.system("system", system)
    if synthesis_system is not None:
        checks.system("synthesis_system", synthesis_system)
    if loop_delay is not None and spec != "dd-loop":
        raise RiplmiError(f"controller: a loop delay is designed for by dd-loop only, not {spec!r}")
    ff = system.b_inverse() @ system.f0
    if isinstance(spec, np.ndarray):
        F = checks.matrix("controller", spec)
        if F.shape != (system.ninputs, system.nstates):
            raise RiplmiError(f"controller: F is {F.shape}, the system needs ({system.ninputs}, {system.nstates})")
        return Gain(F=F, feedforward=ff, source="array")
    spec = checks.string("controller", spec)
    if spec == "paper":
        p = printed(system.name)
        if p is None:
            raise RiplmiError(f"controller: the paper prints no gain for system '{system.name}'")
        return Gain(F=p["F"], feedforward=ff, source="paper")
    if spec in ("di", "dd"):
        syn = synthesize(synthesis_system or system, method=spec)
        if not syn.feasible:
            raise NoController(syn)
        return Gain(F=syn.F, feedforward=ff, source=spec, synthesis=syn)
    if spec == "dd-loop":
        if loop_delay is None:
            raise RiplmiError("controller: dd-loop needs the loop delay to design for (design_loop_delay: seconds or 'max')")
        if loop_delay == "max":
            syn = max_loop_delay(synthesis_system or system)
        else:
            syn = synthesize(synthesis_system or system, method="dd-loop", loop_delay=float(loop_delay))
        if not syn.feasible:
            raise NoController(syn)
        return Gain(F=syn.F, feedforward=ff, source=spec, synthesis=syn)
    if spec == "paper-lmi":
        raise RiplmiError("controller: LMI (7) as printed is infeasible; use 'paper' for the printed gain")
    if os.path.exists(spec) or spec.endswith((".toml", ".json")):
        return _from_file(spec, system)
    raise RiplmiError(f"controller: unknown controller '{spec}' (paper, di, dd, dd-loop, or a .toml/.json file with F)")


def loop_controller(
    source: "Gain | Synthesis | np.ndarray",
    *,
    feedforward: Any = None,
    saturation: float | None = None,
    measurement_delay_steps: int = 0,
    actuation_delay_steps: int = 0,
    nsim: int = 1,
) -> "_native.Controller":
    """The Rust loop controller (``u = sat(F x − B⁺ f(0))`` with delay lines) from a
    :class:`Gain`, a verified :class:`Synthesis` (``riplmi.synthesize(...)``), or a gain array
    (the paper's printed one, or a user's)."""
    from riplmi._util import checks

    saturation = checks.number("saturation", saturation, gt=0.0, none=True)
    for k, v in (("measurement_delay_steps", measurement_delay_steps), ("actuation_delay_steps", actuation_delay_steps)):
        checks.integer(k, v, ge=0)
        checks.require(k, v, "MAX_DELAY_STEPS", "a delay line of")
    checks.integer("nsim", nsim, ge=1)
    checks.require("nsim", nsim, "MAX_DELAY_STEPS", "loops:")
    if isinstance(source, Synthesis):
        if not source.feasible:
            raise NoController(source)
        F, ff = source.F, source.feedforward
    elif isinstance(source, Gain):
        F, ff = source.F, source.feedforward
    else:
        F = checks.matrix("source", source)
        ff = np.zeros(F.shape[0])
    if feedforward is not None:
        ff = checks.vector("feedforward", feedforward, length=F.shape[0])
    return _native.Controller(np.ascontiguousarray(F, dtype=float), np.ascontiguousarray(ff, dtype=float),
                              saturation=saturation, measurement_delay_steps=measurement_delay_steps,
                              actuation_delay_steps=actuation_delay_steps, nsim=nsim)
