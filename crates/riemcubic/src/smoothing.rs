//! Smoothing splines: the minimiser of `J = sum_i w_i d(x(t_i), q_i)^2 + lam Phi` over C1
//! curves, shared by every space.
//!
//! The unknowns are the knot points and velocities. On each interval the curve is the
//! Riemannian cubic with those end data (the space's exact Hermite solve), and the conditions at
//! every knot are the C2 condition (equal covariant accelerations on both sides, zero at the
//! natural ends) and the jump of the covariant jerk
//! `D_t^2 x'(t_i^+) - D_t^2 x'(t_i^-) = (w_i / lam) log_{x_i} q_i` (with zero jerk beyond the
//! ends). Newton's method on these conditions takes its steps from the Euclidean cubic's
//! Jacobian in the knots' tangent coordinates (exact on `R^n`, where one step solves the
//! problem; a chord-accurate model elsewhere) and its residuals from the exact Hermite pieces,
//! so that a converged answer meets the exact conditions to solver tolerance. The Jacobian is
//! block tridiagonal (`2d x 2d` blocks), solved in O(N).

mod krylov;
pub(crate) mod spaces;

use nalgebra::allocator::Allocator;
use nalgebra::{
    Const, DMatrix, DVector, DefaultAllocator, DimMin, OMatrix, OVector, UnitQuaternion, Vector3,
};

use crate::ambient::manifold::{Euclidean, Manifold};
use crate::ambient::spline::ManifoldSpline;
use crate::error::{Error, Result};
use crate::numerics::block_tridiagonal::BlockTridiagonal;
use crate::numerics::continuation::continuation;
use crate::pose::PoseSpline;
use crate::so3::spline::RotationSpline;
use crate::validate;
use krylov::gmres;
use spaces::{Embedded, Rotations};

/// Residuals of the knot conditions at most this, relative to their scale, are converged.
const ACCEPT: f64 = 1e-10;
/// Where no step lowers the residuals any more (the floor of the Hermite solves inside, met
/// when `lam` is tiny and the forcing `(w / lam) log` large), residuals up to this are accepted.
const FLOOR: f64 = 1e-9;
const MAX_ITERATIONS: usize = 60;
const MAX_HALVINGS: usize = 12;
/// A solve gives up when `STALL` iterations have not lowered its largest relative residual
/// by `STALL_RATIO`.
const STALL: usize = 6;
const STALL_RATIO: f64 = 0.5;
/// The largest move of a knot in one step, in chords of the data.
const REACH: f64 = 4.0;

/// One interval's covariant acceleration and jerk at its start (in the first knot's tangent
/// coordinates) and at its end (in the second knot's), in unscaled time.
#[derive(Clone, Debug)]
pub(crate) struct IntervalEnds {
    pub start: [DVector<f64>; 2],
    pub end: [DVector<f64>; 2],
}

/// A space as the smoothing iteration sees it: points, tangent coordinates in an orthonormal
/// basis at each point, and the exact Hermite spline.
pub(crate) trait Space {
    /// A point of the space.
    type Point: Clone;
    /// The space's spline type.
    type Spline;
    /// The size `2d` of a knot's unknowns (and of its conditions): fixed where `d` is, so
    /// that the Newton system's blocks live on the stack.
    type Knot: DimMin<Self::Knot, Output = Self::Knot>;
    /// Tangent dimension `d`.
    fn dimension(&self) -> usize;
    /// [`Self::Knot`] as a value.
    fn knot(&self) -> Self::Knot;
    /// The Hermite spline through `points` with the velocities `velocities` (tangent
    /// coordinates), and each interval's ends.
    fn hermite(
        &self,
        times: &[f64],
        points: &[Self::Point],
        velocities: &[DVector<f64>],
    ) -> Result<(Self::Spline, Vec<IntervalEnds>)>;
    /// [`Self::hermite`] only as accurate as the first iterations need, whose residuals are
    /// far above the exact solves' error; by default the exact solves.
    fn rough_hermite(
        &self,
        times: &[f64],
        points: &[Self::Point],
        velocities: &[DVector<f64>],
    ) -> Result<(Self::Spline, Vec<IntervalEnds>)> {
        self.hermite(times, points, velocities)
    }
    /// `log_x q` in the tangent coordinates at `x`; `None` where it is not unique.
    fn log(&self, x: &Self::Point, q: &Self::Point) -> Option<DVector<f64>>;
    /// The coordinates at `x` of the basis vectors at `y` (a first-order transport).
    fn transport(&self, x: &Self::Point, y: &Self::Point) -> DMatrix<f64>;
    /// The point `exp_x(dx)` and the velocity `v + dv` carried to it, in its coordinates.
    fn step(
        &self,
        x: &Self::Point,
        v: &DVector<f64>,
        dx: &DVector<f64>,
        dv: &DVector<f64>,
    ) -> (Self::Point, DVector<f64>);
}

/// The smoothing spline of one space, with what a caller reports about it.
#[derive(Clone, Debug)]
pub(crate) struct Fit<S: Space> {
    pub spline: S::Spline,
    /// `log_{x_i} q_i` at every knot.
    pub misfits: Vec<DVector<f64>>,
    /// The trace of the influence matrix (see [`Smoothed::influence`]), if asked for.
    pub influence: Option<f64>,
}

/// Checks the smoothing parameter and the weights (all ones if `None`), returning the weights.
pub(crate) fn check(lam: f64, weights: Option<&[f64]>, n: usize) -> Result<Vec<f64>> {
    if !(lam > 0.0 && lam.is_finite()) {
        return Err(Error::NotPositive {
            argument: "smoothing",
            value: lam,
        });
    }
    check_weights(weights, n)
}

/// Checks the weights (all ones if `None`): finite, not negative, and at least two positive
/// (fewer leave a whole family of minimisers).
pub(crate) fn check_weights(weights: Option<&[f64]>, n: usize) -> Result<Vec<f64>> {
    let Some(weights) = weights else {
        return Ok(vec![1.0; n]);
    };
    if weights.len() != n {
        return Err(Error::LengthMismatch {
            argument: "weights",
            expected: n,
            got: weights.len(),
        });
    }
    for (index, &w) in weights.iter().enumerate() {
        if !w.is_finite() {
            return Err(Error::NonFinite {
                argument: "weights",
                index,
            });
        }
        if w < 0.0 {
            return Err(Error::NegativeWeight { index, value: w });
        }
    }
    let positive = weights.iter().filter(|&&w| w > 0.0).count();
    if positive < 2 {
        return Err(Error::TooFewWeighted { got: positive });
    }
    Ok(weights.to_vec())
}

/// The knot conditions at one iterate, each scaled by its own magnitude.
struct Conditions<K: DimMin<K, Output = K>>
where
    DefaultAllocator: Allocator<K>,
{
    /// Per knot: the C2 residual (`d`) over the jerk residual (`d`).
    residuals: Vec<OVector<f64, K>>,
    relative: Vec<f64>,
}

impl<K: DimMin<K, Output = K>> Conditions<K>
where
    DefaultAllocator: Allocator<K>,
{
    fn worst(&self) -> (usize, f64) {
        self.relative
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, 0.0),
                |(i, m), (j, r)| if r > m { (j, r) } else { (i, m) },
            )
    }

    fn merit(&self) -> f64 {
        self.relative.iter().map(|r| r * r).sum()
    }
}

/// The knot conditions of the Hermite spline with ends `ends`, with the forcing
/// `coupling[i] misfits[i] = (w_i / lam) log q_i`; each knot's written in place, as they are
/// measured at every trial.
fn conditions<K: DimMin<K, Output = K>>(
    times: &[f64],
    ends: &[IntervalEnds],
    velocities: &[DVector<f64>],
    misfits: &[DVector<f64>],
    coupling: &[f64],
    knot: K,
) -> Conditions<K>
where
    DefaultAllocator: Allocator<K>,
{
    let d = knot.value() / 2;
    let n = ends.len();
    let mut residuals = Vec::with_capacity(n + 1);
    let mut relative = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let mut r = OVector::<f64, K>::zeros_generic(knot, Const::<1>);
        let (mut c2, mut jerk) = r.rows_range_pair_mut(0..d, d..2 * d);
        jerk.axpy(-coupling[k], &misfits[k], 0.0);
        // The forcing is known only to the rounding of `log` (unit-size points): `coupling *
        // eps`, which a tiny `lam` makes the floor of the jerk residual.
        let rounding = coupling[k] * f64::EPSILON / ACCEPT;
        let forcing = coupling[k] * misfits[k].amax();
        let (mut accel_scale, mut jerk_scale) = (0.0_f64, forcing.max(rounding));
        for (interval, side) in [(k.checked_sub(1), 1), ((k < n).then_some(k), 0)] {
            let Some(i) = interval else { continue };
            let h = times[i + 1] - times[i];
            let speed = 1.0_f64
                .max(h * velocities[i].amax())
                .max(h * velocities[i + 1].amax());
            let [a, j] = if side == 1 {
                &ends[i].end
            } else {
                &ends[i].start
            };
            let sign = if side == 1 { 1.0 } else { -1.0 };
            c2.axpy(sign, a, 1.0);
            jerk.axpy(-sign, j, 1.0);
            accel_scale = accel_scale.max(speed / (h * h)).max(a.amax());
            jerk_scale = jerk_scale.max(speed / (h * h * h)).max(j.amax());
        }
        relative.push((c2.amax() / accel_scale).max(jerk.amax() / jerk_scale));
        residuals.push(r);
    }
    Conditions {
        residuals,
        relative,
    }
}

/// Adds `scale * coefficients[i][j]` to quadrant `(i, j)` (`d x d`) of the `2d x 2d` block;
/// `scale` is `None` for the identity.
fn add_quadrants<K: DimMin<K, Output = K>>(
    block: &mut OMatrix<f64, K, K>,
    scale: Option<&DMatrix<f64>>,
    coefficients: [[f64; 2]; 2],
) where
    DefaultAllocator: Allocator<K, K>,
{
    let d = block.nrows() / 2;
    for (i, row) in coefficients.iter().enumerate() {
        for (j, &c) in row.iter().enumerate() {
            let mut quadrant = block.view_mut((i * d, j * d), (d, d));
            match scale {
                Some(m) => quadrant.zip_apply(m, |q, m| *q += c * m),
                None => (0..d).for_each(|r| quadrant[(r, r)] += c),
            }
        }
    }
}

/// The model Jacobian of the knot conditions: block row `k` in the unknowns `(a, b)` (point,
/// velocity) of knots `k - 1`, `k`, `k + 1`, C2 rows (`accel(k^-) - accel(k^+)`) over jerk
/// rows (`jerk(k^+) - jerk(k^-)`); `coupling[k] = w_k / lam` is the data term's
/// `-d log / d a`. Each interval is the Euclidean cubic with its ends' derivatives in its own
/// knots' coordinates, `transports[k]` carrying knot `k + 1`'s to knot `k`'s; its blocks are
/// filled in place, since it is assembled at every step.
pub(crate) fn system<K: DimMin<K, Output = K>>(
    times: &[f64],
    transports: &[DMatrix<f64>],
    coupling: &[f64],
    knot: K,
) -> BlockTridiagonal<K>
where
    DefaultAllocator: Allocator<K, K> + Allocator<K>,
{
    let n = transports.len();
    let d = knot.value() / 2;
    let zeros = || OMatrix::<f64, K, K>::zeros_generic(knot, knot);
    let mut system = BlockTridiagonal::with_capacity(n + 1);
    for k in 0..=n {
        let (mut lower, mut diag, mut upper) = (zeros(), zeros(), zeros());
        if k > 0 {
            // The interval before: its end's acceleration and jerk.
            let h = times[k] - times[k - 1];
            let (h2, h3) = (h * h, h * h * h);
            let back = transports[k - 1].transpose();
            add_quadrants(
                &mut lower,
                Some(&back),
                [[6.0 / h2, 2.0 / h], [-12.0 / h3, -6.0 / h2]],
            );
            add_quadrants(
                &mut diag,
                None,
                [[-6.0 / h2, 4.0 / h], [12.0 / h3, -6.0 / h2]],
            );
        }
        if k < n {
            // The interval after: its start's.
            let h = times[k + 1] - times[k];
            let (h2, h3) = (h * h, h * h * h);
            add_quadrants(
                &mut diag,
                None,
                [[6.0 / h2, 4.0 / h], [12.0 / h3, 6.0 / h2]],
            );
            add_quadrants(
                &mut upper,
                Some(&transports[k]),
                [[-6.0 / h2, 2.0 / h], [-12.0 / h3, 6.0 / h2]],
            );
        }
        for r in 0..d {
            diag[(d + r, r)] += coupling[k];
        }
        system.lower.push(lower);
        system.diag.push(diag);
        system.upper.push(upper);
    }
    system
}

/// One iterate: the Hermite spline through `points` with `velocities`, and its conditions.
struct Iterate<S: Space>
where
    DefaultAllocator: Allocator<S::Knot>,
{
    points: Vec<S::Point>,
    velocities: Vec<DVector<f64>>,
    spline: S::Spline,
    misfits: Vec<DVector<f64>>,
    conditions: Conditions<S::Knot>,
    /// Whether the Hermite pieces are [`Space::rough_hermite`]'s.
    rough: bool,
}

fn iterate<S: Space>(
    space: &S,
    times: &[f64],
    data: &[S::Point],
    coupling: &[f64],
    points: Vec<S::Point>,
    velocities: Vec<DVector<f64>>,
    rough: bool,
) -> Result<Iterate<S>>
where
    DefaultAllocator: Allocator<S::Knot>,
{
    let (spline, ends) = if rough {
        space.rough_hermite(times, &points, &velocities)?
    } else {
        space.hermite(times, &points, &velocities)?
    };
    let misfits = points
        .iter()
        .zip(data)
        .enumerate()
        .map(|(k, (x, q))| {
            space.log(x, q).ok_or(Error::SmoothingFailed {
                knot: k,
                residual: f64::NAN,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let conditions = conditions(times, &ends, &velocities, &misfits, coupling, space.knot());
    Ok(Iterate {
        points,
        velocities,
        spline,
        misfits,
        conditions,
        rough,
    })
}

fn flatten<K: DimMin<K, Output = K>>(parts: &[OVector<f64, K>]) -> DVector<f64>
where
    DefaultAllocator: Allocator<K>,
{
    DVector::from_iterator(
        parts.iter().map(|p| p.len()).sum(),
        parts.iter().flat_map(|p| p.iter().copied()),
    )
}

fn split<K: DimMin<K, Output = K>>(whole: &DVector<f64>, knot: K) -> Vec<OVector<f64, K>>
where
    DefaultAllocator: Allocator<K>,
{
    whole
        .as_slice()
        .chunks(knot.value())
        .map(|part| OVector::<f64, K>::from_column_slice_generic(knot, Const::<1>, part))
        .collect()
}

impl<S: Space> Iterate<S>
where
    DefaultAllocator: Allocator<S::Knot, S::Knot> + Allocator<S::Knot>,
{
    /// The knots moved by `step` (per knot, the point's then the velocity's coordinates).
    fn moved(
        &self,
        space: &S,
        step: &[OVector<f64, S::Knot>],
    ) -> (Vec<S::Point>, Vec<DVector<f64>>) {
        let d = space.dimension();
        self.points
            .iter()
            .zip(&self.velocities)
            .zip(step)
            .map(|((x, v), s)| {
                space.step(x, v, &s.rows(0, d).into_owned(), &s.rows(d, d).into_owned())
            })
            .unzip()
    }

    /// The fit, with the trace of `d x_i / d q_j` for the linearised conditions at this
    /// iterate: `dz = J^-1 diag(c_k) dq` enters through the jerk rows (`-c_k log_{x_k} q_k`),
    /// so block `k` contributes `c_k tr([J^-1]_kk)` of its point rows and jerk columns. `J` is
    /// the model system, exact on `R^n`. Only with `influence`: it costs a factoring.
    fn into_fit(
        self,
        space: &S,
        times: &[f64],
        coupling: &[f64],
        influence: bool,
    ) -> Result<Fit<S>> {
        let influence = influence
            .then(|| self.influence(space, times, coupling))
            .transpose()?;
        Ok(Fit {
            spline: self.spline,
            misfits: self.misfits,
            influence,
        })
    }

    fn influence(&self, space: &S, times: &[f64], coupling: &[f64]) -> Result<f64> {
        let d = space.dimension();
        let transports: Vec<DMatrix<f64>> = self
            .points
            .windows(2)
            .map(|pair| space.transport(&pair[0], &pair[1]))
            .collect();
        let blocks = system(times, &transports, coupling, space.knot())
            .inverse_diagonal()
            .ok_or(Error::SmoothingFailed {
                knot: 0,
                residual: f64::NAN,
            })?;
        Ok(blocks
            .iter()
            .zip(coupling)
            .map(|(b, c)| c * b.view((0, d), (d, d)).trace())
            .sum())
    }
}

/// Trials from an iterate whose largest relative residual is above this are evaluated with
/// [`Space::rough_hermite`] (the iterate at the start always): at the benchmark's N = 1e4 the
/// first three of six.
const ROUGH: f64 = 1e-5;
/// The model steps that factor the model at their own iterate before it is kept.
const FRESH_STEPS: usize = 2;
/// A model step that lowers the largest relative residual by less than this hands over to
/// Newton-Krylov steps.
const MODEL_CONTRACTION: f64 = 0.1;
/// The Krylov solve of a Newton step: its relative tolerance and its number of products.
const KRYLOV_TOLERANCE: f64 = 1e-3;
const KRYLOV_PRODUCTS: usize = 12;
/// The largest coordinate change of a central-difference product: its error is of the step's
/// square, where a forward difference's first-order error swamps the nearly singular directions
/// of a large `lam` (the residual then stalls near 1e-9).
const DIFFERENCE_STEP: f64 = 1e-5;

/// The smoothing spline of `data` at the (checked) `times`, with `lam > 0` and the (checked)
/// `weights`: [`solve`] from the data; where that fails (a large `lam`, whose model is nearly
/// singular), continuation in `lam` from a smaller one that the data start solves, each solution
/// the start of the next, in geometric steps that shrink after a failure. The influence
/// trace only with `influence`.
pub(crate) fn fit<S: Space>(
    space: &S,
    times: &[f64],
    data: &[S::Point],
    weights: &[f64],
    lam: f64,
    influence: bool,
) -> Result<Fit<S>>
where
    DefaultAllocator: Allocator<S::Knot, S::Knot> + Allocator<S::Knot>,
{
    let d = space.dimension();
    let coupling: Vec<f64> = weights.iter().map(|w| w / lam).collect();
    let from_data = || (data.to_vec(), vec![DVector::zeros(d); times.len()]);
    let direct = match solve(space, times, data, weights, lam, from_data()) {
        Ok(it) => return it.into_fit(space, times, &coupling, influence),
        Err(error) => error,
    };
    let mut low = lam;
    let mut solved = loop {
        low *= LAM_DESCENT;
        if low < lam * LAM_RANGE {
            return Err(direct);
        }
        if let Ok(it) = solve(space, times, data, weights, low, from_data()) {
            break it;
        }
    };
    let reached = continuation(FIRST_STEP, MAX_STEP, MIN_STEP, |_, next| {
        let start = (solved.points.clone(), solved.velocities.clone());
        let at = low * (lam / low).powf(next);
        solve(space, times, data, weights, at, start)
            .map(|it| solved = it)
            .is_ok()
    });
    if reached {
        solved.into_fit(space, times, &coupling, influence)
    } else {
        Err(direct)
    }
}

/// The factor between the `lam` tried from the data when the given one fails, and the
/// smallest of them relative to the given one.
const LAM_DESCENT: f64 = 0.01;
const LAM_RANGE: f64 = 1e-12;
/// First, largest and smallest steps of the continuation, as fractions of `log(lam / low)`.
const FIRST_STEP: f64 = 0.25;
const MAX_STEP: f64 = 0.5;
const MIN_STEP: f64 = 1e-3;

/// The conditions at `lam` solved from `start` (knot points and velocities). Steps from the
/// model Jacobian `M` while they contract well (on `R^n` the first is exact); then inexact
/// Newton steps, `J M^-1 y = -r` by GMRES with `J` applied by central differences of the exact
/// residuals, each step kept only if it lowers the residuals.
fn solve<S: Space>(
    space: &S,
    times: &[f64],
    data: &[S::Point],
    weights: &[f64],
    lam: f64,
    start: (Vec<S::Point>, Vec<DVector<f64>>),
) -> Result<Iterate<S>>
where
    DefaultAllocator: Allocator<S::Knot, S::Knot> + Allocator<S::Knot>,
{
    let d = space.dimension();
    let knot = space.knot();
    let n = times.len() - 1;
    let coupling: Vec<f64> = weights.iter().map(|w| w / lam).collect();
    let evaluate = |(points, velocities), rough| {
        iterate(space, times, data, &coupling, points, velocities, rough)
    };
    let mut it = evaluate(start, true)?;
    // The shortest interval at each knot, and the longest chord of the data: no step moves a
    // knot by more than `REACH` chords (nor its velocity by more than that over its interval),
    // which keeps the Hermite solves of a far-off model step (a large `lam` leaves the model
    // nearly singular) from running on wild end data.
    let spacing: Vec<f64> = (0..=n)
        .map(|k| {
            let before = if k > 0 {
                times[k] - times[k - 1]
            } else {
                f64::INFINITY
            };
            let after = if k < n {
                times[k + 1] - times[k]
            } else {
                f64::INFINITY
            };
            before.min(after)
        })
        .collect();
    let reach = data
        .windows(2)
        .filter_map(|pair| space.log(&pair[0], &pair[1]))
        .map(|l| l.amax())
        .fold(f64::MIN_POSITIVE, f64::max);
    let mut krylov = false;
    // From the second step's iterate on the knots move little (the first step takes them from
    // the data, about one noise away), so the model factored there serves the model steps that
    // follow while they contract well, as they did at the benchmark's N = 1e4 (the same
    // residuals to three digits). A slow step from it, or none found, refactors at the current
    // iterate.
    let mut kept = None;
    let mut history = Vec::with_capacity(MAX_ITERATIONS);
    for _ in 0..MAX_ITERATIONS {
        let (worst, relative) = it.conditions.worst();
        // Only exact pieces are accepted (nor does a rough iterate stop on the floor).
        if it.rough && relative <= FLOOR {
            it = evaluate((it.points, it.velocities), false)?;
            continue;
        }
        if relative <= ACCEPT {
            return Ok(it);
        }
        let failed = Error::SmoothingFailed {
            knot: worst,
            residual: relative,
        };
        // Crawling steps mean a start too far for these steps: the caller's continuation in
        // `lam` then takes shorter ones.
        if history.len() >= STALL && relative > STALL_RATIO * history[history.len() - STALL] {
            return Err(failed);
        }
        history.push(relative);
        let fresh = krylov || kept.is_none() || history.len() <= FRESH_STEPS;
        if fresh {
            let transports: Vec<DMatrix<f64>> = (0..n)
                .map(|k| space.transport(&it.points[k], &it.points[k + 1]))
                .collect();
            kept = Some(
                system(times, &transports, &coupling, knot)
                    .factor(false)
                    .ok_or(failed.clone())?,
            );
        }
        let model = kept.as_ref().expect("factored above");
        let precondition = |u: &DVector<f64>| model.solve(&split(u, knot)).map(|s| flatten(&s));
        let r = flatten(&it.conditions.residuals);
        let step = if krylov {
            let product = |u: &DVector<f64>| {
                let p = precondition(u)?;
                let eps = DIFFERENCE_STEP / p.amax().max(1e-300);
                let ahead = evaluate(it.moved(space, &split(&(&p * eps), knot)), false).ok()?;
                let behind = evaluate(it.moved(space, &split(&(&p * -eps), knot)), false).ok()?;
                Some(
                    (flatten(&ahead.conditions.residuals) - flatten(&behind.conditions.residuals))
                        / (2.0 * eps),
                )
            };
            gmres(product, &-&r, KRYLOV_TOLERANCE, KRYLOV_PRODUCTS).and_then(|y| precondition(&y))
        } else {
            precondition(&-&r)
        }
        .filter(|s| s.iter().all(|x| x.is_finite()))
        .ok_or(failed.clone())?;
        let step = split(&step, knot);
        let merit = it.conditions.merit();
        let mut fraction = step
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let h = spacing[k];
                let far = s.rows(0, d).amax().max(h * s.rows(d, d).amax());
                (REACH * reach / far).min(1.0)
            })
            .fold(1.0, f64::min);
        let mut next = None;
        for _ in 0..MAX_HALVINGS {
            let scaled: Vec<OVector<f64, S::Knot>> = step.iter().map(|s| s * fraction).collect();
            if let Ok(trial) = evaluate(it.moved(space, &scaled), relative > ROUGH) {
                if trial.conditions.merit() < merit {
                    next = Some(trial);
                    break;
                }
            }
            if relative <= FLOOR {
                break;
            }
            fraction *= 0.5;
        }
        match next {
            Some(next) => {
                let slow = next.conditions.worst().1 > MODEL_CONTRACTION * relative;
                if slow && !fresh {
                    kept = None;
                } else {
                    krylov |= slow;
                }
                it = next;
            }
            None if relative <= FLOOR => return Ok(it),
            None if !fresh => kept = None,
            None if !krylov => krylov = true,
            None => return Err(failed),
        }
    }
    let (knot, residual) = it.conditions.worst();
    Err(Error::SmoothingFailed { knot, residual })
}

/// A smoothing spline: the curve, an ordinary spline through its fitted knot points, with the
/// smoothing parameter and the misfit at every keyframe.
#[derive(Clone, Debug)]
pub struct Smoothed<S> {
    /// The spline (Hermite through the fitted points and velocities, C2 with natural ends).
    pub spline: S,
    /// The smoothing parameter `lam` of `J = sum_i w_i d(x(t_i), q_i)^2 + lam Phi`.
    pub lam: f64,
    /// The geodesic distance `d(x(t_i), q_i)` at every keyframe (for poses, of the positions
    /// then of the orientations: `2 (N + 1)` values).
    pub residuals: Vec<f64>,
    /// The trace of the influence matrix `A = d x(t_i) / d q_j` (tangent coordinates), the
    /// effective number of parameters that generalised cross-validation divides by: on `R^n`
    /// exactly that of the linear smoother (scipy's `tr(A)` per coordinate, times `n`); on a
    /// curved space that of the conditions linearised at the solution in the knots' tangent
    /// coordinates with the Euclidean cubic's Jacobian. For poses, the positions' plus the
    /// orientations'. `None` unless asked for (it costs about a tenth of the construction).
    pub influence: Option<f64>,
}

fn distances(misfits: &[DVector<f64>]) -> Vec<f64> {
    misfits.iter().map(|l| l.norm()).collect()
}

impl RotationSpline {
    /// The smoothing spline of the rotations: the minimiser of
    /// `J = sum_i w_i angle(x(t_i)^T q_i)^2 + lam integral |w'|^2 dt` over C1 curves, with
    /// `lam > 0` and the weights `w_i` (all ones if `None`; at least two positive). A
    /// Riemannian cubic on each interval, C2 with natural ends; with `influence`, the trace
    /// of its influence matrix.
    pub fn smooth(
        times: &[f64],
        rotations: &[UnitQuaternion<f64>],
        lam: f64,
        weights: Option<&[f64]>,
        influence: bool,
    ) -> Result<Smoothed<Self>> {
        validate::keyframes(times, rotations.len())?;
        let weights = check(lam, weights, times.len())?;
        let fit = fit(&Rotations, times, rotations, &weights, lam, influence)?;
        Ok(Smoothed {
            residuals: distances(&fit.misfits),
            spline: fit.spline,
            lam,
            influence: fit.influence,
        })
    }
}

impl<M: Manifold> ManifoldSpline<M> {
    /// The smoothing spline of the points (ambient coordinates, on the manifold): the minimiser
    /// of `J = sum_i w_i d(x(t_i), q_i)^2 + lam Phi` over C1 curves, with `lam > 0` and the
    /// weights `w_i` (all ones if `None`; at least two positive). On `Euclidean(n)` this is
    /// scipy's `make_smoothing_spline(t, q, w, lam)` in every coordinate. With `project`,
    /// points are projected onto the manifold instead of checked. With `influence`, the trace
    /// of its influence matrix.
    pub fn smooth(
        manifold: M,
        times: &[f64],
        points: &[DVector<f64>],
        lam: f64,
        weights: Option<&[f64]>,
        project: bool,
        influence: bool,
    ) -> Result<Smoothed<Self>> {
        validate::keyframes(times, points.len())?;
        let weights = check(lam, weights, times.len())?;
        let points = crate::ambient::spline::points(&manifold, "points", points, project)?;
        let fit = fit(
            &Embedded(&manifold),
            times,
            &points,
            &weights,
            lam,
            influence,
        )?;
        Ok(Smoothed {
            residuals: distances(&fit.misfits),
            spline: fit.spline,
            lam,
            influence: fit.influence,
        })
    }
}

impl PoseSpline {
    /// The smoothing spline of the poses, on `R^3 x SO(3)` with the metric
    /// `|dp|^2 / L^2 + |dtheta|^2`: `J = sum_i w_i (|p(t_i) - p_i|^2 / L^2 + angle_i^2) + lam
    /// (Phi_rotation + Phi_position / L^2)`, which decouples into the smoothing splines of the
    /// positions and of the orientations with the same `lam` (the length scale cancels in the
    /// position's part). Residuals: the position distances, then the rotation angles. With
    /// `influence`, the trace of its influence matrix.
    pub fn smooth(
        times: &[f64],
        positions: &[Vector3<f64>],
        rotations: &[UnitQuaternion<f64>],
        lam: f64,
        weights: Option<&[f64]>,
        length_scale: f64,
        influence: bool,
    ) -> Result<Smoothed<Self>> {
        validate::vectors("positions", positions, times.len())?;
        let orientation = RotationSpline::smooth(times, rotations, lam, weights, influence)?;
        let points: Vec<DVector<f64>> = positions
            .iter()
            .map(|p| DVector::from_column_slice(p.as_slice()))
            .collect();
        let position = ManifoldSpline::smooth(
            Euclidean::new(3),
            times,
            &points,
            lam,
            weights,
            false,
            influence,
        )?;
        let mut residuals = position.residuals;
        residuals.extend(orientation.residuals);
        Ok(Smoothed {
            spline: PoseSpline::from_parts(position.spline, orientation.spline, length_scale)?,
            lam,
            residuals,
            influence: position
                .influence
                .zip(orientation.influence)
                .map(|(p, o)| p + o),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ambient::manifold::Sphere;
    use crate::ambient::spline::CurveQuantity;
    use crate::so3;
    use crate::so3::spline::{EndConditions, Frame};

    /// Noisy samples of a smooth motion: `n + 1` knots on `[0, 2]`, deterministic noise.
    fn noisy(n: usize, noise: f64) -> (Vec<f64>, Vec<Vector3<f64>>) {
        let times: Vec<f64> = (0..=n).map(|k| 2.0 * k as f64 / n as f64).collect();
        let vectors = times
            .iter()
            .enumerate()
            .map(|(k, &t)| {
                let wobble = |j: usize| noise * ((k * 7 + j * 3) as f64 * 1.7).sin();
                Vector3::new(
                    0.8 * t + wobble(0),
                    (1.3 * t).sin() + wobble(1),
                    0.3 * t * t + wobble(2),
                )
            })
            .collect();
        (times, vectors)
    }

    /// The knot conditions measured on the curve itself, by evaluating it just before and
    /// after each knot: the C2 jump and the jerk jump minus `(w / lam) log`, relative.
    fn rotation_conditions(
        s: &Smoothed<RotationSpline>,
        times: &[f64],
        q: &[UnitQuaternion<f64>],
    ) -> f64 {
        let spline = &s.spline;
        let n = times.len() - 1;
        let mut worst: f64 = 0.0;
        for k in 0..=n {
            let x = spline.rotation(times[k]).unwrap();
            let data = so3::log(&so3::between(&x, &q[k])) / s.lam;
            let side = |k: usize, at: usize| spline.interval_ends(k)[at];
            let zero = [Vector3::zeros(); 2];
            let before = if k > 0 { side(k - 1, 1) } else { zero };
            let after = if k < n { side(k, 0) } else { zero };
            // The interval's own scales, `1 / h^2` and `1 / h^3` (unit speed).
            let h = times[k.max(1)] - times[k.max(1) - 1];
            let accel = (1.0 / (h * h)).max(before[0].norm()).max(after[0].norm());
            let jerk = (1.0 / (h * h * h)).max(data.norm()).max(after[1].norm());
            worst = worst
                .max((before[0] - after[0]).norm() / accel)
                .max((after[1] - before[1] - data).norm() / jerk);
        }
        worst
    }

    #[test]
    fn rotation_smoothing_meets_its_conditions() {
        let (times, vectors) = noisy(40, 0.05);
        let q: Vec<UnitQuaternion<f64>> = vectors.iter().map(so3::exp).collect();
        for lam in [1e-4, 1e-2, 1.0, 1e4] {
            let s = RotationSpline::smooth(&times, &q, lam, None, false).unwrap();
            let worst = rotation_conditions(&s, &times, &q);
            assert!(worst < 1e-9, "lam {lam}: {worst}");
        }
    }

    #[test]
    fn sphere_smoothing_meets_its_conditions() {
        let (times, vectors) = noisy(30, 0.05);
        let sphere = Sphere::new(2);
        let north = DVector::from_column_slice(&[0.0, 0.0, 1.0]);
        let points: Vec<DVector<f64>> = vectors
            .iter()
            .map(|v| sphere.exp(&north, &DVector::from_column_slice(&[v.x, v.y, 0.0])))
            .collect();
        for lam in [1e-3, 1e-1] {
            let s =
                ManifoldSpline::smooth(sphere, &times, &points, lam, None, false, false).unwrap();
            let n = times.len() - 1;
            for k in 0..=n {
                let x = s.spline.evaluate(times[k], CurveQuantity::Point).unwrap();
                let data = sphere.log(&x, &points[k]).unwrap() / lam;
                let zero = [DVector::zeros(3), DVector::zeros(3)];
                let before = if k > 0 {
                    s.spline.interval_ends(k - 1)[1].clone()
                } else {
                    zero.clone()
                };
                let after = if k < n {
                    s.spline.interval_ends(k)[0].clone()
                } else {
                    zero
                };
                let h = times[1] - times[0];
                let jerk = (1.0 / (h * h * h)).max(data.norm());
                assert!(
                    (&before[0] - &after[0]).norm() < 1e-9 / (h * h),
                    "lam {lam} knot {k}"
                );
                assert!(
                    (&after[1] - &before[1] - &data).norm() < 1e-9 * jerk,
                    "lam {lam} knot {k}"
                );
            }
        }
    }

    #[test]
    fn small_smoothing_approaches_the_interpolating_spline() {
        let (times, vectors) = noisy(12, 0.1);
        let q: Vec<UnitQuaternion<f64>> = vectors.iter().map(so3::exp).collect();
        let natural = RotationSpline::interpolate(&times, &q, EndConditions::Natural).unwrap();
        let mut previous = f64::INFINITY;
        for lam in [1e-6, 1e-8, 1e-10] {
            let s = RotationSpline::smooth(&times, &q, lam, None, false).unwrap();
            let gap = (0..=100)
                .map(|i| {
                    let t = 2.0 * i as f64 / 100.0;
                    let a = s.spline.angular_velocity(t, Frame::Body).unwrap();
                    (a - natural.angular_velocity(t, Frame::Body).unwrap()).norm()
                })
                .fold(0.0, f64::max);
            assert!(gap < previous * 0.05, "lam {lam}: {gap} after {previous}");
            previous = gap;
        }
    }

    #[test]
    fn refuses_bad_smoothing_and_weights() {
        assert!(matches!(
            check(-1.0, None, 3),
            Err(Error::NotPositive { .. })
        ));
        assert!(matches!(
            check(f64::NAN, None, 3),
            Err(Error::NotPositive { .. })
        ));
        assert!(matches!(
            check(0.0, None, 3),
            Err(Error::NotPositive { .. })
        ));
        assert!(matches!(
            check(1.0, Some(&[1.0, 1.0]), 3),
            Err(Error::LengthMismatch {
                argument: "weights",
                ..
            })
        ));
        assert!(matches!(
            check(1.0, Some(&[1.0, f64::INFINITY, 1.0]), 3),
            Err(Error::NonFinite {
                argument: "weights",
                index: 1
            })
        ));
        assert!(matches!(
            check(1.0, Some(&[1.0, -1.0, 1.0]), 3),
            Err(Error::NegativeWeight { index: 1, .. })
        ));
        assert!(matches!(
            check(1.0, Some(&[0.0, 0.0, 0.0]), 3),
            Err(Error::TooFewWeighted { got: 0 })
        ));
        assert_eq!(check(1.0, None, 3).unwrap(), vec![1.0; 3]);
    }
}
