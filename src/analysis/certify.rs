//! Certificates of a loop: [`certify`] solves the LMI for one (in coordinates where the loop is
//! well scaled, with the retries where the solver stops short), [`verify`] checks one by
//! eigenvalues from its matrices alone, and [`max_delay`] searches the largest delay bound with
//! one.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::assembly::{own_anchors, psi, sawtooth_delays, wirtinger_delays, Layout, Order1, Unknowns};
use super::{Delayed, Disturbance, Loop, Uncertain};
use crate::error::{Error, Result};
use crate::linalg::{all_finite, min_eig, sym};
use crate::lmi::{Expr, Model, SolveStatus, SolverSettings, Var};
use crate::synthesis::DESIGN_FACTOR;

/// The matrices of a certificate (symmetric weights, `S12ⱼ` and `P2, P3` full), rows of rows; read
/// back ([`LoopCertificate::certificate`], [`verify_stored`]) it is checked like a fresh one.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// The ultimate bound `c` of `zᵀPz ≤ c` (0 without disturbances); an envelope's `V(0)`.
    pub level: f64,
    /// `√(c (P̂⁻¹)ᵢᵢ)`, the bound on `|zᵢ|` (`P̂ = P` at order 0, [`Certificate::quadratic`];
    /// empty without disturbances or an envelope).
    pub bounds: Vec<f64>,
    pub iterations: u32,
    /// The order of the functional (`docs/loop-analysis.md`): 0, Jensen's inequality on every
    /// delay segment; 1, Wirtinger's on the loop delays that start at 0, with `∫_{t−h̄}^t z` of
    /// each in the functional's quadratic part.
    #[serde(default)]
    pub order: usize,
    /// Order 1: `Q_w` (n × n) per delay from 0, the coupling of `z` and `∫_{t−h̄_w}^t z` in `P̂`.
    #[serde(default)]
    pub Q: Vec<Vec<Vec<f64>>>,
    /// Order 1: the blocks `U_{wk}`, `w ≤ k`, row by row (`U_00, U_01, …, U_11, …`).
    #[serde(default)]
    pub U: Vec<Vec<Vec<f64>>>,
    /// Order 1: the reciprocally convex coupling `X_w` (2n × 2n) per delay from 0.
    #[serde(default)]
    pub X: Vec<Vec<Vec<f64>>>,
    /// The sampled class: the weight `Wₛ ⪰ 0` (n × n) of each sawtooth delay, in order (empty
    /// where every delay is fast-varying).
    #[serde(default)]
    pub W: Vec<Vec<Vec<f64>>>,
}

impl LoopCertificate {
    /// The matrices as a [`Certificate`] of a loop of side `n`, every shape and count checked
    /// (an error naming the field otherwise): the inverse of what [`certify`] writes.
    pub fn certificate(&self, n: usize) -> Result<Certificate> {
        let mat = |field: &str, rows: &Vec<Vec<f64>>| -> Result<DMatrix<f64>> {
            if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                return Err(Error::invalid(format!("certificate.{field}"), format!("must be {n} x {n}")));
            }
            let M = DMatrix::from_fn(n, n, |i, j| rows[i][j]);
            if !all_finite(&M) {
                return Err(Error::NonFinite { field: format!("certificate.{field}") });
            }
            Ok(M)
        };
        let matk = |field: &str, rows: &Vec<Vec<f64>>, k: usize| -> Result<DMatrix<f64>> {
            if rows.len() != k || rows.iter().any(|r| r.len() != k) {
                return Err(Error::invalid(format!("certificate.{field}"), format!("must be {k} x {k}")));
            }
            let M = DMatrix::from_fn(k, k, |i, j| rows[i][j]);
            if !all_finite(&M) {
                return Err(Error::NonFinite { field: format!("certificate.{field}") });
            }
            Ok(M)
        };
        if self.order > 1 {
            return Err(Error::invalid("certificate.order", "must be 0 or 1"));
        }
        let m = self.Q.len();
        if self.order == 0 && (m > 0 || !self.U.is_empty() || !self.X.is_empty()) {
            return Err(Error::invalid("certificate.Q", "order 0 has no Q, U, X"));
        }
        if self.U.len() != m * (m + 1) / 2 || self.X.len() != m {
            return Err(Error::invalid("certificate.U", format!("needs {} blocks U and {m} couplings X for {m} blocks Q", m * (m + 1) / 2)));
        }
        let order1 = if self.order == 1 {
            let Q = self.Q.iter().enumerate().map(|(w, q)| mat(&format!("Q[{w}]"), q)).collect::<Result<Vec<_>>>()?;
            let mut it = self.U.iter().enumerate();
            let mut U = Vec::new();
            for w in 0..m {
                let mut row = Vec::new();
                for _ in w..m {
                    let (i, u) = it.next().expect("counted");
                    row.push(mat(&format!("U[{i}]"), u)?);
                }
                U.push(row);
            }
            let X = self.X.iter().enumerate().map(|(w, x)| matk(&format!("X[{w}]"), x, 2 * n)).collect::<Result<Vec<_>>>()?;
            Some(Order1Matrices { Q, U, X })
        } else {
            None
        };
        let scalar = |field: &str, v: f64| -> Result<f64> {
            if v.is_finite() { Ok(v) } else { Err(Error::NonFinite { field: format!("certificate.{field}") }) }
        };
        Ok(Certificate {
            alpha: scalar("alpha", self.alpha)?,
            P: mat("P", &self.P)?,
            S: mat("S", &self.S)?,
            R: mat("R", &self.R)?,
            terms: self.delay_terms.iter().enumerate()
                .map(|(j, [a, b, c])| Ok((mat(&format!("delay_terms[{j}][0]"), a)?, mat(&format!("delay_terms[{j}][1]"), b)?, mat(&format!("delay_terms[{j}][2]"), c)?)))
                .collect::<Result<_>>()?,
            anchors: self.anchor_terms.iter().enumerate()
                .map(|(a, [x, y])| Ok((mat(&format!("anchor_terms[{a}][0]"), x)?, mat(&format!("anchor_terms[{a}][1]"), y)?)))
                .collect::<Result<_>>()?,
            P2: mat("P2", &self.P2)?,
            P3: mat("P3", &self.P3)?,
            eps: scalar("epsilon", self.epsilon)?,
            nu: self.nu.iter().map(|&v| scalar("nu", v)).collect::<Result<_>>()?,
            gamma: self.gamma.iter().map(|&v| scalar("gamma", v)).collect::<Result<_>>()?,
            order1,
            W: self.W.iter().enumerate().map(|(s, w)| mat(&format!("W[{s}]"), w)).collect::<Result<_>>()?,
        })
    }
}

/// [`verify`] of a stored certificate (read back from JSON, a cache): its matrices rebuilt into
/// `Ψ` of `lp` and checked at the relative margin `rel`, independently of how they were found.
/// `Ok(None)` when it does not hold (a decay rate `α < 0` proves nothing and is refused too);
/// an error when its shapes do not fit the loop.
pub fn verify_stored(lp: &Loop, c: &LoopCertificate, rel: f64) -> Result<Option<f64>> {
    lp.check()?;
    let cert = c.certificate(lp.n())?;
    if !(cert.alpha >= 0.0) {
        return Ok(None);
    }
    verify(lp, &cert, rel)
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
    /// The operating envelope of a start (`docs/loop-analysis.md`, the envelope): with no
    /// disturbance, `V ≤ 1` at the constant initial history `z ≡ initial` (each segment's weight
    /// taken over its whole length from `t`, an upper bound) and the ellipsoid `zᵀPz ≤ 1` as deep
    /// inside the box `|zᵢ| ≤ rᵢ` as it goes: minimise `σ` with `(P⁻¹)ᵢᵢ ≤ σ rᵢ²`. `σ ≤ 1` keeps
    /// the solution from that start inside the box for ever (`zᵀPz ≤ V(t) ≤ V(0) ≤ 1`). At order
    /// 1 the quadratic part is `ζᵀP̂ζ` ([`Certificate::quadratic`]) and the box `(P̂⁻¹)ᵢᵢ ≤ σ rᵢ²`.
    Envelope { radii: Vec<f64>, initial: Vec<f64> },
}

/// Solve for a certificate of `lp` at decay rate `alpha` with the stated relative margin `rel`;
/// `Ok(None)` when the solver finds none or the found one fails [`verify`].
pub fn certify(lp: &Loop, alpha: f64, rel: f64, goal: Goal, solver: SolverSettings) -> Result<Option<LoopCertificate>> {
    certify_order(lp, alpha, rel, goal, solver, 0)
}

/// The largest number of loop delays from 0 that [`certify_order`] takes at order 1 (its LMI
/// holds at each of the `2^m` vertices of their delays).
pub const MAX_ORDER1_DELAYS: usize = 3;

/// The order of the functional from its name in a call (0 Jensen, 1 Wirtinger), checked against
/// the loop: order 1 takes a decay rate of 0, the goal [`Goal::Feasible`] and at most
/// [`MAX_ORDER1_DELAYS`] delays from 0.
fn check_order(lp: &Loop, alpha: f64, goal: &Goal, order: usize) -> Result<()> {
    if order > 1 {
        return Err(Error::invalid("order", "must be 0 (Jensen) or 1 (Wirtinger)"));
    }
    if order == 1 {
        if alpha != 0.0 || !matches!(goal, Goal::Feasible | Goal::Envelope { .. }) {
            return Err(Error::invalid("order", "1 (Wirtinger) certifies stability and envelopes only: alpha = 0 and no ultimate bound (order 0 for those)"));
        }
        let m = wirtinger_delays(lp, 1).len();
        if m > MAX_ORDER1_DELAYS {
            return Err(Error::invalid("order", format!("1 (Wirtinger) takes at most {MAX_ORDER1_DELAYS} loop delays from 0 (2^m vertices); this loop has {m}")));
        }
    }
    Ok(())
}

/// [`certify`] with the functional of `order` (0: Jensen's inequality on every segment; 1:
/// Wirtinger's on the loop delays from 0, `docs/loop-analysis.md`).
pub fn certify_order(lp: &Loop, alpha: f64, rel: f64, goal: Goal, solver: SolverSettings, order: usize) -> Result<Option<LoopCertificate>> {
    lp.check()?;
    check_order(lp, alpha, &goal, order)?;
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
    if let Goal::Region { radii } | Goal::Envelope { radii, .. } = &goal {
        if radii.len() != n || radii.iter().any(|r| !(*r > 0.0)) || radii.iter().all(|r| r.is_infinite()) {
            return Err(Error::invalid("region", format!("must be {n} radii > 0 (inf: free), at least one finite")));
        }
    }
    if let Goal::Envelope { initial, .. } = &goal {
        if initial.len() != n || !initial.iter().all(|v| v.is_finite()) || initial.iter().all(|v| *v == 0.0) {
            return Err(Error::invalid("initial", format!("must be {n} finite numbers, not all 0")));
        }
        if lp.disturbances.iter().any(|w| w.bound != 0.0) {
            return Err(Error::invalid("disturbances", "an envelope is of the undisturbed loop (V decreases): give none"));
        }
    }
    if !matches!(goal, Goal::Feasible | Goal::Envelope { .. }) && (!(alpha > 0.0) || lp.disturbances.iter().all(|w| w.bound == 0.0)) {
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
    let mut a = certify_in(lp, &T, alpha, rel, &goal, solver, order)?;
    // (with the larger regularisation from the start, SolverSettings::analysis, a stop there is
    // final: on the Kalman loops measured, balance's dd at 0 to 34 ms, the original coordinates
    // never finished where those did not, and each try of an LMI that has no certificate costs a
    // whole solve)
    let retry = solver.regularization.is_none_or(|r| r < RETRY_REGULARIZATION);
    if matches!(a, Attempt::Inaccurate) && T != I && retry {
        a = certify_in(lp, &I, alpha, rel, &goal, solver, order)?;
    }
    if matches!(a, Attempt::Inaccurate) && retry {
        a = certify_in(lp, &T, alpha, rel, &goal, SolverSettings { regularization: Some(RETRY_REGULARIZATION), ..solver }, order)?;
    }
    Ok(a.found())
}

/// The least eigenvalue asked of each weight of an envelope certificate ([`Goal::Envelope`]), in
/// the solver's coordinates.
pub const ENVELOPE_FLOOR: f64 = 1e-6;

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

/// The vertices of the order-1 delays: every choice of `h_w ∈ {0, h̄_w}` (one empty vertex at
/// order 0).
fn vertices(lp: &Loop, wirt: &[usize]) -> Vec<Vec<f64>> {
    (0..1usize << wirt.len())
        .map(|bits| wirt.iter().enumerate().map(|(w, &j)| if bits >> w & 1 == 1 { lp.delayed[j].h } else { 0.0 }).collect())
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn certify_in(lp: &Loop, T: &DMatrix<f64>, alpha: f64, rel: f64, goal: &Goal, solver: SolverSettings, order: usize) -> Result<Attempt> {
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
    let wirt = wirtinger_delays(lp, order);
    let m = wirt.len();
    // the order-1 delays have no S12 (their coupling is X): a zero matrix in its place
    let tv: Vec<(Var, Var, Option<Var>)> = (0..lp.delayed.len())
        .map(|j| (md.symmetric(&format!("S{j}"), n), md.symmetric(&format!("R{j}"), n), (!wirt.contains(&j)).then(|| md.full(&format!("S12_{j}"), n, n))))
        .collect();
    let qv: Vec<Var> = (0..m).map(|w| md.full(&format!("Q{w}"), n, n)).collect();
    let uv: Vec<Vec<Var>> = (0..m).map(|w| (w..m).map(|k| if k == w { md.symmetric(&format!("U{w}{k}"), n) } else { md.full(&format!("U{w}{k}"), n, n) }).collect()).collect();
    let xv: Vec<Var> = (0..m).map(|w| md.full(&format!("X{w}"), 2 * n, 2 * n)).collect();
    let wv: Vec<Var> = sawtooth_delays(lp).iter().map(|j| md.symmetric(&format!("W{j}"), n)).collect();
    let s12 = |v: &Option<Var>| v.as_ref().map_or_else(|| Expr::zeros(n, n), Var::expr);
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
        terms: tv.iter().map(|(a, b, c)| (a.expr(), b.expr(), s12(c))).collect(),
        anchors: av.iter().map(|(a, b)| (a.expr(), b.expr())).collect(),
        P2: P2v.expr(), P3: P3v.expr(), eps: epsv.expr(),
        nu: nuv.iter().map(Var::expr).collect(), gamma: gv.iter().map(Var::expr).collect(),
        order1: (order == 1).then(|| Order1 {
            Q: qv.iter().map(Var::expr).collect(),
            U: uv.iter().map(|r| r.iter().map(Var::expr).collect()).collect(),
            X: xv.iter().map(Var::expr).collect(),
        }),
        W: wv.iter().map(Var::expr).collect(),
    };
    // an envelope's objective pulls the weights it does not need (the plant delay's R) to their
    // floor, where round-off would leave them indefinite: its floor is above that round-off
    let tiny = if matches!(goal, Goal::Envelope { .. }) { ENVELOPE_FLOOR } else { 1e-9 };
    for vx in vertices(lp, &wirt) {
        md.neg_def(psi(lp, alpha, rel * DESIGN_FACTOR, &un, &vx), tiny);
    }
    if let Some(o1) = &un.order1 {
        md.pos_def(o1.augmented(&un.P), tiny);
        for (w, &j) in wirt.iter().enumerate() {
            md.psd(Order1::coupling(&un.terms[j].1, &o1.X[w], n));
        }
    }
    for e in [&un.S, &un.R] {
        md.pos_def(e.clone(), tiny);
    }
    for W in &un.W {
        md.psd(W.clone());
    }
    for (Sa, Ra) in &un.anchors {
        md.pos_def(Sa.clone(), tiny);
        md.pos_def(Ra.clone(), tiny);
    }
    for (j, (Sj, Rj, S12)) in un.terms.iter().enumerate() {
        md.pos_def(Sj.clone(), tiny);
        md.pos_def(Rj.clone(), tiny);
        if !wirt.contains(&j) {
            md.psd(Expr::sym_blocks(&[vec![Some(Rj.clone()), Some(S12.clone())], vec![None, Some(Rj.clone())]]));
        }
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
        Goal::Envelope { radii, initial } => {
            md.pos_def(un.P.clone(), tiny);
            // V(φ) ≤ 1 at φ ≡ z₀ (z₀ in the solver's coordinates, z̃₀ = T⁻¹ z₀); at order 1 the
            // quadratic part is ζ₀ᵀP̂ζ₀ with ζ₀ = (z₀, h̄_w z₀, …), each ∫_{t−h̄_w}^t z of the constant
            // history being h̄_w z₀
            let z0 = &Ti * DMatrix::from_column_slice(n, 1, initial);
            let weights = initial_weights(lp);
            // the quadratic part of the functional and its argument at the start
            let (quad, zeta0) = match &un.order1 {
                Some(o1) => (o1.augmented(&un.P), augmented_start(lp, &wirt, &z0)),
                None => (un.P.clone(), z0.clone()),
            };
            let mut v0 = quad.lmul(&zeta0.transpose()).rmul(&zeta0) + un.S.lmul(&z0.transpose()).rmul(&z0) * weights.tau;
            for ((Sj, _, _), w) in un.terms.iter().zip(&weights.terms) {
                v0 = v0 + Sj.lmul(&z0.transpose()).rmul(&z0) * *w;
            }
            for ((Sa, _), w) in un.anchors.iter().zip(&weights.anchors) {
                v0 = v0 + Sa.lmul(&z0.transpose()).rmul(&z0) * *w;
            }
            md.psd(Expr::identity(1, 1.0) - v0);
            let s = md.scalar("sigma");
            // |zᵢ|² ≤ ζᵀP̂ζ (P̂⁻¹)ᵢᵢ: the unit row padded with zeros over the integrals' blocks
            let wide = quad.shape().0;
            let unit_wide = |i: usize| {
                let mut e = DMatrix::zeros(1, wide);
                e.view_mut((0, 0), (1, n)).copy_from(&T.rows(i, 1));
                Expr::constant(&e)
            };
            for (i, r) in radii.iter().enumerate().filter(|(_, r)| r.is_finite()) {
                md.psd(Expr::sym_blocks(&[vec![Some(s.times(&DMatrix::from_element(1, 1, r * r))), Some(unit_wide(i))], vec![None, Some(quad.clone())]]));
            }
            md.minimize(s.expr());
        }
    }
    let sol = md.solve(solver)?;
    let conclude = |sol: &crate::lmi::Solution| -> Result<Attempt> {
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
            terms: tv.iter().map(|(a, b, c)| (sback(symv(a)), sback(symv(b)), c.as_ref().map_or_else(|| DMatrix::zeros(n, n), |c| back(v(c))))).collect(),
            anchors: av.iter().map(|(a, b)| (sback(symv(a)), sback(symv(b)))).collect(),
            P2: back(v(&P2v)), P3: back(v(&P3v)), eps: sol.scalar(&epsv),
            nu: nuv.iter().map(|x| sol.scalar(x)).collect(),
            gamma: gv.iter().map(|x| sol.scalar(x)).collect(),
            order1: (order == 1).then(|| {
                // X acts on pairs of state vectors: back by diag(T⁻¹, T⁻¹)
                let mut Ti2 = DMatrix::zeros(2 * n, 2 * n);
                Ti2.view_mut((0, 0), (n, n)).copy_from(&Ti);
                Ti2.view_mut((n, n), (n, n)).copy_from(&Ti);
                Order1Matrices {
                    Q: qv.iter().map(|q| back(v(q))).collect(),
                    U: uv.iter().map(|r| r.iter().enumerate().map(|(i, u)| if i == 0 { sback(symv(u)) } else { back(v(u)) }).collect()).collect(),
                    X: xv.iter().map(|x| Ti2.transpose() * v(x) * &Ti2).collect(),
                }
            }),
            W: wv.iter().map(|w| sback(symv(w))).collect(),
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
        // an envelope's level is V at its start, from the verified matrices
        let level = match goal {
            Goal::Envelope { initial, .. } => initial_level(lp, &cert, initial),
            _ => level,
        };
        let bounds = if level.is_finite() && level > 0.0 {
            match crate::linalg::spd_inverse(&cert.quadratic()) {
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
            order,
            Q: cert.order1.as_ref().map_or_else(Vec::new, |o| o.Q.iter().map(rows).collect()),
            U: cert.order1.as_ref().map_or_else(Vec::new, |o| o.U.iter().flatten().map(rows).collect()),
            X: cert.order1.as_ref().map_or_else(Vec::new, |o| o.X.iter().map(rows).collect()),
            W: cert.W.iter().map(rows).collect(),
        }))
    };
    conclude(&sol)
}

/// The weight of each single integral of the functional at a constant initial history: the length
/// of its segment measured from `t` (an upper bound where segments are chained), the decay's
/// weight `e^{2α(s−t)} ≤ 1` taken as 1.
struct InitialWeights {
    tau: f64,
    terms: Vec<f64>,
    anchors: Vec<f64>,
}

fn initial_weights(lp: &Loop) -> InitialWeights {
    InitialWeights { tau: lp.tau, terms: lp.delayed.iter().map(|d| d.h).collect(), anchors: own_anchors(lp) }
}

/// `ζ₀ = (z₀, h̄_w z₀, …)`: the argument of an order-1 functional's quadratic part at the
/// constant history `z ≡ z₀` (`∫_{t−h̄_w}^t z = h̄_w z₀` for each delay `w` from 0 in `wirt`).
fn augmented_start(lp: &Loop, wirt: &[usize], z0: &DMatrix<f64>) -> DMatrix<f64> {
    let n = z0.nrows();
    let mut zeta = DMatrix::zeros(n * (1 + wirt.len()), 1);
    zeta.view_mut((0, 0), (n, 1)).copy_from(z0);
    for (w, &j) in wirt.iter().enumerate() {
        zeta.view_mut((n * (w + 1), 0), (n, 1)).copy_from(&(z0 * lp.delayed[j].h));
    }
    zeta
}

/// `V` (an upper bound, [`InitialWeights`]) at the constant initial history `z ≡ z₀` of the
/// certificate `c`: `ζ₀ᵀP̂ζ₀ + z₀ᵀ(τS + Σ h̄ⱼSⱼ + Σ cₐSₐ)z₀` (the double integrals vanish there;
/// at order 0 `ζ₀ = z₀` and `P̂ = P`, at order 1 [`Certificate::quadratic`] at `(z₀, h̄_w z₀, …)`).
pub fn initial_level(lp: &Loop, c: &Certificate, z0: &[f64]) -> f64 {
    let n = lp.n();
    let z = DMatrix::from_column_slice(n, 1, z0);
    let q = |M: &DMatrix<f64>| (z.transpose() * M * &z)[(0, 0)];
    let w = initial_weights(lp);
    let wirt = wirtinger_delays(lp, usize::from(c.order1.is_some()));
    let zeta = augmented_start(lp, &wirt, &z);
    let Phat = c.quadratic();
    if Phat.nrows() != zeta.nrows() {
        return f64::NAN;
    }
    (zeta.transpose() * Phat * &zeta)[(0, 0)] + w.tau * q(&c.S)
        + c.terms.iter().zip(&w.terms).map(|((Sj, _, _), h)| h * q(Sj)).sum::<f64>()
        + c.anchors.iter().zip(&w.anchors).map(|((Sa, _), h)| h * q(Sa)).sum::<f64>()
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
        delayed: lp.delayed.iter().map(|d| Delayed { A: sim(&d.A), ..d.clone() }).collect(),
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
    /// The order-1 terms (None: order 0).
    pub order1: Option<Order1Matrices>,
    /// `Wₛ` of each sawtooth delay (the sampled class), in order.
    pub W: Vec<DMatrix<f64>>,
}

impl Certificate {
    /// The matrix of the functional's quadratic part: `P` at order 0, `P̂ = [P, Q; Qᵀ, U]` of
    /// `ζ = (z, ∫_{t−h̄_w}^t z, …)` at order 1. `zᵀ(P̂⁻¹)₁₁⁻¹z ≤ ζᵀP̂ζ ≤ V`, so `√(V (P̂⁻¹)ᵢᵢ)`
    /// bounds `|zᵢ|` (its first `n` diagonal entries).
    pub fn quadratic(&self) -> DMatrix<f64> {
        let Some(o) = &self.order1 else { return self.P.clone() };
        let n = self.P.nrows();
        let m = o.Q.len();
        let mut M = DMatrix::zeros(n * (m + 1), n * (m + 1));
        M.view_mut((0, 0), (n, n)).copy_from(&self.P);
        for w in 0..m {
            M.view_mut((0, n * (w + 1)), (n, n)).copy_from(&o.Q[w]);
            M.view_mut((n * (w + 1), 0), (n, n)).copy_from(&o.Q[w].transpose());
            for (i, u) in o.U[w].iter().enumerate() {
                let k = w + i;
                M.view_mut((n * (w + 1), n * (k + 1)), (n, n)).copy_from(u);
                if k != w {
                    M.view_mut((n * (k + 1), n * (w + 1)), (n, n)).copy_from(&u.transpose());
                }
            }
        }
        sym(&M)
    }
}

/// The order-1 matrices of a [`Certificate`]: `Q_w`, `U_{wk}` (`w ≤ k`, row `w` from `k = w`)
/// and `X_w` (2n × 2n), per loop delay from 0 in order.
#[derive(Debug, Clone)]
pub struct Order1Matrices {
    pub Q: Vec<DMatrix<f64>>,
    pub U: Vec<Vec<DMatrix<f64>>>,
    pub X: Vec<DMatrix<f64>>,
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
        order1: c.order1.as_ref().map(|o| Order1 {
            Q: o.Q.iter().map(k).collect(),
            U: o.U.iter().map(|r| r.iter().map(k).collect()).collect(),
            X: o.X.iter().map(k).collect(),
        }),
        W: c.W.iter().map(k).collect(),
    };
    if c.terms.len() != lp.delayed.len() || c.anchors.len() != own_anchors(lp).len() || c.nu.len() != lp.uncertain.len() || c.gamma.len() != lp.disturbances.len() {
        return Err(Error::invalid("certificate", "does not match the loop's terms"));
    }
    let saw = sawtooth_delays(lp).len();
    if c.W.len() != saw || c.W.iter().any(|W| W.shape() != (n, n)) {
        return Err(Error::invalid("certificate.W", format!("needs one n x n weight per sawtooth delay of the loop ({saw}): a certificate of the sampled class is of a sampled loop")));
    }
    let order = usize::from(c.order1.is_some());
    let wirt = wirtinger_delays(lp, order);
    if let Some(o) = &c.order1 {
        let m = wirt.len();
        if o.Q.len() != m || o.X.len() != m || o.U.len() != m || o.U.iter().enumerate().any(|(w, r)| r.len() != m - w)
            || o.Q.iter().chain(o.U.iter().flatten()).any(|M| M.shape() != (n, n)) || o.X.iter().any(|M| M.shape() != (2 * n, 2 * n)) {
            return Err(Error::invalid("certificate", format!("order 1 needs Q, U and X for the loop's {m} delays from 0")));
        }
        if m > MAX_ORDER1_DELAYS {
            return Err(Error::invalid("order", format!("1 (Wirtinger) takes at most {MAX_ORDER1_DELAYS} loop delays from 0")));
        }
    }
    if !(c.eps >= 0.0) || c.nu.iter().chain(&c.gamma).any(|v| !(*v >= 0.0)) {
        return Ok(None);
    }
    if c.order1.is_some() && c.alpha != 0.0 {
        return Ok(None);
    }
    let Ms: Vec<DMatrix<f64>> = vertices(lp, &wirt).iter().map(|vx| psi(lp, c.alpha, 0.0, &un, vx).value(&[])).collect();
    if !Ms.iter().all(all_finite) {
        return Ok(None);
    }
    // D = diag(P, …, P, εI, γᵢI, νᵢI): T = diag(L⁻¹, …, ε^{−1/2}, …) with P = L Lᵀ
    let Some(ch) = c.P.clone().cholesky() else { return Ok(None) };
    let Some(Linv) = ch.l().try_inverse() else { return Ok(None) };
    let size = Ms[0].nrows();
    let nb = Layout::of(lp, order).states(lp);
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
    let rho = Ms.iter().map(|M| -crate::linalg::max_eig(&sym(&(&T * M * T.transpose())))).fold(f64::INFINITY, f64::min);
    let mut ok = rho >= rel && rho > 0.0;
    // the weights are symmetric as stored (Ψ is built from them as they are: a skew part would
    // enter it without being a part of the functional's derivative); certify writes them so
    let symmetric = |M: &DMatrix<f64>| *M == M.transpose();
    ok &= [&c.P, &c.S, &c.R].into_iter().chain(c.terms.iter().flat_map(|(a, b, _)| [a, b])).chain(c.anchors.iter().flat_map(|(a, b)| [a, b]))
        .chain(&c.W).chain(c.order1.iter().flat_map(|o| o.U.iter().map(|r| &r[0]))).all(symmetric);
    let pd = |M: &DMatrix<f64>| min_eig(&sym(M)) > 0.0;
    ok &= pd(&c.P) && pd(&c.S) && pd(&c.R);
    if let Some(o1) = &un.order1 {
        // P̂ ≻ 0 and each coupling [R̃, X; Xᵀ, R̃] ⪰ 0
        ok &= pd(&o1.augmented(&un.P).value(&[]));
        for (w, &j) in wirt.iter().enumerate() {
            let C = sym(&Order1::coupling(&un.terms[j].1, &o1.X[w], n).value(&[]));
            ok &= min_eig(&C) >= -1e-12 * crate::linalg::norm2(&C);
        }
    }
    for (Sa, Ra) in &c.anchors {
        ok &= pd(Sa) && pd(Ra);
    }
    // (symmetric as stored: checked above)
    ok &= c.W.iter().all(|W| min_eig(W) >= -1e-12 * crate::linalg::norm2(W));
    for (j, (Sj, Rj, S12)) in c.terms.iter().enumerate() {
        ok &= pd(Sj) && pd(Rj);
        if wirt.contains(&j) {
            ok &= S12.iter().all(|v| *v == 0.0);
            continue;
        }
        let mut C = DMatrix::zeros(2 * n, 2 * n);
        C.view_mut((0, 0), (n, n)).copy_from(Rj);
        C.view_mut((n, n), (n, n)).copy_from(Rj);
        C.view_mut((0, n), (n, n)).copy_from(S12);
        C.view_mut((n, 0), (n, n)).copy_from(&S12.transpose());
        ok &= min_eig(&sym(&C)) >= -1e-12 * crate::linalg::norm2(&C);
    }
    Ok(if ok { Some(rho) } else { None })
}

/// The largest `h` in `[0, upper]` (to `resolution`) for which `build(h)` has a certificate; `None`
/// when `build(0)` has none. `build` must widen with `h` (each delay interval of `build(h')`
/// contains that of `build(h)` for `h' ≥ h`), so that a certificate at `h` covers every smaller
/// `h` and none exists past a point where the loop is unstable.
///
/// The search is a bisection on the grid `k · resolution` (`upper` its last point) between a
/// certified `lo` and a `hi` known to have no certificate (of a loop with sawtooth delays, the
/// sampled class, `upper`'s next point: the spectrum bounds nothing there). `hi` comes from the spectrum first:
/// the first point where [`spectral_check`](super::spectral_check) finds a root with `Re ≥ 0`
/// (the certificate would cover that constant delay, so none exists there nor beyond), by
/// doubling and bisection on the abscissa alone (milliseconds, against seconds for a solve). Each
/// probe first checks the last certificate found on the wider loop ([`verify`]: when it still
/// holds there, no solve is needed), and solves only when it does not.
pub fn max_delay(build: impl Fn(f64) -> Loop, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<Option<(f64, LoopCertificate)>> {
    max_delay_order(build, upper, resolution, rel, [solver; 2], 0)
}

/// [`max_delay`] with the functional of `order` ([`certify_order`]): Jensen's probes solved with
/// `solvers[0]`, the order-1 ones with `solvers[1]` (their LMI is larger, and a solve that stops
/// short costs the retries of [`certify`] at the default settings: `SolverSettings::analysis()`
/// takes a third of the time there).
pub fn max_delay_order(build: impl Fn(f64) -> Loop, upper: f64, resolution: f64, rel: f64, solvers: [SolverSettings; 2], order: usize) -> Result<Option<(f64, LoopCertificate)>> {
    let solver = solvers[0];
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    if !(resolution.is_finite() && resolution > 0.0 && resolution < upper) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and below upper"));
    }
    if order > 1 {
        return Err(Error::invalid("order", "must be 0 (Jensen) or 1 (Wirtinger)"));
    }
    let Some(c0) = certify(&build(0.0), 0.0, rel, Goal::Feasible, solver)? else { return Ok(None) };
    // the grid: h(k) = k · resolution, the last point `upper` itself
    let last = (upper / resolution).ceil() as u64;
    let at = |k: u64| if k >= last { upper } else { k as f64 * resolution };
    // (a sawtooth loop, the sampled class, may be stable past the constant delays' edge: the
    // spectrum bounds nothing there, and the bisection runs up to `upper`)
    let unstable = |k: u64| -> Result<bool> {
        crate::limits::check()?;
        let lp = build(at(k));
        Ok(!lp.is_sampled() && super::spectral_check(&lp).iter().any(|a| !(*a < 0.0)))
    };
    // hi: the first grid point with an unstable spectrum (last + 1: none up to upper)
    let mut stable = 0;
    let mut hi = last + 1;
    let mut k = 1;
    while k <= last {
        if unstable(k)? {
            hi = k;
            break;
        }
        stable = k;
        if k == last {
            break;
        }
        k = (2 * k).min(last);
    }
    while hi <= last && hi - stable > 1 {
        let mid = stable + (hi - stable) / 2;
        if unstable(mid)? {
            hi = mid;
        } else {
            stable = mid;
        }
    }
    let step = |k: u64, best: &LoopCertificate, ord: usize| probe_step(&build, at(k), best, ord, rel, solvers[ord.min(1)]);
    // the bisection between a certified lo and an uncertified hi, at `ord`
    let bisect = |mut lo: u64, mut hi: u64, mut best: LoopCertificate, ord: usize| -> Result<(u64, LoopCertificate)> {
        while hi - lo > 1 {
            crate::limits::check()?;
            let mid = lo + (hi - lo) / 2;
            match step(mid, &best, ord)? {
                Some(c) => {
                    lo = mid;
                    best = c;
                }
                None => hi = mid,
            }
        }
        Ok((lo, best))
    };
    let (lo, best) = bisect(0, hi, c0, 0)?;
    if order == 0 {
        return Ok(Some((at(lo), best)));
    }
    // order 1: from Jensen's margin (each order-1 solve costs several of Jensen's, and the first
    // probes of a bisection from 0 are far past it), up by doubling steps to the first delay
    // without an order-1 certificate, then bisected; Jensen's certificate stands where order 1
    // adds nothing
    let (mut lo, mut best) = (lo, best);
    let mut up = 1;
    let mut top = hi;
    while lo + up < hi {
        crate::limits::check()?;
        match step(lo + up, &best, 1)? {
            Some(c) => {
                lo += up;
                best = c;
                up *= 2;
            }
            None => {
                top = lo + up;
                break;
            }
        }
    }
    let (lo, best) = bisect(lo, top, best, 1)?;
    Ok(Some((at(lo), best)))
}

/// One probe of [`max_delay_order`] at the grid point `k`: the last certificate `best` if it
/// still holds on the wider loop, else a solve at `ord`.
fn probe_step(build: &impl Fn(f64) -> Loop, at: f64, best: &LoopCertificate, ord: usize, rel: f64, solver: SolverSettings) -> Result<Option<LoopCertificate>> {
    let lp = build(at);
    // the last certificate may still hold on the wider loop
    // (not where the loop's terms differ: the one at 0 may merge two delays that part above it)
    let kept = match best.certificate(lp.n()) {
        Ok(c) if c.terms.len() == lp.delayed.len() && c.anchors.len() == own_anchors(&lp).len()
            && c.order1.as_ref().is_none_or(|o| o.Q.len() == wirtinger_delays(&lp, 1).len()) && c.W.len() == sawtooth_delays(&lp).len() => verify(&lp, &c, rel)?,
        _ => None,
    };
    Ok(match kept {
        Some(rho) => Some(LoopCertificate { margin_found: rho, ..best.clone() }),
        None => certify_order(&lp, 0.0, rel, Goal::Feasible, solver, ord)?,
    })
}
