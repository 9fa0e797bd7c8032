//! The `paper` method: LMI (7) as printed, solved on every point of its γ grid, and the
//! structural reason it is infeasible (see the notes of [`crate::synthesis`]; the matrices the
//! paper prints are [`crate::paper`]'s).

use nalgebra::DMatrix;

use super::lmis::bordered;
use super::{describe, Status, Synthesis, SynthesisSettings};
use crate::error::Result;
use crate::linalg::{max_eig, pinv, spd_inverse};
use crate::lmi::{Expr, Model};
use crate::system::System;

pub(super) fn paper(sys: &System, settings: &SynthesisSettings, out: &mut Synthesis) -> Result<()> {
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
