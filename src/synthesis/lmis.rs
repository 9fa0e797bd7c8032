//! The corrected LMIs as expressions on a [`Model`]'s variables: `di` ([`di_lmi`]), `dd`
//! ([`dd_lmi`]) and `dd-loop` ([`dd_loop_lmi`], `docs/dd-loop.md`), derived in the notes of
//! [`crate::synthesis`].

use nalgebra::DMatrix;

use crate::lmi::{Expr, Model, Var};
use crate::system::System;

/// Variables of the corrected LMIs.
pub(super) struct Vars {
    pub(super) main: Var,
    pub(super) Y: Var,
    pub(super) H: Var,
    pub(super) extra: Option<(Var, Var)>,
    /// `S̄_h, R̄_h, S̄12` of `dd-loop`.
    pub(super) loop_vars: Option<(Var, Var, Var)>,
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
    let vars = Vars { main: Q, Y, H, extra: None, loop_vars: None, eta, mu_a, mu_b };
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
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: None, eta, mu_a, mu_b };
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
    let vars = Vars { main: Pb, Y, H: Sb, extra: Some((X, Rb)), loop_vars: Some((Shb, Rhb, S12b)), eta, mu_a, mu_b };
    (vars, Expr::sym_blocks(&rows))
}
