//! The matrix `Ψ` of the loop's LMI (`docs/loop-analysis.md`), from the loop and the unknowns:
//! variables in the solve of [`certify`](super::certify), constants in its verification
//! ([`verify`](super::verify)). The blocks of `ξ` are laid out by [`Layout`]; an interval delay
//! starts at an [`Anchor`].

use nalgebra::DMatrix;

use super::Loop;
use crate::lmi::Expr;

/// Where the interval `[h̲ⱼ, h̄ⱼ]` of delay `j` starts: at `z` (`h̲ⱼ = 0`), at the plant's `z_τ`
/// (`h̲ⱼ = τ`), or at a block `z(t − h̲ⱼ)` of its own, with a segment `[t − h̲ⱼ, t]` of its own in
/// the functional (`Own(i)`: the `i`-th such block).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Anchor {
    Now,
    Tau,
    Own(usize),
}

fn anchors(lp: &Loop) -> Vec<Anchor> {
    let mut own = 0;
    lp.delayed
        .iter()
        .map(|d| {
            if d.lower == 0.0 {
                Anchor::Now
            } else if (d.lower - lp.tau).abs() <= 1e-12 * lp.tau.max(1.0) {
                Anchor::Tau
            } else {
                own += 1;
                Anchor::Own(own - 1)
            }
        })
        .collect()
}

/// The lower ends `h̲ⱼ` of the delays with a block of their own, in order.
pub(super) fn own_anchors(lp: &Loop) -> Vec<f64> {
    anchors(lp).iter().zip(&lp.delayed).filter(|(a, _)| matches!(a, Anchor::Own(_))).map(|(_, d)| d.lower).collect()
}

/// The sawtooth delays of the loop (the sampled class, [`super::Delayed::period`] `> 0`), in
/// order: each has a weight `Wₛ` of its own.
pub(super) fn sawtooth_delays(lp: &Loop) -> Vec<usize> {
    lp.delayed.iter().enumerate().filter(|(_, d)| d.period > 0.0).map(|(j, _)| j).collect()
}

/// The sawtooth delays applied late ([`super::Delayed::jitter`] `> 0`), in order: each has an
/// error block `eₛ` in `ξ`.
pub(super) fn late_delays(lp: &Loop) -> Vec<usize> {
    lp.delayed.iter().enumerate().filter(|(_, d)| d.jitter > 0.0).map(|(j, _)| j).collect()
}

/// The block layout of `ξ`: `[z, ż, z_τ, (z(t − h̲ₐ))ₐ, (z_hⱼ, z_h̄ⱼ)ⱼ, (ν₁, ν₂)_w, (eₛ)ₛ]`, then
/// `ψ`, `w`, the uncertainty's rows.
pub(super) struct Layout {
    own: usize,
    delays: usize,
    /// The delays of the order-1 (Wirtinger) terms, in order (empty at order 0).
    pub(super) wirt: Vec<usize>,
    /// The late sawtooth delays ([`late_delays`]), in order.
    pub(super) late: Vec<usize>,
}

/// The delays that take the order-1 (Wirtinger) bound at `order` 1: those that start at 0 (an
/// interval delay keeps Jensen's on its segment, a late sawtooth its three-part bound).
pub(super) fn wirtinger_delays(lp: &Loop, order: usize) -> Vec<usize> {
    if order == 0 {
        return Vec::new();
    }
    anchors(lp).iter().enumerate().filter(|&(j, a)| *a == Anchor::Now && lp.delayed[j].jitter == 0.0).map(|(j, _)| j).collect()
}

impl Layout {
    pub(super) fn of(lp: &Loop, order: usize) -> Self {
        Layout { own: own_anchors(lp).len(), delays: lp.delayed.len(), wirt: wirtinger_delays(lp, order), late: late_delays(lp) }
    }
    /// The block of the error `eₛ = z(tₖ) − z(sₖ)` of delay `j`'s late sample (`None`: on time).
    fn error(&self, j: usize) -> Option<usize> {
        self.late.iter().position(|&x| x == j).map(|s| 3 + self.own + 2 * self.delays + 2 * self.wirt.len() + s)
    }
    /// The blocks `(ν₁, ν₂)` of the `w`-th order-1 term: the means of `z` over `[t − h, t]` and
    /// `[t − h̄, t − h]`.
    fn means(&self, w: usize) -> (usize, usize) {
        let b = 3 + self.own + 2 * self.delays + 2 * w;
        (b, b + 1)
    }
    fn anchor(&self, a: usize) -> usize {
        3 + a
    }
    /// The block of `z(t − h̲ⱼ)`, where a delay's interval starts: `z`, the plant's `z_τ` or the
    /// anchor's own block.
    fn start(&self, anchor: Anchor) -> usize {
        match anchor {
            Anchor::Now => 0,
            Anchor::Tau => 2,
            Anchor::Own(a) => self.anchor(a),
        }
    }
    fn delay(&self, j: usize) -> usize {
        3 + self.own + 2 * j
    }
    /// State-sized blocks.
    pub(super) fn states(&self, lp: &Loop) -> usize {
        3 + self.own + 2 * lp.delayed.len() + 2 * self.wirt.len() + self.late.len()
    }
}

/// The unknowns of the LMI, as expressions (variables in the solve, constants in
/// [`verify`](super::verify)).
pub(super) struct Unknowns {
    pub(super) P: Expr,
    pub(super) S: Expr,
    pub(super) R: Expr,
    pub(super) terms: Vec<(Expr, Expr, Expr)>,
    /// `(Sₐ, Rₐ)` of each own anchor's segment.
    pub(super) anchors: Vec<(Expr, Expr)>,
    pub(super) P2: Expr,
    pub(super) P3: Expr,
    pub(super) eps: Expr,
    pub(super) nu: Vec<Expr>,
    pub(super) gamma: Vec<Expr>,
    /// The order-1 terms (None at order 0).
    pub(super) order1: Option<Order1>,
    /// `Wₛ ⪰ 0` of each sawtooth delay ([`sawtooth_delays`]), the weight of its sampled-data term.
    pub(super) W: Vec<Expr>,
}

/// The order-1 (Wirtinger) part of the functional: `ζ = (z, y₁, …, y_m)`, `y_w = ∫_{t−h̄_w}^t z`
/// for each delay that starts at 0, `V ∋ ζᵀ P̂ ζ` with `P̂ = [P, Q; Qᵀ, U]`, and the reciprocally
/// convex coupling `X_w` (2n × 2n) of `R̃_w = diag(R_w, 3R_w)` on each such delay.
pub(super) struct Order1 {
    /// `Q_w` (n × n), the coupling of `z` and `y_w`.
    pub(super) Q: Vec<Expr>,
    /// `U_{wk}` for `w ≤ k` (row `w` holds `k = w, w + 1, …`).
    pub(super) U: Vec<Vec<Expr>>,
    /// `X_w`, 2n × 2n.
    pub(super) X: Vec<Expr>,
}

impl Order1 {
    /// `U_{wk}` for any `w, k`.
    pub(super) fn u(&self, w: usize, k: usize) -> Expr {
        if w <= k { self.U[w][k - w].clone() } else { self.U[k][w - k].t() }
    }

    /// `P̂ = [P, Q; Qᵀ, U]`.
    pub(super) fn augmented(&self, P: &Expr) -> Expr {
        let m = self.Q.len();
        let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; m + 1]; m + 1];
        rows[0][0] = Some(P.clone());
        for w in 0..m {
            rows[0][w + 1] = Some(self.Q[w].clone());
            for k in w..m {
                rows[w + 1][k + 1] = Some(self.u(w, k));
            }
        }
        Expr::sym_blocks(&rows)
    }

    /// The coupling `[R̃, X; Xᵀ, R̃]` (4n × 4n), `R̃ = diag(R, 3R)`.
    pub(super) fn coupling(R: &Expr, X: &Expr, n: usize) -> Expr {
        let z = Expr::zeros(n, n);
        let (x11, x12, x21, x22) = (quarter(X, n, 0, 0), quarter(X, n, 0, 1), quarter(X, n, 1, 0), quarter(X, n, 1, 1));
        Expr::sym_blocks(&[
            vec![Some(R.clone()), Some(z.clone()), Some(x11), Some(x12)],
            vec![None, Some(R.clone() * 3.0), Some(x21), Some(x22)],
            vec![None, None, Some(R.clone()), Some(z)],
            vec![None, None, None, Some(R.clone() * 3.0)],
        ])
    }
}

/// The block `(a, b)` (n × n) of a 2n × 2n expression.
fn quarter(X: &Expr, n: usize, a: usize, b: usize) -> Expr {
    let sel = |i: usize| {
        let mut M = DMatrix::zeros(2 * n, n);
        M.view_mut((i * n, 0), (n, n)).fill_with_identity();
        M
    };
    X.lmul(&sel(a).transpose()).rmul(&sel(b))
}

/// `Ψ` of `docs/loop-analysis.md` on `ξ = [z, ż, z_τ, (z(t − h̲ₐ))ₐ, (z_hⱼ, z_h̄ⱼ)ⱼ, (ν₁, ν₂)_w, (eₛ)ₛ, ψ, (wᵢ)ᵢ]`
/// followed by the Schur rows of the uncertainty, plus `rel · D` (`D = diag(P, …, P, εI, γᵢI)` on
/// the blocks before the Schur rows). With the order-1 terms, `ξ` also holds `(ν₁, ν₂)` of each
/// delay from 0 (after the delays' blocks) and `vertex` gives the delay `h_w ∈ {0, h̄_w}` of each
/// (`Ψ` is affine in each `h_w`: its vertices cover every `h(t)`); at order 0 `vertex` is empty.
pub(super) fn psi(lp: &Loop, alpha: f64, rel: f64, u: &Unknowns, vertex: &[f64]) -> Expr {
    let n = lp.n();
    let lay = Layout::of(lp, if u.order1.is_some() { 1 } else { 0 });
    debug_assert_eq!(vertex.len(), lay.wirt.len());
    let q = lp.G.ncols();
    let nb = lay.states(lp);
    let k_psi = nb;
    let k_w = nb + 1;
    let k_u = k_w + lp.disturbances.len();
    let k = k_u + lp.uncertain.len();
    let mut rows: Vec<Vec<Option<Expr>>> = vec![vec![None; k]; k];
    // block (a, b) += e (its transpose at (b, a) when a > b)
    let add = |rows: &mut Vec<Vec<Option<Expr>>>, a: usize, b: usize, e: Expr| {
        let (a, b, e) = if a <= b { (a, b, e) } else { (b, a, e.t()) };
        rows[a][b] = Some(match rows[a][b].take() { Some(x) => x + e, None => e });
    };
    // the quadratic form c · aᵀ M b (a, b linear combinations of blocks of ξ) into Ψ
    let form = |rows: &mut Vec<Vec<Option<Expr>>>, a: &[(usize, f64)], b: &[(usize, f64)], M: &Expr, c: f64| {
        for &(i, ci) in a {
            for &(k, ck) in b {
                let t = c * ci * ck;
                if i == k { add(rows, i, i, M.sym2() * (0.5 * t)) } else { add(rows, i, k, M.clone() * (0.5 * t)) }
            }
        }
    };
    let (P, S, R, P2, P3) = (&u.P, &u.S, &u.R, &u.P2, &u.P3);
    let p2t = P2.t();
    let p3t = P3.t();
    add(&mut rows, 0, 0, p2t.rmul(&lp.A).sym2() + P.clone() * (2.0 * alpha)
        + u.eps.times_identity_expr(n, &(lp.L.transpose() * &lp.L)));
    add(&mut rows, 1, 1, -P3.sym2());
    add(&mut rows, 0, 1, P.clone() - p2t.clone() + P3.lmul(&lp.A.transpose()));
    add(&mut rows, 0, 2, p2t.rmul(&lp.A1));
    add(&mut rows, 1, 2, p3t.rmul(&lp.A1));
    // the constant delays, τ and the own anchors' h̲ₐ, in increasing order c₁ ≤ c₂ ≤ …: a chain
    // of segments [t − cᵢ, t − cᵢ₋₁] (c₀ = 0), each with its own (Sᵢ, Rᵢ) and Jensen's bound, so
    // that nearby delays (an observer's model delay beside the plant's τ) stay close in the
    // certificate; the plant's segment is (S, R), an own anchor's (Sₐ, Rₐ)
    let mut points: Vec<(f64, usize, &Expr, &Expr)> = vec![(lp.tau, 2, S, R)];
    points.extend(own_anchors(lp).into_iter().enumerate().map(|(a, c)| (c, lay.anchor(a), &u.anchors[a].0, &u.anchors[a].1)));
    points.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    let (mut c0, mut b0) = (0.0, 0);
    for (c, b, Sc, Rc) in points {
        let (etop, ebot) = ((-2.0 * alpha * c0).exp(), (-2.0 * alpha * c).exp());
        add(&mut rows, b0, b0, Sc.clone() * etop - Rc.clone() * ebot);
        add(&mut rows, b0, b, Rc.clone() * ebot);
        add(&mut rows, b, b, -(Sc.clone() + Rc.clone()) * ebot);
        add(&mut rows, 1, 1, Rc.clone() * ((c - c0) * (c - c0)));
        (c0, b0) = (c, b);
    }
    for ((j, d), anchor) in lp.delayed.iter().enumerate().zip(anchors(lp)) {
        let (Sj, Rj, S12) = &u.terms[j];
        // the segment [t − h̄ⱼ, t − h̲ⱼ], its top z(t − h̲ⱼ) the anchor's block
        let top = lay.start(anchor);
        let etop = (-2.0 * alpha * d.lower).exp();
        let ej = (-2.0 * alpha * d.h).exp();
        let width = d.h - d.lower;
        let (ih, ib) = (lay.delay(j), lay.delay(j) + 1);
        add(&mut rows, 0, ih, p2t.rmul(&d.A));
        add(&mut rows, 1, ih, p3t.rmul(&d.A));
        if let Some(ie) = lay.error(j) {
            // a late sample: the term is Aⱼ z(tₖ) = Aⱼ (z_h + e)
            add(&mut rows, 0, ie, p2t.rmul(&d.A));
            add(&mut rows, 1, ie, p3t.rmul(&d.A));
        }
        add(&mut rows, 1, 1, Rj.clone() * (width * width));
        if let (Some(o1), Some(w)) = (&u.order1, lay.wirt.iter().position(|&x| x == j)) {
            // Wirtinger's inequality on both parts of [t − h̄, t] and the reciprocally convex bound:
            // −h̄ ∫ żᵀRż ≤ −e ωᵀ [R̃, X; Xᵀ, R̃] ω, ω = (z − z_h, z + z_h − 2ν₁, z_h − z_h̄, z_h + z_h̄ − 2ν₂)
            let (n1, n2) = lay.means(w);
            add(&mut rows, 0, 0, Sj.clone());
            add(&mut rows, ib, ib, -Sj.clone() * ej);
            let omega: [Vec<(usize, f64)>; 4] = [
                vec![(0, 1.0), (ih, -1.0)],
                vec![(0, 1.0), (ih, 1.0), (n1, -2.0)],
                vec![(ih, 1.0), (ib, -1.0)],
                vec![(ih, 1.0), (ib, 1.0), (n2, -2.0)],
            ];
            let C = Order1::coupling(Rj, &o1.X[w], n);
            let sel = |p: usize| {
                let mut M = DMatrix::zeros(4 * n, n);
                M.view_mut((p * n, 0), (n, n)).fill_with_identity();
                M
            };
            for (p, rp) in omega.iter().enumerate() {
                for (q, rq) in omega.iter().enumerate() {
                    let Cpq = C.lmul(&sel(p).transpose()).rmul(&sel(q)) * (-ej);
                    for &(a, ca) in rp {
                        for &(b, cb) in rq {
                            let t = Cpq.clone() * (ca * cb);
                            if a == b { add(&mut rows, a, a, t) } else { add(&mut rows, a, b, t * 0.5) }
                        }
                    }
                }
            }
            continue;
        }
        if let Some(ie) = lay.error(j) {
            // a late sample (the sampled class with jitter): [t − h̄, t − h̲] splits at the
            // sample tₖ = t − h_g (z_g = z_h + e) and at sₖ = t − h into three parts, the middle
            // [tₖ, sₖ] at most j of the width w = h̄ − h̲ long: Jensen's on it gives
            // (w/j) eᵀRe, and the reciprocally convex bound the other two,
            // −w ∫ żᵀRż ≤ −a₁ᵀRa₁ − a₃ᵀRa₃ − 2a₁ᵀS12a₃ − (w/j) eᵀRe,
            // a₁ = z_h̲ − z_h, a₃ = z_h + e − z_h̄
            add(&mut rows, top, top, Sj.clone() * etop);
            add(&mut rows, ib, ib, -Sj.clone() * ej);
            let a1 = [(top, 1.0), (ih, -1.0)];
            let a3 = [(ih, 1.0), (ie, 1.0), (ib, -1.0)];
            let ae = [(ie, 1.0)];
            form(&mut rows, &a1, &a1, Rj, -ej);
            form(&mut rows, &a3, &a3, Rj, -ej);
            form(&mut rows, &a1, &a3, S12, -2.0 * ej);
            form(&mut rows, &ae, &ae, Rj, -ej * width / d.jitter);
            continue;
        }
        add(&mut rows, top, top, Sj.clone() * etop - Rj.clone() * ej);
        add(&mut rows, top, ih, (Rj.clone() - S12.clone()) * ej);
        add(&mut rows, top, ib, S12.clone() * ej);
        add(&mut rows, ih, ih, (S12.sym2() - Rj.clone() * 2.0) * ej);
        add(&mut rows, ih, ib, (Rj.clone() - S12.clone()) * ej);
        add(&mut rows, ib, ib, -(Sj.clone() + Rj.clone()) * ej);
    }
    // the sampled class (docs/loop-analysis.md, the sawtooth): on a delay hⱼ(t) = t − tₖ held
    // from tₖ + h̲ⱼ,
    // the term T² ∫_{t−h̲}^t żᵀWż + T² ∫_{tₖ+h̲}^t ż(s−h̲)ᵀWż(s−h̲) − (π²/4) ∫_{tₖ+h̲}^t (z(s−h̲) − zₖ)ᵀW(…),
    // each integral weighed by the decay, is ≥ 0 by Wirtinger's inequality (z(s − h̲) − zₖ
    // vanishes at s = tₖ + h̲, the interval is at most T long), restarts at 0 at each jump, and
    // adds T² żᵀWż − (π²/4) e^{−2α(h̲+T)} (z_h̲ − z_h)ᵀW(z_h̲ − z_h) to V̇ + 2αV (T the longest
    // hold, the period field: T + j for a late sawtooth, read from sₖ = tₖ + δₖ, zₖ = z(sₖ) = z_h)
    let starts = anchors(lp);
    for (s, j) in sawtooth_delays(lp).into_iter().enumerate() {
        let d = &lp.delayed[j];
        let top = lay.start(starts[j]);
        let ih = lay.delay(j);
        let W = &u.W[s];
        let c = std::f64::consts::PI * std::f64::consts::PI / 4.0 * (-2.0 * alpha * (d.lower + d.period)).exp();
        add(&mut rows, 1, 1, W.clone() * (d.period * d.period));
        add(&mut rows, top, top, -W.clone() * c);
        add(&mut rows, top, ih, W.clone() * c);
        add(&mut rows, ih, ih, -W.clone() * c);
    }
    // the order-1 part of 2ζᵀP̂ζ̇ (the 2zᵀPż of P̂'s first block is above): ζ = (z, y_w),
    // ζ̇ = (ż, z − z_h̄_w), y_w = h_w ν₁ + (h̄_w − h_w) ν₂
    if let Some(o1) = &u.order1 {
        let zb = |w: usize| lay.delay(lay.wirt[w]) + 1;
        let coef = |w: usize| {
            let (n1, n2) = lay.means(w);
            let hb = lp.delayed[lay.wirt[w]].h;
            [(n1, vertex[w]), (n2, hb - vertex[w])]
        };
        for w in 0..lay.wirt.len() {
            let Q = &o1.Q[w];
            add(&mut rows, 0, 0, Q.sym2());
            add(&mut rows, 0, zb(w), -Q.clone());
            for (b, c) in coef(w) {
                add(&mut rows, b, 1, Q.t() * c);
                for k in 0..lay.wirt.len() {
                    let Uwk = o1.u(w, k);
                    add(&mut rows, b, 0, Uwk.clone() * c);
                    add(&mut rows, b, zb(k), -Uwk * c);
                }
            }
        }
    }
    rows[0][k_psi] = Some(p2t.rmul(&lp.G));
    rows[1][k_psi] = Some(p3t.rmul(&lp.G));
    rows[k_psi][k_psi] = Some(u.eps.times_identity_expr(q, &DMatrix::identity(q, q)) * (rel - 1.0));
    for (i, w) in lp.disturbances.iter().enumerate() {
        let mi = w.B.ncols();
        rows[0][k_w + i] = Some(p2t.rmul(&w.B));
        rows[1][k_w + i] = Some(p3t.rmul(&w.B));
        rows[k_w + i][k_w + i] = Some(u.gamma[i].times_identity_expr(mi, &DMatrix::identity(mi, mi)) * (rel - 1.0));
    }
    // uncertainty: ν Eᵀ E on the ξ blocks it acts on, the Schur row [Dᵀ P2, Dᵀ P3, 0, …] with −ν I
    for (c, un) in lp.uncertain.iter().enumerate() {
        let r = un.D.ncols();
        // (on a late sample's delay, E acts on z(tₖ) = z_h + e: on both blocks)
        let blocks: Vec<(usize, &DMatrix<f64>)> = un.E.iter().enumerate()
            .filter_map(|(j, E)| E.as_ref().map(|E| (j, E)))
            .flat_map(|(j, E)| {
                let at = if j == 0 { vec![0] } else { std::iter::once(lay.delay(j - 1)).chain(lay.error(j - 1)).collect() };
                at.into_iter().map(move |b| (b, E))
            })
            .collect();
        for &(a, Ea) in &blocks {
            for &(b, Eb) in &blocks {
                if a <= b {
                    add(&mut rows, a, b, u.nu[c].times_identity_expr(n, &(Ea.transpose() * Eb)));
                }
            }
        }
        let kk = k_u + c;
        rows[0][kk] = Some(p2t.rmul(&un.D));
        rows[1][kk] = Some(p3t.rmul(&un.D));
        rows[kk][kk] = Some(u.nu[c].times_identity_expr(r, &DMatrix::identity(r, r)) * (rel - 1.0));
    }
    // the stated margin on every state-sized block (the z_h̄ⱼ blocks and all others alike)
    for i in 0..nb {
        add(&mut rows, i, i, P.clone() * rel);
    }
    Expr::sym_blocks(&rows)
}

trait ScalarTimes {
    fn times_identity_expr(&self, n: usize, M: &DMatrix<f64>) -> Expr;
}

impl ScalarTimes for Expr {
    /// A 1 × 1 expression `s` times the constant matrix `M` (`n` the side of `M`).
    fn times_identity_expr(&self, n: usize, M: &DMatrix<f64>) -> Expr {
        debug_assert_eq!(self.shape(), (1, 1));
        debug_assert_eq!(M.nrows(), n);
        Expr::scalar_times(self, M)
    }
}
