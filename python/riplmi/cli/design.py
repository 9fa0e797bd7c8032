"""``riplmi synth`` and ``riplmi system show|check``: a design, verified, and the systems it is made for."""

from __future__ import annotations

import argparse
import json
import sys

from riplmi.design import systems
from riplmi.review.report import jsonable
from riplmi.design.synthesis import synthesize
from riplmi.cli._common import UsageError, fmt_box, finite, fmt_matrix, system_of, fmt_vec


def synth(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi synth``: synthesise, verify, print; returns the exit code."""
    # the options' own rules first: a usage error needs no system
    loop_delay = getattr(args, "loop_delay", None)
    if args.method == "dd-loop" and loop_delay is None:
        raise UsageError("--loop-delay: required with --method dd-loop (seconds, or 'max' for the largest certified)")
    if args.method != "dd-loop" and loop_delay is not None:
        raise UsageError(f"--loop-delay: only --method dd-loop designs for a loop delay, not {args.method}")
    period, jitter = getattr(args, "period", None), getattr(args, "jitter", None)
    if period is not None and args.method != "dd-loop":
        raise UsageError(f"--period: only --method dd-loop designs for a sampled loop, not {args.method}")
    if jitter is not None and period is None:
        raise UsageError("--jitter: a property of the sampled class; give --period too")
    sys_ = system_of(args)
    check = systems.lipschitz_check(sys_)
    warnings = []
    if check["checked"] and not check["holds"]:
        warnings.append(
            f"L is not a bound for f on the box {fmt_box(check['region'])}: "
            f"sup |psi(x)|/|Lx| = {check['sector_ratio']:.4g} > 1 at x = {fmt_vec(check['sector_worst_x'])} "
            f"(incremental ratio {check['incremental_ratio']:.4g}, {check['samples']} samples)"
        )
    rel = getattr(args, "relative_margin", None)
    if loop_delay == "max":
        from riplmi.design.synthesis import max_loop_delay

        result = max_loop_delay(sys_, upper=args.loop_delay_upper, relative_margin=rel, period=period, jitter=jitter)
    else:
        result = synthesize(sys_, args.method, loop_delay=loop_delay, relative_margin=rel, period=period, jitter=jitter)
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
            if result.sampling is None:
                lines.append(f"search   certified loop-delay margin {cert} ({refused}; resolution {ls['resolution']:g} s, "
                             f"{len(ls['probes'])} probes)")
            else:
                # a sampled certificate is for its own latency: the search's figure is the largest
                # latency with one, not a margin below which every latency is covered
                sp = result.sampling
                lat = "none" if ls["certified"] is None else f"{ls['certified'] - sp['period'] - sp['jitter']:.6g} s (h = {cert})"
                lines.append(f"search   the largest latency with a certificate of its own: {lat} ({refused}; "
                             f"resolution {ls['resolution']:g} s, {len(ls['probes'])} probes)")
        if result.loop_delay is not None:
            lines.append(f"class    {result.delay_class}")
        if result.F is not None:
            lines += ["F =", fmt_matrix(result.F), f"B+ f(0) = {fmt_vec(result.feedforward.tolist())}"]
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


def loop_delay_arg(text: str) -> float | str:
    if text == "max":
        return "max"
    return finite("--loop-delay", nonneg=True)(text)


def system_show(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi system show NAME``: the system as a TOML system file."""
    out.write(system_of(args).to_toml())
    return 0


def system_check(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi system check NAME|FILE``: the numerical Lipschitz check; 1 when L is no bound."""
    sys_ = system_of(args)
    c = systems.lipschitz_check(sys_, samples=args.samples)
    if args.json:
        out.write(json.dumps(jsonable(c), allow_nan=False) + "\n")
    elif not c["checked"]:
        out.write(f"{sys_.name}: f is not known (only L and f(0)), nothing to check\n")
    else:
        verdict = "holds" if c["holds"] else "FAILS"
        out.write(
            f"{sys_.name}: L {verdict} on {fmt_box(c['region'])}: sup |psi(x)|/|Lx| = {c['sector_ratio']:.4g} "
            f"at x = {fmt_vec(c['sector_worst_x'])}; incremental {c['incremental_ratio']:.4g}; "
            f"{c['samples']} samples\n"
        )
    return 0 if (not c["checked"] or c["holds"]) else 1
