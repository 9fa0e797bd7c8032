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

#[test]
fn the_measurement_delay_line_carries_what_the_estimator_is_given() {
    use riplmi::estimator::Estimator;
    // positions measured, rates by raw difference at T = 0.5; a 1-step measurement delay
    let law = Controller::new(DMatrix::from_row_slice(1, 2, &[1.0, 10.0]), DVector::zeros(1), None).unwrap();
    let est = Estimator::difference(2, 1, vec![0], 0.5, None).unwrap();
    let mut lc = LoopController::with_estimator(law, est, 1, 0, 1).unwrap();
    assert_eq!(lc.noutputs(), 1);
    let ys = [0.0, 1.0, 3.0, 6.0];
    let mut u = [0.0];
    let mut seen = Vec::new();
    for y in ys {
        lc.step_into(0, &[y], &mut u);
        seen.push((lc.last_seen().to_vec(), u[0]));
    }
    // k = 0, 1 see y_0 = 0 (the line starts full of it); k = 2 sees y_1 = 1 at rate (1 − 0)/0.5
    assert_eq!(seen[0].0, vec![0.0, 0.0]);
    assert_eq!(seen[1].0, vec![0.0, 0.0]);
    assert_eq!(seen[2].0, vec![1.0, 2.0]);
    assert_eq!(seen[3].0, vec![3.0, 4.0]);
    assert_eq!(seen[3].1, 3.0 + 10.0 * 4.0);
    // an estimator for another number of states is refused
    let law = Controller::new(DMatrix::zeros(1, 4), DVector::zeros(1), None).unwrap();
    assert!(LoopController::with_estimator(law, Estimator::state(2, 1), 0, 0, 1).is_err());
}
