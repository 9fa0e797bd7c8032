//! The svec/smat pair of Clarabel's PSD triangle cone.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use riplmi::linalg::{smat, svec, svec_index, svec_len};

fn sym_fixture(n: usize, seed: f64) -> DMatrix<f64> {
    let M = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) as f64 + seed).sin());
    &M + M.transpose()
}

#[test]
fn round_trip_n1_to_n8() {
    for n in 1..=8 {
        let X = sym_fixture(n, 0.3);
        let v = svec(&X);
        assert_eq!(v.len(), svec_len(n));
        assert!((smat(&v, n) - &X).abs().max() < 1e-15, "n = {n}");
    }
}

#[test]
fn inner_product_is_trace() {
    for n in 1..=8 {
        let X = sym_fixture(n, 0.1);
        let Y = sym_fixture(n, 1.7);
        let dot: f64 = svec(&X).iter().zip(svec(&Y)).map(|(a, b)| a * b).sum();
        let tr = (&X * &Y).trace();
        assert!((dot - tr).abs() < 1e-12 * (1.0 + tr.abs()), "n = {n}: {dot} vs {tr}");
    }
}

#[test]
fn diagonal_indices() {
    for n in 1..=8 {
        let X = DMatrix::from_diagonal(&nalgebra::DVector::from_fn(n, |i, _| (i + 1) as f64));
        let v = svec(&X);
        for k in 0..n {
            assert_eq!(svec_index(k, k), k * (k + 3) / 2);
            assert_eq!(v[k * (k + 3) / 2], (k + 1) as f64);
        }
        assert_eq!(v.iter().filter(|&&x| x != 0.0).count(), n);
    }
}

#[test]
fn upper_triangle_column_major_scaled() {
    // [a b d; b c e; d e f] -> [a, √2 b, c, √2 d, √2 e, f]
    let X = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 4.0, 2.0, 3.0, 5.0, 4.0, 5.0, 6.0]);
    let s = std::f64::consts::SQRT_2;
    let want = [1.0, s * 2.0, 3.0, s * 4.0, s * 5.0, 6.0];
    for (a, b) in svec(&X).iter().zip(want) {
        assert!((a - b).abs() < 1e-15);
    }
    assert_eq!(svec_index(0, 2), 3);
    assert_eq!(svec_index(2, 1), 4);
}
