//! The outcome of a run (`converged`, `bounded`, `diverged`): the boundary cases of the envelope
//! test on synthetic trajectories, and the labels of real runs of Example A that produce them.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};
use riplmi::controller::Controller;
use riplmi::dde::{simulate, SimSettings};
use riplmi::system::{System, SystemOptions};
use riplmi::trajectory::{Outcome, Summary, Test, Trajectory, RHO, WINDOWS};

/// A two-state trajectory `x(t) = r(t) [cos ωt, sin ωt]` (`‖x‖ = r(t)`) on `[0, t_end]`, sampled
/// every `h`, with the given numerical floor.
fn synthetic(t_end: f64, h: f64, floor: f64, r: impl Fn(f64) -> f64) -> Trajectory {
    let n = (t_end / h).round() as usize;
    let mut tr = Trajectory::with_capacity(2, 1, 1, n + 1, false);
    for k in 0..=n {
        let t = k as f64 * h;
        let (s, c) = (3.0 * t).sin_cos();
        tr.push(t, &[r(t) * c, r(t) * s], &[0.0], &[0.0], None);
    }
    tr.floor = floor;
    tr
}

/// `‖x‖ = e^{λt}` with the envelope changing by `q` per window of a 20 s run.
fn geometric(q: f64) -> Summary {
    let w = 20.0 / (2 * WINDOWS) as f64;
    let lambda = q.ln() / w;
    synthetic(20.0, 1e-2, 0.0, |t| (lambda * t).exp()).summary()
}

#[test]
fn a_decay_is_converged_only_when_every_window_shrinks_by_rho() {
    // at the boundary: a factor 0.89 per window converges, 0.91 does not (bounded: the run does not
    // show a decay it can tell from a slowly settling ball)
    let s = geometric(RHO - 0.01);
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Decay), "{}", s.evidence);
    assert!(s.envelope_rate.unwrap() < 0.0 && s.envelope_ratios.iter().all(|&r| (r - (RHO - 0.01)).abs() < 1e-3));
    let s = geometric(RHO + 0.01);
    assert_eq!((s.outcome, s.test), (Outcome::Bounded, Test::Level), "{}", s.evidence);
    // the decay figure is still reported: a slow decay, not a ball; a longer run decides
    assert!(s.envelope_rate.unwrap() < 0.0);
    assert!(s.ultimate_bound.unwrap() > 0.0);
}

#[test]
fn a_decay_not_finished_at_t_end_is_converged() {
    // halving per window: at t_end still at 2⁻⁸ of x(0), far above any floor, but decaying
    let s = geometric(0.5);
    assert_eq!(s.outcome, Outcome::Converged);
    assert!(s.norm_end > 1e-3 && s.ultimate_bound.is_none());
    assert!((s.envelope_rate.unwrap() - 0.5f64.ln() / 2.5).abs() < 1e-9);
}

#[test]
fn growth_is_diverged_only_when_every_window_grows_by_one_over_rho() {
    let s = geometric(1.0 / RHO + 0.01);
    assert_eq!((s.outcome, s.test), (Outcome::Diverged, Test::Growth), "{}", s.evidence);
    assert!(s.ultimate_bound.is_none() && s.envelope_rate.unwrap() > 0.0);
    let s = geometric(1.0 / RHO - 0.01);
    assert_eq!(s.outcome, Outcome::Bounded, "{}", s.evidence);
}

#[test]
fn settling_on_a_ball_is_bounded_with_its_bound() {
    // ‖x‖ = b + c e^{−t}: fast decay onto a ball of radius b; small relative to x(0), not to 0
    let (b, c) = (0.075, 12.0);
    let s = synthetic(20.0, 1e-3, 1e-12, |t| b + c * (-t).exp()).summary();
    assert_eq!((s.outcome, s.test), (Outcome::Bounded, Test::Level), "{}", s.evidence);
    let ub = s.ultimate_bound.unwrap();
    assert!(ub >= b && ub < b * 1.001, "{ub}");
}

#[test]
fn a_small_limit_cycle_is_bounded() {
    // a circle of radius 1e-3 plus a ripple that makes the window maxima differ a little
    let s = synthetic(20.0, 1e-3, 1e-9, |t| 1e-3 * (1.0 + 0.05 * (0.7 * t).sin())).summary();
    assert_eq!(s.outcome, Outcome::Bounded, "{}", s.evidence);
    assert!((s.ultimate_bound.unwrap() - 1.05e-3).abs() < 1e-6);
}

#[test]
fn a_run_at_the_numerical_floor_is_converged_and_not_below_it_otherwise() {
    // a constant ‖x‖ = 1e-15 (round-off equilibrium): converged when the floor covers it, a ball
    // of radius 1e-15 when the floor is 0 (a method that could resolve it)
    let s = synthetic(20.0, 1e-2, 1e-14, |_| 1e-15).summary();
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Floor));
    let s = synthetic(20.0, 1e-2, 0.0, |_| 1e-15).summary();
    assert_eq!(s.outcome, Outcome::Bounded);
    // exactly 0: converged with floor 0, no division by zero
    let s = synthetic(20.0, 1e-2, 0.0, |_| 0.0).summary();
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Floor));
    // the floor is tested on the last window only: a state above it there is not at the floor
    let s = synthetic(20.0, 1e-2, 1e-6, |t| if t < 19.0 { 0.0 } else { 1.0 }).summary();
    assert_ne!(s.test, Test::Floor);
}

#[test]
fn one_window_that_does_not_shrink_makes_it_bounded() {
    // halving per window, then level from the start of the third window of the last half
    let s = synthetic(20.0, 1e-2, 0.0, |t| 0.5f64.powf(t.min(15.0) / 2.5)).summary();
    assert_eq!(s.outcome, Outcome::Bounded, "{}", s.evidence);
    assert!(s.envelope_ratios[..WINDOWS - 2].iter().all(|&r| r < 0.6));
}

#[test]
fn passing_the_divergence_bound_is_diverged_whatever_the_envelope() {
    let mut tr = synthetic(20.0, 1e-2, 0.0, |t| (-t).exp());
    tr.diverged_at = Some(20.0);
    tr.divergence_bound = 1e6;
    let s = tr.summary();
    assert_eq!((s.outcome, s.test), (Outcome::Diverged, Test::Bound));
    assert!(s.ultimate_bound.is_none());
}

#[test]
fn a_run_too_short_for_the_windows_is_converged_only_at_the_floor() {
    let s = synthetic(0.0, 1e-2, 1e-9, |_| 1.0).summary();
    assert_eq!((s.outcome, s.test), (Outcome::Bounded, Test::Short));
    assert!(s.envelope.is_empty() && s.envelope_rate.is_none());
    let s = synthetic(0.0, 1e-2, 1e-9, |_| 0.0).summary();
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Floor));
    // 7 samples on [0, 0.06]: fewer than 2 in some window of the last half
    let s = synthetic(0.06, 1e-2, 0.0, |t| (-t).exp()).summary();
    assert_eq!(s.test, Test::Short);
}

fn example_a(scale: f64) -> System {
    System::builtin("example-a", SystemOptions { uncertainty_scale: scale, ..Default::default() }).unwrap()
}

fn printed_gain(sys: &System) -> Controller {
    Controller::new(riplmi::paper::example_a().F, sys.b_inverse() * &sys.f0, None).unwrap()
}

fn run(sys: &System, ctrl: &Controller, x0: &[f64], t_end: f64) -> Summary {
    let s = SimSettings { dt: 1e-3, t_end, x0: x0.to_vec(), record_every: 10, ..Default::default() };
    simulate(sys, ctrl, &s, None).unwrap().summary()
}

#[test]
fn example_a_printed_gain_with_the_uncertainty_is_bounded_on_a_ball() {
    // −ΔB(t) B⁺ f(0) is a persistent input: the state settles on a ball it never leaves
    let sys = example_a(1.0);
    let s = run(&sys, &printed_gain(&sys), &[10.0, 4.0, -6.0], 20.0);
    assert_eq!(s.outcome, Outcome::Bounded, "{}", s.evidence);
    let ub = s.ultimate_bound.unwrap();
    assert!(ub > 1e3 * s.floor && ub < 12.3, "{ub}");
    // the ball is there to stay: over a run five times as long its bound is the same to 10%
    let long = run(&sys, &printed_gain(&sys), &[10.0, 4.0, -6.0], 100.0);
    assert_eq!(long.outcome, Outcome::Bounded, "{}", long.evidence);
    assert!((long.ultimate_bound.unwrap() / ub - 1.0).abs() < 0.1);
}

#[test]
fn example_a_printed_gain_without_uncertainty_converges_down_to_the_round_off_floor() {
    // B B⁺ f(0) = f(0) cancels up to round-off: the state decays geometrically, then sits at
    // about 1e-15, which the floor (round-off of the cancelling terms over the run) covers
    let sys = example_a(0.0);
    let s = run(&sys, &printed_gain(&sys), &[10.0, 4.0, -6.0], 20.0);
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Decay), "{}", s.evidence);
    let s = run(&sys, &printed_gain(&sys), &[10.0, 4.0, -6.0], 100.0);
    assert_eq!((s.outcome, s.test), (Outcome::Converged, Test::Floor), "{}", s.evidence);
    assert!(s.max_norm_tail > 0.0 && s.floor < 1e-11, "{} {}", s.max_norm_tail, s.floor);
}

#[test]
fn a_growing_run_below_the_divergence_bound_is_diverged() {
    // the open loop of Example A (spectral abscissa > 0), stopped before it reaches the bound
    let sys = example_a(0.0);
    let zero = Controller::new(DMatrix::zeros(4, 3), DVector::zeros(4), None).unwrap();
    let s = run(&sys, &zero, &[1.0, 0.4, -0.6], 20.0);
    assert_eq!((s.outcome, s.test), (Outcome::Diverged, Test::Growth), "{}", s.evidence);
    assert!(s.t_diverged.is_none() && s.envelope_rate.unwrap() > 0.0);
}
