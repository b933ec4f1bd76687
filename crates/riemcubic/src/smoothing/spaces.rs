//! The spaces of the smoothing iteration: SO(3) (body-frame coordinates, the Taylor stack) and
//! every [`Manifold`] (coordinates in each point's tangent basis, the ambient stack).

use nalgebra::{Const, DMatrix, DVector, Dyn, UnitQuaternion, Vector3};

use super::{IntervalEnds, Space};
use crate::ambient::hermite::Knot;
use crate::ambient::manifold::Manifold;
use crate::ambient::spline::ManifoldSpline;
use crate::error::Result;
use crate::so3;
use crate::so3::spline::RotationSpline;
use crate::tolerance::{Tolerance, MIN_TOLERANCE};

/// SO(3) with body-frame tangent coordinates: `x exp(hat(a))` moves `x` by `a`.
pub(crate) struct Rotations;

fn dynamic(v: &Vector3<f64>) -> DVector<f64> {
    DVector::from_column_slice(v.as_slice())
}

impl Space for Rotations {
    type Point = UnitQuaternion<f64>;
    type Spline = RotationSpline;
    type Knot = Const<6>;

    fn dimension(&self) -> usize {
        3
    }

    fn knot(&self) -> Const<6> {
        Const
    }

    fn hermite(
        &self,
        times: &[f64],
        points: &[Self::Point],
        velocities: &[DVector<f64>],
    ) -> Result<(RotationSpline, Vec<IntervalEnds>)> {
        rotation_hermite(times, points, velocities, Tolerance::default())
    }

    /// The Hermite solves at the smallest tolerance, a third cheaper than the default
    /// accuracy's (measured at N = 1e4).
    fn rough_hermite(
        &self,
        times: &[f64],
        points: &[Self::Point],
        velocities: &[DVector<f64>],
    ) -> Result<(RotationSpline, Vec<IntervalEnds>)> {
        rotation_hermite(times, points, velocities, Tolerance::new(MIN_TOLERANCE)?)
    }

    fn log(&self, x: &Self::Point, q: &Self::Point) -> Option<DVector<f64>> {
        Some(dynamic(&so3::log(&so3::between(x, q))))
    }

    fn transport(&self, x: &Self::Point, y: &Self::Point) -> DMatrix<f64> {
        let m = so3::between(x, y).to_rotation_matrix();
        DMatrix::from_column_slice(3, 3, m.matrix().as_slice())
    }

    fn step(
        &self,
        x: &Self::Point,
        v: &DVector<f64>,
        dx: &DVector<f64>,
        dv: &DVector<f64>,
    ) -> (Self::Point, DVector<f64>) {
        let a = Vector3::from_column_slice(dx.as_slice());
        (x * so3::exp(&a), v + dv)
    }
}

fn rotation_hermite(
    times: &[f64],
    points: &[UnitQuaternion<f64>],
    velocities: &[DVector<f64>],
    tol: Tolerance,
) -> Result<(RotationSpline, Vec<IntervalEnds>)> {
    let v: Vec<Vector3<f64>> = velocities
        .iter()
        .map(|v| Vector3::from_column_slice(v.as_slice()))
        .collect();
    let spline = RotationSpline::hermite_with_tolerance(times, points, &v, tol)?;
    let ends = (0..times.len() - 1)
        .map(|k| {
            let [start, end] = spline.interval_ends(k);
            IntervalEnds {
                start: start.map(|v| dynamic(&v)),
                end: end.map(|v| dynamic(&v)),
            }
        })
        .collect();
    Ok((spline, ends))
}

/// A [`Manifold`] with coordinates in the orthonormal tangent basis of each point.
pub(crate) struct Embedded<'a, M: Manifold>(pub &'a M);

impl<M: Manifold> Space for Embedded<'_, M> {
    type Point = DVector<f64>;
    type Spline = ManifoldSpline<M>;
    type Knot = Dyn;

    fn dimension(&self) -> usize {
        self.0.dimension()
    }

    fn knot(&self) -> Dyn {
        Dyn(2 * self.0.dimension())
    }

    fn hermite(
        &self,
        times: &[f64],
        points: &[Self::Point],
        velocities: &[DVector<f64>],
    ) -> Result<(ManifoldSpline<M>, Vec<IntervalEnds>)> {
        let knots: Vec<Knot> = points
            .iter()
            .map(|x| Knot::new(self.0, x.clone()))
            .collect();
        let ambient: Vec<DVector<f64>> = knots
            .iter()
            .zip(velocities)
            .map(|(knot, v)| &knot.basis * v)
            .collect();
        let spline = ManifoldSpline::hermite(self.0.clone(), times, points, &ambient, false)?;
        let ends = (0..times.len() - 1)
            .map(|k| {
                let [start, end] = spline.interval_ends(k);
                IntervalEnds {
                    start: start.map(|v| &knots[k].dual * v),
                    end: end.map(|v| &knots[k + 1].dual * v),
                }
            })
            .collect();
        Ok((spline, ends))
    }

    fn log(&self, x: &Self::Point, q: &Self::Point) -> Option<DVector<f64>> {
        let knot = Knot::new(self.0, x.clone());
        Some(&knot.dual * self.0.log(x, q)?)
    }

    fn transport(&self, x: &Self::Point, y: &Self::Point) -> DMatrix<f64> {
        let (from, to) = (Knot::new(self.0, x.clone()), Knot::new(self.0, y.clone()));
        &from.dual * &to.basis
    }

    fn step(
        &self,
        x: &Self::Point,
        v: &DVector<f64>,
        dx: &DVector<f64>,
        dv: &DVector<f64>,
    ) -> (Self::Point, DVector<f64>) {
        let knot = Knot::new(self.0, x.clone());
        let moved = self.0.exp(x, &(&knot.basis * dx));
        let moved = self.0.project_point(&moved).unwrap_or(moved);
        // Projection onto the new tangent space carries the velocity to first order, as
        // parallel transport would.
        let velocity = self.0.project_tangent(&moved, &(&knot.basis * (v + dv)));
        let to = Knot::new(self.0, moved);
        let coordinates = &to.dual * velocity;
        (to.x, coordinates)
    }
}
