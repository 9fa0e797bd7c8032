"""The analysis LMI from Python: certified loop-delay margins of any gain, the ultimate bound of the
friction and the play, and their agreement with MuJoCo (docs/loop-analysis.md)."""

import json
import math

import numpy as np
import pytest

import riplmi
from riplmi import RiplmiError, _native
from riplmi.design import envelope
from riplmi.loop import engine
from riplmi.suite import margins
from riplmi.rig import scenarios


@pytest.fixture(scope="module")
def S():
    return scenarios.load()


def _gain(sc):
    return engine.resolve_gain(sc, sc.tau)


def test_analysis_certifies_at_least_what_the_dd_loop_design_certified(S):
    # the design's certificate (P3 = δ P2) is one point of the analysis LMI of its own gain
    # without jitter; the scenario's 50 us of it (an uncertainty in the analysis, a delay in the
    # design) leave room
    sc = S["balance-dd-loop"]
    F, _, info, _ = _gain(sc)
    a = margins.certified_gain(F, sc)
    assert info["loop_delay"] is not None
    assert a["loop"] >= info["loop_delay"] - 1e-4  # the search's resolution
    # and the certified loop is stable by the spectrum at the certified delay
    assert _native.loop_abscissa(engine.design_of(sc), F, a["loop"]) < 0


def test_certified_actuation_margin_holds_on_the_ideal_plant(S):
    # a certificate promises stability for every loop delay up to h: MuJoCo's ideal plant must
    # still pass at every actuation delay it can run (whole control periods) up to the certified
    # one. (The order-1 certificate of this loop reaches 46.7 ms between the grid's 46 ms, which
    # passes, and 48 ms, which the run cannot take below and which fails on the current's RMS
    # load alone, 1.006 > 1, balanced: it falls between 54 and 60 ms.)
    sc = S["ideal"].with_(controller="dd", duration=6.0)
    F, *_ = _gain(sc)
    a = margins.certified_gain(F, sc)
    assert a["actuation"] is not None and a["actuation"] > 0
    meas = margins.measured(sc, h_max=0.2)
    T = 1.0 / sc.control_rate
    runnable = math.floor(a["actuation"] / T + 1e-9) * T
    assert meas["margin"] is not None and runnable <= meas["margin"] + 1e-12, (a, meas)


def test_di_gain_is_reported_uncertified_for_the_sampled_loop(S):
    sc = S["balance"]
    F, *_ = _gain(sc)
    a = margins.certified_gain(F, sc)
    # whatever the figure, a certified h below the loop's own bound must say so
    if a["loop"] is not None and a["loop"] < a["own_loop"]:
        assert a["actuation"] < 0 and "not certified" in a["note"]


def test_ultimate_bound_is_not_below_the_measured_limit_cycle(S):
    sc = S["balance-dd"]
    F, *_ = _gain(sc)
    u = margins.ultimate_bound(F, sc)
    assert u["bound"] is not None and u["play"] > 0 and u["friction"] > 0
    lc = margins.limit_cycle(sc, duration=6.0)
    assert lc["amplitude"] <= u["bound"]
    # more play, a larger bound
    u2 = margins.ultimate_bound(F, sc.with_(variant={**sc.variant, "play": 10 * u["play"]}))
    assert u2["bound"] is None or u2["bound"] > u["bound"]


def test_no_disturbance_no_bound(S):
    sc = S["ideal"].with_(controller="dd")
    F, *_ = _gain(sc)
    assert margins.ultimate_bound(F, sc)["bound"] is None


@pytest.mark.parametrize("kwargs, field", [
    (dict(system="x", F=np.zeros((1, 4))), "system"),
    (dict(F="x"), "F"),
    (dict(F=np.zeros((1, 3))), "F"),
    (dict(F=np.full((1, 4), np.nan)), "F"),
    (dict(upper="long"), "upper"),
    (dict(relative_margin=2.0), "relative_margin"),
    (dict(filtered=5), "filtered"),
    (dict(filtered=([0, 2], "fast", 0.002, 0.0, 0.0, 0.001)), "filtered.bandwidth_hz"),
    (dict(filtered=([0, 2], 50.0, 0.0, 0.0, 0.0, 0.001)), "period"),
    (dict(filtered=([3], 50.0, 0.002, 0.0, 0.0, 0.001)), "positions"),
])
def test_loop_margin_bad_input_names_the_field(kwargs, field):
    sys_ = _native.System.builtin("rip-linearized")
    args = dict(system=sys_, F=np.zeros((1, 4)))
    args.update(kwargs)
    with pytest.raises(RiplmiError, match=field):
        _native.loop_margin(args.pop("system"), args.pop("F"), **args)


@pytest.mark.parametrize("kwargs, field", [
    (dict(h="x"), "h"),
    (dict(h=-1.0), "h"),
    (dict(disturbances=3), "disturbances"),
    (dict(disturbances=[(np.ones((4, 1)), "big")]), "disturbances\\[0\\].bound"),
    (dict(disturbances=[(np.ones((3, 1)), 1.0)]), "disturbances\\[0\\].B"),
    (dict(disturbances=[(np.ones((4, 1)), 0.0)]), "disturbances"),
    (dict(index=9), "index"),
    (dict(index="a"), "index"),
    (dict(alphas=[]), "alphas"),
    (dict(alphas=[-1.0]), "alphas"),
])
def test_ultimate_bound_bad_input_names_the_field(kwargs, field):
    sys_ = _native.System.builtin("rip-linearized")
    args = dict(h=0.01, disturbances=[(np.ones((4, 1)), 1.0)])
    args.update(kwargs)
    with pytest.raises(RiplmiError, match=field):
        _native.loop_ultimate_bound(sys_, np.zeros((1, 4)), args.pop("h"), args.pop("disturbances"), **args)


def test_margin_json_is_deterministic():
    sys_ = _native.System.builtin("rip-linearized")
    r = _native.synthesize(sys_, "dd")
    a = _native.loop_margin(sys_, r.F, resolution=1e-3)
    assert a == _native.loop_margin(sys_, r.F, resolution=1e-3)
    m = json.loads(a)
    assert m["margin"] > 0
    # the certified loop is stable at constant delays 0, h/2, h by the spectrum (checked independently)
    assert len(m["abscissa"]) == 3 and all(x < 0 for x in m["abscissa"])


def test_the_state_loop_margin_reads_the_jitter_as_the_rollout_does():
    """The angles read up to j late with the rates exact: no jitter is the plain loop, and a
    larger jitter is a larger uncertainty on the law's term (radius j/2 about the angles j/2
    late): 5 ms of it certifies less than 1 ms."""
    sys_ = _native.System.builtin("rip-linearized")
    F = _native.synthesize(sys_, "dd").F
    at = lambda j: json.loads(_native.loop_margin(sys_, F, jitter=([0, 2], j), resolution=1e-3))["margin"]  # noqa: E731
    plain = json.loads(_native.loop_margin(sys_, F, resolution=1e-3))["margin"]
    assert at(0.0) == plain
    small, large = at(1e-3), at(5e-3)
    assert large < small, (plain, small, large)
    with pytest.raises(RiplmiError, match=r"^jitter\.positions"):
        _native.loop_margin(sys_, F, jitter=([3], 1e-3))
    with pytest.raises(RiplmiError, match=r"^jitter: .*filtered and observer carry their own"):
        _native.loop_margin(sys_, F, jitter=([0, 2], 1e-3), filtered=([0, 2], 20.0, 0.002, 0.0, 0.0, 0.001))


def test_margin_cli_reports_the_certified_margin_and_exit_codes(riplmi_cli):
    p = riplmi_cli("margin", "--system", "rip-linearized", "--controller", "dd", "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    # certified below the spectral edge of the same loop (the spectrum is exact for constant delays)
    assert 0 < r["certified"] < r["spectral"]
    assert r == json.loads(riplmi_cli("margin", "--system", "rip-linearized", "--controller", "dd", "--json").stdout)
    # the printed gain of the paper's RIP leaves even the linearisation unstable: nothing certified
    assert riplmi_cli("margin", "--system", "rip-paper", "--controller", "paper").returncode == 1
    for bad in (["--controller", "nope"], ["--positions", "3", "--filtered", "10"], ["--filtered", "-1"], ["--period", "0"]):
        p = riplmi_cli("margin", *bad)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, (bad, p.stderr)


def test_pivot_friction_enlarges_the_ultimate_bound(S):
    # every bounded torque the plant has enters the bound: the pendulum's pivot friction too
    sc = S["balance-dd"]
    F, *_ = _gain(sc)
    base = margins.ultimate_bound(F, sc)
    more = margins.ultimate_bound(F, sc.with_(variant={**sc.variant, "pendulum_coulomb": 0.002}))
    assert more["pivot_friction"] == 0.002 and more["bound"] > base["bound"]


def test_run_says_what_the_certificate_covers_of_its_loop(riplmi_cli, S):
    # the line agrees with the analysis: di's certified h is below the loop's own bound, dd's above
    for name in ("balance", "balance-dd"):
        sc = S[name]
        F, *_ = _gain(sc)
        c = margins.certified_gain(F, sc)
        p = riplmi_cli("run", "--scenario", name, "--duration", "1")
        line = [ln for ln in p.stdout.splitlines() if "certificate of the loop" in ln]
        assert len(line) == 1, p.stdout
        own = scenarios.loop_delay_bound(sc, jitter=True)
        covered = c["loop"] is not None and c["loop"] >= own
        state, _, kalman = line[0].partition("; through its observer: ")
        fixed, _, start = state.partition("; from its start ")
        assert ("NOT covered" not in fixed) == covered
        # from the start: the envelope at the run's own loop delay
        env = envelope.certified_at(engine.design_of(sc), F, list(sc.x0), own, jitter=([0, 2], sc.jitter))
        assert start.endswith("covered") and (start.endswith("NOT covered") == (env is None)), line[0]
        # the run's own loop through its Kalman filter: the one solve of margins.kalman_covers, and
        # where that has none, the envelope from the start
        if margins.kalman_covers(F, sc)["certified"]:
            assert kalman == "covered", line[0]
        else:
            ke = margins.kalman_envelope(F, sc, box=env["region"])
            assert kalman == (f"from its start covered ({envelope.sector_text(ke['sector'])})" if ke["covered"]
                              else "NOT covered, from its start neither"), line[0]



def test_the_api_computes_the_certificate_the_cli_prints(riplmi_cli):
    # riplmi.run with margins.run_certificate (the API of bench run's baseline) gives the same
    # certificate as riplmi run, field for field; it refuses what is not a run's result
    j = json.loads(riplmi_cli("run", "--duration", "0.5", "--json").stdout)
    r = riplmi.run("balance", duration=0.5, on_result=margins.run_certificate)
    assert r.certificate == j["certificate"] and r.certificate["text"].startswith("certificate of the loop")
    with pytest.raises(RiplmiError, match="^result: must be a run's result"):
        margins.run_certificate({"F": [1, 2, 3, 4]})

@pytest.mark.slow
def test_kalman_loop_certificate_holds_in_mujoco_without_play_and_friction(S):
    # dd's loop through its Kalman filter, at the scenario's own 50 us jitter, is certified with
    # some actuation delay on top of its own loop; at that delay (down to a whole control period)
    # MuJoCo must pass with the same encoders, filter, latency and jitter once the play and the
    # friction, which the certificate leaves out, are removed
    sc = S["balance-dd"]
    F, *_ = _gain(sc)
    k = margins.certified_gain(F, sc, estimator="kalman")
    assert k["actuation"] is not None and k["actuation"] >= 1.0 / sc.control_rate, k
    assert margins.kalman_covers(F, sc)["certified"]
    T = 1.0 / sc.control_rate
    d = int(k["actuation"] / T + 1e-9) * T
    sck = sc.with_(variant={**sc.variant, "play": 0.0, "coulomb": 0.0}, actuation_delay=d, duration=6.0)
    r = riplmi.run(sck)
    assert r.passed, (d, r.reason)


def test_kalman_loop_bad_input_names_the_field():
    sys_ = _native.System.builtin("rip-linearized")
    C = np.zeros((2, 4))
    C[0, 0] = C[1, 2] = 1.0
    ob = [np.eye(4), np.zeros((4, 1)), np.zeros((4, 4)), C, 0.1 * C.T, 0, 0.002, 0.0, 0.0, 0.001, 0.0]
    for i, bad, field in [(4, np.zeros((4, 3)), "K"), (0, np.eye(3), "Phi"), (6, -1.0, "period"), (5, -1, "observer.delay"),
                          (4, 1.5 * C.T, "K"), (10, 0.002, "actuation")]:
        args = list(ob)
        args[i] = bad
        with pytest.raises(RiplmiError, match=field):
            _native.loop_certified(sys_, np.zeros((1, 4)), observer=tuple(args))
    with pytest.raises(RiplmiError, match="observer"):
        _native.loop_margin(sys_, np.zeros((1, 4)), observer=tuple(ob), filtered=([0, 2], 20.0, 0.002, 0.0, 0.0, 0.001))


def test_margin_cli_reports_a_scenarios_own_loop(riplmi_cli, S):
    # ideal sensors: the state-feedback certificate is the whole story
    p = riplmi_cli("margin", "--scenario", "ideal", "--json")
    r = json.loads(p.stdout)
    sc = S["ideal"]
    F, *_ = _gain(sc)
    c = margins.certified_gain(F, sc)
    assert r["state"]["certified"] == c["loop"] and "through_estimator" not in r
    assert p.returncode == (0 if c["loop"] >= scenarios.loop_delay_bound(sc, jitter=True) else 1)
    # through the 50 Hz filtered derivative of di's loop: the analysis finds none, the exit says so
    p = riplmi_cli("margin", "--scenario", "filtered-derivative", "--json")
    r = json.loads(p.stdout)
    assert p.returncode == 1 and r["through_estimator"]["covered"] is False, p.stdout
    assert r["through_estimator"]["certified_actuation"] is None
    p = riplmi_cli("margin", "--scenario", "nope")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "scenario" in p.stderr


def test_loop_certified_through_the_observer_widens_the_extra_delay_not_shifts_it():
    """Review 13: ``loop_certified(observer=..., h=h)`` (and each probe of ``loop_margin``) is the
    loop with the actuation delay anything in ``[d_a, d_a + h]``: the fed input's delay interval
    widened to ``[d_a, d_a + h + T]``; a first version shifted it to ``[d_a + h, d_a + h + T]``,
    which is exactly the loop of a fixed actuation delay ``d_a + h`` (the same LMI: the law's
    interval is ``[0, output + h + T]`` in both readings), certifying that one delay only.

    The loop: ``ẋ = −m x + u`` (m = 20/s), the observer its exact zero-order-hold model with
    ``K = 0`` (it trusts the model), ``u = −g x̂`` (g = 10), T = 5 ms, no jitter, no latency. The
    estimate's own recursion is ``x̂ₖ = Φ x̂ₖ₋₁ − Γ g x̂ₖ₋₁₋ₐ`` (``a`` the fed input's delay in
    periods) and the plant a stable cascade behind it, so the law's interval costs nothing. With
    ``Φ + Γ g < 1`` the recursion contracts for every delay sequence: the loop is stable whatever
    the delay, and what separates the two readings is what the certificate must cover. Shifted,
    the fed input's delay is a constant ``h`` (covered delay-independently, ``g < m``) plus a hold
    of width ``T``: certified at any ``h``. Widened, it is a fast-varying delay over
    ``[0, h + T]``, whose Jensen / reciprocally convex bound costs ``(h + T)² R``: its
    certificates stop at a fixed width. Measured (AMD EPYC, Clarabel): at h = 0.5 s the fixed
    delay is certified up to relative_margin 0.05 (50 times the default; 0.01 still at 2 s); the
    widened margin is 0.191 s at relative margin 0 (0.188 s at 1e-3), so 0.5 s is 2.6 times past
    its last certificate and 0.05 s, certified, 3.8 times below it. Neither side is near an edge.

    (A loop stable only on a window of delays cannot serve: the law's interval starts at 0 in
    both readings, and a certificate of the fed input on ``[h, h + T]`` is one on
    ``[h', h' + T]`` for every ``h' < h`` (lowering it only shrinks the chained segment's ``h²R`` in Ψ), so
    neither certifies a loop that a shorter delay destabilises.)"""
    m, g, T = 20.0, 10.0, 0.005
    Phi, Gam = np.exp(-m * T), (1.0 - np.exp(-m * T)) / m
    # |x̂ₖ| ≤ (Φ + Γg) max of the earlier |x̂|: a contraction for any delays (0.952 per period)
    assert Phi + Gam * g < 1.0 - 1e-3
    sys_ = _native.System.from_matrices(A=[[-m]], A1=[[0.0]], B=[[1.0]], C=[[1.0]], L=[[0.0]], tau=0.0)
    F = np.array([[-g]])

    def obs(output, actuation):
        return ([[Phi]], [[Gam]], [[0.0]], [[1.0]], [[0.0]], 0, T, 0.0, 0.0, output, actuation)

    h = 100 * T
    # what the shift certified at h (the same LMI), with ten times the default margin
    fixed = json.loads(_native.loop_certified(sys_, F, observer=obs(h, h), relative_margin=0.01))
    assert fixed["certified"], fixed
    # widened: refused even with no stated margin, certified at a tenth of the width
    widened = json.loads(_native.loop_certified(sys_, F, observer=obs(0.0, 0.0), h=h, relative_margin=0.0))
    assert not widened["certified"], widened
    short = json.loads(_native.loop_certified(sys_, F, observer=obs(0.0, 0.0), h=h / 10, relative_margin=0.01))
    assert short["certified"], short
    # the margin search probes the widened loop too (a shifted one would reach its upper end)
    r = json.loads(_native.loop_margin(sys_, F, observer=obs(0.0, 0.0), upper=h, resolution=T))
    assert r["margin"] is not None and h / 10 <= r["margin"] < h and not r["reached_upper"], r


def test_loop_margin_through_the_observer_converges_at_every_whole_period_delay():
    """A margin through the Kalman filter covers every extra actuation delay up to it, so the
    sampled loop (the observer fed the input sent) converges at every whole-period delay up to
    the margin. Measured: margin 38.75 ms (7.75 periods); the discrete loop's spectral radius is
    0.9946 at every delay up to 19 periods (past 1 from 25), so neither check is near an edge."""
    A = np.array([[0.0, 1.0], [23.75, 0.07]])
    B = np.array([[0.0], [1.35]])
    C = np.array([[1.0, 0.0]])
    F = np.array([[-39.51377777777778, -7.8693333333333335]])
    T, lat, j = 0.005, 0.0049, 1e-4
    Phi = np.array([[1.0002969243299225, 0.00500136999504847], [0.11878253738240126, 1.0006470202295759]])
    Gam = np.array([[1.6877804016647867e-05], [6.7518494933154396e-03]])
    K = np.array([[0.8692139014996543], [1.0071565107034426]])
    sys_ = _native.System.from_matrices(A=A, A1=np.zeros((2, 2)), B=B, C=C, L=np.zeros((2, 2)), tau=0.0)
    obs = (Phi, Gam, np.zeros((2, 2)), C, K, 0, T, j, 0.0, lat, 0.0)
    m = json.loads(_native.loop_margin(sys_, F, observer=obs, upper=0.1, resolution=T / 4))["margin"]
    assert m is not None and m >= T

    # the sampled loop at a whole periods of actuation delay (latency ``lat`` < T), no jitter:
    # state [x_k, x̂_{k-1}, c_{k-1}, ..., c_{k-1-a}]
    def radius(a):
        from scipy.linalg import expm
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2:] = A, B
        Phit = expm(M * T)[:2, :2]
        G0 = expm(M * (T - lat))[:2, 2:]
        G1 = expm(M * (T - lat))[:2, :2] @ expm(M * lat)[:2, 2:]
        E = np.eye(2) - K @ C

        def step(v):
            x, xh, cb = v[:2], v[2:4], v[4:]
            xn_h = E @ (Phi @ xh + Gam[:, 0] * cb[a]) + K[:, 0] * (C @ x)[0]
            c = float((F @ xn_h)[0])
            s = c if a == 0 else cb[a - 1]
            xn = Phit @ x + G0[:, 0] * s + G1[:, 0] * cb[a]
            return np.concatenate([xn, xn_h, [c], cb[:a]])

        Z = np.column_stack([step(e) for e in np.eye(4 + a + 1)])
        return max(abs(np.linalg.eigvals(Z)))

    for a in range(int(m / T + 1e-9) + 1):
        assert radius(a) < 1.0, (a, m)


def test_a_limit_cycle_run_that_falls_has_no_amplitude(S):
    # the amplitude over the second half of a run that fell would be of a truncated window: none
    lc = margins.limit_cycle(S["paper-gain"], duration=1.0)
    assert lc["amplitude"] is None and not lc["passed"]
    assert lc["note"].startswith("limit cycle: n/a (the run stopped early: the pendulum fell")
    ok = margins.limit_cycle(S["balance"], duration=1.0)
    assert ok["amplitude"] > 0 and "note" not in ok
