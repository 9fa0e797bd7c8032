"""The ``riplmi`` command: a thin layer over the library.

Exit codes: 0 success (a feasible, verified synthesis), 1 a negative result (infeasible or
unverified; the JSON is still printed), 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from typing import Any, Sequence

import numpy as np

from riplmi.design import systems
from riplmi._native import RiplmiError
from riplmi.review.report import jsonable
from riplmi.design.synthesis import METHODS, synthesize

__all__ = ["main", "synth", "simulate", "reproduce", "system_show", "system_check"]

# the paper's initial states
DEFAULT_X0 = {"example-a": [10.0, 4.0, -6.0], "rip-paper": [math.pi, -1.0, -4.0, 2.0], "rip-linearized": [math.pi, -1.0, -4.0, 2.0]}


class UsageError(RiplmiError):
    """Bad command-line input."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block), exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _finite(name: str, kind: type = float, positive: bool = False, nonneg: bool = False):
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if positive and v <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        if nonneg and v < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
        return v

    return parse


def _given(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in ("uncertainty_scale", "lipschitz", "tau") if getattr(args, k, None) is not None}


def _check_options_used(args: argparse.Namespace, *specs: str | None) -> None:
    """An option (``--lipschitz``, ``--uncertainty-scale``) given to systems none of which uses it
    is an error, not silently ignored."""
    for k in _given(args):
        if not any(s is not None and systems.uses(s, k) for s in specs):
            names = " or ".join(repr(s) for s in specs if s is not None)
            users = [n for n, o in systems.OPTIONS.items() if k in o]
            raise UsageError(f"--{k.replace('_', '-')}: not used by {names} (only by {', '.join(users)})")


def _system(args: argparse.Namespace, spec: str | None = None, *, also: tuple[str | None, ...] = ()):
    """The system ``spec`` (default ``--system``) with the options it uses; an option used by
    neither it nor the systems in ``also`` is an error."""
    spec = args.system if spec is None else spec
    _check_options_used(args, spec, *also)
    return systems.resolve(spec, **{k: v for k, v in _given(args).items() if systems.uses(spec, k)})


def _fmt_matrix(M: np.ndarray | None) -> str:
    if M is None:
        return "  (none)"
    return "\n".join("  [" + "  ".join(f"{v:11.5g}" for v in row) + " ]" for row in np.atleast_2d(M))


def synth(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi synth``: synthesise, verify, print; returns the exit code."""
    sys_ = _system(args)
    check = systems.lipschitz_check(sys_)
    warnings = []
    if check["checked"] and not check["holds"]:
        warnings.append(
            f"L is not a bound for f on the box {_box(check['region'])}: "
            f"sup |psi(x)|/|Lx| = {check['sector_ratio']:.4g} > 1 at x = {_vec(check['sector_worst_x'])} "
            f"(incremental ratio {check['incremental_ratio']:.4g}, {check['samples']} samples)"
        )
    loop_delay = getattr(args, "loop_delay", None)
    if args.method == "dd-loop" and loop_delay is None:
        raise UsageError("--loop-delay: required with --method dd-loop (seconds, or 'max' for the largest certified)")
    if args.method != "dd-loop" and loop_delay is not None:
        raise UsageError(f"--loop-delay: only --method dd-loop designs for a loop delay, not {args.method}")
    rel = getattr(args, "relative_margin", None)
    if loop_delay == "max":
        from riplmi.design.synthesis import max_loop_delay

        result = max_loop_delay(sys_, upper=args.loop_delay_upper, relative_margin=rel)
    else:
        result = synthesize(sys_, args.method, loop_delay=loop_delay, relative_margin=rel)
    if args.json:
        d = result.to_dict()
        d["system_notes"] = sys_.notes
        d["region"] = sys_.region
        d["lipschitz_check"] = check
        d["warnings"] = warnings
        out.write(json.dumps(jsonable(d), allow_nan=False) + "\n")
    else:
        for w in warnings:
            print(f"warning: {w}", file=sys.stderr)
        v = result.verification or {}
        lines = [
            f"system   {sys_.name} (n={sys_.nstates}, m={sys_.ninputs}, tau={sys_.tau})",
            f"method   {result.method}",
            f"status   {result.status}",
            f"reason   {result.reason}",
        ]
        if result.loop_search is not None:
            ls = result.loop_search
            cert = "none (no certificate even at h = 0)" if ls["certified"] is None else f"{ls['certified']:.6g} s"
            refused = f"first refused {ls['refused']:.6g} s" if ls["refused"] is not None else f"certified up to the bound {ls['upper']:g} s"
            lines.append(f"search   certified loop-delay margin {cert} ({refused}; resolution {ls['resolution']:g} s, "
                         f"{len(ls['probes'])} probes)")
        if result.loop_delay is not None:
            lines.append(f"loop     u(t) = F x(t - h(t)) certified for every 0 <= h(t) <= {result.loop_delay:.6g} s")
        if result.F is not None:
            lines += ["F =", _fmt_matrix(result.F), f"B+ f(0) = {_vec(result.feedforward.tolist())}"]
        if v:
            am = v.get("achieved_margin")
            lines.append(
                f"margin   relative margin {'nan' if am is None else f'{am:.3e}'} (stated {v['margin']:.1e}: the LMI in x "
                f"coordinates must hold with <= -margin diag(P, ..., P, eps I)); "
                f"{'met' if (am is not None and am >= v['margin']) else 'NOT met'}"
            )
            lines.append(
                "verify   lmi_max_eig={lmi_max_eig:.3e}  P_min_eig={P_min_eig:.3e}  "
                "P1_min_eig={P1_min_eig:.3e}  spectral_abscissa={spectral_abscissa:.4f}  "
                "verified={verified}".format(**v)
            )
        lines += [
            f"claim    {result.claim}: {result.claim_reason}",
            f"time     {result.solve_time_s * 1e3:.1f} ms, {result.iterations} solver iterations",
        ]
        for note in sys_.notes:
            lines.append(f"note     {note}")
        out.write("\n".join(lines) + "\n")
    return 0 if result.feasible else 1


def _loop_delay(text: str) -> float | str:
    if text == "max":
        return "max"
    return _finite("--loop-delay", nonneg=True)(text)


def _g(v: Any, spec: str = ".4g") -> str:
    """A figure for the text output; ``-`` where there is none (a non-finite value is null)."""
    return "-" if v is None else format(v, spec)


def _vec(v: list[float | None]) -> str:
    return "[" + ", ".join("free" if x is None else f"{x:.4g}" for x in v) + "]"


def _box(h: list[float | None]) -> str:
    return " x ".join("free" if x is None or not math.isfinite(x) else f"[-{x:.4g}, {x:.4g}]" for x in h)


def _index_list(text: str) -> list[int]:
    try:
        v = [int(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated state indices, got {text!r}") from None
    if not v or any(i < 0 for i in v) or len(set(v)) != len(v):
        raise argparse.ArgumentTypeError(f"expected distinct indices >= 0, got {text!r}")
    return v


def _x0(text: str) -> list[float]:
    try:
        v = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


#: Options whose value is a comma-separated list of numbers that may start with a minus sign.
LIST_OPTIONS = ("--x0",)


def _join_negative_lists(argv: list[str]) -> list[str]:
    """``--x0 -5,8,4`` as ``--x0=-5,8,4``: argparse takes a value that starts with ``-`` and is
    not a plain number for an option, so the README's ``simulate --x0 -5,8,4`` would fail."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in LIST_OPTIONS and i + 1 < len(argv) and re.match(r"^-(\d|\.\d|inf|nan)", argv[i + 1], re.IGNORECASE):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def margin(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi margin``: the certified loop-delay margin of a gain (the analysis LMI,
    docs/loop-analysis.md) beside the spectral one; exit 0 when a loop delay is certified, 1 when
    none is, 2 bad input."""
    import riplmi._native as _native
    from riplmi.design import controller

    if args.scenario is not None:
        return _margin_of_scenario(args, out)
    sys_ = _system(args)
    loop_delay = args.design_loop_delay
    try:
        gain = controller.resolve(args.controller, sys_, loop_delay=loop_delay)
    except controller.NoController as e:
        print(f"riplmi margin: {e}", file=sys.stderr)
        return 1
    F = np.ascontiguousarray(np.atleast_2d(gain.F), dtype=float)
    filt, jitter = None, None
    positions = args.positions if args.positions is not None else [0, 2]
    fits = all(0 <= i < sys_.nstates - 1 for i in positions)
    if (args.filtered is not None or args.positions is not None) and not fits:
        raise UsageError(f"--positions: each index must have a rate after it (0 to {sys_.nstates - 2})")
    if args.positions is None and fits:
        # the default only where those states are positions, each the integral of the next
        A = np.asarray(sys_.A)
        fits = all(np.array_equal(A[i], np.eye(sys_.nstates)[i + 1]) for i in positions)
    if args.filtered is not None:
        filt = (positions, args.filtered, args.period, args.jitter, 0.0, args.latency)
    elif fits:
        # the positions read up to the jitter late, the rates exact (as the rollout reads them)
        jitter = (positions, args.jitter)
    res = json.loads(_native.loop_margin(sys_, F, jitter=jitter, filtered=filt, upper=args.upper))
    # without positions to read late, the jitter is a delay of the whole sample
    own = args.period + args.latency + (0.0 if jitter is not None else args.jitter)
    spectral = None
    if filt is None:
        # the spectral edge of the same linear loop (constant delays), in steps of upper / 200
        h, step = 0.0, max(args.upper / 200, 1e-4)
        while h <= args.upper and _native.loop_abscissa(sys_, F, h) < 0:
            h += step
        spectral = None if h == 0.0 else round(h - step, 6)
    report = {"system": sys_.name, "controller": gain.source, "F": F.ravel().tolist(), "kind": res["kind"],
              "certified": res["margin"], "own_loop": own if filt is None else None,
              "jitter": args.jitter, "jitter_model": ("angles" if jitter is not None or filt is not None else "delay"),
              "positions": positions if (jitter is not None or filt is not None) else None,
              "spectral": spectral, "relative_margin": res["relative_margin"]}
    if args.json:
        out.write(json.dumps(report) + "\n")
    else:
        jit = (f" with the positions {','.join(map(str, positions))} read up to {args.jitter * 1e6:g} us late"
               if jitter is not None and args.jitter > 0 else "")
        what = (f"the loop delay h of u = F x(t - h), 0 <= h(t) <= h{jit}" if filt is None else
                f"the extra output delay through the {args.filtered:g} Hz filtered estimator "
                f"({args.period * 1e3:g} ms period, {args.latency * 1e3:g} ms latency, {args.jitter * 1e6:g} us jitter)")
        out.write(f"{sys_.name}, controller {gain.source}: certified {what}: "
                  f"{'none' if res['margin'] is None else format(res['margin'], '.4g') + ' s'}\n")
        if filt is None and res["margin"] is not None:
            verdict = "covers" if res["margin"] >= own else "does NOT cover"
            out.write(f"  a {1 / args.period:g} Hz loop with {args.latency * 1e3:g} ms latency and {args.jitter * 1e6:g} us jitter "
                      f"has h <= {own:.4g} s{'' if jitter is not None else ' (the jitter a delay)'}: the certificate {verdict} it\n")
        if spectral is not None:
            out.write(f"  spectral (constant delay, linear part): stable up to about {spectral:.4g} s\n")
    return 0 if res["margin"] is not None else 1


def _margin_of_scenario(args: argparse.Namespace, out) -> int:
    """``riplmi margin --scenario NAME``: the certificates of a scenario's own sampled loop, with
    the true state and through its estimator; exit 0 when the loop through its estimator is
    covered (with the true state for ``ideal``), 1 when not."""
    from riplmi.loop import closed_loop
    from riplmi.suite import margins
    from riplmi.rig import scenarios
    from riplmi.rig.scenarios import loop_delay_bound

    sc = scenarios.get(args.scenario)
    F, *_ = closed_loop.resolve_gain(sc, sc.tau)
    F = np.ascontiguousarray(np.atleast_2d(F), dtype=float)
    own = loop_delay_bound(sc, jitter=False)
    state = margins.certified_gain(F, sc)
    rep: dict = {"scenario": sc.name, "controller": sc.controller, "F": F.ravel().tolist(), "estimator": sc.estimator,
                 "own_loop": own, "state": {"certified": state["loop"], "covered": state["loop"] is not None and state["loop"] >= own}}
    if sc.estimator in ("kalman", "filtered"):
        if sys.stderr.isatty() and not args.json:
            print(f"riplmi margin: certifying the loop through its {sc.estimator} estimator "
                  "(an LMI of side up to 80 per probe, seconds each)", file=sys.stderr)
        through = margins.certified_gain(F, sc, estimator=sc.estimator)
        # the scenario's own loop, actuation delay included: covered when the certified extra
        # output delay reaches it (the search is monotone) or, for the Kalman filter, by one solve
        if sc.estimator == "kalman":
            covered = bool(margins.kalman_covers(F, sc)["certified"])
        else:
            covered = (through["actuation"] is not None and through["actuation"] >= sc.actuation_delay
                       and through.get("bandwidth") == sc.estimator_bandwidth)
        rep["through_estimator"] = {"certified_actuation": through["actuation"], "covered": covered,
                                    "note": through.get("note", "")}
        ok = covered
    else:
        ok = rep["state"]["covered"]
        if sc.estimator != "ideal":
            rep["through_estimator"] = {"certified_actuation": None, "covered": None,
                                        "note": f"the {sc.estimator} estimator is not a linear filter of the loop's state"}
    if args.json:
        out.write(json.dumps(jsonable(rep), allow_nan=False) + "\n")
        return 0 if ok else 1
    fmt = lambda v: "none" if v is None else f"{v * 1e3:.3g} ms"  # noqa: E731
    out.write(f"scenario {sc.name}, controller {sc.controller}: this loop has h <= {own * 1e3:.3g} ms "
              f"({scenarios.chain_text(sc)}, actuation delay {sc.actuation_delay * 1e3:g} ms)\n"
              f"  with the true state: u = F x(t - h) certified for h <= {fmt(state['loop'])}: "
              f"{'covered' if rep['state']['covered'] else 'NOT covered'}\n")
    if "through_estimator" in rep:
        t = rep["through_estimator"]
        if t["covered"] is None:
            out.write(f"  through the estimator: {t['note']}\n")
        else:
            out.write(f"  through its {sc.estimator} estimator: extra actuation delay certified {fmt(t['certified_actuation'])} "
                      f"on top of the loop without it; this loop: {'covered' if t['covered'] else 'NOT covered'}"
                      f"{'' if not t['note'] else ' (' + t['note'] + ')'}\n")
    return 0 if ok else 1


def simulate(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi simulate``: one DDE run; exit 0 when its outcome is ``converged``, 1 when ``bounded``
    or ``diverged`` (or no controller exists)."""
    from riplmi.design import controller
    from riplmi.review import recording
    from riplmi.loop.simulation import simulate as run

    from riplmi._util import checks

    if args.save is not None:
        checks.out_file("--save", args.save, (".rrd",))
    if args.plot is not None:
        checks.out_file("--plot", args.plot, (".png",))
    if args.t_end <= 0:
        raise UsageError(f"--t-end: must be > 0 (a run of no length has no outcome), got {args.t_end:g}")
    if args.design_system is not None:
        checks.string("--design-system", args.design_system)
    sys_ = _system(args, also=(args.design_system,))
    x0 = args.x0 if args.x0 is not None else DEFAULT_X0.get(sys_.name)
    if x0 is None:
        raise UsageError("--x0: required for a system from a file")
    if len(x0) != sys_.nstates:
        raise UsageError(f"--x0: expected {sys_.nstates} values for {sys_.name}, got {len(x0)}")
    checks.require("--t-end", round(args.t_end / args.dt), "MAX_STEPS", "--t-end / --dt =")
    checks.require("--dt", round(sys_.tau / args.dt) + 2, "MAX_STEPS", "a delay history of tau / dt + 2 =")
    design = _system(args, args.design_system, also=(args.system,)) if args.design_system else None
    try:
        gain = controller.resolve(args.controller, sys_, synthesis_system=design)
    except controller.NoController as e:
        print(f"riplmi simulate: {e}", file=sys.stderr)
        if args.json:
            out.write(json.dumps({"outcome": None, "error": str(e)}) + "\n")
        return 1
    tr = run(sys_, gain, x0, dt=args.dt, t_end=args.t_end, uncertainty=not args.no_uncertainty,
             sgn_smoothing=args.sgn_smoothing)
    title = f"{sys_.name}, controller {gain.source}, x0 = {x0}"
    if args.save:
        recording.record(tr, args.save, title=title)
    if args.plot:
        from riplmi.review.plots import plot_trajectory

        plot_trajectory(tr, args.plot, title=title)
    m = tr.metrics
    if args.json:
        out.write(json.dumps(jsonable(m), allow_nan=False) + "\n")
    else:
        g = _g
        bound = "" if m["ultimate_bound"] is None else f", ultimate bound {g(m['ultimate_bound'])}"
        out.write(
            f"{title}: {m['outcome']} ({m['test']}: {m['evidence']})\n"
            f"  |x(T)| = {g(m['norm_end'])}{bound}, numerical floor {g(m['floor'], '.3g')}, max |u| = {g(m['max_abs_u'])}, "
            f"spectral abscissa of the linearisation {g(m['spectral_abscissa'], '.4f')}\n"
        )
        if "u_rms" in m:
            out.write(f"  control after {g(m['transient'], 'g')} s: RMS {g(m['u_rms'])}, total variation {g(m['u_tv_per_s'])}/s, "
                      f"chatter (RMS above ~10 Hz) {g(m['u_hf_rms'])}\n")
    return 0 if m["outcome"] == "converged" else 1


def run_scenario(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi run``: a closed-loop scenario of the MuJoCo pendulum; exit 0 when it passed."""
    from riplmi.loop import closed_loop
    from riplmi.review.recording import RipStream
    from riplmi.rig import scenarios

    if args.spawn and args.connect is not None:
        raise UsageError("--spawn and --connect exclude each other")
    if args.connect is not None and not args.connect.strip():
        raise UsageError("--connect: must not be empty (host:port or a rerun+http URL)")
    if args.gain is not None and not args.gain:
        raise UsageError("--gain: must not be empty")
    for name in ("tau", "measurement_delay", "actuation_delay"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise UsageError(f"--{name.replace('_', '-')}: must be >= 0, got {v}")
    progress = sys.stderr if (sys.stderr.isatty() and not args.json) else None
    chain = {k: getattr(args, k) for k in ("control_rate", "estimator", "estimator_bandwidth", "latency", "jitter",
                                           "sensor_noise", "seed", "timestep") if getattr(args, k) is not None}
    r = closed_loop.run(args.scenario, tau=args.tau, measurement_delay=args.measurement_delay,
                        actuation_delay=args.actuation_delay, duration=args.duration, save=args.save,
                        spawn=args.spawn, connect=args.connect, gain_file=args.gain, progress=progress,
                        recorder=RipStream, **chain)
    if args.json:
        out.write(json.dumps(jsonable(r.to_dict()), allow_nan=False) + "\n")
    else:
        m = r.metrics
        st = "never" if m["settling_time"] is None else f"{m['settling_time']:.3g} s"
        out.write(
            f"scenario {r.scenario.name}: {'PASSED' if r.passed else 'FAILED'} ({r.reason})\n"
            f"  {r.scenario.description}\n"
            f"  controller {r.gain.get('source')} F = {_vec(np.ravel(r.gain.get('F')).tolist())}\n"
            f"  settling {st}, max |alpha| {m['max_abs_alpha']:.4g} rad, max |theta| {m['max_abs_theta']:.4g} rad, "
            f"ISE {m['ise']:.4g}, effort {m['control_effort']:.4g}, peak |u| {m['peak_abs_u']:.4g}\n"
            f"  final state {_vec(m['final_state'])} at t = {m['t_final']:.4g} s\n"
            f"  control after {m['transient']:g} s: saturated {100 * m['saturated_fraction']:.3g}% of the time, "
            f"total variation {m['u_tv_per_s']:.4g}/s, RMS {m['u_rms']:.4g}, chatter (RMS above ~10 Hz) {m['u_hf_rms']:.4g}\n"
            f"  loop: {scenarios.chain_text(r.scenario)}\n"
            f"  {_loop_certificate_line(r)}\n"
        )
        if args.save:
            out.write(f"  recording: {args.save} (open with: .venv/bin/rerun {args.save})\n")
    return 0 if r.passed else 1


def _loop_certificate_line(r) -> str:
    """What the analysis LMI certifies of the run's sampled loop (its gain, the loop's delay
    bound): a verdict from MuJoCo is not a proof, and a design's certificate for ``u = F x(t)``
    does not cover the sampled loop by itself."""
    from riplmi.suite import margins
    from riplmi.rig.scenarios import loop_delay_bound

    try:
        c = margins.certified_gain(np.asarray(r.gain.get("F"), dtype=float), r.scenario)
    except RiplmiError as e:
        return f"certificate of the loop: none ({e})"
    own = loop_delay_bound(r.scenario, jitter=False)
    if c["loop"] is None:
        return "certificate of the loop: none for this gain (the analysis LMI finds none even at h = 0)"
    covers = c["loop"] >= own
    jit = f" with the angles up to {r.scenario.jitter * 1e6:g} us late" if r.scenario.jitter > 0 else ""
    line = (f"certificate of the loop: u = F x(t - h) certified{jit} for h <= {c['loop'] * 1e3:.3g} ms; this loop has "
            f"h <= {own * 1e3:.3g} ms: {'covered' if covers else 'NOT covered'}")
    if r.scenario.estimator == "kalman":
        if sys.stderr.isatty():
            print("riplmi run: certifying the loop through its Kalman filter (one LMI, a few seconds)", file=sys.stderr)
        try:
            k = margins.kalman_covers(np.asarray(r.gain.get("F"), dtype=float), r.scenario)
            line += f"; through its Kalman filter: {'covered' if k['certified'] else 'NOT covered'}"
        except RiplmiError as e:
            line += f"; through its Kalman filter: no certificate ({e})"
    elif r.scenario.estimator != "ideal":
        line += f"; the {r.scenario.estimator} estimator is not in it"
    return line


def list_scenarios(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi scenarios``: the built-in scenarios."""
    from riplmi.rig import scenarios

    for name, s in scenarios.load().items():
        exp = "" if s.expect == "pass" else f"  [expected to fail: {s.reason}]"
        out.write(f"{name:<20} {s.description}{exp}\n")
    return 0


def validate(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi validate``: the rollout suite; exit 0 when every required scenario passed."""
    import os as _os

    from riplmi.suite import validate as v

    from riplmi._util import outdir

    outdir.check_out_dir("--out", args.out)
    if args.gain is not None and not _os.path.isfile(args.gain):
        raise UsageError(f"--gain: no such file: {args.gain}")
    matrix = v.load_matrix(args.matrix if args.matrix is not None else v.DEFAULT_MATRIX, gain=args.gain)
    quiet = not sys.stderr.isatty() or _os.environ.get("CI")
    data = v.validate(matrix, args.out, jobs=args.jobs, seed=args.seed, record_all=args.record_all,
                      progress=None if quiet else sys.stderr)
    c = data["counts"]
    out.write(f"validate: {'PASSED' if data['passed'] else 'FAILED'}: {c['pass']} passed, {c['fail']} failed, "
              f"{c['xfail']} expected failures, {c['xpass']} unexpected passes, {c['error']} errors; "
              f"report in {_os.path.join(args.out, 'report.md')}\n")
    for r in data["scenarios"]:
        if r["outcome"] in ("fail", "error", "xpass"):
            out.write(f"  {r['outcome']:<6} {r['name']}: {r['reason']}\n")
    return 0 if data["passed"] else 1


def sweep_cmd(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi sweep``: a robustness sweep in chunks on an engine, rows in a Parquet dataset,
    maps in OUT/report; exit 0 when every sample ran (passing or not), 1 when a chunk failed on
    every retry, 2 bad input, 130 interrupted (what is done is kept: --resume)."""
    import os as _os

    from riplmi.suite import validate as v
    from riplmi.sweeps import sweep_run as sr

    if args.rerun is not None:
        r, sample, row = sr.rerun(args.out, args.rerun, save=args.save)
        same = "" if row is None else (" (the same as its row)" if (row["passed"], row["reason"]) == (r.passed, r.reason)
                                       else f" (its row says {row['outcome']}: {row['reason']})")
        out.write(f"sample {args.rerun} {sample}: {'PASSED' if r.passed else 'FAILED'} ({r.reason}){same}\n")
        if args.save:
            out.write(f"  recording: {args.save} (open with: .venv/bin/rerun {args.save})\n")
        return 0
    if args.save:
        raise UsageError("--save: only with --rerun")
    if args.matrix and args.spec:
        raise UsageError("--matrix and --spec exclude each other")
    over = dict(samples=args.samples, seed=args.seed, duration=args.duration, method=args.method)
    plan = sr.plan_from_file(args.spec, **over) if args.spec else v.plan_from_matrix(args.matrix, **over)
    quiet = not sys.stderr.isatty() or _os.environ.get("CI")
    try:
        s = sr.run(plan, args.out, engine=args.engine, jobs=args.jobs, chunk=args.chunk, resume=args.resume,
                   address=args.address, progress=None if quiet else sys.stderr, metric=args.metric)
    except sr.SweepInterrupted as e:
        print(f"riplmi sweep: {e}", file=sys.stderr)
        return 130
    except sr.SweepFailed as e:
        print(f"riplmi sweep: {e}; what finished is in {_os.path.join(args.out, 'rows')} (--resume goes on)",
              file=sys.stderr)
        return 1
    rep = s["report"]
    rate = f", {s['rate']:.1f} rollouts/s" if s["rate"] else ""
    out.write(f"sweep: {s['samples']} samples ({s['ran']} run, {s['skipped']} already done) on {s['engine']} "
              f"({s['workers'] or '-'} workers) in {s['wall_s']:.1f} s{rate}; {rep['pass_fraction']:.1%} pass, "
              f"{rep['counts']['error']} errors; rows in {_os.path.join(args.out, 'rows')}, "
              f"report in {_os.path.join(args.out, 'report', 'report.md')}\n")
    return 0


def reproduce(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi reproduce --out DIR``: the paper's examples, figures, recordings and report."""
    from riplmi._util import outdir
    from riplmi.review import report

    # the report module's writer, with the checks, the lock and the kept mode of riplmi._util.outdir
    progress = sys.stderr if sys.stderr.isatty() else None
    summary = outdir.write_atomically(args.out, lambda d: report._reproduce_into(d, progress))
    out.write(summary + "\n")
    return 0


def plant_linearize(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi plant linearize``: MuJoCo against the analytic model and against (12)."""
    from riplmi.rig import plant

    c = plant.compare_with_paper()
    if args.json:
        out.write(json.dumps(c) + "\n")
        return 0
    for key, title in (("mujoco", "MuJoCo (mjd_transitionFD)"), ("analytic", "analytic coupled equations"), ("paper_12", "(12), 25.54 x1 in A")):
        out.write(f"{title}:\nA =\n{_fmt_matrix(np.array(c[key]['A']))}\nB = {_vec(c[key]['B'])}\n")
    out.write(f"max |MuJoCo - analytic| = {c['mujoco_vs_analytic_max_abs']:.2e}\n")
    out.write("how (12) differs:\n" + "\n".join(f"  - {d}" for d in c["differences"]) + "\n")
    return 0


def parse_variant(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings to RipVariant keyword arguments (types from the dataclass)."""
    from dataclasses import fields

    from riplmi.rig.plant import RipVariant

    types = {f.name: f.type for f in fields(RipVariant)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--variant: expected KEY=VALUE, got {item!r}")
        if key not in types:
            raise UsageError(f"--variant: unknown parameter '{key}' (known: {', '.join(sorted(types))})")
        t = types[key]
        if t == "bool":
            low = value.strip().lower()
            if low not in ("1", "true", "yes", "on", "0", "false", "no", "off"):
                raise UsageError(f"--variant: {key}: not a bool (true/false, yes/no, 1/0): {value!r}")
            out[key] = low in ("1", "true", "yes", "on")
            continue
        try:
            out[key] = int(value) if t == "int" else (value if t == "str" else float(value))
        except ValueError:
            raise UsageError(f"--variant: {key}: not a {t}: {value!r}") from None
        if t == "float" and not math.isfinite(out[key]):
            raise UsageError(f"--variant: {key}: must be finite, got {value!r}")
    return out


def plant_check(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi plant check``: compile a variant and run it 1 s under random control."""
    import mujoco

    from riplmi.rig import plant

    model, data = plant.load_rip(args.mjcf, **parse_variant(args.variant))
    rng = np.random.default_rng(0)
    for _ in range(int(round(1.0 / model.opt.timestep))):
        data.ctrl[:] = rng.uniform(model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        mujoco.mj_step(model, data)
    warnings = {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}
    out.write(f"nq={model.nq} nv={model.nv} nu={model.nu}; 1 s under random control; warnings: {warnings or 'none'}\n")
    return 1 if warnings else 0


def system_show(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi system show NAME``: the system as a TOML system file."""
    out.write(_system(args).to_toml())
    return 0


def system_check(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi system check NAME|FILE``: the numerical Lipschitz check; 1 when L is no bound."""
    sys_ = _system(args)
    c = systems.lipschitz_check(sys_, samples=args.samples)
    if args.json:
        out.write(json.dumps(jsonable(c), allow_nan=False) + "\n")
    elif not c["checked"]:
        out.write(f"{sys_.name}: f is not known (only L and f(0)), nothing to check\n")
    else:
        verdict = "holds" if c["holds"] else "FAILS"
        out.write(
            f"{sys_.name}: L {verdict} on {_box(c['region'])}: sup |psi(x)|/|Lx| = {c['sector_ratio']:.4g} "
            f"at x = {_vec(c['sector_worst_x'])}; incremental {c['incremental_ratio']:.4g}; "
            f"{c['samples']} samples\n"
        )
    return 0 if (not c["checked"] or c["holds"]) else 1


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="riplmi",
        description="Synthesise, verify and validate delay-robust LMI controllers.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def system_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("--uncertainty-scale", type=_finite("--uncertainty-scale", nonneg=True),
                       help="multiply the uncertainty of example-a (10: the paper's 2nd scenario)")
        q.add_argument("--lipschitz", type=_finite("--lipschitz", positive=True),
                       help="ell of rip-linearized (L = ell I)")
        q.add_argument("--tau", type=_finite("--tau", nonneg=True), help="override the delay (s)")

    s = sub.add_parser("synth", help="synthesise and verify a controller")
    s.add_argument("--system", default="example-a",
                   help=f"built-in system ({', '.join(systems.names())}) or a TOML file")
    s.add_argument("--method", default="di", choices=METHODS)
    s.add_argument("--loop-delay", type=_loop_delay, metavar="H|max",
                   help="dd-loop: the bound on the loop delay (s) to design for, or 'max' for the largest certified")
    s.add_argument("--loop-delay-upper", type=_finite("--loop-delay-upper", positive=True), default=0.2, metavar="S",
                   help="with --loop-delay max: the largest bound tried (default 0.2 s)")
    s.add_argument("--relative-margin", type=_finite("--relative-margin", nonneg=True), metavar="D",
                   help="the stated relative margin of the certificate (default 1e-2)")
    system_args(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=synth)

    mg = sub.add_parser("margin", help="the certified loop-delay margin of a gain (any method or a gain file)")
    mg.add_argument("--system", default="rip-linearized",
                    help=f"built-in system ({', '.join(systems.names())}) or a TOML file")
    mg.add_argument("--controller", default="dd", help="paper, di, dd, dd-loop, or a TOML/JSON file with F")
    mg.add_argument("--scenario", metavar="NAME",
                    help="instead: the certificates of a scenario's own sampled loop, with the true state and through "
                         "its estimator (the Kalman filter or the filtered difference)")
    mg.add_argument("--design-loop-delay", type=_loop_delay, metavar="H|max",
                    help="with --controller dd-loop: the loop delay it is designed for")
    mg.add_argument("--filtered", type=_finite("--filtered", positive=True), metavar="HZ",
                    help="certify the loop through the filtered-difference estimator at this bandwidth")
    mg.add_argument("--positions", type=_index_list, metavar="I,J", help="the measured positions, each rate the next state (default 0,2): the filtered estimator's inputs, and the angles the jitter makes late")
    mg.add_argument("--period", type=_finite("--period", positive=True), default=0.002, help="control period (s; default 0.002)")
    mg.add_argument("--latency", type=_finite("--latency", nonneg=True), default=0.001, help="computation latency (s; default 0.001)")
    mg.add_argument("--jitter", type=_finite("--jitter", nonneg=True), default=5e-5, help="sampling jitter bound (s; default 5e-5)")
    mg.add_argument("--upper", type=_finite("--upper", positive=True), default=0.5, help="the largest delay tried (s)")
    system_args(mg)
    mg.add_argument("--json", action="store_true", help="print one JSON object")
    mg.set_defaults(func=margin)

    sy = sub.add_parser("system", help="inspect systems")
    sysub = sy.add_subparsers(dest="system_command", required=True, metavar="ACTION")
    show = sysub.add_parser("show", help="print a system as a TOML system file")
    show.add_argument("system")
    system_args(show)
    show.set_defaults(func=system_show)
    chk = sysub.add_parser("check", help="check L against f numerically")
    chk.add_argument("system")
    system_args(chk)
    chk.add_argument("--samples", type=_finite("--samples", kind=int, positive=True), default=20000)
    chk.add_argument("--json", action="store_true")
    chk.set_defaults(func=system_check)
    lst = sysub.add_parser("list", help="list the built-in systems")
    lst.set_defaults(func=lambda a, out=sys.stdout: (out.write("\n".join(systems.names()) + "\n"), 0)[1])

    sim = sub.add_parser("simulate", help="simulate the paper's delay plant under a controller")
    sim.add_argument("--system", default="example-a", help="built-in system or a TOML file")
    sim.add_argument("--controller", default="paper", help="paper (printed gain), di, dd, or a TOML/JSON file with F")
    sim.add_argument("--design-system", help="synthesise di/dd on this system instead (e.g. rip-linearized)")
    sim.add_argument("--x0", type=_x0, help="initial state a,b,c (default: the paper's)")
    system_args(sim)
    sim.add_argument("--t-end", type=_finite("--t-end", nonneg=True), default=20.0)
    sim.add_argument("--dt", type=_finite("--dt", positive=True), default=1e-3, help="step; must divide tau")
    sim.add_argument("--no-uncertainty", action="store_true", help="simulate the nominal plant")
    sim.add_argument("--sgn-smoothing", type=_finite("--sgn-smoothing", positive=True), help="sgn(v) -> tanh(v/eps)")
    sim.add_argument("--json", action="store_true")
    sim.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording")
    sim.add_argument("--plot", metavar="FILE.png", help="write a figure")
    sim.set_defaults(func=simulate)

    r = sub.add_parser("run", help="the main job: the MuJoCo pendulum in closed loop with the LMI controller")
    r.add_argument("--scenario", default="balance", help="a scenario of 'riplmi scenarios' (default balance)")
    r.add_argument("--tau", type=_finite("--tau"), help="the plant's delay (s), default the scenario's (2)")
    r.add_argument("--measurement-delay", type=_finite("--measurement-delay"), help="loop measurement delay (s)")
    r.add_argument("--actuation-delay", type=_finite("--actuation-delay"), help="loop actuation delay (s)")
    r.add_argument("--duration", type=_finite("--duration", positive=True), help="seconds of simulated time")
    r.add_argument("--gain", metavar="FILE", help="a TOML/JSON file with F instead of the scenario's controller")
    r.add_argument("--control-rate", type=_finite("--control-rate", positive=True), metavar="HZ",
                   help="control rate (Hz), default the scenario's (500)")
    r.add_argument("--estimator", choices=("kalman", "filtered", "difference", "ideal"),
                   help="velocity estimator, default the scenario's (kalman)")
    r.add_argument("--estimator-bandwidth", type=_finite("--estimator-bandwidth", positive=True), metavar="HZ",
                   help="cut-off of the filtered derivative (Hz)")
    r.add_argument("--latency", type=_finite("--latency", nonneg=True), metavar="S", help="computation latency (s)")
    r.add_argument("--jitter", type=_finite("--jitter", nonneg=True), metavar="S", help="largest sampling jitter (s)")
    r.add_argument("--sensor-noise", type=_finite("--sensor-noise", nonneg=True), metavar="RAD",
                   help="encoder noise standard deviation (rad)")
    r.add_argument("--seed", type=_finite("--seed", kind=int, nonneg=True), help="seed of the noise and jitter")
    r.add_argument("--timestep", type=_finite("--timestep", positive=True), metavar="S", help="physics timestep (s)")
    r.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording")
    r.add_argument("--spawn", action="store_true", help="stream to a new Rerun viewer")
    r.add_argument("--connect", metavar="ADDR", help="stream to a running viewer (host:port or rerun+http URL)")
    r.add_argument("--json", action="store_true", help="print the metrics and passed as JSON")
    r.set_defaults(func=run_scenario)

    sc = sub.add_parser("scenarios", help="list the closed-loop scenarios")
    sc.set_defaults(func=list_scenarios)

    va = sub.add_parser("validate", help="the headless rollout suite: scenario matrix, delay margins, sweep, reports")
    va.add_argument("--matrix", metavar="FILE", help="a matrix TOML file (default: the built-in matrix)")
    va.add_argument("--gain", metavar="FILE", help="a TOML/JSON file with F for every MuJoCo scenario")
    va.add_argument("--out", default="out/validate", help="output directory")
    va.add_argument("--jobs", type=_finite("--jobs", kind=int, positive=True), default=1, help="processes (and sweep threads)")
    va.add_argument("--seed", type=_finite("--seed", kind=int, nonneg=True), help="override the sweep's seed")
    va.add_argument("--record-all", action="store_true", help="keep a recording of every scenario, not only failures")
    va.set_defaults(func=validate)

    sw = sub.add_parser("sweep", help="a robustness sweep on this machine or a Ray cluster: Parquet rows, maps, resumable")
    sw.add_argument("--matrix", metavar="FILE", help="the [sweep] section of a matrix file (default: the built-in matrix)")
    sw.add_argument("--spec", metavar="FILE", help="a sweep spec file (the keys of [sweep] at the top level)")
    sw.add_argument("--out", default="out/sweep", help="output directory (rows/, report/, sweep.json)")
    sw.add_argument("--engine", choices=("local", "ray"), default="local",
                    help="local: threads of this machine (default); ray: one Ray task per chunk")
    sw.add_argument("--address", metavar="ADDR",
                    help="with --engine ray: an existing cluster (HOST:PORT, ray://HOST:10001) or auto; "
                         "none: start a local one")
    sw.add_argument("--jobs", type=_finite("--jobs", kind=int, positive=True),
                    help="local: threads; ray without --address: CPUs of the local cluster (default: all cores)")
    sw.add_argument("--chunk", type=_finite("--chunk", kind=int, positive=True), default=64,
                    help="samples per chunk (one native batch, one Ray task; default 64)")
    sw.add_argument("--samples", type=_finite("--samples", kind=int, positive=True), help="override the spec's count")
    sw.add_argument("--seed", type=_finite("--seed", kind=int, nonneg=True), help="override the spec's seed")
    sw.add_argument("--duration", type=_finite("--duration", positive=True), help="override the rollouts' duration (s)")
    sw.add_argument("--method", choices=("monte-carlo", "sobol", "grid"), help="override the spec's sampler")
    sw.add_argument("--metric", default="max_abs_alpha", help="the metric of the maps (default max_abs_alpha)")
    sw.add_argument("--resume", action="store_true", help="run only the samples not yet in OUT's dataset")
    sw.add_argument("--rerun", type=_finite("--rerun", kind=int, nonneg=True), metavar="INDEX",
                    help="re-run sample INDEX of the sweep in --out (with --save: a recording)")
    sw.add_argument("--save", metavar="FILE.rrd", help="with --rerun: write a Rerun recording")
    sw.set_defaults(func=sweep_cmd)

    rep = sub.add_parser("reproduce", help="reproduce the paper's examples: figures, recordings, report")
    rep.add_argument("--out", default="out/reproduce", help="output directory")
    rep.set_defaults(func=reproduce)

    pl = sub.add_parser("plant", help="the MuJoCo pendulum")
    plsub = pl.add_subparsers(dest="plant_command", required=True, metavar="ACTION")
    lin = plsub.add_parser("linearize", help="MuJoCo linearisation at upright against the analytic one and (12)")
    lin.add_argument("--json", action="store_true")
    lin.set_defaults(func=plant_linearize)
    chkp = plsub.add_parser("check", help="compile a variant and run it 1 s under random control")
    chkp.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                      help="a RipVariant field, e.g. play=0.01 (repeatable)")
    chkp.add_argument("--mjcf", help="MJCF file (default mjcf/rip/scene.xml)")
    chkp.set_defaults(func=plant_check)

    b = sub.add_parser("bench", help="benchmarks (print figures; not tests)")
    b.add_argument("what", choices=["synth", "simulate", "closed_loop", "validate", "sweep"])
    b.add_argument("--repeat", type=_finite("--repeat", kind=int, positive=True), default=20)
    b.add_argument("--samples", type=_finite("--samples", kind=int, positive=True),
                   help="sweep: samples of the benchmark sweep (default 512)")
    b.set_defaults(func=_bench)
    return p


def _bench(args: argparse.Namespace, out=sys.stdout) -> int:
    from riplmi.cli import bench

    if args.what == "sweep":
        return bench.sweep(samples=args.samples or 512, out=out)
    return getattr(bench, args.what)(repeat=args.repeat, out=out)


def _sigterm(signum, frame):  # noqa: ARG001
    # SIGTERM (what CI sends on cancel) stops the work as Ctrl-C does: cleanly, nothing half-written
    raise KeyboardInterrupt


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``riplmi`` command.

    Exit codes: 0 success, 1 a negative result, 2 bad input (one line on stderr naming the field),
    3 an internal error (one line; ``RIPLMI_TRACEBACK=1`` prints the traceback), 130 interrupted
    (Ctrl-C or SIGTERM; what was complete is kept, nothing half-written is left)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm)
    parser = _parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    cmd = "riplmi"
    try:
        args = parser.parse_args(_join_negative_lists(raw))
        cmd = f"riplmi {args.command}"
        return int(args.func(args))
    except RiplmiError as e:
        print(f"{cmd}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{cmd}: interrupted (what was complete is saved, nothing half-written is left)", file=sys.stderr)
        return 130
    except SystemExit:
        raise
    except BrokenPipeError:
        return 1
    except Exception as e:  # noqa: BLE001 - a bug, not bad input: one line, the traceback on request
        if os.environ.get("RIPLMI_TRACEBACK"):
            raise
        print(f"{cmd}: internal error: {type(e).__name__}: {_one_line(e)} "
              "(a bug in riplmi; RIPLMI_TRACEBACK=1 shows where)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
