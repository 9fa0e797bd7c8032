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
//! The solver gets the ψ block eliminated exactly. Its rows are `ηGᵀ` against the first block and
//! `−η(1 − r)I` on the diagonal (`r` the relative margin below), so with the margin the LMI is
//! `N ⪰ 0` for `N = −(·) − δI` whose ψ diagonal is `s I`, `s = η(1 − r) − δ`. By the Schur
//! complement, `N ⪰ 0` exactly when `s > 0` and the rest of `N` less `(η²/s) GGᵀ` in the first
//! block is `⪰ 0`; as `GGᵀ ⪰ 0`, that is the same as a scalar `t ≥ η²/s` (the second-order cone
//! `‖(2η, t − s)‖ ≤ t + s`) with `t GGᵀ` added to `Φ`: the same set of `(Q, Y, H, η, μ)` (up to
//! its boundary `s = 0`), so the same optimum, with `q` fewer rows in the PSD cone.
//!
//! Where `LᵀL = diag(λ)` and `E_AᵀE_A = diag(ν)` with every `λᵢ, νᵢ > 0`, the L row and the E_A
//! row are merged the same way. They enter the Schur complement of `N` only through
//! `Q (LᵀL/(η − δ) + E_AᵀE_A/(μ_A − δ)) Q = Σᵢ qᵢqᵢᵀ/(a : b)ᵢ`, `qᵢ` the columns of `Q` and
//! `(a : b)ᵢ = aᵢbᵢ/(aᵢ + bᵢ)` the parallel sum of `aᵢ = (η − δ)/λᵢ` and `bᵢ = (μ_A − δ)/νᵢ`.
//! One row `Q` with the diagonal `−diag(g)` and `gᵢ − δ ≤ (a : b)ᵢ` gives `Σᵢ qᵢqᵢᵀ/(gᵢ − δ)`, at
//! least that term and equal to it for `gᵢ − δ = (a : b)ᵢ`; as `(a : b) = a − a²/(a + b)`, the
//! bound is `[a − (g − δ), a; a, a + b] ⪰ 0`, a second-order cone, which also forces `a, b > 0`
//! (`qᵢ ≠ 0` needs `gᵢ > δ`). So the same set again, with `n` rows instead of `2n`.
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

use crate::certificate::{verify, Certificate, LoopTerms, Verification};
use crate::error::{Error, Result};
use crate::linalg::{max_eig, norm2, pinv, rank, spd_inverse};
use crate::lmi::{Expr, Model, SolveStatus, Solution, SolverSettings, Var};
use crate::system::System;

/// Synthesis method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// LMI (7) as printed.
    Paper,
    /// The corrected delay-independent LMI.
    Di,
    /// The delay-dependent descriptor LMI.
    Dd,
    /// The delay-dependent descriptor LMI with the loop's input delay `u = F x(t − h(t))`.
    DdLoop,
}

impl Method {
    /// Parse `paper`, `di`, `dd` or `dd-loop`.
    pub fn parse(s: &str) -> Result<Method> {
        match s {
            "paper" => Ok(Method::Paper),
            "di" => Ok(Method::Di),
            "dd" => Ok(Method::Dd),
            "dd-loop" => Ok(Method::DdLoop),
            _ => Err(Error::Unknown {
                field: "method".into(),
                what: "method".into(),
                name: s.into(),
                known: "paper, di, dd, dd-loop".into(),
            }),
        }
    }

    /// Its name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Di => "di",
            Method::Dd => "dd",
            Method::DdLoop => "dd-loop",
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

/// The default stated relative margin `δ_r` of a certificate.
pub const DEFAULT_RELATIVE_MARGIN: f64 = 1e-2;

/// The synthesis asks for `DESIGN_FACTOR · δ_r`; the verification requires `δ_r`. The 10% between
/// them is left for the solver's accuracy (its tolerance, 1e-8, is far below `0.1 δ_r` in the
/// normalised variables, where `P̄ ⪰ I`) and for the round-off of rebuilding the LMI.
pub const DESIGN_FACTOR: f64 = 1.1;

/// Settings of [`synthesize`].
#[derive(Debug, Clone)]
pub struct SynthesisSettings {
    /// Strict margin `δ` of the LMI (`⪯ −δ I`) in the normalised variables.
    pub margin: f64,
    /// The stated relative margin of every certificate (see [`crate::certificate`]): the LMI
    /// must hold with `⪯ −δ_r diag(P, …, P, εI)`; the synthesis asks for
    /// [`DESIGN_FACTOR`] times it, the verification requires it.
    pub relative_margin: f64,
    /// The bound `h̄` on the loop delay of `dd-loop`, seconds (required by `dd-loop`, refused
    /// by the others).
    pub loop_delay: Option<f64>,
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
            relative_margin: DEFAULT_RELATIVE_MARGIN,
            loop_delay: None,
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
    /// `R` of `dd` and `dd-loop`.
    #[serde(skip)]
    pub R: Option<DMatrix<f64>>,
    /// The loop-delay bound `h̄` a `dd-loop` certificate covers (every `h(t) ∈ [0, h̄]`).
    pub loop_delay: Option<f64>,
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
    if matches!(method, Method::Dd | Method::DdLoop) && settings.dd_deltas.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(Error::invalid("dd_deltas", "every value must be finite and > 0"));
    }
    let r = settings.relative_margin;
    if !(r.is_finite() && (0.0..1.0).contains(&r) && r * DESIGN_FACTOR < 1.0) {
        return Err(Error::invalid(
            "relative_margin",
            &format!("must be finite, >= 0 and below {:.4} (1/{DESIGN_FACTOR}: the psi block is -(1 - {DESIGN_FACTOR} d) eps I)", 1.0 / DESIGN_FACTOR),
        ));
    }
    match (method, settings.loop_delay) {
        (Method::DdLoop, None) => return Err(Error::invalid("loop_delay", "required by dd-loop (the bound h on the loop delay, s)")),
        (Method::DdLoop, Some(h)) if !(h.is_finite() && h >= 0.0) => {
            return Err(Error::invalid("loop_delay", &format!("must be finite and >= 0, got {h}")))
        }
        (Method::DdLoop, _) => {}
        (_, Some(_)) => return Err(Error::invalid("loop_delay", &format!("only dd-loop designs for a loop delay, not {}", method.name()))),
        (_, None) => {}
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
        loop_delay: settings.loop_delay,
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
        Method::Di | Method::Dd | Method::DdLoop => corrected(sys, method, settings, &mut out)?,
    }
    if out.status == Status::Feasible {
        let (claim, why) = claim(sys);
        out.claim = claim;
        out.claim_reason = why;
    }
    out.solve_time_s = start.elapsed().as_secs_f64();
    Ok(out)
}

/// What a verified certificate of `sys` proves, and why (docs/paper.md §2).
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
    /// `S̄_h, R̄_h, S̄12` of `dd-loop`.
    loop_vars: Option<(Var, Var, Var)>,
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

/// The `di` LMI expression, with the relative margin `rel · diag(Q, Q, ηI)` added to its first
/// three blocks (the congruence `diag(P, P, ε)` maps it to `rel · diag(P, P, εI)` on `N`), for
/// `⪯ −margin I`; its ψ block is eliminated exactly and its L and E_A rows merged where they can
/// be (see the module's notes), with their scalars and second-order cones added to `md`.
fn di_lmi(sys: &System, md: &mut Model, rel: f64, margin: f64) -> (Vars, Expr) {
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
    let mut Phi = (qe.lmul(&sys.A) + ye.lmul(&sys.B)).sym2() + he.clone() + qe.clone() * rel;
    let mut row0: Vec<Option<Expr>> = vec![None, Some(qe.lmul(&sys.A1))];
    let mut diag = vec![-he + qe.clone() * rel];
    // the L row and the E_A row, merged where LᵀL and E_AᵀE_A are diagonal and positive (see the
    // module's notes)
    let (LL, EE) = (sys.L.transpose() * &sys.L, u.EA.transpose() * &u.EA);
    let positive_diagonal = |M: &DMatrix<f64>| (0..n).all(|i| (0..n).all(|j| if i == j { M[(i, i)] > 0.0 } else { M[(i, j)] == 0.0 }));
    let merged = match &mu_a {
        Some(mu) if positive_diagonal(&LL) && positive_diagonal(&EE) => {
            let less_margin = |e: Expr| e - Expr::identity(1, margin);
            let mut d = Expr::zeros(n, n);
            for i in 0..n {
                let g = md.scalar("g");
                let mut unit = DMatrix::zeros(n, n);
                unit[(i, i)] = 1.0;
                d = d - g.times(&unit);
                // g − δ ≤ a : b, the parallel sum of a = (η − δ)/λᵢ and b = (μ_A − δ)/νᵢ:
                // [a − (g − δ), a; a, a + b] ⪰ 0, as a second-order cone
                let h = less_margin(g.expr());
                let a = less_margin(eta.expr()) * (1.0 / LL[(i, i)]);
                let b = less_margin(mu.expr()) * (1.0 / EE[(i, i)]);
                md.norm_bound(a.clone() * 2.0 + b.clone() - h.clone(), vec![a * 2.0, -(h + b)]);
            }
            Phi = Phi + mu.times(&(&u.DA * u.DA.transpose()));
            row0.push(Some(qe.clone()));
            diag.push(d);
            true
        }
        _ => {
            row0.push(Some(qe.rmul(&sys.L.transpose())));
            diag.push(-eta.times_identity(n));
            false
        }
    };
    if q > 0 {
        // the ψ block [ηG; −η(1 − rel) I], eliminated: t ≥ η² / s, s = η(1 − rel) − margin
        let t = md.scalar("t_psi");
        Phi = Phi + t.times(&(&sys.G * sys.G.transpose()));
        let s = eta.expr() * (1.0 - rel) - Expr::identity(1, margin);
        md.norm_bound(t.expr() + s.clone(), vec![eta.expr() * 2.0, t.expr() - s]);
    }
    if let (Some(mu), false) = (&mu_a, merged) {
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
    let vars = Vars { main: Q, Y, H, extra: None, loop_vars: None, eta, mu_a, mu_b };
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

/// The `dd` LMI expression for a given `δ`, with the relative margin `rel · diag(P̄, P̄, P̄, ηI)`.
fn dd_lmi(sys: &System, md: &mut Model, delta: f64, rel: f64) -> (Vars, Expr) {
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
    let mut b11 = AXBY.sym2() + sb.clone() - rb.clone() + p.clone() * rel;
    let mut b12 = p.clone() - x.clone() + AXBY.t() * delta;
    let mut b22 = -x.sym2() * delta + rb.clone() * (tau * tau) + p.clone() * rel;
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
    rows[2][2] = Some(-(sb.clone() + rb.clone()) + p * rel);
    rows[3][3] = Some(-eta.times_identity(q) * (1.0 - rel));
    for (i, (c, d)) in schur_cols.into_iter().zip(schur_diag).enumerate() {
        rows[0][4 + i] = Some(c);
        rows[4 + i][4 + i] = Some(d);
    }
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: None, eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}

/// The `dd-loop` LMI (`docs/dd-loop.md`, the congruence of `Ψ_h` by `diag(X, X, X, X, X, ηI)`)
/// for a given `δ` and loop-delay bound `h`, with the relative margin
/// `rel · diag(P̄, P̄, P̄, P̄, P̄, ηI)`, on blocks `[x, ẋ, x_τ, x_h, x_h̄, ψ]` and the Schur rows.
fn dd_loop_lmi(sys: &System, md: &mut Model, delta: f64, h: f64, rel: f64) -> (Vars, Expr) {
    let n = sys.nstates();
    let m = sys.ninputs();
    let q = sys.G.ncols();
    let u = &sys.uncertainty;
    let tau = sys.tau;
    let X = md.full("X", n, n);
    let Pb = md.symmetric("Pbar", n);
    let Sb = md.symmetric("Sbar", n);
    let Rb = md.symmetric("Rbar", n);
    let Shb = md.symmetric("Shbar", n);
    let Rhb = md.symmetric("Rhbar", n);
    let S12b = md.full("S12bar", n, n);
    let Y = md.full("Y", m, n);
    let eta = md.scalar("eta");
    let (mu_a, mu_b) = uncertainty_rows(sys, md);
    let (x, p, sb, rb, y) = (X.expr(), Pb.expr(), Sb.expr(), Rb.expr(), Y.expr());
    let (sh, rh, s12) = (Shb.expr(), Rhb.expr(), S12b.expr());
    let AX = x.lmul(&sys.A);
    let BY = y.lmul(&sys.B);
    let mut b11 = AX.sym2() + sb.clone() - rb.clone() + sh.clone() - rh.clone() + p.clone() * rel;
    let mut b12 = p.clone() - x.clone() + AX.t() * delta;
    let b13 = x.lmul(&sys.A1) + rb.clone();
    let b14 = BY.clone() + rh.clone() - s12.clone();
    let b15 = s12.clone();
    let mut b22 = -x.sym2() * delta + rb.clone() * (tau * tau) + rh.clone() * (h * h) + p.clone() * rel;
    let b23 = x.lmul(&sys.A1) * delta;
    let b24 = BY * delta;
    let b33 = -(sb.clone() + rb.clone()) + p.clone() * rel;
    let b44 = -(rh.clone() * 2.0) + s12.sym2() + p.clone() * rel;
    let b45 = rh.clone() - s12.clone();
    let b55 = -(sh.clone() + rh.clone()) + p * rel;
    // Schur columns: (block row, column, diagonal)
    let mut schur: Vec<(usize, Expr, Expr)> = vec![(0, x.t().rmul(&sys.L.transpose()), -eta.times_identity(n))];
    for (mu, D, row, col, l) in [
        (&mu_a, &u.DA, 0usize, x.t().rmul(&u.EA.transpose()), u.EA.nrows()),
        (&mu_b, &u.DB, 3usize, y.t().rmul(&u.EB.transpose()), u.EB.nrows()),
    ] {
        if let Some(mu) = mu {
            let DD = D * D.transpose();
            b11 = b11 + mu.times(&DD);
            b12 = b12 + mu.times(&(&DD * delta));
            b22 = b22 + mu.times(&(&DD * (delta * delta)));
            schur.push((row, col, -mu.times_identity(l)));
        }
    }
    let k = 6 + schur.len();
    let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; k]; k];
    rows[0][0] = Some(b11);
    rows[0][1] = Some(b12);
    rows[0][2] = Some(b13);
    rows[0][3] = Some(b14);
    rows[0][4] = Some(b15);
    rows[0][5] = Some(eta.times(&sys.G));
    rows[1][1] = Some(b22);
    rows[1][2] = Some(b23);
    rows[1][3] = Some(b24);
    rows[1][5] = Some(eta.times(&(&sys.G * delta)));
    rows[2][2] = Some(b33);
    rows[3][3] = Some(b44);
    rows[3][4] = Some(b45);
    rows[4][4] = Some(b55);
    rows[5][5] = Some(-eta.times_identity(q) * (1.0 - rel));
    for (i, (r, c, d)) in schur.into_iter().enumerate() {
        rows[r][6 + i] = Some(c);
        rows[6 + i][6 + i] = Some(d);
    }
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: Some((Shb, Rhb, S12b)), eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}

/// A candidate certificate from one solve.
struct Candidate {
    cert: Certificate,
    H: DMatrix<f64>,
    dd: bool,
    /// From the moderate-gain stage.
    stage2: bool,
    kappa: f64,
    delta: f64,
    eta: f64,
}

fn build_model(sys: &System, method: Method, delta: f64, settings: &SynthesisSettings, gain_stage: bool) -> (Model, Vars, Option<Var>) {
    let mut md = Model::new();
    let rel = settings.relative_margin * DESIGN_FACTOR;
    let (vars, lmi) = match method {
        Method::Dd => dd_lmi(sys, &mut md, delta, rel),
        Method::DdLoop => dd_loop_lmi(sys, &mut md, delta, settings.loop_delay.unwrap_or(0.0), rel),
        _ => di_lmi(sys, &mut md, rel, settings.margin),
    };
    md.neg_def(lmi, settings.margin);
    // normalisation of the homogeneous LMI
    md.pos_def(vars.main.expr(), 1.0);
    if let Some((_, R)) = &vars.extra {
        md.pos_def(R.expr(), settings.margin);
        md.pos_def(vars.H.expr(), settings.margin);
    }
    if let Some((Sh, Rh, S12)) = &vars.loop_vars {
        md.pos_def(Sh.expr(), settings.margin);
        md.pos_def(Rh.expr(), settings.margin);
        // the reciprocally convex coupling [R̄_h, S̄12; S̄12ᵀ, R̄_h] ⪰ 0
        let (rh, s12) = (Rh.expr(), S12.expr());
        md.psd(Expr::sym_blocks(&[vec![Some(rh.clone()), Some(s12)], vec![None, Some(rh)]]));
    }
    let kappa = gain_stage.then(|| {
        let kappa = md.scalar("kappa");
        let (m, n) = (sys.ninputs(), sys.nstates());
        let y = vars.Y.expr();
        if m == 1 {
            // ‖Y‖ ≤ κ for a row Y: a second-order cone, the same set as the PSD block below
            md.norm_bound(kappa.expr(), (0..n).map(|j| y.entry(0, j)).collect());
        } else {
            let bound = Expr::sym_blocks(&[
                vec![Some(kappa.times_identity(m)), Some(y.clone())],
                vec![None, Some(kappa.times_identity(n))],
            ]);
            md.psd(bound);
        }
        md.minimize(kappa.expr());
        kappa
    });
    (md, vars, kappa)
}

fn sym_part(M: &DMatrix<f64>) -> DMatrix<f64> {
    (M + M.transpose()) * 0.5
}

fn candidate(method: Method, delta: f64, vars: &Vars, sol: &Solution, kappa: Option<&Var>, settings: &SynthesisSettings) -> Option<Candidate> {
    let eta = sol.scalar(&vars.eta);
    let mu_a = vars.mu_a.as_ref().map_or(0.0, |v| sol.scalar(v));
    let mu_b = vars.mu_b.as_ref().map_or(0.0, |v| sol.scalar(v));
    let Y = sol.value(&vars.Y);
    let H = sol.value(&vars.H);
    let main = sol.value(&vars.main);
    let (cert, dd) = match (&vars.extra, method) {
        (Some((X, R)), Method::Dd | Method::DdLoop) => {
            let X = sol.value(X);
            let Xi = X.clone().try_inverse()?;
            let back = |M: DMatrix<f64>| Xi.transpose() * M * &Xi;
            let P = back(main.clone());
            let S = back(H.clone());
            let R = back(sol.value(R));
            let loop_terms = match &vars.loop_vars {
                Some((Sh, Rh, S12)) => Some(LoopTerms {
                    h: settings.loop_delay.unwrap_or(0.0),
                    S: sym_part(&back(sol.value(Sh))),
                    R: sym_part(&back(sol.value(Rh))),
                    S12: back(sol.value(S12)),
                }),
                None => None,
            };
            (
                Certificate {
                    F: &Y * &Xi,
                    P: sym_part(&P),
                    P1: sym_part(&S),
                    R: Some(sym_part(&R)),
                    P2: Some(Xi),
                    delta,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                    loop_terms,
                    margin: settings.relative_margin,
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
                    P1: sym_part(&P1),
                    P,
                    R: None,
                    P2: None,
                    delta: 0.0,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                    loop_terms: None,
                    margin: settings.relative_margin,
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
        stage2: kappa.is_some(),
        cert,
        H,
        dd,
        delta,
        eta,
    })
}

fn corrected(sys: &System, method: Method, settings: &SynthesisSettings, out: &mut Synthesis) -> Result<()> {
    let scan = matches!(method, Method::Dd | Method::DdLoop);
    let deltas: Vec<f64> = if scan { settings.dd_deltas.clone() } else { vec![0.0] };
    // every solved stage gives a candidate; they are verified in order of gain bound κ
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut any_inaccurate = false;
    let mut reduced = 0;
    // With the moderate-gain stage, it is solved first: its constraints are stage 1's plus
    // `[κI, Y; Yᵀ, κI] ⪰ 0`, which any `Y` meets for a large enough `κ`, so it is feasible
    // exactly when stage 1 is, and its optimum has the smallest gain bound of every point stage 1
    // could return (`κ₂ ≤ ‖Y₁‖`). Stage 1 is solved only where it could still matter: for a `δ`
    // whose stage 2 did not conclude, or whose stage-2 candidate failed verification (it is then
    // verified in its place in the order of `κ`). So the certificate chosen is the one the eager
    // order (stage 1, then stage 2, for every `δ`) chose, with one solve per `δ` when stage 2
    // verifies.
    let mut pending: Vec<(f64, String)> = Vec::new(); // δ whose stage 1 is still unsolved
    let stage1 = |delta: f64, tag: &str, out: &mut Synthesis, any_inaccurate: &mut bool, reduced: &mut usize| -> Result<Option<Candidate>> {
        let (md, vars, _) = build_model(sys, method, delta, settings, false);
        let sol = md.solve(settings.solver)?;
        out.iterations += sol.iterations;
        out.solves.push(format!("{} stage 1{tag}: {}", method.name(), describe(&sol)));
        if sol.status.is_infeasible() {
            *reduced += usize::from(sol.status == SolveStatus::AlmostInfeasible);
            return Ok(None);
        }
        if !sol.status.is_solved() {
            *any_inaccurate = true;
            return Ok(None);
        }
        Ok(candidate(method, delta, &vars, &sol, None, settings))
    };
    for &delta in &deltas {
        let tag = if scan { format!(" delta={delta}") } else { String::new() };
        if !settings.moderate_gain {
            candidates.extend(stage1(delta, &tag, out, &mut any_inaccurate, &mut reduced)?);
            continue;
        }
        // stage 2: moderate gain (feasible exactly when stage 1 is)
        let (md2, vars2, kappa) = build_model(sys, method, delta, settings, true);
        let sol2 = md2.solve(settings.solver)?;
        out.iterations += sol2.iterations;
        out.solves.push(format!("{} stage 2{tag}: {}", method.name(), describe(&sol2)));
        if sol2.status.is_infeasible() {
            reduced += usize::from(sol2.status == SolveStatus::AlmostInfeasible);
            continue;
        }
        match sol2.status.is_solved().then(|| candidate(method, delta, &vars2, &sol2, kappa.as_ref(), settings)).flatten() {
            Some(c) => {
                candidates.push(c);
                pending.push((delta, tag));
            }
            // no stage-2 candidate: stage 1 decides this δ, as before
            None => candidates.extend(stage1(delta, &tag, out, &mut any_inaccurate, &mut reduced)?),
        }
    }
    candidates.sort_by(|a, b| a.kappa.total_cmp(&b.kappa));
    let mut chosen: Option<(Candidate, Verification)> = None;
    let mut queue: std::collections::VecDeque<Candidate> = candidates.into();
    while let Some(c) = queue.pop_front() {
        let v = verify(sys, &c.cert, c.dd);
        let ok = v.verified;
        let failed_stage2 = !ok && c.stage2;
        let delta = c.delta;
        if chosen.is_none() || ok {
            chosen = Some((c, v));
        }
        if ok {
            break;
        }
        if failed_stage2 {
            // its stage 1, solved now, in its place by κ (never below this one: κ₂ ≤ ‖Y₁‖)
            if let Some(i) = pending.iter().position(|(d, _)| *d == delta) {
                let (d, tag) = pending.remove(i);
                if let Some(c1) = stage1(d, &tag, out, &mut any_inaccurate, &mut reduced)? {
                    let at = queue.iter().position(|q| q.kappa > c1.kappa).unwrap_or(queue.len());
                    queue.insert(at, c1);
                }
            }
        }
    }
    let label = match method {
        Method::Dd => "delay-dependent descriptor LMI".to_string(),
        Method::DdLoop => format!("loop-delay descriptor LMI (h <= {} s)", settings.loop_delay.unwrap_or(0.0)),
        _ => "corrected delay-independent LMI".to_string(),
    };
    match chosen {
        Some((c, v)) => {
            out.status = if v.verified { Status::Feasible } else { Status::Inaccurate };
            out.reason = if v.verified {
                format!(
                    "{label} solved and verified in x coordinates with relative margin {:.3e} >= the stated {:.1e} (largest LMI eigenvalue {:.3e}, spectral abscissa {:.4}); |F| = {:.4}",
                    v.achieved_margin,
                    v.margin,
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
            if scan {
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
                    "{label} is infeasible: the solver returned a certificate of primal infeasibility{}{} (margin {}, relative margin {})",
                    if scan { format!(" for every delta in {:?}", deltas) } else { String::new() },
                    if reduced > 0 { format!(", {reduced} of {} at reduced accuracy", deltas.len()) } else { String::new() },
                    settings.margin,
                    settings.relative_margin
                )
            };
        }
    }
    Ok(())
}

fn synthesize_check(sys: &System, settings: &SynthesisSettings) -> Result<()> {
    sys.validate()?;
    let s = SynthesisSettings { loop_delay: Some(0.0), ..settings.clone() };
    if !(s.margin.is_finite() && s.margin > 0.0) {
        return Err(Error::invalid("margin", "must be finite and > 0"));
    }
    if s.dd_deltas.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(Error::invalid("dd_deltas", "every value must be finite and > 0"));
    }
    let r = s.relative_margin;
    if !(r.is_finite() && (0.0..1.0).contains(&r) && r * DESIGN_FACTOR < 1.0) {
        return Err(Error::invalid("relative_margin", &format!("must be finite, >= 0 and below {:.4}", 1.0 / DESIGN_FACTOR)));
    }
    Ok(())
}

/// The search of [`max_loop_delay`]: every probe and the bracket it ended on.
#[derive(Debug, Clone, Serialize)]
pub struct LoopSearch {
    /// The largest `h̄` probed with a verified certificate (the certified margin), or `None`
    /// when even `h̄ = 0` has none.
    pub certified: Option<f64>,
    /// The smallest `h̄` probed without one (`None`: certified up to `upper`).
    pub refused: Option<f64>,
    /// The bisection stops when `refused − certified ≤ resolution`.
    pub resolution: f64,
    /// The largest `h̄` tried.
    pub upper: f64,
    /// `(h̄, verified certificate found)` in the order probed.
    pub probes: Vec<(f64, bool)>,
}

/// The largest loop-delay bound `h̄ ≤ upper` with a verified `dd-loop` certificate, by growing
/// `h̄` from 1 ms by doubling until a probe fails, then bisecting to `resolution`; each probe is a
/// stage-1 solve and verification over the `δ` scan, stopping at the first verified certificate
/// (so every `h̄` reported certified has its own verified certificate). The returned synthesis is the one at the certified `h̄`, with the
/// moderate-gain stage when `settings` asks for it. Feasibility is assumed monotone in `h̄` for the
/// bisection only; what is reported holds regardless (the certificate is at that `h̄`).
pub fn max_loop_delay(sys: &System, settings: &SynthesisSettings, upper: f64, resolution: f64) -> Result<(Synthesis, LoopSearch)> {
    // the settings' own checks, once (a probe bypasses synthesize)
    synthesize_check(sys, settings)?;
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("loop_delay_upper", &format!("must be finite and > 0, got {upper}")));
    }
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(Error::invalid("loop_delay_resolution", &format!("must be finite and > 0, got {resolution}")));
    }
    let start = Instant::now();
    let mut probes = Vec::new();
    let mut iterations = 0;
    // a probe: stage 1 over the δ scan, stopping at the first verified certificate
    let mut probe = |h: f64, probes: &mut Vec<(f64, bool)>| -> Result<bool> {
        let s = SynthesisSettings { loop_delay: Some(h), moderate_gain: false, ..settings.clone() };
        let mut ok = false;
        for &delta in &s.dd_deltas {
            let (md, vars, _) = build_model(sys, Method::DdLoop, delta, &s, false);
            let sol = md.solve(s.solver)?;
            iterations += sol.iterations;
            if !sol.status.is_solved() {
                continue;
            }
            if let Some(c) = candidate(Method::DdLoop, delta, &vars, &sol, None, &s) {
                if verify(sys, &c.cert, true).verified {
                    ok = true;
                    break;
                }
            }
        }
        probes.push((h, ok));
        Ok(ok)
    };
    let mut lo: Option<f64> = None;
    let mut hi: Option<f64> = None;
    if probe(0.0, &mut probes)? {
        lo = Some(0.0);
        let mut h = 1e-3f64.min(upper);
        loop {
            if probe(h, &mut probes)? {
                lo = Some(h);
                if h >= upper {
                    break;
                }
                h = (2.0 * h).min(upper);
            } else {
                hi = Some(h);
                break;
            }
        }
        if let (Some(mut l), Some(mut u)) = (lo, hi) {
            while u - l > resolution {
                let mid = 0.5 * (l + u);
                if probe(mid, &mut probes)? {
                    l = mid;
                } else {
                    u = mid;
                }
            }
            lo = Some(l);
            hi = Some(u);
        }
    } else {
        hi = Some(0.0);
    }
    let h = lo.unwrap_or(0.0);
    let mut out = synthesize(sys, Method::DdLoop, &SynthesisSettings { loop_delay: Some(h), ..settings.clone() })?;
    out.iterations += iterations;
    out.solves.insert(
        0,
        format!(
            "dd-loop search: {} probes ({}), certified h = {}, first refused h = {}",
            probes.len(),
            probes.iter().map(|(h, ok)| format!("{h:.6}:{}", if *ok { "ok" } else { "no" })).collect::<Vec<_>>().join(" "),
            lo.map_or("none".into(), |v| format!("{v:.6}")),
            hi.map_or("none".into(), |v| format!("{v:.6}"))
        ),
    );
    out.solve_time_s = start.elapsed().as_secs_f64();
    Ok((out, LoopSearch { certified: lo, refused: hi, resolution, upper, probes }))
}
