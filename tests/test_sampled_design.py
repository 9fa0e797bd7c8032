"""dd-loop in the sampled class (docs/dd-loop.md, "The sampled class"): a certified gain is stable
in the exact lifted loop at the latency it is certified for, the class certifies a longer loop than
the fast-varying one on the pendulum, and the command line says which class it designed for."""

import numpy as np
import pytest
import scipy.linalg as sl

from riplmi._native import RiplmiError
from riplmi.design import systems
from riplmi.design.synthesis import max_loop_delay, synthesize


def lifted_radius(A, B, F, T, eta):
    """The spectral radius of the exact loop of ``x' = A x + B u``, ``u = F x(t_k)`` held on
    ``[t_k + η, t_{k+1} + η)``, periodic ``T``: with ``η = m T + r``, over one period
    ``x_{k+1} = e^{AT} x_k + Γ₁ F x_{k−m−1} + Γ₂ F x_{k−m}`` (``Γ₁`` the input's first ``r`` s)."""
    n, mi = A.shape[0], B.shape[1]
    m = int(np.floor(eta / T + 1e-12))
    r = eta - m * T
    M = np.zeros((n + mi, n + mi))
    M[:n, :n], M[:n, n:] = A, B

    def gamma(a, b):  # ∫_a^b e^{As} ds B
        return sl.expm(M * b)[:n, n:] - sl.expm(M * a)[:n, n:]

    k = m + 2
    L = np.zeros((n * k, n * k))
    L[:n, :n] = sl.expm(A * T)
    L[:n, n * (m + 1):] += gamma(T - r, T) @ F
    L[:n, n * m:n * (m + 1)] += gamma(0.0, T - r) @ F
    for i in range(1, k):
        L[n * i:n * (i + 1), n * (i - 1):n * i] = np.eye(n)
    return max(abs(np.linalg.eigvals(L)))


def _plant(A, B):
    A, B = np.array(A, float), np.array(B, float)
    n = A.shape[0]
    return systems.from_matrices(name="plant", A=A, B=B, A1=np.zeros((n, n)), C=np.eye(n), L=np.zeros((n, n)), tau=0.0)


@pytest.mark.parametrize("period", [0.05, 0.3])
def test_a_sampled_certificate_holds_in_the_exact_lifted_loop(period):
    # x' = x + u: the certified gain at the certified latency is stable in the exact sampled loop
    # (the transition over one period), and the exact latency limit of that gain is above it
    A, B = np.array([[1.0]]), np.array([[1.0]])
    r = max_loop_delay(_plant(A, B), upper=2.0, resolution=1e-3, period=period)
    assert r.feasible and r.sampling == {"period": period, "jitter": 0.0}
    eta = r.loop_delay - period
    assert eta > 0.3
    assert lifted_radius(A, B, r.F, period, eta) < 1.0
    assert "sampled" in r.delay_class and f"{period:g} s apart" in r.delay_class


def test_the_pendulum_is_certified_for_a_longer_loop_in_the_sampled_class():
    # the linearised pendulum without the paper's 2 s term: the design's certified latency is
    # below the exact one of its gain, and above what the fast-varying class certifies
    s = systems.get("rip-linearized")
    A, B = np.array(s.A), np.array(s.B)
    p = _plant(A, B)
    T = 0.002
    fast = max_loop_delay(p, upper=0.2, resolution=2e-4)
    samp = max_loop_delay(p, upper=0.2, resolution=2e-4, period=T)
    assert fast.feasible and samp.feasible
    assert samp.loop_delay > fast.loop_delay, (samp.loop_delay, fast.loop_delay)
    eta = samp.loop_delay - T
    assert lifted_radius(A, B, samp.F, T, eta) < 1.0
    assert fast.sampling is None and fast.delay_class.startswith("fast-varying")


def test_bad_sampling_is_a_value_error_naming_the_field():
    p = _plant([[1.0]], [[1.0]])
    for kw, field in [(dict(period=0.0), "period"), (dict(period=0.1, jitter=-1.0), "jitter"),
                      (dict(period=0.1, jitter=float("nan")), "jitter"), (dict(period=0.2), "loop_delay")]:
        with pytest.raises(ValueError, match=rf"^{field}: "):
            synthesize(p, "dd-loop", loop_delay=0.1, **kw)
    with pytest.raises(RiplmiError, match=r"^jitter: .*give the period too"):
        synthesize(p, "dd-loop", loop_delay=0.1, jitter=0.01)
    with pytest.raises(RiplmiError, match=r"^period: only dd-loop"):
        synthesize(p, "dd", period=0.1)


def test_synth_cli_sampled_class(riplmi_cli, synth_json):
    args = ["--system", "rip-linearized", "--method", "dd-loop", "--loop-delay", "0.02", "--period", "0.002", "--jitter", "5e-5"]
    rc, d = synth_json(*args)
    assert rc == 0 and d["status"] == "feasible" and d["sampling"] == {"period": 0.002, "jitter": 5e-5}
    p = riplmi_cli("synth", *args)
    assert p.returncode == 0
    assert "class    sampled: samples at most 0.002 s apart, jitter 5e-05 s" in p.stdout
    # the search's figure is a latency with a certificate of its own, not a margin below it
    p = riplmi_cli("synth", "--system", "rip-linearized", "--method", "dd-loop", "--loop-delay", "max",
                   "--period", "0.002", "--jitter", "5e-5")
    assert p.returncode == 0
    assert "search   the largest latency with a certificate of its own: " in p.stdout and "margin" not in p.stdout.split("search")[1].split("\n")[0]
    for bad, needle in [(["--method", "di", "--period", "0.002"], "--period: only --method dd-loop"),
                        (["--method", "dd-loop", "--loop-delay", "0.01", "--jitter", "1e-4"], "--jitter: "),
                        (["--method", "dd-loop", "--loop-delay", "0.001", "--period", "0.002"], "loop_delay: the sampled class needs"),
                        (["--method", "dd-loop", "--loop-delay", "0.01", "--period", "-1"], "--period")]:
        p = riplmi_cli("synth", "--system", "rip-linearized", *bad)
        assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, (bad, p.stderr)


def test_the_library_lifted_loop_agrees_with_scipys():
    # riplmi.design.lifted (the native exponential) against the SciPy one above, on random loops
    from riplmi.design import lifted

    rng = np.random.default_rng(7)
    for _ in range(20):
        n, m = int(rng.integers(1, 4)), int(rng.integers(1, 3))
        A, B, F = rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(m, n))
        T = float(rng.uniform(0.01, 0.5))
        eta = float(rng.uniform(0.0, 3.0)) * T
        a, b = lifted.radius(A, B, F, T, eta), lifted_radius(A, B, F, T, eta)
        assert abs(a - b) <= 1e-9 * max(1.0, b), (a, b)


def test_the_latency_limit_is_where_the_lifted_loop_stops_being_stable():
    from riplmi.design import lifted

    A, B, F = np.array([[1.0]]), np.array([[1.0]]), np.array([[-1.2]])
    lim = lifted.latency_limit(A, B, F, 0.1, upper=2.0, resolution=1e-6)
    assert 0.3 < lim < 1.0
    assert lifted_radius(A, B, F, 0.1, lim - 2e-6) < 1.0 <= lifted_radius(A, B, F, 0.1, lim)
    # a gain that does not stabilise at all, and one stable on the whole scan
    assert lifted.latency_limit(A, B, np.array([[0.5]]), 0.1, upper=1.0) == 0.0
    assert lifted.latency_limit(-A, B, np.array([[0.0]]), 0.1, upper=1.0) is None


def test_lifted_bad_input_names_the_field():
    from riplmi.design import lifted

    A, B, F = np.eye(2), np.ones((2, 1)), np.ones((1, 2))
    for args, field in [((A, B, F, 0.0, 0.1), "period"), ((A, B, F, 0.1, -1.0), "latency"),
                        ((A, B, np.ones((2, 2)), 0.1, 0.1), "F"), ((A, np.ones((3, 1)), F, 0.1, 0.1), "B"),
                        ((np.ones((2, 3)), B, F, 0.1, 0.1), "A"), ((A, B, F, 0.001, 1.0), "latency")]:
        with pytest.raises(ValueError, match=rf"^{field}: "):
            lifted.radius(*args)


def test_a_given_gain_is_certified_in_the_sampled_class_below_its_exact_latency():
    # x' = x + u, T = 0.1: the fast-varying design's gain, certified as it is in the sampled
    # class (Y = F X imposed): the result's F is that gain, its certified latency is below the
    # exact limit of the lifted loop and stable there, and no shorter than what the gain's own
    # fast-varying certificate covers (every latency up to h - T)
    from riplmi.design import lifted

    A, B, T = np.array([[1.0]]), np.array([[1.0]]), 0.1
    p = _plant(A, B)
    fast = max_loop_delay(p, upper=2.0, resolution=1e-3)
    given = max_loop_delay(p, upper=2.0, resolution=1e-3, period=T, gain=fast.F)
    assert given.feasible and np.array_equal(given.F, fast.F)
    eta = given.loop_delay - T
    limit = lifted.latency_limit(A, B, fast.F, T, upper=2.0)
    assert eta < limit and lifted.radius(A, B, fast.F, T, eta) < 1.0
    assert eta >= fast.loop_delay - T - 1e-3, (eta, fast.loop_delay)
    with pytest.raises(ValueError, match=r"^gain: "):
        synthesize(p, "dd-loop", loop_delay=0.2, period=T, gain=np.ones((1, 2)))
    with pytest.raises(ValueError, match=r"^gain: "):
        synthesize(p, "di", gain=fast.F)


def test_margin_cli_certifies_a_gain_in_the_sampled_class(riplmi_cli):
    # (--upper 0.01: the search stops there, every latency up to it certified)
    args = ["margin", "--system", "rip-linearized", "--controller", "dd", "--class", "sampled", "--upper", "0.01"]
    p = riplmi_cli(*args, "--json")
    assert p.returncode == 0, p.stderr
    import json

    d = json.loads(p.stdout)
    assert d["delay_class"]["class"] == "sampled" and d["covered"] is True
    assert d["certified_latency"] >= d["latency"] and d["period"] == 0.002 and d["jitter"] == 5e-5
    t = riplmi_cli(*args)
    assert t.returncode == 0
    assert "class: sampled-and-held (T <= 0.002 s, jitter <= 5e-05 s)" in t.stdout and "its latency 1 ms: certified" in t.stdout
    for bad, needle in [(["--class", "constant"], "--class: a gain's loop is certified in the fast-varying or the sampled"),
                        (["--class", "sampled", "--latency", "1e-5"], "--latency: "),
                        (["--class", "sampled", "--filtered", "20"], "--filtered")]:
        q = riplmi_cli("margin", "--system", "rip-linearized", "--controller", "dd", *bad)
        assert q.returncode == 2 and needle in q.stderr and len(q.stderr.strip().splitlines()) == 1, (bad, q.stderr)


@pytest.mark.parametrize("gain", ["abc", [[1.0], [1.0, 2.0]], {"F": 1}, True, [[float("nan")]]])
def test_a_badly_typed_gain_is_one_line_naming_it(gain):
    p = _plant([[1.0]], [[1.0]])
    with pytest.raises(ValueError, match=r"^gain: ") as e:
        synthesize(p, "dd-loop", loop_delay=0.2, period=0.1, gain=gain)
    assert "\n" not in str(e.value)
