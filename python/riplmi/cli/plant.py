"""``riplmi plant linearize|check``: the MuJoCo model against the analytic one."""

from __future__ import annotations

import argparse
from typing import Any
import json
import math
import sys

import numpy as np

from riplmi.cli._common import UsageError, fmt_matrix, fmt_vec


def plant_linearize(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi plant linearize``: MuJoCo against the analytic model and against (12)."""
    from riplmi.rig import plant

    c = plant.compare_with_paper()
    if args.json:
        out.write(json.dumps(c) + "\n")
        return 0
    for key, title in (("mujoco", "MuJoCo (mjd_transitionFD)"), ("analytic", "analytic coupled equations"), ("paper_12", "(12), 25.54 x1 in A")):
        out.write(f"{title}:\nA =\n{fmt_matrix(np.array(c[key]['A']))}\nB = {fmt_vec(c[key]['B'])}\n")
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
