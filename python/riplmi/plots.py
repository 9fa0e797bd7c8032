"""Figures in the manner of the paper's Figures 1–7: states, outputs and control against time."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from riplmi.recording import check_writable
from riplmi.trajectory import Trajectory

__all__ = ["plot_trajectory", "plot_comparison", "outcome_text"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    check_writable(path)
    tmp = path + ".partial.png"
    fig.savefig(tmp, dpi=110, metadata={"Software": None})
    os.replace(tmp, path)


def outcome_text(m: dict) -> str:
    """The outcome of a run with its figure: ``converged (rate -0.59 /s)``, ``bounded (ultimate
    bound 0.109)``, ``diverged at t = 11.4 s`` or ``diverged (growing, rate +0.28 /s)``."""
    o = m.get("outcome")
    rate = m.get("envelope_rate")
    rate_txt = "" if rate is None else f"rate {rate:+.3g} /s"
    if o == "diverged":
        if m.get("t_diverged") is not None:
            return f"diverged at t = {m['t_diverged']:.3g} s"
        return f"diverged (growing, {rate_txt})"
    if o == "bounded":
        return f"bounded (ultimate bound {m['ultimate_bound']:.3g})"
    if o == "converged":
        return "converged (at the numerical floor)" if m.get("test") == "floor" else f"converged ({rate_txt})"
    return str(o)


def plot_trajectory(traj: Trajectory, path: str, *, title: str = "", state_names: Sequence[str] | None = None) -> None:
    """States, outputs and control of one run, one panel each, to a PNG file."""
    plt = _pyplot()
    names = list(state_names or [f"x{i + 1}" for i in range(traj.nstates)])
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i in range(traj.nstates):
        axes[0].plot(traj.time, traj.states[:, i], label=names[i])
    for i in range(traj.outputs.shape[1]):
        axes[1].plot(traj.time, traj.outputs[:, i], label=f"y{i + 1}")
    for i in range(traj.ninputs):
        axes[2].plot(traj.time, traj.inputs[:, i], label=f"u{i + 1}")
    for ax, lab in zip(axes, ("states", "outputs", "control")):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time (s)")
    m = traj.metrics
    fig.suptitle(f"{title}\n{outcome_text(m)}; max|u| = {m.get('max_abs_u', float('nan')):.3g}", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_comparison(
    trajs: Sequence[Trajectory], labels: Sequence[str], path: str, *, what: str = "states",
    title: str = "", names: Sequence[str] | None = None,
) -> None:
    """One panel per component of ``what`` (``states``, ``outputs``, ``inputs``), one line per run;
    each run's outcome in the legend and, in short, the title's second line."""
    plt = _pyplot()
    k = getattr(trajs[0], what).shape[1]
    fig, axes = plt.subplots(k, 1, figsize=(8, 1.9 * k + 1), sharex=True, squeeze=False)
    for tr, lab in zip(trajs, labels):
        data = getattr(tr, what)
        for i in range(k):
            axes[i, 0].plot(tr.time, data[:, i], label=f"{lab}: {outcome_text(tr.metrics)}")
    default = {"states": "x", "outputs": "y", "inputs": "u"}[what]
    for i in range(k):
        axes[i, 0].set_ylabel(names[i] if names else f"{default}{i + 1}")
        axes[i, 0].grid(True, alpha=0.3)
        # a diverging run would flatten the others: scale to the runs that stayed bounded
        bounded = [t for t in trajs if t.metrics.get("outcome") != "diverged"] or list(trajs)
        vals = np.concatenate([getattr(t, what)[:, i] for t in bounded])
        vals = vals[np.isfinite(vals)]
        if vals.size and len(bounded) < len(trajs):
            lo, hi = vals.min(), vals.max()
            pad = 0.1 * (hi - lo + 1e-9)
            axes[i, 0].set_ylim(lo - pad, hi + pad)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    outcomes = ", ".join(f"{lab.split(' ')[0]} {tr.metrics.get('outcome')}" for tr, lab in zip(trajs, labels))
    fig.suptitle(f"{title}\n{outcomes}" if outcomes else title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
