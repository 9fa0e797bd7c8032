"""riplmi: synthesis, verification and validation of delay-robust LMI controllers.

The data flow, one module a stage: :mod:`riplmi.systems` (plant (1)) →
:mod:`riplmi.synthesis` (LMI → SDP → certificate, verified independently) → controller →
plant → trajectory → metrics, recording, report.
"""

from riplmi import systems
from riplmi._native import RiplmiError, System
from riplmi._native import __version__
from riplmi import _blas

_blas.pin()  # the designs must not depend on the BLAS thread count (see riplmi._blas)
from riplmi.synthesis import Synthesis, synthesize


def run(scenario="balance", **kwargs):
    """Run a closed-loop scenario of the MuJoCo pendulum; see :func:`riplmi.closed_loop.run`."""
    from riplmi.closed_loop import run as _run

    return _run(scenario, **kwargs)


def spectral_abscissa(A0, A1, tau, *, nodes=24):
    """Spectral abscissa and rightmost roots ``[(re, im), ...]`` of ``ẋ = A0 x + A1 x(t − τ)``
    (Chebyshev collocation with Newton refinement, in Rust). Bad input (shapes, non-finite
    values, a collocation matrix beyond ``MAX_SPECTRUM_SIDE``) is a :class:`RiplmiError`."""
    from riplmi import _native, checks

    A0 = checks.matrix("A0", A0)
    A1 = checks.matrix("A1", A1)
    tau = checks.number("tau", tau, ge=0.0)
    nodes = checks.integer("nodes", nodes, ge=2, le=checks.limit("MAX_SPECTRUM_SIDE"))
    return _native.spectral_abscissa(A0, A1, tau, nodes=nodes)

__all__ = [
    "RiplmiError",
    "Synthesis",
    "System",
    "__version__",
    "run",
    "spectral_abscissa",
    "synthesize",
    "systems",
]
