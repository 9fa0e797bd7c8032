//! Hostile input, property-based: system files (TOML) and gain files (TOML, JSON) of any text,
//! of any shape and any numbers, give a valid result or a one-line error naming a field, within a
//! time bound, never a panic or an abort; sizes beyond the limits are refused up front; the
//! spectrum of non-finite data stops; long work stops when its hook asks.
#![allow(non_snake_case)]


use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use riplmi::gainfile::{parse_gain, Format};
use riplmi::limits;
use riplmi::system::{parse_system_toml, System, SystemOptions};
use riplmi::Error;

/// A clean error: one line, not empty.
fn one_line(e: &Error) -> bool {
    let s = e.to_string();
    !s.trim().is_empty() && !s.contains('\n')
}

/// A number as TOML writes it, hostile ones included.
fn toml_number() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-1e3f64..1e3).prop_map(|v| format!("{v:?}")),
        1 => Just("nan".to_string()),
        1 => Just("inf".to_string()),
        1 => Just("-inf".to_string()),
        1 => Just("1e308".to_string()),
        1 => Just("-1e300".to_string()),
        1 => (-5i64..5).prop_map(|v| v.to_string()),
        1 => Just("\"x\"".to_string()),
        1 => Just("true".to_string()),
    ]
}

/// A matrix of `r x c` (rows of possibly different lengths when `ragged`).
fn toml_matrix(max: usize) -> impl Strategy<Value = String> {
    (0..max, 0..max, any::<bool>()).prop_flat_map(|(r, c, ragged)| {
        proptest::collection::vec(proptest::collection::vec(toml_number(), if ragged { 0..(c + 2) } else { c..(c + 1) }), r)
            .prop_map(|rows| format!("[{}]", rows.iter().map(|r| format!("[{}]", r.join(", "))).collect::<Vec<_>>().join(", ")))
    })
}

/// A system file: every key present or not, matrices of any small shape, any numbers.
fn system_file() -> impl Strategy<Value = String> {
    let key = |name: &'static str, v: BoxedStrategy<String>| proptest::option::weighted(0.85, v).prop_map(move |v| v.map(|v| format!("{name} = {v}\n")).unwrap_or_default());
    (
        key("tau", toml_number().boxed()),
        key("A", toml_matrix(5).boxed()),
        key("A1", toml_matrix(5).boxed()),
        key("B", toml_matrix(5).boxed()),
        key("C", toml_matrix(5).boxed()),
        key("L", toml_matrix(5).boxed()),
        key("G", toml_matrix(5).boxed()),
        key("f0", proptest::collection::vec(toml_number(), 0..5).prop_map(|v| format!("[{}]", v.join(", "))).boxed()),
        key("disturbance_bound", toml_number().boxed()),
        proptest::option::of((toml_matrix(4), toml_matrix(4))).prop_map(|u| {
            u.map(|(d, e)| format!("[uncertainty]\nDA = {d}\nEA = {e}\n")).unwrap_or_default()
        }),
    )
        .prop_map(|(a, b, c, d, e, f, g, h, i, u)| format!("{a}{b}{c}{d}{e}{f}{g}{h}{i}{u}"))
}

fn check_system_result(r: Result<System, Error>) -> Result<(), TestCaseError> {
    match r {
        Ok(s) => {
            prop_assert!(s.validate().is_ok());
            prop_assert!(s.nstates() >= 1 && s.nstates() <= limits::MAX_STATES);
            prop_assert!(s.A.iter().chain(s.B.iter()).chain(s.L.iter()).all(|v| v.is_finite()));
        }
        Err(e) => prop_assert!(one_line(&e), "not one line: {e}"),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn any_text_as_a_system_file_is_a_system_or_a_one_line_error(text in "\\PC{0,200}") {
        check_system_result(parse_system_toml(&text, "f.toml"))?;
    }

    #[test]
    fn system_files_of_any_shape_and_numbers(text in system_file()) {
        check_system_result(parse_system_toml(&text, "f.toml"))?;
    }

    #[test]
    fn any_text_as_a_gain_file_is_a_gain_or_a_one_line_error(text in "\\PC{0,200}", json in any::<bool>()) {
        let fmt = if json { Format::Json } else { Format::Toml };
        match parse_gain(&text, "g", fmt) {
            Ok(F) => prop_assert!(F.nrows() >= 1 && F.ncols() >= 1 && F.iter().all(|v| v.is_finite())),
            Err(e) => prop_assert!(one_line(&e), "not one line: {e}"),
        }
    }

    #[test]
    fn gain_files_of_any_shape_and_numbers(m in toml_matrix(6), json in any::<bool>(), extra in "[a-z]{0,6}") {
        // the same rows as TOML and as JSON (TOML's nan/inf are no JSON: those are parse errors)
        let text = if json { format!("{{\"F\": {m}, \"{extra}x\": 1}}") } else { format!("F = {m}\n{extra}x = 1\n") };
        match parse_gain(&text, "g", if json { Format::Json } else { Format::Toml }) {
            Ok(F) => {
                prop_assert!(F.iter().all(|v| v.is_finite()));
                prop_assert!(F.nrows() <= limits::MAX_INPUTS && F.ncols() <= limits::MAX_STATES);
            }
            Err(e) => {
                prop_assert!(one_line(&e), "not one line: {e}");
                prop_assert!(e.to_string().starts_with("g"), "does not name the file: {e}");
            }
        }
    }

    #[test]
    fn the_spectrum_of_any_matrix_stops(vals in proptest::collection::vec(prop_oneof![
            4 => -1e3f64..1e3, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY), 1 => Just(1e300), 1 => Just(-1e300)], 8),
        tau in prop_oneof![Just(0.0), 0.01f64..5.0]) {
        let A0 = DMatrix::from_row_slice(2, 2, &vals[..4]);
        let A1 = DMatrix::from_row_slice(2, 2, &vals[4..]);
        let finite = vals.iter().all(|v| v.is_finite());
        let checked = riplmi::spectrum::check_input(&A0, &[(A1.clone(), tau)], 24);
        prop_assert_eq!(checked.is_ok(), finite);
        // even unchecked, the decomposition is bounded: it stops (NaN where nothing is known)
        let s = riplmi::spectrum::spectrum(&A0, &A1, tau, 24);
        if !finite {
            prop_assert!(!(s.abscissa < 0.0), "non-finite data must not look stable: {}", s.abscissa);
        }
    }
}

#[test]
fn deeply_nested_files_are_errors_not_stack_overflows() {
    let deep = format!("A = {}1{}\n", "[".repeat(100_000), "]".repeat(100_000));
    assert!(parse_system_toml(&deep, "f.toml").is_err());
    let deep_json = format!("{{\"F\": {}1{}}}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(parse_gain(&deep_json, "g.json", Format::Json).is_err());
    let deep_toml = format!("F = {}1{}\n", "[".repeat(100_000), "]".repeat(100_000));
    assert!(parse_gain(&deep_toml, "g.toml", Format::Toml).is_err());
}

#[test]
fn a_system_beyond_the_state_limit_is_refused_by_name() {
    let n = limits::MAX_STATES + 1;
    let rows = |r: usize, c: usize| format!("[{}]", vec![format!("[{}]", vec!["0.0"; c].join(", ")); r].join(", "));
    let text = format!("tau = 1.0\nA = {}\nA1 = {}\nB = {}\nC = {}\nL = {}\n", rows(n, n), rows(n, n), rows(n, 1), rows(1, n), rows(n, n));
    let e = parse_system_toml(&text, "big.toml").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, Error::Limit { .. }) && msg.starts_with("A:") && msg.contains("RIPLMI_MAX_STATES"), "{msg}");
}

#[test]
fn a_file_beyond_the_byte_limit_is_refused_before_parsing() {
    let text = format!("# {}\n", "x".repeat(limits::MAX_FILE_BYTES));
    assert!(matches!(parse_system_toml(&text, "big.toml"), Err(Error::Limit { .. })));
    assert!(matches!(parse_gain(&text, "big.toml", Format::Toml), Err(Error::Limit { .. })));
}

fn example_a_run(dt: f64, t_end: f64) -> Result<riplmi::trajectory::Trajectory, Error> {
    let sys = System::builtin("example-a", SystemOptions::default()).unwrap();
    let ctrl = riplmi::controller::Controller::new(DMatrix::zeros(4, 3), DVector::zeros(4), None).unwrap();
    let s = riplmi::dde::SimSettings { dt, t_end, x0: vec![1.0, 0.0, 0.0], ..Default::default() };
    riplmi::dde::simulate(&sys, &ctrl, &s, None)
}

#[test]
fn simulations_beyond_the_step_limit_are_refused_before_allocating() {
    // 2e9 delay steps (tau = 2 at dt = 1e-9) and 1e12 steps would abort on allocation
    let e = example_a_run(1e-9, 20.0).unwrap_err();
    assert!(matches!(e, Error::Limit { .. }) && e.to_string().starts_with("dt:"), "{e}");
    let e = example_a_run(1e-3, 1e9).unwrap_err();
    assert!(matches!(e, Error::Limit { .. }) && e.to_string().starts_with("t_end:"), "{e}");
}

#[test]
fn a_loop_controller_with_an_enormous_delay_line_is_refused() {
    let law = riplmi::controller::Controller::new(DMatrix::zeros(1, 4), DVector::zeros(1), None).unwrap();
    let e = riplmi::controller::LoopController::new(law, 500_000_000, 0, 1).err().unwrap();
    assert!(matches!(e, Error::Limit { .. }) && e.to_string().starts_with("measurement_delay:"), "{e}");
}

/// Example A under the printed gain: it stays bounded, so a long run really runs long (without a
/// controller it diverges, and stops on its own, in a time that depends on the machine).
fn example_a_bounded_run(dt: f64, t_end: f64) -> Result<riplmi::trajectory::Trajectory, Error> {
    let sys = System::builtin("example-a", SystemOptions::default()).unwrap();
    let ff = sys.b_inverse() * &sys.f0;
    let ctrl = riplmi::controller::Controller::new(riplmi::paper::example_a().F, ff, None).unwrap();
    let s = riplmi::dde::SimSettings { dt, t_end, x0: vec![1.0, 0.0, 0.0], ..Default::default() };
    riplmi::dde::simulate(&sys, &ctrl, &s, None)
}

#[test]
fn long_work_stops_when_its_hook_asks() {
    // a run of 10^7 steps (tens of seconds) stops at the poll where the hook says so: the hook is
    // asked once a poll period, says stop the third time, and is not asked again
    let asked = std::rc::Rc::new(std::cell::Cell::new(0u32));
    let count = asked.clone();
    let (r, stopped) = limits::with_hook(move || { count.set(count.get() + 1); count.get() >= 3 },
                                         || example_a_bounded_run(1e-4, 999.0));
    assert!(matches!(r, Err(Error::Interrupted)) && stopped);
    assert_eq!(asked.get(), 3, "the work went on after the hook asked it to stop");
    // and the hook is gone afterwards: the next run completes
    assert!(example_a_run(1e-3, 1.0).is_ok());
}
