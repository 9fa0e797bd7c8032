//! Synthesis of `u = F x − B⁺ f(0)` by LMI, three ways.
//!
//! # `paper`: LMI (7) as printed
//! Variables `Q ≻ 0, Y, H`, with `γ_A, γ_B, γ_C` fixed on a grid. The quadratic term
//! `γ_B Yᵀ E_Bᵀ E_B Y` of `Ω` is taken out by one more Schur row `[E_B Y, −γ_B⁻¹ I]`, and `B⁻¹` is
//! the pseudo-inverse `B⁺`. Its block (4,4), `γ_C B⁺ᵀ E_Bᵀ E_B B⁺ ⪰ 0`, has zero off-diagonal
//! blocks, so `Γ ≺ 0` is impossible; block (2,2) `H ≺ 0` contradicts `P1 = Q⁻¹HQ⁻¹ ≻ 0`. The
//! method reports this structural reason and the solver's verdict on every grid point, and never
//! returns a gain.
//!
//! # `di`: the corrected delay-independent LMI
//! With `φ = G ψ`, variables `Q, H ≻ 0`, `Y`, `η, μ_A, μ_B > 0`, on blocks
//! `[x, x(t−τ), ψ, L-row, E_A-row, E_B-row]`:
//! ```text
//! [ Φ   A1Q   ηG    QLᵀ   QE_Aᵀ   YᵀE_Bᵀ ]
//! [ *   −H    0     0     0       0      ]
//! [ *   *     −ηI   0     0       0      ]  ⪯ −δ I,   Q ⪰ I,
//! [ *   *     *     −ηI   0       0      ]
//! [ *   *     *     *     −μ_A I  0      ]
//! [ *   *     *     *     *       −μ_B I ]
//! Φ = AQ + QAᵀ + BY + YᵀBᵀ + H + μ_A D_A D_Aᵀ + μ_B D_B D_Bᵀ,
//! ```
//! and `F = Y Q⁻¹`, `P = Q⁻¹`, `P1 = P H P`, `ε = 1/η`. The LMI is homogeneous, so `Q ⪰ I` is a
//! normalisation and `δ` a strict margin. Stage 1 decides feasibility; stage 2 minimises `κ` with
//! `[κI, Y; Yᵀ, κI] ⪰ 0`, which bounds `‖F‖ ≤ ‖Y‖ ‖Q⁻¹‖ ≤ κ` (moderate gains).
//!
//! # `dd`: delay-dependent, descriptor method with Jensen's inequality
//! Closed loop `ẋ = A0 x + A1 x(t−τ) + G ψ`, `A0 = A + BF + ΔA + ΔB F`. Functional
//! ```text
//! V = xᵀPx + ∫_{t−τ}^{t} xᵀ(s) S x(s) ds + τ ∫_{−τ}^{0} ∫_{t+θ}^{t} ẋᵀ(s) R ẋ(s) ds dθ,
//! V̇ = 2xᵀPẋ + xᵀSx − x_τᵀSx_τ + τ²ẋᵀRẋ − τ ∫_{t−τ}^{t} ẋᵀRẋ ds.
//! ```
//! Jensen: `τ ∫ ẋᵀRẋ ≥ (x − x_τ)ᵀ R (x − x_τ)`. Descriptor identity (zero along solutions):
//! `2 (xᵀP2ᵀ + ẋᵀP3ᵀ)(A0 x + A1 x_τ + Gψ − ẋ) = 0`. S-procedure: `+ ε (xᵀLᵀLx − ψᵀψ) ≥ 0`.
//! Then `V̇ ≤ ξᵀ Ψ ξ` on `ξ = [x, ẋ, x_τ, ψ]` with
//! ```text
//! Ψ11 = P2ᵀA0 + A0ᵀP2 + S − R + εLᵀL    Ψ12 = P − P2ᵀ + A0ᵀP3    Ψ13 = P2ᵀA1 + R   Ψ14 = P2ᵀG
//! Ψ22 = −P3 − P3ᵀ + τ²R                  Ψ23 = P3ᵀA1              Ψ24 = P3ᵀG
//! Ψ33 = −S − R                           Ψ44 = −εI
//! ```
//! and `Ψ ≺ 0` gives `V̇ ≤ −c‖x‖²`. For synthesis set `P3 = δ P2` (`δ > 0` scanned), `X = P2⁻¹`,
//! and apply the congruence `diag(X, X, X, ηI)`, `η = 1/ε`, with `P̄ = XᵀPX, S̄ = XᵀSX,
//! R̄ = XᵀRX, Y = FX`. Using `XᵀP2ᵀ A0 X = A0 X`, the blocks become
//! ```text
//! Ψ̄11 = AX + BY + (AX + BY)ᵀ + S̄ − R̄ + η⁻¹ XᵀLᵀLX    Ψ̄12 = P̄ − X + δ (AX + BY)ᵀ
//! Ψ̄13 = A1X + R̄    Ψ̄14 = ηG    Ψ̄22 = −δ (X + Xᵀ) + τ² R̄    Ψ̄23 = δ A1 X    Ψ̄24 = δηG
//! Ψ̄33 = −S̄ − R̄     Ψ̄44 = −ηI
//! ```
//! The `η⁻¹` term becomes a Schur row `[LX, 0, 0, 0]` with `−ηI`. The uncertainty enters as
//! `sym([I; δI; 0; 0] D Δ E X [I, 0, 0, 0])` (`E X = E_A X` or `E_B Y`), bounded by Young as
//! `μ [D; δD; 0; 0][D; δD; 0; 0]ᵀ + μ⁻¹ [EX, 0, 0, 0]ᵀ[EX, 0, 0, 0]`, the second term a Schur row.
//! `Ψ̄22 ≺ 0` forces `X + Xᵀ ≻ 0`, so `X` is invertible and `F = Y X⁻¹`. Normalisation
//! `P̄ ⪰ I`; the same two stages as `di`. [`crate::certificate`] rebuilds `Ψ` itself from
//! `F, P, S, R, P2, δ, ε, μ` for the verification.
#![allow(non_snake_case)]

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::DMatrix;
use serde::Serialize;

use crate::certificate::{verify, Certificate, Verification};
use crate::error::{Error, Result};
use crate::linalg::{max_eig, norm2, pinv, rank, spd_inverse};
use crate::lmi::{Expr, Model, SolveStatus, Solution, SolverSettings, Var};
use crate::system::System;

/// Synthesis method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// LMI (7) as printed.
    Paper,
    /// The corrected delay-independent LMI.
    Di,
    /// The delay-dependent descriptor LMI.
    Dd,
}

impl Method {
    /// Parse `paper`, `di` or `dd`.
    pub fn parse(s: &str) -> Result<Method> {
        match s {
            "paper" => Ok(Method::Paper),
            "di" => Ok(Method::Di),
            "dd" => Ok(Method::Dd),
            _ => Err(Error::Unknown {
                field: "method".into(),
                what: "method".into(),
                name: s.into(),
                known: "paper, di, dd".into(),
            }),
        }
    }

    /// Its name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Di => "di",
            Method::Dd => "dd",
        }
    }
}

/// Outcome of a synthesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// A certificate was found and verified.
    Feasible,
    /// The LMI has no solution (solver certificate or structural reason).
    Infeasible,
    /// The solver did not conclude, or its solution failed verification.
    Inaccurate,
}

/// What a feasible certificate proves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Claim {
    /// Convergence of the state to 0.
    Asymptotic,
    /// Convergence to a bounded set around 0 only.
    UltimatelyBounded,
    /// Nothing (no certificate).
    None,
}

/// Settings of [`synthesize`].
#[derive(Debug, Clone)]
pub struct SynthesisSettings {
    /// Strict margin `δ` of the LMI (`⪯ −δ I`) in the normalised variables.
    pub margin: f64,
    /// Run the moderate-gain second stage.
    pub moderate_gain: bool,
    /// Grid for each of `γ_A, γ_B, γ_C` of `paper`.
    pub gamma_grid: Vec<f64>,
    /// Values of `δ` (`P3 = δ P2`) scanned by `dd`.
    pub dd_deltas: Vec<f64>,
    /// Solver settings.
    pub solver: SolverSettings,
}

impl Default for SynthesisSettings {
    fn default() -> Self {
        SynthesisSettings {
            margin: 1e-3,
            moderate_gain: true,
            gamma_grid: vec![0.1, 1.0, 10.0],
            dd_deltas: vec![0.03, 0.1, 0.3, 1.0, 3.0],
            solver: SolverSettings::default(),
        }
    }
}

/// Result of [`synthesize`]. Matrices are `None` unless a certificate was found.
#[derive(Debug, Clone, Serialize)]
pub struct Synthesis {
    /// System name.
    pub system: String,
    /// Method.
    pub method: Method,
    /// Status.
    pub status: Status,
    /// Why, in a sentence or two.
    pub reason: String,
    /// Gain `F` (`m × n`).
    #[serde(skip)]
    pub F: Option<DMatrix<f64>>,
    /// `P`.
    #[serde(skip)]
    pub P: Option<DMatrix<f64>>,
    /// `P1` (`S` for `dd`).
    #[serde(skip)]
    pub P1: Option<DMatrix<f64>>,
    /// `H = Q P1 Q` (`S̄` for `dd`).
    #[serde(skip)]
    pub H: Option<DMatrix<f64>>,
    /// `R` of `dd`.
    #[serde(skip)]
    pub R: Option<DMatrix<f64>>,
    /// The constant term `B⁺ f(0)` of the controller.
    #[serde(skip)]
    pub feedforward: nalgebra::DVector<f64>,
    /// Scalar multipliers (`eta`, `epsilon`, `mu_a`, `mu_b`, `delta`, `kappa`, `gamma_*`).
    pub multipliers: BTreeMap<String, f64>,
    /// Independent verification (absent when no candidate was found).
    pub verification: Option<Verification>,
    /// What is claimed.
    pub claim: Claim,
    /// Why that claim.
    pub claim_reason: String,
    /// Wall time of the whole synthesis, seconds.
    pub solve_time_s: f64,
    /// Interior-point iterations over all solves.
    pub iterations: u32,
    /// One line per solve: stage, parameters, solver status.
    pub solves: Vec<String>,
}

/// Refuse a synthesis larger than the limits of [`crate::limits`] before any solve: the states
/// (and each inner dimension: inputs, `G`, `D`, `E`) against `MAX_SYNTH_STATES`, the lengths of
/// the grids (each point is a solve) and the solver's iteration limit.
pub fn check_size(sys: &System, method: Method, settings: &SynthesisSettings) -> Result<()> {
    use crate::limits::{require, MAX_SYNTH_STATES};
    let u = &sys.uncertainty;
    let dims = [
        ("A", sys.nstates(), "states"),
        ("B", sys.ninputs(), "inputs"),
        ("G", sys.G.ncols(), "columns of G"),
        ("uncertainty.DA", u.DA.ncols(), "columns of DA"),
        ("uncertainty.EA", u.EA.nrows(), "rows of EA"),
        ("uncertainty.DB", u.DB.ncols(), "columns of DB"),
        ("uncertainty.EB", u.EB.nrows(), "rows of EB"),
    ];
    for (field, k, what) in dims {
        require(field, k as f64, "MAX_SYNTH_STATES", MAX_SYNTH_STATES, &format!("a synthesis with {what}:"))?;
    }
    for (field, len, used) in [
        ("gamma_grid", settings.gamma_grid.len(), method == Method::Paper),
        ("dd_deltas", settings.dd_deltas.len(), method == Method::Dd),
    ] {
        if len == 0 && used {
            return Err(Error::invalid(field, "must not be empty"));
        }
        if len > 64 {
            return Err(Error::Limit { field: field.into(), message: format!("{len} values exceed the limit of 64 (each is a solve)") });
        }
    }
    if settings.solver.max_iter == 0 || settings.solver.max_iter > 10_000 {
        return Err(Error::Limit { field: "max_iter".into(), message: format!("must be 1 to 10000, got {}", settings.solver.max_iter) });
    }
    Ok(())
}

/// Synthesise a controller for `sys` with `method`.
pub fn synthesize(sys: &System, method: Method, settings: &SynthesisSettings) -> Result<Synthesis> {
    sys.validate()?;
    check_size(sys, method, settings)?;
    if !(settings.margin.is_finite() && settings.margin > 0.0) {
        return Err(Error::invalid("margin", "must be finite and > 0"));
    }
    if method == Method::Paper && settings.gamma_grid.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
        return Err(Error::invalid("gamma_grid", "every value must be finite and > 0"));
    }
    if method == Method::Dd && settings.dd_deltas.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(Error::invalid("dd_deltas", "every value must be finite and > 0"));
    }
    let start = Instant::now();
    let mut out = Synthesis {
        system: sys.name.clone(),
        method,
        status: Status::Infeasible,
        reason: String::new(),
        F: None,
        P: None,
        P1: None,
        H: None,
        R: None,
        feedforward: sys.b_inverse() * &sys.f0,
        multipliers: BTreeMap::new(),
        verification: None,
        claim: Claim::None,
        claim_reason: "no certificate".into(),
        solve_time_s: 0.0,
        iterations: 0,
        solves: Vec::new(),
    };
    match method {
        Method::Paper => paper(sys, settings, &mut out)?,
        Method::Di | Method::Dd => corrected(sys, method, settings, &mut out)?,
    }
    if out.status == Status::Feasible {
        let (claim, why) = claim(sys);
        out.claim = claim;
        out.claim_reason = why;
    }
    out.solve_time_s = start.elapsed().as_secs_f64();
    Ok(out)
}

/// What a verified certificate of `sys` proves, and why (ERRATA §2).
pub fn claim(sys: &System) -> (Claim, String) {
    let Binv = sys.b_inverse();
    let f0 = &sys.f0;
    let mut persistent = Vec::new();
    let residual = (DMatrix::identity(sys.nstates(), sys.nstates()) - &sys.B * &Binv) * f0;
    if residual.norm() > 1e-12 * (1.0 + f0.norm()) {
        persistent.push(format!(
            "B has no right inverse (rank {} < {} states) and (I - B B+) f(0) has norm {:.3e}",
            rank(&sys.B),
            sys.nstates(),
            residual.norm()
        ));
    }
    let u = &sys.uncertainty;
    if u.has_b() {
        let w = &u.DB * &u.EB * &Binv * f0;
        if w.norm() > 1e-12 * (1.0 + f0.norm()) {
            persistent.push(format!(
                "the uncertain input term -dB B+ f(0) persists (|D_B E_B B+ f(0)| = {:.3e})",
                w.norm()
            ));
        }
    }
    if sys.disturbance_bound > 0.0 {
        persistent.push(format!(
            "a bounded disturbance outside phi (|w| <= {}) acts on the plant",
            sys.disturbance_bound
        ));
    }
    let local = match &sys.region {
        Some(r) => format!(
            "; L bounds f only on |x_i| <= {:?}, so the claim holds for trajectories that stay there",
            r.half_widths
        ),
        None => String::new(),
    };
    if persistent.is_empty() {
        (
            Claim::Asymptotic,
            format!("V decreases strictly and no persistent input remains, so x -> 0{local}"),
        )
    } else {
        (
            Claim::UltimatelyBounded,
            format!(
                "only ultimate boundedness: {}; the origin is not an equilibrium of every admissible plant{local}",
                persistent.join("; ")
            ),
        )
    }
}

fn paper(sys: &System, settings: &SynthesisSettings, out: &mut Synthesis) -> Result<()> {
    let n = sys.nstates();
    let m = sys.ninputs();
    let u = &sys.uncertainty;
    let Binv = pinv(&sys.B);
    let EB = if u.has_b() { u.EB.clone() } else { DMatrix::zeros(0, m) };
    let EBBinv = &EB * &Binv;
    let block44 = EBBinv.transpose() * &EBBinv;
    let mut infeasible = 0;
    let mut total = 0;
    for &ga in &settings.gamma_grid {
        for &gb in &settings.gamma_grid {
            for &gc in &settings.gamma_grid {
                let mut md = Model::new();
                let Q = md.symmetric("Q", n);
                let Y = md.full("Y", m, n);
                let H = md.symmetric("H", n);
                let (q, y, h) = (Q.expr(), Y.expr(), H.expr());
                let Omega = (q.lmul(&sys.A) + y.lmul(&sys.B)).sym2() - h.clone();
                let Minv = sys.L.transpose() * &sys.L
                    + if u.has_a() { u.EA.transpose() * &u.EA * ga } else { DMatrix::zeros(n, n) };
                let M = spd_inverse(&Minv).unwrap_or_else(|| pinv(&Minv));
                let I = Expr::identity(n, 1.0);
                let mut row0 = vec![
                    Some(Omega),
                    Some(q.lmul(&sys.A1)),
                    Some(I.clone()),
                    None,
                ];
                let mut diag = vec![h, Expr::identity(n, -1.0), Expr::constant(&(&block44 * gc))];
                if u.has_a() {
                    row0.push(Some(Expr::constant(&u.DA)));
                    diag.push(Expr::identity(u.DA.ncols(), -ga));
                }
                if u.has_b() {
                    row0.push(Some(Expr::constant(&u.DB)));
                    diag.push(Expr::identity(u.DB.ncols(), -gb * gc / (gb + gc)));
                }
                row0.push(Some(q.clone()));
                diag.push(Expr::constant(&(-M)));
                if u.has_b() {
                    // Schur row taking γ_B Yᵀ E_Bᵀ E_B Y out of Ω
                    row0.push(Some(y.t().rmul(&EB.transpose())));
                    diag.push(Expr::identity(EB.nrows(), -1.0 / gb));
                }
                md.neg_def(bordered(row0, diag), settings.margin);
                md.pos_def(q, settings.margin);
                let sol = md.solve(settings.solver)?;
                out.iterations += sol.iterations;
                total += 1;
                if sol.status.is_infeasible() {
                    infeasible += 1;
                }
                out.solves.push(format!("paper gamma_A={ga} gamma_B={gb} gamma_C={gc}: {}", describe(&sol)));
            }
        }
    }
    out.status = Status::Infeasible;
    out.reason = format!(
        "LMI (7) is infeasible by structure: its block (4,4) = gamma_C B+^T E_B^T E_B B+ is positive \
         semidefinite (largest eigenvalue {:.3e} >= 0 for every gamma_C) with zero off-diagonal blocks, \
         so Gamma < 0 is impossible; and block (2,2) = H < 0 contradicts P1 = Q^-1 H Q^-1 > 0. \
         The solver agrees: primal infeasible on {infeasible} of {total} gamma grid points. No gain is returned.",
        max_eig(&block44).max(0.0)
    );
    Ok(())
}

/// One line on a solve: Clarabel's status, iterations and time.
fn describe(sol: &Solution) -> String {
    format!("{} ({} iterations, {:.2} ms)", sol.solver_status, sol.iterations, sol.solve_time * 1e3)
}

/// Variables of the corrected LMIs.
struct Vars {
    main: Var,
    Y: Var,
    H: Var,
    extra: Option<(Var, Var)>,
    eta: Var,
    mu_a: Option<Var>,
    mu_b: Option<Var>,
}

fn uncertainty_rows(sys: &System, md: &mut Model) -> (Option<Var>, Option<Var>) {
    let u = &sys.uncertainty;
    (
        u.has_a().then(|| md.scalar("mu_a")),
        u.has_b().then(|| md.scalar("mu_b")),
    )
}

/// The `di` LMI expression.
fn di_lmi(sys: &System, md: &mut Model) -> (Vars, Expr) {
    let n = sys.nstates();
    let m = sys.ninputs();
    let q = sys.G.ncols();
    let u = &sys.uncertainty;
    let Q = md.symmetric("Q", n);
    let Y = md.full("Y", m, n);
    let H = md.symmetric("H", n);
    let eta = md.scalar("eta");
    let (mu_a, mu_b) = uncertainty_rows(sys, md);
    let (qe, ye, he) = (Q.expr(), Y.expr(), H.expr());
    let mut Phi = (qe.lmul(&sys.A) + ye.lmul(&sys.B)).sym2() + he.clone();
    let mut row0: Vec<Option<Expr>> = vec![
        None,
        Some(qe.lmul(&sys.A1)),
        Some(eta.times(&sys.G)),
        Some(qe.rmul(&sys.L.transpose())),
    ];
    let mut diag = vec![-he, -eta.times_identity(q), -eta.times_identity(n)];
    if let Some(mu) = &mu_a {
        Phi = Phi + mu.times(&(&u.DA * u.DA.transpose()));
        row0.push(Some(qe.rmul(&u.EA.transpose())));
        diag.push(-mu.times_identity(u.EA.nrows()));
    }
    if let Some(mu) = &mu_b {
        Phi = Phi + mu.times(&(&u.DB * u.DB.transpose()));
        row0.push(Some(ye.t().rmul(&u.EB.transpose())));
        diag.push(-mu.times_identity(u.EB.nrows()));
    }
    row0[0] = Some(Phi);
    let lmi = bordered(row0, diag);
    let vars = Vars { main: Q, Y, H, extra: None, eta, mu_a, mu_b };
    (vars, lmi)
}

/// A symmetric block matrix with a full first block row and a block diagonal below it.
fn bordered(row0: Vec<Option<Expr>>, diag: Vec<Expr>) -> Expr {
    let k = row0.len();
    let mut rows = vec![row0];
    for (i, d) in diag.into_iter().enumerate() {
        let mut r = vec![None; k];
        r[i + 1] = Some(d);
        rows.push(r);
    }
    Expr::sym_blocks(&rows)
}

/// The `dd` LMI expression for a given `δ`.
fn dd_lmi(sys: &System, md: &mut Model, delta: f64) -> (Vars, Expr) {
    let n = sys.nstates();
    let m = sys.ninputs();
    let q = sys.G.ncols();
    let u = &sys.uncertainty;
    let tau = sys.tau;
    let X = md.full("X", n, n);
    let Pb = md.symmetric("Pbar", n);
    let Sb = md.symmetric("Sbar", n);
    let Rb = md.symmetric("Rbar", n);
    let Y = md.full("Y", m, n);
    let eta = md.scalar("eta");
    let (mu_a, mu_b) = uncertainty_rows(sys, md);
    let (x, p, sb, rb, y) = (X.expr(), Pb.expr(), Sb.expr(), Rb.expr(), Y.expr());
    let AXBY = x.lmul(&sys.A) + y.lmul(&sys.B);
    let mut b11 = AXBY.sym2() + sb.clone() - rb.clone();
    let mut b12 = p - x.clone() + AXBY.t() * delta;
    let mut b22 = -x.sym2() * delta + rb.clone() * (tau * tau);
    let b13 = x.lmul(&sys.A1) + rb.clone();
    let b23 = x.lmul(&sys.A1) * delta;
    // Schur rows: L X, then E_A X and E_B Y with their Young multipliers
    let mut schur_cols: Vec<Expr> = vec![x.t().rmul(&sys.L.transpose())];
    let mut schur_diag: Vec<Expr> = vec![-eta.times_identity(n)];
    for (mu, D, col, l) in [
        (&mu_a, &u.DA, x.t().rmul(&u.EA.transpose()), u.EA.nrows()),
        (&mu_b, &u.DB, y.t().rmul(&u.EB.transpose()), u.EB.nrows()),
    ] {
        if let Some(mu) = mu {
            let DD = D * D.transpose();
            b11 = b11 + mu.times(&DD);
            b12 = b12 + mu.times(&(&DD * delta));
            b22 = b22 + mu.times(&(&DD * (delta * delta)));
            schur_cols.push(col);
            schur_diag.push(-mu.times_identity(l));
        }
    }
    let k = 4 + schur_cols.len();
    let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; k]; k];
    rows[0][0] = Some(b11);
    rows[0][1] = Some(b12);
    rows[0][2] = Some(b13);
    rows[0][3] = Some(eta.times(&sys.G));
    rows[1][1] = Some(b22);
    rows[1][2] = Some(b23);
    rows[1][3] = Some(eta.times(&(&sys.G * delta)));
    rows[2][2] = Some(-(sb.clone() + rb.clone()));
    rows[3][3] = Some(-eta.times_identity(q));
    for (i, (c, d)) in schur_cols.into_iter().zip(schur_diag).enumerate() {
        rows[0][4 + i] = Some(c);
        rows[4 + i][4 + i] = Some(d);
    }
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}

/// A candidate certificate from one solve.
struct Candidate {
    cert: Certificate,
    H: DMatrix<f64>,
    dd: bool,
    kappa: f64,
    delta: f64,
    eta: f64,
}

fn build_model(sys: &System, method: Method, delta: f64, settings: &SynthesisSettings, gain_stage: bool) -> (Model, Vars, Option<Var>) {
    let mut md = Model::new();
    let (vars, lmi) = match method {
        Method::Dd => dd_lmi(sys, &mut md, delta),
        _ => di_lmi(sys, &mut md),
    };
    md.neg_def(lmi, settings.margin);
    // normalisation of the homogeneous LMI
    md.pos_def(vars.main.expr(), 1.0);
    if let Some((_, R)) = &vars.extra {
        md.pos_def(R.expr(), settings.margin);
        md.pos_def(vars.H.expr(), settings.margin);
    }
    let kappa = gain_stage.then(|| {
        let kappa = md.scalar("kappa");
        let (m, n) = (sys.ninputs(), sys.nstates());
        let y = vars.Y.expr();
        let bound = Expr::sym_blocks(&[
            vec![Some(kappa.times_identity(m)), Some(y.clone())],
            vec![None, Some(kappa.times_identity(n))],
        ]);
        md.psd(bound);
        md.minimize(kappa.expr());
        kappa
    });
    (md, vars, kappa)
}

fn candidate(method: Method, delta: f64, vars: &Vars, sol: &Solution, kappa: Option<&Var>) -> Option<Candidate> {
    let eta = sol.scalar(&vars.eta);
    let mu_a = vars.mu_a.as_ref().map_or(0.0, |v| sol.scalar(v));
    let mu_b = vars.mu_b.as_ref().map_or(0.0, |v| sol.scalar(v));
    let Y = sol.value(&vars.Y);
    let H = sol.value(&vars.H);
    let main = sol.value(&vars.main);
    let (cert, dd) = match (&vars.extra, method) {
        (Some((X, R)), Method::Dd) => {
            let X = sol.value(X);
            let Xi = X.clone().try_inverse()?;
            let P = Xi.transpose() * &main * &Xi;
            let S = Xi.transpose() * &H * &Xi;
            let R = Xi.transpose() * sol.value(R) * &Xi;
            (
                Certificate {
                    F: &Y * &Xi,
                    P: (&P + P.transpose()) * 0.5,
                    P1: (&S + S.transpose()) * 0.5,
                    R: Some((&R + R.transpose()) * 0.5),
                    P2: Some(Xi),
                    delta,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                },
                true,
            )
        }
        _ => {
            let P = spd_inverse(&main)?;
            let P1 = &P * &H * &P;
            (
                Certificate {
                    F: &Y * &P,
                    P1: (&P1 + P1.transpose()) * 0.5,
                    P,
                    R: None,
                    P2: None,
                    delta: 0.0,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                },
                false,
            )
        }
    };
    if !cert.F.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Candidate {
        kappa: kappa.map_or(norm2(&Y), |k| sol.scalar(k)),
        cert,
        H,
        dd,
        delta,
        eta,
    })
}

fn corrected(sys: &System, method: Method, settings: &SynthesisSettings, out: &mut Synthesis) -> Result<()> {
    let deltas: Vec<f64> = if method == Method::Dd { settings.dd_deltas.clone() } else { vec![0.0] };
    // every solved stage gives a candidate; they are verified in order of gain bound κ
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut any_inaccurate = false;
    let mut reduced = 0;
    for &delta in &deltas {
        let tag = if method == Method::Dd { format!(" delta={delta}") } else { String::new() };
        // stage 1: feasibility
        let (md, vars, _) = build_model(sys, method, delta, settings, false);
        let sol = md.solve(settings.solver)?;
        out.iterations += sol.iterations;
        out.solves.push(format!("{} stage 1{tag}: {}", method.name(), describe(&sol)));
        if sol.status.is_infeasible() {
            reduced += usize::from(sol.status == SolveStatus::AlmostInfeasible);
            continue;
        }
        if !sol.status.is_solved() {
            any_inaccurate = true;
            continue;
        }
        candidates.extend(candidate(method, delta, &vars, &sol, None));
        // stage 2: moderate gain
        if settings.moderate_gain {
            let (md2, vars2, kappa) = build_model(sys, method, delta, settings, true);
            let sol2 = md2.solve(settings.solver)?;
            out.iterations += sol2.iterations;
            out.solves.push(format!("{} stage 2{tag}: {}", method.name(), describe(&sol2)));
            if sol2.status.is_solved() {
                candidates.extend(candidate(method, delta, &vars2, &sol2, kappa.as_ref()));
            }
        }
    }
    candidates.sort_by(|a, b| a.kappa.total_cmp(&b.kappa));
    let mut chosen: Option<(Candidate, Verification)> = None;
    for c in candidates {
        let v = verify(sys, &c.cert, c.dd);
        let ok = v.verified;
        if chosen.is_none() || ok {
            chosen = Some((c, v));
        }
        if ok {
            break;
        }
    }
    let label = match method {
        Method::Dd => "delay-dependent descriptor LMI",
        _ => "corrected delay-independent LMI",
    };
    match chosen {
        Some((c, v)) => {
            out.status = if v.verified { Status::Feasible } else { Status::Inaccurate };
            out.reason = if v.verified {
                format!(
                    "{label} solved and verified in x coordinates (largest LMI eigenvalue {:.3e}, spectral abscissa {:.4}); |F| = {:.4}",
                    v.lmi_max_eig,
                    v.spectral_abscissa,
                    norm2(&c.cert.F)
                )
            } else {
                format!("{label}: the solver's solution failed verification: {}", v.failures.join("; "))
            };
            out.multipliers.insert("eta".into(), c.eta);
            out.multipliers.insert("epsilon".into(), c.cert.epsilon);
            if sys.uncertainty.has_a() {
                out.multipliers.insert("mu_a".into(), c.cert.mu_a);
            }
            if sys.uncertainty.has_b() {
                out.multipliers.insert("mu_b".into(), c.cert.mu_b);
            }
            out.multipliers.insert("kappa".into(), c.kappa);
            if method == Method::Dd {
                out.multipliers.insert("delta".into(), c.delta);
            }
            if v.verified {
                out.F = Some(c.cert.F.clone());
                out.P = Some(c.cert.P.clone());
                out.P1 = Some(c.cert.P1.clone());
                out.H = Some(c.H.clone());
                out.R = c.cert.R.clone();
            }
            out.verification = Some(v);
        }
        None => {
            out.status = if any_inaccurate { Status::Inaccurate } else { Status::Infeasible };
            out.reason = if any_inaccurate {
                format!("{label}: the solver did not reach a conclusion ({})", out.solves.join("; "))
            } else {
                format!(
                    "{label} is infeasible: the solver returned a certificate of primal infeasibility{}{} (margin {})",
                    if method == Method::Dd { format!(" for every delta in {:?}", deltas) } else { String::new() },
                    if reduced > 0 { format!(", {reduced} of {} at reduced accuracy", deltas.len()) } else { String::new() },
                    settings.margin
                )
            };
        }
    }
    Ok(())
}
