//! The C2 iteration on SO(3): Newton's method on the knot velocities with each interval shot
//! from its midpoint (rough sweeps, then accurate and corrected ones), in windows when a long
//! spline stalls, and the intervals as the shared descent of `Phi` sees them.

use super::*;

/// The rough phase of the joint iteration ends at the first shot whose C2 and Hermite
/// residuals `e` are below this (relative): Newton's step then lands at about `e^2 / 100` and
/// each accurate sweep with the shot's derivatives gains a factor of about `e / 50`, so the
/// polish converges in three sweeps (four from 1e-2). Measured on the benchmark's splines,
/// whose first C2 residual is 2.2e-3, 3.2e-3 and 5.2e-3 at N = 1e2, 1e4 and 1e5: at 1e4,
/// 1.3e-7, 2.2e-11 and 2.0e-15. Rough shots on to 1e-5 before the accurate sweep cost more
/// than the sweeps they save (random walk of steps up to 1 rad at N = 1e4: residuals 0.11,
/// 2.6e-4, then 1e-9; natural spline 130 -> 101 ms without that last shot), and its tiny last
/// step overstates each interval's curvature (see [`C2Problem::accurate`]), so that most
/// polish steps integrated afresh instead of correcting the series.
pub(super) const DIRECT_C2_TARGET: f64 = 1e-2;
/// Newton steps after the accurate sweep of the joint iteration, with the last rough derivatives.
pub(super) const POLISH_ITERATIONS: usize = 4;
/// Iterations on the model for the first guess of the knot velocities: the first from rest
/// (the Euclidean spline of the chords; at rest the fourth-order model is the second-order
/// one, every term along the chord), then two on the fourth-order model. On the benchmark's
/// splines at N = 1e4 that leaves a first C2 residual of 1.7e-3 (3.2e-3 after one, 1.7e-2
/// with the second-order model). On rougher keyframes the third saves a rough sweep: random
/// walk of steps up to 0.5 rad, 1.6e-2 -> 9.5e-3 and natural spline 104 -> 81 ms (measured).
pub(super) const MODEL_ITERATIONS: usize = 3;
pub(super) const MAX_ITERATIONS: usize = 50;
pub(super) const MIN_DAMPING: f64 = 1.0 / 1024.0;
/// Splines with more intervals than this are solved in windows when the joint iteration on the
/// whole needs heavy damping: one hard interval then no longer holds back every other.
pub(super) const WINDOW_THRESHOLD: usize = 64;
/// The intervals whose knot velocities a window provides, and the intervals on each side that
/// only shield them from the window's own (natural) ends. The influence of an end decays like
/// `0.27^k` over `k` knots of a cubic spline, so 16 leave about 1e-9 of it.
pub(super) const WINDOW_CORE: usize = 32;
pub(super) const WINDOW_MARGIN: usize = 16;
/// The joint iteration on a spline longer than [`WINDOW_THRESHOLD`] hands over to the windows
/// once its damping falls below this.
pub(super) const IMPATIENT_DAMPING: f64 = 1.0 / 8.0;
/// The descent of `Phi` on hard data hands over to the joint iteration once its relative C2
/// residual is below this: Newton's steps on `Phi` take the same course from there, at the
/// price of full Hermite solves on every interval, which the joint iteration spares.
pub(super) const HANDOVER: f64 = 1e-2;
/// A piece in the winding class of scipy's may exceed scipy's piece's energy by this much
/// (relative) before other branches are sought: the quadrature of scipy's is good to about
/// 1e-9.
const SCIPY_ENERGY_MARGIN: f64 = 1e-6;

/// One interval's solution linearised in the knot velocities (unscaled units): `w'` at its
/// start and end and their derivatives with respect to the velocities at its two knots.
pub(super) type Linearisation = assembly::Linearisation<U3>;

/// An interval's derivatives solved by the implicit function theorem, from one rough shot
/// from its midpoint: the same for every accurate residual that the polish takes with them.
///
/// With `F` the Hermite residual (`[W(0) - W0, W(1) - W1, log(...)]`), `J = F_p` its Jacobian
/// and `Z = J B` its derivative along the shot's basis `B`, the unknowns move by `-J^-1 F`
/// at fixed knot velocities and by `J^-1 [dW0; dW1; 0]` at zero residual, and `J^-1 = B Z^-1`.
pub(super) struct Response {
    /// `[B; Y] Z^-1` by columns: `J^-1` (the unknowns per unit of residual, rows 0..9) over
    /// the scaled `W'(0)` and `W'(1)` per unit of residual (their derivatives along `B` times
    /// `Z^-1`, rows 9..15). In single precision: a rough shot's derivatives are good to 1e-4
    /// at best, which rounding to 6e-8 does not change, and at half the size the slots cost
    /// less memory traffic (measured: natural spline at 1e4 66.4 -> 63.9 ms, knot velocities
    /// at N = 1000 within 8.5e-16 rad/s of the double-precision ones). An entry beyond single
    /// precision's range makes the interval's correction non-finite, and its shot fails.
    pub(super) stacked: [[f32; 15]; 9],
}

impl Response {
    /// Room for a response, before a fill writes it.
    pub(super) fn zeros() -> Self {
        Self {
            stacked: [[0.0; 15]; 9],
        }
    }

    /// Computes the response of `shot` in place; false if its `Z` is singular.
    pub(super) fn fill(
        &mut self,
        shot: &midpoint::Shot,
        accelerations: &midpoint::Accelerations,
    ) -> bool {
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
    pub(super) fn apply(&self, v: &SVector<f64, 9>) -> SVector<f64, 15> {
        combination(&self.stacked, v.as_slice())
    }

    /// The unknowns moved by the scaled velocity changes `dv` at the start (`knot = 0`) or
    /// end (`1`): columns `3 knot..3 knot + 3` of `J^-1` times `dv`.
    pub(super) fn unknowns_per_velocity(&self, knot: usize, dv: &Vector3<f64>) -> Unknowns {
        combination(&self.stacked[3 * knot..3 * knot + 3], dv.as_slice())
    }

    /// The derivatives of the scaled `W'` at the start (`end = 0`) and the end (`1`) with
    /// respect to the scaled knot velocities at the start (`knot = 0`) and the end (`1`),
    /// `[end][knot]`, each 3 x 3 by columns.
    pub(super) fn acceleration_blocks(&self) -> AccelerationBlocks {
        std::array::from_fn(|end| {
            std::array::from_fn(|knot| {
                std::array::from_fn(|i| self.stacked[3 * knot + i / 3][9 + 3 * end + i % 3])
            })
        })
    }
}

/// [`Response::acceleration_blocks`].
pub(super) type AccelerationBlocks = [[[f32; 9]; 2]; 2];

/// One of the [`AccelerationBlocks`] in unscaled units, for an interval of length `h`.
pub(super) fn acceleration_derivative(block: &[f32; 9], h: f64) -> Matrix3<f64> {
    let inverse = h.recip();
    Matrix3::from_column_slice(&block.map(|x| f64::from(x) * inverse))
}

/// The first `R` rows of the single-precision `columns` combined with the coefficients `x`, in
/// double precision.
pub(super) fn combination<const R: usize>(columns: &[[f32; 15]], x: &[f64]) -> SVector<f64, R> {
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
pub(super) struct Sweep {
    pub(super) slots: Vec<Slot>,
    pub(super) measured: Vec<Measured>,
    pub(super) blocks: Vec<AccelerationBlocks>,
}

/// One interval of a sweep, with the derivatives of the sweep's last rough fill, which the
/// accurate fills keep and read in place.
pub(super) struct Slot {
    pub(super) interval: Option<Interval>,
    pub(super) response: Response,
}

impl Sweep {
    pub(super) fn new() -> Self {
        Self {
            slots: Vec::new(),
            measured: Vec::new(),
            blocks: Vec::new(),
        }
    }

    /// Fills the sweep with rough shots `f` over the intervals `0..n` on the current rayon
    /// thread pool, each writing its response in place. False if any fails; the sweep then
    /// holds nothing to read.
    pub(super) fn fill_rough(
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
    pub(super) fn fill_accurate(
        &mut self,
        f: impl Fn(usize, &mut [Slot]) -> bool + Sync + Send,
    ) -> bool {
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
    pub(super) fn iter(&self) -> impl Iterator<Item = &Interval> {
        self.slots
            .iter()
            .map(|slot| slot.interval.as_ref().expect("a filled sweep"))
    }

    /// The [`Measured`] fields of a filled sweep's intervals.
    pub(super) fn measured(&self) -> &[Measured] {
        &self.measured
    }

    /// The [`Response::acceleration_blocks`] of a filled sweep's intervals.
    pub(super) fn blocks(&self) -> &[AccelerationBlocks] {
        &self.blocks
    }

    pub(super) fn into_intervals(self) -> impl Iterator<Item = Interval> {
        self.slots
            .into_iter()
            .map(|slot| slot.interval.expect("a filled sweep"))
    }

    /// Interval `k`'s unknowns and their Newton step for the step `dv` in the knot velocities
    /// at its ends.
    pub(super) fn step_of(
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
pub(super) struct Interval {
    pub(super) unknowns: Unknowns,
    /// The Newton correction of the unknowns at fixed knot velocities, `-F_p^-1 F`.
    pub(super) correction: Unknowns,
    /// `w'` (unscaled) at the start and the end as they are, and linearised with the
    /// correction applied.
    pub(super) current: [Vector3<f64>; 2],
    pub(super) corrected: [Vector3<f64>; 2],
    /// [`assembly::acceleration_scale`] of the interval.
    pub(super) scale: f64,
    /// [`HermiteData::velocity_scale`] of its data.
    pub(super) velocity_scale: f64,
    /// The Hermite residual's max-norm relative to the data's velocity scale.
    pub(super) hermite_residual: f64,
    /// `kappa` of [`C2Problem::corrected`], set by the accurate sweep (infinite before it: no
    /// corrections in the series).
    pub(super) curvature: f64,
    pub(super) dense: Dense,
}

/// An interval's dense output: none for rough shots; an accurate flow's segments;
/// or the series of its one expansion, which the Newton corrections that follow can still
/// move ([`MidpointSeries::correct`]), with the unknowns it was expanded at.
pub(super) enum Dense {
    Unrecorded,
    Segments(Vec<Segment>),
    Series(Box<MidpointSeries>, Unknowns),
}

impl Dense {
    /// The dense output of a recorded interval that starts at the rotation `x0`.
    pub(super) fn into_solved(self, x0: &UnitQuaternion<f64>) -> Solved {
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
    pub(super) fn step(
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
    pub(super) fn new(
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
    pub(super) fn linearise(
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
    pub(super) fn model(
        data: &HermiteData,
        chord: Vector3<f64>,
        h: f64,
        fourth_order: bool,
    ) -> Self {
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
pub(super) struct Layout {
    pub(super) ends: EndConditions,
    pub(super) shared: assembly::Layout,
}

impl Layout {
    pub(super) fn new(ends: EndConditions, intervals: usize) -> Self {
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
    pub(super) fn unknown_knots(&self) -> std::ops::Range<usize> {
        self.shared.unknown_knots()
    }

    /// The Newton step for every knot (zero at the known ones) with the factored `system`,
    /// `None` if singular.
    pub(super) fn step(
        &self,
        system: &Factored<U3>,
        residuals: &[Vector3<f64>],
    ) -> Option<Vec<Vector3<f64>>> {
        let rhs: Vec<Vector3<f64>> = residuals.iter().map(|r| -r).collect();
        let step = system.solve(&rhs)?;
        let zeros = vec![Vector3::zeros(); self.shared.intervals + 1];
        Some(self.shared.apply(&zeros, &step, 1.0))
    }
}

/// The residuals of one iterate of the C2 iteration.
pub(super) struct Measure {
    /// C2 residuals from the corrected linearisation: the right-hand side of the Newton system.
    pub(super) residuals: Vec<Vector3<f64>>,
    /// The max-norms of the C2 residuals as they are.
    pub(super) sizes: Vec<f64>,
    /// Scales of the C2 residuals: the larger of `|w'|` on either side and the intervals'
    /// acceleration scales.
    pub(super) scales: Vec<f64>,
    /// The sum of the squared relative Hermite residuals.
    pub(super) hermite_squares: f64,
    /// The largest relative C2 residual and the largest relative Hermite residual.
    c2: f64,
    pub(super) hermite: f64,
}

impl Measure {
    /// The merit of the iterate with its C2 residuals relative to `scales` (those of this
    /// iterate, or of the one a line search compares it with).
    pub(super) fn merit(&self, scales: &[f64]) -> f64 {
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
pub(super) struct Measured {
    pub(super) current: [Vector3<f64>; 2],
    pub(super) corrected: [Vector3<f64>; 2],
    pub(super) scale: f64,
    pub(super) hermite_residual: f64,
}

impl Measured {
    pub(super) fn of(interval: &Interval) -> Self {
        Self {
            current: interval.current,
            corrected: interval.corrected,
            scale: interval.scale,
            hermite_residual: interval.hermite_residual,
        }
    }
}

/// The C2 conditions of one spline, with the data it needs.
pub(super) struct C2Problem<'a> {
    pub(super) times: &'a [f64],
    pub(super) rotations: &'a [UnitQuaternion<f64>],
    pub(super) h: &'a [f64],
    pub(super) layout: &'a Layout,
    /// How accurately the iteration meets the conditions.
    pub(super) tol: Tolerance,
}

impl C2Problem<'_> {
    pub(super) fn data(&self, v: &[Vector3<f64>], k: usize) -> HermiteData {
        interval_data(self.times, self.rotations, v, k)
    }

    /// The first guess of every interval's unknowns at the knot velocities `v`, in parallel.
    /// [`Self::data`] of the `n` intervals from `first` (at most [`BATCH`]), the last repeated
    /// to fill a batch.
    pub(super) fn batch_data(
        &self,
        v: &[Vector3<f64>],
        first: usize,
        n: usize,
    ) -> [HermiteData; BATCH] {
        std::array::from_fn(|i| self.data(v, first + i.min(n - 1)))
    }

    pub(super) fn first_guesses(&self, v: &[Vector3<f64>]) -> Vec<Unknowns> {
        (0..self.h.len())
            .into_par_iter()
            .map(|k| midpoint::first_guess(&self.data(v, k)))
            .collect()
    }

    /// The residuals at `intervals`.
    pub(super) fn measure(&self, intervals: &Sweep) -> Measure {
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
    pub(super) fn system(&self, intervals: &Sweep) -> Option<Factored<U3>> {
        self.layout.shared.factor(&self.jacobian(intervals))
    }

    /// Whether the knot velocities of the solution `intervals` are a local minimum of `Phi`:
    /// the C2 residuals' Jacobian there, half `Phi`'s Hessian, is positive definite.
    pub(super) fn is_local_minimum(&self, intervals: &Sweep) -> bool {
        self.layout
            .shared
            .is_positive_definite(&self.jacobian(intervals))
    }

    /// The Jacobian of the C2 residuals in the knot velocities, from the intervals' responses.
    fn jacobian(&self, intervals: &Sweep) -> BlockTridiagonal<U3> {
        let blocks = intervals.blocks();
        self.layout.shared.system_of(
            |k, end| [0, 1].map(|knot| acceleration_derivative(&blocks[k][end][knot], self.h[k])),
            U3,
        )
    }

    /// Every interval shot roughly (with derivatives) from `unknowns`, into `sweep`; false if
    /// any shot fails.
    pub(super) fn rough(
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
    pub(super) fn accurate(
        &self,
        (v, step): (&[Vector3<f64>], &[Vector3<f64>]),
        sweep: &mut Sweep,
    ) -> bool {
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
            let series = midpoint::accurate_series_batch(&data[..n], &unknowns[..n], self.tol);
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
    pub(super) fn flow(
        &self,
        data: &HermiteData,
        k: usize,
        unknowns: &Unknowns,
        response: &Response,
    ) -> Option<Interval> {
        let accurate = midpoint::accurate_series(data, unknowns, self.tol);
        self.flow_from(data, k, unknowns, response, accurate)
    }

    /// [`Self::flow`] with its series already expanded (`accurate`), if one covers it.
    pub(super) fn flow_from(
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
                let (residual, accelerations, segments) =
                    midpoint::accurate(data, unknowns, true, self.tol)?;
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
    pub(super) fn corrected(
        &self,
        (v, step): (&[Vector3<f64>], &[Vector3<f64>]),
        sweep: &mut Sweep,
    ) -> bool {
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
                        <= midpoint::LINEARISATION * self.tol.hermite_target();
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
    pub(super) fn joint(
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
        while m.hermite > DIRECT_C2_TARGET || m.c2 > DIRECT_C2_TARGET {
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
        // The Newton step from the last rough shots, before any accurate flow: it lands at
        // about the square of their residuals over 100. Each interval's step,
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
        let tol = self.tol;
        while !(m.hermite <= tol.hermite_target() && m.c2 <= tol.c2_target())
            && polished < POLISH_ITERATIONS
        {
            let step = self.layout.step(&system, &m.residuals)?;
            v.iter_mut().zip(&step).for_each(|(v, s)| *v += s);
            if !self.corrected((&v, &step), &mut intervals) {
                return None;
            }
            m = self.measure(&intervals);
            polished += 1;
        }
        if !(m.hermite <= tol.hermite_accept() && m.c2 <= tol.c2_accept()) {
            return None;
        }
        Some((v, intervals))
    }

    /// The joint iteration from the descent's iterate `near`, where the descent hands over
    /// ([`HANDOVER`]): `None` unless it converges to a local minimum of `Phi`, which from that
    /// near is the minimum the descent was reaching.
    pub(super) fn finish(&self, near: &descent::Iterate) -> Option<(Vec<Vector3<f64>>, Sweep)> {
        let v: Vec<Vector3<f64>> = near.velocities.iter().map(fixed).collect();
        let unknowns = (0..self.h.len())
            .map(|k| {
                let p = hermite::Unknowns::from_column_slice(near.solved[k].unknowns.as_slice());
                midpoint::moved_to_midpoint(&self.data(&v, k), &p)
            })
            .collect::<Option<Vec<Unknowns>>>()?;
        let (v, sweep) = self.joint((v, Some(unknowns)), MIN_DAMPING)?;
        self.is_local_minimum(&sweep).then_some((v, sweep))
    }

    /// Knot velocities and interval unknowns from overlapping windows of the spline, each
    /// solved on its own as a natural spline (in parallel): a first guess for the joint
    /// iteration on the whole when that fails from the model's guess. A periodic spline's
    /// windows wrap around. Where a window does not converge, knots keep their velocities from
    /// `guess` and intervals the first guess of their data; clamped ends keep theirs.
    pub(super) fn windowed(&self, guess: &[Vector3<f64>]) -> (Vec<Vector3<f64>>, Vec<Unknowns>) {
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
                let solved = solve_natural(&times, &rotations, self.tol).map(|(v, unknowns)| {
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
    pub(super) fn rotation_vector_rates(
        &self,
        chords: &[Vector3<f64>],
    ) -> Option<Vec<Vector3<f64>>> {
        let n = self.h.len();
        let (start, end) = match self.layout.ends {
            EndConditions::Natural => (chords[0] / self.h[0], chords[n - 1] / self.h[n - 1]),
            EndConditions::Clamped { start, end } => (start, end),
            EndConditions::Periodic => return None,
        };
        rotation_vector_spline::knot_rates(self.h, chords, start, end)
    }

    /// `Phi` of scipy's curve through the keyframes, the rotation-vector spline with knot
    /// rates `rates` ([`Self::rotation_vector_rates`]); `chords` are the keyframes' ([`chords`]).
    pub(super) fn rotation_vector_energy(
        &self,
        chords: &[Vector3<f64>],
        rates: &[Vector3<f64>],
    ) -> f64 {
        (0..self.h.len())
            .into_par_iter()
            .map(|k| {
                let data = self.data(rates, k);
                RotationVectorCubic::new(&chords[k], &data.w0, &data.w1).energy()
                    / self.h[k].powi(3)
            })
            .sum()
    }

    /// The dense output of every interval of a solution.
    pub(super) fn pieces(
        &self,
        v: &[Vector3<f64>],
        unknowns: &[hermite::Unknowns],
    ) -> Result<PackedSegments> {
        solve_packed(unknowns.len(), |intervals| {
            intervals
                .map(|k| {
                    let (_, _, segments) = hermite::recorded(&self.data(v, k), &unknowns[k])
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
pub(super) fn chords(rotations: &[UnitQuaternion<f64>]) -> Vec<Vector3<f64>> {
    rotations
        .windows(2)
        .map(|pair| so3::log(&so3::between(&pair[0], &pair[1])))
        .collect()
}

/// The first guess of the knot velocities (the unknown ones of `velocities`, updated in place):
/// the C2 spline of the second-order model of each interval. Its first iterate from rest is the
/// Euclidean cubic spline of the chords (as scipy's first guess). `chords` are those of the
/// keyframes ([`chords`]).
pub(super) fn model_guess(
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
pub(super) fn solve_natural(
    times: &[f64],
    rotations: &[UnitQuaternion<f64>],
    tol: Tolerance,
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
        tol,
    };
    problem
        .joint((velocities, None), MIN_DAMPING)
        .map(|(v, intervals)| (v, intervals.iter().map(|i| i.unknowns).collect()))
}

/// The intervals of a rotation spline for the shared assembly, solved by the reduced equation:
/// knot velocities are body angular velocities, covariant accelerations the body `w'`.
pub(super) struct So3Intervals<'a> {
    pub(super) times: &'a [f64],
    pub(super) rotations: &'a [UnitQuaternion<f64>],
}

impl So3Intervals<'_> {
    /// The unknowns of a piece with the Hermite data `data` of scipy's rates, `cubic` scipy's
    /// piece: in its winding class ([`hermite::in_class_of`]) if that piece has at most
    /// scipy's energy, else the lowest-energy piece found, that one included. So the Hermite
    /// spline through these pieces has at most scipy's energy wherever they are found. `None`
    /// if no piece is.
    pub(super) fn scipy_piece(
        &self,
        data: &HermiteData,
        cubic: &RotationVectorCubic,
    ) -> Option<hermite::Unknowns> {
        let limit = cubic.energy() * (1.0 + SCIPY_ENERGY_MARGIN);
        let in_class = Self::lowest(hermite::in_class_of::<6>(data, cubic).ok());
        match in_class {
            Some((energy, piece)) if energy <= limit => Some(piece.unknowns),
            in_class => {
                let others = Self::lowest(hermite::branches::<6>(data));
                [in_class, others]
                    .into_iter()
                    .flatten()
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, piece)| piece.unknowns)
            }
        }
    }

    /// The piece of lowest `Phi` among `pieces`, with that `Phi` in scaled time.
    fn lowest<const D: usize>(
        pieces: impl IntoIterator<Item = hermite::HermiteSolution<D>>,
    ) -> Option<(f64, hermite::HermiteSolution<D>)> {
        pieces
            .into_iter()
            .map(|piece| (piece.energy, piece))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The assembly's view of interval `k`'s solution of its Hermite problem `data`.
    fn sensitivity(
        &self,
        k: usize,
        data: &HermiteData,
        solution: &hermite::HermiteSolution<9>,
    ) -> Result<Sensitivity> {
        let derivatives = &solution.derivatives;
        Sensitivity::new(
            DVector::from_column_slice(solution.unknowns.as_slice()),
            &DMatrix::from_column_slice(6, 9, derivatives.residual.as_slice()),
            (
                &dynamic(&solution.end_acceleration),
                &DMatrix::from_column_slice(3, 9, derivatives.end_acceleration.as_slice()),
            ),
            self.length(k),
            data.velocity_scale(),
            solution.energy,
        )
        .ok_or(Error::HermiteFailed {
            interval: k,
            residual: f64::NAN,
        })
    }

    /// Interval `k`'s Hermite problem at knot velocities `v`.
    pub(super) fn data(&self, k: usize, [v0, v1]: Pair) -> HermiteData {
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
        let data = self.data(k, v);
        within_reach(&data, k)?;
        let solution = match guess {
            Some(g) => {
                hermite::newton::<9>(&data, hermite::Unknowns::from_column_slice(g.as_slice()))
            }
            None => hermite::solve::<9>(&data, None),
        }
        .map_err(hermite_failure(k))?;
        self.sensitivity(k, &data, &solution)
    }

    fn lowest_branch(&self, k: usize, v: Pair) -> Result<Sensitivity> {
        let data = self.data(k, v);
        within_reach(&data, k)?;
        let (_, lowest) = Self::lowest(hermite::branches::<9>(&data))
            .filter(|(energy, _)| energy.is_finite())
            .ok_or(Error::HermiteFailed {
                interval: k,
                residual: f64::NAN,
            })?;
        self.sensitivity(k, &data, &lowest)
    }
}
