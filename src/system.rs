//! Systems: the paper's plant (1),
//!
//! `ẋ = f(x) + (A + ΔA) x + A1 x(t − τ) + (B + ΔB) u`,  `y = C x`,
//!
//! with `φ = f(x) − f(0) = G ψ(x)`, `ψᵀψ ≤ xᵀLᵀLx` (the sector form (4) of the Lipschitz bound),
//! `ΔA = D_A Δ_A E_A`, `ΔB = D_B Δ_B E_B`, `Δᵀ Δ ⪯ I`, and optionally a bounded disturbance `w`
//! (`‖w‖ ≤ disturbance_bound`) that is not part of `φ`.
//!
//! Built-in systems: `example-a` (system (8)), `rip-paper` (system (12) as printed) and
//! `rip-linearized` (system (12) with `25.54 x1` moved into `A`, the Coulomb term as `w`).
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::linalg::{all_finite, diag, mat, pinv, to_rows};

/// Names of the built-in systems.
pub const BUILTIN: [&str; 3] = ["example-a", "rip-paper", "rip-linearized"];

/// `sgn` with `sgn(0) = 0`.
pub fn sgn(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The nonlinearity `f` of a system, where it is known in closed form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Nonlinearity {
    /// `f = [0.2 cos x1, 0.3 √(x2² + 5), 0.4 sin x3]` of (8).
    ExampleA,
    /// `f` of (12) as printed, `sgn(0) = 0`.
    RipPaper,
    /// The part of (12)'s `f` left after `25.54 x1` moved into `A` and without the Coulomb term.
    RipResidual,
    /// Only `f(0)` and `L` are known (a system read from a file).
    Unknown,
}

impl Nonlinearity {
    /// `f(x)`, or `None` where only `f(0)` is known.
    pub fn eval(&self, x: &[f64]) -> Option<DVector<f64>> {
        match self {
            Nonlinearity::ExampleA => Some(DVector::from_vec(vec![
                0.2 * x[0].cos(),
                0.3 * (x[1] * x[1] + 5.0).sqrt(),
                0.4 * x[2].sin(),
            ])),
            Nonlinearity::RipPaper => {
                let (s1, c1) = x[0].sin_cos();
                Some(DVector::from_vec(vec![
                    0.0,
                    s1 * c1 * x[3] * x[3] + 25.54 * s1,
                    0.0,
                    0.072 * s1 * x[1] * x[1]
                        - 0.072 * (2.0 * x[0]).sin() * x[1] * x[3]
                        - 0.43 * sgn(x[3]),
                ]))
            }
            Nonlinearity::RipResidual => {
                let (s1, c1) = x[0].sin_cos();
                Some(DVector::from_vec(vec![
                    0.0,
                    s1 * c1 * x[3] * x[3] + 25.54 * (s1 - x[0]),
                    0.0,
                    0.072 * s1 * x[1] * x[1] - 0.072 * (2.0 * x[0]).sin() * x[1] * x[3],
                ]))
            }
            Nonlinearity::Unknown => None,
        }
    }

    /// The plant's whole nonlinearity in this system's coordinates, into `out`, for simulation:
    /// `f` of (8), `f` of (12), or for `rip-linearized` the residual plus the Coulomb term
    /// `−0.43 sgn(x4)` (so both RIP systems simulate the same plant). `sgn(0) = 0`; with
    /// `smoothing = Some(ε)` it is `tanh(v/ε)`. Where `f` is unknown it is the constant `f(0)`.
    pub fn eval_plant_into(&self, x: &[f64], f0: &[f64], smoothing: Option<f64>, out: &mut [f64]) {
        let sgn = |v: f64| match smoothing {
            Some(eps) => (v / eps).tanh(),
            None => sgn(v),
        };
        match self {
            Nonlinearity::ExampleA => {
                out[0] = 0.2 * x[0].cos();
                out[1] = 0.3 * (x[1] * x[1] + 5.0).sqrt();
                out[2] = 0.4 * x[2].sin();
            }
            Nonlinearity::RipPaper | Nonlinearity::RipResidual => {
                let (s1, c1) = x[0].sin_cos();
                let lin = if *self == Nonlinearity::RipResidual { x[0] } else { 0.0 };
                out[0] = 0.0;
                out[1] = s1 * c1 * x[3] * x[3] + 25.54 * (s1 - lin);
                out[2] = 0.0;
                out[3] = 0.072 * s1 * x[1] * x[1] - 0.072 * (2.0 * x[0]).sin() * x[1] * x[3] - 0.43 * sgn(x[3]);
            }
            Nonlinearity::Unknown => out.copy_from_slice(f0),
        }
    }

    /// The largest jump of the simulated `f` across a discontinuity (`|f(v⁺) − f(v⁻)|`, summed over
    /// the discontinuous terms): `2 · 0.43` for the Coulomb term `−0.43 sgn(x4)` of both RIP systems
    /// (smoothed or not), 0 where `f` is continuous. A fixed-step method chatters across such a
    /// surface by up to about one step's worth of it, `dt · jump`.
    pub fn jump(&self) -> f64 {
        match self {
            Nonlinearity::RipPaper | Nonlinearity::RipResidual => 2.0 * 0.43,
            Nonlinearity::ExampleA | Nonlinearity::Unknown => 0.0,
        }
    }

    /// Jacobian of the smooth part of `f` at `x = 0` (the Coulomb term's is taken as 0), used
    /// for the linearisation; zero where `f` is unknown.
    pub fn jacobian_at_zero(&self, n: usize) -> DMatrix<f64> {
        let mut J = DMatrix::zeros(n, n);
        match self {
            Nonlinearity::ExampleA => J[(2, 2)] = 0.4,
            Nonlinearity::RipPaper => J[(1, 0)] = 25.54,
            Nonlinearity::RipResidual | Nonlinearity::Unknown => {}
        }
        J
    }
}

/// Norm-bounded uncertainty `ΔA = D_A Δ_A E_A`, `ΔB = D_B Δ_B E_B`; empty matrices mean none.
#[derive(Debug, Clone)]
pub struct Uncertainty {
    /// `n × kA`.
    pub DA: DMatrix<f64>,
    /// `lA × n`.
    pub EA: DMatrix<f64>,
    /// `n × kB`.
    pub DB: DMatrix<f64>,
    /// `lB × m`.
    pub EB: DMatrix<f64>,
}

impl Uncertainty {
    /// No uncertainty for `n` states and `m` inputs.
    pub fn none(n: usize, m: usize) -> Self {
        Uncertainty {
            DA: DMatrix::zeros(n, 0),
            EA: DMatrix::zeros(0, n),
            DB: DMatrix::zeros(n, 0),
            EB: DMatrix::zeros(0, m),
        }
    }

    /// True when `ΔA` is present.
    pub fn has_a(&self) -> bool {
        self.DA.ncols() > 0 && self.EA.nrows() > 0
    }

    /// True when `ΔB` is present.
    pub fn has_b(&self) -> bool {
        self.DB.ncols() > 0 && self.EB.nrows() > 0
    }
}

pub use crate::lipschitz::Region;

impl crate::lipschitz::Residual for System {
    fn nstates(&self) -> usize {
        System::nstates(self)
    }
    fn psi(&self, x: &[f64]) -> Option<DVector<f64>> {
        System::psi(self, x)
    }
    fn lipschitz_matrix(&self) -> &DMatrix<f64> {
        &self.L
    }
}

/// A system of the form (1).
#[derive(Debug, Clone)]
pub struct System {
    /// Name.
    pub name: String,
    /// `n × n`.
    pub A: DMatrix<f64>,
    /// `n × n`, the delayed state's matrix.
    pub A1: DMatrix<f64>,
    /// `n × m`.
    pub B: DMatrix<f64>,
    /// `p × n`.
    pub C: DMatrix<f64>,
    /// Delay `τ ≥ 0`, seconds.
    pub tau: f64,
    /// Lipschitz matrix, `n × n`.
    pub L: DMatrix<f64>,
    /// Input matrix of the nonlinearity, `n × q` (`φ = G ψ`).
    pub G: DMatrix<f64>,
    /// `f(0)`.
    pub f0: DVector<f64>,
    /// Norm-bounded uncertainty.
    pub uncertainty: Uncertainty,
    /// `f` where known.
    pub nonlinearity: Nonlinearity,
    /// Bound on a disturbance outside `φ` (0 when none).
    pub disturbance_bound: f64,
    /// Region on which `L` is claimed to bound `f`; `None` for a global claim.
    pub region: Option<Region>,
    /// Facts about the system worth reporting.
    pub notes: Vec<String>,
}

/// Options of the built-in systems.
#[derive(Debug, Clone, Copy)]
pub struct SystemOptions {
    /// Multiplies the uncertainty of `example-a` (10 for the paper's second scenario).
    pub uncertainty_scale: f64,
    /// `ℓ` of `rip-linearized` (`L = ℓ I`).
    pub lipschitz: f64,
    /// Overrides the delay when set.
    pub tau: Option<f64>,
}

impl Default for SystemOptions {
    fn default() -> Self {
        SystemOptions {
            uncertainty_scale: 1.0,
            lipschitz: 1.0,
            tau: None,
        }
    }
}

/// `ΔA` amplitude of (8): `ΔA(t) = dA sin 3t`.
pub fn example_a_dA() -> DMatrix<f64> {
    mat(3, 3, &[0.027, 0.0345, 0.038, 0.02, 0.017, 0.034, 0.0335, 0.0325, 0.0455])
}

/// `ΔB` amplitude of (8): `ΔB(t) = dB cos 2t` (`dB = 0.2 B`).
pub fn example_a_dB() -> DMatrix<f64> {
    mat(
        3,
        4,
        &[
            0.0024, 0.0026, 0.0028, 0.0032, 0.002, 0.0028, 0.002, 0.0, 0.0026, 0.0034, 0.0036,
            0.0022,
        ],
    )
}

/// Samples per box in the region search of `rip-linearized`.
pub const RIP_REGION_SAMPLES: usize = 4000;

/// The half-width of `rip-linearized`'s region for `ℓ` ([`crate::lipschitz::largest_region`],
/// a few hundred thousand residual samples), found once per `ℓ` in a process: the search is
/// deterministic (its samples are seeded), so the remembered value is the one it would find again.
/// A search that a request to stop cut short is not remembered.
fn rip_region_of(sys: &System, ell: f64) -> f64 {
    static FOUND: std::sync::OnceLock<std::sync::Mutex<std::collections::HashMap<u64, f64>>> = std::sync::OnceLock::new();
    let found = FOUND.get_or_init(Default::default);
    if let Some(&r) = found.lock().unwrap_or_else(|e| e.into_inner()).get(&ell.to_bits()) {
        return r;
    }
    match crate::lipschitz::try_largest_region(sys, rip_region, std::f64::consts::PI, RIP_REGION_SAMPLES) {
        Ok(r) => {
            found.lock().unwrap_or_else(|e| e.into_inner()).insert(ell.to_bits(), r);
            r
        }
        // a request to stop ended the search: no region (the command is stopping), not kept
        Err(_) => 0.0,
    }
}

/// Region on which `rip-linearized`'s `L = ℓ I` is searched for: `|α|, |α̇|, |θ̇| ≤ r`, `θ` free.
pub fn rip_region(r: f64) -> Region {
    Region {
        half_widths: vec![r, r, f64::INFINITY, r],
    }
}

impl System {
    /// A built-in system by name.
    pub fn builtin(name: &str, opts: SystemOptions) -> Result<System> {
        if !(opts.uncertainty_scale.is_finite() && opts.uncertainty_scale >= 0.0) {
            return Err(Error::invalid("uncertainty_scale", "must be finite and >= 0"));
        }
        if !(opts.lipschitz.is_finite() && opts.lipschitz > 0.0) {
            return Err(Error::invalid("lipschitz", "must be finite and > 0"));
        }
        let mut sys = match name {
            "example-a" => Self::example_a(opts.uncertainty_scale),
            "rip-paper" => Self::rip_paper(),
            "rip-linearized" => Self::rip_linearized(opts.lipschitz),
            _ => {
                return Err(Error::Unknown {
                    field: "system".into(),
                    what: "system".into(),
                    name: name.into(),
                    known: BUILTIN.join(", "),
                })
            }
        };
        if let Some(tau) = opts.tau {
            sys.tau = tau;
        }
        sys.validate()?;
        Ok(sys)
    }

    /// System (8), `L = diag(0.2, 0.3, 0.4)`, uncertainty factorised as `D = s·d`, `E = I`.
    pub fn example_a(scale: f64) -> System {
        let n = 3;
        let B = mat(
            3,
            4,
            &[0.012, 0.013, 0.014, 0.016, 0.01, 0.014, 0.01, 0.0, 0.013, 0.017, 0.018, 0.011],
        );
        let uncertainty = if scale > 0.0 {
            Uncertainty {
                DA: example_a_dA() * scale,
                EA: DMatrix::identity(3, 3),
                DB: example_a_dB() * scale,
                EB: DMatrix::identity(4, 4),
            }
        } else {
            Uncertainty::none(3, 4)
        };
        System {
            name: "example-a".into(),
            A: mat(3, 3, &[0.1, 0.2, 0.3, 0.1, 0.1, -0.5, 0.3, -0.4, -0.3]),
            A1: mat(3, 3, &[0.0, 0.01, -0.01, 0.05, -0.04, 0.0, 0.01, 0.02, -0.03]),
            B,
            C: mat(2, 3, &[1.5, 2.0, 1.25, 0.84, 0.5, 0.2]),
            tau: 2.0,
            L: diag(&[0.2, 0.3, 0.4]),
            G: DMatrix::identity(n, n),
            f0: DVector::from_vec(vec![0.2, 0.3 * 5f64.sqrt(), 0.0]),
            uncertainty,
            nonlinearity: Nonlinearity::ExampleA,
            disturbance_bound: 0.0,
            region: None,
            notes: vec![format!(
                "uncertainty of (8) factorised as D_A = {scale}·dA, E_A = I, Δ_A = sin(3t) I; \
                 D_B = {scale}·dB, E_B = I, Δ_B = cos(2t) I"
            )],
        }
    }

    fn rip_A() -> DMatrix<f64> {
        mat(
            4,
            4,
            &[
                0.0, 1.0, 0.0, 0.0, 0.0, -0.056, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -0.52,
                -4.34,
            ],
        )
    }

    fn rip_A1() -> DMatrix<f64> {
        let mut A1 = DMatrix::zeros(4, 4);
        for j in 0..4 {
            A1[(3, j)] = 0.93;
        }
        A1
    }

    /// System (12) exactly as printed, with the paper's `L = diag(0.2, 0.3, 0.4, 0.8)`.
    pub fn rip_paper() -> System {
        System {
            name: "rip-paper".into(),
            A: Self::rip_A(),
            A1: Self::rip_A1(),
            B: mat(4, 1, &[0.2, 0.1, 0.1, 1.94]),
            C: mat(1, 4, &[1.0, 0.0, 0.0, 0.0]),
            tau: 2.0,
            L: diag(&[0.2, 0.3, 0.4, 0.8]),
            G: DMatrix::identity(4, 4),
            f0: DVector::zeros(4),
            uncertainty: Uncertainty::none(4, 1),
            nonlinearity: Nonlinearity::RipPaper,
            disturbance_bound: 0.0,
            region: Some(Region {
                half_widths: vec![std::f64::consts::PI, 5.0, std::f64::consts::PI, 5.0],
            }),
            notes: vec![
                "f of (12) contains 25.54 sin x1 (slope 25.54 at 0), quadratic velocity terms \
                 and the discontinuous -0.43 sgn(x4): the printed L cannot bound it"
                    .into(),
            ],
        }
    }

    /// System (12) with `25.54 x1` in `A`, `φ = G ψ` the residual on rows 2 and 4, `L = ℓ I`,
    /// and the Coulomb term `−0.43 sgn(x4)` as a bounded disturbance.
    pub fn rip_linearized(ell: f64) -> System {
        let mut sys = Self::rip_linearized_unchecked(ell);
        let r = rip_region_of(&sys, ell);
        sys.region = Some(rip_region(r));
        sys.notes.push(format!(
            "L = {ell} I bounds psi (sector form (4)) on |alpha|, |alpha_dot|, |theta_dot| <= {r:.4} \
             (theta free), found by bisection over {RIP_REGION_SAMPLES} samples per box; outside it the bound fails"
        ));
        sys
    }

    /// [`System::rip_linearized`] without the search for its region.
    fn rip_linearized_unchecked(ell: f64) -> System {
        let mut A = Self::rip_A();
        A[(1, 0)] = 25.54;
        let mut G = DMatrix::zeros(4, 2);
        G[(1, 0)] = 1.0;
        G[(3, 1)] = 1.0;
        System {
            name: "rip-linearized".into(),
            A,
            A1: Self::rip_A1(),
            B: mat(4, 1, &[0.2, 0.1, 0.1, 1.94]),
            C: mat(1, 4, &[1.0, 0.0, 0.0, 0.0]),
            tau: 2.0,
            L: DMatrix::identity(4, 4) * ell,
            G,
            f0: DVector::zeros(4),
            uncertainty: Uncertainty::none(4, 1),
            nonlinearity: Nonlinearity::RipResidual,
            disturbance_bound: 0.43,
            region: Some(rip_region(0.0)),
            notes: vec![
                "25.54 x1 moved into A; psi = rows 2 and 4 of the residual (G = [e2 e4]); \
                 -0.43 sgn(x4) is a bounded disturbance (|w| <= 0.43), not part of phi"
                    .into(),
            ],
        }
    }

    /// Number of states.
    pub fn nstates(&self) -> usize {
        self.A.nrows()
    }

    /// Number of inputs.
    pub fn ninputs(&self) -> usize {
        self.B.ncols()
    }

    /// Check shapes, finiteness and ranges; the first problem found is the error.
    pub fn validate(&self) -> Result<()> {
        let n = self.A.nrows();
        let m = self.B.ncols();
        let dim = |field: &str, M: &DMatrix<f64>, r: Option<usize>, c: Option<usize>| {
            let ok = r.is_none_or(|r| M.nrows() == r) && c.is_none_or(|c| M.ncols() == c);
            if ok {
                Ok(())
            } else {
                let want = |v: Option<usize>| v.map_or("k".to_string(), |v| v.to_string());
                Err(Error::Dimension {
                    field: field.into(),
                    expected: format!("{} x {}", want(r), want(c)),
                    got: format!("{} x {}", M.nrows(), M.ncols()),
                })
            }
        };
        if n == 0 {
            return Err(Error::invalid("A", "must have at least one state"));
        }
        {
            use crate::limits::{require, MAX_INPUTS, MAX_STATES};
            require("A", n as f64, "MAX_STATES", MAX_STATES, "states:")?;
            let u = &self.uncertainty;
            for (field, k) in [("B", self.B.ncols()), ("C", self.C.nrows()), ("G", self.G.ncols()),
                               ("DA", u.DA.ncols()), ("EA", u.EA.nrows()), ("DB", u.DB.ncols()), ("EB", u.EB.nrows())] {
                require(field, k as f64, "MAX_INPUTS", MAX_INPUTS, "an inner dimension of")?;
            }
        }
        dim("A", &self.A, Some(n), Some(n))?;
        dim("A1", &self.A1, Some(n), Some(n))?;
        dim("B", &self.B, Some(n), None)?;
        dim("C", &self.C, None, Some(n))?;
        if self.L.nrows() != self.L.ncols() {
            return Err(Error::Dimension {
                field: "L".into(),
                expected: "a square matrix".into(),
                got: format!("{} x {}", self.L.nrows(), self.L.ncols()),
            });
        }
        dim("L", &self.L, Some(n), Some(n))?;
        dim("G", &self.G, Some(n), None)?;
        if self.f0.len() != n {
            return Err(Error::Dimension {
                field: "f0".into(),
                expected: format!("length {n}"),
                got: format!("length {}", self.f0.len()),
            });
        }
        let u = &self.uncertainty;
        dim("DA", &u.DA, Some(n), None)?;
        dim("EA", &u.EA, None, Some(n))?;
        dim("DB", &u.DB, Some(n), None)?;
        dim("EB", &u.EB, None, Some(m))?;
        for (field, M) in [
            ("A", &self.A),
            ("A1", &self.A1),
            ("B", &self.B),
            ("C", &self.C),
            ("L", &self.L),
            ("G", &self.G),
            ("DA", &u.DA),
            ("EA", &u.EA),
            ("DB", &u.DB),
            ("EB", &u.EB),
        ] {
            if !all_finite(M) {
                return Err(Error::NonFinite { field: field.into() });
            }
        }
        if !self.f0.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite { field: "f0".into() });
        }
        if !self.tau.is_finite() {
            return Err(Error::NonFinite { field: "tau".into() });
        }
        if self.tau < 0.0 {
            return Err(Error::invalid("tau", format!("must be >= 0, got {}", self.tau)));
        }
        if !(self.disturbance_bound.is_finite() && self.disturbance_bound >= 0.0) {
            return Err(Error::invalid("disturbance_bound", "must be finite and >= 0"));
        }
        Ok(())
    }

    /// Check that a gain `F` fits the system (`ninputs × nstates`, finite).
    pub fn check_gain(&self, F: &DMatrix<f64>) -> Result<()> {
        let (m, n) = (self.ninputs(), self.nstates());
        if F.shape() != (m, n) {
            return Err(Error::Dimension {
                field: "F".into(),
                expected: format!("{m} x {n}"),
                got: format!("{} x {}", F.nrows(), F.ncols()),
            });
        }
        if !all_finite(F) {
            return Err(Error::NonFinite { field: "F".into() });
        }
        Ok(())
    }

    /// `B⁺`: the right inverse `Bᵀ(BBᵀ)⁻¹` when `B` has full row rank, else Moore–Penrose.
    pub fn b_inverse(&self) -> DMatrix<f64> {
        pinv(&self.B)
    }

    /// `ψ(x)` with `f(x) − f(0) = G ψ(x)` (`ψ = G⁺ (f(x) − f(0))`), where `f` is known.
    pub fn psi(&self, x: &[f64]) -> Option<DVector<f64>> {
        let f = self.nonlinearity.eval(x)?;
        let f00 = self.nonlinearity.eval(&vec![0.0; x.len()])?;
        Some(pinv(&self.G) * (f - f00))
    }
}

/// A system file: matrices as arrays of rows (the format of `riplmi system show`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemFile {
    /// Name.
    #[serde(default)]
    pub name: Option<String>,
    /// Delay.
    pub tau: f64,
    pub A: Vec<Vec<f64>>,
    pub A1: Vec<Vec<f64>>,
    pub B: Vec<Vec<f64>>,
    pub C: Vec<Vec<f64>>,
    pub L: Vec<Vec<f64>>,
    /// Default: identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub G: Option<Vec<Vec<f64>>>,
    /// Default: zeros.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f0: Option<Vec<f64>>,
    /// Default: 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance_bound: Option<f64>,
    /// Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<UncertaintyFile>,
}

/// The `[uncertainty]` table of a system file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintyFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub DA: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub EA: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub DB: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub EB: Option<Vec<Vec<f64>>>,
}

/// Rows to a matrix; `cols` is used when there are no rows.
fn from_rows(field: &str, rows: &[Vec<f64>], cols: usize) -> Result<DMatrix<f64>> {
    if rows.is_empty() {
        return Ok(DMatrix::zeros(0, cols));
    }
    let c = rows[0].len();
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != c) {
        return Err(Error::Dimension {
            field: field.into(),
            expected: format!("every row of length {c}"),
            got: format!("row {} of length {}", i + 1, r.len()),
        });
    }
    let data: Vec<f64> = rows.iter().flatten().copied().collect();
    Ok(DMatrix::from_row_slice(rows.len(), c, &data))
}

impl SystemFile {
    /// The system file of a system.
    pub fn from_system(sys: &System) -> SystemFile {
        let u = &sys.uncertainty;
        let opt = |M: &DMatrix<f64>| (!M.is_empty()).then(|| to_rows(M));
        let unc = UncertaintyFile {
            DA: opt(&u.DA).filter(|_| u.has_a()),
            EA: opt(&u.EA).filter(|_| u.has_a()),
            DB: opt(&u.DB).filter(|_| u.has_b()),
            EB: opt(&u.EB).filter(|_| u.has_b()),
        };
        let n = sys.nstates();
        SystemFile {
            name: Some(sys.name.clone()),
            tau: sys.tau,
            A: to_rows(&sys.A),
            A1: to_rows(&sys.A1),
            B: to_rows(&sys.B),
            C: to_rows(&sys.C),
            L: to_rows(&sys.L),
            G: (sys.G != DMatrix::identity(n, n)).then(|| to_rows(&sys.G)),
            f0: Some(sys.f0.iter().copied().collect()),
            disturbance_bound: (sys.disturbance_bound > 0.0).then_some(sys.disturbance_bound),
            uncertainty: (u.has_a() || u.has_b()).then_some(unc),
        }
    }

    /// The system described by the file (its nonlinearity is known only through `L` and `f0`).
    pub fn to_system(&self) -> Result<System> {
        let A = from_rows("A", &self.A, 0)?;
        let n = A.nrows();
        let B = from_rows("B", &self.B, 0)?;
        let m = B.ncols();
        let u = self.uncertainty.as_ref();
        let get = |field: &str, v: Option<&Vec<Vec<f64>>>, cols: usize| match v {
            Some(r) => from_rows(field, r, cols),
            None => Ok(DMatrix::zeros(0, cols)),
        };
        let DA = get("uncertainty.DA", u.and_then(|u| u.DA.as_ref()), 0)?;
        let EA = get("uncertainty.EA", u.and_then(|u| u.EA.as_ref()), n)?;
        let DB = get("uncertainty.DB", u.and_then(|u| u.DB.as_ref()), 0)?;
        let EB = get("uncertainty.EB", u.and_then(|u| u.EB.as_ref()), m)?;
        // a D without its E (or the reverse) is a mistake, not "no uncertainty"
        for (d, e, dn, en) in [(&DA, &EA, "DA", "EA"), (&DB, &EB, "DB", "EB")] {
            if d.is_empty() != e.is_empty() {
                let missing = if d.is_empty() { dn } else { en };
                return Err(Error::invalid(
                    format!("uncertainty.{missing}"),
                    "missing: give both D and E, or neither",
                ));
            }
        }
        let sys = System {
            name: self.name.clone().unwrap_or_else(|| "file".into()),
            A1: from_rows("A1", &self.A1, n)?,
            C: from_rows("C", &self.C, n)?,
            L: from_rows("L", &self.L, n)?,
            G: match &self.G {
                Some(g) => from_rows("G", g, 0)?,
                None => DMatrix::identity(n, n),
            },
            f0: DVector::from_vec(self.f0.clone().unwrap_or_else(|| vec![0.0; n])),
            uncertainty: Uncertainty {
                DA: if DA.is_empty() { DMatrix::zeros(n, 0) } else { DA },
                EA: if EA.is_empty() { DMatrix::zeros(0, n) } else { EA },
                DB: if DB.is_empty() { DMatrix::zeros(n, 0) } else { DB },
                EB: if EB.is_empty() { DMatrix::zeros(0, m) } else { EB },
            },
            A,
            B,
            tau: self.tau,
            nonlinearity: Nonlinearity::Unknown,
            disturbance_bound: self.disturbance_bound.unwrap_or(0.0),
            region: None,
            notes: vec!["read from a file: f is known only through L and f(0)".into()],
        };
        sys.validate()?;
        Ok(sys)
    }
}

/// Parse a system file's text; `path` names it in errors (with TOML's line and column).
pub fn parse_system_toml(text: &str, path: &str) -> Result<System> {
    crate::limits::require(path, text.len() as f64, "MAX_FILE_BYTES", crate::limits::MAX_FILE_BYTES, "a file of bytes:")?;
    let file: SystemFile = toml::from_str(text).map_err(|e| Error::Parse {
        path: path.into(),
        message: e.to_string().lines().filter(|l| !l.trim().is_empty()).collect::<Vec<_>>().join(" "),
    })?;
    let mut sys = file.to_system()?;
    if file.name.is_none() {
        sys.name = path.into();
    }
    Ok(sys)
}

/// The system file text of a system.
pub fn to_toml(sys: &System) -> String {
    let mut out = String::new();
    for note in &sys.notes {
        out.push_str(&format!("# {note}\n"));
    }
    // serialising plain data cannot fail; fall back to an empty body if it ever does
    out.push_str(&toml::to_string(&SystemFile::from_system(sys)).unwrap_or_default());
    out
}
