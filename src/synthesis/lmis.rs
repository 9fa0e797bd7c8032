//! The corrected LMIs as expressions on a [`Model`]'s variables: `di` ([`di_lmi`]), `dd`
//! ([`dd_lmi`]) and `dd-loop` ([`dd_loop_lmi`], `docs/dd-loop.md`), derived in the notes of
//! [`crate::synthesis`].

use nalgebra::DMatrix;

use crate::lmi::{Expr, Model, Var};
use super::Sampling;
use crate::system::System;

/// `S̄₀, R̄₀` of the constant segment `[t − η, t]` (absent when `η = 0`), `W̄` of the sawtooth
/// term and `Z̃ = j(T + j) Z̄` of the jitter's (absent without jitter), of the sampled `dd-loop`.
pub(super) struct SampledVars {
    pub(super) S0: Option<(Var, Var)>,
    pub(super) W: Var,
    pub(super) Z: Option<Var>,
}

/// Variables of the corrected LMIs.
pub(super) struct Vars {
    pub(super) main: Var,
    pub(super) Y: Var,
    pub(super) H: Var,
    pub(super) extra: Option<(Var, Var)>,
    /// `S̄_h, R̄_h, S̄12` of `dd-loop`.
    pub(super) loop_vars: Option<(Var, Var, Var)>,
    /// The sampled class's own variables.
    pub(super) sampled: Option<SampledVars>,
    pub(super) eta: Var,
    pub(super) mu_a: Option<Var>,
    pub(super) mu_b: Option<Var>,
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
/// be (see the notes of [`crate::synthesis`]), with their scalars and second-order cones added to `md`.
pub(super) fn di_lmi(sys: &System, md: &mut Model, rel: f64, margin: f64) -> (Vars, Expr) {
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
    // notes of the synthesis module)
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
    let vars = Vars { main: Q, Y, H, extra: None, loop_vars: None, sampled: None, eta, mu_a, mu_b };
    (vars, lmi)
}

/// A symmetric block matrix with a full first block row and a block diagonal below it.
pub(super) fn bordered(row0: Vec<Option<Expr>>, diag: Vec<Expr>) -> Expr {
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
pub(super) fn dd_lmi(sys: &System, md: &mut Model, delta: f64, rel: f64) -> (Vars, Expr) {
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
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: None, sampled: None, eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}

/// The `dd-loop` LMI (`docs/dd-loop.md`, the congruence of `Ψ_h` by `diag(X, X, X, X, X, ηI)`)
/// for a given `δ` and loop-delay bound `h`, with the relative margin
/// `rel · diag(P̄, P̄, P̄, P̄, P̄, ηI)`, on blocks `[x, ẋ, x_τ, x_h, x_h̄, ψ]` and the Schur rows.
pub(super) fn dd_loop_lmi(sys: &System, md: &mut Model, delta: f64, h: f64, rel: f64) -> (Vars, Expr) {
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
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: Some((Shb, Rhb, S12b)), sampled: None, eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}

/// The sampled `dd-loop` LMI (`docs/dd-loop.md`, "The sampled class"), the congruence of the
/// matrix `Ψ_s` by `diag(X, …, X, ηI)`, for a given `δ`, loop-delay bound `h̄` and sampling,
/// with the relative margin `rel · diag(P̄, …, P̄, ηI)`: on the blocks
/// `[x, ẋ, x_τ, (x_η), x_k, x_b, (e), ψ]` and the Schur rows, `x_η = x(t − η)` (absent when
/// `η = 0`, where it is `x`), `x_k` the sample on the nominal grid, `x_b = x(t − η − T)` and `e`
/// the jitter's error (absent without jitter).
pub(super) fn sampled_loop_lmi(sys: &System, md: &mut Model, delta: f64, h: f64, sampling: Sampling, rel: f64) -> (Vars, Expr) {
    let n = sys.nstates();
    let m = sys.ninputs();
    let q = sys.G.ncols();
    let u = &sys.uncertainty;
    let tau = sys.tau;
    let (T, j) = (sampling.period, sampling.jitter);
    let lat = sampling.latency(h).max(0.0);
    let has_eta = lat > 0.0;
    let has_e = j > 0.0;
    let X = md.full("X", n, n);
    let Pb = md.symmetric("Pbar", n);
    let Sb = md.symmetric("Sbar", n);
    let Rb = md.symmetric("Rbar", n);
    let S0 = has_eta.then(|| (md.symmetric("S0bar", n), md.symmetric("R0bar", n)));
    let S1 = md.symmetric("Shbar", n);
    let R1 = md.symmetric("Rhbar", n);
    let S12 = md.full("S12bar", n, n);
    let W = md.symmetric("Wbar", n);
    let Z = has_e.then(|| md.symmetric("Zbar", n));
    let Y = md.full("Y", m, n);
    let eta = md.scalar("eta");
    let (mu_a, mu_b) = uncertainty_rows(sys, md);
    // block indices
    let ie = if has_eta { 3 } else { 0 };
    let ik = if has_eta { 4 } else { 3 };
    let ib = ik + 1;
    let ij = if has_e { Some(ib + 1) } else { None };
    let ipsi = ij.map_or(ib + 1, |i| i + 1);
    let nb = ipsi + 1;
    let (x, p, sb, rb, y) = (X.expr(), Pb.expr(), Sb.expr(), Rb.expr(), Y.expr());
    let (s1, r1, s12, w) = (S1.expr(), R1.expr(), S12.expr(), W.expr());
    let c = std::f64::consts::PI * std::f64::consts::PI / 4.0;
    let mut blocks: Vec<Vec<Option<Expr>>> = vec![vec![None; nb]; nb];
    let mut add = |i: usize, k: usize, e: Expr| {
        let (a, b) = if i <= k { (i, k) } else { (k, i) };
        let e = if i <= k { e } else { e.t() };
        let slot = &mut blocks[a][b];
        *slot = Some(match slot.take() {
            Some(v) => v + e,
            None => e,
        });
    };
    let AX = x.lmul(&sys.A);
    let BY = y.lmul(&sys.B);
    // the plant and the plant's delay τ
    add(0, 0, AX.sym2() + sb.clone() - rb.clone());
    add(0, 1, p.clone() - x.clone() + AX.t() * delta);
    add(0, 2, x.lmul(&sys.A1) + rb.clone());
    let mut b11 = -x.sym2() * delta + rb.clone() * (tau * tau) + r1.clone() * (T * T) + w.clone() * (T * T);
    add(1, 2, x.lmul(&sys.A1) * delta);
    add(2, 2, -(sb + rb));
    // the constant segment [t − η, t]
    if let Some((S0, R0)) = &S0 {
        let (s0, r0) = (S0.expr(), R0.expr());
        add(0, 0, s0.clone() - r0.clone());
        add(0, ie, r0.clone());
        add(ie, ie, -(s0 + r0.clone()));
        b11 = b11 + r0 * (lat * lat);
    }
    // the interval [η, η + T] (reciprocally convex) and the sawtooth (Wirtinger)
    add(ie, ie, s1.clone() - r1.clone() - w.clone() * c);
    add(ie, ik, r1.clone() - s12.clone() + w.clone() * c);
    add(ie, ib, s12.clone());
    add(ik, ik, -(r1.clone() * 2.0) + s12.sym2() - w * c);
    add(ik, ib, r1.clone() - s12);
    add(ib, ib, -(s1 + r1));
    // the input: B F (x_k + e)
    add(0, ik, BY.clone());
    add(1, ik, BY.clone() * delta);
    // the jitter's block, scaled by `σ = √(j(T + j))` (the congruence `σ` on `e`): its variable
    // is `Z̃ = σ² Z̄`, which keeps it of the size of the others (`Z̄` itself is of order `1/σ²`)
    let sigma = (j * (T + j)).sqrt();
    if let (Some(ij), Some(Z)) = (ij, &Z) {
        add(0, ij, BY.clone() * sigma);
        add(1, ij, BY * (delta * sigma));
        add(ij, ij, -Z.expr());
        b11 = b11 + Z.expr();
    }
    add(0, ipsi, eta.times(&sys.G));
    add(1, ipsi, eta.times(&(&sys.G * delta)));
    add(ipsi, ipsi, -eta.times_identity(q) * (1.0 - rel));
    // the relative margin on every state-sized block (`σ² P̄` on the scaled `e`)
    for i in 0..ipsi {
        add(i, i, p.clone() * if Some(i) == ij { rel * sigma * sigma } else { rel });
    }
    // Schur columns: (the block rows they touch, each with its column block; the diagonal)
    let mut schur: Vec<(Vec<(usize, Expr)>, Expr)> = vec![(vec![(0, x.t().rmul(&sys.L.transpose()))], -eta.times_identity(n))];
    if let Some(mu) = &mu_a {
        let DD = &u.DA * u.DA.transpose();
        add(0, 0, mu.times(&DD));
        add(0, 1, mu.times(&(&DD * delta)));
        b11 = b11 + mu.times(&(&DD * (delta * delta)));
        schur.push((vec![(0, x.t().rmul(&u.EA.transpose()))], -mu.times_identity(u.EA.nrows())));
    }
    if let Some(mu) = &mu_b {
        let DD = &u.DB * u.DB.transpose();
        add(0, 0, mu.times(&DD));
        add(0, 1, mu.times(&(&DD * delta)));
        b11 = b11 + mu.times(&(&DD * (delta * delta)));
        let col = y.t().rmul(&u.EB.transpose());
        let mut rows = vec![(ik, col.clone())];
        if let Some(ij) = ij {
            rows.push((ij, col * sigma));
        }
        schur.push((rows, -mu.times_identity(u.EB.nrows())));
    }
    add(1, 1, b11);
    let k = nb + schur.len();
    let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; k]; k];
    for (i, row) in blocks.into_iter().enumerate() {
        for (l, b) in row.into_iter().enumerate() {
            rows[i][l] = b;
        }
    }
    for (i, (cols, d)) in schur.into_iter().enumerate() {
        for (r, col) in cols {
            rows[r][nb + i] = Some(col);
        }
        rows[nb + i][nb + i] = Some(d);
    }
    let sampled = SampledVars { S0, W, Z };
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: Some((S1, R1, S12)), sampled: Some(sampled), eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}
