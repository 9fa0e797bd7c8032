"""``riplmi validate``: the headless rollout suite for CI.

Runs a declarative matrix (TOML; ``matrix.toml`` beside this file is the default) of closed-loop
scenarios, decides pass or fail per scenario by its criteria, measures and predicts delay margins,
runs a robustness sweep, and writes ``report.md``, ``report.json``, ``junit.xml``, sweep plots and
a Rerun recording of every failure (every run with ``record_all``) — all into a temporary folder
moved into place at the end.

Outcomes: ``pass``; ``fail`` (expected to pass); ``xfail`` (expected to fail, and did); ``xpass``
(expected to fail, but passed: reported, not fatal); ``error`` (the run crashed; the rest still
run). The suite passes when no required scenario ends ``fail`` or ``error``.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time
import traceback
import xml.etree.ElementTree as ET
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields, replace
from multiprocessing import get_context
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from riplmi.rig import rigfile, scenarios as _scenarios
from riplmi._util.progress import Progress
from riplmi.design import envelope
from riplmi.design.certificates import LOOP_CLASS, STATE_LOOP_ORDER, loop_class
from riplmi.review.report import jsonable
from riplmi.review.style import no_boundary
from riplmi.loop.metrics import na_text
from riplmi._native import RiplmiError
from riplmi.rig.scenarios import Scenario

if TYPE_CHECKING:
    from riplmi.sweeps.sweep_run import Plan

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Matrix", "load_matrix", "validate", "DEFAULT_MATRIX", "MatrixError"]

DEFAULT_MATRIX = os.path.join(os.path.dirname(__file__), "matrix.toml")
_DDE_KEYS = {"kind", "description", "system", "uncertainty_scale", "x0", "controller", "duration", "dt", "expect",
             "reason", "required", "expect_outcome"}
DDE_OUTCOMES = ("converged", "bounded", "diverged")
_SWEEP_KEYS = {"scenario", "rig", "method", "samples", "seed", "duration", "ranges", "grid"}
_MARGIN_KEYS = {"scenario", "controllers", "duration", "max_delay", "ideal_scenario", "design_loop_delay", "large_play", "limit_cycle_duration"}


class MatrixError(RiplmiError):
    """A bad matrix file: the message names the file, the line and the key."""


def _line_of(text: str, section: list[str], key: str | None) -> int:
    """The line of ``key`` in table ``section`` (or of the table's header), 1-based; 0 if not found."""
    header = None
    want = ".".join(section)
    lines = text.splitlines()
    for i, raw in enumerate(lines, 1):
        line = raw.strip()
        m = re.match(r"^\[\s*([^\]]+?)\s*\]", line)
        if m:
            header = m.group(1).replace('"', "").replace(" ", "")
            if key is None and header == want:
                return i
            continue
        if key is not None and header == want and re.match(rf'^"?{re.escape(key)}"?\s*=', line):
            return i
    # a key that is a table of its own: its header
    if key is not None:
        sub = ".".join(section + [key])
        for i, raw in enumerate(lines, 1):
            m = re.match(r"^\[\s*([^\]]+?)\s*\]", raw.strip())
            if m and m.group(1).replace('"', "").replace(" ", "") == sub:
                return i
    # a key inside an inline table or a dotted path: the first line that mentions it
    if key is not None:
        for i, raw in enumerate(lines, 1):
            if re.search(rf"\b{re.escape(key)}\b", raw):
                return i
    return 0


@dataclass
class Matrix:
    """A parsed matrix."""

    path: str
    scenarios: dict[str, Any]  # name -> Scenario or a dde dict
    margins: dict[str, Any] | None
    sweep: dict[str, Any] | None
    swingup: dict[str, Any] | None = None
    #: the gain file ``--gain`` runs in every MuJoCo scenario (None: each scenario's own controller)
    gain: str | None = None
    #: per scenario the user's gain runs in place of a built-in controller whose failure the
    #: scenario expected: why it is reported, not required
    gain_notes: dict[str, str] = field(default_factory=dict)
    #: the rigs of the top-level ``rigs`` key, by the name each column shows (empty: no rigs,
    #: every scenario as it stands): name -> the preset's name or the rig file's path
    rigs: dict[str, str] = field(default_factory=dict)
    #: per case on a rig (``SCENARIO@RIG``): ``(scenario, rig name)``
    cases: dict[str, tuple[str, str]] = field(default_factory=dict)


#: The keys of a scenario's per-rig table ``on.RIG`` (what a scenario may expect differently on
#: one rig).
_ON_RIG_KEYS = ("expect", "reason", "required")


def _matrix_rigs(spec: Any, matrix_path: str, err) -> dict[str, str]:
    """The top-level ``rigs`` (or a scenario's ``rig``): column name -> spec; a rig file's path
    relative to the matrix file where it is there."""
    if not isinstance(spec, list) or not spec:
        raise err("must be a non-empty list of rigs (presets: " + ", ".join(rigfile.presets()) + "; or .toml files)")
    out: dict[str, str] = {}
    for v in spec:
        if not isinstance(v, str) or not v.strip():
            raise err(f"must list rigs by a preset's name or a rig file's path, got {v!r}")
        if v not in rigfile.presets() and not os.path.isabs(v) and not os.path.exists(v):
            near = os.path.join(os.path.dirname(os.path.abspath(matrix_path)), v)
            if os.path.exists(near):
                v = near
        try:
            r = rigfile.load_rig(v)
        except RiplmiError as e:
            raise err(str(e).removeprefix("rig: ")) from None
        if r.name in out:
            raise err(f"lists the rig {r.name!r} twice")
        out[r.name] = v
    return out


def load_matrix(path: str = DEFAULT_MATRIX, *, gain: str | None = None, rigs: list[str] | None = None) -> Matrix:
    """Parse and check a matrix file; a :class:`MatrixError` names the file, line and key. With
    ``rigs`` (``validate --rig``) the matrix runs on those rigs, in place of its own ``rigs``."""
    from riplmi._util import checks

    if rigs is not None:
        # checked before the file: the rigs are the command line's (a file's path relative to the
        # working directory), and so is the error
        rigs = [os.path.abspath(v) if isinstance(v, str) and v not in rigfile.presets() and os.path.exists(v) else v
                for v in rigs]
        _matrix_rigs(rigs, os.path.join(os.getcwd(), "-"), lambda msg: MatrixError(f"--rig: {msg}"))

    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise MatrixError(f"--matrix: must be a path, got {path!r}")
    path = os.fspath(path)
    try:
        raw = checks.read_file("--matrix", path, binary=True)
    except RiplmiError as e:
        raise MatrixError(str(e).replace("--matrix: cannot read ", "").replace("--matrix: ", "", 1)
                          if "cannot read" in str(e) else str(e)) from None
    if gain is not None:
        _check_rip_controller("--gain", gain)
    text = raw.decode("utf-8", errors="replace")
    if not text.strip():
        raise MatrixError(f"{path}: the file is empty: a matrix needs at least one [scenario.NAME] table")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        m = re.search(r"\(at line (\d+), column \d+\)", msg)
        line = int(m.group(1)) if m else len(text.splitlines())
        short = re.sub(r" \(at [^)]*\)", "", msg)
        raise MatrixError(f"{path}:{line}: {short}") from None

    def err(section: list[str], key: str | None, msg: str) -> MatrixError:
        line = _line_of(text, section, key)
        where = ".".join(section + ([key] if key else []))
        # a key the file does not spell out (a default) has no line: name the file alone
        return MatrixError(f"{path}:{line}: {where}: {msg}" if line else f"{path}: {where}: {msg}")

    def guard(section: list[str], key: str | None, fn, *a, **kw):
        """``fn(*a, **kw)``, its one-line RiplmiError as a MatrixError at ``section.key``."""
        try:
            return fn(*a, **kw)
        except MatrixError:
            raise
        except RiplmiError as e:
            msg = str(e)
            for prefix in (f"{key}: ", f"{key}: {key}: "):
                if key and msg.startswith(prefix):
                    msg = msg[len(prefix):]
            raise err(section, key, msg) from None

    for top in data:
        if top not in ("defaults", "scenario", "margins", "sweep", "swingup", "rigs"):
            raise err([], top, "unknown key (known: defaults, scenario, margins, sweep, swingup, rigs)")
    if rigs is not None:
        data["rigs"] = list(rigs)
    rigs = (_matrix_rigs(data["rigs"], path, lambda msg: err([], "rigs", msg)) if "rigs" in data else {})
    cases: dict[str, tuple[str, str]] = {}
    defaults = data.get("defaults", {})
    sc_fields = {f.name for f in fields(Scenario)} - {"name"}
    for k in defaults:
        if k not in sc_fields:
            raise err(["defaults"], k, "unknown key")
    tables = data.get("scenario", {})
    if not isinstance(tables, dict) or not tables:
        raise err([], "scenario", "needs at least one [scenario.NAME] table")
    out: dict[str, Any] = {}
    gain_notes: dict[str, str] = {}
    builtin = _scenarios.load()
    for name, t in tables.items():
        sec = ["scenario", name]
        if not isinstance(t, dict):
            raise err(["scenario"], name, "must be a table")
        if t.get("kind", "mujoco") == "dde":
            for k in t:
                if k not in _DDE_KEYS:
                    raise err(sec, k, f"unknown key for a dde scenario (known: {', '.join(sorted(_DDE_KEYS))})")
            d = {"kind": "dde", "name": name, "system": "example-a", "uncertainty_scale": 1.0, "controller": "paper",
                 "duration": 20.0, "dt": 1e-3, "expect": "pass", "reason": "", "required": True,
                 "expect_outcome": "converged", **t}
            if not isinstance(d.get("x0"), list) or not all(isinstance(v, (int, float)) for v in d["x0"]):
                raise err(sec, "x0", "must be a list of numbers")
            for k in ("uncertainty_scale", "duration", "dt"):
                if isinstance(d[k], bool) or not isinstance(d[k], (int, float)):
                    raise err(sec, k, f"must be a number, got {type(d[k]).__name__}")
            if d["expect"] not in ("pass", "fail"):
                raise err(sec, "expect", "must be 'pass' or 'fail'")
            if d["expect_outcome"] not in DDE_OUTCOMES:
                raise err(sec, "expect_outcome", f"must be one of {', '.join(DDE_OUTCOMES)}, got {d['expect_outcome']!r}")
            if "description" not in d:
                raise err(sec, None, "needs a description")
            _check_dde(d, sec, err, guard, "uncertainty_scale" in t)
            out[name] = d
            continue
        if t.get("kind", "mujoco") != "mujoco":
            raise err(sec, "kind", "must be 'mujoco' or 'dde'")
        base_name = t.get("base", "balance")
        if base_name not in builtin:
            raise err(sec, "base", f"unknown scenario '{base_name}' (known: {', '.join(builtin)})")
        base = builtin[base_name]
        kw: dict[str, Any] = {}
        own_rig = None
        if "rig" in t or "rig" in defaults:
            # the scenario on one rig of its own (through scenarios.on_rig, as the top-level rigs)
            rig_key = ["scenario", name] if "rig" in t else ["defaults"]
            v = t.get("rig", defaults.get("rig"))
            own_rig = _matrix_rigs([v], path, lambda msg: err(rig_key, "rig", msg.replace("must be a non-empty list of rigs", "must be a rig")))
        on = t.get("on", {})
        if not isinstance(on, dict):
            raise err(sec, "on", f"must be a table of rigs (on.RIG = {{ {', '.join(_ON_RIG_KEYS)} }}), got {type(on).__name__}")
        for rn, ov in on.items():
            if rn not in (own_rig or rigs):
                raise err(sec + ["on"], rn, f"not a rig of this scenario (its rigs: {', '.join(own_rig or rigs) or 'none'})")
            if not isinstance(ov, dict):
                raise err(sec + ["on"], rn, "must be a table")
            for k, v in ov.items():
                if k not in _ON_RIG_KEYS:
                    raise err(sec + ["on", rn], k, f"unknown key (known: {', '.join(_ON_RIG_KEYS)})")
                want = bool if k == "required" else str
                if not isinstance(v, want):
                    raise err(sec + ["on", rn], k, f"must be {want.__name__}, got {type(v).__name__}")
                if k == "expect" and v not in ("pass", "fail"):
                    raise err(sec + ["on", rn], k, "must be 'pass' or 'fail'")
        for k, v in {**defaults, **t}.items():
            if k in ("base", "kind", "rig", "on"):
                continue
            if k not in sc_fields:
                raise err(sec, k, f"unknown key (known: base, kind, {', '.join(sorted(sc_fields))})")
            want = type(getattr(base, k))
            if k == "x0":
                if not isinstance(v, list):
                    raise err(sec, k, f"must be a list, got {type(v).__name__}")
                v = tuple(v)
            elif want is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            elif k in ("variant", "criteria"):
                if not isinstance(v, dict):
                    raise err(sec, k, f"must be a table, got {type(v).__name__}")
                if k == "criteria":
                    for ck in v:
                        if ck not in _scenarios.CRITERIA:
                            raise err(sec, ck, f"criterion on an unknown metric (known: {', '.join(_scenarios.CRITERIA)})")
                    v = {**base.criteria, **v}
                else:
                    v = {**base.variant, **v}
            elif not isinstance(v, want) or isinstance(v, bool) != (want is bool):
                raise err(sec, k, f"must be {want.__name__}, got {type(v).__name__}")
            kw[k] = v
        if gain and kw.get("controller", base.controller) != gain:
            # the user's gain in place of the scenario's controller: the description says so
            # first; an expected failure was the built-in controller's (the printed gain's), not
            # this gain's: the scenario runs expecting a pass, reported and not required
            was = kw.get("controller", base.controller)
            label = _scenarios.controller_label(gain)
            kw["description"] = f"{label} in place of {_controller_words(was)}: {kw.get('description', base.description)}"
            kw["controller"] = gain
            if kw.get("expect", base.expect) == "fail":
                gain_notes[name] = (f"not applicable to a user gain as it stands: the matrix expects {_controller_words(was)} "
                                    f"to fail here ({kw.get('reason', base.reason)}); run with {label}, "
                                    "reported, not required")
                kw.update(expect="pass", required=False, reason="")
        try:
            s = replace(base, name=name, **kw)
            s.validate()
            _check_mujoco(s)
        except RiplmiError as e:
            msg = str(e)
            key = msg.split(":", 1)[0].split(".")[-1]
            raise err(sec, key, msg.split(": ", 1)[-1]) from None
        on_rigs = own_rig or rigs
        if not on_rigs:
            out[name] = s
            continue
        for rn, spec in on_rigs.items():
            case = f"{name}@{rn}"
            rsec = sec + ["on", rn] if rn in on else sec
            try:
                c = _scenarios.on_rig(s, spec)
                if rn in on:
                    c = replace(c, **on[rn])
                c = replace(c, name=case)
                c.validate()
                _check_mujoco(c)
            except RiplmiError as e:
                msg = str(e)
                key = msg.split(":", 1)[0].split(".")[-1]
                raise err(rsec, key, f"on the rig {rn}: " + msg.split(": ", 1)[-1]) from None
            out[case] = c
            cases[case] = (name, rn)
    margins = data.get("margins")
    if margins is not None:
        if not isinstance(margins, dict):
            raise err([], "margins", "must be a table [margins]")
        for k in margins:
            if k not in _MARGIN_KEYS:
                raise err(["margins"], k, f"unknown key (known: {', '.join(sorted(_MARGIN_KEYS))})")
        if not isinstance(margins.get("scenario", "balance"), str) or margins.get("scenario", "balance") not in {**builtin, **out}:
            raise err(["margins"], "scenario", "unknown scenario")
        if isinstance(out.get(margins.get("scenario", "balance")), dict):
            raise err(["margins"], "scenario", "must be a MuJoCo scenario, not a dde one")
        ctrls = margins.get("controllers", ["di"])
        if not isinstance(ctrls, list) or not ctrls:
            raise err(["margins"], "controllers", "must be a non-empty list")
        for c in ctrls:
            guard(["margins"], "controllers", _check_rip_controller, "controllers", c)
        if len(set(map(str, ctrls))) != len(ctrls):
            raise err(["margins"], "controllers", "lists a controller twice")
        for k, lo in (("duration", 0.0), ("max_delay", 0.0), ("large_play", 0.0), ("limit_cycle_duration", 0.0)):
            if k in margins:
                guard(["margins"], k, checks.number, k, margins[k], gt=lo)
        if "max_delay" in margins:
            guard(["margins"], "max_delay", checks.require, "max_delay", float(margins["max_delay"]), "MAX_MARGIN_DELAY",
                  "a delay (s) of")
        mname, mbase = guard(["margins"], "scenario", _section_scenario, Matrix(path, out, None, None), margins)
        for c in ctrls:
            guard(["margins"], "duration", _check_mujoco, mbase.with_(controller=c))
    sweep = data.get("sweep")
    if sweep is not None:
        from riplmi.sweeps import sweep as sw
        from riplmi.sweeps.sweep import AXES

        if not isinstance(sweep, dict):
            raise err([], "sweep", "must be a table [sweep]")
        for k in sweep:
            if k not in _SWEEP_KEYS:
                raise err(["sweep"], k, f"unknown key (known: {', '.join(sorted(_SWEEP_KEYS))})")
        method = sweep.get("method", "monte-carlo")
        if method not in ("monte-carlo", "grid", "sobol"):
            raise err(["sweep"], "method", "must be 'monte-carlo', 'sobol' or 'grid'")
        axes_key = "grid" if method == "grid" else "ranges"
        axes = sw.flatten_axes(sweep.get(axes_key))
        if not isinstance(axes, dict) or not axes:
            raise err(["sweep"], axes_key, "empty: give at least one parameter")
        sweep[axes_key] = axes
        if "rig" in sweep:
            sweep["rig"] = next(iter(guard(["sweep"], "rig", lambda v: _matrix_rigs([v], path, lambda msg: RiplmiError(
                msg.replace("must be a non-empty list of rigs", "must be a rig"))), sweep["rig"]).values()))
        for ax, vals in axes.items():
            if ax not in AXES:
                guard(["sweep", axes_key], ax, sw.check_axis, ax)
            if not isinstance(vals, list) or not vals or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                raise err(["sweep", axes_key], ax, "empty or not a list of numbers")
            if method != "grid" and (len(vals) != 2 or vals[0] > vals[1]):
                raise err(["sweep", axes_key], ax, "must be [lo, hi] with lo <= hi")
        n = sweep.get("samples", 64)
        if method != "grid" and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise err(["sweep"], "samples", "must be a whole number >= 1")
        if not isinstance(sweep.get("scenario", "balance"), str) or sweep.get("scenario", "balance") not in {**builtin, **out}:
            raise err(["sweep"], "scenario", "unknown scenario")
        if isinstance(out.get(sweep.get("scenario", "balance")), dict):
            raise err(["sweep"], "scenario", "must be a MuJoCo scenario, not a dde one")
        if "seed" in sweep:
            guard(["sweep"], "seed", checks.integer, "seed", sweep["seed"], ge=0)
        if "duration" in sweep:
            guard(["sweep"], "duration", checks.number, "duration", sweep["duration"], gt=0.0)
        # (a Sobol sweep has `samples` samples, as a Monte-Carlo one; a grid its product)
        count = sw.sample_count(method, n, axes)
        guard(["sweep"], "grid" if method == "grid" else "samples", checks.require,
              "grid" if method == "grid" else "samples", count, "MAX_SWEEP_SAMPLES", "sweep samples:")
        _, sbase = guard(["sweep"], "scenario", _section_scenario, Matrix(path, out, None, None), sweep)
        guard(["sweep"], "duration", _check_mujoco, sbase)
        for ax, vals in axes.items():
            # every value a sample can take must make a scenario that runs (the ends of a range)
            guard(["sweep", axes_key], ax, sw.check_values, sbase, method, {ax: vals})
    swingup = data.get("swingup")
    if swingup is not None:
        if not isinstance(swingup, dict):
            raise err([], "swingup", "must be a table [swingup]")
        known = {"scenario", "samples", "seed", "duration", "levels", "level_samples"}
        for k in swingup:
            if k not in known:
                raise err(["swingup"], k, f"unknown key (known: {', '.join(sorted(known))})")
        if swingup.get("scenario", "paper-start") not in builtin:
            raise err(["swingup"], "scenario", "must be a built-in swing-up scenario")
        if not _scenarios.get(swingup.get("scenario", "paper-start")).swing_up:
            raise err(["swingup"], "scenario", "must have swing_up = true")
        for k, hi in (("samples", 64), ("level_samples", 64), ("seed", None)):
            if k in swingup:
                v = swingup[k]
                if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "seed" else 1) or (hi and v > hi):
                    raise err(["swingup"], k, f"must be a whole number {'>= 0' if k == 'seed' else f'in [1, {hi}]'}")
        if "duration" in swingup:
            guard(["swingup"], "duration", checks.number, "duration", swingup["duration"], gt=0.0)
        lv = swingup.get("levels", [])
        if not isinstance(lv, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < math.inf)
                                           for v in lv):
            raise err(["swingup"], "levels", "must be a list of numbers > 0")
    if cases:
        # a note of a user's gain is the scenario's, on each of its rigs
        gain_notes.update({c: gain_notes[n] for c, (n, _) in cases.items() if n in gain_notes})
    return Matrix(path=path, scenarios=out, margins=margins, sweep=sweep, swingup=swingup, gain=gain,
                  gain_notes=gain_notes, rigs=rigs, cases=cases)


def _controller_words(spec: str) -> str:
    """A built-in controller in words (the paper's printed gain named as such)."""
    return "the paper's printed gain" if spec == "paper" else _scenarios.controller_label(spec)


def _check_rip_controller(field: str, spec: Any) -> None:
    """A controller of the MuJoCo pendulum: ``paper``, ``di``, ``dd``, ``dd-loop`` or a gain file
    with a 1 x 4 ``F``; checked before any run."""
    import riplmi._native as _native
    from riplmi._util import checks

    spec = checks.string(field, spec)
    if spec in ("paper", "di", "dd", "dd-loop"):
        return
    if not (os.path.isfile(spec) or spec.endswith((".toml", ".json"))):
        raise RiplmiError(f"{field}: unknown controller '{spec}' (paper, di, dd, dd-loop, or a .toml/.json file with F)")
    text = checks.read_file(field, spec)
    F = _native.parse_gain(text, spec, json=spec.lower().endswith(".json"))
    if F.shape != (1, 4):
        raise RiplmiError(f"{field}: {spec}: F is {F.shape[0]} x {F.shape[1]}, the pendulum needs 1 x 4")


def _check_mujoco(sc: Scenario) -> None:
    """A MuJoCo scenario, checked as :func:`riplmi.loop.closed_loop.run` checks it at its entry (the
    timing on the physics grid, the sizes), with its controller and design system."""
    from riplmi.loop import closed_loop
    from riplmi.design import systems

    closed_loop.check_entry(sc, save=None, spawn=False, connect=None, progress=None, stream_every=0.25)
    _check_rip_controller("controller", sc.controller)
    if sc.design_system not in systems.names() and not systems.is_rig(sc.design_system) and not os.path.isfile(sc.design_system):
        raise RiplmiError(f"design_system: unknown system '{sc.design_system}' (known: {', '.join(systems.names())}, "
                          "or a .toml file)")


def _check_dde(d: dict[str, Any], sec: list[str], err, guard, scale_given: bool) -> None:
    """A dde entry, checked before any run: its system, ``x0`` against it, ``dt`` dividing the
    delay, the sizes, the controller, the types of ``expect``/``reason``/``required``."""
    from riplmi._util import checks
    from riplmi.design import controller
    from riplmi.design import systems

    if not isinstance(d["system"], str) or not d["system"]:
        raise err(sec, "system", "must be a system name or a .toml file")
    if scale_given and d["system"] != "example-a":
        raise err(sec, "uncertainty_scale", f"system '{d['system']}' does not use it (only example-a does)")
    if d["system"] == "example-a":
        s = guard(sec, "uncertainty_scale", systems.get, "example-a", uncertainty_scale=d["uncertainty_scale"])
    else:
        s = guard(sec, "system", systems.resolve, d["system"])
    guard(sec, "x0", checks.vector, "x0", d["x0"], length=s.nstates)
    dt = guard(sec, "dt", checks.number, "dt", d["dt"], gt=0.0)
    T = guard(sec, "duration", checks.number, "duration", d["duration"], gt=0.0)
    guard(sec, "duration", checks.steps, "duration", T, dt, "MAX_STEPS", "duration / dt =")
    k = guard(sec, "dt", checks.steps, "dt", s.tau, dt, "MAX_STEPS", "a delay history of tau / dt + 2 =", plus=2) - 2
    if abs(k * dt - s.tau) > 1e-9 * max(s.tau, dt) or (s.tau > 0 and k < 1):
        raise err(sec, "dt", f"must divide the system's tau = {s.tau:g}: tau / dt = {s.tau / dt:g}")
    if dt > T:
        raise err(sec, "dt", f"must be <= the duration {T:g} (a run needs at least one step), got {dt:g}")
    c = d["controller"]
    if not isinstance(c, str) or not c:
        raise err(sec, "controller", "must be paper, di, dd or a gain file")
    if c == "paper":
        if controller.printed(s.name) is None:
            raise err(sec, "controller", f"the paper prints no gain for system '{s.name}'")
    elif c not in ("di", "dd"):
        guard(sec, "controller", controller.resolve, c, s)
    for key, typ in (("reason", str), ("required", bool)):
        if not isinstance(d[key], typ):
            raise err(sec, key, f"must be {typ.__name__}, got {type(d[key]).__name__}")
    if not isinstance(d["description"], str):
        raise err(sec, "description", "must be a string")


def _outcome(expect: str, passed: bool) -> str:
    if expect == "pass":
        return "pass" if passed else "fail"
    return "xpass" if passed else "xfail"


def _run_one(item: tuple[str, Any, str | None, bool]) -> dict[str, Any]:
    """One scenario (in a worker process): never raises; a crash is an ``error`` outcome."""
    name, sc, rec_dir, record_all = item
    t0 = time.perf_counter()
    row = _run_one_row(name, sc, rec_dir, record_all)
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _run_one_row(name: str, sc: Any, rec_dir: str | None, record_all: bool) -> dict[str, Any]:
    try:
        if isinstance(sc, dict):
            return _run_dde(name, sc)
        from riplmi.loop import closed_loop
        from riplmi.review.recording import RipStream

        path = os.path.join(rec_dir, f"{name}.rrd") if rec_dir else None
        r = closed_loop.run(sc, save=path, recorder=RipStream)
        outcome = _outcome(sc.expect, r.passed)
        keep = record_all or outcome in ("fail", "xfail", "error")
        if path and not keep and os.path.exists(path):
            os.remove(path)
        return {"name": name, "kind": "mujoco", "description": sc.description, "expect": sc.expect,
                "expected_reason": sc.reason, "required": sc.required, "outcome": outcome, "passed": r.passed,
                "reason": r.reason, "criteria": sc.criteria,
                "metrics": {k: v for k, v in r.metrics.items() if k != "wall_time_s"}, "controller": r.gain,
                "controller_label": _controller_words(sc.controller),
                "recording": f"recordings/{name}.rrd" if keep and path else None}
    except Exception as e:  # noqa: BLE001 - a crash is reported, the suite goes on
        return {"name": name, "kind": "dde" if isinstance(sc, dict) else "mujoco",
                "description": sc["description"] if isinstance(sc, dict) else sc.description,
                "expect": sc["expect"] if isinstance(sc, dict) else sc.expect, "required": True, "outcome": "error",
                "passed": False, "reason": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=5),
                "criteria": {}, "metrics": {}, "recording": None,
                "controller_label": _controller_words(sc["controller"] if isinstance(sc, dict) else sc.controller)}


def _run_dde(name: str, d: dict[str, Any]) -> dict[str, Any]:
    from riplmi.design import controller
    from riplmi.design import systems
    from riplmi.loop.simulation import simulate

    s = systems.get(d["system"], uncertainty_scale=d["uncertainty_scale"]) if d["system"] == "example-a" else systems.resolve(d["system"])
    g = controller.resolve(d["controller"], s)
    tr = simulate(s, g, d["x0"], dt=d["dt"], t_end=d["duration"], record_every=10)
    m = tr.metrics
    # passed: the run's outcome (converged / bounded / diverged) is the one the entry expects
    passed = m["outcome"] == d["expect_outcome"]
    got = f"{m['outcome']} ({m['test']}: {m['evidence']})"
    return {"name": name, "kind": "dde", "description": d["description"], "expect": d["expect"],
            "expected_reason": d["reason"], "required": d["required"], "outcome": _outcome(d["expect"], passed),
            "passed": passed, "reason": got if passed else f"expected {d['expect_outcome']}, got {got}",
            "criteria": {"expect_outcome": d["expect_outcome"]}, "metrics": m, "recording": None,
            "controller_label": _controller_words(d["controller"]) + f" on {d['system']}"}


def validate(matrix: Matrix, out_dir: str, *, jobs: int = 1, seed: int | None = None, record_all: bool = False,
             progress: TextIO | None = None) -> dict[str, Any]:
    """Run the matrix and write the reports to ``out_dir``; returns the report data."""
    from riplmi._util import checks
    from riplmi._util.outdir import write_atomically

    if not isinstance(matrix, Matrix):
        raise RiplmiError(f"matrix: must be a Matrix (riplmi.suite.validate.load_matrix), got {type(matrix).__name__}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise RiplmiError(f"--jobs: must be a whole number >= 1, got {jobs!r}")
    checks.require("--jobs", jobs, "MAX_JOBS", "processes:")
    checks.integer("--seed", seed, ge=0, none=True)
    checks.flag("record_all", record_all)
    progress = Progress(progress, "validate")

    def build(d: str) -> dict[str, Any]:
        rec_dir = os.path.join(d, "recordings")
        os.makedirs(rec_dir)
        items = [(n, s, rec_dir, record_all) for n, s in matrix.scenarios.items()]
        results: list[dict[str, Any]] = []
        if jobs == 1:
            for i, it in enumerate(items):
                progress.stage(f"scenario {i + 1}/{len(items)}: {it[0]}")
                results.append(_run_one(it))
        else:
            progress.stage(f"{len(items)} scenarios on {jobs} processes")
            results = _in_processes(_run_one, [(it,) for it in items], jobs, lambda i, r: progress.stage(
                f"scenarios: {i + 1}/{len(items)} done ({r['name']}: {r['outcome']})"))
        margins = _margins(matrix, progress, jobs) if matrix.margins is not None else []
        margin_figs = _margin_plots(margins, d) if any("error" not in m for m in margins) else []
        sweep = _sweep(matrix, d, jobs, seed, progress) if matrix.sweep is not None else None
        swing = _swingup(matrix, jobs, progress) if matrix.swingup is not None else None
        progress.end("reports")
        failed = [r["name"] for r in results if r["required"] and r["outcome"] in ("fail", "error")]
        # an error in the margins or the sweep fails the run as a crashed scenario does
        failed += [f"margins:{m['controller']}" for m in margins if "error" in m]
        if sweep is not None and ("error" in sweep or sweep.get("error_rows")):
            failed.append("sweep")
        if swing is not None and "error" in swing:
            failed.append("swingup")
        for m in margins:
            if m.get("consistent") is False:
                failed.append(f"margins:{m['controller']}")
        from riplmi.review.recording import versions

        for r in results:
            if r["name"] in matrix.gain_notes:
                r["note"] = matrix.gain_notes[r["name"]]
            if r["name"] in matrix.cases:
                r["scenario"], r["rig"] = matrix.cases[r["name"]]
        data = {"matrix": os.path.abspath(matrix.path), "gain": _gain_info(matrix.gain),
                "controllers": _controllers_tested(results),
                "matrix_builtin": os.path.abspath(matrix.path) == os.path.abspath(DEFAULT_MATRIX),
                "versions": versions(), "passed": not failed, "failed": failed, "scenarios": results,
                "delay_margins": margins, "margin_figures": margin_figs, "sweep": sweep, "swingup": swing,
                "counts": {o: sum(r["outcome"] == o for r in results) for o in ("pass", "fail", "xfail", "xpass", "error")}}
        if matrix.rigs or matrix.cases:
            data["rigs"] = _rigs_info(matrix)
        data["timings"] = _timings(data)
        with open(os.path.join(d, "report.json"), "w") as fh:
            json.dump(jsonable(data), fh, indent=1, allow_nan=False)
        with open(os.path.join(d, "report.md"), "w") as fh:
            fh.write(_markdown(data))
        _junit(data, os.path.join(d, "junit.xml"))
        return data

    return write_atomically(out_dir, build)


def _rigs_info(matrix: Matrix) -> list[dict[str, Any]]:
    """The rigs of the report's columns: name, spec, origin, digest and description, in the
    order of the matrix's ``rigs`` (then the scenarios' own)."""
    names = list(matrix.rigs) + [rn for _, rn in matrix.cases.values() if rn not in matrix.rigs]
    specs = {**matrix.rigs, **{rn: matrix.scenarios[c].rig for c, (_, rn) in matrix.cases.items()}}
    out = []
    for rn in dict.fromkeys(names):
        r = rigfile.load_rig(specs[rn] if rn not in matrix.rigs else matrix.rigs[rn])
        out.append({"name": rn, "rig": specs[rn] if rn not in matrix.rigs else matrix.rigs[rn],
                    "description": r.file[""].get("description", ""), "digest": r.digest})
    return out


def _gain_info(gain: str | None) -> dict[str, Any] | None:
    """The user's gain file of ``--gain``: its path, SHA-256 and F (None without one)."""
    if gain is None:
        return None
    import hashlib

    from riplmi import _native

    with open(gain, "rb") as fh:
        raw = fh.read()
    F = _native.parse_gain(raw.decode("utf-8", errors="replace"), gain, json=gain.lower().endswith(".json"))
    return {"path": os.path.abspath(gain), "sha256": hashlib.sha256(raw).hexdigest(),
            "label": _scenarios.controller_label(gain), "F": np.ravel(np.asarray(F, dtype=float)).tolist()}


def _fmt_F(F: Any) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.ravel(np.asarray(F, dtype=float))) + "]"


def _controllers_tested(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The controllers the MuJoCo scenarios ran, each with its gain F and the scenarios it ran in
    (in the order first met)."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for r in results:
        c = r.get("controller")
        if r.get("kind") != "mujoco" or not isinstance(c, dict) or c.get("F") is None:
            continue
        key = (r.get("controller_label", str(c.get("source"))), _fmt_F(c["F"]))
        out.setdefault(key, {"controller": key[0], "F": np.ravel(np.asarray(c["F"], dtype=float)).tolist(),
                             "scenarios": []})["scenarios"].append(r["name"])
    return list(out.values())


def _swingup(matrix: Matrix, jobs: int, progress: Progress) -> dict[str, Any]:
    """The swing-up study: the success fraction from random hanging starts, and the catching
    region by rollouts beside the certified level (:mod:`riplmi.loop.swingup`)."""
    from riplmi.loop import engine
    from riplmi.loop import swingup

    cfg = matrix.swingup or {}
    name = cfg.get("scenario", "paper-start")
    progress.stage("swing-up from random hanging starts")
    t0 = time.perf_counter()
    try:
        starts = swingup.random_starts(int(cfg.get("samples", 8)), seed=int(cfg.get("seed", 0)), scenario=name,
                                       threads=jobs, duration=cfg.get("duration"))
        sc = _scenarios.get(name)
        used = engine.catch_region(sc, engine.resolve_gain(sc, sc.tau)[3])
        levels = swingup.catching_levels([float(v) for v in cfg.get("levels", [])], samples=int(cfg.get("level_samples", 8)),
                                         seed=int(cfg.get("seed", 0)), threads=jobs) if cfg.get("levels") else None
    except Exception as e:  # noqa: BLE001
        return {"scenario": name, "error": f"{type(e).__name__}: {e}", "wall_time_s": time.perf_counter() - t0}
    return {"scenario": name, "random_starts": starts, "catch_level": used["level_in"],
            "certified_level": used["certified_level"], "certified": used["certified"], "region_source": used["source"],
            "levels": levels, "wall_time_s": time.perf_counter() - t0}


def _section_scenario(matrix: Matrix, cfg: dict[str, Any]) -> tuple[str, Scenario]:
    """The scenario a [margins] or [sweep] table names (the matrix's own, else a built-in one),
    with the table's duration."""
    name = cfg.get("scenario", "balance")
    own = matrix.scenarios.get(name)
    base = own if isinstance(own, Scenario) else _scenarios.get(name)
    if cfg.get("duration"):
        base = base.with_(duration=float(cfg["duration"]))
    if cfg.get("rig"):
        # a [sweep] on a rig: its scenario put there (the rig's drive, loop, design rig:NAME)
        base = _scenarios.on_rig(base, cfg["rig"])
    return name, base


def _margins(matrix: Matrix, progress: Progress, jobs: int = 1) -> list[dict[str, Any]]:
    """One row per controller: certified (dd-loop), predicted and measured margins; for a row
    with a certificate also the measured margin on the ideal plant, and ``consistent`` False when
    the certified actuation-delay margin exceeds it (a failure of the suite). The controllers are
    independent: with ``jobs > 1`` they run in as many processes, the rows in their order."""
    ctrls = list((matrix.margins or {}).get("controllers", ["di"]))
    if jobs == 1 or len(ctrls) == 1:
        rows = []
        for ctrl in ctrls:
            progress.stage(f"delay margins of {ctrl} (certified, predicted, measured)")
            rows.append(_margin_row(matrix, ctrl))
        return rows
    progress.stage(f"delay margins of {', '.join(ctrls)} (certified, predicted, measured; {min(jobs, len(ctrls))} processes)")
    rows = list(_in_processes(_margin_row, [(matrix, c) for c in ctrls], min(jobs, len(ctrls)),
                              lambda i, r: progress.stage(f"delay margins: {i + 1}/{len(ctrls)} done ({r['controller']})")))
    return rows


def _in_processes(fn: Any, args: list[tuple], jobs: int, done: Any) -> list[Any]:
    """``fn(*a)`` for each ``a`` on ``jobs`` forked processes, the results in order; ``done(i, r)``
    as each arrives. Ctrl-C or SIGTERM stops the workers now rather than when their work ends."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("fork"), initializer=_worker_signals)
    out = []
    try:
        for i, r in enumerate(pool.map(_star, [(fn, a) for a in args])):
            done(i, r)
            out.append(r)
    except BaseException:
        # SIGTERM each worker, then SIGKILL the ones still there after a grace period: a forked
        # worker can sit in the interpreter's shutdown (joining a thread it inherited) or keep
        # the parent's handlers, and the pool's shutdown would wait for it for ever
        procs = list(getattr(pool, "_processes", {}).values())
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=2.0)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return out


def _worker_signals() -> None:
    """A worker of :func:`_in_processes` leaves the signals to its parent: Ctrl-C (sent to the
    whole process group) is ignored, and the parent's SIGTERM ends it at once, quietly (the
    handlers it inherited would have turned it into a traceback on the terminal)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _star(item: tuple) -> Any:
    fn, a = item
    return fn(*a)


def _inconsistent(row: dict[str, Any], why: str) -> None:
    """Mark a margins row inconsistent (a certificate above what MuJoCo does), adding ``why`` to
    its reasons."""
    row["consistent"] = False
    row["inconsistency"] = " ".join(x for x in (row.get("inconsistency", ""), why) if x)


def _margin_row(matrix: Matrix, ctrl: str) -> dict[str, Any]:
    """The margins row of one controller (see :func:`_margins`)."""
    from riplmi.loop import closed_loop
    from riplmi.suite import margins

    t0 = time.perf_counter()
    cfg = matrix.margins or {}
    name, base = _section_scenario(matrix, cfg)
    ideal_name, ideal = _section_scenario(matrix, {"scenario": cfg.get("ideal_scenario", "ideal"),
                                                   "duration": cfg.get("duration")})
    h_max = float(cfg.get("max_delay", 0.2))
    extra = {"design_loop_delay": cfg.get("design_loop_delay", "max")} if ctrl == "dd-loop" else {}
    sc = base.with_(controller=ctrl, **extra)
    try:
        F, _, info, _ = closed_loop.resolve_gain(sc, sc.tau)
        cert = margins.certified(info, sc)
        ana = margins.certified_gain(F, sc)
        filt = margins.certified_gain(F, sc, estimator="filtered")
        kal = margins.certified_gain(F, sc, estimator="kalman") if sc.estimator == "kalman" else {"actuation": None}
        env = margins.certified_envelope(F, sc)
        # the linearisation the margin is predicted on: rip-mujoco, or a rig's own rig:NAME
        pred_on = margins.predicted_on(sc)
        pred = margins.predicted(F, tau=sc.tau, system=pred_on)
        meas = margins.measured(sc, h_max=h_max)
        # the state loop's certificate at its own order (Wirtinger's, or Jensen's where that adds
        # nothing); through the estimators Jensen's
        row = {"controller": ctrl, "scenario": name, "delay_class": LOOP_CLASS["class"], "delay_class_order": ana.get("order", 0),
               "certified": cert["loop"], "certified_actuation": cert["actuation"],
               "certified_gain": ana["loop"], "certified_gain_actuation": ana["actuation"],
               "certified_filtered_actuation": filt["actuation"], "certified_filtered_bandwidth": filt.get("bandwidth"),
               "certified_kalman_actuation": kal["actuation"],
               "certified_envelope": env["loop"], "certified_envelope_actuation": env["actuation"],
               "envelope": {k: env[k] for k in ("x0", "sector", "region", "bounds", "order") if k in env},
               "own_loop": ana["own_loop"],
               "predicted": pred["margin"], "measured": meas["margin"],
               "certified_note": "; ".join(x for x in (cert.get("note", "") if ana["loop"] is None else "", ana.get("note", ""),
                                                       filt.get("note", ""), kal.get("note", "")) if x),
               "predicted_note": pred.get("note", ""),
               "measured_note": meas.get("note", ""), "runs": meas["runs"], "F": np.ravel(F).tolist()}
        # why each absent figure is absent, in words (report.md and junit read n/a with it)
        why = {"certified": cert.get("note") or "no loop-delay certificate of the design",
               "certified_actuation": cert.get("note") or "no loop-delay certificate of the design",
               "certified_gain": ana.get("note") or "no certificate of the gain's loop",
               "certified_gain_actuation": ana.get("note") or "no certificate of the gain's loop",
               "certified_filtered_actuation": filt.get("note") or "no certificate through the filter",
               "certified_kalman_actuation": (kal.get("note") or "no certificate through the Kalman filter")
               if sc.estimator == "kalman" else f"the scenario's estimator is {sc.estimator}, not a Kalman filter",
               "certified_envelope": env.get("note") or "no envelope certificate",
               "certified_envelope_actuation": env.get("note") or "no envelope certificate",
               "predicted": pred.get("note") or "no prediction", "measured": meas.get("note") or "not measured"}
        row["why_none"] = {k: v for k, v in why.items() if row.get(k) is None}
        if pred_on != "rip-mujoco":
            row["predicted_system"] = pred_on
        # the largest certified actuation margin of the gain: its design's (dd-loop) or the analysis's
        best = max((x for x in (cert["actuation"], ana["actuation"]) if x is not None), default=None)
        if best is not None and best > 0:
            sci = ideal.with_(controller=ctrl, **extra)
            cands = [margins.certified(info, sci)["actuation"], margins.certified_gain(F, sci)["actuation"]]
            cert_i = max(x for x in cands if x is not None)
            meas_i = margins.measured(sci, h_max=h_max)
            row.update(ideal_scenario=ideal_name, measured_ideal=meas_i["margin"], runs=row["runs"] + meas_i["runs"],
                       certified_actuation_ideal=cert_i)
            if meas_i["margin"] is None:
                row["why_none"]["measured_ideal"] = meas_i.get("note") or "not measured"
            # the certificate promises stability for every loop delay up to h̄; on the ideal plant
            # MuJoCo must not fail before it (a measured margin of None with a note "passes up
            # to" is above any bound tried)
            mi = meas_i["margin"]
            above = mi is not None and _runnable(cert_i, sci) > mi + 1e-12
            failed_at_zero = mi is None and "fails without" in meas_i.get("note", "")
            row["consistent"] = not (above or failed_at_zero)
            if not row["consistent"]:
                row["inconsistency"] = (f"certified actuation-delay margin {_delay(cert_i)} above the one "
                                        f"measured on {ideal_name} ({_delay(mi, meas_i.get('note', ''))})")
        # the envelope certificate: the same promise from the scenario's start, checked on the ideal
        # plant (no play, no friction: what the certificate leaves out) started there; the ideal
        # loop's own delay is at most the scenario's, so the certificate covers it
        ea = env["actuation"]
        if ea is not None and ea > 0:
            sce = ideal.with_(controller=ctrl, x0=tuple(sc.x0), **extra)
            own_e = margins.loop_delay_bound(sce.with_(actuation_delay=0.0))
            cert_e = env["loop"] - own_e
            meas_e = margins.measured(sce, h_max=h_max)
            me = meas_e["margin"]
            row.update(measured_ideal_envelope=me, certified_envelope_actuation_ideal=cert_e, runs=row["runs"] + meas_e["runs"])
            if me is None:
                row["why_none"]["measured_ideal_envelope"] = meas_e.get("note") or "not measured"
            # (a plant that fails its criteria without any loop delay, as a run too short for them
            # does, measures no margin to compare with: the note says so, and no verdict is drawn)
            if me is not None and _runnable(cert_e, sce) > me + 1e-12:
                _inconsistent(row, f"certified actuation-delay margin from the start {_delay(cert_e)} above the one "
                                   f"measured on {ideal_name} from x0 = {list(sc.x0)} ({_delay(me, meas_e.get('note', ''))})")
            else:
                row["consistent"] = row.get("consistent", True)
                if me is not None and me > 0:
                    row["envelope_ratio"] = cert_e / me
        # through the Kalman filter: the same promise, checked on the plant without the play and
        # the friction (which the certificate leaves out) but with the scenario's encoders, filter,
        # latency and jitter (the filter's gain depends on them)
        ka = kal["actuation"]
        sck = sc.with_(variant={**sc.variant, "play": 0.0, "coulomb": 0.0, "stiction": 0.0, "pendulum_coulomb": 0.0})
        if ka is not None and ka > 0:
            meas_k = margins.measured(sck, h_max=h_max)
            mk = meas_k["margin"]
            row.update(measured_kalman_frictionless=mk, runs=row["runs"] + meas_k["runs"])
            if (mk is not None and _runnable(ka, sck) > mk + 1e-12) or (mk is None and "fails without" in meas_k.get("note", "")):
                _inconsistent(row, f"certified actuation-delay margin through the Kalman filter {_delay(ka)} above the "
                                   f"one measured without play and friction ({_delay(mk, meas_k.get('note', ''))})")
        # through the Kalman filter from the start: where the fixed region has no certificate of
        # the scenario's own loop, the envelope (the state loop's box the first one tried); its
        # promise checked by the run it certifies, without the play and the friction
        if sc.estimator == "kalman" and kal["actuation"] is None and env["loop"] is not None:
            ke = margins.kalman_envelope(F, sc, box=env["region"])
            row["kalman_from_start"] = {k: ke[k] for k in ("covered", "sector", "region", "note") if k in ke}
            if ke["covered"]:
                runk = closed_loop.run(sck)
                row["runs"] += 1
                row["kalman_from_start"]["run_passed"] = bool(runk.passed)
                if not runk.passed:
                    _inconsistent(row, f"certified through the Kalman filter from x0 = {list(sc.x0)}, and the run "
                                       f"without play and friction fails ({runk.reason})")
        ub = []
        for play in (None, float(cfg.get("large_play", 0.05))):
            scp = sc if play is None else sc.with_(variant={**sc.variant, "play": play})
            u = margins.ultimate_bound(F, scp)
            lc = margins.limit_cycle(scp, duration=float(cfg.get("limit_cycle_duration", 10.0)))
            ub.append({"play": u["play"], "friction": u["friction"], "h": u["h"], "jitter": u["jitter"], "bound": u["bound"],
                       "alpha": u.get("alpha"), "in_region": u.get("in_region"), "measured": lc["amplitude"],
                       "within": None if u["bound"] is None or lc["amplitude"] is None else lc["amplitude"] <= u["bound"],
                       "note": "; ".join(x for x in (u.get("note", ""), lc.get("note", "")) if x)})
        row["ultimate"] = ub
    except Exception as e:  # noqa: BLE001
        row = {"controller": ctrl, "scenario": name, "error": f"{type(e).__name__}: {e}"}
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _sweep(matrix: Matrix, d: str, jobs: int, seed: int | None, progress: Progress) -> dict[str, Any]:
    from riplmi.sweeps import sweep as sw

    cfg = dict(matrix.sweep or {})
    name, base = _section_scenario(matrix, cfg)
    spec = sw.SweepSpec(scenario=name, method=cfg.get("method", "monte-carlo"), samples=int(cfg.get("samples", 64)),
                        seed=int(cfg.get("seed", 0)), ranges=cfg.get("ranges"), grid=cfg.get("grid"))
    smp = sw.samples(spec, seed)
    progress.stage(f"sweep of {len(smp)} samples")
    t0 = time.perf_counter()
    try:
        res = sw.run_batch(base, smp, nthread=jobs, progress=None)
    except Exception as e:  # noqa: BLE001
        return {"error": f"{type(e).__name__}: {e}", "samples": len(smp), "wall_time_s": time.perf_counter() - t0}
    axes = list((spec.grid if spec.method == "grid" else spec.ranges) or {})
    frac = float(np.mean([r["passed"] for r in res]))
    error_rows = sum(r.get("error") is not None for r in res)
    boundary = {}
    for ax in axes:
        v = np.array([r[ax] for r in res])
        ok = np.array([r["passed"] for r in res])
        edges = np.linspace(v.min(), v.max(), 6) if v.max() > v.min() else np.array([v.min(), v.min() + 1e-12])
        bins = [{"lo": float(a), "hi": float(b), "n": int(((v >= a) & (v <= b)).sum()),
                 "pass_fraction": float(ok[(v >= a) & (v <= b)].mean()) if ((v >= a) & (v <= b)).any() else None}
                for a, b in zip(edges[:-1], edges[1:])]
        lp = float(v[ok].max()) if ok.any() else None
        sf = float(v[~ok].min()) if (~ok).any() else None
        # a boundary on this parameter alone exists when every pass lies below every failure (or above)
        sp = float(v[ok].min()) if ok.any() else None
        lf = float(v[~ok].max()) if (~ok).any() else None
        if lp is None or sf is None:
            kind, text = "none", no_boundary("every sample passes" if sf is None else "every sample fails")
        elif lp < sf:
            kind, text = "below", f"passes up to {lp:.4g}, fails from {sf:.4g}: the boundary lies between"
        elif lf < sp:
            kind, text = "above", f"fails up to {lf:.4g}, passes from {sp:.4g}: the boundary lies between"
        else:
            lo, hi = max(sp, sf), min(lp, lf)
            kind, text = "overlap", no_boundary(f"passes and failures overlap on [{lo:.4g}, {hi:.4g}] "
                                                "(the other parameters decide there)")
        boundary[ax] = {"bins": bins, "largest_passing": lp, "smallest_failing": sf, "smallest_passing": sp,
                        "largest_failing": lf, "kind": kind, "boundary": text}
    figs = _sweep_plots(res, axes, d)
    return {"scenario": name, "method": spec.method, "seed": spec.seed if seed is None else seed, "samples": len(res),
            "pass_fraction": frac, "error_rows": error_rows, "axes": axes, "boundary": boundary, "figures": figs,
            "results": res, "wall_time_s": time.perf_counter() - t0}


#: the sweep parameters' units (scales are ratios to the nominal model)
_AXIS_UNITS = {"pendulum_mass_scale": "x nominal", "arm_inertia_scale": "x nominal", "play": "rad", "coulomb": "N m",
               "arm_damping": "N m s/rad", "pendulum_damping": "N m s/rad", "tau": "s"}


def margin_bars(rows: list[dict[str, Any]]) -> tuple[dict[tuple[str, str], float], dict[str, list[str]]]:
    """What ``margins.png`` draws of the margins rows: the bars by (controller, kind of
    :data:`~riplmi.review.style.MARGIN_COLORS`), as actuation delays (s) on top of the loop's own,
    and per controller the kinds that have no figure (no bar drawn)."""
    from riplmi.review.style import MARGIN_COLORS

    bars: dict[tuple[str, str], float] = {}
    missing: dict[str, list[str]] = {}
    for m in rows:
        if "error" in m:
            continue
        own = m.get("own_loop") or 0.0
        vals = [_best_actuation(m), m.get("certified_envelope_actuation"), m.get("certified_filtered_actuation"), m.get("certified_kalman_actuation"),
                None if m.get("predicted") is None else m["predicted"] - own,
                m.get("measured"), m.get("measured_ideal")]
        for label, v in zip(MARGIN_COLORS, vals):
            if v is None:
                missing.setdefault(m["controller"], []).append(label)
            else:
                bars[(m["controller"], label)] = float(v)
    return bars, missing


def margins_note(missing: dict[str, list[str]]) -> list[str]:
    """The lines of ``margins.png``'s note on the bars left out (one per controller, none when
    every bar is drawn)."""
    if not missing:
        return []
    return (["Bars left out, there being no figure (report.md gives each reason):"]
            + [f"  {c}: {', '.join(kinds)}" for c, kinds in missing.items()])


def _margin_plots(rows: list[dict[str, Any]], d: str) -> list[str]:
    """``margins.png``: per controller, the certified, predicted and measured margins as actuation
    delays (s) on top of the scenario's own loop, and the ultimate bounds against the measured
    limit cycles."""
    from riplmi.review.plots import _pyplot, _save
    from riplmi.review.style import BOUND_COLORS, MARGIN_COLORS, rgb

    plt = _pyplot()
    rows = [m for m in rows if "error" not in m]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 0.9 + 0.75 * len(rows) + 1.2))
    kinds = [(k, rgb(c)) for k, c in MARGIN_COLORS.items()]
    hgt = 0.8 / len(kinds)
    bars, missing = margin_bars(rows)
    for i, m in enumerate(rows):
        for k, (label, colour) in enumerate(kinds):
            v = bars.get((m["controller"], label))
            if v is not None:  # no figure: no bar (the note under the legend says which)
                y = i + (k - (len(kinds) - 1) / 2) * hgt
                ax.barh(y, v * 1e3, height=hgt, color=colour, label=label if i == 0 else None)
    ax.set_yticks(range(len(rows)), [m["controller"] for m in rows])
    # every row's bars inside the axes (the last row's ran into the x labels)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("actuation-delay margin (ms) on top of the loop's own")
    ax.grid(True, axis="x", alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for _, c in kinds]
    legends = [(ax, handles, [k for k, _ in kinds], 3)]
    ub = [(m["controller"], u) for m in rows for u in m.get("ultimate", [])]
    for j, (c, u) in enumerate(ub):
        if u["bound"] is not None:
            bx.barh(j, u["bound"], height=0.35, color=rgb(BOUND_COLORS["inside the region" if u.get("in_region") else "past the region"]), align="edge")
        else:
            bx.text(0.01, j + 0.17, "no certificate", va="center", fontsize=6, transform=bx.get_yaxis_transform())
        if u["measured"] is not None:
            bx.barh(j - 0.35, u["measured"], height=0.35, color=rgb(BOUND_COLORS["measured"]), align="edge")
        else:  # the limit-cycle run fell: no amplitude
            bx.text(0.01, j - 0.17, "measured: n/a (the run stopped early)", va="center", fontsize=6,
                    transform=bx.get_yaxis_transform())
    bx.set_yticks(range(len(ub)), [f"{c}, play {u['play']:g}" for c, u in ub], fontsize=7)
    bx.invert_yaxis()
    bx.set_xscale("log")
    bx.set_xlabel("|alpha| (rad)")
    bx.grid(True, axis="x", alpha=0.3)
    legends.append((bx, [plt.Rectangle((0, 0), 1, 1, color=rgb(c)) for c in BOUND_COLORS.values()],
                    ["predicted bound, inside the Lipschitz region", "predicted bound, past the region (not a proof)",
                     "measured limit cycle (second half of a run)"], 1))
    fig.suptitle("delay margins and ultimate bounds", fontsize=10)
    # the legends in a band of their own under the axes (a fixed height, whatever the rows): inside
    # an axes' frame they ran into its label when there were few rows; under them, which bars are
    # left out (no figure)
    note = margins_note(missing)
    band = (0.6 + 0.13 * len(note)) / fig.get_figheight()
    fig.tight_layout(rect=(0, band, 1, 1))
    for a, hs, labels, ncol in legends:
        fig.legend(hs, labels, fontsize=7, loc="lower left",
                   bbox_to_anchor=(a.get_position().x0, 0.13 * len(note) / fig.get_figheight()), ncol=ncol,
                   frameon=False)
    for j, line in enumerate(note):
        fig.text(ax.get_position().x0, (0.13 * (len(note) - 1 - j) + 0.03) / fig.get_figheight(), line, fontsize=6.5,
                 va="bottom", color="0.25")
    _save(fig, os.path.join(d, "margins.png"))
    plt.close(fig)
    return ["margins.png"]


def _sweep_plots(res: list[dict[str, Any]], axes: list[str], d: str) -> list[str]:
    from riplmi.review.plots import _pyplot, _save
    from riplmi.review.style import PASS_FAIL, rgb

    plt = _pyplot()
    figs = []
    ok = np.array([r["passed"] for r in res])
    pairs = [(axes[i], axes[j]) for i in range(len(axes)) for j in range(i + 1, len(axes))] or [(axes[0], None)]
    fig, axs = plt.subplots(1, len(pairs), figsize=(4.5 * len(pairs), 4), squeeze=False)
    for ax, (a, b) in zip(axs[0], pairs):
        x = np.array([r[a] for r in res])
        y = np.array([r[b] for r in res]) if b else np.zeros(len(res))
        ax.scatter(x[ok], y[ok], color=rgb(PASS_FAIL["pass"]), s=18, label="pass")
        ax.scatter(x[~ok], y[~ok], color=rgb(PASS_FAIL["fail"]), marker="x", s=24, label="fail")
        ax.set_xlabel(f"{a} ({_AXIS_UNITS.get(a, '-')})")
        ax.set_ylabel(f"{b} ({_AXIS_UNITS.get(b, '-')})" if b else "")
        ax.grid(True, alpha=0.3)
    axs[0][0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(0, -0.18), ncol=2, frameon=False)
    fig.suptitle(f"robustness sweep: {ok.mean():.0%} of {len(res)} samples pass", fontsize=10)
    fig.tight_layout()
    _save(fig, os.path.join(d, "sweep_scatter.png"))
    plt.close(fig)
    figs.append("sweep_scatter.png")
    return figs


def _f(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _cell(v: Any) -> str:
    """Text for a Markdown table cell: ``|`` escaped, line breaks as spaces (a raw ``|`` ends the
    cell, ``|alpha| > pi/2`` would break the row)."""
    return " ".join(str(v).split()).replace("|", "\\|")


def _runnable(h: float, sc: Scenario) -> float:
    """The largest actuation delay the rollout can run up to a certified ``h``: whole control
    periods (what ``margins.measured`` steps in). A certificate is contradicted only by a delay
    it covers and MuJoCo fails, so the check compares this with the measured margin."""
    T = 1.0 / sc.control_rate
    return math.floor(h / T + 1e-9) * T


def _drive_text(m: dict[str, Any]) -> str:
    """The drive's figures of a MuJoCo run in its units, over the whole run (the loads of the
    criteria are ratios to the rig's ratings; these are what they are ratios of)."""
    return (f"drive: current peak {m['current_peak']:.3g} A, RMS {m['current_rms_run']:.3g} A, at the limit "
            f"{100 * m['current_limit_fraction']:.2g}% of the run, winding peak {m['winding_temperature_peak']:.4g} °C")


def _markdown(data: dict[str, Any]) -> str:
    c = data["counts"]
    L = ["# riplmi validation report", "",
         f"**{'PASSED' if data['passed'] else 'FAILED'}**: {c['pass']} passed, {c['fail']} failed, "
         f"{c['xfail']} expected failures, {c['xpass']} unexpected passes, {c['error']} errors.", "",
         f"Matrix: `{data['matrix']}`" + (" (the built-in default)" if data.get("matrix_builtin") else "") + ". "
         f"Versions: riplmi {data['versions']['riplmi']}, MuJoCo {data['versions']['mujoco']}, "
         f"Rerun {data['versions']['rerun']}. The paper's model and the errors in it that the expected failures "
         "rest on: `docs/paper.md` of the riplmi repository.", ""]
    L += _controllers_markdown(data)
    if data["failed"]:
        L += ["Failed (required): " + ", ".join(f"`{n}`" for n in data["failed"]), ""]
    L += _rigs_markdown(data)
    L += ["## Scenarios", "", "| scenario | outcome | criteria | measured | reason |", "|---|---|---|---|---|"]
    for r in data["scenarios"]:
        if r["kind"] == "dde" and "expect_outcome" in r["criteria"]:
            m = r["metrics"]
            crit = f"outcome = {r['criteria']['expect_outcome']}"
            meas = "-" if not m else f"outcome = {m['outcome']} ({m['test']})" + (
                f", ultimate bound {_f(m['ultimate_bound'])}" if m.get("ultimate_bound") is not None else "")
        else:
            crit = ", ".join(f"{k} <= {_f(v)}" for k, v in r["criteria"].items())
            meas = ", ".join(f"{k} = {_f(r['metrics'].get(k))}" for k in r["criteria"]) if r["metrics"] else "-"
            if r["metrics"] and na_text(r["metrics"]):
                meas = na_text(r["metrics"])  # a run cut short: no figures over its truncated window
            elif r["metrics"] and r["metrics"].get("current_peak") is not None:
                meas += "; " + _drive_text(r["metrics"])
        why = r["reason"] + (f" (expected to fail: {r.get('expected_reason')})" if r["expect"] == "fail" else "")
        if r.get("note"):
            why += f"; {r['note']}"
        if r.get("recording"):
            why += f"; recording `{r['recording']}`"
        # bold where the job fails; a failure that is not required (the job passes) says so, plain
        shown = f"**{r['outcome']}**" if r.get("required", True) or r["outcome"] != "fail" else "fail (not required)"
        L.append(f"| `{_cell(r['name'])}` | {shown} | {_cell(crit)} | {_cell(meas)} | {_cell(why)} |")
    L += ["", "Per-scenario descriptions:", ""] + [f"- `{r['name']}`: {r['description']}" for r in data["scenarios"]]
    if data["delay_margins"]:
        L += ["", "## Delay margins", "",
              f"Delay class of every certified figure: {LOOP_CLASS['class']} ({LOOP_CLASS['delays']}; "
              f"with the true state {loop_class(STATE_LOOP_ORDER)['label'].split(', ', 1)[1]} where it certifies more than "
              f"{LOOP_CLASS['label'].split(', ', 1)[1]}, which the loops through an estimator take; "
              "docs/delay-classes.md). Two kinds of figure, in two tables, in milliseconds (n/a: no figure, with "
              "the reason):", "",
              "- **Loop delay h**: the whole delay from a sample to the command it produces (one control period, "
              "latency, measurement delay, and any actuation delay added), every time-varying h(t) in [0, h].",
              "- **Actuation delay**: a delay added on top of the loop's own h, the figure MuJoCo measures.", "",
              "The figures:", "",
              "- *Certified* (loop delay): the largest h with a verified Lyapunov-Krasovskii certificate: of the "
              "dd-loop design (its own), and of the gain's closed loop by the analysis LMI (any gain; "
              "docs/loop-analysis.md). The analysis reads the sampling jitter as the rollout does (the angles up to "
              "the jitter late, an uncertainty beside the delay), the dd-loop design as a delay of the whole sample.",
              "- *Certified* (actuation delay): the certified h minus the loop's own; negative: the sampled loop "
              "itself is not certified.",
              "- *Certified from the start* (the envelope): the same loop with l found on the box the certificate "
              "proves the solution from the scenario's x0 never leaves (Jensen's functional, then Wirtinger's above "
              "its margin; no play, no friction), "
              "l and the box's alpha shown; checked on the ideal plant started at that x0. Through the Kalman "
              "filter, where the fixed l has no certificate: whether its own loop is covered from the start.",
              "- *Through the filter*: the same with the filtered-difference estimator in the loop's state, at the "
              "scenario's bandwidth or, when that has none, the fastest lower one that has (its bandwidth shown).",
              "- *Through the Kalman filter*: the same with the scenario's Kalman filter in the loop's state (its "
              "exact continuous-time equivalent; the model's delayed term an interval delay), to a millisecond, and "
              "checked in MuJoCo with the filter but without the play and the friction (the certificate leaves them "
              "out).",
              "- *Predicted* (loop delay): the largest h with a negative spectral abscissa of the linearised "
              "`rip-mujoco` delay system `x' = A x + A1 x(t - tau) + B F x(t - h)`"
              + ("".join(sorted({f" (on `{m['controller']}`'s rig: `{m['predicted_system']}`)"
                                 for m in data["delay_margins"] if m.get("predicted_system")}))) + ".",
              "- *Measured* (actuation delay): bisection on the actuation delay in MuJoCo (backlash, friction, "
              "encoders, saturation) until the scenario fails; on the ideal plant too for a certified controller.",
              "- A certified actuation margin above the one measured (on the ideal plant; through the Kalman filter, "
              "without play and friction) fails the run: a delay the rollout can run (whole control periods) up to the "
              "certified one at which MuJoCo fails.", "",
              "### Loop delay h (ms)", "",
              "| controller | the loop's own h | certified h (design) | certified h (analysis) | predicted h (spectrum) |",
              "|---|---|---|---|---|"]
        for m in data["delay_margins"]:
            if "error" in m:
                L.append(f"| {_cell(m['controller'])} | **error** | - | - | - |")
                continue
            L.append(f"| {_cell(m['controller'])} | {_row_cell(m, 'own_loop')} | {_row_cell(m, 'certified')} | "
                     f"{_row_cell(m, 'certified_gain')} | {_row_cell(m, 'predicted')} |")
        L += ["", "### Actuation delay on top of the loop's own (ms)", "",
              "| controller | certified | certified from the start | through the filter | through the Kalman filter | measured | "
              "measured (ideal plant) | runs |", "|---|---|---|---|---|---|---|---|"]
        notes = []
        for m in data["delay_margins"]:
            if "error" in m:
                L.append(f"| {_cell(m['controller'])} | **error** | - | - | - | - | - | - |")
                notes.append(f"- `{_cell(m['controller'])}`: **error**: {_cell(m['error'])}")
                continue
            act = _best_actuation(m)
            cert = _ms_cell(act, _why(m, "certified_gain_actuation", "no certificate"))
            filt = _row_cell(m, "certified_filtered_actuation")
            if m.get("certified_filtered_bandwidth") is not None:
                filt += f" at {_f(m['certified_filtered_bandwidth'])} Hz"
            kal = _row_cell(m, "certified_kalman_actuation")
            if m.get("measured_kalman_frictionless") is not None:
                kal += f" (measured without play and friction: {_delay(m['measured_kalman_frictionless'])})"
            kfs = m.get("kalman_from_start")
            if kfs is not None:
                kal += (f"; from the start: its own loop covered ({envelope.sector_text(kfs['sector'])})" if kfs["covered"]
                        else "; from the start: none")
            env = _row_cell(m, "certified_envelope_actuation")
            e = m.get("envelope") or {}
            if m.get("certified_envelope_actuation") is not None and e:
                env += (f" ({'Wirtinger' if e.get('order', 0) == 1 else 'Jensen'}, {envelope.sector_text(e['sector'])} "
                        f"for alpha within +-{_f(e['region'][0])} rad)")
            if m.get("certified_envelope_actuation_ideal") is not None:
                env += f"; ideal plant from x0: {_row_cell(m, 'measured_ideal_envelope', 'not measured')}"
            L.append(f"| {_cell(m['controller'])} | {cert} | {env} | {filt} | {kal} | {_row_cell(m, 'measured')} | "
                     f"{_row_cell(m, 'measured_ideal', _NO_IDEAL)} | {m['runs']} |")
            more = [x for x in (m.get("certified_note", ""), m.get("inconsistency", "")) if x]
            if more:
                notes.append(f"- `{_cell(m['controller'])}`: " + _cell("; ".join(more)))
        if notes:
            L += ["", "Notes:", "", *notes]
        if data.get("margin_figures"):
            L += ["", *[f"![{f}]({f})" for f in data["margin_figures"]]]
        L += ["", "## Ultimate bounds: the friction and the play as bounded disturbances", "",
              "The Coulomb friction (a torque up to G_p on the arm) and the gear play (the motor up to +-play from the "
              "arm: a position error B F_theta beta of the law) enter the analysis LMI as bounded disturbances with a "
              "decay rate alpha; the certificate at the loop's delay bound then gives an ellipsoid x^T P x <= c the "
              "state ends in. Predicted: its extent in alpha (rad); measured: max |alpha| over the second half of a "
              "MuJoCo run (the limit cycle). The play model leaves out the impacts at the stops, so the comparison is "
              "reported, not required.", "",
              "| controller | play (rad) | loop delay h | predicted bound on alpha | measured amplitude | within | in the Lipschitz region | note |",
              "|---|---|---|---|---|---|---|---|"]
        for m in data["delay_margins"]:
            for u in m.get("ultimate", []):
                jit = f" (jitter {_f(u['jitter'])})" if u.get("jitter") else ""
                L.append(f"| {_cell(m['controller'])} | {_f(u['play'])} | {_f(u['h'])}{jit} | {_f(u['bound'])} | {'n/a' if u['measured'] is None else _f(u['measured'])} | "
                         f"{'-' if u['within'] is None else ('yes' if u['within'] else '**no**')} | "
                         f"{'-' if u.get('in_region') is None else ('yes' if u['in_region'] else 'no')} | {_cell(u['note'])} |")
    L += _swing_markdown(data.get("swingup"))
    s = data.get("sweep")
    if s:
        L += ["", "## Robustness sweep", ""]
        if "error" in s:
            L.append(f"**error**: {s['error']}")
        else:
            L += [f"{s['method']} over {', '.join(s['axes'])} (seed {s['seed']}), scenario `{s['scenario']}`: "
                  f"**{s['pass_fraction']:.0%}** of {s['samples']} samples pass."
                  + (f" **error**: {s['error_rows']} samples could not run (see report.json)." if s.get("error_rows") else ""), "",
                  "Boundary: where, along one parameter, the samples that pass give way to those that fail "
                  "(if passes and failures interleave, no single value of that parameter separates them).", "",
                  "| parameter | boundary | passing values | failing values | pass fraction by bin |",
                  "|---|---|---|---|---|"]
            for ax, b in s["boundary"].items():
                bins = "; ".join(f"[{x['lo']:.3g}, {x['hi']:.3g}]: {_f(x['pass_fraction'])}" for x in b["bins"])
                rng = lambda a, z: "-" if a is None else f"{a:.4g} to {z:.4g}"  # noqa: E731
                L.append(f"| {_cell(ax)} | {_cell(b['boundary'])} | {rng(b['smallest_passing'], b['largest_passing'])} | "
                         f"{rng(b['smallest_failing'], b['largest_failing'])} | {_cell(bins)} |")
            L += [""] + [f"![{f}]({f})" for f in s["figures"]]
    L.append("")
    return "\n".join(L)


def _rigs_markdown(data: dict[str, Any]) -> list[str]:
    """The rig table (a matrix that names rigs): a row per scenario, a column per rig, each cell
    the case's outcome and the first criterion it broke (its full line under Scenarios)."""
    rigs = data.get("rigs")
    if not rigs:
        return []
    names = [r["name"] for r in rigs]
    grid: dict[str, dict[str, dict[str, Any]]] = {}
    for r in data["scenarios"]:
        if "rig" in r:
            grid.setdefault(r["scenario"], {})[r["rig"]] = r
    L = ["## Rigs", "", "Each scenario on each rig (`scenario@rig` under Scenarios; the design of `di`/`dd` made on "
         "the rig's own `rig:NAME` system, the rig's loop, drive, encoders and ratings):", ""]
    L += [f"- `{_cell(r['name'])}`: {_cell(r['description'] or r['rig'])} (`{_cell(r['rig'])}`)" for r in rigs]
    L += ["", "| scenario | " + " | ".join(f"`{_cell(n)}`" for n in names) + " |",
          "|---|" + "---|" * len(names)]
    for sc, row in grid.items():
        cells = []
        for n in names:
            r = row.get(n)
            if r is None:
                cells.append("-")
                continue
            shown = f"**{r['outcome']}**" if r.get("required", True) or r["outcome"] != "fail" else "fail (not required)"
            if r["outcome"] in ("fail", "xfail", "error") and r.get("reason"):
                shown += f": {r['reason']}"
            cells.append(_cell(shown))
        L.append(f"| `{_cell(sc)}` | " + " | ".join(cells) + " |")
    return L + [""]


def _controllers_markdown(data: dict[str, Any]) -> list[str]:
    """The report's header lines on what was tested: the user's gain (``--gain``) or each
    controller with its gain F and the scenarios it ran in."""
    g = data.get("gain")
    L = []
    if g:
        L += [f"Gain tested: **{g['label']}**, F = {_fmt_F(g['F'])} (`--gain {g['path']}`, sha256 {g['sha256']}), "
              "in place of each MuJoCo scenario's own controller.", ""]
    ctrls = data.get("controllers") or []
    if ctrls:
        L += ["Controllers tested (MuJoCo scenarios):", ""]
        L += [f"- {c['controller']}, F = {_fmt_F(c['F'])}: " + ", ".join(f"`{n}`" for n in c["scenarios"])
              for c in ctrls]
        L.append("")
    return L


def _swing_markdown(sw: dict[str, Any] | None) -> list[str]:
    if sw is None:
        return []
    L = ["", "## Swing-up, catch, balance", ""]
    if "error" in sw:
        return L + [f"**error**: {_cell(sw['error'])}"]
    rs = sw["random_starts"]
    L += [f"Scenario `{sw['scenario']}` from {rs['samples']} random hanging starts (seed {rs['seed']}: "
          "alpha = pi + U[-0.3, 0.3], the rates and the arm U[-1, 1]): "
          f"**{rs['success_fraction']:.0%}** pass the scenario's criteria; "
          f"{rs.get('balanced_fraction', 0.0):.0%} end caught and balanced; "
          f"the first catch holds on {rs.get('first_catch_fraction', 0.0):.0%}. "
          f"The catch: x^T P x <= {sw['catch_level']:.3g} ({sw['region_source']}); the certified level (the largest "
          f"ellipsoid inside the region where the Lipschitz bound was verified) is {sw['certified_level']:.3g}, so the "
          f"catch is {'certified for the state' if sw['certified'] else '**not certified**: it uses a level found by rollouts'}.",
          "", "| start x(0) | passed | catch time (s) | first catch kept | catch angle (rad) | catch rate (rad/s) |",
          "|---|---|---|---|---|---|"]
    for r in rs["runs"]:
        L.append(f"| {', '.join(f'{v:.3g}' for v in r['x0'])} | {r['passed']} | {_f(r['catch_time'])} | "
                 f"{r.get('first_catch_kept', False)} | {_f(r.get('catch_alpha'))} | {_f(r.get('catch_alpha_rate'))} |")
    if sw.get("levels"):
        lv = sw["levels"]
        L += ["", f"Catching region by rollouts ({lv['duration']:g} s balance runs of `{lv['scenario']}` from states on "
              "each level set x^T P x = level):", "", "| level | samples | pass fraction |", "|---|---|---|"]
        for row in lv["levels"]:
            L.append(f"| {row['level']:.3g}{' (certified)' if abs(row['level'] - lv['certified_level']) < 1e-12 else ''} | "
                     f"{row['samples']} | {row['pass_fraction']:.0%} |")
    return L


def _timings(data: dict[str, Any]) -> dict[str, Any]:
    """The wall times of the report's parts, taken out of their rows (which hold results alone, the
    same bit for bit on every run of the same inputs, cached certificates or not) into one section:
    ``scenarios`` and ``margins`` (seconds by name and by controller), ``sweep`` and ``swingup``
    (seconds, or None where the part did not run). junit's ``time`` attributes are these."""
    def take(x: dict[str, Any] | None) -> float | None:
        return None if x is None else x.pop("wall_time_s", None)

    return {"scenarios": {r["name"]: take(r) for r in data["scenarios"]},
            "margins": {m["controller"]: take(m) for m in data["delay_margins"]},
            "sweep": take(data.get("sweep")), "swingup": take(data.get("swingup"))}


def _seconds(v: Any) -> str:
    """A test case's time for junit: its wall time (s), 0 where none was measured."""
    return f"{v if isinstance(v, (int, float)) and math.isfinite(v) else 0.0:.3f}"


def _delay(v: Any, why: str = "") -> str:
    """A delay (s) in words: milliseconds to four digits (``72.75 ms``), or ``n/a`` with the
    reason there is no figure (never ``None s``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return f"n/a ({why})" if why else "n/a"
    return f"{1e3 * v:.4g} ms"


#: why a margins row has no measurement on the ideal plant when none was tried
_NO_IDEAL = "not measured: no positive certified actuation margin to check"


def _ms_cell(v: Any, why: str = "") -> str:
    """A margins table's cell: the delay ``v`` (s) in ms (no unit: the heading has it), or n/a with
    the reason there is none."""
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return f"{1e3 * v:.4g}"
    return _cell(f"n/a ({why or 'no figure'})")


def _why(m: dict[str, Any], key: str, default: str = "") -> str:
    """Why the margins row ``m`` has no ``key``: its ``why_none``, else ``default``."""
    return (m.get("why_none") or {}).get(key) or default


def _row_cell(m: dict[str, Any], key: str, default: str = "") -> str:
    return _ms_cell(m.get(key), _why(m, key, default))


def _best_actuation(m: dict[str, Any]) -> float | None:
    """The largest certified actuation-delay margin of a row: its design's or the analysis's."""
    return max((x for x in (m.get("certified_actuation"), m.get("certified_gain_actuation")) if x is not None),
               default=None)


def _ms(v: Any, why: str = "") -> str:
    """A delay (s) in milliseconds, or n/a with the reason."""
    return _delay(v, why)


def _margins_text(m: dict[str, Any]) -> str:
    """One margins row in words: the certificates, the spectral prediction and the measurement
    (each figure in ms, or n/a with the reason)."""
    w = lambda k: _why(m, k)  # noqa: E731
    bits = [f"certified loop delay (state feedback, the analysis LMI): {_ms(m.get('certified_gain'), w('certified_gain'))}"
            f" against the loop's own {_ms(m.get('own_loop'))}",
            f"certified actuation delay: state {_ms(m.get('certified_gain_actuation'), w('certified_gain_actuation'))}, "
            f"from the start (envelope) {_ms(m.get('certified_envelope_actuation'), w('certified_envelope_actuation'))}, "
            f"filtered estimator {_ms(m.get('certified_filtered_actuation'), w('certified_filtered_actuation'))}, "
            f"Kalman filter {_ms(m.get('certified_kalman_actuation'), w('certified_kalman_actuation'))}"]
    if m.get("certified") is not None:
        bits.append(f"the design's own loop-delay certificate: {_ms(m['certified'])}")
    bits.append(f"predicted loop delay (spectrum of the linearisation) {_ms(m.get('predicted'), w('predicted'))}, "
                f"measured actuation delay in MuJoCo {_ms(m.get('measured'), w('measured'))} ({m.get('runs', 0)} runs)")
    if m.get("certified_note"):
        bits.append(m["certified_note"])
    return "; ".join(bits)


#: the certified margins a margins row gives junit a test case each: (case, key, what it is)
_CERTIFIED_CASES = (
    ("certified-loop-design", "certified", "loop delay h certified by the dd-loop design's own certificate"),
    ("certified-loop-analysis", "certified_gain", "loop delay h certified by the analysis LMI of the gain's loop"),
    ("certified-actuation-design", "certified_actuation",
     "actuation delay on top of the loop's own, certified by the dd-loop design's own certificate"),
    ("certified-actuation", "certified_gain_actuation", "actuation delay on top of the loop's own, certified by the analysis LMI"),
    ("certified-loop-envelope", "certified_envelope",
     "loop delay h certified from the scenario's start, l found on the box the certificate proves it never leaves"),
    ("certified-actuation-envelope", "certified_envelope_actuation",
     "actuation delay on top of the loop's own, certified from the scenario's start (the envelope)"),
    ("certified-actuation-filter", "certified_filtered_actuation",
     "actuation delay certified through the filtered-difference estimator"),
    ("certified-actuation-kalman", "certified_kalman_actuation", "actuation delay certified through the Kalman filter"),
)


def _certified_cases(suite: Any, m: dict[str, Any], time_s: str) -> int:
    """A junit test case per certified margin of the row ``m`` (its figure in the case's
    properties and system-out); a figure that does not exist is skipped with the reason. Returns
    how many were skipped."""
    skipped = 0
    for case, key, what in _CERTIFIED_CASES:
        v = m.get(key)
        tc = ET.SubElement(suite, "testcase", classname="riplmi.suite.validate.margins",
                           name=f"margins/{m['controller']}/{case}", time=time_s)
        props = ET.SubElement(tc, "properties")
        for k, val in (("controller", m["controller"]), ("scenario", m.get("scenario", "")), ("figure", key),
                       ("unit", "s"), ("value", "n/a" if v is None else repr(float(v))),
                       ("delay_class", m.get("delay_class", "")), ("own_loop_s", _f(m.get("own_loop")))):
            ET.SubElement(props, "property", name=k, value=str(val))
        if v is None:
            ET.SubElement(tc, "skipped", message=f"no figure: {_why(m, key, 'no certificate')}")
            skipped += 1
        else:
            ET.SubElement(tc, "system-out").text = f"{what}: {_delay(v)}"
    return skipped


def _junit(data: dict[str, Any], path: str) -> None:
    """The report as JUnit XML: a test case per scenario, per margins controller, the swing-up and
    the sweep. A failure of a required scenario is a ``<failure>``; one that is not required
    (the job passes) is ``<skipped>`` with its reason, so CI shows no red test in a green job."""
    rs = data["scenarios"]
    tm = data.get("timings") or {}
    t_sc, t_mg = tm.get("scenarios") or {}, tm.get("margins") or {}
    margins = data.get("delay_margins") or []
    sweep = data.get("sweep")
    sw = data.get("swingup")
    sweep_error = sweep is not None and ("error" in sweep or bool(sweep.get("error_rows")))
    inconsistent = [m for m in margins if "error" not in m and m.get("consistent") is False]
    required_fail = [r for r in rs if r["outcome"] == "fail" and r["required"]]
    skipped = [r for r in rs if r["outcome"] == "xfail" or (r["outcome"] == "fail" and not r["required"])]
    suite = ET.Element("testsuite", name="riplmi.suite.validate",
                       tests=str(len(rs) + len(margins) + (sweep is not None) + (sw is not None)),
                       failures=str(len(required_fail) + len(inconsistent)),
                       errors=str(sum(r["outcome"] == "error" for r in rs) + sum("error" in m for m in margins)
                                  + sweep_error + ("error" in (sw or {}))),
                       skipped=str(len(skipped)),
                       time=_seconds(sum(float(_seconds(x)) for x in [*t_sc.values(), *t_mg.values(), tm.get("swingup"), tm.get("sweep")])))
    props = ET.SubElement(suite, "properties")
    g = data.get("gain")
    for k, v in ((("gain", g["label"]), ("gain_path", g["path"]), ("gain_sha256", g["sha256"]), ("gain_F", _fmt_F(g["F"])))
                 if g else (("gain", "each scenario's own controller"),)):
        ET.SubElement(props, "property", name=k, value=str(v))
    for r in rs:
        tc = ET.SubElement(suite, "testcase", classname="riplmi.suite.validate", name=r["name"],
                           time=_seconds(t_sc.get(r["name"])))
        c = r.get("controller")
        if r.get("controller_label") or isinstance(c, dict):
            cp = ET.SubElement(tc, "properties")
            ET.SubElement(cp, "property", name="controller", value=str(r.get("controller_label") or c.get("source")))
            if isinstance(c, dict) and c.get("F") is not None:
                ET.SubElement(cp, "property", name="gain_F", value=_fmt_F(c["F"]))
            if r.get("note"):
                ET.SubElement(cp, "property", name="note", value=r["note"])
            if r.get("rig"):
                ET.SubElement(cp, "property", name="scenario", value=r["scenario"])
                ET.SubElement(cp, "property", name="rig", value=r["rig"])
        if r["outcome"] == "fail" and r["required"]:
            ET.SubElement(tc, "failure", message=r["reason"]).text = json.dumps(jsonable(r["metrics"]), default=str)
        elif r["outcome"] == "fail":
            ET.SubElement(tc, "skipped", message=f"not required: failed: {r['reason']}")
        elif r["outcome"] == "error":
            ET.SubElement(tc, "error", message=r["reason"]).text = r.get("traceback", "")
        elif r["outcome"] == "xfail":
            ET.SubElement(tc, "skipped", message=f"expected failure: {r.get('expected_reason', '')}: {r['reason']}")
        elif r["outcome"] == "xpass":
            ET.SubElement(tc, "system-out").text = f"unexpected pass (expected to fail: {r.get('expected_reason', '')})"
    # the delay margins and the sweep are test cases too: their errors show in CI; each certified
    # margin a case of its own with its figure
    cert_skipped = 0
    for m in margins:
        tc = ET.SubElement(suite, "testcase", classname="riplmi.suite.validate.margins", name=f"margins/{m['controller']}",
                           time=_seconds(t_mg.get(m["controller"])))
        if "error" in m:
            ET.SubElement(tc, "error", message=m["error"])
            continue
        if m.get("consistent") is False:
            ET.SubElement(tc, "failure", message=m.get("inconsistency", "a certified margin above the measured one"))
        ET.SubElement(tc, "system-out").text = _margins_text(m)
        cert_skipped += _certified_cases(suite, m, _seconds(0.0))
    if sw is not None:
        tc = ET.SubElement(suite, "testcase", classname="riplmi.suite.validate.swingup", name="swingup", time=_seconds(tm.get("swingup")))
        if "error" in sw:
            ET.SubElement(tc, "error", message=sw["error"])
        else:
            rs = sw["random_starts"]
            ET.SubElement(tc, "system-out").text = (f"{rs.get('balanced_fraction', rs['success_fraction']):.0%} of "
                                                    f"{rs['samples']} random hanging starts balanced, "
                                                    f"{rs['success_fraction']:.0%} within every criterion")
    if sweep is not None:
        tc = ET.SubElement(suite, "testcase", classname="riplmi.suite.validate.sweep", name="sweep", time=_seconds(tm.get("sweep")))
        if "error" in sweep:
            ET.SubElement(tc, "error", message=sweep["error"])
        elif sweep.get("error_rows"):
            first = next(r["error"] for r in sweep["results"] if r.get("error") is not None)
            ET.SubElement(tc, "error", message=f"{sweep['error_rows']} of {sweep['samples']} samples could not run: {first}")
        else:
            ET.SubElement(tc, "system-out").text = f"{sweep['pass_fraction']:.0%} of {sweep['samples']} samples pass"
    suite.set("tests", str(len(suite.findall("testcase"))))
    suite.set("skipped", str(len(skipped) + cert_skipped))
    root = ET.Element("testsuites", name="riplmi")
    root.append(suite)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def plan_from_matrix(path: str | None = None, **overrides: Any) -> Plan:
    """The sweep of a matrix file's ``[sweep]`` section (the built-in matrix by default), on the
    matrix's own scenario of that name or a built-in one."""
    from riplmi.sweeps import sweep_run

    m = load_matrix(path or DEFAULT_MATRIX)
    if m.sweep is None:
        raise RiplmiError(f"--matrix: {m.path} has no [sweep] section")
    name, base = _section_scenario(m, {"scenario": m.sweep.get("scenario", "balance")})
    try:
        return sweep_run.plan_of_table(m.sweep, base, m.path, **overrides)
    except RiplmiError as e:
        raise RiplmiError(f"{m.path}: sweep.{e}" if not str(e).startswith("--") else str(e)) from None
