"""Benchmarks that print figures (never timed tests).

``synth``: the same ``di`` problems (both stages) solved end to end by riplmi (Rust: modelling,
Clarabel, verification) and by CVXPY + Clarabel (modelling and solve only), in one run.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import Any, TextIO

import numpy as np

from riplmi import systems
from riplmi.synthesis import synthesize

__all__ = ["di_cvxpy", "synth"]


def di_cvxpy(sys_: Any, *, margin: float = 1e-3, moderate_gain: bool = True) -> dict[str, Any]:
    """The corrected delay-independent LMI of ERRATA §3 written in CVXPY, solved by Clarabel.

    The same two stages as riplmi: feasibility with ``Q ⪰ I``, then ``min κ`` with
    ``[κI, Y; Yᵀ, κI] ⪰ 0``. Returns ``status`` (CVXPY's, of the last stage) and ``kappa``,
    ``F`` when solved.
    """
    import cvxpy as cp

    A, A1, B, L, G = sys_.A, sys_.A1, sys_.B, sys_.L, sys_.G
    DA, EA, DB, EB = sys_.DA, sys_.EA, sys_.DB, sys_.EB
    n, m, q = A.shape[0], B.shape[1], G.shape[1]

    def problem(stage2: bool):
        Q = cp.Variable((n, n), symmetric=True)
        H = cp.Variable((n, n), symmetric=True)
        Y = cp.Variable((m, n))
        eta = cp.Variable()
        Phi = A @ Q + Q @ A.T + B @ Y + Y.T @ B.T + H
        row = [None, A1 @ Q, eta * G, Q @ L.T]
        diag = [-H, -eta * np.eye(q), -eta * np.eye(n)]
        if DA.size:
            mua = cp.Variable()
            Phi = Phi + mua * (DA @ DA.T)
            row.append(Q @ EA.T)
            diag.append(-mua * np.eye(EA.shape[0]))
        if DB.size:
            mub = cp.Variable()
            Phi = Phi + mub * (DB @ DB.T)
            row.append(Y.T @ EB.T)
            diag.append(-mub * np.eye(EB.shape[0]))
        row[0] = Phi
        k = len(row)
        sizes = [n] + [d.shape[0] for d in diag]
        blocks = [[None] * k for _ in range(k)]
        for j in range(k):
            blocks[0][j] = row[j]
            blocks[j][0] = row[j].T
        for i, d in enumerate(diag, start=1):
            blocks[i][i] = d
        for i in range(k):
            for j in range(k):
                if blocks[i][j] is None:
                    blocks[i][j] = np.zeros((sizes[i], sizes[j]))
        M = cp.bmat(blocks)
        N = M.shape[0]
        cons = [(M + M.T) / 2 << -margin * np.eye(N), Q >> np.eye(n)]
        obj = cp.Minimize(0)
        kappa = None
        if stage2:
            kappa = cp.Variable()
            K = cp.bmat([[kappa * np.eye(m), Y], [Y.T, kappa * np.eye(n)]])
            cons.append((K + K.T) / 2 >> 0)
            obj = cp.Minimize(kappa)
        return cp.Problem(obj, cons), Q, Y, kappa

    p, Q, Y, kappa = problem(False)
    p.solve(solver=cp.CLARABEL)
    out: dict[str, Any] = {"status": p.status}
    if p.status == "optimal" and moderate_gain:
        p, Q, Y, kappa = problem(True)
        p.solve(solver=cp.CLARABEL)
        out["status"] = p.status
        if p.status == "optimal":
            out["kappa"] = float(kappa.value)
            out["F"] = Y.value @ np.linalg.inv(Q.value)
    return out


def _median_time(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synth(*, repeat: int = 20, out: TextIO = sys.stdout) -> int:
    """Time ``di`` on example-a and rip-linearized, riplmi against CVXPY + Clarabel."""
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        out.write("bench synth needs cvxpy (pip install cvxpy)\n")
        return 2
    cases = [("example-a", systems.get("example-a")), ("rip-linearized", systems.get("rip-linearized"))]
    out.write(f"di synthesis, both stages, median of {repeat} runs (riplmi includes verification)\n")
    out.write(f"{'system':<16}{'riplmi ms':>12}{'cvxpy ms':>12}{'ratio':>10}\n")
    for name, s in cases:
        synthesize(s, "di")
        di_cvxpy(s)
        t_r = _median_time(lambda: synthesize(s, "di"), repeat)
        t_c = _median_time(lambda: di_cvxpy(s), max(3, repeat // 4))
        out.write(f"{name:<16}{t_r * 1e3:>12.2f}{t_c * 1e3:>12.1f}{t_c / t_r:>9.1f}x\n")
    return 0
