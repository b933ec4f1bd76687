//! Rigid-body poses: Riemannian cubics on `R^3 x SO(3)`.
//!
//! The metric is the product of the Euclidean metric of positions, weighted by a length scale
//! `L`, and the bi-invariant metric of SO(3): a pose velocity `(p', w)` (`w` the body angular
//! velocity) has squared norm `|w|^2 + |p'|^2 / L^2`, so
//!
//! ```text
//! Phi = integral |w'|^2 dt + integral |p''|^2 dt / L^2 = Phi_rotation + Phi_position / L^2.
//! ```
//!
//! This is also SE(3) with the left-invariant metric of unit inertia: for `g = (R, p)` the body
//! velocity `g^-1 g' = (w, R^T p')` has squared norm `|w|^2 + |R^T p'|^2 / L^2`, which is the
//! same number because `R` is orthogonal. In a product metric the Euler-Lagrange equation splits
//! into one per factor: the position is the classical cubic spline and the orientation the
//! SO(3) cubic, whatever `L`; `L` only weighs the two parts of `Phi`.

use nalgebra::{DVector, UnitQuaternion, Vector3};

use crate::ambient::manifold::Euclidean;
use crate::ambient::spline::{CurveQuantity, ManifoldEnds, ManifoldSpline};
use crate::error::{Error, Result};
use crate::serial::{self, Kind, Reader, Writer};
use crate::so3::spline::{EndConditions, RotationSpline};
use crate::tolerance::Tolerance;
use crate::validate;

/// End conditions of a C2 pose spline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseEnds {
    /// Zero linear and angular acceleration at both ends.
    Natural,
    /// Given linear velocities (m/s) and body angular velocities (rad/s) at both ends.
    Clamped {
        /// Linear velocity at the first knot.
        linear_start: Vector3<f64>,
        /// Linear velocity at the last knot.
        linear_end: Vector3<f64>,
        /// Body angular velocity at the first knot.
        angular_start: Vector3<f64>,
        /// Body angular velocity at the last knot.
        angular_end: Vector3<f64>,
    },
    /// A closed motion: first and last poses agree, C2 across them.
    Periodic,
}

/// A Riemannian cubic spline of rigid-body poses `(position, orientation)`.
#[derive(Clone, Debug)]
pub struct PoseSpline {
    position: ManifoldSpline<Euclidean>,
    orientation: RotationSpline,
    length_scale: f64,
}

fn dynamic(v: &[Vector3<f64>]) -> Vec<DVector<f64>> {
    v.iter()
        .map(|x| DVector::from_column_slice(x.as_slice()))
        .collect()
}

fn check_length_scale(length_scale: f64) -> Result<()> {
    if length_scale > 0.0 && length_scale.is_finite() {
        Ok(())
    } else {
        Err(Error::NotPositive {
            argument: "length_scale",
            value: length_scale,
        })
    }
}

impl PoseSpline {
    /// The Hermite spline through the poses with the given linear and body angular velocities.
    pub fn hermite(
        times: &[f64],
        positions: &[Vector3<f64>],
        rotations: &[UnitQuaternion<f64>],
        linear_velocities: &[Vector3<f64>],
        angular_velocities: &[Vector3<f64>],
        length_scale: f64,
    ) -> Result<Self> {
        Self::hermite_with_tolerance(
            times,
            positions,
            rotations,
            linear_velocities,
            angular_velocities,
            length_scale,
            Tolerance::default(),
        )
    }

    /// [`Self::hermite`], the orientation's conditions met to `tol` (the position's, whose
    /// Euclidean cubics cost little, at the default accuracy).
    pub fn hermite_with_tolerance(
        times: &[f64],
        positions: &[Vector3<f64>],
        rotations: &[UnitQuaternion<f64>],
        linear_velocities: &[Vector3<f64>],
        angular_velocities: &[Vector3<f64>],
        length_scale: f64,
        tol: Tolerance,
    ) -> Result<Self> {
        check_length_scale(length_scale)?;
        validate::vectors("positions", positions, times.len())?;
        validate::vectors("linear_velocities", linear_velocities, times.len())?;
        let orientation =
            RotationSpline::hermite_with_tolerance(times, rotations, angular_velocities, tol)?;
        let position = ManifoldSpline::hermite(
            Euclidean::new(3),
            times,
            &dynamic(positions),
            &dynamic(linear_velocities),
            false,
        )?;
        Ok(Self {
            position,
            orientation,
            length_scale,
        })
    }

    /// The pose spline of a position and an orientation spline on the same knots.
    pub(crate) fn from_parts(
        position: ManifoldSpline<Euclidean>,
        orientation: RotationSpline,
        length_scale: f64,
    ) -> Result<Self> {
        check_length_scale(length_scale)?;
        Ok(Self {
            position,
            orientation,
            length_scale,
        })
    }

    /// The C2 interpolating spline through the poses with the given end conditions.
    pub fn interpolate(
        times: &[f64],
        positions: &[Vector3<f64>],
        rotations: &[UnitQuaternion<f64>],
        ends: PoseEnds,
        length_scale: f64,
    ) -> Result<Self> {
        Self::interpolate_with_tolerance(
            times,
            positions,
            rotations,
            ends,
            length_scale,
            Tolerance::default(),
        )
    }

    /// [`Self::interpolate`], the orientation's conditions met to `tol` (the position's, whose
    /// Euclidean cubics cost little, at the default accuracy).
    pub fn interpolate_with_tolerance(
        times: &[f64],
        positions: &[Vector3<f64>],
        rotations: &[UnitQuaternion<f64>],
        ends: PoseEnds,
        length_scale: f64,
        tol: Tolerance,
    ) -> Result<Self> {
        check_length_scale(length_scale)?;
        validate::vectors("positions", positions, times.len())?;
        let (linear, angular) = match ends {
            PoseEnds::Natural => (ManifoldEnds::Natural, EndConditions::Natural),
            PoseEnds::Periodic => (ManifoldEnds::Periodic, EndConditions::Periodic),
            PoseEnds::Clamped {
                linear_start,
                linear_end,
                angular_start,
                angular_end,
            } => {
                validate::vectors("end_linear_velocities", &[linear_start, linear_end], 2)?;
                let v = dynamic(&[linear_start, linear_end]);
                (
                    ManifoldEnds::Clamped {
                        start: v[0].clone(),
                        end: v[1].clone(),
                    },
                    EndConditions::Clamped {
                        start: angular_start,
                        end: angular_end,
                    },
                )
            }
        };
        let orientation =
            RotationSpline::interpolate_with_tolerance(times, rotations, angular, tol)?;
        let position = ManifoldSpline::interpolate(
            Euclidean::new(3),
            times,
            &dynamic(positions),
            linear,
            false,
        )?;
        Ok(Self {
            position,
            orientation,
            length_scale,
        })
    }

    /// The spline as bytes (both parts' knots and solved dense output, and the length scale),
    /// which [`Self::from_bytes`] reads back into a spline that evaluates bit for bit as this.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::new(Kind::Pose);
        w.f64(self.length_scale);
        self.position.write_to(&mut w);
        self.orientation.write_to(&mut w);
        w.finish()
    }

    /// The spline saved by [`Self::to_bytes`]; [`Error::InvalidBytes`] for anything else.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let mut r = Reader::new(bytes, Kind::Pose)?;
        let length_scale = r.f64("the length scale")?;
        check_length_scale(length_scale)
            .map_err(|e| serial::invalid(format!("the length scale is not one: {e}")))?;
        let position = ManifoldSpline::read_from(Euclidean::new(3), &mut r)?;
        let orientation = RotationSpline::read_from(&mut r)?;
        r.finish()?;
        if position.times() != orientation.times() {
            return Err(serial::invalid(
                "the position and orientation have different knots",
            ));
        }
        Ok(Self {
            position,
            orientation,
            length_scale,
        })
    }

    /// The position part: the classical cubic spline of the positions.
    pub fn position_spline(&self) -> &ManifoldSpline<Euclidean> {
        &self.position
    }

    /// The orientation part: the Riemannian cubic spline on SO(3).
    pub fn orientation_spline(&self) -> &RotationSpline {
        &self.orientation
    }

    /// The length scale `L` (m).
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }

    /// The position (m) and orientation at `t`.
    pub fn pose(&self, t: f64) -> Result<(Vector3<f64>, UnitQuaternion<f64>)> {
        let p = self.position.evaluate(t, CurveQuantity::Point)?;
        Ok((
            Vector3::from_column_slice(p.as_slice()),
            self.orientation.rotation(t)?,
        ))
    }

    /// `Phi` on each interval: `Phi_rotation + Phi_position / L^2`.
    pub fn interval_energies(&self) -> Vec<f64> {
        let l2 = self.length_scale * self.length_scale;
        self.orientation
            .interval_energies()
            .iter()
            .zip(self.position.interval_energies())
            .map(|(r, p)| r + p / l2)
            .collect()
    }

    /// `Phi = integral |w'|^2 dt + integral |p''|^2 dt / L^2` over `[t_0, t_N]`.
    pub fn energy(&self) -> f64 {
        self.interval_energies().iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energy_weighs_position_by_the_inverse_square_length_scale() {
        let times = [0.0, 1.0, 2.5, 3.0];
        let positions: Vec<Vector3<f64>> = [
            [0.0, 0.0, 0.0],
            [1.0, 0.5, 0.0],
            [2.0, 0.0, 1.0],
            [2.5, -1.0, 1.0],
        ]
        .iter()
        .map(|p| Vector3::from(*p))
        .collect();
        let rotations: Vec<UnitQuaternion<f64>> = [
            [0.0, 0.0, 0.0],
            [0.5, 0.2, 0.0],
            [0.4, 1.0, -0.3],
            [0.0, 1.2, 0.2],
        ]
        .iter()
        .map(|v| UnitQuaternion::from_scaled_axis(Vector3::from(*v)))
        .collect();
        let one = PoseSpline::interpolate(&times, &positions, &rotations, PoseEnds::Natural, 1.0)
            .unwrap();
        let two = PoseSpline::interpolate(&times, &positions, &rotations, PoseEnds::Natural, 2.0)
            .unwrap();
        let rotation = one.orientation_spline().energy();
        let position = one.position_spline().energy();
        assert!(rotation > 0.0 && position > 0.0);
        assert!((one.energy() - (rotation + position)).abs() < 1e-12 * one.energy());
        assert!((two.energy() - (rotation + position / 4.0)).abs() < 1e-12 * two.energy());
        // The curve itself does not depend on L.
        let (p1, q1) = one.pose(1.7).unwrap();
        let (p2, q2) = two.pose(1.7).unwrap();
        assert!((p1 - p2).norm() < 1e-15 && q1.angle_to(&q2) < 1e-15);
        assert!(
            PoseSpline::interpolate(&times, &positions, &rotations, PoseEnds::Natural, 0.0)
                .is_err()
        );
    }
}
