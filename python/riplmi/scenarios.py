"""Named closed-loop scenarios (``scenarios.toml`` beside this file), or a user's own file.

A scenario: initial state, the plant's delay ``tau`` and the loop delays, the plant variant, the
controller (``di``/``dd`` synthesised on ``design_system``, ``paper``, or a gain file), the
duration, the control rate (physics steps per control step) and pass criteria on the metrics.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, fields, replace
from typing import Any

from riplmi._native import RiplmiError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "CRITERIA", "load", "get", "names", "DEFAULT_FILE"]

DEFAULT_FILE = os.path.join(os.path.dirname(__file__), "scenarios.toml")

#: Criteria a scenario may state, and the metric each bounds (all "metric <= value").
CRITERIA = {
    "max_abs_alpha": "largest |alpha| over the run (rad)",
    "max_abs_theta": "largest |theta| over the run (rad)",
    "settling_time": "time after which |alpha| stays within settle_band (s)",
    "final_abs_alpha": "largest |alpha| over the last 10% of the run (rad)",
    "peak_abs_u": "largest |u|",
    "ise": "integral of alpha^2 (rad^2 s)",
}


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run of the MuJoCo pendulum."""

    name: str
    description: str
    x0: tuple[float, ...] = (0.1, 0.0, 0.0, 0.0)
    tau: float = 2.0
    measurement_delay: float = 0.0
    actuation_delay: float = 0.0
    duration: float = 10.0
    control_every: int = 1
    controller: str = "di"
    design_system: str = "rip-mujoco"
    lipschitz: float = 1.0
    variant: dict[str, Any] = field(default_factory=dict)
    criteria: dict[str, float] = field(default_factory=lambda: {
        "max_abs_alpha": 0.5, "settling_time": 8.0, "final_abs_alpha": 0.05})
    settle_band: float = 0.05
    expect: str = "pass"
    reason: str = ""
    required: bool = True

    def validate(self, where: str = "") -> None:
        """Raise a one-line :class:`RiplmiError` naming the first bad field."""
        at = f"{where}[{self.name}]." if where else f"{self.name}."
        if len(self.x0) != 4 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in self.x0):
            raise RiplmiError(f"{at}x0: expected 4 finite numbers [alpha, alpha_dot, theta, theta_dot]")
        for k in ("tau", "measurement_delay", "actuation_delay"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise RiplmiError(f"{at}{k}: must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration > 0):
            raise RiplmiError(f"{at}duration: must be > 0, got {self.duration!r}")
        if isinstance(self.control_every, bool) or not isinstance(self.control_every, int) or self.control_every < 1:
            raise RiplmiError(f"{at}control_every: must be a whole number of physics steps >= 1, got {self.control_every!r}")
        if self.expect not in ("pass", "fail"):
            raise RiplmiError(f"{at}expect: must be 'pass' or 'fail', got {self.expect!r}")
        for k, v in self.criteria.items():
            if k not in CRITERIA:
                raise RiplmiError(f"{at}criteria.{k}: unknown metric (known: {', '.join(CRITERIA)})")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RiplmiError(f"{at}criteria.{k}: must be a number, got {v!r}")
        from riplmi.plant import RipVariant

        known = {f.name for f in fields(RipVariant)}
        for k in self.variant:
            if k not in known:
                raise RiplmiError(f"{at}variant.{k}: unknown plant parameter")
        try:
            RipVariant(**self.variant).validate()
        except RiplmiError as e:
            raise RiplmiError(f"{at}variant.{e}") from None
        except TypeError as e:
            raise RiplmiError(f"{at}variant: {e}") from None

    def with_(self, **changes: Any) -> "Scenario":
        """A copy with fields changed (``None`` values are ignored)."""
        s = replace(self, **{k: v for k, v in changes.items() if v is not None})
        s.validate()
        return s


_FIELDS = {f.name: f for f in fields(Scenario)}


def _from_table(name: str, table: dict[str, Any], where: str) -> Scenario:
    kw: dict[str, Any] = {"name": name}
    for k, v in table.items():
        if k == "name" or k not in _FIELDS:
            raise RiplmiError(f"{where}[{name}].{k}: unknown key (known: {', '.join(n for n in _FIELDS if n != 'name')})")
        kw[k] = tuple(v) if k == "x0" and isinstance(v, list) else v
    if "description" not in kw:
        raise RiplmiError(f"{where}[{name}].description: missing")
    base = Scenario(name=name, description=kw["description"])
    if "criteria" in kw:
        if not isinstance(kw["criteria"], dict):
            raise RiplmiError(f"{where}[{name}].criteria: must be a table")
        kw["criteria"] = {**base.criteria, **kw["criteria"]}
    try:
        s = Scenario(**kw)
    except TypeError as e:
        raise RiplmiError(f"{where}[{name}]: {e}") from None
    s.validate(where)
    return s


def load(path: str = DEFAULT_FILE) -> dict[str, Scenario]:
    """Every scenario of a TOML file, by name."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as e:
        raise RiplmiError(f"{path}: cannot read: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise RiplmiError(f"{path}: {e}") from None
    out = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise RiplmiError(f"{path}: {name}: expected a table [{name}]")
        out[name] = _from_table(name, table, path)
    if not out:
        raise RiplmiError(f"{path}: no scenarios")
    return out


def names() -> list[str]:
    """Names of the built-in scenarios."""
    return list(load())


def get(name: str) -> Scenario:
    """A built-in scenario by name."""
    all_ = load()
    if name not in all_:
        raise RiplmiError(f"scenario: unknown scenario '{name}' (known: {', '.join(all_)})")
    return all_[name]
