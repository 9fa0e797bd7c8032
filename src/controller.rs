//! The controller `u = F x − B⁺ f(0)` (ERRATA §1: `B⁺` is the right inverse `Bᵀ(BBᵀ)⁻¹` where it
//! exists, else the Moore–Penrose pseudo-inverse), with an optional symmetric saturation
//! `|uᵢ| ≤ u_max`.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::linalg::all_finite;

/// State feedback with the `B⁺ f(0)` term.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Gain `F`, `ninputs × nstates`.
    pub F: DMatrix<f64>,
    /// `B⁺ f(0)`, subtracted from `F x`.
    pub feedforward: DVector<f64>,
    /// Saturation `u_max` (None: unbounded).
    pub saturation: Option<f64>,
    /// `F` row-major, for the compute path.
    rows: Vec<f64>,
}

impl Controller {
    /// A controller; checks shapes and finiteness.
    pub fn new(F: DMatrix<f64>, feedforward: DVector<f64>, saturation: Option<f64>) -> Result<Self> {
        if feedforward.len() != F.nrows() {
            return Err(Error::Dimension {
                field: "feedforward".into(),
                expected: format!("length {} (rows of F)", F.nrows()),
                got: format!("length {}", feedforward.len()),
            });
        }
        if !all_finite(&F) {
            return Err(Error::NonFinite { field: "F".into() });
        }
        if !feedforward.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite { field: "feedforward".into() });
        }
        if let Some(s) = saturation {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::invalid("saturation", "must be finite and > 0"));
            }
        }
        let rows = F.transpose().as_slice().to_vec();
        Ok(Controller { F, feedforward, saturation, rows })
    }

    /// Number of inputs.
    pub fn ninputs(&self) -> usize {
        self.F.nrows()
    }

    /// Number of states.
    pub fn nstates(&self) -> usize {
        self.F.ncols()
    }

    /// `u = sat(F x − B⁺ f(0))` into `u`, without allocating.
    pub fn compute_into(&self, x: &[f64], u: &mut [f64]) {
        let (m, n) = self.F.shape();
        for (i, (row, ui)) in self.rows.chunks_exact(n).zip(u.iter_mut()).enumerate().take(m) {
            let mut s = -self.feedforward[i];
            for (f, xj) in row.iter().zip(x) {
                s += f * xj;
            }
            if let Some(c) = self.saturation {
                s = s.clamp(-c, c);
            }
            *ui = s;
        }
    }
}
