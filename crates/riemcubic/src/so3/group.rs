//! Exponential, logarithm and Jacobians of SO(3), on unit quaternions.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

/// The rotation `exp(hat(v))`: angle `|v|` about `v / |v|`.
pub fn exp(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// `a^-1 b`, written out so that it is exactly the identity when `a == b`: nalgebra's product
/// of the inverse leaves a rounding error of 1e-17 there, which constant keyframes turned into
/// an angular velocity of 1e-16 rad/s instead of zero.
pub fn between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (a, b) = (a.quaternion(), b.quaternion());
    let (u, v) = (a.imag(), b.imag());
    let imag = v * a.w - u * b.w - u.cross(&v);
    UnitQuaternion::new_unchecked(Quaternion::from_parts(a.w * b.w + u.dot(&v), imag))
}

/// The rotation vector of `q`, of angle in `[0, pi]`; accurate for small angles too.
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = half_turn(q);
    let s = v.norm();
    if s < 1e-300 {
        return 2.0 * v;
    }
    // Near the identity, where the solvers' residuals are, `atan(x) / x` by its series: with
    // `x = s / w` below 1e-3 the first omitted term, `x^6 / 7`, is below 2e-19.
    if s < 1e-3 * w {
        let x2 = (s / w) * (s / w);
        return v * (2.0 / w * (1.0 - x2 * (1.0 / 3.0) + x2 * x2 * (1.0 / 5.0)));
    }
    let angle = 2.0 * s.atan2(w);
    v * (angle / s)
}

/// The scalar and vector parts of `q` or `-q`, whichever has the scalar part `cos(angle / 2)`
/// of an angle in `[0, pi]`.
fn half_turn(q: &UnitQuaternion<f64>) -> (f64, Vector3<f64>) {
    let q = q.quaternion();
    if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    }
}

/// [`log`] of `q` near a rotation `near` whose angle `near_angle` is known: the difference of
/// the half-angles by the subtraction formula of `atan`, whose argument is then small enough
/// for its series (below 1e-3, where the first omitted term, `x^7 / 7`, is below 2e-22), in
/// place of `atan2` (which took a quarter of the time of the fourth-order model, measured).
/// Farther from `near`, or at the identity, [`log`] itself.
pub fn log_near(
    q: &UnitQuaternion<f64>,
    near: &UnitQuaternion<f64>,
    near_angle: f64,
) -> Vector3<f64> {
    let ((w, v), (w0, v0)) = (half_turn(q), half_turn(near));
    let (s, s0) = (v.norm(), v0.norm());
    // tan(atan2(s, w) - atan2(s0, w0)).
    let x = (s * w0 - w * s0) / (w * w0 + s * s0);
    if !(x.abs() < 1e-3 && s > 1e-300) {
        return log(q);
    }
    let x2 = x * x;
    let angle = near_angle + 2.0 * x * (1.0 - x2 * (1.0 / 3.0) + x2 * x2 * (1.0 / 5.0));
    v * (angle / s)
}

/// `J_l^{-1}(e)`: the derivative of `log(exp(d) exp(e))` with respect to `d` at `d = 0`.
pub fn left_jacobian_inverse(e: &Vector3<f64>) -> Matrix3<f64> {
    let theta = e.norm();
    let k = e.cross_matrix();
    // 1/theta^2 - (1 + cos theta) / (2 theta sin theta), by its series below 0.1 (where the
    // residuals of the solvers are, and where the closed form loses digits to cancellation):
    // the first omitted term, 691 theta^10 / 1307674368000, is below 1e-18 of it.
    let b = if theta < 0.1 {
        let t2 = theta * theta;
        1.0 / 12.0
            + t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 * (1.0 / 1209600.0 + t2 / 47900160.0)))
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() - 0.5 * k + b * k * k
}

/// Unit quaternions from rows `(x, y, z, w)` (scipy's order), each normalised; names the
/// first row that is not finite or has zero norm.
pub fn unit_quaternions_xyzw(rows: &[[f64; 4]]) -> Result<Vec<UnitQuaternion<f64>>> {
    rows.iter()
        .enumerate()
        .map(|(index, r)| {
            if !r.iter().all(|c| c.is_finite()) {
                return Err(Error::NonFinite {
                    argument: "rotations",
                    index,
                });
            }
            let q = Quaternion::new(r[3], r[0], r[1], r[2]);
            let norm = q.norm();
            if norm < 1e-150 {
                return Err(Error::ZeroQuaternion { index });
            }
            Ok(UnitQuaternion::new_unchecked(q / norm))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_near_a_rotation_is_its_log() {
        // Rotations of every angle, moved by up to about 2e-3 (either side of the series'
        // bound), and the identity; against `log`, within a few roundings of the angle.
        for (k, axis) in [
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(-1.0, 0.5, 2.0),
            Vector3::new(0.0, 0.0, 1.0),
        ]
        .iter()
        .enumerate()
        {
            for angle in [
                0.0,
                1e-9,
                1e-4,
                0.2,
                0.5,
                1.5,
                3.0,
                std::f64::consts::PI - 1e-4,
            ] {
                let near = exp(&(axis.normalize() * angle));
                let near_angle = log(&near).norm();
                for step in [0.0, 1e-12, 3e-7, 1e-4, 9e-4, 2e-3, 5e-3] {
                    let moved = near * exp(&(Vector3::new(1.0, -0.5, 0.25 * k as f64) * step));
                    let (got, expected) = (log_near(&moved, &near, near_angle), log(&moved));
                    let error = (got - expected).norm();
                    assert!(
                        error < 4e-16 * (1.0 + expected.norm()),
                        "{angle}, {step}: {error:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn log_inverts_exp() {
        for v in [
            Vector3::new(1e-12, -2e-12, 3e-13),
            // Either side of the series' bound (angles of about 2e-3).
            Vector3::new(1.9e-3, -3e-4, 1e-4),
            Vector3::new(2.1e-3, -3e-4, 1e-4),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(3.0, 0.1, -0.05),
        ] {
            assert!((log(&exp(&v)) - v).norm() < 1e-15 * (1.0 + v.norm()));
        }
    }

    #[test]
    fn log_near_the_identity_agrees_with_the_arctangent_to_rounding() {
        // Angles from 1e-9 to past the series' bound, against `2 atan2(s, w) / s`.
        for k in 0..=70 {
            let angle = 1e-9 * 10f64.powf(k as f64 / 10.0);
            let v = Vector3::new(0.6, -0.48, 0.64) * angle;
            let q = exp(&v);
            let (w, imag) = (q.w, q.imag());
            let s = imag.norm();
            let reference = imag * (2.0 * s.atan2(w) / s);
            let error = (log(&q) - reference).amax() / reference.amax();
            assert!(error < 4.0 * f64::EPSILON, "angle {angle:e}: {error:e}");
        }
    }

    #[test]
    fn log_of_negated_quaternion_is_the_same() {
        let q = exp(&Vector3::new(0.4, 0.5, -1.2));
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((log(&q) - log(&neg)).norm() < 1e-15);
    }

    #[test]
    fn bad_quaternions_are_named() {
        let rows = [[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 0.0]];
        assert_eq!(
            unit_quaternions_xyzw(&rows),
            Err(Error::ZeroQuaternion { index: 1 })
        );
        let rows = [[f64::NAN, 0.0, 0.0, 1.0]];
        assert_eq!(
            unit_quaternions_xyzw(&rows),
            Err(Error::NonFinite {
                argument: "rotations",
                index: 0
            })
        );
        let q = unit_quaternions_xyzw(&[[0.0, 0.0, 0.0, 2.0]]).unwrap();
        assert_eq!(q[0], UnitQuaternion::identity());
    }

    #[test]
    fn left_jacobian_inverse_series_agrees_with_the_closed_form() {
        // About (theta, 0, 0), `J_l^-1 = I - hat(e) / 2 + b hat(e)^2` has `1 - b theta^2` on
        // the diagonal below its first entry. Just below the series' bound, where the closed
        // form's cancellation costs it about 1e-13 of `b` and the series' last terms weigh
        // 1e-11 (theta^6) and 3e-15 (theta^8) of it.
        for theta in [0.099, 0.0999] {
            let jac = left_jacobian_inverse(&Vector3::new(theta, 0.0, 0.0));
            let b = (1.0 - jac[(1, 1)]) / (theta * theta);
            let closed = 1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin());
            assert!(
                (b / closed - 1.0).abs() < 1e-12,
                "theta {theta}: {b} against {closed}"
            );
        }
    }

    #[test]
    fn left_jacobian_inverse_matches_finite_differences() {
        // Either side of the series' bound, and small.
        for e in [
            Vector3::new(0.3, -0.7, 1.1),
            Vector3::new(0.06, -0.08, 0.0),
            Vector3::new(0.06, -0.08, 0.001),
            Vector3::new(1e-6, 2e-6, 0.0),
        ] {
            let jac = left_jacobian_inverse(&e);
            let step = 1e-6;
            for i in 0..3 {
                let mut d = Vector3::zeros();
                d[i] = step;
                let plus = log(&(exp(&d) * exp(&e)));
                let minus = log(&(exp(&-d) * exp(&e)));
                let column = (plus - minus) / (2.0 * step);
                assert!((column - jac.column(i)).norm() < 1e-8);
            }
        }
    }
}
