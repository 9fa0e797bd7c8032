//! A small block-LMI modelling layer on Clarabel's PSD cone.
//!
//! Decision variables are scalars `x ∈ Rᴺ`; matrix variables (symmetric, full) and scalar
//! variables are named groups of them. An affine matrix expression is
//! `M(x) = C + Σₖ xₖ Mₖ`, stored as its constant and one coefficient matrix per scalar it uses.
//! A constraint `M(x) ⪰ 0` becomes Clarabel's `A x + s = b`, `s ∈ 𝕊₊` with `b = svec(C)` and
//! column `k` of `A` equal to `−svec(Mₖ)` (see [`crate::linalg::svec`] for the convention);
//! `M(x) ⪯ −δ I` is `−M(x) − δ I ⪰ 0`. 1 × 1 constraints go to the non-negative cone, equalities
//! to the zero cone, norm bounds `‖(x₁, …, x_k)‖ ≤ t` ([`Model::norm_bound`]) to a second-order
//! cone. The objective is linear: minimise `cᵀ x`.
#![allow(non_snake_case)]

use std::collections::BTreeMap;
use std::ops::{Add, Mul, Neg, Sub};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::linalg::{svec_into, svec_len};

/// Shape of a matrix variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarShape {
    /// Symmetric `n × n`, `n (n + 1) / 2` scalars.
    Symmetric(usize),
    /// Full `rows × cols`, `rows · cols` scalars (column-major).
    Full(usize, usize),
    /// One scalar.
    Scalar,
}

/// A named variable of a [`Model`]: a group of consecutive scalars.
#[derive(Debug, Clone)]
pub struct Var {
    /// Name (for messages).
    pub name: String,
    /// Its shape.
    pub shape: VarShape,
    offset: usize,
}

impl Var {
    /// Number of scalars.
    pub fn len(&self) -> usize {
        match self.shape {
            VarShape::Symmetric(n) => svec_len(n),
            VarShape::Full(r, c) => r * c,
            VarShape::Scalar => 1,
        }
    }

    /// True for a variable without scalars (a 0 × 0 matrix).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(rows, cols)` of the variable as a matrix.
    pub fn dims(&self) -> (usize, usize) {
        match self.shape {
            VarShape::Symmetric(n) => (n, n),
            VarShape::Full(r, c) => (r, c),
            VarShape::Scalar => (1, 1),
        }
    }

    /// The variable as an affine expression.
    pub fn expr(&self) -> Expr {
        let (r, c) = self.dims();
        let mut e = Expr::zeros(r, c);
        match self.shape {
            VarShape::Symmetric(n) => {
                let mut k = self.offset;
                for j in 0..n {
                    for i in 0..=j {
                        let mut M = DMatrix::zeros(n, n);
                        M[(i, j)] = 1.0;
                        M[(j, i)] = 1.0;
                        e.terms.insert(k, M);
                        k += 1;
                    }
                }
            }
            VarShape::Full(r, c) => {
                for j in 0..c {
                    for i in 0..r {
                        let mut M = DMatrix::zeros(r, c);
                        M[(i, j)] = 1.0;
                        e.terms.insert(self.offset + j * r + i, M);
                    }
                }
            }
            VarShape::Scalar => {
                e.terms.insert(self.offset, DMatrix::from_element(1, 1, 1.0));
            }
        }
        e
    }

    /// A scalar variable times a constant matrix: `x · M`.
    pub fn times(&self, M: &DMatrix<f64>) -> Expr {
        assert_eq!(self.shape, VarShape::Scalar, "times() is for scalar variables");
        let mut e = Expr::zeros(M.nrows(), M.ncols());
        e.terms.insert(self.offset, M.clone());
        e
    }

    /// A scalar variable times the identity of side `n`.
    pub fn times_identity(&self, n: usize) -> Expr {
        self.times(&DMatrix::identity(n, n))
    }
}

/// An affine matrix expression `C + Σₖ xₖ Mₖ`.
#[derive(Debug, Clone)]
pub struct Expr {
    rows: usize,
    cols: usize,
    constant: DMatrix<f64>,
    terms: BTreeMap<usize, DMatrix<f64>>,
}

impl Expr {
    /// The zero expression of the given shape.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Expr {
            rows,
            cols,
            constant: DMatrix::zeros(rows, cols),
            terms: BTreeMap::new(),
        }
    }

    /// A constant expression.
    pub fn constant(C: &DMatrix<f64>) -> Self {
        Expr {
            rows: C.nrows(),
            cols: C.ncols(),
            constant: C.clone(),
            terms: BTreeMap::new(),
        }
    }

    /// `c · I` of side `n`.
    pub fn identity(n: usize, c: f64) -> Self {
        Expr::constant(&(DMatrix::identity(n, n) * c))
    }

    /// A 1 × 1 expression `s` times a constant matrix: `s · M`.
    pub fn scalar_times(s: &Expr, M: &DMatrix<f64>) -> Self {
        assert_eq!(s.shape(), (1, 1), "scalar_times: 1 x 1 expression");
        Expr {
            rows: M.nrows(),
            cols: M.ncols(),
            constant: M * s.constant[(0, 0)],
            terms: s.terms.iter().map(|(&k, c)| (k, M * c[(0, 0)])).collect(),
        }
    }

    /// `(rows, cols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Transpose.
    pub fn t(&self) -> Self {
        Expr {
            rows: self.cols,
            cols: self.rows,
            constant: self.constant.transpose(),
            terms: self.terms.iter().map(|(&k, M)| (k, M.transpose())).collect(),
        }
    }

    /// `M · self` for a constant `M`.
    pub fn lmul(&self, M: &DMatrix<f64>) -> Self {
        assert_eq!(M.ncols(), self.rows, "lmul: inner dimensions");
        Expr {
            rows: M.nrows(),
            cols: self.cols,
            constant: M * &self.constant,
            terms: self.terms.iter().map(|(&k, T)| (k, M * T)).collect(),
        }
    }

    /// `self · M` for a constant `M`.
    pub fn rmul(&self, M: &DMatrix<f64>) -> Self {
        assert_eq!(self.cols, M.nrows(), "rmul: inner dimensions");
        Expr {
            rows: self.rows,
            cols: M.ncols(),
            constant: &self.constant * M,
            terms: self.terms.iter().map(|(&k, T)| (k, T * M)).collect(),
        }
    }

    /// The entry `(i, j)`, as a 1 × 1 expression.
    pub fn entry(&self, i: usize, j: usize) -> Self {
        Expr {
            rows: 1,
            cols: 1,
            constant: DMatrix::from_element(1, 1, self.constant[(i, j)]),
            terms: self
                .terms
                .iter()
                .filter(|(_, M)| M[(i, j)] != 0.0)
                .map(|(&k, M)| (k, DMatrix::from_element(1, 1, M[(i, j)])))
                .collect(),
        }
    }

    /// `self + selfᵀ`.
    pub fn sym2(&self) -> Self {
        self.clone() + self.t()
    }

    /// The value at the scalar vector `x`.
    pub fn value(&self, x: &[f64]) -> DMatrix<f64> {
        let mut V = self.constant.clone();
        for (&k, M) in &self.terms {
            V += M * x[k];
        }
        V
    }

    /// Assemble a block matrix from rows of blocks; `None` is a zero block. Every block row
    /// must give its height by at least one block, every block column its width.
    pub fn blocks(rows: &[Vec<Option<Expr>>]) -> Self {
        let nr = rows.len();
        let nc = rows.first().map_or(0, |r| r.len());
        let mut heights = vec![None; nr];
        let mut widths = vec![None; nc];
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(row.len(), nc, "blocks: ragged block rows");
            for (j, b) in row.iter().enumerate() {
                if let Some(b) = b {
                    for (slot, v) in [(&mut heights[i], b.rows), (&mut widths[j], b.cols)] {
                        match slot {
                            None => *slot = Some(v),
                            Some(w) => assert_eq!(*w, v, "blocks: inconsistent block sizes"),
                        }
                    }
                }
            }
        }
        let heights: Vec<usize> = heights.into_iter().map(|h| h.unwrap_or(0)).collect();
        let widths: Vec<usize> = widths.into_iter().map(|w| w.unwrap_or(0)).collect();
        let (R, C) = (heights.iter().sum(), widths.iter().sum());
        let mut out = Expr::zeros(R, C);
        let mut r0 = 0;
        for (i, row) in rows.iter().enumerate() {
            let mut c0 = 0;
            for (j, b) in row.iter().enumerate() {
                if let Some(b) = b {
                    out.constant
                        .view_mut((r0, c0), (b.rows, b.cols))
                        .copy_from(&b.constant);
                    for (&k, M) in &b.terms {
                        out.terms
                            .entry(k)
                            .or_insert_with(|| DMatrix::zeros(R, C))
                            .view_mut((r0, c0), (b.rows, b.cols))
                            .copy_from(M);
                    }
                }
                c0 += widths[j];
            }
            r0 += heights[i];
        }
        out
    }

    /// A symmetric block matrix from its upper triangle (`upper[i][j]` for `j ≥ i`; entries
    /// below the diagonal are ignored and filled with transposes).
    pub fn sym_blocks(upper: &[Vec<Option<Expr>>]) -> Self {
        let n = upper.len();
        let mut full: Vec<Vec<Option<Expr>>> = vec![vec![None; n]; n];
        for i in 0..n {
            assert_eq!(upper[i].len(), n, "sym_blocks: the block matrix must be square");
            for j in i..n {
                if let Some(b) = &upper[i][j] {
                    if j > i {
                        full[j][i] = Some(b.t());
                    }
                    full[i][j] = Some(b.clone());
                }
            }
        }
        Expr::blocks(&full)
    }
}

impl Add for Expr {
    type Output = Expr;
    fn add(mut self, rhs: Expr) -> Expr {
        assert_eq!(self.shape(), rhs.shape(), "add: shapes");
        self.constant += &rhs.constant;
        for (k, M) in rhs.terms {
            match self.terms.get_mut(&k) {
                Some(T) => *T += M,
                None => {
                    self.terms.insert(k, M);
                }
            }
        }
        self
    }
}

impl Neg for Expr {
    type Output = Expr;
    fn neg(self) -> Expr {
        self * -1.0
    }
}

impl Sub for Expr {
    type Output = Expr;
    fn sub(self, rhs: Expr) -> Expr {
        self + (-rhs)
    }
}

impl Mul<f64> for Expr {
    type Output = Expr;
    fn mul(mut self, c: f64) -> Expr {
        self.constant *= c;
        for M in self.terms.values_mut() {
            *M *= c;
        }
        self
    }
}

/// Outcome of a solve, as a status (never an error).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Solved to the requested accuracy.
    Solved,
    /// Solved to reduced accuracy.
    AlmostSolved,
    /// Certificate of primal infeasibility found.
    Infeasible,
    /// Certificate of primal infeasibility found, to reduced accuracy.
    AlmostInfeasible,
    /// Neither (iteration limit, numerical error, unboundedness, ...).
    Inaccurate,
}

/// A solved (or not) [`Model`].
#[derive(Debug, Clone)]
pub struct Solution {
    /// Status.
    pub status: SolveStatus,
    /// Clarabel's own status, for messages.
    pub solver_status: String,
    /// Scalar decision variables.
    pub x: Vec<f64>,
    /// Objective value `cᵀ x`.
    pub objective: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Solver time, seconds.
    pub solve_time: f64,
}

impl SolveStatus {
    /// A primal infeasibility certificate, at full or reduced accuracy.
    pub fn is_infeasible(&self) -> bool {
        matches!(self, SolveStatus::Infeasible | SolveStatus::AlmostInfeasible)
    }

    /// A primal solution, at full or reduced accuracy.
    pub fn is_solved(&self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
}

impl Solution {
    /// Value of a matrix variable (a 1 × 1 matrix for a scalar).
    pub fn value(&self, v: &Var) -> DMatrix<f64> {
        let s = &self.x[v.offset..v.offset + v.len()];
        match v.shape {
            VarShape::Symmetric(n) => {
                // variables store plain entries, not svec's √2-scaled ones
                let mut X = DMatrix::zeros(n, n);
                let mut k = 0;
                for j in 0..n {
                    for i in 0..=j {
                        X[(i, j)] = s[k];
                        X[(j, i)] = s[k];
                        k += 1;
                    }
                }
                X
            }
            VarShape::Full(r, c) => DMatrix::from_column_slice(r, c, s),
            VarShape::Scalar => DMatrix::from_element(1, 1, s[0]),
        }
    }

    /// Value of a scalar variable.
    pub fn scalar(&self, v: &Var) -> f64 {
        self.x[v.offset]
    }

    /// Value of an expression.
    pub fn eval(&self, e: &Expr) -> DMatrix<f64> {
        e.value(&self.x)
    }
}

/// Solver settings of a [`Model`].
#[derive(Debug, Clone, Copy)]
pub struct SolverSettings {
    /// Iteration limit.
    pub max_iter: u32,
    /// Feasibility and gap tolerance.
    pub tol: f64,
    /// The static regularisation of the solver's KKT factorisation (`None`: Clarabel's own,
    /// 1e-8). A larger one lets some ill-conditioned problems finish where the default stops on
    /// numerical errors; it changes the path, not the problem.
    pub regularization: Option<f64>,
    /// How the KKT system of each iteration is factorised.
    pub factorization: Factorization,
    /// How the cliques of the chordal decomposition of a sparse PSD constraint are merged.
    pub merge: CliqueMerge,
}

/// The factorisation of Clarabel's KKT systems.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Factorization {
    /// QDLDL, Clarabel's default: a scalar up-looking LDLᵀ.
    Qdldl,
    /// Faer's supernodal LDLᵀ on one thread: dense kernels on the blocks of the PSD cones
    /// (about three times faster than QDLDL on a loop LMI of side 80).
    Faer,
}

/// The merge of the cliques of Clarabel's chordal decomposition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CliqueMerge {
    /// Clarabel's default ("clique_graph").
    CliqueGraph,
    /// "parent_child": merges along the clique tree only.
    ParentChild,
}

impl SolverSettings {
    /// The settings of a fixed-gain loop certificate ([`crate::analysis::certify`]): Faer's
    /// factorisation, the parent–child merge and a static regularisation of `1e-7` (the one
    /// [`crate::analysis::RETRY_REGULARIZATION`] retries with: the Kalman loops near their margin
    /// solve with it and stop on numerical errors at Clarabel's `1e-8`). Every certificate is
    /// verified from its matrices, so how the solver got there does not matter to its soundness;
    /// these only make it get there in fewer, cheaper iterations.
    pub fn analysis() -> Self {
        SolverSettings {
            factorization: Factorization::Faer,
            merge: CliqueMerge::ParentChild,
            regularization: Some(1e-7),
            ..SolverSettings::default()
        }
    }
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            max_iter: 200,
            tol: 1e-8,
            regularization: None,
            factorization: Factorization::Qdldl,
            merge: CliqueMerge::CliqueGraph,
        }
    }
}

/// An SDP: variables, `⪰ 0` constraints, equalities and a linear objective.
#[derive(Debug, Clone, Default)]
pub struct Model {
    vars: Vec<Var>,
    nscalars: usize,
    psd: Vec<Expr>,
    soc: Vec<Vec<Expr>>,
    eq: Vec<(Expr, f64)>,
    objective: Option<Expr>,
}

impl Model {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    fn add_var(&mut self, name: &str, shape: VarShape) -> Var {
        let v = Var {
            name: name.to_string(),
            shape,
            offset: self.nscalars,
        };
        self.nscalars += v.len();
        self.vars.push(v.clone());
        v
    }

    /// A symmetric `n × n` matrix variable.
    pub fn symmetric(&mut self, name: &str, n: usize) -> Var {
        self.add_var(name, VarShape::Symmetric(n))
    }

    /// A full `rows × cols` matrix variable.
    pub fn full(&mut self, name: &str, rows: usize, cols: usize) -> Var {
        self.add_var(name, VarShape::Full(rows, cols))
    }

    /// A scalar variable.
    pub fn scalar(&mut self, name: &str) -> Var {
        self.add_var(name, VarShape::Scalar)
    }

    /// Number of scalar decision variables.
    pub fn nscalars(&self) -> usize {
        self.nscalars
    }

    /// The variables, in order of creation.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// `e ⪰ 0` (the symmetric part of `e`).
    pub fn psd(&mut self, e: Expr) {
        assert_eq!(e.rows, e.cols, "psd: expression must be square");
        if e.rows > 0 {
            self.psd.push(e);
        }
    }

    /// `e ⪰ δ I`.
    pub fn pos_def(&mut self, e: Expr, delta: f64) {
        let n = e.rows;
        self.psd(e - Expr::identity(n, delta));
    }

    /// `e ⪯ −δ I`.
    pub fn neg_def(&mut self, e: Expr, delta: f64) {
        let n = e.rows;
        self.psd(-e - Expr::identity(n, delta));
    }

    /// `‖(x₁, …, x_k)‖ ≤ t` (a second-order cone) for 1 × 1 expressions `t` and the `xᵢ`: the
    /// same as the `(k + 1) × (k + 1)` constraint `[t, xᵀ; x, t I] ⪰ 0`, at the cost of a cone
    /// of dimension `k + 1` instead of a PSD cone of that side.
    pub fn norm_bound(&mut self, t: Expr, x: Vec<Expr>) {
        assert_eq!(t.shape(), (1, 1), "norm_bound: 1 x 1 bound");
        assert!(x.iter().all(|e| e.shape() == (1, 1)), "norm_bound: 1 x 1 entries");
        let mut v = vec![t];
        v.extend(x);
        self.soc.push(v);
    }

    /// `e = value` for a 1 × 1 expression.
    pub fn equal(&mut self, e: Expr, value: f64) {
        assert_eq!(e.shape(), (1, 1), "equal: 1 x 1 expression");
        self.eq.push((e, value));
    }

    /// Minimise a 1 × 1 expression.
    pub fn minimize(&mut self, e: Expr) {
        assert_eq!(e.shape(), (1, 1), "minimize: 1 x 1 expression");
        self.objective = Some(e);
    }

    /// Clarabel data `(q, A, b, cones)` of the model.
    pub fn conic_data(&self) -> (Vec<f64>, CscMatrix<f64>, Vec<f64>, Vec<SupportedConeT<f64>>) {
        let n = self.nscalars;
        let mut q = vec![0.0; n];
        if let Some(obj) = &self.objective {
            for (&k, M) in &obj.terms {
                q[k] += M[(0, 0)];
            }
        }
        // triplets (row, col, value) of A, rows of b, cones in order
        let (mut I, mut J, mut V) = (Vec::new(), Vec::new(), Vec::new());
        let mut b = Vec::new();
        let mut cones = Vec::new();
        let mut row = 0;
        if !self.eq.is_empty() {
            for (e, value) in &self.eq {
                for (&k, M) in &e.terms {
                    I.push(row);
                    J.push(k);
                    V.push(M[(0, 0)]);
                }
                b.push(value - e.constant[(0, 0)]);
                row += 1;
            }
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        // one row `s = c + Σ xₖ mₖ` per 1 × 1 expression: the scalar constraints first, as one
        // non-negative cone, then the second-order cones
        let mut scalar_rows = |exprs: &[&Expr], row: &mut usize| {
            for e in exprs {
                for (&k, M) in &e.terms {
                    I.push(*row);
                    J.push(k);
                    V.push(-M[(0, 0)]);
                }
                b.push(e.constant[(0, 0)]);
                *row += 1;
            }
        };
        let scalars: Vec<&Expr> = self.psd.iter().filter(|e| e.rows == 1).collect();
        if !scalars.is_empty() {
            scalar_rows(&scalars, &mut row);
            cones.push(SupportedConeT::NonnegativeConeT(scalars.len()));
        }
        for cone in &self.soc {
            scalar_rows(&cone.iter().collect::<Vec<_>>(), &mut row);
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        let mut buf = Vec::new();
        for e in self.psd.iter().filter(|e| e.rows > 1) {
            let m = svec_len(e.rows);
            svec_into(&e.constant, &mut b);
            for (&k, M) in &e.terms {
                buf.clear();
                svec_into(M, &mut buf);
                for (r, &v) in buf.iter().enumerate() {
                    if v != 0.0 {
                        I.push(row + r);
                        J.push(k);
                        V.push(-v);
                    }
                }
            }
            row += m;
            cones.push(SupportedConeT::PSDTriangleConeT(e.rows));
        }
        let A = CscMatrix::new_from_triplets(row, n, I, J, V);
        (q, A, b, cones)
    }

    /// Solve with Clarabel.
    pub fn solve(&self, settings: SolverSettings) -> Result<Solution> {
        let n = self.nscalars;
        let (q, A, b, cones) = self.conic_data();
        let P = CscMatrix::zeros((n, n));
        let s = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(settings.max_iter)
            .tol_feas(settings.tol)
            .tol_gap_abs(settings.tol)
            .tol_gap_rel(settings.tol)
            .build()
            .map_err(|e| Error::Solver(format!("{e:?}")))?;
        let mut s = s;
        if let Some(r) = settings.regularization {
            s.static_regularization_constant = r;
        }
        if settings.factorization == Factorization::Faer {
            s.direct_solve_method = "faer".to_string();
            s.max_threads = 1;
        }
        if settings.merge == CliqueMerge::ParentChild {
            s.chordal_decomposition_merge_method = "parent_child".to_string();
        }
        // Clarabel can panic on some problems (seen in its chordal decomposition on a large loop
        // LMI): that is a solve that did not conclude, reported as such, never a panic across
        // the Python boundary or an abort of a margin search
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<DefaultSolver<f64>> {
            let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, s).map_err(|e| Error::Solver(e.to_string()))?;
            // Ctrl-C / SIGTERM (through the hook of crate::limits) stops the solver between iterations
            solver.set_termination_callback(|_| crate::limits::poll());
            solver.solve();
            Ok(solver)
        }));
        crate::limits::check()?;
        let solver = match run {
            Ok(r) => r?,
            Err(p) => {
                let why = p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_default();
                return Ok(Solution {
                    status: SolveStatus::Inaccurate,
                    solver_status: format!("the solver panicked ({why})"),
                    x: vec![0.0; n],
                    objective: f64::NAN,
                    iterations: 0,
                    solve_time: 0.0,
                });
            }
        };
        let sol = &solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => SolveStatus::Solved,
            SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible => SolveStatus::Infeasible,
            SolverStatus::AlmostPrimalInfeasible => SolveStatus::AlmostInfeasible,
            _ => SolveStatus::Inaccurate,
        };
        Ok(Solution {
            status,
            solver_status: format!("{:?}", sol.status),
            x: sol.x.clone(),
            objective: sol.obj_val,
            iterations: sol.iterations,
            solve_time: sol.solve_time,
        })
    }
}
