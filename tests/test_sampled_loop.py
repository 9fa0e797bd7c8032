"""The sampled class of the loop analysis LMI (docs/loop-analysis.md, "The sampled class"): each
held signal's delay the sawtooth of its sample. Its certificates carry the sawtooth's weights,
verify only on the loop of their class, and never claim a loop the spectrum or the exact lifted
map rules out; ``riplmi margin --scenario S --class sampled`` names the class and exits by what
it covers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from riplmi import _native
from riplmi._native import RiplmiError
from riplmi.loop import closed_loop, engine
from riplmi.rig import scenarios
from riplmi.rig.scenarios import loop_delay_bound
from riplmi.suite import margins


def _scalar_system():
    # ż = z + u, no nonlinearity, no plant delay
    return _native.System.from_matrices(A=[[1.0]], A1=[[0.0]], B=[[1.0]], C=[[1.0]], L=[[0.0]], tau=0.0)


def _lifted_radius(k: float, eta: float, T: float) -> float:
    """ż = z − k z(tₖ) applied from tₖ + η: the spectral radius of the lifted map (tests/analysis.rs)."""
    d = int(np.floor(eta / T + 1e-12))
    rest = max(eta - d * T, 0.0)
    integral = lambda a, b: np.exp(T - a) - np.exp(T - b)  # noqa: E731  (∫ₐᵇ e^{T−s} ds)
    M = np.zeros((d + 2, d + 2))
    M[0, 0] += np.exp(T)
    M[0, d] += -k * integral(rest, T)
    M[0, d + 1] += -k * integral(0.0, rest)
    M[np.arange(1, d + 2), np.arange(d + 1)] = 1.0
    return float(max(abs(np.linalg.eigvals(M))))


@pytest.mark.parametrize("eta", [0.0, 0.15])
def test_a_sampled_certificate_is_of_a_loop_the_exact_lifted_map_keeps_stable(eta):
    sys_, F = _scalar_system(), np.array([[-2.0]])
    T = 0.5
    r = json.loads(_native.loop_certified(sys_, F, h=eta, delay_class="sampled", period=T, certificate=True))
    assert r["delay_class"] == "sampled" and r["certified"], r
    assert _lifted_radius(2.0, eta, T) < 1.0
    # the search's largest latency at this period: its own certificate, and stable in truth
    m = json.loads(_native.loop_margin(sys_, F, delay_class="sampled", period=T, upper=2.0, resolution=1e-3))
    assert m["delay_class"] == "sampled" and m["margin"] >= eta
    assert _lifted_radius(2.0, m["margin"], T) < 1.0, m
    # the certificate carries the sawtooth's weight and verifies on its loop only
    cert = r["certificate"]
    assert len(cert["W"]) == 1
    ok = json.loads(_native.loop_verify(sys_, F, h=eta, certificate=cert, delay_class="sampled", period=T))
    assert ok["verified"] and ok["delay_class"] == "sampled"
    with pytest.raises(RiplmiError, match=r"^certificate"):  # (W, or the anchors the latency adds)
        _native.loop_verify(sys_, F, h=eta + T, certificate=cert)
    bad = {**cert, "W": [[[-abs(cert["W"][0][0][0]) - 1.0]]]}
    assert not json.loads(_native.loop_verify(sys_, F, h=eta, certificate=bad, delay_class="sampled", period=T))["verified"]


def test_the_sampled_class_takes_a_period_where_the_loop_has_none_and_refuses_a_conflicting_one():
    sys_, F = _scalar_system(), np.array([[-2.0]])
    with pytest.raises(RiplmiError, match=r"^period: the state loop in the sampled class needs") as e:
        _native.loop_certified(sys_, F, h=0.1, delay_class="sampled")
    assert isinstance(e.value, ValueError)
    with pytest.raises(RiplmiError, match=r"^period: is the sampled class's"):
        _native.loop_certified(sys_, F, h=0.1, period=0.5)
    with pytest.raises(RiplmiError, match=r"^delay_class: must be"):
        _native.loop_certified(sys_, F, h=0.1, delay_class="weekly", period=0.5)
    filt = ([0], 5.0, 0.01, 0.0, 0.0, 0.001)
    with pytest.raises(RiplmiError, match=r"^period: must be the loop's own period 0.01"):
        _native.loop_certified(sys_, F, filtered=filt, delay_class="sampled", period=0.02)


def _sampled_margin(riplmi_cli, name: str):
    """``riplmi margin --scenario NAME --class sampled --json``: the process, its report (its
    class, period and latency checked against the scenario), the scenario, its period, gain,
    design system and the state loop's jitter as the rollout reads it."""
    p = riplmi_cli("margin", "--scenario", name, "--class", "sampled", "--json")
    assert p.returncode in (0, 1), p.stderr
    rep = json.loads(p.stdout)
    sc = scenarios.get(name)
    T = 1.0 / sc.control_rate
    assert rep["delay_class"]["class"] == "sampled" and rep["period"] == pytest.approx(T)
    assert rep["latency"] == pytest.approx(loop_delay_bound(sc, jitter=False) - T)
    F, *_ = closed_loop.resolve_gain(sc, sc.tau)
    return p, rep, sc, T, F, engine.design_of(sc), (margins.RIP_POSITIONS, float(sc.jitter))


@pytest.mark.timeout(1200)
def test_margin_of_a_scenario_in_the_sampled_class(riplmi_cli):
    # (ideal: no jitter, the commands applied on their grid)
    p, rep, sc, T, F, sys_, jit = _sampled_margin(riplmi_cli, "ideal")
    st = rep["state"]
    # the search ends at a latency with a certificate of its own: this loop's when it has one
    assert st["largest_latency"] is not None and (not st["certified"] or st["largest_latency"] >= rep["latency"] - 1e-4)
    # that certificate is one: verified on the loop of its class at that latency
    r = json.loads(_native.loop_certified(sys_, F, jitter=jit, h=st["largest_latency"], delay_class="sampled", period=T, certificate=True))
    assert r["certified"] and len(r["certificate"]["W"]) == 1
    # the exit code is what the loop with the true state is covered by (ideal rates: no estimator)
    covered = st["certified"] or bool(rep.get("from_start", {}).get("covered"))
    assert p.returncode == (0 if covered else 1)
    # the text names the class and the verdict (the cache answers this second call)
    q = riplmi_cli("margin", "--scenario", "ideal", "--class", "sampled")
    assert q.returncode == p.returncode
    assert "class: sampled-and-held" in q.stdout and "with the true state: this loop " in q.stdout


def test_a_scenario_with_jitter_runs_in_the_sampled_class_with_its_commands_applied_late(riplmi_cli):
    # balance's 50 us jitter: each command applied up to it late, as the rollout applies it
    p, rep, sc, T, F, sys_, jit = _sampled_margin(riplmi_cli, "balance")
    assert rep["jitter"] == pytest.approx(sc.jitter) and sc.jitter > 0
    # the state loop's own certificate is of the loop with the jitter: verified there, and its
    # largest latency has one of its own with the jitter too
    st = rep["state"]
    if st["largest_latency"] is not None:
        r = json.loads(_native.loop_certified(sys_, F, jitter=jit, h=st["largest_latency"], delay_class="sampled", period=T,
                                              certificate=True))
        assert r["certified"]
        v = json.loads(_native.loop_verify(sys_, F, jitter=jit, h=st["largest_latency"], delay_class="sampled", period=T,
                                           certificate=json.dumps(r["certificate"])))
        assert v["verified"]
    own = json.loads(_native.loop_certified(sys_, F, jitter=jit, h=rep["latency"], delay_class="sampled", period=T))
    assert bool(own["certified"]) == st["certified"]


def test_a_jitter_as_long_as_the_period_is_refused_in_the_sampled_class():
    # (a double integrator: the position 0 has its rate after it)
    two = _native.System.from_matrices(A=[[0.0, 1.0], [0.0, 0.0]], A1=np.zeros((2, 2)), B=[[0.0], [1.0]], C=[[1.0, 0.0]],
                                       L=np.zeros((2, 2)), tau=0.0)
    with pytest.raises(RiplmiError, match=r"^jitter: must be below the period in the sampled class"):
        _native.loop_certified(two, np.array([[-1.0, -2.0]]), jitter=([0], 0.05), h=0.01, delay_class="sampled", period=0.05)
