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
//!
//! # The parts
//! This file holds the methods, settings and result, the size checks, [`synthesize`] and the
//! claim of a certificate; `paper.rs` solves LMI (7) as printed over its γ grid; `lmis.rs` builds
//! the corrected LMIs (`di`, `dd`, `dd-loop`) of the notes above; `corrected.rs` solves them in
//! two stages (feasibility, moderate gain) over the `δ` scan and verifies the candidates in order
//! of their gain bound; `search.rs` is [`max_loop_delay`], the largest loop delay with a verified
//! `dd-loop` certificate.
#![allow(non_snake_case)]

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::DMatrix;
use serde::Serialize;

use crate::certificate::Verification;
use crate::error::{Error, Result};
use crate::linalg::rank;
use crate::lmi::{Solution, SolverSettings};
use crate::system::System;

mod corrected;
mod lmis;
mod paper;
mod search;

pub use search::{max_loop_delay, LoopSearch};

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
    /// The sampled class of `dd-loop` (`docs/dd-loop.md`, "The sampled class"): the loop's
    /// samples at most `period` apart, each taken up to `jitter` late and applied a constant
    /// time after its nominal instant; `None` is the fast-varying class (every `h(t) ∈ [0, h̄]`).
    pub sampling: Option<Sampling>,
    /// A given gain `F` (`m × n`) to certify instead of designing one (`dd-loop` only): the LMI
    /// with `Y = F X` imposed, so that the certificate found is of `F` itself
    /// ([`check_gain`]; `docs/dd-loop.md`, "A given gain").
    pub gain: Option<DMatrix<f64>>,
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
            sampling: None,
            gain: None,
            moderate_gain: true,
            gamma_grid: vec![0.1, 1.0, 10.0],
            dd_deltas: vec![0.03, 0.1, 0.3, 1.0, 3.0],
            solver: SolverSettings::default(),
        }
    }
}

/// The sampled class of a `dd-loop` design: the sample-and-hold of `u = F x(sₖ)` with
/// `sₖ − tₖ ∈ [0, jitter]`, `tₖ₊₁ − tₖ ≤ period`, applied on `[tₖ + η, tₖ₊₁ + η)`,
/// `η = h̄ − period − jitter` (the latency and the constant delays of the loop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sampling {
    /// The longest sampling interval `T`, seconds.
    pub period: f64,
    /// The largest sampling jitter `j`, seconds.
    pub jitter: f64,
}

impl Sampling {
    /// `η = h̄ − T − j`, the constant part of the loop delay.
    pub fn latency(&self, loop_delay: f64) -> f64 {
        loop_delay - self.period - self.jitter
    }

    /// The settings' own checks for a loop-delay bound `h̄`: `T > 0`, `j ≥ 0`, and `η ≥ j` (a
    /// sample is applied after it is taken).
    pub fn check(&self, loop_delay: f64) -> Result<()> {
        if !(self.period.is_finite() && self.period > 0.0) {
            return Err(Error::invalid("period", &format!("must be finite and > 0 (s), got {}", self.period)));
        }
        if !(self.jitter.is_finite() && self.jitter >= 0.0) {
            return Err(Error::invalid("jitter", &format!("must be finite and >= 0 (s), got {}", self.jitter)));
        }
        let eta = self.latency(loop_delay);
        if !(eta >= self.jitter - 1e-15 * loop_delay.abs().max(1.0)) {
            return Err(Error::invalid(
                "loop_delay",
                &format!(
                    "the sampled class needs loop_delay >= period + 2 jitter = {} s (a sample is applied no earlier than it is taken), got {loop_delay}",
                    self.period + 2.0 * self.jitter
                ),
            ));
        }
        Ok(())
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
    /// The sampled class the `dd-loop` certificate is for (`None`: fast-varying).
    pub sampling: Option<Sampling>,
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

/// The checks of a given gain ([`SynthesisSettings::gain`]): `dd-loop` only, `m × n`, finite.
pub fn check_gain(sys: &System, method: Method, settings: &SynthesisSettings) -> Result<()> {
    let Some(F) = &settings.gain else { return Ok(()) };
    if method != Method::DdLoop {
        return Err(Error::invalid("gain", &format!("a given gain is certified by dd-loop's LMI only, not {}", method.name())));
    }
    if F.shape() != (sys.ninputs(), sys.nstates()) {
        return Err(Error::invalid("gain", &format!("must be {} x {} (inputs x states), got {} x {}", sys.ninputs(), sys.nstates(), F.nrows(), F.ncols())));
    }
    if !F.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFinite { field: "gain".into() });
    }
    Ok(())
}

/// Synthesise a controller for `sys` with `method`.
pub fn synthesize(sys: &System, method: Method, settings: &SynthesisSettings) -> Result<Synthesis> {
    sys.validate()?;
    check_size(sys, method, settings)?;
    check_gain(sys, method, settings)?;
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
    match (method, settings.sampling, settings.loop_delay) {
        (Method::DdLoop, Some(sp), Some(h)) => sp.check(h)?,
        (Method::DdLoop, _, _) | (_, None, _) => {}
        (_, Some(_), _) => return Err(Error::invalid("period", &format!("only dd-loop designs for a sampled loop, not {}", method.name()))),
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
        sampling: settings.sampling,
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
        Method::Paper => paper::paper(sys, settings, &mut out)?,
        Method::Di | Method::Dd | Method::DdLoop => corrected::corrected(sys, method, settings, &mut out)?,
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

/// One line on a solve: Clarabel's status, iterations and time.
fn describe(sol: &Solution) -> String {
    format!("{} ({} iterations, {:.2} ms)", sol.solver_status, sol.iterations, sol.solve_time * 1e3)
}
