//! The corrected methods `di`, `dd` and `dd-loop`: each point of the `δ` scan solved in two
//! stages (the moderate-gain stage first, feasibility only where it is needed), and the
//! candidates verified independently ([`crate::certificate`]) in order of their gain bound.

use nalgebra::DMatrix;

use super::lmis::{dd_lmi, dd_loop_lmi, di_lmi, sampled_loop_lmi, Vars};
use super::{describe, Method, Status, Synthesis, SynthesisSettings, DESIGN_FACTOR};
use crate::certificate::{verify, Certificate, LoopTerms, SampledTerms, Verification};
use crate::error::Result;
use crate::linalg::{norm2, spd_inverse};
use crate::lmi::{Expr, Model, SolveStatus, Solution, Var};
use crate::system::System;

/// A candidate certificate from one solve.
pub(super) struct Candidate {
    pub(super) cert: Certificate,
    H: DMatrix<f64>,
    dd: bool,
    /// From the moderate-gain stage.
    stage2: bool,
    kappa: f64,
    delta: f64,
    eta: f64,
}

pub(super) fn build_model(sys: &System, method: Method, delta: f64, settings: &SynthesisSettings, gain_stage: bool) -> (Model, Vars, Option<Var>) {
    let mut md = Model::new();
    let rel = settings.relative_margin * DESIGN_FACTOR;
    let (vars, lmi) = match method {
        Method::Dd => dd_lmi(sys, &mut md, delta, rel),
        Method::DdLoop => match settings.sampling {
            Some(sp) => sampled_loop_lmi(sys, &mut md, delta, settings.loop_delay.unwrap_or(0.0), sp, rel),
            None => dd_loop_lmi(sys, &mut md, delta, settings.loop_delay.unwrap_or(0.0), rel),
        },
        _ => di_lmi(sys, &mut md, rel, settings.margin),
    };
    md.neg_def(lmi, settings.margin);
    // a given gain: Y = F X, entry by entry (linear in X), so that F = Y X⁻¹ is that gain
    if let (Some(F), Some((X, _))) = (&settings.gain, &vars.extra) {
        let fx = X.expr().lmul(F);
        let y = vars.Y.expr();
        for i in 0..F.nrows() {
            for j in 0..F.ncols() {
                md.equal(y.entry(i, j) - fx.entry(i, j), 0.0);
            }
        }
    }
    // normalisation of the homogeneous LMI
    md.pos_def(vars.main.expr(), 1.0);
    if let Some((_, R)) = &vars.extra {
        md.pos_def(R.expr(), settings.margin);
        md.pos_def(vars.H.expr(), settings.margin);
    }
    if let Some((Sh, Rh, S12)) = &vars.loop_vars {
        md.pos_def(Sh.expr(), settings.margin);
        md.pos_def(Rh.expr(), settings.margin);
        // the reciprocally convex coupling [R̄_h, S̄12; S̄12ᵀ, R̄_h] ⪰ 0
        let (rh, s12) = (Rh.expr(), S12.expr());
        md.psd(Expr::sym_blocks(&[vec![Some(rh.clone()), Some(s12)], vec![None, Some(rh)]]));
    }
    if let Some(sv) = &vars.sampled {
        if let Some((S0, R0)) = &sv.S0 {
            md.pos_def(S0.expr(), settings.margin);
            md.pos_def(R0.expr(), settings.margin);
        }
        // the sawtooth's and the jitter's weights need only be semidefinite (V ≥ 0)
        md.psd(sv.W.expr());
        if let Some(Z) = &sv.Z {
            md.psd(Z.expr());
        }
    }
    let kappa = gain_stage.then(|| {
        let kappa = md.scalar("kappa");
        let (m, n) = (sys.ninputs(), sys.nstates());
        let y = vars.Y.expr();
        if m == 1 {
            // ‖Y‖ ≤ κ for a row Y: a second-order cone, the same set as the PSD block below
            md.norm_bound(kappa.expr(), (0..n).map(|j| y.entry(0, j)).collect());
        } else {
            let bound = Expr::sym_blocks(&[
                vec![Some(kappa.times_identity(m)), Some(y.clone())],
                vec![None, Some(kappa.times_identity(n))],
            ]);
            md.psd(bound);
        }
        md.minimize(kappa.expr());
        kappa
    });
    (md, vars, kappa)
}

fn sym_part(M: &DMatrix<f64>) -> DMatrix<f64> {
    (M + M.transpose()) * 0.5
}

pub(super) fn candidate(method: Method, delta: f64, vars: &Vars, sol: &Solution, kappa: Option<&Var>, settings: &SynthesisSettings) -> Option<Candidate> {
    let eta = sol.scalar(&vars.eta);
    let mu_a = vars.mu_a.as_ref().map_or(0.0, |v| sol.scalar(v));
    let mu_b = vars.mu_b.as_ref().map_or(0.0, |v| sol.scalar(v));
    let Y = sol.value(&vars.Y);
    let H = sol.value(&vars.H);
    let main = sol.value(&vars.main);
    let (cert, dd) = match (&vars.extra, method) {
        (Some((X, R)), Method::Dd | Method::DdLoop) => {
            let X = sol.value(X);
            let Xi = X.clone().try_inverse()?;
            let back = |M: DMatrix<f64>| Xi.transpose() * M * &Xi;
            let P = back(main.clone());
            let S = back(H.clone());
            let R = back(sol.value(R));
            let loop_terms = match &vars.loop_vars {
                Some((Sh, Rh, S12)) => Some(LoopTerms {
                    h: settings.loop_delay.unwrap_or(0.0),
                    S: sym_part(&back(sol.value(Sh))),
                    R: sym_part(&back(sol.value(Rh))),
                    S12: back(sol.value(S12)),
                    sampled: match (&vars.sampled, settings.sampling) {
                        (Some(sv), Some(sp)) => Some(SampledTerms {
                            sampling: sp,
                            S0: sv.S0.as_ref().map(|(S0, R0)| (sym_part(&back(sol.value(S0))), sym_part(&back(sol.value(R0))))),
                            W: sym_part(&back(sol.value(&sv.W))),
                            Z: sv.Z.as_ref().map(|Z| sym_part(&back(sol.value(Z))) / (sp.jitter * (sp.period + sp.jitter))),
                        }),
                        _ => None,
                    },
                }),
                None => None,
            };
            (
                Certificate {
                    // a given gain is the one verified (Y X⁻¹ is it to the solver's accuracy)
                    F: settings.gain.clone().unwrap_or_else(|| &Y * &Xi),
                    P: sym_part(&P),
                    P1: sym_part(&S),
                    R: Some(sym_part(&R)),
                    P2: Some(Xi),
                    delta,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                    loop_terms,
                    margin: settings.relative_margin,
                },
                true,
            )
        }
        _ => {
            let P = spd_inverse(&main)?;
            let P1 = &P * &H * &P;
            (
                Certificate {
                    F: &Y * &P,
                    P1: sym_part(&P1),
                    P,
                    R: None,
                    P2: None,
                    delta: 0.0,
                    epsilon: 1.0 / eta,
                    mu_a,
                    mu_b,
                    loop_terms: None,
                    margin: settings.relative_margin,
                },
                false,
            )
        }
    };
    if !cert.F.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Candidate {
        kappa: kappa.map_or(norm2(&Y), |k| sol.scalar(k)),
        stage2: kappa.is_some(),
        cert,
        H,
        dd,
        delta,
        eta,
    })
}

pub(super) fn corrected(sys: &System, method: Method, settings: &SynthesisSettings, out: &mut Synthesis) -> Result<()> {
    let scan = matches!(method, Method::Dd | Method::DdLoop);
    let deltas: Vec<f64> = if scan { settings.dd_deltas.clone() } else { vec![0.0] };
    // every solved stage gives a candidate; they are verified in order of gain bound κ
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut any_inaccurate = false;
    let mut reduced = 0;
    // With the moderate-gain stage, it is solved first: its constraints are stage 1's plus
    // `[κI, Y; Yᵀ, κI] ⪰ 0`, which any `Y` meets for a large enough `κ`, so it is feasible
    // exactly when stage 1 is, and its optimum has the smallest gain bound of every point stage 1
    // could return (`κ₂ ≤ ‖Y₁‖`). Stage 1 is solved only where it could still matter: for a `δ`
    // whose stage 2 did not conclude, or whose stage-2 candidate failed verification (it is then
    // verified in its place in the order of `κ`). So the certificate chosen is the one the eager
    // order (stage 1, then stage 2, for every `δ`) chose, with one solve per `δ` when stage 2
    // verifies.
    let mut pending: Vec<(f64, String)> = Vec::new(); // δ whose stage 1 is still unsolved
    let stage1 = |delta: f64, tag: &str, out: &mut Synthesis, any_inaccurate: &mut bool, reduced: &mut usize| -> Result<Option<Candidate>> {
        let (md, vars, _) = build_model(sys, method, delta, settings, false);
        let sol = md.solve(settings.solver)?;
        out.iterations += sol.iterations;
        out.solves.push(format!("{} stage 1{tag}: {}", method.name(), describe(&sol)));
        if sol.status.is_infeasible() {
            *reduced += usize::from(sol.status == SolveStatus::AlmostInfeasible);
            return Ok(None);
        }
        if !sol.status.is_solved() {
            *any_inaccurate = true;
            return Ok(None);
        }
        Ok(candidate(method, delta, &vars, &sol, None, settings))
    };
    for &delta in &deltas {
        let tag = if scan { format!(" delta={delta}") } else { String::new() };
        if !settings.moderate_gain || settings.gain.is_some() {
            candidates.extend(stage1(delta, &tag, out, &mut any_inaccurate, &mut reduced)?);
            continue;
        }
        // stage 2: moderate gain (feasible exactly when stage 1 is)
        let (md2, vars2, kappa) = build_model(sys, method, delta, settings, true);
        let sol2 = md2.solve(settings.solver)?;
        out.iterations += sol2.iterations;
        out.solves.push(format!("{} stage 2{tag}: {}", method.name(), describe(&sol2)));
        if sol2.status.is_infeasible() {
            reduced += usize::from(sol2.status == SolveStatus::AlmostInfeasible);
            continue;
        }
        match sol2.status.is_solved().then(|| candidate(method, delta, &vars2, &sol2, kappa.as_ref(), settings)).flatten() {
            Some(c) => {
                candidates.push(c);
                pending.push((delta, tag));
            }
            // no stage-2 candidate: stage 1 decides this δ, as before
            None => candidates.extend(stage1(delta, &tag, out, &mut any_inaccurate, &mut reduced)?),
        }
    }
    candidates.sort_by(|a, b| a.kappa.total_cmp(&b.kappa));
    let mut chosen: Option<(Candidate, Verification)> = None;
    let mut queue: std::collections::VecDeque<Candidate> = candidates.into();
    while let Some(c) = queue.pop_front() {
        let v = verify(sys, &c.cert, c.dd);
        let ok = v.verified;
        let failed_stage2 = !ok && c.stage2;
        let delta = c.delta;
        if chosen.is_none() || ok {
            chosen = Some((c, v));
        }
        if ok {
            break;
        }
        if failed_stage2 {
            // its stage 1, solved now, in its place by κ (never below this one: κ₂ ≤ ‖Y₁‖)
            if let Some(i) = pending.iter().position(|(d, _)| *d == delta) {
                let (d, tag) = pending.remove(i);
                if let Some(c1) = stage1(d, &tag, out, &mut any_inaccurate, &mut reduced)? {
                    let at = queue.iter().position(|q| q.kappa > c1.kappa).unwrap_or(queue.len());
                    queue.insert(at, c1);
                }
            }
        }
    }
    let label = match method {
        Method::Dd => "delay-dependent descriptor LMI".to_string(),
        Method::DdLoop => match settings.sampling {
            Some(sp) => format!(
                "sampled loop-delay descriptor LMI (samples at most {} s apart, jitter {} s, latency {} s, h <= {} s)",
                sp.period,
                sp.jitter,
                sp.latency(settings.loop_delay.unwrap_or(0.0)),
                settings.loop_delay.unwrap_or(0.0)
            ),
            None => format!("loop-delay descriptor LMI (h <= {} s)", settings.loop_delay.unwrap_or(0.0)),
        },
        _ => "corrected delay-independent LMI".to_string(),
    };
    match chosen {
        Some((c, v)) => {
            out.status = if v.verified { Status::Feasible } else { Status::Inaccurate };
            out.reason = if v.verified {
                format!(
                    "{label} solved and verified in x coordinates with relative margin {:.3e} >= the stated {:.1e} (largest LMI eigenvalue {:.3e}, spectral abscissa {:.4}); |F| = {:.4}",
                    v.achieved_margin,
                    v.margin,
                    v.lmi_max_eig,
                    v.spectral_abscissa,
                    norm2(&c.cert.F)
                )
            } else {
                format!("{label}: the solver's solution failed verification: {}", v.failures.join("; "))
            };
            out.multipliers.insert("eta".into(), c.eta);
            out.multipliers.insert("epsilon".into(), c.cert.epsilon);
            if sys.uncertainty.has_a() {
                out.multipliers.insert("mu_a".into(), c.cert.mu_a);
            }
            if sys.uncertainty.has_b() {
                out.multipliers.insert("mu_b".into(), c.cert.mu_b);
            }
            out.multipliers.insert("kappa".into(), c.kappa);
            if scan {
                out.multipliers.insert("delta".into(), c.delta);
            }
            if v.verified {
                out.F = Some(c.cert.F.clone());
                out.P = Some(c.cert.P.clone());
                out.P1 = Some(c.cert.P1.clone());
                out.H = Some(c.H.clone());
                out.R = c.cert.R.clone();
            }
            out.verification = Some(v);
        }
        None => {
            out.status = if any_inaccurate { Status::Inaccurate } else { Status::Infeasible };
            out.reason = if any_inaccurate {
                format!("{label}: the solver did not reach a conclusion ({})", out.solves.join("; "))
            } else {
                format!(
                    "{label} is infeasible: the solver returned a certificate of primal infeasibility{}{} (margin {}, relative margin {})",
                    if scan { format!(" for every delta in {:?}", deltas) } else { String::new() },
                    if reduced > 0 { format!(", {reduced} of {} at reduced accuracy", deltas.len()) } else { String::new() },
                    settings.margin,
                    settings.relative_margin
                )
            };
        }
    }
    Ok(())
}
