//! The block-LMI layer on known SDPs with known optima. The solver's tolerance is 1e-8, so
//! optima are compared to 1e-6.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use riplmi::linalg::{max_eig, mat, min_eig, norm2, sym_eigenvalues};
use riplmi::lmi::{Expr, Model, SolveStatus, SolverSettings};

const TOL: f64 = 1e-6;

fn c_fixture() -> DMatrix<f64> {
    mat(4, 4, &[2.0, -1.0, 0.5, 0.0, -1.0, 3.0, 0.2, 0.7, 0.5, 0.2, 1.0, -0.3, 0.0, 0.7, -0.3, -2.0])
}

#[test]
fn largest_eigenvalue_as_sdp() {
    // min t s.t. t I − C ⪰ 0  →  t* = λ_max(C)
    let C = c_fixture();
    let mut m = Model::new();
    let t = m.scalar("t");
    m.psd(t.times_identity(4) - Expr::constant(&C));
    m.minimize(t.expr());
    let s = m.solve(SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Solved);
    assert!((s.scalar(&t) - max_eig(&C)).abs() < TOL, "{} vs {}", s.scalar(&t), max_eig(&C));
}

#[test]
fn smallest_eigenvalue_by_trace_constraint() {
    // min tr(C X) s.t. tr X = 1, X ⪰ 0  →  λ_min(C), X = v vᵀ
    let C = c_fixture();
    let mut m = Model::new();
    let X = m.symmetric("X", 4);
    m.psd(X.expr());
    let trace = (0..4).fold(Expr::zeros(1, 1), |acc, i| {
        let e = DMatrix::from_fn(1, 4, |_, j| if j == i { 1.0 } else { 0.0 });
        acc + X.expr().lmul(&e).rmul(&e.transpose())
    });
    m.equal(trace, 1.0);
    let obj = (0..4).fold(Expr::zeros(1, 1), |acc, i| {
        let e = DMatrix::from_fn(1, 4, |_, j| if j == i { 1.0 } else { 0.0 });
        acc + X.expr().lmul(&(&e * &C)).rmul(&e.transpose())
    });
    m.minimize(obj);
    let s = m.solve(SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Solved);
    let lmin = min_eig(&C);
    assert!((s.objective - lmin).abs() < TOL, "{} vs {lmin}", s.objective);
    let Xv = s.value(&X);
    assert!((Xv.trace() - 1.0).abs() < TOL);
    // rank one: the second largest eigenvalue vanishes
    let e = sym_eigenvalues(&Xv);
    assert!(e[2].abs() < 1e-4, "{e:?}");
}

#[test]
fn lyapunov_inequality_with_known_optimum() {
    // A = diag(−a): AᵀP + PA ⪯ −I, P ⪰ I, min tr P  →  P = diag(max(1, 1/(2a)))
    let a = [0.1, 0.25, 2.0];
    let A = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(3, a.iter().map(|v| -v)));
    let mut m = Model::new();
    let P = m.symmetric("P", 3);
    m.neg_def(P.expr().lmul(&A.transpose()) + P.expr().rmul(&A), 1.0);
    m.pos_def(P.expr(), 1.0);
    let tr = (0..3).fold(Expr::zeros(1, 1), |acc, i| {
        let e = DMatrix::from_fn(1, 3, |_, j| if j == i { 1.0 } else { 0.0 });
        acc + P.expr().lmul(&e).rmul(&e.transpose())
    });
    m.minimize(tr);
    let s = m.solve(SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Solved);
    let want: f64 = a.iter().map(|v| (1.0f64).max(1.0 / (2.0 * v))).sum();
    assert!((s.objective - want).abs() < TOL, "{} vs {want}", s.objective);
    let Pv = s.value(&P);
    assert!(max_eig(&(A.transpose() * &Pv + &Pv * &A)) <= -1.0 + TOL);
}

#[test]
fn spectral_norm_of_a_full_variable_fixed_by_equalities() {
    // Y fixed entrywise by equalities; min κ s.t. [κI Y; Yᵀ κI] ⪰ 0  →  κ* = ‖Y‖₂
    let Y0 = mat(2, 3, &[1.0, -2.0, 0.5, 0.3, 0.0, 4.0]);
    let mut m = Model::new();
    let Y = m.full("Y", 2, 3);
    let k = m.scalar("kappa");
    for i in 0..2 {
        for j in 0..3 {
            let ei = DMatrix::from_fn(1, 2, |_, c| if c == i { 1.0 } else { 0.0 });
            let ej = DMatrix::from_fn(3, 1, |r, _| if r == j { 1.0 } else { 0.0 });
            m.equal(Y.expr().lmul(&ei).rmul(&ej), Y0[(i, j)]);
        }
    }
    m.psd(Expr::sym_blocks(&[
        vec![Some(k.times_identity(2)), Some(Y.expr())],
        vec![None, Some(k.times_identity(3))],
    ]));
    m.minimize(k.expr());
    let s = m.solve(SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Solved);
    assert!((s.scalar(&k) - norm2(&Y0)).abs() < TOL);
    assert!((s.value(&Y) - &Y0).abs().max() < TOL, "column-major layout of a full variable");
}

#[test]
fn contradictory_lmis_are_infeasible() {
    let mut m = Model::new();
    let X = m.symmetric("X", 3);
    m.pos_def(X.expr(), 1.0);
    m.neg_def(X.expr(), 1.0);
    let s = m.solve(SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Infeasible);
}

#[test]
fn block_assembly_matches_hand_assembly() {
    let mut m = Model::new();
    let X = m.symmetric("X", 2);
    let Y = m.full("Y", 1, 2);
    let c = m.scalar("c");
    let A = mat(2, 2, &[1.0, 2.0, -3.0, 0.5]);
    let e = Expr::sym_blocks(&[
        vec![Some(X.expr().lmul(&A).sym2()), Some(Y.expr().t())],
        vec![None, Some(c.times_identity(1) * -2.0)],
    ]);
    // x = [X00, X01, X11, Y00, Y01, c]
    let x = [1.0, 0.5, 2.0, -1.0, 3.0, 4.0];
    let Xv = mat(2, 2, &[1.0, 0.5, 0.5, 2.0]);
    let AX = &A * &Xv;
    let top = &AX + AX.transpose();
    let want = mat(
        3,
        3,
        &[top[(0, 0)], top[(0, 1)], -1.0, top[(1, 0)], top[(1, 1)], 3.0, -1.0, 3.0, -8.0],
    );
    assert!((e.value(&x) - want).abs().max() < 1e-15);
    assert_eq!(m.nscalars(), 6);
}

#[test]
fn norm_bound_is_the_bordered_psd_block() {
    // min t s.t. ‖y‖ ≤ t with y fixed by equalities: t* = ‖y‖, by the second-order cone and by
    // the PSD block [t, yᵀ; y, t I] ⪰ 0 alike
    let y0 = [3.0, -4.0, 12.0];
    let mut soc = Model::new();
    let mut psd = Model::new();
    for (m, by_soc) in [(&mut soc, true), (&mut psd, false)] {
        let t = m.scalar("t");
        let y = m.full("y", 1, 3);
        for (j, v) in y0.iter().enumerate() {
            m.equal(y.expr().entry(0, j), *v);
        }
        if by_soc {
            m.norm_bound(t.expr(), (0..3).map(|j| y.expr().entry(0, j)).collect());
        } else {
            m.psd(Expr::sym_blocks(&[vec![Some(t.times_identity(1)), Some(y.expr())], vec![None, Some(t.times_identity(3))]]));
        }
        m.minimize(t.expr());
        let s = m.solve(SolverSettings::default()).unwrap();
        assert_eq!(s.status, SolveStatus::Solved);
        assert!((s.scalar(&t) - 13.0).abs() < TOL, "{} (second-order cone: {by_soc})", s.scalar(&t));
    }
}
