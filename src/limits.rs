//! Limits on the size of the work an input asks for, and interruption of long work.
//!
//! Every input that would need more memory or time than a limit below is refused up front with a
//! one-line [`Error::Limit`] naming the field and the limit (the docs, Bad input and limits, list them and why). The
//! limits a user could need to raise are read, where they apply, from an environment variable
//! `RIPLMI_<NAME>` (e.g. `RIPLMI_MAX_STEPS=50000000`); a value there that is not a whole number
//! `>= 1` is itself an error naming the variable.
//!
//! Long loops call [`check`] between chunks: it asks the hook installed by [`with_hook`] (the
//! Python layer installs one that runs Python's signal handlers, so Ctrl-C and SIGTERM are
//! answered) at most every [`POLL`] of wall time, and turns a request to stop into
//! [`Error::Interrupted`].

use std::cell::RefCell;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};

/// Integration steps of one simulation (`t_end / dt`) and of the delay history (`τ / dt`).
/// 10⁷ steps of RK4 take a few seconds for the paper's systems and, recorded, about 1 GB at
/// `n + m + p = 9`; the default run is 2·10⁴.
pub const MAX_STEPS: usize = 10_000_000;
/// States of a system (rows of `A`): a system file or matrices beyond this are refused (its
/// spectrum, computed for every verification and simulation, must stay within a second).
pub const MAX_STATES: usize = 24;
/// Inputs, outputs and the inner dimensions of `G`, `D`, `E` of a system.
pub const MAX_INPUTS: usize = 24;
/// States for a synthesis: the LMIs have blocks of side up to `4n + …` and Clarabel's dense PSD
/// cones grow with `n⁶` work per iteration; `n = 12` solves in seconds, `n = 30` takes minutes.
pub const MAX_SYNTH_STATES: usize = 16;
/// Side of the collocation matrix of the spectrum (`(nodes + 1) · n`): a dense eigenvalue
/// problem of side 600 takes about a second (800: 2.4 s, 1200: 8 s), and it cannot be
/// interrupted; 625 holds a system at the state limit with the default 24 nodes.
pub const MAX_SPECTRUM_SIDE: usize = 625;
/// Samples of a Lipschitz check: 10⁶ points and their `ψ` take about 150 MB and a few seconds.
pub const MAX_LIPSCHITZ_SAMPLES: usize = 1_000_000;
/// Loop delay steps and parallel loops of a loop controller: its delay lines hold
/// `nsim · (delay + 1) · n` values.
pub const MAX_DELAY_STEPS: usize = 10_000_000;
/// Values held by the delay lines of one loop controller or estimator (8 bytes each: 800 MB).
pub const MAX_BUFFER_VALUES: usize = 100_000_000;
/// Bound on the iterations of a dense eigen or singular value decomposition (beyond it the
/// decomposition is taken as failed, never looped on).
pub const MAX_DECOMPOSITION_ITER: usize = 10_000;

/// Bytes of a system, gain, scenario or matrix file (16 MiB: a system at the state limit takes
/// about 100 kB).
pub const MAX_FILE_BYTES: usize = 16 << 20;

/// How often [`check`] asks its hook at most.
pub const POLL: Duration = Duration::from_millis(50);

/// A limit, `RIPLMI_<name>` from the environment when set there, else `default`.
pub fn limit(name: &str, default: usize) -> Result<usize> {
    let var = format!("RIPLMI_{name}");
    match std::env::var(&var) {
        Err(_) => Ok(default),
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(k) if k >= 1 => Ok(k),
            _ => Err(Error::invalid(var, format!("must be a whole number >= 1, got {v:?}"))),
        },
    }
}

/// `Err(Error::Limit)` unless `value <= limit(name)`; `what` says what is counted.
pub fn require(field: &str, value: f64, name: &str, default: usize, what: &str) -> Result<()> {
    let lim = limit(name, default)?;
    if !(value <= lim as f64) {
        return Err(Error::Limit {
            field: field.into(),
            message: format!("{what}{}{} exceeds the limit of {lim} (raise it with RIPLMI_{name})",
                if what.is_empty() { "" } else { " " }, fmt_count(value)),
        });
    }
    Ok(())
}

fn fmt_count(v: f64) -> String {
    if v.is_finite() && v < 1e15 {
        format!("{}", v.round() as u64)
    } else {
        format!("{v:e}")
    }
}

type Hook = Box<dyn Fn() -> bool>;

thread_local! {
    static HOOK: RefCell<Option<(Hook, Instant)>> = const { RefCell::new(None) };
    static STOPPED: RefCell<bool> = const { RefCell::new(false) };
}

/// Run `f` with `hook` asked by [`check`] (on this thread) whether to stop; the previous hook
/// is restored afterwards. Returns `f`'s value and whether the hook asked to stop.
pub fn with_hook<T>(hook: impl Fn() -> bool + 'static, f: impl FnOnce() -> T) -> (T, bool) {
    let prev = HOOK.with(|h| h.borrow_mut().replace((Box::new(hook), Instant::now())));
    let prev_stop = STOPPED.with(|s| std::mem::replace(&mut *s.borrow_mut(), false));
    let out = f();
    HOOK.with(|h| *h.borrow_mut() = prev);
    let stopped = STOPPED.with(|s| std::mem::replace(&mut *s.borrow_mut(), prev_stop));
    (out, stopped)
}

/// True when a hook is installed on this thread (the work can be interrupted).
pub fn hooked() -> bool {
    HOOK.with(|h| h.borrow().is_some())
}

/// True when the work on this thread should stop (the hook said so, now or before).
pub fn poll() -> bool {
    if STOPPED.with(|s| *s.borrow()) {
        return true;
    }
    let stop = HOOK.with(|h| {
        let mut h = h.borrow_mut();
        match h.as_mut() {
            Some((hook, last)) if last.elapsed() >= POLL => {
                *last = Instant::now();
                hook()
            }
            _ => false,
        }
    });
    if stop {
        STOPPED.with(|s| *s.borrow_mut() = true);
    }
    stop
}

/// `Err(Error::Interrupted)` when the work on this thread should stop.
pub fn check() -> Result<()> {
    if poll() {
        Err(Error::Interrupted)
    } else {
        Ok(())
    }
}
