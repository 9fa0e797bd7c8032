//! The loops of plant (1) under a gain `F`, as a [`Loop`] to certify: with ideal sensors and
//! the sampling jitter of the measured positions ([`gain_loop`], [`sampled_gain_loop`]), through
//! the filtered difference of [`crate::estimator`] ([`filtered_loop`]) and through a discrete
//! observer, the Kalman filter of the scenarios ([`observer_loop`]).

use nalgebra::DMatrix;

use super::{Delayed, Disturbance, Loop, Uncertain};
use crate::error::{Error, Result};

/// The loop of plant (1) under `u(t) = F x(t − h(t))`, `0 ≤ h(t) ≤ h̄` (the sampled loop with
/// ideal sensors: the sample-and-hold, latency and delays in `h̄`), with the system's uncertainty (`ΔB` acting on the delayed input `F x(t − h)`).
pub fn gain_loop(sys: &crate::system::System, F: &DMatrix<f64>, h: f64, disturbances: Vec<Disturbance>) -> Result<Loop> {
    sampled_gain_loop(sys, F, h, &[], 0.0, disturbances)
}

/// [`gain_loop`] with the sampling jitter as the rollout makes it for ideal rate sensors: the
/// positions (state indices `positions`, each rate the next index) read at `tₖ + δₖ`,
/// `0 ≤ δₖ ≤ j`, to first order `x + δₖ Π_p C_r x` with the rates exact, the samples on the
/// nominal grid (the command applied as late: `h̄` includes the jitter): centred on `j/2` (see [`jitter_terms`]), the law is
/// `B F (I + (j/2) Π_p C_r) x(t − h)` and the norm-bounded `(j/2 · B F Π_p) Δ (C_r x(t − h))`.
pub fn sampled_gain_loop(sys: &crate::system::System, F: &DMatrix<f64>, h: f64, positions: &[usize], jitter: f64, disturbances: Vec<Disturbance>) -> Result<Loop> {
    check_gain(sys, F)?;
    let n = sys.nstates();
    if !(jitter.is_finite() && jitter >= 0.0) {
        return Err(Error::invalid("jitter", "must be finite and >= 0"));
    }
    if jitter > 0.0 {
        crate::estimator::check_positions("positions", positions, n)?;
    }
    let A = sys.A.clone();
    let (Pp, Cr) = if jitter > 0.0 { selections(positions, n) } else { (DMatrix::zeros(n, 0), DMatrix::zeros(0, n)) };
    // what the law reads: x, the positions j/2 late on average
    let Xm = DMatrix::identity(n, n) + &Pp * &Cr * (0.5 * jitter);
    let BF = &sys.B * F * &Xm;
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        uncertain.push(Uncertain { D: u.DA.clone(), E: vec![Some(u.EA.clone()), None] });
    }
    if u.DB.ncols() > 0 {
        uncertain.push(Uncertain { D: u.DB.clone(), E: vec![None, Some(&u.EB * F * &Xm)] });
    }
    if jitter > 0.0 {
        jitter_terms(&mut uncertain, 1, 0, &(&sys.B * F * &Pp), &Cr, 0.5 * jitter, Some((u, &(F * &Pp))));
    }
    let lp = Loop { A, A1: sys.A1.clone(), tau: sys.tau, delayed: vec![Delayed::upto(BF, h)], G: sys.G.clone(), L: sys.L.clone(), uncertain, disturbances };
    lp.check()?;
    Ok(lp)
}

/// [`sampled_gain_loop`] in the sampled class: the sample taken at `tₖ` (the nominal grid,
/// `tₖ₊₁ − tₖ ≤ period`) applied from `tₖ + latency` until the next one, so that the delay is the
/// sawtooth `t − tₖ` from `latency` up by `period` ([`Delayed::sawtooth`]), not any function up
/// to `latency + period`. The certificate is for that latency, a constant. With jitter the
/// positions are read as in [`sampled_gain_loop`] and the command is applied up to `jitter` late
/// as well, as the rollout applies it ([`Delayed::late_sawtooth`]).
pub fn sampled_class_gain_loop(sys: &crate::system::System, F: &DMatrix<f64>, latency: f64, period: f64, positions: &[usize], jitter: f64, disturbances: Vec<Disturbance>) -> Result<Loop> {
    if !(period.is_finite() && period > 0.0) {
        return Err(Error::invalid("period", "must be finite and > 0"));
    }
    if !(latency.is_finite() && latency >= 0.0) {
        return Err(Error::invalid("latency", "must be finite and >= 0"));
    }
    let mut lp = sampled_gain_loop(sys, F, latency + period, positions, jitter, disturbances)?;
    if jitter >= period {
        return Err(Error::invalid("jitter", "must be below the period in the sampled class"));
    }
    let A = lp.delayed[0].A.clone();
    lp.delayed[0] = Delayed::late_sawtooth(A, latency, period, jitter);
    lp.check()?;
    Ok(lp)
}

/// `Π_p` (n × p, the positions into the state) and `C_r` (p × n, the positions' rates, each the
/// next state) of the measured positions.
fn selections(positions: &[usize], n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let p = positions.len();
    let (mut Pp, mut Cr) = (DMatrix::zeros(n, p), DMatrix::zeros(p, n));
    for (j, &i) in positions.iter().enumerate() {
        Pp[(i, j)] = 1.0;
        Cr[(j, i + 1)] = 1.0;
    }
    (Pp, Cr)
}

/// The sampling jitter on one measured term of a loop with `ndelays` delayed terms. Angles read
/// at `tₖ + δₖ`, `0 ≤ δₖ ≤ j` (a sample is taken late, never early: the rollout's `U[0, j]`), are
/// to first order `y + δₖ C_r x` (`C_r` p × nz, the angles' rates), centred:
/// `(C + (j/2) C_r) x + εₖ C_r x`, `|εₖ| ≤ r = j/2`. The loops put the centre into their nominal
/// matrices; this adds the rest: the term `N y(t − h_k)` (delay index `k`, `N` nz × p) carries
/// the norm-bounded `(r N) Δ (C_r z(t − h_k))`, `Δ = εₖ/r`. For the law's term,
/// `law = (uncertainty, K)` with `K` (m × p) the coefficient of `y` in `u`: the uncertain input
/// matrix `B + D_B Δ_B E_B` adds the cross term `D_B Δ_B E_B K εₖ C_r x =
/// (r D_B) Δ' (E_B K C_r z(t − h_k))`, `Δ' = Δ_B εₖ/r` (`‖Δ'‖ ≤ 1`, `εₖ` a scalar). Each
/// uncertainty gets its own multiplier: the certificate treats `Δ`, `Δ'` and `Δ_B` as independent.
fn jitter_terms(uncertain: &mut Vec<Uncertain>, ndelays: usize, k: usize, N: &DMatrix<f64>, Cr: &DMatrix<f64>, r: f64, law: Option<(&crate::system::Uncertainty, &DMatrix<f64>)>) {
    let nz = N.nrows();
    let wide = |M: DMatrix<f64>| {
        let mut Z = DMatrix::zeros(M.nrows(), nz);
        Z.view_mut((0, 0), M.shape()).copy_from(&M);
        Z
    };
    let at = |E: DMatrix<f64>| {
        let mut Es = vec![None; ndelays + 1];
        Es[k + 1] = Some(E);
        Es
    };
    let Crz = wide(Cr.clone());
    uncertain.push(Uncertain { D: N * r, E: at(Crz.clone()) });
    if let Some((u, K)) = law {
        if u.DB.ncols() > 0 {
            let mut D = DMatrix::zeros(nz, u.DB.ncols());
            D.view_mut((0, 0), u.DB.shape()).copy_from(&(&u.DB * r));
            uncertain.push(Uncertain { D, E: at(&u.EB * K * &Crz) });
        }
    }
}

fn check_gain(sys: &crate::system::System, F: &DMatrix<f64>) -> Result<()> {
    crate::linalg::check_matrix("F", F, sys.ninputs(), sys.nstates())
}

/// Timing of a sampled loop: the delay bounds its signals see (seconds).
#[derive(Debug, Clone, Copy)]
pub struct Sampling {
    /// Control period `T`.
    pub period: f64,
    /// Bound on the sampling jitter.
    pub jitter: f64,
    /// Measurement delay `d_m`.
    pub measurement: f64,
    /// Latency plus actuation delay `ℓ + d_a` (from the sample to the output's first instant).
    pub output: f64,
    /// The actuation delay `d_a` alone (a part of `output`): how late the input the loop sent
    /// reaches an observer that is fed it (the Kalman filter's `uₖ₋₁` is the input sent at the
    /// previous step, the law's output `d_a` before). Ignored by the loops without such an input.
    pub actuation: f64,
    /// How much longer the actuation delay may be: any value in `[actuation, actuation + spread]`
    /// (a delay not known exactly, or the extra delay of a margin search, which must cover every
    /// value below the one it tries). The law's output bound grows by it, and the interval of the
    /// input fed to an observer widens by it.
    pub spread: f64,
    /// The sampled class: every held signal's delay is the sawtooth of its sample
    /// ([`Delayed::sawtooth`]), from its constant part (the output delay, the measurement delay,
    /// …) up by `period`, instead of any function in its interval. A certificate of this class
    /// is for the delays as given (`spread` must be 0: a longer delay is another loop).
    pub sampled: bool,
}

/// The loop of plant (1) with positions `y = C_p x` measured (state indices `positions`, each
/// rate the next index) and the rates by the filtered difference of [`crate::estimator`], cut-off
/// `ω` (rad/s), augmented with the filter's state (`z = [x; ξ]`, derived in
/// `docs/loop-analysis.md`): the discrete filter is exactly the zero-order-hold equivalent of
/// `ξ̇ = −ω ξ + ω y`, `v = κ (y − ξ)`, `κ = (1 − e^{−ωT})/T`, so
/// ```text
/// ẋ = A x + A1 x_τ + B K_y C_p x(t − h₁) − B K_ξ ξ(t − h₂) + G ψ,    ξ̇ = −ω ξ + ω C_p x(t − h₃),
/// K_y = F Π_p + κ F Π_v,  K_ξ = κ F Π_v,
/// h₁ ≤ d_m + ℓ + d_a + s + T + j,   h₂ ≤ ℓ + d_a + s + T + j,   h₃ ≤ d_m + T,
/// ```
/// (samples on the nominal grid; the jitter as in [`observer_loop`], `C_p + (j/2) C_r` in place
/// of `C_p` and a norm-bounded error `εₖ C_r x`, `|εₖ| ≤ j/2`, of each measured angle, and its
/// cross term with `ΔB`; `s` the sampling's `spread`)
/// with `h₁ = h₂ + d_m` (one sample feeds both terms of the law): without a measurement delay
/// they are one delay on `z`, which the certificate then need not treat as independent.
pub fn filtered_loop(sys: &crate::system::System, F: &DMatrix<f64>, positions: &[usize], omega: f64, s: Sampling, disturbances: Vec<Disturbance>) -> Result<Loop> {
    let n = sys.nstates();
    check_gain(sys, F)?;
    crate::estimator::check_positions("positions", positions, n)?;
    if !(omega.is_finite() && omega > 0.0) {
        return Err(Error::invalid("omega", "must be finite and > 0"));
    }
    check_sampling(&s)?;
    let p = positions.len();
    let nz = n + p;
    let (Pp, Cr) = selections(positions, n);
    let Cp = Pp.transpose();
    let Pv = Cr.transpose();
    let kappa = (1.0 - (-omega * s.period).exp()) / s.period;
    let Ky = F * &Pp + F * &Pv * kappa;
    let Kx = F * &Pv * kappa;
    let top = |M: &DMatrix<f64>, rows: usize, cols: usize, r0: usize, c0: usize| {
        let mut Z = DMatrix::zeros(rows, cols);
        Z.view_mut((r0, c0), M.shape()).copy_from(M);
        Z
    };
    let mut A = top(&sys.A, nz, nz, 0, 0);
    for j in 0..p {
        A[(n + j, n + j)] = -omega;
    }
    let A1 = top(&sys.A1, nz, nz, 0, 0);
    // the samples on the nominal grid; the jitter is the rollout's first-order angle error: the
    // angles read j/2 late on average (Cm), the rest an uncertainty below
    let full = s.period;
    let Cm = &Cp + &Cr * (0.5 * s.jitter);
    let out_x = top(&(&sys.B * &Ky * &Cm), nz, nz, 0, 0);
    let out_xi = top(&(-(&sys.B * &Kx)), nz, nz, 0, n);
    // each held signal: any delay up to its bound, or in the sampled class the sawtooth from its
    // constant part
    let held = |A: DMatrix<f64>, constant: f64| if s.sampled { Delayed::sawtooth(A, constant, full) } else { Delayed::upto(A, constant + full) };
    // the law's output, applied up to the jitter late as the rollout applies it (the filter's
    // input stays on the grid): in the sampled class the late sawtooth, in the fast-varying class
    // a bound longer by the jitter
    let applied = |A: DMatrix<f64>, constant: f64| if s.sampled { Delayed::late_sawtooth(A, constant, full, s.jitter) } else { held(A, constant + s.jitter) };
    let input = held(top(&(&Cm * omega), nz, nz, n, 0), s.measurement);
    // the law's two terms come from one sample: one delay on z when the measurement is not
    // delayed, the x-part delayed by d_m more otherwise
    let shared = s.measurement == 0.0;
    let output = s.output + s.spread;
    let delayed = if shared {
        vec![applied(&out_x + &out_xi, output), input]
    } else {
        vec![applied(out_x, s.measurement + output), applied(out_xi, output), input]
    };
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        uncertain.push(Uncertain { D: top(&u.DA, nz, u.DA.ncols(), 0, 0), E: std::iter::once(Some(top(&u.EA, u.EA.nrows(), nz, 0, 0))).chain(std::iter::repeat(None).take(if shared { 2 } else { 3 })).collect() });
    }
    if u.DB.ncols() > 0 {
        let l = u.EB.nrows();
        uncertain.push(Uncertain {
            D: top(&u.DB, nz, u.DB.ncols(), 0, 0),
            E: if shared {
                vec![None, Some(top(&(&u.EB * &Ky * &Cm), l, nz, 0, 0) + top(&(-(&u.EB * &Kx)), l, nz, 0, n)), None]
            } else {
                vec![None, Some(top(&(&u.EB * &Ky * &Cm), l, nz, 0, 0)), Some(top(&(-(&u.EB * &Kx)), l, nz, 0, n)), None]
            },
        });
    }
    if s.jitter > 0.0 {
        // each angle read as at tₖ + δₖ: the law's y term (index 0, with its ΔB cross term) and
        // the filter's input (the last delay)
        let k_in = delayed.len() - 1;
        jitter_terms(&mut uncertain, delayed.len(), 0, &top(&(&sys.B * &Ky), nz, p, 0, 0), &Cr, 0.5 * s.jitter, Some((u, &Ky)));
        jitter_terms(&mut uncertain, delayed.len(), k_in, &top(&(DMatrix::identity(p, p) * omega), nz, p, n, 0), &Cr, 0.5 * s.jitter, None);
    }
    let disturbances = disturbances.into_iter().map(|w| Disturbance { B: top(&w.B, nz, w.B.ncols(), 0, 0), bound: w.bound }).collect();
    let lp = Loop { A, A1, tau: sys.tau, delayed, G: top(&sys.G, nz, sys.G.ncols(), 0, 0), L: top(&sys.L, sys.L.nrows(), nz, 0, 0), uncertain, disturbances };
    lp.check()?;
    Ok(lp)
}

/// A discrete observer in the current-estimator form of [`crate::estimator`]:
/// `x̂ₖ = (I − KC)(Φ x̂ₖ₋₁ + Γ uₖ₋₁ + Γ_d x̂ₖ₋₁₋d) + K yₖ`, `yₖ = C x(tₖ − d_m)`.
#[derive(Debug, Clone)]
pub struct Observer {
    pub Phi: DMatrix<f64>,
    pub Gamma: DMatrix<f64>,
    pub Gd: DMatrix<f64>,
    pub C: DMatrix<f64>,
    pub K: DMatrix<f64>,
    /// `d`, control periods.
    pub delay: usize,
}

/// The loop of plant (1) through the observer `ob` (the Kalman filter of the scenarios), the law
/// `uₖ = F x̂ₖ` held from `tₖ + ℓ + d_a` on, augmented with the observer's state (`z = [x; ξ]`,
/// derived in `docs/loop-analysis.md`). With `x̄ₖ = x̂ₖ − K yₖ` the observer is the proper map
/// `x̄ₖ = Φₑ x̄ₖ₋₁ + (I − KC)(Φ K yₖ₋₁ + Γ uₖ₋₁ + Γ_d (x̄ₖ₋₁₋d + K yₖ₋₁₋d))`, `Φₑ = (I − KC)Φ`,
/// which is exactly the zero-order-hold equivalent, at the period `T`, of
/// `ξ̇ = M ξ + W⁻¹(I − KC)(Φ K y_h + Γ u_h + Γ_d (ξ + K y)_{h,d})` with `M = log(Φₑ)/T` and
/// `W = ∫₀ᵀ e^{Ms} ds = M⁻¹(Φₑ − I)`: `ξ(tₖ) = x̄ₖ`. The samples are on the nominal grid
/// `tₖ = kT`; the held signals are delays: the last sample `≤ T` back (`+ d_m` for the measured
/// part), the input the observer is fed (the one *sent* at the previous step, `d_a` older than the
/// law's) in `[d_a, d_a + s + T]` (`s` the sampling's `spread`), the observer's delayed term in
/// `[dT, dT + T]` (interval delays), the law's output `≤ ℓ + d_a + s + T + j` (applied up to the jitter `j` late, as the rollout applies it). The sampling jitter is what the rollout makes of it: each
/// measured angle read as at `tₖ + δₖ`, `0 ≤ δₖ ≤ j`, to first order `yₖ = (C + δₖ C_r) x(tₖ)`
/// (`C_r` the rates of the measured positions, each position's rate the next state), centred:
/// `C + (j/2) C_r` in the loop's matrices and a norm-bounded uncertainty of radius `j/2` on every
/// measured term, one per sample, and on the law's its cross term with `ΔB` ([`jitter_terms`]). An observer whose error map
/// has a real eigenvalue `≤ 0` has no real logarithm, hence no such equivalent: an error naming it.
pub fn observer_loop(sys: &crate::system::System, F: &DMatrix<f64>, ob: &Observer, s: Sampling, disturbances: Vec<Disturbance>) -> Result<Loop> {
    let (n, m) = (sys.nstates(), sys.ninputs());
    check_gain(sys, F)?;
    check_sampling(&s)?;
    if !(s.actuation <= s.output) {
        return Err(Error::invalid("actuation", "must be <= output (it is a part of the output delay)"));
    }
    let p = ob.C.nrows();
    crate::estimator::check_observer(&ob.Phi, &ob.Gamma, &ob.Gd, &ob.C, &ob.K, n, m)?;
    if p == 0 {
        return Err(Error::invalid("C", "must have at least one row"));
    }
    // the rates of the measured positions (the jitter's first-order term; needed with jitter only)
    let mut Cr = DMatrix::zeros(p, n);
    for r in 0..p {
        for c in 0..n {
            if ob.C[(r, c)] != 0.0 && s.jitter > 0.0 {
                if c + 1 >= n {
                    return Err(Error::invalid("C", "measures the last state, which has no rate after it (the jitter's term)"));
                }
                Cr[(r, c + 1)] = ob.C[(r, c)];
            }
        }
    }
    let T = s.period;
    let I = DMatrix::<f64>::identity(n, n);
    // d = 0: the delayed term is the last estimate itself
    let (Phi, Gd) = if ob.delay == 0 { (&ob.Phi + &ob.Gd, DMatrix::zeros(n, n)) } else { (ob.Phi.clone(), ob.Gd.clone()) };
    let E = &I - &ob.K * &ob.C;
    let Phie = &E * &Phi;
    let logm = crate::linalg::logm(&Phie).ok_or_else(|| {
        Error::invalid("K", "the observer's error map (I - KC) Phi has a real eigenvalue <= 0: no continuous-time equivalent, no certificate of this loop")
    })?;
    let M = logm / T;
    let Winv = (&Phie - &I)
        .try_inverse()
        .map(|X| X * &M)
        .ok_or_else(|| Error::invalid("K", "the observer's error map (I - KC) Phi has an eigenvalue 1 (an undetected mode)"))?;
    let Jy = &Winv * &E * &Phi * &ob.K;
    let Ju = &Winv * &E * &ob.Gamma;
    let Jdx = &Winv * &E * &Gd;
    let Jdy = &Jdx * &ob.K;
    let nz = 2 * n;
    let place = |blocks: &[(&DMatrix<f64>, usize, usize)], rows: usize, cols: usize| {
        let mut Z = DMatrix::zeros(rows, cols);
        for (M, r0, c0) in blocks {
            Z.view_mut((*r0, *c0), M.shape()).copy_from(M);
        }
        Z
    };
    let (C, K) = (&ob.C, &ob.K);
    let dT = ob.delay as f64 * T;
    let (dm, da) = (s.measurement, s.actuation);
    // each term: its matrix on x (through y = C x) and on ξ, the sample it comes from (its delay
    // interval without d_m) and the coefficient of y in it (nz × p: the jitter acts there)
    struct Term {
        yx: DMatrix<f64>,
        xi: DMatrix<f64>,
        lower: f64,
        upper: f64,
        law: bool,
    }
    let mut terms = vec![
        // the law u = F ξ(tₖ) + F K yₖ, held from tₖ + ℓ + d_a
        // (any delay up to the bound in the fast-varying class; the sampled class's sawtooth
        // starts at the output delay)
        // (applied up to the jitter late, as the rollout applies it: in the sampled class the late
        // sawtooth adds it, in the fast-varying class the bound)
        Term { yx: place(&[(&(&sys.B * F * K), 0, 0)], nz, p), xi: place(&[(&(&sys.B * F), 0, n)], nz, nz), lower: if s.sampled { s.output } else { 0.0 },
               upper: s.output + s.spread + T + if s.sampled { 0.0 } else { s.jitter }, law: true },
        // the observer's last sample: yₖ₋₁ and x̄ₖ₋₁ (and the input it is fed, when no older)
        Term { yx: place(&[(&Jy, n, 0)], nz, p), xi: DMatrix::zeros(nz, nz), lower: 0.0, upper: T, law: false },
    ];
    // the input the observer is fed: the law's, d_a older (F x̂ of the sample d_a back; d_a
    // anything up to d_a + spread)
    let fed = Term { yx: place(&[(&(&Ju * F * K), n, 0)], nz, p), xi: place(&[(&(&Ju * F), n, n)], nz, nz), lower: da, upper: da + s.spread + T, law: false };
    if da == 0.0 && s.spread == 0.0 {
        terms[1].yx += &fed.yx;
        terms[1].xi += &fed.xi;
    } else {
        terms.push(fed);
    }
    if ob.delay > 0 {
        terms.push(Term { yx: place(&[(&Jdy, n, 0)], nz, p), xi: place(&[(&Jdx, n, n)], nz, nz), lower: dT, upper: dT + T, law: false });
    }
    // one delay per term when the measurement is not delayed (the x and ξ parts of one sample
    // share it), two otherwise; the jitter's uncertainty on the measured part
    // (in the sampled class the law's output is applied up to the jitter late; the observer's own
    // held signals stay on the grid)
    let delay_of = |lower: f64, upper: f64, A: DMatrix<f64>, late: bool| {
        if s.sampled && late {
            Delayed::late_sawtooth(A, lower, upper - lower, s.jitter)
        } else if s.sampled {
            Delayed::sawtooth(A, lower, upper - lower)
        } else if lower == 0.0 {
            Delayed::upto(A, upper)
        } else {
            Delayed::within(A, lower, upper)
        }
    };
    let mut delayed = Vec::new();
    let mut measured = Vec::new(); // (delay index, coefficient of y, of y in u for the law's)
    let mut law = Vec::new(); // (delay index, coefficient of x, of ξ) in u, for ΔB
    // the angles read j/2 late on average: C + (j/2) C_r (the rest an uncertainty below)
    let Cm = C + &Cr * (0.5 * s.jitter);
    let (ux, uxi) = (F * K * &Cm, F.clone());
    for t in terms {
        let ax = place(&[(&(&t.yx * &Cm), 0, 0)], nz, nz);
        if dm == 0.0 {
            let j = delayed.len();
            delayed.push(delay_of(t.lower, t.upper, &ax + &t.xi, t.law));
            measured.push((j, t.yx.clone(), t.law));
            if t.law {
                law.push((j, ux.clone(), uxi.clone()));
            }
        } else {
            let j = delayed.len();
            delayed.push(delay_of(t.lower + dm, t.upper + dm, ax, t.law));
            measured.push((j, t.yx.clone(), t.law));
            delayed.push(delay_of(t.lower, t.upper, t.xi, t.law));
            if t.law {
                law.push((j, ux.clone(), DMatrix::zeros(m, n)));
                law.push((j + 1, DMatrix::zeros(m, n), uxi.clone()));
            }
        }
    }
    let u = &sys.uncertainty;
    let mut uncertain = Vec::new();
    if u.DA.ncols() > 0 {
        let mut Es = vec![None; delayed.len() + 1];
        Es[0] = Some(place(&[(&u.EA, 0, 0)], u.EA.nrows(), nz));
        uncertain.push(Uncertain { D: place(&[(&u.DA, 0, 0)], nz, u.DA.ncols()), E: Es });
    }
    if u.DB.ncols() > 0 {
        let l = u.EB.nrows();
        let mut Es = vec![None; delayed.len() + 1];
        for (j, Kx, Kxi) in &law {
            Es[j + 1] = Some(place(&[(&(&u.EB * Kx), 0, 0), (&(&u.EB * Kxi), 0, n)], l, nz));
        }
        uncertain.push(Uncertain { D: place(&[(&u.DB, 0, 0)], nz, u.DB.ncols()), E: Es });
    }
    if s.jitter > 0.0 {
        // yₖ = (C + (j/2) C_r) x + εₖ C_r x on every measured term, the law's with its ΔB cross term
        let FK = F * K;
        for (j, N, is_law) in &measured {
            jitter_terms(&mut uncertain, delayed.len(), *j, N, &Cr, 0.5 * s.jitter, is_law.then_some((u, &FK)));
        }
    }
    let disturbances = disturbances.into_iter().map(|w| Disturbance { B: place(&[(&w.B, 0, 0)], nz, w.B.ncols()), bound: w.bound }).collect();
    let lp = Loop {
        A: place(&[(&sys.A, 0, 0), (&M, n, n)], nz, nz),
        A1: place(&[(&sys.A1, 0, 0)], nz, nz),
        tau: sys.tau,
        delayed,
        G: place(&[(&sys.G, 0, 0)], nz, sys.G.ncols()),
        L: place(&[(&sys.L, 0, 0)], sys.L.nrows(), nz),
        uncertain,
        disturbances,
    };
    lp.check()?;
    Ok(lp)
}

fn check_sampling(s: &Sampling) -> Result<()> {
    for (field, v, pos) in [("period", s.period, true), ("jitter", s.jitter, false), ("measurement", s.measurement, false), ("output", s.output, false),
        ("actuation", s.actuation, false), ("spread", s.spread, false)] {
        if !(v.is_finite() && (v > 0.0 || (!pos && v == 0.0))) {
            return Err(Error::invalid(field, if pos { "must be finite and > 0" } else { "must be finite and >= 0" }));
        }
    }
    if s.sampled && s.jitter >= s.period {
        return Err(Error::invalid("jitter", "must be below the period in the sampled class"));
    }
    if s.sampled && s.spread != 0.0 {
        return Err(Error::invalid("spread", "must be 0 in the sampled class (its certificate is for the delays as given: put a longer one in output)"));
    }
    Ok(())
}
