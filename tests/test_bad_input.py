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
from riplmi import RiplmiError, _native
from riplmi.design import controller
from riplmi.design import systems
from riplmi.suite import validate
from riplmi.loop.simulation import simulate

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
    from riplmi.rig.plant import RipVariant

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
@pytest.mark.timeout(120)
def test_issue_api_cases_raise_riplmi_error(call, needle):
    with pytest.raises(RiplmiError) as e:
        call()
    assert isinstance(e.value, ValueError) and needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.timeout(60)
def test_spectral_abscissa_of_non_finite_data_stops_at_once():
    # it used to run for more than 10 minutes; the native function refuses it before any work
    for bad in (np.nan, np.inf):
        with pytest.raises(RiplmiError, match="non-finite"):
            riplmi._native.spectral_abscissa(np.full((3, 3), bad), np.eye(3), 1.0)


def test_a_synthesis_beyond_the_size_limit_is_refused_before_solving(tmp_path):
    n = 30
    rows = lambda r, c: "[" + ", ".join("[" + ", ".join(["0.0"] * c) + "]" for _ in range(r)) + "]"  # noqa: E731
    f = tmp_path / "big.toml"
    f.write_text(f"tau = 1.0\nA = {rows(n, n)}\nA1 = {rows(n, n)}\nB = {rows(n, 1)}\nC = {rows(1, n)}\nL = {rows(n, n)}\n")
    assert_one_line_error(cli("synth", "--system", str(f)), "RIPLMI_MAX_STATES")


def test_limits_can_be_raised_from_the_environment(monkeypatch):
    from riplmi._util import checks

    monkeypatch.setenv("RIPLMI_MAX_SWEEP_SAMPLES", "20000")
    assert checks.limit("MAX_SWEEP_SAMPLES") == 20000
    monkeypatch.setenv("RIPLMI_MAX_STEPS", "20000000")
    assert checks.limit("MAX_STEPS") == 20000000
    monkeypatch.setenv("RIPLMI_MAX_STEPS", "lots")
    with pytest.raises(RiplmiError, match="RIPLMI_MAX_STEPS"):
        checks.limit("MAX_STEPS")


# --- the native module: every callable, every parameter, arguments of the wrong type ------------
#
# Each public function, constructor, static method and method of riplmi._native is found by
# introspection; VALID holds a valid value for each of its parameters (a callable or a parameter
# missing there fails test_every_native_parameter_has_a_valid_value, so a new one is covered as soon
# as it is added). The walk gives one parameter at a time a value of the wrong type or shape, the
# others valid, and asserts a one-line RiplmiError whose message starts with the parameter's name
# (never PyO3's TypeError, a panic or a crash).


class Kind:
    """A valid value whose kind is not its Python type's (e.g. a signed integer)."""

    def __init__(self, kind, value):
        self.kind, self.value = kind, value


def _instances():
    """Instances for the methods, and the valid values of every parameter, by callable."""
    from riplmi.design import controller as ctl
    from riplmi.loop import engine
    from riplmi.rig import scenarios

    s = systems.get("example-a")
    n, m = s.nstates, s.ninputs
    g = ctl.resolve("paper", s)
    F, ff = np.ascontiguousarray(g.F, dtype=float), np.ascontiguousarray(g.feedforward, dtype=float)
    F_di = np.ascontiguousarray(ctl.resolve("di", s).F, dtype=float)
    est4 = _native.Estimator.state(4, 1)
    c = _native.Controller(np.zeros((1, 4)), np.zeros(1), nsim=2)
    # a rollout's arguments as the engine gives them (the rough rig: jitter, noise, stiction)
    seen = {}

    def grab(*a, **k):
        seen["a"], seen["k"] = a, k
        return orig(*a, **k)

    orig = _native.Rollout
    engine._native.Rollout = grab
    try:
        ro = engine.rollout(engine.prepare(scenarios.get("rough-rig").with_(duration=0.02)), poses=True)
    finally:
        engine._native.Rollout = orig
    model, data, rctrl = seen["a"]
    rk = {"model": model, "data": data, "controller": rctrl, **seen["k"], "disturbance": (0.01, 0.015, True, 0.5)}
    rk["version"] = Kind("int", rk["version"])  # a signed int: -1 is of the right type
    dt = s.tau / 10
    eye, z = np.eye(n), np.zeros((n, n))
    # an observer of the 4-state system (a small gain on the two measured positions: a real
    # logarithm of its error map exists)
    Cm = np.zeros((2, n))
    Cm[0, 0] = Cm[1, 2] = 1.0
    observer = (np.eye(n) + 0.002 * s.A, 0.002 * s.B, np.zeros((n, n)), Cm, 0.1 * Cm.T, 0, 0.002, 0.0, 0.0, 0.001, 0.0)
    objects = {"System": s, "Synthesis": _native.synthesize(s, "di"), "Controller": c, "Estimator": est4, "Rollout": ro}
    valid = {
        "System.builtin": dict(name="example-a", uncertainty_scale=1.0, lipschitz=1.0, tau=s.tau),
        "System.from_toml": dict(text=s.to_toml(), path="example.toml"),
        "System.from_matrices": dict(A=s.A, A1=s.A1, B=s.B, C=s.C, L=s.L, tau=s.tau, G=s.G, f0=np.zeros(n), DA=s.DA, EA=s.EA,
                                     DB=s.DB, EB=s.EB, disturbance_bound=0.0, name="m", notes=["a note"], region=[1.0] * n),
        "System.f": dict(x=np.zeros(n)),
        "System.lipschitz_check": dict(half_widths=[1.0] * n, samples=100),
        "Controller": dict(F=np.zeros((1, 4)), feedforward=np.zeros(1), saturation=1.0, measurement_delay_steps=1,
                           actuation_delay_steps=1, nsim=2, estimator=est4,
                           catch=(np.eye(4), 1.0, 2.0, [1.0, 1.0, 1.0, 1.0, 9.8, 1.0, 0.0, 1.0], est4)),
        "Controller.mode": dict(i=1),
        "Controller.step": dict(x=np.zeros(4), i=1),
        "Controller.step_into": dict(x=np.zeros(4), out=Kind("out", np.zeros(1)), i=1, seen=Kind("out", np.zeros(4))),
        "Controller.step_batch": dict(x=np.zeros((2, 4))),
        "Estimator.state": dict(n=4, ninputs=1),
        "Estimator.difference": dict(n=4, ninputs=1, positions=[0, 2], period=0.002, cutoff_hz=50.0),
        "Estimator.observer": dict(Phi=np.eye(2) * 0.5, Gamma=np.array([[1.0], [0.0]]), Gd=np.zeros((2, 2)),
                                   C=np.array([[1.0, 0.0]]), K=np.array([[0.5], [0.1]]), delay=1, period=0.01),
        "Estimator.wrapping": dict(wrap=[0]),
        "Rollout": rk,
        "Rollout.advance": dict(max_samples=1),
        "Rollout.record": dict(start=0),
        "run_rollouts": dict(rollouts=[ro], threads=1),
        "control_quality": dict(time=np.linspace(0, 1, 11), u=np.zeros((11, 1)), transient=0.1, u_max=1.0, window=0.05),
        "synthesize": dict(system=s, method="dd-loop", margin=1e-3, relative_margin=1e-3, loop_delay=0.001, moderate_gain=True,
                           gamma_grid=[1.0, 10.0], dd_deltas=[0.5], max_iter=50, tol=1e-7, period=5e-4, jitter=1e-4, gain=F),
        "max_loop_delay": dict(system=s, upper=0.01, resolution=0.005, margin=1e-3, relative_margin=1e-3, moderate_gain=True,
                               dd_deltas=[0.5], max_iter=50, tol=1e-7, period=5e-4, jitter=1e-4, gain=F),
        "loop_abscissa": dict(system=s, F=F, h=0.001),
        "cancel": dict(on=False),
        "loop_margin": dict(system=s, F=F, jitter=([0], 0.0), filtered=([0], 20.0, 0.002, 0.0, 0.0, 0.001), observer=observer, upper=0.01,
                            resolution=0.005, relative_margin=1e-3, certificate=False, order=0, delay_class="sampled", period=0.002),
        "loop_certified": dict(system=s, F=F, jitter=([0], 0.0), filtered=([0], 20.0, 0.002, 0.0, 0.0, 0.001), observer=observer, h=0.001,
                               relative_margin=1e-3, certificate=False, order=0, delay_class="sampled", period=0.002),
        # (a certificate of the di gain's jitter loop: example-a's filtered and observer loops have none)
        "loop_verify": dict(system=s, F=F_di, jitter=([0], 0.0), filtered=([0], 20.0, 0.002, 0.0, 0.0, 0.001), observer=observer,
                            h=0.0, relative_margin=1e-3, certificate=json.dumps(json.loads(_native.loop_certified(
                                s, F_di, jitter=([0], 0.0), h=0.0, relative_margin=1e-3, certificate=True, delay_class="sampled",
                                period=0.002))["certificate"]),
                            initial=[0.1] * n, delay_class="sampled", period=0.002),
        "loop_ultimate_bound": dict(system=s, F=F, h=0.001, disturbances=[(np.ones((n, 1)), 0.1)], jitter=([0], 1e-4), index=0,
                                    alphas=[0.5], region=[1.0] * n, relative_margin=1e-3),
        "loop_envelope": dict(system=s, F=F_di, h=0.0, initial=[0.1] * n, region=[1.0] * n, jitter=([0], 0.0),
                              filtered=([0], 20.0, 0.002, 0.0, 0.0, 0.001), observer=observer, relative_margin=1e-3,
                              certificate=False, order=0, delay_class="sampled", period=0.002),
        "closed_loop_abscissa": dict(system=s, F=F),
        "expm": dict(M=eye * -1.0),
        "diagonal_sector": dict(x2=np.ones((3, 2)), psi2=[1.0, 1.0, 1.0], weights=[1.0, 2.0], floor=0.0),
        "matrix_sector": dict(x=np.ones((3, 2)), psi2=[1.0, 1.0, 1.0], weights=[1.0, 2.0], lower=np.zeros((2, 2))),
        "spectral_abscissa": dict(A0=eye * -1.0, A1=z, tau=1.0, nodes=8),
        "spectral_abscissa_multi": dict(A0=eye * -1.0, delayed=[(z, 1.0)], nodes=8),
        "simulate": dict(system=s, F=F, feedforward=ff, x0=[0.1] * n, dt=dt, t_end=2 * dt, history=np.zeros((11, n)),
                         uncertainty=True, omega_a=3.0, omega_b=2.0, sgn_smoothing=0.01, divergence_bound=1e6, record_every=1,
                         saturation=10.0, P=eye, P1=eye, R=eye),
        "printed": dict(system="rip-paper"),
        "parse_gain": dict(text="F = [[1.0, 2.0, 3.0]]", path="g.toml", json=False),
        "limit": dict(name="MAX_STEPS"),
        # (every option together: the rate-bounded class takes a rate; lower, cells and order 0 are
        # accepted by every class)
        "delay_margin": dict(A=eye * -1.0, Ad=z, delay_class="rate-bounded", order=0, rate=0.5, lower=0.0, upper=1.0,
                             resolution=0.01, cells=8, relative_margin=1e-6, certificate=False),
        "delay_verify": dict(A=eye * -1.0, Ad=z, delay_class="constant", certificate=json.dumps(json.loads(_native.delay_margin(
            eye * -1.0, z, delay_class="constant", order=0, upper=1.0, resolution=0.01, certificate=True))["certificate"])),
        "multi_delay_margin": dict(A=eye * -1.0, delayed=[{"Ad": z, "ratio": 1.0}, {"Ad": z, "ratio": 2.0}], delay_class="constant",
                                   order=0, lower=0.0, upper=1.0, resolution=0.01, relative_margin=1e-6, certificate=False),
        "multi_delay_verify": dict(A=eye * -1.0, delayed=[{"Ad": z, "ratio": 1.0}], delay_class="constant",
                                   certificate=json.dumps(json.loads(_native.multi_delay_margin(
                                       eye * -1.0, [{"Ad": z, "ratio": 1.0}], delay_class="constant", order=0, upper=1.0,
                                       resolution=0.01, certificate=True))["certificate"])),
    }
    return objects, valid


@pytest.fixture(scope="module")
def native_api():
    return _instances()


def _native_callables(objects):
    """(name, callable, parameters) of every public callable of riplmi._native; ``name`` is
    ``function``, ``Class`` (its constructor) or ``Class.method``."""
    import inspect

    out = []
    for name, obj in sorted(vars(_native).items()):
        if name.startswith("_"):
            continue
        if isinstance(obj, type) and issubclass(obj, BaseException):
            continue
        if isinstance(obj, type):
            out.append((name, obj))
            for mname, m in sorted(vars(obj).items()):
                if mname.startswith("_") or type(m).__name__ == "getset_descriptor":
                    continue
                if isinstance(m, staticmethod):
                    out.append((f"{name}.{mname}", getattr(obj, mname)))
                else:
                    out.append((f"{name}.{mname}", getattr(objects[name], mname)))
        elif callable(obj):
            out.append((name, obj))
    return [(name, f, list(inspect.signature(f).parameters.values())) for name, f in out]


def _wrong_values(kind, value, required):
    """Values of the wrong type or shape for a parameter of ``kind`` (None where it is required)."""
    common = [object(), {"a": 1}]
    if required:
        common.append(None)
    if kind == "str":
        return common + [3, 1.5, b"bytes", ["a"]]
    if kind == "bool":
        return common + ["yes", 2, 1.5, [True]]
    if kind == "count":
        return common + ["3", 1.5, True, -1, 2**64, 10**30, [1], np.float64(2.0), 1j]
    if kind == "int":
        return common + ["3", 1.5, True, 2**40, [1]]
    if kind == "number":
        return common + ["1.0", [1.0], np.ones(2), True, 1j, 10**400]
    if kind == "matrix":
        return common + ["x", 1.0, np.zeros((2, 2, 2)), np.ones(3), [[1.0, 2.0], [3.0]], [["a", "b"]],
                        np.array([[1j]]), [[True]]]
    if kind == "vector":
        return common + ["x", 1.0, np.zeros((2, 2)), ["a"], [1j], [[1.0, 2.0], [3.0]]]
    if kind == "out":
        ro = np.zeros_like(value)
        ro.flags.writeable = False
        return common + ["x", list(value), value.astype(np.float32), ro]
    if kind == "counts":
        return common + ["ab", 3, [0.5], [-1], ["a"]]
    if kind == "strings":
        return common + ["abc", [1], 3]
    if kind == "object":
        return common + ["x", 3, _native.RiplmiError]
    if kind == "tuple":
        first = [object(), *value[1:]]
        return common + ["x", 3, tuple(value[:-1]), tuple(first)]
    if kind == "list":
        return common + ["x", 3, [object()], [("x",)]]
    if kind == "mujoco":
        return common + ["x", 3]
    raise AssertionError(f"no wrong values for kind {kind!r}")


def _kind(v):
    if isinstance(v, Kind):
        return v.kind
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "count"
    if isinstance(v, float):
        return "number"
    if isinstance(v, str):
        return "str"
    if isinstance(v, np.ndarray):
        return "matrix" if v.ndim == 2 else "vector"
    if isinstance(v, (_native.System, _native.Estimator, _native.Controller, _native.Synthesis)):
        return "object"
    if type(v).__module__.startswith("mujoco"):
        return "mujoco"
    if isinstance(v, tuple):
        return "tuple"
    if isinstance(v, list):
        if all(isinstance(x, str) for x in v):
            return "strings"
        if all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            return "counts"
        if all(isinstance(x, float) for x in v):
            return "vector"
        return "list"
    raise AssertionError(f"no kind for {v!r}")


#: Keyword arguments that exclude each other: a valid call gives one of each group, and a wrong
#: value of one is tried with the others left out.
EXCLUSIVE = {"loop_margin": ("jitter", "filtered", "observer"), "loop_certified": ("jitter", "filtered", "observer"),
             "loop_verify": ("jitter", "filtered", "observer"), "loop_envelope": ("jitter", "filtered", "observer")}
#: the rivals whose valid value makes a valid call with the others' (loop_verify's certificate fits
#: one loop: the jitter loop it was found for; loop_envelope's start and box are the state loop's)
VALID_RIVALS = {"loop_verify": ("jitter",), "loop_envelope": ("jitter",)}


def _without_rivals(name, kw, keep):
    group = EXCLUSIVE.get(name, ())
    return {k: v for k, v in kw.items() if k not in group or k == keep}


def _plain(kw):
    return {k: (v.value if isinstance(v, Kind) else v) for k, v in kw.items()}


def test_every_native_parameter_has_a_valid_value(native_api):
    """The walk below covers every callable of riplmi._native: a callable or parameter added to the
    module without a valid value here fails, and the valid values are valid (all together)."""
    import inspect

    objects, valid = native_api
    calls = _native_callables(objects)
    names = {name for name, _, _ in calls}
    # the API of the issue is all there (the introspection finds it)
    for want in ["System.builtin", "System.from_toml", "System.from_matrices", "Controller", "Estimator.state",
                 "Estimator.difference", "Estimator.observer", "Estimator.wrapping", "Rollout", "run_rollouts",
                 "synthesize", "max_loop_delay", "loop_abscissa", "loop_margin", "loop_certified", "loop_verify", "loop_ultimate_bound", "spectral_abscissa", "spectral_abscissa_multi",
                 "simulate", "closed_loop_abscissa", "control_quality", "printed", "Controller.step",
                 "Controller.step_into", "Controller.step_batch", "Controller.mode", "System.f",
                 "System.lipschitz_check", "parse_gain", "limit"]:
        assert want in names, want
    for name, f, params in calls:
        if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params):
            continue  # the classes made by factories (below)
        missing = [p.name for p in params if p.name not in valid.get(name, {})]
        assert not missing, f"add valid values of {name}({', '.join(missing)}) to VALID in _instances"
        group = VALID_RIVALS.get(name, EXCLUSIVE.get(name, (None,)))
        for keep in group:  # valid together: the errors below are the wrong argument's
            f(**_plain(_without_rivals(name, valid.get(name, {}), keep)))


def test_the_native_classes_made_by_factories_refuse_a_direct_call(native_api):
    for cls in (_native.System, _native.Synthesis, _native.Estimator):
        for args, kw in [((), {}), ((1, "x"), {"A": 2})]:
            with pytest.raises(RiplmiError) as e:
                cls(*args, **kw)
            assert str(e.value).startswith(cls.__name__ + ":") and "\n" not in str(e.value)


def test_every_native_parameter_refuses_a_wrong_type_with_a_one_line_error_naming_it(native_api):
    objects, valid = native_api
    checked = 0
    for name, f, params in _native_callables(objects):
        if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params):
            continue
        for p in params:
            good = valid[name][p.name]
            for bad in _wrong_values(_kind(good), good.value if isinstance(good, Kind) else good,
                                     p.default is p.empty):
                kw = {**_plain(_without_rivals(name, valid[name], p.name if p.name in EXCLUSIVE.get(name, ()) else EXCLUSIVE.get(name, (None,))[0])), p.name: bad}
                try:
                    f(**kw)
                except RiplmiError as e:
                    msg = str(e)
                    assert "\n" not in msg and msg.startswith(p.name) and msg[len(p.name)] in ":[. ", \
                        (name, p.name, bad, msg)
                except BaseException as e:  # a TypeError, a panic (PanicException), ...
                    raise AssertionError(f"{name}({p.name}={bad!r}): {type(e).__name__}: {e}") from None
                else:
                    raise AssertionError(f"{name}({p.name}={bad!r}) was accepted")
                checked += 1
    assert checked > 500, checked


@pytest.mark.parametrize("call, needle", [
    (lambda: riplmi.System.from_matrices(A="x", A1=np.eye(2), B=np.ones((2, 1)), C=np.ones((1, 2)), L=np.eye(2), tau=1.0),
     "A: must be a matrix of numbers, got str"),
    (lambda: riplmi._native.spectral_abscissa("a", None, 1.0), "A0: must be a matrix of numbers, got str"),
    (lambda: riplmi._native.spectral_abscissa(np.eye(2), None, 1.0), "A1: must be a matrix of numbers, got NoneType"),
    (lambda: riplmi._native.Controller(F=[[1, 2]], feedforward="z"), "feedforward: must be a vector of numbers, got str"),
    (lambda: riplmi._native.spectral_abscissa(np.zeros((2, 2, 2)), np.eye(2), 1.0),
     "A0: expected a matrix (a 2-D array), got a 3-D array of shape (2, 2, 2)"),
    (lambda: riplmi._native.spectral_abscissa(np.eye(2), np.eye(2), 1.0, nodes=2**64), "nodes: must be <= 18446744073709551615"),
    (lambda: riplmi._native.spectral_abscissa(np.eye(2), np.eye(2), 1.0, nodes=-1), "nodes: must be >= 0, got -1"),
    (lambda: riplmi._native.Controller(np.zeros((1, 4)), np.zeros(1), nsim=-2), "nsim: must be >= 0, got -2"),
    (lambda: riplmi._native.Controller(np.zeros((1, 4)), np.zeros(1), measurement_delay_steps=10**30), "measurement_delay_steps: must be <="),
    (lambda: riplmi._native.Controller(np.zeros((1, 4)), np.zeros(1)).step_into(np.zeros(4), [0.0]), "out: must be a writable"),
    (lambda: riplmi._native.Estimator.difference(4, 1, [0, -2], 0.01), "positions[1]: must be >= 0, got -2"),
    (lambda: riplmi._native.run_rollouts("x"), "rollouts: must be a list, got str"),
    (lambda: riplmi._native.synthesize("example-a"), "system: must be a riplmi System, got str"),
    (lambda: riplmi._native.limit(3), "name: must be a string, got int"),
    (lambda: riplmi._native.spectral_abscissa(np.eye(2), np.eye(2), 10**400), "tau: must be a number within the range"),
    # a type's name is escaped: the message stays one line
    (lambda: riplmi._native.spectral_abscissa(type("two\nlines", (), {})(), np.eye(2), 1.0), "got two\\nlines"),
])
def test_issue_native_wrong_types_raise_riplmi_error_not_type_error(call, needle):
    with pytest.raises(RiplmiError) as e:
        call()
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_native_accepts_what_it_accepted():
    """Float64 arrays (also non-contiguous), lists of lists, int arrays and ints where floats are
    wanted give the same results; wrong shapes and non-finite values are still refused."""
    A0, A1 = np.array([[-2.0, 1.0], [0.0, -3.0]]), np.array([[0.1, 0.0], [0.2, 0.1]])
    want = _native.spectral_abscissa(A0, A1, 1.0, nodes=12)
    assert _native.spectral_abscissa(A0.tolist(), A1.tolist(), 1, nodes=np.int64(12)) == want
    assert _native.spectral_abscissa(np.asfortranarray(A0), A1.T.copy().T, np.float64(1.0), nodes=12) == want
    assert _native.spectral_abscissa(np.array([[-2, 1], [0, -3]]), A1, 1.0, nodes=12)[0] == pytest.approx(
        _native.spectral_abscissa(np.array([[-2.0, 1.0], [0.0, -3.0]]), A1, 1.0, nodes=12)[0])
    c = _native.Controller([[1, 2]], [0.5], saturation=10)
    assert c.step([1, 1]).tolist() == c.step(np.array([1.0, 1.0])).tolist() == [2.5]
    out = np.zeros(1)
    c.step_into(np.array([1.0, 1.0, 9.0])[:2], out)  # a view
    assert out.tolist() == [2.5]
    for bad, needle in [(np.full((2, 2), np.nan), "A0: contains a non-finite value"), (np.eye(3), "A1")]:
        with pytest.raises(RiplmiError, match=needle.replace("(", r"\(")):
            _native.spectral_abscissa(bad, A1, 1.0)
    with pytest.raises(RiplmiError, match="feedforward"):
        _native.Controller(np.zeros((1, 4)), np.zeros(2))
    with pytest.raises(RiplmiError, match="x: expected"):
        _native.Controller(np.zeros((1, 4)), np.zeros(1)).step_batch(np.zeros((1, 3)))


# --- the suite: errors up front, errors that fail the run, reports ------------------------------

def _matrix(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BASE = '[scenario.a]\nbase = "balance"\nduration = 1.5\n'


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
    msg = assert_one_line_error(cli("validate", "--matrix", path, "--out", str(tmp_path / "o")), where)
    assert path in msg
    assert not (tmp_path / "o").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("text, where", [
    ('rigs = ["nope"]\n' + BASE, "rigs"),
    ('rigs = []\n' + BASE, "rigs"),
    ('rigs = "paper"\n' + BASE, "rigs"),
    ('rigs = ["paper", "paper"]\n' + BASE, "rigs"),
    ('rigs = ["/nonexistent/rig.toml"]\n' + BASE, "rigs"),
    (BASE + 'rig = "nope"\n', "scenario.a.rig"),
    ('rigs = ["paper"]\n' + BASE + 'on.qube-servo-3.expect = "fail"\n', "scenario.a.on.qube-servo-3"),
    ('rigs = ["paper"]\n' + BASE + 'on.paper.expect = "maybe"\n', "scenario.a.on.paper.expect"),
    ('rigs = ["paper"]\n' + BASE + 'on.paper.tau = 1.0\n', "scenario.a.on.paper.tau"),
    ('rigs = ["paper"]\n' + BASE + 'on = 3\n', "scenario.a.on"),
])
def test_matrix_rig_errors_exit_2_before_any_run(tmp_path, text, where):
    """A matrix's rigs (top-level ``rigs``, a scenario's ``rig``, its ``on.RIG`` tables): a bad
    one is a one-line error naming the key, exit 2, before any run."""
    path = _matrix(tmp_path, text)
    msg = assert_one_line_error(cli("validate", "--matrix", path, "--out", str(tmp_path / "o")), where)
    assert path in msg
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
    from riplmi.suite import margins
    from riplmi.sweeps import sweep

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
    from riplmi.review import report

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
    from riplmi._util import outdir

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


def _interruptible():
    """In the child before exec: SIGINT to its default, so that Python installs its Ctrl-C handler
    even where this test process inherited SIGINT ignored (a suite launched as a background job)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "riplmi", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, env={**os.environ, "PYTHONWARNINGS": "ignore"},
                            preexec_fn=_interruptible)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_a_run_within_a_second_and_leaves_no_partial_file(tmp_path, sig):
    p = _start(["run", "--duration", "1000", "--save", "r.rrd"], tmp_path)
    # into the stepping loop: the recording is open (after the synthesis and the filter's design)
    for _ in range(600):
        if (tmp_path / "r.rrd.partial").exists() or p.poll() is not None:
            break
        time.sleep(0.1)
    time.sleep(1.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)  # uninterrupted, the 1000 s run would go on and exit 0
    assert p.returncode == 130, err
    assert "Traceback" not in err and leftovers(tmp_path) == []
    assert (tmp_path / "r.rrd").stat().st_size > 0  # what was recorded is kept, under its name


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_a_long_simulation_in_rust(tmp_path, sig):
    p = _start(["simulate", "--dt", "1e-5", "--t-end", "99", "--save", "s.rrd"], tmp_path)
    time.sleep(3)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)  # ten million RK4 steps: uninterrupted, it would finish and exit 0 or 1
    assert p.returncode == 130, err
    assert "Traceback" not in err and leftovers(tmp_path) == [] and not (tmp_path / "s.rrd").exists()


@pytest.mark.parametrize("jobs, sig", [("1", signal.SIGTERM), ("2", signal.SIGTERM), ("2", signal.SIGINT)])
def test_sigterm_stops_validate_leaving_no_partial_directory(tmp_path, jobs, sig):
    path = _matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 1000.0\n'
                             '[scenario.b]\nbase = "balance"\nduration = 1000.0\n')
    p = _start(["validate", "--matrix", path, "--out", "val", "--jobs", jobs], tmp_path)
    time.sleep(6)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert not (tmp_path / "val").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_validates_margin_processes_exits_130(tmp_path, sig):
    # the delay margins run on forked processes (--jobs 2): a signal there stops the workers
    # (SIGTERM, then SIGKILL for one that does not go) and the run, with nothing left behind
    path = _matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 0.5\n'
                             '[margins]\nscenario = "balance"\ncontrollers = ["di", "dd"]\nduration = 40.0\nmax_delay = 0.2\n')
    p = _start(["validate", "--matrix", path, "--out", "val", "--jobs", "2"], tmp_path)
    time.sleep(12)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and not (tmp_path / "val").exists() and leftovers(tmp_path) == []


#: long native work, each several seconds uninterrupted here: a spectrum of side 1200 (the limit
#: raised), a million Lipschitz samples, two 300 s rollouts on two threads
LONG_WORK = {
    "spectrum": ("import numpy as np\nA = np.random.default_rng(0).standard_normal((48, 48))",
                 "_native.spectral_abscissa(A, 0.1 * A, 1.0, nodes=24)"),
    "lipschitz": ("s = _native.System.builtin('example-a')", "s.lipschitz_check(samples=10**6)"),
    "rollouts": ("from riplmi.loop import engine\nfrom riplmi.rig import scenarios\n"
                 "rs = [engine.rollout(engine.prepare(scenarios.get('balance').with_(duration=300.0))) for _ in range(2)]",
                 "_native.run_rollouts(rs, 2)"),
}


@pytest.mark.parametrize("what, sig", [("spectrum", signal.SIGINT), ("lipschitz", signal.SIGTERM),
                                       ("rollouts", signal.SIGINT), ("rollouts", signal.SIGTERM)])
def test_long_native_work_answers_a_signal_within_a_second(what, sig):
    """The eigenvalue step of the spectrum, the Lipschitz sampling and a batch of rollouts poll
    Python's signal handlers (SIGTERM mapped to KeyboardInterrupt as the CLI does)."""
    setup, work = LONG_WORK[what]
    code = (f"import signal, time\nfrom riplmi import _native, cli\nsignal.signal(signal.SIGTERM, cli._sigterm)\n{setup}\n"
            f"print('ready', flush=True)\nt = time.monotonic()\n{work}\nprint('finished', time.monotonic() - t)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "RIPLMI_MAX_SPECTRUM_SIDE": "1300", "PYTHONWARNINGS": "ignore"},
                         preexec_fn=_interruptible)
    assert p.stdout.readline().strip() == "ready", p.communicate(timeout=60)[1][-2000:]
    time.sleep(0.5)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    # stopped before the work was done, by the signal (how fast is `riplmi bench signals`'s figure)
    assert "finished" not in out and err.strip().splitlines()[-1] == "KeyboardInterrupt", (out, err[-2000:])


SWEEP_SPEC = """
scenario = "balance"
method = "sobol"
samples = 8
seed = 5
duration = 100.0

[ranges]
pendulum_mass_scale = [0.8, 1.2]
"""


@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time (see tests/test_sweeps.py)
@pytest.mark.parametrize("engine, sig", [("local", signal.SIGTERM), ("local", signal.SIGINT), ("ray", signal.SIGTERM)])
def test_a_signal_stops_a_sweep_keeping_whole_chunks(tmp_path, engine, sig):
    """In the second chunk (two rollouts of 100 s, seconds of work), a signal stops the sweep at
    once: exit 130, the first chunk kept as one whole part, nothing half-written. (The Ray engine
    stops its tasks as fast; shutting down the local cluster it started takes about a second
    more.)"""
    if engine == "ray":
        pytest.importorskip("ray")
    (tmp_path / "spec.toml").write_text(SWEEP_SPEC)
    p = _start(["sweep", "--spec", "spec.toml", "--out", "out", "--chunk", "2", "--jobs", "1", "--engine", engine],
               tmp_path)
    rows = tmp_path / "out" / "rows"
    for _ in range(6000):  # (a local Ray cluster on a busy machine takes its time to start)
        if p.poll() is not None or (rows.is_dir() and any(f.endswith(".parquet") for f in os.listdir(rows))):
            break
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)  # uninterrupted: six more rollouts of 100 s
    assert p.returncode == 130 and "interrupted: 2 of 8 samples" in err, err[-2000:]
    assert sorted(os.listdir(rows)) == ["part-000000000-000000001.parquet"] and leftovers(tmp_path) == []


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
    _clean(lambda: riplmi.spectral_abscissa(a, b, c))


@SETTINGS
@given(A0=st.lists(st.lists(hostile_floats, min_size=2, max_size=2), min_size=2, max_size=2),
       A1=st.lists(st.lists(hostile_floats, min_size=2, max_size=2), min_size=2, max_size=2), tau=hostile_floats)
def test_hypothesis_spectral_abscissa_any_matrices(A0, A1, tau):
    _clean(lambda: riplmi.spectral_abscissa(A0, A1, tau))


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
    _clean(lambda: simulate(s, g, x0, dt=dt, t_end=t_end, record_every=record_every))


@SETTINGS
@given(name=anything, us=anything, ell=anything, tau=anything)
def test_hypothesis_systems_get_any_arguments(name, us, ell, tau):
    _clean(lambda: systems.get(name, uncertainty_scale=us, lipschitz=ell, tau=tau))


@SETTINGS
@given(half_widths=anything, samples=anything)
def test_hypothesis_lipschitz_check_any_arguments(half_widths, samples):
    s = systems.get("example-a")

    def call():
        c = systems.lipschitz_check(s, half_widths=half_widths, samples=samples)
        # a bound "holds" only on a box of non-negative half-widths
        assert all(h >= 0 for h in c["region"] if h is not None)

    _clean(call)


@SETTINGS
@given(changes=st.dictionaries(st.sampled_from(["tau", "measurement_delay", "actuation_delay", "duration", "control_rate",
                                                "latency", "jitter", "seed", "timestep", "save", "spawn"]),
                               anything, min_size=1, max_size=3))
def test_hypothesis_run_refuses_any_bad_argument_before_running(changes, monkeypatch):
    """Every generated change is checked at the entry of run(): the loop itself never starts (it is
    replaced by a stub here, so that a valid set of arguments returns at once)."""
    import mujoco

    from riplmi.rig import plant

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
        f'[scenario.a]\nbase = "balance"\nduration = 1.5\n{key} = {value}\n'
    if section == "sweep.grid":
        text = BASE + f'[sweep]\nmethod = "grid"\n[{section}]\n{key} = {value}\n'
    path = _matrix(tmp_path, text)
    try:
        validate.load_matrix(path)
    except RiplmiError as e:
        assert "\n" not in str(e) and path in str(e) and ":0:" not in str(e), str(e)


#: options that make others meaningless, each with values that are valid on their own
CONFLICTS = [
    (["margin", "--scenario", "balance"], {"--system": "rip-mujoco", "--controller": "di", "--filtered": "5",
                                           "--positions": "0,2", "--period": "0.002", "--latency": "0.001",
                                           "--jitter": "0", "--upper": "0.1", "--design-loop-delay": "max",
                                           "--tau": "1", "--lipschitz": "1", "--uncertainty-scale": "1"}),
    (["simulate", "--no-uncertainty"], {"--uncertainty-scale": "5"}),
    (["sweep", "--out", "OUT", "--rerun", "0"], {"--spec": "s.toml", "--matrix": "m.toml", "--resume": None,
                                                "--engine": "local", "--address": "auto", "--jobs": "1",
                                                "--chunk": "4", "--samples": "8", "--seed": "1", "--duration": "1",
                                                "--method": "grid", "--metric": "ise"}),
]


@pytest.mark.parametrize("base, other, value", [(b, o, v) for b, others in CONFLICTS for o, v in others.items()])
def test_conflicting_options_are_refused_naming_both_before_any_work(tmp_path, base, other, value):
    args = [a.replace("OUT", str(tmp_path / "o")) for a in base] + [other] + ([] if value is None else [value])
    msg = assert_one_line_error(cli(*args), other)
    assert base[1] in msg and "exclude each other" in msg
    assert not (tmp_path / "o").exists()


def test_a_second_sweep_into_a_directory_in_use_is_refused(tmp_path):
    """Two sweeps into one directory would write overlapping parts that no --resume could
    finish: while one holds the directory, the other stops at once, writing nothing."""
    from riplmi._util import outdir

    (tmp_path / "spec.toml").write_text(SWEEP_SPEC)
    out = tmp_path / "out"
    with outdir.locked("--out", str(out)):
        for extra in ([], ["--resume"]):
            msg = assert_one_line_error(cli("sweep", "--spec", str(tmp_path / "spec.toml"), "--out", str(out), *extra),
                                        "another riplmi run is writing")
            assert str(out) in msg
        assert not out.exists()


def test_the_next_run_removes_what_a_killed_run_left_and_nothing_else(tmp_path):
    """A SIGKILLed validate leaves its temporary folder beside the output; the next run into the
    same directory (holding its lock, as the killed one did) removes it; the live temporary folder
    of another directory (``val-b``) stays."""
    import tempfile

    path = _matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 1000.0\n')
    p = _start(["validate", "--matrix", path, "--out", "val", "--jobs", "1"], tmp_path)
    for _ in range(600):
        if [n for n in os.listdir(tmp_path) if n.startswith(".riplmi-partial-val-")] or p.poll() is not None:
            break
        time.sleep(0.1)
    p.kill()
    p.communicate(timeout=60)
    stale = [n for n in os.listdir(tmp_path) if n.startswith(".riplmi-partial-val-")]
    assert len(stale) == 1, os.listdir(tmp_path)
    other = tempfile.mkdtemp(prefix=".riplmi-partial-val-b-", dir=tmp_path)
    short = _matrix(tmp_path, '[scenario.a]\nbase = "balance"\nduration = 1.5\n')
    assert cli("validate", "--matrix", short, "--out", str(tmp_path / "val")).returncode == 0
    assert not (tmp_path / stale[0]).exists() and os.path.isdir(other)
    assert (tmp_path / "val" / "report.md").exists()


@pytest.mark.parametrize("spec, where", [
    ('method = "sobol"\nsamples = 20000\n[ranges]\nplay = [0.001, 0.01]\n', "samples: sweep samples: 20000 exceeds"),
    ('samples = 10001\n[ranges]\nplay = [0.001, 0.01]\n', "samples: sweep samples: 10001 exceeds"),
    ('method = "grid"\n[grid]\nplay = ' + str([0.001 * (i + 1) for i in range(101)]) + '\npendulum_mass_scale = '
     + str([1.0 + 0.001 * i for i in range(100)]) + '\n', "grid: sweep samples: 10100 exceeds"),
    ('duration = 1e9\n[ranges]\nplay = [0.001, 0.01]\n', "duration: 1e+09 s"),
    ('method = "grid"\n[grid]\ntau = [0.5, 1e9]\n', "grid.tau: tau: 1e+09 s"),
    ('[ranges]\ntau = [0.0, 1e9]\n', "ranges.tau: tau: 1e+09 s"),
])
def test_a_sweep_spec_meets_the_limits_a_matrix_does(tmp_path, spec, where):
    """The limits validate applies to a matrix's [sweep] (the samples, every run's size) apply to
    `riplmi sweep` too, before anything is written."""
    (tmp_path / "s.toml").write_text('scenario = "balance"\n' + spec)
    assert_one_line_error(cli("sweep", "--spec", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")), where)
    assert not (tmp_path / "o").exists()


def test_a_sobol_sweep_in_a_matrix_counts_its_samples_not_its_ranges(tmp_path):
    ok = '[scenario.a]\nbase = "balance"\n[sweep]\nmethod = "sobol"\nsamples = 16\n[sweep.ranges]\nplay = [0.001, 0.01]\n'
    assert validate.load_matrix(_matrix(tmp_path, ok)).sweep["samples"] == 16
    big = ok.replace("samples = 16", "samples = 20000")
    assert_one_line_error(cli("validate", "--matrix", _matrix(tmp_path, big), "--out", str(tmp_path / "o")),
                          "sweep.samples: sweep samples: 20000 exceeds")
