"""Type stubs of the compiled module (the Rust core, through PyO3)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

class RiplmiError(ValueError): ...

class System:
    @staticmethod
    def builtin(name: str, *, uncertainty_scale: float = 1.0, lipschitz: float = 1.0, tau: float | None = None) -> System: ...
    @staticmethod
    def from_toml(text: str, path: str = "<string>") -> System: ...
    @staticmethod
    def from_matrices(*, A: npt.NDArray[np.float64], A1: npt.NDArray[np.float64], B: npt.NDArray[np.float64],
                      C: npt.NDArray[np.float64], L: npt.NDArray[np.float64], tau: float,
                      G: npt.NDArray[np.float64] | None = None, f0: npt.NDArray[np.float64] | None = None,
                      DA: npt.NDArray[np.float64] | None = None, EA: npt.NDArray[np.float64] | None = None,
                      DB: npt.NDArray[np.float64] | None = None, EB: npt.NDArray[np.float64] | None = None,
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
    def __init__(self, F: npt.NDArray[np.float64], feedforward: npt.NDArray[np.float64], *, saturation: float | None = None,
                 measurement_delay_steps: int = 0, actuation_delay_steps: int = 0, nsim: int = 1) -> None: ...
    nstates: int
    ninputs: int
    nsim: int
    F: npt.NDArray[np.float64]
    feedforward: npt.NDArray[np.float64]
    def reset(self) -> None: ...
    def step_into(self, x: npt.NDArray[np.float64], out: npt.NDArray[np.float64], i: int = 0,
                  seen: npt.NDArray[np.float64] | None = None) -> None: ...
    def step(self, x: list[float], i: int = 0) -> npt.NDArray[np.float64]: ...
    def step_batch(self, x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...

def synthesize(system: System, method: str = "di", *, margin: float | None = None,
               relative_margin: float | None = None, loop_delay: float | None = None, moderate_gain: bool = True,
               gamma_grid: list[float] | None = None, dd_deltas: list[float] | None = None,
               max_iter: int | None = None, tol: float | None = None) -> Synthesis: ...
def max_loop_delay(system: System, *, upper: float = 0.2, resolution: float = 1e-4, margin: float | None = None,
                   relative_margin: float | None = None, moderate_gain: bool = True,
                   dd_deltas: list[float] | None = None, max_iter: int | None = None,
                   tol: float | None = None) -> tuple[Synthesis, str]: ...
def loop_abscissa(system: System, F: npt.NDArray[np.float64], h: float) -> float: ...
def spectral_abscissa(A0: npt.NDArray[np.float64], A1: npt.NDArray[np.float64], tau: float, *,
                      nodes: int = 24) -> tuple[float, list[tuple[float, float]]]: ...
def spectral_abscissa_multi(A0: npt.NDArray[np.float64], delayed: list[tuple[npt.NDArray[np.float64], float]], *,
                            nodes: int = 24) -> tuple[float, list[tuple[float, float]]]: ...
def closed_loop_abscissa(system: System, F: npt.NDArray[np.float64]) -> float: ...
def simulate(system: System, F: npt.NDArray[np.float64], feedforward: npt.NDArray[np.float64], x0: list[float], *,
             dt: float, t_end: float, history: npt.NDArray[np.float64] | None = None, uncertainty: bool = True,
             omega_a: float = 3.0, omega_b: float = 2.0, sgn_smoothing: float | None = None,
             divergence_bound: float = 1e6, record_every: int = 1, saturation: float | None = None,
             P: Any = None, P1: Any = None, R: Any = None, tol: float = 0.01) -> tuple[Any, Any, Any, Any, Any, str]: ...
def printed(system: str) -> list[tuple[str, npt.NDArray[np.float64]]] | None: ...
def builtin_systems() -> list[str]: ...
