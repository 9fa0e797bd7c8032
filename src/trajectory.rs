//! A simulated trajectory (time, states, inputs, outputs, `V(t)`) and its summary metrics.

use serde::Serialize;

/// Samples of a simulation, row-major `(N, n)` arrays.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// Number of states, inputs, outputs.
    pub nstates: usize,
    pub ninputs: usize,
    pub noutputs: usize,
    /// Times, seconds.
    pub time: Vec<f64>,
    /// `(N, nstates)`.
    pub states: Vec<f64>,
    /// `(N, ninputs)`.
    pub inputs: Vec<f64>,
    /// `(N, noutputs)`.
    pub outputs: Vec<f64>,
    /// `V(t)` where a certificate was given.
    pub lyapunov: Option<Vec<f64>>,
    /// Time at which `‖x‖` passed the bound.
    pub diverged_at: Option<f64>,
    /// That bound.
    pub divergence_bound: f64,
}

/// Metrics of a trajectory.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Last state.
    pub x_end: Vec<f64>,
    /// Its norm.
    pub norm_end: f64,
    /// Largest `‖x‖` over the last quarter of the time span.
    pub max_norm_tail: f64,
    /// Not diverged and `max_norm_tail ≤ tol`.
    pub converged: bool,
    /// Passed the divergence bound.
    pub diverged: bool,
    /// When.
    pub t_diverged: Option<f64>,
    /// Largest `|uᵢ|`.
    pub max_abs_u: f64,
    /// The tolerance used for `converged`.
    pub tol: f64,
    /// Time actually simulated.
    pub t_final: f64,
}

impl Trajectory {
    /// Empty, with room for `cap` samples.
    pub fn with_capacity(n: usize, m: usize, p: usize, cap: usize, lyapunov: bool) -> Self {
        Trajectory {
            nstates: n,
            ninputs: m,
            noutputs: p,
            time: Vec::with_capacity(cap),
            states: Vec::with_capacity(cap * n),
            inputs: Vec::with_capacity(cap * m),
            outputs: Vec::with_capacity(cap * p),
            lyapunov: lyapunov.then(|| Vec::with_capacity(cap)),
            diverged_at: None,
            divergence_bound: f64::INFINITY,
        }
    }

    /// Append one sample.
    pub fn push(&mut self, t: f64, x: &[f64], u: &[f64], y: &[f64], v: Option<f64>) {
        self.time.push(t);
        self.states.extend_from_slice(x);
        self.inputs.extend_from_slice(u);
        self.outputs.extend_from_slice(y);
        if let (Some(l), Some(v)) = (self.lyapunov.as_mut(), v) {
            l.push(v);
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// State at sample `k`.
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k * self.nstates..(k + 1) * self.nstates]
    }

    /// Summary metrics; `tol` is the bound on `‖x‖` over the last quarter for `converged`.
    pub fn summary(&self, tol: f64) -> Summary {
        let norm = |k: usize| self.state(k).iter().map(|v| v * v).sum::<f64>().sqrt();
        let last = self.len().saturating_sub(1);
        let t_final = self.time.last().copied().unwrap_or(0.0);
        let t_tail = 0.75 * t_final;
        let max_norm_tail = (0..self.len())
            .filter(|&k| self.time[k] >= t_tail)
            .map(norm)
            .fold(0.0f64, f64::max);
        let diverged = self.diverged_at.is_some();
        Summary {
            x_end: if self.is_empty() { vec![] } else { self.state(last).to_vec() },
            norm_end: if self.is_empty() { f64::NAN } else { norm(last) },
            max_norm_tail,
            converged: !diverged && max_norm_tail <= tol,
            diverged,
            t_diverged: self.diverged_at,
            max_abs_u: self.inputs.iter().fold(0.0f64, |a, v| a.max(v.abs())),
            tol,
            t_final,
        }
    }
}
