"""riplmi: synthesis, verification and validation of delay-robust LMI controllers.

The data flow, one module a stage: :mod:`riplmi.systems` (plant (1)) →
:mod:`riplmi.synthesis` (LMI → SDP → certificate, verified independently) → controller →
plant → trajectory → metrics, recording, report.
"""

from riplmi import systems
from riplmi._native import RiplmiError, System, spectral_abscissa
from riplmi._native import __version__
from riplmi.synthesis import Synthesis, synthesize

__all__ = [
    "RiplmiError",
    "Synthesis",
    "System",
    "__version__",
    "spectral_abscissa",
    "synthesize",
    "systems",
]
