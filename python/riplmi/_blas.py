"""One BLAS thread for the designs: the same gain whatever the machine, the engine, the worker.

The crate's SDP solver (Clarabel) runs on the system OpenBLAS, whose threaded kernels split
sums differently for different thread counts: the same LMI gave gains that differ in the last
digits with ``OMP_NUM_THREADS=1`` (as in a Ray worker, which Ray sets to its task's CPUs) and
without it (all cores), and so sweep rows that differ. The problems are small (a few hundred
unknowns), where the threads only cost time (measured: a 64-sample sweep took 8.0 s unpinned, 2.2-2.9 s pinned, on
2 busy cores). So the OpenBLAS the extension loaded is set to one thread when riplmi is imported
(``RIPLMI_BLAS_THREADS`` overrides the count, for experiments).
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


def pin(count: int | None = None) -> bool:
    """Set the extension's OpenBLAS to ``count`` threads (default ``RIPLMI_BLAS_THREADS`` or 1);
    False when no OpenBLAS is loaded (nothing to pin)."""
    lib = _lib()
    if lib is None or not hasattr(lib, "openblas_set_num_threads"):
        return False
    n = count if count is not None else int(os.environ.get("RIPLMI_BLAS_THREADS", "1") or 1)
    lib.openblas_set_num_threads(ctypes.c_int(max(1, n)))
    return True


def threads() -> int | None:
    """The extension's OpenBLAS thread count (None when none is loaded)."""
    lib = _lib()
    if lib is None or not hasattr(lib, "openblas_get_num_threads"):
        return None
    return int(lib.openblas_get_num_threads())
