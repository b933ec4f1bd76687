//! Riemannian cubic splines on SO(3): Hermite (C1, velocities given) and C2 interpolation.

use nalgebra::{
    DMatrix, DVector, Matrix3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3, U3,
};

use crate::error::{Error, Result};
use crate::extrapolate::{self, Extrapolate};
use crate::numerics::assembly::{self, Ends, Intervals, Pair, Sensitivity};
use crate::numerics::block_tridiagonal::Factored;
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
use crate::validate;
use rayon::prelude::*;
use std::sync::OnceLock;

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

/// C2 residuals relative to this (with the intervals' acceleration scales as floor) end the
/// iteration.
const C2_TARGET: f64 = 1e-13;
/// C2 residuals relative to this count as converged.
const C2_ACCEPT: f64 = 1e-10;
/// The rough phase of the joint iteration ends at C2 and Hermite residuals of this relative
/// size; one more Newton step from there lands within the rough flows' truncation error.
const ROUGH_C2_TARGET: f64 = 1e-5;
/// ... or at the first shot, from the fourth-order model's guess, if its residuals are below
/// this: Newton's step then lands at about `e^2 / 100` and each accurate sweep with the
/// shot's derivatives gains a factor of about `e / 50`, so the polish converges in three
/// sweeps (four from 1e-2). Measured on the benchmark's splines, whose first C2 residual is
/// 2.2e-3, 3.2e-3 and 5.2e-3 at N = 1e2, 1e4 and 1e5: at 1e4, 1.3e-7, 2.2e-11 and 2.0e-15.
const DIRECT_C2_TARGET: f64 = 1e-2;
/// Newton steps after the accurate sweep of the joint iteration, with the last rough derivatives.
const POLISH_ITERATIONS: usize = 4;
/// Splines whose intervals all turn through less than this (rad), between their keyframes and
/// at their knot velocities over their length, are taken as the joint iteration solves them;
/// harder ones are also descended from other starts (see [`RotationSpline::interpolate`]).
const HARD_ANGLE: f64 = std::f64::consts::FRAC_PI_2;
/// Iterations on the model for the first guess of the knot velocities: the first from rest
/// (the Euclidean spline of the chords; at rest the fourth-order model is the second-order
/// one, every term along the chord), then one on the fourth-order model. On the benchmark's
/// splines at N = 1e4 that leaves a first C2 residual of 3.2e-3 (1.7e-2 with the second-order
/// model); a third iteration 1.7e-3, which changed no iteration count after it (measured).
const MODEL_ITERATIONS: usize = 2;
const MAX_ITERATIONS: usize = 50;
const MIN_DAMPING: f64 = 1.0 / 1024.0;
/// Splines with more intervals than this are solved in windows when the joint iteration on the
/// whole needs heavy damping: one hard interval then no longer holds back every other.
const WINDOW_THRESHOLD: usize = 64;
/// The intervals whose knot velocities a window provides, and the intervals on each side that
/// only shield them from the window's own (natural) ends. The influence of an end decays like
/// `0.27^k` over `k` knots of a cubic spline, so 16 leave about 1e-9 of it.
const WINDOW_CORE: usize = 32;
const WINDOW_MARGIN: usize = 16;
/// The joint iteration on a spline longer than [`WINDOW_THRESHOLD`] hands over to the windows
/// once its damping falls below this.
const IMPATIENT_DAMPING: f64 = 1.0 / 8.0;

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

/// One interval's solution linearised in the knot velocities (unscaled units): `w'` at its
/// start and end and their derivatives with respect to the velocities at its two knots.
type Linearisation = assembly::Linearisation<U3>;

/// An interval's derivatives solved by the implicit function theorem, from one rough shot
/// from its midpoint: the same for every accurate residual that the polish takes with them.
///
/// With `F` the Hermite residual (`[W(0) - W0, W(1) - W1, log(...)]`), `J = F_p` its Jacobian
/// and `Z = J B` its derivative along the shot's basis `B`, the unknowns move by `-J^-1 F`
/// at fixed knot velocities and by `J^-1 [dW0; dW1; 0]` at zero residual, and `J^-1 = B Z^-1`.
struct Response {
    /// `[B; Y] Z^-1` by columns: `J^-1` (the unknowns per unit of residual, rows 0..9) over
    /// the scaled `W'(0)` and `W'(1)` per unit of residual (their derivatives along `B` times
    /// `Z^-1`, rows 9..15). In single precision: a rough shot's derivatives are good to 1e-4
    /// at best, which rounding to 6e-8 does not change, and at half the size the slots cost
    /// less memory traffic (measured: natural spline at 1e4 66.4 -> 63.9 ms, knot velocities
    /// at N = 1000 within 8.5e-16 rad/s of the double-precision ones). An entry beyond single
    /// precision's range makes the interval's correction non-finite, and its shot fails.
    stacked: [[f32; 15]; 9],
}

impl Response {
    /// Room for a response, before a fill writes it.
    fn zeros() -> Self {
        Self {
            stacked: [[0.0; 15]; 9],
        }
    }

    /// Computes the response of `shot` in place; false if its `Z` is singular.
    fn fill(&mut self, shot: &midpoint::Shot, accelerations: &midpoint::Accelerations) -> bool {
        // Y is the derivatives of the accelerations along B.
        let (b, y) = (&shot.basis.data.0, &accelerations.along_basis.data.0);
        let mut x = SMatrix::<f64, 15, 9>::zeros();
        let regular = right_divide_into::<15, 24>(
            |j, column| {
                column[..9].copy_from_slice(&b[j]);
                column[9..].copy_from_slice(&y[j]);
            },
            &shot.along_basis,
            &mut x,
        );
        for (out, column) in self.stacked.iter_mut().zip(&x.data.0) {
            for (o, c) in out.iter_mut().zip(column) {
                *o = *c as f32;
            }
        }
        regular
    }

    /// `J^-1` applied to `v`, in its first 9 entries, and the accelerations' derivatives
    /// applied to it, in the last 6.
    fn apply(&self, v: &SVector<f64, 9>) -> SVector<f64, 15> {
        combination(&self.stacked, v.as_slice())
    }

    /// The unknowns moved by the scaled velocity changes `dv` at the start (`knot = 0`) or
    /// end (`1`): columns `3 knot..3 knot + 3` of `J^-1` times `dv`.
    fn unknowns_per_velocity(&self, knot: usize, dv: &Vector3<f64>) -> Unknowns {
        combination(&self.stacked[3 * knot..3 * knot + 3], dv.as_slice())
    }

    /// The derivatives of the scaled `W'` at the start (`end = 0`) and the end (`1`) with
    /// respect to the scaled knot velocities at the start (`knot = 0`) and the end (`1`),
    /// `[end][knot]`, each 3 x 3 by columns.
    fn acceleration_blocks(&self) -> AccelerationBlocks {
        std::array::from_fn(|end| {
            std::array::from_fn(|knot| {
                std::array::from_fn(|i| self.stacked[3 * knot + i / 3][9 + 3 * end + i % 3])
            })
        })
    }
}

/// [`Response::acceleration_blocks`].
type AccelerationBlocks = [[[f32; 9]; 2]; 2];

/// One of the [`AccelerationBlocks`] in unscaled units, for an interval of length `h`.
fn acceleration_derivative(block: &[f32; 9], h: f64) -> Matrix3<f64> {
    let inverse = h.recip();
    Matrix3::from_column_slice(&block.map(|x| f64::from(x) * inverse))
}

/// The first `R` rows of the single-precision `columns` combined with the coefficients `x`, in
/// double precision.
fn combination<const R: usize>(columns: &[[f32; 15]], x: &[f64]) -> SVector<f64, R> {
    let mut out = SVector::<f64, R>::zeros();
    for (column, x) in columns.iter().zip(x) {
        for (o, c) in out.iter_mut().zip(column) {
            *o += f64::from(*c) * x;
        }
    }
    out
}

/// The intervals of one sweep of the C2 iteration, in storage that the next sweep into it
/// reuses: on a long spline, an array of them (about 2 kB each) allocated afresh for every
/// sweep is mapped and page-faulted in every time (measured at N = 1e5: 315k page faults and
/// 0.5 s of system time per natural spline).
///
/// Beside the slots, in order, what the serial passes read of each interval: its [`Measured`]
/// fields for the measures, and its response's [`Response::acceleration_blocks`] for the Newton
/// systems. Read from slots about 900 B apart, every such pass waited on memory (measured at
/// N = 1e5: each measure took 9-11 ms and each Newton step 18-19; at 1e4, 0.5 and 1.2 ms).
struct Sweep {
    slots: Vec<Slot>,
    measured: Vec<Measured>,
    blocks: Vec<AccelerationBlocks>,
}

/// One interval of a sweep, with the derivatives of the sweep's last rough fill, which the
/// accurate fills keep and read in place.
struct Slot {
    interval: Option<Interval>,
    response: Response,
}

impl Sweep {
    fn new() -> Self {
        Self {
            slots: Vec::new(),
            measured: Vec::new(),
            blocks: Vec::new(),
        }
    }

    /// Fills the sweep with rough shots `f` over the intervals `0..n` on the current rayon
    /// thread pool, each writing its response in place. False if any fails; the sweep then
    /// holds nothing to read.
    fn fill_rough(
        &mut self,
        n: usize,
        f: impl Fn(usize, &mut Response) -> Option<Interval> + Sync + Send,
    ) -> bool {
        if self.slots.len() != n {
            // Each slot written once: filling the storage with empty slots first would write
            // it twice (16 MB at N = 1e4).
            let (slots, (measured, blocks)): (Vec<Slot>, (Vec<_>, Vec<_>)) = (0..n)
                .into_par_iter()
                .map(|k| {
                    let mut response = Response::zeros();
                    let interval = f(k, &mut response);
                    let measured = interval.as_ref().map(Measured::of);
                    let blocks = response.acceleration_blocks();
                    (Slot { interval, response }, (measured, blocks))
                })
                .unzip();
            let Some(measured) = measured.into_iter().collect() else {
                return false;
            };
            (self.slots, self.measured, self.blocks) = (slots, measured, blocks);
            return true;
        }
        self.slots
            .par_iter_mut()
            .zip(self.measured.par_iter_mut())
            .zip(self.blocks.par_iter_mut())
            .enumerate()
            .for_each(|(k, ((slot, measured), blocks))| {
                slot.interval = f(k, &mut slot.response);
                if let Some(interval) = &slot.interval {
                    *measured = Measured::of(interval);
                }
                *blocks = slot.response.acceleration_blocks();
            });
        self.slots.iter().all(|slot| slot.interval.is_some())
    }

    /// Refills a filled sweep with accurate flows `f` over its intervals, in place, a batch of
    /// [`BATCH`] consecutive slots at a time (fewer at the end): `f` is given the index of the
    /// first and the slots, each with its response and its interval to update (moving
    /// intervals of about 360 B in and out of the slots cost about 1 % of the natural spline's
    /// instructions, measured). False if any fails; the sweep then holds nothing to read.
    fn fill_accurate(&mut self, f: impl Fn(usize, &mut [Slot]) -> bool + Sync + Send) -> bool {
        self.slots
            .par_chunks_mut(BATCH)
            .zip(self.measured.par_chunks_mut(BATCH))
            .enumerate()
            .map(|(batch, (slots, measured))| {
                let updated =
                    slots.iter().all(|slot| slot.interval.is_some()) && f(batch * BATCH, slots);
                for (slot, measured) in slots.iter_mut().zip(measured) {
                    match (&slot.interval, updated) {
                        (Some(interval), true) => *measured = Measured::of(interval),
                        _ => slot.interval = None,
                    }
                }
                updated
            })
            .reduce(|| true, |a, b| a && b)
    }

    /// The intervals of a filled sweep.
    fn iter(&self) -> impl Iterator<Item = &Interval> {
        self.slots
            .iter()
            .map(|slot| slot.interval.as_ref().expect("a filled sweep"))
    }

    /// The [`Measured`] fields of a filled sweep's intervals.
    fn measured(&self) -> &[Measured] {
        &self.measured
    }

    /// The [`Response::acceleration_blocks`] of a filled sweep's intervals.
    fn blocks(&self) -> &[AccelerationBlocks] {
        &self.blocks
    }

    fn into_intervals(self) -> impl Iterator<Item = Interval> {
        self.slots
            .into_iter()
            .map(|slot| slot.interval.expect("a filled sweep"))
    }

    /// Interval `k`'s unknowns and their Newton step for the step `dv` in the knot velocities
    /// at its ends.
    fn step_of(
        &self,
        k: usize,
        dv: (&Vector3<f64>, &Vector3<f64>),
        h: f64,
    ) -> (Unknowns, Unknowns) {
        let Slot { interval, response } = &self.slots[k];
        let interval = interval.as_ref().expect("a filled sweep");
        (interval.unknowns, interval.step(response, dv, h))
    }
}

/// One interval of the C2 iteration, linearised at its current unknowns and knot velocities;
/// the derivatives of its accelerations are its slot's [`Response`], read where the Newton
/// system is assembled (a copy here, 288 B a slot, cost about 4 % of the natural spline's time
/// at 1e4 in memory traffic, measured).
struct Interval {
    unknowns: Unknowns,
    /// The Newton correction of the unknowns at fixed knot velocities, `-F_p^-1 F`.
    correction: Unknowns,
    /// `w'` (unscaled) at the start and the end as they are, and linearised with the
    /// correction applied.
    current: [Vector3<f64>; 2],
    corrected: [Vector3<f64>; 2],
    /// [`assembly::acceleration_scale`] of the interval.
    scale: f64,
    /// [`HermiteData::velocity_scale`] of its data.
    velocity_scale: f64,
    /// The Hermite residual's max-norm relative to the data's velocity scale.
    hermite_residual: f64,
    /// `kappa` of [`C2Problem::corrected`], set by the accurate sweep (infinite before it: no
    /// corrections in the series).
    curvature: f64,
    dense: Dense,
}

/// An interval's dense output: none for rough shots; an accurate flow's segments;
/// or the series of its one expansion, which the Newton corrections that follow can still
/// move ([`MidpointSeries::correct`]), with the unknowns it was expanded at.
enum Dense {
    Unrecorded,
    Segments(Vec<Segment>),
    Series(Box<MidpointSeries>, Unknowns),
}

impl Dense {
    /// The dense output of a recorded interval that starts at the rotation `x0`.
    fn into_solved(self, x0: &UnitQuaternion<f64>) -> Solved {
        match self {
            Dense::Segments(segments) => Solved::Piece(Piece::new(segments)),
            Dense::Series(series, _) => Solved::Series(series, *x0),
            Dense::Unrecorded => unreachable!("the last sweep records every interval"),
        }
    }
}

impl Interval {
    /// The Newton step of the unknowns, with the `response` of its slot, for the step
    /// `(dv0, dv1)` in the knot velocities at its ends.
    fn step(
        &self,
        response: &Response,
        (dv0, dv1): (&Vector3<f64>, &Vector3<f64>),
        h: f64,
    ) -> Unknowns {
        self.correction
            + response.unknowns_per_velocity(0, &(dv0 * h))
            + response.unknowns_per_velocity(1, &(dv1 * h))
    }

    /// The linearisation at `unknowns` from the residual `F` and the scaled `W'` at the ends
    /// there, and the `response` of a nearby shot.
    fn new(
        unknowns: Unknowns,
        residual: &SVector<f64, 9>,
        accelerations: &[Vector3<f64>; 2],
        response: &Response,
        dense: Dense,
        data: &HermiteData,
        h: f64,
    ) -> Option<Self> {
        let mut interval = Self {
            unknowns,
            correction: Unknowns::zeros(),
            current: [Vector3::zeros(); 2],
            corrected: [Vector3::zeros(); 2],
            scale: 0.0,
            velocity_scale: 0.0,
            hermite_residual: 0.0,
            curvature: f64::INFINITY,
            dense,
        };
        interval
            .linearise(unknowns, residual, accelerations, response, data, h)
            .then_some(interval)
    }

    /// [`Self::new`] in place, keeping the dense output and the curvature; false if not finite.
    fn linearise(
        &mut self,
        unknowns: Unknowns,
        residual: &SVector<f64, 9>,
        accelerations: &[Vector3<f64>; 2],
        response: &Response,
        data: &HermiteData,
        h: f64,
    ) -> bool {
        let moved = -response.apply(residual);
        let (correction, shift) = (moved.fixed_rows::<9>(0), moved.fixed_rows::<6>(9));
        let inverse_h2 = (h * h).recip();
        let current = [accelerations[0] * inverse_h2, accelerations[1] * inverse_h2];
        self.unknowns = unknowns;
        self.correction = correction.into();
        self.corrected = [
            current[0] + shift.fixed_rows::<3>(0) * inverse_h2,
            current[1] + shift.fixed_rows::<3>(3) * inverse_h2,
        ];
        self.current = current;
        self.velocity_scale = data.velocity_scale();
        self.scale = assembly::acceleration_scale(self.velocity_scale, h);
        self.hermite_residual = largest(residual) / self.velocity_scale;
        finite(&moved)
    }
}

/// SO(3)'s own first guess, beside the shared [`assembly::Linearisation::chord_model`].
impl Linearisation {
    /// The second- or fourth-order model of the interval with the given `chord` (see
    /// [`HermiteData::second_order_accelerations`] and
    /// [`hermite::FourthOrder::accelerations`]) with the derivatives of the Lie-algebra
    /// cubic, which do not depend on the data's velocities.
    fn model(data: &HermiteData, chord: Vector3<f64>, h: f64, fourth_order: bool) -> Self {
        let i = Matrix3::identity();
        let (start, end) = if fourth_order {
            data.fourth_order(chord).accelerations()
        } else {
            data.second_order_accelerations(chord)
        };
        Self {
            start: start / (h * h),
            end: end / (h * h),
            start_first: -4.0 * i / h,
            start_second: -2.0 * i / h,
            end_first: 2.0 * i / h,
            end_second: 4.0 * i / h,
            scale: assembly::acceleration_scale(data.velocity_scale(), h),
        }
    }
}

/// The shared assembly ([`assembly::Layout`]) seen with SO(3)'s fixed-size vectors.
struct Layout {
    ends: EndConditions,
    shared: assembly::Layout,
}

impl Layout {
    fn new(ends: EndConditions, intervals: usize) -> Self {
        let shared_ends = match ends {
            EndConditions::Natural => Ends::Natural,
            EndConditions::Clamped { .. } => Ends::Clamped,
            EndConditions::Periodic => Ends::Periodic,
        };
        Self {
            ends,
            shared: assembly::Layout {
                ends: shared_ends,
                intervals,
            },
        }
    }

    /// The knots whose velocities are unknown (one block row each).
    fn unknown_knots(&self) -> std::ops::Range<usize> {
        self.shared.unknown_knots()
    }

    /// The Newton step for every knot (zero at the known ones) with the factored `system`,
    /// `None` if singular.
    fn step(&self, system: &Factored<U3>, residuals: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
        let rhs: Vec<Vector3<f64>> = residuals.iter().map(|r| -r).collect();
        let step = system.solve(&rhs)?;
        let zeros = vec![Vector3::zeros(); self.shared.intervals + 1];
        Some(self.shared.apply(&zeros, &step, 1.0))
    }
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

/// The residuals of one iterate of the C2 iteration.
struct Measure {
    /// C2 residuals from the corrected linearisation: the right-hand side of the Newton system.
    residuals: Vec<Vector3<f64>>,
    /// The max-norms of the C2 residuals as they are.
    sizes: Vec<f64>,
    /// Scales of the C2 residuals: the larger of `|w'|` on either side and the intervals'
    /// acceleration scales.
    scales: Vec<f64>,
    /// The sum of the squared relative Hermite residuals.
    hermite_squares: f64,
    /// The largest relative C2 residual and the largest relative Hermite residual.
    c2: f64,
    hermite: f64,
}

impl Measure {
    /// The merit of the iterate with its C2 residuals relative to `scales` (those of this
    /// iterate, or of the one a line search compares it with).
    fn merit(&self, scales: &[f64]) -> f64 {
        let c2: f64 = self
            .sizes
            .iter()
            .zip(scales)
            .map(|(r, s)| (r / s).powi(2))
            .sum();
        c2 + self.hermite_squares
    }
}

/// What [`C2Problem::measure`] reads of an [`Interval`].
#[derive(Clone, Copy)]
struct Measured {
    current: [Vector3<f64>; 2],
    corrected: [Vector3<f64>; 2],
    scale: f64,
    hermite_residual: f64,
}

impl Measured {
    fn of(interval: &Interval) -> Self {
        Self {
            current: interval.current,
            corrected: interval.corrected,
            scale: interval.scale,
            hermite_residual: interval.hermite_residual,
        }
    }
}

/// The C2 conditions of one spline, with the data it needs.
struct C2Problem<'a> {
    times: &'a [f64],
    rotations: &'a [UnitQuaternion<f64>],
    h: &'a [f64],
    layout: &'a Layout,
}

impl C2Problem<'_> {
    fn data(&self, v: &[Vector3<f64>], k: usize) -> HermiteData {
        interval_data(self.times, self.rotations, v, k)
    }

    /// The first guess of every interval's unknowns at the knot velocities `v`, in parallel.
    /// [`Self::data`] of the `n` intervals from `first` (at most [`BATCH`]), the last repeated
    /// to fill a batch.
    fn batch_data(&self, v: &[Vector3<f64>], first: usize, n: usize) -> [HermiteData; BATCH] {
        std::array::from_fn(|i| self.data(v, first + i.min(n - 1)))
    }

    fn first_guesses(&self, v: &[Vector3<f64>]) -> Vec<Unknowns> {
        (0..self.h.len())
            .into_par_iter()
            .map(|k| midpoint::first_guess(&self.data(v, k)))
            .collect()
    }

    /// The residuals at `intervals`.
    fn measure(&self, intervals: &Sweep) -> Measure {
        let each = intervals.measured();
        let shared = &self.layout.shared;
        let (residuals, _) = shared.residuals_of(
            |k| {
                let [start, end] = &each[k].corrected;
                (start, end, each[k].scale)
            },
            U3,
        );
        let (actual, scales) = shared.residuals_of(
            |k| {
                let [start, end] = &each[k].current;
                (start, end, each[k].scale)
            },
            U3,
        );
        let sizes: Vec<f64> = actual.iter().map(largest).collect();
        let c2 = sizes
            .iter()
            .zip(&scales)
            .map(|(r, s)| r / s)
            .fold(0.0, f64::max);
        let hermite = each.iter().map(|i| i.hermite_residual).fold(0.0, f64::max);
        let hermite_squares = each.iter().map(|i| i.hermite_residual.powi(2)).sum::<f64>();
        Measure {
            residuals,
            sizes,
            scales,
            hermite_squares,
            c2,
            hermite,
        }
    }

    /// The Newton system in the knot velocities of `intervals`, factored; `None` if singular.
    /// It comes from the intervals' responses (the derivatives of the current and the
    /// corrected accelerations alike), which only the rough fills change: the accurate sweeps
    /// after the last of them take their steps with the same factors.
    fn system(&self, intervals: &Sweep) -> Option<Factored<U3>> {
        let blocks = intervals.blocks();
        let system = self.layout.shared.system_of(
            |k, end| [0, 1].map(|knot| acceleration_derivative(&blocks[k][end][knot], self.h[k])),
            U3,
        );
        self.layout.shared.factor(&system)
    }

    /// Every interval shot roughly (with derivatives) from `unknowns`, into `sweep`; false if
    /// any shot fails.
    fn rough(
        &self,
        v: &[Vector3<f64>],
        unknowns: &[Unknowns],
        accuracy: Accuracy,
        sweep: &mut Sweep,
    ) -> bool {
        sweep.fill_rough(self.h.len(), |k, response| {
            let data = self.data(v, k);
            let mut shot = midpoint::Shot::zeros();
            let accelerations =
                midpoint::shoot_with_accelerations(&data, &unknowns[k], accuracy, &mut shot)?;
            if !response.fill(&shot, &accelerations) {
                return None;
            }
            Interval::new(
                unknowns[k],
                &shot.residual,
                &accelerations.values,
                response,
                Dense::Unrecorded,
                &data,
                self.h[k],
            )
        })
    }

    /// Every interval of the filled `sweep` integrated accurately from its unknowns moved by
    /// the Newton step `step` in the knot velocities (to `v`), with the derivatives of its
    /// last rough fill, each keeping its dense output and its `kappa` for [`Self::corrected`]:
    /// its landing over the step of its unknowns and knot velocities (relative to its
    /// velocity scale) squared, Newton's quadratic term or more. The steps are taken in the
    /// same pass (one of their own cost 12-13 ms of the natural spline at N = 1e5). Four
    /// intervals at a time: their expansions side by side
    /// ([`midpoint::accurate_series_batch`]). False if any flow fails.
    fn accurate(&self, (v, step): (&[Vector3<f64>], &[Vector3<f64>]), sweep: &mut Sweep) -> bool {
        sweep.fill_accurate(|first, slots| {
            let (mut unknowns, mut sizes) = ([Unknowns::zeros(); BATCH], [0.0; BATCH]);
            for (i, slot) in slots.iter().enumerate() {
                let (k, h) = (first + i, self.h[first + i]);
                let interval = slot.interval.as_ref().expect("a filled sweep");
                let change = interval.step(&slot.response, (&step[k], &step[k + 1]), h);
                let velocities = largest(&(step[k] * h)).max(largest(&(step[k + 1] * h)));
                sizes[i] = largest(&change).max(velocities) / interval.velocity_scale;
                unknowns[i] = interval.unknowns + change;
            }
            let n = slots.len();
            let data = self.batch_data(v, first, n);
            let series = midpoint::accurate_series_batch(&data[..n], &unknowns[..n]);
            for (i, (slot, accurate)) in slots.iter_mut().zip(series).enumerate() {
                let response = &slot.response;
                let Some(flown) =
                    self.flow_from(&data[i], first + i, &unknowns[i], response, accurate)
                else {
                    return false;
                };
                let curvature = flown.hermite_residual / (sizes[i] * sizes[i]);
                slot.interval = Some(Interval { curvature, ..flown });
            }
            true
        })
    }

    /// Interval `k`, with its `data`, integrated accurately from `unknowns`, linearised with
    /// `response`, keeping its series where one expansion covers it, else its segments.
    fn flow(
        &self,
        data: &HermiteData,
        k: usize,
        unknowns: &Unknowns,
        response: &Response,
    ) -> Option<Interval> {
        let accurate = midpoint::accurate_series(data, unknowns);
        self.flow_from(data, k, unknowns, response, accurate)
    }

    /// [`Self::flow`] with its series already expanded (`accurate`), if one covers it.
    fn flow_from(
        &self,
        data: &HermiteData,
        k: usize,
        unknowns: &Unknowns,
        response: &Response,
        accurate: Option<midpoint::AccurateSeries>,
    ) -> Option<Interval> {
        let (residual, accelerations, dense) = match accurate {
            Some((residual, accelerations, series)) => {
                (residual, accelerations, Dense::Series(series, *unknowns))
            }
            None => {
                let (residual, accelerations, segments) = midpoint::accurate(data, unknowns, true)?;
                (residual, accelerations, Dense::Segments(segments))
            }
        };
        Interval::new(
            *unknowns,
            &residual,
            &accelerations,
            response,
            dense,
            data,
            self.h[k],
        )
    }

    /// The filled `sweep` moved by the Newton step `step` in the knot velocities (to `v`) and the
    /// step of each interval's unknowns that follows, taken in the same pass over the sweep
    /// (a pass of its own cost 10-12 ms of the natural spline at N = 1e5): each interval whose
    /// series was recorded gets the step added to it, when the quadratic error `kappa |d|^2` of
    /// the corrections since its expansion stays below
    /// [`midpoint::LINEARISATION`] times the Hermite target (`kappa` is the interval's
    /// curvature from the accurate sweep, see [`Self::accurate`]; the same curvature is taken
    /// to bound the linearised accelerations, whose C2 target is ten times looser); any other
    /// is integrated again. Four intervals at a time: the series' corrections side by side
    /// ([`midpoint::correct_batch`]). False if any flow fails.
    fn corrected(&self, (v, step): (&[Vector3<f64>], &[Vector3<f64>]), sweep: &mut Sweep) -> bool {
        sweep.fill_accurate(|first, slots| {
            let n = slots.len();
            let data = self.batch_data(v, first, n);
            let (mut unknowns, mut changes) =
                ([Unknowns::zeros(); BATCH], [Unknowns::zeros(); BATCH]);
            let mut in_series = [false; BATCH];
            for (i, slot) in slots.iter().enumerate() {
                let (k, h) = (first + i, self.h[first + i]);
                let interval = slot.interval.as_ref().expect("a filled sweep");
                unknowns[i] =
                    interval.unknowns + interval.step(&slot.response, (&step[k], &step[k + 1]), h);
                changes[i] = unknowns[i] - interval.unknowns;
                if let Dense::Series(_, expanded) = &interval.dense {
                    let total = largest(&(unknowns[i] - *expanded)) / data[i].velocity_scale();
                    in_series[i] = interval.curvature * total * total
                        <= midpoint::LINEARISATION * hermite::TARGET;
                }
            }
            let mut series =
                slots.iter_mut().zip(in_series).map(|(slot, in_series)| {
                    match &mut slot.interval.as_mut()?.dense {
                        Dense::Series(series, _) if in_series => Some(&mut **series),
                        _ => None,
                    }
                });
            midpoint::correct_batch(std::array::from_fn(|_| series.next().flatten()), &changes);
            for (i, slot) in slots.iter_mut().enumerate() {
                let (k, h) = (first + i, self.h[first + i]);
                let interval = slot.interval.as_mut().expect("a filled sweep");
                if in_series[i] {
                    let Dense::Series(series, _) = &interval.dense else {
                        unreachable!("a corrected series");
                    };
                    let Some((residual, accelerations)) =
                        midpoint::series_residual(&data[i], series)
                    else {
                        return false;
                    };
                    let response = &slot.response;
                    if !interval.linearise(
                        unknowns[i],
                        &residual,
                        &accelerations,
                        response,
                        &data[i],
                        h,
                    ) {
                        return false;
                    }
                } else {
                    let Some(flown) = self.flow(&data[i], k, &unknowns[i], &slot.response) else {
                        return false;
                    };
                    *interval = Interval {
                        curvature: interval.curvature,
                        ..flown
                    };
                }
            }
            true
        })
    }

    /// Newton on the knot velocities and every interval's unknowns at once: each iteration one
    /// shot per interval, its Hermite residual eliminated by the implicit function theorem
    /// (the Schur complement of simultaneous shooting), so the system for the velocities is
    /// the same block tridiagonal one. Rough shots first, then one accurate sweep, whose
    /// series take the Newton steps after it with the last rough derivatives. `None` if it
    /// does not converge; the nested iteration then runs.
    fn joint(
        &self,
        (mut v, unknowns): (Vec<Vector3<f64>>, Option<Vec<Unknowns>>),
        min_damping: f64,
    ) -> Option<(Vec<Vector3<f64>>, Sweep)> {
        let n = self.h.len();
        let guesses = match unknowns {
            Some(unknowns) => unknowns,
            None => self.first_guesses(&v),
        };
        let mut intervals = Sweep::new();
        if !self.rough(&v, &guesses, ROUGH, &mut intervals) {
            return None;
        }
        let mut m = self.measure(&intervals);
        let mut iterations = 0;
        let direct = m.hermite <= DIRECT_C2_TARGET && m.c2 <= DIRECT_C2_TARGET;
        while !direct && (m.hermite > ROUGH_C2_TARGET || m.c2 > ROUGH_C2_TARGET) {
            iterations += 1;
            if iterations > MAX_ITERATIONS {
                return None;
            }
            let step = self.layout.step(&self.system(&intervals)?, &m.residuals)?;
            // Each trial refills the one sweep in place (a second one would double the
            // memory the iteration touches): what a shorter step needs is kept here.
            let steps: Vec<(Unknowns, Unknowns)> = (0..n)
                .map(|k| intervals.step_of(k, (&step[k], &step[k + 1]), self.h[k]))
                .collect();
            let mut damping = 1.0;
            loop {
                let trial_v: Vec<Vector3<f64>> =
                    v.iter().zip(&step).map(|(v, s)| v + s * damping).collect();
                let trial_unknowns: Vec<Unknowns> =
                    steps.iter().map(|(u, s)| u + s * damping).collect();
                if self.rough(&trial_v, &trial_unknowns, ROUGH, &mut intervals) {
                    let next = self.measure(&intervals);
                    if next.merit(&m.scales) < m.merit(&m.scales) {
                        v = trial_v;
                        m = next;
                        break;
                    }
                }
                damping *= 0.5;
                if damping < min_damping {
                    return None;
                }
            }
        }
        // The Newton step from the last rough shots, before any accurate flow: it lands within
        // the rough flows' truncation error (about 1e-9) of the solution, or straight from the
        // first shot at about the square of its residuals over 100. Each interval's step,
        // relative to its velocity scale, bounds the quadratic error of the corrections below.
        let system = self.system(&intervals)?;
        let step = self.layout.step(&system, &m.residuals)?;
        v.iter_mut().zip(&step).for_each(|(v, s)| *v += s);
        // The accurate sweep keeps each interval's series (or, where one expansion does not
        // cover it, its segments); the Newton steps after it are added to the series.
        if !self.accurate((&v, &step), &mut intervals) {
            return None;
        }
        m = self.measure(&intervals);
        let mut polished = 0;
        while !(m.hermite <= hermite::TARGET && m.c2 <= C2_TARGET) && polished < POLISH_ITERATIONS {
            let step = self.layout.step(&system, &m.residuals)?;
            v.iter_mut().zip(&step).for_each(|(v, s)| *v += s);
            if !self.corrected((&v, &step), &mut intervals) {
                return None;
            }
            m = self.measure(&intervals);
            polished += 1;
        }
        if !(m.hermite <= hermite::ACCEPT && m.c2 <= C2_ACCEPT) {
            return None;
        }
        Some((v, intervals))
    }

    /// Knot velocities and interval unknowns from overlapping windows of the spline, each
    /// solved on its own as a natural spline (in parallel): a first guess for the joint
    /// iteration on the whole when that fails from the model's guess. A periodic spline's
    /// windows wrap around. Where a window does not converge, knots keep their velocities from
    /// `guess` and intervals the first guess of their data; clamped ends keep theirs.
    fn windowed(&self, guess: &[Vector3<f64>]) -> (Vec<Vector3<f64>>, Vec<Unknowns>) {
        let n = self.h.len();
        let periodic = self.layout.ends == EndConditions::Periodic;
        let period = self.times[n] - self.times[0];
        // Knot `i` of the (cyclically extended, if periodic) knot sequence.
        let knot = |i: isize| {
            let j = i.rem_euclid(n as isize) as usize;
            let laps = i.div_euclid(n as isize) as f64;
            (self.times[j] + laps * period, self.rotations[j])
        };
        type Solved = Option<(Vec<Vector3<f64>>, Vec<Unknowns>)>;
        let windows: Vec<(std::ops::Range<usize>, Solved)> = (0..n.div_ceil(WINDOW_CORE))
            .into_par_iter()
            .map(|w| {
                let core = w * WINDOW_CORE..((w + 1) * WINDOW_CORE).min(n);
                let (first, last) = if periodic {
                    (
                        core.start as isize - WINDOW_MARGIN as isize,
                        (core.end + WINDOW_MARGIN) as isize,
                    )
                } else {
                    (
                        core.start.saturating_sub(WINDOW_MARGIN) as isize,
                        (core.end + WINDOW_MARGIN).min(n) as isize,
                    )
                };
                let (times, rotations): (Vec<f64>, Vec<UnitQuaternion<f64>>) =
                    (first..=last).map(knot).unzip();
                let offset = (core.start as isize - first) as usize;
                let solved = solve_natural(&times, &rotations).map(|(v, unknowns)| {
                    (
                        v[offset..=offset + core.len()].to_vec(),
                        unknowns[offset..offset + core.len()].to_vec(),
                    )
                });
                (core, solved)
            })
            .collect();
        let mut v = guess.to_vec();
        let mut unknowns: Vec<Option<Unknowns>> = vec![None; n];
        for (core, solved) in windows {
            if let Some((velocities, solved)) = solved {
                v[core.start..=core.end].copy_from_slice(&velocities);
                unknowns[core.clone()]
                    .iter_mut()
                    .zip(solved)
                    .for_each(|(u, s)| *u = Some(s));
            }
        }
        match self.layout.ends {
            EndConditions::Periodic => v[n] = v[0],
            EndConditions::Clamped { start, end } => (v[0], v[n]) = (start, end),
            EndConditions::Natural => {}
        }
        let unknowns = (0..n)
            .map(|k| unknowns[k].unwrap_or_else(|| midpoint::first_guess(&self.data(&v, k))))
            .collect();
        (v, unknowns)
    }

    /// The knot rates of scipy's `RotationSpline` (its end chords over their intervals as the
    /// natural ends; the given ones if clamped); `None` if periodic, which scipy has not.
    fn rotation_vector_rates(&self, chords: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
        let n = self.h.len();
        let (start, end) = match self.layout.ends {
            EndConditions::Natural => (chords[0] / self.h[0], chords[n - 1] / self.h[n - 1]),
            EndConditions::Clamped { start, end } => (start, end),
            EndConditions::Periodic => return None,
        };
        rotation_vector_spline::knot_rates(self.h, chords, start, end)
    }

    /// The dense output of every interval of a solution.
    fn pieces(&self, v: &[Vector3<f64>], unknowns: &[hermite::Unknowns]) -> Result<PackedSegments> {
        solve_packed(unknowns.len(), |intervals| {
            intervals
                .map(|k| {
                    let (_, _, segments) = hermite::accurate(&self.data(v, k), &unknowns[k], true)
                        .ok_or(Error::HermiteFailed {
                            interval: k,
                            residual: f64::NAN,
                        })?;
                    Ok(Solved::Piece(Piece::new(segments)))
                })
                .collect()
        })
    }
}

/// The relative rotations `log(x_k^-1 x_(k+1))` of consecutive keyframes, in the body frame of
/// the first of each pair (as [`HermiteData::chord`]).
fn chords(rotations: &[UnitQuaternion<f64>]) -> Vec<Vector3<f64>> {
    rotations
        .windows(2)
        .map(|pair| so3::log(&so3::between(&pair[0], &pair[1])))
        .collect()
}

/// The first guess of the knot velocities (the unknown ones of `velocities`, updated in place):
/// the C2 spline of the second-order model of each interval. Its first iterate from rest is the
/// Euclidean cubic spline of the chords (as scipy's first guess). `chords` are those of the
/// keyframes ([`chords`]).
fn model_guess(
    times: &[f64],
    rotations: &[UnitQuaternion<f64>],
    chords: &[Vector3<f64>],
    layout: &Layout,
    h: &[f64],
    velocities: &mut [Vector3<f64>],
) -> Result<()> {
    let n = h.len();
    let model = |velocities: &[Vector3<f64>], k: usize, fourth_order: bool| {
        Linearisation::model(
            &interval_data(times, rotations, velocities, k),
            chords[k],
            h[k],
            fourth_order,
        )
    };
    let mut models: Vec<Linearisation> = (0..n).map(|k| model(velocities, k, false)).collect();
    // The same system for every iterate: the model's derivatives depend on `h` alone.
    let system = layout
        .shared
        .factor(&layout.shared.system(&models.iter().collect::<Vec<_>>(), U3));
    for iteration in 0..MODEL_ITERATIONS {
        if iteration > 0 {
            for (k, m) in models.iter_mut().enumerate() {
                *m = model(velocities, k, true);
            }
        }
        let (residuals, _) = layout
            .shared
            .residuals(&models.iter().collect::<Vec<_>>(), U3);
        let step = system
            .as_ref()
            .and_then(|system| layout.step(system, &residuals))
            .ok_or(Error::SplineFailed {
                knot: 0,
                residual: f64::NAN,
            })?;
        velocities.iter_mut().zip(&step).for_each(|(v, s)| *v += s);
    }
    Ok(())
}

/// The knot velocities and interval unknowns of the natural spline through a window's
/// keyframes, by the joint iteration; `None` if it does not converge.
fn solve_natural(
    times: &[f64],
    rotations: &[UnitQuaternion<f64>],
) -> Option<(Vec<Vector3<f64>>, Vec<Unknowns>)> {
    let layout = Layout::new(EndConditions::Natural, times.len() - 1);
    let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    let mut velocities = vec![Vector3::zeros(); times.len()];
    model_guess(
        times,
        rotations,
        &chords(rotations),
        &layout,
        &h,
        &mut velocities,
    )
    .ok()?;
    let problem = C2Problem {
        times,
        rotations,
        h: &h,
        layout: &layout,
    };
    problem
        .joint((velocities, None), MIN_DAMPING)
        .map(|(v, intervals)| (v, intervals.iter().map(|i| i.unknowns).collect()))
}

/// The intervals of a rotation spline for the shared assembly, solved by the reduced equation:
/// knot velocities are body angular velocities, covariant accelerations the body `w'`.
struct So3Intervals<'a> {
    times: &'a [f64],
    rotations: &'a [UnitQuaternion<f64>],
}

impl So3Intervals<'_> {
    /// Interval `k`'s Hermite problem at knot velocities `v`.
    fn data(&self, k: usize, [v0, v1]: Pair) -> HermiteData {
        let h = self.length(k);
        HermiteData {
            x0: self.rotations[k],
            x1: self.rotations[k + 1],
            w0: fixed(v0) * h,
            w1: fixed(v1) * h,
        }
    }
}

impl Intervals for So3Intervals<'_> {
    fn dimension(&self) -> usize {
        3
    }

    fn count(&self) -> usize {
        self.times.len() - 1
    }

    fn length(&self, k: usize) -> f64 {
        self.times[k + 1] - self.times[k]
    }

    /// The Lie-algebra cubic: the chord `log(x_k^-1 x_(k+1))` has the same body coordinates at
    /// both knots.
    fn chord_model(&self, k: usize, v: &[DVector<f64>]) -> assembly::Linearisation {
        let chord = dynamic(&so3::log(&so3::between(
            &self.rotations[k],
            &self.rotations[k + 1],
        )));
        let identity = DMatrix::identity(3, 3);
        assembly::Linearisation::chord_model(
            &chord,
            &chord,
            &identity,
            &identity,
            &v[k],
            &v[k + 1],
            self.length(k),
        )
    }

    fn solve(&self, k: usize, v: Pair, guess: Option<DVector<f64>>) -> Result<Sensitivity> {
        let h = self.length(k);
        let data = self.data(k, v);
        within_reach(&data, k)?;
        let solution = match guess {
            Some(g) => {
                hermite::newton::<9>(&data, hermite::Unknowns::from_column_slice(g.as_slice()))
            }
            None => hermite::solve::<9>(&data, None),
        }
        .map_err(hermite_failure(k))?;
        let derivatives = &solution.derivatives;
        Sensitivity::new(
            DVector::from_column_slice(solution.unknowns.as_slice()),
            &DMatrix::from_column_slice(6, 9, derivatives.residual.as_slice()),
            &dynamic(&solution.end_acceleration),
            &DMatrix::from_column_slice(3, 9, derivatives.end_acceleration.as_slice()),
            h,
            data.velocity_scale(),
        )
        .ok_or(Error::HermiteFailed {
            interval: k,
            residual: f64::NAN,
        })
    }

    fn energy(&self, k: usize, v: Pair, unknowns: &DVector<f64>) -> Result<f64> {
        let data = self.data(k, v);
        let p = hermite::Unknowns::from_column_slice(unknowns.as_slice());
        let (_, _, segments) = hermite::accurate(&data, &p, true).ok_or(Error::HermiteFailed {
            interval: k,
            residual: f64::NAN,
        })?;
        let scaled: f64 = segments
            .iter()
            .map(|s| s.polynomials().acceleration_energy())
            .sum();
        Ok(scaled / self.length(k).powi(3))
    }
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
            let solved = data.chunks(BATCH).flat_map(midpoint::solve);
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
            return Self::hermite(times, rotations, &velocities);
        }

        let chords = chords(rotations);
        model_guess(times, rotations, &chords, &layout, &h, &mut velocities)?;
        let problem = C2Problem {
            times,
            rotations,
            h: &h,
            layout: &layout,
        };
        let fast = if n > WINDOW_THRESHOLD {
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
            let dense = intervals
                .into_intervals()
                .zip(rotations)
                .map(|(i, x0)| i.dense.into_solved(x0))
                .collect();
            Self::assemble(times, velocities, PackedSegments::new(dense))
        });
        let fast = match fast {
            Some(fast) if !fast.is_hard(&chords) => return Ok(fast),
            fast => fast,
        };
        // Hard data: the joint iteration's critical point need not be the minimum. Descend
        // from the model's guess and from scipy's curve, and keep the lowest of those minima
        // and the joint iteration's solution.
        let mut starts = vec![(
            velocities.iter().map(dynamic).collect(),
            descent::Start::Scratch,
        )];
        if let Some(rates) = problem.rotation_vector_rates(&chords) {
            // Each piece followed along scipy's from a short head of it, so in its winding.
            let guesses = (0..n)
                .into_par_iter()
                .map(|k| {
                    let data = interval_data(times, rotations, &rates, k);
                    let cubic = RotationVectorCubic::new(&chords[k], &data.w0, &data.w1);
                    let guess = within_reach(&data, k)
                        .ok()
                        .and_then(|()| hermite::following::<6>(&data, &cubic).ok())
                        .map_or_else(|| cubic.unknowns().into(), |solved| solved.unknowns);
                    DVector::from_column_slice(guess.as_slice())
                })
                .collect();
            starts.push((
                rates.iter().map(dynamic).collect(),
                descent::Start::Guesses(guesses),
            ));
        }
        let intervals = So3Intervals { times, rotations };
        let descended = descent::lowest(&intervals, &layout.shared, starts);
        match (fast, descended) {
            (Some(fast), Ok(lowest)) if fast.energy() <= lowest.energy => Ok(fast),
            (Some(fast), Err(_)) => Ok(fast),
            (_, Ok(lowest)) => {
                let velocities: Vec<Vector3<f64>> = lowest.velocities.iter().map(fixed).collect();
                let unknowns: Vec<hermite::Unknowns> = lowest
                    .solved
                    .iter()
                    .map(|s| hermite::Unknowns::from_column_slice(s.unknowns.as_slice()))
                    .collect();
                let dense = problem.pieces(&velocities, &unknowns)?;
                Ok(Self::assemble(times, velocities, dense))
            }
            (None, Err(error)) => Err(error),
        }
    }

    /// Whether the spline is hard enough that the joint iteration may have found a critical
    /// point above the minimum: an interval turns through more than [`HARD_ANGLE`] between its
    /// keyframes, or its knot velocities do over its length.
    /// `chords` are those of the keyframes ([`chords`]).
    fn is_hard(&self, chords: &[Vector3<f64>]) -> bool {
        (0..chords.len()).any(|k| {
            let h = self.times[k + 1] - self.times[k];
            let v = &self.knot_velocities;
            chords[k]
                .norm()
                .max(h * v[k].norm())
                .max(h * v[k + 1].norm())
                > HARD_ANGLE
        })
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
        if out.len() != width * times.len() {
            return Err(Error::LengthMismatch {
                argument: "out",
                expected: width * times.len(),
                got: out.len(),
            });
        }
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
