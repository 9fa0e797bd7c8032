//! The fast-varying class at order 1: `ẋ = A x + A_d x(t − h(t))` for every measurable
//! `0 ≤ h(t) ≤ h̄`, varying however fast, by the functional
//! ```text
//! V = ζᵀPζ + ∫_{t−h̄}^t xᵀSx + h̄ ∫_{−h̄}^0 ∫_{t+θ}^t ẋᵀRẋ,    ζ = (x, ∫_{t−h̄}^t x),
//! ```
//! the Wirtinger-based (order-1 Bessel–Legendre) inequality on both parts of the double integral
//! and the reciprocally convex bound (Seuret and Gouaisbaut, "Wirtinger-based integral inequality:
//! application to time-delay systems", Automatica 49, 2013); derived in `docs/delay-classes.md`.
//! With `ξ = (x, x(t − h), x(t − h̄), ν₁, ν₂)`, `ν₁` the mean of `x` over `[t − h, t]` and `ν₂` over
//! `[t − h̄, t − h]`, `V̇ ≤ ξᵀΦ(h)ξ`,
//! ```text
//! Φ(h) = He(Z(h)ᵀPŻ) + E₀ᵀSE₀ − E₂ᵀSE₂ + h̄² F₀ᵀRF₀ − Gᵀ [R̃ X; Xᵀ R̃] G,   R̃ = diag(R, 3R),
//! ```
//! `Z(h) = (E₀; h E₃ + (h̄ − h) E₄)`, `Ż = (F₀; E₀ − E₂)`, `G` the rows `x − x_h`,
//! `x + x_h − 2ν₁`, `x_h − x_{h̄}`, `x_h + x_{h̄} − 2ν₂`. Only `Z` depends on `h(t)`, affinely:
//! `Φ(0) ≺ 0` and `Φ(h̄) ≺ 0` cover every `h(t)`, and the derivative holds whatever `ḣ`.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::{check_rel, from_rows, negative_with_room, rows, DelaySystem};
use crate::error::{Error, Result};
use crate::linalg::{max_eig, min_eig, norm2, sym};
use crate::lmi::{Expr, Model, SolverSettings};

/// A certificate of the fast-varying class at order 1: `0 ≤ h(t) ≤ upper`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WirtingerCertificate {
    pub upper: f64,
    /// `P` of side `2n`.
    pub P: Vec<Vec<f64>>,
    pub S: Vec<Vec<f64>>,
    pub R: Vec<Vec<f64>>,
    /// `X` of side `2n` (the reciprocally convex coupling of `R̃ = diag(R, 3R)`).
    pub X: Vec<Vec<f64>>,
    pub relative_margin: f64,
    /// The largest `ρ` with `Φ(h) ⪯ −ρ diag(P₁₁, …)` at both vertices (where `P₁₁ = I`).
    pub margin_found: f64,
}

/// The selector of block `b` of `m` blocks of side `n` (`n × m n`).
pub(crate) fn sel(n: usize, b: usize, m: usize) -> DMatrix<f64> {
    let mut M = DMatrix::zeros(n, m * n);
    M.view_mut((0, b * n), (n, n)).fill_with_identity();
    M
}

/// `[R̃ X; Xᵀ R̃]`, `R̃ = diag(R, 3R)`: the reciprocally convex coupling of the two Wirtinger bounds.
pub(crate) fn coupling(R: &Expr, X: &Expr, n: usize) -> Expr {
    let mut L0 = DMatrix::zeros(2 * n, n);
    L0.view_mut((0, 0), (n, n)).fill_with_identity();
    let mut L1 = DMatrix::zeros(2 * n, n);
    L1.view_mut((n, 0), (n, n)).fill_with_identity();
    let Rt = R.lmul(&L0).rmul(&L0.transpose()) + R.lmul(&L1).rmul(&L1.transpose()) * 3.0;
    Expr::sym_blocks(&[vec![Some(Rt.clone()), Some(X.clone())], vec![None, Some(Rt)]])
}

/// `Φ(h)` of the module doc at `h` for the bound `h̄ = hbar`, for expressions (or constants).
pub(crate) fn phi(sys: &DelaySystem, hbar: f64, h: f64, P: &Expr, S: &Expr, R: &Expr, X: &Expr) -> Expr {
    let n = sys.n();
    let E: Vec<DMatrix<f64>> = (0..5).map(|b| sel(n, b, 5)).collect();
    let F0 = &sys.A * &E[0] + &sys.Ad * &E[1];
    let mut Z = DMatrix::zeros(2 * n, 5 * n);
    Z.view_mut((0, 0), (n, 5 * n)).copy_from(&E[0]);
    Z.view_mut((n, 0), (n, 5 * n)).copy_from(&(&E[3] * h + &E[4] * (hbar - h)));
    let mut Zd = DMatrix::zeros(2 * n, 5 * n);
    Zd.view_mut((0, 0), (n, 5 * n)).copy_from(&F0);
    Zd.view_mut((n, 0), (n, 5 * n)).copy_from(&(&E[0] - &E[2]));
    let mut G = DMatrix::zeros(4 * n, 5 * n);
    G.view_mut((0, 0), (n, 5 * n)).copy_from(&(&E[0] - &E[1]));
    G.view_mut((n, 0), (n, 5 * n)).copy_from(&(&E[0] + &E[1] - &E[3] * 2.0));
    G.view_mut((2 * n, 0), (n, 5 * n)).copy_from(&(&E[1] - &E[2]));
    G.view_mut((3 * n, 0), (n, 5 * n)).copy_from(&(&E[1] + &E[2] - &E[4] * 2.0));
    let q = |Y: &Expr, L: &DMatrix<f64>| Y.lmul(&L.transpose()).rmul(L);
    P.lmul(&Z.transpose()).rmul(&Zd).sym2() + q(S, &E[0]) - q(S, &E[2]) + q(R, &F0) * (hbar * hbar) - q(&coupling(R, X, n), &G)
}

/// `diag(P₁₁, …, P₁₁)` of side `5n` (the scale of the stated margin), `P₁₁` the top block of `P`.
pub(crate) fn scale(P: &Expr, n: usize) -> Expr {
    let mut L = DMatrix::zeros(2 * n, n);
    L.view_mut((0, 0), (n, n)).fill_with_identity();
    super::repeated(&P.lmul(&L.transpose()).rmul(&L), n, 5)
}

/// The model every order-1 functional starts from: its variables `[P, S, R, X]` (`P` of side
/// `2n`, `S`, `R` of side `n`, `X` of side `2n`) with `P₁₁ ⪰ I` (the scale), `P ≻ 0`, `S, R ≻ 0`
/// and the coupling `[R̃ X; Xᵀ R̃] ⪰ 0`; the caller adds its vertices.
pub(crate) fn model(n: usize) -> (Model, [Expr; 4]) {
    let mut md = Model::new();
    let P = md.symmetric("P", 2 * n).expr();
    let S = md.symmetric("S", n).expr();
    let R = md.symmetric("R", n).expr();
    let X = md.full("X", 2 * n, 2 * n).expr();
    let mut L = DMatrix::zeros(2 * n, n);
    L.view_mut((0, 0), (n, n)).fill_with_identity();
    md.pos_def(P.lmul(&L.transpose()).rmul(&L), 1.0);
    md.pos_def(P.clone(), 1e-9);
    md.pos_def(S.clone(), 1e-9);
    md.pos_def(R.clone(), 1e-9);
    md.pos_def(coupling(&R, &X, n), 0.0);
    (md, [P, S, R, X])
}

/// Solve for a certificate at the bound `h̄ = upper`; `None` when the solver finds none or it
/// fails [`verify`].
pub fn certify(sys: &DelaySystem, upper: f64, rel: f64, solver: SolverSettings) -> Result<Option<WirtingerCertificate>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    check_rel(rel)?;
    crate::limits::check()?;
    let n = sys.n();
    let (mut md, [P, S, R, X]) = model(n);
    for h in [0.0, upper] {
        md.neg_def(phi(sys, upper, h, &P, &S, &R, &X) + scale(&P, n) * (rel * 1.01 + 1e-9), 0.0);
    }
    let sol = md.solve(solver)?;
    if !sol.status.is_solved() {
        return Ok(None);
    }
    let mut c = WirtingerCertificate {
        upper, P: rows(&sym(&sol.eval(&P))), S: rows(&sym(&sol.eval(&S))), R: rows(&sym(&sol.eval(&R))), X: rows(&sol.eval(&X)),
        relative_margin: rel, margin_found: 0.0,
    };
    Ok(verify(sys, &c)?.map(|rho| {
        c.margin_found = rho;
        c
    }))
}

/// Rebuild `Φ` at `h = 0` and `h = h̄` from the certificate's matrices and check both
/// `⪯ −ρ diag(P₁₁, …)`, `ρ ≥` the stated margin (where `P₁₁ = I`), `P ≻ 0`, `S, R ⪰ 0` and the
/// coupling `[R̃ X; Xᵀ R̃] ⪰ 0`.
pub fn verify(sys: &DelaySystem, c: &WirtingerCertificate) -> Result<Option<f64>> {
    if !(c.upper.is_finite() && c.upper > 0.0) {
        return Err(Error::invalid("certificate.upper", "must be finite and > 0"));
    }
    check_rel(c.relative_margin)?;
    let n = sys.n();
    let P = sym(&from_rows("P", &c.P, 2 * n, 2 * n)?);
    let S = sym(&from_rows("S", &c.S, n, n)?);
    let R = sym(&from_rows("R", &c.R, n, n)?);
    let X = from_rows("X", &c.X, 2 * n, 2 * n)?;
    if !(min_eig(&P) > 0.0 && min_eig(&S) >= 0.0 && min_eig(&R) >= 0.0 && coupling_holds(&R, &X, n)) {
        return Ok(None);
    }
    let k = Expr::constant;
    let rho = vertex_margin(&P, n, c.upper, |h| phi(sys, c.upper, h, &k(&P), &k(&S), &k(&R), &k(&X)).value(&[]));
    Ok(rho.filter(|&rho| rho >= c.relative_margin))
}

/// `[R̃ X; Xᵀ R̃] ⪰ 0` for the constants `R`, `X`, to the round-off of its norm.
pub(crate) fn coupling_holds(R: &DMatrix<f64>, X: &DMatrix<f64>, n: usize) -> bool {
    let k = Expr::constant;
    let C = sym(&coupling(&k(R), &k(X), n).value(&[]));
    min_eig(&C) >= -1e-12 * norm2(&C)
}

/// The largest `ρ` with `Φ(h) ⪯ −ρ diag(P₁₁, …)` (in the coordinates where `P₁₁ = I`) at both
/// vertices `h = 0` and `h = h̄ = upper`, `Φ(h)` of side `5n` given by `phi`; `None` when `P₁₁`
/// is not positive definite or a vertex is not negative with room.
pub(crate) fn vertex_margin(P: &DMatrix<f64>, n: usize, upper: f64, phi: impl Fn(f64) -> DMatrix<f64>) -> Option<f64> {
    let P11 = P.view((0, 0), (n, n)).into_owned();
    let Li = P11.cholesky()?.l().try_inverse()?;
    let mut T = DMatrix::zeros(5 * n, 5 * n);
    for b in 0..5 {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Li);
    }
    let mut rho = f64::INFINITY;
    for h in [0.0, upper] {
        let Ms = sym(&(&T * phi(h) * T.transpose()));
        if !negative_with_room(&Ms) {
            return None;
        }
        rho = rho.min(-max_eig(&Ms));
    }
    Some(rho)
}

/// The largest certified `h̄`, bisected to `resolution · hi` below the exact constant-delay
/// window's top `hi` (constant delays are members of the class); `None` when `h = 0` is unstable
/// or nothing is certified.
pub fn max_delay(sys: &DelaySystem, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<(Option<(f64, f64)>, Option<WirtingerCertificate>)> {
    let (exact, tol) = super::from_zero_window(sys, upper, resolution)?;
    let (Some((_, hi)), Some(tol)) = (exact, tol) else { return Ok((exact, None)) };
    Ok((exact, super::bisect(0.0, hi, 0.5 * hi, tol, |h| certify(sys, h, rel, solver))?))
}
