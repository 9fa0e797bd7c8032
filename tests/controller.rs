//! The loop controller: the control law, its delay lines, batching.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use riplmi::controller::{Controller, LoopController};

fn law() -> Controller {
    Controller::new(DMatrix::from_row_slice(1, 2, &[2.0, -1.0]), DVector::from_element(1, 0.5), Some(10.0)).unwrap()
}

#[test]
fn law_is_fx_minus_feedforward_saturated() {
    let c = law();
    let mut u = [0.0];
    c.compute_into(&[1.0, 3.0], &mut u);
    assert_eq!(u[0], 2.0 - 3.0 - 0.5);
    c.compute_into(&[100.0, 0.0], &mut u);
    assert_eq!(u[0], 10.0);
    assert!(Controller::new(DMatrix::zeros(1, 2), DVector::zeros(2), None).is_err());
    assert!(Controller::new(DMatrix::zeros(1, 2), DVector::zeros(1), Some(-1.0)).is_err());
}

#[test]
fn delay_lines_shift_by_whole_steps() {
    // measurement delay 2, actuation delay 1: u_k = law(x_{k-2}) applied at k + 1
    let mut lc = LoopController::new(law(), 2, 1, 1).unwrap();
    let xs: Vec<[f64; 2]> = (0..8).map(|k| [k as f64 + 1.0, 0.0]).collect();
    let mut out = Vec::new();
    for x in &xs {
        let mut u = [f64::NAN];
        lc.step_into(0, x, &mut u);
        out.push(u[0]);
    }
    let f = |x: f64| (2.0 * x - 0.5).min(10.0);
    // k = 0: nothing commanded yet; k = 1: law(x_{-1}) = law(x_0) (history is the first sample)
    assert_eq!(out[0], 0.0);
    assert_eq!(out[1], f(1.0));
    assert_eq!(out[2], f(1.0));
    for k in 3..8 {
        assert_eq!(out[k], f(xs[k - 3][0]), "k = {k}");
    }
}

#[test]
fn no_delay_is_the_plain_law_and_batches_are_independent() {
    let mut lc = LoopController::new(law(), 0, 0, 3).unwrap();
    let x = [1.0, 0.0, 2.0, 1.0, -1.0, 0.0];
    let mut u = [0.0; 3];
    lc.step_batch(&x, &mut u);
    assert_eq!(u, [1.5, 2.5, -2.5]);
    let mut single = LoopController::new(law(), 0, 0, 1).unwrap();
    let mut v = [0.0];
    single.step_into(0, &x[2..4], &mut v);
    assert_eq!(v[0], u[1]);
}
