//! PyO3 bindings: the compiled module `riplmi._native`.
//!
//! Wrapper classes hold an `inner` Rust value; every Rust [`Error`] becomes `RiplmiError`, a
//! subclass of `ValueError`; long solves release the GIL.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray1};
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

/// Run `f` with the GIL released and Python's signal handlers asked between chunks of the work
/// (every [`crate::limits::POLL`] at most): Ctrl-C (and SIGTERM, where the caller maps it to
/// KeyboardInterrupt) stops it within a fraction of a second with the handler's exception.
fn interruptible<T: Send>(py: Python<'_>, f: impl FnOnce() -> crate::Result<T> + Send) -> PyResult<T> {
    use std::sync::{Arc, Mutex};
    let pending: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
    let slot = pending.clone();
    let out = py.detach(move || {
        let hook = move || {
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

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A string argument, or a one-line `RiplmiError` naming the field (not a TypeError).
fn arg_str(v: &Bound<'_, PyAny>, field: &str) -> PyResult<String> {
    v.extract::<String>().map_err(|_| Error::invalid(field, format!("must be a string, got {}", type_name(v))).into())
}

/// An optional real-number argument (None: absent; a bool is no number), as [`arg_str`].
fn arg_opt_f64(v: Option<&Bound<'_, PyAny>>, field: &str) -> PyResult<Option<f64>> {
    match v {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(v) if v.is_instance_of::<pyo3::types::PyBool>() => Err(Error::invalid(field, "must be a number, got bool").into()),
        Some(v) => v.extract::<f64>().map(Some).map_err(|_| Error::invalid(field, format!("must be a number, got {}", type_name(v))).into()),
    }
}

fn to_py2<'py>(py: Python<'py>, M: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((M.nrows(), M.ncols()), |(i, j)| M[(i, j)]).into_pyarray(py)
}

fn to_py1<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_iter(v.iter().copied()).into_pyarray(py)
}

fn from_py2(a: &PyReadonlyArray2<f64>) -> DMatrix<f64> {
    let a = a.as_array();
    DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)])
}

/// A system of the form (1).
#[pyclass(name = "System", module = "riplmi._native", frozen)]
#[derive(Clone)]
pub struct PySystem {
    pub inner: System,
}

#[pymethods]
impl PySystem {
    /// A built-in system by name.
    #[staticmethod]
    #[pyo3(signature = (name, *, uncertainty_scale=None, lipschitz=None, tau=None))]
    fn builtin(
        name: &Bound<'_, PyAny>,
        uncertainty_scale: Option<&Bound<'_, PyAny>>,
        lipschitz: Option<&Bound<'_, PyAny>>,
        tau: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let name = arg_str(name, "system")?;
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
    #[pyo3(signature = (*, A, A1, B, C, L, tau, G=None, f0=None, DA=None, EA=None, DB=None, EB=None, disturbance_bound=0.0, name="custom", notes=None, region=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_matrices(
        A: PyReadonlyArray2<f64>,
        A1: PyReadonlyArray2<f64>,
        B: PyReadonlyArray2<f64>,
        C: PyReadonlyArray2<f64>,
        L: PyReadonlyArray2<f64>,
        tau: f64,
        G: Option<PyReadonlyArray2<f64>>,
        f0: Option<PyReadonlyArray1<f64>>,
        DA: Option<PyReadonlyArray2<f64>>,
        EA: Option<PyReadonlyArray2<f64>>,
        DB: Option<PyReadonlyArray2<f64>>,
        EB: Option<PyReadonlyArray2<f64>>,
        disturbance_bound: f64,
        name: &str,
        notes: Option<Vec<String>>,
        region: Option<Vec<f64>>,
    ) -> PyResult<Self> {
        let A = from_py2(&A);
        let B = from_py2(&B);
        let (n, m) = (A.nrows(), B.ncols());
        let mut u = Uncertainty::none(n, m);
        if let (Some(d), Some(e)) = (&DA, &EA) {
            u.DA = from_py2(d);
            u.EA = from_py2(e);
        } else if DA.is_some() != EA.is_some() {
            return Err(Error::invalid(if DA.is_some() { "EA" } else { "DA" }, "missing: give both DA and EA, or neither").into());
        }
        if let (Some(d), Some(e)) = (&DB, &EB) {
            u.DB = from_py2(d);
            u.EB = from_py2(e);
        } else if DB.is_some() != EB.is_some() {
            return Err(Error::invalid(if DB.is_some() { "EB" } else { "DB" }, "missing: give both DB and EB, or neither").into());
        }
        let sys = System {
            name: name.to_string(),
            A1: from_py2(&A1),
            C: from_py2(&C),
            L: from_py2(&L),
            G: G.as_ref().map_or_else(|| DMatrix::identity(n, n), from_py2),
            f0: f0.map_or_else(|| DVector::zeros(n), |v| DVector::from_iterator(v.len().unwrap_or(0), v.as_array().iter().copied())),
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
    fn f<'py>(&self, py: Python<'py>, x: Vec<f64>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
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
    #[pyo3(signature = (half_widths=None, samples=20000))]
    fn lipschitz_check(&self, half_widths: Option<Vec<f64>>, samples: usize) -> PyResult<String> {
        let n = self.inner.nstates();
        let region = match half_widths {
            Some(h) if h.len() != n => {
                return Err(Error::Dimension { field: "half_widths".into(), expected: format!("length {n}"), got: format!("length {}", h.len()) }.into())
            }
            Some(h) => system::Region { half_widths: h },
            None => self.inner.region.clone().unwrap_or(system::Region { half_widths: vec![10.0; n] }),
        };
        lipschitz::check_input(&self.inner, &region.half_widths, samples)?;
        let c = lipschitz::check(&self.inner, &region, samples);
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

#[allow(clippy::too_many_arguments)]
fn settings_from(
    margin: Option<f64>,
    relative_margin: Option<f64>,
    loop_delay: Option<f64>,
    moderate_gain: bool,
    gamma_grid: Option<Vec<f64>>,
    dd_deltas: Option<Vec<f64>>,
    max_iter: Option<u32>,
    tol: Option<f64>,
) -> PyResult<SynthesisSettings> {
    let d = SynthesisSettings::default();
    let tol = tol.unwrap_or(d.solver.tol);
    if !(tol.is_finite() && tol > 0.0) {
        return Err(Error::invalid("tol", "must be finite and > 0").into());
    }
    Ok(SynthesisSettings {
        margin: margin.unwrap_or(d.margin),
        relative_margin: relative_margin.unwrap_or(d.relative_margin),
        loop_delay,
        moderate_gain,
        gamma_grid: gamma_grid.unwrap_or(d.gamma_grid),
        dd_deltas: dd_deltas.unwrap_or(d.dd_deltas),
        solver: SolverSettings { max_iter: max_iter.unwrap_or(d.solver.max_iter), tol },
    })
}

/// Synthesise `u = F x − B⁺ f(0)` for `system` by `method` (`paper`, `di`, `dd`, `dd-loop`).
#[pyfunction]
#[pyo3(signature = (system, method="di", *, margin=None, relative_margin=None, loop_delay=None, moderate_gain=true, gamma_grid=None, dd_deltas=None, max_iter=None, tol=None))]
#[allow(clippy::too_many_arguments)]
fn synthesize(
    py: Python<'_>,
    system: &PySystem,
    method: &str,
    margin: Option<f64>,
    relative_margin: Option<f64>,
    loop_delay: Option<f64>,
    moderate_gain: bool,
    gamma_grid: Option<Vec<f64>>,
    dd_deltas: Option<Vec<f64>>,
    max_iter: Option<u32>,
    tol: Option<f64>,
) -> PyResult<PySynthesis> {
    let method = Method::parse(method)?;
    let settings = settings_from(margin, relative_margin, loop_delay, moderate_gain, gamma_grid, dd_deltas, max_iter, tol)?;
    let sys = system.inner.clone();
    synthesis::check_size(&sys, method, &settings)?;
    let r = interruptible(py, move || synthesis::synthesize(&sys, method, &settings))?;
    Ok(PySynthesis { inner: r })
}

/// The largest loop-delay bound with a verified `dd-loop` certificate: `(synthesis at it, search
/// JSON)`.
#[pyfunction]
#[pyo3(signature = (system, *, upper=0.2, resolution=1e-4, margin=None, relative_margin=None, moderate_gain=true, dd_deltas=None, max_iter=None, tol=None))]
#[allow(clippy::too_many_arguments)]
fn max_loop_delay(
    py: Python<'_>,
    system: &PySystem,
    upper: f64,
    resolution: f64,
    margin: Option<f64>,
    relative_margin: Option<f64>,
    moderate_gain: bool,
    dd_deltas: Option<Vec<f64>>,
    max_iter: Option<u32>,
    tol: Option<f64>,
) -> PyResult<(PySynthesis, String)> {
    let settings = settings_from(margin, relative_margin, None, moderate_gain, None, dd_deltas, max_iter, tol)?;
    let sys = system.inner.clone();
    let (r, search) = py.detach(move || synthesis::max_loop_delay(&sys, &settings, upper, resolution))?;
    Ok((PySynthesis { inner: r }, serde_json::to_string(&search).unwrap_or_default()))
}

/// Spectral abscissa of `ẋ = (A + Df(0)) x + A1 x(t − τ) + BF x(t − h)` (the loop delay `h`).
#[pyfunction]
fn loop_abscissa(system: &PySystem, F: PyReadonlyArray2<f64>, h: f64) -> PyResult<f64> {
    let F = from_py2(&F);
    system.inner.check_gain(&F)?;
    if !(h.is_finite() && h >= 0.0) {
        return Err(Error::invalid("h", "must be finite and >= 0").into());
    }
    Ok(crate::certificate::loop_abscissa(&system.inner, &F, h))
}

/// Spectral abscissa and rightmost roots of `ẋ = A0 x + A1 x(t − τ)`.
#[pyfunction]
#[pyo3(signature = (A0, A1, tau, *, nodes=spectrum::DEFAULT_NODES))]
fn spectral_abscissa(A0: PyReadonlyArray2<f64>, A1: PyReadonlyArray2<f64>, tau: f64, nodes: usize) -> PyResult<(f64, Vec<(f64, f64)>)> {
    let (A0, A1) = (from_py2(&A0), from_py2(&A1));
    let term = [(A1, tau)];
    spectrum::check_input(&A0, &term, nodes)?;
    let s = spectrum::spectrum(&A0, &term[0].0, tau, nodes);
    Ok((s.abscissa, s.roots.iter().map(|z| (z.re, z.im)).collect()))
}

/// Simulate `system` under `u = sat(F x − feedforward)` (see the crate's `dde` module).
/// Returns `(time, states, inputs, outputs, lyapunov or None, summary JSON)`.
#[pyfunction]
#[pyo3(signature = (system, F, feedforward, x0, *, dt, t_end, history=None, uncertainty=true, omega_a=3.0, omega_b=2.0, sgn_smoothing=None, divergence_bound=1e6, record_every=1, saturation=None, P=None, P1=None, R=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn simulate<'py>(
    py: Python<'py>,
    system: &PySystem,
    F: PyReadonlyArray2<f64>,
    feedforward: PyReadonlyArray1<f64>,
    x0: Vec<f64>,
    dt: f64,
    t_end: f64,
    history: Option<PyReadonlyArray2<f64>>,
    uncertainty: bool,
    omega_a: f64,
    omega_b: f64,
    sgn_smoothing: Option<f64>,
    divergence_bound: f64,
    record_every: usize,
    saturation: Option<f64>,
    P: Option<PyReadonlyArray2<f64>>,
    P1: Option<PyReadonlyArray2<f64>>,
    R: Option<PyReadonlyArray2<f64>>,
) -> PyResult<(
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Option<Bound<'py, PyArray1<f64>>>,
    String,
)> {
    if let Some(e) = sgn_smoothing {
        if !(e.is_finite() && e > 0.0) {
            return Err(Error::invalid("sgn_smoothing", "must be finite and > 0").into());
        }
    }
    let ff = DVector::from_iterator(feedforward.len().unwrap_or(0), feedforward.as_array().iter().copied());
    let ctrl = crate::controller::Controller::new(from_py2(&F), ff, saturation)?;
    let settings = crate::dde::SimSettings {
        dt,
        t_end,
        x0,
        history: history.as_ref().map(from_py2),
        uncertainty,
        omega_a,
        omega_b,
        sgn_smoothing,
        divergence_bound,
        record_every,
    };
    let functional = match (P, P1) {
        (Some(P), Some(P1)) => Some(crate::dde::Functional { P: from_py2(&P), P1: from_py2(&P1), R: R.as_ref().map(from_py2) }),
        (None, None) => None,
        _ => return Err(Error::invalid("P1", "give P and P1 together").into()),
    };
    if let Some(f) = &functional {
        let n = system.inner.nstates();
        for (name, M) in [("P", Some(&f.P)), ("P1", Some(&f.P1)), ("R", f.R.as_ref())] {
            if let Some(M) = M {
                if M.shape() != (n, n) {
                    return Err(Error::Dimension { field: name.into(), expected: format!("{n} x {n}"), got: format!("{} x {}", M.nrows(), M.ncols()) }.into());
                }
            }
        }
    }
    let sys = system.inner.clone();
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
fn printed<'py>(py: Python<'py>, system: &str) -> Option<Vec<(&'static str, Bound<'py, PyArray2<f64>>)>> {
    crate::paper::for_system(system).map(|p| {
        vec![("H", to_py2(py, &p.H)), ("P", to_py2(py, &p.P)), ("P1", to_py2(py, &p.P1)), ("F", to_py2(py, &p.F))]
    })
}

/// Spectral abscissa of the linearised closed loop `ẋ = (A + BF + Df(0)) x + A1 x(t − τ)`.
#[pyfunction]
fn closed_loop_abscissa(system: &PySystem, F: PyReadonlyArray2<f64>) -> PyResult<f64> {
    let F = from_py2(&F);
    system.inner.check_gain(&F)?;
    Ok(crate::certificate::closed_loop_abscissa(&system.inner, &F))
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
    #[pyo3(signature = (F, feedforward, *, saturation=None, measurement_delay_steps=0, actuation_delay_steps=0, nsim=1, estimator=None, catch=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        F: PyReadonlyArray2<f64>,
        feedforward: PyReadonlyArray1<f64>,
        saturation: Option<f64>,
        measurement_delay_steps: usize,
        actuation_delay_steps: usize,
        nsim: usize,
        estimator: Option<PyRef<'_, PyEstimator>>,
        catch: Option<(PyReadonlyArray2<f64>, f64, f64, [f64; 6], PyRef<'_, PyEstimator>)>,
    ) -> PyResult<Self> {
        let ff = DVector::from_iterator(feedforward.len().unwrap_or(0), feedforward.as_array().iter().copied());
        let law = crate::controller::Controller::new(from_py2(&F), ff, saturation)?;
        let est = match estimator {
            Some(e) => e.inner.clone(),
            None => crate::estimator::Estimator::state(law.nstates(), law.ninputs()),
        };
        let mut inner = crate::controller::LoopController::with_estimator(law, est, measurement_delay_steps, actuation_delay_steps, nsim)?;
        if let Some((P, level_in, level_out, g, est)) = catch {
            let swing = crate::controller::SwingUp { k_energy: g[0], k_theta: g[1], k_theta_dot: g[2], inertia: g[3], gravity: g[4], u_max: g[5] };
            inner = inner.with_catch(crate::controller::Catch { P: from_py2(&P), level_in, level_out, swing, estimator: est.inner.clone() })?;
        }
        Ok(PyController { inner })
    }
    /// The mode of loop `i` after its last step: 0 balance, 1 swing-up.
    #[pyo3(signature = (i=0))]
    fn mode(&self, i: usize) -> PyResult<u8> {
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
    /// given, the delayed measurement the law saw into `seen`; no allocation.
    #[pyo3(signature = (x, out, i=0, seen=None))]
    fn step_into(&mut self, x: PyReadonlyArray1<f64>, mut out: numpy::PyReadwriteArray1<f64>, i: usize, seen: Option<numpy::PyReadwriteArray1<f64>>) -> PyResult<()> {
        let (n, m, p) = (self.inner.law.nstates(), self.inner.law.ninputs(), self.inner.noutputs());
        let xs = x.as_slice().map_err(|_| Error::invalid("x", "must be a contiguous float64 array"))?;
        let us = out.as_slice_mut().map_err(|_| Error::invalid("out", "must be a contiguous float64 array"))?;
        if xs.len() != p || us.len() != m || i >= self.inner.nsim() {
            return Err(Error::Dimension { field: "x".into(), expected: format!("x of length {p}, out of length {m}, i < {}", self.inner.nsim()), got: format!("{}, {}, i = {i}", xs.len(), us.len()) }.into());
        }
        self.inner.step_into(i, xs, us);
        if let Some(mut seen) = seen {
            let ss = seen.as_slice_mut().map_err(|_| Error::invalid("seen", "must be a contiguous float64 array"))?;
            if ss.len() != n {
                return Err(Error::Dimension { field: "seen".into(), expected: format!("length {n}"), got: format!("length {}", ss.len()) }.into());
            }
            ss.copy_from_slice(self.inner.last_seen());
        }
        Ok(())
    }
    /// One control step of loop `i`; returns `u` (shape `(ninputs,)`).
    #[pyo3(signature = (x, i=0))]
    fn step<'py>(&mut self, py: Python<'py>, x: Vec<f64>, i: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (n, m) = (self.inner.noutputs(), self.inner.law.ninputs());
        if x.len() != n || i >= self.inner.nsim() {
            return Err(Error::Dimension { field: "x".into(), expected: format!("length {n}, i < {}", self.inner.nsim()), got: format!("length {}, i = {i}", x.len()) }.into());
        }
        let mut u = vec![0.0; m];
        self.inner.step_into(i, &x, &mut u);
        Ok(Array1::from_vec(u).into_pyarray(py))
    }
    /// One control step of every loop: `x` `(nsim, nstates)` in, `(nsim, ninputs)` out.
    fn step_batch<'py>(&mut self, py: Python<'py>, x: PyReadonlyArray2<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, m, k) = (self.inner.noutputs(), self.inner.law.ninputs(), self.inner.nsim());
        let shape = x.as_array().shape().to_vec();
        if shape != [k, n] {
            return Err(Error::Dimension { field: "x".into(), expected: format!("({k}, {n})"), got: format!("{shape:?}") }.into());
        }
        let xs: Vec<f64> = x.as_array().iter().copied().collect();
        let mut u = vec![0.0; k * m];
        self.inner.step_batch(&xs, &mut u);
        Ok(Array2::from_shape_vec((k, m), u).unwrap_or_else(|_| Array2::zeros((k, m))).into_pyarray(py))
    }
}

/// Spectral abscissa and rightmost roots of `ẋ = A0 x + Σ Aₖ x(t − τₖ)`, `delayed = [(Aₖ, τₖ)]`.
#[pyfunction]
#[pyo3(signature = (A0, delayed, *, nodes=spectrum::DEFAULT_NODES))]
fn spectral_abscissa_multi(A0: PyReadonlyArray2<f64>, delayed: Vec<(PyReadonlyArray2<f64>, f64)>, nodes: usize) -> PyResult<(f64, Vec<(f64, f64)>)> {
    let A0 = from_py2(&A0);
    let terms: Vec<(DMatrix<f64>, f64)> = delayed.iter().map(|(A, t)| (from_py2(A), *t)).collect();
    if terms.len() > 16 {
        return Err(Error::Limit { field: "delayed".into(), message: format!("{} delayed terms exceed the limit of 16", terms.len()) }.into());
    }
    spectrum::check_input(&A0, &terms, nodes)?;
    let s = spectrum::spectrum_multi(&A0, &terms, nodes);
    Ok((s.abscissa, s.roots.iter().map(|z| (z.re, z.im)).collect()))
}


/// A state estimator for the loop controller (see the crate's `estimator` module).
#[pyclass(name = "Estimator", module = "riplmi._native", frozen)]
pub struct PyEstimator {
    inner: crate::estimator::Estimator,
}

#[pymethods]
impl PyEstimator {
    /// The measurement is the whole state (`n` values), for `ninputs` inputs.
    #[staticmethod]
    fn state(n: usize, ninputs: usize) -> Self {
        PyEstimator { inner: crate::estimator::Estimator::state(n, ninputs) }
    }
    /// Positions measured at the state indices `positions`; each rate (the next index) by
    /// backward difference over `period`, low-passed at `cutoff_hz` when given.
    #[staticmethod]
    #[pyo3(signature = (n, ninputs, positions, period, cutoff_hz=None))]
    fn difference(n: usize, ninputs: usize, positions: Vec<usize>, period: f64, cutoff_hz: Option<f64>) -> PyResult<Self> {
        Ok(PyEstimator { inner: crate::estimator::Estimator::difference(n, ninputs, positions, period, cutoff_hz)? })
    }
    /// The current-estimator observer on `x⁺ = Φx + Γu + Γ_d x(k − d)`, `y = Cx`, gain `K`.
    #[staticmethod]
    #[pyo3(signature = (Phi, Gamma, Gd, C, K, delay, period))]
    fn observer(Phi: PyReadonlyArray2<f64>, Gamma: PyReadonlyArray2<f64>, Gd: PyReadonlyArray2<f64>, C: PyReadonlyArray2<f64>, K: PyReadonlyArray2<f64>, delay: usize, period: f64) -> PyResult<Self> {
        Ok(PyEstimator { inner: crate::estimator::Estimator::observer(from_py2(&Phi), from_py2(&Gamma), from_py2(&Gd), from_py2(&C), from_py2(&K), delay, period)? })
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
    fn wrapping(&self, wrap: Vec<usize>) -> PyResult<Self> {
        Ok(PyEstimator { inner: self.inner.clone().wrapping(wrap)? })
    }
}

/// Control-quality figures of `u` (`(N, m)`) at `time` over `t >= transient`, as JSON.
#[pyfunction]
#[pyo3(signature = (time, u, *, transient, u_max=None, window=crate::metrics::HF_WINDOW))]
fn control_quality(time: PyReadonlyArray1<f64>, u: PyReadonlyArray2<f64>, transient: f64, u_max: Option<f64>, window: f64) -> PyResult<String> {
    let t: Vec<f64> = time.as_array().iter().copied().collect();
    let shape = u.as_array().shape().to_vec();
    if shape[0] != t.len() {
        return Err(Error::Dimension { field: "u".into(), expected: format!("{} rows (one per time)", t.len()), got: format!("{}", shape[0]) }.into());
    }
    let us: Vec<f64> = u.as_array().iter().copied().collect();
    let q = crate::metrics::control_quality(&t, &us, shape[1], transient, u_max, window)?;
    Ok(serde_json::to_string(&q).unwrap_or_default())
}

fn array_ptr<'py, T: numpy::Element>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<(*mut T, usize)> {
    use numpy::{PyArrayMethods, PyUntypedArrayMethods};
    let a = obj.getattr(name)?;
    let a = a.cast::<numpy::PyArrayDyn<T>>().map_err(|_| Error::invalid(name, "is not an array of the expected type"))?;
    if !a.is_c_contiguous() {
        return Err(Error::invalid(name, "is not contiguous").into());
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
    #[pyo3(signature = (model, data, controller, *, libmujoco, version, steps, dt, every, latency, tau_steps, coupling, motor, play, pendulum, counts, arm_encoder_on_arm, rates, stiction, jitter, noise, fall_angle, poses, x0, disturbance=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &Bound<'_, PyAny>,
        data: &Bound<'_, PyAny>,
        controller: PyRef<'_, PyController>,
        libmujoco: &str,
        version: i32,
        steps: usize,
        dt: f64,
        every: usize,
        latency: usize,
        tau_steps: usize,
        coupling: f64,
        motor: usize,
        play: Option<usize>,
        pendulum: usize,
        counts: (u32, u32),
        arm_encoder_on_arm: bool,
        rates: bool,
        stiction: Option<(f64, f64, f64)>,
        jitter: Option<PyReadonlyArray1<f64>>,
        noise: Option<PyReadonlyArray2<f64>>,
        fall_angle: f64,
        poses: Option<(usize, usize, usize)>,
        x0: [f64; 4],
        disturbance: Option<(f64, f64, bool, f64)>,
    ) -> PyResult<Self> {
        let step_fn = crate::rollout::mj_step_of(libmujoco, version)?;
        let addr = |o: &Bound<'_, PyAny>| -> PyResult<usize> { o.getattr("_address")?.extract::<usize>() };
        let (qpos, nq) = array_ptr::<f64>(data, "qpos")?;
        let (qvel, nv) = array_ptr::<f64>(data, "qvel")?;
        let (ctrl, nu) = array_ptr::<f64>(data, "ctrl")?;
        let (qfrc, nv2) = array_ptr::<f64>(data, "qfrc_applied")?;
        let (fl, nfl) = array_ptr::<f64>(model, "dof_frictionloss")?;
        let (xpos, _) = array_ptr::<f64>(data, "xpos")?;
        let (xquat, _) = array_ptr::<f64>(data, "xquat")?;
        let w = data.getattr("warning")?.getattr("number")?;
        let w = w.cast::<numpy::PyArray1<i32>>().map_err(|_| Error::invalid("warning", "is not an int32 array"))?;
        use numpy::{PyArrayMethods, PyUntypedArrayMethods};
        let stride = w.strides()[0];
        if stride <= 0 || stride % 4 != 0 {
            return Err(Error::invalid("warning", "unexpected stride").into());
        }
        if nu < 1 || nq < nv || nv2 != nv || nfl != nv {
            return Err(Error::invalid("model", "not the RIP model (needs ctrl[0] and matching dof arrays)").into());
        }
        let ptr = crate::rollout::MjPointers {
            model: addr(model)? as *const std::ffi::c_void,
            data: addr(data)? as *mut std::ffi::c_void,
            qpos, qvel, ctrl, qfrc_applied: qfrc, nv, dof_frictionloss: fl, xpos, xquat,
            warning_number: w.data() as *const i32, warning_stride: (stride / 4) as usize, nwarning: PyUntypedArrayMethods::len(w),
        };
        let plan = crate::rollout::Plan {
            steps, dt, every, latency, tau_steps, coupling, motor, play, pendulum, counts, arm_encoder_on_arm, rates, stiction,
            jitter: jitter.map(|j| j.as_array().iter().copied().collect()),
            noise: noise.map(|j| j.as_array().iter().copied().collect()),
            fall_angle, poses, x0, disturbance,
        };
        // SAFETY: the addresses come from live MjModel/MjData objects kept alive by `_keep`
        let inner = unsafe { crate::rollout::Rollout::new(plan, ptr, step_fn, controller.inner.clone())? };
        Ok(PyRollout { inner, _keep: (model.clone().unbind(), data.clone().unbind()) })
    }
    /// Advance by up to `max_samples` samples without the GIL; True when the rollout is over.
    fn advance(&mut self, py: Python<'_>, max_samples: usize) -> bool {
        let r = &mut self.inner;
        py.detach(move || r.advance(max_samples))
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
    #[pyo3(signature = (start=0))]
    fn record<'py>(&self, py: Python<'py>, start: usize) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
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
#[pyo3(signature = (rollouts, threads=1))]
fn run_rollouts(py: Python<'_>, rollouts: Vec<PyRefMut<'_, PyRollout>>, threads: usize) {
    let mut rs = rollouts;
    let mut refs: Vec<&mut crate::rollout::Rollout> = rs.iter_mut().map(|r| &mut r.inner).collect();
    py.detach(|| crate::rollout::run_all(&mut refs, threads));
}

/// The gain `F` of a gain file's text (TOML, or JSON when `json`); `path` names it in errors.
#[pyfunction]
#[pyo3(signature = (text, path="<string>", json=false))]
fn parse_gain<'py>(py: Python<'py>, text: &str, path: &str, json: bool) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let fmt = if json { crate::gainfile::Format::Json } else { crate::gainfile::Format::Toml };
    Ok(to_py2(py, &crate::gainfile::parse_gain(text, path, fmt)?))
}

/// A limit of `riplmi::limits` by name (`MAX_STEPS`, ...), after `RIPLMI_<NAME>` overrides.
#[pyfunction]
fn limit(name: &str) -> PyResult<usize> {
    use crate::limits as l;
    let default = match name {
        "MAX_STEPS" => l::MAX_STEPS,
        "MAX_STATES" => l::MAX_STATES,
        "MAX_INPUTS" => l::MAX_INPUTS,
        "MAX_SYNTH_STATES" => l::MAX_SYNTH_STATES,
        "MAX_SPECTRUM_SIDE" => l::MAX_SPECTRUM_SIDE,
        "MAX_LIPSCHITZ_SAMPLES" => l::MAX_LIPSCHITZ_SAMPLES,
        "MAX_DELAY_STEPS" => l::MAX_DELAY_STEPS,
        "MAX_BUFFER_VALUES" => l::MAX_BUFFER_VALUES,
        "MAX_FILE_BYTES" => l::MAX_FILE_BYTES,
        _ => return Err(Error::Unknown { field: "limit".into(), what: "limit".into(), name: name.into(), known: "MAX_STEPS, MAX_STATES, ...".into() }.into()),
    };
    Ok(l::limit(name, default)?)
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
