"""Shared fixtures: the riplmi command as installed in the environment running pytest."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

try:  # the property-based tests draw the same examples on every run: CI does not depend on luck
    from hypothesis import settings as _hyp_settings

    _hyp_settings.register_profile("riplmi", derandomize=True, print_blob=True)
    _hyp_settings.load_profile("riplmi")
except ImportError:  # pragma: no cover
    pass


@pytest.fixture(autouse=True, scope="session")
def _own_certificate_cache(tmp_path_factory):
    """The tests share one certificate cache of their own (a fresh folder per test run, so no
    result comes from a user's cache or an earlier run); the CLI's child processes inherit it."""
    before = os.environ.get("RIPLMI_CACHE_DIR")
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # one cache for the run's workers (their temporary folders share a parent): a
        # certificate two tests need is solved once
        d = tmp_path_factory.getbasetemp().parent / "riplmi-cache"
        d.mkdir(exist_ok=True)
    else:
        d = tmp_path_factory.mktemp("riplmi-cache")
    os.environ["RIPLMI_CACHE_DIR"] = str(d)
    yield
    if before is None:
        os.environ.pop("RIPLMI_CACHE_DIR", None)
    else:
        os.environ["RIPLMI_CACHE_DIR"] = before


def _riplmi(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "riplmi", *args], capture_output=True, text=True, timeout=timeout,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


@pytest.fixture
def riplmi_cli():
    """Run ``riplmi ARGS...`` and return the completed process."""
    return _riplmi


@pytest.fixture
def synth_json(riplmi_cli):
    """Run ``riplmi synth --json ARGS...``; return (exit code, parsed JSON)."""

    def run(*args: str):
        p = riplmi_cli("synth", "--json", *args)
        return p.returncode, json.loads(p.stdout)

    return run


@pytest.fixture
def rerun_exe():
    """The ``rerun`` command of the environment running pytest (rerun-sdk's CLI)."""
    import shutil

    exe = os.path.join(os.path.dirname(sys.executable), "rerun")
    return exe if os.path.exists(exe) else shutil.which("rerun")


@pytest.fixture
def store(tmp_path, monkeypatch):
    """An empty certificate cache of the test's own (its folder, not yet made), the cache on."""
    d = tmp_path / "cache"
    monkeypatch.setenv("RIPLMI_CACHE_DIR", str(d))
    monkeypatch.delenv("RIPLMI_NO_CACHE", raising=False)
    return d
