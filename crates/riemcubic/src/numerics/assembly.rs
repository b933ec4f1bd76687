//! The C2 spline assembly shared by every space: Newton's method on the knot velocities.
//!
//! Each knot has a tangent space of dimension `d` with a fixed orthonormal basis; knot velocities
//! and covariant accelerations are coordinate vectors in it. An interval's Hermite solve gives
//! its covariant accelerations at both ends; by the implicit function theorem, their derivatives
//! with respect to the two knot velocities follow from the shooting Jacobian. The C2 conditions
//! (equal accelerations on both sides of every interior knot, plus the end conditions) then have
//! a block tridiagonal Jacobian (block cyclic if periodic), solved in O(N).

use std::borrow::Borrow;

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim, DimMin, Dyn, OMatrix, OVector};

use crate::error::Result;
use crate::numerics::block_tridiagonal::{BlockTridiagonal, Factored};

/// Which knot velocities are unknown and which conditions close the system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Ends {
    /// Zero covariant acceleration at both ends; every knot velocity unknown.
    Natural,
    /// The end velocities are given.
    Clamped,
    /// The last knot is the first; its velocity and acceleration are those of the first.
    Periodic,
}

/// One interval's covariant accelerations (unscaled) at its start and end, linearised in the
/// velocities at its first and second knot; `D` is the tangent dimension (fixed for SO(3),
/// dynamic for the manifolds).
#[derive(Clone, Debug)]
pub(crate) struct Linearisation<D: Dim = Dyn>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    pub start: OVector<f64, D>,
    pub end: OVector<f64, D>,
    pub start_first: OMatrix<f64, D, D>,
    pub start_second: OMatrix<f64, D, D>,
    pub end_first: OMatrix<f64, D, D>,
    pub end_second: OMatrix<f64, D, D>,
    /// The interval's own acceleration scale, `max(1, h |v0|, h |v1|) / h^2`: the floor of the
    /// scale of the C2 residuals at its knots, so that convergence means the same at every
    /// time scale (1e-6 s and 1e6 s intervals alike).
    pub scale: f64,
}

/// The acceleration scale of an interval of length `h` with scaled velocity scale
/// `velocity_scale = max(1, h |v0|, h |v1|)`.
pub(crate) fn acceleration_scale(velocity_scale: f64, h: f64) -> f64 {
    velocity_scale / (h * h)
}

impl Linearisation {
    /// The cubic of the linearised problem, in the tangent spaces of both knots: the chord
    /// seen from the first knot `chord_start` and from the second `chord_end`, velocity
    /// coordinates carried between the knots' bases by `to_start` (second to first) and `to_end`
    /// (first to second), and the interval length `h`.
    pub fn chord_model(
        chord_start: &DVector<f64>,
        chord_end: &DVector<f64>,
        to_start: &DMatrix<f64>,
        to_end: &DMatrix<f64>,
        v0: &DVector<f64>,
        v1: &DVector<f64>,
        h: f64,
    ) -> Self {
        let h2 = h * h;
        Self {
            start: (chord_start * 6.0 - v0 * (4.0 * h) - to_start * v1 * (2.0 * h)) / h2,
            end: (chord_end * -6.0 + to_end * v0 * (2.0 * h) + v1 * (4.0 * h)) / h2,
            start_first: DMatrix::identity(v0.len(), v0.len()) * (-4.0 / h),
            start_second: to_start * (-2.0 / h),
            end_first: to_end * (2.0 / h),
            end_second: DMatrix::identity(v0.len(), v0.len()) * (4.0 / h),
            scale: acceleration_scale(1.0_f64.max(v0.amax() * h).max(v1.amax() * h), h),
        }
    }
}

/// A solved interval's unknowns and their sensitivities to the two knot velocities.
#[derive(Clone, Debug)]
pub(crate) struct Sensitivity {
    /// The shooting unknowns; the first `d` are the scaled covariant acceleration at the start.
    pub unknowns: DVector<f64>,
    /// Their derivatives with respect to the scaled velocities at the first and second knot.
    first: DMatrix<f64>,
    second: DMatrix<f64>,
    pub linearisation: Linearisation,
    /// `Phi` on the interval (unscaled time).
    pub energy: f64,
}

impl Sensitivity {
    /// By the implicit function theorem. The shooting residual is `(velocity, position)` of
    /// length `2d`, the velocity part `V1(1) - W1` in the second knot's basis; `jacobian` is its
    /// derivative with respect to the scaled first-knot velocity (`d` columns) and then the `2d`
    /// unknowns; `end` is the scaled covariant acceleration at the end, `end_jacobian` its
    /// derivative with respect to the same `3d` parameters. `h` is the interval length,
    /// `scaled_energy` the solution's `Phi` in scaled time.
    pub fn new(
        unknowns: DVector<f64>,
        jacobian: &DMatrix<f64>,
        (end, end_jacobian): (&DVector<f64>, &DMatrix<f64>),
        h: f64,
        velocity_scale: f64,
        scaled_energy: f64,
    ) -> Option<Self> {
        let d = end.len();
        let lu = jacobian.columns(d, 2 * d).into_owned().lu();
        let mut first = lu.solve(&jacobian.columns(0, d).into_owned())?;
        first.neg_mut();
        let mut residual_second = DMatrix::zeros(2 * d, d);
        residual_second
            .rows_mut(0, d)
            .copy_from(&-DMatrix::identity(d, d));
        let mut second = lu.solve(&residual_second)?;
        second.neg_mut();
        let end_unknowns = end_jacobian.columns(d, 2 * d);
        let h2 = h * h;
        let linearisation = Linearisation {
            start: unknowns.rows(0, d) / h2,
            end: end / h2,
            start_first: first.rows(0, d) / h,
            start_second: second.rows(0, d) / h,
            end_first: (end_jacobian.columns(0, d) + end_unknowns * &first) / h,
            end_second: (end_unknowns * &second) / h,
            scale: acceleration_scale(velocity_scale, h),
        };
        Some(Self {
            unknowns,
            first,
            second,
            linearisation,
            energy: scaled_energy / (h2 * h),
        })
    }

    /// First-order prediction of the unknowns after the (unscaled) knot velocities change by
    /// `dv0`, `dv1`.
    pub fn predict(&self, dv0: &DVector<f64>, dv1: &DVector<f64>, h: f64) -> DVector<f64> {
        &self.unknowns + (&self.first * dv0 + &self.second * dv1) * h
    }
}

/// The velocities at the two knots of an interval.
pub(crate) type Pair<'a> = [&'a DVector<f64>; 2];

/// The velocities at the knots of interval `k`.
pub(crate) fn pair(v: &[DVector<f64>], k: usize) -> Pair<'_> {
    [&v[k], &v[k + 1]]
}

/// The per-interval solves of one space, as the assembly sees them.
pub(crate) trait Intervals {
    /// Tangent dimension `d`.
    fn dimension(&self) -> usize;
    /// Number of intervals.
    fn count(&self) -> usize;
    /// The linearised model of interval `k` at knot velocities `v` (the first guess).
    fn chord_model(&self, k: usize, v: &[DVector<f64>]) -> Linearisation;
    /// Solves interval `k` at knot velocities `v`: with a `guess`, by Newton from it alone (a
    /// descent step whose pieces do not solve so is too long); without, by whatever the space's
    /// Hermite solve needs.
    fn solve(&self, k: usize, v: Pair, guess: Option<DVector<f64>>) -> Result<Sensitivity>;
    /// Interval `k` at knot velocities `v` on the branch of lowest `Phi` among the solutions
    /// the space's solver finds: where the path a descent follows folds, the piece beyond.
    /// By default the space's own solve.
    fn lowest_branch(&self, k: usize, v: Pair) -> Result<Sensitivity> {
        self.solve(k, v, None)
    }
    /// The length of interval `k`.
    fn length(&self, k: usize) -> f64;
}

/// Which knot velocities are unknown, and which C2 conditions hold, for each end condition.
pub(crate) struct Layout {
    pub ends: Ends,
    pub intervals: usize,
}

impl Layout {
    /// The knots whose velocities are unknown (one block row each).
    pub fn unknown_knots(&self) -> std::ops::Range<usize> {
        match self.ends {
            Ends::Natural => 0..self.intervals + 1,
            Ends::Clamped => 1..self.intervals,
            Ends::Periodic => 0..self.intervals,
        }
    }

    /// The intervals ending and starting at knot `k` (cyclically if periodic).
    pub fn neighbours(&self, k: usize) -> (Option<usize>, Option<usize>) {
        let before = match (k, self.ends) {
            (0, Ends::Periodic) => Some(self.intervals - 1),
            (0, _) => None,
            _ => Some(k - 1),
        };
        (before, (k < self.intervals).then_some(k))
    }

    /// The C2 residuals at the unknown knots and the scale of each; `d` is the tangent
    /// dimension.
    pub fn residuals<D: Dim>(
        &self,
        lin: &[&Linearisation<D>],
        d: D,
    ) -> (Vec<OVector<f64, D>>, Vec<f64>)
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        self.residuals_of(|k| (&lin[k].start, &lin[k].end, lin[k].scale), d)
    }

    /// The [`residuals`](Self::residuals) of the accelerations at the ends of each interval
    /// `k` and its scale, `ends(k) = (start, end, scale)`.
    pub fn residuals_of<'a, D: Dim>(
        &self,
        ends: impl Fn(usize) -> (&'a OVector<f64, D>, &'a OVector<f64, D>, f64),
        d: D,
    ) -> (Vec<OVector<f64, D>>, Vec<f64>)
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
        OVector<f64, D>: 'a,
    {
        let knots = self.unknown_knots();
        let mut residuals = Vec::with_capacity(knots.len());
        let mut scales = Vec::with_capacity(knots.len());
        for k in knots {
            let (before, after) = self.neighbours(k);
            let mut residual = OVector::<f64, D>::zeros_generic(d, nalgebra::U1);
            let mut scale: f64 = 0.0;
            if let Some(b) = before {
                let (_, end, interval_scale) = ends(b);
                residual += end;
                scale = scale.max(interval_scale).max(end.amax());
            }
            if let Some(a) = after {
                let (start, _, interval_scale) = ends(a);
                residual -= start;
                scale = scale.max(interval_scale).max(start.amax());
            }
            residuals.push(residual);
            scales.push(scale);
        }
        (residuals, scales)
    }

    /// The block tridiagonal Jacobian of the [`residuals`](Self::residuals) with respect to the
    /// unknown knot velocities.
    pub fn system<D: DimMin<D, Output = D>>(
        &self,
        lin: &[&Linearisation<D>],
        d: D,
    ) -> BlockTridiagonal<D>
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        self.system_of(
            |k, end| match end {
                0 => [&lin[k].start_first, &lin[k].start_second],
                _ => [&lin[k].end_first, &lin[k].end_second],
            },
            d,
        )
    }

    /// The [`system`](Self::system) from the derivatives of the acceleration at the start
    /// (`end = 0`) or end (`1`) of each interval `k` with respect to its first and second knot
    /// velocity, `blocks(k, end)`, borrowed or computed on demand.
    pub fn system_of<D: DimMin<D, Output = D>, B: Borrow<OMatrix<f64, D, D>>>(
        &self,
        blocks: impl Fn(usize, usize) -> [B; 2],
        d: D,
    ) -> BlockTridiagonal<D>
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        let knots = self.unknown_knots();
        let mut system = BlockTridiagonal::with_capacity(knots.len());
        for k in knots {
            let (before, after) = self.neighbours(k);
            let zeros = || OMatrix::<f64, D, D>::zeros_generic(d, d);
            let (mut lower, mut diag, mut upper) = (zeros(), zeros(), zeros());
            if let Some(b) = before {
                let [first, second] = blocks(b, 1);
                lower += first.borrow();
                diag += second.borrow();
            }
            if let Some(a) = after {
                let [first, second] = blocks(a, 0);
                diag -= first.borrow();
                upper -= second.borrow();
            }
            system.lower.push(lower);
            system.diag.push(diag);
            system.upper.push(upper);
        }
        system
    }

    /// The [`residuals`](Self::residuals) with their scales, and the [`system`](Self::system).
    pub fn assemble<D: DimMin<D, Output = D>>(
        &self,
        lin: &[&Linearisation<D>],
        d: D,
    ) -> (Vec<OVector<f64, D>>, BlockTridiagonal<D>, Vec<f64>)
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        let (residuals, scales) = self.residuals(lin, d);
        (residuals, self.system(lin, d), scales)
    }

    /// The [`system`](Self::system) factored for its solves: cyclic if periodic.
    pub fn factor<D: DimMin<D, Output = D>>(
        &self,
        system: &BlockTridiagonal<D>,
    ) -> Option<Factored<D>>
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        system.factor(self.ends == Ends::Periodic)
    }

    /// Whether the symmetric part of the [`system`](Self::system) is positive definite.
    pub fn is_positive_definite<D: DimMin<D, Output = D>>(
        &self,
        system: &BlockTridiagonal<D>,
    ) -> bool
    where
        DefaultAllocator: Allocator<D, D> + Allocator<D>,
    {
        system.is_positive_definite(self.ends == Ends::Periodic)
    }

    /// Adds `step` (one entry per unknown knot) times `scale` to the knot velocities.
    pub fn apply<D: Dim>(
        &self,
        velocities: &[OVector<f64, D>],
        step: &[OVector<f64, D>],
        scale: f64,
    ) -> Vec<OVector<f64, D>>
    where
        DefaultAllocator: Allocator<D>,
    {
        let mut v = velocities.to_vec();
        for (k, dv) in self.unknown_knots().zip(step) {
            v[k] += dv * scale;
        }
        if self.ends == Ends::Periodic {
            v[self.intervals] = v[0].clone();
        }
        v
    }
}
