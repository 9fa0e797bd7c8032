//! The constant-delay class: `ẋ = A x + A_d x(t − h)` for every constant `h` in a window
//! `[h_a, h_b]`, by the Bessel–Legendre functional of order `N` (Seuret and Gouaisbaut,
//! "Hierarchy of LMI conditions for the stability analysis of time-delay systems", Systems &
//! Control Letters 81, 2015), derived in `docs/delay-classes.md`.
//!
//! With `ℓ_k` the Legendre polynomials shifted to `[0, 1]` and
//! `Ω_k = ∫₀¹ ℓ_k(u) x(t − h + u h) du`, the state of the functional is
//! `ξ = (x, x(t − h), Ω_0, …, Ω_{N−1})`, and
//! ```text
//! V = ζᵀ P ζ + ∫_{t−h}^t xᵀ S x + h ∫_{−h}^0 ∫_{t+θ}^t ẋᵀ R ẋ,    ζ = (x, h Ω_0, …, h Ω_{N−1}).
//! ```
//! `h Ω̇_k = Γ_k ξ` with `Γ_k ξ = x − (−1)^k x(t − h) − Σ_{j<k, k−j odd} 2(2j+1) Ω_j`, and the
//! Bessel–Legendre inequality `h ∫ ẋᵀRẋ ≥ Σ_{k=0}^{N} (2k+1) (Γ_kξ)ᵀ R (Γ_kξ)` give
//! `V̇ ≤ ξᵀ Φ(h) ξ`,
//! ```text
//! Φ(h) = He(Z(h)ᵀ P Ż) + E₀ᵀSE₀ − E₁ᵀSE₁ + h² F₀ᵀRF₀ − Σ_{k=0}^{N} (2k+1) Γ_kᵀ R Γ_k,
//! ```
//! `Z(h) = (E₀, h E₂, …, h E_{N+1})`, `Ż = (F₀, Γ_0, …, Γ_{N−1})`, `F₀ = A E₀ + A_d E₁`. `Φ` is
//! affine in `h` but for `h² F₀ᵀRF₀ ⪰ 0`: matrix-convex in `h`, so `Φ(h_a) ≺ 0` and `Φ(h_b) ≺ 0`
//! with the same matrices give `Φ(h) ≺ 0` on the whole window. Positivity: Bessel's inequality
//! on `∫xᵀSx` gives `V ≥ ζᵀ(P + h⁻¹ diag(0, S, 3S, …, (2N−1)S))ζ`, which decreases in `h`: it is
//! checked at `h_b`. The hierarchy is monotone in `N`: a certificate of order `N` is one of
//! order `N + 1` with the new blocks of `P` zero (the extra Bessel term only helps).
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::{check_rel, from_rows, negative_with_room, rows, DelaySystem};
use crate::error::{Error, Result};
use crate::linalg::{min_eig, sym};
use crate::lmi::{Expr, Model, SolverSettings};

/// The largest Bessel–Legendre order accepted (the LMI grows as `(N + 2) n`; beyond a few the
/// figures no longer move in their printed digits).
pub const MAX_ORDER: usize = 8;

/// One window `[lower, upper]` of constant delays and the matrices that certify all of it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConstantCell {
    pub lower: f64,
    pub upper: f64,
    /// `P` of side `(N + 1) n`.
    pub P: Vec<Vec<f64>>,
    pub S: Vec<Vec<f64>>,
    pub R: Vec<Vec<f64>>,
}

/// A certificate of the constant-delay class on `[lower, upper]`: cells that tile it in order,
/// each with matrices of its own (a constant delay is one system; the cell it lies in proves it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConstantCertificate {
    pub order: usize,
    pub lower: f64,
    pub upper: f64,
    pub cells: Vec<ConstantCell>,
    /// The stated relative margin the verification asked for.
    pub relative_margin: f64,
    /// The margin found by [`verify`]: the smallest over every cell's ends of the largest `ρ`
    /// with `Φ(h) ⪯ −ρ diag(P₁₁, …, P₁₁)` (in the coordinates where `P₁₁ = I`).
    pub margin_found: f64,
}

/// The selectors and the derivative rows of the module doc: `(E, Γ, F₀)`, each `n × (N+2)n`.
fn rows_of(sys: &DelaySystem, N: usize) -> (Vec<DMatrix<f64>>, Vec<DMatrix<f64>>, DMatrix<f64>) {
    let n = sys.n();
    let m = (N + 2) * n;
    let E: Vec<DMatrix<f64>> = (0..N + 2)
        .map(|b| {
            let mut M = DMatrix::zeros(n, m);
            M.view_mut((0, b * n), (n, n)).fill_with_identity();
            M
        })
        .collect();
    let Gamma: Vec<DMatrix<f64>> = (0..=N).map(|k| super::legendre_row(&E[0], &E[1], &E[2..], k)).collect();
    let F0 = &sys.A * &E[0] + &sys.Ad * &E[1];
    (E, Gamma, F0)
}

/// `Z(h)` and `Ż` of the module doc, each `(N+1)n × (N+2)n`.
fn z_rows(E: &[DMatrix<f64>], Gamma: &[DMatrix<f64>], F0: &DMatrix<f64>, h: f64, N: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = F0.nrows();
    let m = F0.ncols();
    let mut Z = DMatrix::zeros((N + 1) * n, m);
    let mut Zd = DMatrix::zeros((N + 1) * n, m);
    Z.view_mut((0, 0), (n, m)).copy_from(&E[0]);
    Zd.view_mut((0, 0), (n, m)).copy_from(F0);
    for k in 0..N {
        Z.view_mut(((k + 1) * n, 0), (n, m)).copy_from(&(&E[2 + k] * h));
        Zd.view_mut(((k + 1) * n, 0), (n, m)).copy_from(&Gamma[k]);
    }
    (Z, Zd)
}

/// `Φ(h)` of the module doc for expressions (or constants) `P, S, R`.
fn phi(sys: &DelaySystem, N: usize, h: f64, P: &Expr, S: &Expr, R: &Expr) -> Expr {
    let (E, Gamma, F0) = rows_of(sys, N);
    let (Z, Zd) = z_rows(&E, &Gamma, &F0, h, N);
    let mut M = P.lmul(&Z.transpose()).rmul(&Zd).sym2();
    M = M + S.lmul(&E[0].transpose()).rmul(&E[0]) - S.lmul(&E[1].transpose()).rmul(&E[1]);
    M = M + R.lmul(&F0.transpose()).rmul(&F0) * (h * h);
    for (k, G) in Gamma.iter().enumerate() {
        M = M - R.lmul(&G.transpose()).rmul(G) * ((2 * k + 1) as f64);
    }
    M
}

/// The positivity matrix `P + h⁻¹ diag(0, S, 3S, …, (2N−1)S)` at `h`.
fn positivity(P: &Expr, S: &Expr, N: usize, n: usize, h: f64) -> Expr {
    let m = (N + 1) * n;
    let mut out = P.clone();
    for k in 0..N {
        let mut L = DMatrix::zeros(m, n);
        L.view_mut(((k + 1) * n, 0), (n, n)).fill_with_identity();
        out = out + S.lmul(&L).rmul(&L.transpose()) * ((2 * k + 1) as f64 / h);
    }
    out
}

/// A window `[lower, upper]` of delays: finite, `0 ≤ lower ≤ upper`, `upper > 0`.
pub(crate) fn check_window(lower: f64, upper: f64) -> Result<()> {
    if !(lower.is_finite() && lower >= 0.0) {
        return Err(Error::invalid("lower", "must be finite and >= 0"));
    }
    if !(upper.is_finite() && upper > 0.0 && upper >= lower) {
        return Err(Error::invalid("upper", "must be finite, > 0 and >= lower"));
    }
    Ok(())
}

/// Solve for one cell certifying every constant delay in `[lower, upper]` at order `N`, with the
/// margin [`verify_cell`] finds; `None` when the solver finds none or the found one fails it.
pub fn certify(sys: &DelaySystem, N: usize, lower: f64, upper: f64, rel: f64, solver: SolverSettings) -> Result<Option<(ConstantCell, f64)>> {
    check_window(lower, upper)?;
    check_rel(rel)?;
    if N > MAX_ORDER {
        return Err(Error::invalid("order", format!("must be at most {MAX_ORDER}")));
    }
    crate::limits::check()?;
    let n = sys.n();
    let mut md = Model::new();
    let Pv = md.symmetric("P", (N + 1) * n).expr();
    let Sv = md.symmetric("S", n).expr();
    let Rv = md.symmetric("R", n).expr();
    let mut L = DMatrix::zeros((N + 1) * n, n);
    L.view_mut((0, 0), (n, n)).fill_with_identity();
    let P11 = Pv.lmul(&L.transpose()).rmul(&L);
    // the scale of the homogeneous problem: P₁₁ ⪰ I
    md.pos_def(P11.clone(), 1.0);
    md.pos_def(Sv.clone(), 1e-9);
    md.pos_def(Rv.clone(), 1e-9);
    md.pos_def(positivity(&Pv, &Sv, N, n, upper), 1e-9);
    let D = super::repeated(&P11, n, N + 2);
    let ends: &[f64] = if lower == upper { &[upper] } else { &[lower, upper] };
    for &h in ends {
        // Φ(h) ⪯ −(rel + a hair) D: the hair keeps the verified margin at rel after round-off
        md.neg_def(phi(sys, N, h, &Pv, &Sv, &Rv) + D.clone() * (rel * 1.01 + 1e-9), 0.0);
    }
    let sol = md.solve(solver)?;
    if !sol.status.is_solved() {
        return Ok(None);
    }
    let (P, S, R) = (sym(&sol.eval(&Pv)), sym(&sol.eval(&Sv)), sym(&sol.eval(&Rv)));
    let c = ConstantCell { lower, upper, P: rows(&P), S: rows(&S), R: rows(&R) };
    Ok(verify_cell(sys, N, &c, rel, "cell")?.map(|rho| (c, rho)))
}

/// [`verify_cell`] of every cell, the cells tiling `[lower, upper]` in order. `Some(ρ)` (the
/// smallest) when all hold; an error when the shapes do not fit the system.
pub fn verify(sys: &DelaySystem, c: &ConstantCertificate) -> Result<Option<f64>> {
    verify_tiling(c.order, c.lower, c.upper, c.relative_margin, &c.cells, |cell| (cell.lower, cell.upper),
                  |i, cell| verify_cell(sys, c.order, cell, c.relative_margin, &format!("cells[{i}]")))
}

/// What every constant-class certificate's check shares: its order, window and stated margin,
/// and cells (their `bounds`) tiling `[lower, upper]` in order, each verified by `cell` (its
/// index, the cell). `Some(ρ)` (the smallest) when all hold; `None` at a gap or a failing cell.
pub(crate) fn verify_tiling<C>(order: usize, lower: f64, upper: f64, rel: f64, cells: &[C], bounds: impl Fn(&C) -> (f64, f64),
                               mut cell: impl FnMut(usize, &C) -> Result<Option<f64>>) -> Result<Option<f64>> {
    if order > MAX_ORDER {
        return Err(Error::invalid("certificate.order", format!("must be at most {MAX_ORDER}")));
    }
    check_window(lower, upper)?;
    check_rel(rel)?;
    if cells.is_empty() {
        return Err(Error::invalid("certificate.cells", "has no cell"));
    }
    let mut at = lower;
    let mut rho = f64::INFINITY;
    for (i, c) in cells.iter().enumerate() {
        let (lo, hi) = bounds(c);
        if lo != at {
            return Ok(None);
        }
        at = hi;
        match cell(i, c)? {
            Some(r) => rho = rho.min(r),
            None => return Ok(None),
        }
    }
    Ok((at == upper).then_some(rho))
}

/// Rebuild `Φ` at both ends of a cell from its matrices and check `Φ(h) ⪯ −ρ diag(P₁₁, …)` with
/// `ρ ≥ rel` (by eigenvalues in the coordinates where `P₁₁ = I`), the positivity at the upper
/// end, and `S, R ≻ 0`. `Some(ρ)` when all hold; an error naming `field` when the shapes do not
/// fit the system.
pub fn verify_cell(sys: &DelaySystem, N: usize, c: &ConstantCell, rel: f64, field: &str) -> Result<Option<f64>> {
    let n = sys.n();
    check_window(c.lower, c.upper)?;
    let P = from_rows(&format!("{field}.P"), &c.P, (N + 1) * n, (N + 1) * n)?;
    let S = from_rows(&format!("{field}.S"), &c.S, n, n)?;
    let R = from_rows(&format!("{field}.R"), &c.R, n, n)?;
    let (P, S, R) = (sym(&P), sym(&S), sym(&R));
    let k = Expr::constant;
    if !(min_eig(&S) > 0.0 && min_eig(&R) > 0.0) {
        return Ok(None);
    }
    let pos = positivity(&k(&P), &k(&S), N, n, c.upper).value(&[]);
    if !(min_eig(&sym(&pos)) > 0.0) {
        return Ok(None);
    }
    let P11 = P.view((0, 0), (n, n)).into_owned();
    let Some(ch) = P11.clone().cholesky() else { return Ok(None) };
    let Some(Li) = ch.l().try_inverse() else { return Ok(None) };
    let m = (N + 2) * n;
    let mut T = DMatrix::zeros(m, m);
    for b in 0..N + 2 {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Li);
    }
    let mut rho = f64::INFINITY;
    for h in [c.lower, c.upper] {
        let M = phi(sys, N, h, &k(&P), &k(&S), &k(&R)).value(&[]);
        let Ms = sym(&(&T * &M * T.transpose()));
        if !negative_with_room(&Ms) {
            return Ok(None);
        }
        rho = rho.min(-crate::linalg::max_eig(&Ms));
    }
    Ok((rho >= rel).then_some(rho))
}

/// The exact window of stable constant delays that holds `at` (or, with `at = None`, the first
/// one found scanning `[0, upper]`): `(lo, hi)` with every constant `h` in `(lo, hi)` stable by the
/// spectrum (`lo = 0` when `h = 0` is stable; `hi = upper` when no root crosses before it).
/// Edges bisected on the spectral abscissa to `1e-9 · upper`; `None` when no grid point of
/// `[0, upper]` (400 steps) is stable.
pub fn exact_constant_window(sys: &DelaySystem, upper: f64) -> Result<Option<(f64, f64)>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    let stable = |h: f64| -> Result<bool> {
        crate::limits::check()?;
        Ok(crate::spectrum::try_spectrum(&sys.A, &sys.Ad, h, crate::spectrum::DEFAULT_NODES)?.abscissa < 0.0)
    };
    exact_window_by(upper, stable)
}

/// The scan and bisection of [`exact_constant_window`] for any verdict `stable(h)` (several
/// delayed terms: [`super::multi::exact_window`]).
pub(crate) fn exact_window_by(upper: f64, stable: impl Fn(f64) -> Result<bool>) -> Result<Option<(f64, f64)>> {
    let steps = 400;
    let at = |k: usize| upper * k as f64 / steps as f64;
    let mut first = None;
    for k in 0..=steps {
        if stable(at(k))? {
            first = Some(k);
            break;
        }
    }
    let Some(k0) = first else { return Ok(None) };
    let mut k1 = k0;
    while k1 < steps && stable(at(k1 + 1))? {
        k1 += 1;
    }
    let bisect = |mut good: f64, mut bad: f64| -> Result<f64> {
        while (good - bad).abs() > 1e-9 * upper {
            let mid = 0.5 * (good + bad);
            if stable(mid)? { good = mid } else { bad = mid }
        }
        Ok(good)
    };
    let lo = if k0 == 0 { 0.0 } else { bisect(at(k0), at(k0 - 1))? };
    let hi = if k1 == steps { upper } else { bisect(at(k1), at(k1 + 1))? };
    Ok(Some((lo, hi)))
}

/// The certified window of constant delays at order `N`, searched inside the exact window
/// ([`exact_constant_window`]; no certificate exists past its ends): from an anchor where one
/// delay is certified (0 when `h = 0` is stable, else the middle of the window or a quarter
/// from either end), cells are tiled upwards to the window's top and downwards to its bottom,
/// two a side to start with; a cell that fails is split in two down to `resolution` times the
/// top, and each side ends before the first cell that fails at that width. Returns the exact
/// window and the certificate (`None` when no anchor is certified).
pub fn max_window(sys: &DelaySystem, N: usize, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<(Option<(f64, f64)>, Option<ConstantCertificate>)> {
    if !(resolution.is_finite() && resolution > 0.0 && resolution < 0.5) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and < 0.5 (relative)"));
    }
    check_rel(rel)?;
    let Some((lo, hi)) = exact_constant_window(sys, upper)? else { return Ok((None, None)) };
    let exact = Some((lo, hi));
    let Some((cells, rho)) = tile_window(lo, hi, resolution, |a, b| certify(sys, N, a, b, rel, solver))? else { return Ok((exact, None)) };
    let c = ConstantCertificate { order: N, lower: cells[0].lower, upper: cells.last().unwrap().upper, cells, relative_margin: rel, margin_found: rho };
    Ok((exact, Some(c)))
}

/// The tiling of [`max_window`] inside the exact window `(lo, hi)`, for any `certify(a, b)` of
/// one cell `[a, b]` (returning the cell and its verified margin): the cells in order and the
/// smallest margin, `None` when no anchor is certified.
pub(crate) fn tile_window<C>(lo: f64, hi: f64, resolution: f64, mut certify: impl FnMut(f64, f64) -> Result<Option<(C, f64)>>) -> Result<Option<(Vec<C>, f64)>> {
    let tol = resolution * hi;
    let anchors: Vec<f64> = if lo == 0.0 { vec![0.0] } else { [0.5, 0.25, 0.75].iter().map(|f| lo + f * (hi - lo)).collect() };
    let mut anchor = None;
    for &h in &anchors {
        if certify(h, h.max(tol.min(0.5 * hi)))?.is_some() {
            anchor = Some(h);
            break;
        }
    }
    let Some(h0) = anchor else { return Ok(None) };
    let mut rho = f64::INFINITY;
    // cells [a, b] from h0 towards `to`, in order of their distance from h0
    let mut tile = |to: f64, certify: &mut dyn FnMut(f64, f64) -> Result<Option<(C, f64)>>| -> Result<Vec<C>> {
        let mut out = Vec::new();
        if (to - h0).abs() <= tol {
            return Ok(out);
        }
        let k = 2;
        let edge = |i: usize| if i == k { to } else { h0 + (to - h0) * i as f64 / k as f64 };
        let mut stack: Vec<(f64, f64)> = (0..k).rev().map(|i| (edge(i), edge(i + 1))).collect();
        while let Some((from, far)) = stack.pop() {
            let (a, b) = if from < far { (from, far) } else { (far, from) };
            match certify(a, b)? {
                Some((c, r)) => {
                    rho = rho.min(r);
                    out.push(c);
                }
                None if b - a > tol => {
                    let m = 0.5 * (from + far);
                    stack.push((m, far));
                    stack.push((from, m));
                }
                None => break,
            }
        }
        Ok(out)
    };
    let up = tile(hi, &mut certify)?;
    let mut down = if lo < h0 { tile(lo, &mut certify)? } else { Vec::new() };
    down.reverse();
    let mut cells = down;
    cells.extend(up);
    if cells.is_empty() {
        // the anchor alone (a window of one delay, or of [0, tol])
        let b = h0.max(tol.min(0.5 * hi));
        if let Some((c, r)) = certify(h0, b)? {
            rho = r;
            cells.push(c);
        }
    }
    Ok((!cells.is_empty()).then_some((cells, rho)))
}
