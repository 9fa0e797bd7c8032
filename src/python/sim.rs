//! Bindings of the simulation stage: [`crate::dde`] (`simulate`, the fixed-step integrator of the
//! time-delay system under its controller, returning the [`crate::trajectory`] it records) and
//! [`crate::metrics`] (`control_quality`).
#![allow(non_snake_case)]

use nalgebra::DVector;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;

use super::args::{self, *};
use super::interruptible;
use crate::error::Error;

/// Simulate `system` under `u = sat(F x − feedforward)` (see the crate's `dde` module).
/// Returns `(time, states, inputs, outputs, lyapunov or None, summary JSON)`.
#[pyfunction]
#[pyo3(signature = (system, F, feedforward, x0, *, dt, t_end, history=None, uncertainty=None, omega_a=None, omega_b=None, sgn_smoothing=None, divergence_bound=None, record_every=None, saturation=None, P=None, P1=None, R=None),
       text_signature = "(system, F, feedforward, x0, *, dt, t_end, history=None, uncertainty=True, omega_a=3.0, omega_b=2.0, sgn_smoothing=None, divergence_bound=1e6, record_every=1, saturation=None, P=None, P1=None, R=None)")]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn simulate<'py>(
    py: Python<'py>,
    system: &Bound<'py, PyAny>,
    F: &Bound<'py, PyAny>,
    feedforward: &Bound<'py, PyAny>,
    x0: &Bound<'py, PyAny>,
    dt: &Bound<'py, PyAny>,
    t_end: &Bound<'py, PyAny>,
    history: Option<&Bound<'py, PyAny>>,
    uncertainty: Option<&Bound<'py, PyAny>>,
    omega_a: Option<&Bound<'py, PyAny>>,
    omega_b: Option<&Bound<'py, PyAny>>,
    sgn_smoothing: Option<&Bound<'py, PyAny>>,
    divergence_bound: Option<&Bound<'py, PyAny>>,
    record_every: Option<&Bound<'py, PyAny>>,
    saturation: Option<&Bound<'py, PyAny>>,
    P: Option<&Bound<'py, PyAny>>,
    P1: Option<&Bound<'py, PyAny>>,
    R: Option<&Bound<'py, PyAny>>,
) -> PyResult<(
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Option<Bound<'py, PyArray1<f64>>>,
    String,
)> {
    let system = arg_system(system, "system")?;
    let F = arg_matrix(F, "F")?;
    let ff = DVector::from_vec(arg_vector(feedforward, "feedforward")?);
    let x0 = arg_vector(x0, "x0")?;
    let dt = arg_f64(dt, "dt")?;
    let t_end = arg_f64(t_end, "t_end")?;
    let history = opt(history, |v| arg_matrix(v, "history"))?;
    let uncertainty = or(uncertainty, true, |v| arg_bool(v, "uncertainty"))?;
    let omega_a = or(omega_a, 3.0, |v| arg_f64(v, "omega_a"))?;
    let omega_b = or(omega_b, 2.0, |v| arg_f64(v, "omega_b"))?;
    let sgn_smoothing = arg_opt_f64(sgn_smoothing, "sgn_smoothing")?;
    let divergence_bound = or(divergence_bound, 1e6, |v| arg_f64(v, "divergence_bound"))?;
    let record_every = or(record_every, 1, |v| arg_usize(v, "record_every"))?;
    let saturation = arg_opt_f64(saturation, "saturation")?;
    let P = opt(P, |v| arg_matrix(v, "P"))?;
    let P1 = opt(P1, |v| arg_matrix(v, "P1"))?;
    let R = opt(R, |v| arg_matrix(v, "R"))?;
    if let Some(e) = sgn_smoothing {
        if !(e.is_finite() && e > 0.0) {
            return Err(Error::invalid("sgn_smoothing", "must be finite and > 0").into());
        }
    }
    let ctrl = crate::controller::Controller::new(F, ff, saturation)?;
    let settings = crate::dde::SimSettings {
        dt,
        t_end,
        x0,
        history,
        uncertainty,
        omega_a,
        omega_b,
        sgn_smoothing,
        divergence_bound,
        record_every,
    };
    let functional = match (P, P1) {
        (Some(P), Some(P1)) => Some(crate::dde::Functional { P, P1, R }),
        (None, None) => None,
        (P, _) => return Err(Error::invalid(if P.is_some() { "P1" } else { "P" }, "give P and P1 together").into()),
    };
    if let Some(f) = &functional {
        let n = system.nstates();
        for (name, M) in [("P", Some(&f.P)), ("P1", Some(&f.P1)), ("R", f.R.as_ref())] {
            if let Some(M) = M {
                if M.shape() != (n, n) {
                    return Err(Error::Dimension { field: name.into(), expected: format!("{n} x {n}"), got: format!("{} x {}", M.nrows(), M.ncols()) }.into());
                }
            }
        }
    }
    let sys = system.clone();
    let tr = interruptible(py, move || crate::dde::simulate(&sys, &ctrl, &settings, functional.as_ref()))?;
    let N = tr.len();
    let arr = |v: &[f64], cols: usize| -> Bound<'py, PyArray2<f64>> {
        Array2::from_shape_vec((N, cols), v.to_vec()).unwrap_or_else(|_| Array2::zeros((N, cols))).into_pyarray(py)
    };
    let summary = serde_json::to_string(&tr.summary()).unwrap_or_default();
    Ok((
        Array1::from_vec(tr.time.clone()).into_pyarray(py),
        arr(&tr.states, tr.nstates),
        arr(&tr.inputs, tr.ninputs),
        arr(&tr.outputs, tr.noutputs),
        tr.lyapunov.as_ref().map(|l| Array1::from_vec(l.clone()).into_pyarray(py)),
        summary,
    ))
}

/// Control-quality figures of `u` (`(N, m)`) at `time` over `t >= transient`, as JSON.
#[pyfunction]
#[pyo3(signature = (time, u, *, transient, u_max=None, window=None), text_signature = "(time, u, *, transient, u_max=None, window=0.05)")]
pub fn control_quality(time: &Bound<'_, PyAny>, u: &Bound<'_, PyAny>, transient: &Bound<'_, PyAny>, u_max: Option<&Bound<'_, PyAny>>, window: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
    let t = arg_vector(time, "time")?;
    let u = arg_array2(u, "u")?;
    let transient = arg_f64(transient, "transient")?;
    let u_max = arg_opt_f64(u_max, "u_max")?;
    let window = or(window, crate::metrics::HF_WINDOW, |v| arg_f64(v, "window"))?;
    let u = u.try_readonly().map_err(|e| args::borrow_error(e, "u", "an array written"))?;
    let shape = u.as_array().shape().to_vec();
    if shape[0] != t.len() {
        return Err(Error::Dimension { field: "u".into(), expected: format!("{} rows (one per time)", t.len()), got: format!("{}", shape[0]) }.into());
    }
    let us: Vec<f64> = u.as_array().iter().copied().collect();
    let q = crate::metrics::control_quality(&t, &us, shape[1], transient, u_max, window)?;
    Ok(serde_json::to_string(&q).unwrap_or_default())
}
