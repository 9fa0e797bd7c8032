"""The DDE simulator from Python: against SciPy's solve_ivp over the method of steps, the CLI,
Rerun recordings read back, and the reproduction report."""

import json
import os
import subprocess

import numpy as np
import pytest

from riplmi.design import controller
from riplmi.design import systems
from riplmi.loop.simulation import simulate


def _scipy_reference(sys_, F, ff, x0, t_end, uncertainty=True):
    """Method of steps with DOP853 at rtol 1e-12: on [kτ, (k+1)τ] the delayed state is the
    previous segment's dense output (the constant x0 before 0)."""
    from scipy.integrate import solve_ivp

    tau = sys_.tau
    MA = sys_.DA @ sys_.EA if uncertainty and sys_.DA.size else np.zeros_like(sys_.A)
    MB = sys_.DB @ sys_.EB if uncertainty and sys_.DB.size else np.zeros_like(sys_.B)
    segments = []

    def delayed(t):
        s = t - tau
        if s <= 0:
            return x0
        k = min(int(s // tau), len(segments) - 1)
        return segments[k].sol(s)

    def rhs(t, x):
        u = F @ x - ff
        return (sys_.f(list(x)) + (sys_.A + np.sin(3 * t) * MA) @ x + sys_.A1 @ delayed(t)
                + (sys_.B + np.cos(2 * t) * MB) @ u)

    x = np.array(x0, dtype=float)
    t0 = 0.0
    while t0 < t_end - 1e-12:
        t1 = min(t0 + tau, t_end)
        seg = solve_ivp(rhs, (t0, t1), x, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        segments.append(seg)
        x, t0 = seg.y[:, -1], t1
    return lambda t: segments[min(int(t // tau), len(segments) - 1)].sol(t)


def test_agrees_with_scipy_method_of_steps():
    # RK4 at dt = 1e-3: global error O(dt^4) ≈ 1e-12 times the derivative bounds; DOP853 at
    # 1e-12: the two agree to 1e-7 relative to the state's size
    pytest.importorskip("scipy")
    s = systems.get("example-a")
    g = controller.resolve("paper", s)
    x0 = [1.0, 0.4, -0.6]
    tr = simulate(s, g, x0, dt=1e-3, t_end=6.0, record_every=100)
    ref = _scipy_reference(s, g.F, g.feedforward, np.array(x0), 6.0)
    scale = max(1.0, np.abs(tr.states).max())
    for t, x in zip(tr.time, tr.states):
        np.testing.assert_allclose(x, ref(t), atol=1e-7 * scale, rtol=0, err_msg=f"t = {t}")


def test_metrics_and_lyapunov_of_a_synthesised_gain():
    s = systems.get("example-a")
    g = controller.resolve("di", s)
    tr = simulate(s, g, [10, 4, -6], dt=1e-3, t_end=20.0, record_every=10)
    m = tr.metrics
    # the certificate claims ultimate boundedness only (-dB(t) B+ f(0) persists), and the run
    # settles on a ball: bounded, with the bound measured
    assert m["outcome"] == "bounded" and m["test"] == "level"
    assert m["ultimate_bound"] == m["max_norm_tail"] > 100 * m["floor"]
    assert m["spectral_abscissa"] < 0
    assert tr.lyapunov is not None and tr.lyapunov[0] > tr.lyapunov[-1] > 0
    assert m["max_abs_u"] == pytest.approx(np.abs(tr.inputs).max())
    assert tr.states.shape == (2001, 3) and tr.inputs.shape == (2001, 4) and tr.outputs.shape == (2001, 2)
    np.testing.assert_allclose(tr.outputs, tr.states @ s.C.T, rtol=1e-12, atol=1e-12)


def test_same_inputs_bit_identical():
    s = systems.get("rip-paper")
    g = controller.resolve("paper", s)
    a = simulate(s, g, [0.1, 0, 0, 0], t_end=5.0)
    b = simulate(s, g, [0.1, 0, 0, 0], t_end=5.0)
    assert a.states.tobytes() == b.states.tobytes()


def test_simulate_cli_json_and_divergence(riplmi_cli, tmp_path):
    p = riplmi_cli("simulate", "--system", "example-a", "--controller", "di", "--no-uncertainty", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for k in ("outcome", "test", "evidence", "ultimate_bound", "envelope", "envelope_ratios", "envelope_rate",
              "floor", "x_end", "norm_end", "max_norm_tail", "max_abs_u", "spectral_abscissa"):
        assert k in d
    assert d["outcome"] == "converged" and d["ultimate_bound"] is None
    assert "converged" not in d and "diverged" not in d
    # a zero gain on Example A: the open loop (spectral abscissa > 0) diverges, stops at the
    # bound and says when
    gain = tmp_path / "zero.toml"
    gain.write_text("F = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n")
    p = riplmi_cli("simulate", "--system", "example-a", "--controller", str(gain), "--t-end", "60", "--json")
    assert p.returncode == 1
    d = json.loads(p.stdout)
    assert d["outcome"] == "diverged" and d["test"] == "bound" and 0 < d["t_diverged"] < 60
    assert d["spectral_abscissa"] > 0 and d["norm_end"] > 1e6


def test_simulate_exit_code_and_text_per_outcome(riplmi_cli, tmp_path):
    # converged: the printed gain without the uncertainty (B B+ f(0) = f(0) cancels)
    p = riplmi_cli("simulate", "--system", "example-a", "--controller", "paper", "--no-uncertainty")
    assert p.returncode == 0, p.stderr
    assert ": converged (decay: envelope shrank" in p.stdout
    # bounded: the printed gain with the paper's uncertainty, on a ball it never leaves
    p = riplmi_cli("simulate", "--system", "example-a", "--controller", "paper")
    assert p.returncode == 1, p.stderr
    assert ": bounded (level: ultimate bound" in p.stdout and ", ultimate bound 0.1" in p.stdout
    # diverged by growth, below the divergence bound: our di gain for x1 uncertainty at 10x
    f = tmp_path / "di.json"
    f.write_text(riplmi_cli("synth", "--system", "example-a", "--json").stdout)
    p = riplmi_cli("simulate", "--system", "example-a", "--uncertainty-scale", "10", "--controller", str(f),
                   "--x0=-5,8,4", "--json")
    assert p.returncode == 1, p.stderr
    d = json.loads(p.stdout)
    assert d["outcome"] == "diverged" and d["test"] == "growth" and d["t_diverged"] is None
    assert d["norm_end"] < d["divergence_bound"] and d["envelope_rate"] > 0
    assert all(r >= 1 / 0.9 for r in d["envelope_ratios"])
    assert max(d["envelope"]) > 1000 and d["max_abs_u"] > 1e5


def test_a_stable_system_from_a_file_converges_at_its_spectral_abscissa(riplmi_cli, tmp_path):
    # x' = -x + 0.5 x(t - 1), u unused: a linear DDE whose envelope decays at the real part of its
    # rightmost root s = -1 + 0.5 e^{-s} (s = -0.3149...), the figure the outcome test reports
    sysf = tmp_path / "lin.toml"
    sysf.write_text('name = "lin"\ntau = 1.0\nA = [[-1.0]]\nA1 = [[0.5]]\nB = [[1.0]]\nC = [[1.0]]\n'
                    'L = [[0.0]]\nf0 = [0.0]\n')
    gain = tmp_path / "zero.toml"
    gain.write_text("F = [[0.0]]\n")
    p = riplmi_cli("simulate", "--system", str(sysf), "--controller", str(gain), "--x0", "1", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["outcome"] == "converged" and d["test"] == "decay" and d["floor"] == 0.0
    assert d["envelope_rate"] == pytest.approx(d["spectral_abscissa"], rel=0.02)
    assert d["spectral_abscissa"] == pytest.approx(-0.3149, abs=1e-3)


def test_rip_chatter_at_the_coulomb_term_is_the_step_size_floor():
    # the fixed step chatters across sgn(x4) = 0 and the state stops decaying at about 1e-4; the
    # floor dt * 2 * 0.43 covers it, and scales with dt
    rp, rl = systems.get("rip-paper"), systems.get("rip-linearized")
    g = controller.resolve("di", rp, synthesis_system=rl)
    for dt in (1e-3, 2e-3):
        m = simulate(rp, g, [0.1, 0, 0, 0], dt=dt, t_end=60.0, record_every=10).metrics
        assert m["outcome"] == "converged" and m["test"] == "floor", m["evidence"]
        assert m["floor"] == pytest.approx(dt * 0.86)
        assert 0 < m["envelope"][-1] <= m["floor"]
        # it is a floor, not a decay: the envelope holds level
        assert m["envelope_ratios"][-1] > 0.9


def test_gain_file_from_synth_json(riplmi_cli, tmp_path):
    p = riplmi_cli("synth", "--system", "rip-linearized", "--json")
    f = tmp_path / "gain.json"
    f.write_text(p.stdout)
    p = riplmi_cli("simulate", "--system", "rip-paper", "--controller", str(f), "--x0", "0.1,0,0,0", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["outcome"] == "converged"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--dt", "0.3"], "dt: must divide tau"),
        (["--dt", "0"], "--dt: must be > 0"),
        (["--t-end", "-1"], "--t-end: must be >= 0"),
        (["--x0", "1,2"], "--x0: expected 3 values"),
        (["--x0", "1,nan,2"], "--x0: must be finite"),
        (["--controller", "lqr"], "unknown controller 'lqr'"),
        (["--save", "/nonexistent/dir/run.rrd"], "does not exist"),
        (["--plot", "/nonexistent/dir/run.png"], "does not exist"),
    ],
)
def test_simulate_bad_input(riplmi_cli, args, needle):
    p = riplmi_cli("simulate", "--system", "example-a", *args)
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) <= 2  # argparse adds its usage line


def test_no_controller_is_a_negative_result(riplmi_cli):
    p = riplmi_cli("simulate", "--system", "example-a", "--uncertainty-scale", "10", "--controller", "di")
    assert p.returncode == 1 and "infeasible" in p.stderr


def test_recording_verifies_and_reads_back(riplmi_cli, rerun_exe, tmp_path):
    rrd, png = tmp_path / "run.rrd", tmp_path / "run.png"
    p = riplmi_cli("simulate", "--system", "example-a", "--controller", "di", "--t-end", "4", "--dt", "0.01",
                   "--save", str(rrd), "--plot", str(png))
    assert p.returncode in (0, 1), p.stderr
    assert png.stat().st_size > 10_000
    v = subprocess.run([rerun_exe, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert v.returncode == 0, v.stderr
    # read the series back and compare with the run's own arrays
    pytest.importorskip("datafusion")
    from rerun.experimental import RrdReader

    s = systems.get("example-a")
    tr = simulate(s, controller.resolve("di", s), [10, 4, -6], dt=0.01, t_end=4.0)
    store = RrdReader(str(rrd)).stream().collect()
    for path, values in (("/state/x2", tr.states[:, 1]), ("/control/u3", tr.inputs[:, 2]), ("/lyapunov/V", tr.lyapunov)):
        t = store.reader(index="sim_time", contents=path).to_arrow_table()
        got = np.array([v[0] for v in t.column(f"{path}:Scalars:scalars").to_pylist()])
        ns = t.column("sim_time").cast("int64").to_numpy()
        np.testing.assert_array_equal(ns, np.round(tr.time * 1e9).astype(np.int64))
        np.testing.assert_array_equal(got, values)


def test_reproduce_report(riplmi_cli, tmp_path):
    out = tmp_path / "rep"
    p = riplmi_cli("reproduce", "--out", str(out))
    assert p.returncode == 0, p.stderr
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    runs = {(r["scenario"], r["controller"]): r for r in rep["runs"]}
    # the printed RIP gain: unstable linearisation, no convergence, against the paper's figures
    b = runs[("b2", "paper")]["metrics"]
    assert b["spectral_abscissa"] > 0 and b["outcome"] != "converged"
    assert b["max_norm_tail"] > 100 * 0.1  # the pendulum fell: far from upright
    # our gain, designed on rip-linearized, balances the printed plant from a small tilt
    assert runs[("b2", "di")]["metrics"]["outcome"] == "converged"
    # Example A with the printed gain and the uncertainty settles on a ball; at 10x our x1 design grows
    a1 = runs[("a1", "paper")]["metrics"]
    assert a1["outcome"] == "bounded" and 0 < a1["ultimate_bound"] < 1
    assert runs[("a2", "di")]["metrics"]["outcome"] == "diverged"
    assert "| **bounded** | level |" in md and "| **converged** |" in md and "| **diverged** |" in md
    # at 10x uncertainty no certificate exists; the x1 design is tried instead and reported
    assert any(s["status"] == "infeasible" for s in runs[("a2", "di")]["synthesis"])
    checks = {(c["example"], c["check"]): c for c in rep["consistency_checks"]}
    assert not checks[("B", "P symmetric")]["holds"]
    assert not checks[("B", "H positive definite")]["holds"]
    assert checks[("B", "P1 = P H P with P(2,3) = P(3,2) = 0.1968")]["holds"]
    assert not checks[("B", "P1 = P H P with P(2,3) = P(3,2) = 1.1968")]["holds"]
    assert not checks[("A", "P1 = P H P")]["holds"]
    for r in rep["runs"]:
        if r.get("simulated"):
            assert (out / r["recording"]).exists()
    for figs in rep["figures"].values():
        for f in figs:
            assert (out / f).stat().st_size > 10_000
            assert f in md
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".riplmi-partial-")]
    # the report stands alone: it cites the repository's docs, names the versions, has V(t) figures
    assert "docs/paper.md" in md and "ERRATA" not in md and "shared/paper" not in md
    assert f"MuJoCo {rep['versions']['mujoco']}" in md and f"Rerun {rep['versions']['rerun']}" in md
    assert "a1_lyapunov.png" in rep["figures"]["a1"]
