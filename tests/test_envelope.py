"""The envelope certificate (riplmi.design.envelope): the region and the Lipschitz bound chosen
together, from the scenario's start."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import riplmi._native as _native
from riplmi.design import envelope, mujoco_system
from riplmi.loop import closed_loop
from riplmi.rig import scenarios
from riplmi.rig.scenarios import loop_delay_bound
from riplmi.suite import margins

JITTER = ([0, 2], 5e-5)


@pytest.fixture(scope="module")
def di():
    sc = scenarios.get("balance")
    F, *_ = closed_loop.resolve_gain(sc, sc.tau)
    return sc, np.atleast_2d(F), closed_loop.engine.design_of(sc)


@pytest.fixture(scope="module")
def found(di):
    sc, F, sys_ = di
    return envelope.at(sys_, F, sc.x0, 0.02, jitter=JITTER)


def test_an_envelope_certificate_holds_on_the_box_it_proves_the_state_never_leaves(di, found):
    """The found certificate: its box inside the region its l was found on, l bounding MuJoCo's
    residual there on a denser sample, and its matrices verified independently."""
    sc, F, sys_ = di
    assert found is not None and found["h"] == 0.02
    assert np.all(np.asarray(found["bounds"]) <= np.asarray(found["region"])) and found["ratio"] <= 1.0
    assert found["region"][0] <= mujoco_system.REGION_CAP
    s = mujoco_system.with_region(sys_, found["sector"], found["region"])
    chk = mujoco_system.lipschitz_check(s, half_widths=found["region"], samples=50000)
    assert chk["holds"], chk
    # x0 itself lies in the ellipsoid: V(0) >= x0' P x0
    P = np.asarray(found["certificate"]["P"])
    x0 = np.asarray(sc.x0)
    assert x0 @ P @ x0 <= found["level"] * (1 + 1e-12)
    assert envelope.verify(sys_, F, found, jitter=JITTER)


def test_a_tampered_envelope_is_refused(di, found):
    """Each part of the claim checked from the numbers alone: a smaller l, a box that does not hold
    the ellipsoid, a start outside it, an altered functional, a longer delay."""
    sc, F, sys_ = di

    def tampered(**change):
        t = copy.deepcopy(found)
        t.update(change)
        return t

    assert not envelope.verify(sys_, F, tampered(sector=(0.5 * np.asarray(found["sector"])).tolist()), jitter=JITTER)
    assert not envelope.verify(sys_, F, tampered(sector=found["sector"][:3]), jitter=JITTER)
    assert not envelope.verify(sys_, F, tampered(region=[b * 0.9 for b in found["bounds"]]), jitter=JITTER)
    assert not envelope.verify(sys_, F, tampered(x0=[4.0 * v for v in found["x0"]]), jitter=JITTER)
    for key, scale in (("P2", -1.0), ("P", 3.0)):
        c = copy.deepcopy(found["certificate"])
        c[key] = (np.asarray(c[key]) * scale).tolist()
        assert not envelope.verify(sys_, F, tampered(certificate=c), jitter=JITTER), key
    assert not envelope.verify(sys_, F, tampered(h=0.2), jitter=JITTER)
    # the figures it states are the ones its matrices give: a tighter box or a lower level is refused
    assert not envelope.verify(sys_, F, tampered(bounds=[0.5 * b for b in found["bounds"]]), jitter=JITTER)
    assert not envelope.verify(sys_, F, tampered(level=0.5 * found["level"]), jitter=JITTER)
    assert not envelope.verify(sys_, F, tampered(ratio=0.5 * found["ratio"]), jitter=JITTER)


def test_an_order_1_envelope_is_verified_and_its_coupling_is_checked(di, found):
    """Wirtinger's envelope at the same delay: verified from its matrices (the start's level with
    ζ₀ = (x₀, h x₀), the box through the augmented P̂, which holds more than P alone does), no
    wider than Jensen's on the same first box, and refused with its coupling Q or its order
    altered."""
    sc, F, sys_ = di
    got = envelope.at(sys_, F, sc.x0, 0.02, jitter=JITTER, order=1, box=found["region"])
    assert got is not None and got["order"] == 1 and got["certificate"]["order"] == 1
    assert envelope.verify(sys_, F, got, jitter=JITTER)
    c = got["certificate"]
    n = 4
    Phat = np.block([[np.asarray(c["P"]), np.asarray(c["Q"][0])], [np.asarray(c["Q"][0]).T, np.asarray(c["U"][0])]])
    bounds = np.sqrt(got["level"] * np.diag(np.linalg.inv(Phat))[:n])
    assert np.allclose(bounds, got["bounds"], rtol=1e-9)
    assert np.all(bounds >= np.sqrt(got["level"] * np.diag(np.linalg.inv(np.asarray(c["P"])))) * (1 - 1e-12))
    t = copy.deepcopy(got)
    t["certificate"]["Q"][0] = (3.0 * np.asarray(c["Q"][0]) + 3.0 * np.eye(n)).tolist()
    assert not envelope.verify(sys_, F, t, jitter=JITTER)
    assert not envelope.verify(sys_, F, {**got, "order": 0}, jitter=JITTER)
    with pytest.raises(ValueError, match="^order: "):
        envelope.at(sys_, F, sc.x0, 0.02, jitter=JITTER, order=2)


def test_the_envelope_solution_stays_in_its_box_in_mujoco(di):
    """What the certificate claims, run: the ideal plant (the certificate's model: no play, no
    friction) from the scenario's start, with the largest actuation delay the rollout can run within
    the certified loop delay, passes and never leaves the box the certificate proves."""
    sc, F, sys_ = di
    got = margins.certified_envelope(F, sc)
    assert got["loop"] is not None and got["loop"] > got["own_loop"]
    ideal = scenarios.get("ideal").with_(x0=tuple(sc.x0), duration=6.0)
    own = loop_delay_bound(ideal.with_(actuation_delay=0.0), jitter=False)
    period = 1.0 / ideal.control_rate
    act = math.floor((got["loop"] - own) / period + 1e-9) * period
    r = closed_loop.run(ideal, actuation_delay=act)
    assert r.passed, r.reason
    peak = np.max(np.abs(np.asarray(r.states)), axis=0)
    assert np.all(peak <= np.asarray(got["bounds"])), (peak, got["bounds"])


def test_the_envelope_margin_stays_below_the_spectrum_and_beats_the_fixed_bound(di):
    """The margin from the start lies below the linearised loop's spectral edge (a certificate at
    h covers every constant delay up to h), and above the fixed l = 1 certificate's, which holds on
    a region the solution is not proven to stay in; Wirtinger's search (the default) is never
    below Jensen's, and names the order of the certificate it returns."""
    sc, F, sys_ = di
    got = margins.certified_envelope(F, sc)
    pred = margins.predicted(F, tau=sc.tau)
    assert got["loop"] < pred["margin"]
    assert _native.loop_abscissa(sys_, F, got["loop"]) < 0
    assert got["loop"] > margins.certified_gain(F, sc)["loop"]
    # Jensen's margin, the search's first stage (the order-0 search itself)
    assert got["loop_jensen"] is not None and got["loop"] >= got["loop_jensen"]
    if got["loop"] > got["loop_jensen"]:
        assert got["order"] == 1


def test_no_envelope_where_the_loop_is_unstable(di):
    sc, _, sys_ = di
    F, *_ = closed_loop.resolve_gain(sc.with_(controller="paper"), sc.tau)
    assert envelope.at(sys_, F, sc.x0, 0.0) is None
    got = margins.certified_envelope(F, sc.with_(controller="paper"))
    assert got["loop"] is None and "unstable" in got["note"]


@pytest.mark.parametrize("bad, field", [
    (dict(x0=[0.1, 0.0, 0.0]), "x0"), (dict(x0=[0.0] * 4), "x0"), (dict(x0=[math.nan, 0, 0, 0]), "x0"),
    (dict(h=-1.0), "h"), (dict(system="example-a"), "system"),
])
def test_bad_envelope_input_is_a_value_error_naming_the_field(di, bad, field):
    sc, F, sys_ = di
    kw = dict(system=sys_, x0=list(sc.x0), h=0.01)
    kw.update(bad)
    if kw["system"] == "example-a":
        kw["system"] = _native.System.builtin("example-a")
    with pytest.raises(ValueError, match=rf"^{field}: "):
        envelope.at(kw["system"], F if field != "system" else np.zeros((1, 3)), kw["x0"], kw["h"])


def test_the_native_envelope_refuses_what_it_cannot_claim(di):
    sc, F, sys_ = di
    with pytest.raises(ValueError, match="^initial: "):
        _native.loop_envelope(sys_, F, 0.0, [0.0] * 4, [1.0] * 4)
    with pytest.raises(ValueError, match="^region: "):
        _native.loop_envelope(sys_, F, 0.0, list(sc.x0), [math.inf] * 4)


@pytest.fixture(scope="module")
def kalman(di, found):
    sc, F, sys_ = di
    obs = margins.observer_of(F, sc)
    return obs, envelope.at(sys_, F, sc.x0, 0.0, observer=obs, box=found["region"])


def test_the_loop_through_its_kalman_filter_has_an_envelope_from_its_start(di, kalman):
    """balance's own loop through its Kalman filter (latency, jitter, the filter's model delay),
    which has no certificate with l = 1 on the fixed region: certified from its start, verified
    from the matrices, and refused when tampered with."""
    sc, F, sys_ = di
    obs, got = kalman
    assert not margins.kalman_covers(F, sc)["certified"]
    assert got is not None and got["kind"] == "observer" and got["ratio"] <= 1.0
    assert np.all(np.asarray(got["bounds"]) <= np.asarray(got["region"]))
    assert envelope.verify(sys_, F, got, observer=obs)
    assert not envelope.verify(sys_, F, {**got, "sector": (0.5 * np.asarray(got["sector"])).tolist()}, observer=obs)
    assert not envelope.verify(sys_, F, {**got, "x0": [3.0 * v for v in got["x0"]]}, observer=obs)
    # the same matrices do not prove the state loop (another loop, another functional's size)
    with pytest.raises(ValueError):
        envelope.verify(sys_, F, got, jitter=JITTER)


def test_the_kalman_envelope_holds_in_mujoco(di, kalman):
    """The run it certifies: balance with its encoders, Kalman filter, latency and jitter, without
    the play and the friction (which the certificate leaves out), passes and stays in the box."""
    sc, F, sys_ = di
    _, got = kalman
    run = sc.with_(variant={**sc.variant, "play": 0.0, "coulomb": 0.0, "stiction": 0.0, "pendulum_coulomb": 0.0},
                   duration=6.0)
    r = closed_loop.run(run)
    assert r.passed, r.reason
    peak = np.max(np.abs(np.asarray(r.states)), axis=0)
    assert np.all(peak <= np.asarray(got["bounds"])), (peak, got["bounds"])


def test_the_sector_holds_on_its_samples_and_is_no_wider_than_the_isotropic_one():
    """sector_on's programme: its sector bounds psi on every sample it was found on (with the
    regions' margin), and at the box's half-widths (tr(LᵀL R²), the programme's objective) it is
    no larger than l I of the same samples, nor than the best diagonal sector (both feasible
    points of it, to the solver's tolerance); on the pendulum it puts the weight on alpha and on
    its product with the arm's rate."""
    box = [0.17, 1.4, 0.49, 2.0]
    L = mujoco_system.sector_on(box, samples=1000)
    ell = mujoco_system.lipschitz_on(box, samples=1000)
    assert L.shape == (4, 4) and np.allclose(L, L.T)
    assert np.min(np.linalg.eigvalsh(L)) >= mujoco_system.SECTOR_FLOOR * ell * (1 - 1e-9)
    assert mujoco_system.sector_ratio(L, box, samples=1000) <= mujoco_system.REGION_MARGIN * (1 + 1e-12)
    R2 = np.diag(np.asarray(box) ** 2)
    cost = np.trace(L.T @ L @ R2)
    assert cost <= ell ** 2 * np.trace(R2) * (1 + 1e-6)
    M = L.T @ L
    assert np.argmax(np.diag(M)) == 0 and M[0, 0] > ell ** 2
    assert abs(M[0, 3]) > 0.1 * np.sqrt(M[0, 0] * M[3, 3])  # the alpha-theta_dot coupling
    # halved, it fails on those samples: the check that widens it would see it
    assert mujoco_system.sector_ratio(0.5 * L, box, samples=1000) > mujoco_system.REGION_MARGIN
    # a diagonal sector given as four numbers is read as diag(d)
    d = np.sqrt(np.diag(M))
    assert mujoco_system.sector_ratio(d, box, samples=1000) == mujoco_system.sector_ratio(np.diag(d), box, samples=1000)


def test_the_native_matrix_exponential_is_scipys_to_round_off(di):
    """The first boxes come from e^{A h} of the linear loop (_native.expm, so that nothing imports
    SciPy at start): the same as SciPy's to a few ulps of its norm, on the loop it is used for and
    on one of large norm (scaling and squaring); bad input names the field."""
    import scipy.linalg

    sc, F, sys_ = di
    Acl = np.asarray(sys_.A) + np.asarray(sys_.A1) + np.asarray(sys_.B) @ F
    for M in (Acl * envelope.PEAK_STEP, Acl * 0.5, np.array([[0.0, 30.0], [-30.0, -1.0]])):
        want = scipy.linalg.expm(M)
        got = np.asarray(_native.expm(M))
        assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want))) * np.linalg.norm(M, 1) ** 2, M
    for bad in (np.ones((2, 3)), np.full((2, 2), np.nan)):
        with pytest.raises(_native.RiplmiError, match=r"^M: "):
            _native.expm(bad)
