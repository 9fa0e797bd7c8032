"""Delay margins of a controller, three ways, and the ultimate bound the friction and the play leave.

Certified: the largest bound ``h̄`` on the loop delay of ``u = F x(t − h(t))`` for which the
gain's closed loop has a verified Lyapunov–Krasovskii certificate (every time-varying
``h(t) ∈ [0, h̄]``; the analysis LMI of docs/loop-analysis.md, for any gain: ``di``, ``dd``,
``dd-loop`` or printed), with the angles read up to the jitter late as the rollout reads them
(to first order, rates exact: a norm-bounded uncertainty, the samples on the grid). As an
actuation-delay margin it is ``h̄`` minus the loop's own bound (one control period, the latency,
the jitter and the measurement delay, :func:`riplmi.rig.scenarios.loop_delay_bound`: the rollout
applies a command whose sample was taken late as late), so it compares with the measured one. A ``dd-loop`` design also has the bound it was designed for (its
own certificate, which reads the jitter as a delay of the whole sample). ``certified_filtered``:
the same through the filtered-difference estimator, augmented into the loop's state.
Ultimate bound: the Coulomb friction (a torque ``|w| ≤ G_p`` plus the stiction on the arm, and
the pivot's Coulomb torque on the pendulum) and the gear play (the
motor up to ``±play`` from the arm, a position error of the law ``B F_θ β``) as bounded
disturbances; the certificate at the loop's delay bound gives an ellipsoid the state ends in, and
its extent in ``α`` is compared with the limit cycle measured in MuJoCo.
Certified from the start (the envelope, :mod:`riplmi.design.envelope`): the same loop with ``ℓ``
found on the box that the certificate itself proves the solution from the scenario's ``x0`` never
leaves, so the bound holds all along.
Predicted: the largest loop delay ``h`` for which the linearised delay system of ``rip-mujoco``,
``ẋ = A x + A1 x(t − τ) + B F x(t − h)``, keeps a negative spectral abscissa (multi-delay
Chebyshev collocation with Newton refinement, in Rust); scanned in steps, then bisected.
Measured: bisection on the loop's actuation delay in MuJoCo until the scenario fails.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi.design import certificates, envelope
from riplmi.design.certificates import LOOP_CLASS, loop_class
from riplmi.loop import closed_loop
from riplmi.design import systems
from riplmi._util import checks
from riplmi.rig import scenarios as _scenarios
from riplmi.rig.scenarios import Scenario, loop_delay_bound

__all__ = ["predicted", "measured", "certified", "certified_gain", "certified_envelope", "kalman_envelope", "kalman_covers", "ultimate_bound", "limit_cycle",
           "run_certificate", "DELAY_CLASS"]

#: The measured positions of the pendulum's state ``[α, α̇, θ, θ̇]``, each rate the next state.
RIP_POSITIONS = [0, 2]

#: Lower filter bandwidths (Hz) tried when the scenario's has no certificate, fastest first.
FILTER_BANDWIDTHS = (20.0, 10.0, 5.0, 2.0)


def _gain(F, sys_) -> np.ndarray:
    """The gain ``F`` checked against the design system ``sys_`` (inputs x states)."""
    return checks.matrix("F", F, shape=(int(np.shape(sys_.B)[1]), int(sys_.nstates)))


def _args(F, sc):
    """``F`` and ``sc`` checked (a one-line RiplmiError naming the argument), with the design system."""
    from riplmi.loop import engine

    sc = _scenarios.check("sc", sc)
    sys_ = engine.design_of(sc)
    return _gain(F, sys_), sc, sys_


def _abscissa(sys_, F: np.ndarray, h: float) -> float:
    BF = sys_.B @ F
    a, _ = _native.spectral_abscissa_multi(np.ascontiguousarray(sys_.A), [(np.ascontiguousarray(sys_.A1), sys_.tau),
                                                                          (np.ascontiguousarray(BF), h)])
    return a


def predicted_on(sc: Scenario) -> str:
    """The system a scenario's margin is predicted on: ``rip-mujoco``, or on a rig its own
    ``rig:NAME``."""
    return sc.design_system if sc.rig and sc.design_system.startswith("rig:") else "rip-mujoco"


def predicted(F: np.ndarray, *, tau: float = 2.0, h_max: float = 0.5, step: float = 0.002, tol: float = 1e-4,
              system: str = "rip-mujoco") -> dict[str, Any]:
    """The predicted margin (s) of gain ``F`` on ``system`` (``rip-mujoco``; a scenario on a rig
    its own ``rig:NAME``) (None: unstable at ``h = 0``)."""
    tau = checks.number("tau", tau, ge=0.0)
    lim = checks.limit("MAX_MARGIN_DELAY")
    h_max = checks.number("h_max", h_max, gt=0.0, le=lim)
    step = checks.number("step", step, gt=0.0, le=h_max)
    checks.require("step", h_max / step, "MAX_STEPS", "h_max / step =")
    tol = checks.number("tol", tol, gt=0.0, le=step)
    checks.require("tol", step / tol, "MAX_STEPS", "step / tol =")
    system = checks.string("system", system)
    sys_ = (systems.get(system, tau=tau) if system == "rip-mujoco" or systems.is_rig(system)
            else systems.resolve(system, tau=tau))
    F = _gain(F, sys_)
    a0 = _abscissa(sys_, F, 0.0)
    if a0 >= 0:
        return {"margin": None, "abscissa_at_zero": a0, "note": "unstable without loop delay"}
    lo, h = 0.0, step
    while h <= h_max:
        if _abscissa(sys_, F, h) >= 0:
            hi = h
            while hi - lo > tol:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _abscissa(sys_, F, mid) < 0 else (lo, mid)
            return {"margin": lo, "abscissa_at_zero": a0}
        lo, h = h, h + step
    return {"margin": None, "abscissa_at_zero": a0, "note": f"stable up to h_max = {h_max} s"}


def measured(sc: Scenario, *, h_max: float = 0.2, resolution: float = 0.001) -> dict[str, Any]:
    """The largest actuation delay (a whole number of control periods) at which ``sc`` passes."""
    sc = _scenarios.check("sc", sc)
    h_max = checks.number("h_max", h_max, gt=0.0, le=checks.limit("MAX_MARGIN_DELAY"))
    resolution = checks.number("resolution", resolution, gt=0.0, le=h_max)

    def passes(h: float) -> bool:
        return closed_loop.run(sc.with_(actuation_delay=h)).passed

    dt_c = 1.0 / sc.control_rate
    res = max(resolution, dt_c)
    snap = lambda h: round(h / dt_c) * dt_c  # noqa: E731
    if not passes(0.0):
        return {"margin": None, "runs": 1, "note": "fails without loop delay"}
    # grow until it fails, then bisect between the last pass and the first failure
    lo, hi, runs = 0.0, snap(0.01), 1
    while hi <= h_max:
        runs += 1
        if not passes(hi):
            break
        lo, hi = hi, snap(2 * hi)
    else:
        return {"margin": None, "runs": runs, "note": f"passes up to {h_max} s"}
    while hi - lo > res + 1e-12:
        mid = snap(0.5 * (lo + hi))
        if mid in (lo, hi):
            break
        runs += 1
        lo, hi = (mid, hi) if passes(mid) else (lo, mid)
    return {"margin": lo, "runs": runs}


#: Resolution (s) of the certified margin through the Kalman filter: each probe is one solve of an
#: LMI of side about 80 (seconds each), so the search stops at a millisecond.
KALMAN_RESOLUTION = 1e-3


def filtered_of(sc: Scenario, bandwidth: float | None = None) -> tuple:
    """The ``filtered`` argument of ``_native.loop_margin`` for the scenario's filtered difference
    at ``bandwidth`` (Hz; default the scenario's): the measured positions and the loop's timing."""
    bw = float(sc.estimator_bandwidth if bandwidth is None else bandwidth)
    return (RIP_POSITIONS, bw, 1.0 / sc.control_rate, float(sc.jitter), float(sc.measurement_delay), float(sc.latency))


def observer_of(F: np.ndarray, sc: Scenario) -> tuple:
    """The ``observer`` argument of ``_native.loop_margin`` for the scenario's Kalman filter: its
    matrices (designed for gain ``F`` as the loop designs it) and the loop's timing (the output
    delay is the latency plus the actuation delay; the actuation delay also reaches the filter,
    which is fed the input sent)."""
    from riplmi.loop import engine

    F, sc, _ = _args(F, sc)
    T = 1.0 / sc.control_rate
    k = engine.loop_observer(sc, T, F)
    return (k["Phi"], k["Gamma"], k["Gd"], k["C"], k["K"], int(k["delay"]), T, float(sc.jitter),
            float(sc.measurement_delay), float(sc.latency) + float(sc.actuation_delay), float(sc.actuation_delay))


def kalman_covers(F: np.ndarray, sc: Scenario) -> dict[str, Any]:
    """Whether the scenario's own sampled loop through its Kalman filter (the latency, jitter,
    measurement and actuation delays as they are) has a verified certificate: one solve."""
    from riplmi.loop import engine

    F, sc, _ = _args(F, sc)
    return certificates.loop_certified(engine.design_of(sc), F, observer=observer_of(F, sc))


def certified_gain(F: np.ndarray, sc: Scenario, *, estimator: str = "state") -> dict[str, Any]:
    """The certified loop-delay margin of gain ``F`` on the scenario's design system: ``loop`` the
    largest certified ``h̄`` (None: no certificate even at ``h̄ = 0``), ``actuation`` what it
    leaves on top of the scenario's own loop. With ``estimator="filtered"`` the loop runs
    through the filtered difference at the scenario's ``estimator_bandwidth``, with
    ``estimator="kalman"`` through the scenario's Kalman filter, and ``actuation`` is certified
    directly (``loop`` is then the loop's own bound plus it)."""
    from riplmi.loop import engine
    from riplmi.rig.scenarios import loop_delay_bound

    F, sc, sys_ = _args(F, sc)
    estimator = checks.string("estimator", estimator, choices=("state", "filtered", "kalman"))
    # the samples on the grid: the jitter is the angles' first-order error, in each loop below, and
    # the command applied as late: the loop's own bound has it (the estimators' loops add it to
    # the law's output themselves)
    own = loop_delay_bound(sc.with_(actuation_delay=0.0))
    if estimator == "filtered":
        # the scenario's bandwidth, and when that has no certificate the fastest of a few lower
        # ones that has one (the certificate's reach, reported beside the design's choice)
        bw0 = float(sc.estimator_bandwidth)
        for bw in [bw0] + [b for b in FILTER_BANDWIDTHS if b < bw0]:
            r = certificates.loop_margin(sys_, F, filtered=filtered_of(sc, bw))
            if r["margin"] is not None:
                break
        if r["margin"] is None:
            return {"loop": None, "actuation": None, "own_loop": own, "bandwidth": None,
                    "note": f"no certificate through the filtered estimator at {bw0:g} Hz nor below (down to {FILTER_BANDWIDTHS[-1]:g} Hz)"}
        out = {"loop": own + r["margin"], "actuation": r["margin"], "own_loop": own, "bandwidth": bw}
        if bw != bw0:
            out["note"] = f"through the filter: certified at {bw:g} Hz, not at the scenario's {bw0:g} Hz"
            out["actuation_at_scenario"] = None
        return out
    if estimator == "kalman":
        r = certificates.loop_margin(sys_, F, observer=observer_of(F, sc.with_(actuation_delay=0.0)),
                                     resolution=KALMAN_RESOLUTION)
        if r["margin"] is None:
            return {"loop": None, "actuation": None, "own_loop": own,
                    "note": "no certificate through the Kalman filter even without actuation delay"}
        return {"loop": own + r["margin"], "actuation": r["margin"], "own_loop": own}
    r = certificates.loop_margin(sys_, F, jitter=(RIP_POSITIONS, float(sc.jitter)), order=certificates.STATE_LOOP_ORDER)
    if r["margin"] is None:
        return {"loop": None, "actuation": None, "own_loop": own, "note": "no loop certificate even at h = 0"}
    # the order of the certificate found (Jensen's stands where order 1 adds nothing above it)
    out = {"loop": r["margin"], "actuation": r["margin"] - own, "own_loop": own, "order": int(r.get("order", 0))}
    if r["margin"] < own:
        out["note"] = f"certified h {r['margin']:.4g} s is below the loop's own {own:.4g} s: the sampled loop is not certified"
    return out


def kalman_envelope(F: np.ndarray, sc: Scenario, *, box: Any = None) -> dict[str, Any]:
    """Whether the scenario's own loop through its Kalman filter (its latency, jitter, measurement
    and actuation delays) has an envelope certificate from the scenario's start, the filter
    starting from ``x̂ = x0``: ``covered``, with ``lipschitz``, ``region`` and ``bounds`` when it
    has (else a ``note``). ``box``: the first box of the iteration (the state loop's envelope, which
    saves solves of side about 80)."""
    F, sc, sys_ = _args(F, sc)
    if not envelope.applies(sys_):
        return {"covered": False, "note": f"an envelope needs a MuJoCo design system (rip-mujoco or a rig's), not {sys_.name}"}
    got = envelope.certified_at(sys_, F, list(sc.x0), 0.0, observer=observer_of(F, sc), box=box)
    if got is None:
        return {"covered": False, "note": f"no envelope certificate through the Kalman filter from x0 = {list(sc.x0)}"}
    return _covered(got)


def _covered(got: dict[str, Any]) -> dict[str, Any]:
    """A loop an envelope certificate covers, as the run and validate report it."""
    return {"covered": True, **{k: got[k] for k in ("sector", "region", "bounds", "x0")}}


def certified_envelope(F: np.ndarray, sc: Scenario) -> dict[str, Any]:
    """The envelope certificate of gain ``F``'s state loop on the scenario's design system
    (``rip-mujoco`` or a rig's), started at rest at the scenario's ``x0``: ``loop`` the largest
    certified ``h̄`` (None: none even at ``h̄ = 0``, with a ``note``), ``actuation`` what it leaves on
    top of the scenario's own loop, ``lipschitz`` and ``region`` (the box ``ℓ`` holds on),
    ``bounds`` (the box the solution never leaves), ``x0``; searched up to the spectral edge of the
    linearised loop. The jitter as in :func:`certified_gain`."""
    F, sc, sys_ = _args(F, sc)
    own = loop_delay_bound(sc.with_(actuation_delay=0.0))
    if not envelope.applies(sys_):
        return {"loop": None, "actuation": None, "own_loop": own,
                "note": f"an envelope needs a MuJoCo design system (rip-mujoco or a rig's), not {sys_.name}"}
    pred = predicted(F, tau=sc.tau, system=predicted_on(sc))
    if pred["margin"] is None and "unstable" in pred.get("note", ""):
        return {"loop": None, "actuation": None, "own_loop": own, "note": "the linearised loop is unstable without loop delay"}
    upper = 0.2 if pred["margin"] is None else float(pred["margin"])
    r = envelope.margin(sys_, F, list(sc.x0), jitter=(RIP_POSITIONS, float(sc.jitter)), upper=upper)
    c = r["certificate"]
    if r["margin"] is None:
        return {"loop": None, "actuation": None, "own_loop": own, "x0": list(sc.x0),
                "note": f"no envelope certificate from x0 = {list(sc.x0)} even at h = 0"}
    out = {"loop": r["margin"], "actuation": r["margin"] - own, "own_loop": own, "order": int(r["order"]),
           "loop_jensen": r.get("jensen"), "x0": list(sc.x0),
           "sector": c["sector"], "region": c["region"], "bounds": c["bounds"]}
    if r["margin"] < own:
        out["note"] = f"certified h {r['margin']:.4g} s from x0 is below the loop's own {own:.4g} s"
    return out


def ultimate_bound(F: np.ndarray, sc: Scenario) -> dict[str, Any]:
    """The ultimate bound on ``|α|`` that a certificate of ``F`` at the scenario's loop-delay bound
    (its jitter the angles' first-order error, as in :func:`certified_gain`) gives with the Coulomb friction and the gear play as bounded disturbances (module doc).
    ``bound`` None: no certificate at that delay (or no disturbance to bound)."""
    from riplmi.loop import engine
    from riplmi.design import mujoco_system
    from riplmi.rig.plant import RipVariant
    from riplmi.rig.scenarios import loop_delay_bound

    F, sc, sys_ = _args(F, sc)
    v = RipVariant(**sc.variant)
    friction = float(v.coulomb) + float(v.stiction)
    pivot = float(v.pendulum_coulomb)
    play = float(v.play)
    dist = []
    if friction > 0:
        dist.append((np.ascontiguousarray(mujoco_system.torque_channel("arm")), friction))
    if pivot > 0:
        dist.append((np.ascontiguousarray(mujoco_system.torque_channel("pendulum")), pivot))
    if play > 0:
        dist.append((np.ascontiguousarray(sys_.B @ F[:, [2]]), play))
    h = loop_delay_bound(sc)
    out = {"h": h, "jitter": float(sc.jitter), "friction": friction, "pivot_friction": pivot, "play": play}
    if not dist:
        return {**out, "bound": None, "note": "no friction and no play"}
    region = sys_.region
    r = certificates.loop_ultimate_bound(sys_, F, h, dist, jitter=(RIP_POSITIONS, float(sc.jitter)), index=0, region=region)
    if r["bound"] is None:
        if r.get("stable_certificate") is False:
            return {**out, "bound": None, "note": f"no certificate of the loop at h = {h:.4g} s, so none with a decay rate"}
        return {**out, "bound": None, "note": f"no certificate with a decay rate at h = {h:.4g} s"}
    fit = r.get("region_fit")
    if fit is not None and fit["inside"]:
        # an ellipsoid inside the region where L bounds f: the bound holds for every start with V <= 1
        return {**out, "bound": fit["bound"], "alpha": fit["alpha"], "bounds": fit["bounds"], "in_region": True,
                "smallest_bound": r["bound"]}
    note = "" if region is None else (f"the ellipsoid reaches {fit['ratio']:.3g} x past the region where L bounds f"
                                      if fit is not None else "the search for an ellipsoid inside the region found no certificate")
    return {**out, "bound": r["bound"], "alpha": r["alpha"], "bounds": r["bounds"],
            "in_region": None if region is None else False, "note": note}


def limit_cycle(sc: Scenario, *, duration: float = 10.0) -> dict[str, Any]:
    """The measured amplitude of ``α`` over the second half of a run of ``sc`` (the limit cycle the
    friction and the play leave), in MuJoCo. A run that stopped early (it fell) has none: the
    amplitude None, ``note`` n/a with the reason."""
    from riplmi.loop.metrics import na_text

    sc = _scenarios.check("sc", sc)
    duration = checks.number("duration", duration, gt=0.0)
    r = closed_loop.run(sc.with_(duration=max(duration, float(sc.duration))))
    if na_text(r.metrics):
        return {"amplitude": None, "passed": False, "from": None, "note": f"limit cycle: {na_text(r.metrics)}"}
    t, a = np.asarray(r.time), np.asarray(r.states)[:, 0]
    tail = t >= 0.5 * t[-1]
    return {"amplitude": float(np.max(np.abs(a[tail]))), "passed": bool(r.passed), "from": float(0.5 * t[-1])}


def certified(info: dict[str, Any], sc: Scenario) -> dict[str, Any]:
    """The certified margin of a resolved gain (``closed_loop.resolve_gain``'s info) in scenario
    ``sc``: ``loop`` the certified bound ``h̄`` on the total loop delay (None without a loop-delay
    certificate), ``actuation`` the actuation delay it leaves on top of ``sc``'s own loop."""
    from riplmi.rig.scenarios import loop_delay_bound

    info = checks.mapping("info", info)
    sc = _scenarios.check("sc", sc)
    h = checks.number("info['loop_delay']", info.get("loop_delay"), ge=0.0, none=True)
    if h is None:
        return {"loop": None, "actuation": None, "note": "no loop-delay certificate (designed for u = F x(t))"}
    own = loop_delay_bound(sc.with_(actuation_delay=0.0))
    return {"loop": h, "actuation": h - own, "own_loop": own}


#: The delay class of the loop certificates: what they promise (docs: concepts, certificates)
DELAY_CLASS = LOOP_CLASS


def run_certificate(result: Any, progress: Any = None) -> dict[str, Any]:
    """What a certificate covers of a run's sampled loop (a :class:`riplmi.loop.closed_loop.RunResult`),
    as ``riplmi run`` prints and records it: the ``text`` line, the delay class, the certified bound
    ``certified_h_s`` against the loop's own ``own_loop_s``, ``covered``, and through the Kalman filter
    ``kalman`` (``{"covered": ...}``, None for another estimator). A verdict from MuJoCo is not a
    proof, and a design's certificate for ``u = F x(t)`` does not cover the sampled loop by itself.

    Pass it as ``on_result`` of :func:`riplmi.run` to have the result (and its recording) carry
    it: ``riplmi.run("balance", save="b.rrd", on_result=margins.run_certificate)``. ``progress``
    (optional) is a :class:`riplmi._util.progress.Progress` told each stage."""
    from riplmi.rig.scenarios import loop_delay_bound
    from riplmi._util.progress import Progress

    if not hasattr(result, "scenario") or not hasattr(result, "gain"):
        raise _native.RiplmiError(f"result: must be a run's result (riplmi.run), got {type(result).__name__}")
    progress = progress if progress is not None else Progress(None, "")
    text, state, kalman = _run_certificate_line(result, progress)
    order = state.pop("order", 0)
    return {"text": text, "delay_class": loop_class(order), "estimator": result.scenario.estimator,
            "own_loop_s": loop_delay_bound(result.scenario, jitter=True), **state, "kalman": kalman}


def _run_envelope(r: Any, own: float, progress: Any) -> dict[str, Any] | None:
    """Whether the envelope certificate from the run's start covers its own loop (None where the
    design system is not MuJoCo's)."""
    sc = r.scenario
    sys_ = closed_loop.engine.design_of(sc)
    if not envelope.applies(sys_) or not any(v != 0 for v in sc.x0):
        return None
    progress.stage("certifying the loop from its start (the envelope)")
    got = envelope.certified_at(sys_, np.asarray(r.gain.get("F"), dtype=float), list(sc.x0), own,
                                jitter=(RIP_POSITIONS, float(sc.jitter)))
    if got is None:
        return {"covered": False, "note": f"no envelope certificate from x0 = {list(sc.x0)} at h = {own * 1e3:.3g} ms"}
    return _covered(got)


def _run_certificate_line(r: Any, progress: Any) -> tuple[str, dict, dict | None]:
    """The line of :func:`run_certificate`, the state feedback's certificate, and the Kalman filter's."""
    from riplmi.rig.scenarios import loop_delay_bound

    progress.stage("certifying the sampled loop (the analysis LMI)")
    try:
        c = certified_gain(np.asarray(r.gain.get("F"), dtype=float), r.scenario)
    except _native.RiplmiError as e:
        return f"certificate of the loop: none ({e})", {"certified_h_s": None, "covered": False}, None
    # the input's delay: a command computed from the sample at t_k acts from t_k + latency + δ_k
    # (the sampling jitter moves the actuation instant) to the next one's, so h(t) <= T + latency
    # + jitter + the loop delays; the angles read δ late are the analysis's own jitter term
    own = loop_delay_bound(r.scenario, jitter=True)
    if c["loop"] is None:
        return ("certificate of the loop: none for this gain (the analysis LMI finds none even at h = 0)",
                {"certified_h_s": None, "covered": False}, None)
    covers = c["loop"] >= own
    state = {"certified_h_s": c["loop"], "covered": bool(covers), "order": c.get("order", 0)}
    kalman = None
    jit = f" with the angles up to {r.scenario.jitter * 1e6:g} us late" if r.scenario.jitter > 0 else ""
    line = (f"certificate of the loop (class {loop_class(c.get('order', 0))['label']}: any delay h(t) in [0, h], however fast it varies): "
            f"u = F x(t - h) "
            f"certified{jit} for h <= {c['loop'] * 1e3:.3g} ms; this loop has h <= {own * 1e3:.3g} ms: "
            f"{'covered' if covers else 'NOT covered'}")
    env = _run_envelope(r, own, progress)
    if env is not None:
        state["envelope"] = env
        line += (f"; from its start (the envelope, Jensen: {envelope.sector_text(env['sector'])} on the box it proves the state never leaves): covered"
                 if env["covered"] else f"; from its start: NOT covered ({env['note']})")
    if r.scenario.estimator == "kalman":
        progress.stage("certifying the loop through its observer (one LMI of side about 80)")
        try:
            F = np.asarray(r.gain.get("F"), dtype=float)
            k = kalman_covers(F, r.scenario)
            kalman = {"covered": bool(k["certified"])}
            if not k["certified"] and env is not None and env["covered"]:
                # from the start: the region the state loop's envelope proves, the first box tried
                progress.stage("certifying the loop through its observer from its start (the envelope)")
                ke = kalman_envelope(F, r.scenario, box=env["region"])
                kalman = {"covered": bool(ke["covered"]), "from_start": ke}
                line += (f"; through its observer: from its start covered ({envelope.sector_text(ke['sector'])})" if ke["covered"]
                         else "; through its observer: NOT covered, from its start neither")
            else:
                line += f"; through its observer: {'covered' if k['certified'] else 'NOT covered'}"
        except _native.RiplmiError as e:
            line += f"; through its observer: no certificate ({e})"
            kalman = {"covered": False, "note": str(e)}
    elif r.scenario.estimator != "ideal":
        line += f"; the {r.scenario.estimator} estimator is not in it"
    return line, state, kalman
