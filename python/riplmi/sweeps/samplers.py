"""Quasi-random sampling for sweeps: a scrambled Sobol sequence (``scipy.stats.qmc``).

A Sobol sequence fills the box more evenly than independent uniform draws: every
sub-box holds close to its share of points, so a pass/fail boundary that cuts the box is
resolved with fewer samples than Monte Carlo (its error falls roughly as ``1/n`` instead of
``1/sqrt(n)`` for smooth integrands such as a pass fraction over a smooth boundary). The
sequence is scrambled with the sweep's seed, so the same spec and seed give the same
samples on every machine.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["sobol"]


def sobol(ranges: dict[str, list[float]], n: int, seed: int, tau_grid: float) -> list[dict[str, float]]:
    """``n`` points of a scrambled Sobol sequence (seeded by ``seed``) scaled to the
    ``[lo, hi]`` of each axis of ``ranges``; ``tau`` rounded to ``tau_grid`` as in Monte Carlo.
    ``n`` need not be a power of two (the first ``n`` points of the sequence)."""
    from scipy.stats import qmc

    keys = list(ranges)
    eng = qmc.Sobol(d=len(keys), scramble=True, seed=np.random.default_rng(seed))
    with warnings.catch_warnings():
        # a count that is not a power of two loses some balance properties, not the sequence
        warnings.simplefilter("ignore", UserWarning)
        u = eng.random(n)
    lo = np.array([float(ranges[k][0]) for k in keys])
    hi = np.array([float(ranges[k][1]) for k in keys])
    pts = qmc.scale(u, lo, hi) if np.all(hi > lo) else lo + u * (hi - lo)
    out = []
    for row in pts:
        s = {k: float(v) for k, v in zip(keys, row)}
        if "tau" in s:
            s["tau"] = float(np.round(s["tau"] / tau_grid) * tau_grid)
        out.append(s)
    return out
