//! Spectral abscissa of the linear delay system `ẋ = A0 x + A1 x(t − τ)`: the largest real part
//! of the roots of `det(s I − A0 − A1 e^{−sτ}) = 0`.
//!
//! The infinitesimal generator of the solution semigroup on `C([−τ, 0], Rⁿ)` is discretised by
//! Chebyshev collocation on `N + 1` nodes `θⱼ = (τ/2)(cos(jπ/N) − 1)` (Breda, Maset, Vermiglio):
//! the first block row is the boundary condition `u'(0) = A0 u(0) + A1 u(−τ)`, the others are the
//! Chebyshev differentiation matrix scaled by `2/τ`. Its rightmost eigenvalues approximate the
//! rightmost roots; each is refined by Newton's method on `det Δ(s)`, with step
//! `1 / tr(Δ(s)⁻¹ Δ'(s))`, `Δ'(s) = I + τ A1 e^{−sτ}`.
//!
//! Valid range: a delay with `τ (‖A0‖ + Σ‖Aᵢ‖) ≤` [`NEGLIGIBLE_DELAY`] is treated as no delay (its
//! term joins `A0`). Below that the collocation's `2/τ` swamps the matrix in round-off (the
//! abscissa of `ż = −z + 1.5 z(t − τ)`, +0.5 for every small `τ`, came out −13.4 at `τ = 1e-15`
//! and NaN for a subnormal `τ`), while the rightmost roots of the delayed system differ from those
//! of `A0 + A1` by a relative `O(τ ‖A‖)`, within 1e-8.
#![allow(non_snake_case)]

use nalgebra::{Complex, DMatrix};

/// Rightmost characteristic roots and the spectral abscissa.
#[derive(Debug, Clone)]
pub struct Spectrum {
    /// Largest real part over the roots found.
    pub abscissa: f64,
    /// Rightmost roots, refined, sorted by decreasing real part.
    pub roots: Vec<Complex<f64>>,
}

/// `τ (‖A0‖ + Σ‖Aᵢ‖)` (Frobenius norms) at or below which a delay is no delay (see the module).
pub const NEGLIGIBLE_DELAY: f64 = 1e-8;

/// True when the delay `tau` of a system whose matrices have norms summing to `scale` is
/// negligible ([`NEGLIGIBLE_DELAY`]).
fn negligible(tau: f64, scale: f64) -> bool {
    tau == 0.0 || tau * scale <= NEGLIGIBLE_DELAY
}

/// Collocation nodes used by [`spectral_abscissa`].
pub const DEFAULT_NODES: usize = 24;

/// Chebyshev differentiation matrix on `x_j = cos(jπ/N)`, `j = 0..N`.
pub fn cheb_diff(N: usize) -> DMatrix<f64> {
    let x: Vec<f64> = (0..=N)
        .map(|j| (std::f64::consts::PI * j as f64 / N as f64).cos())
        .collect();
    let c = |i: usize| {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        if i == 0 || i == N {
            2.0 * s
        } else {
            s
        }
    };
    let mut D = DMatrix::zeros(N + 1, N + 1);
    for i in 0..=N {
        for j in 0..=N {
            if i != j {
                D[(i, j)] = c(i) / c(j) / (x[i] - x[j]);
            }
        }
        let row: f64 = (0..=N).filter(|&j| j != i).map(|j| D[(i, j)]).sum();
        D[(i, i)] = -row;
    }
    D
}

/// Newton refinement of a characteristic root; `None` if it does not converge.
pub fn newton_root(A0: &DMatrix<f64>, A1: &DMatrix<f64>, tau: f64, s0: Complex<f64>) -> Option<Complex<f64>> {
    let term = (A1.clone(), tau);
    newton_multi(A0, &[&term], s0)
}

/// Side of a collocation matrix from which its eigenvalues are computed on a worker thread while
/// the caller polls for interruption (below it, about 20 ms of work, between polls only).
const THREADED_SIDE: usize = 200;

/// The eigenvalue workers still running. One left inside LAPACK when the process exits (the
/// caller was interrupted and went on) deadlocks OpenBLAS's own shutdown (`blas_thread_shutdown`,
/// run by the loader's finalisers, joins its pool while the worker uses it): a C `atexit` handler,
/// which runs before those finalisers, waits for them (each ends within one decomposition, below a
/// second at the size limit).
mod workers {
    use std::sync::{Condvar, Mutex, Once};
    use std::time::Duration;

    static COUNT: Mutex<usize> = Mutex::new(0);
    static DONE: Condvar = Condvar::new();
    static REGISTER: Once = Once::new();

    extern "C" {
        fn atexit(f: extern "C" fn()) -> i32;
    }

    extern "C" fn wait_for_workers() {
        let Ok(mut n) = COUNT.lock() else { return };
        // bounded: a worker that never ends must not keep the process alive
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while *n > 0 {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return;
            }
            match DONE.wait_timeout(n, left) {
                Ok((g, _)) => n = g,
                Err(_) => return,
            }
        }
    }

    /// One running worker, counted from its start to its drop.
    pub struct Running(());

    impl Running {
        pub fn start() -> Self {
            // SAFETY: registers a plain C callback that only touches this module's statics
            REGISTER.call_once(|| unsafe {
                atexit(wait_for_workers);
            });
            if let Ok(mut n) = COUNT.lock() {
                *n += 1;
            }
            Running(())
        }
    }

    impl Drop for Running {
        fn drop(&mut self) {
            if let Ok(mut n) = COUNT.lock() {
                *n = n.saturating_sub(1);
            }
            DONE.notify_all();
        }
    }
}

/// Eigenvalues of `M` (none where the decomposition does not converge: non-finite or overflowing
/// data), interruptible: where a hook is installed ([`crate::limits::with_hook`]) and `M` is
/// large, the dense decomposition (up to seconds, and not interruptible itself) runs on a worker
/// thread while this thread asks the hook every [`crate::limits::POLL`]; on a request to stop it
/// returns [`crate::Error::Interrupted`] at once, and the worker's result is dropped when it ends.
fn eigenvalues(M: DMatrix<f64>) -> crate::Result<Vec<Complex<f64>>> {
    use std::sync::mpsc;
    crate::limits::check()?;
    let eig = |M: DMatrix<f64>| crate::linalg::complex_eigenvalues(M).unwrap_or_default();
    if M.nrows() < THREADED_SIDE || !crate::limits::hooked() {
        return Ok(eig(M));
    }
    let (tx, rx) = mpsc::channel();
    let cell = std::sync::Arc::new(std::sync::Mutex::new(Some(M)));
    let work = cell.clone();
    let guard = workers::Running::start();
    let spawned = std::thread::Builder::new().name("riplmi-eigenvalues".into()).spawn(move || {
        let _running = guard;
        if let Some(M) = work.lock().ok().and_then(|mut m| m.take()) {
            let _ = tx.send(eig(M));
        }
    });
    if spawned.is_err() {
        // no thread to be had: the decomposition here, uninterrupted
        let M = cell.lock().ok().and_then(|mut m| m.take()).unwrap_or_else(|| DMatrix::zeros(0, 0));
        return Ok(eig(M));
    }
    loop {
        match rx.recv_timeout(crate::limits::POLL / 5) {
            Ok(v) => return Ok(v),
            Err(mpsc::RecvTimeoutError::Timeout) => crate::limits::check()?,
            // the worker panicked: nothing is known
            Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(vec![]),
        }
    }
}

/// The result of an interrupted spectrum: nothing is known.
fn unknown() -> Spectrum {
    Spectrum { abscissa: f64::NAN, roots: vec![] }
}

/// Rightmost roots of `ẋ = A0 x + A1 x(t − τ)` with `nodes` collocation nodes (NaN and no roots
/// when the work was interrupted: see [`try_spectrum`]).
pub fn spectrum(A0: &DMatrix<f64>, A1: &DMatrix<f64>, tau: f64, nodes: usize) -> Spectrum {
    try_spectrum(A0, A1, tau, nodes).unwrap_or_else(|_| unknown())
}

/// [`spectrum`], or [`crate::Error::Interrupted`] when the hook of [`crate::limits::with_hook`]
/// asks to stop (the eigenvalue step and the Newton refinements poll it).
pub fn try_spectrum(A0: &DMatrix<f64>, A1: &DMatrix<f64>, tau: f64, nodes: usize) -> crate::Result<Spectrum> {
    let n = A0.nrows();
    if n == 0 {
        return Ok(Spectrum { abscissa: f64::NEG_INFINITY, roots: vec![] });
    }
    let no_delay = A1.iter().all(|&v| v == 0.0) || negligible(tau, A0.norm() + A1.norm());
    let mut candidates = if no_delay {
        eigenvalues(A0 + A1)?
    } else {
        let N = nodes.max(4);
        let D = cheb_diff(N) * (2.0 / tau);
        eigenvalues(match low_rank(A1) {
            Some((U, W)) => reduced_collocation(A0, &U, &W, &D),
            None => {
                let size = (N + 1) * n;
                let mut M = DMatrix::zeros(size, size);
                M.view_mut((0, 0), (n, n)).copy_from(A0);
                M.view_mut((0, N * n), (n, n)).copy_from(A1);
                for i in 1..=N {
                    for j in 0..=N {
                        for k in 0..n {
                            M[(i * n + k, j * n + k)] = D[(i, j)];
                        }
                    }
                }
                M
            }
        })?
    };
    candidates.retain(|z| z.is_finite());
    candidates.sort_by(|a, b| b.re.total_cmp(&a.re));
    // refine the rightmost few; spurious collocation eigenvalues lie far to the left
    let keep = if no_delay { candidates.len() } else { (4 * n).min(candidates.len()) };
    let mut roots: Vec<Complex<f64>> = candidates[..keep]
        .iter()
        .map(|&z| {
            crate::limits::check()?;
            Ok(if no_delay {
                z
            } else {
                match newton_root(A0, A1, tau, z) {
                    Some(r) if (r - z).norm() <= 0.1 * (1.0 + z.norm()) => r,
                    _ => z,
                }
            })
        })
        .collect::<crate::Result<_>>()?;
    roots.sort_by(|a, b| b.re.total_cmp(&a.re));
    // no root found for n > 0: the decomposition failed (non-finite data), nothing is known
    let abscissa = roots.first().map_or(f64::NAN, |r| r.re);
    Ok(Spectrum { abscissa, roots })
}

/// `A1 = U Wᵀ` with `U, W` of `r < n` columns when `A1` has numerical rank `r < n` (singular
/// values above `n ε σ_max`, the round-off of `A1` itself), else `None`. The factors are checked:
/// `‖A1 − U Wᵀ‖` must be within that round-off, or the full collocation is used.
fn low_rank(A1: &DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let n = A1.nrows();
    let (u, sv, vt) = crate::linalg::lapack_svd(A1)?;
    let smax = sv.first().copied().unwrap_or(0.0);
    let tol = n as f64 * f64::EPSILON * smax;
    let r = sv.iter().take_while(|&&s| s > tol).count();
    if r == 0 || r >= n {
        return None;
    }
    let U = DMatrix::from_fn(n, r, |i, k| u[(i, k)] * sv[k]);
    let W = DMatrix::from_fn(n, r, |i, k| vt[(k, i)]);
    let residual = (A1 - &U * W.transpose()).abs().max();
    let scale = A1.abs().max();
    (residual <= 16.0 * n as f64 * f64::EPSILON * scale.max(smax)).then_some((U, W))
}

/// The collocation matrix for a delayed term of low rank, `A1 = U Wᵀ` (`r` columns): with
/// `z_i = Wᵀ u(θ_i)` at the nodes `i ≥ 1`, the generator's equations `λ u(θ_i) = Σ_j D_ij u(θ_j)`
/// (`i ≥ 1`) and `λ u(0) = A0 u(0) + U z_N` close on `(u(0), z_1, …, z_N)`, a matrix of side
/// `n + N r` instead of `(N + 1) n`. Both have characteristic polynomial
/// `det(λ I − D̃)^k · det(λ I − A0 − ρ(λ) A1)` (`D̃` the differentiation matrix on the nodes
/// `1..N`, `ρ` the collocation's rational approximant of `e^{−λτ}`, `k = n` or `r`), so the same
/// eigenvalues, up to the multiplicity of the spurious ones of `D̃` (far in the left half-plane).
fn reduced_collocation(A0: &DMatrix<f64>, U: &DMatrix<f64>, W: &DMatrix<f64>, D: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, r) = (A0.nrows(), U.ncols());
    let N = D.nrows() - 1;
    let size = n + N * r;
    let mut M = DMatrix::zeros(size, size);
    M.view_mut((0, 0), (n, n)).copy_from(A0);
    M.view_mut((0, n + (N - 1) * r), (n, r)).copy_from(U);
    let Wt = W.transpose();
    for i in 1..=N {
        let row = n + (i - 1) * r;
        M.view_mut((row, 0), (r, n)).copy_from(&(&Wt * D[(i, 0)]));
        for j in 1..=N {
            for k in 0..r {
                M[(row + k, n + (j - 1) * r + k)] = D[(i, j)];
            }
        }
    }
    M
}

/// Check the input of [`spectrum_multi`] (and [`spectrum`]): square `n × n` matrices, finite,
/// delays finite and `>= 0`, at least 2 nodes, and a collocation matrix of side `(nodes + 1) n`
/// within [`crate::limits::MAX_SPECTRUM_SIDE`].
pub fn check_input(A0: &DMatrix<f64>, delayed: &[(DMatrix<f64>, f64)], nodes: usize) -> crate::Result<()> {
    use crate::Error;
    let n = A0.nrows();
    if A0.ncols() != n {
        return Err(Error::Dimension { field: "A0".into(), expected: "a square matrix".into(), got: format!("{} x {}", n, A0.ncols()) });
    }
    if !crate::linalg::all_finite(A0) {
        return Err(Error::NonFinite { field: "A0".into() });
    }
    for (k, (A, t)) in delayed.iter().enumerate() {
        let field = if delayed.len() == 1 { "A1".to_string() } else { format!("delayed[{k}]") };
        if A.shape() != (n, n) {
            return Err(Error::Dimension { field, expected: format!("{n} x {n} (as A0)"), got: format!("{} x {}", A.nrows(), A.ncols()) });
        }
        if !crate::linalg::all_finite(A) {
            return Err(Error::NonFinite { field });
        }
        if !(t.is_finite() && *t >= 0.0) {
            let f = if delayed.len() == 1 { "tau".to_string() } else { format!("delayed[{k}]") };
            return Err(Error::invalid(f, format!("delay must be finite and >= 0, got {t}")));
        }
    }
    if nodes < 2 {
        return Err(Error::invalid("nodes", format!("must be >= 2, got {nodes}")));
    }
    let side = (nodes as f64 + 1.0) * n as f64;
    crate::limits::require("nodes", side, "MAX_SPECTRUM_SIDE", crate::limits::MAX_SPECTRUM_SIDE,
        "a collocation matrix of side (nodes + 1) * n =")?;
    Ok(())
}

/// Spectral abscissa with [`DEFAULT_NODES`] nodes.
pub fn spectral_abscissa(A0: &DMatrix<f64>, A1: &DMatrix<f64>, tau: f64) -> f64 {
    spectrum(A0, A1, tau, DEFAULT_NODES).abscissa
}

/// Rightmost roots of `ẋ = A0 x + Σₖ Aₖ x(t − τₖ)` (several delays), by the same collocation on
/// `[−τ_max, 0]`: the delayed values `u(−τₖ)` are the barycentric Lagrange interpolants of the
/// nodes, and Newton refines on `det(sI − A0 − Σ Aₖ e^{−sτₖ})` (NaN and no roots when the work
/// was interrupted: see [`try_spectrum_multi`]).
pub fn spectrum_multi(A0: &DMatrix<f64>, delayed: &[(DMatrix<f64>, f64)], nodes: usize) -> Spectrum {
    try_spectrum_multi(A0, delayed, nodes).unwrap_or_else(|_| unknown())
}

/// [`spectrum_multi`], or [`crate::Error::Interrupted`] as [`try_spectrum`].
pub fn try_spectrum_multi(A0: &DMatrix<f64>, delayed: &[(DMatrix<f64>, f64)], nodes: usize) -> crate::Result<Spectrum> {
    let n = A0.nrows();
    let scale = A0.norm() + delayed.iter().map(|(A, _)| A.norm()).sum::<f64>();
    let terms: Vec<&(DMatrix<f64>, f64)> =
        delayed.iter().filter(|(A, t)| !negligible(*t, scale) && A.iter().any(|&v| v != 0.0)).collect();
    // undelayed terms (and negligibly delayed ones) join A0
    let mut A00 = A0.clone();
    for (A, t) in delayed {
        if negligible(*t, scale) {
            A00 += A;
        }
    }
    if terms.is_empty() || n == 0 {
        return try_spectrum(&A00, &DMatrix::zeros(n, n), 0.0, nodes);
    }
    if terms.len() == 1 {
        return try_spectrum(&A00, &terms[0].0, terms[0].1, nodes);
    }
    let tmax = terms.iter().map(|t| t.1).fold(0.0, f64::max);
    let N = nodes.max(4);
    let D = cheb_diff(N) * (2.0 / tmax);
    let x: Vec<f64> = (0..=N).map(|j| (std::f64::consts::PI * j as f64 / N as f64).cos()).collect();
    // barycentric weights of the Chebyshev points of the second kind
    let w: Vec<f64> = (0..=N)
        .map(|j| {
            let s = if j % 2 == 0 { 1.0 } else { -1.0 };
            if j == 0 || j == N { 0.5 * s } else { s }
        })
        .collect();
    let lagrange = |theta: f64| -> Vec<f64> {
        // θ ∈ [−τ_max, 0] ↦ ξ = 2θ/τ_max + 1 ∈ [−1, 1]
        let xi = 2.0 * theta / tmax + 1.0;
        if let Some(j) = x.iter().position(|&xj| (xi - xj).abs() < 1e-14) {
            let mut e = vec![0.0; N + 1];
            e[j] = 1.0;
            return e;
        }
        let terms: Vec<f64> = (0..=N).map(|j| w[j] / (xi - x[j])).collect();
        let sum: f64 = terms.iter().sum();
        terms.into_iter().map(|t| t / sum).collect()
    };
    let size = (N + 1) * n;
    let mut M = DMatrix::zeros(size, size);
    M.view_mut((0, 0), (n, n)).copy_from(&A00);
    for (A, t) in &terms {
        let l = lagrange(-*t);
        for (j, lj) in l.iter().enumerate() {
            if *lj != 0.0 {
                let mut blk = M.view_mut((0, j * n), (n, n));
                blk += A * *lj;
            }
        }
    }
    for i in 1..=N {
        for j in 0..=N {
            for k in 0..n {
                M[(i * n + k, j * n + k)] = D[(i, j)];
            }
        }
    }
    let mut cand: Vec<Complex<f64>> = eigenvalues(M)?.into_iter().filter(|z| z.is_finite()).collect();
    cand.sort_by(|a, b| b.re.total_cmp(&a.re));
    let keep = (4 * n).min(cand.len());
    let mut roots: Vec<Complex<f64>> = cand[..keep]
        .iter()
        .map(|&z| {
            crate::limits::check()?;
            Ok(match newton_multi(&A00, &terms, z) {
                Some(r) if (r - z).norm() <= 0.1 * (1.0 + z.norm()) => r,
                _ => z,
            })
        })
        .collect::<crate::Result<_>>()?;
    roots.sort_by(|a, b| b.re.total_cmp(&a.re));
    Ok(Spectrum { abscissa: roots.first().map_or(f64::NAN, |r| r.re), roots })
}

fn newton_multi(A0: &DMatrix<f64>, terms: &[&(DMatrix<f64>, f64)], s0: Complex<f64>) -> Option<Complex<f64>> {
    let n = A0.nrows();
    let mut s = s0;
    for _ in 0..50 {
        let mut D = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
            let id = if i == j { 1.0 } else { 0.0 };
            s * id - A0[(i, j)]
        });
        let mut Dp = DMatrix::<Complex<f64>>::identity(n, n);
        for (A, t) in terms {
            let e = (-s * *t).exp();
            for i in 0..n {
                for j in 0..n {
                    D[(i, j)] -= A[(i, j)] * e;
                    Dp[(i, j)] += A[(i, j)] * *t * e;
                }
            }
        }
        let X = D.lu().solve(&Dp)?;
        let tr: Complex<f64> = (0..n).map(|i| X[(i, i)]).sum();
        if tr.norm() == 0.0 || !tr.is_finite() {
            return None;
        }
        let step = Complex::new(1.0, 0.0) / tr;
        s -= step;
        if !s.is_finite() {
            return None;
        }
        if step.norm() <= 1e-14 * (1.0 + s.norm()) {
            return Some(s);
        }
    }
    None
}
