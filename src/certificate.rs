//! Independent verification of a synthesised certificate, in the original `x` coordinates.
//!
//! Nothing here reads the solver's variables: the inequalities are rebuilt from the gain `F`, the
//! Lyapunov–Krasovskii matrices and the multipliers. With `A0 = A + BF`, `ε = 1/η` the S-procedure
//! multiplier and `μ_A, μ_B` the Young multipliers of the uncertainty:
//!
//! Delay independent (`V = xᵀPx + ∫ xᵀ(s) P1 x(s) ds`), on `ζ = [x, x(t−τ), ψ]`:
//! ```text
//! N = [ PA0 + A0ᵀP + P1 + εLᵀL + U    P A1   P G ]
//!     [ *                             −P1    0   ]  ≺ 0,
//!     [ *                             *      −εI ]
//! U = μ_A P D_A D_Aᵀ P + μ_A⁻¹ E_AᵀE_A + μ_B P D_B D_Bᵀ P + μ_B⁻¹ FᵀE_BᵀE_B F,
//! ```
//! which is `V̇ + ε(xᵀLᵀLx − ψᵀψ) ≤ ζᵀ N ζ` after Young's inequality on `2xᵀP ΔA x` and
//! `2xᵀP ΔB F x`.
//!
//! Delay dependent (descriptor form, see [`crate::synthesis`]), on `ξ = [x, ẋ, x(t−τ), ψ]`: the
//! matrix `Ψ` written there, with `P2 = X⁻¹`, `P3 = δ P2`.
//!
//! Loop delay (`dd-loop`, `u(t) = F x(t − h(t))`, `0 ≤ h(t) ≤ h̄`), on
//! `ξ = [x, ẋ, x(t−τ), x(t−h), x(t−h̄), ψ]`: the matrix `Ψ_h` derived in `docs/dd-loop.md`, with
//! the reciprocally convex coupling `[R_h, S12; S12ᵀ, R_h] ⪰ 0` checked as well.
//!
//! All also need `P ≻ 0`, `P1 ≻ 0` (and `R ≻ 0`), and the linearised closed loop
//! `ẋ = (A + BF + Df(0)) x + A1 x(t − τ)` must have a negative spectral abscissa (for `dd-loop`,
//! `ẋ = (A + Df(0)) x + A1 x(t − τ) + BF x(t − h)` at `h = 0, h̄/2, h̄`).
//!
//! # The stated margin
//! A certificate states a relative margin `δ` and is verified only when its matrix `M` (`N`, `Ψ`
//! or `Ψ_h`) satisfies `M ⪯ −δ D` with `D = diag(P, …, P, εI)`: one `P` per state-sized block,
//! `ε I` on the `ψ` block. The margin found is `ρ = −λmax(T M Tᵀ)`, `T = diag(L⁻¹, …, L⁻¹,
//! ε^{−1/2} I)`, `P = L Lᵀ`: the largest `δ` with `M ⪯ −δ D`. It does not change when the
//! certificate is scaled (`M` and `D` are both linear in `(P, P1, …, ε)`) or when the state is
//! expressed in other coordinates (both transform by the same congruence), so it means the same on
//! every system, unlike an eigenvalue against `‖M‖`. It is what keeps `V̇ < 0` under a
//! perturbation `ΔM` of the bound with `ΔM ⪯ ρ D`, and it gives `V̇ ≤ −ρ xᵀPx`. Since the
//! `x(t−τ)` block of `D` is `P`, it also gives `P1 ⪰ ρ P` for `di` (the delayed-state weight is
//! not singular relative to `P`).
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use serde::Serialize;

use crate::linalg::{max_eig, min_eig, norm2};
use crate::spectrum::{spectral_abscissa, spectrum_multi, DEFAULT_NODES};
use crate::system::System;

/// Relative tolerance of the verification: eigenvalues must clear zero by this fraction of the
/// matrix's norm. The matrices are rebuilt in floating point from `F, P, P1` (one inversion of a
/// normalised `Q`) and their eigenvalues computed by a backward-stable method, with an error of
/// order `k ε ‖N‖ ≈ 1e-14 ‖N‖` for these sizes `k ≤ 40`; `1e-12` leaves a factor 100 for that
/// round-off. The solver's own tolerance does not enter: the certificate is checked as given.
pub const VERIFY_RTOL: f64 = 1e-12;

/// The loop-delay terms of a `dd-loop` certificate.
#[derive(Debug, Clone)]
pub struct LoopTerms {
    /// The bound `h̄` on the loop delay, seconds.
    pub h: f64,
    /// `S_h` of `∫_{t−h̄}^{t} xᵀ S_h x`.
    pub S: DMatrix<f64>,
    /// `R_h` of the double integral over `[−h̄, 0]`.
    pub R: DMatrix<f64>,
    /// The reciprocally convex coupling `S12`.
    pub S12: DMatrix<f64>,
    /// The sampled class's terms (`None`: fast-varying, every `h(t) ∈ [0, h̄]`); `S`, `R`, `S12`
    /// are then those of the interval `[η, η + T]`.
    pub sampled: Option<SampledTerms>,
}

/// The terms of a sampled `dd-loop` certificate (`docs/dd-loop.md`, "The sampled class").
#[derive(Debug, Clone)]
pub struct SampledTerms {
    /// The sampling it is for.
    pub sampling: crate::synthesis::Sampling,
    /// `(S₀, R₀)` of the constant segment `[t − η, t]` (`None` when `η = 0`).
    pub S0: Option<(DMatrix<f64>, DMatrix<f64>)>,
    /// `W` of the sawtooth term (Wirtinger's inequality).
    pub W: DMatrix<f64>,
    /// `Z` of the jitter's term (`None` without jitter).
    pub Z: Option<DMatrix<f64>>,
}

/// The certificate's matrices in `x` coordinates.
#[derive(Debug, Clone)]
pub struct Certificate {
    /// Gain `F`.
    pub F: DMatrix<f64>,
    /// `P`.
    pub P: DMatrix<f64>,
    /// `P1` (delay-independent) or `S` (delay-dependent).
    pub P1: DMatrix<f64>,
    /// `R` of the double integral (delay-dependent only).
    pub R: Option<DMatrix<f64>>,
    /// Descriptor multiplier `P2` (delay-dependent only); `P3 = δ P2`.
    pub P2: Option<DMatrix<f64>>,
    /// `δ` of `P3 = δ P2`.
    pub delta: f64,
    /// S-procedure multiplier `ε`.
    pub epsilon: f64,
    /// Young multiplier of `ΔA` (0 when absent).
    pub mu_a: f64,
    /// Young multiplier of `ΔB` (0 when absent).
    pub mu_b: f64,
    /// Loop-delay terms (`dd-loop` only).
    pub loop_terms: Option<LoopTerms>,
    /// The stated relative margin `δ` (module doc) the verification requires.
    pub margin: f64,
}

/// What the verification found.
#[derive(Debug, Clone, Serialize)]
pub struct Verification {
    /// Largest eigenvalue of the rebuilt LMI.
    pub lmi_max_eig: f64,
    /// Smallest eigenvalue of `P`.
    pub P_min_eig: f64,
    /// Smallest eigenvalue of `P1` (`S` for `dd`).
    pub P1_min_eig: f64,
    /// Smallest eigenvalue of `R` (`dd` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub R_min_eig: Option<f64>,
    /// Smallest eigenvalue of `[R_h, S12; S12ᵀ, R_h]` (`dd-loop` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coupling_min_eig: Option<f64>,
    /// The stated relative margin `δ`: `M ⪯ −δ diag(P, …, P, εI)` is required.
    pub margin: f64,
    /// The relative margin found, `ρ = −λmax(T M Tᵀ)` (module doc); `NaN` when `P` or `ε` is
    /// not positive.
    pub achieved_margin: f64,
    /// Spectral abscissa of the linearised closed loop (for `dd-loop` the largest over
    /// `h = 0, h̄/2, h̄`).
    pub spectral_abscissa: f64,
    /// All of the above hold.
    pub verified: bool,
    /// What failed, empty when verified.
    pub failures: Vec<String>,
}

fn young(sys: &System, c: &Certificate, left: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    // left-factor terms μ left D Dᵀ leftᵀ and the E-side terms μ⁻¹ Eᵀ E (E_B F for ΔB)
    let u = &sys.uncertainty;
    let n = sys.nstates();
    let mut DD = DMatrix::zeros(left.nrows(), left.nrows());
    let mut EE = DMatrix::zeros(n, n);
    if u.has_a() {
        let LD = left * &u.DA;
        DD += &LD * LD.transpose() * c.mu_a;
        EE += u.EA.transpose() * &u.EA / c.mu_a;
    }
    if u.has_b() {
        let LD = left * &u.DB;
        let EF = &u.EB * &c.F;
        DD += &LD * LD.transpose() * c.mu_b;
        EE += EF.transpose() * EF / c.mu_b;
    }
    (DD, EE)
}

/// The delay-independent matrix `N` of the module doc.
pub fn di_matrix(sys: &System, c: &Certificate) -> DMatrix<f64> {
    let n = sys.nstates();
    let q = sys.G.ncols();
    let A0 = &sys.A + &sys.B * &c.F;
    let P = &c.P;
    let (DD, EE) = young(sys, c, P);
    let N11 = P * &A0 + A0.transpose() * P + &c.P1 + sys.L.transpose() * &sys.L * c.epsilon + DD + EE;
    let mut N = DMatrix::zeros(2 * n + q, 2 * n + q);
    N.view_mut((0, 0), (n, n)).copy_from(&N11);
    let PA1 = P * &sys.A1;
    let PG = P * &sys.G;
    N.view_mut((0, n), (n, n)).copy_from(&PA1);
    N.view_mut((n, 0), (n, n)).copy_from(&PA1.transpose());
    N.view_mut((0, 2 * n), (n, q)).copy_from(&PG);
    N.view_mut((2 * n, 0), (q, n)).copy_from(&PG.transpose());
    N.view_mut((n, n), (n, n)).copy_from(&(-&c.P1));
    N.view_mut((2 * n, 2 * n), (q, q))
        .copy_from(&(DMatrix::identity(q, q) * -c.epsilon));
    N
}

/// The delay-dependent matrix `Ψ` (descriptor form) of [`crate::synthesis`].
pub fn dd_matrix(sys: &System, c: &Certificate) -> Option<DMatrix<f64>> {
    let n = sys.nstates();
    let q = sys.G.ncols();
    let P2 = c.P2.as_ref()?;
    let R = c.R.as_ref()?;
    let P3 = P2 * c.delta;
    let S = &c.P1;
    let A0 = &sys.A + &sys.B * &c.F;
    let tau = sys.tau;
    // Young terms: left factor [P2ᵀ; P3ᵀ] stacked over the x and ẋ rows
    let mut left = DMatrix::zeros(2 * n, n);
    left.view_mut((0, 0), (n, n)).copy_from(&P2.transpose());
    left.view_mut((n, 0), (n, n)).copy_from(&P3.transpose());
    let (DD, EE) = young(sys, c, &left);
    let mut Psi = DMatrix::zeros(3 * n + q, 3 * n + q);
    let mut put = |i: usize, j: usize, M: DMatrix<f64>| {
        let (r, cc) = (M.nrows(), M.ncols());
        let (ri, cj) = (i * n, j * n);
        Psi.view_mut((ri, cj), (r, cc)).copy_from(&M);
        if i != j {
            Psi.view_mut((cj, ri), (cc, r)).copy_from(&M.transpose());
        }
    };
    let P2t = P2.transpose();
    let P3t = P3.transpose();
    put(0, 0, &P2t * &A0 + A0.transpose() * P2 + S - R + sys.L.transpose() * &sys.L * c.epsilon + EE);
    put(0, 1, &c.P - &P2t + A0.transpose() * &P3);
    put(0, 2, &P2t * &sys.A1 + R);
    put(0, 3, &P2t * &sys.G);
    put(1, 1, -(&P3 + &P3t) + R * (tau * tau));
    put(1, 2, &P3t * &sys.A1);
    put(1, 3, &P3t * &sys.G);
    put(2, 2, -(S + R));
    put(3, 3, DMatrix::identity(q, q) * -c.epsilon);
    let mut top = Psi.view_mut((0, 0), (2 * n, 2 * n));
    top += DD;
    Some(Psi)
}

/// The loop-delay matrix `Ψ_h` of `docs/dd-loop.md` on `ξ = [x, ẋ, x_τ, x_h, x_h̄, ψ]`.
pub fn dd_loop_matrix(sys: &System, c: &Certificate) -> Option<DMatrix<f64>> {
    let n = sys.nstates();
    let q = sys.G.ncols();
    let P2 = c.P2.as_ref()?;
    let R = c.R.as_ref()?;
    let lt = c.loop_terms.as_ref()?;
    let P3 = P2 * c.delta;
    let S = &c.P1;
    let A = &sys.A;
    let BF = &sys.B * &c.F;
    let (tau, h) = (sys.tau, lt.h);
    let (Sh, Rh, S12) = (&lt.S, &lt.R, &lt.S12);
    let mut Psi = DMatrix::zeros(5 * n + q, 5 * n + q);
    let mut put = |i: usize, j: usize, M: DMatrix<f64>| {
        let (r, cc) = (M.nrows(), M.ncols());
        let (ri, cj) = (i * n, j * n);
        let mut blk = Psi.view_mut((ri, cj), (r, cc));
        blk += &M;
        if i != j {
            let mut blk = Psi.view_mut((cj, ri), (cc, r));
            blk += M.transpose();
        }
    };
    let P2t = P2.transpose();
    let P3t = P3.transpose();
    put(0, 0, &P2t * A + A.transpose() * P2 + S - R + Sh - Rh + sys.L.transpose() * &sys.L * c.epsilon);
    put(0, 1, &c.P - &P2t + A.transpose() * &P3);
    put(0, 2, &P2t * &sys.A1 + R);
    put(0, 3, &P2t * &BF + Rh - S12);
    put(0, 4, S12.clone());
    put(0, 5, &P2t * &sys.G);
    put(1, 1, -(&P3 + &P3t) + R * (tau * tau) + Rh * (h * h));
    put(1, 2, &P3t * &sys.A1);
    put(1, 3, &P3t * &BF);
    put(1, 5, &P3t * &sys.G);
    put(2, 2, -(S + R));
    put(3, 3, -(Rh * 2.0) + S12 + S12.transpose());
    put(3, 4, Rh - S12);
    put(4, 4, -(Sh + Rh));
    put(5, 5, DMatrix::identity(q, q) * -c.epsilon);
    // Young: E_B F on x(t − h)
    loop_young(&mut Psi, sys, c, &P2t, &P3t, &[3]);
    Some(Psi)
}

/// The Young terms of a loop matrix on blocks of side `n`: the left factor `[P2ᵀ; P3ᵀ]` on the
/// `x` and `ẋ` rows (`μ l D Dᵀ lᵀ` for `ΔA` and `ΔB`), `μ_A⁻¹ E_AᵀE_A` on `x`, and
/// `μ_B⁻¹ (E_B F)ᵀ(E_B F)` on the sum of the blocks `inputs` (what the uncertain input acts on).
fn loop_young(Psi: &mut DMatrix<f64>, sys: &System, c: &Certificate, P2t: &DMatrix<f64>, P3t: &DMatrix<f64>, inputs: &[usize]) {
    let n = sys.nstates();
    let u = &sys.uncertainty;
    let mut left = DMatrix::zeros(2 * n, n);
    left.view_mut((0, 0), (n, n)).copy_from(P2t);
    left.view_mut((n, 0), (n, n)).copy_from(P3t);
    if u.has_a() {
        let LD = &left * &u.DA;
        let mut top = Psi.view_mut((0, 0), (2 * n, 2 * n));
        top += &LD * LD.transpose() * c.mu_a;
        let mut x = Psi.view_mut((0, 0), (n, n));
        x += u.EA.transpose() * &u.EA / c.mu_a;
    }
    if u.has_b() {
        let LD = &left * &u.DB;
        let mut top = Psi.view_mut((0, 0), (2 * n, 2 * n));
        top += &LD * LD.transpose() * c.mu_b;
        let EF = &u.EB * &c.F;
        let FF = EF.transpose() * EF / c.mu_b;
        for &a in inputs {
            for &b in inputs {
                let mut blk = Psi.view_mut((a * n, b * n), (n, n));
                blk += &FF;
            }
        }
    }
}

/// The sampled loop's matrix `Ψ_s` of `docs/dd-loop.md` on
/// `ξ = [x, ẋ, x_τ, (x_η), x_k, x_b, (e), ψ]` (`x_η` absent when `η = 0`, `e` without jitter).
pub fn sampled_loop_matrix(sys: &System, c: &Certificate) -> Option<DMatrix<f64>> {
    let n = sys.nstates();
    let q = sys.G.ncols();
    let P2 = c.P2.as_ref()?;
    let R = c.R.as_ref()?;
    let lt = c.loop_terms.as_ref()?;
    let st = lt.sampled.as_ref()?;
    let (T, j) = (st.sampling.period, st.sampling.jitter);
    let lat = st.sampling.latency(lt.h).max(0.0);
    if st.S0.is_some() != (lat > 0.0) || st.Z.is_some() != (j > 0.0) {
        return None;
    }
    let P3 = P2 * c.delta;
    let S = &c.P1;
    let A = &sys.A;
    let BF = &sys.B * &c.F;
    let tau = sys.tau;
    let (S1, R1, S12, W) = (&lt.S, &lt.R, &lt.S12, &st.W);
    let ie = if st.S0.is_some() { 3 } else { 0 };
    let ik = if st.S0.is_some() { 4 } else { 3 };
    let ib = ik + 1;
    let ij = st.Z.as_ref().map(|_| ib + 1);
    let nb = ij.map_or(ib + 1, |i| i + 1);
    let size = nb * n + q;
    let mut Psi = DMatrix::zeros(size, size);
    let mut put = |i: usize, k: usize, M: &DMatrix<f64>| {
        let (r, cc) = (M.nrows(), M.ncols());
        let mut blk = Psi.view_mut((i * n, k * n), (r, cc));
        blk += M;
        if i != k {
            let mut blk = Psi.view_mut((k * n, i * n), (cc, r));
            blk += M.transpose();
        }
    };
    let P2t = P2.transpose();
    let P3t = P3.transpose();
    let w = std::f64::consts::PI * std::f64::consts::PI / 4.0;
    put(0, 0, &(&P2t * A + A.transpose() * P2 + S - R + sys.L.transpose() * &sys.L * c.epsilon));
    put(0, 1, &(&c.P - &P2t + A.transpose() * &P3));
    put(0, 2, &(&P2t * &sys.A1 + R));
    let mut b11 = -(&P3 + &P3t) + R * (tau * tau) + R1 * (T * T) + W * (T * T);
    put(1, 2, &(&P3t * &sys.A1));
    put(2, 2, &(-(S + R)));
    if let Some((S0, R0)) = &st.S0 {
        put(0, 0, &(S0 - R0));
        put(0, ie, R0);
        put(ie, ie, &(-(S0 + R0)));
        b11 += R0 * (lat * lat);
    }
    put(ie, ie, &(S1 - R1 - W * w));
    put(ie, ik, &(R1 - S12 + W * w));
    put(ie, ib, S12);
    put(ik, ik, &(-(R1 * 2.0) + S12 + S12.transpose() - W * w));
    put(ik, ib, &(R1 - S12));
    put(ib, ib, &(-(S1 + R1)));
    let mut inputs = vec![ik];
    put(0, ik, &(&P2t * &BF));
    put(1, ik, &(&P3t * &BF));
    if let (Some(ij), Some(Z)) = (ij, &st.Z) {
        put(0, ij, &(&P2t * &BF));
        put(1, ij, &(&P3t * &BF));
        put(ij, ij, &(-Z));
        b11 += Z * (j * (T + j));
        inputs.push(ij);
    }
    put(1, 1, &b11);
    // ψ
    let PG2 = &P2t * &sys.G;
    let PG3 = &P3t * &sys.G;
    Psi.view_mut((0, nb * n), (n, q)).copy_from(&PG2);
    Psi.view_mut((nb * n, 0), (q, n)).copy_from(&PG2.transpose());
    Psi.view_mut((n, nb * n), (n, q)).copy_from(&PG3);
    Psi.view_mut((nb * n, n), (q, n)).copy_from(&PG3.transpose());
    Psi.view_mut((nb * n, nb * n), (q, q)).copy_from(&(DMatrix::identity(q, q) * -c.epsilon));
    // Young: E_B F on x_k + e
    loop_young(&mut Psi, sys, c, &P2t, &P3t, &inputs);
    Some(Psi)
}

/// The relative margin `ρ = −λmax(T M Tᵀ)` of the module doc: `M` on state-sized blocks (as
/// many as fit) followed by the `ψ` block of side `q`; `NaN` when `P` is not positive definite or
/// `ε ≤ 0`.
pub fn relative_margin(M: &DMatrix<f64>, P: &DMatrix<f64>, epsilon: f64, q: usize) -> f64 {
    let n = P.nrows();
    let size = M.nrows();
    if n == 0 || size < q || (size - q) % n != 0 || !(epsilon > 0.0 && epsilon.is_finite()) {
        return f64::NAN;
    }
    let Some(ch) = P.clone().cholesky() else { return f64::NAN };
    let Some(Linv) = ch.l().try_inverse() else { return f64::NAN };
    let k = (size - q) / n;
    let mut T = DMatrix::zeros(size, size);
    for b in 0..k {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Linv);
    }
    for i in k * n..size {
        T[(i, i)] = 1.0 / epsilon.sqrt();
    }
    let S = &T * M * T.transpose();
    -max_eig(&((&S + S.transpose()) * 0.5))
}

/// Spectral abscissa of the linearised closed loop `ẋ = (A + BF + Df(0)) x + A1 x(t − τ)`.
pub fn closed_loop_abscissa(sys: &System, F: &DMatrix<f64>) -> f64 {
    let A0 = &sys.A + &sys.B * F + sys.nonlinearity.jacobian_at_zero(sys.nstates());
    spectral_abscissa(&A0, &sys.A1, sys.tau)
}

/// Spectral abscissa of `ẋ = (A + Df(0)) x + A1 x(t − τ) + BF x(t − h)` (two delays).
pub fn loop_abscissa(sys: &System, F: &DMatrix<f64>, h: f64) -> f64 {
    let A0 = &sys.A + sys.nonlinearity.jacobian_at_zero(sys.nstates());
    let terms = vec![(sys.A1.clone(), sys.tau), (&sys.B * F, h)];
    spectrum_multi(&A0, &terms, DEFAULT_NODES).abscissa
}

/// Verify a certificate; `delay_dependent` selects `Ψ` (or `Ψ_h` when the certificate has loop
/// terms) over `N`.
pub fn verify(sys: &System, c: &Certificate, delay_dependent: bool) -> Verification {
    let M = match (delay_dependent, &c.loop_terms) {
        (false, _) => Some(di_matrix(sys, c)),
        (true, None) => dd_matrix(sys, c),
        (true, Some(lt)) if lt.sampled.is_some() => sampled_loop_matrix(sys, c),
        (true, Some(_)) => dd_loop_matrix(sys, c),
    };
    let mut failures = Vec::new();
    let lmi_max_eig = M.as_ref().map_or(f64::NAN, max_eig);
    let scale = |X: &DMatrix<f64>| VERIFY_RTOL * norm2(X).max(1.0);
    match &M {
        Some(M) if lmi_max_eig < -scale(M) => {}
        Some(M) => failures.push(format!(
            "LMI not negative definite in x coordinates: largest eigenvalue {lmi_max_eig:.3e} (needs < {:.3e})",
            -scale(M)
        )),
        None => failures.push("certificate lacks the delay-dependent matrices".into()),
    }
    let achieved_margin = M.as_ref().map_or(f64::NAN, |M| relative_margin(M, &c.P, c.epsilon, sys.G.ncols()));
    if !(c.margin.is_finite() && c.margin >= 0.0) {
        failures.push(format!("stated margin {} is not a finite number >= 0", c.margin));
    } else if !(achieved_margin >= c.margin) {
        failures.push(format!(
            "margin not met: LMI <= -rho diag(P, ..., eps I) holds with rho = {achieved_margin:.3e} < the stated {:.3e}",
            c.margin
        ));
    }
    let P_min_eig = min_eig(&c.P);
    if !(P_min_eig > scale(&c.P)) {
        failures.push(format!("P not positive definite: smallest eigenvalue {P_min_eig:.3e}"));
    }
    let P1_min_eig = min_eig(&c.P1);
    if !(P1_min_eig > scale(&c.P1)) {
        failures.push(format!("P1 not positive definite: smallest eigenvalue {P1_min_eig:.3e}"));
    }
    let R_min_eig = c.R.as_ref().map(min_eig);
    if let (Some(r), Some(R)) = (R_min_eig, &c.R) {
        if !(r > scale(R)) {
            failures.push(format!("R not positive definite: smallest eigenvalue {r:.3e}"));
        }
    }
    let mut coupling_min_eig = None;
    if let (true, Some(lt)) = (delay_dependent, &c.loop_terms) {
        let n = sys.nstates();
        for (name, X) in [("S_h", &lt.S), ("R_h", &lt.R)] {
            let e = min_eig(X);
            if !(e > scale(X)) {
                failures.push(format!("{name} not positive definite: smallest eigenvalue {e:.3e}"));
            }
        }
        let mut K = DMatrix::zeros(2 * n, 2 * n);
        K.view_mut((0, 0), (n, n)).copy_from(&lt.R);
        K.view_mut((n, n), (n, n)).copy_from(&lt.R);
        K.view_mut((0, n), (n, n)).copy_from(&lt.S12);
        K.view_mut((n, 0), (n, n)).copy_from(&lt.S12.transpose());
        let e = min_eig(&K);
        if !(e >= -scale(&K)) {
            failures.push(format!("[R_h, S12; S12^T, R_h] not positive semidefinite: smallest eigenvalue {e:.3e}"));
        }
        coupling_min_eig = Some(e);
        if let Some(st) = &lt.sampled {
            if let Some((S0, R0)) = &st.S0 {
                for (name, X) in [("S_0", S0), ("R_0", R0)] {
                    let e = min_eig(X);
                    if !(e > scale(X)) {
                        failures.push(format!("{name} not positive definite: smallest eigenvalue {e:.3e}"));
                    }
                }
            }
            for (name, X) in [("W", Some(&st.W)), ("Z", st.Z.as_ref())] {
                if let Some(X) = X {
                    let e = min_eig(X);
                    if !(e >= -scale(X)) {
                        failures.push(format!("{name} not positive semidefinite: smallest eigenvalue {e:.3e}"));
                    }
                }
            }
            if let Err(e) = st.sampling.check(lt.h) {
                failures.push(format!("the sampling does not fit the loop-delay bound: {e}"));
            }
        }
    }
    let spectral_abscissa = match (delay_dependent, &c.loop_terms) {
        (true, Some(lt)) => {
            // the delays the certificate covers: [0, h̄], or [η − j, h̄] in the sampled class
            let lo = lt.sampled.as_ref().map_or(0.0, |st| (st.sampling.latency(lt.h) - st.sampling.jitter).max(0.0));
            [lo, 0.5 * (lo + lt.h), lt.h]
            .iter()
            .map(|&h| loop_abscissa(sys, &c.F, h))
            .fold(f64::NEG_INFINITY, |a, b| if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) })
        }
        _ => closed_loop_abscissa(sys, &c.F),
    };
    if !(spectral_abscissa < 0.0) {
        failures.push(format!(
            "linearised closed loop not stable: spectral abscissa {spectral_abscissa:.4}"
        ));
    }
    Verification {
        lmi_max_eig,
        P_min_eig,
        P1_min_eig,
        R_min_eig,
        coupling_min_eig,
        margin: c.margin,
        achieved_margin,
        spectral_abscissa,
        verified: failures.is_empty(),
        failures,
    }
}
