//! Control-quality metrics of a closed-loop run: what a motor and an amplifier see of the command
//! `u`, over the run after an initial transient. One definition for every closed loop (the
//! MuJoCo pendulum and the delay-differential plants).
//!
//! - `saturated_fraction`: the fraction of the time with some `|uᵢ| ≥ u_max` (0 without a
//!   limit).
//! - `u_tv_per_s`: total variation `Σₖ Σᵢ |uᵢ(tₖ₊₁) − uᵢ(tₖ)|` divided by the time span: how far
//!   the command travels per second. A smooth balancing command travels a few units a second;
//!   one that chatters between its limits travels `2 u_max` per flip.
//! - `u_rms`: `√(time mean of ‖u‖²)`, the command's heating (a motor's copper loss goes with `u²`).
//! - `u_hf_rms`, the chatter measure: the RMS of `u` minus its centred moving average over
//!   `window` seconds, i.e. the command's content above about `1/(2 window)` Hz. With the default
//!   window of 50 ms that is everything above ≈ 10 Hz, a decade above the pendulum's closed-loop
//!   dynamics (≈ 1 Hz): motion the mechanics cannot follow, which only heats the motor, wears the
//!   gear and rattles the play. It is the amplitude of the chatter in the units of `u`, so it
//!   reads against `u_max` directly, where `u_tv_per_s` mixes amplitude and rate.
//!
//! Samples are the run's record (the held command at each physics step, sample `k` held until
//! `t_{k+1}`); the moving average integrates that held signal over exactly `window` seconds, so
//! none of the figures depends on the sampling of a held command but through its span.

use serde::Serialize;

use crate::error::{Error, Result};

/// The default moving-average window of `u_hf_rms`, seconds.
pub const HF_WINDOW: f64 = 0.05;

/// Control-quality figures over `t ≥ transient`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ControlQuality {
    /// Start of the evaluated span, s.
    pub transient: f64,
    /// Samples evaluated.
    pub samples: usize,
    pub saturated_fraction: f64,
    pub u_tv_per_s: f64,
    pub u_rms: f64,
    pub u_hf_rms: f64,
    /// The moving-average window of `u_hf_rms`, s.
    pub hf_window: f64,
}

/// The figures of `u` (`(N, m)` row-major, at `time`) over `t ≥ transient`.
pub fn control_quality(time: &[f64], u: &[f64], m: usize, transient: f64, u_max: Option<f64>, window: f64) -> Result<ControlQuality> {
    let n = time.len();
    if m == 0 || u.len() != n * m {
        return Err(Error::Dimension { field: "u".into(), expected: format!("{n} x {m} values"), got: format!("{}", u.len()) });
    }
    if !(transient.is_finite() && transient >= 0.0) {
        return Err(Error::invalid("transient", "must be finite and >= 0"));
    }
    if !(window.is_finite() && window > 0.0) {
        return Err(Error::invalid("window", "must be finite and > 0"));
    }
    if let Some(c) = u_max {
        if !(c.is_finite() && c > 0.0) {
            return Err(Error::invalid("u_max", "must be finite and > 0"));
        }
    }
    let k0 = time.iter().position(|&t| t >= transient).unwrap_or(n);
    let cnt = n - k0;
    let empty = ControlQuality { transient, samples: cnt, saturated_fraction: 0.0, u_tv_per_s: 0.0, u_rms: 0.0, u_hf_rms: 0.0, hf_window: window };
    if cnt == 0 {
        return Ok(empty);
    }
    let row = |k: usize| &u[k * m..(k + 1) * m];
    // the held signal: sample k over [t_k, t_{k+1}); the figures are time integrals over the
    // intervals that start at or after the transient, so they do not depend on the sampling
    let span = time[n - 1] - time[k0];
    if span <= 0.0 {
        return Ok(empty);
    }
    let h = |k: usize| time[k + 1] - time[k];
    let sat: f64 = match u_max {
        Some(c) => (k0..n - 1).filter(|&k| row(k).iter().any(|v| v.abs() >= c * (1.0 - 1e-12))).map(h).fold(0.0, |a, b| a + b),
        None => 0.0,
    };
    let tv: f64 = (k0 + 1..n).map(|k| row(k).iter().zip(row(k - 1)).map(|(a, b)| (a - b).abs()).fold(0.0, |a, b| a + b)).fold(0.0, |a, b| a + b);
    let ms: f64 = (k0..n - 1).map(|k| h(k) * row(k).iter().map(|v| v * v).sum::<f64>()).sum::<f64>() / span;
    // the centred moving average over exactly `window` seconds of the held signal, truncated at
    // the ends of the record; on an interval the held value is constant and the average
    // piecewise linear (its kinks where t ± window/2 crosses a sample time), so Simpson's rule on
    // the interval is exact for the squared deviation when window/2 is a whole number of samples
    // and second order otherwise
    let mut hf = 0.0;
    let (t0, t1) = (time[0], time[n - 1]);
    for i in 0..m {
        let mut pre = vec![0.0; n];
        for k in 1..n {
            pre[k] = pre[k - 1] + u[(k - 1) * m + i] * (time[k] - time[k - 1]);
        }
        let integral = |t: f64| -> f64 {
            // ∫_{t0}^{t} of the held signal
            let j = time.partition_point(|&s| s <= t).max(1) - 1;
            pre[j] + u[j * m + i] * (t - time[j])
        };
        let dev = |k: usize, c: f64| -> f64 {
            let (a, b) = ((c - 0.5 * window).max(t0), (c + 0.5 * window).min(t1));
            let mean = if b > a { (integral(b) - integral(a)) / (b - a) } else { u[k * m + i] };
            let e = u[k * m + i] - mean;
            e * e
        };
        for k in k0..n - 1 {
            let (l, r) = (time[k], time[k + 1]);
            hf += h(k) / 6.0 * (dev(k, l) + 4.0 * dev(k, 0.5 * (l + r)) + dev(k, r));
        }
    }
    Ok(ControlQuality {
        saturated_fraction: sat / span,
        u_tv_per_s: tv / span,
        u_rms: ms.sqrt(),
        u_hf_rms: (hf / span).sqrt(),
        ..empty
    })
}
