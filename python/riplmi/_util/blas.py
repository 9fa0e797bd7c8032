"""One BLAS thread for the designs: the same gain whatever the machine, the engine, the worker.

The crate's SDP solver (Clarabel) runs on the system OpenBLAS, whose threaded kernels split
sums differently for different thread counts: the same LMI gave gains that differ in the last
digits with ``OMP_NUM_THREADS=1`` (as in a Ray worker, which Ray sets to its task's CPUs) and
without it (all cores), and so sweep rows that differ. The problems are small (a few hundred
unknowns), where the threads only cost time (measured: a 64-sample sweep took 8.0 s unpinned, 2.2-2.9 s pinned, on
2 busy cores). So the OpenBLAS the extension loaded is set to one thread when riplmi is imported
(``RIPLMI_BLAS_THREADS`` overrides the count, for experiments).

The OpenBLAS builds that NumPy and SciPy ship (``libscipy_openblas*``, loaded beside the system
one) are set to the same count, when riplmi is imported (NumPy's) and after riplmi's own SciPy
imports (:func:`pin` again, see ``riplmi.rig.estimator``): their worker threads, once woken by one
small product (the Kalman design, a ``4×4`` inverse), spin for up to seconds waiting for more
work, and on a 2-core machine that took a core from the rollouts that ran next (a sweep on 2
threads, the benchmarks' open-loop baseline).
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["pin", "threads"]

def _lib():
    for name in ("libopenblas.so.0", "libopenblas.so"):
        try:
            # RTLD_NOLOAD: only the instance the extension already loaded, never a second one
            return ctypes.CDLL(name, mode=getattr(os, "RTLD_NOLOAD", 0) | ctypes.RTLD_GLOBAL)
        except OSError:
            continue
    return None


def _bundled() -> list[str]:
    """Paths of the NumPy/SciPy OpenBLAS builds loaded in this process (``/proc/self/maps``)."""
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line and ".so" in line}
    except OSError:
        return []
    return sorted(p for p in paths if os.path.basename(p).startswith("libscipy_openblas"))


def _count(count: int | None) -> int:
    return max(1, count if count is not None else int(os.environ.get("RIPLMI_BLAS_THREADS", "1") or 1))


def pin(count: int | None = None) -> bool:
    """Set the extension's OpenBLAS to ``count`` threads (default ``RIPLMI_BLAS_THREADS`` or 1),
    and every NumPy/SciPy OpenBLAS loaded in the process; False when the extension's
    OpenBLAS is not loaded (nothing to pin for the designs)."""
    n = _count(count)
    for path in _bundled():
        try:
            lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0))
        except OSError:
            continue
        for sym in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads"):
            if hasattr(lib, sym):
                getattr(lib, sym)(ctypes.c_int(n))
                break
    lib = _lib()
    if lib is None or not hasattr(lib, "openblas_set_num_threads"):
        return False
    lib.openblas_set_num_threads(ctypes.c_int(n))
    return True


def threads() -> int | None:
    """The extension's OpenBLAS thread count (None when none is loaded)."""
    lib = _lib()
    if lib is None or not hasattr(lib, "openblas_get_num_threads"):
        return None
    return int(lib.openblas_get_num_threads())


_scipy_pinned = False


def scipy_linalg():
    """``scipy.linalg``, its OpenBLAS pinned like the others (:func:`pin`) the first time."""
    global _scipy_pinned
    import scipy.linalg

    if not _scipy_pinned:
        _scipy_pinned = True
        pin()
    return scipy.linalg
