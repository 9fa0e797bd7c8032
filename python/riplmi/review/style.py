"""The shared look of recordings, figures and reports: one colour and one name per variable, and
the words for an outcome."""

from __future__ import annotations

#: one colour per variable (RGB), in every panel of every recording and in the figures
COLORS: dict[str, tuple[int, int, int]] = {
    "alpha": (228, 26, 28),        # pendulum angle: red
    "alpha_dot": (255, 127, 0),    # its rate: orange
    "theta": (55, 126, 184),       # arm angle: blue
    "theta_dot": (0, 190, 200),    # its rate: cyan
    "u": (77, 175, 74),            # command: green
    "coupling": (152, 78, 163),    # delayed coupling torque: purple
    "play": (166, 86, 40),         # gear play: brown
    "V": (240, 240, 240),          # Lyapunov-Krasovskii functional: white (dark viewer), black in figures
}
# the states, outputs and inputs of a delay-differential run, by index
_PALETTE = [(228, 26, 28), (255, 127, 0), (55, 126, 184), (0, 190, 200), (247, 129, 191), (255, 255, 51)]
_OUTPUTS = [(152, 78, 163), (166, 86, 40), (153, 153, 153), (247, 129, 191)]
_INPUTS = [(77, 175, 74), (255, 255, 51), (0, 128, 128), (128, 0, 0)]

STATE_NAMES = ("alpha", "alpha_dot", "theta", "theta_dot")

def color_of(kind: str, i: int = 0) -> tuple[int, int, int]:
    """The colour of a variable: ``kind`` a key of :data:`COLORS`, or ``state``/``output``/
    ``input`` with its index ``i`` (a delay-differential run's ``x1…``, ``y1…``, ``u1…``)."""
    from riplmi._native import RiplmiError

    if not isinstance(kind, str) or kind not in COLORS and kind not in ("state", "output", "input"):
        raise RiplmiError(f"kind: must be one of {', '.join([*COLORS, 'state', 'output', 'input'])}, got {kind!r}")
    if isinstance(i, bool) or not isinstance(i, int):
        raise RiplmiError(f"i: must be a whole number, got {type(i).__name__}")
    if kind in COLORS:
        return COLORS[kind]
    table = {"state": _PALETTE, "output": _OUTPUTS, "input": _INPUTS}[kind]
    return table[i % len(table)]


def outcome_text(m: dict) -> str:
    """The outcome of a run with its figure: ``converged (rate -0.59 /s)``, ``bounded (ultimate
    bound 0.109)``, ``diverged at t = 11.4 s`` or ``diverged (growing, rate +0.28 /s)``."""
    if not isinstance(m, dict):
        from riplmi._native import RiplmiError

        raise RiplmiError(f"m: must be a run's metrics (a dict), got {type(m).__name__}")
    o = m.get("outcome")
    rate = m.get("envelope_rate")
    rate_txt = "" if rate is None else f"rate {rate:+.3g} /s"
    if o == "diverged":
        if m.get("t_diverged") is not None:
            return f"diverged at t = {m['t_diverged']:.3g} s"
        return f"diverged (growing, {rate_txt})"
    if o == "bounded":
        return f"bounded (ultimate bound {m['ultimate_bound']:.3g})"
    if o == "converged":
        return "converged (at the numerical floor)" if m.get("test") == "floor" else f"converged ({rate_txt})"
    return str(o)
