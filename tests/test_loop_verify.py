"""A loop certificate checked from its matrices alone: ``loop_certified`` / ``loop_margin`` with
``certificate=True`` return them, ``loop_verify`` rebuilds the loop and ``Ψ`` and checks it (a
tampered certificate fails), and the certificate cache reads a certified result back only when
its certificate verifies."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from riplmi import RiplmiError, _native
from riplmi._util import cache
from riplmi.design import certificates


@pytest.fixture(scope="module")
def dd():
    sys_ = _native.System.builtin("rip-linearized")
    return sys_, _native.synthesize(sys_, "dd").F


def _observer():
    # the scalar loop of test_loop_analysis's widened-delay test: x' = -20 x + u, u = -10 x̂, the
    # observer the exact zero-order-hold model (K = 0), T = 5 ms
    m, T = 20.0, 0.005
    Phi, Gam = np.exp(-m * T), (1.0 - np.exp(-m * T)) / m
    sys_ = _native.System.from_matrices(A=[[-m]], A1=[[0.0]], B=[[1.0]], C=[[1.0]], L=[[0.0]], tau=0.0)
    return sys_, np.array([[-10.0]]), ([[Phi]], [[Gam]], [[0.0]], [[1.0]], [[0.0]], 0, T, 0.0, 0.0, 0.0, 0.0)


def _verified(sys_, F, cert, **kw):
    return json.loads(_native.loop_verify(sys_, F, certificate=cert, **kw))


def test_a_certificate_verifies_and_a_tampered_one_does_not(dd):
    sys_, F = dd
    kw = dict(jitter=([0, 2], 1e-4), h=0.01)
    r = json.loads(_native.loop_certified(sys_, F, certificate=True, **kw))
    assert r["certified"], r
    cert = r["certificate"]
    # without the keyword the result is what it was, without the matrices
    plain = json.loads(_native.loop_certified(sys_, F, **kw))
    assert "certificate" not in plain and plain["certified"]
    ok = _verified(sys_, F, cert, **kw)
    assert ok["verified"] and ok["margin_found"] == r["margin_found"], ok
    # JSON text and the parsed object alike
    assert _verified(sys_, F, json.dumps(cert), **kw)["verified"]

    def tampered(change):
        bad = copy.deepcopy(cert)
        change(bad)
        return _verified(sys_, F, bad, **kw)

    for name, change in [
        ("P scaled by 100", lambda c: c.update(P=(100 * np.array(c["P"])).tolist())),
        ("P scaled by 1/100", lambda c: c.update(P=(0.01 * np.array(c["P"])).tolist())),
        ("one entry of P2 changed", lambda c: c["P2"][0].__setitem__(0, c["P2"][0][0] + 100 * (1 + abs(c["P2"][0][0])))),
        # [R, S12; S12^T, R] >= 0 needs |S12| <= |R|
        ("S12 past R", lambda c: c["delay_terms"][0].__setitem__(
            2, (10 * np.abs(np.array(c["delay_terms"][0][1])).max() * np.eye(len(c["P"]))).tolist())),
        ("a negative decay rate", lambda c: c.update(alpha=-1.0)),
    ]:
        v = tampered(change)
        assert not v["verified"] and v["margin_found"] is None, (name, v)
    # the same certificate at a delay it was not found for, and at a stated margin it does not have
    assert not _verified(sys_, F, cert, jitter=([0, 2], 1e-4), h=0.2)["verified"]
    assert not _verified(sys_, F, cert, relative_margin=0.4, **kw)["verified"]


def test_a_certificate_that_does_not_fit_the_loop_is_an_error_naming_it(dd):
    sys_, F = dd
    r = json.loads(_native.loop_certified(sys_, F, certificate=True))
    short = copy.deepcopy(r["certificate"])
    short["P"] = short["P"][:-1]
    with pytest.raises(RiplmiError, match=r"^certificate\.P"):
        _native.loop_verify(sys_, F, certificate=short)
    with pytest.raises(RiplmiError, match=r"^certificate"):
        _native.loop_verify(sys_, F, certificate="{not json")
    with pytest.raises(RiplmiError, match=r"^certificate"):
        _native.loop_verify(sys_, F, certificate={"P": [[1.0]]})


def test_a_margin_through_an_observer_returns_its_certificate_at_the_margin():
    sys_, F, obs = _observer()
    r = json.loads(_native.loop_margin(sys_, F, observer=obs, upper=0.1, resolution=0.005, certificate=True))
    assert r["margin"] is not None, r
    ok = _verified(sys_, F, r["certificate"], observer=obs, h=r["margin"])
    assert ok["verified"], ok
    bad = copy.deepcopy(r["certificate"])
    bad["P"] = (100 * np.array(bad["P"])).tolist()
    assert not _verified(sys_, F, bad, observer=obs, h=r["margin"])["verified"]


def test_the_cache_reads_a_margin_back_only_while_its_certificate_verifies(store, dd, monkeypatch):
    sys_, F = dd
    kw = dict(jitter=([0, 2], 1e-4), resolution=1e-3)
    calls = []
    real = _native.loop_margin

    def counted(*a, **k):
        calls.append(k)
        return real(*a, **k)

    monkeypatch.setattr(_native, "loop_margin", counted)
    first = certificates.loop_margin(sys_, F, **kw)
    assert "certificate" not in first and first["margin"] > 0
    assert calls[0]["certificate"] is True
    # a hit: verified, not recomputed, the same value
    assert certificates.loop_margin(sys_, F, **kw) == first and len(calls) == 1
    # tamper with the stored certificate (its digest rewritten to match): recomputed
    (path,) = [p for p in store.rglob("*.json")]
    entry = json.loads(path.read_text())
    entry["value"]["certificate"]["P"] = (100 * np.array(entry["value"]["certificate"]["P"])).tolist()
    entry["digest"] = cache._digest(entry["key"], entry["value"])
    path.write_text(json.dumps(entry))
    assert certificates.loop_margin(sys_, F, **kw) == first and len(calls) == 2
    # a stored margin without its certificate is not trusted either
    entry = json.loads(path.read_text())
    del entry["value"]["certificate"]
    entry["digest"] = cache._digest(entry["key"], entry["value"])
    path.write_text(json.dumps(entry))
    assert certificates.loop_margin(sys_, F, **kw) == first and len(calls) == 3
