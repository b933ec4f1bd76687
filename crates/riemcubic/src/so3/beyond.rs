//! A rotation spline's end interval continued beyond the knot span: the same Riemannian cubic,
//! integrated from the interval's end state with the solver's accuracy.

use nalgebra::UnitQuaternion;

use crate::so3::piece::Piece;
use crate::so3::taylor::polynomials::Polynomials;
use crate::so3::taylor::{self, State};

/// The cubic of one end interval continued to a scaled time outside `[0, 1]`.
pub(crate) struct Continuation {
    /// Over the scaled time `s` of the end interval, from its end (0 or 1) to the farthest query.
    piece: Piece,
    /// The knot where `s = 0`, and `1 / h` of the interval.
    origin: f64,
    inverse_length: f64,
}

impl Continuation {
    /// The cubic whose dense output at its end `from` (scaled time 0 or 1) is `at_end`
    /// (polynomials and local variable), continued to `to`; the interval starts at the knot
    /// `origin` and has `inverse_length`. `None` if that needs more than
    /// [`crate::MAX_EXTRAPOLATION_STEPS`] steps.
    pub fn new(
        (p, u): (Polynomials<'_>, f64),
        from: f64,
        to: f64,
        origin: f64,
        inverse_length: f64,
    ) -> Option<Self> {
        let start = State {
            q: UnitQuaternion::new_normalize(p.quaternion(u)).into_inner(),
            w: p.velocity_derivative::<0>(u),
            a: p.velocity_derivative::<1>(u),
        };
        // The reduced equation W'' = W' x W + C in scaled time gives the interval's constant.
        let c = p.velocity_derivative::<2>(u) - start.a.cross(&start.w);
        let (_, mut segments) = taylor::record(&start, &c, to - from, taylor::EXTRAPOLATION)?;
        for segment in &mut segments {
            segment.start += from;
        }
        Some(Self {
            piece: Piece::new(segments),
            origin,
            inverse_length,
        })
    }

    /// The polynomials of the segment holding the time `t`, the local variable there and the
    /// interval's `1 / h`, as [`crate::RotationSpline`]'s evaluation takes them.
    #[inline]
    pub fn at(&self, t: f64) -> (Polynomials<'_>, f64, f64) {
        let (segment, u) = self
            .piece
            .segment_at((t - self.origin) * self.inverse_length);
        (segment.polynomials(), u, self.inverse_length)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};

    use crate::{EndConditions, Error, Extrapolate, Frame, Quantity, RotationSpline};

    fn turn(v: [f64; 3]) -> UnitQuaternion<f64> {
        UnitQuaternion::from_scaled_axis(Vector3::from(v))
    }

    fn spline() -> RotationSpline {
        let times = [0.0, 1.0, 2.5, 3.0];
        let rotations = [
            turn([0.0, 0.0, 0.0]),
            turn([0.5, 0.2, 0.0]),
            turn([0.4, 1.0, -0.3]),
            turn([0.0, 1.2, 0.2]),
        ];
        RotationSpline::interpolate(&times, &rotations, EndConditions::Natural).unwrap()
    }

    fn sample(s: &RotationSpline, t: &[f64], quantity: Quantity, how: Extrapolate) -> Vec<f64> {
        let mut out = vec![0.0; t.len() * quantity.width()];
        s.extrapolate_into(t, quantity, Frame::Body, how, &mut out)
            .unwrap();
        out
    }

    /// The continued rotation and body angular velocity at `t`.
    fn continued(s: &RotationSpline, t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let q = sample(s, &[t], Quantity::Rotation, Extrapolate::Continue);
        let w = sample(s, &[t], Quantity::AngularVelocity, Extrapolate::Continue);
        (
            UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
            Vector3::from_column_slice(&w),
        )
    }

    #[test]
    fn the_continued_end_is_the_cubic_a_hermite_solve_finds() {
        // The last interval [2.5, 3] continued to 4.5, and the Hermite spline whose last
        // interval is [2.5, 4.5] with the continued values at 4.5: the same Riemannian cubic,
        // found by the Hermite solver independently of the continuation. Likewise before t_0.
        let s = spline();
        for (knots, inner, outer) in [
            ([0.0, 1.0, 2.5, 4.5], 2.5, 4.5),
            ([-1.5, 1.0, 2.5, 3.0], 1.0, -1.5),
        ] {
            let (rotations, velocities): (Vec<_>, Vec<_>) =
                knots.iter().map(|&t| continued(&s, t)).unzip();
            let hermite = RotationSpline::hermite(&knots, &rotations, &velocities).unwrap();
            for f in [0.1, 0.37, 0.5, 0.81, 0.99] {
                let t = inner + f * (outer - inner);
                let (x, w) = continued(&s, t);
                let solved = hermite.angular_velocity(t, Frame::Body).unwrap();
                assert!((w - solved).amax() < 1e-11, "t = {t}: {w} against {solved}");
                assert!(x.angle_to(&hermite.rotation(t).unwrap()) < 1e-11, "t = {t}");
            }
        }
    }

    #[test]
    fn continued_values_join_the_span_and_leave_it_unchanged() {
        let s = spline();
        let t = [-1e-9, 0.0, 0.3, 3.0, 3.0 + 1e-9];
        for quantity in [
            Quantity::Rotation,
            Quantity::AngularVelocity,
            Quantity::AngularAcceleration,
            Quantity::AngularJerk,
        ] {
            let width = quantity.width();
            let values = sample(&s, &t, quantity, Extrapolate::Continue);
            let mut inside = vec![0.0; 3 * width];
            s.evaluate_into(&t[1..4], quantity, Frame::Body, &mut inside)
                .unwrap();
            assert_eq!(&values[width..4 * width], &inside[..]);
            for (beyond, end) in [(0, 1), (4, 3)] {
                for j in 0..width {
                    let (x, y) = (values[beyond * width + j], values[end * width + j]);
                    assert!(
                        (x - y).abs() < 1e-7 * (1.0 + y.abs()),
                        "{quantity:?} at {}",
                        t[beyond]
                    );
                }
            }
        }
    }

    #[test]
    fn nan_periodic_and_refused_extrapolation() {
        let s = spline();
        let v = Quantity::AngularVelocity;
        let nan = sample(&s, &[-1.0, 1.5, 4.0], v, Extrapolate::Nan);
        assert!(nan[..3].iter().chain(&nan[6..]).all(|x| x.is_nan()));
        assert_eq!(nan[3..6], sample(&s, &[1.5], v, Extrapolate::Refuse)[..]);
        let wrapped = sample(&s, &[-1.5, 4.5], Quantity::Rotation, Extrapolate::Periodic);
        let inside = sample(&s, &[1.5, 1.5], Quantity::Rotation, Extrapolate::Refuse);
        assert_eq!(wrapped, inside);
        let mut out = [0.0; 3];
        let refused = s.extrapolate_into(&[3.5], v, Frame::Body, Extrapolate::Refuse, &mut out);
        assert!(matches!(refused, Err(Error::OutOfRange { index: 0, .. })));
    }

    #[test]
    fn a_query_too_far_beyond_is_an_error_naming_it() {
        let s = spline();
        let mut out = [0.0; 6];
        let v = Quantity::AngularVelocity;
        let error = s
            .extrapolate_into(
                &[1.0, 1e12],
                v,
                Frame::Body,
                Extrapolate::Continue,
                &mut out,
            )
            .unwrap_err();
        assert_eq!(
            error,
            Error::TooFarBeyond {
                index: 1,
                time: 1e12
            }
        );
    }
}
