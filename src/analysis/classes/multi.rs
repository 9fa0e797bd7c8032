//! Several delayed terms: `ẋ = A x + Σᵢ A_i x(t − h_i(t))`, derived in `docs/delay-classes.md`.
//!
//! Each term's delay is either a **ratio** `r_i > 0` of one common scale `h` (`h_i = r_i h`: the
//! margin is the largest `h`, the multi-delay benchmarks' "delays in a fixed ratio") or a
//! **fixed** delay `d_i > 0` (seconds; the scaled terms are then searched with it held). For the
//! fast-varying class each delay varies however fast in `[r_i h̲, r_i h̄]` (a fixed one in
//! `[0, d_i]`): the loop analysis with one [`crate::analysis::Delayed`] term per delay.
//!
//! The constant class (every scaled delay constant, ratios only) extends the Bessel–Legendre
//! functional of [`super::constant`] to the segments between the sorted delays
//! `0 = d_0 < d_1 < … < d_m`, `d_k = r_k h` (terms of equal ratio merged), segment `k` of length
//! `δ_k = ρ_k h`, `ρ_k = r_k − r_{k−1}`. With `x_k = x(t − d_k)` and the moments
//! `Ω_{k,j} = ∫₀¹ ℓ_j(u) x(t − d_k + u δ_k) du` (`j < N`),
//! `ξ = (x_0, …, x_m, Ω_{1,0}, …, Ω_{1,N−1}, …, Ω_{m,N−1})`,
//! ```text
//! V = ζᵀPζ + Σ_k ∫_{t−d_k}^{t−d_{k−1}} xᵀS_k x + Σ_k δ_k ∫_{−d_k}^{−d_{k−1}} ∫_{t+θ}^t ẋᵀR_k ẋ,
//! ζ = (x, δ_1 Ω_{1,·}, …, δ_m Ω_{m,·}),
//! Φ(h) = He(Z(h)ᵀPŻ) + Σ_k (E_{k−1}ᵀS_kE_{k−1} − E_kᵀS_kE_k) + h² Σ_k ρ_k² F₀ᵀR_kF₀
//!        − Σ_k Σ_{j=0}^{N} (2j+1) Γ_{k,j}ᵀ R_k Γ_{k,j},
//! ```
//! `δ_k Ω̇_{k,j} = Γ_{k,j} ξ = x_{k−1} − (−1)^j x_k − Σ_{i<j, j−i odd} 2(2i+1) Ω_{k,i}`,
//! `F₀ = A E_0 + Σ_k A_(k) E_k` (`A_(k)` the sum of the terms of ratio `r_k`). As for one delay,
//! `Φ` is affine in `h` but for the `h²` term (positive semidefinite): one LMI at both ends of a
//! cell covers it; positivity `P + Σ_k Σ_{j<N} (2j+1)/(ρ_k h) L_{k,j} S_k L_{k,j}ᵀ ≻ 0` decreases
//! in `h` and is checked at the cell's top. With one term this is [`super::constant`]'s LMI.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::constant::{check_window, MAX_ORDER};
use super::{check_rel, from_rows, negative_with_room, rows};
use crate::analysis::{Delayed, Loop};
use crate::error::{Error, Result};
use crate::linalg::{all_finite, min_eig, sym};
use crate::lmi::{Expr, Model, SolverSettings};

/// One delayed term `A_d x(t − h_i)`, `h_i = fixed + ratio · h` (exactly one of the two > 0).
#[derive(Debug, Clone)]
pub struct DelayTerm {
    pub Ad: DMatrix<f64>,
    /// `r_i`: the delay's ratio to the common scale `h` (0 for a fixed delay).
    pub ratio: f64,
    /// `d_i`, seconds (0 for a scaled delay).
    pub fixed: f64,
}

impl DelayTerm {
    /// `A_d x(t − r h)`.
    pub fn scaled(Ad: DMatrix<f64>, ratio: f64) -> Self {
        DelayTerm { Ad, ratio, fixed: 0.0 }
    }

    /// `A_d x(t − d)`, `d` seconds whatever `h`.
    pub fn fixed(Ad: DMatrix<f64>, delay: f64) -> Self {
        DelayTerm { Ad, ratio: 0.0, fixed: delay }
    }

    /// The term's delay at scale `h`.
    pub fn delay(&self, h: f64) -> f64 {
        self.fixed + self.ratio * h
    }
}

/// `ẋ = A x + Σᵢ A_i x(t − h_i)` of the module doc.
#[derive(Debug, Clone)]
pub struct MultiDelaySystem {
    pub A: DMatrix<f64>,
    pub terms: Vec<DelayTerm>,
}

impl MultiDelaySystem {
    /// Shapes, finiteness and delays, each error naming its field (`delayed[i].Ad`,
    /// `delayed[i].ratio`, `delayed[i].delay`): at least one term, each with exactly one of a
    /// ratio and a fixed delay, finite and > 0, and at least one scaled term (the margin scales
    /// those).
    pub fn new(A: DMatrix<f64>, terms: Vec<DelayTerm>) -> Result<Self> {
        let n = A.nrows();
        if n == 0 || A.ncols() != n {
            return Err(Error::Dimension { field: "A".into(), expected: "n x n, n >= 1".into(), got: format!("{} x {}", A.nrows(), A.ncols()) });
        }
        if !all_finite(&A) {
            return Err(Error::NonFinite { field: "A".into() });
        }
        if terms.is_empty() {
            return Err(Error::invalid("delayed", "needs at least one delayed term"));
        }
        for (i, t) in terms.iter().enumerate() {
            if t.Ad.nrows() != n || t.Ad.ncols() != n {
                return Err(Error::Dimension { field: format!("delayed[{i}].Ad"), expected: format!("{n} x {n} (as A)"), got: format!("{} x {}", t.Ad.nrows(), t.Ad.ncols()) });
            }
            if !all_finite(&t.Ad) {
                return Err(Error::NonFinite { field: format!("delayed[{i}].Ad") });
            }
            let ok = |v: f64| v.is_finite() && v >= 0.0;
            if !ok(t.ratio) {
                return Err(Error::invalid(format!("delayed[{i}].ratio"), format!("must be finite and > 0, got {}", t.ratio)));
            }
            if !ok(t.fixed) {
                return Err(Error::invalid(format!("delayed[{i}].delay"), format!("must be finite and > 0 (seconds), got {}", t.fixed)));
            }
            if (t.ratio > 0.0) == (t.fixed > 0.0) {
                let field = if t.ratio > 0.0 { "delay" } else { "ratio" };
                return Err(Error::invalid(format!("delayed[{i}].{field}"), "give exactly one of ratio (> 0, to the common scale h) and delay (> 0 s, fixed); a term without delay belongs in A"));
            }
        }
        if terms.iter().all(|t| t.ratio == 0.0) {
            return Err(Error::invalid("delayed", "needs at least one term with a ratio (the margin scales those delays; the fixed ones are held)"));
        }
        crate::limits::require("A", n as f64, "MAX_SYNTH_STATES", crate::limits::MAX_SYNTH_STATES, "states of the system")?;
        Ok(MultiDelaySystem { A, terms })
    }

    pub fn n(&self) -> usize {
        self.A.nrows()
    }

    /// The delayed terms at scale `h`, as [`crate::spectrum::spectrum_multi`] takes them.
    pub fn delays_at(&self, h: f64) -> Vec<(DMatrix<f64>, f64)> {
        self.terms.iter().map(|t| (t.Ad.clone(), t.delay(h))).collect()
    }

    /// The first fixed term, if any (the constant class takes ratios only).
    pub fn first_fixed(&self) -> Option<usize> {
        self.terms.iter().position(|t| t.fixed > 0.0)
    }

    /// The segments of the constant class: the distinct ratios sorted, `(r_k, A_(k))` with the
    /// terms of each ratio summed. Ratios only (see [`MultiDelaySystem::first_fixed`]).
    fn segments(&self) -> Vec<(f64, DMatrix<f64>)> {
        let mut out: Vec<(f64, DMatrix<f64>)> = Vec::new();
        let mut ts: Vec<&DelayTerm> = self.terms.iter().collect();
        ts.sort_by(|a, b| a.ratio.total_cmp(&b.ratio));
        for t in ts {
            match out.last_mut() {
                Some((r, M)) if *r == t.ratio => *M += &t.Ad,
                _ => out.push((t.ratio, t.Ad.clone())),
            }
        }
        out
    }
}

/// The exact window of stable scales `h`: every `h` in `(lo, hi)` has every root of
/// `det(sI − A − Σ A_i e^{−s h_i(h)})` in `Re s < 0` (collocation and Newton,
/// [`crate::spectrum::try_spectrum_multi`]), scanned and bisected as
/// [`super::exact_constant_window`].
pub fn exact_window(sys: &MultiDelaySystem, upper: f64) -> Result<Option<(f64, f64)>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    let stable = |h: f64| -> Result<bool> {
        crate::limits::check()?;
        Ok(crate::spectrum::try_spectrum_multi(&sys.A, &sys.delays_at(h), crate::spectrum::DEFAULT_NODES)?.abscissa < 0.0)
    };
    super::constant::exact_window_by(upper, stable)
}

/// The fast-varying class: the loop of [`super::fast_varying_loop`] with one delayed term per
/// term of the system, a scaled one's delay in `[r_i lower, r_i h]`, a fixed one's in `[0, d_i]`.
pub fn fast_varying_loop(sys: &MultiDelaySystem, lower: f64, h: f64) -> Loop {
    let n = sys.n();
    Loop {
        A: sys.A.clone(),
        A1: DMatrix::zeros(n, n),
        tau: 0.0,
        delayed: sys
            .terms
            .iter()
            .map(|t| if t.ratio > 0.0 { Delayed::within(t.Ad.clone(), t.ratio * lower, t.ratio * h) } else { Delayed::upto(t.Ad.clone(), t.fixed) })
            .collect(),
        G: DMatrix::zeros(n, 0),
        L: DMatrix::zeros(0, n),
        uncertain: vec![],
        disturbances: vec![],
    }
}

/// One window `[lower, upper]` of the common scale and the matrices that certify all of it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiConstantCell {
    pub lower: f64,
    pub upper: f64,
    /// `P` of side `(1 + m N) n`.
    pub P: Vec<Vec<f64>>,
    /// `S_k`, one per segment.
    pub S: Vec<Vec<Vec<f64>>>,
    /// `R_k`, one per segment.
    pub R: Vec<Vec<Vec<f64>>>,
}

/// A certificate of the constant class with several delays on `[lower, upper]` (of the common
/// scale): cells that tile it in order, as [`super::ConstantCertificate`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiConstantCertificate {
    pub order: usize,
    /// The sorted distinct ratios the segments end at (a record: [`verify`] takes them from the
    /// system).
    pub ratios: Vec<f64>,
    pub lower: f64,
    pub upper: f64,
    pub cells: Vec<MultiConstantCell>,
    pub relative_margin: f64,
    /// The smallest over every cell's ends of the largest `ρ` with `Φ(h) ⪯ −ρ diag(P₁₁, …)`.
    pub margin_found: f64,
}

/// The rows of the module doc for `m` segments at order `N`: the selectors of `ξ`'s blocks
/// (`x_0..x_m`, then `Ω_{k,j}` at `m + 1 + (k−1)N + j`), `Γ[k−1][j]`, `F₀`.
struct Layout {
    n: usize,
    m: usize,
    N: usize,
    rho: Vec<f64>,
    E: Vec<DMatrix<f64>>,
    Gamma: Vec<Vec<DMatrix<f64>>>,
    F0: DMatrix<f64>,
}

impl Layout {
    fn new(sys: &MultiDelaySystem, N: usize) -> Self {
        let seg = sys.segments();
        let (n, m) = (sys.n(), seg.len());
        let blocks = m + 1 + m * N;
        let E: Vec<DMatrix<f64>> = (0..blocks)
            .map(|b| {
                let mut M = DMatrix::zeros(n, blocks * n);
                M.view_mut((0, b * n), (n, n)).fill_with_identity();
                M
            })
            .collect();
        let om = |k: usize, j: usize| m + 1 + (k - 1) * N + j;
        let Gamma = (1..=m)
            .map(|k| {
                (0..=N)
                    .map(|j| {
                        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
                        let mut G = &E[k - 1] - &E[k] * sign;
                        for i in 0..j {
                            if (j - i) % 2 == 1 {
                                G -= &E[om(k, i)] * (2.0 * (2 * i + 1) as f64);
                            }
                        }
                        G
                    })
                    .collect()
            })
            .collect();
        let mut F0 = &sys.A * &E[0];
        for (k, (_, Ad)) in seg.iter().enumerate() {
            F0 += Ad * &E[k + 1];
        }
        let mut rho = Vec::with_capacity(m);
        let mut prev = 0.0;
        for (r, _) in &seg {
            rho.push(r - prev);
            prev = *r;
        }
        Layout { n, m, N, rho, E, Gamma, F0 }
    }

    fn blocks(&self) -> usize {
        self.m + 1 + self.m * self.N
    }

    /// The side of `ζ` (and `P`), in blocks.
    fn zblocks(&self) -> usize {
        1 + self.m * self.N
    }

    /// `Φ(h)` for expressions (or constants) `P`, `S_k`, `R_k`.
    fn phi(&self, h: f64, P: &Expr, S: &[Expr], R: &[Expr]) -> Expr {
        let (n, m, N) = (self.n, self.m, self.N);
        let cols = self.blocks() * n;
        let mut Z = DMatrix::zeros(self.zblocks() * n, cols);
        let mut Zd = DMatrix::zeros(self.zblocks() * n, cols);
        Z.view_mut((0, 0), (n, cols)).copy_from(&self.E[0]);
        Zd.view_mut((0, 0), (n, cols)).copy_from(&self.F0);
        for k in 1..=m {
            for j in 0..N {
                let row = (1 + (k - 1) * N + j) * n;
                Z.view_mut((row, 0), (n, cols)).copy_from(&(&self.E[m + 1 + (k - 1) * N + j] * (self.rho[k - 1] * h)));
                Zd.view_mut((row, 0), (n, cols)).copy_from(&self.Gamma[k - 1][j]);
            }
        }
        let mut M = P.lmul(&Z.transpose()).rmul(&Zd).sym2();
        for k in 1..=m {
            let (Sk, Rk) = (&S[k - 1], &R[k - 1]);
            M = M + Sk.lmul(&self.E[k - 1].transpose()).rmul(&self.E[k - 1]) - Sk.lmul(&self.E[k].transpose()).rmul(&self.E[k]);
            let d = self.rho[k - 1] * h;
            M = M + Rk.lmul(&self.F0.transpose()).rmul(&self.F0) * (d * d);
            for (j, G) in self.Gamma[k - 1].iter().enumerate() {
                M = M - Rk.lmul(&G.transpose()).rmul(G) * ((2 * j + 1) as f64);
            }
        }
        M
    }

    /// `diag(P₁₁, …, P₁₁)` of `ξ`'s side.
    fn scale(&self, P11: &Expr) -> Expr {
        super::repeated(P11, self.n, self.blocks())
    }

    /// `P + Σ_k Σ_{j<N} (2j+1)/(ρ_k h) L_{k,j} S_k L_{k,j}ᵀ` at `h > 0`.
    fn positivity(&self, P: &Expr, S: &[Expr], h: f64) -> Expr {
        let (n, N) = (self.n, self.N);
        let side = self.zblocks() * n;
        let mut out = P.clone();
        for k in 1..=self.m {
            for j in 0..N {
                let mut L = DMatrix::zeros(side, n);
                L.view_mut(((1 + (k - 1) * N + j) * n, 0), (n, n)).fill_with_identity();
                out = out + S[k - 1].lmul(&L).rmul(&L.transpose()) * ((2 * j + 1) as f64 / (self.rho[k - 1] * h));
            }
        }
        out
    }
}

/// The constant class takes delay ratios only: the error naming the first fixed term.
pub fn require_ratios(sys: &MultiDelaySystem) -> Result<()> {
    match sys.first_fixed() {
        Some(i) => Err(Error::invalid(
            format!("delayed[{i}].delay"),
            "the constant class of several delays takes ratios only (a fixed delay among scaled ones is certified in the fast-varying class)",
        )),
        None => Ok(()),
    }
}

/// Solve for one cell certifying every scale in `[lower, upper]` at order `N`, with the margin
/// [`verify_cell`] finds; `None` when the solver finds none or the found one fails it.
pub fn certify(sys: &MultiDelaySystem, N: usize, lower: f64, upper: f64, rel: f64, solver: SolverSettings) -> Result<Option<(MultiConstantCell, f64)>> {
    check_window(lower, upper)?;
    check_rel(rel)?;
    require_ratios(sys)?;
    if N > MAX_ORDER {
        return Err(Error::invalid("order", format!("must be at most {MAX_ORDER}")));
    }
    crate::limits::check()?;
    let lay = Layout::new(sys, N);
    let n = lay.n;
    let mut md = Model::new();
    let Pv = md.symmetric("P", lay.zblocks() * n).expr();
    let Sv: Vec<Expr> = (0..lay.m).map(|k| md.symmetric(&format!("S{k}"), n).expr()).collect();
    let Rv: Vec<Expr> = (0..lay.m).map(|k| md.symmetric(&format!("R{k}"), n).expr()).collect();
    let mut L = DMatrix::zeros(lay.zblocks() * n, n);
    L.view_mut((0, 0), (n, n)).fill_with_identity();
    let P11 = Pv.lmul(&L.transpose()).rmul(&L);
    md.pos_def(P11.clone(), 1.0);
    for k in 0..lay.m {
        md.pos_def(Sv[k].clone(), 1e-9);
        md.pos_def(Rv[k].clone(), 1e-9);
    }
    md.pos_def(lay.positivity(&Pv, &Sv, upper), 1e-9);
    let D = lay.scale(&P11);
    let ends: &[f64] = if lower == upper { &[upper] } else { &[lower, upper] };
    for &h in ends {
        md.neg_def(lay.phi(h, &Pv, &Sv, &Rv) + D.clone() * (rel * 1.01 + 1e-9), 0.0);
    }
    let sol = md.solve(solver)?;
    if !sol.status.is_solved() {
        return Ok(None);
    }
    let c = MultiConstantCell {
        lower,
        upper,
        P: rows(&sym(&sol.eval(&Pv))),
        S: Sv.iter().map(|S| rows(&sym(&sol.eval(S)))).collect(),
        R: Rv.iter().map(|R| rows(&sym(&sol.eval(R)))).collect(),
    };
    Ok(verify_cell(sys, N, &c, rel, "cell")?.map(|rho| (c, rho)))
}

/// Rebuild `Φ` at both ends of a cell from its matrices (the segments from the system, not from
/// the certificate) and check it as [`super::constant::verify_cell`]: `Φ(h) ⪯ −ρ diag(P₁₁, …)`
/// with `ρ ≥ rel`, the positivity at the top, every `S_k, R_k ≻ 0`. `Some(ρ)` when all hold; an
/// error naming `field` when the shapes do not fit the system.
pub fn verify_cell(sys: &MultiDelaySystem, N: usize, c: &MultiConstantCell, rel: f64, field: &str) -> Result<Option<f64>> {
    check_window(c.lower, c.upper)?;
    require_ratios(sys)?;
    let lay = Layout::new(sys, N);
    let n = lay.n;
    let side = lay.zblocks() * n;
    let P = sym(&from_rows(&format!("{field}.P"), &c.P, side, side)?);
    if c.S.len() != lay.m || c.R.len() != lay.m {
        return Err(Error::invalid(format!("certificate.{field}.S"), format!("needs {} matrices (one per segment) in S and in R", lay.m)));
    }
    let mut S = Vec::with_capacity(lay.m);
    let mut R = Vec::with_capacity(lay.m);
    for k in 0..lay.m {
        let Sk = sym(&from_rows(&format!("{field}.S[{k}]"), &c.S[k], n, n)?);
        let Rk = sym(&from_rows(&format!("{field}.R[{k}]"), &c.R[k], n, n)?);
        if !(min_eig(&Sk) > 0.0 && min_eig(&Rk) > 0.0) {
            return Ok(None);
        }
        S.push(Expr::constant(&Sk));
        R.push(Expr::constant(&Rk));
    }
    let Pe = Expr::constant(&P);
    if !(c.upper > 0.0) {
        return Ok(None);
    }
    let pos = lay.positivity(&Pe, &S, c.upper).value(&[]);
    if !(min_eig(&sym(&pos)) > 0.0) {
        return Ok(None);
    }
    let P11 = P.view((0, 0), (n, n)).into_owned();
    let Some(ch) = P11.cholesky() else { return Ok(None) };
    let Some(Li) = ch.l().try_inverse() else { return Ok(None) };
    let b = lay.blocks();
    let mut T = DMatrix::zeros(b * n, b * n);
    for i in 0..b {
        T.view_mut((i * n, i * n), (n, n)).copy_from(&Li);
    }
    let mut rho = f64::INFINITY;
    for h in [c.lower, c.upper] {
        let M = lay.phi(h, &Pe, &S, &R).value(&[]);
        let Ms = sym(&(&T * &M * T.transpose()));
        if !negative_with_room(&Ms) {
            return Ok(None);
        }
        rho = rho.min(-crate::linalg::max_eig(&Ms));
    }
    Ok((rho >= rel).then_some(rho))
}

/// [`verify_cell`] of every cell, the cells tiling `[lower, upper]` in order. `Some(ρ)` (the
/// smallest) when all hold; an error when the shapes do not fit the system.
pub fn verify(sys: &MultiDelaySystem, c: &MultiConstantCertificate) -> Result<Option<f64>> {
    super::constant::verify_tiling(c.order, c.lower, c.upper, c.relative_margin, &c.cells, |cell| (cell.lower, cell.upper),
                                   |i, cell| verify_cell(sys, c.order, cell, c.relative_margin, &format!("cells[{i}]")))
}

/// The certified window of the common scale at order `N`, tiled inside the exact window
/// ([`exact_window`]) as [`super::constant::max_window`]. Returns the exact window and the
/// certificate (`None` when no anchor is certified).
pub fn max_window(sys: &MultiDelaySystem, N: usize, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<(Option<(f64, f64)>, Option<MultiConstantCertificate>)> {
    if !(resolution.is_finite() && resolution > 0.0 && resolution < 0.5) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and < 0.5 (relative)"));
    }
    check_rel(rel)?;
    require_ratios(sys)?;
    if N > MAX_ORDER {
        return Err(Error::invalid("order", format!("must be at most {MAX_ORDER}")));
    }
    let Some((lo, hi)) = exact_window(sys, upper)? else { return Ok((None, None)) };
    let exact = Some((lo, hi));
    let Some((cells, rho)) = super::constant::tile_window(lo, hi, resolution, |a, b| certify(sys, N, a, b, rel, solver))? else { return Ok((exact, None)) };
    let ratios = sys.segments().iter().map(|(r, _)| *r).collect();
    let c = MultiConstantCertificate { order: N, ratios, lower: cells[0].lower, upper: cells.last().unwrap().upper, cells, relative_margin: rel, margin_found: rho };
    Ok((exact, Some(c)))
}
