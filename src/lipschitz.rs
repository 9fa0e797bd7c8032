//! Numerical check of a system's Lipschitz matrix against its nonlinearity on a box.
//!
//! The LMIs use the sector form (4), `ψ(x)ᵀψ(x) ≤ xᵀLᵀLx` with `f(x) − f(0) = G ψ(x)`; the paper's
//! Assumption (3) is the incremental form `‖ψ(x) − ψ(x̄)‖ ≤ ‖L (x − x̄)‖`. Both ratios,
//! `‖ψ(x)‖ / ‖L x‖` and `‖ψ(x) − ψ(x̄)‖ / ‖L (x − x̄)‖`, are sampled over the box (a grid of its
//! faces, uniform points, and points shrinking towards 0 to catch discontinuities there), and
//! their suprema reported. `L` is a bound on the box when the sector ratio stays `≤ 1`.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::lmi::{Expr, Model, SolverSettings};

/// A box `|xᵢ| ≤ rᵢ` of state space (`rᵢ = ∞` for a free coordinate).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Region {
    /// Half-widths.
    pub half_widths: Vec<f64>,
}

/// What the check needs of a system: the residual `ψ` that `L` must bound (the system module
/// implements it for [`crate::system::System`]; this module does not depend on it).
pub trait Residual {
    fn nstates(&self) -> usize;
    /// `ψ(x)`, None when the system has no `f` to evaluate.
    fn psi(&self, x: &[f64]) -> Option<DVector<f64>>;
    /// `L`.
    fn lipschitz_matrix(&self) -> &DMatrix<f64>;
}

/// Result of [`check`].
#[derive(Debug, Clone, Serialize)]
pub struct LipschitzCheck {
    /// False when `f` is not known (a system read from a file).
    pub checked: bool,
    /// Sector ratio `≤ 1` at every sample.
    pub holds: bool,
    /// Supremum found of `‖ψ(x)‖ / ‖L x‖`.
    pub sector_ratio: f64,
    /// Where it was found.
    pub sector_worst_x: Vec<f64>,
    /// Supremum found of `‖ψ(x) − ψ(x̄)‖ / ‖L (x − x̄)‖`.
    pub incremental_ratio: f64,
    /// Box half-widths checked (`inf` coordinates were sampled on `[−1, 1]`).
    pub region: Vec<f64>,
    /// Number of samples.
    pub samples: usize,
}

/// Deterministic SplitMix64 stream of uniforms in `[0, 1)`.
pub struct SplitMix(u64);

impl SplitMix {
    /// Seeded stream.
    pub fn new(seed: u64) -> Self {
        SplitMix(seed)
    }

    /// Next uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn ratio(num: f64, den: f64) -> f64 {
    if num == 0.0 {
        0.0
    } else if den == 0.0 {
        f64::INFINITY
    } else {
        num / den
    }
}

/// Check the arguments of [`check`]: one half-width per state, each `>= 0` (`inf` for a free
/// coordinate, not NaN), and `samples` between 1 and [`crate::limits::MAX_LIPSCHITZ_SAMPLES`].
pub fn check_input(sys: &impl Residual, half_widths: &[f64], samples: usize) -> crate::Result<()> {
    use crate::Error;
    let n = sys.nstates();
    if half_widths.len() != n {
        return Err(Error::Dimension { field: "half_widths".into(), expected: format!("length {n}"), got: format!("length {}", half_widths.len()) });
    }
    check_half_widths("half_widths", half_widths)?;
    if samples == 0 {
        return Err(Error::invalid("samples", "must be >= 1"));
    }
    crate::limits::require("samples", samples as f64, "MAX_LIPSCHITZ_SAMPLES", crate::limits::MAX_LIPSCHITZ_SAMPLES, "")
}

/// The range of a finite, nonzero half-width of a box (a Lipschitz check's `half_widths`, a
/// system's `region`): past `1e100` the samples' squares overflow (every ratio read 0 and the
/// bound "held" on a box of 1e200), below `1e-100` the samples (down to `1e-8` of the box)
/// underflow in their squares and the ratio reads 0 again (a box of 1e-320 "held").
pub const HALF_WIDTH_MIN: f64 = 1e-100;
/// See [`HALF_WIDTH_MIN`].
pub const HALF_WIDTH_MAX: f64 = 1e100;

/// The half-widths of a box: each 0 (the coordinate held at 0), `inf` (a free coordinate) or
/// within [`HALF_WIDTH_MIN`]..=[`HALF_WIDTH_MAX`], and one at least not 0; a one-line error naming
/// `field` otherwise.
pub fn check_half_widths(field: &str, half_widths: &[f64]) -> crate::Result<()> {
    use crate::Error;
    for &h in half_widths {
        if !(h >= 0.0) {
            return Err(Error::invalid(field, format!("every half-width must be >= 0 (inf for a free coordinate), got {h}")));
        }
        if h != 0.0 && h.is_finite() && !(HALF_WIDTH_MIN..=HALF_WIDTH_MAX).contains(&h) {
            return Err(Error::invalid(field, format!(
                "{h:e} is outside [{HALF_WIDTH_MIN:e}, {HALF_WIDTH_MAX:e}] (0 holds a coordinate at 0, inf frees it): the samples' squares {} there",
                if h > HALF_WIDTH_MAX { "overflow" } else { "underflow" })));
        }
    }
    if !half_widths.is_empty() && half_widths.iter().all(|&h| h == 0.0) {
        return Err(Error::invalid(field, "every half-width is 0: the box is one point, nothing to check"));
    }
    Ok(())
}

/// Points between two polls for interruption in [`try_check`] (a few hundred microseconds).
const POLL_POINTS: usize = 1024;

/// Sample the sector and incremental ratios of `sys` on `region` (`samples` points); an
/// interrupted check (see [`try_check`]) is reported as not checked.
pub fn check(sys: &impl Residual, region: &Region, samples: usize) -> LipschitzCheck {
    try_check(sys, region, samples).unwrap_or_else(|_| unchecked(region))
}

fn unchecked(region: &Region) -> LipschitzCheck {
    LipschitzCheck {
        checked: false,
        holds: false,
        sector_ratio: f64::NAN,
        sector_worst_x: vec![],
        incremental_ratio: f64::NAN,
        region: region.half_widths.clone(),
        samples: 0,
    }
}

/// [`check`], or [`crate::Error::Interrupted`] when the hook of [`crate::limits::with_hook`] asks
/// to stop: the sampling polls it every [`POLL_POINTS`] points (a million samples take seconds).
pub fn try_check(sys: &impl Residual, region: &Region, samples: usize) -> crate::Result<LipschitzCheck> {
    let poll = |k: usize| if k % POLL_POINTS == 0 { crate::limits::check() } else { Ok(()) };
    let n = sys.nstates();
    let h: Vec<f64> = region
        .half_widths
        .iter()
        .map(|&r| if r.is_finite() { r } else { 1.0 })
        .collect();
    let mut out = unchecked(region);
    if sys.psi(&vec![0.0; n]).is_none() || h.len() != n {
        return Ok(out);
    }
    let mut rng = SplitMix::new(0x5eed);
    let mut points: Vec<Vec<f64>> = Vec::with_capacity(samples);
    // vertices of the box and the midpoints of its faces
    // (3ⁿ of them while that stays small; beyond 12 states only the sampled points)
    let faces = if n <= 12 { 3usize.pow(n as u32) } else { 0 };
    for code in 0..faces {
        poll(code)?;
        let mut c = code;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let d = c % 3;
                c /= 3;
                (d as f64 - 1.0) * h[i]
            })
            .collect();
        if x.iter().any(|&v| v != 0.0) {
            points.push(x);
        }
    }
    // uniform points, then points shrinking towards the origin
    let half = samples.saturating_sub(points.len()) / 2;
    for k in 0..half {
        poll(k)?;
        points.push((0..n).map(|i| (2.0 * rng.uniform() - 1.0) * h[i]).collect());
    }
    while points.len() < samples {
        poll(points.len())?;
        let scale = 10f64.powf(-8.0 * rng.uniform());
        points.push((0..n).map(|i| (2.0 * rng.uniform() - 1.0) * h[i] * scale).collect());
    }
    let mut psi: Vec<DVector<f64>> = Vec::with_capacity(points.len());
    for (k, x) in points.iter().enumerate() {
        poll(k)?;
        if let Some(p) = sys.psi(x) {
            psi.push(p);
        }
    }
    let (mut worst, mut worst_x) = (0.0f64, vec![0.0; n]);
    for (k, (x, p)) in points.iter().zip(&psi).enumerate() {
        poll(k)?;
        let Lx = sys.lipschitz_matrix() * DVector::from_column_slice(x);
        let r = ratio(p.norm(), Lx.norm());
        if r > worst {
            worst = r;
            worst_x = x.clone();
        }
    }
    let mut incr = 0.0f64;
    for k in 1..points.len() {
        poll(k)?;
        let j = (k * 7919) % points.len();
        let dx = DVector::from_column_slice(&points[k]) - DVector::from_column_slice(&points[j]);
        let r = ratio((&psi[k] - &psi[j]).norm(), (sys.lipschitz_matrix() * dx).norm());
        incr = incr.max(r);
    }
    out.checked = true;
    out.holds = worst <= 1.0;
    out.sector_ratio = worst;
    out.sector_worst_x = worst_x;
    out.incremental_ratio = incr;
    out.samples = points.len();
    Ok(out)
}

/// Largest `r ≤ r_max` (to `1e-4` relative) such that the sector bound holds on `region(r)`,
/// by bisection (the boxes are nested, so the supremum grows with `r`); 0 when none was found.
/// A request to stop ([`crate::limits`]) counts as a box that fails (see [`try_largest_region`]).
pub fn largest_region(
    sys: &impl Residual,
    region: impl Fn(f64) -> Region,
    r_max: f64,
    samples: usize,
) -> f64 {
    search_region(sys, region, r_max, |sys, reg| Ok(check(sys, reg, samples).holds)).unwrap_or(0.0)
}

/// [`largest_region`], or [`crate::Error::Interrupted`] when a request to stop ended a sampling (its
/// answer then unknown, not a box that fails).
pub fn try_largest_region(
    sys: &impl Residual,
    region: impl Fn(f64) -> Region,
    r_max: f64,
    samples: usize,
) -> crate::Result<f64> {
    search_region(sys, region, r_max, |sys, reg| Ok(try_check(sys, reg, samples)?.holds))
}

fn search_region<S: Residual>(sys: &S, region: impl Fn(f64) -> Region, r_max: f64, holds: impl Fn(&S, &Region) -> crate::Result<bool>) -> crate::Result<f64> {
    if holds(sys, &region(r_max))? {
        return Ok(r_max);
    }
    let (mut lo, mut hi) = (0.0, r_max);
    while hi - lo > 1e-4 * hi {
        let mid = 0.5 * (lo + hi);
        if holds(sys, &region(mid))? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// The diagonal sector of sampled residuals: `m = (d₁², …, d_k²)` minimising `Σ wᵢ mᵢ` subject
/// to `Σᵢ mᵢ xₛᵢ² ≥ ‖ψₛ‖²` at every sample `s` (`x2` holds the `xₛᵢ²` row by row, `psi2` the
/// `‖ψₛ‖²`) and `mᵢ ≥ floor`: a linear programme, solved by Clarabel (each row scaled by
/// `Σᵢ xₛᵢ²`, which leaves its set alone). None when the solver stops short of a solution (then
/// a caller falls back to the isotropic bound). Samples at the origin carry no constraint.
pub fn diagonal_sector(x2: &DMatrix<f64>, psi2: &[f64], weights: &[f64], floor: f64) -> crate::Result<Option<Vec<f64>>> {
    let (n, k) = x2.shape();
    let bad = |field: &str, why: &str| crate::Error::invalid(field, why);
    if k == 0 || !x2.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(bad("x2", "must be a matrix of finite numbers >= 0 with at least one column"));
    }
    if psi2.len() != n || !psi2.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(bad("psi2", "must be one finite number >= 0 per row of x2"));
    }
    if weights.len() != k || !weights.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(bad("weights", "must be one finite number > 0 per column of x2"));
    }
    if !(floor.is_finite() && floor >= 0.0) {
        return Err(bad("floor", "must be finite and >= 0"));
    }
    let mut md = Model::new();
    let m: Vec<_> = (0..k).map(|i| md.scalar(&format!("m{i}"))).collect();
    for (s, row) in x2.row_iter().enumerate() {
        let scale: f64 = row.iter().sum();
        if scale == 0.0 {
            continue;
        }
        let mut e = Expr::identity(1, -psi2[s] / scale);
        for (i, v) in m.iter().enumerate() {
            e = e + v.expr() * (row[i] / scale);
        }
        md.psd(e);
    }
    let mut obj = Expr::zeros(1, 1);
    for (i, v) in m.iter().enumerate() {
        md.psd(v.expr() - Expr::identity(1, floor));
        obj = obj + v.expr() * weights[i];
    }
    md.minimize(obj);
    let sol = md.solve(SolverSettings::default())?;
    Ok(sol.status.is_solved().then(|| m.iter().map(|v| sol.scalar(v).max(floor)).collect()))
}

/// The matrix sector of sampled residuals: the symmetric `M ⪰ lower` minimising
/// `Σ wᵢ Mᵢᵢ` (`tr(M W)`, `W = diag(w)`) subject to `xₛᵀ M xₛ ≥ ‖ψₛ‖²` at every sample `s`
/// (`x` holds the samples row by row, `psi2` the `‖ψₛ‖²`): a semidefinite programme, solved by
/// Clarabel (each sample's row scaled by `‖xₛ‖²`, which leaves its set alone). `‖ψ‖ ≤ ‖L x‖`
/// with `LᵀL = M` then holds on the samples; the off-diagonal entries let the bound follow a
/// residual that grows with products of coordinates. `lower` (symmetric, positive semidefinite)
/// keeps the bound from vanishing along directions the samples do not see: a fraction of the
/// [`diagonal_sector`] of the same samples, where `floor · I` alone lets the programme put a
/// near-null direction of `M` where the residual is small on every sample but not between them.
/// None when the solver stops short of a solution. Samples at the origin carry no constraint.
pub fn matrix_sector(x: &DMatrix<f64>, psi2: &[f64], weights: &[f64], lower: &DMatrix<f64>) -> crate::Result<Option<DMatrix<f64>>> {
    let (n, k) = x.shape();
    let bad = |field: &str, why: &str| crate::Error::invalid(field, why);
    if k == 0 || !x.iter().all(|v| v.is_finite()) {
        return Err(bad("x", "must be a matrix of finite numbers with at least one column"));
    }
    if psi2.len() != n || !psi2.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(bad("psi2", "must be one finite number >= 0 per row of x"));
    }
    if weights.len() != k || !weights.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(bad("weights", "must be one finite number > 0 per column of x"));
    }
    if lower.shape() != (k, k) || !lower.iter().all(|v| v.is_finite()) || (lower - lower.transpose()).amax() > 1e-12 * lower.amax().max(1.0)
        || crate::linalg::min_eig(lower) < -1e-12 * lower.amax().max(1.0)
    {
        return Err(bad("lower", "must be a finite symmetric positive semidefinite matrix, one row and column per column of x"));
    }
    let mut md = Model::new();
    let M = md.symmetric("M", k);
    let me = M.expr();
    for (s, row) in x.row_iter().enumerate() {
        let scale: f64 = row.iter().map(|v| v * v).sum();
        if scale == 0.0 {
            continue;
        }
        let xt = DMatrix::from_iterator(1, k, row.iter().map(|v| v / scale.sqrt()));
        let e = me.lmul(&xt).rmul(&xt.transpose()) - Expr::identity(1, psi2[s] / scale);
        md.psd(e);
    }
    md.psd(me.clone() - Expr::constant(lower));
    let mut obj = Expr::zeros(1, 1);
    for (i, w) in weights.iter().enumerate() {
        obj = obj + me.entry(i, i) * *w;
    }
    md.minimize(obj);
    let sol = md.solve(SolverSettings::default())?;
    Ok(sol.status.is_solved().then(|| {
        let v = sol.value(&M);
        (&v + v.transpose()) * 0.5
    }))
}
