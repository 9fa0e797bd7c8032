"""The ``riplmi`` command: a thin layer over the library.

Exit codes: 0 success (a feasible, verified synthesis), 1 a negative result (infeasible or
unverified; the JSON is still printed), 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import errno
import os
import re
import sys
from typing import Sequence

from riplmi.design import delay_systems, systems
from riplmi._native import RiplmiError
from riplmi.design.synthesis import METHODS

from riplmi.cli.cache import cache_clear, cache_info
from riplmi.cli._common import Parser, finite, given_flags, index_list, x0_list
from riplmi.cli.design import loop_delay_arg, synth, system_check, system_show
from riplmi.cli.margin import margin
from riplmi.cli.plant import parse_variant, plant_check, plant_linearize
from riplmi.cli.run import list_scenarios, run_scenario
from riplmi.cli.simulate import reproduce, simulate
from riplmi.cli.suite import sweep_cmd, validate

__all__ = ["main", "synth", "simulate", "reproduce", "system_show", "system_check", "parse_variant"]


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


def _parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="riplmi",
        description="Synthesise, verify and validate delay-robust LMI controllers.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def system_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("--uncertainty-scale", type=finite("--uncertainty-scale", nonneg=True),
                       help="multiply the uncertainty of example-a (10: the paper's 2nd scenario)")
        q.add_argument("--lipschitz", type=finite("--lipschitz", positive=True),
                       help="ell of rip-linearized (L = ell I)")
        q.add_argument("--tau", type=finite("--tau", nonneg=True), help="override the delay (s)")

    s = sub.add_parser("synth", help="synthesise and verify a controller")
    s.add_argument("--system", default="example-a",
                   help=f"built-in system ({', '.join(systems.names())}), a rig's rig:NAME|FILE, or a TOML file")
    s.add_argument("--method", default="di", choices=METHODS)
    s.add_argument("--loop-delay", type=loop_delay_arg, metavar="H|max",
                   help="dd-loop: the bound on the loop delay (s) to design for, or 'max' for the largest certified")
    s.add_argument("--loop-delay-upper", type=finite("--loop-delay-upper", positive=True), default=0.2, metavar="S",
                   help="with --loop-delay max: the largest bound tried (default 0.2 s)")
    s.add_argument("--period", type=finite("--period", positive=True), metavar="T",
                   help="dd-loop: design in the sampled class, samples at most T s apart (the latency is "
                        "the loop delay less T and the jitter; default: the fast-varying class)")
    s.add_argument("--jitter", type=finite("--jitter", nonneg=True), metavar="J",
                   help="with --period: each sample up to J s late (default 0)")
    s.add_argument("--relative-margin", type=finite("--relative-margin", nonneg=True), metavar="D",
                   help="the stated relative margin of the certificate (default 1e-2)")
    system_args(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=synth)

    mg = sub.add_parser("margin", help="the certified loop-delay margin of a gain (any method or a gain file)")
    mg.add_argument("--system", default="rip-linearized",
                    help=f"built-in system ({', '.join(systems.names())}), a rig's rig:NAME|FILE, or a TOML file")
    mg.add_argument("--controller", default="dd", help="paper, di, dd, dd-loop, or a TOML/JSON file with F")
    mg.add_argument("--scenario", metavar="NAME",
                    help="instead: the certificates of a scenario's own sampled loop, with the true state and through "
                         "its estimator (the Kalman filter or the filtered difference)")
    mg.add_argument("--rig", metavar="NAME|FILE",
                    help="with --scenario: the scenario on a rig (a preset or a rig file), designed for it (rig:NAME)")
    mg.add_argument("--design-loop-delay", type=loop_delay_arg, metavar="H|max",
                    help="with --controller dd-loop: the loop delay it is designed for")
    mg.add_argument("--filtered", type=finite("--filtered", positive=True), metavar="HZ",
                    help="certify the loop through the filtered-difference estimator at this bandwidth")
    mg.add_argument("--positions", type=index_list, metavar="I,J", help="the measured positions, each rate the next state (default 0,2): the filtered estimator's inputs, and the angles the jitter makes late")
    mg.add_argument("--period", type=finite("--period", positive=True), default=0.002, help="control period (s; default 0.002)")
    mg.add_argument("--latency", type=finite("--latency", nonneg=True), default=0.001, help="computation latency (s; default 0.001)")
    mg.add_argument("--jitter", type=finite("--jitter", nonneg=True), default=5e-5, help="sampling jitter bound (s; default 5e-5)")
    mg.add_argument("--upper", type=finite("--upper", positive=True), default=0.5,
                    help="the largest delay tried (s; default 0.5; with --delay-system the file's, else 10)")
    mg.add_argument("--delay-system", metavar="NAME|FILE",
                    help="instead: a given delay system x' = A x + Ad x(t - h(t)) with no input and no gain (a TOML "
                         "file with A and Ad, or B and K, or [[delayed]] tables of Ad and ratio or delay for several "
                         f"delayed terms; or a built-in benchmark: {', '.join(delay_systems.names())})")
    mg.add_argument("--class", dest="delay_class", choices=delay_systems.CLASSES, metavar="CLASS",
                    help="with --delay-system: the delay class to certify (constant, fast-varying, rate-bounded, sampled, "
                         "aperiodic; "
                         "default: the first of the file's classes); for a gain: fast-varying (the default) or sampled "
                         "(the sample-and-hold of --period and --jitter, its latency searched)")
    mg.add_argument("--order", type=finite("--order", kind=int, nonneg=True), metavar="N",
                    help="with --class constant: the Bessel-Legendre order (0: Jensen's inequality; default 2); with "
                         "--class fast-varying or rate-bounded: 0 (Jensen) or 1 (Wirtinger; the default)")
    mg.add_argument("--rate", type=finite("--rate", nonneg=True), metavar="MU",
                    help="with --class rate-bounded: the bound on the delay's rate, dh/dt <= MU < 1")
    mg.add_argument("--lower", type=finite("--lower", nonneg=True), metavar="S",
                    help="with --class fast-varying, sampled or aperiodic: the delays' (periods') lower bound (default 0)")
    mg.add_argument("--cells", type=finite("--cells", kind=int, positive=True), metavar="M",
                    help="with --class aperiodic: the cells of periods sharing one matrix (default 64)")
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
    chk.add_argument("--samples", type=finite("--samples", kind=int, positive=True), default=20000)
    chk.add_argument("--json", action="store_true")
    chk.set_defaults(func=system_check)
    lst = sysub.add_parser("list", help="list the built-in systems")
    lst.set_defaults(func=lambda a, out=sys.stdout: (out.write("\n".join(systems.names()) + "\n"), 0)[1])

    sim = sub.add_parser("simulate", help="simulate the paper's delay plant under a controller")
    sim.add_argument("--system", default="example-a", help="built-in system or a TOML file")
    sim.add_argument("--controller", default="paper", help="paper (printed gain), di, dd, or a TOML/JSON file with F")
    sim.add_argument("--design-system", help="synthesise di/dd on this system instead (e.g. rip-linearized)")
    sim.add_argument("--x0", type=x0_list, help="initial state a,b,c (default: the paper's)")
    system_args(sim)
    sim.add_argument("--t-end", type=finite("--t-end", nonneg=True), default=20.0)
    sim.add_argument("--dt", type=finite("--dt", positive=True), default=1e-3, help="step; must divide tau")
    sim.add_argument("--no-uncertainty", action="store_true", help="simulate the nominal plant")
    sim.add_argument("--sgn-smoothing", type=finite("--sgn-smoothing", positive=True), help="sgn(v) -> tanh(v/eps)")
    sim.add_argument("--json", action="store_true")
    sim.add_argument("--save", metavar="FILE.rrd", help="write a Rerun recording")
    sim.add_argument("--plot", metavar="FILE.png", help="write a figure")
    sim.set_defaults(func=simulate)

    r = sub.add_parser("run", help="the main job: the MuJoCo pendulum in closed loop with the LMI controller")
    r.add_argument("--scenario", default="balance", help="a scenario of 'riplmi scenarios' (default balance)")
    r.add_argument("--rig", metavar="NAME|FILE",
                   help="run on a rig (a preset: paper, qube-servo-3; or a rig file), designed for it (rig:NAME); "
                        "default the paper's rig")
    r.add_argument("--tau", type=finite("--tau"), help="the plant's delay (s), default the scenario's (2)")
    r.add_argument("--measurement-delay", type=finite("--measurement-delay"), help="loop measurement delay (s)")
    r.add_argument("--actuation-delay", type=finite("--actuation-delay"), help="loop actuation delay (s)")
    r.add_argument("--duration", type=finite("--duration", positive=True), help="seconds of simulated time")
    r.add_argument("--gain", metavar="FILE", help="a TOML/JSON file with F instead of the scenario's controller")
    r.add_argument("--control-rate", type=finite("--control-rate", positive=True), metavar="HZ",
                   help="control rate (Hz), default the scenario's (500)")
    r.add_argument("--estimator", choices=("kalman", "filtered", "difference", "ideal"),
                   help="velocity estimator, default the scenario's (kalman)")
    r.add_argument("--estimator-bandwidth", type=finite("--estimator-bandwidth", positive=True), metavar="HZ",
                   help="cut-off of the filtered derivative (Hz)")
    r.add_argument("--latency", type=finite("--latency", nonneg=True), metavar="S", help="computation latency (s)")
    r.add_argument("--jitter", type=finite("--jitter", nonneg=True), metavar="S", help="largest sampling jitter (s)")
    r.add_argument("--sensor-noise", type=finite("--sensor-noise", nonneg=True), metavar="RAD",
                   help="encoder noise standard deviation (rad)")
    r.add_argument("--seed", type=finite("--seed", kind=int, nonneg=True), help="seed of the noise and jitter")
    r.add_argument("--timestep", type=finite("--timestep", positive=True), metavar="S", help="physics timestep (s)")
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
    va.add_argument("--rig", action="append", metavar="NAME|FILE",
                    help="run every MuJoCo scenario on this rig (a preset or a rig file; repeat for several), in place "
                         "of the matrix's own rigs")
    va.add_argument("--out", default="out/validate", help="output directory")
    va.add_argument("--jobs", type=finite("--jobs", kind=int, positive=True), default=1, help="processes (and sweep threads)")
    va.add_argument("--seed", type=finite("--seed", kind=int, nonneg=True), help="override the sweep's seed")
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
    sw.add_argument("--jobs", type=finite("--jobs", kind=int, positive=True),
                    help="local: threads; ray without --address: CPUs of the local cluster (default: all cores)")
    sw.add_argument("--chunk", type=finite("--chunk", kind=int, positive=True), default=64,
                    help="samples per chunk (one native batch, one Ray task; default 64)")
    sw.add_argument("--samples", type=finite("--samples", kind=int, positive=True), help="override the spec's count")
    sw.add_argument("--seed", type=finite("--seed", kind=int, nonneg=True), help="override the spec's seed")
    sw.add_argument("--duration", type=finite("--duration", positive=True), help="override the rollouts' duration (s)")
    sw.add_argument("--method", choices=("monte-carlo", "sobol", "grid"), help="override the spec's sampler")
    sw.add_argument("--metric", default="max_abs_alpha", help="the metric of the maps (default max_abs_alpha)")
    sw.add_argument("--resume", action="store_true", help="run only the samples not yet in OUT's dataset")
    sw.add_argument("--rerun", type=finite("--rerun", kind=int, nonneg=True), metavar="INDEX",
                    help="re-run sample INDEX of the sweep in --out (with --save: a recording)")
    sw.add_argument("--save", metavar="FILE.rrd", help="with --rerun: write a Rerun recording")
    sw.set_defaults(func=sweep_cmd)

    rep = sub.add_parser("reproduce", help="reproduce the paper's examples: figures, recordings, report")
    rep.add_argument("--out", default="out/reproduce", help="output directory")
    rep.set_defaults(func=reproduce)

    pl = sub.add_parser("plant", help="the MuJoCo pendulum")
    plsub = pl.add_subparsers(dest="plant_command", required=True, metavar="ACTION")
    lin = plsub.add_parser("linearize", help="MuJoCo linearisation at upright against the analytic one and (12)")
    lin.add_argument("--rig", metavar="NAME|FILE",
                     help="a rig (preset name or rig file): its linearisation against the analytic Furuta one")
    lin.add_argument("--json", action="store_true")
    lin.set_defaults(func=plant_linearize)
    chkp = plsub.add_parser("check", help="compile a variant and run it 1 s under random control")
    chkp.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                      help="a RipVariant field, e.g. play=0.01 (repeatable)")
    chkp.add_argument("--mjcf", help="MJCF file (default mjcf/rip/scene.xml)")
    chkp.add_argument("--rig", metavar="NAME|FILE",
                      help="check a rig (preset name or rig file): linearisation, unstable pole and hanging frequency "
                           "against the analytic Furuta formula, free decay, breakaway")
    chkp.set_defaults(func=plant_check)

    b = sub.add_parser("bench", help="benchmarks (print figures; not tests)")
    b.add_argument("what", choices=["synth", "simulate", "closed_loop", "run", "validate", "sweep", "signals", "certificates"])
    b.add_argument("--repeat", type=finite("--repeat", kind=int, positive=True), default=None,
                   help="repetitions (default 20; run, signals and certificates: 3)")
    b.add_argument("--samples", type=finite("--samples", kind=int, positive=True),
                   help="sweep: samples of the benchmark sweep (default 512)")
    b.set_defaults(func=_bench)

    ca = sub.add_parser("cache", help="the certificate cache: where it is, how big; clear it")
    casub = ca.add_subparsers(dest="cache_command", required=True, metavar="ACTION")
    ci = casub.add_parser("info", help="the cache's folder, entries and size")
    ci.add_argument("--json", action="store_true")
    ci.set_defaults(func=cache_info)
    casub.add_parser("clear", help="remove every entry").set_defaults(func=cache_clear)

    _add_no_cache(sub)
    return p


def _add_no_cache(sub: argparse._SubParsersAction) -> None:
    """``--no-cache`` on every command (each leaf of the command tree)."""
    for q in sub.choices.values():
        inner = [a for a in q._actions if isinstance(a, argparse._SubParsersAction)]
        if inner:
            _add_no_cache(inner[0])
        else:
            q.add_argument("--no-cache", action="store_true",
                           help="compute every certificate afresh: read and write no cache entry")


def _bench(args: argparse.Namespace, out=sys.stdout) -> int:
    from riplmi.cli import bench

    if args.what == "sweep":
        return bench.sweep(samples=args.samples or 512, out=out)
    if args.what in ("run", "signals", "certificates"):  # seconds or processes a repeat: a few by default
        return getattr(bench, args.what)(repeat=args.repeat or 3, out=out)
    return getattr(bench, args.what)(repeat=args.repeat or 20, out=out)


def _sigterm(signum, frame):  # noqa: ARG001
    # SIGTERM (what CI sends on cancel) stops the work as Ctrl-C does: cleanly, nothing half-written
    raise KeyboardInterrupt


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


#: The log filter of rerun's Rust side for the commands: warnings, but not the file sink's and
#: the recording stream's on a failed write, which the command reports itself.
RERUN_LOG = "warn,re_log_encoding=off,re_sdk::recording_stream=off"

#: errno values of a write the device refused (not a bug): full, over quota, read-only, I/O error
_WRITE_ERRNOS = {getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EROFS", "EIO", "EFBIG", "EPIPE") if hasattr(errno, n)}


def _flushed(code: int) -> int:
    """``code``, once what was written to stdout is flushed (a full device fails here, inside
    main's handlers, not in the interpreter's exit as a traceback)."""
    sys.stdout.flush()
    return code


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush of what could not be written
    prints nothing."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``riplmi`` command.

    Exit codes: 0 success, 1 a negative result, 2 bad input (one line on stderr naming the field),
    3 an internal error (one line; ``RIPLMI_TRACEBACK=1`` prints the traceback), 130 interrupted
    (Ctrl-C or SIGTERM; what was complete is kept, nothing half-written is left)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm)
    # rerun's file sink logs a failed write (a full disk) on lines of its own and carries on; the
    # command reports it as its one line (riplmi.review.recording.move_whole): those lines muted
    # unless the user set RUST_LOG (read when rerun is first imported, after this)
    os.environ.setdefault("RUST_LOG", RERUN_LOG)
    parser = _parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    cmd = "riplmi"
    try:
        argv = _join_negative_lists(raw)
        args = parser.parse_args(argv)
        args.given_flags = given_flags(argv)
        cmd = f"riplmi {args.command}"
        if not getattr(args, "no_cache", False):
            return _flushed(int(args.func(args)))
        before = os.environ.get("RIPLMI_NO_CACHE")
        os.environ["RIPLMI_NO_CACHE"] = "1"  # (the workers of validate inherit it)
        try:
            return _flushed(int(args.func(args)))
        finally:
            if before is None:
                del os.environ["RIPLMI_NO_CACHE"]
            else:
                os.environ["RIPLMI_NO_CACHE"] = before
    except RiplmiError as e:
        print(f"{cmd}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{cmd}: interrupted (what was complete is saved, nothing half-written is left)", file=sys.stderr)
        return 130
    except SystemExit:
        raise
    except BrokenPipeError:
        _drop_stdout()
        return 1
    except OSError as e:
        if e.errno not in _WRITE_ERRNOS:
            if os.environ.get("RIPLMI_TRACEBACK"):
                raise
            print(f"{cmd}: internal error: {type(e).__name__}: {_one_line(e)} "
                  "(a bug in riplmi; RIPLMI_TRACEBACK=1 shows where)", file=sys.stderr)
            return 3
        # the device, not riplmi: a full disk (stdout on /dev/full), a read-only or quota-bound target
        _drop_stdout()
        where = f": {e.filename}" if e.filename else " (standard output or a file written)"
        print(f"{cmd}: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        return 1
    except Exception as e:  # noqa: BLE001 - a bug, not bad input: one line, the traceback on request
        if os.environ.get("RIPLMI_TRACEBACK"):
            raise
        print(f"{cmd}: internal error: {type(e).__name__}: {_one_line(e)} "
              "(a bug in riplmi; RIPLMI_TRACEBACK=1 shows where)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
