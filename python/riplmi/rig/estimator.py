"""State estimation for the sampled loop: from the encoders' angles to the state the law is given.

The estimators run in Rust (the crate's ``estimator`` module, inside the loop controller); this
module designs them for a scenario:

- ``kalman`` (the default): a steady-state observer with a Kalman-form gain (an observer placed
  by pole, not an optimal filter: its covariance does not bound its error, docs/rig/sensing.md),
  in the current-estimator form, of the
  design system's linear model ``ẋ = A x + A1 x(t − τ) + B u`` sampled with a zero-order hold at
  the control period ``T`` (the delayed state held over the period, ``d = τ/T`` periods back,
  rounded to a whole number of periods, from the filter's own past estimates). Measurement noise: the encoders' quantisation, uniform over one
  count, variance ``q²/12`` with ``q = 2π/counts``, plus the configured sensor noise. Process noise:
  white accelerations of spectral density ``process_noise`` ((rad/s²)²/Hz) on the two rates, the
  unmodelled torques (Coulomb friction, the gear play, the nonlinearity). By default
  (``process_noise = 0``) the density is set by the textbook separation rule: the observer's
  slowest pole ``observer_speed`` times (default 4; the usual range is 2–6, Franklin, Powell and
  Emami-Naeini, *Feedback Control of Dynamic Systems*, on observer pole placement) faster than the
  fastest pole of the nominal closed loop ``A + BF``: fast enough that the law sees the state
  it was designed for, no faster, since every extra hertz of observer bandwidth lets more of the
  quantisation through to ``u``.
- ``filtered``: backward differences of the angles through a first-order low-pass at
  ``bandwidth`` Hz (the filtered derivative ``s/(1 + s/ω_c)``), the common choice on lab rigs.
- ``difference``: the raw backward difference ``(qₖ − qₖ₋₁)/T``: one encoder count over one
  period is a rate step of ``2π/(counts T)`` (1.53 rad/s at 4096 counts and 1 kHz).
- ``ideal``: the true rates (MuJoCo's ``qvel``), for cross-checks; no rig has them.
"""

from __future__ import annotations

import functools
import math

import numpy as np

import riplmi._native as _native
from riplmi._native import RiplmiError
from riplmi._util import cache

__all__ = ["KINDS", "OBSERVER_SPEED", "build", "kalman", "observer_model", "observer_poles"]

KINDS = ("kalman", "filtered", "difference", "ideal")

#: Default ratio of the observer's slowest pole to the nominal closed loop's fastest.
OBSERVER_SPEED = 4.0

#: The measured positions of the RIP's state ``[α, α̇, θ, θ̇]``: α and θ.
POSITIONS = (0, 2)


def _discretise(A: np.ndarray, B: np.ndarray, A1: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Φ = e^{AT}``, ``Γ = ∫₀ᵀ e^{As} ds B`` and ``Γ_d = ∫₀ᵀ e^{As} ds A1`` (inputs held)."""
    from riplmi._util.blas import scipy_linalg

    expm = scipy_linalg().expm
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((2 * n + m, 2 * n + m))
    M[:n, :n], M[:n, n:n + m], M[:n, n + m:] = A, B, A1
    E = expm(M * T)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]


def kalman(A: np.ndarray, B: np.ndarray, A1: np.ndarray, C: np.ndarray, *, period: float, tau: float,
           measurement_var: np.ndarray, process_noise: float, rates: tuple[int, ...]) -> dict[str, object]:
    """The sampled model and the steady-state Kalman gain (current-estimator form).

    ``process_noise`` is the density of white accelerations on the states ``rates``;
    ``measurement_var`` the variance of each measured channel. The gain is that of the model with
    the delayed term folded in at ``τ = 0`` and left out otherwise (there it enters as a known
    input, the filter's own delayed estimate). Returns ``Phi, Gamma, Gd, K, delay`` and ``P``, the
    filter's steady-state error covariance after the update.
    """
    from riplmi._util.blas import scipy_linalg

    la = scipy_linalg()
    expm, solve_discrete_are = la.expm, la.solve_discrete_are
    d = int(round(tau / period))  # the model's delay to the nearest control period
    Phi, Gamma, Gd = _discretise(A, B, A1, period)
    n = A.shape[0]
    Gw = np.zeros((n, len(rates)))
    for j, r in enumerate(rates):
        Gw[r, j] = 1.0
    Qc = process_noise * Gw @ Gw.T
    # Van Loan: Q_d = ∫₀ᵀ e^{As} Q_c e^{Aᵀs} ds
    V = expm(np.block([[-A, Qc], [np.zeros((n, n)), A.T]]) * period)
    Qd = V[n:, n:].T @ V[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    Phi_g = Phi + Gd if d == 0 else Phi
    R = np.diag(np.maximum(np.asarray(measurement_var, dtype=float), 1e-14))
    try:
        P = solve_discrete_are(Phi_g.T, C.T, Qd, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise RiplmiError(f"estimator: no steady-state Kalman gain for this model: {e}") from None
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    # the filter's own error covariance after the update, (I − KC) P: what the model and its noise
    # densities claim of the estimate (compare_covariance checks it against a run)
    P_post = (np.eye(n) - K @ C) @ P
    return {"Phi": Phi, "Gamma": Gamma, "Gd": Gd, "K": K, "delay": d, "P": 0.5 * (P_post + P_post.T)}


def observer_poles(k: dict[str, object], C: np.ndarray, period: float) -> np.ndarray:
    """The continuous-time equivalents ``log(z)/T`` of the observer's error poles (delay-free part)."""
    z = np.linalg.eigvals((np.eye(C.shape[1]) - k["K"] @ C) @ k["Phi"])
    return np.log(z.astype(complex)) / period


def _by_speed(A, B, A1, C, F, *, period, tau, var, speed, rates) -> tuple[dict[str, object], float]:
    """The Kalman design whose slowest observer pole is ``speed`` × the fastest pole of ``A + BF``
    (bisection on the process-noise density, which moves the poles monotonically); computed once
    per process for its inputs."""
    arrs = [np.ascontiguousarray(M, dtype=float) for M in (A, B, A1, C, F, var)]
    key = tuple((M.shape, M.tobytes()) for M in arrs)
    k, q = _by_speed_cached(key, float(period), float(tau), float(speed), tuple(rates))
    return {n: (v.copy() if isinstance(v, np.ndarray) else v) for n, v in k.items()}, q


@functools.lru_cache(maxsize=64)
def _by_speed_cached(key, period, tau, speed, rates):
    A, B, A1, C, F, var = (np.frombuffer(b, dtype=float).reshape(shape) for shape, b in key)
    target = speed * float(np.abs(np.linalg.eigvals(A + B @ F + (A1 if tau == 0 else 0))).max())
    if not target < 0.5 * math.pi / period:
        raise RiplmiError(f"observer_speed: {speed:g} x the closed loop's fastest pole is {target:.4g} rad/s, "
                          f"past what a control period of {period:g} s resolves")

    def design(q: float) -> dict[str, object]:
        return kalman(A, B, A1, C, period=period, tau=tau, measurement_var=var, process_noise=q, rates=rates)

    def fast_enough(q: float) -> bool:
        return bool(np.abs(observer_poles(design(q), C, period)).min() >= target)

    def bisect() -> dict[str, float]:
        lo, hi = -10.0, 8.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if fast_enough(10.0 ** mid):
                hi = mid
            else:
                lo = mid
        return {"q": 10.0 ** hi}

    # the density is kept in the certificate cache (sixty Riccati solves, the same on every run):
    # a stored one is read back only when its observer is still as fast as asked
    inputs = {"A": A, "B": B, "A1": A1, "C": C, "F": F, "var": var, "period": period, "tau": tau, "speed": speed,
              "rates": list(rates), "steps": 60}
    q = float(cache.cached("observer_density", inputs, bisect, verify=lambda v: fast_enough(float(v["q"])))["q"])
    return design(q), q


def observer_model(*, period: float, nstates: int = 4, system: "_native.System | None" = None,
                   gain: np.ndarray | None = None, tau: float = 0.0, counts: tuple[int, int] = (0, 0),
                   noise: float = 0.0, process_noise: float = 0.0,
                   observer_speed: float = OBSERVER_SPEED) -> dict[str, object]:
    """The ``kalman`` estimator's matrices for the RIP's measured angles: ``Phi, Gamma, Gd, K,
    delay`` of :func:`kalman` and the measurement matrix ``C`` (what :func:`build` runs, and what
    the loop analysis certifies)."""
    if system is None:
        raise RiplmiError("estimator: kalman needs the design system's model")
    if not (isinstance(process_noise, (int, float)) and math.isfinite(process_noise) and process_noise >= 0):
        raise RiplmiError(f"process_noise: must be finite and >= 0 (0: from observer_speed), got {process_noise!r}")
    C = np.zeros((len(POSITIONS), nstates))
    for j, i in enumerate(POSITIONS):
        C[j, i] = 1.0
    q = [2 * math.pi / c if c else 0.0 for c in counts]
    var = np.array([qi * qi / 12.0 + noise * noise for qi in q])
    rates = tuple(i + 1 for i in POSITIONS)
    if process_noise > 0:
        k = kalman(system.A, system.B, system.A1, C, period=period, tau=tau, measurement_var=var,
                   process_noise=float(process_noise), rates=rates)
    else:
        if gain is None:
            raise RiplmiError("estimator: the observer_speed rule needs the gain F")
        k, _ = _by_speed(system.A, system.B, system.A1, C, np.asarray(gain, dtype=float), period=period, tau=tau,
                         var=var, speed=float(observer_speed), rates=rates)
    k["C"] = C
    return k


def build(kind: str, **kw) -> "_native.Estimator":
    """The native estimator of ``kind`` for the RIP's measured angles (see the module doc), with
    the pendulum's angle estimated continuously (on ``(−π, π]`` at the start, unwrapped after; the
    law is given it on ``(−π, π]``; docs/rig/model.md, the continuous angle)."""
    return _build(kind, **kw).wrapping([POSITIONS[0]])


def _build(kind: str, *, period: float, nstates: int = 4, ninputs: int = 1, bandwidth: float = 50.0,
          system: "_native.System | None" = None, gain: np.ndarray | None = None, tau: float = 0.0,
          counts: tuple[int, int] = (0, 0), noise: float = 0.0, process_noise: float = 0.0,
          observer_speed: float = OBSERVER_SPEED) -> "_native.Estimator":
    if kind == "ideal":
        return _native.Estimator.state(nstates, ninputs)
    if kind == "difference":
        return _native.Estimator.difference(nstates, ninputs, list(POSITIONS), period)
    if kind == "filtered":
        if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth) and 0 < bandwidth < 0.5 / period):
            raise RiplmiError(f"estimator_bandwidth: must be > 0 and below the Nyquist rate {0.5 / period:g} Hz, got {bandwidth!r}")
        return _native.Estimator.difference(nstates, ninputs, list(POSITIONS), period, cutoff_hz=float(bandwidth))
    if kind == "kalman":
        k = observer_model(period=period, nstates=nstates, system=system, gain=gain, tau=tau, counts=counts,
                           noise=noise, process_noise=process_noise, observer_speed=observer_speed)
        return _native.Estimator.observer(k["Phi"], k["Gamma"], k["Gd"], k["C"], k["K"], k["delay"], period)
    raise RiplmiError(f"estimator: unknown estimator {kind!r} (known: {', '.join(KINDS)})")
