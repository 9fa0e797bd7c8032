"""dd-loop from Python and the command line, certificates with a stated margin, the dd-loop
scenarios, and the margins table's rule that a certified margin never exceeds a measured one."""

import json

import numpy as np
import pytest

import riplmi
from riplmi import _native
from riplmi.loop import closed_loop
from riplmi.suite import margins
from riplmi.rig import scenarios
from riplmi.design import systems
from riplmi.suite import validate
from riplmi._native import RiplmiError
from riplmi.rig.scenarios import loop_delay_bound
from riplmi.design.synthesis import max_loop_delay, synthesize


@pytest.fixture(scope="module")
def rip_max():
    return max_loop_delay(systems.get("rip-mujoco"))


def test_certified_loop_margin_is_below_the_spectral_prediction(rip_max):
    # the certificate covers every constant h <= h̄, so the linearisation must be stable there:
    # the predicted (spectral) margin of the same gain can only be larger
    r = rip_max
    h = r.loop_search["certified"]
    assert r.feasible and r.loop_delay == h and 0.01 < h < 0.2
    assert r.loop_search["refused"] - h <= r.loop_search["resolution"]
    v = r.verification
    assert v["verified"] and v["achieved_margin"] >= v["margin"] == 1e-2
    pred = margins.predicted(r.F)["margin"]
    assert pred is not None and pred > h
    s = systems.get("rip-mujoco")
    for hh in np.linspace(0.0, h, 5):
        assert _native.loop_abscissa(s, np.ascontiguousarray(r.F), float(hh)) < 0


def test_dd_loop_bad_input_names_the_field():
    s = systems.get("rip-mujoco")
    with pytest.raises(ValueError, match=r"^loop_delay: required by dd-loop"):
        synthesize(s, method="dd-loop")
    with pytest.raises(ValueError, match=r"^loop_delay: must be finite and >= 0"):
        synthesize(s, method="dd-loop", loop_delay=-0.01)
    with pytest.raises(RiplmiError, match=r"^controller: dd-loop needs the loop delay"):
        riplmi.design.controller.resolve("dd-loop", s)


def test_synth_cli_dd_loop(riplmi_cli, synth_json):
    rc, d = synth_json("--system", "rip-mujoco", "--method", "dd-loop", "--loop-delay", "0.01")
    assert rc == 0 and d["status"] == "feasible" and d["method"] == "dd-loop" and d["loop_delay"] == 0.01
    assert d["verification"]["achieved_margin"] >= d["verification"]["margin"]
    p = riplmi_cli("synth", "--system", "rip-mujoco", "--method", "dd-loop", "--loop-delay", "0.01")
    assert p.returncode == 0
    assert "class    fast-varying, every 0 <= h(t) <= 0.01 s" in p.stdout and "relative margin" in p.stdout
    for args, needle in [(["--method", "dd-loop"], "--loop-delay: required"),
                         (["--method", "dd-loop", "--loop-delay", "-1"], "--loop-delay"),
                         (["--method", "dd-loop", "--loop-delay", "soon"], "--loop-delay"),
                         (["--method", "di", "--loop-delay", "0.01"], "--loop-delay: only --method dd-loop"),
                         (["--method", "di", "--relative-margin", "2"], "relative_margin")]:
        p = riplmi_cli("synth", "--system", "rip-mujoco", *args)
        assert p.returncode == 2, (args, p.stdout, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr, p.stderr


def test_synth_cli_reports_the_margin_of_di(synth_json):
    rc, d = synth_json("--system", "rip-mujoco", "--method", "di")
    v = d["verification"]
    assert rc == 0 and v["margin"] == 1e-2 and v["achieved_margin"] >= 1e-2


def test_scenario_design_loop_delay_is_checked():
    base = scenarios.get("balance")
    with pytest.raises(RiplmiError, match=r"design_loop_delay: only the dd-loop controller"):
        base.with_(design_loop_delay=0.01)
    for bad in (-0.01, "soon", float("nan")):
        with pytest.raises(RiplmiError, match=r"design_loop_delay: must be a finite number >= 0"):
            base.with_(controller="dd-loop", design_loop_delay=bad)
    sc = base.with_(controller="dd-loop", design_loop_delay=0.01)
    assert sc.design_loop_delay == 0.01
    # the loop's own bound: period + latency + jitter + delays
    assert loop_delay_bound(base) == pytest.approx(0.002 + 0.001 + 0.00005)
    # the samples on the grid, the jitter an uncertainty of its own (the analysis margins)
    assert loop_delay_bound(base, jitter=False) == pytest.approx(0.002 + 0.001)


def test_dd_loop_scenario_runs_within_its_certified_margin(rip_max):
    sc = scenarios.get("balance-dd-loop")
    F, _, info, _ = closed_loop.resolve_gain(sc, sc.tau)
    assert info["source"] == "dd-loop" and info["loop_delay"] == rip_max.loop_delay
    np.testing.assert_array_equal(F, rip_max.F)
    # the whole loop of the scenario is inside the certified bound
    assert loop_delay_bound(sc) <= info["loop_delay"]
    r = closed_loop.run(sc)
    assert r.passed, r.reason


def test_dd_loop_at_twice_the_measured_margin_falls():
    sc = scenarios.get("dd-loop-twice-margin")
    assert sc.expect == "fail"
    r = closed_loop.run(sc)
    assert not r.passed and "fell" in r.reason


MARGINS = """
[scenario.a]
base = "paper-gain"
duration = 1.0

[margins]
scenario = "balance"
controllers = ["dd-loop"]
duration = 2.0
"""


def test_a_certified_margin_above_the_measured_one_fails_the_run(tmp_path, monkeypatch):
    # stand-in for MuJoCo failing at 10 ms of actuation delay: the certificate promises about
    # 45 ms, so the suite must fail, naming the row
    monkeypatch.setattr(margins, "measured", lambda sc, h_max=0.2: {"margin": 0.01, "runs": 1})
    p = tmp_path / "m.toml"
    p.write_text(MARGINS)
    data = validate.validate(validate.load_matrix(str(p)), str(tmp_path / "o"))
    row = data["delay_margins"][0]
    assert row["consistent"] is False and "above the one measured on ideal" in row["inconsistency"]
    assert not data["passed"] and "margins:dd-loop" in data["failed"]
    md = (tmp_path / "o" / "report.md").read_text()
    assert "| dd-loop |" in md and "certified actuation" in md
    # and a measured margin above the certified one passes
    monkeypatch.setattr(margins, "measured", lambda sc, h_max=0.2: {"margin": 0.06, "runs": 1})
    data = validate.validate(validate.load_matrix(str(p)), str(tmp_path / "o2"))
    assert data["delay_margins"][0]["consistent"] is True and data["passed"]
    rep = json.loads((tmp_path / "o2" / "report.json").read_text())
    row = rep["delay_margins"][0]
    assert row["certified"] == pytest.approx(row["certified_actuation"] + loop_delay_bound(scenarios.get("balance")))
