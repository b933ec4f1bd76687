//! The C2 spline as the minimiser of `Phi` over the knot velocities, shared by every space.
//!
//! With the keyframes fixed, `Phi(v) = sum_k Phi_k(v_k, v_(k+1))` is the energy of the Hermite
//! spline through them with knot velocities `v`, and its gradient is twice the C2 residuals of
//! [`Layout::residuals`] (`dPhi/dv_k = 2 (w'(t_k^-) - w'(t_k^+))`, natural ends as zero outer
//! accelerations), so its Hessian is twice their block tridiagonal Jacobian. A Levenberg-Marquardt
//! iteration on that Newton system takes only steps that lower `Phi` (or, once `Phi`'s changes
//! fall below its rounding, the residuals), so it converges to a minimum from any start where
//! the Hermite pieces exist, instead of to whichever critical point is nearest. Each trial's
//! pieces are followed from the last iterate's, which keeps each in its winding class; where a
//! piece's path of solutions folds, the minimum of `Phi` along that branch lies on the fold,
//! where the C2 conditions cannot hold, so that piece is taken on the lowest of the branches
//! the space's solver finds, and the trial's energy decides. From several starts the first
//! minimum reached wins.

use nalgebra::{DMatrix, DVector, Dyn};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::numerics::assembly::{pair, Ends, Intervals, Layout, Linearisation, Pair, Sensitivity};
use crate::numerics::block_tridiagonal::BlockTridiagonal;
use crate::numerics::continuation::continuation;
use crate::tolerance::{C2_ACCEPT, C2_TARGET};

/// A piece followed to new knot velocities gives up below this step of its continuation.
const MIN_FOLLOW_STEP: f64 = 1.0 / 64.0;
/// Steps tried, accepted or not, from one start.
const MAX_TRIALS: usize = 500;
/// The damping that is first tried once a Newton step is rejected, and the largest: beyond it
/// a step is about `1e-6` of the gradient step and the iteration has stalled (descents that
/// converge on hard data stay below about 30).
const MIN_DAMPING: f64 = 1e-4;
const MAX_DAMPING: f64 = 1e6;
/// A descent that in this many trials neither lowers `Phi` by [`STALL_ENERGY`] (relative)
/// nor halves its largest relative C2 residual has stalled: typically it creeps along the
/// edge of the Hermite solver's reach (`MAX_TURN` on SO(3)), where its minimum lies beyond,
/// by steps of a millionth of `Phi`, which would otherwise run to [`MAX_TRIALS`] (on 1e4
/// steps of 170 to 179 degrees over a minute; descents that converge progress every few
/// trials).
const STALL_TRIALS: usize = 25;
const STALL_ENERGY: f64 = 1e-4;
/// An accepted step must lower `Phi` by at least this fraction of the model's prediction.
const SUFFICIENT_DECREASE: f64 = 1e-4;
/// `Phi` is summed from interval energies each good to about this, relative: changes below it
/// are rounding, and the residuals judge such steps instead.
const ENERGY_ROUNDING: f64 = 1e-12;

/// How an iterate's intervals are solved.
pub(crate) enum Start<'a> {
    /// Each by its own solve from scratch.
    Scratch,
    /// Each from the given unknowns, else from scratch.
    Guesses(Vec<DVector<f64>>),
    /// Each followed from its solution in this iterate; where that folds, on the lowest
    /// branch the space finds ([`Intervals::lowest_branch`]).
    Follow(&'a Iterate),
}

/// Interval `k` solved at the knot velocities `to`, followed from its solution in `it`: by
/// Newton from the first-order prediction, and where that fails by continuation along the
/// straight line between the two pairs of velocities, each step predicted from the last
/// solution. So the piece stays in its winding class; `Err` if the path folds.
fn follow<I: Intervals>(intervals: &I, k: usize, it: &Iterate, to: Pair) -> Result<Sensitivity> {
    let h = intervals.length(k);
    let from = pair(&it.velocities, k);
    let change = [to[0] - from[0], to[1] - from[1]];
    let mut current = it.solved[k].clone();
    let mut error = None;
    let reached = continuation(1.0, 1.0, MIN_FOLLOW_STEP, |lambda, next| {
        let step = next - lambda;
        let guess = current.predict(&(&change[0] * step), &(&change[1] * step), h);
        let v = if next >= 1.0 {
            [to[0].clone(), to[1].clone()]
        } else {
            [from[0] + &change[0] * next, from[1] + &change[1] * next]
        };
        match intervals.solve(k, [&v[0], &v[1]], Some(guess)) {
            Ok(solved) => {
                current = solved;
                true
            }
            Err(e) => {
                error = Some(e);
                false
            }
        }
    });
    if reached {
        Ok(current)
    } else {
        Err(error.unwrap_or(Error::HermiteFailed {
            interval: k,
            residual: f64::NAN,
        }))
    }
}

/// One iterate: knot velocities, each interval's solution and energy, and the C2 residuals.
pub(crate) struct Iterate {
    pub velocities: Vec<DVector<f64>>,
    pub solved: Vec<Sensitivity>,
    /// `Phi` of the Hermite spline through the keyframes with these knot velocities.
    pub energy: f64,
    residuals: Vec<DVector<f64>>,
    system: BlockTridiagonal<Dyn>,
    norm2: f64,
    /// The knot (index among the unknown ones) of the largest relative residual, and its size.
    worst: usize,
    relative: f64,
}

impl Iterate {
    /// Solves every interval at `velocities`: from scratch (as the interval's own solve
    /// chooses) at a start, or followed from the solution of the iterate `from`. `Err` names
    /// an interval that does not solve.
    fn at<I: Intervals + Sync>(
        intervals: &I,
        layout: &Layout,
        velocities: Vec<DVector<f64>>,
        from: Start<'_>,
    ) -> Result<Self> {
        let n = intervals.count();
        let solved: Vec<Sensitivity> = (0..n)
            .into_par_iter()
            .map(|k| {
                let v = pair(&velocities, k);
                Ok(match &from {
                    Start::Scratch => intervals.solve(k, v, None)?,
                    Start::Guesses(guesses) => intervals
                        .solve(k, v, Some(guesses[k].clone()))
                        .or_else(|_| intervals.solve(k, v, None))?,
                    Start::Follow(from) => {
                        follow(intervals, k, from, v).or_else(|_| intervals.lowest_branch(k, v))?
                    }
                })
            })
            .collect::<Result<_>>()?;
        let energy = solved.iter().map(|s| s.energy).sum();
        let lin: Vec<&Linearisation> = solved.iter().map(|s| &s.linearisation).collect();
        let d = Dyn(intervals.dimension());
        let (residuals, system, scales) = layout.assemble(&lin, d);
        let norm2 = residuals.iter().map(|r| r.norm_squared()).sum();
        let (worst, relative) = residuals
            .iter()
            .zip(&scales)
            .map(|(r, s)| r.amax() / s)
            .enumerate()
            .fold((0, 0.0), |best, (i, x)| {
                if x > best.1 || x.is_nan() {
                    (i, x)
                } else {
                    best
                }
            });
        Ok(Self {
            velocities,
            solved,
            energy,
            residuals,
            system,
            norm2,
            worst,
            relative,
        })
    }

    /// The error naming the knot of the largest C2 residual.
    fn failure(&self, layout: &Layout) -> Error {
        Error::SplineFailed {
            knot: layout.unknown_knots().start + self.worst,
            residual: self.residuals[self.worst].amax(),
        }
    }

    /// Whether the C2 conditions hold to the accepted tolerance.
    pub fn converged(&self) -> bool {
        self.relative <= C2_ACCEPT
    }

    /// The step `-(J + damping D)^-1 r`, with `J` the residuals' Jacobian (half the Hessian of
    /// `Phi`) and `D` the chord model's diagonal `4 (1/h_(k-1) + 1/h_k)` at each knot, which
    /// makes `damping` the same at every time scale. `None` if the system is singular.
    fn step(&self, layout: &Layout, lengths: &[f64], damping: f64) -> Option<Vec<DVector<f64>>> {
        let mut system = BlockTridiagonal {
            lower: self.system.lower.clone(),
            diag: self.system.diag.clone(),
            upper: self.system.upper.clone(),
        };
        if damping > 0.0 {
            for (diag, k) in system.diag.iter_mut().zip(layout.unknown_knots()) {
                let (before, after) = layout.neighbours(k);
                let weight: f64 = [before, after]
                    .iter()
                    .flatten()
                    .map(|&i| 4.0 / lengths[i])
                    .sum();
                let d = diag.nrows();
                *diag += DMatrix::identity(d, d) * (damping * weight);
            }
        }
        let rhs: Vec<DVector<f64>> = self.residuals.iter().map(|r| -r).collect();
        let step = layout.factor(&system)?.solve(&rhs)?;
        step.iter()
            .all(|s| s.iter().all(|x| x.is_finite()))
            .then_some(step)
    }

    /// The change of `Phi / 2` that its quadratic model predicts for `step`: `r.s + s.J s / 2`.
    fn predicted(&self, layout: &Layout, step: &[DVector<f64>]) -> f64 {
        let n = step.len();
        let cyclic = layout.ends == Ends::Periodic;
        let mut total = 0.0;
        for i in 0..n {
            let mut js = &self.system.diag[i] * &step[i];
            if i > 0 || (cyclic && n > 1) {
                js += &self.system.lower[i] * &step[(i + n - 1) % n];
            }
            if i + 1 < n || (cyclic && n > 1) {
                js += &self.system.upper[i] * &step[(i + 1) % n];
            }
            total += self.residuals[i].dot(&step[i]) + 0.5 * step[i].dot(&js);
        }
        total
    }
}

/// The minimum of `Phi` reached from the knot velocities `start` (given ones included), with
/// the intervals there solved as `from` says, to the relative C2 residual `target` (at least
/// [`C2_TARGET`]; above it, the iterate where the descent gets that near). `Err` names the
/// knot of the largest C2 residual where the descent stalls, or the interval whose Hermite
/// problem does not solve at the start.
pub(crate) fn descend<I: Intervals + Sync>(
    intervals: &I,
    layout: &Layout,
    start: Vec<DVector<f64>>,
    from: Start<'_>,
    target: f64,
) -> Result<Iterate> {
    let it = Iterate::at(intervals, layout, start, from)?;
    resume(intervals, layout, it, target)
}

/// [`descend`] on from the iterate `it`.
pub(crate) fn resume<I: Intervals + Sync>(
    intervals: &I,
    layout: &Layout,
    mut it: Iterate,
    target: f64,
) -> Result<Iterate> {
    let lengths: Vec<f64> = (0..intervals.count())
        .map(|k| intervals.length(k))
        .collect();
    // Newton's step first; damping only once a step is rejected.
    let mut damping = 0.0_f64;
    // The trial, energy and residual of the last progress (see STALL_TRIALS).
    let mut progress = (0, it.energy, it.relative);
    for trial in 0..MAX_TRIALS {
        if it.relative <= target || damping > MAX_DAMPING {
            break;
        }
        if it.energy < progress.1 * (1.0 - STALL_ENERGY) || it.relative < progress.2 / 2.0 {
            progress = (trial, it.energy, it.relative);
        } else if trial - progress.0 > STALL_TRIALS {
            break;
        }
        let raised = (damping * 4.0).max(MIN_DAMPING);
        let Some(step) = it.step(layout, &lengths, damping) else {
            damping = raised;
            continue;
        };
        let predicted = it.predicted(layout, &step);
        if predicted.is_nan() || predicted >= 0.0 {
            // Not a descent direction: the Hessian is not positive definite along it.
            damping = raised;
            continue;
        }
        let trial = layout.apply(&it.velocities, &step, 1.0);
        let Ok(next) = Iterate::at(intervals, layout, trial, Start::Follow(&it)) else {
            damping = raised;
            continue;
        };
        let actual = (next.energy - it.energy) / 2.0;
        let rounding = ENERGY_ROUNDING * it.energy.abs().max(next.energy.abs());
        let lower = actual <= SUFFICIENT_DECREASE * predicted;
        let flat = actual.abs() <= rounding && predicted.abs() <= rounding;
        if lower || (flat && next.norm2 < it.norm2) {
            let ratio = actual / predicted;
            it = next;
            if flat || ratio > 0.5 {
                damping = if damping / 4.0 < MIN_DAMPING {
                    0.0
                } else {
                    damping / 4.0
                };
            } else if ratio < 0.25 {
                damping = raised;
            }
        } else {
            damping = raised;
        }
    }
    if !(it.converged() || it.relative <= target) {
        return Err(it.failure(layout));
    }
    Ok(it)
}

/// The minimum reached from the first of `starts` whose descent converges (to `target`, as
/// [`descend`]); `Err` is the first start's error if none does.
pub(crate) fn first_minimum<I: Intervals + Sync>(
    intervals: &I,
    layout: &Layout,
    starts: impl IntoIterator<Item = (Vec<DVector<f64>>, Start<'static>)>,
    target: f64,
) -> Result<Iterate> {
    let mut first_error = None;
    for (start, from) in starts {
        match descend(intervals, layout, start, from, target) {
            Ok(it) => return Ok(it),
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    Err(first_error.unwrap_or(Error::SplineFailed {
        knot: 0,
        residual: f64::NAN,
    }))
}

/// Solves the C2 conditions for the knot velocities: `velocities` holds the given ones (clamped
/// ends) and zeros elsewhere. The minimum of `Phi` reached from the Euclidean cubic spline of the
/// chords (one Newton step on the linearised problem). Returns the knot velocities and each
/// interval's solution.
pub(crate) fn knot_velocities<I: Intervals + Sync>(
    intervals: &I,
    ends: Ends,
    velocities: Vec<DVector<f64>>,
) -> Result<(Vec<DVector<f64>>, Vec<Sensitivity>)> {
    let n = intervals.count();
    let d = intervals.dimension();
    let layout = Layout { ends, intervals: n };
    if layout.unknown_knots().is_empty() {
        let solved = (0..n)
            .map(|k| intervals.solve(k, pair(&velocities, k), None))
            .collect::<Result<Vec<_>>>()?;
        return Ok((velocities, solved));
    }
    let models: Vec<Linearisation> = (0..n)
        .map(|k| intervals.chord_model(k, &velocities))
        .collect();
    let (residuals, system, _) = layout.assemble(&models.iter().collect::<Vec<_>>(), Dyn(d));
    let rhs: Vec<DVector<f64>> = residuals.iter().map(|r| -r).collect();
    let step = layout
        .factor(&system)
        .and_then(|system| system.solve(&rhs))
        .ok_or(Error::SplineFailed {
            knot: 0,
            residual: f64::NAN,
        })?;
    let start = layout.apply(&velocities, &step, 1.0);
    let it = descend(intervals, &layout, start, Start::Scratch, C2_TARGET)?;
    Ok((it.velocities, it.solved))
}
