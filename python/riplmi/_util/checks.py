"""Checks of what a caller passed in, before any work: one-line :class:`RiplmiError` naming the
field (and the limit, for sizes), never a TypeError, an AttributeError or a traceback.

The size limits live in the Rust crate (``riplmi::limits``) and are read through
:func:`limit`, so ``RIPLMI_<NAME>`` in the environment raises them for the CLI and the Python API
alike; the limits of the Python layer (closed-loop steps, sweep samples, margin runs) are here,
overridable the same way.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from typing import Any, Iterable

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError

__all__ = ["limit", "require", "number", "integer", "string", "flag", "system", "matrix", "vector", "out_file", "writable", "steps", "strings", "mapping", "stream",
           "read_file", "PY_LIMITS"]

#: Limits of the Python layer: name -> (default, what it bounds). Overridable by RIPLMI_<NAME>.
PY_LIMITS = {
    # 2·10⁶ physics steps of the closed loop: ~100 bytes each recorded (200 MB), about a minute
    "MAX_RUN_STEPS": (2_000_000, "physics steps of one closed-loop run (duration / timestep, and tau / timestep)"),
    # 10⁴ sweep samples of the default 10 s run take hours on 2 processes: a whole night's CI at most
    "MAX_SWEEP_SAMPLES": (10_000, "samples of a robustness sweep"),
    # the delay margins bisect at most this much delay (s); longer delays are no margin of a 500 Hz loop
    "MAX_MARGIN_DELAY": (10, "largest loop delay (s) a delay-margin search may try"),
    # processes of validate --jobs: each holds a MuJoCo model and its run (~100 MB at the step limit)
    "MAX_JOBS": (64, "processes of riplmi validate"),
}


def limit(name: str) -> int:
    """A limit by name (``MAX_STEPS``, ``MAX_RUN_STEPS``, ...), after ``RIPLMI_<NAME>``."""
    if name in PY_LIMITS:
        var = f"RIPLMI_{name}"
        raw = os.environ.get(var)
        if raw is None:
            return PY_LIMITS[name][0]
        try:
            v = int(raw.strip())
        except ValueError:
            v = 0
        if v < 1:
            raise RiplmiError(f"{var}: must be a whole number >= 1, got {raw!r}")
        return v
    return _native.limit(name)


def require(field: str, value: float, name: str, what: str) -> None:
    """A one-line error unless ``value <= limit(name)``."""
    lim = limit(name)
    if not value <= lim:  # (NaN and inf fail too)
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        raise RiplmiError(f"{field}: {what} {shown} exceeds the limit of {lim} (raise it with RIPLMI_{name})")


def steps(field: str, span: float, step: float, name: str, what: str, *, plus: int = 0) -> int:
    """The whole number of steps ``round(span / step) + plus`` within ``limit(name)`` (a one-line
    error naming ``field``); a quotient that overflows (a subnormal step, a span of 1e308) is
    over the limit, never an OverflowError of ``round``."""
    q = float(span) / float(step) + plus
    require(field, abs(q), name, what)
    return int(round(q))


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def number(field: str, v: Any, *, gt: float | None = None, ge: float | None = None, le: float | None = None,
           none: bool = False) -> float | None:
    """A finite real number (a ``bool`` is not one), with optional bounds."""
    if v is None and none:
        return None
    if not _is_number(v):
        raise RiplmiError(f"{field}: must be a number, got {type(v).__name__}")
    x = float(v)
    if not math.isfinite(x):
        raise RiplmiError(f"{field}: must be finite, got {x}")
    if gt is not None and not x > gt:
        raise RiplmiError(f"{field}: must be > {gt:g}, got {x:g}")
    if ge is not None and not x >= ge:
        raise RiplmiError(f"{field}: must be >= {ge:g}, got {x:g}")
    if le is not None and not x <= le:
        raise RiplmiError(f"{field}: must be <= {le:g}, got {x:g}")
    return x


def integer(field: str, v: Any, *, ge: int | None = None, le: int | None = None, none: bool = False) -> int | None:
    """A whole number (``int`` or an integral NumPy integer; not a bool, not a float)."""
    if v is None and none:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise RiplmiError(f"{field}: must be a whole number, got {type(v).__name__}")
    k = int(v)
    if ge is not None and k < ge:
        raise RiplmiError(f"{field}: must be >= {ge}, got {k}")
    if le is not None and k > le:
        raise RiplmiError(f"{field}: must be <= {le}, got {k}")
    return k


def string(field: str, v: Any, *, choices: Iterable[str] | None = None, none: bool = False) -> str | None:
    """A non-empty string, one of ``choices`` when given."""
    if v is None and none:
        return None
    if isinstance(v, os.PathLike):
        v = os.fspath(v)
    if not isinstance(v, str):
        raise RiplmiError(f"{field}: must be a string, got {type(v).__name__}")
    if not v:
        raise RiplmiError(f"{field}: must not be empty")
    if "\0" in v:
        raise RiplmiError(f"{field}: must not contain a NUL character")
    if choices is not None:
        choices = list(choices)
        if v not in choices:
            raise RiplmiError(f"{field}: must be one of {', '.join(choices)}, got {v!r}")
    return v


def strings(field: str, v: Any, *, length: int | None = None, none: bool = False) -> list[str] | None:
    """A list (or tuple) of strings, of ``length`` when given."""
    if v is None and none:
        return None
    if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)):
        raise RiplmiError(f"{field}: must be a list of strings, got {type(v).__name__}")
    for x in v:
        if not isinstance(x, str):
            raise RiplmiError(f"{field}: must be a list of strings, got an item of type {type(x).__name__}")
    if length is not None and len(v) != length:
        raise RiplmiError(f"{field}: expected {length} names, got {len(v)}")
    return list(v)


def mapping(field: str, v: Any, *, none: bool = False) -> dict | None:
    """A dict."""
    if v is None and none:
        return None
    if not isinstance(v, dict):
        raise RiplmiError(f"{field}: must be a table (dict), got {type(v).__name__}")
    return v


def stream(field: str, v: Any, *, none: bool = True):
    """A text stream (with ``write``)."""
    if v is None and none:
        return None
    if not callable(getattr(v, "write", None)):
        raise RiplmiError(f"{field}: must be a text stream (with write), got {type(v).__name__}")
    return v


def flag(field: str, v: Any) -> bool:
    """A bool (or a NumPy bool)."""
    if not isinstance(v, (bool, np.bool_)):
        raise RiplmiError(f"{field}: must be True or False, got {type(v).__name__}")
    return bool(v)


def system(field: str, v: Any):
    """A :class:`riplmi.System`."""
    if not isinstance(v, _native.System):
        raise RiplmiError(f"{field}: must be a riplmi.System (riplmi.design.systems.get or load), got {type(v).__name__}")
    return v


def matrix(field: str, v: Any, *, shape: tuple[int | None, int | None] | None = None, none: bool = False) -> np.ndarray | None:
    """A finite 2-D float array (contiguous), of ``shape`` when given (None: any size)."""
    if v is None and none:
        return None
    if isinstance(v, (str, bytes, dict)) or v is None:
        raise RiplmiError(f"{field}: must be a numeric matrix, got {type(v).__name__}")
    try:
        a = np.array(v, dtype=float, ndmin=2)
    except (TypeError, ValueError, OverflowError):
        raise RiplmiError(f"{field}: not a numeric matrix") from None
    if a.ndim != 2:
        raise RiplmiError(f"{field}: expected a 2-D matrix, got {a.ndim} dimensions")
    if a.size and not np.all(np.isfinite(a)):
        raise RiplmiError(f"{field}: contains a non-finite value")
    if shape is not None:
        want = tuple("k" if s is None else s for s in shape)
        if any(s is not None and s != g for s, g in zip(shape, a.shape)):
            raise RiplmiError(f"{field}: expected {want[0]} x {want[1]}, got {a.shape[0]} x {a.shape[1]}")
    return np.ascontiguousarray(a)


def vector(field: str, v: Any, *, length: int | None = None, none: bool = False) -> np.ndarray | None:
    """A finite 1-D float array of ``length`` when given."""
    if v is None and none:
        return None
    if isinstance(v, (str, bytes, dict)) or v is None or np.isscalar(v) and not _is_number(v):
        raise RiplmiError(f"{field}: must be a list of numbers, got {type(v).__name__}")
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise RiplmiError(f"{field}: not a list of numbers") from None
    if a.ndim > 1 and sum(s > 1 for s in a.shape) > 1:
        raise RiplmiError(f"{field}: expected a vector, got shape {a.shape}")
    a = a.ravel()
    if not np.all(np.isfinite(a)):
        raise RiplmiError(f"{field}: must be finite numbers")
    if length is not None and a.size != length:
        raise RiplmiError(f"{field}: expected {length} values, got {a.size}")
    return np.ascontiguousarray(a)


def out_file(field: str, path: Any, suffixes: tuple[str, ...]) -> str:
    """A file to be written: a string ending in one of ``suffixes`` (the format written), not a
    directory, in an existing writable directory. Checked before any work."""
    path = string(field, path)
    if os.path.isdir(path) or path.endswith(os.sep):
        raise RiplmiError(f"{field}: {path} is a directory, not a file")
    if not path.lower().endswith(suffixes):
        raise RiplmiError(f"{field}: {path}: the file written is {' or '.join(suffixes)}; name it so")
    writable(field, path)
    return path


def writable(field: str, path: str, *, directory: bool = False) -> None:
    """A one-line error, before any work, unless a file (or with ``directory`` a directory) can
    be written at ``path`` as riplmi writes (a temporary name beside it, renamed onto it): not a
    symbolic link that resolves to nothing (dangling, or a loop), its directory there, writable in
    fact (a file created and removed there: read-only mounts, immutable directories), an existing
    file open for writing (immutable files), and space left on the device."""
    import errno
    import tempfile

    if os.path.islink(path):
        try:
            os.stat(path)
        except OSError as e:
            why = "a loop of symbolic links" if e.errno == errno.ELOOP else "a symbolic link to nothing"
            raise RiplmiError(f"{field}: {path}: {why}") from None
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise RiplmiError(f"{field}: {path}: directory {d} does not exist")
    if not os.access(d, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise RiplmiError(f"{field}: {path}: not writable")
    if os.path.isfile(path) and not directory:
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as e:
            raise RiplmiError(f"{field}: {path}: not writable: {e.strerror or e}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".riplmi-probe-", dir=d)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise RiplmiError(f"{field}: {path}: cannot write in {d}: {e.strerror or e}") from None
    try:
        st = os.statvfs(d)
    except OSError:
        return
    if st.f_blocks > 0 and st.f_bavail == 0:
        raise RiplmiError(f"{field}: {path}: no space left on the device of {d}")


def read_toml(field: str, path: Any) -> dict:
    """A TOML file read as :func:`read_file` reads it, parsed; a one-line error naming the file
    (and where it fails to parse)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    text = read_file(field, path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RiplmiError(f"{path}: {e}") from None


def read_file(field: str, path: Any, *, binary: bool = False) -> str | bytes:
    """The contents of a file to read (UTF-8 text unless ``binary``), within ``MAX_FILE_BYTES``;
    a one-line error for a missing, unreadable, binary or oversized file."""
    path = string(field, path)
    try:
        if os.path.isdir(path):
            raise RiplmiError(f"{field}: cannot read {path}: is a directory")
        size = os.path.getsize(path)
        require(field, size, "MAX_FILE_BYTES", f"{path}: a file of bytes:")
        with open(path, "rb") as fh:
            raw = fh.read(limit("MAX_FILE_BYTES") + 1)
    except OSError as e:
        raise RiplmiError(f"{field}: cannot read {path}: {e.strerror or e}") from None
    if binary:
        return raw
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RiplmiError(f"{field}: {path}: not a UTF-8 text file (byte {e.start})") from None
