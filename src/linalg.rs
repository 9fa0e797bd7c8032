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

extern "C" {
    // LAPACK of the system OpenBLAS that build.rs links (for clarabel): balancing, Hessenberg
    // reduction and the double-shift QR algorithm of small matrices
    fn dgebal_(job: *const u8, n: *const i32, a: *mut f64, lda: *const i32, ilo: *mut i32, ihi: *mut i32,
               scale: *mut f64, info: *mut i32, len_job: usize);
    fn dgehrd_(n: *const i32, ilo: *const i32, ihi: *const i32, a: *mut f64, lda: *const i32, tau: *mut f64,
               work: *mut f64, lwork: *const i32, info: *mut i32);
    fn dgesvd_(jobu: *const u8, jobvt: *const u8, m: *const i32, n: *const i32, a: *mut f64, lda: *const i32,
               s: *mut f64, u: *mut f64, ldu: *const i32, vt: *mut f64, ldvt: *const i32, work: *mut f64,
               lwork: *const i32, info: *mut i32, len_jobu: usize, len_jobvt: usize);
    fn dhseqr_(job: *const u8, compz: *const u8, n: *const i32, ilo: *const i32, ihi: *const i32, h: *mut f64,
               ldh: *const i32, wr: *mut f64, wi: *mut f64, z: *mut f64, ldz: *const i32, work: *mut f64,
               lwork: *const i32, info: *mut i32, len_job: usize, len_compz: usize);
    fn dlahqr_(wantt: *const i32, wantz: *const i32, n: *const i32, ilo: *const i32, ihi: *const i32, h: *mut f64,
               ldh: *const i32, wr: *mut f64, wi: *mut f64, iloz: *const i32, ihiz: *const i32, z: *mut f64,
               ldz: *const i32, info: *mut i32);
}

/// Eigenvalues of a square matrix; `None` when the QR iteration does not converge or the matrix
/// is not finite. LAPACK: balancing (`dgebal`), Hessenberg reduction (`dgehrd`) and the
/// double-shift QR algorithm (`dlahqr`, whose iterations LAPACK bounds by `30 max(10, n)` per
/// eigenvalue), what `dgeev` does for a side up to 75; above it `dgeev` switches to its
/// multishift QR, which on the verification's collocation matrices (side 75 to 100) was twice
/// as slow as nalgebra's [`Schur`] and four times as slow as `dlahqr`; it is used from a side of
/// [`LARGE_QR`] on, where it is the faster. [`Schur`] with a bounded number of iterations when
/// LAPACK reports a failure.
pub fn complex_eigenvalues(M: DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    if !all_finite(&M) {
        return None;
    }
    let n = M.nrows();
    if n == 0 {
        return Some(Vec::new());
    }
    if let Some(v) = lapack_eigenvalues(M.clone()) {
        return Some(v);
    }
    Schur::try_new(M, f64::EPSILON, decomposition_iter(n)).map(|s| s.complex_eigenvalues().iter().copied().collect())
}

/// From this side on, [`complex_eigenvalues`] uses LAPACK's multishift QR (`dhseqr`), below it
/// the double-shift one (`dlahqr`), which is the faster on the verification's matrices (side 75
/// to 100: 1.3 ms against 4.3 ms for `dgeev` at 100) but scales worse.
const LARGE_QR: usize = 250;

fn lapack_eigenvalues(mut M: DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    let n = M.nrows();
    let ni = i32::try_from(n).ok()?;
    let (mut ilo, mut ihi, mut info) = (1i32, ni, 0i32);
    let mut scale = vec![0.0; n];
    let (mut wr, mut wi) = (vec![0.0; n], vec![0.0; n]);
    let mut tau = vec![0.0; n.max(2) - 1];
    let lwork = i32::try_from(64 * n).ok()?;
    let mut work = vec![0.0; 64 * n];
    let (no, one) = (0i32, 1i32);
    let mut z = [0.0f64; 1];
    // SAFETY: column-major n × n data with leading dimension n; every output has the length
    // LAPACK documents (scale, wr, wi: n; tau: n − 1; work: lwork ≥ n); no Schur vectors asked
    unsafe {
        dgebal_(b"B".as_ptr(), &ni, M.as_mut_ptr(), &ni, &mut ilo, &mut ihi, scale.as_mut_ptr(), &mut info, 1);
        if info != 0 {
            return None;
        }
        dgehrd_(&ni, &ilo, &ihi, M.as_mut_ptr(), &ni, tau.as_mut_ptr(), work.as_mut_ptr(), &lwork, &mut info);
        if info != 0 {
            return None;
        }
        // dlahqr reads only the Hessenberg part; the reflectors below it are left as dgehrd wrote them
        for j in 0..n {
            for i in j + 2..n {
                M[(i, j)] = 0.0;
            }
        }
        if n < LARGE_QR {
            dlahqr_(&no, &no, &ni, &ilo, &ihi, M.as_mut_ptr(), &ni, wr.as_mut_ptr(), wi.as_mut_ptr(), &one, &one,
                    z.as_mut_ptr(), &one, &mut info);
        } else {
            // large: the multishift QR with aggressive early deflation (it fills in the isolated ones)
            dhseqr_(b"E".as_ptr(), b"N".as_ptr(), &ni, &ilo, &ihi, M.as_mut_ptr(), &ni, wr.as_mut_ptr(),
                    wi.as_mut_ptr(), z.as_mut_ptr(), &one, work.as_mut_ptr(), &lwork, &mut info, 1, 1);
        }
    }
    if info != 0 {
        return None;
    }
    // the eigenvalues dgebal isolated (rows outside ilo..ihi) are diagonal entries (as in dhseqr)
    for i in (0..(ilo - 1) as usize).chain(ihi as usize..n) {
        wr[i] = M[(i, i)];
        wi[i] = 0.0;
    }
    Some(wr.into_iter().zip(wi).map(|(re, im)| Complex::new(re, im)).collect())
}

/// `X = U Σ Vᵀ` of a square matrix by LAPACK's `dgesvd` (the system OpenBLAS): `(U, σ, Vᵀ)`,
/// the singular values in decreasing order; `None` when it does not converge or `X` is not
/// finite. (nalgebra's [`SVD`] returned wrong factors for `A1` of `rip-mujoco`, a rank-one
/// matrix with two zero rows: a singular value of 5.4 where the norm is 2.8.)
pub fn lapack_svd(X: &DMatrix<f64>) -> Option<(DMatrix<f64>, Vec<f64>, DMatrix<f64>)> {
    let n = X.nrows();
    if X.ncols() != n || n == 0 || !all_finite(X) {
        return None;
    }
    let ni = i32::try_from(n).ok()?;
    let mut A = X.clone();
    let (mut U, mut Vt) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    let mut sv = vec![0.0; n];
    let lwork = 64 * n + 16;
    let lw = i32::try_from(lwork).ok()?;
    let mut work = vec![0.0; lwork];
    let mut info = 0i32;
    // SAFETY: column-major n × n input and outputs with leading dimension n, singular values of
    // length n, a workspace above dgesvd's minimum max(3n + n, 5n)
    unsafe {
        dgesvd_(b"A".as_ptr(), b"A".as_ptr(), &ni, &ni, A.as_mut_ptr(), &ni, sv.as_mut_ptr(), U.as_mut_ptr(), &ni,
                Vt.as_mut_ptr(), &ni, work.as_mut_ptr(), &lw, &mut info, 1, 1);
    }
    (info == 0).then_some((U, sv, Vt))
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

/// `X` (`m × n`) padded with zeros to a square matrix of side `max(m, n)`.
fn padded(X: &DMatrix<f64>) -> DMatrix<f64> {
    let (m, n) = X.shape();
    let k = m.max(n);
    let mut Z = DMatrix::zeros(k, k);
    Z.view_mut((0, 0), (m, n)).copy_from(X);
    Z
}

/// Moore–Penrose pseudo-inverse, singular values below `rtol · σ_max` treated as zero (by
/// LAPACK's SVD of `X` padded to a square: nalgebra's factors were wrong on rip-mujoco's `A1`).
pub fn pinv(X: &DMatrix<f64>) -> DMatrix<f64> {
    let (m, n) = X.shape();
    if X.is_empty() || norm2(X) == 0.0 {
        return DMatrix::zeros(n, m);
    }
    let rtol = f64::EPSILON * m.max(n) as f64 * 10.0;
    let Some((U, sv, Vt)) = lapack_svd(&padded(X)) else {
        return DMatrix::from_element(n, m, f64::NAN);
    };
    let smax = sv[0];
    let k = sv.len();
    let mut S = DMatrix::zeros(k, k);
    for (i, &s) in sv.iter().enumerate() {
        if s > rtol * smax {
            S[(i, i)] = 1.0 / s;
        }
    }
    let Xp = Vt.transpose() * S * U.transpose();
    Xp.view((0, 0), (n, m)).into_owned()
}

/// Numerical rank (singular values above `rtol · σ_max`).
pub fn rank(X: &DMatrix<f64>) -> usize {
    if X.is_empty() {
        return 0;
    }
    let Some((_, sv, _)) = lapack_svd(&padded(X)) else {
        return 0;
    };
    let smax = sv[0];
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

/// `X` is `rows × cols` and finite; else the error naming `field`.
pub fn check_matrix(field: &str, X: &DMatrix<f64>, rows: usize, cols: usize) -> crate::error::Result<()> {
    if X.shape() != (rows, cols) {
        return Err(crate::error::Error::Dimension { field: field.into(), expected: format!("{rows} x {cols}"), got: format!("{} x {}", X.nrows(), X.ncols()) });
    }
    if !all_finite(X) {
        return Err(crate::error::Error::NonFinite { field: field.into() });
    }
    Ok(())
}

/// The matrix as a vector of rows (for JSON and TOML).
pub fn to_rows(X: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..X.nrows())
        .map(|i| (0..X.ncols()).map(|j| X[(i, j)]).collect())
        .collect()
}


/// `‖X‖₁`, the largest column sum of magnitudes.
fn norm1(X: &DMatrix<f64>) -> f64 {
    X.column_iter().map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// `e^X` by scaling and squaring with a Taylor polynomial (`‖X/2ˢ‖₁ ≤ 1/2`, 18 terms: a
/// truncation below `10⁻¹⁹` relative), for the small matrices of the loop analysis.
pub fn expm(X: &DMatrix<f64>) -> DMatrix<f64> {
    let n = X.nrows();
    let nrm = norm1(X);
    let s = if nrm > 0.5 { (nrm / 0.5).log2().ceil() as i32 } else { 0 };
    let Y = X / 2f64.powi(s);
    let mut term = DMatrix::<f64>::identity(n, n);
    let mut sum = term.clone();
    for k in 1..=18 {
        term = &term * &Y / k as f64;
        sum += &term;
    }
    for _ in 0..s {
        sum = &sum * &sum;
    }
    sum
}

/// The principal real logarithm of `X` (`e^{log X} = X`, eigenvalues of `log X` with imaginary
/// parts in `(−π, π)`), by inverse scaling and squaring (Kenney and Laub, "Condition estimates
/// for matrix functions", SIAM J. Matrix Anal. Appl. 10, 1989): square roots by the
/// Denman–Beavers iteration until `‖X^{1/2ᵏ} − I‖₁ ≤ 0.1`, the series of `log(I + E)` there, times
/// `2ᵏ`. `None` where no real logarithm exists (an eigenvalue on the closed negative real axis) or
/// the result does not reproduce `X` (`‖e^{log X} − X‖₁ > 10⁻¹⁰ ‖X‖₁`).
pub fn logm(X: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = X.nrows();
    if n == 0 || X.ncols() != n || !all_finite(X) {
        return None;
    }
    let ev = complex_eigenvalues(X.clone())?;
    let scale = ev.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if ev.iter().any(|z| z.re <= 0.0 && z.im.abs() <= 1e-12 * scale.max(f64::MIN_POSITIVE)) {
        return None;
    }
    let I = DMatrix::<f64>::identity(n, n);
    let mut Y = X.clone();
    let mut k = 0;
    while norm1(&(&Y - &I)) > 0.1 {
        if k == 64 {
            return None;
        }
        // Denman–Beavers: Yᵢ → X^{1/2}, Zᵢ → X^{−1/2}
        let mut Z = I.clone();
        for _ in 0..100 {
            let Yi = Y.clone().try_inverse()?;
            let Zi = Z.clone().try_inverse()?;
            let Yn = (&Y + &Zi) * 0.5;
            Z = (&Z + &Yi) * 0.5;
            let step = norm1(&(&Yn - &Y));
            Y = Yn;
            if step <= 1e-15 * norm1(&Y) {
                break;
            }
        }
        k += 1;
    }
    // log(I + E) = Σ (−1)^{j+1} Eʲ / j, ‖E‖₁ ≤ 0.1: 0.1⁴⁰/40 is far below the round-off
    let E = &Y - &I;
    let mut pow = E.clone();
    let mut L = E.clone();
    for j in 2..=40 {
        pow = &pow * &E;
        let sign = if j % 2 == 0 { -1.0 } else { 1.0 };
        L += &pow * (sign / j as f64);
    }
    let L = L * 2f64.powi(k);
    (all_finite(&L) && norm1(&(expm(&L) - X)) <= 1e-10 * norm1(X)).then_some(L)
}
