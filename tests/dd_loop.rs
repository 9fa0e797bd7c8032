//! `dd-loop`: the descriptor LMI with the loop's input delay `u = F x(t − h(t))`; known limits,
//! the independent verification, the search for the largest certified `h̄`, bad input.
#![allow(non_snake_case)]

mod common;

use nalgebra::DMatrix;
use riplmi::certificate::{loop_abscissa, verify, Certificate, LoopTerms, SampledTerms};
use riplmi::synthesis::{max_loop_delay, synthesize, Method, Sampling, Status, SynthesisSettings, DEFAULT_RELATIVE_MARGIN};
use riplmi::system::{System, SystemOptions};

/// `ẋ = a x + u(t − h)`: static feedback `u = −k x(t − h)` stabilises it for a constant delay
/// exactly when `a h < 1` (the characteristic equation `s = a − k e^{−sh}`), so no sound
/// certificate may exist for `h̄ ≥ 1/a`.
fn unstable_scalar(a: f64) -> System {
    let mut s = common::scalar_delay_system(0.0, 0.5);
    s.A = DMatrix::from_element(1, 1, a);
    s.B = DMatrix::from_element(1, 1, 1.0);
    s.G = DMatrix::zeros(1, 1);
    s
}

fn at(h: f64) -> SynthesisSettings {
    SynthesisSettings { loop_delay: Some(h), ..Default::default() }
}

#[test]
fn unstable_scalar_plant_is_certified_below_one_over_a_and_refused_beyond() {
    let s = unstable_scalar(1.0);
    let r = synthesize(&s, Method::DdLoop, &at(0.2)).unwrap();
    assert_eq!(r.status, Status::Feasible, "{}", r.reason);
    assert_eq!(r.loop_delay, Some(0.2));
    let F = r.F.as_ref().unwrap();
    assert!(F[(0, 0)] < -1.0, "F = {F}");
    // the gain is stable with both delays at every constant h in [0, h̄] (collocation, here)
    for k in 0..=10 {
        let h = 0.02 * k as f64;
        assert!(loop_abscissa(&s, F, h) < 0.0, "h = {h}");
    }
    let v = r.verification.as_ref().unwrap();
    assert!(v.verified && v.achieved_margin >= DEFAULT_RELATIVE_MARGIN && v.coupling_min_eig.unwrap() >= -1e-9);
    // beyond a h = 1 no static gain stabilises even the constant delay: a sound method refuses
    for h in [1.0, 1.5] {
        let r = synthesize(&s, Method::DdLoop, &at(h)).unwrap();
        assert_eq!(r.status, Status::Infeasible, "h = {h}: {}", r.reason);
        assert!(r.F.is_none());
    }
}

#[test]
fn search_finds_the_largest_certified_bound_below_the_known_limit() {
    let s = unstable_scalar(1.0);
    let (r, search) = max_loop_delay(&s, &SynthesisSettings::default(), 2.0, 1e-3).unwrap();
    let h = search.certified.unwrap();
    let refused = search.refused.unwrap();
    assert!(h > 0.2 && h < 1.0, "certified {h}");
    assert!(refused > h && refused - h <= 1e-3, "{h} .. {refused}");
    assert_eq!(r.status, Status::Feasible);
    assert_eq!(r.loop_delay, Some(h));
    // the bracket is real: a certificate at h, none at the first refused bound
    assert_eq!(synthesize(&s, Method::DdLoop, &at(h)).unwrap().status, Status::Feasible);
    assert_eq!(synthesize(&s, Method::DdLoop, &at(refused)).unwrap().status, Status::Infeasible);
    // probes: h = 0 first, every certified one below every refused one
    assert_eq!(search.probes[0], (0.0, true));
    let max_ok = search.probes.iter().filter(|p| p.1).map(|p| p.0).fold(0.0, f64::max);
    let min_no = search.probes.iter().filter(|p| !p.1).map(|p| p.0).fold(f64::INFINITY, f64::min);
    assert_eq!(max_ok, h);
    assert_eq!(min_no, refused);
    // same inputs, same outputs
    let (r2, s2) = max_loop_delay(&s, &SynthesisSettings::default(), 2.0, 1e-3).unwrap();
    assert_eq!(s2.probes, search.probes);
    assert_eq!(r2.F, r.F);
}

#[test]
fn rip_linearized_loop_design_is_verified_with_both_delays() {
    let s = System::builtin("rip-linearized", SystemOptions::default()).unwrap();
    let r = synthesize(&s, Method::DdLoop, &at(0.01)).unwrap();
    assert_eq!(r.status, Status::Feasible, "{}", r.reason);
    let v = r.verification.unwrap();
    assert!(v.verified && v.spectral_abscissa < 0.0 && v.achieved_margin >= v.margin);
    assert!(v.R_min_eig.unwrap() > 0.0);
    assert!(r.reason.contains("h <= 0.01 s"), "{}", r.reason);
}

fn scalar_certificate() -> (System, Certificate) {
    // a certificate written by hand: x' = -x + u(t - h) with F = -0.1, h̄ = 0.1
    let mut s = unstable_scalar(-1.0);
    s.L = DMatrix::zeros(1, 1);
    let m = |v: f64| DMatrix::from_element(1, 1, v);
    let c = Certificate {
        F: m(-0.1),
        P: m(1.0),
        P1: m(0.1),
        R: Some(m(0.1)),
        P2: Some(m(1.0)),
        delta: 0.5,
        epsilon: 1.0,
        mu_a: 0.0,
        mu_b: 0.0,
        loop_terms: Some(LoopTerms { h: 0.1, S: m(0.1), R: m(0.1), S12: m(0.0), sampled: None }),
        margin: DEFAULT_RELATIVE_MARGIN,
    };
    (s, c)
}

#[test]
fn the_verification_rebuilds_the_loop_lmi_and_catches_broken_terms() {
    let (s, c) = scalar_certificate();
    let v = verify(&s, &c, true);
    assert!(v.verified, "{:?}", v.failures);
    // the loop matrix is what docs/dd-loop.md writes: check two entries by hand
    let M = riplmi::certificate::dd_loop_matrix(&s, &c).unwrap();
    // Ψ14 = P2ᵀ B F + R_h − S12 = −0.1 + 0.1 − 0 = 0; Ψ22 = −2 P3 + τ² R + h̄² R_h
    assert!((M[(0, 3)] - 0.0).abs() < 1e-15);
    assert!((M[(1, 1)] - (-1.0 + 0.25 * 0.1 + 0.01 * 0.1)).abs() < 1e-15);
    // (C) broken: |S12| > R_h
    let mut bad = c.clone();
    bad.loop_terms.as_mut().unwrap().S12 = DMatrix::from_element(1, 1, 0.2);
    let v = verify(&s, &bad, true);
    assert!(!v.verified && v.failures.iter().any(|f| f.contains("[R_h, S12; S12^T, R_h]")), "{:?}", v.failures);
    // R_h not positive definite
    let mut bad = c.clone();
    bad.loop_terms.as_mut().unwrap().R = DMatrix::from_element(1, 1, -0.1);
    assert!(!verify(&s, &bad, true).verified);
    // a destabilising gain: x' = -x + 5 x(t - h) is unstable at h = 0 already
    let mut bad = c.clone();
    bad.F = DMatrix::from_element(1, 1, 5.0);
    let v = verify(&s, &bad, true);
    assert!(!v.verified && v.spectral_abscissa > 0.0);
    // the stated margin is checked: demand more than the certificate has
    let mut bad = c;
    bad.margin = 0.9;
    let v = verify(&s, &bad, true);
    assert!(!v.verified && v.failures.iter().any(|f| f.starts_with("margin not met")));
}

#[test]
fn bad_search_bounds_are_refused_naming_the_field() {
    let s = unstable_scalar(1.0);
    let e = max_loop_delay(&s, &SynthesisSettings::default(), -1.0, 1e-3).unwrap_err();
    assert!(e.to_string().starts_with("loop_delay_upper: "), "{e}");
    let e = max_loop_delay(&s, &SynthesisSettings::default(), 1.0, 0.0).unwrap_err();
    assert!(e.to_string().starts_with("loop_delay_resolution: "), "{e}");
}

fn sampled(h: f64, period: f64, jitter: f64) -> SynthesisSettings {
    SynthesisSettings { loop_delay: Some(h), sampling: Some(Sampling { period, jitter }), ..Default::default() }
}

/// The hand-written certificate of [`scalar_certificate`] in the sampled class with `η = 0`,
/// `T = h̄ = 0.1`, no jitter and the sawtooth weight `w`.
fn scalar_sampled_certificate(w: f64) -> (System, Certificate) {
    let (s, mut c) = scalar_certificate();
    let lt = c.loop_terms.as_mut().unwrap();
    lt.sampled = Some(SampledTerms {
        sampling: Sampling { period: 0.1, jitter: 0.0 },
        S0: None,
        W: DMatrix::from_element(1, 1, w),
        Z: None,
    });
    (s, c)
}

#[test]
fn the_sampled_matrix_is_the_fast_varying_one_plus_the_sawtooth_terms() {
    // with η = 0 and W = 0 the sampled class's matrix is the fast-varying matrix of [0, T]
    let (s, c0) = scalar_certificate();
    let fast = riplmi::certificate::dd_loop_matrix(&s, &c0).unwrap();
    let (_, c) = scalar_sampled_certificate(0.0);
    let M = riplmi::certificate::sampled_loop_matrix(&s, &c).unwrap();
    assert_eq!(M.shape(), fast.shape());
    assert!((&M - &fast).abs().max() < 1e-15, "{M} vs {fast}");
    // W adds T² W on ẋ and −(π²/4)(x − x_k)ᵀW(x − x_k) (docs/dd-loop.md, "The sampled class")
    let w = 0.05;
    let (_, cw) = scalar_sampled_certificate(w);
    let Mw = riplmi::certificate::sampled_loop_matrix(&s, &cw).unwrap();
    let k = std::f64::consts::PI.powi(2) / 4.0;
    let D = &Mw - &fast;
    for (i, j, want) in [(0, 0, -k * w), (0, 3, k * w), (3, 0, k * w), (3, 3, -k * w), (1, 1, 0.01 * w)] {
        assert!((D[(i, j)] - want).abs() < 1e-15, "({i}, {j}): {} vs {want}", D[(i, j)]);
    }
    assert!(D.iter().filter(|v| v.abs() > 1e-15).count() == 5, "{D}");
    // the sawtooth term only helps: the certificate with W verifies with a larger margin
    let (v0, vw) = (verify(&s, &c, true), verify(&s, &cw, true));
    assert!(v0.verified && vw.verified, "{:?} {:?}", v0.failures, vw.failures);
    assert!(vw.achieved_margin > v0.achieved_margin, "{} vs {}", vw.achieved_margin, v0.achieved_margin);
}

#[test]
fn the_verification_catches_broken_sampled_terms() {
    let (s, c) = scalar_sampled_certificate(0.05);
    assert!(verify(&s, &c, true).verified);
    // W must be semidefinite (V_W ≥ 0 needs it)
    let mut bad = c.clone();
    bad.loop_terms.as_mut().unwrap().sampled.as_mut().unwrap().W = DMatrix::from_element(1, 1, -0.05);
    let v = verify(&s, &bad, true);
    assert!(!v.verified && v.failures.iter().any(|f| f.starts_with("W not positive semidefinite")), "{:?}", v.failures);
    // a jitter the certificate has no term for, or a latency it has no segment for
    for (period, jitter) in [(0.1, 0.01), (0.05, 0.0)] {
        let mut bad = c.clone();
        bad.loop_terms.as_mut().unwrap().sampled.as_mut().unwrap().sampling = Sampling { period, jitter };
        let v = verify(&s, &bad, true);
        assert!(!v.verified && v.failures.iter().any(|f| f.contains("lacks")), "{period} {jitter}: {:?}", v.failures);
    }
    // a sampling that does not fit the bound: the latency would be negative
    let mut bad = c;
    bad.loop_terms.as_mut().unwrap().sampled.as_mut().unwrap().sampling = Sampling { period: 0.2, jitter: 0.0 };
    let v = verify(&s, &bad, true);
    assert!(!v.verified && v.failures.iter().any(|f| f.contains("does not fit")), "{:?}", v.failures);
}

#[test]
fn a_sampled_design_is_verified_and_certifies_more_than_the_fast_varying_class() {
    let s = unstable_scalar(1.0);
    for (T, j) in [(0.1, 0.0), (0.1, 0.01)] {
        let r = synthesize(&s, Method::DdLoop, &sampled(0.5, T, j)).unwrap();
        assert_eq!(r.status, Status::Feasible, "{}", r.reason);
        assert_eq!(r.sampling, Some(Sampling { period: T, jitter: j }));
        assert!(r.reason.contains("sampled loop-delay descriptor LMI"), "{}", r.reason);
        let v = r.verification.unwrap();
        assert!(v.verified && v.achieved_margin >= v.margin);
    }
    // the sawtooth is what the fast-varying class cannot use: a longer loop is certified
    let st = SynthesisSettings { sampling: Some(Sampling { period: 0.1, jitter: 0.0 }), ..Default::default() };
    let (_, fast) = max_loop_delay(&s, &SynthesisSettings::default(), 2.0, 1e-3).unwrap();
    let (r, samp) = max_loop_delay(&s, &st, 2.0, 1e-3).unwrap();
    let (f, h) = (fast.certified.unwrap(), samp.certified.unwrap());
    assert!(h > f + 0.01 && h < 1.0 + 0.1, "sampled {h} vs fast-varying {f}");
    assert_eq!(samp.probes[0].0, 0.1, "the search starts at T + 2j");
    assert_eq!(r.loop_delay, Some(h));
}

#[test]
fn bad_sampling_is_refused_naming_the_field() {
    let s = unstable_scalar(1.0);
    let cases: Vec<(Method, SynthesisSettings, &str)> = vec![
        (Method::DdLoop, sampled(0.5, 0.0, 0.0), "period: "),
        (Method::DdLoop, sampled(0.5, f64::NAN, 0.0), "period: "),
        (Method::DdLoop, sampled(0.5, 0.1, -1e-3), "jitter: "),
        (Method::DdLoop, sampled(0.5, 0.1, f64::INFINITY), "jitter: "),
        (Method::DdLoop, sampled(0.05, 0.1, 0.0), "loop_delay: the sampled class needs"),
        (Method::DdLoop, sampled(0.11, 0.1, 0.01), "loop_delay: the sampled class needs"),
        (Method::Dd, SynthesisSettings { sampling: Some(Sampling { period: 0.1, jitter: 0.0 }), ..Default::default() }, "period: only dd-loop"),
    ];
    for (m, st, want) in cases {
        let e = synthesize(&s, m, &st).unwrap_err();
        assert!(e.to_string().starts_with(want), "{e} (wanted {want})");
    }
    let st = SynthesisSettings { sampling: Some(Sampling { period: 0.5, jitter: 0.0 }), ..Default::default() };
    let e = max_loop_delay(&s, &st, 0.2, 1e-3).unwrap_err();
    assert!(e.to_string().starts_with("loop_delay_upper: "), "{e}");
    let st = SynthesisSettings { sampling: Some(Sampling { period: -0.5, jitter: 0.0 }), ..Default::default() };
    let e = max_loop_delay(&s, &st, 0.2, 1e-3).unwrap_err();
    assert!(e.to_string().starts_with("period: "), "{e}");
}

#[test]
fn a_given_gain_is_certified_as_it_is_and_refused_where_its_loop_fails() {
    // ẋ = x + u in the sampled class (T = 0.1): the gain the fast-varying design found at 0.3 is
    // certified as it is (F is the given one, bit for bit), in both classes; a gain too weak to
    // hold the plant (F = −0.5: ẋ = 0.5 x without delay) has no certificate at any latency
    let s = unstable_scalar(1.0);
    let design = synthesize(&s, Method::DdLoop, &at(0.3)).unwrap();
    let F = design.F.clone().expect("a design");
    let given = |st: SynthesisSettings| SynthesisSettings { gain: Some(F.clone()), ..st };
    for st in [at(0.3), sampled(0.3, 0.1, 0.0)] {
        let r = synthesize(&s, Method::DdLoop, &given(st)).unwrap();
        assert_eq!(r.status, Status::Feasible, "{}", r.reason);
        assert_eq!(r.F.as_ref().unwrap(), &F);
        assert!(r.verification.as_ref().unwrap().verified);
    }
    let weak = SynthesisSettings { gain: Some(DMatrix::from_element(1, 1, -0.5)), ..sampled(0.2, 0.1, 0.0) };
    assert_ne!(synthesize(&s, Method::DdLoop, &weak).unwrap().status, Status::Feasible);
    let (_, search) = max_loop_delay(&s, &SynthesisSettings { loop_delay: None, ..weak }, 1.0, 1e-3).unwrap();
    assert_eq!(search.certified, None);
    // a gain of the wrong shape, not finite, or for another method is refused naming the field
    for (method, gain) in [(Method::DdLoop, DMatrix::zeros(1, 2)), (Method::DdLoop, DMatrix::from_element(1, 1, f64::NAN)), (Method::Di, F.clone())] {
        let st = SynthesisSettings { gain: Some(gain), ..if method == Method::DdLoop { at(0.1) } else { Default::default() } };
        let e = synthesize(&s, method, &st).unwrap_err().to_string();
        assert!(e.starts_with("gain"), "{e}");
    }
}
