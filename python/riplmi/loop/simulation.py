"""Simulation of the paper's delay-differential plants (8) and (12) by the Rust integrator.

RK4 by the method of steps with Hermite interpolation of the delayed state; see the crate's
``dde`` module. One call runs the whole trajectory in Rust (no per-step Python).
"""

from __future__ import annotations

from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError, System
from riplmi.design.controller import Gain
from riplmi.loop.trajectory import Trajectory

__all__ = ["simulate"]


def simulate(
    system: System,
    gain: Gain,
    x0: Any,
    *,
    dt: float = 1e-3,
    t_end: float = 20.0,
    history: Any = None,
    uncertainty: bool = True,
    sgn_smoothing: float | None = None,
    divergence_bound: float = 1e6,
    record_every: int = 1,
    saturation: float | None = None,
    transient: float = 1.0,
) -> Trajectory:
    """Simulate ``system`` under ``gain`` from ``x0``.

    Parameters
    ----------
    x0 : array_like, shape (nstates,)
    dt : float
        Step (s); must divide the delay ``τ``.
    t_end : float
        Final time (s), ``> 0``.
    history : array_like, shape (τ/dt + 1, nstates), optional
        Initial function on ``[−τ, 0]``; default the constant ``x(0)``.
    uncertainty : bool
        Apply the time-varying ``ΔA(t) = D_A sin 3t E_A``, ``ΔB(t) = D_B cos 2t E_B``.
    sgn_smoothing : float, optional
        Replace ``sgn(v)`` by ``tanh(v/ε)``.
    divergence_bound : float
        Stop when ``‖x‖`` exceeds it; the outcome is then ``diverged`` and ``t_diverged`` says when.

    Notes
    -----
    The metrics carry the run's ``outcome`` (``converged``, ``bounded`` or ``diverged``), the
    ``test`` that decided it and its ``evidence`` (one line), the measured ``ultimate_bound``
    (largest ``‖x‖`` over the last quarter, unless diverged), the ``envelope`` (largest ``‖x‖`` per
    window of the last half), its ``envelope_ratios`` and ``envelope_rate`` (1/s), and the method's
    numerical ``floor``; see the crate's ``trajectory`` module and the docs (Concepts, simulation and outcomes). They carry the
    control quality of ``u`` too, as for the MuJoCo runs (``saturated_fraction`` against
    ``saturation``, ``u_tv_per_s``, ``u_rms``, ``u_hf_rms``), over ``t >= transient``.
    """
    from riplmi._util import checks

    checks.system("system", system)
    if not isinstance(gain, Gain):
        raise RiplmiError(f"gain: must be a riplmi.design.controller.Gain (controller.resolve(...)), got {type(gain).__name__}")
    x0 = checks.vector("x0", x0, length=system.nstates)
    dt = checks.number("dt", dt, gt=0.0)
    # a run of zero length has no outcome to decide
    t_end = checks.number("t_end", t_end, gt=0.0)
    checks.steps("t_end", t_end, dt, "MAX_STEPS", "t_end / dt =")
    checks.steps("dt", system.tau, dt, "MAX_STEPS", "a delay history of tau / dt + 2 =", plus=2)
    if dt > t_end:
        raise RiplmiError(f"dt: must be <= t_end = {t_end:g} (a run needs at least one step), got {dt:g}")
    if system.tau > 0 and dt > system.tau:
        raise RiplmiError(f"dt: must divide tau = {system.tau:g} (at most tau), got {dt:g}")
    uncertainty = checks.flag("uncertainty", uncertainty)
    sgn_smoothing = checks.number("sgn_smoothing", sgn_smoothing, gt=0.0, none=True)
    divergence_bound = checks.number("divergence_bound", divergence_bound, gt=0.0)
    record_every = checks.integer("record_every", record_every, ge=1)
    saturation = checks.number("saturation", saturation, gt=0.0, none=True)
    transient = checks.number("transient", transient, ge=0.0)
    fun = gain.functional or {}
    hist = checks.matrix("history", history, shape=(None, system.nstates), none=True)
    time, states, inputs, outputs, lyap, summary = _native.simulate(
        system, np.ascontiguousarray(gain.F, dtype=float), np.ascontiguousarray(gain.feedforward, dtype=float),
        x0.tolist(), dt=float(dt), t_end=float(t_end), history=hist, uncertainty=uncertainty,
        sgn_smoothing=sgn_smoothing, divergence_bound=float(divergence_bound), record_every=int(record_every),
        saturation=saturation, P=fun.get("P"), P1=fun.get("P1"), R=fun.get("R"),
    )
    import json

    metrics = json.loads(summary)
    if len(time) > 0:
        q = json.loads(_native.control_quality(np.ascontiguousarray(time), np.ascontiguousarray(inputs).reshape(len(time), -1),
                                               transient=float(transient), u_max=saturation))
        metrics.update({k: q[k] for k in ("saturated_fraction", "u_tv_per_s", "u_rms", "u_hf_rms", "transient")})
    metrics["spectral_abscissa"] = _native.closed_loop_abscissa(system, np.ascontiguousarray(gain.F, dtype=float))
    metrics.update(system=system.name, controller=gain.source, tau=system.tau, dt=dt, t_end=t_end,
                   x0=x0.tolist(), uncertainty=uncertainty and (system.DA.size > 0 or system.DB.size > 0))
    return Trajectory(time=time, states=states, inputs=inputs, outputs=outputs, lyapunov=lyap, metrics=metrics)
