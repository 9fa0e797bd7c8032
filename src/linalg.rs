//! Dense linear-algebra helpers shared by the LMI layer, the synthesis and its verification.
//!
//! `svec` is the vectorisation of Clarabel's PSD triangle cone: the upper triangle of a symmetric
//! `n × n` matrix, column by column, off-diagonal entries scaled by `√2`, so that
//! `svec(X) · svec(Y) = tr(X Y)`. Entry `(i, j)`, `i ≤ j`, sits at `j (j + 1) / 2 + i`; the diagonal
//! entry `(k, k)` at `k (k + 3) / 2`.
#![allow(non_snake_case)]

use nalgebra::{Complex, DMatrix, DVector, Schur, SymmetricEigen, SVD};

/// Iteration bound of a dense decomposition of side `n`: generous for convergence (a few
/// iterations per eigenvalue), finite for data it cannot converge on (NaN, overflow).
pub fn decomposition_iter(n: usize) -> usize {
    crate::limits::MAX_DECOMPOSITION_ITER + 100 * n
}

/// Eigenvalues of a square matrix by a Schur decomposition with a bounded number of
/// iterations; `None` when it does not converge (or the matrix is not finite).
pub fn complex_eigenvalues(M: DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    if !all_finite(&M) {
        return None;
    }
    let n = M.nrows();
    Schur::try_new(M, f64::EPSILON, decomposition_iter(n)).map(|s| s.complex_eigenvalues().iter().copied().collect())
}

/// Singular value decomposition with a bounded number of iterations (`None`: no convergence).
pub fn svd(X: &DMatrix<f64>, u: bool, v: bool) -> Option<SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !all_finite(X) {
        return None;
    }
    SVD::try_new(X.clone(), u, v, f64::EPSILON, decomposition_iter(X.nrows().max(X.ncols())))
}

/// Length of `svec` of an `n × n` matrix.
pub fn svec_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Position of entry `(i, j)` (any order) in `svec`.
pub fn svec_index(i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    j * (j + 1) / 2 + i
}

/// `svec` of the symmetric part of `X`, appended to `out`.
pub fn svec_into(X: &DMatrix<f64>, out: &mut Vec<f64>) {
    let n = X.nrows();
    let s = std::f64::consts::SQRT_2;
    for j in 0..n {
        for i in 0..=j {
            if i == j {
                out.push(X[(i, i)]);
            } else {
                out.push(s * 0.5 * (X[(i, j)] + X[(j, i)]));
            }
        }
    }
}

/// `svec` of the symmetric part of `X`.
pub fn svec(X: &DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(svec_len(X.nrows()));
    svec_into(X, &mut out);
    out
}

/// Inverse of [`svec`]: the symmetric matrix of side `n` (`v.len()` must be `n (n + 1) / 2`).
pub fn smat(v: &[f64], n: usize) -> DMatrix<f64> {
    let s = std::f64::consts::SQRT_2;
    let mut X = DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let x = v[svec_index(i, j)];
            if i == j {
                X[(i, i)] = x;
            } else {
                X[(i, j)] = x / s;
                X[(j, i)] = x / s;
            }
        }
    }
    X
}

/// Symmetric part `(X + Xᵀ) / 2`.
pub fn sym(X: &DMatrix<f64>) -> DMatrix<f64> {
    (X + X.transpose()) * 0.5
}

/// Eigenvalues of the symmetric part of `X`, ascending.
pub fn sym_eigenvalues(X: &DMatrix<f64>) -> Vec<f64> {
    if X.nrows() == 0 {
        return Vec::new();
    }
    let n = X.nrows();
    if !all_finite(X) {
        return vec![f64::NAN; n];
    }
    let Some(eig) = SymmetricEigen::try_new(sym(X), f64::EPSILON, decomposition_iter(n)) else {
        return vec![f64::NAN; n];
    };
    let mut e: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    e.sort_by(|a, b| a.total_cmp(b));
    e
}

/// Largest eigenvalue of the symmetric part of `X` (`-inf` for an empty matrix).
pub fn max_eig(X: &DMatrix<f64>) -> f64 {
    sym_eigenvalues(X).last().copied().unwrap_or(f64::NEG_INFINITY)
}

/// Smallest eigenvalue of the symmetric part of `X` (`+inf` for an empty matrix).
pub fn min_eig(X: &DMatrix<f64>) -> f64 {
    sym_eigenvalues(X).first().copied().unwrap_or(f64::INFINITY)
}

/// Spectral norm (largest singular value).
pub fn norm2(X: &DMatrix<f64>) -> f64 {
    if X.is_empty() {
        return 0.0;
    }
    svd(X, false, false).map_or(f64::NAN, |s| s.singular_values.max())
}

/// Moore–Penrose pseudo-inverse, singular values below `rtol · σ_max` treated as zero.
pub fn pinv(X: &DMatrix<f64>) -> DMatrix<f64> {
    let (m, n) = X.shape();
    if X.is_empty() || norm2(X) == 0.0 {
        return DMatrix::zeros(n, m);
    }
    let rtol = f64::EPSILON * m.max(n) as f64 * 10.0;
    let Some(svd) = svd(X, true, true) else {
        return DMatrix::from_element(n, m, f64::NAN);
    };
    let smax = svd.singular_values.max();
    match svd.pseudo_inverse(rtol * smax) {
        Ok(p) => p,
        Err(_) => DMatrix::zeros(n, m),
    }
}

/// Numerical rank (singular values above `rtol · σ_max`).
pub fn rank(X: &DMatrix<f64>) -> usize {
    if X.is_empty() {
        return 0;
    }
    let Some(s) = svd(X, false, false) else {
        return 0;
    };
    let sv = s.singular_values;
    let smax = sv.max();
    if smax == 0.0 {
        return 0;
    }
    let rtol = f64::EPSILON * X.nrows().max(X.ncols()) as f64 * 10.0;
    sv.iter().filter(|&&s| s > rtol * smax).count()
}

/// Inverse of a symmetric positive-definite matrix by Cholesky, `None` if not positive definite.
pub fn spd_inverse(X: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    sym(X).cholesky().map(|c| c.inverse())
}

/// Row-major construction, for readable literals.
pub fn mat(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

/// Diagonal matrix.
pub fn diag(d: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_row_slice(d))
}

/// True when every entry is finite.
pub fn all_finite(X: &DMatrix<f64>) -> bool {
    X.iter().all(|x| x.is_finite())
}

/// The matrix as a vector of rows (for JSON and TOML).
pub fn to_rows(X: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..X.nrows())
        .map(|i| (0..X.ncols()).map(|j| X[(i, j)]).collect())
        .collect()
}

