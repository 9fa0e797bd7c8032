"""What the command groups share: one-line usage errors, number parsing, the system options."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from riplmi.design import systems
from riplmi._native import RiplmiError


class UsageError(RiplmiError):
    """Bad command-line input."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block), exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def finite(name: str, kind: type = float, positive: bool = False, nonneg: bool = False):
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


def given_options(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in ("uncertainty_scale", "lipschitz", "tau") if getattr(args, k, None) is not None}


def check_options_used(args: argparse.Namespace, *specs: str | None) -> None:
    """An option (``--lipschitz``, ``--uncertainty-scale``) given to systems none of which uses it
    is an error, not silently ignored."""
    for k in given_options(args):
        if not any(s is not None and systems.uses(s, k) for s in specs):
            names = " or ".join(repr(s) for s in specs if s is not None)
            users = [n for n, o in systems.OPTIONS.items() if k in o]
            raise UsageError(f"--{k.replace('_', '-')}: not used by {names} (only by {', '.join(users)})")


def system_of(args: argparse.Namespace, spec: str | None = None, *, also: tuple[str | None, ...] = ()):
    """The system ``spec`` (default ``--system``) with the options it uses; an option used by
    neither it nor the systems in ``also`` is an error."""
    spec = args.system if spec is None else spec
    check_options_used(args, spec, *also)
    return systems.resolve(spec, **{k: v for k, v in given_options(args).items() if systems.uses(spec, k)})


def fmt_matrix(M: np.ndarray | None) -> str:
    if M is None:
        return "  (none)"
    return "\n".join("  [" + "  ".join(f"{v:11.5g}" for v in row) + " ]" for row in np.atleast_2d(M))


def fmt(v: Any, spec: str = ".4g") -> str:
    """A figure for the text output; ``-`` where there is none (a non-finite value is null)."""
    return "-" if v is None else format(v, spec)


def fmt_vec(v: list[float | None]) -> str:
    return "[" + ", ".join("free" if x is None else f"{x:.4g}" for x in v) + "]"


def fmt_box(h: list[float | None]) -> str:
    return " x ".join("free" if x is None or not math.isfinite(x) else f"[-{x:.4g}, {x:.4g}]" for x in h)


def index_list(text: str) -> list[int]:
    try:
        v = [int(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated state indices, got {text!r}") from None
    if not v or any(i < 0 for i in v) or len(set(v)) != len(v):
        raise argparse.ArgumentTypeError(f"expected distinct indices >= 0, got {text!r}")
    return v


def x0_list(text: str) -> list[float]:
    try:
        v = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v

# the paper's initial states
DEFAULT_X0 = {"example-a": [10.0, 4.0, -6.0], "rip-paper": [math.pi, -1.0, -4.0, 2.0], "rip-linearized": [math.pi, -1.0, -4.0, 2.0]}


def given_flags(argv: list[str]) -> frozenset[str]:
    """The long options written on a command line (``--x0=-5,8,4`` counts as ``--x0``): what the
    user asked for, as opposed to a default."""
    return frozenset(a.split("=", 1)[0] for a in argv if a.startswith("--") and len(a) > 2)


def refuse_with(args: argparse.Namespace, option: str, others: tuple[str, ...], why: str) -> None:
    """A one-line error when ``option`` was given together with any of ``others``, which it makes
    meaningless (``why`` says so): an option is never silently ignored."""
    given = getattr(args, "given_flags", frozenset())
    if option in given:
        clash = [o for o in others if o in given]
        if clash:
            raise UsageError(f"{option} and {clash[0]} exclude each other ({why})")
