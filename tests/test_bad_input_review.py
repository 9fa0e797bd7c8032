"""Bad input found by the independent review: numbers that reached formatting or integer
conversion (an internal error, exit 3), meaningless values accepted, messages naming the wrong
field, Python API calls that raised TypeError/AttributeError, output paths that failed only after
the work, stdout on a full device. Regression cases, then property tests over the float range."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from riplmi import RiplmiError
from riplmi._util import checks

sys.path.insert(0, os.path.dirname(__file__))
from test_bad_input import assert_one_line_error, cli  # noqa: E402

#: floats a parser or option may meet: subnormals, the ends of the range, NaN, inf
HOSTILE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(
    [5e-324, 1e-320, 1e-310, 1e308, 1.7976931348623157e308, -1e308, 0.0, -0.0, math.nan, math.inf, -math.inf]))
ANY_NUMBER = st.one_of(HOSTILE, st.booleans(), st.integers(min_value=-10**30, max_value=10**30))


# --- 1./3. tiny and huge numbers on the command line: exit 2 naming the option ------------------

@pytest.mark.parametrize("args, needle", [
    (["simulate", "--t-end", "1e308"], "--t-end"),
    (["simulate", "--dt", "1e-320"], "--t-end / --dt"),
    (["simulate", "--tau", "1e308"], "--tau"),
    (["simulate", "--dt", "1e308"], "--dt"),  # no step at all: it was 'bounded'
    (["simulate", "--t-end", "1e-320"], "--dt"),
    (["run", "--measurement-delay", "1e308"], "measurement_delay"),
    (["run", "--actuation-delay", "1e308"], "actuation_delay"),
    (["run", "--control-rate", "1e-320"], "control_rate"),
    (["run", "--sensor-noise", "1e308"], "sensor_noise"),  # it was: "estimator: no steady-state Kalman gain"
    (["margin", "--jitter", "1e308"], "--jitter"),  # it was: "delayed[0].A: non-finite"
    (["margin", "--latency", "1e308"], "--latency"),
    (["margin", "--period", "1e308"], "--period"),
    (["margin", "--period", "1e-320"], "--period"),
    (["margin", "--upper", "1e308"], "--upper"),
    (["margin", "--upper", "1e-320"], "--upper"),
    (["margin", "--filtered", "1e308"], "--filtered"),
])
def test_extreme_numbers_are_bad_input_naming_the_option(args, needle):
    assert_one_line_error(cli(*args), needle)


def test_stdout_on_a_full_device_is_one_line_not_a_traceback():
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "riplmi", "scenarios"], stdout=full, stderr=subprocess.PIPE,
                           text=True, timeout=60)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "No space left" in p.stderr


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(span=HOSTILE, step=HOSTILE)
def test_steps_never_overflow(span, step):
    """``checks.steps`` (every ``duration / dt`` of the package) answers a limit error, never an
    OverflowError or ValueError of round()."""
    if not (step > 0 and math.isfinite(step) and math.isfinite(span)):
        return
    try:
        k = checks.steps("f", span, step, "MAX_STEPS", "f / dt =")
    except RiplmiError as e:
        assert str(e).startswith("f: ")
    else:
        assert 0 <= k <= checks.limit("MAX_STEPS") or span < 0


def _margin_args(**kw):
    base = dict(period=0.002, latency=0.001, jitter=5e-5, upper=0.5, filtered=None)
    return argparse.Namespace(**{**base, **kw})


@settings(max_examples=200, deadline=None)
@given(field=st.sampled_from(["period", "latency", "jitter", "upper", "filtered"]),
       v=st.floats(min_value=0.0, allow_nan=False, allow_infinity=False))
def test_margin_loop_options_are_checked_in_range(field, v):
    from riplmi.cli.margin import _check_loop

    try:
        _check_loop(_margin_args(**{field: v}))
    except RiplmiError as e:
        assert f"--{field}" in str(e) or "--period" in str(e), str(e)


# --- 2. meaningless values of a scenario, all the way to the entry check ------------------------

SCENARIO_NUMBERS = ("tau", "measurement_delay", "actuation_delay", "duration", "control_rate", "estimator_bandwidth",
                    "latency", "jitter", "sensor_noise", "process_noise")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(field=st.sampled_from(SCENARIO_NUMBERS), v=ANY_NUMBER)
def test_a_scenario_value_is_checked_before_any_work(field, v):
    """Any number (a bool, NaN, inf, a subnormal, 1e308) in a scenario field is either taken or
    refused with a one-line RiplmiError naming the field: never an OverflowError, never a bool."""
    from riplmi.loop import closed_loop, engine
    from riplmi.rig import scenarios

    sc = scenarios.get("balance")
    try:
        sc2 = sc.with_(**{field: v})
        sc2.validate()
        closed_loop.check_entry(sc2, save=None, spawn=False, connect=None, progress=None, stream_every=0.25)
        engine.loop_steps(sc2, 0.001)
    except RiplmiError as e:
        msg = str(e)
        assert len(msg.splitlines()) == 1
        assert field in msg or "control_rate" in msg or "period" in msg, msg
    else:
        assert not isinstance(v, bool), f"{field} = {v!r} taken as a number"
        assert math.isfinite(v)


def test_a_bool_is_no_delay():
    from riplmi.rig import scenarios

    for k in ("tau", "measurement_delay", "actuation_delay"):
        with pytest.raises(RiplmiError, match=k):
            scenarios.get("balance").with_(**{k: True}).validate()


def test_simulate_refuses_a_step_longer_than_the_run_or_the_delay():
    from riplmi.design import controller, systems
    from riplmi.loop.simulation import simulate

    s = systems.get("example-a")
    g = controller.resolve("paper", s)
    for kw, needle in ((dict(dt=1e308), "dt"), (dict(dt=1e-320), "t_end"), (dict(t_end=1e308), "t_end"),
                       (dict(dt=0.5, t_end=0.1), "dt")):
        with pytest.raises(RiplmiError, match=needle):
            simulate(s, g, [1.0, 0.0, 0.0], **kw)


def test_resume_must_be_a_bool():
    from riplmi.rig import scenarios
    from riplmi.sweeps import sweep_run

    plan = sweep_run.plan_of_table({"method": "grid", "grid": {"play": [0.0]}}, scenarios.get("balance"), "t")
    for bad in ("no", 1, None):
        with pytest.raises(RiplmiError, match="--resume"):
            sweep_run.run(plan, "/tmp/never-written-riplmi", resume=bad)
    assert not os.path.exists("/tmp/never-written-riplmi")


def test_a_recording_or_a_plot_wants_its_format(tmp_path):
    import riplmi
    from riplmi.design import controller, systems
    from riplmi.loop.simulation import simulate
    from riplmi.review import plots, recording

    s = systems.get("example-a")
    tr = simulate(s, controller.resolve("paper", s), [1.0, 0.0, 0.0], t_end=0.5)
    with pytest.raises(RiplmiError, match=r"\.rrd"):
        recording.record(tr, str(tmp_path / "x.txt"))
    with pytest.raises(RiplmiError, match=r"\.png"):
        plots.plot_trajectory(tr, str(tmp_path / "x.rrd"))
    with pytest.raises(RiplmiError, match=r"\.rrd"):
        riplmi.run(save=str(tmp_path / "x.txt"))
    assert os.listdir(tmp_path) == []


# --- 1. output paths that fail only after the work ---------------------------------------------

def _bad_targets(tmp_path):
    loop = tmp_path / "loop.rrd"
    os.symlink(loop, loop)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    os.symlink(b, a)
    os.symlink(a, b)
    dangling = tmp_path / "dangling.rrd"
    os.symlink(tmp_path / "nowhere" / "x.rrd", dangling)
    return {"loop": str(loop), "pair": str(a), "dangling": str(dangling)}


def test_symlink_loops_and_dangling_links_are_refused_before_work(tmp_path):
    from riplmi._util import outdir

    t = _bad_targets(tmp_path)
    for name, path in t.items():
        suffix = os.path.splitext(path)[1]
        with pytest.raises(RiplmiError, match="symbolic link"):
            checks.out_file("--save", path, (suffix,))
        with pytest.raises(RiplmiError, match="symbolic link"):
            outdir.check_writable(path)
    with pytest.raises(RiplmiError, match="symbolic link"):
        outdir.check_out_dir("--out", t["dangling"])
    assert_one_line_error(cli("simulate", "--save", t["loop"]), "loop of symbolic links")
    assert_one_line_error(cli("simulate", "--plot", t["pair"]), "--plot")
    assert_one_line_error(cli("run", "--save", t["dangling"], "--duration", "0.1"), "symbolic link to nothing")


def test_an_immutable_target_is_refused_before_work(tmp_path):
    f = tmp_path / "x.rrd"
    f.write_bytes(b"")
    if subprocess.run(["chattr", "+i", str(f)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        with pytest.raises(RiplmiError, match="not writable"):
            checks.out_file("--save", str(f), (".rrd",))
        assert_one_line_error(cli("simulate", "--save", str(f)), "--save")
    finally:
        subprocess.run(["chattr", "-i", str(f)], capture_output=True)


# --- 4. the public functions of margins, sweep_run, recording, plots: wrong types ---------------

def _calls():
    from riplmi.review import plots, recording
    from riplmi.rig import scenarios
    from riplmi.suite import margins
    from riplmi.sweeps import sweep_run

    sc = scenarios.get("balance")
    F = [[1.0, 2.0, 3.0, 4.0]]
    return [
        ("certified_gain(None, sc)", margins.certified_gain, (None, sc), {}, "F"),
        ("certified_gain(F, 'balance')", margins.certified_gain, (F, "balance"), {}, "sc"),
        ("certified_gain estimator=3", margins.certified_gain, (F, sc), {"estimator": 3}, "estimator"),
        ("certified_gain estimator=x", margins.certified_gain, (F, sc), {"estimator": "x"}, "estimator"),
        ("predicted('x')", margins.predicted, ("x",), {}, "F"),
        ("predicted h_max=1e308", margins.predicted, (F,), {"h_max": 1e308}, "h_max"),
        ("predicted step=1e-320", margins.predicted, (F,), {"step": 1e-320}, "step"),
        ("predicted tau=nan", margins.predicted, (F,), {"tau": math.nan}, "tau"),
        ("measured(None)", margins.measured, (None,), {}, "sc"),
        ("measured h_max=True", margins.measured, (sc,), {"h_max": True}, "h_max"),
        ("observer_of(1, sc)", margins.observer_of, (1, sc), {}, "F"),
        ("kalman_covers 1x3", margins.kalman_covers, ([[1, 2, 3]], sc), {}, "F"),
        ("ultimate_bound({}, sc)", margins.ultimate_bound, ({}, sc), {}, "F"),
        ("limit_cycle duration='x'", margins.limit_cycle, (sc,), {"duration": "x"}, "duration"),
        ("certified(None, sc)", margins.certified, (None, sc), {}, "info"),
        ("certified loop_delay='a'", margins.certified, ({"loop_delay": "a"}, sc), {}, "loop_delay"),
        ("sweep run(None, o)", sweep_run.run, (None, "o"), {}, "plan"),
        ("rerun(None, 0)", sweep_run.rerun, (None, 0), {}, "--out"),
        ("rerun(o, 'x')", sweep_run.rerun, ("o", "x"), {}, "--rerun"),
        ("rerun save=x.txt", sweep_run.rerun, ("o", 0), {"save": "x.txt"}, "--save"),
        ("plan_of_table(None)", sweep_run.plan_of_table, (None, sc, "s"), {}, "table"),
        ("plan_of_table base=None", sweep_run.plan_of_table, ({}, None, "s"), {}, "base"),
        ("plan_from_file(None)", sweep_run.plan_from_file, (None,), {}, "--spec"),
        ("scenario_of_manifest(None)", sweep_run.scenario_of_manifest, (None,), {}, "man"),
        ("scenario_of_manifest x0=1", sweep_run.scenario_of_manifest, ({"scenario": {"x0": 1}},), {}, "x0"),
        ("scenario_of_manifest bogus", sweep_run.scenario_of_manifest, ({"scenario": {"x0": [0, 0, 0, 0], "bogus": 1}},), {},
         "man['scenario']"),
        ("check_table(None)", sweep_run.check_table, (None, ""), {}, "table"),
        ("record(None, x.rrd)", recording.record, (None, "x.rrd"), {}, "traj"),
        ("blueprint('a', ...)", recording.blueprint, ("a", 1, 1, True), {}, "nstates"),
        ("blueprint lyapunov=1", recording.blueprint, (1, 1, 1, 1), {}, "lyapunov"),
        ("rip_blueprint lyapunov='yes'", recording.rip_blueprint, (), {"lyapunov": "yes"}, "lyapunov"),
        ("rip_blueprint fell_to='x'", recording.rip_blueprint, (), {"fell_to": "x"}, "fell_to"),
        ("RipStream(None)", recording.RipStream, (None,), dict(save=None, spawn=False, url=None, gain={}), "scenario"),
        ("RipStream save=x.txt", recording.RipStream, (sc,), dict(save="x.txt", spawn=False, url=None, gain={}), "save"),
        ("screenshot(nofile)", recording.screenshot, ("nofile.rrd", "x.png"), {}, "rrd"),
        ("screenshot(None)", recording.screenshot, (None, "x.png"), {}, "rrd"),
        ("screenshot(x, x.txt)", recording.screenshot, ("x.rrd", "x.txt"), {}, "png"),
        ("color_of(None)", recording.color_of, (None,), {}, "kind"),
        ("outcome_text(None)", recording.outcome_text, (None,), {}, "m"),
        ("plot_trajectory('x', 'y')", plots.plot_trajectory, ("x", "y"), {}, "traj"),
        ("plot_comparison('x', 'y', 'z')", plots.plot_comparison, ("x", "y", "z"), {}, "trajs"),
        ("plot_comparison([], [], z.png)", plots.plot_comparison, ([], [], "z.png"), {}, "trajs"),
        ("plots.outcome_text(3)", plots.outcome_text, (3,), {}, "m"),
    ]


@pytest.mark.parametrize("i", range(len(_calls())), ids=[c[0] for c in _calls()])
def test_public_functions_raise_one_line_riplmi_error_naming_the_parameter(i):
    _, f, a, kw, needle = _calls()[i]
    with pytest.raises(RiplmiError) as e:
        f(*a, **kw)
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and needle in msg, msg


def test_a_truncated_parquet_part_is_a_one_line_error_naming_it(tmp_path):
    from riplmi.sweeps import dataset

    d = tmp_path / "sweep"
    os.makedirs(d / dataset.ROWS)
    part = d / dataset.ROWS / "part-000000000-000000003.parquet"
    part.write_bytes(b"PAR1\x00\x01truncated")
    with pytest.raises(RiplmiError, match="not a readable Parquet part") as e:
        dataset.done_indices(str(d))
    assert str(part) in str(e.value) and len(str(e.value).splitlines()) == 1


def test_lipschitz_half_widths_whose_squares_overflow_are_refused():
    from riplmi.design import systems

    s = systems.get("example-a")
    for hw in (1e200, 1e308):
        with pytest.raises(RiplmiError, match="half_widths"):
            systems.lipschitz_check(s, half_widths=[hw] * s.nstates, samples=100)


# --- 5. the native layer: forged addresses, huge sizes, NaN, one MjData for two rollouts --------

def _rollout_kwargs(**changes):
    """The arguments engine.rollout passes to the native Rollout for the balance scenario."""
    from riplmi.loop import engine
    from riplmi.rig import scenarios

    s = engine.prepare(scenarios.get("balance").with_(duration=0.05))
    captured = {}
    real = engine._native.Rollout

    class Capture:
        def __init__(self, *a, **kw):
            captured["a"], captured["kw"] = a, kw

    engine._native.Rollout = Capture
    try:
        engine.rollout(s)
    finally:
        engine._native.Rollout = real
    a, kw = list(captured["a"]), dict(captured["kw"])
    for k, v in changes.items():
        if k in ("model", "data"):
            a[0 if k == "model" else 1] = v
        else:
            kw[k] = v
    return s, a, kw


class _Forged:
    """An object that looks like an MjModel/MjData to duck typing, at a made-up address."""

    def __init__(self, real):
        self._address = 12345678
        for k in ("qpos", "qvel", "ctrl", "qfrc_applied", "dof_frictionloss", "xpos", "xquat", "warning"):
            if hasattr(real, k):
                setattr(self, k, getattr(real, k))


@pytest.mark.parametrize("change, needle", [
    ("forged model", "model"), ("forged data", "data"), ("data of another model", "data"),
    ({"tau_steps": 10**12}, "tau_steps"), ({"steps": 10**12}, "steps"),
    ({"dt": math.nan}, "dt"), ({"fall_angle": math.nan}, "fall_angle"), ({"x0": [math.nan, 0, 0, 0]}, "x0"),
    ({"coupling": math.inf}, "coupling"),
])
def test_the_native_rollout_refuses_forged_objects_sizes_and_nan(change, needle):
    # in a child process: an extension built before these checks segfaults here, and that must
    # fail this test, not end the test run
    _in_child(f"_native_case({change!r}, {needle!r})")


def test_two_rollouts_on_one_mjdata_are_refused_and_zero_threads_too():
    _in_child("_shared_case()")


def _in_child(call: str) -> None:
    code = f"import sys; from math import nan, inf; sys.path.insert(0, {os.path.dirname(__file__)!r}); import test_bad_input_review as T; T.{call}"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])


def _native_case(change, needle):
    import mujoco

    from riplmi import _native

    if change == "forged model":
        s, a, kw = _rollout_kwargs()
        a[0] = _Forged(a[0])
    elif change == "forged data":
        s, a, kw = _rollout_kwargs()
        a[1] = _Forged(a[1])
    elif change == "data of another model":
        s, a, kw = _rollout_kwargs()
        other = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        a[1] = mujoco.MjData(other)
    else:
        s, a, kw = _rollout_kwargs(**change)
    with pytest.raises(RiplmiError) as e:
        _native.Rollout(*a, **kw)
    assert str(e.value).startswith(needle), str(e.value)


def _shared_case():
    from riplmi import _native

    s, a, kw = _rollout_kwargs()
    r1, r2 = _native.Rollout(*a, **kw), _native.Rollout(*a, **kw)
    with pytest.raises(RiplmiError, match="shares its MjData"):
        _native.run_rollouts([r1, r2], 2)
    with pytest.raises(RiplmiError, match="threads"):
        _native.run_rollouts([r1], 0)
    _native.run_rollouts([r1], 1)
    assert r1.done
