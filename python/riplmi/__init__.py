"""riplmi: synthesis, verification and validation of delay-robust LMI controllers.

The package is laid out by stage of the data flow, one subpackage each, a stage importing only
the stages below it (the contract in ``.importlinter``):

- :mod:`riplmi._util`: argument checks and limits, output directories, the BLAS thread pin;
- :mod:`riplmi.rig`: the MuJoCo pendulum (``plant``), its sensing chain (``estimator``), the
  scenarios;
- :mod:`riplmi.design`: the systems of plant (1), the LMI synthesis and its verified
  certificate, the gains;
- :mod:`riplmi.loop`: the native rollout engine, a scenario run to its verdict, the swing-up,
  the delay-differential simulation, trajectories and metrics;
- :mod:`riplmi.review`: Rerun recordings, figures, reports;
- :mod:`riplmi.sweeps`: robustness sweeps (local and Ray), their dataset and maps;
- :mod:`riplmi.suite`: the validation suite (scenario matrix, delay margins);
- :mod:`riplmi.cli`: the ``riplmi`` command.
"""

import importlib as _importlib
import importlib.abc as _importlib_abc
import importlib.util as _importlib_util
import sys as _sys
import warnings as _warnings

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


#: Modules that moved when the package was laid out by stage, under the names the documentation
#: of earlier versions used: importing one still works, with a DeprecationWarning.
_MOVED = {
    "controller": "riplmi.design.controller",
    "simulation": "riplmi.loop.simulation",
    "plant": "riplmi.rig.plant",
    "recording": "riplmi.review.recording",
    "swingup": "riplmi.loop.swingup",
    "dataset": "riplmi.sweeps.dataset",
}


def _moved(old: str):
    new = _MOVED[old]
    _warnings.warn(f"riplmi.{old} is now {new}; import it from there", DeprecationWarning, stacklevel=3)
    return _importlib.import_module(new)


class _MovedFinder(_importlib_abc.MetaPathFinder, _importlib_abc.Loader):
    """``import riplmi.plant`` (an old path) gives the module at its new place."""

    def find_spec(self, fullname, path=None, target=None):
        head, _, old = fullname.rpartition(".")
        if head == __name__ and old in _MOVED:
            return _importlib_util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return _moved(spec.name.rpartition(".")[2])

    def exec_module(self, module):
        pass


if not any(isinstance(f, _MovedFinder) for f in _sys.meta_path):
    _sys.meta_path.append(_MovedFinder())


def __getattr__(name: str):
    if name in _MOVED:
        return _moved(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
