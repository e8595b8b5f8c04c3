//! Explicit embedded Runge-Kutta pairs with PI step control and dense output:
//! Bogacki-Shampine 3(2) and Dormand-Prince 5(4) (Hairer, Nørsett & Wanner, `dopri5`); and
//! the linearly implicit Rosenbrock-W pair of `rosw.rs` (the default). Owned here:
//! `ode_solvers` 0.6.2 has wrong DOP853 coefficients and extrapolates its last dense sample
//! (its PR #42, issue #35), and the guidance system is small enough that a direct
//! implementation is the fastest measured.
//!
//! Why not explicit by default: the guidance system's step is set by stability, not accuracy.
//! Its fastest modes (magnet on primary suspension, |λ| ≈ 540 1/s at 108° from the real axis)
//! bound DP5 at h|λ| ≤ 3.25 with 6 evaluations a step and BS3 at h|λ| ≤ 2.51 with 3 (of the
//! two, BS3 covers 1.54x the time per evaluation); the W-method's step is not bound by them.
//! Measured on the 120 s bench run: see the README.

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SolverError {
    #[error(
        "step size underflow at t = {t} s (h = {h:e} s): the system is too stiff or singular here"
    )]
    StepUnderflow { t: f64, h: f64 },
    #[error("state is not finite at t = {t} s")]
    NotFinite { t: f64 },
    #[error("more than {0} steps")]
    TooManySteps(usize),
}

/// Which method steps the system.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Bogacki-Shampine 3(2), FSAL, cubic Hermite dense output.
    Bs3,
    /// Dormand-Prince 5(4), FSAL, 4th-order dense output.
    Dopri5,
    /// Rosenbrock-W 3(2) ROS34PW2, linearly implicit with a lagged Jacobian (the default: a
    /// quarter to two thirds of BS3's evaluations, about half its time).
    #[default]
    Rosw,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Bs3 => "bs3",
            Method::Dopri5 => "dopri5",
            Method::Rosw => "rosw",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bs3" => Ok(Method::Bs3),
            "dopri5" => Ok(Method::Dopri5),
            "rosw" => Ok(Method::Rosw),
            _ => Err(format!(
                "unknown solver \"{s}\" (expected rosw, bs3 or dopri5)"
            )),
        }
    }
}

#[derive(Clone, Debug)]
pub struct Tolerances {
    pub method: Method,
    pub rtol: f64,
    /// Absolute tolerance per state component (mixed units: m, rad, A).
    pub atol: Vec<f64>,
    pub h_max: f64,
    pub max_steps: usize,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolverStats {
    pub accepted: usize,
    pub rejected: usize,
    pub evaluations: usize,
}

const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

/// Integrates `y' = f(t, y)` from `t0` to the last of `outputs` (ascending, ≥ t0), calling
/// `emit(t, y)` at each output time from the dense output.
pub fn integrate(
    f: impl FnMut(f64, &[f64], &mut [f64]),
    t0: f64,
    y0: &[f64],
    outputs: &[f64],
    tol: &Tolerances,
    emit: impl FnMut(f64, &[f64]),
) -> Result<SolverStats, SolverError> {
    match integrate_until(f, StartFrom::Start { t0, y0 }, outputs, tol, emit, None)? {
        Integrated::Done(stats) => Ok(stats),
        Integrated::Paused(_) => unreachable!("no pause asked"),
    }
}

/// Where an integration begins: at `t0` with `y0`, or where a paused one stopped.
pub enum StartFrom<'a> {
    Start { t0: f64, y0: &'a [f64] },
    Resume(Paused),
}

/// An integration stopped between two steps: everything the next step reads (the state, its
/// derivative kept for FSAL, the step size, the step control's memory, the counts and the
/// next output), so that resuming it gives the uninterrupted run bit for bit.
#[derive(Clone, Debug)]
pub struct Paused {
    method: Method,
    t: f64,
    y: Vec<f64>,
    dy: Vec<f64>,
    h: f64,
    facold: f64,
    rejected: bool,
    stats: SolverStats,
    next_out: usize,
    /// What it was integrating to: a resume must be given the same outputs and tolerances.
    outputs: (usize, u64),
    rtol: u64,
    /// The linearly implicit method's Jacobian in use; `None` for the explicit pairs.
    pub(crate) lagged: Option<Box<crate::rosw::Lagged>>,
}

impl Paused {
    /// The time it stopped at (a step's end).
    pub fn t(&self) -> f64 {
        self.t
    }

    /// Outputs emitted before it stopped.
    pub fn outputs_emitted(&self) -> usize {
        self.next_out
    }
}

/// How an integration ended: at the last output, or paused.
pub enum Integrated {
    Done(SolverStats),
    Paused(Paused),
}

/// As [`integrate`], from a start or a pause, stopping (`Paused`) after the first step that
/// emits output `pause_after` or beyond, where given. The steps taken are those of the
/// uninterrupted run: the pause changes no step, it only ends the loop between two of them.
pub fn integrate_until(
    f: impl FnMut(f64, &[f64], &mut [f64]),
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    emit: impl FnMut(f64, &[f64]),
    pause_after: Option<usize>,
) -> Result<Integrated, SolverError> {
    integrate_moded(f, &|| 0, from, outputs, tol, emit, pause_after)
}

/// As [`integrate_until`] for a system with switches: `mode()` names those the last evaluation
/// of `f` found closed, contacts (stiff springs that act past a clearance) in its low 64 bits
/// and limits (a saturated input, a spring that stays engaged) in its high 64. The linearly
/// implicit method takes a fresh Jacobian where the mode changes, steps explicitly (BS3) while
/// any contact is closed, and takes again explicitly a step across which the mode changed.
/// The explicit pairs ignore it.
pub fn integrate_moded(
    f: impl FnMut(f64, &[f64], &mut [f64]),
    mode: &dyn Fn() -> u128,
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    emit: impl FnMut(f64, &[f64]),
    pause_after: Option<usize>,
) -> Result<Integrated, SolverError> {
    if let StartFrom::Resume(p) = &from {
        assert_eq!(
            p.method, tol.method,
            "resumed with the pair it was paused in"
        );
        assert_eq!(
            (p.outputs, p.rtol),
            (output_key(outputs), tol.rtol.to_bits()),
            "resumed with the outputs and tolerance it was paused with"
        );
    }
    let n = match &from {
        StartFrom::Start { y0, .. } => y0.len(),
        StartFrom::Resume(p) => p.y.len(),
    };
    assert_eq!(tol.atol.len(), n, "one absolute tolerance per state");
    match tol.method {
        Method::Bs3 => bs3(f, from, outputs, tol, emit, pause_after),
        Method::Dopri5 => dopri5(f, from, outputs, tol, emit, pause_after),
        Method::Rosw => crate::rosw::rosw(f, mode, from, outputs, tol, emit, pause_after),
    }
}

/// The outputs' count and last instant: what a resume checks it is given again.
fn output_key(outputs: &[f64]) -> (usize, u64) {
    (outputs.len(), outputs.last().map_or(0, |t| t.to_bits()))
}

/// The loop state a start or a resume hands to a pair: t, y, the first stage's derivative, h,
/// the step control, the counts and the next output.
type Begun = (
    f64,
    Vec<f64>,
    Vec<f64>,
    f64,
    StepControl,
    SolverStats,
    usize,
);

pub(crate) fn begin(
    f: &mut impl FnMut(f64, &[f64], &mut [f64]),
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    emit: &mut impl FnMut(f64, &[f64]),
    mut control: StepControl,
) -> Begun {
    match from {
        StartFrom::Start { t0, y0 } => {
            let mut stats = SolverStats::default();
            let mut k1 = vec![0.0; y0.len()];
            let (h, next_out) = start(f, t0, y0, &mut k1, outputs, tol, emit);
            stats.evaluations += 1;
            (t0, y0.to_vec(), k1, h, control, stats, next_out)
        }
        StartFrom::Resume(p) => {
            control.facold = p.facold;
            control.rejected = p.rejected;
            (p.t, p.y, p.dy, p.h, control, p.stats, p.next_out)
        }
    }
}

/// Emits the outputs at or before `t0`, evaluates `k1 = f(t0, y0)` and returns the first step
/// (Hairer's hinit, first estimate) and the index of the next output.
fn start(
    f: &mut impl FnMut(f64, &[f64], &mut [f64]),
    t0: f64,
    y: &[f64],
    k1: &mut [f64],
    outputs: &[f64],
    tol: &Tolerances,
    emit: &mut impl FnMut(f64, &[f64]),
) -> (f64, usize) {
    let mut next_out = 0;
    while next_out < outputs.len() && outputs[next_out] <= t0 {
        emit(outputs[next_out], y);
        next_out += 1;
    }
    f(t0, y, k1);
    let (mut d0, mut d1) = (0.0f64, 0.0f64);
    for i in 0..y.len() {
        let sk = tol.atol[i] + tol.rtol * y[i].abs();
        d0 += (y[i] / sk).powi(2);
        d1 += (k1[i] / sk).powi(2);
    }
    let h = if d0 < 1e-10 || d1 < 1e-10 {
        1e-6
    } else {
        0.01 * (d0 / d1).sqrt()
    };
    let t_end = *outputs.last().expect("outputs checked non-empty");
    (h.min(tol.h_max).min(t_end - t0).max(1e-12), next_out)
}

/// PI step-size control (Hairer's, beta = 0.04, safety 0.9): the next step after one with
/// scaled error `err` for a pair whose error is O(h^`order`).
pub(crate) struct StepControl {
    alpha: f64,
    beta: f64,
    pub(crate) facold: f64,
    /// The last attempt was rejected: the next accepted step may not grow.
    pub(crate) rejected: bool,
}

impl StepControl {
    /// The integration paused after an accepted step: `at` is its end (t, y, the derivative
    /// there, the next step's h).
    pub(crate) fn pause(
        &self,
        method: Method,
        at: (f64, Vec<f64>, Vec<f64>, f64),
        stats: SolverStats,
        next_out: usize,
        outputs: &[f64],
        tol: &Tolerances,
    ) -> Integrated {
        let (t, y, dy, h) = at;
        Integrated::Paused(Paused {
            method,
            t,
            y,
            dy,
            h,
            facold: self.facold,
            rejected: self.rejected,
            stats,
            next_out,
            outputs: output_key(outputs),
            rtol: tol.rtol.to_bits(),
            lagged: None,
        })
    }
}

/// What becomes of an attempted step.
pub(crate) enum Verdict {
    /// Keep it; the step after it is `h_next`.
    Accept { h_next: f64 },
    /// Try again from the same point with the shortened `h`.
    Retry,
}

impl StepControl {
    pub(crate) fn new(order: f64, beta: f64) -> Self {
        StepControl {
            alpha: 1.0 / order - beta * 0.75,
            beta,
            facold: 1e-4,
            rejected: false,
        }
    }

    /// Judges a step of size `h` with scaled error `err`, counting it in `stats`; on a retry
    /// `h` is shortened in place.
    pub(crate) fn judge(
        &mut self,
        err: f64,
        h: &mut f64,
        t: f64,
        tol: &Tolerances,
        stats: &mut SolverStats,
    ) -> Result<Verdict, SolverError> {
        if !err.is_finite() {
            if *h < 1e-9 {
                return Err(SolverError::NotFinite { t });
            }
            *h *= 0.1;
            self.rejected = true;
            stats.rejected += 1;
            return Ok(Verdict::Retry);
        }
        let fac11 = err.powf(self.alpha);
        if err <= 1.0 {
            let fac = (fac11 / self.facold.powf(self.beta) / 0.9).clamp(0.1, 5.0);
            self.facold = err.max(1e-4);
            stats.accepted += 1;
            let grown = (*h / fac).min(tol.h_max);
            let h_next = if self.rejected { grown.min(*h) } else { grown };
            self.rejected = false;
            Ok(Verdict::Accept { h_next })
        } else {
            *h /= (fac11 / 0.9).min(5.0);
            self.rejected = true;
            stats.rejected += 1;
            Ok(Verdict::Retry)
        }
    }
}

/// RMS of the error estimate `e(i)`, each component scaled by its tolerance at the larger of
/// the step's two ends.
#[inline]
pub(crate) fn scaled_error(
    tol: &Tolerances,
    y: &[f64],
    ynew: &[f64],
    e: impl Fn(usize) -> f64,
) -> f64 {
    let n = y.len();
    let (ynew, atol) = (&ynew[..n], &tol.atol[..n]);
    let mut err = 0.0;
    for i in 0..n {
        let sk = atol[i] + tol.rtol * y[i].abs().max(ynew[i].abs());
        err += (e(i) / sk).powi(2);
    }
    (err / n as f64).sqrt()
}

/// The checks every step starts with; `h` shortened to land on `t_end`.
pub(crate) fn check_step(
    stats: &SolverStats,
    tol: &Tolerances,
    t: f64,
    h: &mut f64,
    t_end: f64,
) -> Result<(), SolverError> {
    if stats.accepted + stats.rejected >= tol.max_steps {
        return Err(SolverError::TooManySteps(tol.max_steps));
    }
    if *h < 1e-12 * t.abs().max(1.0) {
        return Err(SolverError::StepUnderflow { t, h: *h });
    }
    if t + 1.01 * *h >= t_end {
        *h = t_end - t;
    }
    Ok(())
}

const BS_A21: f64 = 1.0 / 2.0;
const BS_A32: f64 = 3.0 / 4.0;
const BS_B1: f64 = 2.0 / 9.0;
const BS_B2: f64 = 1.0 / 3.0;
const BS_B3: f64 = 4.0 / 9.0;
// 3rd-order minus embedded 2nd-order weights (7/24, 1/4, 1/3, 1/8).
const BS_E1: f64 = 2.0 / 9.0 - 7.0 / 24.0;
const BS_E2: f64 = 1.0 / 3.0 - 1.0 / 4.0;
const BS_E3: f64 = 4.0 / 9.0 - 1.0 / 3.0;
const BS_E4: f64 = -1.0 / 8.0;

/// Gustafsson's PI gain 0.4/k (Hairer & Wanner II, IV.2). At the stability boundary, where this
/// system runs, Hairer's 0.04 let BS3 reject 10,585 of 35,018 attempts on the bench run; 0.4/3
/// rejects 9 (0.11 and 0.15: 19 and 11, the same time within 1 %; 0.2: 49 % more steps).
pub(crate) const BS_BETA: f64 = 0.4 / 3.0;

/// The stages of one BS3 attempt: k1 = f at its start (FSAL), k4 = f at its end.
pub(crate) struct Bs3Stages<'a> {
    pub(crate) k1: &'a [f64],
    pub(crate) k2: &'a mut [f64],
    pub(crate) k3: &'a mut [f64],
    pub(crate) k4: &'a mut [f64],
}

/// One Bogacki-Shampine step of size h from (t, y): `ynew`, the stages, and the scaled error.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn bs3_attempt(
    f: &mut impl FnMut(f64, &[f64], &mut [f64]),
    tol: &Tolerances,
    t: f64,
    h: f64,
    y: &[f64],
    k: &mut Bs3Stages<'_>,
    ytmp: &mut [f64],
    ynew: &mut [f64],
) -> f64 {
    let n = y.len();
    let (y_, k1_) = (&y[..n], &k.k1[..n]);
    for i in 0..n {
        ytmp[i] = y_[i] + h * BS_A21 * k1_[i];
    }
    f(t + 0.5 * h, ytmp, k.k2);
    let k2_ = &k.k2[..n];
    for i in 0..n {
        ytmp[i] = y_[i] + h * BS_A32 * k2_[i];
    }
    f(t + 0.75 * h, ytmp, k.k3);
    let k3_ = &k.k3[..n];
    for i in 0..n {
        ynew[i] = y_[i] + h * (BS_B1 * k1_[i] + BS_B2 * k2_[i] + BS_B3 * k3_[i]);
    }
    f(t + h, ynew, k.k4);
    let (k4_, ynew_) = (&k.k4[..n], &ynew[..n]);
    scaled_error(tol, y_, ynew_, |i| {
        h * (BS_E1 * k1_[i] + BS_E2 * k2_[i] + BS_E3 * k3_[i] + BS_E4 * k4_[i])
    })
}

/// A step from t of size h: its start and end states and their slopes.
pub(crate) type Ends<'a> = (f64, f64, &'a [f64], &'a [f64], &'a [f64], &'a [f64]);

/// Emits the outputs from `next_out` that fall within the step, by cubic Hermite through its
/// ends and their slopes (3rd order, as BS3); returns the next output still to come.
#[inline]
pub(crate) fn emit_hermite(
    outputs: &[f64],
    mut next_out: usize,
    (t, h, y, k1, ynew, k4): Ends<'_>,
    out: &mut [f64],
    emit: &mut impl FnMut(f64, &[f64]),
) -> usize {
    while next_out < outputs.len() && outputs[next_out] <= t + h {
        let th = (outputs[next_out] - t) / h;
        hermite(th, h, y, k1, ynew, k4, out);
        emit(outputs[next_out], out);
        next_out += 1;
    }
    next_out
}

/// Cubic Hermite through a step's ends and their slopes at `th` of it.
#[inline]
fn hermite(th: f64, h: f64, y: &[f64], k1: &[f64], ynew: &[f64], k4: &[f64], out: &mut [f64]) {
    let n = y.len();
    let (y_, k1_, ynew_, k4_) = (&y[..n], &k1[..n], &ynew[..n], &k4[..n]);
    let (h00, h10, h01, h11) = (
        (1.0 + 2.0 * th) * (1.0 - th) * (1.0 - th),
        th * (1.0 - th) * (1.0 - th),
        th * th * (3.0 - 2.0 * th),
        th * th * (th - 1.0),
    );
    for i in 0..n {
        out[i] = h00 * y_[i] + h10 * h * k1_[i] + h01 * ynew_[i] + h11 * h * k4_[i];
    }
}

fn bs3(
    mut f: impl FnMut(f64, &[f64], &mut [f64]),
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    mut emit: impl FnMut(f64, &[f64]),
    pause_after: Option<usize>,
) -> Result<Integrated, SolverError> {
    let Some(&t_end) = outputs.last() else {
        return Ok(Integrated::Done(SolverStats::default()));
    };
    let control = StepControl::new(3.0, BS_BETA);
    let (mut t, mut y, mut k1, mut h, mut control, mut stats, mut next_out) =
        begin(&mut f, from, outputs, tol, &mut emit, control);
    let n = y.len();
    let (mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut ytmp = vec![0.0; n];
    let mut ynew = vec![0.0; n];
    while t < t_end {
        check_step(&stats, tol, t, &mut h, t_end)?;
        let mut k = Bs3Stages {
            k1: &k1,
            k2: &mut k2,
            k3: &mut k3,
            k4: &mut k4,
        };
        let err = bs3_attempt(&mut f, tol, t, h, &y, &mut k, &mut ytmp, &mut ynew);
        stats.evaluations += 3;
        if let Verdict::Accept { h_next } = control.judge(err, &mut h, t, tol, &mut stats)? {
            let t_new = t + h;
            let step = (t, h, &y[..], &k1[..], &ynew[..], &k4[..]);
            next_out = emit_hermite(outputs, next_out, step, &mut ytmp, &mut emit);
            std::mem::swap(&mut y, &mut ynew);
            std::mem::swap(&mut k1, &mut k4);
            t = t_new;
            if y.iter().any(|v| !v.is_finite()) {
                return Err(SolverError::NotFinite { t });
            }
            h = h_next;
            if pause_after.is_some_and(|p| next_out > p) && t < t_end {
                let at = (t, y, k1, h);
                return Ok(control.pause(Method::Bs3, at, stats, next_out, outputs, tol));
            }
        }
    }
    Ok(Integrated::Done(stats))
}

fn dopri5(
    mut f: impl FnMut(f64, &[f64], &mut [f64]),
    from: StartFrom<'_>,
    outputs: &[f64],
    tol: &Tolerances,
    mut emit: impl FnMut(f64, &[f64]),
    pause_after: Option<usize>,
) -> Result<Integrated, SolverError> {
    let Some(&t_end) = outputs.last() else {
        return Ok(Integrated::Done(SolverStats::default()));
    };
    let control = StepControl::new(5.0, 0.04);
    let (mut t, mut y, k1, mut h, mut control, mut stats, mut next_out) =
        begin(&mut f, from, outputs, tol, &mut emit, control);
    let n = y.len();
    let mut k: Vec<Vec<f64>> = vec![vec![0.0; n]; 7];
    k[0] = k1;
    let mut ytmp = vec![0.0; n];
    let mut ynew = vec![0.0; n];
    let mut rcont = vec![vec![0.0; n]; 5];
    while t < t_end {
        check_step(&stats, tol, t, &mut h, t_end)?;
        if stats.accepted + stats.rejected >= tol.max_steps {
            return Err(SolverError::TooManySteps(tol.max_steps));
        }
        if h < 1e-12 * t.abs().max(1.0) {
            return Err(SolverError::StepUnderflow { t, h });
        }
        if t + 1.01 * h >= t_end {
            h = t_end - t;
        }
        let (k1, rest) = k.split_first_mut().unwrap();
        let [k2, k3, k4, k5, k6, k7] = rest else {
            unreachable!()
        };
        // Slices of one length up front, so the stage loops run without bounds checks.
        let (y_, k1_) = (&y[..n], &k1[..n]);
        for i in 0..n {
            ytmp[i] = y_[i] + h * A21 * k1_[i];
        }
        f(t + C2 * h, &ytmp, k2);
        let k2_ = &k2[..n];
        for i in 0..n {
            ytmp[i] = y_[i] + h * (A31 * k1_[i] + A32 * k2_[i]);
        }
        f(t + C3 * h, &ytmp, k3);
        let k3_ = &k3[..n];
        for i in 0..n {
            ytmp[i] = y_[i] + h * (A41 * k1_[i] + A42 * k2_[i] + A43 * k3_[i]);
        }
        f(t + C4 * h, &ytmp, k4);
        let k4_ = &k4[..n];
        for i in 0..n {
            ytmp[i] = y_[i] + h * (A51 * k1_[i] + A52 * k2_[i] + A53 * k3_[i] + A54 * k4_[i]);
        }
        f(t + C5 * h, &ytmp, k5);
        let k5_ = &k5[..n];
        for i in 0..n {
            ytmp[i] = y_[i]
                + h * (A61 * k1_[i] + A62 * k2_[i] + A63 * k3_[i] + A64 * k4_[i] + A65 * k5_[i]);
        }
        f(t + h, &ytmp, k6);
        let k6_ = &k6[..n];
        for i in 0..n {
            ynew[i] = y_[i]
                + h * (A71 * k1_[i] + A73 * k3_[i] + A74 * k4_[i] + A75 * k5_[i] + A76 * k6_[i]);
        }
        f(t + h, &ynew, k7);
        stats.evaluations += 6;
        let (k7_, ynew_) = (&k7[..n], &ynew[..n]);
        let err = scaled_error(tol, y_, ynew_, |i| {
            h * (E1 * k1_[i] + E3 * k3_[i] + E4 * k4_[i] + E5 * k5_[i] + E6 * k6_[i] + E7 * k7_[i])
        });
        if let Verdict::Accept { h_next } = control.judge(err, &mut h, t, tol, &mut stats)? {
            let t_new = t + h;
            // Dense output coefficients, only for steps that hold an output instant.
            let emits = next_out < outputs.len() && outputs[next_out] <= t_new;
            if emits {
                for i in 0..n {
                    let ydiff = ynew[i] - y[i];
                    let bspl = h * k1[i] - ydiff;
                    rcont[0][i] = y[i];
                    rcont[1][i] = ydiff;
                    rcont[2][i] = bspl;
                    rcont[3][i] = ydiff - h * k7[i] - bspl;
                    rcont[4][i] = h
                        * (D1 * k1[i]
                            + D3 * k3[i]
                            + D4 * k4[i]
                            + D5 * k5[i]
                            + D6 * k6[i]
                            + D7 * k7[i]);
                }
            }
            while next_out < outputs.len() && outputs[next_out] <= t_new {
                let th = (outputs[next_out] - t) / h;
                let th1 = 1.0 - th;
                for i in 0..n {
                    ytmp[i] = rcont[0][i]
                        + th * (rcont[1][i]
                            + th1 * (rcont[2][i] + th * (rcont[3][i] + th1 * rcont[4][i])));
                }
                emit(outputs[next_out], &ytmp);
                next_out += 1;
            }
            std::mem::swap(&mut y, &mut ynew);
            k.swap(0, 6);
            t = t_new;
            if y.iter().any(|v| !v.is_finite()) {
                return Err(SolverError::NotFinite { t });
            }
            h = h_next;
            if pause_after.is_some_and(|p| next_out > p) && t < t_end {
                let at = (t, y, std::mem::take(&mut k[0]), h);
                return Ok(control.pause(Method::Dopri5, at, stats, next_out, outputs, tol));
            }
        }
    }
    Ok(Integrated::Done(stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tol(n: usize, rtol: f64) -> Tolerances {
        tol_with(Method::Dopri5, n, rtol)
    }

    fn tol_with(method: Method, n: usize, rtol: f64) -> Tolerances {
        Tolerances {
            method,
            rtol,
            atol: vec![rtol; n],
            h_max: 1.0,
            max_steps: 1_000_000,
        }
    }

    #[test]
    fn a_paused_integration_resumed_is_the_uninterrupted_one_bit_for_bit() {
        // van der Pol, mu = 5 (the step grows and shrinks), every method (the W-method's lagged
        // Jacobian refreshed on the way), pauses at several outputs: every emitted value and
        // the counts as one run gives them.
        let f = |_: f64, y: &[f64], d: &mut [f64]| {
            d[0] = y[1];
            d[1] = 5.0 * (1.0 - y[0] * y[0]) * y[1] - y[0];
        };
        let outs: Vec<f64> = (0..=300).map(|k| k as f64 * 0.05).collect();
        for method in [Method::Bs3, Method::Dopri5, Method::Rosw] {
            let tol = tol_with(method, 2, 1e-7);
            let mut whole = Vec::new();
            let stats = integrate(f, 0.0, &[2.0, 0.0], &outs, &tol, |t, y| {
                whole.push((t.to_bits(), y[0].to_bits(), y[1].to_bits()))
            })
            .unwrap();
            for pause in [0, 1, 37, 150, 298] {
                let mut parts = Vec::new();
                let mut take =
                    |t: f64, y: &[f64]| parts.push((t.to_bits(), y[0].to_bits(), y[1].to_bits()));
                let from = StartFrom::Start {
                    t0: 0.0,
                    y0: &[2.0, 0.0],
                };
                let Integrated::Paused(p) =
                    integrate_until(f, from, &outs, &tol, &mut take, Some(pause)).unwrap()
                else {
                    panic!("{method:?}: paused before the end at output {pause}");
                };
                assert!(p.outputs_emitted() > pause && outs[p.outputs_emitted() - 1] <= p.t());
                let emitted = p.outputs_emitted();
                let Integrated::Done(s) =
                    integrate_until(f, StartFrom::Resume(p), &outs, &tol, &mut take, None).unwrap()
                else {
                    panic!("no pause asked");
                };
                assert_eq!(parts.len(), whole.len(), "{method:?} pause {pause}");
                assert!(
                    parts == whole,
                    "{method:?} pause {pause} (after {emitted} outputs)"
                );
                assert_eq!(s, stats, "{method:?} pause {pause}");
            }
            // A pause at the last output is no pause.
            let from = StartFrom::Start {
                t0: 0.0,
                y0: &[2.0, 0.0],
            };
            let end = integrate_until(f, from, &outs, &tol, |_, _| {}, Some(300)).unwrap();
            assert!(matches!(end, Integrated::Done(s) if s == stats));
        }
    }

    #[test]
    fn harmonic_oscillator_matches_the_known_solution_at_dense_outputs() {
        let w = 3.0;
        let outs: Vec<f64> = (0..=200).map(|k| k as f64 * 0.05).collect();
        let mut worst: f64 = 0.0;
        integrate(
            |_, y, d| {
                d[0] = y[1];
                d[1] = -w * w * y[0];
            },
            0.0,
            &[1.0, 0.0],
            &outs,
            &tol(2, 1e-9),
            |t, y| {
                worst = worst
                    .max((y[0] - (w * t).cos()).abs())
                    .max((y[1] + w * (w * t).sin()).abs() / w);
            },
        )
        .unwrap();
        assert!(worst < 1e-7, "worst error {worst}");
    }

    #[test]
    fn agrees_with_fixed_step_rk4_on_a_nonlinear_system() {
        // van der Pol, mu = 2: the RK4 reference at h = 1e-4 is accurate to ~1e-12.
        let f = |_: f64, y: &[f64], d: &mut [f64]| {
            d[0] = y[1];
            d[1] = 2.0 * (1.0 - y[0] * y[0]) * y[1] - y[0];
        };
        let (mut y, h) = ([2.0f64, 0.0], 1e-4);
        let mut d = [[0.0; 2]; 4];
        for _ in 0..50_000 {
            f(0.0, &y, &mut d[0]);
            let y2 = [y[0] + h / 2.0 * d[0][0], y[1] + h / 2.0 * d[0][1]];
            f(0.0, &y2, &mut d[1]);
            let y3 = [y[0] + h / 2.0 * d[1][0], y[1] + h / 2.0 * d[1][1]];
            f(0.0, &y3, &mut d[2]);
            let y4 = [y[0] + h * d[2][0], y[1] + h * d[2][1]];
            f(0.0, &y4, &mut d[3]);
            for i in 0..2 {
                y[i] += h / 6.0 * (d[0][i] + 2.0 * d[1][i] + 2.0 * d[2][i] + d[3][i]);
            }
        }
        let mut end = [0.0; 2];
        let stats = integrate(f, 0.0, &[2.0, 0.0], &[5.0], &tol(2, 1e-10), |_, v| {
            end.copy_from_slice(v)
        })
        .unwrap();
        assert!(
            (end[0] - y[0]).abs() < 1e-7 && (end[1] - y[1]).abs() < 1e-7,
            "{end:?} vs {y:?}"
        );
        assert!(stats.rejected < stats.accepted);
    }

    #[test]
    fn the_third_order_methods_converge_at_third_order_on_the_oscillator() {
        // Fixed steps (tolerance loose, h_max binding): the error at t = 10 must fall by ~8x
        // when the step halves, and the dense output must match the solution between steps.
        for method in [Method::Bs3, Method::Rosw] {
            third_order_on_the_oscillator(method);
        }
    }

    fn third_order_on_the_oscillator(method: Method) {
        let w = 3.0;
        let outs: Vec<f64> = (0..=200).map(|k| k as f64 * 0.05).collect();
        let error_at = |h: f64| {
            let mut t = tol_with(method, 2, 1.0);
            t.h_max = h;
            let mut worst: f64 = 0.0;
            integrate(
                |_, y, d| {
                    d[0] = y[1];
                    d[1] = -w * w * y[0];
                },
                0.0,
                &[1.0, 0.0],
                &outs,
                &t,
                |t, y| worst = worst.max((y[0] - (w * t).cos()).abs()),
            )
            .unwrap();
            worst
        };
        let (e1, e2) = (error_at(0.004), error_at(0.002));
        let order = (e1 / e2).log2();
        assert!(
            (2.7..3.3).contains(&order),
            "{method:?}: observed order {order} ({e1} → {e2})"
        );
        assert!(e2 < 1e-6, "{method:?}: {e2}");
    }

    #[test]
    fn the_w_method_steps_over_stiffness_on_prothero_robinson() {
        // y' = -λ (y - cos t) - sin t, y(0) = 1: the solution is cos t whatever λ, and λ = 1e4
        // bounds an explicit step at ~2.5e-4 s. Non-autonomous, so the ∂f/∂t term is needed
        // for the order; the Jacobian is lagged 5 s while the forcing turns.
        let lambda = 1e4;
        let f = |t: f64, y: &[f64], d: &mut [f64]| d[0] = -lambda * (y[0] - t.cos()) - t.sin();
        let outs: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
        let mut worst: f64 = 0.0;
        let stats = integrate(
            f,
            0.0,
            &[1.0],
            &outs,
            &tol_with(Method::Rosw, 1, 1e-6),
            |t, y| worst = worst.max((y[0] - t.cos()).abs()),
        )
        .unwrap();
        assert!(worst < 1e-5, "worst error {worst}");
        // The explicit pairs would need ~40,000 steps for these 10 s.
        assert!(stats.accepted < 400, "{stats:?}");
        let bs3 = integrate(
            f,
            0.0,
            &[1.0],
            &outs,
            &tol_with(Method::Bs3, 1, 1e-6),
            |_, _| {},
        )
        .unwrap();
        assert!(bs3.accepted > 30_000, "{bs3:?}");
    }

    #[test]
    fn both_pairs_agree_on_van_der_pol() {
        let f = |_: f64, y: &[f64], d: &mut [f64]| {
            d[0] = y[1];
            d[1] = 2.0 * (1.0 - y[0] * y[0]) * y[1] - y[0];
        };
        let outs: Vec<f64> = (0..=100).map(|k| k as f64 * 0.05).collect();
        let mut ends = Vec::new();
        for m in [Method::Bs3, Method::Dopri5, Method::Rosw] {
            let mut ys = Vec::new();
            let stats = integrate(
                f,
                0.0,
                &[2.0, 0.0],
                &outs,
                &tol_with(m, 2, 1e-10),
                |_, v| ys.push([v[0], v[1]]),
            )
            .unwrap();
            assert!(stats.rejected < stats.accepted, "{m:?} {stats:?}");
            ends.push(ys);
        }
        for other in [1, 2] {
            let worst = ends[0]
                .iter()
                .zip(&ends[other])
                .map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs()))
                .fold(0.0, f64::max);
            assert!(worst < 1e-7, "BS3 and method {other} differ by {worst}");
        }
    }

    #[test]
    fn solver_names_parse() {
        for m in [Method::Bs3, Method::Dopri5, Method::Rosw] {
            assert_eq!(m.name().parse::<Method>(), Ok(m));
        }
        assert!("rk4".parse::<Method>().is_err());
    }
}
