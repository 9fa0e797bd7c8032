"""Robustness sweeps: many closed-loop runs of one scenario over plant variants and the plant's
delay, stepped together by ``mujoco.batch.Batch`` with the batched Rust controller.

The batched loop is the loop of :mod:`riplmi.closed_loop` written for ``(nsim, ...)`` arrays:
the same delayed coupling, encoders, controller and stopping rules, and the same metrics
(computed online), so sample ``i`` reproduces the single run of its variant.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Sequence, TextIO

import numpy as np

from riplmi import closed_loop, metrics, plant
from riplmi._native import Controller, RiplmiError
from riplmi.scenarios import Scenario

__all__ = ["SweepSpec", "samples", "run_batch", "run_single", "AXES"]

#: Monte-Carlo draws of tau are rounded to this grid (the model's timestep), s.
TAU_GRID = 1e-3

#: Parameters a sweep may vary: RipVariant fields that keep the model's structure, and tau.
AXES = ("pendulum_mass_scale", "arm_inertia_scale", "play", "coulomb", "arm_damping", "pendulum_damping", "tau")


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: ``grid`` (every combination of the listed values) or ``monte-carlo`` (``samples``
    uniform draws on each ``[lo, hi]``, from ``seed``)."""

    scenario: str = "balance"
    method: str = "monte-carlo"
    samples: int = 64
    seed: int = 0
    duration: float | None = None
    ranges: dict[str, list[float]] | None = None
    grid: dict[str, list[float]] | None = None


def samples(spec: SweepSpec, seed: int | None = None) -> list[dict[str, float]]:
    """The parameter sets of a sweep."""
    if spec.method == "grid":
        g = spec.grid or {}
        keys = list(g)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(g[k] for k in keys))]
    rng = np.random.default_rng(spec.seed if seed is None else seed)
    r = spec.ranges or {}
    draws = {k: rng.uniform(lo, hi, spec.samples) for k, (lo, hi) in r.items()}
    if "tau" in draws:
        # the delay lives on the physics grid: draws are rounded to the 1 ms timestep
        draws["tau"] = np.round(draws["tau"] / TAU_GRID) * TAU_GRID
    return [{k: float(v[i]) for k, v in draws.items()} for i in range(spec.samples)]


def _split(sample: dict[str, float]) -> tuple[dict[str, float], float | None]:
    var = {k: v for k, v in sample.items() if k != "tau"}
    return var, sample.get("tau")


def run_single(sc: Scenario, sample: dict[str, float]) -> dict[str, Any]:
    """One sample by the single-run loop (the reference the batch reproduces)."""
    var, tau = _split(sample)
    r = closed_loop.run(sc.with_(variant={**sc.variant, **var}, tau=tau))
    return {**sample, "passed": r.passed, "reason": r.reason, **{k: r.metrics[k] for k in metrics_keys()}}


def metrics_keys() -> tuple[str, ...]:
    return ("settling_time", "max_abs_alpha", "max_abs_theta", "final_abs_alpha", "ise", "control_effort", "peak_abs_u")


def run_batch(sc: Scenario, sample_list: Sequence[dict[str, float]], *, nthread: int = 1,
              progress: TextIO | None = None) -> list[dict[str, Any]]:
    """Every sample of ``sample_list`` in one ``mujoco.batch.Batch`` (``nthread`` threads)."""
    from mujoco.batch import Batch

    nsim = len(sample_list)
    if nsim == 0:
        raise RiplmiError("sweep: no samples")
    models = []
    taus = []
    for s in sample_list:
        var, tau = _split(s)
        if var.get("play", sc.variant.get("play", plant.RipVariant().play)) <= 0:
            raise RiplmiError("sweep: play must stay > 0 in a batched sweep (play = 0 removes a hinge)")
        models.append(plant.load_rip(**{**sc.variant, **var})[0])
        taus.append(sc.tau if tau is None else tau)
    m0 = models[0]
    dt = m0.opt.timestep
    if sc.control_every != 1:
        raise RiplmiError("sweep: batched sweeps run the controller at the physics rate (control_every = 1)")
    d = np.array([int(round(t / dt)) for t in taus])
    if np.any(np.abs(d * dt - np.array(taus)) > 1e-9 * np.maximum(1.0, taus)):
        raise RiplmiError("sweep: tau must be a whole number of physics steps")
    F, ff, gain, _ = closed_loop.resolve_gain(sc, sc.tau)
    steps_m = int(round(sc.measurement_delay / dt))
    steps_a = int(round(sc.actuation_delay / dt))
    ctrl = Controller(np.ascontiguousarray(F, dtype=float), np.ascontiguousarray(ff, dtype=float),
                      saturation=float(m0.actuator_ctrlrange[0, 1]), measurement_delay_steps=steps_m,
                      actuation_delay_steps=steps_a, nsim=nsim)
    c = np.array([closed_loop.coupling_gain(m) for m in models])
    mo, p, a = plant._dofs(m0)
    v = plant.variant_of(m0)
    batch = Batch(m0, nsim, nthread)
    batch.set_models(models)
    qpos, qvel, ctrl_b, qfrc = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl"), batch.bind("qfrc_applied")
    x0 = np.array(sc.x0, dtype=float)
    qpos[:] = 0.0
    qvel[:] = 0.0
    qpos[:, a], qvel[:, a], qpos[:, mo], qvel[:, mo] = x0
    n = int(round(sc.duration / dt))
    L = int(d.max()) + 1
    s0 = ((x0[0] + x0[1]) + x0[2]) + x0[3]
    hist = np.full((L, nsim), s0)
    idx = np.arange(nsim)
    alive = np.ones(nsim, dtype=bool)
    reason = [""] * nsim
    stop = np.full(nsim, n)
    on_arm = v.arm_encoder == "arm"
    qa_counts, qt_counts = v.encoder_counts_pendulum, v.encoder_counts_arm
    quant = lambda ang, cnt: ang if cnt == 0 else np.floor(ang / (2 * math.pi / cnt) + 0.5) * (2 * math.pi / cnt)  # noqa: E731
    prev = None
    Y = np.zeros((nsim, 4))
    # online metrics, as metrics.compute on the recorded samples
    max_a = np.zeros(nsim)
    max_t = np.zeros(nsim)
    last_out = np.full(nsim, -1)
    tail_max = np.zeros(nsim)
    ise = np.zeros(nsim)
    effort = np.zeros(nsim)
    peak_u = np.zeros(nsim)
    a_prev = np.zeros(nsim)
    u_prev = np.zeros(nsim)
    final = np.zeros((nsim, 4))
    t_final = np.zeros(nsim)
    T_end = n * dt
    tail_thr = T_end - 0.1 * (T_end - 0.0)  # as metrics.compute: the last 10% of the run
    warn = batch.warning
    for k in range(n + 1):
        t = k * dt
        th = qpos[:, mo] + qpos[:, p]
        thd = qvel[:, mo] + qvel[:, p]
        al, ald = qpos[:, a].copy(), qvel[:, a].copy()
        hist[k % L] = ((al + ald) + th) + thd
        torque = c * hist[(k - d) % L, idx]
        qfrc[:] = 0.0
        qfrc[:, mo] = torque
        qfrc[:, p] = torque
        qa = quant(al, qa_counts)
        qt = quant(qpos[:, mo] + (qpos[:, p] if on_arm else 0.0), qt_counts)
        Y[:, 0], Y[:, 2] = qa, qt
        if v.ideal_velocity:
            Y[:, 1] = ald
            Y[:, 3] = qvel[:, mo] + (qvel[:, p] if on_arm else 0.0)
        else:
            if prev is None:
                va = vt = np.zeros(nsim)
            else:
                va, vt = (qa - prev[0]) / dt, (qt - prev[1]) / dt
            prev = (qa, qt)
            Y[:, 1], Y[:, 3] = va, vt
        U = ctrl.step_batch(Y)
        ctrl_b[:, 0] = U[:, 0]
        u = ctrl_b[:, 0].copy()
        # metrics of the live simulations at t_k
        live = alive
        max_a[live] = np.maximum(max_a[live], np.abs(al[live]))
        max_t[live] = np.maximum(max_t[live], np.abs(th[live]))
        last_out[live & (np.abs(al) > sc.settle_band)] = k
        if k > 0:
            ise[live] += 0.5 * (al[live] ** 2 + a_prev[live] ** 2) * dt
            effort[live] += 0.5 * (u[live] ** 2 + u_prev[live] ** 2) * dt
        peak_u[live] = np.maximum(peak_u[live], np.abs(u[live]))
        if t >= tail_thr:
            tail_max[live] = np.maximum(tail_max[live], np.abs(al[live]))
        a_prev, u_prev = al, u
        final[live] = np.column_stack([al, ald, th, thd])[live]
        t_final[live] = t
        bad = live & (~np.isfinite(((al + ald) + th) + thd) | (np.abs(al) > closed_loop.FALL_ANGLE))
        for i in np.nonzero(bad)[0]:
            alive[i] = False
            stop[i] = k
            reason[i] = (f"the pendulum fell: |alpha| > pi/2 at t = {t:.4g} s" if np.isfinite(al[i])
                         else f"non-finite state at t = {t:.4g} s")
        if k == n or not alive.any():
            break
        batch.step()
        if k % 50 == 49 and warn.any():
            for i in np.nonzero(alive & warn.any(axis=tuple(range(1, warn.ndim))))[0]:
                alive[i] = False
                stop[i] = k
                reason[i] = f"MuJoCo warning by t = {(k + 1) * dt:.4g} s"
        if progress is not None and k % 1000 == 0:
            progress.write(f"\rsweep: t = {t:6.2f} / {sc.duration:g} s, {int(alive.sum())} of {nsim} running")
            progress.flush()
    if progress is not None:
        progress.write("\n")
    out = []
    for i, smp in enumerate(sample_list):
        settling = 0.0 if last_out[i] < 0 else (None if last_out[i] >= stop[i] else float((last_out[i] + 1) * dt))
        m = {"settling_time": settling, "max_abs_alpha": float(max_a[i]), "max_abs_theta": float(max_t[i]),
             # a run stopped early has no tail of its own: its last |alpha| stands for it
             "final_abs_alpha": float(tail_max[i]) if not reason[i] else float(abs(final[i, 0])),
             "ise": float(ise[i]), "control_effort": float(effort[i]), "peak_abs_u": float(peak_u[i]),
             "final_state": final[i].tolist(), "t_final": float(t_final[i])}
        failed = metrics.check(m, sc.criteria)
        passed = not reason[i] and not failed
        out.append({**smp, "tau": float(taus[i]), "passed": passed,
                    "reason": reason[i] or ("all criteria held" if passed else "; ".join(failed)), **m})
    return out
