//! PyO3 bindings: the compiled module `riplmi._native`.
//!
//! Wrapper classes hold an `inner` Rust value; every Rust [`Error`] becomes `RiplmiError`, a
//! subclass of `ValueError`; long solves release the GIL.
//!
//! One file an area, as the crate's stages: `design.rs` (systems, synthesis, gain files, the
//! paper's matrices), `analysis.rs` (loop margins, loop certificates, ultimate bounds, spectral
//! abscissae), `controller.rs` (the loop controller and its estimators), `rollout.rs` (the native
//! MuJoCo rollout engine), `sim.rs` (the DDE integrator, control-quality metrics); every argument
//! is converted in `args.rs`. This file holds what they share (the error, cancellation and the
//! GIL-free runner, array conversion) and the module's registration, where every name of
//! `riplmi._native` is listed.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

mod analysis;
mod args;
mod classes;
mod controller;
mod design;
mod rollout;
mod sim;

use crate::error::Error;
use args::*;

pub use controller::{PyController, PyEstimator};
pub use design::{synthesis_json, PySynthesis, PySystem};
pub use rollout::PyRollout;

create_exception!(
    riplmi._native,
    RiplmiError,
    PyValueError,
    "Bad input to riplmi (a subclass of ValueError)."
);

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Interrupted => pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted"),
            e => RiplmiError::new_err(e.to_string()),
        }
    }
}

/// Set by [`cancel`]: every interruptible call in the process stops at its next check.
static CANCEL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Ask every interruptible native call in the process to stop (`on=True`) or let them run again
/// (`on=False`). Signals reach only Python's main thread: a caller that runs native work on
/// another thread (`riplmi.loop.engine.Batch`) cancels it this way when the main thread is
/// interrupted, and joins it before the interpreter exits.
#[pyfunction]
fn cancel(on: &Bound<'_, PyAny>) -> PyResult<()> {
    let on = arg_bool(on, "on")?;
    CANCEL.store(on, std::sync::atomic::Ordering::SeqCst);
    Ok(())
}

/// Run `f` with the GIL released and Python's signal handlers asked between chunks of the work
/// (every [`crate::limits::POLL`] at most): Ctrl-C (and SIGTERM, where the caller maps it to
/// KeyboardInterrupt) stops it within a fraction of a second with the handler's exception.
fn interruptible<T: Send>(py: Python<'_>, f: impl FnOnce() -> crate::Result<T> + Send) -> PyResult<T> {
    use std::sync::{Arc, Mutex};
    let pending: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
    let slot = pending.clone();
    let out = py.detach(move || {
        let hook = move || {
            // a cancel request (another thread's Ctrl-C, see `cancel`) stops the work without
            // touching the interpreter
            if CANCEL.load(std::sync::atomic::Ordering::SeqCst) {
                return true;
            }
            Python::attach(|py| match py.check_signals() {
                Ok(()) => false,
                Err(e) => {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(e);
                    }
                    true
                }
            })
        };
        crate::limits::with_hook(hook, f).0
    });
    if let Some(e) = pending.lock().ok().and_then(|mut s| s.take()) {
        return Err(e);
    }
    out.map_err(Into::into)
}

fn to_py2<'py>(py: Python<'py>, M: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((M.nrows(), M.ncols()), |(i, j)| M[(i, j)]).into_pyarray(py)
}

fn to_py1<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_iter(v.iter().copied()).into_pyarray(py)
}

/// The refusal of a class that Python code does not construct directly (`how`: what makes one).
fn no_constructor(class: &str, how: &str) -> PyErr {
    Error::invalid(class, format!("is not constructed directly: {how}")).into()
}

/// A limit of `riplmi::limits` by name (`MAX_STEPS`, ...), after `RIPLMI_<NAME>` overrides.
#[pyfunction]
fn limit(name: &Bound<'_, PyAny>) -> PyResult<usize> {
    use crate::limits as l;
    let name = arg_str(name, "name")?;
    let default = match name.as_str() {
        "MAX_STEPS" => l::MAX_STEPS,
        "MAX_STATES" => l::MAX_STATES,
        "MAX_INPUTS" => l::MAX_INPUTS,
        "MAX_SYNTH_STATES" => l::MAX_SYNTH_STATES,
        "MAX_SPECTRUM_SIDE" => l::MAX_SPECTRUM_SIDE,
        "MAX_LIPSCHITZ_SAMPLES" => l::MAX_LIPSCHITZ_SAMPLES,
        "MAX_DELAY_STEPS" => l::MAX_DELAY_STEPS,
        "MAX_BUFFER_VALUES" => l::MAX_BUFFER_VALUES,
        "MAX_FILE_BYTES" => l::MAX_FILE_BYTES,
        _ => return Err(Error::Unknown { field: "limit".into(), what: "limit".into(), name, known: "MAX_STEPS, MAX_STATES, ...".into() }.into()),
    };
    Ok(l::limit(&name, default)?)
}

// Every name of the module, in the order of its `__all__`; the doc comment is its `__doc__`.
/// The compiled module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RiplmiError", m.py().get_type::<RiplmiError>())?;
    m.add_class::<PySystem>()?;
    m.add_class::<PySynthesis>()?;
    m.add_class::<PyController>()?;
    m.add_class::<PyEstimator>()?;
    m.add_class::<PyRollout>()?;
    m.add_function(wrap_pyfunction!(rollout::run_rollouts, m)?)?;
    m.add_function(wrap_pyfunction!(cancel, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_margin, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_certified, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_verify, m)?)?;
    m.add_function(wrap_pyfunction!(classes::delay_margin, m)?)?;
    m.add_function(wrap_pyfunction!(classes::delay_verify, m)?)?;
    m.add_function(wrap_pyfunction!(classes::multi_delay_margin, m)?)?;
    m.add_function(wrap_pyfunction!(classes::multi_delay_verify, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_ultimate_bound, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_envelope, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::expm, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::diagonal_sector, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::matrix_sector, m)?)?;
    m.add_function(wrap_pyfunction!(sim::control_quality, m)?)?;
    m.add_function(wrap_pyfunction!(design::synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(design::max_loop_delay, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::loop_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::spectral_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::spectral_abscissa_multi, m)?)?;
    m.add_function(wrap_pyfunction!(design::builtin_systems, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(design::printed, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::closed_loop_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(design::parse_gain, m)?)?;
    m.add_function(wrap_pyfunction!(limit, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // the highest Bessel–Legendre order of the fast-varying and rate-bounded classes
    m.add("MAX_LEGENDRE_ORDER", crate::analysis::classes::legendre::MAX_ORDER)?;
    Ok(())
}
