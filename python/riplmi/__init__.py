"""riplmi: synthesis, verification and validation of delay-robust LMI controllers.

The data flow, one module a stage: :mod:`riplmi.systems` (plant (1)) →
:mod:`riplmi.synthesis` (LMI → SDP → certificate, verified independently) → controller →
plant → trajectory → metrics, recording, report.
"""

from riplmi import systems
from riplmi._native import RiplmiError, System, spectral_abscissa
from riplmi._native import __version__
from riplmi import _blas

_blas.pin()  # the designs must not depend on the BLAS thread count (see riplmi._blas)
from riplmi.synthesis import Synthesis, synthesize


def run(scenario="balance", **kwargs):
    """Run a closed-loop scenario of the MuJoCo pendulum; see :func:`riplmi.closed_loop.run`."""
    from riplmi.closed_loop import run as _run

    return _run(scenario, **kwargs)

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
