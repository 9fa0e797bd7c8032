//! Analysis of a given closed loop: the Lyapunov–Krasovskii certificate of a loop whose gains are
//! fixed (derived in `docs/loop-analysis.md`).
//!
//! The loop is
//! ```text
//! ż(t) = A z(t) + A1 z(t − τ) + Σⱼ Aⱼ z(t − hⱼ(t)) + G ψ + Σᵢ Bᵢ wᵢ(t),
//!        ψᵀψ ≤ zᵀLᵀLz,   0 ≤ hⱼ(t) ≤ h̄ⱼ (any measurable, fast-varying),   ‖wᵢ(t)‖ ≤ w̄ᵢ,
//! ```
//! plus norm-bounded uncertainty `D Δ (E₀ z + Σⱼ Eⱼ z(t − hⱼ))`, `ΔᵀΔ ⪯ I`. `z` is whatever the
//! loop's state is: the plant's `x` with `u = F x(t − h)` (one delay, `A₁ = BF`: the loop-delay
//! margin of any gain, `di`, `dd` or printed), or `x` with the states of a linear velocity
//! estimator (the augmented loop, several delays: the sampling of the estimator's input and of its
//! output). Since `F` is fixed, every term is affine in the functional's matrices and the
//! descriptor multipliers `P2, P3` are free (no scan over `δ` as in synthesis).
//!
//! With a decay rate `α ≥ 0` the functional weighs its integrals by `e^{2α(s−t)}` and the
//! inequality is `V̇ + 2αV − Σᵢ γᵢ‖wᵢ‖² ≤ 0`: with `w = 0` it proves `V(t) ≤ e^{−2αt} V(0)`; with the
//! disturbances it bounds `V ≤ e^{−2αt} V(0) + Σᵢ γᵢ w̄ᵢ²/(2α)`, so the state ends in the ellipsoid
//! `zᵀPz ≤ Σᵢ γᵢ w̄ᵢ²/(2α)` (an ultimate bound; Fridman and Shaked, "On reachable sets for linear
//! systems with delay and bounded peak inputs", Automatica 39, 2003).
//!
//! [`verify`] rebuilds the matrix from the returned matrices (not from the solver's variables),
//! and checks its stated relative margin (as [`crate::certificate::relative_margin`]), the
//! reciprocally convex couplings and the positivity of every weight by eigenvalues.
//!
//! The parts: this file holds the loop ([`Loop`], its delayed, uncertain and disturbance terms)
//! and the spectral check of a certificate; `assembly.rs` builds the matrix `Ψ` of the LMI from
//! the loop and the unknowns (the block layout of `ξ`, the anchors of interval delays);
//! `certify.rs` solves for a certificate ([`certify`], with its change of coordinates and retries),
//! verifies one ([`verify`]) and searches the largest certified delay ([`max_delay`]); `loops.rs`
//! builds the loops of plant (1) under a gain: the sampled state loop ([`sampled_gain_loop`]), the
//! loop through the filtered difference ([`filtered_loop`]) and through an observer
//! ([`observer_loop`]).
#![allow(non_snake_case)]

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::linalg::all_finite;

mod assembly;
mod certify;
pub mod classes;
mod loops;

pub use certify::{certify, certify_order, initial_level, max_delay, max_delay_order, verify, verify_stored, Certificate, Goal, LoopCertificate, Order1Matrices, MAX_ORDER1_DELAYS, RETRY_REGULARIZATION};
pub use loops::{filtered_loop, gain_loop, observer_loop, sampled_class_gain_loop, sampled_gain_loop, Observer, Sampling};

/// The default stated relative margin of an analysis. Lower than a design's
/// ([`crate::synthesis::DEFAULT_RELATIVE_MARGIN`]): a gain analysed here was designed for another
/// functional (a `di` gain for `xᵀPx + ∫xᵀP1x`), and asking its loop certificate for the design
/// margin on every block of `ξ` would refuse loops that hold with room to spare; `1e-3` is still
/// nine orders above the verification's round-off ([`crate::certificate::VERIFY_RTOL`]).
pub const DEFAULT_ANALYSIS_MARGIN: f64 = 1e-3;

/// `Aⱼ z(t − hⱼ(t))` with `h̲ⱼ ≤ hⱼ(t) ≤ h̄ⱼ` (an interval delay when `h̲ⱼ > 0`: a sample held
/// over a period, taken a constant time back).
#[derive(Debug, Clone)]
pub struct Delayed {
    pub A: DMatrix<f64>,
    /// `h̄ⱼ`, seconds.
    pub h: f64,
    /// `h̲ⱼ`, seconds (0: the delay may vanish).
    pub lower: f64,
    /// The sampled class (`docs/loop-analysis.md`, the sawtooth): `T > 0` when the delay is a
    /// sample-and-hold's, `hⱼ(t) = t − tₖ` on `[tₖ + h̲ⱼ, tₖ₊₁ + h̲ⱼ)` with `tₖ₊₁ − tₖ ≤ T`
    /// (so `h̄ⱼ = h̲ⱼ + T`), not any function in the interval; 0: any measurable
    /// `hⱼ(t)` in `[h̲ⱼ, h̄ⱼ]` (the fast-varying class). With a [`Delayed::jitter`] it is the
    /// longest hold, the period and the jitter together.
    pub period: f64,
    /// A sawtooth applied late: the sample taken at `tₖ` (on the grid) is applied from
    /// `tₖ + h̲ⱼ + δₖ` on, `0 ≤ δₖ ≤ jitter < T`, until the next one is (how the rollout applies a
    /// command whose sample was taken late; the samples in order, `sₖ < sₖ₊₁`). Read from
    /// `sₖ = tₖ + δₖ`, the delay is again a sawtooth from `h̲ⱼ`, its hold at most `T + jitter`,
    /// and the sample carries the error `eₖ = z(tₖ) − z(sₖ)`, a block of its own in the LMI,
    /// bounded through the delay's `Rⱼ` by Jensen's inequality on the part of its segment at most
    /// `jitter` long (`docs/loop-analysis.md`, "A command applied late: the late sawtooth").
    /// 0: applied on time.
    pub jitter: f64,
}

impl Delayed {
    /// `0 ≤ hⱼ(t) ≤ h`.
    pub fn upto(A: DMatrix<f64>, h: f64) -> Self {
        Delayed { A, h, lower: 0.0, period: 0.0, jitter: 0.0 }
    }

    /// `lower ≤ hⱼ(t) ≤ h`.
    pub fn within(A: DMatrix<f64>, lower: f64, h: f64) -> Self {
        Delayed { A, h, lower, period: 0.0, jitter: 0.0 }
    }

    /// The sawtooth `hⱼ(t) = t − tₖ` of a sample taken at `tₖ`, applied `lower` after it and
    /// held for at most `period` (`h̄ⱼ = lower + period`).
    pub fn sawtooth(A: DMatrix<f64>, lower: f64, period: f64) -> Self {
        Delayed { A, h: lower + period, lower, period, jitter: 0.0 }
    }

    /// [`Delayed::sawtooth`] applied up to `jitter` late ([`Delayed::jitter`]): the hold at most
    /// `period + jitter` (`h̄ⱼ = lower + period + jitter`).
    pub fn late_sawtooth(A: DMatrix<f64>, lower: f64, period: f64, jitter: f64) -> Self {
        Delayed { A, h: lower + period + jitter, lower, period: period + jitter, jitter }
    }
}

/// `D Δ (E₀ z + Σⱼ Eⱼ z(t − hⱼ))`, `ΔᵀΔ ⪯ I`; `E[0]` acts on `z`, `E[j]` on the `j`-th delayed
/// term (`None`: no term).
#[derive(Debug, Clone)]
pub struct Uncertain {
    pub D: DMatrix<f64>,
    pub E: Vec<Option<DMatrix<f64>>>,
}

/// `B w` with `‖w‖ ≤ bound`.
#[derive(Debug, Clone)]
pub struct Disturbance {
    pub B: DMatrix<f64>,
    pub bound: f64,
}

/// The closed loop of the module doc.
#[derive(Debug, Clone)]
pub struct Loop {
    pub A: DMatrix<f64>,
    pub A1: DMatrix<f64>,
    pub tau: f64,
    pub delayed: Vec<Delayed>,
    pub G: DMatrix<f64>,
    pub L: DMatrix<f64>,
    pub uncertain: Vec<Uncertain>,
    pub disturbances: Vec<Disturbance>,
}

impl Loop {
    /// The side of `z`.
    pub fn n(&self) -> usize {
        self.A.nrows()
    }

    /// Whether a delay is a sawtooth (the sampled class, [`Delayed::period`] `> 0`): such a loop
    /// may be stable where its delays held constant are not, so the spectrum bounds nothing.
    pub fn is_sampled(&self) -> bool {
        self.delayed.iter().any(|d| d.period > 0.0)
    }

    /// Shapes, finiteness and signs, each error naming its field.
    pub fn check(&self) -> Result<()> {
        let n = self.n();
        let dim = |field: &str, M: &DMatrix<f64>, r: Option<usize>, c: Option<usize>| -> Result<()> {
            if r.is_some_and(|r| M.nrows() != r) || c.is_some_and(|c| M.ncols() != c) {
                return Err(Error::Dimension {
                    field: field.into(),
                    expected: format!("{} x {}", r.map_or("k".into(), |r| r.to_string()), c.map_or("k".into(), |c| c.to_string())),
                    got: format!("{} x {}", M.nrows(), M.ncols()),
                });
            }
            if !all_finite(M) {
                return Err(Error::NonFinite { field: field.into() });
            }
            Ok(())
        };
        if n == 0 {
            return Err(Error::invalid("A", "must be a square matrix of side >= 1"));
        }
        dim("A", &self.A, Some(n), Some(n))?;
        dim("A1", &self.A1, Some(n), Some(n))?;
        dim("G", &self.G, Some(n), None)?;
        dim("L", &self.L, None, Some(n))?;
        if !(self.tau.is_finite() && self.tau >= 0.0) {
            return Err(Error::invalid("tau", "must be finite and >= 0"));
        }
        for (j, d) in self.delayed.iter().enumerate() {
            dim(&format!("delayed[{j}].A"), &d.A, Some(n), Some(n))?;
            if !(d.h.is_finite() && d.h >= 0.0) {
                return Err(Error::invalid(format!("delayed[{j}].h"), "must be finite and >= 0"));
            }
            if !(d.lower.is_finite() && d.lower >= 0.0 && d.lower <= d.h) {
                return Err(Error::invalid(format!("delayed[{j}].lower"), "must be finite, >= 0 and <= h"));
            }
            // a sawtooth's rise fits in its interval (to round-off of lower + period)
            if !(d.period.is_finite() && d.period >= 0.0 && d.period <= (d.h - d.lower) + 1e-12 * d.h.max(1.0)) {
                return Err(Error::invalid(format!("delayed[{j}].period"), "must be finite, >= 0 and <= h - lower"));
            }
            // (a late sawtooth's period is its longest hold, T + jitter: the jitter below T)
            if !(d.jitter.is_finite() && d.jitter >= 0.0 && (d.jitter == 0.0 || d.jitter < d.period - d.jitter)) {
                return Err(Error::invalid(format!("delayed[{j}].jitter"), "must be finite, >= 0 and, when > 0, below the sawtooth's period"));
            }
        }
        for (k, u) in self.uncertain.iter().enumerate() {
            dim(&format!("uncertain[{k}].D"), &u.D, Some(n), None)?;
            if u.E.len() != self.delayed.len() + 1 {
                return Err(Error::invalid(format!("uncertain[{k}].E"), format!("needs {} entries (z and each delayed term)", self.delayed.len() + 1)));
            }
            let rows = u.E.iter().flatten().map(|E| E.nrows()).next();
            for (j, E) in u.E.iter().enumerate() {
                if let Some(E) = E {
                    dim(&format!("uncertain[{k}].E[{j}]"), E, rows, Some(n))?;
                }
            }
            if rows.is_none() {
                return Err(Error::invalid(format!("uncertain[{k}].E"), "has no term"));
            }
        }
        for (i, w) in self.disturbances.iter().enumerate() {
            dim(&format!("disturbances[{i}].B"), &w.B, Some(n), None)?;
            if !(w.bound.is_finite() && w.bound >= 0.0) {
                return Err(Error::invalid(format!("disturbances[{i}].bound"), "must be finite and >= 0"));
            }
        }
        crate::limits::require("A", n as f64, "MAX_SYNTH_STATES", crate::limits::MAX_SYNTH_STATES, "states of the loop")?;
        Ok(())
    }
}

/// The spectral abscissa of the loop's linear part with every loop delay constant at its lower
/// end, the middle of its interval and its bound (the plant's at `τ`): a necessary condition that a certificate implies
/// (it covers every constant delay within the bounds), checked independently of the LMI by
/// collocation ([`crate::spectrum::spectrum_multi`]).
pub fn spectral_check(lp: &Loop) -> [f64; 3] {
    [0.0, 0.5, 1.0].map(|f| {
        let mut d: Vec<(DMatrix<f64>, f64)> = vec![(lp.A1.clone(), lp.tau)];
        d.extend(lp.delayed.iter().map(|x| (x.A.clone(), x.lower + f * (x.h - x.lower))));
        crate::spectrum::spectrum_multi(&lp.A, &d, crate::spectrum::DEFAULT_NODES).abscissa
    })
}
