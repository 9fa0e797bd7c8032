//! Fixtures shared by the cargo integration tests.
#![allow(non_snake_case, dead_code)]

use nalgebra::{DMatrix, DVector};
use riplmi::system::{Nonlinearity, System, Uncertainty};

/// `ẋ = a1 x(t − τ)` with an input that cannot act (`B = 0`), `L = 0`, `f` unknown.
pub fn scalar_delay_system(a1: f64, tau: f64) -> System {
    System {
        name: format!("x' = {a1} x(t - {tau})"),
        A: DMatrix::zeros(1, 1),
        A1: DMatrix::from_element(1, 1, a1),
        B: DMatrix::zeros(1, 1),
        C: DMatrix::identity(1, 1),
        tau,
        L: DMatrix::zeros(1, 1),
        G: DMatrix::identity(1, 1),
        f0: DVector::zeros(1),
        uncertainty: Uncertainty::none(1, 1),
        nonlinearity: Nonlinearity::Unknown,
        disturbance_bound: 0.0,
        region: None,
        notes: vec![],
    }
}
