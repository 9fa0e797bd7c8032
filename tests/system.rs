//! Systems: the built-ins against the paper's numbers, the TOML format, bad input one field at a
//! time, and the numerical Lipschitz check.
#![allow(non_snake_case)]

use riplmi::lipschitz::check;
use riplmi::system::{parse_system_toml, rip_region, to_toml, Region, System, SystemOptions};
use riplmi::Error;

fn example_a_data() -> System {
    System::builtin("example-a", SystemOptions::default()).unwrap()
}

#[test]
fn builtins_carry_the_printed_numbers() {
    let a = example_a_data();
    assert_eq!((a.nstates(), a.ninputs(), a.C.nrows()), (3, 4, 2));
    assert_eq!(a.A[(1, 2)], -0.5);
    assert_eq!(a.A1[(1, 0)], 0.05);
    assert_eq!(a.B[(2, 2)], 0.018);
    assert_eq!(a.tau, 2.0);
    // dB = 0.2 B (docs/paper.md §5)
    assert!((&a.uncertainty.DB - &a.B * 0.2).abs().max() < 1e-12);
    assert!((a.f0[1] - 0.3 * 5f64.sqrt()).abs() < 1e-15);
    let r = System::builtin("rip-paper", SystemOptions::default()).unwrap();
    assert_eq!(r.A[(3, 3)], -4.34);
    assert_eq!(r.A1.row(3).iter().copied().collect::<Vec<_>>(), vec![0.93; 4]);
    assert_eq!(r.B[(3, 0)], 1.94);
    let l = System::builtin("rip-linearized", SystemOptions::default()).unwrap();
    assert_eq!(l.A[(1, 0)], 25.54);
    assert_eq!((l.G.nrows(), l.G.ncols()), (4, 2));
}

#[test]
fn options_scale_uncertainty_and_override_tau() {
    let s = System::builtin(
        "example-a",
        SystemOptions { uncertainty_scale: 10.0, tau: Some(0.5), ..Default::default() },
    )
    .unwrap();
    assert!((&s.uncertainty.DA - riplmi::system::example_a_dA() * 10.0).abs().max() < 1e-12);
    assert_eq!(s.tau, 0.5);
    let none = System::builtin("example-a", SystemOptions { uncertainty_scale: 0.0, ..Default::default() }).unwrap();
    assert!(!none.uncertainty.has_a() && !none.uncertainty.has_b());
}

#[test]
fn toml_round_trip_keeps_every_matrix() {
    for name in ["example-a", "rip-paper", "rip-linearized"] {
        let s = System::builtin(name, SystemOptions::default()).unwrap();
        let t = parse_system_toml(&to_toml(&s), "rt.toml").unwrap();
        assert_eq!(t.A, s.A, "{name}");
        assert_eq!(t.A1, s.A1);
        assert_eq!(t.B, s.B);
        assert_eq!(t.C, s.C);
        assert_eq!(t.L, s.L);
        assert_eq!(t.G, s.G);
        assert_eq!(t.f0, s.f0);
        assert_eq!(t.tau, s.tau);
        assert_eq!(t.uncertainty.DA, s.uncertainty.DA);
        assert_eq!(t.uncertainty.EB, s.uncertainty.EB);
        assert_eq!(t.disturbance_bound, s.disturbance_bound);
    }
}

const GOOD: &str = r#"
tau = 1.0
A = [[0.0, 1.0], [-1.0, 0.5]]
A1 = [[0.0, 0.0], [0.1, 0.0]]
B = [[0.0], [1.0]]
C = [[1.0, 0.0]]
L = [[0.1, 0.0], [0.0, 0.1]]
"#;

fn parse_err(text: &str) -> Error {
    parse_system_toml(text, "bad.toml").unwrap_err()
}

fn field_of(e: &Error) -> String {
    match e {
        Error::Dimension { field, .. } | Error::NonFinite { field } | Error::Invalid { field, .. } => field.clone(),
        other => format!("{other}"),
    }
}

#[test]
fn a_good_file_parses() {
    let s = parse_system_toml(GOOD, "good.toml").unwrap();
    assert_eq!(s.nstates(), 2);
    assert_eq!(s.name, "good.toml");
    assert!(s.psi(&[0.0, 0.0]).is_none(), "f is unknown for a file");
}

#[test]
fn bad_input_one_field_at_a_time() {
    let cases = [
        ("A = [[0.0, 1.0], [-1.0, 0.5]]", "A = [[0.0, 1.0], [-1.0, 0.5], [1.0, 1.0]]", "A"),
        ("B = [[0.0], [1.0]]", "B = [[0.0], [1.0], [2.0]]", "B"),
        ("C = [[1.0, 0.0]]", "C = [[1.0, 0.0, 3.0]]", "C"),
        ("L = [[0.1, 0.0], [0.0, 0.1]]", "L = [[0.1, 0.0]]", "L"),
        ("A1 = [[0.0, 0.0], [0.1, 0.0]]", "A1 = [[0.0, 0.0], [0.1]]", "A1"),
        ("tau = 1.0", "tau = -1.0", "tau"),
        ("tau = 1.0", "tau = nan", "tau"),
        ("A = [[0.0, 1.0], [-1.0, 0.5]]", "A = [[0.0, inf], [-1.0, 0.5]]", "A"),
    ];
    for (from, to, field) in cases {
        let e = parse_err(&GOOD.replace(from, to));
        assert_eq!(field_of(&e), field, "{to}: {e}");
    }
}

#[test]
fn non_square_l_is_named() {
    let e = parse_err(&GOOD.replace("L = [[0.1, 0.0], [0.0, 0.1]]", "L = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]"));
    assert!(e.to_string().starts_with("L: expected a square matrix"), "{e}");
}

#[test]
fn malformed_toml_names_file_and_line() {
    let e = parse_err("tau = 1.0\nA = [[0.0, 1.0]\n");
    let msg = e.to_string();
    assert!(msg.starts_with("bad.toml: "), "{msg}");
    assert!(msg.contains("line 2"), "{msg}");
    assert!(!msg.contains('\n'), "one line");
    let e = parse_err(&format!("{GOOD}\nAA = [[1.0]]\n"));
    assert!(e.to_string().contains("unknown field `AA`"), "{e}");
    let e = parse_err(&GOOD.replace("tau = 1.0", ""));
    assert!(e.to_string().contains("missing field `tau`"), "{e}");
}

#[test]
fn uncertainty_needs_both_factors() {
    let e = parse_err(&format!("{GOOD}\n[uncertainty]\nDA = [[1.0], [0.0]]\n"));
    assert_eq!(field_of(&e), "uncertainty.EA", "{e}");
}

#[test]
fn unknown_builtin_lists_the_known_ones() {
    let e = System::builtin("rip", SystemOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("system: unknown system 'rip'") && msg.contains("example-a"), "{msg}");
    let e = System::builtin("example-a", SystemOptions { tau: Some(-0.1), ..Default::default() }).unwrap_err();
    assert_eq!(field_of(&e), "tau");
}

#[test]
fn example_a_bound_holds_globally() {
    let s = example_a_data();
    let c = check(&s, &Region { half_widths: vec![10.0; 3] }, 20000);
    assert!(c.checked && c.holds, "{c:?}");
    // componentwise slopes reach their Lipschitz constants (sin x3 near 0): the supremum is 1
    assert!(c.sector_ratio > 0.999 && c.sector_ratio <= 1.0, "{}", c.sector_ratio);
    assert!(c.incremental_ratio <= 1.0 + 1e-12);
}

#[test]
fn rip_paper_bound_fails_with_numbers() {
    let s = System::rip_paper();
    let c = check(&s, s.region.as_ref().unwrap(), 20000);
    assert!(c.checked && !c.holds);
    // 25.54 sin x1 alone has slope 25.54 against L11 = 0.2: at least 127 times the bound
    assert!(c.sector_ratio > 25.54 / 0.2, "{}", c.sector_ratio);
}

#[test]
fn rip_linearized_region_is_tight() {
    for ell in [0.5, 1.0, 3.0] {
        let s = System::builtin("rip-linearized", SystemOptions { lipschitz: ell, ..Default::default() }).unwrap();
        let r = s.region.as_ref().unwrap().half_widths[0];
        assert!(r > 0.0);
        assert!(check(&s, &rip_region(r), 20000).holds, "ell {ell}: holds on its region r = {r}");
        assert!(!check(&s, &rip_region(r * 1.05), 20000).holds, "ell {ell}: fails 5% outside");
    }
    // a larger ell is a bound on a larger box
    let r = |ell: f64| {
        System::builtin("rip-linearized", SystemOptions { lipschitz: ell, ..Default::default() })
            .unwrap()
            .region
            .unwrap()
            .half_widths[0]
    };
    assert!(r(2.0) > r(1.0));
}

#[test]
fn the_lipschitz_sampling_answers_a_request_to_stop() {
    use riplmi::lipschitz::try_check;
    let s = example_a_data();
    let region = Region { half_widths: vec![10.0; 3] };
    let (full, stopped) = riplmi::limits::with_hook(|| false, || try_check(&s, &region, 20000));
    let full = full.expect("not interrupted");
    assert!(!stopped && full.checked && full.samples == 20000);
    assert_eq!(full.sector_ratio, check(&s, &region, 20000).sector_ratio);
    // a million samples take seconds; a hook that asks to stop ends them at its first poll
    let asked = std::rc::Rc::new(std::cell::Cell::new(0u32));
    let count = asked.clone();
    let (r, stopped) = riplmi::limits::with_hook(move || { count.set(count.get() + 1); true },
                                                 || try_check(&s, &region, 1_000_000));
    assert!(matches!(r, Err(Error::Interrupted)) && stopped, "{r:?}");
    assert_eq!(asked.get(), 1, "the sampling went on after the hook asked it to stop");
    let (c, _) = riplmi::limits::with_hook(|| true, || check(&s, &region, 1_000_000));
    assert!(!c.checked && c.samples == 0);
}

#[test]
fn rip_linearized_remembers_the_region_it_found_and_only_a_whole_search() {
    use riplmi::lipschitz::{largest_region, try_largest_region};
    let build = || System::builtin("rip-linearized", SystemOptions { lipschitz: 0.7, ..Default::default() }).unwrap();
    let first = build();
    let r = first.region.as_ref().unwrap().half_widths[0];
    // the remembered half-width is the one the search finds afresh, bit for bit
    assert_eq!(r.to_bits(), largest_region(&first, rip_region, std::f64::consts::PI, riplmi::system::RIP_REGION_SAMPLES).to_bits());
    assert_eq!(build().region.unwrap().half_widths[0].to_bits(), r.to_bits());
    // a search cut short by a request to stop is an error, not a smaller region
    let (cut, _) = riplmi::limits::with_hook(|| true, || try_largest_region(&first, rip_region, std::f64::consts::PI, riplmi::system::RIP_REGION_SAMPLES));
    assert!(matches!(cut, Err(Error::Interrupted)), "{cut:?}");
    // and it leaves nothing behind: an ℓ first asked under a stop request is searched again later
    let stopped = riplmi::limits::with_hook(|| true, || System::builtin("rip-linearized", SystemOptions { lipschitz: 0.8, ..Default::default() })).0.unwrap();
    assert_eq!(stopped.region.unwrap().half_widths[0], 0.0);
    let later = System::builtin("rip-linearized", SystemOptions { lipschitz: 0.8, ..Default::default() }).unwrap();
    let r8 = later.region.as_ref().unwrap().half_widths[0];
    assert!(r8 > 0.0 && check(&later, &rip_region(r8), 20000).holds);
}

#[test]
fn the_diagonal_sector_is_the_least_weighted_one_that_holds_on_every_sample() {
    use nalgebra::DMatrix;
    use riplmi::lipschitz::diagonal_sector;
    // ψ² = 4 x₁² + x₂² on three samples: the samples ask m₁ ≥ 4, m₂ ≥ 1 and m₁ + m₂ ≥ 5, so the
    // least sector under equal weights is (4, 1), with equality on every sample
    let x2 = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    let psi2 = [4.0, 1.0, 5.0];
    let m = diagonal_sector(&x2, &psi2, &[1.0, 1.0], 0.0).unwrap().expect("solved");
    assert!((m[0] - 4.0).abs() < 1e-6 && (m[1] - 1.0).abs() < 1e-6, "{m:?}");
    // every sample holds to the solver's tolerance, and the floor binds where the samples ask less
    let m = diagonal_sector(&x2, &[4.0, 0.0, 4.0], &[1.0, 1.0], 0.5).unwrap().expect("solved");
    assert!((m[0] - 4.0).abs() < 1e-6 && (m[1] - 0.5).abs() < 1e-6, "{m:?}");
    // a sample at the origin carries no constraint; bad input names its field
    let m = diagonal_sector(&DMatrix::from_row_slice(2, 1, &[0.0, 1.0]), &[3.0, 2.0], &[1.0], 0.0).unwrap().expect("solved");
    assert!((m[0] - 2.0).abs() < 1e-6, "{m:?}");
    let field = |r: riplmi::Result<Option<Vec<f64>>>| match r { Err(Error::Invalid { field, .. }) => field, other => panic!("{other:?}") };
    assert_eq!(field(diagonal_sector(&x2, &psi2, &[1.0], 0.0)), "weights");
    assert_eq!(field(diagonal_sector(&x2, &psi2[..2], &[1.0, 1.0], 0.0)), "psi2");
    assert_eq!(field(diagonal_sector(&(-&x2), &psi2, &[1.0, 1.0], 0.0)), "x2");
    assert_eq!(field(diagonal_sector(&x2, &psi2, &[1.0, 1.0], -1.0)), "floor");
}

#[test]
fn the_matrix_sector_is_the_least_weighted_one_that_holds_on_every_sample() {
    use nalgebra::DMatrix;
    use riplmi::lipschitz::matrix_sector;
    let close = |M: &DMatrix<f64>, want: &[f64]| M.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6);
    // ψ² = 4 x₁² + x₂² on four samples: M₁₁ ≥ 4, M₂₂ ≥ 1 and M₁₁ ± 2M₁₂ + M₂₂ ≥ 5, so the least
    // trace is diag(4, 1)
    let x = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, -1.0]);
    let zero = DMatrix::zeros(2, 2);
    let M = matrix_sector(&x, &[4.0, 1.0, 5.0, 5.0], &[1.0, 1.0], &zero).unwrap().expect("solved");
    assert!(close(&M, &[4.0, 0.0, 0.0, 1.0]), "{M}");
    // ψ = x₁ + x₂: every diagonal sector needs a trace of 4 (m₁ + m₂ ≥ 4 at (1, 1)); the matrix
    // one is ψ² itself, [1 1; 1 1], of trace 2
    let M = matrix_sector(&x, &[1.0, 1.0, 4.0, 0.0], &[1.0, 1.0], &zero).unwrap().expect("solved");
    assert!(close(&M, &[1.0, 1.0, 1.0, 1.0]), "{M}");
    // the lower bound binds where the samples ask less: half the diagonal sector diag(2, 2),
    // M ⪰ I, keeps it definite: M = I + ½[1 1; 1 1], of trace 3 (between the diagonal's 4 and
    // the free one's 2)
    let half = DMatrix::from_diagonal_element(2, 2, 1.0);
    let M = matrix_sector(&x, &[1.0, 1.0, 4.0, 0.0], &[1.0, 1.0], &half).unwrap().expect("solved");
    assert!(close(&M, &[1.5, 0.5, 0.5, 1.5]), "{M}");
    let M = matrix_sector(&x, &[4.0, 0.0, 4.0, 4.0], &[1.0, 1.0], &DMatrix::from_diagonal_element(2, 2, 0.5)).unwrap().expect("solved");
    assert!(close(&M, &[4.0, 0.0, 0.0, 0.5]), "{M}");
    // a sample at the origin carries no constraint
    let M = matrix_sector(&DMatrix::from_row_slice(2, 1, &[0.0, 1.0]), &[3.0, 2.0], &[1.0], &DMatrix::zeros(1, 1)).unwrap().expect("solved");
    assert!((M[(0, 0)] - 2.0).abs() < 1e-6, "{M}");
    // bad input names its field
    let psi2 = [4.0, 1.0, 5.0, 5.0];
    let field = |r: riplmi::Result<Option<DMatrix<f64>>>| match r { Err(Error::Invalid { field, .. }) => field, other => panic!("{other:?}") };
    assert_eq!(field(matrix_sector(&x, &psi2, &[1.0], &zero)), "weights");
    assert_eq!(field(matrix_sector(&x, &psi2[..2], &[1.0, 1.0], &zero)), "psi2");
    assert_eq!(field(matrix_sector(&x.map(|_| f64::NAN), &psi2, &[1.0, 1.0], &zero)), "x");
    assert_eq!(field(matrix_sector(&x, &psi2, &[1.0, 1.0], &(-&half))), "lower");
    assert_eq!(field(matrix_sector(&x, &psi2, &[1.0, 1.0], &DMatrix::zeros(3, 3))), "lower");
}
