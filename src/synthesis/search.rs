//! [`max_loop_delay`]: the largest loop-delay bound with a verified `dd-loop` certificate, by
//! doubling and bisection over stage-1 solves.

use std::time::Instant;

use serde::Serialize;

use super::corrected::{build_model, candidate};
use super::{synthesize, Method, Synthesis, SynthesisSettings, DESIGN_FACTOR};
use crate::certificate::verify;
use crate::error::{Error, Result};
use crate::system::System;

fn synthesize_check(sys: &System, settings: &SynthesisSettings) -> Result<()> {
    sys.validate()?;
    super::check_gain(sys, Method::DdLoop, settings)?;
    let s = SynthesisSettings { loop_delay: Some(0.0), ..settings.clone() };
    if let Some(sp) = s.sampling {
        sp.check(sp.period + 2.0 * sp.jitter)?;
    }
    if !(s.margin.is_finite() && s.margin > 0.0) {
        return Err(Error::invalid("margin", "must be finite and > 0"));
    }
    if s.dd_deltas.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(Error::invalid("dd_deltas", "every value must be finite and > 0"));
    }
    let r = s.relative_margin;
    if !(r.is_finite() && (0.0..1.0).contains(&r) && r * DESIGN_FACTOR < 1.0) {
        return Err(Error::invalid("relative_margin", &format!("must be finite, >= 0 and below {:.4}", 1.0 / DESIGN_FACTOR)));
    }
    Ok(())
}

/// The search of [`max_loop_delay`]: every probe and the bracket it ended on.
#[derive(Debug, Clone, Serialize)]
pub struct LoopSearch {
    /// The largest `h̄` probed with a verified certificate (the certified margin), or `None`
    /// when even `h̄ = 0` has none.
    pub certified: Option<f64>,
    /// The smallest `h̄` probed without one (`None`: certified up to `upper`).
    pub refused: Option<f64>,
    /// The bisection stops when `refused − certified ≤ resolution`.
    pub resolution: f64,
    /// The largest `h̄` tried.
    pub upper: f64,
    /// `(h̄, verified certificate found)` in the order probed.
    pub probes: Vec<(f64, bool)>,
}

/// The largest loop-delay bound `h̄ ≤ upper` with a verified `dd-loop` certificate, by growing
/// `h̄` from 1 ms by doubling until a probe fails, then bisecting to `resolution`; each probe is a
/// stage-1 solve and verification over the `δ` scan, stopping at the first verified certificate
/// (so every `h̄` reported certified has its own verified certificate). The returned synthesis is the one at the certified `h̄`, with the
/// moderate-gain stage when `settings` asks for it. Feasibility is assumed monotone in `h̄` for the
/// bisection only; what is reported holds regardless (the certificate is at that `h̄`).
pub fn max_loop_delay(sys: &System, settings: &SynthesisSettings, upper: f64, resolution: f64) -> Result<(Synthesis, LoopSearch)> {
    // the settings' own checks, once (a probe bypasses synthesize)
    synthesize_check(sys, settings)?;
    if !(upper.is_finite() && upper > 0.0) {
        return Err(Error::invalid("loop_delay_upper", &format!("must be finite and > 0, got {upper}")));
    }
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(Error::invalid("loop_delay_resolution", &format!("must be finite and > 0, got {resolution}")));
    }
    let start = Instant::now();
    let mut probes = Vec::new();
    let mut iterations = 0;
    // a probe: stage 1 over the δ scan, stopping at the first verified certificate
    let mut probe = |h: f64, probes: &mut Vec<(f64, bool)>| -> Result<bool> {
        let s = SynthesisSettings { loop_delay: Some(h), moderate_gain: false, ..settings.clone() };
        let mut ok = false;
        for &delta in &s.dd_deltas {
            let (md, vars, _) = build_model(sys, Method::DdLoop, delta, &s, false);
            let sol = md.solve(s.solver)?;
            iterations += sol.iterations;
            if !sol.status.is_solved() {
                continue;
            }
            if let Some(c) = candidate(Method::DdLoop, delta, &vars, &sol, None, &s) {
                if verify(sys, &c.cert, true).verified {
                    ok = true;
                    break;
                }
            }
        }
        probes.push((h, ok));
        Ok(ok)
    };
    let mut lo: Option<f64> = None;
    let mut hi: Option<f64> = None;
    // the smallest bound the class takes: 0, or `T + 2j` in the sampled class (`η = j`)
    let floor = settings.sampling.map_or(0.0, |sp| sp.period + 2.0 * sp.jitter);
    if floor > upper {
        return Err(Error::invalid("loop_delay_upper", &format!("must be at least period + 2 jitter = {floor} s in the sampled class, got {upper}")));
    }
    if probe(floor, &mut probes)? {
        lo = Some(floor);
        let mut d = 1e-3f64;
        loop {
            let h = (floor + d).min(upper);
            if probe(h, &mut probes)? {
                lo = Some(h);
                if h >= upper {
                    break;
                }
                d *= 2.0;
            } else {
                hi = Some(h);
                break;
            }
        }
        if let (Some(mut l), Some(mut u)) = (lo, hi) {
            while u - l > resolution {
                let mid = 0.5 * (l + u);
                if probe(mid, &mut probes)? {
                    l = mid;
                } else {
                    u = mid;
                }
            }
            lo = Some(l);
            hi = Some(u);
        }
    } else {
        hi = Some(floor);
    }
    let h = lo.unwrap_or(floor);
    let mut out = synthesize(sys, Method::DdLoop, &SynthesisSettings { loop_delay: Some(h), ..settings.clone() })?;
    out.iterations += iterations;
    out.solves.insert(
        0,
        format!(
            "dd-loop search: {} probes ({}), certified h = {}, first refused h = {}",
            probes.len(),
            probes.iter().map(|(h, ok)| format!("{h:.6}:{}", if *ok { "ok" } else { "no" })).collect::<Vec<_>>().join(" "),
            lo.map_or("none".into(), |v| format!("{v:.6}")),
            hi.map_or("none".into(), |v| format!("{v:.6}"))
        ),
    );
    out.solve_time_s = start.elapsed().as_secs_f64();
    Ok((out, LoopSearch { certified: lo, refused: hi, resolution, upper, probes }))
}
