"""Synthesis from Python, and the LMI layer cross-checked against CVXPY + Clarabel."""

import numpy as np
import pytest

import riplmi
from riplmi.design import systems
from riplmi.cli.bench import di_cvxpy


def test_di_example_a_is_verified():
    r = riplmi.synthesize(systems.get("example-a"), method="di")
    assert r.status == "feasible" and r.feasible
    assert r.F.shape == (4, 3) and r.P.shape == (3, 3)
    v = r.verification
    assert v["verified"] and v["lmi_max_eig"] < 0 and v["spectral_abscissa"] < 0
    assert np.all(np.linalg.eigvalsh(r.P) > 0) and np.all(np.linalg.eigvalsh(r.P1) > 0)
    np.testing.assert_allclose(r.P @ r.H @ r.P, r.P1, rtol=1e-8, atol=1e-12)
    assert r.claim == "ultimately_bounded"
    assert set(r.multipliers) >= {"eta", "epsilon", "mu_a", "mu_b", "kappa"}


def test_paper_never_returns_a_gain():
    for name in systems.names():
        r = riplmi.synthesize(systems.get(name), method="paper")
        assert r.status == "infeasible"
        assert r.F is None and r.P is None and r.verification is None
        assert "block (4,4)" in r.reason


def test_same_optimum_as_cvxpy():
    # the stage-2 optimum κ* = min ‖Y‖ of the same LMI, modelled independently in CVXPY; both
    # solve with Clarabel to 1e-8, so κ* agrees to well within 1e-5 relative
    pytest.importorskip("cvxpy")
    for name in ("example-a", "rip-linearized"):
        s = systems.get(name)
        ours = riplmi.synthesize(s, method="di")
        ref = di_cvxpy(s)
        assert ref["status"] == "optimal"
        assert ours.multipliers["kappa"] == pytest.approx(ref["kappa"], rel=1e-5), name


def test_same_infeasibility_as_cvxpy():
    pytest.importorskip("cvxpy")
    s = systems.get("example-a", uncertainty_scale=10.0)
    assert riplmi.synthesize(s, method="di").status == "infeasible"
    assert di_cvxpy(s)["status"] == "infeasible"


def test_bad_settings_raise_value_error():
    s = systems.get("example-a")
    with pytest.raises(ValueError, match=r"^method: unknown method 'lqr'"):
        riplmi.synthesize(s, method="lqr")
    with pytest.raises(ValueError, match=r"^margin: "):
        riplmi.synthesize(s, method="di", margin=-1.0)
    with pytest.raises(ValueError, match=r"^tol: "):
        riplmi.synthesize(s, method="di", tol=float("nan"))


def test_spectral_abscissa_from_python():
    # ẋ = −x(t − 1): rightmost roots W_0(−1) = −0.3181315052 ± 1.3372357014 i
    a, roots = riplmi.spectral_abscissa(np.zeros((1, 1)), -np.ones((1, 1)), 1.0)
    assert a == pytest.approx(-0.31813150520476413, abs=1e-12)
    assert abs(roots[0][1]) == pytest.approx(1.3372357014306895, abs=1e-12)
    with pytest.raises(ValueError, match="^A1: "):
        riplmi.spectral_abscissa(np.zeros((2, 2)), np.zeros((1, 1)), 1.0)


def _relative_margin(N, P, eps, q):
    # the largest d with N <= -d diag(P, ..., P, eps I), as a generalised eigenvalue problem
    import scipy.linalg

    k = (N.shape[0] - q) // P.shape[0]
    D = scipy.linalg.block_diag(*([P] * k + [eps * np.eye(q)]))
    return -scipy.linalg.eigh(N, D, eigvals_only=True).max()


def test_rip_mujoco_certificates_carry_the_stated_margin():
    # the case: di on rip-mujoco used to hold by about 1e-8 (lambda_min(P1) 1.1e-8); now
    # every design states a relative margin and its verification checks it
    s = systems.get("rip-mujoco")
    for method in ("di", "dd"):
        r = riplmi.synthesize(s, method=method)
        v = r.verification
        assert r.feasible and v["margin"] == riplmi.design.synthesis.DEFAULT_RELATIVE_MARGIN == 1e-2
        assert v["achieved_margin"] >= v["margin"]
    # rebuilt here for di: N of the certificate module from F, P, P1, eps
    r = riplmi.synthesize(s, method="di")
    P, P1, F, eps = r.P, r.P1, r.F, r.multipliers["epsilon"]
    A0 = s.A + s.B @ F
    n, q = s.nstates, s.G.shape[1]
    N = np.block([[P @ A0 + A0.T @ P + P1 + eps * s.L.T @ s.L, P @ s.A1, P @ s.G],
                  [s.A1.T @ P, -P1, np.zeros((n, q))],
                  [s.G.T @ P, np.zeros((q, n)), -eps * np.eye(q)]])
    rho = _relative_margin(N, P, eps, q)
    assert rho >= 1e-2
    assert rho == pytest.approx(r.verification["achieved_margin"], rel=1e-6)
    # without a stated margin the same LMI holds only by a few 1e-6: reported, and below 1e-2
    r0 = riplmi.synthesize(s, method="di", relative_margin=0.0)
    assert r0.feasible and r0.verification["achieved_margin"] < 1e-4


def test_bad_relative_margin_names_the_field():
    s = systems.get("example-a")
    with pytest.raises(ValueError, match=r"^relative_margin: "):
        riplmi.synthesize(s, method="di", relative_margin=-0.1)
    with pytest.raises(ValueError, match=r"^loop_delay: only dd-loop"):
        riplmi.synthesize(s, method="di", loop_delay=0.01)
