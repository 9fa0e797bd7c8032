//! Bindings of [`crate::analysis::classes`]: the certified delay window of a given delay system
//! `ẋ = A x + A_d x(t − h(t))` for a chosen delay class, beside its exact limit, and the check of
//! such a certificate from its matrices.
#![allow(non_snake_case)]

use pyo3::prelude::*;
use serde_json::{json, Value};

use super::args::{arg_f64, arg_matrix, arg_str, arg_usize, or};
use super::interruptible;
use crate::analysis::classes::{self, constant, legendre, multi, rate, sampled, wirtinger, DelayClass, DelaySystem, DelayTerm, MultiDelaySystem, DEFAULT_CLASS_MARGIN};
use crate::analysis::{max_delay, DEFAULT_ANALYSIS_MARGIN};
use crate::error::Error;
use crate::lmi::SolverSettings;

/// The longest delay or period a search may scan, seconds.
const MAX_UPPER: f64 = 1e4;

fn to_json<T: serde::Serialize>(c: &T) -> crate::error::Result<Value> {
    serde_json::to_value(c).map_err(|e| Error::invalid("certificate", format!("cannot be written as JSON: {e}")))
}

/// The certified delay window of `ẋ = A x + Ad x(t − h(t))` for `delay_class` (`constant` with
/// its Bessel–Legendre `order`, `fast-varying` and `rate-bounded` with `rate` (`ḣ ≤ rate < 1`)
/// each with `order` 0 (Jensen, the default) or 1 (Wirtinger),
/// `sampled`: every constant period,
/// `aperiodic`: every sequence of periods; the sampled classes read `x(t − h(t))` as the held
/// sample `x(t_k)`), searched up to `upper` seconds to `resolution` (relative to the exact
/// limit; absolute seconds for `fast-varying`), as JSON: `class`, `order`, `exact` (the
/// independent limit: `[lo, hi]` of stable constant delays, or the first unstable period;
/// for `fast-varying` the constant-delay one, an upper bound), `certified` (`[lower, upper]`, or
/// null), `relative_margin`, `margin_found`, and with `certificate=True` the matrices.
/// A certificate argument as JSON text: the text itself, or the object `json.dumps` writes.
fn certificate_text(py: Python<'_>, certificate: &Bound<'_, PyAny>) -> PyResult<String> {
    if certificate.is_instance_of::<pyo3::types::PyString>() {
        return Ok(arg_str(certificate, "certificate")?);
    }
    let dumped = py.import("json")?.call_method1("dumps", (certificate,));
    Ok(dumped.map_err(|_| Error::invalid("certificate", "must be JSON text or an object json.dumps writes"))?.extract::<String>()?)
}

/// The `order` a certificate's JSON object states: `Some(0)` where it states none (the order-0
/// certificates of the rate-bounded class carry no order), `None` where it states another value
/// than a count or is no object (the typed parse that follows then names the field).
fn certificate_order(text: &str) -> Option<u64> {
    match serde_json::from_str::<Value>(text).ok()?.get("order") {
        None => Some(0),
        Some(v) => v.as_u64(),
    }
}

/// A stored certificate of the fast-varying class: its window and the loop certificate.
#[derive(serde::Deserialize)]
struct StoredFastVarying {
    #[serde(default)]
    lower: f64,
    upper: f64,
    #[serde(rename = "loop")]
    lp: crate::analysis::LoopCertificate,
}

/// Read a stored fast-varying certificate (`bad` words a parse error) and check its window.
fn stored_fast_varying(text: &str, bad: &dyn Fn(serde_json::Error) -> Error) -> crate::error::Result<StoredFastVarying> {
    let c: StoredFastVarying = serde_json::from_str(text).map_err(bad)?;
    if !(c.lower.is_finite() && c.lower >= 0.0) {
        return Err(Error::invalid("certificate.lower", "must be finite and >= 0"));
    }
    if !(c.upper.is_finite() && c.upper >= c.lower) {
        return Err(Error::invalid("certificate.upper", "must be finite and >= lower"));
    }
    Ok(c)
}

#[pyfunction]
#[pyo3(signature = (A, Ad, *, delay_class=None, order=None, rate=None, lower=None, upper=None, resolution=None, cells=None, relative_margin=None, certificate=None))]
#[allow(clippy::too_many_arguments)]
pub fn delay_margin(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    Ad: &Bound<'_, PyAny>,
    delay_class: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    rate: Option<&Bound<'_, PyAny>>,
    lower: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    resolution: Option<&Bound<'_, PyAny>>,
    cells: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let sys = DelaySystem::new(arg_matrix(A, "A")?, arg_matrix(Ad, "Ad")?)?;
    let name = or(delay_class, "constant".to_string(), |v| arg_str(v, "delay_class"))?;
    let default_order = if name == "constant" { 2 } else { 0 };
    let order = or(order, default_order, |v| arg_usize(v, "order"))?;
    let class = DelayClass::parse(&name, order)?;
    let rate = match rate {
        None if class == DelayClass::RateBounded => return Err(Error::invalid("rate", "the rate-bounded class needs the bound on the delay's rate").into()),
        None => None,
        Some(_) if class != DelayClass::RateBounded => return Err(Error::invalid("rate", "applies to the rate-bounded class only").into()),
        Some(v) => Some(arg_f64(v, "rate")?),
    };
    let lower = or(lower, 0.0, |v| arg_f64(v, "lower"))?;
    let upper = or(upper, 10.0, |v| arg_f64(v, "upper"))?;
    if !(upper.is_finite() && upper > 0.0 && upper <= MAX_UPPER) {
        return Err(Error::invalid("upper", format!("must be finite, > 0 and at most {MAX_UPPER} s")).into());
    }
    if !(lower.is_finite() && lower >= 0.0 && lower < upper) {
        return Err(Error::invalid("lower", "must be finite, >= 0 and below upper").into());
    }
    if lower > 0.0 && !matches!(class, DelayClass::Sampled | DelayClass::Aperiodic | DelayClass::FastVarying) {
        return Err(Error::invalid("lower", "applies to the sampled and fast-varying classes (the constant class finds its window's lower end)").into());
    }
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let cells = or(cells, 64, |v| arg_usize(v, "cells"))?;
    let default_rel = if class == DelayClass::FastVarying { DEFAULT_ANALYSIS_MARGIN } else { DEFAULT_CLASS_MARGIN };
    let rel = or(relative_margin, default_rel, |v| arg_f64(v, "relative_margin"))?;
    let with_cert = or(certificate, false, |v| super::args::arg_bool(v, "certificate"))?;
    let solver = SolverSettings::default();
    interruptible(py, move || {
        let mut out = json!({"class": class.name(), "order": order, "rate": rate, "relative_margin": rel, "upper": upper, "resolution": resolution});
        match class {
            DelayClass::Constant { order } => {
                let (exact, c) = constant::max_window(&sys, order, upper, resolution, rel, solver)?;
                out["exact"] = json!(exact.map(|(a, b)| [a, b]));
                out["certified"] = json!(c.as_ref().map(|c| [c.lower, c.upper]));
                out["margin_found"] = json!(c.as_ref().map(|c| c.margin_found));
                if let (true, Some(c)) = (with_cert, &c) {
                    out["certificate"] = to_json(c)?;
                }
            }
            DelayClass::FastVarying if order >= 2 => {
                if lower > 0.0 {
                    return Err(Error::invalid("lower", "the fast-varying class at orders 1 and up takes delays from 0 (an interval delay: order 0)"));
                }
                let (exact, c) = legendre::max_delay(&sys, order, upper, resolution, rel, solver)?;
                out["exact"] = json!(exact.map(|(a, b)| [a, b]));
                out["certified"] = json!(c.as_ref().map(|c| [0.0, c.upper]));
                out["margin_found"] = json!(c.as_ref().map(|c| c.margin_found));
                if let (true, Some(c)) = (with_cert, &c) {
                    out["certificate"] = to_json(c)?;
                }
            }
            DelayClass::FastVarying if order == 1 => {
                if lower > 0.0 {
                    return Err(Error::invalid("lower", "the fast-varying class at order 1 takes delays from 0 (an interval delay: order 0)"));
                }
                let (exact, c) = wirtinger::max_delay(&sys, upper, resolution, rel, solver)?;
                out["exact"] = json!(exact.map(|(a, b)| [a, b]));
                out["certified"] = json!(c.as_ref().map(|c| [0.0, c.upper]));
                out["margin_found"] = json!(c.as_ref().map(|c| c.margin_found));
                if let (true, Some(c)) = (with_cert, &c) {
                    out["certificate"] = to_json(c)?;
                }
            }
            DelayClass::FastVarying => {
                let exact = constant::exact_constant_window(&sys, upper)?;
                out["exact"] = json!(exact.map(|(a, b)| [a, b]));
                // h(t) in [lower, lower + h], h searched from 0
                let span = upper - lower;
                let found = max_delay(|h| classes::fast_varying_loop(&sys, lower, lower + h), span, resolution.max(1e-9) * exact.map_or(upper, |e| e.1).min(span), rel, solver)?;
                out["lower"] = json!(lower);
                out["certified"] = json!(found.as_ref().map(|(h, _)| [lower, lower + *h]));
                out["margin_found"] = json!(found.as_ref().map(|(_, c)| c.margin_found));
                if let (true, Some((h, c))) = (with_cert, &found) {
                    out["certificate"] = json!({"lower": lower, "upper": lower + h, "loop": to_json(c)?});
                }
            }
            DelayClass::RateBounded => {
                // the search of the order: (bound, margin found, the certificate as JSON when asked)
                let mu = rate.unwrap_or(0.0);
                let found = |upper: f64, margin: f64, c: crate::error::Result<Value>| c.map(|c| (upper, margin, c));
                let (exact, c) = if order >= 2 {
                    let (e, c) = legendre::max_delay_rate(&sys, order, mu, upper, resolution, rel, solver)?;
                    (e, c.map(|c| found(c.upper, c.margin_found, if with_cert { to_json(&c) } else { Ok(Value::Null) })).transpose()?)
                } else if order == 1 {
                    let (e, c) = rate::max_delay_wirtinger(&sys, mu, upper, resolution, rel, solver)?;
                    (e, c.map(|c| found(c.upper, c.margin_found, if with_cert { to_json(&c) } else { Ok(Value::Null) })).transpose()?)
                } else {
                    let (e, c) = rate::max_delay(&sys, mu, upper, resolution, rel, solver)?;
                    (e, c.map(|c| found(c.upper, c.margin_found, if with_cert { to_json(&c) } else { Ok(Value::Null) })).transpose()?)
                };
                out["exact"] = json!(exact.map(|(a, b)| [a, b]));
                out["certified"] = json!(c.as_ref().map(|c| [0.0, c.0]));
                out["margin_found"] = json!(c.as_ref().map(|c| c.1));
                if let (true, Some(c)) = (with_cert, c) {
                    out["certificate"] = c.2;
                }
            }
            DelayClass::Sampled | DelayClass::Aperiodic => {
                let ap = class == DelayClass::Aperiodic;
                let (exact, c) = sampled::max_period(&sys, ap, lower, upper, resolution, cells, rel, solver)?;
                out["exact"] = json!(exact);
                out["lower"] = json!(lower);
                out["cells"] = json!(cells);
                out["certified"] = json!(c.as_ref().map(|c| [c.lower, c.upper]));
                out["margin_found"] = json!(c.as_ref().map(|c| c.margin_found));
                if let (true, Some(c)) = (with_cert, &c) {
                    out["certificate"] = to_json(c)?;
                }
            }
        }
        Ok(out.to_string())
    })
}

/// Check a certificate of [`delay_margin`] (`certificate=True`; JSON text or the parsed object)
/// against `ẋ = A x + Ad x(t − h(t))` for its class: the inequalities rebuilt from its matrices
/// alone and checked by eigenvalues. JSON with `verified`, `certified` (its window) and
/// `margin_found` (null when it fails). Shapes that do not fit the system are an error naming
/// the field.
#[pyfunction]
#[pyo3(signature = (A, Ad, certificate, *, delay_class))]
pub fn delay_verify(py: Python<'_>, A: &Bound<'_, PyAny>, Ad: &Bound<'_, PyAny>, certificate: &Bound<'_, PyAny>, delay_class: &Bound<'_, PyAny>) -> PyResult<String> {
    let sys = DelaySystem::new(arg_matrix(A, "A")?, arg_matrix(Ad, "Ad")?)?;
    let name = arg_str(delay_class, "delay_class")?;
    let text = certificate_text(py, certificate)?;
    interruptible(py, move || {
        let bad = |e: serde_json::Error| Error::invalid("certificate", format!("is not a {name} certificate: {e}"));
        let (found, window) = match name.as_str() {
            "constant" => {
                let c: constant::ConstantCertificate = serde_json::from_str(&text).map_err(bad)?;
                (constant::verify(&sys, &c)?, [c.lower, c.upper])
            }
            "rate-bounded" if text.contains("\"Q0\"") => {
                let c: legendre::LegendreCertificate = serde_json::from_str(&text).map_err(bad)?;
                if c.rate.is_none() {
                    return Err(Error::invalid("certificate.rate", "is missing: a rate-bounded certificate carries its rate"));
                }
                (legendre::verify(&sys, &c)?, [0.0, c.upper])
            }
            "rate-bounded" if certificate_order(&text) != Some(0) => {
                let c: rate::RateWirtingerCertificate = serde_json::from_str(&text).map_err(bad)?;
                (rate::verify_wirtinger(&sys, &c)?, [0.0, c.upper])
            }
            "rate-bounded" => {
                let c: rate::RateCertificate = serde_json::from_str(&text).map_err(bad)?;
                (rate::verify(&sys, &c)?, [0.0, c.upper])
            }
            "sampled" | "aperiodic" => {
                let c: sampled::SampledCertificate = serde_json::from_str(&text).map_err(bad)?;
                if c.aperiodic != (name == "aperiodic") {
                    return Err(Error::invalid("certificate.aperiodic", format!("does not match the class {name}")));
                }
                (sampled::verify(&sys, &c)?, [c.lower, c.upper])
            }
            "fast-varying" if text.contains("\"Q0\"") => {
                let c: legendre::LegendreCertificate = serde_json::from_str(&text).map_err(bad)?;
                if c.rate.is_some() {
                    return Err(Error::invalid("certificate.rate", "a rate-bounded certificate is not one of the fast-varying class"));
                }
                (legendre::verify(&sys, &c)?, [0.0, c.upper])
            }
            "fast-varying" if !text.contains("\"loop\"") => {
                let c: wirtinger::WirtingerCertificate = serde_json::from_str(&text).map_err(bad)?;
                (wirtinger::verify(&sys, &c)?, [0.0, c.upper])
            }
            "fast-varying" => {
                let c = stored_fast_varying(&text, &bad)?;
                let lp = classes::fast_varying_loop(&sys, c.lower, c.upper);
                (crate::analysis::verify_stored(&lp, &c.lp, c.lp.relative_margin)?, [c.lower, c.upper])
            }
            _ => return Err(Error::Unknown { field: "delay_class".into(), what: "delay class".into(), name: name.clone(), known: "constant, fast-varying, rate-bounded, sampled, aperiodic".into() }),
        };
        Ok(json!({"class": name, "verified": found.is_some(), "certified": window, "margin_found": found}).to_string())
    })
}

/// The delayed terms of a several-delay system: a list of dicts with `Ad` and either `ratio`
/// (to the common scale `h`) or `delay` (fixed seconds); each error names `delayed[i].KEY`.
fn arg_delayed(v: &Bound<'_, PyAny>) -> PyResult<Vec<DelayTerm>> {
    let items = super::args::arg_items(v, "delayed", None)?;
    let mut out = Vec::with_capacity(items.len());
    for (i, it) in items.iter().enumerate() {
        let field = format!("delayed[{i}]");
        let d = it.cast::<pyo3::types::PyDict>().map_err(|_| Error::invalid(field.clone(), "must be a table with Ad and ratio or delay"))?;
        for k in d.keys() {
            let k: String = k.extract().unwrap_or_default();
            if !matches!(k.as_str(), "Ad" | "ratio" | "delay") {
                return Err(Error::invalid(format!("{field}.{k}"), "not a key of a delayed term (known: Ad, delay, ratio)").into());
            }
        }
        let Some(Ad) = d.get_item("Ad")? else { return Err(Error::invalid(format!("{field}.Ad"), "missing").into()) };
        let Ad = arg_matrix(&Ad, &format!("{field}.Ad"))?;
        let ratio = match d.get_item("ratio")? {
            Some(r) => arg_f64(&r, &format!("{field}.ratio"))?,
            None => 0.0,
        };
        let fixed = match d.get_item("delay")? {
            Some(r) => arg_f64(&r, &format!("{field}.delay"))?,
            None => 0.0,
        };
        out.push(DelayTerm { Ad, ratio, fixed });
    }
    Ok(out)
}

/// The certified window of the common scale `h` of `ẋ = A x + Σᵢ A_i x(t − h_i)` (`delayed`: a
/// list of `{"Ad": …, "ratio": r}` with `h_i = r h`, or `{"Ad": …, "delay": d}` held at `d`
/// seconds) for `delay_class` `constant` (ratios only; the Bessel–Legendre `order`, default 2) or
/// `fast-varying` (Jensen, order 0; `lower` the common scale's lower end), searched up to
/// `upper`, as JSON with the keys of [`delay_margin`]; `exact` is the window of stable constant
/// scales, from the multi-delay spectrum. The other classes are refused naming `delay_class`.
#[pyfunction]
#[pyo3(signature = (A, delayed, *, delay_class=None, order=None, lower=None, upper=None, resolution=None, relative_margin=None, certificate=None))]
#[allow(clippy::too_many_arguments)]
pub fn multi_delay_margin(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    delayed: &Bound<'_, PyAny>,
    delay_class: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    lower: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    resolution: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    certificate: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let sys = MultiDelaySystem::new(arg_matrix(A, "A")?, arg_delayed(delayed)?)?;
    let name = or(delay_class, "constant".to_string(), |v| arg_str(v, "delay_class"))?;
    let default_order = if name == "constant" { 2 } else { 0 };
    let order = or(order, default_order, |v| arg_usize(v, "order"))?;
    let class = DelayClass::parse(&name, order)?;
    match class {
        DelayClass::Constant { .. } => multi::require_ratios(&sys)?,
        DelayClass::FastVarying if order >= 1 => {
            return Err(Error::invalid("order", "the fast-varying class of several delayed terms is certified at order 0 (Jensen) only").into());
        }
        DelayClass::FastVarying => {}
        _ => return Err(several_refused(&name).into()),
    }
    let lower = or(lower, 0.0, |v| arg_f64(v, "lower"))?;
    let upper = or(upper, 10.0, |v| arg_f64(v, "upper"))?;
    if !(upper.is_finite() && upper > 0.0 && upper <= MAX_UPPER) {
        return Err(Error::invalid("upper", format!("must be finite, > 0 and at most {MAX_UPPER} s")).into());
    }
    if !(lower.is_finite() && lower >= 0.0 && lower < upper) {
        return Err(Error::invalid("lower", "must be finite, >= 0 and below upper").into());
    }
    if lower > 0.0 && class != DelayClass::FastVarying {
        return Err(Error::invalid("lower", "applies to the fast-varying class (the constant class finds its window's lower end)").into());
    }
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let default_rel = if class == DelayClass::FastVarying { DEFAULT_ANALYSIS_MARGIN } else { DEFAULT_CLASS_MARGIN };
    let rel = or(relative_margin, default_rel, |v| arg_f64(v, "relative_margin"))?;
    let with_cert = or(certificate, false, |v| super::args::arg_bool(v, "certificate"))?;
    let solver = SolverSettings::default();
    interruptible(py, move || {
        let mut out = json!({"class": class.name(), "order": order, "rate": null, "relative_margin": rel, "upper": upper, "resolution": resolution, "delayed": sys.terms.len()});
        if let DelayClass::Constant { order } = class {
            let (exact, c) = multi::max_window(&sys, order, upper, resolution, rel, solver)?;
            out["exact"] = json!(exact.map(|(a, b)| [a, b]));
            out["certified"] = json!(c.as_ref().map(|c| [c.lower, c.upper]));
            out["margin_found"] = json!(c.as_ref().map(|c| c.margin_found));
            if let (true, Some(c)) = (with_cert, &c) {
                out["certificate"] = to_json(c)?;
            }
        } else {
            if !(resolution.is_finite() && resolution > 0.0 && resolution < 0.5) {
                return Err(Error::invalid("resolution", "must be finite, > 0 and < 0.5 (relative)"));
            }
            let exact = multi::exact_window(&sys, upper)?;
            out["exact"] = json!(exact.map(|(a, b)| [a, b]));
            let span = upper - lower;
            let found = max_delay(|h| multi::fast_varying_loop(&sys, lower, lower + h), span, resolution.max(1e-9) * exact.map_or(upper, |e| e.1).min(span), rel, solver)?;
            out["lower"] = json!(lower);
            out["certified"] = json!(found.as_ref().map(|(h, _)| [lower, lower + *h]));
            out["margin_found"] = json!(found.as_ref().map(|(_, c)| c.margin_found));
            if let (true, Some((h, c))) = (with_cert, &found) {
                out["certificate"] = json!({"lower": lower, "upper": lower + h, "loop": to_json(c)?});
            }
        }
        Ok(out.to_string())
    })
}

/// The error of a class that takes one delayed term.
fn several_refused(name: &str) -> Error {
    Error::invalid("delay_class", format!("the {name} class takes one delayed term (a system with several is certified in the constant and fast-varying classes)"))
}

/// Check a certificate of [`multi_delay_margin`] (`certificate=True`; JSON text or the parsed
/// object) against `ẋ = A x + Σᵢ A_i x(t − h_i)`: the inequalities rebuilt from its matrices
/// alone (the segments and the loop from the system, not from the certificate) and checked by
/// eigenvalues. JSON with `verified`, `certified` and `margin_found`, as [`delay_verify`].
#[pyfunction]
#[pyo3(signature = (A, delayed, certificate, *, delay_class))]
pub fn multi_delay_verify(py: Python<'_>, A: &Bound<'_, PyAny>, delayed: &Bound<'_, PyAny>, certificate: &Bound<'_, PyAny>, delay_class: &Bound<'_, PyAny>) -> PyResult<String> {
    let sys = MultiDelaySystem::new(arg_matrix(A, "A")?, arg_delayed(delayed)?)?;
    let name = arg_str(delay_class, "delay_class")?;
    let text = certificate_text(py, certificate)?;
    interruptible(py, move || {
        let bad = |e: serde_json::Error| Error::invalid("certificate", format!("is not a {name} certificate of several delays: {e}"));
        let (found, window) = match name.as_str() {
            "constant" => {
                let c: multi::MultiConstantCertificate = serde_json::from_str(&text).map_err(bad)?;
                (multi::verify(&sys, &c)?, [c.lower, c.upper])
            }
            "fast-varying" => {
                let c = stored_fast_varying(&text, &bad)?;
                let lp = multi::fast_varying_loop(&sys, c.lower, c.upper);
                (crate::analysis::verify_stored(&lp, &c.lp, c.lp.relative_margin)?, [c.lower, c.upper])
            }
            "rate-bounded" | "sampled" | "aperiodic" => return Err(several_refused(&name)),
            _ => return Err(Error::Unknown { field: "delay_class".into(), what: "delay class".into(), name: name.clone(), known: "constant, fast-varying, rate-bounded, sampled, aperiodic".into() }),
        };
        Ok(json!({"class": name, "verified": found.is_some(), "certified": window, "margin_found": found}).to_string())
    })
}
