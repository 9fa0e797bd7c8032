//! Certificates of a given delay system `ẋ = A x + A_d x(t − h(t))` for a chosen **delay class**
//! (derived in `docs/delay-classes.md`):
//!
//! - [`DelayClass::Constant`]: every constant delay `h` in a window `[h̲, h̄]`, by the
//!   Bessel–Legendre functional of order `N` ([`constant`]); the window need not contain 0 (a
//!   system stable only on a delay window is certified there).
//! - [`DelayClass::FastVarying`]: every measurable `h(t) ∈ [0, h̄]`, varying however fast: at
//!   order 0 the loop analysis of [`super::certify`] (Jensen's inequality and the reciprocally
//!   convex bound), at order 1 the Wirtinger-based functional ([`wirtinger`]), at orders 2 and 3
//!   the Bessel–Legendre functional with a sum-of-squares condition on the delay ([`legendre`]).
//! - [`DelayClass::RateBounded`]: `h(t) ∈ [0, h̄]` with `ḣ ≤ μ < 1`: at order 0 Jensen's
//!   inequality and the reciprocally convex bound, at order 1 the Wirtinger-based functional with
//!   a rate-weighted term ([`rate`]), at orders 2 and 3 the fast-varying class's Bessel–Legendre
//!   functional with that term ([`legendre`]).
//! - [`DelayClass::Sampled`] and [`DelayClass::Aperiodic`]: `h(t) = t − t_k`, the sawtooth of a
//!   sample-and-hold `ẋ = A x + A_d x(t_k)`: every constant period up to `T̄` (each with a
//!   certificate of its own), or every sequence of periods `t_{k+1} − t_k ∈ [T̲, T̄]` (one
//!   certificate for all), by the discrete-time (lifted) functional with a norm-bounded remainder
//!   over a partition of the periods ([`sampled`]).
//!
//! Several delayed terms `ẋ = A x + Σᵢ A_i x(t − h_i(t))` ([`multi`]: each delay a ratio of one
//! common scale, or fixed) are certified in the constant and fast-varying classes.
//!
//! Each class's search returns the largest window it certifies and the matrices that prove it;
//! each `verify_*` rebuilds the inequalities from those matrices alone and checks them by
//! eigenvalues. The exact limits ([`exact_constant_window`], [`exact_period`]) come from the
//! spectrum (the characteristic roots by collocation, [`crate::spectrum`]) and from the
//! eigenvalues of the sampled system's transition matrix, independently of any LMI: a certified
//! figure above them is a bug.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::linalg::all_finite;

pub mod constant;
pub mod legendre;
pub mod multi;
pub mod rate;
pub mod sampled;
pub mod wirtinger;

pub use constant::{exact_constant_window, ConstantCertificate};
pub use multi::{DelayTerm, MultiConstantCertificate, MultiDelaySystem};
pub use sampled::{exact_period, SampledCertificate};

/// The delay system `ẋ = A x + A_d x(t − h(t))` (for the sampled classes `x(t − h(t)) = x(t_k)`).
#[derive(Debug, Clone)]
pub struct DelaySystem {
    pub A: DMatrix<f64>,
    pub Ad: DMatrix<f64>,
}

impl DelaySystem {
    /// Shapes and finiteness, each error naming its field.
    pub fn new(A: DMatrix<f64>, Ad: DMatrix<f64>) -> Result<Self> {
        let n = A.nrows();
        if n == 0 || A.ncols() != n {
            return Err(Error::Dimension { field: "A".into(), expected: "n x n, n >= 1".into(), got: format!("{} x {}", A.nrows(), A.ncols()) });
        }
        if Ad.nrows() != n || Ad.ncols() != n {
            return Err(Error::Dimension { field: "Ad".into(), expected: format!("{n} x {n}"), got: format!("{} x {}", Ad.nrows(), Ad.ncols()) });
        }
        if !all_finite(&A) {
            return Err(Error::NonFinite { field: "A".into() });
        }
        if !all_finite(&Ad) {
            return Err(Error::NonFinite { field: "Ad".into() });
        }
        crate::limits::require("A", n as f64, "MAX_SYNTH_STATES", crate::limits::MAX_SYNTH_STATES, "states of the system")?;
        Ok(DelaySystem { A, Ad })
    }

    pub fn n(&self) -> usize {
        self.A.nrows()
    }
}

/// The delay class of a certificate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "class")]
pub enum DelayClass {
    /// Constant delays in a window, Bessel–Legendre functional of this order (0: Jensen's).
    Constant { order: usize },
    /// `0 ≤ h(t) ≤ h̄`, any variation.
    FastVarying,
    /// `0 ≤ h(t) ≤ h̄`, `ḣ ≤ μ < 1` (the rate, and the order 0 or 1, given beside the class).
    RateBounded,
    /// Sample-and-hold, every constant period `T ∈ (0, T̄]` (or `[T̲, T̄]`).
    Sampled,
    /// Sample-and-hold, every sequence of periods in `(0, T̄]` (or `[T̲, T̄]`).
    Aperiodic,
}

impl DelayClass {
    /// The class from its name (`constant`, `fast-varying`, `sampled`, `aperiodic`) and order.
    pub fn parse(name: &str, order: usize) -> Result<Self> {
        if order > constant::MAX_ORDER {
            return Err(Error::invalid("order", format!("must be at most {}", constant::MAX_ORDER)));
        }
        let c = match name {
            "constant" => DelayClass::Constant { order },
            "fast-varying" => DelayClass::FastVarying,
            "rate-bounded" => DelayClass::RateBounded,
            "sampled" => DelayClass::Sampled,
            "aperiodic" => DelayClass::Aperiodic,
            _ => {
                return Err(Error::Unknown { field: "delay_class".into(), what: "delay class".into(), name: name.into(), known: "constant, fast-varying, rate-bounded, sampled, aperiodic".into() });
            }
        };
        if matches!(c, DelayClass::FastVarying | DelayClass::RateBounded) && order > legendre::MAX_ORDER {
            return Err(Error::invalid("order", format!("of the {name} class must be 0 (Jensen), 1 (Wirtinger) or a Bessel-Legendre order up to {}", legendre::MAX_ORDER)));
        }
        if order > 0 && !matches!(c, DelayClass::Constant { .. } | DelayClass::FastVarying | DelayClass::RateBounded) {
            return Err(Error::invalid("order", format!("applies to the constant, fast-varying and rate-bounded classes only (the {name} class has one functional)")));
        }
        Ok(c)
    }

    /// The class's name, as [`DelayClass::parse`] takes it.
    pub fn name(&self) -> &'static str {
        match self {
            DelayClass::Constant { .. } => "constant",
            DelayClass::FastVarying => "fast-varying",
            DelayClass::RateBounded => "rate-bounded",
            DelayClass::Sampled => "sampled",
            DelayClass::Aperiodic => "aperiodic",
        }
    }
}

/// `λ_max` of the symmetric part, normalised by `max(‖M‖, 1)`: negative with room when below
/// `−VERIFY_RTOL` ([`crate::certificate::VERIFY_RTOL`]).
pub(crate) fn negative_with_room(M: &DMatrix<f64>) -> bool {
    let s = crate::linalg::sym(M);
    all_finite(&s) && crate::linalg::max_eig(&s) < -crate::certificate::VERIFY_RTOL * crate::linalg::norm2(&s).max(1.0)
}

/// `diag(P₁₁, …, P₁₁)`, `blocks` copies of the `n × n` block `P₁₁`: the scale of a stated
/// margin on `ξ`'s state-sized blocks.
pub(crate) fn repeated(P11: &crate::lmi::Expr, n: usize, blocks: usize) -> crate::lmi::Expr {
    let mut out = crate::lmi::Expr::zeros(blocks * n, blocks * n);
    for b in 0..blocks {
        let mut L = DMatrix::zeros(blocks * n, n);
        L.view_mut((b * n, 0), (n, n)).fill_with_identity();
        out = out + P11.lmul(&L).rmul(&L.transpose());
    }
    out
}

/// The row `χ_k = x(b) − (−1)ᵏ x(a) − Σ_{i<k} (2i + 1)(1 − (−1)^{k+i}) Ωᵢ` of the Bessel–Legendre
/// inequality on a segment `[a, b]` (`∫ ẋ L_k` over it, `L_k` shifted to the segment with
/// `L_k(b) = 1`), from the rows selecting `x(b)`, `x(a)` and the normalised moments `Ωᵢ` (at
/// least `k` of them). With the moments of a moving window scaled by `1/h̄` it is the time
/// derivative of that window's `k`-th moment as well (`L_k' = Σ_{i<k} (2i + 1)(1 − (−1)^{k+i}) L_i`).
pub(crate) fn legendre_row(b: &DMatrix<f64>, a: &DMatrix<f64>, moments: &[DMatrix<f64>], k: usize) -> DMatrix<f64> {
    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
    let mut row = b - a * sign;
    for (j, om) in moments.iter().enumerate().take(k) {
        if (k - j) % 2 == 1 {
            row -= om * (2.0 * (2 * j + 1) as f64);
        }
    }
    row
}

/// Rows of a matrix (the JSON form of the certificates).
pub(crate) fn rows(M: &DMatrix<f64>) -> Vec<Vec<f64>> {
    crate::linalg::to_rows(M)
}

/// A matrix from rows, shape and finiteness checked (`field` names it in the error).
pub(crate) fn from_rows(field: &str, r: &[Vec<f64>], nr: usize, nc: usize) -> Result<DMatrix<f64>> {
    if r.len() != nr || r.iter().any(|row| row.len() != nc) {
        return Err(Error::invalid(format!("certificate.{field}"), format!("must be {nr} x {nc}")));
    }
    let M = DMatrix::from_fn(nr, nc, |i, j| r[i][j]);
    if !all_finite(&M) {
        return Err(Error::NonFinite { field: format!("certificate.{field}") });
    }
    Ok(M)
}

/// The largest bound in `(good, bad)` that `certify` proves, by bisection to `tol`, the first
/// probe at `first`: `good` a bound known to hold (or the range's start), `bad` one known not to;
/// the certificate of the largest proved bound, `None` when no probe is proved.
pub(crate) fn bisect<C>(mut good: f64, mut bad: f64, first: f64, tol: f64, mut certify: impl FnMut(f64) -> Result<Option<C>>) -> Result<Option<C>> {
    let mut best = None;
    let mut probe = first;
    while bad - good > tol {
        match certify(probe)? {
            Some(c) => {
                good = probe;
                best = Some(c);
            }
            None => bad = probe,
        }
        probe = 0.5 * (good + bad);
    }
    Ok(best)
}

/// The exact constant-delay window of `[0, upper]` and the tolerance `resolution` times its top,
/// for a class whose delays start at 0 (its bound is searched inside that top); the window alone
/// (no search) when `h = 0` is unstable or there is none.
pub(crate) fn from_zero_window(sys: &DelaySystem, upper: f64, resolution: f64) -> Result<(Option<(f64, f64)>, Option<f64>)> {
    if !(resolution.is_finite() && resolution > 0.0 && resolution < 0.5) {
        return Err(Error::invalid("resolution", "must be finite, > 0 and < 0.5 (relative)"));
    }
    let exact = constant::exact_constant_window(sys, upper)?;
    Ok(match exact {
        Some((0.0, hi)) => (exact, Some(resolution * hi)),
        _ => (exact, None),
    })
}

/// `relative_margin` in `[0, 0.5)`.
pub(crate) fn check_rel(rel: f64) -> Result<()> {
    if !(rel.is_finite() && (0.0..0.5).contains(&rel)) {
        return Err(Error::invalid("relative_margin", "must be in [0, 0.5)"));
    }
    Ok(())
}

/// The default stated relative margin of a delay-class certificate: the decay the inequalities
/// must show, relative to the functional (`Φ ⪯ −ρ diag(P₁₁, …)`), far above the verification's
/// round-off and small enough not to cost the window a visible digit.
pub const DEFAULT_CLASS_MARGIN: f64 = 1e-6;

/// The fast-varying class: the loop `ż = A z + A_d z(t − h(t))`, `lower ≤ h(t) ≤ h̄` (an
/// interval delay when `lower > 0`) of the loop analysis ([`super::Loop`] with one delayed term
/// and nothing else).
pub fn fast_varying_loop(sys: &DelaySystem, lower: f64, h: f64) -> super::Loop {
    let n = sys.n();
    super::Loop {
        A: sys.A.clone(),
        A1: DMatrix::zeros(n, n),
        tau: 0.0,
        delayed: vec![super::Delayed::within(sys.Ad.clone(), lower, h)],
        G: DMatrix::zeros(n, 0),
        L: DMatrix::zeros(0, n),
        uncertain: vec![],
        disturbances: vec![],
    }
}
