//! Exponential, logarithm and Jacobians of SO(3), on unit quaternions.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

/// The rotation `exp(hat(v))`: angle `|v|` about `v / |v|`.
pub fn exp(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// The rotation vector of `q`, of angle in `[0, pi]`; accurate for small angles too.
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let s = v.norm();
    if s < 1e-300 {
        return 2.0 * v;
    }
    let angle = 2.0 * s.atan2(w);
    v * (angle / s)
}

/// `J_l^{-1}(e)`: the derivative of `log(exp(d) exp(e))` with respect to `d` at `d = 0`.
pub fn left_jacobian_inverse(e: &Vector3<f64>) -> Matrix3<f64> {
    let theta = e.norm();
    let k = e.cross_matrix();
    // 1/theta^2 - (1 + cos theta) / (2 theta sin theta), series below 1e-4.
    let b = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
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
    fn log_inverts_exp() {
        for v in [
            Vector3::new(1e-12, -2e-12, 3e-13),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(3.0, 0.1, -0.05),
        ] {
            assert!((log(&exp(&v)) - v).norm() < 1e-15 * (1.0 + v.norm()));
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
    fn left_jacobian_inverse_matches_finite_differences() {
        for e in [Vector3::new(0.3, -0.7, 1.1), Vector3::new(1e-6, 2e-6, 0.0)] {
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
