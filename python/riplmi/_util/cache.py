"""The certificate cache: results that depend only on their inputs, stored content-addressed.

A certificate (a loop's margin, whether a sampled loop is covered) depends only on what it is
computed from: the system's matrices, the gain, the loop and its estimator, the delay class and
options, and the riplmi version. :func:`cached` stores each result under the SHA-256 of those
inputs (floats by their exact bits), in ``$XDG_CACHE_HOME/riplmi`` (default ``~/.cache/riplmi``;
``RIPLMI_CACHE_DIR`` overrides it), one JSON file an entry.

- **Safe with several processes**: an entry is written to a temporary file beside it and renamed
  into place (a reader sees a whole entry or none; two writers of one key write the same bytes).
- **Verified when read**: an entry carries the digest of its key and value; one that does not
  parse, does not match its key or its digest is removed and recomputed. A caller that can
  check a result independently (a certificate's matrices against its LMI) passes ``verify``; an
  entry that fails it is recomputed, never trusted.
- ``RIPLMI_NO_CACHE=1`` (every command's ``--no-cache``) turns it off; :func:`clear` empties it
  (``riplmi cache clear``). A cache that cannot be written (read-only, full) is skipped, never an
  error: it only saves time.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import numpy as np

__all__ = ["cache_dir", "enabled", "key", "cached", "clear", "info"]

#: The format of an entry; a change makes every older entry a miss.
FORMAT = 1


def cache_dir() -> str:
    """Where the entries live: ``RIPLMI_CACHE_DIR``, else ``$XDG_CACHE_HOME/riplmi``, else
    ``~/.cache/riplmi``."""
    d = os.environ.get("RIPLMI_CACHE_DIR")
    if d:
        return os.path.abspath(d)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(os.path.abspath(base), "riplmi")


def enabled() -> bool:
    """False when ``RIPLMI_NO_CACHE`` is set to anything but ``0`` or empty."""
    return os.environ.get("RIPLMI_NO_CACHE", "") in ("", "0")


def _canonical(x: Any) -> Any:
    """``x`` as JSON whose text is the same for the same values, bit for bit: floats by their
    hexadecimal form (so ``0.1`` and ``0.1 + 1e-17`` differ, ``-0.0`` and ``0.0`` too), arrays
    by shape and values, mappings with sorted keys."""
    if isinstance(x, np.ndarray):
        a = np.asarray(x, dtype=float)
        return {"shape": list(a.shape), "values": [float(v).hex() for v in a.ravel()]}
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x).hex()
    if isinstance(x, str) or x is None:
        return x
    if isinstance(x, dict):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canonical(v) for v in x]
    raise TypeError(f"cache key: cannot hash a {type(x).__name__}")


def _dumps(x: Any) -> str:
    return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=True)


def key(kind: str, inputs: Any) -> str:
    """The entry's address: SHA-256 of the kind, the riplmi version and the inputs."""
    from riplmi._native import __version__

    text = _dumps({"format": FORMAT, "kind": kind, "version": __version__, "inputs": _canonical(inputs)})
    return hashlib.sha256(text.encode()).hexdigest()


def _digest(k: str, value: Any) -> str:
    return hashlib.sha256((k + "\n" + _dumps(value)).encode()).hexdigest()


def _path(kind: str, k: str) -> str:
    return os.path.join(cache_dir(), kind, k[:2], f"{k}.json")


def _jsonable(x: Any) -> Any:
    """A result as JSON keeps it: NaN and infinities as strings are not needed (allow_nan)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _read(kind: str, k: str) -> tuple[bool, Any]:
    path = _path(kind, k)
    try:
        with open(path, encoding="utf-8") as fh:
            entry = json.load(fh)
        ok = (isinstance(entry, dict) and entry.get("key") == k and entry.get("kind") == kind
              and "value" in entry and entry.get("digest") == _digest(k, entry["value"]))
    except FileNotFoundError:
        return False, None
    except (OSError, ValueError, UnicodeDecodeError):
        ok = False
    if not ok:
        _remove(path)
        return False, None
    return True, entry["value"]


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _write(kind: str, k: str, value: Any) -> None:
    path = _path(kind, k)
    d = os.path.dirname(path)
    try:
        os.makedirs(d, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".partial-", suffix=".json", dir=d)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                # (the value's keys in their order: a hit gives the same report as the run that made it)
                json.dump({"key": k, "kind": kind, "value": value, "digest": _digest(k, value)}, fh, allow_nan=True)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            _remove(tmp)
            raise
    except OSError:
        pass  # a cache that cannot be written only costs time


def cached(kind: str, inputs: Any, compute: Callable[[], Any], *,
           verify: Callable[[Any], bool] | None = None) -> Any:
    """``compute()``, or the stored result of the same ``kind`` and ``inputs``.

    ``verify(value)`` (optional) checks a stored value independently of how it was made; an entry
    that fails it is recomputed and replaced. The value must be JSON (dicts, lists, numbers,
    strings, None); a stored value equals the computed one exactly (floats are written with
    enough digits to read back bit for bit)."""
    if not enabled():
        return compute()
    k = key(kind, inputs)
    hit, value = _read(kind, k)
    if hit and (verify is None or _verified(verify, value)):
        return value
    with _computing(kind, k):
        if not hit:
            # another process may have computed it while this one waited for the key
            hit, value = _read(kind, k)
            if hit and (verify is None or _verified(verify, value)):
                return value
        value = _jsonable(compute())
        _write(kind, k, value)
    return value


@contextmanager
def _computing(kind: str, k: str) -> Iterator[None]:
    """Hold the key's lock while its value is computed: a second process asking for the same
    key waits for the first one's result instead of solving the same LMI beside it (Ctrl-C
    still interrupts the wait). Without a writable cache, no lock: only time is at stake."""
    path = _path(kind, k) + ".lock"
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            pass
        yield
    finally:
        os.close(fd)


def _verified(verify: Callable[[Any], bool], value: Any) -> bool:
    try:
        return bool(verify(value))
    except Exception:  # noqa: BLE001 - a stored entry that cannot even be checked is not trusted
        return False


def info() -> dict[str, Any]:
    """The cache's place, its number of entries and their size in bytes."""
    d = cache_dir()
    count = size = 0
    for root, _, files in os.walk(d):
        for f in files:
            if _ours(f) and not f.startswith(".partial-") and not f.endswith(".lock"):
                count += 1
                try:
                    size += os.path.getsize(os.path.join(root, f))
                except OSError:
                    pass
    return {"dir": d, "entries": count, "bytes": size, "enabled": enabled()}


def _ours(name: str) -> bool:
    if name.endswith(".json.lock"):
        return _ours(name[:-5])
    stem = name[:-5] if name.endswith(".json") else ""
    return (len(stem) == 64 and all(c in "0123456789abcdef" for c in stem)) or (name.startswith(".partial-") and bool(stem))


def clear() -> dict[str, Any]:
    """Remove every entry (only files the cache wrote, and the folders they leave empty: a
    ``RIPLMI_CACHE_DIR`` pointed at another folder loses nothing else); returns what
    :func:`info` said before."""
    before = info()
    for root, _, files in os.walk(before["dir"], topdown=False):
        for f in files:
            if _ours(f):
                _remove(os.path.join(root, f))
        if root != before["dir"]:
            try:
                os.rmdir(root)
            except OSError:
                pass
    return before
