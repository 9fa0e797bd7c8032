"""``riplmi reproduce``: the paper's Examples A and B, simulated as printed, with the printed gains
and with our ``di``/``dd`` gains; figures in the manner of Figures 1–7, Rerun recordings, and
``report.md`` + ``report.json`` with the results and the consistency checks of the printed
matrices (docs/paper.md §7).

Everything is written to a temporary folder beside ``DIR`` and moved into place at the end, so
an interrupted run leaves no half-written report.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from riplmi.design import controller
from riplmi.design import systems
from riplmi.review.plots import plot_comparison
from riplmi.review.recording import record
from riplmi.loop.simulation import simulate
from riplmi.design.synthesis import synthesize

__all__ = ["reproduce", "consistency_checks", "SCENARIOS"]

DT = 1e-3
RECORD_EVERY = 10
RIP_NAMES = ["alpha", "alpha_dot", "theta", "theta_dot"]
RIP_UNITS = ["rad", "rad/s", "rad", "rad/s"]
OUTCOMES = ("converged", "bounded", "diverged")
OUTCOME_DEFINITION = (
    "Outcomes (the same in `simulate`, `reproduce` and `validate`): the last half of the run is split "
    "into 4 windows and the envelope is the largest ‖x‖ in each. `diverged`: ‖x‖ passed the divergence "
    "bound, or the envelope grew by at least 1/0.9 from every window to the next. `converged`: the last "
    "window's envelope is at most the method's numerical floor (dt times the jump of a discontinuous f, "
    "plus round-off of the terms that cancel at x = 0 over the run), or the envelope shrank to at most "
    "0.9 of the previous window's in every window. `bounded`: neither; the ultimate bound is the largest "
    "‖x‖ over the last quarter. The envelope rate is ln(last window / first window) over the time between them."
)


@dataclass(frozen=True)
class Scenario:
    """One of the paper's simulations."""

    key: str
    example: str
    plant: str
    x0: tuple[float, ...]
    uncertainty_scale: float
    t_end: float
    design: str
    text: str


SCENARIOS = [
    Scenario("a1", "A", "example-a", (10.0, 4.0, -6.0), 1.0, 20.0, "example-a",
             "Example A, x(0) = [10, 4, -6], uncertainty of (8) (Figures 1-2)"),
    Scenario("a2", "A", "example-a", (-5.0, 8.0, 4.0), 10.0, 20.0, "example-a",
             "Example A, x(0) = [-5, 8, 4], uncertainty x10 (Figures 3-4)"),
    Scenario("b1", "B", "rip-paper", (math.pi, -1.0, -4.0, 2.0), 0.0, 20.0, "rip-linearized",
             "RIP (12), x(0) = [pi, -1, -4, 2] (Figures 6-7)"),
    Scenario("b2", "B", "rip-paper", (0.1, 0.0, 0.0, 0.0), 0.0, 20.0, "rip-linearized",
             "RIP (12), small tilt x(0) = [0.1, 0, 0, 0]"),
    Scenario("b3", "B", "rip-paper", (0.3, 0.0, 0.0, 0.0), 0.0, 20.0, "rip-linearized",
             "RIP (12), tilt x(0) = [0.3, 0, 0, 0]"),
]


def _sym_err(M: np.ndarray) -> tuple[float, list[int]]:
    D = np.abs(M - M.T)
    i, j = np.unravel_index(int(np.argmax(D)), D.shape)
    return float(D[i, j]), [int(i) + 1, int(j) + 1]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def consistency_checks() -> list[dict[str, Any]]:
    """Symmetry, definiteness and ``P1 = P H P`` of the printed matrices (docs/paper.md, "The
    printed results are not self-consistent")."""
    checks: list[dict[str, Any]] = []
    for example, name in (("A", "example-a"), ("B", "rip-paper")):
        p = controller.printed(name)
        assert p is not None
        P, H, P1 = p["P"], p["H"], p["P1"]
        err, where = _sym_err(P)
        checks.append({"example": example, "check": "P symmetric", "holds": err == 0.0,
                       "value": err, "detail": f"largest |P - P^T| = {err:.4g} at {where}"})
        for label, M in (("H", H), ("P1", P1), ("P", (P + P.T) / 2)):
            e = float(np.linalg.eigvalsh((M + M.T) / 2).min())
            checks.append({"example": example, "check": f"{label} positive definite", "holds": e > 0,
                           "value": e, "detail": f"smallest eigenvalue {e:.4g}"})
        if err == 0.0:
            r = _rel(P @ H @ P, P1)
            checks.append({"example": example, "check": "P1 = P H P", "holds": r < 5e-3, "value": r,
                           "detail": f"relative residual {r:.3g} (printed to 3-4 digits: below 5e-3 would be agreement)"})
        else:
            # which of the two asymmetric entries is the typo: try each symmetrisation
            i, j = where[0] - 1, where[1] - 1
            for v in (P[i, j], P[j, i]):
                Ps = P.copy()
                Ps[i, j] = Ps[j, i] = v
                r = _rel(Ps @ H @ Ps, P1)
                checks.append({"example": example, "check": f"P1 = P H P with P({i + 1},{j + 1}) = P({j + 1},{i + 1}) = {v}",
                               "holds": r < 5e-3, "value": r, "detail": f"relative residual {r:.3g}"})
    return checks


def _lmi_rows(design: str, scale: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    opts = {"uncertainty_scale": scale} if design == "example-a" else {}
    sys_ = systems.get(design, **opts)
    for method in ("paper", "di", "dd"):
        s = synthesize(sys_, method)
        out[method] = {"status": s.status, "reason": s.reason, "claim": s.claim,
                       "verification": s.verification, "F": None if s.F is None else s.F.tolist()}
    return out


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def reproduce(out_dir: str, *, progress: TextIO | None = None) -> str:
    """Run every scenario with every controller; write the report to ``out_dir``.

    Returns a one-paragraph summary.
    """
    return write_atomically(out_dir, lambda d: _reproduce_into(d, progress))


def write_atomically(out_dir: str, build: Any) -> Any:
    """Run ``build(tmp)`` in a temporary folder beside ``out_dir`` and move what it wrote into
    ``out_dir`` only when it returns (one implementation: :func:`riplmi._util.outdir.write_atomically`,
    with its lock and the directory's mode kept)."""
    from riplmi._util import outdir

    return outdir.write_atomically(out_dir, build)


def _reproduce_into(d: str, progress: TextIO | None) -> str:
    os.makedirs(os.path.join(d, "recordings"))
    runs: list[dict[str, Any]] = []
    figures: dict[str, list[str]] = {}
    gains: dict[tuple[str, float, str], Any] = {}
    for sc in SCENARIOS:
        plant = systems.get(sc.plant, uncertainty_scale=sc.uncertainty_scale) if sc.plant == "example-a" else systems.get(sc.plant)
        trajs, labels = [], []
        for ctrl in ("paper", "di", "dd"):
            if progress:
                progress.write(f"reproduce: {sc.key} {ctrl}\n")
            row: dict[str, Any] = {"scenario": sc.key, "text": sc.text, "controller": ctrl}
            designs = [(sc.design, sc.uncertainty_scale)]
            if sc.design == "example-a" and sc.uncertainty_scale != 1.0 and ctrl != "paper":
                # no certificate exists at this scale: also try the design for the nominal scale
                designs.append((sc.design, 1.0))
            gain = None
            for design, scale in ([(None, None)] if ctrl == "paper" else designs):
                if ctrl == "paper":
                    gain = controller.resolve("paper", plant)
                    break
                key = (design, scale, ctrl)
                if key not in gains:
                    dsys = systems.get(design, uncertainty_scale=scale) if design == "example-a" else systems.get(design)
                    try:
                        gains[key] = controller.resolve(ctrl, plant, synthesis_system=dsys)
                    except controller.NoController as e:
                        gains[key] = e
                g = gains[key]
                if isinstance(g, controller.NoController):
                    row.setdefault("synthesis", []).append(
                        {"design": design, "uncertainty_scale": scale, "status": g.synthesis.status, "reason": g.synthesis.reason})
                    continue
                gain = g
                row["design"] = {"system": design, "uncertainty_scale": scale}
                break
            if gain is None:
                row["simulated"] = False
                runs.append(row)
                continue
            tr = simulate(plant, gain, sc.x0, dt=DT, t_end=sc.t_end, record_every=RECORD_EVERY, divergence_bound=1e4)
            label = ctrl if ctrl == "paper" else f"{ctrl} (designed on {row['design']['system']}" + (f", uncertainty x{row['design']['uncertainty_scale']:g})" if row['design']['system'] == 'example-a' else ")")
            row.update(simulated=True, label=label, metrics=tr.metrics)
            name = f"{sc.key}_{ctrl}"
            record(tr, os.path.join(d, "recordings", f"{name}.rrd"), title=f"{sc.text}: {label}",
                   state_names=RIP_NAMES if sc.example == "B" else None)
            row["recording"] = f"recordings/{name}.rrd"
            trajs.append(tr)
            labels.append(label)
            runs.append(row)
        names = RIP_NAMES if sc.example == "B" else None
        # units: the pendulum's angles and rates; Example A is dimensionless, and so are both
        # plants' inputs (the paper gives u no unit)
        units = {"states": RIP_UNITS if sc.example == "B" else None, "outputs": ["rad"] if sc.example == "B" else None}
        figs = []
        kinds = [("states", "states"), ("outputs", "outputs"), ("inputs", "control")]
        if any(t.lyapunov is not None for t in trajs):
            kinds.append(("lyapunov", "lyapunov"))
        for what, title in kinds:
            f = f"{sc.key}_{title}.png"
            plot_comparison(trajs, labels, os.path.join(d, f), what=what, title=f"{sc.text}: {title}",
                            names=names if what == "states" else None, units=units.get(what))
            figs.append(f)
        figures[sc.key] = figs
    checks = consistency_checks()
    lmi = {"A (x1)": _lmi_rows("example-a", 1.0), "A (x10)": _lmi_rows("example-a", 10.0),
           "B (rip-paper)": _lmi_rows("rip-paper", 0.0), "B (rip-linearized)": _lmi_rows("rip-linearized", 0.0)}
    import riplmi._native as _native

    spectra = {}
    for name in ("example-a", "rip-paper"):
        s = systems.get(name)
        spectra[name] = _native.closed_loop_abscissa(s, np.zeros((s.ninputs, s.nstates)))
    from riplmi.review.recording import versions

    data = {"runs": runs, "consistency_checks": checks, "lmi": lmi, "figures": figures,
            "open_loop_spectral_abscissa": spectra, "dt": DT, "versions": versions()}
    with open(os.path.join(d, "report.json"), "w") as fh:
        json.dump(jsonable(data), fh, indent=1, allow_nan=False)
    md = _markdown(data)
    with open(os.path.join(d, "report.md"), "w") as fh:
        fh.write(md)
    sim = [r for r in runs if r.get("simulated")]
    counts = ", ".join(f"{sum(r['metrics']['outcome'] == o for r in sim)} {o}" for o in OUTCOMES)
    return (f"reproduce: {len(sim)} runs: {counts}; "
            f"{sum(not c['holds'] for c in checks)} of {len(checks)} consistency checks of the printed matrices fail; "
            f"report in report.md")


def jsonable(o: Any) -> Any:
    """Plain JSON data: arrays and numpy scalars as Python values, non-finite floats as null."""
    if isinstance(o, (np.floating, np.integer)):
        return jsonable(o.item())
    if isinstance(o, dict):
        return {k: jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _cell(v: Any) -> str:
    """Text for a Markdown table cell: ``|`` escaped (``|P - P^T|`` would end the cell), line
    breaks as spaces."""
    return " ".join(str(v).split()).replace("|", "\\|")


def _markdown(data: dict[str, Any]) -> str:
    v = data.get("versions", {})
    L: list[str] = ["# Reproduction of the paper's examples", "",
                    f"riplmi {v.get('riplmi', '?')}, MuJoCo {v.get('mujoco', '?')}, Rerun {v.get('rerun', '?')}. "
                    "The paper's equations, the errors in it that the suite relies on and the numbers it checks: "
                    "`docs/paper.md` of the riplmi repository.", ""]
    L += ["Simulated exactly as printed: RK4 by the method of steps, dt = %g s, Hermite interpolation of the "
          "delayed state, constant history x(t) = x(0) for t < 0, time-varying uncertainty dA sin 3t, "
          "dB cos 2t (scaled), sgn(0) = 0. A run stops when ‖x‖ passes 1e4. The RIP runs simulate (12) as printed; "
          "our gains for it are designed on rip-linearized (the same plant, 25.54 x1 in A)." % data["dt"], "",
          OUTCOME_DEFINITION, ""]
    L += ["Open-loop spectral abscissae (F = 0): " + ", ".join(
        f"{k} {v:.4f}" for k, v in data["open_loop_spectral_abscissa"].items()), ""]
    for sc in SCENARIOS:
        L += [f"## {sc.text}", "", "| controller | paper's claim | outcome | test | diverged at (s) | ‖x(T)‖ | ultimate bound | envelope ratios | envelope rate (1/s) | max abs u | u RMS, TV/s, chatter (after 1 s) | spectral abscissa | V(t) recorded |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in data["runs"] if r["scenario"] == sc.key):
            claim = "converges (figures)" if r["controller"] == "paper" else "-"
            if not r.get("simulated"):
                why = "; ".join(f"{s['status']} on {s['design']} x{s['uncertainty_scale']:g}" for s in r.get("synthesis", []))
                L.append(f"| {_cell(r['controller'])} | {claim} | no controller: {_cell(why)} | - | - | - | - | - | - | - | - | - | - |")
                continue
            m = r["metrics"]
            ratios = ", ".join(_fmt(x, ".3g") for x in m["envelope_ratios"]) or "-"
            L.append(f"| {_cell(r['label'])} | {claim} | **{m['outcome']}** | {m['test']} | {_fmt(m['t_diverged'])} | {_fmt(m['norm_end'])} | "
                     f"{_fmt(m['ultimate_bound'])} | {ratios} | {_fmt(m['envelope_rate'], '.3g')} | {_fmt(m['max_abs_u'])} | "
                     f"{_fmt(m.get('u_rms'))}, {_fmt(m.get('u_tv_per_s'))}, {_fmt(m.get('u_hf_rms'))} | {_fmt(m['spectral_abscissa'])} | "
                     f"{'yes' if r['controller'] != 'paper' else 'no (no valid certificate)'} |")
        L.append("")
        L.append("Recordings: " + ", ".join(f"`{r['recording']}`" for r in data["runs"] if r["scenario"] == sc.key and r.get("simulated")))
        L += [""] + [f"![{f}]({f})" for f in data["figures"][sc.key]] + [""]
    L += ["## LMI status", "", "| system | method | status | claim | reason |", "|---|---|---|---|---|"]
    for sysname, rows in data["lmi"].items():
        for method, r in rows.items():
            L.append(f"| {_cell(sysname)} | {method} | {r['status']} | {r['claim']} | {_cell(r['reason'])} |")
    L += ["", "## Consistency of the printed matrices (docs/paper.md §7)", "", "| example | check | holds | detail |", "|---|---|---|---|"]
    for c in data["consistency_checks"]:
        L.append(f"| {c['example']} | {_cell(c['check'])} | {_fmt(c['holds'])} | {_cell(c['detail'])} |")
    L.append("")
    return "\n".join(L)
