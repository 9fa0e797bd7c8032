//! PyO3 bindings: the compiled module `riplmi._native`.
//!
//! Wrapper classes hold an `inner` Rust value; every Rust [`Error`] becomes `RiplmiError`, a
//! subclass of `ValueError`; long solves release the GIL.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

mod analysis;

use crate::error::Error;
use crate::lipschitz;
use crate::lmi::SolverSettings;
use crate::spectrum;
use crate::synthesis::{self, Method, Synthesis, SynthesisSettings};
use crate::system::{self, System, SystemOptions, Uncertainty};

mod args;
use args::*;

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
/// another thread (`riplmi.engine.Batch`) cancels it this way when the main thread is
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

/// A system of the form (1).
#[pyclass(name = "System", module = "riplmi._native", frozen)]
#[derive(Clone)]
pub struct PySystem {
    pub inner: System,
}

/// The refusal of a class that Python code does not construct directly (`how`: what makes one).
fn no_constructor(class: &str, how: &str) -> PyErr {
    Error::invalid(class, format!("is not constructed directly: {how}")).into()
}

#[pymethods]
impl PySystem {
    #[new]
    #[pyo3(signature = (*_args, **_kwargs))]
    fn new(_args: &Bound<'_, pyo3::types::PyTuple>, _kwargs: Option<&Bound<'_, pyo3::types::PyDict>>) -> PyResult<Self> {
        Err(no_constructor("System", "use System.builtin, System.from_toml or System.from_matrices (or riplmi.systems.get)"))
    }

    /// A built-in system by name.
    #[staticmethod]
    #[pyo3(signature = (name, *, uncertainty_scale=None, lipschitz=None, tau=None))]
    fn builtin(
        name: &Bound<'_, PyAny>,
        uncertainty_scale: Option<&Bound<'_, PyAny>>,
        lipschitz: Option<&Bound<'_, PyAny>>,
        tau: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let name = arg_str(name, "name")?;
        let opts = SystemOptions {
            uncertainty_scale: arg_opt_f64(uncertainty_scale, "uncertainty_scale")?.unwrap_or(1.0),
            lipschitz: arg_opt_f64(lipschitz, "lipschitz")?.unwrap_or(1.0),
            tau: arg_opt_f64(tau, "tau")?,
        };
        Ok(PySystem { inner: System::builtin(&name, opts)? })
    }

    /// A system from the text of a TOML system file.
    #[staticmethod]
    #[pyo3(signature = (text, path=None))]
    fn from_toml(text: &Bound<'_, PyAny>, path: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let path = match path {
            Some(p) if !p.is_none() => arg_str(p, "path")?,
            _ => "<string>".to_string(),
        };
        let text = arg_str(text, "text")?;
        Ok(PySystem { inner: system::parse_system_toml(&text, &path)? })
    }

    /// A system from matrices (`f` known only through `L` and `f0`).
    #[staticmethod]
    #[pyo3(signature = (*, A, A1, B, C, L, tau, G=None, f0=None, DA=None, EA=None, DB=None, EB=None, disturbance_bound=None, name=None, notes=None, region=None),
           text_signature = "(*, A, A1, B, C, L, tau, G=None, f0=None, DA=None, EA=None, DB=None, EB=None, disturbance_bound=0.0, name=\"custom\", notes=None, region=None)")]
    #[allow(clippy::too_many_arguments)]
    fn from_matrices(
        A: &Bound<'_, PyAny>,
        A1: &Bound<'_, PyAny>,
        B: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        L: &Bound<'_, PyAny>,
        tau: &Bound<'_, PyAny>,
        G: Option<&Bound<'_, PyAny>>,
        f0: Option<&Bound<'_, PyAny>>,
        DA: Option<&Bound<'_, PyAny>>,
        EA: Option<&Bound<'_, PyAny>>,
        DB: Option<&Bound<'_, PyAny>>,
        EB: Option<&Bound<'_, PyAny>>,
        disturbance_bound: Option<&Bound<'_, PyAny>>,
        name: Option<&Bound<'_, PyAny>>,
        notes: Option<&Bound<'_, PyAny>>,
        region: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let A = arg_matrix(A, "A")?;
        let A1 = arg_matrix(A1, "A1")?;
        let B = arg_matrix(B, "B")?;
        let C = arg_matrix(C, "C")?;
        let L = arg_matrix(L, "L")?;
        let tau = arg_f64(tau, "tau")?;
        let G = opt(G, |v| arg_matrix(v, "G"))?;
        let f0 = opt(f0, |v| arg_vector(v, "f0"))?;
        let DA = opt(DA, |v| arg_matrix(v, "DA"))?;
        let EA = opt(EA, |v| arg_matrix(v, "EA"))?;
        let DB = opt(DB, |v| arg_matrix(v, "DB"))?;
        let EB = opt(EB, |v| arg_matrix(v, "EB"))?;
        let disturbance_bound = or(disturbance_bound, 0.0, |v| arg_f64(v, "disturbance_bound"))?;
        let name = or(name, "custom".to_string(), |v| arg_str(v, "name"))?;
        let notes = opt(notes, |v| arg_strings(v, "notes"))?;
        let region = opt(region, |v| arg_vector(v, "region"))?;
        let (n, m) = (A.nrows(), B.ncols());
        let mut u = Uncertainty::none(n, m);
        match (DA, EA) {
            (Some(d), Some(e)) => {
                u.DA = d;
                u.EA = e;
            }
            (None, None) => {}
            (d, _) => return Err(Error::invalid(if d.is_some() { "EA" } else { "DA" }, "missing: give both DA and EA, or neither").into()),
        }
        match (DB, EB) {
            (Some(d), Some(e)) => {
                u.DB = d;
                u.EB = e;
            }
            (None, None) => {}
            (d, _) => return Err(Error::invalid(if d.is_some() { "EB" } else { "DB" }, "missing: give both DB and EB, or neither").into()),
        }
        let sys = System {
            name,
            A1,
            C,
            L,
            G: G.unwrap_or_else(|| DMatrix::identity(n, n)),
            f0: f0.map_or_else(|| DVector::zeros(n), DVector::from_vec),
            uncertainty: u,
            A,
            B,
            tau,
            nonlinearity: system::Nonlinearity::Unknown,
            disturbance_bound,
            region: region.map(|half_widths| system::Region { half_widths }),
            notes: notes.unwrap_or_else(|| vec!["given as matrices: f is known only through L and f(0)".into()]),
        };
        sys.validate()?;
        if let Some(r) = &sys.region {
            if r.half_widths.len() != sys.nstates() || r.half_widths.iter().any(|h| !(*h >= 0.0)) {
                return Err(Error::invalid("region", format!("needs {} half-widths >= 0", sys.nstates())).into());
            }
        }
        Ok(PySystem { inner: sys })
    }

    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    #[getter]
    fn A<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.A)
    }
    #[getter]
    fn A1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.A1)
    }
    #[getter]
    fn B<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.B)
    }
    #[getter]
    fn C<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.C)
    }
    #[getter]
    fn L<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.L)
    }
    #[getter]
    fn G<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.G)
    }
    #[getter]
    fn f0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        to_py1(py, &self.inner.f0)
    }
    #[getter]
    fn DA<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.uncertainty.DA)
    }
    #[getter]
    fn EA<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.uncertainty.EA)
    }
    #[getter]
    fn DB<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.uncertainty.DB)
    }
    #[getter]
    fn EB<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.uncertainty.EB)
    }
    #[getter]
    fn tau(&self) -> f64 {
        self.inner.tau
    }
    #[getter]
    fn nstates(&self) -> usize {
        self.inner.nstates()
    }
    #[getter]
    fn ninputs(&self) -> usize {
        self.inner.ninputs()
    }
    #[getter]
    fn disturbance_bound(&self) -> f64 {
        self.inner.disturbance_bound
    }
    /// Box half-widths on which `L` is claimed (None: global).
    #[getter]
    fn region(&self) -> Option<Vec<f64>> {
        self.inner.region.as_ref().map(|r| r.half_widths.clone())
    }
    #[getter]
    fn notes(&self) -> Vec<String> {
        self.inner.notes.clone()
    }
    /// `f(x)` where it is known, else None.
    fn f<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let x = arg_vector(x, "x")?;
        if x.len() != self.inner.nstates() {
            return Err(Error::Dimension { field: "x".into(), expected: format!("length {}", self.inner.nstates()), got: format!("length {}", x.len()) }.into());
        }
        Ok(self.inner.nonlinearity.eval(&x).map(|v| to_py1(py, &v)))
    }
    /// Jacobian of the smooth part of `f` at 0.
    fn jacobian_at_zero<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.nonlinearity.jacobian_at_zero(self.inner.nstates()))
    }
    /// `B⁺` (right inverse where it exists, else Moore–Penrose).
    fn b_inverse<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.b_inverse())
    }
    /// The system as a TOML system file.
    fn to_toml(&self) -> String {
        system::to_toml(&self.inner)
    }
    /// Check `L` against `f` on a box (default: the system's region, or ±10 where global);
    /// returns a JSON object as a string.
    #[pyo3(signature = (half_widths=None, samples=None), text_signature = "($self, half_widths=None, samples=20000)")]
    fn lipschitz_check(&self, py: Python<'_>, half_widths: Option<&Bound<'_, PyAny>>, samples: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
        let half_widths = opt(half_widths, |v| arg_vector(v, "half_widths"))?;
        let samples = or(samples, 20000, |v| arg_usize(v, "samples"))?;
        let n = self.inner.nstates();
        let region = match half_widths {
            Some(h) if h.len() != n => {
                return Err(Error::Dimension { field: "half_widths".into(), expected: format!("length {n}"), got: format!("length {}", h.len()) }.into())
            }
            Some(h) => system::Region { half_widths: h },
            None => self.inner.region.clone().unwrap_or(system::Region { half_widths: vec![10.0; n] }),
        };
        lipschitz::check_input(&self.inner, &region.half_widths, samples)?;
        let sys = self.inner.clone();
        let c = interruptible(py, move || lipschitz::try_check(&sys, &region, samples))?;
        serde_json::to_string(&c).map_err(|e| Error::invalid("lipschitz_check", e.to_string()).into())
    }
    fn __repr__(&self) -> String {
        format!("System(name={:?}, nstates={}, ninputs={}, tau={})", self.inner.name, self.inner.nstates(), self.inner.ninputs(), self.inner.tau)
    }
}

/// Result of a synthesis.
#[pyclass(name = "Synthesis", module = "riplmi._native", frozen)]
pub struct PySynthesis {
    pub inner: Synthesis,
}

fn opt2<'py>(py: Python<'py>, M: &Option<DMatrix<f64>>) -> Option<Bound<'py, PyArray2<f64>>> {
    M.as_ref().map(|M| to_py2(py, M))
}

#[pymethods]
impl PySynthesis {
    #[new]
    #[pyo3(signature = (*_args, **_kwargs))]
    fn new(_args: &Bound<'_, pyo3::types::PyTuple>, _kwargs: Option<&Bound<'_, pyo3::types::PyDict>>) -> PyResult<Self> {
        Err(no_constructor("Synthesis", "synthesize or max_loop_delay returns one"))
    }
    #[getter]
    fn F<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        opt2(py, &self.inner.F)
    }
    #[getter]
    fn P<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        opt2(py, &self.inner.P)
    }
    #[getter]
    fn P1<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        opt2(py, &self.inner.P1)
    }
    #[getter]
    fn H<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        opt2(py, &self.inner.H)
    }
    #[getter]
    fn R<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        opt2(py, &self.inner.R)
    }
    /// `B⁺ f(0)`, subtracted from `F x` by the controller.
    #[getter]
    fn feedforward<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        to_py1(py, &self.inner.feedforward)
    }
    #[getter]
    fn status(&self) -> String {
        format!("{:?}", self.inner.status).to_lowercase()
    }
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }
    #[getter]
    fn reason(&self) -> String {
        self.inner.reason.clone()
    }
    #[getter]
    fn claim(&self) -> String {
        serde_json::to_value(self.inner.claim).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
    }
    #[getter]
    fn claim_reason(&self) -> String {
        self.inner.claim_reason.clone()
    }
    #[getter]
    fn solve_time_s(&self) -> f64 {
        self.inner.solve_time_s
    }
    #[getter]
    fn iterations(&self) -> u32 {
        self.inner.iterations
    }
    #[getter]
    fn solves(&self) -> Vec<String> {
        self.inner.solves.clone()
    }
    /// The whole result (matrices as nested lists) as a JSON string.
    fn to_json(&self) -> String {
        synthesis_json(&self.inner)
    }
    fn __repr__(&self) -> String {
        format!("Synthesis(method={:?}, status={:?})", self.inner.method.name(), self.status())
    }
}

/// JSON of a synthesis, with the matrices.
pub fn synthesis_json(s: &Synthesis) -> String {
    let mut v = serde_json::to_value(s).unwrap_or(serde_json::Value::Null);
    let rows = |M: &Option<DMatrix<f64>>| M.as_ref().map(crate::linalg::to_rows);
    if let Some(o) = v.as_object_mut() {
        o.insert("F".into(), serde_json::json!(rows(&s.F)));
        o.insert("P".into(), serde_json::json!(rows(&s.P)));
        o.insert("P1".into(), serde_json::json!(rows(&s.P1)));
        o.insert("H".into(), serde_json::json!(rows(&s.H)));
        o.insert("R".into(), serde_json::json!(rows(&s.R)));
        o.insert("feedforward".into(), serde_json::json!(s.feedforward.iter().copied().collect::<Vec<_>>()));
    }
    v.to_string()
}

/// The settings of a synthesis from the optional arguments of `synthesize`/`max_loop_delay`.
#[allow(clippy::too_many_arguments)]
fn settings_from(
    margin: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    loop_delay: Option<&Bound<'_, PyAny>>,
    moderate_gain: Option<&Bound<'_, PyAny>>,
    gamma_grid: Option<&Bound<'_, PyAny>>,
    dd_deltas: Option<&Bound<'_, PyAny>>,
    max_iter: Option<&Bound<'_, PyAny>>,
    tol: Option<&Bound<'_, PyAny>>,
) -> PyResult<SynthesisSettings> {
    let d = SynthesisSettings::default();
    let tol = or(tol, d.solver.tol, |v| arg_f64(v, "tol"))?;
    if !(tol.is_finite() && tol > 0.0) {
        return Err(Error::invalid("tol", "must be finite and > 0").into());
    }
    Ok(SynthesisSettings {
        margin: or(margin, d.margin, |v| arg_f64(v, "margin"))?,
        relative_margin: or(relative_margin, d.relative_margin, |v| arg_f64(v, "relative_margin"))?,
        loop_delay: arg_opt_f64(loop_delay, "loop_delay")?,
        moderate_gain: or(moderate_gain, true, |v| arg_bool(v, "moderate_gain"))?,
        gamma_grid: or(gamma_grid, d.gamma_grid, |v| arg_vector(v, "gamma_grid"))?,
        dd_deltas: or(dd_deltas, d.dd_deltas, |v| arg_vector(v, "dd_deltas"))?,
        solver: SolverSettings { max_iter: or(max_iter, d.solver.max_iter, |v| arg_u32(v, "max_iter"))?, tol, ..d.solver },
    })
}

/// The `riplmi.System` argument `field`.
fn arg_system<'a, 'py>(v: &'a Bound<'py, PyAny>, field: &str) -> PyResult<&'a System> {
    Ok(&arg_class::<PySystem>(v, field, "System")?.get().inner)
}

/// Synthesise `u = F x − B⁺ f(0)` for `system` by `method` (`paper`, `di`, `dd`, `dd-loop`).
#[pyfunction]
#[pyo3(signature = (system, method=None, *, margin=None, relative_margin=None, loop_delay=None, moderate_gain=None, gamma_grid=None, dd_deltas=None, max_iter=None, tol=None),
       text_signature = "(system, method=\"di\", *, margin=None, relative_margin=None, loop_delay=None, moderate_gain=True, gamma_grid=None, dd_deltas=None, max_iter=None, tol=None)")]
#[allow(clippy::too_many_arguments)]
fn synthesize(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    method: Option<&Bound<'_, PyAny>>,
    margin: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    loop_delay: Option<&Bound<'_, PyAny>>,
    moderate_gain: Option<&Bound<'_, PyAny>>,
    gamma_grid: Option<&Bound<'_, PyAny>>,
    dd_deltas: Option<&Bound<'_, PyAny>>,
    max_iter: Option<&Bound<'_, PyAny>>,
    tol: Option<&Bound<'_, PyAny>>,
) -> PyResult<PySynthesis> {
    let sys = arg_system(system, "system")?.clone();
    let method = Method::parse(&or(method, "di".to_string(), |v| arg_str(v, "method"))?)?;
    let settings = settings_from(margin, relative_margin, loop_delay, moderate_gain, gamma_grid, dd_deltas, max_iter, tol)?;
    synthesis::check_size(&sys, method, &settings)?;
    let r = interruptible(py, move || synthesis::synthesize(&sys, method, &settings))?;
    Ok(PySynthesis { inner: r })
}

/// The largest loop-delay bound with a verified `dd-loop` certificate: `(synthesis at it, search
/// JSON)`.
#[pyfunction]
#[pyo3(signature = (system, *, upper=None, resolution=None, margin=None, relative_margin=None, moderate_gain=None, dd_deltas=None, max_iter=None, tol=None),
       text_signature = "(system, *, upper=0.2, resolution=1e-4, margin=None, relative_margin=None, moderate_gain=True, dd_deltas=None, max_iter=None, tol=None)")]
#[allow(clippy::too_many_arguments)]
fn max_loop_delay(
    py: Python<'_>,
    system: &Bound<'_, PyAny>,
    upper: Option<&Bound<'_, PyAny>>,
    resolution: Option<&Bound<'_, PyAny>>,
    margin: Option<&Bound<'_, PyAny>>,
    relative_margin: Option<&Bound<'_, PyAny>>,
    moderate_gain: Option<&Bound<'_, PyAny>>,
    dd_deltas: Option<&Bound<'_, PyAny>>,
    max_iter: Option<&Bound<'_, PyAny>>,
    tol: Option<&Bound<'_, PyAny>>,
) -> PyResult<(PySynthesis, String)> {
    let sys = arg_system(system, "system")?.clone();
    let upper = or(upper, 0.2, |v| arg_f64(v, "upper"))?;
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let settings = settings_from(margin, relative_margin, None, moderate_gain, None, dd_deltas, max_iter, tol)?;
    let (r, search) = py.detach(move || synthesis::max_loop_delay(&sys, &settings, upper, resolution))?;
    Ok((PySynthesis { inner: r }, serde_json::to_string(&search).unwrap_or_default()))
}

/// Spectral abscissa of `ẋ = (A + Df(0)) x + A1 x(t − τ) + BF x(t − h)` (the loop delay `h`).
#[pyfunction]
fn loop_abscissa(py: Python<'_>, system: &Bound<'_, PyAny>, F: &Bound<'_, PyAny>, h: &Bound<'_, PyAny>) -> PyResult<f64> {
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
fn spectral_abscissa(py: Python<'_>, A0: &Bound<'_, PyAny>, A1: &Bound<'_, PyAny>, tau: &Bound<'_, PyAny>, nodes: Option<&Bound<'_, PyAny>>) -> PyResult<(f64, Vec<(f64, f64)>)> {
    let (A0, A1) = (arg_matrix(A0, "A0")?, arg_matrix(A1, "A1")?);
    let tau = arg_f64(tau, "tau")?;
    let nodes = or(nodes, spectrum::DEFAULT_NODES, |v| arg_usize(v, "nodes"))?;
    let term = [(A1, tau)];
    spectrum::check_input(&A0, &term, nodes)?;
    let [(A1, tau)] = term;
    let s = interruptible(py, move || spectrum::try_spectrum(&A0, &A1, tau, nodes))?;
    Ok((s.abscissa, s.roots.iter().map(|z| (z.re, z.im)).collect()))
}

/// Simulate `system` under `u = sat(F x − feedforward)` (see the crate's `dde` module).
/// Returns `(time, states, inputs, outputs, lyapunov or None, summary JSON)`.
#[pyfunction]
#[pyo3(signature = (system, F, feedforward, x0, *, dt, t_end, history=None, uncertainty=None, omega_a=None, omega_b=None, sgn_smoothing=None, divergence_bound=None, record_every=None, saturation=None, P=None, P1=None, R=None),
       text_signature = "(system, F, feedforward, x0, *, dt, t_end, history=None, uncertainty=True, omega_a=3.0, omega_b=2.0, sgn_smoothing=None, divergence_bound=1e6, record_every=1, saturation=None, P=None, P1=None, R=None)")]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn simulate<'py>(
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

/// The matrices printed in the paper for a system (`H, P, P1, F`), or None.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn printed<'py>(py: Python<'py>, system: &Bound<'py, PyAny>) -> PyResult<Option<Vec<(&'static str, Bound<'py, PyArray2<f64>>)>>> {
    let system = arg_str(system, "system")?;
    Ok(crate::paper::for_system(&system).map(|p| {
        vec![("H", to_py2(py, &p.H)), ("P", to_py2(py, &p.P)), ("P1", to_py2(py, &p.P1)), ("F", to_py2(py, &p.F))]
    }))
}

/// Spectral abscissa of the linearised closed loop `ẋ = (A + BF + Df(0)) x + A1 x(t − τ)`.
#[pyfunction]
fn closed_loop_abscissa(py: Python<'_>, system: &Bound<'_, PyAny>, F: &Bound<'_, PyAny>) -> PyResult<f64> {
    let system = arg_system(system, "system")?;
    let F = arg_matrix(F, "F")?;
    system.check_gain(&F)?;
    let sys = system.clone();
    interruptible(py, move || {
        let a = crate::certificate::closed_loop_abscissa(&sys, &F);
        crate::limits::check().map(|()| a)
    })
}

/// `u = sat(F x − feedforward)` in a sampled loop with measurement and actuation delay lines
/// (whole control steps), for `nsim` independent loops.
#[pyclass(name = "Controller", module = "riplmi._native")]
pub struct PyController {
    inner: crate::controller::LoopController,
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (F, feedforward, *, saturation=None, measurement_delay_steps=None, actuation_delay_steps=None, nsim=None, estimator=None, catch=None),
           text_signature = "(F, feedforward, *, saturation=None, measurement_delay_steps=0, actuation_delay_steps=0, nsim=1, estimator=None, catch=None)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        F: &Bound<'_, PyAny>,
        feedforward: &Bound<'_, PyAny>,
        saturation: Option<&Bound<'_, PyAny>>,
        measurement_delay_steps: Option<&Bound<'_, PyAny>>,
        actuation_delay_steps: Option<&Bound<'_, PyAny>>,
        nsim: Option<&Bound<'_, PyAny>>,
        estimator: Option<&Bound<'_, PyAny>>,
        catch: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let F = arg_matrix(F, "F")?;
        let ff = DVector::from_vec(arg_vector(feedforward, "feedforward")?);
        let saturation = arg_opt_f64(saturation, "saturation")?;
        let measurement_delay_steps = or(measurement_delay_steps, 0, |v| arg_usize(v, "measurement_delay_steps"))?;
        let actuation_delay_steps = or(actuation_delay_steps, 0, |v| arg_usize(v, "actuation_delay_steps"))?;
        let nsim = or(nsim, 1, |v| arg_usize(v, "nsim"))?;
        let estimator = opt(estimator, |v| Ok(arg_class::<PyEstimator>(v, "estimator", "Estimator")?.get().inner.clone()))?;
        // (P, level_in, level_out, [k_energy, k_theta, k_theta_dot, inertia, gravity, u_max], estimator)
        let catch = opt(catch, |v| {
            let c = arg_items(v, "catch", Some(5))?;
            Ok((
                arg_matrix(&c[0], "catch[0] (P)")?,
                arg_f64(&c[1], "catch[1] (level_in)")?,
                arg_f64(&c[2], "catch[2] (level_out)")?,
                arg_fixed::<6>(&c[3], "catch[3] (swing-up gains)")?,
                arg_class::<PyEstimator>(&c[4], "catch[4] (estimator)", "Estimator")?.get().inner.clone(),
            ))
        })?;
        let law = crate::controller::Controller::new(F, ff, saturation)?;
        let est = match estimator {
            Some(e) => e,
            None => crate::estimator::Estimator::state(law.nstates(), law.ninputs()),
        };
        let mut inner = crate::controller::LoopController::with_estimator(law, est, measurement_delay_steps, actuation_delay_steps, nsim)?;
        if let Some((P, level_in, level_out, g, estimator)) = catch {
            let swing = crate::controller::SwingUp { k_energy: g[0], k_theta: g[1], k_theta_dot: g[2], inertia: g[3], gravity: g[4], u_max: g[5] };
            inner = inner.with_catch(crate::controller::Catch { P, level_in, level_out, swing, estimator })?;
        }
        Ok(PyController { inner })
    }
    /// The mode of loop `i` after its last step: 0 balance, 1 swing-up.
    #[pyo3(signature = (i=None), text_signature = "($self, i=0)")]
    fn mode(&self, i: Option<&Bound<'_, PyAny>>) -> PyResult<u8> {
        let i = or(i, 0, |v| arg_usize(v, "i"))?;
        if i >= self.inner.nsim() {
            return Err(Error::invalid("i", format!("must be < {}", self.inner.nsim())).into());
        }
        Ok(self.inner.mode(i) as u8)
    }
    /// Number of measured values a step takes (the estimator's).
    #[getter]
    fn noutputs(&self) -> usize {
        self.inner.noutputs()
    }
    #[getter]
    fn nstates(&self) -> usize {
        self.inner.law.nstates()
    }
    #[getter]
    fn ninputs(&self) -> usize {
        self.inner.law.ninputs()
    }
    #[getter]
    fn nsim(&self) -> usize {
        self.inner.nsim()
    }
    #[getter]
    fn F<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_py2(py, &self.inner.law.F)
    }
    #[getter]
    fn feedforward<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        to_py1(py, &self.inner.law.feedforward)
    }
    /// Forget the delay lines' history.
    fn reset(&mut self) {
        self.inner.reset();
    }
    /// One control step of loop `i`: writes `u` into `out` (shape `(ninputs,)`) and, when
    /// given, the delayed measurement the law saw into `seen`; no allocation where `x` is a
    /// contiguous float64 array.
    #[pyo3(signature = (x, out, i=None, seen=None), text_signature = "($self, x, out, i=0, seen=None)")]
    fn step_into(&mut self, x: &Bound<'_, PyAny>, out: &Bound<'_, PyAny>, i: Option<&Bound<'_, PyAny>>, seen: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let (n, m, p) = (self.inner.law.nstates(), self.inner.law.ninputs(), self.inner.noutputs());
        let i = or(i, 0, |v| arg_usize(v, "i"))?;
        let out = writable(out, "out")?;
        let seen = opt(seen, |v| writable(v, "seen"))?;
        let xa = arg_array1(x, "x")?;
        let xr = xa.try_readonly().map_err(|e| args::borrow_error(e, "x", "out or seen"))?;
        let mut us = out.try_readwrite().map_err(|e| args::borrow_error(e, "out", "x or seen"))?;
        let mut ss = match &seen {
            Some(s) => Some(s.try_readwrite().map_err(|e| args::borrow_error(e, "seen", "x or out"))?),
            None => None,
        };
        let xs_owned;
        let xs = match xr.as_slice() {
            Ok(s) => s,
            Err(_) => {
                xs_owned = xr.as_array().iter().copied().collect::<Vec<f64>>();
                &xs_owned[..]
            }
        };
        let us = us.as_slice_mut().map_err(|_| Error::invalid("out", "must be a contiguous float64 array"))?;
        if xs.len() != p || us.len() != m || i >= self.inner.nsim() {
            return Err(Error::Dimension { field: "x".into(), expected: format!("x of length {p}, out of length {m}, i < {}", self.inner.nsim()), got: format!("{}, {}, i = {i}", xs.len(), us.len()) }.into());
        }
        if let Some(ss) = &mut ss {
            let ss = ss.as_slice_mut().map_err(|_| Error::invalid("seen", "must be a contiguous float64 array"))?;
            if ss.len() != n {
                return Err(Error::Dimension { field: "seen".into(), expected: format!("length {n}"), got: format!("length {}", ss.len()) }.into());
            }
        }
        self.inner.step_into(i, xs, us);
        if let Some(ss) = &mut ss {
            if let Ok(ss) = ss.as_slice_mut() {
                ss.copy_from_slice(self.inner.last_seen());
            }
        }
        Ok(())
    }
    /// One control step of loop `i`; returns `u` (shape `(ninputs,)`).
    #[pyo3(signature = (x, i=None), text_signature = "($self, x, i=0)")]
    fn step<'py>(&mut self, py: Python<'py>, x: &Bound<'py, PyAny>, i: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = arg_vector(x, "x")?;
        let i = or(i, 0, |v| arg_usize(v, "i"))?;
        let (n, m) = (self.inner.noutputs(), self.inner.law.ninputs());
        if x.len() != n || i >= self.inner.nsim() {
            return Err(Error::Dimension { field: "x".into(), expected: format!("length {n}, i < {}", self.inner.nsim()), got: format!("length {}, i = {i}", x.len()) }.into());
        }
        let mut u = vec![0.0; m];
        self.inner.step_into(i, &x, &mut u);
        Ok(Array1::from_vec(u).into_pyarray(py))
    }
    /// One control step of every loop: `x` `(nsim, nstates)` in, `(nsim, ninputs)` out.
    fn step_batch<'py>(&mut self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, m, k) = (self.inner.noutputs(), self.inner.law.ninputs(), self.inner.nsim());
        let x = arg_array2(x, "x")?;
        let x = x.try_readonly().map_err(|e| args::borrow_error(e, "x", "an array written"))?;
        let shape = x.as_array().shape().to_vec();
        if shape != [k, n] {
            return Err(Error::Dimension { field: "x".into(), expected: format!("({k}, {n})"), got: args::shape_str(&shape) }.into());
        }
        let xs: Vec<f64> = x.as_array().iter().copied().collect();
        let mut u = vec![0.0; k * m];
        self.inner.step_batch(&xs, &mut u);
        Ok(Array2::from_shape_vec((k, m), u).unwrap_or_else(|_| Array2::zeros((k, m))).into_pyarray(py))
    }
}

/// A float64 1-D NumPy array written in place (the output arguments of `Controller.step_into`).
fn writable<'py>(v: &Bound<'py, PyAny>, field: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let a = v.cast::<PyArray1<f64>>().map_err(|_| Error::invalid(field, format!("must be a writable 1-D float64 NumPy array, got {}", args::type_name(v))))?;
    Ok(a.clone())
}

/// Spectral abscissa and rightmost roots of `ẋ = A0 x + Σ Aₖ x(t − τₖ)`, `delayed = [(Aₖ, τₖ)]`.
#[pyfunction]
#[pyo3(signature = (A0, delayed, *, nodes=None), text_signature = "(A0, delayed, *, nodes=24)")]
fn spectral_abscissa_multi(py: Python<'_>, A0: &Bound<'_, PyAny>, delayed: &Bound<'_, PyAny>, nodes: Option<&Bound<'_, PyAny>>) -> PyResult<(f64, Vec<(f64, f64)>)> {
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

/// A state estimator for the loop controller (see the crate's `estimator` module).
#[pyclass(name = "Estimator", module = "riplmi._native", frozen)]
pub struct PyEstimator {
    inner: crate::estimator::Estimator,
}

#[pymethods]
impl PyEstimator {
    #[new]
    #[pyo3(signature = (*_args, **_kwargs))]
    fn new(_args: &Bound<'_, pyo3::types::PyTuple>, _kwargs: Option<&Bound<'_, pyo3::types::PyDict>>) -> PyResult<Self> {
        Err(no_constructor("Estimator", "use Estimator.state, Estimator.difference or Estimator.observer"))
    }
    /// The measurement is the whole state (`n` values), for `ninputs` inputs.
    #[staticmethod]
    fn state(n: &Bound<'_, PyAny>, ninputs: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (n, ninputs) = (arg_usize(n, "n")?, arg_usize(ninputs, "ninputs")?);
        Ok(PyEstimator { inner: crate::estimator::Estimator::state(n, ninputs) })
    }
    /// Positions measured at the state indices `positions`; each rate (the next index) by
    /// backward difference over `period`, low-passed at `cutoff_hz` when given.
    #[staticmethod]
    #[pyo3(signature = (n, ninputs, positions, period, cutoff_hz=None))]
    fn difference(n: &Bound<'_, PyAny>, ninputs: &Bound<'_, PyAny>, positions: &Bound<'_, PyAny>, period: &Bound<'_, PyAny>, cutoff_hz: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let (n, ninputs) = (arg_usize(n, "n")?, arg_usize(ninputs, "ninputs")?);
        let positions = arg_usizes(positions, "positions")?;
        let period = arg_f64(period, "period")?;
        let cutoff_hz = arg_opt_f64(cutoff_hz, "cutoff_hz")?;
        Ok(PyEstimator { inner: crate::estimator::Estimator::difference(n, ninputs, positions, period, cutoff_hz)? })
    }
    /// The current-estimator observer on `x⁺ = Φx + Γu + Γ_d x(k − d)`, `y = Cx`, gain `K`.
    #[staticmethod]
    #[pyo3(signature = (Phi, Gamma, Gd, C, K, delay, period))]
    #[allow(clippy::too_many_arguments)]
    fn observer(
        Phi: &Bound<'_, PyAny>,
        Gamma: &Bound<'_, PyAny>,
        Gd: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        delay: &Bound<'_, PyAny>,
        period: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (Phi, Gamma, Gd) = (arg_matrix(Phi, "Phi")?, arg_matrix(Gamma, "Gamma")?, arg_matrix(Gd, "Gd")?);
        let (C, K) = (arg_matrix(C, "C")?, arg_matrix(K, "K")?);
        let (delay, period) = (arg_usize(delay, "delay")?, arg_f64(period, "period")?);
        Ok(PyEstimator { inner: crate::estimator::Estimator::observer(Phi, Gamma, Gd, C, K, delay, period)? })
    }
    #[getter]
    fn noutputs(&self) -> usize {
        self.inner.noutputs()
    }
    #[getter]
    fn nstates(&self) -> usize {
        self.inner.nstates()
    }
    /// The same estimator with the angles at the state indices `wrap` estimated modulo a turn.
    fn wrapping(&self, wrap: &Bound<'_, PyAny>) -> PyResult<Self> {
        let wrap = arg_usizes(wrap, "wrap")?;
        Ok(PyEstimator { inner: self.inner.clone().wrapping(wrap)? })
    }
}

/// Control-quality figures of `u` (`(N, m)`) at `time` over `t >= transient`, as JSON.
#[pyfunction]
#[pyo3(signature = (time, u, *, transient, u_max=None, window=None), text_signature = "(time, u, *, transient, u_max=None, window=0.05)")]
fn control_quality(time: &Bound<'_, PyAny>, u: &Bound<'_, PyAny>, transient: &Bound<'_, PyAny>, u_max: Option<&Bound<'_, PyAny>>, window: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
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

/// The data pointer and length of the contiguous array `obj.name` (`field`: the argument, for
/// messages).
fn array_ptr<'py, T: numpy::Element>(obj: &Bound<'py, PyAny>, field: &str, name: &str) -> PyResult<(*mut T, usize)> {
    use numpy::{PyArrayMethods, PyUntypedArrayMethods};
    let what = format!("{field}.{name}");
    let a = obj.getattr(name).map_err(|_| Error::invalid(field, format!("has no {name} (not a MuJoCo {}), got {}", if field == "model" { "MjModel" } else { "MjData" }, args::type_name(obj))))?;
    let a = a.cast::<numpy::PyArrayDyn<T>>().map_err(|_| Error::invalid(&what, "is not an array of the expected type"))?;
    if !a.is_c_contiguous() {
        return Err(Error::invalid(&what, "is not contiguous").into());
    }
    Ok((a.data(), PyUntypedArrayMethods::len(a)))
}

/// One closed-loop rollout of the MuJoCo pendulum in native code (see the crate's `rollout`
/// module); holds its model and data alive.
#[pyclass(name = "Rollout", module = "riplmi._native")]
pub struct PyRollout {
    inner: crate::rollout::Rollout,
    _keep: (Py<PyAny>, Py<PyAny>),
}

#[pymethods]
impl PyRollout {
    #[new]
    #[pyo3(signature = (model, data, controller, *, libmujoco, version, steps, dt, every, latency, tau_steps, coupling, motor, play=None, pendulum, counts, arm_encoder_on_arm, rates, stiction=None, jitter=None, noise=None, fall_angle, poses=None, x0, disturbance=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &Bound<'_, PyAny>,
        data: &Bound<'_, PyAny>,
        controller: &Bound<'_, PyAny>,
        libmujoco: &Bound<'_, PyAny>,
        version: &Bound<'_, PyAny>,
        steps: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        every: &Bound<'_, PyAny>,
        latency: &Bound<'_, PyAny>,
        tau_steps: &Bound<'_, PyAny>,
        coupling: &Bound<'_, PyAny>,
        motor: &Bound<'_, PyAny>,
        play: Option<&Bound<'_, PyAny>>,
        pendulum: &Bound<'_, PyAny>,
        counts: &Bound<'_, PyAny>,
        arm_encoder_on_arm: &Bound<'_, PyAny>,
        rates: &Bound<'_, PyAny>,
        stiction: Option<&Bound<'_, PyAny>>,
        jitter: Option<&Bound<'_, PyAny>>,
        noise: Option<&Bound<'_, PyAny>>,
        fall_angle: &Bound<'_, PyAny>,
        poses: Option<&Bound<'_, PyAny>>,
        x0: &Bound<'_, PyAny>,
        disturbance: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let controller = arg_class::<PyController>(controller, "controller", "Controller")?
            .try_borrow()
            .map_err(|_| Error::invalid("controller", "is in use"))?
            .inner
            .clone();
        let libmujoco = arg_str(libmujoco, "libmujoco")?;
        let version = arg_i32(version, "version")?;
        let (steps, dt, every) = (arg_usize(steps, "steps")?, arg_f64(dt, "dt")?, arg_usize(every, "every")?);
        let (latency, tau_steps) = (arg_usize(latency, "latency")?, arg_usize(tau_steps, "tau_steps")?);
        let (coupling, motor) = (arg_f64(coupling, "coupling")?, arg_usize(motor, "motor")?);
        let play = opt(play, |v| arg_usize(v, "play"))?;
        let pendulum = arg_usize(pendulum, "pendulum")?;
        let counts = {
            let c = arg_items(counts, "counts", Some(2))?;
            (arg_u32(&c[0], "counts[0]")?, arg_u32(&c[1], "counts[1]")?)
        };
        let arm_encoder_on_arm = arg_bool(arm_encoder_on_arm, "arm_encoder_on_arm")?;
        let rates = arg_bool(rates, "rates")?;
        let stiction = opt(stiction, |v| {
            let [a, b, c] = arg_fixed::<3>(v, "stiction")?;
            Ok((a, b, c))
        })?;
        let jitter = opt(jitter, |v| arg_vector(v, "jitter"))?;
        let noise = opt(noise, |v| arg_array2(v, "noise").and_then(|a| Ok(a.try_readonly().map_err(|e| args::borrow_error(e, "noise", "an array written"))?.as_array().iter().copied().collect::<Vec<f64>>())))?;
        let fall_angle = arg_f64(fall_angle, "fall_angle")?;
        let poses = opt(poses, |v| {
            let p = arg_items(v, "poses", Some(3))?;
            Ok((arg_usize(&p[0], "poses[0]")?, arg_usize(&p[1], "poses[1]")?, arg_usize(&p[2], "poses[2]")?))
        })?;
        let x0 = arg_fixed::<4>(x0, "x0")?;
        let disturbance = opt(disturbance, |v| {
            let d = arg_items(v, "disturbance", Some(4))?;
            Ok((arg_f64(&d[0], "disturbance[0]")?, arg_f64(&d[1], "disturbance[1]")?, arg_bool(&d[2], "disturbance[2]")?, arg_f64(&d[3], "disturbance[3]")?))
        })?;
        let step_fn = crate::rollout::mj_step_of(&libmujoco, version)?;
        let addr = |o: &Bound<'_, PyAny>, field: &str| -> PyResult<usize> {
            o.getattr("_address")
                .and_then(|a| a.extract::<usize>())
                .map_err(|_| Error::invalid(field, format!("has no _address (not a MuJoCo object), got {}", args::type_name(o))).into())
        };
        let (qpos, nq) = array_ptr::<f64>(data, "data", "qpos")?;
        let (qvel, nv) = array_ptr::<f64>(data, "data", "qvel")?;
        let (ctrl, nu) = array_ptr::<f64>(data, "data", "ctrl")?;
        let (qfrc, nv2) = array_ptr::<f64>(data, "data", "qfrc_applied")?;
        let (fl, nfl) = array_ptr::<f64>(model, "model", "dof_frictionloss")?;
        let (xpos, _) = array_ptr::<f64>(data, "data", "xpos")?;
        let (xquat, _) = array_ptr::<f64>(data, "data", "xquat")?;
        let w = data.getattr("warning").and_then(|w| w.getattr("number")).map_err(|_| Error::invalid("data", "has no warning.number (not a MuJoCo MjData)"))?;
        let w = w.cast::<numpy::PyArray1<i32>>().map_err(|_| Error::invalid("data.warning", "is not an int32 array"))?;
        use numpy::{PyArrayMethods, PyUntypedArrayMethods};
        let stride = w.strides()[0];
        if stride <= 0 || stride % 4 != 0 {
            return Err(Error::invalid("data.warning", "unexpected stride").into());
        }
        if nu < 1 || nq < nv || nv2 != nv || nfl != nv {
            return Err(Error::invalid("model", "not the RIP model (needs ctrl[0] and matching dof arrays)").into());
        }
        let ptr = crate::rollout::MjPointers {
            model: addr(model, "model")? as *const std::ffi::c_void,
            data: addr(data, "data")? as *mut std::ffi::c_void,
            qpos, qvel, ctrl, qfrc_applied: qfrc, nv, dof_frictionloss: fl, xpos, xquat,
            warning_number: w.data() as *const i32, warning_stride: (stride / 4) as usize, nwarning: PyUntypedArrayMethods::len(w),
        };
        let plan = crate::rollout::Plan {
            steps, dt, every, latency, tau_steps, coupling, motor, play, pendulum, counts, arm_encoder_on_arm, rates, stiction,
            jitter, noise, fall_angle, poses, x0, disturbance,
        };
        // SAFETY: the addresses come from live MjModel/MjData objects kept alive by `_keep`
        let inner = unsafe { crate::rollout::Rollout::new(plan, ptr, step_fn, controller)? };
        Ok(PyRollout { inner, _keep: (model.clone().unbind(), data.clone().unbind()) })
    }
    /// Advance by up to `max_samples` samples without the GIL; True when the rollout is over.
    fn advance(&mut self, py: Python<'_>, max_samples: &Bound<'_, PyAny>) -> PyResult<bool> {
        let max_samples = arg_usize(max_samples, "max_samples")?;
        let r = &mut self.inner;
        Ok(py.detach(move || r.advance(max_samples)))
    }
    #[getter]
    fn done(&self) -> bool {
        self.inner.done
    }
    /// Samples recorded.
    fn __len__(&self) -> usize {
        self.inner.len()
    }
    /// Why it stopped early: `(kind, time, warnings)` with kind `nonfinite`, `fell` or `warning`; None.
    #[getter]
    fn stop(&self) -> Option<(&'static str, f64, Vec<usize>)> {
        use crate::rollout::Stop;
        self.inner.stop.as_ref().map(|s| match s {
            Stop::NonFinite(t) => ("nonfinite", *t, vec![]),
            Stop::Fell(t) => ("fell", *t, vec![]),
            Stop::Warning(w, t) => ("warning", *t, w.clone()),
        })
    }
    /// The record from sample `start` on: time, states, measured, inputs, coupling, play_angle.
    #[pyo3(signature = (start=None), text_signature = "($self, start=0)")]
    fn record<'py>(&self, py: Python<'py>, start: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let start = or(start, 0, |v| arg_usize(v, "start"))?;
        let r = &self.inner;
        let n = r.len();
        let s = start.min(n);
        let d = pyo3::types::PyDict::new(py);
        let m = n - s;
        d.set_item("time", Array1::from_vec(r.time[s..].to_vec()).into_pyarray(py))?;
        for (name, v) in [("states", &r.states), ("measured", &r.measured)] {
            let a = Array2::from_shape_vec((m, 4), v[4 * s..].to_vec()).map_err(|e| Error::invalid(name, e.to_string()))?;
            d.set_item(name, a.into_pyarray(py))?;
        }
        let u = Array2::from_shape_vec((m, 1), r.inputs[s..].to_vec()).map_err(|e| Error::invalid("inputs", e.to_string()))?;
        d.set_item("inputs", u.into_pyarray(py))?;
        d.set_item("coupling", Array1::from_vec(r.coupling[s..].to_vec()).into_pyarray(py))?;
        d.set_item("play_angle", Array1::from_vec(r.play_angle[s..].to_vec()).into_pyarray(py))?;
        d.set_item("mode", Array1::from_vec(r.modes[s..].to_vec()).into_pyarray(py))?;
        Ok(d)
    }
    /// The poses recorded: time, arm (pos 3 + quat 4), pendulum (pos 3 + quat 4).
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let r = &self.inner;
        let m = r.pose_time.len();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("time", Array1::from_vec(r.pose_time.clone()).into_pyarray(py))?;
        for (name, v) in [("arm", &r.pose_arm), ("pendulum", &r.pose_pendulum)] {
            let a = Array2::from_shape_vec((m, 7), v.clone()).map_err(|e| Error::invalid(name, e.to_string()))?;
            d.set_item(name, a.into_pyarray(py))?;
        }
        Ok(d)
    }
}

/// Run every rollout to its end on up to `threads` threads, without the GIL.
#[pyfunction]
#[pyo3(signature = (rollouts, threads=None), text_signature = "(rollouts, threads=1)")]
fn run_rollouts(py: Python<'_>, rollouts: &Bound<'_, PyAny>, threads: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    let items = arg_items(rollouts, "rollouts", None)?;
    let threads = or(threads, 1, |v| arg_usize(v, "threads"))?;
    let mut rs = items
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let field = format!("rollouts[{k}]");
            arg_class::<PyRollout>(r, &field, "Rollout")?
                .try_borrow_mut()
                .map_err(|_| Error::invalid(&field, "is in use (the same rollout twice?)").into())
        })
        .collect::<PyResult<Vec<PyRefMut<'_, PyRollout>>>>()?;
    let mut refs: Vec<&mut crate::rollout::Rollout> = rs.iter_mut().map(|r| &mut r.inner).collect();
    interruptible(py, move || crate::rollout::run_all(&mut refs, threads))
}

/// The gain `F` of a gain file's text (TOML, or JSON when `json`); `path` names it in errors.
#[pyfunction]
#[pyo3(signature = (text, path=None, json=None), text_signature = "(text, path=\"<string>\", json=False)")]
fn parse_gain<'py>(py: Python<'py>, text: &Bound<'py, PyAny>, path: Option<&Bound<'py, PyAny>>, json: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let text = arg_str(text, "text")?;
    let path = or(path, "<string>".to_string(), |v| arg_str(v, "path"))?;
    let json = or(json, false, |v| arg_bool(v, "json"))?;
    let fmt = if json { crate::gainfile::Format::Json } else { crate::gainfile::Format::Toml };
    Ok(to_py2(py, &crate::gainfile::parse_gain(&text, &path, fmt)?))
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

/// Names of the built-in systems.
#[pyfunction]
fn builtin_systems() -> Vec<&'static str> {
    system::BUILTIN.to_vec()
}

/// The compiled module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RiplmiError", m.py().get_type::<RiplmiError>())?;
    m.add_class::<PySystem>()?;
    m.add_class::<PySynthesis>()?;
    m.add_class::<PyController>()?;
    m.add_class::<PyEstimator>()?;
    m.add_class::<PyRollout>()?;
    m.add_function(wrap_pyfunction!(run_rollouts, m)?)?;
    m.add_function(wrap_pyfunction!(cancel, m)?)?;
    analysis::register(m)?;
    m.add_function(wrap_pyfunction!(control_quality, m)?)?;
    m.add_function(wrap_pyfunction!(synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(max_loop_delay, m)?)?;
    m.add_function(wrap_pyfunction!(loop_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(spectral_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(spectral_abscissa_multi, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_systems, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(printed, m)?)?;
    m.add_function(wrap_pyfunction!(closed_loop_abscissa, m)?)?;
    m.add_function(wrap_pyfunction!(parse_gain, m)?)?;
    m.add_function(wrap_pyfunction!(limit, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
