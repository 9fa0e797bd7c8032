//! Fixed-gain analysis (`riplmi::analysis`): known delay margins and ultimate bounds of scalar
//! loops, agreement with the `dd-loop` synthesis (whose certificate is one point of the analysis
//! LMI), the augmented loop of the filtered-difference estimator, the verification, bad input.
#![allow(non_snake_case)]

mod common;

use nalgebra::DMatrix;
use riplmi::analysis::{DEFAULT_ANALYSIS_MARGIN, certify, filtered_loop, gain_loop, max_delay, verify, verify_stored, Certificate, Delayed, Disturbance, Goal, Loop, LoopCertificate, Observer, Sampling};
use riplmi::certificate::loop_abscissa;
use riplmi::lmi::SolverSettings;
use riplmi::synthesis::{synthesize, Method, Status, SynthesisSettings};
use riplmi::system::{System, SystemOptions};

const REL: f64 = DEFAULT_ANALYSIS_MARGIN;

fn m1(v: f64) -> DMatrix<f64> {
    DMatrix::from_element(1, 1, v)
}

/// `ż = a z − k z(t − h(t))` (no nonlinearity, no plant delay).
fn scalar(a: f64, k: f64, h: f64) -> Loop {
    Loop {
        A: m1(a), A1: m1(0.0), tau: 0.0,
        delayed: vec![Delayed::upto(m1(-k), h)],
        G: DMatrix::zeros(1, 0), L: DMatrix::zeros(0, 1), uncertain: vec![], disturbances: vec![],
    }
}

fn solver() -> SolverSettings {
    SolverSettings::default()
}

#[test]
fn delayed_integrator_margin_is_certified_below_pi_over_two_and_refused_beyond() {
    // ż = −z(t − h): stable for every constant h < π/2 and unstable beyond, so no sound
    // certificate exists for h̄ ≥ π/2; a time-varying h(t) only lowers what can be certified
    let (h, c) = max_delay(|h| scalar(0.0, 1.0, h), 3.0, 1e-3, REL, solver()).unwrap().expect("certified at h = 0");
    assert!(h < std::f64::consts::FRAC_PI_2, "certified {h} >= pi/2");
    assert!(h > 0.5, "certified only {h}: Jensen with the reciprocally convex bound gives more than 0.5 here");
    assert!(c.margin_found >= REL);
    assert!(certify(&scalar(0.0, 1.0, 1.6), 0.0, REL, Goal::Feasible, solver()).unwrap().is_none());
}

#[test]
fn unstable_plant_margin_stays_below_the_constant_delay_limit() {
    // ż = z − 2 z(t − h): the constant-delay limit solves s = 1 − 2e^{−sh} on the imaginary
    // axis: ω = √3, h* = atan(√3)/√3 = π/(3√3) ≈ 0.6046
    let hstar = std::f64::consts::PI / (3.0 * 3f64.sqrt());
    let (h, _) = max_delay(|h| scalar(1.0, 2.0, h), 2.0, 1e-3, REL, solver()).unwrap().unwrap();
    assert!(h > 0.0 && h < hstar, "certified {h}, limit {hstar}");
}

#[test]
fn ultimate_bound_of_a_stable_scalar_is_the_exact_peak() {
    // ż = −a z + w, |w| ≤ w̄: |z| → w̄/a (a constant w = w̄), and V = p z² with α = a/2 gives
    // exactly that bound; the stated relative margin loosens it by a factor 1 + O(δ_r)
    let (a, wb) = (2.0, 0.3);
    let lp = Loop {
        A: m1(-a), A1: m1(0.0), tau: 0.0, delayed: vec![],
        G: DMatrix::zeros(1, 0), L: DMatrix::zeros(0, 1), uncertain: vec![],
        disturbances: vec![Disturbance { B: m1(1.0), bound: wb }],
    };
    let exact = wb / a;
    let mut best = f64::INFINITY;
    for alpha in [0.25, 0.5, 1.0, 1.5] {
        let c = certify(&lp, alpha, REL, Goal::Bound { index: 0 }, solver()).unwrap().expect("a bound");
        let b = c.bounds[0];
        // never below the true peak (a sound bound), and at α: w̄ / (2 √(α (a − α)))
        assert!(b >= exact * (1.0 - 1e-6), "alpha {alpha}: bound {b} below the exact {exact}");
        let at_alpha = wb / (2.0 * (alpha * (a - alpha)).sqrt());
        assert!(b <= at_alpha * (1.0 + 4.0 * REL), "alpha {alpha}: bound {b}, analytic {at_alpha}");
        best = best.min(b);
    }
    assert!(best <= exact * (1.0 + 4.0 * REL), "best {best} vs exact {exact}");
}

#[test]
fn ultimate_bound_with_plant_delay_is_not_below_the_constant_disturbance_response() {
    // ż = −2z + 0.5 z(t − 0.5) + w: a constant w̄ settles at z = w̄/(2 − 0.5)
    let lp = Loop {
        A: m1(-2.0), A1: m1(0.5), tau: 0.5, delayed: vec![],
        G: DMatrix::zeros(1, 0), L: DMatrix::zeros(0, 1), uncertain: vec![],
        disturbances: vec![Disturbance { B: m1(1.0), bound: 1.0 }],
    };
    let c = certify(&lp, 0.5, REL, Goal::Bound { index: 0 }, solver()).unwrap().unwrap();
    assert!(c.bounds[0] >= 1.0 / 1.5 * (1.0 - 1e-6), "{}", c.bounds[0]);
    assert!(c.bounds[0].is_finite());
}

fn builtin(name: &str) -> System {
    System::builtin(name, SystemOptions::default()).unwrap()
}

#[test]
fn dd_loop_designs_are_certified_by_the_analysis_at_their_loop_delay() {
    // the dd-loop certificate (P3 = δ P2) is one point of the analysis LMI of its own gain; with
    // uncertainty (example-a) this checks the ΔA and ΔB F x(t − h) terms as well
    for (name, h) in [("example-a", 0.02), ("rip-linearized", 0.01)] {
        let sys = builtin(name);
        let r = synthesize(&sys, Method::DdLoop, &SynthesisSettings { loop_delay: Some(h), ..Default::default() }).unwrap();
        assert_eq!(r.status, Status::Feasible, "{name}: {}", r.reason);
        let F = r.F.unwrap();
        let lp = gain_loop(&sys, &F, h, vec![]).unwrap();
        let c = certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap();
        assert!(c.is_some(), "{name}: the analysis finds no certificate where dd-loop found one");
    }
}

#[test]
fn certified_margin_of_a_gain_never_exceeds_its_spectral_margin() {
    // LMI feasibility at h̄ implies stability at every constant h ≤ h̄
    let sys = builtin("rip-linearized");
    let r = synthesize(&sys, Method::Di, &SynthesisSettings::default()).unwrap();
    let F = r.F.unwrap();
    let (h, _) = max_delay(|h| gain_loop(&sys, &F, h, vec![]).unwrap(), 1.0, 1e-3, REL, solver()).unwrap().expect("certified at 0");
    assert!(h > 0.0);
    assert!(loop_abscissa(&sys, &F, h) < 0.0, "unstable at the certified {h}");
    // and the spectral edge lies above: scan past h until the abscissa turns positive
    let mut edge = h;
    while loop_abscissa(&sys, &F, edge) < 0.0 && edge < 2.0 {
        edge += 0.005;
    }
    assert!(edge > h, "certified {h} not below the spectral edge {edge}");
}

/// An inverted pendulum `ẍ₁ = 20 x₁ + 5 u` (positions measured: `x₁`, its rate `x₂` exactly
/// the derivative) and the gain `F = [−10, −2.2]` placing `A + BF` at −5 and −6.
fn pendulum() -> (System, DMatrix<f64>) {
    let mut s = common::scalar_delay_system(0.0, 0.0);
    s.A = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 20.0, 0.0]);
    s.A1 = DMatrix::zeros(2, 2);
    s.B = DMatrix::from_row_slice(2, 1, &[0.0, 5.0]);
    s.C = DMatrix::identity(2, 2);
    s.L = DMatrix::zeros(2, 2);
    s.G = DMatrix::zeros(2, 1);
    s.f0 = nalgebra::DVector::zeros(2);
    s.uncertainty = riplmi::system::Uncertainty::none(2, 1);
    (s, DMatrix::from_row_slice(1, 2, &[-10.0, -2.2]))
}

#[test]
fn filtered_estimator_loop_is_certified_and_its_lag_costs_margin() {
    let (sys, F) = pendulum();
    let s = |out: f64| Sampling { period: 2e-3, jitter: 5e-5, measurement: 0.0, output: 1e-3 + out, actuation: 0.0, spread: 0.0, sampled: false };
    let own = 2e-3 + 5e-5 + 1e-3;
    let margin = |f: f64| {
        let w = 2.0 * std::f64::consts::PI * f;
        max_delay(|d| filtered_loop(&sys, &F, &[0], w, s(d), vec![]).unwrap(), 1.0, 1e-4, REL, solver()).unwrap().map(|x| x.0)
    };
    let (h_x, _) = max_delay(|h| gain_loop(&sys, &F, h, vec![]).unwrap(), 1.0, 1e-4, REL, solver()).unwrap().unwrap();
    let (slow, fast) = (margin(2.0).expect("2 Hz filter certified"), margin(10.0).expect("10 Hz filter certified"));
    assert!(slow < fast, "a slower filter lags more: 2 Hz {slow}, 10 Hz {fast}");
    assert!(fast + own < h_x, "10 Hz: {fast} + {own} against the state's {h_x}");
    // the augmented loop at the certified delays is stable (constant delays: collocation)
    let lp = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 10.0, s(fast), vec![]).unwrap();
    let d: Vec<(DMatrix<f64>, f64)> = std::iter::once((lp.A1.clone(), lp.tau)).chain(lp.delayed.iter().map(|x| (x.A.clone(), x.h))).collect();
    assert!(riplmi::spectrum::spectrum_multi(&lp.A, &d, riplmi::spectrum::DEFAULT_NODES).abscissa < 0.0);
    // with a measurement delay the law's two terms are separate delays; still certified
    let sm = Sampling { measurement: 1e-3, ..s(0.0) };
    let lp = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 10.0, sm, vec![]).unwrap();
    assert_eq!(lp.delayed.len(), 3);
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_some());
}

#[test]
fn verification_rejects_a_tampered_certificate() {
    let lp = scalar(0.0, 1.0, 0.5);
    let c = certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().unwrap();
    let mat = |rows: &Vec<Vec<f64>>| DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j]);
    let good = Certificate {
        alpha: 0.0, P: mat(&c.P), S: mat(&c.S), R: mat(&c.R),
        terms: c.delay_terms.iter().map(|[a, b, s]| (mat(a), mat(b), mat(s))).collect(),
        anchors: c.anchor_terms.iter().map(|[a, b]| (mat(a), mat(b))).collect(),
        P2: mat(&c.P2), P3: mat(&c.P3), eps: c.epsilon, nu: c.nu.clone(), gamma: c.gamma.clone(), order1: None, W: vec![],
    };
    assert!(verify(&lp, &good, REL).unwrap().is_some());
    let mut bad = good.clone();
    bad.P2 = -bad.P2;
    assert!(verify(&lp, &bad, REL).unwrap().is_none(), "a sign-flipped P2 passed");
    // the same certificate does not cover a longer delay
    assert!(verify(&scalar(0.0, 1.0, 1.7), &good, REL).unwrap().is_none());
}

#[test]
fn a_certificate_read_back_from_json_verifies_and_a_tampered_one_does_not() {
    // the filtered pendulum loop (4 states, three delays, the jitter's uncertainty): every kind
    // of matrix a certificate has, through the JSON a cache stores
    let (sys, F) = pendulum();
    let s = Sampling { period: 2e-3, jitter: 5e-5, measurement: 0.0, output: 1e-3, actuation: 0.0, spread: 0.0, sampled: false };
    let lp = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 10.0, s, vec![]).unwrap();
    // (the settings of the observer loops: Faer's factorisation; the default's are checked below)
    let c = certify(&lp, 0.0, REL, Goal::Feasible, SolverSettings::analysis()).unwrap().expect("certified");
    let c_default = certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().expect("certified by the default settings too");
    assert!(verify_stored(&lp, &c_default, REL).unwrap().is_some());
    let back: LoopCertificate = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    let rho = verify_stored(&lp, &back, REL).unwrap().expect("the stored certificate verifies");
    assert_eq!(rho, c.margin_found, "the same matrices give the same margin");
    let tampered = |what: &str, f: &dyn Fn(&mut LoopCertificate)| {
        let mut bad = back.clone();
        f(&mut bad);
        assert!(verify_stored(&lp, &bad, REL).unwrap().is_none(), "{what} passed");
    };
    tampered("P scaled by 100", &|b| b.P.iter_mut().flatten().for_each(|v| *v *= 100.0));
    tampered("P scaled by 1/100", &|b| b.P.iter_mut().flatten().for_each(|v| *v *= 0.01));
    tampered("a changed entry of P2", &|b| b.P2[0][0] += 100.0 * (1.0 + b.P2[0][0].abs()));
    tampered("a sign-flipped S12", &|b| b.delay_terms[0][2].iter_mut().flatten().for_each(|v| *v = -*v));
    tampered("a negative decay rate", &|b| b.alpha = -1.0);
    tampered("a negative epsilon", &|b| b.epsilon = -1.0 - b.epsilon.abs());
    // a skew part in a weight (its symmetric part unchanged): Ψ would carry it, the functional not
    tampered("a skew part in P", &|b| {
        let d = 1e-3 * b.P[0][0].abs();
        b.P[0][1] += d;
        b.P[1][0] -= d;
    });
    // the same certificate does not cover the loop at a much longer output delay
    let far = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 10.0, Sampling { output: 0.2, ..s }, vec![]).unwrap();
    assert!(verify_stored(&far, &back, REL).unwrap().is_none());
    // shapes that do not fit the loop are an error naming the field
    let mut short = back.clone();
    short.P.pop();
    let e = verify_stored(&lp, &short, REL).unwrap_err().to_string();
    assert!(e.contains("certificate.P"), "{e}");
    let mut fewer = back.clone();
    fewer.delay_terms.pop();
    assert!(verify_stored(&lp, &fewer, REL).is_err());
}

#[test]
fn bad_input_names_the_field() {
    let mut lp = scalar(0.0, 1.0, 0.5);
    lp.A1 = DMatrix::zeros(2, 2);
    let e = certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap_err().to_string();
    assert!(e.contains("A1"), "{e}");
    let mut lp = scalar(0.0, 1.0, f64::NAN);
    lp.delayed[0].h = f64::NAN;
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap_err().to_string().contains("delayed[0].h"));
    let lp = scalar(0.0, 1.0, 0.5);
    assert!(certify(&lp, -1.0, REL, Goal::Feasible, solver()).unwrap_err().to_string().contains("alpha"));
    assert!(certify(&lp, 0.5, REL, Goal::Bound { index: 0 }, solver()).unwrap_err().to_string().contains("alpha"));
    let sys = builtin("rip-linearized");
    assert!(gain_loop(&sys, &DMatrix::zeros(1, 3), 0.01, vec![]).unwrap_err().to_string().contains("F"));
    let F = DMatrix::zeros(1, 4);
    let s = Sampling { period: 0.0, jitter: 0.0, measurement: 0.0, output: 0.0, actuation: 0.0, spread: 0.0, sampled: false };
    assert!(filtered_loop(&sys, &F, &[0, 2], 100.0, s, vec![]).unwrap_err().to_string().contains("period"));
    let s = Sampling { period: 1e-3, ..s };
    assert!(filtered_loop(&sys, &F, &[3], 100.0, s, vec![]).unwrap_err().to_string().contains("positions"));
}



#[test]
fn region_fit_puts_the_ellipsoid_inside_a_box_only_when_the_peak_fits() {
    // ż = −a z + w: the smallest ellipsoid is |z| ≤ w̄/a, so it fits |z| ≤ 2w̄/a and never |z| ≤ w̄/(2a)
    let (a, wb) = (2.0, 0.3);
    let lp = Loop {
        A: m1(-a), A1: m1(0.0), tau: 0.0, delayed: vec![],
        G: DMatrix::zeros(1, 0), L: DMatrix::zeros(0, 1), uncertain: vec![],
        disturbances: vec![Disturbance { B: m1(1.0), bound: wb }],
    };
    let ratio = |r: f64| {
        let c = certify(&lp, 1.0, REL, Goal::Region { radii: vec![r] }, solver()).unwrap().expect("a certificate");
        c.bounds[0] / r
    };
    let wide = ratio(2.0 * wb / a);
    assert!(wide <= 0.5 * (1.0 + 4.0 * REL) && wide >= 0.5 * (1.0 - 1e-6), "{wide}");
    assert!(ratio(0.5 * wb / a) >= 2.0 * (1.0 - 1e-6));
    assert!(certify(&lp, 1.0, REL, Goal::Region { radii: vec![f64::INFINITY] }, solver()).unwrap_err().to_string().contains("region"));
}

#[test]
fn an_envelope_is_the_ellipsoid_through_the_start_and_contains_it() {
    // ż = −z: V = p z², the start's level p z₀², so the box the solution never leaves is exactly
    // |z| ≤ |z₀| (the solution decays monotonically): the envelope finds it, to solver accuracy
    let lp = Loop { delayed: vec![], ..scalar(-1.0, 0.0, 0.0) };
    let z0 = 0.3;
    let c = certify(&lp, 0.0, REL, Goal::Envelope { radii: vec![1.0], initial: vec![z0] }, solver()).unwrap().expect("a certificate");
    assert!((c.bounds[0] - z0).abs() <= 1e-6 * z0, "{:?}", c.bounds);
    assert!((c.level - 1.0).abs() <= 1e-6, "V(0) = {} (the start sits on V = 1)", c.level);
    // with a delay the start's history adds h z₀ᵀSz₀: the box still holds the start
    let lp = scalar(-1.0, 0.5, 0.5);
    let c = certify(&lp, 0.0, REL, Goal::Envelope { radii: vec![1.0], initial: vec![z0] }, solver()).unwrap().expect("a certificate");
    assert!(c.bounds[0] >= z0 && c.level <= 1.0 + 1e-9, "{:?} {}", c.bounds, c.level);
    // what an envelope cannot claim is refused, naming the field
    let err = |lp: &Loop, goal: Goal| certify(lp, 0.0, REL, goal, solver()).unwrap_err().to_string();
    assert!(err(&lp, Goal::Envelope { radii: vec![1.0], initial: vec![0.0] }).contains("initial"));
    assert!(err(&lp, Goal::Envelope { radii: vec![f64::INFINITY], initial: vec![z0] }).contains("region"));
    let disturbed = Loop { disturbances: vec![Disturbance { B: m1(1.0), bound: 0.1 }], ..scalar(-1.0, 0.5, 0.5) };
    assert!(err(&disturbed, Goal::Envelope { radii: vec![1.0], initial: vec![z0] }).contains("disturbances"));
    assert!(riplmi::analysis::certify_order(&lp, 0.0, REL, Goal::Envelope { radii: vec![1.0], initial: vec![z0] }, solver(), 2)
        .unwrap_err().to_string().contains("order"));
}

/// `(max |z(t)|, min z(t))` over `[0, span]` of `ż = −k z(t − h(t))` from the constant history
/// `z ≡ z0`, by Euler's method at step `dt` (`h(t)` a whole number of steps, chosen by
/// `delay(step)`).
fn peak_of_delayed(k: f64, z0: f64, dt: f64, span: f64, delay: impl Fn(usize) -> usize) -> (f64, f64) {
    let steps = (span / dt) as usize;
    let mut z = vec![z0; 1];
    let (mut peak, mut low) = (z0.abs(), z0);
    for i in 0..steps {
        let back = delay(i).min(i);
        let zd = if back >= z.len() { z0 } else { z[z.len() - 1 - back] };
        let next = z[z.len() - 1] - dt * k * zd;
        peak = peak.max(next.abs());
        low = low.min(next);
        z.push(next);
    }
    (peak, low)
}

#[test]
fn an_order_1_envelope_holds_the_solution_and_is_no_looser_than_jensens() {
    // ż = −z(t − h(t)), h̄ = 0.6: the solution from z ≡ z₀ overshoots through 0. Wirtinger's
    // functional carries ζ = (z, ∫_{t−h̄}^t z): at the constant start ζ₀ = (z₀, h̄ z₀), and the box is
    // √(V(0) (P̂⁻¹)₀₀), not √(V(0)/p)
    let (k, h, z0) = (1.0, 0.6, 0.3);
    let lp = scalar(0.0, k, h);
    let goal = || Goal::Envelope { radii: vec![1.0], initial: vec![z0] };
    let c0 = certify(&lp, 0.0, REL, goal(), solver()).unwrap().expect("Jensen's envelope");
    let c1 = riplmi::analysis::certify_order(&lp, 0.0, REL, goal(), solver(), 1).unwrap().expect("Wirtinger's envelope");
    assert_eq!((c0.order, c1.order), (0, 1));
    // V(0) from the matrices: ζ₀ᵀP̂ζ₀ + h̄ z₀ S₁ z₀ (the double integral vanishes on a constant history)
    let (p, q, u, s1) = (c1.P[0][0], c1.Q[0][0][0], c1.U[0][0][0], c1.delay_terms[0][0][0][0]);
    let level = p * z0 * z0 + 2.0 * q * z0 * (h * z0) + u * (h * z0) * (h * z0) + h * s1 * z0 * z0;
    assert!((c1.level - level).abs() <= 1e-12 * level.abs().max(1.0), "{} against {level}", c1.level);
    let box1 = (c1.level * u / (p * u - q * q)).sqrt();
    assert!((c1.bounds[0] - box1).abs() <= 1e-9 * box1, "{:?} against {box1}", c1.bounds);
    // monotone in the order: Wirtinger's box no wider than Jensen's (the solver's accuracy)
    assert!(c1.bounds[0] <= c0.bounds[0] * (1.0 + 1e-6), "{:?} against {:?}", c1.bounds, c0.bounds);
    // what it claims, run (Euler at 1e-4: its error is far below the gap to the bound): the
    // constant delay and one switching between 0 and h̄ every 50 ms stay in the box
    let dt = 1e-4;
    let full = (h / dt).round() as usize;
    let (constant, low) = peak_of_delayed(k, z0, dt, 30.0, |_| full);
    let (switching, _) = peak_of_delayed(k, z0, dt, 30.0, |i| if (i / 500) % 2 == 0 { full } else { 0 });
    assert!(low < 0.0, "the delayed solution swings through 0: {low}");
    assert!(constant <= c1.bounds[0] && switching <= c1.bounds[0], "{constant} {switching} against {:?}", c1.bounds);
    // a tampered coupling is refused by the verification
    let mut bad = c1.clone();
    bad.Q[0][0][0] = 10.0 * (p * u).sqrt();
    assert!(verify_stored(&lp, &bad, REL).unwrap().is_none());
    assert!(verify_stored(&lp, &c1, REL).unwrap().is_some());
}

#[test]
fn preconditioning_lets_a_fast_filter_loop_be_solved() {
    // a 50 Hz filter on the pendulum: eigenvalues from −5 to −314 rad/s; without the change of
    // coordinates the solver stopped on numerical errors; the certificate is verified in z
    let (sys, F) = pendulum();
    let s = Sampling { period: 2e-3, jitter: 5e-5, measurement: 0.0, output: 1e-3, actuation: 0.0, spread: 0.0, sampled: false };
    let lp = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 50.0, s, vec![]).unwrap();
    let c = certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().expect("certified");
    assert!(c.margin_found >= REL);
}

#[test]
fn an_interval_delay_is_certified_beyond_what_its_upper_bound_alone_allows() {
    // ż = −z(t − h(t)): with h(t) ∈ [0, b] a certificate stops below the 3/2 of time-varying
    // delays; with h(t) ∈ [1, b] the lower end is used and b goes further, and never past π/2,
    // where the constant delay b itself is unstable
    let (b0, _) = max_delay(|b| scalar(0.0, 1.0, b), 3.0, 1e-3, REL, solver()).unwrap().unwrap();
    let interval = |w: f64| Loop { delayed: vec![Delayed::within(m1(-1.0), 1.0, 1.0 + w)], ..scalar(0.0, 1.0, 0.0) };
    let (w, c) = max_delay(interval, 1.0, 1e-3, REL, solver()).unwrap().expect("the constant delay 1 is certified");
    let b1 = 1.0 + w;
    assert!(b1 < std::f64::consts::FRAC_PI_2, "certified [1, {b1}], past pi/2");
    assert!(b1 > b0 + 0.02, "the interval [1, {b1}] certifies no more than [0, {b0}]");
    assert_eq!(c.anchor_terms.len(), 1, "the lower end 1 has a segment of its own");
}

#[test]
fn an_interval_delay_beside_the_plant_delay_is_chained_to_it() {
    // ż = −½ z(t − τ) − ½ z(t − h(t)), τ = 1: at h = τ this is ż = −z(t − 1), stable; an interval
    // [τ, τ + w] starts at the plant's own block, and one that starts a hair before τ (an
    // observer's model delay rounded to its period) keeps its segment chained to τ's, so the two
    // certify about the same width; each certified width has a stable constant-delay loop
    let plant = |lower: f64, w: f64| Loop {
        A: m1(0.0), A1: m1(-0.5), tau: 1.0,
        delayed: vec![Delayed::within(m1(-0.5), lower, 1.0 + w)],
        G: DMatrix::zeros(1, 0), L: DMatrix::zeros(0, 1), uncertain: vec![], disturbances: vec![],
    };
    let (w_tau, c) = max_delay(|w| plant(1.0, w), 1.0, 1e-3, REL, solver()).unwrap().expect("certified at h = tau");
    assert!(w_tau > 0.05, "only [tau, tau + {w_tau}]");
    assert!(c.anchor_terms.is_empty(), "lower = tau uses the plant's block");
    let (w_near, c) = max_delay(|w| plant(1.0 - 1e-4, w), 1.0, 1e-3, REL, solver()).unwrap().expect("certified near tau");
    assert_eq!(c.anchor_terms.len(), 1);
    assert!((w_near - w_tau).abs() < 0.05 * w_tau, "a lower end 1e-4 below tau: width {w_near} against {w_tau}");
    for (lower, w) in [(1.0, w_tau), (1.0 - 1e-4, w_near)] {
        for a in riplmi::analysis::spectral_check(&plant(lower, w)) {
            assert!(a < 0.0, "certified [{lower}, {}] has a constant delay with abscissa {a}", 1.0 + w);
        }
    }
}

/// `ẍ = 9x − ½ẋ + u` (an upright pendulum), its position measured; the gain places `A + BF` at
/// −3, −3.
fn upright() -> (System, DMatrix<f64>) {
    let (mut s, _) = pendulum();
    s.A = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 9.0, -0.5]);
    s.B = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    s.C = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    (s, DMatrix::from_row_slice(1, 2, &[-18.0, -5.5]))
}

/// The observer of `sys` at period `T`: `Φ, Γ` the exact zero-order-hold model, gain `K`.
fn observer_of(sys: &System, T: f64, K: &[f64], Gd: DMatrix<f64>, delay: usize) -> Observer {
    let n = sys.nstates();
    let mut M = DMatrix::zeros(n + 1, n + 1);
    M.view_mut((0, 0), (n, n)).copy_from(&sys.A);
    M.view_mut((0, n), (n, 1)).copy_from(&sys.B);
    let E = riplmi::linalg::expm(&(M * T));
    Observer { Phi: E.view((0, 0), (n, n)).into_owned(), Gamma: E.view((0, n), (n, 1)).into_owned(), Gd, C: sys.C.clone(),
               K: DMatrix::from_column_slice(n, 1, K), delay }
}

fn nominal(T: f64) -> Sampling {
    Sampling { period: T, jitter: 0.0, measurement: 0.0, output: 0.0, actuation: 0.0, spread: 0.0, sampled: false }
}

#[test]
fn the_observer_loop_is_exactly_the_sampled_loop_over_a_period() {
    // held over [tₖ, tₖ₊₁) (no latency): the law's and the observer's inputs are the samples zₖ,
    // the observer's delayed term the sample z_{k−d}; integrating the continuous loop over one
    // period must give the discrete recursion of the estimator and the ZOH plant, to round-off
    let (sys, F) = upright();
    let T = 0.01;
    let Gd = DMatrix::from_row_slice(2, 2, &[0.01, 0.02, -0.03, 0.04]);
    let ob = observer_of(&sys, T, &[0.2, 1.0], Gd.clone(), 3);
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, nominal(T), vec![]).unwrap();
    assert_eq!(lp.delayed.len(), 3);
    assert!((lp.delayed[2].lower - 3.0 * T).abs() < 1e-15 && (lp.delayed[2].h - 4.0 * T).abs() < 1e-15);
    let nz = 4;
    let mut big = DMatrix::zeros(3 * nz, 3 * nz);
    big.view_mut((0, 0), (nz, nz)).copy_from(&lp.A);
    big.view_mut((0, nz), (nz, nz)).copy_from(&(&lp.delayed[0].A + &lp.delayed[1].A));
    big.view_mut((0, 2 * nz), (nz, nz)).copy_from(&lp.delayed[2].A);
    let X = riplmi::linalg::expm(&(big * T));
    let now = X.view((0, 0), (nz, nz)) + X.view((0, nz), (nz, nz));
    let del = X.view((0, 2 * nz), (nz, nz)).into_owned();
    // the discrete loop on [xₖ; x̄ₖ], x̄ₖ = x̂ₖ − K yₖ
    let (Phi, Gam, K, C) = (&ob.Phi, &ob.Gamma, &ob.K, &ob.C);
    let E = DMatrix::<f64>::identity(2, 2) - K * C;
    let mut d_now = DMatrix::zeros(nz, nz);
    d_now.view_mut((0, 0), (2, 2)).copy_from(&(Phi + Gam * &F * K * C));
    d_now.view_mut((0, 2), (2, 2)).copy_from(&(Gam * &F));
    d_now.view_mut((2, 0), (2, 2)).copy_from(&(&E * Phi * K * C + &E * Gam * &F * K * C));
    d_now.view_mut((2, 2), (2, 2)).copy_from(&(&E * Phi + &E * Gam * &F));
    let mut d_del = DMatrix::zeros(nz, nz);
    d_del.view_mut((2, 0), (2, 2)).copy_from(&(&E * &Gd * K * C));
    d_del.view_mut((2, 2), (2, 2)).copy_from(&(&E * &Gd));
    // the logarithm is accurate to about 1e-13 here; the products and the exponential add a few ulps
    let err_now = (&now - &d_now).norm() / d_now.norm();
    let err_del = (&del - &d_del).norm() / d_now.norm();
    assert!(err_now < 1e-10 && err_del < 1e-10, "continuous equivalent off by {err_now:e}, {err_del:e}");
}

#[test]
fn the_observer_loop_is_certified_only_where_the_sampled_loop_is_stable() {
    let (sys, F) = upright();
    // T = 10 ms: the sampled loop's spectral radius is e^{−0.03}; certified
    let ob = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, nominal(0.01), vec![]).unwrap();
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_some(), "the stable sampled loop is not certified");
    // T = 150 ms with the same gain K: the observer's error map has the eigenvalue 1.049, the
    // sampled loop diverges; no certificate may exist
    let ob = observer_of(&sys, 0.15, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let E = DMatrix::<f64>::identity(2, 2) - &ob.K * &ob.C;
    let rho = riplmi::linalg::complex_eigenvalues(&E * &ob.Phi).unwrap().iter().map(|z| z.norm()).fold(0.0, f64::max);
    assert!(rho > 1.0);
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, nominal(0.15), vec![]).unwrap();
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_none(), "a diverging sampled loop was certified");
}

#[test]
fn an_observer_without_a_continuous_equivalent_is_refused_by_name() {
    let (sys, F) = upright();
    // K = [1.5, 0]: (I − KC)Φ has the eigenvalue ≈ −0.5 (the position estimate overshoots)
    let ob = observer_of(&sys, 0.01, &[1.5, 0.0], DMatrix::zeros(2, 2), 0);
    let e = riplmi::analysis::observer_loop(&sys, &F, &ob, nominal(0.01), vec![]).unwrap_err().to_string();
    assert!(e.contains("K") && e.contains("real eigenvalue"), "{e}");
    let mut bad = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    bad.Gd = DMatrix::zeros(3, 3);
    let e = riplmi::analysis::observer_loop(&sys, &F, &bad, nominal(0.01), vec![]).unwrap_err().to_string();
    assert!(e.contains("Gd"), "{e}");
    let ok = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let e = riplmi::analysis::observer_loop(&sys, &F, &ok, Sampling { period: -1.0, ..nominal(0.01) }, vec![]).unwrap_err().to_string();
    assert!(e.contains("period"), "{e}");
    let mut lp = scalar(0.0, 1.0, 0.5);
    lp.delayed[0].lower = 0.7;
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap_err().to_string().contains("delayed[0].lower"));
}

/// The rollout's discrete loop (src/controller.rs) through the observer, on the exact ZOH plant,
/// with an actuation delay of `a` periods (no latency, no jitter): the observer is fed the input
/// *sent* at the previous step, `cₖ₋₁₋ₐ`. State `[xₖ; x̂ₖ₋₁; cₖ₋₁, …, cₖ₋₁₋ₐ]`; its spectral radius.
fn rollout_radius(sys: &System, F: &DMatrix<f64>, ob: &Observer, a: usize) -> f64 {
    let n = sys.nstates();
    let ns = 2 * n + a + 1;
    let sel = |r0: usize, len: usize| {
        let mut S = DMatrix::zeros(len, ns);
        for i in 0..len {
            S[(i, r0 + i)] = 1.0;
        }
        S
    };
    let (X, Xh, sent_prev) = (sel(0, n), sel(n, n), sel(2 * n + a, 1));
    let E = DMatrix::<f64>::identity(n, n) - &ob.K * &ob.C;
    let xhat = &E * (&ob.Phi * &Xh + &ob.Gamma * &sent_prev) + &ob.K * &ob.C * &X;
    let c = F * &xhat;
    let sent = if a == 0 { c.clone() } else { sel(2 * n + a - 1, 1) };
    let mut Mx = DMatrix::zeros(ns, ns);
    Mx.view_mut((0, 0), (n, ns)).copy_from(&(&ob.Phi * &X + &ob.Gamma * &sent));
    Mx.view_mut((n, 0), (n, ns)).copy_from(&xhat);
    Mx.view_mut((2 * n, 0), (1, ns)).copy_from(&c);
    for i in 1..=a {
        Mx.view_mut((2 * n + i, 0), (1, ns)).copy_from(&sel(2 * n + i - 1, 1));
    }
    riplmi::linalg::complex_eigenvalues(Mx).unwrap().iter().map(|z| z.norm()).fold(0.0, f64::max)
}

#[test]
fn the_observer_is_fed_the_input_sent_so_an_actuation_delay_reaches_it_too() {
    // found in review: a gain and observer whose loop diverges with 5 periods of actuation delay
    // (the observer fed the delayed input), but converges if the observer were fed the input
    // just computed; a certificate of the latter loop is no certificate of the former
    let (mut sys, _) = upright();
    sys.A = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 10.184, 0.0]);
    let F = DMatrix::from_row_slice(1, 2, &[-245.79341685875843, -34.27258267300614]);
    let T = 0.011;
    let ob = observer_of(&sys, T, &[0.199949, 1.113299], DMatrix::zeros(2, 2), 0);
    assert!(rollout_radius(&sys, &F, &ob, 5) > 1.02, "the rollout's loop should diverge");
    let s = Sampling { output: 5.0 * T, actuation: 5.0 * T, ..nominal(T) };
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, s, vec![]).unwrap();
    assert_eq!(lp.delayed.len(), 3, "the fed input is a delay of its own");
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_none(), "a diverging loop was certified");
    // a small actuation delay on the slower pendulum: the rollout's loop converges and is certified
    let (sys, F) = upright();
    let ob = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    assert!(rollout_radius(&sys, &F, &ob, 2) < 1.0);
    let s = Sampling { output: 0.02, actuation: 0.02, ..nominal(0.01) };
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, s, vec![]).unwrap();
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_some());
}

#[test]
fn the_sampling_jitter_is_an_uncertainty_on_each_measured_term() {
    // the rollout reads each angle as at tₖ + δₖ, to first order y = (C + δ C_r) x(tₖ): one
    // norm-bounded term per measured sample, scaled by the jitter bound; none without jitter
    let (sys, F) = upright();
    let ob = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let lp0 = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { output: 1e-3, ..nominal(0.01) }, vec![]).unwrap();
    assert!(lp0.uncertain.is_empty());
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { output: 1e-3, jitter: 1e-3, ..nominal(0.01) }, vec![]).unwrap();
    assert_eq!(lp.uncertain.len(), lp.delayed.len(), "one per measured term");
    for (u, d) in lp.uncertain.iter().zip(&lp.delayed) {
        // the rate of the measured position (state 1) is what the jitter multiplies
        let E = u.E.iter().flatten().next().unwrap();
        assert_eq!(E[(0, 1)], 1.0);
        assert!(u.D.norm() > 0.0 && u.D.norm() <= 1e-3 * d.A.norm() * 10.0);
    }
    // the samples stay on the grid: the same delays as without jitter, except the law's output,
    // applied up to the jitter late as the rollout applies it (its bound longer by it)
    for (a, b) in lp.delayed.iter().zip(&lp0.delayed) {
        let on_plant = a.A.rows(0, sys.nstates()).iter().any(|v| *v != 0.0);
        assert_eq!(a.lower, b.lower);
        assert!((a.h - b.h - if on_plant { 1e-3 } else { 0.0 }).abs() < 1e-15, "{} against {} (law: {on_plant})", a.h, b.h);
    }
    assert!(certify(&lp, 0.0, REL, Goal::Feasible, solver()).unwrap().is_some());
}

#[test]
fn a_solver_panic_is_a_solve_that_did_not_conclude() {
    // found in review: Clarabel panicked (in its chordal decomposition) on this observer loop; a
    // panic must not cross into Python nor abort a margin search: certify answers
    let mut s = common::scalar_delay_system(0.0, 0.0);
    s.A = DMatrix::from_row_slice(4, 4, &[0.0, 1.0, 0.0, 0.0, -244.18633084915479, 6.015148115783411, 52.00897785862569, 2.4546237298413085, 0.0, 0.0, 0.0, 1.0, 7.773225916625328, 8.866519904133037, -318.0238970593425, -42.15289843519058]);
    s.A1 = DMatrix::zeros(4, 4);
    s.B = DMatrix::from_row_slice(4, 1, &[0.0, 1.7445617440625845, 0.0, 0.3340747719624928]);
    s.C = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    s.L = DMatrix::zeros(4, 4);
    s.G = DMatrix::zeros(4, 1);
    s.f0 = nalgebra::DVector::zeros(4);
    s.uncertainty = riplmi::system::Uncertainty::none(4, 1);
    let F = DMatrix::from_row_slice(1, 4, &[-23.974695287834713, -25.839808797296243, -29.695662281642456, -1.34659315172361]);
    let ob = Observer { Phi: DMatrix::from_row_slice(4, 4, &[0.9910509557058771, 0.008692459799101939, 0.0018291525512218597, 8.49447658279459e-5, -2.121919569541268, 1.0440905533449298, 0.42507148376509, 0.01958520255824263, 4.395989579236972e-5, 0.0002897816259393687, 0.989841563696794, 0.007115205856725133, -0.015452609418016594, 0.06487415364770747, -2.247734248767868, 0.6906263187282881]), Gamma: DMatrix::from_row_slice(4, 1, &[6.403013540581714e-5, 0.01519291073058855, 1.2184586729054702e-5, 0.0028825527127977176]), Gd: DMatrix::from_row_slice(4, 4, &[0.03161222729742971, 0.010431520716144095, -0.02017417358098411, -0.049668183282924716, -0.037171575912802825, 0.014537405587150748, -0.046548562560035936, 0.020170069884453162, -0.03762965195799503, 0.04678796836171127, 0.037906335128238294, -0.011470301139101337, -0.006015503677021229, -0.003076216391978616, 0.048706548835840635, -0.03580273943410161]), C: DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]), K: DMatrix::from_row_slice(4, 2, &[0.8334769058559935, 0.0661432119939171, 4.982322693875361, 0.05138548575594912, -0.0058521585893377, 0.8361467206037266, 0.07683117065490344, 2.3724378969984734]), delay: 2 };
    let T = 0.008495060013876694;
    let smp = Sampling { period: T, jitter: 0.0, measurement: T, output: 0.00637129501040752, actuation: 0.0, spread: 0.0, sampled: false };
    let lp = riplmi::analysis::observer_loop(&s, &F, &ob, smp, vec![]).unwrap();
    let r = std::panic::catch_unwind(|| certify(&lp, 0.0, REL, Goal::Feasible, solver()));
    assert!(matches!(r, Ok(Ok(_))), "certify panicked or failed");
}

/// `upright()` with an uncertain input gain, `B + D_B Δ_B E_B`, `|Δ_B| ≤ 1`.
fn upright_uncertain_input() -> (System, DMatrix<f64>) {
    let (mut sys, F) = upright();
    sys.uncertainty.DB = DMatrix::from_row_slice(2, 1, &[0.0, 0.05]);
    sys.uncertainty.EB = DMatrix::from_row_slice(1, 1, &[1.0]);
    (sys, F)
}

/// The input the law's delayed term puts into the plant's rows (`n` of them), as the loop models
/// it: `A_k z` plus every uncertainty acting on delay `k`, its `Δ` chosen by what it is (the
/// input gain's `Δ_B`, the jitter's `δ/j`, their product for the cross term).
fn modelled_input(lp: &Loop, k: usize, z: &DMatrix<f64>, n: usize, DB: &DMatrix<f64>, j: f64, dB: f64, delta: f64) -> DMatrix<f64> {
    let mut v = &lp.delayed[k].A * z;
    for u in &lp.uncertain {
        let Some(E) = &u.E[k + 1] else { continue };
        let top = u.D.view((0, 0), DB.shape()).into_owned();
        // the jitter centred: radius r = j/2 about j/2, Δ = (δ − j/2)/r
        let r = 0.5 * j;
        let e = (delta - r) / r;
        let d = if u.D.ncols() == DB.ncols() && top == *DB { dB } else if u.D.ncols() == DB.ncols() && top == DB * r { dB * e } else { e };
        v += &u.D * E * z * d;
    }
    v.rows(0, n).into_owned()
}

#[test]
fn the_jitter_and_an_uncertain_input_gain_give_their_cross_term() {
    // found in review: with B + D_B Δ_B E_B the law's jittered term D_B Δ_B E_B K δ C_r x was
    // missing; the modelled input must be exactly the rollout's, for every Δ_B and δ
    let (sys, F) = upright_uncertain_input();
    let (j, n) = (1e-3, 2);
    let DB = sys.uncertainty.DB.clone();
    let Bt = |dB: f64| &sys.B + &DB * dB * &sys.uncertainty.EB;
    let x = DMatrix::from_column_slice(2, 1, &[0.3, -1.7]);
    // the state loop, ideal rate sensors: u = F (x + δ R x), R the position's rate into its slot
    let lp = riplmi::analysis::sampled_gain_loop(&sys, &F, 0.01, &[0], j, vec![]).unwrap();
    let R = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    // the observer loop: u = F ξ + F K (C + δ C_r) x on z = [x; ξ]
    let ob = observer_of(&sys, 0.01, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let lo = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { output: 1e-3, jitter: j, ..nominal(0.01) }, vec![]).unwrap();
    let xi = DMatrix::from_column_slice(2, 1, &[0.1, 0.4]);
    let mut z = DMatrix::zeros(4, 1);
    z.view_mut((0, 0), (2, 1)).copy_from(&x);
    z.view_mut((2, 0), (2, 1)).copy_from(&xi);
    let Cr = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
    for (dB, delta) in [(1.0, j), (-0.6, 0.3 * j), (0.9, 0.0)] {
        let want = Bt(dB) * &F * (&x + &R * &x * delta);
        let got = modelled_input(&lp, 0, &x, n, &DB, j, dB, delta);
        assert!((&got - &want).norm() <= 1e-12 * want.norm(), "state loop: {got} against {want}");
        let want = Bt(dB) * (&F * &xi + &F * &ob.K * (&ob.C * &x + &Cr * &x * delta));
        let got = modelled_input(&lo, 0, &z, n, &DB, j, dB, delta);
        assert!((&got - &want).norm() <= 1e-12 * want.norm(), "observer loop: {got} against {want}");
    }
    // and the filtered loop's law term (u = K_y y − K_ξ ξ on the one position)
    let lf = filtered_loop(&sys, &F, &[0], 2.0 * std::f64::consts::PI * 10.0, Sampling { output: 1e-3, jitter: j, ..nominal(0.01) }, vec![]).unwrap();
    let crosses = |lp: &Loop| lp.uncertain.iter().filter(|u| u.D.ncols() == 1 && u.D.view((0, 0), (2, 1)).into_owned() == &DB * (0.5 * j)).count();
    assert_eq!((crosses(&lp), crosses(&lo), crosses(&lf)), (1, 1, 1), "one cross term each, on the law's measured term");
    for (name, l) in [("state", &lp), ("observer", &lo), ("filtered", &lf)] {
        assert!(certify(l, 0.0, REL, Goal::Feasible, solver()).unwrap().is_some(), "{name} loop not certified");
    }
}

#[test]
fn the_state_loop_reads_the_jitter_as_the_rollout_does() {
    // positions read δ ∈ [0, j] late with exact rates: the samples stay on the grid (the same
    // delay as without jitter), the law reads the positions j/2 late on average, and the rest is
    // one norm-bounded term of radius j/2 on the law's delay
    let (sys, F) = upright();
    let j = 1e-3;
    let lp0 = gain_loop(&sys, &F, 0.02, vec![]).unwrap();
    let lp = riplmi::analysis::sampled_gain_loop(&sys, &F, 0.02, &[0], j, vec![]).unwrap();
    assert_eq!((lp.delayed.len(), lp.delayed[0].h, lp.delayed[0].lower), (1, 0.02, 0.0));
    let R = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let law = |d: f64| &sys.B * &F * (DMatrix::identity(2, 2) + &R * d);
    assert!((&lp.delayed[0].A - law(0.5 * j)).norm() < 1e-12 && law(0.5 * j) != lp0.delayed[0].A);
    assert_eq!(lp.uncertain.len(), 1);
    assert!((lp.uncertain[0].D.norm() - 0.5 * j * (&sys.B * F[(0, 0)]).norm()).abs() < 1e-15);
    // a larger jitter is a larger uncertainty: it costs margin; and at the certified margin the
    // loop with either extreme δ held constant is stable (the spectrum, independently)
    let m = |j: f64| max_delay(|h| riplmi::analysis::sampled_gain_loop(&sys, &F, h, &[0], j, vec![]).unwrap(), 0.5, 1e-4, REL, solver()).unwrap().unwrap().0;
    let (m1, m2) = (m(2e-3), m(1e-2));
    assert!(m2 < m1, "margins {m1}, {m2} at jitter 2 ms, 10 ms");
    for (jit, h) in [(2e-3, m1), (1e-2, m2)] {
        for d in [0.0, jit] {
            let a = riplmi::spectrum::spectrum_multi(&sys.A, &[(sys.A1.clone(), sys.tau), (law(d), h)], riplmi::spectrum::DEFAULT_NODES).abscissa;
            assert!(a < 0.0, "jitter {jit}: delta {d} at the certified {h} has abscissa {a}");
        }
    }
    assert!(riplmi::analysis::sampled_gain_loop(&sys, &F, 0.02, &[1], 1e-3, vec![]).unwrap_err().to_string().contains("positions"));
    assert!(riplmi::analysis::sampled_gain_loop(&sys, &F, 0.02, &[0], -1.0, vec![]).unwrap_err().to_string().contains("jitter"));
}

#[test]
fn a_margin_search_widens_the_actuation_delay_so_each_smaller_one_is_covered() {
    // found in review: the search moved the observer's fed input to [h, h + T] instead of
    // widening it to [0, h + T], so a certificate at h said nothing of the delays below h; with
    // the spread, each whole-period actuation delay up to the margin has a converging rollout
    let (sys, F) = upright();
    let T = 0.01;
    let ob = observer_of(&sys, T, &[0.2, 1.0], DMatrix::zeros(2, 2), 0);
    let at = |w: f64| riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { spread: w, ..nominal(T) }, vec![]).unwrap();
    let lp = at(0.03);
    let fed = lp.delayed.iter().find(|d| d.h == 0.03 + T && d.lower == 0.0);
    assert_eq!(lp.delayed.len(), 3, "the law's, the observer's last sample, the fed input");
    assert!(fed.is_some(), "the fed input spans [0, 0.03 + T]: {:?}", lp.delayed.iter().map(|d| (d.lower, d.h)).collect::<Vec<_>>());
    let (w, _) = max_delay(at, 0.2, 1e-3, REL, solver()).unwrap().expect("certified without actuation delay");
    assert!(w >= T, "margin {w} below one period");
    for a in 0..=((w / T).floor() as usize) {
        assert!(rollout_radius(&sys, &F, &ob, a) < 1.0, "{a} periods of actuation delay diverge; margin {w}");
    }
}

#[test]
fn the_filtered_loops_law_term_with_jitter_and_an_uncertain_input_gain_is_the_rollouts() {
    // review 13: the docs say the modelled input equals the true one, cross term included, for
    // the filtered loop too; the test above only counted its cross terms. Here the law's term on
    // z = [x; ξ] (measurement not delayed: one shared delay) for every Δ_B and δ:
    // (B + D_B Δ_B E_B) (K_y (C_p x + δ C_r x) − K_ξ ξ)
    let (sys, F) = upright_uncertain_input();
    let (j, n, T) = (1e-3, 2, 0.01);
    let w = 2.0 * std::f64::consts::PI * 10.0;
    let DB = sys.uncertainty.DB.clone();
    let Bt = |dB: f64| &sys.B + &DB * dB * &sys.uncertainty.EB;
    let lf = filtered_loop(&sys, &F, &[0], w, Sampling { output: 1e-3, jitter: j, ..nominal(T) }, vec![]).unwrap();
    let kappa = (1.0 - (-w * T).exp()) / T;
    let (Ky, Kxi) = (F[(0, 0)] + kappa * F[(0, 1)], kappa * F[(0, 1)]);
    let z = DMatrix::from_column_slice(3, 1, &[0.3, -1.7, 0.25]);
    for (dB, delta) in [(1.0, j), (-0.6, 0.3 * j), (0.9, 0.0), (0.0, 0.5 * j)] {
        let u = Ky * (z[0] + delta * z[1]) - Kxi * z[2];
        let want = Bt(dB) * u;
        let got = modelled_input(&lf, 0, &z, n, &DB, j, dB, delta);
        assert!((&got - &want).norm() <= 1e-12 * want.norm(), "filtered loop: {got} against {want}");
    }
    // the command applied up to the jitter late, as the rollout applies it: the law's bound is
    // longer by it, the filter's input stays on the grid
    let l0 = filtered_loop(&sys, &F, &[0], w, Sampling { output: 1e-3, ..nominal(T) }, vec![]).unwrap();
    assert!((lf.delayed[0].h - (1e-3 + T + j)).abs() < 1e-15 && (l0.delayed[0].h - (1e-3 + T)).abs() < 1e-15);
    assert_eq!(lf.delayed[1].h, l0.delayed[1].h);
}

/// `ż = a z + u` under `u = −k z(tₖ)` held from `tₖ + η` to `tₖ₊₁ + η` (a constant period
/// `T`, any `η ≥ 0`): the spectral radius of the lifted map of `(z(tₖ), …, z(tₖ₋d₋₁))`,
/// `η = dT + η'`, `0 ≤ η' < T`: over `[tₖ, tₖ + η')` the sample `k − d − 1` is applied, then
/// the sample `k − d`, so `z(tₖ₊₁) = e^{aT} z(tₖ) − k ∫_{η'}^T e^{a(T−s)} z(tₖ₋d) − k ∫_0^{η'} e^{a(T−s)} z(tₖ₋d₋₁)`.
fn lifted_radius(a: f64, k: f64, eta: f64, T: f64) -> f64 {
    let d = (eta / T + 1e-12).floor() as usize;
    let rest = (eta - d as f64 * T).max(0.0);
    let int = |from: f64, to: f64| ((a * (T - from)).exp() - (a * (T - to)).exp()) / a;
    let m = d + 2;
    let mut M = DMatrix::zeros(m, m);
    M[(0, 0)] += (a * T).exp();
    M[(0, d)] += -k * int(rest, T);
    M[(0, d + 1)] += -k * int(0.0, rest);
    for i in 1..m {
        M[(i, i - 1)] = 1.0;
    }
    M.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max)
}

/// The sawtooth loop of [`lifted_radius`]: one delayed term, `hⱼ(t) = η + t − tₖ`.
fn scalar_sawtooth(a: f64, k: f64, eta: f64, T: f64) -> Loop {
    Loop { delayed: vec![Delayed::sawtooth(m1(-k), eta, T)], ..scalar(a, k, eta + T) }
}

/// The largest period (on the grid `step`, below `upto`) with a certificate of the sawtooth loop.
fn largest_sampled_period(a: f64, k: f64, eta: f64, step: f64, upto: f64) -> f64 {
    let (mut lo, mut hi) = (0usize, (upto / step).floor() as usize);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if certify(&scalar_sawtooth(a, k, eta, mid as f64 * step), 0.0, REL, Goal::Feasible, solver()).unwrap().is_some() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo as f64 * step
}

#[test]
fn the_sampled_class_certifies_periods_past_the_fast_varying_bound_and_below_the_exact_limit() {
    // ż = z − 2 z(tₖ): the exact limit of the period is ln 3 (η = 0); every constant delay up to
    // 0.6046 is stable, and the fast-varying class certifies less than that
    let (a, k) = (1.0, 2.0);
    assert!((lifted_radius(a, k, 0.0, 3f64.ln() - 1e-9) - 1.0).abs() < 1e-6, "the closed form at ln 3");
    let (fast, _) = max_delay(|h| scalar(a, k, h), 2.0, 1e-3, REL, solver()).unwrap().expect("certified at 0");
    for eta in [0.0, 0.1, 0.2] {
        let T = largest_sampled_period(a, k, eta, 5e-3, 2.0);
        let exact = {
            // the first period with radius 1 on a fine scan
            let mut t = 1e-3;
            while lifted_radius(a, k, eta, t) < 1.0 {
                t += 1e-4;
            }
            t
        };
        // never above the truth: the certified period is stable, the first step past it on the
        // exact scan not yet reached
        assert!(T < exact, "η = {eta}: certified T = {T} at or past the exact {exact}");
        assert!(lifted_radius(a, k, eta, T) < 1.0);
        eprintln!("eta {eta}: sampled T {T} (eta + T = {}), exact {exact}, fast-varying {fast}", eta + T);
        // the sawtooth certifies a longer hold than any-delay-up-to-η+T does
        assert!(eta + T > fast, "η = {eta}: the sampled class's η + T = {} against the fast-varying {fast}", eta + T);
        // and its certificate is one: the sawtooth's weight, verified from the matrices
        let c = certify(&scalar_sawtooth(a, k, eta, T), 0.0, REL, Goal::Feasible, solver()).unwrap().expect("certified");
        assert_eq!(c.W.len(), 1);
        let back: LoopCertificate = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert!(verify_stored(&scalar_sawtooth(a, k, eta, T), &back, REL).unwrap().is_some());
        // a negative weight, no weight, or the same matrices on the fast-varying loop: refused
        let mut bad = back.clone();
        bad.W[0][0][0] = -1.0;
        assert!(verify_stored(&scalar_sawtooth(a, k, eta, T), &bad, REL).unwrap().is_none(), "a negative W passed");
        let mut none = back.clone();
        none.W.clear();
        assert!(verify_stored(&scalar_sawtooth(a, k, eta, T), &none, REL).unwrap_err().to_string().contains("certificate.W"));
        let fv = if eta == 0.0 { scalar(a, k, eta + T) } else { Loop { delayed: vec![Delayed::within(m1(-k), eta, eta + T)], ..scalar(a, k, T) } };
        assert!(verify_stored(&fv, &back, REL).is_err(), "a sampled certificate read as a fast-varying one");
    }
}

#[test]
fn the_observer_loop_in_the_sampled_class_holds_sawtooths_from_each_constant_part() {
    let (sys, F) = pendulum();
    let n = sys.nstates();
    let ob = Observer { Phi: DMatrix::identity(n, n) * 0.9, Gamma: DMatrix::zeros(n, 1), Gd: DMatrix::zeros(n, n), C: DMatrix::from_fn(1, n, |_, j| if j == 0 { 1.0 } else { 0.0 }), K: DMatrix::zeros(n, 1), delay: 0 };
    let T = 2e-3;
    let s = Sampling { output: 5e-3, actuation: 1e-3, sampled: true, ..nominal(T) };
    let lp = riplmi::analysis::observer_loop(&sys, &F, &ob, s, vec![]).unwrap();
    let spans: Vec<(f64, f64, f64)> = lp.delayed.iter().map(|d| (d.lower, d.h, d.period)).collect();
    for (lower, h, period) in &spans {
        assert_eq!(*period, T, "{spans:?}");
        assert!((h - lower - T).abs() < 1e-15, "{spans:?}");
    }
    // the law (the term on the plant's rows) from the output delay; the filter's terms (on its
    // rows): its last sample from 0, the input it is fed from the actuation delay
    let on_plant = |d: &Delayed| d.A.rows(0, n).iter().any(|v| *v != 0.0);
    let law: Vec<f64> = lp.delayed.iter().filter(|d| on_plant(d)).map(|d| d.lower).collect();
    let mut filter: Vec<f64> = lp.delayed.iter().filter(|d| !on_plant(d)).map(|d| d.lower).collect();
    filter.sort_by(f64::total_cmp);
    assert_eq!(law, vec![5e-3], "{spans:?}");
    assert_eq!(filter, vec![0.0, 1e-3], "{spans:?}");
    // a measurement delay: each measured part from it on top
    let m = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { measurement: 5e-4, ..s }, vec![]).unwrap();
    let mut lowers: Vec<f64> = m.delayed.iter().map(|d| d.lower).collect();
    lowers.sort_by(f64::total_cmp);
    assert_eq!(lowers, vec![0.0, 5e-4, 1e-3, 1.5e-3, 5e-3, 5.5e-3], "{:?}", m.delayed.iter().map(|d| (d.lower, d.h)).collect::<Vec<_>>());
    let e = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { spread: 1e-3, ..s }, vec![]).unwrap_err().to_string();
    assert!(e.contains("spread"), "{e}");
    // with jitter the law's output is applied up to it late (its hold longer by it, an error
    // block of its own); the filter's held signals stay on the grid
    let j = 5e-5;
    let lj = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { jitter: j, ..s }, vec![]).unwrap();
    for d in &lj.delayed {
        if on_plant(d) {
            assert_eq!((d.lower, d.jitter), (5e-3, j));
            assert!((d.period - (T + j)).abs() < 1e-15 && (d.h - d.lower - T - j).abs() < 1e-15, "{:?}", (d.lower, d.h, d.period));
        } else {
            assert_eq!((d.jitter, d.period), (0.0, T));
        }
    }
    let e = riplmi::analysis::observer_loop(&sys, &F, &ob, Sampling { jitter: T, ..s }, vec![]).unwrap_err().to_string();
    assert!(e.starts_with("jitter"), "{e}");
}

/// `ẋ = A x + B u` under `uₖ = K (I + δₖ E) x(tₖ)` (a sample read `δₖ` late to first order, as
/// the rollout reads the positions: `E` the rates into the positions) applied from
/// `tₖ + η + δₖ` until the next one, `η + δₖ < T`: the exact map of `(x(tₖ), uₖ₋₁)` over one
/// period. Over `[tₖ, tₖ + a)`, `a = η + δₖ`, the last command acts, then `uₖ`:
/// `x(tₖ₊₁) = e^{AT} xₖ + (G(T) − G(T − a)) uₖ₋₁ + G(T − a) uₖ`, `G(τ) = ∫₀^τ e^{Ar} dr B`.
fn late_sample_map(A: &DMatrix<f64>, B: &DMatrix<f64>, K: &DMatrix<f64>, E: &DMatrix<f64>, eta: f64, T: f64, delta: f64) -> DMatrix<f64> {
    let (n, m) = (A.nrows(), B.ncols());
    let G = |tau: f64| {
        let mut X = DMatrix::zeros(n + m, n + m);
        X.view_mut((0, 0), (n, n)).copy_from(&(A * tau));
        X.view_mut((0, n), (n, m)).copy_from(&(B * tau));
        let e = riplmi::linalg::expm(&X);
        (e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, m)).into_owned())
    };
    let a = eta + delta;
    assert!(a < T, "the late sample's command must arrive within its period");
    let (Phi, GT) = G(T);
    let (_, Gr) = G(T - a);
    let Kd = K * (DMatrix::identity(n, n) + E * delta);
    let mut M = DMatrix::zeros(n + m, n + m);
    M.view_mut((0, 0), (n, n)).copy_from(&(&Phi + &Gr * &Kd));
    M.view_mut((0, n), (n, m)).copy_from(&(&GT - &Gr));
    M.view_mut((n, 0), (m, n)).copy_from(&Kd);
    M
}

/// The largest spectral radius per period of the lifted map over every periodic sequence of
/// late samples of length 1 to 4 with each `δₖ` in `{0, j/2, j}`: each such sequence is one the
/// class holds, so a certified loop must be stable under every one (radius `< 1`).
fn worst_late_pattern(A: &DMatrix<f64>, B: &DMatrix<f64>, K: &DMatrix<f64>, E: &DMatrix<f64>, eta: f64, T: f64, j: f64) -> f64 {
    let levels = [0.0, 0.5 * j, j];
    let maps: Vec<DMatrix<f64>> = levels.iter().map(|&d| late_sample_map(A, B, K, E, eta, T, d)).collect();
    let mut worst: f64 = 0.0;
    for len in 1..=4u32 {
        for code in 0..3usize.pow(len) {
            let mut P = DMatrix::identity(maps[0].nrows(), maps[0].nrows());
            let mut c = code;
            for _ in 0..len {
                P = &maps[c % 3] * P;
                c /= 3;
            }
            let r = P.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max);
            worst = worst.max(r.powf(1.0 / len as f64));
        }
    }
    worst
}

/// The first period past `from` (a scan at `step`) at which a late-sample sequence of
/// [`worst_late_pattern`] is unstable: an upper bound of the class's exact limit.
fn late_pattern_limit(A: &DMatrix<f64>, B: &DMatrix<f64>, K: &DMatrix<f64>, E: &DMatrix<f64>, eta: f64, j: f64, from: f64, step: f64) -> f64 {
    let mut T = from;
    while worst_late_pattern(A, B, K, E, eta, T, j) < 1.0 {
        T += step;
    }
    T
}

/// The largest period (on the grid `step`, below `upto`) at which `build(T)` has a certificate.
fn largest_period(build: impl Fn(f64) -> Loop, step: f64, upto: f64) -> (f64, LoopCertificate) {
    let (mut lo, mut hi, mut best) = (0usize, (upto / step).floor() as usize, None);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        match certify(&build(mid as f64 * step), 0.0, REL, Goal::Feasible, solver()).unwrap() {
            Some(c) => (lo, best) = (mid, Some(c)),
            None => hi = mid,
        }
    }
    (lo as f64 * step, best.expect("certified on the grid"))
}

#[test]
fn the_sampled_class_with_jitter_certifies_only_what_every_late_sample_sequence_holds() {
    // ż = z − 2 z(tₖ) applied from tₖ + η + δₖ, 0 ≤ δₖ ≤ j (the timing alone: the sample exact)
    let (a, k, eta, j) = (1.0, 2.0, 0.1, 0.05);
    let late = |T: f64| Loop { delayed: vec![Delayed::late_sawtooth(m1(-k), eta, T, j)], ..scalar(a, k, eta + T + j) };
    let (T, c) = largest_period(late, 5e-3, 1.0);
    let worst = worst_late_pattern(&m1(a), &m1(1.0), &m1(-k), &m1(0.0), eta, T, j);
    assert!(worst < 1.0, "certified T = {T} with jitter {j}: a late-sample sequence has radius {worst}");
    // the certificate is one, verified from its matrices; a negative sawtooth weight is refused
    let back: LoopCertificate = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert!(verify_stored(&late(T), &back, REL).unwrap().is_some());
    let mut bad = back.clone();
    bad.W[0][0][0] = -1.0;
    assert!(verify_stored(&late(T), &bad, REL).unwrap().is_none(), "a negative W passed");
    // every command on time (δₖ = 0, the error block 0) is one of the sequences it covers: the
    // same matrices certify the loop held on time for the whole T + j
    let on_time = Loop { delayed: vec![Delayed::sawtooth(m1(-k), eta, T + j)], ..scalar(a, k, eta + T + j) };
    assert!(verify_stored(&on_time, &back, REL).unwrap().is_some(), "the loop on time is not covered");
    // what the jitter costs, and what the fast-varying class gives for the same loop (any delay
    // in [η, η + T + j])
    let (T0, _) = largest_period(|T| scalar_sawtooth(a, k, eta, T), 5e-3, 1.0);
    let (Tf, _) = largest_period(|T| Loop { delayed: vec![Delayed::within(m1(-k), eta, eta + T + j)], ..scalar(a, k, eta + T + j) }, 5e-3, 1.0);
    let limit = late_pattern_limit(&m1(a), &m1(1.0), &m1(-k), &m1(0.0), eta, j, T, 1e-3);
    eprintln!("η {eta}, jitter {j}: sampled T {T} (worst sequence radius {worst:.4}; a sequence unstable from {limit:.3}), without jitter {T0}, fast-varying {Tf}");
    assert!(T <= T0, "jitter {j} certified a longer period ({T}) than none ({T0})");
}

#[test]
fn the_state_loop_with_jitter_in_the_sampled_class_holds_every_late_sample_sequence() {
    // the sampled-data benchmark ẋ = [0 1; 0 −0.1] x + [0; 0.1] u, u = −[3.75 11.5] x(tₖ), its
    // position read δₖ late to first order and the command applied δₖ late, as the rollout does
    let (mut sys, _) = pendulum();
    sys.A = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -0.1]);
    sys.B = DMatrix::from_row_slice(2, 1, &[0.0, 0.1]);
    let F = DMatrix::from_row_slice(1, 2, &[-3.75, -11.5]);
    let E = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let (eta, j) = (0.2, 0.1);
    let build = |T: f64| riplmi::analysis::sampled_class_gain_loop(&sys, &F, eta, T, &[0], j, vec![]).unwrap();
    let lp = build(1.0);
    assert_eq!((lp.delayed[0].lower, lp.delayed[0].jitter), (eta, j));
    assert!((lp.delayed[0].h - (eta + 1.0 + j)).abs() < 1e-12);
    let (T, c) = largest_period(build, 1e-2, 2.0);
    let worst = worst_late_pattern(&sys.A, &sys.B, &F, &E, eta, T, j);
    assert!(worst < 1.0, "certified T = {T} with jitter {j}: a late-sample sequence has radius {worst}");
    assert_eq!(c.W.len(), 1);
    let (T0, _) = largest_period(|T| riplmi::analysis::sampled_class_gain_loop(&sys, &F, eta, T, &[0], 0.0, vec![]).unwrap(), 1e-2, 2.0);
    let limit = late_pattern_limit(&sys.A, &sys.B, &F, &E, eta, j, T, 1e-3);
    let (Tf, _) = largest_period(|T| riplmi::analysis::sampled_gain_loop(&sys, &F, eta + T + j, &[0], j, vec![]).unwrap(), 1e-2, 2.0);
    eprintln!("benchmark, η {eta}, jitter {j}: sampled T {T} (worst radius {worst:.4}; a sequence unstable from {limit:.3}), without jitter {T0}, fast-varying (any delay up to η + T + j) {Tf}");
    // a jitter as long as the period is no sawtooth
    assert!(riplmi::analysis::sampled_class_gain_loop(&sys, &F, eta, 0.05, &[0], 0.05, vec![]).unwrap_err().to_string().starts_with("jitter"));
}

#[test]
fn a_sampled_ultimate_bound_with_a_decay_rate_holds_the_constant_disturbance_response() {
    // ż = −z − z(tₖ) + w held from tₖ + 0.1, T = 0.2: a constant w̄ settles at z = w̄/2, which an
    // ultimate bound must hold (α > 0: the sawtooth's term weighed by e^{−2α(η+T)})
    let lp = Loop {
        disturbances: vec![Disturbance { B: m1(1.0), bound: 1.0 }],
        delayed: vec![Delayed::sawtooth(m1(-1.0), 0.1, 0.2)],
        ..scalar(-1.0, 1.0, 0.3)
    };
    let mut best = f64::INFINITY;
    for alpha in [0.1, 0.3, 0.6] {
        if let Some(c) = certify(&lp, alpha, REL, Goal::Bound { index: 0 }, solver()).unwrap() {
            assert_eq!(c.W.len(), 1);
            // the stored certificate verifies from its matrices, its decay rate among them
            let back: LoopCertificate = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
            assert!(verify_stored(&lp, &back, REL).unwrap().is_some());
            best = best.min(c.bounds[0]);
        }
    }
    assert!(best.is_finite(), "no ultimate bound at any rate");
    assert!(best >= 0.5 * (1.0 - 1e-6), "{best} below the constant response 0.5");
}

/// `ż = a z + uₖ`, `uₖ = −k z(tₖ)` applied from `aₖ = tₖ + η + δₖ` until `aₖ₊₁` (`tₖ = kT`),
/// `z ≡ 1` before 0 (its command `−k` held from the sample at `−T`, on time): the exact solution,
/// one exponential per hold.
struct LateRun {
    a: f64,
    /// The switch instants `aₖ` (from the one at `−T + η`) and the command from each.
    switch: Vec<f64>,
    u: Vec<f64>,
    /// `z` at each switch instant.
    z0: Vec<f64>,
    /// `sₖ = tₖ + δₖ` of the sample applied from each switch.
    s: Vec<f64>,
}

impl LateRun {
    fn new(a: f64, k: f64, eta: f64, T: f64, delays: &[f64]) -> Self {
        let mut run = LateRun { a, switch: vec![-T + eta], u: vec![-k], z0: vec![1.0], s: vec![-T] };
        for (i, &d) in delays.iter().enumerate() {
            let tk = i as f64 * T;
            let zk = run.z(tk);
            let at = tk + eta + d;
            run.z0.push(run.z(at));
            run.switch.push(at);
            run.u.push(-k * zk);
            run.s.push(tk + d);
        }
        run
    }
    /// The hold containing `t` (the last switch at or before it).
    fn hold(&self, t: f64) -> usize {
        self.switch.partition_point(|&x| x <= t).saturating_sub(1)
    }
    fn z(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 1.0;
        }
        let i = self.hold(t);
        // the hold's start, or 0 for the first (the history ends there)
        let (t0, z0) = if self.switch[i] < 0.0 { (0.0, 1.0) } else { (self.switch[i], self.z0[i]) };
        let c = -self.u[i] / self.a;
        (z0 - c) * (self.a * (t - t0)).exp() + c
    }
    fn zdot(&self, t: f64) -> f64 {
        if t <= 0.0 { 0.0 } else { self.a * self.z(t) + self.u[self.hold(t)] }
    }
    /// `∫_lo^hi g`, Gauss–Legendre (8 points) on pieces that split at every switch (and the
    /// switch `+ η`, for integrands shifted by `η`) and 0, at most 0.01 long: exact to round-off
    /// for these exponentials.
    fn integral(&self, g: impl Fn(f64) -> f64, lo: f64, hi: f64, eta: f64) -> f64 {
        const X: [f64; 4] = [0.1834346424956498, 0.525532409916329, 0.7966664774136267, 0.9602898564975363];
        const W: [f64; 4] = [0.362683783378362, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763];
        let mut cuts: Vec<f64> = self.switch.iter().flat_map(|&x| [x, x + eta]).chain([0.0, eta]).filter(|&x| x > lo && x < hi).collect();
        cuts.push(lo);
        cuts.push(hi);
        cuts.sort_by(f64::total_cmp);
        let mut sum = 0.0;
        for w in cuts.windows(2) {
            let m = ((w[1] - w[0]) / 0.01).ceil().max(1.0) as usize;
            let h = (w[1] - w[0]) / m as f64;
            for p in 0..m {
                let (c, r) = (w[0] + (p as f64 + 0.5) * h, 0.5 * h);
                for (x, wt) in X.iter().zip(W) {
                    sum += wt * r * (g(c - r * x) + g(c + r * x));
                }
            }
        }
        sum
    }
}

#[test]
fn the_late_sawtooth_functional_never_grows_along_exact_late_sample_runs() {
    // the certificate's functional (docs/loop-analysis.md: the constant segment [t − η, t], the
    // delay's segment [t − h̄, t − η], Liu and Fridman's term read from sₖ, with h̄ = η + T + j),
    // evaluated on exact runs of the loop with the commands late, must never grow: that is what
    // the LMI claims with its error block and its three-part bound
    let (a, k, eta, j) = (1.0, 2.0, 0.1, 0.05);
    let late = |T: f64| Loop { delayed: vec![Delayed::late_sawtooth(m1(-k), eta, T, j)], ..scalar(a, k, eta + T + j) };
    let (T, lc) = largest_period(late, 5e-3, 1.0);
    let c = lc.certificate(1).unwrap();
    assert_eq!((c.terms.len(), c.anchors.len(), c.W.len()), (1, 1, 1));
    let v = |M: &DMatrix<f64>| M[(0, 0)];
    let (P, (Sa, Ra), (Sj, Rj, _), W) = (v(&c.P), (v(&c.anchors[0].0), v(&c.anchors[0].1)), (v(&c.terms[0].0), v(&c.terms[0].1), 0.0), v(&c.W[0]));
    let (hb, hold) = (eta + T + j, T + j);
    let w = hb - eta;
    let V = |run: &LateRun, t: f64| {
        let i = run.hold(t);
        let sk = run.s[i];
        let zk = run.z(sk);
        let z2 = |s: f64| run.z(s).powi(2);
        let d2 = |s: f64| run.zdot(s).powi(2);
        let int = |g: &dyn Fn(f64) -> f64, lo: f64, hi: f64| run.integral(g, lo, hi, eta);
        P * run.z(t).powi(2)
            + Sa * int(&z2, t - eta, t) + eta * Ra * int(&|s| (s - t + eta) * d2(s), t - eta, t)
            + Sj * int(&z2, t - hb, t - eta)
            + w * Rj * (int(&|s| (s - t + hb) * d2(s), t - hb, t - eta) + w * int(&d2, t - eta, t))
            + hold * hold * W * int(&d2, t - eta, t)
            + hold * hold * W * int(&|s| d2(s - eta), sk + eta, t)
            - std::f64::consts::PI.powi(2) / 4.0 * W * int(&|s| (run.z(s - eta) - zk).powi(2), sk + eta, t)
    };
    // late-sample sequences: always late, never, alternating, and seeded draws in [0, j]
    let mut seed = 0x2545f4914f6cdd1du64;
    let mut draw = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let periods = 10;
    let mut sequences: Vec<Vec<f64>> = vec![vec![j; periods], vec![0.0; periods], (0..periods).map(|i| if i % 2 == 0 { 0.0 } else { j }).collect()];
    for _ in 0..6 {
        sequences.push((0..periods).map(|_| j * draw()).collect());
    }
    for delays in &sequences {
        let run = LateRun::new(a, k, eta, T, delays);
        let end = (periods - 1) as f64 * T;
        let mut last = V(&run, 0.0);
        let mut t = 0.0;
        while t < end {
            t += 1e-3;
            let now = V(&run, t);
            // (the quadrature is exact to round-off: the tolerance is of that order)
            assert!(now <= last * (1.0 + 1e-9), "V grew from {last} to {now} at t = {t} on the late samples {delays:?}");
            last = now;
        }
        assert!(last < V(&run, 0.0), "V did not decrease at all");
    }
}
