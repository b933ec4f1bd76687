//! Riemannian cubic splines on SO(3): Hermite (C1, velocities given) and C2 interpolation.

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};

use crate::assembly::{self, Ends, Intervals, Linearisation, Sensitivity};
use crate::error::{Error, Result};
use crate::hermite::{self, HermiteData, Unknowns};
use crate::piece::Piece;
use crate::so3;
use crate::validate;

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

/// A Riemannian cubic spline on SO(3) with the bi-invariant metric `<A, B> = tr(A^T B) / 2`.
///
/// On each knot interval the curve is a Riemannian cubic: a critical point of
/// `Phi = integral |D_t x'|^2 dt = integral |w'|^2 dt`, with `w` the body angular velocity.
/// Evaluating is O(1) per query after locating the interval: each interval stores the Taylor
/// coefficients of the integrator's steps.
#[derive(Clone, Debug)]
pub struct RotationSpline {
    times: Vec<f64>,
    knot_velocities: Vec<Vector3<f64>>,
    pieces: Vec<Piece>,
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

fn hermite_failure(interval: usize) -> impl Fn(f64) -> Error {
    move |residual| Error::HermiteFailed { interval, residual }
}

fn dynamic(v: &Vector3<f64>) -> DVector<f64> {
    DVector::from_column_slice(v.as_slice())
}

fn fixed(v: &DVector<f64>) -> Vector3<f64> {
    Vector3::from_column_slice(v.as_slice())
}

/// The intervals of a rotation spline for the shared assembly, solved by the reduced equation:
/// knot velocities are body angular velocities, covariant accelerations the body `w'`.
struct So3Intervals<'a> {
    times: &'a [f64],
    rotations: &'a [UnitQuaternion<f64>],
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
    fn chord_model(&self, k: usize, v: &[DVector<f64>]) -> Linearisation {
        let chord = dynamic(&so3::log(
            &(self.rotations[k].inverse() * self.rotations[k + 1]),
        ));
        let identity = DMatrix::identity(3, 3);
        Linearisation::chord_model(
            &chord,
            &chord,
            &identity,
            &identity,
            &v[k],
            &v[k + 1],
            self.length(k),
        )
    }

    fn solve(
        &self,
        k: usize,
        v: &[DVector<f64>],
        guess: Option<DVector<f64>>,
    ) -> Result<Sensitivity> {
        let h = self.length(k);
        let data = HermiteData {
            x0: self.rotations[k],
            x1: self.rotations[k + 1],
            w0: fixed(&v[k]) * h,
            w1: fixed(&v[k + 1]) * h,
        };
        let guess = guess.map(|g| Unknowns::from_column_slice(g.as_slice()));
        let solution = hermite::solve::<9>(&data, guess).map_err(hermite_failure(k))?;
        let shot = &solution.shot;
        Sensitivity::new(
            DVector::from_column_slice(solution.unknowns.as_slice()),
            &DMatrix::from_column_slice(6, 9, shot.jacobian.as_slice()),
            &dynamic(&shot.end_acceleration),
            &DMatrix::from_column_slice(3, 9, shot.end_acceleration_jacobian.as_slice()),
            h,
        )
        .ok_or(Error::HermiteFailed {
            interval: k,
            residual: f64::NAN,
        })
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
        let pieces = (0..times.len() - 1)
            .map(|k| {
                let data = interval_data(times, rotations, angular_velocities, k);
                let solution = hermite::solve::<6>(&data, None).map_err(hermite_failure(k))?;
                Ok(hermite::piece(&data, &solution.unknowns))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            times: times.to_vec(),
            knot_velocities: angular_velocities.to_vec(),
            pieces,
        })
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
                let angle = so3::log(&(rotations[0].inverse() * rotations[n])).norm();
                if angle > 1e-12 {
                    return Err(Error::NotPeriodic { angle });
                }
            }
            EndConditions::Natural => {}
        }
        let layout = match ends {
            EndConditions::Natural => Ends::Natural,
            EndConditions::Clamped { .. } => Ends::Clamped,
            EndConditions::Periodic => Ends::Periodic,
        };
        let intervals = So3Intervals { times, rotations };
        let given = velocities.iter().map(dynamic).collect();
        let (solved_velocities, solved) = assembly::knot_velocities(&intervals, layout, given)?;
        let velocities: Vec<Vector3<f64>> = solved_velocities.iter().map(fixed).collect();
        let pieces = solved
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let unknowns = Unknowns::from_column_slice(s.unknowns.as_slice());
                hermite::piece(&interval_data(times, rotations, &velocities, k), &unknowns)
            })
            .collect();
        Ok(Self {
            times: times.to_vec(),
            knot_velocities: velocities,
            pieces,
        })
    }

    /// The knot times (s).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The body angular velocities at the knots (rad/s): given or solved for.
    pub fn knot_angular_velocities(&self) -> &[Vector3<f64>] {
        &self.knot_velocities
    }

    fn sample(
        &self,
        t: f64,
        index: usize,
        quantity: Quantity,
        frame: Frame,
        out: &mut [f64],
    ) -> Result<()> {
        let (k, s) = validate::locate(&self.times, t, index)?;
        let piece = &self.pieces[k];
        let h = self.times[k + 1] - self.times[k];
        if quantity == Quantity::Rotation {
            out.copy_from_slice(piece.rotation(s).coords.as_slice());
            return Ok(());
        }
        let body = match quantity {
            Quantity::AngularVelocity => piece.velocity_derivative(s, 0) / h,
            Quantity::AngularAcceleration => piece.velocity_derivative(s, 1) / (h * h),
            _ => {
                let w = piece.velocity_derivative(s, 0) / h;
                let dw = piece.velocity_derivative(s, 1) / (h * h);
                piece.velocity_derivative(s, 2) / (h * h * h) + 0.5 * w.cross(&dw)
            }
        };
        let value = match frame {
            Frame::Body => body,
            Frame::Spatial => piece.rotation(s) * body,
        };
        out.copy_from_slice(value.as_slice());
        Ok(())
    }

    /// Evaluates `quantity` at every time in `times`, writing `quantity.width()` values per
    /// time into `out` (rotations as `(x, y, z, w)`). Times must lie in `[t_0, t_N]`.
    pub fn evaluate_into(
        &self,
        times: &[f64],
        quantity: Quantity,
        frame: Frame,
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
        for (i, (&t, chunk)) in times.iter().zip(out.chunks_exact_mut(width)).enumerate() {
            self.sample(t, i, quantity, frame, chunk)?;
        }
        Ok(())
    }

    /// The rotation at `t`.
    pub fn rotation(&self, t: f64) -> Result<UnitQuaternion<f64>> {
        let (k, s) = validate::locate(&self.times, t, 0)?;
        Ok(self.pieces[k].rotation(s))
    }

    fn vector(&self, t: f64, quantity: Quantity, frame: Frame) -> Result<Vector3<f64>> {
        let mut out = Vector3::zeros();
        self.sample(t, 0, quantity, frame, out.as_mut_slice())?;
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

    /// `Phi` on each interval: `integral |w'|^2 dt` (rad^2/s^3).
    pub fn interval_energies(&self) -> Vec<f64> {
        self.pieces
            .iter()
            .zip(self.times.windows(2))
            .map(|(p, w)| p.acceleration_energy() / (w[1] - w[0]).powi(3))
            .collect()
    }

    /// `Phi = integral |w'|^2 dt` over `[t_0, t_N]` (rad^2/s^3).
    pub fn energy(&self) -> f64 {
        self.interval_energies().iter().sum()
    }
}
