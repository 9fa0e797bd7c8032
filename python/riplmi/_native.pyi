"""Type stubs of the compiled module (the Rust core, through PyO3).

Every function and class here raises :class:`RiplmiError` (a one-line message starting with the
argument's name) for an argument of the wrong type or shape, never a TypeError. Matrices and
vectors may be float64 arrays or anything NumPy makes a real array of (lists of lists, int arrays);
an optional argument given as None takes its default.
"""

from typing import Any

import numpy as np
import numpy.typing as npt

_M = npt.ArrayLike  # a matrix (2-D) or vector (1-D) of real numbers

__version__: str
#: The highest Bessel–Legendre order of the fast-varying and rate-bounded delay classes.
MAX_LEGENDRE_ORDER: int

class RiplmiError(ValueError): ...

class System:
    @staticmethod
    def builtin(name: str, *, uncertainty_scale: float = 1.0, lipschitz: float = 1.0, tau: float | None = None) -> System: ...
    @staticmethod
    def from_toml(text: str, path: str = "<string>") -> System: ...
    @staticmethod
    def from_matrices(*, A: _M, A1: _M, B: _M,
                      C: _M, L: _M, tau: float,
                      G: _M | None = None, f0: _M | None = None,
                      DA: _M | None = None, EA: _M | None = None,
                      DB: _M | None = None, EB: _M | None = None,
                      disturbance_bound: float = 0.0, name: str = "custom", notes: list[str] | None = None,
                      region: list[float] | None = None) -> System: ...
    name: str
    A: npt.NDArray[np.float64]
    A1: npt.NDArray[np.float64]
    B: npt.NDArray[np.float64]
    C: npt.NDArray[np.float64]
    L: npt.NDArray[np.float64]
    G: npt.NDArray[np.float64]
    f0: npt.NDArray[np.float64]
    DA: npt.NDArray[np.float64]
    EA: npt.NDArray[np.float64]
    DB: npt.NDArray[np.float64]
    EB: npt.NDArray[np.float64]
    tau: float
    nstates: int
    ninputs: int
    disturbance_bound: float
    region: list[float] | None
    notes: list[str]
    def f(self, x: list[float]) -> npt.NDArray[np.float64] | None: ...
    def jacobian_at_zero(self) -> npt.NDArray[np.float64]: ...
    def b_inverse(self) -> npt.NDArray[np.float64]: ...
    def to_toml(self) -> str: ...
    def lipschitz_check(self, half_widths: list[float] | None = None, samples: int = 20000) -> str: ...

class Synthesis:
    F: npt.NDArray[np.float64] | None
    P: npt.NDArray[np.float64] | None
    P1: npt.NDArray[np.float64] | None
    H: npt.NDArray[np.float64] | None
    R: npt.NDArray[np.float64] | None
    feedforward: npt.NDArray[np.float64]
    status: str
    method: str
    reason: str
    claim: str
    claim_reason: str
    solve_time_s: float
    iterations: int
    solves: list[str]
    def to_json(self) -> str: ...

class Controller:
    def __init__(self, F: _M, feedforward: _M, *, saturation: float | None = None,
                 measurement_delay_steps: int = 0, actuation_delay_steps: int = 0, nsim: int = 1,
                 estimator: Estimator | None = None,
                 catch: tuple[_M, float, float, list[float], Estimator] | None = None) -> None: ...
    noutputs: int
    nstates: int
    ninputs: int
    nsim: int
    F: npt.NDArray[np.float64]
    feedforward: npt.NDArray[np.float64]
    def reset(self) -> None: ...
    def step_into(self, x: _M, out: npt.NDArray[np.float64], i: int = 0,
                  seen: npt.NDArray[np.float64] | None = None) -> None: ...
    def step(self, x: list[float], i: int = 0) -> npt.NDArray[np.float64]: ...
    def step_batch(self, x: _M) -> npt.NDArray[np.float64]: ...
    def mode(self, i: int = 0) -> int: ...

class Estimator:
    @staticmethod
    def state(n: int, ninputs: int) -> Estimator: ...
    @staticmethod
    def difference(n: int, ninputs: int, positions: list[int], period: float,
                   cutoff_hz: float | None = None) -> Estimator: ...
    @staticmethod
    def observer(Phi: _M, Gamma: _M, Gd: _M, C: _M, K: _M, delay: int, period: float) -> Estimator: ...
    noutputs: int
    nstates: int
    def wrapping(self, wrap: list[int]) -> Estimator: ...

class Rollout:
    def __init__(self, model: Any, data: Any, controller: Controller, *, libmujoco: str, version: int, steps: int,
                 dt: float, every: int, latency: int, tau_steps: int, coupling: float, motor: int,
                 play: int | None = None, pendulum: int, counts: tuple[int, int], arm_encoder_on_arm: bool,
                 rates: bool, stiction: tuple[float, float, float] | None = None, jitter: _M | None = None,
                 noise: _M | None = None, fall_angle: float, poses: tuple[int, int, int] | None = None,
                 x0: list[float], disturbance: tuple[float, float, bool, float] | None = None) -> None: ...
    done: bool
    stop: tuple[str, float, list[int]] | None
    def advance(self, max_samples: int) -> bool: ...
    def __len__(self) -> int: ...
    def record(self, start: int = 0) -> dict[str, npt.NDArray[Any]]: ...
    def poses(self) -> dict[str, npt.NDArray[np.float64]]: ...

def run_rollouts(rollouts: list[Rollout], threads: int = 1) -> None: ...
def control_quality(time: _M, u: _M, *, transient: float, u_max: float | None = None, window: float = 0.05) -> str: ...
def parse_gain(text: str, path: str = "<string>", json: bool = False) -> npt.NDArray[np.float64]: ...
def limit(name: str) -> int: ...

def synthesize(system: System, method: str = "di", *, margin: float | None = None,
               relative_margin: float | None = None, loop_delay: float | None = None, moderate_gain: bool = True,
               gamma_grid: list[float] | None = None, dd_deltas: list[float] | None = None,
               max_iter: int | None = None, tol: float | None = None, period: float | None = None,
               jitter: float | None = None) -> Synthesis: ...
def max_loop_delay(system: System, *, upper: float = 0.2, resolution: float = 1e-4, margin: float | None = None,
                   relative_margin: float | None = None, moderate_gain: bool = True,
                   dd_deltas: list[float] | None = None, max_iter: int | None = None,
                   tol: float | None = None, period: float | None = None,
                   jitter: float | None = None) -> tuple[Synthesis, str]: ...
def loop_abscissa(system: System, F: _M, h: float) -> float: ...
def cancel(on: bool) -> None: ...
def loop_margin(system: System, F: _M, *, jitter: tuple[list[int], float] | None = None,
                filtered: tuple[list[int], float, float, float, float, float] | None = None,
                observer: tuple[_M, _M, _M, _M, _M, int, float, float, float, float, float] | None = None,
                upper: float | None = None, resolution: float | None = None,
                relative_margin: float | None = None, certificate: bool | None = None,
                order: int | None = None, delay_class: str | None = None, period: float | None = None) -> str: ...
def loop_certified(system: System, F: _M, *, jitter: tuple[list[int], float] | None = None,
                   filtered: tuple[list[int], float, float, float, float, float] | None = None,
                   observer: tuple[_M, _M, _M, _M, _M, int, float, float, float, float, float] | None = None,
                   h: float | None = None, relative_margin: float | None = None,
                   certificate: bool | None = None, order: int | None = None,
                   delay_class: str | None = None, period: float | None = None) -> str: ...
def loop_envelope(system: System, F: _M, h: float, initial: list[float], region: list[float], *,
                  jitter: tuple[list[int], float] | None = None,
                  filtered: tuple[list[int], float, float, float, float, float] | None = None,
                  observer: tuple[_M, _M, _M, _M, _M, int, float, float, float, float, float] | None = None,
                  relative_margin: float | None = None, certificate: bool | None = None,
                  order: int | None = None, delay_class: str | None = None, period: float | None = None) -> str: ...
def loop_verify(system: System, F: _M, *, jitter: tuple[list[int], float] | None = None,
                filtered: tuple[list[int], float, float, float, float, float] | None = None,
                observer: tuple[_M, _M, _M, _M, _M, int, float, float, float, float, float] | None = None,
                h: float | None = None, relative_margin: float | None = None,
                certificate: str | dict[str, Any], initial: list[float] | None = None,
                delay_class: str | None = None, period: float | None = None) -> str: ...
def loop_ultimate_bound(system: System, F: _M, h: float, disturbances: list[tuple[_M, float]], *,
                        jitter: tuple[list[int], float] | None = None, index: int | None = None, alphas: list[float] | None = None, region: list[float] | None = None,
                        relative_margin: float | None = None) -> str: ...
def spectral_abscissa(A0: _M, A1: _M, tau: float, *,
                      nodes: int = 24) -> tuple[float, list[tuple[float, float]]]: ...
def spectral_abscissa_multi(A0: _M, delayed: list[tuple[_M, float]], *,
                            nodes: int = 24) -> tuple[float, list[tuple[float, float]]]: ...
def closed_loop_abscissa(system: System, F: _M) -> float: ...
def expm(M: _M) -> list[list[float]]: ...
def diagonal_sector(x2: _M, psi2: list[float], weights: list[float], floor: float) -> list[float] | None: ...
def matrix_sector(x: _M, psi2: list[float], weights: list[float], lower: _M) -> list[list[float]] | None: ...
def simulate(system: System, F: _M, feedforward: _M, x0: list[float], *,
             dt: float, t_end: float, history: _M | None = None, uncertainty: bool = True,
             omega_a: float = 3.0, omega_b: float = 2.0, sgn_smoothing: float | None = None,
             divergence_bound: float = 1e6, record_every: int = 1, saturation: float | None = None,
             P: _M | None = None, P1: _M | None = None, R: _M | None = None) -> tuple[Any, Any, Any, Any, Any, str]: ...
def printed(system: str) -> list[tuple[str, npt.NDArray[np.float64]]] | None: ...
def builtin_systems() -> list[str]: ...
