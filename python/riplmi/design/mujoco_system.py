"""The built-in system ``rip-mujoco``: plant (1) read off the MuJoCo pendulum.

- ``A, B``: the MuJoCo linearisation at upright (:func:`riplmi.rig.plant.linearize`; rigid variant,
  no play, Coulomb friction off).
- ``A1``: the delayed coupling of (12), a torque ``c · 1ᵀ x(t − τ)`` on the arm with
  ``c = (A_p B_p − C_p²)/B_p`` (by (9)), which enters the accelerations through ``M⁻¹``:
  rows ``α̇`` and ``θ̇`` of ``A1`` are ``c (M⁻¹)_{αθ} 1ᵀ`` and ``c (M⁻¹)_{θθ} 1ᵀ`` (``M`` the mass
  matrix at upright, read from MuJoCo).
- ``φ = G ψ`` with ``G = [e2 e4]``: the residual of MuJoCo's own accelerations against ``A x``,
  bounded by ``L = ℓ I`` in the sector form on the box ``|α|, |α̇|, |θ̇| ≤ r`` (``θ`` free: it
  enters only linearly), ``r`` found by bisection over sampled states (with a 5% margin).
- The Coulomb friction ``G_p`` is a bounded disturbance, ``‖w‖ ≤ G_p ‖M⁻¹ e_θ‖`` (at upright).

:func:`rig_system` is the same construction for a rig file (:mod:`riplmi.rig.rigfile`): the
system ``rig:NAME`` (or ``rig:FILE``) from that rig's MuJoCo linearisation, its region and ``ℓ``
found against its own dynamics, its Coulomb friction the disturbance; ``A1`` the paper's coupling
only when the rig file has ``delayed_coupling = true`` (else 0, and ``τ = 0``).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

import riplmi._native as _native
from riplmi.rig import plant
from riplmi._native import System

__all__ = ["rip_mujoco", "rig_system", "lipschitz_check", "lipschitz_on", "sector_on", "sector_ratio", "with_region", "residual", "torque_channel", "RIG_PREFIX"]

#: The name of a rig's system: ``rig:`` and the rig's preset name or file path.
RIG_PREFIX = "rig:"

#: The rigs of the systems made in this process, by digest (the cached models are keyed by it).
_RIGS: dict[str, Any] = {}


def _key(rig: Any) -> str | None:
    if rig is None:
        return None
    from riplmi.rig import rigfile

    r = rigfile.load_rig(rig)
    _RIGS[r.digest] = r
    return r.digest


def _rig_of(sys: System) -> Any:
    """The rig of a ``rig:`` system (by its name), None for ``rip-mujoco``."""
    return sys.name[len(RIG_PREFIX):] if sys.name.startswith(RIG_PREFIX) else None

REGION_SAMPLES = 4000
#: The bisection asks ``‖ψ‖ ≤ REGION_MARGIN · ℓ ‖x‖`` on its samples: a sampled maximum
#: underestimates the supremum, and without the margin a denser check (``lipschitz_check``, 5× the
#: samples) found ratios up to 1.024 on the region's edge.
REGION_MARGIN = 0.95


@functools.lru_cache(maxsize=8)
def _model(key: str | None = None):
    if key is None:
        m, d = plant.load_rip(**plant.RipVariant.ideal().__dict__)
    else:
        m, d = _RIGS[key].load(ideal=True)
    A, B = plant.linearize(m, d)
    M = np.zeros((m.nv, m.nv))
    import mujoco

    plant.set_state(m, d, np.zeros(4))
    mujoco.mj_fullM(m, d, M)
    return m, d, A, B, M


def torque_channel(on: str = "arm", rig: Any = None) -> np.ndarray:
    """The state derivative per unit torque (N m) at upright on the arm (``on="arm"``, the
    direction of the arm's Coulomb friction) or on the pendulum's axis (``"pendulum"``): ``M⁻¹ e``
    in the rows ``α̇`` and ``θ̇`` (a 4 × 1 column); of a rig's model with ``rig``."""
    m, _, _, _, M = _model(_key(rig))
    mo, _, a = plant._dofs(m)
    if on not in ("arm", "pendulum"):
        raise ValueError(f"on: 'arm' or 'pendulum', got {on!r}")
    j = mo if on == "arm" else a
    Mi = np.linalg.inv(M)
    col = np.zeros((4, 1))
    col[1, 0], col[3, 0] = Mi[a, j], Mi[mo, j]
    return col


def residual(X: np.ndarray, rig: Any = None) -> np.ndarray:
    """``ψ(x)`` for the rows of ``X`` (shape ``(N, 4)``): MuJoCo's ``[α̈, θ̈]`` minus rows 2 and 4
    of ``A x`` (no input, no friction, no play); of a rig's model with ``rig``."""
    return _residual(X, _key(rig))


def _residual(X: np.ndarray, key: str | None) -> np.ndarray:
    import mujoco

    m, d, A, _, _ = _model(key)
    _, _, a = plant._dofs(m)
    mo = plant._dofs(m)[0]
    out = np.empty((len(X), 2))
    for k, x in enumerate(X):
        plant.set_state(m, d, x)
        mujoco.mj_forward(m, d)
        lin = A @ x
        out[k] = (d.qacc[a] - lin[1], d.qacc[mo] - lin[3])
    return out


def _samples(h: np.ndarray, samples: int) -> np.ndarray:
    rng = np.random.default_rng(0x5EED)
    corners = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    corners = corners[np.any(corners != 0, axis=1)] * h
    n_rest = max(0, samples - len(corners))
    uni = (2 * rng.random((n_rest // 2, 4)) - 1) * h
    small = (2 * rng.random((n_rest - n_rest // 2, 4)) - 1) * h * 10 ** (-8 * rng.random((n_rest - n_rest // 2, 1)))
    return np.vstack([corners, uni, small])


def lipschitz_check(sys: System, *, half_widths: Any = None, samples: int = 20000) -> dict[str, Any]:
    """The sector check ``‖ψ(x)‖ ≤ ‖L x‖`` of ``rip-mujoco`` (or of a ``rig:`` system, by its
    rig's model) on a box, by MuJoCo's dynamics."""
    region = list(sys.region) if half_widths is None else [float(v) for v in half_widths]
    h = np.array([r if math.isfinite(r) else 1.0 for r in region])
    X = _samples(h, samples)
    psi = residual(X, _rig_of(sys))
    den = np.linalg.norm(X @ sys.L.T, axis=1)
    num = np.linalg.norm(psi, axis=1)
    ratio = np.where(num == 0, 0.0, num / np.where(den == 0, np.inf, den))
    k = int(np.argmax(ratio))
    j = (np.arange(len(X)) * 7919) % len(X)
    dn = np.linalg.norm(psi - psi[j], axis=1)
    dd = np.linalg.norm((X - X[j]) @ sys.L.T, axis=1)
    incr = np.where(dn == 0, 0.0, dn / np.where(dd == 0, np.inf, dd))
    return {"checked": True, "holds": bool(ratio.max() <= 1.0), "sector_ratio": float(ratio.max()),
            "sector_worst_x": X[k].tolist(), "incremental_ratio": float(incr.max()), "region": region,
            "samples": int(len(X))}


def lipschitz_on(half_widths: Any, rig: Any = None, *, samples: int = REGION_SAMPLES) -> float:
    """The smallest ``ℓ`` with ``‖ψ(x)‖ ≤ REGION_MARGIN · ℓ ‖x‖`` on the samples of the box
    ``|xᵢ| ≤ rᵢ`` (every half-width finite, ``θ`` included: ``ψ`` depends on it through the
    arm's stiffness), by the rig's (or ``rip-mujoco``'s) MuJoCo dynamics: the sampled maximum
    ratio, widened by the same margin as the regions of :func:`rip_mujoco`."""
    h = _box(half_widths)
    X = _samples(h, samples)
    return _ratio(_residual(X, _key(rig)), X, np.ones(4)) / REGION_MARGIN


#: The least eigenvalue of a sector ``L`` (:func:`sector_on`), relative to the isotropic ``ℓ`` of
#: the same samples: no direction is left out of the bound (``ψ`` is tiny but not 0 where ``α``
#: vanishes, through the arm's stiffness), and a denser check does not find a sample it misses.
SECTOR_FLOOR = 1e-3


def _box(half_widths: Any) -> np.ndarray:
    h = np.array([float(r) for r in half_widths])
    if h.shape != (4,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise ValueError(f"half_widths: must be 4 finite numbers > 0, got {list(half_widths)}")
    return h


#: How far below the diagonal sector of the same samples the matrix sector may go, in any
#: direction (:func:`sector_on`: ``M ⪰ SECTOR_ANCHOR · diag(m)``). With only the floor, the
#: programme lays a near-null direction of ``M`` where ``ψ`` is small on every sample but not
#: between them: on ``balance``'s box that sector failed a check on 50000 samples by a factor 1.9.
#: At one half it holds on 200000 samples as well as the diagonal one does (``docs/loop-analysis.md``).
SECTOR_ANCHOR = 0.5


def sector_on(half_widths: Any, rig: Any = None, *, samples: int = REGION_SAMPLES) -> np.ndarray:
    """The sector ``L`` (4 × 4, symmetric, positive definite) with ``‖ψ(x)‖ ≤ REGION_MARGIN ‖L x‖``
    on the samples of the box ``|xᵢ| ≤ rᵢ`` (the samples of :func:`lipschitz_on`), by the rig's (or
    ``rip-mujoco``'s) MuJoCo dynamics, in two programmes solved by Clarabel. First the diagonal
    sector ``m = d²``: the linear programme that minimises ``Σ mᵢ rᵢ²`` (the bound at the box's
    half-widths, one axis at a time) subject to ``Σ mᵢ xᵢ² ≥ ‖ψ‖²/REGION_MARGIN²`` at every sample
    and ``dᵢ ≥`` :data:`SECTOR_FLOOR` ``· ℓ`` (``_native.diagonal_sector``). Then ``L = M^{1/2}``
    for the semidefinite programme in ``M = LᵀL`` with the same objective ``tr(M R²)`` and
    samples, and ``M ⪰`` :data:`SECTOR_ANCHOR` ``· diag(m)`` (``_native.matrix_sector``): the
    off-diagonal entries follow a residual that grows with products of coordinates (on the pendulum
    ``ψ`` is ``α`` times the rates, plus ``α²``: the weight goes to ``α`` and to ``α θ̇``), and
    the anchor keeps the bound from vanishing in a direction the samples do not see. ``ℓ I`` is a
    point of the first programme, ``diag(m)`` of the second."""
    h = _box(half_widths)
    X = _samples(h, samples)
    psi = _residual(X, _key(rig))
    ell = _ratio(psi, X, np.ones(4)) / REGION_MARGIN  # the isotropic bound of these samples
    if ell == 0.0:
        return np.zeros((4, 4))
    psi2 = np.sum(psi ** 2, axis=1) / REGION_MARGIN ** 2
    floor = (SECTOR_FLOOR * ell) ** 2
    m = _native.diagonal_sector(X ** 2, psi2.tolist(), (h ** 2).tolist(), floor)
    m = np.maximum(np.asarray(m), floor) if m is not None else np.full(4, ell ** 2)
    M = _native.matrix_sector(X, psi2.tolist(), (h ** 2).tolist(), np.diag(SECTOR_ANCHOR * m))
    if M is None:
        L = np.diag(np.sqrt(m))
    else:
        w, V = np.linalg.eigh(np.asarray(M))
        L = (V * np.sqrt(np.maximum(w, SECTOR_ANCHOR * np.min(m)))) @ V.T
        L = 0.5 * (L + L.T)
    # the programmes' solution holds to their tolerance: scaled to hold on every sample exactly
    return L * max(1.0, _ratio(psi, X, L) / REGION_MARGIN)


def _ratio(psi: np.ndarray, X: np.ndarray, L: np.ndarray) -> float:
    """``max ‖ψ‖ / ‖L x‖`` over the samples: ``L`` a matrix, or a vector ``d`` for ``diag(d)``."""
    num = np.linalg.norm(psi, axis=1)
    den = np.linalg.norm(X @ L.T if L.ndim == 2 else X * L, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.max(np.where(num == 0, 0.0, num / den)))


def sector_ratio(d: Any, half_widths: Any, rig: Any = None, *, samples: int = REGION_SAMPLES) -> float:
    """``max ‖ψ(x)‖ / ‖L x‖`` on the samples of the box (of :func:`lipschitz_on`), ``L`` a 4 × 4
    sector (of :func:`sector_on`) or four numbers ``d`` for ``diag(d)``: the sector holds there
    with the margin when this is at most ``REGION_MARGIN``."""
    h = _box(half_widths)
    X = _samples(h, samples)
    L = np.asarray(d, dtype=float)
    return _ratio(_residual(X, _key(rig)), X, L if L.ndim == 2 else L.reshape(-1))


def with_region(sys: System, lipschitz: Any, half_widths: Any) -> System:
    """``sys`` (``rip-mujoco`` or a ``rig:`` system) with ``L = ℓ I`` (``lipschitz`` a number, of
    :func:`lipschitz_on`), ``L = diag(d)`` (four numbers) or ``L`` itself (4 × 4, of
    :func:`sector_on`) on the box ``half_widths`` instead of its own: the system of an envelope
    certificate (:mod:`riplmi.design.envelope`)."""
    box = [float(r) for r in half_widths]
    a = np.asarray(lipschitz, dtype=float)
    if a.ndim == 2:
        L = a
        form = "L = [" + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in a) + "]"
    else:
        d = a.reshape(-1)
        L = float(d[0]) * np.eye(4) if d.size == 1 else np.diag(d)
        form = f"L = {float(d[0]):.4g} I" if d.size == 1 else "L = diag(" + ", ".join(f"{v:.4g}" for v in d) + ")"
    notes = [n for n in sys.notes if not n.startswith("L = ")]
    notes.insert(1, f"{form} bounds psi (MuJoCo's accelerations minus A x) on the box |x_i| <= "
                 f"{', '.join(f'{r:.4g}' for r in box)} (alpha, alpha_dot, theta, theta_dot), over its "
                 f"samples (with a {1 - REGION_MARGIN:.0%} margin)")
    return System.from_matrices(A=sys.A, A1=sys.A1, B=sys.B, C=sys.C, L=L, G=sys.G,
                                tau=sys.tau, disturbance_bound=sys.disturbance_bound, name=sys.name, notes=notes,
                                region=box)


def _region_holds(ell: float, r: float, key: str | None = None) -> bool:
    X = _samples(np.array([r, r, 1.0, r]), REGION_SAMPLES)
    psi = _residual(X, key)
    return bool(np.all(np.linalg.norm(psi, axis=1) <= REGION_MARGIN * ell * np.linalg.norm(X, axis=1)))


#: The largest half-width of a region: ``π/2``, so that every region lies where the delayed
#: coupling's folded angle is the angle itself (``docs/rig/model.md``, the continuous angle) and
#: the linear delayed term of the design model is the rig's, exactly.
REGION_CAP = math.pi / 2


@functools.lru_cache(maxsize=16)
def _region(ell: float, key: str | None = None) -> float:
    lo, hi = 0.0, REGION_CAP
    if _region_holds(ell, hi, key):
        return hi
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _region_holds(ell, mid, key) else (lo, mid)
    return lo


def rip_mujoco(*, lipschitz: float = 1.0, tau: float | None = None) -> System:
    """The ``rip-mujoco`` system (see the module doc); ``L = ℓ I`` with ``ℓ = lipschitz``."""
    if not (isinstance(lipschitz, (int, float)) and math.isfinite(lipschitz) and lipschitz > 0):
        raise _native.RiplmiError(f"lipschitz: must be finite and > 0, got {lipschitz}")
    m, _, A, B, M = _model()
    mo, _, a = plant._dofs(m)
    Mi = np.linalg.inv(M)
    c = plant.coupling_gain(m)
    A1 = np.zeros((4, 4))
    A1[1, :] = c * Mi[a, mo]
    A1[3, :] = c * Mi[mo, mo]
    G = np.zeros((4, 2))
    G[1, 0] = G[3, 1] = 1.0
    r = _region(float(lipschitz))
    w = plant.PARAMS["G_p"] * float(np.hypot(Mi[a, mo], Mi[mo, mo]))
    notes = [
        "A, B: MuJoCo linearisation at upright (rigid, no friction); A1: the delayed coupling of (12), "
        f"a torque c 1^T x(t - tau) on the arm, c = (A_p B_p - C_p^2)/B_p = {c:.4f}, through M^-1",
        f"L = {lipschitz:g} I bounds psi (MuJoCo's accelerations minus A x) on |alpha|, |alpha_dot|, "
        f"|theta_dot| <= {r:.4f} (theta free), by bisection over {REGION_SAMPLES} samples per box "
        f"(with a {1 - REGION_MARGIN:.0%} margin)",
        f"Coulomb friction G_p = {plant.PARAMS['G_p']} is a bounded disturbance, |w| <= {w:.4f} (at upright)",
    ]
    c2 = lambda M: np.ascontiguousarray(M, dtype=float)  # noqa: E731
    return System.from_matrices(
        A=c2(A), A1=c2(A1), B=c2(B), C=c2([[1.0, 0, 0, 0]]), L=c2(lipschitz * np.eye(4)), G=c2(G),
        tau=2.0 if tau is None else float(tau), disturbance_bound=w, name="rip-mujoco", notes=notes,
        region=[r, r, math.inf, r],
    )


def rig_system(rig: Any, *, lipschitz: float = 1.0, tau: float | None = None) -> System:
    """The design system of a rig (a :class:`~riplmi.rig.rigfile.Rig`, a preset's name or a rig
    file's path), made as :func:`rip_mujoco` is from the rig's own MuJoCo model: ``A, B`` its
    linearisation at upright (ideal variant), ``L = ℓ I`` on the region found against its
    residual, its Coulomb friction the bounded disturbance; ``A1`` the paper's delayed coupling
    only for a rig file with ``delayed_coupling = true`` (else 0, ``τ = 0`` by default)."""
    from riplmi.rig import rigfile

    if not (isinstance(lipschitz, (int, float)) and math.isfinite(lipschitz) and lipschitz > 0):
        raise _native.RiplmiError(f"lipschitz: must be finite and > 0, got {lipschitz}")
    r = rigfile.load_rig(rig)
    key = _key(r)
    m, _, A, B, M = _model(key)
    mo, _, a = plant._dofs(m)
    Mi = np.linalg.inv(M)
    A1 = np.zeros((4, 4))
    notes = [f"rig {r.name} ({r.origin}): A, B the MuJoCo linearisation of its model at upright (rigid, no friction)"]
    if r.delayed_coupling:
        c = plant.coupling_gain(m)
        A1[1, :] = c * Mi[a, mo]
        A1[3, :] = c * Mi[mo, mo]
        notes.append(f"A1: the paper's delayed coupling c 1^T x(t - tau) on the arm, c = {c:.4g}, through M^-1")
    else:
        notes.append("A1 = 0: the rig file has no delayed coupling (the paper's is a term of its model)")
    G = np.zeros((4, 2))
    G[1, 0] = G[3, 1] = 1.0
    ell = float(lipschitz)
    reg = _region(ell, key)
    coulomb = float(r.file["arm"]["coulomb_nm"] + r.file["arm"]["stiction_nm"])
    w = coulomb * float(np.hypot(Mi[a, mo], Mi[mo, mo]))
    notes += [
        f"L = {ell:g} I bounds psi (MuJoCo's accelerations minus A x) on |alpha|, |alpha_dot|, |theta_dot| <= "
        f"{reg:.4f} (theta free), by bisection over {REGION_SAMPLES} samples per box (with a {1 - REGION_MARGIN:.0%} margin)",
        f"Coulomb friction {coulomb:g} N m is a bounded disturbance, |w| <= {w:.4g} (at upright)",
    ]
    c2 = lambda X: np.ascontiguousarray(X, dtype=float)  # noqa: E731
    return System.from_matrices(
        A=c2(A), A1=c2(A1), B=c2(B), C=c2([[1.0, 0, 0, 0]]), L=c2(ell * np.eye(4)), G=c2(G),
        tau=(r.tau if tau is None else float(tau)), disturbance_bound=w, name=f"{RIG_PREFIX}{r.origin}", notes=notes,
        region=[reg, reg, math.inf, reg],
    )
