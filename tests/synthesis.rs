//! Synthesis: `paper` is refuted, `di` and `dd` find verified certificates where they exist and
//! report infeasibility where none can exist; the verification is a real check.
#![allow(non_snake_case)]

mod common;

use nalgebra::DMatrix;
use riplmi::certificate::{verify, Certificate};
use riplmi::linalg::norm2;
use riplmi::synthesis::{synthesize, Claim, Method, Status, SynthesisSettings};
use riplmi::system::{System, SystemOptions};

fn builtin(name: &str, scale: f64) -> System {
    System::builtin(name, SystemOptions { uncertainty_scale: scale, ..Default::default() }).unwrap()
}

/// `ẋ = −x(t − τ)` with an input that cannot act (`B = 0`): stable exactly for `τ < π/2`.
fn delayed_integrator(tau: f64) -> System {
    common::scalar_delay_system(-1.0, tau)
}

fn run(sys: &System, m: Method) -> riplmi::synthesis::Synthesis {
    synthesize(sys, m, &SynthesisSettings::default()).unwrap()
}

#[test]
fn paper_is_infeasible_on_every_system_and_returns_no_gain() {
    for (name, scale) in [("example-a", 1.0), ("example-a", 10.0), ("rip-paper", 1.0), ("rip-linearized", 1.0)] {
        let r = run(&builtin(name, scale), Method::Paper);
        assert_eq!(r.status, Status::Infeasible, "{name}");
        assert!(r.F.is_none() && r.P.is_none() && r.verification.is_none(), "{name}");
        assert!(r.reason.contains("block (4,4)"), "{}", r.reason);
        // the solver agrees on every grid point
        assert!(r.reason.contains("primal infeasible on 27 of 27"), "{name}: {}", r.reason);
        assert_eq!(r.claim, Claim::None);
    }
}

#[test]
fn di_example_a_is_feasible_and_verified() {
    let r = run(&builtin("example-a", 1.0), Method::Di);
    assert_eq!(r.status, Status::Feasible, "{}", r.reason);
    let v = r.verification.as_ref().unwrap();
    assert!(v.verified && v.lmi_max_eig < 0.0 && v.P_min_eig > 0.0 && v.P1_min_eig > 0.0);
    assert!(v.spectral_abscissa < 0.0);
    let F = r.F.as_ref().unwrap();
    assert_eq!(F.shape(), (4, 3));
    // P1 = P H P
    let (P, H, P1) = (r.P.as_ref().unwrap(), r.H.as_ref().unwrap(), r.P1.as_ref().unwrap());
    assert!((P * H * P - P1).abs().max() < 1e-9 * norm2(P1));
    // f(0) ≠ 0 and ΔB ≠ 0: −ΔB B⁺ f(0) persists
    assert_eq!(r.claim, Claim::UltimatelyBounded, "{}", r.claim_reason);
}

#[test]
fn without_uncertainty_example_a_claims_asymptotic_stability() {
    // B (3 × 4) has a right inverse, so B B⁺ f(0) = f(0) cancels exactly
    let r = run(&builtin("example-a", 0.0), Method::Di);
    assert_eq!(r.status, Status::Feasible);
    assert_eq!(r.claim, Claim::Asymptotic, "{}", r.claim_reason);
    let s = builtin("example-a", 0.0);
    assert!((&s.B * r.feedforward.clone() - &s.f0).norm() < 1e-12);
}

#[test]
fn ten_times_uncertainty_admits_no_certificate() {
    // ΔB = 10 dB cos 2t = 2 B cos 2t: B + ΔB = 0 at cos 2t = −1/2, so the input can vanish while
    // the open loop is unstable; no quadratic certificate can exist
    let s = builtin("example-a", 10.0);
    let open = riplmi::certificate::closed_loop_abscissa(&s, &DMatrix::zeros(4, 3));
    assert!(open > 0.0, "open loop unstable: {open}");
    for m in [Method::Di, Method::Dd] {
        let r = run(&s, m);
        assert_eq!(r.status, Status::Infeasible, "{m:?}: {}", r.reason);
        assert!(r.F.is_none());
    }
}

#[test]
fn rip_linearized_di_and_dd_are_feasible_but_only_bounded() {
    for m in [Method::Di, Method::Dd] {
        let r = run(&builtin("rip-linearized", 1.0), m);
        assert_eq!(r.status, Status::Feasible, "{m:?}: {}", r.reason);
        assert_eq!(r.claim, Claim::UltimatelyBounded);
        assert!(r.claim_reason.contains("0.43"), "{}", r.claim_reason);
        assert!(r.claim_reason.contains("holds for trajectories that stay there"));
    }
}

#[test]
fn dd_certifies_a_small_delay_that_di_cannot() {
    // ẋ = −x(t − τ) is stable for all τ < π/2 but not for all τ: no delay-independent certificate
    let small = delayed_integrator(0.5);
    let r = run(&small, Method::Dd);
    assert_eq!(r.status, Status::Feasible, "{}", r.reason);
    let v = r.verification.unwrap();
    assert!(v.verified && v.R_min_eig.unwrap() > 0.0);
    assert_eq!(run(&small, Method::Di).status, Status::Infeasible);
}

#[test]
fn dd_refuses_an_unstable_delay() {
    // τ = 1.8 > π/2: the system is unstable, a sound method must fail
    assert!(riplmi::spectrum::spectral_abscissa(&DMatrix::zeros(1, 1), &DMatrix::from_element(1, 1, -1.0), 1.8) > 0.0);
    assert_eq!(run(&delayed_integrator(1.8), Method::Dd).status, Status::Infeasible);
}

#[test]
fn second_stage_moderates_the_gain() {
    let s = builtin("rip-linearized", 1.0);
    let one = synthesize(&s, Method::Di, &SynthesisSettings { moderate_gain: false, ..Default::default() }).unwrap();
    let two = run(&s, Method::Di);
    assert_eq!(one.status, Status::Feasible);
    assert_eq!(two.status, Status::Feasible);
    let (n1, n2) = (norm2(one.F.as_ref().unwrap()), norm2(two.F.as_ref().unwrap()));
    assert!(n2 < n1, "stage 2 |F| = {n2} vs stage 1 {n1}");
    // the bound of stage 2 holds: |F| ≤ κ
    assert!(n2 <= two.multipliers["kappa"] * (1.0 + 1e-6));
}

#[test]
fn verification_rejects_a_broken_certificate() {
    let s = builtin("example-a", 1.0);
    let r = run(&s, Method::Di);
    let good = Certificate {
        F: r.F.clone().unwrap(),
        P: r.P.clone().unwrap(),
        P1: r.P1.clone().unwrap(),
        R: None,
        P2: None,
        delta: 0.0,
        epsilon: r.multipliers["epsilon"],
        mu_a: r.multipliers["mu_a"],
        mu_b: r.multipliers["mu_b"],
    };
    assert!(verify(&s, &good, false).verified);
    // the paper's sign error on P1 (docs/paper.md §2) breaks it
    let mut bad = good.clone();
    bad.P1 = -&good.P1;
    let v = verify(&s, &bad, false);
    assert!(!v.verified && v.failures.iter().any(|f| f.starts_with("P1 not positive definite")));
    // a zero gain leaves the open loop unstable
    let mut bad = good.clone();
    bad.F = DMatrix::zeros(4, 3);
    let v = verify(&s, &bad, false);
    assert!(!v.verified && v.spectral_abscissa > 0.0);
    // dropping the S-procedure multiplier breaks the LMI
    let mut bad = good;
    bad.epsilon = 0.0;
    assert!(!verify(&s, &bad, false).verified);
}

#[test]
fn results_are_deterministic() {
    let s = builtin("example-a", 1.0);
    let a = run(&s, Method::Dd);
    let b = run(&s, Method::Dd);
    assert_eq!(a.F, b.F);
    assert_eq!(a.P, b.P);
    assert_eq!(a.H, b.H);
    assert_eq!(a.multipliers, b.multipliers);
    assert_eq!(a.iterations, b.iterations);
}
