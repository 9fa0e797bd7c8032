"""``riplmi margin``: the certified loop-delay margin of a gain, or of a scenario's own sampled loop."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from riplmi.review.report import jsonable
from riplmi.design import certificates, envelope, synthesis
from riplmi.design.certificates import LOOP_CLASS, SAMPLED_LOOP_CLASS, STATE_LOOP_ORDER, class_label, loop_class
from riplmi.cli._common import UsageError, refuse_with, system_of


def _check_loop(args: argparse.Namespace) -> None:
    """The loop's options in the ranges a sampled loop has, before any work (a huge jitter
    otherwise failed deep inside the certificate, naming one of its matrices)."""
    from riplmi._util import checks

    lim = checks.limit("MAX_MARGIN_DELAY")
    if not args.period <= lim:
        raise UsageError(f"--period: {args.period:g} s must be at most {lim:g} s (RIPLMI_MAX_MARGIN_DELAY)")
    if not args.upper <= lim:
        raise UsageError(f"--upper: {args.upper:g} s must be at most {lim:g} s (RIPLMI_MAX_MARGIN_DELAY)")
    if not args.period >= 1e-6:
        raise UsageError(f"--period: {args.period:g} s must be at least 1e-06 s (a loop of at most 1 MHz)")
    if not args.upper >= 1e-6:
        raise UsageError(f"--upper: {args.upper:g} s must be at least 1e-06 s")
    if not args.latency < args.period:
        raise UsageError(f"--latency: {args.latency:g} s must be below the control period --period {args.period:g} s")
    if not args.jitter < args.period:
        raise UsageError(f"--jitter: {args.jitter:g} s must be below the control period --period {args.period:g} s")
    if args.filtered is not None and not args.filtered < 0.5 / args.period:
        raise UsageError(f"--filtered: {args.filtered:g} Hz must be below the Nyquist rate {0.5 / args.period:g} Hz "
                         "of --period")


def margin(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi margin``: the certified loop-delay margin of a gain (the analysis LMI,
    docs/loop-analysis.md) beside the spectral one; exit 0 when a loop delay is certified, 1 when
    none is, 2 bad input."""
    import riplmi._native as _native
    from riplmi.design import controller

    if args.delay_system is not None:
        refuse_with(args, "--delay-system", ("--scenario", "--system", "--controller", "--design-loop-delay", "--filtered",
                                             "--positions", "--period", "--latency", "--jitter", "--uncertainty-scale",
                                             "--lipschitz", "--tau", "--rig"),
                    "a delay system has its own matrices, no input and no gain")
        return _margin_of_delay_system(args, out)
    for flag in ("--order", "--cells", "--rate", "--lower"):
        if flag in getattr(args, "given_flags", frozenset()):
            raise UsageError(f"{flag}: applies to --delay-system only (a gain's loop is certified in the fast-varying "
                             "or the sampled class)")
    if args.delay_class not in (None, "fast-varying", "sampled"):
        raise UsageError(f"--class: a gain's loop is certified in the fast-varying or the sampled class, not {args.delay_class} "
                         "(the other classes: --delay-system)")
    refuse_with(args, "--scenario", ("--system", "--controller", "--design-loop-delay", "--filtered", "--positions",
                                     "--period", "--latency", "--jitter", "--upper", "--uncertainty-scale",
                                     "--lipschitz", "--tau"),
                "the scenario sets its own system, gain, estimator and loop")
    if args.scenario is not None:
        if args.delay_class == "sampled":
            return _margin_of_scenario_sampled(args, out)
        return _margin_of_scenario(args, out)
    if getattr(args, "rig", None) is not None:
        raise UsageError("--rig: applies to --scenario only (for a gain, give the rig's system: --system rig:NAME)")
    _check_loop(args)
    sys_ = system_of(args)
    loop_delay = args.design_loop_delay
    try:
        gain = controller.resolve(args.controller, sys_, loop_delay=loop_delay)
    except controller.NoController as e:
        print(f"riplmi margin: {e}", file=sys.stderr)
        return 1
    F = np.ascontiguousarray(np.atleast_2d(gain.F), dtype=float)
    if args.delay_class == "sampled":
        for flag in ("--filtered", "--positions"):
            if flag in getattr(args, "given_flags", frozenset()):
                raise UsageError(f"{flag}: not with --class sampled (it takes the whole sample up to --jitter late, "
                                 "through no estimator)")
        return _margin_sampled(args, sys_, gain.source, F, out)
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
    res = certificates.loop_margin(sys_, F, jitter=jitter, filtered=filt, upper=args.upper,
                                   **({} if filt is not None else {"order": STATE_LOOP_ORDER}))
    cls = loop_class(res.get("order", 0))
    # the command is applied up to the jitter late (as the rollout applies it), so the held sample
    # is that much older whatever reads the positions; without positions to read late, the
    # jitter is a delay of the whole sample, which is the same bound
    own = args.period + args.latency + args.jitter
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
              "spectral": spectral, "relative_margin": res["relative_margin"], "delay_class": cls}
    if args.json:
        out.write(json.dumps(report) + "\n")
    else:
        jit = (f" with the positions {','.join(map(str, positions))} read up to {args.jitter * 1e6:g} us late"
               if jitter is not None and args.jitter > 0 else "")
        what = (f"the loop delay h of u = F x(t - h), 0 <= h(t) <= h{jit}" if filt is None else
                f"the extra output delay through the {args.filtered:g} Hz filtered estimator "
                f"({args.period * 1e3:g} ms period, {args.latency * 1e3:g} ms latency, {args.jitter * 1e6:g} us jitter)")
        out.write(f"{sys_.name}, controller {gain.source}: certified {what}: "
                  f"{'none' if res['margin'] is None else format(res['margin'], '.4g') + ' s'}\n"
                  f"  class: {cls['label']} ({cls['delays']})\n")
        if filt is None and res["margin"] is not None:
            verdict = "covers" if res["margin"] >= own else "does NOT cover"
            out.write(f"  a {1 / args.period:g} Hz loop with {args.latency * 1e3:g} ms latency and {args.jitter * 1e6:g} us jitter "
                      f"has h <= {own:.4g} s{'' if jitter is not None else ' (the jitter a delay)'}: the certificate {verdict} it\n")
        if spectral is not None:
            out.write(f"  spectral (constant delay, linear part): stable up to about {spectral:.4g} s\n")
    return 0 if res["margin"] is not None else 1


def _margin_sampled(args: argparse.Namespace, sys_, source: str, F: np.ndarray, out) -> int:
    """``riplmi margin --class sampled``: the gain's loop as the sample-and-hold runs it (samples
    at most ``--period`` apart, each up to ``--jitter`` late, applied a constant latency after its
    nominal instant; docs/dd-loop.md, "A given gain"): whether its own ``--latency`` has a
    certificate, and the largest latency with one of its own. Exit 0 when its own is certified."""
    T, j, lat = args.period, args.jitter, args.latency
    if not lat >= j:
        raise UsageError(f"--latency: {lat:g} s must be at least --jitter {j:g} s in the sampled class "
                         "(a sample is applied no earlier than it is taken)")
    if not args.upper >= T + 2 * j:
        raise UsageError(f"--upper: {args.upper:g} s must be at least --period + 2 --jitter = {T + 2 * j:g} s")
    own = synthesis.synthesize(sys_, "dd-loop", loop_delay=T + j + lat, period=T, jitter=j, gain=F)
    covered = bool(own.feasible)
    found = synthesis.max_loop_delay(sys_, upper=args.upper, resolution=1e-4, period=T, jitter=j, gain=F)
    h = found.loop_search.get("certified")
    latency = None if h is None else h - T - j
    cls = {"class": "sampled", "order": None, "label": f"sampled-and-held (T <= {T:g} s, jitter <= {j:g} s), "
                                                    "Wirtinger's sawtooth + reciprocally convex",
           "delays": "every sampling interval up to T, each sample up to the jitter late, applied a constant latency after it"}
    report = {"system": sys_.name, "controller": source, "F": F.ravel().tolist(), "delay_class": cls,
              "period": T, "jitter": j, "latency": lat, "covered": covered,
              "certified": h, "certified_latency": latency,
              "relative_margin": (own.verification or {}).get("margin")}
    if args.json:
        out.write(json.dumps(report) + "\n")
        return 0 if covered else 1
    best = "none" if latency is None else f"{latency * 1e3:.4g} ms (loop-delay bound {h * 1e3:.4g} ms)"
    out.write(f"{sys_.name}, controller {source}: the sample-and-hold of u = F x(s_k), {1 / T:g} Hz, each sample up to "
              f"{j * 1e6:g} us late\n"
              f"  class: {cls['label']} ({cls['delays']}; each certificate covers its own latency)\n"
              f"  its latency {lat * 1e3:g} ms: {'certified' if covered else 'NOT certified'}\n"
              f"  the largest latency with a certificate of its own: {best}\n")
    return 0 if covered else 1


def _scenario_of(args: argparse.Namespace):
    """The scenario of ``--scenario``, on ``--rig`` when given. (The scenario's modules are
    imported here and in its callers, not at the top: they load MuJoCo, which ``--delay-system``
    and a gain's margin do not need.)"""
    from riplmi.rig import scenarios

    sc = scenarios.get(args.scenario)
    return sc if getattr(args, "rig", None) is None else scenarios.on_rig(sc, args.rig)


def _gain_of(sc) -> np.ndarray:
    """The scenario's gain (designed or read as the scenario says), a C-contiguous 2-D array."""
    from riplmi.loop import closed_loop

    F, *_ = closed_loop.resolve_gain(sc, sc.tau)
    return np.ascontiguousarray(np.atleast_2d(F), dtype=float)


def _envelope_cell(got: dict | None, note: str) -> dict:
    """An envelope certificate of a loop (``envelope.certified_at``) as the sampled class's
    results report it: ``covered``, with its sector, region and bounds, or a ``note``."""
    if got is None:
        return {"covered": False, "note": note}
    return {"covered": True, **{k: got[k] for k in ("sector", "region", "bounds")}}


def _margin_of_scenario(args: argparse.Namespace, out) -> int:
    """``riplmi margin --scenario NAME``: the certificates of a scenario's own sampled loop, with
    the true state and through its estimator; exit 0 when the loop through its estimator is
    covered (with the true state for ``ideal``), 1 when not."""
    from riplmi.suite import margins
    from riplmi.rig import scenarios
    from riplmi.rig.scenarios import loop_delay_bound

    sc = _scenario_of(args)
    F = _gain_of(sc)
    own = loop_delay_bound(sc, jitter=True)
    state = margins.certified_gain(F, sc)
    state_class = loop_class(state.get("order", 0))
    rep: dict = {"scenario": sc.name, "rig": sc.rig or "paper", "design_system": sc.design_system, "controller": sc.controller, "F": F.ravel().tolist(), "estimator": sc.estimator,
                 "delay_class": state_class,
                 "own_loop": own, "state": {"certified": state["loop"], "covered": state["loop"] is not None and state["loop"] >= own}}
    env = margins.certified_envelope(F, sc)
    rep["from_start"] = {"certified": env["loop"], "covered": env["loop"] is not None and env["loop"] >= own,
                         "delay_class": loop_class(env.get("order", 0)), **{k: env[k] for k in ("x0", "sector", "region", "bounds", "note") if k in env}}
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
                                    "note": through.get("note", ""), "delay_class": LOOP_CLASS}
        if sc.estimator == "kalman" and not covered and rep["from_start"]["covered"]:
            # from the start: the box the state loop's envelope proves, the first one tried
            ke = margins.kalman_envelope(F, sc, box=rep["from_start"]["region"])
            rep["through_estimator"]["from_start"] = {"delay_class": envelope.CLASS, **ke}
            covered = bool(ke["covered"])
        ok = covered
    else:
        ok = rep["state"]["covered"] or rep["from_start"]["covered"]
        if sc.estimator != "ideal":
            rep["through_estimator"] = {"certified_actuation": None, "covered": None,
                                        "note": f"the {sc.estimator} estimator is not a linear filter of the loop's state"}
    if args.json:
        out.write(json.dumps(jsonable(rep), allow_nan=False) + "\n")
        return 0 if ok else 1
    fmt = lambda v: "none" if v is None else f"{v * 1e3:.3g} ms"  # noqa: E731
    out.write(f"scenario {sc.name}, controller {sc.controller}: this loop has h <= {own * 1e3:.3g} ms "
              f"({scenarios.chain_text(sc)}, actuation delay {sc.actuation_delay * 1e3:g} ms)\n"
              f"  class: {state_class['label']} with the true state, {LOOP_CLASS['label']} through an estimator "
              f"({LOOP_CLASS['delays']})\n"
              f"  with the true state: u = F x(t - h) certified for h <= {fmt(state['loop'])}: "
              f"{'covered' if rep['state']['covered'] else 'NOT covered'}\n")
    e = rep["from_start"]
    if e["certified"] is None:
        out.write(f"  from its start (the envelope): {e.get('note', 'none')}\n")
    else:
        reg = ", ".join(f"{r:.3g}" for r in e["region"])
        out.write(f"  from its start x0 = {e['x0']} (the envelope, {e['delay_class']['label']}): u = F x(t - h) certified for "
                  f"h <= {fmt(e['certified'])}, {envelope.sector_text(e['sector'])} on |x| <= ({reg}), the box it proves the "
                  f"state never leaves: {'covered' if e['covered'] else 'NOT covered'}\n")
    if "through_estimator" in rep:
        t = rep["through_estimator"]
        if t["covered"] is None:
            out.write(f"  through the estimator: {t['note']}\n")
        else:
            out.write(f"  through its {sc.estimator} estimator: extra actuation delay certified {fmt(t['certified_actuation'])} "
                      f"on top of the loop without it; this loop: {'covered' if t['covered'] else 'NOT covered'}"
                      f"{'' if not t['note'] else ' (' + t['note'] + ')'}\n")
            k = t.get("from_start")
            if k is not None:
                out.write("  through its kalman estimator from its start (the envelope, the filter starting from "
                          + (f"x^ = x0): this loop covered, {envelope.sector_text(k['sector'])} on |x| <= "
                             f"({', '.join(f'{r:.3g}' for r in k['region'])})\n" if k["covered"] else f"x^ = x0): {k['note']}\n"))
    return 0 if ok else 1


def _margin_of_scenario_sampled(args: argparse.Namespace, out) -> int:
    """``riplmi margin --scenario NAME --class sampled``: the scenario's own loop in the sampled
    class (docs/loop-analysis.md): every held signal's delay the sawtooth of its sample, from its
    constant part (the latency and the measurement and actuation delays), the jitter read as the
    rollout reads it (the positions read late, and the command applied as late: each command's
    hold longer by up to the jitter). With the true state: whether this loop has a certificate, and the largest
    latency with one of its own; from the scenario's start (the envelope, ``rip-mujoco`` and the
    rigs); through its Kalman or filtered estimator, whether this loop has a certificate (the Kalman
    filter's from the start too). Exit 0 when the loop through its estimator is covered (with the
    true state, or from the start, for the others), 1 when not."""
    from riplmi.loop import engine
    from riplmi.suite import margins
    from riplmi.rig import scenarios
    from riplmi.rig.scenarios import loop_delay_bound

    sc = _scenario_of(args)
    F = _gain_of(sc)
    sys_ = engine.design_of(sc)
    T = 1.0 / sc.control_rate
    latency = loop_delay_bound(sc, jitter=False) - T  # the constant part: latency, measurement, actuation
    jit = (margins.RIP_POSITIONS, float(sc.jitter))
    cls = SAMPLED_LOOP_CLASS
    own = certificates.loop_certified(sys_, F, jitter=jit, h=latency, delay_class="sampled", period=T)
    best = certificates.loop_margin(sys_, F, jitter=jit, delay_class="sampled", period=T)
    state = {"certified": bool(own["certified"]), "largest_latency": best["margin"]}
    rep: dict = {"scenario": sc.name, "rig": sc.rig or "paper", "design_system": sc.design_system, "controller": sc.controller,
                 "F": F.ravel().tolist(), "estimator": sc.estimator, "delay_class": cls, "period": T, "latency": latency,
                 "jitter": float(sc.jitter), "state": state}
    box = None
    if envelope.applies(sys_):
        env = envelope.certified_at(sys_, F, list(sc.x0), latency, jitter=jit, delay_class="sampled", period=T)
        rep["from_start"] = {"x0": list(sc.x0), **_envelope_cell(env, f"no envelope certificate of this loop from x0 = {list(sc.x0)}")}
        box = None if env is None else env["region"]
    if sc.estimator == "kalman":
        if sys.stderr.isatty() and not args.json:
            print("riplmi margin: certifying the loop through its Kalman filter (an LMI of side about 100, seconds)", file=sys.stderr)
        obs = margins.observer_of(F, sc)
        k = certificates.loop_certified(sys_, F, observer=obs, delay_class="sampled")
        through = {"covered": bool(k["certified"])}
        if not through["covered"] and box is not None:
            ke = envelope.certified_at(sys_, F, list(sc.x0), 0.0, observer=obs, box=box, delay_class="sampled")
            through["from_start"] = _envelope_cell(ke, f"no envelope certificate through the Kalman filter from x0 = {list(sc.x0)}")
        rep["through_estimator"] = through
        ok = through["covered"] or bool(through.get("from_start", {}).get("covered"))
    elif sc.estimator == "filtered":
        # (the filtered loop's output delay is the latency: the actuation delay is the extra h)
        f = certificates.loop_certified(sys_, F, filtered=margins.filtered_of(sc), h=float(sc.actuation_delay), delay_class="sampled")
        rep["through_estimator"] = {"covered": bool(f["certified"])}
        ok = rep["through_estimator"]["covered"]
    else:
        ok = state["certified"] or bool(rep.get("from_start", {}).get("covered"))
        if sc.estimator != "ideal":
            rep["through_estimator"] = {"covered": None, "note": f"the {sc.estimator} estimator is not a linear filter of the loop's state"}
    if args.json:
        out.write(json.dumps(jsonable(rep), allow_nan=False) + "\n")
        return 0 if ok else 1
    fmt = lambda v: "none" if v is None else f"{v * 1e3:.3g} ms"  # noqa: E731
    yes = lambda c: "covered" if c else "NOT covered"  # noqa: E731
    late = f", up to {sc.jitter * 1e6:g} us later with its jitter" if sc.jitter > 0 else ""
    out.write(f"scenario {sc.name}, controller {sc.controller}: each sample held {T * 1e3:g} ms and applied "
              f"{latency * 1e3:.3g} ms after it is taken{late} ({scenarios.chain_text(sc)})\n"
              f"  class: {cls['label']} ({cls['delays']})\n"
              f"  with the true state: this loop {yes(state['certified'])}; the largest latency with a certificate of its own "
              f"{fmt(state['largest_latency'])}\n")
    e = rep.get("from_start")
    if e is not None:
        out.write(f"  from its start x0 = {e['x0']} (the envelope): this loop {yes(e['covered'])}"
                  + (f", {envelope.sector_text(e['sector'])} on |x| <= ({', '.join(f'{r:.3g}' for r in e['region'])})\n"
                     if e["covered"] else f" ({e['note']})\n"))
    t = rep.get("through_estimator")
    if t is not None:
        if t["covered"] is None:
            out.write(f"  through the estimator: {t['note']}\n")
        else:
            out.write(f"  through its {sc.estimator} estimator: this loop {yes(t['covered'])}\n")
            k = t.get("from_start")
            if k is not None:
                out.write(f"  through its kalman estimator from its start (the filter starting from x^ = x0): this loop "
                          f"{yes(k['covered'])}" + (f", {envelope.sector_text(k['sector'])}\n" if k["covered"] else f" ({k['note']})\n"))
    return 0 if ok else 1


#: What each class's window means, for the text output.
_CLASS_TEXT = {
    "constant": "every constant delay h",
    "fast-varying": "every delay h(t) varying however fast",
    "rate-bounded": "every delay h(t) with a bounded rate",
    "sampled": "every constant sampling period T (x(t_k) held)",
    "aperiodic": "every sequence of sampling periods T_k (x(t_k) held)",
}


def _delays_text(ds) -> str:
    """The delays of a system with several delayed terms, as the text output names them."""
    return ", ".join(f"h_{i + 1} = {d.ratio:g} h" if d.ratio > 0 else f"h_{i + 1} = {d.delay:g} s (fixed)"
                     for i, d in enumerate(ds.delayed))


def _check_several(ds, cls: str, args: argparse.Namespace) -> None:
    """The classes and options a system with several delayed terms takes (docs/delay-classes.md)."""
    from riplmi.design.delay_systems import MULTI_CLASSES

    if cls not in MULTI_CLASSES:
        raise UsageError(f"--class: the {cls} class takes one delayed term; {ds.name} has {len(ds.delayed)} "
                         f"(several: {', '.join(MULTI_CLASSES)})")
    fixed = next((i for i, d in enumerate(ds.delayed) if d.delay > 0), None)
    if cls == "constant" and fixed is not None:
        raise UsageError(f"delayed[{fixed}].delay: the constant class of several delays takes ratios only "
                         "(a fixed delay among scaled ones: --class fast-varying)")
    if cls == "fast-varying" and args.order is not None and args.order != 0:
        raise UsageError("--order: the fast-varying class of several delayed terms has order 0 (Jensen) only")


def _margin_of_delay_system(args: argparse.Namespace, out) -> int:
    """``riplmi margin --delay-system``: the certified window of a given delay system for a delay
    class, beside the exact limit; exit 0 when a window is certified, 1 when none is."""
    import riplmi._native as _native
    from riplmi.design import delay_systems

    # the highest order of the time-varying classes (above order 1 a sum-of-squares condition on
    # the delay, which grows with the order)
    top = _native.MAX_LEGENDRE_ORDER
    given = getattr(args, "given_flags", frozenset())
    ds = delay_systems.resolve(args.delay_system)
    cls = args.delay_class or ds.classes[0]
    if ds.several:
        _check_several(ds, cls, args)
    if args.order is not None and cls not in ("constant", "fast-varying", "rate-bounded"):
        raise UsageError(f"--order: applies to --class constant, fast-varying and rate-bounded only "
                         f"(the {cls} class has one functional)")
    if args.order is not None and cls in ("fast-varying", "rate-bounded") and args.order > top:
        raise UsageError(f"--order: the {cls} class has orders 0 (Jensen), 1 (Wirtinger) and Bessel-Legendre "
                         f"orders up to {top}")
    if args.order is not None and args.order >= 1 and cls == "fast-varying" and args.lower is not None:
        raise UsageError(f"--order {args.order} and --lower exclude each other (an interval delay is certified at order 0)")
    default = (2 if cls == "constant" else (0 if args.lower is not None or ds.several else 1) if cls == "fast-varying"
               else 1 if cls == "rate-bounded" else 0)
    order = default if args.order is None else args.order
    if args.cells is not None and cls != "aperiodic":
        raise UsageError(f"--cells: applies to --class aperiodic only (the {cls} class finds its own cells)")
    if (args.rate is not None) != (cls == "rate-bounded"):
        raise UsageError("--rate: the rate-bounded class needs it" if args.rate is None
                         else f"--rate: applies to --class rate-bounded only, not {cls}")
    if args.lower is not None and cls not in ("fast-varying", "sampled", "aperiodic"):
        raise UsageError(f"--lower: applies to --class fast-varying, sampled or aperiodic, not {cls} "
                         "(the constant class finds its window's lower end)")
    upper = args.upper if "--upper" in given else ds.upper
    extra = {k: v for k, v in (("cells", args.cells), ("rate", args.rate), ("lower", args.lower)) if v is not None}
    if cls in ("fast-varying", "rate-bounded") and order >= 3 and sys.stderr.isatty() and not args.json:
        print(f"riplmi margin: the {cls} class at order {order} solves a sum of squares of side "
              f"{order * (3 + 2 * order) * ds.A.shape[0]} per probe (minutes on two states)", file=sys.stderr)
    res = certificates.delay_margin(ds, delay_class=cls, order=order, upper=upper, **extra)
    rep = {"delay_system": ds.name, "description": ds.description, "class": cls, "order": order,
           "label": class_label(cls, order, args.rate), "rate": args.rate, **{k: res[k] for k in ("exact", "certified", "relative_margin", "margin_found")}}
    if ds.several:
        rep["delays"] = [{"ratio": d.ratio} if d.ratio > 0 else {"delay": d.delay} for d in ds.delayed]
    if res["certified"] is not None and res["exact"]:
        top = res["exact"] if cls in ("sampled", "aperiodic") else res["exact"][1]
        rep["ratio"] = res["certified"][1] / top if top else None
    if args.json:
        out.write(json.dumps(jsonable(rep), allow_nan=False) + "\n")
        return 0 if res["certified"] is not None else 1
    fmt = lambda v: format(v, ".5g")  # noqa: E731
    desc = ds.description or ("x' = A x + sum_i A_i x(t - h_i(t))" if ds.several else "x' = A x + Ad x(t - h(t))")
    out.write(f"{ds.name}: {desc}\n"
              f"  class: {rep['label']}\n")
    if ds.several:
        out.write(f"  delays: {_delays_text(ds)}; the window is of the common scale h\n")
    c, e = res["certified"], res["exact"]
    if c is None:
        out.write(f"  certified: none ({_CLASS_TEXT[cls]}; searched up to {upper:g} s)\n")
    else:
        out.write(f"  certified: {_CLASS_TEXT[cls]} in [{fmt(c[0])}, {fmt(c[1])}] s\n")
    if cls in ("sampled", "aperiodic"):
        if e is None:
            out.write(f"  exact (transition matrix): every constant period up to {upper:g} s is stable\n")
        else:
            bound = " (an upper bound for this class)" if cls == "aperiodic" else ""
            out.write(f"  exact (transition matrix): constant periods stable below {fmt(e)} s{bound}"
                      + (f": certified {rep['ratio']:.4f} of it" if "ratio" in rep else "") + "\n")
    elif e is None:
        out.write(f"  exact (characteristic roots): no constant delay up to {upper:g} s is stable\n")
    else:
        bound = " (an upper bound for this class)" if cls in ("fast-varying", "rate-bounded") else ""
        out.write(f"  exact (characteristic roots): constant delays stable in ({fmt(e[0])}, {fmt(e[1])}) s{bound}"
                  + (f": certified {rep['ratio']:.4f} of the upper end" if "ratio" in rep else "") + "\n")
    return 0 if c is not None else 1
