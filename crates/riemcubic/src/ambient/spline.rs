//! Riemannian cubic splines on any [`Manifold`]: Hermite (C1) and C2 interpolation.

use nalgebra::DVector;

use crate::ambient::flow::{self, Trajectory};
use crate::ambient::hermite::{self, HermiteData, Knot};
use crate::ambient::manifold::{Manifold, MEMBERSHIP_TOLERANCE};
use crate::error::{Error, Result};
use crate::extrapolate::{self, Extrapolate, MAX_EXTRAPOLATION_STEPS};
use crate::numerics::assembly::{self, Ends, Intervals, Linearisation, Pair, Sensitivity};
use crate::numerics::descent;
use crate::serial::{self, Kind, Reader, Writer};
use crate::validate;

/// End conditions of a C2 interpolating spline on a manifold.
#[derive(Clone, Debug, PartialEq)]
pub enum ManifoldEnds {
    /// Zero covariant acceleration at both ends.
    Natural,
    /// Given velocities (ambient coordinates, tangent) at the first and last knots.
    Clamped {
        /// Velocity at the first knot.
        start: DVector<f64>,
        /// Velocity at the last knot.
        end: DVector<f64>,
    },
    /// A closed curve: the first and last points agree and the curve is C2 across them.
    Periodic,
}

/// What to evaluate on a curve in a manifold; every value is in ambient coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CurveQuantity {
    /// The point `x(t)`.
    Point = 0,
    /// The velocity `x'(t)`.
    Velocity = 1,
    /// The covariant acceleration `D_t x'`.
    Acceleration = 2,
    /// The covariant jerk `D_t^2 x'` (it may jump at the knots).
    Jerk = 3,
}

/// A Riemannian cubic spline on a manifold `M`: on each knot interval a critical point of
/// `Phi = integral <D_t x', D_t x'> dt`, solved to solver tolerance in ambient coordinates.
/// Evaluation is O(1) per query after locating the interval (Taylor coefficients of the steps).
///
/// ```
/// use nalgebra::DVector;
/// use riemcubic::{CurveQuantity, ManifoldEnds, ManifoldSpline, Sphere};
///
/// let points: Vec<DVector<f64>> = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]]
///     .iter()
///     .map(|p| DVector::from_column_slice(p))
///     .collect();
/// let times = [0.0, 1.0, 2.5];
/// let ends = ManifoldEnds::Natural;
/// let spline = ManifoldSpline::interpolate(Sphere::new(2), &times, &points, ends, false).unwrap();
/// let x = spline.evaluate(1.7, CurveQuantity::Point).unwrap();
/// assert!((x.norm() - 1.0).abs() < 1e-12);
/// let a = spline.evaluate(0.0, CurveQuantity::Acceleration).unwrap();
/// assert!(a.norm() < 1e-9);
/// ```
#[derive(Clone, Debug)]
pub struct ManifoldSpline<M: Manifold> {
    manifold: M,
    times: Vec<f64>,
    knot_velocities: Vec<DVector<f64>>,
    pieces: Vec<Trajectory>,
}

/// An end interval's cubic continued beyond the span, in the direction away from it.
struct Continuation {
    trajectory: Trajectory,
    /// The knot where the continuation starts, `+1` after the span or `-1` before it, and the
    /// end interval's length, whose scaled time the trajectory runs in.
    origin: f64,
    direction: f64,
    h: f64,
}

impl Continuation {
    fn at(&self, t: f64, quantity: CurveQuantity) -> DVector<f64> {
        let order = quantity as usize;
        let s = (t - self.origin) / self.h * self.direction;
        self.trajectory.component(order, s) * (self.direction / self.h).powi(order as i32)
    }
}

/// Checks (or, with `project`, projects) the points.
pub(crate) fn points<M: Manifold>(
    manifold: &M,
    argument: &'static str,
    given: &[DVector<f64>],
    project: bool,
) -> Result<Vec<DVector<f64>>> {
    given
        .iter()
        .enumerate()
        .map(|(index, x)| {
            finite_vector(manifold, argument, index, x)?;
            let defect = manifold.point_defect(x);
            if defect <= MEMBERSHIP_TOLERANCE && !project {
                return Ok(x.clone());
            }
            match manifold.project_point(x) {
                Some(p) if project => Ok(p),
                _ => Err(Error::NotOnManifold {
                    argument,
                    index,
                    defect,
                }),
            }
        })
        .collect()
}

/// Checks (or, with `project`, projects) tangent vectors at the points `at`.
fn tangents<M: Manifold>(
    manifold: &M,
    argument: &'static str,
    given: &[DVector<f64>],
    at: &[&DVector<f64>],
    project: bool,
) -> Result<Vec<DVector<f64>>> {
    given
        .iter()
        .zip(at)
        .enumerate()
        .map(|(index, (v, x))| {
            finite_vector(manifold, argument, index, v)?;
            if project {
                return Ok(manifold.project_tangent(x, v));
            }
            let defect = manifold.tangent_defect(x, v);
            if defect > MEMBERSHIP_TOLERANCE {
                return Err(Error::NotTangent {
                    argument,
                    index,
                    defect,
                });
            }
            Ok(v.clone())
        })
        .collect()
}

fn finite_vector<M: Manifold>(
    manifold: &M,
    argument: &'static str,
    index: usize,
    v: &DVector<f64>,
) -> Result<()> {
    if v.len() != manifold.ambient_dimension() {
        return Err(Error::WrongDimension {
            argument,
            index,
            expected: manifold.ambient_dimension(),
            got: v.len(),
        });
    }
    if !v.iter().all(|c| c.is_finite()) {
        return Err(Error::NonFinite { argument, index });
    }
    Ok(())
}

/// The intervals of a spline on a manifold, for the shared assembly.
struct ManifoldIntervals<'a, M: Manifold> {
    manifold: &'a M,
    times: &'a [f64],
    knots: &'a [Knot],
}

impl<M: Manifold> ManifoldIntervals<'_, M> {
    fn data(&self, k: usize, [v0, v1]: Pair) -> HermiteData<'_, M> {
        let h = self.length(k);
        let (start, end) = (&self.knots[k], &self.knots[k + 1]);
        HermiteData {
            manifold: self.manifold,
            start,
            end,
            w0: &start.basis * v0 * h,
            w1: &end.basis * v1 * h,
        }
    }
}

impl<M: Manifold> Intervals for ManifoldIntervals<'_, M> {
    fn dimension(&self) -> usize {
        self.manifold.dimension()
    }

    fn count(&self) -> usize {
        self.knots.len() - 1
    }

    fn length(&self, k: usize) -> f64 {
        self.times[k + 1] - self.times[k]
    }

    fn chord_model(&self, k: usize, v: &[DVector<f64>]) -> Linearisation {
        let (a, b) = (&self.knots[k], &self.knots[k + 1]);
        let m = self.manifold;
        let zero = || DVector::zeros(a.x.len());
        let chord_start = &a.dual * m.log(&a.x, &b.x).unwrap_or_else(zero);
        let chord_end = -(&b.dual * m.log(&b.x, &a.x).unwrap_or_else(zero));
        Linearisation::chord_model(
            &chord_start,
            &chord_end,
            &(&a.dual * &b.basis),
            &(&b.dual * &a.basis),
            &v[k],
            &v[k + 1],
            self.length(k),
        )
    }

    fn solve(&self, k: usize, v: Pair, guess: Option<DVector<f64>>) -> Result<Sensitivity> {
        let failed = |residual| Error::HermiteFailed {
            interval: k,
            residual,
        };
        let data = self.data(k, v);
        let solution = match guess {
            Some(guess) => hermite::newton(&data, guess, true),
            None => hermite::solve(&data, None, true),
        }
        .map_err(failed)?;
        let shot = &solution.shot;
        let energy = data
            .trajectory(&solution.unknowns)
            .acceleration_energy(self.manifold);
        Sensitivity::new(
            solution.unknowns.clone(),
            &shot.jacobian,
            (&shot.end_acceleration, &shot.end_acceleration_jacobian),
            self.length(k),
            data.velocity_scale(),
            energy,
        )
        .ok_or(failed(f64::NAN))
    }
}

impl<M: Manifold> ManifoldSpline<M> {
    /// The Hermite spline: on each interval the Riemannian cubic with the given points and
    /// velocities (ambient coordinates, tangent) at its ends; C1 at the knots. With `project`,
    /// points and velocities are projected onto the manifold and its tangent spaces instead of
    /// checked.
    pub fn hermite(
        manifold: M,
        times: &[f64],
        points: &[DVector<f64>],
        velocities: &[DVector<f64>],
        project: bool,
    ) -> Result<Self> {
        validate::keyframes(times, points.len())?;
        if velocities.len() != times.len() {
            return Err(Error::LengthMismatch {
                argument: "velocities",
                expected: times.len(),
                got: velocities.len(),
            });
        }
        let points = self::points(&manifold, "points", points, project)?;
        let at: Vec<&DVector<f64>> = points.iter().collect();
        let velocities = tangents(&manifold, "velocities", velocities, &at, project)?;
        let knots: Vec<Knot> = points
            .into_iter()
            .map(|x| Knot::new(&manifold, x))
            .collect();
        let pieces = (0..times.len() - 1)
            .map(|k| {
                let h = times[k + 1] - times[k];
                let data = HermiteData {
                    manifold: &manifold,
                    start: &knots[k],
                    end: &knots[k + 1],
                    w0: &velocities[k] * h,
                    w1: &velocities[k + 1] * h,
                };
                let solution = hermite::solve(&data, None, false).map_err(|residual| {
                    Error::HermiteFailed {
                        interval: k,
                        residual,
                    }
                })?;
                Ok(data.trajectory(&solution.unknowns))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            manifold,
            times: times.to_vec(),
            knot_velocities: velocities,
            pieces,
        })
    }

    /// The C2 interpolating spline: the minimiser of `Phi` over C1 interpolants of the points,
    /// with the given end conditions (see [`ManifoldSpline::hermite`] for `project`).
    pub fn interpolate(
        manifold: M,
        times: &[f64],
        points: &[DVector<f64>],
        ends: ManifoldEnds,
        project: bool,
    ) -> Result<Self> {
        validate::keyframes(times, points.len())?;
        let mut points = self::points(&manifold, "points", points, project)?;
        let n = times.len() - 1;
        let d = manifold.dimension();
        let mut knots: Vec<Knot> = points
            .iter()
            .map(|x| Knot::new(&manifold, x.clone()))
            .collect();
        let mut velocities = vec![DVector::zeros(d); n + 1];
        let layout = match &ends {
            ManifoldEnds::Natural => Ends::Natural,
            ManifoldEnds::Clamped { start, end } => {
                let given = [start.clone(), end.clone()];
                let at = [&points[0], &points[n]];
                let ends = tangents(&manifold, "end_velocities", &given, &at, project)?;
                velocities[0] = &knots[0].dual * &ends[0];
                velocities[n] = &knots[n].dual * &ends[1];
                Ends::Clamped
            }
            ManifoldEnds::Periodic => {
                let distance = (&points[n] - &points[0]).amax();
                if distance > 1e-12 {
                    return Err(Error::NotClosed { distance });
                }
                points[n] = points[0].clone();
                knots[n] = knots[0].clone();
                Ends::Periodic
            }
        };
        let intervals = ManifoldIntervals {
            manifold: &manifold,
            times,
            knots: &knots,
        };
        let (velocities, solved) = descent::knot_velocities(&intervals, layout, velocities)?;
        let pieces = solved
            .iter()
            .enumerate()
            .map(|(k, s)| {
                intervals
                    .data(k, assembly::pair(&velocities, k))
                    .trajectory(&s.unknowns)
            })
            .collect();
        let knot_velocities = knots
            .iter()
            .zip(&velocities)
            .map(|(knot, v)| &knot.basis * v)
            .collect();
        Ok(Self {
            manifold,
            times: times.to_vec(),
            knot_velocities,
            pieces,
        })
    }

    /// The spline as bytes (its manifold's name, knots and solved dense output), which
    /// [`Self::from_bytes`] reads back into a spline that evaluates bit for bit as this one.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(Kind::Manifold);
        self.write_to(&mut w);
        w.finish()
    }

    /// The spline on `manifold` saved by [`Self::to_bytes`]; [`Error::InvalidBytes`] for
    /// anything else, including a spline saved on another manifold.
    pub fn from_bytes(manifold: M, bytes: &[u8]) -> Result<Self> {
        let mut r = Reader::new(bytes, Kind::Manifold)?;
        let spline = Self::read_from(manifold, &mut r)?;
        r.finish()?;
        Ok(spline)
    }

    pub(crate) fn write_to(&self, w: &mut Writer) {
        w.str(&self.manifold.name());
        w.f64s(self.times.iter().copied());
        w.u64(self.knot_velocities.len());
        for v in &self.knot_velocities {
            w.f64s(v.iter().copied());
        }
        self.pieces.iter().for_each(|p| p.write_to(w));
    }

    pub(crate) fn read_from(manifold: M, r: &mut Reader<'_>) -> Result<Self> {
        let name = r.str()?;
        if name != manifold.name() {
            return Err(serial::invalid(format!(
                "they hold a spline on {name}, not on {}",
                manifold.name()
            )));
        }
        let times = r.f64s("a knot time")?;
        let width = manifold.ambient_dimension();
        let n = r.count("knot velocities", 8 + 8 * width)?;
        let knot_velocities = (0..n)
            .map(|_| {
                let v = r.f64s("a knot velocity")?;
                (v.len() == width)
                    .then(|| DVector::from_vec(v))
                    .ok_or_else(|| serial::invalid("a knot velocity has the wrong dimension"))
            })
            .collect::<Result<Vec<_>>>()?;
        validate::keyframes(&times, n)
            .map_err(|e| serial::invalid(format!("the knots are not a spline's: {e}")))?;
        let pieces = (1..times.len())
            .map(|_| Trajectory::read_from(r, width))
            .collect::<Result<_>>()?;
        Ok(Self {
            manifold,
            times,
            knot_velocities,
            pieces,
        })
    }

    /// The manifold.
    pub fn manifold(&self) -> &M {
        &self.manifold
    }

    /// The knot times (s).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The velocities at the knots (ambient coordinates): given or solved for.
    pub fn knot_velocities(&self) -> &[DVector<f64>] {
        &self.knot_velocities
    }

    /// `quantity` at `t` (ambient coordinates), which must lie in `[t_0, t_N]`.
    pub fn evaluate(&self, t: f64, quantity: CurveQuantity) -> Result<DVector<f64>> {
        let mut out = DVector::zeros(self.manifold.ambient_dimension());
        self.evaluate_into(&[t], quantity, out.as_mut_slice())?;
        Ok(out)
    }

    /// `quantity` at `t` in the span: `(k, s)` its interval and scaled time there.
    fn sample(&self, (k, s): (usize, f64), quantity: CurveQuantity) -> DVector<f64> {
        let h = self.times[k + 1] - self.times[k];
        // The discriminant is the order: the component of the state `(x, V1, V2, V3)`.
        let order = quantity as usize;
        self.pieces[k].component(order, s) / h.powi(order as i32)
    }

    /// Interval `k`'s covariant acceleration and jerk (ambient coordinates) at its start and its
    /// end (`[[acceleration, jerk]; 2]`): the one-sided values at its knots.
    pub(crate) fn interval_ends(&self, k: usize) -> [[DVector<f64>; 2]; 2] {
        [0.0, 1.0].map(|s| {
            [CurveQuantity::Acceleration, CurveQuantity::Jerk].map(|q| self.sample((k, s), q))
        })
    }

    /// Evaluates `quantity` at every time in `times`, writing `m` values per time (the ambient
    /// dimension) into `out`. Times must lie in `[t_0, t_N]` (see [`Self::extrapolate_into`]
    /// for times beyond).
    pub fn evaluate_into(
        &self,
        times: &[f64],
        quantity: CurveQuantity,
        out: &mut [f64],
    ) -> Result<()> {
        self.extrapolate_into(times, quantity, Extrapolate::Refuse, out)
    }

    /// [`Self::evaluate_into`] with times outside `[t_0, t_N]` treated as `extrapolate` says.
    pub fn extrapolate_into(
        &self,
        times: &[f64],
        quantity: CurveQuantity,
        extrapolate: Extrapolate,
        out: &mut [f64],
    ) -> Result<()> {
        let width = self.manifold.ambient_dimension();
        validate::output(out, width, times.len())?;
        let times = extrapolate::queries(&self.times, times, extrapolate)?;
        let [before, after] = match extrapolate {
            Extrapolate::Continue => {
                let [before, after] = extrapolate::reach(&self.times, &times);
                let last = self.pieces.len() - 1;
                [
                    before.map(|q| self.continued(q, 0, true)).transpose()?,
                    after.map(|q| self.continued(q, last, false)).transpose()?,
                ]
            }
            _ => [None, None],
        };
        let (first, last) = (self.times[0], self.times[self.times.len() - 1]);
        for (&t, chunk) in times.iter().zip(out.chunks_exact_mut(width)) {
            let side = if t < first { &before } else { &after };
            if t >= first && t <= last {
                let k = validate::interval(&self.times, t, 0);
                let s = (t - self.times[k]) / (self.times[k + 1] - self.times[k]);
                chunk.copy_from_slice(self.sample((k, s), quantity).as_slice());
            } else if let Some(continuation) = side {
                chunk.copy_from_slice(continuation.at(t, quantity).as_slice());
            } else {
                chunk.fill(f64::NAN);
            }
        }
        Ok(())
    }

    /// The cubic of the end interval `k` (the first if `backwards`) continued to the query
    /// `time` (number `index`).
    fn continued(
        &self,
        (index, time): (usize, f64),
        k: usize,
        backwards: bool,
    ) -> Result<Continuation> {
        let (start, end) = (self.times[k], self.times[k + 1]);
        let h = end - start;
        let (origin, direction, s): (f64, f64, f64) = if backwards {
            (start, -1.0, 0.0)
        } else {
            (end, 1.0, 1.0)
        };
        // Run backwards, `(x, -V1, V2, -V3)` is again a cubic: both ends continue forwards.
        let y = std::array::from_fn(|i| self.pieces[k].component(i, s) * direction.powi(i as i32));
        let span = (time - origin) / h * direction;
        let trajectory = flow::record(
            &self.manifold,
            &flow::State { y },
            span,
            MAX_EXTRAPOLATION_STEPS,
        )
        .ok_or(Error::TooFarBeyond { index, time })?;
        Ok(Continuation {
            trajectory,
            origin,
            direction,
            h,
        })
    }

    /// `Phi` on each interval: `integral <D_t x', D_t x'> dt`.
    pub fn interval_energies(&self) -> Vec<f64> {
        self.pieces
            .iter()
            .zip(self.times.windows(2))
            .map(|(p, w)| p.acceleration_energy(&self.manifold) / (w[1] - w[0]).powi(3))
            .collect()
    }

    /// `Phi = integral <D_t x', D_t x'> dt` over `[t_0, t_N]`.
    pub fn energy(&self) -> f64 {
        self.interval_energies().iter().sum()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::ambient::manifold::{Euclidean, Hyperbolic, Sphere};

    fn on_sphere(v: [f64; 3]) -> DVector<f64> {
        DVector::from_column_slice(&v).normalize()
    }

    /// Four points of S^2 a quarter to a half turn apart, for the knots [0, 1, 2.2, 3].
    pub(crate) fn four_sphere_points() -> Vec<DVector<f64>> {
        [
            [1.0, 0.0, 0.0],
            [0.3, 1.0, 0.2],
            [-0.5, 0.4, 1.0],
            [0.2, -1.0, 0.5],
        ]
        .iter()
        .map(|v| on_sphere(*v))
        .collect()
    }

    /// The natural spline through [`four_sphere_points`] at the knots [0, 1, 2.2, 3].
    pub(crate) fn natural_through_four_sphere_points() -> ManifoldSpline<Sphere> {
        let times = [0.0, 1.0, 2.2, 3.0];
        let points = four_sphere_points();
        ManifoldSpline::interpolate(
            Sphere::new(2),
            &times,
            &points,
            ManifoldEnds::Natural,
            false,
        )
        .unwrap()
    }

    fn check_c2<M: Manifold>(spline: &ManifoldSpline<M>, points: &[DVector<f64>]) {
        let times = spline.times().to_vec();
        for (k, &t) in times.iter().enumerate() {
            let x = spline.evaluate(t, CurveQuantity::Point).unwrap();
            assert!((x - &points[k]).amax() < 1e-12, "knot {k}");
        }
        for k in 1..times.len() - 1 {
            let before = times[k] - (times[k] - times[k - 1]) * 1e-9;
            for q in [CurveQuantity::Velocity, CurveQuantity::Acceleration] {
                let left = spline.evaluate(before, q).unwrap();
                let right = spline.evaluate(times[k], q).unwrap();
                assert!((left - right).amax() < 1e-7, "knot {k}, {q:?}");
            }
        }
    }

    fn continued<M: Manifold>(
        spline: &ManifoldSpline<M>,
        t: f64,
        q: CurveQuantity,
    ) -> DVector<f64> {
        let mut out = DVector::zeros(spline.manifold().ambient_dimension());
        spline
            .extrapolate_into(&[t], q, Extrapolate::Continue, out.as_mut_slice())
            .unwrap();
        out
    }

    #[test]
    fn the_continued_ends_are_the_cubics_a_hermite_solve_finds() {
        // On the sphere and in hyperbolic space, the last interval [2.2, 3] continued to 3.4,
        // and the first [0, 1] back to -0.5, against the Hermite spline with the continued
        // values at its outer knot: the same cubic, found independently of the continuation.
        let sphere = Sphere::new(2);
        let hyperbolic = Hyperbolic::new(2);
        let on_hyperboloid = |v: [f64; 2]| {
            DVector::from_column_slice(&[(1.0 + v[0] * v[0] + v[1] * v[1]).sqrt(), v[0], v[1]])
        };
        let times = [0.0, 1.0, 2.2, 3.0];
        let sphere_points = four_sphere_points();
        let hyperbolic_points: Vec<_> = [[0.0, 0.0], [0.5, 0.2], [0.1, 0.9], [-0.6, 0.4]]
            .iter()
            .map(|v| on_hyperboloid(*v))
            .collect();
        fn check<M: Manifold + Clone>(m: M, times: &[f64], points: &[DVector<f64>]) {
            let s =
                ManifoldSpline::interpolate(m.clone(), times, points, ManifoldEnds::Natural, false)
                    .unwrap();
            for (knots, inner, outer) in [
                ([0.0, 1.0, 2.2, 3.4], 2.2, 3.4),
                ([-0.5, 1.0, 2.2, 3.0], 1.0, -0.5),
            ] {
                let points: Vec<_> = knots
                    .iter()
                    .map(|&t| continued(&s, t, CurveQuantity::Point))
                    .collect();
                let velocities: Vec<_> = knots
                    .iter()
                    .map(|&t| continued(&s, t, CurveQuantity::Velocity))
                    .collect();
                let hermite =
                    ManifoldSpline::hermite(m.clone(), &knots, &points, &velocities, true).unwrap();
                for f in [0.1, 0.5, 0.93] {
                    let t = inner + f * (outer - inner);
                    for q in [
                        CurveQuantity::Point,
                        CurveQuantity::Velocity,
                        CurveQuantity::Acceleration,
                    ] {
                        let (a, b) = (continued(&s, t, q), hermite.evaluate(t, q).unwrap());
                        assert!((&a - &b).amax() < 1e-10, "t = {t}, {q:?}: {a} against {b}");
                    }
                }
            }
        }
        check(sphere, &times, &sphere_points);
        check(hyperbolic, &times, &hyperbolic_points);
    }

    #[test]
    fn a_euclidean_end_continues_as_its_cubic_polynomial() {
        let times = [0.0, 1.0, 2.5];
        let points: Vec<_> = [[0.0, 1.0], [2.0, -1.0], [1.0, 3.0]]
            .iter()
            .map(|p| DVector::from_column_slice(p))
            .collect();
        let s = ManifoldSpline::interpolate(
            Euclidean::new(2),
            &times,
            &points,
            ManifoldEnds::Natural,
            false,
        )
        .unwrap();
        for (end, t) in [(2.5, 4.0), (0.0, -2.0)] {
            let at = |q| s.evaluate(end, q).unwrap();
            let d = t - end;
            let taylor = at(CurveQuantity::Point)
                + at(CurveQuantity::Velocity) * d
                + at(CurveQuantity::Acceleration) * (d * d / 2.0)
                + at(CurveQuantity::Jerk) * (d * d * d / 6.0);
            let value = continued(&s, t, CurveQuantity::Point);
            assert!(
                (&value - &taylor).amax() < 1e-12,
                "{value} against {taylor}"
            );
        }
    }

    #[test]
    fn natural_and_periodic_splines_are_c2_on_the_sphere() {
        let points = four_sphere_points();
        let natural = natural_through_four_sphere_points();
        check_c2(&natural, &points);
        for t in [0.0, 3.0] {
            assert!(
                natural
                    .evaluate(t, CurveQuantity::Acceleration)
                    .unwrap()
                    .amax()
                    < 1e-10
            );
        }
        let mut closed = points.clone();
        closed.push(points[0].clone());
        let times = [0.0, 1.0, 2.2, 3.0, 4.5];
        let periodic = ManifoldSpline::interpolate(
            Sphere::new(2),
            &times,
            &closed,
            ManifoldEnds::Periodic,
            false,
        )
        .unwrap();
        check_c2(&periodic, &closed);
        for q in [CurveQuantity::Velocity, CurveQuantity::Acceleration] {
            let start = periodic.evaluate(0.0, q).unwrap();
            let end = periodic.evaluate(4.5 - 1.5e-9, q).unwrap();
            assert!((start - end).amax() < 1e-7, "{q:?}");
        }
    }

    #[test]
    fn clamped_spline_on_the_hyperboloid_meets_its_end_velocities() {
        let h = Hyperbolic::new(2);
        let points: Vec<_> = [[0.0f64, 0.0], [1.0, 0.5], [0.5, 2.0]]
            .iter()
            .map(|p| DVector::from_vec(vec![(1.0 + p[0] * p[0] + p[1] * p[1]).sqrt(), p[0], p[1]]))
            .collect();
        let start = h.project_tangent(&points[0], &DVector::from_vec(vec![0.0, 1.0, -1.0]));
        let end = h.project_tangent(&points[2], &DVector::from_vec(vec![0.0, 0.5, 0.5]));
        let ends = ManifoldEnds::Clamped {
            start: start.clone(),
            end: end.clone(),
        };
        let spline =
            ManifoldSpline::interpolate(h, &[0.0, 1.0, 2.0], &points, ends, false).unwrap();
        check_c2(&spline, &points);
        assert!((spline.evaluate(0.0, CurveQuantity::Velocity).unwrap() - start).amax() < 1e-10);
        assert!((spline.evaluate(2.0, CurveQuantity::Velocity).unwrap() - end).amax() < 1e-10);
    }

    #[test]
    fn bad_points_and_velocities_are_named() {
        let s = Sphere::new(2);
        let good = on_sphere([1.0, 0.0, 0.0]);
        let off = DVector::from_vec(vec![0.0, 1.0 + 1e-6, 0.0]);
        let times = [0.0, 1.0];
        let err = ManifoldSpline::interpolate(
            s,
            &times,
            &[good.clone(), off.clone()],
            ManifoldEnds::Natural,
            false,
        );
        assert!(matches!(err, Err(Error::NotOnManifold { index: 1, .. })));
        assert!(ManifoldSpline::interpolate(
            s,
            &times,
            &[good.clone(), off],
            ManifoldEnds::Natural,
            true
        )
        .is_ok());
        let not_tangent = DVector::from_vec(vec![0.1, 1.0, 0.0]);
        let zero = DVector::zeros(3);
        let y = on_sphere([0.0, 1.0, 0.0]);
        let err = ManifoldSpline::hermite(s, &times, &[good, y], &[not_tangent, zero], false);
        assert!(matches!(err, Err(Error::NotTangent { index: 0, .. })));
    }
}
