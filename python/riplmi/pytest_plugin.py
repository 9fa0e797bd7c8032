"""pytest support: ``assert riplmi.run("balance").passed`` works in any test; this plugin (loaded
through the ``pytest11`` entry point) adds the ``slow`` marker, a ``rip_scenario`` fixture that
runs a scenario and fails the test with the scenario's reason, and ``--riplmi-record DIR`` to keep
a Rerun recording of every scenario a test runs."""

from __future__ import annotations

import os
import re

import pytest


def pytest_addoption(parser):
    parser.addoption("--riplmi-record", metavar="DIR", default=None,
                     help="keep a Rerun recording of every scenario run through the rip_scenario fixture")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a long rollout (deselect with -m 'not slow')")


@pytest.fixture
def rip_scenario(request):
    """``rip_scenario(name, **overrides)`` runs a closed-loop scenario and returns its result;
    a scenario expected to pass that fails, fails the test with its reason and metrics."""
    import riplmi

    record = request.config.getoption("--riplmi-record")

    def run(name="balance", **kw):
        if record and "save" not in kw:
            os.makedirs(record, exist_ok=True)
            safe = re.sub(r"[^A-Za-z0-9_.-]", "_", request.node.name)
            kw["save"] = os.path.join(record, f"{safe}-{name}.rrd")
        r = riplmi.run(name, **kw)
        if r.scenario.expect == "pass" and not r.passed:
            pytest.fail(f"scenario {name} failed: {r.reason} (metrics: {r.metrics})", pytrace=False)
        return r

    return run
