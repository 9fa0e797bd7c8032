//! Delay-differential simulation of the paper's plants (1):
//!
//! `ẋ = f(x) + (A + ΔA(t)) x + A1 x(t − τ) + (B + ΔB(t)) u`, `u = sat(F x − B⁺ f(0))`, `y = C x`,
//!
//! by fixed-step RK4 and the method of steps. `dt` must divide `τ` (`τ = d·dt`), so the delayed
//! state at the stage times `t`, `t + dt/2`, `t + dt` is the grid value `x_{k−d}`, the cubic Hermite
//! interpolant `(x_{k−d} + x_{k−d+1})/2 + dt/8 (ẋ_{k−d} − ẋ_{k−d+1})`, and `x_{k−d+1}`; the
//! derivatives `ẋ_j` are the RK4 first stages. The last `d + 1` states and derivatives live in a
//! ring buffer. The breaking points of the solution (multiples of `τ`) fall on the grid, so the
//! method keeps its order 4. Before `t = 0` the state is the initial function: constant `x(0)`
//! (derivative 0) unless a history is given.
//!
//! Time-varying uncertainty as in (8): `ΔA(t) = D_A sin(ω_A t) E_A`, `ΔB(t) = D_B cos(ω_B t) E_B`
//! (`ω_A = 3`, `ω_B = 2` by default), scaled with the system's `D`.
//!
//! Along the way the Lyapunov–Krasovskii functional of a verified certificate is evaluated:
//! `V = xᵀPx + ∫_{t−τ}^{t} xᵀP1x ds (+ τ ∫_{−τ}^{0} ∫_{t+θ}^{t} ẋᵀRẋ ds dθ)`, the integrals by the
//! trapezoidal rule on the grid, the double one through `J̇ = τ h(t) − ∫_{t−τ}^{t} h ds`.
//! A trajectory whose norm passes `divergence_bound` (or turns non-finite) stops there. The
//! trajectory carries the method's numerical floor of `‖x‖` for the outcome test of its summary.
#![allow(non_snake_case)]

use nalgebra::DMatrix;

use crate::controller::Controller;
use crate::error::{Error, Result};
use crate::system::System;
use crate::trajectory::Trajectory;

/// Settings of [`simulate`].
#[derive(Debug, Clone)]
pub struct SimSettings {
    /// Step, seconds; must divide `τ`.
    pub dt: f64,
    /// Final time, seconds.
    pub t_end: f64,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Initial function on `[−τ, 0]` at the grid (`d + 1` rows, the last one at `t = 0⁻`);
    /// None: constant `x(0)`.
    pub history: Option<DMatrix<f64>>,
    /// Apply the time-varying uncertainty.
    pub uncertainty: bool,
    /// `ω_A` of `ΔA(t) = D_A sin(ω_A t) E_A`.
    pub omega_a: f64,
    /// `ω_B` of `ΔB(t) = D_B cos(ω_B t) E_B`.
    pub omega_b: f64,
    /// `sgn(v) → tanh(v/ε)`.
    pub sgn_smoothing: Option<f64>,
    /// Stop when `‖x‖` exceeds this.
    pub divergence_bound: f64,
    /// Keep every k-th step in the output.
    pub record_every: usize,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            dt: 1e-3,
            t_end: 20.0,
            x0: vec![],
            history: None,
            uncertainty: true,
            omega_a: 3.0,
            omega_b: 2.0,
            sgn_smoothing: None,
            divergence_bound: 1e6,
            record_every: 1,
        }
    }
}

/// The certificate's functional, for `V(t)`.
#[derive(Debug, Clone)]
pub struct Functional {
    /// `P`.
    pub P: DMatrix<f64>,
    /// `P1` (or `S`).
    pub P1: DMatrix<f64>,
    /// `R` of the delay-dependent functional.
    pub R: Option<DMatrix<f64>>,
}

/// Number of steps `d = τ / dt`, checked to be a whole number.
pub fn delay_steps(tau: f64, dt: f64) -> Result<usize> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::invalid("dt", format!("must be finite and > 0, got {dt}")));
    }
    if !(tau.is_finite() && tau >= 0.0) {
        return Err(Error::invalid("tau", format!("must be finite and >= 0, got {tau}")));
    }
    let d = (tau / dt).round();
    if (d * dt - tau).abs() > 1e-9 * tau.max(dt) {
        return Err(Error::invalid("dt", format!("must divide tau = {tau}: tau / dt = {}", tau / dt)));
    }
    // the delay history holds d + 2 states and derivatives
    crate::limits::require("dt", d + 2.0, "MAX_STEPS", crate::limits::MAX_STEPS, "a delay history of tau / dt + 2 =")?;
    Ok(d as usize)
}

fn row_major(M: &DMatrix<f64>) -> Vec<f64> {
    M.transpose().as_slice().to_vec()
}

fn matvec_add(M: &[f64], rows: usize, cols: usize, x: &[f64], scale: f64, out: &mut [f64]) {
    for (row, o) in M.chunks_exact(cols).zip(out.iter_mut()).take(rows) {
        let s: f64 = row.iter().zip(x).map(|(a, b)| a * b).sum();
        *o += scale * s;
    }
}

fn quad(M: &[f64], n: usize, x: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..n {
        for j in 0..n {
            s += x[i] * M[i * n + j] * x[j];
        }
    }
    s
}

/// Everything the right-hand side needs, in row-major slices.
struct Rhs<'a> {
    sys: &'a System,
    ctrl: &'a Controller,
    n: usize,
    m: usize,
    A: Vec<f64>,
    A1: Vec<f64>,
    B: Vec<f64>,
    MA: Option<Vec<f64>>,
    MB: Option<Vec<f64>>,
    omega_a: f64,
    omega_b: f64,
    smoothing: Option<f64>,
    f0: Vec<f64>,
    u: Vec<f64>,
    f: Vec<f64>,
}

impl Rhs<'_> {
    /// `(sin ω_A t, cos ω_B t)` of the uncertainty at time `t`.
    fn phase(&self, t: f64) -> (f64, f64) {
        (
            if self.MA.is_some() { (self.omega_a * t).sin() } else { 0.0 },
            if self.MB.is_some() { (self.omega_b * t).cos() } else { 0.0 },
        )
    }

    /// `out = ẋ(t)` given `x(t)`, `x(t − τ)` and [`Rhs::phase`] at `t`; leaves `u(t)` in `self.u`.
    fn eval(&mut self, (sa, cb): (f64, f64), x: &[f64], xd: &[f64], out: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        self.ctrl.compute_into(x, &mut self.u);
        self.sys.nonlinearity.eval_plant_into(x, &self.f0, self.smoothing, &mut self.f);
        out.copy_from_slice(&self.f);
        matvec_add(&self.A, n, n, x, 1.0, out);
        matvec_add(&self.A1, n, n, xd, 1.0, out);
        matvec_add(&self.B, n, m, &self.u, 1.0, out);
        if let Some(MA) = &self.MA {
            matvec_add(MA, n, n, x, sa, out);
        }
        if let Some(MB) = &self.MB {
            matvec_add(MB, n, m, &self.u, cb, out);
        }
    }
}

/// `‖x‖` below which this integrator cannot tell the state from 0 ([`Trajectory::floor`]):
///
/// `dt · J + T · k · ε · ‖S‖`, where `J` is the jump of `f` across a discontinuity
/// ([`crate::system::Nonlinearity::jump`]: a fixed step overshoots the switching surface by about
/// one step's worth of it, so the state chatters there), and the second term is round-off: at
/// `x = 0` the right-hand side still sums terms that cancel, `S = |f(0)| + |B| |B⁺f(0)|`
/// (`+ |D_B E_B| |B⁺f(0)|` with the uncertainty), each evaluation with an error of at most
/// `k ε |S|` (`k = 2n + 2m + 8` summands and RK4 stages, `ε` the machine epsilon), accumulated
/// over the run's `T` seconds without contraction.
fn numerical_floor(rhs: &Rhs, dt: f64, t_end: f64) -> f64 {
    let (n, m) = (rhs.n, rhs.m);
    let ff = &rhs.ctrl.feedforward;
    let mut s2 = 0.0;
    for i in 0..n {
        let mut si = rhs.f0[i].abs();
        for j in 0..m {
            si += rhs.B[i * m + j].abs() * ff[j].abs();
            if let Some(MB) = &rhs.MB {
                si += MB[i * m + j].abs() * ff[j].abs();
            }
        }
        s2 += si * si;
    }
    let k = (2 * n + 2 * m + 8) as f64;
    dt * rhs.sys.nonlinearity.jump() + t_end * k * f64::EPSILON * s2.sqrt()
}

/// Simulate `sys` under `ctrl`; `functional` (a verified certificate) adds `V(t)`.
pub fn simulate(sys: &System, ctrl: &Controller, s: &SimSettings, functional: Option<&Functional>) -> Result<Trajectory> {
    sys.validate()?;
    let n = sys.nstates();
    let m = sys.ninputs();
    let d = delay_steps(sys.tau, s.dt)?;
    if !(s.t_end.is_finite() && s.t_end >= 0.0) {
        return Err(Error::invalid("t_end", format!("must be finite and >= 0, got {}", s.t_end)));
    }
    if s.x0.len() != n {
        return Err(Error::Dimension { field: "x0".into(), expected: format!("length {n}"), got: format!("length {}", s.x0.len()) });
    }
    if !s.x0.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFinite { field: "x0".into() });
    }
    sys.check_gain(&ctrl.F)?;
    if !(s.divergence_bound > 0.0) {
        return Err(Error::invalid("divergence_bound", "must be > 0"));
    }
    if s.record_every == 0 {
        return Err(Error::invalid("record_every", "must be >= 1"));
    }
    // the steps (time) and the recorded samples (memory), before anything is allocated
    let steps = (s.t_end / s.dt).round();
    crate::limits::require("t_end", steps, "MAX_STEPS", crate::limits::MAX_STEPS, "t_end / dt =")?;
    if let Some(h) = &s.history {
        if h.shape() != (d + 1, n) {
            return Err(Error::Dimension { field: "history".into(), expected: format!("{} x {n} (tau/dt + 1 rows)", d + 1), got: format!("{} x {}", h.nrows(), h.ncols()) });
        }
        if !crate::linalg::all_finite(h) {
            return Err(Error::NonFinite { field: "history".into() });
        }
    }
    for (w, name) in [(s.omega_a, "omega_a"), (s.omega_b, "omega_b")] {
        if !w.is_finite() {
            return Err(Error::NonFinite { field: name.into() });
        }
    }
    let u = &sys.uncertainty;
    let realise = |D: &DMatrix<f64>, E: &DMatrix<f64>, field: &str| -> Result<Option<Vec<f64>>> {
        if !s.uncertainty || D.ncols() == 0 || E.nrows() == 0 {
            return Ok(None);
        }
        if D.ncols() != E.nrows() {
            return Err(Error::invalid(field, "a time-varying realisation Δ(t) = δ(t) I needs D and E with the same inner dimension"));
        }
        Ok(Some(row_major(&(D * E))))
    };
    let MA = realise(&u.DA, &u.EA, "uncertainty.DA")?;
    let MB = realise(&u.DB, &u.EB, "uncertainty.DB")?;
    let mut rhs = Rhs {
        sys,
        ctrl,
        n,
        m,
        A: row_major(&sys.A),
        A1: row_major(&sys.A1),
        B: row_major(&sys.B),
        MA,
        MB,
        omega_a: s.omega_a,
        omega_b: s.omega_b,
        smoothing: s.sgn_smoothing,
        f0: sys.f0.iter().copied().collect(),
        u: vec![0.0; m],
        f: vec![0.0; n],
    };
    let dt = s.dt;
    let nsteps = (s.t_end / dt).round() as usize;
    // initial function on [−τ, 0]: values and derivatives at the grid
    let (hx, hdx): (Vec<f64>, Vec<f64>) = match &s.history {
        None => (s.x0.repeat(d + 1), vec![0.0; (d + 1) * n]),
        Some(h) => {
            let mut hx = Vec::with_capacity((d + 1) * n);
            let mut hdx = vec![0.0; (d + 1) * n];
            for j in 0..=d {
                hx.extend(h.row(j).iter());
            }
            for j in 0..=d {
                // central differences inside, one-sided at the ends
                let (a, b) = (j.saturating_sub(1), (j + 1).min(d));
                if b > a {
                    for i in 0..n {
                        hdx[j * n + i] = (h[(b, i)] - h[(a, i)]) / ((b - a) as f64 * dt);
                    }
                }
            }
            (hx, hdx)
        }
    };
    // ring buffers of the last d + 2 grid states and first-stage derivatives (index k mod len)
    let len = d + 2;
    let mut rx = vec![0.0; len * n];
    let mut rdx = vec![0.0; len * n];
    // grid value and derivative at index j (j < 0 reads the initial function, j = 0 is x(0))
    let hist = |j: isize, rx: &[f64], rdx: &[f64], out_x: &mut [f64], out_dx: &mut [f64], left: bool| {
        if j < 0 || (j == 0 && left) {
            let idx = (j + d as isize) as usize;
            out_x.copy_from_slice(&hx[idx * n..(idx + 1) * n]);
            out_dx.copy_from_slice(&hdx[idx * n..(idx + 1) * n]);
        } else {
            let idx = (j as usize) % len;
            out_x.copy_from_slice(&rx[idx * n..(idx + 1) * n]);
            out_dx.copy_from_slice(&rdx[idx * n..(idx + 1) * n]);
        }
    };
    let mut traj = Trajectory::with_capacity(n, m, sys.C.nrows(), nsteps / s.record_every + 1, functional.is_some());
    let C = row_major(&sys.C);
    let p = sys.C.nrows();
    let mut x = s.x0.clone();
    let (mut k1, mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut xs = vec![0.0; n];
    let (mut xd0, mut dxd0, mut xd1, mut dxd1, mut xdm) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut y = vec![0.0; p];
    // functional state: g = xᵀP1x and h = ẋᵀRẋ on the grid, their running integrals
    let fun = functional.map(|f| (row_major(&f.P), row_major(&f.P1), f.R.as_ref().map(row_major)));
    let mut rg = vec![0.0; len];
    let mut rh = vec![0.0; len];
    // window sums: Ig = ∫ g, Ih = ∫ h, Sh = ∫ s h(s) ds over [t − τ, t], each kept by adding the
    // newest trapezoid and removing the oldest (no drift but round-off); J = Sh − (t − τ) Ih
    let (mut Ig, mut Ih, mut Sh) = (0.0, 0.0, 0.0);
    // g and h of the initial function at grid index j ≤ 0 (left values at 0)
    let hist_g = |j: isize, P1: &[f64]| {
        let idx = (j + d as isize) as usize;
        quad(P1, n, &hx[idx * n..(idx + 1) * n])
    };
    let hist_h = |j: isize, R: &[f64]| {
        let idx = (j + d as isize) as usize;
        quad(R, n, &hdx[idx * n..(idx + 1) * n])
    };
    if let Some((_, P1, R)) = &fun {
        for j in -(d as isize)..0 {
            let (ta, tb) = (j as f64 * dt, (j + 1) as f64 * dt);
            Ig += 0.5 * dt * (hist_g(j, P1) + hist_g(j + 1, P1));
            if let Some(R) = R {
                let (ha, hb) = (hist_h(j, R), hist_h(j + 1, R));
                Ih += 0.5 * dt * (ha + hb);
                Sh += 0.5 * dt * (ta * ha + tb * hb);
            }
        }
    }
    let mut diverged_at = None;
    for k in 0..=nsteps {
        if k % 4096 == 0 {
            crate::limits::check()?;
        }
        let t = k as f64 * dt;
        // delayed states: grid k − d, half step, grid k − d + 1
        let j0 = k as isize - d as isize;
        // derivative at the current grid point (stage 1 needs only the grid delayed value)
        if d == 0 {
            xd0.copy_from_slice(&x);
        } else {
            hist(j0, &rx, &rdx, &mut xd0, &mut dxd0, false);
        }
        let (ph0, ph_half, ph1) = (rhs.phase(t), rhs.phase(t + 0.5 * dt), rhs.phase(t + dt));
        rhs.eval(ph0, &x, &xd0, &mut k1);
        let slot = k % len;
        rx[slot * n..(slot + 1) * n].copy_from_slice(&x);
        rdx[slot * n..(slot + 1) * n].copy_from_slice(&k1);
        // record, the functional, divergence
        let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let lyap = fun.as_ref().map(|(P, P1, R)| {
            let g = quad(P1, n, &x);
            rg[slot] = g;
            let h = R.as_ref().map_or(0.0, |R| quad(R, n, &k1));
            rh[slot] = h;
            if k > 0 && d > 0 {
                // add [t − dt, t]; remove [t − dt − τ, t − τ] (grid j0 − 1, j0; j ≤ 0 from the
                // initial function, as it was added)
                let (t0, t1) = (t - dt - sys.tau, t - sys.tau);
                // the removed interval [j0 − 1, j0] lies in the initial function when j0 ≤ 0
                let in_init = j0 <= 0;
                let ring_or = |r: &[f64], j: isize, init: &dyn Fn(isize) -> f64| if in_init { init(j) } else { r[(j as usize) % len] };
                let g_old = ring_or(&rg, j0 - 1, &|j| hist_g(j, P1));
                let g_oldn = ring_or(&rg, j0, &|j| hist_g(j, P1));
                Ig += 0.5 * dt * (g + rg[(k - 1) % len]) - 0.5 * dt * (g_old + g_oldn);
                if let Some(R) = R {
                    let h_old = ring_or(&rh, j0 - 1, &|j| hist_h(j, R));
                    let h_oldn = ring_or(&rh, j0, &|j| hist_h(j, R));
                    let h_prev = rh[(k - 1) % len];
                    Ih += 0.5 * dt * (h + h_prev) - 0.5 * dt * (h_old + h_oldn);
                    Sh += 0.5 * dt * ((t - dt) * h_prev + t * h) - 0.5 * dt * (t0 * h_old + t1 * h_oldn);
                }
            }
            let J = Sh - (t - sys.tau) * Ih;
            quad(P, n, &x) + Ig + if R.is_some() { sys.tau * J } else { 0.0 }
        });
        if k % s.record_every == 0 || !(norm <= s.divergence_bound) {
            y.iter_mut().for_each(|v| *v = 0.0);
            matvec_add(&C, p, n, &x, 1.0, &mut y);
            traj.push(t, &x, &rhs.u, &y, lyap);
        }
        if !(norm <= s.divergence_bound) {
            diverged_at = Some(t);
            break;
        }
        if k == nsteps {
            break;
        }
        // the delayed states at t + dt/2 (Hermite) and t + dt: interval [j0, j0 + 1], its left end
        // seen from the right, its right end from the left; for τ = 0 the stage state itself
        if d > 0 {
            hist(j0, &rx, &rdx, &mut xd0, &mut dxd0, false);
            hist(j0 + 1, &rx, &rdx, &mut xd1, &mut dxd1, true);
            for i in 0..n {
                xdm[i] = 0.5 * (xd0[i] + xd1[i]) + dt / 8.0 * (dxd0[i] - dxd1[i]);
            }
        }
        for (stage, (h, ph)) in [(0.5 * dt, ph_half), (0.5 * dt, ph_half), (dt, ph1)].into_iter().enumerate() {
            let prev: &[f64] = match stage {
                0 => &k1,
                1 => &k2,
                _ => &k3,
            };
            for i in 0..n {
                xs[i] = x[i] + h * prev[i];
            }
            let delayed: &[f64] = if d == 0 { &xs } else if stage < 2 { &xdm } else { &xd1 };
            let out = match stage {
                0 => &mut k2,
                1 => &mut k3,
                _ => &mut k4,
            };
            rhs.eval(ph, &xs, delayed, out);
        }
        for i in 0..n {
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    traj.diverged_at = diverged_at;
    traj.divergence_bound = s.divergence_bound;
    traj.floor = numerical_floor(&rhs, dt, s.t_end);
    Ok(traj)
}
