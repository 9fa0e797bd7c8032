"""Certificates of given delay systems for a delay class (``riplmi margin --delay-system``, the
API ``riplmi.design.certificates.delay_margin``): exact limits computed here independently
(SciPy's matrix exponential, the scalar's closed form), every certified figure below them, the
class and order named in every output, the cache's read-back verified, bad input refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg

from riplmi import RiplmiError, _native
from riplmi.design import certificates, delay_systems


def _radius(A: np.ndarray, Ad: np.ndarray, T: float) -> float:
    """ρ(Φ(T)) of the sample-and-hold ``ẋ = A x + Ad x(t_k)``, by SciPy (not riplmi's exponential)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:] = A, Ad
    E = scipy.linalg.expm(M * T)
    return float(max(abs(np.linalg.eigvals(E[:n, :n] + E[:n, n:]))))


def _abscissa(A: np.ndarray, Ad: np.ndarray, h: float, N: int = 40) -> float:
    """The rightmost real part of ``det(sI − A − Ad e^{−sh}) = 0``, by NumPy alone (Chebyshev
    collocation of the solution operator on ``[−h, 0]``, not riplmi's spectrum): the exact
    constant-delay verdict the certificates are checked against."""
    n = A.shape[0]
    if h == 0:
        return float(max(np.linalg.eigvals(A + Ad).real))
    k = np.arange(N + 1)
    x = np.cos(np.pi * k / N)
    c = np.where((k == 0) | (k == N), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    D *= 2 / h  # nodes θ_j = (h/2)(x_j − 1): θ_0 = 0, θ_N = −h
    M = np.kron(D, np.eye(n))
    M[:n, :] = 0
    M[:n, :n] = A
    M[:n, N * n:] = Ad
    return float(max(np.linalg.eigvals(M).real))


def _abscissa_multi(A: np.ndarray, delayed: list[tuple[np.ndarray, float]], N: int = 40) -> float:
    """The rightmost real part of ``det(sI − A − Σ A_i e^{−s h_i}) = 0``, by NumPy alone: the
    collocation of :func:`_abscissa` on ``[−max h_i, 0]``, each delayed value the barycentric
    interpolant of the nodes (not riplmi's spectrum)."""
    n = A.shape[0]
    tmax = max(h for _, h in delayed)
    if tmax == 0:
        return float(max(np.linalg.eigvals(A + sum(Ad for Ad, _ in delayed)).real))
    k = np.arange(N + 1)
    x = np.cos(np.pi * k / N)
    c = np.where((k == 0) | (k == N), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    D *= 2 / tmax
    M = np.kron(D, np.eye(n))
    M[:n, :] = 0
    M[:n, :n] = A
    w = (-1.0) ** k * np.where((k == 0) | (k == N), 0.5, 1.0)
    for Ad, h in delayed:
        at = 1 - 2 * h / tmax  # θ = −h
        hit = np.isclose(x, at, rtol=0, atol=1e-14)
        ell = hit.astype(float) if hit.any() else (w / (at - x)) / np.sum(w / (at - x))
        M[:n, :] += np.kron(ell[None, :], Ad)
    return float(max(np.linalg.eigvals(M).real))


def _native_delayed(ds) -> list[dict]:
    return [d.native() for d in ds.delayed]


def _first_unstable_period(A, Ad, upper: float) -> float:
    ts = np.linspace(upper / 2000, upper, 2000)
    bad = next(t for t in ts if _radius(A, Ad, t) >= 1)
    lo, hi = bad - upper / 2000, bad
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _radius(A, Ad, mid) < 1 else (lo, mid)
    return lo


def test_sampled_classes_below_the_period_scipy_computes(riplmi_cli):
    ds = delay_systems.get("sampled-2x2")
    exact = _first_unstable_period(ds.A, ds.Ad, ds.upper)
    assert exact == pytest.approx(1.7294, abs=1e-4)
    for cls in ("sampled", "aperiodic"):
        p = riplmi_cli("margin", "--no-cache", "--delay-system", "sampled-2x2", "--class", cls, "--json")
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)
        assert r["class"] == cls and "lifted discrete-time" in r["label"]
        assert r["exact"] == pytest.approx(exact, rel=1e-6)
        assert r["certified"][0] == 0.0 and r["certified"][1] < exact
        if cls == "sampled":
            assert r["certified"][1] >= 0.97 * exact


def test_scalar_constant_delay_below_pi_over_two(riplmi_cli):
    p = riplmi_cli("margin", "--no-cache", "--delay-system", "scalar", "--class", "constant", "--order", "1")
    assert p.returncode == 0, p.stderr
    assert "class: constant, Bessel-Legendre order 1" in p.stdout
    line = next(l for l in p.stdout.splitlines() if "certified:" in l)
    top = float(line.split("[")[1].split(",")[1].split("]")[0])
    assert 1.5 < top < math.pi / 2


def test_delay_system_file_with_B_and_K(tmp_path, riplmi_cli):
    f = tmp_path / "loop.toml"
    f.write_text('description = "a scalar loop"\nA = [[0.0]]\nB = [[1.0]]\nK = [[-1.0]]\nclasses = ["constant"]\nupper = 3.0\n')
    p = riplmi_cli("margin", "--no-cache", "--delay-system", str(f), "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["delay_system"] == "loop" and r["class"] == "constant" and r["order"] == 2
    assert r["exact"][1] == pytest.approx(math.pi / 2, abs=1e-6)
    assert r["certified"][1] < math.pi / 2


def test_no_window_exits_one(tmp_path, riplmi_cli):
    # unstable for every constant delay: nothing certified, exit 1, said so
    f = tmp_path / "unstable.toml"
    f.write_text("A = [[1.0]]\nAd = [[0.5]]\nupper = 2.0\n")
    p = riplmi_cli("margin", "--no-cache", "--delay-system", str(f), "--class", "constant")
    assert p.returncode == 1, p.stderr
    assert "certified: none" in p.stdout and "no constant delay up to 2 s is stable" in p.stdout


def test_cache_hit_is_verified_and_a_tampered_entry_recomputed(store):
    ds = delay_systems.get("scalar")
    cold = certificates.delay_margin(ds, delay_class="constant", order=1, upper=3.0)
    entries = list(store.rglob("*.json"))
    assert len(entries) == 1
    warm = certificates.delay_margin(ds, delay_class="constant", order=1, upper=3.0)
    assert warm == cold
    # a certificate whose matrices no longer prove its window is recomputed, not trusted
    e = json.loads(entries[0].read_text())
    e["value"]["certificate"]["cells"][0]["R"][0][0] = -1.0
    e["value"]["certified"] = [0.0, 1.6]
    entries[0].write_text(json.dumps(e))
    again = certificates.delay_margin(ds, delay_class="constant", order=1, upper=3.0)
    assert again == cold


def test_api_verify_refuses_a_tampered_certificate():
    ds = delay_systems.get("two-state")
    r = json.loads(_native.delay_margin(ds.A, ds.Ad, delay_class="constant", order=1, certificate=True))
    ok = json.loads(_native.delay_verify(ds.A, ds.Ad, r["certificate"], delay_class="constant"))
    assert ok["verified"] and ok["certified"] == r["certified"]
    cert = r["certificate"]
    cert["upper"] = cert["cells"][-1]["upper"] = 6.3  # past the exact 6.1726
    bad = json.loads(_native.delay_verify(ds.A, ds.Ad, cert, delay_class="constant"))
    assert not bad["verified"]
    # the fast-varying class's loop certificate, checked on its loop
    f = json.loads(_native.delay_margin(ds.A, ds.Ad, delay_class="fast-varying", certificate=True))
    assert json.loads(_native.delay_verify(ds.A, ds.Ad, f["certificate"], delay_class="fast-varying"))["verified"]
    f["certificate"]["upper"] = 3.0
    assert not json.loads(_native.delay_verify(ds.A, ds.Ad, f["certificate"], delay_class="fast-varying"))["verified"]


@pytest.mark.parametrize("kwargs, field", [
    ({"delay_class": "often"}, "delay_class"),
    ({"delay_class": "sampled", "order": 2}, "order"),
    ({"order": -1}, "order"),
    ({"upper": math.inf}, "upper"),
    ({"upper": 1.0, "lower": 2.0}, "lower"),
    ({"lower": 0.5}, "lower"),
    ({"resolution": 0.9}, "resolution"),
    ({"delay_class": "rate-bounded", "rate": 0.5, "order": 4}, "order"),
    ({"delay_class": "fast-varying", "order": 4}, "order"),
])
def test_api_bad_input_names_the_field(kwargs, field):
    with pytest.raises(RiplmiError, match=rf"^{field}") as e:
        _native.delay_margin(np.eye(2) * -1, np.zeros((2, 2)), **kwargs)
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize("args, needle", [
    (["--delay-system", "nope"], "delay_system: unknown delay system"),
    (["--delay-system", "scalar", "--class", "sampled", "--order", "1"], "--order"),
    (["--delay-system", "scalar", "--class", "fast-varying", "--order", "4"], "--order: the fast-varying class has orders 0"),
    (["--delay-system", "scalar", "--class", "fast-varying", "--order", "2", "--lower", "0.1"], "--order 2 and --lower"),
    (["--delay-system", "two-state", "--class", "rate-bounded", "--rate", "0.5", "--order", "4"],
     "--order: the rate-bounded class has orders 0 (Jensen), 1 (Wirtinger) and Bessel-Legendre orders up to 3"),
    (["--delay-system", "scalar", "--class", "fast-varying", "--order", "1", "--lower", "0.1"], "--order 1 and --lower"),
    (["--delay-system", "scalar", "--controller", "dd"], "--delay-system and --controller exclude each other"),
    (["--class", "constant"], "--class: a gain's loop is certified in the fast-varying or the sampled class, not constant"),
    (["--order", "1"], "--order: applies to --delay-system only"),
    (["--scenario", "balance", "--class", "constant"], "--class: a gain's loop is certified in the fast-varying or the sampled class"),
    (["--delay-system", "scalar", "--class", "weekly"], "--class"),
])
def test_cli_bad_input_one_line(riplmi_cli, args, needle):
    p = riplmi_cli("margin", *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("text, needle", [
    ("A = [[1.0, 0.0]]\nAd = [[0.0]]\n", "A: must be square"),
    ("A = [[-1.0]]\n", "Ad: give either Ad or both B and K"),
    ("A = [[-1.0]]\nAd = [[0.0]]\nB = [[1.0]]\n", "Ad: give either Ad or both B and K"),
    ("A = [[-1.0]]\nB = [[1.0]]\n", "K: missing"),
    ("A = [[-1.0]]\nAd = [[0.0, 1.0]]\n", "Ad: must be 1 x 1"),
    ("A = [[-1.0]]\nAd = [[0.0]]\nupper = -1\n", "upper: must be"),
    ("A = [[-1.0]]\nAd = [[0.0]]\nclasses = [\"weekly\"]\n", "classes: must be"),
    ("A = [[-1.0]]\nAd = [[0.0]]\ncolour = 1\n", "colour: not a key"),
    ("A = [[-1.0]]\nAd = [[\"x\"]]\n", "Ad: must be a matrix"),
    ("A = [[-1.0]\n", "Unclosed array"),
])
def test_delay_system_file_errors(tmp_path, riplmi_cli, text, needle):
    f = tmp_path / "sys.toml"
    f.write_text(text)
    p = riplmi_cli("margin", "--delay-system", str(f))
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_time_varying_classes_below_the_constant_exact(riplmi_cli):
    # constant delays are members of the fast-varying, interval and rate-bounded classes: no
    # certificate of theirs may pass the constant-delay limit, and the faster class certifies less
    ds = delay_systems.get("two-state")
    runs = {}
    for extra in (["--class", "fast-varying"], ["--class", "fast-varying", "--order", "0"], ["--class", "fast-varying", "--lower", "1.0"],
                  ["--class", "rate-bounded", "--rate", "0.5"]):
        p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-state", *extra, "--json")
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)
        assert r["certified"][1] < r["exact"][1]
        runs[" ".join(extra)] = r
    assert runs["--class fast-varying --lower 1.0"]["certified"][0] == 1.0
    rb = runs["--class rate-bounded --rate 0.5"]
    assert rb["label"].startswith("rate-bounded (dh/dt <= 0.5)") and rb["rate"] == 0.5
    assert rb["certified"][1] >= runs["--class fast-varying --order 0"]["certified"][1]
    # the Wirtinger functional (order 1, the default) certifies more than Jensen's
    w, j = runs["--class fast-varying"], runs["--class fast-varying --order 0"]
    assert w["order"] == 1 and "Wirtinger" in w["label"] and j["order"] == 0 and "Jensen" in j["label"]
    assert w["certified"][1] > j["certified"][1]
    assert ds.nstates == 2


def test_rate_bounded_order_one_is_the_default_and_certifies_at_least_order_zero(riplmi_cli):
    # the Wirtinger-based functional (order 1, the default) against Jensen's (order 0) at each
    # rate: never past the constant-delay limit, never below order 0 (an order-0 certificate is one
    # of order 1) to one step of the searches (the resolution, 1e-4 of the exact top)
    runs = {}
    for mu in ("0.1", "0.5", "0.9"):
        for extra in ([], ["--order", "0"]):
            p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-state", "--class", "rate-bounded", "--rate", mu,
                           *extra, "--json")
            assert p.returncode == 0, p.stderr
            r = json.loads(p.stdout)
            assert r["certified"][0] == 0.0 and r["certified"][1] < r["exact"][1]
            runs[mu, bool(extra)] = r
        one, zero = runs[mu, False], runs[mu, True]
        assert one["order"] == 1 and one["label"] == f"rate-bounded (dh/dt <= {mu}), Wirtinger (order 1) + reciprocally convex"
        assert zero["order"] == 0 and zero["label"] == f"rate-bounded (dh/dt <= {mu}), Jensen + reciprocally convex"
        assert one["certified"][1] >= zero["certified"][1] - 1e-4 * one["exact"][1], mu
    # the slower the delay, the more is certified (a certificate at a rate holds at every slower
    # one, its matrices unchanged), to one step of the searches
    tops = [runs[mu, False]["certified"][1] for mu in ("0.1", "0.5", "0.9")]
    step = 1e-4 * runs["0.1", False]["exact"][1]
    assert tops[0] >= tops[1] - step and tops[1] >= tops[2] - step, tops
    p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-state", "--class", "rate-bounded", "--rate", "0.5")
    assert p.returncode == 0 and "class: rate-bounded (dh/dt <= 0.5), Wirtinger (order 1)" in p.stdout, p.stdout


def test_rate_bounded_certificates_verified_and_tampering_refused(store):
    ds = delay_systems.get("two-state")
    for order in (0, 1):
        r = json.loads(_native.delay_margin(ds.A, ds.Ad, delay_class="rate-bounded", rate=0.5, order=order, certificate=True))
        ok = json.loads(_native.delay_verify(ds.A, ds.Ad, r["certificate"], delay_class="rate-bounded"))
        assert ok["verified"] and ok["certified"] == r["certified"]
        assert ok["margin_found"] == pytest.approx(r["margin_found"], rel=1e-9)
        assert r["certificate"].get("order", 0) == order
        for change in ({"upper": r["certified"][1] * 1.2}, {"rate": 0.95}):
            bad = {**r["certificate"], **change}
            assert not json.loads(_native.delay_verify(ds.A, ds.Ad, bad, delay_class="rate-bounded"))["verified"], (order, change)
        bad = json.loads(json.dumps(r["certificate"]))
        bad["R"][0][0] = -1.0
        assert not json.loads(_native.delay_verify(ds.A, ds.Ad, bad, delay_class="rate-bounded"))["verified"], order
    # the order-1 certificate's fields: a wrong order or shape is an error naming it
    cert = r["certificate"]
    with pytest.raises(RiplmiError, match=r"^certificate\.order: must be 1"):
        _native.delay_verify(ds.A, ds.Ad, {**cert, "order": 2}, delay_class="rate-bounded")
    with pytest.raises(RiplmiError, match=r"^certificate\.Q: must be 4 x 4"):
        _native.delay_verify(ds.A, ds.Ad, {**cert, "Q": cert["Q"][:2]}, delay_class="rate-bounded")
    # the cache reads an entry back only when its matrices still prove it
    cold = certificates.delay_margin(ds, delay_class="rate-bounded", rate=0.5, order=1)
    entries = list(store.rglob("*.json"))
    assert len(entries) == 1 and cold["certified"] == r["certified"]
    assert certificates.delay_margin(ds, delay_class="rate-bounded", rate=0.5, order=1) == cold
    e = json.loads(entries[0].read_text())
    e["value"]["certificate"]["X"][0][0] += 100.0
    e["value"]["certified"] = [0.0, 3.0]
    entries[0].write_text(json.dumps(e))
    assert certificates.delay_margin(ds, delay_class="rate-bounded", rate=0.5, order=1) == cold


def _sawtooth(t: float, lo: float, hi: float, mu: float, fall: float) -> float:
    """A delay rising at the rate ``mu`` from ``lo`` to ``hi``, then falling at ``-fall`` back."""
    up, down = (hi - lo) / mu, (hi - lo) / fall
    s = t % (up + down)
    return lo + mu * s if s < up else hi - fall * (s - up)


def _functional(c: dict, order: int, ts, X, D, k: int, h: float, dt: float) -> float:
    """The rate-bounded functional of a certificate (docs/delay-classes.md) at the grid time
    ``ts[k]`` of a solution ``X`` (derivatives ``D``) whose delay is ``h`` then, by the trapezoidal
    rule on the grid."""
    P, Q, S, R = (np.asarray(c[m]) for m in "PQSR")
    hb = c["upper"]

    def trap(y):
        return dt * (y.sum(axis=0) - 0.5 * (y[0] + y[-1]))

    def quad(M, Y):
        return np.einsum("ij,jk,ik->i", Y, M, Y)

    kb, kh, x = k - int(round(hb / dt)), k - int(round(h / dt)), X[k]
    past = X[kb:k + 1]
    z = np.concatenate([x, trap(past)]) if order == 1 else x
    v = z @ P @ z + trap(quad(S, past)) + hb * trap((ts[kb:k + 1] - ts[k] + hb) * quad(R, D[kb:k + 1]))
    seg = X[kh:k + 1]
    if order == 1:
        seg = np.hstack([np.tile(x, (len(seg), 1)), seg])  # (x(t), x(s)) over [t - h(t), t]
    return float(v + trap(quad(Q, seg)))


@pytest.mark.parametrize("order", [0, 1])
def test_the_functional_decreases_along_a_delay_of_bounded_rate(order):
    # a posteriori, independently of the LMI: a solution of x' = A x + Ad x(t - h(t)) whose delay
    # rises at the class's rate and falls ten times faster (dh/dt has no lower bound in this class),
    # RK4 with the delayed state interpolated on the grid; the certificate's functional, evaluated
    # by quadrature on the solution, falls between samples by at least what its stated margin
    # promises, rho times the integral of x' P11 x (the derivation: V' <= xi' Phi xi <= -rho x' P11 x)
    ds = delay_systems.get("two-state")
    A, Ad, mu, rho = ds.A, ds.Ad, 0.5, 1e-3
    r = json.loads(_native.delay_margin(A, Ad, delay_class="rate-bounded", rate=mu, order=order, upper=2.0,
                                        relative_margin=rho, certificate=True))
    c = r["certificate"]
    hb = c["upper"]
    assert 1.9 < hb <= 2.0
    delay = lambda t: _sawtooth(t, 0.05, hb, mu, 10 * mu)  # noqa: E731  (h >= 0.05: no delayed value inside a step)
    dt, T, x0 = 1e-3, 6.0, np.array([1.0, -0.5])
    M, N = int(np.ceil(hb / dt)) + 2, int(round(T / dt))
    ts = dt * np.arange(-M, N + 1)
    X, D = np.zeros((len(ts), 2)), np.zeros((len(ts), 2))
    X[:M + 1] = x0  # a constant initial function: x' = 0 before t = 0

    def past(tau: float) -> np.ndarray:
        j = (tau - ts[0]) / dt
        i = int(np.floor(j))
        return X[i] + (j - i) * (X[i + 1] - X[i])

    for k in range(M, M + N + 1):
        f = lambda t, x: A @ x + Ad @ past(t - delay(t))  # noqa: E731
        t, x = ts[k], X[k]
        k1 = D[k] = f(t, x)
        if k < M + N:
            k2 = f(t + dt / 2, x + dt / 2 * k1)
            k3 = f(t + dt / 2, x + dt / 2 * k2)
            X[k + 1] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + f(t + dt, x + dt * k3))
    step = int(round(0.1 / dt))
    ks = list(range(M, M + N + 1, step))
    V = [_functional(c, order, ts, X, D, k, delay(ts[k]), dt) for k in ks]
    P11 = np.asarray(c["P"])[:2, :2]
    for i in range(len(ks) - 1):
        seg = X[ks[i]:ks[i + 1] + 1]
        w = np.einsum("ij,jk,ik->i", seg, P11, seg)
        promised = rho * dt * (w.sum() - 0.5 * (w[0] + w[-1]))
        assert V[i + 1] <= V[i] - promised, (order, ts[ks[i]], V[i], V[i + 1], promised)
    assert V[-1] < 1e-3 * V[0]


@pytest.mark.parametrize("args, needle", [
    (["--class", "rate-bounded"], "--rate: the rate-bounded class needs it"),
    (["--class", "constant", "--rate", "0.5"], "--rate: applies to --class rate-bounded only"),
    (["--class", "rate-bounded", "--rate", "1.5"], "rate: must be in [0, 1)"),
    (["--class", "constant", "--lower", "0.5"], "--lower: applies to --class fast-varying"),
])
def test_cli_rate_and_lower_refused_where_meaningless(riplmi_cli, args, needle):
    p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-state", *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("name", delay_systems.names())
def test_every_benchmark_and_class_certifies_below_the_exact_limit(name):
    # the exact limits as the docs state them: the constant-delay window (an upper bound for the
    # time-varying classes, constant delays being members), the first unstable period (SciPy)
    ds = delay_systems.get(name)
    if ds.several:
        # several delayed terms: the window is of the common scale h, h_i = ratio_i h
        def roots(h: float) -> float:
            return _abscissa_multi(ds.A, [(d.Ad, d.ratio * h + d.delay) for d in ds.delayed])
    else:
        def roots(h: float) -> float:
            return _abscissa(ds.A, ds.Ad, h)
    for cls in ds.classes:
        variants = ([{"order": o} for o in (0, 2)] if cls == "constant"
                    else [{"rate": 0.5, "order": o} for o in (0, 1)] if cls == "rate-bounded"
                    else [{"order": 0}] if cls == "fast-varying" and ds.several
                    else [{"order": 0}, {"order": 1}] if cls == "fast-varying" else [{}])
        for kw in variants:
            if ds.several:
                r = json.loads(_native.multi_delay_margin(ds.A, _native_delayed(ds), delay_class=cls, upper=ds.upper, **kw))
            else:
                r = json.loads(_native.delay_margin(ds.A, ds.Ad, delay_class=cls, upper=ds.upper, **kw))
            if r["certified"] is None:
                continue
            lo, hi = r["certified"]
            if cls in ("sampled", "aperiodic"):
                assert hi < _first_unstable_period(ds.A, ds.Ad, ds.upper), (name, cls)
            else:
                a, b = r["exact"]
                assert a <= lo < hi < b, (name, cls, kw, r["certified"], r["exact"])
                # and the certified window's delays are stable by NumPy's own roots
                for h in (lo, 0.5 * (lo + hi), hi):
                    assert roots(h) < 0, (name, cls, kw, h)
                # the exact edge: unstable just past it
                assert roots(b * 1.001) > 0, (name, b)


# Several delayed terms: x' = A x + sum_i A_i x(t - h_i(t)), h_i = ratio_i h.

#: ``ż = −z(t − h) − z(t − 2h)`` at ``s = jω``, ``θ = ωh``: ``cos θ + cos 2θ = 0`` and
#: ``ω = sin θ + sin 2θ`` first at ``θ = π/3``, ``ω = √3``.
TWO_DELAY = math.pi / (3 * math.sqrt(3))


def test_two_delay_benchmark_below_its_closed_form_margin(riplmi_cli):
    ds = delay_systems.get("two-delay")
    assert ds.several and ds.Ad is None and [d.ratio for d in ds.delayed] == [1.0, 2.0]
    # NumPy's roots agree with the closed form on both sides of it
    assert _abscissa_multi(ds.A, [(d.Ad, d.ratio * TWO_DELAY * 0.999) for d in ds.delayed]) < 0
    assert _abscissa_multi(ds.A, [(d.Ad, d.ratio * TWO_DELAY * 1.001) for d in ds.delayed]) > 0
    tops = {}
    for extra in (["--class", "constant", "--order", "0"], ["--class", "constant", "--order", "2"], ["--class", "fast-varying"]):
        p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-delay", *extra, "--json")
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)
        # the spectrum's edge is bisected to 1e-9 · upper
        assert r["exact"][0] == 0.0 and r["exact"][1] == pytest.approx(TWO_DELAY, abs=1e-8)
        assert r["certified"][0] == 0.0 and r["certified"][1] < TWO_DELAY
        assert r["delays"] == [{"ratio": 1.0}, {"ratio": 2.0}]
        tops[" ".join(extra)] = r["certified"][1]
    # the hierarchy: Jensen below Bessel-Legendre N = 2, which is within the search's resolution
    # (1e-4 of the exact top) and the stated margin of the exact margin
    assert tops["--class fast-varying"] < tops["--class constant --order 0"] < tops["--class constant --order 2"]
    assert tops["--class constant --order 2"] >= TWO_DELAY * (1 - 2e-4)
    p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-delay", "--class", "fast-varying")
    assert "delays: h_1 = 1 h, h_2 = 2 h" in p.stdout and "Jensen" in p.stdout


def test_multi_delay_certificates_verified_and_tampering_refused(store):
    ds = delay_systems.get("two-delay")
    delayed = _native_delayed(ds)
    r = json.loads(_native.multi_delay_margin(ds.A, delayed, delay_class="constant", order=1, upper=2.0, certificate=True))
    ok = json.loads(_native.multi_delay_verify(ds.A, delayed, r["certificate"], delay_class="constant"))
    assert ok["verified"] and ok["certified"] == r["certified"]
    wide = json.loads(json.dumps(r["certificate"]))
    wide["upper"] = wide["cells"][-1]["upper"] = 0.62  # past the exact 0.6046
    assert not json.loads(_native.multi_delay_verify(ds.A, delayed, wide, delay_class="constant"))["verified"]
    bad = json.loads(json.dumps(r["certificate"]))
    bad["cells"][0]["R"][1][0][0] = -1.0
    assert not json.loads(_native.multi_delay_verify(ds.A, delayed, bad, delay_class="constant"))["verified"]
    # another system's ratios (1 : 3): the segments are rebuilt from the system, so it fails
    other = [delayed[0], {"Ad": delayed[1]["Ad"], "ratio": 3.0}]
    assert not json.loads(_native.multi_delay_verify(ds.A, other, r["certificate"], delay_class="constant"))["verified"]
    f = json.loads(_native.multi_delay_margin(ds.A, delayed, delay_class="fast-varying", upper=2.0, certificate=True))
    assert json.loads(_native.multi_delay_verify(ds.A, delayed, f["certificate"], delay_class="fast-varying"))["verified"]
    f["certificate"]["upper"] = 0.6
    assert not json.loads(_native.multi_delay_verify(ds.A, delayed, f["certificate"], delay_class="fast-varying"))["verified"]
    # the cache: a tampered entry is recomputed, not trusted
    cold = certificates.delay_margin(ds, delay_class="constant", order=1, upper=2.0)
    entries = list(store.rglob("*.json"))
    assert len(entries) == 1
    assert certificates.delay_margin(ds, delay_class="constant", order=1, upper=2.0) == cold
    e = json.loads(entries[0].read_text())
    e["value"]["certificate"]["cells"][0]["S"][0][0][0] = -1.0
    e["value"]["certified"] = [0.0, 0.62]
    entries[0].write_text(json.dumps(e))
    assert certificates.delay_margin(ds, delay_class="constant", order=1, upper=2.0) == cold


def test_a_fixed_delay_is_held_in_the_fast_varying_class(tmp_path, riplmi_cli):
    # z' = -z(t - h) - 0.5 z(t - 0.2): the second delay fixed, the first searched; the constant
    # class (ratios only) refused naming the term
    f = tmp_path / "held.toml"
    f.write_text("A = [[0.0]]\n[[delayed]]\nAd = [[-1.0]]\nratio = 1.0\n[[delayed]]\nAd = [[-0.5]]\ndelay = 0.2\n")
    p = riplmi_cli("margin", "--no-cache", "--delay-system", str(f), "--json", "--upper", "3")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["class"] == "fast-varying" and r["delays"] == [{"ratio": 1.0}, {"delay": 0.2}]
    lo, hi = r["exact"]
    assert lo == 0.0 and r["certified"][1] < hi
    assert _abscissa_multi(np.zeros((1, 1)), [(np.array([[-1.0]]), hi * 0.999), (np.array([[-0.5]]), 0.2)]) < 0
    assert _abscissa_multi(np.zeros((1, 1)), [(np.array([[-1.0]]), hi * 1.001), (np.array([[-0.5]]), 0.2)]) > 0
    p = riplmi_cli("margin", "--no-cache", "--delay-system", str(f), "--class", "constant")
    assert p.returncode == 2 and p.stderr.strip().endswith("--class fast-varying)") and "delayed[1].delay" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


TERMS = "A = [[0.0]]\n[[delayed]]\nAd = [[-1.0]]\nratio = 1.0\n"


@pytest.mark.parametrize("text, needle", [
    ("A = [[0.0]]\ndelayed = []\n", "delayed: needs at least one delayed term"),
    (TERMS + "[[delayed]]\nAd = [[-1.0, 0.0]]\nratio = 2.0\n", "delayed[1].Ad: must be 1 x 1 (as A)"),
    (TERMS + "[[delayed]]\nAd = [[-1.0]]\nratio = -2.0\n", "delayed[1].ratio: must be a number in (0, 1e4]"),
    (TERMS + "[[delayed]]\nAd = [[-1.0]]\ndelay = -0.1\n", "delayed[1].delay: must be a number in (0, 1e4] (seconds)"),
    (TERMS + "[[delayed]]\nAd = [[-1.0]]\n", "delayed[1].ratio: give exactly one of ratio"),
    (TERMS + "[[delayed]]\nAd = [[-1.0]]\nratio = 1.0\ndelay = 1.0\n", "delayed[1].ratio: give exactly one of ratio"),
    (TERMS + "[[delayed]]\nratio = 1.0\n", "delayed[1].Ad: missing"),
    (TERMS + "[[delayed]]\nAd = [[-1.0]]\nratio = 1.0\ngain = 2\n", "delayed[1].gain: not a key of a delayed term"),
    ("A = [[0.0]]\n[[delayed]]\nAd = [[-1.0]]\ndelay = 1.0\n", "delayed: needs at least one term with a ratio"),
    ("A = [[0.0]]\nAd = [[1.0]]\n[[delayed]]\nAd = [[-1.0]]\nratio = 1.0\n", "Ad: give either [[delayed]] tables or Ad"),
    ("classes = [\"sampled\"]\n" + TERMS, "classes: the sampled class takes one delayed term"),
])
def test_multi_delay_file_errors(tmp_path, riplmi_cli, text, needle):
    f = tmp_path / "sys.toml"
    f.write_text(text)
    p = riplmi_cli("margin", "--delay-system", str(f))
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("args, needle", [
    (["--class", "sampled"], "--class: the sampled class takes one delayed term; two-delay has 2"),
    (["--class", "aperiodic"], "--class: the aperiodic class takes one delayed term"),
    (["--class", "rate-bounded", "--rate", "0.5"], "--class: the rate-bounded class takes one delayed term"),
    (["--class", "fast-varying", "--order", "1"], "--order: the fast-varying class of several delayed terms has order 0"),
])
def test_cli_classes_of_one_delay_refused_for_several(riplmi_cli, args, needle):
    p = riplmi_cli("margin", "--no-cache", "--delay-system", "two-delay", *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("delayed, kwargs, field", [
    ([], {}, "delayed"),
    ([{"Ad": [[-1.0, 0.0]], "ratio": 1.0}], {}, r"delayed\[0\]\.Ad"),
    ([{"Ad": [[-1.0]], "ratio": -1.0}], {}, r"delayed\[0\]\.ratio"),
    ([{"Ad": [[-1.0]], "ratio": 1.0}, {"Ad": [[-1.0]], "delay": -0.5}], {}, r"delayed\[1\]\.delay"),
    ([{"Ad": [[-1.0]], "ratio": 1.0}, {"Ad": [[-1.0]], "delay": 0.5}], {"delay_class": "constant"}, r"delayed\[1\]\.delay"),
    ([{"Ad": [[-1.0]], "ratio": 1.0}], {"delay_class": "sampled"}, "delay_class"),
    ([{"Ad": [[-1.0]], "ratio": 1.0}], {"delay_class": "fast-varying", "order": 1}, "order"),
    # (orders 2 and 3 are of one delayed term: refused, not run at order 0 under their name)
    ([{"Ad": [[-1.0]], "ratio": 1.0}], {"delay_class": "fast-varying", "order": 2}, "order"),
    ([{"Ad": [[-1.0]], "ratio": 1.0}], {"upper": -1.0}, "upper"),
    ("x", {}, "delayed"),
])
def test_api_multi_delay_bad_input_names_the_field(delayed, kwargs, field):
    with pytest.raises(RiplmiError, match=rf"^{field}") as e:
        _native.multi_delay_margin(np.zeros((1, 1)), delayed, **kwargs)
    assert isinstance(e.value, ValueError) and "\n" not in str(e.value)


def test_the_fast_varying_class_at_order_two_through_the_cli_and_its_verification(riplmi_cli):
    # the Bessel-Legendre order 2 of the fast-varying class (a sum of squares in h(t)): at least
    # order 1's window, below the exact constant-delay limit, named in the output, and its
    # certificate verified from its matrices (refused once tampered)
    runs = {}
    for order in ("1", "2"):
        p = riplmi_cli("margin", "--delay-system", "scalar", "--class", "fast-varying", "--order", order, "--json")
        assert p.returncode == 0, p.stderr
        runs[order] = json.loads(p.stdout)
    two = runs["2"]
    assert two["order"] == 2 and two["label"].startswith("fast-varying, Bessel-Legendre order 2")
    assert runs["1"]["certified"][1] - 1e-4 * two["exact"][1] <= two["certified"][1] < two["exact"][1]
    A, Ad = np.array([[0.0]]), np.array([[-1.0]])
    r = json.loads(_native.delay_margin(A, Ad, delay_class="fast-varying", order=2, upper=3.0, certificate=True))
    cert = r["certificate"]
    assert cert["order"] == 2 and len(cert["Q0"]) == 2 * 7
    assert json.loads(_native.delay_verify(A, Ad, json.dumps(cert), delay_class="fast-varying"))["verified"]
    cert["Q1"][0][0] = -1.0
    assert not json.loads(_native.delay_verify(A, Ad, json.dumps(cert), delay_class="fast-varying"))["verified"]
    # the rate-bounded class at order 2: its rate with the certificate, verified in its class only
    p = riplmi_cli("margin", "--delay-system", "scalar", "--class", "rate-bounded", "--rate", "0.1", "--order", "2", "--json")
    assert p.returncode == 0, p.stderr
    rb = json.loads(p.stdout)
    assert rb["label"].startswith("rate-bounded (dh/dt <= 0.1), Bessel-Legendre order 2")
    assert two["certified"][1] - 1e-4 * rb["exact"][1] <= rb["certified"][1] < rb["exact"][1]
    r = json.loads(_native.delay_margin(A, Ad, delay_class="rate-bounded", rate=0.1, order=2, upper=3.0, certificate=True))
    assert r["certificate"]["rate"] == 0.1
    assert json.loads(_native.delay_verify(A, Ad, json.dumps(r["certificate"]), delay_class="rate-bounded"))["verified"]
    with pytest.raises(RiplmiError, match=r"^certificate\.rate"):
        _native.delay_verify(A, Ad, json.dumps(r["certificate"]), delay_class="fast-varying")
