//! Analysis of a given closed loop: the Lyapunov–Krasovskii certificate of a loop whose gains are
//! fixed (derived in `docs/loop-analysis.md`).
//!
//! The loop is
//! ```text
//! ż(t) = A z(t) + A1 z(t − τ) + Σⱼ Aⱼ z(t − hⱼ(t)) + G ψ + Σᵢ Bᵢ wᵢ(t),
//!        ψᵀψ ≤ zᵀLᵀLz,   0 ≤ hⱼ(t) ≤ h̄ⱼ (any measurable, fast-varying),   ‖wᵢ(t)‖ ≤ w̄ᵢ,
//! ```
//! plus norm-bounded uncertainty `D Δ (E₀ z + Σⱼ Eⱼ z(t − hⱼ))`, `ΔᵀΔ ⪯ I`. `z` is whatever the
//! loop's state is: the plant's `x` with `u = F x(t − h)` (one delay, `A₁ = BF`: the loop-delay
//! margin of any gain, `di`, `dd` or printed), or `x` with the states of a linear velocity
//! estimator (the augmented loop, several delays: the sampling of the estimator's input and of its
//! output). Since `F` is fixed, every term is affine in the functional's matrices and the
//! descriptor multipliers `P2, P3` are free (no scan over `δ` as in synthesis).
//!
//! With a decay rate `α ≥ 0` the functional weighs its integrals by `e^{2α(s−t)}` and the
//! inequality is `V̇ + 2αV − Σᵢ γᵢ‖wᵢ‖² ≤ 0`: with `w = 0` it proves `V(t) ≤ e^{−2αt} V(0)`; with the
//! disturbances it bounds `V ≤ e^{−2αt} V(0) + Σᵢ γᵢ w̄ᵢ²/(2α)`, so the state ends in the ellipsoid
//! `zᵀPz ≤ Σᵢ γᵢ w̄ᵢ²/(2α)` (an ultimate bound; Fridman and Shaked, "On reachable sets for linear
//! systems with delay and bounded peak inputs", Automatica 39, 2003).
//!
//! [`verify`] rebuilds the matrix from the returned matrices (not from the solver's variables),
//! and checks its stated relative margin (as [`crate::certificate::relative_margin`]), the
//! reciprocally convex couplings and the positivity of every weight by eigenvalues.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::linalg::{all_finite, min_eig, sym};
use crate::lmi::{Expr, Model, SolveStatus, SolverSettings, Var};
use crate::synthesis::DESIGN_FACTOR;

/// The default stated relative margin of an analysis. Lower than a design's
/// ([`crate::synthesis::DEFAULT_RELATIVE_MARGIN`]): a gain analysed here was designed for another
/// functional (a `di` gain for `xᵀPx + ∫xᵀP1x`), and asking its loop certificate for the design
/// margin on every block of `ξ` would refuse loops that hold with room to spare; `1e-3` is still
/// nine orders above the verification's round-off ([`crate::certificate::VERIFY_RTOL`]).
pub const DEFAULT_ANALYSIS_MARGIN: f64 = 1e-3;

/// `Aⱼ z(t − hⱼ(t))` with `h̲ⱼ ≤ hⱼ(t) ≤ h̄ⱼ` (an interval delay when `h̲ⱼ > 0`: a sample held
/// over a period, taken a constant time back).
#[derive(Debug, Clone)]
pub struct Delayed {
    pub A: DMatrix<f64>,
    /// `h̄ⱼ`, seconds.
    pub h: f64,
    /// `h̲ⱼ`, seconds (0: the delay may vanish).
    pub lower: f64,
}

impl Delayed {
    /// `0 ≤ hⱼ(t) ≤ h`.
    pub fn upto(A: DMatrix<f64>, h: f64) -> Self {
        Delayed { A, h, lower: 0.0 }
    }

    /// `lower ≤ hⱼ(t) ≤ h`.
    pub fn within(A: DMatrix<f64>, lower: f64, h: f64) -> Self {
        Delayed { A, h, lower }
    }
}

/// Where the interval `[h̲ⱼ, h̄ⱼ]` of delay `j` starts: at `z` (`h̲ⱼ = 0`), at the plant's `z_τ`
/// (`h̲ⱼ = τ`), or at a block `z(t − h̲ⱼ)` of its own, with a segment `[t − h̲ⱼ, t]` of its own in
/// the functional (`Own(i)`: the `i`-th such block).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Anchor {
    Now,
    Tau,
    Own(usize),
}

fn anchors(lp: &Loop) -> Vec<Anchor> {
    let mut own = 0;
    lp.delayed
        .iter()
        .map(|d| {
            if d.lower == 0.0 {
                Anchor::Now
            } else if (d.lower - lp.tau).abs() <= 1e-12 * lp.tau.max(1.0) {
                Anchor::Tau
            } else {
                own += 1;
                Anchor::Own(own - 1)
            }
        })
        .collect()
}

/// The lower ends `h̲ⱼ` of the delays with a block of their own, in order.
fn own_anchors(lp: &Loop) -> Vec<f64> {
    anchors(lp).iter().zip(&lp.delayed).filter(|(a, _)| matches!(a, Anchor::Own(_))).map(|(_, d)| d.lower).collect()
}

/// The block layout of `ξ`: `[z, ż, z_τ, (z(t − h̲ₐ))ₐ, (z_hⱼ, z_h̄ⱼ)ⱼ]`, then `ψ`, `w`, the
/// uncertainty's rows.
struct Layout {
    own: usize,
}

impl Layout {
    fn of(lp: &Loop) -> Self {
        Layout { own: own_anchors(lp).len() }
    }
    fn anchor(&self, a: usize) -> usize {
        3 + a
    }
    fn delay(&self, j: usize) -> usize {
        3 + self.own + 2 * j
    }
    /// State-sized blocks.
    fn states(&self, lp: &Loop) -> usize {
        3 + self.own + 2 * lp.delayed.len()
    }
}

/// `D Δ (E₀ z + Σⱼ Eⱼ z(t − hⱼ))`, `ΔᵀΔ ⪯ I`; `E[0]` acts on `z`, `E[j]` on the `j`-th delayed
/// term (`None`: no term).
#[derive(Debug, Clone)]
pub struct Uncertain {
    pub D: DMatrix<f64>,
    pub E: Vec<Option<DMatrix<f64>>>,
}

/// `B w` with `‖w‖ ≤ bound`.
#[derive(Debug, Clone)]
pub struct Disturbance {
    pub B: DMatrix<f64>,
    pub bound: f64,
}

/// The closed loop of the module doc.
#[derive(Debug, Clone)]
pub struct Loop {
    pub A: DMatrix<f64>,
    pub A1: DMatrix<f64>,
    pub tau: f64,
    pub delayed: Vec<Delayed>,
    pub G: DMatrix<f64>,
    pub L: DMatrix<f64>,
    pub uncertain: Vec<Uncertain>,
    pub disturbances: Vec<Disturbance>,
}

/// The matrices of a certificate (symmetric weights, `S12ⱼ` and `P2, P3` full).
#[derive(Debug, Clone, Serialize)]
pub struct LoopCertificate {
    pub alpha: f64,
    pub P: Vec<Vec<f64>>,
    pub S: Vec<Vec<f64>>,
    pub R: Vec<Vec<f64>>,
    /// `(S_j, R_j, S12_j)` per delayed term.
    pub delay_terms: Vec<[Vec<Vec<f64>>; 3]>,
    /// `(S_a, R_a)` per interval delay whose lower end has a segment of its own.
    pub anchor_terms: Vec<[Vec<Vec<f64>>; 2]>,
    pub P2: Vec<Vec<f64>>,
    pub P3: Vec<Vec<f64>>,
    pub epsilon: f64,
    pub nu: Vec<f64>,
    pub gamma: Vec<f64>,
    /// The stated relative margin the verification asked for.
    pub relative_margin: f64,
    /// The margin found by [`verify`] (`ρ`, the largest `d` with `Ψ ⪯ −d D`).
    pub margin_found: f64,
    /// The ultimate bound `c` of `zᵀPz ≤ c` (0 without disturbances).
    pub level: f64,
    /// `√(c (P⁻¹)ᵢᵢ)`, the bound on `|zᵢ|` (empty without disturbances).
    pub bounds: Vec<f64>,
    pub iterations: u32,
}

impl Loop {
    /// The side of `z`.
    pub fn n(&self) -> usize {
        self.A.nrows()
    }

    /// Shapes, finiteness and signs, each error naming its field.
    pub fn check(&self) -> Result<()> {
        let n = self.n();
        let dim = |field: &str, M: &DMatrix<f64>, r: Option<usize>, c: Option<usize>| -> Result<()> {
            if r.is_some_and(|r| M.nrows() != r) || c.is_some_and(|c| M.ncols() != c) {
                return Err(Error::Dimension {
                    field: field.into(),
                    expected: format!("{} x {}", r.map_or("k".into(), |r| r.to_string()), c.map_or("k".into(), |c| c.to_string())),
                    got: format!("{} x {}", M.nrows(), M.ncols()),
                });
            }
            if !all_finite(M) {
                return Err(Error::NonFinite { field: field.into() });
            }
            Ok(())
        };
        if n == 0 {
            return Err(Error::invalid("A", "must be a square matrix of side >= 1"));
        }
        dim("A", &self.A, Some(n), Some(n))?;
        dim("A1", &self.A1, Some(n), Some(n))?;
        dim("G", &self.G, Some(n), None)?;
        dim("L", &self.L, None, Some(n))?;
        if !(self.tau.is_finite() && self.tau >= 0.0) {
            return Err(Error::invalid("tau", "must be finite and >= 0"));
        }
        for (j, d) in self.delayed.iter().enumerate() {
            dim(&format!("delayed[{j}].A"), &d.A, Some(n), Some(n))?;
            if !(d.h.is_finite() && d.h >= 0.0) {
                return Err(Error::invalid(format!("delayed[{j}].h"), "must be finite and >= 0"));
            }
            if !(d.lower.is_finite() && d.lower >= 0.0 && d.lower <= d.h) {
                return Err(Error::invalid(format!("delayed[{j}].lower"), "must be finite, >= 0 and <= h"));
            }
        }
        for (k, u) in self.uncertain.iter().enumerate() {
            dim(&format!("uncertain[{k}].D"), &u.D, Some(n), None)?;
            if u.E.len() != self.delayed.len() + 1 {
                return Err(Error::invalid(format!("uncertain[{k}].E"), format!("needs {} entries (z and each delayed term)", self.delayed.len() + 1)));
            }
            let rows = u.E.iter().flatten().map(|E| E.nrows()).next();
            for (j, E) in u.E.iter().enumerate() {
                if let Some(E) = E {
                    dim(&format!("uncertain[{k}].E[{j}]"), E, rows, Some(n))?;
                }
            }
            if rows.is_none() {
                return Err(Error::invalid(format!("uncertain[{k}].E"), "has no term"));
            }
        }
        for (i, w) in self.disturbances.iter().enumerate() {
            dim(&format!("disturbances[{i}].B"), &w.B, Some(n), None)?;
            if !(w.bound.is_finite() && w.bound >= 0.0) {
                return Err(Error::invalid(format!("disturbances[{i}].bound"), "must be finite and >= 0"));
            }
        }
        crate::limits::require("A", n as f64, "MAX_SYNTH_STATES", crate::limits::MAX_SYNTH_STATES, "states of the loop")?;
        Ok(())
    }
}

/// The unknowns of the LMI, as expressions (variables in the solve, constants in [`verify`]).
struct Unknowns {
    P: Expr,
    S: Expr,
    R: Expr,
    terms: Vec<(Expr, Expr, Expr)>,
    /// `(Sₐ, Rₐ)` of each own anchor's segment.
    anchors: Vec<(Expr, Expr)>,
    P2: Expr,
    P3: Expr,
    eps: Expr,
    nu: Vec<Expr>,
    gamma: Vec<Expr>,
}

/// `Ψ` of `docs/loop-analysis.md` on `ξ = [z, ż, z_τ, (z(t − h̲ₐ))ₐ, (z_hⱼ, z_h̄ⱼ)ⱼ, ψ, (wᵢ)ᵢ]`
/// followed by the Schur rows of the uncertainty, plus `rel · D` (`D = diag(P, …, P, εI, γᵢI)` on
/// the blocks before the Schur rows).
fn psi(lp: &Loop, alpha: f64, rel: f64, u: &Unknowns) -> Expr {
    let n = lp.n();
    let lay = Layout::of(lp);
    let q = lp.G.ncols();
    let nb = lay.states(lp);
    let k_psi = nb;
    let k_w = nb + 1;
    let k_u = k_w + lp.disturbances.len();
    let k = k_u + lp.uncertain.len();
    let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; k]; k];
    // block (a, b) += e (its transpose at (b, a) when a > b)
    let add = |rows: &mut Vec<Vec<Option<Expr>>>, a: usize, b: usize, e: Expr| {
        let (a, b, e) = if a <= b { (a, b, e) } else { (b, a, e.t()) };
        rows[a][b] = Some(match rows[a][b].take() { Some(x) => x + e, None => e });
    };
    let (P, S, R, P2, P3) = (&u.P, &u.S, &u.R, &u.P2, &u.P3);
    let p2t = P2.t();
    let p3t = P3.t();
    add(&mut rows, 0, 0, p2t.rmul(&lp.A).sym2() + P.clone() * (2.0 * alpha)
        + u.eps.times_identity_expr(n, &(lp.L.transpose() * &lp.L)));
    add(&mut rows, 1, 1, -P3.sym2());
    add(&mut rows, 0, 1, P.clone() - p2t.clone() + P3.lmul(&lp.A.transpose()));
    add(&mut rows, 0, 2, p2t.rmul(&lp.A1));
    add(&mut rows, 1, 2, p3t.rmul(&lp.A1));
    // the constant delays, τ and the own anchors' h̲ₐ, in increasing order c₁ ≤ c₂ ≤ …: a chain
    // of segments [t − cᵢ, t − cᵢ₋₁] (c₀ = 0), each with its own (Sᵢ, Rᵢ) and Jensen's bound, so
    // that nearby delays (an observer's model delay beside the plant's τ) stay close in the
    // certificate; the plant's segment is (S, R), an own anchor's (Sₐ, Rₐ)
    let mut points: Vec<(f64, usize, &Expr, &Expr)> = vec![(lp.tau, 2, S, R)];
    points.extend(own_anchors(lp).into_iter().enumerate().map(|(a, c)| (c, lay.anchor(a), &u.anchors[a].0, &u.anchors[a].1)));
    points.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    let (mut c0, mut b0) = (0.0, 0);
    for (c, b, Sc, Rc) in points {
        let (etop, ebot) = ((-2.0 * alpha * c0).exp(), (-2.0 * alpha * c).exp());
        add(&mut rows, b0, b0, Sc.clone() * etop - Rc.clone() * ebot);
        add(&mut rows, b0, b, Rc.clone() * ebot);
        add(&mut rows, b, b, -(Sc.clone() + Rc.clone()) * ebot);
        add(&mut rows, 1, 1, Rc.clone() * ((c - c0) * (c - c0)));
        (c0, b0) = (c, b);
    }
    for ((j, d), anchor) in lp.delayed.iter().enumerate().zip(anchors(lp)) {
        let (Sj, Rj, S12) = &u.terms[j];
        // the segment [t − h̄ⱼ, t − h̲ⱼ], its top z(t − h̲ⱼ) the anchor's block
        let top = match anchor {
            Anchor::Now => 0,
            Anchor::Tau => 2,
            Anchor::Own(a) => lay.anchor(a),
        };
        let etop = (-2.0 * alpha * d.lower).exp();
        let ej = (-2.0 * alpha * d.h).exp();
        let width = d.h - d.lower;
        let (ih, ib) = (lay.delay(j), lay.delay(j) + 1);
        add(&mut rows, top, top, Sj.clone() * etop - Rj.clone() * ej);
        add(&mut rows, 1, 1, Rj.clone() * (width * width));
        add(&mut rows, 0, ih, p2t.rmul(&d.A));
        add(&mut rows, top, ih, (Rj.clone() - S12.clone()) * ej);
        add(&mut rows, top, ib, S12.clone() * ej);
        add(&mut rows, 1, ih, p3t.rmul(&d.A));
        add(&mut rows, ih, ih, (S12.sym2() - Rj.clone() * 2.0) * ej);
        add(&mut rows, ih, ib, (Rj.clone() - S12.clone()) * ej);
        add(&mut rows, ib, ib, -(Sj.clone() + Rj.clone()) * ej);
    }
    rows[0][k_psi] = Some(p2t.rmul(&lp.G));
    rows[1][k_psi] = Some(p3t.rmul(&lp.G));
    rows[k_psi][k_psi] = Some(u.eps.times_identity_expr(q, &DMatrix::identity(q, q)) * (rel - 1.0));
    for (i, w) in lp.disturbances.iter().enumerate() {
        let mi = w.B.ncols();
        rows[0][k_w + i] = Some(p2t.rmul(&w.B));
        rows[1][k_w + i] = Some(p3t.rmul(&w.B));
        rows[k_w + i][k_w + i] = Some(u.gamma[i].times_identity_expr(mi, &DMatrix::identity(mi, mi)) * (rel - 1.0));
    }
    // uncertainty: ν Eᵀ E on the ξ blocks it acts on, the Schur row [Dᵀ P2, Dᵀ P3, 0, …] with −ν I
    for (c, un) in lp.uncertain.iter().enumerate() {
        let r = un.D.ncols();
        let blocks: Vec<(usize, &DMatrix<f64>)> = un.E.iter().enumerate()
            .filter_map(|(j, E)| E.as_ref().map(|E| (if j == 0 { 0 } else { lay.delay(j - 1) }, E)))
            .collect();
        for &(a, Ea) in &blocks {
            for &(b, Eb) in &blocks {
                if a <= b {
                    add(&mut rows, a, b, u.nu[c].times_identity_expr(n, &(Ea.transpose() * Eb)));
                }
            }
        }
        let kk = k_u + c;
        rows[0][kk] = Some(p2t.rmul(&un.D));
        rows[1][kk] = Some(p3t.rmul(&un.D));
        rows[kk][kk] = Some(u.nu[c].times_identity_expr(r, &DMatrix::identity(r, r)) * (rel - 1.0));
    }
    // the stated margin on every state-sized block (the z_h̄ⱼ blocks and all others alike)
    for i in 0..nb {
        add(&mut rows, i, i, P.clone() * rel);
    }
    Expr::sym_blocks(&rows)
}

trait ScalarTimes {
    fn times_identity_expr(&self, n: usize, M: &DMatrix<f64>) -> Expr;
}

impl ScalarTimes for Expr {
    /// A 1 × 1 expression `s` times the constant matrix `M` (`n` the side of `M`).
    fn times_identity_expr(&self, n: usize, M: &DMatrix<f64>) -> Expr {
        debug_assert_eq!(self.shape(), (1, 1));
        debug_assert_eq!(M.nrows(), n);
        Expr::scalar_times(self, M)
    }
}

/// What [`certify`] should find.
#[derive(Debug, Clone)]
pub enum Goal {
    /// Any certificate (normalised by `P ⪰ I`).
    Feasible,
    /// The smallest ultimate bound on `|z_index|` (normalised by `Σ γᵢ w̄ᵢ² ≤ 2α`, so `c = 1`).
    Bound { index: usize },
    /// The ellipsoid `zᵀPz ≤ 1` (normalised as `Bound`) as deep inside the box `|zᵢ| ≤ rᵢ` as
    /// it goes: minimise `σ` with `(P⁻¹)ᵢᵢ ≤ σ rᵢ²` for every finite `rᵢ` (`radii` of side `n`);
    /// `σ ≤ 1` puts the ellipsoid inside the box.
    Region { radii: Vec<f64> },
}

/// Solve for a certificate of `lp` at decay rate `alpha` with the stated relative margin `rel`;
/// `Ok(None)` when the solver finds none or the found one fails [`verify`].
pub fn certify(lp: &Loop, alpha: f64, rel: f64, goal: Goal, solver: SolverSettings) -> Result<Option<LoopCertificate>> {
    lp.check()?;
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(Error::invalid("alpha", "must be finite and >= 0"));
    }
    if !(rel.is_finite() && (0.0..0.5).contains(&rel)) {
        return Err(Error::invalid("relative_margin", "must be in [0, 0.5)"));
    }
    let n = lp.n();
    if let Goal::Bound { index } = goal {
        if index >= n {
            return Err(Error::invalid("index", format!("must be < {n}")));
        }
    }
    if let Goal::Region { radii } = &goal {
        if radii.len() != n || radii.iter().any(|r| !(*r > 0.0)) || radii.iter().all(|r| r.is_infinite()) {
            return Err(Error::invalid("region", format!("must be {n} radii > 0 (inf: free), at least one finite")));
        }
    }
    if !matches!(goal, Goal::Feasible) && (!(alpha > 0.0) || lp.disturbances.iter().all(|w| w.bound == 0.0)) {
        return Err(Error::invalid("alpha", "an ultimate bound needs alpha > 0 and a disturbance with a bound > 0"));
    }
    // solve in coordinates z = T z̃ where the loop's natural Lyapunov matrix is about I (the LMI
    // is invariant under the change; without it a loop with fast and slow states, a filter at
    // 50 Hz on a 1 Hz pendulum, leaves the solver with a badly scaled problem), map back, verify
    // in the original coordinates. Where the solver stops on numerical trouble there (not on
    // infeasibility), the original coordinates are tried, and where they stop so too, the first
    // ones once more with a larger regularisation of the solver's factorisation
    // (RETRY_REGULARIZATION; the Kalman loops of rip-mujoco stop on numerical errors at the
    // default and finish with it): every certificate is verified the same way, so trying more
    // only finds more of what exists
    let T = precondition(lp);
    let I = DMatrix::identity(n, n);
    let mut a = certify_in(lp, &T, alpha, rel, &goal, solver)?;
    if matches!(a, Attempt::Inaccurate) && T != I {
        a = certify_in(lp, &I, alpha, rel, &goal, solver)?;
    }
    if matches!(a, Attempt::Inaccurate) && solver.regularization.is_none_or(|r| r < RETRY_REGULARIZATION) {
        a = certify_in(lp, &T, alpha, rel, &goal, SolverSettings { regularization: Some(RETRY_REGULARIZATION), ..solver })?;
    }
    Ok(a.found())
}

/// The solver's static regularisation for [`certify`]'s last try (Clarabel's default is 1e-8).
pub const RETRY_REGULARIZATION: f64 = 1e-7;

/// What one solve of [`certify`] gave.
enum Attempt {
    Found(LoopCertificate),
    /// Infeasible, or solved and refused by the verification.
    None,
    /// The solver stopped short (numerical errors, no progress).
    Inaccurate,
}

impl Attempt {
    fn found(self) -> Option<LoopCertificate> {
        match self {
            Attempt::Found(c) => Some(c),
            _ => None,
        }
    }
}

fn certify_in(lp: &Loop, T: &DMatrix<f64>, alpha: f64, rel: f64, goal: &Goal, solver: SolverSettings) -> Result<Attempt> {
    let n = lp.n();
    let T = T.clone();
    let Ti = T.clone().try_inverse().unwrap_or_else(|| DMatrix::identity(n, n));
    let lt = transformed(lp, &T, &Ti);
    let lp_orig = lp;
    let lp = &lt;
    let mut md = Model::new();
    let sym_v = |md: &mut Model, name: &str| md.symmetric(name, n);
    let Pv = sym_v(&mut md, "P");
    let Sv = sym_v(&mut md, "S");
    let Rv = sym_v(&mut md, "R");
    let tv: Vec<(Var, Var, Var)> = (0..lp.delayed.len())
        .map(|j| (md.symmetric(&format!("S{j}"), n), md.symmetric(&format!("R{j}"), n), md.full(&format!("S12_{j}"), n, n)))
        .collect();
    let av: Vec<(Var, Var)> = (0..own_anchors(lp).len())
        .map(|a| (md.symmetric(&format!("Sa{a}"), n), md.symmetric(&format!("Ra{a}"), n)))
        .collect();
    let P2v = md.full("P2", n, n);
    let P3v = md.full("P3", n, n);
    let epsv = md.scalar("eps");
    let nuv: Vec<Var> = (0..lp.uncertain.len()).map(|c| md.scalar(&format!("nu{c}"))).collect();
    let gv: Vec<Var> = (0..lp.disturbances.len()).map(|i| md.scalar(&format!("gamma{i}"))).collect();
    let un = Unknowns {
        P: Pv.expr(), S: Sv.expr(), R: Rv.expr(),
        terms: tv.iter().map(|(a, b, c)| (a.expr(), b.expr(), c.expr())).collect(),
        anchors: av.iter().map(|(a, b)| (a.expr(), b.expr())).collect(),
        P2: P2v.expr(), P3: P3v.expr(), eps: epsv.expr(),
        nu: nuv.iter().map(Var::expr).collect(), gamma: gv.iter().map(Var::expr).collect(),
    };
    let tiny = 1e-9;
    md.neg_def(psi(lp, alpha, rel * DESIGN_FACTOR, &un), tiny);
    for e in [&un.S, &un.R] {
        md.pos_def(e.clone(), tiny);
    }
    for (Sa, Ra) in &un.anchors {
        md.pos_def(Sa.clone(), tiny);
        md.pos_def(Ra.clone(), tiny);
    }
    for (Sj, Rj, S12) in &un.terms {
        md.pos_def(Sj.clone(), tiny);
        md.pos_def(Rj.clone(), tiny);
        md.psd(Expr::sym_blocks(&[vec![Some(Rj.clone()), Some(S12.clone())], vec![None, Some(Rj.clone())]]));
    }
    md.pos_def(un.eps.clone(), 0.0);
    for g in un.nu.iter().chain(&un.gamma) {
        md.pos_def(g.clone(), 0.0);
    }
    let bounded = |md: &mut Model| {
        md.pos_def(un.P.clone(), tiny);
        // Σ γᵢ w̄ᵢ² ≤ 2α: the level c = 1
        let mut budget = Expr::identity(1, 2.0 * alpha);
        for (g, w) in un.gamma.iter().zip(&lp.disturbances) {
            budget = budget - g.clone() * (w.bound * w.bound);
        }
        md.psd(budget);
        md.scalar("sigma")
    };
    // the coordinate zᵢ = eᵢᵀ T z̃
    let unit = |i: usize| Expr::constant(&T.rows(i, 1).into_owned());
    match goal {
        Goal::Feasible => md.pos_def(un.P.clone(), 1.0),
        Goal::Bound { index } => {
            // σ ≥ eᵢᵀ P⁻¹ eᵢ by [σ, eᵢᵀ; eᵢ, P] ⪰ 0
            let s = bounded(&mut md);
            md.psd(Expr::sym_blocks(&[vec![Some(s.expr()), Some(unit(*index))], vec![None, Some(un.P.clone())]]));
            md.minimize(s.expr());
        }
        Goal::Region { radii } => {
            let s = bounded(&mut md);
            for (i, r) in radii.iter().enumerate().filter(|(_, r)| r.is_finite()) {
                md.psd(Expr::sym_blocks(&[vec![Some(s.times(&DMatrix::from_element(1, 1, r * r))), Some(unit(i))], vec![None, Some(un.P.clone())]]));
            }
            md.minimize(s.expr());
        }
    }
    let sol = md.solve(solver)?;
    // a solve that stopped short (numerical errors, no progress, the iteration limit) may still
    // have reached a point that satisfies the LMI: its iterate is verified like any other, and
    // only where that fails is it a solve that did not conclude
    let stopped = matches!(sol.status, SolveStatus::Inaccurate);
    if !stopped && !sol.status.is_solved() {
        return Ok(Attempt::None);
    }
    let refused = if stopped { Attempt::Inaccurate } else { Attempt::None };
    if stopped && !sol.x.iter().all(|x| x.is_finite()) {
        return Ok(refused);
    }
    let v = |x: &Var| sol.value(x);
    let symv = |x: &Var| sym(&sol.value(x));
    // back to z: every matrix of the functional and the multipliers P2, P3 by the congruence T⁻¹
    let back = |M: DMatrix<f64>| Ti.transpose() * M * &Ti;
    let sback = |M: DMatrix<f64>| sym(&back(M));
    let lp = lp_orig;
    let mut cert = Certificate {
        alpha,
        P: sback(symv(&Pv)), S: sback(symv(&Sv)), R: sback(symv(&Rv)),
        terms: tv.iter().map(|(a, b, c)| (sback(symv(a)), sback(symv(b)), back(v(c)))).collect(),
        anchors: av.iter().map(|(a, b)| (sback(symv(a)), sback(symv(b)))).collect(),
        P2: back(v(&P2v)), P3: back(v(&P3v)), eps: sol.scalar(&epsv),
        nu: nuv.iter().map(|x| sol.scalar(x)).collect(),
        gamma: gv.iter().map(|x| sol.scalar(x)).collect(),
    };
    // the solver's tiny negative multipliers are rounded up to 0 (a larger multiplier only
    // loosens nothing: each is checked in verify)
    for g in cert.gamma.iter_mut().chain(cert.nu.iter_mut()) {
        *g = g.max(0.0);
    }
    let found = verify(lp, &cert, rel)?;
    let Some(rho) = found else { return Ok(refused) };
    let level: f64 = cert.gamma.iter().zip(&lp.disturbances).map(|(g, w)| g * w.bound * w.bound).sum::<f64>()
        / if alpha > 0.0 { 2.0 * alpha } else { f64::NAN };
    let bounds = if level.is_finite() && level > 0.0 {
        match crate::linalg::spd_inverse(&cert.P) {
            Some(Pi) => (0..n).map(|i| (level * Pi[(i, i)]).sqrt()).collect(),
            None => return Ok(Attempt::None),
        }
    } else {
        Vec::new()
    };
    let rows = crate::linalg::to_rows;
    Ok(Attempt::Found(LoopCertificate {
        alpha,
        P: rows(&cert.P), S: rows(&cert.S), R: rows(&cert.R),
        delay_terms: cert.terms.iter().map(|(a, b, c)| [rows(a), rows(b), rows(c)]).collect(),
        anchor_terms: cert.anchors.iter().map(|(a, b)| [rows(a), rows(b)]).collect(),
        P2: rows(&cert.P2), P3: rows(&cert.P3),
        epsilon: cert.eps, nu: cert.nu.clone(), gamma: cert.gamma.clone(),
        relative_margin: rel, margin_found: rho,
        level: if level.is_finite() { level } else { 0.0 },
        bounds,
        iterations: sol.iterations,
    }))
}

/// A change of coordinates `z = T z̃` after which the loop's natural Lyapunov matrix is `I`: `T =
/// L⁻ᵀ` with `P₀ = L Lᵀ` solving `A₀ᵀP₀ + P₀A₀ = −I` for the loop with its delays at 0 (`A₀ = A +
/// A1 + Σ Aⱼ`, else without `A1`), scaled to `‖T‖ = 1`; the identity when neither is stable.
fn precondition(lp: &Loop) -> DMatrix<f64> {
    let n = lp.n();
    let sum_delayed = lp.delayed.iter().fold(lp.A.clone(), |acc, d| acc + &d.A);
    for A0 in [&sum_delayed + &lp.A1, sum_delayed] {
        if let Some(P0) = lyapunov(&A0) {
            if let Some(ch) = sym(&P0).cholesky() {
                if let Some(Li) = ch.l().try_inverse() {
                    let T = Li.transpose();
                    let s = crate::linalg::norm2(&T);
                    if s.is_finite() && s > 0.0 {
                        return T / s;
                    }
                }
            }
        }
    }
    DMatrix::identity(n, n)
}

/// `P` with `AᵀP + PA = −I` when `A` is stable (by the Kronecker form; `n ≤ 16` here), else None.
fn lyapunov(A: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = A.nrows();
    let I = DMatrix::<f64>::identity(n, n);
    let K = I.kronecker(&A.transpose()) + A.transpose().kronecker(&I);
    let rhs = nalgebra::DVector::from_iterator(n * n, (-&I).iter().copied());
    let x = K.lu().solve(&rhs)?;
    let P = DMatrix::from_column_slice(n, n, x.as_slice());
    (all_finite(&P) && min_eig(&sym(&P)) > 0.0).then_some(P)
}

/// The loop in the coordinates `z = T z̃` (`Ti = T⁻¹`).
fn transformed(lp: &Loop, T: &DMatrix<f64>, Ti: &DMatrix<f64>) -> Loop {
    let sim = |M: &DMatrix<f64>| Ti * M * T;
    Loop {
        A: sim(&lp.A),
        A1: sim(&lp.A1),
        tau: lp.tau,
        delayed: lp.delayed.iter().map(|d| Delayed { A: sim(&d.A), h: d.h, lower: d.lower }).collect(),
        G: Ti * &lp.G,
        L: &lp.L * T,
        uncertain: lp.uncertain.iter().map(|u| Uncertain { D: Ti * &u.D, E: u.E.iter().map(|e| e.as_ref().map(|e| e * T)).collect() }).collect(),
        disturbances: lp.disturbances.iter().map(|w| Disturbance { B: Ti * &w.B, bound: w.bound }).collect(),
    }
}

/// The numbers of a certificate.
#[derive(Debug, Clone)]
pub struct Certificate {
    pub alpha: f64,
    pub P: DMatrix<f64>,
    pub S: DMatrix<f64>,
    pub R: DMatrix<f64>,
    pub terms: Vec<(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)>,
    /// `(Sₐ, Rₐ)` per own anchor (see [`Delayed`]).
    pub anchors: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    pub P2: DMatrix<f64>,
    pub P3: DMatrix<f64>,
    pub eps: f64,
    pub nu: Vec<f64>,
    pub gamma: Vec<f64>,
}

/// Rebuild `Ψ` from the matrices of `c` and check it: `Ψ ⪯ −ρ D` with `ρ ≥ rel` (`D` of
/// [`psi`]; the uncertainty's Schur rows are scaled by their `ν`), the couplings
/// `[Rⱼ, S12ⱼ; *, Rⱼ] ⪰ 0`, and `P, S, R, Sⱼ, Rⱼ ≻ 0`, `ε, νᵢ, γᵢ ≥ 0`. Returns `Some(ρ)` when
/// all hold.
pub fn verify(lp: &Loop, c: &Certificate, rel: f64) -> Result<Option<f64>> {
    lp.check()?;
    let n = lp.n();
    let k = |M: &DMatrix<f64>| Expr::constant(M);
    let un = Unknowns {
        P: k(&c.P), S: k(&c.S), R: k(&c.R),
        terms: c.terms.iter().map(|(a, b, s)| (k(a), k(b), k(s))).collect(),
        anchors: c.anchors.iter().map(|(a, b)| (k(a), k(b))).collect(),
        P2: k(&c.P2), P3: k(&c.P3), eps: Expr::identity(1, c.eps),
        nu: c.nu.iter().map(|&v| Expr::identity(1, v)).collect(),
        gamma: c.gamma.iter().map(|&v| Expr::identity(1, v)).collect(),
    };
    if c.terms.len() != lp.delayed.len() || c.anchors.len() != own_anchors(lp).len() || c.nu.len() != lp.uncertain.len() || c.gamma.len() != lp.disturbances.len() {
        return Err(Error::invalid("certificate", "does not match the loop's terms"));
    }
    if !(c.eps >= 0.0) || c.nu.iter().chain(&c.gamma).any(|v| !(*v >= 0.0)) {
        return Ok(None);
    }
    let M = psi(lp, c.alpha, 0.0, &un).value(&[]);
    if !all_finite(&M) {
        return Ok(None);
    }
    // D = diag(P, …, P, εI, γᵢI, νᵢI): T = diag(L⁻¹, …, ε^{−1/2}, …) with P = L Lᵀ
    let Some(ch) = c.P.clone().cholesky() else { return Ok(None) };
    let Some(Linv) = ch.l().try_inverse() else { return Ok(None) };
    let size = M.nrows();
    let nb = Layout::of(lp).states(lp);
    let mut T = DMatrix::zeros(size, size);
    for b in 0..nb {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Linv);
    }
    let mut at = nb * n;
    let scal = |T: &mut DMatrix<f64>, at: &mut usize, len: usize, s: f64| {
        for i in *at..*at + len {
            T[(i, i)] = if s > 0.0 { 1.0 / s.sqrt() } else { 0.0 };
        }
        *at += len;
    };
    scal(&mut T, &mut at, lp.G.ncols(), c.eps);
    for (w, g) in lp.disturbances.iter().zip(&c.gamma) {
        scal(&mut T, &mut at, w.B.ncols(), *g);
    }
    for (un_, nu) in lp.uncertain.iter().zip(&c.nu) {
        scal(&mut T, &mut at, un_.D.ncols(), *nu);
    }
    // a block whose weight is 0 must itself vanish (ε = 0 with G ≠ 0 is no certificate): keep
    // its rows unscaled there, so any coupling through it shows in the eigenvalues
    for i in nb * n..size {
        if T[(i, i)] == 0.0 {
            T[(i, i)] = 1.0;
        }
    }
    let Ms = &T * &M * T.transpose();
    let rho = -crate::linalg::max_eig(&sym(&Ms));
    let mut ok = rho >= rel && rho > 0.0;
    let pd = |M: &DMatrix<f64>| min_eig(&sym(M)) > 0.0;
    ok &= pd(&c.P) && pd(&c.S) && pd(&c.R);
    for (Sa, Ra) in &c.anchors {
        ok &= pd(Sa) && pd(Ra);
    }
    for (Sj, Rj, S12) in &c.terms {
        ok &= pd(Sj) && pd(Rj);
        let mut C = DMatrix::zeros(2 * n, 2 * n);
        C.view_mut((0, 0), (n, n)).copy_from(Rj);
        C.view_mut((n, n), (n, n)).copy_from(Rj);
        C.view_mut((0, n), (n, n)).copy_from(S12);
        C.view_mut((n, 0), (n, n)).copy_from(&S12.transpose());
        ok &= min_eig(&sym(&C)) >= -1e-12 * crate::linalg::norm2(&C);
    }
    Ok(if ok { Some(rho) } else { None })
}

/// The largest `h` in `[0, upper]` (to `resolution`) for which `build(h)` has a certificate,
/// by doubling from `resolution` and bisection; `None` when `build(0)` has none.
pub fn max_delay(build: impl Fn(f64) -> Loop, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<Option<(f64, LoopCertificate)>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    if !(resolution.is_finite() && resolution > 0.0 && resolution < upper) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and below upper"));
    }
    let probe = |h: f64| certify(&build(h), 0.0, rel, Goal::Feasible, solver);
    let Some(c0) = probe(0.0)? else { return Ok(None) };
    let (mut lo, mut best) = (0.0, c0);
    let mut hi = resolution;
    loop {
        crate::limits::check()?;
        match probe(hi)? {
            Some(c) => {
                lo = hi;
                best = c;
                if hi >= upper {
                    return Ok(Some((lo, best)));
                }
                hi = (2.0 * hi).min(upper);
            }
            None => break,
        }
    }
    while hi - lo > resolution {
        crate::limits::check()?;
        let mid = 0.5 * (lo + hi);
        match probe(mid)? {
            Some(c) => {
                lo = mid;
                best = c;
            }
            None => hi = mid,
        }
    }
    Ok(Some((lo, best)))
}

/// The loop of plant (1) under `u(t) = F x(t − h(t))`, `0 ≤ h(t) ≤ h̄` (the sampled loop with
/// ideal sensors: the sample-and-hold, latency and delays in `h̄`), with the system's uncertainty (`ΔB` acting on the delayed input `F x(t − h)`).
pub fn gain_loop(sys: &crate::system::System, F: &DMatrix<f64>, h: f64, disturbances: Vec<Disturbance>) -> Result<Loop> {
    sampled_gain_loop(sys, F, h, &[], 0.0, disturbances)
}

/// [`gain_loop`] with the sampling jitter as the rollout makes it for ideal rate sensors: the
/// positions (state indices `positions`, each rate the next index) read at `tₖ + δₖ`,
/// `0 ≤ δₖ ≤ j`, to first order `x + δₖ Π_p C_r x` with the rates exact, the samples on the
/// nominal grid (`h̄` without the jitter): centred on `j/2` (see [`jitter_terms`]), the law is
/// `B F (I + (j/2) Π_p C_r) x(t − h)` and the norm-bounded `(j/2 · B F Π_p) Δ (C_r x(t − h))`.
pub fn sampled_gain_loop(sys: &crate::system::System, F: &DMatrix<f64>, h: f64, positions: &[usize], jitter: f64, disturbances: Vec<Disturbance>) -> Result<Loop> {
    check_gain(sys, F)?;
    let n = sys.nstates();
    if !(jitter.is_finite() && jitter >= 0.0) {
        return Err(Error::invalid("jitter", "must be finite and >= 0"));
    }
    if jitter > 0.0 {
        crate::estimator::check_positions("positions", positions, n)?;
    }
    let A = sys.A.clone();
    let (Pp, Cr) = if jitter > 0.0 { selections(positions, n) } else { (DMatrix::zeros(n, 0), DMatrix::zeros(0, n)) };
    // what the law reads: x, the positions j/2 late on average
    let Xm = DMatrix::identity(n, n) + &Pp * &Cr * (0.5 * jitter);
    let BF = &sys.B * F * &Xm;
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        uncertain.push(Uncertain { D: u.DA.clone(), E: vec![Some(u.EA.clone()), None] });
    }
    if u.DB.ncols() > 0 {
        uncertain.push(Uncertain { D: u.DB.clone(), E: vec![None, Some(&u.EB * F * &Xm)] });
    }
    if jitter > 0.0 {
        jitter_terms(&mut uncertain, 1, 0, &(&sys.B * F * &Pp), &Cr, 0.5 * jitter, Some((u, &(F * &Pp))));
    }
    let lp = Loop { A, A1: sys.A1.clone(), tau: sys.tau, delayed: vec![Delayed::upto(BF, h)], G: sys.G.clone(), L: sys.L.clone(), uncertain, disturbances };
    lp.check()?;
    Ok(lp)
}

/// `Π_p` (n × p, the positions into the state) and `C_r` (p × n, the positions' rates, each the
/// next state) of the measured positions.
fn selections(positions: &[usize], n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let p = positions.len();
    let (mut Pp, mut Cr) = (DMatrix::zeros(n, p), DMatrix::zeros(p, n));
    for (j, &i) in positions.iter().enumerate() {
        Pp[(i, j)] = 1.0;
        Cr[(j, i + 1)] = 1.0;
    }
    (Pp, Cr)
}

/// The sampling jitter on one measured term of a loop with `ndelays` delayed terms. Angles read
/// at `tₖ + δₖ`, `0 ≤ δₖ ≤ j` (a sample is taken late, never early: the rollout's `U[0, j]`), are
/// to first order `y + δₖ C_r x` (`C_r` p × nz, the angles' rates), centred:
/// `(C + (j/2) C_r) x + εₖ C_r x`, `|εₖ| ≤ r = j/2`. The loops put the centre into their nominal
/// matrices; this adds the rest: the term `N y(t − h_k)` (delay index `k`, `N` nz × p) carries
/// the norm-bounded `(r N) Δ (C_r z(t − h_k))`, `Δ = εₖ/r`. For the law's term,
/// `law = (uncertainty, K)` with `K` (m × p) the coefficient of `y` in `u`: the uncertain input
/// matrix `B + D_B Δ_B E_B` adds the cross term `D_B Δ_B E_B K εₖ C_r x =
/// (r D_B) Δ' (E_B K C_r z(t − h_k))`, `Δ' = Δ_B εₖ/r` (`‖Δ'‖ ≤ 1`, `εₖ` a scalar). Each
/// uncertainty gets its own multiplier: the certificate treats `Δ`, `Δ'` and `Δ_B` as independent.
fn jitter_terms(uncertain: &mut Vec<Uncertain>, ndelays: usize, k: usize, N: &DMatrix<f64>, Cr: &DMatrix<f64>, r: f64, law: Option<(&crate::system::Uncertainty, &DMatrix<f64>)>) {
    let nz = N.nrows();
    let wide = |M: DMatrix<f64>| {
        let mut Z = DMatrix::zeros(M.nrows(), nz);
        Z.view_mut((0, 0), M.shape()).copy_from(&M);
        Z
    };
    let at = |E: DMatrix<f64>| {
        let mut Es = vec![None; ndelays + 1];
        Es[k + 1] = Some(E);
        Es
    };
    let Crz = wide(Cr.clone());
    uncertain.push(Uncertain { D: N * r, E: at(Crz.clone()) });
    if let Some((u, K)) = law {
        if u.DB.ncols() > 0 {
            let mut D = DMatrix::zeros(nz, u.DB.ncols());
            D.view_mut((0, 0), u.DB.shape()).copy_from(&(&u.DB * r));
            uncertain.push(Uncertain { D, E: at(&u.EB * K * &Crz) });
        }
    }
}

fn check_gain(sys: &crate::system::System, F: &DMatrix<f64>) -> Result<()> {
    crate::linalg::check_matrix("F", F, sys.ninputs(), sys.nstates())
}

/// Timing of a sampled loop: the delay bounds its signals see (seconds).
#[derive(Debug, Clone, Copy)]
pub struct Sampling {
    /// Control period `T`.
    pub period: f64,
    /// Bound on the sampling jitter.
    pub jitter: f64,
    /// Measurement delay `d_m`.
    pub measurement: f64,
    /// Latency plus actuation delay `ℓ + d_a` (from the sample to the output's first instant).
    pub output: f64,
    /// The actuation delay `d_a` alone (a part of `output`): how late the input the loop sent
    /// reaches an observer that is fed it (the Kalman filter's `uₖ₋₁` is the input sent at the
    /// previous step, the law's output `d_a` before). Ignored by the loops without such an input.
    pub actuation: f64,
    /// How much longer the actuation delay may be: any value in `[actuation, actuation + spread]`
    /// (a delay not known exactly, or the extra delay of a margin search, which must cover every
    /// value below the one it tries). The law's output bound grows by it, and the interval of the
    /// input fed to an observer widens by it.
    pub spread: f64,
}

/// The loop of plant (1) with positions `y = C_p x` measured (state indices `positions`, each
/// rate the next index) and the rates by the filtered difference of [`crate::estimator`], cut-off
/// `ω` (rad/s), augmented with the filter's state (`z = [x; ξ]`, derived in
/// `docs/loop-analysis.md`): the discrete filter is exactly the zero-order-hold equivalent of
/// `ξ̇ = −ω ξ + ω y`, `v = κ (y − ξ)`, `κ = (1 − e^{−ωT})/T`, so
/// ```text
/// ẋ = A x + A1 x_τ + B K_y C_p x(t − h₁) − B K_ξ ξ(t − h₂) + G ψ,    ξ̇ = −ω ξ + ω C_p x(t − h₃),
/// K_y = F Π_p + κ F Π_v,  K_ξ = κ F Π_v,
/// h₁ ≤ d_m + ℓ + d_a + s + T,   h₂ ≤ ℓ + d_a + s + T,   h₃ ≤ d_m + T,
/// ```
/// (samples on the nominal grid; the jitter as in [`observer_loop`], `C_p + (j/2) C_r` in place
/// of `C_p` and a norm-bounded error `εₖ C_r x`, `|εₖ| ≤ j/2`, of each measured angle, and its
/// cross term with `ΔB`; `s` the sampling's `spread`)
/// with `h₁ = h₂ + d_m` (one sample feeds both terms of the law): without a measurement delay
/// they are one delay on `z`, which the certificate then need not treat as independent.
pub fn filtered_loop(sys: &crate::system::System, F: &DMatrix<f64>, positions: &[usize], omega: f64, s: Sampling, disturbances: Vec<Disturbance>) -> Result<Loop> {
    let n = sys.nstates();
    check_gain(sys, F)?;
    crate::estimator::check_positions("positions", positions, n)?;
    if !(omega.is_finite() && omega > 0.0) {
        return Err(Error::invalid("omega", "must be finite and > 0"));
    }
    check_sampling(&s)?;
    let p = positions.len();
    let nz = n + p;
    let (Pp, Cr) = selections(positions, n);
    let Cp = Pp.transpose();
    let Pv = Cr.transpose();
    let kappa = (1.0 - (-omega * s.period).exp()) / s.period;
    let Ky = F * &Pp + F * &Pv * kappa;
    let Kx = F * &Pv * kappa;
    let top = |M: &DMatrix<f64>, rows: usize, cols: usize, r0: usize, c0: usize| {
        let mut Z = DMatrix::zeros(rows, cols);
        Z.view_mut((r0, c0), M.shape()).copy_from(M);
        Z
    };
    let mut A = top(&sys.A, nz, nz, 0, 0);
    for j in 0..p {
        A[(n + j, n + j)] = -omega;
    }
    let A1 = top(&sys.A1, nz, nz, 0, 0);
    // the samples on the nominal grid; the jitter is the rollout's first-order angle error: the
    // angles read j/2 late on average (Cm), the rest an uncertainty below
    let full = s.period;
    let Cm = &Cp + &Cr * (0.5 * s.jitter);
    let out_x = top(&(&sys.B * &Ky * &Cm), nz, nz, 0, 0);
    let out_xi = top(&(-(&sys.B * &Kx)), nz, nz, 0, n);
    let input = Delayed::upto(top(&(&Cm * omega), nz, nz, n, 0), s.measurement + full);
    // the law's two terms come from one sample: one delay on z when the measurement is not
    // delayed, the x-part delayed by d_m more otherwise
    let shared = s.measurement == 0.0;
    let output = s.output + s.spread;
    let delayed = if shared {
        vec![Delayed::upto(&out_x + &out_xi, output + full), input]
    } else {
        vec![Delayed::upto(out_x, s.measurement + output + full), Delayed::upto(out_xi, output + full), input]
    };
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        uncertain.push(Uncertain { D: top(&u.DA, nz, u.DA.ncols(), 0, 0), E: std::iter::once(Some(top(&u.EA, u.EA.nrows(), nz, 0, 0))).chain(std::iter::repeat(None).take(if shared { 2 } else { 3 })).collect() });
    }
    if u.DB.ncols() > 0 {
        let l = u.EB.nrows();
        uncertain.push(Uncertain {
            D: top(&u.DB, nz, u.DB.ncols(), 0, 0),
            E: if shared {
                vec![None, Some(top(&(&u.EB * &Ky * &Cm), l, nz, 0, 0) + top(&(-(&u.EB * &Kx)), l, nz, 0, n)), None]
            } else {
                vec![None, Some(top(&(&u.EB * &Ky * &Cm), l, nz, 0, 0)), Some(top(&(-(&u.EB * &Kx)), l, nz, 0, n)), None]
            },
        });
    }
    if s.jitter > 0.0 {
        // each angle read as at tₖ + δₖ: the law's y term (index 0, with its ΔB cross term) and
        // the filter's input (the last delay)
        let k_in = delayed.len() - 1;
        jitter_terms(&mut uncertain, delayed.len(), 0, &top(&(&sys.B * &Ky), nz, p, 0, 0), &Cr, 0.5 * s.jitter, Some((u, &Ky)));
        jitter_terms(&mut uncertain, delayed.len(), k_in, &top(&(DMatrix::identity(p, p) * omega), nz, p, n, 0), &Cr, 0.5 * s.jitter, None);
    }
    let disturbances = disturbances.into_iter().map(|w| Disturbance { B: top(&w.B, nz, w.B.ncols(), 0, 0), bound: w.bound }).collect();
    let lp = Loop { A, A1, tau: sys.tau, delayed, G: top(&sys.G, nz, sys.G.ncols(), 0, 0), L: top(&sys.L, sys.L.nrows(), nz, 0, 0), uncertain, disturbances };
    lp.check()?;
    Ok(lp)
}

/// A discrete observer in the current-estimator form of [`crate::estimator`]:
/// `x̂ₖ = (I − KC)(Φ x̂ₖ₋₁ + Γ uₖ₋₁ + Γ_d x̂ₖ₋₁₋d) + K yₖ`, `yₖ = C x(tₖ − d_m)`.
#[derive(Debug, Clone)]
pub struct Observer {
    pub Phi: DMatrix<f64>,
    pub Gamma: DMatrix<f64>,
    pub Gd: DMatrix<f64>,
    pub C: DMatrix<f64>,
    pub K: DMatrix<f64>,
    /// `d`, control periods.
    pub delay: usize,
}

/// The loop of plant (1) through the observer `ob` (the Kalman filter of the scenarios), the law
/// `uₖ = F x̂ₖ` held from `tₖ + ℓ + d_a` on, augmented with the observer's state (`z = [x; ξ]`,
/// derived in `docs/loop-analysis.md`). With `x̄ₖ = x̂ₖ − K yₖ` the observer is the proper map
/// `x̄ₖ = Φₑ x̄ₖ₋₁ + (I − KC)(Φ K yₖ₋₁ + Γ uₖ₋₁ + Γ_d (x̄ₖ₋₁₋d + K yₖ₋₁₋d))`, `Φₑ = (I − KC)Φ`,
/// which is exactly the zero-order-hold equivalent, at the period `T`, of
/// `ξ̇ = M ξ + W⁻¹(I − KC)(Φ K y_h + Γ u_h + Γ_d (ξ + K y)_{h,d})` with `M = log(Φₑ)/T` and
/// `W = ∫₀ᵀ e^{Ms} ds = M⁻¹(Φₑ − I)`: `ξ(tₖ) = x̄ₖ`. The samples are on the nominal grid
/// `tₖ = kT`; the held signals are delays: the last sample `≤ T` back (`+ d_m` for the measured
/// part), the input the observer is fed (the one *sent* at the previous step, `d_a` older than the
/// law's) in `[d_a, d_a + s + T]` (`s` the sampling's `spread`), the observer's delayed term in
/// `[dT, dT + T]` (interval delays), the law's output `≤ ℓ + d_a + s + T`. The sampling jitter is what the rollout makes of it: each
/// measured angle read as at `tₖ + δₖ`, `0 ≤ δₖ ≤ j`, to first order `yₖ = (C + δₖ C_r) x(tₖ)`
/// (`C_r` the rates of the measured positions, each position's rate the next state), centred:
/// `C + (j/2) C_r` in the loop's matrices and a norm-bounded uncertainty of radius `j/2` on every
/// measured term, one per sample, and on the law's its cross term with `ΔB` ([`jitter_terms`]). An observer whose error map
/// has a real eigenvalue `≤ 0` has no real logarithm, hence no such equivalent: an error naming it.
pub fn observer_loop(sys: &crate::system::System, F: &DMatrix<f64>, ob: &Observer, s: Sampling, disturbances: Vec<Disturbance>) -> Result<Loop> {
    let (n, m) = (sys.nstates(), sys.ninputs());
    check_gain(sys, F)?;
    check_sampling(&s)?;
    if !(s.actuation <= s.output) {
        return Err(Error::invalid("actuation", "must be <= output (it is a part of the output delay)"));
    }
    let p = ob.C.nrows();
    crate::estimator::check_observer(&ob.Phi, &ob.Gamma, &ob.Gd, &ob.C, &ob.K, n, m)?;
    if p == 0 {
        return Err(Error::invalid("C", "must have at least one row"));
    }
    // the rates of the measured positions (the jitter's first-order term; needed with jitter only)
    let mut Cr = DMatrix::zeros(p, n);
    for r in 0..p {
        for c in 0..n {
            if ob.C[(r, c)] != 0.0 && s.jitter > 0.0 {
                if c + 1 >= n {
                    return Err(Error::invalid("C", "measures the last state, which has no rate after it (the jitter's term)"));
                }
                Cr[(r, c + 1)] = ob.C[(r, c)];
            }
        }
    }
    let T = s.period;
    let I = DMatrix::<f64>::identity(n, n);
    // d = 0: the delayed term is the last estimate itself
    let (Phi, Gd) = if ob.delay == 0 { (&ob.Phi + &ob.Gd, DMatrix::zeros(n, n)) } else { (ob.Phi.clone(), ob.Gd.clone()) };
    let E = &I - &ob.K * &ob.C;
    let Phie = &E * &Phi;
    let logm = crate::linalg::logm(&Phie).ok_or_else(|| {
        Error::invalid("K", "the observer's error map (I - KC) Phi has a real eigenvalue <= 0: no continuous-time equivalent, no certificate of this loop")
    })?;
    let M = logm / T;
    let Winv = (&Phie - &I)
        .try_inverse()
        .map(|X| X * &M)
        .ok_or_else(|| Error::invalid("K", "the observer's error map (I - KC) Phi has an eigenvalue 1 (an undetected mode)"))?;
    let Jy = &Winv * &E * &Phi * &ob.K;
    let Ju = &Winv * &E * &ob.Gamma;
    let Jdx = &Winv * &E * &Gd;
    let Jdy = &Jdx * &ob.K;
    let nz = 2 * n;
    let place = |blocks: &[(&DMatrix<f64>, usize, usize)], rows: usize, cols: usize| {
        let mut Z = DMatrix::zeros(rows, cols);
        for (M, r0, c0) in blocks {
            Z.view_mut((*r0, *c0), M.shape()).copy_from(M);
        }
        Z
    };
    let (C, K) = (&ob.C, &ob.K);
    let dT = ob.delay as f64 * T;
    let (dm, da) = (s.measurement, s.actuation);
    // each term: its matrix on x (through y = C x) and on ξ, the sample it comes from (its delay
    // interval without d_m) and the coefficient of y in it (nz × p: the jitter acts there)
    struct Term {
        yx: DMatrix<f64>,
        xi: DMatrix<f64>,
        lower: f64,
        upper: f64,
        law: bool,
    }
    let mut terms = vec![
        // the law u = F ξ(tₖ) + F K yₖ, held from tₖ + ℓ + d_a
        Term { yx: place(&[(&(&sys.B * F * K), 0, 0)], nz, p), xi: place(&[(&(&sys.B * F), 0, n)], nz, nz), lower: 0.0, upper: s.output + s.spread + T, law: true },
        // the observer's last sample: yₖ₋₁ and x̄ₖ₋₁ (and the input it is fed, when no older)
        Term { yx: place(&[(&Jy, n, 0)], nz, p), xi: DMatrix::zeros(nz, nz), lower: 0.0, upper: T, law: false },
    ];
    // the input the observer is fed: the law's, d_a older (F x̂ of the sample d_a back; d_a
    // anything up to d_a + spread)
    let fed = Term { yx: place(&[(&(&Ju * F * K), n, 0)], nz, p), xi: place(&[(&(&Ju * F), n, n)], nz, nz), lower: da, upper: da + s.spread + T, law: false };
    if da == 0.0 && s.spread == 0.0 {
        terms[1].yx += &fed.yx;
        terms[1].xi += &fed.xi;
    } else {
        terms.push(fed);
    }
    if ob.delay > 0 {
        terms.push(Term { yx: place(&[(&Jdy, n, 0)], nz, p), xi: place(&[(&Jdx, n, n)], nz, nz), lower: dT, upper: dT + T, law: false });
    }
    // one delay per term when the measurement is not delayed (the x and ξ parts of one sample
    // share it), two otherwise; the jitter's uncertainty on the measured part
    let delay_of = |lower: f64, upper: f64, A: DMatrix<f64>| if lower == 0.0 { Delayed::upto(A, upper) } else { Delayed::within(A, lower, upper) };
    let mut delayed = Vec::new();
    let mut measured = Vec::new(); // (delay index, coefficient of y, of y in u for the law's)
    let mut law = Vec::new(); // (delay index, coefficient of x, of ξ) in u, for ΔB
    // the angles read j/2 late on average: C + (j/2) C_r (the rest an uncertainty below)
    let Cm = C + &Cr * (0.5 * s.jitter);
    let (ux, uxi) = (F * K * &Cm, F.clone());
    for t in terms {
        let ax = place(&[(&(&t.yx * &Cm), 0, 0)], nz, nz);
        if dm == 0.0 {
            let j = delayed.len();
            delayed.push(delay_of(t.lower, t.upper, &ax + &t.xi));
            measured.push((j, t.yx.clone(), t.law));
            if t.law {
                law.push((j, ux.clone(), uxi.clone()));
            }
        } else {
            let j = delayed.len();
            delayed.push(delay_of(t.lower + dm, t.upper + dm, ax));
            measured.push((j, t.yx.clone(), t.law));
            delayed.push(delay_of(t.lower, t.upper, t.xi));
            if t.law {
                law.push((j, ux.clone(), DMatrix::zeros(m, n)));
                law.push((j + 1, DMatrix::zeros(m, n), uxi.clone()));
            }
        }
    }
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        let mut Es = vec![None; delayed.len() + 1];
        Es[0] = Some(place(&[(&u.EA, 0, 0)], u.EA.nrows(), nz));
        uncertain.push(Uncertain { D: place(&[(&u.DA, 0, 0)], nz, u.DA.ncols()), E: Es });
    }
    if u.DB.ncols() > 0 {
        let l = u.EB.nrows();
        let mut Es = vec![None; delayed.len() + 1];
        for (j, Kx, Kxi) in &law {
            Es[j + 1] = Some(place(&[(&(&u.EB * Kx), 0, 0), (&(&u.EB * Kxi), 0, n)], l, nz));
        }
        uncertain.push(Uncertain { D: place(&[(&u.DB, 0, 0)], nz, u.DB.ncols()), E: Es });
    }
    if s.jitter > 0.0 {
        // yₖ = (C + (j/2) C_r) x + εₖ C_r x on every measured term, the law's with its ΔB cross term
        let FK = F * K;
        for (j, N, is_law) in &measured {
            jitter_terms(&mut uncertain, delayed.len(), *j, N, &Cr, 0.5 * s.jitter, is_law.then_some((u, &FK)));
        }
    }
    let disturbances = disturbances.into_iter().map(|w| Disturbance { B: place(&[(&w.B, 0, 0)], nz, w.B.ncols()), bound: w.bound }).collect();
    let lp = Loop {
        A: place(&[(&sys.A, 0, 0), (&M, n, n)], nz, nz),
        A1: place(&[(&sys.A1, 0, 0)], nz, nz),
        tau: sys.tau,
        delayed,
        G: place(&[(&sys.G, 0, 0)], nz, sys.G.ncols()),
        L: place(&[(&sys.L, 0, 0)], sys.L.nrows(), nz),
        uncertain,
        disturbances,
    };
    lp.check()?;
    Ok(lp)
}

fn check_sampling(s: &Sampling) -> Result<()> {
    for (field, v, pos) in [("period", s.period, true), ("jitter", s.jitter, false), ("measurement", s.measurement, false), ("output", s.output, false),
        ("actuation", s.actuation, false), ("spread", s.spread, false)] {
        if !(v.is_finite() && (v > 0.0 || (!pos && v == 0.0))) {
            return Err(Error::invalid(field, if pos { "must be finite and > 0" } else { "must be finite and >= 0" }));
        }
    }
    Ok(())
}

/// The spectral abscissa of the loop's linear part with every loop delay constant at its lower
/// end, the middle of its interval and its bound (the plant's at `τ`): a necessary condition that a certificate implies
/// (it covers every constant delay within the bounds), checked independently of the LMI by
/// collocation ([`crate::spectrum::spectrum_multi`]).
pub fn spectral_check(lp: &Loop) -> [f64; 3] {
    [0.0, 0.5, 1.0].map(|f| {
        let mut d: Vec<(DMatrix<f64>, f64)> = vec![(lp.A1.clone(), lp.tau)];
        d.extend(lp.delayed.iter().map(|x| (x.A.clone(), x.lower + f * (x.h - x.lower))));
        crate::spectrum::spectrum_multi(&lp.A, &d, crate::spectrum::DEFAULT_NODES).abscissa
    })
}
