"""Named closed-loop scenarios (``scenarios.toml`` beside this file), or a user's own file.

A scenario: initial state, the plant's delay ``tau`` and the loop delays, the plant variant, the
controller (``di``/``dd`` synthesised on ``design_system``, ``paper``, or a gain file), the
duration, the sensing chain (control rate, estimator, latency, jitter, noise) and pass criteria on
the metrics. The defaults (below, and in the docs: The rig) are those of a rig.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field, fields, replace
from typing import Any

from riplmi._native import RiplmiError

__all__ = ["Scenario", "CRITERIA", "load", "get", "names", "DEFAULT_FILE", "loop_delay_bound", "on_rig", "on_rig_values", "swing_params", "swing_energy"]

DEFAULT_FILE = os.path.join(os.path.dirname(__file__), "scenarios.toml")

#: Criteria a scenario may state, and the metric each bounds (all "metric <= value").
CRITERIA = {
    "max_abs_alpha": "largest |alpha| of the continuous angle over the run (rad; a turn over counts 2 pi)",
    "max_abs_theta": "largest |theta| over the run (rad)",
    "settling_time": "time after which alpha stays within settle_band of the nearest upright (s)",
    "final_abs_alpha": "largest distance of alpha to the nearest upright over the last 10% of the run (rad)",
    "peak_abs_u": "largest |u|",
    "ise": "integral of alpha^2, alpha from the nearest upright (rad^2 s)",
    "saturated_fraction": "fraction of the time after the transient with |u| at its limit",
    "u_tv_per_s": "total variation of u per second after the transient",
    "u_rms": "RMS of u after the transient",
    "u_rms_run": "RMS of u over the whole run, swing-up and transient included (the duty cycle's)",
    "u_hf_rms": "RMS of u above ~10 Hz (u minus its 50 ms moving average) after the transient: the chatter",
    "catch_time": "time of the catch that held: the last switch from the swing-up to the balancing law (s)",
    "stop_impacts_per_s": "impacts on the gear play's stop per second after the transient",
    "stop_peak_impact_speed": "largest approach speed of an impact on the gear play's stop over the run (rad/s)",
    "stop_peak_torque": "largest torque through the gear play's stop over the run (N m)",
    "current_peak": "largest motor current over the run (A)",
    "current_rms_run": "RMS motor current over the whole run, swing-up included (A)",
    "current_rms_load": "current_rms_run over the motor's continuous current rating (the duty cycle's load; 1 is the rating)",
    "current_limit_fraction": "fraction of the whole run with the current at the amplifier's limit",
    "winding_temperature_peak": "largest winding temperature of the thermal model over the run, from ambient (C)",
    "thermal_load": "the winding's largest temperature rise over its rated rise (1 is the rated maximum)",
}

#: The pass criteria of a scenario that states none (the docs give their reasons: The rig, metrics and criteria).
DEFAULT_CRITERIA = {
    "max_abs_alpha": 0.5, "settling_time": 8.0, "final_abs_alpha": 0.05,
    "saturated_fraction": 0.01, "u_hf_rms": 0.2, "u_tv_per_s": 20.0,
    # the gear is rated for the torque its drive can apply, I_p u_max = 6.38 N m/V x 10 V: an
    # impact through the play's stop above it is a blow the teeth are not sized for
    "stop_peak_torque": 63.8,
    # the motor within its ratings over the whole run, the swing-up included: what heats the
    # winding is the whole run, not what is left after the transient. The duty cycle's RMS current
    # within the continuous rating (the run repeated), and the winding below its rated maximum
    "current_rms_load": 1.0, "thermal_load": 1.0,
}


#: The largest ``sensor_noise`` (rad, one standard deviation): half a turn.
SENSOR_NOISE_MAX = math.pi
#: The largest ``process_noise`` density ((rad/s²)²/Hz): far past the observer-speed rule's 1e8.
PROCESS_NOISE_MAX = 1e12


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
    control_rate: float = 500.0
    estimator: str = "kalman"
    estimator_bandwidth: float = 50.0
    process_noise: float = 0.0
    observer_speed: float = 4.0
    latency: float = 0.001
    jitter: float = 0.00005
    sensor_noise: float = 0.0
    seed: int = 0
    transient: float = 1.0
    swing_up: bool = False
    catch_level: float = 0.0
    release_factor: float = 4.0
    swing_gain: float = 20.0
    swing_theta_gain: float = 3.0
    swing_theta_dot_gain: float = 0.0
    #: ``s₀`` (rad/s) of the smooth pump ``sat(α̇ cos α / s₀)``; 0: the sign (bang-bang).
    swing_smoothing: float = 0.0
    #: The pump's own limit (V); 0: the amplifier's.
    swing_limit: float = 0.0
    swing_bandwidth: float = 20.0
    disturbance: dict[str, Any] = field(default_factory=dict)
    controller: str = "di"
    design_system: str = "rip-mujoco"
    #: ``dd-loop`` only: the loop-delay bound ``h̄`` (s) to design for, ``"max"`` for the largest
    #: certified one, or None for the scenario's own loop (:func:`loop_delay_bound`).
    design_loop_delay: float | str | None = None
    lipschitz: float = 1.0
    #: The rig (a preset's name or a rig file, :mod:`riplmi.rig.rigfile`); "" the paper's
    #: ``rip.xml``. :func:`on_rig` puts a scenario on a rig.
    rig: str = ""
    variant: dict[str, Any] = field(default_factory=dict)
    criteria: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_CRITERIA))
    settle_band: float = 0.05
    expect: str = "pass"
    reason: str = ""
    required: bool = True

    def validate(self, where: str = "") -> None:
        """Raise a one-line :class:`RiplmiError` naming the first bad field."""
        at = f"{where}[{self.name}]." if where else f"{self.name}."
        # (a bool is no number: True is not a delay of 1 s)
        num = lambda v: not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)  # noqa: E731
        if not isinstance(self.x0, (tuple, list)) or len(self.x0) != 4 or not all(num(v) for v in self.x0):
            raise RiplmiError(f"{at}x0: expected 4 finite numbers [alpha, alpha_dot, theta, theta_dot]")
        for k in ("tau", "measurement_delay", "actuation_delay"):
            v = getattr(self, k)
            if not (num(v) and v >= 0):
                raise RiplmiError(f"{at}{k}: must be a finite number >= 0, got {v!r}")
        if not (num(self.duration) and self.duration > 0):
            raise RiplmiError(f"{at}duration: must be > 0, got {self.duration!r}")
        for k in ("control_rate", "estimator_bandwidth", "observer_speed", "swing_bandwidth"):
            v = getattr(self, k)
            if not (num(v) and v > 0):
                raise RiplmiError(f"{at}{k}: must be a finite number > 0, got {v!r}")
        for k in ("latency", "jitter", "sensor_noise", "transient", "process_noise"):
            v = getattr(self, k)
            if not (num(v) and v >= 0):
                raise RiplmiError(f"{at}{k}: must be a finite number >= 0, got {v!r}")
        if not isinstance(self.swing_up, bool):
            raise RiplmiError(f"{at}swing_up: must be true or false, got {self.swing_up!r}")
        for k in ("catch_level", "swing_gain", "swing_theta_gain", "swing_theta_dot_gain", "swing_smoothing", "swing_limit"):
            v = getattr(self, k)
            if not (num(v) and v >= 0):
                raise RiplmiError(f"{at}{k}: must be a finite number >= 0, got {v!r}")
        if not (num(self.release_factor) and self.release_factor > 1):
            raise RiplmiError(f"{at}release_factor: must be a finite number > 1 (the hysteresis), got {self.release_factor!r}")
        if self.disturbance:
            d = self.disturbance
            if not isinstance(d, dict):
                raise RiplmiError(f"{at}disturbance: must be a table with time, duration, torque, on")
            for k in d:
                if k not in ("time", "duration", "torque", "on"):
                    raise RiplmiError(f"{at}disturbance.{k}: unknown key (known: time, duration, torque, on)")
            for k in ("time", "duration", "torque"):
                if k not in d or not num(d[k]):
                    raise RiplmiError(f"{at}disturbance.{k}: must be a finite number")
            if d["time"] < 0 or d["duration"] <= 0:
                raise RiplmiError(f"{at}disturbance: time must be >= 0 and duration > 0")
            if d.get("on", "pendulum") not in ("pendulum", "arm"):
                raise RiplmiError(f"{at}disturbance.on: must be 'pendulum' or 'arm', got {d.get('on')!r}")
        from riplmi.rig.estimator import KINDS

        if self.estimator not in KINDS:
            raise RiplmiError(f"{at}estimator: must be one of {', '.join(KINDS)}, got {self.estimator!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise RiplmiError(f"{at}seed: must be a whole number >= 0, got {self.seed!r}")
        if not 1.0 / self.control_rate <= self.duration:
            raise RiplmiError(f"{at}control_rate: {self.control_rate:g} Hz gives no control period within the "
                              f"duration {self.duration:g} s")
        # ranges past which the estimator's design has no meaning (and its numbers overflow)
        if self.sensor_noise > SENSOR_NOISE_MAX:
            raise RiplmiError(f"{at}sensor_noise: {self.sensor_noise:g} rad must be at most {SENSOR_NOISE_MAX:g} rad "
                              "(a noise of more than half a turn measures nothing)")
        if self.process_noise > PROCESS_NOISE_MAX:
            raise RiplmiError(f"{at}process_noise: {self.process_noise:g} (rad/s^2)^2/Hz must be at most {PROCESS_NOISE_MAX:g}")
        if self.latency >= 1.0 / self.control_rate:
            raise RiplmiError(f"{at}latency: {self.latency} s must be below the control period {1.0 / self.control_rate:g} s "
                              "(a longer delay is an actuation_delay)")
        if self.jitter >= 1.0 / self.control_rate:
            raise RiplmiError(f"{at}jitter: {self.jitter} s must be below the control period {1.0 / self.control_rate:g} s")
        if self.latency + self.jitter >= 1.0 / self.control_rate:
            raise RiplmiError(f"{at}jitter: with the latency {self.latency:g} s, {self.jitter:g} s must leave the command "
                              f"arriving within the control period {1.0 / self.control_rate:g} s")
        d = self.design_loop_delay
        if d is not None:
            if self.controller != "dd-loop":
                raise RiplmiError(f"{at}design_loop_delay: only the dd-loop controller designs for a loop delay, "
                                  f"not {self.controller!r}")
            if d != "max" and not (num(d) and d >= 0):
                raise RiplmiError(f"{at}design_loop_delay: must be a finite number >= 0 (s) or 'max', got {d!r}")
        if self.expect not in ("pass", "fail"):
            raise RiplmiError(f"{at}expect: must be 'pass' or 'fail', got {self.expect!r}")
        for k, v in self.criteria.items():
            if k not in CRITERIA:
                raise RiplmiError(f"{at}criteria.{k}: unknown metric (known: {', '.join(CRITERIA)})")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RiplmiError(f"{at}criteria.{k}: must be a number, got {v!r}")
        if not isinstance(self.rig, str):
            raise RiplmiError(f"{at}rig: must be a preset's name or a rig file's path, got {self.rig!r}")
        if self.rig:
            from riplmi.rig import rigfile

            try:
                rigfile.load_rig(self.rig)
            except RiplmiError as e:
                raise RiplmiError(f"{at}{e}") from None
        from riplmi.rig.plant import RipVariant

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
        """A copy with fields changed (``None`` values are ignored). A new ``controller`` that the
        description does not mention is named in it (with a gain file's name and digest), so no
        report calls a user's gain by the scenario's built-in controller."""
        changes = {k: v for k, v in changes.items() if v is not None}
        ctrl = changes.get("controller")
        if ctrl is not None and ctrl != self.controller and "description" not in changes:
            changes["description"] = f"{self.description}; run here with {controller_label(ctrl)} instead of {self.controller}"
        s = replace(self, **changes)
        s.validate()
        return s


def on_rig(sc: Scenario, rig: Any) -> Scenario:
    """``sc`` on a rig (a preset's name, a rig file's path, or a
    :class:`~riplmi.rig.rigfile.Rig`): the rig's MJCF and RipVariant fields (the scenario's own
    ``variant`` fields on top), the design system ``rig:NAME`` made from its MuJoCo model, its
    coupling delay (``τ = 0`` without the paper's delayed coupling), and its loop (rate,
    latency, jitter) where the scenario keeps the built-in defaults; the criteria that are the
    paper rig's figures (the gear's rated torque ``I_p u_max``) are the rig's own where the
    scenario keeps the defaults (the current and thermal loads are ratios to the rig's own
    ratings). The paper's rig (``rig = "paper"``) keeps the scenario's criteria."""
    from riplmi.rig import rigfile

    r = rigfile.load_rig(rig)
    spec = r.origin
    base = Scenario(name=sc.name, description=sc.description)
    changes: dict[str, Any] = {"rig": spec, "variant": {**r.variant(), **sc.variant},
                               "design_system": f"rig:{spec}"}
    if not r.delayed_coupling:
        changes["tau"] = 0.0
    elif sc.tau == base.tau:
        changes["tau"] = r.tau
    for k, v in r.loop.items():
        if getattr(sc, k) == getattr(base, k):
            changes[k] = v
    if sc.swing_up and r.catch_level is not None:
        # a level of xᵀPx is the rig's own (P of its design): the paper rig's means nothing here
        changes["catch_level"] = r.catch_level
    if r.name != "paper":
        dv = r.derived()
        crit = dict(sc.criteria)
        u_max = r.file["amplifier"]["voltage_max_v"]
        # the gear's rating: its datasheet's momentary torque, else the rig's drive's torque at the
        # rail; the current and thermal loads are ratios to the rig's own ratings already
        rating = r.file["gear"].get("momentary_torque_nm")
        own = {"stop_peak_torque": dv["input_gain"] * u_max if rating is None else float(rating)}
        for k, v in own.items():
            if crit.get(k) == DEFAULT_CRITERIA.get(k):
                crit[k] = v
        changes["criteria"] = crit
    # the scenario's own text describes the paper's rig: say first what runs here
    design = (f"{sc.controller} designed on rig:{spec}" if sc.controller in ("di", "dd", "dd-loop")
              else f"controller {sc.controller} (not designed on this rig)")
    changes["description"] = (f"on the rig {r.name}, with its own model, drive and loop; {design}"
                              + ("" if r.delayed_coupling else "; no delayed coupling (tau = 0)")
                              + f". On the paper's rig: {sc.description}")
    out = replace(sc, **changes)
    out.validate()
    return out


def on_rig_values(sc: Scenario, values: dict[str, float]) -> Scenario:
    """``sc`` on its rig (the paper's preset when it has none, through :func:`on_rig`) with the
    rig file's parameters ``values`` (``rig.SECTION.KEY`` -> value) changed: the plant (the MJCF,
    the RipVariant fields, the coupling delay, the loop, the gear's rated torque) is the
    regenerated rig's (:func:`riplmi.rig.rigfile.with_values`, cached by its digest), where the
    scenario keeps the nominal rig's; the design is the nominal rig's (``design_system`` kept):
    a sweep asks how a design made for one rig holds on its neighbours."""
    from riplmi.rig import rigfile

    base = sc if sc.rig else on_rig(sc, "paper")
    nom = rigfile.load_rig(base.rig)
    new = rigfile.with_values(nom, values)
    nv, pv = nom.variant(), new.variant()
    variant = {k: (pv[k] if k in pv and v == nv.get(k) else v) for k, v in base.variant.items()}
    variant.update({k: v for k, v in pv.items() if k not in base.variant})
    changes: dict[str, Any] = {"rig": new.origin, "variant": variant}
    if base.tau == nom.tau:
        changes["tau"] = new.tau
    for k, v in new.loop.items():
        if getattr(base, k) == nom.loop[k]:
            changes[k] = v
    torque = lambda r: r.derived()["input_gain"] * r.file["amplifier"]["voltage_max_v"]  # noqa: E731
    crit = dict(base.criteria)
    if "stop_peak_torque" in crit and math.isclose(crit["stop_peak_torque"], torque(nom), rel_tol=1e-12):
        crit["stop_peak_torque"] = torque(new)
    changes["criteria"] = crit
    changes["description"] = (f"{base.description}; the rig's " + ", ".join(f"{k} = {v:g}" for k, v in values.items()))
    out = replace(base, **changes)
    out.validate()
    return out


def swing_params(sc: Scenario) -> tuple[float, float]:
    """The swing-up's ``(B, D)``: the pendulum's inertia about its pivot and its gravity moment
    ``m g l_c``, from which the pump reads the energy ``E = B α̇²/2 + D (cos α − 1)`` (0 at upright
    rest, ``−2 D`` hanging). On a rig (``sc.rig``) the rig's own (its file's pendulum); otherwise
    the paper's ``B_p``, ``D_p``."""
    if sc.rig:
        from riplmi.rig import rigfile

        dv = rigfile.load_rig(sc.rig).derived()
        return float(dv["pendulum_inertia_pivot"]), float(dv["gravity_torque"])
    from riplmi.rig.plant import PARAMS

    return float(PARAMS["B_p"]), float(PARAMS["D_p"])


def swing_energy(sc: Scenario, alpha: Any, alpha_dot: Any) -> Any:
    """The swing-up's energy ``E − E_upright`` at ``(α, α̇)`` (arrays or floats) with the scenario's
    :func:`swing_params`."""
    import numpy as np

    B, D = swing_params(sc)
    return 0.5 * B * np.asarray(alpha_dot) ** 2 + D * (np.cos(alpha) - 1.0)


def check(field: str, v: Any) -> "Scenario":
    """A :class:`Scenario` (a one-line error naming ``field`` otherwise), validated."""
    if not isinstance(v, Scenario):
        raise RiplmiError(f"{field}: must be a Scenario (riplmi.rig.scenarios.get(name)), got {type(v).__name__}")
    v.validate()
    return v


def controller_label(spec: str) -> str:
    """A controller in words: ``the dd controller``, or for a gain file its name and the first
    digits of its contents' SHA-256 (``the gain file mygain.toml, sha256 3f2a…``)."""
    import hashlib

    if os.path.isfile(spec):
        try:
            with open(spec, "rb") as fh:
                digest = hashlib.sha256(fh.read()).hexdigest()[:12]
        except OSError:
            digest = "unreadable"
        return f"the gain file {os.path.basename(spec)} (sha256 {digest})"
    return f"the {spec} controller"


_FIELDS = {f.name: f for f in fields(Scenario)}
#: The field names of a scenario.
FIELDS = tuple(_FIELDS)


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
    """Every scenario of a TOML file, by name (parsed once per process for the file's contents)."""
    try:
        st = os.stat(path)
        key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    except OSError as e:
        raise RiplmiError(f"{path}: cannot read: {e.strerror}") from None
    return dict(_load(path, key))


@functools.lru_cache(maxsize=8)
def _load(path: str, _key: tuple) -> dict[str, Scenario]:
    from riplmi._util import checks

    data = checks.read_toml("scenarios", path)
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
        raise RiplmiError(f"scenario: unknown scenario {name!r} (known: {', '.join(all_)})")
    return all_[name]


def loop_delay_bound(sc: Scenario, *, jitter: bool = True) -> float:
    """The bound ``h̄`` on the loop delay of ``sc`` in the input-delay model ``u(t) = F x(t − h(t))``:
    the age of the held sample (one control period), the computation latency, the measurement and
    actuation delays, and with ``jitter`` the largest sampling jitter: the rollout applies a command
    whose sample was taken late as late, so the held sample is up to that much older (a design
    for ``h̄`` reads it as a delay of the whole sample; the analysis margins read the angles' own
    error as an uncertainty, the samples on the grid, and the late command in this bound).
    ``jitter=False``: the loop's constant part and one period (less the period, the constant
    part the sampled class's late sawtooth starts from). The velocity estimator's own lag is not in it (the certificate treats
    the estimate as the state)."""
    return 1.0 / sc.control_rate + sc.latency + (sc.jitter if jitter else 0.0) + sc.measurement_delay + sc.actuation_delay


def chain_text(sc: Scenario) -> str:
    """The sensing and actuation chain of a scenario, in one line."""
    # the kalman estimator's covariance does not bound its error (docs/rig/sensing.md): by default
    # its gain is a Kalman gain whose noise density places its poles, an observer, not a filter
    kalman = ("observer placed by pole (Kalman form)" if not sc.process_noise
              else f"Kalman-form observer (process noise {sc.process_noise:g})")
    est = {"kalman": kalman, "filtered": f"filtered derivative at {sc.estimator_bandwidth:g} Hz",
           "difference": "raw backward difference", "ideal": "ideal rates (qvel)"}[sc.estimator]
    bits = [f"{sc.control_rate:g} Hz", est, f"latency {1e3 * sc.latency:g} ms"]
    if sc.measurement_delay or sc.actuation_delay:
        bits.append(f"delays {1e3 * sc.measurement_delay:g} + {1e3 * sc.actuation_delay:g} ms")
    if sc.jitter:
        bits.append(f"jitter {1e6 * sc.jitter:g} us")
    if sc.sensor_noise:
        bits.append(f"sensor noise {sc.sensor_noise:g} rad")
    return ", ".join(bits)
