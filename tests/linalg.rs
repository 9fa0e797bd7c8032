//! Dense linear algebra the verification relies on: norms, pseudo-inverses and ranks of the
//! matrices riplmi's systems have.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use riplmi::linalg::{norm2, pinv, rank};

/// The delayed coupling of rip-mujoco: rows `±1ᵀ` (rank one, `‖A1‖ = 2 √(a² + b²)`).
fn coupling() -> (DMatrix<f64>, f64) {
    let a: f64 = -1.000000019533654;
    let b: f64 = 0.9999999999999999;
    let A1 = DMatrix::from_row_slice(4, 4, &[0.0, 0.0, 0.0, 0.0, a, a, a, a, 0.0, 0.0, 0.0, 0.0, b, b, b, b]);
    (A1, 2.0 * (a * a + b * b).sqrt())
}

#[test]
fn norm2_of_a_rank_one_matrix_with_repeated_rows() {
    let (A1, exact) = coupling();
    let n = norm2(&A1);
    assert!((n - exact).abs() <= 1e-12 * exact, "norm2 {n}, exact {exact}");
}

#[test]
fn rank_and_pseudo_inverse_of_the_coupling() {
    let (A1, _) = coupling();
    assert_eq!(rank(&A1), 1);
    // the Moore–Penrose conditions A X A = A and X A X = X
    let X = pinv(&A1);
    assert!((&A1 * &X * &A1 - &A1).norm() <= 1e-12 * A1.norm());
    assert!((&X * &A1 * &X - &X).norm() <= 1e-12 * X.norm());
}
