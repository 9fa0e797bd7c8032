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
    /// Numerical floor of `‖x‖`: a state within it of 0 is 0 as far as the method can tell
    /// (set by [`crate::dde::simulate`]; 0 by default).
    pub floor: f64,
}

/// Number of windows the last half of a run is split into for the envelope test.
pub const WINDOWS: usize = 4;

/// Smallest change of the envelope that counts as shrinking (`≤ RHO`) or growing (`≥ 1/RHO`)
/// from one window to the next. A bounded steady state under the quasi-periodic forcing of the
/// paper's plants changes its window maximum by a few per cent from window to window; a change
/// of less than 10% is no evidence of decay or growth.
pub const RHO: f64 = 0.9;

/// Fewest samples a window needs for the envelope test.
pub const MIN_WINDOW_SAMPLES: usize = 2;

/// The outcome of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The state decays towards 0: at the numerical floor, or the envelope shrinking in every
    /// window of the last half.
    Converged,
    /// Neither: the state stays within `ultimate_bound`.
    Bounded,
    /// Passed the divergence bound, or the envelope growing in every window of the last half.
    Diverged,
}

impl Outcome {
    /// `converged`, `bounded`, `diverged`.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Converged => "converged",
            Outcome::Bounded => "bounded",
            Outcome::Diverged => "diverged",
        }
    }
}

/// Which test decided the outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Test {
    /// `‖x‖` passed the divergence bound (diverged).
    Bound,
    /// The last window's `max ‖x‖` is at most the numerical floor (converged).
    Floor,
    /// Every window's envelope `≥ E_prev / RHO` (diverged).
    Growth,
    /// Every window's envelope `≤ RHO · E_prev` (converged).
    Decay,
    /// Neither growth nor decay in every window (bounded).
    Level,
    /// Too few samples per window for the envelope test; above the floor (bounded).
    Short,
}

/// Metrics of a trajectory and its outcome.
///
/// The envelope: the last half of the run `[T/2, T]` is split into [`WINDOWS`] windows of length
/// `T/(2·WINDOWS)`; `envelope[i]` is the largest `‖x‖` sampled in window `i`. The outcome, in
/// this order: `diverged` if `‖x‖` passed the divergence bound; `converged` if the last window's
/// envelope is at most `floor`; `diverged` if every ratio of successive envelopes is `≥ 1/RHO`;
/// `converged` if every ratio is `≤ RHO`; `bounded` otherwise.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// `converged`, `bounded` or `diverged`.
    pub outcome: Outcome,
    /// The test that decided it.
    pub test: Test,
    /// One line: the outcome's evidence.
    pub evidence: String,
    /// Largest `‖x‖` over the last quarter of the time span, for a `bounded` run: the measured
    /// ultimate bound (None otherwise; `max_norm_tail` is the same figure for every run).
    pub ultimate_bound: Option<f64>,
    /// Largest `‖x‖` per window of the last half (empty for a run too short for the windows).
    pub envelope: Vec<f64>,
    /// `envelope[i + 1] / envelope[i]`.
    pub envelope_ratios: Vec<f64>,
    /// Window length, seconds.
    pub window: f64,
    /// Mean exponential rate of the envelope over the last half, `ln(E_last / E_first) / (T/2 − w)`,
    /// 1/s (negative: shrinking); None without windows.
    pub envelope_rate: Option<f64>,
    /// `‖x‖` below which the method cannot tell the state from 0 (see [`Trajectory::floor`]).
    pub floor: f64,
    /// Last state.
    pub x_end: Vec<f64>,
    /// Its norm.
    pub norm_end: f64,
    /// Largest `‖x‖` over the last quarter of the time span.
    pub max_norm_tail: f64,
    /// When `‖x‖` passed the divergence bound.
    pub t_diverged: Option<f64>,
    /// That bound.
    pub divergence_bound: f64,
    /// Largest `|uᵢ|`.
    pub max_abs_u: f64,
    /// Time actually simulated.
    pub t_final: f64,
}

fn list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>().join(", ")
}

fn ratios(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", ")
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
            floor: 0.0,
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

    /// Summary metrics and the outcome (see [`Summary`]).
    pub fn summary(&self) -> Summary {
        let norms: Vec<f64> = (0..self.len()).map(|k| self.state(k).iter().map(|v| v * v).sum::<f64>().sqrt()).collect();
        let last = self.len().saturating_sub(1);
        let t_final = self.time.last().copied().unwrap_or(0.0);
        let t_tail = 0.75 * t_final;
        let max_norm_tail = (0..self.len()).filter(|&k| self.time[k] >= t_tail).map(|k| norms[k]).fold(0.0f64, f64::max);
        // the envelope over the windows of the last half; window i is [T/2 + i w, T/2 + (i+1) w),
        // the last one closed
        let w = 0.5 * t_final / WINDOWS as f64;
        let mut envelope = vec![0.0f64; WINDOWS];
        let mut counts = [0usize; WINDOWS];
        if w > 0.0 {
            for (k, &t) in self.time.iter().enumerate() {
                let i = ((t - 0.5 * t_final) / w).floor();
                if i >= 0.0 {
                    let i = (i as usize).min(WINDOWS - 1);
                    envelope[i] = envelope[i].max(norms[k]);
                    counts[i] += 1;
                }
            }
        }
        let windowed = counts.iter().all(|&c| c >= MIN_WINDOW_SAMPLES);
        let (envelope, envelope_ratios, envelope_rate) = if windowed {
            let r: Vec<f64> = envelope.windows(2).map(|p| if p[1] == 0.0 { 0.0 } else { p[1] / p[0] }).collect();
            let rate = (envelope[WINDOWS - 1] / envelope[0]).ln() / ((WINDOWS - 1) as f64 * w);
            (envelope, r, Some(rate))
        } else {
            (vec![], vec![], None)
        };
        let e_last = if windowed { envelope[WINDOWS - 1] } else { norms.iter().copied().fold(0.0f64, f64::max) };
        let floor = self.floor;
        let rate_txt = envelope_rate.map_or(String::new(), |r| format!(", rate {r:+.3} /s"));
        let (outcome, test, evidence) = if let Some(t) = self.diverged_at {
            (Outcome::Diverged, Test::Bound, format!("|x| passed the divergence bound {:.3e} at t = {t:.4} s", self.divergence_bound))
        } else if e_last <= floor {
            (Outcome::Converged, Test::Floor, format!("max |x| over the last window {e_last:.3e} <= numerical floor {floor:.3e}"))
        } else if !windowed {
            (Outcome::Bounded, Test::Short, format!("too few samples for the envelope test (need {MIN_WINDOW_SAMPLES} per window of the last half); max |x| {e_last:.3e} above the floor {floor:.3e}"))
        } else if envelope_ratios.iter().all(|&r| r >= 1.0 / RHO) {
            (Outcome::Diverged, Test::Growth, format!("envelope grew by >= 1/{RHO} per {w:.3} s window: {} (ratios {}{rate_txt})", list(&envelope), ratios(&envelope_ratios)))
        } else if envelope_ratios.iter().all(|&r| r <= RHO) {
            (Outcome::Converged, Test::Decay, format!("envelope shrank by <= {RHO} per {w:.3} s window: {} (ratios {}{rate_txt})", list(&envelope), ratios(&envelope_ratios)))
        } else {
            (Outcome::Bounded, Test::Level, format!("ultimate bound {max_norm_tail:.3e} (max |x| over the last quarter); envelope per {w:.3} s window {} (ratios {}{rate_txt}) neither shrinks by {RHO} nor grows by 1/{RHO} in every window", list(&envelope), ratios(&envelope_ratios)))
        };
        Summary {
            outcome,
            test,
            evidence,
            ultimate_bound: (outcome == Outcome::Bounded).then_some(max_norm_tail),
            envelope,
            envelope_ratios,
            window: w,
            envelope_rate,
            floor,
            x_end: if self.is_empty() { vec![] } else { self.state(last).to_vec() },
            norm_end: if self.is_empty() { f64::NAN } else { norms[last] },
            max_norm_tail,
            t_diverged: self.diverged_at,
            divergence_bound: self.divergence_bound,
            max_abs_u: self.inputs.iter().fold(0.0f64, |a, v| a.max(v.abs())),
            t_final,
        }
    }
}
