//! Delay-class certificates of given delay systems (`riplmi::analysis::classes`): every certified
//! figure below the exact one, on the literature's benchmarks; the hierarchy monotone in the
//! Bessel–Legendre order; the figures the literature reports for its functionals reproduced; the
//! window of a system stable only on a delay window found; tampered certificates refused; the
//! convexity in `h` and the remainder bound of the sampled classes checked where they claim.
#![allow(non_snake_case)]

use nalgebra::DMatrix;
use riplmi::analysis::classes::{constant, legendre, multi, rate, sampled, wirtinger, DelayClass, DelaySystem, DelayTerm, MultiDelaySystem, DEFAULT_CLASS_MARGIN};
use riplmi::analysis::{max_delay, DEFAULT_ANALYSIS_MARGIN};
use riplmi::lmi::SolverSettings;

const REL: f64 = DEFAULT_CLASS_MARGIN;
/// The searches' relative resolution.
const RES: f64 = 1e-4;

fn sys(A: &[f64], Ad: &[f64], n: usize) -> DelaySystem {
    DelaySystem::new(DMatrix::from_row_slice(n, n, A), DMatrix::from_row_slice(n, n, Ad)).unwrap()
}

/// `A = diag(−2, −0.9)`, `A_d = [−1 0; −1 −1]`: stable for constant `h < 6.1726` (the
/// literature's figure, e.g. Gu, Kharitonov and Chen 2003).
fn two_state() -> DelaySystem {
    sys(&[-2.0, 0.0, 0.0, -0.9], &[-1.0, 0.0, -1.0, -1.0], 2)
}

/// Unstable at `h = 0`, stable for constant `h ∈ (0.10017, 1.71785)` (Gu, Kharitonov and Chen).
fn window() -> DelaySystem {
    sys(&[0.0, 1.0, -2.0, 0.1], &[0.0, 0.0, 1.0, 0.0], 2)
}

fn scalar() -> DelaySystem {
    sys(&[0.0], &[-1.0], 1)
}

/// `ẋ = [0 1; 0 −0.1] x + [0; 0.1] u`, `u = −[3.75 11.5] x(t_k)`: `A_d = B K`.
fn sampled_2x2() -> DelaySystem {
    sys(&[0.0, 1.0, 0.0, -0.1], &[0.0, 0.0, -0.375, -1.15], 2)
}

fn window_of(s: &DelaySystem, N: usize, upper: f64) -> ((f64, f64), constant::ConstantCertificate) {
    let (exact, c) = constant::max_window(s, N, upper, RES, REL, SolverSettings::default()).unwrap();
    (exact.expect("a stable window"), c.expect("a certificate"))
}

#[test]
fn exact_windows_are_the_literatures() {
    // the spectrum's edges against the figures published for these systems (to their digits)
    let (lo, hi) = constant::exact_constant_window(&two_state(), 10.0).unwrap().unwrap();
    assert_eq!(lo, 0.0);
    assert!((hi - 6.1726).abs() < 1e-4, "{hi}");
    let (lo, hi) = constant::exact_constant_window(&window(), 3.0).unwrap().unwrap();
    assert!((lo - 0.10017).abs() < 1e-5 && (hi - 1.71785).abs() < 1e-5, "{lo} {hi}");
    let (_, hi) = constant::exact_constant_window(&scalar(), 3.0).unwrap().unwrap();
    assert!((hi - std::f64::consts::FRAC_PI_2).abs() < 1e-7, "{hi}");
    // the period: ρ(Φ(T)) = 1 there, below 1 just before, above just after
    let T = sampled::exact_period(&sampled_2x2(), 3.0).unwrap().unwrap();
    assert!((T - 1.7294).abs() < 1e-4, "{T}");
    assert!(sampled::radius(&sampled_2x2(), T * (1.0 - 1e-6)).unwrap() < 1.0);
    assert!(sampled::radius(&sampled_2x2(), T * (1.0 + 1e-6)).unwrap() > 1.0);
}

#[test]
fn constant_class_below_exact_and_monotone_in_the_order() {
    for (s, upper) in [(two_state(), 10.0), (window(), 3.0), (scalar(), 3.0)] {
        let mut prev: Option<(f64, f64)> = None;
        for N in 0..=3 {
            let (exact, c) = constant::max_window(&s, N, upper, RES, REL, SolverSettings::default()).unwrap();
            let (lo, hi) = exact.unwrap();
            let Some(c) = c else {
                assert!(prev.is_none(), "order {N} lost a window order {} had", N - 1);
                continue;
            };
            // never beyond the truth
            assert!(c.lower >= lo && c.upper < hi, "N = {N}: [{}, {}] outside ({lo}, {hi})", c.lower, c.upper);
            assert!(constant::verify(&s, &c).unwrap().is_some());
            // a higher order certifies at least the window of the lower one, to the resolution
            if let Some((a, b)) = prev {
                assert!(c.upper >= b - RES * hi && c.lower <= a + RES * hi, "N = {N}: [{}, {}] inside [{a}, {b}]", c.lower, c.upper);
            }
            prev = Some((c.lower, c.upper));
        }
    }
}

#[test]
fn constant_class_reproduces_the_published_figures() {
    // Seuret and Gouaisbaut (2013, 2015) on the two-state system: Jensen 4.47, Wirtinger
    // (the order 1) 6.059; order 3 6.172 (the resolution of the search is 6e-4 here)
    let s = two_state();
    for (N, published, digits) in [(0, 4.47, 5e-3), (1, 6.059, 1e-3), (3, 6.172, 1e-3)] {
        let (_, c) = window_of(&s, N, 10.0);
        assert!((c.upper - published).abs() < digits + RES * 6.2, "N = {N}: {} against {published}", c.upper);
    }
    // the goal: constant delay >= 0.99 of exact at order 2
    let ((_, hi), c) = window_of(&s, 2, 10.0);
    assert!(c.upper >= 0.99 * hi);
}

#[test]
fn a_delay_window_is_found_at_both_ends() {
    let s = window();
    // Jensen's functional certifies no delay of this system; order 2 the window within 2%
    assert!(constant::max_window(&s, 0, 3.0, RES, REL, SolverSettings::default()).unwrap().1.is_none());
    let ((lo, hi), c) = window_of(&s, 2, 3.0);
    assert!(c.lower > lo && c.lower <= 1.02 * lo, "{} vs {lo}", c.lower);
    assert!(c.upper < hi && c.upper >= 0.98 * hi, "{} vs {hi}", c.upper);
    // and h = 0 (unstable) is not covered
    assert!(c.lower > 0.0);
}

#[test]
fn a_cell_holds_inside_its_window() {
    // the convexity in h: the matrices of a cell [a, b] prove every h between (checked at
    // points inside, as windows of one delay, by the verification alone)
    let s = two_state();
    let (_, c) = window_of(&s, 2, 10.0);
    for cell in &c.cells {
        for f in [0.25, 0.5, 0.9] {
            let h = cell.lower + f * (cell.upper - cell.lower);
            let one = constant::ConstantCell { lower: h.max(1e-9), upper: cell.upper, ..cell.clone() };
            assert!(constant::verify_cell(&s, 2, &one, REL, "cell").unwrap().is_some(), "h = {h} in [{}, {}]", cell.lower, cell.upper);
        }
    }
}

#[test]
fn tampered_constant_certificates_are_refused() {
    let s = two_state();
    let (_, c) = window_of(&s, 1, 10.0);
    assert!(constant::verify(&s, &c).unwrap().is_some());
    // a wider window than its cells prove
    let mut wide = c.clone();
    wide.upper = 6.5;
    wide.cells.last_mut().unwrap().upper = 6.5;
    assert!(constant::verify(&s, &wide).unwrap().is_none());
    // a gap between cells
    if c.cells.len() > 1 {
        let mut gap = c.clone();
        gap.cells.remove(0);
        assert!(constant::verify(&s, &gap).unwrap().is_none());
    }
    // a matrix changed
    let mut bad = c.clone();
    bad.cells[0].R[0][0] *= -1.0;
    assert!(constant::verify(&s, &bad).unwrap().is_none());
    let mut bad = c.clone();
    bad.cells[0].P[0][1] += 10.0;
    bad.cells[0].P[1][0] += 10.0;
    assert!(constant::verify(&s, &bad).unwrap().is_none());
    // the certificate of another system
    let other = sys(&[-2.0, 0.0, 0.0, -0.9], &[-1.0, 0.0, -1.0, -1.5], 2);
    assert!(constant::verify(&other, &wide).unwrap().is_none());
    // shapes that do not fit: an error naming the field
    let mut short = c.clone();
    short.cells[0].S.pop();
    let e = constant::verify(&s, &short).unwrap_err().to_string();
    assert!(e.contains("certificate.cells[0].S"), "{e}");
}

#[test]
fn sampled_classes_below_exact_and_the_goal() {
    let s = sampled_2x2();
    let (exact, per) = sampled::max_period(&s, false, 0.0, 3.0, RES, 64, REL, SolverSettings::default()).unwrap();
    let (exact, per) = (exact.unwrap(), per.unwrap());
    assert!(per.upper < exact && per.upper >= 0.97 * exact, "{} vs {exact}", per.upper);
    assert!(sampled::verify(&s, &per).unwrap().is_some());
    let (_, ap) = sampled::max_period(&s, true, 0.0, 3.0, RES, 64, REL, SolverSettings::default()).unwrap();
    let ap = ap.unwrap();
    // any sequence of periods includes the constant ones: never above the periodic limit
    assert!(ap.upper < exact && ap.upper <= per.upper + RES * exact, "{} vs {}", ap.upper, per.upper);
    assert!(sampled::verify(&s, &ap).unwrap().is_some());
    // a system unstable under fast sampling (A + A_d not Hurwitz) has no certificate
    let bad = sys(&[0.0, 1.0, 0.0, -0.1], &[0.0, 0.0, 0.375, 1.15], 2);
    let (e, c) = sampled::max_period(&bad, false, 0.0, 3.0, RES, 64, REL, SolverSettings::default()).unwrap();
    assert_eq!(e, Some(0.0));
    assert!(c.is_none());
}

#[test]
fn the_aperiodic_certificate_decreases_along_random_sequences() {
    // independent of the remainder bound: x_{k+1} = Φ(T_k) x_k for periods drawn from the
    // certified range, V = xᵀPx must fall at every step by at least the stated ρ T_k V
    let s = sampled_2x2();
    let (_, ap) = sampled::max_period(&s, true, 0.0, 3.0, RES, 32, REL, SolverSettings::default()).unwrap();
    let ap = ap.unwrap();
    let n = 2;
    let P = DMatrix::from_fn(n, n, |i, j| ap.cells[0].P[i][j]);
    let mut seed: u64 = 12345;
    let mut uniform = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..200 {
        let T = ap.lower + uniform() * (ap.upper - ap.lower);
        let x = DMatrix::from_column_slice(n, 1, &[uniform() - 0.5, uniform() - 0.5]);
        let Phi = sampled::transition(&s, T);
        let v0 = (x.transpose() * &P * &x)[(0, 0)];
        let x1 = &Phi * &x;
        let v1 = (x1.transpose() * &P * &x1)[(0, 0)];
        assert!(v1 - v0 <= -REL * T * v0 * (1.0 - 1e-9), "T = {T}: {v0} -> {v1}");
    }
}

#[test]
fn tampered_sampled_certificates_are_refused() {
    let s = sampled_2x2();
    let (_, ap) = sampled::max_period(&s, true, 0.0, 3.0, RES, 16, REL, SolverSettings::default()).unwrap();
    let ap = ap.unwrap();
    let mut bad = ap.clone();
    bad.upper = 1.9;
    bad.cells.last_mut().unwrap().upper = 1.9;
    assert!(sampled::verify(&s, &bad).unwrap().is_none());
    // the aperiodic class needs one P for all cells
    let mut two = ap.clone();
    two.cells[3].P[0][0] *= 1.5;
    assert!(sampled::verify(&s, &two).unwrap().is_none());
    let mut neg = ap.clone();
    neg.cells[0].lambda = -1.0;
    assert!(sampled::verify(&s, &neg).unwrap().is_none());
}

#[test]
fn bad_input_names_the_field() {
    let e = DelaySystem::new(DMatrix::zeros(2, 3), DMatrix::zeros(2, 2)).unwrap_err().to_string();
    assert!(e.starts_with("A:"), "{e}");
    let e = DelaySystem::new(DMatrix::zeros(2, 2), DMatrix::zeros(3, 3)).unwrap_err().to_string();
    assert!(e.starts_with("Ad:"), "{e}");
    let e = DelaySystem::new(DMatrix::from_element(1, 1, f64::NAN), DMatrix::zeros(1, 1)).unwrap_err().to_string();
    assert!(e.starts_with("A:"), "{e}");
    assert!(DelayClass::parse("often", 0).unwrap_err().to_string().starts_with("delay_class:"));
    assert!(DelayClass::parse("sampled", 2).unwrap_err().to_string().starts_with("order:"));
    assert!(DelayClass::parse("sampled", 1).unwrap_err().to_string().starts_with("order:"));
    assert_eq!(DelayClass::parse("rate-bounded", 1).unwrap(), DelayClass::RateBounded);
    assert_eq!(DelayClass::parse("rate-bounded", 2).unwrap(), DelayClass::RateBounded);
    let e = DelayClass::parse("rate-bounded", 4).unwrap_err().to_string();
    assert!(e.starts_with("order:") && e.contains("rate-bounded"), "{e}");
    assert!(DelayClass::parse("fast-varying", 4).unwrap_err().to_string().starts_with("order:"));
    assert!(DelayClass::parse("constant", 99).unwrap_err().to_string().starts_with("order:"));
    let e = constant::max_window(&scalar(), 1, f64::INFINITY, RES, REL, SolverSettings::default()).unwrap_err().to_string();
    assert!(e.starts_with("upper:"), "{e}");
    let e = sampled::max_period(&scalar(), false, 1.0, 0.5, RES, 8, REL, SolverSettings::default()).unwrap_err().to_string();
    assert!(e.starts_with("upper:"), "{e}");
}

#[test]
fn rate_bounded_class_between_the_constant_and_the_fast_varying() {
    // a slower delay is a smaller class: the bound can only grow as μ falls, from the
    // fast-varying one (any rate) towards Jensen's constant-delay one (μ = 0, the same inequality)
    let s = two_state();
    let fast = riplmi::analysis::max_delay(|h| riplmi::analysis::classes::fast_varying_loop(&s, 0.0, h), 10.0, 1e-3, riplmi::analysis::DEFAULT_ANALYSIS_MARGIN, SolverSettings::default())
        .unwrap().unwrap().0;
    let (_, jensen) = window_of(&s, 0, 10.0);
    let mut prev = f64::INFINITY;
    for mu in [0.0, 0.1, 0.5, 0.9] {
        let (exact, c) = rate::max_delay(&s, mu, 10.0, RES, REL, SolverSettings::default()).unwrap();
        let c = c.unwrap();
        assert!(c.upper < exact.unwrap().1);
        assert!(rate::verify(&s, &c).unwrap().is_some());
        assert!(c.upper <= prev + RES * 6.2, "mu = {mu}: {} above {prev}", c.upper);
        assert!(c.upper >= fast - 1e-3 && c.upper <= jensen.upper + RES * 6.2, "mu = {mu}: {} outside [{fast}, {}]", c.upper, jensen.upper);
        prev = c.upper;
    }
    // μ = 0 is Jensen's constant-delay figure, to the resolutions
    let (_, c0) = rate::max_delay(&s, 0.0, 10.0, RES, REL, SolverSettings::default()).unwrap();
    assert!((c0.unwrap().upper - jensen.upper).abs() < 2.0 * RES * 6.2);
    // tampered: a larger bound, a faster rate, a broken coupling
    let (_, c) = rate::max_delay(&s, 0.5, 10.0, RES, REL, SolverSettings::default()).unwrap();
    let c = c.unwrap();
    assert!(rate::verify(&s, &rate::RateCertificate { upper: c.upper * 1.2, ..c.clone() }).unwrap().is_none());
    assert!(rate::verify(&s, &rate::RateCertificate { rate: 0.95, ..c.clone() }).unwrap().is_none());
    let mut bad = c.clone();
    bad.S12[0][0] += 10.0 * bad.R[0][0];
    assert!(rate::verify(&s, &bad).unwrap().is_none());
    assert!(rate::certify(&s, 1.0, 1.0, REL, SolverSettings::default()).unwrap_err().to_string().starts_with("rate:"));
}

#[test]
fn rate_bounded_order_one_at_least_order_zero_and_the_fast_varying_below_the_truth() {
    // the Wirtinger-based functional of the rate-bounded class, on every benchmark of one delayed
    // term stable without delay and every rate: never past the constant-delay limit (constant
    // delays are members), at least the order-0 bound (an order-0 certificate is one of order 1)
    // and the fast-varying order-1 bound (Q = 0), each to one step of the searches (RES of the
    // exact top); a slower delay (smaller μ) never certifies less
    for (s, upper) in [(two_state(), 10.0), (scalar(), 3.0), (sampled_2x2(), 3.0)] {
        let (_, fast) = wirtinger::max_delay(&s, upper, RES, REL, SolverSettings::default()).unwrap();
        let fast = fast.unwrap().upper;
        let mut prev = f64::INFINITY;
        for mu in [0.0, 0.1, 0.5, 0.9] {
            let (exact, c0) = rate::max_delay(&s, mu, upper, RES, REL, SolverSettings::default()).unwrap();
            let (_, c1) = rate::max_delay_wirtinger(&s, mu, upper, RES, REL, SolverSettings::default()).unwrap();
            let hi = exact.unwrap().1;
            let (c0, c1) = (c0.unwrap(), c1.unwrap());
            assert!(c1.upper < hi, "mu = {mu}: {} past the exact {hi}", c1.upper);
            assert!(c1.upper >= c0.upper - RES * hi, "mu = {mu}: order 1 {} below order 0 {}", c1.upper, c0.upper);
            assert!(c1.upper >= fast - RES * hi, "mu = {mu}: order 1 {} below the fast-varying {fast}", c1.upper);
            assert!(c1.upper <= prev + RES * hi, "mu = {mu}: {} above the slower rate's {prev}", c1.upper);
            assert_eq!(c1.order, 1);
            let rho = rate::verify_wirtinger(&s, &c1).unwrap().expect("verified");
            assert!(rho >= REL && (rho - c1.margin_found).abs() <= 1e-12 * rho.max(1.0));
            println!("rate {mu}: order 0 {} order 1 {} fast-varying order 1 {fast} exact {hi}", c0.upper, c1.upper);
            prev = c1.upper;
        }
    }
}

#[test]
fn the_rate_bounded_order_one_search_is_monotone_below_its_bound() {
    // the bisection takes feasibility as monotone in h̄, which the order-1 LMI (ζ and h̄² depend on
    // h̄) does not guarantee: on the benchmark, every bound below the one found is certified too
    let s = two_state();
    let (_, c) = rate::max_delay_wirtinger(&s, 0.5, 10.0, RES, REL, SolverSettings::default()).unwrap();
    let top = c.unwrap().upper;
    for f in [0.1, 0.4, 0.7, 0.95, 0.999] {
        assert!(rate::certify_wirtinger(&s, f * top, 0.5, REL, SolverSettings::default()).unwrap().is_some(), "{} of {top}", f * top);
    }
}

#[test]
fn tampered_rate_bounded_order_one_certificates_are_refused() {
    let s = two_state();
    let (_, c) = rate::max_delay_wirtinger(&s, 0.5, 10.0, RES, REL, SolverSettings::default()).unwrap();
    let c = c.unwrap();
    assert!(rate::verify_wirtinger(&s, &c).unwrap().is_some());
    // a larger bound, a faster rate, the matrices of another system
    assert!(rate::verify_wirtinger(&s, &rate::RateWirtingerCertificate { upper: c.upper * 1.2, ..c.clone() }).unwrap().is_none());
    assert!(rate::verify_wirtinger(&s, &rate::RateWirtingerCertificate { rate: 0.95, ..c.clone() }).unwrap().is_none());
    let other = sys(&[-2.0, 0.0, 0.0, -0.9], &[-1.0, 0.0, -1.0, -1.5], 2);
    assert!(rate::verify_wirtinger(&other, &c).unwrap().is_none());
    // a broken coupling, a Q that is not positive semidefinite, a changed P
    let mut bad = c.clone();
    bad.X[0][0] += 100.0;
    assert!(rate::verify_wirtinger(&s, &bad).unwrap().is_none());
    let mut bad = c.clone();
    bad.Q[3][3] = -1.0;
    assert!(rate::verify_wirtinger(&s, &bad).unwrap().is_none());
    // (a coupling of x and ∫x of the size of P's own entries)
    let mut bad = c.clone();
    let d = bad.P[0][0];
    bad.P[0][2] += d;
    bad.P[2][0] += d;
    assert!(rate::verify_wirtinger(&s, &bad).unwrap().is_none());
    // a stated margin above the one found
    assert!(rate::verify_wirtinger(&s, &rate::RateWirtingerCertificate { relative_margin: c.margin_found * 2.0, ..c.clone() }).unwrap().is_none());
    // bad fields: errors naming them
    let e = rate::verify_wirtinger(&s, &rate::RateWirtingerCertificate { order: 2, ..c.clone() }).unwrap_err().to_string();
    assert!(e.starts_with("certificate.order:"), "{e}");
    let mut short = c.clone();
    short.Q.pop();
    let e = rate::verify_wirtinger(&s, &short).unwrap_err().to_string();
    assert!(e.starts_with("certificate.Q:"), "{e}");
    let e = rate::certify_wirtinger(&s, 1.0, 1.0, REL, SolverSettings::default()).unwrap_err().to_string();
    assert!(e.starts_with("rate:"), "{e}");
    let e = rate::certify_wirtinger(&s, -1.0, 0.5, REL, SolverSettings::default()).unwrap_err().to_string();
    assert!(e.starts_with("upper:"), "{e}");
}

#[test]
fn fast_varying_at_order_one_certifies_more_than_jensen_and_less_than_the_truth() {
    // the Wirtinger functional of the fast-varying class: at least the Jensen loop analysis's
    // bound (the order-0 figure), never past a constant-delay limit, tampering refused
    for (s, upper) in [(two_state(), 10.0), (scalar(), 3.0), (sampled_2x2(), 3.0)] {
        let jensen = riplmi::analysis::max_delay(|h| riplmi::analysis::classes::fast_varying_loop(&s, 0.0, h), upper, 1e-3, riplmi::analysis::DEFAULT_ANALYSIS_MARGIN, SolverSettings::default())
            .unwrap().unwrap().0;
        let (exact, c) = wirtinger::max_delay(&s, upper, RES, REL, SolverSettings::default()).unwrap();
        let c = c.unwrap();
        let hi = exact.unwrap().1;
        assert!(c.upper < hi, "{} vs {hi}", c.upper);
        assert!(c.upper >= jensen - 1e-3, "{} below Jensen's {jensen}", c.upper);
        assert!(wirtinger::verify(&s, &c).unwrap().is_some());
        let wide = wirtinger::WirtingerCertificate { upper: hi * 1.01, ..c.clone() };
        assert!(wirtinger::verify(&s, &wide).unwrap().is_none());
        let mut bad = c.clone();
        bad.X[0][0] += 100.0;
        assert!(wirtinger::verify(&s, &bad).unwrap().is_none());
        println!("jensen {jensen} wirtinger {} exact {hi}", c.upper);
    }
}

/// `ż = −z(t − h) − z(t − 2h)` (two delays in the ratio 1 : 2; Hale and Huang's
/// `ẋ = a x + b x(t − r₁) + c x(t − r₂)` at `a = 0`, `b = c = −1`): at `s = jω`,
/// `cos θ + cos 2θ = 0` and `ω = sin θ + sin 2θ` with `θ = ωh` give the first crossing
/// `θ = π/3`, `ω = √3`: stable for `h < π/(3√3)`.
fn two_delay() -> MultiDelaySystem {
    let one = |v: f64| DMatrix::from_element(1, 1, v);
    MultiDelaySystem::new(one(0.0), vec![DelayTerm::scaled(one(-1.0), 1.0), DelayTerm::scaled(one(-1.0), 2.0)]).unwrap()
}

fn multi_window(s: &MultiDelaySystem, N: usize, upper: f64) -> ((f64, f64), multi::MultiConstantCertificate) {
    let (exact, c) = multi::max_window(s, N, upper, RES, REL, SolverSettings::default()).unwrap();
    (exact.expect("a stable window"), c.expect("a certificate"))
}

#[test]
fn several_delays_below_the_closed_form_margin() {
    let s = two_delay();
    let truth = std::f64::consts::PI / (3.0 * 3f64.sqrt());
    let (lo, hi) = multi::exact_window(&s, 2.0).unwrap().unwrap();
    assert_eq!(lo, 0.0);
    // the bisection's 1e-9 · upper and the spectrum's Newton-refined roots
    assert!((hi - truth).abs() < 1e-7, "{hi} vs {truth}");
    let mut prev = 0.0;
    for N in 0..=3 {
        let ((_, e), c) = multi_window(&s, N, 2.0);
        assert_eq!(c.lower, 0.0);
        assert!(c.upper < e, "N = {N}: {} above the exact {e}", c.upper);
        // monotone in the order, to the search's resolution
        assert!(c.upper >= prev - RES * e, "N = {N}: {} below {prev}", c.upper);
        assert!(multi::verify(&s, &c).unwrap().is_some());
        println!("two-delay constant N = {N}: {} of {e}", c.upper);
        prev = c.upper;
    }
    // the fast-varying class (Jensen, both delays varying in [0, r_i h]): below the constant one
    let fast = max_delay(|h| multi::fast_varying_loop(&s, 0.0, h), 2.0, 1e-3, DEFAULT_ANALYSIS_MARGIN, SolverSettings::default()).unwrap().unwrap().0;
    assert!(fast > 0.0 && fast < hi, "{fast}");
    println!("two-delay fast-varying: {fast}");
}

#[test]
fn one_delayed_term_is_the_single_delay_lmi() {
    // the segments' functional with one segment is the constant class's: the same window
    let single = two_state();
    let m = MultiDelaySystem::new(single.A.clone(), vec![DelayTerm::scaled(single.Ad.clone(), 1.0)]).unwrap();
    let (_, c1) = window_of(&single, 1, 10.0);
    let (_, cm) = multi_window(&m, 1, 10.0);
    assert!((c1.upper - cm.upper).abs() <= 2.0 * RES * 6.2, "{} vs {}", c1.upper, cm.upper);
    // two halves of A_d at the same ratio merge into one segment; at ratio 2 the scale halves
    let half = &single.Ad * 0.5;
    let merged = MultiDelaySystem::new(single.A.clone(), vec![DelayTerm::scaled(half.clone(), 1.0), DelayTerm::scaled(half, 1.0)]).unwrap();
    assert!(multi::verify(&merged, &cm).unwrap().is_some());
    let doubled = MultiDelaySystem::new(single.A.clone(), vec![DelayTerm::scaled(single.Ad.clone(), 2.0)]).unwrap();
    let (e2, _) = multi::max_window(&doubled, 0, 10.0, RES, REL, SolverSettings::default()).unwrap();
    let (_, e1) = constant::exact_constant_window(&single, 10.0).unwrap().unwrap();
    assert!((e2.unwrap().1 - e1 / 2.0).abs() < 1e-7, "{:?} vs {e1}", e2);
}

#[test]
fn tampered_multi_delay_certificates_are_refused() {
    let s = two_delay();
    let (_, c) = multi_window(&s, 1, 2.0);
    assert!(multi::verify(&s, &c).unwrap().is_some());
    let mut wide = c.clone();
    wide.upper = 0.61;
    wide.cells.last_mut().unwrap().upper = 0.61;
    assert!(multi::verify(&s, &wide).unwrap().is_none());
    let mut bad = c.clone();
    bad.cells[0].R[1][0][0] *= -1.0;
    assert!(multi::verify(&s, &bad).unwrap().is_none());
    let mut bad = c.clone();
    bad.cells[0].P[0][1] += 10.0;
    bad.cells[0].P[1][0] += 10.0;
    assert!(multi::verify(&s, &bad).unwrap().is_none());
    // the certificate of other ratios (1 : 3): its segments are not the system's
    let one = |v: f64| DMatrix::from_element(1, 1, v);
    let other = MultiDelaySystem::new(one(0.0), vec![DelayTerm::scaled(one(-1.0), 1.0), DelayTerm::scaled(one(-1.0), 3.0)]).unwrap();
    assert!(multi::verify(&other, &c).unwrap().is_none());
    // a segment missing: an error naming the field
    let mut short = c.clone();
    short.cells[0].S.pop();
    let e = multi::verify(&s, &short).unwrap_err().to_string();
    assert!(e.starts_with("certificate.cells[0].S"), "{e}");
    // the fast-varying certificate: the loop's, rebuilt and checked; a wider bound refused
    let (h, lc) = max_delay(|h| multi::fast_varying_loop(&s, 0.0, h), 2.0, 1e-3, DEFAULT_ANALYSIS_MARGIN, SolverSettings::default()).unwrap().unwrap();
    assert!(riplmi::analysis::verify_stored(&multi::fast_varying_loop(&s, 0.0, h), &lc, lc.relative_margin).unwrap().is_some());
    assert!(riplmi::analysis::verify_stored(&multi::fast_varying_loop(&s, 0.0, 1.5 * h), &lc, lc.relative_margin).unwrap().is_none());
}

#[test]
fn bad_multi_delay_input_names_the_field() {
    let one = |v: f64| DMatrix::from_element(1, 1, v);
    let err = |A: DMatrix<f64>, t: Vec<DelayTerm>| MultiDelaySystem::new(A, t).unwrap_err().to_string();
    assert!(err(one(0.0), vec![]).starts_with("delayed:"));
    let e = err(DMatrix::zeros(2, 2), vec![DelayTerm::scaled(one(-1.0), 1.0)]);
    assert!(e.starts_with("delayed[0].Ad:"), "{e}");
    let e = err(one(0.0), vec![DelayTerm::scaled(one(-1.0), 1.0), DelayTerm::scaled(one(-1.0), -2.0)]);
    assert!(e.starts_with("delayed[1].ratio:"), "{e}");
    let e = err(one(0.0), vec![DelayTerm::scaled(one(-1.0), 1.0), DelayTerm::fixed(one(-1.0), -0.5)]);
    assert!(e.starts_with("delayed[1].delay:"), "{e}");
    let e = err(one(0.0), vec![DelayTerm { Ad: one(-1.0), ratio: 1.0, fixed: 0.5 }]);
    assert!(e.starts_with("delayed[0].delay:"), "{e}");
    let e = err(one(0.0), vec![DelayTerm::fixed(one(-1.0), 0.5)]);
    assert!(e.starts_with("delayed:"), "{e}");
    // the constant class takes ratios only
    let mixed = MultiDelaySystem::new(one(0.0), vec![DelayTerm::scaled(one(-1.0), 1.0), DelayTerm::fixed(one(-0.5), 0.2)]).unwrap();
    let e = multi::max_window(&mixed, 1, 2.0, RES, REL, SolverSettings::default()).unwrap_err().to_string();
    assert!(e.starts_with("delayed[1].delay:"), "{e}");
}

#[test]
fn the_fast_varying_class_at_orders_two_and_three_is_monotone_below_the_truth_and_verified() {
    // the Bessel–Legendre functional of the fast-varying class (orders 2 and 3, the polynomial
    // condition on α = h/h̄ by a sum of squares): on every benchmark of one delayed term stable
    // without delay, never past the constant-delay limit (constant delays are members), at least
    // the order below it (a certificate of order N is one of order N + 1) to one step of the
    // searches; Φ(α) negative on a fine grid of α from the matrices alone (no sum of squares);
    // a tampered certificate refused
    // (order 3 on the scalar system only: on the others its solve takes seconds, 20 times order 2's)
    for (s, upper, orders) in [(two_state(), 10.0, vec![2]), (scalar(), 3.0, vec![2, 3]), (sampled_2x2(), 3.0, vec![2])] {
        let t = std::time::Instant::now();
        let (exact, c1) = wirtinger::max_delay(&s, upper, RES, REL, SolverSettings::default()).unwrap();
        let hi = exact.unwrap().1;
        let mut prev = c1.unwrap().upper;
        let mut line = format!("order 1 {prev:.4}");
        for N in orders {
            let (_, c) = legendre::max_delay(&s, N, upper, RES, REL, SolverSettings::default()).unwrap();
            let c = c.expect("certified");
            assert_eq!(c.order, N);
            assert!(c.upper < hi, "order {N}: {} past the exact {hi}", c.upper);
            if s.n() == 1 {
                // ż = −z(t − h(t)): the class's exact limit is 3/2 (Myshkis and Yorke), below π/2
                assert!(c.upper < 1.5, "order {N}: {} past the fast-varying limit 3/2", c.upper);
            }
            assert!(c.upper >= prev - RES * hi, "order {N}: {} below the order below's {prev}", c.upper);
            let found = legendre::verify(&s, &c).unwrap().expect("verified");
            assert!(found >= REL && (found - c.margin_found).abs() <= 1e-12 * found.max(1.0));
            for i in 0..=400 {
                let a = i as f64 / 400.0;
                let top = legendre::phi_max_eig(&s, &c, a).unwrap();
                assert!(top < 0.0, "order {N}: Φ({a}) has eigenvalue {top}");
            }
            // tampered: a larger bound on the same matrices, a negative Q₀, the coupling broken
            assert!(legendre::verify(&s, &legendre::LegendreCertificate { upper: c.upper * 1.2, ..c.clone() }).unwrap().is_none());
            let mut bad = c.clone();
            bad.Q0[0][0] = -1.0;
            assert!(legendre::verify(&s, &bad).unwrap().is_none());
            let mut bad = c.clone();
            bad.X[0][0] += 10.0 * bad.R[0][0];
            assert!(legendre::verify(&s, &bad).unwrap().is_none());
            line += &format!(", order {N} {:.4}", c.upper);
            prev = c.upper;
        }
        println!("{line}, exact {hi:.4} ({:.1} s)", t.elapsed().as_secs_f64());
    }
    assert!(legendre::certify(&scalar(), 1.0, 1, REL, SolverSettings::default()).unwrap_err().to_string().starts_with("order:"));
}

#[test]
fn the_rate_bounded_class_at_order_two_is_at_least_order_one_and_the_fast_varying_below_the_truth() {
    // the rate-weighted term on the Bessel–Legendre functional of order 2: never past the
    // constant-delay limit, at least the rate-bounded order 1 and the fast-varying order 2 (Q = 0)
    // to one step of the searches, verified, refused with a rate it was not solved for (a faster
    // delay) or read as a fast-varying certificate
    let s = scalar();
    let (_, fast) = legendre::max_delay(&s, 2, 3.0, RES, REL, SolverSettings::default()).unwrap();
    let fast = fast.unwrap().upper;
    for mu in [0.1, 0.5] {
        let (exact, c) = legendre::max_delay_rate(&s, 2, mu, 3.0, RES, REL, SolverSettings::default()).unwrap();
        let (_, c1) = rate::max_delay_wirtinger(&s, mu, 3.0, RES, REL, SolverSettings::default()).unwrap();
        let hi = exact.unwrap().1;
        let (c, c1) = (c.unwrap(), c1.unwrap());
        assert!(c.upper < hi, "mu = {mu}: {} past the exact {hi}", c.upper);
        assert!(c.upper >= c1.upper - RES * hi, "mu = {mu}: order 2 {} below order 1 {}", c.upper, c1.upper);
        assert!(c.upper >= fast - RES * hi, "mu = {mu}: {} below the fast-varying order 2 {fast}", c.upper);
        assert_eq!(c.rate, Some(mu));
        assert!(legendre::verify(&s, &c).unwrap().is_some());
        for i in 0..=200 {
            let top = legendre::phi_max_eig(&s, &c, i as f64 / 200.0).unwrap();
            assert!(top < 0.0, "mu = {mu}: Φ has eigenvalue {top}");
        }
        // the same matrices for a faster delay: the rate term's −(1 − μ) weakens, refused; a
        // negative rate weight refused; the weight without its rate an error
        if c.upper > fast + 10.0 * RES * hi {
            assert!(legendre::verify(&s, &legendre::LegendreCertificate { rate: Some(0.95), ..c.clone() }).unwrap().is_none());
        }
        let mut bad = c.clone();
        bad.Q.as_mut().unwrap()[0][0] = -1.0;
        assert!(legendre::verify(&s, &bad).unwrap().is_none());
        assert!(legendre::verify(&s, &legendre::LegendreCertificate { rate: None, ..c.clone() }).unwrap_err().to_string().starts_with("certificate.Q"));
        println!("rate {mu}: order 2 {} (order 1 {}, fast-varying order 2 {fast}), exact {hi}", c.upper, c1.upper);
    }
}
