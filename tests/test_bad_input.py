"""Bad input, big input and faults (issue 10): every input checked before any work, sizes against
stated limits, one-line errors (exit 2 / RiplmiError), interruption without half-written files,
errors in every part of the suite reported. Regression cases from the issue, then property-based
tests (Hypothesis) that generate hostile inputs of the same kinds."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import riplmi
from riplmi import RiplmiError, controller, systems, validate
from riplmi.simulation import simulate

CLI_TIMEOUT = 60


def cli(*args: str, timeout: float = CLI_TIMEOUT, cwd: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "riplmi", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env={**os.environ, "PYTHONWARNINGS": "ignore"})


def assert_one_line_error(p: subprocess.CompletedProcess[str], needle: str = "") -> str:
    """Exit 2, one line on stderr (naming what ``needle`` says), no traceback."""
    msg = p.stderr.strip()
    assert p.returncode == 2, (p.returncode, p.stdout[-500:], p.stderr[-2000:])
    assert "Traceback" not in p.stderr and len(msg.splitlines()) == 1, msg
    assert needle in msg, msg
    return msg


def leftovers(d) -> list[str]:
    """Partial files and folders under ``d``."""
    out = []
    for root, dirs, files in os.walk(d):
        for f in dirs + files:
            if ".partial" in f or ".riplmi-partial-" in f or ".riplmi-old-" in f or f.endswith(".riplmi-lock"):
                out.append(os.path.join(root, f))
    return out


# --- the issue's examples, category by category -------------------------------------------------

@pytest.mark.parametrize("args, needle", [
    # sizes that aborted the process (allocation failure) or ran out of memory
    (["simulate", "--dt", "1e-9"], "RIPLMI_MAX_STEPS"),
    (["simulate", "--t-end", "1e9"], "--t-end"),
    (["run", "--measurement-delay", "1e6"], "measurement_delay"),
    (["run", "--actuation-delay", "1e6"], "actuation_delay"),
    (["system", "check", "example-a", "--samples", "1000000000000"], "samples"),
    (["run", "--tau", "1e9"], "tau"),
    (["run", "--duration", "1e9"], "duration"),
    # ignored or wrongly taken options
    (["run", "--connect", ""], "--connect"),
    (["plant", "check", "--variant", "stiction=maybe"], "stiction"),
    (["simulate", "--plot", "out.xyz"], "--plot"),
    (["simulate", "--save", "out.txt"], "--save"),
    (["simulate", "--t-end", "0"], "--t-end"),
    (["synth", "--system", "example-a", "--lipschitz", "2"], "--lipschitz"),
    (["synth", "--system", "rip-paper", "--uncertainty-scale", "2"], "--uncertainty-scale"),
    (["validate", "--out", "/proc/nonexistent/x"], "--out"),
    (["reproduce", "--out", "/dev/null/x"], "--out"),
    (["validate", "--jobs", "100000"], "--jobs"),
])
def test_issue_cli_cases_exit_2_naming_the_field(args, needle):
    assert_one_line_error(cli(*args), needle)


def test_a_directory_for_save_or_plot_is_refused_before_the_run(tmp_path):
    for args in (["simulate", "--save", str(tmp_path)], ["simulate", "--plot", str(tmp_path)],
                 ["run", "--save", str(tmp_path)]):
        assert_one_line_error(cli(*args), str(tmp_path))
    assert leftovers(tmp_path.parent) == [] or all(str(tmp_path) not in x for x in leftovers(tmp_path.parent))


def test_a_binary_system_file_and_the_printed_rip_mujoco_file(tmp_path):
    b = tmp_path / "bin.toml"
    b.write_bytes(b"\x00\xff\xfe\x80 binary")
    assert_one_line_error(cli("synth", "--system", str(b)), "not a UTF-8 text file")
    # the file `system show rip-mujoco` prints is a valid system file: synth takes it
    p = cli("system", "show", "rip-mujoco")
    assert p.returncode == 0
    f = tmp_path / "rip.toml"
    f.write_text(p.stdout)
    q = cli("synth", "--system", str(f), "--json")
    assert q.returncode in (0, 1) and "Traceback" not in q.stderr, q.stderr
    assert json.loads(q.stdout)["lipschitz_check"]["checked"] is False


def test_an_overflowing_initial_state_is_a_clean_outcome():
    p = cli("simulate", "--x0", "1e300,1e300,1e300")
    assert p.returncode == 1 and "Traceback" not in p.stderr and "diverged" in p.stdout, p.stderr


def test_the_readme_negative_x0_works_both_ways():
    for args in (["--x0", "-5,8,4"], ["--x0=-5,8,4"]):
        p = cli("simulate", *args, "--uncertainty-scale", "10", "--t-end", "2", "--json")
        assert p.returncode in (0, 1), p.stderr
        assert json.loads(p.stdout)["x0"] == [-5.0, 8.0, 4.0]


def test_a_variant_value_must_be_of_its_field_type(monkeypatch):
    assert_one_line_error(cli("plant", "check", "--variant", "pendulum_mass_scale=heavy"), "pendulum_mass_scale")
    assert_one_line_error(cli("plant", "check", "--variant", "play=nan"), "play")
    # a bool field takes true/false, yes/no, on/off, 1/0 and nothing else (it was: anything else is false)
    import dataclasses

    from riplmi import cli as c
    from riplmi.plant import RipVariant

    orig = dataclasses.fields

    class Flag:
        name, type = "flag", "bool"

    monkeypatch.setattr(dataclasses, "fields", lambda cls: [*orig(RipVariant), Flag()] if cls is RipVariant else orig(cls))
    assert c.parse_variant(["flag=no"]) == {"flag": False} and c.parse_variant(["flag=TRUE"]) == {"flag": True}
    with pytest.raises(RiplmiError, match="flag: not a bool"):
        c.parse_variant(["flag=maybe"])


@pytest.mark.parametrize("call, needle", [
    (lambda: riplmi.run(None), "scenario"),
    (lambda: riplmi.run(3.5), "scenario"),
    (lambda: riplmi.run("balance", duration="long"), "duration"),
    (lambda: riplmi.run("balance", save=42), "--save"),
    (lambda: riplmi.run("balance", connect=""), "--connect"),
    (lambda: riplmi.run("balance", tau=1e9), "tau"),
    (lambda: riplmi.synthesize("example-a"), "system"),
    (lambda: riplmi.synthesize(systems.get("example-a"), method=None), "method"),
    (lambda: riplmi.synthesize(systems.get("example-a"), max_iter=-1), "max_iter"),
    (lambda: simulate(systems.get("example-a"), "di", [1, 2, 3]), "gain"),
    (lambda: simulate(systems.get("example-a"), controller.resolve("paper", systems.get("example-a")), "x"), "x0"),
    (lambda: simulate(systems.get("example-a"), controller.resolve("paper", systems.get("example-a")), [1, 2, 3], t_end=0), "t_end"),
    (lambda: simulate(systems.get("example-a"), controller.resolve("paper", systems.get("example-a")), [1, 2, 3], dt=1e-9), "MAX_STEPS"),
    (lambda: riplmi.spectral_abscissa(np.full((2, 2), np.nan), np.eye(2), 1.0), "A0"),
    (lambda: riplmi.spectral_abscissa(np.eye(2), np.full((2, 2), np.inf), 1.0), "A1"),
    (lambda: riplmi.spectral_abscissa(None, None, None), "A0"),
    (lambda: riplmi.spectral_abscissa(np.eye(30), np.eye(30), 1.0), "MAX_SPECTRUM_SIDE"),
    (lambda: systems.lipschitz_check(systems.get("example-a"), half_widths=[-1, 1, 1]), "half_widths"),
    (lambda: systems.lipschitz_check(systems.get("example-a"), samples=10**12), "samples"),
    (lambda: systems.get("example-a", lipschitz=2.0), "lipschitz"),
    (lambda: systems.get(None), "system"),
    (lambda: systems.from_matrices(A=np.zeros((300, 300)), A1=np.zeros((300, 300)), B=np.zeros((300, 1)),
                                   C=np.zeros((1, 300)), L=np.eye(300), tau=1.0), "MAX_STATES"),
    (lambda: controller.resolve(None, systems.get("example-a")), "controller"),
    (lambda: controller.resolve("pid", systems.get("example-a")), "unknown controller"),
    (lambda: controller.loop_controller(np.zeros((1, 4)), measurement_delay_steps=10**9), "measurement_delay_steps"),
    (lambda: riplmi._native.Controller(np.zeros((1, 4)), np.zeros(1), measurement_delay_steps=500_000_000), "measurement_delay"),
])
def test_issue_api_cases_raise_riplmi_error(call, needle):
    t = time.monotonic()
    with pytest.raises(RiplmiError) as e:
        call()
    assert isinstance(e.value, ValueError) and needle in str(e.value) and "\n" not in str(e.value)
    assert time.monotonic() - t < 10


def test_spectral_abscissa_of_non_finite_data_stops_at_once():
    # it used to run for more than 10 minutes; the native function refuses it before any work
    t = time.monotonic()
    for bad in (np.nan, np.inf):
        with pytest.raises(RiplmiError):
            riplmi._native.spectral_abscissa(np.full((3, 3), bad), np.eye(3), 1.0)
    assert time.monotonic() - t < 1


def test_a_synthesis_beyond_the_size_limit_is_refused_before_solving(tmp_path):
    n = 30
    rows = lambda r, c: "[" + ", ".join("[" + ", ".join(["0.0"] * c) + "]" for _ in range(r)) + "]"  # noqa: E731
    f = tmp_path / "big.toml"
    f.write_text(f"tau = 1.0\nA = {rows(n, n)}\nA1 = {rows(n, n)}\nB = {rows(n, 1)}\nC = {rows(1, n)}\nL = {rows(n, n)}\n")
    t = time.monotonic()
    assert_one_line_error(cli("synth", "--system", str(f)), "RIPLMI_MAX_STATES")
    assert time.monotonic() - t < 30


def test_limits_can_be_raised_from_the_environment(monkeypatch):
    from riplmi import checks

    monkeypatch.setenv("RIPLMI_MAX_SWEEP_SAMPLES", "20000")
    assert checks.limit("MAX_SWEEP_SAMPLES") == 20000
    monkeypatch.setenv("RIPLMI_MAX_STEPS", "20000000")
    assert checks.limit("MAX_STEPS") == 20000000
    monkeypatch.setenv("RIPLMI_MAX_STEPS", "lots")
    with pytest.raises(RiplmiError, match="RIPLMI_MAX_STEPS"):
        checks.limit("MAX_STEPS")


# --- the suite: errors up front, errors that fail the run, reports ------------------------------

def _matrix(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BASE = '[scenario.a]\nbase = "balance"\nduration = 1.0\n'


@pytest.mark.parametrize("extra, where", [
    ('[margins]\nduration = "long"\n', "margins.duration"),
    ('[margins]\ncontrollers = ["pid"]\n', "margins.controllers"),
    ('[margins]\nmax_delay = 1e9\n', "margins.max_delay"),
    ('[sweep]\nsamples = 1000000000\n[sweep.ranges]\nplay = [0.0, 0.01]\n', "sweep.samples"),
    ('[sweep]\n[sweep.ranges]\ntau = [-3, -1]\n', "sweep.ranges.tau"),
    ('[sweep]\nmethod = "grid"\n[sweep.grid]\ntau = [0.0015]\n', "sweep.grid.tau"),
    ('[sweep]\n[sweep.ranges]\npendulum_mass_scale = [-1, 1]\n', "sweep.ranges.pendulum_mass_scale"),
    ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0]\n', "scenario.d.x0"),
    ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\ncontroller = "pid"\n', "scenario.d.controller"),
    ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\ndt = 0.003\n', "scenario.d.dt"),
    ('[scenario.d]\nkind = "dde"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\nduration = 1e12\n', "scenario.d.duration"),
    ('[scenario.d]\nkind = "dde"\nsystem = "nope"\ndescription = "x"\nx0 = [1.0, 0.0, 0.0]\n', "scenario.d.system"),
    ('[scenario.b]\nbase = "balance"\ntau = 0.0015\n', "scenario.b.tau"),
    ('[scenario.b]\nbase = "balance"\ncontroller = "pid"\n', "scenario.b.controller"),
    ('[scenario.b]\nbase = "balance"\ncontroller = "/nonexistent/gain.toml"\n', "scenario.b.controller"),
    ('[scenario.b]\nbase = "balance"\nduration = 1e9\n', "scenario.b.duration"),
])
def test_matrix_errors_exit_2_before_any_run(tmp_path, extra, where):
    path = _matrix(tmp_path, BASE + extra)
    t = time.monotonic()
    msg = assert_one_line_error(cli("validate", "--matrix", path, "--out", str(tmp_path / "o")), where)
    assert path in msg and time.monotonic() - t < 30
    assert not (tmp_path / "o").exists() and leftovers(tmp_path) == []


def test_a_wrong_shape_gain_exits_2_before_the_suite(tmp_path):
    g = tmp_path / "g.json"
    g.write_text('{"F": [[1, 2, 3]]}')
    assert_one_line_error(cli("validate", "--matrix", _matrix(tmp_path, BASE), "--gain", str(g), "--out", str(tmp_path / "o")),
                          "--gain")


def test_an_empty_matrix_file_is_not_reported_at_line_0(tmp_path):
    path = _matrix(tmp_path, "")
    msg = assert_one_line_error(cli("validate", "--matrix", path, "--out", str(tmp_path / "o")), "empty")
    assert ":0:" not in msg


def test_errors_in_margins_and_sweep_fail_the_run_in_every_report(tmp_path, monkeypatch):
    """An error in the margins and error rows in the sweep (made at run time here: the checks up
    front would catch what a file can say) fail the run and show in report.md, report.json and
    junit.xml alike."""
    from riplmi import margins, sweep

    m = validate.load_matrix(_matrix(tmp_path, BASE + '[margins]\ncontrollers = ["di"]\n[sweep]\nmethod = "grid"\n'
                                               '[sweep.grid]\nplay = [0.005, 0.01]\n'))

    def broken(*a, **k):
        raise RuntimeError("margin | search broke")

    monkeypatch.setattr(margins, "measured", broken)
    def cannot_run(sc, s):
        raise riplmi.RiplmiError("x | y")

    monkeypatch.setattr(sweep, "_setup", cannot_run)
    out = tmp_path / "o"
    data = validate.validate(m, str(out))
    assert data["passed"] is False and "margins:di" in data["failed"] and "sweep" in data["failed"]
    rep = json.loads((out / "report.json").read_text())
    assert rep["passed"] is False and rep["sweep"]["error_rows"] == 2
    md = (out / "report.md").read_text()
    assert "FAILED" in md and "margin \\| search broke" in md and "**error**: 2 samples" in md
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert cases["margins/di"].find("error") is not None and cases["sweep"].find("error") is not None
    assert int(suite.get("errors")) == 2 and int(suite.get("tests")) == 3


def test_markdown_cells_escape_the_bar():
    from riplmi import report

    assert validate._cell("|alpha| > pi/2") == "\\|alpha\\| > pi/2"
    assert report._cell("largest |P - P^T| = 0") == "largest \\|P - P^T\\| = 0"
    data = {"counts": {k: 0 for k in ("pass", "fail", "xfail", "xpass", "error")}, "passed": False, "failed": ["x"],
            "matrix": "m.toml", "delay_margins": [], "sweep": None,
            "versions": {"riplmi": "0", "mujoco": "0", "rerun": "0"},
            "scenarios": [{"name": "x", "kind": "mujoco", "outcome": "fail", "criteria": {"u_rms": 1.0},
                           "metrics": {"u_rms": 2.0}, "reason": "the pendulum fell: |alpha| > pi/2", "expect": "pass",
                           "description": "d", "recording": None}]}
    rows = [line for line in validate._markdown(data).splitlines() if line.startswith("| `x`")]
    assert len(rows) == 1 and rows[0].count("|") - rows[0].count("\\|") == 6


def test_an_existing_output_directory_keeps_its_mode_and_a_second_run_is_refused(tmp_path):
    from riplmi import outdir

    out = tmp_path / "o"
    out.mkdir()
    os.chmod(out, 0o755)
    outdir.write_atomically(str(out), lambda d: open(os.path.join(d, "report.json"), "w").close())
    assert (os.stat(out).st_mode & 0o777) == 0o755 and (out / "report.json").exists()
    # while one run holds the directory, another is refused at once, naming --out
    with outdir.locked("--out", str(out)):
        p = cli("validate", "--matrix", _matrix(tmp_path, BASE), "--out", str(out))
        assert_one_line_error(p, "another riplmi run is writing")
    assert leftovers(tmp_path) == []


def _start(args, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "riplmi", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_a_run_within_a_second_and_leaves_no_partial_file(tmp_path, sig):
    p = _start(["run", "--duration", "1000", "--save", "r.rrd"], tmp_path)
    # into the stepping loop: the recording is open (after the synthesis and the filter's design)
    for _ in range(600):
        if (tmp_path / "r.rrd.partial").exists() or p.poll() is not None:
            break
        time.sleep(0.1)
    time.sleep(1.0)
    t = time.monotonic()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert time.monotonic() - t < 5 and p.returncode == 130, err
    assert "Traceback" not in err and leftovers(tmp_path) == []
    assert (tmp_path / "r.rrd").stat().st_size > 0  # what was recorded is kept, under its name


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_a_long_simulation_in_rust(tmp_path, sig):
    p = _start(["simulate", "--dt", "1e-5", "--t-end", "99", "--save", "s.rrd"], tmp_path)
    time.sleep(3)
    t = time.monotonic()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert time.monotonic() - t < 2 and p.returncode == 130, err
    assert "Traceback" not in err and leftovers(tmp_path) == [] and not (tmp_path / "s.rrd").exists()


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_sigterm_stops_validate_leaving_no_partial_directory(tmp_path, jobs):
    path = _matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 1000.0\n'
                             '[scenario.b]\nbase = "balance"\nduration = 1000.0\n')
    p = _start(["validate", "--matrix", path, "--out", "val", "--jobs", jobs], tmp_path)
    time.sleep(6)
    t = time.monotonic()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and time.monotonic() - t < 5, err
    assert not (tmp_path / "val").exists() and leftovers(tmp_path) == []


# --- property-based: hostile inputs of the same kinds ------------------------------------------

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                             HealthCheck.function_scoped_fixture])

hostile_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1.0]))
anything = st.one_of(st.none(), st.booleans(), st.integers(min_value=-10**20, max_value=10**20), hostile_floats,
                     st.text(max_size=20), st.lists(hostile_floats, max_size=5), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _clean(call):
    """Run ``call``: a valid result or a one-line RiplmiError; anything else fails the test."""
    try:
        call()
    except RiplmiError as e:
        assert str(e) and "\n" not in str(e), repr(e)


@SETTINGS
@given(a=anything, b=anything, c=anything)
def test_hypothesis_spectral_abscissa_any_arguments(a, b, c):
    t = time.monotonic()
    _clean(lambda: riplmi.spectral_abscissa(a, b, c))
    assert time.monotonic() - t < 5


@SETTINGS
@given(A0=st.lists(st.lists(hostile_floats, min_size=2, max_size=2), min_size=2, max_size=2),
       A1=st.lists(st.lists(hostile_floats, min_size=2, max_size=2), min_size=2, max_size=2), tau=hostile_floats)
def test_hypothesis_spectral_abscissa_any_matrices(A0, A1, tau):
    t = time.monotonic()
    _clean(lambda: riplmi.spectral_abscissa(A0, A1, tau))
    assert time.monotonic() - t < 5


@SETTINGS
@given(system=anything, method=st.one_of(anything, st.sampled_from(["di", "dd", "paper"])), margin=anything, tol=anything)
def test_hypothesis_synthesize_any_arguments(system, method, margin, tol):
    _clean(lambda: riplmi.synthesize(system, method, margin=margin, tol=tol))


@SETTINGS
@given(x0=anything, dt=st.one_of(anything, st.floats(1e-9, 1.0)), t_end=st.one_of(anything, st.floats(0, 1e9)),
       record_every=anything)
def test_hypothesis_simulate_any_arguments(x0, dt, t_end, record_every):
    s = systems.get("example-a")
    g = controller.resolve("paper", s)
    t = time.monotonic()
    _clean(lambda: simulate(s, g, x0, dt=dt, t_end=t_end, record_every=record_every))
    assert time.monotonic() - t < 20


@SETTINGS
@given(name=anything, us=anything, ell=anything, tau=anything)
def test_hypothesis_systems_get_any_arguments(name, us, ell, tau):
    _clean(lambda: systems.get(name, uncertainty_scale=us, lipschitz=ell, tau=tau))


@SETTINGS
@given(half_widths=anything, samples=anything)
def test_hypothesis_lipschitz_check_any_arguments(half_widths, samples):
    s = systems.get("example-a")
    t = time.monotonic()

    def call():
        c = systems.lipschitz_check(s, half_widths=half_widths, samples=samples)
        # a bound "holds" only on a box of non-negative half-widths
        assert all(h >= 0 for h in c["region"] if h is not None)

    _clean(call)
    assert time.monotonic() - t < 20


@SETTINGS
@given(changes=st.dictionaries(st.sampled_from(["tau", "measurement_delay", "actuation_delay", "duration", "control_rate",
                                                "latency", "jitter", "seed", "timestep", "save", "spawn"]),
                               anything, min_size=1, max_size=3))
def test_hypothesis_run_refuses_any_bad_argument_before_running(changes, monkeypatch):
    """Every generated change is checked at the entry of run(): the loop itself never starts (it is
    replaced by a stub here, so that a valid set of arguments returns at once)."""
    import mujoco

    from riplmi import plant

    class Reached(Exception):
        pass

    def stub(*a, **k):
        raise Reached

    monkeypatch.setattr(plant, "load_rip", stub)
    try:
        _clean(lambda: riplmi.run("balance", **changes))
    except Reached:
        pass
    del mujoco


text_file = st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                      st.builds(lambda k, v: f"{k} = {v}\n".encode(), st.sampled_from(["F", "A", "tau", "[x"]),
                                st.sampled_from(["[[1, 2, 3, 4]]", "nan", "[[nan, 1, 1, 1]]", "[]", "\"x\"", "[[1e400]]"])))


@SETTINGS
@given(data=text_file, suffix=st.sampled_from([".toml", ".json"]))
def test_hypothesis_hostile_system_and_gain_files_on_the_cli(tmp_path, data, suffix):
    f = tmp_path / f"f{suffix}"
    f.write_bytes(data)
    for args in (["synth", "--system", str(f)], ["simulate", "--controller", str(f), "--t-end", "0.1"]):
        p = cli(*args)
        assert p.returncode in (0, 1, 2) and "Traceback" not in p.stderr, (args, p.stderr[-1500:])
        if p.returncode == 2:
            assert len(p.stderr.strip().splitlines()) == 1
    assert leftovers(tmp_path) == []


cli_value = st.one_of(st.sampled_from(["", "-1", "0", "nan", "inf", "1e300", "-5,8,4", "1e-300", "x", "/", "/proc/x/y",
                                       "a.png", "a.rrd"]), st.text(alphabet="0123456789.,-e", max_size=8))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(opt=st.sampled_from(["--x0", "--dt", "--t-end", "--tau", "--uncertainty-scale", "--sgn-smoothing", "--save",
                            "--plot", "--controller", "--system"]), value=cli_value)
def test_hypothesis_simulate_cli_any_option_value(tmp_path, opt, value):
    p = cli("simulate", opt, value, "--t-end" if opt != "--t-end" else "--dt", "0.5" if opt != "--t-end" else "1e-3",
            cwd=str(tmp_path))
    assert p.returncode in (0, 1, 2) and "Traceback" not in p.stderr, p.stderr[-1500:]
    if p.returncode == 2:
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert leftovers(tmp_path) == []


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(section=st.sampled_from(["margins", "sweep", "sweep.ranges", "sweep.grid", "scenario.a", "defaults"]),
       key=st.sampled_from(["duration", "controllers", "samples", "max_delay", "tau", "play", "seed", "method", "x0",
                            "control_rate", "scenario"]),
       value=st.sampled_from(['"long"', "-1", "0", "1e12", "[]", '["pid"]', "[-3, -1]", "nan", "true", '"grid"',
                              "[0.0015]", "[1, 2, 3]", "{}"]))
def test_hypothesis_matrix_values_are_checked_before_any_run(tmp_path, section, key, value):
    text = BASE + f"[{section}]\n{key} = {value}\n" if section != "scenario.a" else \
        f'[scenario.a]\nbase = "balance"\nduration = 1.0\n{key} = {value}\n'
    if section == "sweep.grid":
        text = BASE + f'[sweep]\nmethod = "grid"\n[{section}]\n{key} = {value}\n'
    path = _matrix(tmp_path, text)
    try:
        validate.load_matrix(path)
    except RiplmiError as e:
        assert "\n" not in str(e) and path in str(e) and ":0:" not in str(e), str(e)
