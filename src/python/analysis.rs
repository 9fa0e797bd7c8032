//! Bindings of [`crate::analysis`]: the certified loop-delay margin and the ultimate bound of a
//! given gain; and the spectral abscissae of a loop ([`crate::certificate`]'s of the linear closed
//! loop, [`crate::spectrum`]'s of any delay equation). Every argument is read through the
//! converters of `args.rs`, so a wrong type is a `RiplmiError` naming the argument.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use pyo3::prelude::*;
use serde_json::json;

use super::args::{arg_bool, arg_f64, arg_items, arg_matrix, arg_str, arg_system, arg_usize, arg_usizes, arg_vector, opt, or};
use super::interruptible;
use crate::analysis::{self, certify, certify_order, filtered_loop, observer_loop, max_delay_order, sampled_class_gain_loop, sampled_gain_loop, spectral_check, verify_stored, Disturbance, Goal, LoopCertificate, Sampling, DEFAULT_ANALYSIS_MARGIN};
use crate::error::Error;
use crate::lmi::SolverSettings;
use crate::spectrum;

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

/// `jitter=(positions, bound)` of the state loop: the positions (each rate the next state) read up
/// to `bound` late.
fn jitter_of(v: &Bound<'_, PyAny>, sys: &crate::system::System) -> PyResult<(Vec<usize>, f64)> {
    let it = arg_items(v, "jitter", Some(2))?;
    let (positions, bound) = (arg_usizes(&it[0], "jitter.positions")?, arg_f64(&it[1], "jitter.bound")?);
    if !(bound.is_finite() && bound >= 0.0) {
        return Err(Error::invalid("jitter.bound", "must be finite and >= 0").into());
    }
    crate::estimator::check_positions("jitter.positions", &positions, sys.nstates())?;
    Ok((positions, bound))
}

/// The delay class of a loop's certificate (`delay_class`, `period`).
#[derive(Clone, Copy)]
enum Class {
    /// Every delay anything in its interval, varying however fast.
    Fast,
    /// Every held signal the sawtooth of its sample; the state loop's period.
    Sampled(Option<f64>),
}

impl Class {
    fn name(self) -> &'static str {
        match self {
            Class::Fast => "fast-varying",
            Class::Sampled(_) => "sampled",
        }
    }
}

/// `delay_class` ("fast-varying", the default, or "sampled") and the state loop's `period`
/// (seconds, > 0; the sampled class of the state loop only).
fn class_of(delay_class: Option<&Bound<'_, PyAny>>, period: Option<&Bound<'_, PyAny>>) -> PyResult<Class> {
    let name = or(delay_class, "fast-varying".to_string(), |v| arg_str(v, "delay_class"))?;
    let period = opt(period, |v| arg_f64(v, "period"))?;
    if period.is_some_and(|T| !(T.is_finite() && T > 0.0)) {
        return Err(Error::invalid("period", "must be finite and > 0").into());
    }
    match name.as_str() {
        "fast-varying" if period.is_some() => Err(Error::invalid("period", "is the sampled class's (delay_class=\"sampled\")").into()),
        "fast-varying" => Ok(Class::Fast),
        "sampled" => Ok(Class::Sampled(period)),
        other => Err(Error::invalid("delay_class", format!("must be \"fast-varying\" or \"sampled\", not {other:?}")).into()),
    }
}

/// The loop a margin is certified for.
enum Through {
    /// The measured positions and the jitter bound (ideal rate sensors).
    State(Vec<usize>, f64),
    Filtered(Vec<usize>, f64, Sampling),
    Observer(analysis::Observer, Sampling),
}

fn sampling_of(it: &[Bound<'_, PyAny>], name: &str) -> PyResult<Sampling> {
    Ok(Sampling {
        period: arg_f64(&it[0], &format!("{name}.period"))?,
        jitter: arg_f64(&it[1], &format!("{name}.jitter"))?,
        measurement: arg_f64(&it[2], &format!("{name}.measurement"))?,
        output: arg_f64(&it[3], &format!("{name}.output"))?,
        actuation: if it.len() > 4 { arg_f64(&it[4], &format!("{name}.actuation"))? } else { 0.0 },
        spread: 0.0,
        sampled: false,
    })
}

/// The loop of gain `F` on `system` (`filtered`, `observer` as in [`loop_margin`]) as a function
/// of the extra output delay `h`, checked at `h = 0` (shapes, signs, the observer's equivalent)
/// before any solve; and its kind.
#[allow(clippy::type_complexity)]
fn loop_of(system: &Bound<'_, PyAny>, F: &Bound<'_, PyAny>, jitter: Option<&Bound<'_, PyAny>>, filtered: Option<&Bound<'_, PyAny>>, observer: Option<&Bound<'_, PyAny>>, class: Class)
    -> PyResult<(Box<dyn Fn(f64) -> crate::error::Result<analysis::Loop> + Send>, &'static str)> {
    let sys = arg_system(system, "system")?.clone();
    let F = arg_matrix(F, "F")?;
    let filt = opt(filtered, |v| {
        let it = arg_items(v, "filtered", Some(6))?;
        let positions = arg_usizes(&it[0], "filtered.positions")?;
        let bw = arg_f64(&it[1], "filtered.bandwidth_hz")?;
        Ok(Through::Filtered(positions, bw, sampling_of(&it[2..], "filtered")?))
    })?;
    let obs = opt(observer, |v| {
        let it = arg_items(v, "observer", Some(11))?;
        let ob = analysis::Observer {
            Phi: arg_matrix(&it[0], "observer.Phi")?,
            Gamma: arg_matrix(&it[1], "observer.Gamma")?,
            Gd: arg_matrix(&it[2], "observer.Gd")?,
            C: arg_matrix(&it[3], "observer.C")?,
            K: arg_matrix(&it[4], "observer.K")?,
            delay: arg_usize(&it[5], "observer.delay")?,
        };
        Ok(Through::Observer(ob, sampling_of(&it[6..], "observer")?))
    })?;
    let jit = opt(jitter, |v| jitter_of(v, &sys))?;
    let (through, kind) = match (filt, obs, jit) {
        (Some(_), Some(_), _) => return Err(Error::invalid("observer", "give filtered or observer, not both").into()),
        (Some(_), _, Some(_)) | (_, Some(_), Some(_)) => {
            return Err(Error::invalid("jitter", "is the state loop's; filtered and observer carry their own").into())
        }
        (Some(t), None, None) => (t, "filtered"),
        (None, Some(t), None) => (t, "observer"),
        (None, None, j) => {
            let (positions, bound) = j.unwrap_or_default();
            (Through::State(positions, bound), "state")
        }
    };
    let sampled = match (class, &through) {
        (Class::Fast, _) => None,
        (Class::Sampled(Some(T)), Through::State(..)) => Some(T),
        (Class::Sampled(None), Through::State(..)) => {
            return Err(Error::invalid("period", "the state loop in the sampled class needs the control period").into())
        }
        (Class::Sampled(T), Through::Filtered(_, _, s) | Through::Observer(_, s)) => {
            // (filtered and observer carry their own period: a period given beside must be it)
            if T.is_some_and(|T| (T - s.period).abs() > 1e-12 * s.period) {
                return Err(Error::invalid("period", format!("must be the loop's own period {} (filtered and observer carry it), or left out", s.period)).into());
            }
            Some(s.period)
        }
    };
    let build = move |h: f64| -> crate::error::Result<analysis::Loop> {
        if let Some(T) = sampled {
            // the sampled class: h the state loop's latency (its delay the sawtooth from h to
            // h + T), or the extra output delay of a filtered or observer loop, a constant (its
            // certificate is for that delay, not every one below it)
            return match &through {
                Through::State(positions, j) => sampled_class_gain_loop(&sys, &F, h, T, positions, *j, vec![]),
                Through::Filtered(positions, bw, s) => {
                    filtered_loop(&sys, &F, positions, 2.0 * std::f64::consts::PI * bw, Sampling { output: s.output + h, sampled: true, ..*s }, vec![])
                }
                // (the filter is fed the input sent at the previous step, from a ring of whole
                // steps: an extra latency of the law's output leaves it where it was)
                Through::Observer(ob, s) => observer_loop(&sys, &F, ob, Sampling { output: s.output + h, sampled: true, ..*s }, vec![]),
            };
        }
        match &through {
            Through::State(positions, j) => sampled_gain_loop(&sys, &F, h, positions, *j, vec![]),
            // an extra actuation delay, anything in [0, h] (the certificate at h covers each
            // below it): later at the plant and in the input the observer is fed
            Through::Filtered(positions, bw, s) => filtered_loop(&sys, &F, positions, 2.0 * std::f64::consts::PI * bw, Sampling { spread: h, ..*s }, vec![]),
            Through::Observer(ob, s) => observer_loop(&sys, &F, ob, Sampling { spread: h, ..*s }, vec![]),
        }
    };
    build(0.0)?;
    Ok((Box::new(build), kind))
}

/// The certified loop-delay margin of gain `F` on `system`, as JSON: with neither `filtered` nor
/// `observer`, the largest bound `h̄` on the delay of `u = F x(t − h)` with a verified
/// certificate (`margin`), with `jitter=(positions, bound)` the positions (each rate the next
/// state) read up to `bound` late, to first order, as the rollout reads them; with `filtered=(positions, bandwidth_hz, period, jitter, measurement,
/// output)`, the loop through the filtered-difference estimator, and with
/// `observer=(Phi, Gamma, Gd, C, K, delay, period, jitter, measurement, output, actuation)` (the
/// actuation delay a part of `output`) the loop through
/// that observer (the Kalman filter), `margin` the largest extra output delay certified on top of
/// `output`, for every extra delay from 0 to it. `margin` is null when none is certified at 0.
/// With `certificate=True` also the found certificate's matrices (`certificate`, at `h = margin`:
/// what [`loop_verify`] checks). `order` chooses the functional (`docs/loop-analysis.md`): 0,
/// Jensen's inequality on every delay segment (the default); 1, Wirtinger's on the loop delays
/// from 0 (at most three; the search starts from Jensen's margin, and Jensen's certificate stands
/// where order 1 adds nothing). The JSON names the order of the certificate found (`order`).
/// `delay_class` (`docs/loop-analysis.md`, the sampled class): "fast-varying" (the default), or
/// "sampled", where every held signal's delay is the sawtooth of its sample (the law's output,
/// with jitter, applied up to it late as the rollout applies it: its hold longer by the jitter);
/// then `margin` is the largest latency of the state loop (its delay from `margin` to
/// `margin + period` (+ the jitter), `period` required) or extra output delay of a filtered or observer loop (its own period) **with a
/// certificate of its own**: a constant, and the certificate says nothing of a shorter one (the
/// bisection assumes those certified form an interval only to find its end).
#[pyfunction]
#[pyo3(signature = (system, F, *, jitter=None, filtered=None, observer=None, upper=None, resolution=None, relative_margin=None, certificate=None, order=None, delay_class=None, period=None))]
#[allow(clippy::too_many_arguments)]
pub fn loop_margin(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    jitter: Option<&Bound<'_, PyAny>>,
    filtered: Option<&Bound<'_, PyAny>>,
    observer: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    resolution: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    delay_class: Option<&Bound<'_, PyAny>>,
    period: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let with_cert = or(certificate, false, |v| arg_bool(v, "certificate"))?;
    let upper = or(upper, 0.5, |v| arg_f64(v, "upper"))?;
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let rel = rel_of(relative_margin)?;
    let class = class_of(delay_class, period)?;
    let (build, kind) = loop_of(system, F, jitter, filtered, observer, class)?;
    let order = order_of(order, kind, &build(0.0)?)?;
    // at order 1 the whole search at the observer loops' settings: its order-1 solves take a third
    // of the time of the default's retries where a solve stops short, Jensen's half; measured on
    // the RIP state loops (balance, balance-dd, balance-dd-loop, ideal with dd) the same margins
    // to 0.1 ms but balance's, 2.9 ms against 3.0, in 2.5 to 3.4 s against 6 to 8.5
    let solvers = [if order == 1 { SolverSettings::analysis() } else { solver_for(kind) }; 2];
    interruptible(py, move || {
        let found = max_delay_order(|h| build(h).expect("checked"), upper, resolution, rel, solvers, order)?;
        Ok(match found {
            None => json!({"kind": kind, "delay_class": class.name(), "margin": null, "relative_margin": rel, "order": order}).to_string(),
            Some((h, c)) => {
                let abscissa = agreeing_spectrum(&build(h).expect("checked"), h)?;
                // the certificate's own order: Jensen's stands where order 1 adds nothing above it
                let mut out = json!({"kind": kind, "delay_class": class.name(), "margin": h, "relative_margin": rel, "margin_found": c.margin_found, "order": c.order,
                       "abscissa": abscissa, "upper": upper, "resolution": resolution, "reached_upper": h >= upper});
                if with_cert {
                    out["certificate"] = certificate_json(&c)?;
                }
                out.to_string()
            }
        })
    })
}

/// The spectral abscissae of a certified loop ([`spectral_check`]): the certificate covers every
/// constant delay within its bounds, so the spectrum must agree; an error (a bug to report) if not.
fn agreeing_spectrum(lp: &analysis::Loop, h: f64) -> crate::error::Result<[f64; 3]> {
    let abscissa = spectral_check(lp);
    // (the sampled class does not cover the constant delays: a sample-and-hold may be stable where
    // its longest delay held constant is not, so its abscissae are reported, not required)
    if !lp.is_sampled() && abscissa.iter().any(|a| !(*a < 0.0)) {
        return Err(Error::Solver(format!("the certificate at h = {h} disagrees with the spectrum (abscissa {abscissa:?}): a bug to report")));
    }
    Ok(abscissa)
}

/// Whether the loop of [`loop_margin`] with an extra output delay `h` (default 0) has a verified
/// certificate, as JSON: `certified`, and with one `margin_found` and the spectral `abscissa`.
/// One solve instead of a search. With `certificate=True` the certificate's matrices too
/// (`certificate`, what [`loop_verify`] checks); `order` as in [`loop_margin`].
#[pyfunction]
#[pyo3(signature = (system, F, *, jitter=None, filtered=None, observer=None, h=None, relative_margin=None, certificate=None, order=None, delay_class=None, period=None))]
#[allow(clippy::too_many_arguments)]
pub fn loop_certified(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    jitter: Option<&Bound<'_, PyAny>>,
    filtered: Option<&Bound<'_, PyAny>>,
    observer: Option<&Bound<'_, PyAny>>,
    h: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    delay_class: Option<&Bound<'_, PyAny>>,
    period: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let with_cert = or(certificate, false, |v| arg_bool(v, "certificate"))?;
    let h = h_of(h)?;
    let rel = rel_of(relative_margin)?;
    let class = class_of(delay_class, period)?;
    let (build, kind) = loop_of(system, F, jitter, filtered, observer, class)?;
    let lp = build(h)?;
    let order = order_of(order, kind, &lp)?;
    interruptible(py, move || {
        Ok(match certify_order(&lp, 0.0, rel, Goal::Feasible, solver_for(kind), order)? {
            None => json!({"kind": kind, "delay_class": class.name(), "h": h, "certified": false, "relative_margin": rel, "order": order}).to_string(),
            Some(c) => {
                let abscissa = agreeing_spectrum(&lp, h)?;
                let mut out = json!({"kind": kind, "delay_class": class.name(), "h": h, "certified": true, "relative_margin": rel, "margin_found": c.margin_found, "abscissa": abscissa, "order": order});
                if with_cert {
                    out["certificate"] = certificate_json(&c)?;
                }
                out.to_string()
            }
        })
    })
}

/// The solver's settings for a loop of `kind`: through an observer (LMIs of side 80 to 100, the
/// Kalman filter's) [`SolverSettings::analysis`], several times faster there; the smaller state
/// and filtered loops keep Clarabel's defaults (a solve of a fraction of a second; their margins
/// as they were).
fn solver_for(kind: &str) -> SolverSettings {
    if kind == "observer" { SolverSettings::analysis() } else { SolverSettings::default() }
}

/// `order` (0 or 1; None: 0), checked against the loop (order 1: at most
/// [`analysis::MAX_ORDER1_DELAYS`] delays from 0). The suite asks order 1 of the state loop,
/// where it certifies more (`riplmi.design.certificates.STATE_LOOP_ORDER`).
fn order_of(order: Option<&Bound<'_, PyAny>>, _kind: &str, lp: &analysis::Loop) -> PyResult<usize> {
    let order = or(order, 0, |v| arg_usize(v, "order"))?;
    if order > 1 {
        return Err(Error::invalid("order", "must be 0 (Jensen) or 1 (Wirtinger)").into());
    }
    let m = lp.delayed.iter().filter(|d| d.lower == 0.0).count();
    if order == 1 && m > analysis::MAX_ORDER1_DELAYS {
        return Err(Error::invalid("order", format!("1 (Wirtinger) takes at most {} loop delays from 0; this loop has {m} (order 0)", analysis::MAX_ORDER1_DELAYS)).into());
    }
    Ok(order)
}

/// `h` (None: 0), finite and `>= 0`.
fn h_of(h: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
    nonnegative_h(or(h, 0.0, |v| arg_f64(v, "h"))?)
}

fn nonnegative_h(h: f64) -> PyResult<f64> {
    if !(h.is_finite() && h >= 0.0) {
        return Err(Error::invalid("h", "must be finite and >= 0").into());
    }
    Ok(h)
}

fn certificate_json(c: &LoopCertificate) -> crate::error::Result<serde_json::Value> {
    serde_json::to_value(c).map_err(|e| Error::invalid("certificate", format!("cannot be written as JSON: {e}")))
}

/// Check a certificate returned by [`loop_certified`] or [`loop_margin`] (`certificate=True`; its
/// JSON text, or the parsed object) against the loop of the same arguments at the extra output
/// delay `h` (a margin's: `h = margin`): `Ψ` rebuilt from its matrices alone and checked by
/// eigenvalues at `relative_margin`, as every fresh certificate is. JSON with `verified` and
/// `margin_found` (the margin it holds with; null when it fails). A certificate whose shapes do
/// not fit the loop is an error naming the field. With `initial` (an envelope's start, as in
/// [`loop_envelope`]) also `level`, `V` at the constant history `z ≡ initial`, and `bounds`,
/// `√(level (P̂⁻¹)ᵢᵢ)` (`P̂ = P` at order 0), both from the matrices.
#[pyfunction]
#[pyo3(signature = (system, F, *, jitter=None, filtered=None, observer=None, h=None, relative_margin=None, certificate, initial=None, delay_class=None, period=None))]
#[allow(clippy::too_many_arguments)]
pub fn loop_verify(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    jitter: Option<&Bound<'_, PyAny>>,
    filtered: Option<&Bound<'_, PyAny>>,
    observer: Option<&Bound<'_, PyAny>>,
    h: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: &Bound<'_, PyAny>,
    initial: Option<&Bound<'_, PyAny>>,
    delay_class: Option<&Bound<'_, PyAny>>,
    period: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let h = h_of(h)?;
    let initial = opt(initial, |v| arg_vector(v, "initial"))?;
    let rel = rel_of(relative_margin)?;
    let text = if certificate.is_instance_of::<pyo3::types::PyString>() {
        arg_str(certificate, "certificate")?
    } else {
        py.import("json")?.call_method1("dumps", (certificate,)).map_err(|_| Error::invalid("certificate", "must be JSON text or an object json.dumps writes"))?.extract::<String>()?
    };
    let cert: LoopCertificate = serde_json::from_str(&text).map_err(|e| Error::invalid("certificate", format!("is not a loop certificate: {e}")))?;
    let class = class_of(delay_class, period)?;
    let (build, kind) = loop_of(system, F, jitter, filtered, observer, class)?;
    let lp = build(h)?;
    if initial.as_ref().is_some_and(|z| z.len() != lp.n() || !z.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid("initial", format!("must be {} finite numbers (the loop's state)", lp.n())).into());
    }
    interruptible(py, move || {
        let found = verify_stored(&lp, &cert, rel)?;
        let mut out = json!({"kind": kind, "delay_class": class.name(), "h": h, "relative_margin": rel, "verified": found.is_some(), "margin_found": found, "order": cert.order});
        if let Some(z0) = &initial {
            let c = cert.certificate(lp.n())?;
            let level = analysis::initial_level(&lp, &c, z0);
            let bounds: Vec<f64> = match crate::linalg::spd_inverse(&c.quadratic()) {
                Some(Pi) if level >= 0.0 => (0..lp.n()).map(|i| (level * Pi[(i, i)]).sqrt()).collect(),
                _ => vec![f64::INFINITY; lp.n()],
            };
            out["level"] = json!(level);
            out["bounds"] = json!(bounds);
        }
        Ok(out.to_string())
    })
}

/// The smallest ultimate bound on `|x_index|` that a certificate of `u = F x(t − h)`, `h ≤ h̄`
/// (with `jitter` as in [`loop_margin`]), gives under the bounded `disturbances` (`[(B, bound)]`, `‖w‖ ≤ bound` entering as `B w`),
/// over the decay rates `alphas`; JSON with `alpha`, `level` (`xᵀPx ≤ level`) and `bounds`
/// (`|x_i|` for every `i`), or `{"bound": null}` when no rate gives one. With `region` (radii,
/// `inf` for a free coordinate) also `region_fit`: the certificate whose ellipsoid sits deepest
/// inside the box (`ratio` = max `bound_i / r_i`, `inside` when ≤ 1: then the state that starts
/// with `V ≤ 1` never leaves the region, so the bound holds without assuming it), or null.
#[pyfunction]
#[pyo3(signature = (system, F, h, disturbances, *, jitter=None, index=None, alphas=None, region=None, relative_margin=None))]
pub fn loop_ultimate_bound(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    h: &Bound<'_, PyAny>,
    disturbances: &Bound<'_, PyAny>,
    jitter: Option<&Bound<'_, PyAny>>,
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
    let (positions, bound) = opt(jitter, |v| jitter_of(v, &sys))?.unwrap_or_default();
    let lp = sampled_gain_loop(&sys, &F, h, &positions, bound, dist)?;
    if index >= lp.n() {
        return Err(Error::invalid("index", format!("must be < {}", lp.n())).into());
    }
    if lp.disturbances.iter().all(|w| w.bound == 0.0) {
        return Err(Error::invalid("disturbances", "needs at least one with a bound > 0").into());
    }
    // (the radii are checked by certify, before its first solve)
    let solver = SolverSettings::default();
    interruptible(py, move || {
        // a decay rate only adds to the loop's LMI (2αP on x, the weights e^{−2αh} ≤ 1 on the
        // negative Jensen terms), so a loop with no certificate at α = 0 has none at any α: one
        // solve decides it instead of one per rate and goal
        if certify(&lp, 0.0, rel, Goal::Feasible, solver)?.is_none() {
            return Ok(json!({"bound": null, "alphas": alphas, "region_fit": null, "stable_certificate": false}).to_string());
        }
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

/// The envelope certificate of the loop of [`loop_certified`] (the state loop with `jitter`, or
/// through `filtered` or `observer`, at the extra output delay `h`), started at rest at `initial`
/// (the constant history `z ≡ initial`, `z` the loop's state: `x`, with the estimator's after it):
/// the certificate of `order` (0 Jensen, the default; 1 Wirtinger, its ellipsoid one of
/// `ζ = (z, ∫_{t−h̄}^t z)` in `P̂`) with `V ≤ 1` there whose ellipsoid `zᵀPz ≤ V(0)` sits deepest
/// inside the box `region` (radii, `inf` for a free coordinate). JSON with `certified`, `order`, and with
/// one `level` (`V(0)`, recomputed from the verified matrices), `bounds` (`√(V(0) (P̂⁻¹)ᵢᵢ)`, the
/// box the solution never leaves), `ratio` (max `bound_i / r_i`) and `inside` (`ratio ≤ 1`: the
/// solution from that start stays in the region, so a bound `L` verified there holds all along);
/// with `certificate=True` the matrices (what [`loop_verify`] checks, with `initial`).
#[pyfunction]
#[pyo3(signature = (system, F, h, initial, region, *, jitter=None, filtered=None, observer=None, relative_margin=None, certificate=None, order=None, delay_class=None, period=None))]
#[allow(clippy::too_many_arguments)]
pub fn loop_envelope(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    F: &Bound<'_, PyAny>,
    h: &Bound<'_, PyAny>,
    initial: &Bound<'_, PyAny>,
    region: &Bound<'_, PyAny>,
    jitter: Option<&Bound<'_, PyAny>>,
    filtered: Option<&Bound<'_, PyAny>>,
    observer: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    delay_class: Option<&Bound<'_, PyAny>>,
    period: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let with_cert = or(certificate, false, |v| arg_bool(v, "certificate"))?;
    // (required: a None is not the default 0 here)
    let h = nonnegative_h(arg_f64(h, "h")?)?;
    let initial = arg_vector(initial, "initial")?;
    let radii = arg_vector(region, "region")?;
    let rel = rel_of(relative_margin)?;
    let class = class_of(delay_class, period)?;
    let (build, kind) = loop_of(system, F, jitter, filtered, observer, class)?;
    let lp = build(h)?;
    let order = order_of(order, kind, &lp)?;
    // (the radii and the start are checked by certify, before its solve)
    interruptible(py, move || {
        let goal = Goal::Envelope { radii: radii.clone(), initial: initial.clone() };
        // Clarabel's defaults at order 0 and through an observer: through the Kalman filter the
        // analysis settings stop short of a verifiable point on the envelope's objective
        // (measured on balance's loop); at order 1 on the state loop the analysis settings, the
        // same certificates in half the time (balance's di, dd, dd-loop: 54.0, 58.5, 61.5 ms both
        // ways, their order-1 solves 4.5 s instead of 7.6 for di)
        let solver = if order == 1 && kind != "observer" { SolverSettings::analysis() } else { SolverSettings::default() };
        Ok(match certify_order(&lp, 0.0, rel, goal, solver, order)? {
            None => json!({"kind": kind, "delay_class": class.name(), "certified": false, "h": h, "relative_margin": rel, "order": order}).to_string(),
            Some(c) => {
                let abscissa = agreeing_spectrum(&lp, h)?;
                let ratio = c.bounds.iter().zip(&radii).filter(|(_, r)| r.is_finite()).map(|(b, r)| b / r).fold(0.0, f64::max);
                let mut out = json!({"kind": kind, "delay_class": class.name(), "certified": true, "h": h, "relative_margin": rel, "margin_found": c.margin_found, "order": c.order,
                                     "level": c.level, "bounds": c.bounds, "ratio": ratio, "inside": ratio <= 1.0, "abscissa": abscissa});
                if with_cert {
                    out["certificate"] = certificate_json(&c)?;
                }
                out.to_string()
            }
        })
    })
}

/// Spectral abscissa of `ẋ = (A + Df(0)) x + A1 x(t − τ) + BF x(t − h)` (the loop delay `h`).
#[pyfunction]
pub fn loop_abscissa(py: Python<'_>, system: &Bound<'_, PyAny>, F: &Bound<'_, PyAny>, h: &Bound<'_, PyAny>) -> PyResult<f64> {
    let system = arg_system(system, "system")?;
    let F = arg_matrix(F, "F")?;
    let h = arg_f64(h, "h")?;
    system.check_gain(&F)?;
    if !(h.is_finite() && h >= 0.0) {
        return Err(Error::invalid("h", "must be finite and >= 0").into());
    }
    let sys = system.clone();
    interruptible(py, move || {
        let a = crate::certificate::loop_abscissa(&sys, &F, h);
        crate::limits::check().map(|()| a)
    })
}

/// Spectral abscissa and rightmost roots of `ẋ = A0 x + A1 x(t − τ)`.
#[pyfunction]
#[pyo3(signature = (A0, A1, tau, *, nodes=None), text_signature = "(A0, A1, tau, *, nodes=24)")]
pub fn spectral_abscissa(py: Python<'_>, A0: &Bound<'_, PyAny>, A1: &Bound<'_, PyAny>, tau: &Bound<'_, PyAny>, nodes: Option<&Bound<'_, PyAny>>) -> PyResult<(f64, Vec<(f64, f64)>)> {
    let (A0, A1) = (arg_matrix(A0, "A0")?, arg_matrix(A1, "A1")?);
    let tau = arg_f64(tau, "tau")?;
    let nodes = or(nodes, spectrum::DEFAULT_NODES, |v| arg_usize(v, "nodes"))?;
    let term = [(A1, tau)];
    spectrum::check_input(&A0, &term, nodes)?;
    let [(A1, tau)] = term;
    let s = interruptible(py, move || spectrum::try_spectrum(&A0, &A1, tau, nodes))?;
    Ok((s.abscissa, s.roots.iter().map(|z| (z.re, z.im)).collect()))
}

/// Spectral abscissa of the linearised closed loop `ẋ = (A + BF + Df(0)) x + A1 x(t − τ)`.
#[pyfunction]
pub fn closed_loop_abscissa(py: Python<'_>, system: &Bound<'_, PyAny>, F: &Bound<'_, PyAny>) -> PyResult<f64> {
    let system = arg_system(system, "system")?;
    let F = arg_matrix(F, "F")?;
    system.check_gain(&F)?;
    let sys = system.clone();
    interruptible(py, move || {
        let a = crate::certificate::closed_loop_abscissa(&sys, &F);
        crate::limits::check().map(|()| a)
    })
}

/// Spectral abscissa and rightmost roots of `ẋ = A0 x + Σ Aₖ x(t − τₖ)`, `delayed = [(Aₖ, τₖ)]`.
#[pyfunction]
#[pyo3(signature = (A0, delayed, *, nodes=None), text_signature = "(A0, delayed, *, nodes=24)")]
pub fn spectral_abscissa_multi(py: Python<'_>, A0: &Bound<'_, PyAny>, delayed: &Bound<'_, PyAny>, nodes: Option<&Bound<'_, PyAny>>) -> PyResult<(f64, Vec<(f64, f64)>)> {
    let A0 = arg_matrix(A0, "A0")?;
    let items = arg_items(delayed, "delayed", None)?;
    if items.len() > 16 {
        return Err(Error::Limit { field: "delayed".into(), message: format!("{} delayed terms exceed the limit of 16", items.len()) }.into());
    }
    let terms = items
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let field = format!("delayed[{k}]");
            let t = arg_items(t, &field, Some(2))?;
            Ok((arg_matrix(&t[0], &format!("{field}[0]"))?, arg_f64(&t[1], &format!("{field}[1]"))?))
        })
        .collect::<PyResult<Vec<(DMatrix<f64>, f64)>>>()?;
    let nodes = or(nodes, spectrum::DEFAULT_NODES, |v| arg_usize(v, "nodes"))?;
    spectrum::check_input(&A0, &terms, nodes)?;
    let s = interruptible(py, move || spectrum::try_spectrum_multi(&A0, &terms, nodes))?;
    Ok((s.abscissa, s.roots.iter().map(|z| (z.re, z.im)).collect()))
}

/// `e^M` of a square matrix ([`crate::linalg::expm`]: scaling and squaring), as rows.
#[pyfunction]
pub fn expm(M: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<f64>>> {
    let M = arg_matrix(M, "M")?;
    if M.nrows() != M.ncols() || M.nrows() == 0 {
        return Err(Error::invalid("M", "must be a square matrix of side >= 1").into());
    }
    if !crate::linalg::all_finite(&M) {
        return Err(Error::NonFinite { field: "M".into() }.into());
    }
    Ok(crate::linalg::to_rows(&crate::linalg::expm(&M)))
}

/// The diagonal sector of sampled residuals ([`crate::lipschitz::diagonal_sector`]): the
/// squared weights `mᵢ = dᵢ²`, or None when the solver stops short.
#[pyfunction]
#[pyo3(signature = (x2, psi2, weights, floor))]
pub fn diagonal_sector(x2: &Bound<'_, PyAny>, psi2: &Bound<'_, PyAny>, weights: &Bound<'_, PyAny>, floor: &Bound<'_, PyAny>) -> PyResult<Option<Vec<f64>>> {
    let x2 = arg_matrix(x2, "x2")?;
    let (psi2, weights) = (arg_vector(psi2, "psi2")?, arg_vector(weights, "weights")?);
    let floor = arg_f64(floor, "floor")?;
    Ok(crate::lipschitz::diagonal_sector(&x2, &psi2, &weights, floor)?)
}

/// The matrix sector of sampled residuals ([`crate::lipschitz::matrix_sector`]): `M` (rows),
/// with `xᵀMx ≥ ‖ψ‖²` on every sample and `M ⪰ lower`, or None when the solver stops short.
#[pyfunction]
#[pyo3(signature = (x, psi2, weights, lower))]
pub fn matrix_sector(x: &Bound<'_, PyAny>, psi2: &Bound<'_, PyAny>, weights: &Bound<'_, PyAny>, lower: &Bound<'_, PyAny>) -> PyResult<Option<Vec<Vec<f64>>>> {
    let x = arg_matrix(x, "x")?;
    let (psi2, weights) = (arg_vector(psi2, "psi2")?, arg_vector(weights, "weights")?);
    let lower = arg_matrix(lower, "lower")?;
    Ok(crate::lipschitz::matrix_sector(&x, &psi2, &weights, &lower)?.map(|M| crate::linalg::to_rows(&M)))
}
