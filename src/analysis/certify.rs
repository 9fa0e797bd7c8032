//! Certificates of a loop: [`certify`] solves the LMI for one (in coordinates where the loop is
//! well scaled, with the retries where the solver stops short), [`verify`] checks one by
//! eigenvalues from its matrices alone, and [`max_delay`] searches the largest delay bound with
//! one.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::assembly::{own_anchors, psi, Layout, Unknowns};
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
    /// The ultimate bound `c` of `zᵀPz ≤ c` (0 without disturbances).
    pub level: f64,
    /// `√(c (P⁻¹)ᵢᵢ)`, the bound on `|zᵢ|` (empty without disturbances).
    pub bounds: Vec<f64>,
    pub iterations: u32,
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
    // (with the larger regularisation from the start, SolverSettings::analysis, a stop there is
    // final: on the Kalman loops measured, balance's dd at 0 to 34 ms, the original coordinates
    // never finished where those did not, and each try of an LMI that has no certificate costs a
    // whole solve)
    let retry = solver.regularization.is_none_or(|r| r < RETRY_REGULARIZATION);
    if matches!(a, Attempt::Inaccurate) && T != I && retry {
        a = certify_in(lp, &I, alpha, rel, &goal, solver)?;
    }
    if matches!(a, Attempt::Inaccurate) && retry {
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
    };
    conclude(&sol)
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

/// The largest `h` in `[0, upper]` (to `resolution`) for which `build(h)` has a certificate; `None`
/// when `build(0)` has none. `build` must widen with `h` (each delay interval of `build(h')`
/// contains that of `build(h)` for `h' ≥ h`), so that a certificate at `h` covers every smaller
/// `h` and none exists past a point where the loop is unstable.
///
/// The search is a bisection on the grid `k · resolution` (`upper` its last point) between a
/// certified `lo` and a `hi` known to have no certificate. `hi` comes from the spectrum first:
/// the first point where [`spectral_check`](super::spectral_check) finds a root with `Re ≥ 0`
/// (the certificate would cover that constant delay, so none exists there nor beyond), by
/// doubling and bisection on the abscissa alone (milliseconds, against seconds for a solve). Each
/// probe first checks the last certificate found on the wider loop ([`verify`]: when it still
/// holds there, no solve is needed), and solves only when it does not.
pub fn max_delay(build: impl Fn(f64) -> Loop, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<Option<(f64, LoopCertificate)>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    if !(resolution.is_finite() && resolution > 0.0 && resolution < upper) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and below upper"));
    }
    let probe = |h: f64| certify(&build(h), 0.0, rel, Goal::Feasible, solver);
    let Some(c0) = probe(0.0)? else { return Ok(None) };
    // the grid: h(k) = k · resolution, the last point `upper` itself
    let last = (upper / resolution).ceil() as u64;
    let at = |k: u64| if k >= last { upper } else { k as f64 * resolution };
    let unstable = |k: u64| -> Result<bool> {
        crate::limits::check()?;
        Ok(super::spectral_check(&build(at(k))).iter().any(|a| !(*a < 0.0)))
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
    let (mut lo, mut best) = (0, c0);
    while hi - lo > 1 {
        crate::limits::check()?;
        let mid = lo + (hi - lo) / 2;
        let lp = build(at(mid));
        // the last certificate may still hold on the wider loop
        // (not where the loop's terms differ: the one at 0 may merge two delays that part above it)
        let kept = match best.certificate(lp.n()) {
            Ok(c) if c.terms.len() == lp.delayed.len() && c.anchors.len() == own_anchors(&lp).len() => verify(&lp, &c, rel)?,
            _ => None,
        };
        let found = match kept {
            Some(rho) => Some(LoopCertificate { margin_found: rho, ..best.clone() }),
            None => probe(at(mid))?,
        };
        match found {
            Some(c) => {
                lo = mid;
                best = c;
            }
            None => hi = mid,
        }
    }
    Ok(Some((at(lo), best)))
}
