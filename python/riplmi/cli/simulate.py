"""``riplmi simulate`` and ``riplmi reproduce``: the delay-differential plant in closed loop."""

from __future__ import annotations

import argparse
import json
import sys

from riplmi.review.report import jsonable
from riplmi.cli._common import DEFAULT_X0, UsageError, fmt, refuse_with, system_of


def simulate(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi simulate``: one DDE run; exit 0 when its outcome is ``converged``, 1 when ``bounded``
    or ``diverged`` (or no controller exists)."""
    refuse_with(args, "--no-uncertainty", ("--uncertainty-scale",), "no uncertainty has no scale")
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
    sys_ = system_of(args, also=(args.design_system,))
    x0 = args.x0 if args.x0 is not None else DEFAULT_X0.get(sys_.name)
    if x0 is None:
        raise UsageError("--x0: required for a system from a file")
    if len(x0) != sys_.nstates:
        raise UsageError(f"--x0: expected {sys_.nstates} values for {sys_.name}, got {len(x0)}")
    checks.number("--t-end", args.t_end, gt=0.0)
    checks.number("--dt", args.dt, gt=0.0)
    checks.steps("--t-end", args.t_end, args.dt, "MAX_STEPS", "--t-end / --dt =")
    checks.steps("--tau" if getattr(args, "tau", None) is not None else "--dt", sys_.tau, args.dt, "MAX_STEPS",
                 "a delay history of tau / dt + 2 =", plus=2)
    if args.dt > args.t_end:
        raise UsageError(f"--dt: must be <= --t-end = {args.t_end:g} (a run needs at least one step), got {args.dt:g}")
    if sys_.tau > 0 and args.dt > sys_.tau:
        raise UsageError(f"--dt: must divide tau = {sys_.tau:g} (at most tau), got {args.dt:g}")
    design = system_of(args, args.design_system, also=(args.system,)) if args.design_system else None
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
        g = fmt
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


def reproduce(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi reproduce --out DIR``: the paper's examples, figures, recordings and report."""
    from riplmi._util import outdir
    from riplmi.review import report

    # the report module's writer, with the checks, the lock and the kept mode of riplmi._util.outdir
    progress = sys.stderr if sys.stderr.isatty() else None
    summary = outdir.write_atomically(args.out, lambda d: report._reproduce_into(d, progress))
    out.write(summary + "\n")
    return 0
