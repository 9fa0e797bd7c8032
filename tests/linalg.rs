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

#[test]
fn logm_inverts_expm_and_refuses_a_negative_eigenvalue() {
    use riplmi::linalg::{expm, logm};
    // eigenvalues −1 ± 2i and −3: imaginary parts inside (−π, π), so A is the principal logarithm
    let A = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, -2.0, -1.0, 0.5, 0.0, 0.0, -3.0]);
    let X = expm(&A);
    // e^A against its series summed directly (‖A‖ small enough for 60 terms)
    let mut term = DMatrix::<f64>::identity(3, 3);
    let mut sum = term.clone();
    for k in 1..60 {
        term = &term * &A / k as f64;
        sum += &term;
    }
    assert!((&X - &sum).norm() < 1e-13 * sum.norm());
    let L = logm(&X).expect("a real logarithm exists");
    assert!((&L - &A).norm() < 1e-10 * A.norm(), "log(e^A) off by {:e}", (&L - &A).norm());
    // near I (no square root), and with imaginary parts up to 3 < π
    for s in [1e-3, 1.5] {
        let L = logm(&expm(&(&A * s))).unwrap();
        assert!((&L - &A * s).norm() < 1e-10 * s * A.norm(), "s = {s}");
    }
    // far from I: an eigenvalue e^{−20} (many square roots)
    let mut A2 = A.clone();
    A2[(2, 2)] = -20.0;
    let L = logm(&expm(&A2)).unwrap();
    assert!((&L - &A2).norm() < 1e-8 * A2.norm(), "log(e^A2) off by {:e}", (&L - &A2).norm());
    assert!(logm(&DMatrix::from_row_slice(2, 2, &[-0.5, 0.0, 0.0, 1.0])).is_none(), "a negative eigenvalue has no real log");
    assert!(logm(&DMatrix::zeros(2, 2)).is_none());
}
