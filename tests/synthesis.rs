//! Synthesis: `paper` is refuted, `di` and `dd` find verified certificates where they exist and
//! report infeasibility where none can exist; the verification is a real check.
#![allow(non_snake_case)]

mod common;

use nalgebra::DMatrix;
use riplmi::certificate::{verify, Certificate};
use riplmi::linalg::norm2;
use riplmi::synthesis::{synthesize, Claim, Method, Status, SynthesisSettings, DEFAULT_RELATIVE_MARGIN};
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
        loop_terms: None,
        margin: DEFAULT_RELATIVE_MARGIN,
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

/// The relative margin of `M` against `diag(P, …, P, εI)`, computed here as the smallest
/// generalised eigenvalue of `(−M, D)` by a symmetric square root of `D` (not the Cholesky factor
/// the crate uses), so the check does not share the crate's code path.
fn margin_by_sqrt(M: &DMatrix<f64>, P: &DMatrix<f64>, eps: f64, q: usize) -> f64 {
    let n = P.nrows();
    let k = (M.nrows() - q) / n;
    let e = P.clone().symmetric_eigen();
    let Pis = &e.eigenvectors * DMatrix::from_diagonal(&e.eigenvalues.map(|l| 1.0 / l.sqrt())) * e.eigenvectors.transpose();
    let mut T = DMatrix::zeros(M.nrows(), M.nrows());
    for b in 0..k {
        T.view_mut((b * n, b * n), (n, n)).copy_from(&Pis);
    }
    for i in k * n..M.nrows() {
        T[(i, i)] = 1.0 / eps.sqrt();
    }
    let S = &T * M * &T;
    -riplmi::linalg::max_eig(&((&S + S.transpose()) * 0.5))
}

fn cert_of(r: &riplmi::synthesis::Synthesis) -> Certificate {
    Certificate {
        F: r.F.clone().unwrap(),
        P: r.P.clone().unwrap(),
        P1: r.P1.clone().unwrap(),
        R: None,
        P2: None,
        delta: 0.0,
        epsilon: r.multipliers["epsilon"],
        mu_a: r.multipliers.get("mu_a").copied().unwrap_or(0.0),
        mu_b: r.multipliers.get("mu_b").copied().unwrap_or(0.0),
        loop_terms: None,
        margin: DEFAULT_RELATIVE_MARGIN,
    }
}

#[test]
fn every_verified_design_meets_its_stated_relative_margin() {
    for (name, scale) in [("example-a", 1.0), ("rip-linearized", 1.0)] {
        let s = builtin(name, scale);
        for m in [Method::Di, Method::Dd] {
            let r = run(&s, m);
            assert_eq!(r.status, Status::Feasible, "{name} {m:?}: {}", r.reason);
            let v = r.verification.as_ref().unwrap();
            assert_eq!(v.margin, DEFAULT_RELATIVE_MARGIN);
            assert!(v.achieved_margin >= v.margin, "{name} {m:?}: {v:?}");
            assert!(r.reason.contains("relative margin"), "{}", r.reason);
            if m == Method::Di {
                // rebuilt here from the returned matrices, the margin checked by another square root
                let c = cert_of(&r);
                let N = riplmi::certificate::di_matrix(&s, &c);
                let rho = margin_by_sqrt(&N, &c.P, c.epsilon, s.G.ncols());
                assert!(rho >= DEFAULT_RELATIVE_MARGIN, "{name}: rho = {rho}");
                assert!((rho - v.achieved_margin).abs() <= 1e-9 * (1.0 + rho), "{rho} vs {}", v.achieved_margin);
                // the x(t - tau) block of diag(P, P, eps I) gives P1 >= rho P
                let e = riplmi::linalg::min_eig(&(r.P1.as_ref().unwrap() - r.P.as_ref().unwrap() * rho));
                assert!(e >= -1e-9 * norm2(r.P1.as_ref().unwrap()), "{name}: {e}");
            }
        }
    }
}

#[test]
fn a_design_without_margin_is_not_verified_with_one() {
    // asked for no relative margin, di on rip-linearized meets the LMI by about 3.5e-6 relative
    // (largest eigenvalue about -3e-9, the 1e-8 scale of the issue): a rounding from failing
    let s = builtin("rip-linearized", 1.0);
    let r = synthesize(&s, Method::Di, &SynthesisSettings { relative_margin: 0.0, ..Default::default() }).unwrap();
    assert_eq!(r.status, Status::Feasible, "{}", r.reason);
    let v = r.verification.unwrap();
    assert!(v.achieved_margin < 1e-4, "{}", v.achieved_margin);
    let mut c = cert_of(&synthesize(&s, Method::Di, &SynthesisSettings { relative_margin: 0.0, ..Default::default() }).unwrap());
    c.margin = DEFAULT_RELATIVE_MARGIN;
    let v = verify(&s, &c, false);
    assert!(!v.verified);
    assert!(v.failures.iter().any(|f| f.starts_with("margin not met")), "{:?}", v.failures);
    // the same gain designed with the margin is verified with it
    assert!(run(&s, Method::Di).verification.unwrap().verified);
}

#[test]
fn an_lmi_met_only_by_round_off_fails_the_margin() {
    // x' = -x: N = diag(-2p + p1, -p1, -eps); with p = 1, p1 = 2 - 1e-9 the LMI holds by 1e-9,
    // which passes the eigenvalue test against its norm (1e-12 relative) but not a margin of 1e-2
    let s = common::scalar_delay_system(0.0, 1.0);
    let mut s = s;
    s.A = DMatrix::from_element(1, 1, -1.0);
    s.G = DMatrix::zeros(1, 1);
    let c = Certificate {
        F: DMatrix::zeros(1, 1),
        P: DMatrix::identity(1, 1),
        P1: DMatrix::from_element(1, 1, 2.0 - 1e-9),
        R: None,
        P2: None,
        delta: 0.0,
        epsilon: 1.0,
        mu_a: 0.0,
        mu_b: 0.0,
        loop_terms: None,
        margin: DEFAULT_RELATIVE_MARGIN,
    };
    let v = verify(&s, &c, false);
    assert!(v.lmi_max_eig < 0.0);
    assert!((v.achieved_margin - 1e-9).abs() < 1e-12, "{}", v.achieved_margin);
    assert!(!v.verified && v.failures.len() == 1 && v.failures[0].starts_with("margin not met"), "{:?}", v.failures);
    // with p1 = 1.5 the margin is min(0.5, 1.5, 1) = 0.5
    let mut ok = c.clone();
    ok.P1 = DMatrix::from_element(1, 1, 1.5);
    let v = verify(&s, &ok, false);
    assert!(v.verified && (v.achieved_margin - 0.5).abs() < 1e-12, "{v:?}");
    // the margin does not change when the certificate is scaled
    let mut big = ok.clone();
    big.P *= 1e6;
    big.P1 *= 1e6;
    big.epsilon *= 1e6;
    assert!((verify(&s, &big, false).achieved_margin - 0.5).abs() < 1e-9);
}

#[test]
fn bad_relative_margin_and_loop_delay_are_refused_naming_the_field() {
    let s = builtin("example-a", 1.0);
    for bad in [-1e-3, f64::NAN, 0.95, 1.0] {
        let e = synthesize(&s, Method::Di, &SynthesisSettings { relative_margin: bad, ..Default::default() }).unwrap_err();
        assert!(e.to_string().starts_with("relative_margin: "), "{e}");
    }
    let e = synthesize(&s, Method::DdLoop, &SynthesisSettings::default()).unwrap_err();
    assert!(e.to_string().starts_with("loop_delay: required"), "{e}");
    for bad in [-0.01, f64::INFINITY, f64::NAN] {
        let e = synthesize(&s, Method::DdLoop, &SynthesisSettings { loop_delay: Some(bad), ..Default::default() }).unwrap_err();
        assert!(e.to_string().starts_with("loop_delay: must be finite"), "{e}");
    }
    let e = synthesize(&s, Method::Dd, &SynthesisSettings { loop_delay: Some(0.01), ..Default::default() }).unwrap_err();
    assert!(e.to_string().starts_with("loop_delay: only dd-loop"), "{e}");
    assert_eq!(Method::parse("dd-loop").unwrap(), Method::DdLoop);
    assert!(Method::parse("ddloop").unwrap_err().to_string().contains("dd-loop"));
}
