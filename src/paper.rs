//! The matrices printed in the paper, exactly as printed (typos included), for reproduction and
//! for the consistency checks of docs/paper.md §7.
#![allow(non_snake_case)]

use nalgebra::DMatrix;

use crate::linalg::mat;

/// What the paper prints for one example.
#[derive(Debug, Clone)]
pub struct Printed {
    /// `H`.
    pub H: DMatrix<f64>,
    /// `P` (not symmetric for the RIP: `P(2,3) = 1.1968`, `P(3,2) = 0.1968`).
    pub P: DMatrix<f64>,
    /// `P1`.
    pub P1: DMatrix<f64>,
    /// `F`.
    pub F: DMatrix<f64>,
}

/// Example A (system (8)).
pub fn example_a() -> Printed {
    Printed {
        H: mat(3, 3, &[0.086, 0.037, 0.03, 0.037, 0.182, 0.042, 0.03, 0.042, 0.112]),
        P: mat(3, 3, &[20.63, -11.27, -12.42, -11.27, 33.16, -6.02, -12.42, -6.02, 55.46]),
        P1: mat(3, 3, &[51.11, -48.67, -72.99, -48.67, 130.36, -3.55, -72.99, -3.55, 298.24]),
        F: mat(
            4,
            3,
            &[-95.17, 39.47, 205.77, -57.0, -86.44, -53.18, 105.91, 46.86, -233.61, -29.98, 92.37, 93.68],
        ),
    }
}

/// Example B (the RIP, system (12)).
pub fn rip() -> Printed {
    Printed {
        H: mat(
            4,
            4,
            &[
                0.7213, -0.1484, 0.1765, 1.7343, -0.1484, 0.7503, 0.1916, 1.9435, 0.1765, 0.1916, 0.5853,
                2.2188, 1.7343, 1.9435, 2.2188, 12.6601,
            ],
        ),
        P: mat(
            4,
            4,
            &[
                1.1107, 0.4934, 0.4132, 0.4817, 0.4934, 1.7864, 1.1968, -0.1674, 0.4132, 0.1968, 1.3576,
                0.6499, 0.4817, -0.1674, 0.6499, 2.2046,
            ],
        ),
        P1: mat(
            4,
            4,
            &[
                7.8512, 1.6463, 9.5245, 23.4526, 1.6463, 1.2598, 2.0790, 5.7018, 9.5245, 2.0790, 12.1973,
                29.2457, 23.4526, 5.7018, 29.2457, 70.6682,
            ],
        ),
        F: mat(1, 4, &[-3.5140, -3.2700, -3.3280, -2.0280]),
    }
}

/// The printed results for a system name (`example-a`, or either RIP system).
pub fn for_system(name: &str) -> Option<Printed> {
    match name {
        "example-a" => Some(example_a()),
        "rip-paper" | "rip-linearized" => Some(rip()),
        _ => None,
    }
}
