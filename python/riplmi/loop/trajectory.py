"""A simulated trajectory and its metrics (python-control naming: ``time``, ``states``, ...)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Trajectory"]


@dataclass(frozen=True)
class Trajectory:
    """Samples of one simulation.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Seconds.
    states : ndarray, shape (N, nstates)
    inputs : ndarray, shape (N, ninputs)
    outputs : ndarray, shape (N, noutputs)
    lyapunov : ndarray, shape (N,) or None
        ``V(t)`` of a verified certificate.
    metrics : dict
        ``outcome`` (``converged``, ``bounded``, ``diverged``), ``test``, ``evidence``,
        ``ultimate_bound``, ``envelope``, ``envelope_ratios``, ``envelope_rate``, ``window``,
        ``floor``, ``x_end``, ``norm_end``, ``max_norm_tail``, ``t_diverged``, ``max_abs_u``,
        ``spectral_abscissa`` (of the linearised closed loop) and the settings.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    lyapunov: np.ndarray | None
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def nstates(self) -> int:
        return self.states.shape[1]

    @property
    def ninputs(self) -> int:
        return self.inputs.shape[1]


def check(field: str, v: Any) -> Trajectory:
    """A :class:`Trajectory` (a one-line :class:`riplmi.RiplmiError` naming ``field`` otherwise)."""
    from riplmi._native import RiplmiError

    if not isinstance(v, Trajectory):
        raise RiplmiError(f"{field}: must be a riplmi Trajectory (riplmi.simulate(...)), got {type(v).__name__}")
    return v
