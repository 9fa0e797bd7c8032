//! Bindings of the design stage: [`crate::system`] (the `System` class, built-in systems, the
//! Lipschitz check of a system's `L`), [`crate::synthesis`] (`synthesize`, `max_loop_delay`, the
//! `Synthesis` result), gain files ([`crate::gainfile`]) and the matrices printed in the paper
//! ([`crate::paper`]).
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use super::args::*;
use super::{interruptible, no_constructor, to_py1, to_py2};
use crate::error::Error;
use crate::lipschitz;
use crate::lmi::SolverSettings;
use crate::synthesis::{self, Method, Synthesis, SynthesisSettings};
use crate::system::{self, System, SystemOptions, Uncertainty};

/// A system of the form (1).
#[pyclass(name = "System", module = "riplmi._native", frozen)]
#[derive(Clone)]
pub struct PySystem {
    pub inner: System,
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
            if r.half_widths.len() != sys.nstates() {
                return Err(Error::invalid("region", format!("needs {} half-widths >= 0", sys.nstates())).into());
            }
            crate::lipschitz::check_half_widths("region", &r.half_widths)?;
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
    period: Option<&Bound<'_, PyAny>>,
    jitter: Option<&Bound<'_, PyAny>>,
    gain: Option<&Bound<'_, PyAny>>,
) -> PyResult<SynthesisSettings> {
    let d = SynthesisSettings::default();
    let gain = opt(gain, |v| arg_matrix(v, "gain"))?;
    let period = arg_opt_f64(period, "period")?;
    let jitter = arg_opt_f64(jitter, "jitter")?;
    let sampling = match (period, jitter) {
        (Some(period), j) => Some(synthesis::Sampling { period, jitter: j.unwrap_or(0.0) }),
        (None, Some(_)) => return Err(Error::invalid("jitter", "is a property of the sampled class: give the period too").into()),
        (None, None) => None,
    };
    let tol = or(tol, d.solver.tol, |v| arg_f64(v, "tol"))?;
    if !(tol.is_finite() && tol > 0.0) {
        return Err(Error::invalid("tol", "must be finite and > 0").into());
    }
    Ok(SynthesisSettings {
        margin: or(margin, d.margin, |v| arg_f64(v, "margin"))?,
        relative_margin: or(relative_margin, d.relative_margin, |v| arg_f64(v, "relative_margin"))?,
        loop_delay: arg_opt_f64(loop_delay, "loop_delay")?,
        sampling,
        gain,
        moderate_gain: or(moderate_gain, true, |v| arg_bool(v, "moderate_gain"))?,
        gamma_grid: or(gamma_grid, d.gamma_grid, |v| arg_vector(v, "gamma_grid"))?,
        dd_deltas: or(dd_deltas, d.dd_deltas, |v| arg_vector(v, "dd_deltas"))?,
        solver: SolverSettings { max_iter: or(max_iter, d.solver.max_iter, |v| arg_u32(v, "max_iter"))?, tol, ..d.solver },
    })
}

/// Synthesise `u = F x − B⁺ f(0)` for `system` by `method` (`paper`, `di`, `dd`, `dd-loop`); with
/// `gain` (`dd-loop` only) certify that gain instead (`Y = F X` imposed in the LMI).
#[pyfunction]
#[pyo3(signature = (system, method=None, *, margin=None, relative_margin=None, loop_delay=None, moderate_gain=None, gamma_grid=None, dd_deltas=None, max_iter=None, tol=None, period=None, jitter=None, gain=None),
       text_signature = "(system, method=\"di\", *, margin=None, relative_margin=None, loop_delay=None, moderate_gain=True, gamma_grid=None, dd_deltas=None, max_iter=None, tol=None, period=None, jitter=None, gain=None)")]
#[allow(clippy::too_many_arguments)]
pub fn synthesize(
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
    period: Option<&Bound<'_, PyAny>>,
    jitter: Option<&Bound<'_, PyAny>>,
    gain: Option<&Bound<'_, PyAny>>,
) -> PyResult<PySynthesis> {
    let sys = arg_system(system, "system")?.clone();
    let method = Method::parse(&or(method, "di".to_string(), |v| arg_str(v, "method"))?)?;
    let settings = settings_from(margin, relative_margin, loop_delay, moderate_gain, gamma_grid, dd_deltas, max_iter, tol, period, jitter, gain)?;
    synthesis::check_size(&sys, method, &settings)?;
    let r = interruptible(py, move || synthesis::synthesize(&sys, method, &settings))?;
    Ok(PySynthesis { inner: r })
}

/// The largest loop-delay bound with a verified `dd-loop` certificate: `(synthesis at it, search
/// JSON)`. With `gain` (m × n) the certificate is of that gain (`Y = F X` imposed), not a design.
#[pyfunction]
#[pyo3(signature = (system, *, upper=None, resolution=None, margin=None, relative_margin=None, moderate_gain=None, dd_deltas=None, max_iter=None, tol=None, period=None, jitter=None, gain=None),
       text_signature = "(system, *, upper=0.2, resolution=1e-4, margin=None, relative_margin=None, moderate_gain=True, dd_deltas=None, max_iter=None, tol=None, period=None, jitter=None, gain=None)")]
#[allow(clippy::too_many_arguments)]
pub fn max_loop_delay(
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
    period: Option<&Bound<'_, PyAny>>,
    jitter: Option<&Bound<'_, PyAny>>,
    gain: Option<&Bound<'_, PyAny>>,
) -> PyResult<(PySynthesis, String)> {
    let sys = arg_system(system, "system")?.clone();
    let upper = or(upper, 0.2, |v| arg_f64(v, "upper"))?;
    let resolution = or(resolution, 1e-4, |v| arg_f64(v, "resolution"))?;
    let settings = settings_from(margin, relative_margin, None, moderate_gain, None, dd_deltas, max_iter, tol, period, jitter, gain)?;
    let (r, search) = py.detach(move || synthesis::max_loop_delay(&sys, &settings, upper, resolution))?;
    Ok((PySynthesis { inner: r }, serde_json::to_string(&search).unwrap_or_default()))
}

/// The matrices printed in the paper for a system (`H, P, P1, F`), or None.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn printed<'py>(py: Python<'py>, system: &Bound<'py, PyAny>) -> PyResult<Option<Vec<(&'static str, Bound<'py, PyArray2<f64>>)>>> {
    let system = arg_str(system, "system")?;
    Ok(crate::paper::for_system(&system).map(|p| {
        vec![("H", to_py2(py, &p.H)), ("P", to_py2(py, &p.P)), ("P1", to_py2(py, &p.P1)), ("F", to_py2(py, &p.F))]
    }))
}

/// The gain `F` of a gain file's text (TOML, or JSON when `json`); `path` names it in errors.
#[pyfunction]
#[pyo3(signature = (text, path=None, json=None), text_signature = "(text, path=\"<string>\", json=False)")]
pub fn parse_gain<'py>(py: Python<'py>, text: &Bound<'py, PyAny>, path: Option<&Bound<'py, PyAny>>, json: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let text = arg_str(text, "text")?;
    let path = or(path, "<string>".to_string(), |v| arg_str(v, "path"))?;
    let json = or(json, false, |v| arg_bool(v, "json"))?;
    let fmt = if json { crate::gainfile::Format::Json } else { crate::gainfile::Format::Toml };
    Ok(to_py2(py, &crate::gainfile::parse_gain(&text, &path, fmt)?))
}

/// Names of the built-in systems.
#[pyfunction]
pub fn builtin_systems() -> Vec<&'static str> {
    system::BUILTIN.to_vec()
}
