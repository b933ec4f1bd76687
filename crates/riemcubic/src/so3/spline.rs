//! Riemannian cubic splines on SO(3): Hermite (C1, velocities given) and C2 interpolation.

use nalgebra::{
    DMatrix, DVector, Matrix3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3, U3,
};

use crate::error::{Error, Result};
use crate::extrapolate::{self, Extrapolate};
use crate::numerics::assembly::{self, Ends, Intervals, Pair, Sensitivity};
use crate::numerics::block_tridiagonal::{BlockTridiagonal, Factored};
use crate::numerics::descent;
use crate::numerics::entries::{finite, largest};
use crate::serial::{self, Kind, Reader, Writer};
use crate::so3;
use crate::so3::beyond::Continuation;
use crate::so3::dense::{PackedChunk, PackedSegments, CHUNK_INTERVALS};
use crate::so3::hermite::{self, HermiteData};
use crate::so3::midpoint::{self, Unknowns};
use crate::so3::piece::{Piece, Solved};
use crate::so3::right_division::right_divide_into;
use crate::so3::rotation_vector_spline::{self, RotationVectorCubic};
use crate::so3::taylor::polynomials::Polynomials;
use crate::so3::taylor::{batch::BATCH, Accuracy, MidpointSeries, Segment, ROUGH};
use crate::tolerance::{Tolerance, C2_TARGET};
use crate::validate;
use rayon::prelude::*;
use std::sync::OnceLock;

mod c2;
use c2::{
    chords, model_guess, C2Problem, Layout, So3Intervals, HANDOVER, IMPATIENT_DAMPING, MIN_DAMPING,
    WINDOW_THRESHOLD,
};

/// Frame in which angular velocities and accelerations are expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Frame {
    /// Body frame: `x' = x hat(w)`.
    #[default]
    Body,
    /// Spatial (world) frame: `x' = hat(s) x`, `s = x w`.
    Spatial,
}

/// End conditions of a C2 interpolating spline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EndConditions {
    /// Zero covariant acceleration at both ends.
    Natural,
    /// Given body angular velocities at the first and last knots (rad/s).
    Clamped {
        /// Body angular velocity at the first knot.
        start: Vector3<f64>,
        /// Body angular velocity at the last knot.
        end: Vector3<f64>,
    },
    /// A closed motion: the first and last rotations agree and the motion is C2 across them.
    Periodic,
}

/// What to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// The rotation, as a quaternion `(x, y, z, w)` (four values).
    Rotation,
    /// The angular velocity `w` (rad/s).
    AngularVelocity,
    /// The covariant acceleration `D_t x'`: the derivative `w'` of the angular velocity (rad/s^2).
    AngularAcceleration,
    /// The covariant jerk `D_t^2 x'`: `w'' + w x w' / 2` in the body frame (rad/s^3).
    AngularJerk,
}

impl Quantity {
    /// How many values one sample of this quantity has.
    pub fn width(self) -> usize {
        match self {
            Quantity::Rotation => 4,
            _ => 3,
        }
    }
}

/// Splines whose intervals all turn through less than this (rad), between their keyframes and
/// at their knot velocities over their length, are taken as the joint iteration solves them;
/// harder ones are also descended from other starts (see [`RotationSpline::interpolate`]).
const HARD_ANGLE: f64 = std::f64::consts::FRAC_PI_2;
/// Where more than this share of the chords are beyond [`HARD_ANGLE`], the joint iteration's
/// first attempt is not made: in surveys it converged on none of 20 sets of steps of 120 to
/// 179 degrees and on none of 7 sets of 30 uniformly random rotations with more than this
/// share (on 5 of 53 with less), and on 1e4 large steps it cost a sixth of the construction.
const HARD_MAJORITY: f64 = 0.9;
/// A Riemannian cubic spline on SO(3) with the bi-invariant metric `<A, B> = tr(A^T B) / 2`.
///
/// On each knot interval the curve is a Riemannian cubic: a critical point of
/// `Phi = integral |D_t x'|^2 dt = integral |w'|^2 dt`, with `w` the body angular velocity.
/// Evaluating is O(1) per query after locating the interval: each interval stores the Taylor
/// coefficients of the integrator's steps.
#[derive(Clone, Debug)]
pub struct RotationSpline {
    times: Vec<f64>,
    /// `1 / (t_{k+1} - t_k)`: evaluation multiplies rather than divides.
    inverse_lengths: Vec<f64>,
    knot_velocities: Vec<Vector3<f64>>,
    /// The dense output of every interval, in the interval's scaled time.
    dense: PackedSegments,
    /// `Phi` on each interval, computed when first asked for: most uses never need it.
    energies: OnceLock<Vec<f64>>,
}
fn dynamic(v: &Vector3<f64>) -> DVector<f64> {
    DVector::from_column_slice(v.as_slice())
}

fn fixed(v: &DVector<f64>) -> Vector3<f64> {
    Vector3::from_column_slice(v.as_slice())
}

fn interval_data(
    times: &[f64],
    rotations: &[UnitQuaternion<f64>],
    v: &[Vector3<f64>],
    k: usize,
) -> HermiteData {
    let h = times[k + 1] - times[k];
    HermiteData {
        x0: rotations[k],
        x1: rotations[k + 1],
        w0: v[k] * h,
        w1: v[k + 1] * h,
    }
}

/// Whether a C2 spline through keyframes with chords `chords` ([`chords`]) and knot velocities
/// `velocities` is hard enough that the joint iteration may have found a critical point above
/// the minimum: an interval turns through more than [`HARD_ANGLE`] between its keyframes, or
/// its knot velocities do over its length.
fn is_hard(times: &[f64], velocities: &[Vector3<f64>], chords: &[Vector3<f64>]) -> bool {
    (0..chords.len()).any(|k| {
        let h = times[k + 1] - times[k];
        chords[k]
            .norm()
            .max(h * velocities[k].norm())
            .max(h * velocities[k + 1].norm())
            > HARD_ANGLE
    })
}

/// [`hermite::within_reach`], as the error naming interval `k`.
fn within_reach(data: &HermiteData, k: usize) -> Result<()> {
    hermite::within_reach(data).map_err(|turn| Error::BeyondReach { interval: k, turn })
}

/// The intervals `0..n` solved by `solve` and packed, on the current rayon thread pool, a
/// chunk of [`CHUNK_INTERVALS`] intervals at a time: each is packed while its intervals' series
/// are still in cache. The first failure by index is the one returned, so results and errors
/// do not depend on the number of threads.
fn solve_packed(
    n: usize,
    solve: impl Fn(std::ops::Range<usize>) -> Result<Vec<Solved>> + Sync + Send,
) -> Result<PackedSegments> {
    let chunks: Vec<Result<PackedChunk>> = (0..n.div_ceil(CHUNK_INTERVALS))
        .into_par_iter()
        .map(|c| {
            Ok(PackedChunk::new(solve(
                c * CHUNK_INTERVALS..n.min((c + 1) * CHUNK_INTERVALS),
            )?))
        })
        .collect();
    Ok(PackedSegments::from_chunks(
        chunks.into_iter().collect::<Result<_>>()?,
    ))
}

fn hermite_failure(interval: usize) -> impl Fn(f64) -> Error {
    move |residual| Error::HermiteFailed { interval, residual }
}

/// How evaluation treats the queries outside the knot span (there are none unless the
/// extrapolation allows them).
enum Beyond {
    Nan,
    Continued {
        before: Option<Continuation>,
        after: Option<Continuation>,
    },
}

impl Beyond {
    /// The polynomials, local variable and `1 / h` for the time `t` outside the span that
    /// starts at `first`; `None` for NaN.
    #[inline]
    fn at(&self, t: f64, first: f64) -> Option<(Polynomials<'_>, f64, f64)> {
        match self {
            Beyond::Nan => None,
            Beyond::Continued { before, after } => {
                let side = if t < first { before } else { after };
                let continuation = side.as_ref().expect("continued to every query beyond");
                Some(continuation.at(t))
            }
        }
    }
}

impl RotationSpline {
    /// The Hermite spline of the paper: on each interval the Riemannian cubic with the given
    /// rotations and body angular velocities (rad/s) at its ends; C1 at the knots.
    pub fn hermite(
        times: &[f64],
        rotations: &[UnitQuaternion<f64>],
        angular_velocities: &[Vector3<f64>],
    ) -> Result<Self> {
        Self::hermite_with_tolerance(times, rotations, angular_velocities, Tolerance::default())
    }

    /// [`Self::hermite`], its conditions met to `tol` rather than to the default accuracy.
    pub fn hermite_with_tolerance(
        times: &[f64],
        rotations: &[UnitQuaternion<f64>],
        angular_velocities: &[Vector3<f64>],
        tol: Tolerance,
    ) -> Result<Self> {
        validate::keyframes(times, rotations.len())?;
        validate::vectors("angular_velocities", angular_velocities, times.len())?;
        for k in 0..times.len() - 1 {
            within_reach(&interval_data(times, rotations, angular_velocities, k), k)?;
        }
        let dense = solve_packed(times.len() - 1, |intervals| {
            let data: Vec<HermiteData> = intervals
                .clone()
                .map(|k| interval_data(times, rotations, angular_velocities, k))
                .collect();
            let solved = data
                .chunks(BATCH)
                .flat_map(|data| midpoint::solve(data, tol));
            intervals
                .zip(solved)
                .map(|(k, solved)| solved.map_err(hermite_failure(k)))
                .collect()
        })?;
        Ok(Self::assemble(times, angular_velocities.to_vec(), dense))
    }

    /// The C2 interpolating spline: the minimiser of `Phi` over C1 interpolants of the rotations,
    /// with the given end conditions. Newton's method on the C2 conditions, with the Hermite
    /// solves inside and a block tridiagonal (cyclic if periodic) Jacobian solved in O(N).
    pub fn interpolate(
        times: &[f64],
        rotations: &[UnitQuaternion<f64>],
        ends: EndConditions,
    ) -> Result<Self> {
        Self::interpolate_with_tolerance(times, rotations, ends, Tolerance::default())
    }

    /// [`Self::interpolate`], its conditions met to `tol` rather than to the default accuracy.
    /// Hard keyframes (an interval turning through more than pi/2 between its keyframes or at
    /// its knot velocities) are descended at the default accuracy, which meets any `tol`, and
    /// finished at `tol`.
    pub fn interpolate_with_tolerance(
        times: &[f64],
        rotations: &[UnitQuaternion<f64>],
        ends: EndConditions,
        tol: Tolerance,
    ) -> Result<Self> {
        validate::keyframes(times, rotations.len())?;
        let n = times.len() - 1;
        let mut velocities = vec![Vector3::zeros(); n + 1];
        match ends {
            EndConditions::Clamped { start, end } => {
                validate::vectors("end_angular_velocities", &[start, end], 2)?;
                velocities[0] = start;
                velocities[n] = end;
            }
            EndConditions::Periodic => {
                let angle = so3::log(&so3::between(&rotations[0], &rotations[n])).norm();
                if angle > 1e-12 {
                    return Err(Error::NotPeriodic { angle });
                }
            }
            EndConditions::Natural => {}
        }
        let layout = Layout::new(ends, n);
        let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        if layout.unknown_knots().is_empty() {
            return Self::hermite_with_tolerance(times, rotations, &velocities, tol);
        }

        let chords = chords(rotations);
        model_guess(times, rotations, &chords, &layout, &h, &mut velocities)?;
        let problem = C2Problem {
            times,
            rotations,
            h: &h,
            layout: &layout,
            tol,
        };
        let of_sweep = |velocities, intervals: c2::Sweep| {
            let dense = intervals
                .into_intervals()
                .zip(rotations)
                .map(|(i, x0)| i.dense.into_solved(x0))
                .collect();
            Self::assemble(times, velocities, PackedSegments::new(dense))
        };
        // The joint iteration's solution, whether it is hard ([`is_hard`]) and, only if so,
        // whether it is a local minimum of `Phi`; if not `patient`, from the first attempt only.
        let joint = |patient: bool| {
            if !patient {
                problem.joint((velocities.clone(), None), IMPATIENT_DAMPING)
            } else if n > WINDOW_THRESHOLD {
                problem
                    .joint((velocities.clone(), None), IMPATIENT_DAMPING)
                    .or_else(|| {
                        let (v, unknowns) = problem.windowed(&velocities);
                        problem.joint((v, Some(unknowns)), MIN_DAMPING)
                    })
            } else {
                problem.joint((velocities.clone(), None), MIN_DAMPING)
            }
            .map(|(velocities, intervals)| {
                let hard = is_hard(times, &velocities, &chords);
                let minimum = hard && problem.is_local_minimum(&intervals);
                (of_sweep(velocities, intervals), hard, minimum)
            })
        };
        // Chords beyond HARD_ANGLE make the data hard at once: the joint iteration's critical
        // point need not be the minimum, and where it stalls it costs several descents, so
        // it is given only its impatient first attempt, and the rest if the descents fail;
        // where nearly every chord is hard, not even that (see HARD_MAJORITY).
        let hard = chords.iter().filter(|c| c.norm() > HARD_ANGLE).count();
        let hard_chords = hard > 0;
        let attempt = if hard as f64 > HARD_MAJORITY * n as f64 {
            None
        } else {
            joint(!hard_chords)
        };
        if let Some((fast, false, _)) = attempt {
            return Ok(fast);
        }
        // Hard data from here on, where scipy's curve is the bound and the descent's start.
        let rates = problem.rotation_vector_rates(&chords);
        let fast = match attempt {
            // A local minimum below scipy's curve is what the descent from scipy's start would
            // end at, or as good.
            Some((fast, _, true))
                if rates.as_ref().is_some_and(|rates| {
                    fast.energy() <= problem.rotation_vector_energy(&chords, rates)
                }) =>
            {
                return Ok(fast)
            }
            fast => fast.map(|(fast, ..)| fast),
        };
        // Hard data: descend from scipy's curve (from the model's guess where scipy has none),
        // and keep the lower of that minimum and the joint iteration's solution. scipy's start
        // ends below scipy's energy, and costs a fraction of the model's, whose pieces start
        // far from any minimum.
        let intervals = So3Intervals { times, rotations };
        let mut starts = Vec::new();
        if let Some(rates) = rates {
            // Each piece continued from scipy's (from a short head of it, else from its
            // flattened shape), so in its winding.
            let guesses = (0..n)
                .into_par_iter()
                .map(|k| {
                    let data = interval_data(times, rotations, &rates, k);
                    let cubic = RotationVectorCubic::new(&chords[k], &data.w0, &data.w1);
                    let guess = within_reach(&data, k)
                        .ok()
                        .and_then(|()| intervals.scipy_piece(&data, &cubic))
                        .unwrap_or_else(|| cubic.unknowns().into());
                    DVector::from_column_slice(guess.as_slice())
                })
                .collect();
            starts.push((
                rates.iter().map(dynamic).collect(),
                descent::Start::Guesses(guesses),
            ));
        }
        // The model's guess only without scipy's start (periodic ends): where scipy's start
        // failed, in the surveys it never succeeded, at several times the cost.
        if starts.is_empty() {
            starts.push((
                velocities.iter().map(dynamic).collect(),
                descent::Start::Scratch,
            ));
        }
        // The descent's minimum, finished by the joint iteration where that stays at it.
        let descended = descent::first_minimum(&intervals, &layout.shared, starts, HANDOVER)
            .and_then(|near| {
                if let Some((velocities, sweep)) = problem.finish(&near) {
                    let finished = of_sweep(velocities, sweep);
                    if finished.energy() <= near.energy {
                        return Ok(finished);
                    }
                }
                let lowest = descent::resume(&intervals, &layout.shared, near, C2_TARGET)?;
                let velocities: Vec<Vector3<f64>> = lowest.velocities.iter().map(fixed).collect();
                let unknowns: Vec<hermite::Unknowns> = lowest
                    .solved
                    .iter()
                    .map(|s| hermite::Unknowns::from_column_slice(s.unknowns.as_slice()))
                    .collect();
                let dense = problem.pieces(&velocities, &unknowns)?;
                Ok(Self::assemble(times, velocities, dense))
            });
        match (fast, descended) {
            // Within `tol` of the descent's energy (default: not above it), the fast
            // iteration's solution is the same minimum to the accuracy asked for.
            (Some(fast), Ok(lowest))
                if fast.energy() <= lowest.energy() * (1.0 + tol.tol().unwrap_or(0.0)) =>
            {
                Ok(fast)
            }
            (Some(fast), Err(_)) => Ok(fast),
            (_, Ok(lowest)) => Ok(lowest),
            // A critical point, not shown to be the minimum, rather than none; on long splines
            // its windows cost more than the descents (1e4 steps of 170 to 179 degrees: 15 s,
            // to fail), so only on short ones.
            (None, Err(error)) if hard_chords && n <= WINDOW_THRESHOLD => {
                joint(true).map(|(fast, ..)| fast).ok_or(error)
            }
            (None, Err(error)) => Err(error),
        }
    }

    fn assemble(times: &[f64], knot_velocities: Vec<Vector3<f64>>, dense: PackedSegments) -> Self {
        let inverse_lengths = times.windows(2).map(|w| 1.0 / (w[1] - w[0])).collect();
        Self {
            times: times.to_vec(),
            inverse_lengths,
            knot_velocities,
            dense,
            energies: OnceLock::new(),
        }
    }

    /// The spline as bytes (its knots and solved dense output), which [`Self::from_bytes`]
    /// reads back into a spline that evaluates bit for bit as this one, without solving.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(Kind::Rotation);
        self.write_to(&mut w);
        w.finish()
    }

    /// The spline saved by [`Self::to_bytes`]; [`Error::InvalidBytes`] for anything else.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let mut r = Reader::new(bytes, Kind::Rotation)?;
        let spline = Self::read_from(&mut r)?;
        r.finish()?;
        Ok(spline)
    }

    pub(crate) fn write_to(&self, w: &mut Writer) {
        w.f64s(self.times.iter().copied());
        w.vectors(&self.knot_velocities);
        self.dense.write_to(w);
    }

    pub(crate) fn read_from(r: &mut Reader<'_>) -> Result<Self> {
        let times = r.f64s("a knot time")?;
        let knot_velocities = r.vectors::<3>("a knot velocity")?;
        validate::keyframes(&times, knot_velocities.len())
            .map_err(|e| serial::invalid(format!("the knots are not a spline's: {e}")))?;
        let dense = PackedSegments::read_from(r, times.len() - 1)?;
        Ok(Self::assemble(&times, knot_velocities, dense))
    }

    /// The knot times (s).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The body angular velocities at the knots (rad/s): given or solved for.
    pub fn knot_angular_velocities(&self) -> &[Vector3<f64>] {
        &self.knot_velocities
    }

    /// The interval holding `t` (in the span; see [`validate::interval`]) and the scaled
    /// time in it.
    #[inline]
    fn locate(&self, t: f64, hint: usize) -> (usize, f64) {
        let k = validate::interval(&self.times, t, hint);
        (k, (t - self.times[k]) * self.inverse_lengths[k])
    }

    /// Writes `value(polynomials, u, r)` for every time in `times` (in the span) into `W`
    /// values of `out` each: `polynomials` are those of the Taylor segment holding the time,
    /// `u` the local variable in it and `r` the inverse length of the knot interval. Sorted
    /// times reuse the interval of the time before. If `parallel`, long inputs are split across
    /// the current rayon thread pool.
    fn fill<const W: usize>(
        &self,
        times: &[f64],
        parallel: bool,
        beyond: &Beyond,
        out: &mut [f64],
        value: impl Fn(&Polynomials, f64, f64) -> [f64; W] + Sync,
    ) {
        let (first, last) = (self.times[0], self.times[self.times.len() - 1]);
        let run = |times: &[f64], out: &mut [f64]| {
            let mut hint = 0;
            // The last interval and its segment if it has only one: sorted times mostly stay
            // in it, and its coefficients are then not looked up again (measured at N = 1e4,
            // 1e5 sorted times: rotations about -3 %, velocities -11 to -14 %, accelerations
            // -6 to -11 %).
            let mut only = (usize::MAX, None);
            for (&t, chunk) in times.iter().zip(out.chunks_exact_mut(W)) {
                if !(t >= first && t <= last) {
                    match beyond.at(t, first) {
                        Some((polynomials, u, r)) => {
                            chunk.copy_from_slice(&value(&polynomials, u, r))
                        }
                        None => chunk.fill(f64::NAN),
                    }
                    continue;
                }
                let (k, s) = self.locate(t, hint);
                hint = k;
                if only.0 != k {
                    only = (k, self.dense.only(k));
                }
                let (polynomials, u) = match only.1 {
                    Some((polynomials, start, inverse_length)) => {
                        (polynomials, (s - start) * inverse_length)
                    }
                    None => self.dense.at(k, s),
                };
                chunk.copy_from_slice(&value(&polynomials, u, self.inverse_lengths[k]));
            }
        };
        const CHUNK: usize = 4096;
        if !parallel || times.len() <= CHUNK {
            run(times, out);
        } else {
            times
                .par_chunks(CHUNK)
                .zip(out.par_chunks_mut(CHUNK * W))
                .for_each(|(t, o)| run(t, o));
        }
    }

    /// [`Self::fill`] with a body-frame vector `body(polynomials, u, r)`, in `frame`.
    fn fill_vector(
        &self,
        times: &[f64],
        parallel: bool,
        beyond: &Beyond,
        frame: Frame,
        out: &mut [f64],
        body: impl Fn(&Polynomials, f64, f64) -> Vector3<f64> + Sync,
    ) {
        match frame {
            Frame::Body => self.fill(times, parallel, beyond, out, |p, u, r| body(p, u, r).into()),
            Frame::Spatial => self.fill(times, parallel, beyond, out, |p, u, r| {
                (UnitQuaternion::new_normalize(p.quaternion(u)) * body(p, u, r)).into()
            }),
        }
    }

    /// Evaluates `quantity` at every time in `times`, writing `quantity.width()` values per
    /// time into `out` (rotations as `(x, y, z, w)`). Times must lie in `[t_0, t_N]` (see
    /// [`Self::extrapolate_into`] for times beyond); in any order, but sorted times are
    /// fastest. Long inputs are split across the current rayon thread pool; the result does
    /// not depend on the number of threads.
    pub fn evaluate_into(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
        out: &mut [f64],
    ) -> Result<()> {
        self.evaluate(times, quantity, frame, Extrapolate::Refuse, true, out)
    }

    /// [`Self::evaluate_into`] on the calling thread alone, with the same result: for callers
    /// that would run one thread anyway, without handing the work to a thread pool.
    pub fn evaluate_into_on_this_thread(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
        out: &mut [f64],
    ) -> Result<()> {
        self.evaluate(times, quantity, frame, Extrapolate::Refuse, false, out)
    }

    /// [`Self::evaluate_into`] with times outside `[t_0, t_N]` treated as `extrapolate` says.
    /// Inside the span the values are those of [`Self::evaluate_into`], to the last bit.
    pub fn extrapolate_into(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
        extrapolate: Extrapolate,
        out: &mut [f64],
    ) -> Result<()> {
        self.evaluate(times, quantity, frame, extrapolate, true, out)
    }

    /// [`Self::extrapolate_into`] on the calling thread alone, with the same result.
    pub fn extrapolate_into_on_this_thread(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
        extrapolate: Extrapolate,
        out: &mut [f64],
    ) -> Result<()> {
        self.evaluate(times, quantity, frame, extrapolate, false, out)
    }

    fn evaluate(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
        extrapolate: Extrapolate,
        parallel: bool,
        out: &mut [f64],
    ) -> Result<()> {
        let width = quantity.width();
        validate::output(out, width, times.len())?;
        let times = extrapolate::queries(&self.times, times, extrapolate)?;
        let beyond = self.beyond(&times, extrapolate)?;
        let (times, beyond) = (&*times, &beyond);
        match quantity {
            Quantity::Rotation => self.fill(times, parallel, beyond, out, |p, u, _| {
                UnitQuaternion::new_normalize(p.quaternion(u)).coords.into()
            }),
            Quantity::AngularVelocity => {
                self.fill_vector(times, parallel, beyond, frame, out, |p, u, r| {
                    p.velocity_derivative::<0>(u) * r
                })
            }
            Quantity::AngularAcceleration => {
                self.fill_vector(times, parallel, beyond, frame, out, |p, u, r| {
                    p.velocity_derivative::<1>(u) * (r * r)
                })
            }
            Quantity::AngularJerk => {
                self.fill_vector(times, parallel, beyond, frame, out, |p, u, r| {
                    let w = p.velocity_derivative::<0>(u) * r;
                    let dw = p.velocity_derivative::<1>(u) * (r * r);
                    p.velocity_derivative::<2>(u) * (r * r * r) + 0.5 * w.cross(&dw)
                })
            }
        }
        Ok(())
    }

    /// What the queries outside the span (after [`extrapolate::queries`]) evaluate to: NaN,
    /// or the end intervals continued as far as the queries reach.
    fn beyond(&self, times: &[f64], extrapolate: Extrapolate) -> Result<Beyond> {
        if extrapolate == Extrapolate::Nan {
            return Ok(Beyond::Nan);
        }
        let [before, after] = extrapolate::reach(&self.times, times);
        let last = self.inverse_lengths.len() - 1;
        let continued = |(index, time): (usize, f64), k: usize, from: f64| {
            let (origin, r) = (self.times[k], self.inverse_lengths[k]);
            Continuation::new(self.dense.at(k, from), from, (time - origin) * r, origin, r)
                .ok_or(Error::TooFarBeyond { index, time })
        };
        Ok(Beyond::Continued {
            before: before.map(|q| continued(q, 0, 0.0)).transpose()?,
            after: after.map(|q| continued(q, last, 1.0)).transpose()?,
        })
    }

    /// The rotation at `t`.
    pub fn rotation(&self, t: f64) -> Result<UnitQuaternion<f64>> {
        let mut out = [0.0; 4];
        self.evaluate_into_on_this_thread(&[t], Quantity::Rotation, Frame::Body, &mut out)?;
        Ok(UnitQuaternion::new_unchecked(Quaternion::from(out)))
    }

    fn vector(&self, t: f64, quantity: Quantity, frame: Frame) -> Result<Vector3<f64>> {
        let mut out = Vector3::zeros();
        self.evaluate_into_on_this_thread(&[t], quantity, frame, out.as_mut_slice())?;
        Ok(out)
    }

    /// The angular velocity at `t` (rad/s).
    pub fn angular_velocity(&self, t: f64, frame: Frame) -> Result<Vector3<f64>> {
        self.vector(t, Quantity::AngularVelocity, frame)
    }

    /// The covariant acceleration `D_t x'` at `t`, as the vector `w'` (rad/s^2).
    pub fn angular_acceleration(&self, t: f64, frame: Frame) -> Result<Vector3<f64>> {
        self.vector(t, Quantity::AngularAcceleration, frame)
    }

    /// The covariant jerk `D_t^2 x'` at `t` (rad/s^3): `w'' + w x w' / 2` in the body frame.
    pub fn angular_jerk(&self, t: f64, frame: Frame) -> Result<Vector3<f64>> {
        self.vector(t, Quantity::AngularJerk, frame)
    }

    /// Interval `k`'s body `w'` and covariant jerk `w'' + w x w' / 2` at its start and its end
    /// (`[[acceleration, jerk]; 2]`, unscaled): the one-sided values at its knots.
    pub(crate) fn interval_ends(&self, k: usize) -> [[Vector3<f64>; 2]; 2] {
        let r = self.inverse_lengths[k];
        [0.0, 1.0].map(|s| {
            let (p, u) = self.dense.at(k, s);
            let w = p.velocity_derivative::<0>(u) * r;
            let dw = p.velocity_derivative::<1>(u) * (r * r);
            [
                dw,
                p.velocity_derivative::<2>(u) * (r * r * r) + 0.5 * w.cross(&dw),
            ]
        })
    }

    /// `Phi` on each interval: `integral |w'|^2 dt` (rad^2/s^3).
    pub fn interval_energies(&self) -> Vec<f64> {
        self.energies
            .get_or_init(|| {
                // Phi = integral |W'(s)|^2 ds / h^3 in the scaled time s = (t - t_k) / h.
                (0..self.inverse_lengths.len())
                    .map(|k| {
                        let scaled: f64 = self
                            .dense
                            .segments(k)
                            .map(|p| p.acceleration_energy())
                            .sum();
                        scaled * self.inverse_lengths[k].powi(3)
                    })
                    .collect()
            })
            .clone()
    }

    /// `Phi = integral |w'|^2 dt` over `[t_0, t_N]` (rad^2/s^3).
    pub fn energy(&self) -> f64 {
        self.interval_energies().iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorted_times_in_one_call_evaluate_as_each_time_alone() {
        // Intervals of one segment and one of several (spun fast), so that the call takes both
        // the remembered segment and the lookup among several.
        let times = [0.0, 1.0, 2.0, 3.0, 4.0];
        let turn = |v: [f64; 3]| UnitQuaternion::from_scaled_axis(Vector3::from(v));
        let rotations = [
            turn([0.0, 0.0, 0.0]),
            turn([0.1, 0.05, 0.1]),
            turn([0.3, -0.1, 0.2]),
            turn([0.4, 0.0, 0.3]),
            turn([0.5, 0.05, 0.4]),
        ];
        let velocities = [
            Vector3::new(0.1, 0.05, 0.1),
            Vector3::new(0.1, 0.0, 0.1),
            Vector3::new(6.0, -3.0, 2.0),
            Vector3::new(0.1, 0.05, 0.1),
            Vector3::new(0.1, 0.05, 0.1),
        ];
        let spline = RotationSpline::hermite(&times, &rotations, &velocities).unwrap();
        let counts: Vec<usize> = (0..4).map(|k| spline.dense.segments(k).count()).collect();
        assert!(
            counts[0] == 1 && counts[3] == 1 && counts[1] > 1,
            "{counts:?}"
        );
        let t: Vec<f64> = (0..=4000).map(|i| f64::from(i) * 1e-3).collect();
        for quantity in [Quantity::Rotation, Quantity::AngularAcceleration] {
            let width = quantity.width();
            let mut all = vec![0.0; width * t.len()];
            spline
                .evaluate_into_on_this_thread(&t, quantity, Frame::Body, &mut all)
                .unwrap();
            for (t, all) in t.iter().zip(all.chunks_exact(width)) {
                let mut alone = vec![0.0; width];
                spline
                    .evaluate_into_on_this_thread(&[*t], quantity, Frame::Body, &mut alone)
                    .unwrap();
                assert_eq!(all, alone, "{quantity:?} at {t}");
            }
        }
        // And each value from the segment that holds its time: the angular velocity just
        // before and after every knot is the knot's.
        let knots: Vec<f64> = (0..times.len())
            .flat_map(|k| [times[k] - 1e-9, times[k] + 1e-9])
            .filter(|t| (times[0]..=times[4]).contains(t))
            .collect();
        let mut w = vec![0.0; 3 * knots.len()];
        spline
            .evaluate_into_on_this_thread(&knots, Quantity::AngularVelocity, Frame::Body, &mut w)
            .unwrap();
        for (t, w) in knots.iter().zip(w.chunks_exact(3)) {
            let given = velocities[t.round() as usize];
            let error = (Vector3::from_column_slice(w) - given).amax();
            assert!(error < 1e-6 * given.amax(), "at {t}: {w:?} against {given}");
        }
    }

    #[test]
    fn intervals_in_every_chunk_evaluate_as_each_interval_alone() {
        // Solved and packed a chunk at a time, over several chunks and a partial last one:
        // each interval of the spline gives the same bits as the spline of that interval alone.
        let n = 2 * CHUNK_INTERVALS + 9;
        let wave = |k: usize, f: f64| (k as f64 * f).sin();
        let times: Vec<f64> = (0..=n).map(|k| k as f64 + 0.3 * wave(k, 0.7)).collect();
        let rotations: Vec<UnitQuaternion<f64>> = (0..=n)
            .map(|k| {
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    0.3 * k as f64,
                    wave(k, 0.2),
                    0.5 * wave(k, 0.45),
                ))
            })
            .collect();
        let velocities: Vec<Vector3<f64>> = (0..=n)
            .map(|k| Vector3::new(0.3, 0.2 * wave(k, 0.9), -0.1 * wave(k, 0.3)))
            .collect();
        let spline = RotationSpline::hermite(&times, &rotations, &velocities).unwrap();
        for k in 0..n {
            let alone = RotationSpline::hermite(
                &times[k..k + 2],
                &rotations[k..k + 2],
                &velocities[k..k + 2],
            )
            .unwrap();
            // The upper knot belongs to the next interval in the whole spline.
            let t: Vec<f64> = (0..4)
                .map(|i| times[k] + (times[k + 1] - times[k]) * f64::from(i) / 4.0)
                .collect();
            for quantity in [Quantity::Rotation, Quantity::AngularVelocity] {
                let mut values = [vec![0.0; quantity.width() * t.len()], vec![]];
                values[1] = values[0].clone();
                for (s, v) in [&spline, &alone].into_iter().zip(&mut values) {
                    s.evaluate_into_on_this_thread(&t, quantity, Frame::Body, v)
                        .unwrap();
                }
                assert_eq!(values[0], values[1], "{quantity:?} on interval {k}");
            }
        }
    }
}
