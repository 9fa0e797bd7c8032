//! The fast-varying class at a Bessel–Legendre order `N ≥ 2`: `ẋ = A x + A_d x(t − h(t))` for
//! every measurable `0 ≤ h(t) ≤ h̄`, varying however fast, by the functional
//! ```text
//! V = ζᵀPζ + ∫_{t−h̄}^t xᵀSx + h̄ ∫_{−h̄}^0 ∫_{t+θ}^t ẋᵀRẋ,
//! ζ = (x, y₀, …, y_{N−1}),   y_k = ∫_{t−h̄}^t L_k((s − t + h̄)/h̄) x(s) ds,
//! ```
//! `L_k` the Legendre polynomials shifted to `[0, 1]` (`L_k(1) = 1`), derived in
//! `docs/delay-classes.md` ("Fast-varying delays", orders 2 and 3). Order 1 is [`super::wirtinger`].
//!
//! The moments `y_k` are over the fixed window `[t − h̄, t]`, so `V` does not depend on `h(t)`
//! and its derivative holds whatever `ḣ`: `ẏ_k = x − (−1)ᵏ x(t − h̄) − (1/h̄) Σ_{i<k} (2i + 1)
//! (1 − (−1)^{k+i}) y_i`. The window splits at `t − h(t)` into `[t − h, t]` and `[t − h̄, t − h]`;
//! with `ξ = (x, x_h, x_{h̄}, Ω¹₀, …, Ω¹_{N−1}, Ω²₀, …, Ω²_{N−1})` (`Ωᵖ_i` the normalised Legendre
//! moments of `x` over part `p`), the Bessel–Legendre inequality of order `N` on each part and
//! the reciprocally convex bound give `V̇ ≤ ξᵀΦ(α)ξ`, `α = h/h̄`,
//! ```text
//! Φ(α) = He(Z(α)ᵀPŻ(α)) + E₀ᵀSE₀ − E₂ᵀSE₂ + h̄² F₀ᵀRF₀ − Gᵀ [R̃ X; Xᵀ R̃] G,   R̃ = diag((2k + 1)R)_{k ≤ N},
//! ```
//! `ζ = Z(α)ξ` (each `y_k` the two parts' moments with coefficients polynomial in `α`, of degree
//! up to `k + 1`), `ζ̇ = Ż(α)ξ`, `G` the rows `χᵖ_k` of the inequality. Beyond order 1, `Φ` is a
//! matrix polynomial in `α` of degree `2N − 1`, no longer affine: its two vertices do not cover
//! the delays between. It is negative on `[0, 1]` when, with `Z_d = (I, αI, …, α^d I)`,
//! `d = N − 1`,
//! ```text
//! −Φ(α) − ρ D = α Z_dᵀ Q₀ Z_d + (1 − α) Z_dᵀ Q₁ Z_d,   Q₀, Q₁ ⪰ 0
//! ```
//! (the two sides' coefficients of each power of `α` equal; `D = diag(P₁₁, …)`, `ρ` the stated
//! decay): the right side is positive semidefinite for every `α ∈ [0, 1]`, a sum-of-squares
//! certificate in the form of Lukács's theorem for polynomials non-negative on an interval. The
//! hierarchy is monotone in `N` up to the margin: the inequality of order `N + 1` bounds the
//! integral at least as tightly, so from a certificate of order `N` one of order `N + 1` follows at
//! a smaller decay (its new moments' blocks need room of their own), not at the same one.
//!
//! **The rate-bounded class** (`ḣ ≤ μ < 1`) at the same orders adds, as at order 1
//! ([`super::rate`]), `∫_{t−h(t)}^t (x(t); x(s))ᵀ Q (x(t); x(s)) ds`, `Q ⪰ 0`: it adds
//! `W₀ᵀQW₀ − (1 − μ) W_hᵀQW_h + α h̄ He(F̂ᵀQW_ν)` to `Φ(α)` (`W₀ = (x; x)`, `W_h = (x; x_h)`,
//! `W_ν = (x; Ω¹₀)`, `F̂ = (ẋ; 0)`; `ḣ` enters through `−(1 − ḣ)(x; x_h)ᵀQ(x; x_h)` only, of one
//! sign), of degree 1 in `α`: the same sum of squares covers it.
//! [`verify`] rebuilds the coefficients of `Φ` from `P, S, R, X` (interpolating
//! its values at `2N` points, exact for a polynomial of that degree), takes the stored `Q₀, Q₁`,
//! and bounds the identity's residual and any negative eigenvalue of the `Q`'s (round-off):
//! `Φ(α) ⪯ −(ρ − Σ_e ‖Res_e‖ − N max(0, −λ_min(Q₀), −λ_min(Q₁))) D` on `[0, 1]`.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::wirtinger::sel;
use super::{check_rel, from_rows, rows, DelaySystem};
use crate::error::{Error, Result};
use crate::linalg::{max_eig, min_eig, norm2, sym};
use crate::lmi::{Expr, Model, SolverSettings};

/// The highest order of this class (the polynomial's degree `2N − 1` and the sum of squares'
/// side `N (3 + 2N) n` grow with it: order 3 takes about 10 s a solve on two states).
pub const MAX_ORDER: usize = 3;

/// A certificate of the fast-varying class at order `N ≥ 2`: `0 ≤ h(t) ≤ upper`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LegendreCertificate {
    pub upper: f64,
    pub order: usize,
    /// `P` of side `(N + 1) n`.
    pub P: Vec<Vec<f64>>,
    pub S: Vec<Vec<f64>>,
    pub R: Vec<Vec<f64>>,
    /// `X` of side `(N + 1) n` (the reciprocally convex coupling of `R̃`).
    pub X: Vec<Vec<f64>>,
    /// The sum-of-squares matrices `Q₀`, `Q₁` of side `N (3 + 2N) n`.
    pub Q0: Vec<Vec<f64>>,
    pub Q1: Vec<Vec<f64>>,
    /// The decay `ρ` of the identity (what the solve imposed).
    pub rho: f64,
    /// The rate-bounded class: the bound `μ` on `ḣ` and the weight `Q` (side `2n`) of its term;
    /// both absent in the fast-varying class.
    #[serde(default)]
    pub rate: Option<f64>,
    #[serde(default)]
    pub Q: Option<Vec<Vec<f64>>>,
    pub relative_margin: f64,
    /// The decay the verification proves, `ρ` less the identity's residual, in the coordinates
    /// where `P₁₁ = I`.
    pub margin_found: f64,
}

/// `L_k(u)`, the Legendre polynomial of degree `k` shifted to `[0, 1]` (`L_k(1) = 1`).
fn legendre(k: usize, u: f64) -> f64 {
    let x = 2.0 * u - 1.0;
    let (mut p0, mut p1) = (1.0, x);
    if k == 0 {
        return 1.0;
    }
    for j in 1..k {
        let p2 = ((2 * j + 1) as f64 * x * p1 - j as f64 * p0) / (j + 1) as f64;
        p0 = p1;
        p1 = p2;
    }
    p1
}

/// `∫₀¹ f`, Gauss–Legendre with 8 points: exact for polynomials of degree up to 15.
fn gauss(f: impl Fn(f64) -> f64) -> f64 {
    const X: [f64; 4] = [0.1834346424956498, 0.525532409916329, 0.7966664774136267, 0.9602898564975363];
    const W: [f64; 4] = [0.362683783378362, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763];
    X.iter().zip(W).map(|(x, w)| 0.5 * w * (f(0.5 - 0.5 * x) + f(0.5 + 0.5 * x))).sum()
}

/// The blocks of `ξ`: `x, x_h, x_{h̄}`, the `N` moments of each part.
fn blocks(N: usize) -> usize {
    3 + 2 * N
}

/// `Z(α)` and `Ż(α)` (each `(N + 1) n × (3 + 2N) n`): `ζ = Zξ`, `ζ̇ = Żξ`.
fn z_matrices(sys: &DelaySystem, hbar: f64, N: usize, alpha: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = sys.n();
    let m = blocks(N);
    let E = |b: usize| sel(n, b, m);
    let om = |p: usize, i: usize| E(3 + (p - 1) * N + i);
    let F0 = &sys.A * E(0) + &sys.Ad * E(1);
    // y_k = h̄ [α Σ_i c¹_{ki} Ω¹_i + (1 − α) Σ_i c²_{ki} Ω²_i], c^p_{ki} = (2i + 1) ∫₀¹ L_k(u(v)) L_i(v) dv,
    // u = (1 − α) + α v on [t − h, t], u = (1 − α) v on [t − h̄, t − h]
    let y: Vec<DMatrix<f64>> = (0..N)
        .map(|k| {
            let mut Y = DMatrix::zeros(n, m * n);
            for i in 0..=k {
                let c1 = (2 * i + 1) as f64 * gauss(|v| legendre(k, 1.0 - alpha + alpha * v) * legendre(i, v));
                let c2 = (2 * i + 1) as f64 * gauss(|v| legendre(k, (1.0 - alpha) * v) * legendre(i, v));
                Y += om(1, i) * (hbar * alpha * c1) + om(2, i) * (hbar * (1.0 - alpha) * c2);
            }
            Y
        })
        .collect();
    let mut Z = DMatrix::zeros((N + 1) * n, m * n);
    let mut Zd = DMatrix::zeros((N + 1) * n, m * n);
    Z.view_mut((0, 0), (n, m * n)).copy_from(&E(0));
    Zd.view_mut((0, 0), (n, m * n)).copy_from(&F0);
    // ẏ_k: the Bessel–Legendre row of the window [t − h̄, t] with its moments y_i / h̄
    let means: Vec<DMatrix<f64>> = y.iter().map(|yi| yi / hbar).collect();
    for k in 0..N {
        Z.view_mut(((k + 1) * n, 0), (n, m * n)).copy_from(&y[k]);
        Zd.view_mut(((k + 1) * n, 0), (n, m * n)).copy_from(&super::legendre_row(&E(0), &E(2), &means, k));
    }
    (Z, Zd)
}

/// The rows `χᵖ_k` (`k = 0..=N`, part 1 then part 2) of the Bessel–Legendre inequality:
/// `χ_k = x(b) − (−1)ᵏ x(a) − Σ_{i<k} (2i + 1)(1 − (−1)^{k+i}) Ω_i` on each part `[a, b]`.
fn g_matrix(n: usize, N: usize) -> DMatrix<f64> {
    let m = blocks(N);
    let E = |b: usize| sel(n, b, m);
    let mut G = DMatrix::zeros(2 * (N + 1) * n, m * n);
    for p in 0..2 {
        let (b, a) = if p == 0 { (0, 1) } else { (1, 2) };
        let moments: Vec<DMatrix<f64>> = (0..N).map(|i| E(3 + p * N + i)).collect();
        for k in 0..=N {
            G.view_mut(((p * (N + 1) + k) * n, 0), (n, m * n)).copy_from(&super::legendre_row(&E(b), &E(a), &moments, k));
        }
    }
    G
}

/// `[R̃ X; Xᵀ R̃]`, `R̃ = diag((2k + 1) R)_{k ≤ N}`: the reciprocally convex coupling.
fn coupling(R: &Expr, X: &Expr, n: usize, N: usize) -> Expr {
    let side = (N + 1) * n;
    let mut Rt = Expr::zeros(side, side);
    for k in 0..=N {
        let L = sel(n, k, N + 1).transpose();
        Rt = Rt + R.lmul(&L).rmul(&L.transpose()) * (2 * k + 1) as f64;
    }
    Expr::sym_blocks(&[vec![Some(Rt.clone()), Some(X.clone())], vec![None, Some(Rt)]])
}

/// The unknowns of `Φ`: `P, S, R, X`, and in the rate-bounded class `(μ, Q)`.
struct Weights<'a> {
    P: &'a Expr,
    S: &'a Expr,
    R: &'a Expr,
    X: &'a Expr,
    rate: Option<(f64, &'a Expr)>,
}

/// `Φ(α)` of the module doc, for expressions (or constants).
fn phi(sys: &DelaySystem, hbar: f64, N: usize, alpha: f64, w: &Weights) -> Expr {
    let n = sys.n();
    let m = blocks(N);
    let (Z, Zd) = z_matrices(sys, hbar, N, alpha);
    let E0 = sel(n, 0, m);
    let E2 = sel(n, 2, m);
    let F0 = &sys.A * &E0 + &sys.Ad * sel(n, 1, m);
    let q = |Y: &Expr, L: &DMatrix<f64>| Y.lmul(&L.transpose()).rmul(L);
    let mut out = w.P.lmul(&Z.transpose()).rmul(&Zd).sym2() + q(w.S, &E0) - q(w.S, &E2) + q(w.R, &F0) * (hbar * hbar)
        - q(&coupling(w.R, w.X, n, N), &g_matrix(n, N));
    if let Some((mu, Q)) = w.rate {
        let stack = |a: &DMatrix<f64>, b: &DMatrix<f64>| {
            let mut W = DMatrix::zeros(2 * n, m * n);
            W.view_mut((0, 0), (n, m * n)).copy_from(a);
            W.view_mut((n, 0), (n, m * n)).copy_from(b);
            W
        };
        let (W0, Wh, Wnu, Fh) = (stack(&E0, &E0), stack(&E0, &sel(n, 1, m)), stack(&E0, &sel(n, 3, m)), stack(&F0, &DMatrix::zeros(n, m * n)));
        out = out + q(Q, &W0) - q(Q, &Wh) * (1.0 - mu) + Q.lmul(&Fh.transpose()).rmul(&Wnu).sym2() * (alpha * hbar);
    }
    out
}

/// The coefficients `Φ_e` (`e = 0..=2N − 1`) of `Φ(α) = Σ αᵉ Φ_e`, by interpolation at `2N`
/// Chebyshev points of `[0, 1]` (exact for a polynomial of that degree, to round-off).
fn phi_coefficients(sys: &DelaySystem, hbar: f64, N: usize, w: &Weights) -> Vec<Expr> {
    let deg = 2 * N - 1;
    let pts: Vec<f64> = (0..=deg).map(|i| 0.5 * (1.0 - (std::f64::consts::PI * (i as f64 + 0.5) / (deg + 1) as f64).cos())).collect();
    let V = DMatrix::from_fn(deg + 1, deg + 1, |i, e| pts[i].powi(e as i32));
    let Vi = V.try_inverse().expect("distinct interpolation points");
    let vals: Vec<Expr> = pts.iter().map(|&a| phi(sys, hbar, N, a, w)).collect();
    (0..=deg)
        .map(|e| {
            let mut acc = vals[0].clone() * Vi[(e, 0)];
            for (i, v) in vals.iter().enumerate().skip(1) {
                acc = acc + v.clone() * Vi[(e, i)];
            }
            acc
        })
        .collect()
}

/// The coefficient of `αᵉ` in `α Z_dᵀQ₀Z_d + (1 − α) Z_dᵀQ₁Z_d` (`Z_d` of `d + 1` blocks of side `M`).
fn sos_coefficient(Q0: &Expr, Q1: &Expr, M: usize, d: usize, e: usize) -> Expr {
    let block = |Q: &Expr, i: usize, j: usize| Q.lmul(&sel(M, i, d + 1)).rmul(&sel(M, j, d + 1).transpose());
    let mut acc = Expr::zeros(M, M);
    for i in 0..=d {
        for j in 0..=d {
            if i + j + 1 == e {
                acc = acc + block(Q0, i, j) - block(Q1, i, j);
            }
            if i + j == e {
                acc = acc + block(Q1, i, j);
            }
        }
    }
    acc
}

/// `diag(P₁₁, …, P₁₁)` of side `(3 + 2N) n` (the scale of the stated margin).
fn scale(P: &Expr, n: usize, N: usize) -> Expr {
    let L = sel(n, 0, N + 1).transpose();
    super::repeated(&P.lmul(&L.transpose()).rmul(&L), n, blocks(N))
}

fn check_order(N: usize, field: &str) -> Result<()> {
    if !(2..=MAX_ORDER).contains(&N) {
        return Err(Error::invalid(field, format!("must be 2 to {MAX_ORDER} here (orders 0 and 1 have functionals of their own)")));
    }
    Ok(())
}

/// Solve for a certificate of order `N` at the bound `h̄ = upper`; `None` when the solver finds
/// none or it fails [`verify`].
pub fn certify(sys: &DelaySystem, upper: f64, N: usize, rel: f64, solver: SolverSettings) -> Result<Option<LegendreCertificate>> {
    certify_class(sys, upper, N, None, rel, solver)
}

/// [`certify`] in the rate-bounded class, `ḣ ≤ rate < 1`.
pub fn certify_rate(sys: &DelaySystem, upper: f64, N: usize, rate: f64, rel: f64, solver: SolverSettings) -> Result<Option<LegendreCertificate>> {
    check_rate(rate, "rate")?;
    certify_class(sys, upper, N, Some(rate), rel, solver)
}

fn check_rate(rate: f64, field: &str) -> Result<()> {
    if !(rate.is_finite() && (0.0..1.0).contains(&rate)) {
        return Err(Error::invalid(field, "must be in [0, 1) (a rate of 1 or more is the fast-varying class)"));
    }
    Ok(())
}

fn certify_class(sys: &DelaySystem, upper: f64, N: usize, rate: Option<f64>, rel: f64, solver: SolverSettings) -> Result<Option<LegendreCertificate>> {
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("upper", "must be finite and > 0"));
    }
    check_order(N, "order")?;
    check_rel(rel)?;
    crate::limits::check()?;
    let n = sys.n();
    let side = (N + 1) * n;
    let M = blocks(N) * n;
    let d = N - 1;
    let mut md = Model::new();
    let P = md.symmetric("P", side).expr();
    let S = md.symmetric("S", n).expr();
    let R = md.symmetric("R", n).expr();
    let X = md.full("X", side, side).expr();
    let Q0 = md.symmetric("Q0", M * (d + 1)).expr();
    let Q1 = md.symmetric("Q1", M * (d + 1)).expr();
    let L = sel(n, 0, N + 1).transpose();
    md.pos_def(P.lmul(&L.transpose()).rmul(&L), 1.0);
    md.pos_def(P.clone(), 1e-9);
    md.pos_def(S.clone(), 1e-9);
    md.pos_def(R.clone(), 1e-9);
    md.psd(coupling(&R, &X, n, N));
    md.psd(Q0.clone());
    md.psd(Q1.clone());
    let Qr = rate.map(|_| md.symmetric("Q", 2 * n).expr());
    if let Some(Qr) = &Qr {
        // (strictly: with no lower bound on ḣ, −(1 − ḣ)(x; x_h)ᵀQ(x; x_h) ≤ −(1 − μ)(…) needs Q ⪰ 0 exactly)
        md.pos_def(Qr.clone(), 1e-9);
    }
    // the identity −Φ(α) − ρ D = α Z_dᵀQ₀Z_d + (1 − α) Z_dᵀQ₁Z_d, coefficient by coefficient
    // (ρ with room above the stated margin, for the verification's residual)
    let rho = 2.0 * rel + 1e-9;
    let w = Weights { P: &P, S: &S, R: &R, X: &X, rate: rate.zip(Qr.as_ref()) };
    let coef = phi_coefficients(sys, upper, N, &w);
    let D = scale(&P, n, N);
    for (e, Pe) in coef.iter().enumerate() {
        let mut lhs = -Pe.clone();
        if e == 0 {
            lhs = lhs - D.clone() * rho;
        }
        let diff = lhs - sos_coefficient(&Q0, &Q1, M, d, e);
        for i in 0..M {
            for j in i..M {
                md.equal(diff.entry(i, j), 0.0);
            }
        }
    }
    let sol = md.solve(solver)?;
    if !sol.status.is_solved() {
        return Ok(None);
    }
    let mut c = LegendreCertificate {
        upper, order: N,
        P: rows(&sym(&sol.eval(&P))), S: rows(&sym(&sol.eval(&S))), R: rows(&sym(&sol.eval(&R))), X: rows(&sol.eval(&X)),
        Q0: rows(&sym(&sol.eval(&Q0))), Q1: rows(&sym(&sol.eval(&Q1))),
        rho, rate, Q: Qr.as_ref().map(|Q| rows(&sym(&sol.eval(Q)))), relative_margin: rel, margin_found: 0.0,
    };
    Ok(verify(sys, &c)?.map(|found| {
        c.margin_found = found;
        c
    }))
}

/// Rebuild the coefficients of `Φ` from the certificate's `P, S, R, X` and check, in the
/// coordinates where `P₁₁ = I`: `P ≻ 0`, `S, R ⪰ 0`, the coupling `⪰ 0`, and the identity's
/// residual `Res_e = −Φ_e − ρ D [e = 0] − (Q's coefficient)`: then for every `α ∈ [0, 1]`,
/// `Φ(α) ⪯ −(ρ − Σ_e ‖Res_e‖ − N max(0, −λ_min(Q₀), −λ_min(Q₁))) D`, and that decay must reach the
/// stated margin (so a `Q` that is not positive semidefinite costs the decay its eigenvalue).
pub fn verify(sys: &DelaySystem, c: &LegendreCertificate) -> Result<Option<f64>> {
    if !(c.upper.is_finite() && c.upper > 0.0) {
        return Err(Error::invalid("certificate.upper", "must be finite and > 0"));
    }
    check_order(c.order, "certificate.order")?;
    check_rel(c.relative_margin)?;
    if !(c.rho.is_finite() && c.rho > 0.0) {
        return Err(Error::invalid("certificate.rho", "must be finite and > 0"));
    }
    let (n, N) = (sys.n(), c.order);
    let side = (N + 1) * n;
    let M = blocks(N) * n;
    let d = N - 1;
    let P = sym(&from_rows("P", &c.P, side, side)?);
    let S = sym(&from_rows("S", &c.S, n, n)?);
    let R = sym(&from_rows("R", &c.R, n, n)?);
    let X = from_rows("X", &c.X, side, side)?;
    let Q0 = sym(&from_rows("Q0", &c.Q0, M * (d + 1), M * (d + 1))?);
    let Q1 = sym(&from_rows("Q1", &c.Q1, M * (d + 1), M * (d + 1))?);
    let Qr = match (c.rate, &c.Q) {
        (None, None) => None,
        (Some(mu), Some(q)) => {
            check_rate(mu, "certificate.rate")?;
            Some(sym(&from_rows("Q", q, 2 * n, 2 * n)?))
        }
        _ => return Err(Error::invalid("certificate.Q", "comes with the rate (the rate-bounded class) and only with it")),
    };
    if Qr.as_ref().is_some_and(|Q| min_eig(Q) < 0.0) {
        return Ok(None);
    }
    let k = Expr::constant;
    let C = sym(&coupling(&k(&R), &k(&X), n, N).value(&[]));
    let psd = |A: &DMatrix<f64>| min_eig(A) >= -1e-12 * norm2(A).max(1e-300);
    if !(min_eig(&P) > 0.0 && min_eig(&S) >= 0.0 && min_eig(&R) >= 0.0 && psd(&C)) {
        return Ok(None);
    }
    // the coordinates where P₁₁ = I: T = diag(L⁻¹, …), P₁₁ = L Lᵀ; Q's blocks scaled alike
    let P11 = P.view((0, 0), (n, n)).into_owned();
    let Some(Li) = P11.cholesky().and_then(|ch| ch.l().try_inverse()) else { return Ok(None) };
    let mut T = DMatrix::zeros(M, M);
    for b in 0..blocks(N) {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Li);
    }
    let mut Tq = DMatrix::zeros(M * (d + 1), M * (d + 1));
    for b in 0..=d {
        Tq.view_mut((b * M, b * M), (M, M)).copy_from(&T);
    }
    let (q0, q1) = (sym(&(&Tq * &Q0 * Tq.transpose())), sym(&(&Tq * &Q1 * Tq.transpose())));
    // a negative eigenvalue of the Q's (round-off) costs its size times ‖Z_d ξ‖² ≤ (d + 1)|ξ|²
    let q_slack = (d + 1) as f64 * [min_eig(&q0), min_eig(&q1)].into_iter().fold(0.0f64, |a, l| a.max(-l));
    let (kP, kS, kR, kX, kQ) = (k(&P), k(&S), k(&R), k(&X), Qr.as_ref().map(k));
    let w = Weights { P: &kP, S: &kS, R: &kR, X: &kX, rate: c.rate.zip(kQ.as_ref()) };
    let coef = phi_coefficients(sys, c.upper, N, &w);
    let D = scale(&k(&P), n, N).value(&[]);
    let mut residual = 0.0;
    for (e, Pe) in coef.iter().enumerate() {
        let mut lhs = -Pe.value(&[]);
        if e == 0 {
            lhs -= &D * c.rho;
        }
        let r = &T * (lhs - sos_coefficient(&k(&Q0), &k(&Q1), M, d, e).value(&[])) * T.transpose();
        residual += norm2(&sym(&r));
    }
    let found = c.rho - residual - q_slack;
    if !(found.is_finite() && found >= c.relative_margin && found > 0.0) {
        return Ok(None);
    }
    Ok(Some(found))
}

/// The largest eigenvalue of `Φ(α)` in the coordinates where `P₁₁ = I`, from the certificate's
/// `P, S, R, X` alone (no sum of squares): the check a test makes on a grid of `α`.
pub fn phi_max_eig(sys: &DelaySystem, c: &LegendreCertificate, alpha: f64) -> Result<f64> {
    let (n, N) = (sys.n(), c.order);
    check_order(N, "certificate.order")?;
    let side = (N + 1) * n;
    let k = Expr::constant;
    let P = sym(&from_rows("P", &c.P, side, side)?);
    let (kP, kS, kR, kX) = (k(&P), k(&sym(&from_rows("S", &c.S, n, n)?)), k(&sym(&from_rows("R", &c.R, n, n)?)), k(&from_rows("X", &c.X, side, side)?));
    let kQ = c.Q.as_ref().map(|q| from_rows("Q", q, 2 * n, 2 * n).map(|Q| k(&sym(&Q)))).transpose()?;
    let Phi = phi(sys, c.upper, N, alpha, &Weights { P: &kP, S: &kS, R: &kR, X: &kX, rate: c.rate.zip(kQ.as_ref()) }).value(&[]);
    let P11 = P.view((0, 0), (n, n)).into_owned();
    let Li = P11.cholesky().and_then(|ch| ch.l().try_inverse()).ok_or_else(|| Error::invalid("certificate.P", "is not positive definite"))?;
    let M = blocks(N) * n;
    let mut T = DMatrix::zeros(M, M);
    for b in 0..blocks(N) {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Li);
    }
    Ok(max_eig(&sym(&(&T * Phi * T.transpose()))))
}

/// The largest certified `h̄` at order `N`, bisected to `resolution · hi` below the exact
/// constant-delay window's top `hi` (constant delays are members of the class); `None` when
/// `h = 0` is unstable or nothing is certified.
pub fn max_delay(sys: &DelaySystem, N: usize, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<(Option<(f64, f64)>, Option<LegendreCertificate>)> {
    check_order(N, "order")?;
    let (exact, tol) = super::from_zero_window(sys, upper, resolution)?;
    let (Some((_, hi)), Some(tol)) = (exact, tol) else { return Ok((exact, None)) };
    Ok((exact, super::bisect(0.0, hi, 0.5 * hi, tol, |h| certify(sys, h, N, rel, solver))?))
}

/// [`max_delay`] in the rate-bounded class, `ḣ ≤ rate < 1`.
pub fn max_delay_rate(sys: &DelaySystem, N: usize, rate: f64, upper: f64, resolution: f64, rel: f64, solver: SolverSettings) -> Result<(Option<(f64, f64)>, Option<LegendreCertificate>)> {
    check_order(N, "order")?;
    check_rate(rate, "rate")?;
    let (exact, tol) = super::from_zero_window(sys, upper, resolution)?;
    let (Some((_, hi)), Some(tol)) = (exact, tol) else { return Ok((exact, None)) };
    Ok((exact, super::bisect(0.0, hi, 0.5 * hi, tol, |h| certify_rate(sys, h, N, rate, rel, solver))?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `∫_a^b f`, 64 pieces of 8-point Gauss–Legendre (to round-off for the smooth `f` below).
    fn integral(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
        let h = (b - a) / 64.0;
        (0..64).map(|p| h * gauss(|v| f(a + h * (p as f64 + v)))).sum()
    }

    #[test]
    fn the_moments_split_move_and_bound_as_derived() {
        // on a smooth trajectory x(s) (window [t − h̄, t] at t = 0, split at −h = −α h̄): the
        // rows of Z(α)ξ are the fixed window's moments, those of Ż(α)ξ their time derivatives
        // (central differences), those of G ξ the parts' integrals ∫ ẋ L_k((s − a)/(b − a))
        let x = |s: f64| 1.0 + 0.7 * s - 0.4 * s * s + (0.9 * s).sin();
        let dx = |s: f64| 0.7 - 0.8 * s + 0.9 * (0.9 * s).cos();
        let sys = DelaySystem::new(DMatrix::from_element(1, 1, -1.0), DMatrix::from_element(1, 1, 0.5)).unwrap();
        let N = 3;
        let hbar = 1.3;
        for alpha in [0.0, 0.37, 1.0] {
            let h = alpha * hbar;
            // (an empty part's moments are their limits: x there for the mean, 0 above it)
            let moment = |a: f64, b: f64, i: usize| if b > a { integral(|s| legendre(i, (s - a) / (b - a)) * x(s), a, b) / (b - a) } else if i == 0 { x(a) } else { 0.0 };
            let mut xi = vec![x(0.0), x(-h), x(-hbar)];
            xi.extend((0..N).map(|i| moment(-h, 0.0, i)));
            xi.extend((0..N).map(|i| moment(-hbar, -h, i)));
            let xi = nalgebra::DVector::from_vec(xi);
            let (Z, Zd) = z_matrices(&sys, hbar, N, alpha);
            let (z, zd) = (&Z * &xi, &Zd * &xi);
            let y = |t: f64, k: usize| integral(|s| legendre(k, (s - t + hbar) / hbar) * x(s), t - hbar, t);
            let eps = 1e-4;
            for k in 0..N {
                assert!((z[k + 1] - y(0.0, k)).abs() < 1e-12, "α {alpha}: y_{k} {} against {}", z[k + 1], y(0.0, k));
                let d = (y(eps, k) - y(-eps, k)) / (2.0 * eps);
                assert!((zd[k + 1] - d).abs() < 1e-7, "α {alpha}: ẏ_{k} {} against {d}", zd[k + 1]);
            }
            let g = g_matrix(1, N) * &xi;
            for (p, (a, b)) in [(-h, 0.0), (-hbar, -h)].into_iter().enumerate() {
                for k in 0..=N {
                    let want = if b > a { integral(|s| dx(s) * legendre(k, (s - a) / (b - a)), a, b) } else { 0.0 };
                    assert!((g[p * (N + 1) + k] - want).abs() < 1e-12, "α {alpha}: χ^{p}_{k} {} against {want}", g[p * (N + 1) + k]);
                }
            }
        }
    }
}
