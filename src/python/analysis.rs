//! Bindings of [`crate::analysis`]: the certified loop-delay margin and the ultimate bound of a
//! given gain. Every argument is read through the converters of `args.rs`, so a wrong type is a
//! `RiplmiError` naming the argument.
#![allow(non_snake_case)]

use pyo3::prelude::*;
use serde_json::json;

use super::args::{arg_f64, arg_items, arg_matrix, arg_usize, arg_usizes, arg_vector, opt, or};
use super::{arg_system, interruptible};
use crate::analysis::{self, certify, filtered_loop, gain_loop, max_delay, spectral_check, Disturbance, Goal, Sampling, DEFAULT_ANALYSIS_MARGIN};
use crate::error::Error;
use crate::lmi::SolverSettings;

fn disturbances_of(v: &Bound<'_, PyAny>) -> PyResult<Vec<Disturbance>> {
    let items = arg_items(v, "disturbances", None)?;
    items.iter().enumerate().map(|(i, it)| {
        let pair = arg_items(it, &format!("disturbances[{i}]"), Some(2))?;
        Ok(Disturbance { B: arg_matrix(&pair[0], &format!("disturbances[{i}].B"))?, bound: arg_f64(&pair[1], &format!("disturbances[{i}].bound"))? })
    }).collect()
}

fn rel_of(v: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
    let r = or(v, DEFAULT_ANALYSIS_MARGIN, |v| arg_f64(v, "relative_margin"))?;
    if !(r.is_finite() && (0.0..0.5).contains(&r)) {
        return Err(Error::invalid("relative_margin", "must be in [0, 0.5)").into());
    }
    Ok(r)
}

/// The certified loop-delay margin of gain `F` on `system`, as JSON: with `filtered=None`, the
/// largest bound `h̄` on the delay of `u = F x(t − h)` with a verified certificate (`margin`);
/// with `filtered=(positions, bandwidth_hz, period, jitter, measurement, output)`, the loop
/// through the filtered-difference estimator, `margin` the largest extra output delay certified
/// on top of `output`. `margin` is null when none is certified at 0.
#[pyfunction]
#[pyo3(signature = (system, F, *, filtered=None, upper=None, resolution=None, relative_margin=None))]
pub fn loop_margin(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    filtered: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    resolution: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let sys = arg_system(system, "system")?.clone();
    let F = arg_matrix(F, "F")?;
    let upper = or(upper, 0.5, |v| arg_f64(v, "upper"))?;
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let rel = rel_of(relative_margin)?;
    let filt = opt(filtered, |v| {
            let it = arg_items(v, "filtered", Some(6))?;
            let (pos, bw, period, jitter, meas, out) = (&it[0], &it[1], &it[2], &it[3], &it[4], &it[5]);
            let positions = arg_usizes(pos, "filtered.positions")?;
            let bw = arg_f64(bw, "filtered.bandwidth_hz")?;
            let s = Sampling { period: arg_f64(period, "filtered.period")?, jitter: arg_f64(jitter, "filtered.jitter")?, measurement: arg_f64(meas, "filtered.measurement")?, output: arg_f64(out, "filtered.output")? };
            // shapes and signs before any solve
            filtered_loop(&sys, &F, &positions, 2.0 * std::f64::consts::PI * bw, s, vec![])?;
            Ok((positions, bw, s))
    })?;
    if filt.is_none() {
        gain_loop(&sys, &F, 0.0, vec![])?;
    }
    let solver = SolverSettings::default();
    interruptible(py, move || {
        let build = |h: f64| match &filt {
            None => gain_loop(&sys, &F, h, vec![]).expect("checked"),
            Some((positions, bw, s)) => filtered_loop(&sys, &F, positions, 2.0 * std::f64::consts::PI * bw, Sampling { output: s.output + h, ..*s }, vec![]).expect("checked"),
        };
        let found = max_delay(build, upper, resolution, rel, solver)?;
        let kind = if filt.is_some() { "filtered" } else { "state" };
        Ok(match found {
            None => json!({"kind": kind, "margin": null, "relative_margin": rel}).to_string(),
            Some((h, c)) => {
                // the certificate covers every constant delay within its bounds: the spectrum must agree
                let abscissa = spectral_check(&build(h));
                if abscissa.iter().any(|a| !(*a < 0.0)) {
                    return Err(Error::Solver(format!("the certificate at h = {h} disagrees with the spectrum (abscissa {abscissa:?}): a bug to report")));
                }
                json!({"kind": kind, "margin": h, "relative_margin": rel, "margin_found": c.margin_found,
                       "abscissa": abscissa, "upper": upper, "resolution": resolution, "reached_upper": h >= upper}).to_string()
            }
        })
    })
}

/// The smallest ultimate bound on `|x_index|` that a certificate of `u = F x(t − h)`, `h ≤ h̄`,
/// gives under the bounded `disturbances` (`[(B, bound)]`, `‖w‖ ≤ bound` entering as `B w`),
/// over the decay rates `alphas`; JSON with `alpha`, `level` (`xᵀPx ≤ level`) and `bounds`
/// (`|x_i|` for every `i`), or `{"bound": null}` when no rate gives one. With `region` (radii,
/// `inf` for a free coordinate) also `region_fit`: the certificate whose ellipsoid sits deepest
/// inside the box (`ratio` = max `bound_i / r_i`, `inside` when ≤ 1: then the state that starts
/// with `V ≤ 1` never leaves the region, so the bound holds without assuming it), or null.
#[pyfunction]
#[pyo3(signature = (system, F, h, disturbances, *, index=None, alphas=None, region=None, relative_margin=None))]
pub fn loop_ultimate_bound(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    h: &Bound<'_, PyAny>,
    disturbances: &Bound<'_, PyAny>,
    index: Option<&Bound<'_, PyAny>>,
    alphas: Option<&Bound<'_, PyAny>>,
    region: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let sys = arg_system(system, "system")?.clone();
    let F = arg_matrix(F, "F")?;
    let h = arg_f64(h, "h")?;
    let region = opt(region, |v| arg_vector(v, "region"))?;
    let dist = disturbances_of(disturbances)?;
    let index = or(index, 0, |v| arg_usize(v, "index"))?;
    let rel = rel_of(relative_margin)?;
    let alphas = opt(alphas, |v| arg_vector(v, "alphas"))?
        .unwrap_or_else(|| (0..16).map(|k| 10f64.powf(-3.0 + 0.25 * k as f64)).collect());
    if alphas.is_empty() || alphas.len() > 200 || alphas.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(Error::invalid("alphas", "must be 1 to 200 finite numbers > 0").into());
    }
    let lp = gain_loop(&sys, &F, h, dist)?;
    if index >= lp.n() {
        return Err(Error::invalid("index", format!("must be < {}", lp.n())).into());
    }
    if lp.disturbances.iter().all(|w| w.bound == 0.0) {
        return Err(Error::invalid("disturbances", "needs at least one with a bound > 0").into());
    }
    // (the radii are checked by certify, before its first solve)
    let solver = SolverSettings::default();
    interruptible(py, move || {
        // the ellipsoid deepest inside the region: max_i bound_i / r_i, ≤ 1 when inside
        let mut fit: Option<(f64, analysis::LoopCertificate)> = None;
        if let Some(r) = &region {
            for &a in &alphas {
                crate::limits::check()?;
                if let Some(c) = certify(&lp, a, rel, Goal::Region { radii: r.clone() }, solver)? {
                    let ratio = c.bounds.iter().zip(r).filter(|(_, r)| r.is_finite()).map(|(b, r)| b / r).fold(0.0, f64::max);
                    if fit.as_ref().is_none_or(|(q, _)| ratio < *q) {
                        fit = Some((ratio, c));
                    }
                }
            }
        }
        let fit_json = match &fit {
            None => json!(null),
            Some((q, c)) => json!({"ratio": q, "inside": *q <= 1.0, "bound": c.bounds[index], "alpha": c.alpha, "bounds": c.bounds}),
        };
        let mut best: Option<analysis::LoopCertificate> = None;
        for &a in &alphas {
            crate::limits::check()?;
            if let Some(c) = certify(&lp, a, rel, Goal::Bound { index }, solver)? {
                if best.as_ref().is_none_or(|b| c.bounds[index] < b.bounds[index]) {
                    best = Some(c);
                }
            }
        }
        Ok(match best {
            None => json!({"bound": null, "alphas": alphas, "region_fit": fit_json}).to_string(),
            Some(c) => json!({"bound": c.bounds[index], "alpha": c.alpha, "level": c.level, "bounds": c.bounds,
                              "relative_margin": rel, "margin_found": c.margin_found, "h": h, "region_fit": fit_json}).to_string(),
        })
    })
}

/// Add the functions above to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(loop_margin, m)?)?;
    m.add_function(wrap_pyfunction!(loop_ultimate_bound, m)?)?;
    Ok(())
}
