"""The main job: the MuJoCo pendulum in closed loop with the Rust LMI controller.

Per physics step: the delayed coupling of the paper's plant, a torque
``(A_p B_p − C_p²)/B_p · 1ᵀ x(t − τ)`` on the arm (by (9)), from a history of the true state
(``x(0)`` before ``t = 0``), held over the step at its mean by the trapezoid rule, applied as a generalised force on the arm's dofs (motor and play:
the arm angle is their sum), overwritten every step. At the control rate (a whole number of
physics steps a period): the encoders measure the angles (quantisation, noise, jitter), the Rust
loop controller (``riplmi._native.Controller``: the measurement delay line, the estimator of
:mod:`riplmi.estimator`, the law, the actuation delay line) computes ``u``, and ``u`` reaches the
actuator after the computation latency (whole physics steps), held until the next one. The run
stops early, with
``passed = False`` and the reason, on NaN, on a MuJoCo warning, or when the pendulum falls
(``|α| > π/2``). Same inputs give bit-identical trajectories.
"""

from __future__ import annotations

import functools
import math
import socket
import time as _time
from dataclasses import dataclass, field
from typing import Any, TextIO
from urllib.parse import urlparse

import numpy as np

from riplmi import metrics as _metrics
from riplmi import plant, scenarios
from riplmi._native import Controller, RiplmiError
from riplmi.plant import coupling_gain
from riplmi.scenarios import Scenario

__all__ = ["RunResult", "run", "coupling_gain", "check_connect", "resolve_gain"]

FALL_ANGLE = math.pi / 2


@dataclass(frozen=True)
class RunResult:
    """A closed-loop run.

    Attributes
    ----------
    time : ndarray, shape (N,)
    states : ndarray, shape (N, 4)
        True ``[α, α̇, θ, θ̇]`` at the physics rate.
    measured : ndarray, shape (N, 4)
        What the controller was last given (after encoders and measurement delay line input).
    inputs : ndarray, shape (N, 1)
        ``u`` applied.
    coupling : ndarray, shape (N,)
        The delayed coupling torque on the arm (N m).
    play_angle : ndarray, shape (N,)
        Arm minus motor angle (rad).
    lyapunov : ndarray or None
        ``V(t)`` of the controller's verified certificate.
    metrics : dict
    passed : bool
        The scenario's criteria held and the run completed.
    reason : str
    """

    scenario: Scenario
    time: np.ndarray
    states: np.ndarray
    measured: np.ndarray
    inputs: np.ndarray
    coupling: np.ndarray
    play_angle: np.ndarray
    lyapunov: np.ndarray | None
    metrics: dict[str, Any]
    passed: bool
    reason: str
    gain: dict[str, Any] = field(default_factory=dict)
    poses: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Metrics, ``passed`` and the reason, as JSON-ready data."""
        return {"scenario": self.scenario.name, "passed": self.passed, "reason": self.reason,
                "expect": self.scenario.expect, **self.metrics, "controller": self.gain}


def check_connect(addr: str, timeout: float = 1.0) -> str:
    """The gRPC URL of a viewer at ``addr`` (``host:port`` or a ``rerun+http://`` URL), after
    checking that something listens there; a one-line error otherwise."""
    url = addr if "://" in addr else f"rerun+http://{addr}/proxy"
    u = urlparse(url.replace("rerun+", "", 1))
    host, port = u.hostname, u.port or 9876
    if not host:
        raise RiplmiError(f"--connect: cannot parse address {addr!r}")
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as e:
        raise RiplmiError(f"--connect: no viewer at {host}:{port}: {e.strerror or e}") from None
    return url


def resolve_gain(sc: Scenario, tau: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any], Any]:
    """The scenario's gain ``F``, its ``B⁺ f(0)``, a description, and the certificate's matrices
    (``P``, ``P1``, ``R``) when it was synthesised and verified. A design is computed once per
    process for its inputs (controller, design system, ``ℓ``, ``τ``, and a gain file's contents
    by its modification time); callers get copies."""
    import copy
    import os

    stamp = os.stat(sc.controller).st_mtime_ns if os.path.isfile(sc.controller) else None
    got = _resolve_gain(sc.controller, sc.design_system, float(sc.lipschitz), float(tau), stamp)
    return copy.deepcopy(got)


@functools.lru_cache(maxsize=64)
def _resolve_gain(spec: str, design_system: str, lipschitz: float, tau: float, _stamp: Any):
    from riplmi import controller, systems

    if design_system == "rip-mujoco":
        design = systems.get(design_system, lipschitz=lipschitz, tau=tau)
    else:
        design = systems.resolve(design_system, tau=tau)
    if spec == "paper":
        p = controller.printed("rip-paper")
        return p["F"], np.zeros(1), {"source": "paper", "F": p["F"].tolist()}, None
    g = controller.resolve(spec, design)
    info = {"source": g.source, "F": g.F.tolist(), "design_system": design.name}
    if g.synthesis is not None:
        info.update(status=g.synthesis.status, claim=g.synthesis.claim)
    return g.F, g.feedforward, info, g.functional


def check_entry(sc: Scenario, *, save: Any, spawn: Any, connect: Any, progress: Any, stream_every: Any) -> None:
    """Everything :func:`run` is given, checked before any work: the outputs, and the sizes (the
    run's physics steps and the delay histories against ``MAX_RUN_STEPS``, the loop's delay lines
    against ``MAX_DELAY_STEPS``), with the timing on the physics grid (:func:`loop_steps`)."""
    from riplmi import checks
    from riplmi.plant import RipVariant

    if save is not None:
        checks.out_file("--save", save, (".rrd",))
    checks.flag("spawn", spawn)
    if connect is not None:
        checks.string("--connect", connect)
        if spawn:
            raise RiplmiError("--spawn and --connect exclude each other")
    if progress is not None and not callable(getattr(progress, "write", None)):
        raise RiplmiError(f"progress: must be a text stream (with write), got {type(progress).__name__}")
    checks.number("stream_every", stream_every, gt=0.0)
    dt = float(RipVariant(**sc.variant).timestep)
    for field, seconds in (("duration", sc.duration), ("tau", sc.tau)):
        checks.require(field, seconds / dt, "MAX_RUN_STEPS", f"{seconds:g} s at the physics timestep {dt:g} s: physics steps")
    steps = loop_steps(sc, dt)
    for field in ("measurement_delay", "actuation_delay"):
        checks.require(field, steps[field], "MAX_DELAY_STEPS", "control periods of delay:")
        checks.require(field, steps[field] * steps["period"], "MAX_RUN_STEPS", "physics steps of delay:")


def loop_steps(sc: Scenario, dt: float) -> dict[str, int]:
    """The loop's timing in whole steps: the control period and the latency in physics steps of
    ``dt``, the measurement and actuation delays in control periods; a one-line error naming the
    field that is not a whole number of them."""
    period = 1.0 / sc.control_rate
    if period < dt * (1 - 1e-9):
        raise RiplmiError(f"control_rate: {sc.control_rate:g} Hz is faster than the physics rate {1 / dt:g} Hz")
    out = {}
    for name, value, unit, what in (("period", period, dt, "physics"), ("latency", sc.latency, dt, "physics"),
                                    ("tau", sc.tau, dt, "physics"), ("measurement_delay", sc.measurement_delay, period, "control"),
                                    ("actuation_delay", sc.actuation_delay, period, "control")):
        k = round(value / unit)
        if abs(k * unit - value) > 1e-9 * max(1.0, value):
            if name == "period":
                raise RiplmiError(f"control_rate: {sc.control_rate:g} Hz (a period of {value:g} s) is not a whole number "
                                  f"of physics steps of {unit:g} s")
            raise RiplmiError(f"{name}: {value:g} s is not a whole number of {what} steps of {unit:g} s")
        out[name] = int(k)
    return out


def loop_estimator(sc: Scenario, model, period: float, gain: np.ndarray):
    """The scenario's native estimator for the RIP's encoders at the control ``period``."""
    from riplmi import estimator, systems

    v = plant.variant_of(model)
    design = None
    if sc.estimator == "kalman":
        design = systems.get(sc.design_system, lipschitz=sc.lipschitz, tau=sc.tau) if sc.design_system == "rip-mujoco" \
            else systems.resolve(sc.design_system, tau=sc.tau)
    return estimator.build(sc.estimator, period=period, bandwidth=sc.estimator_bandwidth, system=design, tau=sc.tau,
                           counts=(v.encoder_counts_pendulum, v.encoder_counts_arm), noise=sc.sensor_noise,
                           process_noise=sc.process_noise, observer_speed=sc.observer_speed, gain=gain)


def _lyapunov(time: np.ndarray, X: np.ndarray, tau: float, fun: dict[str, np.ndarray] | None) -> np.ndarray | None:
    """``V = xᵀPx + ∫_{t−τ}^{t} xᵀP1x ds (+ τ ∫∫ ẋᵀRẋ)`` on the run's samples (x(0) before 0)."""
    if fun is None:
        return None
    dt = time[1] - time[0] if len(time) > 1 else 1.0
    d = int(round(tau / dt))
    quad = lambda M, Y: np.einsum("ij,jk,ik->i", Y, M, Y)  # noqa: E731
    g = quad(fun["P1"], X)
    # window integral by cumulative trapezoids, the constant history before 0
    G = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * dt)])
    k = np.arange(len(g))
    lo = k - d
    inside = np.where(lo >= 0, G - G[np.maximum(lo, 0)], G + (-lo) * dt * g[0])
    V = quad(fun["P"], X) + (inside if d > 0 else 0.0)
    if "R" in fun and d > 0:
        Xd = np.gradient(X, dt, axis=0)
        h = quad(fun["R"], Xd)
        w = np.zeros_like(h)
        for i in range(len(h)):  # τ ∫_{t−τ}^{t} (s − t + τ) h(s) ds, the history's ẋ = 0
            j0 = max(0, i - d)
            s = time[j0:i + 1] - (time[i] - tau)
            y = s * h[j0:i + 1]
            w[i] = tau * dt * (y.sum() - 0.5 * (y[0] + y[-1])) if i > j0 else 0.0
        V = V + w
    return V


def run(
    scenario: str | Scenario = "balance",
    *,
    tau: float | None = None,
    measurement_delay: float | None = None,
    actuation_delay: float | None = None,
    duration: float | None = None,
    save: str | None = None,
    spawn: bool = False,
    connect: str | None = None,
    gain_file: str | None = None,
    progress: TextIO | None = None,
    stream_every: float = 0.25,
    **changes: Any,
) -> RunResult:
    """Run a scenario of the MuJoCo pendulum in closed loop.

    Parameters
    ----------
    scenario : str or Scenario
        A name of :func:`riplmi.scenarios.names` or a :class:`Scenario`.
    tau, measurement_delay, actuation_delay, duration : float, optional
        Override the scenario's (seconds).
    save : str, optional
        Write a Rerun recording there.
    spawn, connect : optional
        Stream to a new viewer, or to one at ``connect`` (``host:port`` or a URL).
    gain_file : str, optional
        A TOML/JSON file with ``F``, instead of the scenario's controller.
    **changes
        Other fields of :class:`Scenario` to override (``control_rate``, ``estimator``,
        ``latency``, ``jitter``, ``sensor_noise``, ``seed``, ...), and ``timestep`` for the
        plant's physics timestep (a variant field).
    """
    import mujoco

    if not isinstance(scenario, (str, Scenario)):
        raise RiplmiError(f"scenario: must be a scenario name or a Scenario, got {type(scenario).__name__}")
    sc = scenarios.get(scenario) if isinstance(scenario, str) else scenario
    timestep = changes.pop("timestep", None)
    unknown = [k for k in changes if k not in scenarios.FIELDS or k == "name"]
    if unknown:
        raise RiplmiError(f"{unknown[0]}: not a scenario field")
    if timestep is not None:
        changes["variant"] = {**sc.variant, "timestep": timestep}
    sc = sc.with_(tau=tau, measurement_delay=measurement_delay, actuation_delay=actuation_delay, duration=duration,
                  controller=gain_file, **changes)
    from riplmi import recording

    check_entry(sc, save=save, spawn=spawn, connect=connect, progress=progress, stream_every=stream_every)
    if save:
        recording.check_writable(save)
    url = check_connect(connect) if connect is not None else None
    model, data = plant.load_rip(**sc.variant)
    dt = model.opt.timestep
    steps = loop_steps(sc, dt)
    dt_c = steps["period"] * dt
    F, ff, gain_info, fun = resolve_gain(sc, sc.tau)
    ctrl = Controller(np.ascontiguousarray(F, dtype=float), np.ascontiguousarray(ff, dtype=float),
                      saturation=float(model.actuator_ctrlrange[0, 1]),
                      measurement_delay_steps=steps["measurement_delay"], actuation_delay_steps=steps["actuation_delay"],
                      estimator=loop_estimator(sc, model, dt_c, F))
    friction = plant.Friction(model, data)
    enc = plant.Encoders(model, noise=sc.sensor_noise, jitter=sc.jitter, seed=sc.seed, rates=sc.estimator == "ideal")
    c = coupling_gain(model)
    mo, p, a = plant._dofs(model)
    x0 = np.array(sc.x0, dtype=float)
    plant.set_state(model, data, x0)
    n = int(round(sc.duration / dt))
    d_tau = steps["tau"]
    hist = np.full(d_tau + 1, float(x0.sum()))  # 1ᵀ x at the physics grid, x(0) before 0
    T = np.empty(n + 1)
    X = np.empty((n + 1, 4))
    Y = np.empty((n + 1, 4))
    U = np.empty((n + 1, 1))
    Cp = np.empty(n + 1)
    PL = np.empty(n + 1)
    pose_every = max(1, int(round(0.01 / dt)))
    arm_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm")
    pend_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pendulum")
    poses: dict[str, list] = {"time": [], "arm_pos": [], "arm_quat": [], "pendulum_pos": [], "pendulum_quat": []}
    rec = None
    if save or spawn or url:
        rec = recording.RipStream(sc, save=save, spawn=spawn, url=url, gain=gain_info)
    u = np.zeros(1)
    y = np.zeros(enc.noutputs)
    every, lat = steps["period"], steps["latency"]
    due = -1  # the physics step at which the last command reaches the actuator
    seen = np.zeros(4)  # what the law saw: the encoders' output through the measurement delay line
    reason = ""
    stop = n
    sent = 0
    # a live viewer gets chunks while it runs; a file alone gets the run in one piece at the end
    chunk = max(1, int(round(stream_every / dt))) if (spawn or url) else n + 2
    wall = _time.perf_counter()
    qpos, qvel, qfrc = data.qpos, data.qvel, data.qfrc_applied
    warn = data.warning.number  # a live view of the warning counters
    try:
        for k in range(n + 1):
            # the true state, its history, the delayed coupling on the arm
            th = qpos[mo] + (qpos[p] if p is not None else 0.0)
            thd = qvel[mo] + (qvel[p] if p is not None else 0.0)
            x = (qpos[a], qvel[a], th, thd)
            hist[k % (d_tau + 1)] = x[0] + x[1] + x[2] + x[3]
            # slot (k + 1) mod (d + 1) holds 1ᵀx(t − τ), written d steps ago (or x(0) still), and
            # slot (k + 2) mod (d + 1) the sample after it: the torque held over the step is their
            # mean, the trapezoid of 1ᵀx(s − τ) over [t, t + dt] (second order in dt; the value at
            # t alone would be first order). With τ = 0 only x(t) is known: the value at t.
            delayed = hist[(k + 1) % (d_tau + 1)] if d_tau == 0 else \
                0.5 * (hist[(k + 1) % (d_tau + 1)] + hist[(k + 2) % (d_tau + 1)])
            torque = c * delayed
            qfrc[:] = 0.0
            qfrc[mo] = torque
            if p is not None:
                qfrc[p] = torque
            if k % every == 0:
                enc.measure_into(data, y)
                ctrl.step_into(y, u, 0, seen)
                due = k + lat
            if k == due:
                data.ctrl[0] = u[0]
            T[k] = k * dt
            X[k] = x
            Y[k] = seen
            U[k] = data.ctrl[0]
            Cp[k] = torque
            PL[k] = qpos[p] if p is not None else 0.0
            if rec is not None and k % pose_every == 0:
                poses["time"].append(k * dt)
                poses["arm_pos"].append(data.xpos[arm_id].copy())
                poses["arm_quat"].append(data.xquat[arm_id].copy())
                poses["pendulum_pos"].append(data.xpos[pend_id].copy())
                poses["pendulum_quat"].append(data.xquat[pend_id].copy())
            if not math.isfinite(x[0] + x[1] + x[2] + x[3]):
                reason, stop = f"non-finite state at t = {k * dt:.4g} s", k
                break
            if abs(x[0]) > FALL_ANGLE:
                reason, stop = f"the pendulum fell: |alpha| > pi/2 at t = {k * dt:.4g} s", k
                break
            if k == n:
                break
            friction.update()
            mujoco.mj_step(model, data)
            if k % 50 == 49 and warn.any():  # checked every 50 steps: a cheap view, still early
                warned = [mujoco.mjtWarning(i).name for i, w in enumerate(data.warning) if w.number]
                reason, stop = f"MuJoCo warning {', '.join(warned)} by t = {(k + 1) * dt:.4g} s", k
                break
            if rec is not None and (k + 1) % chunk == 0:
                rec.send(T[sent:k + 1], X[sent:k + 1], Y[sent:k + 1], U[sent:k + 1], Cp[sent:k + 1], PL[sent:k + 1])
                sent = k + 1
            if progress is not None and k % 1000 == 0:
                progress.write(f"\rrun {sc.name}: t = {k * dt:6.2f} / {sc.duration:g} s")
                progress.flush()
    except KeyboardInterrupt:
        reason, stop = f"interrupted at t = {k * dt:.4g} s", max(k - 1, 0)
        if rec is not None:
            rec.send(T[sent:stop + 1], X[sent:stop + 1], Y[sent:stop + 1], U[sent:stop + 1], Cp[sent:stop + 1], PL[sent:stop + 1])
            rec.close()
        raise
    if progress is not None:
        progress.write("\n")
    sl = slice(0, stop + 1)
    T, X, Y, U, Cp, PL = T[sl], X[sl], Y[sl], U[sl], Cp[sl], PL[sl]
    V = _lyapunov(T, X, sc.tau, fun)
    m = _metrics.compute(T, X, U, settle_band=sc.settle_band, transient=sc.transient,
                         u_max=float(model.actuator_ctrlrange[0, 1]))
    m["wall_time_s"] = _time.perf_counter() - wall
    failed = _metrics.check(m, sc.criteria)
    completed = not reason
    passed = completed and not failed
    if not reason:
        reason = "all criteria held" if passed else "; ".join(failed)
    m["failed_criteria"] = failed
    P = {k: np.array(v) for k, v in poses.items()}
    result = RunResult(scenario=sc, time=T, states=X, measured=Y, inputs=U, coupling=Cp, play_angle=PL, lyapunov=V,
                       metrics=m, passed=passed, reason=reason, gain=gain_info, poses=P)
    if rec is not None:
        rec.send(T[sent:], X[sent:], Y[sent:], U[sent:], Cp[sent:], PL[sent:])
        rec.finish(result)
    return result
