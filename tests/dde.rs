//! The delay-differential integrator: exact on an analytic case, fourth order in dt, honest
//! about divergence and bad input, and `V(t)` of a verified certificate decreasing.
#![allow(non_snake_case)]

mod common;

use nalgebra::{DMatrix, DVector};
use riplmi::controller::Controller;
use riplmi::dde::{simulate, Functional, SimSettings};
use riplmi::synthesis::{synthesize, Method, SynthesisSettings};
use riplmi::system::{System, SystemOptions};
use riplmi::trajectory::{Outcome, Test};

/// `ẋ = −x(t − 1)`, `x(t) = 1` for `t ≤ 0`.
fn delayed_decay() -> System {
    common::scalar_delay_system(-1.0, 1.0)
}

/// Method of steps in exact polynomial arithmetic: on `[k, k+1]`, `x = p_k(t − k)` with
/// `p_k(s) = p_{k−1}(1) − ∫₀ˢ p_{k−1}`.
fn analytic(t: f64) -> f64 {
    let mut p = vec![1.0]; // coefficients of p_{-1} in s: the constant history
    let mut k = 0usize;
    loop {
        let at1: f64 = p.iter().sum();
        let mut q = vec![at1];
        for (i, c) in p.iter().enumerate() {
            q.push(-c / (i + 1) as f64);
        }
        p = q;
        if t <= (k + 1) as f64 {
            let s = t - k as f64;
            return p.iter().enumerate().map(|(i, c)| c * s.powi(i as i32)).sum();
        }
        k += 1;
    }
}

fn zero_gain(sys: &System) -> Controller {
    Controller::new(DMatrix::zeros(sys.ninputs(), sys.nstates()), DVector::zeros(sys.ninputs()), None).unwrap()
}

#[test]
fn exact_on_the_method_of_steps_polynomials() {
    // on [0, 4] the solution is a polynomial of degree ≤ 4 per unit interval, the Hermite
    // interpolant of a cubic is exact and RK4 integrates these exactly: only round-off remains
    let sys = delayed_decay();
    let s = SimSettings { dt: 0.01, t_end: 4.0, x0: vec![1.0], ..Default::default() };
    let tr = simulate(&sys, &zero_gain(&sys), &s, None).unwrap();
    for (k, &t) in tr.time.iter().enumerate() {
        let err = (tr.state(k)[0] - analytic(t)).abs();
        assert!(err < 1e-12, "t = {t}: {err}");
    }
    assert!((analytic(1.0) - 0.0).abs() < 1e-15 && (analytic(2.0) + 0.5).abs() < 1e-15);
}

fn example_a_run(dt: f64) -> Vec<f64> {
    let sys = System::builtin("example-a", SystemOptions::default()).unwrap();
    let F = riplmi::paper::example_a().F;
    let ctrl = Controller::new(F, sys.b_inverse() * &sys.f0, None).unwrap();
    let s = SimSettings { dt, t_end: 4.0, x0: vec![1.0, 0.4, -0.6], ..Default::default() };
    let tr = simulate(&sys, &ctrl, &s, None).unwrap();
    tr.state(tr.len() - 1).to_vec()
}

#[test]
fn halving_dt_shrinks_the_error_sixteen_fold() {
    // Richardson: e(dt) = |x_dt − x_{dt/2}| ≈ c dt⁴ (1 − 2⁻⁴), so e(dt) / e(dt/2) → 16
    let x: Vec<Vec<f64>> = [0.02, 0.01, 0.005].iter().map(|&dt| example_a_run(dt)).collect();
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt();
    let (e1, e2) = (dist(&x[0], &x[1]), dist(&x[1], &x[2]));
    let ratio = e1 / e2;
    assert!((12.0..20.0).contains(&ratio), "ratio {ratio} (e1 {e1:.3e}, e2 {e2:.3e})");
}

#[test]
fn divergence_stops_at_the_bound() {
    // the RIP's open loop is unstable
    let sys = System::builtin("rip-paper", SystemOptions::default()).unwrap();
    let s = SimSettings { dt: 0.01, t_end: 100.0, x0: vec![0.1, 0.0, 0.0, 0.0], divergence_bound: 1e3, ..Default::default() };
    let tr = simulate(&sys, &zero_gain(&sys), &s, None).unwrap();
    let t = tr.diverged_at.expect("diverges");
    assert!(t < 100.0 && *tr.time.last().unwrap() == t);
    assert!(tr.states.iter().all(|v| v.is_finite()));
    let sum = tr.summary();
    assert!(sum.outcome == Outcome::Diverged && sum.test == Test::Bound && sum.norm_end > 1e3);
    assert!(sum.ultimate_bound.is_none() && sum.t_diverged == Some(t));
}

#[test]
fn bad_settings_are_errors_naming_the_field() {
    let sys = System::builtin("example-a", SystemOptions::default()).unwrap();
    let c = zero_gain(&sys);
    let ok = SimSettings { dt: 0.01, t_end: 1.0, x0: vec![1.0, 0.0, 0.0], ..Default::default() };
    let field = |s: SimSettings| match simulate(&sys, &c, &s, None).unwrap_err() {
        riplmi::Error::Invalid { field, .. } | riplmi::Error::Dimension { field, .. } | riplmi::Error::NonFinite { field } => field,
        e => panic!("{e}"),
    };
    assert_eq!(field(SimSettings { dt: 0.3, ..ok.clone() }), "dt"); // does not divide τ = 2
    assert_eq!(field(SimSettings { dt: 0.0, ..ok.clone() }), "dt");
    assert_eq!(field(SimSettings { dt: -0.1, ..ok.clone() }), "dt");
    assert_eq!(field(SimSettings { t_end: -1.0, ..ok.clone() }), "t_end");
    assert_eq!(field(SimSettings { x0: vec![1.0, 2.0], ..ok.clone() }), "x0");
    assert_eq!(field(SimSettings { x0: vec![1.0, f64::NAN, 0.0], ..ok.clone() }), "x0");
    assert_eq!(field(SimSettings { history: Some(DMatrix::zeros(3, 3)), ..ok }), "history");
}

#[test]
fn a_given_history_is_used() {
    // ẋ = −x(t − 1) with x = 0 on [−1, 0) and x(0) = 1: ẋ = 0 on [0, 1]
    let sys = delayed_decay();
    let s = SimSettings { dt: 0.01, t_end: 1.0, x0: vec![1.0], history: Some(DMatrix::zeros(101, 1)), ..Default::default() };
    let tr = simulate(&sys, &zero_gain(&sys), &s, None).unwrap();
    assert!((tr.state(tr.len() - 1)[0] - 1.0).abs() < 1e-12);
}

#[test]
fn lyapunov_functional_decreases_along_a_certified_trajectory() {
    // no uncertainty: B B⁺ f(0) = f(0) cancels exactly, the claim is asymptotic, V̇ < 0
    for method in [Method::Di, Method::Dd] {
        let sys = System::builtin("example-a", SystemOptions { uncertainty_scale: 0.0, ..Default::default() }).unwrap();
        let r = synthesize(&sys, method, &SynthesisSettings::default()).unwrap();
        let ctrl = Controller::new(r.F.clone().unwrap(), r.feedforward.clone(), None).unwrap();
        let fun = Functional { P: r.P.clone().unwrap(), P1: r.P1.clone().unwrap(), R: r.R.clone() };
        let s = SimSettings { dt: 0.01, t_end: 10.0, x0: vec![1.0, 0.4, -0.6], ..Default::default() };
        let tr = simulate(&sys, &ctrl, &s, Some(&fun)).unwrap();
        let v = tr.lyapunov.as_ref().unwrap();
        assert!(v[0] > 0.0);
        // the trapezoidal integrals of V carry errors O(dt²) relative to V; no step may raise V
        // by more than that
        let worst = (1..v.len()).map(|k| (v[k] - v[k - 1]) / v[k - 1]).fold(f64::NEG_INFINITY, f64::max);
        let kw = (1..v.len()).max_by(|&a, &b| ((v[a] - v[a - 1]) / v[a - 1]).total_cmp(&((v[b] - v[b - 1]) / v[b - 1]))).unwrap();
        assert!(worst <= s.dt * s.dt, "{method:?}: V rose by {worst:.3e} relative in one step at t = {} (V = {}, V0 = {})", tr.time[kw], v[kw], v[0]);
        assert!(v[v.len() - 1] < 0.01 * v[0], "{method:?}: V fell from {} to {}", v[0], v[v.len() - 1]);
    }
}

#[test]
fn same_inputs_same_trajectory_bit_for_bit() {
    let a = example_a_run(0.01);
    let b = example_a_run(0.01);
    assert_eq!(a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), b.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
}
