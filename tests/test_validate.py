"""The rollout suite: the matrix, outcomes, reports a CI system reads, the batched sweep."""

import os
import json
import math
import xml.etree.ElementTree as ET

import pytest

import riplmi
from riplmi.rig import scenarios
from riplmi.sweeps import sweep
from riplmi.suite import validate


def _matrix(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


SMALL = """
[defaults]
duration = 3.0

[scenario.ok]
base = "balance"

[scenario.expected-bad]
base = "paper-gain"

[scenario.crashes]
design_system = "rip-paper"
description = "di on the paper's (12) as printed: no certificate exists, found only when the run synthesises"

[scenario.dde-10x]
kind = "dde"
description = "Example A at 10x uncertainty, printed gain"
uncertainty_scale = 10.0
x0 = [-5.0, 8.0, 4.0]
expect = "fail"
reason = "no certificate exists at 10x"

[sweep]
method = "grid"
duration = 4.0

[sweep.grid]
pendulum_mass_scale = [0.9, 1.2]
play = [0.005, 0.06]
"""


def test_suite_reports_outcomes_and_keeps_going_after_a_crash(riplmi_cli, tmp_path):
    out = tmp_path / "val"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, SMALL), "--out", str(out))
    # the crash is a required scenario ending in error: the suite fails, the rest still ran
    assert p.returncode == 1, p.stderr
    rep = json.loads((out / "report.json").read_text())
    outcome = {r["name"]: r["outcome"] for r in rep["scenarios"]}
    assert outcome == {"ok": "pass", "expected-bad": "xfail", "crashes": "error", "dde-10x": "xfail"}
    assert rep["failed"] == ["crashes"]
    # junit: one testcase per scenario, read back by a parser as a CI system would
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    # (and one for the sweep: its errors show in CI too)
    assert set(cases) == set(outcome) | {"sweep"}
    assert cases["sweep"].find("error") is None
    assert cases["crashes"].find("error") is not None and "no controller" in cases["crashes"].find("error").get("message")
    assert cases["expected-bad"].find("skipped") is not None
    assert cases["ok"].find("failure") is None and cases["ok"].find("error") is None
    assert suite.get("errors") == "1" and suite.get("failures") == "0"
    # recordings of failures only, readable by the viewer's tools
    assert (out / "recordings" / "expected-bad.rrd").exists() and not (out / "recordings" / "ok.rrd").exists()
    # the grid sweep: 4 samples, the boundary in play
    s = rep["sweep"]
    assert s["samples"] == 4 and s["method"] == "grid"
    assert 0 < s["pass_fraction"] < 1
    assert s["boundary"]["play"]["largest_passing"] == 0.005 and s["boundary"]["play"]["smallest_failing"] == 0.06
    assert s["boundary"]["play"]["kind"] == "below" and "between" in s["boundary"]["play"]["boundary"]
    md = (out / "report.md").read_text()
    assert "**error**" in md and "sweep_scatter.png" in md and (out / "sweep_scatter.png").exists()
    # the report names the matrix by its path and the versions it ran with, and cites the repository
    assert os.path.isabs(rep["matrix"]) and f"Matrix: `{rep['matrix']}`" in md
    assert set(rep["versions"]) == {"riplmi", "mujoco", "rerun"} and f"MuJoCo {rep['versions']['mujoco']}" in md
    assert "docs/paper.md" in md and "ERRATA" not in md and "shared/paper" not in md


def test_junit_is_red_exactly_where_the_job_fails(riplmi_cli, tmp_path):
    """A failing scenario that is not required leaves the job green, so its junit test case is
    skipped with the reason, not a failure; a required one that fails is a failure. Times are
    the runs' own."""
    tight = 'base = "balance"\nduration = 1.5\ncriteria = { max_abs_alpha = 0.01 }\n'
    text = f'[scenario.optional]\n{tight}required = false\n[scenario.ok]\nbase = "balance"\nduration = 1.5\n'
    out = tmp_path / "green"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(out))
    assert p.returncode == 0, p.stdout + p.stderr
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    assert suite.findall(".//failure") == [] and suite.get("failures") == "0"
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    skip = cases["optional"].find("skipped")
    assert skip is not None and skip.get("message").startswith("not required: failed: max_abs_alpha")
    assert suite.get("skipped") == "1" and all(float(c.get("time")) > 0 for c in cases.values())
    md = (out / "report.md").read_text()
    assert "| `optional` | fail (not required) |" in md and "| `ok` | **pass** |" in md
    # the measured column gives the drive in its units beside the loads the criteria bound
    ok = json.loads((out / "report.json").read_text())
    m = next(r for r in ok["scenarios"] if r["name"] == "ok")["metrics"]
    row = next(line for line in md.splitlines() if line.startswith("| `ok` |"))
    assert f"current peak {m['current_peak']:.3g} A, RMS {m['current_rms_run']:.3g} A" in row
    assert f"winding peak {m['winding_temperature_peak']:.4g} °C" in row
    out = tmp_path / "red"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, f"[scenario.needed]\n{tight}"), "--out", str(out))
    assert p.returncode == 1
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    (case,) = suite.findall("testcase")
    assert case.find("failure") is not None and suite.get("failures") == "1"


def test_a_failure_expected_to_pass_fails_the_run(riplmi_cli, tmp_path):
    text = '[scenario.tight]\nbase = "balance"\nduration = 2.0\ncriteria = { max_abs_alpha = 0.01 }\n'
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(tmp_path / "o"))
    assert p.returncode == 1 and "fail   tight: max_abs_alpha" in p.stdout
    text = '[scenario.loose]\nbase = "balance"\nduration = 2.0\ncriteria = { settling_time = 2.0 }\n'
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(tmp_path / "o2"))
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.parametrize(
    "text, where, needle",
    [
        ('[scenario.a]\nbase = "balance"\nfoo = 1\n', ":3: scenario.a.foo:", "unknown key"),
        ('[scenario.a]\nbase = "balance"\nduration = "long"\n', ":3: scenario.a.duration:", "must be float, got str"),
        ('[scenario.a]\nbase = "balance"\n[sweep]\nmethod = "grid"\n[sweep.grid]\n', ":5: sweep.grid:", "empty"),
        ('[scenario.a]\nbase = "balance"\n[sweep]\nmethod = "grid"\n[sweep.grid]\nplay = []\n', ":6: sweep.grid.play:", "empty"),
        ('[scenario.a]\nbase = "balance"\ncriteria = { overshoot = 0.1 }\n', ":3: scenario.a.overshoot:", "unknown metric"),
        ('[scenario.a]\nbase = "nope"\n', ":2: scenario.a.base:", "unknown scenario 'nope'"),
        ('[scenario.a]\nbase = "balance"\nvariant = { play = -1.0 }\n', ":3: scenario.a.play:", "must be >= 0"),
        ('[scenario.a]\nbase = "balance"\nx0 = [1, 2\n', "m.toml:3:", "Unclosed array"),
        # an empty file has no line to name (it was reported at line 0)
        ("", "m.toml: the file is empty", "needs at least one"),
        ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\nexpect_outcome = "stable"\n',
         ":5: scenario.d.expect_outcome:", "must be one of converged, bounded, diverged"),
        ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\ntol = 0.01\n',
         ":5: scenario.d.tol:", "unknown key for a dde scenario"),
    ],
)
def test_bad_matrix_exits_2_with_file_line_and_key(riplmi_cli, tmp_path, text, where, needle):
    path = _matrix(tmp_path, text)
    p = riplmi_cli("validate", "--matrix", path, "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stdout + p.stderr
    msg = p.stderr.strip()
    assert len(msg.splitlines()) == 1 and path in msg and where in msg and needle in msg, msg
    assert not (tmp_path / "o").exists()


DDE = """
[scenario.printed-bounded]
kind = "dde"
description = "Example A, printed gain, uncertainty of (8): settles on a ball"
x0 = [10.0, 4.0, -6.0]
expect_outcome = "bounded"

[scenario.printed-converges]
kind = "dde"
description = "the same, expected (wrongly) to converge"
x0 = [10.0, 4.0, -6.0]

[scenario.nominal]
kind = "dde"
description = "Example A without uncertainty, printed gain"
uncertainty_scale = 0.0
x0 = [10.0, 4.0, -6.0]

[scenario.nominal-said-to-diverge]
kind = "dde"
description = "the same, expected to diverge: an unexpected pass is not fatal"
uncertainty_scale = 0.0
x0 = [10.0, 4.0, -6.0]
expect_outcome = "diverged"
expect = "fail"
reason = "a deliberately wrong expectation"
"""


def test_a_dde_entry_passes_only_on_the_outcome_it_expects(riplmi_cli, tmp_path):
    out = tmp_path / "val"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, DDE), "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    rep = json.loads((out / "report.json").read_text())
    r = {x["name"]: x for x in rep["scenarios"]}
    assert {k: v["outcome"] for k, v in r.items()} == {
        "printed-bounded": "pass", "printed-converges": "fail", "nominal": "pass", "nominal-said-to-diverge": "xfail"}
    assert r["printed-bounded"]["metrics"]["outcome"] == "bounded"
    assert r["printed-converges"]["reason"].startswith("expected converged, got bounded (level: ultimate bound")
    assert r["nominal"]["metrics"]["outcome"] == "converged"
    assert rep["failed"] == ["printed-converges"]
    md = (out / "report.md").read_text()
    assert "| outcome = bounded | outcome = bounded (level), ultimate bound 0.1" in md
    assert "| outcome = converged | outcome = converged (decay) |" in md


def test_user_gain_for_every_scenario(riplmi_cli, tmp_path):
    g = tmp_path / "gain.json"
    g.write_text(riplmi_cli("synth", "--system", "rip-mujoco", "--method", "dd", "--json").stdout)
    m = validate.load_matrix(_matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 2.0\n'), gain=str(g))
    assert m.scenarios["a"].controller == str(g)
    r = riplmi.run(m.scenarios["a"])
    assert r.passed and r.gain["source"] == str(g)


def test_sweep_rows_do_not_depend_on_the_number_of_processes():
    sc = scenarios.get("balance").with_(duration=2.0)
    smp = [{"pendulum_mass_scale": 1.25, "tau": 1.0}, {"play": 0.02, "coulomb": 2.0}, {"pendulum_mass_scale": 0.7}]
    serial = sweep.run_batch(sc, smp)
    assert serial == sweep.run_batch(sc, smp, nthread=2)  # the same rows, in the same order, bit for bit
    for s, row in zip(smp, serial):
        assert row == sweep.run_single(sc, s)
        for k in ("saturated_fraction", "u_tv_per_s", "u_rms", "u_hf_rms"):
            assert k in row


def test_monte_carlo_samples_follow_the_seed():
    spec = sweep.SweepSpec(samples=16, seed=3, ranges={"play": [0.001, 0.01], "tau": [0.0, 2.0]})
    a, b = sweep.samples(spec), sweep.samples(spec)
    assert a == b and len(a) == 16
    assert sweep.samples(spec, seed=4) != a
    assert all(0.001 <= s["play"] <= 0.01 and abs(s["tau"] * 1000 - round(s["tau"] * 1000)) < 1e-9 for s in a)


def test_pytest_fixture_runs_a_scenario(rip_scenario):
    r = rip_scenario("balance", duration=3.0)
    assert r.passed and r.metrics["max_abs_alpha"] < 0.2


@pytest.mark.slow
@pytest.mark.timeout(2400)  # a hang, not a slow machine: the run's own time is `riplmi bench validate`'s
def test_default_matrix_passes(riplmi_cli, tmp_path):
    out = tmp_path / "val"
    # the margins table bisects five controllers in MuJoCo (dd-loop on the ideal plant too)
    p = riplmi_cli("validate", "--out", str(out), "--jobs", "2", timeout=2300)
    assert p.returncode == 0, p.stdout + p.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["passed"] and rep["counts"]["error"] == 0
    # every expected failure is in the matrix with its reason, and did fail
    xf = [r for r in rep["scenarios"] if r["expect"] == "fail"]
    assert {r["name"] for r in xf} >= {"paper-gain", "paper-example-a", "paper-example-a-10x"}
    assert all(r["outcome"] == "xfail" and r["expected_reason"] for r in xf)
    # the DDE entries: the printed gain of Example A settles on a ball, at 1x and at 10x
    dde = {r["name"]: r for r in rep["scenarios"] if r["kind"] == "dde"}
    assert dde["paper-example-a"]["metrics"]["outcome"] == "bounded"
    assert dde["paper-example-a-10x"]["metrics"]["outcome"] == "bounded"
    assert dde["di-example-a"]["outcome"] == "pass" and dde["di-example-a-nominal"]["outcome"] == "pass"
    m = {row["controller"]: row for row in rep["delay_margins"]}
    assert 0 < m["di"]["measured"] <= 0.2 and 0 < m["di"]["predicted"]
    # dd-loop: certified <= measured on the ideal plant (the run would fail otherwise), and the
    # certificate, a sufficient condition, stays below the linearisation's spectral margin
    dl = m["dd-loop"]
    # (certified <= measured as the rollout can run it: whole control periods up to the certified)
    T = 1.0 / scenarios.get("ideal").control_rate
    runnable = lambda h: math.floor(h / T + 1e-9) * T  # noqa: E731
    assert dl["consistent"] and 0 < runnable(dl["certified_actuation_ideal"]) <= dl["measured_ideal"] + 1e-12
    assert dl["certified"] < dl["predicted"]
    assert m["di"]["certified"] is None
    # the analysis LMI certifies every gain's loop: dd's within what the ideal plant measures, and
    # at least the dd-loop design's own bound; di's just short of its own sampled loop (2.9 and
    # 3.0 ms on two machines, the gain the solver's to its accuracy, against its 3.05 ms with the
    # late edge of the jitter, where no certificate verifies), and within the measured
    assert m["dd"]["consistent"] and 0 < runnable(m["dd"]["certified_gain_actuation"]) <= m["dd"]["measured_ideal"] + 1e-12
    assert dl["certified_gain"] >= dl["certified"] - 1e-4
    di_gain = m["di"]["certified_gain_actuation"]
    di_measured = m["di"].get("measured_ideal", m["di"]["measured"])
    assert di_gain is None or di_gain < 0
    assert di_gain is None or runnable(max(di_gain, 0.0)) <= di_measured + 1e-12
    # the ultimate bounds: the default and the large play for each controller, beside the measured cycle
    assert [u["play"] for u in m["dd"]["ultimate"]] == [0.005, 0.05]
    assert all(u["bound"] is None or u["within"] is not None for r in m.values() for u in r.get("ultimate", []))
    assert rep["margin_figures"] == ["margins.png"] and (out / "margins.png").stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "![margins.png](margins.png)" in md and "## Ultimate bounds" in md
    assert 0 < rep["sweep"]["pass_fraction"] <= 1
    # the swing-up study: random hanging starts, and the catching region beside the certified level
    sw = rep["swingup"]
    rs = sw["random_starts"]
    assert rs["samples"] == 6 and 0 <= rs["success_fraction"] <= rs["balanced_fraction"] and 0 < rs["balanced_fraction"] <= 1
    assert sw["certified"] is False and sw["catch_level"] > sw["certified_level"]
    assert [row["level"] for row in sw["levels"]["levels"]] == [0.0001, 0.01, 0.02, 0.05, 0.2]
    assert "## Swing-up, catch, balance" in (out / "report.md").read_text()
    assert 'name="swingup"' in (out / "junit.xml").read_text()


@pytest.mark.slow
def test_every_builtin_scenario_meets_its_expectation(rip_scenario):
    for name, s in scenarios.load().items():
        r = riplmi.run(name)
        assert r.passed == (s.expect == "pass"), f"{name}: {r.reason}"


def test_a_second_report_replaces_the_first(riplmi_cli, tmp_path):
    out = tmp_path / "o"
    text = '[scenario.a]\nbase = "paper-gain"\nduration = 1.0\n'
    assert riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(out)).returncode == 0
    assert (out / "recordings" / "a.rrd").exists()
    text = '[scenario.b]\nbase = "balance"\nduration = 1.5\ncriteria = { settling_time = 1.0 }\n'
    assert riplmi_cli("validate", "--matrix", _matrix(tmp_path, text, "n.toml"), "--out", str(out)).returncode == 0
    assert not (out / "recordings" / "a.rrd").exists()  # no stale recording of the earlier run
    assert [r["name"] for r in json.loads((out / "report.json").read_text())["scenarios"]] == ["b"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".riplmi")) == []


def test_a_scenario_that_fell_reads_n_a_in_the_reports(riplmi_cli, tmp_path):
    """A required scenario whose pendulum falls: report.md's measured column reads n/a with the
    reason, not figures up to the fall; report.json's metrics are null with ``stopped_early``;
    junit's failure carries the reason and the same null metrics."""
    text = '[scenario.falls]\nbase = "paper-gain"\nexpect = "pass"\nduration = 2.0\n'
    out = tmp_path / "o"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    (row,) = json.loads((out / "report.json").read_text())["scenarios"]
    why = row["metrics"]["stopped_early"]
    assert why == row["reason"] and why.startswith("the pendulum fell")
    assert row["metrics"]["max_abs_alpha"] is None and row["metrics"]["settling_time"] is None
    md = (out / "report.md").read_text()
    (line,) = [ln for ln in md.splitlines() if ln.startswith("| `falls` |")]
    cells = [c.strip() for c in line.split(" | ")]
    assert cells[3] == f"n/a (the run stopped early: {why})".replace("|", "\\|")
    assert "max_abs_alpha =" not in line
    fail = ET.parse(out / "junit.xml").getroot().find("testsuite/testcase/failure")
    assert fail.get("message") == why
    m = json.loads(fail.text)
    assert m["stopped_early"] == why and m["max_abs_alpha"] is None


_ONE = '[scenario.ok]\nbase = "balance"\nduration = 1.5\n'
_SWEEP = '[sweep]\nmethod = "grid"\nduration = 0.5\n[sweep.grid]\npendulum_mass_scale = [{}]\nplay = [0.005, 0.06]\n'


def _images(out):
    """The images report.md shows, and those lying in the report's directory."""
    import re

    shown = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (out / "report.md").read_text())
    lying = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.png"))
    return shown, lying


def test_a_report_never_shows_a_stale_image(riplmi_cli, tmp_path):
    """Reruns into one directory: the images report.md shows are exactly those in the directory and
    those report.json lists, made by this run (a different sweep, a different scatter plot); a run
    without a sweep leaves no scatter plot of the one before, referenced or lying around."""
    out = tmp_path / "o"
    runs = [("sweep of 2", _ONE + _SWEEP.format("0.9, 1.2")), ("no sweep", _ONE), ("sweep of 3", _ONE + _SWEEP.format("0.8, 1.0, 1.2"))]
    pictures = {}
    for label, text in runs:
        p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text, f"{label.replace(' ', '-')}.toml"), "--out", str(out))
        assert p.returncode == 0, p.stdout + p.stderr
        shown, lying = _images(out)
        assert sorted(shown) == lying, label
        rep = json.loads((out / "report.json").read_text())
        assert sorted((rep["sweep"] or {}).get("figures", []) + rep["margin_figures"]) == lying, label
        pictures[label] = {f: (out / f).read_bytes() for f in lying}
    assert list(pictures["sweep of 2"]) == list(pictures["sweep of 3"]) == ["sweep_scatter.png"]
    assert pictures["no sweep"] == {}
    assert pictures["sweep of 3"]["sweep_scatter.png"] != pictures["sweep of 2"]["sweep_scatter.png"]


def test_a_report_that_fails_to_write_keeps_the_previous_report_and_its_images(tmp_path, monkeypatch):
    """The images are written with the report, in one move: a run that fails after drawing them
    (here, writing junit.xml) leaves the previous report, its images the same bytes, and no image of
    its own."""
    out = tmp_path / "o"
    first = validate.load_matrix(_matrix(tmp_path, _ONE + _SWEEP.format("0.9, 1.2")))
    validate.validate(first, str(out))
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert "sweep_scatter.png" in before

    def broken(data, path):
        raise OSError(28, "No space left on device", path)

    monkeypatch.setattr(validate, "_junit", broken)
    second = validate.load_matrix(_matrix(tmp_path, _ONE + _SWEEP.format("0.7, 1.3"), "n.toml"))
    with pytest.raises(OSError):
        validate.validate(second, str(out))
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".riplmi")] == []


def _margins_data():
    """A report with two margins rows as `_margin_row` writes them: one with every figure (the
    predicted one unrounded, as bisection leaves it), one with most of them absent, their
    reasons in ``why_none``."""
    full = {"controller": "dd", "scenario": "balance", "delay_class": "fast-varying", "delay_class_order": 0,
            "certified": None, "certified_actuation": None, "certified_gain": 0.0060000000000000001,
            "certified_gain_actuation": 0.0030000000000000001, "certified_filtered_actuation": 0.0021,
            "certified_filtered_bandwidth": 50.0, "certified_kalman_actuation": 0.001, "own_loop": 0.003,
            "certified_envelope": 0.0051, "certified_envelope_actuation": 0.0021,
            "envelope": {"x0": [0.1, 0, 0, 0], "sector": [0.5, 0.01, 0.01, 0.02], "region": [0.2, 1.0, 0.5, 1.5], "bounds": [0.19, 0.9, 0.4, 1.4],
                         "order": 1},
            "predicted": 0.07275000000000005, "measured": 0.062, "measured_ideal": 0.07,
            "measured_kalman_frictionless": 0.05, "consistent": True, "runs": 14, "certified_note": "",
            "predicted_note": "", "measured_note": "", "F": [1.0, 2.0, 3.0, 4.0], "ultimate": [],
            "why_none": {"certified": "no loop-delay certificate (designed for u = F x(t))",
                         "certified_actuation": "no loop-delay certificate (designed for u = F x(t))"}}
    bare = {"controller": "paper", "scenario": "balance", "delay_class": "fast-varying", "delay_class_order": 0,
            "certified": None, "certified_actuation": None, "certified_gain": None, "certified_gain_actuation": None,
            "certified_filtered_actuation": None, "certified_filtered_bandwidth": None,
            "certified_kalman_actuation": None, "certified_envelope": None, "certified_envelope_actuation": None,
            "own_loop": 0.003, "predicted": None, "measured": None, "runs": 1,
            "certified_note": "no loop certificate even at h = 0", "predicted_note": "unstable without loop delay",
            "measured_note": "fails without loop delay", "F": [1.0, 2.0, 3.0, 4.0], "ultimate": [],
            "why_none": {"certified": "no loop-delay certificate", "certified_actuation": "no loop-delay certificate",
                         "certified_gain": "no loop certificate even at h = 0",
                         "certified_gain_actuation": "no loop certificate even at h = 0",
                         "certified_filtered_actuation": "no certificate through the filter",
                         "certified_envelope": "the linearised loop is unstable without loop delay",
                         "certified_envelope_actuation": "the linearised loop is unstable without loop delay",
                         "certified_kalman_actuation": "the scenario's estimator is filtered, not a Kalman filter",
                         "predicted": "unstable without loop delay", "measured": "fails without loop delay"}}
    return {"counts": {k: 0 for k in ("pass", "fail", "xfail", "xpass", "error")}, "passed": True, "failed": [],
            "matrix": "m.toml", "delay_margins": [full, bare], "sweep": None, "scenarios": [],
            "versions": {"riplmi": "0", "mujoco": "0", "rerun": "0"}}


def test_margins_read_in_milliseconds_with_reasons_in_two_tables():
    """report.md's margins: figures rounded (72.75, never 0.07275000000000005), n/a with the reason
    where there is none (never None), the loop-delay figures and the actuation-delay ones in
    tables of their own with the unit in the heading, the introduction a list of short lines."""
    md = validate._markdown(_margins_data())
    part = md.split("## Delay margins", 1)[1]
    assert "0.0727500" not in md and "None" not in md and "- s" not in md
    loop = part.split("### Loop delay h (ms)", 1)[1].split("###", 1)[0]
    act = part.split("### Actuation delay on top of the loop's own (ms)", 1)[1]
    assert "| predicted h (spectrum) |" in loop and "predicted" not in act.split("\n\n")[1].split("\n")[0]
    (dd_loop,) = [ln for ln in loop.splitlines() if ln.startswith("| dd |")]
    assert dd_loop.split(" | ")[1:] == ["3", "n/a (no loop-delay certificate (designed for u = F x(t)))", "6", "72.75 |"]
    (dd_act,) = [ln for ln in act.splitlines() if ln.startswith("| dd |")]
    assert dd_act.split(" | ")[1:5] == ["3", "2.1 (Wirtinger, L = diag(0.5, 0.01, 0.01, 0.02) for alpha within +-0.2 rad)", "2.1 at 50 Hz",
                                        "1 (measured without play and friction: 50 ms)"]
    assert dd_act.split(" | ")[5:7] == ["62", "70"]
    (paper_act,) = [ln for ln in act.splitlines() if ln.startswith("| paper |")]
    assert "n/a (fails without loop delay)" in paper_act and "n/a (not measured: no positive certified" in paper_act
    (paper_loop,) = [ln for ln in loop.splitlines() if ln.startswith("| paper |")]
    assert "n/a (unstable without loop delay)" in paper_loop
    intro = part.split("### Loop delay h (ms)", 1)[0]
    assert max(len(ln) for ln in intro.splitlines()) < 500 and sum(ln.startswith("- ") for ln in intro.splitlines()) >= 6


def test_certified_margins_are_junit_cases_with_their_figures(tmp_path):
    """Each certified margin of a row is a junit test case: its figure in the case's properties
    (seconds, as computed) and its system-out (ms, rounded); one without a figure is skipped with
    the reason. The row's own case says its figures in words: no unrounded float, no None."""
    path = tmp_path / "junit.xml"
    validate._junit(_margins_data(), str(path))
    suite = ET.parse(path).getroot().find("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    c = cases["margins/dd/certified-loop-analysis"]
    props = {p.get("name"): p.get("value") for p in c.find("properties")}
    assert props["value"] == repr(0.006) and props["unit"] == "s" and props["controller"] == "dd"
    assert c.find("system-out").text == "loop delay h certified by the analysis LMI of the gain's loop: 6 ms"
    skip = cases["margins/dd/certified-loop-design"].find("skipped")
    assert skip.get("message") == "no figure: no loop-delay certificate (designed for u = F x(t))"
    assert cases["margins/paper/certified-actuation-kalman"].find("skipped").get("message").endswith("not a Kalman filter")
    out = cases["margins/dd"].find("system-out").text
    assert "72.75 ms" in out and "0.0727500" not in out
    paper = cases["margins/paper"].find("system-out").text
    assert "None" not in paper and "n/a (unstable without loop delay)" in paper
    env = cases["margins/dd/certified-actuation-envelope"]
    assert {p.get("name"): p.get("value") for p in env.find("properties")}["value"] == repr(0.0021)
    assert cases["margins/paper/certified-loop-envelope"].find("skipped").get("message") == (
        "no figure: the linearised loop is unstable without loop delay")
    assert int(suite.get("tests")) == len(cases) == 2 + 2 * len(validate._CERTIFIED_CASES)
    assert int(suite.get("skipped")) == sum(x.find("skipped") is not None for x in cases.values())


def test_margins_png_leaves_out_the_bars_it_has_no_figure_for(tmp_path, monkeypatch):
    """No bar and no word "none" where a margin has no figure: the note under the legends names
    the bars left out, per controller."""
    import matplotlib.axes
    import matplotlib.figure

    drawn = []
    for cls in (matplotlib.axes.Axes, matplotlib.figure.Figure):
        orig = cls.text

        def text(self, x, y, s, *a, _orig=orig, **k):
            drawn.append(s)
            return _orig(self, x, y, s, *a, **k)

        monkeypatch.setattr(cls, "text", text)
    rows = _margins_data()["delay_margins"]
    bars, missing = validate.margin_bars(rows)
    assert ("paper", "measured") not in bars and bars[("dd", "measured")] == 0.062
    assert bars[("dd", "predicted")] == pytest.approx(0.07275 - 0.003)
    assert missing["paper"] == ["certified", "certified from the start", "through the filter", "through the Kalman filter",
                                "predicted", "measured", "measured (ideal)"] and "dd" not in missing
    assert validate._margin_plots(rows, str(tmp_path)) == ["margins.png"]
    assert not any("none" in s.lower().split() for s in drawn)
    assert ("  paper: certified, certified from the start, through the filter, through the Kalman filter, predicted, "
            "measured, measured (ideal)") in drawn
    assert "Bars left out, there being no figure (report.md gives each reason):" in drawn


def test_validate_sweep_says_no_boundary_in_the_maps_words(tmp_path, monkeypatch):
    """validate's sweep table words a parameter without a boundary as the sweep's maps do
    (riplmi.review.style.no_boundary): every sample passing, and passes and failures overlapping."""
    from riplmi._util.progress import Progress
    from riplmi.review.style import no_boundary

    m = validate.load_matrix(_matrix(tmp_path, _ONE + _SWEEP.format("0.9, 1.2")))

    def rows(base, smp, **k):
        # play passes at both values; the mass passes at 0.9 and 1.2 alike, and fails at both too
        return [{**s, "passed": i != 3 and i != 0, "error": None} for i, s in enumerate(smp)]

    monkeypatch.setattr(sweep, "run_batch", rows)
    s = validate._sweep(m, str(tmp_path), 1, None, Progress(None, ""))
    texts = {ax: b["boundary"] for ax, b in s["boundary"].items()}
    assert all(t.startswith("no boundary: ") for t in texts.values()), texts
    assert texts["play"].startswith(no_boundary("passes and failures overlap on ["))
    monkeypatch.setattr(sweep, "run_batch", lambda base, smp, **k: [{**x, "passed": True, "error": None} for x in smp])
    s = validate._sweep(m, str(tmp_path), 1, None, Progress(None, ""))
    assert {b["boundary"] for b in s["boundary"].values()} == {no_boundary("every sample passes")}


def test_every_report_names_the_controller_and_gain_it_tested(riplmi_cli, tmp_path):
    """report.md's header lists each controller the scenarios ran with its gain F and its
    scenarios; junit names it per test case (and the suite: each scenario's own controller)."""
    from riplmi.design import controller

    text = ('[scenario.ok]\nbase = "balance"\nduration = 1.5\n'
            '[scenario.printed]\nbase = "paper-gain"\nduration = 1.0\n')
    out = tmp_path / "o"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(out))
    assert p.returncode == 0, p.stdout + p.stderr
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    header = md.split("## Scenarios", 1)[0]
    F = controller.printed("rip-paper")["F"]
    printed = "[" + ", ".join(f"{x:.4g}" for x in F.ravel()) + "]"
    assert f"- the paper's printed gain, F = {printed}: `printed`" in header
    (di,) = [c for c in rep["controllers"] if c["scenarios"] == ["ok"]]
    assert di["controller"] == "the di controller" and f"- the di controller, F = {validate._fmt_F(di['F'])}: `ok`" in header
    assert rep["gain"] is None and "Gain tested" not in header
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    assert {p.get("name"): p.get("value") for p in suite.find("properties")} == {"gain": "each scenario's own controller"}
    cases = {c.get("name"): {p.get("name"): p.get("value") for p in c.find("properties")} for c in suite.findall("testcase")}
    assert cases["printed"] == {"controller": "the paper's printed gain", "gain_F": printed}
    assert cases["ok"] == {"controller": "the di controller", "gain_F": validate._fmt_F(di["F"])}


def test_a_user_gain_is_never_reported_as_an_unexpected_pass_of_the_printed_gain(riplmi_cli, tmp_path):
    """`validate --gain FILE`: a scenario about the paper's printed gain (expected to fail) runs the
    user's gain, and says so: its description names the gain file with its digest first, it is not
    an xpass of the printed gain but the user's gain's own pass or (not required) failure, with the
    reason it is not applicable as it stands; report.md's header and junit name the gain."""
    import hashlib

    gain = "examples/gain-dd.toml"
    digest = hashlib.sha256(open(gain, "rb").read()).hexdigest()
    text = '[scenario.printed]\nbase = "paper-gain"\nduration = 1.0\n'
    out = tmp_path / "o"
    p = riplmi_cli("validate", "--matrix", _matrix(tmp_path, text), "--out", str(out), "--gain", gain)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "xpass" not in p.stdout
    rep = json.loads((out / "report.json").read_text())
    (row,) = rep["scenarios"]
    label = f"the gain file gain-dd.toml (sha256 {digest[:12]})"
    assert row["description"].startswith(f"{label} in place of the paper's printed gain: the printed RIP gain")
    assert row["outcome"] in ("pass", "fail") and row["expect"] == "pass" and row["required"] is False
    assert row["note"].startswith("not applicable to a user gain as it stands: the matrix expects the paper's printed gain to fail")
    assert row["controller_label"] == label and rep["counts"]["xpass"] == 0
    assert rep["gain"]["sha256"] == digest and rep["gain"]["label"] == label
    md = (out / "report.md").read_text()
    assert f"Gain tested: **{label}**" in md and f"sha256 {digest}" in md
    (line,) = [ln for ln in md.splitlines() if ln.startswith("| `printed` |")]
    assert "not applicable to a user gain" in line and "expected to fail" not in line
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    props = {p.get("name"): p.get("value") for p in suite.find("properties")}
    assert props["gain"] == label and props["gain_sha256"] == digest
    (case,) = suite.findall("testcase")
    cp = {p.get("name"): p.get("value") for p in case.find("properties")}
    assert cp["controller"] == label and cp["note"] == row["note"]
    assert case.find("system-out") is None or "unexpected pass" not in (case.find("system-out").text or "")
