//! The controller `u = F x − B⁺ f(0)` (ERRATA §1: `B⁺` is the right inverse `Bᵀ(BBᵀ)⁻¹` where it
//! exists, else the Moore–Penrose pseudo-inverse), with an optional symmetric saturation
//! `|uᵢ| ≤ u_max`.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::linalg::all_finite;

/// State feedback with the `B⁺ f(0)` term.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Gain `F`, `ninputs × nstates`.
    pub F: DMatrix<f64>,
    /// `B⁺ f(0)`, subtracted from `F x`.
    pub feedforward: DVector<f64>,
    /// Saturation `u_max` (None: unbounded).
    pub saturation: Option<f64>,
    /// `F` row-major, for the compute path.
    rows: Vec<f64>,
}

impl Controller {
    /// A controller; checks shapes and finiteness.
    pub fn new(F: DMatrix<f64>, feedforward: DVector<f64>, saturation: Option<f64>) -> Result<Self> {
        if feedforward.len() != F.nrows() {
            return Err(Error::Dimension {
                field: "feedforward".into(),
                expected: format!("length {} (rows of F)", F.nrows()),
                got: format!("length {}", feedforward.len()),
            });
        }
        if !all_finite(&F) {
            return Err(Error::NonFinite { field: "F".into() });
        }
        if !feedforward.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite { field: "feedforward".into() });
        }
        if let Some(s) = saturation {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::invalid("saturation", "must be finite and > 0"));
            }
        }
        let rows = F.transpose().as_slice().to_vec();
        Ok(Controller { F, feedforward, saturation, rows })
    }

    /// Number of inputs.
    pub fn ninputs(&self) -> usize {
        self.F.nrows()
    }

    /// Number of states.
    pub fn nstates(&self) -> usize {
        self.F.ncols()
    }

    /// `u = sat(F x − B⁺ f(0))` into `u`, without allocating.
    pub fn compute_into(&self, x: &[f64], u: &mut [f64]) {
        let (m, n) = self.F.shape();
        for (i, (row, ui)) in self.rows.chunks_exact(n).zip(u.iter_mut()).enumerate().take(m) {
            let mut s = -self.feedforward[i];
            for (f, xj) in row.iter().zip(x) {
                s += f * xj;
            }
            if let Some(c) = self.saturation {
                s = s.clamp(-c, c);
            }
            *ui = s;
        }
    }
}

/// A [`Controller`] in a sampled loop, with delay lines (ring buffers) for the measurement and
/// the actuation: at control step `k` it sees the measurement of step `k − d_m` and its output
/// reaches the plant at step `k + d_a`. Before the lines fill, the measurement line holds the
/// first measurement (the plant's history is its initial state) and the actuation line holds
/// `u = 0` (nothing was commanded before the start). One instance serves `nsim` independent
/// loops (batched rollouts); nothing is allocated after construction.
#[derive(Debug, Clone)]
pub struct LoopController {
    /// The control law.
    pub law: Controller,
    /// Measurement delay, control steps.
    pub measurement_delay: usize,
    /// Actuation delay, control steps.
    pub actuation_delay: usize,
    nsim: usize,
    // per loop: measurement ring (d_m + 1 states), actuation ring (d_a + 1 inputs), step count
    xring: Vec<f64>,
    uring: Vec<f64>,
    steps: Vec<usize>,
    xd: Vec<f64>,
}

impl LoopController {
    /// A loop controller for `nsim` loops.
    pub fn new(law: Controller, measurement_delay: usize, actuation_delay: usize, nsim: usize) -> Result<Self> {
        if nsim == 0 {
            return Err(Error::invalid("nsim", "must be >= 1"));
        }
        let (m, n) = law.F.shape();
        Ok(LoopController {
            xring: vec![0.0; nsim * (measurement_delay + 1) * n],
            uring: vec![0.0; nsim * (actuation_delay + 1) * m],
            steps: vec![0; nsim],
            xd: vec![0.0; n],
            law,
            measurement_delay,
            actuation_delay,
            nsim,
        })
    }

    /// Number of loops.
    pub fn nsim(&self) -> usize {
        self.nsim
    }

    /// The (delayed) measurement the law saw at the last step.
    pub fn last_seen(&self) -> &[f64] {
        &self.xd
    }

    /// Forget the history of every loop.
    pub fn reset(&mut self) {
        self.steps.iter_mut().for_each(|s| *s = 0);
    }

    /// One control step of loop `i`: measurement `x` in, the input to apply now into `u`.
    pub fn step_into(&mut self, i: usize, x: &[f64], u: &mut [f64]) {
        let (m, n) = self.law.F.shape();
        let (dm, da) = (self.measurement_delay, self.actuation_delay);
        let k = self.steps[i];
        let xr = &mut self.xring[i * (dm + 1) * n..(i + 1) * (dm + 1) * n];
        if k == 0 {
            // the measurement line starts full of the first measurement
            for s in 0..=dm {
                xr[s * n..(s + 1) * n].copy_from_slice(x);
            }
        } else {
            let slot = k % (dm + 1);
            xr[slot * n..(slot + 1) * n].copy_from_slice(x);
        }
        // the oldest entry is the measurement of step k − d_m
        let old = (k + 1) % (dm + 1);
        let old = if dm == 0 { 0 } else { old };
        self.xd.copy_from_slice(&xr[old * n..(old + 1) * n]);
        let ur = &mut self.uring[i * (da + 1) * m..(i + 1) * (da + 1) * m];
        if k == 0 {
            ur.iter_mut().for_each(|v| *v = 0.0);
        }
        let slot = k % (da + 1);
        self.law.compute_into(&self.xd, &mut ur[slot * m..(slot + 1) * m]);
        // what was computed d_a steps ago (0 before the start) goes out now
        let out = if da == 0 { slot } else { (k + 1) % (da + 1) };
        if k < da {
            u.iter_mut().for_each(|v| *v = 0.0);
        } else {
            u.copy_from_slice(&ur[out * m..(out + 1) * m]);
        }
        self.steps[i] = k + 1;
    }

    /// One control step of every loop: `x` is `(nsim, nstates)` row-major, `u` `(nsim, ninputs)`.
    pub fn step_batch(&mut self, x: &[f64], u: &mut [f64]) {
        let (m, n) = self.law.F.shape();
        for i in 0..self.nsim {
            self.step_into(i, &x[i * n..(i + 1) * n], &mut u[i * m..(i + 1) * m]);
        }
    }
}
