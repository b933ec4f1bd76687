//! Exponential, logarithm and Jacobians of SO(3), on unit quaternions.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// The rotation `exp(hat(v))`: angle `|v|` about `v / |v|`.
pub fn exp(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// The rotation vector of `q`, of angle in `[0, pi]`; accurate for small angles too.
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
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

/// Normalises a quaternion given as `(w, x, y, z)`; `None` for a zero or non-finite one.
pub fn unit_from_wxyz(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(q[0], q[1], q[2], q[3]);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-150) {
        return None;
    }
    Some(UnitQuaternion::new_unchecked(q / n))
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
