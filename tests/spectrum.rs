//! Spectral abscissa of delay systems against cases with known roots.
#![allow(non_snake_case)]

use nalgebra::{Complex, DMatrix};
use riplmi::spectrum::{newton_root, spectral_abscissa, spectrum, DEFAULT_NODES};

/// Principal branch of Lambert's W at a complex point, by Newton from a series guess.
fn lambert_w(z: Complex<f64>) -> Complex<f64> {
    // near the branch point −1/e use its series, elsewhere ln(1 + z)
    let p = ((z * std::f64::consts::E + 1.0) * 2.0).sqrt();
    let mut w = if (z + 1.0).norm() > 0.5 { (z + 1.0).ln() } else { p - p * p / 3.0 - 1.0 };
    for _ in 0..100 {
        let ew = w.exp();
        let f = w * ew - z;
        let step = f / (ew * (w + 1.0));
        w -= step;
        if step.norm() < 1e-16 {
            break;
        }
    }
    w
}

#[test]
fn x_dot_minus_x_delayed_matches_lambert_w() {
    // ẋ = −x(t − 1): s = W_k(−1); the rightmost pair is W_0(−1) = −0.318131505 ± 1.337235701 i
    let A0 = DMatrix::from_element(1, 1, 0.0);
    let A1 = DMatrix::from_element(1, 1, -1.0);
    let w = lambert_w(Complex::new(-1.0, 0.0));
    assert!((w.re + 0.318_131_505_204_764_1).abs() < 1e-12, "W_0(-1) = {w}");
    let s = spectrum(&A0, &A1, 1.0, 32);
    assert!((s.abscissa - w.re).abs() < 1e-12, "{} vs {}", s.abscissa, w.re);
    assert!((s.roots[0].im.abs() - w.im.abs()).abs() < 1e-12);
}

#[test]
fn scalar_delay_system_real_root_by_lambert_w() {
    // ẋ = a x + b x(t − τ), real rightmost root s = a + W(b τ e^{−a τ}) / τ for b > 0
    let (a, b, tau): (f64, f64, f64) = (-1.0, 0.5, 1.3);
    let want = a + lambert_w(Complex::new(b * tau * (-a * tau).exp(), 0.0)).re / tau;
    let got = spectral_abscissa(&DMatrix::from_element(1, 1, a), &DMatrix::from_element(1, 1, b), tau);
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
}

#[test]
fn stability_boundary_of_x_dot_minus_x_delayed_is_pi_over_two() {
    let A0 = DMatrix::from_element(1, 1, 0.0);
    let A1 = DMatrix::from_element(1, 1, -1.0);
    let half_pi = std::f64::consts::FRAC_PI_2;
    assert!(spectral_abscissa(&A0, &A1, half_pi).abs() < 1e-10);
    assert!(spectral_abscissa(&A0, &A1, half_pi - 0.05) < 0.0);
    assert!(spectral_abscissa(&A0, &A1, half_pi + 0.05) > 0.0);
}

#[test]
fn no_delay_gives_eigenvalues_of_the_sum() {
    let A0 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -2.0, -3.0]);
    let A1 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 1.0, 0.0]);
    // A0 + A1 = [0 1; −1 −3]: eigenvalues (−3 ± √5)/2
    let want = (-3.0 + 5f64.sqrt()) / 2.0;
    assert!((spectral_abscissa(&A0, &A1, 0.0) - want).abs() < 1e-12);
}

#[test]
fn newton_converges_to_a_characteristic_root() {
    // a 2-state system: the refined root makes det Δ(s) vanish
    let A0 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -0.2]);
    let A1 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, -0.3, -0.1]);
    let tau = 2.0;
    let s = spectrum(&A0, &A1, tau, 40);
    let r = newton_root(&A0, &A1, tau, s.roots[0]).unwrap();
    let e = (-r * tau).exp();
    let d = |i: usize, j: usize| {
        let id = if i == j { 1.0 } else { 0.0 };
        r * id - A0[(i, j)] - A1[(i, j)] * e
    };
    let det = d(0, 0) * d(1, 1) - d(0, 1) * d(1, 0);
    assert!(det.norm() < 1e-12, "|det| = {}", det.norm());
    assert!((r - s.roots[0]).norm() < 1e-10);
}

#[test]
fn two_delays_reduce_to_one_and_match_the_single_delay_code() {
    use riplmi::spectrum::spectrum_multi;
    // ẋ = −0.5 x(t − 1) − 0.5 x(t − 1): the same as ẋ = −x(t − 1)
    let A0 = DMatrix::from_element(1, 1, 0.0);
    let h = DMatrix::from_element(1, 1, -0.5);
    let s = spectrum_multi(&A0, &[(h.clone(), 1.0), (h.clone(), 1.0)], 32);
    assert!((s.abscissa + 0.318_131_505_204_764_1).abs() < 1e-12, "{}", s.abscissa);
    // genuinely two delays: ẋ = −x(t − 1) − 0.2 x(t − 0.3); the Newton-refined root solves the
    // characteristic equation s + e^{−s} + 0.2 e^{−0.3 s} = 0
    let s = spectrum_multi(&A0, &[(DMatrix::from_element(1, 1, -1.0), 1.0), (DMatrix::from_element(1, 1, -0.2), 0.3)], 32);
    let r = s.roots[0];
    let f = r + (-r).exp() + (-r * 0.3).exp() * 0.2;
    assert!(f.norm() < 1e-12, "|f| = {}", f.norm());
    // it is the rightmost: a finer collocation finds the same abscissa
    let fine = spectrum_multi(&A0, &[(DMatrix::from_element(1, 1, -1.0), 1.0), (DMatrix::from_element(1, 1, -0.2), 0.3)], 64);
    assert!((fine.abscissa - s.abscissa).abs() < 1e-10);
}

#[test]
fn a_delayed_term_of_low_rank_gives_the_same_roots() {
    // ẋ₁ = −x₁ − x₁(t − τ), ẋ₂ = −2 x₂ + x₁ − 0.5 x₁(t − τ): A1 of rank 1 (the reduced collocation
    // matrix), its roots those of the scalar equation (the full one) and −2
    for tau in [0.3, 1.0, 2.5] {
        let scalar = spectrum(&DMatrix::from_element(1, 1, -1.0), &DMatrix::from_element(1, 1, -1.0), tau, DEFAULT_NODES);
        let A0 = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 1.0, -2.0]);
        let A1 = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, -0.5, 0.0]);
        let both = spectrum(&A0, &A1, tau, DEFAULT_NODES);
        let want = scalar.abscissa.max(-2.0);
        assert!((both.abscissa - want).abs() < 1e-12, "tau {tau}: {} vs {want}", both.abscissa);
        for r in scalar.roots.iter().take(2) {
            assert!(both.roots.iter().any(|z| (z - r).norm() < 1e-10), "tau {tau}: root {r} missing");
        }
    }
}

/// A collocation matrix of side 600 (the largest the default limit allows): its dense eigenvalue
/// step takes about half a second, not interruptible in itself.
fn big_system() -> (DMatrix<f64>, DMatrix<f64>) {
    let n = 24;
    let mut rng = riplmi::lipschitz::SplitMix::new(7);
    let mut r = move || rng.uniform() - 0.5;
    let A0 = DMatrix::from_fn(n, n, |i, j| r() - if i == j { 3.0 } else { 0.0 });
    let A1 = DMatrix::from_fn(n, n, |_, _| 0.1 * r());
    (A0, A1)
}

#[test]
fn the_eigenvalue_step_answers_a_request_to_stop_within_a_poll() {
    use riplmi::spectrum::{try_spectrum, try_spectrum_multi};
    let (A0, A1) = big_system();
    // uninterrupted (a hook that never asks to stop): the full result, as without a hook
    let (full, stopped) = riplmi::limits::with_hook(|| false, || try_spectrum(&A0, &A1, 1.0, 24));
    let full = full.expect("not interrupted");
    assert!(!stopped && full.abscissa.is_finite());
    assert_eq!(full.abscissa, spectrum(&A0, &A1, 1.0, 24).abscissa);
    // a hook that asks to stop: Interrupted at its first poll (50 ms), before the decomposition
    // ends (had it ended first, the full result would have come back, not Interrupted)
    for multi in [false, true] {
        let (r, stopped) = riplmi::limits::with_hook(
            || true,
            || if multi { try_spectrum_multi(&A0, &[(A1.clone(), 1.0), (A1.clone(), 0.5)], 24) } else { try_spectrum(&A0, &A1, 1.0, 24) },
        );
        assert!(matches!(r, Err(riplmi::Error::Interrupted)) && stopped, "multi {multi}: {r:?}");
    }
    // the infallible form reports an interrupted spectrum as unknown
    let (s, _) = riplmi::limits::with_hook(|| true, || spectrum(&A0, &A1, 1.0, 24));
    assert!(s.abscissa.is_nan() && s.roots.is_empty());
}

#[test]
fn a_process_exits_after_an_interrupted_eigenvalue_step() {
    // the interrupted step's worker may still be inside LAPACK when the process exits; OpenBLAS's
    // shutdown then deadlocked (about one exit in three here) unless the exit waits for it
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};
    let exe = std::env::current_exe().unwrap();
    for _ in 0..6 {
        let mut child = Command::new(&exe)
            .args(["the_eigenvalue_step_answers_a_request_to_stop_within_a_poll", "--exact", "--test-threads=1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t = Instant::now();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                assert!(status.success());
                break;
            }
            if t.elapsed() > Duration::from_secs(120) {
                let _ = child.kill();
                panic!("the process did not exit within 120 s of its test (a deadlock at exit)");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}


#[test]
fn a_negligible_delay_is_no_delay_not_a_wrong_answer() {
    // ż = −z + 1.5 z(t − τ): unstable for every small τ, its root s = −1 + 1.5 e^{−sτ} ≈ 0.5 − 0.75 τ;
    // the collocation of a tiny τ used to call it stable (−13.4 at 1e-15) or NaN (subnormal τ)
    let a0 = DMatrix::from_element(1, 1, -1.0);
    let a1 = DMatrix::from_element(1, 1, 1.5);
    for tau in [1e-6, 1e-9, 1e-10, 1e-12, 1e-15, 1e-100, 1e-310, 5e-324] {
        let s = spectrum(&a0, &a1, tau, 24);
        assert!((s.abscissa - 0.5).abs() <= 1e-6 + 0.75 * tau, "tau {tau:e}: abscissa {}", s.abscissa);
        let m = riplmi::spectrum::spectrum_multi(&a0, &[(a1.clone(), tau), (DMatrix::from_element(1, 1, 0.1), 1.0)], 24);
        // with a second delay of 1 s the tiny one still joins A0: −z + 1.5 z + 0.1 z(t − 1)
        let m0 = riplmi::spectrum::spectrum_multi(&DMatrix::from_element(1, 1, 0.5), &[(DMatrix::from_element(1, 1, 0.1), 1.0)], 24);
        assert!((m.abscissa - m0.abscissa).abs() <= 1e-6, "tau {tau:e}: {} vs {}", m.abscissa, m0.abscissa);
    }
}
