//! Rosenbrock-W 3(2), Rang & Angermann's ROS34PW2 (BIT 45, 2005), with a lagged
//! finite-difference Jacobian: linearly implicit, so the magnets' fast control modes do not
//! bound the step.

// Index loops over the stage tables read as the method's formulas do.
#![allow(clippy::needless_range_loop)]

use crate::solver::{
    begin, bs3_attempt, check_step, emit_hermite, scaled_error, Bs3Stages, Integrated, Method,
    SolverError, SolverStats, StartFrom, StepControl, Tolerances, Verdict, BS_BETA,
};
use crate::sparse_lu::{fill_reducing_order, Factorised};

const S: usize = 4;
const GAMMA: f64 = 4.358_665_215_084_59e-1;
const A: [[f64; S]; S] = [
    [0.0, 0.0, 0.0, 0.0],
    [8.717_330_430_169_18e-1, 0.0, 0.0, 0.0],
    [
        8.445_706_001_536_942e-1,
        -1.129_906_423_648_418_5e-1,
        0.0,
        0.0,
    ],
    [0.0, 0.0, 1.0, 0.0],
];
const G: [[f64; S]; S] = [
    [GAMMA, 0.0, 0.0, 0.0],
    [-8.717_330_430_169_18e-1, GAMMA, 0.0, 0.0],
    [
        -9.033_805_701_304_408e-1,
        5.418_067_238_809_533e-2,
        GAMMA,
        0.0,
    ],
    [
        2.421_238_070_609_535e-1,
        -1.223_250_583_904_514_7,
        5.452_602_553_351_021e-1,
        GAMMA,
    ],
];
const B: [f64; S] = [
    2.421_238_070_609_535e-1,
    -1.223_250_583_904_514_7,
    1.545_260_255_335_102,
    GAMMA,
];
const B2: [f64; S] = [
    3.781_090_314_581_937e-1,
    -9.604_229_221_242_318e-2,
    0.5,
    2.179_332_607_542_295e-1,
];
/// Dense output: y(t + θh) = y + Σ_i (Σ_p BI[i][p] θ^(p+1)) k_i.
const BI: [[f64; 3]; S] = [
    [
        1.056_429_845_579_409_4,
        -1.386_488_269_975_957_3,
        0.572_182_231_457_501_6,
    ],
    [
        2.296_429_974_281_067,
        -8.262_611_700_275_677,
        4.742_931_142_090_097,
    ],
    [
        -1.307_599_564_525_376,
        7.250_979_895_056_055,
        -4.398_120_075_195_578,
    ],
    [
        -1.045_260_255_335_102,
        2.398_120_075_195_581,
        -0.916_993_298_352_019_9,
    ],
];

/// The tables in the transformed stage variables u_i = Σ_j Γ_ij k_j, which need no
/// Jacobian-vector products (Hairer & Wanner II, IV.7).
struct Tables {
    a: [[f64; S]; S],
    c: [[f64; S]; S],
    m: [f64; S],
    e: [f64; S],
    dense: [[f64; 3]; S],
    alpha: [f64; S],
    gsum: [f64; S],
}

fn tables() -> Tables {
    let mut gi = [[0.0; S]; S];
    for i in 0..S {
        gi[i][i] = 1.0 / G[i][i];
        for j in 0..i {
            let mut s = 0.0;
            for k in j..i {
                s += G[i][k] * gi[k][j];
            }
            gi[i][j] = -s / G[i][i];
        }
    }
    let mut t = Tables {
        a: [[0.0; S]; S],
        c: [[0.0; S]; S],
        m: [0.0; S],
        e: [0.0; S],
        dense: [[0.0; 3]; S],
        alpha: [0.0; S],
        gsum: [0.0; S],
    };
    for i in 0..S {
        for j in 0..S {
            for k in 0..S {
                t.a[i][j] += A[i][k] * gi[k][j];
            }
            if j < i {
                t.c[i][j] = -gi[i][j];
            }
            t.m[j] += B[i] * gi[i][j];
            t.e[j] += (B[i] - B2[i]) * gi[i][j];
            for p in 0..3 {
                t.dense[j][p] += BI[i][p] * gi[i][j];
            }
        }
        t.alpha[i] = A[i].iter().sum();
        t.gsum[i] = G[i].iter().sum();
    }
    t
}

/// Seconds of simulated time a Jacobian is kept: the system changes slowly (speed, curvature,
/// gaps within millimetres) and a W-method keeps its order with any Jacobian, so an older one
/// costs only stability margin. 5 s took the fewest right-hand sides of those tried on the
/// bench's run (benches/README, 2026-12-24).
const JACOBIAN_AGE_S: f64 = 5.0;

/// A rejection on a Jacobian younger than this (s) is the rejections' of a clamp chattering,
/// not staleness: measured 2026-12-24 against 0, 0.25, 3 s and never (benches/README).
const REJECTED_YOUNG_S: f64 = 1.0;

/// The factorisation is kept while the controller's next step lies within [0.9, 2) of the
/// current one: refactorising costs about three steps, a step held 10 % short far less.
const KEEP_STEP: (f64, f64) = (0.9, 2.0);

/// What a pause keeps beyond the explicit pairs' state: the Jacobian in use and when it was
/// taken, so a resumed run steps as the uninterrupted one would.
#[derive(Clone, Debug)]
pub(crate) struct Lagged {
    jac: Vec<f64>,
    /// The system's mode (which magnet ends touch, which controllers are at their limit, which
    /// coils are held at zero current) where the Jacobian was taken, and at the current step's
    /// start: a change of mode changes the Jacobian at once (a contact spring of 5e7 N/m
    /// appears, a held coil's row drops its coupling), and a W-method stepping with another
    /// mode's Jacobian is unstable where its error estimate can still pass (benches/README,
    /// 2026-12-24: 0.4 mm off through a coil's stay at zero current).
    mode: u128,
    mode_now: u128,
    /// Evaluations spent on explicit steps since the mode last changed (or a linearly implicit
    /// attempt crossed a switch). A new mode's Jacobian is taken only once they reach its
    /// cost: renting until the rent paid equals the price (at most twice the cost of the best
    /// choice made knowing when the mode changes next), so a switch that chatters (a magnet
    /// end touching and leaving its skid) does not cost a Jacobian at each change.
    rent: usize,
    /// The last linearly implicit attempt crossed a switch: the step is taken again explicitly.
    closing: bool,
    /// A linearly implicit step was rejected on this Jacobian: a new one is due, bought as a
    /// new mode's is (where a clamp chatters, rejections come every few steps).
    rejected_on: bool,
    /// The explicit steps' own step control (its memory across the W steps between).
    explicit_facold: f64,
    explicit_rejected: bool,
    ft: Vec<f64>,
    order: Vec<usize>,
    at: f64,
    /// Which columns may be differenced together, from the full Jacobians taken so far.
    colouring: Option<Colouring>,
}

/// A full Jacobian is taken again after this many coloured ones: entries a full one has not
/// yet seen (a coupling that was zero standing still, say) join the pattern by then.
const FULL_EVERY: usize = 8;

/// Columns of the Jacobian that share no row, differenced by one evaluation a group (Curtis,
/// Powell & Reid, J. Inst. Maths Applics 13, 1974): the 17 bodies couple mostly with their
/// neighbours, so the 116 columns fall into about 25 groups.
#[derive(Clone, Debug)]
struct Colouring {
    /// Every entry nonzero in a full Jacobian so far, column by column (a bit a row).
    seen: Vec<Vec<u64>>,
    /// Each column's rows in `seen`.
    rows: Vec<Vec<usize>>,
    groups: Vec<Vec<usize>>,
    /// The rows each group's columns cover (a bit a row): a row outside them that moves when
    /// the group is perturbed is an entry the pattern misses.
    covers: Vec<Vec<u64>>,
    /// The mode bits set, and those clear, in some full Jacobian so far: a mode with a bit
    /// none of them had set (a contact) or clear (a coil held at zero drops its couplings
    /// while held) may couple what they did not.
    modes_seen: u128,
    modes_clear: u128,
    /// Coloured Jacobians since the last full one.
    since_full: usize,
}

impl Colouring {
    fn new(n: usize) -> Self {
        Colouring {
            seen: vec![vec![0; n.div_ceil(64)]; n],
            rows: vec![Vec::new(); n],
            groups: Vec::new(),
            covers: Vec::new(),
            modes_seen: 0,
            modes_clear: 0,
            since_full: 0,
        }
    }

    /// The pattern of the full Jacobian `jac` (column-major, n x n) joined to the one kept,
    /// and the groups again: greedily, the columns with the most rows first, each into the
    /// first group none of whose columns shares a row with it.
    fn join(&mut self, jac: &[f64], n: usize, mode: u128) {
        for c in 0..n {
            for r in 0..n {
                if jac[c * n + r] != 0.0 {
                    self.seen[c][r / 64] |= 1 << (r % 64);
                }
            }
            self.rows[c] = (0..n)
                .filter(|r| self.seen[c][r / 64] >> (r % 64) & 1 == 1)
                .collect();
        }
        let mut by_rows: Vec<usize> = (0..n).collect();
        by_rows.sort_by_key(|&c| std::cmp::Reverse(self.rows[c].len()));
        let mut groups: Vec<(Vec<usize>, Vec<u64>)> = Vec::new();
        for c in by_rows {
            let mine = &self.seen[c];
            let free = groups
                .iter()
                .position(|(_, taken)| taken.iter().zip(mine).all(|(a, b)| a & b == 0));
            match free {
                Some(g) => {
                    groups[g].0.push(c);
                    for (a, b) in groups[g].1.iter_mut().zip(mine) {
                        *a |= b;
                    }
                }
                None => groups.push((vec![c], mine.clone())),
            }
        }
        (self.groups, self.covers) = groups.into_iter().unzip();
        self.modes_seen |= mode;
        self.modes_clear |= !mode;
        self.since_full = 0;
    }
}

impl Lagged {
    /// No Jacobian yet, for `n` states in `mode`.
    fn fresh(n: usize, mode: u128) -> Self {
        Lagged {
            jac: vec![0.0; n * n],
            mode: 0,
            mode_now: mode,
            rent: 0,
            closing: false,
            rejected_on: false,
            explicit_facold: 1e-4,
            explicit_rejected: false,
            ft: vec![0.0; n],
            order: (0..n).collect(),
            at: f64::NEG_INFINITY,
            colouring: None,
        }
    }

    /// A Jacobian other than the one kept is due, bought only once explicit steps have paid
    /// its price: the mode changed since it was taken, or a step was rejected on it young.
    fn due(&self) -> bool {
        self.mode_now != self.mode || self.rejected_on
    }
}

/// ROS34PW2 with its own step control; `from` may be a pause of this method only. `mode`
/// gives the mode of the system at the last evaluation of `f` (see [`Lagged`]).
pub(crate) fn rosw(
    mut f: impl FnMut(f64, &[f64], &mut [f64]),
    mode: &dyn Fn() -> u128,
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    mut emit: impl FnMut(f64, &[f64]),
    pause_after: Option<usize>,
) -> Result<Integrated, SolverError> {
    let Some(&t_end) = outputs.last() else {
        return Ok(Integrated::Done(SolverStats::default()));
    };
    let tb = tables();
    let lagged = match &from {
        StartFrom::Resume(p) => p.lagged.clone().map(|b| *b),
        StartFrom::Start { .. } => None,
    };
    let control = StepControl::new(3.0, 0.04);
    let (mut t, mut y, mut f0, mut h, mut control, mut stats, mut next_out) =
        begin(&mut f, from, outputs, tol, &mut emit, control);
    let n = y.len();
    // Column-major: jac[c * n + r] = ∂f_r/∂y_c; ft = ∂f/∂t.
    let mut lag = lagged.unwrap_or_else(|| Lagged::fresh(n, mode()));
    // `α I - J` factorised for the step size beside it; a resume factorises again, the same bits.
    let mut lu: Option<(f64, Factorised)> = None;
    let mut u = vec![vec![0.0; n]; S];
    let (mut ytmp, mut fy, mut ynew) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut rhs, mut scratch) = (vec![0.0; n], vec![0.0; n]);
    let mut explicit = StepControl::new(3.0, BS_BETA);
    // After an accepted step: paused here where asked (the Jacobian and both controls kept).
    let pause = |lag: &mut Lagged,
                 control: &StepControl,
                 (t, y, f0, h): (f64, &[f64], &[f64], f64),
                 stats: SolverStats,
                 next_out: usize| {
        if !(pause_after.is_some_and(|p| next_out > p) && t < t_end) {
            return None;
        }
        let at = (t, y.to_vec(), f0.to_vec(), h);
        let mut paused = control.pause(Method::Rosw, at, stats, next_out, outputs, tol);
        if let Integrated::Paused(p) = &mut paused {
            p.lagged = Some(Box::new(lag.clone()));
        }
        Some(paused)
    };
    let (mut k2, mut k3) = (vec![0.0; n], vec![0.0; n]);
    while t < t_end {
        check_step(&stats, tol, t, &mut h, t_end)?;
        if lag.closing || (lag.due() && lag.rent <= n) {
            // BS3 across switches (a linearisation taken on either side of one does not hold
            // across it) and after them until a new mode's Jacobian has been paid for.
            (explicit.facold, explicit.rejected) = (lag.explicit_facold, lag.explicit_rejected);
            let mut k = Bs3Stages {
                k1: &f0,
                k2: &mut k2,
                k3: &mut k3,
                k4: &mut fy,
            };
            let err = bs3_attempt(&mut f, tol, t, h, &y, &mut k, &mut ytmp, &mut ynew);
            stats.evaluations += 3;
            lag.rent += 3;
            let verdict = explicit.judge(err, &mut h, t, tol, &mut stats)?;
            (lag.explicit_facold, lag.explicit_rejected) = (explicit.facold, explicit.rejected);
            if let Verdict::Accept { h_next } = verdict {
                let t_new = t + h;
                let step = (t, h, &y[..], &f0[..], &ynew[..], &fy[..]);
                next_out = emit_hermite(outputs, next_out, step, &mut ytmp, &mut emit);
                std::mem::swap(&mut y, &mut ynew);
                std::mem::swap(&mut f0, &mut fy);
                if y.iter().any(|v| !v.is_finite()) {
                    return Err(SolverError::NotFinite { t: t_new });
                }
                let mode_end = mode();
                if mode_end != lag.mode_now {
                    lag.rent = 0;
                }
                lag.mode_now = mode_end;
                lag.closing = false;
                t = t_new;
                h = h_next;
                if let Some(p) = pause(&mut lag, &control, (t, &y, &f0, h), stats, next_out) {
                    return Ok(p);
                }
            }
            continue;
        }
        if lag.due() || t - lag.at >= JACOBIAN_AGE_S {
            stats.evaluations += jacobian(&mut f, t, &y, &f0, tol, &mut lag, &mut ytmp, &mut fy);
            lu = None;
        }
        if lu.as_ref().is_none_or(|(hf, _)| *hf != h) {
            lu = Some((
                h,
                Factorised::new(&lag.jac, n, 1.0 / (h * GAMMA), &lag.order),
            ));
        }
        let (_, fact) = lu.as_ref().expect("factorised above");
        // Each sum below is added term by term in j's order, row by row as the method's
        // formulas are written, a stage's vector at a time.
        for i in 0..S {
            if i == 0 {
                fy.copy_from_slice(&f0);
            } else {
                combine(&mut ytmp, &y, &tb.a[i][..i], &u);
                f(t + tb.alpha[i] * h, &ytmp, &mut fy);
                stats.evaluations += 1;
            }
            let g = tb.gsum[i] * h;
            for ((s, fr), ft) in rhs.iter_mut().zip(&fy).zip(&lag.ft) {
                *s = fr + g * ft;
            }
            let c: [f64; S] = std::array::from_fn(|j| tb.c[i][j] / h);
            accumulate(&mut rhs, &c[..i], &u);
            fact.solve(&rhs, &mut scratch, &mut u[i]);
        }
        combine(&mut ynew, &y, &tb.m, &u);
        scratch.fill(0.0);
        accumulate(&mut scratch, &tb.e, &u);
        let err = scaled_error(tol, &y, &ynew, |r| scratch[r]);
        match control.judge(err, &mut h, t, tol, &mut stats)? {
            Verdict::Accept { h_next } => {
                let t_new = t + h;
                if ynew.iter().any(|v| !v.is_finite()) {
                    return Err(SolverError::NotFinite { t: t_new });
                }
                f(t_new, &ynew, &mut fy);
                stats.evaluations += 1;
                let mode_end = mode();
                if mode_end != lag.mode_now {
                    // A switch changed within it (a kink of the right-hand side, which a
                    // Rosenbrock step and its error estimate do not see): taken again from its
                    // start, explicitly.
                    stats.accepted -= 1;
                    stats.rejected += 1;
                    lag.rent = 0;
                    lag.closing = true;
                    continue;
                }
                while next_out < outputs.len() && outputs[next_out] <= t_new {
                    let th = (outputs[next_out] - t) / h;
                    let pw = [th, th * th, th * th * th];
                    let w: [f64; S] = std::array::from_fn(|j| {
                        tb.dense[j][0] * pw[0] + tb.dense[j][1] * pw[1] + tb.dense[j][2] * pw[2]
                    });
                    combine(&mut ytmp, &y, &w, &u);
                    emit(outputs[next_out], &ytmp);
                    next_out += 1;
                }
                std::mem::swap(&mut y, &mut ynew);
                std::mem::swap(&mut f0, &mut fy);
                lag.mode_now = mode_end;
                t = t_new;
                let (lo, hi) = KEEP_STEP;
                if !(h_next >= lo * h && h_next < hi * h) {
                    h = h_next;
                }
                if let Some(p) = pause(&mut lag, &control, (t, &y, &f0, h), stats, next_out) {
                    return Ok(p);
                }
            }
            Verdict::Retry => {
                // A rejection may be the lagged Jacobian's: on one older than a second the retry
                // takes a fresh one; on a younger one (rejected again soon after it was taken:
                // a clamp chattering, not a Jacobian grown stale) one is due, bought as a new
                // mode's is, with explicit steps until they have paid for it.
                if t - lag.at > REJECTED_YOUNG_S {
                    lag.at = f64::NEG_INFINITY;
                } else if t > lag.at {
                    lag.rejected_on = true;
                    lag.rent = 0;
                }
            }
        }
    }
    Ok(Integrated::Done(stats))
}

/// `out = base + Σ_j w[j] u[j]`, each row's terms added in j's order.
fn combine(out: &mut [f64], base: &[f64], w: &[f64], u: &[Vec<f64>]) {
    out.copy_from_slice(base);
    accumulate(out, w, u);
}

/// `out += Σ_j w[j] u[j]`, each row's terms added in j's order.
fn accumulate(out: &mut [f64], w: &[f64], u: &[Vec<f64>]) {
    for (wj, uj) in w.iter().zip(u) {
        for (o, x) in out.iter_mut().zip(uj) {
            *o += wj * x;
        }
    }
}

/// The Jacobian at (t, y) by forward differences, one in t, and the elimination order its
/// pattern gives; the evaluations it took. Full (a column a state) at first, after
/// [`FULL_EVERY`] coloured ones, in a mode with a bit set or clear that the full ones never
/// had, and where a group moves a row none of its columns has; else by the [`Colouring`]'s
/// groups, each column read on its pattern's rows. Where the pattern holds every entry, each
/// column's rows are the same function values as the full Jacobian's (the columns it was
/// differenced with do not reach them): the same bits, as on the bench's run (benches/README,
/// 2026-12-24). An entry the pattern misses in a row another column of its group has is not
/// seen: that column carries it until the next full Jacobian (a W-method keeps its order with
/// any Jacobian; what it costs is stability margin).
#[allow(clippy::too_many_arguments)]
fn jacobian(
    f: &mut impl FnMut(f64, &[f64], &mut [f64]),
    t: f64,
    y: &[f64],
    f0: &[f64],
    tol: &Tolerances,
    lag: &mut Lagged,
    ytmp: &mut [f64],
    fy: &mut [f64],
) -> usize {
    let n = y.len();
    // Relative to the state's own scale, its tolerance's where it is near zero.
    let step = |c: usize| f64::EPSILON.sqrt() * y[c].abs().max(tol.atol[c] / tol.rtol);
    let mut full = lag.colouring.as_ref().is_none_or(|k| {
        k.since_full >= FULL_EVERY
            || lag.mode_now & !k.modes_seen != 0
            || !lag.mode_now & !k.modes_clear != 0
    });
    let mut evaluations = 1;
    if !full {
        let k = lag.colouring.as_mut().expect("coloured");
        for (group, covers) in k.groups.iter().zip(&k.covers) {
            ytmp.copy_from_slice(y);
            for &c in group {
                ytmp[c] += step(c);
            }
            f(t, ytmp, fy);
            evaluations += 1;
            // A row the group does not cover moved by more than rounding: the pattern misses
            // an entry (a coupling zero where the full Jacobians were taken), so this one is
            // taken in full.
            let missed = (0..n).any(|r| {
                covers[r / 64] >> (r % 64) & 1 == 0
                    && (fy[r] - f0[r]).abs() > 1e3 * f64::EPSILON * f0[r].abs()
            });
            if missed {
                full = true;
                break;
            }
            for &c in group {
                let d = step(c);
                let col = &mut lag.jac[c * n..(c + 1) * n];
                col.fill(0.0);
                for &r in &k.rows[c] {
                    col[r] = (fy[r] - f0[r]) / d;
                }
            }
        }
        k.since_full += 1;
    }
    if full {
        for c in 0..n {
            let d = step(c);
            ytmp.copy_from_slice(y);
            ytmp[c] += d;
            f(t, ytmp, fy);
            let col = &mut lag.jac[c * n..(c + 1) * n];
            for r in 0..n {
                col[r] = (fy[r] - f0[r]) / d;
            }
        }
        evaluations += n;
        let mode = lag.mode_now;
        lag.colouring
            .get_or_insert_with(|| Colouring::new(n))
            .join(&lag.jac, n, mode);
    }
    let dt = f64::EPSILON.sqrt() * t.abs().max(1.0);
    f(t + dt, y, fy);
    for r in 0..n {
        lag.ft[r] = (fy[r] - f0[r]) / dt;
    }
    lag.mode = lag.mode_now;
    lag.rejected_on = false;
    lag.order = fill_reducing_order(&lag.jac, n);
    lag.at = t;
    evaluations
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of five states, each driven by its neighbours: d f_i / d y_(i+1) = y_(i+1), zero
    /// where that state is; and the last two states couple into the first once the fourth is
    /// positive.
    fn chain(_t: f64, y: &[f64], dy: &mut [f64]) {
        let n = y.len();
        for i in 0..n {
            let left = if i > 0 { y[i - 1] } else { 0.0 };
            let right = if i + 1 < n { y[i + 1] } else { 0.0 };
            dy[i] = -2.0 * y[i] + left + 0.5 * right * right;
        }
        dy[0] += y[3].max(0.0) * y[4];
    }

    fn tolerances(n: usize) -> Tolerances {
        Tolerances {
            method: Method::Rosw,
            rtol: 1e-6,
            atol: vec![1e-9; n],
            h_max: 1.0,
            max_steps: 1000,
        }
    }

    /// The Jacobian `jacobian` takes at `y`, and the evaluations it took.
    fn take(lag: &mut Lagged, y: &[f64]) -> (Vec<f64>, usize) {
        let n = y.len();
        let mut f0 = vec![0.0; n];
        chain(0.0, y, &mut f0);
        let (mut ytmp, mut fy) = (vec![0.0; n], vec![0.0; n]);
        let tol = tolerances(n);
        let evals = jacobian(&mut chain, 0.0, y, &f0, &tol, lag, &mut ytmp, &mut fy);
        (lag.jac.clone(), evals)
    }

    fn full_at(y: &[f64], mode: u128) -> Vec<f64> {
        take(&mut Lagged::fresh(y.len(), mode), y).0
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn a_coloured_jacobian_has_the_full_ones_bits_where_its_pattern_holds() {
        let n = 5;
        let mut lag = Lagged::fresh(n, 0);
        // The first is full: n columns and one in t. The third state zero: a band with (1, 2)
        // missing; greedily three groups, {1, 4}, {3, 0} and {2}.
        let y0 = [0.3, -0.2, 0.0, -0.7, 1.1];
        let (_, evals) = take(&mut lag, &y0);
        assert_eq!(evals, n + 1);
        let k = lag.colouring.as_ref().expect("coloured from the first");
        assert_eq!(k.groups, [vec![1, 4], vec![3, 0], vec![2]]);
        // Elsewhere on the same pattern: three groups, the full one's bits.
        let y1 = [0.31, -0.25, 0.0, -0.65, 1.2];
        let (coloured, evals) = take(&mut lag, &y1);
        assert_eq!(evals, 3 + 1);
        assert_eq!(bits(&coloured), bits(&full_at(&y1, 0)));
        // The third state away from zero brings (1, 2): perturbing the group {2} moves row 1,
        // which no column of the group covers, and the Jacobian is taken in full, the pattern
        // grown by it.
        let y2 = [0.31, -0.25, 0.4, -0.65, 1.2];
        let (grown, evals) = take(&mut lag, &y2);
        assert_eq!(evals, 3 + n + 1, "a group's evaluation, then in full");
        assert!(
            (grown[2 * n + 1] - 0.4).abs() < 1e-6,
            "{}",
            grown[2 * n + 1]
        );
        assert_eq!(bits(&grown), bits(&full_at(&y2, 0)));
        assert_eq!(lag.colouring.as_ref().expect("kept").since_full, 0);
    }

    #[test]
    fn an_entry_missed_in_a_covered_row_waits_for_the_next_full_jacobian() {
        let n = 5;
        let mut lag = Lagged::fresh(n, 0);
        let y0 = [0.31, -0.25, 0.4, -0.65, 1.2];
        take(&mut lag, &y0);
        let groups = lag.colouring.as_ref().expect("coloured").groups.clone();
        assert_eq!(groups, [vec![1, 4], vec![2], vec![3, 0]]);
        // The fourth state positive couples the fourth and fifth into the first row, which
        // columns 0 and 1 of their groups cover: not seen. The coloured Jacobian lacks (0, 3)
        // and (0, 4) and carries them in (0, 0) and (0, 1) (a W-method keeps its order with
        // any Jacobian; the stability margin is what it costs) ...
        let y1 = [0.31, -0.25, 0.4, 0.5, 1.2];
        let full = full_at(&y1, 0);
        let (coloured, evals) = take(&mut lag, &y1);
        assert_eq!(evals, groups.len() + 1);
        assert_eq!((coloured[3 * n], coloured[4 * n]), (0.0, 0.0));
        assert!((full[4 * n] - 0.5).abs() < 1e-6 && (full[3 * n] - 1.2).abs() < 1e-6);
        assert!((coloured[n] - full[n] - full[4 * n] * 1.2 / 0.25).abs() < 1e-3 * 4.0);
        // ... until the full one after FULL_EVERY coloured ones.
        let mut counts = vec![evals];
        while counts.len() < FULL_EVERY {
            counts.push(take(&mut lag, &y1).1);
        }
        assert!(counts.iter().all(|&e| e == groups.len() + 1), "{counts:?}");
        let (again, evals) = take(&mut lag, &y1);
        assert_eq!(evals, n + 1);
        assert_eq!(bits(&again), bits(&full));
    }

    #[test]
    fn a_mode_with_a_bit_set_or_clear_that_no_full_jacobian_had_is_taken_in_full() {
        let n = 5;
        let y = [0.31, -0.25, 0.4, -0.65, 1.2];
        let mut lag = Lagged::fresh(n, 1 << 5);
        take(&mut lag, &y);
        assert!(take(&mut lag, &y).1 < n, "coloured in the same mode");
        // Bit 5 clear (a coil no longer held): its couplings may be back.
        lag.mode_now = 0;
        assert_eq!(take(&mut lag, &y).1, n + 1);
        // Bit 7 set (a contact).
        lag.mode_now = 1 << 7;
        assert_eq!(take(&mut lag, &y).1, n + 1);
        // Both seen now, either way.
        lag.mode_now = 1 << 5;
        assert!(take(&mut lag, &y).1 < n);
    }
}
