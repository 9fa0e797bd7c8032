"""riplmi: synthesis, verification and validation of delay-robust LMI controllers.

The data flow, one module a stage: :mod:`riplmi.design.systems` (plant (1)) →
:mod:`riplmi.design.synthesis` (LMI → SDP → certificate, verified independently) → controller →
plant → trajectory → metrics, recording, report.
"""

from riplmi.design import systems
from riplmi._native import RiplmiError, System
from riplmi._native import __version__
from riplmi._util import blas as _blas

_blas.pin()  # the designs must not depend on the BLAS thread count (see riplmi._util.blas)
from riplmi.design.synthesis import Synthesis, synthesize


def run(scenario="balance", **kwargs):
    """Run a closed-loop scenario of the MuJoCo pendulum; see :func:`riplmi.loop.closed_loop.run`."""
    from riplmi.loop.closed_loop import run as _run
    from riplmi.review.recording import RipStream

    kwargs.setdefault("recorder", RipStream)
    return _run(scenario, **kwargs)


def spectral_abscissa(A0, A1, tau, *, nodes=24):
    """Spectral abscissa and rightmost roots ``[(re, im), ...]`` of ``ẋ = A0 x + A1 x(t − τ)``
    (Chebyshev collocation with Newton refinement, in Rust). Bad input (shapes, non-finite
    values, a collocation matrix beyond ``MAX_SPECTRUM_SIDE``) is a :class:`RiplmiError`."""
    from riplmi import _native
    from riplmi._util import checks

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
